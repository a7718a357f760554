"""The ``reduced-al`` backend: min-max crest factors with limits in the reduced space, no lifted samples.

The variables are the multisine's phases (and free snow scales) only, evaluated by
:class:`crident.solvers.reduced.ReducedSpace` (FFTs, nothing compiled).  The min-max objective is replaced
by its smooth lp surrogate (:class:`~crident.solvers.reduced.LpSurrogate`, or the log-sum-exp one with
``surrogate="lse"``) and every move and amplitude limit of the model enters an augmented Lagrangian
(:class:`~crident.solvers.reduced.AugmentedLagrangian`, rows normalised by their bounds):

1. for each ``p`` of the continuation ``p_schedule`` (toward the min-max), outer iterations: minimise the
   augmented Lagrangian over ``theta`` with SciPy's L-BFGS-B (bounds on the scales), then update the
   multipliers ``lam = max(0, lam + mu g)`` when the largest normalised violation is below a target
   ``eta`` (then tightened tenfold, down to ``feasibility_tol``), else raise ``mu`` tenfold (up to ``mu_max``);
2. a stage ends when the violation is at most ``feasibility_tol`` and complementarity holds
   (``min(lam, |g|) <= complementarity_tol`` on every row), or after ``max_outer`` outer iterations; the
   next ``p`` starts from its point, its multipliers and its ``mu``.

The rows are tightened by ``margin`` (relative) so that the returned design lies inside the limits.  The
status is ``"optimal"`` when the last stage ends feasible with its tolerances met, ``"acceptable"`` when it
ends feasible within ``feasibility_tol`` after ``max_outer`` iterations, ``"infeasible"`` when it does not
meet the limits; the registry verifies the design like every backend's.

Options (all optional): ``surrogate`` (``"lp"`` or ``"lse"``), ``p_schedule`` (even integers, or the
``beta`` of the LSE), ``max_outer`` (per stage), ``inner_maxiter`` (L-BFGS-B iterations per outer one),
``mu`` (the starting penalty) and ``mu_max``, ``feasibility_tol`` (largest violation relative to a row's
bound), ``complementarity_tol`` (``min(lam, |g|)`` on every row), ``margin``, and L-BFGS-B's ``gtol``, ``ftol``
and ``lbfgs_memory``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.reduced import AugmentedLagrangian, LpSurrogate, LseSurrogate, ReducedSpace

from crident import interrupt
from crident.errors import InputError, require_choice, require_finite, require_int

DEFAULTS: dict[str, Any] = {
    "surrogate": "lp",
    "p_schedule": (8, 16, 32, 64, 128, 256),
    "max_outer": 12,
    "inner_maxiter": 400,
    "mu": 10.0,
    "mu_max": 1e6,
    "complementarity_tol": 1e-4,
    "ftol": 1e-11,
    "feasibility_tol": 1e-7,
    "margin": 1e-7,
    "gtol": 1e-9,
    "lbfgs_memory": 20,
}
"""The options the backend starts from (a user's options override them)."""


def check_reduced_al_options(options: dict[str, Any]) -> dict[str, Any]:
    """The backend's options merged over :data:`DEFAULTS`, each checked (an :class:`~crident.errors.InputError`
    names an unknown option or a bad value)."""
    unknown = sorted(set(options) - set(DEFAULTS))
    if unknown:
        raise InputError(f"reduced-al options {unknown} are unknown; known: {sorted(DEFAULTS)}")
    o = {**DEFAULTS, **options}
    o["surrogate"] = require_choice("reduced-al option 'surrogate'", o["surrogate"], ("lp", "lse"))
    ps = o["p_schedule"]
    if isinstance(ps, (str, bytes)) or not isinstance(ps, Sequence | np.ndarray) or len(ps) == 0:
        raise InputError(f"reduced-al option 'p_schedule' must be a non-empty sequence of numbers, got {ps!r}")
    vals = [require_finite(f"reduced-al option 'p_schedule'[{i}]", v, positive=True) for i, v in enumerate(ps)]
    if o["surrogate"] == "lp" and not all(v >= 2 and int(v) == v and int(v) % 2 == 0 for v in vals):
        raise InputError(f"reduced-al option 'p_schedule' must hold even integers >= 2 for surrogate 'lp', got {ps!r}")
    o["p_schedule"] = tuple(vals)
    o["max_outer"] = require_int("reduced-al option 'max_outer'", o["max_outer"], 1)
    o["inner_maxiter"] = require_int("reduced-al option 'inner_maxiter'", o["inner_maxiter"], 1)
    o["lbfgs_memory"] = require_int("reduced-al option 'lbfgs_memory'", o["lbfgs_memory"], 1)
    for k in ("mu", "mu_max", "feasibility_tol", "complementarity_tol", "gtol", "ftol"):
        o[k] = require_finite(f"reduced-al option {k!r}", o[k], positive=True)
    o["margin"] = require_finite("reduced-al option 'margin'", o["margin"], nonnegative=True)
    return o


def _row_scales(space: ReducedSpace) -> list[float]:
    out = []
    for r in space.limits:
        m = float(np.max(np.abs(r.bound))) if r.bound.size else 0.0
        out.append(m if m > 0 else 1.0)
    return out


def reduced_al(space: ReducedSpace, theta0: np.ndarray, options: dict[str, Any] | None = None
               ) -> tuple[np.ndarray, str, dict[str, Any]]:
    """The continuation in ``p`` of augmented-Lagrangian L-BFGS-B solves (module notes).

    Parameters
    ----------
    space : ReducedSpace
        The evaluator of the model.
    theta0 : numpy.ndarray, shape (space.n,)
        The start (phases in rad, then free scales).
    options : dict, optional
        See the module notes (:func:`check_reduced_al_options`).

    Returns
    -------
    theta : numpy.ndarray
        The last point.
    status : str
        ``"optimal"``, ``"acceptable"`` or ``"infeasible"``.
    stats : dict
        ``iterations`` (L-BFGS-B iterations in all), ``evaluations``, ``outer``, ``history`` (per stage: p, outer
        iterations, violation, objective), ``mu``.
    """
    from scipy.optimize import minimize

    o = check_reduced_al_options(dict(options or {}))
    theta = np.asarray(theta0, dtype=float).copy()
    scales = _row_scales(space)
    lam = [np.zeros((space.Ns, len(r.channels))) for r in space.limits]
    mu = float(o["mu"])
    bounds = list(zip(space.lb, space.ub, strict=True)) if space.scale_name is not None else None
    if bounds is not None:
        theta = np.clip(theta, space.lb, space.ub)
    iters = evals = outer_total = 0
    history: list[dict[str, Any]] = []
    viol = np.inf
    status = "infeasible"
    eta = 0.1
    for p in o["p_schedule"]:
        obj = LpSurrogate(space, p) if o["surrogate"] == "lp" else LseSurrogate(space, p)
        stage_ok = False
        k = 0
        for k in range(1, o["max_outer"] + 1):  # noqa: B007 - k is the stage's outer count
            al = AugmentedLagrangian(space, obj, lam, mu, scales, o["margin"])

            def fg(th: np.ndarray, al: AugmentedLagrangian = al) -> tuple[float, np.ndarray]:
                interrupt.check("reduced-al solve")
                return space.value_grad(th, al)

            res = minimize(fg, theta, jac=True, method="L-BFGS-B", bounds=bounds,
                           options={"maxiter": o["inner_maxiter"], "gtol": o["gtol"], "ftol": o["ftol"],
                                    "maxcor": o["lbfgs_memory"]})
            theta = np.asarray(res.x, dtype=float)
            iters += int(res.nit)
            evals += int(res.nfev)
            outer_total += 1
            rows = al.rows(space.samples(theta))
            viol = max((float(np.max(g - o["margin"], initial=0.0)) for g in rows), default=0.0)
            if viol <= max(eta, o["feasibility_tol"]):  # first-order multiplier update, tighter target
                lam = [np.maximum(0.0, lam_i + mu * g) for lam_i, g in zip(lam, rows, strict=True)]
                eta = max(0.1 * eta, o["feasibility_tol"])
                # complementarity: every row inactive with no multiplier or active (g ~ 0)
                comp = max((float(np.max(np.minimum(lam_i, np.abs(g)), initial=0.0))
                            for lam_i, g in zip(lam, rows, strict=True)), default=0.0)
                if viol <= o["feasibility_tol"] and comp <= o["complementarity_tol"]:
                    stage_ok = True
                    break
            else:  # not feasible enough: a stiffer penalty
                mu = min(10.0 * mu, o["mu_max"])
        history.append({"p": float(p), "outer": k, "violation": viol, "objective": space.objective(theta),
                        "mu": mu})
        status = "optimal" if stage_ok else ("acceptable" if viol <= o["feasibility_tol"] else "infeasible")
    stats = {"iterations": iters, "evaluations": evals, "outer": outer_total, "history": history, "mu": mu,
             "violation": viol}
    return theta, status, stats


class ReducedALBackend(Backend):
    """Min-max crest factors (or peaks) with move and amplitude limits, in the reduced space of the phases:
    an lp (or log-sum-exp) continuation under an augmented Lagrangian, inner L-BFGS-B (see the module notes)."""

    name = "reduced-al"
    accepts_text = ("a min-max objective (crest factor or peak) of signals linear in one multisine's line "
                    "coefficients (a Multisine with free phases through LinearSteadyState/Gain blocks), with "
                    "move and amplitude limits")
    requires = ("scipy",)

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        st = formulation.structure
        if S.MINMAX not in st:
            return False, f"the objective declares no '{S.MINMAX}'"
        try:
            ReducedSpace(formulation)
        except InputError as exc:
            return False, str(exc)
        return True, ""

    def check_options(self, options: dict[str, Any]) -> None:
        check_reduced_al_options(dict(options))

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        t0 = time.perf_counter()
        space = ReducedSpace(formulation)
        compile_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        theta, status, stats = reduced_al(space, space.theta(x0), options)
        values = space.values(theta)
        if not np.all(np.isfinite(theta)):
            status = "failed"
        else:  # the epigraph variable and the lifted samples from their initialisers at the design
            formulation.build(_numpy_ops(), values=values, rng=np.random.default_rng(0))
        secs = time.perf_counter() - t1
        return RawSolution(values=values, status=status, iterations=int(stats["iterations"]), seconds=secs,
                           message=f"reduced-al: {status}, largest relative violation {stats['violation']:.3g} "
                                   f"after {stats['outer']} outer iterations",
                           stats=stats, compile_seconds=compile_s)


def _numpy_ops() -> Any:
    from crident.formulations.algebra import NumpyOps

    return NumpyOps()
