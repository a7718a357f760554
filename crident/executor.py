"""Executors: run independent tasks on this process, a local process pool or a Dask cluster.

An :class:`Executor` maps a module-level function over a list of tasks and returns the results **in task
order**, never in completion order, so that what is built from them does not depend on the executor, the
worker count or the machine load.  A task carries everything its result depends on (its seed included); the
workers run their numerical libraries on one thread (``OPENBLAS_NUM_THREADS = OMP_NUM_THREADS =
MKL_NUM_THREADS = 1``, :data:`THREAD_ENV`), so that a reduction's summation order, and with it the last bit of
a result, is the same in every worker.

* :class:`Serial` runs the tasks one after the other in this process;
* :class:`LocalPool` runs them on a ``concurrent.futures.ProcessPoolExecutor`` (through
  :func:`crident.interrupt.process_pool`: workers ignore SIGINT, Ctrl-C terminates them), started with
  with ``spawn`` so that every worker reads :data:`THREAD_ENV` when its libraries load (``fork`` when this
  process already runs with it);
* :class:`DaskExecutor` runs them on a Dask ``distributed`` cluster: a ``LocalCluster`` of worker processes
  (one thread each) that it starts and stops, or an existing scheduler at ``address``.  Dask is imported
  only when a :class:`DaskExecutor` is used (the ``dask`` extra: ``pip install crident[dask]``).

:func:`executor` makes one from the command-line choices (``--workers``, ``--dask``, ``--scheduler``).
:func:`sweep` is the reproductions' loop over seeds, cases and Pareto points: on the executor given, else the
ambient one of a :func:`using` block (how ``crident reproduce TABLE --workers N`` reaches them), else
:class:`Serial`.  The multistart strategies (:func:`crident.solvers.strategies.multistart`,
``screened_multistart``) take an ``executor=`` too.

Example::

    from crident.executor import LocalPool
    with LocalPool(2) as ex:
        squares = ex.map(pow, [(2, 2), (3, 2)])   # fn(*task) for a tuple task: [4, 9]

A task is passed to ``fn`` as ``fn(task)``; use :func:`star` to unpack a tuple (``ex.map(star(pow), tasks)``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, TypeVar, runtime_checkable

from crident.errors import InputError, require_finite, require_int

T = TypeVar("T")
R = TypeVar("R")

THREAD_ENV: dict[str, str] = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""The environment of every worker process: one BLAS/OpenMP thread (bitwise the same reductions everywhere)."""

KINDS = ("serial", "pool", "dask")
"""The executor kinds of :func:`executor`."""


@runtime_checkable
class Executor(Protocol):
    """What runs a list of independent tasks.

    Attributes
    ----------
    workers : int
        The number of tasks that may run at once.
    kind : str
        ``"serial"``, ``"pool"`` or ``"dask"``.
    """

    workers: int
    kind: str

    def map(self, fn: Callable[[Any], R], tasks: Sequence[Any], *, progress: bool = False,
            desc: str = "tasks", on_result: Callable[[int, Any], None] | None = None) -> list[R]:
        """``[fn(t) for t in tasks]``, computed by the executor's workers, in task order.

        Parameters
        ----------
        fn : callable
            A module-level function (it is pickled by reference to reach a worker process).
        tasks : sequence
            The tasks; each must be picklable.
        progress : bool, optional
            Show a progress bar (tqdm, on standard error) counting completed tasks.
        desc : str, optional
            The bar's label.
        on_result : callable, optional
            ``on_result(i, result)``, called in this process as each task completes (in completion order), before
            the next result is collected: a caller's own progress bar, or the results completed so far when a
            later task is interrupted.  What it raises stops the map like a task's exception.

        Returns
        -------
        list
            One result per task, ``result[i]`` of ``tasks[i]``.  The first task that raises stops the map and
            its exception propagates (the pending tasks are cancelled).
        """
        ...  # pragma: no cover - interface

    def __enter__(self) -> Executor: ...  # pragma: no cover - interface

    def __exit__(self, *exc: Any) -> None: ...  # pragma: no cover - interface


def star(fn: Callable[..., R]) -> Callable[[Sequence[Any]], R]:
    """``fn`` taking one tuple task and unpacking it: ``star(pow)((2, 3)) == 8`` (picklable)."""
    return _Star(fn)


class _Star:
    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn

    def __call__(self, task: Sequence[Any]) -> Any:
        return self.fn(*task)


def one_thread(fn: Callable[[Any], R]) -> Callable[[Any], R]:
    """``fn`` run with the BLAS and OpenMP thread pools of its process held at one thread (``threadpoolctl``),
    wherever it runs: in this process, a forked or spawned worker, or a Dask worker.  Threaded BLAS sums in
    another order, so this is what makes a task's numbers equal to the last bit for every executor."""
    return _OneThread(fn)


class _OneThread:
    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, task: Any) -> Any:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            return self.fn(task)


def _bar(progress: bool, total: int, desc: str) -> Any:
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="task", leave=False)


def _close(bar: Any) -> None:
    if bar is not None:
        bar.close()


@contextlib.contextmanager
def thread_env() -> Iterator[None]:
    """Set :data:`THREAD_ENV` in ``os.environ`` for the block (what spawned children inherit), then restore it."""
    old = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Serial:
    """Run the tasks one after the other in this process (``workers = 1``), with its BLAS and OpenMP pools held at
    one thread while they run (``threadpoolctl``), so that the numbers equal a pool worker's to the last bit."""

    kind = "serial"

    def __init__(self) -> None:
        self.workers = 1

    def __enter__(self) -> Serial:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def map(self, fn: Callable[[Any], R], tasks: Sequence[Any], *, progress: bool = False,
            desc: str = "tasks", on_result: Callable[[int, Any], None] | None = None) -> list[R]:
        """See :meth:`Executor.map`."""
        tasks = list(tasks)
        bar = _bar(progress, len(tasks), desc)
        out: list[R] = []
        call = one_thread(fn)
        try:
            for i, t in enumerate(tasks):
                out.append(call(t))
                if on_result is not None:
                    on_result(i, out[-1])
                if bar is not None:
                    bar.update(1)
        finally:
            _close(bar)
        return out

    def __repr__(self) -> str:
        return "Serial()"


class LocalPool:
    """Run the tasks on ``workers`` local processes (``spawn``; one BLAS thread each, :data:`THREAD_ENV`).

    Parameters
    ----------
    workers : int
        Worker processes, at least 1.  A pool is started for each :meth:`map` call.
    start_method : {"spawn", "fork"}, optional
        How the workers start.  Default: ``fork`` (fast: the workers inherit the loaded modules) when this
        platform has it and this process already runs with :data:`THREAD_ENV`, else ``spawn`` (each worker
        loads its libraries under :data:`THREAD_ENV`).
    """

    kind = "pool"

    def __init__(self, workers: int, start_method: str | None = None) -> None:
        import multiprocessing

        self.workers = require_int("workers", workers, 1)
        methods = multiprocessing.get_all_start_methods()
        if start_method is None:
            same = all(os.environ.get(k) == v for k, v in THREAD_ENV.items())
            start_method = "fork" if same and "fork" in methods else "spawn"
        if start_method not in ("spawn", "fork") or start_method not in methods:
            raise InputError(f"start_method: must be 'spawn' or 'fork' (available here: {', '.join(methods)}), "
                             f"got {start_method!r}")
        self.start_method = start_method

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def map(self, fn: Callable[[Any], R], tasks: Sequence[Any], *, progress: bool = False,
            desc: str = "tasks", on_result: Callable[[int, Any], None] | None = None) -> list[R]:
        """See :meth:`Executor.map`."""
        import multiprocessing
        from concurrent.futures import as_completed

        from crident import interrupt

        tasks = list(tasks)
        out: list[Any] = [None] * len(tasks)
        if not tasks:
            return []
        bar = _bar(progress, len(tasks), desc)
        ctx = multiprocessing.get_context(self.start_method)
        try:
            with thread_env(), interrupt.activity(f"{desc} on {self.workers} worker processes"), \
                    interrupt.process_pool(min(self.workers, len(tasks)), mp_context=ctx) as pool:
                futures = {pool.submit(one_thread(fn), t): i for i, t in enumerate(tasks)}
                for fut in as_completed(futures):
                    i = futures[fut]
                    out[i] = fut.result()
                    if on_result is not None:
                        on_result(i, out[i])
                    if bar is not None:
                        bar.update(1)
        finally:
            _close(bar)
        return out

    def __repr__(self) -> str:
        return f"LocalPool({self.workers}, {self.start_method!r})"


class DaskExecutor:
    """Run the tasks on a Dask ``distributed`` cluster.

    Parameters
    ----------
    address : str, optional
        A running scheduler (``tcp://host:8786``) to connect to.  Without it a ``LocalCluster`` of ``workers``
        worker processes with one thread each is started on this machine (its workers' environment
        :data:`THREAD_ENV`), and stopped with the executor.
    workers : int, optional
        The ``LocalCluster``'s worker processes (default 2); ignored with ``address`` (then the scheduler's
        worker count at connection).
    timeout : float, optional
        Seconds to wait for the scheduler at ``address`` (default 30).

    Use it as a context manager (``with DaskExecutor() as ex: ...``) so that the cluster is closed; a
    :meth:`map` outside one opens and closes the cluster for that call.

    Raises
    ------
    InputError
        ``dask.distributed`` is not installed (``pip install "crident[dask]"``), or the scheduler cannot be
        reached (on entry).
    """

    kind = "dask"

    def __init__(self, address: str | None = None, workers: int = 2, timeout: float = 30.0) -> None:
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise InputError(f"scheduler: must be a scheduler address such as tcp://host:8786, got {address!r}")
        self.address = address
        self.workers = require_int("workers", workers, 1)
        self.timeout = require_finite("timeout", timeout, positive=True)
        self._client: Any = None
        self._cluster: Any = None

    @staticmethod
    def _distributed() -> Any:
        try:
            import distributed
        except ImportError as exc:
            raise InputError("dask: the Dask executor needs dask.distributed: pip install \"crident[dask]\" "
                             f"({exc})") from None
        return distributed

    def __enter__(self) -> DaskExecutor:
        distributed = self._distributed()
        if self.address is None:
            self._cluster = distributed.LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                     dashboard_address=None, env=dict(THREAD_ENV),
                                                     silence_logs=40)
            self._client = distributed.Client(self._cluster)
        else:
            try:
                self._client = distributed.Client(self.address, timeout=self.timeout)
            except (OSError, TimeoutError) as exc:
                raise InputError(f"scheduler: cannot connect to {self.address!r}: {exc}") from None
            self.workers = max(len(self._client.scheduler_info().get("workers", {})), 1)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    def map(self, fn: Callable[[Any], R], tasks: Sequence[Any], *, progress: bool = False,
            desc: str = "tasks", on_result: Callable[[int, Any], None] | None = None) -> list[R]:
        """See :meth:`Executor.map` (results gathered by task index, not by completion)."""
        if self._client is None:
            with self:
                return self.map(fn, tasks, progress=progress, desc=desc, on_result=on_result)
        distributed = self._distributed()
        tasks = list(tasks)
        if not tasks:
            return []
        out: list[Any] = [None] * len(tasks)
        bar = _bar(progress, len(tasks), desc)
        futures = self._client.map(one_thread(fn), tasks, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in distributed.as_completed(futures):
                i = index[fut.key]
                out[i] = fut.result()
                if on_result is not None:
                    on_result(i, out[i])
                if bar is not None:
                    bar.update(1)
        except BaseException:
            self._client.cancel(futures)
            raise
        finally:
            _close(bar)
        return out

    def __repr__(self) -> str:
        where = self.address if self.address is not None else f"LocalCluster({self.workers})"
        return f"DaskExecutor({where})"


def executor(kind: str = "pool", workers: int | None = None, address: str | None = None) -> Executor:
    """The executor of the command-line choices.

    Parameters
    ----------
    kind : {"serial", "pool", "dask"}
        One process, a local process pool, or Dask (a ``LocalCluster``, or ``address``).
    workers : int, optional
        Worker processes (default: ``os.cpu_count()`` for ``pool``, 2 for a ``LocalCluster``).
    address : str, optional
        A Dask scheduler's address (``kind="dask"`` only).

    Returns
    -------
    Executor
    """
    if kind not in KINDS:
        raise InputError(f"executor: must be one of {', '.join(KINDS)}, got {kind!r}")
    if address is not None and kind != "dask":
        raise InputError("scheduler: a scheduler address needs the dask executor")
    if kind == "serial":
        if workers not in (None, 1):
            raise InputError(f"workers: the serial executor has one worker, got {workers!r}")
        return Serial()
    if kind == "pool":
        return LocalPool((os.cpu_count() or 1) if workers is None else workers)
    return DaskExecutor(address, 2 if workers is None else workers)


def check_executor(value: Any, name: str = "executor") -> Executor:
    """``value`` if it is an :class:`Executor` (:class:`Serial`, :class:`LocalPool`, :class:`DaskExecutor` or any
    object with ``workers``, ``kind``, ``map`` and the context-manager methods), else an :class:`InputError`
    naming ``name``."""
    if isinstance(value, type) or not isinstance(value, Executor):
        raise InputError(f"{name}: must be a crident.executor.Executor (Serial(), LocalPool(n), DaskExecutor(...)), "
                         f"got {value!r}")
    return value


_AMBIENT: list[Executor] = []


@contextlib.contextmanager
def using(ex: Executor | None) -> Iterator[Executor | None]:
    """Make ``ex`` the executor of :func:`sweep` (and of the strategies that ask :func:`current`) inside the block.

    This is how ``crident reproduce TABLE --workers N`` reaches a reproduction's seed and Pareto sweeps without a
    parameter on every function between them.  ``None`` clears it for the block.  A task run by :func:`sweep` sees
    no ambient executor (it never starts a pool of its own inside a worker).
    """
    if ex is not None:
        check_executor(ex)
    _AMBIENT.append(ex)  # type: ignore[arg-type]
    try:
        yield ex
    finally:
        _AMBIENT.pop()


def current() -> Executor | None:
    """The executor of the innermost :func:`using` block, or ``None`` (outside one, or inside a sweep's task)."""
    return _AMBIENT[-1] if _AMBIENT else None


class _NoAmbient:
    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, task: Any) -> Any:
        with using(None):
            return self.fn(task)


def sweep(fn: Callable[[Any], R], tasks: Sequence[Any], *, executor: Executor | None = None, bar: Any = None,
          desc: str = "tasks", on_result: Callable[[int, Any], None] | None = None) -> list[R]:
    """``[fn(t) for t in tasks]`` on ``executor``, else on the ambient one (:func:`using`), else :class:`Serial`.

    The one loop of the reproductions' seed sweeps, case lists and Pareto sweeps: every task carries its seed,
    so the results (in task order) are the same to the last bit on any executor and worker count.

    Parameters
    ----------
    fn : callable
        A module-level function of one task (:func:`star` unpacks a tuple); it and the tasks must pickle for a
        pool or a Dask cluster.
    tasks : sequence
        The tasks.
    executor : Executor, optional
        Where to run them (default: :func:`current`, else :class:`Serial`).
    bar : tqdm bar, optional
        The caller's progress bar, advanced by one as each task completes.
    desc : str, optional
        What the tasks are (the activity named when Ctrl-C stops a pool).
    on_result : callable, optional
        ``on_result(i, result)`` as each task completes (see :meth:`Executor.map`).

    Returns
    -------
    list
        ``result[i]`` of ``tasks[i]``.
    """
    ex = check_executor(executor) if executor is not None else (current() or Serial())

    def done(i: int, r: Any) -> None:
        if on_result is not None:
            on_result(i, r)
        if bar is not None:
            bar.update(1)

    return ex.map(_NoAmbient(fn), tasks, desc=desc, on_result=done)


__all__ = ["KINDS", "THREAD_ENV", "DaskExecutor", "Executor", "LocalPool", "Serial", "check_executor", "current",
           "executor", "one_thread", "star", "sweep", "thread_env", "using"]
