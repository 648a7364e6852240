"""The material library, the mapping to θ, and user material files."""

from __future__ import annotations

import math

import pytest

from catchctl.errors import MaterialError
from catchctl.materials import load_catalogue, resolve_material
from catchctl.model.material import (
    FREE_FACE_LAG,
    Mechanics,
    face_stiffness,
    theta_from_mechanics,
)
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import SphereTip

PAPER_MATERIALS = [
    "silicone-40a",
    "silicone-60a",
    "nano-foam",
    "aluminum",
    "steel",
    "ceramic-plate",
    "glass-tube",
    "thin-porcelain",
]
SOFT = ["silicone-40a", "silicone-60a", "nano-foam"]
FRAGILE = ["ceramic-plate", "glass-tube", "thin-porcelain"]


def test_library_has_every_material_of_tables_one_and_two(catalogue):
    assert catalogue.names() == PAPER_MATERIALS


def test_table_one_moduli_are_the_papers(catalogue):
    """E and ν as printed in Table I (reference/table1_materials.csv)."""
    expected = {"silicone-40a": (1.8, 0.48), "silicone-60a": (3.5, 0.47), "nano-foam": (0.5, 0.2)}
    for name, (e, nu) in expected.items():
        mech = catalogue.get(name).mechanics
        assert (mech.youngs_modulus_mpa, mech.poisson) == (e, nu)
    assert catalogue.get("steel").mechanics.youngs_modulus_mpa == 210e3
    assert catalogue.get("aluminum").mechanics.youngs_modulus_mpa == 69.5e3


@pytest.mark.parametrize("alias", ["foam", "Nano_Foam", "nanofoam", "nano"])
def test_short_names(alias, catalogue):
    assert catalogue.get(alias).name == "nano-foam"


def test_unknown_material_lists_the_known_ones(catalogue):
    with pytest.raises(MaterialError) as exc:
        catalogue.get("jelly")
    for name in PAPER_MATERIALS:
        assert name in str(exc.value)


def test_traction_mapping_reproduces_the_layer_stiffness():
    """Traction reading: β ε α coth(αδ) = E* α coth(αδ): E*/δ thin, E*/ℓ thick."""
    e, nu = 2.0, 0.3
    estar = e / (1 - nu**2)
    mech_thin = Mechanics(0.3, 0.5, 0.5, youngs_modulus_mpa=e, poisson=nu)
    thin, layer = theta_from_mechanics(mech_thin, 5.0, "traction")
    assert layer is None
    assert face_stiffness(thin, 0.5) == pytest.approx(estar / 0.5, rel=0.01)
    mech = Mechanics(0.3, 0.5, 200.0, youngs_modulus_mpa=e, poisson=nu)
    thick, _ = theta_from_mechanics(mech, 5.0, "traction")
    assert face_stiffness(thick, 200.0) == pytest.approx(estar / mech.decay_length, rel=1e-9)
    assert thick.gamma == pytest.approx(0.3)
    assert -1 / thick.lam == pytest.approx(0.6)


def _static_depth_for(material, force_n):
    """Depth at which a 13 mm sphere presses ``force_n`` statically (bisection)."""
    plant = ViscoelasticPlant(material.sample.grid(), material.theta, 1e6, "backward-euler")
    lo, hi = 0.0, material.limits.max_depth_mm
    plant.step_indent(hi, SphereTip(13.0))
    if plant.resultant_force() < force_n:
        return math.inf
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        plant.step_indent(mid, SphereTip(13.0))
        lo, hi = (mid, hi) if plant.resultant_force() < force_n else (lo, mid)
    return hi


@pytest.mark.parametrize("name", SOFT + FRAGILE)
def test_target_force_is_reachable_within_the_safe_depth(name, catalogue):
    """Each material sits in the paper's operating range (forces of 5–15 N)."""
    material = catalogue.get(name)
    assert 3.0 <= material.limits.target_force_n <= 15.0
    depth = _static_depth_for(material, material.limits.target_force_n)
    assert depth < 0.8 * material.limits.max_depth_mm
    if name in FRAGILE:
        assert depth < 0.3  # well under a millimetre


def test_foam_is_the_deep_one(catalogue):
    assert catalogue.get("foam").limits.max_depth_mm == 20.0
    assert all(catalogue.get(n).limits.max_depth_mm <= 1.0 for n in FRAGILE)


def test_user_material_with_theta_or_mechanics(tmp_path):
    f = tmp_path / "gel.toml"
    f.write_text(
        'name = "gel"\n'
        "theta = { epsilon = 50.0, a1 = 20.0, a2 = 4.0, lambda = -1.5 }\n"
        'sample = { cross_section = "disk", diameter_mm = 30.0, thickness_mm = 10.0 }\n'
        "limits = { max_force_n = 12.0, max_depth_mm = 3.0 }\n"
    )
    gel = resolve_material(str(f))
    assert gel.theta.a2 == 4.0 and gel.sample.cross_section == "disk"
    assert gel.limits.target_force_n == 6.0
    g = tmp_path / "lab.toml"
    g.write_text(
        "[materials.rubber]\n"
        "mechanics = { youngs_modulus_mpa = 2.0, poisson = 0.45, loss_factor = 0.2 }\n"
        'sample = { cross_section = "rectangle", width_mm = 30, height_mm = 30, '
        "thickness_mm = 15 }\n"
        "limits = { max_force_n = 20.0, max_depth_mm = 3.0, target_force_n = 8.0 }\n"
    )
    rubber = load_catalogue([g]).get("rubber")
    # tan δ = ω τ of a Maxwell element at 1 Hz; the layer's lag is τ less the free face's
    # share (docs/model.md §5, line 3)
    tau = 0.2 / (2 * math.pi)
    assert rubber.mechanics.relaxation_time_s == pytest.approx(tau)
    assert rubber.theta.gamma == pytest.approx(tau / FREE_FACE_LAG)
    traction = load_catalogue([g], reading="traction").get("rubber")
    assert traction.theta.gamma == pytest.approx(tau)  # the superseded mapping: γ = τ


@pytest.mark.parametrize(
    ("mechanics", "message"),
    [
        ("youngs_modulus_mpa = 2.0, poisson = 0.5, relaxation_time_s = 0.2", "Poisson"),
        ("youngs_modulus_mpa = -2.0, poisson = 0.3, relaxation_time_s = 0.2", "Young"),
        ("youngs_modulus_mpa = 2.0, poisson = 0.3", "relaxation_time_s"),
        ("youngs_modulus_mpa = 2.0, poisson = 0.3, relaxation_time_s = 0.2, x = 1", "unknown"),
    ],
)
def test_bad_user_materials_are_refused_with_the_reason(tmp_path, mechanics, message):
    f = tmp_path / "bad.toml"
    f.write_text(
        'name = "bad"\n'
        f"mechanics = {{ {mechanics} }}\n"
        'sample = { cross_section = "rectangle", width_mm = 30, height_mm = 30, '
        "thickness_mm = 15 }\n"
        "limits = { max_force_n = 20.0, max_depth_mm = 3.0 }\n"
    )
    with pytest.raises(MaterialError, match=message) as exc:
        resolve_material(str(f))
    assert str(f) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_non_positive_thickness_is_refused(tmp_path):
    f = tmp_path / "flat.toml"
    f.write_text(
        'name = "flat"\n'
        "theta = { epsilon = 50.0, a1 = 20.0, a2 = 4.0, lambda = -1.5 }\n"
        'sample = { cross_section = "rectangle", width_mm = 30, height_mm = 30, '
        "thickness_mm = 0 }\n"
        "limits = { max_force_n = 12.0, max_depth_mm = 3.0 }\n"
    )
    with pytest.raises(MaterialError, match="thickness"):
        resolve_material(str(f))


def test_contact_layer_mapping_gives_the_boussinesq_modulus_and_the_layer():
    """Contact layer: β ε = E*/2 (the scalar half-space's compliance is Boussinesq's),
    and h solves (k h + K)/(β h/γ + K) = E∞/E0 at the reference contact."""
    from catchctl.model.material import contact_stiffness

    e, nu, force = 2.0, 0.3, 10.0
    estar = e / (1 - nu**2)
    mech = Mechanics(0.3, 0.5, 20.0, youngs_modulus_mpa=e, poisson=nu)
    theta, layer = theta_from_mechanics(mech, force, "contact-layer")
    assert theta.beta * theta.epsilon == pytest.approx(estar / 2, rel=1e-12)
    a = (3 * force * 13.0 / (4 * estar)) ** (1 / 3)
    k_ref = contact_stiffness(estar, a)
    k = -theta.lam * theta.beta
    ratio = (k * layer + k_ref) / (theta.beta * layer / theta.gamma + k_ref)
    assert ratio == pytest.approx(0.5, rel=1e-12)


def test_contact_layer_material_files_are_checked(tmp_path):
    """A θ whose layer cannot relax (−λγ ≥ 1), a bad layer, a layer beside mechanics."""
    base = (
        'name = "gel"\nsample = { cross_section = "rectangle", width_mm = 40.0, '
        "height_mm = 40.0, thickness_mm = 10.0 }\nlimits = { max_force_n = 10.0, "
        "max_depth_mm = 2.0 }\n"
    )
    cases = {
        "theta = { epsilon = 10.0, a1 = 1.0, a2 = 2.0, lambda = -1.0 }\n": "beta/k > gamma",
        "theta = { epsilon = 10.0, a1 = 1.0, a2 = 0.5, lambda = -1.0 }\n"
        "contact_layer_mm = -1.0\n": "contact_layer_mm",
        "mechanics = { youngs_modulus_mpa = 1.0, poisson = 0.3, relaxation_time_s = 0.3 }\n"
        "contact_layer_mm = 3.0\n": "contact_layer_mm",
    }
    for i, (body, expected) in enumerate(cases.items()):
        path = tmp_path / f"gel{i}.toml"
        path.write_text(base + body)
        with pytest.raises(MaterialError) as exc:
            resolve_material(str(path), reading="contact-layer")
        assert expected in str(exc.value) and str(path) in str(exc.value)
