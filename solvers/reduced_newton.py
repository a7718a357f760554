"""The ``reduced-newton`` backend: min-max designs by sequential QP with the Lagrangian's full second-order model.

Where ``reduced-sqp`` (:mod:`crident.solvers.reduced_sqp`) takes the exactly diagonal phase Hessian of a
min-max over line-form samples with constant power, this backend covers what that diagonal does not:

* crest factors whose rms depends on the variables (free snow amplitudes: Table 3's closed-loop design), the
  rows ``|x_t(k)| / rms_t(theta)``;
* the Weyl rows of a :class:`~crident.formulations.WeylDiscrepancy` objective (smooth sums of the outputs), read
  through the time-domain stages of :mod:`crident.solvers.reduced_blocks` (``FromRest``, a leading-cycle NARX).

The variables are ``theta`` (the phases and free scales of :class:`~crident.solvers.reduced.ReducedSpace`) and
the epigraph level ``tau``: minimise ``tau`` subject to every objective row ``c_i(theta) <= tau`` (``tau >= eps``
for a Weyl objective), the move and amplitude limit rows ``g_j(theta) <= 0`` (normalised by their bounds) and
the scales' bounds.  Each iteration:

1. *rows*: the objective rows near the top (the local maxima of each target within ``select`` of the crest
   factor with a neighbour, or the Weyl rows above ``(1 - rows_select) F``), the limit rows' local maxima within
   ``select`` of their bounds with a neighbour, and every row active in the last QP;
2. *second-order model*: the Hessian of the Lagrangian ``sum_i lam_i c_i + sum_j mu_j g_j`` (the last QP's
   multipliers) as ``sum_s J_s' S_s J_s + line_hessian(weights)``: ``S_s`` the Hessian of the Lagrangian in the
   samples of a signal (per sample ``p x p`` for the Weyl rows; rank two and a multiple of the identity for a
   crest factor with variable rms), ``J_s`` the signal's sample Jacobian (one batched adjoint pass), and
   :meth:`ReducedSpace.line_hessian` the samples' own curvature in ``theta`` (block diagonal over the lines).
   Exact for line-form signals and linear stages; through a NARX recursion the recursion's curvature is left out
   (Gauss-Newton).  It is made positive definite by its eigenvalues (``|lambda|``, floored at ``floor`` times
   the largest);
3. *QP*: in the step ``d`` itself (``region="box"``, the default) the convexified Hessian as the QP's dense
   Hessian and the trust region ``|d_i| <= radius D_i`` (``D_i`` 1 rad for a phase, the start's largest scale
   for Weyl-start scales, :func:`crident.solvers.reduced_al._variable_scaling`) together with the variables'
   bounds as bounds on ``d``; or (``region="metric"``) in the variables ``w = Lambda^(1/2) V' d`` of the
   eigen-decomposition, the model ``|w|^2 / 2`` and the box ``|w| <= radius`` a trust region in the Hessian's
   metric, the scales' bounds as rows.  A metric box lets the step run far along flat directions, where
   limit rows the model does not see curve: measured on Table 3 and the Weyl designs, the trial points then
   broke the limits at every radius and the steps shrank to nothing.  The linearised rows and an elastic slack
   on the limits (``rho s``), solved by the dense interior point :func:`crident.solvers.reduced_sqp.dense_qp`;
4. *globalisation*: an Armijo backtracking line search on the exact merit ``F + rho max(0, max_j g_j)`` over
   every row; the radius doubles after a full step at the boundary and shrinks after short or failed ones.

It stops when the QP predicts a decrease below ``tol`` (relative) or after ``max_iter`` iterations; the design
returned is the best feasible iterate.  ``warm="al"`` (the default for Weyl rows through a NARX recursion, whose
seeded starts put every point near the box's centre) first runs a short augmented-Lagrangian continuation of
:func:`crident.solvers.reduced_al.reduced_al` (no polish).  A failed full step gets one second-order correction
(the rows' values at the trial point, the same model) before the backtracking; the penalty ``rho`` rises above
the limits' multipliers.  The status is ``"optimal"`` when it converged at the
design returned within ``feasibility_tol`` of every limit, ``"acceptable"`` when the design meets the limits on
the iteration limit, ``"infeasible"`` otherwise; the registry verifies the design as every backend's.

Covered: every model :class:`~crident.solvers.reduced.ReducedSpace` takes whose objective is one min-max
(``aggregate="max"``) of targets or a Weyl objective; a crest-factor target must be a line-form signal or come
from a linear stage when its rms is variable (refused naming the block otherwise).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.reduced import ReducedSpace

from crident import interrupt
from crident.errors import InputError, require_bool, require_choice, require_finite, require_int

__all__ = ["DEFAULTS", "ReducedNewtonBackend", "check_reduced_newton_options", "lagrangian_hessian",
           "newton_space", "reduced_newton"]

DEFAULTS: dict[str, Any] = {
    "max_iter": 300,
    "tol": 1e-9,
    "feasibility_tol": 1e-6,
    "margin": 1e-6,
    "select": 0.05,
    "select_all": 0.01,
    "rows_select": 1.0,
    "penalty": 10.0,
    "adapt_penalty": True,
    "penalty_max": 20.0,
    "soc": True,
    "radius": 1.0,
    "radius_max": 1e4,
    "floor": 1e-4,
    "convexify": "auto",
    "region": "box",
    "qp_tol": 1e-9,
    "qp_max_iter": 100,
    "restore_iter": 30,
    "stall": 60,
    "warm": "auto",
    "warm_schedule": (8, 16),
    "warm_beta": (30.0, 100.0, 300.0),
    "warm_iter": 100,
}
"""The options the backend starts from (a user's options override them)."""


def check_reduced_newton_options(options: dict[str, Any]) -> dict[str, Any]:
    """The backend's options merged over :data:`DEFAULTS`, each checked (an :class:`~crident.errors.InputError`
    names an unknown option or a bad value).

    ``max_iter`` (SQP iterations), ``tol`` (stop when the QP's predicted decrease of the merit is below ``tol``
    times ``max(1, F)``), ``feasibility_tol`` (largest violation relative to a row's bound accepted as
    feasible), ``margin`` (the QP's limit rows tightened by it, relative), ``select`` / ``select_all`` (local
    maxima within ``select`` of the peak or a bound, every row within ``select_all``), ``rows_select`` (Weyl rows
    above ``(1 - rows_select)`` times the largest), ``penalty`` (the merit's ``rho``), ``radius`` /
    ``radius_max`` (the trust region's half-width), ``region`` (``"box"``: a box on the step in the variables'
    units; ``"metric"``: a box in the Hessian's eigen-coordinates), ``floor`` (smallest eigenvalue kept, relative to
    the largest), ``convexify`` (``"abs"``: eigenvalues reflected, ``"clip"``: negative ones raised to the floor,
    ``"shift"``: ``H + sigma I``; ``"auto"``: clip; with the box region Table 3 from seeds 0, 1, 2
    ended at 1.3488, 1.3595, 1.3553 with clip and 1.3715, 1.3547, 1.3848 with abs), ``qp_tol`` /
    ``qp_max_iter`` (the interior point), ``restore_iter`` (iterations of a restoration with ``rho`` a hundred
    times larger when the last iterate lies below the best feasible one outside a limit), ``stall`` (stop after
    that many accepted steps without a better feasible point, counting an infeasible iterate only when its
    objective rose), ``soc`` (a second-order correction when a full step
    fails the line search), ``adapt_penalty`` (raise ``rho`` above 1.5 times the limits' multipliers, or
    tenfold while the QP keeps a violation inside its trust region, up to ``penalty_max``; 20: a larger cap
    made the merit a feasibility measure whose steps shrank to nothing near curved limits, Table 3 from seed 0
    ended at 1.413 with 1e3 and 1.349 with 20),
    ``warm`` (``"none"``, ``"al"``; ``"auto"``: ``"al"`` for a Weyl objective through a NARX recursion, whose
    second-order model leaves the recursion's curvature out; with an exact model the warm start cost more than
    it gave: Model0's Weyl design at Ns = 210 reached t/N 0.043 in 20 s without it, 0.165 in 26 s with it, while
    Table 13's NARX designs reached 0.034 / 0.044 with it and 0.051 / 0.050 without), ``warm_schedule`` (the warm
    start's lp exponents), ``warm_beta`` (its log-sum-exp ``beta`` for Weyl rows) and ``warm_iter`` (its
    L-BFGS-B iterations per outer iteration).
    """
    unknown = sorted(set(options) - set(DEFAULTS))
    if unknown:
        raise InputError(f"reduced-newton options {unknown} are unknown; known: {sorted(DEFAULTS)}")
    o = {**DEFAULTS, **options}
    for k in ("max_iter", "qp_max_iter", "warm_iter", "stall"):
        o[k] = require_int(f"reduced-newton option {k!r}", o[k], 1)
    o["restore_iter"] = require_int("reduced-newton option 'restore_iter'", o["restore_iter"], 0)
    for k in ("tol", "feasibility_tol", "select", "rows_select", "penalty", "penalty_max", "radius", "radius_max",
              "floor", "qp_tol"):
        o[k] = require_finite(f"reduced-newton option {k!r}", o[k], positive=True)
    for k in ("margin", "select_all"):
        o[k] = require_finite(f"reduced-newton option {k!r}", o[k], nonnegative=True)
    for k in ("soc", "adapt_penalty"):
        o[k] = require_bool(f"reduced-newton option {k!r}", o[k])
    o["convexify"] = require_choice("reduced-newton option 'convexify'", o["convexify"],
                                    ("auto", "abs", "clip", "shift"))
    o["region"] = require_choice("reduced-newton option 'region'", o["region"], ("metric", "box"))
    o["warm"] = require_choice("reduced-newton option 'warm'", o["warm"], ("auto", "none", "al"))
    bs = o["warm_beta"]
    if isinstance(bs, (str, bytes)) or not hasattr(bs, "__len__") or len(bs) == 0:
        raise InputError(f"reduced-newton option 'warm_beta' must be a non-empty sequence of numbers, got {bs!r}")
    o["warm_beta"] = tuple(require_finite(f"reduced-newton option 'warm_beta'[{i}]", v, positive=True)
                           for i, v in enumerate(bs))
    ws = o["warm_schedule"]
    if isinstance(ws, (str, bytes)) or not hasattr(ws, "__len__") or len(ws) == 0:
        raise InputError(f"reduced-newton option 'warm_schedule' must be a non-empty sequence of numbers, got {ws!r}")
    o["warm_schedule"] = tuple(require_finite(f"reduced-newton option 'warm_schedule'[{i}]", v, positive=True)
                               for i, v in enumerate(ws))
    return o


def newton_space(formulation: Formulation) -> ReducedSpace:
    """The :class:`ReducedSpace` of ``formulation`` when ``reduced-newton`` covers it (module notes); else an
    :class:`~crident.errors.InputError` naming the block and the rule."""
    space = ReducedSpace(formulation)
    if space.rows_objective is None:
        if space.aggregate != "max":
            raise InputError(f"reduced-newton takes one min-max (aggregate 'max'); objective block "
                             f"{space.objective_block.name!r} has aggregate {space.aggregate!r}")
        lin_stage = {s for st in space.stages if st.second_order for s in st.publishes}
        for t in space.targets:
            if t.rms is None and t.signal not in space.signals and t.signal not in lin_stage:
                st = next(st for st in space.stages if t.signal in st.publishes)
                raise InputError(f"reduced-newton: objective block {space.objective_block.name!r} takes the crest "
                                 f"factor of {t.signal!r}, published by block {st.block.name!r} "
                                 f"({type(st.block).__name__}), a nonlinear recursion: its rms has no second-order "
                                 "model here (use reduced-al)")
    return space


# ------------------------------------------------------------------------------------------ the rows
class _Rows:
    """The objective rows and the normalised limit rows of a space at one ``theta``."""

    def __init__(self, space: ReducedSpace, theta: np.ndarray, scales: list[float], keep_rows: np.ndarray | None
                 ) -> None:
        self.theta = theta
        with np.errstate(all="ignore"):
            xs = space.samples(theta)
        self.xs = xs
        W = space.rows_objective
        if W is not None:
            h = np.asarray(W.values(xs[W.signal]))
            self.c = h if keep_rows is None else h[keep_rows]
            self.F = max(W.eps, float(np.max(self.c)))
            self.rms: list[float] = []
        else:
            self.rms = [float(t.rms) if t.rms is not None else float(np.sqrt(np.mean(xs[t.signal][:, t.channel] ** 2)))
                        for t in space.targets]
            self.ys = [xs[t.signal][:, t.channel] / r for t, r in zip(space.targets, self.rms, strict=True)]
            self.c = np.concatenate([np.abs(y) for y in self.ys])
            self.F = float(np.max(self.c))
        self.g = [np.asarray(lim.rows(xs[lim.signal])) / sc for lim, sc in zip(space.limits, scales, strict=True)]
        self.viol = max((float(np.max(g, initial=0.0)) for g in self.g), default=0.0)
        if not (np.isfinite(self.F) and np.isfinite(self.viol)):
            self.F, self.viol = np.inf, np.inf

    def merit(self, rho: float) -> float:
        return self.F + rho * self.viol


def _local_max(v: np.ndarray) -> np.ndarray:
    """Periodic local maxima along axis 0."""
    return (v >= np.roll(v, 1, axis=0)) & (v >= np.roll(v, -1, axis=0))


def _with_neighbour(mask: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``mask`` and, for each of its samples, the larger of its two neighbours (where a discrete peak moves)."""
    left, right = np.roll(v, 1, axis=0), np.roll(v, -1, axis=0)
    return mask | np.roll(mask & (left >= right), -1, axis=0) | np.roll(mask & (right > left), 1, axis=0)


def _distinct_rows(space: ReducedSpace, theta: np.ndarray) -> np.ndarray | None:
    """Indices of the Weyl rows with distinct values at two points (over the symmetric set of vectors each
    ``+-l`` pair's rows are equal): one of each equal set, ``None`` when every row is distinct."""
    W = space.rows_objective
    rng = np.random.default_rng(0)
    th2 = np.asarray(theta, dtype=float) + 0.1 * rng.standard_normal(space.n)
    th2 = np.clip(th2, space.lb, space.ub)
    with np.errstate(all="ignore"):
        h1 = np.asarray(W.values(space.samples(theta)[W.signal]))
        h2 = np.asarray(W.values(space.samples(th2)[W.signal]))
    key = np.round(np.stack([h1, h2], axis=1), 12)
    _u, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    return None if first.size == h1.size else first


# ------------------------------------------------------------------------------------------ derivatives
def _target_jacobians(space: ReducedSpace, theta: np.ndarray, pt: _Rows) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per crest-factor target ``(J_x, grad r)``: the sample Jacobian of its column ``(Ns, n)`` and the
    gradient of its rms ``(n,)`` (zero when the rms is a constant of the model)."""
    out = []
    k = np.arange(space.Ns)
    for t, r in zip(space.targets, pt.rms, strict=True):
        J = space.signal_jacobian(theta, t.signal, k, np.full(k.size, t.channel))
        x = pt.xs[t.signal][:, t.channel]
        gr = np.zeros(space.n) if t.rms is not None else J.T @ x / (space.Ns * r)
        out.append((J, gr))
    return out


def _weyl_jacobian(space: ReducedSpace, theta: np.ndarray) -> np.ndarray:
    """The Weyl points' sample Jacobian ``(Ns, p, n)`` (one batched adjoint pass)."""
    W = space.rows_objective
    p = space.widths[W.signal]
    k = np.repeat(np.arange(space.Ns), p)
    c = np.tile(np.arange(p), space.Ns)
    return space.signal_jacobian(theta, W.signal, k, c).reshape(space.Ns, p, space.n)


def lagrangian_hessian(space: ReducedSpace, theta: np.ndarray, obj_weights: np.ndarray,
                       limit_weights: list[np.ndarray], scales: list[float] | None = None,
                       jacobians: Any = None) -> np.ndarray:
    """The Hessian in ``theta`` of the Lagrangian ``sum_i w_i c_i(theta) + sum_j v_j g_j(theta)`` of the model's
    objective rows ``c`` (every target sample ``|x_t(k)| / rms_t``, target by target, with the sign of the sample
    at ``theta``; or the Weyl rows of :meth:`ReducedSpace.objective_rows`) and its normalised limit rows ``g``
    (:class:`~crident.solvers.reduced.LimitRows` divided by ``scales``), ``(n, n)``.

    ``sum_s J_s' S_s J_s`` (``S_s`` the Lagrangian's Hessian in the samples of signal ``s``) plus
    :meth:`ReducedSpace.line_hessian` of the Lagrangian's gradient in the samples: exact for line-form signals and
    linear stages; through a NARX recursion the recursion's own curvature is left out (Gauss-Newton).

    Parameters
    ----------
    space : ReducedSpace
    theta : numpy.ndarray, shape (space.n,)
    obj_weights : numpy.ndarray
        One weight per objective row (``Ns`` per target in target order, or ``n_rows`` Weyl rows).
    limit_weights : list of numpy.ndarray
        Per limit family, its rows' weights ``(Ns, channels)``.
    scales : list of float, optional
        The rows' normalisation per family (1 when omitted).
    jacobians : optional
        The sample Jacobians at ``theta`` when already computed (:func:`_target_jacobians` or
        :func:`_weyl_jacobian`).
    """
    th = np.asarray(theta, dtype=float)
    scales = scales if scales is not None else [1.0] * len(space.limits)
    w = np.asarray(obj_weights, dtype=float).reshape(-1)
    N, n = space.Ns, space.n
    xs = space.samples(th)
    G: dict[str, np.ndarray] = {}

    def add(sig: str, arr: np.ndarray) -> None:
        G[sig] = arr if sig not in G else G[sig] + arr

    C = np.zeros((n, n))
    W = space.rows_objective
    if W is not None:
        y = xs[W.signal]
        if np.any(w):
            add(W.signal, np.asarray(W.adjoint(y, w)))
            Jy = jacobians if jacobians is not None else _weyl_jacobian(space, th)
            wc, ws = W._split(w)
            ang = y @ W.K + W.offset
            om = wc[None, :] * np.cos(ang) + ws[None, :] * np.sin(ang)  # (N, nW)
            D = -np.einsum("kj,aj,bj->kab", om, W.K, W.K) / N  # (N, p, p)
            C += np.einsum("kan,kab,kbm->nm", Jy, D, Jy, optimize=True)
    else:
        rms = [float(t.rms) if t.rms is not None else float(np.sqrt(np.mean(xs[t.signal][:, t.channel] ** 2)))
               for t in space.targets]
        jac = jacobians
        for i, (t, r) in enumerate(zip(space.targets, rms, strict=True)):
            wt = w[i * N:(i + 1) * N]
            if not np.any(wt):
                continue
            x = xs[t.signal][:, t.channel]
            ws_ = wt * np.where(x >= 0, 1.0, -1.0)
            gx = np.zeros((N, space.widths[t.signal]))
            if t.rms is not None:
                gx[:, t.channel] = ws_ / r
            else:
                A = float(ws_ @ x)
                gx[:, t.channel] = ws_ / r - A * x / (N * r ** 3)
                if jac is None:
                    jac = _target_jacobians(space, th, _Rows(space, th, scales, None))
                J = jac[i][0]
                a, b = J.T @ ws_, J.T @ x
                C += -(np.outer(a, b) + np.outer(b, a)) / (N * r ** 3) - (A / (N * r ** 3)) * (J.T @ J) \
                    + 3.0 * A * np.outer(b, b) / (N * N * r ** 5)
            add(t.signal, gx)
    for lim, sc, v in zip(space.limits, scales, limit_weights, strict=True):
        v = np.asarray(v, dtype=float)
        if np.any(v):
            add(lim.signal, np.asarray(lim.adjoint(v / sc, space.widths[lim.signal])))
    return C + space.line_hessian(th, G)


# ------------------------------------------------------------------------------------------ the SQP
def reduced_newton(space: ReducedSpace, theta0: np.ndarray, options: dict[str, Any] | None = None
                   ) -> tuple[np.ndarray, str, dict[str, Any]]:
    """The sequential-QP solve with the full second-order model (module notes).

    Parameters
    ----------
    space : ReducedSpace
        The evaluator (:func:`newton_space`).
    theta0 : numpy.ndarray, shape (space.n,)
        The start (phases in rad, then free scales).
    options : dict, optional
        See :func:`check_reduced_newton_options`.

    Returns
    -------
    theta : numpy.ndarray
        The best feasible iterate (the last one when none is feasible).
    status : str
        ``"optimal"``, ``"acceptable"`` or ``"infeasible"``.
    stats : dict
        ``iterations``, ``qp_iterations``, ``rows`` (largest QP), ``objective`` (history of ``F``), ``violation``
        (final, relative), ``predicted`` (last predicted decrease), ``converged``, ``seconds_qp``,
        ``seconds_hessian``, ``soc`` / ``soc_accepted`` (second-order corrections tried / taken), ``penalty`` (the
        final ``rho``), ``trace`` (per iteration: ``F``, violation, predicted decrease, step length (0: rejected),
        radius, objective rows and all rows of the QP, the step's largest component in the trust region's units),
        ``warm`` (the warm start's statistics when any).
    """
    from crident.solvers.reduced_al import _row_scales, _variable_scaling
    from crident.solvers.reduced_sqp import dense_qp

    o = check_reduced_newton_options(dict(options or {}))
    theta = np.asarray(theta0, dtype=float).reshape(-1).copy()
    if theta.shape != (space.n,) or not np.all(np.isfinite(theta)):
        raise InputError(f"theta0 must be {space.n} finite values, got shape {theta.shape}")
    theta = np.clip(theta, space.lb, space.ub)
    stats: dict[str, Any] = {}
    W = space.rows_objective
    if o["warm"] == "auto":  # a Weyl start through a NARX recursion (a Gauss-Newton model): the log-sum-exp
        o["warm"] = "al" if W is not None and not space.exact_hvp else "none"  # continuation first
    if o["convexify"] == "auto":
        o["convexify"] = "clip"
    if o["warm"] == "al":
        from crident.solvers.reduced_al import reduced_al

        key = "beta_schedule" if W is not None else "p_schedule"
        sched = o["warm_beta"] if W is not None else tuple(int(v) for v in o["warm_schedule"])
        theta, _st, wst = reduced_al(space, theta, {key: sched, "inner_maxiter": o["warm_iter"], "max_outer": 3,
                                                    "polish": "none", "feasibility_tol": 1e-3})
        stats["warm"] = {k: wst[k] for k in ("iterations", "evaluations", "outer", "violation")}
    n = space.n
    scales = _row_scales(space)
    unit = _variable_scaling(space, theta, True)  # the box trust region's unit per variable (1 rad; a scale's size)
    rows_kept = _distinct_rows(space, theta) if W is not None else None
    n_obj = (W.n_rows if rows_kept is None else rows_kept.size) if W is not None else space.Ns * len(space.targets)
    rho, margin, feas = o["penalty"], o["margin"], o["feasibility_tol"]
    radius = o["radius"]
    tau_lo = W.eps if W is not None else -np.inf
    bounded = np.flatnonzero(np.isfinite(space.lb) | np.isfinite(space.ub))
    pt = _Rows(space, theta, scales, rows_kept)
    best = (pt.F, theta.copy()) if pt.viol <= feas else (np.inf, theta.copy())
    lam_obj = np.zeros(n_obj)
    lam_lim = [np.zeros_like(g) for g in pt.g]
    keep_obj = np.zeros(n_obj, bool)
    keep_lim = [np.zeros(g.shape, bool) for g in pt.g]
    hist = [pt.F]
    qp_its = maxrows = total = 0
    converged = False
    pred = np.inf
    t_qp = t_h = 0.0
    since_best = 0
    socs = socs_ok = 0
    trace: list[tuple[float, ...]] = []
    fails = {"qp": 0, "model": 0}
    for phase, n_iter in ((0, o["max_iter"]), (1, o["restore_iter"])):
        if phase == 1:
            if pt.viol <= feas or not pt.F < best[0] or not n_iter:
                break
            rho *= 100.0
            converged = False
        for _ in range(n_iter):
            total += 1
            interrupt.check("reduced-newton solve")
            theta = pt.theta
            t1 = time.process_time()
            # ---- objective rows near the top and their Jacobian
            if W is not None:
                Jy = _weyl_jacobian(space, theta)
                pick = (pt.c >= (1.0 - o["rows_select"]) * pt.F) | (pt.c >= pt.F * (1.0 - o["select_all"])) | keep_obj
                io = np.flatnonzero(pick)
                full_rows = io if rows_kept is None else rows_kept[io]
                Gy = W.jacobian(pt.xs[W.signal], full_rows)  # (R, N, p)
                Jo = np.einsum("rkp,kpn->rn", Gy, Jy, optimize=True)
                jac: Any = Jy
            else:
                tj = _target_jacobians(space, theta, pt)
                jac = tj
                picks = []
                blocks = []
                for ti, (y, (J, gr), r) in enumerate(zip(pt.ys, tj, pt.rms, strict=True)):
                    a = np.abs(y)
                    sel = _with_neighbour((a >= pt.F * (1.0 - o["select"])) & _local_max(a), a)
                    sel |= (a >= pt.F * (1.0 - o["select_all"])) | keep_obj[ti * space.Ns:(ti + 1) * space.Ns]
                    k = np.flatnonzero(sel)
                    sg = np.where(y[k] >= 0, 1.0, -1.0)
                    blocks.append(sg[:, None] * (J[k] / r - np.outer(y[k], gr) / r))
                    picks.append(k + ti * space.Ns)
                io = np.concatenate(picks)
                Jo = np.vstack(blocks)
            # ---- limit rows near their bounds
            lim_ids, lim_blocks, lim_b = [], [], []
            for li, (lim, g, sc) in enumerate(zip(space.limits, pt.g, scales, strict=True)):
                sel = _with_neighbour((g >= -o["select"]) & _local_max(g), g) | (g >= -o["select_all"]) | keep_lim[li]
                kk, jj = np.nonzero(sel)
                if not kk.size:
                    continue
                ch = np.asarray(lim.channels)[jj]
                lim_blocks.append(space.signal_jacobian(theta, lim.signal, kk, ch, move=lim.move) * (lim.sign / sc))
                lim_ids.append((li, kk, jj))
                lim_b.append(-g[kk, jj] - margin)
            # ---- the second-order model, made positive definite
            Hs = lagrangian_hessian(space, theta, _expand(lam_obj, rows_kept, W), lam_lim, scales, jac)
            Hs = 0.5 * (Hs + Hs.T)
            ev, V = np.linalg.eigh(Hs)
            top = float(np.max(np.abs(ev))) if ev.size else 0.0
            if not top > 0:  # no multipliers yet: the Gauss-Newton metric of the objective rows
                M = Jo.T @ Jo / max(Jo.shape[0], 1)
                ev, V = np.linalg.eigh(0.5 * (M + M.T))
                top = max(float(np.max(np.abs(ev))), 1e-12)
            if o["convexify"] == "shift":  # H + sigma I, sigma just above the most negative eigenvalue
                lam_ = ev + max(0.0, -float(ev[0])) + o["floor"] * top
            else:
                lam_ = np.maximum(np.abs(ev) if o["convexify"] == "abs" else ev, o["floor"] * top)
            box = o["region"] == "box"
            T = np.eye(n) if box else V / np.sqrt(lam_)[None, :]
            t_h += time.process_time() - t1
            # ---- the QP in w = Lambda^(1/2) V' d (or in d itself, in a box of half-width radius)
            Ao = np.hstack([Jo @ T, -np.ones((io.size, 1)), np.zeros((io.size, 1))])
            bo = -pt.c[io]
            parts_a, parts_b = [Ao], [bo]
            if lim_blocks:
                Al = np.vstack(lim_blocks) @ T
                parts_a.append(np.hstack([Al, np.zeros((Al.shape[0], 1)), -np.ones((Al.shape[0], 1))]))
                parts_b.append(np.concatenate(lim_b))
            if bounded.size and not box:
                Tb = T[bounded]
                zb = np.zeros((bounded.size, 2))
                ub_r, lb_r = space.ub[bounded] - theta[bounded], theta[bounded] - space.lb[bounded]
                fin_u, fin_l = np.isfinite(ub_r), np.isfinite(lb_r)
                parts_a += [np.hstack([Tb, zb])[fin_u], np.hstack([-Tb, zb])[fin_l]]
                parts_b += [ub_r[fin_u], lb_r[fin_l]]
            A = np.vstack(parts_a)
            b = np.concatenate(parts_b)
            maxrows = max(maxrows, A.shape[0])
            cost = np.zeros(n + 2)
            cost[n], cost[n + 1] = 1.0, rho
            if box:  # the convexified Hessian itself, the trust region and the variables' bounds as bounds on d
                h = np.zeros((n + 2, n + 2))
                h[:n, :n] = (V * lam_[None, :]) @ V.T
                lo = np.concatenate([np.maximum(-radius * unit, space.lb - theta), [tau_lo, 0.0]])
                hi = np.concatenate([np.minimum(radius * unit, space.ub - theta), [np.inf, np.inf]])
            else:
                h = np.concatenate([np.ones(n), [0.0, 0.0]])
                lo = np.concatenate([np.full(n, -radius), [tau_lo, 0.0]])
                hi = np.concatenate([np.full(n, radius), [np.inf, np.inf]])
            t1 = time.process_time()
            x, z, qst, qn = dense_qp(h, cost, A, b, lo, hi, tol=o["qp_tol"], max_iter=o["qp_max_iter"])
            t_qp += time.process_time() - t1
            qp_its += qn
            bad = qst == "failed" or not np.all(np.isfinite(x))
            if not bad and qst != "optimal":  # an unfinished interior point: its point if it meets the QP's rows
                bad = float(np.max(A @ x - b, initial=0.0)) > 1e-6 * (1.0 + float(np.max(np.abs(b), initial=0.0)))
            if bad:
                fails["qp"] += 1
                radius *= 0.25
                if radius < 1e-12:
                    break
                continue
            d = T @ x[:n]
            tau, s_ = float(x[n]), float(x[n + 1])
            # ---- multipliers and the rows to keep
            zo = z[: io.size]
            lam_obj = np.zeros(n_obj)
            lam_obj[io] = zo
            slack = b - A @ x
            keep_obj = np.zeros(n_obj, bool)
            keep_obj[io[zo > slack[: io.size]]] = True
            lam_lim = [np.zeros_like(g) for g in pt.g]
            keep_lim = [np.zeros(g.shape, bool) for g in pt.g]
            pos = io.size
            for li, kk, jj in lim_ids:
                zl = z[pos: pos + kk.size]
                on = zl > slack[pos: pos + kk.size]
                pos += kk.size
                lam_lim[li][kk, jj] = zl
                keep_lim[li][kk[on], jj[on]] = True
            # ---- the exact penalty above the limits' multipliers (l1 norm), never lowered
            if o["adapt_penalty"] and s_ <= 1e-9:  # (with the elastic slack on, the multipliers sum to rho)
                rho = min(max(rho, 1.5 * float(np.sum(z[io.size: pos]))), max(o["penalty_max"], rho))
            elif (o["adapt_penalty"] and pt.viol > feas and 10.0 * rho <= o["penalty_max"]
                  and float(np.max(np.abs(x[:n] / (unit if box else 1.0)))) < 0.9 * radius):
                # the QP keeps a violation it could remove
                rho *= 10.0
                continue
            # ---- predicted decrease and the line search on the merit
            m0 = pt.merit(rho)
            lin_pred = m0 - (tau + rho * s_)
            pred = lin_pred
            if -1e-6 * max(1.0, pt.F) <= lin_pred <= o["tol"] * max(1.0, pt.F):  # (to the QP's accuracy)
                converged = True
                break
            if not lin_pred > 0:  # a QP that did not solve to a descent model
                fails["model"] += 1
                radius = max(0.25 * radius, 1e-12)
                continue
            alpha, accepted = 1.0, False
            cand = _Rows(space, np.clip(theta + d, space.lb, space.ub), scales, rows_kept)
            if cand.merit(rho) <= m0 - 1e-4 * lin_pred:
                accepted = True
            elif o["soc"]:  # a second-order correction: the rows' values at the trial point, the same model
                b2 = b.copy()
                b2[: io.size] = -(cand.c[io] - Jo @ d)
                pos = io.size
                for (li, kk, jj), Jl in zip(lim_ids, lim_blocks, strict=True):
                    b2[pos: pos + kk.size] = -(cand.g[li][kk, jj] - Jl @ d) - margin
                    pos += kk.size
                t1 = time.process_time()
                x2, _z2, qst2, qn2 = dense_qp(h, cost, A, b2, lo, hi, tol=o["qp_tol"], max_iter=o["qp_max_iter"])
                t_qp += time.process_time() - t1
                qp_its += qn2
                socs += 1
                if qst2 != "failed" and np.all(np.isfinite(x2)):
                    d2 = T @ x2[:n]
                    cand2 = _Rows(space, np.clip(theta + d2, space.lb, space.ub), scales, rows_kept)
                    if cand2.merit(rho) <= m0 - 1e-4 * lin_pred:
                        accepted, cand, d = True, cand2, d2
                        socs_ok += 1
            while not accepted and alpha >= 1e-4:
                alpha *= 0.5
                cand = _Rows(space, np.clip(theta + alpha * d, space.lb, space.ub), scales, rows_kept)
                if cand.merit(rho) <= m0 - 1e-4 * alpha * lin_pred:
                    accepted = True
            wmax = float(np.max(np.abs(x[:n] / unit))) if box else float(np.max(np.abs(x[:n])))
            trace.append((pt.F, pt.viol, float(lin_pred), alpha if accepted else 0.0, radius, int(io.size),
                          int(A.shape[0]), wmax))
            if not accepted:
                radius = max(0.25 * min(radius, wmax), 1e-12)
                if radius <= 1e-12:
                    break
                continue
            pt = cand
            # a stall: a feasible iterate no better than the best, or an infeasible one whose objective rose
            # (an infeasible iterate still lowering the objective on its way back to the limits is progress)
            if pt.viol <= feas or pt.F >= hist[-1]:
                since_best += 1
            hist.append(pt.F)
            if pt.viol <= feas and pt.F < best[0]:
                if pt.F < best[0] * (1.0 - 1e-6):
                    since_best = 0
                best = (pt.F, pt.theta.copy())
            if alpha == 1.0 and wmax >= 0.9 * radius:
                radius = min(2.0 * radius, o["radius_max"])
            elif alpha < 0.25:
                radius = max(0.5 * min(radius, wmax), 1e-12)
            if since_best >= o["stall"] and np.isfinite(best[0]):
                break
    out = best[1] if np.isfinite(best[0]) else pt.theta
    fin = _Rows(space, out, scales, rows_kept)
    if fin.viol > feas:
        status = "infeasible"
    else:
        status = "optimal" if converged and np.array_equal(out, pt.theta) else "acceptable"
    stats.update({"iterations": total, "qp_iterations": qp_its, "rows": maxrows, "objective": hist,
                  "violation": fin.viol, "predicted": float(pred), "converged": converged, "seconds_qp": t_qp,
                  "seconds_hessian": t_h, "radius": radius, "soc": socs, "soc_accepted": socs_ok, "penalty": rho,
                  "objective_rows": n_obj, "trace": trace, "failures": fails})
    return out, status, stats


def _expand(lam: np.ndarray, kept: np.ndarray | None, W: Any) -> np.ndarray:
    """The multipliers on every Weyl row (zero on the duplicates left out of the QP)."""
    if W is None or kept is None:
        return lam
    full = np.zeros(W.n_rows)
    full[kept] = lam
    return full


class ReducedNewtonBackend(Backend):
    """Min-max crest factors with variable power (free snow amplitudes) and Weyl designs through the time-domain
    stages, by sequential QP with the Lagrangian's full second-order model in the reduced space (module notes)."""

    name = "reduced-newton"
    accepts_text = ("one min-max objective (crest factor or peak) or a Weyl discrepancy of one multisine (free phases "
                    "and snow amplitudes) through the blocks the reduced space covers (LinearSteadyState, Gain, "
                    "ClosedLoop, FromRest, LoopFromRest, leading-cycle NARX/ARX and periodic ARX predictors), with "
                    "move and amplitude limits")
    requires = ("scipy",)
    native_solves = False

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        try:
            newton_space(formulation)
        except InputError as exc:
            return False, str(exc)
        return True, ""

    def check_options(self, options: dict[str, Any]) -> None:
        check_reduced_newton_options(dict(options))

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        from crident.solvers.reduced_al import reduced_solution

        return reduced_solution(
            formulation, x0, options, newton_space, reduced_newton,
            lambda status, stats: f"reduced-newton: {status} after {stats['iterations']} iterations, largest "
                                  f"relative violation {stats['violation']:.3g}, predicted decrease "
                                  f"{stats['predicted']:.3g}")
