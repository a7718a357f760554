"""Benchmark of the robust loopshaping bounds, :func:`crident.robust.loopshaping_bounds`, on one core.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_loopshaping.py [--repeats 3] [--out results.md]

Cases (the Jacobsen-Skogestad column of ``plants.named``, 200 lines ``logspace(-3.5, -0.5, 200)`` rad/min,
the thesis' sensitivity weight (4.116) ``W_p = (0.25 s + 0.001)/(s + 1e-9)``):

* ``data10``: ``c_S`` and ``c_H`` on the measured response with elementwise radii (4 scalars, seeded in
  ``[0.5, 1] e-3``), an input weight ``W_u = 0.002 (s + 0.01)/(0.1 s + 0.01)`` and the performance block:
  ``N`` is 10x10 with 7 blocks (4 scalars, ``W_u``, ``W_p``, ``T``).  ``rtol = 1e-3``.  Target: at most 10 s.
* ``model10``: the same on a fitted model ``P^ = P~ (1 + 0.02 e)`` (seeded complex ``e``), ``N22 = -E_m``
  or ``E_s``.
* ``data8``: without ``W_u`` (the thesis' case study): 8x8 with 6 blocks.

Wall seconds are the median of ``--repeats`` calls after one warm-up call; CPU seconds (``process_time``)
beside, since the machine is shared.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import platform
from pathlib import Path

import numpy as np
from crident.plants.named import jacobsen_skogestad
from timing import median_wall_cpu

from crident.robust import loopshaping_bounds


def setup(seed: int = 0) -> dict[str, np.ndarray]:
    w = np.logspace(-3.5, -0.5, 200)
    G = jacobsen_skogestad().frequency_response(w)
    s = 1j * w
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape)
    return {"w": w, "G": G, "Gh": G * (1 + 0.02 * e), "Wp": (0.25 * s + 0.001) / (s + 1e-9),
            "Wu": 0.002 * (s + 0.01) / (0.1 * s + 0.01), "R": 0.0005 * (1 + rng.random(G.shape))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_loopshaping.md")))
    args = ap.parse_args()
    d = setup()
    cases = {
        "data10": lambda: loopshaping_bounds(d["G"], d["R"], d["Wp"], W_u=d["Wu"], frequencies=d["w"], rtol=1e-3,
                                             mu_tol=1e-4, lower=False),
        "model10": lambda: loopshaping_bounds(d["G"], d["R"], d["Wp"], W_u=d["Wu"], model=d["Gh"],
                                              frequencies=d["w"], rtol=1e-3, mu_tol=1e-4, lower=False),
        "data8": lambda: loopshaping_bounds(d["G"], d["R"], d["Wp"], frequencies=d["w"], rtol=1e-3, mu_tol=1e-4,
                                            lower=False),
    }
    text = ["# Robust loopshaping bounds: benchmark", "",
            f"`python benchmarks/bench_loopshaping.py --repeats {args.repeats}`, one core "
            f"(OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}), {platform.python_version()}, "
            f"numpy {np.__version__}; 200 lines, c_S and c_H, rtol 1e-3, mu_tol 1e-4. Target: data10 <= 10 s.", "",
            "| case | N | wall s | cpu s | upper-bound calls S/H | available S/H | unavailable S/H | "
            "unbounded S/H | converged S/H | median c_S | median c_H |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, fn in cases.items():
        wall, cpu, b = median_wall_cpu(fn, args.repeats)
        q = 10 if name.endswith("10") else 8

        def cnt(st: str, b: object = b) -> str:
            return "/".join(str(int(np.sum(b.status[k] == st))) for k in ("S", "H"))

        conv = "/".join(str(int(np.sum(b.converged[k]))) for k in ("S", "H"))
        row = (f"| {name} | {q}x{q} | {wall:.2f} | {cpu:.2f} | {b.evaluations['S']}/{b.evaluations['H']} | "
               f"{cnt('available')} | {cnt('unavailable')} | {cnt('unbounded')} | {conv} | "
               f"{np.nanmedian(b.c_S):.4g} | {np.nanmedian(b.c_H):.4g} |")
        print(row, flush=True)
        text.append(row)
    text += ["", "Statuses count lines out of 200; `converged` counts lines whose every upper bound converged "
             "(unavailable lines included) and whose bracket closed."]
    Path(args.out).write_text("\n".join(text) + "\n")


if __name__ == "__main__":
    main()
