"""The design-problem benchmark: the thesis' design problems over the registered solvers, on any executor.

:data:`PROBLEMS` names the problems, each built by the library's (or its reproduction's public) constructor:

* ``table1-zippered``, ``table1-shifted``: Table 1's min CF(u) multisines from the Shell guidelines
  (:func:`crident.reproduce.table1.design`);
* ``table2-case1`` .. ``table2-case4``: Table 2's Model0 cases, ``Ns = 210``
  (:func:`crident.reproduce.table2.formulation`);
* ``table3-quick``, ``table3``: Table 3's closed-loop min max CF(u, y) (:func:`crident.reproduce.table3.formulation`);
* ``table13-weyl``: Table 13's Weyl design (5.21) at the reproduction's quick size (``Ns = 36``, 3 groups,
  ``L = 1``) with Table 8's limits and box; the predictor is the *linear* Jacobsen-Skogestad model (the
  reproduction's NARX comes from an identification run, which is not a design problem);
* ``column-210`` .. ``column-8192``: the Jacobsen-Skogestad column's min max CF(u, y) of Table 11
  (``benchmarks/bench_large.py``: modified zippered, ``T = 8`` min, ``gamma = 70``, amplitude 0.00118,
  ``|du| <= 0.8``, ``|y| <= 0.007``, ``|dy| <= 0.0065``) at ``Ns`` in :data:`COLUMN_SIZES`, ``ns = na``
  lines per channel in proportion to the thesis' ``Ns = 916, ns = 78``.

A task is ``(problem, solver, seed)``: one :func:`crident.solvers.solve` start from the seeded initial point.
:func:`run` maps :func:`run_task` over the tasks on an :class:`~crident.executor.Executor` and returns the
rows in task order.  A row's **deterministic columns** (:data:`DETERMINISTIC`: problem, solver, seed, sizes,
accepted, status, ok, objective, max residual, iterations, message) are the same to the last bit for every
executor and worker count (every worker runs one BLAS thread); the **timing columns** (:data:`TIMINGS`: CPU
and wall seconds of the task) are kept apart and are the only ones that differ.  A combination a solver does
not accept is a row with ``accepted = False``, status ``"not accepted"`` and the solver's reason; a failed
solve is a row with ``ok = False`` and the solver's status, never a normal result.

:func:`write` puts ``bench.csv``, ``bench.json``, ``bench.md`` and ``bench.png`` into a run folder.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crident.errors import InputError, require_int
from crident.executor import Executor

COLUMN_SIZES = (210, 316, 916, 2048, 8192)
"""The column cases' periods ``Ns`` (samples)."""

QUICK = (("table2-case1", "polya"), ("table2-case1", "reduced-al"), ("table2-case2", "polya"),
         ("table1-zippered", "polya"))
"""The ``--quick`` subset: (problem, solver) pairs that run in about a second each."""

DETERMINISTIC = ("problem", "solver", "seed", "Ns", "n_variables", "accepted", "status", "ok", "objective",
                 "max_residual", "iterations", "message")
"""The columns that are equal, bit for bit, on every executor and worker count."""

TIMINGS = ("cpu_seconds", "wall_seconds")
"""The timing columns (CPU and wall seconds of the task in its worker): the only ones that may differ."""

COLUMNS = DETERMINISTIC + TIMINGS


# ------------------------------------------------------------------------------------------------ problems
def _table1(kind: str) -> Any:
    from crident import formulations as F
    from crident.reproduce import table1
    from crident.signals import layouts

    d = table1.design(kind)
    m = table1.PRIOR["m"]
    if kind == "shifted":
        L = layouts.shifted(m, d.Ns, table1.T, d.ns, D=d.D, na=0, hf=0.0)
    else:
        L = layouts.zippered(m, d.Ns, table1.T, d.ns, na=0, hf=0.0)
    return F.Formulation(F.Multisine(L), objective=F.CrestFactor(("u",), aggregate="sum" if kind == "zippered"
                                                                  else "max"), name=f"min CF(u), {kind}")


def _table2(case: str) -> Any:
    from crident.reproduce import table2

    return table2.formulation(case)


def _table3(quick: bool) -> Any:
    from crident.reproduce import table3

    return table3.formulation(quick)


def _weyl() -> Any:
    from crident.formulations import weyl_design, weyl_layout
    from crident.plants import jacobsen_skogestad
    from crident.reproduce import table8, table13

    s = table13.Settings.quick()
    lay = weyl_layout(2, s.weyl_Ns, table13.T, s.weyl_ns, amplitude=0.005)
    return weyl_design(lay, jacobsen_skogestad(), L=s.weyl_L, eps=s.weyl_eps, box=s.box, max_abs_y=s.box,
                       max_du=table8.LIMITS["max_du"], max_dy=table8.LIMITS["max_dy"], mean=s.weyl_mean)


def column_lines(Ns: int) -> int:
    """Primary (= secondary) lines per channel of the column case of period ``Ns``: ``round(78 Ns / 916)``."""
    return max(int(round(78 * Ns / 916)), 1)


def _column(Ns: int) -> Any:
    from crident.formulations.named import min_max_cf
    from crident.plants import jacobsen_skogestad
    from crident.signals.layouts import modified_zippered

    ns = column_lines(Ns)
    L = modified_zippered(2, Ns, 8.0, ns, na=ns, gamma=70.0, amplitude=0.00118)
    return min_max_cf(L, jacobsen_skogestad(), max_du=0.8, max_abs_y=0.007, max_dy=0.0065)


@dataclass(frozen=True)
class Problem:
    """One benchmark problem.

    Attributes
    ----------
    name : str
        Its name (``--problems``).
    Ns : int
        Its period (samples).
    build : callable
        ``build() -> Formulation`` (module-level, so that a worker process builds it itself).
    title : str
        What it is, for the table.
    """

    name: str
    Ns: int
    build: Callable[[], Any]
    title: str


def _problems() -> dict[str, Problem]:
    from functools import partial

    out = [Problem("table1-zippered", 0, partial(_table1, "zippered"), "Table 1 min CF(u), zippered"),
           Problem("table1-shifted", 0, partial(_table1, "shifted"), "Table 1 min CF(u), shifted")]
    titles = {"case1": "min CF(u), standard zippered", "case2": "min CF(u), modified zippered",
              "case3": "min CF(y), limits", "case4": "min max CF(u, y), limits"}
    out += [Problem(f"table2-{c}", 210, partial(_table2, c), f"Table 2 {t}") for c, t in titles.items()]
    out += [Problem("table3-quick", 0, partial(_table3, True), "Table 3 closed loop, quick size"),
            Problem("table3", 0, partial(_table3, False), "Table 3 closed loop"),
            Problem("table13-weyl", 36, _weyl, "Table 13 Weyl design, quick size, linear column model")]
    out += [Problem(f"column-{n}", n, partial(_column, n), f"column min max CF(u, y), Ns = {n}")
            for n in COLUMN_SIZES]
    return {p.name: p for p in out}


PROBLEMS: dict[str, Problem] = _problems()
"""Every benchmark problem by name."""


def registered_solvers() -> list[str]:
    """The registered solver backends that are available here (:func:`crident.solvers.available`)."""
    from crident.solvers import available

    return list(available())


def _names(what: str, given: Sequence[str] | None, known: Sequence[str]) -> list[str]:
    if given is None:
        return list(known)
    given = [g.strip() for g in given if g.strip()]
    if not given:
        raise InputError(f"{what}: give at least one name; known: {', '.join(known)}")
    bad = [g for g in given if g not in known]
    if bad:
        raise InputError(f"{what}: unknown {', '.join(map(repr, bad))}; known: {', '.join(known)}")
    return list(dict.fromkeys(given))


def tasks(problems: Sequence[str] | None = None, solvers: Sequence[str] | None = None, *, quick: bool = False,
          seeds: int = 1) -> list[tuple[str, str, int]]:
    """The tasks ``(problem, solver, seed)`` of a benchmark, in table order.

    Parameters
    ----------
    problems, solvers : sequence of str, optional
        Filters (names of :data:`PROBLEMS` and of :func:`registered_solvers`); default all.
    quick : bool, optional
        Only the pairs of :data:`QUICK` (then filtered).
    seeds : int, optional
        Starts per (problem, solver): seeds ``0 .. seeds - 1``, one task each.

    Raises
    ------
    InputError
        An unknown name, or ``seeds`` not an integer >= 1, or no task left.
    """
    probs = _names("problems", problems, list(PROBLEMS))
    solvs = _names("solvers", solvers, registered_solvers())
    n = require_int("seeds", seeds, 1, 10_000)
    pairs = [(p, s) for p, s in QUICK] if quick else [(p, s) for p in PROBLEMS for s in registered_solvers()]
    pairs = [(p, s) for p, s in pairs if p in probs and s in solvs]
    if not pairs:
        raise InputError("problems/solvers: no (problem, solver) pair is left"
                         + (" in the quick subset" if quick else ""))
    return [(p, s, k) for p, s in pairs for k in range(n)]


# ----------------------------------------------------------------------------------------------------- runs
def _n_variables(f: Any) -> int:
    import numpy as np

    x0 = f.initial_point(np.random.default_rng(0))
    return int(sum(np.size(v) for v in x0.values()))


def one_line(text: Any) -> str:
    """``text`` as one CSV-safe line: whitespace runs as one space, commas as ``;``, double quotes as ``'``."""
    return " ".join(str(text).split()).replace(",", ";").replace('"', "'")


def run_task(task: tuple[str, str, int]) -> dict[str, Any]:
    """One benchmark task in this process: the problem built, the solver's acceptance, one seeded start.

    Parameters
    ----------
    task : (str, str, int)
        ``(problem, solver, seed)``.

    Returns
    -------
    dict
        The row (:data:`COLUMNS`).
    """
    from crident import solvers

    name, solver, seed = task
    t0, c0 = time.perf_counter(), time.process_time()
    p = PROBLEMS[name]
    f = p.build()
    Ns = int(f.signal.layout.Ns) if p.Ns == 0 and hasattr(getattr(f, "signal", None), "layout") else p.Ns
    row: dict[str, Any] = {"problem": name, "solver": solver, "seed": int(seed), "Ns": Ns,
                           "n_variables": _n_variables(f)}
    ok, why = solvers.backend(solver).accepts(f)
    if not ok:
        row.update(accepted=False, status="not accepted", ok=False, objective=math.nan, max_residual=math.nan,
                   iterations=0, message=one_line(why))
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.SolveWarning)
            r = solvers.solve(f, solver, starts=1, seed=int(seed))
        row.update(accepted=True, status=str(r.status), ok=bool(r.ok), objective=float(r.objective),
                   max_residual=float(r.max_residual), iterations=int(r.iterations),
                   message=one_line(r.message))
    row["cpu_seconds"] = time.process_time() - c0
    row["wall_seconds"] = time.perf_counter() - t0
    return row


def run(executor: Executor, task_list: Sequence[tuple[str, str, int]], *, progress: bool = False
        ) -> list[dict[str, Any]]:
    """Every task on ``executor``; the rows in task order (the same deterministic columns on any executor)."""
    return executor.map(run_task, list(task_list), progress=progress, desc="bench")


def deterministic(rows: Sequence[dict[str, Any]]) -> list[tuple[Any, ...]]:
    """The rows' :data:`DETERMINISTIC` columns (what must agree, bit for bit, across executors), floats as
    :meth:`float.hex` text so that ``==`` compares every bit (and a NaN equals a NaN)."""
    return [tuple(float(r[c]).hex() if isinstance(r[c], float) else r[c] for c in DETERMINISTIC) for r in rows]


# --------------------------------------------------------------------------------------------------- output
def _cell(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "" if math.isnan(v) else format(v, ".17g")
    return str(v).replace("|", "\\|")


def markdown(rows: Sequence[dict[str, Any]], executor_name: str = "") -> str:
    """The rows as a Markdown table: the deterministic columns, then the timings apart."""
    shown = [c for c in DETERMINISTIC if c != "message"]
    head = shown + ["message", *TIMINGS]
    lines = ["# crident bench", ""]
    if executor_name:
        lines += [f"Executor: {executor_name}.", ""]
    lines += ["The columns before `message` are the deterministic ones (the same to the last bit on every "
              "executor and worker count); `cpu_seconds` and `wall_seconds` are the task's timings.", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        msg = r["message"] if len(r["message"]) <= 80 else r["message"][:77] + "..."
        cells = [_cell(r[c]) for c in shown] + [_cell(msg)] + [f"{r[c]:.3f}" for c in TIMINGS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: Sequence[dict[str, Any]], ax: Any = None) -> Any:
    """Wall seconds per task against the period ``Ns``, one marker series per solver (failed solves hollow).

    Parameters
    ----------
    rows : sequence of dict
    ax : matplotlib Axes, optional
        Draw into it (no figure is created); default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from crident._figures import panels

    fig, grid, _own = panels("ax", ax, 1, 1, figsize=(7, 4.5))
    ax = grid[0, 0]
    done = [r for r in rows if r["accepted"]]
    for solver in dict.fromkeys(r["solver"] for r in done):
        rs = [r for r in done if r["solver"] == solver]
        good = [r for r in rs if r["ok"]]
        bad = [r for r in rs if not r["ok"]]
        line = ax.plot([r["Ns"] for r in good], [r["wall_seconds"] for r in good], "o", label=solver)[0]
        if bad:
            ax.plot([r["Ns"] for r in bad], [r["wall_seconds"] for r in bad], "o", mfc="none",
                    color=line.get_color(), label=f"{solver} (not ok)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("period Ns (samples)")
    ax.set_ylabel("wall time per task (s)")
    ax.set_title("crident bench: one start per task")
    if done:
        ax.legend(fontsize="small")
    ax.grid(True, which="both", alpha=0.3)
    return fig


def write(folder: str | Path, rows: Sequence[dict[str, Any]], executor_name: str = "") -> list[Path]:
    """Write ``bench.csv``, ``bench.json`` (``{"columns", "deterministic", "timings", "executor", "rows"}``),
    ``bench.md`` and ``bench.png`` into ``folder`` (each atomically, :mod:`crident.io`); returns the paths."""
    from crident.io import atomic_write_text, save_figure, write_json, write_table_csv

    folder = Path(folder)
    rows = list(rows)
    paths = [write_table_csv(folder / "bench.csv", list(COLUMNS), [[r[c] for c in COLUMNS] for r in rows]),
             write_json(folder / "bench.json", {"columns": list(COLUMNS), "deterministic": list(DETERMINISTIC),
                                                "timings": list(TIMINGS), "executor": executor_name,
                                                "rows": rows}),
             atomic_write_text(folder / "bench.md", markdown(rows, executor_name))]
    paths.append(save_figure(plot(rows), folder / "bench.png"))
    return paths


__all__ = ["COLUMNS", "COLUMN_SIZES", "DETERMINISTIC", "PROBLEMS", "QUICK", "TIMINGS", "Problem", "column_lines",
           "deterministic", "markdown", "one_line", "plot", "registered_solvers", "run", "run_task", "tasks", "write"]
