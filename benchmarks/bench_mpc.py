"""Benchmark of the MPC of :mod:`crident.control.mpc`: one constrained step and a 500-step closed loop.

Usage::

    python benchmarks/bench_mpc.py [--quick] [--out benchmarks/results_mpc.md]

Model0 (2.46) at T = 15 min, PH = 35, MH = 5, Ywt = [1 1], Uwt = [1 1], limits |u| <= 0.008, |du| <= 0.0005,
-0.02 <= y <= [0.012, 0.02] (over the horizon), and a setpoint that changes every 50 samples between
[0.01, -0.01], [-0.01, 0.01] and [0.01, 0.01], so that the limits are active in many steps (about
half; the steady inputs of the first two setpoints are +-0.00714).  The plant is
Model0 itself (exact ZOH state space), simulated sample by sample.

Cases:

* ``step clarabel``: the wall time of each ``MPC.step`` (free response, ``DefaultSolver.update`` of ``q``
  and ``b``, Clarabel's solve, the numpy check of the rows, the bookkeeping) along a 500-step closed loop;
  median, 90th percentile and maximum, Clarabel's own ``solve_time`` and iterations.  Target: <= 2 ms
  median.
* ``step clarabel, skip when inactive``: the same with ``skip_qp_when_inactive=True`` (steps whose
  unconstrained optimum satisfies every limit do not call the solver).
* ``step cvxpy``: the same through the cvxpy backend (parametric DPP problem, CLARABEL inside).
* ``step unconstrained``: the closed-form step (no limits).
* ``sim 500``: the whole 500-step closed-loop simulation including the MPC's construction (prediction
  matrices, the QP's compilation), Clarabel, median over repeats.  Target: <= 2 s.

The share of steps in which a limit is active (the unconstrained plan violates one) is reported.
Prints the Markdown and writes it to ``--out`` (through ``crident.io``).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
from crident.plants.named import model0

import crident.io as cio
from crident.control import MPC

T = 15.0
TUNE: dict[str, Any] = dict(PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[1.0, 1.0])
LIMITS: dict[str, Any] = dict(u_min=-0.008, u_max=0.008, du_min=-0.0005, du_max=0.0005, y_min=[-0.02, -0.02],
                              y_max=[0.012, 0.02])
SETPOINTS = np.array([[0.01, -0.01], [-0.01, 0.01], [0.01, 0.01]])


def setpoint(k: int) -> np.ndarray:
    """The setpoint at sample ``k`` (changes every 50 samples)."""
    return SETPOINTS[(k // 50) % len(SETPOINTS)]


def run_loop(mpc: MPC, N: int, count_active: bool = False) -> dict[str, Any]:
    """Closed loop of ``mpc`` with Model0 for ``N`` samples; times every ``step``."""
    A, B, C, _ = model0().discretize(T)
    x = np.zeros(A.shape[0])
    times, active = [], 0
    for k in range(N):
        y = C @ x
        r = setpoint(k)
        if count_active and mpc.constrained:  # untimed: does the unconstrained plan violate a limit?
            dU, _, _ = mpc.plan(r, y, use_qp=False)
            active += not mpc.limits_hold(dU, y)
        t0 = time.perf_counter()
        u = mpc.step(r, y)
        times.append(time.perf_counter() - t0)
        x = A @ x + B @ u
    log = mpc.log
    return {"times": np.array(times), "active": active / N,
            "statuses": sorted({rec["status"] for rec in log}) if log else ["unconstrained"],
            "iterations": float(np.median([rec["iterations"] for rec in log])) if log else 0.0,
            "solve_time": float(np.median([rec["seconds"] for rec in log])) if log else 0.0,
            "fallbacks": sum(rec["fallback"] is not None for rec in log)}


def step_case(name: str, N: int, target: str, **kw: Any) -> dict[str, Any]:
    mpc = MPC(model0(), T, **TUNE, **kw)
    res = run_loop(mpc, N, count_active=True)
    t = res["times"]
    return {"case": name, "steps": N, "median_ms": 1e3 * float(np.median(t)),
            "p90_ms": 1e3 * float(np.quantile(t, 0.9)),
            "max_ms": 1e3 * float(t.max()), "solver_ms": 1e3 * res["solve_time"], "iterations": res["iterations"],
            "active": res["active"], "statuses": ",".join(res["statuses"]), "fallbacks": res["fallbacks"],
            "target": target}


def sim_case(N: int, repeats: int) -> dict[str, Any]:
    secs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        mpc = MPC(model0(), T, **TUNE, **LIMITS)
        res = run_loop(mpc, N)
        secs.append(time.perf_counter() - t0)
    return {"case": f"sim {N} (clarabel, incl. construction)", "repeats": repeats, "median_s": float(np.median(secs)),
            "max_s": float(max(secs)), "statuses": ",".join(res["statuses"]), "fallbacks": res["fallbacks"],
            "target": "<= 2 s"}


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:  # pragma: no cover
        return "load " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_mpc.md")))
    args = ap.parse_args(argv)
    N = 100 if args.quick else 500
    load_before = uptime()
    steps = [
        step_case("step clarabel", N, "<= 2 ms median", **LIMITS),
        step_case("step clarabel, skip when inactive", N, "-", skip_qp_when_inactive=True, **LIMITS),
        step_case("step cvxpy", min(N, 200), "-", solver="cvxpy", **LIMITS),
        step_case("step unconstrained (closed form)", N, "-"),
    ]
    sims = [sim_case(500, 2 if args.quick else 5)]
    load_after = uptime()
    import clarabel
    import cvxpy

    md = ["# MPC benchmark", "",
          f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, NumPy "
          f"{np.__version__}, Clarabel {clarabel.__version__}, cvxpy {cvxpy.__version__}; "
          f"{'quick' if args.quick else 'full'} run, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.",
          f"Load before: `{load_before}`; after: `{load_after}` (2 cores shared with other work: a load "
          "average near or above 2 means the timings are inflated).", "",
          "Model0 at T = 15 min, PH = 35, MH = 5, Ywt = [1 1], Uwt = [1 1]; limits |u| <= 0.008, |du| <= 0.0005, "
          "-0.02 <= y <= [0.012 0.02] (soft, the default); the setpoint changes every 50 samples.  QP: 11 variables "
          "(10 moves, the slack), 181 rows.", "",
          "| case | steps | median ms/step | p90 ms | max ms | solver ms (median) | iterations (median) "
          "| steps with an active limit | statuses | fallbacks | target |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in steps:
        md.append(f"| {r['case']} | {r['steps']} | {r['median_ms']:.3f} | {r['p90_ms']:.3f} | {r['max_ms']:.3f} "
                  f"| {r['solver_ms']:.3f} | {r['iterations']:.0f} | {100 * r['active']:.0f} % | {r['statuses']} "
                  f"| {r['fallbacks']} | {r['target']} |")
    md += ["", "| case | repeats | median s | max s | statuses | fallbacks | target |", "|---|---|---|---|---|---|---|"]
    for r in sims:
        md.append(f"| {r['case']} | {r['repeats']} | {r['median_s']:.3f} | {r['max_s']:.3f} | {r['statuses']} "
                  f"| {r['fallbacks']} | {r['target']} |")
    md += ["", "`solver ms` is the update plus solve inside `ParametricSolver.solve` (Clarabel's own "
           "`solve_time` is below it; 0 when more than half of the steps skip the solve); `ms/step` adds the "
           "free response, the numpy check of the 181 rows and the bookkeeping.  Clarabel takes no warm start "
           "(interior point): every step iterates from its own initial point; what is reused is the solver "
           "object (its KKT structure and symbolic factorisation).", ""]
    text = "\n".join(md)
    print(text)
    cio.atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
