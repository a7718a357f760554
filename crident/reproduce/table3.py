"""Table 3 of the thesis: a closed-loop plant-friendly design for Model0 (Section 8.4.3 of Chapter 2).

Model0 (2.46) under the decentralised PI controller with the steady-state decoupler of (2.132)
(``lambda = 25``, ``tau1 = tau2 = 75``, ``T = 15`` min); the multisine is the reference ``r`` of the loop
((2.130)-(2.131), :class:`crident.formulations.ClosedLoop`), and ``u`` and ``y`` are the loop's periodic
steady state.  Objective ``min max CF(u, y)``; limits ``|u|, |du|, |y|, |dy| <= 0.5`` (moves periodic,
``x(k) - x(k-1)`` with ``x(-1) = x(Ns-1)``).

Design choices, each a reading of the thesis text:

* Reference spectrum: the standard zippered spectrum of the Table 2 design (``T = 15``, ``ns = na = 26``,
  ``Ns = 210``, the constants of :mod:`crident.reproduce.table2`), primary lines ``1 .. 52`` (26 per
  channel, interleaved).
* Snow ("allowing snow effect on the reference at high frequencies", Figure 33): the secondary band
  beyond the primary bandwidth, lines ``53 .. 104`` (26 per channel, channel 1 on the odd, channel 2 on
  the even bins, 0.106 to 0.207 rad/min), are snow lines whose amplitudes are decision variables, each
  in ``[0, SNOW_HIGH] x`` the primary amplitude (:data:`SNOW`, the zippered layout's ``snow`` bounds).
  Their phases are free too.  ``SNOW = (0, 3)``: a snow line may be up to three times as strong as a
  primary line.  The start draws every snow scale uniformly in these bounds (the ``Multisine``'s
  initialiser of its free scales, through :func:`crident.solvers.strategies.start_points`; seed 0: 0.11 to
  2.88, mean 1.44), like the phases; the layout's own initial scale 3 (the upper bound) is used only when
  the snow is not free.  At the optimum no snow amplitude sits at the bound (from seed 0 the largest is
  0.67 and two are 0; see ``snow_scales`` in the JSON), so the bound is not what limits the design.  It
  matters through the start: on the fully lifted model (before ``ClosedLoop(lift=True)``) seed 0 ended at
  1.410 with ``(0, 1)`` and at 1.361 with ``(0, 3)``.
* Scale: the primary amplitude is chosen so that the closed-loop ``y`` of the primary lines alone has the
  table's rms of ``y1`` (``max|y1| / CF(y1) = 0.499997 / 1.2878``, read from
  ``crident/data/thesis_tables.json``), the one design input read off the table, as Table 2 reads its
  input rms.  It then gives ``y2`` the table's rms too (0.3412 against 0.3412): the table's output power
  is that of the primary lines.  The crest factor does not depend on the scale, the limits do.
* y and u are the exact periodic steady state of the sampled loop (:class:`ClosedLoop`).

The model: the loop's per-line equations as equalities, ``u`` and ``y`` lifted by the loop
(``ClosedLoop(lift=True)`` in an unlifted formulation: the reference's and the error's samples, which no
constraint reads, are not lifted), the rms of ``u`` and ``y`` lifted by the objective
(``CrestFactor(lift_rms=True)``: the snow amplitudes make the powers variable).  One seeded Ipopt start.

Measured (seed 0, full grid): max CF(u, y) 1.3048 (thesis 1.3454, target 1.3723), CF(y1) 1.2863
(thesis 1.2878); ``|y1|`` and ``|du|`` at their limits 0.5, ``|u|`` 0.458 (thesis 0.460); the
reference peaks 2.90 / 3.40 (thesis 2.89 / 3.41); 269 Ipopt iterations in about 60 s on the shared
2-core machine (``benchmarks/results_table3.md``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import formulations as F
from crident import interrupt, solvers
from crident.errors import InputError
from crident.formulations.controllers import pi_with_decoupler
from crident.plants import model0
from crident.reproduce import table2
from crident.reproduce.common import (
    interrupted_table,
    markdown_table,
    plot_case,
    progress_bar,
    write_signals_csv,
    write_table,
)
from crident.reproduce.paper import table
from crident.signals import layouts
from crident.signals.layout import Layout
from crident.solvers import strategies

T = table2.T
NS, NS_LINES, NA_LINES = table2.NS, table2.NS_LINES, table2.NA_LINES
LIMIT = table2.LIMIT
LAMBDA, TAU = 25.0, 75.0
SNOW = (0.0, 3.0)
"""Bounds of the snow lines' amplitude scale, relative to the primary amplitude."""
QUICK = {"Ns": 70, "ns": 9, "na": 8}
"""The reduced grid of the quick mode (tests, a first look): the same loop, limits and objective on a
shorter period (``m (ns + na) = 34 <= Ns / 2``)."""
TARGET = 1.3454 * 1.02
"""The acceptance target on every CF(u, y): the thesis' max CF(u, y) + 2 %."""
CASE = "closed_loop"
TITLE = "min max CF(u, y), standard zippered reference with snow, |du, u, dy, y| <= 0.5"
SIGNALS = ("u1", "u2", "y1", "y2", "r1", "r2")


def paper_rows() -> dict[str, dict[str, float]]:
    """Table 3 of the thesis by signal (``u1`` .. ``r2``)."""
    return {r["signal"]: {k: v for k, v in r.items() if k != "signal"}
            for r in table("table3_model0_closed_loop")["rows"]}


def loop() -> tuple[Any, Any, Any]:
    """Model0 and the PI controller with steady-state decoupler of (2.132): ``(plant, controller, decoupler)``."""
    P = model0()
    C, D = pi_with_decoupler(P, lam=LAMBDA, tau=TAU, T=T)
    return P, C, D


def target_rms_y1() -> float:
    """The table's rms of ``y1``: ``max|y1| / CF(y1)``."""
    y1 = paper_rows()["y1"]
    return float(y1["max"] / y1["CF"])


def layout(quick: bool = False) -> Layout:
    """The reference layout: standard zippered, snow lines on the secondary band (bounds :data:`SNOW`),
    primary amplitude scaled so that the closed-loop ``y1`` of the primary lines has the table's rms."""
    Ns, ns, na = (QUICK["Ns"], QUICK["ns"], QUICK["na"]) if quick else (NS, NS_LINES, NA_LINES)
    P, C, D = loop()
    primary = layouts.zippered(2, Ns, T, ns, amplitude=1.0, hf=0.0, lf=0.0)
    form = F.Multisine(primary, name="r")._form
    Gu, Gy = F.ClosedLoop(P, C, D).gains(form)
    rms_y1 = float(form.mapped(Gy).fixed_rms()[0])
    return layouts.zippered(2, Ns, T, ns, na=na, snow=SNOW, amplitude=target_rms_y1() / rms_y1)


def formulation(quick: bool = False) -> F.Formulation:
    """The Table 3 model: reference phases and snow amplitudes free, the loop as equality constraints,
    ``min max CF(u, y)`` (rms lifted: :class:`CrestFactor` ``lift_rms``), the four limits 0.5."""
    P, C, D = loop()
    lim = [F.MoveLimit("u", LIMIT), F.AmplitudeLimit("u", max_abs=LIMIT), F.MoveLimit("y", LIMIT),
           F.AmplitudeLimit("y", max_abs=LIMIT)]
    return F.Formulation(blocks=[F.Multisine(layout(quick), free="phases+snow", name="r"),
                                 F.ClosedLoop(P, C, D, lift=True), F.CrestFactor(("u", "y"), lift_rms=True), *lim],
                         name="closed-loop min max(CF(u), CF(y))", lift=False)


@dataclass
class Settings:
    """How hard to search.

    Attributes
    ----------
    starts : int
        Seeded random starts (phases uniform in ``[0, 2 pi)``, snow scales uniform in :data:`SNOW`) of the
        strategy.
    strategy : {"multistart", "continuation"}
        ``multistart``: Ipopt from each start, the best verified design wins; ``continuation``: from each
        start a homotopy on the limits (:func:`crident.solvers.strategies.continuation`, factors
        ``continuation_factors``), the best wins.
    continuation_factors : tuple of float
        Limit scale factors of the homotopy, ending at 1.
    solver : str
        The backend (``"ipopt"``, ``"pyomo"``; the reduced-space ``"reduced-newton"`` and ``"reduced-al"`` take the
        model too: from seed 0 reduced-newton ends at 1.3488 in about 21 s of CPU against Ipopt's 1.3048 in
        65-76 s, and on the quick grid it ends infeasible (``benchmarks/results_reduced_blocks.md``), so Ipopt
        stays the default).
    seed : int
        Seed of the starts.
    reduced : bool
        The reduced grid :data:`QUICK` (tests, a first look; the command's ``--quick``).
    options : dict
        Extra backend options.
    workers : int
        Process-pool size of the multistart (the result does not depend on it).
    """

    starts: int = 1
    strategy: str = "multistart"
    continuation_factors: tuple[float, ...] = (1.3, 1.1, 1.0)
    solver: str = "ipopt"
    seed: int = 0
    reduced: bool = False
    options: dict[str, Any] = field(default_factory=dict)
    workers: int = 1

    @classmethod
    def quick(cls) -> Settings:
        """The quick mode: the reduced grid :data:`QUICK`, one start."""
        return cls(starts=1, reduced=True)

    def set_starts(self, n: int) -> None:
        """Use ``n`` starts."""
        self.starts = int(n)


def solve(settings: Settings | None = None) -> solvers.Result:
    """Solve the Table 3 design with the settings' strategy; the verified result."""
    s = settings or Settings()
    if s.strategy not in ("multistart", "continuation"):
        raise InputError(f"strategy must be 'multistart' or 'continuation', got {s.strategy!r}")
    f = formulation(s.reduced)
    if s.strategy == "multistart":
        return solvers.solve(f, s.solver, starts=s.starts, seed=s.seed, options=s.options or None, workers=s.workers)
    best: solvers.Result | None = None
    for x0 in strategies.start_points(f, s.starts, s.seed):
        r = strategies.continuation(f, factors=s.continuation_factors, solver=s.solver, x0=x0, seed=s.seed,
                                    options=s.options or None)
        if best is None or (r.feasible, -r.objective) > (best.feasible, -best.objective):
            best = r
    assert best is not None
    return best


def design(quick: bool = False, seed: int = 0, starts: int = 1, solver: str = "ipopt",
           strategy: str = "multistart", options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The Table 3 design as arrays, for end-use validation and scripts.

    Parameters
    ----------
    quick : bool
        The reduced grid :data:`QUICK` (``Ns = 70``) instead of the thesis' ``Ns = 210``.
    seed, starts, solver, strategy, options
        See :class:`Settings`.

    Returns
    -------
    dict
        ``r``, ``u``, ``y``: one period, shape ``(Ns, 2)`` each (reference, control, output; units of the
        plant); ``T`` (min); ``cf``: crest factor per signal channel (``"u1"`` .. ``"r2"``); ``objective``
        (max CF(u, y)); ``limit_residuals``: per limit family the largest violation (0 when it holds);
        ``status``, ``feasible``, ``ok`` (converged and verified), ``solver``, ``max_residual``;
        ``snow_scales`` (the snow lines' amplitude scales), ``snow_indices`` (their DFT bins);
        ``seconds`` (wall time of the solve); ``result`` (the :class:`crident.solvers.Result`).
    """
    s = Settings(starts=starts, strategy=strategy, solver=solver, seed=seed, reduced=quick, options=dict(options or {}))
    t0 = time.perf_counter()
    res = solve(s)
    secs = time.perf_counter() - t0
    return _design_dict(res, secs)


def _design_dict(res: solvers.Result, secs: float) -> dict[str, Any]:
    f = res.formulation
    L = f.signal.layout if f is not None and f.signal is not None else None  # type: ignore[union-attr]
    if L is None:
        L = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))  # type: ignore[union-attr]
    snow = np.asarray(L.free_mask)
    return {
        "r": np.asarray(res.signals["r"]), "u": np.asarray(res.signals["u"]), "y": np.asarray(res.signals["y"]),
        "T": T, "cf": {k: float(v["CF"]) for k, v in res.metrics.items()},
        "objective": float(res.objective),
        "limit_residuals": {k: float(v) for k, v in res.residuals.items() if k.startswith("limit_")},
        "status": res.status, "feasible": bool(res.feasible), "ok": bool(res.ok), "solver": res.solver,
        "max_residual": float(res.max_residual),
        "snow_scales": np.asarray(res.values["r.scale"], dtype=float),
        "snow_indices": np.asarray(L.indices)[snow],
        "seconds": secs, "result": res,
    }


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the design and write ``table3.json``, ``table3.md``, ``table3/closed_loop/signals.csv`` (r, u, y)
    and the figure.  Returns the JSON rows (one)."""
    s = settings or Settings()
    out = Path(out_dir)
    rows: list[dict[str, Any]] = []
    with progress_bar(progress, 1, "table3") as bar, interrupt.activity("table3"):
        try:
            t0 = time.perf_counter()
            res = solve(s)
            d = _design_dict(res, time.perf_counter() - t0)
            with interrupt.deferred("writing table3"):
                rows.append(_row(s, out, d))
            if bar is not None:
                bar.update(1)
        except interrupt.Interrupted as exc:
            raise interrupted_table(exc, out, "table3", rows, report_markdown) from None
    write_table(out, "table3", rows, report_markdown)
    return rows


def _row(s: Settings, out: Path, d: dict[str, Any]) -> dict[str, Any]:
    res = d["result"]
    sig = {k: res.signals[k] for k in ("u", "y", "r")}
    csv = write_signals_csv(out / "table3" / CASE / "signals.csv", T, sig)
    plot_case(out / "table3" / CASE / "signals.png", T, sig, title=f"Table 3: {TITLE}")
    f = res.formulation
    L = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    paper = paper_rows()
    cfs = [d["cf"][k] for k in ("u1", "u2", "y1", "y2")]
    return {
        "case": CASE, "title": TITLE,
        "design": {"plant": "model0 (2.46)", "controller": "decentralised PI + steady-state decoupler (2.132)",
                   "lambda": LAMBDA, "tau": TAU, "T": T, "Ns": L.Ns, "ns": L.meta["ns"], "na": L.meta["na"],
                   "quick": s.reduced, "layout": L.kind, "n_lines": L.n_lines,
                   "primary_amplitude": L.meta["amplitude"],
                   "primary_lines": [int(i) for i in np.asarray(L.indices)[~np.asarray(L.free_mask)]],
                   "snow_lines": [int(i) for i in d["snow_indices"]],
                   "snow_bounds_relative": list(SNOW),
                   "snow_bounds_absolute": [SNOW[0] * L.meta["amplitude"], SNOW[1] * L.meta["amplitude"]],
                   "scale_rule": "primary amplitude such that the closed-loop y1 of the primary lines has the "
                                 "table's rms max|y1|/CF(y1)"},
        "snow_scales": [float(v) for v in d["snow_scales"]],
        "snow_scales_at_upper_bound": int(np.sum(d["snow_scales"] >= SNOW[1] - 1e-6)),
        "constraints": {"max_du": LIMIT, "max_abs_u": LIMIT, "max_dy": LIMIT, "max_abs_y": LIMIT,
                        "moves": "periodic"},
        "limit_residuals": d["limit_residuals"],
        "strategy": s.strategy, "starts": s.starts, "seed": s.seed,
        "solver": res.solver, "status": res.status, "feasible": res.feasible, "ok": res.ok,
        "max_residual": res.max_residual, "objective": res.objective,
        "target": TARGET, "target_met": bool(max(cfs) <= TARGET),
        "solve_seconds": d["seconds"],
        "metrics": {k: {m: res.metrics[k][m] for m in ("CF", "PIPS", "max_dx", "max", "min")} for k in SIGNALS},
        "paper": paper,
        "signals": str(csv.relative_to(out)),
    }


def report_markdown(rows: list[dict[str, Any]]) -> str:
    """Markdown table of our metrics beside the paper's, per signal."""
    header = ["signal", "CF", "CF paper", "CF/paper", "PIPS", "PIPS paper", "max_dx", "max_dx paper", "max",
              "max paper", "min", "min paper"]
    lines = ["# Table 3: Model0 closed-loop design (ours beside the thesis)", ""]
    for r in rows:
        body = []
        for sgl in SIGNALS:
            m, p = r["metrics"][sgl], r["paper"][sgl]
            body.append([sgl, m["CF"], p["CF"], m["CF"] / p["CF"], m["PIPS"], p["PIPS"], m["max_dx"], p["max_dx"],
                         m["max"], p["max"], m["min"], p["min"]])
        d = r["design"]
        lines += [markdown_table(header, body), "",
                  f"- Reference: standard zippered, Ns = {d['Ns']}, ns = {d['ns']} primary lines per channel (bins "
                  f"{d['primary_lines'][0]}..{d['primary_lines'][-1]}, amplitude {d['primary_amplitude']:.6g}); snow "
                  f"on the secondary band, bins {d['snow_lines'][0]}..{d['snow_lines'][-1]} ({len(d['snow_lines'])} "
                  f"lines), amplitude scale in [{d['snow_bounds_relative'][0]:g}, {d['snow_bounds_relative'][1]:g}] x "
                  f"the primary amplitude ({r['snow_scales_at_upper_bound']} at the upper bound).",
                  f"- Objective max CF(u, y) {r['objective']:.4f}; target {r['target']:.4f} (thesis 1.3454 + 2 %): "
                  f"{'met' if r['target_met'] else 'NOT met'}.",
                  f"- Status {r['status']} (feasible={r['feasible']}, ok={r['ok']}, max residual "
                  f"{r['max_residual']:.2e}), solver {r['solver']}, strategy {r['strategy']} from {r['starts']} "
                  f"start(s), {r['solve_seconds']:.1f} s.", ""]
    return "\n".join(lines)
