"""Benchmark of the reduced-space backends ``reduced-sqp`` (through ``solver="auto"``) and ``reduced-al`` against
Ipopt (issue 21).

The Jacobsen-Skogestad design of Table 11's stage 1: modified zippered layout, ``Ns = 916``,
``ns = na = 78``, ``T = 8`` min, ``gamma = 70``, direction ``[1, 1]``, ``hf = 0.1`` power-weighted,
amplitude ``0.00118``; ``min max CF(u, y)`` with ``|du| <= 0.8``, ``|y| <= 0.007``, ``|dy| <= 0.0065``
(:func:`crident.formulations.named.min_max_cf`).  Every method starts from the same seeded phases and is
solved through :func:`crident.solvers.solve`, so every number is the registry's verified one.

Usage::

    python benchmarks/bench_reduced.py [--Ns 316 916 2048] [--seeds 0 1 2] [--methods auto reduced-al]
                                       [--ipopt-json FILE] [--no-ipopt] [--out benchmarks/results_reduced.md]
                                       [--options '{"warm_iter": 100}']

Sizes: ``Ns = 916`` is the issue's case (78 lines per channel); ``316`` keeps 27 lines at the same amplitude
(the earlier benchmark's definition); ``2048`` and ``8192`` keep the band (``ns = 78 Ns / 916`` lines) and scale
the amplitude by ``sqrt(78 / ns)``, so the signals' rms, and so how much the limits bind, stay those of 916.

Ipopt takes about 80 s of CPU per start at ``Ns = 916`` (plus the CasADi compilation), so its results are
kept in ``--ipopt-json`` (default ``benchmarks/results_reduced_ipopt.json``) and read back on later runs
(delete the file, or pass ``--rerun-ipopt``, to run it again).  CPU seconds are the process' own
(``time.process_time``), with ``OPENBLAS_NUM_THREADS=1`` set before numpy loads.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
SIZES = {316: 27, 916: 78, 2048: 174, 8192: 698}
AMPLITUDE = 0.00118
IPOPT_SIZES = (316, 916)
"""Sizes at which Ipopt runs as the reference (above them it would take 10-50 minutes a start)."""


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
            "stats": {k: v for k, v in r.stats.items() if isinstance(v, (int, float, str))}}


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
    a = ap.parse_args()

    ref: dict[str, dict] = {}
    if not a.no_ipopt and a.ipopt_json.exists() and not a.rerun_ipopt:
        ref = json.loads(a.ipopt_json.read_text())
    rows = []
    for Ns in a.Ns:
        f = problem(Ns)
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
                r = run(f, m, start(f, seed), a.options)
                r["method"] = m
                print(Ns, seed, r, flush=True)
                res.append(r)
            rows.append((Ns, seed, res, None if a.no_ipopt else ref.get(key)))
    if not a.ipopt_only:
        write(a, rows)


def write(a: argparse.Namespace, rows: list) -> None:
    load = Path("/proc/loadavg").read_text().split()[:3]
    lines = [
        "# Reduced-space backends (`reduced-sqp` through `auto`, `reduced-al`) against Ipopt",
        "",
        f"`python benchmarks/bench_reduced.py --Ns {' '.join(map(str, a.Ns))} --seeds {' '.join(map(str, a.seeds))} "
        f"--methods {' '.join(a.methods)}{' --options ' + repr(json.dumps(a.options)) if a.options else ''}`, "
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
        "| Ns | seed | method | solver | status | ok | CF | CF / Ipopt's | max limit residual | CPU s | compile s | "
        "iterations |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for Ns, seed, res, ref in rows:
        for m in ([{**ref, "method": "ipopt"}] if ref else []) + res:
            ratio = f"{m['cf'] / ref['cf']:.4f}" if ref else "-"
            lines.append(f"| {Ns} | {seed} | {m['method']} | {m['solver']} | {m['status']} | {m['ok']} | "
                         f"{m['cf']:.4f} | {ratio} | {m['max_limit_residual']:.2e} | {m['cpu_s']:.1f} | "
                         f"{m['compile_s']:.1f} | {m['iterations']} |")
    a.out.write_text("\n".join(lines) + "\n")
    print(a.out.read_text())


if __name__ == "__main__":
    main()
