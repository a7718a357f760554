"""Soft output limits of the MPC (crident.control.mpc, ``output_limits="soft"``, the default).

The issue's case: a first-order model of gain 1 controlling a plant of gain 1.2 (both ``tau = 3`` min, a dead time
of 2 min, ``T = 1`` min), ``PH = 30``, ``MH = 3``, ``Ywt = 1``, ``Uwt = 1``, ``|du| <= 0.2``, ``y_max = 0.95`` and the
setpoint at the limit, ``r = 0.95``.  With hard limits 92 of 100 QPs are infeasible and the hold fallback leaves
``y`` at 1.0834; with soft limits no step is infeasible and ``y`` settles at the limit.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
import pytest
from crident.plants import LinearPlant
from crident.plants.named import model0, shell_fractionator
from crident.solvers.conic import Cone
from crident.solvers.parametric import compile_parametric_qp

from crident.control import MPC, MoDMPC, MPCWarning
from crident.control.mpc import SLACK_TOL
from crident.errors import InputError

OK = ("optimal", "acceptable")
TIGHT = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
"""Clarabel tolerances under which the soft and the hard QP's plans are compared to 1e-8 (at the default 1e-10
both stop up to ~6e-8 from the exact optimum, the same distance for both; measured on the cases below)."""


def issue_case(mode: str, r: float = 0.95, N: int = 100, **kw):
    """The issue's 1x1 mismatch loop (module notes): ``(mpc, y, u)``, ``y`` and ``u`` of shape ``(N,)``."""
    model, plant = LinearPlant([[(1.0, 3.0, 2.0)]]), LinearPlant([[(1.2, 3.0, 2.0)]])
    mpc = MPC(model, 1.0, PH=30, MH=3, Ywt=[1.0], Uwt=[1.0], du_min=-0.2, du_max=0.2, y_max=0.95,
              output_limits=mode, **kw)
    return (mpc, *loop(mpc, plant, 1.0, np.array([r]), N))


def loop(mpc: MPC, plant: LinearPlant, T: float, r: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    A, B, C, _ = plant.discretize(T)
    x = np.zeros(A.shape[0])
    ys, us = [], []
    for _ in range(N):
        y = C @ x
        u = mpc.step(r, y)
        x = A @ x + B @ u
        ys.append(y)
        us.append(u)
    return np.squeeze(np.array(ys)), np.squeeze(np.array(us))


def smallest_slack(mpc: MPC, y: np.ndarray) -> float:
    """The least ``eps`` with which some plan meets the soft QP's rows (an LP written directly with cvxpy on the
    rows of ``qp_data``, without the fixed rows)."""
    _, _, G, h = mpc.qp_data(np.zeros(mpc.p), y)
    keep = np.setdiff1d(np.arange(G.shape[0]), mpc.fixed_output_rows)
    V = np.zeros(G.shape[0])
    for tag, ecr in (("y_max", mpc.ecr_max), ("y_min", mpc.ecr_min)):
        rows = mpc.limit_rows.get(tag, np.zeros(0, dtype=int))
        finite = np.isfinite(np.tile(mpc.y_max if tag == "y_max" else mpc.y_min, mpc.PH))
        V[rows] = np.tile(ecr, mpc.PH)[finite]
    d, e = cp.Variable(G.shape[1]), cp.Variable()
    prob = cp.Problem(cp.Minimize(e), [G[keep] @ d - cp.multiply(V[keep], e) <= h[keep], e >= 0])
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert prob.status == "optimal"
    return float(e.value)


# ------------------------------------------------------------------ the issue's case
def test_issue_case_hard_limits_reproduce_the_failure():
    """Hard output limits (today's behaviour): 92 of 100 steps infeasible, u held, y left at 1.0834."""
    with pytest.warns(MPCWarning, match="infeasible"):
        mpc, y, u = issue_case("hard")
    bad = [rec for rec in mpc.log if rec["status"] not in OK]
    assert len(bad) == 92 and all(rec["fallback"] == "hold" for rec in bad)
    assert abs(y[-1] - 1.0834) < 1e-4 and np.ptp(u[-80:]) == 0.0  # held for good
    assert mpc.soft is False and np.all(mpc.slacks == 0.0)


@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
@pytest.mark.parametrize("r", [0.95, 0.9])
def test_issue_case_soft_limits_track(solver, r):
    """Soft output limits: no step infeasible, no fallback; y settles on its setpoint (at or below the limit):
    |y - r| <= 1e-3 from step 25 on and 1e-6 at the end.  The overshoot (the plant's 20 % more gain, seen two
    samples late) peaks at 0.9952 (r = 0.95) and 0.9637 (r = 0.9).  The predictions of the next two samples,
    which no move changes (the dead time), are the soft QP's fixed rows."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", MPCWarning)
        mpc, y, _ = issue_case("soft", r=r, solver=solver)
    assert mpc.soft and set(mpc.statuses) <= set(OK) and all(rec["fallback"] is None for rec in mpc.log)
    np.testing.assert_array_equal(mpc.fixed_output_rows, mpc.limit_rows["y_max"][:2])
    assert np.max(np.abs(y[25:] - r)) <= 1e-3 and abs(y[-1] - r) <= 1e-6
    peak = {0.95: 0.9952, 0.9: 0.9637}[r]
    assert abs(y.max() - peak) < 1e-4
    assert np.all(mpc.slacks <= SLACK_TOL)  # the moves can always keep the later predictions at the limit


# ------------------------------------------------------------------ exact penalty
@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
def test_slack_only_where_the_hard_qp_is_infeasible(solver):
    """No dead time (tau = 5, r = 1 above y_max = 0.95, PH = 10, MH = 3, Uwt = 0.1, |du| <= 0.2, gain 1 vs 1.2):
    step by step a hard MPC at the same state decides.  Where it is feasible the soft plan is its plan (1e-6
    at the default tolerances) with eps <= SLACK_TOL; where it is infeasible eps > 0 is the least slack any plan
    needs (an LP, 1e-7: the default weight is above the exact-penalty threshold there too).  The loop settles at
    the limit (1e-6) with no infeasible step, where the hard MPC fails at 92 of 100 steps."""
    model, plant = LinearPlant([[(1.0, 5.0, 0.0)]]), LinearPlant([[(1.2, 5.0, 0.0)]])
    kw = dict(PH=10, MH=3, Ywt=[1.0], Uwt=[0.1], du_min=-0.2, du_max=0.2, y_max=0.95, solver=solver)
    soft, hard = MPC(model, 1.0, **kw), MPC(model, 1.0, output_limits="hard", **kw)
    A, B, C, _ = plant.discretize(1.0)
    x, r, infeasible, ys = np.zeros(A.shape[0]), np.array([1.0]), [], []
    for k in range(40):
        y = C @ x
        hard.set_state(soft.model_state, soft.u_prev)
        dh, st_h, _ = hard.plan(r, y)
        ds, st, info = soft.plan(r, y)
        assert st in OK
        if st_h in OK:
            assert info["slack"] <= SLACK_TOL and info["hard_status"] is None
            np.testing.assert_allclose(ds, dh, rtol=0, atol=1e-6)
        else:
            assert st_h == "infeasible" and info["hard_status"] == "infeasible"
            infeasible.append(k)
            assert info["slack"] > 1e-3
            assert abs(info["slack"] - smallest_slack(soft, y)) <= 1e-7
        x = A @ x + B @ soft.step(r, y)
        ys.append(y[0])
    assert infeasible == [8, 9]
    np.testing.assert_array_equal(np.flatnonzero(soft.slacks > SLACK_TOL), infeasible)
    assert abs(ys[-1] - 0.95) <= 1e-6
    hard.reset()
    with pytest.warns(MPCWarning):
        loop(hard, plant, 1.0, r, 100)
    assert sum(s not in OK for s in hard.statuses) == 92


@pytest.mark.parametrize("case", ["model0", "shell"])
def test_soft_and_hard_give_the_same_moves_when_feasible(case):
    """On loops where every hard QP is feasible and the output limits are active (Model0 with ACTIVE's limits;
    the Shell fractionator with y_max = [0.45, 0.1]): the soft and the hard MPC give the same moves to 1e-8 (at
    tolerances 1e-12), the slack is 0 to 1e-9, and the output limits bind in some step."""
    if case == "model0":
        P, T, r = model0(), 15.0, np.array([0.01, -0.01])
        kw = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[1.0, 1.0], u_min=-0.008, u_max=0.008, du_min=-0.004,
                  du_max=0.004, y_min=[-0.011, -0.02], y_max=[0.0102, 0.02])
    else:
        P, T, r = shell_fractionator(), 4.0, np.array([0.5, -0.3])
        kw = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[0.3, 0.3], du_min=-0.02, du_max=0.02, y_min=-0.35,
                  y_max=[0.45, 0.1])
    soft = MPC(P, T, options=TIGHT, **kw)
    hard = MPC(P, T, options=TIGHT, output_limits="hard", **kw)
    A, B, C, _ = P.discretize(T)
    x, binding = np.zeros(A.shape[0]), 0
    for _ in range(30):
        y = C @ x
        hard.set_state(soft.model_state, soft.u_prev)
        dh, st_h, _ = hard.plan(r, y)
        ds, st, info = soft.plan(r, y)
        assert st_h == "optimal" and st == "optimal"
        np.testing.assert_allclose(ds, dh, rtol=0, atol=1e-8)
        assert abs(info["slack"]) <= 1e-9
        _, _, G, h = hard.qp_data(r, y)
        yrows = np.concatenate([hard.limit_rows[t] for t in ("y_max", "y_min")])
        binding += bool(np.any(h[yrows] - G[yrows] @ dh < 1e-7))
        x = A @ x + B @ soft.step(r, y)
    assert binding >= 1


def test_two_by_two_mismatch_case_tracks():
    """2x2: the Shell fractionator (dead times 14-28 min, T = 4) as the model of a plant with 1.2 times its
    gains, setpoints at the limits y_max = r = [0.5, 0.3], |du| <= 0.05.  Hard: 75 of 80 QPs infeasible and y
    far above its limits; soft: none, y at its setpoints (1e-4), slack > 0 only in a few steps, each of them
    one where the hard QP at that state is infeasible."""
    S = shell_fractionator()
    plant = LinearPlant([[[(1.2 * K, tau, th) for K, tau, th in el] for el in row] for row in S.elements])
    kw = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[0.3, 0.3], du_min=-0.05, du_max=0.05, y_max=[0.5, 0.3])
    r = np.array([0.5, 0.3])
    hard = MPC(S, 4.0, output_limits="hard", **kw)
    with pytest.warns(MPCWarning):
        y_h, _ = loop(hard, plant, 4.0, r, 80)
    assert sum(s not in OK for s in hard.statuses) == 75 and np.all(y_h[-1] > r + 0.3)
    soft, check = MPC(S, 4.0, **kw), MPC(S, 4.0, output_limits="hard", **kw)
    A, B, C, _ = plant.discretize(4.0)
    x, ys = np.zeros(A.shape[0]), []
    for _ in range(80):
        y = C @ x
        check.set_state(soft.model_state, soft.u_prev)
        feasible = check.plan(r, y)[1] in OK
        u = soft.step(r, y)
        assert soft.log[-1]["status"] in OK
        if feasible:
            assert soft.log[-1]["slack"] <= SLACK_TOL
        x = A @ x + B @ u
        ys.append(y)
    assert 1 <= np.sum(soft.slacks > SLACK_TOL) <= 8
    np.testing.assert_allclose(ys[-1], r, rtol=0, atol=1e-4)


def test_slack_weight_trade_off_and_the_hard_check():
    """Model0 with y limits no input can reach (|u| <= 0.001, y_max = -0.5): the slack falls as the weight grows
    and from the weight 100 on it is the least slack (LP, 1e-8); doubling the equal-concern V halves it (1e-8).
    On a feasible step a weight far below the threshold gives eps > 0, so the step solves the hard QP and
    applies its plan (``hard_status`` logged, slack 0)."""
    P, R0 = model0(), np.array([0.01, -0.01])
    kw = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[1.0, 1.0], u_min=-0.001, u_max=0.001, y_min=-1.0, y_max=-0.5)
    eps = []
    for w in (1e-2, 1.0, 100.0, None):
        d, st, info = MPC(P, 15.0, slack_weight=w, **kw).plan(R0, np.zeros(2))
        assert st == "optimal" and info["hard_status"] == "infeasible"
        eps.append(info["slack"])
    least = smallest_slack(MPC(P, 15.0, **kw), np.zeros(2))
    assert eps[0] > eps[1] > eps[2] and least > 0.4
    np.testing.assert_allclose(eps[2:], least, rtol=0, atol=1e-8)
    d2, _, info2 = MPC(P, 15.0, ecr=2.0, **kw).plan(R0, np.zeros(2))
    assert abs(info2["slack"] - least / 2) <= 1e-8
    # a weight below the exact-penalty threshold on a feasible step: the hard QP's plan is applied
    act = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[1.0, 1.0], u_min=-0.008, u_max=0.008, du_min=-0.004,
               du_max=0.004, y_min=[-0.011, -0.02], y_max=[0.0102, 0.02])
    low, hard = MPC(P, 15.0, slack_weight=1e-9, **act), MPC(P, 15.0, output_limits="hard", **act)
    A, B, C, _ = P.discretize(15.0)
    x, checked = np.zeros(A.shape[0]), 0
    for _ in range(12):
        y = C @ x
        hard.set_state(low.model_state, low.u_prev)
        dh = hard.plan(R0, y)[0]
        dl, st, info = low.plan(R0, y)
        if info["hard_status"] is not None:
            checked += 1
            assert st == info["hard_status"] == "optimal" and info["slack"] == 0.0
            np.testing.assert_allclose(dl, dh, rtol=0, atol=1e-10)
        x = A @ x + B @ low.step(R0, y)
    assert checked >= 1 and checked == sum(rec["hard_status"] is not None for rec in low.log)


def test_ecr_zero_keeps_a_limit_hard_and_the_log():
    """V = 0 on every limit is the hard QP (no slack variable); the log carries the slack fields."""
    P, R0 = model0(), np.array([0.01, -0.01])
    kw = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[1.0, 1.0], u_min=-0.001, u_max=0.001, y_min=-1.0, y_max=-0.5)
    mpc = MPC(P, 15.0, ecr={"y_min": 0.0, "y_max": [0.0, 0.0]}, **kw)
    assert mpc.soft is False and mpc.qp.qp.n == 10
    with pytest.warns(MPCWarning, match="infeasible"):
        mpc.step(R0, np.zeros(2))
    rec = mpc.log[-1]
    assert rec["status"] == "infeasible" and rec["slack"] == 0.0 and rec["hard_status"] is None
    soft = MPC(P, 15.0, ecr=[1.0, 0.5], **kw)
    assert soft.soft and soft.qp.qp.n == 11
    soft.step(R0, np.zeros(2))
    assert soft.log[-1]["slack"] > 0 and soft.log[-1]["slack_weight"] > 0 and soft.statuses == ["optimal"]


def test_modmpc_takes_soft_limits():
    """MoD-MPC passes the options on: its local MPC is soft by default and logs the slack."""
    from crident.estimation.mod import MoDModel

    rng = np.random.default_rng(4)
    u = rng.uniform(-1, 1, size=(400, 1))
    y = np.zeros((400, 1))
    for k in range(1, 400):
        y[k] = 0.7 * y[k - 1] + np.tanh(u[k - 1])
    mod = MoDModel(1, 1, 1, k_min=10, k_max=80).fit(u, y, 1.0)
    kw = dict(PH=5, MH=2, Ywt=[1], Uwt=[0.5], du_min=-0.05, du_max=0.05, y_min=3.0)
    soft, hard = MoDMPC(mod, **kw), MoDMPC(mod, output_limits="hard", **kw)
    assert soft.mpc.soft and not hard.mpc.soft
    yk = np.zeros(1)
    for _ in range(5):
        uk = soft.step([3.5], yk)
        yk = 0.7 * yk + np.tanh(uk)
    assert set(soft.statuses) <= set(OK) and all(rec["slack"] > 0 for rec in soft.log)


# ------------------------------------------------------------------ refusals, parametric scale
@pytest.mark.parametrize("kwargs, match", [
    (dict(output_limits="medium"), "output_limits"),
    (dict(slack_weight=0.0), "slack_weight"),
    (dict(slack_weight=float("nan")), "slack_weight"),
    (dict(ecr=-1.0), "ecr"),
    (dict(ecr=[1.0, 1.0, 1.0]), "ecr"),
    (dict(ecr={"y_top": 1.0}), "ecr"),
    (dict(ecr={"y_max": [1.0, float("inf")]}), r"ecr\['y_max'\]"),
])
def test_refusals_name_the_parameter(kwargs, match):
    with pytest.raises(InputError, match=match):
        MPC(model0(), 15.0, PH=10, MH=2, Ywt=[1, 1], Uwt=[1, 1], y_max=1.0, **kwargs)


@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
def test_parametric_scale_exclude(solver):
    """An entry of q left out of the scale (a penalty weight, 1e6 on x1 >= 0): alpha comes from the other entries
    and the floor, and the solution is the problem's own (the division by alpha is exact) to 1e-12.  (Without
    the exclusion alpha = 1e6 and both backends report "optimal" with x0 off by 0.27.)"""
    A = np.vstack([np.eye(2), -np.eye(2)])
    qp = compile_parametric_qp(np.diag([1.0, 0.0]), np.zeros(2), A, np.array([1.0, 1.0, 1.0, 0.0]),
                               [Cone("nonnegative", 4, "box")],
                               q_params={"c": np.array([[1.0], [0.0]]), "w": np.array([[0.0], [1.0]])},
                               solver=solver, scale_exclude=[1])
    params = {"c": [-0.3], "w": [1e6]}
    assert qp.scale_of(params) == pytest.approx(0.3, rel=1e-15)
    x, st, info = qp.solve(params)
    assert st in OK and info["scale"] == pytest.approx(0.3, rel=1e-15)
    np.testing.assert_allclose(x, [0.3, 0.0], rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="scale_exclude"):
        compile_parametric_qp(np.eye(2), np.zeros(2), A, np.ones(4), [Cone("nonnegative", 4, "box")],
                              solver=solver, scale_exclude=[2])
