"""Identification experiments: several cycles of a periodic signal on a plant, the first ones skipped.

``run_experiment(plant, u_cycle, cycles=3, skip=1, snr_db=None, seed=None, T=...)`` applies ``cycles``
repetitions of one period ``u_cycle`` to the plant from rest (:meth:`LinearPlant.simulate`), drops the first
``skip`` cycles (the transient) and, when ``snr_db`` is given, adds white measurement noise at that SNR per
output, the variances taken over the kept cycles, the record used for estimation
(:mod:`crident.signals.noise`).  The noise is added to the whole run, seeded.

Closed loop: with ``controller=`` the cycle is the reference ``r``; the loop of the plant and the controller
runs through :func:`crident.control.simulate_loop` from rest, the measurement noise enters the measured
output the controller sees (its size set by the noise-free loop's output over the kept cycles), and the
record holds the controller's ``u`` and the measured ``y``, with the reference as the extra signal ``r``.

The plant may be linear (:class:`crident.plants.LinearPlant`) or non-linear, e.g. the column
(:class:`crident.plants.DistillationColumn`): open loop it needs ``simulate(u, T) -> (y, x_final)`` from its
initial (nominal) state, closed loop the :class:`crident.control.NonlinearPlant` protocol; a non-linear loop
the plant stops (an integrator failure, a refused input, a run beyond its bound) raises
:class:`crident.errors.SolveFailed` with the reason.

The result is an :class:`crident.record.ExperimentRecord` of the kept cycles (``period = Ns``) whose extra
signals ``y_clean`` (the output without measurement noise) and ``noise`` (``y = y_clean + noise``) keep what
the simulation knows and a real test does not.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from crident.errors import InputError, SolveFailed, as_signal, require_finite
from crident.record import ExperimentRecord
from crident.signals.noise import measurement_noise

__all__ = ["run_experiment"]


def _count(value: Any, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < low:
        raise InputError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def run_experiment(plant: Any, u_cycle: Any, cycles: int = 3, skip: int = 1, snr_db: Any = None,
                   seed: Any = None, *, T: float, controller: Any = None) -> ExperimentRecord:
    """Run ``cycles`` periods of ``u_cycle`` on ``plant`` from rest and keep the last ``cycles - skip``.

    Parameters
    ----------
    plant : LinearPlant or NonlinearPlant
        Open loop: anything with ``shape`` and ``simulate(u, T) -> (y, x_final)`` (from rest, or a non-linear
        plant's nominal state: the column's deviation outputs).  Closed loop: anything
        :func:`crident.control.simulate_loop` takes (a linear plant, or the ``NonlinearPlant`` protocol
        ``initial_state``/``advance``/``output``).
    u_cycle : array_like, shape (Ns, m)
        One period of the input (open loop) or, with ``controller``, of the reference ``(Ns, p)``.
    cycles : int
        Periods applied, ``>= 1``.
    skip : int
        Leading periods skipped (the transient), ``0 <= skip < cycles``.
    snr_db : float or array_like, shape (p,), optional
        Measurement noise SNR per output in dB (over the kept cycles); ``None`` for noise-free data.
    seed : int, optional
        Seed of the noise.
    T : float
        Sampling time (time units of the plant), ``> 0``.
    controller : object, optional
        A controller with ``reset()``/``step(r, y)`` (a ``LinearController``, an MPC, ...): the experiment
        runs in closed loop with ``u_cycle`` as the reference.

    Returns
    -------
    ExperimentRecord
        The kept cycles (``(cycles - skip) Ns`` samples, ``period = Ns``, ``T``, ``t0 = skip Ns T``): ``u``,
        the measured ``y``, and the extra signals ``y_clean``, ``noise`` and, in closed loop, ``r``.

    Raises
    ------
    InputError
        A bad argument (named); in closed loop an unstable linear loop (:class:`crident.control.UnstableLoop`)
        or a linear run that stopped early.
    SolveFailed
        A non-linear plant stopped the run: its simulation failed open loop, or closed loop it could not
        advance or left the bound of :func:`crident.control.simulate_loop` (the sample and reason named).
    """
    T = require_finite("T", T, positive=True)
    cycles = _count(cycles, "cycles", 1)
    skip = _count(skip, "skip", 0)
    if skip >= cycles:
        raise InputError(f"skip must be < cycles (at least one cycle kept), got skip={skip}, cycles={cycles}")
    p, m = plant.shape
    width, what = (m, "m") if controller is None else (p, "p")
    try:
        cyc = as_signal("u_cycle", u_cycle, min_rows=1, finite=False)
    except InputError:
        cyc = None
    if cyc is None or cyc.shape[1] != width:
        raise InputError(f"u_cycle must have shape (Ns, {what}={width}), got {np.shape(u_cycle)}")
    cyc = as_signal("u_cycle", cyc, axes=("sample", "channel"))
    Ns = cyc.shape[0]
    keep = slice(skip * Ns, cycles * Ns)
    whole = np.tile(cyc, (cycles, 1))
    if controller is None:
        rec = _open_loop(plant, whole, keep, Ns, p, snr_db, seed, T)
    else:
        rec = _closed_loop(plant, controller, whole, keep, Ns, snr_db, seed, T)
    return rec.with_provenance(_provenance(plant, controller, cycles, skip, snr_db, seed))


def _provenance(plant: Any, controller: Any, cycles: int, skip: int, snr_db: Any, seed: Any) -> dict[str, Any]:
    """What :func:`run_experiment` records of how the data were made (plain JSON data)."""
    from crident import __version__

    name = getattr(plant, "name", None)
    snr = None if snr_db is None else np.asarray(snr_db, dtype=float).ravel().tolist()
    if seed is None or (isinstance(seed, numbers.Integral) and not isinstance(seed, bool)):
        seed_v: Any = None if seed is None else int(seed)
    else:
        seed_v = f"<{type(seed).__name__}>"  # a generator or seed sequence: not plain data
    return {"source": "simulation", "plant": name if isinstance(name, str) else type(plant).__name__,
            "loop": "open" if controller is None else f"closed ({type(controller).__name__})", "cycles": cycles,
            "skip": skip, "snr_db": snr, "seed": seed_v, "crident": __version__}


def _record(u: np.ndarray, y: np.ndarray, keep: slice, Ns: int, T: float, **extra: np.ndarray) -> ExperimentRecord:
    return ExperimentRecord(u[keep], y[keep], T, period=Ns, t0=keep.start * T,
                            extra={k: v[keep] for k, v in extra.items()})


def _open_loop(plant: Any, u_all: np.ndarray, keep: slice, Ns: int, p: int, snr_db: Any, seed: Any,
               T: float) -> ExperimentRecord:
    y_clean_all, _ = plant.simulate(u_all, T)
    y_clean_all = np.asarray(y_clean_all, dtype=float)
    if snr_db is None:
        noise_all = np.zeros_like(y_clean_all)
    else:
        noise_all = measurement_noise(y_clean_all, snr_db, seed, reference=keep)
    return _record(u_all, y_clean_all + noise_all, keep, Ns, T, y_clean=y_clean_all, noise=noise_all)


def _closed_loop(plant: Any, controller: Any, r_all: np.ndarray, keep: slice, Ns: int, snr_db: Any, seed: Any,
                 T: float) -> ExperimentRecord:
    from crident.control import simulate_loop

    def run(noise: Any) -> Any:
        res = simulate_loop(plant, controller, r_all, T=T, noise=noise, on_unstable="raise")
        if res.info.get("nonlinear_plant") and not (res.stable and res.complete):
            raise SolveFailed(f"plant: the closed-loop experiment on the non-linear plant stopped at sample "
                              f"{res.u.shape[0]} of {r_all.shape[0]}: {res.reason}")
        if not (res.stable and res.complete):
            raise InputError(f"controller: the closed-loop experiment stopped at sample {res.u.shape[0]} of "
                             f"{r_all.shape[0]}: {res.reason}")
        return res

    res = run(None)
    v = np.zeros_like(np.asarray(res.y, dtype=float))
    if snr_db is not None:
        v = measurement_noise(np.asarray(res.y), snr_db, seed, reference=keep)
        res = run(v)
    return _record(np.asarray(res.u), np.asarray(res.y_meas), keep, Ns, T, y_clean=np.asarray(res.y), noise=v,
                   r=r_all)
