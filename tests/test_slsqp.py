"""Tests of the ``slsqp`` backend (SciPy SLSQP on the CasADi graph): verified results on a small
min CF(u) and a small constrained min CF(y) problem, agreement with Ipopt from the same start, exact
derivatives, statuses and option errors.

Every design is checked against an independent recomputation from its signals (crest factors with
numpy, periodic moves with ``np.roll``, amplitudes).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from crident.formulations import Block, Context, CrestFactor, Formulation, Multisine, min_cf_u, min_cf_y
from crident.plants import model0
from crident.solvers import STATUSES, available, backend, solve
from crident.solvers.slsqp import (
    DEFAULT_OPTIONS,
    SlsqpBackend,
    check_options,
    compile_functions,
    slsqp_status,
)

from crident.signals.layouts import zippered

TOL = 1e-6
MAX_DU, MAX_ABS_U, MAX_ABS_Y = 2.0, 2.4, 9.0


def layout():
    return zippered(2, 32, 1.0, 4, na=1, hf=0.3)  # 10 lines, 5 per channel


@pytest.fixture(scope="module")
def f_cfu() -> Formulation:
    return min_cf_u(layout())


@pytest.fixture(scope="module")
def f_cfy() -> Formulation:
    return min_cf_y(layout(), model0(), max_du=MAX_DU, max_abs_u=MAX_ABS_U, max_abs_y=MAX_ABS_Y)


@pytest.fixture(scope="module")
def slsqp_best3(f_cfy: Formulation) -> Any:
    """SLSQP's best of three seeded starts (solved once for the tests that read it)."""
    return solve(f_cfy, "slsqp", starts=3, seed=0)


def start(f: Formulation, i: int, n: int = 3, seed: int = 0) -> dict[str, np.ndarray]:
    """Start ``i`` of ``solve(..., starts=n, seed=seed)``."""
    return f.initial_point(np.random.default_rng(np.random.SeedSequence(seed).spawn(n)[i]))


def crest(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x), axis=0) / np.sqrt(np.mean(x * x, axis=0))


def test_registered_and_accepts_everything(f_cfu: Formulation, f_cfy: Formulation) -> None:
    assert "slsqp" in available()
    be = backend("slsqp")
    assert isinstance(be, SlsqpBackend)
    assert be.accepts(f_cfu) == (True, "") and be.accepts(f_cfy) == (True, "")


def test_min_cf_u_verified_and_close_to_ipopt(f_cfu: Formulation) -> None:
    x0 = start(f_cfu, 0)
    r = solve(f_cfu, "slsqp", x0=x0)
    assert r.solver == "slsqp" and r.status == "optimal" and r.feasible
    assert r.max_residual <= TOL
    u = r.signals["u"]
    np.testing.assert_allclose(u, f_cfu.signal.layout.synthesize(r.values["u.phase"]), atol=1e-10)
    assert r.objective == pytest.approx(float(np.max(crest(u))), rel=1e-6)  # epigraph t is tight
    ri = solve(f_cfu, "ipopt", x0=x0)
    assert ri.feasible
    assert r.objective <= ri.objective * 1.03
    assert r.objective < crest(f_cfu.evaluate(x0).signals["u"]).max()  # it improved on the start


def test_min_cf_y_constrained_verified_and_close_to_ipopt(f_cfy: Formulation, slsqp_best3: Any) -> None:
    x0 = start(f_cfy, 2)
    r = solve(f_cfy, "slsqp", x0=x0)
    assert r.status == "optimal" and r.feasible and r.max_residual <= TOL
    u, y = r.signals["u"], r.signals["y"]
    assert r.objective == pytest.approx(float(np.max(crest(y))), rel=1e-6)
    # limits recomputed from the signals, not from the model
    assert np.max(np.abs(u - np.roll(u, 1, axis=0))) <= MAX_DU + TOL
    assert np.max(np.abs(u)) <= MAX_ABS_U + TOL
    assert np.max(np.abs(y)) <= MAX_ABS_Y + TOL
    # SLSQP is a local method whose stopping point depends on SciPy's version: SciPy 1.17's SLSQP stops
    # at 1.344 from start 2 (reported optimal), a point from which Ipopt still descends to 1.281.  The
    # comparison is therefore best of three starts against best of three starts.
    best = slsqp_best3
    ri = solve(f_cfy, "ipopt", starts=3, seed=0)
    assert ri.feasible and best.feasible and best.objective <= r.objective
    assert best.objective == pytest.approx(ri.objective, rel=0.03)


def test_multistart_returns_best_feasible(slsqp_best3: Any) -> None:
    r = slsqp_best3
    assert len(r.starts) == 3 and all(s["status"] in STATUSES for s in r.starts)
    ok = [s["objective"] for s in r.starts if s["feasible"] and s["status"] in ("optimal", "max_iter")]
    assert ok and r.feasible and r.objective == pytest.approx(min(ok))


def test_exact_derivatives_match_finite_differences(f_cfy: Formulation) -> None:
    comp = compile_functions(f_cfy)
    assert compile_functions(f_cfy) is comp  # cached on the formulation
    x = comp.pack(start(f_cfy, 1))
    f0, g0 = comp.fg(x)
    J = np.asarray(comp.jac_in(x).full())
    h = 1e-6
    rng = np.random.default_rng(0)
    d = rng.standard_normal(x.size)
    fd_f = (float(comp.fg(x + h * d)[0]) - float(comp.fg(x - h * d)[0])) / (2 * h)
    assert fd_f == pytest.approx(float(np.asarray(g0).reshape(-1) @ d), rel=1e-5, abs=1e-8)
    gp, gm = np.asarray(comp.g_in(x + h * d)).reshape(-1), np.asarray(comp.g_in(x - h * d)).reshape(-1)
    fd_g = (gp - gm) / (2 * h)
    np.testing.assert_allclose(fd_g, J @ d, rtol=1e-5, atol=1e-6)
    # inequality rows are ub - lhs >= 0: at a feasible point all are nonnegative
    r = solve(f_cfy, "slsqp", x0=start(f_cfy, 2))
    assert np.min(np.asarray(comp.g_in(comp.pack(r.values)))) >= -TOL


def test_iteration_limit_is_max_iter(f_cfu: Formulation) -> None:
    raw = backend("slsqp").solve_once(f_cfu, start(f_cfu, 0), {"maxiter": 1})
    assert raw.status == "max_iter" and raw.iterations <= 1
    assert "Iteration limit" in raw.message


def test_time_limit_is_max_iter(f_cfy: Formulation) -> None:
    raw = backend("slsqp").solve_once(f_cfy, start(f_cfy, 2), {"max_seconds": 1e-9})
    assert raw.status == "max_iter" and "time limit" in raw.message


def test_status_mapping() -> None:
    assert slsqp_status(0, True) == "optimal"
    assert slsqp_status(9, False) == "max_iter"
    assert slsqp_status(4, False) == "infeasible"
    for mode in (2, 3, 5, 6, 7, 8):  # 8: "Positive directional derivative for linesearch"
        assert slsqp_status(mode, False) == "failed"


class TBand(Block):
    """User block with contradicting limits on the epigraph variable: 3 <= t <= 2."""

    name = "tband"

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"limits"})

    def build(self, ctx: Context) -> None:
        t = ctx.var_expr["objective.t"]
        ctx.add_le("t_cap", t, 2.0)
        ctx.add_ge("t_floor", t, 3.0)


def test_infeasible_model_is_not_reported_feasible() -> None:
    f = Formulation(Multisine(layout()), objective=CrestFactor(("u",)), limits=[TBand()])
    r = solve(f, "slsqp", starts=1)
    assert r.status in ("infeasible", "failed") and not r.feasible
    assert r.residuals["tband.t_cap"] > 0.1 or r.residuals["tband.t_floor"] > 0.1


@pytest.mark.parametrize("opts, match", [
    ({"max_iter": 10}, "unknown slsqp option"),
    ({"ipopt.max_iter": 10}, "unknown slsqp option"),
    ({"maxiter": 0}, "maxiter must be an integer >= 1"),
    ({"maxiter": 2.5}, "maxiter must be an integer >= 1"),
    ({"maxiter": True}, "maxiter must be an integer >= 1"),
    ({"ftol": 0.0}, "ftol must be a finite number > 0"),
    ({"ftol": float("nan")}, "ftol must be a finite number > 0"),
    ({"ftol": "1e-6"}, "ftol must be a finite number > 0"),
    ({"max_seconds": -1}, "max_seconds must be None or a number > 0"),
])
def test_bad_options_raise_clear_errors(f_cfu: Formulation, opts: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve(f_cfu, "slsqp", options=opts)


def test_default_options() -> None:
    assert check_options({}) == {**DEFAULT_OPTIONS, "maxiter": 500}
    opts = check_options({"maxiter": np.int64(7), "ftol": 1e-6})
    assert opts == {"maxiter": 7, "ftol": 1e-6, "max_seconds": None}
