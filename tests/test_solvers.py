"""Tests of crident.solvers: the registry, the multistart driver, the verified Result and the ipopt,
pyomo, polya and clarabel backends on small designs.

Every returned design is checked against an independent recomputation from its signals (crest
factors, periodic moves with ``np.roll``, amplitudes); the LP backend against ``scipy.optimize.linprog``
on the same LP built here from the layout's lines; the recursion block against the exact ZOH response
of a first-order plant.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from crident.formulations import (
    AmplitudeLimit,
    CrestFactor,
    Formulation,
    LinearSteadyState,
    MoveLimit,
    Multisine,
    NumpyOps,
    PeakAmplitude,
    Recursion,
    min_cf_u,
    min_cf_y,
)
from crident.plants import LinearPlant, model0
from crident.solvers import STATUSES, WARM_START_OPTIONS, Result, SolverError, available, backend, choose, solve
from userblocks import DiffLimit

from crident.signals.layout import Layout, Line
from crident.signals.layouts import zippered

TOL = 1e-6


# ------------------------------------------------------------------------------------ fixtures
def layout() -> Layout:
    return zippered(2, 32, 1.0, 4, na=1, hf=0.3)  # 10 lines, 5 per channel


def snow_layout() -> Layout:
    return zippered(2, 32, 1.0, 4, delta=1, na=2, snow=(0.2, 1.0))  # 8 fixed + 6 snow lines


SNOW_PHASES = np.random.default_rng(3).uniform(0.0, 2.0 * np.pi, snow_layout().n_lines)
MAX_MOVE_LP = 4.5  # active but feasible for SNOW_PHASES (the unconstrained LP optimum moves 5.15)


@pytest.fixture(scope="module")
def f_cfu() -> Formulation:
    return min_cf_u(layout())


@pytest.fixture(scope="module")
def f_cfy() -> Formulation:
    """Constrained min CF(y) of Model0: moves and amplitudes of u limited (both active at the optimum
    reached from the seed-0 start), amplitudes of y too (not active).  Not lifted: these checks were
    tuned on the dense model; the lifted one is checked against it below."""
    return min_cf_y(layout(), model0(), max_du=2.0, max_abs_u=2.4, max_abs_y=9.0, lift=False)


@pytest.fixture(scope="module")
def f_lp() -> Formulation:
    return Formulation(Multisine(snow_layout(), free="snow", phases=SNOW_PHASES),
                       objective=PeakAmplitude(("u",)), limits=[MoveLimit("u", MAX_MOVE_LP)])


def x0_of(f: Formulation, seed: int) -> dict[str, np.ndarray]:
    return f.initial_point(np.random.default_rng(seed))


def crest(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x), axis=0) / np.sqrt(np.mean(x * x, axis=0))


def _limit_violations(f: Formulation, signals: dict[str, np.ndarray]) -> dict[str, float]:
    """Largest violation of every limit block, recomputed from the signals (not from the model)."""
    out = {}
    for b in f.limits:
        x = signals[b.signal]
        m = x.shape[1]
        if isinstance(b, MoveLimit):
            d = np.broadcast_to(np.asarray(b.max_move, float), (m,))
            dx = x - np.roll(x, 1, axis=0)
            out[b.name] = float(np.max(np.abs(dx) - d))
        elif isinstance(b, AmplitudeLimit):
            lo, hi = b.bounds(m)
            out[b.name] = float(max(np.max(x - hi), np.max(lo - x)))
        else:  # user blocks check themselves
            continue
    return out


def check_result(r: Result, f: Formulation) -> None:
    """Properties every returned design must have."""
    assert isinstance(r, Result)
    assert r.status in STATUSES
    assert r.formulation is f
    # residuals cover every constraint family and every variable bound of the model
    ctx = f.build(NumpyOps(), values={k: v.copy() for k, v in r.values.items()})
    families = {c.name for c in ctx.constraints} | {f"{v}.bounds" for v in ctx.variables}
    assert set(r.residuals) == families
    assert all(v >= 0.0 for v in r.residuals.values())
    # signals and metrics recomputed
    for s, x in r.signals.items():
        assert x.shape[0] == f.signal.layout.Ns
        for j, name in enumerate(r.channel_names[s]):
            assert r.metrics[name]["CF"] == pytest.approx(crest(x)[j], rel=1e-12)
            assert r.metrics[name]["max_dx"] == pytest.approx(np.max(np.abs(x - np.roll(x, 1, axis=0))[:, j]),
                                                              rel=1e-12)
            assert r.metrics[name]["max"] == np.max(x[:, j]) and r.metrics[name]["min"] == np.min(x[:, j])
    np.testing.assert_allclose(r.signals["u"], f.signal.layout.synthesize(
        r.values.get("u.phase", getattr(f.signal, "phases", None)), _scales(f, r)), atol=1e-10)
    # feasibility agrees with an independent recomputation of the limits
    viol = _limit_violations(f, r.signals)
    bounds_ok = all(r.residuals[f"{v}.bounds"] <= r.tol for v in ctx.variables)
    if r.feasible:
        assert r.max_residual <= r.tol
        for name, v in viol.items():
            assert v <= TOL, name
    else:
        assert r.max_residual > r.tol
        # something is really violated: a limit (recomputed here), the objective's epigraph
        # (t below the recomputed max crest factor / peak), an equality or a variable bound
        eq_ok = all(r.residuals[c.name] <= r.tol for c in ctx.constraints if c.kind == "eq")
        epigraph_gap = _objective_value(f, r.signals) - r.objective if _single_t(f) else 0.0
        assert max([*viol.values(), epigraph_gap]) > r.tol or not bounds_ok or not eq_ok
    # the objective bounds the recomputed max crest factor / peak, and equals it when solved
    if r.feasible and _single_t(f):
        assert r.objective >= _objective_value(f, r.signals) - 10 * r.tol
    if r.feasible and r.status in ("optimal", "acceptable"):
        target = _objective_value(f, r.signals)
        assert r.objective == pytest.approx(target, rel=TOL)


def _scales(f: Formulation, r: Result) -> np.ndarray:
    L = f.signal.layout
    s = L.initial_scales().copy()
    if "u.scale" in r.values:
        s[L.free_mask] = r.values["u.scale"]
    return s


def _objective_value(f: Formulation, signals: dict[str, np.ndarray]) -> float:
    obj = f.objective
    if isinstance(obj, CrestFactor):
        vals = []
        for s in obj.signals:
            x = signals[s]
            sel = range(x.shape[1]) if obj.channels is None or s not in obj.channels else obj.channels[s]
            vals += [crest(x)[j] for j in sel]
        return float(max(vals)) if obj.aggregate == "max" else float(sum(vals))
    assert isinstance(obj, PeakAmplitude)
    return float(max(np.max(np.abs(signals[s])) for s in obj.signals))


def _single_t(f: Formulation) -> bool:
    """True when one epigraph variable bounds every target (peak, or crest factor with max)."""
    return isinstance(f.objective, PeakAmplitude) or (
        isinstance(f.objective, CrestFactor) and f.objective.aggregate == "max")


# ------------------------------------------------------------------------ ipopt and pyomo agree
def test_ipopt_and_pyomo_reach_same_optimum_unconstrained(f_cfu: Formulation) -> None:
    x0 = x0_of(f_cfu, 4)
    ri = solve(f_cfu, "ipopt", x0=x0)
    rp = solve(f_cfu, "pyomo", x0=x0)
    for r in (ri, rp):
        assert r.status == "optimal" and r.feasible
        check_result(r, f_cfu)
    assert ri.solver == "ipopt" and rp.solver == "pyomo"
    assert rp.objective == pytest.approx(ri.objective, rel=1e-6)
    np.testing.assert_allclose(rp.signals["u"], ri.signals["u"], atol=1e-5)
    # the optimum improves on the start
    assert ri.objective < f_cfu.evaluate(x0).objective - 0.1


def test_ipopt_and_pyomo_reach_same_optimum_constrained(f_cfy: Formulation) -> None:
    x0 = x0_of(f_cfy, 0)
    ri = solve(f_cfy, "ipopt", x0=x0)
    rp = solve(f_cfy, "pyomo", x0=x0)
    for r in (ri, rp):
        assert r.status == "optimal" and r.feasible
        check_result(r, f_cfy)
    assert rp.objective == pytest.approx(ri.objective, rel=1e-6)
    for s in ("u", "y"):
        np.testing.assert_allclose(rp.signals[s], ri.signals[s], atol=1e-5)
    # the limits on u matter: both are active at this optimum
    u, y = ri.signals["u"], ri.signals["y"]
    assert np.max(np.abs(u - np.roll(u, 1, axis=0))) == pytest.approx(2.0, abs=1e-6)
    assert np.max(np.abs(u)) == pytest.approx(2.4, abs=1e-6)
    assert np.max(np.abs(y)) < 9.0
    # and the unconstrained optimum from the same start violates the move limit
    free = solve(min_cf_y(layout(), model0()), "ipopt", x0=x0)
    uf = free.signals["u"]
    assert np.max(np.abs(uf - np.roll(uf, 1, axis=0))) > 2.0 + 1e-3


def test_pyomo_build_returns_inspectable_model(f_cfy: Formulation) -> None:
    import pyomo.environ as pyo

    be = backend("pyomo")
    model = be.build(f_cfy)
    assert isinstance(model, pyo.ConcreteModel)
    blocks = {b.name for b in model.component_objects(pyo.Block, descend_into=False)}
    assert blocks == {"u", "y", "objective", "limit_move_u", "limit_abs_u", "limit_abs_y"}
    assert len(model.u.phase) == layout().n_lines
    assert len(model.objective.t) == 1 and model.objective.t[0].lb == 1.0
    Ns = layout().Ns
    assert len(model.limit_move_u.upper) == len(model.limit_move_u.lower) == 2 * Ns
    assert len(model.limit_abs_y.upper) == 2 * Ns
    assert len(model.objective.cf_y1_upper) == Ns
    assert len(list(model.component_objects(pyo.Objective))) == 1
    # a second call gives a fresh model
    assert be.build(f_cfy) is not model
    # a solve hands its solution to the (cached) Pyomo model
    x0 = x0_of(f_cfy, 0)
    raw = be.solve_once(f_cfy, x0, {})
    m2 = raw.stats["model"]
    assert pyo.value(m2.crident_objective) == pytest.approx(float(raw.values["objective.t"][0]), rel=1e-12)
    np.testing.assert_allclose([pyo.value(m2.u.phase[i]) for i in range(layout().n_lines)],
                               raw.values["u.phase"], rtol=0, atol=0)


# ------------------------------------------------------------------------------------- polya
def test_polya_within_one_percent_of_ipopt(f_cfu: Formulation) -> None:
    rp = solve(f_cfu, "polya", starts=3, seed=0)
    ri = solve(f_cfu, "ipopt", starts=3, seed=0)
    for r in (rp, ri):
        assert r.feasible and r.status == "optimal"
        check_result(r, f_cfu)
    assert rp.objective <= 1.01 * ri.objective
    # polya's objective is the exact max crest factor of its signals
    assert rp.objective == pytest.approx(crest(rp.signals["u"]).max(), rel=1e-12)
    # Ipopt started from polya's design improves it by at most 1 %
    rr = solve(f_cfu, "ipopt", x0=rp.values)
    assert rr.feasible
    assert rr.objective >= 0.99 * rp.objective
    assert [s["start"] for s in rp.starts] == [0, 1, 2]


# --------------------------------------------------------------------------------- feasibility
def test_infeasible_limits_return_status_not_traceback() -> None:
    from crident.formulations.precheck import InfeasibleLimits, fixed_rms

    with pytest.raises(InfeasibleLimits, match=r"limit_abs_y \(\|y1\| <= 1e-09\) cannot hold"):
        solve(min_cf_y(layout(), model0(), max_abs_y=1e-9), "ipopt", seed=0)  # refused before any solve
    # |y| just above its fixed rms: the pre-check cannot rule it out (max >= rms holds), but a CF of 1.02 is out
    # of reach of these five lines per channel, and Ipopt says so
    probe = min_cf_y(layout(), model0())
    rms = fixed_rms(probe.build(NumpyOps(), values={}, rng=np.random.default_rng(0)).signal_info["y"].lines)
    f = min_cf_y(layout(), model0(), max_abs_y=list(1.02 * rms))
    r = solve(f, "ipopt", seed=0)
    assert r.status == "infeasible"
    assert r.feasible is False
    assert r.residuals["limit_abs_y.upper"] > 0.1 * rms.min() or r.residuals["limit_abs_y.lower"] > 0.1 * rms.min()
    check_result(r, f)
    # the LP backend reports infeasibility the same way
    fl = Formulation(Multisine(snow_layout(), free="snow", phases=SNOW_PHASES),
                     objective=PeakAmplitude(("u",)), limits=[MoveLimit("u", 4.4)])
    rl = solve(fl, "clarabel")
    assert rl.status == "infeasible" and rl.feasible is False
    assert rl.to_dict()["feasible"] is False


def test_multistart_picks_feasible_start_of_lowest_objective(f_cfy: Formulation) -> None:
    # the monotone barrier update (Ipopt's own default) from seed 1 gives the mix this test needs
    r = solve(f_cfy, "ipopt", starts=4, seed=1, options={"ipopt.mu_strategy": "monotone"})
    check_result(r, f_cfy)
    assert len(r.starts) == 4 and [s["start"] for s in r.starts] == [0, 1, 2, 3]
    ok = [s for s in r.starts if s["feasible"] and s["status"] in ("optimal", "acceptable", "max_iter")]
    # seed 1 gives a mix: locally infeasible starts and feasible ones whose best is not the first
    assert 2 <= len(ok) < 4, r.starts
    assert any(s["status"] == "infeasible" and not s["feasible"] for s in r.starts)
    assert min(ok, key=lambda s: s["objective"])["start"] != 0
    assert r.feasible
    assert r.objective == min(s["objective"] for s in ok)
    best = min(ok, key=lambda s: s["objective"])
    assert r.status == best["status"] and r.iterations == best["iterations"]
    # the records agree with the verification of each start
    for s in r.starts:
        assert s["feasible"] == (s["max_residual"] <= r.tol)


def test_multistart_without_feasible_start_returns_least_violation(f_cfy: Formulation) -> None:
    """With no iterations every start is its own random (infeasible) start point: the result is the
    start of smallest violation, and start i is the documented SeedSequence(seed).spawn(n)[i] draw."""
    r = solve(f_cfy, "ipopt", starts=3, seed=5, options={"ipopt.max_iter": 0})
    assert not r.feasible and r.status == "max_iter"
    assert r.max_residual == min(s["max_residual"] for s in r.starts)
    seqs = np.random.SeedSequence(5).spawn(3)
    for s, seq in zip(r.starts, seqs, strict=True):
        ev = f_cfy.evaluate(f_cfy.initial_point(np.random.default_rng(seq)))
        assert s["objective"] == pytest.approx(ev.objective, rel=1e-6)
        assert s["max_residual"] == pytest.approx(ev.max_residual, rel=1e-6)
    check_result(r, f_cfy)


def test_reproducible_with_seed(f_cfy: Formulation) -> None:
    a = solve(f_cfy, "ipopt", starts=2, seed=11)
    b = solve(f_cfy, "ipopt", starts=2, seed=11)
    c = solve(f_cfy, "ipopt", starts=2, seed=12)
    assert a.objective == b.objective and a.status == b.status
    for k in a.values:
        np.testing.assert_array_equal(a.values[k], b.values[k])
    for s in a.signals:
        np.testing.assert_array_equal(a.signals[s], b.signals[s])
    assert [(s["objective"], s["max_residual"]) for s in a.starts] == [
        (s["objective"], s["max_residual"]) for s in b.starts]
    assert [s["objective"] for s in a.starts] != [s["objective"] for s in c.starts]
    # different seeds draw different start points
    pa = f_cfy.initial_point(np.random.default_rng(np.random.SeedSequence(11).spawn(2)[0]))["u.phase"]
    pc = f_cfy.initial_point(np.random.default_rng(np.random.SeedSequence(12).spawn(2)[0]))["u.phase"]
    assert np.max(np.abs(pa - pc)) > 0.1
    for r in (a, c):
        check_result(r, f_cfy)


# ------------------------------------------------------------------------------ registry errors
def test_backend_refusals_raise_solver_error(f_cfy: Formulation, f_cfu: Formulation) -> None:
    with pytest.raises(SolverError, match=r"'polya' does not accept.*limit blocks"):
        solve(min_cf_u(layout(), max_du=1.0), "polya")
    with pytest.raises(SolverError, match=r"'polya' does not accept.*not a CrestFactor on the multisine"):
        solve(Formulation(Multisine(layout()), objective=PeakAmplitude(("u",))), "polya")
    with pytest.raises(SolverError, match=r"'polya' does not accept.*limit blocks"):
        solve(f_cfy, "polya")
    with pytest.raises(SolverError, match=r"'clarabel' does not accept.*phases are decision variables"):
        solve(f_cfu, "clarabel")
    with pytest.raises(SolverError, match="registered") as e:
        solve(f_cfu, "no-such-solver")
    for name in ("ipopt", "pyomo", "polya", "clarabel"):
        assert name in str(e.value)
        assert name in available()
    with pytest.raises(SolverError, match="unknown solver"):
        backend("nope")
    assert issubclass(SolverError, ValueError)
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="starts must be an integer >= 1"):
            solve(f_cfu, "ipopt", starts=bad)


def test_auto_chooses_backend(f_cfu: Formulation, f_cfy: Formulation, f_lp: Formulation) -> None:
    assert choose(f_lp) == "clarabel"
    assert choose(f_cfu) == "polya"
    assert choose(f_cfy) == "reduced-sqp"  # a constrained crest factor the reduced space covers
    assert choose(min_cf_u(layout(), max_abs_u=3.0)) == "reduced-sqp"  # constrained CF: the reduced-space SQP
    assert choose(min_cf_u(layout(), model0())) == "polya"  # linear predictor, objective on u only
    r = solve(f_cfu, seed=1)
    assert r.solver == "polya"
    check_result(r, f_cfu)


# ---------------------------------------------------------------------------------- clarabel LP
def _linprog_peak(L: Layout, phases: np.ndarray, max_move: float) -> float:
    """min t s.t. |u_c(k)| <= t, |u_c(k) - u_c(k-1)| <= max_move, snow scales in their bounds, with
    u_c(k) = sum_l s_l A_lc cos(2 pi i_l k / Ns + theta_lc + phi_l) built here from the lines."""
    Ns, m = L.Ns, L.channels
    k = np.arange(Ns)
    free = [l for l, ln in enumerate(L.lines) if ln.bounds is not None]
    nf = len(free)
    base = np.zeros((Ns, m))
    S = np.zeros((m, Ns, nf))  # u_c = base_c + S_c @ s
    for l, ln in enumerate(L.lines):
        for c, a, th in zip(ln.channels, ln.amplitude, ln.offset, strict=True):
            wave = a * np.cos(2.0 * np.pi * ln.index * k / Ns + th + phases[l])
            if ln.bounds is None:
                base[:, c] += wave
            else:
                S[c, :, free.index(l)] += wave
    rows, rhs = [], []
    for c in range(m):
        D = S[c] - np.roll(S[c], 1, axis=0)
        db = base[:, c] - np.roll(base[:, c], 1)
        for sign in (1.0, -1.0):
            rows.append(np.hstack([sign * S[c], -np.ones((Ns, 1))]))
            rhs.append(-sign * base[:, c])
            rows.append(np.hstack([sign * D, np.zeros((Ns, 1))]))
            rhs.append(max_move - sign * db)
    bounds = [L.lines[l].bounds for l in free] + [(0, None)]
    cost = np.zeros(nf + 1)
    cost[-1] = 1.0
    res = scipy.optimize.linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), bounds=bounds,
                                 method="highs")
    assert res.status == 0
    return float(res.fun)


def test_clarabel_lp_matches_linprog_and_ipopt(f_lp: Formulation) -> None:
    rc = solve(f_lp, "clarabel")
    assert rc.solver == "clarabel" and rc.status == "optimal" and rc.feasible
    check_result(rc, f_lp)
    ref = _linprog_peak(snow_layout(), SNOW_PHASES, MAX_MOVE_LP)
    assert rc.objective == pytest.approx(ref, rel=1e-6)
    ri = solve(f_lp, "ipopt")
    assert ri.feasible
    check_result(ri, f_lp)
    assert ri.objective == pytest.approx(ref, rel=1e-6)
    # the move limit is active (the LP without it has a lower peak ... or the same one but bigger moves)
    free = _linprog_peak(snow_layout(), SNOW_PHASES, 1e6)
    assert ref > free + 1e-3
    u = rc.signals["u"]
    assert np.max(np.abs(u - np.roll(u, 1, axis=0))) == pytest.approx(MAX_MOVE_LP, abs=1e-6)
    ra = solve(f_lp)
    assert ra.solver == "clarabel" and ra.objective == pytest.approx(ref, rel=1e-6)


# ------------------------------------------------------------------------------------ recursion
def test_recursion_arx_equals_exact_zoh_first_order() -> None:
    K, tau, T = 2.0, 5.0, 1.0
    a = np.exp(-T / tau)
    b = K * (1.0 - a)
    L = zippered(1, 32, T, 5)

    def arx(ops, y_past, u_past):
        return a * y_past[0] + b * u_past[1]

    f = Formulation(Multisine(L), [Recursion(arx, outputs=1, na=1, nb=2)], CrestFactor(("y",)))
    assert choose(f) == "ipopt"
    r = solve(f, "ipopt", seed=0)
    assert r.status == "optimal" and r.feasible
    assert r.residuals["y.dynamics"] <= 1e-8
    check_result(r, f)
    y_ref = LinearPlant([[(K, tau, 0.0)]]).periodic_steady_state(r.signals["u"], T)
    np.testing.assert_allclose(r.signals["y"], y_ref, rtol=0, atol=1e-8 * np.abs(y_ref).max())
    # min CF(y) did something: the output crest factor beats that of the input
    assert r.objective == pytest.approx(crest(y_ref)[0], rel=1e-6)
    assert r.objective < crest(r.signals["u"])[0]


# --------------------------------------------------------------------------------- user blocks


def test_user_block_composes_with_others(f_cfu: Formulation) -> None:
    x0 = x0_of(f_cfu, 4)
    free = solve(f_cfu, "ipopt", x0=x0)
    dfree = np.max(np.abs(free.signals["u"][:, 0] - free.signals["u"][:, 1]))
    u = free.signals["u"]
    floor = np.sqrt(np.sum(np.mean(u * u, axis=0)))  # rms of u1 - u2 (orthogonal channels): |d|max >= it
    bound = floor + 0.5 * (dfree - floor)
    assert dfree > bound + 0.05
    f = Formulation(Multisine(layout()), objective=CrestFactor(("u",)), limits=[MoveLimit("u", 3.0)],
                    blocks=[DiffLimit("u", 0, 1, bound)])
    assert choose(f) == "ipopt"
    with pytest.raises(SolverError, match="limit blocks"):
        solve(f, "polya")
    ri = solve(f, "ipopt", x0=x0)
    rp = solve(f, "pyomo", x0=x0)
    for r in (ri, rp):
        assert r.feasible and r.status == "optimal"
        check_result(r, f)
        assert {"diff.upper", "diff.lower"} <= set(r.residuals)
        d = r.signals["u"][:, 0] - r.signals["u"][:, 1]
        assert np.max(np.abs(d)) <= bound + 1e-6
        assert np.max(np.abs(d)) == pytest.approx(bound, abs=1e-5)  # active
    assert rp.objective == pytest.approx(ri.objective, rel=1e-6)
    assert ri.objective >= free.objective - 1e-9


# ------------------------------------------------------------------------------------ known bugs
def test_nyquist_line_objective_is_true_crest_factor() -> None:
    with pytest.raises(ValueError, match="Nyquist line"):  # refused by Layout (crident.signals.layout)
        Layout(16, 1.0, 1, (Line(8, "primary", (0,), (1.0,), (0.0,)),))
    L = Layout(17, 1.0, 1, (Line(1, "primary", (0,), (1.0,), (0.0,)),
                            Line(3, "primary", (0,), (1.0,), (0.0,)),
                            Line(8, "primary", (0,), (1.0,), (0.0,))))
    f = min_cf_u(L)
    r = solve(f, "ipopt", seed=0)
    assert r.feasible
    assert r.objective == pytest.approx(r.metrics["u1"]["CF"], rel=1e-6)


def test_polya_min_cf_y_through_the_stacked_output_layout() -> None:
    """min CF(y) without limits: the Pólya driver works on the outputs as multisines on the input's lines;
    its design, verified with the model's own numbers, is within 1% of Ipopt polishing it."""
    L = zippered(2, 64, 15.0, 6, na=0, hf=0.0)
    f = Formulation(Multisine(L), [LinearSteadyState(model0())], CrestFactor(("y",)), name="cfy")
    assert choose(f) == "polya"
    rp = solve(f, "polya", starts=3, seed=1)
    assert rp.feasible
    y = rp.signals["y"]
    cf = np.max(np.abs(y), axis=0) / np.sqrt(np.mean(y**2, axis=0))
    assert rp.objective == pytest.approx(cf.max(), rel=1e-9)
    np.testing.assert_allclose(y, model0().periodic_steady_state(rp.signals["u"], 15.0), atol=1e-9)
    ri = solve(f, "ipopt", starts=1, x0=rp.values)
    assert ri.objective >= 0.99 * rp.objective


def test_lifted_model_keeps_the_dense_optimum(f_cfy: Formulation) -> None:
    """Lifting (the default with limits) changes the model's shape, not its feasible set: at the dense
    model's optimum the lifted model has the same objective and residuals, and Ipopt started there on
    the lifted model (phases and t given; the lifted samples are completed from them) stays there."""
    lifted = min_cf_y(layout(), model0(), max_du=2.0, max_abs_u=2.4, max_abs_y=9.0)
    assert lifted.lift and not f_cfy.lift
    ri = solve(f_cfy, "ipopt", x0=x0_of(f_cfy, 0))
    assert ri.feasible
    x0 = {k: ri.values[k] for k in ("u.phase", "objective.t")}
    ev = lifted.evaluate(x0)
    assert ev.objective == pytest.approx(ri.objective, rel=1e-12)
    assert ev.max_residual == pytest.approx(ri.max_residual, rel=1e-6, abs=1e-12)
    assert set(ev.residuals) >= set(ri.residuals)
    rl = solve(lifted, "ipopt", x0=x0, options=WARM_START_OPTIONS)
    assert rl.feasible and rl.status == "optimal"
    check_result(rl, lifted)
    assert rl.objective == pytest.approx(ri.objective, rel=1e-6)
    assert rl.iterations <= 10
    # the lifted samples of the start were completed from x0's phases, not drawn at random
    start = lifted.complete({**lifted.initial_point(np.random.default_rng(0)), **x0})
    np.testing.assert_allclose(lifted.evaluate(start).signals["u"], ev.signals["u"], rtol=0, atol=1e-12)
