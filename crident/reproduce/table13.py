"""Table 13 of the thesis: min CF(u), min CF(y) and Weyl designs on the Weischedel-McAvoy column, their
Model-on-Demand models and MoD-MPC on the column (Chapter 5, Section 4; Table 13, Figures 110-116).

Chain (no new layer; every step is an existing block, estimator or controller):

Every row of Table 13 (min CF(u), min CF(y), the Weyl rows) has the same period ``Ns`` and so the same number
of points and MoD regressor rows (``2 Ns``; ``k_max`` capped there, stated).  The thesis' ``Ns = 378`` is
reached by ``Settings(Ns=378, ns=25, weyl_solver="reduced-newton")`` (each Weyl row 71-83 s of CPU, verified on
the second cycle: ``benchmarks/results_reduced_blocks.md``); it is not the default yet (its numbers have not been
compared with these), which stays ``Ns = 63`` for every row (``ns = 4``, 12 harmonics: the band of the
thesis' 75 harmonics at 378), the period
one two-sided ``L = 6`` Weyl design reached in time on the shared machine (400 s at load 10-18), ``k_max``
capped at 126 against the thesis' 756.

1. **The column** scaled to the thesis' gain (2.133) as in Table 8 (:func:`crident.reproduce.table8.column`).
2. **The models** (as before, Table 8's pipeline at Table 8's ``model_Ns``): case A (min CF(u), standard
   zippered) run three cycles on the column; the ARX [4 4 1] and the NARX of Table 6 are estimated from its
   kept cycles (``table8.fit_models``).
   The NARX's source follows Table 8's rule (``narx_source="auto"``): A's NARX unless it has no bounded
   periodic response to a modified zippered input, else the NARX of Table 8's case B data (B, min CF(y) with
   the ARX predictor, is designed and run for that only; it is not a row of Table 13).  In the full run A's
   NARX diverges on such inputs, as in Table 8, and B's is used: said in the JSON (``models.narx_source``).
3. **min CF(u)** (Table 8's case A design at the rows' ``Ns``), each input scaled to Table 13's peak
   ``|u| = 0.0020`` (``a_max_u``; Table 8's case A is larger and leaves the box).  **min CF(y)** (Table 8's
   case D, imported, at the rows' ``Ns``): modified zippered, NARX predictor (periodic), ``|du| <= 0.01``,
   ``|dy| <= 0.008``, ``|y| <= 0.0085``.
4. **Weyl** (:func:`crident.formulations.weyl_design`): the multisine of (5.16)-(5.17) with every amplitude and
   phase free (:func:`crident.formulations.weyl_layout`), the NARX predictor with a leading cycle
   (``NARXPredictor(transient="leading-cycle")``: two cycles from a zero past, the second published),
   ``min t`` over the two-sided Weyl sums ``|S_cos|, |S_sin| <= t`` of ``W(L)`` (the print's one-sided rows are
   a slip, :mod:`crident.formulations.weyl`) of the outputs mapped by (5.18) to the unit box with ``C_y``,
   ``|du| <= 0.01``, ``|y| <= 0.0085`` and ``|dy| <= 0.08`` as printed in Table 13 **and** ``|dy| <= 0.008``
   (Table 8's value, probably the intended one): both are run (rows ``weyl_dy0.08``, ``weyl_dy0.008``).
5. **Validation data** (Figure 112: the thesis used "a different data-centric signal with lower magnitude
   bounds"), independent of every training design (:func:`validation_input`): a random-phase multisine on its
   own period ``val_Ns`` and harmonics, every line in both output directions (the ARX gain's inverse maps
   independent output-space multisines to the inputs), no optimisation, no NARX; scaled on the column until its
   outputs peak at ``val_box`` (0.006 < 0.0085).
6. **MoD models** (:class:`crident.estimation.mod.MoDModel`, local linear, ``k_min = 20``, ``k_max = 756``,
   NARX regressors (5.2) with ``na, nb, nk`` of :class:`Settings`) from each design's column data (the last
   ``2 Ns + n0`` samples: ``2 Ns`` regressor rows, the thesis' 756 at ``Ns = 378``); percent unexplained
   variance on the validation data, one-step prediction and free-run simulation; and a noisy sensitivity run
   (white noise of standard deviation ``noise_std`` on every row's training outputs, ``noise_draws`` seeded
   draws, the clean validation data scored; the ordering counted over the draws).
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
of occupied cells of a ``cells x cells`` grid, box filling: the share of points within 10 % of each edge) of
the column's third-cycle outputs, in the fixed box ``C_y`` (points outside clipped onto it, their number
reported) and in each design's own bounding box (:func:`crident.signals.uniformity.own_box_uniformity`).
The claims page (:func:`claims`) states each claim in the thesis' words, how it was computed and whether it
holds; a claim whose definition we changed is reported as a changed claim.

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
from crident.executor import sweep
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
from crident.signals.layout import synthesize_lines
from crident.signals.metrics import i_eval
from crident.signals.uniformity import box_uniformity, own_box_uniformity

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
    Ns, ns : int
        Period and groups of ``m + 1`` harmonics of **every row** (min CF(u), min CF(y), Weyl: ``3 ns``
        harmonics each): the same number of points and of MoD regressor rows for every row.  Default 63 and 4
        (harmonics up to 12, 0.60 rad/min: the band of Table 8's 75 harmonics at ``Ns = 378``) on a sixth of
        the thesis' period: the two-sided ``L = 6`` Weyl designs through Ipopt at ``Ns = 126`` and 378 did not fit
        the time this run had on the shared machine (``benchmarks/results_table13.md``); ``Ns=378, ns=25,
        weyl_solver="reduced-newton"`` reaches the thesis' period.
    model_Ns, model_ns, polya_starts : int
        Period and zippered lines of Table 8's cases A and B whose column data the ARX and NARX are fitted on
        (Table 8's 378, 25, unchanged), Pólya starts of A.
    a_max_u : float
        Peak ``|u_j|`` of the min CF(u) row (Table 13: 0.0020): the min CF(u) design's inputs are scaled to it.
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
    val_Ns, val_top, val_box, val_seed : int, int, float, int
        The validation signal (:func:`validation_input`): period, highest harmonic (every harmonic
        ``1 .. val_top`` in both output directions), the peak ``|y|`` it is scaled to on the column, seed of its
        phases.
    noise_std : float
        Standard deviation of the white noise of the noisy sensitivity run (units of the scaled outputs), the
        same on every row's training outputs.
    noise_seed, noise_draws : int, int
        The noisy run is repeated for ``noise_draws`` noise draws, seeds ``noise_seed .. noise_seed +
        noise_draws - 1`` (draw ``j``: one generator of seed ``noise_seed + j`` drawn row after row); the
        sensitivity claim counts the draws in which the ordering holds.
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
    weyl_solver : str
        The backend of the Weyl designs (:func:`crident.solvers.solve`): ``"ipopt"`` (default) or a reduced-space
        one (``"reduced-al"``, ``"reduced-newton"``: no lifted NARX outputs; ``benchmarks/results_reduced_blocks.md``).
    weyl_options : dict
        Options of ``weyl_solver`` when it is not Ipopt (Ipopt takes ``ipopt_options``).
    reduced : bool
        The quick mode (``--quick``): short periods, small ``L``; the numbers do not compare with the thesis.
    """

    Ns: int = 63
    ns: int = 4
    model_Ns: int = 378
    model_ns: int = 25
    polya_starts: int = 50
    a_max_u: float = 0.0020
    weyl_L: int = 6
    weyl_eps: float = 1e-3
    box: float = 0.0085
    weyl_dy: tuple[float, ...] = (0.08, 0.008)
    weyl_amplitude: float = 4.0
    weyl_mean: bool = True
    val_Ns: int = 150
    val_top: int = 28
    val_box: float = 0.006
    val_seed: int = 1
    noise_std: float = 0.0005
    noise_seed: int = 7
    noise_draws: int = 5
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
    weyl_solver: str = "ipopt"
    weyl_options: dict[str, Any] = field(default_factory=dict)
    reduced: bool = False

    @classmethod
    def quick(cls) -> Settings:
        """Short periods (rows 36, models 60, validation 40), L = 1, short setpoint steps, two noise draws (tests, a
        first look)."""
        return cls(Ns=36, ns=3, model_Ns=60, model_ns=6, polya_starts=4, weyl_L=1, val_Ns=40, val_top=8,
                   step_samples=10, PH=15, MH=5, noise_draws=2, reduced=True, ipopt_options={"ipopt.max_iter": 400})

    def set_starts(self, n: int) -> None:
        """Use ``n`` starts (Pólya for A, Ipopt for the others)."""
        self.polya_starts = self.starts = int(n)

    def check(self) -> None:
        """Refuse bad settings (``InputError`` naming the field)."""
        for k in ("Ns", "ns", "model_Ns", "model_ns", "val_Ns", "val_top", "weyl_L", "step_samples", "PH",
                  "MH", "metric_L", "cells", "starts", "polya_starts", "k_min", "k_max", "nb", "nk", "mod_order"):
            require_int(k, getattr(self, k), 1)
        require_int("na", self.na, 0)
        require_int("noise_seed", self.noise_seed, 0)
        require_int("noise_draws", self.noise_draws, 1)
        if 2 * self.val_top >= self.val_Ns:
            raise InputError(f"val_top must be below val_Ns / 2 (the Nyquist harmonic), got {self.val_top} for "
                             f"val_Ns = {self.val_Ns}")
        for k in ("weyl_eps", "box", "val_box", "weyl_amplitude", "band", "a_max_u", "noise_std"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise InputError(f"{k} must be a finite number > 0, got {v!r}")
        if not self.weyl_dy or not all(np.isfinite(v) and v > 0 for v in self.weyl_dy):
            raise InputError(f"weyl_dy must be one or more finite |dy| limits > 0, got {self.weyl_dy!r}")
        if self.on_refused not in ("previous", "raise"):
            raise InputError(f"on_refused must be 'previous' or 'raise', got {self.on_refused!r}")
        require_bool("weyl_mean", self.weyl_mean)
        if not isinstance(self.weyl_solver, str) or self.weyl_solver not in solvers.available():
            raise InputError(f"weyl_solver must name a usable solver backend ({solvers.available()}), "
                             f"got {self.weyl_solver!r}")
        if not isinstance(self.weyl_options, dict):
            raise InputError(f"weyl_options must be a dict of backend options, got {type(self.weyl_options).__name__}")
        if self.val_box >= self.box:
            raise InputError(f"val_box must be below box ({self.box}): the validation signal has lower bounds, got "
                             f"{self.val_box}")
        if self.k_min > self.k_max:
            raise InputError(f"k_min ({self.k_min}) must not exceed k_max ({self.k_max})")
        if self.MH > self.PH:
            raise InputError(f"MH ({self.MH}) must not exceed PH ({self.PH})")

    def table8_settings(self) -> table8.Settings:
        """Table 8's settings of cases A and B at ``model_Ns``: the column data the models are fitted on."""
        return self._t8(self.model_Ns, self.model_ns)

    def rows_table8_settings(self) -> table8.Settings:
        """Table 8's settings at the rows' ``Ns``: the min CF(u) and min CF(y) rows of Table 13."""
        return self._t8(self.Ns, self.ns)

    def _t8(self, Ns: int, ns: int) -> table8.Settings:
        base = table8.Settings.quick_mode() if self.reduced else table8.Settings()
        return table8.Settings(**{**base.__dict__, "Ns": Ns, "ns": ns, "polya_starts": self.polya_starts,
                                  "starts": self.starts, "seed": self.seed, "cases": ("A", "B", "D"),
                                  "compare_pyomo": False, "mpc": False, "narx_source": "auto"})


# ------------------------------------------------------------------------------------------------ designs
def limits_of(row: str, s: Settings, dy: float | None = None) -> dict[str, float]:
    """The limits of a row (``A`` and the validation none, ``D`` Table 8's, Weyl with ``dy``)."""
    if row in ("A", "validation"):
        return {}
    if row == "D":
        return dict(table8.LIMITS)
    return {"max_du": table8.LIMITS["max_du"], "max_dy": float(dy if dy is not None else table8.LIMITS["max_dy"]),
            "max_abs_y": table8.LIMITS["max_abs_y"]}


def violations(y: np.ndarray, u: np.ndarray, limits: dict[str, float]) -> dict[str, float]:
    """Table 8's :func:`~crident.reproduce.table8.violations` with the row's own ``limits`` (the Weyl row of
    ``|dy| <= 0.08`` and the validation row differ from Table 8's); ``{}`` for a row without limits."""
    return table8.violations(y, u, limits) if limits else {}


def weyl_amplitude(s: Settings, models: dict[str, Any], gamma: float) -> float:
    """The largest amplitude of one Weyl line: ``s.weyl_amplitude`` times the correlated-line amplitude of the
    min CF(y) design's scaled modified zippered layout at the rows' ``Ns`` (``table8.layout("D")``)."""
    L = table8.layout("D", s.rows_table8_settings(), gamma, models["arx"])
    return float(s.weyl_amplitude * max(max(line.amplitude) for line in L.lines))


def weyl_formulation(s: Settings, narx: Any, amplitude: float, dy: float, *, Ns: int, ns: int, L: int,
                     box: float) -> F.Formulation:
    """The Weyl design (5.21), two-sided rows, with the NARX predictor (leading cycle), ``|du| <= 0.01``,
    ``|y| <= box``, ``|dy| <= dy``; the box ``C_y = box``."""
    lay = weyl_layout(2, Ns, T, ns, amplitude=amplitude)
    return weyl_design(lay, predictor=F.NARXPredictor(narx, transient="leading-cycle"), L=L, eps=s.weyl_eps,
                       box=box, max_abs_y=box, max_du=table8.LIMITS["max_du"], max_dy=dy, mean=s.weyl_mean)


def solve_weyl(f: F.Formulation, s: Settings, seed: int) -> solvers.Result:
    """Seeded Weyl starts scaled into the limits and made feasible (:func:`crident.formulations.weyl_feasible_starts`:
    the predictor's lifted outputs and ``t`` at the start's own largest Weyl sum, so that Ipopt starts feasible),
    solved by ``s.weyl_solver`` (Ipopt by default, with ``s.ipopt_options``; another backend with
    ``s.weyl_options``), the best verified kept."""
    x0 = weyl_feasible_starts(f, s.starts, seed=seed)
    opts = s.ipopt_options if s.weyl_solver == "ipopt" else s.weyl_options
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.SolveWarning)
        return solvers.solve(f, s.weyl_solver, starts=s.starts, seed=seed, x0=x0 if s.starts > 1 else x0[0],
                             options=dict(opts) or None)


# ------------------------------------------------------------------------------------------------ metrics
def uniformity(y: np.ndarray, box: float, s: Settings) -> dict[str, Any]:
    """Uniformity metrics of outputs ``y`` (N, 2) mapped to the unit box by (5.18) with ``C_y = box``; points
    outside are clipped onto the box (their number is ``outside``):
    :func:`crident.signals.uniformity.box_uniformity`."""
    return box_uniformity(y, box, L=s.metric_L, cells=s.cells)


def uniformity_own_box(y: np.ndarray, s: Settings) -> dict[str, Any]:
    """Uniformity metrics of outputs ``y`` (N, 2) in their own bounding box
    (:func:`crident.signals.uniformity.own_box_uniformity`): how evenly a design fills the region it reaches,
    whether or not that region fills the fixed box."""
    return own_box_uniformity(y, L=s.metric_L, cells=s.cells)


def scale_to_peak(u: np.ndarray, peak: float) -> np.ndarray:
    """Each column of ``u`` scaled so that its largest ``|u_j|`` is ``peak`` (the crest factor is unchanged)."""
    u = np.asarray(u, dtype=float)
    top = np.abs(u).max(axis=0)
    if not np.all(top > 0):
        raise InputError("scale_to_peak: every input channel must be nonzero")
    return u * (float(peak) / top)[None, :]


def validation_input(s: Settings, gain: np.ndarray) -> np.ndarray:
    """The validation input, one period ``(val_Ns, 2)`` at unit scale, independent of every training design:
    two output-space multisines ``v_c`` with every harmonic ``1 .. val_top``, equal amplitudes and independent
    phases uniform on ``[0, 2 pi)`` (seed ``val_seed``), mapped to the inputs by the inverse steady-state gain,
    ``u = gain^-1 v``, so that both output directions (high and low gain) are excited.

    Parameters
    ----------
    s : Settings
        ``val_Ns``, ``val_top``, ``val_seed``.
    gain : numpy.ndarray, shape (2, 2)
        Steady-state gain (the ARX model's of the model data).

    Returns
    -------
    numpy.ndarray, shape (val_Ns, 2)
        Each output-space multisine has peak 1 before the gain's inverse.
    """
    K = np.asarray(gain, dtype=float)
    if K.shape != (2, 2) or not np.all(np.isfinite(K)) or abs(np.linalg.det(K)) < 1e-12 * np.abs(K).max() ** 2:
        raise InputError(f"gain must be a finite invertible 2 x 2 matrix, got {K.tolist()}")
    rng = np.random.default_rng(s.val_seed)
    idx = np.arange(1, s.val_top + 1)
    coef = np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, size=(idx.size, 2)))
    v = synthesize_lines(idx, s.val_Ns, coef)
    v = v / np.abs(v).max(axis=0)[None, :]
    return np.linalg.solve(K, v.T).T


def validation_run(col: Any, u_unit: np.ndarray, s: Settings, rounds: int = 4) -> tuple[ExperimentRecord, float]:
    """The validation input scaled on the column until the last cycle's largest ``|y|`` is ``val_box``
    (``rounds`` fixed-point steps ``c <- c val_box / max |y|``, the column being nonlinear; the scale returned)."""
    c = s.val_box / 0.01
    run = table8.run_on_column("validation", col, {"u": c * u_unit})
    for _ in range(rounds):
        top = float(np.abs(run.cycle(-1)[1]).max())
        c *= s.val_box / top
        run = table8.run_on_column("validation", col, {"u": c * u_unit})
    return run, c


def measurement(run: ExperimentRecord, s: Settings) -> dict[str, Any]:
    """What a row's column data give the MoD estimator (the explanation of the variances by measurement): the
    points per cycle, the training regressor rows, the input rms and peak, the output range and the box filling
    in the fixed box."""
    u, y = run.cycle(-1)
    fill = box_uniformity(y, s.box, L=1, cells=1)
    return {"points": int(y.shape[0]), "regressor_rows": 2 * int(run.period),
            "u_rms": np.sqrt(np.mean(u**2, axis=0)).tolist(), "u_peak": np.abs(u).max(axis=0).tolist(),
            "y_rms": np.sqrt(np.mean(y**2, axis=0)).tolist(), "y_min": y.min(axis=0).tolist(),
            "y_max": y.max(axis=0).tolist(), "edge_shares": fill["edge_shares"],
            "min_edge_share": fill["min_edge_share"], "outside": fill["outside"]}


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
            "uniformity_own_box": uniformity_own_box(actual["y"], s),
            "uniformity_predictor": uniformity(cycle["y"], s.box, s) if "y" in cycle else None,
            **extra}


def weyl_task(task: tuple[F.Formulation, Settings]) -> tuple[solvers.Result, float]:
    """One Weyl row's design, ``(formulation, settings)`` -> ``(result, wall seconds)`` (:func:`solve_weyl` at the
    settings' seed; a task of :func:`crident.executor.sweep`)."""
    f, s = task
    t0 = time.perf_counter()
    res = solve_weyl(f, s, s.seed)
    return res, time.perf_counter() - t0


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the chain (module notes); write ``table13.json``, ``table13.md``, the CSVs and the PNGs.

    Returns the design rows (also under ``"rows"`` in the JSON)."""
    s = settings or Settings()
    s.check()
    out = Path(out_dir)
    t_start = time.perf_counter()
    t8, t8r = s.table8_settings(), s.rows_table8_settings()
    col = table8.column()
    thesis = paper_rows()
    rows: list[dict[str, Any]] = []
    runs: dict[str, ExperimentRecord] = {}
    cycles: dict[str, dict[str, np.ndarray]] = {}
    n_weyl = len(s.weyl_dy)
    steps = 3 + n_weyl + 1 + 1 + 2 + n_weyl
    with progress_bar(progress, steps, NAME, unit="step") as bar, interrupt.activity(NAME):
        def tick(what: str) -> None:
            if bar is not None:
                bar.set_postfix_str(what)
                bar.update(1)

        # the models: Table 8's cases A and B at model_Ns (Table 8's pipeline, unchanged)
        resM = table8.design("A", t8, {}, 15.0)
        runM = table8.run_on_column("A", col, {k: np.asarray(v) for k, v in resM.signals.items()})
        kept = runM.cycles(table8.SKIP)
        models = table8.fit_models(kept.u, kept.y, "auto")
        K = np.asarray(models["arx"].gain())
        gamma = float(round(gamma_range(K, [1.0, 1.0])[1]))
        resB = table8.design("B", t8, models, gamma)
        cycB = {k: np.asarray(v) for k, v in resB.signals.items()}
        runB = table8.run_on_column("B", col, cycB)
        keptB = runB.cycles(table8.SKIP)
        table8.refit_for_loop(models, keptB.u, keptB.y, "B", t8, gamma)
        narx = models["narx"]
        tick("models (A, B at model_Ns)")
        # A: min CF(u), standard zippered, at the rows' Ns, scaled to Table 13's peak |u|
        t0 = time.perf_counter()
        resA = table8.design("A", t8r, {}, 15.0)
        secs = time.perf_counter() - t0
        peak_before = np.abs(np.asarray(resA.signals["u"])).max(axis=0).tolist()
        cycA = {"u": scale_to_peak(np.asarray(resA.signals["u"]), s.a_max_u)}  # no model: no predicted y
        runA = table8.run_on_column("A", col, cycA)
        rows.append(_design_row("A", f"min CF(u), standard zippered (Table 8 case A), |u| scaled to {s.a_max_u:g}",
                                resA, cycA, runA, {}, s.box, s, secs,
                                {"paper": thesis["A"], "scaled": {"peak_u_designed": peak_before,
                                                                   "peak_u": s.a_max_u}}))
        runs["A"], cycles["A"] = runA, cycA
        tick("A")
        # D: min CF(y), modified zippered, NARX
        t0 = time.perf_counter()
        resD = table8.design("D", t8r, models, gamma)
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
        fs = [weyl_formulation(s, narx, amp, dy, Ns=s.Ns, ns=s.ns, L=s.weyl_L, box=s.box) for dy in s.weyl_dy]
        solved = sweep(weyl_task, [(f, s) for f in fs], desc="table13 Weyl designs")
        for dy, f, (res, secs) in zip(s.weyl_dy, fs, solved, strict=True):
            name = f"weyl_dy{dy:g}"
            if not res.feasible:
                warnings.warn(f"table13 {name}: the design is not feasible ({res.status}); it is run anyway",
                              stacklevel=2)
            cyc = {k: np.asarray(v) for k, v in res.signals.items()}
            run = table8.run_on_column(name, col, cyc)
            rows.append(_design_row(name, f"Weyl data-centric design, NARX prediction, |dy| <= {dy:g}", res, cyc, run,
                                    limits_of("weyl", s, dy), s.box, s, secs,
                                    {"paper": thesis["weyl"], "printed_dy": dy == 0.08,
                                     "weyl": {"L": s.weyl_L, "eps": s.weyl_eps, "box": s.box, "Ns": s.Ns,
                                              "ns": s.ns, "line_amplitude": amp, "two_sided": True,
                                              "n_lines": f.signal.layout.n_lines,
                                              "iterations": res.iterations}}))
            runs[name], cycles[name] = run, cyc
            tick(name)
        # validation data: a random-phase multisine in both output directions, its own period, no design
        t0 = time.perf_counter()
        u_unit = validation_input(s, K)
        runV, scaleV = validation_run(col, u_unit, s)
        secsV = time.perf_counter() - t0
        cycV = {"u": scaleV * u_unit}
        keptV = runV.cycles(table8.SKIP)
        u_val, y_val = keptV.u, keptV.y
        val_row = {"row": "validation", "title": f"validation: random-phase multisine, harmonics 1..{s.val_top} of "
                   f"Ns = {s.val_Ns} in both output directions (inverse ARX gain), seed {s.val_seed}, scaled to "
                   f"peak |y| {s.val_box:g} on the column", "Ns": s.val_Ns, "scale": scaleV,
                   "solve_seconds": secsV, "limits": {}, "violations_column": {},
                   "metrics": table8.signal_metrics(dict(zip(("u", "y"), runV.cycle(-1), strict=True))),
                   "uniformity_column": uniformity(runV.cycle(-1)[1], s.box, s),
                   "uniformity_own_box": uniformity_own_box(runV.cycle(-1)[1], s),
                   "uniformity_val_box": uniformity(runV.cycle(-1)[1], s.val_box, s),
                   "measurement": measurement(runV, s)}
        tick("validation")
        # MoD models and their validation; the noisy sensitivity run
        mods: dict[str, MoDModel] = {}
        preds: dict[str, dict[str, np.ndarray]] = {}
        noise_seeds = [s.noise_seed + j for j in range(s.noise_draws)]
        noise_rngs = [np.random.default_rng(seed) for seed in noise_seeds]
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
            draws = []
            for seed, rng in zip(noise_seeds, noise_rngs, strict=True):
                y_noisy = y_tr + rng.normal(0.0, s.noise_std, size=y_tr.shape)
                modn, _ = fit_mod(u_tr, y_noisy, s)
                ypn = modn.predict(u_val, y_val)
                ysn = modn.simulate(u_val, y_val[:modn.n0])
                ysn[:modn.n0] = np.nan
                draws.append({"seed": seed, "unexplained_variance_predict_pct": i_eval(y_val, ypn).tolist(),
                              "unexplained_variance_simulate_pct": i_eval(y_val, ysn).tolist()})
            row["mod_noisy"] = {"noise_std": s.noise_std, "noise_seed": s.noise_seed, "noise_seeds": noise_seeds,
                                "snr_db": (20 * np.log10(np.std(y_tr, axis=0) / s.noise_std)).tolist(),
                                **{k: np.median([d[k] for d in draws], axis=0).tolist() for k in NOISY_KEYS},
                                "draws": draws}
            row["measurement"] = measurement(runs[name], s)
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
    doc["setup_checks"] = setup_checks(doc)
    doc["wall_seconds"] = time.perf_counter() - t_start
    write_json(out / f"{NAME}.json", doc)
    atomic_write_text(out / f"{NAME}.md", report_markdown(doc))
    return rows


NOISY_KEYS = ("unexplained_variance_predict_pct", "unexplained_variance_simulate_pct")
"""The per-draw results of the noisy run (``mod_noisy["draws"]``); ``mod_noisy[key]`` is their median over the draws,
per output."""


def noisy_ordering_holds(rows: dict[str, dict[str, Any]], w: str, key: str) -> list[bool]:
    """Per noise draw of the noisy run: whether Weyl row ``w`` < min CF(y) (``D``) < min CF(u) (``A``) on ``key``
    (one of :data:`NOISY_KEYS`), both outputs."""
    per = {k: rows[k]["mod_noisy"]["draws"] for k in ("A", "D", w)}
    return [all(per[w][j][key][i] < per["D"][j][key][i] < per["A"][j][key][i] for i in range(2))
            for j in range(len(per[w]))]


def choices(s: Settings) -> dict[str, str]:
    """Every choice the thesis leaves open, as stated in the JSON and the Markdown."""
    return {
        "column": "scaled to the thesis gain (2.133) as Table 8 (table8.column)",
        "equal_Ns": f"every row (min CF(u), min CF(y), Weyl) at Ns = {s.Ns}, ns = {s.ns} ({3 * s.ns} harmonics): the "
                    f"same {s.Ns} points per cycle and {2 * s.Ns} MoD regressor rows; the thesis' Ns = 378 is reached "
                    "with weyl_solver = reduced-newton (not the default yet)",
        "models": f"the ARX and NARX from Table 8's cases A and B at Ns = {s.model_Ns}, ns = {s.model_ns} "
                  "(Table 8's pipeline, unchanged)",
        "A": f"Table 8's case A design (min CF(u), standard zippered) at Ns = {s.Ns}, each input scaled to peak "
             f"|u| = {s.a_max_u:g} (Table 13's 0.0020; Table 8's case A is larger)",
        "D": f"Table 8's case D design (min CF(y), modified zippered, NARX) at Ns = {s.Ns}",
        "weyl_dy": f"|dy| <= {', '.join(f'{v:g}' for v in s.weyl_dy)}: 0.08 is printed in Table 13, 0.008 (Table 8's "
                   "value) is probably intended; both run",
        "weyl": f"L = {s.weyl_L}, eps = {s.weyl_eps:g} (the thesis' L_good and epsilon), two-sided rows "
                "|S_cos|, |S_sin| <= t over the full W (the print's one-sided rows are a slip)"
                f"{' on the sums divided by N (mean=True)' if s.weyl_mean else ''}, "
                f"box C_y = {s.box:g} = the |y| limit, Ns = {s.Ns}, {3 * s.ns} harmonics "
                f"(ns = {s.ns}), every amplitude and phase free, line amplitude <= {s.weyl_amplitude:g} x the "
                "min CF(y) layout's correlated-line amplitude; NARX predictor with a leading cycle (two cycles from "
                "a zero past, the second published and limited)",
        "validation": f"independent of every training design: a random-phase multisine, harmonics 1..{s.val_top} of "
                      f"its own period Ns = {s.val_Ns}, equal amplitudes, phases seeded ({s.val_seed}), in both "
                      "output directions (inverse ARX gain), no optimisation and no NARX; scaled on the column to "
                      f"peak |y| = {s.val_box:g} (the thesis: lower magnitude bounds); its column response, cycles 2-3",
        "mod": f"NARX regressors na = {s.na}, nb = {s.nb}, nk = {s.nk}; local order {s.mod_order}, k_min = {s.k_min}, "
               f"k_max = {s.k_max} capped at the record's regressor rows ({2 * s.Ns} for every row at Ns = {s.Ns}; "
               "the thesis' 756 = 2 x 378), tricube kernel, GCV; training record: the last 2 Ns + n0 samples of the "
               "column run; unexplained variance on the validation record, one-step prediction and free-run "
               "simulation",
        "noisy": f"sensitivity: white noise of standard deviation {s.noise_std:g} on every row's training outputs, "
                 f"{s.noise_draws} draws (seeds {s.noise_seed}..{s.noise_seed + s.noise_draws - 1}), the MoD "
                 "refitted per draw, scored on the clean validation data (Chapter 5 itself adds no noise)",
        "modmpc": f"PH = {s.PH}, MH = {s.MH}, Ywt = {list(s.Ywt)}, Uwt = {list(s.Uwt)}, no limits, state 'measured', "
                  f"a refused local model -> {s.on_refused!r}; "
                  f"setpoints {list(SETPOINTS)} each held {s.step_samples} samples ({s.step_samples * T:g} min); "
                  f"settling band {100 * s.band:g} % of the step; interaction = largest |y - r| of an output "
                  "without a step, % of the largest step",
        "uniformity": f"column outputs of the third cycle mapped to the box C_y = {s.box:g} (5.18), points outside "
                      f"clipped onto it, and in each design's own bounding box; largest |Weyl sum|/N over "
                      f"W({s.metric_L}), L2-star (Warnock), occupied share of {s.cells} x {s.cells} cells, box "
                      "filling (share of points within 10 % of each edge; a uniform set: 0.1)",
    }


# ------------------------------------------------------------------------------------------------- claims
CLOSE_FACTOR = 2.0
""""Close to" a printed value: within this factor of it (the magnitude claims of Section 4.2)."""


def _uniform_better(w: dict[str, Any], d: dict[str, Any]) -> bool:
    return bool(w["largest_weyl_sum"] < d["largest_weyl_sum"] and w["l2_star"] < d["l2_star"]
                and w["occupancy"] > d["occupancy"])


def claims(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """The claims of Section 4 in the thesis' words, each with how we computed it, our numbers and a verdict
    computed from ``doc``'s numbers: ``holds``, ``does not hold``, ``not computed``, or ``holds only with a
    change`` (the change stated).  A claim whose definition we changed is a separate entry with ``changed`` True.
    Sensitivity checks that are not the thesis' claims carry ``kind = "sensitivity"``."""
    rows = {r["row"]: r for r in doc["rows"]}
    weyls = [k for k in rows if k.startswith("weyl")]
    out: list[dict[str, Any]] = []

    def add(w: str | None, words: str, where: str, computed: str, ours: Any, holds: bool | None, *,
            changed: bool = False, kind: str = "thesis", change: str | None = None) -> None:
        verdict = "holds" if holds else ("does not hold" if holds is not None else "not computed")
        if holds and change:
            verdict = f"holds only with a change: {change}"
        out.append({"row": w, "claim": words, "where": where, "computed": computed, "ours": ours,
                    "verdict": verdict, "changed": changed, "kind": kind})

    d = rows["D"]
    for w in weyls:
        for key, box in (("uniformity_column", f"the fixed box C_y = {doc['settings']['box']:g}"),
                         ("uniformity_own_box", "each design's own bounding box")):
            u, ud = rows[w][key], d[key]
            add(w, "the use of the Weyl-based criterion results in a much more uniformly distributed coverage of "
                "the state-space", "Section 4.1, Figures 111 a-b",
                f"column outputs (third cycle) of the Weyl row against min CF(y) in {box}: lower largest |S|/N over "
                f"W({doc['settings']['metric_L']}), lower L2-star and higher occupancy, all three",
                {k: {"weyl": u[k], "min CF(y)": ud[k]} for k in ("largest_weyl_sum", "l2_star", "occupancy",
                                                                 "min_edge_share")},
                _uniform_better(u, ud))
    for w in weyls:
        cw = [rows[w]["metrics"][f"y{i}"]["CF"] for i in (1, 2)]
        cd = [d["metrics"][f"y{i}"]["CF"] for i in (1, 2)]
        add(w, "the improvement in output state space uniformity is obtained at the cost of higher crest factor",
            "Section 4.1, Table 13 (y CF 1.79 / 1.76 against 1.30 / 1.31)",
            "the column outputs' crest factors of the Weyl row above min CF(y)'s, both outputs",
            {"weyl": cw, "min CF(y)": cd}, all(a > b for a, b in zip(cw, cd, strict=True)))
    modes = (("one-step prediction", "unexplained_variance_predict_pct"),
             ("free-run simulation", "unexplained_variance_simulate_pct"))
    for mode, key in modes:
        v = {k: rows[k]["mod"][key] for k in rows}
        others = [k for k in rows if k != "A"]
        add("A", "data resulting from the min CF(u) signal based on the standard zippered spectrum provides the "
            "worst results of all three cases considered ... it results in the poorest prediction on the "
            "validation data set", "Section 4.2, Figure 113",
            f"MoD percent unexplained variance on the validation data ({mode}): min CF(u)'s the largest of every "
            "row, both outputs", v, all(v["A"][i] > v[k][i] for k in others for i in range(2)))
    for w in weyls:
        for mode, key in modes:
            v = {k: rows[k]["mod"][key] for k in ("A", "D", w)}
            add(w, "the MoD model estimated from the Weyl-based approach results in the most accurate predictions "
                "of all signals considered", "Section 4.2, Figure 115",
                f"MoD percent unexplained variance on the validation data ({mode}): the Weyl row below min CF(y) "
                "and min CF(u), both outputs", v,
                all(v[w][i] < v["D"][i] and v[w][i] < v["A"][i] for i in range(2)))
    for w in weyls:
        vw, vd = rows[w]["mod"][modes[0][1]], d["mod"][modes[0][1]]
        close = all(1 / CLOSE_FACTOR <= x / 0.09 <= CLOSE_FACTOR for x in vw) and \
            all(1 / CLOSE_FACTOR <= x / 0.5 <= CLOSE_FACTOR for x in vd)
        add(w, "a percent unexplained variance close to 0.09% (Weyl) ... of 0.5% (min CF(y))",
            "Section 4.2, Figures 114-115",
            f"one-step unexplained variance within a factor {CLOSE_FACTOR:g} of 0.09 % (Weyl) and of 0.5 % "
            "(min CF(y)), both outputs (the measured causes of the gap: the section on the MoD variance gap)",
            {"weyl": vw, "min CF(y)": vd}, close)
    for w in weyls:
        for mode, key in modes:
            v = {k: rows[k]["mod_noisy"][key] for k in ("A", "D", w)}
            per = noisy_ordering_holds(rows, w, key)
            seeds = rows[w]["mod_noisy"]["noise_seeds"]
            add(w, "sensitivity, not a thesis claim: the ordering Weyl < min CF(y) < min CF(u) survives measurement "
                "noise", "noisy sensitivity run",
                f"MoD refitted on training outputs with white noise (std {rows[w]['mod_noisy']['noise_std']:g}), "
                f"scored on the clean validation data ({mode}), both outputs, in each of {len(per)} noise draws "
                f"(seeds {seeds[0]}..{seeds[-1]}): holds in {sum(per)} of {len(per)} draws (the verdict: every "
                "draw; ours: the medians over the draws)", v, all(per), kind="sensitivity")
            out[-1].update(seeds=len(per), holds_in=int(sum(per)))
    ma = rows["A"].get("modmpc", {})
    add("A", "the min CF(u) MoD model was not considered in the closed-loop evaluation because a stable controller "
        "response could not be obtained", "Section 4.2",
        "MoD-MPC of min CF(u)'s model on the column over the setpoint series: the claim holds when the loop could "
        "not be run or was not stable (the column stopped, the response diverged)",
        {"stable": ma.get("stable"), "failed": ma.get("failed"), "refused_steps": ma.get("refused_steps")},
        not ma.get("stable"))
    if ma.get("summary"):
        add("A", "changed claim (not the thesis'): min CF(u)'s MoD-MPC leaves a setpoint step unsettled",
            "Section 4.2, our widened reading",
            f"a step counts as unsettled when an output with a step is not within {100 * doc['settings']['band']:g} "
            "% of it by the end of the step",
            {"unsettled": ma["summary"]["unsettled"], "stable": ma.get("stable")},
            ma["summary"]["unsettled"] > 0, changed=True)
    md = d.get("modmpc", {})
    for w in weyls:
        mw = rows[w].get("modmpc", {})
        refused = {"min CF(y)": md.get("refused_steps"), "weyl": mw.get("refused_steps")}
        need = [k for k, v in refused.items() if v]
        kept = ", ".join(f"{refused[k]} step(s) of {k}" for k in need)
        change = f"on_refused='previous' kept the previous local model at {kept}" if need else None
        add(w, "While stable responses are obtained in both cases", "Section 4.2, Figure 116",
            "MoD-MPC of the min CF(y) and the Weyl models on the column: both loops ran to the end and stayed "
            "bounded (LoopResult.stable)",
            {"min CF(y)": {"stable": md.get("stable"), "failed": md.get("failed"),
                           "refused_steps": refused["min CF(y)"]},
             "weyl": {"stable": mw.get("stable"), "failed": mw.get("failed"), "refused_steps": refused["weyl"]}},
            bool(md.get("stable") and mw.get("stable")), change=change)
        keys = ("mean_settling_time", "mean_overshoot_pct", "mean_interaction_pct")
        computed = ("means over the setpoint steps of the settling time (an unsettled step counts as its whole "
                    "length), overshoot and interaction, the Weyl model's all three below min CF(y)'s")
        words = ("the MoD-MPC controller relying on the Weyl-based data shows faster settling time, less overshoot, "
                 "and less interaction than the one resulting from the min CF(y) MoD model")
        if not (md.get("summary") and mw.get("summary")):
            add(w, words, "Section 4.2, Figure 116", computed, {"weyl_failed": mw.get("failed"),
                                                                 "min CF(y)_failed": md.get("failed")}, None)
            continue
        sw, sd = mw["summary"], md["summary"]
        add(w, words, "Section 4.2, Figure 116", computed, {k: {"weyl": sw[k], "min CF(y)": sd[k]} for k in keys},
            all(sw[k] < sd[k] for k in keys), change=change)
    return out


def setup_checks(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """The equal-terms checks: every row the same number of points and MoD regressor rows, ``k_max`` as capped,
    the validation signal's period and design apart from every row's."""
    rows = doc["rows"]
    pts = {r["row"]: r["measurement"]["points"] for r in rows}
    kmax = {r["row"]: r["mod"]["k_max"] for r in rows}
    val = doc["validation"]
    return [{"check": "every row has the same number of points per cycle", "ours": pts,
             "holds": len(set(pts.values())) == 1},
            {"check": f"every row has the same k_max (capped at the regressor rows; thesis {doc['settings']['k_max']})",
             "ours": kmax, "holds": len(set(kmax.values())) == 1},
            {"check": "the validation signal's period differs from every row's (no shared grid or design)",
             "ours": {"validation": val["Ns"], "rows": sorted(set(pts.values()))},
             "holds": all(val["Ns"] != n for n in pts.values())}]


def _thesis_rms(p: dict[str, Any], sig: str) -> float | None:
    v = p.get(sig)
    return None if not v else float(max(abs(v["max"]), abs(v["min"])) / v["CF"])


def report_markdown(doc: dict[str, Any]) -> str:
    """The claims page: the setup, Table 13 ours beside the thesis, the Weyl rows beside the thesis, verification
    and violations, uniformity (fixed and own box), MoD and its variance gap by measurement, the noisy run,
    MoD-MPC, and the claims in the thesis' words with their verdicts."""
    st = doc["settings"]
    lines = ["# Table 13: min CF(u), min CF(y) and Weyl designs on the Weischedel-McAvoy column; MoD and MoD-MPC",
             ""]
    if st.get("reduced"):
        lines += ["**Quick mode**: shortened periods, small L; the numbers do not compare with the thesis.", ""]
    lines += [f"Every row at Ns = {st['Ns']} (the same number of points; k_max capped at {2 * st['Ns']} for every "
              f"row against the thesis' 756 = 2 x 378: the thesis' Ns = 378 is reached with weyl_solver = "
              "reduced-newton, not the default yet). The Weyl "
              "rows are two-sided: the one-sided rows of (5.21) are a slip in the print (they come from (5.7)-(5.8), "
              "whose limits are 0; the text minimises \"the sum\" and makes it \"small enough\", a size, not a "
              "sign; Weyl's criterion reads only abs S(l); with W symmetric the printed sine rows are two-sided in "
              "effect, the cosine rows bound only from above, so a cosine sum near -N passes every row).", ""]
    lines += ["## Choices", ""] + [f"- **{k}**: {v}" for k, v in doc["choices"].items()]
    lines += [f"- **NARX data**: {doc['models']['narx_source']} ({doc['models']['rule']})", ""]
    lines += ["## Equal terms", ""] + [f"- {c['check']}: {short(c['ours'])} -> **{c['holds']}**"
                                       for c in doc.get("setup_checks", [])] + [""]
    header = ["row", "signal", "CF", "paper", "PIPS", "paper", "max_dx", "paper", "max", "paper", "min", "paper"]
    body = []
    for r in [*doc["rows"], doc["validation"]]:
        for k, sig in enumerate(("u1", "u2", "y1", "y2")):
            m, p = r["metrics"][sig], (r.get("paper") or {}).get(sig, {})
            body.append([r["row"] if k == 0 else "", sig, m["CF"], p.get("CF"), m["PIPS"], p.get("PIPS"),
                         m["max_dx"], p.get("max_dx"), m["max"], p.get("max"), m["min"], p.get("min")])
    lines += ["## Table 13 on the column's response (third cycle), ours beside the thesis", "",
              markdown_table(header, body), ""]
    wb = []
    for r in doc["rows"]:
        if not r["row"].startswith("weyl"):
            continue
        u, p = r["uniformity_column"], r.get("paper") or {}
        wb.append([r["row"], u["largest_weyl_sum"], "not printed", u["min_edge_share"], short(u["edge_shares"]),
                   f"{r['metrics']['y1']['min']:.4g}..{r['metrics']['y1']['max']:.4g}",
                   f"{p['y1']['min']:g}..{p['y1']['max']:g}",
                   f"{r['metrics']['y2']['min']:.4g}..{r['metrics']['y2']['max']:.4g}",
                   f"{p['y2']['min']:g}..{p['y2']['max']:g}",
                   f"{r['metrics']['y1']['CF']:.3g} / {r['metrics']['y2']['CF']:.3g}",
                   f"{p['y1']['CF']:g} / {p['y2']['CF']:g}"])
    lines += ["## The Weyl rows beside the thesis (column outputs, fixed box)", "",
              "Box filling: the share of points within 10 % of each edge of the box ([lower, upper] per output; a "
              "uniform set 0.1 each). The thesis prints no Weyl sum or filling share; its outputs reach 0.0082-0.0084 "
              "of the 0.0085 box.", "",
              markdown_table(["row", "largest abs S / N", "thesis", "min edge share", "edge shares", "y1 range",
                              "thesis y1", "y2 range", "thesis y2", "CF(y1) / CF(y2)", "thesis"], wb), ""]
    vb = []
    for r in doc["rows"]:
        vp, vc = r.get("violations_predictor") or {}, r.get("violations_column") or {}
        vb.append([r["row"], r["status"], r["feasible"], r["verification"]["max_residual"], r["objective"],
                   max(vp.values()) if vp else None, vc.get("du"), vc.get("dy"), vc.get("abs_y"), r["solve_seconds"]])
    lines += ["## Designs verified against their own predictors; limit excess on the predictor and the column", "",
              markdown_table(["row", "status", "feasible", "max residual", "objective", "predictor excess",
                              "column du excess", "column dy excess", "column |y| excess", "solve s"], vb), ""]
    ub = []
    for r in [*doc["rows"], doc["validation"]]:
        f, o = r["uniformity_column"], r["uniformity_own_box"]
        ub.append([r["row"], f["N"], f["largest_weyl_sum"], f["l2_star"], f["occupancy"], f["min_edge_share"],
                   f["outside"], o["largest_weyl_sum"], o["l2_star"], o["occupancy"], o["min_edge_share"]])
    lines += [f"## Uniformity of the column's outputs: the fixed box C_y = {st['box']:g} and each design's own "
              "bounding box", "",
              markdown_table(["row", "points", "max abs S / N (fixed)", "L2-star (fixed)", "occupancy (fixed)",
                              "min edge share (fixed)", "outside (clipped)", "max abs S / N (own)", "L2-star (own)",
                              "occupancy (own)", "min edge share (own)"], ub), ""]
    mb = [[r["row"], *r["mod"]["unexplained_variance_predict_pct"], *r["mod"]["unexplained_variance_simulate_pct"],
           r["mod"]["k_max"]] for r in doc["rows"]]
    lines += ["## MoD models: percent unexplained variance on the validation data (thesis: Weyl 0.09 %, "
              "min CF(y) 0.5 %)", "",
              markdown_table(["row", "predict y1", "predict y2", "simulate y1", "simulate y2", "k_max"], mb), ""]
    gb = []
    for r in doc["rows"]:
        m, p = r["measurement"], r.get("paper") or {}
        th = [_thesis_rms(p, f"u{j}") for j in (1, 2)]
        gb.append([r["row"], m["points"], r["mod"]["k_max"], short(m["u_rms"]), short(th) if th[0] else "",
                   short(m["y_rms"]), m["min_edge_share"], r["uniformity_column"]["occupancy"],
                   short(r["mod"]["unexplained_variance_predict_pct"])])
    lines += ["## The MoD variance gap, by measurement", "",
              "Chapter 5 adds no noise, and neither does this run (the noisy run below is a sensitivity check), so "
              "noise does not explain our variances' distance from the thesis'. What differs, measured: the inputs "
              "(rms ours against the thesis' max / CF), how far the outputs fill the box (the smallest edge share, "
              "the occupancy) and the record (points per cycle, k_max: 2 x 378 = 756 in the thesis).", "",
              markdown_table(["row", "points", "k_max", "u rms", "thesis u rms (max / CF)", "y rms",
                              "min edge share", "occupancy", "one-step % (y1, y2)"], gb), ""]
    nb = []
    for r in doc["rows"]:
        mn = r["mod_noisy"]
        rng_ = {k: np.asarray([d[k] for d in mn["draws"]]) for k in NOISY_KEYS}
        nb.append([r["row"], short(mn["snr_db"]),
                   *[f"{mn[k][i]:.4g} ({rng_[k][:, i].min():.4g}..{rng_[k][:, i].max():.4g})"
                     for k in NOISY_KEYS for i in range(2)]])
    held = [f"{cl['row']} ({'one-step' if 'one-step' in cl['computed'] else 'free-run'}): {cl['holds_in']} of "
            f"{cl['seeds']}" for cl in doc["claims"] if cl["kind"] == "sensitivity"]
    lines += [f"## Noisy sensitivity run: white noise of std {st['noise_std']:g} on every row's training outputs, "
              f"clean validation, {len(doc['rows'][0]['mod_noisy']['draws'])} noise draws", "",
              "Median over the draws (smallest..largest), percent unexplained variance. The ordering Weyl < min "
              f"CF(y) < min CF(u) on both outputs holds in: {'; '.join(held)} draws.", "",
              markdown_table(["row", "SNR dB (y1, y2)", "predict y1", "predict y2", "simulate y1", "simulate y2"], nb),
              ""]
    pb = []
    for r in doc["rows"]:
        m = r["modmpc"]
        if m.get("summary"):
            sm = m["summary"]
            pb.append([r["row"], m["stable"], m.get("refused_steps"), sm["mean_settling_time"], sm["unsettled"],
                       sm["mean_overshoot_pct"], sm["mean_interaction_pct"], m.get("failed") or ""])
        else:
            pb.append([r["row"], m["stable"], m.get("refused_steps"), None, None, None, None, m.get("failed") or ""])
    lines += ["## MoD-MPC on the column (setpoint series)", "",
              markdown_table(["row", "stable", "refused local models", "mean settling (min)", "unsettled steps",
                              "mean overshoot %", "mean interaction %", "failure"], pb), ""]
    for r in doc["rows"]:
        stp = r["modmpc"].get("steps")
        if not stp:
            continue
        sb = [[x["step"], x["r"], x.get("settling_time"), x.get("overshoot_pct"), x.get("interaction_pct")]
              for x in stp]
        lines += [f"### {r['row']}", "", markdown_table(["step", "r", "settling (min)", "overshoot %",
                                                          "interaction %"], sb), ""]
    lines += ["## Claims of Section 4, in the thesis' words", "",
              "Each claim holds or fails as stated; a claim whose definition we changed is listed as a changed claim; "
              "sensitivity checks are not the thesis' claims.", ""]
    for cl in doc["claims"]:
        tag = " (changed claim)" if cl["changed"] else (" (sensitivity)" if cl["kind"] == "sensitivity" else "")
        lines.append(f"- {cl['row'] or ''}{tag}: \"{cl['claim']}\" ({cl['where']}). Computed: {cl['computed']}. "
                     f"Ours: {short(cl['ours'])} -> **{cl['verdict']}**.")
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


__all__ = ["CLOSE_FACTOR", "SETPOINTS", "Settings", "choices", "claims", "fit_mod", "limits_of", "measurement",
           "paper", "paper_rows", "report_markdown", "reproduce", "run_modmpc", "scale_to_peak", "setpoint_series",
           "setup_checks", "training_record", "uniformity", "uniformity_own_box", "validation_input",
           "validation_run", "violations", "weyl_formulation"]
