"""MoD-MPC (issue 12): the MPC step of the local linear Model-on-Demand model at every sample."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants.arx import ARXModel

from crident.control import MPC, LocalARX, MoDMPC, affine_state_space, simulate_loop
from crident.errors import InputError
from crident.estimation import MoDModel

T = 1.0
LIMITS = dict(u_min=-0.6, u_max=0.6, du_min=-0.3, du_max=0.3)


def linear_arx() -> ARXModel:
    A = np.array([[[-0.7, 0.1], [0.05, -0.6]]])
    B = np.array([[[0.5, 0.2], [-0.1, 0.4]]])
    return ARXModel(A, B, 1, T)


@pytest.fixture(scope="module")
def linear_mod() -> tuple[ARXModel, MoDModel]:
    arx = linear_arx()
    u = np.random.default_rng(0).uniform(-1, 1, (300, 2))
    return arx, MoDModel(1, 1, 1).fit(u, arx.simulate(u), T)


def hammerstein(N: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``y(t) = 0.7 y(t-1) + tanh(u(t-1))``: seeded multi-level input in [-1.5, 1.5], held 3 samples."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.5, 1.5, N // 3 + 1), 3)[:N, None]
    y = np.zeros((N, 1))
    for t in range(1, N):
        y[t] = 0.7 * y[t - 1] + np.tanh(u[t - 1])
    return u, y


def run_hammerstein(ctrl: MoDMPC, r: np.ndarray, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The loop of the Hammerstein plant (plus a constant output ``offset``) under ``ctrl``, from rest."""
    ctrl.reset()
    N = r.shape[0]
    x, ys, us = 0.0, np.zeros(N), np.zeros(N)
    for k in range(N):
        ys[k] = x + offset
        us[k] = ctrl.step(r[k], [ys[k]])[0]
        x = 0.7 * x + np.tanh(us[k])
    return ys, us


@pytest.fixture(scope="module")
def hammerstein_mod() -> MoDModel:
    u, y = hammerstein(900, 1)
    return MoDModel(1, 1, 1, k_min=10, k_max=80).fit(u, y, T)


# ---------------------------------------------------------------------------------------------- linear: = MPC
def test_linearization_is_the_arx_model_on_linear_data(linear_mod):
    arx, mod = linear_mod
    c = MoDMPC(mod, PH=8, MH=2, Ywt=[1, 1], Uwt=[1, 1])
    loc = c.linearize([0.3, -0.2, 0.5, 0.1])
    assert isinstance(loc, LocalARX)
    np.testing.assert_allclose(loc.arx.A, arx.A, atol=1e-9)
    np.testing.assert_allclose(loc.arx.B, arx.B, atol=1e-9)
    np.testing.assert_allclose(loc.offset, 0.0, atol=1e-9)


@pytest.mark.parametrize("limits", [{}, LIMITS])
def test_model_state_equals_mpc_of_the_arx_step_for_step(linear_mod, limits):
    """DMC state: the ordinary MPC of the ARX model, with an output disturbance the model does not know."""
    arx, mod = linear_mod
    kw = dict(PH=10, MH=3, Ywt=[1, 1], Uwt=[0.5, 0.5], **limits)
    N = 30
    r = np.tile([1.0, -0.5], (N, 1))
    dy = np.zeros((N, 2))
    dy[15:] = [0.2, 0.1]
    ref = simulate_loop(arx, MPC(arx, T, **kw), r, T=T, d_y=dy)
    ctrl = MoDMPC(mod, T, state="model", **kw)
    res = simulate_loop(arx, ctrl, r, T=T, d_y=dy)
    assert res.stable and res.poles is None and res.u.shape == (N, 2)
    np.testing.assert_allclose(res.u, ref.u, atol=1e-6)
    assert ctrl.rebuilds == 0  # the gradient is the same everywhere: one compiled QP
    if limits:
        assert set(ctrl.statuses) <= {"optimal", "acceptable"}
        assert np.any(np.abs(res.u) >= 0.6 - 1e-7)  # a limit is active


def test_measured_state_equals_mpc_without_disturbance_and_differs_with_one(linear_mod):
    arx, mod = linear_mod
    kw = dict(PH=10, MH=3, Ywt=[1, 1], Uwt=[0.5, 0.5], **LIMITS)
    N = 30
    r = np.tile([1.0, -0.5], (N, 1))
    ref = simulate_loop(arx, MPC(arx, T, **kw), r, T=T)
    res = simulate_loop(arx, MoDMPC(mod, T, **kw), r, T=T)
    np.testing.assert_allclose(res.u, ref.u, atol=1e-6)
    dy = np.zeros((N, 2))
    dy[15:] = [0.2, 0.1]
    ref = simulate_loop(arx, MPC(arx, T, **kw), r, T=T, d_y=dy)
    res = simulate_loop(arx, MoDMPC(mod, T, **kw), r, T=T, d_y=dy)
    np.testing.assert_allclose(res.u[:15], ref.u[:15], atol=1e-6)
    assert np.abs(res.u[15:] - ref.u[15:]).max() > 1e-3  # d is the one-step error, not the open-loop error
    np.testing.assert_allclose(res.y[-1], r[-1], atol=1e-4)  # offset free all the same


# ---------------------------------------------------------------------------------------------- state space
def test_affine_state_space_is_the_affine_arx_recursion():
    """Independent check: the realisation with the offset states against the difference equation."""
    rng = np.random.default_rng(3)
    A = np.array([[[-0.5, 0.1], [0.0, -0.4]], [[0.1, 0.0], [0.05, 0.1]]])
    B = rng.normal(size=(2, 2, 2)) * 0.3
    arx = ARXModel(A, B, 2, T)
    c = np.array([0.3, -0.2])
    Aa, Ba, Ca = affine_state_space(arx)
    N = 25
    u = rng.normal(size=(N, 2))
    y = np.zeros((N, 2))
    for t in range(N):
        y[t] = c + sum(-A[i] @ y[t - 1 - i] for i in range(2) if t - 1 - i >= 0) + \
            sum(B[j] @ u[t - 2 - j] for j in range(2) if t - 2 - j >= 0)
    x = np.concatenate([np.zeros(Aa.shape[0] - 2), c])
    for t in range(N):
        np.testing.assert_allclose(Ca @ x, y[t], atol=1e-12)
        x = Aa @ x + Ba @ u[t]


def test_offset_is_carried_in_the_state():
    """Affine data ``y = 0.5 y(t-1) + u(t-1) + 1``: the local model has c = 1 and the loop tracks."""
    rng = np.random.default_rng(4)
    u = rng.uniform(-1, 1, (200, 1))
    y = np.zeros((200, 1))
    y[0] = 2.0
    for t in range(1, 200):
        y[t] = 0.5 * y[t - 1] + u[t - 1] + 1.0
    mod = MoDModel(1, 1, 1).fit(u, y, T)
    ctrl = MoDMPC(mod, PH=10, MH=2, Ywt=[1], Uwt=[0.3])
    loc = ctrl.linearize([1.5, 0.2])
    np.testing.assert_allclose(loc.offset, [1.0], atol=1e-9)
    np.testing.assert_allclose(loc.estimate, [0.5 * 1.5 + 0.2 + 1.0], atol=1e-9)
    ctrl.reset()
    yk = np.array([2.0])
    for _ in range(40):
        uk = ctrl.step([2.5], yk)
        yk = 0.5 * yk + uk + 1.0
    np.testing.assert_allclose(yk, [2.5], atol=1e-6)
    np.testing.assert_allclose(ctrl.log[-1]["disturbance"], 0.0, atol=1e-8)


# ---------------------------------------------------------------------------------------------- nonlinear
@pytest.mark.parametrize("state", ["measured", "model"])
def test_nonlinear_hammerstein_tracks_without_offset(hammerstein_mod, state):
    r = np.concatenate([np.full(30, 1.5), np.full(30, -2.0)])
    ctrl = MoDMPC(hammerstein_mod, PH=15, MH=3, Ywt=[1], Uwt=[0.5], state=state)
    ys, us = run_hammerstein(ctrl, r, offset=0.0)
    assert abs(ys[29] - 1.5) < 1e-3 and abs(ys[-1] + 2.0) < 1e-3
    # the steady input is the plant's inverse: y = tanh(u) / 0.3
    assert abs(np.tanh(us[-1]) / 0.3 + 2.0) < 1e-3
    assert ctrl.rebuilds > 10  # the local model moves with the operating point


def test_nonlinear_limits_hold(hammerstein_mod):
    r = np.full(40, 2.5)
    ctrl = MoDMPC(hammerstein_mod, PH=15, MH=3, Ywt=[1], Uwt=[0.2], u_max=0.8, du_max=0.25, du_min=-0.25)
    ys, us = run_hammerstein(ctrl, r)
    du = np.diff(np.concatenate([[0.0], us]))
    assert us.max() <= 0.8 + 1e-7 and np.all(np.abs(du) <= 0.25 + 1e-7)
    assert us.max() >= 0.8 - 1e-6  # the limit is reached: 2.5 needs u = atanh(0.75) > 0.8
    assert set(ctrl.statuses) <= {"optimal", "acceptable"}
    rec = ctrl.log[-1]
    assert rec["t_model"] > 0 and rec["t_step"] >= rec["t_model"] + rec["t_build"]


def test_reuse_tol_zero_rebuilds_and_large_reuses(hammerstein_mod):
    r = np.full(10, 1.0)
    a = MoDMPC(hammerstein_mod, PH=10, MH=2, Ywt=[1], Uwt=[0.5], reuse_tol=0.0)
    run_hammerstein(a, r)
    b = MoDMPC(hammerstein_mod, PH=10, MH=2, Ywt=[1], Uwt=[0.5], reuse_tol=1e6)
    run_hammerstein(b, r)
    assert a.rebuilds == 10 and b.rebuilds == 0
    assert [rec["rebuilt"] for rec in a.log] == [True] * 10


# ---------------------------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("kw, match", [
    (dict(PH=3, MH=5), "MH"),
    (dict(MH=0), "MH"),
    (dict(PH=2.5), "PH"),
    (dict(Uwt=[-1.0, 1.0]), "Uwt"),
    (dict(Ywt=[1.0]), "Ywt"),
    (dict(u_min=1.0, u_max=0.0), "u_min"),
    (dict(state="kalman"), "state"),
    (dict(reuse_tol=-1.0), "reuse_tol"),
    (dict(T=2.0), "sampling time"),
])
def test_refusals(linear_mod, kw, match):
    _, mod = linear_mod
    args = dict(PH=8, MH=2, Ywt=[1, 1], Uwt=[1, 1])
    args.update(kw)
    with pytest.raises(InputError, match=match):
        MoDMPC(mod, **args)


def test_refuses_models_it_cannot_linearise(linear_mod):
    arx, _ = linear_mod
    u = np.random.default_rng(0).uniform(-1, 1, (200, 2))
    y = arx.simulate(u)
    args = dict(PH=8, MH=2, Ywt=[1, 1], Uwt=[1, 1])
    with pytest.raises(InputError, match="fitted"):
        MoDMPC(MoDModel(1, 1, 1), **args)
    with pytest.raises(InputError, match="order"):
        MoDMPC(MoDModel(1, 1, 1, order=0).fit(u, y, T), **args)
    with pytest.raises(InputError, match="nk = 0"):
        MoDMPC(MoDModel(1, 1, 0).fit(u, y, T), **args)
    bad = MoDModel(1, 1, 1).fit(u, y, T)
    bad.na = 2  # the stored regressors no longer match the orders
    with pytest.raises(InputError, match="regressors have 4 coordinates"):
        MoDMPC(bad, **args)


def test_refuses_bad_step_inputs(linear_mod):
    _, mod = linear_mod
    c = MoDMPC(mod, PH=8, MH=2, Ywt=[1, 1], Uwt=[1, 1])
    with pytest.raises(InputError, match="y must"):
        c.step([1.0, 0.0], [0.0])
    with pytest.raises(InputError, match="r must"):
        c.step([1.0], [0.0, 0.0])
    with pytest.raises(InputError, match="u0"):
        c.reset([0.0])
    with pytest.raises(InputError, match="phi"):
        c.linearize([0.0, 0.0])


def test_skip_qp_when_inactive_gives_the_same_loop(hammerstein_mod):
    """The unconstrained optimum that meets the limits is the QP's optimum: same inputs, fewer QP builds."""
    r = np.concatenate([np.full(15, 2.5), np.full(15, 0.5)])
    kw = dict(PH=15, MH=3, Ywt=[1], Uwt=[0.2], u_max=0.8, du_max=0.25, du_min=-0.25)
    a = MoDMPC(hammerstein_mod, **kw)
    ya, ua = run_hammerstein(a, r)
    b = MoDMPC(hammerstein_mod, skip_qp_when_inactive=True, **kw)
    yb, ub = run_hammerstein(b, r)
    np.testing.assert_allclose(ub, ua, atol=1e-6)
    assert "unconstrained" in b.statuses and "optimal" in b.statuses
    assert b.rebuilds < a.rebuilds


def test_simulate_loop_stops_a_diverging_loop_at_its_bound(linear_mod):
    """A nonlinear controller has no poles: a plant of the opposite sign makes the loop diverge, and
    simulate_loop stops it at the bound instead of running into overflow."""
    arx, mod = linear_mod
    wrong = ARXModel(arx.A, -arx.B, 1, T)
    ctrl = MoDMPC(mod, PH=10, MH=3, Ywt=[1, 1], Uwt=[0.1, 0.1])
    res = simulate_loop(wrong, ctrl, [1.0, -0.5], T=T, N=300, bound=100.0)
    assert not res.stable and res.poles is None and "stopped at sample" in res.reason
    assert res.u.shape[0] < 300


def test_nonlinear_2x2_tracks_without_offset():
    """The 2x2 NARX system of benchmarks/bench_mod.py (small data, short loop)."""
    def f(y, u):
        return np.array([0.6 * y[0] + 0.1 * y[1] + np.tanh(u[0]) + 0.2 * u[1] ** 2,
                         0.5 * y[1] - 0.2 * y[0] * u[0] + 0.8 * u[1]])

    rng = np.random.default_rng(5)
    u = rng.uniform(-1, 1, (1000, 2))
    y = np.zeros((1000, 2))
    for t in range(1, 1000):
        y[t] = f(y[t - 1], u[t - 1])
    mod = MoDModel(1, 1, 1, k_min=20, k_max=100).fit(u, y, T)
    ctrl = MoDMPC(mod, PH=10, MH=3, Ywt=[1, 1], Uwt=[0.5, 0.5], u_min=-0.9, u_max=0.9)
    ctrl.reset()
    yk = np.zeros(2)
    for _ in range(40):
        yk = f(yk, ctrl.step([1.0, 0.4], yk))
    np.testing.assert_allclose(yk, [1.0, 0.4], atol=1e-4)
    assert set(ctrl.statuses) <= {"optimal", "acceptable"}


def test_infeasible_steps_apply_the_fallback_and_warn_once(hammerstein_mod):
    """y >= 3 within PH is out of reach with |du| <= 0.05: every QP is infeasible, the hold fallback keeps u."""
    from crident.control import MPCWarning

    ctrl = MoDMPC(hammerstein_mod, PH=5, MH=2, Ywt=[1], Uwt=[0.5], du_min=-0.05, du_max=0.05, y_min=3.0,
                  output_limits="hard")
    assert ctrl.mpc.solver_name == "clarabel"
    with pytest.warns(MPCWarning) as caught:
        ys, us = run_hammerstein(ctrl, np.full(5, 3.5))
    assert len([w for w in caught if issubclass(w.category, MPCWarning)]) == 1
    assert all(s not in ("optimal", "acceptable") for s in ctrl.statuses)
    assert [rec["fallback"] for rec in ctrl.log] == ["hold"] * 5
    np.testing.assert_array_equal(us, 0.0)
