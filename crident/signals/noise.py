"""Measurement noise at a prescribed signal-to-noise ratio per output channel.

Definition
----------
For a clean output record ``y`` (shape ``(N, p)``) and noise ``v`` the SNR of channel ``i`` is

.. math::

    \\mathrm{SNR}_i = 10 \\log_{10} \\frac{\\operatorname{var}(y_i)}{\\operatorname{var}(v_i)} \\;\\text{dB},

population variances (mean removed) over the record used for estimation, the definition of
:func:`crident.signals.metrics.snr_db`.  :func:`measurement_noise` draws white Gaussian noise of standard
deviation ``sigma_i = std(y_i) 10^(-SNR_i / 20)``, so the SNR holds in expectation; the sample ratio of
one record scatters around it by the sampling error of a variance (relative standard deviation
``sqrt(2 / (N - 1))`` for ``N`` samples).  With ``exact=True`` each channel is rescaled so that its
sample variance over the reference rows gives the SNR to rounding.  Every draw takes a seed
(``numpy.random.default_rng(seed)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crident.errors import InputError, as_float_array

__all__ = ["add_noise", "measurement_noise", "noise_std"]


def _record(y: Any) -> np.ndarray:
    a = as_float_array("y", y, column=True, finite=False)
    if a.ndim != 2 or a.shape[0] < 2:
        raise InputError(f"y must have shape (N >= 2, p), got {np.shape(y)}")
    return as_float_array("y", a)


def _snr(snr_db: Any, p: int) -> np.ndarray:
    try:
        s = np.asarray(snr_db, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"snr_db must be a number or one number per output, got {snr_db!r}") from exc
    if s.ndim > 1 or (s.ndim == 1 and s.size != p):
        raise InputError(f"snr_db must be a scalar or have p={p} entries (one per output), got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise InputError(f"snr_db must be finite (dB), got {snr_db!r}")
    return np.broadcast_to(s, (p,)).astype(float)


def _rows(reference: Any, N: int) -> np.ndarray:
    if reference is None:
        return np.arange(N)
    if isinstance(reference, slice):
        idx = np.arange(N)[reference]
    else:
        idx = np.asarray(reference)
        if idx.dtype == bool:
            if idx.shape != (N,):
                raise InputError(f"reference as a mask must have N={N} entries, got {idx.shape}")
            idx = np.flatnonzero(idx)
        elif not np.issubdtype(idx.dtype, np.integer) or idx.ndim != 1:
            raise InputError("reference must be a slice, a boolean mask or 1-D integer row indices")
    if idx.size < 2 or np.any(idx < 0) or np.any(idx >= N):
        raise InputError(f"reference must select at least 2 rows of the N={N} of y")
    return idx


def noise_std(y: Any, snr_db: Any, reference: Any = None) -> np.ndarray:
    """Per-channel noise standard deviation ``std(y_i) 10^(-SNR_i/20)`` (shape ``(p,)``).

    Parameters
    ----------
    y : array_like, shape (N, p)
        Clean outputs.
    snr_db : float or array_like, shape (p,)
        SNR in dB per output.
    reference : slice, mask or indices, optional
        Rows of ``y`` over which the variance is taken (the record used for estimation); default all.

    Raises
    ------
    InputError
        A channel of ``y`` has zero variance over the reference rows (no signal: the SNR is undefined).
    """
    a = _record(y)
    s = _snr(snr_db, a.shape[1])
    sd = np.std(a[_rows(reference, a.shape[0])], axis=0)
    if np.any(sd == 0):
        raise InputError(f"y has zero variance in channel(s) {np.flatnonzero(sd == 0).tolist()} over the reference "
                         "rows: the SNR of a constant signal is undefined")
    return sd * 10.0 ** (-s / 20.0)


def measurement_noise(y: Any, snr_db: Any, seed: Any = None, *, reference: Any = None,
                      exact: bool = False) -> np.ndarray:
    """White Gaussian noise for ``y`` at ``snr_db`` per channel (see the module notes).

    Parameters
    ----------
    y : array_like, shape (N, p)
        Clean outputs.
    snr_db : float or array_like, shape (p,)
        SNR in dB per output (``-10`` dB: noise variance ten times the signal's).
    seed : int, numpy.random.SeedSequence or Generator, optional
        Seed of the draw (same seed, same noise).
    reference : slice, mask or indices, optional
        Rows over which the variances are taken; default all rows.
    exact : bool
        Rescale each channel so that the sample variance over the reference rows gives the SNR exactly.

    Returns
    -------
    ndarray, shape (N, p)
        The noise (zero mean in expectation; the whole record gets noise, the reference only sets its size).
    """
    a = _record(y)
    idx = _rows(reference, a.shape[0])
    sigma = noise_std(a, snr_db, idx)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    v = rng.standard_normal(a.shape)
    if exact:
        v = (v - v[idx].mean(axis=0)) / v[idx].std(axis=0)
    return v * sigma


def add_noise(y: Any, snr_db: Any, seed: Any = None, *, reference: Any = None,
              exact: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(y + v, v)`` with ``v = measurement_noise(y, snr_db, seed, ...)``; shapes ``(N, p)``."""
    a = _record(y)
    v = measurement_noise(a, snr_db, seed, reference=reference, exact=exact)
    return a + v, v
