"""Benchmark of one weighted equation-error MFD fit of the Shell case (3.81) through the registry.

Usage::

    python benchmarks/bench_mfd.py [--repeats 21] [--out benchmarks/results_mfd.md]

The fit: ``crident.estimation.MFDFit(1, 1, 1, solver=...).fit`` (order [na = nb = nd = 1] of Section 7.2, full
``A``) on the exact sampled response of the modified Shell plant (3.81) at ``T = 4`` min, ``Ns = 698`` on the
20 lines ``k = 1..20`` zippered between the two inputs (odd lines input 1, even lines input 2; not the
thesis' design grid), with seeded elementwise weights in [0.5, 2].  Wall time of the whole call (building the
formulation, solving, verifying) per backend, and the largest difference of ``theta`` from ``lstsq``'s.
The machine and its load average are recorded with the results.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from crident.plants import shell_ch3_modified
from timing import wall_times

from crident.estimation import MFDFit


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_mfd.md"))
    a = ap.parse_args()
    T, Ns = 4.0, 698
    k = np.arange(1, 21)
    w = 2 * np.pi * k / (Ns * T)
    G = shell_ch3_modified().line_response(k, Ns, T)
    ex = np.zeros((20, 2), dtype=bool)
    ex[np.arange(20), np.arange(20) % 2] = True
    W = np.random.default_rng(0).uniform(0.5, 2.0, G.shape)
    ref = MFDFit(1, 1, 1).fit(G, w, T, weights=W, excited=ex).theta_
    rows = []
    for solver in ("lstsq", "clarabel", "cvxpy"):
        ts = wall_times(lambda s=solver: MFDFit(1, 1, 1, solver=s).fit(G, w, T, weights=W, excited=ex), a.repeats)
        th = MFDFit(1, 1, 1, solver=solver).fit(G, w, T, weights=W, excited=ex).theta_
        rows.append((solver, statistics.median(ts), min(ts), max(ts), float(np.max(np.abs(th - ref)))))
    load = os.getloadavg()
    lines = ["# Weighted MFD fit (Shell (3.81), 2x2, order 1, 20 lines) timings", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
             f"{platform.python_version()}, numpy {np.__version__}; load average {load[0]:.2f} / {load[1]:.2f} / "
             f"{load[2]:.2f} (the 2 cores are shared with other engineers' runs: timings are of a loaded machine); "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {a.repeats} repeats.", "",
             "Equation-error step only (the first Sanathanan-Koerner step), 8 parameters, 40 real equations per "
             "output. The issue's target is one weighted fit under 1 s.", "",
             "| solver | median s | min s | max s | max abs. diff. of theta from lstsq |",
             "|---|---|---|---|---|"]
    lines += [f"| {s} | {m:.4f} | {lo:.4f} | {hi:.4f} | {d:.2e} |" for s, m, lo, hi, d in rows]
    lines.append("")
    a.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
