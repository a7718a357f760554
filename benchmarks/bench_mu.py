"""Benchmark of the structured singular value, :func:`crident.robust.mu` (both bounds), on one core.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_mu.py [--repeats 3] [--out benchmarks/results_mu.md]

Cases:

* ``rp8``: a 2x2 plant's robust-performance matrix at 200 frequencies, 8x8 with 6 blocks: the distillation
  column ``G = [[87.8, -86.4], [108.2, -109.6]] / (75 s + 1)`` under the inverse-based controller
  ``K = 0.7/s G^-1`` with diagonal input uncertainty (two scalars, ``w_I = 0.2 (5 s + 1)/(0.5 s + 1)``), a full
  2x2 additive uncertainty (weight 0.02), diagonal output uncertainty (two scalars, ``w_O = 0.1``) and a full
  2x2 performance block (``w_P = (s/2 + 0.05)/s``), ``logspace(-3, 3, 200)``.  Target: both bounds in at
  most 2 s.  The RS structure (the first 5 blocks on the 6x6 corner) is timed too.
* ``sp61``: Skogestad & Postlethwaite's distillation RP problem (Section 8.12, the Table 8.1 program; input
  uncertainty ``diag(delta_1, delta_2)``, full 2x2 performance block), 61 frequencies ``logspace(-3, 3, 61)``.
  Target: at most 0.5 s.  The peak is printed (5.77 in the book).

Wall seconds are the median of ``--repeats`` calls after one warm-up call, CPU seconds (``process_time``)
beside.  The computation is single-threaded, so the targets are checked on CPU seconds (the wall time of an
idle core); on a shared, loaded machine the wall times are inflated.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import platform
import time
from pathlib import Path

import numpy as np
from timing import median_wall_cpu

from crident.robust import mu

G0 = np.array([[87.8, -86.4], [108.2, -109.6]])


def rp8(w: np.ndarray) -> np.ndarray:
    """The 8x8 RP matrix ``N(jw)`` of ``rp8`` (inputs ``[w_I, w_A, w_O, d]``, outputs ``[z_I, z_A, z_O, e]``)."""
    s = 1j * w
    L = w.size
    G = G0[None] / (75 * s + 1)[:, None, None]
    K = (0.7 / s)[:, None, None] * np.linalg.inv(G)
    wI, wA, wO, wP = 0.2 * (5 * s + 1) / (0.5 * s + 1), 0.02, 0.1, (s / 2 + 0.05) / s
    I2, Z2 = np.broadcast_to(np.eye(2), (L, 2, 2)), np.zeros((L, 2, 2))
    S = np.linalg.inv(np.eye(2) + G @ K)
    B = np.concatenate([G, wA * I2, I2, I2], axis=2)  # y = S B w
    y = S @ B
    u = -K @ y
    up = u + np.concatenate([I2, Z2, Z2, Z2], axis=2)
    y0 = G @ up + wA * np.concatenate([Z2, I2, Z2, Z2], axis=2)
    return np.concatenate([wI[:, None, None] * u, up, wO * y0, wP[:, None, None] * y], axis=1)


def sp61(w: np.ndarray) -> np.ndarray:
    """S&P's 4x4 distillation RP matrix (inverse-based controller)."""
    s = 1j * w
    G = G0[None] / (75 * s + 1)[:, None, None]
    t, sens = 0.7 / (s + 0.7), s / (s + 0.7)
    wI, wP = (s + 0.2) / (0.5 * s + 1), (s / 2 + 0.05) / s
    N = np.zeros((w.size, 4, 4), complex)
    N[:, :2, :2] = -(wI * t)[:, None, None] * np.eye(2)
    N[:, :2, 2:] = (wI * t)[:, None, None] * np.linalg.inv(G)
    N[:, 2:, :2] = -(wP * sens)[:, None, None] * G
    N[:, 2:, 2:] = (wP * sens)[:, None, None] * np.eye(2)
    return N


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_mu.md")))
    args = ap.parse_args()
    load0 = os.getloadavg()
    cases = []
    N8 = rp8(np.logspace(-3, 3, 200))
    rp_blocks = [[1, 1], [1, 1], [2, 2], [1, 1], [1, 1], [2, 2]]
    cases.append(("rp8: RP, 8x8, 6 blocks, 200 lines", N8, rp_blocks, 2.0, {}))
    cases.append(("rp8: RP, 8x8, 6 blocks, 200 lines, tol 1e-8", N8, rp_blocks, 2.0, {"tol": 1e-8}))
    cases.append(("rp8: RS, 6x6, 5 blocks, 200 lines", N8[:, :6, :6], rp_blocks[:5], None, {}))
    N4 = sp61(np.logspace(-3, 3, 61))
    cases.append(("sp61: S&P RP, 4x4, 3 blocks, 61 lines", N4, [[1, 1], [1, 1], [2, 2]], 0.5, {}))
    rows = []
    for name, N, blocks, target, kw in cases:
        wall, cpu, r = median_wall_cpu(lambda N=N, blocks=blocks, kw=kw: mu(N, blocks, **kw), args.repeats)
        verdict = "" if target is None else ("met" if cpu <= target else "missed") + f" (CPU <= {target} s)"
        rows.append(f"| {name} | {wall:.3f} | {cpu:.3f} | {np.max(r.upper):.5g} | {np.max(r.lower):.5g} | "
                    f"{np.max(r.gap):.1e} | {np.mean(r.converged):.2f} | {int(np.max(r.iterations))} | {verdict} |")
        print(rows[-1], flush=True)
    load = os.getloadavg()
    text = ["# `crident.robust.mu`: both bounds, one core", "",
            f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, numpy {np.__version__}, OPENBLAS_NUM_THREADS="
            f"{os.environ.get('OPENBLAS_NUM_THREADS')}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
            f"load average {load0[0]:.2f} before and {load[0]:.2f} after"
            + (" (other processes loaded the machine: wall times are inflated, CPU seconds are the better measure)"
               if max(load0[0], load[0]) > 1.5 else "") + ".", "",
            f"Median of {args.repeats} calls after a warm-up.  `gap` is the largest `(upper - lower)/upper`; "
            "`conv` the fraction of lines where both bounds converged; `steps` the most Newton steps of a line.  "
            "Targets are checked on CPU seconds (single-threaded: the wall time of an idle core).",
            "", "| case | wall s | CPU s | max upper | max lower | gap | conv | steps | target |",
            "|---|---|---|---|---|---|---|---|---|", *rows, ""]
    Path(args.out).write_text("\n".join(text))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
