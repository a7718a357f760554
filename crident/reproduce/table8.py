"""Table 8 of the thesis: plant-friendly designs for the Weischedel-McAvoy column, run on the nonlinear column
(Chapter 2, Section 9; Tables 5, 6, 8, 9; Figures 38-44).

Cases (Table 5), each designed and then run for three cycles on the nonlinear column
(:class:`crident.plants.DistillationColumn`), the first cycle skipped (:data:`SKIP`):

* **A** min CF(u), standard zippered, no model (Pólya starts + Ipopt polish of
  :func:`crident.reproduce.table2.polya_then_polish`).  From A's column data a 4th-order ARX ``[4, 4, 1]``
  and the NARX of Table 6 (55 parameters per output) are estimated.
* **B** min CF(y), modified zippered (``gamma`` from the ARX gain, direction [1 1]), ARX predictor (its periodic
  steady state per line, ``LinearSteadyState`` of the ``ARXModel``).
* **C** as B with even-harmonic suppression (``suppress=[2]``) on ``Ns = 754`` (the primary band kept: twice
  the lines, half of them suppressed).
* **D** min CF(y), modified zippered, NARX predictor.
* **E** min max CF(u, y), modified zippered, NARX predictor.
* **F** closed loop: the shifted multisine (``Ns = 190``, ``D = 95``, ``ns = 25``) is the reference of the
  PI loop (2.137) (``crident.control.continuous_pi``, ``tau_I = 5`` min, ZOH at T = 2; gains from the ARX by
  the IMC rule with ``tau_cl = 2.5``, :func:`pi_gains`: the printed ``Kc`` make this loop unstable) around
  the ARX model (:class:`crident.formulations.ClosedLoop`), min max CF(u, y); on the column
  the same PI closes the loop.

Limits on B-F: ``|du| <= 0.01``, ``|dy| <= 0.008``, ``|y| <= 0.0085`` (moves periodic).

Choices (each stated in the JSON too):

* **Column scaling.** The column's outputs are scaled (:meth:`DistillationColumn.scaled_like`) so that its gain's
  largest singular value is that of the thesis' estimate (2.133): unscaled, this model's gain is about 5.5
  times the thesis' (the thesis does not state its output units), and the limits ``|y| <= 0.0085`` only
  mean what they mean in the thesis at the thesis' gain.  Outputs are in ``degR / output_scale``.
* **Amplitude.** Case A's lines have the amplitude that gives its input the rms of Table 8's case A
  (``max|u1| / CF(u1) = 0.0027 / 1.03``), read off the table (as Table 2 reads its input rms).  The
  modified zippered layouts of B-E (correlated lines ``gamma`` times the uncorrelated) are then scaled as
  a whole so that the ARX's periodic ``y1`` has the rms ``0.0085 / y_cf_room`` (1.6; quick 2.2): with
  case A's uncorrelated amplitude and ``gamma = 15`` the predicted ``|y|`` would be about 10 times the
  limit, no phase choice could hold it.  Case F's reference amplitude is read the same way from Table 8's ``r1``
  (``0.0115 / 2.07``).
* **No snow.** The thesis lets the optimizer choose "variable Fourier coefficients by the snow effects in
  the high frequency area"; this reproduction has no secondary band and optimises the phases only (the
  modified zippered layout has no snow lines yet).  This is a gap.
* **Predictors** (:mod:`crident.formulations.predictors`): periodic boundary conditions (the predicted ``y``
  is the model's periodic orbit, the state the column reaches after the skipped first cycle).  Every
  design is verified against its own predictor's constraints (the result's residuals, recomputed from the
  exported ``u``) before it runs on the column; the residuals are in the JSON.
* **Metrics** (Table 8) on the column's actual response over the last kept cycle (the third); ``I_eval``
  (2.136) of the predictor (its periodic response to the designed ``u``; for F the ARX closed loop) against
  the column's third cycle.  Limit violations: the largest excess over each limit on the column's
  response (moves periodic over the cycle), 0 when it holds.
* **NARX vs ARX** on the designed data: both models' periodic responses to each designed ``u`` of B-E against
  the column, ``I_eval`` ratio ARX / NARX per output.
* **ipopt vs pyomo**: case D's design (NARX predictor, same model and limits) is solved through ``ipopt`` and
  ``pyomo`` from the same start on a shorter period (``compare_Ns``, 126 in the full run: pyomo's model
  build is minutes at Ns = 378); the objectives, phases and iterations are compared (tolerance 1e-6).  The two
  backends hand Ipopt the same NLP (same variable and row order, bounds and sparsity; values equal to
  rounding: the pyomo backend's expression graph is the ``.nl`` file's).  With crident's default options
  (Ipopt's adaptive barrier update) last-bit differences can send Ipopt's path from a random start to another
  local optimum; ``ipopt`` itself does so between its MX graph and the same graph expanded to SX (the
  control run).  The verdict is therefore taken with Ipopt's monotone update (:data:`COMPARE_RUNS`), which
  does not amplify them; the default run's result is reported beside it (``benchmarks/results_agree.md``).
* **MPC setpoint test** (Figure 44, Table 9): per case a 2nd-order ARX ``[2, 2, 1]`` from the kept cycles,
  unconstrained MPC (PH 50, MH 25, Table 9's weights: open-loop cases ``Ywt = [1 1]``, ``Uwt = [0.3 0.3]``;
  F ``[1.2 1]``, ``[0.3 0.35]``), a step to ``r = [0.05, -0.05]`` at t = 0 on the nonlinear column,
  :data:`MPC_SAMPLES` samples.  Noise-free, and noisy over ``noise_seeds`` draws per case (:data:`NOISE_SEEDS`,
  20 in the full run; draw ``i`` of case ``c`` seeded by ``SeedSequence([seed, CASES.index(c), i])``): white
  Gaussian measurement noise at the thesis' SNR of the case against the case's own noise-free kept outputs
  (:func:`crident.signals.noise.measurement_noise`, exact over the kept rows; for F against the noise-free
  closed loop, the noise then fed back through the PI on the column).  The SNR of A, B, C and F is Figure 44's;
  D and E have none printed and get the SNR the thesis' fixed noise source implies: one absolute level
  (:func:`thesis_noise_level`, case A's Table 8 rms at A's SNR) against D's and E's Table 8 rms.  That level
  reproduces the printed SNRs of B and C to 0.04 dB and of F to 0.2 dB, so the thesis' noise is one level for
  all cases.  Here each case gets its SNR rather than that level, because this column's outputs differ from the
  thesis' in the band (case A's are about 4 times larger, :func:`band_check`): a level set from this column's
  case A at A's SNR (the rule before) put B-F some 11-16 dB below the thesis' SNRs, and the thesis' absolute
  level gives each case the SNR its own output rms sets (reported beside, ``snr_at_thesis_level_db``).  A draw
  tracks when both offsets are at most :data:`TRACK_OFFSET` of the step; each noisy claim is the count over the
  draws beside the thesis' statement, holding when the statement holds in more than half of them.  Offset
  (|mean error| over the last 10 % / |r|), IAE (min) and
  overshoot (fraction of the step) per output.

Outputs: ``table8.json`` (Table 5's parameters, per case the design, its verification, metrics beside the
thesis, violations, I_eval, SNR, MPC results; the NARX/ARX and ipopt/pyomo checks; the claims),
``table8.md`` (the claims of Section 9.2 beside our numbers, with verdicts), ``table8/<case>/signals.csv``
and PNG figures.  ``--quick`` shrinks every period (the tests' mode); the numbers then do not compare with the
thesis.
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
from crident.control import MPC, THESIS_2_137, continuous_pi, imc_pi_gains, simulate_loop
from crident.errors import InputError, SolveFailed, require_int
from crident.estimation import ARX, NARX, run_experiment
from crident.executor import sweep
from crident.io import write_json
from crident.plants import DistillationColumn
from crident.plants.narx import NARXModel
from crident.record import ExperimentRecord
from crident.reproduce import table2
from crident.reproduce.common import _plt, _save, markdown_table, progress_bar, short, write_signals_csv
from crident.reproduce.paper import table
from crident.signals.gamma import gamma_range
from crident.signals.metrics import crest_factors, i_eval, snr_db
from crident.signals.noise import measurement_noise

T = 2.0
CASES = ("A", "B", "C", "D", "E", "F")
LIMITS = {"max_du": 0.01, "max_dy": 0.008, "max_abs_y": 0.0085}
CYCLES, SKIP = 3, 1
SETPOINT = (0.05, -0.05)
MPC_SAMPLES = 100
SNR_A_DB = (0.38, -0.53)
"""The thesis' SNR of case A's outputs under its fixed noise source (Figure 44)."""
THESIS_SNR = {"A": (0.38, -0.53), "B": (-4.34, -3.55), "C": (-9.18, -8.00), "F": (-7.93, -6.48)}
"""The SNRs printed in Figure 44's caption, dB per output."""
THESIS_NOISY_TRACKS = {"A": False, "B": True, "C": True, "F": True}
"""Figure 44b and Section 9.2: under noise the model of case A cannot track; those of B, C and F can (the
thesis states nothing about D and E under noise)."""
NOISE_SEEDS = 20
"""Noise seeds over which the noisy MPC claims are judged (full run)."""
TRACK_OFFSET = 0.05
"""A setpoint test tracks when the offset of both outputs is at most this fraction of the step."""
TITLES = {"A": "open-loop min CF(u), standard zippered",
          "B": "open-loop min CF(y), modified zippered, ARX prediction",
          "C": "open-loop min CF(y), modified zippered, even-harmonic suppression, ARX prediction",
          "D": "open-loop min CF(y), modified zippered, NARX prediction",
          "E": "open-loop min CF(u and y), modified zippered, NARX prediction",
          "F": "closed-loop min CF(u and y), shifted reference, PI-ARX prediction"}
ARX_ORDERS = (4, 4, 1)
MPC_ARX_ORDERS = (2, 2, 1)
METRICS = ("CF", "PIPS", "max_dx", "max", "min")


def table5() -> dict[str, Any]:
    """Table 5 of the thesis (cases, prior, limits, gain estimate (2.133), gamma, the PI (2.137))."""
    return table("table5_weischedel_mcavoy_cases")


def paper_rows() -> dict[str, dict[str, Any]]:
    """Table 8 of the thesis by case and signal."""
    return {r["case"]: {k: v for k, v in r.items() if k not in ("case", "scenario")}
            for r in table("table8_weischedel_mcavoy_results")["rows"]}


@dataclass
class Settings:
    """How much to compute.

    Attributes
    ----------
    Ns, ns : int
        Period and primary lines per channel of the zippered cases A, B, D, E (Table 7: 378, 25).
    Ns_C, ns_C : int
        Case C's period and lines per channel before suppression (754, 50: the same band).
    Ns_F, ns_F, D_F : int
        Case F's shifted reference (190, 25, 95).
    polya_starts : int
        Pólya starts of case A.
    starts : int
        Seeded Ipopt starts of each constrained design.
    seed : int
        Seed of every start and of the noise (the noise of case ``c``, seed index ``i`` is drawn from
        ``SeedSequence([seed, CASES.index(c), i])``, :func:`noise_seed`).
    noise_seeds : int
        Noise draws per case of the noisy MPC test (:data:`NOISE_SEEDS`; the claims are judged over them).
    band_check : bool
        Run case A's signal on the column with every time constant scaled to the prior's (the column's response
        in the band, :func:`band_check`).
    cases : tuple of str
        Cases to run (A is always run: the models come from its data).
    compare_pyomo : bool
        Solve case D through ``pyomo`` too and compare with ``ipopt``.
    mpc : bool
        Run the MPC setpoint test.
    mpc_samples : int
        Samples of the setpoint test.
    reduced : bool
        Reduced periods (tests, a first look; the command's ``--quick``).
    ipopt_options : dict
        Extra Ipopt options.
    y_cf_room : float
        The modified zippered cases B-E are scaled so that the ARX's ``y1`` has the rms ``|y|`` limit /
        ``y_cf_room``: a design is feasible for ``|y|`` only with an output crest factor below ``y_cf_room``
        (the thesis does not state its scale; its column outputs have CF 1.3-1.8).
    narx_source : {"auto", "A", "B"}
        The column data the NARX of D and E is fitted on.  "auto" (default): A's, unless that NARX has no
        bounded periodic response to a seeded modified zippered input, then B's.  In the full run the NARX
        of case A's zippered data (little power along [1 1]) diverges on the modified zippered inputs (D and
        E failed with it); B's data excite the low-gain direction.
    compare_Ns : int or None
        Period of the ipopt-vs-pyomo check of case D (``None``: the case's own ``Ns``).  The full run uses 126
        (``ns`` scaled to keep the band): pyomo's model build alone took 193 s at Ns = 190
        (benchmarks/results_narx.md), too long for the 30-minute budget at Ns = 378.
    """

    Ns: int = 378
    ns: int = 25
    Ns_C: int = 754
    ns_C: int = 50
    Ns_F: int = 190
    ns_F: int = 25
    D_F: int = 95
    polya_starts: int = 50
    starts: int = 1
    seed: int = 0
    cases: tuple[str, ...] = CASES
    compare_pyomo: bool = True
    mpc: bool = True
    mpc_samples: int = MPC_SAMPLES
    reduced: bool = False
    ipopt_options: dict[str, Any] = field(default_factory=dict)
    y_cf_room: float = 1.6
    compare_Ns: int | None = 126
    narx_source: str = "auto"
    noise_seeds: int = NOISE_SEEDS
    band_check: bool = True

    @classmethod
    def quick_mode(cls) -> Settings:
        """Short periods (Ns 60 / 120 / 40), few starts, a short setpoint test, 3 noise seeds."""
        return cls(Ns=60, ns=6, Ns_C=120, ns_C=12, Ns_F=40, ns_F=6, D_F=20, polya_starts=4, mpc_samples=40,
                   reduced=True, y_cf_room=2.2, compare_Ns=None, noise_seeds=3)

    @classmethod
    def quick(cls) -> Settings:  # the command's --quick
        """The quick mode (:meth:`quick_mode`)."""
        return cls.quick_mode()

    def set_starts(self, n: int) -> None:
        """Use ``n`` starts (Pólya for A, Ipopt for the others)."""
        self.polya_starts = self.starts = int(n)


# ------------------------------------------------------------------------------------------- building blocks
def column() -> DistillationColumn:
    """The column scaled to the thesis' gain (2.133) (module notes)."""
    return DistillationColumn.scaled_like(table5()["gain_estimate_eq_2_133"])


def _amplitude(s: Settings) -> float:
    """Primary-line amplitude that gives the standard zippered input the rms of Table 8's case A."""
    from crident.signals import layouts

    u1 = paper_rows()["A"]["u1"]
    L = layouts.zippered(2, s.Ns, T, s.ns, hf=0.0, lf=0.0)
    rms = float(np.sqrt(np.mean(L.synthesize(np.zeros(L.n_lines))[:, 0] ** 2)))
    return (u1["max"] / u1["CF"]) / rms


def target_rms_y(s: Settings) -> float:
    """The output rms the modified zippered designs are scaled to: ``|y|`` limit / ``s.y_cf_room``."""
    return LIMITS["max_abs_y"] / s.y_cf_room


def layout(case: str, s: Settings, gamma: float = 15.0, model: Any = None) -> Any:
    """The spectrum layout of one case.  With ``model`` (the ARX of case A's data), the modified zippered
    layouts of B-E are scaled so that the model's periodic ``y1`` has the rms :func:`target_rms_y` (the rms of
    a linear response does not depend on the phases); without it, the uncorrelated lines have case A's
    amplitude."""
    from crident.signals import layouts

    A = _amplitude(s)
    if case == "A":
        return layouts.zippered(2, s.Ns, T, s.ns, hf=0.0, lf=0.0, amplitude=A)
    if case in ("B", "C", "D", "E"):
        Ns, ns, sup = (s.Ns_C, s.ns_C, [2]) if case == "C" else (s.Ns, s.ns, None)
        L = layouts.modified_zippered(2, Ns, T, ns, gamma=gamma, direction=[1.0, 1.0], hf=0.0, lf=0.0,
                                      amplitude=A, suppress=sup)
        if model is None:
            return L
        y = NARXModel.from_arx(model).periodic_response(L.synthesize(np.zeros(L.n_lines)))
        return L.scaled(target_rms_y(s) / float(np.sqrt(np.mean(y[:, 0] ** 2))))
    if case == "F":
        r1 = paper_rows()["F"]["r1"]
        L = layouts.shifted(2, s.Ns_F, T, s.ns_F, D=s.D_F, hf=0.0, lf=0.0)
        rms = float(np.sqrt(np.mean(L.synthesize(np.zeros(L.n_lines))[:, 0] ** 2)))
        return layouts.shifted(2, s.Ns_F, T, s.ns_F, D=s.D_F, hf=0.0, lf=0.0, amplitude=(r1["max"] / r1["CF"]) / rms)
    raise InputError(f"case must be one of {CASES}, got {case!r}")


TAU_CL = 2.5
"""The closed-loop time constant printed with (2.137), min."""


def pi_gains(arx: Any) -> list[float]:
    """Proportional gains of the PI: ``Kc_i = tau_I / (K_ii tau_cl)`` (the IMC / Chien-Ogunnaike rule,
    :func:`crident.control.imc_pi_gains`, with (2.137)'s ``tau_I = 5`` and ``tau_cl = 2.5`` min) from the ARX's
    diagonal gains.  (2.137)'s own ``Kc = (-2.69, 2.26)`` are in the units of the thesis' logarithmic model: on
    this column's (thesis-scaled) outputs they give ``Kc K_ii`` about 95 and an unstable loop.  The signs come out
    as (2.137)'s."""
    return [float(v) for v in imc_pi_gains(arx, THESIS_2_137["tau"], TAU_CL)]


def pi_2_137(Kc: Any) -> Any:
    """The decentralised PI of (2.137) with gains ``Kc`` (:func:`pi_gains`), ``tau_I = 5`` min, ZOH at T = 2."""
    return continuous_pi(Kc, THESIS_2_137["tau"], T=T)


def formulation(case: str, s: Settings, models: dict[str, Any], gamma: float) -> F.Formulation:
    """The design formulation of a case (``models``: ``"arx"`` and ``"narx"``, fitted on A's data)."""
    L = layout(case, s, gamma, models.get("arx"))
    lim = [F.MoveLimit("u", LIMITS["max_du"]), F.MoveLimit("y", LIMITS["max_dy"]),
           F.AmplitudeLimit("y", max_abs=LIMITS["max_abs_y"])]
    if case == "A":
        return F.Formulation(F.Multisine(L), [], F.CrestFactor(("u",)), name="min CF(u)")
    if case in ("B", "C"):
        # The ARX predictor as its periodic steady state per line (LinearSteadyState of the ARXModel): the same
        # outputs as ARXPredictor's periodic recursion (tests/test_predictors.py checks the two agree), but the
        # outputs are a linear map of the line coefficients instead of Ns x p equality rows; case C at
        # Ns = 754 solves in about 20 s this way and did not finish in 20 min as a recursion.
        return F.Formulation(F.Multisine(L), [F.LinearSteadyState(models["arx"])], F.CrestFactor(("y",)), lim,
                             name="min CF(y), ARX predictor")
    if case == "D":
        return F.Formulation(F.Multisine(L), [F.NARXPredictor(models["narx"])], F.CrestFactor(("y",)), lim,
                             name="min CF(y), NARX predictor")
    if case == "E":
        return F.Formulation(F.Multisine(L), [F.NARXPredictor(models["narx"])], F.CrestFactor(("u", "y")), lim,
                             name="min max CF(u, y), NARX predictor")
    if case == "F":
        loop = F.ClosedLoop(models["arx_F"], pi_2_137(models["Kc"]), None)
        return F.Formulation(blocks=[F.Multisine(L, name="r"), loop,
                                     F.CrestFactor(("u", "y")), *lim], name="closed-loop min max CF(u, y), PI-ARX")
    raise InputError(f"case must be one of {CASES}, got {case!r}")


def design(case: str, s: Settings, models: dict[str, Any], gamma: float, solver: str = "ipopt",
           x0: Any = None) -> solvers.Result:
    """Solve one case's design (A: Pólya + polish; others: seeded Ipopt starts or ``x0``)."""
    f = formulation(case, s, models, gamma)
    if case == "A":
        ts = table2.Settings(polya_starts=s.polya_starts, seed=s.seed, polish=True)
        return table2.polya_then_polish(f, ts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.SolveWarning)
        return solvers.solve(f, solver, starts=s.starts, seed=s.seed, x0=x0, options=s.ipopt_options or None)


def verification(res: solvers.Result) -> dict[str, Any]:
    """The design checked against its own predictor's constraints: every residual family (recomputed from the
    exported signals), the largest, and whether the verified result is feasible."""
    return {"status": res.status, "ok": bool(res.ok), "feasible": bool(res.feasible),
            "max_residual": float(res.max_residual),
            "residuals": {k: float(v) for k, v in res.residuals.items()}}


# --------------------------------------------------------------------------------------- column experiments
def closed_loop_on_column(col: DistillationColumn, controller: Any, r: np.ndarray, noise: np.ndarray | None = None,
                          ) -> Any:
    """The column under ``controller`` from its nominal steady state (:func:`crident.control.simulate_loop` on
    the column, a ``NonlinearPlant``), the measurement ``noise`` samples added to what the controller sees; a
    run the column stops (an integrator failure, a flow driven non-positive) raises :class:`SolveFailed` with
    the reason."""
    res = simulate_loop(col, controller, r, T=T, noise=noise)
    if not res.stable:
        raise SolveFailed(f"the loop on the column stopped: {res.reason}")
    return res


def run_on_column(case: str, col: DistillationColumn, cycle: dict[str, np.ndarray], Kc: Any = None,
                  ) -> ExperimentRecord:
    """:data:`CYCLES` cycles of the designed signal on the column (:func:`crident.estimation.run_experiment`,
    noise-free; open loop: ``u``; F: ``r`` through the PI loop of ``Kc``, ``controller=``), from the column's
    nominal steady state.

    Returns
    -------
    ExperimentRecord
        The whole run, the transient cycles included (``skip=0``: the MoD training record of
        :mod:`crident.reproduce.table13` reaches into the first cycle), ``period = Ns``; the kept cycles are
        ``.cycles(SKIP)``, the last ``.cycle(-1)``; F's reference is the extra signal ``r``.

    Raises
    ------
    SolveFailed
        The column stopped the run (its integrator failed, a flow driven non-positive).
    """
    if case == "F":
        return run_experiment(col, cycle["r"], CYCLES, 0, T=T, controller=pi_2_137(Kc))
    return run_experiment(col, cycle["u"], CYCLES, 0, T=T)


def _metrics(x: np.ndarray) -> dict[str, dict[str, float]]:
    """Table 8's metrics of one cycle per channel (periodic moves)."""
    cf, pips = crest_factors(x), None
    from crident.signals.metrics import pips as _pips

    pips = _pips(x)
    dx = np.abs(x - np.roll(x, 1, axis=0)).max(axis=0)
    return {str(j): {"CF": float(cf[j]), "PIPS": float(pips[j]), "max_dx": float(dx[j]), "max": float(x[:, j].max()),
                     "min": float(x[:, j].min())} for j in range(x.shape[1])}


def signal_metrics(sig: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Metrics per named channel (``u1``, ``y2``, ...)."""
    out = {}
    for name, x in sig.items():
        for j, v in _metrics(np.asarray(x, dtype=float)).items():
            out[f"{name}{int(j) + 1}"] = v
    return out


def violations(y: np.ndarray, u: np.ndarray, limits: dict[str, float] | None = None) -> dict[str, float]:
    """Largest excess over each limit of one cycle (periodic moves; 0 when it holds): ``du``, ``dy``, ``abs_y``.
    ``limits`` (keys ``max_du``, ``max_dy``, ``max_abs_y``) default to Table 8's :data:`LIMITS`."""
    lim = LIMITS if limits is None else limits
    du = np.abs(u - np.roll(u, 1, axis=0)).max()
    dy = np.abs(y - np.roll(y, 1, axis=0)).max()
    return {"du": max(0.0, float(du - lim["max_du"])), "dy": max(0.0, float(dy - lim["max_dy"])),
            "abs_y": max(0.0, float(np.abs(y).max() - lim["max_abs_y"]))}


def predictor_response(case: str, models: dict[str, Any], cycle: dict[str, np.ndarray], which: str) -> np.ndarray:
    """The periodic response of a model (``"arx"`` / ``"narx"``) to the designed ``u`` (F: the design's y)."""
    if case == "F":
        return np.asarray(cycle["y"])
    M = models[which]
    M = M if isinstance(M, NARXModel) else NARXModel.from_arx(M)
    return M.periodic_response(cycle["u"])


# --------------------------------------------------------------------------------------------- MPC test
def mpc_controller(case: str, model: Any) -> Any:
    """The unconstrained MPC of Table 9 for the case's 2nd-order ARX."""
    t9 = table("table9_mpc_tuning")
    tun = t9["closed_loop_case"] if case == "F" else t9["open_loop_cases"]
    return MPC(model, T=T, PH=tun["PH"], MH=tun["MH"], Ywt=tun["Ywt"], Uwt=tun["Uwt"]).as_linear_controller()


def mpc_test(case: str, col: DistillationColumn, u: np.ndarray, y: np.ndarray, samples: int) -> dict[str, Any]:
    """Fit the 2nd-order ARX on ``(u, y)`` (kept cycles), step the MPC to :data:`SETPOINT` on the column; the
    offset (a fraction of the step), IAE and overshoot (a fraction of the step) of the
    :class:`~crident.control.LoopResult`."""
    est = ARX(*MPC_ARX_ORDERS).fit(u, y, T=T)
    r = np.tile(np.asarray(SETPOINT), (samples, 1))
    try:
        ctrl = mpc_controller(case, est.model_)
        res = closed_loop_on_column(col, ctrl, r)
    except (InputError, SolveFailed) as exc:  # no MPC from this model (a singular QP Hessian), or the MPC drives
        inf = [float("inf")] * 2  # a column flow to zero or below: the test fails, reported
        return {"gain": est.model_.gain().tolist(), "offset": inf, "iae": inf, "overshoot": inf,
                "y": np.full((samples, 2), np.nan), "u": np.full((samples, 2), np.nan),
                "failed": f"{type(exc).__name__}: {exc}"}
    return {"gain": est.model_.gain().tolist(), "offset": res.offset_fraction.tolist(), "iae": res.iae.tolist(),
            "overshoot": (res.overshoot / 100.0).tolist(), "y": res.y, "u": res.u, "failed": None}


def _rms_paper(case: str) -> np.ndarray:
    """The rms of a case's outputs in Table 8, ``max(|max y|, |min y|) / CF(y)`` per output."""
    row = paper_rows()[case]
    return np.array([max(abs(row[f"y{j}"]["max"]), abs(row[f"y{j}"]["min"])) / row[f"y{j}"]["CF"] for j in (1, 2)])


def thesis_noise_level() -> np.ndarray:
    """The absolute noise level the thesis implies, per output (thesis output units): its fixed noise source has
    the standard deviation that gives case A's outputs (rms from Table 8) the SNR of Figure 44,
    ``rms_A 10^(-SNR_A / 20)``."""
    return _rms_paper("A") * 10.0 ** (-np.asarray(SNR_A_DB) / 20.0)


def thesis_snr(case: str) -> tuple[list[float], str]:
    """The SNR (dB per output) a case's noisy data get, and where it comes from.

    The printed SNR of Figure 44 (A, B, C, F); for D and E (not printed) the SNR the thesis' fixed noise source
    implies: :func:`thesis_noise_level` against the rms of the case's outputs in Table 8.
    """
    if case in THESIS_SNR:
        return [float(v) for v in THESIS_SNR[case]], "printed (Figure 44)"
    if case not in CASES:
        raise InputError(f"case must be one of {CASES}, got {case!r}")
    snr = 20.0 * np.log10(_rms_paper(case) / thesis_noise_level())
    return [float(v) for v in snr], "implied (Table 8's output rms against the noise level of case A's SNR)"


def noise_seed(seed: int, case: str, index: int) -> np.random.SeedSequence:
    """The seed of case ``case``'s noise draw ``index`` (reproducible per case and draw)."""
    if case not in CASES:
        raise InputError(f"case must be one of {CASES}, got {case!r}")
    return np.random.SeedSequence([int(seed), CASES.index(case), int(index)])


def noisy_data(case: str, col: DistillationColumn, run: ExperimentRecord, snr: Any, seed: Any,
               Kc: Any = None) -> dict[str, Any]:
    """One noisy record of a case: white Gaussian measurement noise at ``snr`` dB per output against the
    case's noise-free outputs over the kept cycles (:func:`crident.signals.noise.measurement_noise`, exact
    over the kept rows), for F against the noise-free closed loop; F's noise is fed back through the PI (the
    loop rerun on the column with the noise in the measurement the PI sees).

    Parameters
    ----------
    case : str
        The case of ``run``.
    col : DistillationColumn
        The column.
    run : ExperimentRecord
        The case's noise-free run (:func:`run_on_column`, all :data:`CYCLES` cycles).
    snr : array_like, shape (2,)
        SNR per output, dB.
    seed : int or SeedSequence
        The draw's seed (:func:`noise_seed`).
    Kc : array_like, optional
        F's PI gains.

    Returns
    -------
    dict
        ``u``, ``y`` (the kept cycles, ``(2 Ns, 2)``, y measured with noise), ``noise`` (kept, ``(2 Ns, 2)``)
        and ``snr_db``: the SNR measured against the noise-free output (:func:`snr_db`).

    Raises
    ------
    SolveFailed
        F's noisy loop stopped on the column.
    """
    Ns = run.period
    keep = slice(SKIP * Ns, CYCLES * Ns)
    y_clean = np.asarray(run.y, dtype=float)
    v = measurement_noise(y_clean, snr, seed, reference=keep, exact=True)
    if case == "F":
        loop = closed_loop_on_column(col, pi_2_137(Kc), run.extra("r"), noise=v)
        u, y = np.asarray(loop.u)[keep], np.asarray(loop.y)[keep] + v[keep]
    else:
        u, y = np.asarray(run.u)[keep], y_clean[keep] + v[keep]
    return {"u": u, "y": y, "noise": v[keep], "snr_db": snr_db(y_clean[keep], v[keep]).tolist()}


def tracks(result: dict[str, Any]) -> bool:
    """A setpoint test's outcome: the offset of every output at most :data:`TRACK_OFFSET` of the step."""
    off = np.asarray(result["offset"], dtype=float)
    return bool(np.all(np.isfinite(off)) and off.max() <= TRACK_OFFSET)


def noisy_draw(task: tuple[str, DistillationColumn, ExperimentRecord, Any, Any, Any, int]
               ) -> tuple[dict[str, Any], float | None]:
    """One noise draw of :func:`noisy_mpc` (a task of :func:`crident.executor.sweep`): ``(case, column, run, SNR,
    noise seed, Kc, MPC samples)`` -> the MPC setpoint test of the noisy data and its measured SNR (``None`` when the
    data's loop failed; the test's numbers are then ``inf`` and ``failed`` says why)."""
    case, col, run, snr, seed, Kc, samples = task
    try:
        d = noisy_data(case, col, run, snr, seed, Kc)
    except SolveFailed as exc:
        inf = [float("inf")] * 2
        return {"offset": inf, "iae": inf, "overshoot": inf, "failed": f"SolveFailed: {exc}",
                "y": np.full((samples, 2), np.nan), "u": np.full((samples, 2), np.nan)}, None
    return mpc_test(case, col, d["u"], d["y"], samples), d["snr_db"]


def noisy_mpc(case: str, col: DistillationColumn, run: ExperimentRecord, s: Settings, Kc: Any = None,
              ) -> dict[str, Any]:
    """The noisy MPC setpoint test of a case over ``s.noise_seeds`` noise draws (:func:`noisy_data` at
    :func:`thesis_snr`, :func:`mpc_test` on each).

    Returns
    -------
    dict
        ``snr_target_db``, ``snr_source``, ``snr_at_thesis_level_db`` (the SNR :func:`thesis_noise_level` itself
        would give this case's outputs), ``per_seed`` (index, measured SNR, offset, IAE, overshoot, tracks,
        failed), ``seeds`` (count), ``tracking`` (the number of draws that track, counted from ``per_seed``),
        ``failed`` (draws whose data or MPC loop stopped), ``thesis_tracks`` (the thesis' statement or None),
        and ``first``: the first draw's full result (its ``y`` trace is Figure 44b's).
    """
    snr, source = thesis_snr(case)
    per_seed, first = [], None
    tasks = [(case, col, run, snr, noise_seed(s.seed, case, i), Kc, s.mpc_samples) for i in range(s.noise_seeds)]
    for i, (res, snr_meas) in enumerate(sweep(noisy_draw, tasks, desc=f"table8 case {case} noise draws")):
        if first is None:
            first = {**res, "snr_db": snr_meas}
        per_seed.append({"index": i, "snr_db": snr_meas, "offset": res["offset"], "iae": res["iae"],
                         "overshoot": res["overshoot"], "tracks": tracks(res), "failed": res["failed"]})
    sd = np.std(run.cycles(SKIP).y, axis=0)
    return {"snr_target_db": snr, "snr_source": source, "seeds": len(per_seed),
            "snr_at_thesis_level_db": (20.0 * np.log10(sd / thesis_noise_level())).tolist(),
            "tracking": sum(r["tracks"] for r in per_seed), "failed": sum(r["failed"] is not None for r in per_seed),
            "thesis_tracks": THESIS_NOISY_TRACKS.get(case), "per_seed": per_seed, "first": first}


def band_check(col: DistillationColumn, u_cycle: np.ndarray, y_kept: np.ndarray,
               runs: bool = True) -> dict[str, Any]:
    """Why case A's column outputs are larger than the thesis' for the same input rms, measured.

    The column's gain is scaled to the thesis' (2.133), so the difference is in the dynamics in the band.
    Table 4 fixes the steady state only; the holdups are this model's choice.  Scaling every holdup by ``c``
    (the weir's holdup and the drum's and reboiler's by ``c``, the weir constant by ``c^-1.5``) keeps Table 4's
    steady state and the gain and scales every time constant by ``c``: the column with holdups ``c`` times
    is the column sampled at ``T / c``.  Case A's signal is run on the column so scaled for ``c`` that puts
    the dominant time constant at the prior's ``tau_dom^H`` (20 min) and for ``c`` that puts the second one
    at the prior's ``tau_dom^L`` (5 min).

    Parameters
    ----------
    col : DistillationColumn
        The (scaled) column.
    u_cycle : ndarray, shape (Ns, 2)
        Case A's input cycle.
    y_kept : ndarray, shape (N, 2)
        Case A's kept noise-free column outputs.
    runs : bool
        Run the two time-scaled columns (else only the nominal numbers).

    Returns
    -------
    dict
        ``time_constants_min`` (the two slowest), the rms of A's outputs (ours, the thesis'), their ratio,
        the attenuation in the band (output rms over the rms of the static response ``K u``, ours and the
        thesis'), and per scaling ``c``: the time constants, the output rms and its ratio to the thesis'.
    """
    prior = table5()["prior"]
    tau = [float(v) for v in col.time_constants()[:2]]
    thesis_rms = _rms_paper("A")
    u_rms = paper_rows()["A"]["u1"]["max"] / paper_rows()["A"]["u1"]["CF"]
    K_th = np.asarray(table5()["gain_estimate_eq_2_133"], dtype=float)
    static_th = np.sqrt((K_th ** 2).sum(axis=1)) * u_rms  # orthogonal (zippered) channels of equal rms
    rms = np.sqrt(np.mean(y_kept ** 2, axis=0))
    static = np.sqrt(np.mean((u_cycle @ np.asarray(col.gain()).T) ** 2, axis=0))
    out: dict[str, Any] = {
        "time_constants_min": tau, "prior_tau_dom_min": [prior["tau_dom_L"], prior["tau_dom_H"]],
        "rms_y": rms.tolist(), "thesis_rms_y": thesis_rms.tolist(), "ratio_to_thesis": (rms / thesis_rms).tolist(),
        "band_attenuation": (rms / static).tolist(), "thesis_band_attenuation": (thesis_rms / static_th).tolist(),
        "scalings": []}
    if runs:
        for label, c in (("dominant time constant at the prior's tau_dom^H", prior["tau_dom_H"] / tau[0]),
                         ("second time constant at the prior's tau_dom^L", prior["tau_dom_L"] / tau[1])):
            rec = run_experiment(col, u_cycle, CYCLES, SKIP, T=T / c)
            r = np.sqrt(np.mean(np.asarray(rec.y) ** 2, axis=0))
            out["scalings"].append({"label": label, "c": float(c), "time_constants_min": [c * tau[0], c * tau[1]],
                                    "rms_y": r.tolist(), "ratio_to_thesis": (r / thesis_rms).tolist()})
    return out


# ------------------------------------------------------------------------------------------------- driver
def fit_models(u: np.ndarray, y: np.ndarray, narx_source: str = "A") -> dict[str, Any]:
    """The models of case A's kept column data: the ARX [4 4 1] (``"arx"``, also case F's ``"arx_F"``), the NARX
    of Table 6 (``"narx"``), the PI gains of :func:`pi_gains` (``"Kc"``), and where they came from."""
    arx = ARX(*ARX_ORDERS).fit(u, y, T=T).model_
    narx = NARX().fit(u, y, T=T).model_
    return {"arx": arx, "narx": narx, "arx_F": arx, "Kc": pi_gains(arx), "arx_F_source": "A",
            "narx_source": narx_source}


def refit_for_loop(models: dict[str, Any], u: np.ndarray, y: np.ndarray, source: str, settings: Settings,
                   gamma: float) -> None:
    """Case F's model and PI gains from a modified zippered case's column data (``source``, B): the 4th-order
    ARX of case A's zippered data misses the low-gain direction (its gain's determinant can even have the
    wrong sign, and then any decentralised PI with integral action is unstable on it)."""
    arx = ARX(*ARX_ORDERS).fit(u, y, T=T).model_
    models.update(arx_F=arx, Kc=pi_gains(arx), arx_F_source=source)
    src = models.get("narx_source")
    if src == "auto":  # A's NARX unless it has no bounded periodic response to a modified zippered input
        L = layout("D", settings, gamma, models["arx"])
        uu = L.synthesize(np.random.default_rng(settings.seed).uniform(0, 2 * np.pi, L.n_lines))
        with np.errstate(all="ignore"):
            yy = models["narx"].periodic_response(uu)
        src = "A" if np.all(np.isfinite(yy)) and np.abs(yy).max() < 1e3 * LIMITS["max_abs_y"] else "B"
        models["narx_source"] = src
    if src == "B":  # D and E: the NARX of B's column data (module notes)
        models.update(narx_A=models["narx"], narx=NARX().fit(u, y, T=T).model_)


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the cases; write ``table8.json``, ``table8.md``, per case ``signals.csv`` and the figures.

    Returns the case rows (also under ``"cases"`` in the JSON).
    """
    s = settings or Settings()
    out = Path(out_dir)
    cases = ["A", *[c for c in s.cases if c != "A"]]
    require_int("noise_seeds", s.noise_seeds, 1)
    for c in cases:
        if c not in CASES:
            raise InputError(f"cases: unknown case {c!r} (one of {CASES})")
    t_start = time.perf_counter()
    col = column()
    paper = paper_rows()
    rows: list[dict[str, Any]] = []
    runs: dict[str, dict[str, Any]] = {}
    models: dict[str, Any] = {}
    gamma = 15.0
    gamma_info: dict[str, Any] = {}
    band: dict[str, Any] | None = None
    steps = len(cases) + (1 if s.compare_pyomo and "D" in cases else 0) + (len(cases) if s.mpc else 0)
    with progress_bar(progress, steps, "table8", unit="step") as bar, interrupt.activity("table8"):
        for case in cases:
            t0 = time.perf_counter()
            res = design(case, s, models, gamma)
            secs = time.perf_counter() - t0
            ver = verification(res)
            cycle = {k: np.asarray(v) for k, v in res.signals.items()}
            if not res.feasible:
                warnings.warn(f"table8 case {case}: the design is not feasible ({res.status}); it is run anyway",
                              stacklevel=2)
            t1 = time.perf_counter()
            run = run_on_column(case, col, cycle, models.get("Kc"))
            Ns = run.period
            kept = run.cycles(SKIP)
            actual = dict(zip(("u", "y"), run.cycle(-1), strict=True))
            if case == "F":
                actual["r"] = run.extra("r")[-Ns:]
            col_secs = time.perf_counter() - t1
            if case == "A":
                models = fit_models(kept.u, kept.y, s.narx_source if "B" in cases else "A")
                K = np.asarray(models["arx"].gain())
                lo, hi = gamma_range(K, [1.0, 1.0])
                gamma = float(round(hi))
                gamma_info = {"arx_gain": K.tolist(), "gamma_range": [lo, hi], "gamma_used": gamma,
                              "rule": "gamma_range (2.76) of the 4th-order ARX gain along [1 1]; gamma = its upper "
                                      "end rounded (the thesis: [11.08, 15.03] -> 15)",
                              "thesis_gamma_range": table5()["gamma_range_eq_2_134"], "thesis_gamma": 15}
                band = band_check(col, cycle["u"], kept.y, runs=s.band_check)
            if case == "B":
                refit_for_loop(models, kept.u, kept.y, "B", s, gamma)
            ie = None
            if case != "A":
                yhat = predictor_response(case, models, cycle, "narx" if case in ("D", "E") else "arx")
                ie = i_eval(actual["y"], yhat).tolist()
            narx_vs_arx = None
            if case in ("B", "C", "D", "E"):
                ia = i_eval(actual["y"], predictor_response(case, models, cycle, "arx"))
                inx = i_eval(actual["y"], predictor_response(case, models, cycle, "narx"))
                narx_vs_arx = {"I_eval_arx": ia.tolist(), "I_eval_narx": inx.tolist(),
                               "ratio_arx_over_narx": (ia / inx).tolist()}
            csv = write_signals_csv(out / "table8" / case / "signals.csv", T, cycle)
            write_signals_csv(out / "table8" / case / "column.csv", T, actual)
            _plot_compare(out / "table8" / case / "design_vs_column.png", cycle, actual, f"Table 8 case {case}")
            row = {"case": case, "title": TITLES[case],
                   "design": {"Ns": Ns, "layout": res.formulation.signal.layout.kind if res.formulation else None,
                              "n_lines": (res.formulation.signal.layout.n_lines if res.formulation else None),
                              "gamma": gamma if case in ("B", "C", "D", "E") else None,
                              "predictor": {"A": None, "B": "ARX [4 4 1]", "C": "ARX [4 4 1]", "D": "NARX (Table 6)",
                                            "E": "NARX (Table 6)", "F": "PI (2.137) + ARX [4 4 1] closed loop"}[case],
                              "objective": res.formulation.name if res.formulation else None,
                              "limits": LIMITS if case != "A" else None},
                   "solver": res.solver, "status": res.status, "feasible": bool(res.feasible),
                   "objective": float(res.objective), "solve_seconds": secs, "column_seconds": col_secs,
                   "verification": ver,
                   "designed_metrics": signal_metrics(cycle),
                   "metrics": signal_metrics(actual),
                   "violations_column": violations(actual["y"], actual["u"]) if case != "A" else None,
                   "violations_design": violations(cycle["y"], cycle["u"]) if "y" in cycle and case != "A" else None,
                   "I_eval_percent": ie, "narx_vs_arx": narx_vs_arx,
                   "paper": paper[case], "signals": str(csv.relative_to(out))}
            rows.append(row)
            runs[case] = {"run": run, "cycle": cycle, "res": res}
            if bar is not None:
                bar.update(1)
        backends = None
        if s.compare_pyomo and "D" in cases:
            backends = compare_backends(s, models, gamma)
            if bar is not None:
                bar.update(1)
        mpc_rows: dict[str, Any] = {}
        traces: dict[str, Any] = {}
        if s.mpc:
            # noise per case at the thesis' SNR (printed or implied, thesis_snr) against the case's noise-free
            # outputs, s.noise_seeds draws seeded by case and draw (noise_seed); the claims count the draws
            for case in cases:
                run = runs[case]["run"]
                kept = run.cycles(SKIP)
                clean = mpc_test(case, col, kept.u, kept.y, s.mpc_samples)
                noisy = noisy_mpc(case, col, run, s, models.get("Kc"))
                first = noisy.pop("first")
                traces[case] = {"noise-free": clean.pop("y"), "noisy": first.pop("y")}
                clean.pop("u")
                first.pop("u")
                mpc_rows[case] = {"noise-free": clean, "noisy": first, "noisy_seeds": noisy,
                                  "snr_db": first["snr_db"], "thesis_snr_db": THESIS_SNR.get(case)}
                if bar is not None:
                    bar.update(1)
            _plot_mpc(out / "table8" / "figure44.png", traces, s.mpc_samples)
            for r in rows:
                r["mpc"] = mpc_rows[r["case"]]
        _plot_state_space(out / "table8" / "state_space.png", runs)
    doc = {"table5": table5(), "column": {"model": "crident.plants.column (Weischedel-McAvoy)",
                                          "output_scale_degR_per_unit": col.output_scale,
                                          "scaled_like": "thesis gain (2.133), largest singular value",
                                          "gain": col.gain().tolist()},
           "settings": {k: v for k, v in s.__dict__.items()}, "gamma": gamma_info,
           "pi": {"Kc": models["Kc"], "tau_I": list(THESIS_2_137["tau"]), "tau_cl": TAU_CL,
                  "thesis_Kc": list(THESIS_2_137["Kc"]), "rule": "Kc_i = tau_I / (K_ii tau_cl), ARX gain",
                  "arx_source_case": models.get("arx_F_source"),
                  "arx_gain": np.asarray(models["arx_F"].gain()).tolist()},
           "models": {"arx": {"orders": list(ARX_ORDERS), "data": "A"},
                      "narx_data": models.get("narx_source"),
                      "narx": {"n_parameters": models["narx"].n_parameters}},
           "noise": {"rule": "per case, white Gaussian measurement noise at the thesis' SNR against the case's "
                             "noise-free kept outputs (F: the noise-free closed loop; the noise fed back through "
                             "the PI), scaled exactly over the kept rows; the printed SNR of Figure 44 for A, B, C, "
                             "F, for D and E the SNR the thesis' fixed noise source implies (its level from case "
                             "A's Table 8 rms and SNR, against D's and E's Table 8 rms); draw i of case c seeded by "
                             "SeedSequence([seed, index of c, i])",
                     "seeds": s.noise_seeds, "tracking_rule": f"offset of both outputs <= {TRACK_OFFSET} of the step",
                     "thesis_noise_level": thesis_noise_level().tolist(),
                     "snr_db": {c: dict(zip(("value", "source"), thesis_snr(c), strict=True)) for c in CASES},
                     "implied_snr_db": {c: (20.0 * np.log10(_rms_paper(c) / thesis_noise_level())).tolist()
                                        for c in CASES}},
           "column_band": band,
           "backends": backends, "cases": rows}
    doc["claims"] = claims(doc)
    doc["wall_seconds"] = time.perf_counter() - t_start
    write_json(out / "table8.json", doc)
    from crident.reproduce.common import atomic_write_text

    atomic_write_text(out / "table8.md", report_markdown(doc))
    return rows


COMPARE_RUNS: dict[str, dict[str, Any]] = {"default": {}, "monotone": {"ipopt.mu_strategy": "monotone"}}
"""The option sets of the ipopt-vs-pyomo check (over ``Settings.ipopt_options``): crident's defaults (Ipopt's
adaptive barrier update) and Ipopt's monotone update (module notes)."""


def _phase_difference(a: solvers.Result, b: solvers.Result) -> float:
    """Largest difference of the two designs' phases, wrapped to ``(-pi, pi]`` (rad)."""
    ph = [k for k in a.values if k.endswith(".phase")][0]
    return float(np.abs(np.angle(np.exp(1j * (np.asarray(a.values[ph]) - np.asarray(b.values[ph]))))).max())


def compare_backends(s: Settings, models: dict[str, Any], gamma: float) -> dict[str, Any]:
    """Case D through ``ipopt`` and ``pyomo`` from the same start point: objectives, phases and iterations.

    Both backends hand Ipopt the same NLP (the pyomo backend permutes the ``.nl`` file into the ipopt backend's
    variable and row order; values equal to rounding).  Each option set of :data:`COMPARE_RUNS` is solved by
    both.  A control solves the default set through ``ipopt`` with ``expand=True`` (the same graph as SX):
    its difference from the MX solve is what last-bit rounding alone does to Ipopt's path.  ``same_optimum``
    is the verdict of the monotone run (objective and phases within 1e-6); ``same_optimum_default`` that of
    the default run.
    """
    if s.compare_Ns is not None and s.compare_Ns != s.Ns:  # a shorter period of the same design (module notes)
        q = Settings.quick_mode()
        s = Settings(**{**s.__dict__, "Ns": s.compare_Ns, "ns": max(1, s.ns * s.compare_Ns // s.Ns),
                        "y_cf_room": q.y_cf_room})
    tol = 1e-6
    f = formulation("D", s, models, gamma)
    x0 = f.initial_point(np.random.default_rng(s.seed))
    forms = {b: formulation("D", s, models, gamma) for b in ("ipopt", "pyomo")}  # each backend compiles its own
    out: dict[str, Any] = {"case": "D", "tolerance": tol, "Ns": s.Ns, "ns": s.ns, "runs": {}}

    def run(b: str, opts: dict[str, Any], form: F.Formulation) -> tuple[solvers.Result, dict[str, Any]]:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.SolveWarning)
            r = solvers.solve(form, b, starts=1, seed=s.seed, x0=x0, options=opts or None)
        return r, {"objective": float(r.objective), "status": r.status, "ok": bool(r.ok),
                   "feasible": bool(r.feasible), "iterations": int(r.iterations),
                   "seconds": time.perf_counter() - t0}

    results: dict[str, solvers.Result] = {}
    for label, extra in COMPARE_RUNS.items():
        opts = {**s.ipopt_options, **extra}
        res, row = {}, {"options": extra}
        for b in ("ipopt", "pyomo"):
            res[b], row[b] = run(b, opts, forms[b])
        d_obj = abs(res["ipopt"].objective - res["pyomo"].objective)
        dphi = _phase_difference(res["ipopt"], res["pyomo"])
        row.update(objective_difference=float(d_obj), max_phase_difference=dphi,
                   same_iterations=res["ipopt"].iterations == res["pyomo"].iterations,
                   same_optimum=bool(res["ipopt"].ok and res["pyomo"].ok and d_obj <= tol and dphi <= tol))
        out["runs"][label] = row
        if label == "default":
            results = res
    sx, row = run("ipopt", {**s.ipopt_options, "expand": True}, formulation("D", s, models, gamma))
    row.update(objective_difference=abs(sx.objective - results["ipopt"].objective),
               max_phase_difference=_phase_difference(sx, results["ipopt"]))
    out["ipopt_mx_vs_sx"] = row
    mono, default = out["runs"]["monotone"], out["runs"]["default"]
    out.update(ipopt=default["ipopt"], pyomo=default["pyomo"], objective_difference=default["objective_difference"],
               max_phase_difference=default["max_phase_difference"], same_optimum=mono["same_optimum"],
               same_optimum_default=default["same_optimum"])
    return out


# ------------------------------------------------------------------------------------------------- claims
def claims(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """The claims of Section 9.2 with our numbers and a verdict each."""
    rows = {r["case"]: r for r in doc["cases"]}
    out: list[dict[str, Any]] = []

    def add(text: str, thesis: Any, ours: Any, holds: bool | None) -> None:
        out.append({"claim": text, "thesis": thesis, "ours": ours,
                    "verdict": "holds" if holds else ("does not hold" if holds is not None else "not computed")})

    ie = {c: rows[c]["I_eval_percent"] for c in rows if rows[c].get("I_eval_percent") is not None}
    if "B" in ie:
        add("ARX predictions (case B) have the largest mismatch of the open-loop designs", "I_eval [5.96 5.11] %",
            ie["B"], all(max(ie["B"]) >= max(ie[c]) for c in ie if c in ("C", "D", "E")))
    if "B" in ie and "C" in ie:
        add("even-harmonic suppression (C) reduces the ARX mismatch of B", "[5.96 5.11] -> [3.50 4.63] %",
            {"B": ie["B"], "C": ie["C"]}, bool(np.mean(ie["C"]) < np.mean(ie["B"])))
    if "D" in ie:
        add("the NARX prediction (D) has a dramatically lower mismatch", "I_eval [0.04 0.03] %", ie["D"],
            bool(max(ie["D"]) < 0.1 * min(ie.get("B", [np.inf]))))
    nva = [rows[c]["narx_vs_arx"] for c in ("B", "C", "D", "E") if rows.get(c, {}).get("narx_vs_arx")]
    if nva:
        ratios = [x["ratio_arx_over_narx"] for x in nva]
        add("NARX beats ARX on the designed data by at least an order of magnitude (thesis: 149-170 times)",
            "[149 170]", ratios, bool(min(min(r) for r in ratios) >= 10.0))
    viol = {c: rows[c]["violations_column"] for c in rows if rows[c].get("violations_column") is not None}
    tol = 0.1 * LIMITS["max_abs_y"]
    narx_ok = [max(viol[c].values()) <= tol for c in ("D", "E") if c in viol]
    arx_bad = [max(viol[c].values()) > tol for c in ("B",) if c in viol]
    if narx_ok or arx_bad:
        add(f"the NARX designs (D, E) hold the limits on the column (to {tol:g}); the ARX design (B) is distorted "
            "off the limits", "B: |y| 0.0122 > 0.0085; D, E within", viol,
            bool(all(narx_ok) and all(arx_bad)) if narx_ok and arx_bad else None)
    if "F" in rows:
        f_y = rows["F"]["metrics"]
        add("closed loop (F): the column's outputs stay near the limits (|y| 0.0092, 0.0079 in the thesis)",
            "max|y| [0.0092 0.0079]", [max(abs(f_y["y1"]["max"]), abs(f_y["y1"]["min"])),
                                       max(abs(f_y["y2"]["max"]), abs(f_y["y2"]["min"]))],
            bool(max(rows["F"]["violations_column"].values()) <= tol))
    mpc = {c: rows[c].get("mpc") for c in rows if rows[c].get("mpc")}
    if mpc:
        good = {c: bool(max(m["noise-free"]["offset"]) <= 0.05) for c, m in mpc.items()}
        add("noise-free: all models give equivalent MPC control (offset <= 5 % of the step)", "Figure 44a",
            {c: m["noise-free"]["offset"] for c, m in mpc.items()}, all(good.values()))
        # under noise: judged over the noise draws, the count per case (never one draw); the thesis' statement
        # for a case holds when it holds in more than half of the draws
        judged = {}
        for c in ("A", "B", "C", "F"):
            ns = mpc.get(c, {}).get("noisy_seeds")
            if not ns:
                continue
            k, n, want = ns["tracking"], ns["seeds"], ns["thesis_tracks"]
            agree = k if want else n - k
            judged[c] = 2 * agree > n
            snr = ", ".join(f"{v:.2f}" for v in ns["snr_target_db"])
            add(f"noisy (SNR [{snr}] dB): the model of case {c} {'tracks' if want else 'cannot track'} "
                f"(offset <= {TRACK_OFFSET:g} of the step), over {n} noise draws",
                f"Figure 44b: case {c} {'tracks' if want else 'does not track'}",
                f"tracks in {k} of {n} draws (failed runs: {ns['failed']})", judged[c])
        if judged:
            add("noisy: the zippered (A) model cannot track; the modified zippered and closed-loop models can "
                "(each case's statement holding in most draws)", "Figure 44b",
                {c: f"{mpc[c]['noisy_seeds']['tracking']}/{mpc[c]['noisy_seeds']['seeds']} track"
                 for c in mpc if mpc[c].get("noisy_seeds")},
                bool(all(judged.values())) if len(judged) == 4 else None)
    if doc.get("backends"):
        b = doc["backends"]
        m = b["runs"]["monotone"]
        add("NARX designs solve through ipopt and pyomo alike (1e-6): the same NLP, the same optimum from the same "
            "start (Ipopt's monotone barrier update)", "issue acceptance",
            {"objective_difference": m["objective_difference"], "max_phase_difference": m["max_phase_difference"],
             "iterations": [m["ipopt"]["iterations"], m["pyomo"]["iterations"]]}, b["same_optimum"])
        c = b["ipopt_mx_vs_sx"]
        add("... and with crident's default options (the adaptive barrier update, which amplifies last-bit rounding: "
            "see ipopt MX vs SX)", "issue acceptance",
            {"objective_difference": b["objective_difference"], "max_phase_difference": b["max_phase_difference"],
             "iterations": [b["ipopt"]["iterations"], b["pyomo"]["iterations"]],
             "ipopt_mx_vs_sx_objective_difference": c["objective_difference"]}, b["same_optimum_default"])
    return out


def report_markdown(doc: dict[str, Any]) -> str:
    """Markdown page: Table 8 ours beside the thesis, violations, I_eval, NARX vs ARX, backends, MPC, claims."""
    lines = ["# Table 8: Weischedel-McAvoy column, designs run on the nonlinear column (ours beside the thesis)", ""]
    c = doc["column"]
    lines += [f"Column outputs scaled to the thesis gain (2.133): output unit = {c['output_scale_degR_per_unit']:.4g} "
              "degR.  " + (f"gamma = {doc['gamma']['gamma_used']:g} from the ARX gain (range "
                           f"[{doc['gamma']['gamma_range'][0]:.2f}, {doc['gamma']['gamma_range'][1]:.2f}]; thesis "
                           "[11.08, 15.03] -> 15)." if doc.get("gamma") else ""), ""]
    if doc["settings"].get("reduced"):
        lines += ["**Quick mode**: shortened periods, the numbers do not compare with the thesis.", ""]
    header = ["case", "signal", "CF", "paper", "PIPS", "paper", "max_dx", "paper", "max", "paper", "min", "paper",
              "I_eval %", "paper"]
    body = []
    for r in doc["cases"]:
        for k, sig in enumerate(sorted(r["metrics"], key=lambda n: ({"u": 0, "y": 1, "r": 2}[n[0]], n))):
            m, p = r["metrics"][sig], r["paper"].get(sig, {})
            iev = None
            if sig.startswith("y") and r.get("I_eval_percent"):
                iev = r["I_eval_percent"][int(sig[1]) - 1]
            body.append([r["case"] if k == 0 else "", sig, m["CF"], p.get("CF"), m["PIPS"], p.get("PIPS"),
                         m["max_dx"], p.get("max_dx"), m["max"], p.get("max"), m["min"], p.get("min"), iev,
                         p.get("I_eval_percent")])
    lines += [markdown_table(header, body), ""]
    vb = []
    for r in doc["cases"]:
        if r.get("violations_column") is None:
            continue
        v = r["verification"]
        vb.append([r["case"], r["status"], r["feasible"], v["max_residual"], r["objective"],
                   r["violations_design"]["du"] if r.get("violations_design") else None,
                   r["violations_column"]["du"], r["violations_column"]["dy"], r["violations_column"]["abs_y"],
                   r["solve_seconds"]])
    lines += ["## Designs verified against their predictors; limit violations on the column", "",
              markdown_table(["case", "status", "feasible", "max residual (own predictor)", "objective",
                              "design du excess", "column du excess", "column dy excess", "column |y| excess",
                              "solve s"], vb), ""]
    nb = [[r["case"], *r["narx_vs_arx"]["I_eval_arx"], *r["narx_vs_arx"]["I_eval_narx"],
           *r["narx_vs_arx"]["ratio_arx_over_narx"]] for r in doc["cases"] if r.get("narx_vs_arx")]
    if nb:
        lines += ["## NARX vs ARX on the designed data (I_eval % against the column, third cycle)", "",
                  markdown_table(["case", "ARX y1", "ARX y2", "NARX y1", "NARX y2", "ratio y1", "ratio y2"], nb), ""]
    b = doc.get("backends")
    if b:
        lines += ["## ipopt vs pyomo (case D, same start)", ""]
        for label, rr in b["runs"].items():
            i, p = rr["ipopt"], rr["pyomo"]
            lines += [f"- {label} options {rr['options']}: ipopt {i['objective']:.8f} ({i['status']}, "
                      f"{i['iterations']} iterations, {i['seconds']:.1f} s); pyomo {p['objective']:.8f} "
                      f"({p['status']}, {p['iterations']} iterations, {p['seconds']:.1f} s); objective difference "
                      f"{rr['objective_difference']:.2e}, largest phase difference {rr['max_phase_difference']:.2e} "
                      f"rad: {'same optimum' if rr['same_optimum'] else 'DIFFERENT'}."]
        c = b["ipopt_mx_vs_sx"]
        lines += [f"- control, ipopt on the same graph as SX (`expand=True`, default options): {c['objective']:.8f} "
                  f"({c['iterations']} iterations), objective difference from the MX solve "
                  f"{c['objective_difference']:.2e}, phases {c['max_phase_difference']:.2e} rad.", ""]
    def _inf(v: Any) -> list[float]:  # a failed test's inf reads back from the JSON as null
        return [float("inf") if x is None else x for x in v]

    mb, nb = [], []
    for r in doc["cases"]:
        m = r.get("mpc")
        if not m:
            continue
        for cond in ("noise-free", "noisy"):
            x = m[cond]
            mb.append([r["case"], cond if cond == "noise-free" else "noisy, draw 0", *_inf(x["offset"]),
                       *_inf(x["iae"]), *_inf(x["overshoot"])])
        ns = m.get("noisy_seeds")
        if ns:
            ok = [q for q in ns["per_seed"] if q["snr_db"] is not None]
            lo = np.min([q["snr_db"] for q in ok], axis=0) if ok else [np.nan] * 2
            hi = np.max([q["snr_db"] for q in ok], axis=0) if ok else [np.nan] * 2
            offs = np.array([_inf(q["offset"]) for q in ns["per_seed"]], dtype=float)
            want = ns["thesis_tracks"]
            nb.append([r["case"], ", ".join(f"{v:.2f}" for v in ns["snr_target_db"]), ns["snr_source"].split(" (")[0],
                       ", ".join(f"{v:.2f}" for v in ns["snr_at_thesis_level_db"]),
                       f"[{lo[0]:.2f}, {hi[0]:.2f}]", f"[{lo[1]:.2f}, {hi[1]:.2f}]",
                       "-" if want is None else ("tracks" if want else "does not track"),
                       f"{ns['tracking']} / {ns['seeds']}", ns["failed"], *np.median(offs, axis=0)])
    if mb:
        lines += ["## MPC setpoint test on the column (r = [0.05 -0.05], Table 9 tunings, 2nd-order ARX)", "",
                  markdown_table(["case", "data", "offset y1", "offset y2", "IAE y1", "IAE y2", "overshoot y1",
                                  "overshoot y2"], mb), ""]
    if nb:
        nz = doc.get("noise", {})
        lines += [f"### Under noise, over {nz.get('seeds')} noise draws per case", "",
                  "Noise: " + str(nz.get("rule", "")) + ". Implied noise level of the thesis (std per output, "
                  f"thesis units): {short(nz.get('thesis_noise_level'))}; the SNR it implies per case: "
                  f"{short(nz.get('implied_snr_db'))} (printed: B [-4.34, -3.55], C [-9.18, -8.00], "
                  "F [-7.93, -6.48]). A draw tracks when " + str(nz.get("tracking_rule", "")) + ".", "",
                  markdown_table(["case", "SNR target dB", "source", "SNR at the thesis' noise level",
                                  "measured SNR y1 (min, max)",
                                  "measured SNR y2 (min, max)", "thesis", "draws tracking", "failed runs",
                                  "median offset y1", "median offset y2"], nb), ""]
    band = doc.get("column_band")
    if band:
        th, ours = band["thesis_rms_y"], band["rms_y"]
        lines += ["## The column's response in the band (case A)", "",
                  f"Case A's input has the thesis' rms, and the column's gain is scaled to the thesis' (2.133); its "
                  f"outputs have rms {short(ours)} against the thesis' {short(th)} (Table 8: max|y| / CF): "
                  f"{short(band['ratio_to_thesis'])} times.  The difference is in the dynamics: over the band the "
                  f"outputs are {short(band['band_attenuation'])} of the static response K u here, "
                  f"{short(band['thesis_band_attenuation'])} in the thesis (its K of (2.133) and input rms).  The "
                  f"column calibrated to Table 4 (a steady state; the holdups are this model's choice) has time "
                  f"constants {short(band['time_constants_min'])} min; the prior of Table 5 puts the dominant one "
                  f"in [{band['prior_tau_dom_min'][0]}, {band['prior_tau_dom_min'][1]}] min.  Scaling every holdup by "
                  "c keeps Table 4's steady state and the gain and scales every time constant by c (the column "
                  "sampled at T / c):", ""]
        for sc in band["scalings"]:
            lines.append(f"- {sc['label']}: c = {sc['c']:.3g}, time constants {short(sc['time_constants_min'])} "
                         f"min: A's output rms {short(sc['rms_y'])}, {short(sc['ratio_to_thesis'])} times the "
                         "thesis'.")
        if len(band["scalings"]) == 2:
            inside, outside = band["scalings"]
            lines += ["", "The thesis reads the range [5, 20] min for the dominant time constant from the step "
                      "responses of Figure 37.  Within it the column can be only slightly slower: case A's outputs "
                      f"go from {short(band['ratio_to_thesis'])} to {short(inside['ratio_to_thesis'])} times the "
                      "thesis'.  Holding the prior's 5 min as the second time constant leaves them "
                      f"{short(outside['ratio_to_thesis'])} times the thesis' and puts the dominant time constant at "
                      f"{outside['time_constants_min'][0]:.3g} min, outside that range.  So no calibration within "
                      "the thesis' data brings the column to the thesis' response in the band, and the default "
                      "column (calibrated to Table 4, dominant time constant inside the prior) is kept.", ""]
    lines += ["## Claims of Section 9.2", ""]
    for cl in doc["claims"]:
        lines.append(f"- {cl['claim']}: thesis {cl['thesis']}; ours {short(cl['ours'])} -> **{cl['verdict']}**.")
    lines += ["", f"Wall time {doc.get('wall_seconds', float('nan')):.0f} s." if "wall_seconds" in doc else ""]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------- figures
def _plot_compare(path: Path, cycle: dict[str, np.ndarray], actual: dict[str, np.ndarray], title: str) -> Path:
    """Designed (predictor) vs column signals over one cycle, and the output state space."""
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    t = np.arange(actual["u"].shape[0]) * T
    for j in range(2):
        ax[0].step(t, actual["u"][:, j], where="post", lw=0.8, label=f"u{j + 1}")
        ax[1].plot(t, actual["y"][:, j], lw=0.9, label=f"y{j + 1} column")
        if "y" in cycle:
            ax[1].plot(t, cycle["y"][:, j], "--", lw=0.8, label=f"y{j + 1} design")
    ax[2].plot(actual["y"][:, 0], actual["y"][:, 1], "*", ms=3, color="tab:red", label="column")
    if "y" in cycle:
        ax[2].plot(cycle["y"][:, 0], cycle["y"][:, 1], "+", ms=3, color="tab:blue", label="design")
    lim = LIMITS["max_abs_y"]
    ax[2].plot([-lim, lim, lim, -lim, -lim], [-lim, -lim, lim, lim, -lim], "k:", lw=0.8)
    for a in ax:
        a.legend(fontsize=7)
    ax[0].set_xlabel("time (min)")
    ax[1].set_xlabel("time (min)")
    ax[2].set_xlabel("y1")
    ax[2].set_ylabel("y2")
    fig.suptitle(title)
    return _save(plt, fig, path)


def _plot_state_space(path: Path, runs: dict[str, Any]) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.8))
    for case, r in runs.items():
        u, y = r["run"].cycle(-1)
        ax[0].plot(u[:, 0], u[:, 1], ".", ms=2, label=case)
        ax[1].plot(y[:, 0], y[:, 1], ".", ms=2, label=case)
    ax[0].set_title("input state space (column)")
    ax[1].set_title("output state space (column)")
    for a in ax:
        a.legend(fontsize=7)
    return _save(plt, fig, path)


def _plot_mpc(path: Path, traces: dict[str, Any], samples: int) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    t = np.arange(samples) * T
    for col_i, cond in enumerate(("noise-free", "noisy")):
        for case, tr in traces.items():
            for j in range(2):
                ax[j, col_i].plot(t, tr[cond][:, j], lw=0.9, label=case)
        for j in range(2):
            ax[j, col_i].axhline(SETPOINT[j], color="k", ls=":", lw=0.8)
            ax[j, col_i].set_ylabel(f"y{j + 1}")
        ax[0, col_i].set_title(f"MPC setpoint test, models from {cond} data (Figure 44)")
        ax[1, col_i].set_xlabel("time (min)")
        ax[0, col_i].legend(fontsize=7)
    return _save(plt, fig, path)


__all__ = ["CASES", "LIMITS", "Settings", "closed_loop_on_column", "column", "compare_backends", "design", "fit_models",
           "formulation", "layout", "paper_rows", "pi_gains", "report_markdown", "reproduce", "table5", "verification",
           "write_json"]
