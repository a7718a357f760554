"""Benchmark of the reduced space's new coverage (issue 21): a closed loop, FromRest and NARX Weyl designs.

Usage::

    python benchmarks/bench_reduced_blocks.py [--cases table3,model0_90,model0_210,t13_378_dy0.08,...]
        [--solvers reduced-al,reduced-newton] [--ipopt table3,model0_90] [--out benchmarks/results_reduced_blocks.json]

Each case is one seeded start, solved by each of ``--solvers`` (and by Ipopt from the same start where ``--ipopt``
names it) in a fresh subprocess; CPU seconds are the child's own (``resource.getrusage``).  Reported: the objective
(max CF(u, y), or the Weyl ``t`` in the block's units), every limit family's residual as the registry verifies it,
and the limits recomputed on the second cycle of an independent simulation from rest (``DiscreteSS.simulate`` of
Model0, ``NARXModel.simulate``) for the Weyl designs.

Cases:

* ``table3``: :func:`crident.reproduce.table3.formulation` (Model0 under the (2.132) PI with decoupler, Ns = 210,
  104 reference lines with free snow, ``min max CF(u, y)``, four limits 0.5), seed 0.
* ``model0_90`` / ``model0_210``: :mod:`crident.reproduce.weyl_model0`'s Experiment 1 at L = 6 (one-sided rows),
  Ns = 90 (ns = 7) and the thesis' Ns = 210 (ns = 17), its seeded start scaled into the limits.
* ``t13_378_dy0.08`` / ``t13_378_dy0.008``: Table 13's Weyl designs at the thesis' Ns = 378 (ns = 25, 75
  harmonics, L = 6, two-sided mean rows, box 0.0085, ``|du| <= 0.01``, ``|y| <= 0.0085``, ``|dy|`` 0.08 as printed
  or 0.008): :func:`crident.reproduce.table13.weyl_formulation` with the chain's own NARX (Table 8's cases A and B
  at Ns = 378 on the column, :func:`table13_models`, cached), its feasible seeded start
  (:func:`crident.formulations.weyl_feasible_starts`, seed 0); every limit recomputed on the second cycle of
  ``NARXModel.simulate`` from rest.
* ``narx_378``: a Table 13-sized Weyl design, Ns = 378, 75 harmonics (ns = 25), L = 6, mean sums, leading-cycle
  :class:`~crident.formulations.NARXPredictor` -- of the known stable Table 6 NARX of ``bench_narx.py`` (55
  parameters per output), not Table 13's column-fitted model (its fit needs the column runs of Table 8) -- with
  ``|du| <= 0.5``, ``|y| <= 1``, ``|dy| <= 0.3`` and box 1, a feasible start (``weyl_feasible_start``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time, resource, warnings
import numpy as np
sys.path.insert(0, sys.argv[3])
from crident import formulations as F, solvers
case, solver = sys.argv[1], sys.argv[2]
extra = {}
if case == "table3":
    from crident.reproduce import table3
    f = table3.formulation(False)
    kw = {"starts": 1, "seed": 0}
elif case.startswith("model0"):
    from crident.reproduce import weyl_model0 as W
    Ns, ns = (90, 7) if case == "model0_90" else (210, 17)
    s = W.Settings(Ns=Ns, ns=ns)
    c = {"case": "exp1_L6", "kind": "weyl", "L": 6, "eps": 1e-3, "max_cf_y": None}
    f = W.formulation(s, c)
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    x0 = F.weyl_start_points(lay, 1, seed=0, formulation=f)
    kw = {"x0": x0[0] if isinstance(x0, list) else x0}
elif case.startswith("t13_378"):
    import pickle
    from crident.reproduce import table13
    d = pickle.load(open(sys.argv[4], "rb"))
    model = d["narx"]
    s13 = table13.Settings(Ns=378, ns=25)
    dy = 0.08 if case.endswith("0.08") else 0.008
    f = table13.weyl_formulation(s13, model, d["amp"], dy, Ns=378, ns=25, L=s13.weyl_L, box=s13.box)
    x0 = F.weyl_feasible_starts(f, 1, seed=0)[0]
    kw = {"x0": x0}
    if solver == "ipopt":
        kw["options"] = dict(s13.ipopt_options)
else:
    from bench_narx import known_table6
    model = known_table6()
    lay = F.weyl_layout(2, 378, model.T, 25, amplitude=1.0)
    f = F.weyl_design(lay, predictor=F.NARXPredictor(model, transient="leading-cycle"), L=6, box=1.0, mean=True,
                      max_du=0.5, max_abs_y=1.0, max_dy=0.3)
    x0 = F.weyl_feasible_starts(f, 1, seed=0)[0]
    kw = {"x0": x0}
t0 = time.process_time()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    res = solvers.solve(f, solver, **kw)
cpu = time.process_time() - t0
out = {"case": case, "solver": solver, "cpu": cpu, "status": res.status, "ok": bool(res.ok),
       "feasible": bool(res.feasible), "objective": float(res.objective), "max_residual": float(res.max_residual),
       "iterations": int(res.iterations),
       "limits": {k: float(v) for k, v in res.residuals.items() if k.startswith("limit_")}}
if case != "table3":  # the limits on the second cycle of an independent simulation from rest
    u = np.asarray(res.signals["u"])
    N = u.shape[0]
    if case.startswith("model0"):
        from crident.plants import model0
        from crident.systems import to_discrete
        y, _x = to_discrete(model0(), 15.0).simulate(np.vstack([u, u]))
        lim = {"abs_u": 1.0, "du": 0.5, "abs_y": 1.0, "dy": 0.5}
    elif case.startswith("t13_378"):
        from crident.reproduce import table8
        y = model.simulate(np.vstack([u, u]))
        lim = {"du": table8.LIMITS["max_du"], "abs_y": s13.box, "dy": dy}
    else:
        y = model.simulate(np.vstack([u, u]))
        lim = {"du": 0.5, "abs_y": 1.0, "dy": 0.3}
    y2, dy2 = y[N:], np.diff(y[N - 1:], axis=0)
    got = {"abs_u": float(np.abs(u).max()), "du": float(np.abs(u - np.roll(u, 1, axis=0)).max()),
           "abs_y": float(np.abs(y2).max()), "dy": float(np.abs(dy2).max())}
    out["second_cycle_excess"] = {k: max(0.0, got[k] - v) for k, v in lim.items()}
    out["second_cycle_y_error"] = float(np.abs(y2 - np.asarray(res.signals["y"])).max())
    blk = next(b for b in f.blocks if isinstance(b, F.WeylDiscrepancy))
    out["weyl_t_recomputed"] = float(max(blk.eps, blk.largest(y2)))
else:
    out["cf"] = {k: float(v["CF"]) for k, v in res.metrics.items()}
out["cpu_total"] = resource.getrusage(resource.RUSAGE_SELF).ru_utime + resource.getrusage(resource.RUSAGE_SELF).ru_stime
print(json.dumps(out))
"""


def table13_models(path: str) -> str:
    """Table 13's chain models at the thesis' Ns = 378 (Table 8's cases A and B on the column, the NARX and the
    Weyl line amplitude of :func:`crident.reproduce.table13.reproduce`), pickled to ``path`` once."""
    import pickle

    import numpy as np

    from crident.reproduce import table8, table13
    from crident.signals.gamma import gamma_range

    if Path(path).exists():
        return path
    s = table13.Settings(Ns=378, ns=25)
    t8 = s.table8_settings()
    col = table8.column()
    resM = table8.design("A", t8, {}, 15.0)
    kept = table8.run_on_column("A", col, {k: np.asarray(v) for k, v in resM.signals.items()}).cycles(table8.SKIP)
    models = table8.fit_models(kept.u, kept.y, "auto")
    gamma = float(round(gamma_range(np.asarray(models["arx"].gain()), [1.0, 1.0])[1]))
    resB = table8.design("B", t8, models, gamma)
    keptB = table8.run_on_column("B", col, {k: np.asarray(v) for k, v in resB.signals.items()}).cycles(table8.SKIP)
    table8.refit_for_loop(models, keptB.u, keptB.y, "B", t8, gamma)
    Path(path).write_bytes(pickle.dumps({"narx": models["narx"], "amp": table13.weyl_amplitude(s, models, gamma),
                                         "gamma": gamma}))
    return path


def run(case: str, solver: str, timeout: float, models: str = "") -> dict:
    here = str(Path(__file__).resolve().parent)
    try:
        p = subprocess.run([sys.executable, "-c", CHILD, case, solver, here, models], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"case": case, "solver": solver, "status": f"stopped after {timeout:.0f} s wall"}
    if p.returncode != 0:
        return {"case": case, "solver": solver, "status": "error", "stderr": p.stderr[-2000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def markdown(rows: list[dict]) -> str:
    """The table of ``rows`` (one per case and solver)."""
    head = ("| case | solver | CPU (s) | status | ok | objective | iterations | largest limit residual | "
            "second-cycle excess (independent simulation) |\n|---|---|---|---|---|---|---|---|---|")
    out = [head]
    for r in rows:
        if "cpu" not in r:
            out.append(f"| {r['case']} | {r['solver']} | - | {r['status']} | - | - | - | - | - |")
            continue
        lim = max(r["limits"].values(), default=0.0)
        sc = r.get("second_cycle_excess")
        sct = "-" if sc is None else ", ".join(f"{k} {v:.1e}" for k, v in sc.items())
        out.append(f"| {r['case']} | {r['solver']} | {r['cpu']:.1f} | {r['status']} | {r['ok']} | {r['objective']:.5g} "
                   f"| {r['iterations']} | {lim:.1e} | {sct} |")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default="table3,model0_90,model0_210,t13_378_dy0.08,t13_378_dy0.008")
    ap.add_argument("--solvers", default="reduced-al,reduced-newton")
    ap.add_argument("--ipopt", default="table3,model0_90")
    ap.add_argument("--models", default=str(Path(tempfile.gettempdir()) / "crident_table13_models_378.pkl"),
                    help="cache of Table 13's chain models (computed when missing)")
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_reduced_blocks.json")))
    ap.add_argument("--render", default=None, help="print the Markdown table of a results JSON and stop")
    args = ap.parse_args()
    if args.render:
        print(markdown(json.loads(Path(args.render).read_text())))
        return
    rows = []
    cases = args.cases.split(",")
    models = table13_models(args.models) if any(c.startswith("t13_378") for c in cases) else ""
    for case in cases:
        for solver in args.solvers.split(",") + (["ipopt"] if case in args.ipopt.split(",") else []):
            rows.append(run(case, solver, args.timeout, models))
            print(json.dumps(rows[-1]), flush=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
