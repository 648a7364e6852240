"""θ is one type: its array and its named form convert both ways (issue 12)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catchctl.errors import MaterialError
from catchctl.materials import load_catalogue
from catchctl.model.material import Theta

positive = st.floats(1e-6, 1e6)
thetas = st.builds(Theta, positive, positive, st.floats(0.0, 1e6), st.floats(-1e6, -1e-6))


@given(thetas)
def test_array_and_dict_round_trip(theta):
    assert Theta.from_array(theta.to_array()) == theta
    assert Theta.from_dict(theta.to_dict()) == theta
    assert list(theta.to_dict()) == list(Theta.NAMES)
    assert theta.to_dict() == Theta.named(theta.to_array())


def test_the_library_uses_the_same_order():
    catalogue = load_catalogue()
    for name in catalogue.names():
        th = catalogue.get(name).theta
        assert th.to_dict() == {"epsilon": th.epsilon, "a1": th.a1, "a2": th.a2, "lambda": th.lam}


def test_named_labels_what_is_not_a_valid_theta():
    named = Theta.named([1.0, -2.0, -3.0, 4.0])
    assert named == {"epsilon": 1.0, "a1": -2.0, "a2": -3.0, "lambda": 4.0}
    with pytest.raises(ValueError, match="4 entries"):
        Theta.named(np.ones(5))


def test_bad_values_are_material_errors():
    with pytest.raises(MaterialError, match="4 values"):
        Theta.from_array([1.0, 2.0, 3.0])
    with pytest.raises(MaterialError, match="lambda"):
        Theta.from_dict({"epsilon": 1.0, "a1": 1.0, "a2": 0.0})
    with pytest.raises(MaterialError, match="lambda must be < 0"):
        Theta.from_array([1.0, 1.0, 0.0, 0.5])
