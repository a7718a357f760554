"""Benchmark of every registered solver backend on the Table 2 cases and on scaling problems.

Usage::

    python benchmarks/bench_solvers.py [--quick] [--out benchmarks/results_solvers.md] [--cap SECONDS]
        [--repeats 3] [--cases case1,case3] [--solvers polya,ipopt] [--no-scaling]

Parts:

* **Table 2** (Model0, ``Ns = 210``; :func:`crident.reproduce.table2.formulation`, lifted models):
  every registered backend (``ipopt``, ``pyomo``, ``polya``, ``polya-ipopt``, ``clarabel``, ``slsqp``)
  on cases 1-4 from ``K`` seeded starts (``solve(..., starts=K, seed=0)``: the same starts for every
  backend); a combination a backend does not accept is reported "not accepted: <reason>".  SLSQP also
  runs on the *unlifted* model (the same optimisation problem without the lifted signal variables;
  its dense QP subproblem is far cheaper there), labelled ``slsqp (unlifted)``.
* **Scaling**: unconstrained min CF(u) on standard zippered layouts, ``Ns`` in (128, 512, 2048, 8192)
  x ``m`` in (1, 2, 6), ``ns = Ns / (4 m)`` primary lines per channel and ``hf = 0.1`` secondary
  lines up to ``~Ns/2``; ``polya`` at every size, ``ipopt`` and ``pyomo`` on the lifted model,
  ``slsqp`` on the unlifted one, each only where it finishes: a per-start cap (``--cap``), a memory
  limit per run, a-priori size limits, and a size is skipped once a smaller one of the same ``m``
  exceeded the cap.  Every run is a subprocess (fresh caches, its own peak RSS from ``ru_maxrss``).

Per case and solver: seconds per start (mean over the ``K`` starts of the solve time alone,
``Result.starts[i]["seconds"]``: the same meaning for every backend), the compilation time in its own
column (``Result.compile_seconds``: CasADi graph and ``nlpsol``, Pyomo build and ``.nl`` round trip,
Pólya's stacked layout, the lp models of ``polya-ipopt``), wall time per start (the whole ``solve``
call -- compilation, all starts, verification -- over ``K``), best objective, feasibility (of the
best start, and how many starts are feasible), mean iterations, statuses and peak memory.  Every run
is repeated (``--repeats``, at least 3, each in a fresh subprocess) and each timing cell is the median
of the repeats with the spread ``[min-max]``; the targets are checked on the medians and the results
written as Markdown.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

SOLVERS = ("ipopt", "pyomo", "polya", "polya-ipopt", "clarabel", "slsqp")
CASES = ("case1", "case2", "case3", "case4")
SCALING_NS = (128, 512, 2048, 8192)
SCALING_M = (1, 2, 6)
MEMORY_LIMIT = 6 * 2**30  # address-space limit of every run (bytes)
GiB = 2**30


# ------------------------------------------------------------------------------------------- worker
def scaling_layout(Ns: int, m: int) -> Any:
    """Standard zippered layout: ``ns = Ns/(4m)`` primary lines per channel (``m ns ~ Ns/4``) and
    secondary lines (``hf = 0.1``) up to harmonic ``~Ns/2``."""
    from crident.signals.layouts import zippered

    ns = max(Ns // (4 * m), 1)
    na = max((Ns // 2 - 1) // m - ns, 0)
    return zippered(m, Ns, 1.0, ns, na=na, hf=0.1)


def _formulation(job: dict[str, Any]) -> Any:
    from crident import formulations as F

    if job["kind"] == "table2":
        from crident.reproduce.table2 import formulation

        f = formulation(job["case"])
        if not job.get("lift", True):
            f = F.Formulation(f.signal, f.outputs, f.objective, f.limits, f.extra, name=f.name, lift=False)
        return f
    L = scaling_layout(job["Ns"], job["m"])
    return F.Formulation(F.Multisine(L), objective=F.CrestFactor(("u",)), name="min CF(u)", lift=job["lift"])


def _cap_options(solver: str, cap: float | None) -> dict[str, Any]:
    if cap is None:
        return {}
    if solver in ("ipopt", "pyomo", "polya-ipopt"):
        return {"ipopt.max_wall_time": float(cap)}
    if solver == "slsqp":
        return {"max_seconds": float(cap)}
    return {}


def _model_size(f: Any) -> dict[str, int]:
    import numpy as np
    from crident.formulations import NumpyOps

    x0 = f.initial_point(np.random.default_rng(0))
    ctx = f.build(NumpyOps(), values=dict(x0))
    return {"n_variables": int(sum(v.size for v in ctx.variables.values())),
            "n_constraints": int(sum(c.size for c in ctx.constraints))}


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One (problem, solver) run in this process."""
    import numpy as np
    from crident.solvers import backend, solve

    t0 = time.perf_counter()
    f = _formulation(job)
    out: dict[str, Any] = {"job": job}
    be = backend(job["solver"])
    ok, why = be.accepts(f)
    if not ok:
        return {**out, "accepted": False, "reason": why}
    out.update(_model_size(f))
    out["formulation_seconds"] = time.perf_counter() - t0
    from crident.solvers import cache

    r = solve(f, job["solver"], starts=job["K"], seed=job.get("seed", 0),
              options=_cap_options(job["solver"], job.get("cap")))
    build = nl = 0.0
    for v in cache.entries(f).values():  # pyomo: the build and .nl round trip of the cached model
        if hasattr(v, "write_seconds") and hasattr(v, "model"):
            build += float(v.build_seconds)
            nl += float(v.write_seconds)
    st = r.starts
    out.update({
        "accepted": True,
        "status": r.status,
        "statuses": [s["status"] for s in st],
        "objective": float(r.objective),
        "feasible": bool(r.feasible),
        "max_residual": float(r.max_residual),
        "n_feasible": int(sum(bool(s["feasible"]) for s in st)),
        "K": len(st),
        "sec_per_start": float(np.mean([s["seconds"] for s in st])),
        "sec_min": float(np.min([s["seconds"] for s in st])),
        "wall_per_start": float(r.seconds) / len(st),
        "wall_total": float(r.seconds),
        "compile_seconds": float(r.compile_seconds),
        "iterations": float(np.mean([s["iterations"] for s in st])),
        "build_seconds": build,
        "nl_seconds": nl,
        "message": r.message,
        "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    })
    return out


def _limit_memory() -> None:  # in the child, before exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_subprocess(job: dict[str, Any], timeout: float) -> dict[str, Any]:
    """Run :func:`run_job` in a fresh interpreter with a timeout and a memory limit."""
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(job)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, preexec_fn=_limit_memory,
                           env=env)
    except subprocess.TimeoutExpired:
        return {"job": job, "skipped": f"too slow: killed after {timeout:.0f} s"}
    for line in reversed(p.stdout.splitlines()):
        if line.startswith("RESULT "):
            res = json.loads(line[7:])
            res["process_seconds"] = time.perf_counter() - t0
            return res
    err = (p.stderr or "").strip().splitlines()
    tail = err[-1] if err else f"exit code {p.returncode}"
    if "MemoryError" in (p.stderr or "") or "bad_alloc" in (p.stderr or "") or p.returncode in (-9, 137):
        return {"job": job, "skipped": f"memory: over the {MEMORY_LIMIT / GiB:.0f} GiB limit ({tail[:120]})"}
    return {"job": job, "skipped": f"error: {tail[:200]}"}


TIMINGS = ("sec_per_start", "sec_min", "wall_per_start", "wall_total", "compile_seconds", "build_seconds",
           "nl_seconds", "peak_rss")


def run_repeated(job: dict[str, Any], timeout: float, repeats: int) -> dict[str, Any]:
    """:func:`run_subprocess` ``repeats`` times; the first run's row with every timing of
    :data:`TIMINGS` replaced by the median of the runs and ``spread[field] = (min, max)``.  A run that
    was skipped (timeout, memory, error) or not accepted stops the repetition and is returned as is."""
    runs = []
    for _ in range(repeats):
        r = run_subprocess(job, timeout)
        if "skipped" in r or not r.get("accepted"):
            return r if not runs else {**runs[0], "repeats": len(runs)}
        runs.append(r)
    out = dict(runs[0])
    out["repeats"] = len(runs)
    out["spread"] = {}
    for k in TIMINGS:
        vals = [float(x[k]) for x in runs if k in x]
        if vals:
            out[k] = statistics.median(vals)
            out["spread"][k] = (min(vals), max(vals))
    out["objectives"] = [x["objective"] for x in runs]
    return out


def _cell(r: dict[str, Any], key: str, spec: str = ".3f") -> str:
    """``median [min-max]`` of a repeated timing."""
    lo, hi = r.get("spread", {}).get(key, (r[key], r[key]))
    return f"{format(r[key], spec)} [{format(lo, spec)}-{format(hi, spec)}]"


# ---------------------------------------------------------------------------------------- planning
def table2_jobs(K: int, cap: float, quick: bool, cases: tuple[str, ...] = CASES,
                solvers: tuple[str, ...] = SOLVERS) -> list[dict[str, Any]]:
    from crident.solvers import available

    jobs = []
    for case in cases:
        for s in solvers:
            if s not in available():
                continue
            k = 1 if s == "slsqp" else K  # one capped start on the lifted model: ~20-35 s per iteration
            jobs.append({"kind": "table2", "case": case, "solver": s, "label": s, "lift": True, "K": k,
                         "cap": min(cap, 45.0) if s == "slsqp" else cap})
        if "slsqp" in available() and "slsqp" in solvers:
            jobs.append({"kind": "table2", "case": case, "solver": "slsqp", "label": "slsqp (unlifted)",
                         "lift": False, "K": K, "cap": cap})
    return jobs


def scaling_estimate(solver: str, Ns: int, m: int) -> str | None:
    """A reason to skip a size before trying it, from the model's dimensions."""
    L = scaling_layout(Ns, m)
    n = L.n_lines + 1
    rows = 2 * Ns * m  # crest-factor rows
    if solver == "slsqp":  # dense Jacobian (rows x n) plus SLSQP's (rows + n) x n least-squares workspace
        need = 8.0 * (2 * rows + n) * n
        if need > 1.5 * GiB:
            return f"memory: dense SLSQP matrices ~{need / GiB:.1f} GiB ({rows} constraints x {n} variables)"
    if solver == "pyomo":
        terms = Ns * L.n_lines  # sinusoid terms of the lifted definitions u(k) = sum_i a_i cos(...)
        if terms > 500_000:
            return (f"too slow / memory: Pyomo expression tree and .nl round trip of ~{terms / 1e6:.1f} M "
                    "sinusoid terms (the .nl round trip alone took ~50 s and 1.8 GiB at 0.13 M terms)")
    return None


# ----------------------------------------------------------------------------------------- report
def machine() -> dict[str, str]:
    import casadi
    import numpy
    import pyomo.version
    import scipy

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "?"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 2**20:.1f} GiB"
    except OSError:
        pass
    return {"cpu": cpu, "cores": str(os.cpu_count()), "memory": mem, "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__, "casadi": casadi.__version__,
            "pyomo": pyomo.version.version, "platform": platform.platform()}


def _fmt(x: float | None, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def _statuses(r: dict[str, Any]) -> str:
    from collections import Counter

    c = Counter(r["statuses"])
    return ", ".join(f"{k} x{v}" if v > 1 else k for k, v in c.items())


def table2_markdown(rows: list[dict[str, Any]]) -> str:
    head = ("| case | solver | K | solve s/start | compile s | wall/start | best objective "
            "| feasible (best; starts) | iterations (mean) | statuses | pyomo build + .nl (s) | peak RSS (MiB) "
            "| model (vars x cons) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    body = []
    for r in rows:
        j = r["job"]
        lab = j["label"]
        if "skipped" in r:
            body.append(f"| {j['case']} | {lab} | {j['K']} | skipped ({r['skipped']}) ||||||||||\n")
        elif not r["accepted"]:
            body.append(f"| {j['case']} | {lab} | - | not accepted: {r['reason']} ||||||||||\n")
        else:
            pb = (f"{r['build_seconds']:.2f} + {r['nl_seconds']:.2f}" if j["solver"] == "pyomo" else "-")
            body.append(
                f"| {j['case']} | {lab} | {r['K']} | {_cell(r, 'sec_per_start')} | {_cell(r, 'compile_seconds')} "
                f"| {_cell(r, 'wall_per_start')} "
                f"| {r['objective']:.4f} | {'yes' if r['feasible'] else 'NO'}; {r['n_feasible']}/{r['K']} "
                f"| {r['iterations']:.0f} | {_statuses(r)} | {pb} | {r['peak_rss'] / 2**20:.0f} "
                f"| {r['n_variables']} x {r['n_constraints']} |\n")
    return head + "".join(body)


def scaling_markdown(rows: list[dict[str, Any]]) -> str:
    head = ("| Ns | m | lines | solver (model) | K | solve s/start | compile s | wall/start | best CF | feasible "
            "| iterations (mean) | statuses | peak RSS (MiB) | model (vars x cons) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    body = []
    for r in rows:
        j = r["job"]
        lab = f"{j['solver']} ({'lifted' if j['lift'] else 'unlifted'})"
        pre = f"| {j['Ns']} | {j['m']} | {j.get('n_lines', '-')} | {lab} "
        if "skipped" in r:
            body.append(pre + f"| {j['K']} | skipped ({r['skipped']}) |||||||||\n")
        elif not r["accepted"]:
            body.append(pre + f"| - | not accepted: {r['reason']} |||||||||\n")
        else:
            extra = (f" (build {r['build_seconds']:.1f} + .nl {r['nl_seconds']:.1f})"
                     if j["solver"] == "pyomo" else "")
            body.append(pre + f"| {r['K']} | {_cell(r, 'sec_per_start')} | {_cell(r, 'compile_seconds')}{extra} "
                        f"| {_cell(r, 'wall_per_start')} "
                        f"| {r['objective']:.4f} | {'yes' if r['feasible'] else 'NO'} "
                        f"| {r['iterations']:.0f} "
                        f"| {_statuses(r)} | {r['peak_rss'] / 2**20:.0f} "
                        f"| {r['n_variables']} x {r['n_constraints']} |\n")
    return head + "".join(body)


def _find(rows: list[dict[str, Any]], **kw: Any) -> dict[str, Any] | None:
    for r in rows:
        if all(r["job"].get(k) == v for k, v in kw.items()) and r.get("accepted") and "skipped" not in r:
            return r
    return None


def _verdict(ok: bool, how: str) -> str:
    return f"**met** ({how})" if ok else f"**missed** ({how})"


def targets(t2: list[dict[str, Any]], sc: list[dict[str, Any]]) -> list[tuple[str, str, str]]:
    """(target, measured, verdict) rows."""
    out: list[tuple[str, str, str]] = []
    # 1. polya, Model0 standard zippered (Table 2 case 1), <= 50 ms per start
    r = _find(t2, case="case1", solver="polya")
    if r:
        v = r["sec_per_start"]
        out.append(("polya, min CF(u), Model0 standard zippered (Ns=210): <= 0.050 s/start",
                    f"{v:.4f} s/start (wall incl. verification {r['wall_per_start']:.4f} s)",
                    _verdict(v <= 0.05, f"{v / 0.05:.2f}x the target" if v > 0.05 else
                             f"{0.05 / v:.1f}x margin")))
    # 2. polya Ns=8192, m=6 <= 10 s per start
    r = _find(sc, Ns=8192, m=6, solver="polya")
    if r:
        v = r["sec_per_start"]
        out.append(("polya, min CF(u), Ns=8192, m=6: <= 10 s/start", f"{v:.2f} s/start",
                    _verdict(v <= 10.0, f"{v / 10:.2f}x the target" if v > 10 else f"{10 / v:.1f}x margin")))
    else:
        out.append(("polya, min CF(u), Ns=8192, m=6: <= 10 s/start", "not measured",
                    "**missed** (no result)"))
    # 3. ipopt case 3 <= 3 s per start
    ri = _find(t2, case="case3", solver="ipopt")
    if ri:
        v = ri["sec_per_start"]
        out.append(("ipopt, Table 2 case 3: <= 3 s/start",
                    f"{v:.2f} s/start (wall incl. build and verification {ri['wall_per_start']:.2f} s/start)",
                    _verdict(v <= 3.0, f"{v / 3:.2f}x the target" if v > 3 else f"{3 / v:.1f}x margin")))
    # 4. ipopt >= 10x faster than SLSQP at equal or lower CF (case 3)
    sl = [r for r in t2 if r["job"]["case"] == "case3" and r["job"]["solver"] == "slsqp" and r.get("accepted")
          and "skipped" not in r]
    if ri and sl:
        parts, oks = [], []
        for s in sl:
            ratio = s["sec_per_start"] / ri["sec_per_start"]
            if s["feasible"]:
                cf_ok = ri["feasible"] and ri["objective"] <= s["objective"] * (1 + 1e-6)
                cf = f"CF {ri['objective']:.4f} vs {s['objective']:.4f}"
            else:
                cf_ok = ri["feasible"]
                cf = (f"SLSQP found no feasible design ({s['n_feasible']}/{s['K']} starts), "
                      f"ipopt CF {ri['objective']:.4f}")
            oks.append(ratio >= 10 and cf_ok)
            parts.append(f"{s['job']['label']}: {s['sec_per_start']:.1f} s/start, ratio {ratio:.1f}x; {cf}")
        # the baseline is SLSQP's best variant: the fastest one that is feasible, else the fastest
        feas = [s for s in sl if s["feasible"]]
        best = min(feas or sl, key=lambda s: s["sec_per_start"])
        k = sl.index(best)
        q = best["sec_per_start"] / ri["sec_per_start"]
        if feas:
            verdict = _verdict(oks[k], f"{q:.1f}x faster against the 10x goal")
        elif ri["feasible"]:
            n = sum(s["K"] for s in sl)
            verdict = (f"**met, qualified** (SLSQP reached no feasible design in {n} starts, so it never "
                       f"attains ipopt's CF; but per start SLSQP gives up after only {q:.1f}x ipopt's time)")
        else:
            verdict = "**missed** (neither found a feasible design)"
        out.append(("ipopt >= 10x faster than the SLSQP baseline on case 3 at an equal or lower CF",
                    "; ".join(parts) + f" (baseline: {best['job']['label']})", verdict))
    # 5. pyomo within 3x ipopt wall time (build + .nl included)
    ratios = []
    for case in CASES:
        a, b = _find(t2, case=case, solver="pyomo"), _find(t2, case=case, solver="ipopt")
        if a and b:
            ratios.append((case, a["wall_total"] / b["wall_total"], a, b))
    if ratios:
        worst = max(x[1] for x in ratios)
        meas = "; ".join(f"{c}: {a['wall_total']:.1f} s vs {b['wall_total']:.1f} s = {q:.2f}x "
                         f"(build {a['build_seconds']:.2f} + .nl {a['nl_seconds']:.2f} s)"
                         for c, q, a, b in ratios)
        out.append(("pyomo wall time (build + .nl round trip included) within 3x ipopt's, Table 2 cases",
                    meas, _verdict(worst <= 3.0, f"worst {worst:.2f}x")))
    # 6. peak memory < 2 GiB at Ns=8192, m=6 (polya)
    r = _find(sc, Ns=8192, m=6, solver="polya")
    if r:
        gib = r["peak_rss"] / GiB
        out.append(("peak memory < 2 GiB at Ns=8192, m=6 (polya, whole process)", f"{gib:.2f} GiB",
                    _verdict(gib < 2.0, f"{2 / gib:.1f}x margin" if gib < 2 else
                             f"{gib / 2:.2f}x the limit")))
    return out


# ------------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="K=1 start, a shorter cap, no Ns=8192 except polya")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_solvers.md")))
    ap.add_argument("--cap", type=float, default=None,
                    help="per-start time cap in s of the Table 2 runs (default 120, quick 30); the lifted "
                         "SLSQP runs and the scaling runs use min(cap, 45)")
    ap.add_argument("--json", default=None, help="also write the raw rows as JSON")
    ap.add_argument("--repeats", type=int, default=3, help="runs per cell (>= 3): median and [min-max]")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated Table 2 cases to run")
    ap.add_argument("--solvers", default=",".join(SOLVERS), help="comma-separated backends to run")
    ap.add_argument("--no-scaling", action="store_true", help="skip the scaling part")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        print("RESULT " + json.dumps(run_job(json.loads(args.worker))), flush=True)
        return
    quick = args.quick
    if args.repeats < 3:
        ap.error("--repeats must be >= 3 (each cell is a median with its spread)")
    cases = tuple(c for c in args.cases.split(",") if c)
    solvers = tuple(c for c in args.solvers.split(",") if c)
    bad = sorted(set(cases) - set(CASES)) + sorted(set(solvers) - set(SOLVERS))
    if bad:
        ap.error(f"unknown case(s) or solver(s) {bad}; cases {CASES}, solvers {SOLVERS}")
    R = args.repeats
    K = 1 if quick else 3
    cap = args.cap if args.cap is not None else (30.0 if quick else 120.0)
    scap = min(cap, 45.0)
    t_start = time.time()
    load0 = os.getloadavg()
    info = machine()
    print(f"machine: {info}; load {load0}", flush=True)

    t2: list[dict[str, Any]] = []
    for job in table2_jobs(K, cap, quick, cases, solvers):
        r = run_repeated(job, timeout=job["K"] * (cap + 30) + 120, repeats=R)
        t2.append(r)
        msg = r.get("skipped") or (f"not accepted: {r['reason']}" if not r["accepted"] else
                                   f"{r['sec_per_start']:.3f} s/start, obj {r['objective']:.4f}, "
                                   f"feasible {r['feasible']}, {_statuses(r)}")
        print(f"table2 {job['case']} {job['label']}: {msg}", flush=True)

    sc: list[dict[str, Any]] = []
    too_slow: dict[tuple[str, int], int] = {}
    for m in () if args.no_scaling else SCALING_M:
        for Ns in SCALING_NS:
            n_lines = scaling_layout(Ns, m).n_lines
            for solver, lift in (("polya", False), ("ipopt", True), ("pyomo", True), ("slsqp", False)):
                if solver not in solvers:
                    continue
                k = K if solver == "polya" else 1
                job = {"kind": "scaling", "Ns": Ns, "m": m, "solver": solver, "lift": lift, "K": k,
                       "cap": scap, "n_lines": n_lines}
                reason = None
                if solver != "polya":
                    if (solver, m) in too_slow:
                        reason = (f"too slow: Ns={too_slow[(solver, m)]} already hit the {scap:.0f} s cap, "
                                  "the iteration limit or the timeout")
                    elif quick and Ns >= 8192:
                        reason = "not run with --quick"
                    else:
                        reason = scaling_estimate(solver, Ns, m)
                if reason:
                    r = {"job": job, "skipped": reason}
                else:
                    r = run_repeated(job, timeout=k * (cap + 60) + 180, repeats=R)
                if solver != "polya" and (("skipped" in r and not r["skipped"].startswith("not run")) or
                                          (r.get("accepted") and r["status"] == "max_iter")):
                    too_slow.setdefault((solver, m), Ns)
                sc.append(r)
                msg = r.get("skipped") or (f"{r['sec_per_start']:.3f} s/start, CF {r['objective']:.4f}, "
                                           f"{_statuses(r)}, {r['peak_rss'] / 2**20:.0f} MiB")
                print(f"scaling Ns={Ns} m={m} {solver}: {msg}", flush=True)

    load1 = os.getloadavg()
    tg = targets(t2, sc)
    noisy = max(load0[1], load1[1]) > (os.cpu_count() or 1)
    md = [
        "# Solver backends benchmark",
        "",
        f"{'Quick' if quick else 'Full'} run of "
        f"`python benchmarks/bench_solvers.py{' --quick' if quick else ''}`, "
        f"{time.strftime('%Y-%m-%d %H:%M', time.localtime(t_start))}, "
        f"{(time.time() - t_start) / 60:.1f} min.",
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores, {info['memory']} RAM, {info['platform']}; "
        f"Python {info['python']}, NumPy {info['numpy']}, SciPy {info['scipy']}, CasADi {info['casadi']}, "
        f"Pyomo {info['pyomo']}.",
        "",
        f"Load average (1, 5, 15 min) at start {tuple(round(x, 2) for x in load0)}, at end "
        f"{tuple(round(x, 2) for x in load1)}."
        + (" **Other processes loaded the machine during the run (load above the core count): timings are "
           "noisy and probably pessimistic.**" if noisy else ""),
        "",
        f"Settings: K = {K} seeded starts per case (`solve(..., starts=K, seed=0)`, the same starts for "
        f"every backend; 1 start for SLSQP on the lifted Table 2 models and for the non-Pólya "
        f"scaling runs), per-start cap {cap:.0f} s on Table 2 and {scap:.0f} s for the lifted SLSQP "
        f"and scaling runs (`ipopt.max_wall_time`, SLSQP `max_seconds`, checked after each iteration), "
        f"{MEMORY_LIMIT / GiB:.0f} GiB address-space limit per run; every run in a fresh subprocess, "
        f"repeated {R} times: timings are the median [min-max] of the repeats.",
        "",
        "## Targets",
        "",
        "| target | measured | verdict |",
        "|---|---|---|",
        *[f"| {a} | {b} | {c} |" for a, b, c in tg],
        "",
        "## Table 2 cases (Model0, Ns = 210)",
        "",
        "solve s/start: mean solve time of one start, compilation excluded (`Result.starts[i][\"seconds\"]`, "
        "the same meaning for every backend). compile s: `Result.compile_seconds` (CasADi graph and "
        "nlpsol, Pyomo build and .nl round trip, stacked layout, lp models). wall/start: the whole `solve` "
        "call (compilation, all starts, verification) over K. Each timing: median [min-max] of the "
        "repeats. Best objective: verified (recomputed with numpy) objective of the best start. Case 1 "
        "minimises the *sum* of the two input crest factors; cases 2-4 the maximum.",
        "",
        table2_markdown(t2),
        "## Scaling: unconstrained min CF(u), standard zippered layouts",
        "",
        "`ns = Ns/(4m)` primary lines per channel, secondary lines (amplitude ratio 0.1) up to harmonic "
        "~Ns/2, objective max_j CF(u_j). Peak RSS: `ru_maxrss` of the run's process (imports included).",
        "",
        scaling_markdown(sc),
    ]
    text = "\n".join(md) + "\n"
    print(text)
    Path(args.out).write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": info, "table2": t2, "scaling": sc}, indent=1))


if __name__ == "__main__":
    main()
