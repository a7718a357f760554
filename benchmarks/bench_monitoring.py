"""Benchmark of the monitoring session (issue 20): one cycle's analysis and the resume overhead, on one core.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_monitoring.py [--out benchmarks/results_monitoring.md]

Cases (targets of the issue: one cycle's analysis, response, bound, fit, mu, loopshaping bounds and plots, at most
60 s; resume overhead at most 2 s):

* ``siso``: ``siso_table10`` (1/(10 s + 1)), a flat multisine ``Ns = 128``, ``ns = 20``, ``T = 1`` min, output noise
  variance 0.001, ARX [1 1 1], MPC PH 20, MH 3, ``W_p`` of (4.6) with ``Mp = 2``, ``w_B = 0.1``; the analysis after
  cycle 4 (3 kept).
* ``js-3a``: Jacobsen-Skogestad at Table 11 Stage 3a's size: a two-input zippered multisine ``Ns = 316``,
  ``ns = 27``, ``T = 8`` min, output noise variance 0.001, ARX [2 2 1], MPC PH 35, MH 5, Ywt [1 1], Uwt
  [0.05 0.03] x 0.13, ``W_p`` of (4.116); the analysis after cycle 14 (13 kept), and the resume of that
  session (its state holds 14 cycles of 316 samples).
* ``js-3a-spa``: Table 11 Stage 3a itself (:func:`crident.monitoring.designs.table11_design`, the modified zippered
  design, one Polya start) with the thesis' estimator, spectral analysis with 128 lags and the bound (4.39), the
  same model, MPC and weight, 14 cycles.

Each analysed cycle is timed inside :meth:`crident.monitoring.Session.step` (wall and CPU, ``process_time``);
the resume is ``Session.resume(out)`` (read and check the state, rebuild the spec) plus the first design
object, timed as the median of 5.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from crident.monitoring import Session, SessionSpec

SISO = {
    "session": {"name": "bench-siso", "T": 1.0, "seed": 1, "plots": True},
    "plant": {"name": "siso_table10", "noise_variance": 0.001},
    "controller": {"kind": "mpc", "PH": 20, "MH": 3, "Ywt": [1.0], "Uwt": [0.1]},
    "weight": {"kind": "4.6", "Mp": 2.0, "wB": 0.1},
    "fit": {"kind": "arx", "order": [1, 1, 1]},
    "stages": [{"name": "s1", "max_cycles": 4, "skip_cycles": 1,
                "signal": {"layout": "flat", "Ns": 128, "T": 1.0, "ns": 20}}],
}
JS = {
    "session": {"name": "bench-js", "T": 8.0, "seed": 1, "plots": True},
    "plant": {"name": "jacobsen_skogestad", "noise_variance": 0.001},
    "controller": {"kind": "mpc", "PH": 35, "MH": 5, "Ywt": [1.0, 1.0], "Uwt": [0.05, 0.03]},
    "weight": {"kind": "4.116"},
    "fit": {"kind": "arx", "order": [2, 2, 1]},
    "stages": [{"name": "s3a", "max_cycles": 14, "skip_cycles": 1, "uwt_scale": 0.13,
                "signal": {"layout": "zippered", "channels": 2, "Ns": 316, "T": 8.0, "ns": 27, "amplitude": 14.0}}],
}

JS_SPA = {
    "session": {"name": "bench-js-3a-spa", "T": 8.0, "seed": 1, "plots": True},
    "plant": {"name": "jacobsen_skogestad", "noise_variance": 0.001},
    "controller": {"kind": "mpc", "PH": 35, "MH": 5, "Ywt": [1.0, 1.0], "Uwt": [0.05, 0.03]},
    "weight": {"kind": "4.116"},
    "estimator": {"method": "spa", "level": 0.95, "lags": 128},
    "fit": {"kind": "arx", "order": [2, 2, 1]},
    "stages": [{"name": "s3a", "max_cycles": 14, "skip_cycles": 1, "uwt_scale": 0.13,
                "recipe": "crident.monitoring.designs:table11_design", "params": {"stage": "3a", "polya_starts": 1}}],
}


def run_case(doc: dict, root: Path) -> dict[str, object]:
    spec = SessionSpec.from_dict(doc)
    out = root / spec.name
    s = Session(spec, out)
    times = []
    while not s.finished:
        w0, c0 = time.perf_counter(), time.process_time()
        e = s.step()
        if e["analysed"]:
            times.append((e["folder"], time.perf_counter() - w0, time.process_time() - c0, e["numbers"]))
    res = []
    for _ in range(5):
        w0 = time.perf_counter()
        r = Session.resume(out)
        r._design_object(r.stage_index)
        res.append(time.perf_counter() - w0)
    return {"name": spec.name, "cycles": times, "resume": statistics.median(res),
            "state_bytes": (out / "state.json").stat().st_size}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("results_monitoring.md"))
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench-monitoring-"))
    try:
        cases = [run_case(SISO, root), run_case(JS, root), run_case(JS_SPA, root)]
    finally:
        shutil.rmtree(root, ignore_errors=True)
    lines = ["# Monitoring session: one cycle's analysis and the resume overhead", "",
             f"`benchmarks/bench_monitoring.py`, {platform.python_version()}, OPENBLAS_NUM_THREADS=1, on the shared "
             "2-core machine (6 engineers, load average 8-13 while measured); wall and CPU seconds of one "
             "`Session.step` (the cycle's simulation, ETFE bound and interpolation or the SPA bound, fit, controller, "
             "small gain, structured RS mu, loopshaping bounds c_S/c_H on the model, three plots, the cycle's folder "
             "and the state file).", "",
             "Targets (issue 20): one cycle's analysis at most 60 s; resume overhead at most 2 s.", "",
             "| case | analysed cycle | lines (analysed/band) | wall s | CPU s |", "|---|---|---|---|---|"]
    for c in cases:
        for folder, wall, cpu, n in c["cycles"]:
            lines.append(f"| {c['name']} | {folder} | {n['analysed_lines']}/{n['band_lines']} | {wall:.2f} | "
                         f"{cpu:.2f} |")
    lines += ["", "| case | resume (median of 5), s | state file, bytes |", "|---|---|---|"]
    for c in cases:
        lines.append(f"| {c['name']} | {c['resume']:.3f} | {c['state_bytes']} |")
    worst = max(w for c in cases for _, w, _, _ in c["cycles"])
    worst_resume = max(c["resume"] for c in cases)
    lines += ["", f"Largest cycle: {worst:.2f} s wall ({'meets' if worst <= 60 else 'MISSES'} the 60 s target); "
              f"largest resume: {worst_resume:.3f} s ({'meets' if worst_resume <= 2 else 'MISSES'} the 2 s target).",
              ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
