"""Plant-friendliness and correlation metrics of signals over one period (Chapter 2, Sections 6 and 8).

Signals are arrays of shape ``(N,)`` (one channel) or ``(N, m)`` (``m`` channels, one column each),
holding exactly one period in deviation variables.  Per-channel functions return a float for a 1-D
input and an array of shape ``(m,)`` for a 2-D input.  A degenerate channel (all zeros for ``CF``,
constant for ``PIPS``) gives ``nan`` rather than an error.

Conventions
-----------
* ``CF(x) = max|x| / rms(x)`` (2.110), ``rms = sqrt(mean(x^2))``.
* ``PIPS = 200 sqrt(rms^2 - mean^2) / (max - min)`` in percent (2.111).
* ``max_dx = max_k |x(k) - x(k-1)|`` **periodic**: the step from the last sample back to the first
  counts, because the period is repeated.
* friendliness index ``f = 100 (1 - n_T / (N - 1))`` (2.109), ``n_T`` the number of ``k = 1..N-1``
  with ``x(k) != x(k-1)`` (optionally periodic: ``N`` steps, denominator ``N``).
* correlations are **periodic** (circular) and normalised, which is exact for one period of a periodic
  signal; the finite-record bounds (2.105)-(2.108) are given as functions.
* spectra on the grid ``omega_i = 2 pi i / (N T)`` (rad/min), ``i = 0 .. N//2``:
  ``Phi_x(i) = |X_i|^2 / N`` with ``X = rfft(x)``, so that a cosine ``lambda sqrt(2 alpha)
  cos(omega_i k T + phi)`` has ``Phi = lambda^2 alpha N / 2`` as in (2.14).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from crident.errors import InputError, as_signal, require_finite
from crident.signals.limits import require_int

METRIC_KEYS = ("CF", "PIPS", "max_dx", "max", "min", "f")


def _as2d(x: Any, name: str = "x") -> tuple[np.ndarray, bool]:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a2, one = a[:, None], True
    elif a.ndim == 2:
        a2, one = a, False
    else:
        raise InputError(f"{name} must have shape (N,) or (N, channels), got {a.shape}")
    if a2.shape[0] < 2:
        raise InputError(f"{name} must hold at least 2 samples (one period), got {a2.shape[0]}")
    if a2.shape[1] < 1:
        raise InputError(f"{name} must have at least one channel, got shape {a.shape}")
    if not np.all(np.isfinite(a2)):
        raise InputError(f"{name} must be finite")
    return a2, one


def _out(v: np.ndarray, one: bool) -> float | np.ndarray:
    return float(v[0]) if one else v


def crest_factors(x: Any) -> np.ndarray:
    """Crest factor ``max|x_c| / rms(x_c)`` of every column (2.110): the one crest-factor computation.

    Every crest factor of the package is this function: :func:`crest_factor` (checked input), the
    :class:`~crident.formulations.blocks.CrestFactor` objective recomputed from samples, the Pólya
    driver and backend.  The zero-power rule: a column with ``rms = 0`` (all zeros) has no crest factor
    and gives ``nan``; a column holding a NaN gives ``nan`` too.  No other check is made, so that it
    can be applied to any iterate of a solver.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)
        One period (signal units; the result is dimensionless).

    Returns
    -------
    numpy.ndarray of shape (m,)
        ``>= 1`` where defined (shape ``(1,)`` for a 1-D input).
    """
    u = np.asarray(x, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    return _crest_rows(_rows(u))


def _rows(a: np.ndarray) -> np.ndarray:
    """The channels of ``a`` (shape ``(N, m)``) as contiguous rows, shape ``(m, N)``: numpy reduces a
    contiguous axis an order of magnitude faster than the first axis of a few-column array."""
    return np.ascontiguousarray(a.T)


def _crest_rows(u: np.ndarray) -> np.ndarray:
    return _crest_from(np.sqrt(np.mean(u * u, axis=1)), np.max(np.abs(u), axis=1))


def _crest_from(rms: np.ndarray, peak: np.ndarray) -> np.ndarray:
    """The crest factor ``peak / rms`` of every channel, ``nan`` without power (the zero-power rule)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(rms > 0, peak / np.where(rms > 0, rms, 1.0), np.nan)


def crest_factor(x: Any) -> float | np.ndarray:
    """Crest factor ``max|x| / rms(x)`` per channel (2.110), of a checked signal (:func:`crest_factors`).

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)
        One period, finite, at least 2 samples.

    Returns
    -------
    float or numpy.ndarray of shape (m,)
        Dimensionless, >= 1; ``nan`` for an all-zero channel.
    """
    a, one = _as2d(x)
    return _out(crest_factors(a), one)


def pips(x: Any) -> float | np.ndarray:
    """Performance Index for Perturbation Signals, percent, per channel (2.111).

    ``PIPS = 200 sqrt(rms^2 - mean^2) / (max - min)``; 100 for a binary signal of zero mean, ``nan``
    for a constant channel.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)
        One period.
    """
    a, one = _as2d(x)
    return _out(_pips_rows(_rows(a)), one)


def _pips_rows(r: np.ndarray) -> np.ndarray:
    return _pips_from(np.max(r, axis=1) - np.min(r, axis=1), np.mean(r**2, axis=1), np.mean(r, axis=1))


def _pips_from(span: np.ndarray, mean_square: np.ndarray, mean: np.ndarray) -> np.ndarray:
    var = np.maximum(mean_square - mean ** 2, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(span > 0, 200.0 * np.sqrt(var) / np.where(span > 0, span, 1.0), np.nan)


def max_move(x: Any) -> float | np.ndarray:
    """Largest move ``max_k |x(k) - x(k-1)|`` per channel, **periodic** (includes ``x(0) - x(N-1)``).

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)
        One period, signal units; the result has the same units (per sample).
    """
    a, one = _as2d(x)
    return _out(_move_rows(_rows(a)), one)


def _move_rows(r: np.ndarray) -> np.ndarray:
    return np.max(np.abs(r - np.roll(r, 1, axis=1)), axis=1)


def friendliness_index(x: Any, tol: float = 0.0, periodic: bool = False) -> float | np.ndarray:
    """Friendliness index of Doyle et al., ``f = 100 (1 - n_T / (N - 1))`` percent (2.109).

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)
        The sequence.
    tol : float, optional
        A transition is counted when ``|x(k) - x(k-1)| > tol`` (default 0: any change).
    periodic : bool, optional
        Count also the wrap-around step and divide by ``N`` instead of ``N - 1``.  Default ``False``,
        the definition of (2.109).

    Returns
    -------
    float or numpy.ndarray of shape (m,)
        Percent, 100 for a constant sequence, 0 when the value changes at every sample.
    """
    tol = require_finite("tol", tol, nonnegative=True)
    a, one = _as2d(x)
    return _out(_friendliness_rows(_rows(a), tol, periodic), one)


def _friendliness_rows(r: np.ndarray, tol: float, periodic: bool) -> np.ndarray:
    d = r - np.roll(r, 1, axis=1) if periodic else np.diff(r, axis=1)
    nT = np.sum(np.abs(d) > tol, axis=1)
    return 100.0 * (1.0 - nT / d.shape[1])


def signal_metrics(x: Any) -> list[dict[str, float]]:
    """Per-channel metrics of one period.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)

    Returns
    -------
    list of dict
        One dict per channel with keys ``CF``, ``PIPS`` (percent), ``max_dx`` (periodic), ``max``,
        ``min`` and ``f`` (friendliness index (2.109), percent).
    """
    a, _ = _as2d(x)
    r = _rows(a)  # one contiguous copy; the functions above, from shared reductions (the same numbers)
    mx, mn = np.max(r, axis=1), np.min(r, axis=1)
    ms = np.mean(r * r, axis=1)
    d = np.abs(np.diff(r, axis=1))  # the moves; with the wrap-around one, max_move's periodic moves
    cols = {
        "CF": _crest_from(np.sqrt(ms), np.maximum(mx, -mn)),
        "PIPS": _pips_from(mx - mn, ms, np.mean(r, axis=1)),
        "max_dx": np.maximum(np.max(d, axis=1), np.abs(r[:, 0] - r[:, -1])),
        "max": mx,
        "min": mn,
        "f": 100.0 * (1.0 - np.count_nonzero(d > 0.0, axis=1) / d.shape[1]),
    }
    return [{k: float(cols[k][c]) for k in METRIC_KEYS} for c in range(a.shape[1])]


def i_eval(y: Any, yhat: Any) -> np.ndarray:
    """The fit measure of a model's outputs, per output, in percent: the evaluation criterion (2.136) of
    Sriniwas et al. (1995), which Chapter 5 calls the percent unexplained variance.

    ``I_eval = 100 sum_k (y(k) - yhat(k))^2 / sum_k (y(k) - mean(y))^2`` over the samples where ``yhat`` is
    finite (the first ``n0`` samples of a one-step prediction are NaN), the mean over those samples.

    Parameters
    ----------
    y : array_like, shape (N, p) or (N,)
        Measured outputs (finite).
    yhat : array_like, the shape of ``y``
        Model outputs (one-step prediction or free-run simulation); rows with a NaN are left out of both sums.

    Returns
    -------
    ndarray, shape (p,)
        Percent; 0 for a perfect model, 100 for the mean of ``y``.

    Raises
    ------
    InputError
        Shapes that differ, non-finite ``y``, no finite row of ``yhat``, or an output without variation over
        the kept rows.
    """
    yv = as_signal("y", y)
    yh = as_signal("yhat", yhat, finite=False)
    if yh.shape != yv.shape:
        raise InputError(f"yhat must have the shape of y {yv.shape}, got {yh.shape}")
    keep = np.all(np.isfinite(yh), axis=1)
    if not keep.any():
        raise InputError("yhat has no finite row: I_eval needs at least one sample")
    yv, yh = yv[keep], yh[keep]
    den = np.sum((yv - yv.mean(axis=0)) ** 2, axis=0)
    if np.any(den == 0):
        raise InputError("y has an output without variation: I_eval (2.136) divides by its variance")
    return 100.0 * np.sum((yv - yh) ** 2, axis=0) / den


# --------------------------------------------------------------------------------- correlation
def _lags(lags: Any, N: int) -> np.ndarray:
    if np.isscalar(lags):
        try:
            L = require_int("lags", lags, 0)
        except InputError as exc:
            raise InputError(f"lags must be an integer >= 0 (lags 0..L) or an array of integers, "
                             f"got {lags!r}") from exc
        return np.arange(L + 1)
    try:
        arr = np.asarray(lags, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"lags must be a 1-D array of integers, got {lags!r}") from exc
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or not np.all(np.mod(arr, 1) == 0):
        raise InputError(f"lags must be a 1-D array of integers, got {lags!r}")
    return arr.astype(int)


def autocorrelation(x: Any, lags: Any = 20, demean: bool = True) -> np.ndarray:
    """Normalised **periodic** autocorrelation per channel.

    ``r_xx(tau) = sum_k x~(k) x~(k - tau) / sum_k x~(k)^2`` with indices modulo ``N`` and
    ``x~ = x - mean(x)`` (``demean=True``).  Periodic because the input is one period of a periodic
    signal: the circular estimate is then exact, with no end effects.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)
        One period.
    lags : int or array_like of int, optional
        ``L`` for lags ``0 .. L`` (default 20), or explicit (possibly negative) lags in samples.
    demean : bool, optional
        Remove the mean first (default ``True``).

    Returns
    -------
    numpy.ndarray
        Shape ``(n_lags,)`` for 1-D ``x``, ``(n_lags, m)`` otherwise; ``r(0) = 1``.
    """
    a, one = _as2d(x)
    N = a.shape[0]
    lg = _lags(lags, N)
    b = a - a.mean(axis=0) if demean else a
    den = np.sum(b**2, axis=0)
    if np.any(den == 0):
        raise InputError("x must not have a zero (or, with demean, constant) channel: r_xx is undefined")
    r = np.array([np.sum(b * np.roll(b, int(t), axis=0), axis=0) for t in lg]) / den
    return r[:, 0] if one else r


def crosscorrelation(x: Any, y: Any, lags: Any = 20, demean: bool = True) -> np.ndarray:
    """Normalised **periodic** cross-correlation of two channels.

    ``r_xy(tau) = sum_k x~(k) y~(k - tau) / sqrt(sum x~^2 sum y~^2)`` (indices modulo ``N``), so that if
    ``x`` is ``y`` delayed by ``D`` samples (``x(k) = y(k - D)``) then ``r_xy(D) = 1``.

    Parameters
    ----------
    x, y : array_like, shape (N,)
        One period of each signal.
    lags : int or array_like of int, optional
        ``L`` for lags ``0 .. L`` (default 20) or explicit lags in samples (may be negative).
    demean : bool, optional
        Remove the means first (default ``True``).

    Returns
    -------
    numpy.ndarray
        Shape ``(n_lags,)``, values in ``[-1, 1]``.
    """
    a = np.asarray(x, dtype=float)
    b = np.asarray(y, dtype=float)
    if a.ndim != 1 or b.ndim != 1:
        raise InputError(f"x and y must be 1-D (one channel each), got shapes {a.shape} and {b.shape}")
    if a.shape != b.shape:
        raise InputError(f"x and y must have the same length, got {a.size} and {b.size}")
    _as2d(a, "x")
    _as2d(b, "y")
    lg = _lags(lags, a.size)
    if demean:
        a, b = a - a.mean(), b - b.mean()
    den = math.sqrt(float(np.sum(a**2)) * float(np.sum(b**2)))
    if den == 0:
        raise InputError("x and y must not be zero (or, with demean, constant): r_xy is undefined")
    return np.array([np.sum(a * np.roll(b, int(t))) for t in lg]) / den


def _check_N_k(N: Any, k: Any) -> tuple[int, np.ndarray]:
    N = require_int("N (number of samples)", N, 2)
    try:
        ka = np.asarray(k, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"k (lag) must be an integer with 0 < k < N = {N}, got {k!r}") from exc
    if not np.all(np.isfinite(ka)) or np.any(ka < 1) or np.any(ka >= int(N)) or np.any(np.mod(ka, 1) != 0):
        raise InputError(f"k (lag) must be an integer with 0 < k < N = {int(N)} (the bounds hold for k > 0), "
                         f"got {k!r}")
    return int(N), ka


def acf_variance_bound(N: int) -> float:
    """``1/N``: variance bound of a sample autocorrelation at lag ``k > 0``, 95% (2.105)."""
    N, _ = _check_N_k(N, 1)
    return 1.0 / N


def acf_se_bound(N: int) -> float:
    """``3/sqrt(N)``: standard-error bound of a sample autocorrelation, ``k > 0``, 99% (2.106)."""
    N, _ = _check_N_k(N, 1)
    return 3.0 / math.sqrt(N)


def ccf_variance_bound(N: int, k: Any) -> float | np.ndarray:
    """``3/(N - k)``: variance bound of a sample cross-correlation at lag ``0 < k < N``, 99% (2.107)."""
    N, ka = _check_N_k(N, k)
    out = 3.0 / (N - ka)
    return float(out) if out.ndim == 0 else out


def ccf_se_bound(N: int, k: Any) -> float | np.ndarray:
    """``3/sqrt(N - k)``: standard-error bound of a sample cross-correlation, ``0 < k < N``, 99% (2.108)."""
    N, ka = _check_N_k(N, k)
    out = 3.0 / np.sqrt(N - ka)
    return float(out) if out.ndim == 0 else out


# ------------------------------------------------------------------------------------ spectra
def _check_T(T: Any) -> float:
    T = require_finite("T (sampling time, minutes)", T)
    if not T > 0:
        raise InputError(f"T (sampling time, minutes) must be finite and > 0, got {T!r}")
    return T


def power_spectrum(x: Any, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Periodogram of one period on the grid, ``Phi(i) = |X_i|^2 / N``.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, m)
        One period.
    T : float
        Sampling time, minutes.

    Returns
    -------
    w : numpy.ndarray, shape (N//2 + 1,)
        Frequencies ``2 pi i / (N T)`` in rad/min.
    Phi : numpy.ndarray, shape (N//2 + 1,) or (N//2 + 1, m)
        Power per grid line (signal units squared); ``lambda^2 alpha N / 2`` for a line of (2.8).
    """
    T = _check_T(T)
    a, one = _as2d(x)
    N = a.shape[0]
    X = np.fft.rfft(a, axis=0)
    P = np.abs(X) ** 2 / N
    w = 2.0 * np.pi * np.arange(N // 2 + 1) / (N * T)
    return w, (P[:, 0] if one else P)


def cross_power_spectrum(x: Any, y: Any, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Cross periodogram ``Phi_xy(i) = X_i conj(Y_i) / N`` on the grid (complex).

    Parameters
    ----------
    x, y : array_like, shape (N,) or (N, m)
        One period each, same shape.
    T : float
        Sampling time, minutes.

    Returns
    -------
    w : numpy.ndarray, shape (N//2 + 1,)
        Frequencies in rad/min.
    Phi_xy : numpy.ndarray, complex, shape (N//2 + 1,) or (N//2 + 1, m)
    """
    T = _check_T(T)
    a, one = _as2d(x, "x")
    b, _ = _as2d(y, "y")
    if a.shape != b.shape:
        raise InputError(f"x and y must have the same shape, got {a.shape} and {b.shape}")
    N = a.shape[0]
    P = np.fft.rfft(a, axis=0) * np.conj(np.fft.rfft(b, axis=0)) / N
    w = 2.0 * np.pi * np.arange(N // 2 + 1) / (N * T)
    return w, (P[:, 0] if one else P)


def snr_db(signal: Any, noise: Any) -> float | np.ndarray:
    """Signal-to-noise ratio ``10 log10(var(signal) / var(noise))`` in dB, per channel.

    Variances (population, mean removed) rather than mean squares, so an offset does not count as
    signal; compare (2.6), the ratio of the signal and noise power spectra.

    Parameters
    ----------
    signal, noise : array_like, shape (N,) or (N, m)
        Same shape.
    """
    a, one = _as2d(signal, "signal")
    b, _ = _as2d(noise, "noise")
    if a.shape != b.shape:
        raise InputError(f"signal and noise must have the same shape, got {a.shape} and {b.shape}")
    vn = np.var(b, axis=0)
    if np.any(vn == 0):
        raise InputError("noise must have nonzero variance in every channel")
    return _out(10.0 * np.log10(np.var(a, axis=0) / vn), one)
