"""Benchmark of ARX estimation through the registry and of one fig35 evaluation.

Usage::

    python benchmarks/bench_arx.py [--repeats 21] [--out benchmarks/results_arx.md]

Parts:

* **ARX fit** (``crident.estimation.ARX(2, 2, 1, solver=...).fit``) on a noisy Model0 record of two kept
  cycles of the Table 2 modified zippered layout at a seeded start point (420 samples, 16 parameters), per
  backend (``lstsq``, ``clarabel``, ``cvxpy``): median and spread of the wall time of the whole call (building
  the formulation, solving, verifying), and the largest relative difference of Theta from numpy's ``lstsq``.
* **One fig35 evaluation** (``crident.reproduce.fig35.evaluate``: experiment, fit, PI design, 100-sample
  tracking test through ``crident.control.simulate_loop``): median wall time.

The machine and its load average are recorded with the results.  The section ``bench_lstsq.py`` writes (N = 3000
against numpy's normal equations) is kept.
"""

from __future__ import annotations

import argparse
import re
import statistics
import time
from pathlib import Path

import numpy as np
from crident.plants.arx import arx_regressors
from timing import shared_machine, wall_times

from crident.estimation import ARX
from crident.reproduce import fig35


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_arx.md"))
    a = ap.parse_args()
    u_cycle, _ = fig35.table2_signal("case2", fig35.Settings.quick())
    u, y = fig35.experiment("case2", u_cycle, fig35.SNR_DB, 0)
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    ref = np.linalg.lstsq(Phi, Y, rcond=None)[0]
    rows = []
    for solver in ("lstsq", "clarabel", "cvxpy"):
        ts = wall_times(lambda s=solver: ARX(2, 2, 1, solver=s).fit(u, y, T=fig35.T), a.repeats)
        th = ARX(2, 2, 1, solver=solver).fit(u, y, T=fig35.T).theta_
        diff = float(np.max(np.abs(th - ref)) / np.max(np.abs(ref)))
        rows.append((solver, statistics.median(ts), min(ts), max(ts), diff))
    ev = wall_times(lambda: fig35.evaluate("case2", "noisy", u_cycle, 1), a.repeats)
    lines = ["# ARX estimation and fig35 evaluation timings", "",
             shared_machine() + "; "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {a.repeats} repeats.", "",
             f"ARX [2, 2, 1] on {u.shape[0]} samples of Model0 (2 outputs, 16 parameters), SNR -10 dB:", "",
             "| solver | median s | min s | max s | max rel. diff. of Theta from numpy lstsq |",
             "|---|---|---|---|---|"]
    lines += [f"| {s} | {m:.4f} | {lo:.4f} | {hi:.4f} | {d:.2e} |" for s, m, lo, hi, d in rows]
    lines += ["", "One fig35 evaluation (experiment, fit, PI design, tracking test): median "
              f"{statistics.median(ev):.4f} s (min {min(ev):.4f}, max {max(ev):.4f}).", ""]
    old = a.out.read_text() if a.out.exists() else ""
    keep = re.search(r"<!-- bench_lstsq -->.*?<!-- /bench_lstsq -->", old, flags=re.S)  # bench_lstsq.py's part
    a.out.write_text("\n".join(lines) + (f"\n{keep.group(0)}\n" if keep else ""))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
