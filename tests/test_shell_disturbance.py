"""The disturbance channel of the Shell plants (3.79)/(3.81): seeded simulation, variance, transfer function."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import model0, shell_ch3, shell_ch3_modified

from crident.errors import InputError

T = 4.0  # min, Section 7.1
# (3.79)/(3.81), typed from the thesis: d -> y is [[1.44 e^{-27s}/(40s+1)], [1.83 e^{-15s}/(20s+1)]]
THESIS_DIST = [(1.44, 40.0, 27.0), (1.83, 20.0, 15.0)]


def _step(K: float, tau: float, theta: float, t: np.ndarray) -> np.ndarray:
    """Continuous step response of K e^{-theta s}/(tau s + 1)."""
    return np.where(t > theta, K * (1.0 - np.exp(-(t - theta) / tau)), 0.0)


@pytest.mark.parametrize("make", [shell_ch3, shell_ch3_modified])
def test_channel_transfer_function_is_the_thesis_formula(make) -> None:
    P = make()
    w = np.array([1e-3, 0.01, 0.05, 0.2, 0.7])
    G = P.disturbance.frequency_response(w)
    assert G.shape == (w.size, 2, 1)
    for i, (K, tau, theta) in enumerate(THESIS_DIST):
        expected = K * np.exp(-1j * w * theta) / (1j * w * tau + 1.0)
        np.testing.assert_allclose(G[:, i, 0], expected, rtol=1e-14, atol=0)


def test_seeded_reproducibility_and_decomposition() -> None:
    P = shell_ch3_modified()
    rng = np.random.default_rng(3)
    u = rng.standard_normal((300, 2))
    a = P.simulate_with_disturbance(u, T, 2.0, seed=7)
    b = P.simulate_with_disturbance(u, T, 2.0, seed=7)
    c = P.simulate_with_disturbance(u, T, 2.0, seed=8)
    np.testing.assert_array_equal(a.d, b.d)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.allclose(a.d, c.d)
    assert a.d.shape == (300, 1) and a.y.shape == (300, 2)
    # the same draws as numpy's generator, scaled: d = sqrt(2) * standard normal
    np.testing.assert_allclose(a.d, np.sqrt(2.0) * np.random.default_rng(7).standard_normal((300, 1)), rtol=1e-15)
    np.testing.assert_allclose(a.y_u, P.simulate(u, T)[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.y, a.y_u + a.y_d, rtol=0, atol=1e-12)


def test_disturbance_part_equals_independent_pulse_response_convolution() -> None:
    """y_d is the ZOH-held d through the thesis channel: convolution with the sampled pulse response
    h[k] = S(kT) - S((k-1)T) of the continuous step response S (fractional delays 27/4 and 15/4)."""
    P = shell_ch3()
    N = 200
    r = P.simulate_with_disturbance(np.zeros((N, 2)), T, 2.0, seed=11)
    t = np.arange(N) * T
    for i, (K, tau, theta) in enumerate(THESIS_DIST):
        h = _step(K, tau, theta, t) - _step(K, tau, theta, t - T)
        np.testing.assert_allclose(r.y_d[:, i], np.convolve(r.d[:, 0], h)[:N], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(r.y_u, 0.0)


def test_sample_variance_within_tolerance() -> None:
    """For N i.i.d. normal samples the sample variance has standard deviation sigma^2 sqrt(2/(N-1));
    the test allows 5 of them (a false failure has probability below 1e-6)."""
    P = shell_ch3_modified()
    N = 20000
    sigma_d2 = 2.0
    r = P.simulate_with_disturbance(np.zeros((N, 2)), T, sigma_d2, seed=0)
    tol = 5 * sigma_d2 * np.sqrt(2.0 / (N - 1))
    assert abs(np.var(r.d, ddof=1) - sigma_d2) < tol
    assert abs(np.mean(r.d)) < 5 * np.sqrt(sigma_d2 / N)
    zero = P.simulate_with_disturbance(np.zeros((10, 2)), T, 0.0, seed=0)
    np.testing.assert_array_equal(zero.d, 0.0)
    np.testing.assert_array_equal(zero.y, 0.0)


def test_refusals() -> None:
    with pytest.raises(InputError, match="no disturbance channel"):
        model0().simulate_with_disturbance(np.zeros((5, 2)), T, 1.0, seed=0)
    P = shell_ch3()
    for bad in (-1.0, float("nan"), float("inf"), "2"):
        with pytest.raises(InputError, match="sigma_d2"):
            P.simulate_with_disturbance(np.zeros((5, 2)), T, bad, seed=0)
    with pytest.raises(InputError, match="u must have shape"):
        P.simulate_with_disturbance(np.zeros((5, 3)), T, 1.0, seed=0)
