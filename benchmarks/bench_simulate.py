"""Benchmark of :func:`crident.control.simulate_loop` (closed-loop time simulation).

Usage::

    python benchmarks/bench_simulate.py [--repeats 15] [--out benchmarks/results_simulate.md]

Cases, each a setpoint step with input/output disturbances and seeded measurement noise:

* ``model0-pi``: Model0 (2.46) under the (2.132) PI with decoupler, T = 15, 500 steps (target of issue #9 for a
  500-step closed-loop simulation: <= 2 s; that target is meant for the MPC, this is the linear-controller
  baseline);
* ``shell-pi``: the Shell fractionator (2.103, delays as delay-line states) under a PI with decoupler, T = 4,
  500 steps;
* ``model0-pi-5000``: as ``model0-pi`` with 5000 steps;
* ``unstable``: Model0 under a PI 100 times too strong: only the pole check runs.

Prints a Markdown table (median and max wall time over the repeats) and writes it to ``--out``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
from crident.plants import model0, shell_fractionator

from crident.control import pi_controller, simulate_loop
from crident.io import atomic_write_text


def cases() -> list[tuple[str, object, object, float, int]]:
    P0, Ps = model0(), shell_fractionator()
    C0 = pi_controller(P0)
    return [
        ("model0-pi", P0, C0, 15.0, 500),
        ("shell-pi", Ps, pi_controller(Ps, lam=20.0, tau=60.0, T=4.0), 4.0, 500),
        ("model0-pi-5000", P0, C0, 15.0, 5000),
        ("unstable", P0, C0.series(100.0 * np.eye(2)), 15.0, 500),
    ]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_simulate.md")))
    args = ap.parse_args()
    load = os.getloadavg()
    rows = []
    for name, P, C, T, N in cases():
        r = np.zeros((N, 2))
        r[10:, 0] = 1.0
        d_u, d_y = np.full(2, 0.01), np.full(2, -0.02)
        times, res = [], None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = simulate_loop(P, C, r, T=T, d_u=d_u, d_y=d_y, noise=[0.01, 0.01], seed=1)
            times.append(time.perf_counter() - t0)
        n_states = P.n_states(T) + C.n
        rows.append((name, N, n_states, res.stable, float(np.median(times)), float(np.max(times))))
    head = (f"# simulate_loop benchmark\n\nMachine: {platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, NumPy {np.__version__}; load average {load[0]:.2f} at the start of the "
            f"table ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); {args.repeats} repeats per case.\n\n")
    table = ["| case | steps | loop states | stable | median (ms) | max (ms) | target |",
             "|---|---|---|---|---|---|---|"]
    for name, N, n, stable, med, mx in rows:
        target = "<= 2000 ms" if N == 500 and stable else "-"
        table.append(f"| {name} | {N} | {n} | {stable} | {1e3 * med:.2f} | {1e3 * mx:.2f} | {target} |")
    text = head + "\n".join(table) + "\n"
    print(text)
    atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
