"""Table 2 case 4 (min max(CF(u), CF(y)) of Model0 with |du|, |y|, |dy| <= 0.5) from many screened starts (issue 21).

The screening of :func:`crident.solvers.strategies.screened_multistart`, run start by start so that a long run
reports as it goes and stops at a wall-clock budget: seeded starts (``start_points(f, starts, seed)``), each
screened by a short reduced-space AL run (:data:`~crident.solvers.strategies.SCREEN_DEFAULTS`), scored by
``F + 10 v`` (``v`` the largest relative violation); then the ``--polish`` best are solved by ``reduced-sqp``
through the registry (verified) and the best polished design once more by Ipopt.  Writes the distribution and the
best crest factor against the thesis' 1.4522 and the reproduction's 1.4784.

Usage::

    python benchmarks/screen_table2.py [--starts 1000] [--seed 0] [--polish 10] [--budget 1800]
                                       [--out benchmarks/results_table2_screen.md]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
THESIS = 1.4522
TODAY = 1.4784


def main() -> None:
    from crident.solvers import solve
    from crident.solvers.reduced import ReducedSpace
    from crident.solvers.reduced_al import reduced_al
    from crident.solvers.strategies import SCREEN_DEFAULTS, start_points

    from crident.reproduce.table2 import formulation

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--polish", type=int, default=10)
    ap.add_argument("--budget", type=float, default=1800.0, help="wall seconds for the screening")
    ap.add_argument("--out", type=Path, default=HERE / "results_table2_screen.md")
    a = ap.parse_args()

    f = formulation("case4")
    space = ReducedSpace(f)
    scales = [float(np.max(np.abs(r.bound))) for r in space.limits]
    pts = start_points(f, a.starts, a.seed)
    t0, c0 = time.perf_counter(), time.process_time()
    rows = []
    for i, pt in enumerate(pts):
        if time.perf_counter() - t0 > a.budget:
            break
        th, _st, _ = reduced_al(space, space.theta(pt), SCREEN_DEFAULTS)
        F = space.objective(th)
        v = max(float(np.max(g, initial=0.0)) / sc for g, sc in zip(space.limit_rows(th).values(), scales, strict=True))
        rows.append((i, F, v, F + 10.0 * v, th))
        if i % 50 == 0:
            print(i, f"{F:.4f} {v:.2e}", f"{time.process_time() - c0:.1f} s CPU", flush=True)
    screen_cpu = time.process_time() - c0
    order = sorted(rows, key=lambda r: r[3])[: a.polish]
    pol = []
    c1 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, _F, _v, score, th in order:
            r = solve(f, solver="reduced-sqp", x0=space.values(th))
            pol.append({"start": i, "screened": score, "cf": float(r.objective), "ok": bool(r.ok),
                        "status": r.status, "feasible": bool(r.feasible), "values": space.values(np.asarray(
                            r.values[space.phase_name]))[space.phase_name].tolist()})
            print("polish", i, score, r.objective, r.ok, flush=True)
        polish_cpu = time.process_time() - c1
        good = sorted([p for p in pol if p["ok"]], key=lambda p: p["cf"])
        ip = None
        c2 = time.process_time()
        if good:
            r = solve(f, solver="ipopt", x0={space.phase_name: np.asarray(good[0]["values"])})
            ip = {"cf": float(r.objective), "ok": bool(r.ok), "status": r.status}
            print("ipopt", ip, flush=True)
        ipopt_cpu = time.process_time() - c2
    write(a, rows, pol, ip, screen_cpu, polish_cpu, ipopt_cpu)


def write(a, rows, pol, ip, screen_cpu, polish_cpu, ipopt_cpu) -> None:
    F = np.array([r[1] for r in rows])
    v = np.array([r[2] for r in rows])
    feas = F[v <= 1e-6]
    q = [0, 5, 25, 50, 75, 95, 100]
    best_pol = min((p["cf"] for p in pol if p["ok"]), default=float("nan"))
    best = min([best_pol] + ([ip["cf"]] if ip and ip["ok"] else []))
    load = Path("/proc/loadavg").read_text().split()[:3]
    lines = [
        "# Table 2 case 4 from screened starts (`reduced-al` screen, `reduced-sqp` polish)",
        "",
        f"`python benchmarks/screen_table2.py --starts {a.starts} --seed {a.seed} --polish {a.polish} "
        f"--budget {a.budget:.0f}`, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, 2 cores shared, load "
        f"{' '.join(load)}, OPENBLAS_NUM_THREADS=1.",
        "",
        f"* starts screened: {len(rows)} of {a.starts} (the wall budget stops the screening), "
        f"{screen_cpu:.1f} s CPU ({screen_cpu / max(len(rows), 1):.3f} s a start)",
        f"* screened crest factor (all starts), percentiles {q}: "
        + ", ".join(f"{x:.4f}" for x in np.percentile(F, q)),
        f"* screened starts within every limit (relative 1e-6): {feas.size}"
        + (f", their crest factors' percentiles {q}: " + ", ".join(f"{x:.4f}" for x in np.percentile(feas, q))
           if feas.size else ""),
        f"* polished by `reduced-sqp` ({len(pol)} best screened, {polish_cpu:.1f} s CPU): "
        + ", ".join(f"{p['cf']:.4f}{'' if p['ok'] else ' (not ok)'}" for p in sorted(pol, key=lambda p: p["cf"])),
        f"* Ipopt from the best polished design ({ipopt_cpu:.1f} s CPU): "
        + (f"{ip['cf']:.4f} ({ip['status']}, ok {ip['ok']})" if ip else "not run"),
        f"* **best verified crest factor: {best:.4f}** against the thesis' {THESIS} and the reproduction's "
        f"{TODAY} (relaxed Pólya starts, then Ipopt and polya-ipopt)",
        "",
    ]
    a.out.write_text("\n".join(lines) + "\n")
    (a.out.with_suffix(".json")).write_text(json.dumps({"screen": [r[:4] for r in rows], "polish": pol, "ipopt": ip},
                                                       default=float))
    print(a.out.read_text())


if __name__ == "__main__":
    main()
