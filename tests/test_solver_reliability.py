"""Reliability of the solver layer (issues #7 and #8): arguments and backend options refused with an
InputError naming them, ``Result.ok`` and :class:`SolveWarning`, the build memory check, exports
recomputed from the independent variables, the conic reduction in the solver cache, the shared flat
vector map and CasADi's OpenBLAS thread count."""

from __future__ import annotations

import ctypes
import json
import textwrap
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest
from crident.formulations import CrestFactor, Formulation, Multisine
from crident.formulations.spec import formulation_from_spec
from crident.plants import LinearPlant
from crident.solvers import SolveWarning, backend, cache, solve
from crident.solvers.base import RawSolution, make_result
from crident.solvers.conic import conic_reduction
from crident.solvers.ipopt import (
    CompiledNLP,
    FlatVector,
    casadi_openblas,
    compile_casadi,
    ipopt_option_kind,
    ipopt_status,
    limit_casadi_blas_threads,
)
from crident.solvers.slsqp import CompiledFunctions, compile_functions

from crident.cli import main
from crident.errors import InputError
from crident.signals.layouts import zippered


def cfu(Ns: int = 32, ns: int = 5) -> Formulation:
    return Formulation(Multisine(zippered(1, Ns, 1.0, ns)), objective=CrestFactor(("u",)))


@pytest.fixture(scope="module")
def small() -> Formulation:
    return cfu()


# ------------------------------------------------------------------------------ solve() arguments
@pytest.mark.parametrize("kw, match", [
    ({"tol": float("nan")}, "tol must be finite"),
    ({"tol": -1.0}, "tol must be >= 0"),
    ({"tol": float("inf")}, "tol must be finite"),
    ({"tol": "1e-6"}, "tol must be a finite number >= 0"),
    ({"tol": True}, "tol must be a finite number"),
    ({"starts": 0}, "starts must be an integer >= 1"),
    ({"starts": 2.0}, "starts must be an integer >= 1"),
    ({"starts": True}, "starts must be an integer >= 1"),
    ({"seed": -1}, "seed must be an integer >= 0"),
    ({"seed": 1.5}, "seed must be an integer >= 0"),
    ({"seed": "0"}, "seed must be an integer >= 0"),
    ({"workers": 0}, "workers must be an integer >= 1"),
    ({"keep": -1}, "keep must be an integer >= 0"),
    ({"options": [("ipopt.max_iter", 5)]}, "options must be a dict"),
    ({"options": {1: 5}}, r"options keys must be strings.*\[1\]"),
    ({"x0": "phases"}, "x0 must be a dict"),
    ({"solver": 3}, "solver must be a string"),
])
def test_solve_refuses_bad_arguments_naming_them(small: Formulation, kw: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        solve(small, **{"solver": "ipopt", **kw})


def test_seed_none_and_numpy_integers_are_accepted(small: Formulation) -> None:
    a = solve(small, "ipopt", seed=np.int64(4), starts=np.int32(1), tol=np.float64(1e-6))
    b = solve(small, "ipopt", seed=4)
    np.testing.assert_array_equal(a.values["u.phase"], b.values["u.phase"])
    assert solve(small, "ipopt", seed=None).ok


# ------------------------------------------------------------------------------ backend options
@pytest.mark.parametrize("opts, match", [
    ({"ipopt.foo": 1}, r"options\['ipopt.foo'\]: Ipopt has no option 'foo'"),
    ({"ipopt": {"foo": 1}}, r"options\['ipopt.foo'\]: Ipopt has no option 'foo'"),
    ({"foo": 1}, r"options\['foo'\]: not an option of CasADi's nlpsol"),
    ({"ipopt.max_iter": 1.5}, r"options\['ipopt.max_iter'\] must be an integer, got float 1.5"),
    ({"ipopt.max_iter": "10"}, r"options\['ipopt.max_iter'\] must be an integer"),
    ({"ipopt.tol": "1e-8"}, r"options\['ipopt.tol'\] must be a real number"),
    ({"ipopt.tol": float("nan")}, r"options\['ipopt.tol'\] must be a real number \(not NaN\)"),
    ({"ipopt.mu_strategy": 1}, r"options\['ipopt.mu_strategy'\] must be a string"),
    ({"ipopt.mu_strategy": "bogus"}, r"options\['ipopt.mu_strategy'\] = 'bogus' refused.*adaptive"),
    ({"ipopt.max_iter": -1}, r"options\['ipopt.max_iter'\] = -1 refused.*max_iter"),
    ({"print_time": "no"}, r"options\['print_time'\] must be True or False"),
    ({"expand": 3}, r"options\['expand'\] must be True or False"),
    ({"memory_budget": 0}, r"options\['memory_budget'\] must be a number of bytes > 0"),
])
@pytest.mark.parametrize("solver", ["ipopt", "pyomo"])
def test_ipopt_options_are_checked_before_any_build(small: Formulation, solver: str, opts: dict, match: str) -> None:
    f = cfu()
    with pytest.raises(InputError, match=match):
        solve(f, solver, options=opts)
    assert cache.entries(f) == {}  # refused before anything was compiled


def test_ipopt_option_types_are_read_from_ipopt() -> None:
    assert ipopt_option_kind("max_iter") == "integer"
    assert ipopt_option_kind("tol") == "real"
    assert ipopt_option_kind("mu_strategy") == "string"
    assert ipopt_option_kind("no_such_option") is None


def test_nlpsol_construction_errors_name_the_option(small: Formulation) -> None:
    """compile_casadi does not pre-check: CasADi's RuntimeError at nlpsol is re-raised naming the option."""
    with pytest.raises(InputError, match=r"options\['ipopt.mu_strategy'\] = 'sideways' refused.*monotone"):
        compile_casadi(small, {"ipopt.mu_strategy": "sideways"})


def test_nested_ipopt_dict_overrides_the_defaults(small: Formulation) -> None:
    """A TOML dotted key ``ipopt.max_iter = 0`` reads as {"ipopt": {"max_iter": 0}}; CasADi would let
    the flat default "ipopt.max_iter" (3000) win, so the dict is flattened first."""
    with pytest.warns(SolveWarning):
        r = solve(small, "ipopt", options={"ipopt": {"max_iter": 0}})
    assert r.iterations == 0 and r.status == "max_iter"


@pytest.mark.parametrize("solver, opts, match", [
    ("polya", {"maxiter": 5}, r"unknown polya option\(s\) \['maxiter'\].*'p_max'.*'max_iter'"),
    ("slsqp", {"max_iter": 5}, r"unknown slsqp option\(s\) \['max_iter'\].*'maxiter'"),
    ("slsqp", {"maxiter": 2.5}, "slsqp option maxiter must be an integer >= 1"),
    ("clarabel", {"maxiter": 5}, r"unknown Clarabel settings \['maxiter'\]"),
    ("polya-ipopt", {"ipopt.foo": 1}, r"options\['ipopt.foo'\]: Ipopt has no option"),
])
def test_other_backends_refuse_unknown_options(solver: str, opts: dict, match: str) -> None:
    f = _convex_model() if solver == "clarabel" else cfu()
    with pytest.raises(InputError, match=match):
        solve(f, solver, options=opts)


def _convex_model() -> Formulation:
    spec = {"signal": {"layout": "zippered", "channels": 1, "Ns": 32, "T": 1.0, "ns": 4, "na": 2, "hf": 0.1,
                       "snow": [0.5, 2.0], "free": "snow"},
            "objective": {"kind": "peak", "signals": ["u"]}}
    return formulation_from_spec(spec)[0]


# ------------------------------------------------------------------------------ Result.ok, SolveWarning
def test_an_unconverged_solve_is_not_ok_and_warns(small: Formulation) -> None:
    """Ipopt with max_iter = 0 returns the start unchanged: the start verifies (feasible), but the
    solve did not converge, so ok is False and solve() warns naming the status and the residual."""
    from crident.solvers.strategies import start_points

    x0 = start_points(small, 1, 7)[0]
    with pytest.warns(SolveWarning, match=r"status 'max_iter' \(Maximum_Iterations_Exceeded\).*largest residual"):
        r = solve(small, "ipopt", seed=7, options={"ipopt.max_iter": 0})
    np.testing.assert_array_equal(r.values["u.phase"], x0["u.phase"])  # the unchanged start
    assert r.feasible and not r.ok and r.to_dict()["ok"] is False
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a converged solve does not warn
        good = solve(small, "ipopt", seed=7)
    assert good.ok and good.to_dict()["ok"] is True


def test_failed_statuses_returning_the_start_are_not_ok(small: Formulation) -> None:
    """Restoration_Failed / Invalid_Number_Detected come back with the start: never ok, even feasible."""
    from crident.solvers.strategies import start_points

    start = start_points(small, 1, 0)[0]
    for rs in ("Restoration_Failed", "Invalid_Number_Detected"):
        status = ipopt_status(rs, False)
        assert status == "failed"
        raw = RawSolution(values=start, status=status, iterations=3, seconds=0.0, message=rs)
        r = make_result(small, "ipopt", raw, small.evaluate(start), 1e-6, starts=[], seconds=0.0)
        assert r.feasible and not r.ok


def test_an_infeasible_result_is_not_ok_even_when_the_status_is_optimal(small: Formulation) -> None:
    from crident.solvers.strategies import start_points

    bad = dict(start_points(small, 1, 0)[0])
    bad["objective.t"] = np.asarray(bad["objective.t"]) - 0.5  # the epigraph bound broken by 0.5
    raw = RawSolution(values=bad, status="optimal", iterations=1, seconds=0.0, message="Solve_Succeeded")
    r = make_result(small, "ipopt", raw, small.evaluate(bad), 1e-6, starts=[], seconds=0.0)
    assert not r.feasible and not r.ok and r.max_residual > 0.1


# ------------------------------------------------------------------------------ memory
def test_a_huge_model_is_refused_at_once_without_allocating() -> None:
    """min CF(u) of 3000 lines at N = 65536 through ipopt: ~19 GiB of CasADi synthesis matrices."""
    f = Formulation(Multisine(zippered(1, 65536, 1.0, 3000)), objective=CrestFactor(("u",)))
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"casadi realisation needs an estimated 1\d\.\d+ GiB.*solver='polya'"
                                         r".*memory_budget"):
        solve(f, "ipopt")
    secs = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert secs < 1.0, secs
    assert peak < 64e6, peak  # one dense 65536 x 6000 matrix alone would be 3.1 GB
    assert cache.entries(f) == {}


@pytest.mark.parametrize("solver, realisation", [("ipopt", "casadi"), ("pyomo", "pyomo"), ("slsqp", "casadi")])
def test_memory_budget_option_and_environment(small: Formulation, solver: str, realisation: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    f = cfu()
    est = f.estimate_bytes(realisation)
    with pytest.raises(InputError, match=f"{realisation} realisation needs an estimated .*{est} bytes"):
        solve(f, solver, options={"memory_budget": est - 1})
    monkeypatch.setenv("CRIDENT_MEMORY_BUDGET", str(est - 1))
    with pytest.raises(InputError, match="more than the memory budget"):
        solve(f, solver)
    r = solve(f, solver, options={"memory_budget": est})  # exactly the estimate: allowed
    assert r.feasible


# ------------------------------------------------------------------------------ exports recomputed
ELEMENTS = [[[[2.0, 15.0, 1.0], [0.5, 3.0, 0.0]]]]  # one input, one output: two first-order terms
INFEASIBLE = textwrap.dedent("""
    [plant]
    elements = [[[[2.0, 15.0, 1.0], [0.5, 3.0, 0.0]]]]

    [signal]
    layout = "zippered"
    channels = 1
    Ns = 40
    T = 2.0
    ns = 8
    na = 3
    free = "phases"

    [objective]
    kind = "crest-factor"
    signals = ["u", "y"]

    [[limits]]
    kind = "amplitude"
    signal = "y"
    max_abs = 1.8

    [solver]
    name = "ipopt"
    seed = 2
    options = { "ipopt.max_iter" = 4 }
    """)


def _check_exported(u: np.ndarray, y: np.ndarray) -> None:
    np.testing.assert_allclose(y, LinearPlant(ELEMENTS).periodic_steady_state(u, 2.0), rtol=0, atol=1e-9)


def test_infeasible_design_exports_the_plant_response_through_solve() -> None:
    import tomllib

    f, kw = formulation_from_spec(tomllib.loads(INFEASIBLE))
    assert f.lift and f.lifted()
    with pytest.warns(SolveWarning, match="INFEASIBLE"):
        r = solve(f, **kw)
    assert not r.feasible and not r.ok
    _check_exported(r.signals["u"], r.signals["y"])
    # the solver's own iterate broke the lifted definitions; the exported point does not
    defn = [k for k in r.solver_residuals if k.endswith("_definition")]
    assert defn and max(r.solver_residuals[k] for k in defn) > 1e-6
    assert max(r.residuals[k] for k in defn) < 1e-9
    assert r.solver_max_residual >= max(r.solver_residuals[k] for k in defn)
    # the metrics are those of the exported signals
    y = r.signals["y"]
    assert r.metrics["y1"]["max"] == pytest.approx(float(y[:, 0].max()), rel=1e-12)
    assert r.metrics["y1"]["CF"] == pytest.approx(float(np.max(np.abs(y)) / np.sqrt(np.mean(y * y))), rel=1e-12)


def test_infeasible_design_exports_the_plant_response_through_the_cli(tmp_path: Path) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(INFEASIBLE)
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("error", SolveWarning)  # the CLI says it in one line, not as a Python warning
        code = main(["design", str(spec), "--out", str(out)])
    assert code == 1
    data = np.loadtxt(out / "signals.csv", delimiter=",", skiprows=1, ndmin=2)
    _check_exported(data[:, 2:3], data[:, 3:4])
    info = json.loads((out / "design.json").read_text())
    assert info["ok"] is False and info["feasible"] is False
    assert set(info["solver_residuals"]) == set(info["residuals"])
    defn = [k for k in info["solver_residuals"] if k.endswith("_definition")]
    assert max(info["solver_residuals"][k] for k in defn) > 1e-6 and max(info["residuals"][k] for k in defn) < 1e-9


# ------------------------------------------------------------------------------ cache, shared flat vector
def test_conic_reduction_lives_in_the_solver_cache() -> None:
    f = _convex_model()
    data = conic_reduction(f)
    assert any(k[1] == "conic-reduction" for k in cache.entries(f))
    assert conic_reduction(f) is data
    assert not hasattr(f, "_cache")
    cache.clear(f)
    assert conic_reduction(f) is not data  # rebuilt once the cache is cleared


def test_compiled_problems_share_the_flat_vector_map(small: Formulation) -> None:
    a, b = compile_casadi(small), compile_functions(small)
    assert isinstance(a, CompiledNLP) and isinstance(b, CompiledFunctions)
    assert isinstance(a, FlatVector) and isinstance(b, FlatVector)
    assert type(a).pack is type(b).pack is FlatVector.pack  # one implementation
    np.testing.assert_array_equal(a.lbx, b.lbx)
    np.testing.assert_array_equal(a.ubx, b.ubx)
    x = np.arange(a.lbx.size, dtype=float)
    va = a.unpack(x)
    np.testing.assert_array_equal(b.pack(va), x)


# ------------------------------------------------------------------------------ OpenBLAS threads
def _casadi_blas() -> ctypes.CDLL:
    path = casadi_openblas()
    if path is None:
        pytest.skip("this CasADi has no bundled OpenBLAS")
    lib = ctypes.CDLL(path)
    lib.openblas_get_num_threads.restype = ctypes.c_int
    return lib


def test_casadi_openblas_is_limited_to_one_thread_and_numpy_is_unchanged(
        small: Formulation, monkeypatch: pytest.MonkeyPatch) -> None:
    lib = _casadi_blas()
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(300, 300)), rng.normal(size=(300, 20))
    before = (A @ B, np.linalg.solve(A, B), np.linalg.eigvalsh(A + A.T))
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    lib.openblas_set_num_threads(2)
    rep = limit_casadi_blas_threads(force=True)
    assert rep["reason"] == "set" and rep["threads"] == 1 and rep["previous"] == 2
    assert lib.openblas_get_num_threads() == 1  # read back independently
    assert solve(small, "ipopt", seed=1).ok
    assert limit_casadi_blas_threads() == rep  # done once per process: the report is kept
    after = (A @ B, np.linalg.solve(A, B), np.linalg.eigvalsh(A + A.T))
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)


def test_openblas_num_threads_in_the_environment_is_respected(monkeypatch: pytest.MonkeyPatch) -> None:
    lib = _casadi_blas()
    lib.openblas_set_num_threads(2)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    rep = limit_casadi_blas_threads(force=True)
    assert rep["threads"] is None and "OPENBLAS_NUM_THREADS" in rep["reason"]
    assert lib.openblas_get_num_threads() == 2  # untouched
    monkeypatch.delenv("OPENBLAS_NUM_THREADS")
    assert limit_casadi_blas_threads(force=True)["threads"] == 1
    assert backend("ipopt").name == "ipopt"
