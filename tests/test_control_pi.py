"""crident.control.pi and LinearController: against pi_with_decoupler, scipy's cont2discrete, python-control's
frequency response and the DFT of a simulated periodic steady state."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig
from crident.formulations.controllers import DiscretePI, StaticGain, pi_with_decoupler
from crident.plants import model0, shell_fractionator
from hypothesis import given, settings
from hypothesis import strategies as st

from crident.control import THESIS_2_137, LinearController, continuous_pi, pi_controller
from crident.errors import InputError

control = pytest.importorskip("control")

T = 15.0
IDX = np.array([1, 2, 3, 7, 11, 29])
NS = 60


def random_controller(seed: int, n: int, m: int, p: int, rho: float = 0.8) -> LinearController:
    """A stable random 2-DOF controller (spectral radius ``rho``)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    if n:
        A *= rho / max(np.abs(np.linalg.eigvals(A)).max(), 1e-12)
    return LinearController(A, rng.standard_normal((n, 2 * p)), rng.standard_normal((m, n)),
                            rng.standard_normal((m, 2 * p)), T, name="random")


def test_pi_controller_is_pi_with_decoupler_2_132() -> None:
    P = model0()
    C = pi_controller(P)
    pi, D = pi_with_decoupler(P)
    assert C.is_one_dof and (C.n, C.m, C.p) == (2, 2, 2)
    want = D.line_response(IDX, NS, T) @ pi.line_response(IDX, NS, T)
    np.testing.assert_allclose(C.line_response(IDX, NS, T), want, rtol=1e-12, atol=1e-15)
    Kr, Ky = C.loop_responses(IDX, NS, T)
    np.testing.assert_array_equal(Kr, Ky)  # 1-DOF: K_r = K_y = C
    # the thesis' numbers: Kc_ii = (1 - exp(-15/25)) / k_ii, zeros exp(-15/75), integrators at z = 1
    np.testing.assert_allclose(C.poles(), [1.0, 1.0], atol=0)
    # from a model object with only gain(), and from the gain matrix itself: the same controller
    class Model:
        def gain(self) -> np.ndarray:
            return P.gain()

    for source in (Model(), P.gain(), P.gain().tolist()):
        np.testing.assert_array_equal(pi_controller(source).state_space()[2], C.state_space()[2])
    # without decoupler: the diagonal PI
    C0 = pi_controller(P, decouple=False)
    np.testing.assert_allclose(C0.line_response(IDX, NS, T), pi.line_response(IDX, NS, T), rtol=1e-13, atol=1e-16)


def test_discrete_pi_state_space_is_its_difference_equation() -> None:
    """u(k) = u(k-1) + Kc (e(k) - a e(k-1)) from step(), the PI's own line_response from the state space."""
    pi = DiscretePI([0.3, -0.7], [75.0, 40.0], T)
    L = pi.as_linear_controller()
    np.testing.assert_allclose(L.line_response(IDX, NS, T), pi.line_response(IDX, NS, T), rtol=1e-13, atol=1e-16)
    rng = np.random.default_rng(3)
    r, y = rng.standard_normal((50, 2)), rng.standard_normal((50, 2))
    L.reset()
    u = np.array([L.step(r[k], y[k]) for k in range(50)])
    e = r - y
    u_ref = np.zeros_like(u)
    for k in range(50):
        prev_u, prev_e = (u_ref[k - 1], e[k - 1]) if k else (0.0, 0.0)
        u_ref[k] = prev_u + pi.Kc * (e[k] - pi.a * prev_e)
    np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-13)
    L.reset()  # reset: the same run again
    np.testing.assert_array_equal(np.array([L.step(r[k], y[k]) for k in range(50)]), u)


def test_static_gain_composes() -> None:
    P = model0()
    pi, D = pi_with_decoupler(P)
    a = D @ pi
    b = D @ pi.as_linear_controller()
    c = pi.as_linear_controller(D)
    for other in (b, c):
        for M1, M2 in zip(a.state_space(), other.state_space(), strict=True):
            np.testing.assert_array_equal(M1, M2)
    np.testing.assert_allclose((D @ D).K, D.K @ D.K, rtol=1e-15)
    np.testing.assert_allclose(a.series(2 * np.eye(2)).line_response(IDX, NS, T),
                               2 * a.line_response(IDX, NS, T), rtol=1e-14)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 5), m=st.integers(1, 3), p=st.integers(1, 3))
def test_loop_responses_equal_python_control(seed: int, n: int, m: int, p: int) -> None:
    """K(z) = C (zI - A)^-1 B + D: python-control's evaluation of the same state space at z = exp(j 2 pi i/Ns)."""
    K = random_controller(seed, n, m, p)
    Kr, Ky = K.loop_responses(IDX, NS, T)
    sys = control.ss(K.A, K.B, K.C, K.D, T) if n else control.ss([], [], [], K.D, T)
    z = np.exp(2j * np.pi * IDX / NS)
    G = np.moveaxis(np.asarray(sys(z)).reshape(m, 2 * p, z.size), -1, 0)
    np.testing.assert_allclose(Kr, G[:, :, :p], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(Ky, -G[:, :, p:], rtol=1e-10, atol=1e-10)
    if not K.is_one_dof:
        with pytest.raises(InputError, match="2-DOF"):
            K.line_response(IDX, NS, T)


def test_loop_responses_equal_dft_of_simulated_periodic_steady_state() -> None:
    """Drive step() with periodic r and y until the transient is gone (rho^k < 1e-30); the DFT of u over one
    period equals K_r R - K_y Y on every line."""
    K = random_controller(7, 4, 2, 3, rho=0.5)
    Ns, lines = 32, np.arange(1, 16)
    rng = np.random.default_rng(11)
    r, y = rng.standard_normal((Ns, 3)), rng.standard_normal((Ns, 3))
    r -= r.mean(axis=0)
    y -= y.mean(axis=0)
    K.reset()
    periods = 8
    u = np.array([K.step(r[k % Ns], y[k % Ns]) for k in range(periods * Ns)])[-Ns:]
    U, R, Y = (np.fft.fft(x, axis=0)[lines] for x in (u, r, y))
    Kr, Ky = K.loop_responses(lines, Ns, T)
    want = np.einsum("lij,lj->li", Kr, R) - np.einsum("lij,lj->li", Ky, Y)
    np.testing.assert_allclose(U, want, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("method, scipy_method", [("zoh", "zoh"), ("tustin", "bilinear")])
def test_continuous_pi_2_137_against_scipy_cont2discrete(method: str, scipy_method: str) -> None:
    Kc, tau, Ts = THESIS_2_137["Kc"], THESIS_2_137["tau"], THESIS_2_137["T"]
    C = continuous_pi(Kc, tau, Ts, method=method)
    assert C.is_one_dof
    z = np.exp(2j * np.pi * IDX / NS)
    K = C.frequency_response(2 * np.pi * IDX / (NS * Ts))[:, :, :2]
    for i in range(2):
        cont = (np.zeros((1, 1)), np.ones((1, 1)), np.full((1, 1), Kc[i] / tau[i]), np.full((1, 1), Kc[i]))
        Ad, Bd, Cd, Dd, _ = sig.cont2discrete(cont, Ts, method=scipy_method)
        want = (Cd @ np.linalg.solve(z[:, None, None] * np.eye(1) - Ad, np.broadcast_to(Bd, (z.size, 1, 1))) + Dd)
        np.testing.assert_allclose(K[:, i, i], want[:, 0, 0], rtol=1e-12)
        np.testing.assert_allclose(K[:, i, 1 - i], 0.0, atol=0)
    # the integral action at low frequency: Im C(e^{jwT}) -> Kc / (tau w) as w T -> 0 (the real part of the
    # ZOH form differs by the half-sample Kc T / (2 tau), Tustin's by O((w T)^2))
    w = 1e-5
    Kl = C.frequency_response(np.array([w]))[0, 0, 0]
    assert Kl.imag == pytest.approx(-Kc[0] / (tau[0] * w), rel=1e-8)
    want_re = Kc[0] * (1 - Ts / (2 * tau[0])) if method == "zoh" else Kc[0]
    assert Kl.real == pytest.approx(want_re, rel=1e-6)
    # a decoupler after it
    Dm = np.array([[1.0, 0.5], [0.0, 1.0]])
    wl = 2 * np.pi * IDX / (NS * Ts)
    np.testing.assert_allclose(continuous_pi(Kc, tau, Ts, method=method, decoupler=Dm).frequency_response(wl),
                               Dm @ C.frequency_response(wl), rtol=1e-13)


# ----------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("kwargs, match", [
    ({"plant_or_gain": shell_fractionator().gain()[:, :1]}, "plant_or_gain must be square"),
    ({"plant_or_gain": np.ones((2, 3))}, "plant_or_gain must be square"),
    ({"plant_or_gain": [[1.0, 2.0], [2.0, 4.0]]}, "plant_or_gain: the steady-state gain is singular"),
    ({"plant_or_gain": [[0.0, 1.0], [1.0, 1.0]]}, "k_ii is zero"),
    ({"plant_or_gain": "model0"}, "plant_or_gain"),
    ({"tau": 0.0}, "tau must be finite and > 0"),
    ({"tau": -75.0}, "tau must be finite and > 0"),
    ({"tau": [75.0, 75.0, 75.0]}, "tau must be a number or have 2 entries"),
    ({"lam": 0.0}, "lam must be > 0"),
    ({"lam": -25.0}, "lam must be > 0"),
    ({"T": 0.0}, "T must be > 0"),
    ({"T": float("nan")}, "T must be finite"),
])
def test_pi_controller_refusals(kwargs: dict, match: str) -> None:
    args = {"plant_or_gain": model0(), **kwargs}
    with pytest.raises(InputError, match=match):
        pi_controller(**args)


@pytest.mark.parametrize("kwargs, match", [
    ({"tau": 0.0}, "tau must be finite and > 0"),
    ({"tau": [5.0, 5.0, 5.0]}, "tau must be finite and > 0, one per gain"),
    ({"T": -2.0}, "T must be > 0"),
    ({"Kc": [np.inf, 1.0]}, "Kc must be a finite vector"),
    ({"method": "euler"}, "method must be 'zoh' or 'tustin'"),
])
def test_continuous_pi_refusals(kwargs: dict, match: str) -> None:
    args = {"Kc": THESIS_2_137["Kc"], "tau": 5.0, "T": 2.0, **kwargs}
    with pytest.raises(InputError, match=match):
        continuous_pi(**args)


def test_linear_controller_refusals() -> None:
    with pytest.raises(InputError, match="D must have shape"):
        LinearController(np.eye(1), np.ones((1, 3)), np.ones((1, 1)), np.ones((1, 3)), T)
    with pytest.raises(InputError, match="B must have shape"):
        LinearController(np.eye(2), np.ones((2, 3)), np.ones((1, 2)), np.ones((1, 2)), T)
    with pytest.raises(InputError, match="C must have shape"):
        LinearController(np.eye(2), np.ones((2, 2)), np.ones((1, 3)), np.ones((1, 2)), T)
    with pytest.raises(InputError, match="A must be a square"):
        LinearController(np.ones(3), np.ones((3, 2)), np.ones((1, 3)), np.ones((1, 2)), T)
    with pytest.raises(InputError, match="A must contain only finite"):
        LinearController([[np.nan]], np.ones((1, 2)), np.ones((1, 1)), np.ones((1, 2)), T)
    with pytest.raises(InputError, match="T must be > 0"):
        LinearController(np.eye(1), np.ones((1, 2)), np.ones((1, 1)), np.ones((1, 2)), 0.0)
    C = pi_controller(model0())
    with pytest.raises(InputError, match="sampled at T = 15"):
        C.loop_responses(IDX, NS, 1.0)
    with pytest.raises(InputError, match="pole of the controller"):
        C.line_response(np.array([0, 3]), NS, T)
    with pytest.raises(InputError, match="r and y must each have 2 entries"):
        C.step([1.0, 0.0], [0.0])
    with pytest.raises(InputError, match="decoupler must be a matrix with 2 columns"):
        C.series(np.eye(3))
    with pytest.raises(InputError, match="x0 must have shape"):
        C.reset([1.0, 2.0, 3.0])
    with pytest.raises(TypeError):
        StaticGain(np.eye(2)) @ "pi"


def test_pole_tuning_places_the_decoupled_loops_at_exp_minus_T_over_lambda():
    """Model0's elements all have tau = 75, so with the decoupler the loop is diag(k (1 - a)/(z - a)): the
    "pole" tuning gives every closed-loop pole exp(-T/lam), the printed (2.132) tuning 1 - (1 - e^{-T/lam})(1 - a)."""
    from crident.systems import interconnect

    P, T, lam, tau = model0(), 15.0, 25.0, 75.0
    a = np.exp(-T / tau)
    fast = interconnect(P, pi_controller(P, lam, tau, T, tuning="pole")).poles
    slow = interconnect(P, pi_controller(P, lam, tau, T)).poles
    # the PI zero cancels the plant pole a: those modes remain at a, the rest sit where the tuning puts them
    rest_fast = np.sort_complex(fast[np.abs(fast - a) > 1e-6])
    rest_slow = np.sort_complex(slow[np.abs(slow - a) > 1e-6])
    np.testing.assert_allclose(rest_fast, np.exp(-T / lam), atol=1e-9)
    np.testing.assert_allclose(rest_slow, 1 - (1 - np.exp(-T / lam)) * (1 - a), atol=1e-9)
    with pytest.raises(InputError, match="tuning"):
        pi_controller(P, tuning="imc")
