"""Benchmark of :func:`crident.solvers.polya.polya_min_cf` on the target layout sizes.

Usage::

    python benchmarks/bench_polya.py [--quick] [--out benchmarks/results_polya.md]

Cases (layouts are built directly from :class:`~crident.signals.layout.Line` objects):

* ``model0``: standard zippered layout as for Model0, ``Ns = 210``, ``m = 2``, 26 primary lines
  (amplitude 1) and 26 secondary lines (amplitude 0.1) per channel.  Target: <= 50 ms per start.
* ``large``: zippered, ``Ns = 8192``, ``m = 6``, 340 primary lines per channel.  Target: <= 10 s
  per start on 2 cores.
* ``large+sec`` (not with ``--quick``): as ``large`` plus 340 secondary lines per channel.
* ``correlated``: ``Ns = 512``, ``m = 2``, 60 lines each driving both channels (one joint problem).
* ``shifted``: ``Ns = 8192``, ``m = 6``, 340 lines each driving all channels with delay offsets (one
  joint problem of 6 channels).

The first start of every case uses chirp phases (``chirp_phases``, Schroeder's rule for coupled
channels), the others random phases from seeded generators.  Prints a Markdown table and writes it to ``--out``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
from crident.solvers.polya import polya_min_cf

from crident.signals.layout import Layout, Line


def zippered(Ns: int, m: int, ns: int, nsec: int = 0, amp_sec: float = 0.1) -> Layout:
    """Channel ``j`` carries lines ``j+1+m*k``: primary for ``k < ns``, secondary for the next ``nsec``."""
    lines = []
    for j in range(m):
        for k in range(ns):
            lines.append(Line(j + 1 + m * k, "primary", (j,), (1.0,), (0.0,)))
        for k in range(ns, ns + nsec):
            lines.append(Line(j + 1 + m * k, "secondary", (j,), (amp_sec,), (0.0,)))
    return Layout(Ns=Ns, T=1.0, channels=m, lines=tuple(lines), kind="zippered")


def correlated(Ns: int, n: int, seed: int = 0) -> Layout:
    """Two channels, ``n`` lines on harmonics ``1..n`` each driving both (random gain and offset)."""
    rng = np.random.default_rng(seed)
    gains = rng.uniform(0.5, 1.5, n)
    offs = rng.uniform(0.0, 2 * np.pi, n)
    lines = tuple(
        Line(k + 1, "correlated", (0, 1), (1.0, float(gains[k])), (0.0, float(offs[k]))) for k in range(n)
    )
    return Layout(Ns=Ns, T=1.0, channels=2, lines=lines, kind="correlated")


def shifted(Ns: int, m: int, n: int) -> Layout:
    """Phase-shifted multisine: ``n`` lines on harmonics ``1..n`` driving all ``m`` channels, channel
    ``c`` delayed by ``c Ns / m`` samples (offsets ``-w_i D_c``): one joint problem of ``m`` channels."""
    delays = np.arange(m) * Ns // m
    lines = tuple(
        Line(i, "correlated", tuple(range(m)), (1.0,) * m,
             tuple(float(-2 * np.pi * i * d / Ns) for d in delays))
        for i in range(1, n + 1)
    )
    return Layout(Ns=Ns, T=1.0, channels=m, lines=lines, kind="shifted")


def run_case(name: str, layout: Layout, starts: int, target: str, seed: int = 2024) -> dict[str, object]:
    """Run ``starts`` starts (chirp phases first, then random) and summarise."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(max(starts - 1, 0))]
    cfs, secs, its = [], [], []
    cf_chirp = float("nan")
    for s in range(starts):
        t0 = time.perf_counter()
        if s == 0:
            res = polya_min_cf(layout)
            cf_chirp = res.cf_start
        else:
            res = polya_min_cf(layout, phases0="random", seed=rngs[s - 1])
        secs.append(time.perf_counter() - t0)
        cfs.append(res.cf_max)
        its.append(res.iterations)
    return {
        "case": name,
        "Ns": layout.Ns,
        "m": layout.channels,
        "n_lines": layout.n_lines,
        "starts": starts,
        "cf_chirp": cf_chirp,
        "cf_first": cfs[0],
        "cf_best": min(cfs),
        "cf_median": float(np.median(cfs)),
        "sec": float(np.median(secs)),
        "sec_max": max(secs),
        "iters": int(np.median(its)),
        "target": target,
    }


def table(rows: list[dict[str, object]]) -> str:
    head = (
        "| case | Ns | m | n_lines | starts | CF chirp start | CF (from chirp) | CF best | CF median "
        "| s/start (median) | s/start (max) | iterations (median) | target |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r['case']} | {r['Ns']} | {r['m']} | {r['n_lines']} | {r['starts']} | {r['cf_chirp']:.4f} "
        f"| {r['cf_first']:.4f} | {r['cf_best']:.4f} | {r['cf_median']:.4f} | {r['sec']:.4f} "
        f"| {r['sec_max']:.4f} | {r['iters']} | {r['target']} |\n"
        for r in rows
    )
    return head + body


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer starts, skip the largest case")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_polya.md")))
    args = ap.parse_args(argv)
    quick = args.quick
    cases = [
        ("model0", zippered(210, 2, 26, 26), 5 if quick else 20, "<= 0.05 s"),
        ("correlated", correlated(512, 60), 2 if quick else 5, "-"),
        ("large", zippered(8192, 6, 340), 1 if quick else 3, "<= 10 s"),
        ("shifted", shifted(8192, 6, 340), 1, "-"),
    ]
    if not quick:
        cases.append(("large+sec", zippered(8192, 6, 340, 340), 1, "-"))
    polya_min_cf(cases[0][1])  # warm-up (imports, BLAS discovery)
    rows = []
    for name, lay, starts, target in cases:
        rows.append(run_case(name, lay, starts, target))
        print(f"{name}: done", flush=True)
    md = (
        "# polya_min_cf benchmark\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"NumPy {np.__version__}; {'quick' if quick else 'full'} run, "
        f"{time.strftime('%Y-%m-%d %H:%M')}.\n"
        "Defaults: schedule 'guillaume' (p = 4, 8, ..., 1024), max_iter 50 per p, tol 1e-5, "
        "patience 3; CF = max over channels of max|u|/rms (exact).\n\n" + table(rows)
    )
    print(md)
    Path(args.out).write_text(md)


if __name__ == "__main__":
    main()
