"""Table 2 case 4 (min max(CF(u), CF(y)) of Model0 with |du|, |y|, |dy| <= 0.5) from many screened starts (issue 21).

Two screens, both on a local process pool (:mod:`crident.executor`; the numbers do not depend on the worker count):

1. :func:`crident.solvers.strategies.screened_multistart`: ``--starts`` seeded starts (``start_points(f, starts,
   seed)``), every one screened by a short reduced-space AL run (:data:`~crident.solvers.strategies.SCREEN_DEFAULTS`)
   and scored by ``F + 10 v`` (``v`` the largest relative violation); the ``--polish`` best solved by
   ``reduced-sqp`` through the registry (verified), the ``--ipopt-polish`` best of those once more by Ipopt.
2. The reproduction's own relaxed stage as the screen: Pólya on the model without its limits from its 200 relaxed
   starts (:func:`crident.reproduce.table2.relaxed_candidates`), then ``reduced-sqp`` from the ``--polish`` best
   relaxed designs (one multistart over them).

Writes the distribution and the best crest factors against the thesis' 1.4522 and the reproduction's 1.4784, with
the wall and CPU seconds (this process and its workers) and the load.

Usage::

    python benchmarks/screen_table2.py [--starts 1000] [--seed 0] [--polish 20] [--ipopt-polish 5] [--workers 2]
                                       [--out benchmarks/results_table2_screen.md]
"""

from __future__ import annotations

import os

for _k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")  # before numpy loads: the pool then forks (crident.executor.THREAD_ENV)

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
THESIS = 1.4522
TODAY = 1.4784


def cpu() -> float:
    """CPU seconds of this process and of its finished children (the pool's workers)."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def main() -> None:
    from crident.solvers import strategies

    from crident.executor import LocalPool, using
    from crident.reproduce import table2

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--polish", type=int, default=20)
    ap.add_argument("--ipopt-polish", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=HERE / "results_table2_screen.md")
    a = ap.parse_args()

    f = table2.formulation("case4")
    ex = LocalPool(a.workers)
    load0 = load()
    t0, c0 = time.perf_counter(), cpu()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = strategies.screened_multistart(f, starts=a.starts, seed=a.seed, polish=a.polish,
                                           ipopt_polish=a.ipopt_polish, executor=ex)
    screen = {"wall": time.perf_counter() - t0, "cpu": cpu() - c0, "load": (load0, load())}
    t1, c1 = time.perf_counter(), cpu()
    s = table2.Settings()
    with using(ex):  # the relaxed Pólya starts on the pool too
        cands = table2.relaxed_candidates(f, s)
    x0s = [{"u.phase": ph} for _obj, ph in cands[: a.polish]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rr = strategies.multistart(f, "reduced-sqp", starts=1, seed=a.seed, x0=x0s, executor=ex)
    relaxed = {"wall": time.perf_counter() - t1, "cpu": cpu() - c1, "load": (load0, load()),
               "limit_free": [float(o) for o, _ in cands[: a.polish]]}
    write(a, r, rr, screen, relaxed)


def _fmt(xs: list[float]) -> str:
    return ", ".join(f"{x:.4f}" for x in xs)


def write(a: argparse.Namespace, r, rr, screen: dict, relaxed: dict) -> None:  # noqa: ANN001
    h = r.history[0]
    F, v = np.array(h["objectives"]), np.array(h["violations"])
    feas = F[v <= 1e-6]
    q = [0, 5, 25, 50, 75, 95, 100]
    pol = [st for st in r.history[1:] if st["stage"] == "polish"]
    ipo = [st for st in r.history[1:] if st["stage"] == "ipopt-polish"]
    ok_pol = sorted(st["objective"] for st in pol if st["feasible"])
    ok_ipo = sorted(st["objective"] for st in ipo if st["feasible"])
    rel = sorted(s["objective"] for s in rr.starts if s["feasible"])
    lines = [
        "# Table 2 case 4 from screened starts (`reduced-al` screen, `reduced-sqp` polish)",
        "",
        f"`python benchmarks/screen_table2.py --starts {a.starts} --seed {a.seed} --polish {a.polish} "
        f"--ipopt-polish {a.ipopt_polish} --workers {a.workers}`, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
        f", 2 cores shared, niced, one BLAS thread a process, a local pool of {a.workers} workers "
        "(`crident.executor.LocalPool`).",
        "",
        "## 1. `screened_multistart`",
        "",
        f"* {len(F)} of {a.starts} starts screened, then {len(pol)} polished by `reduced-sqp` and {len(ipo)} by "
        f"Ipopt: {screen['wall']:.1f} s wall, {screen['cpu']:.1f} s CPU (this process and the workers), load "
        f"{screen['load'][0]} at the start and {screen['load'][1]} at the end",
        f"* screened crest factor (all starts), percentiles {q}: {_fmt(list(np.percentile(F, q)))}",
        f"* screened relative violation, percentiles {q}: " + ", ".join(f"{x:.3g}" for x in np.percentile(v, q)),
        f"* screened starts within every limit (relative 1e-6): {feas.size}"
        + (f", their crest factors' percentiles {q}: {_fmt(list(np.percentile(feas, q)))}" if feas.size else ""),
        f"* `reduced-sqp` from the {len(pol)} best screened ({len(ok_pol)} feasible): {_fmt(ok_pol)}",
        f"* Ipopt from the {len(ipo)} best of those ({len(ok_ipo)} feasible): {_fmt(ok_ipo)}",
        f"* **best verified crest factor: {r.objective:.4f}** ({r.solver}, feasible {r.feasible})",
        "",
        "## 2. The relaxed Pólya designs as the screen",
        "",
        f"* the 200 relaxed starts of `reproduce table2` (limit-free Pólya), then `reduced-sqp` from the "
        f"{len(rr.starts)} best: {relaxed['wall']:.1f} s wall, {relaxed['cpu']:.1f} s CPU, load {relaxed['load'][1]}"
        " at the end",
        f"* their limit-free crest factors: {_fmt(relaxed['limit_free'])}",
        f"* `reduced-sqp` from them ({len(rel)} feasible): {_fmt(rel)}",
        f"* **best verified crest factor: {rr.objective:.4f}** (feasible {rr.feasible})",
        "",
        f"Thesis {THESIS}; `reproduce table2` {TODAY} (relaxed Pólya starts, then `polya-ipopt`).",
        "",
    ]
    a.out.write_text("\n".join(lines) + "\n")
    a.out.with_suffix(".json").write_text(json.dumps(
        {"screen": {"scores": h["scores"], "objectives": h["objectives"], "violations": h["violations"],
                    "polished": h["polished"]},
         "polish": [{k: st[k] for k in ("index", "objective", "feasible", "max_residual", "seconds")} for st in pol],
         "ipopt_polish": [{k: st[k] for k in ("objective", "feasible", "max_residual", "seconds", "from_objective")}
                          for st in ipo],
         "relaxed_reduced_sqp": [{k: s[k] for k in ("objective", "feasible")} for s in rr.starts],
         "times": {"screen": screen, "relaxed": relaxed}}, default=float))
    print(a.out.read_text())


if __name__ == "__main__":
    main()
