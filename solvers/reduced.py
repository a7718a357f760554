"""The reduced-space evaluator: a design's samples, crest factors and limit rows as functions of the phases.

For a formulation whose signals are linear in the line coefficients of one multisine -- a
:class:`~crident.formulations.Multisine` (free phases, optionally free snow amplitudes) read by linear
per-line blocks (a :class:`~crident.formulations.LinearSteadyState` plant, a
:class:`~crident.formulations.Gain` decoupler, chains of them) -- every signal carries a
:class:`~crident.formulations.algebra.LineForm`: channel ``c`` of signal ``s`` is

``x_sc(k) = Re sum_l C_s[l, c] z_l exp(j 2 pi i_l k / Ns)``,  ``z_l = a_l exp(j phi_l)``,

with the constant complex coefficients ``C_s`` of the form and the shared line vector ``z`` (scales
``a``, phases ``phi``).  So with the phases (and free scales) ``theta`` as the only variables:

* every sample of every signal is one inverse real FFT of the stacked coefficients (:meth:`ReducedSpace.samples`);
* the gradient of any smooth function ``f`` of the samples is one real FFT of ``df/dx`` back
  (:meth:`ReducedSpace.vjp`): ``df/dphi_l = -Im(z_l H_l)`` and ``df/da_l = Re(exp(j phi_l) H_l)``, with
  ``H_l = sum_sc C_s[l, c] conj(F_sc[i_l])`` and ``F_sc`` the DFT of ``df/dx_sc``;
* a Hessian-vector product is the directional derivative of that gradient, computed in forward mode on
  the same code (:class:`Dual` numbers through the FFTs; :meth:`ReducedSpace.hvp`).

Nothing is compiled and no symbolic graph is built: a value with its gradient costs a few FFTs of
``Ns`` samples per channel.

What is covered is read from the blocks' declared structure (:mod:`crident.formulations.structure`) and
from their documented attributes; anything else is refused with an :class:`~crident.errors.InputError`
naming the block:

* the source: one block declaring ``line-coefficients`` that reads nothing and declares no ``predictor``,
  with a ``layout`` and ``free_phases``/``free_scales`` (a :class:`~crident.formulations.Multisine`);
* predictors declaring ``linear``, ``predictor`` and ``line-coefficients`` whose published signals carry line
  forms, with no free variables and no inequality rows of their own (their line forms are read off a numpy
  build); equality rows are allowed where they define lifted variables whose solution is that line form, as
  a :class:`~crident.formulations.ClosedLoop`'s per-line loop equations (2.130)-(2.131) in periodic steady
  state;
* the time-domain stages of :mod:`crident.solvers.reduced_blocks`, after the line-form signals: the response
  from rest of :class:`~crident.formulations.FromRest` / :class:`~crident.formulations.LoopFromRest` (a
  constant folded map), a leading-cycle NARX / ARX :class:`~crident.formulations.NARXPredictor` (a forward
  recursion and an adjoint pass, ``O(N)`` per output) with its
  :class:`~crident.formulations.LeadingCycleMoves`, and the periodic steady state of an ARX predictor (one
  solve per DFT bin); their signals enter limits and targets like the line-form ones;
* the objective: a ``min-max`` block (``targets``, ``channels``; ``aggregate`` ``"max"`` or ``"sum"``),
  scaled by each target's rms when it also declares ``crest-factor`` (the crest factor), else the peak; or a
  :class:`~crident.formulations.WeylDiscrepancy` (one- or two-sided, ``half``, ``mean``): its rows
  (:meth:`ReducedSpace.objective_rows`, the mean sums) with their Jacobian and the :class:`RowsLse` surrogate;
* limits: blocks declaring ``limits`` with a ``signal`` and either ``max_move`` (periodic move limits,
  :class:`~crident.formulations.MoveLimit`) or ``bounds(channels)`` (amplitude limits,
  :class:`~crident.formulations.AmplitudeLimit`).

Not covered (refused naming the block): a periodic NARX (its orbit has no closed form), generic
:class:`~crident.formulations.Recursion` / :class:`~crident.formulations.RecursionFromRest` (a user function
without a derivative rule), :class:`~crident.formulations.CrestFactorBound` and other nonlinear limits.
Gradients are exact everywhere; Hessian-vector products are exact (forward mode) except through a NARX
recursion, where :meth:`ReducedSpace.hvp` takes the central difference of the exact gradient
(``ReducedSpace.exact_hvp`` says which).  :meth:`ReducedSpace.vjp` takes batched weights ``(..., Ns,
channels)``, so a block of rows' Jacobian (:meth:`ReducedSpace.signal_jacobian`,
:meth:`ReducedSpace.objective_rows_jacobian`) is one pass.

Smooth functions of the samples (:class:`LpSurrogate`, :class:`LseSurrogate`, :class:`AugmentedLagrangian`)
are written once on plain arrays or :class:`Dual` numbers: ``fun(xs) -> (value, grads)`` with ``xs`` and
``grads`` dicts of signal name to ``(Ns, channels)`` arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.algebra import Context, LineForm, NumpyOps
from crident.formulations.blocks import order_blocks
from crident.formulations.core import Formulation
from crident.formulations.weyl import WeylDiscrepancy

from crident.errors import InputError, as_float_array, require_finite

__all__ = [
    "AugmentedLagrangian", "Dual", "LimitRows", "LpSurrogate", "LseSurrogate", "ReducedSpace", "RowsLse", "Target",
]


# ------------------------------------------------------------------------------------------ dual numbers
class Dual:
    """A forward-mode dual number ``v + eps d`` on numpy arrays (real or complex).

    Only what the reduced-space pipeline uses: arithmetic with arrays, scalars and other duals, integer
    powers, indexing, and the helpers :func:`lin` (a linear map), :func:`exp`, :func:`log`,
    :func:`maximum0`.  ``d`` is the directional derivative of ``v``.
    """

    __array_priority__ = 1000

    def __init__(self, v: Any, d: Any) -> None:
        self.v = np.asarray(v)
        self.d = np.asarray(d)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.v.shape

    def __add__(self, o: Any) -> Dual:
        return Dual(self.v + o.v, self.d + o.d) if isinstance(o, Dual) else Dual(self.v + o, self.d)

    __radd__ = __add__

    def __neg__(self) -> Dual:
        return Dual(-self.v, -self.d)

    def __sub__(self, o: Any) -> Dual:
        return self + (-o)

    def __rsub__(self, o: Any) -> Dual:
        return (-self) + o

    def __mul__(self, o: Any) -> Dual:
        if isinstance(o, Dual):
            return Dual(self.v * o.v, self.d * o.v + self.v * o.d)
        return Dual(self.v * o, self.d * o)

    __rmul__ = __mul__

    def __truediv__(self, o: Any) -> Dual:
        if isinstance(o, Dual):
            return Dual(self.v / o.v, (self.d * o.v - self.v * o.d) / (o.v * o.v))
        return Dual(self.v / o, self.d / o)

    def __rtruediv__(self, o: Any) -> Dual:
        return Dual(o / self.v, -o * self.d / (self.v * self.v))

    def __pow__(self, p: float) -> Dual:
        return Dual(self.v ** p, p * self.v ** (p - 1) * self.d)

    def __getitem__(self, idx: Any) -> Dual:
        return Dual(self.v[idx], self.d[idx])


def value(x: Any) -> Any:
    """The value part of a dual (``x`` itself otherwise)."""
    return x.v if isinstance(x, Dual) else x


def lin(f: Callable[[Any], Any], x: Any) -> Any:
    """A linear map ``f`` applied to ``x`` (to both parts of a dual)."""
    return Dual(f(x.v), f(x.d)) if isinstance(x, Dual) else f(x)


def exp(x: Any) -> Any:
    """Elementwise ``exp``."""
    if isinstance(x, Dual):
        e = np.exp(x.v)
        return Dual(e, e * x.d)
    return np.exp(x)


def log(x: Any) -> Any:
    """Elementwise natural logarithm."""
    return Dual(np.log(x.v), x.d / x.v) if isinstance(x, Dual) else np.log(x)


def maximum0(x: Any) -> Any:
    """Elementwise ``max(x, 0)`` (derivative 0 where ``x <= 0``)."""
    if isinstance(x, Dual):
        on = x.v > 0
        return Dual(np.where(on, x.v, 0.0), np.where(on, x.d, 0.0))
    return np.maximum(x, 0.0)


def _sum(x: Any) -> Any:
    return lin(np.sum, x)


def _cos(x: Any) -> Any:
    return Dual(np.cos(x.v), -np.sin(x.v) * x.d) if isinstance(x, Dual) else np.cos(x)


def _sin(x: Any) -> Any:
    return Dual(np.sin(x.v), np.cos(x.v) * x.d) if isinstance(x, Dual) else np.sin(x)


# ------------------------------------------------------------------------------------------ the model
@dataclass(frozen=True)
class Target:
    """One (signal, channel) of the objective; ``rms`` is the constant rms when the signal has fixed
    power, ``None`` when it depends on the variables (it is then ``sqrt(mean(x^2))``), and ``1.0`` for a
    peak objective (no crest factor)."""

    signal: str
    channel: int
    rms: float | None


@dataclass(frozen=True)
class LimitRows:
    """One constraint family of a limit block as rows ``g <= 0`` in the signal's units.

    ``g[k, j] = sign * (x[k, channels[j]] - (x[k - 1, channels[j]] if move else 0)) - bound[j]``, shape
    ``(Ns, len(channels))``; ``name`` is the family's name in the formulation (``limit_move_u.upper``).
    """

    name: str
    block: str
    signal: str
    move: bool
    sign: float
    channels: tuple[int, ...]
    bound: np.ndarray

    def rows(self, x: Any) -> Any:
        """The rows ``g`` (array or :class:`Dual`) from the signal's samples ``x`` ``(Ns, m)``."""
        sel = list(self.channels)
        xs = x[:, sel]
        if self.move:
            xs = xs - lin(lambda a: np.roll(a, 1, axis=0), xs)
        return xs * self.sign - self.bound[None, :]

    def adjoint(self, G: Any, m: int) -> Any:
        """``dg/dx`` transposed applied to row weights ``G`` ``(Ns, len(channels))``: an ``(Ns, m)`` array."""
        sel = list(self.channels)

        def scatter(a: np.ndarray) -> np.ndarray:
            out = np.zeros((a.shape[0], m), dtype=a.dtype)
            out[:, sel] = a
            return out

        D = G * self.sign
        if self.move:
            D = D - lin(lambda a: np.roll(a, -1, axis=0), D)
        return lin(scatter, D)


def _structure_text(block: Any) -> str:
    return ", ".join(sorted(block.structure)) or "none"


class ReducedSpace:
    """The reduced-space evaluator of a formulation (see the module notes for what it covers).

    Parameters
    ----------
    formulation : Formulation
        The model.  Its blocks are read once, through their declared structure and documented
        attributes, and one numpy build gives the line forms of the signals.

    Attributes
    ----------
    formulation : Formulation
    source : Block
        The multisine block whose phases (and free scales) are the variables.
    Ns : int
        Samples per period.
    n_lines : int
        Lines of the source.
    n : int
        Size of ``theta``: ``n_lines`` phases (rad), then the free scales (when any).
    signals : tuple of str
        The signals in line form (source first).
    targets : tuple of Target
        The objective's (signal, channel) targets in the objective block's order.
    aggregate : str
        ``"max"`` (one min-max over every target) or ``"sum"`` (the sum of the targets' values).
    crest_factor : bool
        True when the targets are scaled by their rms (a crest factor), False for a peak.
    limits : tuple of LimitRows
        Every limit family, in the blocks' order.

    Raises
    ------
    InputError
        For a block the evaluator does not cover, naming the block and its structure.
    """

    def __init__(self, formulation: Formulation) -> None:
        if not isinstance(formulation, Formulation):
            raise InputError(f"ReducedSpace needs a Formulation, got {type(formulation).__name__}")
        self.formulation = formulation
        blocks = formulation.blocks
        sources = [b for b in blocks if S.LINE_COEFFICIENTS in b.structure and S.PREDICTOR not in b.structure
                   and not b.reads]
        if len(sources) != 1:
            raise InputError(f"the reduced space needs exactly one multisine source (a block declaring "
                             f"'{S.LINE_COEFFICIENTS}' that reads no signal); got {[b.name for b in sources]}")
        src = sources[0]
        for attr in ("layout", "free_phases", "free_scales"):
            if not hasattr(src, attr):
                raise InputError(f"the reduced space cannot read block {src.name!r} ({type(src).__name__}): a "
                                 f"source needs the attributes layout, free_phases and free_scales (a Multisine)")
        if not src.free_phases:
            raise InputError(f"block {src.name!r}: the reduced space needs free phases (free='phases' or "
                             f"'phases+snow'), got free={getattr(src, 'free', '?')!r}")
        self.source = src
        ctx = formulation.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
        layout = src.layout
        self.Ns = int(layout.Ns)
        self.n_lines = int(layout.n_lines)
        self.indices = np.asarray(layout.indices, dtype=int)
        if np.any(2 * self.indices >= self.Ns) or np.any(self.indices < 1):
            raise InputError(f"block {src.name!r}: the reduced space needs lines 1 <= i < Ns/2")
        self.free_mask = np.asarray(layout.free_mask, dtype=bool) if src.free_scales else np.zeros(self.n_lines, bool)
        self.scales0 = np.asarray(layout.initial_scales(), dtype=float)
        nf = int(self.free_mask.sum())
        self.n = self.n_lines + nf
        self.phase_name = f"{src.name}.phase"
        self.scale_name = f"{src.name}.scale" if nf else None
        spec = ctx.variables
        lo = np.concatenate([np.full(self.n_lines, -np.inf), spec[self.scale_name].lb if nf else np.zeros(0)])
        hi = np.concatenate([np.full(self.n_lines, np.inf), spec[self.scale_name].ub if nf else np.zeros(0)])
        self.lb, self.ub = lo, hi
        # the signals in line form, stacked as channels of one coefficient matrix
        forms: dict[str, LineForm] = {s: i.lines for s, i in ctx.signal_info.items() if i.lines is not None}
        src_form = forms[src.name]
        names = [src.name] + [s for s in forms if s != src.name]
        for s in names:
            f = forms[s]
            if f.Ns != self.Ns or not np.array_equal(np.asarray(f.indices), self.indices):
                raise InputError(f"signal {s!r} is in line form on other lines than the source {src.name!r}")
            if f.w is not src_form.w:
                raise InputError(f"signal {s!r} is in line form on another line vector than the source "
                                 f"{src.name!r} (a second multisine)")
        self.signals = tuple(names)
        self.widths = {s: forms[s].channels for s in names}
        self.fixed_rms = {s: ctx.signal_info[s].rms for s in names}
        self._coef = np.hstack([forms[s].coef for s in names]).astype(complex)
        offs = np.cumsum([0] + [self.widths[s] for s in names])
        self._slices = {s: slice(int(offs[i]), int(offs[i + 1])) for i, s in enumerate(names)}
        self.stages: tuple[Any, ...] = ()
        self._check_blocks(order_blocks(list(blocks)), ctx)
        self.stage_signals = tuple(s for st in self.stages for s in st.publishes)
        self.exact_hvp = all(st.second_order for st in self.stages)
        self._cache: tuple[bytes, dict[str, Any], list[Any]] | None = None
        self._read_objective(formulation, ctx)
        self._read_limits(blocks, ctx)

    # -------------------------------------------------------------------------------- block reading
    def _check_blocks(self, blocks: Sequence[Any], ctx: Context) -> None:
        from crident.solvers.reduced_blocks import stage_for

        # lifted samples (a variable and its defining equalities) are the signal itself, not the block's own
        defs = {f"{v}_definition" for v in ctx.lifted}
        own_vars = {v.block for k, v in ctx.variables.items() if k not in ctx.lifted}
        own_rows = {c.block for c in ctx.constraints if c.name not in defs}
        own_ineq = {c.block for c in ctx.constraints if c.name not in defs and c.kind != "eq"}
        stages: list[Any] = []

        def owns(b: Any, names: set[str]) -> bool:
            return b.name in names or any(v.startswith(b.name + ".") for v in names)

        for b in blocks:
            st = b.structure
            if b is self.source:
                continue
            if S.OBJECTIVE in st:
                if isinstance(b, WeylDiscrepancy):
                    continue
                if S.MINMAX not in st or not hasattr(b, "targets"):
                    raise InputError(f"the reduced space cannot take the objective block {b.name!r} "
                                     f"({type(b).__name__}, structure {_structure_text(b)}): it needs a "
                                     f"'{S.MINMAX}' objective with its targets, or a WeylDiscrepancy")
                continue
            if S.LIMITS in st:
                if S.LINEAR not in st or not isinstance(getattr(b, "signal", None), str) or not (
                        hasattr(b, "max_move") or callable(getattr(b, "bounds", None))):
                    raise InputError(f"the reduced space does not cover the limit block {b.name!r} "
                                     f"({type(b).__name__}, structure {_structure_text(b)}): it takes linear "
                                     "move limits (max_move) and amplitude limits (bounds) on one signal")
                continue
            # a linear per-line predictor: no free variables and no inequality rows of its own; equality rows
            # only where they define lifted variables whose solution is the published line form (ClosedLoop)
            lines = {S.LINEAR, S.PREDICTOR, S.LINE_COEFFICIENTS} <= st and all(
                ctx.signal_info[s].lines is not None for s in b.publishes)
            if lines and not owns(b, own_vars) and not owns(b, own_ineq):
                continue
            stage = stage_for(b, self.Ns, float(self.source.layout.T), self.widths)
            if stage is not None:
                stages.append(stage)
                for s, w in stage.publishes.items():
                    self.widths[s] = w
                continue
            missing = sorted({S.LINEAR, S.PREDICTOR, S.LINE_COEFFICIENTS} - st)
            why = (f"missing {missing}" if missing else
                   "it declares free variables or inequality rows of its own" if owns(b, own_vars | own_ineq)
                   else "a published signal has no per-line coefficient form" if owns(b, own_rows) or S.LINEAR in st
                   else "no derivative rule for it")
            raise InputError(f"the reduced space does not cover block {b.name!r} ({type(b).__name__}, "
                             f"structure {_structure_text(b)}): {why}; it takes linear per-line predictors "
                             "(LinearSteadyState, Gain, ClosedLoop) of one Multisine and the time-domain stages of "
                             "crident.solvers.reduced_blocks (FromRest, LoopFromRest, leading-cycle NARX/ARX "
                             "predictors with LeadingCycleMoves, periodic ARX predictors)")
        self.stages = tuple(stages)

    def _read_objective(self, formulation: Formulation, ctx: Context) -> None:
        obj = next(b for b in formulation.blocks if b.name == ctx.objective_block)
        self.objective_block = obj
        self.rows_objective: Any = None
        if isinstance(obj, WeylDiscrepancy):
            from crident.solvers.reduced_blocks import WeylRows

            if obj.signal not in self.widths:
                raise InputError(f"objective block {obj.name!r} reads signal {obj.signal!r}, which the reduced "
                                 "space does not compute")
            self.rows_objective = WeylRows(obj, self.Ns, self.widths[obj.signal])
            self.crest_factor = False
            self.aggregate = "max"
            self.targets = ()
            return
        self.crest_factor = S.CREST_FACTOR in obj.structure
        agg = getattr(obj, "aggregate", "max")
        if agg not in ("max", "sum"):
            raise InputError(f"objective block {obj.name!r}: aggregate must be 'max' or 'sum', got {agg!r}")
        self.aggregate = agg
        chans = getattr(obj, "channels", None)
        targets: list[Target] = []
        for s in obj.targets:
            if s not in self.widths:
                raise InputError(f"objective block {obj.name!r} targets signal {s!r}, which the reduced space "
                                 "does not compute")
            m = self.widths[s]
            sel = list(range(m)) if chans is None or s not in chans else [int(c) for c in chans[s]]
            for c in sel:
                if not 0 <= c < m:
                    raise InputError(f"objective block {obj.name!r}: channel {c} of {s!r} is outside 0..{m - 1}")
                rms = self.fixed_rms.get(s)  # a stage's signal has no constant rms
                r = (None if rms is None else float(rms[c])) if self.crest_factor else 1.0
                targets.append(Target(s, c, r))
        self.targets = tuple(targets)

    def _read_limits(self, blocks: Sequence[Any], ctx: Context) -> None:
        out: list[LimitRows] = []
        for b in blocks:
            if S.LIMITS not in b.structure:
                continue
            s = b.signal
            if s not in self.widths:
                raise InputError(f"limit block {b.name!r} reads signal {s!r}, which the reduced space does not "
                                 "compute")
            m = self.widths[s]
            if hasattr(b, "max_move"):
                d = np.broadcast_to(np.asarray(b.max_move, dtype=float).reshape(-1), (m,)).copy()
                allc = tuple(range(m))
                out += [LimitRows(f"{b.name}.upper", b.name, s, True, 1.0, allc, d),
                        LimitRows(f"{b.name}.lower", b.name, s, True, -1.0, allc, d)]
            else:
                lo, hi = b.bounds(m)
                for side, bound, sign in (("upper", hi, 1.0), ("lower", lo, -1.0)):
                    sel = np.flatnonzero(np.isfinite(bound))
                    if sel.size:
                        out.append(LimitRows(f"{b.name}.{side}", b.name, s, False, sign,
                                             tuple(int(c) for c in sel), sign * bound[sel]))
        names = {c.name for c in ctx.constraints}
        for r in out:
            if r.name not in names:  # the family names are the formulation's own
                raise InputError(f"limit block {r.block!r}: expected its constraint family {r.name!r}")
        self.limits = tuple(out)

    # -------------------------------------------------------------------------------- variables
    def theta(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """``theta`` (phases, then free scales) from variable values by name."""
        phi = as_float_array(self.phase_name, values[self.phase_name], ndim=1, shape=(self.n_lines,))
        if self.scale_name is None:
            return phi.copy()
        a = as_float_array(self.scale_name, values[self.scale_name], ndim=1)
        return np.concatenate([phi, a])

    def values(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The source's variables by name from ``theta``."""
        th = np.asarray(theta, dtype=float).reshape(-1)
        out = {self.phase_name: th[: self.n_lines].copy()}
        if self.scale_name is not None:
            out[self.scale_name] = th[self.n_lines:].copy()
        return out

    def _check_theta(self, theta: Any) -> np.ndarray:
        return as_float_array("theta", theta, ndim=1, shape=(self.n,))

    def _z(self, theta: Any) -> tuple[Any, Any, Any]:
        """``(z, e, a)``: the line vector ``z = a e``, ``e = exp(j phi)`` and the scales (arrays or duals)."""
        n = self.n_lines
        phi = theta[:n]
        e = _cos(phi) + _sin(phi) * 1j
        if self.scale_name is None:
            a: Any = self.scales0
        else:
            free = np.flatnonzero(self.free_mask)

            def place(v: np.ndarray) -> np.ndarray:
                out = np.zeros(n, dtype=v.dtype)
                out[free] = v
                return out

            a = lin(place, theta[n:]) + np.where(self.free_mask, 0.0, self.scales0)
        return a * e, e, a

    # -------------------------------------------------------------------------------- synthesis
    def _synth(self, z: np.ndarray) -> np.ndarray:
        X = np.zeros((self.Ns // 2 + 1, self._coef.shape[1]), dtype=complex)
        np.add.at(X, self.indices, (0.5 * self.Ns) * (self._coef * z[:, None]))
        return np.fft.irfft(X, n=self.Ns, axis=0)

    def _adjoint_lines(self, G: np.ndarray) -> np.ndarray:
        F = np.fft.rfft(G, axis=-2)
        return np.sum(self._coef * np.conj(F[..., self.indices, :]), axis=-1)

    def _split(self, X: Any) -> dict[str, Any]:
        return {s: X[:, sl] for s, sl in self._slices.items()}

    def _stack(self, grads: dict[str, Any]) -> Any:
        lead: tuple[int, ...] = ()
        for g in grads.values():
            lead = tuple(np.shape(value(g))[:-2])
            break
        parts = []
        for s in self.signals:
            g = grads.get(s)
            parts.append(np.zeros((*lead, self.Ns, self.widths[s])) if g is None else g)
        if any(isinstance(p, Dual) for p in parts):
            return Dual(np.concatenate([value(p) for p in parts], axis=-1),
                        np.concatenate([p.d if isinstance(p, Dual) else np.zeros_like(p) for p in parts], axis=-1))
        return np.concatenate([np.broadcast_to(p, (*lead, *np.shape(p)[-2:])) for p in parts], axis=-1)

    def _forward(self, theta: Any) -> tuple[dict[str, Any], list[Any]]:
        """Every signal's samples (line form by one inverse FFT, then the stages in order) and the stages'
        states; the last point's are kept (a gradient at the point just evaluated reuses its forward pass)."""
        dual = isinstance(theta, Dual)
        th = theta if dual else self._check_theta(theta)
        if not dual and self._cache is not None and self._cache[0] == th.tobytes():
            return self._cache[1], self._cache[2]
        z, _e, _a = self._z(th)
        xs = self._split(lin(self._synth, z))
        states = []
        for st in self.stages:
            out, state = st.forward(xs)
            xs.update(out)
            states.append(state)
        if not dual and self.stages:
            self._cache = (th.tobytes(), xs, states)
        return xs, states

    def samples(self, theta: Any) -> dict[str, Any]:
        """One period of every signal, ``(Ns, channels)`` arrays by name: the line-form signals by one inverse
        FFT, then the signals of the time-domain stages (:mod:`crident.solvers.reduced_blocks`)."""
        return dict(self._forward(theta)[0])

    def moves(self, theta: Any) -> dict[str, np.ndarray]:
        """The periodic moves ``x(k) - x(k-1)`` (the first reaching back to the last sample) of every signal."""
        return {s: x - np.roll(x, 1, axis=0) for s, x in self.samples(theta).items()}

    def vjp(self, theta: Any, grads: dict[str, Any]) -> Any:
        """The gradient w.r.t. ``theta`` of ``sum_s sum_kc G_s[k, c] x_s[k, c]`` for sample weights ``grads``
        (``G_s`` of shape ``(Ns, channels)`` by signal name, or ``(..., Ns, channels)`` for a batch of weights,
        which gives ``(..., n)``; missing signals weigh zero): the stages' adjoints in reverse order, then one
        real FFT."""
        th = theta if isinstance(theta, Dual) else self._check_theta(theta)
        grads = {k: v for k, v in grads.items() if v is not None}
        if self.stages:
            xs, states = self._forward(th)
            for st, state in zip(reversed(self.stages), reversed(states), strict=True):
                pub = {s: grads.pop(s) for s in list(grads) if s in st.publishes}
                if not pub:
                    continue
                for s, g in st.adjoint(xs, state, pub).items():
                    old = grads.get(s)
                    grads[s] = g if old is None else old + g
        unknown = sorted(set(grads) - set(self._slices))
        if unknown:
            raise InputError(f"vjp: weights on signals {unknown} that the reduced space does not compute")
        G = self._stack(grads)
        z, e, _a = self._z(th)
        H = lin(self._adjoint_lines, G)
        gphi = lin(np.imag, z * H) * -1.0
        if self.scale_name is None:
            return gphi
        ga = lin(lambda v: np.real(v)[..., self.free_mask], e * H)
        if isinstance(gphi, Dual) or isinstance(ga, Dual):
            gphi = gphi if isinstance(gphi, Dual) else Dual(gphi, np.zeros_like(gphi))
            ga = ga if isinstance(ga, Dual) else Dual(ga, np.zeros_like(ga))
            return Dual(np.concatenate([gphi.v, ga.v], axis=-1), np.concatenate([gphi.d, ga.d], axis=-1))
        return np.concatenate([gphi, ga], axis=-1)

    def jvp(self, theta: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
        """The directional derivative of every signal's samples along ``v`` (``theta``'s shape)."""
        th = self._check_theta(theta)
        vv = as_float_array("v", v, ndim=1, shape=(self.n,))
        return {s: x.d for s, x in self.samples(Dual(th, vv)).items()}

    def _phasors(self, k: np.ndarray) -> np.ndarray:
        """``E[i, l] = exp(j 2 pi i_l k_i / Ns)`` (``(len(k), n_lines)``) from a table of the ``Ns`` roots of unity
        (a gather instead of ``len(k) n_lines`` complex exponentials)."""
        roots = getattr(self, "_roots", None)
        if roots is None:
            roots = self._roots = np.exp((2j * np.pi / self.Ns) * np.arange(self.Ns))
        return roots[np.outer(np.asarray(k) % self.Ns, self.indices) % self.Ns]

    def sample_curvature(self, theta: np.ndarray, signal: str, k: np.ndarray, c: np.ndarray,
                         move: bool = False) -> np.ndarray:
        """The diagonal second derivatives ``d^2 x_signal[k_i, c_i] / d phi_l^2 = -Re(C[l, c] z_l E_kl)`` (shape
        ``(len(k), n_lines)``; of the moves with ``move=True``).  A sample is a sum of functions of one phase
        each, so its Hessian in the phases is this diagonal (the scales' terms are left out).  Only for a
        line-form signal (an ``InputError`` names a time-domain stage's signal)."""
        if signal not in self._slices:
            raise InputError(f"sample_curvature: signal {signal!r} comes from a time-domain stage, not a line form; "
                             "its samples are not sums of functions of one phase each")
        th = self._check_theta(theta)
        k = np.asarray(k, dtype=int).reshape(-1)
        c = np.asarray(c, dtype=int).reshape(-1)
        z, _e, _a = self._z(th)
        C = self._coef[:, self._slices[signal]]

        def at(kk: np.ndarray) -> np.ndarray:
            E = self._phasors(kk)
            return -np.real(E * C[:, c].T * z[None, :])

        return at(k) - at((k - 1) % self.Ns) if move else at(k)

    def phase_hessian_diagonal(self, theta: np.ndarray, grads: dict[str, np.ndarray]) -> np.ndarray:
        """The Hessian w.r.t. the phases of ``sum_s sum_kc G_s[k, c] x_s[k, c]`` for constant sample weights
        ``grads`` (as in :meth:`vjp`): exactly diagonal, ``-Re(z_l H_l)`` (shape ``(n_lines,)``), one real FFT.
        A sample is a sum of functions of one phase each, so any linear combination of samples (a
        Lagrangian of sample rows) has this diagonal Hessian in the phases (the scales' terms left out)."""
        th = self._check_theta(theta)
        G = self._stack(grads)
        z, _e, _a = self._z(th)
        return -np.real(z * self._adjoint_lines(np.asarray(G, dtype=float)))

    def line_hessian(self, theta: np.ndarray, grads: dict[str, np.ndarray]) -> np.ndarray:
        """The Hessian w.r.t. ``theta`` of ``sum_s sum_kc G_s[k, c] x_s[k, c]`` for constant sample weights
        ``grads`` on any signals (as in :meth:`vjp`, one set of weights), ``(n, n)``: the weights are pulled back
        through the stages' adjoints onto the line-form signals, whose samples are linear in the line vector
        ``z``, so the Hessian is block diagonal over the lines: ``-Re(z_l H_l)`` in a phase, ``-Im(e_l H_l)``
        between a line's phase and its free scale, 0 between scales (``H_l`` as in :meth:`vjp`).  Exact when
        every stage is linear (``exact_hvp``); through a NARX recursion it leaves the recursion's own curvature
        out (the Gauss-Newton part of a second-order model)."""
        th = self._check_theta(theta)
        grads = {k: np.asarray(v, dtype=float) for k, v in grads.items() if v is not None}
        if self.stages:
            xs, states = self._forward(th)
            for st, state in zip(reversed(self.stages), reversed(states), strict=True):
                pub = {s: grads.pop(s) for s in list(grads) if s in st.publishes}
                if pub:
                    for s, g in st.adjoint(xs, state, pub).items():
                        grads[s] = g if s not in grads else grads[s] + g
        unknown = sorted(set(grads) - set(self._slices))
        if unknown:
            raise InputError(f"line_hessian: weights on signals {unknown} that the reduced space does not compute")
        H = np.zeros((self.n, self.n))
        if not grads:
            return H
        z, e, _a = self._z(th)
        Hl = self._adjoint_lines(np.asarray(self._stack(grads), dtype=float))
        nl = self.n_lines
        H[np.arange(nl), np.arange(nl)] = -np.real(z * Hl)
        if self.scale_name is not None:
            free = np.flatnonzero(self.free_mask)
            q = nl + np.arange(free.size)
            off = -np.imag(e * Hl)[free]
            H[free, q] = off
            H[q, free] = off
        return H

    def sample_jacobian(self, theta: np.ndarray, signal: str, k: np.ndarray, c: np.ndarray,
                        move: bool = False) -> np.ndarray:
        """The rows ``d x_signal[k_i, c_i] / d theta`` (shape ``(len(k), n)``), or of the periodic moves
        ``x[k] - x[k-1]`` with ``move=True``: ``-Im(C[l, c] z_l E_kl)`` for a phase and ``Re(C[l, c] e_l E_kl)``
        for a free scale, ``E_kl = exp(j 2 pi i_l k / Ns)``.  ``O(len(k) n)``, for the few rows near a peak.
        A time-domain stage's signal goes through :meth:`signal_jacobian` (one batched adjoint pass)."""
        if signal not in self._slices:
            return self.signal_jacobian(theta, signal, k, c, move=move)
        th = self._check_theta(theta)
        k = np.asarray(k, dtype=int).reshape(-1)
        c = np.asarray(c, dtype=int).reshape(-1)
        z, e, _a = self._z(th)
        C = self._coef[:, self._slices[signal]]

        def at(kk: np.ndarray) -> np.ndarray:
            E = self._phasors(kk)
            W = E * C[:, c].T
            J = -np.imag(W * z[None, :])
            if self.scale_name is not None:
                J = np.hstack([J, np.real(W * e[None, :])[:, self.free_mask]])
            return J

        return at(k) - at((k - 1) % self.Ns) if move else at(k)

    # -------------------------------------------------------------------------------- quantities
    def rms(self, xs: dict[str, Any]) -> list[Any]:
        """Per target, its rms: the constant of the model or ``sqrt(mean(x^2))`` (array or dual)."""
        out = []
        for t in self.targets:
            if t.rms is not None:
                out.append(t.rms)
            else:
                col = xs[t.signal][:, t.channel]
                out.append((_sum(col * col) * (1.0 / self.Ns)) ** 0.5)
        return out

    def crest_factors(self, theta: np.ndarray) -> np.ndarray:
        """Per target ``max_k |x(k)| / rms`` (the peak for a peak objective), in target order."""
        xs = self.samples(theta)
        r = self.rms(xs)
        return np.array([float(np.max(np.abs(xs[t.signal][:, t.channel]))) / float(ri)
                         for t, ri in zip(self.targets, r, strict=True)])

    def objective(self, theta: np.ndarray) -> float:
        """The model's objective recomputed from the samples: the largest target value (``"max"``) or their
        sum (``"sum"``); for a Weyl objective ``max(eps, largest row)`` in the block's units (its
        ``objective_value``)."""
        if self.rows_objective is not None:
            R = self.rows_objective
            return float(max(R.eps, float(np.max(self.objective_rows(theta)))) * R.scale)
        cf = self.crest_factors(theta)
        return float(cf.max() if self.aggregate == "max" else cf.sum())

    def objective_rows(self, theta: np.ndarray) -> np.ndarray:
        """The rows of a Weyl objective (:class:`~crident.solvers.reduced_blocks.WeylRows`: the mean sums,
        ``(n_rows,)``); the objective is ``max(eps, max rows)``.  Only for a Weyl objective."""
        if self.rows_objective is None:
            raise InputError("objective_rows: the model's objective is a min-max of targets, not of rows")
        return np.asarray(self.rows_objective.values(self.samples(theta)[self.rows_objective.signal]))

    def objective_rows_jacobian(self, theta: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``d row_j / d theta`` of the Weyl rows ``rows``: ``(len(rows), n)``, one batched adjoint pass."""
        if self.rows_objective is None:
            raise InputError("objective_rows_jacobian: the model's objective is a min-max of targets, not of rows")
        th = self._check_theta(theta)
        R = self.rows_objective
        rows = np.asarray(rows, dtype=int).reshape(-1)
        if not rows.size:
            return np.zeros((0, self.n))
        Gy = R.jacobian(self.samples(th)[R.signal], rows)
        return np.asarray(self.vjp(th, {R.signal: Gy}))

    def signal_jacobian(self, theta: np.ndarray, signal: str, k: np.ndarray, c: np.ndarray,
                        move: bool = False) -> np.ndarray:
        """The rows ``d x_signal[k_i, c_i] / d theta`` (``(len(k), n)``; of the periodic moves with ``move=True``)
        of any signal: :meth:`sample_jacobian` for a line-form signal, else one batched adjoint pass through the
        stages of one-hot weights."""
        if signal in self._slices:
            return self.sample_jacobian(theta, signal, k, c, move=move)
        if signal not in self.widths:
            raise InputError(f"signal_jacobian: signal {signal!r} is not computed by the reduced space")
        th = self._check_theta(theta)
        k = np.asarray(k, dtype=int).reshape(-1)
        c = np.asarray(c, dtype=int).reshape(-1)
        if not k.size:
            return np.zeros((0, self.n))
        G = np.zeros((k.size, self.Ns, self.widths[signal]))
        r = np.arange(k.size)
        G[r, k, c] = 1.0
        if move:
            G[r, (k - 1) % self.Ns, c] -= 1.0
        return np.asarray(self.vjp(th, {signal: G}))

    def limit_rows(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """Every limit family's rows ``g <= 0`` (signal units, ``(Ns, channels)``) by family name."""
        xs = self.samples(theta)
        return {r.name: np.asarray(r.rows(xs[r.signal])) for r in self.limits}

    def limit_residuals(self, theta: np.ndarray) -> dict[str, float]:
        """The largest violation ``max(0, g)`` of every limit family, as :meth:`Formulation.evaluate` reports it."""
        return {k: float(np.max(g, initial=0.0)) for k, g in self.limit_rows(theta).items()}

    def max_violation(self, theta: np.ndarray) -> float:
        """The largest limit violation (0.0 when every limit holds or there is none)."""
        return max(self.limit_residuals(theta).values(), default=0.0)

    # -------------------------------------------------------------------------------- smooth functions
    def value_grad(self, theta: np.ndarray, fun: Callable[[dict[str, Any]], tuple[Any, dict[str, Any]]]
                   ) -> tuple[float, np.ndarray]:
        """``(f, df/dtheta)`` of a smooth function of the samples, ``fun(xs) -> (value, grads)``."""
        th = self._check_theta(theta)
        f, G = fun(self.samples(th))
        return float(f), self.vjp(th, G)

    def hvp(self, theta: np.ndarray, v: np.ndarray,
            fun: Callable[[dict[str, Any]], tuple[Any, dict[str, Any]]]) -> np.ndarray:
        """The Hessian of ``fun`` (as in :meth:`value_grad`) w.r.t. ``theta`` times ``v``: the forward-mode
        derivative of the gradient along ``v`` (exact to rounding; ``fun`` must take :class:`Dual` samples).
        Through a NARX recursion (``exact_hvp`` False) it is the central difference of the exact gradient
        (relative step ``1e-6``)."""
        th = self._check_theta(theta)
        vv = as_float_array("v", v, ndim=1, shape=(self.n,))
        if not self.exact_hvp:  # a NARX recursion: central differences of the exact gradient
            nv = float(np.linalg.norm(vv))
            if nv == 0.0:
                return np.zeros(self.n)
            h = 1e-6 * max(1.0, float(np.linalg.norm(th))) / nv
            return (self.value_grad(th + h * vv, fun)[1] - self.value_grad(th - h * vv, fun)[1]) / (2.0 * h)
        td = Dual(th, vv)
        _f, G = fun(self.samples(td))
        g = self.vjp(td, G)
        return np.asarray(g.d, dtype=float) if isinstance(g, Dual) else np.zeros(self.n)

    def gauss_newton(self, theta: np.ndarray, weights: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """The dense Jacobian ``J`` (``(sum_s Ns m_s, n)``, signals stacked in :attr:`signals` order, each
        column-major) of the samples w.r.t. ``theta``, optionally scaled row-wise by ``weights``; ``J' J`` is
        the Gauss-Newton matrix of a sum of squares of the samples.  ``n`` FFTs: for small models and tests."""
        th = self._check_theta(theta)
        cols = []
        for i in range(self.n):
            e = np.zeros(self.n)
            e[i] = 1.0
            d = self.jvp(th, e)
            cols.append(np.concatenate([(d[s] * (1.0 if weights is None else weights[s])).reshape(-1, order="F")
                                        for s in self.signals]))
        return np.stack(cols, axis=1)


# ------------------------------------------------------------------------------------------ sample functions
def _normalised(space: ReducedSpace, xs: dict[str, Any]) -> tuple[list[Any], list[Any]]:
    cols = [xs[t.signal][:, t.channel] for t in space.targets]
    return cols, space.rms(xs)


def _target_grads(space: ReducedSpace, cols: list[Any], rms: list[Any], gy: list[Any]) -> dict[str, Any]:
    """Gradients of the samples from gradients ``gy`` w.r.t. the normalised columns ``y = x / rms``."""
    per: dict[str, list[tuple[int, Any]]] = {}
    N = space.Ns
    for t, x, r, g in zip(space.targets, cols, rms, gy, strict=True):
        if t.rms is not None:
            gx = g * (1.0 / t.rms)
        else:  # y = x / r, r = sqrt(mean x^2): dy/dx = I / r - x x' / (N r^3)
            gx = g / r - x * (_sum(g * x) / (r * r * r * N))
        per.setdefault(t.signal, []).append((t.channel, gx))
    out: dict[str, Any] = {}
    for s, items in per.items():
        m = space.widths[s]
        zero = np.zeros(N)
        acc: list[Any] = [None] * m
        for c, g in items:
            acc[c] = g if acc[c] is None else acc[c] + g
        colsx = [zero if a is None else a for a in acc]
        if any(isinstance(c, Dual) for c in colsx):
            out[s] = Dual(np.stack([value(c) for c in colsx], axis=1),
                          np.stack([c.d if isinstance(c, Dual) else zero for c in colsx], axis=1))
        else:
            out[s] = np.stack(colsx, axis=1)
    return out


def _surrogate_terms(sp_: ReducedSpace, xs: dict[str, Any]) -> tuple[list[Any], list[Any], list[Any], list[list[int]]]:
    """What the smooth surrogates share: the targets' columns and rms (:func:`_normalised`), the normalised
    columns ``y = x / rms`` and the groups of columns that one term covers (all of them for ``aggregate="max"``,
    one each for ``"sum"``)."""
    cols, rms = _normalised(sp_, xs)
    ys = [x / r for x, r in zip(cols, rms, strict=True)]
    groups = [list(range(len(ys)))] if sp_.aggregate == "max" else [[i] for i in range(len(ys))]
    return cols, rms, ys, groups


@dataclass
class LpSurrogate:
    """The smooth lp surrogate of the objective (Pólya's (2.113)-(2.114)).

    ``aggregate="max"``: ``F = (mean_{t,k} y_t(k)^p)^(1/p)`` over every target ``t`` and sample ``k``, with
    ``y_t = x_t / rms_t`` (crest factor) or ``x_t`` (peak); it is at most the largest target value and
    tends to it as ``p`` grows (the :class:`~crident.formulations.LpCrestFactor` block's value with any
    reference).  ``aggregate="sum"``: the sum over targets of each one's own ``F``.

    Parameters
    ----------
    space : ReducedSpace
    p : float
        Even exponent >= 2.
    """

    space: ReducedSpace
    p: float = 8.0

    def __post_init__(self) -> None:
        p = require_finite("LpSurrogate.p", self.p)
        if not (p >= 2 and int(p) == p and int(p) % 2 == 0):
            raise InputError(f"LpSurrogate.p must be an even integer >= 2, got {self.p}")
        self.p = float(p)

    def __call__(self, xs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        sp_ = self.space
        p = self.p
        cols, rms, ys, groups = _surrogate_terms(sp_, xs)
        total: Any = 0.0
        gy: list[Any] = [None] * len(ys)
        # a reference level s per group (the value is invariant in s): the largest |y|, a constant of the point
        for grp in groups:
            s = max(float(np.max(np.abs(value(ys[i])))) for i in grp)
            s = s if s > 0 else 1.0
            count = len(grp) * sp_.Ns
            us = [ys[i] * (1.0 / s) for i in grp]
            Sm = sum(_sum(u ** p) for u in us) * (1.0 / count)
            F = Sm ** (1.0 / p) * s
            total = total + F
            # dF/dy = F / (p S) * p u^(p-1) / (count s) = F u^(p-1) / (S count s)
            k = F / (Sm * (count * s))
            for i, u in zip(grp, us, strict=True):
                gy[i] = u ** (p - 1) * k
        return total, _target_grads(sp_, cols, rms, gy)


@dataclass
class LseSurrogate:
    """The smooth log-sum-exp surrogate ``F = (1/beta) log(mean_{t,k} (exp(beta y) + exp(-beta y)) / 2)``
    of the largest ``|y_t(k)|`` (``y`` as in :class:`LpSurrogate`); ``aggregate="sum"`` sums one per target.
    ``F`` lies within ``log(2 n) / beta`` below the maximum over the ``n`` samples."""

    space: ReducedSpace
    beta: float = 20.0

    def __post_init__(self) -> None:
        self.beta = require_finite("LseSurrogate.beta", self.beta, positive=True)

    def __call__(self, xs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        sp_ = self.space
        b = self.beta
        cols, rms, ys, groups = _surrogate_terms(sp_, xs)
        total: Any = 0.0
        gy: list[Any] = [None] * len(ys)
        for grp in groups:
            mx = max(float(np.max(np.abs(value(ys[i])))) for i in grp)
            count = 2 * len(grp) * sp_.Ns
            ep = [exp((ys[i] - mx) * b) for i in grp]
            em = [exp((-ys[i] - mx) * b) for i in grp]
            Z = sum(_sum(a) + _sum(c) for a, c in zip(ep, em, strict=True)) * (1.0 / count)
            total = total + log(Z) * (1.0 / b) + mx
            for i, a, c in zip(grp, ep, em, strict=True):
                gy[i] = (a - c) / (Z * count)
        return total, _target_grads(sp_, cols, rms, gy)


@dataclass
class RowsLse:
    """The smooth log-sum-exp surrogate of a Weyl objective ``max(eps, max_j h_j)`` over the rows ``h`` of
    :meth:`ReducedSpace.objective_rows` (the mean sums): ``F = (1/beta) log(mean(exp(beta h_j), exp(beta eps)))``,
    the floor ``eps`` as one more row.  ``F`` lies within ``log(n + 1) / beta`` below the maximum."""

    space: ReducedSpace
    beta: float = 100.0

    def __post_init__(self) -> None:
        self.beta = require_finite("RowsLse.beta", self.beta, positive=True)
        if self.space.rows_objective is None:
            raise InputError("RowsLse needs a model with a Weyl objective (objective rows)")

    def __call__(self, xs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        R = self.space.rows_objective
        b = self.beta
        y = xs[R.signal]
        h = R.values(y)
        mx = max(float(np.max(value(h))), R.eps)
        e = exp((h - mx) * b)
        floor = float(np.exp(b * (R.eps - mx)))
        Z = _sum(e) + floor
        n = R.n_rows + 1
        F = log(Z * (1.0 / n)) * (1.0 / b) + mx
        return F, {R.signal: R.adjoint(y, e / Z)}


@dataclass
class AugmentedLagrangian:
    """``f(x) + sum_rows psi(g, lam, mu)`` with ``psi = (max(0, lam + mu g)^2 - lam^2) / (2 mu)``, the
    augmented Lagrangian of inequality rows ``g <= 0`` (Rockafellar's form), on normalised rows
    ``g / scale`` of every family of :attr:`ReducedSpace.limits`.

    Parameters
    ----------
    space : ReducedSpace
    objective : callable
        The smooth objective ``fun(xs) -> (value, grads)`` (e.g. :class:`LpSurrogate`).
    lam : list of numpy.ndarray
        One multiplier array per limit family (the rows' shape, ``>= 0``).
    mu : float
        The penalty parameter (> 0).
    scales : list of float
        Per family the normalisation of its rows (its bound's magnitude).
    margin : float
        The rows are ``g / scale + margin`` (a relative tightening, so that a nearly converged point is
        strictly feasible).
    """

    space: ReducedSpace
    objective: Callable[[dict[str, Any]], tuple[Any, dict[str, Any]]]
    lam: list[np.ndarray]
    mu: float
    scales: list[float]
    margin: float = 0.0

    def rows(self, xs: dict[str, Any]) -> list[Any]:
        """The normalised rows of every family."""
        return [r.rows(xs[r.signal]) * (1.0 / sc) + self.margin
                for r, sc in zip(self.space.limits, self.scales, strict=True)]

    def __call__(self, xs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        f, grads = self.objective(xs)
        grads = dict(grads)
        if not isinstance(f, Dual) and not any(isinstance(v, Dual) for v in xs.values()):
            return self._plain(f, grads, xs)
        total: Any = f
        for r, sc, lam, g in zip(self.space.limits, self.scales, self.lam, self.rows(xs), strict=True):
            q = maximum0(g * self.mu + lam)
            total = total + (_sum(q * q) - float(np.sum(lam * lam))) * (0.5 / self.mu)
            G = r.adjoint(q * (1.0 / sc), self.space.widths[r.signal])
            old = grads.get(r.signal)
            grads[r.signal] = G if old is None else old + G
        return total, grads

    def _plain(self, f: Any, grads: dict[str, Any], xs: dict[str, Any]) -> tuple[float, dict[str, Any]]:
        """:meth:`__call__` on plain arrays (no :class:`Dual`): the same value and gradient, each family's rows
        and adjoint written out in numpy (a signal's moves formed once for its families, the gradients
        accumulated in place), about a third of the generic path's time on the Table 11 models."""
        total = float(f)
        mu = self.mu
        moves: dict[str, np.ndarray] = {}
        acc: dict[str, np.ndarray] = {}
        for r, sc, lam in zip(self.space.limits, self.scales, self.lam, strict=True):
            x = xs[r.signal]
            sel = list(r.channels)
            if r.move:
                dx = moves.get(r.signal)
                if dx is None:
                    dx = np.empty_like(x)
                    dx[1:] = x[1:] - x[:-1]
                    dx[0] = x[0] - x[-1]
                    moves[r.signal] = dx
                v = dx[:, sel]
            else:
                v = x[:, sel]
            g = (v * r.sign - r.bound[None, :]) * (1.0 / sc) + self.margin
            q = np.maximum(g * mu + lam, 0.0)
            lam_a = np.asarray(lam)
            total += (float(np.vdot(q, q)) - float(np.vdot(lam_a, lam_a))) * (0.5 / mu)
            D = q * (r.sign / sc)
            if r.move:  # the adjoint of x(k) - x(k-1): D(k) - D(k+1)
                Dm = np.empty_like(D)
                Dm[:-1] = D[:-1] - D[1:]
                Dm[-1] = D[-1] - D[0]
                D = Dm
            G = acc.get(r.signal)
            if G is None:
                old = grads.get(r.signal)
                G = np.zeros((self.space.Ns, self.space.widths[r.signal])) if old is None else \
                    np.array(old, dtype=float)
                acc[r.signal] = G
            G[:, sel] += D
        grads.update(acc)
        return total, grads
