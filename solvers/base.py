"""The solver registry: backends, the multistart driver and the verified :class:`Result`.

A backend is a class with a ``name``, a short ``accepts_text`` and two methods:

``accepts(formulation) -> (bool, reason)``
    whether it can take the model (read from the formulation's ``structure`` and, where needed, a
    numpy build of it);
``solve_once(formulation, x0, options) -> RawSolution``
    one solve from the start point ``x0`` (variable values by name).  A backend that compiles the
    model keeps the compiled problem in :mod:`crident.solvers.cache` (keyed on the formulation's
    fingerprint) and reports the time it spent compiling apart (``RawSolution.compile_seconds``)
    from the time of the solve itself (``RawSolution.seconds``).

:func:`solve` does everything else once for all backends: start points from seeds, multistart
(:func:`crident.solvers.strategies.multistart`, optionally on a process pool), the verification of
every solution against the model's own constraints with numpy, metrics and timing.  Other search
strategies (relaxed-then-constrained, continuation on the limits, reweighting) are in
:mod:`crident.solvers.strategies`.

Reliability: :func:`solve` checks its own arguments (:func:`check_solve_arguments`) and the backend's
options (:meth:`Backend.check_options`) before any start; a returned :class:`Result` exports the model
recomputed from the independent variables (lifted samples from their definitions, the backend's own
residuals in :attr:`Result.solver_residuals`); :attr:`Result.ok` is True only for a converged, verified
design, and :func:`solve` warns (:class:`SolveWarning`) when it returns one that is not ok.
"""

from __future__ import annotations

import importlib.util
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from crident.formulations.core import Evaluation, Formulation, _nan_max  # the NaN-safe max of Evaluation

from crident.errors import InputError, require_finite, require_int
from crident.executor import Executor


class SolverError(InputError):
    """A backend was asked for a model it does not accept, or an unknown backend was named."""


class SolveWarning(UserWarning):
    """:func:`solve` returned a :class:`Result` that is not :attr:`~Result.ok` (the backend did not
    converge, or the design does not verify); the message names the status and the largest residual."""


@dataclass
class RawSolution:
    """What a backend returns from one solve.

    Attributes
    ----------
    values : dict of str to numpy.ndarray
        The variables by name.
    status : str
        One of :data:`STATUSES`.
    iterations : int
        The backend's iteration count.
    seconds : float
        Wall time of the solve alone (s), without any compilation.
    message : str
        The backend's own status text.
    stats : dict
        The backend's own statistics (Ipopt's ``stats()``, SLSQP's counters, Pólya's history...).
    compile_seconds : float
        Wall time spent compiling the model during this call (s; 0.0 when it came from the cache).
    """

    values: dict[str, np.ndarray]
    status: str
    iterations: int
    seconds: float
    message: str = ""
    stats: dict[str, Any] = field(default_factory=dict)
    compile_seconds: float = 0.0


def json_safe(obj: Any) -> Any:
    """The JSON-representable part of ``obj``: numbers, strings, booleans and None kept, numpy
    scalars converted, lists/tuples and string-keyed dicts recursed into, anything else dropped
    (returned as ``None`` at the top level).  Non-finite floats are kept as they are."""
    if obj is None or isinstance(obj, (bool, str, int, float)):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray) and obj.size <= 10_000:
        return obj.tolist()
    if isinstance(obj, (list, tuple)):
        out = []
        for v in obj:
            j = json_safe(v)
            if j is not None or v is None:
                out.append(j)
        return out
    if isinstance(obj, dict):
        d = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                continue
            j = json_safe(v)
            if j is not None or v is None:
                d[k] = j
        return d
    return None


STATUSES = ("optimal", "acceptable", "infeasible", "max_iter", "failed")
"""Normalised statuses: solved to tolerance; solved to a looser 'acceptable' level; the backend proved
or detected infeasibility; iteration/time limit; any other failure.  The first two are
:data:`OK_STATUSES`, the statuses of a converged solve (see :attr:`Result.ok`)."""
OK_STATUSES = STATUSES[:2]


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
        One period of every signal of the model, arrays ``(Ns, channels)`` (``"u"``, ``"y"``, ...),
        recomputed from the independent variables (for a plant: its periodic response to the exported
        ``u``, even when the solver stopped at an iterate whose lifted samples disagree with it).
    channel_names : dict of str to list of str
        Channel names per signal (``u1``, ``u2``, ...).
    metrics : dict of str to dict
        Per channel (``"u1"``, ``"y2"``...): CF, PIPS, max_dx (periodic), max, min; computed from ``signals``
        when first asked for.
    residuals : dict of str to float
        Largest violation of every constraint family and variable bound (0 when it holds), at the
        exported point: the independent variables as the solver returned them, every lifted variable
        (lifted signal samples) recomputed from its definition (:meth:`Formulation.recompute`).
    feasible : bool
        True when every residual is at most ``tol``: the constraints hold at the exported design,
        whatever the backend said about convergence.  See :attr:`ok`, which also asks for a converged
        status; ``feasible`` alone is also True for a start the backend left unchanged.
    tol : float
        Feasibility tolerance used for ``feasible``.
    values : dict of str to numpy.ndarray
        The decision variables by name (``"u.phase"``, ``"objective.t"`` ...), lifted ones recomputed.
    iterations : int
        Iterations of the best start.
    solve_seconds : float
        Wall time of the best start's solve alone (s; compilation excluded).
    seconds : float
        Wall time of the whole call (all starts, building and verification included).
    message : str
        The backend's own status text.
    starts : list of dict
        Per start: index, status, objective, feasible, max residual, iterations, ``seconds`` (the solve
        alone) and ``compile_seconds`` (compilation done during that start, 0.0 from the cache).
    formulation : Formulation or None
        The model solved.
    compile_seconds : float
        Total compilation time of the call (s), over all starts (and all worker processes).
    stats : dict
        The backend's own statistics of the best start (:meth:`to_dict` keeps the JSON-safe part).
    history : list of dict
        What a search strategy did, stage by stage (:mod:`crident.solvers.strategies`); empty for a
        plain multistart.
    alternatives : list of tuple (float, dict)
        ``(objective, values)`` of the best starts in rank order (feasible first, by objective), when
        the multistart was asked to keep them (``keep > 0``), else empty.
    solver_residuals : dict of str to float
        The residuals of the values exactly as the backend returned them (lifted samples included);
        equal to ``residuals`` up to rounding for a converged solve, larger for an infeasible iterate.
    partial : bool
        True for the best of the starts completed before an interrupt (attached as ``partial`` to the
        :class:`crident.interrupt.Interrupted` that :func:`solve` raises; never returned by it).
    interrupted : str
        What the interrupt stopped (``"ipopt start 3 of 10"``); empty otherwise.

    Notes
    -----
    :attr:`ok` is the one flag to check: True only when the status is ``"optimal"`` or
    ``"acceptable"`` *and* the design verifies (:attr:`feasible`).  :func:`solve` warns
    (:class:`SolveWarning`) when it returns a Result that is not ok.
    """

    status: str
    solver: str
    objective: float
    signals: dict[str, np.ndarray]
    channel_names: dict[str, list[str]]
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
    compile_seconds: float = 0.0
    stats: dict[str, Any] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)
    alternatives: list[tuple[float, dict[str, np.ndarray]]] = field(default_factory=list)
    partial: bool = False
    interrupted: str = ""

    solver_residuals: dict[str, float] = field(default_factory=dict)
    metrics_: dict[str, dict[str, float]] | None = field(default=None, repr=False)
    """The computed :attr:`metrics` (``None`` until first asked for)."""

    @property
    def metrics(self) -> dict[str, dict[str, float]]:
        """Per-channel metrics of every signal (:func:`signal_metrics_table`: CF, PIPS, peak, moves, ...),
        computed from :attr:`signals` when first asked for (a least-squares fit rarely asks) and kept."""
        if self.metrics_ is None:
            self.metrics_ = signal_metrics_table(self.signals, self.channel_names)
        return self.metrics_

    @property
    def max_residual(self) -> float:
        """The largest of :attr:`residuals` (``0.0`` for none; NaN when any is NaN)."""
        return _nan_max(self.residuals.values())

    @property
    def solver_max_residual(self) -> float:
        """The largest of :attr:`solver_residuals` (``0.0`` for none; NaN when any is NaN)."""
        return _nan_max(self.solver_residuals.values())

    @property
    def ok(self) -> bool:
        """True only when the backend converged (status ``"optimal"`` or ``"acceptable"``) and the
        design verifies (:attr:`feasible`: every residual at most ``tol``)."""
        return bool(self.status in OK_STATUSES and self.feasible)

    def __repr__(self) -> str:
        return (f"Result(status={self.status!r}, ok={self.ok}, solver={self.solver!r}, objective={self.objective!r}, "
                f"max_residual={self.max_residual!r}, tol={self.tol!r}, iterations={self.iterations}, "
                f"starts={len(self.starts)}, seconds={self.seconds:.3g}"
                f"{', partial' if self.partial else ''})")

    def _repr_html_(self) -> str:
        """The notebook view: status and verdict, objective, every limit with its residual, the crest factors
        and PIPS per channel, the solver statistics (starts, iterations, times) and the starts."""
        from crident import _html as h

        verdict = "verified: converged and feasible" if self.ok else "NOT ok: do not use this design"
        head = h.fields([("status", h.flag(self.status in OK_STATUSES, self.status)), ("ok", h.flag(self.ok)),
                         ("verdict", h.flag(self.ok, verdict)), ("solver", self.solver),
                         ("objective", self.objective), ("feasible", h.flag(self.feasible)),
                         ("max residual", float(self.max_residual)), ("tol", float(self.tol)),
                         ("message", self.message)]
                        + ([("interrupted", self.interrupted)] if self.interrupted else []))
        parts = [head]
        res = [(k, float(v), float(self.tol), h.flag(bool(v <= self.tol))) for k, v in self.residuals.items()]
        parts.append(h.section("Limits and their residuals", h.table(["constraint", "residual", "tol", "met"], res)
                               if res else "<p>no constraint</p>"))
        if self.signals:
            cols = ("CF", "PIPS", "max_dx", "max", "min")
            parts.append(h.section("Crest factors and PIPS", h.table(
                ["channel", *cols], [[ch, *(m.get(c) for c in cols)] for ch, m in self.metrics.items()])))
        stats = [("starts", len(self.starts)), ("iterations (best start)", int(self.iterations)),
                 ("iterations (all starts)", sum(int(st.get("iterations") or 0) for st in self.starts)),
                 ("solve seconds (best start)", float(self.solve_seconds)),
                 ("compile seconds", float(self.compile_seconds)), ("seconds (whole call)", float(self.seconds))]
        parts.append(h.section("Solver statistics", h.fields(stats)))
        if self.starts:
            keys = ("start", "status", "objective", "feasible", "max_residual", "iterations", "seconds")
            rows, more = h.limited([[st.get(k) for k in keys] for st in self.starts], 20)
            parts.append(h.section("Starts", h.table(list(keys), rows) + more))
        return h.fragment(f"crident Result: {self.solver} {self.status}", *parts)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays of samples: those go to ``signals.csv``)."""
        return {
            "status": self.status,
            "solver": self.solver,
            "objective": self.objective,
            "feasible": self.feasible,
            "ok": self.ok,
            "tol": self.tol,
            "max_residual": self.max_residual,
            "residuals": dict(self.residuals),
            "solver_max_residual": self.solver_max_residual,
            "solver_residuals": dict(self.solver_residuals),
            "metrics": self.metrics,
            "iterations": self.iterations,
            "solve_seconds": self.solve_seconds,
            "compile_seconds": self.compile_seconds,
            "seconds": self.seconds,
            "message": self.message,
            "stats": json_safe(self.stats),
            "history": json_safe(self.history),
            "starts": json_safe(self.starts),
            "values": {k: np.asarray(v).tolist() for k, v in self.values.items()},
            "partial": self.partial,
            "interrupted": self.interrupted,
        }


class Backend:
    """Base class of the solver backends.

    ``requires`` names the Python packages the backend imports (checked by :func:`available`).
    ``native_solves`` says whether a solve may sit in one long native call (CasADi, Clarabel, Pyomo): the
    multistart then starts the interrupt watchdog thread (:func:`crident.interrupt.guard`), which makes a
    second Ctrl-C a hard exit even there; a backend whose solves are short numpy calls sets it False and
    saves the thread's start.  ``takes_starts`` False says that ``solve_once`` ignores its start point (a
    closed form): the multistart then draws no random start (explicit ``x0`` are still checked and completed).
    """

    name = "backend"
    accepts_text = ""
    requires: tuple[str, ...] = ()
    native_solves: bool = True
    takes_starts: bool = True

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:  # pragma: no cover - interface
        raise NotImplementedError

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:  # pragma: no cover - interface
        raise NotImplementedError

    def check_options(self, options: dict[str, Any]) -> None:
        """Refuse options this backend does not take, with an :class:`~crident.errors.InputError`
        naming the option and the rule (an unknown name, a wrong type); :func:`solve` calls it before
        any start.  The default accepts everything (the backend checks in ``solve_once``)."""

    def compile_parametric(self, problem: Any, options: dict[str, Any]) -> Any:
        """Compile a :class:`crident.solvers.parametric.ParametricQP` once for repeated solves with new
        ``q``/``b`` vectors (:func:`crident.solvers.parametric.compile_parametric_qp` calls it).  The default
        refuses: only backends that can re-solve with updated data implement it."""
        raise SolverError(f"solver {self.name!r} has no parametric (compile-once) QP solves; "
                          "use 'clarabel' or 'cvxpy'")


_REGISTRY: dict[str, Callable[[], Backend]] = {}
_INSTANCES: dict[str, Backend] = {}
_REQUIRES: dict[str, tuple[str, ...]] = {}
_UNAVAILABLE: dict[str, str] = {}

KNOWN_REQUIREMENTS: dict[str, tuple[str, ...]] = {
    "ipopt": ("casadi",),
    "pyomo": ("pyomo", "casadi"),
    "polya": (),
    "polya-ipopt": ("casadi",),
    "clarabel": ("clarabel", "casadi", "scipy"),
    "slsqp": ("scipy", "casadi"),
}
"""Packages of the built-in backends (used when a factory does not declare ``requires``)."""


def register(name: str, factory: Callable[[], Backend], requires: Sequence[str] | None = None) -> None:
    """Register a backend factory under ``name`` (users may add their own).

    Parameters
    ----------
    name : str
        The name ``solve(solver=...)`` takes.
    factory : callable
        ``factory() -> Backend`` (a backend class works).
    requires : sequence of str, optional
        Python packages the backend needs; default: the factory's ``requires`` attribute, else
        :data:`KNOWN_REQUIREMENTS`.  :func:`available` lists the backend only when they are installed.
    """
    _REGISTRY[name] = factory
    _INSTANCES.pop(name, None)
    _UNAVAILABLE.pop(name, None)
    req = requires if requires is not None else getattr(factory, "requires", None)
    _REQUIRES[name] = tuple(req) if req else KNOWN_REQUIREMENTS.get(name, ())


def register_unavailable(name: str, reason: str) -> None:
    """Record that backend ``name`` could not be registered (its module failed to import), with the
    reason, so that :func:`available` can say so."""
    if name not in _REGISTRY:
        _UNAVAILABLE[name] = reason


def _missing_reason(name: str) -> str:
    if name in _UNAVAILABLE:
        return _UNAVAILABLE[name]
    missing = [p for p in _REQUIRES.get(name, ()) if importlib.util.find_spec(p) is None]
    return f"package(s) {missing} not installed" if missing else ""


def available(details: bool = False) -> list[str] | dict[str, str]:
    """The backends that are registered and whose packages are installed.

    Parameters
    ----------
    details : bool
        ``False`` (default): the sorted names of the usable backends.  ``True``: every registered or
        attempted backend mapped to ``""`` when usable, else the reason it is not (a missing package).
    """
    names = sorted(set(_REGISTRY) | set(_UNAVAILABLE))
    reasons = {n: _missing_reason(n) for n in names}
    if details:
        return reasons
    return [n for n in names if not reasons[n]]


def backend(name: str) -> Backend:
    """The backend instance registered under ``name``."""
    if name not in _REGISTRY:
        if name in _UNAVAILABLE:
            raise SolverError(f"solver {name!r} is not available: {_UNAVAILABLE[name]}")
        raise SolverError(f"unknown solver {name!r}; registered: {sorted(_REGISTRY)}")
    why = _missing_reason(name)
    if why:
        raise SolverError(f"solver {name!r} is not available: {why}")
    if name not in _INSTANCES:
        _INSTANCES[name] = _REGISTRY[name]()
    return _INSTANCES[name]


AUTO_ORDER = ("clarabel", "polya", "reduced-sqp", "ipopt")


def choose(formulation: Formulation) -> str:
    """The backend ``solver="auto"`` picks: Clarabel for convex models, Pólya for unconstrained
    min CF(u), ``reduced-sqp`` for constrained min-max crest factors that the reduced space covers (free
    phases through linear blocks, move and amplitude limits), Ipopt otherwise.  A backend may narrow what
    auto hands it with an ``accepts_auto(formulation)`` method (same answer form as ``accepts``)."""
    for name in AUTO_ORDER:
        if name in _REGISTRY and not _missing_reason(name):
            be = backend(name)
            if getattr(be, "accepts_auto", be.accepts)(formulation)[0]:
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


def resolve(formulation: Formulation, solver: str = "auto") -> tuple[str, Backend]:
    """The backend name and instance for ``solver`` (``"auto"``: :func:`choose`), checked to accept the
    model (a :class:`SolverError` saying why not otherwise)."""
    name = choose(formulation) if solver == "auto" else solver
    be = backend(name)
    memo = formulation.pin_memo() if hasattr(formulation, "pin_memo") else None
    if memo is not None and ("accepts", name, id(be)) in memo:  # asked already in this solve
        ok, why = memo[("accepts", name, id(be))]
    else:
        ok, why = be.accepts(formulation)
        if memo is not None:
            memo[("accepts", name, id(be))] = (ok, why)
    if not ok:
        raise SolverError(f"solver {name!r} does not accept this formulation: {why}. It accepts {be.accepts_text}")
    return name, be


def start_record(index: int, raw: RawSolution, ev: Evaluation, tol: float) -> dict[str, Any]:
    """The per-start summary kept in :attr:`Result.starts`."""
    return {
        "start": index,
        "status": raw.status,
        "objective": ev.objective,
        "feasible": ev.feasible(tol),
        "max_residual": ev.max_residual,
        "iterations": raw.iterations,
        "seconds": raw.seconds,
        "compile_seconds": raw.compile_seconds,
    }


def usable(raw: RawSolution, ev: Evaluation, tol: float) -> bool:
    """A start counts as a design when it verifies feasible and the backend did not fail."""
    return ev.feasible(tol) and raw.status in ("optimal", "acceptable", "max_iter")


def rank(records: Sequence[tuple[RawSolution, Evaluation]], tol: float) -> list[int]:
    """Indices of ``records`` best first: usable ones by objective, then the rest by violation."""
    good = [i for i, (r, e) in enumerate(records) if usable(r, e, tol)]
    bad = [i for i in range(len(records)) if i not in set(good)]
    good.sort(key=lambda i: records[i][1].objective)
    bad.sort(key=lambda i: (records[i][1].max_residual, records[i][1].objective))
    return good + bad


def exported(formulation: Formulation, ev: Evaluation) -> Evaluation:
    """The evaluation a :class:`Result` exports, from the evaluation ``ev`` of a backend's values.

    Every lifted variable is dropped and recomputed from its definition (as
    :meth:`Formulation.recompute` does; ``ev`` itself is not evaluated again), so the signals are the
    model's response to the independent variables; ``solver_residuals`` holds ``ev.residuals``.  A
    model without lifted variables exports ``ev`` as it is, and an ``ev`` that already comes from
    :meth:`Formulation.recompute` (``solver_residuals`` set) is returned unchanged.
    """
    if ev.solver_residuals is not None:
        return ev
    lifted = formulation.lifted()
    if lifted & ev.values.keys():
        out = formulation.evaluate({k: v for k, v in ev.values.items() if k not in lifted})
    else:
        out = Evaluation(ev.values, ev.signals, ev.channel_names, ev.objective, ev.residuals, ev.model_objective)
    out.solver_residuals = dict(ev.residuals)
    return out


def make_result(formulation: Formulation, name: str, raw: RawSolution, ev: Evaluation, tol: float,
                starts: list[dict[str, Any]], seconds: float, compile_seconds: float = 0.0,
                history: list[dict[str, Any]] | None = None,
                alternatives: list[tuple[float, dict[str, np.ndarray]]] | None = None) -> Result:
    """A verified :class:`Result` from a backend's solution ``raw`` and its numpy evaluation ``ev``.

    Signals, metrics, objective, values and residuals are those of :func:`exported` (lifted variables
    recomputed); the residuals of the values as the backend returned them go to
    :attr:`Result.solver_residuals`.  ``ev`` is either ``formulation.evaluate(raw.values)`` or, as
    the multistart makes it (so that the start records and the ranking see the exported designs too),
    ``formulation.recompute(raw.values)``.
    """
    ex = exported(formulation, ev)
    return Result(
        status=raw.status,
        solver=name,
        objective=ex.objective,
        signals=ex.signals,
        channel_names=ex.channel_names,
        residuals=ex.residuals,
        feasible=ex.feasible(tol),
        tol=tol,
        values=ex.values,
        iterations=raw.iterations,
        solve_seconds=raw.seconds,
        seconds=seconds,
        message=raw.message,
        starts=starts,
        formulation=formulation,
        compile_seconds=compile_seconds,
        stats=dict(raw.stats),
        history=list(history or []),
        alternatives=list(alternatives or []),
        solver_residuals=dict(ex.solver_residuals or {}),
    )


def solve(
    formulation: Formulation,
    solver: str = "auto",
    starts: int = 1,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
    x0: dict[str, np.ndarray] | Sequence[dict[str, np.ndarray]] | None = None,
    tol: float = 1e-6,
    progress: bool = False,
    workers: int = 1,
    keep: int = 0,
    executor: Executor | None = None,
) -> Result:
    """Solve a formulation with a registered backend, from several seeded starts.

    This is :func:`crident.solvers.strategies.multistart`, the default search strategy.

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
    x0 : dict or sequence of dict, optional
        Explicit first start(s) (variable values by name); further starts are random.  Variables a
        start does not name start from their initialisers, except lifted signal samples, which are
        recomputed from the other values so that the start is consistent (phases alone are enough).
        With a sequence of ``n`` dicts, ``starts`` is raised to at least ``n``.
    tol : float
        Feasibility tolerance of the verification (default 1e-6).
    progress : bool or tqdm bar
        Show a tqdm progress bar over the starts (or advance a caller's bar by one per start).
    workers : int
        Run the starts on a local process pool of this many processes (default 1: in this process).
        The Result (objective, values) is the same for every number of workers.
    executor : crident.executor.Executor, optional
        Run the starts as the tasks of this executor (:class:`~crident.executor.Serial`,
        :class:`~crident.executor.LocalPool`, :class:`~crident.executor.DaskExecutor`) instead of ``workers``;
        the Result is the same, to the last bit, for each of them and any worker count.
    keep : int
        Keep the values of the ``keep`` best starts in :attr:`Result.alternatives` (default 0).

    Returns
    -------
    Result
        The best start: the feasible one of lowest objective, else the one of smallest violation.

    Raises
    ------
    SolverError
        For an unknown or unavailable backend, or one that does not accept the model (the message
        says why).
    InputError
        For an argument out of range (:func:`check_solve_arguments`: ``tol``, ``starts``, ``seed``,
        ``workers``, ``keep``, ``options``; ``executor`` not an Executor, or given with ``workers > 1``), a
        backend option the backend does not take (an unknown name
        or a wrong type, :meth:`Backend.check_options`), or a model whose estimated build memory exceeds
        the budget (the ``ipopt``, ``pyomo`` and ``slsqp`` backends; option ``memory_budget`` or
        ``$CRIDENT_MEMORY_BUDGET``).

    Warns
    -----
    SolveWarning
        When the returned Result is not :attr:`~Result.ok` (the message names the status and the
        largest residual).
    """
    from crident.formulations.precheck import check_limits
    from crident.solvers.strategies import multistart, run_executor

    if not isinstance(formulation, Formulation):
        raise InputError(f"formulation must be a crident.formulations.Formulation, got {type(formulation).__name__}")
    opts = check_solve_arguments(solver=solver, starts=starts, seed=seed, options=options, tol=tol,
                                 workers=workers, keep=keep, x0=x0)
    run_executor(workers, executor)  # an executor that is none, or given with workers > 1, is refused here
    with formulation.pinned():  # one fingerprint for the whole solve (the model does not change during it)
        check_x0_names(formulation, x0)
        check_start_count(formulation, starts, x0)
        _name, be = resolve(formulation, solver)
        be.check_options(dict(opts))
        check_limits(formulation, tol)  # limits no phase choice can meet are refused before any build
        result = multistart(formulation, solver, starts=starts, seed=seed, options=options, x0=x0, tol=tol,
                            progress=progress, workers=workers, keep=keep, executor=executor)
    warn_if_not_ok(result)
    return result


def _check_int(name: str, value: Any, low: int) -> int:
    return require_int(name, value, low)


def check_x0_names(formulation: Formulation, x0: Any) -> None:
    """Refuse an explicit start that names no variable of the model (a typo would otherwise be ignored).

    Raises
    ------
    InputError
        ``x0[i]: key 'u.phases' names no variable of the model; variables: u.phase, ...``.
    """
    if x0 is None:
        return
    starts = [x0] if isinstance(x0, dict) else list(x0)
    known = formulation.variable_specs()
    for i, start in enumerate(starts):
        where = "x0" if isinstance(x0, dict) else f"x0[{i}]"
        for k in start:
            if k not in known:
                shown = ", ".join(list(known)[:12]) + (", ..." if len(known) > 12 else "")
                raise InputError(f"{where}: key {k!r} names no variable of the model; variables: {shown}")


START_BYTES_BUDGET_SHARE = 0.25
"""Share of the memory budget (:func:`crident.signals.limits.memory_budget`) the start points may take."""


def check_start_count(formulation: Formulation, starts: int, x0: Any = None, budget: Any = None) -> int:
    """Refuse a multistart whose start points alone would not fit in memory, before drawing any.

    Every start is a full point of the model (all its variables, 8 bytes an entry), drawn before the first
    solve; ``starts`` of them may take at most a quarter of the memory budget (2 GiB, or
    ``$CRIDENT_MEMORY_BUDGET``).

    Returns
    -------
    int
        The estimated bytes of the start points.

    Raises
    ------
    InputError
        ``starts: 10**12 starts need an estimated ... GiB of start points ...``, with the estimate and the
        largest count that fits.
    """
    from crident.signals.limits import memory_budget

    n = max(int(starts), 0 if x0 is None else (1 if isinstance(x0, dict) else len(x0)))
    per = 8 * max(1, sum(int(spec.size) for spec in formulation.variable_specs().values()))
    limit = int(memory_budget(budget) * START_BYTES_BUDGET_SHARE)
    if n * per > limit:
        raise InputError(f"starts: {n} starts need an estimated {n * per / 1024**3:.3g} GiB of start points "
                         f"({per} bytes each, drawn before the first solve), more than a quarter of the memory "
                         f"budget ({limit / 1024**3:.3g} GiB); at most {limit // per} starts fit (raise "
                         f"CRIDENT_MEMORY_BUDGET in bytes for more)")
    return n * per


def check_solve_arguments(solver: Any = "auto", starts: Any = 1, seed: Any = 0, options: Any = None,
                          tol: Any = 1e-6, workers: Any = 1, keep: Any = 0, x0: Any = None) -> dict[str, Any]:
    """Check the arguments of :func:`solve`; the options as a new dict.

    Rules: ``solver`` a string; ``starts`` and ``workers`` integers >= 1, ``keep`` an integer >= 0;
    ``seed`` ``None`` or an integer >= 0; ``tol`` a finite number >= 0 (a NaN or negative ``tol`` would
    make every design infeasible); ``options`` ``None`` or a dict whose keys are strings; ``x0`` ``None``,
    a dict or a sequence of dicts.

    Raises
    ------
    InputError
        Naming the argument and the rule it breaks.
    """
    if not isinstance(solver, str):
        raise InputError(f"solver must be a string ('auto' or a registered backend name), got {solver!r}")
    _check_int("starts", starts, 1)
    _check_int("workers", workers, 1)
    _check_int("keep", keep, 0)
    if seed is not None:
        _check_int("seed", seed, 0)
    if isinstance(tol, (bool, np.bool_)) or not isinstance(tol, (int, float, np.integer, np.floating)):
        raise InputError(f"tol must be a finite number >= 0, got {tol!r}")
    require_finite("tol", tol, nonnegative=True)
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise InputError(f"options must be a dict of option name to value, got {type(options).__name__}")
    bad = [k for k in options if not isinstance(k, str)]
    if bad:
        raise InputError(f"options keys must be strings (option names), got {bad!r}")
    if x0 is not None and not isinstance(x0, dict):
        if isinstance(x0, (str, bytes)) or not isinstance(x0, Sequence) or not all(isinstance(d, dict) for d in x0):
            raise InputError(f"x0 must be a dict of variable values by name or a sequence of such dicts, "
                             f"got {type(x0).__name__}")
    return dict(options)


def warn_if_not_ok(result: Result, stacklevel: int = 3) -> None:
    """Issue a :class:`SolveWarning` naming the status and the largest residual when ``result`` is not
    :attr:`~Result.ok` (no warning for an ok result)."""
    if result.ok:
        return
    worst = max(result.residuals.items(), key=lambda kv: (kv[1] != kv[1], kv[1]), default=("none", 0.0))
    why = "did not converge" if result.status not in OK_STATUSES else "converged, but the design does not verify"
    warnings.warn(
        f"solver {result.solver!r} {why}: status {result.status!r} ({result.message}), "
        f"{'feasible' if result.feasible else 'INFEASIBLE'}: largest residual {worst[1]:.3g} in {worst[0]!r} "
        f"(tol {result.tol:g}); check Result.ok before using the design",
        SolveWarning, stacklevel=stacklevel)
