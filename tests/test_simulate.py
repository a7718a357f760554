"""crident.control.simulate: against a hand-written difference-equation loop, LinearPlant.simulate, python-control's
feedback poles, and the metrics' definitions on hand-made responses."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from crident.formulations.controllers import DiscretePI
from crident.plants import LinearPlant, named, shell_fractionator
from hypothesis import given, settings
from hypothesis import strategies as st

from crident.control import (
    LinearController,
    LoopResult,
    UnstableLoop,
    pi_controller,
    simulate_loop,
)
from crident.errors import InputError
from crident.io import to_json_text
from crident.systems import interconnect

control = pytest.importorskip("control")

T = 15.0


def match_poles(a: np.ndarray, b: np.ndarray, tol: float, small: float = 0.0) -> None:
    """Every pole of ``a`` of modulus > ``small`` has a distinct partner in ``b`` within ``tol`` (greedy nearest
    match); both have as many poles of modulus <= ``small``.  (The delay lines make a nilpotent block, whose
    computed eigenvalues scatter around 0 as eps^(1/k): ``small`` keeps them out of the tight match.)"""
    assert a.size == b.size
    assert np.sum(np.abs(a) <= small) == np.sum(np.abs(b) <= small)
    rest = list(b)
    for x in sorted(a[np.abs(a) > small], key=lambda v: (v.real, v.imag)):
        j = int(np.argmin([abs(x - y) for y in rest]))
        assert abs(x - rest[j]) <= tol, (x, rest[j])
        rest.pop(j)


def test_pi_with_decoupler_offset_free_on_model0() -> None:
    """The (2.132) PI with decoupler on the true Model0 (2.46): stable, and no offset once settled."""
    P = named.get_plant("model0")
    C = pi_controller(P)
    res = simulate_loop(P, C, np.array([1.0, -0.5]), T=T, N=400)
    assert res.stable and res.complete
    assert np.abs(res.poles).max() < 1
    assert np.all(np.abs(res.offset) < 1e-8), res.offset
    assert np.all(np.abs(res.error[-1]) < 1e-8)
    # P(z) D_ss = diag(k_ii) (1 - a)/(z - a) (one time constant, 75 min) and the PI zero cancels z - a: each loop
    # is L = (1 - exp(-T/lam)) (1 - a) / (z - 1), so y_i(k) = r_i (1 - rho^k), rho = 1 - (1 - exp(-T/lam)) (1 - a)
    a = math.exp(-T / 75.0)
    rho = 1 - (1 - math.exp(-T / 25.0)) * (1 - a)
    match_poles(res.poles, np.array([rho, rho, a, a, a, a]), 1e-7)  # 4 term states (one per element), 2 PI states
    k = np.arange(400)
    np.testing.assert_allclose(res.y, np.outer(1 - rho ** k, [1.0, -0.5]), atol=1e-10)
    np.testing.assert_allclose(res.overshoot, [0.0, 0.0], atol=1e-9)
    # IAE = sum |r - y| T = sum_k |r| rho^k T
    np.testing.assert_allclose(res.iae, np.array([1.0, 0.5]) * T * (rho ** k).sum(), rtol=1e-9)
    # 2 % band: rho^k <= 0.02 holds from k = ceil(ln 0.02 / ln rho) on
    np.testing.assert_allclose(res.settling_time, math.ceil(math.log(0.02) / math.log(rho)) * T)


def test_closed_loop_poles_match_python_control_feedback() -> None:
    P = shell_fractionator()  # delays: the plant's delay lines are states of the loop
    Ts = 4.0
    C = pi_controller(P, lam=20.0, tau=60.0, T=Ts)
    A, B, Cm, D = P.discretize(Ts)
    plant = control.ss(A, B, Cm, D, Ts)
    p = 2
    Ac, Bc, Cc, Dc = C.state_space()
    ctrl = control.ss(Ac, Bc[:, :p], Cc, Dc[:, :p], Ts)  # 1-DOF: the error part
    loop = control.feedback(control.series(ctrl, plant), np.eye(p))
    ours = interconnect(P, C, T=Ts).poles
    match_poles(ours, np.asarray(control.poles(loop)), 1e-8, small=1e-3)
    # the same spectrum with multiplicities: equal characteristic polynomials det(zI - A) on the unit circle
    z = np.exp(2j * np.pi * np.arange(8) / 8 + 0.1j)
    A_ours, A_ref = interconnect(P, C, T=Ts).system.A, np.asarray(loop.A)
    for zk in z:
        assert np.linalg.det(zk * np.eye(ours.size) - A_ours) == pytest.approx(
            np.linalg.det(zk * np.eye(ours.size) - A_ref), rel=1e-9)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_closed_loop_of_a_2dof_controller_matches_python_control(seed: int) -> None:
    """u = K_r r + (C (zI-A)^-1 B_y + D_y) y: the loop poles are python-control's positive feedback of the plant
    with the y part; the closed-loop map r -> y equals feedback(P, K_y, +1) * K_r."""
    rng = np.random.default_rng(seed)
    P = LinearPlant([[(1.5, 30.0, 7.0), (0.4, 20.0, 0.0)], [(-0.8, 50.0, 0.0), (1.1, 25.0, 15.0)]])
    n = 3
    A = rng.standard_normal((n, n))
    A *= 0.7 / np.abs(np.linalg.eigvals(A)).max()
    K = LinearController(A, 0.1 * rng.standard_normal((n, 4)), 0.1 * rng.standard_normal((2, n)),
                         0.1 * rng.standard_normal((2, 4)), T)
    Ap, Bp, Cp, Dp = P.discretize(T)
    plant = control.ss(Ap, Bp, Cp, Dp, T)
    Ky = control.ss(K.A, K.B[:, 2:], K.C, K.D[:, 2:], T)
    Kr = control.ss(K.A, K.B[:, :2], K.C, K.D[:, :2], T)
    inner = control.feedback(plant, Ky, sign=1)
    Acl, Bcl, Ccl, Dcl = interconnect(P, K, T=T).system.discretize()
    match_poles(np.linalg.eigvals(Acl), np.asarray(control.poles(inner)), 1e-8, small=1e-3)
    # r -> y on a few lines (the Kr dynamics are a second copy of A: compare responses, not realisations)
    z = np.exp(2j * np.pi * np.array([1, 5, 13]) / 64)
    ours = Ccl[:2] @ np.linalg.solve(z[:, None, None] * np.eye(Acl.shape[0]) - Acl, Bcl[:, :2]) + Dcl[:2, :2]
    ref = np.moveaxis(np.asarray(control.series(Kr, inner)(z)).reshape(2, 2, 3), -1, 0)
    np.testing.assert_allclose(ours, ref, rtol=1e-8, atol=1e-10)


def test_unstable_loop_reported_with_poles_no_overflow_no_warning() -> None:
    P = named.get_plant("model0")
    C = pi_controller(P).series(100.0 * np.eye(2))  # a huge gain
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate_loop(P, C, [1.0, 0.0], T=T, N=10_000)
        d = res.to_dict()
        assert not res.stable and "modulus" in res.reason
        assert np.abs(res.poles).max() > 1
        match_poles(res.poles, interconnect(P, C, T=T).poles, 0)
        assert res.u.shape == (0, 2) and res.y.shape == (0, 2) and res.r.shape == (10_000, 2)
        assert np.all(np.isnan(res.offset)) and np.all(np.isnan(res.iae)) and np.all(np.isnan(res.overshoot))
        doc = json.loads(to_json_text(d))
        assert doc["stable"] is False and doc["offset"] == [None, None] and len(doc["poles"]["re"]) == 6
        with pytest.raises(UnstableLoop, match="modulus") as err:
            simulate_loop(P, C, [1.0, 0.0], T=T, N=100, on_unstable="raise")
        match_poles(err.value.poles, res.poles, 0)


class Wrapped:
    """A controller simulate_loop knows only through reset/step (as a constrained MPC)."""

    def __init__(self, inner: LinearController, gain: float = 1.0) -> None:
        self.inner, self.gain = inner, gain

    def reset(self) -> None:
        self.inner.reset()

    def step(self, r, y):
        return self.gain * self.inner.step(r, y)


def test_nonlinear_controller_runs_and_blowup_stops_early() -> None:
    P = named.get_plant("model0")
    C = pi_controller(P)
    a = simulate_loop(P, C, [1.0, 0.0], T=T, N=120)
    b = simulate_loop(P, Wrapped(C), [1.0, 0.0], T=T, N=120)
    assert b.poles is None and b.stable
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.u, b.u)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bad = simulate_loop(P, Wrapped(C.series(100.0 * np.eye(2))), [1.0, 0.0], T=T, N=100_000, bound=1e6)
    assert not bad.stable and "stopped at sample" in bad.reason
    assert 1 <= bad.y.shape[0] < 1000 and bad.y.shape == bad.u.shape == (bad.t.size, 2)
    assert np.all(np.isfinite(bad.u)) and np.all(np.isnan(bad.offset))


def siso_reference_loop(K, tau, Kc, tau_i, Ts, r, du, dy, v):
    """The loop written out: y(k+1) = a y(k) + K (1 - a) (u(k) + du(k)) (ZOH of K/(tau s + 1)), measured
    ym = y + dy + v, u(k) = u(k-1) + Kc (e(k) - a_c e(k-1)) with e = r - ym."""
    a, ac = math.exp(-Ts / tau), math.exp(-Ts / tau_i)
    N = r.size
    x = 0.0
    y, u = np.zeros(N), np.zeros(N)
    u_prev = e_prev = 0.0
    for k in range(N):
        y[k] = x + dy[k]
        e = r[k] - (y[k] + v[k])
        u[k] = u_prev + Kc * (e - ac * e_prev)
        u_prev, e_prev = u[k], e
        x = a * x + K * (1 - a) * (u[k] + du[k])
    return y, u


@settings(max_examples=20, deadline=None)
@given(K=st.floats(0.2, 5.0), tau=st.floats(2.0, 50.0), lam=st.floats(1.0, 30.0), tau_i=st.floats(2.0, 50.0),
       seed=st.integers(0, 1000))
def test_simulate_equals_hand_written_siso_loop(K: float, tau: float, lam: float, tau_i: float, seed: int) -> None:
    Ts, N = 1.0, 80
    P = LinearPlant([[(K, tau, 0.0)]])
    C = pi_controller(P, lam=lam, tau=tau_i, T=Ts)
    rng = np.random.default_rng(seed)
    r = np.where(np.arange(N) >= 5, 1.0, 0.0)
    du, dy, v = (0.1 * rng.standard_normal(N) for _ in range(3))
    Kc = (1 - math.exp(-Ts / lam)) / K
    res = simulate_loop(P, C, r[:, None], T=Ts, d_u=du[:, None], d_y=dy[:, None])  # no noise
    y, u = siso_reference_loop(K, tau, Kc, tau_i, Ts, r, du, dy, np.zeros(N))
    np.testing.assert_allclose(res.y[:, 0], y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.u[:, 0], u, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.y_meas, res.y)
    res = simulate_loop(P, C, r[:, None], T=Ts, d_u=du[:, None], d_y=dy[:, None], noise=v[:, None])  # noise samples
    y, u = siso_reference_loop(K, tau, Kc, tau_i, Ts, r, du, dy, v)
    np.testing.assert_allclose(res.y[:, 0], y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.y_meas[:, 0], y + v, rtol=0, atol=1e-12)


def test_open_loop_through_simulate_is_linear_plant_simulate_with_delays() -> None:
    """A zero controller: y is the plant's own response to d_u (fractional delays included) plus d_y; x0 too."""
    P = shell_fractionator()
    Ts, N = 4.0, 90
    rng = np.random.default_rng(5)
    du, dy = rng.standard_normal((N, 2)), rng.standard_normal((N, 2))
    zero = LinearController.static(np.zeros((2, 2)), Ts)
    x0 = P.steady_state([0.3, -0.2], Ts)
    res = simulate_loop(P, zero, np.zeros(2), T=Ts, N=N, d_u=du, d_y=dy, x0=x0)
    np.testing.assert_array_equal(res.u, 0.0)
    np.testing.assert_array_equal(res.u_plant, du)
    y_ref, _ = P.simulate(du, Ts, x0=x0)
    np.testing.assert_allclose(res.y, y_ref + dy, rtol=0, atol=1e-12)
    # the same plant given as a python-control discrete StateSpace and as a tuple
    for plant in (P.to_control(Ts), P.discretize(Ts)):
        other = simulate_loop(plant, zero, np.zeros(2), T=Ts, N=N, d_u=du, d_y=dy, x0=x0)
        np.testing.assert_allclose(other.y, res.y, rtol=0, atol=1e-12)


def test_noise_seeded() -> None:
    P = named.get_plant("model0")
    C = pi_controller(P)
    kw = {"T": T, "N": 3000, "noise": [0.1, 0.02]}
    a, b = simulate_loop(P, C, [1.0, 0.0], seed=3, **kw), simulate_loop(P, C, [1.0, 0.0], seed=3, **kw)
    np.testing.assert_array_equal(a.y_meas, b.y_meas)
    np.testing.assert_array_equal(a.y, b.y)
    c = simulate_loop(P, C, [1.0, 0.0], seed=4, **kw)
    assert not np.array_equal(a.y_meas, c.y_meas)
    noise = a.y_meas - a.y
    np.testing.assert_allclose(noise.std(axis=0), [0.1, 0.02], rtol=0.05)  # 3000 draws: std within ~1.3 %
    assert np.abs(noise.mean(axis=0)).max() < 4 * 0.1 / math.sqrt(3000)
    # the noise reaches the true y only through the controller
    quiet = simulate_loop(P, C, [1.0, 0.0], T=T, N=3000, noise=0.0)
    np.testing.assert_array_equal(quiet.y_meas, quiet.y)
    assert not np.allclose(a.y, quiet.y)


def test_metrics_on_a_hand_made_response() -> None:
    t = np.arange(10)
    y = np.array([[0.0, 0.5, 1.2, 0.9, 1.05, 1.01, 1.0, 1.0, 0.99, 1.0]]).T
    r = np.ones((10, 1))
    res = LoopResult(2.0, t * 2.0, r, np.zeros((10, 1)), y, y, True)
    np.testing.assert_allclose(res.overshoot, [20.0])
    np.testing.assert_allclose(res.iae, [np.abs(1 - y[:, 0]).sum() * 2.0])
    np.testing.assert_allclose(res.offset, [0.0])  # last 10 %: the last sample
    np.testing.assert_allclose(res.settling_time, [5 * 2.0])  # |y - 1| <= 0.02 from sample 5 on
    res.band = 0.005
    np.testing.assert_allclose(res.settling_time, [9 * 2.0])
    down = LoopResult(1.0, t, -r, np.zeros((10, 1)), -y, -y, True)
    np.testing.assert_allclose(down.overshoot, [20.0])
    flat = LoopResult(1.0, t, np.zeros((10, 1)), np.zeros((10, 1)), np.zeros((10, 1)), np.zeros((10, 1)), True)
    assert np.isnan(flat.overshoot[0]) and np.isnan(flat.settling_time[0])


def test_plot_to_dict_progress(tmp_path, capsys) -> None:
    P = named.get_plant("model0")
    res = simulate_loop(P, pi_controller(P), [1.0, 0.0], T=T, N=50, noise=0.01, seed=1, progress=True)
    assert "50/50" in capsys.readouterr().err
    path = tmp_path / "fig" / "loop.png"
    assert res.plot(path, title="model0").axes  # the figure drawn, written to path
    assert path.stat().st_size > 1000 and path.read_bytes()[:4] == b"\x89PNG"
    doc = json.loads(to_json_text(res.to_dict()))
    assert doc["stable"] and len(doc["y"]) == 50 and doc["samples"] == 50
    assert "y" not in res.to_dict(signals=False)


# ----------------------------------------------------------------------------- refusals
def _call(**kw):
    P = named.get_plant("model0")
    args = {"plant": P, "controller": pi_controller(P), "r": [1.0, 0.0], "T": T, "N": 20, **kw}
    return simulate_loop(**args)


@pytest.mark.parametrize("kw, match", [
    ({"T": 0.0}, "T must be > 0"),
    ({"T": -15.0}, "T must be > 0"),
    ({"T": 5.0}, "controller is sampled at T = 15"),
    ({"r": np.ones((20, 3)), "N": None}, r"r must have shape \(N=20, 2\)"),
    ({"r": [1.0, 0.0], "N": None}, "give N"),
    ({"r": np.ones((10, 2)), "N": 20}, "r has 10 samples but N = 20"),
    ({"N": 0}, "N must be an integer >= 1"),
    ({"N": 2.5}, "N must be an integer >= 1"),
    ({"r": [np.nan, 0.0]}, "r must contain only finite"),
    ({"d_u": np.ones((19, 2))}, r"d_u must have shape \(N=20, 2\)"),
    ({"d_y": np.ones((20, 3))}, r"d_y must have shape \(N=20, 2\)"),
    ({"noise": [-0.1, 0.1]}, "noise std must be finite and >= 0"),
    ({"noise": [0.1, 0.1, 0.1]}, "noise must be samples of shape"),
    ({"noise": np.ones((20, 1))}, r"noise must have shape \(N=20, 2\)"),
    ({"noise": 0.1, "seed": -1}, "seed must be None or an integer >= 0"),
    ({"x0": np.ones(3)}, r"x0 must have shape"),
    ({"on_unstable": "ignore"}, "on_unstable must be 'report' or 'raise'"),
    ({"bound": 0.0}, "bound must be > 0"),
    ({"controller": object()}, "controller must have reset"),
    ({"controller": DiscretePI([1.0], [75.0], T).as_linear_controller()}, "controller has 1 measured outputs"),
    ({"plant": "model0"}, "has no discrete state space"),
    ({"plant": (np.eye(1), np.ones((1, 2)), np.ones((2, 1)), np.ones((2, 2)))}, "strictly proper"),
])
def test_simulate_refusals(kw: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        _call(**kw)


def test_discrete_plant_with_other_sampling_time_refused() -> None:
    P = named.get_plant("model0")
    with pytest.raises(InputError, match="dt == T"):
        simulate_loop(P.to_control(5.0), pi_controller(P), [1.0, 0.0], T=T, N=5)


def test_simulated_periodic_steady_state_equals_closed_loop_block() -> None:
    """Time domain against frequency domain: simulate_loop driven by a periodic reference for many periods ends
    in the periodic steady state that the ClosedLoop design block ((2.130)-(2.131)) writes on the lines, with
    the LinearController in place of the (DiscretePI, decoupler) pair."""
    from crident.formulations import ClosedLoop, CrestFactor, Formulation, Multisine
    from crident.formulations.controllers import pi_with_decoupler

    from crident.signals.layouts import zippered

    P = named.get_plant("model0")
    C = pi_controller(P)
    pair = pi_with_decoupler(P)
    blocks = [Multisine(zippered(2, 60, T, 6), name="r"), CrestFactor(("u", "y"))]
    f_lc = Formulation(blocks=[*blocks, ClosedLoop(P, C)])
    f_pair = Formulation(blocks=[*blocks, ClosedLoop(P, *pair)])
    x = f_lc.initial_point(np.random.default_rng(2))
    ev, ev_pair = f_lc.evaluate(x), f_pair.evaluate(x)
    for s in ("u", "y"):
        np.testing.assert_allclose(ev.signals[s], ev_pair.signals[s], rtol=0, atol=1e-12)
    r = ev.signals["r"]
    Ns, periods = r.shape[0], 8  # slowest loop pole 0.918: 0.918^(8*60) ~ 1e-18
    res = simulate_loop(P, C, np.tile(r, (periods, 1)), T=T)
    np.testing.assert_allclose(res.y[-Ns:], ev.signals["y"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.u[-Ns:], ev.signals["u"], rtol=0, atol=1e-8)


def test_controller_and_plant_forms_accepted() -> None:
    """The (DiscretePI, StaticGain) pair and a DiscretePI are converted; a SISO 1-D trajectory is (N, 1); a
    discrete model with state_space() and T is a plant."""
    from crident.formulations.controllers import pi_with_decoupler

    P = named.get_plant("model0")
    ref = simulate_loop(P, pi_controller(P), [1.0, 0.0], T=T, N=60)
    pair = simulate_loop(P, pi_with_decoupler(P), [1.0, 0.0], T=T, N=60)
    np.testing.assert_array_equal(pair.y, ref.y)
    assert pair.poles is not None and pair.stable
    bare = simulate_loop(P, pi_with_decoupler(P)[0], [1.0, 0.0], T=T, N=60)
    np.testing.assert_array_equal(bare.y, simulate_loop(P, pi_controller(P, decouple=False), [1.0, 0.0], T=T,
                                                        N=60).y)

    class Model:
        """A fitted discrete model: state_space() at its own T."""

        def __init__(self, Ts: float) -> None:
            self.T = Ts

        def state_space(self):
            return P.discretize(T)

    np.testing.assert_array_equal(simulate_loop(Model(T), pi_controller(P), [1.0, 0.0], T=T, N=60).y, ref.y)
    with pytest.raises(InputError, match="dt == T"):
        simulate_loop(Model(1.0), pi_controller(P), [1.0, 0.0], T=T, N=60)
    S = LinearPlant([[(2.0, 10.0, 0.0)]])
    C = pi_controller(S, lam=5.0, tau=10.0, T=1.0)
    r = np.ones(30)
    np.testing.assert_array_equal(simulate_loop(S, C, r, T=1.0).y, simulate_loop(S, C, r[:, None], T=1.0).y)
