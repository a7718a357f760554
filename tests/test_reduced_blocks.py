"""The reduced space's closed loops, time-domain stages and Weyl rows against the CasADi model.

Each model is built with CasADi (the graph Ipopt differentiates).  Where the model has lifted variables (a
closed loop's per-line amplitudes, a NARX predictor's outputs) the reference is the implicit function of the
model's own equality rows: ``v(theta)`` is the numpy completion, and ``dv/dtheta = -C_v^-1 C_theta`` from
CasADi's Jacobians of those rows; every signal's Jacobian is then ``S_theta + S_v dv/dtheta``.  The reduced
space's samples, batched and single vector-Jacobian products, forward derivatives and Weyl rows must equal
them to 1e-10 relative.  The refusals name the block; the ``reduced-al`` backend solves a small Weyl design
that the registry verifies.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from crident.formulations.algebra import CasadiOps
from crident.formulations.controllers import pi_with_decoupler
from crident.formulations.weyl import LoopFromRest, RecursionFromRest
from crident.plants import ARXModel, NARXModel, model0
from crident.plants.narx import NARXOrders
from crident.solvers import backend, solve
from crident.solvers.reduced import ReducedSpace, RowsLse

from crident import formulations as F
from crident.errors import InputError
from crident.signals import layouts
from crident.systems import interconnect

RTOL = 1e-10
NS = 24
LIMITS = {"max_abs_u": 1.0, "max_du": 0.5, "max_abs_y": 1.0, "max_dy": 0.3}


def _close(a: np.ndarray, b: np.ndarray, rtol: float = RTOL) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    assert float(np.max(np.abs(a - b))) <= rtol * scale, float(np.max(np.abs(a - b))) / scale


def _arx() -> ARXModel:
    A = np.array([[[-0.7, 0.1], [0.05, -0.6]]])
    B = np.array([[[0.5, 0.2], [0.3, -0.6]], [[0.1, 0.0], [0.0, 0.1]]])
    return ARXModel(A, B, 1, 1.0, name="arx2x2")


def _narx() -> NARXModel:
    o = NARXOrders.create(2, 2, 1, 0, 1, 0, 1)  # linear and quadratic in y(k-1), u(k-1), u(k)
    rng = np.random.default_rng(0)
    th = [0.05 * rng.uniform(-1, 1, 15) for _ in range(2)]
    th[0][1] += 0.5
    th[1][2] += 0.4
    th[0][3] += 0.6
    th[1][4] -= 0.6
    return NARXModel(th, o, 1.0, name="small narx")


def _reference(f: F.Formulation, R: ReducedSpace, x: dict[str, np.ndarray]):
    """CasADi values and Jacobians (w.r.t. theta) of every signal and constraint family at ``x``, through the
    implicit function of the equality rows where there are lifted variables."""
    g = F.Formulation(blocks=f.blocks, lift=False)
    ctx = g.build(CasadiOps("MX"))
    names = [R.phase_name] + ([R.scale_name] if R.scale_name else [])
    theta = ca.vertcat(*[ctx.var_expr[k] for k in names])
    full = g.complete(x)
    full = {**full, **{k: v for k, v in g.evaluate(full).values.items() if k not in full}}
    lifted = [k for k in ctx.variables if k in ctx.lifted]
    others = [k for k in ctx.variables if k not in names and k not in ctx.lifted]
    v = ca.vertcat(*[ctx.var_expr[k] for k in lifted]) if lifted else ca.MX(0, 1)
    o = ca.vertcat(*[ctx.var_expr[k] for k in others]) if others else ca.MX(0, 1)
    th = R.theta(full)
    vv = np.concatenate([np.asarray(full[k], dtype=float).reshape(-1) for k in lifted]) if lifted else np.zeros(0)
    ov = np.concatenate([np.asarray(full[k], dtype=float).reshape(-1) for k in others]) if others else np.zeros(0)
    eq = ca.vertcat(*[c.lhs - ca.DM(c.bound) for c in ctx.constraints if c.kind == "eq"]) if lifted else None
    if lifted:
        fn = ca.Function("eq", [theta, v, o], [eq, ca.jacobian(eq, v), ca.jacobian(eq, theta)])
        r0, Cv, Ct = (np.asarray(a) for a in fn(th, vv, ov))
        assert np.max(np.abs(r0)) <= 1e-9 * max(1.0, float(np.max(np.abs(vv))))  # the completion solves them
        dv = -np.linalg.solve(Cv, Ct)
    else:
        dv = np.zeros((0, R.n))

    def value_jac(expr: ca.MX) -> tuple[np.ndarray, np.ndarray]:
        e = ca.vec(expr)
        fn = ca.Function("s", [theta, v, o], [e, ca.jacobian(e, theta), ca.jacobian(e, v)])
        val, Jt, Jv = (np.asarray(a) for a in fn(th, vv, ov))
        return val.reshape(-1), Jt + (Jv @ dv if lifted else 0.0)

    sig = {s: value_jac(ctx.signals[s]) for s in ctx.signals}
    rows = {c.name: value_jac(c.lhs - ca.DM(c.bound)) for c in ctx.constraints if c.kind == "le"}
    return th, sig, rows, full


def _check(f: F.Formulation, x: dict[str, np.ndarray], seed: int = 0) -> ReducedSpace:
    R = ReducedSpace(f)
    rng = np.random.default_rng(seed)
    th, sig, rows, full = _reference(f, R, x)
    xs = R.samples(th)
    checked = 0
    for s, (val, J) in sig.items():
        if s not in xs:
            continue
        _close(xs[s].reshape(-1, order="F"), val)
        G = rng.standard_normal(xs[s].shape)
        _close(R.vjp(th, {s: G}), J.T @ G.reshape(-1, order="F"))
        d = rng.standard_normal(R.n)
        _close(R.jvp(th, d)[s].reshape(-1, order="F"), J @ d)
        # batched: three weight arrays at once equal three single products
        Gb = rng.standard_normal((3, *xs[s].shape))
        _close(R.vjp(th, {s: Gb}), np.stack([R.vjp(th, {s: Gb[i]}) for i in range(3)]))
        checked += 1
    assert checked >= 2
    mine = R.limit_rows(th)
    for lim in R.limits:  # limit rows on any signal, and signal_jacobian of their samples
        val, J = rows[lim.name]
        _close(mine[lim.name].reshape(-1, order="F"), val)
        k = np.arange(R.Ns)
        c = np.full(R.Ns, lim.channels[0])
        Js = R.signal_jacobian(th, lim.signal, k, c, move=lim.move) * lim.sign
        _close(Js, J[: R.Ns])
    if R.rows_objective is not None:  # the Weyl rows: the block's cos/sin rows at t = 0, in mean units
        W = R.rows_objective
        blk = R.objective_block
        h = R.objective_rows(th) * W.scale
        fams = [f"{blk.name}.cos_upper", f"{blk.name}.sin_upper"]
        fams += [f"{blk.name}.cos_lower"] if W.cos_lower else []
        fams += [f"{blk.name}.sin_lower"] if W.sin_lower else []
        t = float(full[f"{blk.name}.t"][0])
        ref = np.concatenate([rows[n][0] + t for n in fams])
        Jref = np.vstack([rows[n][1] for n in fams])  # t is not a function of theta
        _close(h, ref)
        idx = np.sort(rng.choice(W.n_rows, size=min(25, W.n_rows), replace=False))
        _close(R.objective_rows_jacobian(th, idx) * W.scale, Jref[idx])
        assert R.objective(th) == pytest.approx(f.evaluate(full).objective, rel=1e-12)
        fun = RowsLse(R, 50.0)  # the surrogate's gradient against the rows' Jacobian
        val, grad = R.value_grad(th, fun)
        hh = R.objective_rows(th)
        mx = max(float(hh.max()), W.eps)
        e = np.exp(50.0 * (hh - mx))
        Z = e.sum() + np.exp(50.0 * (W.eps - mx))
        assert val == pytest.approx(np.log(Z / (W.n_rows + 1)) / 50.0 + mx, rel=1e-12)
        _close(grad, (e / Z) @ (Jref / W.scale))
    return R


def _start(f: F.Formulation, signal: str = "u", seed: int = 0) -> dict[str, np.ndarray]:
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    x0 = F.weyl_start_points(lay, 1, seed=seed, signal=signal, formulation=f)
    return x0[0] if isinstance(x0, list) else x0


# ------------------------------------------------------------------------------------------ models
def _closed_loop() -> tuple[F.Formulation, dict[str, np.ndarray]]:
    P = model0()
    C, D = pi_with_decoupler(P, lam=25.0, tau=75.0, T=15.0)
    lay = layouts.zippered(2, 70, 15.0, 9, na=8, snow=(0.0, 3.0), amplitude=0.3)
    lim = [F.MoveLimit("u", 0.5), F.AmplitudeLimit("u", max_abs=0.5), F.MoveLimit("y", 0.5),
           F.AmplitudeLimit("y", max_abs=0.5)]
    f = F.Formulation(blocks=[F.Multisine(lay, free="phases+snow", name="r"), F.ClosedLoop(P, C, D, lift=True),
                              F.CrestFactor(("u", "y"), lift_rms=True), *lim], lift=False)
    return f, f.initial_point(np.random.default_rng(2))


def _weyl_from_rest(two_sided: bool, half: bool = False) -> tuple[F.Formulation, dict[str, np.ndarray]]:
    lay = F.weyl_layout(2, NS, 15.0, 2, amplitude=0.01)
    f = F.weyl_design(lay, model0(), L=2, box=1.0, two_sided=two_sided, half=half, **LIMITS)
    return f, _start(f)


def _weyl_loop_from_rest() -> tuple[F.Formulation, dict[str, np.ndarray]]:
    P = model0()
    C, _D = pi_with_decoupler(P, lam=25.0, tau=75.0, T=15.0)
    loop = interconnect(P, C.as_linear_controller(), T=15.0).channels("r")
    lay = F.weyl_layout(2, NS, 15.0, 2, amplitude=0.5)
    pred = LoopFromRest(loop, input="r", outputs=2, unlifted="y_points")
    f = F.weyl_design(lay, predictor=pred, L=2, box=1.0, signal="r", mean=True, **LIMITS)
    return f, _start(f, signal="r")


def _weyl_narx(kind: str, two_sided: bool = True) -> tuple[F.Formulation, dict[str, np.ndarray]]:
    model = _arx() if kind == "arx" else _narx()
    pred = (F.ARXPredictor(model, transient="leading-cycle") if kind == "arx"
            else F.NARXPredictor(model, transient="leading-cycle"))
    lay = F.weyl_layout(2, NS, 1.0, 2, amplitude=1.0)
    f = F.weyl_design(lay, predictor=pred, L=2, box=1.0, two_sided=two_sided, mean=True, **LIMITS)
    return f, F.weyl_feasible_start(f, _start(f))


def _arx_periodic() -> tuple[F.Formulation, dict[str, np.ndarray]]:
    lay = layouts.zippered(2, NS, 1.0, 4, na=2)
    f = F.Formulation(blocks=[F.Multisine(lay), F.ARXPredictor(_arx()), F.CrestFactor(("u", "y")),
                              F.MoveLimit("y", 0.5), F.AmplitudeLimit("y", max_abs=2.0)], lift=False)
    return f, f.initial_point(np.random.default_rng(4))


MODELS = {
    "closed_loop": _closed_loop,
    "weyl_from_rest_one_sided": lambda: _weyl_from_rest(False),
    "weyl_from_rest_two_sided": lambda: _weyl_from_rest(True),
    "weyl_from_rest_half": lambda: _weyl_from_rest(False, half=True),
    "weyl_loop_from_rest": _weyl_loop_from_rest,
    "weyl_arx_leading_cycle": lambda: _weyl_narx("arx"),
    "weyl_narx_leading_cycle": lambda: _weyl_narx("narx"),
    "weyl_narx_one_sided": lambda: _weyl_narx("narx", two_sided=False),
    "arx_periodic": _arx_periodic,
}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_values_and_gradients_equal_casadi(name: str) -> None:
    f, x = MODELS[name]()
    R = _check(f, x)
    assert R.n == R.n_lines + int(R.free_mask.sum())


def test_narx_stage_equals_the_model_simulation() -> None:
    f, x = _weyl_narx("narx")
    R = ReducedSpace(f)
    th = R.theta(x)
    xs = R.samples(th)
    model = _narx()
    y = model.simulate(np.vstack([xs["u"], xs["u"]]))  # the plant layer's own recursion
    _close(xs["y"], y[NS:])
    _close(xs["dy"], y[NS:] - y[NS - 1: -1])
    assert not R.exact_hvp  # the recursion's Hessian products are differences of the exact gradient


def test_closed_loop_stage_free_hvp_is_exact() -> None:
    f, x = _weyl_from_rest(True)
    R = ReducedSpace(f)
    assert R.exact_hvp
    th = R.theta(x)
    fun = RowsLse(R, 20.0)
    v = np.random.default_rng(3).standard_normal(R.n)
    h = 1e-6
    fd = (R.value_grad(th + h * v, fun)[1] - R.value_grad(th - h * v, fun)[1]) / (2 * h)
    _close(R.hvp(th, v, fun), fd, rtol=1e-5)


# ------------------------------------------------------------------------------------------ refusals
def test_refuses_what_it_does_not_cover_naming_the_block() -> None:
    lay = F.weyl_layout(2, NS, 1.0, 2, amplitude=1.0)
    f = F.weyl_design(lay, predictor=F.NARXPredictor(_narx(), name="y"), L=2, box=1.0)  # periodic NARX
    with pytest.raises(InputError, match="'y'.*periodic"):
        ReducedSpace(f)
    rec = RecursionFromRest(lambda ops, yp, up: 0.5 * yp[0] + up[0], outputs=2, na=1, nb=1, name="y")
    g = F.weyl_design(lay, predictor=rec, L=2, box=1.0)
    ok, why = backend("reduced-al").accepts(g)
    assert not ok and "'y'" in why and "RecursionFromRest" in why
    h = F.weyl_design(lay, model0(), L=2, box=1.0, max_cf_y=1.8)  # a crest-factor bound: not a linear limit
    with pytest.raises(InputError, match="'cf_bound_y'"):
        ReducedSpace(h)


# ------------------------------------------------------------------------------------------ the backend
FAST = {"beta_schedule": (30.0, 300.0), "max_outer": 2, "inner_maxiter": 60, "slsqp_maxiter": 40}


@pytest.mark.parametrize("limits", ["al", "barrier"])
def test_reduced_al_solves_a_small_weyl_design(limits: str) -> None:
    f, x = _weyl_narx("narx")
    R = ReducedSpace(f)
    t0 = R.objective(R.theta(x))
    res = solve(f, "reduced-al", x0=x, options={**FAST, "limits": limits})
    # few iterations: feasible and verified, possibly short of its own convergence test (max_iter)
    assert res.feasible and res.status in ("optimal", "acceptable", "max_iter"), (res.status, res.max_residual)
    assert res.max_residual <= 1e-6
    assert res.objective <= t0 * (1 + 1e-12)  # never above its (feasible) start
    if limits == "al":
        assert res.objective < 0.9 * t0
    assert R.objective(R.theta(res.values)) == pytest.approx(res.objective, rel=1e-9)


def test_reduced_al_solves_a_small_closed_loop_design() -> None:
    f, _x = _closed_loop()
    res = solve(f, "reduced-al", seed=0, options={"p_schedule": (8, 16), "inner_maxiter": 150, "polish_maxiter": 30})
    assert res.feasible and res.status in ("optimal", "acceptable", "max_iter"), (res.status, res.max_residual)
    assert max(v for k, v in res.residuals.items() if k.startswith("limit_")) <= 1e-6
    R = ReducedSpace(f)
    cf = R.crest_factors(R.theta(res.values))
    assert float(cf.max()) == pytest.approx(res.objective, rel=1e-9)  # max CF(u, y) of the loop's samples


def test_line_form_helpers_route_or_refuse_stage_signals() -> None:
    f, x = _weyl_from_rest(True)
    R = ReducedSpace(f)
    th = R.theta(x)
    k, c = np.array([0, 5, 23]), np.array([0, 1, 1])
    G = np.zeros((3, R.Ns, 2))
    G[np.arange(3), k, c] = 1.0
    _close(R.sample_jacobian(th, "y", k, c), R.vjp(th, {"y": G}))  # a stage's signal: the batched adjoint
    with pytest.raises(InputError, match="'y'.*time-domain stage"):
        R.sample_curvature(th, "y", k, c)


def test_reduced_sqp_refuses_a_model_with_a_time_domain_stage() -> None:
    """The SQP's diagonal phase Hessian holds for line-form signals only: a periodic ARX stage (phases only, a
    min-max of u and y with limits, which it would otherwise take) is refused naming the block, and auto does not
    hand the model to it."""
    from crident.solvers.base import choose
    from crident.solvers.reduced_sqp import sqp_space

    f, _ = _arx_periodic()
    assert ReducedSpace(f).stages  # the evaluator covers it (through the stage) ...
    with pytest.raises(InputError, match="time-domain stage"):
        sqp_space(f)  # ... but reduced-sqp does not
    assert choose(f) != "reduced-sqp"


# ------------------------------------------------------------------------------------------ second order
def _casadi_lagrangian_hessian(f: F.Formulation, R: ReducedSpace, th: np.ndarray, obj_w: np.ndarray,
                               lim_w: list[np.ndarray]) -> np.ndarray:
    """The CasADi Hessian in theta of ``sum_i w_i c_i + sum_j v_j g_j / scale_j``: ``c`` the Weyl rows (mean
    sums) or every target sample ``|x|/rms`` (the signs at ``th``, the rms from the graph), ``g`` the model's
    limit rows (the CasADi graph of the unlifted model: no lifted variables)."""
    from crident.solvers.reduced_al import _row_scales

    g = F.Formulation(blocks=f.blocks, lift=False)
    ctx = g.build(CasadiOps("MX"))
    assert not ctx.lifted
    names = [R.phase_name] + ([R.scale_name] if R.scale_name else [])
    theta = ca.vertcat(*[ctx.var_expr[k] for k in names])
    others = [k for k in ctx.variables if k not in names]  # t: enters every row linearly, no curvature in theta
    zero = {k: ca.DM.zeros(*ctx.var_expr[k].shape) for k in others}
    lag = 0
    W = R.rows_objective
    if W is not None:
        blk = R.objective_block
        fams = [f"{blk.name}.cos_upper", f"{blk.name}.sin_upper"]
        fams += [f"{blk.name}.cos_lower"] if W.cos_lower else []
        fams += [f"{blk.name}.sin_lower"] if W.sin_lower else []
        byname = {c.name: c for c in ctx.constraints}
        rows = ca.vertcat(*[ca.vec(byname[n].lhs - ca.DM(byname[n].bound)) for n in fams]) / W.scale
        lag += ca.dot(ca.DM(obj_w), rows)
    else:
        xs = R.samples(th)
        for i, t in enumerate(R.targets):
            x = ctx.signals[t.signal][:, t.channel]
            rms = ca.sqrt(ca.sumsqr(x) / R.Ns)
            sg = np.where(xs[t.signal][:, t.channel] >= 0, 1.0, -1.0)
            lag += ca.dot(ca.DM(obj_w[i * R.Ns:(i + 1) * R.Ns] * sg), x) / rms
    byname = {c.name: c for c in ctx.constraints}
    for lim, v, sc in zip(R.limits, lim_w, _row_scales(R), strict=True):
        c = byname[lim.name]
        lag += ca.dot(ca.DM(v.reshape(-1, order="F")), ca.vec(c.lhs - ca.DM(c.bound))) / sc
    lag = ca.substitute(lag, ca.vertcat(*[ctx.var_expr[k] for k in others]),
                        ca.vertcat(*[zero[k] for k in others])) if others else lag
    fn = ca.Function("h", [theta], [ca.hessian(lag, theta)[0]])
    return np.asarray(fn(th))


def _snow_cf() -> tuple[F.Formulation, dict[str, np.ndarray]]:
    lay = layouts.zippered(2, 40, 15.0, 4, na=3, snow=(0.0, 3.0), amplitude=0.3)
    f = F.Formulation(blocks=[F.Multisine(lay, free="phases+snow", name="r"),
                              F.LinearSteadyState(model0(), input="r", name="y"), F.CrestFactor(("r", "y")),
                              F.MoveLimit("y", 40.0), F.AmplitudeLimit("r", max_abs=1.4)], lift=False)
    return f, f.initial_point(np.random.default_rng(5))


@pytest.mark.parametrize("name", ["weyl_from_rest_two_sided", "weyl_from_rest_one_sided", "snow_cf"])
def test_lagrangian_hessian_equals_casadi(name: str) -> None:
    """The second-order model of reduced-newton (line Hessian through the FromRest stage, the Weyl rows'
    per-sample curvature, a crest factor's variable rms) is the exact Hessian of the Lagrangian."""
    from crident.solvers.reduced_al import _row_scales
    from crident.solvers.reduced_newton import lagrangian_hessian

    f, x = _snow_cf() if name == "snow_cf" else MODELS[name]()
    R = ReducedSpace(f)
    assert R.exact_hvp
    th = R.theta(x)
    rng = np.random.default_rng(11)
    n_obj = R.rows_objective.n_rows if R.rows_objective is not None else R.Ns * len(R.targets)
    w = rng.uniform(0.0, 1.0, n_obj)
    v = [rng.uniform(0.0, 1.0, (R.Ns, len(lim.channels))) for lim in R.limits]
    H = lagrangian_hessian(R, th, w, v, _row_scales(R))
    _close(H, _casadi_lagrangian_hessian(f, R, th, w, v))
    # the line Hessian alone: the Hessian of a weighted sum of samples of every signal
    G = {s: rng.standard_normal((R.Ns, R.widths[s])) for s in ("u", "y") if s in R.widths}
    Hl = R.line_hessian(th, G)
    assert np.allclose(Hl, Hl.T, rtol=0, atol=1e-14 * max(1.0, float(np.max(np.abs(Hl)))))
    d = rng.standard_normal(R.n)
    e = 1e-5
    lin = lambda t: R.vjp(t, G)  # noqa: E731 - the gradient of sum G x
    _close(Hl @ d, (lin(th + e * d) - lin(th - e * d)) / (2 * e), rtol=1e-6)


def test_reduced_newton_refuses_a_crest_factor_through_a_recursion_naming_the_block() -> None:
    from crident.solvers.reduced_newton import newton_space

    lay = layouts.zippered(2, NS, 1.0, 4, na=2)
    f = F.Formulation(blocks=[F.Multisine(lay), F.NARXPredictor(_narx(), transient="leading-cycle", name="y"),
                              F.CrestFactor(("u", "y")), F.AmplitudeLimit("y", max_abs=2.0)], lift=False)
    ReducedSpace(f)  # the evaluator covers it
    with pytest.raises(InputError, match="'y'.*NARXPredictor.*recursion"):
        newton_space(f)
    ok, why = backend("reduced-newton").accepts(f)
    assert not ok and "'y'" in why


def test_reduced_newton_solves_small_designs_verified() -> None:
    from crident.solvers.reduced_al import reduced_al
    from crident.solvers.reduced_newton import DEFAULTS

    f, x = _weyl_from_rest(True)
    R = ReducedSpace(f)
    res = solve(f, "reduced-newton", x0=x, options={"max_iter": 40, "warm_iter": 30})
    assert res.feasible and res.max_residual <= 1e-6, (res.status, res.max_residual)
    assert res.status in ("optimal", "acceptable")
    warm, _st, _s = reduced_al(R, R.theta(x), {"beta_schedule": DEFAULTS["warm_beta"], "max_outer": 3,
                                              "inner_maxiter": 30, "polish": "none", "feasibility_tol": 1e-3})
    assert res.objective <= R.objective(warm) * (1 + 1e-9)  # at or below its warm start
    assert R.objective(R.theta(res.values)) == pytest.approx(res.objective, rel=1e-9)
    g, _ = _snow_cf()
    S = ReducedSpace(g)
    x0 = __import__("crident.solvers.strategies", fromlist=["start_points"]).start_points(g, 1, 0)[0]
    r2 = solve(g, "reduced-newton", x0=x0, options={"max_iter": 60})
    assert r2.objective < 0.8 * S.objective(S.theta(x0))
    assert r2.feasible and max(v for k, v in r2.residuals.items() if k.startswith("limit_")) <= 1e-6
    assert float(S.crest_factors(S.theta(r2.values)).max()) == pytest.approx(r2.objective, rel=1e-9)


def test_weyl_rows_reuse_their_trigonometry_only_at_the_same_points() -> None:
    """The rows, their adjoint and Jacobian at points ``y1``, ``y2``, then ``y1`` again equal those of a fresh
    :class:`WeylRows` each time (the kept cos/sin never go stale)."""
    from crident.solvers.reduced_blocks import WeylRows

    f, x = _weyl_from_rest(True)
    blk = next(b for b in f.blocks if isinstance(b, F.WeylDiscrepancy))
    kept = WeylRows(blk, NS, 2)
    rng = np.random.default_rng(3)
    y1, y2 = rng.uniform(-1, 1, (NS, 2)), rng.uniform(-1, 1, (NS, 2))
    w = rng.uniform(0, 1, kept.n_rows)
    rows = np.arange(0, kept.n_rows, 3)
    for y in (y1, y2, y1, y1 + 1e-12):
        fresh = WeylRows(blk, NS, 2)
        assert np.array_equal(kept.values(y), fresh.values(y))
        assert np.array_equal(kept.adjoint(y, w), WeylRows(blk, NS, 2).adjoint(y, w))
        assert np.array_equal(kept.jacobian(y, rows), WeylRows(blk, NS, 2).jacobian(y, rows))
    # and the values are the mean sums of the block's definition: cos/sin of pi w'(y / box + 1)
    W = blk.vectors(2).astype(float)
    ang = np.pi * (y1 / 1.0 + 1.0) @ W.T
    assert np.allclose(kept.values(y1)[: 2 * W.shape[0]], np.concatenate([np.cos(ang).mean(0), np.sin(ang).mean(0)]),
                       rtol=0, atol=1e-14)


@pytest.mark.parametrize("region", ["box", "metric"])
def test_reduced_newton_regions_keep_their_trust_region_and_verify(region: str) -> None:
    """Both trust regions: every QP step within its radius (the box in the variables' units, or the metric box),
    the design verified by the registry and below its start (snow crest factor; Weyl rows from rest)."""
    from crident.solvers.reduced_newton import newton_space, reduced_newton

    g, _ = _snow_cf()
    x0 = __import__("crident.solvers.strategies", fromlist=["start_points"]).start_points(g, 1, 0)[0]
    S = newton_space(g)
    th, status, st = reduced_newton(S, S.theta(x0), {"max_iter": 60, "region": region})
    assert status in ("optimal", "acceptable")
    assert all(t[7] <= t[4] * (1 + 1e-6) + 1e-9 for t in st["trace"])
    assert S.max_violation(th) <= 1e-6 * 40.0
    assert S.objective(th) < 0.8 * S.objective(S.theta(x0))
    res = solve(g, "reduced-newton", x0=x0, options={"max_iter": 60, "region": region})
    assert res.feasible and max(v for k, v in res.residuals.items() if k.startswith("limit_")) <= 1e-6
    assert res.objective == pytest.approx(S.objective(th), rel=1e-9)
