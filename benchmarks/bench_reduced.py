"""Benchmark of the reduced-space backends ``reduced-sqp`` (through ``solver="auto"``) and ``reduced-al`` against
Ipopt (issue 21).

The Jacobsen-Skogestad design of Table 11's stage 1: modified zippered layout, ``Ns = 916``,
``ns = na = 78``, ``T = 8`` min, ``gamma = 70``, direction ``[1, 1]``, ``hf = 0.1`` power-weighted,
amplitude ``0.00118``; ``min max CF(u, y)`` with ``|du| <= 0.8``, ``|y| <= 0.007``, ``|dy| <= 0.0065``
(:func:`crident.formulations.named.min_max_cf`).  Every method starts from the same seeded phases and is
solved through :func:`crident.solvers.solve`, so every number is the registry's verified one.

Usage::

    python benchmarks/bench_reduced.py [--Ns 316 916 2048 8192] [--seeds 0 1 2] [--methods auto reduced-al]
                                       [--ipopt-json FILE] [--no-ipopt] [--out benchmarks/results_reduced.md]
                                       [--append] [--options '{"warm_iter": 100}'] [--eval]
                                       [--options-for reduced-al '{"polish": "none"}']
                                       [--max-sqp-cpu 1200]

Sizes: ``Ns = 916`` is the issue's case (78 lines per channel); ``316`` keeps 27 lines at the same amplitude
(the earlier benchmark's definition); ``2048`` and ``8192`` keep the band (``ns = 78 Ns / 916`` lines) and scale
the amplitude by ``sqrt(78 / ns)``, so the signals' rms, and so how much the limits bind, stay those of 916.

Ipopt takes about 80 s of CPU per start at ``Ns = 916`` (plus the CasADi compilation), so its results are
kept in ``--ipopt-json`` (default ``benchmarks/results_reduced_ipopt.json``) and read back on later runs
(delete the file, or pass ``--rerun-ipopt``, to run it again).  CPU seconds are the process' own
(``time.process_time``), with ``OPENBLAS_NUM_THREADS=1`` set before numpy loads; peak RSS is the process'
``ru_maxrss`` after the row (a running maximum over the rows before it, imports included).

Before ``auto`` (when it picks ``reduced-sqp``) or ``reduced-sqp`` runs, :func:`sqp_estimate` estimates the CPU
and the memory of its dense QPs from the model's size and one timed normal-matrix factorisation on this machine;
a method whose estimate exceeds ``--max-sqp-cpu`` seconds (default 1200) or half the available memory is skipped,
the estimate written in its row, before any of its work.  ``--eval`` adds the evaluator's cost: the median CPU
and wall time of one value and gradient of the warm start's objective (the augmented Lagrangian of the lp-8
surrogate and every limit row) at the seeded start.  ``--append`` adds the run as a new dated section of
``--out`` instead of replacing the file.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from crident.solvers.reduced_sqp import QP_ROWS_PER_SAMPLE  # noqa: E402

HERE = Path(__file__).resolve().parent
SIZES = {316: 27, 916: 78, 2048: 174, 8192: 698}
AMPLITUDE = 0.00118
IPOPT_SIZES = (316, 916)
"""Sizes at which Ipopt runs as the reference (above them it would take 10-50 minutes a start)."""
ROWS_PER_SAMPLE = QP_ROWS_PER_SAMPLE
"""QP rows per sample of ``Ns`` the SQP selects (the library's estimate: about 650-720 measured at 916, about 1500
at 2048)."""
QP_ITERATIONS = (50, 100, 200)
"""SQP iterations (low, central, high) the estimate assumes: 26-112 measured at 916, 56-177 at 2048."""
IP_PER_QP = 11
"""Interior-point iterations per QP (10.2-11.7 measured at 916 and 2048)."""


def amplitude(Ns: int) -> float:
    """The primary lines' amplitude at ``Ns``: 0.00118 up to 916, scaled by ``sqrt(78 / ns)`` above (same rms)."""
    return AMPLITUDE if Ns <= 916 else AMPLITUDE * float(np.sqrt(78.0 / SIZES[Ns]))


def problem(Ns: int):
    """The Table 11 design at ``Ns`` (a key of :data:`SIZES`) as a formulation."""
    from crident.formulations.named import min_max_cf
    from crident.plants import jacobsen_skogestad

    from crident.signals.layouts import modified_zippered

    ns = SIZES[Ns]
    L = modified_zippered(2, Ns, 8.0, ns, na=ns, gamma=70.0, direction=[1.0, 1.0], hf=0.1, coefficient="power",
                          amplitude=amplitude(Ns))
    return min_max_cf(L, jacobsen_skogestad(), max_du=0.8, max_abs_y=0.007, max_dy=0.0065)


def start(f, seed: int) -> dict[str, np.ndarray]:
    """The seeded start every method takes: the multisine's phases of ``initial_point``."""
    x0 = f.initial_point(np.random.default_rng(np.random.SeedSequence(seed)))
    return {k: v for k, v in x0.items() if k.endswith(".phase")}


def run(f, solver: str, x0: dict[str, np.ndarray], options: dict | None = None) -> dict[str, object]:
    """One verified start through the registry; CPU and wall seconds of the whole call."""
    from crident.solvers import solve

    c0, w0 = time.process_time(), time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = solve(f, solver=solver, x0=x0, starts=1, options=options)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    lim = {k: v for k, v in r.residuals.items() if k.startswith("limit_")}
    return {"solver": r.solver, "status": r.status, "ok": bool(r.ok), "cf": float(r.objective),
            "max_residual": float(r.max_residual), "max_limit_residual": max(lim.values(), default=0.0),
            "cpu_s": cpu, "wall_s": wall, "solve_s": float(r.solve_seconds), "compile_s": float(r.compile_seconds),
            "iterations": int(r.iterations),
            "stats": {k: (v if not isinstance(v, dict) else
                          {kk: vv for kk, vv in v.items() if isinstance(vv, (int, float, str))})
                      for k, v in r.stats.items() if isinstance(v, (int, float, str, dict))}}


def peak_rss_mb() -> float:
    """The process' peak resident set so far, MB (``ru_maxrss``, kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def available_bytes() -> float:
    """``MemAvailable`` of ``/proc/meminfo`` (inf where there is none)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return float("inf")


def sqp_estimate(f) -> dict[str, float]:
    """CPU seconds and bytes of ``reduced-sqp``'s dense QPs on ``f``, estimated before any of its work.

    ``m = ROWS_PER_SAMPLE * Ns`` rows, ``n + 2`` columns; one interior-point iteration is timed once here on
    random data of that size: the row scaling, one BLAS ``syrk`` of the ``n x n`` normal matrix and its LAPACK
    Cholesky factorisation (what :func:`crident.solvers.reduced_sqp.dense_qp` does per iteration, its other
    work being ``O(m n)``).  CPU = that time x :data:`IP_PER_QP` x :data:`QP_ITERATIONS` (low, central, high).
    Memory: the dense rows, their scaled copy and the Jacobian blocks (``3 m (n + 2)`` doubles) and the normal
    matrix and its factor (``2 (n + 2)^2``).
    """
    from crident.solvers.reduced_sqp import qp_memory_estimate, sqp_space
    from scipy.linalg.blas import dsyrk
    from scipy.linalg.lapack import dpotrf

    space = sqp_space(f)
    n = space.n + 2
    m = int(ROWS_PER_SAMPLE * space.Ns)
    nbytes = float(qp_memory_estimate(space))  # the library's own estimate (its refusal above the memory budget)
    out = {"n": float(space.n), "rows": float(m), "bytes": nbytes, "ip_s": float("nan")}
    if nbytes > 0.5 * available_bytes():
        return out
    rng = np.random.default_rng(0)
    A = rng.standard_normal((m, n))
    d = rng.uniform(0.5, 2.0, m)
    c0 = time.process_time()
    B = A * np.sqrt(d)[:, None]
    M = dsyrk(1.0, B.T, trans=0, lower=1)
    M[np.diag_indices(n)] += 1.0 + m
    dpotrf(M, lower=1, clean=0, overwrite_a=1)
    ip = time.process_time() - c0
    out["ip_s"] = ip
    for tag, its in zip(("cpu_low", "cpu", "cpu_high"), QP_ITERATIONS, strict=True):
        out[tag] = ip * IP_PER_QP * its
    return out


def eval_cost(f, seed: int, repeats: int = 50) -> dict[str, float]:
    """Median CPU and wall seconds of one value and gradient of the warm start's objective at the seeded start:
    :class:`~crident.solvers.reduced.AugmentedLagrangian` over :class:`~crident.solvers.reduced.LpSurrogate`
    (``p = 8``) and every limit row (zero multipliers, ``mu = 10``), through ``ReducedSpace.value_grad``; and of
    the samples alone."""
    from crident.solvers.reduced import AugmentedLagrangian, LpSurrogate, ReducedSpace
    from crident.solvers.reduced_al import _row_scales
    from timing import median_wall_cpu

    space = ReducedSpace(f)
    theta = space.theta(start(f, seed))
    al = AugmentedLagrangian(space, LpSurrogate(space, 8.0), [np.zeros((space.Ns, len(r.channels)))
                                                               for r in space.limits], 10.0, _row_scales(space), 1e-5)
    w, c, _ = median_wall_cpu(lambda: space.value_grad(theta, al), repeats)
    ws, cs, _ = median_wall_cpu(lambda: space.samples(theta), repeats)
    return {"n": space.n, "vg_cpu_ms": 1e3 * c, "vg_wall_ms": 1e3 * w, "samples_cpu_ms": 1e3 * cs,
            "samples_wall_ms": 1e3 * ws}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--Ns", type=int, nargs="+", default=[916], choices=sorted(SIZES))
    ap.add_argument("--methods", nargs="+", default=["auto", "reduced-al"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--ipopt-json", type=Path, default=HERE / "results_reduced_ipopt.json")
    ap.add_argument("--rerun-ipopt", action="store_true")
    ap.add_argument("--no-ipopt", action="store_true", help="skip the Ipopt reference (not even from the file)")
    ap.add_argument("--ipopt-only", action="store_true")
    ap.add_argument("--out", type=Path, default=HERE / "results_reduced.md")
    ap.add_argument("--options", type=json.loads, default=None,
                    help="JSON options for the methods other than Ipopt, e.g. '{\"warm_iter\": 100}'")
    ap.add_argument("--options-for", nargs=2, action="append", default=[], metavar=("METHOD", "JSON"),
                    help="JSON options for one method (over --options), e.g. reduced-al '{\"polish\": \"none\"}'")
    ap.add_argument("--append", action="store_true", help="add a dated section to --out instead of replacing it")
    ap.add_argument("--eval", action="store_true", help="also time the evaluator's value and gradient")
    ap.add_argument("--max-sqp-cpu", type=float, default=1200.0,
                    help="skip auto (when it picks reduced-sqp) and reduced-sqp when their estimated CPU exceeds "
                         "this many seconds (default 1200)")
    a = ap.parse_args()
    a.method_options = {m: {**(a.options or {}), **json.loads(j)} for m, j in a.options_for}

    ref: dict[str, dict] = {}
    if not a.no_ipopt and a.ipopt_json.exists() and not a.rerun_ipopt:
        ref = json.loads(a.ipopt_json.read_text())
    rows = []
    evals = []
    for Ns in a.Ns:
        f = problem(Ns)
        if a.eval:
            e = eval_cost(f, a.seeds[0])
            e["Ns"] = Ns
            print("evaluator", e, flush=True)
            evals.append(e)
        for seed in a.seeds:
            key = f"{Ns}/{seed}"
            if not a.no_ipopt and key not in ref and Ns in IPOPT_SIZES:
                print(f"ipopt Ns={Ns} seed={seed} ...", flush=True)
                ref[key] = run(f, "ipopt", start(f, seed))
                a.ipopt_json.write_text(json.dumps(ref, indent=1))
                print(ref[key], flush=True)
            if a.ipopt_only:
                continue
            res = []
            for m in a.methods:
                r = guarded_run(f, m, start(f, seed), a)
                r["method"] = m
                r["peak_rss_mb"] = peak_rss_mb()
                print(Ns, seed, r, flush=True)
                res.append(r)
            rows.append((Ns, seed, res, None if a.no_ipopt else ref.get(key)))
    if not a.ipopt_only:
        write(a, rows, evals)


def guarded_run(f, m: str, x0: dict[str, np.ndarray], a: argparse.Namespace) -> dict[str, object]:
    """:func:`run`, or a skipped row with the estimate when ``m`` would run ``reduced-sqp`` and its estimate
    (:func:`sqp_estimate`) exceeds ``a.max_sqp_cpu`` seconds or half the available memory."""
    from crident.solvers.base import choose

    sqp = m == "reduced-sqp" or (m == "auto" and choose(f) == "reduced-sqp")
    est = None
    if sqp:
        est = sqp_estimate(f)
        print(f"{m}: reduced-sqp estimate {est}", flush=True)
        too_big = est["bytes"] > 0.5 * available_bytes()
        if too_big or est["cpu"] > a.max_sqp_cpu:
            why = (f"memory {est['bytes'] / 1e9:.2f} GB > half of {available_bytes() / 1e9:.1f} GB available"
                   if too_big else
                   f"estimated {est['cpu']:.0f} s CPU ({est['cpu_low']:.0f}-{est['cpu_high']:.0f}) > "
                   f"--max-sqp-cpu {a.max_sqp_cpu:.0f}")
            return {"solver": "reduced-sqp", "status": f"skipped: {why}", "ok": False, "cf": float("nan"),
                    "max_residual": float("nan"), "max_limit_residual": float("nan"), "cpu_s": 0.0, "wall_s": 0.0,
                    "solve_s": 0.0, "compile_s": 0.0, "iterations": 0, "stats": {}, "estimate": est}
    r = run(f, m, x0, a.method_options.get(m, a.options))
    if est is not None:
        r["estimate"] = est
    return r


def write(a: argparse.Namespace, rows: list, evals: list | None = None) -> None:
    load = Path("/proc/loadavg").read_text().split()[:3]
    cmd = (f"`python benchmarks/bench_reduced.py --Ns {' '.join(map(str, a.Ns))} --seeds {' '.join(map(str, a.seeds))} "
           f"--methods {' '.join(a.methods)}{' --options ' + repr(json.dumps(a.options)) if a.options else ''}"
           + "".join(f" --options-for {m} '{j}'" for m, j in a.options_for)
           + f"{' --no-ipopt' if a.no_ipopt else ''}{' --eval' if a.eval else ''}"
           + (f" --max-sqp-cpu {a.max_sqp_cpu:g}" if a.max_sqp_cpu != 1200.0 else "") + "`")
    lines = [
        ("## " + time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime()) + ": " + cmd[1:-1]) if a.append else
        "# Reduced-space backends (`reduced-sqp` through `auto`, `reduced-al`) against Ipopt",
        "",
        f"{cmd}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores shared, load {' '.join(load)}, "
        "OPENBLAS_NUM_THREADS=1.",
        "",
        "Jacobsen-Skogestad, Table 11 stage 1: ns = na lines per channel (78 at Ns = 916), gamma 70, direction "
        "[1, 1], hf 0.1 power-weighted, amplitude 0.00118 (scaled by sqrt(78/ns) above Ns = 916), min max CF(u, y), "
        "|du| <= 0.8, |y| <= 0.007, |dy| <= 0.0065. Each row: one start (the same seeded phases for every method), "
        "through `crident.solvers.solve`, verified by the registry (residuals in signal units). CPU: the process' "
        "CPU seconds of the whole call (Ipopt's includes the CasADi compilation, given apart; Ipopt is read from "
        f"`{a.ipopt_json.name}`, run once).",
        "",
        "| Ns | seed | method | solver | status | ok | CF | CF / Ipopt's | max limit residual | CPU s | wall s | "
        "compile s | iterations | peak RSS MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for Ns, seed, res, ref in rows:
        for m in ([{**ref, "method": "ipopt"}] if ref else []) + res:
            ratio = f"{m['cf'] / ref['cf']:.4f}" if ref else "-"
            rss = f"{m['peak_rss_mb']:.0f}" if "peak_rss_mb" in m else "-"
            lines.append(f"| {Ns} | {seed} | {m['method']} | {m['solver']} | {m['status']} | {m['ok']} | "
                         f"{m['cf']:.4f} | {ratio} | {m['max_limit_residual']:.2e} | {m['cpu_s']:.1f} | "
                         f"{m['wall_s']:.1f} | {m['compile_s']:.1f} | {m['iterations']} | {rss} |")
    ests = [(Ns, m) for Ns, _s, res, _r in rows for m in res if "estimate" in m]
    if ests:
        lines += ["", "`reduced-sqp` estimates before the run (`sqp_estimate`: one timed interior-point iteration "
                  f"x {IP_PER_QP} per QP x {'/'.join(map(str, QP_ITERATIONS))} SQP iterations):", "",
                  "| Ns | method | phases n | rows (est.) | one IP iteration CPU s | CPU s est. (low-high) | "
                  "QP memory GB est. |", "|---|---|---|---|---|---|---|"]
        for Ns, m in ests:
            e = m["estimate"]
            lines.append(f"| {Ns} | {m['method']} | {e['n']:.0f} | {e['rows']:.0f} | {e['ip_s']:.3f} | "
                         f"{e.get('cpu', float('nan')):.0f} ({e.get('cpu_low', float('nan')):.0f}-"
                         f"{e.get('cpu_high', float('nan')):.0f}) | {e['bytes'] / 1e9:.2f} |")
    if evals:
        lines += ["", "Evaluator (`--eval`): one value and gradient of the augmented Lagrangian of the lp-8 surrogate "
                  "and every limit row at the seeded start, median of 50 calls after one warm-up:", "",
                  "| Ns | phases n | value+gradient CPU ms | wall ms | samples alone CPU ms | wall ms |",
                  "|---|---|---|---|---|---|"]
        for e in evals:
            lines.append(f"| {e['Ns']} | {e['n']} | {e['vg_cpu_ms']:.3f} | {e['vg_wall_ms']:.3f} | "
                         f"{e['samples_cpu_ms']:.3f} | {e['samples_wall_ms']:.3f} |")
    text = "\n".join(lines) + "\n"
    if a.append and a.out.exists():
        a.out.write_text(a.out.read_text().rstrip("\n") + "\n\n" + text)
    else:
        a.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
