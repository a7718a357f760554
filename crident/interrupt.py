"""Ctrl-C handling: an interrupt stops a run at once, through every backend, and is never reported as a result.

The defect this module answers (issue #8): CasADi catches the ``KeyboardInterrupt`` that Python's default
SIGINT handler raises during ``nlpsol("ipopt")``, returns ``NonIpopt_Exception_Thrown`` and swallows the
exception, so a multistart carried on and ``crident design`` exited 0 with a design the interrupt changed.

Use
---
::

    from crident import interrupt

    with interrupt.guard():                      # the CLI's main(); solve() may nest its own
        with interrupt.activity("ipopt start 3 of 10"):
            sol = nlp(x0=...)                    # CasADi returns early on Ctrl-C ...
            interrupt.after_solve(stats["return_status"])   # ... and this raises Interrupted
        interrupt.check("the next start")        # raises Interrupted once an interrupt was recorded

:class:`Interrupted` subclasses :class:`KeyboardInterrupt`, so code that does not know this module still
stops (and ``except Exception`` does not swallow it).  It carries ``what`` (what was running) and
``partial`` (completed work a caller attached while unwinding, e.g. the starts already solved).

How :func:`guard` works
-----------------------
* A Python SIGINT handler records the interrupt and raises :class:`Interrupted` (once; later signals only
  count).  Raising is necessary: CasADi stops Ipopt only when the handler raises (a handler that only
  records lets the solve run to its end), and pure-Python/numpy loops stop at the next bytecode.
* Inside :func:`deferred` the handler only records, and the block raises at its end: for short critical
  sections (a file rename, a Clarabel solve whose termination callback polls :func:`stop_requested`).
* A watchdog thread reads the signal wakeup fd (:func:`signal.set_wakeup_fd`), so it sees every SIGINT
  at once even while the main thread is inside a native call that never returns to Python (Python
  handlers run only in the main thread, between bytecodes).  The second SIGINT is a hard exit: one line
  on stderr, temporary files of :func:`atomic_path` removed, ``os._exit(130)``, within milliseconds, even
  during such a native call (the backends here release the GIL while they compute; measured).
* CasADi prints ``WARNING("KeyboardInterruptException")`` through ``sys.stderr`` when it catches the
  interrupt; :func:`guard` filters exactly that line, so the user sees one line only.
* SIGINT that was ignored when :func:`guard` was entered (``SIG_IGN``: pool workers, ``nohup``) stays
  ignored.  Outside the main thread :func:`guard` installs nothing (the flag is still shared).

Coverage per backend (measured with CasADi 3.8.2, Clarabel 0.11.1, cvxpy 1.9.3, SciPy 1.17.1, Python 3.11)
-------------------------------------------------------------------------------------------------------
``ipopt`` (CasADi ``nlpsol``)
    The solve calls ``PyErr_CheckSignals`` from Ipopt's intermediate callback: the handler runs within one
    Ipopt iteration, the solve returns ``return_status="NonIpopt_Exception_Thrown"``,
    ``unified_return_status="SOLVER_RET_UNKNOWN"``, ``success=False`` and the exception is swallowed
    (not re-raised, error indicator cleared).  Nothing in the stats tells it from a genuine exception,
    hence the flag: call :func:`after_solve` after every solve.  Not interruptible mid-call: the graph
    construction (``nlpsol(...)``, ``Function.expand()``), which returns to Python only when done.
``pyomo``
    Pyomo's model building and ``.nl`` writing are Python (immediate); ``NlpBuilder.import_nl``,
    ``expand()`` and ``nlpsol(...)`` are native and block until done (Table 2 case 3: 7 s unloaded, 15-25
    s measured on the loaded 2-core machine; the handler ran when ``nlpsol`` returned); the solve is the
    ``ipopt`` path above.
``polya``
    Numpy loops: immediate (the LM step's LAPACK calls take milliseconds).  Its ``ThreadPoolExecutor``
    workers never see the signal: the main thread's wait is interrupted, but leaving the ``with``
    block joins the workers, so the component loop must call :func:`check` (a flag read) per step.
``polya-ipopt``
    Both of the above: :func:`after_solve` after each lp subproblem and :func:`check` between them.
``clarabel``
    ``DefaultSolver.solve()`` runs in Rust with the GIL released and never checks signals: without a
    callback the handler runs when the solve returns (a 3000-variable QP: 8-10 s blocked).  With
    ``solver.set_termination_callback(interrupt.stop_requested)`` inside :func:`deferred`, the callback
    runs once per interior-point iteration (Python code, so the pending handler runs there) and the solve
    returns ``CallbackTerminated`` within one iteration.  A callback that raises makes Clarabel print a
    traceback and return ``CallbackTerminated``: hence :func:`deferred`, not a raising handler.
``cvxpy``
    Canonicalisation is Python (immediate).  The solver call: CLARABEL through cvxpy sets no callback and
    blocks for the whole solve (measured 12 s for a 600-variable dense problem); SCS installs its own
    SIGINT listener for its solve, consumes the signal (our handler never runs, the flag stays unset),
    prints ``Failure:interrupted`` and returns ``status_val`` -5 ("interrupted"), which cvxpy maps to
    ``SolverError``; OSQP likewise ("interrupted by user").  A cvxpy backend should pass the raw solver
    status to :func:`after_solve` (``"interrupted"`` is a user stop) or use CLARABEL.
``slsqp`` (SciPy 1.17)
    The SLSQP driver loop is Python and calls the objective and constraints from Python: immediate (the
    ``KeyboardInterrupt`` propagates out of ``scipy.optimize.minimize``); the dense QP subproblem of one
    iteration is the longest native step.
Process pools (``concurrent.futures.ProcessPoolExecutor``)
    The terminal sends SIGINT to the whole process group, workers included: a worker interrupted while
    idle dies with a traceback and breaks the pool.  :func:`process_pool` starts workers that ignore
    SIGINT and, when the block is left by an exception, cancels pending futures and terminates the
    workers (no hang, no orphans, no traceback).  Forked children also drop the watchdog's wakeup fd
    (``os.register_at_fork``), else their signals would count as the parent's second Ctrl-C.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from crident.errors import InputError, require_int

EXIT_CODE = 130
"""Exit code of an interrupted command (128 + SIGINT), what a shell reports for a process killed by Ctrl-C."""

USER_STOP_STATUSES = frozenset({
    "User_Requested_Stop",  # Ipopt, when an iteration callback asks to stop
    "CallbackTerminated",  # Clarabel's termination callback returned True
    "interrupted",  # SCS status_val -5 (its own SIGINT listener)
    "interrupted by user",  # OSQP_SIGINT
})
"""Backend status texts that mean a user stop even when this module's flag is not set."""

CASADI_INTERRUPT_WARNING = 'WARNING("KeyboardInterruptException")'
"""The line CasADi writes to ``sys.stderr`` when it catches an interrupt during a solve."""


class Interrupted(KeyboardInterrupt):
    """A run was stopped by Ctrl-C (SIGINT).

    Parameters
    ----------
    what : str
        What was running (``"ipopt start 3 of 10"``); the message of the command line's one line.
    partial : object, optional
        Completed work attached by a caller while unwinding (e.g. the solved starts); ``None`` if none.
    """

    def __init__(self, what: str = "", partial: Any = None) -> None:
        super().__init__(what)
        self.what = what
        self.partial = partial

    def __str__(self) -> str:
        return f"interrupted during {self.what}" if self.what else "interrupted"


@dataclass
class _State:
    flag: bool = False  # an interrupt was recorded (by the handler or the watchdog)
    raised: bool = False  # Interrupted was already raised once for it: later signals only count
    handler_count: int = 0  # SIGINTs seen by the Python handler
    watchdog_count: int = 0  # SIGINTs seen by the watchdog thread
    depth: int = 0  # nesting of guard() in this process
    deferred: int = 0  # nesting of deferred()
    installed: bool = False  # the outermost guard() installed the handler
    activities: list[str] = field(default_factory=list)
    what: str = ""  # what was running when the first interrupt was recorded
    temp_paths: set[str] = field(default_factory=set)
    wake_r: int = -1
    wake_w: int = -1
    watchdog: threading.Thread | None = None


_STATE = _State()
_LOCK = threading.RLock()


def interrupted() -> bool:
    """True once an interrupt was recorded in the current :func:`guard`."""
    return _STATE.flag


def stop_requested(_info: Any = None) -> bool:
    """:func:`interrupted` as a solver callback (Clarabel's ``set_termination_callback``): a Python
    function, so a pending SIGINT handler runs when the solver calls it.  Use it inside :func:`deferred`."""
    return _STATE.flag


def current_activity() -> str:
    """The innermost :func:`activity` label (``"run"`` when none is set)."""
    return _STATE.activities[-1] if _STATE.activities else "run"


def _record() -> None:
    if not _STATE.flag:
        _STATE.what = current_activity()
    _STATE.flag = True


def _raise(what: str | None) -> None:
    _STATE.raised = True
    what = what or current_activity()
    if not _STATE.what:
        _STATE.what = what
    raise Interrupted(what)


def check(what: str | None = None) -> None:
    """Raise :class:`Interrupted` (naming ``what``, else the current :func:`activity`) when an interrupt
    was recorded; a flag read otherwise, cheap enough for every iteration of a loop (any thread)."""
    if _STATE.flag:
        _raise(what)


def after_solve(status: Any, what: str | None = None) -> None:
    """Call after every backend solve: raise :class:`Interrupted` when an interrupt was recorded during
    it (the backend may have returned early with an ordinary-looking failure) or when the backend's own
    ``status`` text is a user stop (:data:`USER_STOP_STATUSES`).  Returns normally otherwise."""
    if _STATE.flag or str(status) in USER_STOP_STATUSES:
        _record()
        _raise(what)


@contextlib.contextmanager
def activity(what: str) -> Iterator[None]:
    """Name what the block does, for the message of an :class:`Interrupted` raised inside it."""
    if not isinstance(what, str) or not what:
        raise InputError(f"what must be a non-empty string, got {what!r}")
    _STATE.activities.append(what)
    try:
        yield
    finally:
        _STATE.activities.pop()


@contextlib.contextmanager
def deferred(what: str | None = None) -> Iterator[None]:
    """Inside the block a SIGINT only records; at its end :class:`Interrupted` is raised if one was
    recorded (and the block did not already end with an exception).  For short critical sections and for
    solver calls that poll :func:`stop_requested`.  A second SIGINT still exits at once."""
    _STATE.deferred += 1
    try:
        yield
    finally:
        _STATE.deferred -= 1
    if _STATE.flag and _STATE.deferred == 0 and not _STATE.raised:
        _raise(what)


_HARD_EXIT = threading.Lock()


def _hard_exit() -> None:
    """Second Ctrl-C: remove our temporary files, one line on stderr, ``os._exit(130)``.

    The signal handler and the watchdog thread may both get here for the same second Ctrl-C: the lock
    lets only the first one speak (the other blocks until the process is gone)."""
    if not _HARD_EXIT.acquire(blocking=False):
        _HARD_EXIT.acquire()  # never returns: the first caller ends the process
    for p in list(_STATE.temp_paths):
        with contextlib.suppress(OSError):
            os.unlink(p)
    msg = f"crident: interrupted again during {_STATE.what or current_activity()}: exiting at once\n"
    with contextlib.suppress(OSError):
        os.write(2, msg.encode())
    os._exit(EXIT_CODE)


def _handler(signum: int, frame: Any) -> None:
    _record()
    _STATE.handler_count += 1
    if _STATE.handler_count >= 2:
        _hard_exit()
    if _STATE.deferred or _STATE.raised:
        return
    _raise(None)


def _watch(fd: int) -> None:
    while True:
        try:
            data = os.read(fd, 64)
        except InterruptedError:  # pragma: no cover - PEP 475 retries
            continue
        except OSError:
            return
        if not data:
            return
        for b in data:
            if b == signal.SIGINT:
                _record()
                _STATE.watchdog_count += 1
                if _STATE.watchdog_count >= 2:
                    _hard_exit()


class _CasadiWarningFilter(io.TextIOBase):
    """A ``sys.stderr`` wrapper dropping CasADi's ``KeyboardInterruptException`` warning line."""

    def __init__(self, inner: TextIO) -> None:
        self.inner = inner
        self._buf = ""

    PREFIX = "CasADi - "

    def write(self, s: str) -> int:
        self._buf += s
        while self._buf:
            b = self._buf
            if b.startswith(self.PREFIX) or self.PREFIX.startswith(b):
                # possibly CasADi's warning: hold the text until its line is complete
                if "\n" not in b:
                    if len(b) > 4096:  # no newline coming: pass it on
                        self.inner.write(b)
                        self._buf = ""
                    break
                line, self._buf = b.split("\n", 1)
                if CASADI_INTERRUPT_WARNING not in line:
                    self.inner.write(line + "\n")
                continue
            # anything else passes at once (progress bars write without newlines)
            cut = b.find("\n")
            head, self._buf = (b, "") if cut < 0 else (b[: cut + 1], b[cut + 1 :])
            self.inner.write(head)
        return len(s)

    def flush(self) -> None:
        if self._buf and CASADI_INTERRUPT_WARNING not in self._buf:
            self.inner.write(self._buf)
            self._buf = ""
        self.inner.flush()

    def fileno(self) -> int:
        return self.inner.fileno()

    def isatty(self) -> bool:
        return self.inner.isatty()

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return getattr(self.inner, "encoding", "utf-8")


def _after_fork_in_child() -> None:
    # the child must not write its signals into the parent's watchdog pipe, nor count as the parent
    if _STATE.wake_w >= 0:
        with contextlib.suppress(ValueError, OSError):
            signal.set_wakeup_fd(-1)
        for fd in (_STATE.wake_r, _STATE.wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
    _STATE.wake_r = _STATE.wake_w = -1
    _STATE.watchdog = None
    _STATE.flag = _STATE.raised = False
    _STATE.handler_count = _STATE.watchdog_count = 0
    _STATE.what = ""
    _STATE.temp_paths.clear()


os.register_at_fork(after_in_child=_after_fork_in_child)


@contextlib.contextmanager
def guard(*, watchdog: bool = True, quiet_casadi: bool = True) -> Iterator[None]:
    """Handle SIGINT for the block (see the module docstring); nested guards share the outermost one.

    Parameters
    ----------
    watchdog : bool
        Start the thread that makes a second Ctrl-C a hard exit even during native calls.
    quiet_casadi : bool
        Drop CasADi's ``KeyboardInterruptException`` warning from ``sys.stderr`` while guarded.

    The previous handler, wakeup fd and ``sys.stderr`` are restored on exit, and the flag is cleared
    (entering and leaving the outermost guard), so code run later without a guard never sees a stale
    interrupt.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers belong to the main thread; check() still reads the shared flag
        return
    with _LOCK:
        outer = _STATE.depth == 0
        _STATE.depth += 1
    if not outer:
        try:
            yield
        finally:
            _STATE.depth -= 1
        return
    previous = signal.getsignal(signal.SIGINT)
    install = previous is not signal.SIG_IGN
    old_wakeup: int | None = None
    old_stderr = sys.stderr
    _STATE.flag = _STATE.raised = False
    _STATE.handler_count = _STATE.watchdog_count = 0
    _STATE.what = ""
    try:
        if install:
            signal.signal(signal.SIGINT, _handler)
            _STATE.installed = True
            if watchdog:
                r, w = os.pipe()
                os.set_blocking(w, False)
                _STATE.wake_r, _STATE.wake_w = r, w
                old_wakeup = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
                _STATE.watchdog = threading.Thread(target=_watch, args=(r,), name="crident-interrupt-watchdog",
                                                   daemon=True)
                _STATE.watchdog.start()
            if quiet_casadi and sys.stderr is not None:
                sys.stderr = _CasadiWarningFilter(sys.stderr)  # type: ignore[assignment]
        yield
    finally:
        if install:
            if isinstance(sys.stderr, _CasadiWarningFilter) and sys.stderr.inner is old_stderr:
                with contextlib.suppress(Exception):
                    sys.stderr.flush()
                sys.stderr = old_stderr
            if _STATE.wake_w >= 0:
                signal.set_wakeup_fd(old_wakeup if old_wakeup is not None else -1)
                os.close(_STATE.wake_w)  # the watchdog's read returns b"" and the thread ends
                if _STATE.watchdog is not None:
                    _STATE.watchdog.join(timeout=1.0)
                with contextlib.suppress(OSError):
                    os.close(_STATE.wake_r)
                _STATE.wake_r = _STATE.wake_w = -1
                _STATE.watchdog = None
            signal.signal(signal.SIGINT, previous)
            _STATE.installed = False
            # no stale interrupt outside the guard: check() in later, unguarded code must not raise
            _STATE.flag = _STATE.raised = False
            _STATE.handler_count = _STATE.watchdog_count = 0
        _STATE.depth -= 1


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on normal exit it replaces ``path`` atomically
    (``os.replace``), on any exception (an interrupt included) it is removed.  A hard exit removes it too.
    ``path`` therefore either keeps its old content or has the complete new one, never half of it."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    _STATE.temp_paths.add(tmp)
    try:  # mkstemp makes the file 0600: give it the mode the target has, or the umask's default
        mode = target.stat().st_mode & 0o7777
    except FileNotFoundError:
        mask = os.umask(0)
        os.umask(mask)
        mode = 0o666 & ~mask
    try:
        os.chmod(tmp, mode)
        yield Path(tmp)
        with deferred():
            os.replace(tmp, target)
    finally:
        _STATE.temp_paths.discard(tmp)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through :func:`atomic_path` (complete or not at all)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


PARENT_POLL_S = 0.5
"""How often (s) a pool worker checks that the process that started it is alive (:func:`_watch_parent`)."""


def _watch_parent(parent: int, poll: float = PARENT_POLL_S) -> None:
    """End this worker process at once (``os._exit``) when ``parent`` is gone: a parent killed by SIGKILL or
    SIGTERM cannot terminate its pool, and the workers would otherwise compute on, orphaned, to the end of their
    task.  A daemon thread polls ``os.getppid()`` (re-parenting changes it); it costs nothing measurable."""

    def run() -> None:
        import time

        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(poll)

    threading.Thread(target=run, name="crident-parent-watch", daemon=True).start()


def _ignore_sigint(initializer: Callable[..., Any] | None, initargs: tuple[Any, ...],
                   watch_parent: bool = False) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if watch_parent:  # the process that started this one (the pool's owner; a fork server under "forkserver")
        _watch_parent(os.getppid())
    if initializer is not None:
        initializer(*initargs)


@contextlib.contextmanager
def process_pool(max_workers: int, *, mp_context: Any = None, initializer: Callable[..., Any] | None = None,
                 initargs: tuple[Any, ...] = ()) -> Iterator[Any]:
    """A ``concurrent.futures.ProcessPoolExecutor`` whose workers ignore SIGINT and which, when the
    block ends with an exception (:class:`Interrupted` included), cancels the pending futures and
    terminates its workers instead of waiting for them.  The parent's wait (``as_completed``,
    ``Future.result``) is interrupted by the guard's handler; results already collected stay the caller's.
    A worker whose parent dies (SIGKILL, SIGTERM: no exception reaches this block) exits within
    :data:`PARENT_POLL_S` instead of computing on orphaned.
    """
    from concurrent.futures import ProcessPoolExecutor

    require_int("max_workers", max_workers, 1)
    ex = ProcessPoolExecutor(max_workers=max_workers, mp_context=mp_context, initializer=_ignore_sigint,
                             initargs=(initializer, tuple(initargs), True))
    try:
        yield ex
    except BaseException:
        with deferred():
            _terminate_pool(ex)
        raise
    else:
        ex.shutdown(wait=True)


def _terminate_pool(ex: Any) -> None:
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(timeout=2.0)
            if p.is_alive():
                p.kill()
                p.join(timeout=1.0)


__all__ = [
    "CASADI_INTERRUPT_WARNING",
    "EXIT_CODE",
    "USER_STOP_STATUSES",
    "Interrupted",
    "activity",
    "after_solve",
    "atomic_path",
    "atomic_write_text",
    "check",
    "current_activity",
    "deferred",
    "guard",
    "interrupted",
    "process_pool",
    "stop_requested",
]
