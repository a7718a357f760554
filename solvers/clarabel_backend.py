"""The ``clarabel`` backend: convex (linear or quadratic) formulations solved by Clarabel.

The model is not written a fourth time: it is built into CasADi ``SX`` and its structure is read off
the graph.  A formulation is accepted when its constraints are linear in the variables and its
objective linear or convex quadratic (for example the peak minimisation over the free snow lines with
every phase fixed, an LP, or a least-squares objective).  Then

``min 1/2 x' P x + q' x  s.t.  lbg <= A x + g0 <= ubg,  lbx <= x <= ubx``

is handed to Clarabel's own API with the constraints as zero and nonnegative cones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from crident.formulations.algebra import CasadiOps, VariableVector, constraint_bounds
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution

CLARABEL_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "acceptable",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible",
    "DualInfeasible": "failed",
    "AlmostDualInfeasible": "failed",
    "MaxIterations": "max_iter",
    "MaxTime": "max_iter",
}


@dataclass
class ConvexData:
    """The standard-form data read off a formulation."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    g0: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    layout: list[tuple[str, int, int]]


def convex_structure(formulation: Formulation) -> tuple[ConvexData | None, str]:
    """Read ``(P, q, A, g0)`` off the CasADi graph; ``None`` with the reason if the model is not
    linear in its constraints and linear/quadratic in its objective."""
    import casadi as ca

    key = ("convex",)
    if key in formulation._cache:
        return formulation._cache[key]
    ctx = formulation.build(CasadiOps("SX"))
    vec = VariableVector.of(ctx)
    x = ca.vertcat(*vec.exprs)
    g = ca.vertcat(*[c.lhs for c in ctx.constraints]) if ctx.constraints else ca.SX(0, 1)
    f = ctx.objective
    out: tuple[ConvexData | None, str]
    if g.numel() and not ca.is_linear(g, x):
        out = (None, "its constraints are nonlinear in the decision variables (for example free phases)")
    elif not (ca.is_linear(f, x) or ca.is_quadratic(f, x)):
        out = (None, "its objective is neither linear nor quadratic (for example a crest factor with free power)")
    else:
        H, grad = ca.hessian(f, x)
        z = np.zeros(x.numel())
        Pf = ca.Function("P", [x], [H])
        qf = ca.Function("q", [x], [grad])
        P = sp.csc_matrix(np.asarray(ca.DM(Pf(z)).full()))
        q = np.asarray(ca.DM(qf(z)).full()).reshape(-1)
        if P.nnz:
            eig = np.linalg.eigvalsh(P.toarray())
            if eig.min() < -1e-9 * max(1.0, abs(eig).max()):
                formulation._cache[key] = (None, "its quadratic objective is not convex")
                return formulation._cache[key]
        if g.numel():
            J = ca.Function("J", [x], [ca.jacobian(g, x), g])
            Jz, g0 = J(z)
            A = sp.csc_matrix(np.asarray(ca.DM(Jz).full()))
            g0 = np.asarray(ca.DM(g0).full()).reshape(-1)
        else:
            A = sp.csc_matrix((0, x.numel()))
            g0 = np.zeros(0)
        lbg, ubg = constraint_bounds(ctx)
        out = (ConvexData(sp.triu(P, format="csc"), q, A, g0, lbg, ubg, vec.lbx, vec.ubx, vec.layout), "")
    formulation._cache[key] = out
    return out


class ClarabelBackend(Backend):
    """Clarabel (interior point for conic programs) on linear/quadratic formulations.

    Options are Clarabel ``DefaultSettings`` attributes (``{"max_iter": 200, "tol_gap_abs": 1e-9}``).
    """

    name = "clarabel"
    accepts_text = ("convex formulations: constraints linear and objective linear or convex quadratic in the "
                    "variables (e.g. peak minimisation over snow-line amplitudes with fixed phases)")

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        from crident.formulations import structure as S

        if S.CONVEX not in formulation.structure:
            rough = [b.name for b in formulation.blocks if not {S.LINEAR, S.QUADRATIC_OBJECTIVE} & b.structure]
            return False, (f"it is not '{S.CONVEX}' (blocks {rough} are not '{S.LINEAR}'), e.g. its phases are "
                           "decision variables (the model is nonconvex)")
        data, why = convex_structure(formulation)
        return data is not None, why

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        import clarabel

        data, why = convex_structure(formulation)
        if data is None:
            raise ValueError(f"clarabel cannot take this formulation: {why}")
        t0 = time.perf_counter()
        n = data.q.size
        rows_eq, b_eq, rows_le, b_le = [], [], [], []
        I = sp.identity(n, format="csr")
        A = data.A.tocsr()
        for i in range(A.shape[0]):
            lo, hi = data.lbg[i], data.ubg[i]
            if np.isfinite(lo) and lo == hi:
                rows_eq.append(A[i])
                b_eq.append(hi - data.g0[i])
                continue
            if np.isfinite(hi):
                rows_le.append(A[i])
                b_le.append(hi - data.g0[i])
            if np.isfinite(lo):
                rows_le.append(-A[i])
                b_le.append(-(lo - data.g0[i]))
        for j in range(n):
            if np.isfinite(data.ubx[j]):
                rows_le.append(I[j])
                b_le.append(data.ubx[j])
            if np.isfinite(data.lbx[j]):
                rows_le.append(-I[j])
                b_le.append(-data.lbx[j])
        blocks = rows_eq + rows_le
        Aall = sp.vstack(blocks, format="csc") if blocks else sp.csc_matrix((0, n))
        ball = np.array(b_eq + b_le, dtype=float)
        cones = []
        if rows_eq:
            cones.append(clarabel.ZeroConeT(len(rows_eq)))
        if rows_le:
            cones.append(clarabel.NonnegativeConeT(len(rows_le)))
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for k, v in options.items():
            if not hasattr(settings, k):
                raise ValueError(f"unknown Clarabel option {k!r}")
            setattr(settings, k, v)
        solver = clarabel.DefaultSolver(data.P, data.q, Aall, ball, cones, settings)
        sol = solver.solve()
        st = str(sol.status)
        x = np.asarray(sol.x, dtype=float)
        if x.size != n or not np.all(np.isfinite(x)):
            x = np.concatenate([np.asarray(x0[name], dtype=float).reshape(-1) for name, _, _ in data.layout])
        values = {name: x[a : a + k].copy() for name, a, k in data.layout}
        return RawSolution(values=values, status=CLARABEL_STATUS.get(st, "failed"), iterations=int(sol.iterations),
                           seconds=time.perf_counter() - t0, message=st)
