"""The plant's static flat punch against a finite-element linear-elasticity reference.

The reference is ``tests/data/fe_flat_punch.csv``, made by ``bench/fe_flat_punch.py``
(scikit-fem, P2 tetrahedra, the same finite block bonded at the bottom, a rigid
frictionless punch; the header of the CSV says how and when). This test only reads the
table, it never runs scikit-fem.

* the plant's F/d (1 mm lateral grid, one depth cell per mm) is within 15 % of the FE
  F/d of the block with traction-free sides, for the three soft library materials and
  R = 4 and 6 mm;
* the table itself is checked against Boussinesq's half-space ``F = 2 a E* d``: a bonded
  finite layer is stiffer than the half-space, more so for a wider punch (larger a/δ)
  and for a less compressible material, and the foam's thick block with the small punch
  (a/δ = 0.13, ν = 0.2) stays close to the half-space; clamping the sides can only
  stiffen the block.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from catchctl.materials import load_catalogue
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import FlatTip

__all__: list[str] = []

TABLE = Path(__file__).parent / "data" / "fe_flat_punch.csv"
SOFT = ["silicone-40a", "silicone-60a", "nano-foam"]
RADII = [4.0, 6.0]
DEPTH_MM = 0.5


def _fe_table() -> dict[tuple[str, float, str], dict[str, float]]:
    """The FE rows keyed by (material, radius, lateral condition)."""
    with TABLE.open(encoding="utf-8") as fh:
        rows = csv.DictReader(line for line in fh if not line.startswith("#"))
        out = {}
        for row in rows:
            key = (row["material"], float(row["radius_mm"]), row["lateral"])
            out[key] = {k: float(v) for k, v in row.items() if k not in ("material", "lateral")}
    return out


@pytest.fixture(scope="module")
def fe() -> dict[tuple[str, float, str], dict[str, float]]:
    """The FE reference table."""
    return _fe_table()


@pytest.fixture(scope="module")
def layered():
    """The library mapped for the contact-layer reading."""
    return load_catalogue(reading="contact-layer")


@pytest.fixture(scope="module")
def plant_force_per_depth(layered) -> dict[tuple[str, float], float]:
    """The static plant's F/d (N/mm) per material and punch radius, 1 mm grid."""
    out = {}
    for name in SOFT:
        m = layered.get(name)
        grid = m.sample.grid(lateral_spacing_mm=1.0, depth_cells=int(m.sample.thickness_mm))
        static = ViscoelasticPlant(grid, m.theta, 1.0, "static", m.contact_layer_mm)
        for radius in RADII:
            static.step_indent(DEPTH_MM, FlatTip(radius_mm=radius))
            out[name, radius] = static.resultant_force() / DEPTH_MM
    return out


@pytest.mark.parametrize("radius", RADII)
@pytest.mark.parametrize("name", SOFT)
def test_static_flat_punch_matches_finite_elements(name, radius, fe, plant_force_per_depth):
    """Plant F/d within 15 % of the FE F/d of the same block (traction-free sides)."""
    ref = fe[name, radius, "free"]["f_per_d_n_mm"]
    got = plant_force_per_depth[name, radius]
    assert got == pytest.approx(ref, rel=0.15), (name, radius, got, ref)


@pytest.mark.parametrize("name", SOFT)
def test_fe_table_against_boussinesq(name, fe, layered):
    """The FE table is at least Boussinesq's 2aE*, approaching it as a/δ gets small."""
    estar = layered.get(name).mechanics.indentation_modulus
    excess = {}
    for radius in RADII:
        row = fe[name, radius, "free"]
        # converged: the last rim refinement moved F/d by less than 2 %
        assert row["rel_change"] < 0.02, (name, radius, row["rel_change"])
        half_space = 2.0 * radius * estar
        # the bonded bottom can only stiffen the half-space (more constraint, more energy)
        assert row["f_per_d_n_mm"] >= half_space, (name, radius)
        excess[radius] = row["f_per_d_n_mm"] / half_space - 1.0
        clamped = fe.get((name, radius, "clamped"))
        if clamped is not None:
            assert clamped["f_per_d_n_mm"] >= row["f_per_d_n_mm"] * (1 - 1e-6), (name, radius)
    # the finite-thickness excess grows with a/δ
    assert excess[4.0] < excess[6.0], (name, excess)


def test_fe_table_thick_compressible_block_is_near_half_space(fe, layered):
    """Foam (ν = 0.2), 30 mm block, R = 4 mm: within 12 % of 2aE*; silicone much stiffer.

    At a/δ = 0.13 a compressible bonded layer is only a little stiffer than the
    half-space, while a nearly incompressible one (ν = 0.48, a/δ = 0.2) is confined by the
    bond and markedly stiffer: the FE must show both.
    """
    foam = fe["nano-foam", 4.0, "free"]["f_per_d_n_mm"]
    foam_hs = 2.0 * 4.0 * layered.get("nano-foam").mechanics.indentation_modulus
    assert foam == pytest.approx(foam_hs, rel=0.12)
    sil = fe["silicone-40a", 4.0, "free"]["f_per_d_n_mm"]
    sil_hs = 2.0 * 4.0 * layered.get("silicone-40a").mechanics.indentation_modulus
    assert sil / sil_hs > foam / foam_hs
