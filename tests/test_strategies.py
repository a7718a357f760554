"""Tests of the search strategies (crident.solvers.strategies), the Result's timings and backend stats,
the parallel multistart and ``available()``.

Independent checks: crest factors and limits recomputed from the returned signals; the multistart on 2
worker processes against the same call in this process (bit for bit); the reweighting loop against the
fixed point of the Cauchy M-estimator found by ``scipy.optimize.brentq``.
"""

from __future__ import annotations

import json
import pickle
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import scipy.optimize
from crident.formulations import AmplitudeLimit, Block, Context, Formulation, MoveLimit, min_cf_y
from crident.plants import model0
from crident.solvers import Backend, available, backend, register, solve, strategies
from crident.solvers.base import _REGISTRY, _REQUIRES
from userblocks import DiffLimit

from crident.errors import InputError
from crident.reproduce.table2 import formulation as table2_formulation
from crident.signals.layouts import zippered


def small_cfy(**kw: Any) -> Formulation:
    lim = {"max_du": 2.0, "max_abs_u": 2.4, "max_abs_y": 9.0, **kw}
    return min_cf_y(zippered(2, 32, 1.0, 4, na=1, hf=0.3), model0(), **lim)


def crest(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x), axis=0) / np.sqrt(np.mean(x * x, axis=0))


def moves(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x - np.roll(x, 1, axis=0)), axis=0)


# ------------------------------------------------------------------------- Result: timings and stats
def test_compile_reported_apart_from_the_solves() -> None:
    f = small_cfy()
    r = solve(f, "ipopt", starts=3, seed=0)
    first, *rest = r.starts
    assert first["compile_seconds"] > 0.0 and all(s["compile_seconds"] == 0.0 for s in rest)
    assert r.compile_seconds == pytest.approx(sum(s["compile_seconds"] for s in r.starts), rel=1e-12)
    # solve times exclude compilation: solves + compile fit in the call's wall time
    assert sum(s["seconds"] for s in r.starts) + r.compile_seconds <= r.seconds
    # the best start's solve time covers the function evaluations CasADi timed during that solve
    evals = sum(v for k, v in r.stats.items() if k.startswith("t_wall_nlp_"))
    assert 0.0 < evals <= r.solve_seconds
    assert r.iterations == r.stats["iter_count"] and r.stats["return_status"] == r.message
    # a second call reuses the compiled model
    r2 = solve(f, "ipopt", starts=1, seed=0)
    assert r2.compile_seconds == 0.0
    d = json.loads(json.dumps(r.to_dict()))
    assert d["compile_seconds"] == r.compile_seconds and d["stats"]["iter_count"] == r.iterations


@pytest.mark.parametrize("solver", ["pyomo", "polya-ipopt", "slsqp"])
def test_every_backend_reports_compile_apart(solver: str) -> None:
    f = small_cfy()
    # polya-ipopt's lp models depend on the reference level (by default each start's own): fixed here
    opts = {"maxiter": 5} if solver == "slsqp" else ({"reference": 2.0} if solver == "polya-ipopt" else None)
    r = solve(f, solver, starts=2, seed=0, options=opts)
    assert r.starts[0]["compile_seconds"] > 0.0 and r.starts[1]["compile_seconds"] == 0.0
    assert sum(s["seconds"] for s in r.starts) + r.compile_seconds <= r.seconds
    json.dumps(r.to_dict())  # the stats kept are JSON-safe (the Pyomo model is not among them)
    assert "model" not in r.to_dict()["stats"]


def test_polya_compiles_the_stacked_layout_once() -> None:
    f = small_cfy()
    g = Formulation(f.signal, f.outputs, f.objective, name="limit-free")
    r = solve(g, "polya", starts=3, seed=0)
    assert r.starts[0]["compile_seconds"] > 0.0 and r.starts[2]["compile_seconds"] == 0.0
    assert r.objective == pytest.approx(float(np.max(crest(r.signals["y"]))), rel=1e-12)


# ------------------------------------------------------------------------- available()
class _NeedsMissing(Backend):
    name = "needs-missing"
    requires = ("crident_no_such_package_xyz",)

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        return True, ""


def test_available_lists_only_installed_backends() -> None:
    register("needs-missing", _NeedsMissing)
    try:
        assert "needs-missing" not in available()
        why = available(details=True)["needs-missing"]
        assert "crident_no_such_package_xyz" in why
        for name in ("ipopt", "pyomo", "polya", "polya-ipopt", "clarabel", "slsqp"):
            assert name in available() and available(details=True)[name] == ""
        with pytest.raises(ValueError, match="not available.*crident_no_such_package_xyz"):
            backend("needs-missing")
    finally:
        _REGISTRY.pop("needs-missing", None)
        _REQUIRES.pop("needs-missing", None)
    assert "needs-missing" not in available(details=True)


# ------------------------------------------------------------------------- parallel multistart
def test_workers_give_the_same_result_bit_for_bit() -> None:
    f = small_cfy()
    r1 = solve(f, "ipopt", starts=4, seed=11, workers=1)
    r2 = solve(small_cfy(), "ipopt", starts=4, seed=11, workers=2)
    assert r2.objective == r1.objective
    assert set(r2.values) == set(r1.values)
    for k, v in r1.values.items():
        np.testing.assert_array_equal(r2.values[k], v, err_msg=k)
    assert [s["objective"] for s in r2.starts] == [s["objective"] for s in r1.starts]
    assert [s["iterations"] for s in r2.starts] == [s["iterations"] for s in r1.starts]
    assert r2.compile_seconds > 0.0  # the workers compiled their own copies


def test_workers_take_an_unpicklable_model_where_processes_fork() -> None:
    from crident.formulations import CrestFactor, Multisine, Recursion

    a, b = 0.8, 0.4

    def arx(ops: Any, y_past: Any, u_past: Any) -> Any:  # a closure: does not pickle
        return a * y_past[0] + b * u_past[1]

    f = Formulation(Multisine(zippered(1, 32, 1.0, 5)), [Recursion(arx, outputs=1, na=1, nb=2)], CrestFactor(("y",)))
    with pytest.raises(InputError, match="block 'y' \\(Recursion\\) does not pickle"):
        strategies.check_picklable(f)
    if strategies._pool_context().get_start_method() != "fork":
        pytest.skip("no fork start method: the formulation must pickle")
    r1 = solve(f, "ipopt", starts=3, seed=4)
    r2 = solve(f, "ipopt", starts=3, seed=4, workers=2)
    assert r2.objective == r1.objective
    np.testing.assert_array_equal(r2.values["u.phase"], r1.values["u.phase"])


def test_workers_validated() -> None:
    f = small_cfy()
    for bad in (0, -1, 1.5, True):
        with pytest.raises(InputError, match="workers must be an integer >= 1"):
            solve(f, "ipopt", workers=bad)  # type: ignore[arg-type]


def test_formulations_pickle() -> None:
    for case in ("case1", "case2", "case3", "case4"):
        f = table2_formulation(case)
        strategies.check_picklable(f)
        g = pickle.loads(pickle.dumps(f))
        x = f.initial_point(np.random.default_rng(0))
        assert g.evaluate(x).objective == f.evaluate(x).objective
    f = small_cfy()
    f.limits.append(DiffLimit("u", 0, 1, 3.0))
    strategies.check_picklable(f)

    class Local(Block):  # a block holding a lambda does not pickle: the error names it
        name = "local"

        def __init__(self) -> None:
            self.fn = lambda x: x

        def build(self, ctx: Context) -> None:
            pass

    f.extra.append(Local())
    with pytest.raises(InputError, match="block 'local'"):
        strategies.check_picklable(f)


def test_explicit_start_list() -> None:
    f = small_cfy()
    x0s = [{"u.phase": f.initial_point(np.random.default_rng(s))["u.phase"]} for s in (3, 4)]
    r = solve(f, "ipopt", starts=1, seed=0, x0=x0s)
    assert len(r.starts) == 2
    points = strategies.start_points(f, 1, 0, x0s)
    np.testing.assert_array_equal(points[1]["u.phase"], x0s[1]["u.phase"])
    for i, x0 in enumerate(points):  # each start is the one-start solve from that (complete) point
        assert r.starts[i]["objective"] == solve(f, "ipopt", starts=1, seed=0, x0=x0).objective
    assert r.objective == min(s["objective"] for s in r.starts if s["feasible"])


# ------------------------------------------------------------------------- relaxed, then constrained
def test_relaxed_then_constrained() -> None:
    f = small_cfy()
    r = strategies.relaxed_then_constrained(f, relaxed_starts=6, keep=3,
                                            solvers=(("ipopt", 3), ("polya-ipopt", 1)), seed=2)
    assert r.formulation is f and r.feasible
    y = r.signals["y"]
    assert r.objective == pytest.approx(float(np.max(crest(y))), rel=1e-6)
    assert np.max(np.abs(y)) <= 9.0 + 1e-6 and np.max(moves(r.signals["u"])) <= 2.0 + 1e-6
    relaxed, *stages = r.history
    # the relaxed stage is a plain Pólya multistart of the limit-free model
    direct = solve(strategies.without_limits(f), "polya", starts=6, seed=2)
    assert relaxed["stage"] == "relaxed" and relaxed["objective"] == direct.objective
    assert relaxed["relaxed_objectives"] == sorted(relaxed["relaxed_objectives"])
    assert len(relaxed["relaxed_objectives"]) == 3
    assert [s["solver"] for s in stages] == ["ipopt", "polya-ipopt"]
    assert r.objective == min(s["objective"] for s in stages if s["feasible"])
    assert relaxed["objective"] <= r.objective + 1e-9  # limits cannot lower the optimum (same search)
    with pytest.raises(InputError, match="keep"):
        strategies.relaxed_then_constrained(f, keep=0)


# ------------------------------------------------------------------------- continuation on the limits
def test_scale_limit() -> None:
    m = strategies.scale_limit(MoveLimit("u", [0.5, 1.0]), 2.0)
    assert isinstance(m, MoveLimit) and m.max_move == [1.0, 2.0] and m.name == "limit_move_u"
    a = strategies.scale_limit(AmplitudeLimit("y", max_abs=0.5, lower=-0.25), 1.5)
    assert isinstance(a, AmplitudeLimit) and a.max_abs == 0.75 and a.lower == -0.375 and a.upper is None
    with pytest.raises(InputError, match="scaled\\(factor\\)"):
        strategies.scale_limit(DiffLimit("u", 0, 1, 1.0), 2.0)


def test_continuation() -> None:
    f = small_cfy()
    r = strategies.continuation(f, factors=(1.4, 1.2, 1.05), solver="ipopt", seed=0)
    assert [h["factor"] for h in r.history] == [1.4, 1.2, 1.05, 1.0]
    assert r.formulation is f and r.feasible
    assert np.max(np.abs(r.signals["y"])) <= 9.0 + 1e-6 and np.max(moves(r.signals["u"])) <= 2.0 + 1e-6
    assert r.objective == pytest.approx(float(np.max(crest(r.signals["y"]))), rel=1e-6)
    assert all(h["feasible"] for h in r.history) and r.history[-1]["objective"] == r.objective
    # the last stage is the original model warm-started from the previous stage's design: the same
    # chain by hand gives the same design
    prev = None
    for s in (1.4, 1.2, 1.05, 1.0):
        fs = f if s == 1.0 else strategies.scaled_limits(f, s)
        prev = solve(fs, "ipopt", seed=0, x0=None if prev is None else prev.values)
        if s != 1.0:
            assert fs.limits[0].max_move == pytest.approx(2.0 * s)  # type: ignore[attr-defined]
    assert prev is not None and prev.objective == r.objective
    for bad in ((1.0, 1.2), (0.5,), (1.2, 1.2)):
        with pytest.raises(InputError, match="strictly decreasing"):
            strategies.continuation(f, factors=bad)


# ------------------------------------------------------------------------- iterative reweighting
@dataclass
class WeightedLocation(Block):
    """User block: min_x sum_i w_i (x - b_i)^2 (a weighted least-squares location fit)."""

    b: list[float]
    weights: list[float] = field(default_factory=list)
    name: str = "wls"

    def __post_init__(self) -> None:
        if not self.weights:
            self.weights = [1.0] * len(self.b)

    def build(self, ctx: Context) -> None:
        x = ctx.variable("x", 1, lb=-100.0, ub=100.0, init=0.0)
        r = x[0, 0]
        total = 0.0
        for bi, wi in zip(self.b, self.weights, strict=True):
            total = total + wi * (r - bi) ** 2
        ctx.minimize(total)

    def describe(self) -> dict[str, Any]:
        return {"block": "WeightedLocation", "b": self.b, "weights": self.weights}


def test_reweighted_reaches_the_m_estimate() -> None:
    b = np.array([0.0, 0.3, 1.1, 1.6, 2.0, 9.0, 12.0])  # two outliers
    blk = WeightedLocation(b.tolist())
    f = Formulation(blk, name="cauchy location")
    seen: list[float] = []

    def update(form: Formulation, r: Any) -> float:
        x = float(r.values["wls.x"][0])
        # each solve is the weighted mean for the weights it was solved with
        w_old = np.asarray(blk.weights)
        assert x == pytest.approx(float(w_old @ b / w_old.sum()), abs=1e-7)
        seen.append(x)
        w = 1.0 / (1.0 + (x - b) ** 2)  # Cauchy IRLS weights
        blk.weights = w.tolist()
        return float(np.max(np.abs(w - w_old) / w_old))

    r = strategies.reweighted(f, update, solver="ipopt", tol=1e-9, max_iter=200)
    # the fixed point solves sum psi(x - b_i) = 0 with psi(r) = r / (1 + r^2), near the bulk of the data
    x_star = scipy.optimize.brentq(lambda x: float(np.sum((x - b) / (1 + (x - b) ** 2))), 0.0, 3.0)
    assert r.history[-1]["converged"] and len(r.history) == len(seen) > 3
    assert float(r.values["wls.x"][0]) == pytest.approx(x_star, abs=1e-6)
    assert seen[0] == pytest.approx(float(b.mean()), abs=1e-7)  # the first solve: equal weights
    r_short = strategies.reweighted(Formulation(WeightedLocation(b.tolist())), lambda *_: 1.0, solver="ipopt",
                                    max_iter=2)
    assert len(r_short.history) == 2 and not r_short.history[-1]["converged"]
