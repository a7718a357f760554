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
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations.algebra import CasadiOps, Context, VariableVector
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.ipopt import smooth_reason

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


def check_options(options: dict[str, Any]) -> dict[str, Any]:
    """Validated SLSQP options merged with :data:`DEFAULT_OPTIONS` (a clear ``ValueError`` otherwise)."""
    unknown = sorted(set(options) - set(DEFAULT_OPTIONS))
    if unknown:
        raise ValueError(f"unknown slsqp option(s) {unknown}; the slsqp backend takes "
                         f"{sorted(DEFAULT_OPTIONS)}")
    opts = {**DEFAULT_OPTIONS, **options}
    mi = opts["maxiter"]
    if isinstance(mi, bool) or not isinstance(mi, (int, np.integer)) or mi < 1:
        raise ValueError(f"slsqp option maxiter must be an integer >= 1, got {mi!r}")
    ft = opts["ftol"]
    numeric = not isinstance(ft, bool) and isinstance(ft, (int, float, np.floating))
    if not numeric or not (np.isfinite(ft) and ft > 0):
        raise ValueError(f"slsqp option ftol must be a finite number > 0, got {ft!r}")
    ms = opts["max_seconds"]
    if ms is not None and (isinstance(ms, bool) or not isinstance(ms, (int, float, np.integer, np.floating))
                           or not ms > 0):
        raise ValueError(f"slsqp option max_seconds must be None or a number > 0, got {ms!r}")
    return {"maxiter": int(mi), "ftol": float(ft), "max_seconds": None if ms is None else float(ms)}


@dataclass
class CompiledFunctions:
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

    @property
    def lbx(self) -> np.ndarray:
        return self.vector.lbx

    @property
    def ubx(self) -> np.ndarray:
        return self.vector.ubx

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        return self.vector.pack(values)

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        return self.vector.unpack(x)


def compile_functions(formulation: Formulation) -> CompiledFunctions:
    """Build the formulation into CasADi ``MX`` (as :func:`~crident.solvers.ipopt.compile_casadi`)
    and create the objective/constraint functions with their exact derivatives (cached)."""
    return compiled_functions(formulation)[0]


def compiled_functions(formulation: Formulation) -> tuple[CompiledFunctions, float]:
    """The cached :class:`CompiledFunctions` of ``formulation`` and the seconds spent building them in
    this call (0.0 on a cache hit of :mod:`crident.solvers.cache`)."""
    from crident.solvers.cache import compiled

    return compiled(formulation, "slsqp-functions", None, lambda: _build_functions(formulation))


def _build_functions(formulation: Formulation) -> CompiledFunctions:
    import casadi as ca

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


class SlsqpBackend(Backend):
    """SciPy SLSQP with exact first derivatives from the CasADi graph (a baseline).

    Options: ``maxiter`` (default 500), ``ftol`` (default ``1e-9``) and ``max_seconds`` (default
    ``None``); any other key is a ``ValueError``.
    """

    name = "slsqp"
    accepts_text = "any smooth formulation (every block of crident.formulations; dense, so small models)"

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        return smooth_reason(formulation)

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        import scipy.optimize

        opts = check_options(dict(options))
        comp, csecs = compiled_functions(formulation)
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
