"""A command's process ends without the interpreter's last collection (core/shutdown.py).

Properties, each in a fresh interpreter: the exit code and every other exit handler are
kept, the final collection no longer reaches the heap (shown by a cycle's finalizer,
which runs without the freeze and not with it), and a whole ``catchctl press`` process
still leaves its files complete.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from catchctl.recording.reader import open_run


def _python(code: str, tmp_path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )


_CYCLE = """
    import atexit, sys
    from catchctl.core.shutdown import skip_final_collection
    if {skip}:
        skip_final_collection()
        skip_final_collection()  # a second call adds nothing

    class Finalized:
        def __del__(self):
            sys.stderr.write("finalized\\n")

    a, b = Finalized(), Finalized()
    a.other, b.other = b, a  # a cycle: only the collector can free it
    del a, b
    import gc
    gc.disable()  # so that only the interpreter's final collection could reach it
    atexit.register(lambda: open("later-handler-ran", "w").close())
    sys.exit(3)
"""


def test_the_final_collection_runs_without_it(tmp_path):
    """The control: the property below can fail (the cycle is collected at exit)."""
    proc = _python(_CYCLE.format(skip=False), tmp_path)
    assert proc.returncode == 3
    assert "finalized" in proc.stderr


def test_exit_code_and_other_handlers_kept_and_the_heap_left_alone(tmp_path):
    proc = _python(_CYCLE.format(skip=True), tmp_path)
    assert proc.returncode == 3
    assert (tmp_path / "later-handler-ran").exists()
    assert "finalized" not in proc.stderr
    assert proc.stderr.strip() == ""


def test_registered_once(tmp_path):
    proc = _python(
        """
        import atexit
        from catchctl.core.shutdown import skip_final_collection
        before = atexit._ncallbacks()
        skip_final_collection()
        skip_final_collection()
        print(atexit._ncallbacks() - before)
        """,
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "1"


def test_a_whole_press_process_leaves_its_files_complete(tmp_path):
    """``catchctl press`` as a process: the summary, a whole PNG, a finished log."""
    proc = subprocess.run(
        [
            sys.executable, "-m", "catchctl.cli", "press", "--material", "foam",
            "--duration", "2", "--out", str(tmp_path), "--run-id", "whole",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    run = tmp_path / "whole"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["completed"] is True
    png = (run / "report.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[-8:-4] == b"IEND"
    log = open_run(run / "run.mcap")
    assert log.is_complete
    assert log.frame_arrays()["t"].size > 100
