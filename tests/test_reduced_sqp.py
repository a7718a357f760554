"""The ``reduced-sqp`` backend (``crident.solvers.reduced_sqp``): its dense QP, the diagonal Lagrangian curvature,
first-order optimality and limits of its designs, and its place in ``solver="auto"``.

Small Jacobsen-Skogestad designs (Ns = 120, 20 lines) with limits that bind; each solve takes well under a
second except the Ipopt comparison.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from crident.formulations import Formulation
from crident.formulations.algebra import CasadiOps
from crident.formulations.named import min_cf_u, min_max_cf
from crident.plants import jacobsen_skogestad
from crident.solvers import choose, solve
from crident.solvers.reduced import ReducedSpace
from crident.solvers.reduced_sqp import dense_qp, reduced_sqp, sqp_space

from crident.errors import InputError
from crident.signals.layouts import modified_zippered, zippered


def _layout(Ns: int = 120):
    return modified_zippered(2, Ns, 8.0, 10, na=10, gamma=70.0, hf=0.1, coefficient="power", amplitude=0.00118)


def _tight(Ns: int = 120, lift: bool = True) -> Formulation:
    """Limits that bind: |y| <= 1.6 rms(y), |dy| <= 0.9 rms(y), |du| <= 0.2 (random phases violate them)."""
    L = _layout(Ns)
    P = jacobsen_skogestad()
    ry = float(np.max(ReducedSpace(min_max_cf(L, P)).fixed_rms["y"]))
    return min_max_cf(L, P, max_du=0.2, max_abs_y=1.6 * ry, max_dy=0.9 * ry, lift=lift)


def _start(f: Formulation, seed: int) -> dict[str, np.ndarray]:
    R = ReducedSpace(f)
    return {R.phase_name: f.initial_point(np.random.default_rng(seed))[R.phase_name]}


# ------------------------------------------------------------------------------------------ the dense QP
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dense_qp_meets_its_kkt_conditions_and_clarabel(seed: int) -> None:
    import cvxpy as cp

    rng = np.random.default_rng(seed)
    n, m = 30, 90
    A = rng.standard_normal((m, n))
    b = rng.random(m) + 0.05
    h = np.r_[rng.random(n - 2), 0.0, 0.0]  # two variables without curvature (the epigraph level, the slack)
    c = rng.standard_normal(n)
    lo = np.r_[-np.ones(n - 1), 0.0]
    hi = np.r_[np.ones(n - 2), np.inf, np.inf]
    x, z, status, _it = dense_qp(h, c, A, b, lo, hi, tol=1e-10)
    assert status == "optimal"
    assert np.max(A @ x - b) <= 1e-9 and np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9)
    assert np.min(z) >= 0
    # stationarity: the remaining gradient is a bound multiplier of the right sign at an active bound
    g = h * x + c + A.T @ z
    free = (x > lo + 1e-7) & (x < hi - 1e-7)
    assert np.max(np.abs(g[free]), initial=0.0) <= 1e-7
    assert np.all(g[x <= lo + 1e-7] >= -1e-7) and np.all(g[x >= hi - 1e-7] <= 1e-7)
    assert abs(float(z @ (A @ x - b))) <= 1e-8  # complementarity
    X = cp.Variable(n)
    prob = cp.Problem(cp.Minimize(c @ X + 0.5 * cp.sum(cp.multiply(h, cp.square(X)))),
                      [A @ X <= b, X[: n - 1] >= lo[: n - 1], X[n - 1] >= 0, X[: n - 2] <= hi[: n - 2]])
    prob.solve(solver=cp.CLARABEL)
    assert float(c @ x + 0.5 * np.sum(h * x * x)) == pytest.approx(prob.value, abs=1e-7)


def _random_qp(seed: int, n: int = 30, m: int = 90):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n))
    b = rng.random(m) + 0.05
    c = rng.standard_normal(n)
    lo = np.r_[-np.ones(n - 1), 0.0]
    hi = np.r_[np.ones(n - 2), np.inf, np.inf]
    return rng, A, b, c, lo, hi


@pytest.mark.parametrize("seed", [0, 1])
def test_dense_qp_from_a_start_and_with_a_dense_hessian_meets_clarabel(seed: int) -> None:
    import cvxpy as cp

    rng, A, b, c, lo, hi = _random_qp(seed)
    n = c.size
    U = rng.standard_normal((8, n - 2))
    H = np.zeros((n, n))
    H[: n - 2, : n - 2] = U.T @ U + np.diag(0.1 * rng.random(n - 2))  # dense, the last two variables linear
    X = cp.Variable(n)
    cons = [A @ X <= b, X[: n - 1] >= lo[: n - 1], X[n - 1] >= 0, X[: n - 2] <= hi[: n - 2]]
    ref = cp.Problem(cp.Minimize(c @ X + 0.5 * cp.quad_form(X, cp.psd_wrap(H))), cons)
    ref.solve(solver=cp.CLARABEL)
    x, z, status, _it = dense_qp(H, c, A, b, lo, hi, tol=1e-10)
    assert status == "optimal" and np.min(z) >= 0 and np.max(A @ x - b) <= 1e-9
    assert float(c @ x + 0.5 * x @ H @ x) == pytest.approx(ref.value, abs=1e-7)
    g = H @ x + c + A.T @ z  # stationarity off the active bounds
    free = (x > lo + 1e-7) & (x < hi - 1e-7)
    assert np.max(np.abs(g[free]), initial=0.0) <= 1e-7
    # the SQP's form (a level column -1 with cost 1, an elastic slack with cost 2): from a start that meets every
    # row (the zero step with the level and the slack above the rows) it reaches the cold start's optimum
    h = np.r_[rng.random(n - 2), 0.0, 0.0]
    A2 = A.copy()
    A2[:, n - 2] = -1.0
    A2[:, n - 1] = -np.abs(A[:, n - 1])
    c2 = np.r_[c[: n - 2], 1.0, 2.0]
    cold, _z, st1, _ = dense_qp(h, c2, A2, b, lo, hi, tol=1e-10)
    x0 = np.r_[np.zeros(n - 2), 1e-3 - float(np.min(b)), 1e-3]
    warm, _z2, st2, _ = dense_qp(h, c2, A2, b, lo, hi, tol=1e-10, x0=x0)
    assert st1 == st2 == "optimal"
    obj = lambda v: float(c2 @ v + 0.5 * np.sum(h * v * v))  # noqa: E731
    assert obj(warm) == pytest.approx(obj(cold), abs=1e-8)
    assert np.max(A2 @ warm - b) <= 1e-9 and np.max(np.abs(warm - cold)) <= 1e-5
    with pytest.raises(InputError, match="x0"):
        dense_qp(h, c, A, b, lo, hi, x0=np.zeros(3))


def _sqp_like_qp(seed: int, n: int = 40, mt: int = 300, ml: int = 200):
    """The SQP's QP on random data: ``min tau + 2 s + d' diag(h) d / 2`` with target rows ``J d - tau <= -y``,
    elastic limit rows ``G d - s <= -g`` and a box ``|d| <= 0.3``; few of the many rows are active."""
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((mt, n))
    G = rng.standard_normal((ml, n))
    y = 1.0 + 0.2 * rng.random(mt)  # the rows' values at the zero step: a few near the top
    g = -0.3 * rng.random(ml)  # limit rows below their bounds, a few near them
    A = np.vstack([np.hstack([J, -np.ones((mt, 1)), np.zeros((mt, 1))]),
                   np.hstack([G, np.zeros((ml, 1)), -np.ones((ml, 1))])])
    b = np.r_[-y, -g]
    h = np.r_[1.0 + rng.random(n), 0.0, 0.0]
    c = np.r_[np.zeros(n), 1.0, 2.0]
    lo = np.r_[np.full(n, -0.3), -np.inf, 0.0]
    hi = np.r_[np.full(n, 0.3), np.inf, np.inf]
    x0 = np.r_[np.zeros(n), float(np.max(y)) + 1e-3, 1e-3]
    return h, c, A, b, lo, hi, x0, y, g


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_working_set_qp_is_the_whole_qp_and_meets_clarabel(seed: int) -> None:
    import cvxpy as cp
    from crident.solvers.reduced_sqp import working_set_qp

    h, c, A, b, lo, hi, x0, y, g = _sqp_like_qp(seed)
    n = c.size
    m = b.size
    work = np.r_[y >= np.max(y) - 0.01, g >= -0.01]  # the top rows only: too few, rows must join
    x, z, status, _it, info = working_set_qp(h, c, A, b, lo, hi, work, tol=1e-10, x0=x0)
    assert status == "optimal" and info["rounds"] >= 2 and info["rows"] < m
    full, zf, st_full, _ = dense_qp(h, c, A, b, lo, hi, tol=1e-10, x0=x0)
    assert st_full == "optimal"
    obj = lambda v: float(c @ v + 0.5 * np.sum(h * v * v))  # noqa: E731
    assert obj(x) == pytest.approx(obj(full), abs=1e-8)
    assert np.max(np.abs(x - full)) <= 1e-5
    # the KKT conditions of the whole QP, with a multiplier for every row
    assert z.shape == (m,) and np.min(z) >= 0
    assert np.max(A @ x - b) <= 1e-9  # every row met, also those never in the working set
    grad = h * x + c + A.T @ z
    free = (x > lo + 1e-7) & (x < hi - 1e-7)
    assert np.max(np.abs(grad[free]), initial=0.0) <= 1e-7
    assert np.all(grad[x <= lo + 1e-7] >= -1e-7) and np.all(grad[x >= hi - 1e-7] <= 1e-7)
    assert abs(float(z @ (A @ x - b))) <= 1e-8
    assert np.max(np.abs(z - zf)) <= 1e-5 * (1.0 + np.max(zf))  # the same multipliers as the whole QP's
    X = cp.Variable(n)
    ref = cp.Problem(cp.Minimize(c @ X + 0.5 * cp.sum(cp.multiply(h, cp.square(X)))),
                     [A @ X <= b, X[: n - 2] >= lo[: n - 2], X[: n - 2] <= hi[: n - 2], X[n - 1] >= 0])
    ref.solve(solver=cp.CLARABEL)
    assert obj(x) == pytest.approx(ref.value, abs=1e-7)
    # a working set that holds the active rows needs one round; max_rounds=1 is the whole QP at once
    act = zf > 1e-8
    x1, _z1, st1, _i1, info1 = working_set_qp(h, c, A, b, lo, hi, act | work, tol=1e-10, x0=x0)
    assert st1 == "optimal" and info1["rounds"] == 1 and obj(x1) == pytest.approx(obj(full), abs=1e-8)
    _x2, _z2, _s2, _i2, info2 = working_set_qp(h, c, A, b, lo, hi, work, tol=1e-10, x0=x0, max_rounds=1)
    assert info2 == {"rounds": 1, "rows": m}
    with pytest.raises(InputError, match="work"):
        working_set_qp(h, c, A, b, lo, hi, work[:5])


def test_reduced_sqp_working_set_gives_the_whole_qps_iterates() -> None:
    """The SQP with the working-set QP and with every selected row in one QP take the same steps (the same QP
    solutions to the interior point's tolerance, differences that grow slowly over the iterations)."""
    f = _tight()
    R = sqp_space(f)
    th0 = R.theta(_start(f, 0))
    opts = {"warm": "none", "max_iter": 12, "restore_iter": 0, "qp_tol": 1e-10}
    a, _sa, st_a = reduced_sqp(R, th0, {**opts, "working_set": 0.002})
    b, _sb, st_b = reduced_sqp(R, th0, {**opts, "working_set": None})
    assert st_a["iterations"] == st_b["iterations"] == 12
    assert st_a["qp_rows_mean"] < st_b["qp_rows_mean"]  # fewer rows per QP
    diff = np.abs(np.asarray(st_a["objective"]) - np.asarray(st_b["objective"]))
    # the QPs agree to the interior point's tolerance; the iterates' small differences then grow slowly
    assert np.max(diff[:4]) <= 1e-6 and np.max(diff) <= 1e-4
    assert abs(R.objective(a) - R.objective(b)) <= 1e-4


def test_projection_correction_cancels_the_active_rows_linearisation_error() -> None:
    from crident.solvers.reduced_sqp import _projection_correction

    rng = np.random.default_rng(5)
    n, k = 40, 15
    J = rng.standard_normal((k, n))
    e = 1e-3 * rng.standard_normal(k)
    hd = 0.5 + rng.random(n)
    d = 0.01 * rng.standard_normal(n)
    dc = _projection_correction(J, e, hd, d, radius=1.0)
    delta = dc - d
    assert np.max(np.abs(J @ delta + e)) <= 1e-8 * np.max(np.abs(e))  # J delta = -e (round-off of the Cholesky solve)
    # the least change in the metric diag(hd): delta = H^-1 J' y, so any other solution is no shorter
    y = np.linalg.lstsq((J / hd) @ J.T, -e, rcond=None)[0]
    assert np.allclose(delta, (J.T @ y) / hd, rtol=1e-8, atol=1e-14)
    other = delta + np.linalg.svd(J)[2][-1] * 1e-3  # add a null-space direction of J
    assert float(other @ (hd * other)) > float(delta @ (hd * delta))
    assert np.max(np.abs(_projection_correction(J, 1e3 * e, hd, d, radius=0.05))) <= 0.05  # clipped to the box


# ------------------------------------------------------------------------------------------ the curvature
def test_phase_hessian_is_diagonal_and_equals_casadi() -> None:
    f = _tight(lift=False)
    R = ReducedSpace(f)
    rng = np.random.default_rng(3)
    th = R.theta(f.initial_point(rng))
    ctx = f.build(CasadiOps("MX"))
    theta = ctx.var_expr[R.phase_name]
    G = {s: rng.standard_normal((R.Ns, R.widths[s])) for s in R.signals}
    expr = sum(ca.sum1(ca.sum2(ctx.signals[s] * ca.DM(G[s]))) for s in R.signals)
    H = np.asarray(ca.Function("h", [theta], [ca.hessian(expr, theta)[0]])(th))
    mine = R.phase_hessian_diagonal(th, G)
    scale = float(np.max(np.abs(H)))
    assert float(np.max(np.abs(H - np.diag(np.diag(H))))) <= 1e-12 * scale  # exactly diagonal
    assert float(np.max(np.abs(mine - np.diag(H)))) <= 1e-10 * scale
    # and the central difference of the gradient along a random direction
    v = rng.standard_normal(R.n)
    e = 1e-5
    fd = (R.vjp(th + e * v, G) - R.vjp(th - e * v, G)) / (2 * e)
    assert float(np.max(np.abs(fd - mine * v))) <= 1e-6 * float(np.max(np.abs(mine * v)))


# ------------------------------------------------------------------------------------------ the backend
def _first_order_gap(R: ReducedSpace, th: np.ndarray, radius: float = 1e-3, margin: float = 1e-5) -> float:
    """The decrease of the merit ``F + 10 max(0, g / bound + margin)`` that its linearisation at ``th`` promises
    within a box of ``radius`` (a HiGHS LP over every sample and limit row near the peaks, the limits elastic and
    tightened by ``margin`` relative, as the SQP's QP rows are): zero at a first-order (KKT) point, of order
    ``radius`` times the merit's slope elsewhere."""
    from scipy.optimize import linprog

    xs = R.samples(th)
    rows_a, rows_b = [], []
    F = R.objective(th)
    for t in R.targets:
        r = float(np.sqrt(np.mean(xs[t.signal][:, t.channel] ** 2))) if t.rms is None else t.rms
        y = xs[t.signal][:, t.channel] / r
        k = np.flatnonzero(np.abs(y) >= F * 0.9)
        sg = np.sign(y[k])
        J = R.sample_jacobian(th, t.signal, k, np.full(k.size, t.channel)) * (sg / r)[:, None]
        rows_a.append(np.hstack([J, -np.ones((k.size, 1)), np.zeros((k.size, 1))]))
        rows_b.append(-sg * y[k])
    viol = 0.0
    for lim in R.limits:
        g = np.asarray(lim.rows(xs[lim.signal]))
        kk, jj = np.nonzero(g >= -0.1 * np.max(np.abs(lim.bound)))
        sc = float(np.max(np.abs(lim.bound)))
        J = R.sample_jacobian(th, lim.signal, kk, np.asarray(lim.channels)[jj], move=lim.move) * (lim.sign / sc)
        rows_a.append(np.hstack([J, np.zeros((kk.size, 1)), -np.ones((kk.size, 1))]))
        rows_b.append(-g[kk, jj] / sc - margin)
        viol = max(viol, float(np.max(g / sc + margin, initial=0.0)))
    cost = np.r_[np.zeros(R.n), 1.0, 10.0]
    lp = linprog(cost, A_ub=np.vstack(rows_a), b_ub=np.concatenate(rows_b),
                 bounds=[(-radius, radius)] * R.n + [(None, None), (0.0, None)], method="highs")
    assert lp.status == 0
    return F + 10.0 * viol - float(lp.fun)


@pytest.mark.parametrize("options", [{}, {"curvature": "clip"}, {"curvature": "zero"},
                                     {"trial_rows": "full"},
                                     {"curvature_negative": 0.25, "trial_rows": "rejected", "radius_rule": "step"}])
def test_reduced_sqp_design_is_verified_and_first_order_optimal(options: dict) -> None:
    # every curvature model and trust-region rule changes the path, not the point it must reach: a verified
    # first-order point of the min-max
    f = _tight()
    x0 = _start(f, 0)
    R = sqp_space(f)
    th0 = R.theta(x0)
    assert R.max_violation(th0) > 1e-4  # the start violates the limits
    # a variant gets a longer restoration phase: on this small model the row and radius variants' paths end in
    # it, and 30 iterations (the default) stopped them short of a first-order point (gap 1.3e-4 to 1.7e-4)
    r = solve(f, solver="reduced-sqp", x0=x0, options={**options, "restore_iter": 100} if options else {})
    # the default converges; a variant may end on the stagnation stop ("acceptable"), still at a first-order point
    assert r.ok and r.solver == "reduced-sqp"
    assert (r.status == "optimal") if not options else (r.status in ("optimal", "acceptable"))
    lim = {k: v for k, v in r.residuals.items() if k.startswith("limit_")}
    assert lim and max(lim.values()) <= 1e-6  # every limit verified by the registry
    th = R.theta(r.values)
    assert r.objective == pytest.approx(R.objective(th), rel=1e-12)
    # first order: within a box of 1e-3 rad the linearisation promises (almost) nothing, against a clear
    # decrease at the start
    assert _first_order_gap(R, th) <= (2e-5 if not options else 6e-5)  # measured 5e-6; the variants' 2e-5 to 5e-5
    assert _first_order_gap(R, th0) > 1e-3


def test_reduced_sqp_at_or_below_reduced_al_and_near_ipopt() -> None:
    f = _tight()
    x0 = _start(f, 1)
    sqp = solve(f, solver="reduced-sqp", x0=x0)
    al = solve(f, solver="reduced-al", x0=x0, options={"p_schedule": (8, 32), "inner_maxiter": 100,
                                                       "polish_maxiter": 30})
    ipopt = solve(f, solver="ipopt", x0=x0)
    assert sqp.ok and al.ok and ipopt.ok
    # two local methods from one start: the SQP's screened warm-start variant ends in a basin 0.03 % above the
    # augmented Lagrangian's here (its other variant, not chosen by the screening, at 1.4766 against 1.4831)
    assert sqp.objective <= al.objective * 1.001
    # the same local problem from the same start: within 0.5 % of Ipopt's crest factor (or below)
    assert sqp.objective <= ipopt.objective * 1.005


def test_fused_warm_start_evaluator_equals_the_augmented_lagrangian() -> None:
    """The warm start's one-pass evaluator gives the value and gradient of the generic lp surrogate under the
    augmented Lagrangian (every limit family, multipliers on some rows, several p)."""
    from crident.solvers.reduced import AugmentedLagrangian, LpSurrogate
    from crident.solvers.reduced_al import _row_scales
    from crident.solvers.reduced_sqp import _FusedAL, _target_rms

    f = _tight()
    R = sqp_space(f)
    rng = np.random.default_rng(3)
    th = R.theta(_start(f, 3))
    sc = _row_scales(R)
    fal = _FusedAL(R, _target_rms(R, th), sc, 1e-5)
    lam_f = [np.abs(rng.standard_normal((R.Ns, len(r.channels)))) * (rng.random((R.Ns, len(r.channels))) < 0.2)
             for r in R.limits]
    for p, mu in ((8.0, 0.3), (32.0, 10.0)):
        v0, g0 = R.value_grad(th, AugmentedLagrangian(R, LpSurrogate(R, p), lam_f, mu, sc, 1e-5))
        v1, g1 = fal(th, p, np.hstack(lam_f), mu)
        assert v1 == pytest.approx(v0, rel=1e-12)
        assert np.max(np.abs(g1 - g0)) <= 1e-11 * np.max(np.abs(g0))
        assert np.max(np.abs(g0)) > 0.0
    g_rows = fal.rows(fal.samples(th)[0])
    ref = np.hstack([np.asarray(r.rows(R.samples(th)[r.signal])) / s + 1e-5 for r, s in zip(R.limits, sc, strict=True)])
    assert np.allclose(g_rows, ref, rtol=0, atol=1e-13)


def test_warm_start_variants_continue_the_path_of_least_screened_merit() -> None:
    """With several warm-start variants the design is the one the variant of least merit after the screening
    reaches on its own (the paths are resumed, not restarted)."""
    f = _tight()
    R = sqp_space(f)
    th0 = R.theta(_start(f, 4))
    mus = (0.3, 1.0, 3.0)
    th, status, st = reduced_sqp(R, th0, {"warm_mu": mus, "screen_iter": 5})
    sc = st["screen"]
    assert sc["chosen"] == int(np.argmin(sc["merit"])) and len(sc["merit"]) == 3
    alone = [reduced_sqp(R, th0, {"warm_mu": mu}) for mu in mus]
    k = sc["chosen"]
    assert np.array_equal(th, alone[k][0]) and status == alone[k][1]
    assert st["iterations"] > alone[k][2]["iterations"]  # the other variants' screening iterations counted
    assert R.max_violation(th) <= 1e-6


def test_reduced_sqp_refuses_what_it_does_not_cover() -> None:
    snow = min_cf_u(zippered(2, 60, 1.0, 6, na=3), max_abs_u=3.0)  # free phases only: fine
    assert sqp_space(snow).n == ReducedSpace(snow).n
    from crident.formulations import CrestFactor, Multisine

    L = zippered(2, 60, 1.0, 6, na=3, snow=(0.5, 2.0))
    f = Formulation(Multisine(L, free="phases+snow"), objective=CrestFactor(("u",)))
    assert ReducedSpace(f).scale_name is not None
    with pytest.raises(InputError, match="free phases only"):
        sqp_space(f)
    with pytest.raises(InputError, match="unknown"):
        solve(_tight(), solver="reduced-sqp", options={"max_iters": 3})
    with pytest.raises(InputError, match="warm_p"):
        solve(_tight(), solver="reduced-sqp", options={"warm_p": (8, 9)})
    with pytest.raises(InputError, match="warm_mu"):
        solve(_tight(), solver="reduced-sqp", options={"warm_mu": ()})
    with pytest.raises(InputError, match="warm_mu"):
        solve(_tight(), solver="reduced-sqp", options={"warm_mu": (1.0, -2.0)})
    with pytest.raises(InputError, match="correction"):
        solve(_tight(), solver="reduced-sqp", options={"correction": "qp"})
    with pytest.raises(InputError, match="theta0"):
        reduced_sqp(sqp_space(_tight()), np.zeros(3))


def test_auto_takes_reduced_sqp_for_constrained_crest_factors_only() -> None:
    assert choose(_tight()) == "reduced-sqp"
    assert choose(min_cf_u(zippered(2, 60, 1.0, 6, na=3), max_abs_u=3.0)) == "reduced-sqp"
    assert choose(min_cf_u(zippered(2, 60, 1.0, 6, na=3))) == "polya"  # unconstrained: Pólya as before
    L = _layout()
    assert choose(min_max_cf(L, jacobsen_skogestad())) != "reduced-sqp"  # no limits: not handed to it
    r = solve(_tight(), x0=_start(_tight(), 2))
    assert r.solver == "reduced-sqp" and r.ok


def test_screened_multistart_polishes_the_best_screened_starts() -> None:
    from crident.solvers import strategies

    f = _tight()
    kw = {"starts": 6, "seed": 4, "polish": 2}
    r = strategies.screened_multistart(f, **kw)
    screen, polished = r.history[0], r.history[1:]
    assert screen["stage"] == "screen" and len(screen["scores"]) == 6
    order = np.argsort(screen["scores"], kind="stable")[:2].tolist()
    assert screen["polished"] == order and [h["index"] for h in polished] == order
    assert r.ok and r.solver == "reduced-sqp" and r.max_residual <= 1e-6
    assert r.objective == min(h["objective"] for h in polished if h["feasible"])
    for h in polished:  # a polish from a screened point that meets the limits never ends above it
        if screen["violations"][h["index"]] <= 1e-6:
            assert h["objective"] <= screen["objectives"][h["index"]] + 1e-9
    # seeded: the same starts give the same screening
    again = strategies.screened_multistart(f, starts=6, seed=4, polish=1)
    assert again.history[0]["scores"] == screen["scores"]
    with pytest.raises(InputError, match="polish"):
        strategies.screened_multistart(f, starts=3, polish=4)


def test_reduced_sqp_refuses_a_model_whose_qps_exceed_the_memory_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    import re

    from crident.solvers.reduced_sqp import QP_ROWS_PER_SAMPLE, check_qp_memory, qp_memory_estimate

    from crident.signals.limits import format_bytes

    f = _tight()
    sp = sqp_space(f)
    n, m = sp.n + 2, int(QP_ROWS_PER_SAMPLE * sp.Ns)
    need = qp_memory_estimate(sp)
    assert need == 8 * (3 * m * n + 2 * n * n)  # the formula, by hand
    assert check_qp_memory(sp, need) == need  # at the budget: taken
    with pytest.raises(InputError, match=rf"^reduced-sqp: the dense QPs of this model \(n = {sp.n} phases, Ns = 120\) "
                                         rf"need about {re.escape(format_bytes(need))}, above the memory budget of "
                                         rf"{re.escape(format_bytes(need - 1))}; .*solver='reduced-al'"):
        solve(f, solver="reduced-sqp", options={"memory_budget": need - 1})
    monkeypatch.setenv("CRIDENT_MEMORY_BUDGET", str(need // 2))  # the environment's budget when no option
    with pytest.raises(InputError, match="above the memory budget"):
        reduced_sqp(sp, np.zeros(sp.n))
    with pytest.raises(InputError, match="memory_budget"):
        solve(f, solver="reduced-sqp", options={"memory_budget": -1.0})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dense_qp_on_a_growing_working_set_is_the_whole_qp(seed: int) -> None:
    """``dense_qp(work=...)``: from too few rows (the top ones, a few of the active ones missing) the rows the
    iterate violates join without a restart; the answer meets the whole QP's KKT conditions and equals the
    whole QP's solution, with fewer rows in the normal matrix."""
    h, c, A, b, lo, hi, x0, y, g = _sqp_like_qp(seed)
    m = b.size
    full, zf, st_full, it_full = dense_qp(h, c, A, b, lo, hi, tol=1e-10, x0=x0)
    assert st_full == "optimal"
    work = np.r_[y >= np.max(y) - 0.01, g >= -0.01]
    assert np.sum(zf[~work] > 1e-6) >= 3  # active rows left out: they must join
    info: dict[str, int] = {}
    x, z, status, _it = dense_qp(h, c, A, b, lo, hi, tol=1e-10, x0=x0, work=work, info=info)
    assert status == "optimal" and info["joined"] >= 3 and info["rows"] < m
    assert info["rows"] == int(work.sum()) + info["joined"]
    assert z.shape == (m,) and np.min(z) >= 0
    assert np.max(A @ x - b) <= 1e-9  # every row met, also those never in the set
    grad = h * x + c + A.T @ z
    free = (x > lo + 1e-7) & (x < hi - 1e-7)
    assert np.max(np.abs(grad[free]), initial=0.0) <= 1e-7
    assert np.all(grad[x <= lo + 1e-7] >= -1e-7) and np.all(grad[x >= hi - 1e-7] <= 1e-7)
    assert abs(float(z @ (A @ x - b))) <= 1e-10 * (info["rows"] + 2 * c.size)  # the stopping rule's gap
    obj = lambda v: float(c @ v + 0.5 * np.sum(h * v * v))  # noqa: E731
    assert obj(x) == pytest.approx(obj(full), abs=1e-8)
    assert np.max(np.abs(x - full)) <= 1e-5 and np.max(np.abs(z - zf)) <= 1e-5 * (1.0 + np.max(zf))
    # every row in the set from the start: the plain interior point, step for step
    x1, z1, st1, it1 = dense_qp(h, c, A, b, lo, hi, tol=1e-10, x0=x0, work=np.ones(m, dtype=bool))
    assert st1 == "optimal" and it1 == it_full and np.array_equal(x1, full) and np.array_equal(z1, zf)
    with pytest.raises(InputError, match="work"):
        dense_qp(h, c, A, b, lo, hi, work=work[:5])


def test_reduced_sqp_growing_working_set_gives_the_whole_qps_iterates() -> None:
    """The SQP with the growing working set (``working_set_grow``) and with every selected row in one QP take the
    same steps (the same QP solutions to the interior point's tolerance), on fewer rows."""
    f = _tight()
    R = sqp_space(f)
    th0 = R.theta(_start(f, 0))
    opts = {"warm": "none", "max_iter": 12, "restore_iter": 0, "qp_tol": 1e-10, "stall_iter": 0}
    a, _sa, st_a = reduced_sqp(R, th0, {**opts, "working_set": 0.002, "working_set_grow": True})
    b, _sb, st_b = reduced_sqp(R, th0, {**opts, "working_set": None})
    assert st_a["iterations"] == st_b["iterations"] == 12
    assert st_a["qp_rows_mean"] < 0.8 * st_b["qp_rows_mean"] and st_a["qp_rounds"] == 12
    diff = np.abs(np.asarray(st_a["objective"]) - np.asarray(st_b["objective"]))
    assert np.max(diff[:4]) <= 1e-6 and np.max(diff) <= 1e-4
    assert abs(R.objective(a) - R.objective(b)) <= 1e-4


def test_reduced_sqp_stagnation_stop_says_so() -> None:
    """With a loose stagnation test the SQP stops early, feasible, as 'acceptable' with ``stalled`` set; without
    it it runs on."""
    f = _tight()
    R = sqp_space(f)
    th0 = R.theta(_start(f, 0))
    opts = {"warm": "none", "max_iter": 60, "restore_iter": 0}
    a, sa, st_a = reduced_sqp(R, th0, {**opts, "stall_iter": 3, "stall_tol": 0.05})
    b, _sb, st_b = reduced_sqp(R, th0, {**opts, "stall_iter": 0})
    assert st_a["stalled"] and sa == "acceptable" and not st_a["converged"]
    assert not st_b["stalled"] and st_b["iterations"] > st_a["iterations"]
    assert R.max_violation(a) <= 1e-6 and R.max_violation(b) <= 1e-6
