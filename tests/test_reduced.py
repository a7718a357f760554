"""The reduced-space evaluator (``crident.solvers.reduced``) against the CasADi model, and the ``reduced-al`` backend.

Values and gradients are compared with the formulation's own CasADi graph (the SX realisation of the
blocks, the graph the ``ipopt`` backend differentiates): samples, limit rows and the lp surrogate of the
:class:`LpCrestFactor` block, each with its Jacobian, to 1e-10 relative.  Hessian-vector products are
checked against central differences of the gradient.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from crident.formulations import (
    AmplitudeLimit,
    CrestFactor,
    Formulation,
    Gain,
    LinearSteadyState,
    LpCrestFactor,
    MoveLimit,
    Multisine,
)
from crident.formulations.algebra import CasadiOps
from crident.formulations.named import min_cf_u, min_max_cf
from crident.plants import LinearPlant, jacobsen_skogestad, model0
from crident.solvers import backend, solve
from crident.solvers.reduced import AugmentedLagrangian, LpSurrogate, LseSurrogate, ReducedSpace

from crident.errors import InputError
from crident.signals.layouts import modified_zippered, zippered

RTOL = 1e-10


def _close(a: np.ndarray, b: np.ndarray, rtol: float = RTOL) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    scale = max(float(np.max(np.abs(b))), 1e-300)
    assert float(np.max(np.abs(a - b))) <= rtol * scale, float(np.max(np.abs(a - b))) / scale


def _casadi(f: Formulation, R: ReducedSpace):
    """The SX build of ``f`` (no lifting) with the phases (and scales) as the only symbols: a function of
    ``theta`` giving every signal, every limit family's ``lhs - bound`` and the objective."""
    ctx = f.build(CasadiOps("MX"))
    names = [R.phase_name] + ([R.scale_name] if R.scale_name else [])
    others = [k for k in ctx.variables if k not in names]
    assert not set(others) & ctx.lifted, others  # no lifted variables: the signals are functions of theta
    theta = ca.vertcat(*[ctx.var_expr[k] for k in names])
    sig = {s: ctx.signals[s] for s in R.signals}
    rows = {c.name: c.lhs - ca.DM(c.bound) for c in ctx.constraints}
    return theta, sig, rows, ctx


def _model(f: Formulation) -> Formulation:
    """The same blocks without lifting (so the CasADi graph is a function of the phases alone)."""
    return Formulation(blocks=f.blocks, lift=False)


def _check_against_casadi(f: Formulation, seed: int = 0) -> ReducedSpace:
    R = ReducedSpace(f)
    rng = np.random.default_rng(seed)
    x0 = f.initial_point(rng)
    th = R.theta(x0)
    theta, sig, rows, ctx = _casadi(_model(f), R)
    xs = R.samples(th)
    for s in R.signals:  # samples and their Jacobian (as a vector-Jacobian product)
        fn = ca.Function("x", [theta], [sig[s], ca.jacobian(ca.vec(sig[s]), theta)])
        val, jac = fn(th)
        _close(xs[s], np.asarray(val))
        G = rng.standard_normal(xs[s].shape)
        _close(R.vjp(th, {s: G}), np.asarray(jac).T @ G.reshape(-1, order="F"))
        v = rng.standard_normal(R.n)
        _close(R.jvp(th, v)[s].reshape(-1, order="F"), np.asarray(jac) @ v)
    mine = R.limit_rows(th)
    for lim in R.limits:  # limit rows and their Jacobian, in the family's (column-major) order
        r = rows[lim.name]
        fn = ca.Function("g", [theta], [r, ca.jacobian(r, theta)])
        val, jac = fn(th)
        _close(mine[lim.name].reshape(-1, order="F"), np.asarray(val).reshape(-1))
        W = rng.standard_normal(mine[lim.name].shape)
        grad = R.vjp(th, {lim.signal: np.asarray(lim.adjoint(W, R.widths[lim.signal]))})
        _close(grad, np.asarray(jac).T @ W.reshape(-1, order="F"))
    ev = f.evaluate({**x0, **R.values(th)})
    _close(R.objective(th), ev.objective)
    if R.aggregate == "max":  # the epigraph rows of the graph at t = the largest crest factor: max row 0
        t = ctx.var_expr[f"{R.objective_block.name}.t"]
        cf = ca.vertcat(*[r for k, r in rows.items() if k.startswith(f"{R.objective_block.name}.cf_")])
        top = float(np.max(np.asarray(ca.Function("cf", [theta, t], [cf])(th, R.objective(th)))))
        assert abs(top) <= 1e-12 * R.objective(th)
    for k, v in R.limit_residuals(th).items():
        assert v == pytest.approx(ev.residuals[k], rel=1e-12, abs=1e-15)
    return R


def _check_lp_against_block(f: Formulation, p: float = 8.0, seed: int = 1) -> None:
    """The lp surrogate equals the LpCrestFactor block's objective (CasADi) with its gradient."""
    R = ReducedSpace(f)
    obj = R.objective_block
    targets = obj.targets
    assert R.aggregate == "max" and getattr(obj, "channels", None) is None
    lp = Formulation(blocks=[b for b in f.blocks if b is not obj and b not in f.limits]
                     + [LpCrestFactor(targets, p=p, reference=1.7, name="lp")], lift=False)
    ctx = lp.build(CasadiOps("MX"))
    Rl = ReducedSpace(Formulation(blocks=[b for b in f.blocks if b not in f.limits], lift=False))
    names = [Rl.phase_name] + ([Rl.scale_name] if Rl.scale_name else [])
    theta = ca.vertcat(*[ctx.var_expr[k] for k in names])
    fn = ca.Function("lp", [theta], [ctx.objective, ca.gradient(ctx.objective, theta)])
    th = Rl.theta(f.initial_point(np.random.default_rng(seed)))
    val, grad = fn(th)
    v, g = Rl.value_grad(th, LpSurrogate(Rl, p))
    _close(np.array([v]), np.asarray(val).reshape(-1))
    _close(g, np.asarray(grad).reshape(-1))


def _hvp_fd(R: ReducedSpace, fun, seed: int = 3, h: float = 1e-6, rtol: float = 1e-6) -> None:
    rng = np.random.default_rng(seed)
    th = R.theta(R.formulation.initial_point(rng))
    v = rng.standard_normal(R.n)
    hv = R.hvp(th, v, fun)
    fd = (R.value_grad(th + h * v, fun)[1] - R.value_grad(th - h * v, fun)[1]) / (2 * h)
    _close(hv, fd, rtol=rtol)
    f0, g0 = R.value_grad(th, fun)  # and the gradient itself against differences of the value
    fdv = (R.value_grad(th + h * v, fun)[0] - R.value_grad(th - h * v, fun)[0]) / (2 * h)
    assert float(g0 @ v) == pytest.approx(fdv, rel=1e-6, abs=1e-9 * max(1.0, abs(f0)))


# ------------------------------------------------------------------------------------------ models
def _model0_u() -> Formulation:
    return min_cf_u(zippered(2, 90, 1.0, 10, na=5), plant=model0())


def _js_limits(Ns: int = 120) -> Formulation:
    L = modified_zippered(2, Ns, 8.0, 10, na=10, gamma=70.0, hf=0.1, coefficient="power", amplitude=0.00118)
    return min_max_cf(L, jacobsen_skogestad(), max_du=0.8, max_abs_y=0.007, max_dy=0.0065, lift=False)


def _decoupler() -> Formulation:
    P = model0()
    D = np.linalg.inv(P.gain())
    L = zippered(2, 96, 1.0, 10, na=5)
    return Formulation(blocks=[Multisine(L), Gain(D, input="u", name="v"), LinearSteadyState(P, input="v"),
                               CrestFactor(("v", "y")), MoveLimit("v", 0.5), AmplitudeLimit("y", upper=[2.0, 3.0])],
                       lift=False)


def _three_inputs(free: str = "phases") -> Formulation:
    P = LinearPlant([[(1.0, 5.0, 1.0), (0.5, 8.0, 0.0), [(-0.3, 3.0, 0.0), (0.2, 12.0, 2.0)]],
                     [(0.7, 6.0, 0.0), 0, (1.2, 4.0, 1.0)]])
    L = zippered(3, 120, 1.0, 8, na=4, snow=(0.5, 2.0) if free != "phases" else None)
    return Formulation(blocks=[Multisine(L, free=free), LinearSteadyState(P), CrestFactor(("u", "y")),
                               MoveLimit("y", [0.3, 0.4]), AmplitudeLimit("u", lower=-1.5, upper=[1.0, np.inf, 2.0])],
                       lift=False)


MODELS = {"model0_min_cf_u": _model0_u, "min_max_cf_limits": _js_limits, "decoupler": _decoupler,
          "three_inputs": _three_inputs, "three_inputs_snow": lambda: _three_inputs("phases+snow")}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_values_and_gradients_equal_casadi(name: str) -> None:
    R = _check_against_casadi(MODELS[name]())
    assert R.n == R.n_lines + int(R.free_mask.sum())


@pytest.mark.parametrize("name", ["min_max_cf_limits", "decoupler", "three_inputs", "three_inputs_snow"])
def test_lp_surrogate_equals_the_lp_block(name: str) -> None:
    _check_lp_against_block(MODELS[name]())


def test_fixed_and_free_rms_are_read_from_the_model() -> None:
    R = ReducedSpace(_three_inputs())
    assert all(t.rms is not None for t in R.targets)  # zippered: one line per harmonic, fixed power
    Rs = ReducedSpace(_three_inputs("phases+snow"))
    assert all(t.rms is None for t in Rs.targets)  # free amplitudes: the rms is sqrt(mean x^2)
    assert Rs.scale_name == "u.scale" and np.all(np.isfinite(Rs.lb[Rs.n_lines:]))


@pytest.mark.parametrize("name", ["min_max_cf_limits", "three_inputs", "three_inputs_snow"])
def test_hessian_vector_products_match_differences(name: str) -> None:
    R = ReducedSpace(MODELS[name]())
    _hvp_fd(R, LpSurrogate(R, 8))
    _hvp_fd(R, LseSurrogate(R, 8.0))
    rng = np.random.default_rng(5)
    lam = [rng.uniform(0, 1, (R.Ns, len(r.channels))) for r in R.limits]
    al = AugmentedLagrangian(R, LpSurrogate(R, 6), lam, 3.0, [float(np.max(np.abs(r.bound))) for r in R.limits])
    _hvp_fd(R, al)


@pytest.mark.parametrize("name", ["min_max_cf_limits", "decoupler", "three_inputs", "three_inputs_snow"])
def test_augmented_lagrangian_on_arrays_is_its_generic_path(name: str) -> None:
    """The augmented Lagrangian's numpy path (plain arrays) gives the value and gradients of its generic path
    (the one dual numbers take, which the Hessian-vector test above checks against differences)."""
    from crident.solvers.reduced import Dual

    R = ReducedSpace(MODELS[name]())
    rng = np.random.default_rng(7)
    th = R.theta(R.formulation.initial_point(rng))
    lam = [rng.uniform(0, 1, (R.Ns, len(r.channels))) * (rng.random((R.Ns, 1)) < 0.5) for r in R.limits]
    al = AugmentedLagrangian(R, LpSurrogate(R, 6), lam, 3.0, [float(np.max(np.abs(r.bound))) for r in R.limits],
                             margin=1e-3)
    v, g = al(R.samples(th))
    vd, gd = al(R.samples(Dual(th, np.zeros(R.n))))
    assert isinstance(v, float) and v == pytest.approx(float(vd.v), rel=1e-13)
    assert sorted(g) == sorted(gd)
    for s in g:
        _close(np.asarray(g[s]), np.asarray(gd[s].v), rtol=1e-12)
    assert np.any(np.abs(np.concatenate([np.asarray(g[s]).ravel() for s in g])) > 0)
    f0, _g0 = LpSurrogate(R, 6)(R.samples(th))
    assert abs(v - float(f0)) > 1e-6 * abs(float(f0))  # the limits' part is there (random multipliers)


def test_gauss_newton_jacobian_is_the_jvp() -> None:
    R = ReducedSpace(_three_inputs("phases+snow"))
    th = R.theta(R.formulation.initial_point(np.random.default_rng(0)))
    J = R.gauss_newton(th)
    v = np.random.default_rng(1).standard_normal(R.n)
    d = R.jvp(th, v)
    _close(J @ v, np.concatenate([d[s].reshape(-1, order="F") for s in R.signals]))


def test_surrogates_bracket_the_maximum() -> None:
    R = ReducedSpace(_js_limits())
    th = R.theta(R.formulation.initial_point(np.random.default_rng(0)))
    top = R.objective(th)
    lo = []
    for p in (8, 32, 128, 512):
        v, _ = R.value_grad(th, LpSurrogate(R, p))
        lo.append(v)
    assert all(a < b <= top * (1 + 1e-12) for a, b in zip(lo, lo[1:], strict=False))
    n = 2 * len(R.targets) * R.Ns
    for beta in (10.0, 100.0):
        v, _ = R.value_grad(th, LseSurrogate(R, beta))
        assert top - np.log(n) / beta - 1e-12 <= v <= top + 1e-12


# ------------------------------------------------------------------------------------------ refusals
def test_refuses_a_periodic_recursion_naming_the_block() -> None:
    from crident.formulations import Recursion

    L = zippered(1, 90, 1.0, 10)
    f = Formulation(blocks=[Multisine(L), Recursion(lambda ops, yp, up: 0.5 * yp[0] + up[0], outputs=1, na=1, nb=1,
                                                    name="y"), CrestFactor(("u", "y"))], lift=False)
    with pytest.raises(InputError, match="'y'"):
        ReducedSpace(f)
    ok, why = backend("reduced-al").accepts(f)
    assert not ok and "'y'" in why


def test_refuses_an_objective_and_a_limit_it_does_not_cover() -> None:
    from crident.formulations.weyl import CrestFactorBound

    L = zippered(2, 90, 1.0, 10)
    f = Formulation(blocks=[Multisine(L), LpCrestFactor(("u",), name="smooth")])
    with pytest.raises(InputError, match="'smooth'"):
        ReducedSpace(f)
    f2 = Formulation(blocks=[Multisine(L), CrestFactor(("u",)), CrestFactorBound(("u",), 2.0, name="cfb")])
    with pytest.raises(InputError, match="'cfb'"):
        ReducedSpace(f2)


def test_refuses_fixed_phases() -> None:
    L = zippered(2, 90, 1.0, 10, na=5, snow=(0.5, 2.0))
    f = Formulation(blocks=[Multisine(L, free="snow", phases=np.zeros(L.n_lines), name="u"), CrestFactor(("u",))])
    with pytest.raises(InputError, match="'u'.*free phases"):
        ReducedSpace(f)


# ------------------------------------------------------------------------------------------ the backend
def _tight(Ns: int = 120) -> Formulation:
    """The small Jacobsen-Skogestad design with limits that bind: |y| <= 1.6 rms(y), |dy| <= 0.9 rms(y) and
    |du| <= 0.2 (random phases give about 2.5 rms(y), 1.1 rms(y) and 0.24)."""
    L = modified_zippered(2, Ns, 8.0, 10, na=10, gamma=70.0, hf=0.1, coefficient="power", amplitude=0.00118)
    P = jacobsen_skogestad()
    ry = float(np.max(ReducedSpace(min_max_cf(L, P)).fixed_rms["y"]))
    return min_max_cf(L, P, max_du=0.2, max_abs_y=1.6 * ry, max_dy=0.9 * ry)


def test_reduced_al_gives_a_verified_constrained_design() -> None:
    f = _tight()
    R = ReducedSpace(f)
    x0 = {R.phase_name: f.initial_point(np.random.default_rng(0))[R.phase_name]}
    th0 = R.theta(x0)
    assert R.max_violation(th0) > 1e-4  # the start violates the limits
    r = solve(f, solver="reduced-al", x0=x0,
              options={"p_schedule": (8, 32), "inner_maxiter": 100, "polish_maxiter": 15})
    assert r.ok and r.solver == "reduced-al"
    assert r.max_residual <= 1e-6
    assert r.objective < R.objective(th0) - 0.3
    th = R.theta(r.values)
    assert r.objective == pytest.approx(R.objective(th), rel=1e-12)
    rows = R.limit_rows(th)  # some limit is active at the design (the limits shape it)
    assert max(float(np.max(g)) / float(np.max(np.abs(lim.bound))) for g, lim in
               zip(rows.values(), R.limits, strict=True)) > -1e-3


def test_reduced_al_options_are_checked() -> None:
    f = _js_limits(Ns=120)
    with pytest.raises(InputError, match="unknown"):
        solve(f, solver="reduced-al", options={"max_iters": 3})
    with pytest.raises(InputError, match="p_schedule"):
        solve(f, solver="reduced-al", options={"p_schedule": (8, 9)})


def test_sample_jacobian_rows_are_the_jvp() -> None:
    R = ReducedSpace(_three_inputs("phases+snow"))
    rng = np.random.default_rng(4)
    th = R.theta(R.formulation.initial_point(rng))
    v = rng.standard_normal(R.n)
    d = R.jvp(th, v)
    k = rng.integers(0, R.Ns, 7)
    c = rng.integers(0, 2, 7)
    _close(R.sample_jacobian(th, "y", k, c) @ v, d["y"][k, c])
    dm = d["y"] - np.roll(d["y"], 1, axis=0)
    _close(R.sample_jacobian(th, "y", k, c, move=True) @ v, dm[k, c])


@pytest.mark.parametrize("polish", ["slp", "sqp"])
def test_polish_never_ends_above_the_augmented_lagrangian(polish: str) -> None:
    from crident.solvers.reduced_al import reduced_al

    f = _tight()
    R = ReducedSpace(f)
    th0 = R.theta(f.initial_point(np.random.default_rng(1)))
    opts = {"p_schedule": (8, 32), "inner_maxiter": 60}
    th_al, st_al, _ = reduced_al(R, th0, {**opts, "polish": "none"})
    th_slp, st_slp, stats = reduced_al(R, th0, {**opts, "polish": polish, "polish_maxiter": 8})
    assert st_al != "infeasible" and st_slp != "infeasible"
    assert R.objective(th_slp) <= R.objective(th_al) + 1e-12
    assert stats["polish"]["steps"] >= 1
    assert max(R.limit_residuals(th_slp).values()) <= 1e-7 * 0.8  # the polish keeps every limit


def test_sample_curvature_is_the_derivative_of_the_jacobian_diagonal() -> None:
    R = ReducedSpace(_js_limits())
    rng = np.random.default_rng(6)
    th = R.theta(R.formulation.initial_point(rng))
    k, c = rng.integers(0, R.Ns, 5), rng.integers(0, 2, 5)
    for move in (False, True):
        D = R.sample_curvature(th, "y", k, c, move=move)
        h = 1e-6
        for ln in (0, 7, R.n_lines - 1):  # d/dphi_l of row's column l, and no coupling to another phase
            e = np.zeros(R.n)
            e[ln] = h
            dJ = (R.sample_jacobian(th + e, "y", k, c, move) - R.sample_jacobian(th - e, "y", k, c, move)) / (2 * h)
            _close(dJ[:, ln], D[:, ln], rtol=1e-7)
            other = np.delete(dJ, ln, axis=1)
            assert float(np.max(np.abs(other))) <= 1e-7 * float(np.max(np.abs(D)))
