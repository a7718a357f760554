"""Table 13 of the thesis: min CF(u), min CF(y) and Weyl designs on the Weischedel-McAvoy column, their
Model-on-Demand models and MoD-MPC on the column (Chapter 5, Section 4; Table 13, Figures 110-116).

Chain (no new layer; every step is an existing block, estimator or controller):

1. **The column** scaled to the thesis' gain (2.133) as in Table 8 (:func:`crident.reproduce.table8.column`).
2. **Case A** (Table 8's, imported): min CF(u), standard zippered, no model; three cycles on the column; the
   ARX [4 4 1] and the NARX of Table 6 are estimated from its kept cycles (``table8.fit_models``).
   The NARX's source follows Table 8's rule (``narx_source="auto"``): A's NARX unless it has no bounded
   periodic response to a modified zippered input, else the NARX of Table 8's case B data (B, min CF(y) with
   the ARX predictor, is designed and run for that only; it is not a row of Table 13).  In the full run A's
   NARX diverges on such inputs, as in Table 8, and B's is used: said in the JSON (``models.narx_source``).
3. **min CF(y)** (Table 8's case D, imported): modified zippered, NARX predictor (periodic), ``|du| <= 0.01``,
   ``|dy| <= 0.008``, ``|y| <= 0.0085``.
4. **Weyl** (:func:`crident.formulations.weyl_design`): the multisine of (5.16)-(5.17) with every amplitude and
   phase free (:func:`crident.formulations.weyl_layout`), the NARX predictor with a leading cycle
   (``NARXPredictor(transient="leading-cycle")``: two cycles from a zero past, the second published),
   ``min t`` over the Weyl sums of ``W(L)`` of the outputs mapped by (5.18) to the unit box with ``C_y``,
   ``|du| <= 0.01``, ``|y| <= 0.0085`` and ``|dy| <= 0.08`` as printed in Table 13 **and** ``|dy| <= 0.008``
   (Table 8's value, probably the intended one): both are run (rows ``weyl_dy0.08``, ``weyl_dy0.008``).
5. **Validation data** (Figure 112, "a different data-centric signal with lower magnitude bounds"): a Weyl
   design with the box and ``|y|`` limit ``val_box`` (0.006 < 0.0085), its own seed and ``val_L``, run on
   the column like the others.
6. **MoD models** (:class:`crident.estimation.mod.MoDModel`, local linear, ``k_min = 20``, ``k_max = 756``,
   NARX regressors (5.2) with ``na, nb, nk`` of :class:`Settings`) from each design's column data (the last
   ``2 Ns + n0`` samples: ``2 Ns`` regressor rows, the thesis' 756 at ``Ns = 378``); percent unexplained
   variance on the validation data, one-step prediction and free-run simulation.
7. **MoD-MPC** (:class:`crident.control.MoDMPC`, PH = 35, MH = 15, Ywt = I, Uwt = 7 I) on the nonlinear column
   through :func:`crident.control.simulate_loop` (the column is a ``NonlinearPlant``) for every MoD model (the
   thesis ran min CF(y) and Weyl; min CF(u) "could not be made stable": we run it and report what happens),
   a setpoint series (:data:`SETPOINTS`, each held ``step_samples``), with settling time, overshoot and
   interaction per step (:meth:`crident.control.LoopResult.step_metrics`).

Metrics: Table 13's (CF, PIPS, max dx, max, min per u and y; ``table8.signal_metrics``) on the column's
third cycle, beside the thesis' (``thesis_tables.json``, ``table13_weyl_weischedel_mcavoy``); each design
verified against its own predictor (the result's residuals) and its limits checked on the predictor and on
the column (:func:`violations`, Table 8's with the row's own limits); uniformity metrics
(:func:`crident.signals.uniformity.uniformity_metrics`: largest Weyl sum over ``W(metric_L)``, L2-star, share
of occupied cells of a ``cells x cells`` grid) of the column's third-cycle outputs mapped to the box ``C_y``
(points outside the box clipped onto it, their number reported: case A's outputs leave it).

Outputs: ``table13.json``, ``table13.md`` (the claims with verdicts computed from the numbers),
``table13/<row>/signals.csv`` and ``column.csv``, ``table13/validation.csv``, ``table13/mpc_<row>.csv`` and the
PNGs: ``figure110_spectra.png``, ``figure111_state_space.png`` (with the validation set, Figure 112),
``figure113_115_mod_validation.png`` and ``figure116_modmpc.png``.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import formulations as F
from crident import interrupt, solvers
from crident.control import LoopResult, MoDMPC, simulate_loop
from crident.errors import InputError, SolveFailed, require_bool, require_int
from crident.estimation.mod import MoDModel
from crident.formulations.weyl import weyl_design, weyl_feasible_starts, weyl_layout
from crident.io import write_json
from crident.record import ExperimentRecord
from crident.reproduce import table8
from crident.reproduce.common import (
    _plt,
    _save,
    atomic_write_text,
    markdown_table,
    progress_bar,
    short,
    write_signals_csv,
)
from crident.reproduce.paper import table
from crident.signals.gamma import gamma_range
from crident.signals.metrics import i_eval
from crident.signals.uniformity import box_uniformity

NAME = "table13"
T = table8.T
SETPOINTS = ((0.004, 0.0), (0.004, 0.004), (0.003, -0.003), (-0.004, -0.004), (0.0, 0.0))
"""The setpoint series of the MoD-MPC test (our choice; Figure 116's values are not printed): a step in y1 alone,
then y2 alone, then along the low-gain output direction [1 -1], both down, back to zero."""


def paper() -> dict[str, Any]:
    """Table 13 of the thesis (rows, MoD estimation, MoD-MPC tuning): the thesis' numbers, to compare with."""
    return table("table13_weyl_weischedel_mcavoy")


def paper_rows() -> dict[str, dict[str, Any]]:
    """Table 13's rows keyed by our row names (``A``, ``D``, ``weyl``)."""
    keys = {"min CF(u)": "A", "min CF(y)": "D", "Weyl": "weyl"}
    out = {}
    for r in paper()["rows"]:
        key = next(v for k, v in keys.items() if r["case"].startswith(k))
        out[key] = {k: v for k, v in r.items() if k != "case"}
    return out


@dataclass
class Settings:
    """What to compute; every field is written to the JSON.

    Attributes
    ----------
    Ns, ns, polya_starts : int
        Period and zippered lines of cases A, B, D (Table 8's), Pólya starts of A.
    weyl_Ns, weyl_ns : int
        Period and groups of ``m + 1`` harmonics (5.16) of the Weyl designs (``3 weyl_ns`` harmonics).  Default
        126 and 8 (harmonics up to 24, 0.60 rad/min: the band of the zippered cases' 75 harmonics at
        ``Ns = 378``) on a third of the period: at ``Ns = 378``, ``L = 6`` one design did not finish in the
        time this run had on the shared machine (``benchmarks/results_table13.md``).
    weyl_L, weyl_eps : int, float
        ``L`` of (5.19) and ``epsilon`` of (5.21).
    box : float
        ``C_y`` of (5.18) on both outputs (= the ``|y|`` limit).
    weyl_dy : tuple of float
        The ``|dy|`` limits of the Weyl rows (0.08 as printed, 0.008 probably intended).
    weyl_mean : bool
        The Weyl rows on the sums divided by ``N`` (``WeylDiscrepancy(mean=True)``): the same optimum (``t``
        scaled by ``1/N``; ``eps`` then relative), far better scaled for Ipopt (151 against 201 iterations on a
        quick design, and ``t`` in ``[0, 1]``).
    weyl_amplitude : float
        Largest amplitude of one Weyl line as a multiple of the correlated-line amplitude of the min CF(y)
        design's modified zippered layout (each line's scale free in ``[0, 1]``).
    val_Ns, val_ns, val_L, val_box, val_seed : int, int, int, float, int
        The validation design: a Weyl design with the box and ``|y|`` limit ``val_box``, seed ``val_seed``.
    na, nb, nk : int
        MoD NARX regressor orders (5.2).
    k_min, k_max, mod_order : int
        MoD bandwidth bounds and local polynomial order (thesis: 20, 756, 1); ``k_max`` is capped at the
        regressor rows of a record (stated in the JSON).
    PH, MH, Ywt, Uwt : MoD-MPC tuning (thesis: 35, 15, I, 7 I).
    on_refused : {"previous", "raise"}
        :class:`~crident.control.MoDMPC`'s answer to a local model whose MPC is refused: keep the previous
        local model (default; the min CF(y) model gives one at a sparse corner of its data) or fail the run.
    step_samples : int
        Samples each setpoint of :data:`SETPOINTS` is held.
    band : float
        Settling band, a fraction of the step.
    metric_L, cells : int
        Uniformity metrics: ``L`` of the largest Weyl sum, cells per axis.
    starts, seed : int
        Ipopt starts of each constrained design (seeded), seed of every start.
    ipopt_options : dict
        Extra Ipopt options of the Weyl designs (``ipopt.max_iter`` ...).
    reduced : bool
        The quick mode (``--quick``): short periods, small ``L``; the numbers do not compare with the thesis.
    """

    Ns: int = 378
    ns: int = 25
    polya_starts: int = 50
    weyl_Ns: int = 126
    weyl_ns: int = 8
    weyl_L: int = 6
    weyl_eps: float = 1e-3
    box: float = 0.0085
    weyl_dy: tuple[float, ...] = (0.08, 0.008)
    weyl_amplitude: float = 4.0
    weyl_mean: bool = True
    val_Ns: int = 126
    val_ns: int = 8
    val_L: int = 3
    val_box: float = 0.006
    val_seed: int = 1
    na: int = 2
    nb: int = 2
    nk: int = 1
    k_min: int = 20
    k_max: int = 756
    mod_order: int = 1
    PH: int = 35
    MH: int = 15
    Ywt: tuple[float, float] = (1.0, 1.0)
    Uwt: tuple[float, float] = (7.0, 7.0)
    on_refused: str = "previous"
    step_samples: int = 60
    band: float = 0.05
    metric_L: int = 6
    cells: int = 10
    starts: int = 1
    seed: int = 0
    ipopt_options: dict[str, Any] = field(default_factory=lambda: {"ipopt.max_iter": 1500})
    reduced: bool = False

    @classmethod
    def quick(cls) -> Settings:
        """Short periods (Ns 60 / Weyl 36 / validation 30), L = 1, short setpoint steps (tests, a first look)."""
        return cls(Ns=60, ns=6, polya_starts=4, weyl_Ns=36, weyl_ns=3, weyl_L=1, val_Ns=30, val_ns=2, val_L=1,
                   step_samples=10, PH=15, MH=5, reduced=True, ipopt_options={"ipopt.max_iter": 400})

    def set_starts(self, n: int) -> None:
        """Use ``n`` starts (Pólya for A, Ipopt for the others)."""
        self.polya_starts = self.starts = int(n)

    def check(self) -> None:
        """Refuse bad settings (``InputError`` naming the field)."""
        for k in ("Ns", "ns", "weyl_Ns", "weyl_ns", "val_Ns", "val_ns", "weyl_L", "val_L", "step_samples", "PH",
                  "MH", "metric_L", "cells", "starts", "polya_starts", "k_min", "k_max", "nb", "nk", "mod_order"):
            require_int(k, getattr(self, k), 1)
        require_int("na", self.na, 0)
        for k in ("weyl_eps", "box", "val_box", "weyl_amplitude", "band"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise InputError(f"{k} must be a finite number > 0, got {v!r}")
        if not self.weyl_dy or not all(np.isfinite(v) and v > 0 for v in self.weyl_dy):
            raise InputError(f"weyl_dy must be one or more finite |dy| limits > 0, got {self.weyl_dy!r}")
        if self.on_refused not in ("previous", "raise"):
            raise InputError(f"on_refused must be 'previous' or 'raise', got {self.on_refused!r}")
        require_bool("weyl_mean", self.weyl_mean)
        if self.val_box >= self.box:
            raise InputError(f"val_box must be below box ({self.box}): the validation signal has lower bounds, got "
                             f"{self.val_box}")
        if self.k_min > self.k_max:
            raise InputError(f"k_min ({self.k_min}) must not exceed k_max ({self.k_max})")
        if self.MH > self.PH:
            raise InputError(f"MH ({self.MH}) must not exceed PH ({self.PH})")

    def table8_settings(self) -> table8.Settings:
        """Table 8's settings of cases A, B, D at this period."""
        base = table8.Settings.quick_mode() if self.reduced else table8.Settings()
        return table8.Settings(**{**base.__dict__, "Ns": self.Ns, "ns": self.ns, "polya_starts": self.polya_starts,
                                  "starts": self.starts, "seed": self.seed, "cases": ("A", "B", "D"),
                                  "compare_pyomo": False, "mpc": False, "narx_source": "auto"})


# ------------------------------------------------------------------------------------------------ designs
def limits_of(row: str, s: Settings, dy: float | None = None) -> dict[str, float]:
    """The limits of a row (``A`` none, ``D`` Table 8's, Weyl with ``dy``, validation ``val_box``)."""
    if row == "A":
        return {}
    if row == "D":
        return dict(table8.LIMITS)
    if row == "validation":
        return {"max_du": table8.LIMITS["max_du"], "max_dy": table8.LIMITS["max_dy"], "max_abs_y": s.val_box}
    return {"max_du": table8.LIMITS["max_du"], "max_dy": float(dy if dy is not None else table8.LIMITS["max_dy"]),
            "max_abs_y": table8.LIMITS["max_abs_y"]}


def violations(y: np.ndarray, u: np.ndarray, limits: dict[str, float]) -> dict[str, float]:
    """Table 8's :func:`~crident.reproduce.table8.violations` with the row's own ``limits`` (the Weyl row of
    ``|dy| <= 0.08`` and the validation row differ from Table 8's); ``{}`` for a row without limits."""
    return table8.violations(y, u, limits) if limits else {}


def weyl_amplitude(s: Settings, models: dict[str, Any], gamma: float) -> float:
    """The largest amplitude of one Weyl line: ``s.weyl_amplitude`` times the correlated-line amplitude of the
    min CF(y) design's scaled modified zippered layout (``table8.layout("D")``)."""
    L = table8.layout("D", s.table8_settings(), gamma, models["arx"])
    return float(s.weyl_amplitude * max(max(line.amplitude) for line in L.lines))


def weyl_formulation(s: Settings, narx: Any, amplitude: float, dy: float, *, Ns: int, ns: int, L: int,
                     box: float) -> F.Formulation:
    """The Weyl design (5.21) with the NARX predictor (leading cycle), ``|du| <= 0.01``, ``|y| <= box``,
    ``|dy| <= dy``; the box ``C_y = box``."""
    lay = weyl_layout(2, Ns, T, ns, amplitude=amplitude)
    return weyl_design(lay, predictor=F.NARXPredictor(narx, transient="leading-cycle"), L=L, eps=s.weyl_eps,
                       box=box, max_abs_y=box, max_du=table8.LIMITS["max_du"], max_dy=dy, mean=s.weyl_mean)


def solve_weyl(f: F.Formulation, s: Settings, seed: int) -> solvers.Result:
    """Seeded Weyl starts scaled into the limits and made feasible (:func:`crident.formulations.weyl_feasible_starts`:
    the predictor's lifted outputs and ``t`` at the start's own largest Weyl sum, so that Ipopt starts feasible),
    Ipopt, the best verified kept."""
    x0 = weyl_feasible_starts(f, s.starts, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.SolveWarning)
        return solvers.solve(f, "ipopt", starts=s.starts, seed=seed, x0=x0 if s.starts > 1 else x0[0],
                             options=dict(s.ipopt_options) or None)


# ------------------------------------------------------------------------------------------------ metrics
def uniformity(y: np.ndarray, box: float, s: Settings) -> dict[str, Any]:
    """Uniformity metrics of outputs ``y`` (N, 2) mapped to the unit box by (5.18) with ``C_y = box``; points
    outside are clipped onto the box (their number is ``outside``):
    :func:`crident.signals.uniformity.box_uniformity`."""
    return box_uniformity(y, box, L=s.metric_L, cells=s.cells)


def setpoint_series(step_samples: int) -> np.ndarray:
    """:data:`SETPOINTS`, each held ``step_samples``, shape ``(len(SETPOINTS) step_samples, 2)``."""
    return np.repeat(np.asarray(SETPOINTS, dtype=float), step_samples, axis=0)


def training_record(run: ExperimentRecord, n0: int) -> tuple[np.ndarray, np.ndarray]:
    """The MoD training record of a column run (the whole run of :func:`table8.run_on_column`): the last
    ``2 Ns + n0`` samples (``2 Ns`` regressor rows, their ``n0`` past samples from the skipped cycle)."""
    Ns = run.period
    a = table8.CYCLES * Ns - 2 * Ns - n0
    return run.u[a:], run.y[a:]


def fit_mod(u: np.ndarray, y: np.ndarray, s: Settings) -> tuple[MoDModel, int]:
    """The MoD model of a record; ``k_max`` capped at its regressor rows (returned)."""
    rows = u.shape[0] - max(s.na, s.nk + s.nb - 1)
    k_max = min(s.k_max, rows)
    return MoDModel(s.na, s.nb, s.nk, order=s.mod_order, k_min=s.k_min, k_max=k_max).fit(u, y, T=T), k_max


def run_modmpc(col: Any, mod: MoDModel, s: Settings) -> tuple[LoopResult | None, str | None, dict[str, Any]]:
    """MoD-MPC of ``mod`` on the column through ``simulate_loop`` over the setpoint series; the run, the failure
    (or None) and the controller's step statistics."""
    r = setpoint_series(s.step_samples)
    try:
        ctrl = MoDMPC(mod, PH=s.PH, MH=s.MH, Ywt=list(s.Ywt), Uwt=list(s.Uwt), on_refused=s.on_refused)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = simulate_loop(col, ctrl, r, T=T)
    except (InputError, SolveFailed) as exc:
        return None, f"{type(exc).__name__}: {exc}", {}
    stats = {"rebuilds": int(ctrl.rebuilds), "statuses": sorted(set(ctrl.statuses)),
             "refused_steps": int(sum(1 for x in ctrl.log if x.get("refused"))),
             "median_step_seconds": float(np.median([x["t_step"] for x in ctrl.log])) if ctrl.log else None}
    return res, None if res.stable else res.reason, stats


# ------------------------------------------------------------------------------------------------ driver
def _design_row(name: str, title: str, res: solvers.Result, cycle: dict[str, np.ndarray], run: ExperimentRecord,
                limits: dict[str, float], box: float, s: Settings, secs: float,
                extra: dict[str, Any]) -> dict[str, Any]:
    Ns = run.period
    actual = dict(zip(("u", "y"), run.cycle(-1), strict=True))
    return {"row": name, "title": title, "Ns": Ns, "solver": res.solver, "status": res.status, "ok": bool(res.ok),
            "feasible": bool(res.feasible), "objective": float(res.objective), "solve_seconds": secs,
            "verification": table8.verification(res), "limits": limits,
            "violations_predictor": violations(cycle["y"], cycle["u"], limits) if "y" in cycle else None,
            "violations_column": violations(actual["y"], actual["u"], limits),
            "designed_metrics": table8.signal_metrics({k: v for k, v in cycle.items() if k in ("u", "y")}),
            "metrics": table8.signal_metrics(actual),
            "uniformity_column": uniformity(actual["y"], s.box, s),
            "uniformity_predictor": uniformity(cycle["y"], s.box, s) if "y" in cycle else None,
            **extra}


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the chain (module notes); write ``table13.json``, ``table13.md``, the CSVs and the PNGs.

    Returns the design rows (also under ``"rows"`` in the JSON)."""
    s = settings or Settings()
    s.check()
    out = Path(out_dir)
    t_start = time.perf_counter()
    t8 = s.table8_settings()
    col = table8.column()
    thesis = paper_rows()
    rows: list[dict[str, Any]] = []
    runs: dict[str, ExperimentRecord] = {}
    cycles: dict[str, dict[str, np.ndarray]] = {}
    n_weyl = len(s.weyl_dy)
    steps = 4 + n_weyl + 1 + 2 + n_weyl
    with progress_bar(progress, steps, NAME, unit="step") as bar, interrupt.activity(NAME):
        def tick(what: str) -> None:
            if bar is not None:
                bar.set_postfix_str(what)
                bar.update(1)

        # A: min CF(u), standard zippered; the models from its data
        t0 = time.perf_counter()
        resA = table8.design("A", t8, {}, 15.0)
        secs = time.perf_counter() - t0
        cycA = {k: np.asarray(v) for k, v in resA.signals.items()}
        runA = table8.run_on_column("A", col, cycA)
        kept = runA.cycles(table8.SKIP)
        models = table8.fit_models(kept.u, kept.y, "auto")
        K = np.asarray(models["arx"].gain())
        gamma = float(round(gamma_range(K, [1.0, 1.0])[1]))
        rows.append(_design_row("A", "min CF(u), standard zippered (Table 8 case A)", resA, cycA, runA, {}, s.box, s,
                                secs, {"paper": thesis["A"]}))
        runs["A"], cycles["A"] = runA, cycA
        tick("A")
        # B (only for the NARX's data, Table 8's rule)
        resB = table8.design("B", t8, models, gamma)
        cycB = {k: np.asarray(v) for k, v in resB.signals.items()}
        runB = table8.run_on_column("B", col, cycB)
        keptB = runB.cycles(table8.SKIP)
        table8.refit_for_loop(models, keptB.u, keptB.y, "B", t8, gamma)
        narx = models["narx"]
        tick("B (NARX data)")
        # D: min CF(y), modified zippered, NARX
        t0 = time.perf_counter()
        resD = table8.design("D", t8, models, gamma)
        secs = time.perf_counter() - t0
        cycD = {k: np.asarray(v) for k, v in resD.signals.items()}
        runD = table8.run_on_column("D", col, cycD)
        rows.append(_design_row("D", "min CF(y), modified zippered, NARX prediction (Table 8 case D)", resD, cycD,
                                runD, limits_of("D", s), s.box, s, secs,
                                {"paper": thesis["D"], "gamma": gamma}))
        runs["D"], cycles["D"] = runD, cycD
        tick("D")
        # Weyl rows
        amp = weyl_amplitude(s, models, gamma)
        for dy in s.weyl_dy:
            name = f"weyl_dy{dy:g}"
            f = weyl_formulation(s, narx, amp, dy, Ns=s.weyl_Ns, ns=s.weyl_ns, L=s.weyl_L, box=s.box)
            t0 = time.perf_counter()
            res = solve_weyl(f, s, s.seed)
            secs = time.perf_counter() - t0
            if not res.feasible:
                warnings.warn(f"table13 {name}: the design is not feasible ({res.status}); it is run anyway",
                              stacklevel=2)
            cyc = {k: np.asarray(v) for k, v in res.signals.items()}
            run = table8.run_on_column(name, col, cyc)
            rows.append(_design_row(name, f"Weyl data-centric design, NARX prediction, |dy| <= {dy:g}", res, cyc, run,
                                    limits_of("weyl", s, dy), s.box, s, secs,
                                    {"paper": thesis["weyl"], "printed_dy": dy == 0.08,
                                     "weyl": {"L": s.weyl_L, "eps": s.weyl_eps, "box": s.box, "Ns": s.weyl_Ns,
                                              "ns": s.weyl_ns, "line_amplitude": amp,
                                              "n_lines": f.signal.layout.n_lines,
                                              "iterations": res.iterations}}))
            runs[name], cycles[name] = run, cyc
            tick(name)
        # validation data
        fv = weyl_formulation(s, narx, amp, table8.LIMITS["max_dy"], Ns=s.val_Ns, ns=s.val_ns, L=s.val_L,
                              box=s.val_box)
        t0 = time.perf_counter()
        resV = solve_weyl(fv, s, s.val_seed)
        secsV = time.perf_counter() - t0
        cycV = {k: np.asarray(v) for k, v in resV.signals.items()}
        runV = table8.run_on_column("validation", col, cycV)
        keptV = runV.cycles(table8.SKIP)
        u_val, y_val = keptV.u, keptV.y
        val_row = _design_row("validation", f"validation: Weyl design with lower bounds |y| <= {s.val_box:g} "
                              f"(box {s.val_box:g}), L = {s.val_L}, seed {s.val_seed}", resV, cycV, runV,
                              limits_of("validation", s), s.box, s, secsV, {})
        val_row["uniformity_own_box"] = uniformity(runV.cycle(-1)[1], s.val_box, s)
        tick("validation")
        # MoD models and their validation
        mods: dict[str, MoDModel] = {}
        preds: dict[str, dict[str, np.ndarray]] = {}
        for row in rows:
            name = row["row"]
            n0 = max(s.na, s.nk + s.nb - 1)
            u_tr, y_tr = training_record(runs[name], n0)
            t0 = time.perf_counter()
            mod, k_max = fit_mod(u_tr, y_tr, s)
            yp = mod.predict(u_val, y_val)
            ys = mod.simulate(u_val, y_val[:mod.n0])
            ys[:mod.n0] = np.nan
            row["mod"] = {"na": s.na, "nb": s.nb, "nk": s.nk, "order": s.mod_order, "k_min": s.k_min,
                          "k_max": k_max, "training_samples": int(u_tr.shape[0]),
                          "unexplained_variance_predict_pct": i_eval(y_val, yp).tolist(),
                          "unexplained_variance_simulate_pct": i_eval(y_val, ys).tolist(),
                          "seconds": time.perf_counter() - t0}
            mods[name], preds[name] = mod, {"predict": yp, "simulate": ys}
        tick("MoD")
        # MoD-MPC
        traces: dict[str, LoopResult] = {}
        for row in rows:
            name = row["row"]
            t0 = time.perf_counter()
            res, failed, stats = run_modmpc(col, mods[name], s)
            entry: dict[str, Any] = {"failed": failed, "stable": bool(res is not None and res.stable),
                                     "seconds": time.perf_counter() - t0, **stats}
            if res is not None:
                entry.update(steps=res.step_metrics(s.step_samples, band=s.band),
                             summary=res.step_summary(s.step_samples, band=s.band),
                             samples=int(res.y.shape[0]))
                traces[name] = res
                write_signals_csv(out / NAME / f"mpc_{name}.csv", T,
                                  {"u": res.u, "y": res.y, "r": res.r[:res.y.shape[0]]})
            row["modmpc"] = entry
            tick(f"MoD-MPC {name}")
        # files
        for row in [*rows, val_row]:
            name = row["row"]
            run = runs.get(name, runV)
            cyc = cycles.get(name, cycV)
            write_signals_csv(out / NAME / name / "signals.csv", T, {k: v for k, v in cyc.items() if k in ("u", "y")})
            write_signals_csv(out / NAME / name / "column.csv", T,
                              dict(zip(("u", "y"), run.cycle(-1), strict=True)))
            row["signals"] = f"{NAME}/{name}/signals.csv"
        write_signals_csv(out / NAME / "validation.csv", T, {"u": u_val, "y": y_val})
        _plot_spectra(out / NAME / "figure110_spectra.png", cycles)
        _plot_state_space(out / NAME / "figure111_state_space.png", runs, runV, s)
        _plot_mod(out / NAME / "figure113_115_mod_validation.png", y_val, preds)
        _plot_mpc(out / NAME / "figure116_modmpc.png", traces)
    doc = {"table": "Table 13 (Chapter 5, Section 4)", "settings": dict(s.__dict__),
           "column": {"output_scale_degR_per_unit": col.output_scale, "gain": col.gain().tolist(),
                      "scaled_like": "thesis gain (2.133), largest singular value"},
           "models": {"arx": {"orders": list(table8.ARX_ORDERS), "data": "A"},
                      "narx_source": models.get("narx_source"), "narx_parameters": narx.n_parameters,
                      "gamma": gamma, "rule": "Table 8's: A's NARX unless it has no bounded periodic response to a "
                                              "modified zippered input, then B's (min CF(y), ARX predictor) data"},
           "choices": choices(s),
           "thesis": {"mod_estimation": paper()["mod_estimation"], "mod_mpc_tuning": paper()["mod_mpc_tuning"]},
           "setpoints": [list(p) for p in SETPOINTS], "rows": rows, "validation": val_row}
    doc["claims"] = claims(doc)
    doc["wall_seconds"] = time.perf_counter() - t_start
    write_json(out / f"{NAME}.json", doc)
    atomic_write_text(out / f"{NAME}.md", report_markdown(doc))
    return rows


def choices(s: Settings) -> dict[str, str]:
    """Every choice the thesis leaves open, as stated in the JSON and the Markdown."""
    return {
        "column": "scaled to the thesis gain (2.133) as Table 8 (table8.column)",
        "A_and_D": f"Table 8's cases A and D at Ns = {s.Ns}, ns = {s.ns} (imported, not re-implemented)",
        "weyl_dy": f"|dy| <= {', '.join(f'{v:g}' for v in s.weyl_dy)}: 0.08 is printed in Table 13, 0.008 (Table 8's "
                   "value) is probably intended; both run",
        "weyl": f"L = {s.weyl_L}, eps = {s.weyl_eps:g} (the thesis' L_good and epsilon), one-sided rows (5.21) over "
                f"the full W{' on the sums divided by N (mean=True)' if s.weyl_mean else ''}, box C_y = {s.box:g} = "
                f"the |y| limit, Ns = {s.weyl_Ns}, {3 * s.weyl_ns} harmonics "
                f"(ns = {s.weyl_ns}), every amplitude and phase free, line amplitude <= {s.weyl_amplitude:g} x the "
                "min CF(y) layout's correlated-line amplitude; NARX predictor with a leading cycle (two cycles from "
                "a zero past, the second published and limited)",
        "validation": f"a Weyl design with |y| <= {s.val_box:g} and box {s.val_box:g} (lower bounds), L = {s.val_L}, "
                      f"Ns = {s.val_Ns}, seed {s.val_seed}; its column response, cycles 2-3",
        "mod": f"NARX regressors na = {s.na}, nb = {s.nb}, nk = {s.nk}; local order {s.mod_order}, k_min = {s.k_min}, "
               f"k_max = {s.k_max} (capped at the record's regressor rows), tricube kernel, GCV; training record: "
               "the last 2 Ns + n0 samples of the column run; unexplained variance on the validation record, one-step "
               "prediction and free-run simulation",
        "modmpc": f"PH = {s.PH}, MH = {s.MH}, Ywt = {list(s.Ywt)}, Uwt = {list(s.Uwt)}, no limits, state 'measured', "
                  f"a refused local model -> {s.on_refused!r}; "
                  f"setpoints {list(SETPOINTS)} each held {s.step_samples} samples ({s.step_samples * T:g} min); "
                  f"settling band {100 * s.band:g} % of the step; interaction = largest |y - r| of an output "
                  "without a step, % of the largest step",
        "uniformity": f"column outputs of the third cycle mapped to the box C_y = {s.box:g} (5.18), points outside "
                      f"clipped onto it; largest |Weyl sum|/N over W({s.metric_L}), L2-star (Warnock), occupied share "
                      f"of {s.cells} x {s.cells} cells",
    }


# ------------------------------------------------------------------------------------------------- claims
def claims(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """The claims of Section 4 with our numbers and a verdict each, computed from ``doc``'s numbers."""
    rows = {r["row"]: r for r in doc["rows"]}
    weyls = [k for k in rows if k.startswith("weyl")]
    out: list[dict[str, Any]] = []

    def add(text: str, thesis: Any, ours: Any, holds: bool | None) -> None:
        out.append({"claim": text, "thesis": thesis, "ours": ours,
                    "verdict": "holds" if holds else ("does not hold" if holds is not None else "not computed")})

    d = rows["D"]["uniformity_column"]
    for w in weyls:
        u = rows[w]["uniformity_column"]
        ours = {k: {"weyl": u[k], "min CF(y)": d[k]} for k in ("largest_weyl_sum", "l2_star", "occupancy")}
        add(f"{w}: Weyl beats min CF(y) on every uniformity metric (column outputs)", "Figure 111", ours,
            bool(u["largest_weyl_sum"] < d["largest_weyl_sum"] and u["l2_star"] < d["l2_star"]
                 and u["occupancy"] > d["occupancy"]))
    uv = {k: rows[k]["mod"]["unexplained_variance_predict_pct"] for k in rows}
    uvs = {k: rows[k]["mod"]["unexplained_variance_simulate_pct"] for k in rows}
    for w in weyls:
        for mode, vals in (("one-step prediction", uv), ("free-run simulation", uvs)):
            ok = all(vals[w][i] < vals["D"][i] < vals["A"][i] for i in range(2))
            add(f"{w}: MoD unexplained variance on validation ({mode}) ordered Weyl < min CF(y) < min CF(u), both "
                "outputs", "Weyl 0.09 %, min CF(y) 0.5 %, min CF(u) worst",
                {"weyl": vals[w], "min CF(y)": vals["D"], "min CF(u)": vals["A"]}, ok)
    for w in weyls:
        cw = [rows[w]["metrics"][f"y{i}"]["CF"] for i in (1, 2)]
        cd = [rows["D"]["metrics"][f"y{i}"]["CF"] for i in (1, 2)]
        add(f"{w}: the Weyl design's output crest factors are higher than min CF(y)'s (column)",
            "y CF 1.79 / 1.76 against 1.30 / 1.31", {"weyl": cw, "min CF(y)": cd}, all(a > b for a, b in zip(cw, cd,
                                                                                                              strict=True)))
    md = rows["D"].get("modmpc", {})
    for w in weyls:
        mw = rows[w].get("modmpc", {})
        if not (md.get("stable") and mw.get("stable")):
            # a controller that could not be built or stepped (no run: "summary" missing) leaves nothing to compare
            ran = bool(md.get("summary")) and bool(mw.get("summary"))
            add(f"{w}: MoD-MPC with Weyl data settles faster, overshoots less and interacts less than with min CF(y) "
                "data (the thesis: both stable)", "Figure 116",
                {"weyl_stable": mw.get("stable"), "min CF(y)_stable": md.get("stable"),
                 "weyl_failed": mw.get("failed"), "min CF(y)_failed": md.get("failed")},
                (bool(mw.get("stable")) and not md.get("stable")) if ran else None)
            continue
        sw, sd = mw["summary"], md["summary"]
        keys = ("mean_settling_time", "mean_overshoot_pct", "mean_interaction_pct")
        add(f"{w}: MoD-MPC with Weyl data settles faster, overshoots less and interacts less than with min CF(y) "
            "data (means over the steps)", "Figure 116", {k: {"weyl": sw[k], "min CF(y)": sd[k]} for k in keys},
            all(sw[k] < sd[k] for k in keys))
    ma = rows["A"].get("modmpc", {})
    add("min CF(u): no stable MoD-MPC response (the thesis could not obtain one; ours counts as holding when the "
        "run fails, blows up or leaves a step unsettled)", "not stable",
        {"stable": ma.get("stable"), "failed": ma.get("failed"),
         "settled_all_steps": None if not ma.get("summary") else ma["summary"]["unsettled"] == 0},
        not (ma.get("stable") and ma.get("summary", {}).get("unsettled", 1) == 0))
    return out


def report_markdown(doc: dict[str, Any]) -> str:
    """The claims page: Table 13 ours beside the thesis, verification and violations, uniformity, MoD, MoD-MPC."""
    lines = ["# Table 13: min CF(u), min CF(y) and Weyl designs on the Weischedel-McAvoy column; MoD and MoD-MPC",
             ""]
    if doc["settings"].get("reduced"):
        lines += ["**Quick mode**: shortened periods, small L; the numbers do not compare with the thesis.", ""]
    lines += ["## Choices", ""] + [f"- **{k}**: {v}" for k, v in doc["choices"].items()]
    lines += [f"- **NARX data**: {doc['models']['narx_source']} ({doc['models']['rule']})", ""]
    header = ["row", "signal", "CF", "paper", "PIPS", "paper", "max_dx", "paper", "max", "paper", "min", "paper"]
    body = []
    for r in [*doc["rows"], doc["validation"]]:
        for k, sig in enumerate(("u1", "u2", "y1", "y2")):
            m, p = r["metrics"][sig], (r.get("paper") or {}).get(sig, {})
            body.append([r["row"] if k == 0 else "", sig, m["CF"], p.get("CF"), m["PIPS"], p.get("PIPS"),
                         m["max_dx"], p.get("max_dx"), m["max"], p.get("max"), m["min"], p.get("min")])
    lines += ["## Table 13 on the column's response (third cycle), ours beside the thesis", "",
              markdown_table(header, body), ""]
    vb = []
    for r in [*doc["rows"], doc["validation"]]:
        vp, vc = r.get("violations_predictor") or {}, r.get("violations_column") or {}
        vb.append([r["row"], r["status"], r["feasible"], r["verification"]["max_residual"], r["objective"],
                   max(vp.values()) if vp else None, vc.get("du"), vc.get("dy"), vc.get("abs_y"), r["solve_seconds"]])
    lines += ["## Designs verified against their own predictors; limit excess on the predictor and the column", "",
              markdown_table(["row", "status", "feasible", "max residual", "objective", "predictor excess",
                              "column du excess", "column dy excess", "column |y| excess", "solve s"], vb), ""]
    ub = [[r["row"], r["uniformity_column"]["largest_weyl_sum"], r["uniformity_column"]["l2_star"],
           r["uniformity_column"]["occupancy"], r["uniformity_column"]["outside"]]
          for r in [*doc["rows"], doc["validation"]]]
    lines += [f"## Uniformity of the column's outputs in the box C_y = {doc['settings']['box']:g}", "",
              markdown_table(["row", "largest Weyl sum", "L2-star", "occupancy", "points outside (clipped)"], ub), ""]
    mb = [[r["row"], *r["mod"]["unexplained_variance_predict_pct"], *r["mod"]["unexplained_variance_simulate_pct"],
           r["mod"]["k_max"]] for r in doc["rows"]]
    lines += ["## MoD models: percent unexplained variance on the validation data (thesis: Weyl 0.09 %, "
              "min CF(y) 0.5 %)", "",
              markdown_table(["row", "predict y1", "predict y2", "simulate y1", "simulate y2", "k_max"], mb), ""]
    pb = []
    for r in doc["rows"]:
        m = r["modmpc"]
        if m.get("summary"):
            sm = m["summary"]
            pb.append([r["row"], m["stable"], sm["mean_settling_time"], sm["unsettled"], sm["mean_overshoot_pct"],
                       sm["mean_interaction_pct"], m.get("failed") or ""])
        else:
            pb.append([r["row"], m["stable"], None, None, None, None, m.get("failed") or ""])
    lines += ["## MoD-MPC on the column (setpoint series)", "",
              markdown_table(["row", "stable", "mean settling (min)", "unsettled steps", "mean overshoot %",
                              "mean interaction %", "failure"], pb), ""]
    for r in doc["rows"]:
        st = r["modmpc"].get("steps")
        if not st:
            continue
        sb = [[x["step"], x["r"], x.get("settling_time"), x.get("overshoot_pct"), x.get("interaction_pct")]
              for x in st]
        lines += [f"### {r['row']}", "", markdown_table(["step", "r", "settling (min)", "overshoot %",
                                                          "interaction %"], sb), ""]
    lines += ["## Claims of Section 4", ""]
    for cl in doc["claims"]:
        lines.append(f"- {cl['claim']}: thesis {cl['thesis']}; ours {short(cl['ours'])} -> "
                     f"**{cl['verdict']}**.")
    if "wall_seconds" in doc:
        lines += ["", f"Wall time {doc['wall_seconds']:.0f} s."]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------- figures
def _plot_spectra(path: Path, cycles: dict[str, dict[str, np.ndarray]]) -> Path:
    """Figure 110: input power per harmonic of min CF(y) (D) and the Weyl designs."""
    plt = _plt()
    names = [k for k in cycles if k != "A"]
    fig, ax = plt.subplots(len(names), 2, figsize=(11, 2.6 * len(names)), squeeze=False)
    for i, name in enumerate(names):
        u = cycles[name]["u"]
        P = np.abs(np.fft.rfft(u, axis=0)) ** 2 / u.shape[0] ** 2
        top = max(1, int(np.max(np.nonzero(P.max(axis=1) > 1e-12 * P.max())[0], initial=1)) + 2)
        for j in range(2):
            ax[i, j].stem(np.arange(top), P[:top, j], basefmt=" ")
            ax[i, j].set_title(f"{name}: u{j + 1} power per harmonic", fontsize=9)
            ax[i, j].set_xlabel("harmonic")
    return _save(plt, fig, path)


def _plot_state_space(path: Path, runs: dict[str, ExperimentRecord], runV: ExperimentRecord, s: Settings) -> Path:
    """Figure 111 (min CF(u), min CF(y), Weyl) and Figure 112 (validation): column outputs, third cycle."""
    plt = _plt()
    panels = [*runs.items(), ("validation", runV)]
    fig, ax = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8), squeeze=False)
    for a, (name, run) in zip(ax[0], panels, strict=True):
        y = run.cycle(-1)[1]
        a.plot(y[:, 0], y[:, 1], ".", ms=3)
        c = s.box
        a.plot([-c, c, c, -c, -c], [-c, -c, c, c, -c], "k:", lw=0.8)
        a.set_title(name, fontsize=9)
        a.set_xlabel("y1")
        a.set_ylabel("y2")
    return _save(plt, fig, path)


def _plot_mod(path: Path, y_val: np.ndarray, preds: dict[str, dict[str, np.ndarray]]) -> Path:
    """Figures 113-115: validation outputs against each MoD model's one-step prediction and free run."""
    plt = _plt()
    fig, ax = plt.subplots(len(preds), 2, figsize=(12, 2.6 * len(preds)), squeeze=False, sharex=True)
    t = np.arange(y_val.shape[0]) * T
    for i, (name, p) in enumerate(preds.items()):
        for j in range(2):
            ax[i, j].plot(t, y_val[:, j], "k", lw=1.0, label="validation")
            ax[i, j].plot(t, p["predict"][:, j], "--", lw=0.8, label="MoD one step")
            ax[i, j].plot(t, p["simulate"][:, j], ":", lw=0.9, label="MoD free run")
            ax[i, j].set_title(f"{name}: y{j + 1}", fontsize=9)
        ax[i, 0].legend(fontsize=7)
    return _save(plt, fig, path)


def _plot_mpc(path: Path, traces: dict[str, LoopResult]) -> Path:
    """Figure 116: the MoD-MPC setpoint series on the column for each MoD model."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for name, res in traces.items():
        for j in range(2):
            ax[j].plot(res.t, res.y[:, j], lw=1.0, label=name)
        ax[2].step(res.t, res.u[:, 0], where="post", lw=0.8, label=f"{name} u1")
        ax[2].step(res.t, res.u[:, 1], where="post", lw=0.8, ls="--", label=f"{name} u2")
    if traces:
        res = next(iter(traces.values()))
        tr = np.arange(res.r.shape[0]) * T
        for j in range(2):
            ax[j].step(tr, res.r[:, j], where="post", color="k", ls=":", lw=0.9, label="r")
            ax[j].set_ylabel(f"y{j + 1}")
    ax[0].legend(fontsize=7)
    ax[2].legend(fontsize=6, ncol=2)
    ax[2].set_xlabel("time (min)")
    ax[0].set_title("MoD-MPC on the column (Figure 116)")
    return _save(plt, fig, path)


__all__ = ["SETPOINTS", "Settings", "choices", "claims", "fit_mod", "limits_of", "paper", "paper_rows",
           "report_markdown", "reproduce", "run_modmpc", "setpoint_series", "training_record", "uniformity",
           "violations", "weyl_formulation"]
