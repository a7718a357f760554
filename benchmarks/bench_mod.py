"""Benchmark of Model-on-Demand predictions (issue 12: one prediction in at most 1 ms at 10^4 stored points).

Usage::

    python benchmarks/bench_mod.py [--queries 401] [--out benchmarks/results_mod.md]

A 2x2 nonlinear NARX system of first order (4 regressors ``[y1(t-1), y2(t-1), u1(t-1), u2(t-1)]``, as the
Table 13 MoD models of the column) is simulated for 10^4 + 1 samples with a seeded uniform input; a
:class:`crident.estimation.MoDModel` (``na = nb = nk = 1``, local linear, tricube, ``k_min = 20``,
``k_max = 756`` as in the thesis, localized GCV over 12 candidate neighbourhood sizes) stores the 10^4
regressors.  Each query is one call of ``MoDModel.estimator_.predict`` at a fresh validation regressor (both
outputs, KD-tree search included), timed alone; the median, quartiles and extremes over the queries are
reported, with the same for the local quadratic model (15 local parameters) and for one free-run simulation
step.  The machine and its load average are recorded with the results.

The script sets ``OPENBLAS_NUM_THREADS=1`` (unless it is set): the per-prediction products are small, and on
the shared 2-core machine a multithreaded BLAS waits for a busy core (the local quadratic took 10-120 ms per
prediction with two threads under load, 2 ms with one).  ``--append`` adds a run's tables to an existing file,
e.g. ``OPENBLAS_NUM_THREADS=2 python benchmarks/bench_mod.py --append``.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import platform
import statistics
import time
from pathlib import Path

import numpy as np  # noqa: E402

from crident.estimation import MoDModel  # noqa: E402
from crident.estimation.mod import lagged_regressors  # noqa: E402


def system(N: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``y1(t) = 0.6 y1(t-1) + 0.1 y2(t-1) + tanh(u1(t-1)) + 0.2 u2(t-1)^2``,
    ``y2(t) = 0.5 y2(t-1) - 0.2 y1(t-1) u1(t-1) + 0.8 u2(t-1)``, seeded uniform inputs in [-1, 1]^2."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, (N, 2))
    y = np.zeros((N, 2))
    for t in range(1, N):
        y[t, 0] = 0.6 * y[t - 1, 0] + 0.1 * y[t - 1, 1] + np.tanh(u[t - 1, 0]) + 0.2 * u[t - 1, 1] ** 2
        y[t, 1] = 0.5 * y[t - 1, 1] - 0.2 * y[t - 1, 0] * u[t - 1, 0] + 0.8 * u[t - 1, 1]
    return u, y


def per_call(fn, args: list) -> list[float]:
    """Wall seconds of ``fn(a)`` for every ``a`` of ``args`` after one warm-up call."""
    fn(args[0])
    out = []
    for a in args:
        t0 = time.perf_counter()
        fn(a)
        out.append(time.perf_counter() - t0)
    return out


def row(name: str, ts: list[float]) -> str:
    q = np.percentile(np.array(ts) * 1e3, [0, 25, 50, 75, 100])
    return f"| {name} | {q[2]:.3f} | {q[1]:.3f} | {q[3]:.3f} | {q[0]:.3f} | {q[4]:.3f} |"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--queries", type=int, default=401)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_mod.md"))
    ap.add_argument("--append", action="store_true", help="append to --out instead of replacing it")
    a = ap.parse_args()
    u, y = system(10_001, 0)
    uv, yv = system(a.queries + 1, 1)
    Phi_v, _ = lagged_regressors(uv, yv, 1, 1, 1)
    queries = list(Phi_v)
    rows, fits = [], []
    load0 = os.getloadavg()
    for order in (1, 2):
        t0 = time.perf_counter()
        model = MoDModel(1, 1, 1, order=order, k_min=20 if order == 1 else 40, k_max=756).fit(u, y)
        fits.append(time.perf_counter() - t0)
        est = model.estimator_
        ts = per_call(est.predict, queries)
        rows.append(row(f"local {'linear' if order == 1 else 'quadratic'} (d = {est.d}), k in "
                        f"[{est.k_min}, {est.k_max}]", ts))
        if order == 1:
            med1 = statistics.median(ts)
            puv = model.i_eval(uv, yv, kind="predict")
            t0 = time.perf_counter()
            n_sim = 200
            model.simulate(uv[:n_sim], yv[:1])
            sim = (time.perf_counter() - t0) / (n_sim - 1)
    load = os.getloadavg()
    threads = os.environ.get("OPENBLAS_NUM_THREADS")
    lines = ([] if a.append else ["# Model-on-Demand prediction timings", ""]) + [
             f"## OPENBLAS_NUM_THREADS={threads}", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
             f"{platform.python_version()}, numpy {np.__version__}; load average {load0[0]:.2f} before and "
             f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} after (the 2 cores are shared with other engineers' "
             f"runs: timings are of a loaded machine when the load exceeds 1); "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.", "",
             f"10^4 stored regressors of a 2x2 first-order NARX system (4 regressors, 2 outputs); {a.queries} "
             "validation regressors, each prediction (KD-tree search of k_max neighbours, 12 candidate "
             "neighbourhood sizes, localized GCV, both outputs) timed alone:", "",
             "| model | median ms | 25 % ms | 75 % ms | min ms | max ms |", "|---|---|---|---|---|---|", *rows, "",
             f"Issue 12's bound (one prediction in at most 1 ms at 10^4 points, local linear, thesis k_min = 20, "
             f"k_max = 756): median {med1 * 1e3:.3f} ms, {'met' if med1 <= 1e-3 else 'NOT met'}.", "",
             f"Storing the data (regressors, KD-tree): {fits[0] * 1e3:.1f} ms (linear), {fits[1] * 1e3:.1f} ms "
             f"(quadratic).  One free-run simulation step (local linear): {sim * 1e3:.3f} ms (mean of 199).  "
             f"One-step percent unexplained variance on the {a.queries} validation samples: "
             f"{puv[0]:.4f} % (y1), {puv[1]:.4f} % (y2).", ""]
    text = "\n".join(lines)
    if a.append and a.out.exists():
        text = a.out.read_text().rstrip("\n") + "\n\n" + text
    a.out.write_text(text)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
