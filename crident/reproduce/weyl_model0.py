"""Chapter 5, Section 3.3: the Weyl-discrepancy design on Model0, Experiments 1 and 2 (Figures 108-109).

Model0 (2.46) = (5.9), sampled at ``T`` (ZOH, exactly (5.10)-(5.11)), driven from rest by two cycles of the
multisine (5.16) on the modified zippered harmonics (5.17) with every amplitude and phase free
(:func:`crident.formulations.weyl_layout`); the second cycle's outputs are mapped to the unit box by (5.18) and
the Weyl sums over ``W(L)`` bounded by ``t >= eps`` (5.21) (:func:`crident.formulations.weyl_design`, the
thesis' one-sided form over the full symmetric ``W``).

* Experiment 1: ``eps = 1e-3``, ``L = 2 .. 6``.
* Experiment 2: ``L = 3``, ``eps = 1e-2 .. 1e-6``.
* Comparison: ``min max CF(y)`` on the same multisine, predictor and limits
  (:func:`crident.formulations.min_cf_y_from_rest`).
* Pareto sweep (:func:`pareto_sweep`): the Weyl design at ``L = 3`` under a crest-factor bound
  ``CF(y_c) <= c`` (or on ``u``, or both; :class:`crident.formulations.CrestFactorBound`) for ``c`` from tight
  to unbounded, each solve warm-started from the design before it: the crest factor reached against the
  discrepancy, written to ``weyl-model0/pareto.json``, ``pareto.csv`` and ``pareto.png``.

Table 12's bounds and move sizes (from Pendse, 2004) are an image in the thesis and are not transcribed.
Our choice (every one a :class:`Settings` field, written to the JSON and the Markdown): the box
``C_y = 1`` on both outputs with ``|y| <= 1`` and ``|dy| <= 0.5`` over the second cycle (``k = Ns-1 .. 2Ns-2``
for the moves), ``|u| <= 1`` and ``|du| <= 0.5``; ``T = 15`` min, ``Ns = 90`` and ``ns = 7`` groups (harmonics
up to 21, 0.098 rad/min: the band of the Model0 grid of Tables 2-3, ``Ns = 210`` with lines up to 51, on a
shorter cycle; a cycle of 1350 min = 18 tau, so the transient of the first cycle is ``e^-18`` of its size);
each line's amplitude in ``[0, 1]``; one start per design.  ``Ns = 210`` is a field away: one L = 6 design then
took more than 15 min on the loaded machine (``benchmarks/results_weyl.md``).

Every design is scored by the same uniformity metrics (:func:`crident.signals.uniformity.uniformity_metrics`)
of its second-cycle outputs in the box: the largest normalised Weyl sum ``max |S(l)|`` over ``W(6)`` (one ``L``
for every design, so that designs of different ``L`` compare), the L2-star discrepancy (Warnock) and the
share of occupied cells of a 10 x 10 grid.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import formulations as F
from crident import interrupt, solvers
from crident.errors import InputError, require_choice
from crident.estimation import run_experiment
from crident.io import write_json, write_table_csv
from crident.plants import model0
from crident.reproduce.common import (
    _plt,
    _save,
    interrupted_table,
    markdown_table,
    progress_bar,
    write_signals_csv,
    write_table,
)
from crident.signals.metrics import crest_factors
from crident.signals.uniformity import box_uniformity, largest_weyl_sum, to_unit_box
from crident.solvers.strategies import monotone_sweep

NAME = "weyl-model0"
PARETO_SIGNALS = ("y", "u", "both")
CYCLES = 2
"""Cycles of each design run on model0 from rest (:func:`crident.estimation.run_experiment`); the last is scored."""
"""What a Pareto sweep's crest-factor bound limits."""


@dataclass
class Settings:
    """The experiments, limits and search; every field is written to the JSON.

    Attributes
    ----------
    T, Ns, ns : float, int, int
        Sampling time (min), samples per cycle, groups of ``m + 1`` harmonics (5.16)-(5.17).
    amplitude : float
        Largest amplitude of one line (units of ``u``); each line's scale is free in ``[0, 1]``.
    box : float
        ``C_y`` of (5.18) on both outputs.
    max_abs_u, max_du, max_abs_y, max_dy : float
        Limits (5.12)-(5.13) over the second cycle (our choice: Table 12 is not transcribed).
    exp1_L, exp1_eps : tuple of int, float
        Experiment 1.
    exp1_two_sided : bool
        Also run Experiment 1 with the two-sided bound ``|S_cos|, |S_sin| <= t`` (cases ``exp1ts_L<L>``): the
        thesis' one-sided rows leave the cosine sums unbounded below.
    exp2_L, exp2_eps : int, tuple of float
        Experiment 2.
    pareto_cf : tuple of float or None
        Crest-factor bounds of the Pareto sweep (:func:`pareto_sweep`; ``None``: unbounded; empty: no sweep), at
        ``pareto_L``, ``exp1_eps``, solved from the tightest to the loosest, each warm-started from the last.
    pareto_signal : {"y", "u", "both"}
        What the sweep's bound limits: ``CF(y_c)``, ``CF(u_j)`` or both.
    pareto_two_sided : bool
        The sweep with the two-sided rows (default the thesis' one-sided ones).
    metric_L, cells : int
        The ``L`` of the reported largest Weyl sum and the occupancy grid per axis.
    starts, seed, solver, workers : int, int, str, int
        Multistart of every design (seeded starts scaled into the limits,
        :func:`crident.formulations.weyl_start_points`), the best verified design kept.
    options : dict
        Extra backend options.
    reduced : bool
        The quick mode (``--quick``): a short cycle and small ``L``.
    """

    T: float = 15.0
    Ns: int = 90
    ns: int = 7
    amplitude: float = 1.0
    box: float = 1.0
    max_abs_u: float = 1.0
    max_du: float = 0.5
    max_abs_y: float = 1.0
    max_dy: float = 0.5
    exp1_L: tuple[int, ...] = (2, 3, 4, 5, 6)
    exp1_eps: float = 1e-3
    exp1_two_sided: bool = True
    exp2_L: int = 3
    exp2_eps: tuple[float, ...] = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
    pareto_cf: tuple[float | None, ...] = (1.3, 1.4, 1.5, 1.6, 1.8, None)
    pareto_L: int = 3
    pareto_signal: str = "y"
    pareto_two_sided: bool = False
    metric_L: int = 6
    cells: int = 10
    starts: int = 1
    seed: int = 0
    solver: str = "ipopt"
    workers: int = 1
    options: dict[str, Any] = field(default_factory=dict)
    reduced: bool = False

    @classmethod
    def quick(cls) -> Settings:
        """The quick mode (tests, a first look): ``Ns = 24``, ``ns = 2``, ``L`` 1-2, two eps, one start."""
        return cls(Ns=24, ns=2, exp1_L=(1, 2), exp2_L=1, exp2_eps=(1e-2, 1e-4), pareto_cf=(1.6, 2.0, None),
                   pareto_L=2, starts=1, reduced=True)

    def set_starts(self, n: int) -> None:
        """Use ``n`` starts per design."""
        self.starts = int(n)

    def limits(self) -> dict[str, float]:
        """The four limits by keyword."""
        return {"max_abs_u": self.max_abs_u, "max_du": self.max_du, "max_abs_y": self.max_abs_y,
                "max_dy": self.max_dy}

    def layout(self) -> Any:
        """The input harmonics (:func:`crident.formulations.weyl_layout`)."""
        return F.weyl_layout(2, self.Ns, self.T, self.ns, amplitude=self.amplitude)

    def check(self) -> None:
        """Refuse settings no experiment can run."""
        if self.starts < 1:
            raise InputError(f"starts must be >= 1, got {self.starts}")
        for L in (*self.exp1_L, self.exp2_L, self.pareto_L, self.metric_L):
            if int(L) < 1:
                raise InputError(f"every L must be >= 1 (5.19), got {L}")
        for e in (self.exp1_eps, *self.exp2_eps):
            if not e > 0:
                raise InputError(f"every eps must be > 0 (5.21), got {e}")
        if not self.box > 0:
            raise InputError(f"box (C_y of (5.18)) must be > 0, got {self.box}")
        _pareto_bounds(self.pareto_cf)
        require_choice("pareto_signal", self.pareto_signal, PARETO_SIGNALS)


def cases(s: Settings) -> list[dict[str, Any]]:
    """The designs to run, in order: ``case`` name, ``experiment``, ``kind`` (``weyl`` / ``min_cf_y``), ``L``,
    ``eps``, ``max_cf_y``."""
    out = [{"case": f"exp1_L{L}", "experiment": 1, "kind": "weyl", "L": int(L), "eps": s.exp1_eps, "max_cf_y": None}
           for L in s.exp1_L]
    if s.exp1_two_sided:
        out += [{"case": f"exp1ts_L{L}", "experiment": "1-two-sided", "kind": "weyl", "L": int(L), "eps": s.exp1_eps,
                 "max_cf_y": None, "two_sided": True} for L in s.exp1_L]
    out.append({"case": "min_cf_y", "experiment": "comparison", "kind": "min_cf_y", "L": None, "eps": None,
                "max_cf_y": None})
    out += [{"case": f"exp2_eps{e:.0e}", "experiment": 2, "kind": "weyl", "L": s.exp2_L, "eps": e, "max_cf_y": None}
            for e in s.exp2_eps]
    return out


def formulation(s: Settings, case: dict[str, Any]) -> F.Formulation:
    """The model of one case (``max_cf_u``, ``max_cf_y``, ``two_sided`` optional keys)."""
    lay = s.layout()
    if case["kind"] == "min_cf_y":
        return F.min_cf_y_from_rest(lay, model0(), **s.limits())
    return F.weyl_design(lay, model0(), L=case["L"], eps=case["eps"], box=s.box, max_cf_y=case.get("max_cf_y"),
                         max_cf_u=case.get("max_cf_u"), two_sided=bool(case.get("two_sided", False)), **s.limits())


def solve_case(s: Settings, case: dict[str, Any]) -> solvers.Result:
    """The best verified design of a case from ``s.starts`` seeded starts scaled into the limits."""
    f = formulation(s, case)
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    x0 = F.weyl_start_points(lay, s.starts, seed=s.seed, formulation=f)
    return solvers.solve(f, s.solver, starts=s.starts, seed=s.seed, x0=x0, options=s.options or None,
                         workers=s.workers)


def second_cycle(res: solvers.Result, s: Settings) -> tuple[np.ndarray, np.ndarray]:
    """``u`` (one period) and the plant's simulated second cycle from rest (independent of the model;
    :func:`crident.estimation.run_experiment`, the first cycle skipped)."""
    u = np.asarray(res.signals["u"], dtype=float)
    return u, run_experiment(model0(), u, CYCLES, CYCLES - 1, T=s.T).y


def metrics(y: np.ndarray, s: Settings) -> dict[str, Any]:
    """The uniformity metrics of second-cycle outputs in the box ``C_y``
    (:func:`crident.signals.uniformity.box_uniformity`: mapped by (5.18), clipped to the box, which the limits
    hold to 1e-6; ``outside`` counts the clipped points)."""
    return box_uniformity(y, s.box, L=s.metric_L, cells=s.cells)


def _cf(x: np.ndarray) -> list[float]:
    return [float(v) for v in crest_factors(x)]


def _row(s: Settings, out: Path, case: dict[str, Any], res: solvers.Result, secs: float) -> dict[str, Any]:
    u, y = second_cycle(res, s)
    du = np.diff(np.vstack([u[-1:], u]), axis=0)
    yfull = run_experiment(model0(), u, CYCLES, 0, T=s.T).y  # both cycles: dy wraps into the first
    dy = np.diff(yfull[s.Ns - 1 :], axis=0)
    csv = write_signals_csv(out / NAME / case["case"] / "signals.csv", s.T, {"u": u, "y": y})
    m = metrics(y, s)
    own = None if case["L"] is None else largest_weyl_sum(np.clip(to_unit_box(y, s.box), 0, 1), case["L"])
    lim = s.limits()
    viol = {"max_abs_u": float(np.abs(u).max() - lim["max_abs_u"]), "max_du": float(np.abs(du).max() - lim["max_du"]),
            "max_abs_y": float(np.abs(y).max() - lim["max_abs_y"]), "max_dy": float(np.abs(dy).max() - lim["max_dy"])}
    return {**case, "objective": float(res.objective), "status": res.status, "ok": bool(res.ok),
            "feasible": bool(res.feasible), "max_residual": float(res.max_residual), "solver": res.solver,
            "starts": s.starts, "seed": s.seed, "iterations": int(res.iterations), "design_seconds": secs,
            "solve_seconds": float(res.solve_seconds), "compile_seconds": float(res.compile_seconds),
            "model_equals_simulation": float(np.abs(np.asarray(res.signals["y"]) - y).max()),
            "limit_margin": viol, "limits_hold": bool(max(viol.values()) <= 1e-6),
            "cf_u": _cf(u), "cf_y": _cf(y), "largest_weyl_sum_own_L": own,
            "uniformity": {k: v for k, v in m.items()}, "signals": str(csv.relative_to(out))}


def _design_info(s: Settings) -> dict[str, Any]:
    lay = s.layout()
    return {"plant": "model0 (2.46) = (5.9)", "T": s.T, "Ns": s.Ns, "ns": s.ns, "n_lines": lay.n_lines,
            "harmonics": sorted({ln.index for ln in lay.lines}), "amplitude": s.amplitude, "box_C_y": s.box,
            "limits": s.limits(), "limits_source": "our choice: Table 12 (Pendse, 2004) is an image, not transcribed",
            "moves": "second cycle, y(k) - y(k-1) for k = Ns .. 2Ns-1 (5.13); u periodic", "cycles": 2,
            "weyl_form": "one-sided cos and sin sums <= t over the full symmetric W, t >= eps (5.21), plain sums; "
                         "the exp1ts_* cases two-sided (|sum| <= t)",
            "metric_L": s.metric_L, "cells": s.cells, "quick": s.reduced}


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run every case; write ``weyl-model0.json``, ``weyl-model0.md``, per case ``weyl-model0/<case>/signals.csv``
    and the figures ``experiment1.png``, ``experiment2.png``, ``comparison.png``, ``pareto.png``."""
    s = settings or Settings()
    s.check()
    out = Path(out_dir)
    todo = cases(s)
    rows: list[dict[str, Any]] = []
    info = _design_info(s)
    with progress_bar(progress, len(todo), NAME, unit="design") as bar, interrupt.activity(NAME):
        try:
            for case in todo:
                t0 = time.perf_counter()
                res = solve_case(s, case)
                secs = time.perf_counter() - t0
                with interrupt.deferred(f"writing {case['case']}"):
                    row = _row(s, out, case, res, secs)
                    row["design"] = info
                    rows.append(row)
                if bar is not None:
                    bar.update(1)
        except interrupt.Interrupted as exc:
            raise interrupted_table(exc, out, NAME, rows, report_markdown) from None
        if s.pareto_cf:
            try:
                front = pareto_sweep(s, progress=progress)
            except interrupt.Interrupted as exc:
                raise interrupted_table(exc, out, NAME, rows, report_markdown) from None
            write_pareto(out / NAME, front, s)
        else:
            front = []
    _figures(out, s, rows)
    write_table(out, NAME, rows, lambda r: report_markdown(r, front))
    return rows


def _points(out: Path, row: dict[str, Any]) -> np.ndarray:
    from crident.io import read_signals_csv

    header, data = read_signals_csv(out / row["signals"])
    return data[:, [header.index("y1"), header.index("y2")]]


def _figures(out: Path, s: Settings, rows: list[dict[str, Any]]) -> None:
    groups = {"experiment1": [r for r in rows if r["experiment"] == 1],
              "experiment1_two_sided": [r for r in rows if r["experiment"] == "1-two-sided"],
              "experiment2": [r for r in rows if r["experiment"] == 2],
              "comparison": [r for r in rows if r["case"] == "min_cf_y"]
              + [r for r in rows if r["experiment"] == 1][-1:]}
    for name, rs in groups.items():
        if rs:
            _scatter(out / NAME / f"{name}.png", [(r, _points(out, r)) for r in rs], s.box, name)


def _scatter(path: Path, items: list[tuple[dict[str, Any], np.ndarray]], box: float, title: str) -> None:
    plt = _plt()
    n = len(items)
    cols = min(n, 3)
    rows_ = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows_, cols, figsize=(4.0 * cols, 4.0 * rows_), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax, (r, y) in zip(axes.flat, items, strict=False):
        ax.plot(y[:, 0], y[:, 1], ".", ms=4)
        ax.plot([-box, box, box, -box, -box], [-box, -box, box, box, -box], color="0.6", lw=0.8)
        ax.set_xlim(-1.05 * box, 1.05 * box)
        ax.set_ylim(-1.05 * box, 1.05 * box)
        ax.set_aspect("equal")
        label = "min CF(y)" if r["kind"] == "min_cf_y" else f"L={r['L']}, eps={r['eps']:.0e}"
        if r.get("two_sided"):
            label += ", two-sided"
        u = r["uniformity"]
        ax.set_title(f"{label}\nL2*={u['l2_star']:.4f}, max|S|={u['largest_weyl_sum']:.3f}, "
                     f"occ={u['occupancy']:.2f}", fontsize=8)
        ax.set_xlabel("y1")
        ax.set_ylabel("y2")
    fig.suptitle(f"Model0 output state space, second cycle ({title})", fontsize=9)
    _save(plt, fig, path)


def acceptance(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's claims, measured: Weyl (the largest L of Experiment 1, and of its two-sided variant) against
    min CF(y) on every metric; Experiment 1's largest Weyl sum and L2-star falling from the smallest to the
    largest L."""
    cmp_ = next((r for r in rows if r["case"] == "min_cf_y"), None)
    out: dict[str, Any] = {}
    for key, exp in (("", 1), ("two_sided_", "1-two-sided")):
        e1 = [r for r in rows if r["experiment"] == exp]
        if e1 and cmp_ is not None:
            w, c = e1[-1]["uniformity"], cmp_["uniformity"]
            out[f"{key}weyl_case"] = e1[-1]["case"]
            out[f"{key}weyl_beats_min_cf_y"] = {"largest_weyl_sum": w["largest_weyl_sum"] < c["largest_weyl_sum"],
                                                "l2_star": w["l2_star"] < c["l2_star"],
                                                "occupancy": w["occupancy"] > c["occupancy"]}
        if len(e1) >= 2:
            a, b = e1[0]["uniformity"], e1[-1]["uniformity"]
            out[f"{key}exp1_falls"] = {"largest_weyl_sum": b["largest_weyl_sum"] < a["largest_weyl_sum"],
                                       "l2_star": b["l2_star"] < a["l2_star"], "from": e1[0]["case"],
                                       "to": e1[-1]["case"]}
    return out


def report_markdown(rows: list[dict[str, Any]], front: list[dict[str, Any]] | None = None) -> str:
    """The Markdown report: settings, one line per design with its metrics, the claims, and the Pareto sweep
    (``front``, :func:`pareto_sweep`) when given."""
    lines = ["# Weyl-discrepancy designs on Model0 (Chapter 5, Section 3.3)", ""]
    if rows:
        d = rows[0]["design"]
        lim = d["limits"]
        lines += [f"- Plant {d['plant']}, T = {d['T']} min, Ns = {d['Ns']}, ns = {d['ns']} groups ({d['n_lines']} "
                  f"lines, harmonics {d['harmonics'][0]}..{d['harmonics'][-1]}), each line's amplitude in "
                  f"[0, {d['amplitude']:g}], two cycles from rest, second cycle scored.",
                  f"- Box C_y = {d['box_C_y']:g}; limits |u| <= {lim['max_abs_u']:g}, |du| <= {lim['max_du']:g}, "
                  f"|y| <= {lim['max_abs_y']:g}, |dy| <= {lim['max_dy']:g} ({d['limits_source']}).",
                  f"- Weyl form: {d['weyl_form']}. Metrics: largest abs S(l) over W({d['metric_L']}) (normalised), "
                  f"L2-star (Warnock), occupancy of a {d['cells']}x{d['cells']} grid.", ""]
    metric_L = rows[0]["design"]["metric_L"] if rows else ""
    header = ["case", "L", "eps", "two-sided", "CF(y) bound", "objective", "max abs S, own L",
              f"max abs S, L={metric_L}", "L2-star", "occupancy", "max CF(y)", "max CF(u)", "limits hold", "status",
              "iterations", "seconds"]
    body = []
    for r in rows:
        u = r["uniformity"]
        body.append([r["case"], r["L"], r["eps"], bool(r.get("two_sided", False)) if r["kind"] == "weyl" else None,
                     r["max_cf_y"], r["objective"], r["largest_weyl_sum_own_L"],
                     u["largest_weyl_sum"], u["l2_star"], u["occupancy"], max(r["cf_y"]), max(r["cf_u"]),
                     r["limits_hold"], r["status"], r["iterations"], r["design_seconds"]])
    lines += [markdown_table(header, body), ""]
    acc = acceptance(rows)
    for key in ("", "two_sided_"):
        if f"{key}weyl_beats_min_cf_y" in acc:
            w = acc[f"{key}weyl_beats_min_cf_y"]
            lines.append(f"- {acc[key + 'weyl_case']} against min CF(y): lower largest Weyl sum "
                         f"{w['largest_weyl_sum']}, lower L2-star {w['l2_star']}, higher occupancy {w['occupancy']}.")
        if f"{key}exp1_falls" in acc:
            e = acc[f"{key}exp1_falls"]
            lines.append(f"- Experiment 1{' (two-sided)' if key else ''}, {e['from']} -> {e['to']}: largest Weyl sum "
                         f"falls {e['largest_weyl_sum']}, L2-star falls {e['l2_star']}.")
    lines.append("")
    if front:
        lines += pareto_markdown(front)
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------- Pareto sweep
def _pareto_bounds(bounds: Any) -> list[float | None]:
    """The bounds sorted from the tightest to unbounded (``None`` last); refuses a bound below 1 or not finite."""
    out: list[float | None] = []
    for b in bounds:
        if b is None:
            continue
        try:
            v = float(b)
        except (TypeError, ValueError):
            raise InputError(f"pareto_cf: every bound must be a number >= 1 or None (unbounded), got {b!r}") from None
        if not (np.isfinite(v) and v >= 1.0):
            raise InputError(f"pareto_cf: every bound must be finite and >= 1 (no signal has a crest factor below 1), "
                             f"got {b!r}")
        out.append(v)
    if len(set(out)) != len(out):
        raise InputError(f"pareto_cf: the bounds must be distinct, got {list(bounds)!r}")
    return sorted(out) + ([None] if any(b is None for b in bounds) else [])


def pareto_sweep(s: Settings, bounds: Any = None, *, signal: str | None = None, L: int | None = None,
                 eps: float | None = None, two_sided: bool | None = None, tol: float = 1e-6,
                 progress: bool = False) -> list[dict[str, Any]]:
    """The Weyl design of Model0 under a crest-factor bound, for a range of bounds: the front between crest
    factor and discrepancy.

    The bounds are solved from the tightest to the loosest (unbounded last) by the strategy
    :func:`crident.solvers.strategies.monotone_sweep`: the first from ``s.starts`` seeded starts scaled into the
    limits (:func:`crident.formulations.weyl_start_points`), every later one warm-started from the design before
    it, which is feasible for the looser bound.  Ipopt is a local solver: when the warm-started solve ends above
    the start's objective (``t`` larger by more than ``tol``) or not :attr:`~crident.solvers.Result.ok`, the
    point keeps the start (the previous design, verified against the looser model: ``kept_start`` True, the
    solver's status kept in ``solver_status``).  So ``t`` never increases as the bound loosens (by
    construction, to ``tol``).

    Parameters
    ----------
    s : Settings
        Plant, limits, layout, search (``starts``, ``seed``, ``solver``, ``options``).
    bounds : sequence of float or None, optional
        Crest-factor bounds, each ``>= 1``, ``None`` for unbounded; default ``s.pareto_cf``.
    signal : {"y", "u", "both"}, optional
        What the bound limits (default ``s.pareto_signal``).
    L, eps : int, float, optional
        Of the Weyl design (default ``s.pareto_L``, ``s.exp1_eps``).
    two_sided : bool, optional
        The two-sided rows ``|S_cos|, |S_sin| <= t`` (default ``s.pareto_two_sided``; the thesis' one-sided
        rows reach ``t = eps`` on Model0 from ``CF(y) <= 1.6`` on, where the front goes flat).
    tol : float
        Feasibility tolerance and the slack of the monotone front, ``> 0``.
    progress : bool
        A tqdm bar over the points.

    Returns
    -------
    list of dict
        Per point, tightest first: ``bound``, ``signal``, ``cf_u``, ``cf_y`` (per channel, of the simulated second
        cycle), ``max_cf_u``, ``max_cf_y``, ``objective`` (``t``), ``largest_weyl_sum_own_L`` (normalised, over
        ``W(L)``), ``uniformity`` (largest Weyl sum over ``W(metric_L)``, L2-star, occupancy), ``cf_holds``,
        ``limits_hold``, ``limit_margin``, ``status``, ``solver_status``, ``ok``, ``feasible``, ``kept_start``,
        ``max_residual``, ``residuals``, ``iterations``, ``seconds``, ``warm_start``, and ``u``, ``y`` (the
        design's second cycle, ``(Ns, 2)`` lists).
    """
    sig = s.pareto_signal if signal is None else signal
    require_choice("signal", sig, PARETO_SIGNALS)
    todo = _pareto_bounds(s.pareto_cf if bounds is None else bounds)
    if not todo:
        raise InputError("pareto_sweep needs at least one bound (a number >= 1 or None)")
    if not (np.isfinite(tol) and tol > 0):
        raise InputError(f"tol must be finite and > 0, got {tol!r}")
    L = s.pareto_L if L is None else L
    eps = s.exp1_eps if eps is None else eps
    two = bool(s.pareto_two_sided if two_sided is None else two_sided)
    cases_ = [{"kind": "weyl", "L": L, "eps": eps, "two_sided": two,
               "max_cf_y": b if sig in ("y", "both") else None, "max_cf_u": b if sig in ("u", "both") else None}
              for b in todo]

    def cold_start(f: F.Formulation) -> Any:
        lay = next(blk.layout for blk in f.blocks if isinstance(blk, F.Multisine))
        return F.weyl_start_points(lay, s.starts, seed=s.seed, formulation=f)

    points = monotone_sweep([formulation(s, c) for c in cases_], s.solver, starts=s.starts, seed=s.seed,
                            x0=cold_start, options=s.options or None, tol=tol, progress=progress)
    return [{**_pareto_row(s, b, sig, L, p.result, p.kept_start, p.solver_status, p.warm_start, p.seconds),
             "two_sided": two} for b, p in zip(todo, points, strict=True)]


def _pareto_row(s: Settings, bound: float | None, sig: str, L: int, res: solvers.Result, kept: bool,
                solver_status: str, warm: bool, secs: float) -> dict[str, Any]:
    u, y = second_cycle(res, s)
    yfull = run_experiment(model0(), u, CYCLES, 0, T=s.T).y  # both cycles: dy wraps into the first
    du = np.diff(np.vstack([u[-1:], u]), axis=0)
    dy = np.diff(yfull[s.Ns - 1 :], axis=0)
    lim = s.limits()
    viol = {"max_abs_u": float(np.abs(u).max() - lim["max_abs_u"]), "max_du": float(np.abs(du).max() - lim["max_du"]),
            "max_abs_y": float(np.abs(y).max() - lim["max_abs_y"]), "max_dy": float(np.abs(dy).max() - lim["max_dy"])}
    cf_u, cf_y = _cf(u), _cf(y)
    bounded = ([*cf_u] if sig in ("u", "both") else []) + ([*cf_y] if sig in ("y", "both") else [])
    x = np.clip(to_unit_box(y, s.box), 0.0, 1.0)
    return {"bound": bound, "signal": sig, "L": L, "cf_u": cf_u, "cf_y": cf_y, "max_cf_u": max(cf_u),
            "max_cf_y": max(cf_y), "objective": float(res.objective),
            "largest_weyl_sum_own_L": largest_weyl_sum(x, L), "uniformity": metrics(y, s),
            "cf_holds": bool(bound is None or max(bounded) <= bound + 1e-6),
            "limits_hold": bool(max(viol.values()) <= 1e-6), "limit_margin": viol,
            "status": "kept start" if kept else res.status, "solver_status": solver_status, "ok": bool(res.ok),
            "feasible": bool(res.feasible), "kept_start": kept, "max_residual": float(res.max_residual),
            "residuals": {k: float(v) for k, v in res.residuals.items()}, "iterations": int(res.iterations),
            "seconds": secs, "warm_start": warm, "u": u.tolist(), "y": y.tolist()}


PARETO_COLUMNS = ("bound", "max_cf_u", "max_cf_y", "objective", "largest_weyl_sum_own_L", "largest_weyl_sum",
                  "l2_star", "occupancy", "cf_holds", "limits_hold", "status", "kept_start", "max_residual",
                  "iterations", "seconds")
"""Columns of ``pareto.csv`` (``bound`` ``inf`` for unbounded; ``largest_weyl_sum`` over ``W(metric_L)``)."""


def _pareto_cells(r: dict[str, Any]) -> list[Any]:
    u = r["uniformity"]
    return [np.inf if r["bound"] is None else r["bound"], r["max_cf_u"], r["max_cf_y"], r["objective"],
            r["largest_weyl_sum_own_L"], u["largest_weyl_sum"], u["l2_star"], u["occupancy"], r["cf_holds"],
            r["limits_hold"], r["status"].replace(",", ";"), r["kept_start"], r["max_residual"], r["iterations"],
            r["seconds"]]


def write_pareto(folder: Path, front: list[dict[str, Any]], s: Settings) -> dict[str, Path]:
    """``pareto.json`` (every field of :func:`pareto_sweep`, with the settings), ``pareto.csv``
    (:data:`PARETO_COLUMNS`) and ``pareto.png`` (the front) in ``folder``, through :mod:`crident.io`."""
    folder = Path(folder)
    paths = {"json": write_json(folder / "pareto.json", {"design": _design_info(s), "points": front}),
             "csv": write_table_csv(folder / "pareto.csv", list(PARETO_COLUMNS), [_pareto_cells(r) for r in front])}
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4.0))
    key = "max_cf_y" if front and front[0]["signal"] == "y" else "max_cf_u"
    if front and front[0]["signal"] == "both":
        cf = [max(r["max_cf_u"], r["max_cf_y"]) for r in front]
        xlabel = "max CF(u, y) reached"
    else:
        cf = [r[key] for r in front]
        xlabel = f"max CF({key[-1]}) reached"
    L = front[0]["L"] if front else ""
    ax = axes[0]
    ax.plot(cf, [r["objective"] / s.Ns for r in front], "D-", color="k",
            label=f"objective t / Ns (rows over W({L}), as solved)")
    ax.plot(cf, [r["largest_weyl_sum_own_L"] for r in front], "o-", label=f"max |S(l)|, W({L}) (objective's L)")
    ax.plot(cf, [r["uniformity"]["largest_weyl_sum"] for r in front], "s--", label=f"max |S(l)|, W({s.metric_L})")
    for r, c in zip(front, cf, strict=True):
        ax.annotate("none" if r["bound"] is None else f"<={r['bound']:g}", (c, r["largest_weyl_sum_own_L"]),
                    fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("normalised Weyl sums")
    ax.legend(fontsize=7)
    ax = axes[1]
    ax.plot(cf, [r["uniformity"]["l2_star"] for r in front], "o-", color="C2", label="L2-star (Warnock)")
    ax2 = ax.twinx()
    ax2.plot(cf, [r["uniformity"]["occupancy"] for r in front], "^:", color="C3", label="occupancy")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("L2-star discrepancy")
    ax2.set_ylabel(f"occupied share of {s.cells}x{s.cells} cells")
    ax.legend(loc="upper left", fontsize=7)
    ax2.legend(loc="upper right", fontsize=7)
    form = "two-sided" if front and front[0].get("two_sided") else "one-sided"
    fig.suptitle(f"Pareto front: Weyl L={L} ({form}) on Model0 under a crest-factor bound (tight to unbounded, "
                 "warm starts)", fontsize=9)
    paths["png"] = _save(plt, fig, folder / "pareto.png")
    return paths


def pareto_markdown(front: list[dict[str, Any]]) -> list[str]:
    """The Markdown lines of a Pareto sweep."""
    if not front:
        return []
    r0 = front[0]
    form = "two-sided" if r0.get("two_sided") else "one-sided"
    lines = [f"## Pareto sweep: crest factor of {r0['signal']} against discrepancy (Weyl L = {r0['L']}, {form})", "",
             "Solved from the tightest bound to unbounded, each warm-started from the design before it; a point "
             "whose solve ended above its start keeps the start (`kept start`).", ""]
    header = ["CF bound", "max CF(u)", "max CF(y)", "objective t", f"max abs S, L={r0['L']}", "max abs S, metric L",
              "L2-star", "occupancy", "CF holds", "limits hold", "status", "iterations", "seconds"]
    body = [["none" if r["bound"] is None else r["bound"], r["max_cf_u"], r["max_cf_y"], r["objective"],
             r["largest_weyl_sum_own_L"], r["uniformity"]["largest_weyl_sum"], r["uniformity"]["l2_star"],
             r["uniformity"]["occupancy"], r["cf_holds"], r["limits_hold"], r["status"], r["iterations"],
             r["seconds"]] for r in front]
    return [*lines, markdown_table(header, body), ""]
