"""Why Table 3's reduced-newton design ends above Ipopt's: the two designs from the same start, compared (issue 21).

Usage::

    python benchmarks/table3_optima.py ipopt [--seed 0] [--from DESIGN.json] [--max-iter N]
    python benchmarks/table3_optima.py newton [--seed 0 | --start I --of N | --from DESIGN.json]
        [--options JSON] [--feasible-first FACTOR --first-iter K]
    python benchmarks/table3_optima.py analyse DESIGN.json [DESIGN.json ...]

Every design is written to ``--dir`` (default ``/tmp/crident_table3_optima``) as JSON: ``theta`` (the 104
reference phases, then the 52 snow scales, :class:`crident.solvers.reduced.ReducedSpace` order), ``F`` (max CF(u,
y) recomputed in the reduced space), the start, the CPU seconds of the solve (``time.process_time``), iterations and
status.

* ``ipopt``: :func:`crident.reproduce.table3.formulation` through ``solvers.solve(f, "ipopt", x0=...)`` from table3's
  seeded start (:func:`crident.solvers.strategies.start_points`, the start ``reproduce table3`` uses) or from a
  design; ``--max-iter`` stops Ipopt early (its last iterate, to look at its path).
* ``newton``: :func:`crident.solvers.reduced_newton.reduced_newton` from the same start, the ``I``-th of ``N``
  seed-0 starts, or a design; ``--feasible-first s`` first runs ``K`` iterations with every limit scaled by ``s``
  (``strategies.scaled_limits``) and the penalty at 1000 (a feasibility phase, as Ipopt's first iterations are),
  then the solve on the model.
* ``analyse``: per design the crest factor per target, the rows within ``1e-5`` of the level or of a bound per
  family, the snow scales, the KKT multipliers (nonnegative least squares on those rows' gradients in ``(theta,
  tau)``: residual, how many are positive, their rank, the multiplier mass per limit family), the null space of the
  active gradients and the Lagrangian's Hessian on it (:func:`crident.solvers.reduced_newton.lagrangian_hessian`
  with these multipliers), the full Hessian's inertia, and where reduced-newton goes from the design in 40
  iterations.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np
from crident.solvers import strategies
from crident.solvers.reduced_al import _row_scales
from crident.solvers.reduced_newton import _Rows, _target_jacobians, lagrangian_hessian, newton_space, reduced_newton

from crident import solvers
from crident.reproduce import table3

FAMILIES = ("du upper", "du lower", "u upper", "u lower", "dy upper", "dy lower", "y upper", "y lower")


def _start(f, args) -> tuple[np.ndarray, str]:
    sp = newton_space(f)
    if args.src:
        d = json.loads(Path(args.src).read_text())
        return np.asarray(d["theta"]), f"design {args.src}"
    if args.of:
        return sp.theta(strategies.start_points(f, args.of, 0)[args.start]), f"start {args.start} of {args.of}, seed 0"
    return sp.theta(strategies.start_points(f, 1, args.seed)[0]), f"table3 start, seed {args.seed}"


def run_ipopt(args) -> dict:
    f = table3.formulation(False)
    sp = newton_space(f)
    th0, what = _start(f, args)
    opts = {"ipopt.max_iter": args.max_iter} if args.max_iter else None
    t0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solvers.solve(f, "ipopt", x0=sp.values(th0), options=opts)
    cpu = time.process_time() - t0
    th = sp.theta(res.values)
    return {"method": "ipopt", "start": what, "theta": th.tolist(), "F": sp.objective(th), "cpu": cpu,
            "iterations": int(res.iterations), "status": res.status, "violation": sp.max_violation(th)}


def run_newton(args) -> dict:
    f = table3.formulation(False)
    sp = newton_space(f)
    th, what = _start(f, args)
    opts = json.loads(args.options) if args.options else {}
    t0 = time.process_time()
    first = None
    if args.feasible_first:
        sp1 = newton_space(strategies.scaled_limits(f, args.feasible_first))
        th, st1, s1 = reduced_newton(sp1, th, {"penalty": 1000.0, "penalty_max": 1000.0, "restore_iter": 0,
                                                "max_iter": args.first_iter})
        first = {"factor": args.feasible_first, "iterations": s1["iterations"], "F": sp.objective(th),
                 "violation": sp.max_violation(th), "cpu": time.process_time() - t0}
    th, st, stats = reduced_newton(sp, th, opts)
    cpu = time.process_time() - t0
    hist = [t[0] for t in stats["trace"]]
    return {"method": "reduced-newton", "start": what, "options": opts, "feasible_first": first,
            "theta": th.tolist(), "F": sp.objective(th), "cpu": cpu, "iterations": stats["iterations"], "status": st,
            "violation": sp.max_violation(th), "converged": stats["converged"], "predicted": stats["predicted"],
            "F_at": {str(k): hist[k] for k in (30, 60, 100, 150, 200) if k < len(hist)}}


def analyse(path: str, tol: float = 1e-5) -> dict:
    """The KKT and curvature analysis of one design (module notes)."""
    from scipy.optimize import nnls

    f = table3.formulation(False)
    sp = newton_space(f)
    scales = _row_scales(sp)
    d = json.loads(Path(path).read_text())
    th = np.asarray(d["theta"], dtype=float)
    pt = _Rows(sp, th, scales, None)
    tj = _target_jacobians(sp, th, pt)
    rows, labels = [], []
    for ti, (y, (J, gr), r) in enumerate(zip(pt.ys, tj, pt.rms, strict=True)):
        k = np.flatnonzero(np.abs(y) >= pt.F * (1 - tol))
        sg = np.where(y[k] >= 0, 1.0, -1.0)
        rows.append(np.hstack([sg[:, None] * (J[k] / r - np.outer(y[k], gr) / r), -np.ones((k.size, 1))]))
        labels += [("obj", ti, int(kk), 0) for kk in k]
    for li, (lim, g, sc) in enumerate(zip(sp.limits, pt.g, scales, strict=True)):
        kk, jj = np.nonzero(g >= -tol)
        if kk.size:
            Jl = sp.signal_jacobian(th, lim.signal, kk, np.asarray(lim.channels)[jj], move=lim.move) * (lim.sign / sc)
            rows.append(np.hstack([Jl, np.zeros((kk.size, 1))]))
            labels += [("lim", li, int(a), int(b)) for a, b in zip(kk, jj, strict=True)]
    a = th[sp.n_lines:]
    for j in np.flatnonzero(a <= 1e-7):
        e = np.zeros((1, sp.n + 1))
        e[0, sp.n_lines + j] = -1.0
        rows.append(e)
        labels.append(("scale at 0", int(j), 0, 0))
    G = np.vstack(rows)
    rhs = np.zeros(sp.n + 1)
    rhs[-1] = -1.0  # d tau / d (theta, tau) + G' lam = 0
    lam, res = nnls(G.T, rhs, maxiter=20000)
    act = lam > 1e-9
    wobj = np.zeros(sp.Ns * len(sp.targets))
    wlim = [np.zeros_like(g) for g in pt.g]
    for (kind, i, k, c), v in zip(labels, lam, strict=True):
        if v > 0 and kind == "obj":
            wobj[i * sp.Ns + k] = v
        elif v > 0 and kind == "lim":
            wlim[i][k, c] = v
    H = lagrangian_hessian(sp, th, wobj, wlim, scales)
    H = 0.5 * (H + H.T)
    ev = np.linalg.eigvalsh(H)
    _u, S, Vt = np.linalg.svd(G[act])
    rank = int(np.sum(S > 1e-9 * S[0]))
    N = Vt[rank:].T
    Hf = np.zeros((sp.n + 1, sp.n + 1))
    Hf[:sp.n, :sp.n] = H
    red = np.linalg.eigvalsh(N.T @ Hf @ N).tolist() if N.shape[1] else []
    fam = {name: float(sum(v for (kind, i, _k, _c), v in zip(labels, lam, strict=True) if kind == "lim" and i == li))
           for li, name in enumerate(FAMILIES)}
    t0 = time.process_time()
    th2, st2, s2 = reduced_newton(sp, th, {"max_iter": 40})
    return {
        "design": path, "method": d.get("method"), "start": d.get("start"), "F": pt.F,
        "cf": [float(np.max(np.abs(y))) for y in pt.ys], "rms": pt.rms, "violation": pt.viol,
        "rows_within_tol": {"objective per target": [int(sum(1 for L in labels if L[0] == "obj" and L[1] == t))
                                                     for t in range(len(sp.targets))],
                            **{n: int(np.sum(g >= -tol)) for n, g in zip(FAMILIES, pt.g, strict=True)}},
        "limit_max": {n: float(np.max(g)) for n, g in zip(FAMILIES, pt.g, strict=True)},
        "snow": {"max": float(a.max()), "mean": float(a.mean()), "at_zero": int(np.sum(a <= 1e-7)),
                 "at_upper": int(np.sum(a >= table3.SNOW[1] - 1e-7))},
        "kkt": {"rows": int(G.shape[0]), "nnls_residual": float(res), "positive": int(act.sum()),
                "rank_active": rank, "n_plus_1": sp.n + 1, "objective_mass": float(lam[:sum(1 for L in labels
                                                                                              if L[0] == "obj")].sum()),
                "limit_mass": fam},
        "null_space_dim": int(N.shape[1]), "reduced_hessian_eigenvalues": red,
        "hessian": {"negative": int(np.sum(ev < -1e-8 * abs(ev).max())), "n": int(ev.size), "lowest": float(ev[0]),
                    "largest": float(ev[-1])},
        "newton_40_from_here": {"F": sp.objective(th2), "status": st2, "iterations": s2["iterations"],
                                "cpu": time.process_time() - t0},
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("ipopt", "newton", "analyse"))
    ap.add_argument("designs", nargs="*")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--of", type=int, default=0)
    ap.add_argument("--from", dest="src", default="")
    ap.add_argument("--max-iter", type=int, default=0)
    ap.add_argument("--options", default="")
    ap.add_argument("--feasible-first", type=float, default=0.0)
    ap.add_argument("--first-iter", type=int, default=15)
    ap.add_argument("--name", default="")
    ap.add_argument("--dir", default="/tmp/crident_table3_optima")
    args = ap.parse_args()
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    if args.what == "analyse":
        for p in args.designs:
            print(json.dumps(analyse(p)), flush=True)
        return
    row = run_ipopt(args) if args.what == "ipopt" else run_newton(args)
    name = args.name or f"{args.what}_seed{args.seed}"
    (out / f"{name}.json").write_text(json.dumps(row) + "\n")
    print(json.dumps({k: v for k, v in row.items() if k != "theta"}), flush=True)


if __name__ == "__main__":
    main()
