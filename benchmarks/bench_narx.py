"""Benchmark of the NARX fit (2.135) with Table 6's orders and of a constrained design with its predictor.

Usage::

    python benchmarks/bench_narx.py [--repeats 11] [--design-repeats 3] [--out benchmarks/results_narx.md]

Parts:

* **NARX fit** (``crident.estimation.NARX(table6_orders(), solver=...).fit``; 55 parameters per output, 110 in
  all) on a record of two kept cycles of ``Ns = 754`` (1508 samples; a third, leading cycle is dropped) of a
  seeded 2 x 2 zippered multisine through a known stable Table 6 NARX at ``T = 2``, with white output noise
  (seeded, SNR about 30 dB), per backend (``lstsq``, ``clarabel``, ``cvxpy``): median and spread of the wall
  time of the whole call (regressors, formulation, solve, verification) and the largest difference of the
  parameters from numpy's ``lstsq`` on the same regressors.
* **A constrained design with the NARX predictor**: min CF(y) of a 2-channel zippered multisine (``Ns =
  190``, ``T = 2``, 12 primary lines per channel, free phases) through the same NARX with ``|y|`` limited to
  0.9 of the unconstrained optimum's peak, from one seeded start: the periodic predictor through ``ipopt``
  (``--design-repeats`` runs) and ``pyomo`` (one run; the two are compared), and the leading-cycle predictor
  through ``ipopt`` (one run).  Every run solves a fresh formulation, so the wall time includes compilation
  (reported apart with the solve seconds and iterations).

Run with ``OPENBLAS_NUM_THREADS=1`` on a shared machine: numpy's multithreaded OpenBLAS slows the 3006 x 110
least-squares factorisation about thirty times when the cores are busy.

The machine and its load average are recorded with the results.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from crident.formulations import AmplitudeLimit, CrestFactor, Formulation, Multisine, NARXPredictor
from crident.plants import NARXModel, narx_regressors, narx_terms, table6_orders
from crident.solvers import SolveWarning, solve
from timing import shared_machine

from crident.estimation import NARX
from crident.signals.layouts import zippered

T = 2.0


def known_table6(seed: int = 0, dense: float = 0.004) -> NARXModel:
    """A stable, interacting 2 x 2 NARX with Table 6's orders, every parameter nonzero."""
    o = table6_orders()
    terms = narx_terms(o[0])
    idx = {t: k for k, t in enumerate(terms)}
    rng = np.random.default_rng(seed)
    th = [dense * rng.uniform(-1, 1, len(terms)) for _ in range(2)]
    core = [{(("y", 0, 1),): 0.6, (("y", 0, 2),): 0.1, (("y", 1, 1),): 0.05, (("u", 0, 1),): 0.3,
             (("u", 1, 2),): 0.1, (("y", 0, 1), ("y", 0, 1)): 0.05, (("u", 0, 1), ("u", 1, 1)): 0.04},
            {(("y", 1, 1),): 0.5, (("y", 0, 1),): 0.02, (("u", 0, 1),): 0.2, (("u", 1, 1),): -0.25,
             (("y", 1, 1), ("u", 0, 1)): 0.04, (("u", 1, 1), ("u", 1, 1)): -0.03}]
    for i in range(2):
        for t, c in core[i].items():
            th[i][idx[t]] += c
    return NARXModel(th, o, T, name="known-table6")


def fit_record(M: NARXModel, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    L = zippered(2, 754, T, 60)
    u_cycle = L.synthesize(np.random.default_rng(seed).uniform(0, 2 * np.pi, L.n_lines))
    u_cycle = u_cycle / np.abs(u_cycle).max()
    u = np.tile(u_cycle, (3, 1))
    y = M.simulate(u)[754:]
    u = u[754:]
    noise = np.random.default_rng(seed + 1).normal(size=y.shape) * y.std(axis=0) * 10 ** (-30 / 20)
    return u, y + noise


def timed(fn: Any, repeats: int, warm_up: bool) -> tuple[list[float], Any]:
    """Wall seconds of ``repeats`` calls of ``fn`` (after one warm-up call when asked) and the last result.

    ``timing.wall_times`` always warms up and drops the results; the conic fits and the designs take tens of
    seconds each and every call builds a fresh formulation (compilation included), so they are timed without
    the warm-up, and the last result gives the reported numbers."""
    if warm_up:
        fn()
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return ts, out


def fit_notes(M: NARXModel, u: np.ndarray, y: np.ndarray) -> list[str]:
    """Lines on how well the record determines the parameters: the condition number of ``Phi``, the noise-free
    recovery error on the same input, and the lstsq parameters' error at 30 dB."""
    Phi, _Y, _ = narx_regressors(u, y, M.orders[0])
    u3 = np.vstack([u[-754:], u])  # the kept record preceded by its leading cycle, noise-free
    y_clean = M.simulate(u3)[754:]
    exact = NARX().fit(u, y_clean, T=T)
    err_clean = max(float(np.max(np.abs(exact.theta_[i] - M.theta[i]))) for i in range(2))
    noisy = NARX().fit(u, y, T=T)
    err_noisy = max(float(np.max(np.abs(noisy.theta_[i] - M.theta[i]))) for i in range(2))
    return [f"Condition number of the regressor matrix Phi (1503 x 55): {np.linalg.cond(Phi):.3g}. Noise-free record "
            f"(same input): largest parameter error of the lstsq fit {err_clean:.2e}. With the 30 dB noise the "
            f"largest parameter error is {err_noisy:.2e} (equation-error least squares with noise on the fed-back "
            "outputs is biased, and this multisine record determines some product terms poorly), while the fitted "
            f"model's free run still matches the record: I_eval {noisy.model_.i_eval(u, y)[0]:.4f} %, "
            f"{noisy.model_.i_eval(u, y)[1]:.4f} %."]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--conic-repeats", type=int, default=2)
    ap.add_argument("--design-repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_narx.md"))
    ap.add_argument("--notes-only", action="store_true",
                    help="recompute only the fit notes and replace that paragraph of an existing --out file")
    a = ap.parse_args()
    warnings.simplefilter("ignore", SolveWarning)
    M = known_table6()
    u, y = fit_record(M)
    if a.notes_only:
        text = a.out.read_text().split("\n")
        k = next(i for i, line in enumerate(text) if line.startswith(("Largest error", "Condition number")))
        text[k:k + 1] = fit_notes(M, u, y)
        a.out.write_text("\n".join(text))
        print("\n".join(text))
        return
    Phi, Y, _ = narx_regressors(u, y, M.orders[0])
    ref = np.linalg.lstsq(Phi, Y, rcond=None)[0]
    rows = []
    for solver in ("lstsq", "clarabel", "cvxpy"):
        reps = a.repeats if solver == "lstsq" else a.conic_repeats
        ts, fit = timed(lambda s=solver: NARX(solver=s).fit(u, y, T=T), reps, warm_up=solver == "lstsq")
        diff = max(float(np.max(np.abs(fit.theta_[i] - ref[:, i]))) for i in range(2))
        rows.append((solver, reps, statistics.median(ts), min(ts), max(ts), diff, fit.result_.status))
        print(rows[-1], flush=True)

    L = zippered(2, 190, T, 12, amplitude=0.3)

    def make(limit: float | None, transient: str) -> Formulation:
        lim = [] if limit is None else [AmplitudeLimit("y", max_abs=limit)]
        return Formulation(Multisine(L), [NARXPredictor(M, transient=transient)], CrestFactor(("y",)), lim)

    free = solve(make(None, "periodic"), solver="ipopt", seed=1)
    limit = 0.9 * float(np.abs(free.signals["y"]).max())
    print("unconstrained", free.status, free.objective, limit, flush=True)
    design_rows = []
    runs = [("periodic", "ipopt", a.design_repeats), ("periodic", "pyomo", 1), ("leading-cycle", "ipopt", 1)]
    res = {}
    for transient, solver, reps in runs:
        ts, r = timed(lambda s=solver, tr=transient: solve(make(limit, tr), solver=s, seed=1), reps, warm_up=False)
        res[transient, solver] = r
        design_rows.append((transient, solver, reps, statistics.median(ts), min(ts), max(ts), r.compile_seconds,
                            r.solve_seconds, r.iterations, r.status, r.ok, r.objective, r.residuals["y.dynamics"],
                            float(np.abs(r.signals["y"]).max())))
        print(design_rows[-1], flush=True)
    ri, rp = res["periodic", "ipopt"], res["periodic", "pyomo"]
    d_obj = abs(ri.objective - rp.objective)
    d_ph = float(np.max(np.abs(ri.values["u.phase"] - rp.values["u.phase"])))
    lines = ["# NARX fit (Table 6 orders) and a constrained design with the NARX predictor", "",
             shared_machine() + "; "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Produced by `OPENBLAS_NUM_THREADS="
             f"{os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')} python benchmarks/bench_narx.py`.",
             "", f"## Fit: 2 x 2 NARX, 55 parameters per output, {u.shape[0]} samples (Ns = 754 x 2 kept cycles), "
             "SNR 30 dB", "",
             "| solver | repeats | median s | min s | max s | max abs. diff. of theta from numpy lstsq | status |",
             "|---|---|---|---|---|---|---|"]
    for s, reps, m, lo, hi, d, st in rows:
        lines.append(f"| {s} | {reps} | {m:.4f} | {lo:.4f} | {hi:.4f} | {d:.2e} | {st} |")
    lines += ["", *fit_notes(M, u, y), "",
              "Profiled with cProfile, nearly all of the clarabel and cvxpy time is the conic reduction "
              "(`solvers/conic.py`: CasADi's Jacobian of the least-squares gradient, 110 parameters), not the "
              "solvers.", "",
              "## Design: min CF(y), zippered Ns = 190, T = 2, 12 lines per channel, |y| <= 0.9 x unconstrained peak",
              "", "Wall time of `solve` on a fresh formulation (compilation included), seed 1 (one start).", "",
              "| transient | solver | runs | median s | min s | max s | compile s | solve s | iterations | status | ok "
              "| CF(y) | dynamics residual | max abs y |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for tr, s, reps, m, lo, hi, cs, ss, it, st, ok, obj, dyn, ymax in design_rows:
        lines.append(f"| {tr} | {s} | {reps} | {m:.3f} | {lo:.3f} | {hi:.3f} | {cs:.3f} | {ss:.3f} | {it} | {st} | "
                     f"{ok} | {obj:.8f} | {dyn:.1e} | {ymax:.6f} |")
    lines += ["", f"Unconstrained optimum (periodic, ipopt, same start): CF(y) = {free.objective:.6f}, limit |y| <= "
              f"{limit:.6f}. Periodic design, ipopt vs pyomo from the same start: objective difference {d_obj:.2e}, "
              f"largest phase difference {d_ph:.2e} rad."]
    lines.append("")
    a.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
