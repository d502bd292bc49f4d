import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stribeck.core.errors import ParameterError
from stribeck.core.friction import CoulombViscous, Tustin
from stribeck.core.params import NOMINAL_FRICTION
from stribeck.core.rig import friction_A

F = NOMINAL_FRICTION
speeds = st.floats(min_value=1e-9, max_value=100.0, allow_nan=False)


@given(speeds)
def test_tustin_is_odd(w):
    assert F.force_A(-w) == -F.force_A(w)
    assert friction_A(-w, F.kernel_params()) == -friction_A(w, F.kernel_params())


@given(st.floats(min_value=-50, max_value=50, allow_nan=False))
def test_compiled_and_numpy_curves_agree(w):
    assert friction_A(w, F.kernel_params()) == pytest.approx(float(F.force_A(w)), rel=1e-15, abs=1e-18)


@pytest.mark.parametrize(
    ("omega", "expected"),
    [
        (1e-12, 0.110),  # static level at 0+
        (0.32, 0.092 + 0.018 * math.exp(-1) + 0.00123 * 0.32),  # at the Stribeck velocity
        (10.0, 0.092 + 0.00123 * 10.0),  # Stribeck term gone, Coulomb + viscous
        (-2.0, -(0.092 + 0.018 * math.exp(-((2 / 0.32) ** 2))) - 0.00246),
    ],
)
def test_tustin_values(omega, expected):
    assert float(F.force_A(omega)) == pytest.approx(expected, rel=1e-12)


def test_zero_at_rest_and_breakaway_levels():
    assert float(F.force_A(0.0)) == 0.0
    assert F.breakaway_A(+1) == F.breakaway_A(-1) == 0.110


def test_coulomb_viscous_is_a_family_member():
    cv = CoulombViscous(0.1, 0.08, 0.002, 0.001)
    w = np.array([-3.0, -0.1, 0.1, 3.0])
    assert np.allclose(cv.force_A(w), [-0.08 - 0.003, -0.08 - 0.0001, 0.1 + 0.0002, 0.1 + 0.006])
    assert cv.breakaway_A(-1) == 0.08


@pytest.mark.parametrize("bad", [dict(F_S_A=float("nan")), dict(omega_s_rps=0.0), dict(F_v_A_per_rps=-1.0)])
def test_bad_friction_parameters_are_refused(bad):
    kw = dict(F_S_A=0.11, F_C_A=0.092, omega_s_rps=0.32, F_v_A_per_rps=0.00123) | bad
    with pytest.raises(ParameterError):
        Tustin(**kw)


@given(st.lists(st.floats(min_value=-20, max_value=20, allow_nan=False), min_size=1, max_size=50))
def test_static_friction_never_injects_energy(ws):
    w = np.array(ws)
    assert np.all(F.force_A(w) * w >= 0.0)
