"""Search strategies: how starts and models are sequenced around the backends' single solves.

Every strategy works with any registered backend (through :func:`crident.solvers.base.resolve` and
``Backend.solve_once``), verifies what it returns against the model with numpy and returns a
:class:`~crident.solvers.base.Result` whose ``history`` records its stages.

:func:`multistart`
    Seeded starts, the best verified one wins; optionally on a local process pool (``workers``).
    The default strategy of :func:`crident.solvers.solve`.
:func:`relaxed_then_constrained`
    The limit-free model from many starts with a fast backend (Pólya), then the constrained model
    from the best relaxed designs with one or more constrained backends.
:func:`continuation`
    A homotopy on the limits: the model with every limit scaled by ``s_1 > s_2 > ... > 1``, each solve
    warm-started from the previous one.
:func:`reweighted`
    An iterative reweighting loop: a callback updates a weight parameter of the model between
    solves until the change is below a tolerance (Sanathanan-Koerner fits, IRLS).
:func:`polya_then_polish`
    Min-CF designs on a multisine: Pólya's lp continuation from seeded starts, the best phases of every
    independent channel group combined, verified through the registry, then an Ipopt polish of the exact
    epigraph model kept when it is feasible and better.
:func:`monotone_sweep`
    A sequence of ever looser models (a bound relaxed step by step), each solve warm-started from the
    design before it; a point whose solve ends above its start keeps the verified start, so the objective
    never increases along the sweep (a Pareto front between the bound and the objective).
:func:`screened_multistart`
    Many seeded starts screened cheaply in the reduced space (a short lp continuation under the augmented
    Lagrangian, no registry round trip), the best few polished with ``reduced-sqp`` (optionally Ipopt after).
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import pickle
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from crident.formulations.blocks import AmplitudeLimit, Block, MoveLimit, Multisine
from crident.formulations.core import Evaluation, Formulation
from crident.solvers.base import RawSolution, Result, backend, make_result, rank, resolve, solve, start_record

from crident import interrupt
from crident.errors import InputError, require_finite, require_int
from crident.executor import Executor, LocalPool, check_executor

Values = dict[str, np.ndarray]


def _check_int(name: str, value: Any, low: int) -> int:
    return require_int(name, value, low)


def start_points(formulation: Formulation, starts: int, seed: int | None,
                 x0: Values | Sequence[Values] | None = None) -> list[Values]:
    """The start points of a multistart.

    Start ``i`` draws its random values from ``numpy.random.SeedSequence(seed).spawn(n)[i]``; the
    explicit starts ``x0`` (one dict or a sequence) replace the first ones, completed by the random
    draw for the variables they do not name and with lifted signal samples recomputed from the rest.
    ``n = max(starts, len(x0))``.
    """
    given: list[Values] = [] if x0 is None else ([x0] if isinstance(x0, dict) else list(x0))
    n = max(int(starts), len(given))
    seqs = np.random.SeedSequence(seed).spawn(n)
    out = []
    for i in range(n):
        if i < len(given):
            start = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in given[i].items()}
            # variables a start does not give come from the initialisers, and lifted signal samples
            # are recomputed from the rest, so that they agree with it (not with the random draw)
            out.append(formulation.complete({**formulation.initial_point(np.random.default_rng(seqs[i])), **start}))
        else:
            out.append(formulation.initial_point(np.random.default_rng(seqs[i])))
    return out


# ------------------------------------------------------------------------------ executors
_WORKER: dict[str, Any] = {}
_LOADED: dict[str, Any] = {}  # a worker's unpickled model, by the digest of its payload (compiled once per worker)


def _model_of(source: Any) -> tuple[Formulation, str, dict[str, Any]]:
    """The ``(formulation, backend name, options)`` of a start task: the objects themselves (in this process),
    ``None`` (inherited by a forked worker, :data:`_WORKER`) or their pickle (unpickled once per worker)."""
    if source is None:
        return _WORKER["formulation"], _WORKER["name"], _WORKER["options"]
    if isinstance(source, tuple):
        return source
    import hashlib

    key = hashlib.sha1(source).hexdigest()
    if key not in _LOADED:
        _LOADED.clear()
        _LOADED[key] = pickle.loads(source)
    return _LOADED[key]


def _run_start(job: tuple[Any, int, Values]) -> tuple[int, RawSolution]:
    """One start of a multistart on an executor: ``(model source, start index, start point)`` -> ``(index, raw)``."""
    source, i, start = job
    formulation, name, options = _model_of(source)
    raw = backend(name).solve_once(formulation, start, dict(options))
    raw.stats = {k: v for k, v in raw.stats.items() if k != "model"}  # a Pyomo model stays in its worker
    return i, raw


def _pool_context() -> Any:
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def check_picklable(formulation: Formulation, why: str = "workers > 1") -> None:
    """Raise an :class:`InputError` naming the block that does not pickle (a parallel multistart
    sends the formulation to its worker processes; ``why`` says which run needs it)."""
    try:
        pickle.dumps(formulation)
    except Exception as exc:  # noqa: BLE001 - any pickling failure is reported the same way
        for b in formulation.blocks:
            try:
                pickle.dumps(b)
            except Exception as exc_b:  # noqa: BLE001
                raise InputError(f"{why} needs a picklable formulation: block {b.name!r} "
                                 f"({type(b).__name__}) does not pickle ({exc_b})") from exc_b
        raise InputError(f"{why} needs a picklable formulation ({exc})") from exc


def run_executor(workers: int = 1, executor: Executor | None = None) -> Executor | None:
    """The executor of a strategy's ``workers``/``executor`` arguments: ``executor`` itself, a
    :class:`~crident.executor.LocalPool` of ``workers`` processes (``fork`` where the platform has it, so that
    the workers inherit the model) for ``workers > 1``, else ``None`` (the starts run in this process).

    Raises
    ------
    InputError
        ``workers`` not an integer >= 1, ``executor`` not an Executor, or both given (``workers > 1``).
    """
    workers = _check_int("workers", workers, 1)
    if executor is not None:
        check_executor(executor)
        if workers != 1:
            raise InputError(f"workers: give either workers or executor, not both (workers={workers}, "
                             f"executor={executor!r})")
        return executor
    if workers == 1:
        return None
    return LocalPool(workers, start_method=_pool_context().get_start_method())


# ------------------------------------------------------------------------------ multistart
def multistart(
    formulation: Formulation,
    solver: str = "auto",
    starts: int = 1,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
    x0: Values | Sequence[Values] | None = None,
    tol: float = 1e-6,
    progress: bool = False,
    workers: int = 1,
    keep: int = 0,
    executor: Executor | None = None,
) -> Result:
    """Solve from several seeded starts and return the best verified design.

    Parameters are those of :func:`crident.solvers.solve` (which calls this).  The start points are
    drawn in this process (:func:`start_points`); with ``workers > 1`` (a local process pool) or an
    ``executor`` (:class:`~crident.executor.Serial`, :class:`~crident.executor.LocalPool`,
    :class:`~crident.executor.DaskExecutor`) the single solves run as the executor's tasks, one BLAS thread
    each (each worker unpickles and compiles the model once), and every solution is verified here in start
    order, so the Result is the same, to the last bit, for every executor and worker count.  Where the pool's
    processes fork (Linux, ``workers > 1``) the workers inherit the formulation; elsewhere (a spawned pool,
    Dask) it is pickled to them, so every block must pickle (:func:`check_picklable`; a
    :class:`~crident.formulations.Recursion` whose ``f`` is a closure or lambda does not).

    Returns
    -------
    Result
        The feasible start of lowest objective, else the one of smallest violation; ``starts`` has
        one record per start, ``alternatives`` the ``keep`` best starts' values.

    Raises
    ------
    crident.interrupt.Interrupted
        On Ctrl-C (SIGINT), at once (a start's solve is dropped, never returned: a backend may return an
        interrupted solve as an ordinary failure).  Its ``partial`` is the Result of the starts completed
        before it (``partial=True``, ``interrupted`` naming what was stopped), or ``None`` if none was.
        On a local pool the workers ignore SIGINT and are terminated
        (:func:`crident.interrupt.process_pool`); on Dask the pending tasks are cancelled.
    """
    with formulation.pinned():  # one fingerprint for the whole run (the model does not change during it)
        return _multistart(formulation, solver, starts, seed, options, x0, tol, progress, workers, keep, executor)


def _multistart(formulation: Formulation, solver: str, starts: int, seed: int | None, options: dict[str, Any] | None,
                x0: Values | Sequence[Values] | None, tol: float, progress: bool, workers: int, keep: int,
                executor: Executor | None = None) -> Result:
    t_all = time.perf_counter()
    starts = _check_int("starts", starts, 1)
    ex = run_executor(workers, executor)
    keep = _check_int("keep", keep, 0)
    name, be = resolve(formulation, solver)
    opts = dict(options or {})
    if getattr(be, "takes_starts", True) or x0 is not None:  # given starts are checked and completed
        points = start_points(formulation, starts, seed, x0)
    else:  # a closed form ignores its start: none is drawn (the same solution from every start)
        points = [{} for _ in range(starts)]
    raws: list[RawSolution | None] = [None] * len(points)
    n = len(points)
    if ex is not None and n > 1 and ex.kind != "serial":
        check = ex.kind != "pool" or getattr(ex, "start_method", "spawn") != "fork"
        if check:  # refused before any start runs, naming the block
            check_picklable(formulation, "workers > 1" if executor is None else f"a multistart on {ex!r}")
    many = ex is not None and ex.workers > 1 and n > 1
    bar = _progress_bar(progress, n, f"{name} starts" + (f" ({ex.workers} workers)" if many else ""))
    # the guard is a no-op under the CLI's guard; a library caller gets one too, except for one start of a
    # backend that makes no native solve (a closed form of a few numpy calls: Ctrl-C raises KeyboardInterrupt
    # there as anywhere in Python, and the signal handlers would cost more than the solve)
    native = getattr(be, "native_solves", True)
    guarded = native or n > 1 or ex is not None
    with (interrupt.guard(watchdog=native) if guarded else contextlib.nullcontext()), \
            interrupt.activity(f"{name} multistart of {n} start(s)"):
        try:
            if ex is None or n == 1:
                for i in range(n):
                    with interrupt.activity(f"{name} start {i + 1} of {n}"):
                        raw = be.solve_once(formulation, points[i], opts)
                        interrupt.after_solve(raw.message)  # CasADi returns an interrupted solve as a failure
                    raws[i] = raw  # only starts that ran undisturbed
                    _advance(bar, raw)
            else:
                _run_on(ex, formulation, name, opts, points, raws, bar)
        except interrupt.Interrupted as exc:
            _close_bar(bar, interrupted=True)
            done = [i for i, r in enumerate(raws) if r is not None]
            if exc.partial is None and done:
                part = _multistart_result(formulation, name, [(i, raws[i]) for i in done], tol, t_all, keep)
                exc.partial = dataclasses.replace(part, partial=True, interrupted=exc.what)
            raise
        finally:
            _WORKER.clear()
    _close_bar(bar)
    return _multistart_result(formulation, name, list(enumerate(raws)), tol, t_all, keep)


class _Borrowed:
    """A caller's progress bar lent to a strategy: advanced per start, closed by its owner."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar
        self.leave = True

    @property
    def iterations(self) -> int:
        return int(getattr(self.bar, "iterations", 0))

    @iterations.setter
    def iterations(self, value: int) -> None:
        self.bar.iterations = value

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        return None  # the owner's postfix (what runs now) stays

    def update(self, n: int = 1) -> None:
        self.bar.update(n)

    def close(self) -> None:
        return None


def _progress_bar(progress: Any, total: int, desc: str) -> Any:
    """``None`` (no bar), a new tqdm bar over ``total`` starts (``progress=True``), or the caller's own bar
    (``progress`` a tqdm-like object with ``update``), advanced per start but never closed here."""
    if progress is None or progress is False:
        return None
    if progress is not True and hasattr(progress, "update"):
        return _Borrowed(progress)
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="start")
    bar.iterations = 0  # the backend's iterations so far, shown beside the starts (tqdm shows the time left)
    return bar


def _advance(bar: Any, raw: RawSolution | None = None) -> None:
    if bar is not None:
        if raw is not None and raw.iterations:
            bar.iterations = getattr(bar, "iterations", 0) + int(raw.iterations)
            bar.set_postfix_str(f"{bar.iterations} iterations", refresh=False)
        bar.update(1)


def _close_bar(bar: Any, interrupted: bool = False) -> None:
    """Close a progress bar; an interrupted one is erased (the one line saying what was stopped follows)."""
    if bar is not None:
        if interrupted:
            bar.leave = False
        bar.close()


def _run_on(ex: Executor, formulation: Formulation, name: str, opts: dict[str, Any], points: list[Values],
            raws: list[RawSolution | None], bar: Any) -> None:
    """The starts as tasks of ``ex`` (a local pool's workers ignore SIGINT, :func:`crident.interrupt.process_pool`);
    fills ``raws`` as starts complete, so that an interrupt leaves the completed ones in it."""
    source: Any
    if ex.kind == "serial":  # this process: the objects themselves
        source = (formulation, name, opts)
    elif ex.kind == "pool" and getattr(ex, "start_method", None) == "fork":  # the workers inherit the model
        _WORKER.update(formulation=formulation, name=name, options=opts)
        source = None
    else:
        source = pickle.dumps((formulation, name, opts))
    n = len(points)

    def collect(_k: int, result: tuple[int, RawSolution]) -> None:
        i, raw = result
        with interrupt.activity(f"{name} start {i + 1} of {n}"):
            interrupt.after_solve(raw.message)
        raws[i] = raw
        _advance(bar, raw)

    ex.map(_run_start, [(source, i, points[i]) for i in range(n)], desc=f"{name} starts", on_result=collect)


def _multistart_result(formulation: Formulation, name: str, done: list[tuple[int, RawSolution | None]],
                       tol: float, t_all: float, keep: int) -> Result:
    """The verified Result of the (completed) starts ``done``: ``(start index, raw solution)`` pairs."""
    records: list[tuple[RawSolution, Evaluation]] = []
    index: list[int] = []
    for i, raw in done:
        if raw is None:
            raise RuntimeError(f"start {i} did not run")  # internal: every start of a finished run ran
        records.append((raw, formulation.recompute(raw.values)))  # verified as exported (lifted samples recomputed)
        index.append(i)
    order = rank(records, tol)
    raw, ev = records[order[0]]
    return make_result(
        formulation, name, raw, ev, tol,
        starts=[start_record(i, r, e, tol) for i, (r, e) in zip(index, records, strict=True)],
        seconds=time.perf_counter() - t_all,
        compile_seconds=float(sum(r.compile_seconds for r, _ in records)),
        alternatives=[(records[i][1].objective, records[i][1].values) for i in order[:keep]],
    )


def best_of(results: Sequence[Result]) -> Result:
    """The feasible result of lowest objective, else the one of smallest violation."""
    if not results:
        raise InputError("best_of needs at least one result")
    feas = [r for r in results if r.feasible]
    return min(feas, key=lambda r: r.objective) if feas else min(results, key=lambda r: (r.max_residual, r.objective))


def _stage(stage: str, r: Result, **extra: Any) -> dict[str, Any]:
    return {"stage": stage, "solver": r.solver, "objective": r.objective, "feasible": r.feasible,
            "max_residual": r.max_residual, "starts": len(r.starts), "seconds": r.seconds,
            "compile_seconds": r.compile_seconds, **extra}


def _finish(best: Result, history: list[dict[str, Any]], t0: float) -> Result:
    return dataclasses.replace(best, history=history, seconds=time.perf_counter() - t0)


def _interrupted_stages(exc: interrupt.Interrupted, results: list[Result], history: list[dict[str, Any]],
                        t0: float) -> None:
    """Attach to ``exc`` the best of the stages completed before it and of the interrupted stage's completed
    starts (``exc.partial``), marked partial; ``None`` when nothing of the model itself completed."""
    done = [*results, *([exc.partial] if isinstance(exc.partial, Result) else [])]
    if not done:
        exc.partial = None
        return
    best = _finish(best_of(done), history, t0)
    exc.partial = dataclasses.replace(best, partial=True, interrupted=exc.what)


# ------------------------------------------------------------------------------ relaxed, then constrained
def without_limits(formulation: Formulation) -> Formulation:
    """The same model without its limit blocks (and without lifting, as a limit-free model is built
    by default): its optimum is a lower bound of the constrained one (up to the search)."""
    return Formulation(formulation.signal, formulation.outputs, formulation.objective,
                       name=f"{formulation.name} without limits")


def relaxed_then_constrained(
    formulation: Formulation,
    relaxed_solver: str = "auto",
    relaxed_starts: int = 200,
    keep: int = 10,
    solvers: Sequence[tuple[str, int]] = (("ipopt", 10),),
    random_starts: int = 0,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
    relaxed_options: dict[str, Any] | None = None,
    relaxed_x0: Sequence[Values] | None = None,
    carry: Sequence[str] | None = None,
    tol: float = 1e-6,
    workers: int = 1,
    executor: Executor | None = None,
    progress: Any = False,
) -> Result:
    """Solve the limit-free model from many starts, then the full model from its best designs.

    Parameters
    ----------
    formulation : Formulation
        The constrained model.
    relaxed_solver : str
        Backend of the limit-free model (:func:`without_limits`); ``"auto"`` picks Pólya for min CF.
    relaxed_starts : int
        Seeded starts of the relaxed stage (``seed``).
    keep : int
        How many of the best relaxed designs are kept as constrained starts.
    solvers : sequence of (str, int)
        Constrained backends and, for each, from how many of the kept designs it starts (best first),
        e.g. ``(("ipopt", 10), ("polya-ipopt", 10))``.
    random_starts : int
        Further seeded random starts of the first constrained backend (0: none).
    seed : int or None
        Seed of every stage.
    options, relaxed_options : dict, optional
        Backend options of the constrained and relaxed stages.
    relaxed_x0 : sequence of dict, optional
        Explicit start points of the relaxed stage (instead of the first seeded ones).
    carry : sequence of str, optional
        The variables a relaxed design hands to a constrained start (default: the signal block's
        variables, e.g. ``u.phase``; the others start from their initialisers, lifted samples are
        recomputed).
    tol : float
        Feasibility tolerance.
    workers : int
        Process-pool size of every multistart.
    executor : Executor, optional
        Where every multistart runs its starts (instead of ``workers``; see :func:`multistart`).
    progress : bool or tqdm bar
        ``True``: a bar per multistart; a caller's bar: advanced by one per start of every stage.

    Returns
    -------
    Result
        The best verified constrained design; ``history[0]`` is the relaxed stage (its ``objective`` is
        the lowest limit-free objective found), then one entry per constrained stage.
    """
    t0 = time.perf_counter()
    keep = _check_int("keep", keep, 1)
    random_starts = _check_int("random_starts", random_starts, 0)
    if not solvers:
        raise InputError("solvers must name at least one (backend, starts) pair")
    relaxed = without_limits(formulation)
    try:
        rr = multistart(relaxed, relaxed_solver, starts=relaxed_starts, seed=seed, options=relaxed_options,
                        x0=relaxed_x0, tol=tol, workers=workers, keep=keep, executor=executor,
                        progress=progress)
    except interrupt.Interrupted as exc:
        exc.partial = None  # a design of the model without its limits is no design of this one
        raise
    history = [_stage("relaxed", rr, relaxed_objectives=[o for o, _ in rr.alternatives])]
    prefix = f"{formulation.signal.name}."
    names = set(carry) if carry is not None else {k for k in formulation.variable_specs() if k.startswith(prefix)}
    x0s = [{k: v for k, v in vals.items() if k in names} for _, vals in rr.alternatives]
    results: list[Result] = []
    try:
        for name, n in solvers:
            n = _check_int(f"solvers[{name!r}] count", n, 0)
            if n == 0 or not x0s:
                continue
            r = multistart(formulation, name, starts=1, seed=seed, options=options, x0=x0s[:n], tol=tol,
                           workers=workers, executor=executor, progress=progress)
            results.append(r)
            history.append(_stage("constrained", r, from_relaxed=min(n, len(x0s))))
        if random_starts:
            r = multistart(formulation, solvers[0][0], starts=random_starts, seed=seed, options=options, tol=tol,
                           workers=workers, executor=executor, progress=progress)
            results.append(r)
            history.append(_stage("random", r))
    except interrupt.Interrupted as exc:
        _interrupted_stages(exc, results, history, t0)
        raise
    if not results:
        raise InputError("no constrained solve was asked for (every count in solvers is 0 and random_starts=0)")
    return _finish(best_of(results), history, t0)


# ------------------------------------------------------------------------------ continuation on the limits
def scale_limit(block: Block, factor: float) -> Block:
    """A copy of a limit block with every bound multiplied by ``factor`` (which widens limits that
    contain zero: move limits, symmetric amplitude limits).  A block type other than
    :class:`AmplitudeLimit` and :class:`MoveLimit` must provide ``scaled(factor)``."""
    if hasattr(block, "scaled"):
        return block.scaled(factor)  # type: ignore[no-any-return, attr-defined]

    def mul(v: Any) -> Any:
        return None if v is None else (np.asarray(v, dtype=float) * factor).tolist()

    if isinstance(block, AmplitudeLimit):
        return dataclasses.replace(block, max_abs=mul(block.max_abs), lower=mul(block.lower), upper=mul(block.upper))
    if isinstance(block, MoveLimit):
        return dataclasses.replace(block, max_move=mul(block.max_move))
    raise InputError(f"continuation cannot scale limit block {block.name!r} ({type(block).__name__}): give it a "
                     "scaled(factor) method")


def scaled_limits(formulation: Formulation, factor: float) -> Formulation:
    """``formulation`` with every limit block scaled by ``factor`` (:func:`scale_limit`); the same
    signal, predictor, objective and extra blocks."""
    return Formulation(formulation.signal, formulation.outputs, formulation.objective,
                       [scale_limit(b, factor) for b in formulation.limits], formulation.extra,
                       name=f"{formulation.name} [limits x{factor:g}]", lift=formulation.lift)


def continuation(
    formulation: Formulation,
    factors: Sequence[float] = (1.3, 1.15, 1.05, 1.0),
    solver: str = "ipopt",
    starts: int = 1,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
    warm_options: dict[str, Any] | None = None,
    x0: Values | Sequence[Values] | None = None,
    tol: float = 1e-6,
    workers: int = 1,
    executor: Executor | None = None,
) -> Result:
    """A homotopy on the limits: solve with the limits scaled by ``s_1 > ... > s_k = 1``, each stage
    warm-started from the previous stage's design.

    Parameters
    ----------
    formulation : Formulation
        The model (its limit blocks are scaled; see :func:`scale_limit`).
    factors : sequence of float
        Strictly decreasing factors >= 1; a last factor 1 is appended when missing.
    solver : str
        Backend of every stage.
    starts, seed, x0 : see :func:`multistart`
        The starts of the first stage.
    options : dict, optional
        Backend options of the first stage.
    warm_options : dict, optional
        Backend options of the later (warm-started) stages (default: ``options``).
    tol, workers, executor : see :func:`multistart`
        (the first stage's starts run on them).

    Returns
    -------
    Result
        The verified design of the last stage (the original model); ``history`` has one entry per
        factor.
    """
    t0 = time.perf_counter()
    fs = [float(f) for f in factors]
    decreasing = all(b < a for a, b in zip(fs, fs[1:], strict=False))
    if not fs or any(not np.isfinite(f) or f < 1.0 for f in fs) or not decreasing:
        raise InputError(f"factors must be a strictly decreasing sequence of numbers >= 1, got {list(factors)!r}")
    if fs[-1] != 1.0:
        fs.append(1.0)
    history: list[dict[str, Any]] = []
    r: Result | None = None
    for k, s in enumerate(fs):
        fk = formulation if s == 1.0 else scaled_limits(formulation, s)
        try:
            if r is None:
                r = multistart(fk, solver, starts=starts, seed=seed, options=options, x0=x0, tol=tol,
                               workers=workers, executor=executor)
            else:
                r = multistart(fk, solver, starts=1, seed=seed, x0=r.values, tol=tol,
                               options=options if warm_options is None else warm_options)
        except interrupt.Interrupted as exc:
            if fk is not formulation:  # a design of the widened limits is no design of the model
                exc.partial = None
            raise
        history.append(_stage("limits", r, factor=s, index=k))
    if r is None:
        raise InputError("continuation needs at least one factor")
    return _finish(r, history, t0)


# ------------------------------------------------------------------------------ iterative reweighting
def reweighted(
    formulation: Formulation,
    update: Callable[[Formulation, Result], float],
    solver: str = "auto",
    tol: float = 1e-8,
    max_iter: int = 50,
    starts: int = 1,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
    x0: Values | None = None,
    feasibility_tol: float = 1e-6,
) -> Result:
    """Iterative reweighting: solve, let ``update`` change the model's weights, solve again from the
    last design, until ``update`` reports a change of at most ``tol``.

    Parameters
    ----------
    formulation : Formulation
        The model; ``update`` mutates one of its blocks (a weight parameter).  The block's
        ``describe()`` must show the weights, so that the formulation's fingerprint changes and the
        backend compiles the new model (:mod:`crident.solvers.cache`).
    update : callable
        ``update(formulation, result) -> change``: sets the new weights from the design just found
        and returns the size of the change (for example the largest relative change of a weight).
    solver : str
        Backend of every solve.
    tol : float
        Stop when the change is at most ``tol``.
    max_iter : int
        At most this many solves.
    starts, seed, x0, options : see :func:`multistart`
        The first solve's starts; later solves start from the previous design.
    feasibility_tol : float
        Feasibility tolerance of the verification.

    Returns
    -------
    Result
        The last solve's verified design (for the weights it was solved with); ``history`` has one
        entry per solve with the change the update reported and ``converged`` on the last.
    """
    t0 = time.perf_counter()
    max_iter = _check_int("max_iter", max_iter, 1)
    if not (np.isfinite(tol) and tol >= 0):
        raise InputError(f"tol must be a finite number >= 0, got {tol!r}")
    history: list[dict[str, Any]] = []
    r: Result | None = None
    for k in range(max_iter):
        if r is None:
            r = multistart(formulation, solver, starts=starts, seed=seed, options=options, x0=x0, tol=feasibility_tol)
        else:
            r = multistart(formulation, solver, starts=1, seed=seed, options=options, x0=r.values,
                           tol=feasibility_tol)
        change = float(update(formulation, r))
        if not np.isfinite(change):
            raise InputError(f"the reweighting update returned a change of {change!r} (it must be finite)")
        done = change <= tol
        history.append(_stage("reweight", r, iteration=k, change=change, converged=done))
        if done:
            break
    if r is None:
        raise InputError("reweighted needs max_iter >= 1")
    return _finish(r, history, t0)


# ------------------------------------------------------------------------------ Pólya, then an Ipopt polish
def _polya_start(task: tuple[Any, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """One Pólya start of :func:`best_polya_phases`: ``(layout, start phases)`` -> ``(crest factors, phases)``."""
    from crident.solvers.polya import polya_min_cf

    layout, phases0 = task
    r = polya_min_cf(layout, phases0=phases0)
    return np.asarray(r.cf), np.asarray(r.phases)


def best_polya_phases(formulation: Formulation, starts: int = 50, seed: int | None = 0, progress: Any = False,
                      executor: Executor | None = None) -> Values:
    """The best phases of Pólya's min-CF continuation over seeded starts, per independent channel group.

    Start ``i`` is the model's initial point drawn from ``SeedSequence(seed).spawn(starts)[i]`` (its
    ``<signal>.phase``); each start runs :func:`crident.solvers.polya.polya_min_cf` on the multisine's layout.
    Channels that share no line (:func:`crident.solvers.polya.channel_components`) are independent: each group
    keeps the phases of its lines from the start where the group's largest crest factor was lowest.  The starts
    run in this process or as the tasks of ``executor`` (the same phases on every executor); ``progress`` is
    ``True`` for a bar over them, or a caller's bar advanced by one per start.

    Returns
    -------
    dict
        ``{"<signal>.phase": (n_lines,)}``, a start for :func:`crident.solvers.solve`.

    Raises
    ------
    InputError
        A model whose signal is not a :class:`~crident.formulations.Multisine`, or ``starts < 1``.
    """
    from crident.solvers.polya import channel_components, polya_min_cf

    starts = _check_int("starts", starts, 1)
    sig = formulation.signal
    if not isinstance(sig, Multisine):
        raise InputError(f"best_polya_phases needs a Multisine signal, got {type(sig).__name__}")
    L = sig.layout
    comps = channel_components(L)
    best_cf = {c: np.inf for c in comps}
    phases = np.zeros(L.n_lines)
    A = L.amplitude_matrix()
    bar = _progress_bar(progress, starts, "polya starts")
    p0 = [formulation.initial_point(np.random.default_rng(ss))[f"{sig.name}.phase"]
          for ss in np.random.SeedSequence(seed).spawn(starts)]
    try:
        if executor is None:
            runs = []
            for x in p0:
                r = polya_min_cf(L, phases0=x)
                runs.append((np.asarray(r.cf), np.asarray(r.phases)))
                _advance(bar)
        else:
            with interrupt.guard(), interrupt.activity(f"polya starts ({starts})"):
                runs = check_executor(executor).map(_polya_start, [(L, x) for x in p0], desc="polya starts",
                                                    on_result=lambda _i, _r: _advance(bar))
    except BaseException:
        _close_bar(bar, interrupted=True)
        raise
    _close_bar(bar)
    for cfs, ph in runs:  # in start order: the first start of lowest crest factor wins each group
        for comp in comps:
            cf = float(np.max(cfs[list(comp)]))
            if cf < best_cf[comp]:
                best_cf[comp] = cf
                on = np.flatnonzero(np.any(A[:, list(comp)] != 0, axis=1))
                phases[on] = ph[on]
    return {f"{sig.name}.phase": phases}


def polya_then_polish(formulation: Formulation, starts: int = 50, seed: int | None = 0, polish: bool = True,
                      polish_options: dict[str, Any] | None = None, progress: Any = False,
                      executor: Executor | None = None) -> Result:
    """A min-CF design on a multisine: Pólya from seeded starts, then an Ipopt polish.

    The phases of :func:`best_polya_phases` are verified through the registry (one ``polya`` solve of a single
    pass from them); with ``polish``, ``ipopt`` solves the model's exact epigraph form from there and its result
    is kept only when it is feasible and lower.

    Parameters
    ----------
    formulation : Formulation
        A model the ``polya`` backend accepts (a min-max crest-factor objective of a multisine, no limits).
    starts, seed : int
        Pólya's seeded starts (:func:`best_polya_phases`).
    polish : bool
        Polish with Ipopt (default).
    polish_options : dict, optional
        Ipopt's options (default :data:`crident.solvers.WARM_START_OPTIONS`).
    progress : bool or tqdm bar
        A caller's bar is advanced by one per Pólya start, for the verification and for the polish
        (``starts + 1 + polish`` in all); ``True``: a bar over the Pólya starts.
    executor : Executor, optional
        Where the Pólya starts run (default: this process); the design is the same on every executor.

    Returns
    -------
    Result
        The verified design: Ipopt's when it polished to a feasible lower crest factor, else Pólya's.
    """
    from crident.solvers.ipopt import WARM_START_OPTIONS

    x0 = best_polya_phases(formulation, starts, seed, progress=progress, executor=executor)
    lent = progress if progress is not True and hasattr(progress, "update") else None
    best = solve(formulation, "polya", starts=1, seed=seed, x0=x0, options={"schedule": (1024,), "max_iter": 1},
                 progress=lent if lent is not None else False)
    if polish:
        pol = solve(formulation, "ipopt", starts=1, seed=seed, x0=best.values,
                    options=WARM_START_OPTIONS if polish_options is None else polish_options,
                    progress=lent if lent is not None else False)
        if pol.feasible and pol.objective < best.objective:
            return pol
    return best


# ------------------------------------------------------------------------------ monotone sweep
@dataclasses.dataclass
class SweepPoint:
    """One point of :func:`monotone_sweep`.

    Attributes
    ----------
    result : Result
        The point's verified design for its own model: the warm-started solve's, or the kept start's.
    kept_start : bool
        The solve ended above its start (or not ok) and the previous design, verified against this model, was
        kept instead.
    solver_status : str
        The status of the point's own solve (kept beside ``result.status`` when the start was kept).
    warm_start : bool
        The solve started from the previous point's design (False for the first point, and for a point after
        points that were all infeasible: those start from ``x0``/``starts`` again).
    seconds : float
        Wall time of the point (solve and verification).
    """

    result: Result
    kept_start: bool
    solver_status: str
    warm_start: bool
    seconds: float


def verified_start(formulation: Formulation, previous: Result, solve_result: Result, tol: float = 1e-6) -> Result:
    """The design ``previous`` (of another model) as a verified :class:`Result` of ``formulation``: its
    independent values evaluated with numpy in this model (lifted signals recomputed, every residual checked to
    ``tol``); its status is ``previous``'s (the design's own convergence), its message names the ``solve_result``
    it replaces."""
    lifted = formulation.lifted()
    ev = formulation.evaluate({k: np.asarray(v, dtype=float) for k, v in previous.values.items() if k not in lifted})
    raw = RawSolution(values=ev.values, status=previous.status, iterations=0, seconds=0.0,
                      message=f"kept the warm start: the warm-started solve ended {solve_result.status} at "
                              f"t = {solve_result.objective:.6g}")
    return make_result(formulation, solve_result.solver, raw, ev, tol, starts=[], seconds=0.0)


def monotone_sweep(
    formulations: Iterable[Formulation],
    solver: str = "ipopt",
    *,
    starts: int = 1,
    seed: int | None = 0,
    x0: Values | Sequence[Values] | Callable[[Formulation], Values | Sequence[Values]] | None = None,
    options: dict[str, Any] | None = None,
    warm_options: dict[str, Any] | None = None,
    tol: float = 1e-6,
    progress: bool = False,
) -> list[SweepPoint]:
    """Solve a sequence of ever looser models, each warm-started from the design before it, with an objective
    that never increases along the sequence.

    The models are normally one design under a bound that loosens step by step (a crest-factor bound from tight
    to none: the front between the bound and the objective).  The first model is solved from ``starts`` seeded
    starts (and ``x0``); every later one from the last feasible design, which the looser model admits.  A
    local solver can still end above its start: when the warm-started solve is not
    :attr:`~crident.solvers.Result.ok` or its objective exceeds the previous point's by more than ``tol``, the
    previous design is verified against the new model (:func:`verified_start`) and, when it is ok there and
    no worse, kept (``kept_start``).  So the objective does not increase from one point to the next (to
    ``tol``) as long as each model admits the design before it.

    Parameters
    ----------
    formulations : iterable of Formulation
        The models in order, tightest first (built lazily when a generator).
    solver : str
        Backend of every solve.
    starts, seed : int
        Seeded starts of the first solve (and of a solve after only infeasible points); ``seed`` also seeds any
        variable a warm start does not name.
    x0 : dict, sequence of dict, or callable, optional
        Explicit first start(s), or ``x0(formulation)`` giving them for the model to be started cold (e.g.
        :func:`crident.formulations.weyl_start_points` of that model).
    options : dict, optional
        Backend options of every solve.
    warm_options : dict, optional
        Backend options of the warm-started solves (default: ``options``), as :func:`continuation`'s.
    tol : float
        Feasibility tolerance of the verification and the slack of the monotone objective, ``> 0``.
    progress : bool
        A tqdm bar over the points.

    Returns
    -------
    list of SweepPoint
        One per model, in order.

    Raises
    ------
    InputError
        ``tol`` not finite and > 0, or no model.
    """
    tol = require_finite("tol", tol, positive=True)
    forms = list(formulations) if not isinstance(formulations, Sequence) else formulations
    if not forms:
        raise InputError("monotone_sweep needs at least one formulation")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(forms), desc=f"{solver} sweep", unit="point")
    out: list[SweepPoint] = []
    prev: Result | None = None
    try:
        for f in forms:
            t0 = time.perf_counter()
            if prev is None:
                start = x0(f) if callable(x0) else x0
                res = solve(f, solver, starts=starts, seed=seed, x0=start, options=options, tol=tol)
            else:
                names = f.variable_specs()  # a looser model may lack a variable of the one before
                warm = {k: np.asarray(v, dtype=float) for k, v in prev.values.items() if k in names}
                res = solve(f, solver, seed=seed, x0=warm, options=options if warm_options is None else warm_options,
                            tol=tol)
            kept = False
            solver_status = res.status
            if prev is not None and (not res.ok or res.objective > prev.objective + tol):
                start_res = verified_start(f, prev, res, tol)
                if start_res.ok and start_res.objective <= prev.objective + tol:
                    res, kept = start_res, True
            out.append(SweepPoint(res, kept, solver_status, prev is not None, time.perf_counter() - t0))
            if res.feasible:
                prev = res
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


SCREEN_DEFAULTS: dict[str, Any] = {"p_schedule": (8, 16), "inner_maxiter": 40, "max_outer": 2, "polish": "none",
                                   "feasibility_tol": 1e-3}
"""The ``reduced-al`` options of a screening run (:func:`screened_multistart`)."""


_SPACES: dict[int, Any] = {}  # a worker's reduced space of the model it screens (by the model object's id)


def _screen_start(task: tuple[Any, int, np.ndarray, dict[str, Any]]) -> tuple[np.ndarray, float, float]:
    """One screened start: ``(model source, index, start theta, reduced-al options)`` -> ``(theta, F, v)``, ``F``
    the exact min-max objective and ``v`` the largest limit violation relative to its bound (``inf`` both for a
    run that ended in non-finite values)."""
    from crident.solvers.reduced import ReducedSpace
    from crident.solvers.reduced_al import reduced_al

    source, _i, theta0, sopts = task
    formulation = _model_of(source)[0]
    key = id(formulation)
    if key not in _SPACES:
        _SPACES.clear()
        sp = ReducedSpace(formulation)
        scales = [max(float(np.max(np.abs(r.bound))) if r.bound.size else 0.0, 1e-300) for r in sp.limits]
        _SPACES[key] = (formulation, sp, scales)  # the model is held, so its id is not reused while cached
    _f, space, scales = _SPACES[key]
    th, _status, _st = reduced_al(space, theta0, sopts)
    F = space.objective(th) if np.all(np.isfinite(th)) else np.inf
    rows = space.limit_rows(th) if np.isfinite(F) else {}
    v = max((float(np.max(g, initial=0.0)) / sc for g, sc in zip(rows.values(), scales, strict=True)),
            default=0.0) if np.isfinite(F) else np.inf
    return th, float(F), float(v)


def _solve_job(job: tuple[Formulation, str, Values, dict[str, Any] | None, float]) -> Result:
    formulation, solver, x0, options, tol = job
    import warnings

    with warnings.catch_warnings():  # a worker's warning would not reach the caller; its Result says the same
        warnings.simplefilter("ignore")
        r = solve(formulation, solver=solver, x0=x0, starts=1, options=options, tol=tol)
    return dataclasses.replace(r, stats={k: v for k, v in r.stats.items() if k != "model"})


def _solve_jobs(ex: Executor | None, jobs: list[Any], bar: Any, what: str) -> list[Result]:
    """One-start solves (``(formulation, solver, x0, options, tol)``), in this process or as tasks of ``ex``."""
    if ex is None:
        out = []
        for job in jobs:
            formulation, solver, x0, options, tol = job
            out.append(solve(formulation, solver=solver, x0=x0, starts=1, options=options, tol=tol))
            _advance(bar)
        return out
    with interrupt.guard(), interrupt.activity(f"{what} of {len(jobs)} design(s)"):
        return ex.map(_solve_job, jobs, desc=what, on_result=lambda _i, r: _advance(bar))


def screened_multistart(
    formulation: Formulation,
    starts: int = 100,
    seed: int | None = 0,
    polish: int = 5,
    solver: str = "reduced-sqp",
    options: dict[str, Any] | None = None,
    screen_options: dict[str, Any] | None = None,
    penalty: float = 10.0,
    ipopt_polish: int = 0,
    tol: float = 1e-6,
    progress: Any = False,
    workers: int = 1,
    executor: Executor | None = None,
) -> Result:
    """Screen many starts cheaply in the reduced space, polish the best few.

    1. ``starts`` seeded starts (:func:`start_points`: start ``i`` from ``SeedSequence(seed).spawn(starts)[i]``);
    2. each screened by :func:`crident.solvers.reduced_al.reduced_al` with ``screen_options`` over
       :data:`SCREEN_DEFAULTS` (a short lp continuation under the augmented Lagrangian, no polish), scored by
       ``F + penalty * v`` (``F`` the exact min-max objective, ``v`` the largest limit violation relative to its
       bound) -- tens of milliseconds a start, nothing compiled;
    3. the ``polish`` best screened points solved by ``solver`` (default ``reduced-sqp``, with ``options``)
       through the registry, each verified; with ``ipopt_polish > 0`` the best that many of those polished once
       more by Ipopt from their designs;
    4. the feasible polished design of lowest objective wins (:func:`best_of`).

    Parameters
    ----------
    formulation : Formulation
        A model the reduced space covers (:class:`crident.solvers.reduced.ReducedSpace`; a min-max objective).
    starts : int
        Screened starts (>= 1).
    seed : int or None
        Seed of the starts.
    polish : int
        Screened points polished (>= 1, at most ``starts``).
    solver : str
        Backend of the polish.
    options, screen_options : dict, optional
        The polish backend's options; the screening's ``reduced-al`` options.
    penalty : float
        Weight of the relative violation in the screening score (> 0).
    ipopt_polish : int
        How many of the polished designs Ipopt polishes again (>= 0).
    tol : float
        Feasibility tolerance of the verification.
    progress : bool or tqdm bar
        A tqdm bar over the screened starts and the polishes (or the caller's bar, advanced by one for each).
    workers, executor : see :func:`multistart`
        Where the screened starts and the polishes run (default: this process).  The Result is the same, to the
        last bit, for every executor and worker count.

    Returns
    -------
    Result
        The best polished design; ``history[0]`` is the screening stage (``scores`` and ``objectives`` of every
        start in start order, ``violations``, ``seconds``, the indices ``polished``), then one stage per polish.

    Raises
    ------
    InputError
        For an argument out of range or a model the reduced space does not cover (naming the block).
    """
    from crident.solvers.reduced import ReducedSpace
    from crident.solvers.reduced_al import check_reduced_al_options

    starts = _check_int("starts", starts, 1)
    polish = require_int("polish", polish, 1, starts)
    ipopt_polish = require_int("ipopt_polish", ipopt_polish, 0, polish)
    penalty = require_finite("penalty", penalty, positive=True)
    sopts = check_reduced_al_options({**SCREEN_DEFAULTS, **dict(screen_options or {})})
    ex = run_executor(workers, executor)
    t0 = time.perf_counter()
    space = ReducedSpace(formulation)
    points = start_points(formulation, starts, seed)
    if ex is not None and ex.kind != "serial":
        check_picklable(formulation, f"a screened multistart on {ex!r}")
    source: Any = (formulation, None, {}) if ex is None or ex.kind == "serial" else \
        pickle.dumps((formulation, None, {}))
    bar = _progress_bar(progress, starts + polish + ipopt_polish, "screening")
    screened: list[Any] = [None] * starts
    try:
        tasks = [(source, i, space.theta(pt), sopts) for i, pt in enumerate(points)]
        if ex is None:
            for t in tasks:
                interrupt.check("screened multistart")
                screened[t[1]] = _screen_start(t)
                _advance(bar)
        else:
            def collect(k: int, r: Any) -> None:
                screened[k] = r
                _advance(bar)

            with interrupt.guard(), interrupt.activity(f"screened multistart of {starts} start(s)"):
                ex.map(_screen_start, tasks, desc="screening", on_result=collect)
    except BaseException:
        _close_bar(bar, interrupted=True)
        raise
    thetas = [r[0] for r in screened]
    objs = [r[1] for r in screened]
    viols = [r[2] for r in screened]
    scores = [float(F + penalty * v) for F, v in zip(objs, viols, strict=True)]
    t_screen = time.perf_counter() - t0
    order = [int(i) for i in np.argsort(scores, kind="stable")[:polish]]
    history: list[dict[str, Any]] = [{"stage": "screen", "starts": starts, "scores": scores, "objectives": objs,
                                      "violations": viols, "seconds": t_screen, "polished": order}]
    results: list[Result] = []
    try:
        jobs = [(formulation, solver, space.values(thetas[i]), options, tol) for i in order]
        polished = _solve_jobs(ex, jobs, bar, "polish")
        for rank_, (i, r) in enumerate(zip(order, polished, strict=True)):
            results.append(r)
            history.append(_stage("polish", r, index=i, rank=rank_, screened=scores[i]))
        best = sorted([r for r in results if r.feasible], key=lambda r: r.objective)[:ipopt_polish]
        jobs = [(formulation, "ipopt", {space.phase_name: r.values.get(space.phase_name)}, None, tol) for r in best]
        for r, ri in zip(best, _solve_jobs(ex, jobs, bar, "ipopt polish"), strict=True):
            results.append(ri)
            history.append(_stage("ipopt-polish", ri, from_objective=r.objective))
    except interrupt.Interrupted as exc:
        _close_bar(bar, interrupted=True)
        _interrupted_stages(exc, results, history, t0)
        raise
    _close_bar(bar)
    return _finish(best_of(results), history, t0)


__all__ = [
    "SCREEN_DEFAULTS",
    "best_of",
    "best_polya_phases",
    "check_picklable",
    "continuation",
    "monotone_sweep",
    "multistart",
    "polya_then_polish",
    "relaxed_then_constrained",
    "reweighted",
    "scale_limit",
    "scaled_limits",
    "screened_multistart",
    "start_points",
    "SweepPoint",
    "verified_start",
    "without_limits",
]
