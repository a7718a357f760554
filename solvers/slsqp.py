"""The ``slsqp`` backend: ``scipy.optimize.minimize(method="SLSQP")`` on the model's CasADi graph.

This is the baseline a user might try first: the *same* model as the ``ipopt`` backend (same
variables, bounds, constraint families and objective, built by :meth:`Formulation.build` into CasADi
``MX`` exactly as :func:`crident.solvers.ipopt.compile_casadi` does), handed to SciPy's SLSQP with exact
first derivatives.  Four CasADi functions are built once per formulation and kept in the solver-side
cache (:mod:`crident.solvers.cache`, keyed on the formulation's fingerprint): ``f`` with ``grad f``
(one reverse sweep), ``g`` and ``jac g``.

Constraints map to SciPy's convention: an inequality family ``lhs <= ub`` becomes ``ub - lhs >= 0``,
an equality family ``lhs == value`` becomes ``lhs - value = 0``; variable bounds go to ``bounds``
(infinite bounds are free).  SLSQP is a dense method: its least-squares subproblem stores
``(m + n) x n`` matrices, so it is practical only for models of up to a few thousand variables and
constraints (see ``benchmarks/bench_solvers.py``).

Options
-------
maxiter : int
    Major iteration limit (default 500).
ftol : float
    SLSQP's precision goal on the objective (default ``1e-9``).
max_seconds : float or None
    Wall-time limit of one solve (default ``None``: none), checked after every major iteration
    (SciPy's callback); a solve stopped by it returns status ``"max_iter"``.
memory_budget : float, optional
    Bytes (> 0) allowed for building the CasADi model (default ``$CRIDENT_MEMORY_BUDGET`` or 2 GiB;
    :func:`~crident.formulations.core.check_build_memory` refuses a larger estimate before building).

Any other name, and a value of the wrong type, is an :class:`~crident.errors.InputError`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations.algebra import CasadiOps, Context, VariableVector
from crident.formulations.core import Formulation
from crident.solvers.base import RawSolution
from crident.solvers.ipopt import FlatVector, SmoothBackend, check_budget_option, check_memory

from crident.errors import InputError, require_int

DEFAULT_OPTIONS: dict[str, Any] = {"maxiter": 500, "ftol": 1e-9, "max_seconds": None}

# scipy.optimize SLSQP exit modes (``OptimizeResult.status``) -> normalised statuses
SLSQP_STATUS = {
    0: "optimal",  # Optimization terminated successfully
    4: "infeasible",  # Inequality constraints incompatible
    9: "max_iter",  # Iteration limit reached
}


def slsqp_status(mode: int, success: bool) -> str:
    """Normalised status of an SLSQP exit mode (see :data:`crident.solvers.base.STATUSES`).

    ``0`` -> optimal, ``9`` (iteration limit) -> max_iter, ``4`` (inequality constraints
    incompatible) -> infeasible, anything else (``8``: positive directional derivative for
    linesearch, singular or rank-deficient subproblems, NaN evaluations...) -> failed.
    """
    if int(mode) in SLSQP_STATUS:
        return SLSQP_STATUS[int(mode)]
    return "failed"


OPTION_NAMES = (*DEFAULT_OPTIONS, "memory_budget")
"""Every option the ``slsqp`` backend takes."""


def check_options(options: dict[str, Any]) -> dict[str, Any]:
    """Validated SLSQP options merged with :data:`DEFAULT_OPTIONS` (``memory_budget`` kept only when
    given).

    Raises
    ------
    InputError
        For an unknown name (the message lists :data:`OPTION_NAMES`) or a value out of its rule.
    """
    if not isinstance(options, dict):
        raise InputError(f"slsqp options must be a dict, got {type(options).__name__}")
    unknown = sorted(map(repr, set(options) - set(OPTION_NAMES)))
    if unknown:
        raise InputError(f"unknown slsqp option(s) [{', '.join(unknown)}]; the slsqp backend takes "
                         f"{sorted(OPTION_NAMES)}")
    opts = {**DEFAULT_OPTIONS, **options}
    mi = opts["maxiter"]
    require_int("slsqp option maxiter", mi, 1)
    ft = opts["ftol"]
    numeric = not isinstance(ft, (bool, np.bool_)) and isinstance(ft, (int, float, np.integer, np.floating))
    if not numeric or not (np.isfinite(ft) and ft > 0):
        raise InputError(f"slsqp option ftol must be a finite number > 0, got {ft!r}")
    ms = opts["max_seconds"]
    if ms is not None and (isinstance(ms, (bool, np.bool_))
                           or not isinstance(ms, (int, float, np.integer, np.floating)) or not ms > 0):
        raise InputError(f"slsqp option max_seconds must be None or a number > 0, got {ms!r}")
    out = {"maxiter": int(mi), "ftol": float(ft), "max_seconds": None if ms is None else float(ms)}
    if "memory_budget" in options:
        out["memory_budget"] = check_budget_option(options["memory_budget"])
    return out


@dataclass
class CompiledFunctions(FlatVector):
    """CasADi functions of a formulation and the map between the flat vector and named variables."""

    fg: Any  # x -> (f, grad f)
    g_eq: Any  # x -> equality residuals lhs - value
    jac_eq: Any
    g_in: Any  # x -> ub - lhs (>= 0)
    jac_in: Any
    n_eq: int
    n_in: int
    vector: VariableVector
    ctx: Context
    build_seconds: float


def compile_functions(formulation: Formulation, budget: Any = None) -> CompiledFunctions:
    """Build the formulation into CasADi ``MX`` (as :func:`~crident.solvers.ipopt.compile_casadi`)
    and create the objective/constraint functions with their exact derivatives (cached)."""
    return compiled_functions(formulation, budget)[0]


def compiled_functions(formulation: Formulation, budget: Any = None) -> tuple[CompiledFunctions, float]:
    """The cached :class:`CompiledFunctions` of ``formulation`` and the seconds spent building them in
    this call (0.0 on a cache hit of :mod:`crident.solvers.cache`).

    Before building, :func:`~crident.formulations.core.check_build_memory` refuses a model whose
    estimated CasADi build exceeds ``budget`` bytes (default ``$CRIDENT_MEMORY_BUDGET`` or 2 GiB).
    """
    from crident.solvers.cache import compiled

    return compiled(formulation, "slsqp-functions", None, lambda: _build_functions(formulation, budget))


def _build_functions(formulation: Formulation, budget: Any = None) -> CompiledFunctions:
    import casadi as ca

    check_memory(formulation, "casadi", budget)
    t0 = time.perf_counter()
    ctx = formulation.build(CasadiOps("MX"))
    vec = VariableVector.of(ctx)
    x = ca.vertcat(*vec.exprs)
    f = ctx.objective
    eq, ineq = [], []
    for c in ctx.constraints:
        b = np.asarray(c.bound, dtype=float).reshape(-1)
        if c.kind == "eq":
            eq.append(c.lhs - ca.DM(b))
        else:
            keep = np.flatnonzero(np.isfinite(b))  # lhs <= +inf is no constraint
            if keep.size == 0:
                continue
            lhs = c.lhs if keep.size == b.size else c.lhs[keep.tolist()]
            ineq.append(ca.DM(b[keep]) - lhs)
    g_eq = ca.vertcat(*eq) if eq else ca.MX(0, 1)
    g_in = ca.vertcat(*ineq) if ineq else ca.MX(0, 1)
    comp = CompiledFunctions(
        fg=ca.Function("crident_f", [x], [f, ca.gradient(f, x)]),
        g_eq=ca.Function("crident_geq", [x], [g_eq]),
        jac_eq=ca.Function("crident_jeq", [x], [ca.jacobian(g_eq, x)]),
        g_in=ca.Function("crident_gin", [x], [g_in]),
        jac_in=ca.Function("crident_jin", [x], [ca.jacobian(g_in, x)]),
        n_eq=int(g_eq.numel()),
        n_in=int(g_in.numel()),
        vector=vec,
        ctx=ctx,
        build_seconds=time.perf_counter() - t0,
    )
    return comp


class SlsqpBackend(SmoothBackend):
    """SciPy SLSQP with exact first derivatives from the CasADi graph (a baseline).

    Options: ``maxiter`` (default 500), ``ftol`` (default ``1e-9``), ``max_seconds`` (default
    ``None``) and ``memory_budget``; any other key is an :class:`~crident.errors.InputError`.
    """

    name = "slsqp"
    accepts_text = "any smooth formulation (every block of crident.formulations; dense, so small models)"

    def check_options(self, options: dict[str, Any]) -> None:
        check_options(options)

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        import scipy.optimize

        opts = check_options(dict(options))
        comp, csecs = compiled_functions(formulation, opts.get("memory_budget"))
        memo: dict[str, Any] = {"x": None}

        def fg(x: np.ndarray) -> tuple[float, np.ndarray]:
            if memo["x"] is None or not np.array_equal(memo["x"], x):
                f, g = comp.fg(x)
                memo["x"] = np.array(x, copy=True)
                memo["f"] = float(f)
                memo["g"] = np.asarray(g, dtype=float).reshape(-1)
            return memo["f"], memo["g"]

        def dense(J: Any) -> np.ndarray:
            return np.asarray(J.full() if hasattr(J, "full") else J, dtype=float)

        cons = []
        if comp.n_eq:
            cons.append({"type": "eq", "fun": lambda x: np.asarray(comp.g_eq(x)).reshape(-1),
                         "jac": lambda x: dense(comp.jac_eq(x))})
        if comp.n_in:
            cons.append({"type": "ineq", "fun": lambda x: np.asarray(comp.g_in(x)).reshape(-1),
                         "jac": lambda x: dense(comp.jac_in(x))})
        bounds = scipy.optimize.Bounds(comp.lbx, comp.ubx)
        xstart = np.clip(comp.pack(x0), comp.lbx, comp.ubx)
        limit = opts["max_seconds"]
        timed_out = {"iter": 0, "stop": False}

        def callback(intermediate_result: Any) -> None:
            timed_out["iter"] += 1
            if limit is not None and time.perf_counter() - t0 > limit:
                timed_out["stop"] = True
                raise StopIteration

        t0 = time.perf_counter()
        res = scipy.optimize.minimize(lambda x: fg(x)[0], xstart, jac=lambda x: fg(x)[1], method="SLSQP",
                                      bounds=bounds, constraints=cons, callback=callback,
                                      options={"maxiter": opts["maxiter"], "ftol": opts["ftol"]})
        secs = time.perf_counter() - t0
        mode = int(res.status)
        if timed_out["stop"]:
            status, message = "max_iter", f"time limit of {limit:g} s reached"
        else:
            status, message = slsqp_status(mode, bool(res.success)), f"{res.message} (mode {mode})"
        return RawSolution(
            values=comp.unpack(res.x),
            status=status,
            iterations=int(getattr(res, "nit", timed_out["iter"]) or timed_out["iter"]),
            seconds=secs,
            message=message,
            compile_seconds=csecs,
            stats={"build_seconds": comp.build_seconds, "mode": mode, "nfev": int(getattr(res, "nfev", 0)),
                   "njev": int(getattr(res, "njev", 0))},
        )
