"""ipopt and pyomo from the same start: the same NLP, the same optimum? (issues #11 and #12)

Usage::

    python benchmarks/bench_agree.py [--models FILE.pkl] [--skip-case-d] [--seeds 4] [--out benchmarks/results_agree.md]

Parts:

* **NLP layout** of case D (Table 8, NARX predictor, ``compare_Ns = 126``) and of a Weyl Model0 design: sizes,
  whether the pyomo backend's variable order, row order, bounds and sparsity are the ipopt backend's, and how far
  ``g``, its Jacobian and the Lagrangian's Hessian differ at a start point.
* **Case D** through :func:`crident.reproduce.table8.compare_backends` at the full setting (``Settings()``,
  ``compare_Ns = 126``): default options and Ipopt's monotone barrier update, ipopt vs pyomo, with the control
  ipopt MX vs ipopt SX (``expand=True``); and the pyomo backend on the ``.nl`` file's own order
  (``PyomoBackend(layout="nl")``, what it did before) under both option sets.  The models come from cases A and
  B on the column as in ``table8.reproduce`` (about 90 s), or from ``--models`` (a pickle this script writes).
* **Weyl Model0** (``weyl_design``, Ns = 24, 2 groups, L = 1, 2, 3; seeded ``weyl_start_points``): per option set
  (default, monotone, limited-memory Hessian) and seed, ipopt against pyomo and against pyomo on the ``.nl``
  order: how many seeds give the same optimum (objective 1e-6, variables 1e-6 with phases wrapped) and the same
  iteration count.
* **First differing iterate** (Ipopt's ``print_level`` 5 iteration lines of both backends, default options,
  Weyl L = 1 seed 0): the first iteration whose printed objective differs.

The machine and its load average are recorded with the results.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import platform
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from crident.plants import model0
from crident.solvers.ipopt import compiled_nlp
from crident.solvers.pyomo_backend import PyomoBackend

from crident import formulations as F
from crident import solvers
from crident.reproduce import table8 as t8

OWN = "pyomo-nl-own-order"
OPTION_SETS = {"default": {}, "monotone": {"ipopt.mu_strategy": "monotone"},
               "limited-memory": {"ipopt.hessian_approximation": "limited-memory"}}


def models_full(path: str | None) -> dict[str, Any]:
    """Table 8's ARX/NARX models at the full setting (cases A and B on the column), cached in ``path``."""
    if path and os.path.exists(path):
        with open(path, "rb") as fh:
            return pickle.load(fh)
    from crident.signals.gamma import gamma_range

    s = t8.Settings()
    col = t8.column()
    res_a = t8.design("A", s, {}, 15.0)
    run = t8.run_on_column("A", col, {k: np.asarray(v) for k, v in res_a.signals.items()})
    kept = run.cycles(t8.SKIP)
    models = t8.fit_models(kept.u, kept.y, s.narx_source)
    gamma = float(round(gamma_range(np.asarray(models["arx"].gain()), [1.0, 1.0])[1]))
    res_b = t8.design("B", s, models, gamma)
    run_b = t8.run_on_column("B", col, {k: np.asarray(v) for k, v in res_b.signals.items()}, models.get("Kc"))
    kept_b = run_b.cycles(t8.SKIP)
    t8.refit_for_loop(models, kept_b.u, kept_b.y, "B", s, gamma)
    out = {"models": models, "gamma": gamma}
    if path:
        with open(path, "wb") as fh:
            pickle.dump(out, fh)
    return out


def case_d_settings(Ns: int = 126) -> t8.Settings:
    s = t8.Settings()
    return t8.Settings(**{**s.__dict__, "Ns": Ns, "ns": max(1, s.ns * Ns // s.Ns),
                          "y_cf_room": t8.Settings.quick_mode().y_cf_room})


def weyl(L: int) -> tuple[F.Formulation, Any]:
    lay = F.weyl_layout(2, 24, 15.0, 2, amplitude=1.0)
    return F.weyl_design(lay, model0(), L=L, eps=1e-3, box=1.0, max_abs_u=1.0, max_du=0.5, max_abs_y=1.0,
                         max_dy=0.5), lay


def nlp_layout(f: F.Formulation, x: dict[str, np.ndarray]) -> dict[str, Any]:
    import casadi as ca

    ci, _ = compiled_nlp(f, {})
    cp, _ = PyomoBackend().compiled(f, {})
    xi = ci.pack(x)
    lam = np.random.default_rng(1).normal(size=ci.lbg.size)
    gi, gp = (np.asarray(c.solver.get_function("nlp_g")(xi, [])).ravel() for c in (ci, cp))
    Ji, Jp = (c.solver.get_function("nlp_jac_g")(xi, [])[1] for c in (ci, cp))
    Hi, Hp = (c.solver.get_function("nlp_hess_l")(xi, [], 1.0, lam) for c in (ci, cp))
    identity = (np.array_equal(cp.columns, np.arange(cp.columns.size))
                and np.array_equal(cp.rows, np.arange(cp.rows.size)))
    row = {"n": ci.vector.size, "m": int(ci.lbg.size), "nl_order_is_formulations": bool(identity),
           "same_layout": cp.vector.layout == ci.vector.layout,
           "same_bounds": all(np.array_equal(a, b) for a, b in ((ci.lbx, cp.lbx), (ci.ubx, cp.ubx), (ci.lbg, cp.lbg),
                                                                (ci.ubg, cp.ubg))),
           "jac_nnz": [Ji.nnz(), Jp.nnz()], "hess_nnz": [Hi.nnz(), Hp.nnz()],
           "same_sparsity": Ji.sparsity() == Jp.sparsity() and Hi.sparsity() == Hp.sparsity(),
           "g_rows_differing": int((gi != gp).sum()), "g_rel": float(np.abs(gi - gp).max() / np.abs(gi).max())}
    if row["same_sparsity"]:
        for k, (a, b) in (("jac", (Ji, Jp)), ("hess", (Hi, Hp))):
            A, B = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
            row[f"{k}_differing"] = int((A != B).sum())
            row[f"{k}_rel"] = float(np.abs(A - B).max() / np.abs(A).max())
    return row


def full_start(f: F.Formulation, x0: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The complete start point ``solve`` hands a backend for the partial ``x0``."""
    got: dict[str, np.ndarray] = {}
    orig = PyomoBackend.solve_once

    def grab(self: Any, formulation: Any, x: dict[str, np.ndarray], options: dict[str, Any]) -> Any:
        got.update({k: np.asarray(v).copy() for k, v in x.items()})
        return orig(self, formulation, x, options)

    PyomoBackend.solve_once = grab  # type: ignore[method-assign]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solvers.solve(f, "pyomo", x0=[x0], options={"ipopt.max_iter": 0})
    finally:
        PyomoBackend.solve_once = orig  # type: ignore[method-assign]
    return got


def same(a: solvers.Result, b: solvers.Result, tol: float = 1e-6) -> bool:
    if not (a.ok and b.ok) or abs(a.objective - b.objective) > tol:
        return False
    for k, va in a.values.items():
        d = np.asarray(b.values[k]) - np.asarray(va)
        if k.endswith(".phase"):
            d = np.angle(np.exp(1j * d))
        if np.abs(d).max() > tol:
            return False
    return True


@contextlib.contextmanager
def c_stdout(path: str):
    """Redirect the C-level stdout (Ipopt's prints) to ``path``."""
    sys.stdout.flush()
    fd = os.dup(1)
    with open(path, "w") as fh:
        os.dup2(fh.fileno(), 1)
        try:
            yield
        finally:
            sys.stdout.flush()
            os.dup2(fd, 1)
            os.close(fd)


ITER = re.compile(r"^\s*(\d+)r?\s+(-?\d\.\d+e[+-]\d+)\s+(\d\.\d+e[+-]\d+)")


def first_difference(f: F.Formulation, x0: Any, options: dict[str, Any]) -> dict[str, Any]:
    """Iteration lines of ipopt, pyomo and pyomo on the ``.nl`` order: per pyomo variant the first iteration
    whose printed objective or primal infeasibility differs from ipopt's (printed to 8 digits: relative
    differences above about 1e-8) and the iteration counts."""
    logs = {}
    opts = {**options, "ipopt.print_level": 5}
    for b in ("ipopt", "pyomo", OWN):
        with tempfile.NamedTemporaryFile("r", suffix=".log", delete=False) as tmp:
            name = tmp.name
        with c_stdout(name), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solvers.solve(f, b, x0=x0, options=opts)
        logs[b] = [m.groups() for ln in Path(name).read_text().splitlines() if (m := ITER.match(ln))]
        os.unlink(name)
    out: dict[str, Any] = {"ipopt_iterations": len(logs["ipopt"]) - 1}
    for b in ("pyomo", OWN):
        k = next((int(a[0]) for a, c in zip(logs["ipopt"], logs[b], strict=False) if a[1:] != c[1:]), None)
        out[b] = {"first_differing_iteration": k, "iterations": len(logs[b]) - 1}
    return out


def lift_rms_case_d(d: dict[str, Any], seeds: int) -> list[dict[str, Any]]:
    """Case D (Ns = 126) through ipopt with ``CrestFactor(("y",))`` and with ``lift_rms=True``, from the same
    seeded phases (``initial_point`` of the unlifted model, its ``u.*`` entries), both barrier updates."""
    s = case_d_settings()

    def form(lift: bool) -> F.Formulation:
        f = t8.formulation("D", s, d["models"], d["gamma"])
        if not lift:
            return f
        return F.Formulation(f.signal, f.outputs, F.CrestFactor(("y",), lift_rms=True), f.limits, name=f.name)

    rows = []
    for seed in range(seeds):
        x0 = {k: v for k, v in form(False).initial_point(np.random.default_rng(seed)).items() if k.startswith("u.")}
        for mu in ("adaptive", "monotone"):
            r = {}
            for lift in (False, True):
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    res = solvers.solve(form(lift), "ipopt", x0=[x0], options={"ipopt.mu_strategy": mu})
                r[lift] = (res, time.perf_counter() - t0)
            (a, ta), (b, tb) = r[False], r[True]
            rows.append({"seed": seed, "mu": mu, "objective": [a.objective, b.objective], "ok": [a.ok, b.ok],
                         "iterations": [a.iterations, b.iterations], "seconds": [ta, tb],
                         "phase_difference": float(np.abs(np.angle(np.exp(1j * (a.values["u.phase"]
                                                                                 - b.values["u.phase"])))).max())})
            print(rows[-1], flush=True)
    return rows


def weyl_runs(Ls: tuple[int, ...], seeds: int) -> list[dict[str, Any]]:
    rows = []
    for L in Ls:
        f, lay = weyl(L)
        for oname, opts in OPTION_SETS.items():
            cnt = {"same_pyomo": 0, "same_iter_pyomo": 0, "same_own": 0, "same_iter_own": 0, "same_sx": 0}
            t0 = time.perf_counter()
            for seed in range(seeds):
                x0 = F.weyl_start_points(lay, 1, seed=seed, formulation=f)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    r = {b: solvers.solve(f, b, x0=x0, options=opts or None) for b in ("ipopt", "pyomo", OWN)}
                    sx = solvers.solve(f, "ipopt", x0=x0, options={**opts, "expand": True})
                cnt["same_pyomo"] += same(r["ipopt"], r["pyomo"])
                cnt["same_iter_pyomo"] += r["ipopt"].iterations == r["pyomo"].iterations
                cnt["same_own"] += same(r["ipopt"], r[OWN])
                cnt["same_iter_own"] += r["ipopt"].iterations == r[OWN].iterations
                cnt["same_sx"] += same(r["ipopt"], sx)
            rows.append({"L": L, "options": oname, "seeds": seeds, **cnt, "seconds": time.perf_counter() - t0})
            print(rows[-1], flush=True)
    return rows


def own_order_case_d(d: dict[str, Any]) -> dict[str, Any]:
    s = case_d_settings()
    f = t8.formulation("D", s, d["models"], d["gamma"])
    x0 = f.initial_point(np.random.default_rng(s.seed))
    out = {}
    for oname in ("default", "monotone"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = solvers.solve(t8.formulation("D", s, d["models"], d["gamma"]), OWN, x0=x0,
                              options=OPTION_SETS[oname] or None)
        out[oname] = {"objective": float(r.objective), "iterations": int(r.iterations), "status": r.status,
                      "phases": np.asarray(r.values["u.phase"]).tolist()}
    return out


def section(title: str, columns: list[str], rows: list[str], intro: str = "") -> list[str]:
    """The lines of one results section: a blank line, ``## title``, an optional paragraph ``intro``, then a
    Markdown table of ``columns`` whose rows are the formatted lines ``rows``."""
    return (["", f"## {title}", ""] + ([intro, ""] if intro else [])
            + ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)] + rows)


def machine() -> str:
    load = os.getloadavg()
    return (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, load average "
            f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the end")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default=None)
    ap.add_argument("--skip-case-d", action="store_true")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--out", default="benchmarks/results_agree.md")
    ap.add_argument("--parts", default="layout,cased,weyl,firstdiff",
                    help="comma-separated: layout, cased, weyl, firstdiff, lift (lift_rms on case D)")
    a = ap.parse_args()
    parts = set(a.parts.split(","))
    if a.skip_case_d:
        parts -= {"cased", "lift"}
    solvers.register(OWN, lambda: PyomoBackend(layout="nl"), requires=("pyomo",))
    t_all = time.perf_counter()
    lines = ["# ipopt vs pyomo from the same start (`benchmarks/bench_agree.py`)", ""]
    f1, lay1 = weyl(1)
    x1 = F.weyl_start_points(lay1, 1, seed=0, formulation=f1)
    layouts = {}
    d = models_full(a.models) if parts & {"cased", "lift"} else None
    if "layout" in parts:
        layouts["Weyl Model0 L=1 (Ns=24)"] = nlp_layout(f1, full_start(f1, x1[0]))
        if d is not None:
            s = case_d_settings()
            fd = t8.formulation("D", s, d["models"], d["gamma"])
            layouts["Table 8 case D (Ns=126)"] = nlp_layout(fd, fd.initial_point(np.random.default_rng(s.seed)))
    if "cased" in parts:
        t0 = time.perf_counter()
        cmp = t8.compare_backends(t8.Settings(), d["models"], d["gamma"])
        cmp_secs = time.perf_counter() - t0
        own = own_order_case_d(d)
    diffs = {seed: first_difference(f1, F.weyl_start_points(lay1, 1, seed=seed, formulation=f1), {})
             for seed in range(a.seeds)} if "firstdiff" in parts else {}
    weyl_rows = weyl_runs((1, 2, 3), a.seeds) if "weyl" in parts else []
    lift = lift_rms_case_d(d, a.seeds) if "lift" in parts else []
    if layouts:
        lines += section("NLP layout: pyomo backend against the ipopt backend",
                         ["problem", "n", "m", ".nl order already the formulation's", "same variable layout",
                          "same bounds", "Jacobian nnz (ipopt, pyomo)", "Hessian nnz", "same sparsity",
                          "g rows differing (max rel)", "Jacobian entries differing (max rel)",
                          "Hessian entries differing (max rel)"],
                         [f"| {name} | {r['n']} | {r['m']} | {r['nl_order_is_formulations']} | {r['same_layout']} | "
                          f"{r['same_bounds']} | {r['jac_nnz']} | {r['hess_nnz']} | {r['same_sparsity']} | "
                          f"{r['g_rows_differing']} ({r['g_rel']:.1e}) | {r.get('jac_differing')} "
                          f"({r.get('jac_rel', 0):.1e}) | {r.get('hess_differing')} ({r.get('hess_rel', 0):.1e}) |"
                          for name, r in layouts.items()])[1:]  # the first section follows the title's blank line
    if "cased" in parts:
        rows = [f"| {label} | {rr['ipopt']['objective']:.10f} ({rr['ipopt']['iterations']}) | "
                f"{rr['pyomo']['objective']:.10f} ({rr['pyomo']['iterations']}) | "
                f"{rr['objective_difference']:.2e} | {rr['max_phase_difference']:.2e} | "
                f"{rr['same_optimum']} |" for label, rr in cmp["runs"].items()]
        c = cmp["ipopt_mx_vs_sx"]
        mx = cmp["runs"]["default"]["ipopt"]
        rows.append(f"| control: ipopt SX (expand) vs ipopt MX, default | {mx['objective']:.10f} ({mx['iterations']}) "
                    f"| SX {c['objective']:.10f} ({c['iterations']}) | {c['objective_difference']:.2e} | "
                    f"{c['max_phase_difference']:.2e} | |")
        for label, o in own.items():
            ref = cmp["runs"][label]["ipopt"]
            rows.append(f"| {label}, pyomo on the .nl's own order (before) | {ref['objective']:.10f} "
                        f"({ref['iterations']}) | {o['objective']:.10f} ({o['iterations']}) | "
                        f"{abs(o['objective'] - ref['objective']):.2e} | | |")
        lines += section(f"Case D at compare_Ns = 126 (`table8.compare_backends(Settings())`, {cmp_secs:.0f} s)",
                         ["options", "ipopt objective (iterations)", "pyomo objective (iterations)",
                          "objective difference", "largest phase difference (rad)", "same optimum (1e-6)"], rows)
    if weyl_rows:
        lines += section("Weyl Model0 designs (Ns = 24, 2 groups), seeded random starts",
                         ["L", "options", "seeds", "pyomo same optimum", "pyomo same iterations",
                          "own order same optimum", "own order same iterations", "ipopt SX same optimum", "seconds"],
                         [f"| {r['L']} | {r['options']} | {r['seeds']} | {r['same_pyomo']} | {r['same_iter_pyomo']} | "
                          f"{r['same_own']} | {r['same_iter_own']} | {r['same_sx']} | {r['seconds']:.0f} |"
                          for r in weyl_rows],
                         intro="Counts over the seeds: same optimum (objective and every variable within 1e-6, phases "
                               "wrapped), same iteration count; `pyomo` is the backend now, `own order` the pyomo "
                               "backend on the .nl file's own columns and rows (before); `ipopt SX` is ipopt with "
                               "`expand=True` (the same graph as SX).")
    if diffs:
        lines += section("First differing iterate (Weyl L = 1, default options, print_level 5)",
                         ["seed", "ipopt iterations", "pyomo: first differing (iterations)",
                          "own order: first differing (iterations)"],
                         [f"| {seed} | {r['ipopt_iterations']} | {r['pyomo']['first_differing_iteration']} "
                          f"({r['pyomo']['iterations']}) | {r[OWN]['first_differing_iteration']} "
                          f"({r[OWN]['iterations']}) |" for seed, r in diffs.items()],
                         intro="The first iteration whose printed objective or primal infeasibility differs from "
                               "ipopt's.")
    if lift:
        lines += section("Optional: `CrestFactor((\"y\",), lift_rms=True)` on case D (Ns = 126, ipopt)",
                         ["seed", "barrier", "objective (plain, lifted)", "iterations", "seconds (wall, incl. compile)",
                          "largest phase difference (rad)"],
                         [f"| {r['seed']} | {r['mu']} | {r['objective'][0]:.6f}, {r['objective'][1]:.6f} | "
                          f"{r['iterations'][0]}, {r['iterations'][1]} | {r['seconds'][0]:.1f}, "
                          f"{r['seconds'][1]:.1f} | {r['phase_difference']:.2f} |" for r in lift])
    lines += ["", f"Machine: {machine()}; wall {time.perf_counter() - t_all:.0f} s.", ""]
    Path(a.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
