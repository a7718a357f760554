"""Benchmark of the one lagged recursion that ``ARXModel.simulate`` and ``NARXModel.simulate`` share.

Usage::

    python benchmarks/bench_recursion.py [--repeats 9] [--out benchmarks/results_recursion.md]

Until 2026-12-17 each model had its own per-sample loop: the ARX one summed ``A_k y(t-k)`` and
``B_k u(t-nk-k)`` with one small matrix product per lag and sample, the NARX one gathered every term (inputs
too) from a slot vector every sample.  Now ``ARXModel.simulate`` runs as ``NARXModel.from_arx(model)
.simulate``, whose recursion evaluates the terms of inputs only for all samples at once and applies the
output lags as one matrix per sample (a gather only for products with an output).  The two former loops are
kept below, verbatim but for names, as the reference: the table gives the median wall time of each and the
largest difference of the outputs (relative to the largest output), which must stay <= 1e-12.

The machine and its load average are recorded with the results (2 cores shared with other runs).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np
from crident.plants import ARXModel, NARXModel, table6_orders

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_narx import known_table6  # noqa: E402
from timing import shared_machine, wall_times  # noqa: E402


def former_arx_loop(model: ARXModel, u: np.ndarray, yp: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``ARXModel.simulate``'s loop before the merge (the reference)."""
    p, _m = model.shape
    L, N = model.nk + model.nb - 1, u.shape[0]
    ye = np.vstack([yp, np.zeros((N, p))])
    ue = np.vstack([up, u])
    Bbar = np.zeros((model.nk + model.nb, *model.B.shape[1:]))
    Bbar[model.nk:] = model.B
    for t in range(N):
        ty, tu = model.na + t, L + t
        acc = np.zeros(p)
        for k in range(1, model.na + 1):
            acc -= model.A[k - 1] @ ye[ty - k]
        for k in range(model.nk, L + 1):
            acc += Bbar[k] @ ue[tu - k]
        ye[ty] = acc
    return ye[model.na:].copy()


def former_narx_loop(model: NARXModel, u: np.ndarray, yp: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``NARXModel.simulate``'s loop before the merge (its ``_step_plan`` and recursion; the reference)."""
    p, m = model.shape
    ly, lu = model.lags
    slot = {("y", c, lag): 1 + c * ly + (lag - 1) for c in range(p) for lag in range(1, ly + 1)}
    slot |= {("u", j, lag): 1 + p * ly + j * (lu + 1) + lag for j in range(m) for lag in range(lu + 1)}
    a_idx, b_idx, coef = [], [], []
    for i, (terms, th) in enumerate(zip(model.terms, model.theta, strict=True)):
        for term, c in zip(terms, th, strict=True):
            idx = [slot[f] for f in term] + [0, 0]
            a_idx.append(idx[0])
            b_idx.append(idx[1])
            row = np.zeros(p)
            row[i] = c
            coef.append(row)
    a, b, C = np.asarray(a_idx), np.asarray(b_idx), np.asarray(coef).reshape(-1, p)
    N = u.shape[0]
    ye = np.vstack([yp, np.zeros((N, p))])
    ue = np.vstack([up, u])
    v = np.ones(1 + p * ly + m * (lu + 1))
    ylag, ulag = np.arange(1, ly + 1), np.arange(lu + 1)
    for k in range(N):
        ty, tu = ly + k, lu + k
        if ly:
            v[1:1 + p * ly] = ye[ty - ylag].T.reshape(-1)
        v[1 + p * ly:] = ue[tu - ulag].T.reshape(-1)
        ye[ty] = (v[a] * v[b]) @ C
    return ye[ly:].copy()


def arx_case(na: int, nb: int, nk: int, p: int, m: int, seed: int) -> ARXModel:
    """A seeded stable ARX model of the given orders."""
    rng = np.random.default_rng(seed)
    return ARXModel(0.3 * rng.uniform(-1, 1, (na, p, p)) / (max(na, 1) * p), rng.normal(size=(nb, p, m)), nk, 2.0)


def row(label: str, model: Any, former: Any, args: tuple[np.ndarray, ...], repeats: int) -> tuple[str, float]:
    """One table row: the shared recursion (``model.simulate(*args)``) against ``former(model, *args)``."""
    def new() -> np.ndarray:
        return model.simulate(*args)

    def old() -> np.ndarray:
        return former(model, *args)

    N = args[0].shape[0]
    y_new, y_old = new(), old()
    diff = float(np.max(np.abs(y_new - y_old)) / max(1.0, float(np.max(np.abs(y_old)))))
    t_new = statistics.median(wall_times(new, repeats)) * 1e3
    t_old = statistics.median(wall_times(old, repeats)) * 1e3
    return (f"| {label} | {N} | {t_old:.2f} | {t_new:.2f} | {t_old / t_new:.2f} | {diff:.1e} |", diff)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_recursion.md"))
    a = ap.parse_args()
    rng = np.random.default_rng(1)
    rows, diffs = [], []
    for (na, nb, nk, p, m) in [(2, 2, 1, 2, 2), (4, 5, 1, 2, 2), (1, 1, 0, 1, 1), (0, 3, 2, 2, 2)]:
        model = arx_case(na, nb, nk, p, m, seed=na * 100 + nb * 10 + nk)
        for N in (10, 100, 2262, 20000):
            u = rng.normal(size=(N, m))
            yp, up = rng.normal(size=(na, p)), rng.normal(size=(nk + nb - 1, m))
            r, d = row(f"ARX na={na} nb={nb} nk={nk}, {p} x {m}", model, former_arx_loop, (u, yp, up), a.repeats)
            rows.append(r)
            diffs.append(d)
    M = known_table6()
    assert [o.describe() for o in M.orders] == [o.describe() for o in table6_orders()]
    for N in (190, 2262, 20000):
        u = 0.5 * rng.normal(size=(N, 2))
        yp, up = 0.01 * rng.normal(size=(M.lags[0], 2)), rng.normal(size=(M.lags[1], 2))
        r, d = row("NARX Table 6 (55 terms per output), 2 x 2", M, former_narx_loop, (u, yp, up), a.repeats)
        rows.append(r)
        diffs.append(d)
    uc = 0.5 * rng.normal(size=(190, 2))
    t_po = statistics.median(wall_times(lambda: M.periodic_response(uc), a.repeats)) * 1e3
    lines = ["# The one recursion of ARXModel and NARXModel: former loops against the shared one", "",
             shared_machine() + "; "
             f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; median of {a.repeats} "
             "runs after a warm-up. Command: `python benchmarks/bench_recursion.py`.", "",
             "| model | N | former loop (ms) | shared recursion (ms) | speed-up | largest difference (rel.) |",
             "|---|---|---|---|---|---|", *rows, "",
             f"Largest difference over all rows: {max(diffs):.1e} (bound 1e-12). "
             f"`NARXModel.periodic_response` (Table 6 model, Ns = 190, Newton shooting on the shared recursion): "
             f"{t_po:.1f} ms.", "",
             "The shared recursion has a fixed cost per call of a few tenths of a millisecond (the NARX twin of an "
             "ARX model and its plan are built on every call), so for records of a few dozen samples the former "
             "ARX loop was faster by about that; from about a hundred samples on the shared one is faster, and an "
             "FIR model (na = 0) needs no loop at all.", ""]
    a.out.write_text("\n".join(lines))
    print("\n".join(lines))
    if max(diffs) > 1e-12:
        raise SystemExit(f"outputs differ by {max(diffs):.1e} > 1e-12")


if __name__ == "__main__":
    main()
