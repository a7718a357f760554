"""The ``ipopt`` backend: CasADi ``nlpsol("ipopt")`` on the model's expression graph.

Derivatives are exact (CasADi's algorithmic differentiation).  The compiled solver is kept in the
solver-side cache (:mod:`crident.solvers.cache`, keyed on the formulation's fingerprint and the
options), so a multistart builds the graph once and a model changed after a solve is built again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations.algebra import CasadiOps, Context, VariableVector, constraint_bounds
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution

IPOPT_STATUS = {
    "Solve_Succeeded": "optimal",
    "Solved_To_Acceptable_Level": "acceptable",
    "Infeasible_Problem_Detected": "infeasible",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "max_iter",
    "Maximum_WallTime_Exceeded": "max_iter",
}

DEFAULT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-8,
    "ipopt.constr_viol_tol": 1e-8,
    "ipopt.max_iter": 3000,
    "ipopt.mu_strategy": "adaptive",
}
"""Options the ``ipopt`` backend starts from (a user's ``options`` override them).  The adaptive
barrier update is the default: on Table 2 case 3 it takes 1.8 s and 138 iterations per start where
Ipopt's own monotone default takes 5-8 s and 390-620 iterations, and over relaxed Pólya starts it
also ended at lower crest factors (``benchmarks/results_solvers.md``)."""

WARM_START_OPTIONS: dict[str, Any] = {
    "ipopt.mu_strategy": "monotone",
    "ipopt.mu_init": 1e-8,
    "ipopt.bound_push": 1e-8,
    "ipopt.bound_frac": 1e-8,
}
"""Options for a warm start from a point that is already (nearly) optimal, e.g. polishing a Pólya
design: a small fixed barrier parameter and bound pushes keep Ipopt near the start.  (The adaptive
update ignores ``mu_init`` in effect and may wander off to another local optimum.)"""


def ipopt_status(return_status: str, success: bool) -> str:
    """Normalised status of an Ipopt return status (see :data:`crident.solvers.base.STATUSES`)."""
    if return_status in IPOPT_STATUS:
        return IPOPT_STATUS[return_status]
    return "optimal" if success else "failed"


def smooth_reason(formulation: Formulation) -> tuple[bool, str]:
    """``(True, "")`` when every block of ``formulation`` declares the ``smooth`` structure term (an NLP
    backend can take it), else ``(False, reason)`` naming the blocks that do not."""
    from crident.formulations import structure as S

    rough = [b.name for b in formulation.blocks if S.SMOOTH not in b.structure]
    if rough:
        return False, (f"blocks {rough} are not '{S.SMOOTH}' ({S.describe(S.SMOOTH)}), e.g. they add "
                       "second-order or PSD cones: use a conic backend (clarabel, cvxpy)")
    return True, ""


@dataclass
class CompiledNLP:
    """A CasADi NLP with its bounds and the map between the flat vector and named variables."""

    solver: Any
    vector: VariableVector
    lbg: np.ndarray
    ubg: np.ndarray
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


def compile_casadi(formulation: Formulation, options: dict[str, Any] | None = None,
                   plugin: str = "ipopt") -> CompiledNLP:
    """Build the formulation into CasADi and create the ``nlpsol`` (cached per fingerprint and option
    set, see :func:`compiled_nlp`)."""
    return compiled_nlp(formulation, options, plugin)[0]


def compiled_nlp(formulation: Formulation, options: dict[str, Any] | None = None,
                 plugin: str = "ipopt") -> tuple[CompiledNLP, float]:
    """The cached CasADi NLP of ``formulation`` and the seconds spent compiling it in this call (0.0
    when it came from the cache of :mod:`crident.solvers.cache`)."""
    from crident.solvers.cache import compiled

    opts = {**DEFAULT_OPTIONS, **(options or {})}
    return compiled(formulation, f"casadi-{plugin}", opts, lambda: _build_casadi(formulation, opts, plugin))


def _build_casadi(formulation: Formulation, opts: dict[str, Any], plugin: str) -> CompiledNLP:
    import casadi as ca

    t0 = time.perf_counter()
    ctx = formulation.build(CasadiOps("MX"))
    vec = VariableVector.of(ctx)
    g = ca.vertcat(*[c.lhs for c in ctx.constraints]) if ctx.constraints else ca.MX(0, 1)
    lbg, ubg = constraint_bounds(ctx)
    nlp = {"x": ca.vertcat(*vec.exprs), "f": ctx.objective, "g": g}
    solver = ca.nlpsol("crident_nlp", plugin, nlp, opts)
    return CompiledNLP(solver, vec, lbg, ubg, ctx, time.perf_counter() - t0)


def json_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """The scalar entries (numbers, strings, booleans) of a backend's stats dictionary."""
    out: dict[str, Any] = {}
    for k, v in stats.items():
        if isinstance(v, (bool, str)):
            out[str(k)] = v
        elif isinstance(v, (int, float, np.integer, np.floating)):
            out[str(k)] = v.item() if isinstance(v, np.generic) else v
    return out


class IpoptBackend(Backend):
    """Ipopt through CasADi ``nlpsol`` with exact derivatives.

    Options are passed to ``nlpsol`` as given (``"ipopt.max_iter"``, ``"ipopt.tol"``, ``"expand"``...);
    defaults: :data:`DEFAULT_OPTIONS`.
    """

    name = "ipopt"
    accepts_text = "any smooth formulation (every block of crident.formulations)"

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        return smooth_reason(formulation)

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        comp, csecs = compiled_nlp(formulation, options)
        t0 = time.perf_counter()
        sol = comp.solver(x0=comp.pack(x0), lbx=comp.lbx, ubx=comp.ubx, lbg=comp.lbg, ubg=comp.ubg)
        secs = time.perf_counter() - t0
        st = comp.solver.stats()
        rs = str(st.get("return_status", ""))
        return RawSolution(
            values=comp.unpack(np.asarray(sol["x"]).reshape(-1)),
            status=ipopt_status(rs, bool(st.get("success", False))),
            iterations=int(st.get("iter_count", 0)),
            seconds=secs,
            message=rs,
            stats=json_stats(st),
            compile_seconds=csecs,
        )
