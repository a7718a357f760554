"""Benchmarks of the MFD fits of the Shell case (3.81) through the registry.

1. One weighted equation-error MFD fit (the first Sanathanan-Koerner step, elementwise weights).
2. One control-relevant fit ``crident.estimation.crpe_fit`` (SK, then Gauss-Newton) with the MPC weight of
   Section 7.2 (``PH = 35``, ``MH = 5``, ``Ywt = [1 1]``, ``Uwt = [45 90]``, redesigned on every iterate), spectrum
   ``r - d`` a unit step of each setpoint (as ``crident reproduce chapter3``; a constant ``[1, 1]`` for
   contrast), full-column data (every element on every line, as orthogonal multisines over two cycles give),
   order [1, 1, 1] and [1, 1, 12]; median wall time, and from one profiled run the
   share of the registry solves, the weights (MPC design and loop responses), the spectral radius guard and
   the Kronecker assembly.

Usage::

    python benchmarks/bench_mfd.py [--repeats 21] [--out benchmarks/results_mfd.md]

The fit: ``crident.estimation.MFDFit(1, 1, 1, solver=...).fit`` (order [na = nb = nd = 1] of Section 7.2, full
``A``) on the exact sampled response of the modified Shell plant (3.81) at ``T = 4`` min, ``Ns = 698`` on the
20 lines ``k = 1..20`` zippered between the two inputs (odd lines input 1, even lines input 2; not the
thesis' design grid), with seeded elementwise weights in [0.5, 2].  Wall time of the whole call (building the
formulation, solving, verifying) per backend, and the largest difference of ``theta`` from ``lstsq``'s.
The machine and its load average are recorded with the results.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time
from pathlib import Path

import numpy as np
from crident.plants import shell_ch3_modified
from timing import shared_machine, wall_times

from crident.control.mpc import MPC
from crident.estimation import MFDFit, crpe_fit
from crident.frequency import FrequencyResponse

PARTS = {  # (file suffix, function name) -> label; cumulative seconds from the profile
    ("solvers/strategies.py", "multistart"): "SK solves through `reweighted` (conic reduction, Clarabel, verify)",
    ("solvers/base.py", "solve"): "Gauss-Newton solves through `solve` (same steps)",
    ("solvers/conic.py", "_reduce"): "  of which the conic reduction (CasADi Jacobians of the LS graph)",
    ("estimation/crpe.py", "control_relevant_weights"): "weights (MPC design, loop responses, S~)",
    ("estimation/crpe.py", "spectral_radius"): "spectral radius guard (3.54)",
    ("control/mpc.py", "__init__"): "  MPC designs (inside the weights and the guard; one per candidate model)",
    ("estimation/crpe.py", "_assemble"): "Kronecker rows (3.67)-(3.68)",
    ("estimation/crpe.py", "_check_rank"): "rank checks (SVD)",
}


def _crpe_rows(G: np.ndarray, w: np.ndarray, T: float, Ns: int, k: np.ndarray, repeats: int) -> list[str]:
    def ctrl(m):  # noqa: ANN001, ANN202
        return MPC(m, T, PH=35, MH=5, Ywt=[1, 1], Uwt=[45, 90]).as_linear_controller()

    z = np.exp(2j * np.pi * k / Ns)
    spectra = {  # the setpoint steps of `crident reproduce chapter3` (m x p post-weight), and one direction
        "steps I/(1-z^-1)": np.eye(2)[None, :, :] / (1.0 - 1.0 / z)[:, None, None],
        "constant [1, 1]": [1.0, 1.0],
    }
    out = ["", "## Control-relevant fit `crpe_fit` (MPC weight, full-column data)", "",
           "The spectrum `steps I/(1-z^-1)` is the one `crident reproduce chapter3` uses (a unit step of each "
           "setpoint); `constant [1, 1]` (one direction, an m x 1 post-weight) is shown for contrast: its "
           "iterations wander (see the output error and rho).", "",
           "| order [a, b, d] | spectrum | solver | median s | min s | max s | iterations (SK + GN) | stages | "
           "weighted error | output error | max rho (3.54) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    prof_lines = []
    F = FrequencyResponse(G, k, Ns, T, np.ones(G.shape, dtype=bool))
    cases = [(1, "steps I/(1-z^-1)", "clarabel"), (1, "steps I/(1-z^-1)", "lstsq"),
             (12, "steps I/(1-z^-1)", "clarabel"), (1, "constant [1, 1]", "clarabel")]
    for d, spec, solver in cases:
        def fit(d=d, spec=spec, solver=solver):  # noqa: ANN001, ANN202
            return crpe_fit(F, 1, 1, d, controller=ctrl, spectrum=spectra[spec], solver=solver)
        ts = wall_times(fit, repeats)
        r = fit()
        n_sk = sum(h["stage"] == "sk" for h in r.history)
        stages = "; ".join(f"{k}: {v.split(':')[0]}" for k, v in r.stages.items())
        out.append(f"| [1, 1, {d}] | {spec} | {solver} | {statistics.median(ts):.3f} | {min(ts):.3f} | "
                   f"{max(ts):.3f} | {n_sk} + {r.iterations - n_sk} | {stages} | {r.weighted_error:.4g} | "
                   f"{r.output_error:.4g} | {r.spectral_radius:.3f} |")
        if solver == "clarabel" and spec.startswith("steps"):
            pr = cProfile.Profile()
            pr.enable()
            fit()
            pr.disable()
            st = pstats.Stats(pr)
            total = max(v[3] for v in st.stats.values())
            parts = {label: 0.0 for label in PARTS.values()}
            for (fname, _, func), v in st.stats.items():
                for (suffix, name), label in PARTS.items():
                    if fname.endswith(suffix) and func == name:
                        parts[label] += v[3]
            prof_lines.append(f"Order [1, 1, {d}], clarabel, one profiled call ({total:.3f} s under the "
                              "profiler; cumulative seconds per part):")
            prof_lines.append("")
            prof_lines += [f"- {label}: {sec:.3f} s ({100 * sec / total:.0f} %)" for label, sec in parts.items()]
            prof_lines.append("")
    return [*out, "", *prof_lines]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results_mfd.md"))
    a = ap.parse_args()
    T, Ns = 4.0, 698
    k = np.arange(1, 21)
    w = 2 * np.pi * k / (Ns * T)
    G = shell_ch3_modified().line_response(k, Ns, T)
    ex = np.zeros((20, 2), dtype=bool)
    ex[np.arange(20), np.arange(20) % 2] = True
    W = np.random.default_rng(0).uniform(0.5, 2.0, G.shape)
    F = FrequencyResponse(G, k, Ns, T, np.ones(G.shape, dtype=bool))
    ref = MFDFit(1, 1, 1).fit(F, weights=W, excited=ex).theta_
    rows = []
    for solver in ("lstsq", "clarabel", "cvxpy"):
        ts = wall_times(lambda s=solver: MFDFit(1, 1, 1, solver=s).fit(F, weights=W, excited=ex), a.repeats)
        th = MFDFit(1, 1, 1, solver=solver).fit(F, weights=W, excited=ex).theta_
        rows.append((solver, statistics.median(ts), min(ts), max(ts), float(np.max(np.abs(th - ref)))))
    lines = ["# Weighted MFD fit (Shell (3.81), 2x2, order 1, 20 lines) timings", "",
             shared_machine() + "; "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {a.repeats} repeats.", "",
             "Equation-error step only (the first Sanathanan-Koerner step), 8 parameters, 40 real equations per "
             "output. The issue's target is one weighted fit under 1 s.", "",
             "| solver | median s | min s | max s | max abs. diff. of theta from lstsq |",
             "|---|---|---|---|---|"]
    lines += [f"| {s} | {m:.4f} | {lo:.4f} | {hi:.4f} | {d:.2e} |" for s, m, lo, hi, d in rows]
    full_G = G  # line_response gives every element on every line: the full-column (Shell) case
    lines += _crpe_rows(full_G, w, T, Ns, k, max(3, a.repeats // 3))
    lines.append("")
    a.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
