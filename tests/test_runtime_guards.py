"""The guards of issue 13, one by one: run ids, output folders, ranges, kept calibrations,
signals, plausible material parameters, a batch folder that a failed start leaves behind."""

from __future__ import annotations

import errno
import os
import signal
import tempfile
import time

import pytest

from catchctl.batch.state import LOCK_FILE, batch_lock
from catchctl.errors import DeviceError, InputError, MaterialError, OutputError, Terminated
from catchctl.materials import load_catalogue
from catchctl.model.material import Theta
from catchctl.runtime.calibration_file import keep_previous
from catchctl.runtime.checks import check_float, check_int
from catchctl.runtime.outputs import check_output_dir, check_run_id
from catchctl.runtime.plausible import check_material, check_theta
from catchctl.runtime.signals import deferred_signals, terminate_like_interrupt


@pytest.mark.parametrize(
    "run_id", ["press-nano-foam-20261216T150058Z-s0", "a", "T1.b_c+d-2", "x" * 200]
)
def test_a_plain_folder_name_is_a_run_id(run_id):
    assert check_run_id(run_id) == run_id


@pytest.mark.parametrize(
    "run_id", ["", ".", "..", "../x", "a/b", "/abs", "a\\b", " a", "-a", ".hidden", "x" * 201]
)
def test_anything_else_is_refused_with_the_rule(run_id):
    with pytest.raises(InputError, match="one folder name"):
        check_run_id(run_id)


def test_an_output_folder_is_probed_and_nothing_is_left(tmp_path):
    assert check_output_dir(tmp_path) == tmp_path
    assert check_output_dir(tmp_path / "new" / "deeper")
    assert list(tmp_path.iterdir()) == []


def test_a_file_in_the_way_is_named(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match=r"f: exists and is not a folder"):
        check_output_dir(tmp_path / "f")
    with pytest.raises(OutputError, match=r"is a file, not a folder"):
        check_output_dir(tmp_path / "f" / "sub", option="--calibration-file")


def test_a_read_only_file_system_is_one_line_with_the_reason(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(tempfile, "mkdtemp", refuse)
    with pytest.raises(OutputError) as info:
        check_output_dir(tmp_path / "results")
    message = str(info.value)
    assert message.startswith(f"--out {tmp_path / 'results'}: cannot create it")
    assert os.strerror(errno.EROFS) in message and "\n" not in message
    with pytest.raises(OutputError, match="cannot write in it"):
        check_output_dir(tmp_path)


def test_ranges_say_what_is_allowed():
    with pytest.raises(InputError, match=r"^--seed must be an integer 0 to 9, got -1$"):
        check_int("--seed", -1, 0, 9)
    with pytest.raises(InputError, match=r"must be an integer >= 1, got 0"):
        check_int("--jobs", 0, 1)
    with pytest.raises(InputError, match=r"must be an integer"):
        check_int("--seed", True, 0, 9)
    for bad in (float("inf"), float("nan"), 0.0, 11.0):
        with pytest.raises(InputError, match=r"a finite number in \(0, 10\] N \(why\), got"):
            check_float("--f", bad, 0.0, 10.0, lo_open=True, unit="N", why="why")
    assert check_float("--f", 10, 0.0, 10.0) == 10.0


def test_a_previous_calibration_is_kept_beside_the_new_one(tmp_path):
    path = tmp_path / "calibration-nano-foam.toml"
    assert keep_previous(path) is None
    path.write_text("old\n")
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(path.stat().st_mtime))
    kept = keep_previous(path)
    assert kept == tmp_path / f"calibration-nano-foam.{stamp}.toml"
    assert kept.read_text() == "old\n" and path.read_text() == "old\n"
    again = keep_previous(path)  # the same second: a suffix, nothing overwritten
    assert again == tmp_path / f"calibration-nano-foam.{stamp}-1.toml"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, kept.name, again.name])


def test_sigterm_raises_terminated_and_a_second_one_is_ignored():
    with terminate_like_interrupt():
        with pytest.raises(Terminated) as info:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        assert info.value.signum == signal.SIGTERM and info.value.name == "SIGTERM"
        assert isinstance(info.value, KeyboardInterrupt)
        os.kill(os.getpid(), signal.SIGTERM)  # already unwinding: noted, not raised
        time.sleep(0.05)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


def test_a_sigterm_taken_inside_a_finalizer_is_not_lost(capfd):
    """Raised in a ``__del__`` it would be printed as "Exception ignored" and dropped, and
    every later SIGTERM ignored: it is sent again once the finalizer has returned."""

    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            t = time.monotonic()
            while time.monotonic() - t < 0.05:
                pass  # the handler runs here, inside the finalizer

    with terminate_like_interrupt():
        with pytest.raises(Terminated):
            obj = Finalized()
            del obj
            time.sleep(1)  # the signal sent again arrives here
    assert "Exception ignored" not in capfd.readouterr().err


def test_a_ctrl_c_taken_inside_a_finalizer_is_not_lost(capfd):
    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            t = time.monotonic()
            while time.monotonic() - t < 0.05:
                pass

    before = signal.getsignal(signal.SIGINT)
    with terminate_like_interrupt():
        with pytest.raises(KeyboardInterrupt):
            obj = Finalized()
            del obj
            time.sleep(1)
        with pytest.raises(KeyboardInterrupt):  # every Ctrl-C raises, as Python's own
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
    assert signal.getsignal(signal.SIGINT) is before
    assert "Exception ignored" not in capfd.readouterr().err


def test_a_signal_while_writing_waits_for_the_end_of_the_block():
    done = []
    with terminate_like_interrupt():
        with pytest.raises(Terminated) as info:
            with deferred_signals():
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(0.05)
                done.append("written")
        assert info.value.signum == signal.SIGHUP
    assert done == ["written"]


def test_every_library_material_is_within_the_plausible_ranges():
    for m in load_catalogue().materials.values():
        check_material(m)


def test_an_implausible_theta_names_where_and_which_key():
    with pytest.raises(MaterialError, match=r"^cal\.toml \[theta\] a1 = 1e\+300 is outside"):
        check_theta(Theta(15.0, 1e300, 24.0, -0.5), "cal.toml", prefix="[theta] ")


def test_a_failed_batch_start_leaves_no_folder_behind(tmp_path):
    out = tmp_path / "new" / "batch"
    with pytest.raises(DeviceError):
        with batch_lock(out):
            assert (out / LOCK_FILE).exists()
            raise DeviceError("cannot reach the Dask scheduler")
    assert list(tmp_path.iterdir()) == []
    # a folder that was there before, or that holds more than the lock, stays
    out.mkdir(parents=True)
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(DeviceError):
        with batch_lock(out):
            raise DeviceError("again")
    assert (out / "notes.txt").read_text() == "mine\n"


@pytest.mark.parametrize(
    ("error", "code"),
    [("device", 5), ("safety", 6)],
)
def test_a_press_stopped_by_a_device_fault_exits_5_and_by_a_safety_stop_6(error, code):
    """The outcome carries the stopping error's exit code (errors.py), so the CLI does
    not report every stop as a safety stop."""
    from types import SimpleNamespace

    from catchctl.errors import DeviceError, SafetyStop
    from catchctl.runtime.run_loop import run_press_loop

    class Station:
        def __init__(self):
            self.clock, self.commands = 0.0, 0

        def stage(self):
            pass

        def unstage(self):
            pass

        def stop(self):
            pass

        def read_frame(self):
            return None

        def now(self):
            return self.clock

        def wait_until(self, t):
            self.clock = t

        def command(self, cmd):
            self.commands += 1
            if self.commands == 10:
                if error == "device":
                    raise DeviceError("arm: CAN bus timeout")
                raise SafetyStop("force 30 N above the limit")

    class Controller:
        def reset(self):
            pass

        def step(self, t):
            return SimpleNamespace(command_depth_mm=0.0)

    outcome = run_press_loop(Station(), Controller(), 0.1)
    assert not outcome.completed and not outcome.interrupted
    assert outcome.error_exit_code == code
