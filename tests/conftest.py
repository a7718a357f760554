"""Shared test plumbing: child processes that honour Ctrl-C and never outlive their test."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from typing import Any

# One BLAS/OpenMP thread per test process, set before numpy loads (here, in every xdist worker, and inherited by
# the CLI children the tests start): the suite runs two workers on two cores, and OpenBLAS' own threads on top of
# them oversubscribe the cores (a test file took 13.5 s with them against 8.0 s without, alone on an idle machine).
# A variable the caller set is kept.
if "numpy" not in sys.modules:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import pytest  # noqa: E402

CHILDREN: list[subprocess.Popen[Any]] = []


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default, so that Python installs its handler even when
    the test run itself ignores SIGINT (a ``nohup`` or background job: the child would inherit SIG_IGN)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def spawn(cmd: list[str], **kwargs: Any) -> subprocess.Popen[Any]:
    """``subprocess.Popen(cmd, **kwargs)`` in a new session with SIGINT at its default; the child is killed
    (its whole process group) when the test that started it ends, however it ends."""
    p = subprocess.Popen(cmd, start_new_session=True, preexec_fn=_default_sigint, **kwargs)
    CHILDREN.append(p)
    return p


@pytest.fixture(autouse=True)
def _no_orphans() -> Iterator[None]:
    """Whatever a test ends with (a failure, a timeout), no child it started with :func:`spawn` outlives it."""
    yield
    while CHILDREN:
        p = CHILDREN.pop()
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.communicate()


@pytest.fixture(autouse=True)
def _sigint_default_in_tests() -> Iterator[None]:
    """Python's own SIGINT handler for every test, even when the run ignores SIGINT (``nohup ... &``: the process
    starts with SIG_IGN, which Python then keeps): the tests that raise SIGINT in this process (``interrupt.guard``,
    a backend interrupting its own solve) need it; the run's own setting is back when the test ends."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) != signal.SIG_IGN:
        yield
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
