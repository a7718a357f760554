"""Readings of the Table 2 design and the lowest min CF(y) each allows without any limit.

Table 2 case 3 of the thesis reports CF(y1) = CF(y2) = 1.2218 for min max CF(y) *with* the limits
``|du|, |y|, |dy| <= 0.5``.  Limits can only raise the optimum, so a reading of the design (spectrum,
secondary band, direction, gamma) can explain the table only if its limit-free optimum is below
1.2218.  This script computes that limit-free optimum, Pólya on the stacked outputs
(:func:`crident.solvers.polya_backend.stacked_layout`) from ``--starts`` seeded starts, for every
reading, and for each output alone (the bound of a single multisine with that output's spectrum).

::

    python benchmarks/table2_readings.py [--starts 100] [--out benchmarks/results_table2_readings.md]

The search is heuristic (local optima from random starts); the distribution over starts is reported
so that the tail can be judged.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from crident.plants import model0

from crident import formulations as F
from crident import solvers
from crident.reproduce.table2 import GAMMA, NA_LINES, NS, NS_LINES, SECONDARY, T
from crident.signals import layouts
from crident.signals.layout import Layout, Line


def modified(gamma: float = GAMMA, hf: float = SECONDARY, coefficient: str = "power", secondary: str = "modified",
             na: int = NA_LINES, direction: list[float] | None = None) -> Layout:
    """The modified zippered layout of Table 2 with one design choice changed."""
    return layouts.modified_zippered(2, NS, T, NS_LINES, na=na, gamma=gamma, direction=direction or [1.0, 1.0],
                                     hf=hf, coefficient=coefficient, secondary=secondary)


def output_alone(layout: Layout, output: int) -> Layout:
    """One output of the plant's response to ``layout`` as a single-channel multisine (same phases)."""
    G = model0().line_response(layout.indices, layout.Ns, layout.T)
    C = layout.amplitude_matrix() * np.exp(1j * layout.offset_matrix())
    Y = np.einsum("lpm,lm->lp", G, C)[:, output]
    lines = tuple(Line(int(i), "primary", (0,), (float(abs(y)),), (float(np.angle(y)),))
                  for i, y in zip(layout.indices, Y, strict=True))
    return Layout(layout.Ns, layout.T, 1, lines, kind="output")


READINGS: list[tuple[str, Callable[[], F.Formulation]]] = [
    ("reproduction's reading: power reading, modified secondary, [1 1], gamma 64.5",
     lambda: F.min_cf_y(modified(), model0())),
    ("amplitude reading of the 10 % (amplitude ratio 0.1)", lambda: F.min_cf_y(modified(coefficient="amplitude"),
                                                                               model0())),
    ("uncorrelated-only (zippered) secondary band", lambda: F.min_cf_y(modified(secondary="zippered"), model0())),
    ("no secondary band", lambda: F.min_cf_y(modified(na=0), model0())),
    ("exact low-gain direction", lambda: F.min_cf_y(modified(direction=list(model0().low_gain_direction())),
                                                    model0())),
    ("spectrum fitted to the table's u and y powers (gamma 60.5, secondary amplitude ratio 0.507)",
     lambda: F.min_cf_y(modified(gamma=60.51, hf=0.507, coefficient="amplitude"), model0())),
    ("gamma 30", lambda: F.min_cf_y(modified(gamma=30.0), model0())),
    ("gamma 120", lambda: F.min_cf_y(modified(gamma=120.0), model0())),
    ("y1 alone (reproduction's reading)", lambda: F.min_cf_u(output_alone(modified(), 0))),
    ("y2 alone (reproduction's reading)", lambda: F.min_cf_u(output_alone(modified(), 1))),
]


def run(starts: int, seed: int = 0) -> list[dict[str, object]]:
    rows = []
    for name, make in READINGS:
        f = make()
        t0 = time.perf_counter()
        objs = np.sort([solvers.solve(f, "polya", starts=1, seed=int(ss.generate_state(1)[0])).objective
                        for ss in np.random.SeedSequence(seed).spawn(starts)])
        rows.append({"reading": name, "starts": starts, "best": float(objs[0]), "p10": float(np.quantile(objs, 0.1)),
                     "median": float(np.median(objs)), "seconds": time.perf_counter() - t0})
        print(f"{name}: best {objs[0]:.4f}, median {np.median(objs):.4f}", flush=True)
    return rows


def markdown(rows: list[dict[str, object]]) -> str:
    head = ["# Table 2 case 3: limit-free min CF(y) per reading of the design", "",
            "Thesis, with the limits: 1.2218.  A reading explains the table only if its limit-free best is below "
            "that.  Pólya on the stacked outputs from seeded starts (`benchmarks/table2_readings.py`).", "",
            "| reading | starts | best | 10 % quantile | median | seconds |", "|---|---|---|---|---|---|"]
    body = [f"| {r['reading']} | {r['starts']} | {r['best']:.4f} | {r['p10']:.4f} | {r['median']:.4f} "
            f"| {r['seconds']:.1f} |" for r in rows]
    return "\n".join(head + body) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=100, help="seeded Pólya starts per reading (default 100)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_table2_readings.md")))
    args = ap.parse_args(argv)
    text = markdown(run(args.starts, args.seed))
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
