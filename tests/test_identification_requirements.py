"""Issue 3's acceptance tests, on the simulator: accuracy, honest intervals, PE and replay.

The plant's trajectory does not depend on the sensor noise, so each material's runs are
simulated once (noise-free, with the field channel) and the sensor model then samples
that trajectory with many seeds: the repetitions are independent sensor realisations of
the same excitation, exactly what the simulator would produce run by run.
Fast versions use a coarse grid (4 mm, 6 depth cells) and short runs; the full-size
studies (default grid, 8 s runs) and the 20-repetition coverage studies are marked slow.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.identification.excitation import make_program
from catchctl.identification.orchestrate import identify
from catchctl.identification.run_data import RunData
from catchctl.materials import load_catalogue
from catchctl.model.material import DEFAULT_READING
from catchctl.runtime.calibrate import run_excitation
from catchctl.sensing.sensor_model import SensorModel

COARSE = {"lateral_spacing_mm": 4.0, "depth_cells": 6}
DEFAULT = {"lateral_spacing_mm": 2.0, "depth_cells": 12}
MATERIALS = load_catalogue().names()
SOFT = ("nano-foam", "silicone-40a", "silicone-60a")


@functools.cache
def _clean_runs(
    name: str,
    kinds: tuple[str, ...],
    duration: float,
    rate: float,
    grid: str,
    reading: str = DEFAULT_READING,
):
    mat = load_catalogue(reading=reading).get(name)
    cfg = SimulatorConfig(
        field_channel=True,
        frame_rate_hz=rate,
        quantum_n=0.0,
        **(COARSE if grid == "coarse" else DEFAULT),
    )
    station = SimulatedStation(mat, cfg)
    out = []
    for i, kind in enumerate(kinds):
        program = make_program(kind, mat, duration, rate, seed=i)
        out.append((program, run_excitation(station, program)))
    return mat, station, out


def _runs(
    name,
    kinds,
    duration,
    rate,
    grid,
    seed=None,
    noise_n=0.01,
    quantum_n=0.01,
    displacement_noise_mm=0.0,
    reading=DEFAULT_READING,
):
    """RunData of the clean runs, resampled by a noisy sensor when ``seed`` is given."""
    mat, station, clean = _clean_runs(name, tuple(kinds), duration, rate, grid, reading)
    runs = []
    for i, (program, frames) in enumerate(clean):
        if seed is not None:
            rng = np.random.default_rng(seed * 1000 + i)
            sensor = SensorModel(
                station.info.taxels,
                station.grid,
                noise_n=noise_n,
                quantum_n=quantum_n,
                displacement_noise_mm=displacement_noise_mm,
                rate_hz=rate,
                field_channel=True,
            )
            frames = [
                sensor.sample(
                    f.t,
                    f.seq,
                    f.field_phi[-1],
                    f.field_force,
                    f.ee_depth,
                    field_phi=f.field_phi,
                    rng=rng,
                )
                for f in frames
            ]
        runs.append(
            RunData(
                f"{name}-{i}-{program.kind}",
                None,
                program.describe(),
                False,
                frames,
                program.window_start_s,
                station.grid,
                station.info.taxels,
                station.info.channels,
                None,
            )
        )
    return mat, runs


@pytest.mark.parametrize("name", MATERIALS)
def test_noise_free_full_field_within_one_percent_for_every_material(name):
    """PE excitation, the full-field channel with the field's own traction, noise-free.
    The idealised visual channel is sampled at the plant rate (1 kHz): a 60 Hz camera
    cannot follow the metals' 2 ms creep (docs/calibration.md measures 60 Hz too)."""
    mat, runs = _runs(name, ("multisine", "chirp"), 1.5, 1000.0, "coarse")
    ident = identify(runs, mat, "field", "field")
    err = ident.theta / mat.theta.to_array() - 1
    assert np.all(np.abs(err) < 0.01), err
    assert abs(ident.layer_mm / mat.contact_layer_mm - 1) < 0.01  # the contact layer's h
    assert ident.pe.persistent


def _coverage_study(name, reps, duration, grid, channel="field"):
    """Errors and coverage over ``reps`` sensor realisations: θ's four parameters, then
    the contact layer h under the contact-layer reading."""
    true_mat = load_catalogue().get(name)
    true = true_mat.theta.to_array()
    errors, covered = [], []
    for seed in range(reps):
        mat, runs = _runs(
            name,
            ("multisine", "chirp", "step"),
            duration,
            60.0,
            grid,
            seed,
            displacement_noise_mm=0.002 if channel == "face" else 0.0,
        )
        ident = identify(runs, mat, channel, "taxels")
        err = ident.theta / true - 1
        cov = np.abs(ident.theta - true) <= ident.halfwidth
        if true_mat.contact_layer_mm is not None:
            h = true_mat.contact_layer_mm
            err = np.append(err, ident.layer_mm / h - 1)
            cov = np.append(cov, abs(ident.layer_mm - h) <= ident.layer_halfwidth)
        errors.append(err)
        covered.append(cov)
    return np.array(errors), np.mean(covered, axis=0)


# slow: a 20-repetition study (~11 s here), beside its default-grid version; intervals stay
# in the default tier through test_identification_batch's sandwich-coverage test and the
# contact-face calibration of test_calibrate_cli (truth inside its stated interval)
@pytest.mark.slow
def test_realistic_full_field_foam_within_5_percent_and_intervals_cover():
    """0.01 N quantisation, 0.01 N noise, 60 Hz, force from the taxels, full field:
    within 5 %, and each 95 % interval covers the truth in ≥ 90 % of 20 repetitions."""
    errors, coverage = _coverage_study("nano-foam", 20, 3.0, "coarse")
    assert np.abs(errors).max() < 0.05
    assert np.all(coverage >= 0.9), coverage


@pytest.mark.slow
@pytest.mark.parametrize("name", SOFT)
def test_realistic_full_field_soft_materials_default_grid(name):
    errors, coverage = _coverage_study(name, 20, 8.0, "default")
    assert np.abs(errors).max() < 0.05
    assert np.all(coverage >= 0.9), coverage


def test_realistic_contact_face_foam_within_5_percent():
    """The contact face alone (taxel forces and compressions, 0.002 mm displacement
    noise), face-traction reading: all four parameters are identified and within 5 %,
    and it says so. (The contact-layer reading's face channel: test_identification_layer
    and the coverage study below.)"""
    true = load_catalogue(reading="traction").get("nano-foam").theta.to_array()
    mat, runs = _runs(
        "nano-foam",
        ("multisine", "chirp", "step"),
        4.0,
        60.0,
        "coarse",
        0,
        displacement_noise_mm=0.002,
        reading="traction",
    )
    ident = identify(runs, mat, "face")
    assert ident.channel == "face" and ident.layer_mm is None
    assert ident.identified.all()
    assert ident.identifiability.startswith("all four parameters")
    assert np.all(np.abs(ident.theta / true - 1) < 0.05)


@pytest.mark.slow
def test_realistic_contact_face_coverage():
    """The contact face alone under the contact-layer reading, 20 repetitions on the
    coarse grid: each 95 % interval (θ and h, with the traction-model term of
    docs/model.md §8) covers the truth in ≥ 90 %; ε, a1, a2, h within 15 % (λ, which
    only sets the layer's 2 % relaxed share, is not bounded beyond its interval).
    docs/calibration.md §10 has the default grid's study."""
    errors, coverage = _coverage_study("nano-foam", 20, 4.0, "coarse", "face")
    assert np.abs(errors[:, [0, 1, 2, 4]]).max() < 0.15, errors
    assert np.all(coverage >= 0.9), coverage


def test_constant_force_is_not_pe_until_replayed_runs_are_stacked():
    """Face-traction reading: a creep test (held force) leaves f_t ≡ 0 in its window:
    not PE, a2 named. Stacking replayed multisine and chirp runs (the paper's historical
    replay) makes it PE, and the estimate converges."""
    mat, const = _runs("nano-foam", ("constant",), 4.0, 60.0, "coarse", seed=1, reading="traction")
    ident = identify(const, mat, "field", "taxels")
    assert not ident.pe.persistent
    assert not ident.pe.excited[2] and ident.pe.excited[[0, 1, 3]].all()
    from catchctl.identification.verdict import verdict

    ok, lines = verdict(ident, 0.1)
    assert not ok and any("a2 (force-rate gain) is unexcited" in s for s in lines)
    _, others = _runs(
        "nano-foam", ("multisine", "chirp"), 4.0, 60.0, "coarse", seed=2, reading="traction"
    )
    stacked = identify(const + others, mat, "field", "taxels")
    assert stacked.pe.persistent
    ok, _ = verdict(stacked, 0.1)
    assert ok
    err = stacked.theta / mat.theta.to_array() - 1
    assert np.all(np.abs(err) < 0.01), err
    # it converged: θ̂(t) in the last quarter of the window moves less than 1 %
    tail = stacked.history_theta[-len(stacked.history_theta) // 4 :]
    assert np.all(np.ptp(tail, axis=0) / np.abs(mat.theta.to_array()) < 0.01)


def test_contact_layer_creep_run_alone_is_weak_and_replay_makes_it_pe():
    """Contact-layer reading: a held force's creep carries γ = a2/a1, but one 4 s creep
    run determines a2 only to noise level (named unexcited, not trustworthy); stacked
    with replayed multisine and chirp runs it is PE and every interval covers the truth."""
    from catchctl.identification.verdict import verdict

    mat, const = _runs("nano-foam", ("constant",), 4.0, 60.0, "coarse", seed=1)
    ident = identify(const, mat, "field", "taxels")
    ok, lines = verdict(ident, 0.1)
    assert not ok and any("a2 (force-rate gain) is unexcited" in s for s in lines)
    _, others = _runs("nano-foam", ("multisine", "chirp"), 4.0, 60.0, "coarse", seed=2)
    stacked = identify(const + others, mat, "field", "taxels")
    assert stacked.pe.persistent
    true = mat.theta.to_array()
    assert np.all(np.abs(stacked.theta - true) <= stacked.halfwidth)
    assert abs(stacked.layer_mm - mat.contact_layer_mm) <= stacked.layer_halfwidth


def test_online_estimate_ends_within_1p2_of_the_batch_error():
    true = load_catalogue().get("nano-foam").theta.to_array()
    for seed in range(3):
        mat, runs = _runs("nano-foam", ("multisine", "chirp", "step"), 3.0, 60.0, "coarse", seed)
        ident = identify(runs, mat, "field", "taxels")
        online = np.linalg.norm(ident.theta_online / true - 1)
        batch = np.linalg.norm(ident.theta / true - 1)
        assert online <= 1.2 * batch


def _fingertip_calibration(name, preset, seed, duration, channel):
    """One complete simulated calibration on a fingertip preset (its baselines, drift,
    noise, clock jitter and drops drawn from ``seed``), identified with the preset's
    creep and crosstalk inverted."""
    from catchctl.sensing.presets import load_fingertip

    mat = load_catalogue().get(name)
    tip = load_fingertip(preset)
    cfg = SimulatorConfig(fingertip=tip, seed=seed, field_channel=channel == "field", **COARSE)
    station = SimulatedStation(mat, cfg)
    runs = []
    for i, kind in enumerate(("multisine", "chirp", "step")):
        program = make_program(kind, mat, duration, tip.rate_hz, seed=seed + i)
        frames = run_excitation(station, program)
        runs.append(
            RunData(
                f"{name}-{i}-{kind}",
                None,
                program.describe(),
                False,
                frames,
                program.window_start_s,
                station.grid,
                station.info.taxels,
                station.info.channels,
                None,
                threshold_n=tip.threshold_n,
            )
        )
    return mat, identify(runs, mat, channel, "taxels", fingertip=tip)


# slow: 20 complete calibrations (simulation and fit); docs/calibration.md §10 has the
# table for the three soft materials and the contact face's study, which is too slow here
@pytest.mark.slow
def test_realistic_fingertip_full_field_coverage():
    """px6ax-realistic (creep, crosstalk, drift, tare, noise, resolution, saturation,
    latency, jitter, drops), full field from the taxels, nano-foam, 20 seeds: each 95 %
    interval of θ and h covers the simulator's value in ≥ 90 % of the repetitions."""
    covered = []
    for seed in range(20):
        mat, ident = _fingertip_calibration("nano-foam", "px6ax-realistic", seed, 8.0, "field")
        est = np.append(ident.theta, ident.layer_mm)
        half = np.append(ident.halfwidth, ident.layer_halfwidth)
        true = np.append(mat.theta.to_array(), mat.contact_layer_mm)
        covered.append(np.abs(est - true) <= half)
    coverage = np.mean(covered, axis=0)
    assert np.all(coverage >= 0.9), coverage
