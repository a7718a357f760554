"""Spectrum layouts: which harmonic lines each channel carries, with which role and coefficient.

A multisine of ``m`` channels over one period of ``Ns`` samples at sampling time ``T`` (minutes) is

.. math::

    u_c(k) = \\sum_{l} a_l \\, A_{lc} \\cos(\\omega_{i_l} k T + \\phi_l + \\theta_{lc}),
    \\qquad \\omega_i = 2\\pi i / (N_s T),

where every *line* ``l`` sits on harmonic ``i_l`` of the grid, carries a fixed cosine amplitude
``A_lc`` and a fixed phase offset ``theta_lc`` on each channel ``c`` it drives, and has one phase
``phi_l`` that is shared by all its channels.  ``a_l`` is a scale that is 1 for lines of fixed power
and a decision variable in ``bounds`` for free "snow" lines.

This single representation covers every layout of the thesis:

* standard zippered lines (2.16)-(2.18): one channel per line;
* correlated lines of the modified zippered spectrum (2.63), (2.72)-(2.77): all channels, amplitudes
  ``gamma |v_c| A`` and offsets ``arg(v_c) - arg(v_1)`` from a direction ``v``;
* phase-shifted multisines (2.92)-(2.93): all channels, offsets ``-omega_i D_c T`` so that channel
  ``c`` is the base channel delayed by ``D_c`` samples;
* snow lines: one channel, free amplitude.

The *amplitude* stored here is the cosine amplitude of the time signal.  In the thesis' notation
(2.8), a relative Fourier coefficient ``alpha_i`` with scale ``lambda`` gives the cosine amplitude
``lambda * sqrt(2 * alpha_i)``.

The Nyquist line is excluded.  For even ``Ns`` the harmonic ``i = Ns/2`` can only carry a cosine,
``A cos(phi) cos(pi k)``: its amplitude in the samples is ``A |cos(phi)|``, not the ``A`` the layout
states, and an optimiser that moves ``phi`` changes the line's power.  So a :class:`Layout` refuses a
line on ``Ns/2`` (an :class:`~crident.errors.InputError` naming the line and this rule), and every
constructor of :mod:`crident.signals.layouts` leaves it out, recording the dropped index and the
reason in ``meta["nyquist"]``.  Lines lie on ``1 <= i < Ns/2``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from crident.errors import InputError, require_choice, require_finite
from crident.signals.limits import NS_MAX, check_budget, check_Ns_limit, estimate_bytes, finite_array, require_int

ROLES = ("primary", "secondary", "lowfreq", "snow", "correlated")
"""Roles a line may have: primary band, secondary (high-frequency, ``hf``) band, low-frequency notch
band (``lf``, the ``delta`` lines), free snow line, correlated (shared) line."""


def frequency_grid(Ns: int, T: float) -> np.ndarray:
    """Frequency grid ``w_i = 2 pi i / (Ns T)`` for ``i = 0 .. Ns//2``.

    Parameters
    ----------
    Ns : int
        Number of samples in one period (>= 2).
    T : float
        Sampling time in minutes (> 0).

    Returns
    -------
    numpy.ndarray
        Shape ``(Ns // 2 + 1,)``, frequencies in rad/min.
    """
    Ns = _check_Ns(Ns)
    T = _check_T(T)
    return 2.0 * np.pi * np.arange(Ns // 2 + 1) / (Ns * T)


def _line_args(indices: Any, Ns: Any, coef: Any) -> tuple[np.ndarray, int, np.ndarray]:
    """Checked ``(indices, Ns, coef)`` of :func:`line_spectrum` (an :class:`~crident.errors.InputError` names
    the argument and the rule)."""
    Ns = require_int("Ns", Ns, 1, what="samples per period")
    try:
        raw = np.asarray(indices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"indices must be a 1-D array of integer harmonic numbers, got {indices!r}") from exc
    if raw.ndim != 1 or not np.all(np.isfinite(raw)) or np.any(np.mod(raw, 1) != 0):
        raise InputError(f"indices must be a 1-D array of integer harmonic numbers, got {indices!r}")
    idx = raw.astype(int)
    if np.any((idx < 1) | (2 * idx > Ns)):
        raise InputError(f"indices must lie on 1 <= i <= Ns/2 = {Ns / 2:g} (above zero frequency, at most "
                         f"Nyquist), got {idx[(idx < 1) | (2 * idx > Ns)][:5].tolist()}")
    c = np.asarray(coef, dtype=complex)
    if c.ndim != 2 or c.shape[0] != idx.size:
        raise InputError(f"coef must have shape (n_lines={idx.size}, channels), got {c.shape}")
    return idx, Ns, c


def line_spectrum(indices: Any, Ns: int, coef: Any) -> np.ndarray:
    """One-sided DFT (``numpy.fft.rfft`` conventions) of ``x_c(k) = Re sum_l coef_lc exp(j 2 pi i_l k / Ns)``.

    The single implementation of the line synthesis: :meth:`Layout.spectrum`, :func:`synthesize_lines` and
    the numpy realisation of :mod:`crident.formulations.algebra` all come here.

    Parameters
    ----------
    indices : array_like of int, shape (n,)
        Harmonic index of every line, ``1 <= i_l <= Ns/2`` (lines may share an index; a line on the
        Nyquist bin ``Ns/2`` contributes ``Re coef cos(pi k)``).
    Ns : int
        Samples per period.
    coef : array_like of complex, shape (n, m)
        Complex amplitude of every line on every channel (signal units): a cosine ``A cos(w_i k T + p)``
        has ``coef = A e^{jp}``.

    Returns
    -------
    numpy.ndarray of complex, shape (Ns//2 + 1, m)
        ``Ns coef / 2`` summed on bin ``i_l`` (``Ns Re coef`` on the Nyquist bin).
    """
    idx, Ns, c = _line_args(indices, Ns, coef)
    X = np.zeros((Ns // 2 + 1, c.shape[1]), dtype=complex)
    nyq = 2 * idx == Ns
    np.add.at(X, idx, Ns * np.where(nyq, 1.0, 0.5)[:, None] * c)
    if np.any(nyq):
        X[Ns // 2] = X[Ns // 2].real
    return X


def synthesize_lines(indices: Any, Ns: int, coef: Any) -> np.ndarray:
    """``x_c(k) = Re sum_l coef_lc exp(j 2 pi i_l k / Ns)`` for ``k = 0 .. Ns-1``, by one inverse FFT.

    Parameters
    ----------
    indices, Ns, coef
        As in :func:`line_spectrum`.

    Returns
    -------
    numpy.ndarray, shape (Ns, m)
        Equal (to rounding) to the direct sum of cosines, a Nyquist line included; ``O(Ns log Ns)`` time,
        no synthesis matrix.
    """
    return np.fft.irfft(line_spectrum(indices, Ns, coef), n=int(Ns), axis=0)


def line_basis(indices: Any, Ns: int) -> np.ndarray:
    """``E[k, l] = exp(j 2 pi i_l k / Ns)``, shape ``(Ns, n)``: the synthesis basis of the lines, so that
    :func:`synthesize_lines` is ``Re(E @ coef)`` (the matrix form the symbolic realisations use)."""
    k = np.arange(Ns)
    return np.exp(1j * 2.0 * np.pi * np.outer(k, np.asarray(indices, dtype=float)) / Ns)


def _check_Ns(Ns: Any) -> int:
    Ns = require_int("Ns", Ns, 2, what="samples per period")
    check_Ns_limit("Ns", Ns)
    return Ns


def _check_T(T: Any) -> float:
    T = require_finite("T (sampling time, minutes)", T, positive=True)
    if not math.isfinite(T * NS_MAX) or not math.isfinite(2.0 * math.pi / T):
        raise InputError(f"T (sampling time, minutes) must lie where Ns*T and 2 pi/T stay finite, got {T!r}")
    return T


@dataclass(frozen=True)
class Line:
    """One harmonic line of a layout.

    A line sits on one harmonic of the grid and has one phase, shared by every channel it drives; its
    per-channel part (``amplitude``, ``offset``) is fixed (see the module docstring).

    Parameters
    ----------
    index : int
        Harmonic number ``i``, ``1 <= i < Ns/2`` (the Nyquist line ``Ns/2`` is refused by
        :class:`Layout`, see the module docstring), frequency ``2 pi i / (Ns T)``.
    role : str
        One of :data:`ROLES`.
    channels : tuple of int
        Zero-based channels the line drives.
    amplitude : tuple of float
        Cosine amplitude on each channel in ``channels`` (same units as the signal).  For a snow line
        the amplitude on channel ``c`` is ``scale * amplitude[c]``.
    offset : tuple of float
        Fixed phase offset (rad) on each channel; the line's own phase is added to it.
    bounds : tuple of float or None
        ``(low, high)`` bounds of the free scale of a snow line; ``None`` for a line of fixed power.
    """

    index: int
    role: str
    channels: tuple[int, ...]
    amplitude: tuple[float, ...]
    offset: tuple[float, ...]
    bounds: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        require_int("Line.index", self.index, 1, what="harmonic number")
        require_choice("Line.role", self.role, ROLES)
        try:
            sizes = (len(self.channels), len(self.amplitude), len(self.offset))
        except TypeError as exc:
            raise InputError("Line.channels, Line.amplitude and Line.offset must be sequences") from exc
        if not (sizes[0] == sizes[1] == sizes[2]) or not self.channels:
            raise InputError(
                "Line.channels, Line.amplitude and Line.offset must be non-empty and of equal length, got "
                f"{sizes[0]}, {sizes[1]}, {sizes[2]}"
            )
        for c in self.channels:
            require_int(f"Line.channels (line {self.index})", c, 0)
        amp = finite_array(f"Line.amplitude (line {self.index})", self.amplitude)
        if np.any(amp < 0):
            raise InputError(f"Line.amplitude must be >= 0, got {self.amplitude}")
        finite_array(f"Line.offset (line {self.index}, rad)", self.offset)
        if self.bounds is not None:
            try:
                lo, hi = self.bounds
            except (TypeError, ValueError) as exc:
                raise InputError(f"Line.bounds must be a pair (low, high), got {self.bounds!r}") from exc
            lo = require_finite(f"Line.bounds low (line {self.index})", lo)
            hi = require_finite(f"Line.bounds high (line {self.index})", hi)
            if not (0.0 <= lo <= hi):
                raise InputError(f"Line.bounds must satisfy 0 <= low <= high, got {self.bounds}")

    @property
    def free(self) -> bool:
        """True for a snow line whose amplitude scale is a decision variable."""
        return self.bounds is not None

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-ready)."""
        d: dict[str, Any] = {
            "index": int(self.index),
            "role": self.role,
            "channels": [int(c) for c in self.channels],
            "amplitude": [float(a) for a in self.amplitude],
            "offset": [float(o) for o in self.offset],
        }
        if self.bounds is not None:
            d["bounds"] = [float(b) for b in self.bounds]
        return d


@dataclass(frozen=True)
class Layout:
    """A spectrum layout: the lines of an ``m``-channel multisine on the grid of ``Ns`` samples at ``T``.

    Parameters
    ----------
    Ns : int
        Samples per period.
    T : float
        Sampling time, minutes.
    channels : int
        Number of channels ``m``.
    lines : tuple of Line
        The lines; harmonic indices need not be unique (a zippered layout has one line per index, a
        shifted layout one line per index driving every channel).
    kind : str
        Name of the constructor that made it (``"zippered"``, ``"shifted"``, ...).
    meta : dict
        Design parameters (``ns``, ``delta``, ``gamma``, ``direction``, ...), JSON-ready.

    Notes
    -----
    **No Nyquist line.**  Every line lies on ``1 <= index < Ns/2``.  For even ``Ns`` the harmonic
    ``Ns/2`` can carry only ``A cos(phi) cos(pi k)``: the samples would hold ``A |cos(phi)|`` while the
    layout (and ``signal.json``) states ``A``, and an optimiser moving ``phi`` would change the line's
    power.  A layout holding such a line is refused with an :class:`~crident.errors.InputError` that
    names the line and this rule; the constructors of :mod:`crident.signals.layouts` drop it and record
    ``meta["nyquist"] = {"dropped": [Ns/2], "role": [...], "reason": ...}``.

    Every number is validated: ``Ns`` an integer in ``2 .. 2**31``
    (:data:`~crident.signals.limits.NS_MAX`), ``T`` finite and ``> 0``, amplitudes, offsets, bounds,
    phases, scales and factors finite (an :class:`~crident.errors.InputError` naming the parameter).
    """

    Ns: int
    T: float
    channels: int
    lines: tuple[Line, ...]
    kind: str = "custom"
    meta: dict[str, Any] = field(default_factory=dict)

    def __digest_data__(self) -> tuple[Any, ...]:
        """The layout's content for :func:`crident.formulations.digest.content_digest`: the scalars, ``meta``
        and every line's fields as one ``repr`` text (exact for floats), so that a compiled problem is keyed on
        the lines without walking each :class:`Line` object."""
        lines = repr([(ln.index, ln.role, tuple(ln.channels), tuple(ln.amplitude), tuple(ln.offset), ln.bounds)
                      for ln in self.lines])
        return (self.Ns, self.T, self.channels, self.kind, self.meta, lines)

    def __post_init__(self) -> None:
        _check_Ns(self.Ns)
        _check_T(self.T)
        require_int("channels (m)", self.channels, 1)
        nyq = self.Ns // 2
        for ln in self.lines:
            if not isinstance(ln, Line):
                raise InputError(f"Layout.lines must hold Line objects, got {ln!r}")
            if ln.index * 2 == self.Ns:
                raise InputError(
                    f"line {ln.index} ({ln.role}) is the Nyquist line Ns/2 = {nyq}: it can carry only a cosine "
                    f"A cos(phi) cos(pi k), whose amplitude A|cos(phi)| depends on the phase, so layouts "
                    f"exclude it (lines must satisfy 1 <= index < Ns/2)"
                )
            if not (1 <= ln.index <= nyq):
                raise InputError(
                    f"line index {ln.index} is outside 1..Ns/2: a line must lie on the grid "
                    f"above zero frequency and below Nyquist (pi/T), 1 <= index < Ns/2 = {self.Ns / 2:g}"
                )
            for c in ln.channels:
                if not (0 <= c < self.channels):
                    raise InputError(f"line {ln.index} names channel {c}, outside 0..{self.channels - 1}")

    # ------------------------------------------------------------------ views
    @property
    def n_lines(self) -> int:
        """Number of lines (= number of phase variables)."""
        return len(self.lines)

    @property
    def indices(self) -> np.ndarray:
        """Harmonic index of every line, shape ``(n_lines,)``."""
        return np.array([ln.index for ln in self.lines], dtype=int)

    @property
    def frequencies(self) -> np.ndarray:
        """Frequency of every line in rad/min, shape ``(n_lines,)``."""
        return 2.0 * np.pi * self.indices / (self.Ns * self.T)

    @property
    def free_mask(self) -> np.ndarray:
        """Boolean mask of the snow lines (free amplitude), shape ``(n_lines,)``."""
        return np.array([ln.free for ln in self.lines], dtype=bool)

    def amplitude_matrix(self) -> np.ndarray:
        """Cosine amplitudes ``A[l, c]`` (0 where line ``l`` does not drive channel ``c``)."""
        A = np.zeros((self.n_lines, self.channels))
        for l, ln in enumerate(self.lines):
            for c, a in zip(ln.channels, ln.amplitude, strict=True):
                A[l, c] += a
        return A

    def offset_matrix(self) -> np.ndarray:
        """Phase offsets ``theta[l, c]`` in rad (0 where the line does not drive the channel)."""
        th = np.zeros((self.n_lines, self.channels))
        for l, ln in enumerate(self.lines):
            for c, o in zip(ln.channels, ln.offset, strict=True):
                th[l, c] = o
        return th

    def coefficient_matrix(self, scales: np.ndarray | None = None) -> np.ndarray:
        """Complex per-line, per-channel coefficients ``a_l A_lc exp(j theta_lc)``, shape ``(n_lines, m)``."""
        s = self._scales(scales)
        return s[:, None] * self.amplitude_matrix() * np.exp(1j * self.offset_matrix())

    def lines_of(self, channel: int) -> list[Line]:
        """The lines that drive ``channel`` (zero-based)."""
        return [ln for ln in self.lines if channel in ln.channels]

    def excited_indices(self, channel: int) -> np.ndarray:
        """Sorted harmonic indices with nonzero amplitude on ``channel``."""
        idx = [
            ln.index
            for ln in self.lines
            for c, a in zip(ln.channels, ln.amplitude, strict=True)
            if c == channel and (a > 0 or ln.free)
        ]
        return np.array(sorted(set(idx)), dtype=int)

    def initial_scales(self) -> np.ndarray:
        """Scale of every line: 1 for fixed lines, the upper bound for snow lines."""
        return np.array([ln.bounds[1] if ln.bounds is not None else 1.0 for ln in self.lines])

    def _scales(self, scales: np.ndarray | None) -> np.ndarray:
        if scales is None:
            return self.initial_scales()
        s = finite_array("scales", scales).reshape(-1)
        if s.shape != (self.n_lines,):
            raise InputError(f"scales must have shape ({self.n_lines},) (one per line), got {s.shape}")
        return s

    def _phases(self, phases: np.ndarray | None) -> np.ndarray:
        if phases is None:
            return np.zeros(self.n_lines)
        p = finite_array("phases (rad)", phases).reshape(-1)
        if p.shape != (self.n_lines,):
            raise InputError(f"phases must have shape ({self.n_lines},) (one per line), got {p.shape}")
        return p

    # -------------------------------------------------------------- synthesis
    def spectrum(self, phases: np.ndarray | None = None, scales: np.ndarray | None = None) -> np.ndarray:
        """One-sided DFT of one period, shape ``(Ns//2 + 1, m)``, with ``numpy.fft.rfft`` conventions.

        A cosine ``A cos(w_i k T + p)`` has ``rfft`` coefficient ``Ns A e^{jp} / 2`` on bin ``i``
        (``Ns A cos p`` on the Nyquist bin).
        """
        return line_spectrum(self.indices, self.Ns, self._line_coef(phases, scales))

    def synthesize(self, phases: np.ndarray | None = None, scales: np.ndarray | None = None) -> np.ndarray:
        """One period of the time signals, exact, shape ``(Ns, m)``.

        The samples, the half spectrum and the FFT work space (about ``40 Ns m`` bytes, see
        :func:`crident.signals.limits.estimate_bytes`) are checked against the memory budget before
        anything is allocated.

        Parameters
        ----------
        phases : array_like, shape (n_lines,), optional
            Phase of every line in rad (default zeros), finite.
        scales : array_like, shape (n_lines,), optional
            Amplitude scale of every line (default: 1, and the upper bound for snow lines), finite.
        """
        check_budget(f"synthesizing a layout of Ns = {self.Ns} samples x {self.channels} channels",
                     estimate_bytes(self.Ns, self.channels, work_rows=4 * self.channels))
        return synthesize_lines(self.indices, self.Ns, self._line_coef(phases, scales))

    def _line_coef(self, phases: np.ndarray | None, scales: np.ndarray | None) -> np.ndarray:
        """``a_l A_lc exp(j (theta_lc + phi_l))``, shape ``(n_lines, m)``: the coefficients of
        :func:`line_spectrum`."""
        p = self._phases(phases)
        return self.coefficient_matrix(scales) * np.exp(1j * p)[:, None]

    def time(self) -> np.ndarray:
        """Sample times ``k T`` in minutes, ``k = 0 .. Ns-1``."""
        return np.arange(self.Ns) * self.T

    # ------------------------------------------------------------- transforms
    def scaled(self, factor: float | Sequence[float]) -> Layout:
        """A copy with every amplitude multiplied by ``factor`` (scalar, or one factor per channel)."""
        f = finite_array("factor", factor)
        try:
            f = np.broadcast_to(f, (self.channels,))
        except ValueError as exc:
            raise InputError(f"factor must be a scalar or one factor per channel ({self.channels}), "
                             f"got shape {f.shape}") from exc
        if np.any(f < 0):
            raise InputError(f"factor must be >= 0, got {factor}")
        lines = tuple(
            replace(ln, amplitude=tuple(float(a * f[c]) for c, a in zip(ln.channels, ln.amplitude, strict=True)))
            for ln in self.lines
        )
        return replace(self, lines=lines)

    def without(self, indices: Iterable[int]) -> Layout:
        """A copy without the lines on the given harmonic indices."""
        drop = set(int(i) for i in indices)
        return replace(self, lines=tuple(ln for ln in self.lines if ln.index not in drop))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form: grid, design parameters and every line (JSON-ready)."""
        return {
            "kind": self.kind,
            "Ns": int(self.Ns),
            "T": float(self.T),
            "channels": int(self.channels),
            "meta": to_jsonable(self.meta),
            "lines": [ln.to_dict() for ln in self.lines],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Layout:
        """Inverse of :meth:`to_dict`."""
        lines = tuple(
            Line(
                index=int(x["index"]),
                role=str(x["role"]),
                channels=tuple(int(c) for c in x["channels"]),
                amplitude=tuple(float(a) for a in x["amplitude"]),
                offset=tuple(float(o) for o in x["offset"]),
                bounds=None if x.get("bounds") is None else (float(x["bounds"][0]), float(x["bounds"][1])),
            )
            for x in d["lines"]
        )
        return cls(
            Ns=int(d["Ns"]),
            T=float(d["T"]),
            channels=int(d["channels"]),
            lines=lines,
            kind=str(d.get("kind", "custom")),
            meta=dict(d.get("meta", {})),
        )


def to_jsonable(x: Any) -> Any:
    """Plain JSON data from nested dicts, sequences, numpy arrays and scalars (NaN and inf -> None)."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x
