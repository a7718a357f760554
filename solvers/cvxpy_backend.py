"""The ``cvxpy`` backend: the conic reduction of a convex formulation as a cvxpy problem.

It consumes the same :class:`~crident.solvers.conic.ConicData` as the ``clarabel`` backend and builds,
from the sparse data and without any model-specific code,

``min q'x + x'Px/2 + offset`` over ``x = cp.Variable(n)`` with the zero-cone rows as ``A_z x == b_z``,
the nonnegative rows as ``A_n x <= b_n``, every second-order cone as ``cp.SOC(s[0], s[1:])`` of
``s = b - A x`` on its rows, and every PSD cone through a symmetric ``d x d`` variable ``S >> 0`` tied
to its rows by ``svec(S) == b - A x`` (``svec`` the reduction's scaled upper triangle).

The solver is the option ``solver`` (default ``"CLARABEL"`` when cvxpy has it, else ``"SCS"``), with tight
default tolerances (:data:`DEFAULT_SOLVER_OPTIONS`); every other option goes to ``Problem.solve`` (for
CLARABEL, its names and types are checked as the ``clarabel`` backend checks them).
"""

from __future__ import annotations

import importlib.util
import time
from typing import Any

import numpy as np
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.conic import ConicData, conic_reduction, convex_accepts, svec_matrix

from crident import interrupt
from crident.errors import InputError, require_bool

if importlib.util.find_spec("cvxpy") is None:  # the registry then leaves the backend out
    raise ModuleNotFoundError("the cvxpy backend needs the cvxpy package")

DEFAULT_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 500},
    "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200_000},
    "OSQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 200_000, "polishing": True},
}
"""Tight tolerances per cvxpy solver, applied before the user's options."""

CVXPY_STATUS = {
    "optimal": "optimal",
    "optimal_inaccurate": "acceptable",
    "infeasible": "infeasible",
    "infeasible_inaccurate": "infeasible",
    "unbounded": "failed",
    "unbounded_inaccurate": "failed",
    "user_limit": "max_iter",
}
"""cvxpy's problem status to the normalised status (anything else is ``"failed"``)."""


def default_solver() -> str:
    """``"CLARABEL"`` when cvxpy has it installed, else ``"SCS"``."""
    import cvxpy as cp

    return "CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS"


def cvxpy_problem(data: ConicData) -> tuple[Any, Any]:
    """``(problem, x)``: the cvxpy problem of the conic data and its variable ``x`` (shape ``(n,)``)."""
    import cvxpy as cp

    x = cp.Variable(data.n, name="x")
    obj = data.q @ x + data.offset
    if data.P.nnz:
        obj = obj + 0.5 * cp.quad_form(x, data.P, assume_PSD=True)
    A = data.A.tocsr()
    kinds = np.repeat(np.array([c.kind for c in data.cones], dtype=object), [c.rows for c in data.cones]) \
        if data.cones else np.zeros(0, dtype=object)
    cons: list[Any] = []
    for kind, op in (("zero", "=="), ("nonnegative", "<=")):
        idx = np.flatnonzero(kinds == kind)
        if idx.size:
            lhs, rhs = A[idx] @ x, data.b[idx]
            cons.append(lhs == rhs if op == "==" else lhs <= rhs)
    for cone, sl in data.cone_slices():  # one cvxpy constraint per cone
        if cone.kind == "soc":
            s = data.b[sl] - A[sl] @ x
            cons.append(s[0] >= 0 if cone.dim == 1 else cp.SOC(s[0], s[1:]))
        elif cone.kind == "psd":
            d = cone.dim
            Smat = cp.Variable((d, d), symmetric=True, name=f"psd_{cone.name}")
            cons += [Smat >> 0, svec_matrix(d) @ cp.vec(Smat, order="F") == data.b[sl] - A[sl] @ x]
    if not cons:  # SCS refuses a problem with no rows (a quad_form objective alone gives none)
        cons.append(cp.Constant(0.0) <= 1.0)
    return cp.Problem(cp.Minimize(obj), cons), x


def _raw_status(raw: Any) -> str:
    """The solver's own status text in cvxpy's raw solver output (Clarabel's solution, SCS's dict, OSQP's
    results), ``""`` when there is none."""
    if isinstance(raw, dict):
        info = raw.get("info")
        return str(info.get("status", "")) if isinstance(info, dict) else str(raw.get("status", ""))
    info = getattr(raw, "info", None)
    if info is not None and hasattr(info, "status"):
        return str(info.status)
    return str(getattr(raw, "status", ""))


def _solve_interruptibly(prob: Any, solver: str, verbose: bool, settings: dict[str, Any]) -> None:
    """``prob.solve(solver=solver, verbose=verbose, **settings)``, in its three steps (problem data, solver
    call, unpacking), so that an interrupt stops the solve and is never unpacked as a result: CLARABEL is
    called here with a termination callback polling :func:`crident.interrupt.stop_requested` (cvxpy sets
    none: the solve would block to its end); SCS and OSQP stop on SIGINT by their own listener and report
    it only in their raw status, which :func:`crident.interrupt.after_solve` reads."""
    data, chain, inverse = prob.get_problem_data(solver, verbose=verbose, solver_opts=dict(settings))
    if solver == "CLARABEL":
        import clarabel
        import scipy.sparse as sp
        from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import dims_to_solver_cones
        from cvxpy.reductions.solvers.conic_solvers.conic_solver import ConicSolver

        q = data["c"]
        P = data["P"] if "P" in data else sp.csc_array((q.size, q.size))
        cones = dims_to_solver_cones(data[ConicSolver.DIMS])
        with interrupt.deferred("cvxpy CLARABEL solve"):
            s = clarabel.DefaultSolver(sp.triu(P).tocsc(), q, data["A"], data["b"], cones,
                                       chain.solver.parse_solver_opts(verbose, settings))
            s.set_termination_callback(interrupt.stop_requested)
            raw = s.solve()
    else:
        raw = chain.solver.solve_via_data(data, False, verbose, settings)
    interrupt.after_solve(_raw_status(raw), f"cvxpy {solver} solve")
    prob.unpack_results(raw, chain, inverse)


class CvxpyBackend(Backend):
    """cvxpy on the conic reduction of a convex formulation.

    Options: ``solver`` (a cvxpy solver name, default :func:`default_solver`), ``verbose`` (bool), and
    solver settings passed to ``Problem.solve`` after :data:`DEFAULT_SOLVER_OPTIONS`.
    """

    name = "cvxpy"
    accepts_text = ("convex formulations (structure term 'convex', checked on the graph): affine constraints, "
                    "second-order and PSD cones, a linear or convex quadratic objective")

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        return convex_accepts(formulation)

    def _options(self, options: dict[str, Any]) -> tuple[str, bool, dict[str, Any]]:
        import cvxpy as cp

        opts = dict(options)
        solver = opts.pop("solver", None)
        solver = default_solver() if solver is None else solver
        if not isinstance(solver, str) or solver.upper() not in cp.installed_solvers():
            raise InputError(f"cvxpy option 'solver' must name an installed cvxpy solver {cp.installed_solvers()}, "
                             f"got {solver!r}")
        solver = solver.upper()
        verbose = opts.pop("verbose", False)
        verbose = require_bool("cvxpy option 'verbose'", verbose)
        settings = {**DEFAULT_SOLVER_OPTIONS.get(solver, {}), **opts}
        if solver == "CLARABEL":
            from crident.solvers.clarabel_backend import clarabel_settings

            clarabel_settings(settings)  # names and types, as the clarabel backend checks them
        return solver, verbose, settings

    def compile_parametric(self, problem: Any, options: dict[str, Any]) -> Any:
        """One DPP problem with parameters for ``q`` and ``b`` (:class:`crident.solvers.parametric.CvxpyParametric`)."""
        from crident.solvers.parametric import CvxpyParametric

        solver, verbose, settings = self._options(options)
        return CvxpyParametric(problem, options, solver, verbose, settings)

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        import cvxpy as cp

        solver, verbose, settings = self._options(options)
        data = conic_reduction(formulation)
        t0 = time.perf_counter()
        prob, x = cvxpy_problem(data)
        try:
            _solve_interruptibly(prob, solver, verbose, settings)
            st = str(prob.status)
            detail = ""
        except cp.error.SolverError as exc:
            text = str(exc)
            if "cannot solve this problem" in text:
                raise InputError(f"cvxpy option 'solver': {solver} cannot take this problem's cones "
                                 f"{sorted({c.kind for c in data.cones})}: {text}") from exc
            if "unrecognized settings" in text.lower():
                raise InputError(f"cvxpy solver {solver} refused the options {sorted(settings)}: {text}") from exc
            st, detail = "solver_error", f": {text}"
        except TypeError as exc:  # cvxpy's report of a setting the solver does not know
            raise InputError(f"cvxpy solver {solver} refused the options {sorted(settings)}: {exc}") from exc
        status = CVXPY_STATUS.get(st, "failed")
        val = x.value
        xs = np.full(data.n, np.nan) if val is None else np.asarray(val, dtype=float).reshape(-1)
        if not np.all(np.isfinite(xs)):
            xs = np.full(data.n, np.nan)
        stats = getattr(prob, "solver_stats", None)
        iters = getattr(stats, "num_iters", None) if stats is not None else None
        return RawSolution(
            values=data.unpack(xs),
            status=status,
            iterations=int(iters) if iters is not None else 0,
            seconds=time.perf_counter() - t0,
            message=f"cvxpy {solver} status {st}{detail}",
            stats={"cvxpy_status": st, "solver": solver,
                   "objective": float(prob.value) if prob.value is not None else float("nan")},
        )
