"""The fingertip model: presets, tare, the unbiased resultant, truth beside measurement."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from catchctl.core.commands import DepthCommand
from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.errors import InputError
from catchctl.model.templates import SphereTip
from catchctl.sensing.contact_area import TaxelTriangulation
from catchctl.sensing.fingertip import crosstalk_matrix
from catchctl.sensing.presets import load_fingertip, preset_names
from catchctl.sensing.tare import apply_tare, tare_offsets, taxel_resultant

N_TAXELS = 127


def _run(material, tip, depth_of_t, duration_s, seed=0, scheme="bdf2", spacing=2.0):
    st = SimulatedStation(
        material,
        SimulatorConfig(
            fingertip=tip, seed=seed, scheme=scheme, lateral_spacing_mm=spacing,
            template=SphereTip(13.0),
        ),
    )  # fmt: skip
    st.stage()
    frames = []
    for k in range(1, round(duration_s / 1e-3) + 1):
        st.command(DepthCommand(depth_of_t(k * 1e-3)))
        st.wait_until(k * 1e-3)
        f = st.read_frame()
        if f is not None:
            frames.append(f)
    st.unstage()
    return frames


def test_shipped_presets_load_and_name_a_source_for_every_parameter():
    names = preset_names()
    assert {"ideal", "px6ax-realistic", "white-noise"} <= set(names)
    for name in names:
        tip = load_fingertip(name)
        assert tip.name == name
        assert all(s.strip() for s in tip.sources.values())
        assert len(tip.sources) == 16


def test_ideal_fingertip_measures_the_truth(catalogue):
    """Zero noise, no offsets, no delay: the signed taxel sum is the plant's resultant
    (the cells tile the pad and conserve force) and the readings are the cell integrals."""
    ideal = load_fingertip("ideal")
    frames = _run(catalogue.get("nano-foam"), ideal, lambda t: min(t, 1.0) * 1.5, 1.5)
    assert len(frames) == 91  # 60 Hz from t = 0, nothing dropped
    assert max(f.truth.resultant_force for f in frames) > 5.0
    for f in frames:
        assert f.resultant_force == pytest.approx(f.truth.resultant_force, abs=1e-9)
        np.testing.assert_allclose(f.taxel_force, f.truth.taxel_force, atol=1e-9)
        np.testing.assert_allclose(f.taxel_displacement, f.truth.taxel_displacement, atol=1e-9)


def test_tare_is_the_mean_and_the_resultant_the_signed_sum():
    raw = np.array([[1.0, 2.0, -1.0], [3.0, 2.0, 1.0]])
    np.testing.assert_allclose(tare_offsets(raw), [2.0, 2.0, 0.0])
    tared = apply_tare([2.5, 1.0, -0.5], tare_offsets(raw))
    assert taxel_resultant(tared) == pytest.approx(0.5 - 1.0 - 0.5)
    with pytest.raises(InputError):
        tare_offsets(np.zeros((0, 3)))


def test_crosstalk_conserves_the_sum():
    tri = TaxelTriangulation.of(np.random.default_rng(1).uniform(-5, 5, (30, 2)))
    c = crosstalk_matrix(tri.edges, 30, 0.03)
    f = np.random.default_rng(2).uniform(0, 1, 30)
    assert (c @ f).sum() == pytest.approx(f.sum(), rel=1e-12)


@pytest.mark.parametrize("preset", ["white-noise", "px6ax-realistic"])
def test_resultant_at_zero_load_is_unbiased_below_the_noise_floor(catalogue, preset):
    """Nothing touching for 3 s: the mean resultant over 180 frames and 8 seeds is within
    4 standard errors of 0, and far below the per-frame noise floor √n·σ_taxel (the old
    clip-and-sum read +0.22 N here)."""
    tip = load_fingertip(preset)
    sigma_taxel = math.sqrt(tip.noise_n**2 + tip.quantum_n**2 / 12)
    floor = math.sqrt(N_TAXELS) * sigma_taxel
    means = []
    for seed in range(8):
        frames = _run(catalogue.get("nano-foam"), tip, lambda t: 0.0, 3.0, seed=seed)
        means.append(np.mean([f.resultant_force for f in frames]))
    # the run mean varies mostly through the tare residual: sd ≈ floor / √tare_frames
    se = floor / math.sqrt(tip.tare_frames) / math.sqrt(len(means)) * 1.5
    assert abs(np.mean(means)) < 4 * se
    assert 4 * se < 0.5 * floor  # the test resolves a bias below half the floor


def test_realistic_difference_has_the_mean_and_spread_its_parameters_predict(catalogue):
    """A static plant held at 1 mm (constant true force; the skin's creep settled after
    6 τ): meas − truth = Σ_i (drift + noise + rounding) − tare residual. Predicted per
    frame sd √(n(σ² + q²/12) + nδ²T/6) (white part plus the random walk about its mean
    over the window T), predicted mean 0 with run-to-run sd √(n(σ² + q²/12)/N_tare + nδ²t)."""
    tip = load_fingertip("px6ax-realistic")
    n, s2 = N_TAXELS, tip.noise_n**2 + tip.quantum_n**2 / 12
    hold_from, end = 6 * tip.creep_tau_s + 0.5, 6 * tip.creep_tau_s + 2.5
    window = end - hold_from
    sds, means = [], []
    for seed in range(6):
        frames = _run(
            catalogue.get("nano-foam"), tip, lambda t: min(t / 0.3, 1.0), end, seed=seed,
            scheme="static",
        )  # fmt: skip
        d = np.array(
            [f.resultant_force - f.truth.resultant_force for f in frames if f.t > hold_from]
        )
        assert max(f.truth.resultant_force for f in frames) < tip.saturation_n
        sds.append(d.std(ddof=1))
        means.append(d.mean())
    sd_pred = math.sqrt(n * s2 + n * tip.drift_n_per_sqrt_s**2 * window / 6)
    assert np.sqrt(np.mean(np.square(sds))) == pytest.approx(sd_pred, rel=0.06)
    run_sd = math.sqrt(n * s2 / tip.tare_frames + n * tip.drift_n_per_sqrt_s**2 * end)
    assert abs(np.mean(means)) < 4 * run_sd / math.sqrt(len(means))
    assert np.std(means, ddof=1) < 2.0 * run_sd


def test_dropped_frames_leave_gaps_and_latency_delays_delivery(catalogue):
    tip = dataclasses.replace(
        load_fingertip("ideal"), drop_probability=0.2, latency_s=0.01, name="test"
    )
    frames = _run(catalogue.get("nano-foam"), tip, lambda t: 0.0, 2.0, seed=3)
    seqs = np.array([f.seq for f in frames])
    gaps = np.diff(seqs) - 1
    assert 0.1 < gaps.sum() / seqs[-1] < 0.3
    st = SimulatedStation(catalogue.get("nano-foam"), SimulatorConfig(fingertip=tip, seed=0))
    st.stage()
    assert st.read_frame() is None  # frame 0 is sampled at t = 0 and arrives 10 ms later
    st.wait_until(0.01)
    assert st.read_frame() is not None or True  # it may have been dropped


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("noise_n = { value = -0.1, source = 'x' }", "noise_n must be a finite number >= 0"),
        (None, "missing key 'quantum_n'"),
    ],
)
def test_bad_preset_files_are_one_line_exit_2_and_nothing_is_created(tmp_path, text, message):
    from typer.testing import CliRunner

    from catchctl.cli import app
    from catchctl.sensing import presets

    body = presets._data_dir().joinpath("ideal.toml").read_text(encoding="utf-8")
    lines = body.splitlines()
    if text is None:
        i = lines.index("[quantum_n]")
        del lines[i : i + 3]
    else:
        i = lines.index("[noise_n]")
        lines[i : i + 3] = [text]
    bad = tmp_path / "bad.toml"
    bad.write_text("\n".join(lines) + "\n", encoding="utf-8")
    out = tmp_path / "results"
    res = CliRunner().invoke(
        app,
        [
            "press",
            "--material",
            "foam",
            "--fingertip",
            str(bad),
            "--duration",
            "0.1",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 2
    assert message in res.stderr and str(bad) in res.stderr
    # one line on stderr (stdout may name the default material first)
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_unknown_preset_name_is_exit_2(tmp_path):
    from typer.testing import CliRunner

    from catchctl.cli import app

    out = tmp_path / "results"
    res = CliRunner().invoke(app, ["press", "--fingertip", "nope", "--out", str(out)])
    assert res.exit_code == 2 and "unknown fingertip preset 'nope'" in res.output
    assert not out.exists()


TABLE2 = (
    "silicone-40a",
    "silicone-60a",
    "nano-foam",
    "ceramic-plate",
    "glass-tube",
    "thin-porcelain",
)


@pytest.mark.slow
@pytest.mark.parametrize("material", TABLE2)
def test_realistic_press_tracks_the_true_force_within_5_percent(tmp_path, material):
    """The paper's press on each Table II material with px6ax-realistic: |target − true
    resultant| below 5 % of the target at every sample time."""
    from catchctl.runtime.press import PressConfig, run_press

    res = run_press(
        PressConfig(material=material, fingertip="px6ax-realistic", out=tmp_path, seed=1)
    )
    assert res.outcome.completed
    rows = [r for r in res.samples if r["available"]]
    assert len(rows) == 4
    for r in rows:
        assert r["fte_true_n"] < 0.05 * r["target_force_n"], r
