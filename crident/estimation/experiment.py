"""Identification experiments: several cycles of a periodic input on a plant, the first ones discarded.

``run_experiment(plant, u_cycle, cycles=3, discard=1, snr_db=None, seed=None, T=...)`` applies
``cycles`` repetitions of one period ``u_cycle`` to the plant from rest (:meth:`LinearPlant.simulate`),
drops the first ``discard`` cycles (the transient) and, when ``snr_db`` is given, adds white measurement
noise at that SNR per output, the variances taken over the kept cycles, the record used for estimation
(:mod:`crident.signals.noise`).  The noise is added to the whole record, seeded.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from crident.errors import InputError, require_finite
from crident.signals.noise import measurement_noise

__all__ = ["Experiment", "run_experiment"]


@dataclass
class Experiment:
    """The record of :func:`run_experiment`.

    Attributes
    ----------
    u, y, y_clean, noise : ndarray, shape (N_kept, m) / (N_kept, p)
        Input, measured output, noise-free output and noise over the kept cycles (``N_kept = (cycles -
        discard) Ns``).
    u_all, y_all, y_clean_all : ndarray
        The same over every cycle (``cycles Ns`` rows).
    T : float
        Sampling time.
    Ns, cycles, discard : int
        Period in samples, cycles run, cycles discarded.
    snr_db : ndarray or None
        The SNR per output (``None``: noise-free).
    """

    u: np.ndarray
    y: np.ndarray
    y_clean: np.ndarray
    noise: np.ndarray
    u_all: np.ndarray
    y_all: np.ndarray
    y_clean_all: np.ndarray
    T: float
    Ns: int
    cycles: int
    discard: int
    snr_db: np.ndarray | None


def _count(value: Any, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < low:
        raise InputError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def run_experiment(plant: Any, u_cycle: Any, cycles: int = 3, discard: int = 1, snr_db: Any = None,
                   seed: Any = None, *, T: float) -> Experiment:
    """Run ``cycles`` periods of ``u_cycle`` on ``plant`` from rest and keep the last ``cycles - discard``.

    Parameters
    ----------
    plant : LinearPlant
        Anything with ``simulate(u, T) -> (y, x_final)`` and ``shape``.
    u_cycle : array_like, shape (Ns, m)
        One period of the input.
    cycles : int
        Periods applied, ``>= 1``.
    discard : int
        Leading periods dropped, ``0 <= discard < cycles``.
    snr_db : float or array_like, shape (p,), optional
        Measurement noise SNR per output in dB (over the kept cycles); ``None`` for noise-free data.
    seed : int, optional
        Seed of the noise.
    T : float
        Sampling time (time units of the plant), ``> 0``.

    Returns
    -------
    Experiment
    """
    T = require_finite("T", T, positive=True)
    cycles = _count(cycles, "cycles", 1)
    discard = _count(discard, "discard", 0)
    if discard >= cycles:
        raise InputError(f"discard must be < cycles (at least one cycle kept), got discard={discard}, "
                         f"cycles={cycles}")
    u = np.asarray(u_cycle, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    p, m = plant.shape
    if u.ndim != 2 or u.shape[1] != m or u.shape[0] < 1:
        raise InputError(f"u_cycle must have shape (Ns, m={m}), got {np.shape(u_cycle)}")
    Ns = u.shape[0]
    u_all = np.tile(u, (cycles, 1))
    y_clean_all, _ = plant.simulate(u_all, T)
    keep = slice(discard * Ns, cycles * Ns)
    if snr_db is None:
        noise_all = np.zeros_like(y_clean_all)
        snr = None
    else:
        noise_all = measurement_noise(y_clean_all, snr_db, seed, reference=keep)
        snr = np.broadcast_to(np.asarray(snr_db, dtype=float), (p,)).copy()
    y_all = y_clean_all + noise_all
    return Experiment(u=u_all[keep].copy(), y=y_all[keep].copy(), y_clean=y_clean_all[keep].copy(),
                      noise=noise_all[keep].copy(), u_all=u_all, y_all=y_all, y_clean_all=y_clean_all, T=T, Ns=Ns,
                      cycles=cycles, discard=discard, snr_db=snr)
