"""Benchmark: one start of the Model0 Weyl design at L = 6 (168 vectors, 336 rows of 2 Ns terms).

The model of ``crident reproduce weyl-model0`` (its default :class:`~crident.reproduce.weyl_model0.Settings`:
T = 15 min, Ns = 90, ns = 7 groups, 28 lines, |u| <= 1, |du| <= 0.5, |y| <= 1, |dy| <= 0.5, box C_y = 1,
eps = 1e-3; ``--Ns 210 --ns 17`` for the Table 2 grid), one seeded start scaled into the limits, Ipopt.  Per
seed and variant: wall and CPU time of ``solvers.solve`` (build, compile, solve, verify), the iterations,
status, ``t``, the uniformity metrics, and where Ipopt's CPU time goes (its own ``t_proc_nlp_*`` counters of
the Hessian, the Jacobian and the constraints; the rest is Ipopt itself, mostly the KKT factorisation).

Variants (``--variants``, comma-separated):

* ``shipped``: the model as ``weyl_design`` builds it (exact Hessian).
* ``lbfgs``: the same model with ``ipopt.hessian_approximation = limited-memory``.
* ``half``: ``half=True`` (one ``l`` of each ``+-l`` pair, 252 rows, the same feasible set).
* ``mean``: ``mean=True`` (the sums divided by ``Ns``).

Run ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_weyl.py --seeds 0,1,2 --variants shipped,lbfgs
[--L 6] [--Ns 90 --ns 7] [--out benchmarks/results_weyl.md]``; the Markdown (with the load average before
and after and ``uptime``) is written to ``--out`` and printed; the text after the line ``<!-- notes -->`` of an
existing ``--out`` is kept.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from crident.plants import model0

from crident import formulations as F
from crident import solvers
from crident.reproduce import weyl_model0 as W

VARIANTS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "shipped": ({}, {}),
    "lbfgs": ({}, {"ipopt.hessian_approximation": "limited-memory"}),
    "half": ({"half": True}, {}),
    "mean": ({"mean": True}, {}),
}
"""Per variant: keywords of ``weyl_design`` and Ipopt options."""

NOTES = "<!-- notes -->"


def one(seed: int, L: int, s: W.Settings, variant: str) -> dict[str, Any]:
    kw, opts = VARIANTS[variant]
    f = F.weyl_design(s.layout(), model0(), L=L, eps=s.exp1_eps, box=s.box, **s.limits(), **kw)
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    x0 = F.weyl_start_points(lay, 1, seed=seed, formulation=f)
    w0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.SolveWarning)
        res = solvers.solve(f, "ipopt", x0=x0, seed=seed, options=opts or None)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    _u, y = W.second_cycle(res, s)
    m = W.metrics(y, s)
    st = res.stats
    ev = {k: float(st.get(f"t_proc_nlp_{k}", 0.0)) for k in ("hess_l", "jac_g", "g", "f", "grad_f")}
    blk = next(b for b in f.blocks if isinstance(b, F.WeylDiscrepancy))
    nW = blk.vectors(2).shape[0]
    rows = nW * (2 + int(blk.half or blk.two_sided) + int(blk.two_sided))  # cos, sin upper (+ sin, cos lower)
    return {"variant": variant, "seed": seed, "L": L, "vectors": nW, "rows": rows, "wall": wall, "cpu": cpu,
            "compile": res.compile_seconds, "solve": res.solve_seconds, "iterations": res.iterations,
            "status": res.status, "ok": res.ok, "t": res.objective, "t_sum": res.objective * (s.Ns if blk.mean else 1),
            "l2_star": m["l2_star"], "max_S": m["largest_weyl_sum"], "occupancy": m["occupancy"],
            "max_residual": res.max_residual, "hess": ev["hess_l"], "jac": ev["jac_g"],
            "evals": sum(ev.values())}


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return "uptime not available"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--variants", default="shipped")
    ap.add_argument("--L", type=int, default=6)
    ap.add_argument("--Ns", type=int, default=W.Settings.Ns)
    ap.add_argument("--ns", type=int, default=W.Settings.ns)
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("results_weyl.md"))
    args = ap.parse_args()
    variants = [v.strip() for v in args.variants.split(",")]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variants {unknown}; known: {sorted(VARIANTS)}")
    s = W.Settings(Ns=args.Ns, ns=args.ns)
    seeds = [int(sd) for sd in args.seeds.split(",")]
    load0, up0 = os.getloadavg(), _uptime()
    rows = [one(sd, args.L, s, v) for sd in seeds for v in variants]  # variants interleaved: the same load
    load1, up1 = os.getloadavg(), _uptime()
    md = [f"# Weyl design benchmark (Model0, L = {args.L}, Ns = {s.Ns}, ns = {s.ns}, one start per seed)", "",
          f"Machine: {platform.machine()}, {os.cpu_count()} cores shared with other engineers' jobs, Python "
          f"{platform.python_version()}, NumPy {np.__version__}, OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; solver ipopt "
          f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}).", "",
          f"- load average {load0[0]:.2f} before and {load1[0]:.2f} after (2 cores: above 2 the job shares them);",
          f"- `uptime` before: `{up0}`", f"- `uptime` after: `{up1}`", "",
          "Times per start in seconds. `evals`: Ipopt's CPU time in the model's functions (`hess`: Hessian of the "
          "Lagrangian, `jac`: constraint Jacobian); the rest of the CPU time is Ipopt itself.", "",
          "| variant | seed | W vectors | Weyl rows | wall | CPU | solve | evals | hess | jac | iterations | status | "
          "ok | t (plain sum) | max abs S(l), L=6 | L2-star | occupancy | wall <= 60 s |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['variant']} | {r['seed']} | {r['vectors']} | {r['rows']} | {r['wall']:.1f} | {r['cpu']:.1f} | "
                  f"{r['solve']:.1f} | {r['evals']:.1f} | {r['hess']:.1f} | {r['jac']:.1f} | {r['iterations']} | "
                  f"{r['status']} | {r['ok']} | {r['t_sum']:.4g} | {r['max_S']:.4f} | {r['l2_star']:.4f} | "
                  f"{r['occupancy']:.2f} | {'met' if r['wall'] <= 60 else 'missed'} |")
    md += ["", "| variant | median wall (s) | median CPU (s) | median iterations | median t | median L2-star |",
           "|---|---|---|---|---|---|"]
    for v in variants:
        rs = [r for r in rows if r["variant"] == v]
        md.append(f"| {v} | {np.median([r['wall'] for r in rs]):.1f} | {np.median([r['cpu'] for r in rs]):.1f} | "
                  f"{np.median([r['iterations'] for r in rs]):.0f} | {np.median([r['t_sum'] for r in rs]):.4g} | "
                  f"{np.median([r['l2_star'] for r in rs]):.4f} |")
    text = "\n".join(md) + "\n"
    notes = ""
    if args.out.exists() and NOTES in args.out.read_text():
        notes = args.out.read_text().split(NOTES, 1)[1]
    args.out.write_text(text + "\n" + NOTES + notes)
    print(text)


if __name__ == "__main__":
    main()
