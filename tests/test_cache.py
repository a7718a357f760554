"""Tests of the solver-side cache of compiled problems (crident.solvers.cache).

The two defects of issue #7 are tested here with the public API only (``solve``, ``f.limits.append``),
so that the tests run unchanged against the code before the fix, where both fail:

* ``test_polya_ipopt_same_start_same_result``: before, ``polya-ipopt`` kept the lp reference level of
  the first start it saw on the formulation (2.0 from the seed-7 start), so the seed-6 start gave
  1.6459 after it and 2.3964 on a fresh formulation (checked against the previous main);
* ``test_appended_limit_is_compiled``: before, the compiled NLP stayed on the formulation after a limit
  block was appended; Ipopt solved the old model and the verification reported the new limit violated
  by 0.578 (checked against the previous main).
"""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest
from crident.formulations import Formulation, MoveLimit, min_cf_y
from crident.plants import model0
from crident.solvers import cache, solve

from crident.signals.layouts import zippered


def small_cfy() -> Formulation:
    """Lifted min CF(y) of Model0 on a 10-line zippered layout, with u move/amplitude and y limits."""
    return min_cf_y(zippered(2, 32, 1.0, 4, na=1, hf=0.3), model0(), max_du=2.0, max_abs_u=2.4, max_abs_y=9.0)


def phases(f: Formulation, seed: int) -> dict[str, np.ndarray]:
    return {"u.phase": f.initial_point(np.random.default_rng(seed))["u.phase"]}


def worst_cf(x: np.ndarray) -> float:
    return float(np.max(np.max(np.abs(x), axis=0) / np.sqrt(np.mean(x * x, axis=0))))


# ------------------------------------------------------------------------- defect 1: polya-ipopt reference
def test_polya_ipopt_same_start_same_result() -> None:
    fresh = small_cfy()
    r_fresh = solve(fresh, "polya-ipopt", x0=phases(fresh, 6))
    used = small_cfy()
    solve(used, "polya-ipopt", x0=phases(used, 7))  # another start first, on the same formulation
    r_used = solve(used, "polya-ipopt", x0=phases(used, 6))
    assert r_used.objective == r_fresh.objective
    for k, v in r_fresh.values.items():
        np.testing.assert_array_equal(r_used.values[k], v, err_msg=k)


def test_polya_ipopt_reference_is_the_starts_worst_cf() -> None:
    f = small_cfy()
    for seed in (6, 7):
        x0 = phases(f, seed)
        r = solve(f, "polya-ipopt", x0=x0)
        y0 = f.evaluate(f.complete({**f.initial_point(np.random.default_rng(0)), **x0})).signals["y"]
        assert r.stats["reference"] == pytest.approx(round(max(1.0, worst_cf(y0)), 1), abs=1e-12)
    # an explicit reference is an option, and a bad one is refused with the option's name
    r = solve(f, "polya-ipopt", x0=phases(f, 6), options={"reference": 3.0})
    assert r.stats["reference"] == 3.0
    with pytest.raises(ValueError, match="reference must be a number > 0"):
        solve(f, "polya-ipopt", x0=phases(f, 6), options={"reference": -1.0})


# ------------------------------------------------------------------------- defect 2: appended limit block
@pytest.mark.parametrize("solver", ["ipopt", "pyomo"])
def test_appended_limit_is_compiled(solver: str) -> None:
    f = small_cfy()
    r1 = solve(f, solver, seed=0)
    assert r1.feasible
    y = r1.signals["y"]
    bound = 0.9 * float(np.max(np.abs(y - np.roll(y, 1, axis=0))))  # active: below the design's move
    f.limits.append(MoveLimit("y", max_move=bound, name="limit_move_y_new"))
    r2 = solve(f, solver, seed=0, x0={"u.phase": r1.values["u.phase"]})
    assert r2.feasible, r2.residuals
    y2 = r2.signals["y"]
    assert float(np.max(np.abs(y2 - np.roll(y2, 1, axis=0)))) <= bound + 1e-6  # recomputed here
    assert r2.objective >= r1.objective - 1e-6  # a further limit cannot lower the optimum found


# ------------------------------------------------------------------------- the cache itself
def test_compiled_keys_on_fingerprint_and_options() -> None:
    f = small_cfy()
    calls: list[int] = []

    def build() -> list[int]:
        calls.append(1)
        return [len(calls)]

    a, s_a = cache.compiled(f, "test", {"x": 1}, build)
    b, s_b = cache.compiled(f, "test", {"x": 1}, build)
    assert a is b and s_b == 0.0 and s_a >= 0.0 and len(calls) == 1
    c, _ = cache.compiled(f, "test", {"x": 2}, build)  # other options: another entry
    assert c is not a and len(calls) == 2
    d, _ = cache.compiled(f, "test", {"x": 1}, build, extra=("p", 4))
    assert d is not a and len(calls) == 3
    f.limits.append(MoveLimit("y", max_move=1.0, name="extra_move"))  # the model changes
    e, _ = cache.compiled(f, "test", {"x": 1}, build)
    assert e is not a and len(calls) == 4
    assert all(k[0] == f.fingerprint() for k in cache.entries(f))  # the stale entries were dropped
    cache.clear(f)
    assert cache.entries(f) == {}


def test_cache_does_not_keep_the_formulation_alive() -> None:
    f = small_cfy()
    for s in ("ipopt", "pyomo", "polya-ipopt"):
        solve(f, s, seed=0)
    assert len(cache.entries(f)) >= 3
    ref = weakref.ref(f)
    del f
    gc.collect()
    assert ref() is None


def test_solvers_do_not_write_to_the_formulation() -> None:
    f = small_cfy()
    g = Formulation(f.signal, f.outputs, f.objective, name="limit-free")
    before_f = set(getattr(f, "_cache", {}))
    before_g = set(getattr(g, "_cache", {}))
    for s in ("ipopt", "pyomo", "polya-ipopt", "slsqp"):
        solve(f, s, seed=0, options={"maxiter": 3} if s == "slsqp" else None)
    solve(g, "polya", seed=0)
    # the formulation's own memo of its variable specs may appear; nothing a solver compiled
    assert set(getattr(f, "_cache", {})) - before_f <= {"specs", "lifted"}
    assert set(getattr(g, "_cache", {})) - before_g <= {"specs", "lifted"}
    kinds = {k[1] for k in cache.entries(f)}
    assert {"casadi-ipopt", "pyomo-nl", "polya-lp", "slsqp-functions"} <= kinds
    assert {k[1] for k in cache.entries(g)} == {"polya-stacked"}
