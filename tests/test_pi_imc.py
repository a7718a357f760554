"""crident.control.imc_pi_gains: the IMC rule Kc = tau / (K tau_cl) gives a first-order plant under its PI the
closed loop 1 / (tau_cl s + 1) (checked on the closed loop's own polynomials with scipy), and the refusals."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import LinearPlant
from scipy import signal

from crident.control import THESIS_2_137, imc_pi_gains
from crident.errors import InputError


@pytest.mark.parametrize("K,tau,tau_cl", [(2.0, 5.0, 2.5), (-0.7, 12.0, 3.0), (35.0, 1.5, 0.4)])
def test_first_order_closed_loop_is_first_order(K: float, tau: float, tau_cl: float) -> None:
    """Plant K / (tau s + 1), PI Kc (1 + 1 / (tau s)) = Kc (tau s + 1) / (tau s): the closed loop
    L / (1 + L) from the unreduced polynomials has one pole at -1 / tau_cl (the other cancels the plant's), unit
    gain, and the step response 1 - exp(-t / tau_cl)."""
    Kc = imc_pi_gains(np.array([[K]]), tau, tau_cl)
    assert Kc.shape == (1,) and np.sign(Kc[0]) == np.sign(K)
    num_L = np.polymul([Kc[0] * K], [tau, 1.0])
    den_L = np.polymul([tau, 0.0], [tau, 1.0])
    cl = signal.TransferFunction(num_L, np.polyadd(den_L, num_L))
    t = np.linspace(0.0, 6 * tau_cl, 200)
    _, y = signal.step(cl, T=t)
    np.testing.assert_allclose(y, 1.0 - np.exp(-t / tau_cl), atol=1e-9)
    poles = np.sort(np.roots(np.polyadd(den_L, num_L)).real)
    np.testing.assert_allclose(poles, np.sort([-1.0 / tau, -1.0 / tau_cl]), rtol=1e-9)


def test_per_loop_diagonal_of_a_plant() -> None:
    """A 2 x 2 plant: only the diagonal gains count; per-loop tau and tau_cl; the value is tau / (K_ii tau_cl)
    elementwise, and (2.137)'s tau with tau_cl = 2.5 on the thesis' gain (2.133) gives (2.137)'s signs."""
    P = LinearPlant([[[(2.0, 10.0, 0.0)], [(0.5, 8.0, 0.0)]], [[(-1.0, 9.0, 0.0)], [(4.0, 6.0, 0.0)]]])
    Kc = imc_pi_gains(P, [10.0, 6.0], [2.0, 3.0])
    np.testing.assert_allclose(Kc, [10.0 / (2.0 * 2.0), 6.0 / (4.0 * 3.0)], rtol=1e-15)
    K_thesis = np.array([[-35.18, 37.6], [-26.09, 28.55]])
    Kc_t = imc_pi_gains(K_thesis, THESIS_2_137["tau"], 2.5)
    assert np.all(np.sign(Kc_t) == np.sign(THESIS_2_137["Kc"]))
    np.testing.assert_allclose(Kc_t, [5.0 / (-35.18 * 2.5), 5.0 / (28.55 * 2.5)], rtol=1e-15)


@pytest.mark.parametrize("args,match", [
    ((np.array([[0.0, 1.0], [1.0, 2.0]]), 5.0, 2.5), "zero"),
    ((np.ones((2, 3)), 5.0, 2.5), "square"),
    ((np.array([[np.nan]]), 5.0, 2.5), "plant_or_gain"),
    ((np.eye(2), [5.0, 5.0, 5.0], 2.5), "tau"),
    ((np.eye(2), -1.0, 2.5), "tau"),
    ((np.eye(2), 5.0, 0.0), "tau_cl"),
    ((np.eye(2), 5.0, "fast"), "tau_cl"),
])
def test_refusals(args: tuple, match: str) -> None:
    with pytest.raises(InputError, match=match):
        imc_pi_gains(*args)
