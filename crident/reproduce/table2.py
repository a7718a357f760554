"""Table 2 of the thesis: open-loop plant-friendly designs for Model0 (Section 8.4 of Chapter 2).

Model0 (2.46), ``P(s) = [[87.8, -86.4], [108.2, -109.6]] / (75 s + 1)``, T = 15 min, Ns = 210,
``ns = na = 26`` (guideline (2.42)-(2.45) with tau = 75, alpha = 7.5, beta = 3.33), four cases:

1. min CF(u), standard zippered spectrum;
2. min CF(u), modified zippered spectrum;
3. min CF(y), modified zippered, ``|du|, |y|, |dy| <= 0.5``;
4. min max(CF(u), CF(y)), modified zippered, same limits.

Design choices, each a reading of the thesis text:

* Secondary band: "all harmonics in the secondary band possess Fourier coefficient values that are
  10% of those of the primary".  The Fourier coefficient is ``alpha_i`` of (2.8), so the secondary
  *amplitude* ratio is ``sqrt(0.1)`` (``coefficient="power"``).  With the amplitude reading (ratio 0.1)
  the best min CF(u) of case 1 is 1.20 against the table's 1.13; with the power reading it is 1.11.
* Modified zippered: correlated lines every third grid line (m = 2), ``gamma = 64.5`` with direction
  [1 1] (2.79), the (m+1)-groups continued through the secondary band (the secondary correlated lines
  gamma-adjusted too).  This reproduces case 2's input span and move size (0.372 and 0.745 in the
  table; 0.371 and 0.742 here) where uncorrelated-only secondary lines make case 3 infeasible.
* Power: the uncorrelated lines have the same amplitude in all four cases (Figure 28: "the levels of
  power densities for uncorrelated harmonics in both standard and modified zippered spectra are
  scaled to be identical"), chosen so that the modified zippered input has the rms of case 3 in the
  table (``max|u1| / CF(u1) = 0.985599 / 3.018388 = 0.3265``).  The thesis does not state its scale;
  this is the one design input read off the table.  It gives case 1 an input rms of 0.00626 (table:
  0.00625).
* y is the exact periodic steady state of the sampled plant (the table's y, for the same u, comes out
  about 6% smaller in rms: the thesis likely simulated from rest).

Cases 3 and 4 stay above the table (1.346 against 1.2218, 1.478 against 1.4237).  What was
tried, each computed, none reaching the table (`benchmarks/table2_readings.py` recomputes the
limit-free ones):

* min CF(y) without any limit, Pólya on the stacked outputs: 600 seeded starts give 1.3314 at best
  (median 1.359); a single output alone reaches 1.136, so the two outputs' coupling (the correlated
  lines drive y1 and y2 with opposite signs) is what bounds the joint problem;
* secondary amplitudes free in [0, nominal] (correlated secondary lines kept): 1.342; secondary lines
  split into free per-channel lines (2.121): 1.255, but with a y rms 3.7 times the table's;
* y simulated from rest over one period instead of the periodic steady state: 1.362;
* a spectrum fitted to the table's own u and y powers (correlated ratio 60.5, secondary amplitude
  ratio 0.51): 1.327; gamma from 1 to 120: 1.29-1.37 (1.19 only at gamma = 300);
* case 4 with the y limits relaxed by the 1.2 % that the table's y rms is below ours: 1.487; the Pólya
  lp continuation with Ipopt subproblems (``polya-ipopt``) from the best relaxed starts: 1.493-1.497;
  a homotopy on the limits (x1.3, 1.15, 1.05, 1): 1.49-1.61 (these three were measured before
  ``solve(x0=...)`` completed the lifted samples from the given phases; that fix alone took the
  reproduction from 1.4897 to 1.4784);
* case 4, measured again through :mod:`crident.solvers.strategies` after that fix: the homotopy on the
  limits (``strategies.continuation``, factors 1.3, 1.15, 1.05, 1, Ipopt) from each of the 5 best of the
  200 relaxed designs (limit-free 1.4004-1.4042): 1.4881, 1.4967, 1.4999, 1.5142, 1.5471 (about 50 s
  each on a loaded 2-core machine), none below the reproduction's 1.4784.

The constrained cases run through :func:`crident.solvers.strategies.relaxed_then_constrained`
(relaxed Pólya starts, then ``polya-ipopt`` from the 10 best relaxed designs); since ``polya-ipopt`` takes its
lp reference level from each start (not from the first start it saw on the formulation), case 3 gives 1.3457
and case 4 1.4784, both from ``polya-ipopt``.  Ipopt from the same relaxed designs (1.3465 and 1.5025) and 10
random Ipopt starts (case 4: 1.4996) never won and took most of the run's time, so they are off by default
(``relaxed_keep = ipopt_starts = 0``; ``--starts N`` turns the random starts back on).  The starts of a case
run on the executor of ``crident reproduce table2 --workers N`` (:func:`crident.executor.using`), with the
same numbers, and the progress bar counts them (:func:`case_starts`).

The reproduction reports the lowest limit-free objective of its relaxed starts beside each
constrained case, so the gap is measured on every run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import formulations as F
from crident import interrupt, solvers
from crident.errors import require_choice
from crident.executor import current
from crident.plants import model0
from crident.reproduce.common import (
    interrupted_table,
    markdown_table,
    plot_state_space,
    progress_bar,
    write_signals_csv,
    write_table,
)
from crident.reproduce.paper import table
from crident.signals import layouts
from crident.signals.layout import Layout
from crident.signals.plots import signals_figure
from crident.solvers import strategies

T = 15.0
NS = 210
NS_LINES = 26
NA_LINES = 26
GAMMA = 64.5
SECONDARY = 0.1
LIMIT = 0.5
RMS_U_MODIFIED = 0.985599 / 3.018388  # Table 2, case 3: max|u1| / CF(u1)

CASES = ("case1", "case2", "case3", "case4")
TITLES = {
    "case1": "min CF(u), standard zippered",
    "case2": "min CF(u), modified zippered",
    "case3": "min CF(y), modified zippered",
    "case4": "min max(CF(u), CF(y)), modified zippered",
}


def case_layouts() -> tuple[Layout, Layout]:
    """The standard and the modified zippered layouts of the cases (``Ns = 210``, 26 + 26 lines, ``gamma = 64.5``,
    secondary band 0.1), scaled together so that the modified layout's ``u1`` has Table 2's case 3 rms."""
    mod = layouts.modified_zippered(2, NS, T, NS_LINES, na=NA_LINES, gamma=GAMMA, direction=[1.0, 1.0],
                                    hf=SECONDARY, coefficient="power", secondary="modified")
    std = layouts.zippered(2, NS, T, NS_LINES, na=NA_LINES, hf=SECONDARY, coefficient="power")
    u = mod.synthesize(np.zeros(mod.n_lines))
    scale = RMS_U_MODIFIED / float(np.sqrt(np.mean(u[:, 0] ** 2)))
    return std.scaled(scale), mod.scaled(scale)


def formulation(case: str) -> F.Formulation:
    """The formulation of one case (``"case1"`` .. ``"case4"``)."""
    require_choice("case", case, CASES)
    std, mod = case_layouts()
    P = model0()
    lim = {"max_du": LIMIT, "max_abs_y": LIMIT, "max_dy": LIMIT}
    if case == "case1":
        return F.Formulation(F.Multisine(std), [F.LinearSteadyState(P)], F.CrestFactor(("u",), aggregate="sum"),
                             name="min CF(u)")
    if case == "case2":
        return F.Formulation(F.Multisine(mod), [F.LinearSteadyState(P)], F.CrestFactor(("u",)), name="min CF(u)")
    if case == "case3":
        return F.min_cf_y(mod, P, lift=True, **lim)
    return F.min_max_cf(mod, P, lift=True, **lim)


@dataclass
class Settings:
    """How hard to search.

    Attributes
    ----------
    polya_starts : int
        Seeded random starts of the Pólya driver for the unconstrained cases 1 and 2 (the best is
        then polished by Ipopt).  A start costs about 30 ms; 300 starts beat the table's CFs in
        both cases, 30 did not.
    ipopt_starts : int
        Seeded random Ipopt starts for the constrained cases 3 and 4 (besides the relaxed ones; default 0:
        they never won).
    relaxed_starts, relaxed_keep : int
        Cases 3 and 4: Pólya starts on the model without its limits (min CF(y) or min max CF of the
        stacked outputs, cheap), of which the ``relaxed_keep`` best start Ipopt on the full model (default 0:
        Ipopt from them never beat ``polya-ipopt`` from the same designs).
        The lowest relaxed objective is reported too: no design with the limits can go below it
        (up to the search being heuristic).
    polya_ipopt_keep : int
        Cases 3 and 4: of those best relaxed starts, how many also start the constrained Pólya
        continuation (``polya-ipopt``, about 5 s each), which from the same start often ends lower
        than Ipopt alone (the full run's best designs of cases 3 and 4 both come from it).
    seed : int
        Seed of all starts.
    cases : tuple of str
        Which cases to run.
    ipopt_options : dict
        Extra options of the Ipopt backend for cases 3 and 4 (its defaults use the adaptive barrier
        update, which there was both faster, 10 s against 26 s for five starts, and better, 1.365
        against 1.391, than the monotone one).  The polish of cases 1 and 2 uses
        :data:`crident.solvers.WARM_START_OPTIONS`.
    polish : bool
        Cases 1 and 2: polish the best Pólya design with Ipopt.
    workers : int
        Process-pool size of the multistarts (1: in this process, or on the executor of a
        :func:`crident.executor.using` block, which ``crident reproduce table2 --workers N`` opens; the result does
        not depend on it).
    """

    polya_starts: int = 300
    ipopt_starts: int = 0
    relaxed_starts: int = 200
    relaxed_keep: int = 0
    polya_ipopt_keep: int = 10
    seed: int = 0
    cases: tuple[str, ...] = CASES
    ipopt_options: dict[str, Any] = field(default_factory=dict)
    polish: bool = True
    workers: int = 1

    @classmethod
    def quick(cls) -> Settings:
        """A mode for tests and a first look: a few starts, no Ipopt polish of the Pólya designs, and the full mode's
        constrained stage (``polya-ipopt`` from the best relaxed design; no plain Ipopt start from it, which the full
        mode does not run either and which lost to ``polya-ipopt`` in cases 3 and 4)."""
        return cls(polya_starts=4, ipopt_starts=0, relaxed_starts=8, relaxed_keep=0, polya_ipopt_keep=1, polish=False)

    def set_starts(self, n: int) -> None:
        """Use ``n`` starts for every case (Pólya, relaxed Pólya and random Ipopt starts alike)."""
        self.polya_starts = self.ipopt_starts = self.relaxed_starts = int(n)


def solve_case(case: str, settings: Settings | None = None) -> solvers.Result:
    """Solve one case: Pólya multistart + Ipopt polish (cases 1, 2); relaxed Pólya starts + Ipopt (3, 4)."""
    return _solve_case(case, settings or Settings())[0]


def case_starts(case: str, s: Settings) -> int:
    """The starts (and single solves) of one case: what the ``reproduce table2`` bar counts.  Cases 1 and 2: the
    Pólya starts, the verification and the polish; cases 3 and 4: the relaxed starts, the constrained starts from
    the best relaxed designs (Ipopt and ``polya-ipopt``) and the random Ipopt starts."""
    if case in ("case1", "case2"):
        return s.polya_starts + 1 + int(s.polish)
    keep = max(s.relaxed_keep, s.polya_ipopt_keep, 1)
    return (s.relaxed_starts + min(s.relaxed_keep, keep, s.relaxed_starts)
            + min(s.polya_ipopt_keep, keep, s.relaxed_starts) + s.ipopt_starts)


def _executor(s: Settings) -> Any:
    """The multistarts' executor: the ambient one (:func:`crident.executor.current`) unless ``s.workers > 1``."""
    return current() if getattr(s, "workers", 1) == 1 else None  # table1 passes its own settings


def _solve_case(case: str, s: Settings, bar: Any = None) -> tuple[solvers.Result, float | None]:
    """The case's result and, for the constrained cases, the lowest objective found without limits (``bar``: a
    progress bar advanced by one per start, :func:`case_starts` in all)."""
    f = formulation(case)
    if case in ("case1", "case2"):
        return polya_then_polish(f, s, bar), None
    res = relaxed_then_constrained(f, s, bar)
    relaxed = res.history[0] if res.history and res.history[0].get("stage") == "relaxed" else None
    return res, (float(relaxed["objective"]) if relaxed is not None else None)


def relaxed_starts(f: F.Formulation, s: Settings) -> list[dict[str, np.ndarray]]:
    """The start points of the relaxed stage: start ``i`` is the one-start point of the seed
    ``SeedSequence(s.seed).spawn(s.relaxed_starts)[i].generate_state(1)[0]`` (the reproduction's own
    seeding, kept so that its published numbers reproduce)."""
    relaxed = strategies.without_limits(f)
    out = []
    for ss in np.random.SeedSequence(s.seed).spawn(s.relaxed_starts):
        seed = int(ss.generate_state(1)[0])
        out.append(relaxed.initial_point(np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])))
    return out


def relaxed_candidates(f: F.Formulation, s: Settings) -> list[tuple[float, np.ndarray]]:
    """Pólya on ``f`` without its limits from the ``s.relaxed_starts`` points of :func:`relaxed_starts`:
    ``(objective, phases)`` sorted by objective.  The lowest objective is what the design reaches with
    no limit at all (a heuristic lower bound of the constrained problem: limits can only raise the
    optimum)."""
    starts = relaxed_starts(f, s)
    r = strategies.multistart(strategies.without_limits(f), "polya", starts=len(starts), seed=s.seed, x0=starts,
                              keep=len(starts), workers=s.workers, executor=_executor(s))
    return [(obj, vals[f"{f.signal.name}.phase"]) for obj, vals in r.alternatives]


def relaxed_then_constrained(f: F.Formulation, s: Settings, bar: Any = None) -> solvers.Result:
    """Constrained cases, through :func:`crident.solvers.strategies.relaxed_then_constrained`: Pólya on
    the model without its limits from the points of :func:`relaxed_starts`; Ipopt on the full model from
    the ``relaxed_keep`` best relaxed designs and ``polya-ipopt`` from the ``polya_ipopt_keep`` best, and
    ``ipopt_starts`` random Ipopt starts; the feasible design of lowest objective wins (the least
    infeasible one if none is feasible).  ``history[0]`` of the result is the relaxed stage."""
    keep = max(s.relaxed_keep, s.polya_ipopt_keep, 1)
    return strategies.relaxed_then_constrained(
        f, relaxed_solver="polya", relaxed_starts=s.relaxed_starts, keep=keep,
        solvers=(("ipopt", s.relaxed_keep), ("polya-ipopt", s.polya_ipopt_keep)),
        random_starts=s.ipopt_starts, seed=s.seed, options=s.ipopt_options, relaxed_x0=relaxed_starts(f, s),
        workers=s.workers, executor=_executor(s), progress=bar if bar is not None else False)


def polya_then_polish(f: F.Formulation, s: Settings, bar: Any = None) -> solvers.Result:
    """Best Pólya phases over the ``s.polya_starts`` seeded starts (per independent channel group), verified
    through the registry; then, with ``s.polish``, an Ipopt solve of the exact epigraph model from there, kept
    only if it is feasible and better (:func:`crident.solvers.strategies.polya_then_polish`)."""
    return strategies.polya_then_polish(f, starts=s.polya_starts, seed=s.seed, polish=s.polish,
                                        progress=bar if bar is not None else False, executor=_executor(s))


def paper_rows() -> dict[str, dict[str, dict[str, float]]]:
    """Table 2 of the thesis by case and signal."""
    rows = table("table2_model0_open_loop")["rows"]
    return {c: {k: v for k, v in r.items() if k in ("u1", "u2", "y1", "y2")} for c, r in zip(CASES, rows, strict=True)}


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the cases and write ``table2.json``, ``table2.md``, ``table2/<case>/signals.csv`` and figures.

    Returns the JSON rows (one per case).

    Raises
    ------
    crident.interrupt.Interrupted
        On Ctrl-C: the cases completed before it are written (their files, and ``table2.json`` /
        ``table2.md`` with every row ``"partial": true``); ``partial`` holds their rows (``None`` if none).
    """
    s = settings or Settings()
    out = Path(out_dir)
    paper = paper_rows()
    rows: list[dict[str, Any]] = []
    ys: dict[str, np.ndarray] = {}
    total = sum(case_starts(c, s) for c in s.cases)  # the bar counts starts (tqdm: the time left), not cases
    with progress_bar(progress, total, "table2", unit="start") as bar, interrupt.activity("table2"):
        try:
            for case in s.cases:
                with interrupt.activity(f"table2 {case}"):
                    t0 = time.perf_counter()
                    res, unconstrained = _solve_case(case, s, bar)
                    secs = time.perf_counter() - t0
                    with interrupt.deferred(f"writing table2 {case}"):  # the case's files and its row, or none
                        rows.append(_case_row(case, s, out, paper, ys, res, unconstrained, secs))
        except interrupt.Interrupted as exc:
            raise interrupted_table(exc, out, "table2", rows, report_markdown) from None
    plot_state_space(out / "table2" / "state_space.png", ys, title="Output state space (Figure 29)")
    write_table(out, "table2", rows, report_markdown)
    return rows


def _case_row(case: str, s: Settings, out: Path, paper: dict[str, Any], ys: dict[str, np.ndarray],
              res: solvers.Result, unconstrained: float | None, secs: float) -> dict[str, Any]:
    """Write the case's ``signals.csv`` and figure; returns its JSON row."""
    csv = write_signals_csv(out / "table2" / case / "signals.csv", T, res.signals)
    plot_signals(out / "table2" / case / "signals.png", T, res.signals, title=f"Table 2 {case}: {TITLES[case]}")
    ys[f"{case}: {TITLES[case]}"] = res.signals["y"]
    f = res.formulation
    if f is None:
        raise RuntimeError(f"table2 {case}: the result carries no formulation")  # internal
    return {
        "case": case,
        "title": TITLES[case],
        "design": {"plant": "model0 (2.46)", "T": T, "Ns": NS, "ns": NS_LINES, "na": NA_LINES,
                   "gamma": GAMMA if case != "case1" else None, "secondary_coefficient": SECONDARY,
                   "layout": f.signal.layout.kind, "n_lines": f.signal.layout.n_lines},  # type: ignore[attr-defined]
        "constraints": ({"max_du": LIMIT, "max_abs_y": LIMIT, "max_dy": LIMIT}
                        if case in ("case3", "case4") else None),
        "solver": res.solver,
        "status": res.status,
        "feasible": res.feasible,
        "max_residual": res.max_residual,
        "objective": res.objective,
        "objective_without_limits": unconstrained,
        "relaxed_starts": s.relaxed_starts if unconstrained is not None else None,
        "solve_seconds": secs,
        "starts": res.starts,
        "metrics": {k: {m: v[m] for m in ("CF", "PIPS", "max_dx", "max", "min")} for k, v in res.metrics.items()},
        "paper": paper[case],
        "signals": str(csv.relative_to(out)),
    }


def plot_signals(path: str | Path | None, T: float, signals: dict[str, np.ndarray], title: str = "", *,
                 axes: Any = None) -> Any:
    """The figure of one case (:func:`signals_figure`), as a PNG at ``path`` when given.

    Parameters
    ----------
    path : str or path-like or None
        Write the figure there (PNG, 90 dpi); ``None`` writes nothing (and must be ``None`` with ``axes``).
    T : float
        Sampling time, minutes.
    signals : dict of str to ndarray
        One period of every signal, arrays ``(Ns, channels)``.
    title : str, optional
    axes : sequence of matplotlib Axes, length 2 len(signals), optional
        Draw into these: no figure is created and no file written.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from crident._figures import finish, panels

    if axes is not None:
        panels("axes", axes, len(signals), 2, figsize=(1, 1), path=path, what="per signal, one cycle and its spectrum")
    return finish(signals_figure(T, signals, title, axes=axes), axes is None, path, dpi=90)


def _paper_objective(row: dict[str, Any]) -> float:
    """The thesis' value of the case's objective (max CF over the objective's signals)."""
    keys = {"case1": ("u1", "u2"), "case2": ("u1", "u2"), "case3": ("y1", "y2")}.get(row["case"],
                                                                                   ("u1", "u2", "y1", "y2"))
    return max(row["paper"][k]["CF"] for k in keys)


def _bound_lines(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for r in rows:
        b = r.get("objective_without_limits")
        if b is None:
            continue
        p = _paper_objective(r)
        verdict = ("the thesis' value lies below what this design reaches with no limit at all"
                   if p < b else "the thesis' value is above it")
        out.append(f"- {r['case']}: objective {r['objective']:.4f} with the limits; lowest without any limit over "
                   f"{r['relaxed_starts']} Pólya starts {b:.4f}; thesis {p:.4f} ({verdict}).")
    return [*out, ""] if out else []


def report_markdown(rows: list[dict[str, Any]]) -> str:
    """Markdown table of our metrics beside the paper's, per case and signal."""
    header = ["case", "signal", "CF", "CF paper", "CF/paper", "PIPS", "PIPS paper", "max_dx", "max_dx paper",
              "max", "max paper", "min", "min paper"]
    body = []
    for r in rows:
        for sgl in ("u1", "u2", "y1", "y2"):
            m, p = r["metrics"][sgl], r["paper"][sgl]
            body.append([r["case"], sgl, m["CF"], p["CF"], m["CF"] / p["CF"], m["PIPS"], p["PIPS"], m["max_dx"],
                         p["max_dx"], m["max"], p["max"], m["min"], p["min"]])
    lines = ["# Table 2: Model0 open-loop designs (ours beside the thesis)", "",
             markdown_table(header, body), "",
             *_bound_lines(rows),
             "Status per case: " + ", ".join(f"{r['case']} {r['status']} (feasible={r['feasible']}, "
                                            f"max residual {r['max_residual']:.2e}, {r['solve_seconds']:.1f} s)"
                                            for r in rows), ""]
    return "\n".join(lines)
