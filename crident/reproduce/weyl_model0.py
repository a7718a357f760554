"""Chapter 5, Section 3.3: the Weyl-discrepancy design on Model0, Experiments 1 and 2 (Figures 108-109).

Model0 (2.46) = (5.9), sampled at ``T`` (ZOH, exactly (5.10)-(5.11)), driven from rest by two cycles of the
multisine (5.16) on the modified zippered harmonics (5.17) with every amplitude and phase free
(:func:`crident.formulations.weyl_layout`); the second cycle's outputs are mapped to the unit box by (5.18) and
the Weyl sums over ``W(L)`` bounded by ``t >= eps`` (5.21) (:func:`crident.formulations.weyl_design`,
two-sided rows ``|S_cos|, |S_sin| <= t`` over the full symmetric ``W``).

The rows are two-sided because the print's one-sided rows are a slip: they come from (5.7)-(5.8), whose limits
are 0, and the text says the optimiser "minimizes the sum" and that finite data can only make "this sum small
enough", a size, not a sign; Weyl's criterion (5.6), Erdos-Turan-Koksma and Koksma-Hlawka read the data only
through ``|S(l)|``.  With ``W`` symmetric the printed sine rows are two-sided in effect, but the cosine rows bound
only from above, so a cosine sum near ``-N`` passes every row.  The one-sided print is run as a labelled
sensitivity case (``exp1os_*``).

Every design is run from ``seeds`` seeded starts (one design per seed, seeds ``seed .. seed + seeds - 1``) and
the report gives the medians over the seeds (:func:`summary`):

* Experiment 1: ``eps = 1e-3``, ``L = 2 .. 6``; and two sensitivity runs at the first and last ``L``: the
  one-sided print (``exp1os_*``), and Chapter 2's printed limits ``|du|, |y|, |dy| <= 0.5`` (no ``|u|`` limit,
  box ``C_y = 0.5``; ``exp1ch2_*``).
* Experiment 2: ``L = 3``, ``eps = 1e-2 .. 1e-6``.
* Comparison: ``min max CF(y)`` on the same multisine, predictor and limits
  (:func:`crident.formulations.min_cf_y_from_rest`).
* Pareto sweep (:func:`pareto_sweep`): the Weyl design at ``L = 3`` under a crest-factor bound
  ``CF(y_c) <= c`` (or on ``u``, or both; :class:`crident.formulations.CrestFactorBound`) for ``c`` from tight
  to unbounded, each solve warm-started from the design before it: the crest factor reached against the
  discrepancy, written to ``weyl-model0/pareto.json``, ``pareto.csv`` and ``pareto.png`` (the first seed) and
  ``pareto_seeds.json`` (every seed's front).

Table 12's bounds and move sizes (from Pendse, 2004) are an image in the thesis and are not transcribed.
Our choice (every one a :class:`Settings` field, written to the JSON and the Markdown): the box
``C_y = 1`` on both outputs with ``|y| <= 1`` and ``|dy| <= 0.5`` over the second cycle (``k = Ns-1 .. 2Ns-2``
for the moves), ``|u| <= 1`` and ``|du| <= 0.5``; ``T = 15`` min, ``Ns = 90`` and ``ns = 7`` groups (harmonics
up to 21, 0.098 rad/min: the band of the Model0 grid of Tables 2-3, ``Ns = 210`` with lines up to 51, on a
shorter cycle; a cycle of 1350 min = 18 tau, so the transient of the first cycle is ``e^-18`` of its size);
each line's amplitude in ``[0, 1]``; one start per design and seed.  ``Ns = 210`` is a field away: one L = 6 design then
took more than 15 min on the loaded machine (``benchmarks/results_weyl.md``).

Every design is scored by the same uniformity metrics (:func:`crident.signals.uniformity.uniformity_metrics`)
of its second-cycle outputs in the box: the largest normalised Weyl sum ``max |S(l)|`` over ``W(6)`` (one ``L``
for every design, so that designs of different ``L`` compare), the L2-star discrepancy (Warnock) and the
share of occupied cells of a 10 x 10 grid, and the box filling (share of points within 10 % of each edge,
:func:`crident.signals.uniformity.box_filling`); and, labelled extra (:func:`metrics`), what explains them: the
L2-star in the points' own bounding box, the largest Weyl sum per shell and over ``W(2)``, the wrap-around L2
discrepancy and the share of it on ``W(2)``, and the L2-star of as many uniform random points.  Over the seeds
the largest Weyl sum falls from ``L = 2`` to ``L = 6`` but the L2-star does not: the min-max (5.21) spreads one
level of imbalance over every frequency, the lowest ones included, which L2-type discrepancies weigh most
(``benchmarks/results_weyl.md``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from crident import formulations as F
from crident import interrupt, solvers
from crident.errors import InputError, require_choice
from crident.estimation import run_experiment
from crident.executor import LocalPool, Serial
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
from crident.signals.uniformity import (
    box_uniformity,
    largest_weyl_sum,
    own_box_uniformity,
    to_unit_box,
    uniform_expectations,
    weyl_shells,
    wraparound_split,
)
from crident.solvers.strategies import monotone_sweep

NAME = "weyl-model0"
PARETO_SIGNALS = ("y", "u", "both")
CYCLES = 2
"""Cycles of each design run on model0 from rest (:func:`crident.estimation.run_experiment`); the last is scored."""
CH2_LIMITS = {"max_abs_u": None, "max_du": 0.5, "max_abs_y": 0.5, "max_dy": 0.5}
"""Chapter 2's printed limits on Model0 (Tables 2-3: ``|du|, |y|, |dy| <= 0.5``, no ``|u|`` limit), the
sensitivity run ``exp1ch2_*`` (box ``C_y = 0.5``)."""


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
    exp1_one_sided : bool
        Also run the first and last ``L`` of Experiment 1 with the thesis' one-sided rows ``S_cos, S_sin <= t``
        (cases ``exp1os_L<L>_s<seed>``, a sensitivity run: the print is a slip, module notes).
    exp1_ch2_limits : bool
        Also run the first and last ``L`` of Experiment 1 under :data:`CH2_LIMITS` (cases ``exp1ch2_L<L>_s<seed>``).
    exp2_L, exp2_eps : int, tuple of float
        Experiment 2.
    pareto_cf : tuple of float or None
        Crest-factor bounds of the Pareto sweep (:func:`pareto_sweep`; ``None``: unbounded; empty: no sweep), at
        ``pareto_L``, ``exp1_eps``, solved from the tightest to the loosest, each warm-started from the last.
    pareto_signal : {"y", "u", "both"}
        What the sweep's bound limits: ``CF(y_c)``, ``CF(u_j)`` or both.
    pareto_two_sided : bool
        The sweep with the two-sided rows (default; ``False``: the thesis' one-sided print).
    metric_L, cells : int
        The ``L`` of the reported largest Weyl sum and the occupancy grid per axis.
    starts, seed, solver, workers : int, int, str, int
        Multistart of every design (seeded starts scaled into the limits,
        :func:`crident.formulations.weyl_start_points`), the best verified design kept.
    seeds : int
        Every design (and the Pareto sweep) is run once per seed ``seed .. seed + seeds - 1``; medians over them
        are reported.
    sweep_workers : int
        The Pareto sweeps of the seeds (independent of each other, each serial in its warm starts) run on
        ``sweep_workers`` local processes (:class:`crident.executor.LocalPool`; 1: :class:`~crident.executor.Serial`),
        the same numbers for any count (:func:`pareto_fronts`).
    sensitivity_seeds : int or None
        The sensitivity cases (``exp1os_*``, ``exp1ch2_*``) on the first ``sensitivity_seeds`` seeds only
        (``None``: every seed).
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
    exp1_one_sided: bool = True
    exp1_ch2_limits: bool = True
    exp2_L: int = 3
    exp2_eps: tuple[float, ...] = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
    pareto_cf: tuple[float | None, ...] = (1.3, 1.4, 1.5, 1.6, 1.8, None)
    pareto_L: int = 3
    pareto_signal: str = "y"
    pareto_two_sided: bool = True
    metric_L: int = 6
    cells: int = 10
    starts: int = 1
    seed: int = 0
    seeds: int = 5
    sensitivity_seeds: int | None = None
    solver: str = "ipopt"
    workers: int = 1
    sweep_workers: int = 1
    options: dict[str, Any] = field(default_factory=dict)
    reduced: bool = False

    @classmethod
    def quick(cls) -> Settings:
        """The quick mode (tests, a first look): ``Ns = 24``, ``ns = 2``, ``L`` 1-2, two eps, one start, two
        seeds (the sensitivity cases on the first seed only)."""
        return cls(Ns=24, ns=2, exp1_L=(1, 2), exp2_L=1, exp2_eps=(1e-2, 1e-4), pareto_cf=(1.6, 2.0, None),
                   pareto_L=2, starts=1, seeds=2, sensitivity_seeds=1, reduced=True)

    def seed_list(self) -> list[int]:
        """The seeds of the designs, ``seed .. seed + seeds - 1``."""
        return [int(self.seed) + i for i in range(int(self.seeds))]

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
        if not isinstance(self.seeds, int) or isinstance(self.seeds, bool) or self.seeds < 1:
            raise InputError(f"seeds (designs per case, one per seed) must be an integer >= 1, got {self.seeds!r}")
        if self.sensitivity_seeds is not None and not (isinstance(self.sensitivity_seeds, int)
                                                       and 1 <= self.sensitivity_seeds <= self.seeds):
            raise InputError(f"sensitivity_seeds must be None or an integer in [1, seeds], got "
                             f"{self.sensitivity_seeds!r}")
        for L in (*self.exp1_L, self.exp2_L, self.pareto_L, self.metric_L):
            if int(L) < 1:
                raise InputError(f"every L must be >= 1 (5.19), got {L}")
        for e in (self.exp1_eps, *self.exp2_eps):
            if not e > 0:
                raise InputError(f"every eps must be > 0 (5.21), got {e}")
        if not self.box > 0:
            raise InputError(f"box (C_y of (5.18)) must be > 0, got {self.box}")
        if not isinstance(self.sweep_workers, int) or isinstance(self.sweep_workers, bool) or self.sweep_workers < 1:
            raise InputError(f"sweep_workers (processes for the Pareto sweeps) must be an integer >= 1, got "
                             f"{self.sweep_workers!r}")
        _pareto_bounds(self.pareto_cf)
        require_choice("pareto_signal", self.pareto_signal, PARETO_SIGNALS)


def cases(s: Settings) -> list[dict[str, Any]]:
    """The designs to run, in order (Experiment 1 over every seed first, then the comparison, Experiment 2 and
    the sensitivity runs, so that an interrupted run keeps the main experiment whole): ``case`` name,
    ``experiment``, ``kind`` (``weyl`` / ``min_cf_y``), ``L``, ``eps``, ``max_cf_y``, ``two_sided``, ``seed``; a
    sensitivity case also ``limits`` and ``box``."""
    seeds = s.seed_list()
    sens = seeds if s.sensitivity_seeds is None else seeds[: int(s.sensitivity_seeds)]
    ends = sorted({int(s.exp1_L[0]), int(s.exp1_L[-1])})
    out: list[dict[str, Any]] = []
    out += [{"case": f"exp1_L{L}_s{seed}", "experiment": 1, "kind": "weyl", "L": int(L), "eps": s.exp1_eps,
             "max_cf_y": None, "two_sided": True, "seed": seed} for seed in seeds for L in s.exp1_L]
    out += [{"case": f"min_cf_y_s{seed}", "experiment": "comparison", "kind": "min_cf_y", "L": None, "eps": None,
             "max_cf_y": None, "two_sided": None, "seed": seed} for seed in seeds]
    out += [{"case": f"exp2_eps{e:.0e}_s{seed}", "experiment": 2, "kind": "weyl", "L": s.exp2_L, "eps": e,
             "max_cf_y": None, "two_sided": True, "seed": seed} for seed in seeds for e in s.exp2_eps]
    if s.exp1_one_sided:
        out += [{"case": f"exp1os_L{L}_s{seed}", "experiment": "1-one-sided", "kind": "weyl", "L": L,
                 "eps": s.exp1_eps, "max_cf_y": None, "two_sided": False, "seed": seed} for seed in sens for L in ends]
    if s.exp1_ch2_limits:
        out += [{"case": f"exp1ch2_L{L}_s{seed}", "experiment": "1-ch2-limits", "kind": "weyl", "L": L,
                 "eps": s.exp1_eps, "max_cf_y": None, "two_sided": True, "seed": seed,
                 "limits": dict(CH2_LIMITS), "box": float(CH2_LIMITS["max_abs_y"])} for seed in sens for L in ends]
    return out


def case_limits(s: Settings, case: dict[str, Any]) -> dict[str, float | None]:
    """The limits of a case: its own (a sensitivity run) or the settings'."""
    return dict(case["limits"]) if case.get("limits") else s.limits()


def case_box(s: Settings, case: dict[str, Any]) -> float:
    """The box ``C_y`` of a case: its own (a sensitivity run) or the settings'."""
    return float(case.get("box") or s.box)


def formulation(s: Settings, case: dict[str, Any]) -> F.Formulation:
    """The model of one case (``max_cf_u``, ``max_cf_y``, ``two_sided``, ``limits``, ``box`` optional keys)."""
    lay = s.layout()
    lim = case_limits(s, case)
    if case["kind"] == "min_cf_y":
        return F.min_cf_y_from_rest(lay, model0(), **lim)
    two = case.get("two_sided")
    return F.weyl_design(lay, model0(), L=case["L"], eps=case["eps"], box=case_box(s, case),
                         max_cf_y=case.get("max_cf_y"), max_cf_u=case.get("max_cf_u"),
                         two_sided=True if two is None else bool(two), **lim)


def solve_case(s: Settings, case: dict[str, Any]) -> solvers.Result:
    """The best verified design of a case from ``s.starts`` seeded starts (seed ``case["seed"]``, else
    ``s.seed``) scaled into the limits."""
    f = formulation(s, case)
    seed = int(case.get("seed", s.seed))
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    x0 = F.weyl_start_points(lay, s.starts, seed=seed, formulation=f)
    return solvers.solve(f, s.solver, starts=s.starts, seed=seed, x0=x0, options=s.options or None,
                         workers=s.workers)


def second_cycle(res: solvers.Result, s: Settings) -> tuple[np.ndarray, np.ndarray]:
    """``u`` (one period) and the plant's simulated second cycle from rest (independent of the model;
    :func:`crident.estimation.run_experiment`, the first cycle skipped)."""
    u = np.asarray(res.signals["u"], dtype=float)
    return u, run_experiment(model0(), u, CYCLES, CYCLES - 1, T=s.T).y


def metrics(y: np.ndarray, s: Settings, box: float | None = None) -> dict[str, Any]:
    """The uniformity metrics of second-cycle outputs in the box ``C_y`` (``box``, default ``s.box``)
    (:func:`crident.signals.uniformity.box_uniformity`: mapped by (5.18), clipped to the box, which the limits
    hold to 1e-6; ``outside`` counts the clipped points; with the box filling, ``edge_shares``), and the extras
    that explain them (labelled extra in the report, not the acceptance's metrics):

    * ``own_box_l2_star``, ``own_box_largest_weyl_sum``: the L2-star and largest Weyl sum in the points' own
      bounding box (:func:`crident.signals.uniformity.own_box_uniformity`);
    * ``weyl_shells``: the largest ``|S(l)|`` on each shell ``max |l_c| = 1 .. metric_L``, and
      ``largest_weyl_sum_W2`` over ``W(2)`` (the lowest frequencies);
    * ``wraparound_l2``: the wrap-around L2 discrepancy, ``WD^2 = sum w(l) |S(l)|^2`` with weights falling as
      ``1 / l_c^2``, and ``wraparound_share_W2`` the share of ``WD^2`` carried by ``W(2)``
      (:func:`crident.signals.uniformity.wraparound_split`);
    * ``uniform_reference``: the expected squared L2-star and wrap-around discrepancies of as many independent
      uniform points (:func:`crident.signals.uniformity.uniform_expectations`) and their roots."""
    c = s.box if box is None else box
    m = box_uniformity(y, c, L=s.metric_L, cells=s.cells)
    x = np.clip(to_unit_box(y, c), 0.0, 1.0)
    sh = weyl_shells(x, s.metric_L)
    wd = wraparound_split(x, 2)
    own = own_box_uniformity(y, L=s.metric_L, cells=s.cells)
    return {**m, "own_box_l2_star": own["l2_star"], "own_box_largest_weyl_sum": own["largest_weyl_sum"],
            "weyl_shells": sh, "largest_weyl_sum_W2": float(max(sh[:2])), "wraparound_l2": wd["wraparound_l2"],
            "wraparound_share_W2": wd["share_in_W"], "uniform_reference": uniform_expectations(*x.shape)}


def limit_margin(s: Settings, u: np.ndarray, lim: dict[str, float | None]) -> dict[str, float]:
    """How far the simulated second cycle of ``u`` (two cycles of model0 from rest) exceeds each limit that is
    set (negative: inside), ``u`` periodic, the moves of ``y`` from ``k = Ns-1`` on (5.13)."""
    yfull = run_experiment(model0(), u, CYCLES, 0, T=s.T).y  # both cycles: dy wraps into the first
    y = yfull[s.Ns :]
    du = np.diff(np.vstack([u[-1:], u]), axis=0)
    dy = np.diff(yfull[s.Ns - 1 :], axis=0)
    got = {"max_abs_u": np.abs(u).max(), "max_du": np.abs(du).max(), "max_abs_y": np.abs(y).max(),
           "max_dy": np.abs(dy).max()}
    return {k: float(got[k] - v) for k, v in lim.items() if v is not None}


def _cf(x: np.ndarray) -> list[float]:
    return [float(v) for v in crest_factors(x)]


def case_row(s: Settings, out: Path, case: dict[str, Any], res: solvers.Result, secs: float) -> dict[str, Any]:
    """The row of one solved case (the JSON's fields): its second cycle simulated from rest and written to
    ``out/weyl-model0/<case>/signals.csv``, the limits' margins, crest factors and :func:`metrics`."""
    u, y = second_cycle(res, s)
    csv = write_signals_csv(out / NAME / case["case"] / "signals.csv", s.T, {"u": u, "y": y})
    box = case_box(s, case)
    m = metrics(y, s, box)
    own = None if case["L"] is None else largest_weyl_sum(np.clip(to_unit_box(y, box), 0, 1), case["L"])
    lim = case_limits(s, case)
    viol = limit_margin(s, u, lim)
    return {**case, "limits": lim, "box": box, "objective": float(res.objective), "status": res.status,
            "ok": bool(res.ok), "feasible": bool(res.feasible), "max_residual": float(res.max_residual),
            "solver": res.solver, "starts": s.starts, "seed": int(case.get("seed", s.seed)),
            "iterations": int(res.iterations), "design_seconds": secs,
            "solve_seconds": float(res.solve_seconds), "compile_seconds": float(res.compile_seconds),
            "model_equals_simulation": float(np.abs(np.asarray(res.signals["y"]) - y).max()),
            "limit_margin": viol, "limits_hold": bool(max(viol.values()) <= 1e-6),
            "cf_u": _cf(u), "cf_y": _cf(y), "largest_weyl_sum_own_L": own,
            "uniformity": {k: v for k, v in m.items()}, "signals": str(csv.relative_to(out))}


def design_info(s: Settings) -> dict[str, Any]:
    """The design's settings as written to the JSON (plant, layout, box, limits, Weyl form, seeds, metrics)."""
    lay = s.layout()
    return {"plant": "model0 (2.46) = (5.9)", "T": s.T, "Ns": s.Ns, "ns": s.ns, "n_lines": lay.n_lines,
            "harmonics": sorted({ln.index for ln in lay.lines}), "amplitude": s.amplitude, "box_C_y": s.box,
            "limits": s.limits(), "limits_source": "our choice: Table 12 (Pendse, 2004) is an image, not transcribed",
            "moves": "second cycle, y(k) - y(k-1) for k = Ns .. 2Ns-1 (5.13); u periodic", "cycles": 2,
            "weyl_form": "two-sided |cos sum|, |sin sum| <= t over the full symmetric W, t >= eps (5.21), plain "
                         "sums; the exp1os_* cases the thesis' one-sided print (sum <= t, a slip: a sensitivity run)",
            "seeds": s.seed_list(), "ch2_limits": dict(CH2_LIMITS),
            "metric_L": s.metric_L, "cells": s.cells, "quick": s.reduced}


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run every case; write ``weyl-model0.json`` (the rows), ``weyl-model0.md``, per case
    ``weyl-model0/<case>/signals.csv``, ``weyl-model0/summary.json`` (:func:`summary`, :func:`acceptance`, the
    Pareto medians) and the figures ``experiment1.png``, ``experiment1_one_sided.png``,
    ``experiment1_ch2_limits.png``, ``experiment2.png``, ``comparison.png`` (the first seed's designs),
    ``pareto.png``."""
    s = settings or Settings()
    s.check()
    out = Path(out_dir)
    todo = cases(s)
    rows: list[dict[str, Any]] = []
    info = design_info(s)
    fronts: dict[int, list[dict[str, Any]]] = {}
    n_sweeps = len(s.seed_list()) if s.pareto_cf else 0
    main = [c for c in todo if c["experiment"] in (1, "comparison", 2)]
    sens = [c for c in todo if c not in main]

    def report(r: list[dict[str, Any]]) -> str:
        return report_markdown(r, fronts)

    def run_cases(batch: list[dict[str, Any]], bar: Any) -> None:
        for case in batch:
            t0 = time.perf_counter()
            res = solve_case(s, case)
            secs = time.perf_counter() - t0
            with interrupt.deferred(f"writing {case['case']}"):
                row = case_row(s, out, case, res, secs)
                row["design"] = info
                rows.append(row)
            if bar is not None:
                bar.update(1)

    # the main experiments, then the Pareto sweeps, then the sensitivity runs: an interrupted run keeps the
    # completed stages (written marked partial)
    with progress_bar(progress, len(todo) + n_sweeps, NAME, unit="design") as bar, interrupt.activity(NAME):
        try:
            run_cases(main, bar)
            if s.pareto_cf:
                fronts.update(pareto_fronts(s))
                if bar is not None:
                    bar.update(len(fronts))
                with interrupt.deferred("writing the Pareto files"):
                    write_pareto(out / NAME, fronts[s.seed_list()[0]], s)
                    write_json(out / NAME / "pareto_seeds.json",
                               {"design": info, "fronts": {str(k): v for k, v in fronts.items()}})
            run_cases(sens, bar)
        except interrupt.Interrupted as exc:
            raise interrupted_table(exc, out, NAME, rows, report) from None
    _figures(out, s, rows)
    write_json(out / NAME / "summary.json", {"design": info, "summary": summary(rows),
                                            "acceptance": acceptance(rows), "pareto": pareto_summary(fronts)})
    write_table(out, NAME, rows, report)
    return rows


def _points(out: Path, row: dict[str, Any]) -> np.ndarray:
    from crident.io import read_signals_csv

    header, data = read_signals_csv(out / row["signals"])
    return data[:, [header.index("y1"), header.index("y2")]]


def _figures(out: Path, s: Settings, rows: list[dict[str, Any]]) -> None:
    first = [r for r in rows if r["seed"] == rows[0]["seed"]] if rows else []
    groups = {"experiment1": [r for r in first if r["experiment"] == 1],
              "experiment1_one_sided": [r for r in first if r["experiment"] == "1-one-sided"],
              "experiment1_ch2_limits": [r for r in first if r["experiment"] == "1-ch2-limits"],
              "experiment2": [r for r in first if r["experiment"] == 2],
              "comparison": [r for r in first if r["kind"] == "min_cf_y"]
              + [r for r in first if r["experiment"] == 1][-1:]}
    for name, rs in groups.items():
        if rs:
            _scatter(out / NAME / f"{name}.png", [(r, _points(out, r)) for r in rs], name)


ZOOM_BELOW = 0.2
"""A panel whose points span less than this share of the box (in both outputs) gets a zoomed inset, so that a
design whose outputs stay near the origin shows its points rather than one dot."""


def _zoom_inset(ax: Any, y: np.ndarray, box: float) -> Any:
    """An inset of ``ax`` on the points' own bounding box when they span less than :data:`ZOOM_BELOW` of the box
    (``y`` of shape (N, 2), ``box`` the half-width); the inset's axes, or None when no inset is needed."""
    lo, hi = y.min(axis=0), y.max(axis=0)
    span = float(np.max(hi - lo))
    if not np.all(np.isfinite(y)) or span >= ZOOM_BELOW * 2 * box:
        return None
    half = max(span, 1e-12 * max(box, 1.0)) * 0.55
    mid = (lo + hi) / 2
    inset = ax.inset_axes([0.58, 0.58, 0.4, 0.4])
    inset.plot(y[:, 0], y[:, 1], ".", ms=2)
    inset.set_xlim(mid[0] - half, mid[0] + half)
    inset.set_ylim(mid[1] - half, mid[1] + half)
    inset.set_title(f"zoom: span {span:.2g}", fontsize=6)
    inset.tick_params(labelsize=5)
    return inset


def _scatter(path: Path, items: list[tuple[dict[str, Any], np.ndarray]], title: str) -> None:
    plt = _plt()
    n = len(items)
    cols = min(n, 3)
    rows_ = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows_, cols, figsize=(4.0 * cols, 4.0 * rows_), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax, (r, y) in zip(axes.flat, items, strict=False):
        box = float(r["box"])
        ax.plot(y[:, 0], y[:, 1], ".", ms=4)
        ax.plot([-box, box, box, -box, -box], [-box, -box, box, box, -box], color="0.6", lw=0.8)
        ax.set_xlim(-1.05 * box, 1.05 * box)
        ax.set_ylim(-1.05 * box, 1.05 * box)
        ax.set_aspect("equal")
        _zoom_inset(ax, y, box)
        label = "min CF(y)" if r["kind"] == "min_cf_y" else f"L={r['L']}, eps={r['eps']:.0e}"
        if r["kind"] == "weyl":
            label += ", two-sided" if r.get("two_sided") else ", one-sided (print)"
        u = r["uniformity"]
        ax.set_title(f"{label}, seed {r['seed']}\nL2*={u['l2_star']:.4f}, max|S|={u['largest_weyl_sum']:.3f}, "
                     f"occ={u['occupancy']:.2f}", fontsize=8)
        ax.set_xlabel("y1")
        ax.set_ylabel("y2")
    fig.suptitle(f"Model0 output state space, second cycle ({title})", fontsize=9)
    _save(plt, fig, path)


SUMMARY_KEYS = ("largest_weyl_sum", "l2_star", "occupancy", "min_edge_share")
"""The uniformity metrics whose medians over the seeds :func:`summary` reports."""
EXTRA_KEYS = ("own_box_l2_star", "largest_weyl_sum_W2", "wraparound_l2", "wraparound_share_W2")
"""The extras of :func:`metrics` whose medians :func:`summary` also reports (when every row has them): they explain
the acceptance's metrics and are labelled extra."""


def rescore_rows(rows: list[dict[str, Any]], s: Settings, out: str | Path) -> list[dict[str, Any]]:
    """Recompute every row's ``uniformity`` (:func:`metrics`, in the row's box) from its written second cycle
    (``out / row["signals"]``), in place (a run written before the metrics changed); returns ``rows``."""
    for r in rows:
        r["uniformity"] = metrics(_points(Path(out), r), s, float(r["box"]))
    return rows


def _group_key(r: dict[str, Any]) -> tuple[str, str]:
    exp = str(r["experiment"])
    if r["kind"] == "min_cf_y":
        return exp, "min CF(y)"
    return exp, f"L={r['L']}" if exp.startswith("1") else f"eps={r['eps']:.0e}"


def summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per experiment and ``L`` (or ``eps``): the number of seeds, the median, smallest and largest over the
    seeds of the largest Weyl sum over ``W(metric_L)``, the L2-star, the occupancy and the smallest edge share
    (:data:`SUMMARY_KEYS`), the median largest CF(y), whether every seed's limits hold to 1e-6 and its predicted
    ``y`` equals the simulation from rest to 1e-9, and the median design seconds."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(_group_key(r), []).append(r)
    out = []
    for (exp, what), rs in groups.items():
        e = {"experiment": exp, "case": what, "seeds": [r["seed"] for r in rs], "n": len(rs),
             "two_sided": rs[0].get("two_sided"), "limits": rs[0]["limits"], "box": rs[0]["box"],
             "all_ok": all(r["ok"] for r in rs), "limits_hold": all(r["limits_hold"] for r in rs),
             "largest_limit_margin": max(max(r["limit_margin"].values()) for r in rs),
             "model_equals_simulation": max(r["model_equals_simulation"] for r in rs),
             "median_max_cf_y": float(np.median([max(r["cf_y"]) for r in rs])),
             "median_seconds": float(np.median([r["design_seconds"] for r in rs]))}
        for k in (*SUMMARY_KEYS, *EXTRA_KEYS):
            if k in SUMMARY_KEYS or all(k in r["uniformity"] for r in rs):
                v = [float(r["uniformity"][k]) for r in rs]
                e[k] = {"median": float(np.median(v)), "min": min(v), "max": max(v)}
        e["l2_star_uniform_rms"] = uniform_expectations(int(rs[0]["uniformity"]["N"]), 2)["l2_star_rms"]
        own = [r["largest_weyl_sum_own_L"] for r in rs if r["largest_weyl_sum_own_L"] is not None]
        e["largest_weyl_sum_own_L"] = float(np.median(own)) if own else None
        out.append(e)
    return out


def acceptance(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The claims, measured over the seeds: Experiment 1 (two-sided) medians of the largest Weyl sum and the
    L2-star falling from the smallest to the largest ``L``; the same for the one-sided print and Chapter 2's
    limits; every limit holding to 1e-6 and every predicted ``y`` equal to the simulation from rest to 1e-9;
    the largest ``L`` against min CF(y) on every metric (medians)."""
    summ = {(e["experiment"], e["case"]): e for e in summary(rows)}
    out: dict[str, Any] = {"seeds": sorted({r["seed"] for r in rows}),
                           "limits_hold": all(r["limits_hold"] for r in rows),
                           "largest_limit_margin": max((max(r["limit_margin"].values()) for r in rows), default=None),
                           "model_equals_simulation": max((r["model_equals_simulation"] for r in rows), default=None)}
    out["model_equals_simulation_1e-9"] = bool(out["model_equals_simulation"] is not None
                                               and out["model_equals_simulation"] <= 1e-9)
    cmp_ = summ.get(("comparison", "min CF(y)"))
    for key, exp in (("", "1"), ("one_sided_", "1-one-sided"), ("ch2_", "1-ch2-limits")):
        e1 = sorted((e for (x, _), e in summ.items() if x == exp), key=lambda e: int(e["case"][2:]))
        if len(e1) >= 2:
            a, b = e1[0], e1[-1]
            out[f"{key}exp1_falls"] = {k: {"from": a[k]["median"], "to": b[k]["median"],
                                           "falls": b[k]["median"] < a[k]["median"]}
                                       for k in ("largest_weyl_sum", "l2_star")}
            out[f"{key}exp1_falls"].update({"from_case": a["case"], "to_case": b["case"], "seeds": b["n"],
                                            "l2_star_uniform_rms": b["l2_star_uniform_rms"]})
            out[f"{key}exp1_extra"] = {k: {"from": a[k]["median"], "to": b[k]["median"],
                                           "falls": b[k]["median"] < a[k]["median"]}
                                       for k in EXTRA_KEYS if k in a and k in b}
        if e1 and cmp_ is not None and key != "ch2_":
            w = e1[-1]
            out[f"{key}weyl_case"] = w["case"]
            out[f"{key}weyl_beats_min_cf_y"] = {
                "largest_weyl_sum": w["largest_weyl_sum"]["median"] < cmp_["largest_weyl_sum"]["median"],
                "l2_star": w["l2_star"]["median"] < cmp_["l2_star"]["median"],
                "occupancy": w["occupancy"]["median"] > cmp_["occupancy"]["median"]}
    return out


def report_markdown(rows: list[dict[str, Any]], fronts: dict[int, list[dict[str, Any]]] | None = None) -> str:
    """The Markdown report: settings, the slip, the medians over the seeds (:func:`summary`), the claims
    (:func:`acceptance`), one line per design, and the Pareto sweeps (``fronts`` per seed,
    :func:`pareto_sweep`) when given."""
    lines = ["# Weyl-discrepancy designs on Model0 (Chapter 5, Section 3.3)", ""]
    if rows:
        d = rows[0]["design"]
        lim = d["limits"]
        lines += [f"- Plant {d['plant']}, T = {d['T']} min, Ns = {d['Ns']}, ns = {d['ns']} groups ({d['n_lines']} "
                  f"lines, harmonics {d['harmonics'][0]}..{d['harmonics'][-1]}), each line's amplitude in "
                  f"[0, {d['amplitude']:g}], two cycles from rest, second cycle scored; one design per seed, seeds "
                  f"{d.get('seeds')}.",
                  f"- Box C_y = {d['box_C_y']:g}; limits |u| <= {lim['max_abs_u']:g}, |du| <= {lim['max_du']:g}, "
                  f"|y| <= {lim['max_abs_y']:g}, |dy| <= {lim['max_dy']:g} ({d['limits_source']}). Sensitivity "
                  "`exp1ch2_*`: Chapter 2's printed limits |du|, |y|, |dy| <= 0.5, no |u| limit, box C_y = 0.5.",
                  f"- Weyl form: {d['weyl_form']}. Metrics: largest abs S(l) over W({d['metric_L']}) (normalised), "
                  f"L2-star (Warnock), occupancy of a {d['cells']}x{d['cells']} grid, smallest share of points "
                  "within 10 % of an edge (a uniform set: 0.1).", "",
                  "**The one-sided rows of (5.21) are a slip in the print.** They come from (5.7)-(5.8), whose "
                  "limits are 0; the text says the optimiser \"minimizes the sum\" and that finite data can only "
                  "make \"this sum small enough\": a size, not a sign. Weyl's criterion (5.6), Erdos-Turan-Koksma "
                  "and Koksma-Hlawka read the data only through abs S(l). With W symmetric and S(-l) the conjugate "
                  "of S(l), the printed sine rows are two-sided in effect, but the cosine rows bound only from "
                  "above, so a cosine sum near -N passes every row. The designs below are two-sided; the print is "
                  "the labelled sensitivity run `exp1os_*`.", ""]
    summ = summary(rows)
    if summ:
        header = ["experiment", "case", "seeds", "two-sided", "median max abs S (min..max)",
                  "median L2-star (min..max)", "median occupancy", "median min edge share", "median max CF(y)",
                  "limits hold (1e-6)", "max abs(model - simulation)", "median seconds"]
        body = [[e["experiment"], e["case"], e["n"], e["two_sided"],
                 f"{e['largest_weyl_sum']['median']:.4f} ({e['largest_weyl_sum']['min']:.4f}.."
                 f"{e['largest_weyl_sum']['max']:.4f})",
                 f"{e['l2_star']['median']:.4f} ({e['l2_star']['min']:.4f}..{e['l2_star']['max']:.4f})",
                 e["occupancy"]["median"], e["min_edge_share"]["median"], e["median_max_cf_y"], e["limits_hold"],
                 e["model_equals_simulation"], e["median_seconds"]] for e in summ]
        lines += ["## Medians over the seeds", "", markdown_table(header, body), ""]
        if all(k in e for e in summ for k in EXTRA_KEYS):
            header = ["experiment", "case", "seeds", "median L2-star, own box", "median max abs S on W(2)",
                      "median wrap-around L2", "median share of WD^2 on W(2)", "L2-star of uniform random points (rms)"]
            body = [[e["experiment"], e["case"], e["n"],
                     *[f"{e[k]['median']:.4f} ({e[k]['min']:.4f}..{e[k]['max']:.4f})" for k in EXTRA_KEYS],
                     e["l2_star_uniform_rms"]] for e in summ]
            lines += ["### Extra metrics (not the acceptance's): what explains the L2-star", "",
                      "The L2-star in each design's own bounding box; the largest abs S(l) over W(2), the lowest "
                      "frequencies; the wrap-around L2 discrepancy WD, whose square is the sum of w(l) abs S(l)^2 "
                      "with w(l) falling as 1 / l_c^2, and the share of WD^2 that W(2) carries; the root of the "
                      "expected squared L2-star of as many independent uniform points, (2^-2 - 3^-2) / N.", "",
                      markdown_table(header, body), ""]
    acc = acceptance(rows) if rows else {}
    if acc:
        lines += ["## Claims", "",
                  f"- Every limit holds to 1e-6 on the simulated second cycle: {acc['limits_hold']} (largest excess "
                  f"{acc['largest_limit_margin']:.3g}); the predicted y equals the simulation from rest to 1e-9: "
                  f"{acc['model_equals_simulation_1e-9']} (largest difference {acc['model_equals_simulation']:.3g})."]
        for key, what in (("", "Experiment 1 (two-sided)"), ("one_sided_", "Experiment 1, one-sided print"),
                          ("ch2_", "Experiment 1, Chapter 2's limits")):
            e = acc.get(f"{key}exp1_falls")
            if e:
                lines.append(f"- {what}, {e['from_case']} -> {e['to_case']} ({e['seeds']} seeds, medians): largest "
                             f"Weyl sum {e['largest_weyl_sum']['from']:.4f} -> {e['largest_weyl_sum']['to']:.4f} "
                             f"(falls: {e['largest_weyl_sum']['falls']}), L2-star {e['l2_star']['from']:.4f} -> "
                             f"{e['l2_star']['to']:.4f} (falls: {e['l2_star']['falls']}; uniform random points: "
                             f"{e['l2_star_uniform_rms']:.4f} rms).")
                if not key:
                    both = e["largest_weyl_sum"]["falls"] and e["l2_star"]["falls"]
                    fails = [k for k in ("largest_weyl_sum", "l2_star") if not e[k]["falls"]]
                    lines.append(f"  - Acceptance (\"the largest Weyl sum and the L2-star discrepancy fall from "
                                 f"{e['from_case']} to {e['to_case']}\", medians): "
                                 f"**{'holds' if both else 'does not hold'}**"
                                 + ("" if both else f" ({' and '.join(fails)} does not fall)") + ".")
                x = acc.get(f"{key}exp1_extra") or {}
                if x:
                    lines.append("  - Extra (not the acceptance): " + "; ".join(
                        f"{k} {v['from']:.4f} -> {v['to']:.4f} (falls: {v['falls']})" for k, v in x.items()) + ".")
            w = acc.get(f"{key}weyl_beats_min_cf_y")
            if w:
                lines.append(f"- {what}, {acc[key + 'weyl_case']} against min CF(y) (medians): lower largest Weyl "
                             f"sum {w['largest_weyl_sum']}, lower L2-star {w['l2_star']}, higher occupancy "
                             f"{w['occupancy']}.")
        lines.append("")
    header = ["case", "seed", "L", "eps", "two-sided", "CF(y) bound", "objective", "max abs S, own L",
              "max abs S, metric L", "max abs S, W(2)", "L2-star", "L2-star, own box", "wrap-around L2",
              "occupancy", "min edge share", "max CF(y)", "max CF(u)", "limits hold", "status", "iterations",
              "seconds"]
    body = []
    for r in rows:
        u = r["uniformity"]
        body.append([r["case"], r["seed"], r["L"], r["eps"], r.get("two_sided"), r["max_cf_y"], r["objective"],
                     r["largest_weyl_sum_own_L"], u["largest_weyl_sum"], u.get("largest_weyl_sum_W2"), u["l2_star"],
                     u.get("own_box_l2_star"), u.get("wraparound_l2"), u["occupancy"], u["min_edge_share"],
                     max(r["cf_y"]), max(r["cf_u"]), r["limits_hold"], r["status"], r["iterations"],
                     r["design_seconds"]])
    lines += ["## Every design", "", markdown_table(header, body), ""]
    if fronts:
        lines += pareto_summary_markdown(pareto_summary(fronts))
        first = next(iter(fronts.values()))
        lines += pareto_markdown(first)
    return "\n".join(lines)


def pareto_summary(fronts: dict[int, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per bound of the Pareto sweeps over the seeds: the seeds, the median objective ``t``, largest Weyl sum
    (own ``L`` and metric ``L``), L2-star, max CF(y) and CF(u), and whether every seed's point is ``ok``, holds
    its bound and limits, and how many kept their start."""
    if not fronts:
        return []
    by: dict[Any, list[dict[str, Any]]] = {}
    for front in fronts.values():
        for r in front:
            by.setdefault(r["bound"], []).append(r)
    out = []
    for b, rs in by.items():
        out.append({"bound": b, "seeds": len(rs), "median_objective": float(np.median([r["objective"] for r in rs])),
                    "median_largest_weyl_sum_own_L": float(np.median([r["largest_weyl_sum_own_L"] for r in rs])),
                    "median_largest_weyl_sum": float(np.median([r["uniformity"]["largest_weyl_sum"] for r in rs])),
                    "median_l2_star": float(np.median([r["uniformity"]["l2_star"] for r in rs])),
                    "median_max_cf_y": float(np.median([r["max_cf_y"] for r in rs])),
                    "median_max_cf_u": float(np.median([r["max_cf_u"] for r in rs])),
                    "all_ok": all(r["ok"] for r in rs), "cf_holds": all(r["cf_holds"] for r in rs),
                    "limits_hold": all(r["limits_hold"] for r in rs),
                    "kept_start": sum(bool(r["kept_start"]) for r in rs), "two_sided": rs[0].get("two_sided")})
    return out


def pareto_summary_markdown(ps: list[dict[str, Any]]) -> list[str]:
    """The Markdown lines of :func:`pareto_summary`."""
    if not ps:
        return []
    form = "two-sided" if ps[0].get("two_sided") else "one-sided"
    header = ["CF bound", "seeds", "median t", "median max abs S, own L", "median max abs S, metric L",
              "median L2-star", "median max CF(y)", "median max CF(u)", "all ok", "CF holds", "limits hold",
              "kept start"]
    body = [["none" if e["bound"] is None else e["bound"], e["seeds"], e["median_objective"],
             e["median_largest_weyl_sum_own_L"], e["median_largest_weyl_sum"], e["median_l2_star"],
             e["median_max_cf_y"], e["median_max_cf_u"], e["all_ok"], e["cf_holds"], e["limits_hold"],
             e["kept_start"]] for e in ps]
    return [f"## Pareto sweeps over the seeds ({form}), medians per bound", "", markdown_table(header, body), "",
            "The table below is the first seed's sweep.", ""]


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
        The two-sided rows ``|S_cos|, |S_sin| <= t`` (default ``s.pareto_two_sided``, True; the thesis'
        one-sided print reached ``t = eps`` on Model0 from ``CF(y) <= 1.6`` on, where its front went flat).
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


def _pareto_seed(task: tuple[Settings, int]) -> list[dict[str, Any]]:
    s, seed = task
    return pareto_sweep(replace(s, seed=seed))


def pareto_fronts(s: Settings, workers: int | None = None) -> dict[int, list[dict[str, Any]]]:
    """The Pareto sweep (:func:`pareto_sweep`, ``s.pareto_cf``) of every seed of ``s.seed_list()``, the seeds mapped
    over an executor (:mod:`crident.executor`: ``workers`` local processes, default ``s.sweep_workers``; 1 runs
    them in this process), in seed order: the same numbers for any worker count (each sweep carries its seed).

    Returns
    -------
    dict
        ``{seed: front}``, each front as :func:`pareto_sweep` returns it.
    """
    n = s.sweep_workers if workers is None else workers
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise InputError(f"workers (processes for the Pareto sweeps) must be an integer >= 1, got {n!r}")
    seeds = s.seed_list()
    ex = Serial() if n == 1 else LocalPool(min(n, len(seeds)))
    with ex:
        got = ex.map(_pareto_seed, [(s, seed) for seed in seeds], desc="pareto sweeps")
    return dict(zip(seeds, got, strict=True))


def _pareto_row(s: Settings, bound: float | None, sig: str, L: int, res: solvers.Result, kept: bool,
                solver_status: str, warm: bool, secs: float) -> dict[str, Any]:
    u, y = second_cycle(res, s)
    viol = limit_margin(s, u, s.limits())
    cf_u, cf_y = _cf(u), _cf(y)
    bounded = ([*cf_u] if sig in ("u", "both") else []) + ([*cf_y] if sig in ("y", "both") else [])
    x = np.clip(to_unit_box(y, s.box), 0.0, 1.0)
    return {"bound": bound, "signal": sig, "L": L, "seed": s.seed, "cf_u": cf_u, "cf_y": cf_y, "max_cf_u": max(cf_u),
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
    paths = {"json": write_json(folder / "pareto.json", {"design": design_info(s), "points": front}),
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
