"""Constraint blocks: signal, predictor, objective and limit blocks, composites and the closed loop.

Every block is written once against :mod:`crident.formulations.algebra` and so works with every
backend.  A block has a unique ``name`` (it becomes the Pyomo ``Block`` and the prefix of its variables
and constraints), declares its ports -- ``reads`` (the signal names it consumes) and ``publishes`` (the
names it publishes; several are allowed) -- and its ``structure`` (terms of
:mod:`crident.formulations.structure`, read by the solvers' ``accepts``), and implements
``build(ctx)``.

Signals are arrays of shape ``(Ns, channels)`` published in the context under a name (``"u"``,
``"y"``, ``"r"`` ...); a :class:`~crident.formulations.core.Formulation` builds its blocks in dependency
order of the ports.  Signals that are multisines on known lines also carry their per-line coefficient
form (:class:`~crident.formulations.algebra.LineForm`), which linear blocks map to their outputs.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
from crident.formulations import structure as S
from crident.formulations.algebra import Context, LineForm, SignalInfo, synthesize_lines

from crident.errors import InputError, as_float_array, require_bool, require_finite
from crident.signals.layout import Layout
from crident.signals.limits import require_int
from crident.signals.metrics import crest_factors
from crident.systems import NoStateSpace, interconnect

__all__ = [
    "AmplitudeLimit", "Block", "ClosedLoop", "Composite", "CrestFactor", "Gain", "LinearSteadyState",
    "LpCrestFactor", "MoveLimit", "Multisine", "PeakAmplitude", "Recursion", "check_name",
    "order_blocks", "synthesize_lines",
]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def check_name(value: Any, what: str) -> str:
    """``value`` if it is a usable block or signal name, else an :class:`~crident.errors.InputError`.

    A name becomes a Pyomo component name, a CasADi symbol and the prefix of dotted variable and
    constraint names, so it must be a non-empty ASCII identifier: a letter or ``_`` followed by
    letters, digits or ``_`` (no ``.``, spaces, brackets or other punctuation).

    Parameters
    ----------
    value : Any
        The proposed name.
    what : str
        The parameter, for the message (``"Multisine.name"``).
    """
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise InputError(f"{what} must be a non-empty name of letters, digits and '_' not starting with a digit "
                         f"(it becomes a Pyomo/CasADi name; no '.', spaces or brackets), got {value!r}")
    return value


def _check_names(names: Sequence[str], what: str) -> tuple[str, ...]:
    return tuple(check_name(n, f"{what}[{i}]") for i, n in enumerate(names))


def _finite_values(value: Any, what: str, nonnegative: bool = False, unlimited: float = 0.0) -> None:
    """Refuse a scalar or per-channel limit that is not numeric, NaN, infinite (except ``unlimited``,
    ``+inf`` or ``-inf``: no limit on that channel) or (``nonnegative``) negative."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be a number or one number per channel, got {value!r}") from exc
    if a.size == 0 or a.ndim > 1:
        raise InputError(f"{what} must be a scalar or a 1-D sequence of numbers, got {value!r}")
    if np.any(np.isnan(a)):
        raise InputError(f"{what} must be a number, not NaN (NaN is no limit), got {value!r}")
    if not np.all(np.isfinite(a) | (a == unlimited)):
        side = "" if unlimited == 0.0 else f" (or {unlimited} for an unlimited channel)"
        raise InputError(f"{what} must be finite{side}, got {value!r}")
    if nonnegative and np.any(a < 0):
        raise InputError(f"{what} must be >= 0, got {value!r}")


class Block:
    """Base class of all blocks.

    Subclasses set ``name``, declare ``reads`` / ``publishes`` (signal names; default none) and
    ``structure`` (default: ``smooth`` only), and implement :meth:`build`.  A user block that declares
    no ports is built in the position it is given.

    A block whose ports are attributes may declare them as class attributes instead of properties:
    ``_reads`` / ``_publishes`` name the attribute that holds the signal name (a string) or names (a
    sequence), and ``_structure`` is the constant structure.
    """

    name: str = "block"
    _reads: ClassVar[str] = ""
    _publishes: ClassVar[str] = ""
    _structure: ClassVar[frozenset[str]] = frozenset({S.SMOOTH})

    def _port(self, attr: str) -> tuple[str, ...]:
        if not attr:
            return ()
        v = getattr(self, attr)
        return (v,) if isinstance(v, str) else tuple(v)

    @property
    def reads(self) -> tuple[str, ...]:
        """Names of the signals the block consumes."""
        return self._port(self._reads)

    @property
    def publishes(self) -> tuple[str, ...]:
        """Names of the signals the block publishes."""
        return self._port(self._publishes)

    @property
    def structure(self) -> frozenset[str]:
        """What the block adds to the model, in the terms of :mod:`crident.formulations.structure`
        (default: smooth, nothing else claimed)."""
        return self._structure

    def build(self, ctx: Context) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """JSON-ready description of the block (for exports)."""
        return {"block": type(self).__name__, "name": self.name}


def order_blocks(blocks: Sequence[Block], where: str = "formulation") -> list[Block]:
    """``blocks`` in dependency order of their ports (a stable topological sort).

    A block comes after every block that publishes a signal it reads; among blocks free to go, the
    given order is kept.  Reads that no block in ``blocks`` publishes are ignored here (the build
    reports them).  A cycle raises an :class:`~crident.errors.InputError` naming its blocks and signals
    (feedback is declared inside a :class:`ClosedLoop`, not as a cycle of blocks).
    """
    producer: dict[str, int] = {}
    for i, b in enumerate(blocks):
        for s in b.publishes:
            if s in producer:
                raise InputError(f"signal {s!r} is published by two blocks of the {where}: "
                                 f"{blocks[producer[s]].name!r} and {b.name!r}")
            producer[s] = i
    deps = [{producer[s] for s in b.reads if s in producer and producer[s] != i} for i, b in enumerate(blocks)]
    for i, b in enumerate(blocks):
        if any(producer.get(s) == i for s in b.reads):
            own = sorted(set(b.reads) & set(b.publishes))
            raise InputError(f"block {b.name!r} reads the signal it publishes ({own}): a cycle that is not a "
                             "declared loop (use ClosedLoop for feedback)")
    done: set[int] = set()
    out: list[Block] = []
    while len(out) < len(blocks):
        ready = [i for i in range(len(blocks)) if i not in done and deps[i] <= done]
        if not ready:
            left = [i for i in range(len(blocks)) if i not in done]
            cyc = sorted({s for i in left for s in blocks[i].reads if producer.get(s) in left})
            raise InputError(f"the blocks {[blocks[i].name for i in left]} of the {where} read each other's signals "
                             f"{cyc} in a cycle that is not a declared loop (use ClosedLoop for feedback)")
        done.add(ready[0])
        out.append(blocks[ready[0]])
    return out


def combine_structure(per: Sequence[frozenset[str]]) -> frozenset[str]:
    """Structure of a set of blocks: the union of the terms, with ``smooth`` and ``linear`` kept only when
    every block declares them and the derived ``convex`` when every block is ``linear`` or a
    ``quadratic-objective``."""
    out: set[str] = set().union(*per) if per else set()
    for term in (S.SMOOTH, S.LINEAR):
        if not all(term in s for s in per):
            out.discard(term)
    out.discard(S.CONVEX)
    if all(S.LINEAR in s or S.QUADRATIC_OBJECTIVE in s for s in per):
        out.add(S.CONVEX)
    return frozenset(out)


class Composite(Block):
    """A block made of sub-blocks (``children``), built in dependency order inside its own scope.

    A child ``c`` of composite ``loop`` builds as block ``loop.c``: its variables and constraints are
    named ``loop.c.<name>``, it gets a nested Pyomo ``Block`` and CasADi symbols of that name.  Signals
    the children publish are published under their own names.  ``reads`` are the children's reads that
    no child publishes; ``publishes`` all the children's; ``structure`` combines the children's.
    """

    def __init__(self, children: Sequence[Block], name: str = "composite") -> None:
        self.children = list(children)
        self.name = check_name(name, f"{type(self).__name__}.name")
        names = [c.name for c in self.children]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"Composite {name!r}: child names must be unique; repeated: {dup}")
        for c in self.children:
            if not isinstance(c, Block):
                raise InputError(f"Composite {name!r}: every child must be a Block, got {type(c).__name__}")

    @property
    def reads(self) -> tuple[str, ...]:
        pub = set(self.publishes)
        return tuple(dict.fromkeys(s for c in self.children for s in c.reads if s not in pub))

    @property
    def publishes(self) -> tuple[str, ...]:
        return tuple(s for c in self.children for s in c.publishes)

    @property
    def structure(self) -> frozenset[str]:
        return combine_structure([c.structure for c in self.children])

    def build(self, ctx: Context) -> None:
        for c in order_blocks(self.children, f"composite {self.name!r}"):
            with ctx.scope(c.name):
                c.build(ctx)

    def describe(self) -> dict[str, Any]:
        return {"block": type(self).__name__, "name": self.name, "children": [c.describe() for c in self.children]}


def _channel_sel(channels: Sequence[int] | None, n: int, what: str) -> list[int]:
    if channels is None:
        return list(range(n))
    sel = [int(c) for c in channels]
    for c in sel:
        if not 0 <= c < n:
            raise InputError(f"{what}: channel {c} is outside 0..{n - 1}")
    return sel


def _names(prefix: str, n: int) -> list[str]:
    return [f"{prefix}{j + 1}" for j in range(n)]


# ---------------------------------------------------------------------------------------- signal
@dataclass
class Multisine(Block):
    """Signal block: a multisine on a spectrum layout, published as signal ``name`` in line form.

    Parameters
    ----------
    layout : Layout
        Lines, amplitudes, offsets and snow bounds.
    free : {"phases", "phases+snow", "snow"}
        Decision variables: the phase of every line (``"phases"``); the phases and the amplitude
        scales of the snow lines (``"phases+snow"``); only the snow scales with every phase fixed
        (``"snow"``: the signal is then linear in the variables, an LP/QP for Clarabel).
    phases : array_like, shape (n_lines,), optional
        Fixed phases (rad, finite) when ``free="snow"``; the default start otherwise.
    name : str
        Signal name (default ``"u"``): letters, digits and ``_`` (see :func:`check_name`).

    Notes
    -----
    The published :class:`~crident.formulations.algebra.LineForm` has ``coef[l, c] = A_lc exp(j
    theta_lc)`` and ``w = [a cos(phi); a sin(phi)]`` (scales ``a``, phases ``phi``).
    """

    layout: Layout
    free: str = "phases"
    phases: np.ndarray | None = None
    name: str = "u"

    _publishes = "name"

    def __post_init__(self) -> None:
        if not isinstance(self.layout, Layout):
            raise InputError(f"Multisine.layout must be a Layout, got {type(self.layout).__name__}")
        check_name(self.name, "Multisine.name")
        if self.free not in ("phases", "phases+snow", "snow"):
            raise InputError(f"Multisine.free must be 'phases', 'phases+snow' or 'snow', got {self.free!r}")
        if self.phases is not None:
            try:
                p = np.asarray(self.phases, dtype=float).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise InputError(f"Multisine.phases must be numbers (rad), got {self.phases!r}") from exc
            if p.shape != (self.layout.n_lines,):
                raise InputError(
                    f"Multisine.phases must have one entry per line ({self.layout.n_lines}), got {p.shape}"
                )
            if not np.all(np.isfinite(p)):
                i = int(np.flatnonzero(~np.isfinite(p))[0])
                raise InputError(f"Multisine.phases must be finite (rad); entry {i} is {p[i]}")
            self.phases = p
        elif self.free == "snow":
            raise InputError("Multisine.phases is required when free='snow' (the phases are then fixed)")
        if self.free == "snow" and not self.layout.free_mask.any():
            raise InputError("Multisine.free='snow' needs a layout with snow lines (lines with bounds)")
        L = self.layout
        self._form = LineForm(np.asarray(L.indices), L.Ns, L.T, None,
                              L.amplitude_matrix() * np.exp(1j * L.offset_matrix()),
                              tuple(ln.role for ln in L.lines), None if self.free_scales else L.initial_scales())

    @property
    def free_phases(self) -> bool:
        """True when the phases are decision variables."""
        return self.free in ("phases", "phases+snow")

    @property
    def free_scales(self) -> bool:
        """True when snow-line scales are decision variables."""
        return self.free in ("phases+snow", "snow") and bool(self.layout.free_mask.any())

    @property
    def _mats(self) -> list[sp.csr_matrix] | None:
        """The synthesis matrices of the symbolic realisations once built (the numpy realisation
        synthesises by FFT and never needs them: at ``Ns = 8192`` they take gigabytes)."""
        return self._form._cache.get("matrices")

    @property
    def fixed_power(self) -> bool:
        """True when no amplitude is a decision variable and no two lines share a bin on a channel: the
        power of every channel is then independent of the phases.  (A layout has no Nyquist line, whose
        power ``A^2 cos^2(phi)`` would depend on its phase: :class:`~crident.signals.layout.Layout`
        refuses it.)"""
        return not self.free_scales and _bins_unique(self.layout)

    @property
    def structure(self) -> frozenset[str]:
        out = {S.SMOOTH, S.LINE_COEFFICIENTS}
        if self.fixed_power:
            out.add(S.FIXED_POWER)
        if self.free == "snow":
            out.add(S.LINEAR)
        return frozenset(out)

    def build(self, ctx: Context) -> None:
        L = self.layout
        n = L.n_lines
        free = L.free_mask
        ops = ctx.ops
        if self.free_phases:
            start = self.phases

            def init_phase(rng: np.random.Generator, _ctx: Context) -> np.ndarray:
                return start.copy() if start is not None else rng.uniform(0.0, 2.0 * np.pi, n)

            phi = ctx.variable("phase", n, init=init_phase)
            c, s = ops.cos(phi), ops.sin(phi)
        else:
            ph = np.asarray(self.phases, dtype=float)
            c, s = ctx.const(np.cos(ph).reshape(-1, 1)), ctx.const(np.sin(ph).reshape(-1, 1))
        scales0 = L.initial_scales()
        if self.free_scales:
            nf = int(free.sum())
            lo = np.array([ln.bounds[0] for ln in L.lines if ln.bounds is not None])
            hi = np.array([ln.bounds[1] for ln in L.lines if ln.bounds is not None])
            a_free = ctx.variable("scale", nf, lb=lo, ub=hi, init=lambda rng, _c: rng.uniform(lo, hi))
            # a = E_fixed @ scales0_fixed + E_free @ a_free  (selection matrices keep this linear)
            E = sp.csr_matrix((np.ones(nf), (np.flatnonzero(free), np.arange(nf))), shape=(n, nf))
            a = ops.matmul(E, a_free) + ctx.const(np.where(free, 0.0, scales0).reshape(-1, 1))
            wc, ws = a * c, a * s
        else:
            a0 = ctx.const(scales0.reshape(-1, 1))
            wc, ws = a0 * c, a0 * s
        form = self._form.with_w(ops.vstack([wc, ws]))
        u = ops.synthesize(form)
        rms = form.power(scales0) if self.fixed_power else None
        ctx.set_signal(self.name, u, SignalInfo(_names(self.name, L.channels), rms, form))

    def describe(self) -> dict[str, Any]:
        return {"block": "Multisine", "name": self.name, "free": self.free, "layout": self.layout.kind,
                "Ns": self.layout.Ns, "T": self.layout.T, "channels": self.layout.channels,
                "n_lines": self.layout.n_lines}


def _bins_unique(L: Layout) -> bool:
    seen: set[tuple[int, int]] = set()
    for ln in L.lines:
        for c in ln.channels:
            key = (ln.index, c)
            if key in seen:
                return False
            seen.add(key)
    return True


# ------------------------------------------------------------------------------------- predictors
_LINEAR_PREDICTOR = frozenset({S.SMOOTH, S.LINEAR, S.PREDICTOR, S.LINE_COEFFICIENTS})


def _line_input(ctx: Context, block: str, signal: str) -> tuple[Any, SignalInfo, LineForm]:
    x = ctx.signal(signal)
    info = ctx.signal_info[signal]
    if info.lines is None:
        raise InputError(f"{block} reads signal {signal!r}, which has no per-line coefficient form (it must come "
                         "from a Multisine or a linear block of one)")
    return x, info, info.lines


@dataclass
class LinearSteadyState(Block):
    """Predictor block: the periodic steady-state response of a linear plant to a signal in line form.

    The output is linear in the input's per-line coefficients through the plant's sampled
    (zero-order-hold) frequency response on the signal's lines, so it is exact; it is published with its
    own line form (``coef_out[l] = G_l coef_in[l]``), so linear blocks chain (decoupler -> plant).

    Parameters
    ----------
    plant : object
        Anything with ``line_response(indices, Ns, T) -> (n, p, m)`` complex (for example
        :class:`crident.plants.LinearPlant`).
    input : str
        Name of the input signal (default ``"u"``); it must carry a line form.
    name : str
        Name of the published output signal (default ``"y"``).
    """

    plant: Any
    input: str = "u"
    name: str = "y"

    _reads, _publishes, _structure = "input", "name", _LINEAR_PREDICTOR

    def __post_init__(self) -> None:
        if not callable(getattr(self.plant, "line_response", None)):
            raise InputError(f"LinearSteadyState.plant must have line_response(indices, Ns, T), got "
                             f"{type(self.plant).__name__}")
        check_name(self.input, "LinearSteadyState.input")
        check_name(self.name, "LinearSteadyState.name")

    def build(self, ctx: Context) -> None:
        _x, info, form = _line_input(ctx, f"LinearSteadyState({self.name!r})", self.input)
        G = np.asarray(self.plant.line_response(form.indices, form.Ns, form.T))
        if G.ndim != 3 or G.shape[0] != form.n_lines or G.shape[2] != form.channels:
            raise InputError(
                f"plant response has shape {G.shape}; expected (n_lines={form.n_lines}, p, m={form.channels}): "
                "the plant's number of inputs must equal the layout's channels"
            )
        _check_excitation(self.plant, form, G, self.name)
        out = form.mapped(G)
        y = ctx.ops.synthesize(out)
        # Every output mixes all channels: its power is phase-invariant only when each harmonic
        # carries a single line (one phase), whatever channels that line drives.
        rms = out.fixed_rms() if info.rms is not None else None
        ctx.set_signal(self.name, y, SignalInfo(_names(self.name, G.shape[1]), rms, out))

    def describe(self) -> dict[str, Any]:
        return {"block": "LinearSteadyState", "name": self.name, "input": self.input,
                "plant": getattr(self.plant, "name", type(self.plant).__name__)}


def _check_excitation(plant: Any, form: LineForm, G: np.ndarray, signal: str) -> None:
    """Refuse a plant output with no power on the signal's lines (a zero gain row, a time constant so long
    that ``T/tau`` underflows): ``plant.check_excitation`` where the plant has one, else the sampled
    response ``G`` (``(n, p, m)``) itself; the message names the signal and the channel."""
    power = np.sum(np.abs(G) ** 2, axis=(0, 2)) if G.size else np.zeros(G.shape[1])
    top = float(np.max(power)) if power.size else 0.0
    bad = [i for i, pw in enumerate(power) if not (math.isfinite(pw) and pw > 0.0 and pw > 1e-24 * top)]
    reason = ""
    check = getattr(plant, "check_excitation", None)
    if callable(check):
        try:
            check(form.indices, form.Ns, form.T)
        except InputError as exc:
            reason = str(exc)
            if not bad:
                bad = [int(np.argmin(power))]
    if bad:
        names = _names(signal, G.shape[1])
        why = reason or (f"response power {power[bad[0]]:.3g} on the {form.n_lines} lines (a zero gain row, or "
                         "T/tau underflowing): its crest factor max|y|/rms(y) is undefined")
        raise InputError(f"signal {signal!r} channel {names[bad[0]]} has zero power on the layout's lines: {why}")


@dataclass
class Gain(Block):
    """Predictor block: a static gain ``y(k) = K x(k)`` (a constant ``(p, m)`` matrix, e.g. a steady-state
    decoupler).  Works on any signal; a signal in line form gives an output in line form
    (``coef_out = coef_in K^T``).

    Parameters
    ----------
    K : array_like, shape (p, m)
        The gain matrix.
    input : str
        Input signal name.
    name : str
        Published output signal name.
    """

    K: np.ndarray
    input: str = "u"
    name: str = "v"

    _reads, _publishes, _structure = "input", "name", _LINEAR_PREDICTOR

    def __post_init__(self) -> None:
        try:
            K = np.asarray(self.K, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"Gain.K must be a 2-D matrix of numbers (p, m), got {self.K!r}") from exc
        if K.ndim != 2 or K.size == 0 or not np.all(np.isfinite(K)):
            raise InputError(f"Gain.K must be a finite non-empty 2-D matrix (p, m), got shape {K.shape}"
                             + ("" if K.ndim != 2 or np.all(np.isfinite(K)) else " with a NaN or inf entry"))
        self.K = K
        check_name(self.input, "Gain.input")
        check_name(self.name, "Gain.name")

    def line_response(self, indices: np.ndarray, Ns: int, T: float) -> np.ndarray:
        """The gain on every line, shape ``(n, p, m)`` (real)."""
        return np.broadcast_to(self.K, (np.asarray(indices).size, *self.K.shape)).astype(complex)

    def build(self, ctx: Context) -> None:
        x = ctx.signal(self.input)
        info = ctx.signal_info[self.input]
        m = ctx.ops.ncols(x)
        if self.K.shape[1] != m:
            raise InputError(f"Gain({self.name!r}).K has {self.K.shape[1]} columns; signal {self.input!r} has {m} "
                             "channels")
        y = ctx.ops.rmatmul(x, self.K.T)
        out = info.lines.mapped(self.K) if info.lines is not None else None
        rms = out.fixed_rms() if out is not None and info.rms is not None else None
        ctx.set_signal(self.name, y, SignalInfo(_names(self.name, self.K.shape[0]), rms, out))

    def describe(self) -> dict[str, Any]:
        return {"block": "Gain", "name": self.name, "input": self.input, "K": self.K.tolist()}


@dataclass
class _DifferenceEquation(Block):
    """The fields and checks :class:`Recursion` and :class:`~crident.formulations.weyl.RecursionFromRest` share:
    the model ``f(ops, y_past, u_past)`` of ``outputs`` outputs, fed ``na`` past outputs and ``nb`` input samples
    of the signal ``input``, published as ``name`` (the subclasses document them)."""

    f: Callable[..., Any]
    outputs: int
    na: int = 1
    nb: int = 2
    input: str = "u"
    name: str = "y"

    def _check_equation(self, kind: str) -> None:
        """Check and normalize the shared fields; ``kind`` (the class name) prefixes the messages."""
        if not callable(self.f):
            raise InputError(f"{kind}.f must be callable f(ops, y_past, u_past), got {type(self.f).__name__}")
        self.outputs = require_int(f"{kind}.outputs", self.outputs, 1, what="number of outputs p")
        self.na = require_int(f"{kind}.na", self.na, 0, what="number of past outputs")
        self.nb = require_int(f"{kind}.nb", self.nb, 0, what="number of input samples")
        check_name(self.input, f"{kind}.input")
        check_name(self.name, f"{kind}.name")


@dataclass
class Recursion(_DifferenceEquation):
    """Predictor block: a periodic difference-equation model solved as equality constraints.

    The output ``y`` (shape ``(Ns, p)``) is a decision variable tied to the input by
    ``y(k) = f(ops, [y(k-1), ..., y(k-na)], [u(k), ..., u(k-nb)])`` for every ``k`` with periodic
    indexing (one period of the periodic steady state).  ``f`` is written against the algebra (use
    arithmetic and ``ops`` functions), so ARX and NARX models plug in alike.

    Parameters
    ----------
    f : callable
        ``f(ops, y_past, u_past) -> (Ns, p)`` with ``y_past[i]`` = y delayed by ``i+1`` samples and
        ``u_past[j]`` = u delayed by ``j`` samples.
    outputs : int
        Number of outputs ``p``.
    na, nb : int
        Number of past outputs and of input samples ``f`` receives.
    input, name : str
        Input signal and published output signal names.
    init : float
        Start value of ``y`` for the solvers (the verification uses the solved values).
    """

    init: float = 0.0

    _reads, _publishes, _structure = "input", "name", frozenset({S.SMOOTH, S.PREDICTOR})

    def __post_init__(self) -> None:
        self._check_equation("Recursion")
        self.init = require_finite("Recursion.init", self.init)

    def build(self, ctx: Context) -> None:
        u = ctx.signal(self.input)
        Ns = ctx.ops.nrows(u)
        yv = ctx.variable("y", Ns * self.outputs, init=self.init)
        cols = [yv[j * Ns : (j + 1) * Ns, :] for j in range(self.outputs)]
        y = ctx.ops.hstack(cols)
        y_past = [ctx.ops.roll(y, i + 1) for i in range(self.na)]
        u_past = [ctx.ops.roll(u, j) for j in range(self.nb)]
        rhs = self.f(ctx.ops, y_past, u_past)
        ctx.add_eq("dynamics", y - rhs, 0.0)
        ctx.set_signal(self.name, y, SignalInfo(_names(self.name, self.outputs)), liftable=False)


def _response(obj: Any, what: str, indices: np.ndarray, Ns: int, T: float, shape: tuple[int | None, ...]) -> np.ndarray:
    if not hasattr(obj, "line_response"):
        raise InputError(f"ClosedLoop {what} must have line_response(indices, Ns, T), got {type(obj).__name__}")
    R = np.asarray(obj.line_response(indices, Ns, T), dtype=complex)
    return _check_shape(R, what, shape)


def _check_shape(R: np.ndarray, what: str, shape: tuple[int | None, ...]) -> np.ndarray:
    ok = R.ndim == 3 and all(want is None or got == want for got, want in zip(R.shape, shape, strict=True))
    if not ok:
        raise InputError(f"ClosedLoop {what} response has shape {R.shape}; expected {shape} (None: any)")
    return R


def _two_dof(controller: Any) -> bool:
    """True for a controller with ``loop_responses`` (the 2-DOF protocol: ``U = Kr R - Ky Y``)."""
    return callable(getattr(controller, "loop_responses", None))


class ClosedLoop(Composite):
    """Composite block: a plant under feedback, ``u = D C (r - y)``, ``y = P u`` ((2.130)-(2.131)), in
    periodic steady state; or, for a 2-DOF controller, ``u = D (Kr r - Ky y)``.

    The loop is written as linear equality constraints on lifted per-line variables: the real and
    imaginary parts of the per-line amplitudes of ``u`` (sub-block ``<name>.controller``, variable
    ``u_lines``) and of ``y`` (sub-block ``<name>.plant``, variable ``y_lines``), tied by
    ``Y_l = P_l U_l`` (``<name>.plant.dynamics_re/_im``) and ``U_l = D_l C_l (R_l - Y_l)``
    (``<name>.controller.law_re/_im``; 2-DOF: ``U_l = D_l (Kr_l R_l - Ky_l Y_l)``) on every line ``l`` of
    the reference.  The published signals are synthesised from them (``u`` in the controller's scope,
    ``y`` in the plant's, ``e = r - y`` in the loop's), so lifted samples are named
    ``loop.plant.y_samples`` and so on.  Each also carries the line form of the closed-loop gains
    (``U = (I + D Ky P)^-1 D Kr R``, ``Kr = Ky = C`` for 1-DOF), which the constraints reproduce.

    A periodic steady state exists only for a stable loop: on build the block refuses (``InputError``)
    a loop whose ``I + D Ky P`` is singular on a line of the reference (a closed-loop pole on the unit
    circle at that frequency, the lines named) and, when the plant (``discretize``) and the controller
    have state-space forms, a loop with a closed-loop pole on or outside the unit circle (the poles named).

    Parameters
    ----------
    plant : object
        ``line_response(indices, Ns, T) -> (n, p, m)``.
    controller : object
        A discrete LTI controller.  1-DOF: from the error to the control, ``line_response -> (n, m', p)``
        (for example :class:`crident.formulations.controllers.DiscretePI`).  2-DOF (used when present):
        ``loop_responses(indices, Ns, T) -> (Kr, Ky)``, each ``(n, m', p)`` complex,
        ``U_l = Kr_l R_l - Ky_l Y_l`` (:class:`crident.formulations.controllers.LinearController`, the
        unconstrained MPC).
    decoupler : object, optional
        ``line_response -> (n, m, m')`` applied after the controller (a steady-state decoupler, a
        :class:`Gain`...); ``None`` for none.
    reference : str
        The reference signal (in line form, e.g. a :class:`Multisine`), ``p`` channels.
    signals : tuple of str
        Names of the published input, output and error signals (default ``("u", "y", "e")``).
    name : str
        Block name (default ``"loop"``).
    check_stability : bool or None
        ``None`` (default): check the closed-loop poles when state-space forms are available; ``True``:
        require them (``InputError`` otherwise); ``False``: check only the per-line singularity.
    lift : bool or None
        ``None`` (default): the published signals are lifted when the formulation lifts signals.
        ``True``: ``u`` and ``y`` are lifted (``loop.controller.u_samples``, ``loop.plant.y_samples``)
        whatever the formulation does, and ``e = r - y`` is not; with ``Formulation(lift=False)`` the
        reference's samples are then not lifted either.  The limits and the crest factor on ``u`` and ``y``
        keep their sparse rows, without the dense defining rows of ``r`` and ``e`` that no constraint reads
        (Table 3: 840 fewer variables and rows).
    """

    def __init__(self, plant: Any, controller: Any, decoupler: Any | None = None, reference: str = "r",
                 signals: Sequence[str] = ("u", "y", "e"), name: str = "loop",
                 check_stability: bool | None = None, lift: bool | None = None) -> None:
        super().__init__([], name=name)
        self.plant, self.controller, self.decoupler = plant, controller, decoupler
        self.reference = check_name(reference, "ClosedLoop.reference")
        if isinstance(signals, str):
            raise InputError(f"ClosedLoop.signals must be three names (u, y, e), got the string {signals!r}")
        sig = _check_names(tuple(signals), "ClosedLoop.signals")
        if len(sig) != 3 or len(set(sig)) != 3 or reference in sig:
            raise InputError(f"ClosedLoop.signals must be three distinct names (u, y, e) other than the reference "
                             f"{reference!r}, got {signals!r}")
        self.signals = sig
        if check_stability not in (None, True, False):
            raise InputError(f"ClosedLoop.check_stability must be None, True or False, got {check_stability!r}")
        self.check_stability = check_stability
        if lift not in (None, True):
            raise InputError(f"ClosedLoop.lift must be None or True, got {lift!r}")
        self.lift = lift

    @property
    def two_dof(self) -> bool:
        """True when the controller follows the 2-DOF protocol (``loop_responses``)."""
        return _two_dof(self.controller)

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.reference,)

    @property
    def publishes(self) -> tuple[str, ...]:
        return self.signals

    @property
    def structure(self) -> frozenset[str]:
        return frozenset({S.SMOOTH, S.LINEAR, S.PREDICTOR, S.LINE_COEFFICIENTS, S.CONIC_ZERO})

    def responses(self, form: LineForm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plant ``P`` ``(n, p, m)`` and the loop's reference and feedback gains ``D Kr`` and ``D Ky``
        ``(n, m, p)`` on the lines (the same array twice, ``D C``, for a 1-DOF controller)."""
        idx, Ns, T, p = form.indices, form.Ns, form.T, form.channels
        n = form.n_lines
        P = _response(self.plant, "plant", idx, Ns, T, (n, p, None))
        m = P.shape[2]
        if self.two_dof:
            pair = self.controller.loop_responses(idx, Ns, T)
            if not isinstance(pair, tuple | list) or len(pair) != 2:
                raise InputError("ClosedLoop controller loop_responses must return a pair (Kr, Ky)")
            Kr = _check_shape(np.asarray(pair[0], dtype=complex), "controller (Kr)", (n, None, p))
            Ky = _check_shape(np.asarray(pair[1], dtype=complex), "controller (Ky)", (n, Kr.shape[1], p))
        else:
            Kr = Ky = _response(self.controller, "controller", idx, Ns, T, (n, None, p))
        if self.decoupler is not None:
            D = _response(self.decoupler, "decoupler", idx, Ns, T, (n, m, Kr.shape[1]))
            same = Kr is Ky
            Kr = np.einsum("lij,ljk->lik", D, Kr)
            Ky = Kr if same else np.einsum("lij,ljk->lik", D, Ky)
        if Kr.shape[1] != m:
            raise InputError(f"ClosedLoop: the controller (with decoupler) gives {Kr.shape[1]} inputs, the plant "
                             f"takes {m}")
        return P, Kr, Ky

    def gains(self, form: LineForm) -> tuple[np.ndarray, np.ndarray]:
        """Closed-loop per-line gains from the reference: ``G_u = (I + Ky P)^-1 Kr`` ``(n, m, p)`` and
        ``G_y = P G_u`` ``(n, p, p)`` (``Kr = Ky = D C`` for 1-DOF)."""
        P, Kr, Ky = self.responses(form)
        self._check_loop(form, P, Ky)
        m = P.shape[2]
        Gu = np.linalg.solve(np.eye(m)[None] + Ky @ P, Kr)
        return Gu, P @ Gu

    def poles(self, T: float) -> np.ndarray | None:
        """The nominal closed-loop poles at sampling time ``T`` (:func:`crident.systems.interconnect` of the
        plant, the controller and the decoupler), or ``None`` when one of them has no state-space form."""
        try:
            loop = interconnect(self.plant, self.controller, self.decoupler, T)
        except NoStateSpace:
            return None
        return loop.poles

    def _check_loop(self, form: LineForm, P: np.ndarray, Ky: np.ndarray) -> None:
        """Refuse a loop with no periodic steady state (see the class notes)."""
        m = P.shape[2]
        det = np.abs(np.linalg.det(np.eye(m)[None] + Ky @ P))
        scale = 1.0 + np.linalg.norm(Ky @ P, axis=(1, 2))
        bad = np.flatnonzero(~(det > 1e-10 * scale ** m))
        if bad.size:
            raise InputError(
                f"ClosedLoop({self.name!r}): I + D Ky P is singular on the reference lines (DFT bins) "
                f"{[int(i) for i in np.asarray(form.indices)[bad]]}: the closed loop has a pole on the unit circle "
                "at those frequencies and no periodic steady state")
        if self.check_stability is False:
            return
        poles = self.poles(form.T)
        if poles is None:
            if self.check_stability:
                raise InputError(f"ClosedLoop({self.name!r}).check_stability=True needs state-space forms: the "
                                 "plant's discretize(T) and a controller with A, B, C, D (or as_linear_controller()), "
                                 "and a constant decoupler (K)")
            return
        out = poles[np.abs(poles) >= 1.0 - 1e-10]
        if out.size:
            shown = ", ".join(f"{z.real:.6g}{z.imag:+.6g}j (|z| = {abs(z):.6g})" for z in out[:8])
            raise InputError(
                f"ClosedLoop({self.name!r}): the nominal closed loop is unstable, closed-loop poles on or outside "
                f"the unit circle: {shown}; an unstable loop has no periodic steady state (retune the controller)")

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        r, info, form = _line_input(ctx, f"ClosedLoop({self.name!r})", self.reference)
        P, Kr, Ky = self.responses(form)
        _check_excitation(self.plant, form, P, self.signals[1])
        Gu, Gy = self.gains(form)
        n, p, m = form.n_lines, form.channels, P.shape[2]
        R_re, R_im = ops.split_lines(form)

        def lifted(width: int, G: np.ndarray) -> Callable[[np.random.Generator, Context], np.ndarray]:
            def init(_rng: np.random.Generator, _ctx: Context) -> np.ndarray:
                X = np.einsum("lij,lj->li", G, np.asarray(R_re, dtype=float) + 1j * np.asarray(R_im, dtype=float))
                return np.concatenate([X.real.reshape(-1, order="F"), X.imag.reshape(-1, order="F")])
            return init

        def split(v: Any, width: int) -> tuple[Any, Any]:
            re = ops.hstack([v[c * n : (c + 1) * n, :] for c in range(width)])
            im = ops.hstack([v[(width + c) * n : (width + c + 1) * n, :] for c in range(width)])
            return re, im

        with ctx.scope("controller"):
            U_re, U_im = split(ctx.variable("u_lines", 2 * n * m, init=lifted(m, Gu), lifted=True), m)
        with ctx.scope("plant"):
            Y_re, Y_im = split(ctx.variable("y_lines", 2 * n * p, init=lifted(p, Gy), lifted=True), p)
            PU_re, PU_im = ops.line_product(P, U_re, U_im)
            ctx.add_eq("dynamics_re", Y_re - PU_re, 0.0)
            ctx.add_eq("dynamics_im", Y_im - PU_im, 0.0)
        with ctx.scope("controller"):
            if Kr is Ky:  # 1-DOF: U = D C (R - Y)
                CE_re, CE_im = ops.line_product(Kr, R_re - Y_re, R_im - Y_im)
            else:  # 2-DOF: U = D Kr R - D Ky Y
                KR_re, KR_im = ops.line_product(Kr, R_re, R_im)
                KY_re, KY_im = ops.line_product(Ky, Y_re, Y_im)
                CE_re, CE_im = KR_re - KY_re, KR_im - KY_im
            ctx.add_eq("law_re", U_re - CE_re, 0.0)
            ctx.add_eq("law_im", U_im - CE_im, 0.0)
        su, sy, se = self.signals
        fixed = info.rms is not None
        u_form, y_form = form.mapped(Gu), form.mapped(Gy)
        e_form = form.mapped(np.eye(p)[None] - Gy)
        own = self.lift is True  # lift u and y here, not e (and never twice)

        def publish(name: str, x: Any, width: int, lf: LineForm) -> None:
            if own and not ctx.lift_signals:
                x = ctx.lift(f"{name}_samples", x)
            ctx.set_signal(name, x, SignalInfo(_names(name, width), lf.fixed_rms() if fixed else None, lf))

        with ctx.scope("controller"):
            publish(su, ops.synthesize_split(form.indices, form.Ns, U_re, U_im), m, u_form)
        with ctx.scope("plant"):
            publish(sy, ops.synthesize_split(form.indices, form.Ns, Y_re, Y_im), p, y_form)
        ctx.set_signal(se, r - ctx.signal(sy), SignalInfo(_names(se, p), e_form.fixed_rms() if fixed else None,
                                                          e_form), liftable=not own)

    def describe(self) -> dict[str, Any]:
        def label(o: Any) -> str | None:
            return None if o is None else getattr(o, "name", type(o).__name__)

        return {"block": "ClosedLoop", "name": self.name, "reference": self.reference, "signals": list(self.signals),
                "plant": label(self.plant), "controller": label(self.controller),
                "decoupler": label(self.decoupler), "two_dof": self.two_dof,
                "check_stability": self.check_stability, "lift": self.lift}


# -------------------------------------------------------------------------------------- objectives
def _rms_expr(ctx: Context, x: Any, info: SignalInfo, c: int, signal: str = "") -> Any:
    """rms of channel ``c``: a constant for fixed-power signals, an expression otherwise.

    A fixed rms that is zero, not finite, or so small that its inverse overflows is refused with an
    :class:`~crident.errors.InputError` naming the signal and channel (the crest factor divides by it)."""
    if info.rms is not None:
        r = float(info.rms[c])
        if not (math.isfinite(r) and r > 0.0 and math.isfinite(1.0 / r)):
            ch = info.channels[c] if c < len(info.channels) else str(c + 1)
            raise InputError(f"signal {signal!r} channel {ch} has zero power on the layout's lines (rms {r:.3g}): "
                             "its crest factor max|x|/rms(x) is undefined (a zero gain, or a response that "
                             "underflows on the lines)")
        return r
    col = ctx.ops.column(x, c)
    n = ctx.ops.nrows(x)
    return ctx.ops.sqrt(ctx.ops.sum_rows(col * col) / n + 1e-300)


def _strs(v: Sequence[str] | str) -> tuple[str, ...]:
    return (v,) if isinstance(v, str) else tuple(v)


@dataclass
class CrestFactor(Block):
    """Objective block: minimise the crest factor in epigraph form (2.119)-(2.120).

    ``min t`` subject to ``-t rms(x_c) <= x_c(k) <= t rms(x_c)`` for every sample ``k`` and every
    channel ``c`` of every signal in ``signals``.  With ``aggregate="max"`` one ``t`` bounds all of them:
    the min-max problems (2.123), (2.126), (2.129).  With ``aggregate="sum"`` every channel has its own
    ``t_c`` and the objective is their sum (decoupled channels each reach their own optimum).

    Parameters
    ----------
    signals : sequence of str
        Signal names, e.g. ``("u",)``, ``("y",)`` or ``("u", "y")``.
    channels : dict, optional
        Per signal, the zero-based channels to include (default all).
    aggregate : {"max", "sum"}
    lift_rms : bool
        For a channel whose rms is not a constant of the model (free snow amplitudes), declare it as a
        lifted variable ``<name>.rms_<signal><channel>`` with the defining equality ``rms^2 = mean(x^2)``
        (family ``rms_<signal><channel>_definition``), so that each epigraph row has three nonzeros instead
        of one per sample (a sparse KKT system for Ipopt: one seeded start of an early Table 3 model took
        34 s instead of 455 s).  Default ``False``: the rms expression inside every row.
    """

    signals: Sequence[str] = ("u",)
    channels: dict[str, Sequence[int]] | None = None
    aggregate: str = "max"
    name: str = "objective"
    lift_rms: bool = False

    _reads, _structure = "signals", frozenset({S.SMOOTH, S.MINMAX, S.CREST_FACTOR, S.OBJECTIVE})

    def __post_init__(self) -> None:
        self.signals = _check_names(_strs(self.signals), "CrestFactor.signals")
        if not self.signals:
            raise InputError("CrestFactor.signals must name at least one signal")
        if self.aggregate not in ("max", "sum"):
            raise InputError(f"CrestFactor.aggregate must be 'max' or 'sum', got {self.aggregate!r}")
        if not isinstance(self.lift_rms, bool | np.bool_):
            raise InputError(f"CrestFactor.lift_rms must be True or False, got {self.lift_rms!r}")
        check_name(self.name, "CrestFactor.name")
        if self.channels is not None:
            if not isinstance(self.channels, dict):
                raise InputError(f"CrestFactor.channels must be a dict signal -> channels, got {self.channels!r}")
            for k, v in self.channels.items():
                if k not in self.signals:
                    raise InputError(f"CrestFactor.channels names signal {k!r}, not one of signals {self.signals}")
                for c in v:
                    require_int(f"CrestFactor.channels[{k!r}]", c, 0, what="zero-based channel")

    @property
    def targets(self) -> tuple[str, ...]:
        """The signals of the min-max (structure term ``min-max``)."""
        return tuple(self.signals)

    def _selection(self, s: str, n: int) -> list[int]:
        return _channel_sel(None if self.channels is None else self.channels.get(s), n,
                            f"CrestFactor channels of {s!r}")

    def _targets(self, ctx: Context) -> list[tuple[str, int]]:
        out = []
        for s in self.signals:
            x = ctx.signal(s)
            out += [(s, c) for c in self._selection(s, ctx.ops.ncols(x))]
        return out

    def crest_factors(self, signals: dict[str, np.ndarray]) -> np.ndarray:
        """The crest factor of every targeted channel, in target order, from the samples
        (:func:`crident.signals.metrics.crest_factors`: ``nan`` for a channel without power)."""
        cfs = []
        for s in self.signals:
            x = np.asarray(signals[s], dtype=float)
            cfs.append(crest_factors(x[:, self._selection(s, x.shape[1])]))
        return np.concatenate(cfs)

    def objective_value(self, signals: dict[str, np.ndarray]) -> float:
        """The objective recomputed from the signals: the largest crest factor of the targets
        (``aggregate="max"``) or their sum (``"sum"``), whatever the epigraph variable's value."""
        cfs = self.crest_factors(signals)
        return float(cfs.max() if self.aggregate == "max" else cfs.sum())

    def build(self, ctx: Context) -> None:
        targets = self._targets(ctx)
        nt = 1 if self.aggregate == "max" else len(targets)

        def init_t(_rng: np.random.Generator, c: Context) -> np.ndarray:
            # t starts at the crest factors, at least its bound 1 (where a channel has no power, no CF)
            cfs = np.fmax(self.crest_factors({s: np.asarray(c.signal(s)) for s in self.signals}), 1.0)
            return np.array([cfs.max()]) if nt == 1 else cfs

        t = ctx.variable("t", nt, lb=1.0, init=init_t)
        for i, (s, c) in enumerate(targets):
            x = ctx.ops.column(ctx.signal(s), c)
            ti = t[0:1, :] if nt == 1 else t[i : i + 1, :]
            rms = _rms_expr(ctx, ctx.signal(s), ctx.signal_info[s], c, s)
            if isinstance(rms, float):
                xs = x * (1.0 / rms)
                ctx.add_le(f"cf_{s}{c + 1}_upper", xs - _ones_like(ctx, x) * ti, 0.0)
                ctx.add_le(f"cf_{s}{c + 1}_lower", -xs - _ones_like(ctx, x) * ti, 0.0)
            else:
                if self.lift_rms:
                    rms = self._lifted_rms(ctx, s, c, x)
                ctx.add_le(f"cf_{s}{c + 1}_upper", x - _ones_like(ctx, x) * (ti * rms), 0.0)
                ctx.add_le(f"cf_{s}{c + 1}_lower", -x - _ones_like(ctx, x) * (ti * rms), 0.0)
        obj = t[0, 0] if nt == 1 else _sum_col(ctx, t)
        ctx.minimize(obj)

    def _lifted_rms(self, ctx: Context, s: str, c: int, x: Any) -> Any:
        """The rms of channel ``c`` of ``s`` as a lifted variable tied by ``rms^2 = mean(x^2)``."""
        def init(_rng: np.random.Generator, cx: Context) -> np.ndarray:
            col = np.asarray(cx.signal(s), dtype=float)[:, c]
            return np.array([math.sqrt(float(np.mean(col * col)))])

        v = ctx.variable(f"rms_{s}{c + 1}", 1, lb=0.0, init=init, lifted=True)
        n = ctx.ops.nrows(x)
        ctx.add_eq(f"rms_{s}{c + 1}_definition", v * v - ctx.ops.sum_rows(x * x) * (1.0 / n), 0.0)
        return v[0:1, :]

    def describe(self) -> dict[str, Any]:
        out = {"block": "CrestFactor", "signals": list(self.signals), "aggregate": self.aggregate}
        if self.lift_rms:
            out["lift_rms"] = True
        return out


def _ones_like(ctx: Context, x: Any) -> Any:
    return ctx.const(np.ones((ctx.ops.nrows(x), 1)))


def _sum_col(ctx: Context, t: Any) -> Any:
    s = ctx.ops.sum_rows(t)
    return s[0, 0]


@dataclass
class PeakAmplitude(Block):
    """Objective block: minimise the peak ``max_k |x_c(k)|`` over the chosen signals (an LP when the
    signals are linear in the variables, e.g. a snow-line design with fixed phases)."""

    signals: Sequence[str] = ("u",)
    name: str = "objective"
    channels = None  # the min-max covers every channel

    _reads, _structure = "signals", frozenset({S.SMOOTH, S.LINEAR, S.MINMAX, S.OBJECTIVE})

    def __post_init__(self) -> None:
        self.signals = _check_names(_strs(self.signals), "PeakAmplitude.signals")
        if not self.signals:
            raise InputError("PeakAmplitude.signals must name at least one signal")
        check_name(self.name, "PeakAmplitude.name")

    @property
    def targets(self) -> tuple[str, ...]:
        """The signals of the min-max (structure term ``min-max``)."""
        return tuple(self.signals)

    def objective_value(self, signals: dict[str, np.ndarray]) -> float:
        """The peak ``max |x|`` over every channel of the targets, recomputed from the samples."""
        return max(float(np.max(np.abs(np.asarray(signals[s], dtype=float)))) for s in self.signals)

    def build(self, ctx: Context) -> None:
        def init_t(_rng: np.random.Generator, c: Context) -> np.ndarray:
            return np.array([self.objective_value({s: np.asarray(c.signal(s)) for s in self.signals})])

        t = ctx.variable("t", 1, lb=0.0, init=init_t)
        for s in self.signals:
            x = ctx.signal(s)
            T = ctx.const(np.ones((ctx.ops.nrows(x), ctx.ops.ncols(x))))
            ctx.add_le(f"peak_{s}_upper", x - T * t[0, 0], 0.0)
            ctx.add_le(f"peak_{s}_lower", -x - T * t[0, 0], 0.0)
        ctx.minimize(t[0, 0])

    def describe(self) -> dict[str, Any]:
        return {"block": "PeakAmplitude", "name": self.name, "signals": list(self.signals)}


@dataclass
class LpCrestFactor(Block):
    """Objective block: the smooth surrogate ``(mean_k,c (x_c(k) / (rms_c s))^p)^(1/p) s`` of the
    maximum crest factor (Pólya's algorithm, (2.113)-(2.114)); ``s`` is a reference level (about the
    current crest factor) that keeps the powers in range.  Used by the constrained Pólya continuation.

    Parameters
    ----------
    signals : sequence of str
        The signals whose channels enter the norm.
    p : int
        Even exponent >= 2.
    reference : float
        The level ``s``.
    root : bool
        ``True`` (default): the objective is the surrogate above, a crest-factor-like number.
        ``False``: its ``p``-th power over ``s^p``, ``mean (x / (rms s))^p``, the ``L_p`` of (2.114).
        Same minimisers; but without the outer root the Hessian is diagonal in the samples, where the
        root couples every sample with every other one (a dense block of ``(Ns * channels)^2``
        entries: 150 s to compile Table 2 case 4 instead of under 1 s).
    """

    signals: Sequence[str] = ("u",)
    p: float = 4.0
    reference: float = 1.0
    name: str = "objective"
    root: bool = True

    _reads, _structure = "signals", frozenset({S.SMOOTH, S.OBJECTIVE})

    def __post_init__(self) -> None:
        self.signals = _check_names(_strs(self.signals), "LpCrestFactor.signals")
        if not self.signals:
            raise InputError("LpCrestFactor.signals must name at least one signal")
        p = require_finite("LpCrestFactor.p", self.p)
        if not (p >= 2 and int(p) == p and int(p) % 2 == 0):
            raise InputError(f"LpCrestFactor.p must be an even integer >= 2, got {self.p}")
        self.p = p
        self.reference = require_finite("LpCrestFactor.reference", self.reference, positive=True)
        self.root = require_bool("LpCrestFactor.root", self.root)
        check_name(self.name, "LpCrestFactor.name")

    def build(self, ctx: Context) -> None:
        total = 0.0
        count = 0
        p = int(self.p)
        for s in self.signals:
            x = ctx.signal(s)
            info = ctx.signal_info[s]
            for c in range(ctx.ops.ncols(x)):
                rms = _rms_expr(ctx, x, info, c, s)
                z = ctx.ops.column(x, c) * (1.0 / (rms * self.reference))
                z2 = z * z
                zp = z2
                for _ in range(p // 2 - 1):
                    zp = zp * z2
                total = total + ctx.ops.sum_rows(zp)[0, 0]
                count += ctx.ops.nrows(x)
        mean = total / count
        ctx.minimize((mean ** (1.0 / p)) * self.reference if self.root else mean)


# ------------------------------------------------------------------------------------------ limits
def _limit_array(value: float | Sequence[float], n: int, what: str) -> np.ndarray:
    """``value`` (a scalar or one value per channel) as ``n`` per-channel values; ``what`` names it in the
    message (the limits' bounds, :class:`~crident.formulations.weyl.WeylDiscrepancy`'s box)."""
    a = as_float_array(what, value, finite=False).reshape(-1)
    if a.size == 1:
        a = np.full(n, a[0])
    if a.shape != (n,):
        raise InputError(f"{what} must be a scalar or one value per channel ({n}), got {a.size} values")
    return a


_LIMIT = frozenset({S.SMOOTH, S.LINEAR, S.LIMITS})


@dataclass
class AmplitudeLimit(Block):
    """Limit block: ``lower_c <= x_c(k) <= upper_c`` for every sample, (2.125), (2.128).

    Parameters
    ----------
    signal : str
        Signal name.
    max_abs : float or sequence, optional
        Symmetric limit ``|x_c(k)| <= max_abs_c`` (scalar or one per channel), ``>= 0``; ``inf`` leaves
        a channel unlimited.
    lower, upper : float or sequence, optional
        Asymmetric limits (override ``max_abs`` on their side); finite, or ``-inf`` / ``+inf`` for an
        unlimited channel.  NaN is refused everywhere (it would silently be no limit).
    """

    signal: str
    max_abs: float | Sequence[float] | None = None
    lower: float | Sequence[float] | None = None
    upper: float | Sequence[float] | None = None
    name: str = ""

    _reads, _structure = "signal", _LIMIT

    def __post_init__(self) -> None:
        check_name(self.signal, "AmplitudeLimit.signal")
        if self.max_abs is None and self.lower is None and self.upper is None:
            raise InputError("AmplitudeLimit needs max_abs, lower or upper")
        if self.max_abs is not None:
            _finite_values(self.max_abs, "AmplitudeLimit.max_abs", nonnegative=True, unlimited=np.inf)
        if self.lower is not None:
            _finite_values(self.lower, "AmplitudeLimit.lower", unlimited=-np.inf)
        if self.upper is not None:
            _finite_values(self.upper, "AmplitudeLimit.upper", unlimited=np.inf)
        if not self.name:
            self.name = f"limit_abs_{self.signal}"
        check_name(self.name, "AmplitudeLimit.name")

    def bounds(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(n, -np.inf)
        hi = np.full(n, np.inf)
        if self.max_abs is not None:
            m = _limit_array(self.max_abs, n, "AmplitudeLimit.max_abs")
            lo, hi = -m, m.copy()
        if self.lower is not None:
            lo = _limit_array(self.lower, n, "AmplitudeLimit.lower")
        if self.upper is not None:
            hi = _limit_array(self.upper, n, "AmplitudeLimit.upper")
        if np.any(lo > hi):
            raise InputError(f"AmplitudeLimit on {self.signal!r}: lower {lo} exceeds upper {hi}")
        return lo, hi

    def build(self, ctx: Context) -> None:
        x = ctx.signal(self.signal)
        lo, hi = self.bounds(ctx.ops.ncols(x))
        for side, bound in (("upper", hi), ("lower", lo)):
            sel = np.flatnonzero(np.isfinite(bound))
            if sel.size == 0:
                continue
            xs = x if sel.size == bound.size else ctx.ops.hstack([ctx.ops.column(x, int(c)) for c in sel])
            if side == "upper":
                ctx.add_le(side, xs, bound[sel][None, :])
            else:
                ctx.add_ge(side, xs, bound[sel][None, :])

    def describe(self) -> dict[str, Any]:
        return {"block": "AmplitudeLimit", "signal": self.signal, "max_abs": _j(self.max_abs),
                "lower": _j(self.lower), "upper": _j(self.upper)}


@dataclass
class MoveLimit(Block):
    """Limit block: periodic move size ``|x_c(k) - x_c(k-1)| <= max_move_c`` for every ``k``, the step
    from the last sample back to the first included (2.124), (2.127).  ``max_move`` is finite and
    ``>= 0`` (scalar or one per channel)."""

    signal: str
    max_move: float | Sequence[float] = field(default=1.0)
    name: str = ""

    _reads, _structure = "signal", _LIMIT

    def __post_init__(self) -> None:
        check_name(self.signal, "MoveLimit.signal")
        _finite_values(self.max_move, "MoveLimit.max_move", nonnegative=True)
        if not self.name:
            self.name = f"limit_move_{self.signal}"
        check_name(self.name, "MoveLimit.name")

    def build(self, ctx: Context) -> None:
        x = ctx.signal(self.signal)
        d = _limit_array(self.max_move, ctx.ops.ncols(x), "MoveLimit.max_move")
        dx = x - ctx.ops.roll(x, 1)
        ctx.add_le("upper", dx, d[None, :])
        ctx.add_ge("lower", dx, -d[None, :])

    def describe(self) -> dict[str, Any]:
        return {"block": "MoveLimit", "signal": self.signal, "max_move": _j(self.max_move)}


def _j(v: Any) -> Any:
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()
