"""Least squares at the speed of least squares: one ARX [2, 2, 1] fit at N = 3000 against numpy.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_lstsq.py [--repeats 201] [--N 3000] [--out benchmarks/results_arx.md]

Parts:

* **Default backend vs numpy**: ``crident.estimation.ARX(2, 2, 1).fit(u, y)`` (the whole call: regressors, the
  ``LeastSquares`` formulation, ``solve`` through the default ``lstsq`` backend on the block's explicit residual,
  verification, covariance) against numpy's normal equations on the same record (``arx_regressors`` then
  ``numpy.linalg.solve(Phi'Phi, Phi'Y)``), interleaved call by call, ``repeats`` times after a warm-up: median,
  25 % quantile and minimum of the wall time (``perf_counter``) and of the CPU time of the thread
  (``thread_time``, which a loaded machine does not inflate by preemption), and the ratios of the medians.
* **The graph path** (what every fit did before the explicit residual): the same block without the
  ``linear-residual`` term through ``lstsq``, which builds the CasADi graph and its Jacobian (a few repeats).
* **Agreement**: Theta through ``clarabel`` and ``cvxpy`` against the default backend (largest relative
  difference; the target is 1e-8), with their wall times.

The section it writes into ``--out`` lies between the ``<!-- bench_lstsq -->`` markers (``bench_arx.py`` keeps
it); the machine, its load average and the date are recorded.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import time
from pathlib import Path

import numpy as np
from crident.formulations import Formulation, LeastSquares
from crident.formulations import structure as S
from crident.plants.arx import arx_regressors
from crident.solvers import solve

from crident.estimation import ARX

BEGIN, END = "<!-- bench_lstsq -->", "<!-- /bench_lstsq -->"


class GraphLeastSquares(LeastSquares):
    """LeastSquares without the declared explicit residual: the backends read it off the CasADi graph."""

    _structure = LeastSquares._structure - {S.LINEAR_RESIDUAL}


def record(N: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A seeded 2 x 2 ARX [2, 2, 1] record with white equation noise (std 0.1)."""
    g = np.random.default_rng(seed)
    u = g.standard_normal((N, 2))
    y = np.zeros((N, 2))
    A1, A2 = np.array([[-0.6, 0.1], [0.05, -0.5]]), np.array([[0.08, 0.0], [0.02, 0.06]])
    B1, B2 = np.array([[1.0, 0.3], [0.2, 0.8]]), np.array([[0.4, -0.1], [0.1, 0.3]])
    e = 0.1 * g.standard_normal((N, 2))
    for k in range(2, N):
        y[k] = -A1 @ y[k - 1] - A2 @ y[k - 2] + B1 @ u[k - 1] + B2 @ u[k - 2] + e[k]
    return u, y


def normal_equations(u: np.ndarray, y: np.ndarray) -> np.ndarray:
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    return np.linalg.solve(Phi.T @ Phi, Phi.T @ Y)


def timed(fn, clock) -> float:  # noqa: ANN001 - a callable and a clock function
    t0 = clock()
    fn()
    return clock() - t0


def stats(xs: list[float]) -> tuple[float, float, float]:
    return statistics.median(xs), float(np.percentile(xs, 25)), min(xs)


def stage_times(u: np.ndarray, y: np.ndarray, repeats: int) -> dict[str, float]:
    """Median CPU seconds of the stages of one fit, each on a fresh formulation: regressors, the block and
    formulation, the model's numpy summary (accepts), the closed-form solve, the verification (recompute) and
    the Result (metrics)."""
    from crident.solvers.base import backend, make_result

    be = backend("lstsq")
    out: dict[str, list[float]] = {}

    def clock(name: str, fn):  # noqa: ANN001, ANN202
        t0 = time.thread_time()
        v = fn()
        out.setdefault(name, []).append(time.thread_time() - t0)
        return v

    for _ in range(repeats):
        Phi, Y = clock("regressors", lambda: arx_regressors(u, y, 2, 2, 1))
        f = clock("LeastSquares and Formulation",
                  lambda Phi=Phi, Y=Y: Formulation(blocks=[LeastSquares(Phi, Y, name="arx")], lift=False))
        clock("summary (numpy build, accepts)", f.summary)
        raw = clock("closed-form solve (QR + SVD)", lambda f=f: be.solve_once(f, {}, {}))
        ev = clock("verification (recompute)", lambda f=f, raw=raw: f.recompute(raw.values))
        clock("Result (metrics)", lambda f=f, raw=raw, ev=ev: make_result(f, "lstsq", raw, ev, 1e-6, [], 0.0))
    return {k: statistics.median(v) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=201)
    ap.add_argument("--N", type=int, default=3000)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_arx.md"))
    a = ap.parse_args()
    u, y = record(a.N)
    load0 = os.getloadavg()
    fit = lambda: ARX(2, 2, 1).fit(u, y)  # noqa: E731
    ref = lambda: normal_equations(u, y)  # noqa: E731
    fit(), ref()
    wall = {"fit": [], "ref": []}
    cpu = {"fit": [], "ref": []}
    for _ in range(a.repeats):  # interleaved, so that both see the same load
        for name, fn in (("ref", ref), ("fit", fit)):
            wall[name].append(timed(fn, time.perf_counter))
        for name, fn in (("ref", ref), ("fit", fit)):
            cpu[name].append(timed(fn, time.thread_time))
    stages = stage_times(u, y, max(a.repeats // 2, 11))
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    graph = []
    for _ in range(5):
        f = Formulation(blocks=[GraphLeastSquares(Phi, Y, name="arx")], lift=False)
        graph.append(timed(lambda f=f: solve(f, solver="lstsq"), time.perf_counter))
    th_graph = GraphLeastSquares(Phi, Y, name="arx").theta_matrix(
        solve(Formulation(blocks=[GraphLeastSquares(Phi, Y, name="arx")], lift=False), solver="lstsq").values)
    theta = ARX(2, 2, 1).fit(u, y).theta_
    scale = float(np.max(np.abs(theta)))
    rows = []
    for solver in ("clarabel", "cvxpy"):
        ts = [timed(lambda s=solver: ARX(2, 2, 1, solver=s).fit(u, y), time.perf_counter) for _ in range(5)]
        th = ARX(2, 2, 1, solver=solver).fit(u, y).theta_
        rows.append((solver, statistics.median(ts), float(np.max(np.abs(th - theta))) / scale))
    d_ne = float(np.max(np.abs(normal_equations(u, y) - theta))) / scale
    d_graph = float(np.max(np.abs(th_graph - theta))) / scale
    load1 = os.getloadavg()
    wf, wr, cf, cr = stats(wall["fit"]), stats(wall["ref"]), stats(cpu["fit"]), stats(cpu["ref"])
    ms = 1e3
    lines = [
        BEGIN,
        f"## One ARX [2, 2, 1] fit at N = {a.N} through the default backend vs numpy's normal equations", "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}, OPENBLAS_NUM_THREADS="
        f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; load average {load0[0]:.2f} before, {load1[0]:.2f} "
        f"after (2 cores shared with other engineers' runs); {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"{a.repeats} interleaved repeats of each (`benchmarks/bench_lstsq.py`).", "",
        f"Record: a seeded 2 x 2 ARX [2, 2, 1] process, {a.N} samples, 16 parameters. Reference: "
        "`arx_regressors` then `numpy.linalg.solve(Phi'Phi, Phi'Y)`. Fit: `ARX(2, 2, 1).fit(u, y)` (regressors, "
        "formulation, `solve` through `lstsq` on the block's explicit residual, verification, covariance).", "",
        "| call | wall median ms | wall p25 ms | wall min ms | CPU median ms | CPU p25 ms | CPU min ms |",
        "|---|---|---|---|---|---|---|",
        f"| numpy normal equations | {wr[0] * ms:.3f} | {wr[1] * ms:.3f} | {wr[2] * ms:.3f} | {cr[0] * ms:.3f} | "
        f"{cr[1] * ms:.3f} | {cr[2] * ms:.3f} |",
        f"| ARX fit, default backend | {wf[0] * ms:.3f} | {wf[1] * ms:.3f} | {wf[2] * ms:.3f} | {cf[0] * ms:.3f} | "
        f"{cf[1] * ms:.3f} | {cf[2] * ms:.3f} |",
        f"| ratio | {wf[0] / wr[0]:.2f} | {wf[1] / wr[1]:.2f} | {wf[2] / wr[2]:.2f} | {cf[0] / cr[0]:.2f} | "
        f"{cf[1] / cr[1]:.2f} | {cf[2] / cr[2]:.2f} |", "",
        f"The graph path (the block without `linear-residual`, CasADi graph and Jacobian, `solve` alone): median "
        f"{statistics.median(graph) * ms:.1f} ms over 5 (min {min(graph) * ms:.1f}).", "",
        "Agreement with the default backend (largest difference of Theta over its largest entry):", "",
        "| path | wall median ms (5 fits) | max rel. diff. of Theta |", "|---|---|---|",
        f"| numpy normal equations | - | {d_ne:.2e} |",
        f"| graph path (lstsq on the CasADi Jacobian) | - | {d_graph:.2e} |",
    ]
    lines += [f"| ARX fit through {s} | {t * ms:.1f} | {d:.2e} |" for s, t, d in rows]
    lines += ["", "Where the CPU time of a fit goes (median ms per stage, each on a fresh formulation; the rest of the "
              "fit is `solve`'s argument checks, the second `accepts`, the interrupt guard and `ARX.fit`'s covariance "
              "and model):", "",
              "| stage | CPU median ms |", "|---|---|"]
    lines += [f"| {k} | {v * ms:.3f} |" for k, v in stages.items()]
    lines += ["", END]
    section = "\n".join(lines)
    text = a.out.read_text() if a.out.exists() else ""
    if BEGIN in text and END in text:
        text = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _m: section, text, flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    a.out.write_text(text)
    print(section)


if __name__ == "__main__":
    main()
