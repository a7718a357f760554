"""Benchmark of a constrained design at the thesis' largest sizes (issue #7).

The Jacobsen-Skogestad column (thesis Chapter 4, Table 11): modified zippered layout, ``T = 8`` min,
``gamma = 70``, amplitude ``0.00118``, ``min max CF(u, y)`` with ``|du| <= 0.8``, ``|y| <= 0.007`` and
``|dy| <= 0.0065``, at stage 1 (``Ns = 916``, ``ns = na = 78``) and stage 3a (``Ns = 316``,
``ns = na = 27``), one Ipopt start through :func:`crident.solvers.solve`'s ``ipopt`` backend
(:func:`crident.solvers.ipopt.compile_casadi`).

Usage::

    python benchmarks/bench_large.py [--sizes 316 916] [--config default amd ...] [--seed 0]
                                     [--out benchmarks/results_large.md]

Every (size, configuration) runs in its own subprocess (so that the thread count of the BLAS under
MUMPS, read when the library loads, can differ) and reports: the graph build (``formulation.build``
with CasADi MX), the ``nlpsol`` construction (derivative generation), Ipopt's iterations, the time in
function evaluations (CasADi ``t_proc_nlp_*``) and in the linear solver (Ipopt's
``print_timing_statistics``: ``PDSystemSolverTotal``), the process user and sys CPU time, the peak
resident memory, the machine load (``/proc/loadavg``) before and after, the crest factor and the
largest residual of the verification.  The machine is shared: compare CPU times, not only wall times.

Configurations (``--config``):

``default``   the backend's options, the BLAS threads left to the environment;
``threads1``  ``OPENBLAS_NUM_THREADS = OMP_NUM_THREADS = 1``;
``amd``       ``threads1`` and ``ipopt.mumps_pivot_order = 0`` (approximate minimum degree);
``amd-noscale`` ``amd`` and no MUMPS scaling (``mumps_scaling = mumps_permuting_scaling = 0``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONFIGS: dict[str, tuple[dict[str, str], dict[str, object]]] = {
    "default": ({}, {}),
    "threads1": ({"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}, {}),
    "amd": ({"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}, {"ipopt.mumps_pivot_order": 0}),
    "amd-noscale": ({"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
                    {"ipopt.mumps_pivot_order": 0, "ipopt.mumps_scaling": 0, "ipopt.mumps_permuting_scaling": 0}),
}

SIZES = {316: 27, 916: 78}


def problem(Ns: int):
    """The Table 11 design of size ``Ns`` (316 or 916) as a :class:`~crident.formulations.Formulation`."""
    from crident.formulations.named import min_max_cf
    from crident.plants import jacobsen_skogestad

    from crident.signals.layouts import modified_zippered

    ns = SIZES[Ns]
    L = modified_zippered(2, Ns, 8.0, ns, na=ns, gamma=70.0, amplitude=0.00118)
    return min_max_cf(L, jacobsen_skogestad(), max_du=0.8, max_abs_y=0.007, max_dy=0.0065)


def child(Ns: int, options: dict[str, object], seed: int) -> dict[str, object]:
    """One start in this process; returns the measurements."""
    import resource

    import casadi as ca
    import numpy as np
    from crident.formulations.algebra import CasadiOps, VariableVector, constraint_bounds
    from crident.solvers.ipopt import DEFAULT_OPTIONS

    load0 = Path("/proc/loadavg").read_text().split()[:3]
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    f = problem(Ns)
    t0 = time.perf_counter()
    ctx = f.build(CasadiOps("MX"))
    vec = VariableVector.of(ctx)
    g = ca.vertcat(*[c.lhs for c in ctx.constraints])
    lbg, ubg = constraint_bounds(ctx)
    t_graph = time.perf_counter() - t0
    logf = tempfile.NamedTemporaryFile(suffix=".ipopt.txt", delete=False).name
    opts = {**DEFAULT_OPTIONS, **options, "ipopt.print_timing_statistics": "yes", "ipopt.output_file": logf,
            "ipopt.file_print_level": 5}
    t1 = time.perf_counter()
    solver = ca.nlpsol("bench", "ipopt", {"x": ca.vertcat(*vec.exprs), "f": ctx.objective, "g": g}, opts)
    t_nlpsol = time.perf_counter() - t1
    x0 = f.initial_point(np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0]))
    x0 = f.complete(x0)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    t2 = time.perf_counter()
    sol = solver(x0=vec.pack(x0), lbx=vec.lbx, ubx=vec.ubx, lbg=lbg, ubg=ubg)
    t_solve = time.perf_counter() - t2
    r2 = resource.getrusage(resource.RUSAGE_SELF)
    st = solver.stats()
    ev = f.evaluate(vec.unpack(np.asarray(sol["x"]).reshape(-1)))
    log = Path(logf).read_text()
    os.unlink(logf)

    def stat(name: str) -> float:
        m = re.search(rf"^\s*{name}\.*:\s*([0-9.]+)", log, re.M)
        return float(m.group(1)) if m else float("nan")

    nnz = {k: int(v) for k, v in re.findall(r"Number of nonzeros in (\S.*?)\.*:\s*(\d+)", log)}
    return {
        "Ns": Ns, "n_lines": int(f.signal.layout.n_lines), "n_x": vec.size, "n_g": int(g.shape[0]), "nnz": nnz,
        "graph_s": t_graph, "nlpsol_s": t_nlpsol, "solve_s": t_solve,
        "build_cpu_s": (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime),
        "solve_user_s": r2.ru_utime - r1.ru_utime, "solve_sys_s": r2.ru_stime - r1.ru_stime,
        "iterations": int(st["iter_count"]), "status": str(st["return_status"]),
        "t_fun_s": sum(float(v) for k, v in st.items() if k.startswith("t_proc_nlp_")),
        "t_linsol_s": stat("PDSystemSolverTotal"), "t_ipopt_cpu_s": stat("OverallAlgorithm"),
        "t_backsolve_s": stat("LinearSystemBackSolve"),
        "cf": float(ev.objective), "max_residual": float(ev.max_residual),
        "peak_rss_mb": r2.ru_maxrss / 1024.0, "load_before": " ".join(load0),
        "load_after": " ".join(Path("/proc/loadavg").read_text().split()[:3]),
    }


def run(Ns: int, config: str, seed: int) -> dict[str, object]:
    env_extra, options = CONFIGS[config]
    env = {**os.environ, **env_extra}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, __file__, "--child", str(Ns), json.dumps(options), str(seed)],
                         env=env, capture_output=True, text=True, check=True)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["config"] = config
    row["wall_total_s"] = time.perf_counter() - t0
    return row


def table(rows: list[dict[str, object]]) -> str:
    head = ("| Ns | config | lines | graph s | nlpsol s | solve wall s | solve user s | solve sys s | iters "
            "| fun eval s | lin. solver s | CF | max resid | peak MB | load before/after |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(
        f"| {r['Ns']} | {r['config']} | {r['n_lines']} | {r['graph_s']:.2f} | {r['nlpsol_s']:.2f} "
        f"| {r['solve_s']:.1f} | {r['solve_user_s']:.1f} | {r['solve_sys_s']:.1f} | {r['iterations']} "
        f"| {r['t_fun_s']:.1f} | {r['t_linsol_s']:.1f} | {r['cf']:.4f} | {r['max_residual']:.1e} "
        f"| {r['peak_rss_mb']:.0f} | {r['load_before']} / {r['load_after']} |\n"
        for r in rows)
    return head + body


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        print(json.dumps(child(int(argv[1]), json.loads(argv[2]), int(argv[3]))))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[316, 916], choices=sorted(SIZES))
    ap.add_argument("--config", nargs="+", default=["default", "amd"], choices=sorted(CONFIGS))
    ap.add_argument("--seed", type=int, default=0, help="seed of the start (SeedSequence(seed).spawn(1)[0])")
    ap.add_argument("--out", default=None, help="append the Markdown table to this file")
    args = ap.parse_args(argv)
    rows = []
    for Ns in args.sizes:
        for cfg in args.config:
            rows.append(run(Ns, cfg, args.seed))
            print(json.dumps(rows[-1]), flush=True)
    md = (f"\n### bench_large {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, seed {args.seed}, "
          f"{os.cpu_count()} cores\n\n" + table(rows))
    print(md)
    if args.out:
        with open(args.out, "a") as fh:
            fh.write(md)


if __name__ == "__main__":
    main()
