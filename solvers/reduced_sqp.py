"""The ``reduced-sqp`` backend: the exact min-max crest factor with limits by sequential QP on the phases.

The variables are the multisine's phases ``phi`` and the epigraph level ``tau``: minimise ``tau`` subject to
the crest-factor rows ``sign(y_t(k)) y_t(k) <= tau`` (``y_t = x_t / rms_t``, every target of the min-max)
and the move and amplitude limit rows ``g(phi) <= 0`` of the model (:class:`~crident.solvers.reduced.LimitRows`,
normalised by their bounds).  Everything is evaluated in the reduced space
(:class:`~crident.solvers.reduced.ReducedSpace`: samples by one inverse FFT, nothing compiled or lifted).

Each iteration:

1. *rows*: only the samples near the active peaks enter the QP: the local maxima of ``|y_t(k)|`` within
   ``select`` (relative) of the largest crest factor and the local maxima of each limit row within ``select``
   of its bound, plus every sample within ``select_all`` of either, plus the rows whose multiplier was
   positive in the last QP, plus (``trial_rows="rejected"``, an option) the samples that the last
   iteration's full trial step raised above the QP's level or past a bound when the line search rejected it
   (their local maxima, widened as the others).  At ``Ns = 2048`` many rejected full steps fail on samples
   that the selection around the current peaks left out (seed 0, ``curvature="clip"``, iterations 27-55:
   the trial point's largest limit violation 3-25 times that of the QP's own rows on most of them); with
   those samples in the next QP the SQP took 96 / 60 / 55 / 45 / 57 iterations on seeds 0-4 instead of
   177 / 56 / 79 / 67 / 80 (crest factors 0.2 % below to 0.8 % above), and at ``Ns = 916`` 37 / 42 / 99
   instead of 51 / 37 / 91 (crest factors within 0.02 %, ``benchmarks/results_reduced.md``) -- measured with
   the earlier warm start.  With the warm start below the two are level (``Ns = 2048``, seeds 0-7: 12.9-20.2 s
   without, 14.0-20.8 s with; ``Ns = 916``: 3.4-5.2 s and 3.7-5.0 s; crest factors within 0.1 %), and on a small
   model (``Ns = 120``) the option's path ended on the restoration limit short of a first-order point, so the
   default is ``"none"``.  The rows are re-selected every iteration; the merit below reads every sample.
2. *curvature*: with free phases and linear blocks every sample is a sum of terms of one phase each, so the
   Hessian of the Lagrangian ``sum_i lam_i row_i`` (the last QP's multipliers) is diagonal and costs one FFT
   (:meth:`ReducedSpace.phase_hessian_diagonal`); the QP takes ``|diag| + damping`` (convex: the negative
   curvature flipped, ``curvature="abs"``).  Most of that curvature is negative (at ``Ns = 916``, seed 0:
   about half the entries, 94-97 % of ``sum |diag|`` from the seventh iteration on).  The other models
   (``curvature="clip"``: ``max(diag, 0) + damping``, the negative part dropped; ``"zero"``: the damping
   alone, the trust region bounding the step; ``curvature_negative``: the factor on the flipped negative
   part) took fewer SQP iterations on one start at ``Ns = 2048`` and more on another: with less curvature
   the box binds, and the longer steps raise samples outside the QP's rows, so the line search cuts them
   (``benchmarks/results_reduced.md``).
3. *QP*: ``min tau + rho s + d' H d / 2`` over ``(d, tau, s >= 0)`` with the linearised target rows, the
   linearised limit rows ``g + G d <= s - margin`` (an elastic slack, so the QP is always feasible) and a box
   trust region ``|d| <= radius``, solved densely by a primal-dual interior point (:func:`dense_qp`:
   Mehrotra's predictor-corrector from the zero step with the level and the slack just above every row, each
   iteration one BLAS ``syrk`` and one LAPACK Cholesky factorisation of the ``n x n`` normal matrix
   ``H + A' D A``; the row Jacobians are dense but small).  ``working_set=band`` solves it instead on a
   growing working set of its rows (``working_set_grow``, on): the interior point starts on the last QP's
   active rows and the rows within ``band`` of the top or of a bound, and every row an iterate violates joins
   the set at once, without a restart (:func:`dense_qp`'s ``work``); it stops only when no row outside the
   set is violated, so the solution is the whole QP's, while the normal matrix holds about 40 % of the rows
   (``band = 0.002`` at ``Ns = 2048``: about 650 of 1500, 10-30 % less time per QP, 12-15 interior-point
   iterations instead of 10-12).  ``working_set_grow=False`` restarts the interior point on
   the larger set instead (:func:`working_set_qp`, about two solves per QP: no faster than every row).  It is
   off by default: the cheaper QPs change the SQP's path, and on seeds 0-4 at ``Ns = 2048`` they ended lower
   (by 0.06-1.2 %) but took more SQP iterations on every one (30 s of CPU on seed 1 only), and on seed 2 at
   ``Ns = 916`` 126 SQP iterations and 9.5-10.8 s instead of 91 and 7.5-9.3 s
   (``benchmarks/results_reduced.md``).
4. *globalisation*: a backtracking line search on the exact merit ``F(phi) + rho max(0, max_i g_i)`` (every
   sample, every row), Armijo on the QP's linear predicted decrease.  When the full step fails, its projection
   correction is tried first (``correction="projection"``): the least change ``delta`` in the metric
   ``diag(H)`` with ``J delta = -e`` for the rows active in the QP (``J``) and their linearisation errors ``e``
   at the trial point (a second-order correction from one small Cholesky factorisation, no second QP; at
   ``Ns = 916`` it halved the SQP iterations, most rejected full steps being limit rows that the
   linearisation under-predicts).  The radius grows after full steps and halves after steps cut below a
   quarter (``radius_rule="halve"``; ``"step"``: after any cut step the radius becomes the step taken).

It stops when the QP predicts a decrease below ``tol`` (relative) or after ``max_iter`` iterations, or (the
stagnation stop, ``stall_iter`` 10, ``stall_tol`` 1e-5) when the current iterate is feasible and the best
feasible crest factor has improved by less than ``stall_tol`` (relative) over the last ``stall_iter``
accepted steps; the status is then ``"acceptable"`` and ``stats["stalled"]`` True.  It ends tails of steps
that each gain below about 1e-6; it does not cut a slow but steady descent (at ``Ns = 2048`` with
``trial_rows="none"`` the crest factor still falls by about 0.1 % every 10 iterations at iteration 150 on some
starts).  When the
last iterate then lies below the best feasible one but outside a limit, a restoration phase of at most
``restore_iter`` iterations with ``rho`` ``restore_penalty`` (100) times larger follows; ``soc=True`` adds a
second-order correction by one more QP when the full step and its projection correction fail the line search
(at ``Ns = 916`` it cost more than it saved).

The start (``warm="al"``, default) is an lp continuation under the augmented Lagrangian of the limit rows
(:func:`_warm_start`): for each ``p`` of ``warm_p`` (8, 16, 32), ``warm_outer`` (1) L-BFGS-B run of at most
``warm_iter`` (600) iterations on the lp surrogate plus the augmented Lagrangian, the first-order multiplier
update after a run whose largest violation is below a target (then tightened tenfold, down to 1e-3), else the
penalty ``mu`` raised tenfold.  It is evaluated by :class:`_FusedAL`, every signal at once in one inverse FFT and
one FFT (the value and gradient of :class:`~crident.solvers.reduced.AugmentedLagrangian` over
:class:`~crident.solvers.reduced.LpSurrogate`, tested equal; about half its cost).  The penalty starts low
(``warm_mu``): the warm start then trades a violation of 1e-3 to 1e-2 for a lower crest factor and the SQP restores
the limits.  ``warm_mu`` holds one or more starting penalties, the *variants* (default ``(0.3, 1.0)``): from the
same ``theta0``, one warm start per value, each followed by ``screen_iter`` (10) SQP iterations; the path of least
exact merit ``F + rho max(0, g)`` then continues (resumed with its trust region, multipliers and rows, exactly as
if it had run alone) and the others are dropped.  Everything is deterministic: one start in, one design out.
Measured at ``Ns = 916`` on seeds 0-11 (direct calls, 2026-12-22): the earlier warm start (three outer runs
of 300 iterations per ``p`` from ``mu = 10``) and its SQP ended at a mean crest factor of 1.444; one run of 900
iterations per ``p`` from ``mu = 1`` at 1.429 and from ``0.3`` at 1.428, in different basins seed by seed; the
screened pair at 1.423 (the screening chose the variant that converged lower on 12 of 12 seeds), and with 600
iterations per ``p`` (the default) at 1.425 in about 1 s of CPU less (4.2-6.3 s a start).
``benchmarks/results_reduced.md`` has the numbers.

The status is ``"optimal"`` when it converged and the design meets every limit to ``feasibility_tol``
(relative to a row's bound), ``"acceptable"`` when it meets the limits on the iteration limit,
``"infeasible"`` otherwise; the returned design is the best feasible iterate.  The registry verifies it as
every backend's.

Covered models: those of :class:`~crident.solvers.reduced.ReducedSpace` whose objective is one min-max
(``aggregate="max"``) and whose multisine has free phases only (no free snow amplitudes); the rms of every
target is then a constant of the model (Parseval).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.reduced import ReducedSpace
from crident.solvers.reduced_al import _row_scales

from crident import interrupt
from crident.errors import InputError, require_bool, require_choice, require_finite, require_int

__all__ = ["DEFAULTS", "QP_ROWS_PER_SAMPLE", "ReducedSQPBackend", "check_qp_memory", "check_reduced_sqp_options",
           "dense_qp", "qp_memory_estimate", "reduced_sqp",
           "sqp_space", "working_set_qp"]

DEFAULTS: dict[str, Any] = {
    "max_iter": 200,
    "tol": 1e-9,
    "feasibility_tol": 1e-6,
    "margin": 1e-5,
    "select": 0.01,
    "select_all": 0.0005,
    "neighbours": 1,
    "penalty": 2.0,
    "radius": 0.1,
    "radius_max": 1.0,
    "damping": 1e-3,
    "curvature": "abs",
    "curvature_negative": 1.0,
    "trial_rows": "none",
    "radius_rule": "halve",
    "qp_tol": 1e-6,
    "qp_max_iter": 60,
    "soc": False,
    "correction": "projection",
    "working_set": None,
    "working_set_grow": True,
    "stall_iter": 10,
    "stall_tol": 1e-5,
    "restore_iter": 30,
    "restore_penalty": 100.0,
    "warm": "al",
    "warm_p": (8, 16, 32),
    "warm_iter": 600,
    "warm_outer": 1,
    "warm_mu": (0.3, 1.0),
    "screen_iter": 10,
    "memory_budget": None,
}
"""The options the backend starts from (a user's options override them)."""


def check_reduced_sqp_options(options: dict[str, Any]) -> dict[str, Any]:
    """The backend's options merged over :data:`DEFAULTS`, each checked (an :class:`~crident.errors.InputError`
    names an unknown option or a bad value).

    ``max_iter`` (SQP iterations), ``tol`` (stop when the predicted decrease of the merit is below ``tol`` times
    ``max(1, F)``), ``feasibility_tol`` (largest violation relative to a row's bound accepted as feasible),
    ``margin`` (the QP's limit rows are tightened by it, relative), ``select`` / ``select_all`` (row
    selection, relative: local maxima within ``select``, every sample within ``select_all``), ``neighbours``
    (0: the local maxima alone; 1: and the larger neighbour of each; ``k >= 2``: and ``k - 1`` samples either
    side), ``penalty`` (the merit's ``rho``), ``radius`` / ``radius_max`` (box trust region, rad), ``damping``
    (added to the convexified diagonal, relative to the mean of ``|diag|``), ``curvature`` (``"abs"``,
    ``"clip"`` or ``"zero"``: the QP's curvature from the exact diagonal, see :func:`_curvature`),
    ``curvature_negative`` (with ``"abs"``: the factor on the flipped negative curvature, 1 is ``|diag|``),
    ``trial_rows`` (``"full"``: the samples the last full trial step raised above the QP's level or past a
    bound join the next QP's rows; ``"rejected"``: only when the line search rejected that step; ``"none"``),
    ``radius_rule`` (``"halve"``: halve the radius after a step cut below a quarter;
    ``"step"``: after any cut step the radius becomes the step taken), ``qp_tol`` / ``qp_max_iter`` (the
    interior point), ``correction`` (``"projection"``: the projection correction of a rejected full step, or
    ``"none"``),
    ``working_set`` (the QP solved on a working set of its rows, first the last QP's active rows and the rows
    within ``working_set`` (relative) of the top or of a bound; ``None``: every selected row in one solve; the
    same QP solution either way), ``working_set_grow`` (True: the rows an iterate violates join the running
    interior point, :func:`dense_qp`'s ``work``; False: it restarts on the larger set,
    :func:`working_set_qp`), ``stall_iter`` / ``stall_tol`` (the stagnation stop: with a feasible iterate,
    the best feasible ``F`` improved by less than ``stall_tol`` relative over the last ``stall_iter`` accepted
    steps; 0 turns it off), ``soc`` (second-order corrections by a second
    QP), ``restore_iter`` / ``restore_penalty`` (the restoration
    phase's iterations and the factor on ``rho``), ``warm`` (``"none"``
    or ``"al"``: the augmented-Lagrangian lp continuation first, :func:`_warm_start`), ``warm_p`` (its even
    exponents), ``warm_iter`` (its L-BFGS-B iterations per run), ``warm_outer`` (runs per exponent),
    ``warm_mu`` (the starting penalty, or several: one warm-start variant each) and ``screen_iter`` (SQP
    iterations of every variant's path before the one of least merit continues alone); ``memory_budget``
    (bytes; default ``$CRIDENT_MEMORY_BUDGET`` or 2 GiB, :func:`crident.signals.limits.memory_budget`): a model
    whose dense QPs :func:`qp_memory_estimate` puts above it is refused before any work.
    """
    unknown = sorted(set(options) - set(DEFAULTS))
    if unknown:
        raise InputError(f"reduced-sqp options {unknown} are unknown; known: {sorted(DEFAULTS)}")
    o = {**DEFAULTS, **options}
    o["restore_iter"] = require_int("reduced-sqp option 'restore_iter'", o["restore_iter"], 0)
    o["screen_iter"] = require_int("reduced-sqp option 'screen_iter'", o["screen_iter"], 0)
    o["stall_iter"] = require_int("reduced-sqp option 'stall_iter'", o["stall_iter"], 0)
    o["stall_tol"] = require_finite("reduced-sqp option 'stall_tol'", o["stall_tol"], nonnegative=True)
    for k in ("max_iter", "qp_max_iter", "warm_iter", "warm_outer"):
        o[k] = require_int(f"reduced-sqp option {k!r}", o[k], 1)
    for k in ("tol", "feasibility_tol", "select", "penalty", "radius", "radius_max", "damping", "qp_tol",
              "restore_penalty"):
        o[k] = require_finite(f"reduced-sqp option {k!r}", o[k], positive=True)
    o["neighbours"] = require_int("reduced-sqp option 'neighbours'", o["neighbours"], 0)
    for k in ("margin", "select_all"):
        o[k] = require_finite(f"reduced-sqp option {k!r}", o[k], nonnegative=True)
    o["soc"] = require_bool("reduced-sqp option 'soc'", o["soc"])
    o["trial_rows"] = require_choice("reduced-sqp option 'trial_rows'", o["trial_rows"],
                                     ("none", "full", "rejected"))
    o["working_set_grow"] = require_bool("reduced-sqp option 'working_set_grow'", o["working_set_grow"])
    if o["working_set"] is not None:
        o["working_set"] = require_finite("reduced-sqp option 'working_set'", o["working_set"], nonnegative=True)
    o["correction"] = require_choice("reduced-sqp option 'correction'", o["correction"], ("projection", "none"))
    o["curvature"] = require_choice("reduced-sqp option 'curvature'", o["curvature"], CURVATURES)
    o["curvature_negative"] = require_finite("reduced-sqp option 'curvature_negative'", o["curvature_negative"],
                                             nonnegative=True)
    o["radius_rule"] = require_choice("reduced-sqp option 'radius_rule'", o["radius_rule"], ("halve", "step"))
    o["warm"] = require_choice("reduced-sqp option 'warm'", o["warm"], ("none", "al"))
    ps = o["warm_p"]
    if isinstance(ps, (str, bytes)) or not hasattr(ps, "__len__") or len(ps) == 0:
        raise InputError(f"reduced-sqp option 'warm_p' must be a non-empty sequence of even integers, got {ps!r}")
    o["warm_p"] = tuple(require_int(f"reduced-sqp option 'warm_p'[{i}]", v, 2) for i, v in enumerate(ps))
    ms = o["warm_mu"]
    if isinstance(ms, (int, float)) and not isinstance(ms, bool):
        ms = (ms,)
    if isinstance(ms, (str, bytes)) or not hasattr(ms, "__len__") or len(ms) == 0:
        raise InputError(f"reduced-sqp option 'warm_mu' must be a positive number or a non-empty sequence of them, "
                         f"got {o['warm_mu']!r}")
    o["warm_mu"] = tuple(require_finite(f"reduced-sqp option 'warm_mu'[{i}]", v, positive=True)
                         for i, v in enumerate(ms))
    if any(p % 2 for p in o["warm_p"]):
        raise InputError(f"reduced-sqp option 'warm_p' must hold even integers >= 2, got {ps!r}")
    if o["memory_budget"] is not None:
        o["memory_budget"] = require_finite("reduced-sqp option 'memory_budget'", o["memory_budget"], positive=True)
    return o


QP_ROWS_PER_SAMPLE = 0.75
"""QP rows per sample of ``Ns`` the SQP's row selection keeps (measured on the Jacobsen-Skogestad design: about
650-720 at ``Ns = 916``, about 1500 at 2048, about 2870 at 8192)."""


def qp_memory_estimate(space: ReducedSpace) -> int:
    """Estimated peak bytes of the dense QPs of :func:`reduced_sqp` on ``space``, before any work.

    ``m = QP_ROWS_PER_SAMPLE Ns`` rows over ``n + 2`` columns (the phases, the level and the slack): the dense
    rows, their scaled copy and the row Jacobians (``3 m (n + 2)`` doubles) and the normal matrix and its
    Cholesky factor (``2 (n + 2)^2``).  Measured at ``Ns = 8192`` (``n = 2790``): a peak RSS of 972 MB against an
    estimate of 0.54 GB for the QPs alone (``benchmarks/results_reduced.md``).
    """
    n = space.n + 2
    m = int(QP_ROWS_PER_SAMPLE * space.Ns)
    return int(8 * (3 * m * n + 2 * n * n))


def check_qp_memory(space: ReducedSpace, budget: Any = None) -> int:
    """:func:`qp_memory_estimate` of ``space`` when within the memory budget (bytes; default
    :func:`crident.signals.limits.memory_budget`); else an :class:`~crident.errors.InputError` that gives the
    estimate, the budget and the way out."""
    from crident.signals.limits import format_bytes, memory_budget

    need, have = qp_memory_estimate(space), memory_budget(budget)
    if need > have:
        raise InputError(f"reduced-sqp: the dense QPs of this model (n = {space.n} phases, Ns = {space.Ns}) need about "
                         f"{format_bytes(need)}, above the memory budget of {format_bytes(have)}; raise it with "
                         f"options={{'memory_budget': bytes}} (or $CRIDENT_MEMORY_BUDGET), or use solver='reduced-al', "
                         f"whose memory is O(Ns) (no dense QP)")
    return need


# ------------------------------------------------------------------------------------------ the dense QP
def dense_qp(h: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             tol: float = 1e-8, max_iter: int = 60, x0: np.ndarray | None = None,
             work: np.ndarray | None = None, info: dict[str, int] | None = None
             ) -> tuple[np.ndarray, np.ndarray, str, int]:
    """``min c' x + x' diag(h) x / 2`` subject to ``A x <= b`` and ``lo <= x <= hi`` by a primal-dual
    interior point (Mehrotra's predictor-corrector), dense.

    With ``work`` the interior point runs on a growing working set of the rows: it starts on the rows
    ``work``, and after every iteration each row outside the set that the iterate violates (beyond ``tol``
    relative to ``max |b|``) joins it, with its slack at ``max(b_i - a_i' x, sqrt(mu))`` and its multiplier
    ``mu`` over that (``mu`` the average complementarity; the infeasible-start interior point drives the row's
    residual to zero from there).  It stops only when the set's KKT conditions hold and no row outside it is
    violated, so the answer is the whole QP's (the rows left out meet the solution with zero multipliers),
    while each iteration's normal matrix holds the set's rows only: ``O(rows n^2)``.  Unlike
    :func:`working_set_qp` nothing restarts when rows join.

    Parameters
    ----------
    h : numpy.ndarray, shape (n,) or (n, n)
        The (positive semidefinite) Hessian: its diagonal, or the dense symmetric matrix.
    c : numpy.ndarray, shape (n,)
        The linear cost.
    A : numpy.ndarray, shape (m, n)
        The dense inequality rows.
    b : numpy.ndarray, shape (m,)
        Their right-hand sides.
    lo, hi : numpy.ndarray, shape (n,)
        Bounds on ``x`` (``-inf`` / ``inf`` where there is none).
    tol : float
        Stop when the scaled primal and dual residuals and the complementarity gap are below it.
    max_iter : int
        Iteration limit.
    x0 : numpy.ndarray, shape (n,), optional
        A starting point (best one that meets the rows, as the SQP's zero step with the epigraph level and the
        slack above every row): the row slacks start at ``max(b - A x0, 0.01)`` and their multipliers at
        ``0.01 / slack`` (centred).  By default the box's midpoint (0 where unbounded) with unit slacks and
        multipliers.

    work : numpy.ndarray of bool, shape (m,), optional
        The first working set (by default every row, from the start).
    info : dict, optional
        Filled with ``rows`` (the rows in the last normal matrix) and ``joined`` (rows that joined the set).

    Returns
    -------
    x : numpy.ndarray, shape (n,)
    z : numpy.ndarray, shape (m,)
        The rows' multipliers (``>= 0``, zero outside the working set): ``h x + c + A' z + (bound multipliers)
        = 0``.
    status : str
        ``"optimal"``, ``"max_iter"`` or ``"failed"`` (a factorisation broke down).
    iterations : int
    """
    n = c.size
    m_all = b.size
    A_all, b_all = A, b
    if work is not None:
        inset = np.asarray(work, dtype=bool).reshape(-1).copy()
        if inset.shape != (m_all,):
            raise InputError(f"dense_qp: work must be {m_all} booleans, got shape {inset.shape}")
        A, b = A_all[inset], b_all[inset]
    m = b.size
    joined = 0
    hu, hl = np.isfinite(hi), np.isfinite(lo)
    hiv, lov = np.where(hu, hi, 0.0), np.where(hl, lo, 0.0)
    x = np.where(hu & hl, 0.5 * (hiv + lov), np.where(hu, hiv - 1.0, np.where(hl, lov + 1.0, 0.0)))
    if x0 is None:
        w = np.maximum(b - A @ x, 1.0)
        z = np.ones(m)
    else:
        x = np.asarray(x0, dtype=float).reshape(-1).copy()
        if x.shape != (n,) or not np.all(np.isfinite(x)):
            raise InputError(f"dense_qp: x0 must be {n} finite numbers, got shape {x.shape}")
        w = np.maximum(b - A @ x, 1e-2)
        z = 1e-2 / w
    scale_b = 1.0 + float(np.max(np.abs(b_all), initial=0.0))
    wu = np.where(hu, np.maximum(hiv - x, 1e-2), 1.0)
    wl = np.where(hl, np.maximum(x - lov, 1e-2), 1.0)
    zu = np.where(hu, 1.0, 0.0)
    zl = np.where(hl, 1.0, 0.0)
    nb = int(hu.sum() + hl.sum())
    scale_c = 1.0 + float(np.max(np.abs(c)))
    dense_h = np.ndim(h) == 2
    hdiag = np.diag(h) if dense_h else h
    reg = 1e-12 * (1.0 + float(np.max(hdiag, initial=0.0)))
    status = "max_iter"
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        if work is not None and not inset.all():  # the rows outside the set that the iterate violates join
            new = np.flatnonzero(~inset & (A_all @ x - b_all > tol * scale_b))  # one matrix-vector product, no copy
            if new.size:
                mu = max((float(w @ z) + float(wu[hu] @ zu[hu]) + float(wl[hl] @ zl[hl])) / max(m + nb, 1), 1e-12)
                wn = np.maximum(b_all[new] - A_all[new] @ x, np.sqrt(mu))
                inset[new] = True
                idx = np.flatnonzero(inset)
                A, b = A_all[idx], b_all[idx]
                pos = np.searchsorted(idx, new)  # where the new rows sit in the set's order
                w = np.insert(w, pos - np.arange(new.size), wn)
                z = np.insert(z, pos - np.arange(new.size), mu / wn)
                m = b.size
                joined += new.size
        rd = (h @ x if dense_h else h * x) + c + A.T @ z + zu - zl
        rp = A @ x + w - b
        rpu = np.where(hu, x + wu - hiv, 0.0)
        rpl = np.where(hl, -x + wl + lov, 0.0)
        gap = (float(w @ z) + float(wu[hu] @ zu[hu]) + float(wl[hl] @ zl[hl])) / max(m + nb, 1)
        if (np.max(np.abs(rd), initial=0.0) <= tol * scale_c and np.max(np.abs(rp), initial=0.0) <= tol * scale_b
                and max(np.max(np.abs(rpu), initial=0.0), np.max(np.abs(rpl), initial=0.0)) <= tol * scale_b
                and gap <= tol):
            status = "optimal"
            break
        D = z / w
        du_ = np.where(hu, zu / wu, 0.0)
        dl_ = np.where(hl, zl / wl, 0.0)
        on = D > 1e-12 * float(np.max(D, initial=0.0))  # rows far from active weigh nothing in the normal matrix
        sD = np.sqrt(D)
        B = A * sD[:, None] if on.all() else A[on] * sD[on][:, None]
        diag = (du_ + dl_ + reg) if dense_h else (h + du_ + dl_ + reg)
        L = _normal_factor(B, diag, n, h if dense_h else None)
        if L is None:
            L = _normal_factor(B, diag + 1e-8 * (1.0 + float(np.max(np.abs(hdiag + diag)))), n,
                               h if dense_h else None)
            if L is None:
                status = "failed"
                break

        # predictor
        st = (A, L, rd, rp, rpu, rpl, w, z, wu, zu, wl, zl, hu, hl)
        aff = _ipm_step(st, -w * z, np.where(hu, -wu * zu, 0.0), np.where(hl, -wl * zl, 0.0))
        ap, ad = _ipm_alphas(st, *aff[1:])
        ap = ad = min(ap, ad)
        mu = gap
        w_a, z_a = w + ap * aff[1], z + ad * aff[2]
        gap_a = (float(w_a @ z_a) + float((wu + ap * aff[3])[hu] @ (zu + ad * aff[4])[hu])
                 + float((wl + ap * aff[5])[hl] @ (zl + ad * aff[6])[hl])) / max(m + nb, 1)
        sigma = min(1.0, (gap_a / mu) ** 3) if mu > 0 else 0.0
        # corrector
        rc = -w * z - aff[1] * aff[2] + sigma * mu
        rcu = np.where(hu, -wu * zu - aff[3] * aff[4] + sigma * mu, 0.0)
        rcl = np.where(hl, -wl * zl - aff[5] * aff[6] + sigma * mu, 0.0)
        dx, dw, dz, dwu, dzu, dwl, dzl = _ipm_step(st, rc, rcu, rcl)
        ap, ad = _ipm_alphas(st, dw, dz, dwu, dzu, dwl, dzl)
        ap = ad = min(1.0, 0.995 * min(ap, ad))  # one step length: the dual residual holds h x
        x = x + ap * dx
        w = w + ap * dw
        wu = np.where(hu, wu + ap * dwu, 1.0)
        wl = np.where(hl, wl + ap * dwl, 1.0)
        z = z + ad * dz
        zu = np.where(hu, zu + ad * dzu, 0.0)
        zl = np.where(hl, zl + ad * dzl, 0.0)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
            status = "failed"
            break
    if info is not None:
        info["rows"] = m
        info["joined"] = joined
    if work is not None:
        zf = np.zeros(m_all)
        zf[inset] = z
        z = zf
    return x, z, status, it


def working_set_qp(h: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   work: np.ndarray, tol: float = 1e-8, max_iter: int = 60, x0: np.ndarray | None = None,
                   max_rounds: int = 6) -> tuple[np.ndarray, np.ndarray, str, int, dict[str, int]]:
    """The QP of :func:`dense_qp` solved on a working set of its rows: :func:`dense_qp` on the rows ``work``,
    then every row the solution violates joins the set and the QP is solved again, until no row outside the
    set is violated (beyond ``tol`` relative to the right-hand sides, the interior point's own feasibility
    test).

    The answer is then the whole QP's: the rows left out meet the solution and carry zero multipliers, so the
    whole QP's KKT conditions hold to the interior point's tolerance.  It pays when few rows are active and the
    active ones are known in advance (the SQP's last active rows and the rows at the top): the normal matrix of
    each interior-point iteration costs ``O(rows n^2)``.

    Parameters
    ----------
    h, c, A, b, lo, hi, tol, max_iter :
        As in :func:`dense_qp`.
    work : numpy.ndarray of bool, shape (m,)
        The first working set.
    x0 : numpy.ndarray, shape (n,), optional
        A start of :func:`dense_qp` (each round starts from it; it should meet every row of ``A``, as the SQP's
        zero step with the level and the slack above every row does).
    max_rounds : int
        After this many rounds the last one holds every row.

    Returns
    -------
    x, z, status, iterations :
        As in :func:`dense_qp`; ``z`` holds a multiplier for every row of ``A`` (zero outside the last set),
        ``iterations`` counts the interior-point iterations of every round.
    info : dict
        ``rounds`` (QP solves) and ``rows`` (the last working set's size).
    """
    m = b.size
    W = np.asarray(work, dtype=bool).reshape(-1).copy()
    if W.shape != (m,):
        raise InputError(f"working_set_qp: work must be {m} booleans, got shape {W.shape}")
    require_int("working_set_qp: max_rounds", max_rounds, 1)
    scale_b = 1.0 + float(np.max(np.abs(b), initial=0.0))
    its = 0
    rounds = 0
    while True:
        rounds += 1
        if rounds >= max_rounds:
            W[:] = True
        idx = np.flatnonzero(W)
        x, zw, status, it = dense_qp(h, c, A[idx], b[idx], lo, hi, tol=tol, max_iter=max_iter, x0=x0)
        its += it
        z = np.zeros(m)
        z[idx] = zw
        if status == "failed" or W.all():
            break
        viol = (A @ x - b > tol * scale_b) & ~W
        if not viol.any():
            break
        W |= viol
    return x, z, status, its, {"rounds": rounds, "rows": int(W.sum())}


def _ipm_step(st: tuple[np.ndarray, ...], rc: np.ndarray, rcu: np.ndarray, rcl: np.ndarray
              ) -> tuple[np.ndarray, ...]:
    """One Newton direction of the interior point from the Cholesky factor ``L`` of the normal matrix."""
    A, L, rd, rp, rpu, rpl, w, z, wu, zu, wl, zl, hu, hl = st
    r = -rd - A.T @ ((rc + z * rp) / w)
    r = r - np.where(hu, (rcu + zu * rpu) / wu, 0.0) + np.where(hl, (rcl + zl * rpl) / wl, 0.0)
    dx = _chol_solve(L, r)
    dw = -rp - A @ dx
    dz = (rc - z * dw) / w
    dwu = np.where(hu, -rpu - dx, 0.0)
    dzu = np.where(hu, (rcu - zu * dwu) / wu, 0.0)
    dwl = np.where(hl, -rpl + dx, 0.0)
    dzl = np.where(hl, (rcl - zl * dwl) / wl, 0.0)
    return dx, dw, dz, dwu, dzu, dwl, dzl


def _max_step(v: np.ndarray, dv: np.ndarray, mask: np.ndarray | None = None) -> float:
    neg = dv < 0
    if mask is not None:
        neg &= mask
    return float(np.min(-v[neg] / dv[neg], initial=np.inf))


def _ipm_alphas(st: tuple[np.ndarray, ...], dw: np.ndarray, dz: np.ndarray, dwu: np.ndarray, dzu: np.ndarray,
                dwl: np.ndarray, dzl: np.ndarray) -> tuple[float, float]:
    """The largest primal and dual steps (at most 1) that keep the slacks and multipliers positive."""
    _A, _L, _rd, _rp, _rpu, _rpl, w, z, wu, zu, wl, zl, hu, hl = st
    ap = min(1.0, _max_step(w, dw), _max_step(wu, dwu, hu), _max_step(wl, dwl, hl))
    ad = min(1.0, _max_step(z, dz), _max_step(zu, dzu, hu), _max_step(zl, dzl, hl))
    return ap, ad


def _normal_factor(B: np.ndarray, diag: np.ndarray, n: int, H: np.ndarray | None = None) -> np.ndarray | None:
    """The lower Cholesky factor of ``B' B + diag(diag) (+ H)`` (one BLAS ``syrk`` on ``B'``, F-ordered without a
    copy, and LAPACK's ``potrf``; only the lower triangle is formed and read), or None when it is not positive
    definite."""
    from scipy.linalg.blas import dsyrk
    from scipy.linalg.lapack import dpotrf

    M = dsyrk(1.0, B.T, trans=0, lower=1) if B.shape[0] else np.zeros((n, n), order="F")
    if H is not None:
        M += H
    M[np.diag_indices(n)] += diag
    L, info = dpotrf(M, lower=1, clean=0, overwrite_a=1)
    return L if info == 0 else None


def _chol_solve(L: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``(L L') x = r`` from the lower factor of :func:`_normal_factor` (its upper triangle is not read)."""
    from scipy.linalg.lapack import dpotrs

    return dpotrs(L, r, lower=1)[0]


# ------------------------------------------------------------------------------------------ the SQP
CURVATURES = ("abs", "clip", "zero")
"""The choices of the ``curvature`` option (see :func:`_curvature`)."""


def _curvature(diag: np.ndarray, kind: str, damping: float, negative: float = 1.0) -> np.ndarray:
    """The QP's (positive) diagonal curvature from the exact diagonal ``diag`` of the Lagrangian's phase Hessian:
    ``"abs"`` ``max(diag, 0) + negative max(-diag, 0) + damping mean |diag|`` (negative curvature flipped,
    and scaled by ``negative``: 1 gives ``|diag|``), ``"clip"``
    ``max(diag, 0) + damping mean |diag|`` (negative curvature dropped), ``"zero"`` ``damping mean |diag|``
    (no curvature: the trust region alone bounds the step)."""
    a = np.abs(diag)
    floor = damping * max(float(np.mean(a)), 1e-12)
    if kind == "abs":
        return np.maximum(diag, 0.0) + negative * np.maximum(-diag, 0.0) + floor
    if kind == "clip":
        return np.maximum(diag, 0.0) + floor
    return np.full(diag.shape, floor)


def sqp_space(formulation: Formulation) -> ReducedSpace:
    """The :class:`ReducedSpace` of ``formulation`` when ``reduced-sqp`` covers it: a min-max over every
    target (``aggregate="max"``) of a multisine with free phases only; else an
    :class:`~crident.errors.InputError` naming the block and the rule."""
    space = ReducedSpace(formulation)
    if space.aggregate != "max":
        raise InputError(f"reduced-sqp takes one min-max (aggregate 'max'); objective block "
                         f"{space.objective_block.name!r} has aggregate {space.aggregate!r}")
    if space.scale_name is not None:
        raise InputError(f"reduced-sqp takes free phases only; block {space.source.name!r} has free snow "
                         f"amplitudes ({space.scale_name!r})")
    if space.stages:  # its diagonal phase Hessian holds for line-form signals only, not through a recursion
        block = getattr(space.stages[0], "block", None)
        name = getattr(block, "name", type(space.stages[0]).__name__)
        raise InputError(f"reduced-sqp takes signals in line form only; block {name!r} is a time-domain stage "
                         "(use reduced-al)")
    return space


class _Point:
    """Everything the SQP reads at one ``theta``: the targets' normalised samples, the crest factor ``F`` and the
    normalised limit rows."""

    def __init__(self, space: ReducedSpace, theta: np.ndarray, rms: list[float], scales: list[float]) -> None:
        self.theta = theta
        xs = space.samples(theta)
        self.ys = [xs[t.signal][:, t.channel] / r for t, r in zip(space.targets, rms, strict=True)]
        self.F = max(float(np.max(np.abs(y))) for y in self.ys)
        self.rows = [np.asarray(lim.rows(xs[lim.signal])) / sc for lim, sc in zip(space.limits, scales, strict=True)]
        self.viol = max((float(np.max(g, initial=0.0)) for g in self.rows), default=0.0)

    def merit(self, rho: float) -> float:
        return self.F + rho * self.viol


def _row_values(pt: _Point, ids: list[tuple[tuple[str, int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                margin: float) -> np.ndarray:
    """The QP rows' constant parts at ``pt`` (``sign y_t(k)`` of the target rows with the signs of the point
    they were selected at, ``g + margin`` of the limit rows), in the QP's row order."""
    out = []
    for (kind, i), k, _c, _fac, sg in ids:
        out.append(sg * pt.ys[i][k] if kind == "t" else pt.rows[i].reshape(-1)[k] + margin)
    return np.concatenate(out)


def _projection_correction(J: np.ndarray, e: np.ndarray, hd: np.ndarray, d: np.ndarray, radius: float
                            ) -> np.ndarray | None:
    """A second-order correction without a second QP: the step ``d + delta`` with ``delta`` the least change in
    the QP's metric ``diag(hd)`` that cancels the linearisation errors ``e`` of the active rows ``J``
    (``J delta = -e``: ``delta = -H^-1 J' (J H^-1 J')^-1 e``), clipped to the box ``radius``; None when the
    rows' Gram matrix cannot be factored."""
    from scipy.linalg.lapack import dpotrf, dpotrs

    s = 1.0 / np.sqrt(hd)
    Js = J * s[None, :]
    G = Js @ Js.T
    G[np.diag_indices_from(G)] += 1e-10 * (1.0 + float(np.max(np.diag(G), initial=0.0)))
    L, info = dpotrf(G, lower=1, clean=0, overwrite_a=1)
    if info != 0:
        return None
    y = dpotrs(L, e, lower=1)[0]
    return np.clip(d - s * (Js.T @ y), -radius, radius)


def _widen(mask: np.ndarray, v: np.ndarray, nb: int) -> np.ndarray:
    """``mask`` (local maxima of ``v`` along axis 0) with neighbours: ``nb = 1`` adds the larger neighbour of each
    (the side the continuous peak leans to, where the discrete maximum moves first), ``nb >= 2`` the ``nb - 1``
    nearest samples on both sides and the larger neighbour."""
    out = mask.copy()
    if nb >= 1:
        left, right = np.roll(v, 1, axis=0), np.roll(v, -1, axis=0)
        out |= np.roll(mask & (left >= right), -1, axis=0) | np.roll(mask & (right > left), 1, axis=0)
    for j in range(1, nb):
        out |= np.roll(mask, j, axis=0) | np.roll(mask, -j, axis=0)
    return out


def _trial_rows(cand: _Point, tau: float, nb: int) -> dict[tuple[str, int], np.ndarray]:
    """The rows the full trial step ``cand`` raised past the QP's model (``trial_rows``), as masks by row block:
    the local maxima (widened by ``nb`` as in the selection) of each target's ``|y|`` above the QP's level
    ``tau`` and of each limit row above its bound.  Many rejected full steps at ``Ns = 2048`` fail on such
    samples, which the selection around the current peaks left out."""
    out: dict[tuple[str, int], np.ndarray] = {}
    for ti, y in enumerate(cand.ys):
        a = np.abs(y)
        m = (a > tau) & _local_max(a)
        if m.any():
            out[("t", ti)] = _widen(m, a, nb)
    for li, g in enumerate(cand.rows):
        m = (g > 0.0) & _local_max(g)
        if m.any():
            out[("l", li)] = _widen(m, g, nb)
    return out


def _local_max(v: np.ndarray) -> np.ndarray:
    """Periodic local maxima along axis 0 (``>=`` both neighbours)."""
    return (v >= np.roll(v, 1, axis=0)) & (v >= np.roll(v, -1, axis=0))


def _target_rms(space: ReducedSpace, theta: np.ndarray) -> list[float]:
    # with free phases only every signal's rms is a constant of the model (Parseval); computed once
    xs = space.samples(theta)
    return [float(t.rms) if t.rms is not None else float(np.sqrt(np.mean(xs[t.signal][:, t.channel] ** 2)))
            for t in space.targets]


# ------------------------------------------------------------------------------------------ the warm start
class _FusedAL:
    """The lp surrogate of the min-max and the augmented Lagrangian of every limit row, on every signal at once
    (plain numpy, one inverse FFT and one FFT per value and gradient): the value and gradient of
    ``space.value_grad(theta, AugmentedLagrangian(space, LpSurrogate(space, p), lam, mu, scales, margin))``
    (to rounding) at about a third of its cost, for the models :func:`sqp_space` covers (line-form signals,
    free phases, every target's rms a constant).  ``lam`` is one ``(Ns, R)`` array over the ``R`` limit
    columns (family by family, each family's channels in order)."""

    def __init__(self, space: ReducedSpace, rms: list[float], scales: list[float], margin: float) -> None:
        self.space = space
        self.Ns = space.Ns
        self.coef = np.asarray(space._coef)
        self.W = W = self.coef.shape[1]
        self.idx = np.asarray(space.indices)
        self.unique = np.unique(self.idx).size == self.idx.size
        off = {s: space._slices[s].start for s in space.signals}
        self.tcol = np.array([off[t.signal] + t.channel for t in space.targets])
        self.trms = np.asarray(rms, dtype=float)
        vcol, fac, bnd, fam = [], [], [], []
        for i, (lim, sc) in enumerate(zip(space.limits, scales, strict=True)):
            for j, c in enumerate(lim.channels):
                vcol.append(off[lim.signal] + c + (W if lim.move else 0))
                fac.append(lim.sign / sc)
                bnd.append(float(lim.bound[j]) / sc)
                fam.append(i)
        self.vcol, self.fac, self.bnd = np.array(vcol, dtype=int), np.array(fac), np.array(bnd) - margin
        self.R = len(vcol)
        self.P = np.zeros((self.R, 2 * W))  # the rows' columns of [x, dx] as a selection matrix
        self.P[np.arange(self.R), self.vcol] = self.fac
        self.family = np.array(fam, dtype=int)

    def samples(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.exp(1j * theta)
        X = np.zeros((self.Ns // 2 + 1, self.W), dtype=complex)
        if self.unique:
            X[self.idx] = (0.5 * self.Ns) * (self.coef * z[:, None])
        else:
            np.add.at(X, self.idx, (0.5 * self.Ns) * (self.coef * z[:, None]))
        return np.fft.irfft(X, n=self.Ns, axis=0), z

    def rows(self, S: np.ndarray) -> np.ndarray:
        """The normalised, tightened rows ``g / scale + margin`` (``(Ns, R)``) from the samples ``S``."""
        V = np.empty((self.Ns, 2 * self.W))
        V[:, : self.W] = S
        V[1:, self.W:] = S[1:] - S[:-1]
        V[0, self.W:] = S[0] - S[-1]
        return V[:, self.vcol] * self.fac - self.bnd

    def __call__(self, theta: np.ndarray, p: float, lam: np.ndarray, mu: float) -> tuple[float, np.ndarray]:
        S, z = self.samples(theta)
        Y = S[:, self.tcol] / self.trms
        s = float(np.max(np.abs(Y)))
        s = s if s > 0 else 1.0
        U = Y * (1.0 / s)
        Up1 = U ** (p - 1.0)
        count = U.size
        Sm = float(np.vdot(Up1, U)) / count
        F = Sm ** (1.0 / p) * s
        G = np.zeros((self.Ns, 2 * self.W))
        G[:, self.tcol] = Up1 * (F / (Sm * count * s) / self.trms)
        g = self.rows(S)
        q = np.maximum(g * mu + lam, 0.0)
        total = F + (float(np.vdot(q, q)) - float(np.vdot(lam, lam))) * (0.5 / mu)
        G += q @ self.P
        D = G[:, self.W:]
        GS = G[:, : self.W] + D
        GS[:-1] -= D[1:]
        GS[-1] -= D[0]
        H = np.sum(self.coef * np.conj(np.fft.rfft(GS, axis=0)[self.idx]), axis=1)
        return total, -np.imag(z * H)


def _warm_start(space: ReducedSpace, theta: np.ndarray, rms: list[float], o: dict[str, Any]
                ) -> tuple[np.ndarray, dict[str, Any]]:
    """The lp continuation under the augmented Lagrangian that starts the SQP (module notes): for each ``p`` of
    ``warm_p``, ``warm_outer`` L-BFGS-B runs of at most ``warm_iter`` iterations on :class:`_FusedAL`, the
    first-order multiplier update after each run whose largest violation is below a target ``eta`` (then
    tightened tenfold, down to 1e-3), else ``mu`` raised tenfold (from ``warm_mu``, up to 1e6)."""
    from scipy.optimize import minimize

    t0 = time.process_time()
    scales = _row_scales(space)
    fal = _FusedAL(space, rms, scales, o["margin"])
    lam = np.zeros((space.Ns, fal.R))
    mu, eta, tol = float(o["warm_mu"]), 0.1, 1e-3
    its = evals = runs = 0
    viol = np.inf
    th = np.asarray(theta, dtype=float).copy()
    for p in o["warm_p"]:
        for _ in range(o["warm_outer"]):
            def fg(x: np.ndarray, p: float = float(p), lam: np.ndarray = lam, mu: float = mu
                   ) -> tuple[float, np.ndarray]:
                interrupt.check("reduced-sqp warm start")
                return fal(x, p, lam, mu)

            res = minimize(fg, th, jac=True, method="L-BFGS-B",
                           options={"maxiter": o["warm_iter"], "gtol": 1e-9, "ftol": 1e-11, "maxcor": 20})
            th = np.asarray(res.x, dtype=float)
            its += int(res.nit)
            evals += int(res.nfev)
            runs += 1
            g = fal.rows(fal.samples(th)[0])
            viol = float(np.max(g - o["margin"], initial=0.0))
            if viol <= max(eta, tol):
                lam = np.maximum(0.0, lam + mu * g)
                eta = max(0.1 * eta, tol)
                if viol <= tol and float(np.max(np.minimum(lam, np.abs(g)), initial=0.0)) <= 1e-4:
                    break
            else:
                mu = min(10.0 * mu, 1e6)
    return th, {"iterations": its, "evaluations": evals, "outer": runs, "violation": viol, "mu": mu,
                "objective": space.objective(th), "seconds": time.process_time() - t0}


def reduced_sqp(space: ReducedSpace, theta0: np.ndarray, options: dict[str, Any] | None = None
                ) -> tuple[np.ndarray, str, dict[str, Any]]:
    """The sequential-QP solve of the exact min-max with limits (module notes).

    Parameters
    ----------
    space : ReducedSpace
        The evaluator (:func:`sqp_space`: one min-max, free phases only).
    theta0 : numpy.ndarray, shape (space.n,)
        The start (phases, rad).
    options : dict, optional
        See :func:`check_reduced_sqp_options`.

    Returns
    -------
    theta : numpy.ndarray
        The best feasible iterate (the last one when none is feasible).
    status : str
        ``"optimal"``, ``"acceptable"`` or ``"infeasible"``.
    stats : dict
        ``iterations`` (SQP, the restoration phase's included), ``restoration_iterations``, ``qp_iterations``
        (interior-point iterations in all), ``rows`` (largest QP), ``qp_rounds`` / ``qp_rows_mean`` (QP solves
        and rows per QP, of the working set when ``working_set`` is on), ``penalty`` (the last ``rho``),
        ``objective`` (history of ``F``), ``violation`` (final, relative), ``predicted`` (last predicted
        decrease), ``converged``, ``seconds_qp``, ``warm`` (the chosen variant's warm-start statistics when
        any), ``screen`` (with several variants: their ``warm_mu``, their merits after the screening, the
        ``chosen`` index and the other variants' SQP ``iterations``, included in ``iterations``), ``steps`` (per
        accepted iteration: step length, radius, linear predicted decrease, whether the projection correction was
        taken), ``corrections`` / ``corrections_accepted``, ``soc`` / ``soc_accepted``, ``stalled`` (the stagnation
        stop ended it).
    """
    o = check_reduced_sqp_options(dict(options or {}))
    if space.aggregate != "max" or space.scale_name is not None:
        raise InputError("reduced_sqp needs one min-max over free phases only (see sqp_space)")
    theta = np.asarray(theta0, dtype=float).reshape(-1).copy()
    if theta.shape != (space.n,) or not np.all(np.isfinite(theta)):
        raise InputError(f"theta0 must be {space.n} finite phases, got shape {theta.shape}")
    check_qp_memory(space, o["memory_budget"])
    rms = _target_rms(space, theta)
    if o["warm"] == "none":
        return _drive(_sqp_path(space, theta, rms, o, {}))
    paths = []
    for mu in o["warm_mu"]:  # the warm-start variants, each with its own SQP path
        th, wst = _warm_start(space, theta, rms, {**o, "warm_mu": mu})
        paths.append(_sqp_path(space, th, rms, o, {"warm": wst}))
    if len(paths) == 1:
        return _drive(paths[0])
    # screening: every path takes screen_iter SQP iterations; the one of least exact merit continues
    merits, done = [], []
    for g in paths:
        m, res = np.inf, None
        try:
            for _ in range(o["screen_iter"] + 1):
                m = next(g)
        except StopIteration as stop:  # converged (or stalled) within the screening
            res = stop.value
            m = space.objective(res[0]) + o["penalty"] * res[2]["violation"]
        merits.append(m)
        done.append(res)
    k = int(np.argmin(merits))
    out, status, stats = done[k] if done[k] is not None else _drive(paths[k])
    for i, g in enumerate(paths):
        if i != k and done[i] is None:
            g.close()
    others = sum(o["screen_iter"] if r is None else int(r[2]["iterations"])
                 for i, r in enumerate(done) if i != k)
    stats["screen"] = {"warm_mu": list(o["warm_mu"]), "merit": [float(m) for m in merits], "chosen": k,
                       "iterations": others}
    stats["iterations"] += stats["screen"]["iterations"]
    return out, status, stats


def _drive(path: Any) -> tuple[np.ndarray, str, dict[str, Any]]:
    """Run an SQP path (:func:`_sqp_path`) to its end; its ``(theta, status, stats)``."""
    while True:
        try:
            next(path)
        except StopIteration as stop:
            return stop.value


def _sqp_path(space: ReducedSpace, theta: np.ndarray, rms: list[float], o: dict[str, Any], stats: dict[str, Any]
              ) -> Any:
    """The SQP iterations from ``theta`` (module notes) as a generator: it yields the exact merit of the current
    iterate before each iteration of the main phase and returns ``(theta, status, stats)`` (``stats`` updated
    in place)."""
    n = space.n
    scales = _row_scales(space)
    rho, margin, feas = o["penalty"], o["margin"], o["feasibility_tol"]
    sel, sel_all, nb = o["select"], o["select_all"], o["neighbours"]
    radius = o["radius"]
    pt = _Point(space, theta, rms, scales)
    best = (pt.F, theta.copy()) if pt.viol <= feas else (np.inf, theta.copy())
    keep: dict[tuple[str, int], np.ndarray] = {}  # rows with a positive multiplier in the last QP: flat indices
    extra: dict[tuple[str, int], np.ndarray] = {}  # trial_rows: masks of the samples the last full step raised
    lam_w: dict[str, np.ndarray] | None = None  # the last QP's multipliers as sample weights per signal
    hist = [pt.F]
    steps: list[tuple[float, float, float, bool]] = []
    qp_its = maxrows = 0
    converged = False
    pred = np.inf
    t_qp = 0.0
    socs = socs_ok = corr = corr_ok = 0
    band = o["working_set"]
    bw = 0.0 if band is None else band
    qrounds = qrows = qsolves = restoring = 0
    total = 0
    best_hist: list[float] = []  # the best feasible F after each accepted step
    stalled = False
    for phase, n_iter in ((0, o["max_iter"]), (1, o["restore_iter"])):
        if phase == 1:  # restoration: the last iterate lies below the best feasible one but outside a limit
            if pt.viol <= feas or not pt.F < best[0] or not n_iter:
                break
            rho *= o["restore_penalty"]
            converged = False
        for _ in range(n_iter):
            if phase == 0:
                yield pt.merit(rho)
            total += 1
            restoring += phase
            interrupt.check("reduced-sqp solve")
            theta = pt.theta
            # ---- rows near the active peaks
            blocks_a: list[np.ndarray] = []
            blocks_b: list[np.ndarray] = []
            ids: list[tuple[tuple[str, int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
            works: list[np.ndarray] = []  # the first working set of the QP: the last active rows and the top
            for ti, (t, y, r) in enumerate(zip(space.targets, pt.ys, rms, strict=True)):
                a = np.abs(y)
                pick = _widen((a >= pt.F * (1.0 - sel)) & _local_max(a), a, nb) | (a >= pt.F * (1.0 - sel_all))
                prev = keep.get(("t", ti))
                top = a >= pt.F * (1.0 - bw)
                if ("t", ti) in extra:  # the samples the last full trial step raised above the QP's level
                    pick |= extra[("t", ti)]
                    top |= extra[("t", ti)]
                if prev is not None:
                    pick[prev] = True
                    top[prev] = True
                k = np.flatnonzero(pick)
                if not k.size:
                    continue
                works.append(top[k])
                sg = np.where(y[k] >= 0, 1.0, -1.0)
                J = space.sample_jacobian(theta, t.signal, k, np.full(k.size, t.channel)) * (sg / r)[:, None]
                ids.append((("t", ti), k, np.full(k.size, t.channel), sg / r, sg))
                blocks_a.append(np.hstack([J, -np.ones((k.size, 1)), np.zeros((k.size, 1))]))
                blocks_b.append(-sg * y[k])
            for li, (lim, g, sc) in enumerate(zip(space.limits, pt.rows, scales, strict=True)):
                pick = _widen((g >= -sel) & _local_max(g), g, nb) | (g >= -sel_all)
                prev = keep.get(("l", li))
                top = g >= -bw
                if ("l", li) in extra:  # the limit samples the last full trial step violated
                    pick |= extra[("l", li)]
                    top |= extra[("l", li)]
                if prev is not None:  # flat C-order indices (the rows may be F-ordered: no reshape views)
                    at = np.unravel_index(prev, g.shape)
                    pick[at] = True
                    top[at] = True
                kk, jj = np.nonzero(pick)
                if not kk.size:
                    continue
                works.append(top[kk, jj])
                ch = np.asarray(lim.channels)[jj]
                J = space.sample_jacobian(theta, lim.signal, kk, ch, move=lim.move) * (lim.sign / sc)
                ids.append((("l", li), np.ravel_multi_index((kk, jj), g.shape), ch, np.full(kk.size, lim.sign / sc),
                            np.ones(kk.size)))
                blocks_a.append(np.hstack([J, np.zeros((kk.size, 1)), -np.ones((kk.size, 1))]))
                blocks_b.append(-g[kk, jj] - margin)
            A = np.vstack(blocks_a)
            b = np.concatenate(blocks_b)
            maxrows = max(maxrows, A.shape[0])
            # ---- the convexified diagonal curvature of the Lagrangian
            if lam_w:
                hd = _curvature(space.phase_hessian_diagonal(theta, lam_w), o["curvature"], o["damping"],
                                o["curvature_negative"])
            else:
                hd = np.full(n, o["damping"])
            h = np.concatenate([hd, [0.0, 0.0]])
            cost = np.zeros(n + 2)
            cost[n], cost[n + 1] = 1.0, rho
            lo = np.concatenate([np.full(n, -radius), [-np.inf, 0.0]])
            hi = np.concatenate([np.full(n, radius), [np.inf, np.inf]])
            m0 = pt.merit(rho)
            t1 = time.process_time()
            # the IP starts from the zero step with the level and the slack just above every row
            nt = sum(k.size for (kind, _i), k, *_ in ids if kind == "t")
            xs0 = np.zeros(n + 2)
            xs0[n] = float(np.max(-b[:nt], initial=0.0)) + 1e-3
            xs0[n + 1] = max(0.0, float(np.max(-b[nt:], initial=0.0))) + 1e-3
            if band is None:
                x, z, qst, qn = dense_qp(h, cost, A, b, lo, hi, tol=o["qp_tol"], max_iter=o["qp_max_iter"], x0=xs0)
                qrounds += 1
                qrows += b.size
            elif o["working_set_grow"]:
                qinfo = {}
                x, z, qst, qn = dense_qp(h, cost, A, b, lo, hi, tol=o["qp_tol"], max_iter=o["qp_max_iter"], x0=xs0,
                                         work=np.concatenate(works), info=qinfo)
                qrounds += 1
                qrows += qinfo["rows"]
            else:
                x, z, qst, qn, qinfo = working_set_qp(h, cost, A, b, lo, hi, np.concatenate(works),
                                                      tol=o["qp_tol"], max_iter=o["qp_max_iter"], x0=xs0)
                qrounds += qinfo["rounds"]
                qrows += qinfo["rows"]
            t_qp += time.process_time() - t1
            qp_its += qn
            qsolves += 1
            if qst == "failed":
                radius *= 0.25
                if radius < 1e-9:
                    break
                continue
            d, tau, s_ = x[:n], float(x[n]), float(x[n + 1])
            # ---- multipliers for the next curvature and the rows to keep
            keep, lam_w = {}, {}
            slack = b - A @ x
            act = z > slack  # active: the multiplier above the row's slack
            pos = 0
            for (kind, i), k, c, fac, _sg in ids:
                zb = z[pos: pos + k.size]
                on = act[pos: pos + k.size]
                pos += k.size
                if not on.any():
                    continue
                keep[(kind, i)] = k[on]
                if kind == "t":
                    sig = space.targets[i].signal
                    G = lam_w.setdefault(sig, np.zeros((space.Ns, space.widths[sig])))
                    np.add.at(G, (k[on], c[on]), zb[on] * fac[on])
                else:
                    lim = space.limits[i]
                    W = np.zeros((space.Ns, len(lim.channels)))
                    W.reshape(-1)[k[on]] = zb[on] / scales[i]
                    Gl = np.asarray(lim.adjoint(W, space.widths[lim.signal]))
                    lam_w[lim.signal] = lam_w.get(lim.signal, 0.0) + Gl
            # ---- predicted decrease of the merit and the line search
            lin_pred = m0 - (tau + rho * s_)
            pred = lin_pred - 0.5 * float(np.sum(hd * d * d))
            if lin_pred <= o["tol"] * max(1.0, pt.F):
                converged = True
                break
            alpha = 1.0
            accepted = corrected = False
            cand = _Point(space, theta + d, rms, scales)
            full_ok = cand.merit(rho) <= m0 - 1e-4 * lin_pred
            extra = _trial_rows(cand, tau, nb) if o["trial_rows"] == "full" or (
                o["trial_rows"] == "rejected" and not full_ok) else {}
            if full_ok:
                accepted = True
            elif o["correction"] == "projection" and act.any():
                dc = _projection_correction(A[act, :n], _row_values(cand, ids, margin)[act] + b[act] - A[act, :n] @ d,
                                            hd, d, radius)
                if dc is not None:
                    cand2 = _Point(space, theta + dc, rms, scales)
                    corr += 1
                    if cand2.merit(rho) <= m0 - 1e-4 * lin_pred:
                        accepted, cand, d, corrected = True, cand2, dc, True
                        corr_ok += 1
            if not accepted and o["soc"]:  # a second-order correction: the same QP, the rows at the trial point
                b2 = -_row_values(cand, ids, margin) + A[:, :n] @ d
                t1 = time.process_time()
                x2, _z2, qst2, qn2 = dense_qp(h, cost, A, b2, lo, hi, tol=o["qp_tol"], max_iter=o["qp_max_iter"])
                t_qp += time.process_time() - t1
                qp_its += qn2
                socs += 1
                if qst2 != "failed":
                    cand2 = _Point(space, theta + x2[:n], rms, scales)
                    if cand2.merit(rho) <= m0 - 1e-4 * lin_pred:
                        accepted, cand, d = True, cand2, x2[:n]
                        socs_ok += 1
            while not accepted and alpha >= 1e-4:
                alpha *= 0.5
                cand = _Point(space, theta + alpha * d, rms, scales)
                if cand.merit(rho) <= m0 - 1e-4 * alpha * lin_pred:
                    accepted = True
            if not accepted:
                radius = max(0.25 * radius, 1e-9)
                if radius <= 1e-9:
                    break
                continue
            pt = cand
            hist.append(pt.F)
            steps.append((alpha, radius, float(lin_pred), corrected))
            if pt.viol <= feas and pt.F < best[0]:
                best = (pt.F, pt.theta.copy())
            step = float(np.max(np.abs(alpha * d)))
            if alpha == 1.0 and step >= 0.9 * radius:
                radius = min(2.0 * radius, o["radius_max"])
            elif o["radius_rule"] == "step" and alpha < 1.0:  # the next box: the step the line search accepted
                radius = max(step, 1e-9)
            elif alpha < 0.25:
                radius = max(0.5 * radius, 1e-9)
            best_hist.append(best[0])
            K = o["stall_iter"]
            if (K and len(best_hist) > K and pt.viol <= feas and np.isfinite(best_hist[-1 - K])
                    and best_hist[-1 - K] - best[0] <= o["stall_tol"] * best[0]):
                stalled = True  # the stagnation stop: feasible, and the best design no longer improving
                break
        if stalled:
            break
    out = best[1] if np.isfinite(best[0]) else pt.theta
    fin = _Point(space, out, rms, scales)
    if fin.viol > feas:
        status = "infeasible"
    else:  # optimal only when the design returned is the point the iteration converged at
        status = "optimal" if converged and np.array_equal(out, pt.theta) else "acceptable"
    stats.update({"iterations": total, "qp_iterations": qp_its, "rows": maxrows, "objective": hist, "steps": steps,
                  "violation": fin.viol, "predicted": float(pred), "converged": converged, "seconds_qp": t_qp,
                  "soc": socs, "soc_accepted": socs_ok,
                  "corrections": corr, "corrections_accepted": corr_ok, "penalty": rho,
                  "restoration_iterations": restoring, "qp_rounds": qrounds, "qp_rows_mean": qrows / max(qsolves, 1),
                  "radius": radius, "stalled": stalled})
    return out, status, stats


class ReducedSQPBackend(Backend):
    """The exact min-max crest factor (or peak) with move and amplitude limits by sequential QP in the phases
    (see the module notes): the diagonal Lagrangian curvature by FFT, dense interior-point QPs on the rows near
    the active peaks, a line search on the exact merit."""

    name = "reduced-sqp"
    accepts_text = ("one min-max objective (crest factor or peak) of signals linear in one multisine's line "
                    "coefficients (a Multisine with free phases only, through LinearSteadyState/Gain blocks), "
                    "with move and amplitude limits")
    requires = ("scipy",)
    native_solves = False

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        if S.MINMAX not in formulation.structure:
            return False, f"the objective declares no '{S.MINMAX}'"
        try:
            sqp_space(formulation)
        except InputError as exc:
            return False, str(exc)
        return True, ""

    def accepts_auto(self, formulation: Formulation) -> tuple[bool, str]:
        """What ``solver="auto"`` hands this backend: a constrained min-max crest factor (a ``crest-factor``
        objective with at least one limit block) that :meth:`accepts` takes."""
        st = formulation.structure
        if S.CREST_FACTOR not in st or S.LIMITS not in st:
            return False, f"auto takes reduced-sqp for constrained crest factors ('{S.CREST_FACTOR}' and " \
                          f"'{S.LIMITS}')"
        return self.accepts(formulation)

    def check_options(self, options: dict[str, Any]) -> None:
        check_reduced_sqp_options(dict(options))

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        from crident.solvers.reduced_al import reduced_solution

        return reduced_solution(
            formulation, x0, options, sqp_space, reduced_sqp,
            lambda status, stats: f"reduced-sqp: {status} after {stats['iterations']} iterations, largest relative "
                                  f"violation {stats['violation']:.3g}, predicted decrease {stats['predicted']:.3g}"
                                  f"{' (stagnation stop)' if stats.get('stalled') else ''}")
