"""The Weyl-discrepancy design of Chapter 5, Section 3 (5.12)-(5.21): outputs spread evenly over a box.

The design asks for an input whose output samples ``y(k)`` fill the box ``[-C_1, C_1) x ... x [-C_p, C_p)``
as uniformly as possible (data-centric design for local, Model-on-Demand estimation).  The outputs are
mapped to the unit box by (5.18), ``y_hat_c = (y_c + C_c) / (2 C_c)``, and the Weyl sums of (5.7)-(5.8),

    ``S_cos(l) = sum_k cos(2 pi l . y_hat(k))``,   ``S_sin(l) = sum_k sin(2 pi l . y_hat(k))``,

over the second of two cycles of the response from rest (the first absorbs the transient) are bounded by
the objective ``t`` for every ``l`` of ``W = {l in {-L..L}^p, l != 0}`` (5.19)-(5.20); ``min t`` with
``t >= epsilon`` (5.21).

Blocks (each written once against the algebra, so every smooth backend takes them):

* :class:`FromRest`: the predictor of the thesis' (5.14)-(5.15): a linear model (anything with a discrete
  state space, ``discretize(T)``: :class:`crident.plants.LinearPlant`, an ARX or MFD model) driven from rest
  by ``cycles`` periods of ``u``; it publishes the last cycle ``y`` and its moves ``dy`` (``y(k) - y(k-1)``,
  the first one reaching back into the previous cycle, (5.13)).  Exact: the folded impulse response.
* :class:`LoopFromRest`: the same for a closed loop, the multisine its reference ``r``: a
  :class:`crident.systems.DiscreteSS` from ``r`` to ``[y; u]`` (``crident.systems.interconnect(plant,
  controller).channels("r")``); publishes the last
  cycle's ``y``, ``dy``, ``u`` and ``du``, every move reaching back into the cycle before.  Exact: the second
  cycle of ``crident.control.simulate_loop`` from rest.  (:class:`~crident.formulations.ClosedLoop` is the
  loop's periodic steady state instead: a PI loop with the integral time 75 min at ``T = 15`` has a pole
  0.92 per sample, and its second cycle from rest is still far from periodic.)
* :class:`RecursionFromRest`: the same for a difference equation ``y(k) = f(y(k-1..), u(k..))`` written
  against the algebra (ARX, NARX), solved as equality constraints over all cycles with zero initial values.
* The NARX / ARX predictors of :mod:`crident.formulations.predictors` with ``transient="leading-cycle"``
  are the same for those models; they publish the second period only, so :func:`weyl_design` adds a
  :class:`LeadingCycleMoves` beside them: the second period's moves from rest (the first one against the
  last sample of the first period), which ``max_dy`` limits.
* :class:`WeylDiscrepancy`: the objective (5.21) on any published signal, so any predictor block that
  publishes ``y`` plugs in (:class:`FromRest`, :class:`RecursionFromRest`, or the periodic steady state of
  :class:`~crident.formulations.LinearSteadyState`, :class:`~crident.formulations.Recursion` and
  :class:`~crident.formulations.ClosedLoop`: the limit of the second cycle as the transient dies out).
* :class:`CrestFactorBound`: ``CF(x_c) <= c_max`` beside the discrepancy (``x^2 / mean(x^2) <= c_max^2``,
  rows in units of ``CF^2`` whatever the amplitude).

Limits (5.12)-(5.13) in :func:`weyl_design`: ``max_abs_u`` and ``max_abs_y`` on the published cycle; ``max_du``
on the periodic moves of ``u`` (the input is periodic, so they are the second cycle's), or on a loop's
published ``du`` (:class:`LoopFromRest`); ``max_dy`` on the predictor's published moves of the last cycle
(:class:`FromRest`, :class:`LoopFromRest`, :class:`LeadingCycleMoves`) or, for a periodic predictor, on the
periodic moves of ``y``.  A shifted or zippered layout (no free amplitude) gives a phases-only design
(:func:`weyl_start_points` then draws phases only).

Two-sided rows by default; the thesis' one-sided print is a slip.  (5.21) prints ``S_cos(l) <= t`` and
``S_sin(l) <= t``.  The rows come from (5.7)-(5.8), whose limits are 0, and the text says the optimiser
"minimizes the sum" and that finite data can only make "this sum small enough": a size, not a sign.  Weyl's
criterion (5.6), Erdos-Turan-Koksma and Koksma-Hlawka read the data only through ``|S(l)|``.  ``S(-l)`` is the
complex conjugate of ``S(l)``, so over the symmetric ``W`` the printed sine rows bound ``|S_sin(l)|`` in effect,
but ``S_cos(-l) = S_cos(l)``: the cosine sums are bounded from above only, and a cosine sum near ``-N`` (points
avoiding the crests of that wave) passes every row.  ``two_sided=True`` (the default) bounds ``|S_cos|`` and
``|S_sin|`` (over the full ``W``, ``L = 6``, ``p = 2``: 168 vectors, 672 rows, each ``+-l`` pair's rows equal;
``half=True`` writes each pair once, 336 rows, the same feasible set: from one quick Pareto start of five Ipopt
then failed where the full set did not, so the full set stays the default).  ``two_sided=False`` is the print,
kept for sensitivity runs (168 vectors, 336 rows; with ``half=True`` one ``l`` of each pair, whose sine rows are
then written two-sided and cosine rows one-sided: the same feasible set as the print with fewer rows).

The input is the multisine (5.16) on the modified zippered harmonics (5.17) with every amplitude and phase
free (:func:`weyl_layout`: the correlated harmonics carry an independent amplitude and phase per channel,
as the thesis' ``alpha_ji``, ``phi_ji``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.algebra import Context, SignalInfo
from crident.formulations.blocks import (
    AmplitudeLimit,
    Block,
    CrestFactor,
    MoveLimit,
    Multisine,
    _check_names,
    _DifferenceEquation,
    _finite_values,
    _limit_array,
    _names,
    check_name,
)
from crident.formulations.core import Formulation
from crident.formulations.predictors import NARXPredictor

from crident.errors import InputError, SolveFailed, as_float_array, require_finite
from crident.signals.layout import Layout, Line
from crident.signals.limits import require_int
from crident.signals.uniformity import weyl_set
from crident.systems import to_discrete

__all__ = ["CrestFactorBound", "FromRest", "LeadingCycleMoves", "LoopFromRest", "RecursionFromRest",
           "WeylDiscrepancy", "min_cf_y_from_rest", "weyl_design", "weyl_feasible_start", "weyl_feasible_starts",
           "weyl_layout", "weyl_start_points"]


# ------------------------------------------------------------------------------------------ layout
def weyl_layout(channels: int, Ns: int, T: float, ns: int, amplitude: float | Sequence[float] = 1.0,
                bounds: tuple[float, float] = (0.0, 1.0)) -> Layout:
    """The harmonics of (5.16)-(5.17) with every amplitude and phase free.

    Harmonic ``i = 1 .. (m+1) ns``; channel ``j`` (1-based) has the uncorrelated harmonics ``j, (m+1)+j, ...,
    (m+1)(ns-1)+j`` and the correlated harmonics ``m+1, 2(m+1), ..., ns(m+1)``, which every channel shares
    (the modified zippered spectrum).  Each (harmonic, channel) is its own line (role ``"snow"``) with a free
    phase and a free amplitude ``scale * amplitude_j``, ``scale`` in ``bounds``: the thesis'
    ``sqrt(2 alpha_ji)`` and ``phi_ji``, the correlated ones independent per channel.

    Parameters
    ----------
    channels : int
        Inputs ``m >= 1``.
    Ns : int
        Samples per period; ``(m+1) ns < Ns/2``.
    T : float
        Sampling time (min), ``> 0``.
    ns : int
        Groups of ``m + 1`` harmonics (``n_s`` of (5.16)), ``>= 1``.
    amplitude : float or sequence of float
        Largest cosine amplitude of a line per channel (units of ``u``), ``> 0``.
    bounds : (float, float)
        Bounds of the free scale, ``0 <= low <= high``.

    Returns
    -------
    Layout
        ``kind="weyl"``, ``2 m ns`` lines (``m`` lines per correlated harmonic).
    """
    m = require_int("channels", channels, 1, what="number of inputs m")
    Ns = require_int("Ns", Ns, 4, what="samples per period")
    T = require_finite("T", T, positive=True)
    ns = require_int("ns", ns, 1, what="groups of m+1 harmonics (n_s of (5.16))")
    top = (m + 1) * ns
    if 2 * top >= Ns:
        raise InputError(f"ns = {ns}: the highest harmonic (m+1) ns = {top} must be below Ns/2 = {Ns / 2}")
    amp = as_float_array("amplitude", amplitude, finite=False).reshape(-1)
    if amp.size == 1:
        amp = np.full(m, amp[0])
    if amp.shape != (m,) or not np.all(np.isfinite(amp) & (amp > 0)):
        raise InputError(f"amplitude must be > 0, a scalar or one per channel ({m}), got {amplitude!r}")
    lo, hi = (require_finite("bounds[0]", bounds[0]), require_finite("bounds[1]", bounds[1]))
    if not 0.0 <= lo <= hi:
        raise InputError(f"bounds must satisfy 0 <= low <= high, got {bounds!r}")
    lines = []
    for i in range(1, top + 1):
        r = i % (m + 1)
        for j in range(m):
            if r == 0 or r == j + 1:
                lines.append(Line(index=i, role="snow", channels=(j,), amplitude=(float(amp[j]),), offset=(0.0,),
                                  bounds=(lo, hi)))
    meta = {"ns": ns, "amplitude": amp.tolist(), "bounds": [lo, hi], "equation": "(5.16)-(5.17)",
            "correlated": [(m + 1) * k for k in range(1, ns + 1)]}
    return Layout(Ns=Ns, T=T, channels=m, lines=tuple(lines), kind="weyl", meta=meta)


def weyl_start_points(layout: Layout, starts: int, seed: int = 0, scale: tuple[float, float] = (0.0, 1.0),
                      signal: str = "u", formulation: Formulation | None = None,
                      fraction: float = 0.5) -> list[dict[str, np.ndarray]]:
    """Seeded start points of a :func:`weyl_layout` multisine: phases uniform in ``[0, 2 pi)``, scales uniform
    in ``scale``; with ``formulation``, every start's scales are then multiplied by one factor so that each
    limit of the model (:class:`~crident.formulations.AmplitudeLimit`, :class:`~crident.formulations.MoveLimit`)
    is met with the margin ``fraction`` (``max|x| <= fraction * limit``).

    The scaling is exact for linear predictors (every signal is linear in the scales at fixed phases): a
    start inside the limits, where a random start on Model0 has outputs a hundred times the box (its gain
    spans two decades) and Ipopt spends hundreds of iterations regaining feasibility.

    Start ``i`` draws from ``numpy.random.default_rng(SeedSequence(seed).spawn(starts)[i])``.

    Returns
    -------
    list of dict
        ``{"<signal>.phase": (n_lines,), "<signal>.scale": (n_lines,)}`` per start, for ``solvers.solve(x0=)``.
    """
    starts = require_int("starts", starts, 1, what="number of starts")
    frac = require_finite("fraction", fraction, positive=True)
    n = layout.n_lines
    out = []
    for ss in np.random.SeedSequence(seed).spawn(starts):
        rng = np.random.default_rng(ss)
        x0 = {f"{signal}.phase": rng.uniform(0.0, 2.0 * np.pi, n),
              f"{signal}.scale": rng.uniform(scale[0], scale[1], n)}
        if not layout.free_mask.any():  # no free amplitude (a shifted or zippered grid): phases only
            del x0[f"{signal}.scale"]
        if formulation is not None and f"{signal}.scale" in x0:
            x0[f"{signal}.scale"] = x0[f"{signal}.scale"] * min(1.0, frac * _limit_ratio(formulation, x0))
        out.append(x0)
    return out


def weyl_feasible_start(formulation: Formulation, start: dict[str, np.ndarray], *, signal: str = "u",
                        shrink: float = 0.7, tries: int = 60, tol: float = 1e-9) -> dict[str, np.ndarray]:
    """A start of ``formulation`` that meets every constraint: ``start``'s line scales shrunk until it does, the
    other variables completed.

    The start (normally one of :func:`weyl_start_points`) is evaluated with numpy
    (:meth:`~crident.formulations.Formulation.evaluate`: the predictor's lifted outputs from its own
    recursion, unnamed variables from their initialisers); while a residual is not finite or exceeds ``tol``,
    the scales ``<signal>.scale`` are multiplied by ``shrink`` (at most ``tries`` times).  A NARX predictor can
    diverge on a large random start, where the limit scaling of :func:`weyl_start_points` sees no finite peak;
    a linear one is feasible at once.  The epigraph variable ``t`` of a :class:`WeylDiscrepancy` objective is
    set to the start's own objective (``max(eps, largest sum)``), so that Ipopt starts feasible.

    Parameters
    ----------
    formulation : Formulation
        The design (e.g. of :func:`weyl_design`).
    start : dict
        Variable values by name, with ``<signal>.scale`` (a phases-only start cannot be shrunk).
    signal : str
        The multisine's signal name.
    shrink : float
        Factor in ``(0, 1)`` of each shrinking.
    tries : int
        Largest number of shrinkings (``>= 1``).
    tol : float
        Largest residual accepted (``>= 0``), in the model's units.

    Returns
    -------
    dict
        Every variable of the model by name (arrays), for ``solvers.solve(x0=)``.

    Raises
    ------
    InputError
        A bad ``shrink``, ``tries`` or ``tol``, or a start without ``<signal>.scale``.
    SolveFailed
        No feasible start after ``tries`` shrinkings.
    """
    shrink = require_finite("shrink", shrink, positive=True)
    if not shrink < 1.0:
        raise InputError(f"shrink must be a factor in (0, 1), got {shrink}")
    tries = require_int("tries", tries, 1, what="number of shrinkings")
    tol = require_finite("tol", tol, nonnegative=True)
    x = {k: np.array(v, dtype=float) for k, v in start.items()}
    key = f"{signal}.scale"
    if key not in x:
        raise InputError(f"start has no {key!r} (the line scales to shrink); it names {sorted(x)}")
    for _ in range(tries):
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ev = formulation.evaluate(x)
        res = np.array(list(ev.residuals.values()), dtype=float)
        if np.all(np.isfinite(res)) and res.max(initial=0.0) <= tol:
            full = dict(ev.values)
            names = formulation.variable_specs()
            for b in formulation.blocks:
                if isinstance(b, WeylDiscrepancy) and f"{b.name}.t" in names:
                    full[f"{b.name}.t"] = np.array([ev.objective])
            return full
        x[key] = x[key] * shrink
    raise SolveFailed(f"no feasible Weyl start after {tries} shrinkings of the line scales by {shrink}")


def weyl_feasible_starts(formulation: Formulation, starts: int, seed: int = 0, *, signal: str = "u",
                         shrink: float = 0.7, tries: int = 60, tol: float = 1e-9) -> list[dict[str, np.ndarray]]:
    """Seeded feasible starts of a Weyl design: :func:`weyl_start_points` of the model's multisine (scaled into
    its limits), each made feasible by :func:`weyl_feasible_start`.

    Parameters
    ----------
    formulation : Formulation
        The design; its :class:`~crident.formulations.Multisine` named ``signal`` gives the layout.
    starts, seed : int
        Of :func:`weyl_start_points`.
    signal, shrink, tries, tol
        Of :func:`weyl_feasible_start`.

    Returns
    -------
    list of dict
        ``starts`` complete start points (every variable), for ``solvers.solve(x0=)``.
    """
    lay = next((b.layout for b in formulation.blocks if isinstance(b, Multisine) and b.name == signal), None)
    if lay is None:
        raise InputError(f"formulation has no Multisine named {signal!r} to draw the starts of")
    return [weyl_feasible_start(formulation, x0, signal=signal, shrink=shrink, tries=tries, tol=tol)
            for x0 in weyl_start_points(lay, starts, seed=seed, signal=signal, formulation=formulation)]


def _limit_ratio(formulation: Formulation, x0: dict[str, np.ndarray]) -> float:
    """``min over limits of limit / max|x|`` at the start ``x0`` (``inf`` when nothing is limited)."""
    from crident.formulations.algebra import NumpyOps

    ctx = formulation.build(NumpyOps(), values=dict(x0), rng=np.random.default_rng(0))
    ratio = np.inf
    for b in formulation.blocks:
        if isinstance(b, AmplitudeLimit | MoveLimit):
            x = np.asarray(ctx.signals[b.signal], dtype=float)
            if isinstance(b, MoveLimit):
                x = x - np.roll(x, 1, axis=0)
                lim = np.broadcast_to(np.asarray(b.max_move, dtype=float), (x.shape[1],))
            else:
                lo, hi = b.bounds(x.shape[1])
                lim = np.minimum(np.abs(lo), np.abs(hi))
            peak = np.abs(x).max(axis=0)
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(peak > 0, lim / peak, np.inf)
            ratio = min(ratio, float(np.min(r)))
    return ratio


# --------------------------------------------------------------------------------------- predictors
def _delay_rows(ctx: Context, x: Any, d: int) -> Any:
    """``out[k] = x[k - d]`` for ``k >= d`` and 0 before (a shift from rest, not periodic)."""
    if d == 0:
        return x
    n, c = ctx.ops.nrows(x), ctx.ops.ncols(x)
    mask = np.ones((n, c))
    mask[: min(d, n)] = 0.0
    return ctx.ops.roll(x, d) * ctx.const(mask)


@dataclass
class FromRest(Block):
    """Predictor block: a linear model driven from rest by ``cycles`` periods of the input; publishes the last.

    ``y(k) = sum_{j=0}^{k} h(j) u(k - j)`` with the Markov parameters ``h(0) = D``, ``h(j) = C A^(j-1) B`` of
    the model's ``discretize(T)`` and ``u`` the periodic input (one period given), from a zero state, for
    ``k = 0 .. cycles Ns - 1``.  The last cycle, ``k = (cycles-1) Ns .. cycles Ns - 1``, is folded onto the
    period: ``y_last = sum_j M_j u_j`` with constant ``(Ns, Ns)`` matrices, exact to rounding.

    Parameters
    ----------
    plant : object
        ``discretize(T) -> (A, B, C, D)`` (a :class:`crident.plants.LinearPlant`, ARX or MFD model).
    input : str
        The periodic input signal, one period ``(Ns, m)``.
    name : str
        Published output: the last cycle ``(Ns, p)`` (5.14)-(5.15).
    moves : str or None
        Published moves of the output, ``y(k) - y(k-1)`` for the ``Ns`` samples of the last cycle, the first
        one against the last sample of the cycle before ((5.13): ``k = Ns-1 .. 2Ns-2``); ``None``: not published.
    cycles : int
        Periods simulated, ``>= 1`` (the thesis: 2).
    T : float, optional
        Sampling time (min); default the input's line form's ``T`` (a :class:`Multisine`).
    unlifted : str, optional
        Also publish the last cycle under this name as the expression in the decision variables, never
        lifted.  Where the formulation lifts signals, ``y`` is a lifted block (limits on it have two nonzeros a
        row) while a block that reads every sample in every row, such as :class:`WeylDiscrepancy`, is
        cheaper on the unlifted expression: its Jacobian has ``2 n_lines`` columns instead of ``p Ns`` (L = 6,
        Ns = 210: 45 696 instead of 141 120 nonzeros; a third of Ipopt's time per iteration).

    Notes
    -----
    When the input carries a line form (a :class:`Multisine`), the output is mapped from the line vector
    ``w`` directly (``y_c = (sum_j M_cj S_j) w`` with ``u_j = S_j w``), so it does not depend on ``u``'s lifted
    samples.
    """

    plant: Any
    input: str = "u"
    name: str = "y"
    moves: str | None = "dy"
    cycles: int = 2
    T: float | None = None
    unlifted: str | None = None

    _reads, _structure = "input", frozenset({S.SMOOTH, S.LINEAR, S.PREDICTOR})

    def __post_init__(self) -> None:
        if not callable(getattr(self.plant, "discretize", None)):
            raise InputError(f"FromRest.plant must have discretize(T) -> (A, B, C, D), got {type(self.plant).__name__}")
        check_name(self.input, "FromRest.input")
        check_name(self.name, "FromRest.name")
        if self.moves is not None:
            check_name(self.moves, "FromRest.moves")
            if self.moves in (self.name, self.input):
                raise InputError(f"FromRest.moves must differ from the output and the input, got {self.moves!r}")
        self.cycles = require_int("FromRest.cycles", self.cycles, 1, what="periods simulated from rest")
        if self.T is not None:
            self.T = require_finite("FromRest.T", self.T, positive=True)
        self._cache: dict[tuple[int, float], np.ndarray] = {}

    @property
    def publishes(self) -> tuple[str, ...]:
        out = (self.name,) if self.moves is None else (self.name, self.moves)
        return out if self.unlifted is None else (*out, self.unlifted)

    def matrices(self, Ns: int, T: float) -> np.ndarray:
        """The folded responses ``M[c, j]`` of shape ``(p, m, Ns + 1, Ns)``: row ``r`` is the output at
        ``k = (cycles-1) Ns - 1 + r`` (row 0 is the sample before the last cycle, all zeros when
        ``cycles == 1``), column ``i`` the input sample ``u_j(i)`` of the period."""
        key = (int(Ns), float(T))
        if key in self._cache:
            return self._cache[key]
        ss = to_discrete(self.plant, T)
        A, B, C, D = ss.A, ss.B, ss.C, ss.D
        p, m = C.shape[0], B.shape[1]
        N = self.cycles * Ns
        h = np.empty((N, p, m))
        h[0] = D if D.shape == (p, m) else np.zeros((p, m))
        AkB = B.copy()
        for j in range(1, N):
            h[j] = C @ AkB
            AkB = A @ AkB
        M = np.zeros((p, m, Ns + 1, Ns))
        first = (self.cycles - 1) * Ns - 1
        for r in range(Ns + 1):
            k = first + r
            if k < 0:
                continue
            lags = np.arange(k + 1)
            np.add.at(M[:, :, r, :], (slice(None), slice(None), (k - lags) % Ns), np.moveaxis(h[lags], 0, -1))
        self._cache[key] = M
        return M

    def predict(self, u: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
        """Numpy: the last cycle ``y`` and its moves ``dy`` for one period ``u`` ``(Ns, m)``."""
        u = np.asarray(u, dtype=float)
        M = self.matrices(u.shape[0], T)
        yf = np.einsum("cjri,ij->rc", M, u)
        return yf[1:], np.diff(yf, axis=0)

    def _folded(self, ctx: Context) -> tuple[Any, int]:
        """The expression of the ``Ns + 1`` output samples ``k = (cycles-1) Ns - 1 .. cycles Ns - 1`` (every
        output of the model, ``(Ns + 1, q)``) and ``Ns``."""
        u = ctx.signal(self.input)
        info = ctx.signal_info[self.input]
        T = self.T if self.T is not None else (info.lines.T if info.lines is not None else None)
        if T is None:
            raise InputError(f"{type(self).__name__}({self.name!r}) needs T: its input {self.input!r} has no line form")
        ops = ctx.ops
        Ns = ops.nrows(u)
        M = self.matrices(Ns, T)
        p, m = M.shape[:2]
        if ops.ncols(u) != m:
            raise InputError(f"{type(self).__name__}({self.name!r}): the model takes {m} inputs, signal "
                             f"{self.input!r} has {ops.ncols(u)} channels")
        form = info.lines
        cols = []
        if form is not None and form.w is not None and form.channels == m:
            # u_j = S_j w (the line form): y_c = (sum_j M_cj S_j) w, one dense (Ns+1, 2n) map per output,
            # independent of u's samples (lifted or not)
            S = form.matrices()
            for c in range(p):
                cols.append(ops.matmul(sum(np.asarray(S[j].T @ M[c, j].T).T for j in range(m)), form.w))
        else:
            for c in range(p):
                acc: Any = None
                for j in range(m):
                    term = ops.matmul(M[c, j], ops.column(u, j))
                    acc = term if acc is None else acc + term
                cols.append(acc)
        return ops.hstack(cols), Ns

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        yf, Ns = self._folded(ctx)
        p = ops.ncols(yf)
        if self.unlifted is not None:
            ctx.set_signal(self.unlifted, ops.rows(yf, np.arange(1, Ns + 1)), SignalInfo(_names(self.unlifted, p)),
                           liftable=False)
        if ctx.lift_signals:  # one lifted block of Ns + 1 samples; y and dy are then sparse in it
            yf = ctx.lift(f"{self.name}_samples", yf)
        y = ops.rows(yf, np.arange(1, Ns + 1))
        ctx.set_signal(self.name, y, SignalInfo(_names(self.name, p)), liftable=False)
        if self.moves is not None:
            dy = y - ops.rows(yf, np.arange(Ns))
            ctx.set_signal(self.moves, dy, SignalInfo(_names(self.moves, p)), liftable=False)

    def describe(self) -> dict[str, Any]:
        return {"block": "FromRest", "name": self.name, "input": self.input, "moves": self.moves,
                "cycles": self.cycles, "plant": getattr(self.plant, "name", type(self.plant).__name__)}


@dataclass
class LoopFromRest(FromRest):
    """Predictor block: a closed loop driven from rest by ``cycles`` periods of its reference; publishes the
    last cycle's plant output ``y`` (with its moves ``dy``) and control ``u`` (with its moves ``du``).

    ``plant`` is the loop as one discrete system from the reference ``r`` (``p`` channels) to the stacked
    outputs ``[y; u]`` (``p + m``), e.g. ``crident.systems.interconnect(plant, controller).channels("r")`` (a
    :class:`crident.systems.DiscreteSS`; the full loop has the inputs ``[r; d_u; d_y; v]``).  The folded
    impulse response of :class:`FromRest` makes the prediction exact: the second cycle of
    ``crident.control.simulate_loop`` from rest.  Unlike :class:`~crident.formulations.ClosedLoop` (the periodic
    steady state), the first cycle carries the loop's transient, and every move of the last cycle reaches back
    into the cycle before, ``du`` too (the control of a loop started from rest is not periodic).

    Parameters
    ----------
    plant : object
        ``discretize(T) -> (A, B, C, D)`` of the loop from ``r`` to ``[y; u]``.
    outputs : int
        ``p``: the first ``p`` outputs of the system are ``y``, the others ``u``.
    input : str
        The reference signal (default ``"r"``).
    name, moves, unlifted, cycles, T
        As :class:`FromRest` (``y``, ``dy``, the unlifted copy of ``y``).
    control, control_moves : str, str or None
        Names of the published ``u`` (the last cycle) and its moves (``None``: not published).
    """

    input: str = "r"
    outputs: int = 1
    control: str = "u"
    control_moves: str | None = "du"

    def __post_init__(self) -> None:
        super().__post_init__()
        self.outputs = require_int("LoopFromRest.outputs", self.outputs, 1, what="number of plant outputs p")
        check_name(self.control, "LoopFromRest.control")
        if self.control_moves is not None:
            check_name(self.control_moves, "LoopFromRest.control_moves")
        names = [n for n in (self.input, *self.publishes) if n is not None]
        if len(set(names)) != len(names):
            raise InputError(f"LoopFromRest: the reference and the published signals need distinct names, got {names}")

    @property
    def publishes(self) -> tuple[str, ...]:
        out = [self.name, self.moves, self.unlifted, self.control, self.control_moves]
        return tuple(n for n in out if n is not None)

    @property
    def input_moves(self) -> str | None:
        """The published moves of the control (what :func:`weyl_design` limits by ``max_du``)."""
        return self.control_moves

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        zf, Ns = self._folded(ctx)
        q, p = ops.ncols(zf), self.outputs
        if q <= p:
            raise InputError(f"LoopFromRest({self.name!r}): the loop has {q} outputs, needs p = {p} plant outputs "
                             f"and at least one control after them")
        if self.unlifted is not None:
            yu = ops.hstack([ops.column(zf, c) for c in range(p)])
            ctx.set_signal(self.unlifted, ops.rows(yu, np.arange(1, Ns + 1)), SignalInfo(_names(self.unlifted, p)),
                           liftable=False)
        if ctx.lift_signals:
            zf = ctx.lift(f"{self.name}_samples", zf)
        now, before = np.arange(1, Ns + 1), np.arange(Ns)
        for sig, mv, cols in ((self.name, self.moves, range(p)), (self.control, self.control_moves, range(p, q))):
            x = ops.hstack([ops.column(zf, c) for c in cols])
            cur = ops.rows(x, now)
            ctx.set_signal(sig, cur, SignalInfo(_names(sig, len(cols))), liftable=False)
            if mv is not None:
                ctx.set_signal(mv, cur - ops.rows(x, before), SignalInfo(_names(mv, len(cols))), liftable=False)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "block": "LoopFromRest", "outputs": self.outputs, "control": self.control,
                "control_moves": self.control_moves}


@dataclass
class LeadingCycleMoves(Block):
    """Signal block: the exact moves of the second period of a ``transient="leading-cycle"``
    :class:`~crident.formulations.NARXPredictor` / :class:`~crident.formulations.ARXPredictor`,
    ``y(k) - y(k-1)`` for ``k = Ns .. 2Ns-1`` of the run from rest, the first move against the last sample of
    the first period ((5.13)).  The predictor publishes only the second period; its recursion variable
    ``<predictor>.y`` (``2 Ns p`` samples, output-major) holds the sample before it, which this block reads.

    Parameters
    ----------
    predictor : str
        Name of the predictor block (and of its published output).
    name : str
        Published moves, ``(Ns, p)``.
    """

    predictor: str = "y"
    name: str = "dy"

    _reads, _publishes, _structure = "predictor", "name", frozenset({S.SMOOTH, S.LINEAR})

    def __post_init__(self) -> None:
        check_name(self.predictor, "LeadingCycleMoves.predictor")
        check_name(self.name, "LeadingCycleMoves.name")

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        y = ctx.signal(self.predictor)
        Ns, p = ops.nrows(y), ops.ncols(y)
        full = ctx.var_expr.get(f"{self.predictor}.y")
        if full is None or ops.nrows(full) != 2 * Ns * p:
            raise InputError(f"LeadingCycleMoves({self.name!r}): block {self.predictor!r} is not a leading-cycle "
                             f"NARX/ARX predictor (no recursion variable of 2 Ns p = {2 * Ns * p} samples)")
        n = 2 * Ns
        prev = ops.hstack([full[i * n + Ns - 1 : i * n + n - 1, :] for i in range(p)])
        ctx.set_signal(self.name, y - prev, SignalInfo(_names(self.name, p)), liftable=False)


@dataclass
class RecursionFromRest(_DifferenceEquation):
    """Predictor block: a difference equation from rest over ``cycles`` periods, the last one published.

    ``y(k) = f(ops, [y(k-1), .., y(k-na)], [u(k), .., u(k-nb+1)])`` for ``k = 0 .. cycles Ns - 1`` with every
    value before ``k = 0`` zero and ``u`` repeated each period; ``y`` over all cycles is a decision variable
    tied by equality constraints (as :class:`~crident.formulations.Recursion`, which is the periodic steady
    state).  ``f`` is written against the algebra, so ARX and NARX models plug in alike.

    Parameters
    ----------
    f : callable
        ``f(ops, y_past, u_past) -> (cycles Ns, p)``.
    outputs : int
        ``p >= 1``.
    na, nb : int
        Past outputs and input samples ``f`` receives.
    input, name, moves, cycles
        As in :class:`FromRest`.
    init : float
        Start value of ``y``.
    """

    moves: str | None = "dy"
    cycles: int = 2
    init: float = 0.0

    _reads, _structure = "input", frozenset({S.SMOOTH, S.PREDICTOR})

    def __post_init__(self) -> None:
        self._check_equation("RecursionFromRest")
        self.cycles = require_int("RecursionFromRest.cycles", self.cycles, 1, what="periods simulated from rest")
        self.init = require_finite("RecursionFromRest.init", self.init)
        if self.moves is not None:
            check_name(self.moves, "RecursionFromRest.moves")

    @property
    def publishes(self) -> tuple[str, ...]:
        return (self.name,) if self.moves is None else (self.name, self.moves)

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        u1 = ctx.signal(self.input)
        Ns = ops.nrows(u1)
        N = self.cycles * Ns
        u = ops.vstack([u1] * self.cycles) if self.cycles > 1 else u1
        yv = ctx.variable("y", N * self.outputs, init=self.init)
        y = ops.hstack([yv[j * N : (j + 1) * N, :] for j in range(self.outputs)])
        y_past = [_delay_rows(ctx, y, i + 1) for i in range(self.na)]
        u_past = [_delay_rows(ctx, u, j) for j in range(self.nb)]
        ctx.add_eq("dynamics", y - self.f(ops, y_past, u_past), 0.0)
        last = ops.rows(y, np.arange(N - Ns, N))
        ctx.set_signal(self.name, last, SignalInfo(_names(self.name, self.outputs)), liftable=False)
        if self.moves is not None:
            prev = ops.rows(y, np.arange(N - Ns - 1, N - 1)) if N > Ns else _delay_rows(ctx, last, 1)
            ctx.set_signal(self.moves, last - prev, SignalInfo(_names(self.moves, self.outputs)), liftable=False)


# ---------------------------------------------------------------------------------------- objective
@dataclass
class WeylDiscrepancy(Block):
    """Objective block (5.21): ``min t`` s.t. every Weyl cosine and sine sum of the signal is ``<= t``, ``t >= eps``.

    Parameters
    ----------
    signal : str
        The signal whose samples are the points (``(N, p)``), e.g. the last cycle ``y`` of :class:`FromRest`.
    box : float or sequence of float
        ``C_z > 0`` of (5.18) per channel: the points are ``(y + C) / (2 C)``, the box ``[-C, C)`` maps to
        ``[0, 1)``.
    L : int
        Frequency bound ``>= 1`` of (5.19).
    eps : float
        Lower bound ``epsilon > 0`` of ``t``.
    two_sided : bool
        ``True`` (default): ``|S_cos| <= t`` and ``|S_sin| <= t``; ``False``: the
        thesis' print ``S_cos <= t`` and ``S_sin <= t`` (a slip, see the module notes; a sensitivity run).
    half : bool
        One ``l`` of each ``+-l`` pair (same feasible set, see the module notes).
    mean : bool
        ``False`` (thesis): the plain sums over the ``N`` samples; ``True``: divided by ``N`` (the means of
        (5.7)-(5.8), ``t`` and ``eps`` then in ``[0, 1]`` whatever ``N``).
    name : str
        Block name.
    """

    signal: str = "y"
    box: float | Sequence[float] = 1.0
    L: int = 2
    eps: float = 1e-3
    two_sided: bool = True
    half: bool = False
    mean: bool = False
    name: str = "weyl"

    _reads, _structure = "signal", frozenset({S.SMOOTH, S.OBJECTIVE})

    def __post_init__(self) -> None:
        check_name(self.signal, "WeylDiscrepancy.signal")
        check_name(self.name, "WeylDiscrepancy.name")
        self.L = require_int("WeylDiscrepancy.L", self.L, 1, what="Weyl frequency bound of (5.19)")
        eps = require_finite("WeylDiscrepancy.eps", self.eps)
        if not eps > 0:
            raise InputError(f"WeylDiscrepancy.eps (epsilon, the lower bound of t in (5.21)) must be > 0, got {eps}")
        self.eps = eps
        try:
            box = np.asarray(self.box, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InputError(f"WeylDiscrepancy.box (C_z of (5.18)) must be numbers, got {self.box!r}") from exc
        if box.size == 0 or not np.all(np.isfinite(box) & (box > 0)):
            raise InputError(f"WeylDiscrepancy.box (C_z of (5.18)) must be finite and > 0, got {self.box!r}")
        self.box = box
        for k in ("two_sided", "half", "mean"):
            if not isinstance(getattr(self, k), bool | np.bool_):
                raise InputError(f"WeylDiscrepancy.{k} must be True or False, got {getattr(self, k)!r}")

    def vectors(self, p: int) -> np.ndarray:
        """The ``l`` of the constraints, ``(n_W, p)`` (:func:`crident.signals.uniformity.weyl_set`)."""
        return weyl_set(self.L, p, self.half)

    def _angles_np(self, y: np.ndarray) -> np.ndarray:
        C = _limit_array(self.box, y.shape[1], "WeylDiscrepancy.box")
        return 2.0 * np.pi * (((y + C) / (2.0 * C)) @ self.vectors(y.shape[1]).T)

    def sums(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Numpy: the cosine and sine sums ``(n_W,)`` each (divided by ``N`` when ``mean``)."""
        y = np.asarray(y, dtype=float)
        th = self._angles_np(y)
        k = 1.0 / y.shape[0] if self.mean else 1.0
        return k * np.cos(th).sum(axis=0), k * np.sin(th).sum(axis=0)

    def largest(self, y: np.ndarray) -> float:
        """The largest constrained sum: ``max(S_cos, S_sin)`` over ``W`` (and of their negatives where the
        rows are two-sided), the smallest ``t`` the point allows before the bound ``eps``."""
        c, s = self.sums(y)
        vals = [c, s]
        if self.two_sided:
            vals += [-c, -s]
        elif self.half:
            vals.append(-s)
        return float(np.max(np.concatenate(vals)))

    def objective_value(self, signals: dict[str, np.ndarray]) -> float:
        """``max(eps, largest sum)``: the optimal ``t`` for the signals."""
        return max(self.eps, self.largest(np.asarray(signals[self.signal], dtype=float)))

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        y = ctx.signal(self.signal)
        n, p = ops.nrows(y), ops.ncols(y)
        C = _limit_array(self.box, p, f"WeylDiscrepancy.box (signal {self.signal!r} has {p} channels)")
        W = self.vectors(p).astype(float)
        nW = W.shape[0]
        # 2 pi l . (y + C)/(2C) = y @ (pi W^T / C) + pi sum_c l_c
        K = np.pi * W.T / C[:, None]
        offset = np.pi * W.sum(axis=1)
        th = ops.rmatmul(y, K) + ctx.const(np.ones((n, 1)) @ offset[None, :])
        k = 1.0 / n if self.mean else 1.0
        sc = ops.sum_rows(ops.cos(th)) * k
        ss = ops.sum_rows(ops.sin(th)) * k

        def init_t(_rng: np.random.Generator, c: Context) -> np.ndarray:
            return np.array([self.objective_value({self.signal: np.asarray(c.signal(self.signal), dtype=float)})])

        t = ctx.variable("t", 1, lb=self.eps, init=init_t)
        tt = ctx.const(np.ones((1, nW))) * t[0, 0]
        ctx.add_le("cos_upper", sc - tt, 0.0)
        ctx.add_le("sin_upper", ss - tt, 0.0)
        if self.two_sided:
            ctx.add_le("cos_lower", -sc - tt, 0.0)
        if self.two_sided or self.half:
            ctx.add_le("sin_lower", -ss - tt, 0.0)
        ctx.minimize(t[0, 0])

    def describe(self) -> dict[str, Any]:
        return {"block": "WeylDiscrepancy", "name": self.name, "signal": self.signal,
                "box": np.asarray(self.box).tolist(), "L": self.L, "eps": self.eps, "two_sided": self.two_sided,
                "half": self.half, "mean": self.mean}


@dataclass
class CrestFactorBound(Block):
    """Limit block: ``CF(x_c) <= max_cf`` for every channel of the signals, as ``x_c(k)^2 / mean(x_c^2) <=
    max_cf^2`` (smooth, no square root; rows in units of ``CF^2`` whatever the amplitudes, so a residual of
    ``1e-8`` is one of ``CF^2``; undefined for a channel that is zero throughout, whose crest factor is too).

    Parameters
    ----------
    signals : sequence of str
        The bounded signals (``("u",)``, ``("y",)`` or both).
    max_cf : float
        The bound, ``>= 1`` (no signal has a crest factor below 1).
    """

    signals: Sequence[str] = ("y",)
    max_cf: float = 2.0
    name: str = ""

    _reads, _structure = "signals", frozenset({S.SMOOTH, S.LIMITS})

    def __post_init__(self) -> None:
        self.signals = _check_names((self.signals,) if isinstance(self.signals, str) else tuple(self.signals),
                                    "CrestFactorBound.signals")
        if not self.signals:
            raise InputError("CrestFactorBound.signals must name at least one signal")
        cf = require_finite("CrestFactorBound.max_cf", self.max_cf)
        if cf < 1.0:
            raise InputError(f"CrestFactorBound.max_cf must be >= 1 (max|x| >= rms(x)), got {cf}")
        self.max_cf = cf
        if not self.name:
            self.name = "cf_bound_" + "_".join(self.signals)
        check_name(self.name, "CrestFactorBound.name")

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        for s in self.signals:
            x = ctx.signal(s)
            n = ops.nrows(x)
            for c in range(ops.ncols(x)):
                col = ops.column(x, c)
                sq = col * col
                ms = ops.sum_rows(sq) * (1.0 / n)
                # x^2 / mean(x^2) <= c_max^2: in units of CF^2 whatever the amplitude, so the solver's
                # tolerance (1e-8) is one on CF^2 (x^2 - c^2 mean(x^2) <= 0 let a signal of amplitude 0.01
                # exceed the bound by 7e-4 within that tolerance)
                ctx.add_le(f"{s}{c + 1}", sq * (1.0 / ms[0, 0]) - ctx.const(np.full((n, 1), self.max_cf**2)), 0.0)

    def describe(self) -> dict[str, Any]:
        return {"block": "CrestFactorBound", "name": self.name, "signals": list(self.signals), "max_cf": self.max_cf}


# ---------------------------------------------------------------------------------------- designs
def _limit_blocks(max_abs_u: Any, max_du: Any, max_abs_y: Any, max_dy: Any, moves: str | None,
                  input_moves: str | None = None) -> list[Block]:
    out: list[Block] = []
    if max_abs_u is not None:
        out.append(AmplitudeLimit("u", max_abs=max_abs_u))
    if max_du is not None:
        if input_moves is not None:  # a control from rest (LoopFromRest): its own second-cycle moves
            _finite_values(max_du, "max_du", nonnegative=True)
            out.append(AmplitudeLimit(input_moves, max_abs=max_du, name="limit_move_u"))
        else:  # u is periodic: the periodic move is the second cycle's (5.13) exactly
            out.append(MoveLimit("u", max_du))
    if max_abs_y is not None:
        out.append(AmplitudeLimit("y", max_abs=max_abs_y))
    if max_dy is not None:
        if moves is not None:
            _finite_values(max_dy, "max_dy", nonnegative=True)
            out.append(AmplitudeLimit(moves, max_abs=max_dy, name="limit_move_y"))
        else:
            out.append(MoveLimit("y", max_dy))
    return out


def _predictor(plant: Any, predictor: Block | None, unlifted: str | None = None
               ) -> tuple[list[Block], str | None, str, str | None]:
    """The predictor's blocks, the name of the published moves of ``y`` (or ``None``), the signal the points
    are and the published moves of ``u`` (a control from rest, or ``None``).

    A leading-cycle NARX / ARX predictor gets a :class:`LeadingCycleMoves` beside it, so that ``max_dy``
    limits the moves of the second period from rest (the first one reaching into the first period) instead
    of its periodic moves."""
    if predictor is not None:
        if not isinstance(predictor, Block) or "y" not in predictor.publishes:
            raise InputError("predictor must be a Block that publishes 'y' (FromRest, RecursionFromRest, "
                             "LinearSteadyState, Recursion, ClosedLoop ...)")
        blocks: list[Block] = [predictor]
        moves = getattr(predictor, "moves", None)
        moves = moves if moves in predictor.publishes else None
        if (moves is None and isinstance(predictor, NARXPredictor) and predictor.transient == "leading-cycle"
                and predictor.name == "y"):
            blocks.append(LeadingCycleMoves("y", name="dy"))
            moves = "dy"
        points = getattr(predictor, "unlifted", None) or "y"
        du = getattr(predictor, "input_moves", None)
        return blocks, moves, points, du if du in predictor.publishes else None
    if plant is None:
        raise InputError("weyl_design needs a plant (with discretize(T)) or a predictor block")
    b = FromRest(plant, unlifted=unlifted)
    return [b], b.moves, unlifted or "y", None


def weyl_design(layout: Layout, plant: Any | None = None, *, L: int = 6, eps: float = 1e-3,
                box: float | Sequence[float] = 1.0, predictor: Block | None = None,
                max_abs_u: Any = None, max_du: Any = None, max_abs_y: Any = None, max_dy: Any = None,
                two_sided: bool = True, half: bool = False, mean: bool = False,
                max_cf_u: float | None = None, max_cf_y: float | None = None,
                signal: str = "u", lift: bool | None = None) -> Formulation:
    """The Weyl design (5.21) subject to (5.12)-(5.18).

    Parameters
    ----------
    layout : Layout
        The input harmonics, normally :func:`weyl_layout` (every amplitude and phase free).
    plant : object, optional
        A model with ``discretize(T)``; the predictor is then :class:`FromRest` (two cycles from rest, the
        second published as ``y`` with its moves ``dy``, and unlifted as ``y_points`` for the Weyl rows).
    L, eps, box, two_sided, half, mean
        Of :class:`WeylDiscrepancy` (``two_sided`` True by default; ``False`` is the thesis' one-sided print,
        a sensitivity run).  ``box`` is ``C_y``; normally ``max_abs_y`` too.
    predictor : Block, optional
        Any block publishing ``y`` instead: :class:`RecursionFromRest`, a leading-cycle
        :class:`~crident.formulations.NARXPredictor` / :class:`~crident.formulations.ARXPredictor` (named
        ``"y"``; a :class:`LeadingCycleMoves` is added for its second-period ``dy``), :class:`LoopFromRest` (a
        closed loop from rest, ``signal="r"``; give it ``unlifted="y_points"`` for the cheaper Weyl rows), or
        the periodic steady state of a :class:`~crident.formulations.LinearSteadyState`,
        :class:`~crident.formulations.ClosedLoop`...
    signal : str
        Name of the multisine's signal: ``"u"``, or the reference (``"r"``) of a closed-loop predictor.
    max_abs_u, max_du, max_abs_y, max_dy
        Limits (5.12)-(5.13) over the (second) cycle, scalar or per channel; ``None`` for none.  ``max_du``
        limits the periodic moves of ``u``, or the published ``du`` of a :class:`LoopFromRest`; ``max_dy`` the
        predictor's published moves (second cycle from rest), or the periodic moves of a periodic ``y``.
    max_cf_u, max_cf_y : float, optional
        :class:`CrestFactorBound` on ``u`` / ``y`` beside the discrepancy.
    lift : bool or None
        Of :class:`~crident.formulations.Formulation`.
    """
    pred, moves, points, du = _predictor(plant, predictor, unlifted="y_points")
    blocks: list[Block] = [Multisine(layout, free="phases+snow", name=signal), *pred,
                           WeylDiscrepancy(points, box=box, L=L, eps=eps, two_sided=two_sided, half=half, mean=mean),
                           *_limit_blocks(max_abs_u, max_du, max_abs_y, max_dy, moves, du)]
    if max_cf_u is not None:
        blocks.append(CrestFactorBound(("u",), max_cf_u))
    if max_cf_y is not None:
        blocks.append(CrestFactorBound(("y",), max_cf_y))
    return Formulation(blocks=blocks, name=f"Weyl discrepancy L={L} eps={eps:g}", lift=lift)


def min_cf_y_from_rest(layout: Layout, plant: Any | None = None, *, predictor: Block | None = None,
                       max_abs_u: Any = None, max_du: Any = None, max_abs_y: Any = None, max_dy: Any = None,
                       lift: bool | None = None) -> Formulation:
    """The comparison design: ``min max_c CF(y_c)`` on the same multisine, predictor and limits as
    :func:`weyl_design` (crest factor of the second cycle, rms lifted since the amplitudes are free)."""
    pred, moves, _points, du = _predictor(plant, predictor)
    blocks: list[Block] = [Multisine(layout, free="phases+snow", name="u"), *pred,
                           CrestFactor(("y",), lift_rms=True),
                           *_limit_blocks(max_abs_u, max_du, max_abs_y, max_dy, moves, du)]
    return Formulation(blocks=blocks, name="min CF(y), second cycle from rest", lift=lift)

