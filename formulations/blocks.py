"""Constraint blocks: signal, predictor, objective and limit blocks.

Every block is written once against :mod:`crident.formulations.algebra` and so works with every
backend.  A block has a unique ``name`` (it becomes the Pyomo ``Block`` and the prefix of its variables
and constraints), a set of ``features`` the solver registry reads to decide which backends may take a
model, and a ``build(ctx)`` method.

Signals are arrays of shape ``(Ns, channels)`` published in the context under a name (``"u"``,
``"y"``, ``"r"`` ...); later blocks refer to them by that name.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from crident.formulations.algebra import Context, SignalInfo

from crident.signals.layout import Layout


class Block:
    """Base class of all blocks.

    Subclasses set ``name`` and implement :meth:`build`.  ``features`` tells the solver registry what
    the block adds to the model (for example ``"phases"``, ``"snow"``, ``"limits"``, ``"predictor"``).
    """

    name: str = "block"

    @property
    def features(self) -> frozenset[str]:
        return frozenset()

    @property
    def structure(self) -> frozenset[str]:
        """What the block adds to the model, in the terms of :mod:`crident.formulations.structure`
        (default: smooth, nothing else claimed)."""
        return frozenset({"smooth"})

    def build(self, ctx: Context) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """JSON-ready description of the block (for exports)."""
        return {"block": type(self).__name__, "name": self.name}


def _channel_sel(channels: Sequence[int] | None, n: int, what: str) -> list[int]:
    if channels is None:
        return list(range(n))
    sel = [int(c) for c in channels]
    for c in sel:
        if not 0 <= c < n:
            raise ValueError(f"{what}: channel {c} is outside 0..{n - 1}")
    return sel


# ---------------------------------------------------------------------------------------- signal
@dataclass
class Multisine(Block):
    """Signal block: a multisine on a spectrum layout, published as signal ``name``.

    Parameters
    ----------
    layout : Layout
        Lines, amplitudes, offsets and snow bounds.
    free : {"phases", "phases+snow", "snow"}
        Decision variables: the phase of every line (``"phases"``); the phases and the amplitude
        scales of the snow lines (``"phases+snow"``); only the snow scales with every phase fixed
        (``"snow"``: the signal is then linear in the variables, an LP/QP for Clarabel).
    phases : array_like, shape (n_lines,), optional
        Fixed phases (rad) when ``free="snow"``; the default start otherwise.
    name : str
        Signal name (default ``"u"``).
    """

    layout: Layout
    free: str = "phases"
    phases: np.ndarray | None = None
    name: str = "u"

    def __post_init__(self) -> None:
        if self.free not in ("phases", "phases+snow", "snow"):
            raise ValueError(f"Multisine.free must be 'phases', 'phases+snow' or 'snow', got {self.free!r}")
        if self.phases is not None:
            p = np.asarray(self.phases, dtype=float).reshape(-1)
            if p.shape != (self.layout.n_lines,):
                raise ValueError(
                    f"Multisine.phases must have one entry per line ({self.layout.n_lines}), got {p.shape}"
                )
            self.phases = p
        elif self.free == "snow":
            raise ValueError("Multisine.phases is required when free='snow' (the phases are then fixed)")
        if self.free == "snow" and not self.layout.free_mask.any():
            raise ValueError("Multisine.free='snow' needs a layout with snow lines (lines with bounds)")
        self._mats: list[sp.csr_matrix] | None = None

    @property
    def _matrices(self) -> list[sp.csr_matrix]:
        """Synthesis matrices of the symbolic realisations, built on first use (the numpy realisation
        synthesises by FFT and never needs them: at ``Ns = 8192`` they take gigabytes)."""
        if self._mats is None:
            self._mats = _multisine_matrices(self.layout)
        return self._mats

    @property
    def features(self) -> frozenset[str]:
        f = {"signal"}
        if self.free in ("phases", "phases+snow"):
            f.add("phases")
        if self.free in ("phases+snow", "snow") and self.layout.free_mask.any():
            f.add("snow")
        return frozenset(f)

    @property
    def fixed_power(self) -> bool:
        """True when no amplitude is a decision variable, no two lines share a bin on a channel and no
        line with a free phase sits on the Nyquist bin (whose power ``A^2 cos^2(phi)`` depends on its
        phase): the power of every channel is then independent of the phases."""
        L = self.layout
        nyquist_free = "phases" in self.features and bool(np.any(2 * L.indices == L.Ns))
        return "snow" not in self.features and not nyquist_free and _bins_unique(L)

    def build(self, ctx: Context) -> None:
        L = self.layout
        n = L.n_lines
        free = L.free_mask
        if "phases" in self.features:
            start = self.phases

            def init_phase(rng: np.random.Generator, _ctx: Context) -> np.ndarray:
                return start.copy() if start is not None else rng.uniform(0.0, 2.0 * np.pi, n)

            phi = ctx.variable("phase", n, init=init_phase)
            c, s = ctx.ops.cos(phi), ctx.ops.sin(phi)
        else:
            assert self.phases is not None
            c, s = ctx.const(np.cos(self.phases).reshape(-1, 1)), ctx.const(np.sin(self.phases).reshape(-1, 1))
        scales0 = L.initial_scales()
        if "snow" in self.features:
            nf = int(free.sum())
            lo = np.array([ln.bounds[0] for ln in L.lines if ln.bounds is not None])
            hi = np.array([ln.bounds[1] for ln in L.lines if ln.bounds is not None])
            a_free = ctx.variable("scale", nf, lb=lo, ub=hi, init=lambda rng, _c: rng.uniform(lo, hi))
            # a = E_fixed @ scales0_fixed + E_free @ a_free  (selection matrices keep this linear)
            E = sp.csr_matrix((np.ones(nf), (np.flatnonzero(free), np.arange(nf))), shape=(n, nf))
            a = ctx.ops.matmul(E, a_free) + ctx.const(np.where(free, 0.0, scales0).reshape(-1, 1))
            wc, ws = a * c, a * s
        else:
            a0 = ctx.const(scales0.reshape(-1, 1))
            wc, ws = a0 * c, a0 * s
        w = ctx.ops.vstack([wc, ws])
        if ctx.numeric:  # exact synthesis by FFT, O(Ns log Ns) time and O(Ns m) memory
            z = np.asarray(wc, dtype=float).reshape(-1) + 1j * np.asarray(ws, dtype=float).reshape(-1)
            u = synthesize_lines(L.indices, L.Ns, (L.amplitude_matrix() * np.exp(1j * L.offset_matrix()))
                                 * z[:, None])
        else:
            u = ctx.ops.hstack([ctx.ops.matmul(M, w) for M in self._matrices])
        rms = None
        if self.fixed_power:
            rms = np.sqrt(0.5 * np.sum((L.amplitude_matrix() * scales0[:, None]) ** 2
                                       * np.where(2 * L.indices == L.Ns, 2.0, 1.0)[:, None], axis=0))
        ctx.set_signal(self.name, u, SignalInfo([f"{self.name}{j + 1}" for j in range(L.channels)], rms))
        ctx.data[("lines", self.name)] = {"layout": L, "w": w, "fixed_power": self.fixed_power}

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


def synthesize_lines(indices: np.ndarray, Ns: int, coef: np.ndarray) -> np.ndarray:
    """``x_c(k) = Re sum_l coef_lc exp(j 2 pi i_l k / Ns)`` for ``k = 0 .. Ns-1``, by one inverse FFT.

    Parameters
    ----------
    indices : numpy.ndarray
        Harmonic index of every line, shape ``(n,)``, ``1 <= i_l <= Ns/2`` (lines may share an index).
    Ns : int
        Samples per period.
    coef : numpy.ndarray
        Complex coefficient of every line on every channel, shape ``(n, m)`` (signal units).

    Returns
    -------
    numpy.ndarray
        Shape ``(Ns, m)``.  Equal (to rounding) to the sum of cosines, the Nyquist line included.
    """
    coef = np.asarray(coef, dtype=complex)
    X = np.zeros((Ns // 2 + 1, coef.shape[1]), dtype=complex)
    nyq = 2 * np.asarray(indices) == Ns
    np.add.at(X, indices, np.where(nyq, 1.0, 0.5)[:, None] * Ns * coef)
    if np.any(nyq):
        X[Ns // 2] = X[Ns // 2].real
    return np.fft.irfft(X, n=Ns, axis=0)


def _multisine_matrices(L: Layout) -> list[sp.csr_matrix]:
    """Per channel ``c`` the matrix ``M_c`` (Ns x 2 n_lines) with ``u_c = M_c [a cos(phi); a sin(phi)]``."""
    k = np.arange(L.Ns)
    ang = 2.0 * np.pi * np.outer(k, L.indices) / L.Ns
    A = L.amplitude_matrix()
    th = L.offset_matrix()
    mats = []
    n = L.n_lines
    for c in range(L.channels):
        on = np.flatnonzero(A[:, c] != 0.0)
        arg = ang[:, on] + th[on, c]
        Mc = np.zeros((L.Ns, 2 * n))
        Mc[:, on] = A[on, c] * np.cos(arg)
        Mc[:, n + on] = -A[on, c] * np.sin(arg)
        mats.append(sp.csr_matrix(Mc))
    return mats


# ------------------------------------------------------------------------------------- predictors
@dataclass
class LinearSteadyState(Block):
    """Predictor block: the periodic steady-state response of a linear plant to a multisine.

    The output is linear in the multisine's Fourier coefficients through the plant's sampled
    (zero-order-hold) frequency response on the signal's lines, so it is exact.

    Parameters
    ----------
    plant : object
        Anything with ``line_response(indices, Ns, T) -> (n, p, m)`` complex (for example
        :class:`crident.plants.LinearPlant`).
    input : str
        Name of the multisine signal it responds to (default ``"u"``).
    name : str
        Name of the published output signal (default ``"y"``).
    """

    plant: Any
    input: str = "u"
    name: str = "y"

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"predictor", "linear_predictor"})

    def build(self, ctx: Context) -> None:
        key = ("lines", self.input)
        if key not in ctx.data:
            raise ValueError(
                f"LinearSteadyState({self.name!r}) needs a Multisine signal named {self.input!r} built before it"
            )
        info = ctx.data[key]
        L: Layout = info["layout"]
        G = np.asarray(self.plant.line_response(L.indices, L.Ns, L.T))
        if G.ndim != 3 or G.shape[0] != L.n_lines or G.shape[2] != L.channels:
            raise ValueError(
                f"plant response has shape {G.shape}; expected (n_lines={L.n_lines}, p, m={L.channels}): "
                "the plant's number of inputs must equal the layout's channels"
            )
        H, rms = _line_response(L, G)
        if ctx.numeric:  # by FFT, like the Multisine block
            w = np.asarray(info["w"], dtype=float).reshape(-1)
            n = L.n_lines
            y = synthesize_lines(L.indices, L.Ns, H * (w[:n] + 1j * w[n:])[:, None])
        else:
            y = ctx.ops.hstack([ctx.ops.matmul(M, info["w"]) for M in _response_matrices(L, H)])
        # Every output mixes all channels: its power is phase-invariant only when each harmonic
        # carries a single line (one phase), whatever channels that line drives.
        fixed = info["fixed_power"] and np.unique(L.indices).size == L.n_lines
        ctx.set_signal(self.name, y, SignalInfo([f"{self.name}{j + 1}" for j in range(G.shape[1])],
                                                rms if fixed else None))

    def describe(self) -> dict[str, Any]:
        return {"block": "LinearSteadyState", "name": self.name, "input": self.input,
                "plant": getattr(self.plant, "name", type(self.plant).__name__)}


def _line_response(L: Layout, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per line and output the complex coefficient ``H_lp = sum_c G_lpc A_lc e^{j theta_lc}`` (before the
    line's own scale and phase) and the outputs' rms at the initial scales."""
    C = L.amplitude_matrix() * np.exp(1j * L.offset_matrix())  # (n, m)
    H = np.einsum("lpc,lc->lp", G, C)  # (n, p)
    scales0 = L.initial_scales()
    nyq = np.where(2 * L.indices == L.Ns, 2.0, 1.0)
    rms = np.sqrt(0.5 * np.sum(np.abs(H * scales0[:, None]) ** 2 * nyq[:, None], axis=0))
    return H, rms


def _response_matrices(L: Layout, H: np.ndarray) -> list[np.ndarray]:
    """Per output the matrix (Ns x 2 n_lines) with ``y_p = M_p [a cos(phi); a sin(phi)]``."""
    k = np.arange(L.Ns)
    E = np.exp(1j * 2.0 * np.pi * np.outer(k, L.indices) / L.Ns)  # (Ns, n)
    mats = []
    for p in range(H.shape[1]):
        Z = E * H[:, p][None, :]
        mats.append(np.hstack([Z.real, -Z.imag]))
    return mats


@dataclass
class Recursion(Block):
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

    f: Callable[..., Any]
    outputs: int
    na: int = 1
    nb: int = 2
    input: str = "u"
    name: str = "y"
    init: float = 0.0

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"predictor", "recursion"})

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
        ctx.set_signal(self.name, y, SignalInfo([f"{self.name}{j + 1}" for j in range(self.outputs)]),
                       liftable=False)


# -------------------------------------------------------------------------------------- objectives
def _rms_expr(ctx: Context, x: Any, info: SignalInfo, c: int) -> Any:
    """rms of channel ``c``: a constant for fixed-power signals, an expression otherwise."""
    if info.rms is not None:
        return float(info.rms[c])
    col = ctx.ops.column(x, c)
    n = ctx.ops.nrows(x)
    return ctx.ops.sqrt(ctx.ops.sum_rows(col * col) / n + 1e-300)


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
    """

    signals: Sequence[str] = ("u",)
    channels: dict[str, Sequence[int]] | None = None
    aggregate: str = "max"
    name: str = "objective"

    def __post_init__(self) -> None:
        if isinstance(self.signals, str):
            self.signals = (self.signals,)
        self.signals = tuple(self.signals)
        if not self.signals:
            raise ValueError("CrestFactor.signals must name at least one signal")
        if self.aggregate not in ("max", "sum"):
            raise ValueError(f"CrestFactor.aggregate must be 'max' or 'sum', got {self.aggregate!r}")

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"objective:cf"} | {f"cf:{s}" for s in self.signals})

    def _targets(self, ctx: Context) -> list[tuple[str, int]]:
        out = []
        for s in self.signals:
            x = ctx.signal(s)
            sel = _channel_sel(None if self.channels is None else self.channels.get(s), ctx.ops.ncols(x),
                               f"CrestFactor channels of {s!r}")
            out += [(s, c) for c in sel]
        return out

    def build(self, ctx: Context) -> None:
        targets = self._targets(ctx)
        nt = 1 if self.aggregate == "max" else len(targets)

        def init_t(_rng: np.random.Generator, c: Context) -> np.ndarray:
            cfs = []
            for s, ch in targets:
                x = np.asarray(c.signal(s))[:, ch]
                cfs.append(np.max(np.abs(x)) / max(np.sqrt(np.mean(x * x)), 1e-300))
            cfs = np.asarray(cfs)
            return np.array([cfs.max()]) if nt == 1 else cfs

        t = ctx.variable("t", nt, lb=1.0, init=init_t)
        for i, (s, c) in enumerate(targets):
            x = ctx.ops.column(ctx.signal(s), c)
            ti = t[0:1, :] if nt == 1 else t[i : i + 1, :]
            rms = _rms_expr(ctx, ctx.signal(s), ctx.signal_info[s], c)
            if isinstance(rms, float):
                xs = x * (1.0 / rms)
                ctx.add_le(f"cf_{s}{c + 1}_upper", xs - _ones_like(ctx, x) * ti, 0.0)
                ctx.add_le(f"cf_{s}{c + 1}_lower", -xs - _ones_like(ctx, x) * ti, 0.0)
            else:
                ctx.add_le(f"cf_{s}{c + 1}_upper", x - _ones_like(ctx, x) * (ti * rms), 0.0)
                ctx.add_le(f"cf_{s}{c + 1}_lower", -x - _ones_like(ctx, x) * (ti * rms), 0.0)
        obj = t[0, 0] if nt == 1 else _sum_col(ctx, t)
        ctx.minimize(obj)

    def describe(self) -> dict[str, Any]:
        return {"block": "CrestFactor", "signals": list(self.signals), "aggregate": self.aggregate}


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

    def __post_init__(self) -> None:
        if isinstance(self.signals, str):
            self.signals = (self.signals,)
        self.signals = tuple(self.signals)

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"objective:peak"})

    def build(self, ctx: Context) -> None:
        def init_t(_rng: np.random.Generator, c: Context) -> np.ndarray:
            return np.array([max(float(np.max(np.abs(np.asarray(c.signal(s))))) for s in self.signals)])

        t = ctx.variable("t", 1, lb=0.0, init=init_t)
        for s in self.signals:
            x = ctx.signal(s)
            T = ctx.const(np.ones((ctx.ops.nrows(x), ctx.ops.ncols(x))))
            ctx.add_le(f"peak_{s}_upper", x - T * t[0, 0], 0.0)
            ctx.add_le(f"peak_{s}_lower", -x - T * t[0, 0], 0.0)
        ctx.minimize(t[0, 0])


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

    def __post_init__(self) -> None:
        if isinstance(self.signals, str):
            self.signals = (self.signals,)
        self.signals = tuple(self.signals)
        if not (self.p >= 2 and int(self.p) == self.p and int(self.p) % 2 == 0):
            raise ValueError(f"LpCrestFactor.p must be an even integer >= 2, got {self.p}")

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"objective:lp"} | {f"cf:{s}" for s in self.signals})

    def build(self, ctx: Context) -> None:
        total = 0.0
        count = 0
        p = int(self.p)
        for s in self.signals:
            x = ctx.signal(s)
            info = ctx.signal_info[s]
            for c in range(ctx.ops.ncols(x)):
                rms = _rms_expr(ctx, x, info, c)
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
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.full(n, a[0])
    if a.shape != (n,):
        raise ValueError(f"{what} must be a scalar or one value per channel ({n}), got {a.size} values")
    return a


@dataclass
class AmplitudeLimit(Block):
    """Limit block: ``lower_c <= x_c(k) <= upper_c`` for every sample, (2.125), (2.128).

    Parameters
    ----------
    signal : str
        Signal name.
    max_abs : float or sequence, optional
        Symmetric limit ``|x_c(k)| <= max_abs_c`` (scalar or one per channel).
    lower, upper : float or sequence, optional
        Asymmetric limits (override ``max_abs`` on their side).
    """

    signal: str
    max_abs: float | Sequence[float] | None = None
    lower: float | Sequence[float] | None = None
    upper: float | Sequence[float] | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.max_abs is None and self.lower is None and self.upper is None:
            raise ValueError("AmplitudeLimit needs max_abs, lower or upper")
        if self.max_abs is not None and np.any(np.asarray(self.max_abs, dtype=float) < 0):
            raise ValueError(f"AmplitudeLimit.max_abs must be >= 0, got {self.max_abs}")
        if not self.name:
            self.name = f"limit_abs_{self.signal}"

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"limits"})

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
            raise ValueError(f"AmplitudeLimit on {self.signal!r}: lower {lo} exceeds upper {hi}")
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
    from the last sample back to the first included (2.124), (2.127)."""

    signal: str
    max_move: float | Sequence[float] = field(default=1.0)
    name: str = ""

    def __post_init__(self) -> None:
        if np.any(np.asarray(self.max_move, dtype=float) < 0):
            raise ValueError(f"MoveLimit.max_move must be >= 0, got {self.max_move}")
        if not self.name:
            self.name = f"limit_move_{self.signal}"

    @property
    def features(self) -> frozenset[str]:
        return frozenset({"limits"})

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
