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

3. a polish of the exact min-max (``polish="slp"``, default; :func:`slp_polish`): sequential linear
   programs (HiGHS) on the samples within ``polish_select`` of the peak and the limit rows within
   ``polish_select`` of their bounds, under a trust region and an exact-penalty merit; ``polish="sqp"`` adds
   the Lagrangian's curvature in the phases (exactly diagonal: every sample is a sum of functions of one
   phase each; clipped at 0) and solves each step's QP with Clarabel (fewer steps near a solution, but at
   ``Ns = 916`` a QP costs about 0.45 s of CPU against 0.27 s for the LP).

The rows are tightened by ``margin`` (relative) so that the returned design lies inside the limits.  With
the polish the augmented Lagrangian only has to reach ``al_tol``.  The status is ``"optimal"`` when the
design ends within ``feasibility_tol`` of every limit and the last stage (the polish, when on) converged,
``"acceptable"`` / ``"max_iter"`` when it ends feasible on an iteration limit, ``"infeasible"`` when it does
not meet the limits; the registry verifies the design like every backend's.

Options (all optional, :data:`DEFAULTS`): ``surrogate`` (``"lp"`` or ``"lse"``), ``p_schedule`` (even
integers, or the ``beta`` of the LSE), ``max_outer`` (per stage), ``inner_maxiter`` (L-BFGS-B iterations per
outer one), ``mu`` (the starting penalty) and ``mu_max``, ``feasibility_tol`` (largest final violation relative
to a row's bound), ``al_tol`` (the augmented Lagrangian's own target before the polish),
``complementarity_tol`` (``min(lam, |g|)`` on every row), ``margin``, L-BFGS-B's ``gtol``, ``ftol`` and
``lbfgs_memory``, and ``polish`` (``"slp"`` or ``"none"``), ``polish_maxiter``, ``polish_radius`` (rad),
``polish_select``, ``polish_penalty``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.reduced import AugmentedLagrangian, LpSurrogate, LseSurrogate, ReducedSpace, RowsLse

from crident import interrupt
from crident.errors import InputError, require_bool, require_choice, require_finite, require_int

DEFAULTS: dict[str, Any] = {
    "surrogate": "lp",
    "p_schedule": (8, 16, 32),
    "beta_schedule": (30.0, 100.0, 300.0, 1000.0),
    "max_outer": 12,
    "inner_maxiter": 300,
    "mu": 10.0,
    "mu_max": 1e6,
    "complementarity_tol": 1e-4,
    "ftol": 1e-11,
    "feasibility_tol": 1e-6,
    "al_tol": 1e-4,
    "margin": 1e-5,
    "gtol": 1e-9,
    "lbfgs_memory": 20,
    "scale_variables": True,
    "limits": "al",
    "barrier_mu": 1e-3,
    "barrier_shrink": 0.98,
    "polish": "auto",
    "polish_maxiter": 100,
    "slsqp_maxiter": 400,
    "slsqp_restarts": 5,
    "slsqp_select": 2.5,
    "polish_radius": 0.05,
    "polish_select": 0.03,
    "polish_rows_select": 0.02,
    "polish_penalty": 100.0,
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
    bs = o["beta_schedule"]
    if isinstance(bs, (str, bytes)) or not isinstance(bs, Sequence | np.ndarray) or len(bs) == 0:
        raise InputError(f"reduced-al option 'beta_schedule' must be a non-empty sequence of numbers, got {bs!r}")
    o["beta_schedule"] = tuple(require_finite(f"reduced-al option 'beta_schedule'[{i}]", v, positive=True)
                               for i, v in enumerate(bs))
    o["max_outer"] = require_int("reduced-al option 'max_outer'", o["max_outer"], 1)
    o["inner_maxiter"] = require_int("reduced-al option 'inner_maxiter'", o["inner_maxiter"], 1)
    o["lbfgs_memory"] = require_int("reduced-al option 'lbfgs_memory'", o["lbfgs_memory"], 1)
    for k in ("mu", "mu_max", "feasibility_tol", "al_tol", "complementarity_tol", "gtol", "ftol"):
        o[k] = require_finite(f"reduced-al option {k!r}", o[k], positive=True)
    o["margin"] = require_finite("reduced-al option 'margin'", o["margin"], nonnegative=True)
    o["limits"] = require_choice("reduced-al option 'limits'", o["limits"], ("auto", "al", "barrier"))
    o["barrier_mu"] = require_finite("reduced-al option 'barrier_mu'", o["barrier_mu"], positive=True)
    o["barrier_shrink"] = require_finite("reduced-al option 'barrier_shrink'", o["barrier_shrink"], positive=True)
    o["scale_variables"] = require_bool("reduced-al option 'scale_variables'", o["scale_variables"])
    o["polish"] = require_choice("reduced-al option 'polish'", o["polish"], ("auto", "sqp", "slp", "slsqp", "none"))
    o["polish_maxiter"] = require_int("reduced-al option 'polish_maxiter'", o["polish_maxiter"], 0)
    o["slsqp_maxiter"] = require_int("reduced-al option 'slsqp_maxiter'", o["slsqp_maxiter"], 1)
    o["slsqp_select"] = require_finite("reduced-al option 'slsqp_select'", o["slsqp_select"], positive=True)
    o["slsqp_restarts"] = require_int("reduced-al option 'slsqp_restarts'", o["slsqp_restarts"], 0)
    for k in ("polish_radius", "polish_select", "polish_penalty", "polish_rows_select"):
        o[k] = require_finite(f"reduced-al option {k!r}", o[k], positive=True)
    return o


class LogBarrier:
    """``f(x) - mu sum_rows log(-g / scale)`` over the normalised limit rows (``+inf`` outside): the interior
    alternative to the augmented Lagrangian, for a strictly feasible start (``limits="barrier"``)."""

    def __init__(self, space: ReducedSpace, objective: Any, mu: float, scales: list[float]) -> None:
        self.space, self.objective, self.mu, self.scales = space, objective, float(mu), scales

    def rows(self, xs: dict[str, Any]) -> list[Any]:
        return [r.rows(xs[r.signal]) * (1.0 / sc) for r, sc in zip(self.space.limits, self.scales, strict=True)]

    def __call__(self, xs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        from crident.solvers.reduced import _sum, log, value

        f, grads = self.objective(xs)
        grads = dict(grads)
        total: Any = f
        for r, sc, g in zip(self.space.limits, self.scales, self.rows(xs), strict=True):
            if np.any(value(g) >= 0.0):
                return total * np.inf, grads
            total = total - _sum(log(g * -1.0)) * self.mu
            G = r.adjoint((g * -1.0) ** -1 * (self.mu / sc), self.space.widths[r.signal])
            old = grads.get(r.signal)
            grads[r.signal] = G if old is None else old + G
        return total, grads


def _strictly_feasible(space: ReducedSpace, theta: np.ndarray, scales: list[float], shrink: float) -> np.ndarray:
    """``theta`` with its free scales multiplied by ``shrink`` until every normalised limit row is below 0
    (at most 60 times; ``theta`` itself when it has no free scales or is already inside)."""
    th = np.asarray(theta, dtype=float).copy()
    for _ in range(60):
        st = _state(space, th, scales)
        if all(np.all(g < 0.0) for g in st["rows"]) or space.scale_name is None:
            return th
        th[space.n_lines:] *= shrink
    return th


def _variable_scaling(space: ReducedSpace, theta0: np.ndarray, on: bool) -> np.ndarray:
    """The units of the inner solver's variables: 1 rad for a phase; for the free scales, the start's largest
    when it lies below a tenth of their smallest upper bound (a Weyl start scaled into its limits starts its
    amplitudes at 1e-3 of their bounds, too badly scaled for L-BFGS-B), else 1.  All ones when ``on`` is False."""
    D = np.ones(space.n)
    if on and space.scale_name is not None:
        a = np.asarray(theta0[space.n_lines:], dtype=float)
        ub = space.ub[space.n_lines:]
        cap = float(np.min(ub[np.isfinite(ub)])) if np.any(np.isfinite(ub)) else np.inf
        top = float(np.max(a)) if a.size else 0.0
        if np.isfinite(top) and 0 < top < 0.1 * cap:
            D[space.n_lines:] = top
    return D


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
    if space.scale_name is not None:
        theta = np.clip(theta, space.lb, space.ub)
    start = theta.copy()
    D = _variable_scaling(space, theta, o["scale_variables"])
    bounds = list(zip(space.lb / D, space.ub / D, strict=True)) if space.scale_name is not None else None
    iters = evals = outer_total = 0
    history: list[dict[str, Any]] = []
    viol = np.inf
    status = "infeasible"
    polish_off = o["polish"] == "none" or space.aggregate != "max" or not o["polish_maxiter"]
    eta = 0.1
    rows_obj = space.rows_objective is not None
    barrier = o["limits"] == "barrier" or (o["limits"] == "auto" and rows_obj)
    if barrier:  # a strictly feasible start: scaled toward zero amplitude until every row is inside its bound
        theta = _strictly_feasible(space, theta, scales, o["barrier_shrink"])
    schedule = o["beta_schedule"] if rows_obj else o["p_schedule"]
    for si, p in enumerate(schedule):
        if rows_obj:
            obj: Any = RowsLse(space, p)
        else:
            obj = LpSurrogate(space, p) if o["surrogate"] == "lp" else LseSurrogate(space, p)
        stage_ok = False
        k = 0
        tol = o["feasibility_tol"] if polish_off else o["al_tol"]
        for k in range(1, (1 if barrier else o["max_outer"]) + 1):  # noqa: B007 - k is the stage's outer count
            if barrier:
                al: Any = LogBarrier(space, obj, o["barrier_mu"] * 0.1 ** si, scales)
            else:
                al = AugmentedLagrangian(space, obj, lam, mu, scales, o["margin"])

            def fg(sv: np.ndarray, al: Any = al) -> tuple[float, np.ndarray]:
                interrupt.check("reduced-al solve")
                with np.errstate(all="ignore"):
                    v, g = space.value_grad(sv * D, al)
                if not (np.isfinite(v) and np.all(np.isfinite(g))):  # outside the barrier or a diverging recursion
                    return 1e300, np.zeros_like(sv)
                return v, g * D

            res = minimize(fg, theta / D, jac=True, method="L-BFGS-B", bounds=bounds,
                           options={"maxiter": o["inner_maxiter"], "gtol": o["gtol"], "ftol": o["ftol"],
                                    "maxcor": o["lbfgs_memory"]})
            cand = np.asarray(res.x, dtype=float) * D
            iters += int(res.nit)
            evals += int(res.nfev)
            outer_total += 1
            if barrier:
                rows = LogBarrier(space, obj, 1.0, scales).rows(space.samples(cand))
                v_c = max((float(np.max(g, initial=0.0)) for g in rows), default=0.0)
                if np.isfinite(fg(cand / D)[0]) and v_c <= 0.0 and fg(cand / D)[0] < 1e300:
                    theta = cand
                viol = 0.0
                stage_ok = True
                continue
            theta = cand
            rows = al.rows(space.samples(theta))
            viol = max((float(np.max(g - o["margin"], initial=0.0)) for g in rows), default=0.0)
            if viol <= max(eta, tol):  # first-order multiplier update, tighter target
                lam = [np.maximum(0.0, lam_i + mu * g) for lam_i, g in zip(lam, rows, strict=True)]
                eta = max(0.1 * eta, tol)
                # complementarity: every row inactive with no multiplier or active (g ~ 0)
                comp = max((float(np.max(np.minimum(lam_i, np.abs(g)), initial=0.0))
                            for lam_i, g in zip(lam, rows, strict=True)), default=0.0)
                if viol <= tol and comp <= o["complementarity_tol"]:
                    stage_ok = True
                    break
            else:  # not feasible enough: a stiffer penalty
                mu = min(10.0 * mu, o["mu_max"])
        history.append({"p": float(p), "outer": k, "violation": viol, "objective": space.objective(theta),
                        "mu": o["barrier_mu"] * 0.1 ** si if barrier else mu})
        status = "optimal" if stage_ok else ("acceptable" if viol <= tol else "infeasible")
    stats: dict[str, Any] = {"iterations": iters, "evaluations": evals, "outer": outer_total, "history": history,
                             "mu": mu, "violation": viol}
    if not polish_off and np.all(np.isfinite(theta)):
        kind = o["polish"] if o["polish"] != "auto" else ("slsqp" if space.rows_objective is not None else "slp")
        theta, pst = (slsqp_polish if kind == "slsqp" else slp_polish)(space, theta, {**o, "polish": kind})
        pst["kind"] = kind
        stats["polish"] = pst
        stats["iterations"] = iters + int(pst["lp_iterations"])
        viol = _state(space, theta, _row_scales(space))["viol"]
        stats["violation"] = viol
        if viol > o["feasibility_tol"]:
            status = "infeasible"
        elif not pst["converged"]:
            status = "acceptable" if status != "infeasible" else "max_iter"
        else:
            status = "optimal"
    if status == "infeasible" and np.all(np.isfinite(start)):  # never end worse than a feasible start
        st0 = _state(space, start, _row_scales(space))
        if st0["viol"] <= o["feasibility_tol"]:
            theta, status = start, "max_iter"
            stats["violation"] = st0["viol"]
            stats["kept_start"] = True
    return theta, status, stats


def _state(space: ReducedSpace, theta: np.ndarray, scales: list[float]) -> dict[str, Any]:
    """Samples, normalised targets, the objective and the normalised limit rows at ``theta``."""
    with np.errstate(all="ignore"):
        xs = space.samples(theta)
    rms = [float(r) for r in space.rms(xs)]
    ys = [xs[t.signal][:, t.channel] / r for t, r in zip(space.targets, rms, strict=True)]
    h = None
    if space.rows_objective is not None:  # the Weyl rows (mean sums) and their floor eps
        h = np.asarray(space.rows_objective.values(xs[space.rows_objective.signal]))
        F = max(space.rows_objective.eps, float(np.max(h)))
    else:
        peaks = np.array([float(np.max(np.abs(y))) for y in ys])
        F = float(peaks.max() if space.aggregate == "max" else peaks.sum())
    if not np.isfinite(F):
        F = np.inf
    rows = [np.asarray(r.rows(xs[r.signal])) / sc for r, sc in zip(space.limits, scales, strict=True)]
    viol = max((float(np.max(g, initial=0.0)) for g in rows), default=0.0)
    if any(not np.all(np.isfinite(g)) for g in rows):
        viol = np.inf
    return {"xs": xs, "rms": rms, "ys": ys, "F": F, "rows": rows, "viol": viol, "h": h}


def slp_polish(space: ReducedSpace, theta0: np.ndarray, options: dict[str, Any] | None = None
               ) -> tuple[np.ndarray, dict[str, Any]]:
    """The exact min-max from a feasible point: sequential linear programs with a trust region.

    Each step solves, with HiGHS (:func:`scipy.optimize.linprog`), ``min tau + rho s`` over ``(dtheta, tau,
    s >= 0)`` with the linearised target rows ``sign y_t(k) + sign J_tk dtheta <= tau`` of every sample within
    ``select`` (relative) of the largest, the linearised limit rows ``g + G dtheta <= s - margin`` of every row
    within ``select`` of its bound, and ``|dtheta| <= radius``; a step is taken when the merit ``F + rho
    max(0, g)`` falls by at least a tenth of the predicted fall, the radius doubled after a good step and
    quartered after a rejected one.  Only ``aggregate="max"``.

    Returns
    -------
    theta : numpy.ndarray
        The best point met whose normalised violation is at most ``feasibility_tol``
        (``theta0`` when none improves).
    stats : dict
        ``lp_iterations``, ``steps`` (accepted), ``rows`` (largest LP), ``radius``, ``objective`` history.
    """
    from scipy.optimize import linprog

    o = check_reduced_al_options(dict(options or {}))
    scales = _row_scales(space)
    theta = np.asarray(theta0, dtype=float).copy()
    D = _variable_scaling(space, theta, o["scale_variables"])
    st = _state(space, theta, scales)
    rho, margin, sel = o["polish_penalty"], o["margin"], o["polish_select"]
    radius = o["polish_radius"]
    feas = o["feasibility_tol"]
    best = (st["F"], theta.copy()) if st["viol"] <= feas else (np.inf, theta.copy())
    steps = lps = maxrows = 0
    converged = False
    sqp = o["polish"] == "sqp"
    duals: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]] = []
    hist = [st["F"]]
    n = space.n
    for _ in range(o["polish_maxiter"]):
        interrupt.check("reduced-al polish")
        F = st["F"]
        blocks_a, blocks_b = [], []
        row_ids: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]] = []
        for ti, (t, y, r) in enumerate(zip(space.targets, st["ys"], st["rms"], strict=True)):
            k = np.flatnonzero(np.abs(y) >= F * (1.0 - sel))
            if not k.size:
                continue
            J = space.signal_jacobian(theta, t.signal, k, np.full(k.size, t.channel)) / r
            if t.rms is None:  # y = x / r, r = sqrt(mean x^2): the rms moves too
                col = st["xs"][t.signal][:, t.channel]
                G = np.zeros_like(st["xs"][t.signal])
                G[:, t.channel] = col / (space.Ns * r)
                J = J - np.outer(y[k] / r, space.vjp(theta, {t.signal: G}))
            sg = np.sign(y[k])
            row_ids.append((("target", ti), k, np.full(k.size, t.channel), sg / r))
            blocks_a.append(np.hstack([sg[:, None] * J, -np.ones((k.size, 1)), np.zeros((k.size, 1))]))
            blocks_b.append(-sg * y[k])
        if st["h"] is not None:  # Weyl rows within the selection of the largest (mean sums, absolute)
            hh = st["h"]
            k = np.flatnonzero(hh >= F - max(sel * abs(F), o["polish_rows_select"]))
            if k.size:
                J = space.objective_rows_jacobian(theta, k)
                blocks_a.append(np.hstack([J, -np.ones((k.size, 1)), np.zeros((k.size, 1))]))
                blocks_b.append(-hh[k])
            kr = np.append(k, -1)  # the rows and the floor: no diagonal curvature form, skipped by the SQP
            row_ids.append((("rows", 0), kr, np.zeros(kr.size, int), np.ones(kr.size)))
            floor = np.zeros((1, n + 2))
            floor[0, n] = -1.0  # tau >= eps
            blocks_a.append(floor)
            blocks_b.append(np.array([-space.rows_objective.eps]))
        for li, (lim, g, sc) in enumerate(zip(space.limits, st["rows"], scales, strict=True)):
            kk, jj = np.nonzero(g >= -sel)
            if not kk.size:
                continue
            ch = np.asarray(lim.channels)[jj]
            row_ids.append((("limit", li), kk, ch, np.full(kk.size, lim.sign / sc)))
            J = space.signal_jacobian(theta, lim.signal, kk, ch, move=lim.move) * (lim.sign / sc)
            blocks_a.append(np.hstack([J, np.zeros((kk.size, 1)), -np.ones((kk.size, 1))]))
            blocks_b.append(-g[kk, jj] - margin)
        if not blocks_a:
            converged = True
            break
        A = np.vstack(blocks_a)
        b = np.concatenate(blocks_b)
        maxrows = max(maxrows, A.shape[0])
        lo = np.maximum(-radius * D, space.lb - theta)
        hi = np.minimum(radius * D, space.ub - theta)
        cost = np.zeros(n + 2)
        cost[n], cost[n + 1] = 1.0, rho
        h = _lagrangian_curvature(space, theta, duals) if sqp else None
        if h is None:
            bounds = [*zip(lo, hi, strict=True), (None, None), (0.0, None)]
            lp = linprog(cost, A_ub=A, b_ub=b, bounds=bounds, method="highs")
            ok_step = lp.status == 0 and lp.x is not None
            x = lp.x if ok_step else None
            lam_rows = -np.asarray(lp.ineqlin.marginals) if ok_step else None
        else:
            x, lam_rows = _qp_step(A, b, cost, h, lo, hi)
            ok_step = x is not None
        lps += 1
        if not ok_step:
            radius *= 0.25
            if radius < 1e-10:
                break
            continue
        if sqp:
            duals = _row_duals(row_ids, lam_rows)
        d, tau, s_ = x[:n], float(x[n]), float(x[n + 1])
        merit = F + rho * st["viol"]
        model_curv = 0.0 if h is None else 0.5 * float(np.sum(h * d[: h.size] ** 2))
        pred = merit - (tau + rho * s_ + model_curv)
        if pred <= 1e-12 * max(1.0, F):
            converged = True
            break
        cand = theta + d
        new = _state(space, cand, scales)
        ratio = (merit - (new["F"] + rho * new["viol"])) / pred
        if ratio > 0.1:
            theta, st = cand, new
            steps += 1
            hist.append(st["F"])
            if st["viol"] <= feas and st["F"] < best[0]:
                best = (st["F"], theta.copy())
            if ratio > 0.75 and float(np.max(np.abs(d) / D)) >= 0.9 * radius:
                radius *= 2.0
        else:
            radius *= 0.25
            if radius < 1e-10:
                break
    out = best[1] if np.isfinite(best[0]) else theta
    return out, {"lp_iterations": lps, "steps": steps, "rows": maxrows, "radius": radius, "objective": hist,
                 "converged": converged}


def _row_duals(row_ids: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]], lam: np.ndarray
               ) -> list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]]:
    """The rows of positive multiplier, as ``(which, k, channels, lam * factor)`` per block of rows."""
    out, pos = [], 0
    for which, k, c, fac in row_ids:
        lam_b = np.asarray(lam[pos: pos + k.size])
        pos += k.size
        on = lam_b > 1e-12
        if on.any():
            out.append((which, k[on], c[on], lam_b[on] * fac[on]))
    return out


def _lagrangian_curvature(space: ReducedSpace, theta: np.ndarray,
                          duals: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]]) -> np.ndarray | None:
    """The diagonal of the Lagrangian's Hessian in the phases, ``sum_i lam_i d^2 row_i``, clipped at 0 (a
    convex model), from the last step's multipliers at the current point; ``None`` without multipliers."""
    if not duals:
        return None
    h = np.zeros(space.n_lines)
    for (kind, i), k, c, w in duals:
        if kind == "rows":
            continue
        if kind == "target":
            sig, move = space.targets[i].signal, False
        else:
            sig, move = space.limits[i].signal, space.limits[i].move
        if sig not in space.signals:  # a time-domain stage's signal: no diagonal form, left out
            continue
        h += w @ space.sample_curvature(theta, sig, k, c, move=move)
    return np.maximum(h, 0.0)


def _qp_step(A: np.ndarray, b: np.ndarray, cost: np.ndarray, h: np.ndarray, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``min cost' x + sum_l h_l x_l^2 / 2`` subject to ``A x <= b``, ``lo <= x[:n] <= hi``, ``x[n+1] >= 0``
    by Clarabel; ``(x, row multipliers)`` or ``(None, None)`` when it does not solve."""
    import clarabel
    import scipy.sparse as sp

    n = lo.size
    nv = cost.size
    Pd = np.zeros(nv)
    Pd[: h.size] = h
    P = sp.diags(Pd).tocsc()
    eye = sp.eye(nv, format="csr")
    rows = [sp.csr_matrix(A), eye[:n], -eye[:n], -eye[n + 1: n + 2]]
    Ac = sp.vstack(rows).tocsc()
    bc = np.concatenate([b, hi, -lo, [0.0]])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = 1e-9
    settings.tol_feas = 1e-9
    sol = clarabel.DefaultSolver(P, cost, Ac, bc, [clarabel.NonnegativeConeT(Ac.shape[0])], settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None, None
    z = np.asarray(sol.z)
    return np.asarray(sol.x), z[: A.shape[0]]


def slsqp_polish(space: ReducedSpace, theta0: np.ndarray, options: dict[str, Any] | None = None
                 ) -> tuple[np.ndarray, dict[str, Any]]:
    """The exact min-max from the augmented Lagrangian's point by SciPy's SLSQP on ``(theta, tau)``: ``min tau``
    subject to every objective row (the Weyl rows, or every target sample ``|y_t(k)|``) ``<= tau``, every
    normalised limit row ``<= -margin``, ``tau >= eps`` and the scales' bounds; the rows' Jacobians are the
    reduced space's batched adjoints (BFGS curvature, superlinear where the SLP's linear steps crawl).

    Returns ``(theta, stats)`` as :func:`slp_polish`; the point returned is the best feasible one met
    (``theta0`` when none improves)."""
    from scipy.optimize import minimize

    o = check_reduced_al_options(dict(options or {}))
    scales = _row_scales(space)
    theta0 = np.asarray(theta0, dtype=float)
    D = _variable_scaling(space, theta0, o["scale_variables"])
    n = space.n
    margin, feas = o["margin"], o["feasibility_tol"]
    W = space.rows_objective
    st0 = _state(space, theta0, scales)
    counts = {"f": 0, "j": 0}

    # every limit row as (family, sample, channel), stacked family by family, column-major
    lim_ids = []
    for li, lim in enumerate(space.limits):
        kk, jj = np.meshgrid(np.arange(space.Ns), np.arange(len(lim.channels)), indexing="ij")
        lim_ids += [(li, kk.reshape(-1, order="F"), np.asarray(lim.channels)[jj.reshape(-1, order="F")])]
    n_lim = sum(ids[1].size for ids in lim_ids)
    sel: dict[str, np.ndarray] = {}

    def select(st: dict[str, Any]) -> None:
        """The rows SLSQP sees until its next restart: every row for a target objective; for Weyl rows those
        in the top ``slsqp_select`` of their range and the limit rows within ``slsqp_select`` (relative) of
        their bounds (the best-feasible test still checks every row)."""
        w = o["slsqp_select"]
        if W is None or not np.isfinite(st["F"]):
            sel["obj"] = np.arange(W.n_rows if W is not None else space.Ns * len(space.targets))
            sel["lim"] = np.arange(n_lim)
            return
        h = st["h"]
        sel["obj"] = np.flatnonzero(h >= st["F"] - w * (st["F"] - float(np.min(h))))
        g = np.concatenate([r.reshape(-1, order="F") for r in st["rows"]]) if st["rows"] else np.zeros(0)
        sel["lim"] = np.flatnonzero(g >= -w)

    def obj_rows(th: np.ndarray, st: dict[str, Any]) -> np.ndarray:
        if W is not None:
            return st["h"][sel["obj"]]
        return np.concatenate([np.abs(y) for y in st["ys"]])

    def obj_jac(th: np.ndarray, st: dict[str, Any]) -> np.ndarray:
        if W is not None:
            return space.objective_rows_jacobian(th, sel["obj"])
        blocks = []
        for t, y, r in zip(space.targets, st["ys"], st["rms"], strict=True):
            k = np.arange(space.Ns)
            J = space.signal_jacobian(th, t.signal, k, np.full(k.size, t.channel)) / r
            if t.rms is None:
                col = st["xs"][t.signal][:, t.channel]
                G = np.zeros_like(st["xs"][t.signal])
                G[:, t.channel] = col / (space.Ns * r)
                J = J - np.outer(y / r, space.vjp(th, {t.signal: G}))
            blocks.append(np.sign(y)[:, None] * J)
        return np.vstack(blocks)

    def lim_jac(th: np.ndarray) -> np.ndarray:
        blocks, off = [], 0
        chosen = sel["lim"]
        for (li, kk, ch), sc in zip(lim_ids, scales, strict=True):
            lim = space.limits[li]
            on = chosen[(chosen >= off) & (chosen < off + kk.size)] - off
            off += kk.size
            if on.size:
                blocks.append(space.signal_jacobian(th, lim.signal, kk[on], ch[on], move=lim.move) * (lim.sign / sc))
        return np.vstack(blocks) if blocks else np.zeros((0, n))

    cache: dict[str, Any] = {}
    best = [st0["F"] if st0["viol"] <= feas else np.inf, theta0]

    def state(x: np.ndarray) -> dict[str, Any]:
        key = x.tobytes()
        if cache.get("key") != key:
            th = x[:n] * D
            st = _state(space, th, scales)
            cache.update(key=key, th=th, st=st)
            counts["f"] += 1
            if st["viol"] <= feas and st["F"] < best[0]:  # the best feasible point met
                best[0], best[1] = st["F"], th.copy()
        return cache["st"]

    def cons(x: np.ndarray) -> np.ndarray:
        st = state(x)
        tau = x[n]
        lim = np.concatenate([g.reshape(-1, order="F") for g in st["rows"]]) if st["rows"] else np.zeros(0)
        out = np.concatenate([tau - obj_rows(cache["th"], st), -lim[sel["lim"]] - margin])
        return np.where(np.isfinite(out), out, -1e6)

    def cons_jac(x: np.ndarray) -> np.ndarray:
        st = state(x)
        th = cache["th"]
        counts["j"] += 1
        Jo = obj_jac(th, st) * D[None, :]
        Jl = lim_jac(th) * D[None, :]
        top = np.hstack([-Jo, np.ones((Jo.shape[0], 1))])
        bot = np.hstack([-Jl, np.zeros((Jl.shape[0], 1))])
        return np.vstack([top, bot])

    tau0 = st0["F"] if np.isfinite(st0["F"]) else 1.0
    x0 = np.concatenate([theta0 / D, [tau0]])
    lo = np.concatenate([space.lb / D, [W.eps if W is not None else 0.0]])
    hi = np.concatenate([space.ub / D, [np.inf]])
    bounds = [(a if np.isfinite(a) else None, b if np.isfinite(b) else None) for a, b in zip(lo, hi, strict=True)]
    nit = 0
    left = o["slsqp_maxiter"]
    for _restart in range(o["slsqp_restarts"] + 1):  # a restart drops SLSQP's BFGS matrix (it stalls on a
        before = best[0]                             # min-max whose active rows keep changing)
        select(state(x0))
        res = minimize(lambda x: x[n], x0, jac=lambda x: np.eye(n + 1)[n], method="SLSQP", bounds=bounds,
                       constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                       options={"maxiter": left, "ftol": 1e-10})
        state(np.asarray(res.x, dtype=float))
        nit += int(res.nit)
        left -= int(res.nit)
        if res.success or left <= 0 or not np.isfinite(best[0]) or best[0] > before * (1 - 1e-3):
            break
        x0 = np.concatenate([best[1] / D, [best[0]]])
    out = best[1]
    better = np.isfinite(best[0]) and (best[0] < st0["F"] or st0["viol"] > feas)
    return out, {"lp_iterations": nit, "steps": nit, "rows": int(cons(res.x).size),
                 "radius": 0.0, "objective": [st0["F"], best[0]], "converged": bool(res.success) and better,
                 "message": str(res.message), "evaluations": counts["f"], "jacobians": counts["j"]}


class ReducedALBackend(Backend):
    """Min-max crest factors (or peaks) with move and amplitude limits, in the reduced space of the phases:
    an lp (or log-sum-exp) continuation under an augmented Lagrangian, inner L-BFGS-B (see the module notes)."""

    name = "reduced-al"
    accepts_text = ("a min-max objective (crest factor or peak) or a Weyl discrepancy of one multisine with free "
                    "phases through the blocks the reduced space covers (LinearSteadyState, Gain, ClosedLoop, "
                    "FromRest, LoopFromRest, leading-cycle NARX/ARX and periodic ARX predictors), with move and "
                    "amplitude limits")
    requires = ("scipy",)

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        try:
            ReducedSpace(formulation)
        except InputError as exc:
            return False, str(exc)
        return True, ""

    def check_options(self, options: dict[str, Any]) -> None:
        check_reduced_al_options(dict(options))

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        return reduced_solution(
            formulation, x0, options, ReducedSpace, reduced_al,
            lambda status, stats: f"reduced-al: {status}, largest relative violation {stats['violation']:.3g} "
                                  f"after {stats['outer']} outer iterations")


def reduced_solution(formulation: Formulation, x0: dict[str, np.ndarray], options: dict[str, Any],
                     space_of: Any, method: Any, message: Any) -> RawSolution:
    """One start of a reduced-space backend as the registry's :class:`~crident.solvers.base.RawSolution`.

    Parameters
    ----------
    formulation, x0, options
        As :meth:`~crident.solvers.base.Backend.solve_once` receives them.
    space_of : callable
        ``space_of(formulation) -> ReducedSpace`` (its time is reported as the compile time).
    method : callable
        ``method(space, theta0, options) -> (theta, status, stats)``, ``stats`` holding ``"iterations"``.
    message : callable
        ``message(status, stats) -> str``, the solver's one-line account.
    """
    t0 = time.perf_counter()
    space = space_of(formulation)
    compile_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    theta, status, stats = method(space, space.theta(x0), options)
    values = space.values(theta)
    if not np.all(np.isfinite(theta)):
        status = "failed"
    else:  # the epigraph variable and any lifted samples from their initialisers at the design
        formulation.build(_numpy_ops(), values=values, rng=np.random.default_rng(0))
    secs = time.perf_counter() - t1
    return RawSolution(values=values, status=status, iterations=int(stats["iterations"]), seconds=secs,
                       message=message(status, stats), stats=stats, compile_seconds=compile_s)


def _numpy_ops() -> Any:
    from crident.formulations.algebra import NumpyOps

    return NumpyOps()
