"""Von Mises basis (paper Eq. 5-6): normalisation, periodicity in value and derivative, the analytic
derivative against central finite differences, and clear errors for bad N / h."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hexo_motion.core.basis import VonMisesBasis

num_basis = st.integers(min_value=1, max_value=40)
widths = st.floats(min_value=1e-3, max_value=10.0, allow_nan=False)
phases = st.lists(st.floats(min_value=-3.0, max_value=3.0, allow_nan=False), min_size=1, max_size=20)
# Fixed examples (derandomized, no example database), so a run is reproducible and fast.
CORE = settings(max_examples=60, deadline=None, derandomize=True, database=None)


@CORE
@given(num_basis, widths, phases)
def test_rows_are_normalised_and_nonnegative(n, h, z):
    phi, dphi = VonMisesBasis(n, h).values_and_derivatives(np.array(z))
    assert phi.shape == dphi.shape == (len(z), n)
    assert np.all(np.isfinite(phi)) and np.all(np.isfinite(dphi))
    assert np.all(phi >= 0.0)
    np.testing.assert_allclose(phi.sum(axis=-1), 1.0, atol=1e-12)
    # d/dz of a constant (sum of phi = 1) is 0
    np.testing.assert_allclose(dphi.sum(axis=-1), 0.0, atol=1e-9 * (1.0 + np.abs(dphi).max()))


@CORE
@given(num_basis, st.floats(min_value=0.02, max_value=10.0), phases, st.integers(-3, 3))
def test_periodic_in_value_and_derivative(n, h, z, k):
    basis = VonMisesBasis(n, h)
    z = np.array(z)
    phi0, dphi0 = basis.values_and_derivatives(z)
    phi1, dphi1 = basis.values_and_derivatives(z + k)
    np.testing.assert_allclose(phi1, phi0, atol=1e-9)
    np.testing.assert_allclose(dphi1, dphi0, atol=1e-9 * (1.0 + np.abs(dphi0).max()))


@CORE
@given(num_basis, st.floats(min_value=0.05, max_value=5.0), phases)
def test_derivative_matches_central_finite_differences(n, h, z):
    basis = VonMisesBasis(n, h)
    z = np.array(z)
    step = 1e-6
    fd = (basis.values(z + step) - basis.values(z - step)) / (2.0 * step)
    analytic = basis.derivatives(z)
    # truncation error ~ step^2 * d3phi/dz3 ~ step^2 (2 pi / h)^3, plus rounding ~ eps / step
    tol = 1e-6 + step ** 2 * (2 * np.pi / h) ** 3 * 10 + 1e-9 * np.abs(analytic).max()
    np.testing.assert_allclose(analytic, fd, atol=tol)


def test_hand_computed_values_two_bumps():
    # N = 2, centres 0 and 1/2, h = 1: phi_0(0) = e^1 / (e^1 + e^-1)
    phi, dphi = VonMisesBasis(2, 1.0).values_and_derivatives(np.array([0.0, 0.25]))
    e = np.e
    np.testing.assert_allclose(phi[0], [e / (e + 1 / e), (1 / e) / (e + 1 / e)], rtol=1e-12)
    np.testing.assert_allclose(phi[1], [0.5, 0.5], rtol=1e-12)
    # at z = 1/4: d/dz phi_0 = phi_0 phi_1 (g_0 - g_1), g_i = -2 pi sin(2 pi (z - c_i)) / h
    np.testing.assert_allclose(dphi[1, 0], 0.25 * (-2 * np.pi - 2 * np.pi), rtol=1e-12)
    np.testing.assert_allclose(VonMisesBasis(4, 0.5).centers, [0.0, 0.25, 0.5, 0.75])


def test_very_narrow_width_stays_finite():
    phi, dphi = VonMisesBasis(10, 1e-6).values_and_derivatives(np.linspace(0, 1, 33))
    assert np.all(np.isfinite(phi)) and np.all(np.isfinite(dphi))
    np.testing.assert_allclose(phi.sum(axis=-1), 1.0)


@pytest.mark.parametrize("n", [0, -1, 2.5])
def test_bad_num_basis_is_rejected(n):
    with pytest.raises(ValueError, match="num_basis"):
        VonMisesBasis(n, 0.25)


@pytest.mark.parametrize("h", [0.0, -0.1, float("nan"), float("inf")])
def test_bad_width_is_rejected(h):
    with pytest.raises(ValueError, match="width"):
        VonMisesBasis(10, h)
