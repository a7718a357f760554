"""Constructors of the spectrum layouts of the thesis (Chapter 2, Sections 3, 5, 6 and 7).

Every constructor returns a :class:`crident.signals.layout.Layout` whose ``meta`` holds its design
parameters.  All of them share these conventions:

* ``amplitude`` is the cosine amplitude ``A`` of a primary (user-defined) line, default 1.0.  In the
  thesis' notation (2.8) this is ``lambda * sqrt(2 alpha)`` with ``alpha = 1``.
* ``hf`` and ``lf`` are the relative coefficients of the secondary (high-frequency) and low-frequency
  lines.  The thesis calls them "Fourier coefficient magnitudes" and its Table 2 says "secondary lines
  at 10% of the primary Fourier coefficient".  We read that, by default, as an **amplitude ratio**:
  a secondary line has cosine amplitude ``hf * A`` (``coefficient="amplitude"``).  With
  ``coefficient="power"`` the coefficient scales the relative power ``alpha`` of (2.12)-(2.14)
  instead, so the amplitude is ``sqrt(hf) * A`` (because the amplitude is ``lambda sqrt(2 alpha)``).
  A coefficient of 0 omits the lines.
* ``suppress=(h1, h2, ...)`` drops every line whose harmonic index is a multiple of any ``h``
  (harmonic suppression, Section 7).  Suppression is applied after the pattern is laid out, so the
  bands keep their positions and only lose lines.
* Channels are zero-based in the code; the thesis' channel ``j`` (1-based) is channel ``j - 1``.
* The Nyquist line ``Ns/2`` (even ``Ns``) is never laid out: a pattern line that falls on it is dropped
  (it can carry only ``A cos(phi) cos(pi k)``, see :mod:`crident.signals.layout`), and
  ``meta["nyquist"]`` records ``{"dropped": [index], "role": ..., "reason": ...}`` (``None`` when no
  line fell on it).

Layouts
-------
``flat``               SISO (2.12).
``notch``              SISO (2.13)-(2.14).
``zippered``           standard zippered, ``m >= 1`` channels (2.15)-(2.18).
``modified-zippered``  modified zippered (2.60)-(2.63) with directional (2.72)-(2.74) and power
                       (2.76)-(2.77) adjustment of the correlated harmonics.
``shifted``            phase-shifted multisine (2.92)-(2.93).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from crident.errors import InputError, require_choice, require_finite
from crident.signals.layout import Layout, Line, _check_Ns, _check_T
from crident.signals.limits import require_int

COEFFICIENT_MODES = ("amplitude", "power")
"""How ``hf`` / ``lf`` are read: as an amplitude ratio (default) or as a ratio of the relative power
``alpha`` (amplitude ratio ``sqrt(coefficient)``)."""

SECONDARY_PATTERNS = ("modified", "zippered")
"""Secondary-band patterns of :func:`modified_zippered`."""


# ----------------------------------------------------------------------------------- validation
def _int_param(name: str, value: Any, minimum: int) -> int:
    return require_int(name, value, minimum)


def _nonneg(name: str, value: Any) -> float:
    v = require_finite(name, value)
    if v < 0.0:
        raise InputError(f"{name} must be a finite coefficient >= 0 (negative coefficients are not allowed), "
                         f"got {value!r}")
    return v


def _positive(name: str, value: Any) -> float:
    v = require_finite(name, value)
    if v <= 0.0:
        raise InputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _coef_mode(coefficient: str) -> str:
    return require_choice("coefficient", coefficient, COEFFICIENT_MODES)


def _ratio(coef: float, mode: str) -> float:
    """Amplitude ratio of a relative coefficient under the chosen reading."""
    return coef if mode == "amplitude" else math.sqrt(coef)


def _check_suppress(suppress: Sequence[int] | None) -> tuple[int, ...]:
    if suppress is None:
        return ()
    if isinstance(suppress, (int, np.integer, float)):
        suppress = (suppress,)
    if isinstance(suppress, (str, bytes)) or not isinstance(suppress, Sequence | np.ndarray):
        raise InputError(f"suppress must be a sequence of integers >= 2, got {suppress!r}")
    out = []
    for h in suppress:
        ok = not isinstance(h, bool | np.bool_) and isinstance(h, int | np.integer | float) \
            and math.isfinite(h) and int(h) == h and int(h) >= 2
        if not ok:
            raise InputError(f"suppress must hold integers >= 2 (harmonic multiples to drop), got {h!r}")
        out.append(int(h))
    return tuple(sorted(set(out)))


def _check_snow(snow: Sequence[float] | None) -> tuple[float, float] | None:
    if snow is None:
        return None
    if isinstance(snow, (str, bytes)) or not isinstance(snow, Sequence | np.ndarray) or len(snow) != 2:
        raise InputError(f"snow must be a pair (low, high) of amplitude-scale bounds, got {snow!r}")
    lo, hi = require_finite("snow low bound", snow[0]), require_finite("snow high bound", snow[1])
    if not (0.0 <= lo <= hi):
        raise InputError(f"snow bounds must satisfy 0 <= low <= high < inf, got {snow!r}")
    return (lo, hi)


def _check_top(top: int, Ns: int, rule: str) -> None:
    """Refuse a pattern whose highest harmonic ``top`` lies above Nyquist ``Ns/2``."""
    if 2 * top > Ns:
        raise InputError(
            f"Ns = {Ns} is too short for the requested lines: the rule {rule} <= Ns/2 gives "
            f"{top} > {Ns / 2:g} (the highest line would lie above the Nyquist frequency pi/T); "
            f"increase Ns to at least {2 * top} or request fewer lines"
        )


def _apply_suppress(lines: list[Line], suppress: tuple[int, ...]) -> tuple[Line, ...]:
    return tuple(ln for ln in lines if not any(ln.index % h == 0 for h in suppress))


def _finish(Ns: int, T: float, m: int, lines: list[Line], kind: str, meta: dict[str, Any],
            suppress: tuple[int, ...]) -> Layout:
    nyq = [ln for ln in lines if 2 * ln.index == Ns]
    lines = [ln for ln in lines if 2 * ln.index != Ns]
    kept = _apply_suppress(lines, suppress)
    if not kept:
        raise InputError(f"the {kind} layout has no line left (suppress={suppress} removed all of them"
                         + (", and the Nyquist line is excluded)" if nyq else ")"))
    meta = dict(meta)
    meta["suppress"] = list(suppress)
    meta["suppressed_indices"] = sorted({ln.index for ln in lines} - {ln.index for ln in kept})
    meta["nyquist"] = None if not nyq else {
        "dropped": sorted({ln.index for ln in nyq}),
        "role": sorted({ln.role for ln in nyq}),
        "reason": "the Nyquist line Ns/2 carries only A cos(phi) cos(pi k): its amplitude A|cos(phi)| "
                  "depends on the phase, so layouts exclude it",
    }
    return Layout(Ns=Ns, T=T, channels=m, lines=kept, kind=kind, meta=meta)


def _one(index: int, role: str, channel: int, amp: float, bounds: tuple[float, float] | None = None) -> Line:
    return Line(index=int(index), role=role, channels=(int(channel),), amplitude=(float(amp),),
                offset=(0.0,), bounds=bounds)


# ------------------------------------------------------------------------------------ SISO
def _multichannel_params(channels: Any, Ns: Any, T: Any, ns: Any, delta: Any, na: Any, hf: Any, lf: Any,
                         amplitude: Any, coefficient: Any, suppress: Any) -> tuple[Any, ...]:
    """The validated parameters shared by the constructors (``channels = 1`` for the single-channel ones; each
    error names its parameter)."""
    m = _int_param("channels", channels, 1)
    Ns_, T_ = _check_Ns(Ns), _check_T(T)
    ns_ = _int_param("ns", ns, 1)
    delta_ = _int_param("delta", delta, 0)
    na_ = _int_param("na", na, 0)
    hf_, lf_ = _nonneg("hf", hf), _nonneg("lf", lf)
    A = _positive("amplitude", amplitude)
    mode = _coef_mode(coefficient)
    sup = _check_suppress(suppress)
    return m, Ns_, T_, ns_, delta_, na_, hf_, lf_, A, mode, sup


def flat(Ns: int, T: float, ns: int, hf: float = 0.0, *, suppress: Sequence[int] | None = None,
         amplitude: float = 1.0, coefficient: str = "amplitude") -> Layout:
    """Single-channel flat (low-pass) spectrum, Eq. (2.12).

    Lines ``1 .. ns`` are primary with cosine amplitude ``amplitude``; lines ``ns+1 .. Ns//2`` are
    secondary with relative coefficient ``hf`` (omitted when ``hf == 0``).  (2.12) runs the secondary
    band up to and including ``Ns/2``; for even ``Ns`` the Nyquist line is dropped (``meta["nyquist"]``).

    Parameters
    ----------
    Ns, T : int, float
        Samples per period; sampling time in minutes.
    ns : int
        Number of primary lines (>= 1), with ``ns <= Ns/2``.
    hf : float, optional
        Relative coefficient of the secondary lines (>= 0), read per ``coefficient``.
    suppress : sequence of int, optional
        Drop lines whose index is a multiple of any of these (Section 7).
    amplitude : float, optional
        Cosine amplitude of a primary line (> 0).
    coefficient : {"amplitude", "power"}, optional
        ``hf`` as an amplitude ratio (default) or as a ratio of relative power ``alpha``.

    Returns
    -------
    Layout
        ``kind="flat"``, one channel.
    """
    _, Ns, T, ns, _, _, hf, _, A, mode, sup = _multichannel_params(1, Ns, T, ns, 0, 0, hf, 0.0, amplitude,
                                                                   coefficient, suppress)
    _check_top(ns, Ns, "ns")
    lines = [_one(i, "primary", 0, A) for i in range(1, ns + 1)]
    if hf > 0:
        lines += [_one(i, "secondary", 0, A * _ratio(hf, mode)) for i in range(ns + 1, Ns // 2 + 1)]
    meta = {"ns": ns, "hf": hf, "amplitude": A, "coefficient": mode, "equation": "(2.12)"}
    return _finish(Ns, T, 1, lines, "flat", meta, sup)


def notch(Ns: int, T: float, ns: int, delta: int, lf: float, hf: float = 0.0, *,
          suppress: Sequence[int] | None = None, amplitude: float = 1.0,
          coefficient: str = "amplitude") -> Layout:
    """Single-channel notch spectrum, Eqs. (2.13)-(2.14).

    Lines ``1 .. delta`` are low-frequency lines with coefficient ``lf``, lines ``delta+1 .. ns`` are
    primary (amplitude ``amplitude``), lines ``ns+1 .. Ns//2`` secondary with coefficient ``hf``.  As in
    (2.13), ``ns`` counts the notch: there are ``ns - delta`` primary lines.  A zero coefficient omits
    its band.

    Parameters
    ----------
    Ns, T : int, float
        Samples per period; sampling time in minutes.
    ns : int
        Index of the last primary line (``delta < ns <= Ns/2``).
    delta : int
        Number of low-frequency lines (>= 0).
    lf, hf : float
        Relative coefficients (>= 0) of the low-frequency and secondary lines, read per ``coefficient``.
    suppress, amplitude, coefficient
        As in :func:`flat`.

    Returns
    -------
    Layout
        ``kind="notch"``, one channel.
    """
    _, Ns, T, ns, delta, _, hf, lf, A, mode, sup = _multichannel_params(1, Ns, T, ns, delta, 0, hf, lf, amplitude,
                                                                       coefficient, suppress)
    if delta >= ns:
        raise InputError(f"delta must be < ns (the primary lines are delta+1 .. ns per (2.13)), "
                         f"got delta={delta}, ns={ns}")
    _check_top(ns, Ns, "ns")
    lines: list[Line] = []
    if lf > 0:
        lines += [_one(i, "lowfreq", 0, A * _ratio(lf, mode)) for i in range(1, delta + 1)]
    lines += [_one(i, "primary", 0, A) for i in range(delta + 1, ns + 1)]
    if hf > 0:
        lines += [_one(i, "secondary", 0, A * _ratio(hf, mode)) for i in range(ns + 1, Ns // 2 + 1)]
    meta = {"ns": ns, "delta": delta, "lf": lf, "hf": hf, "amplitude": A, "coefficient": mode,
            "equation": "(2.13)-(2.14)"}
    return _finish(Ns, T, 1, lines, "notch", meta, sup)


# ------------------------------------------------------------------------------- zippered
def zippered(channels: int, Ns: int, T: float, ns: int, delta: int = 0, na: int = 0, hf: float = 0.1,
             lf: float = 0.1, snow: Sequence[float] | None = None, *, suppress: Sequence[int] | None = None,
             amplitude: float = 1.0, coefficient: str = "amplitude") -> Layout:
    """Standard zippered spectrum for ``m = channels`` inputs, Eqs. (2.15)-(2.18).

    With the thesis' 1-based channel ``j`` (code channel ``j - 1``) and ``k = 0, 1, ...``:

    * low-frequency lines ``j + m k`` (``k < delta``), coefficient ``lf`` (2.17);
    * primary lines ``m delta + j + m k`` (``k < ns``), amplitude ``amplitude`` (2.16);
    * secondary lines ``m (delta + ns) + j + m k`` (``k < na``), coefficient ``hf`` (2.18).

    Every line drives exactly one channel, so the channels are orthogonal on the grid.  The lines
    must satisfy ``m (delta + ns + na) <= Ns/2``.

    Parameters
    ----------
    channels : int
        Number of inputs ``m`` (>= 1).
    Ns, T : int, float
        Samples per period; sampling time in minutes.
    ns : int
        Primary lines per channel (>= 1).
    delta : int, optional
        Low-frequency lines per channel (>= 0).
    na : int, optional
        Secondary lines per channel (>= 0).
    hf, lf : float, optional
        Relative coefficients (>= 0) of the secondary and low-frequency lines (default 0.1, the 10% of
        Table 2); a zero coefficient omits the band (unless ``snow`` is given).
    snow : (float, float), optional
        Bounds ``(low, high)`` of a free amplitude scale: when given, the low-frequency and secondary
        lines become free "snow" lines (role ``"snow"``) with base amplitude ``amplitude`` and
        scale in ``[low, high]`` (their cosine amplitude is ``scale * amplitude``); ``hf`` and ``lf``
        are then not used.
    suppress, amplitude, coefficient
        As in :func:`flat`.

    Returns
    -------
    Layout
        ``kind="zippered"``.
    """
    m, Ns, T, ns, delta, na, hf, lf, A, mode, sup = _multichannel_params(
        channels, Ns, T, ns, delta, na, hf, lf, amplitude, coefficient, suppress)
    bounds = _check_snow(snow)
    _check_top(m * (delta + ns + na), Ns, "m*(delta+ns+na)")
    lines: list[Line] = []
    for c in range(m):
        j = c + 1
        for k in range(delta):
            i = j + m * k
            if bounds is not None:
                lines.append(_one(i, "snow", c, A, bounds))
            elif lf > 0:
                lines.append(_one(i, "lowfreq", c, A * _ratio(lf, mode)))
        for k in range(ns):
            lines.append(_one(m * delta + j + m * k, "primary", c, A))
        for k in range(na):
            i = m * (delta + ns) + j + m * k
            if bounds is not None:
                lines.append(_one(i, "snow", c, A, bounds))
            elif hf > 0:
                lines.append(_one(i, "secondary", c, A * _ratio(hf, mode)))
    lines.sort(key=lambda ln: ln.index)
    meta = {"ns": ns, "delta": delta, "na": na, "hf": hf, "lf": lf,
            "snow": None if bounds is None else list(bounds), "amplitude": A, "coefficient": mode,
            "equation": "(2.15)-(2.18)"}
    return _finish(Ns, T, m, lines, "zippered", meta, sup)


def _unit_direction(direction: Sequence[complex] | None, m: int) -> np.ndarray:
    if direction is None:
        v = np.ones(m, dtype=complex)
    else:
        try:
            v = np.asarray(direction, dtype=complex).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InputError(f"direction must be a vector of m = {m} numbers, got {direction!r}") from exc
        if v.shape != (m,):
            raise InputError(f"direction must have one entry per channel (size {m}), got size {v.size}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"direction must be finite, got {direction!r}")
    with np.errstate(over="ignore", invalid="ignore"):
        nrm = float(np.linalg.norm(v))
    if nrm == 0.0:
        raise InputError("direction must not be the zero vector")
    if not math.isfinite(nrm):
        raise InputError(f"direction must have a finite norm, got {direction!r}")
    return v / nrm


def modified_zippered(channels: int, Ns: int, T: float, ns: int, delta: int = 0, na: int = 0,
                      gamma: float = 1.0, direction: Sequence[complex] | None = None, hf: float = 0.1,
                      lf: float = 0.1, secondary: str = "modified", *, suppress: Sequence[int] | None = None,
                      amplitude: float = 1.0, coefficient: str = "amplitude") -> Layout:
    """Modified zippered spectrum, Eqs. (2.60)-(2.63), with directional (2.72)-(2.74) and power
    (2.76)-(2.77) adjustment of the correlated harmonics.

    The grid is cut into groups of ``m + 1`` lines.  With the thesis' 1-based channel ``j``:

    * uncorrelated line of channel ``j``: ``(m+1) delta + j + (m+1) k``;
    * correlated line shared by all channels: ``(m+1)(delta + k + 1)``;

    for ``k = 0 .. ns' - 1`` (2.63).  ``ns`` is the **standard** zippered ``ns`` and (2.60),
    ``m ns = (m+1) ns'``, gives ``ns' = floor(m ns / (m+1))`` (rounded down, so the modified primary
    band ``(m+1)(delta+ns')`` never extends beyond the standard one ``m(delta+ns)`` when ``delta = 0``;
    for Model0, ``m = 2``, ``ns = 26``: ``ns' = 17``, lines up to 51 instead of 52).

    Directional and power adjustment.  The direction ``v`` (default ``[1]*m``) is normalised to unit
    norm.  A correlated line carries on channel ``c`` the cosine amplitude
    ``gamma * sqrt(m) * |v_c| * A_u`` and the offset ``arg(v_c) - arg(v_r)`` (``r`` the first channel
    with ``v_r != 0``; for a real direction the offsets are 0 or pi by sign), where ``A_u`` is the
    amplitude of an uncorrelated line of the same band.  The factor ``sqrt(m)`` makes ``gamma`` exactly
    the thesis' ratio of correlated to uncorrelated Fourier coefficients when the direction is written
    ``[1 1]`` (Section 8.4: "ratio of correlated to uncorrelated harmonic Fourier coefficients
    gamma = 64.5"), and it reproduces both intervals of the thesis: rule (2.76) with the Model0 gain
    gives 62.21 <= gamma <= 77.78 for ``[1 1]`` (2.79) and 56.68 <= gamma <= 88.60 for the exact
    low-gain direction (2.78) only with this factor (tested in ``tests/test_layouts.py``).

    Low-frequency band (``delta > 0``): ``delta`` groups below the primary band, same pattern,
    coefficient ``lf`` (correlated lines ``gamma``-adjusted); omitted when ``lf == 0``.

    Secondary band (``na > 0``), coefficient ``hf``:

    * ``secondary="modified"`` (default): the ``(m+1)``-groups continue above the primary band,
      correlated lines included at the gamma-adjusted ``hf``; the number of groups is
      ``na' = floor(m (ns+na) / (m+1)) - ns'`` so that, like the primary band, the whole band keeps the
      size ``m (ns + na)`` of the standard design (Model0: ``na' = 17``, lines up to 102 <= 104).  This is
      the reading of Section 8.4 ("all harmonics in the secondary band possess Fourier coefficient
      values that are 10% of those of the primary": the secondary band mirrors the primary one).
    * ``secondary="zippered"``: only uncorrelated lines, standard zippered pattern
      ``(m+1)(delta+ns') + j + m k``, ``k < na``.

    Parameters
    ----------
    channels, Ns, T
        As in :func:`zippered` (inputs ``m >= 1``, samples per period, sampling time in minutes).
    ns : int
        Standard zippered number of primary lines per channel (``floor(m ns/(m+1)) >= 1``).
    delta : int, optional
        Number of low-frequency groups (>= 0).
    na : int, optional
        Standard zippered number of secondary lines per channel (>= 0).
    gamma : float, optional
        Correlated-to-uncorrelated coefficient ratio (>= 0) of (2.76)-(2.79).
    direction : sequence of float or complex, optional
        Input direction of size ``m`` (default ``[1]*m``), normalised to unit norm.
    secondary : {"modified", "zippered"}, optional
        Pattern of the secondary band.
    hf, lf, suppress, amplitude, coefficient
        As in :func:`zippered` (``hf``, ``lf``: default 0.1) and :func:`flat`.

    Returns
    -------
    Layout
        ``kind="modified-zippered"``; ``meta`` holds ``ns_prime``, ``na_prime``, the unit direction
        (``direction_re``, ``direction_im``) and the bands.
    """
    m, Ns, T, ns, delta, na, hf, lf, A, mode, sup = _multichannel_params(
        channels, Ns, T, ns, delta, na, hf, lf, amplitude, coefficient, suppress)
    gamma = _nonneg("gamma", gamma)
    require_choice("secondary", secondary, SECONDARY_PATTERNS)
    v = _unit_direction(direction, m)
    g = m + 1
    ns_p = (m * ns) // g
    if ns_p < 1:
        raise InputError(f"ns = {ns} is too small for a modified zippered layout of {m} channels: "
                         f"ns' = floor(m*ns/(m+1)) = {ns_p} must be >= 1 (2.60)")
    na_p = (m * (ns + na)) // g - ns_p if na > 0 else 0
    if secondary == "modified":
        top = g * (delta + ns_p + na_p)
        rule = "(m+1)*(delta+ns'+na')"
    else:
        top = g * (delta + ns_p) + m * na
        rule = "(m+1)*(delta+ns') + m*na"
    _check_top(top, Ns, rule)

    nz = np.flatnonzero(np.abs(v) > 0)
    ref = float(np.angle(v[nz[0]]))
    corr_amp = gamma * math.sqrt(m) * np.abs(v)
    corr_off = tuple(float(np.angle(vc)) - ref if abs(vc) > 0 else 0.0 for vc in v)
    chans = tuple(range(m))

    lines: list[Line] = []
    bands: dict[str, list[int]] = {"lowfreq": [], "primary": [], "secondary": []}

    def group_lines(first_group: int, n_groups: int, role: str, A_u: float, band: str) -> None:
        for k in range(first_group, first_group + n_groups):
            for c in range(m):
                i = g * k + c + 1
                lines.append(_one(i, role, c, A_u))
                bands[band].append(i)
            i = g * (k + 1)
            lines.append(Line(index=i, role="correlated", channels=chans,
                              amplitude=tuple(float(a * A_u) for a in corr_amp), offset=corr_off))
            bands[band].append(i)

    if delta > 0 and lf > 0:
        group_lines(0, delta, "lowfreq", A * _ratio(lf, mode), "lowfreq")
    group_lines(delta, ns_p, "primary", A, "primary")
    if na > 0 and hf > 0:
        A_s = A * _ratio(hf, mode)
        if secondary == "modified":
            group_lines(delta + ns_p, na_p, "secondary", A_s, "secondary")
        else:
            base = g * (delta + ns_p)
            for c in range(m):
                for k in range(na):
                    i = base + c + 1 + m * k
                    lines.append(_one(i, "secondary", c, A_s))
                    bands["secondary"].append(i)
    lines.sort(key=lambda ln: ln.index)
    meta = {"ns": ns, "ns_prime": ns_p, "na": na, "na_prime": na_p if secondary == "modified" else na,
            "delta": delta, "gamma": gamma, "direction_re": v.real.tolist(), "direction_im": v.imag.tolist(),
            "hf": hf, "lf": lf, "secondary": secondary, "amplitude": A, "coefficient": mode,
            "bands": {k: sorted(i for i in b if 2 * i != Ns) for k, b in bands.items()},  # Nyquist: dropped
            "equation": "(2.60)-(2.63), (2.72)-(2.77)"}
    return _finish(Ns, T, m, lines, "modified-zippered", meta, sup)


# -------------------------------------------------------------------------------- shifted
def shifted(channels: int, Ns: int, T: float, ns: int, delta: int = 0, D: int | None = None, na: int = 0,
            hf: float = 0.1, lf: float = 0.1, *, suppress: Sequence[int] | None = None,
            amplitude: float = 1.0, coefficient: str = "amplitude") -> Layout:
    """Phase-shifted multisine, Eqs. (2.92)-(2.93).

    The base channel has the single-channel pattern of :func:`zippered` with ``m = 1``: low-frequency
    lines ``1 .. delta`` (``lf``), primary lines ``delta+1 .. delta+ns``, secondary lines
    ``delta+ns+1 .. delta+ns+na`` (``hf``).  Every line drives every channel with the same amplitude and
    the offset ``-omega_i D_c T`` with ``D_c = c D`` (``c`` zero-based), so channel ``c`` is the base
    channel **delayed** by ``c D`` samples: ``u_c(k) = u_0(k - c D)``.  (The thesis writes ``k + D_j``
    in (2.92); with ``D_j = (j-1) Ns/m`` that is the same set of signals up to the channel order; we
    keep the delay that the PRBS shift of Section 6.1 uses.)

    Parameters
    ----------
    channels, Ns, T
        As in :func:`zippered` (inputs ``m >= 1``, samples per period, sampling time in minutes).
    ns : int
        Number of primary lines (>= 1).
    delta, na : int, optional
        Low-frequency and secondary lines (>= 0); ``delta + ns + na <= Ns/2``.
    D : int, optional
        Shift in samples (>= 0); default ``Ns / m`` (2.93), which must then be an integer.
    hf, lf, suppress, amplitude, coefficient
        As in :func:`zippered` (``hf``, ``lf``: default 0.1) and :func:`flat`.

    Returns
    -------
    Layout
        ``kind="shifted"``; ``meta["D"]`` is the shift in samples.
    """
    m, Ns, T, ns, delta, na, hf, lf, A, mode, sup = _multichannel_params(
        channels, Ns, T, ns, delta, na, hf, lf, amplitude, coefficient, suppress)
    if D is None:
        if Ns % m != 0:
            raise InputError(f"D (shift, samples) defaults to Ns/m per (2.93), which must be an integer: "
                             f"Ns = {Ns}, m = {m}; give D explicitly")
        D = Ns // m
    D = _int_param("D", D, 0)
    _check_top(delta + ns + na, Ns, "delta+ns+na")
    chans = tuple(range(m))

    def line(i: int, role: str, amp: float) -> Line:
        # offset -2 pi i c D / Ns, reduced exactly with integer arithmetic
        off = tuple(-2.0 * math.pi * ((i * c * D) % Ns) / Ns for c in chans)
        return Line(index=i, role=role, channels=chans, amplitude=(amp,) * m, offset=off)

    lines: list[Line] = []
    if lf > 0:
        lines += [line(i, "lowfreq", A * _ratio(lf, mode)) for i in range(1, delta + 1)]
    lines += [line(i, "primary", A) for i in range(delta + 1, delta + ns + 1)]
    if hf > 0:
        A_s = A * _ratio(hf, mode)
        lines += [line(i, "secondary", A_s) for i in range(delta + ns + 1, delta + ns + na + 1)]
    meta = {"ns": ns, "delta": delta, "na": na, "D": D, "hf": hf, "lf": lf, "amplitude": A,
            "coefficient": mode, "equation": "(2.92)-(2.93)"}
    return _finish(Ns, T, m, lines, "shifted", meta, sup)


LAYOUTS: dict[str, Callable[..., Layout]] = {
    "flat": flat,
    "notch": notch,
    "zippered": zippered,
    "modified-zippered": modified_zippered,
    "shifted": shifted,
}
"""Layout name -> constructor (PRBS is a time-domain signal, handled by the ``signal`` command)."""


# ------------------------------------------------------------------------------------ custom
def _custom_error(msg: str) -> Exception:
    from crident.errors import InputError

    return InputError(msg)


def _finite_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _custom_error(f"{name}: must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise _custom_error(f"{name}: must be finite, got {value!r}")
    return v


def _per_channel(name: str, value: Any, n: int) -> list[float]:
    """A scalar (the same on every channel of the line) or one number per channel (``n``)."""
    if isinstance(value, (list, tuple, np.ndarray)):
        vals = [_finite_number(f"{name}[{j}]", v) for j, v in enumerate(value)]
        if len(vals) != n:
            raise _custom_error(f"{name}: must be a scalar or one value per channel of the line ({n}), "
                                f"got {len(vals)} values")
        return vals
    return [_finite_number(name, value)] * n


def custom(Ns: int, T: float, lines: Sequence[dict[str, Any]], channels: int | None = None) -> Layout:
    """A layout with arbitrary lines and amplitudes.

    Parameters
    ----------
    Ns : int
        Samples per period (>= 4).
    T : float
        Sampling time, minutes.
    lines : sequence of dict
        One dict per line with the keys ``index`` (harmonic number, ``1 <= index < Ns/2``; required),
        ``amplitude`` (cosine amplitude, finite and >= 0: a scalar, or one value per channel of the line;
        required), ``channels`` (zero-based channels the line drives; default every channel),
        ``offset`` (phase offset in rad per channel, scalar or one per channel; default 0), ``role``
        (one of :data:`crident.signals.layout.ROLES`, default ``"primary"``) and ``bounds``
        (``[low, high]`` for a snow line of free amplitude scale, which makes the role ``"snow"``).
    channels : int, optional
        Number of channels ``m`` (default: one more than the highest channel a line names, at least 1).

    Returns
    -------
    Layout
        ``kind="custom"``; ``meta["lines"]`` lists the lines as given (index, amplitude, channels).

    Raises
    ------
    InputError
        A line whose index lies outside ``1 .. Ns/2 - 1``, whose amplitude is negative or not finite,
        whose channels lie outside ``0 .. m-1`` or repeat, two lines on the same harmonic and channel, an
        unknown key, or no line at all; the message names the line (``lines[i].key``).
    """
    from crident.errors import InputError
    from crident.signals.layout import ROLES

    try:
        Ns_, T_ = _check_Ns(Ns), _check_T(T)
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    if isinstance(lines, dict) or not isinstance(lines, (list, tuple)):
        raise InputError(f"lines: must be a sequence of line tables, got {type(lines).__name__}")
    if not lines:
        raise InputError("lines: a custom layout needs at least one line")
    keys = ("index", "amplitude", "channels", "offset", "role", "bounds")
    named = []
    for ln in lines:
        cs = ln.get("channels", []) if isinstance(ln, dict) else []
        cs = cs if isinstance(cs, (list, tuple)) else [cs]
        named += [int(c) for c in cs if isinstance(c, (int, np.integer)) and not isinstance(c, bool)]
    if channels is None:
        m = max([*named, 0]) + 1
    else:
        m = _int_param("channels", channels, 1)
    out: list[Line] = []
    seen: dict[tuple[int, int], int] = {}
    for i, ln in enumerate(lines):
        key = f"lines[{i}]"
        if not isinstance(ln, dict):
            raise InputError(f"{key}: must be a table with index and amplitude, got {ln!r}")
        for k in ln:
            if k not in keys:
                raise InputError(f"{key}.{k}: unknown key; allowed: {', '.join(keys)}")
        for k in ("index", "amplitude"):
            if k not in ln:
                raise InputError(f"{key}.{k}: missing")
        idx = ln["index"]
        if isinstance(idx, bool) or not isinstance(idx, (int, np.integer)):
            raise InputError(f"{key}.index: must be an integer harmonic number, got {idx!r}")
        idx = int(idx)
        if not (1 <= idx and 2 * idx < Ns_):
            raise InputError(f"{key}.index: must lie in 1..Ns/2-1 (above zero frequency, below Nyquist) for "
                             f"Ns = {Ns_}, got {idx}")
        chans = ln.get("channels", list(range(m)))
        if isinstance(chans, (int, np.integer)) and not isinstance(chans, bool):
            chans = [chans]
        if not isinstance(chans, (list, tuple)) or not chans:
            raise InputError(f"{key}.channels: must be a non-empty array of channel numbers, got {chans!r}")
        for c in chans:
            if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not 0 <= int(c) < m:
                raise InputError(f"{key}.channels: channel {c!r} is outside 0..{m - 1} (zero-based, "
                                 f"{m} channel(s))")
        chans = [int(c) for c in chans]
        if len(set(chans)) != len(chans):
            raise InputError(f"{key}.channels: repeated channel in {chans}")
        for c in chans:
            if (idx, c) in seen:
                raise InputError(f"{key}: harmonic {idx} on channel {c} is already set by lines[{seen[idx, c]}]")
            seen[idx, c] = i
        amp = _per_channel(f"{key}.amplitude", ln["amplitude"], len(chans))
        if any(a < 0 for a in amp):
            raise InputError(f"{key}.amplitude: must be >= 0, got {ln['amplitude']!r}")
        off = _per_channel(f"{key}.offset", ln.get("offset", 0.0), len(chans))
        bounds = None
        role = ln.get("role", "primary")
        if "bounds" in ln:
            b = ln["bounds"]
            if not isinstance(b, (list, tuple)) or len(b) != 2:
                raise InputError(f"{key}.bounds: must be a pair [low, high], got {b!r}")
            lo, hi = (_finite_number(f"{key}.bounds[{j}]", v) for j, v in enumerate(b))
            if not 0.0 <= lo <= hi:
                raise InputError(f"{key}.bounds: must satisfy 0 <= low <= high, got {b!r}")
            bounds = (lo, hi)
            role = ln.get("role", "snow")
        if role not in ROLES:
            raise InputError(f"{key}.role: unknown value {role!r}; allowed: {', '.join(ROLES)}")
        out.append(Line(index=idx, role=role, channels=tuple(chans), amplitude=tuple(amp), offset=tuple(off),
                        bounds=bounds))
    meta = {"lines": [{"index": ln.index, "amplitude": list(ln.amplitude), "channels": list(ln.channels)}
                      for ln in out]}
    return Layout(Ns=Ns_, T=T_, channels=m, lines=tuple(out), kind="custom", meta=meta)


def from_lines(Ns: int, T: float, indices: Sequence[int], amplitudes: Sequence[Any],
               channels: Sequence[Any] | None = None, offsets: Sequence[Any] | None = None) -> Layout:
    """A custom layout from parallel sequences (see :func:`custom`).

    Parameters
    ----------
    Ns, T : int, float
        Samples per period; sampling time in minutes.
    indices : sequence of int
        Harmonic number of each line (``1 <= index < Ns/2``).
    amplitudes : sequence
        Cosine amplitude of each line (>= 0): a number, or one number per channel of the line.
    channels : sequence, optional
        Channel(s) of each line: an int or a sequence of ints (zero-based).  Default: every line on
        channel 0 (a single-channel layout).
    offsets : sequence, optional
        Phase offset of each line in rad (a number or one per channel of the line); default 0.

    Returns
    -------
    Layout
        ``kind="custom"`` with ``max(channel) + 1`` channels.
    """
    from crident.errors import InputError

    n = len(indices)
    for name, seq in (("amplitudes", amplitudes), ("channels", channels), ("offsets", offsets)):
        if seq is not None and len(seq) != n:
            raise InputError(f"{name}: must have one entry per line ({n} indices), got {len(seq)}")
    lines: list[dict[str, Any]] = []
    for i in range(n):
        ln: dict[str, Any] = {"index": indices[i], "amplitude": amplitudes[i],
                              "channels": [0] if channels is None else channels[i]}
        if offsets is not None:
            ln["offset"] = offsets[i]
        lines.append(ln)
    return custom(Ns, T, lines)
