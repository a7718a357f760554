"""MPC (crident.control.mpc) and parametric QPs (crident.solvers.parametric).

Model0 (2.46) at T = 15 min (the thesis' sampling time for it) with PH = 35, MH = 5 (the horizons of
Figures 49 and 74); the Chapter 2 Shell fractionator (2.103) at T = 4 min for a plant with dead times.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from crident.plants import LinearPlant
from crident.plants.named import model0, shell_fractionator
from crident.solvers.base import SolverError
from crident.solvers.conic import Cone
from crident.solvers.parametric import compile_parametric_qp

from crident.control import MPC, LinearController, MPCWarning, prediction_matrices
from crident.errors import InputError
from crident.systems import interconnect, sensitivities

T0 = 15.0
TUNE = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[1.0, 1.0])
ACTIVE = dict(u_min=-0.008, u_max=0.008, du_min=-0.004, du_max=0.004, y_min=[-0.011, -0.02], y_max=[0.0102, 0.02])
"""Limits that are active in the first steps of the setpoint change R0 (du_max, u_max and y_max; the steady
inputs for R0 are +-0.00714)."""
R0 = np.array([0.01, -0.01])


def closed_loop(plant, ctrl, r, N, T, d_y=None, d_u=None):
    """Own loop: y(k) = C x(k) (+ d_y), u(k) = ctrl.step(r, y(k)), x(k+1) = A x(k) + B (u(k) + d_u)."""
    A, B, C, _ = plant.discretize(T)
    x = np.zeros(A.shape[0])
    ys, us = [], []
    for k in range(N):
        y = C @ x + (d_y(k) if d_y else 0.0)
        u = ctrl.step(r, y)
        x = A @ x + B @ (u + (d_u(k) if d_u else 0.0))
        ys.append(y)
        us.append(u)
    return np.array(ys), np.array(us)


# ------------------------------------------------------------------ prediction matrices
def test_prediction_matrices_match_simulation():
    """Yhat = Phi x + Gamma u_prev + Theta dU equals simulating the model with the held moves."""
    P = shell_fractionator()
    A, B, C, _ = P.discretize(4.0)
    PH, MH = 12, 3
    Phi, Gamma, Theta = prediction_matrices(A, B, C, PH, MH)
    rng = np.random.default_rng(3)
    x0, u_prev, dU = rng.normal(size=A.shape[0]), rng.normal(size=2), rng.normal(size=MH * 2)
    u = u_prev.copy()
    x = x0.copy()
    ys = []
    for j in range(PH):
        if j < MH:
            u = u + dU[2 * j:2 * j + 2]
        x = A @ x + B @ u
        ys.append(C @ x)
    np.testing.assert_allclose(Phi @ x0 + Gamma @ u_prev + Theta @ dU, np.concatenate(ys), rtol=0, atol=1e-12)


# ------------------------------------------------------------------ unconstrained
def test_plan_minimises_the_toolbox_objective_by_simulation():
    """The closed-form plan minimises J = sum_{j=1..PH} ||Ywt (r - yhat(k+j))||^2 + sum_{j<MH} ||Uwt du||^2
    with yhat simulated from the model (u held after MH moves, d = y - C xm held): J is stationary there
    (central differences) and every perturbation increases it."""
    P = shell_fractionator()
    T, PH, MH, Ywt, Uwt = 4.0, 15, 3, np.array([1.0, 2.0]), np.array([0.5, 0.3])
    mpc = MPC(P, T, PH=PH, MH=MH, Ywt=Ywt, Uwt=Uwt)
    A, B, C, _ = P.discretize(T)
    rng = np.random.default_rng(7)
    mpc.set_state(rng.normal(size=A.shape[0]) * 0.1, rng.normal(size=2) * 0.1)  # some past
    r, y = np.array([0.3, -0.2]), rng.normal(size=2) * 0.1
    d = y - C @ mpc.model_state

    def J(dU):
        x, u, cost = mpc.model_state, mpc.u_prev, 0.0
        for j in range(PH):
            if j < MH:
                u = u + dU[2 * j:2 * j + 2]
                cost += np.sum((Uwt * dU[2 * j:2 * j + 2]) ** 2)
            x = A @ x + B @ u
            cost += np.sum((Ywt * (r - (C @ x + d))) ** 2)
        return cost

    dU, status, _ = mpc.plan(r, y)
    assert status == "unconstrained"
    h = 1e-6
    grad = np.array([(J(dU + h * e) - J(dU - h * e)) / (2 * h) for e in np.eye(dU.size)])
    assert np.max(np.abs(grad)) < 1e-6
    J0 = J(dU)
    for _ in range(20):
        assert J(dU + 1e-3 * rng.normal(size=dU.size)) > J0


def test_linear_controller_equals_receding_horizon_steps():
    """as_linear_controller() reproduces MPC.step (closed form) sample by sample, and it is 1-DOF."""
    P = model0()
    mpc = MPC(P, T0, **TUNE)
    K = mpc.as_linear_controller()
    assert isinstance(K, LinearController) and K.is_one_dof
    y1, u1 = closed_loop(P, mpc, R0, 60, T0, d_y=lambda k: np.array([0.003, 0.0]) * (k >= 30))
    y2, u2 = closed_loop(P, K, R0, 60, T0, d_y=lambda k: np.array([0.003, 0.0]) * (k >= 30))
    np.testing.assert_allclose(u1, u2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y1, y2, rtol=0, atol=1e-12)


def test_controller_transfer_function_from_the_gains():
    """C(z) = [(1 - 1/z) I + Ku/z + Kx (zI - A)^-1 B]^-1 Ke (the law du = Ke e - Kx xm - Ku u(k-1),
    xm = (zI - A)^-1 B u) equals the state-space controller's line response."""
    P = shell_fractionator()
    mpc = MPC(P, 4.0, PH=20, MH=4, Ywt=[1, 2], Uwt=[0.5, 0.3])
    Ke, Kx, Ku = mpc.gain()
    idx, Ns = np.arange(1, 40), 80
    C_ss = mpc.as_linear_controller().line_response(idx, Ns, 4.0)
    for l, i in enumerate(idx):
        z = np.exp(2j * np.pi * i / Ns)
        M = (1 - 1 / z) * np.eye(2) + Ku / z + Kx @ np.linalg.solve(z * np.eye(mpc.n) - mpc.A, mpc.B)
        np.testing.assert_allclose(C_ss[l], np.linalg.solve(M, Ke), rtol=1e-10, atol=1e-12)


def test_controller_integrator_refuses_bin_zero():
    K = MPC(model0(), T0, **TUNE).as_linear_controller()
    with pytest.raises(InputError, match="integrator"):
        K.loop_responses(np.array([0, 1]), 210, T0)
    with pytest.raises(InputError, match="T = 15"):
        K.loop_responses(np.array([1]), 210, 10.0)


def test_sensitivities_identity_and_independent():
    """S + H = I at every line (S: output disturbance -> y, H: setpoint -> y, two different closed-loop
    maps), S(1) = 0, and S = (I + P C)^-1 from the plant's own line response (its ZOH transfer function,
    not the state space) and the controller's, off DC."""
    P = model0()
    mpc = MPC(P, T0, **TUNE)
    Ns = 210
    idx = np.arange(Ns // 2 + 1)
    S, H, _ = sensitivities(P, mpc, lines=(idx, Ns))
    assert S.shape == H.shape == (idx.size, 2, 2)
    np.testing.assert_allclose(S + H, np.broadcast_to(np.eye(2), S.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(S[0], 0.0, atol=1e-10)
    Pz = P.line_response(idx[1:], Ns, T0)
    Cz = mpc.as_linear_controller().line_response(idx[1:], Ns, T0)
    S_ind = np.linalg.inv(np.eye(2)[None] + Pz @ Cz)
    H_ind = Pz @ Cz @ S_ind
    np.testing.assert_allclose(S[1:], S_ind, rtol=0, atol=1e-9)
    np.testing.assert_allclose(H[1:], H_ind, rtol=0, atol=1e-9)
    # rad/min form: the same lines
    w = 2 * np.pi * idx[:5] / (Ns * T0)
    S_w = sensitivities(P, mpc, w).S
    np.testing.assert_allclose(S_w, S[:5], rtol=0, atol=1e-12)


def test_sensitivities_with_a_mismatched_plant_and_python_control():
    """S of the loop with another plant equals python-control's feedback of the two discrete systems."""
    control = pytest.importorskip("control")
    model = model0()
    plant = LinearPlant([[[(k * f, 75.0, 0.0)] for k, f in zip(row, fs, strict=True)]
                         for row, fs in zip([[87.8, -86.4], [108.2, -109.6]], [[1.05, 1.0], [1.0, 0.97]],
                                            strict=True)])
    mpc = MPC(model, T0, **TUNE)
    K = mpc.as_linear_controller()
    Ap, Bp, Cp, Dp = plant.discretize(T0)
    Pss = control.ss(Ap, Bp, Cp, Dp, T0)
    Css = control.ss(K.A, K.B[:, 2:], K.C, K.D[:, 2:], T0)  # y -> u, equals -C(z)
    S_ctl = control.feedback(control.ss([], [], [], np.eye(2), T0), Pss * (-1 * Css), sign=-1)
    idx, Ns = np.arange(0, 60), 210
    S = sensitivities(plant, mpc, lines=(idx, Ns)).S
    z = np.exp(2j * np.pi * idx / Ns)
    S_ref = np.array([S_ctl(zz) for zz in z])
    np.testing.assert_allclose(S, S_ref, rtol=0, atol=1e-9)
    assert interconnect(plant, mpc).stable


@pytest.mark.parametrize("case", ["model0", "shell"])
def test_offset_free_closed_loop(case):
    """Setpoint change, then an output and an input disturbance step: no offset at the end (DMC)."""
    if case == "model0":
        P, T, mpc = model0(), T0, MPC(model0(), T0, **TUNE)
        r, N = R0, 400  # DMC rejects an input disturbance at the open-loop speed (tau = 75 min)
    else:
        P, T = shell_fractionator(), 4.0
        mpc = MPC(P, T, PH=35, MH=5, Ywt=[1, 1], Uwt=[0.3, 0.3])
        r, N = np.array([0.5, -0.3]), 1200  # open-loop poles exp(-4/60): slow input-disturbance rejection
    assert np.max(np.abs(interconnect(mpc.model, mpc).poles)) < 1
    y, u = closed_loop(P, mpc, r, N, T, d_y=lambda k: np.array([0.002, -0.001]) * (k >= N // 3),
                       d_u=lambda k: np.array([0.0005, 0.0]) * (k >= 2 * N // 3))
    np.testing.assert_allclose(y[-1], r, rtol=0, atol=1e-8)
    np.testing.assert_allclose(y[-1], y[-2], rtol=0, atol=1e-10)  # settled, not passing through


# ------------------------------------------------------------------ constrained
def test_qp_equals_unconstrained_when_no_limit_is_active():
    """Model0, PH = 35, MH = 5: the QP (Clarabel, limits far away) gives the closed-form plan to 1e-8
    along a closed-loop trajectory."""
    P = model0()
    mpc_c = MPC(P, T0, **TUNE, u_min=-10, u_max=10, du_min=-5, du_max=5, y_min=-10, y_max=10)
    mpc_u = MPC(P, T0, **TUNE)
    A, B, C, _ = P.discretize(T0)
    x = np.zeros(A.shape[0])
    for k in range(40):
        y = C @ x + (np.array([0.002, 0.0]) if k > 20 else 0.0)
        d_c, st, info = mpc_c.plan(R0, y)
        d_u, st_u, _ = mpc_u.plan(R0, y)
        assert st == "optimal" and st_u == "unconstrained"
        np.testing.assert_allclose(d_c, d_u, rtol=0, atol=1e-8)
        u = mpc_c.step(R0, y)
        mpc_u.step(R0, y)
        x = A @ x + B @ u
    assert all(s == "optimal" for s in mpc_c.statuses) and len(mpc_c.log) == 40
    # the shortcut: the unconstrained optimum is feasible, so it is used without a solve
    mpc_s = MPC(P, T0, **TUNE, u_min=-10, u_max=10, skip_qp_when_inactive=True)
    assert mpc_s.plan(R0, np.zeros(2))[1] == "unconstrained"


def _direct_cvxpy_plan(mpc, r, y):
    """The MPC QP written directly in dU with cvxpy (no parametric machinery, no change of variables)."""
    F = mpc.free_response(y)
    dU = cp.Variable(mpc.MH * mpc.m)
    wy, wu = np.tile(mpc.Ywt, mpc.PH), np.tile(mpc.Uwt, mpc.MH)
    Yhat = F + mpc.Theta @ dU
    U = np.tile(mpc.u_prev, mpc.MH) + np.kron(np.tril(np.ones((mpc.MH, mpc.MH))), np.eye(mpc.m)) @ dU
    cons = [dU <= np.tile(mpc.du_max, mpc.MH), dU >= np.tile(mpc.du_min, mpc.MH),
            U <= np.tile(mpc.u_max, mpc.MH), U >= np.tile(mpc.u_min, mpc.MH),
            Yhat <= np.tile(mpc.y_max, mpc.PH), Yhat >= np.tile(mpc.y_min, mpc.PH)]
    obj = cp.sum_squares(cp.multiply(wy, np.tile(r, mpc.PH) - Yhat)) + cp.sum_squares(cp.multiply(wu, dU))
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert prob.status == "optimal"
    return dU.value


def test_active_limits_hold_and_match_cvxpy():
    """With active u, du and y limits: the Clarabel plan satisfies every limit (<= 1e-7), matches the
    registry's cvxpy backend and a directly written cvxpy QP (1e-6), and satisfies the KKT conditions
    (the equality-constrained QP of its active rows has the same minimiser, with nonnegative multipliers)."""
    P = model0()
    mc = MPC(P, T0, **TUNE, **ACTIVE)
    mv = MPC(P, T0, **TUNE, **ACTIVE, solver="cvxpy")
    A, B, C, _ = P.discretize(T0)
    x = np.zeros(A.shape[0])
    active: set[str] = set()
    for _k in range(12):
        y = C @ x
        d1, s1, i1 = mc.plan(R0, y)
        d2, s2, _ = mv.plan(R0, y)
        assert s1 == "optimal" and s2 in ("optimal", "acceptable")
        assert mc.limits_hold(d1, y, tol=1e-7)
        assert i1["residual"] <= 1e-7
        np.testing.assert_allclose(d1, d2, rtol=0, atol=1e-6)
        np.testing.assert_allclose(d1, _direct_cvxpy_plan(mc, R0, y), rtol=0, atol=1e-6)
        # KKT on the active set: the equality-constrained QP (rows at their bound) has the same minimiser,
        # and its multipliers are nonnegative
        H, g, G, h = mc.qp_data(R0, y)
        act = np.flatnonzero(h - G @ d1 < 1e-7)
        active |= {tag for tag, rows in mc.limit_rows.items() if np.intersect1d(rows, act).size}
        nv, na = d1.size, act.size
        K = np.block([[H, G[act].T], [G[act], np.zeros((na, na))]])
        sol = np.linalg.lstsq(K, np.concatenate([-g, h[act]]), rcond=None)[0]
        np.testing.assert_allclose(sol[:nv], d1, rtol=0, atol=1e-6)
        assert np.all(sol[nv:] >= -1e-6 * max(1.0, np.abs(sol[nv:]).max(initial=0.0)))
        mv.step(R0, y)
        x = A @ x + B @ mc.step(R0, y)
    assert {"du_max", "u_max", "y_max"} <= active  # every kind of limit was active in some step
    assert len(mc.log) == 12


def test_constrained_closed_loop_respects_input_limits_with_delays():
    """Shell fractionator (dead times): the applied inputs and moves stay within their limits."""
    P = shell_fractionator()
    mpc = MPC(P, 4.0, PH=35, MH=5, Ywt=[1, 1], Uwt=[0.3, 0.3], u_min=-0.1, u_max=0.1, du_min=-0.02, du_max=0.02)
    y, u = closed_loop(P, mpc, np.array([0.5, -0.3]), 80, 4.0)
    du = np.diff(np.vstack([np.zeros(2), u]), axis=0)
    assert np.all(np.abs(u) <= 0.1 + 1e-7) and np.all(np.abs(du) <= 0.02 + 1e-7)
    assert np.max(np.abs(u)) > 0.099  # the input limit is reached
    assert set(mpc.statuses) <= {"optimal", "acceptable"}


@pytest.mark.parametrize("fallback", ["hold", "clip"])
def test_infeasible_qp_reports_and_falls_back(fallback):
    """Output limits that no move can reach: the status is reported, the fallback applied and logged."""
    P = model0()
    mpc = MPC(P, T0, **TUNE, u_min=-0.001, u_max=0.001, y_min=-1.0, y_max=-0.5, fallback=fallback,
              output_limits="hard")
    with pytest.warns(MPCWarning, match="infeasible"):
        u = mpc.step(R0, np.zeros(2))
    assert mpc.log[-1]["status"] == "infeasible" and mpc.log[-1]["fallback"] == fallback
    if fallback == "hold":
        np.testing.assert_array_equal(u, 0.0)
    else:
        assert np.all(np.abs(u) <= 0.001) and np.any(u != 0)


# ------------------------------------------------------------------ parametric QPs
def _small_qp(solver):
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    A = np.vstack([np.eye(2), -np.eye(2), [[1.0, 1.0]]])
    b = np.array([1.0, 1.0, 1.0, 1.0, 0.0])
    cones = [Cone("nonnegative", 4, "box"), Cone("zero", 1, "sum")]
    return compile_parametric_qp(P, np.zeros(2), A, b, cones, q_params={"c": np.eye(2)},
                                 b_params={"s": np.array([0, 0, 0, 0, 1.0])}, solver=solver)


@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
def test_parametric_qp_updates_match_fresh_solutions(solver):
    """min x'Px/2 + c'x, |x| <= 1, x1 + x2 = s: the updated solver gives the closed-form optimum for each
    new (c, s) (line search on x1 = t, x2 = s - t, clipped to the box)."""
    qp = _small_qp(solver)
    rng = np.random.default_rng(0)
    for _ in range(5):
        c, s = rng.normal(size=2) * 2, rng.uniform(-1.5, 1.5)
        x, status, info = qp.solve({"c": c, "s": [s]})
        assert status == "optimal" and info["residual"] <= 1e-8 and not info["rebuilt"]
        # 1-D problem in t: f(t) = [t, s-t] P [t, s-t]/2 + c.[t, s-t], t in [max(-1, s-1), min(1, s+1)]
        a = 2.0 - 2 * 0.5 + 1.0
        g0 = 0.5 * s - 1.0 * s + c[0] - c[1]
        t = np.clip(-g0 / a, max(-1, s - 1), min(1, s + 1))
        np.testing.assert_allclose(x, [t, s - t], atol=1e-7)


@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
def test_parametric_soc_projection(solver):
    """min ||x + q||^2 / 2 over the ball ||x - c|| <= 1 (a second-order cone with c in b): the projection of
    -q onto the ball, for scaled and unscaled solves alike (x over 1e-4 .. 1e3)."""
    A = np.vstack([np.zeros((1, 2)), -np.eye(2)])
    qp = compile_parametric_qp(np.eye(2), np.zeros(2), A, np.array([1.0, 0.0, 0.0]), [Cone("soc", 3, "ball")],
                               q_params={"q": np.eye(2)}, b_params={"c": np.vstack([np.zeros((1, 2)), -np.eye(2)])},
                               solver=solver)
    rng = np.random.default_rng(1)
    for scale in (1e-4, 1.0, 1e3):
        q, c = rng.normal(size=2) * scale, rng.normal(size=2) * scale
        v = -q - c
        expect = c + v / max(1.0, np.linalg.norm(v))
        x, status, info = qp.solve({"q": q, "c": c})
        assert status in ("optimal", "acceptable") and info["residual"] <= 1e-7 * max(1.0, scale)
        np.testing.assert_allclose(x, expect, rtol=1e-7, atol=1e-9 * max(1.0, scale))


def test_parametric_qp_reports_infeasible_and_refuses_bad_params():
    qp = _small_qp("clarabel")
    x, status, info = qp.solve({"c": [0.0, 0.0], "s": [3.0]})  # x1 + x2 = 3 with |x| <= 1
    assert status == "infeasible" and not info["ok"]
    with pytest.raises(InputError, match="missing parameters"):
        qp.solve({"c": [0.0, 0.0]})
    with pytest.raises(InputError, match="unknown parameters"):
        qp.solve({"c": [0.0, 0.0], "s": [0.0], "w": [1.0]})
    with pytest.raises(InputError, match="parameter 'c'"):
        qp.solve({"c": [0.0], "s": [0.0]})
    with pytest.raises(InputError, match="cones take"):
        compile_parametric_qp(np.eye(2), np.zeros(2), np.eye(2), np.ones(2), [Cone("nonnegative", 1, "x")])
    with pytest.raises(InputError, match="kinds"):
        compile_parametric_qp(np.eye(2), np.zeros(2), np.eye(3)[:, :2], np.ones(3), [Cone("psd", 2, "x")])
    box = [Cone("nonnegative", 2, "x")]
    with pytest.raises(InputError, match="P must be symmetric"):
        compile_parametric_qp([[1.0, 1.0], [0.0, 1.0]], np.zeros(2), np.eye(2), np.ones(2), box)
    with pytest.raises(InputError, match="P must be positive semidefinite"):
        compile_parametric_qp([[1.0, 0.0], [0.0, -1.0]], np.zeros(2), np.eye(2), np.ones(2), box)
    with pytest.raises(SolverError, match="no parametric"):
        compile_parametric_qp(np.eye(2), np.zeros(2), np.eye(2), np.ones(2), [Cone("nonnegative", 2, "x")],
                              solver="ipopt")


# ------------------------------------------------------------------ refusals
@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(PH=5, MH=6), "MH .*<= PH"),
    (dict(PH=5, MH=0), "MH .*>= 1"),
    (dict(PH=0, MH=0), "MH .*>= 1"),
    (dict(PH=5.5, MH=2), "PH must be an integer"),
    (dict(Ywt=[1.0]), "Ywt must have one weight per output: length 2"),
    (dict(Ywt=[1.0, -1.0]), "Ywt must be finite and >= 0"),
    (dict(Uwt=[1.0, 1.0, 1.0]), "Uwt must have one weight per input: length 2"),
    (dict(Uwt=[-0.1, 1.0]), "Uwt must be finite and >= 0"),
    (dict(Uwt=[[1.0, 0.5], [0.5, 1.0]]), "Uwt as a matrix must be diagonal"),
    (dict(u_min=1.0, u_max=0.0), "u_min must be <= u_max"),
    (dict(du_min=0.1), "du_min must be <= 0 <= du_max"),
    (dict(y_max=[1.0, 2.0, 3.0]), "y_max must be a scalar or a vector of length 2"),
    (dict(u_max=np.nan), "u_max must not contain NaN"),
    (dict(fallback="zero"), "fallback must be one of"),
])
def test_refusals_name_the_parameter(kwargs, match):
    args = {**TUNE, **kwargs}
    with pytest.raises(InputError, match=match):
        MPC(model0(), T0, **args)


def test_refusals_model():
    with pytest.raises(InputError, match="T .*required"):
        MPC(model0(), **TUNE)
    A, B, C, _ = model0().discretize(T0)
    with pytest.raises(InputError, match="D must be zero"):
        MPC((A, B, C, np.ones((2, 2))), T0, **TUNE)
    with pytest.raises(InputError, match="Uwt: the QP Hessian"):
        # a dead time longer than the horizon: no move reaches the outputs, Uwt = 0 leaves no curvature
        MPC(LinearPlant([[[(1.0, 10.0, 100.0)]]]), 4.0, PH=5, MH=2, Ywt=[1.0], Uwt=[0.0])
    with pytest.raises(InputError, match=r"smallest eigenvalue 1e-14 is at most 1e-12 max\(1, largest 1e-14\)"):
        # positive but tiny move weights where no move reaches the outputs: not exactly singular, yet no curvature
        MPC(LinearPlant([[[(1.0, 10.0, 100.0)]]]), 4.0, PH=5, MH=2, Ywt=[1.0], Uwt=[1e-7])
    with pytest.raises(InputError, match="r must have shape"):
        MPC(model0(), T0, **TUNE).step([1.0, 2.0, 3.0], [0.0, 0.0])


def test_reset_at_a_steady_input():
    """reset(u0) starts the model at the steady state of u0: with y = G u0 measured, the plan is zero."""
    P = model0()
    mpc = MPC(P, T0, **TUNE)
    u0 = np.array([0.003, 0.002])
    mpc.reset(u0)
    np.testing.assert_allclose(mpc.model_state, P.steady_state(u0, T0), atol=1e-12)
    u = mpc.step(P.gain() @ u0, P.gain() @ u0)
    np.testing.assert_allclose(u, u0, rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="integrator"):
        MPC((np.eye(1), np.ones((1, 1)), np.ones((1, 1))), 1.0, PH=3, MH=1, Ywt=[1], Uwt=[1]).reset([1.0])


def test_discrete_model_object_and_tuple_agree():
    """A discrete model given as (A, B, C, D) or as an object with A, B, C, T gives the same controller."""
    A, B, C, D = model0().discretize(T0)

    class Fitted:  # a fitted model: a plain object with a discrete state space
        def __init__(self):
            self.A, self.B, self.C, self.D, self.T = A, B, C, D, T0

    k1 = MPC((A, B, C, D), T0, **TUNE).gain()
    k2 = MPC(Fitted(), **TUNE).gain()
    k3 = MPC(model0(), T0, **TUNE).gain()
    for a, b, c in zip(k1, k2, k3, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    with pytest.raises(InputError, match="differs"):
        MPC(Fitted(), 10.0, **TUNE)


def test_unconstrained_mpc_plugs_into_closed_loop_block():
    """ClosedLoop(plant, mpc.as_linear_controller()) (the design block, (2.130)-(2.131)) gives the periodic
    y = H r with H from crident.systems.sensitivities, and u with y = P u in periodic steady state."""
    from crident.formulations import ClosedLoop, CrestFactor, Formulation, LinearSteadyState, Multisine

    from crident.signals.layouts import zippered

    P = model0()
    mpc = MPC(P, T0, **TUNE)

    class _H:  # the setpoint -> y map of the loop, as a plant-like object
        def line_response(self, indices, Ns, T_):
            return sensitivities(P, mpc, lines=(np.asarray(indices), Ns)).H

    lay = zippered(2, 60, T0, 6)
    f = Formulation(blocks=[Multisine(lay, name="r"), ClosedLoop(P, mpc.as_linear_controller()),
                            CrestFactor(("u", "y"))])
    ref = Formulation(blocks=[Multisine(lay, name="r"), LinearSteadyState(_H(), input="r", name="y"),
                              CrestFactor(("y",))])
    x = f.initial_point(np.random.default_rng(0))
    ev = f.evaluate(x)
    assert ev.feasible(1e-12)
    er = ref.evaluate({"r.phase": x["r.phase"], "objective.t": [3.0]})
    np.testing.assert_allclose(ev.signals["y"], er.signals["y"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ev.signals["y"], P.periodic_steady_state(ev.signals["u"], T0), rtol=0, atol=1e-9)


@pytest.mark.parametrize("shape", [(1, 2), (2, 1)])
def test_non_square_plants(shape):
    """p != m: the controller, its QP and S/H have the right shapes; with m > p the loop keeps a marginal
    mode at DC (refused there, with the reason)."""
    el = {(1, 2): [[(1.0, 10.0, 2.0), (0.5, 5.0, 0.0)]], (2, 1): [[(1.0, 10.0, 2.0)], [(0.5, 5.0, 0.0)]]}[shape]
    P = LinearPlant(el)
    p, m = shape
    mpc = MPC(P, 1.0, PH=10, MH=3, Ywt=np.ones(p), Uwt=0.1 * np.ones(m), u_min=-1, u_max=1)
    S, H, _ = sensitivities(P, mpc, lines=(np.arange(1, 5), 20))
    assert S.shape == H.shape == (4, p, p)
    np.testing.assert_allclose(S + H, np.broadcast_to(np.eye(p), S.shape), atol=1e-12)
    u = mpc.step(np.ones(p), np.zeros(p))
    assert u.shape == (m,) and mpc.statuses == ["optimal"]
    assert mpc.as_linear_controller().loop_responses(np.arange(1, 3), 20, 1.0)[0].shape == (2, m, p)
    if m > p:
        with pytest.raises(InputError, match="marginal mode at z = 1"):
            sensitivities(P, mpc, lines=(np.arange(0, 2), 20))


def test_simulate_loop_runs_both_forms_alike():
    """Through ``crident.control.simulate_loop``: the unconstrained MPC as a LinearController (poles checked
    first) and the constrained QP controller with inactive limits give the same closed loop (1e-8)."""
    from crident.control import simulate_loop

    P = model0()
    r = np.tile([1.0, -0.5], (60, 1))
    lin = simulate_loop(P, MPC(P, T0, **TUNE).as_linear_controller(), r, T=T0)
    qp = simulate_loop(P, MPC(P, T0, **TUNE, u_min=-50, u_max=50, y_min=-50, y_max=50), r, T=T0)
    assert lin.stable and qp.stable
    np.testing.assert_allclose(qp.u, lin.u, atol=1e-8)
    np.testing.assert_allclose(qp.y, lin.y, atol=1e-8)
    assert np.all(np.abs(lin.offset) < 1e-6)
