"""The solver registry: backends, the multistart driver and the verified :class:`Result`.

A backend is a class with a ``name``, a short ``accepts_text`` and two methods:

``accepts(formulation) -> (bool, reason)``
    whether it can take the model (read from the formulation's ``structure`` and, where needed, a
    numpy build of it);
``solve_once(formulation, x0, options) -> RawSolution``
    one solve from the start point ``x0`` (variable values by name).

:func:`solve` does everything else once for all backends: start points from seeds, multistart, the
verification of every solution against the model's own constraints with numpy, metrics and timing.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from crident.formulations.core import Evaluation, Formulation

from crident.errors import InputError


class SolverError(InputError):
    """A backend was asked for a model it does not accept, or an unknown backend was named."""


@dataclass
class RawSolution:
    """What a backend returns from one solve."""

    values: dict[str, np.ndarray]
    status: str
    iterations: int
    seconds: float
    message: str = ""
    stats: dict[str, Any] = field(default_factory=dict)


STATUSES = ("optimal", "acceptable", "infeasible", "max_iter", "failed")
"""Normalised statuses: solved to tolerance; solved to a looser 'acceptable' level; the backend proved
or detected infeasibility; iteration/time limit; any other failure."""


@dataclass
class Result:
    """A verified design.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES` (of the best start).
    solver : str
        Backend name.
    objective : float
        Objective of the best start, recomputed with numpy from the returned variables.
    signals : dict of str to numpy.ndarray
        One period of every signal of the model, arrays ``(Ns, channels)`` (``"u"``, ``"y"``, ...).
    channel_names : dict of str to list of str
        Channel names per signal (``u1``, ``u2``, ...).
    metrics : dict of str to dict
        Per channel (``"u1"``, ``"y2"``...): CF, PIPS, max_dx (periodic), max, min.
    residuals : dict of str to float
        Largest violation of every constraint family and variable bound (0 when it holds).
    feasible : bool
        True when every residual is at most ``tol``.
    tol : float
        Feasibility tolerance used for ``feasible``.
    values : dict of str to numpy.ndarray
        The decision variables by name (``"u.phase"``, ``"objective.t"`` ...).
    iterations : int
        Iterations of the best start.
    solve_seconds : float
        Wall time of the best start's solve.
    seconds : float
        Wall time of the whole call (all starts, building and verification included).
    message : str
        The backend's own status text.
    starts : list of dict
        Per start: index, seed entropy, status, objective, feasible, max residual, iterations, seconds.
    """

    status: str
    solver: str
    objective: float
    signals: dict[str, np.ndarray]
    channel_names: dict[str, list[str]]
    metrics: dict[str, dict[str, float]]
    residuals: dict[str, float]
    feasible: bool
    tol: float
    values: dict[str, np.ndarray]
    iterations: int
    solve_seconds: float
    seconds: float
    message: str
    starts: list[dict[str, Any]]
    formulation: Formulation | None = None

    @property
    def max_residual(self) -> float:
        return max(self.residuals.values(), default=0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays of samples: those go to ``signals.csv``)."""
        return {
            "status": self.status,
            "solver": self.solver,
            "objective": self.objective,
            "feasible": self.feasible,
            "tol": self.tol,
            "max_residual": self.max_residual,
            "residuals": dict(self.residuals),
            "metrics": self.metrics,
            "iterations": self.iterations,
            "solve_seconds": self.solve_seconds,
            "seconds": self.seconds,
            "message": self.message,
            "starts": self.starts,
            "values": {k: np.asarray(v).tolist() for k, v in self.values.items()},
        }


class Backend:
    """Base class of the solver backends."""

    name = "backend"
    accepts_text = ""

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:  # pragma: no cover - interface
        raise NotImplementedError

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:  # pragma: no cover - interface
        raise NotImplementedError


_REGISTRY: dict[str, Callable[[], Backend]] = {}
_INSTANCES: dict[str, Backend] = {}


def register(name: str, factory: Callable[[], Backend]) -> None:
    """Register a backend factory under ``name`` (users may add their own)."""
    _REGISTRY[name] = factory
    _INSTANCES.pop(name, None)


def available() -> list[str]:
    """Names of the registered backends."""
    return sorted(_REGISTRY)


def backend(name: str) -> Backend:
    """The backend instance registered under ``name``."""
    if name not in _REGISTRY:
        raise SolverError(f"unknown solver {name!r}; registered: {available()}")
    if name not in _INSTANCES:
        _INSTANCES[name] = _REGISTRY[name]()
    return _INSTANCES[name]


AUTO_ORDER = ("clarabel", "polya", "ipopt")


def choose(formulation: Formulation) -> str:
    """The backend ``solver="auto"`` picks: Clarabel for convex models, Pólya for unconstrained
    min CF(u), Ipopt otherwise."""
    for name in AUTO_ORDER:
        if name in _REGISTRY and backend(name).accepts(formulation)[0]:
            return name
    raise SolverError("no registered backend accepts this formulation")


def signal_metrics_table(signals: dict[str, np.ndarray], names: dict[str, list[str]]) -> dict[str, dict[str, float]]:
    """Per-channel metrics of every signal (see :func:`crident.signals.metrics.signal_metrics`)."""
    from crident.signals.metrics import signal_metrics

    out: dict[str, dict[str, float]] = {}
    for s, x in signals.items():
        for name, m in zip(names[s], signal_metrics(np.asarray(x)), strict=True):
            out[name] = {k: float(v) for k, v in m.items()}
    return out


def solve(
    formulation: Formulation,
    solver: str = "auto",
    starts: int = 1,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
    x0: dict[str, np.ndarray] | None = None,
    tol: float = 1e-6,
    progress: bool = False,
) -> Result:
    """Solve a formulation with a registered backend, from several seeded starts.

    Parameters
    ----------
    formulation : Formulation
        The model.
    solver : str
        ``"auto"`` (see :func:`choose`) or a registered name (:func:`available`).
    starts : int
        Number of starts (>= 1).  Start ``i`` draws its random phases from
        ``numpy.random.SeedSequence(seed).spawn(starts)[i]``: the same seed gives the same numbers.
    seed : int or None
        Seed of the start points.
    options : dict, optional
        Backend options (for Ipopt, ``{"ipopt.max_iter": 500, ...}``; see each backend).
    x0 : dict, optional
        An explicit first start (variable values by name); further starts are random.  Variables it
        does not name start from their initialisers, except lifted signal samples, which are
        recomputed from the other values so that the start is consistent (phases alone are enough).
    tol : float
        Feasibility tolerance of the verification (default 1e-6).
    progress : bool
        Show a tqdm progress bar over the starts.

    Returns
    -------
    Result
        The best start: the feasible one of lowest objective, else the one of smallest violation.

    Raises
    ------
    SolverError
        For an unknown backend, or one that does not accept the model (the message says why).
    """
    t_all = time.perf_counter()
    if int(starts) != starts or starts < 1:
        raise ValueError(f"starts must be an integer >= 1, got {starts!r}")
    name = choose(formulation) if solver == "auto" else solver
    be = backend(name)
    ok, why = be.accepts(formulation)
    if not ok:
        raise SolverError(f"solver {name!r} does not accept this formulation: {why}. It accepts {be.accepts_text}")
    opts = dict(options or {})
    seqs = np.random.SeedSequence(seed).spawn(int(starts))
    records: list[tuple[RawSolution, Evaluation, dict[str, Any]]] = []
    it: Any = range(int(starts))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"{name} starts", unit="start")
    for i in it:
        if i == 0 and x0 is not None:
            start = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in x0.items()}
            # variables x0 does not give start from their initialisers, and lifted signal samples are
            # recomputed from the rest, so that they agree with x0 (not with the random draw)
            start = formulation.complete({**formulation.initial_point(np.random.default_rng(seqs[0])), **start})
        else:
            start = formulation.initial_point(np.random.default_rng(seqs[i]))
        raw = be.solve_once(formulation, start, opts)
        ev = formulation.evaluate(raw.values)
        rec = {
            "start": i,
            "status": raw.status,
            "objective": ev.objective,
            "feasible": ev.feasible(tol),
            "max_residual": ev.max_residual,
            "iterations": raw.iterations,
            "seconds": raw.seconds,
        }
        records.append((raw, ev, rec))
    feas = [r for r in records if r[2]["feasible"] and r[0].status in ("optimal", "acceptable", "max_iter")]
    if feas:
        raw, ev, _ = min(feas, key=lambda r: r[1].objective)
    else:
        raw, ev, _ = min(records, key=lambda r: (r[1].max_residual, r[1].objective))
    metrics = signal_metrics_table(ev.signals, ev.channel_names)
    return Result(
        status=raw.status,
        solver=name,
        objective=ev.objective,
        signals=ev.signals,
        channel_names=ev.channel_names,
        metrics=metrics,
        residuals=ev.residuals,
        feasible=ev.feasible(tol),
        tol=tol,
        values=ev.values,
        iterations=raw.iterations,
        solve_seconds=raw.seconds,
        seconds=time.perf_counter() - t_all,
        message=raw.message,
        starts=[r[2] for r in records],
        formulation=formulation,
    )
