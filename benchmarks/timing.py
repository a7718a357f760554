"""Shared timing helpers of the benchmark scripts (run as ``python benchmarks/bench_*.py``)."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def wall_times(fn: Callable[[], Any], repeats: int) -> list[float]:
    """Wall-clock seconds of ``repeats`` calls of ``fn`` after one warm-up call (imports, caches)."""
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def median_wall_cpu(fn: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    """Median wall-clock and process-CPU seconds of ``repeats`` calls of ``fn`` after one warm-up call.

    Returns ``(wall, cpu, out)``, ``out`` the last call's result.
    """
    out = fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu)), out


def shared_machine() -> str:
    """The results files' machine sentence: processor, cores, Python and numpy versions, the load average now."""
    load = os.getloadavg()
    return (f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, numpy {np.__version__}; load average {load[0]:.2f} / {load[1]:.2f} / "
            f"{load[2]:.2f} (the 2 cores are shared with other engineers' runs: timings are of a loaded machine)")
