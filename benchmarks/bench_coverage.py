"""Coverage of the uncertainty bounds of ``crident.robust.uncertainty`` over noise seeds.

Usage::

    python benchmarks/bench_coverage.py [--seeds 200] [--level 0.95] [--out benchmarks/results_coverage.md]

Cases (noise-free runs by ``crident.estimation.run_experiment``, first cycle discarded, seeded white output noise
added per seed):

* ``siso_table10``, Table 10 Stage 1 (flat multisine, T = 7, Ns = 54, |u| = 0.7), 2 kept cycles, SNR(y) = -10.8 dB;
* Jacobsen-Skogestad, Table 11 Stage 1 (standard zippered, Ns = 916, |u| = 0.4), 2 kept cycles;
* Jacobsen-Skogestad, Table 11 Stage 3a (modified zippered, Ns = 316, gamma = 69.45, |u| = 14), 14 kept cycles;
* the same Stage 3a with a second record of the orthogonal direction (7 + 7 kept cycles), which resolves the
  correlated lines (full matrices there);

output noise variance 1e-3 for Jacobsen-Skogestad.  Per case: the ETFE circles (per element) and joint
(Frobenius) coverage; the interpolated full matrices (zippered); spectral analysis (corrected and literal, lags
256 at Stage 1, 128 at 3a, 20 for the SISO case) and high-order ARX (corrected and literal) coverage, which
are reported, not gated (their bounds leave out the lag window's bias and are asymptotic).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
from crident.plants import jacobsen_skogestad, siso_table10

from crident.estimation import run_experiment
from crident.robust.uncertainty import arx_bounds, coverage, etfe_bounds, interpolate_bounds, spa_bounds
from crident.signals import guidelines, layouts
from crident.signals.synthesis import synthesize

V2 = np.array([-0.7070, -0.7072])

NOTES = [
    "Reading: the ETFE circles are exact (F(2, 2(K-|J|)) for Gaussian noise), so their coverage is the level up to "
    "binomial spread; the joint radius sums circles at the Sidak per-element level and over-covers.  The "
    "interpolated full matrices over-cover by construction (interpolated radii plus the curvature term).  "
    "Spectral analysis under-covers where the lag window's bias matters (Stage 3a).  (4.39) as printed covers "
    "almost nothing (its radius is sqrt(K Ns/(K-1)) times too small).  The ARX bound (4.42) is asymptotic in the "
    "order: with low orders and output (not equation) noise the ARX estimate is biased and its error far exceeds "
    "(n/N) Phi_v/Phi_u on the ill-conditioned Jacobsen-Skogestad plant, so both forms under-cover there.",
]


def _signal(layout, amplitude):
    u = synthesize(layout, "schroeder")
    return u * (amplitude / np.abs(u).max(axis=0))


def cases():
    ds = guidelines.zippered_design(5, 20, 2, 3, 1)
    d1 = guidelines.zippered_design(15, 194, 2, 3, 2, T=8)
    d3 = guidelines.zippered_design(15, 67, 2, 3, 2, T=8)
    l1 = layouts.zippered(2, d1.Ns, d1.T, d1.ns, hf=0.1)
    l3 = layouts.modified_zippered(2, d3.Ns, d3.T, d3.ns, gamma=69.45, direction=V2, hf=0.1)
    l3b = layouts.modified_zippered(2, d3.Ns, d3.T, d3.ns, gamma=69.45, direction=[V2[1], -V2[0]], hf=0.1)
    js = jacobsen_skogestad()
    return [
        ("siso_table10 Stage 1 (K=2)", siso_table10(), ds, [_signal(layouts.flat(ds.Ns, ds.T, ds.ns), 0.7)], 3,
         None, 20, (1, 2)),
        ("J-S Stage 1 zippered (K=2)", js, d1, [_signal(l1, 0.4)], 3, 1e-3, 256, (2, 4)),
        ("J-S Stage 3a modified zippered (K=14)", js, d3, [_signal(l3, 14.0)], 15, 1e-3, 128, (2, 4)),
        ("J-S Stage 3a, two directions (K=7+7)", js, d3, [_signal(l3, 14.0), _signal(l3b, 14.0)], 8, 1e-3, 128,
         (2, 4)),
    ]


def run(seeds: int, level: float) -> list[dict]:
    rows = []
    for name, plant, d, signals, cycles, nv, lags, (na, nb) in cases():
        t0 = time.perf_counter()
        runs = [run_experiment(plant, u, cycles=cycles, skip=1, T=d.T) for u in signals]
        if nv is None:
            nv = float(np.var(runs[0].extra("y_clean"))) * 10 ** (10.8 / 10)
        rng = np.random.default_rng(2026)
        got: dict[str, list] = {k: [] for k in ("etfe", "interp", "spa", "spa_lit", "arx", "arx_lit")}
        for _ in range(seeds):
            ys = [r.extra("y_clean") + rng.normal(0.0, np.sqrt(nv), r.extra("y_clean").shape) for r in runs]
            us = [r.u for r in runs]
            b = etfe_bounds(us, ys, d.Ns, d.T, level=level, skip_cycles=0)
            got["etfe"].append(b)
            if not b.full.all():
                got["interp"].append(interpolate_bounds(b))
            if len(runs) == 1:
                kw = dict(level=level, skip_cycles=0, lines=b.estimate.indices)
                got["spa"].append(spa_bounds(us[0], ys[0], d.Ns, lags, d.T, **kw))
                got["spa_lit"].append(spa_bounds(us[0], ys[0], d.Ns, lags, d.T, form="literal", **kw))
                got["arx"].append(arx_bounds(us[0], ys[0], d.Ns, d.T, na=na, nb=nb, **kw))
                got["arx_lit"].append(arx_bounds(us[0], ys[0], d.Ns, d.T, na=na, nb=nb, form="literal", **kw))
        row = {"case": name, "seconds": time.perf_counter() - t0, "Ns": d.Ns, "K": got["etfe"][0].cycles,
               "noise_variance": nv}
        for k, bs in got.items():
            if not bs:
                continue
            G = plant.line_response(bs[0].estimate.indices, d.Ns, d.T)
            if k == "interp":
                full = bs[0].full
                bs, G = [x.subset(full) for x in bs], G[full]
            row[k] = coverage(bs, G)
            row[k]["median_radius"] = float(np.nanmedian(np.stack([x.radius for x in bs])))
        rows.append(row)
    return rows


def fmt(c: dict | None, key: str) -> str:
    if c is None:
        return "-"
    v, n = c[key], c[key + "s"]
    return "-" if n == 0 else f"{v:.4f} ({n})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--level", type=float, default=0.95)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_coverage.md"))
    a = ap.parse_args()
    t0 = time.perf_counter()
    rows = run(a.seeds, a.level)
    total = time.perf_counter() - t0
    load = os.getloadavg()
    lines = [
        "# Coverage of the uncertainty bounds (crident.robust.uncertainty)",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy "
        f"{np.__version__}; load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (shared machine); "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {a.seeds} noise seeds per case, level {a.level}; "
        f"{total:.1f} s in all.",
        "",
        "Coverage = fraction of the true response inside the bound (count tested in brackets): per element (circles)"
        " and joint (Frobenius radius, on lines with a full matrix).  ETFE rows are gated in tests/test_uncertainty.py"
        " (element within [0.93, 0.97], joint >= 0.94); spectral analysis and ARX are reported only.",
        "",
        "| case | Ns | K | bound | element | joint | median radius |",
        "|---|---|---|---|---|---|---|",
    ]
    names = {"etfe": "ETFE (4.31)-(4.35)", "interp": "ETFE interpolated to full matrices",
             "spa": "SPA corrected (4.39)", "spa_lit": "SPA literal (4.39)", "arx": "ARX corrected (4.42)",
             "arx_lit": "ARX literal (4.42)"}
    for r in rows:
        for k, label in names.items():
            if k in r:
                c = r[k]
                lines.append(f"| {r['case']} | {r['Ns']} | {r['K']} | {label} | {fmt(c, 'element')} | "
                             f"{fmt(c, 'joint')} | {c['median_radius']:.3g} |")
    walls = ", ".join(f"{r['case']} {r['seconds']:.1f} s" for r in rows)
    lines += ["", *NOTES, "", f"Wall time per case: {walls}."]
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
