import pytest
from hypothesis import given
from hypothesis import strategies as st

from indoorpose.solvers.robust import mad, tukey_psi, tukey_rho, tukey_weight


@pytest.mark.parametrize("u, w", [(0.0, 1.0), (0.5, 0.5625), (-0.5, 0.5625), (0.9, 0.0361), (1.0, 0.0), (1.5, 0.0)])
def test_tukey_weight_values_eq25(u, w):
    # eq. 25: (1 - u^2)^2 inside, 0 outside
    assert tukey_weight(u) == pytest.approx(w, abs=1e-12)


def test_rho_eq23_and_bounds():
    assert tukey_rho(0.0) == 0.0
    assert tukey_rho(1.0) == pytest.approx(1 / 6)
    assert tukey_rho(7.0) == pytest.approx(1 / 6)
    assert tukey_rho(0.5) == pytest.approx((1 - (1 - 0.25) ** 3) / 6)


@given(st.floats(-0.99, 0.99))
def test_psi_is_derivative_of_rho_and_weight_is_psi_over_u(u):
    h = 1e-6
    assert tukey_psi(u) == pytest.approx((tukey_rho(u + h) - tukey_rho(u - h)) / (2 * h), abs=1e-7)
    if abs(u) > 1e-3:
        assert tukey_weight(u) == pytest.approx(tukey_psi(u) / u, rel=1e-9)


def test_mad_is_median_of_absolute_values():
    assert mad([1.0, -2.0, 3.0, -10.0, 0.5]) == 2.0
    with pytest.raises(ValueError):
        mad([])
