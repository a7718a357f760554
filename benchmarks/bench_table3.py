"""Benchmark of the Table 3 closed-loop design (:func:`crident.reproduce.table3.design`).

Usage::

    python benchmarks/bench_table3.py [--repeats 3] [--seeds 0] [--solver ipopt] [--out benchmarks/results_table3.md]

Each run is the whole design in a fresh subprocess (model build, CasADi/Pyomo compilation, one seeded
Ipopt start, verification): Model0 under the (2.132) PI with decoupler, ``Ns = 210``, 52 primary and 52
snow lines, ``min max CF(u, y)`` with the four limits 0.5 (target of issue #9: the design in at most 60 s
on 2 cores).  Reported per seed: the median and spread of the wall time over the repeats, the compile and
solve seconds, Ipopt iterations, the objective, whether every CF(u, y) is at or below the thesis' 1.3454
+ 2 %, and the largest limit residual; the load average before and after, since the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from crident.io import atomic_write_text

CHILD = """
import json, sys, time, resource
from crident.reproduce import table3
t0 = time.perf_counter()
d = table3.design(seed=int(sys.argv[1]), solver=sys.argv[2])
wall = time.perf_counter() - t0
r = d["result"]
cf = [d["cf"][k] for k in ("u1", "u2", "y1", "y2")]
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"wall": wall, "compile": r.compile_seconds, "solve": r.solve_seconds, "iterations": r.iterations,
                  "objective": d["objective"], "status": d["status"], "ok": d["ok"],
                  "target_met": max(cf) <= table3.TARGET, "max_limit_residual": max(d["limit_residuals"].values()),
                  "cpu": ru.ru_utime + ru.ru_stime}))
"""


def run_once(seed: int, solver: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(seed), solver], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", default="0", help="comma-separated seeds")
    ap.add_argument("--solver", default="ipopt")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_table3.md")))
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    load0 = os.getloadavg()
    rows = []
    for seed in seeds:
        runs = [run_once(seed, args.solver) for _ in range(args.repeats)]
        walls = [r["wall"] for r in runs]
        first = runs[0]
        rows.append((seed, float(np.median(walls)), min(walls), max(walls),
                     float(np.median([r["compile"] for r in runs])), float(np.median([r["solve"] for r in runs])),
                     float(np.median([r["cpu"] for r in runs])), first["iterations"], first["objective"],
                     first["status"], first["ok"], first["target_met"], first["max_limit_residual"]))
        print(rows[-1], flush=True)
    load1 = os.getloadavg()
    head = (f"# Table 3 design benchmark\n\nMachine: {platform.machine()}, {os.cpu_count()} cores (shared by four "
            f"engineers' jobs at the time), Python {platform.python_version()}, NumPy {np.__version__}; load average "
            f"{load0[0]:.2f} before and {load1[0]:.2f} after ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); "
            f"solver {args.solver}; {args.repeats} runs per seed, each a fresh subprocess (build, compilation, one "
            "start, verification).\n\n")
    table = ["| seed | wall median (s) | wall min-max (s) | compile (s) | solve (s) | CPU (s) | iterations "
             "| max CF(u, y) | status | ok | <= 1.3454 x 1.02 | max limit residual | target 60 s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for seed, med, lo, hi, comp, sol, cpu, it, obj, st, ok, met, res in rows:
        table.append(f"| {seed} | {med:.1f} | {lo:.1f}-{hi:.1f} | {comp:.1f} | {sol:.1f} | {cpu:.1f} | {it} "
                     f"| {obj:.4f} | {st} | {ok} | {met} | {res:.1e} | {'met' if med <= 60 else 'missed'} |")
    text = head + "\n".join(table) + "\n"
    print(text)
    atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
