"""Chapter 3, Section 7 of the thesis: control-relevant MFD fits of the modified Shell fractionator (3.81).

Figures 46-54 and the claims of Sections 7.2.1-7.2.2: an open-loop experiment with orthogonal multisines, the
ETFE (3.2), MFD fits of order ``[na = nb = nd = 1]`` without and with the control-relevant weights of an MPC
((3.53)-(3.59)), and their evaluation against the true plant and in MPC setpoint tracking on the true plant.

Definitions (every one a choice, stated; the JSON repeats them under ``definitions``):

* **Plant**: :func:`crident.plants.named.shell_ch3_modified`, (3.81), with its disturbance channel; T = 4 min.
* **Band**: :func:`crident.signals.zippered_design` with ``tau_L = 48``, ``tau_H = 74``, ``alpha = 2``,
  ``beta = 3``, ``m = 2``, ``T = 4`` gives ``Ns = 698`` and ``ns = 10`` lines per channel (the thesis'
  numbers, checked on every run); the zippered grid of two channels covers the harmonics ``1 .. m ns = 20``
  (``w = 2 pi i / (Ns T)``, 0.00225 .. 0.0450 rad/min, which holds the band 0.0045 .. 0.0417).
* **Signal** (Figure 46, "orthogonal multisines", hf = 0), by ``design`` (:data:`DESIGNS`):

  - ``"zippered"`` (the default, the thesis' design: Section 7.1's ns = 10 lines per input, the zippered
    spectrum of Figure 13): :func:`crident.signals.layouts.zippered` with ``m = 2``, ``ns = 10``: input 1 on
    the odd harmonics 1..19, input 2 on the even harmonics 2..20, unit cosine amplitudes, Schroeder phases,
    each input scaled to unit rms (the thesis gives no amplitude).  One record of three periods from rest, the
    first discarded (``skip_cycles=1``): "the dataset of 2 cycles".  The ETFE (:func:`crident.frequency.etfe`
    on the layout) defines each element on its input's lines only; those columns are the mask ``T_m`` of
    (3.21)-(3.22) that every fit applies (:func:`crident.estimation.mfd.frequency_data`).
  - ``"full-column"`` (a DEPARTURE from the thesis, kept as an option and run beside it by default): one flat
    multisine ``s`` on the harmonics 1..20 on both inputs with the 2x2 Hadamard pattern over two records
    (``u = [s, s]``, ``u = [s, -s]``), each two periods from rest, the first discarded; every element is
    resolved on every line, so ``T_m`` never acts.  Its finding (stated in the report): the model-dependent
    weights drive the weighted fit to an inflated gain there.

  After one period (1400 min, 23 slowest time constants past the 60 min delay) the transient is below 1e-9 of
  the response.
* **Noise**: ``sigma_d^2 = 2.0`` on the disturbance input (:meth:`LinearPlant.simulate_with_disturbance`),
  white Gaussian per sample; noise seed ``s`` draws the disturbance of record ``k`` with seed ``2 s + k``.
* **Fits** (:func:`fit_models`, the one switch; Figure 45): order ``(a, b, d) = (1, 1, 1)``, full ``A``,
  Clarabel, with :mod:`crident.estimation.crpe`: the SK iteration from the equation-error fit, then
  Gauss-Newton ((3.77)-(3.78) with ``eps1 = 1e-6``, ``eps2 = 1e-8``, at most 20 + 20 iterations).  Unweighted:
  ``crpe_fit`` without a controller (``W2 = I``, ``W1 = I``).  Weighted: the same stages with the
  control-relevant weights ``W2 = -Wy S~``, ``W1 = C S~ V`` ((3.56)-(3.57)) of the MPC below redesigned on
  every iterate.
* **MPC**: :class:`crident.control.MPC` on each model, ``PH = 35``, ``MH = 5``, ``Ywt = [1, 1]``,
  ``Uwt = [45, 90]`` noise-free and ``[24, 48]`` noisy, unconstrained (a linear controller).
* **Weight spectrum** ``r - d``: a unit step of each setpoint, ``V = I / (1 - z^-1)`` (``d = 0``), so
  ``W1 = C S~ V`` is ``m x p``.  A single step direction (an ``m x 1`` post-weight, e.g. ``r = [1, 1]``) was
  tried first: it leaves the model error across that direction unweighted, and the weighted iterations then
  reach unstable or sign-changed models on which the MPC cannot even be designed (noise-free and in every
  noisy seed tried).
* **Tracking test**: a step ``r = R0 = [1, 1]`` of both setpoints from rest at t = 0.
* **Evaluation** per fit, on the ETFE lines, with ``P`` the true sampled response, ``P~`` the model, and
  ``C``, ``S~ = (I + P~ C)^-1`` of the MPC designed on the model (the nominal loop):
  ``output_error`` = ``sqrt(sum |P - P~|^2)`` over lines and elements, and relative to ``sqrt(sum |P|^2)``;
  ``weighted_error`` = ``sqrt(sum_l ||Wy S~ (P - P~) C S~ V||_F^2)`` ((3.53), each model with its own loop) and
  ``weighted_error_masked`` with ``T_m`` before the post-weight (3.58), the criterion the fit minimises;
  the weight per line ``sigma_max(Wy S~) sigma_max(C S~ V)`` (the induced norm of ``E -> Wy S~ E C S~ V``) and its
  DC limit (:func:`dc_weight`: ``Wy S~ -> 0`` there but ``C S~ V`` grows as ``1 / (1 - z^-1)``; the product is
  largest at DC);
  ``spectral_radius`` = ``rho((P - P~) C S~)`` per line ((3.54), ``P~^-1 H~ = C S~``); singular values of the
  pre-weight ``Wy S~``, of the post-weight ``C S~ V`` and of the error ``P - P~``; the steady-state gain error
  ``||G(1) - G~(1)||_2 / ||G(1)||_2``; open-loop unit steps of each input over 150 samples (600 min); MPC
  tracking of ``R0`` on the TRUE plant (3.81) over :data:`TRACK_SAMPLES` samples
  (:func:`crident.control.simulate_loop`): offset = ``|mean(r - y)|`` over the last 10 % of the samples (a
  fraction of the unit step), IAE = ``sum |r - y| T`` (min), overshoot (% of the step).
* **Low / high frequencies**: the first and the last quarter of the lines (harmonics 1-5 and 16-20,
  0.0022-0.0113 and 0.036-0.045 rad/min).

* **Claims under noise** are judged per seed (:data:`SEED_TESTS`): each states in how many of the seeds it
  holds, and holds when it holds in more than half.  On the thesis' design a claim that does not hold is read
  as a failure of the claim (experiment, mask and weights reproduced), with its evidence.

Outputs: ``chapter3.json`` (definitions, the noise-free run, the noisy runs per seed and aggregated
mean/median/min/max, the claims with their numbers, seed counts and verdicts, the weights, and under
``comparison`` the same for the other design), ``chapter3.md`` (each claim of Sections 7.2.1-7.2.2 beside the
number that tests it, the failures with their evidence, the weight per line, the other design's finding) and
``chapter3/fig46.png`` .. ``chapter3/fig54.png`` (of the design).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import interrupt
from crident._figures import finish, panels
from crident.errors import InputError, SolveFailed, require_choice, require_int
from crident.executor import sweep
from crident.io import write_json
from crident.plants import named
from crident.reproduce.common import atomic_write_text, format_cell, markdown_table, progress_bar
from crident.signals import flat, synthesize, zippered, zippered_design

T = 4.0
TAU_L, TAU_H, ALPHA, BETA = 48.0, 74.0, 2.0, 3.0
M_INPUTS = 2
NS_THESIS, NS_LINES_THESIS = 698, 10
ORDERS = (1, 1, 1)
SIGMA_D2 = 2.0
PH, MH = 35, 5
YWT = (1.0, 1.0)
UWT = {"noise-free": (45.0, 90.0), "noisy": (24.0, 48.0)}
R0 = (1.0, 1.0)
TRACK_SAMPLES = 400
TRACK_LONG = 1600
"""A second, long tracking run (6400 min): the offset left once slow modes have had time to settle."""
STEP_SAMPLES = 150
OFFSET_TOL = 0.02
CONDITIONS = ("noise-free", "noisy")
FITS = ("unweighted", "weighted")
HADAMARD = np.array([[1.0, 1.0], [1.0, -1.0]])
"""Full-column design: row ``k`` holds the signs of the two inputs in record ``k`` (cycle A, cycle B)."""
DESIGNS = ("zippered", "full-column")
"""The experiments: the thesis' zippered design (the default) and the full-column departure."""
ZIPPERED_PERIODS = 3
"""Zippered design: one record of three periods from rest, the first skipped ("the dataset of 2 cycles")."""


@dataclass
class Settings:
    """What to run.

    Attributes
    ----------
    seeds : int
        Noise seeds of the noisy case (>= 1; the acceptance asks for at least 20).
    seed : int
        First noise seed (seeds ``seed .. seed + seeds - 1``).
    reduced : bool
        Quick mode (3 seeds): the mode of the tests.
    design : str
        The experiment of the claims and figures (:data:`DESIGNS`): ``"zippered"``, the thesis' (default), or
        ``"full-column"``, the departure.
    compare : bool
        Also run the other design over the same seeds and state its numbers beside (default True).
    notes : list of str
        Notes carried into the summary.
    """

    seeds: int = 20
    seed: int = 0
    reduced: bool = False
    design: str = "zippered"
    compare: bool = True
    notes: list[str] = field(default_factory=list)

    @classmethod
    def quick(cls) -> Settings:
        """Three noise seeds (``--quick``): the mode of the tests."""
        return cls(seeds=3, reduced=True)

    def set_starts(self, n: int) -> None:
        """``--starts`` does not apply: nothing here is a multistart search."""
        raise InputError("--starts: chapter3 has no multistart search (use --seeds for the noise seeds)")


# ---------------------------------------------------------------------------------------------- experiment
@dataclass(frozen=True)
class ExperimentDesign:
    """The design of the experiment (Figure 46).

    Attributes
    ----------
    name : str
        ``"zippered"`` (the thesis' design, Section 7.1 and Figure 13: input 1 on the odd, input 2 on the even
        harmonics 1..20) or ``"full-column"`` (a departure: both inputs on every harmonic, a +- pattern over two
        records).
    Ns : int
        Period (samples).
    ns : int
        Lines per channel of the zippered design (the band's size).
    harmonics : ndarray of int, shape (m ns,)
        The harmonics of the ETFE lines, 1..20.
    excited : ndarray of bool, shape (m ns, m)
        ``excited[l, j]``: input ``j`` has power on line ``l``, the mask ``T_m`` of (3.21)-(3.22) (all True on
        the full-column design).
    patterns : ndarray, shape (records, Ns, m)
        One period of the input of each record (unit rms per input).
    periods : int
        Periods per record (the first is the transient the ETFE skips).
    layout : crident.signals.layout.Layout or None
        The zippered layout (:func:`crident.signals.layouts.zippered`); None on the full-column design (the data
        decide the lines there).
    w_band : tuple of float
        The band (2.7), rad/min.
    """

    name: str
    Ns: int
    ns: int
    harmonics: np.ndarray
    excited: np.ndarray
    patterns: np.ndarray
    periods: int
    layout: Any
    w_band: tuple[float, float]

    @property
    def departure(self) -> bool:
        """True for the full-column design (not the thesis' experiment)."""
        return self.name != "zippered"


def experiment_design(design: str = "zippered") -> ExperimentDesign:
    """The band from the guideline code and the inputs of ``design`` (one of :data:`DESIGNS`; module notes)."""
    require_choice("design", design, DESIGNS)
    d = zippered_design(TAU_L, TAU_H, ALPHA, BETA, M_INPUTS, T=T)
    if (d.Ns, d.ns) != (NS_THESIS, NS_LINES_THESIS):  # the thesis' design; a change of the guideline code shows
        raise InputError(f"the guideline gives Ns = {d.Ns}, ns = {d.ns}; the thesis has Ns = {NS_THESIS}, "
                         f"ns = {NS_LINES_THESIS}")
    Ns, n_lines = int(d.Ns), M_INPUTS * int(d.ns)
    band = (float(d.w_low), float(d.w_high))
    if design == "zippered":
        lay = zippered(M_INPUTS, Ns, T, int(d.ns), hf=0.0, lf=0.0)
        u = synthesize(lay, "schroeder")
        u = u / np.sqrt(np.mean(u ** 2, axis=0))
        excited = lay.amplitude_matrix() > 0.0
        if lay.indices.tolist() != list(range(1, n_lines + 1)) or not np.all(excited.sum(axis=1) == 1):
            raise InputError(f"the zippered layout of {M_INPUTS} inputs x {d.ns} lines does not cover the harmonics "
                             f"1..{n_lines} with one input per line")
        return ExperimentDesign(design, Ns, int(d.ns), lay.indices.astype(int), excited, u[None], ZIPPERED_PERIODS,
                                lay, band)
    s = synthesize(flat(Ns, T, n_lines), "schroeder")[:, 0]
    s = s / np.sqrt(np.mean(s ** 2))
    patterns = np.stack([np.column_stack([h[0] * s, h[1] * s]) for h in HADAMARD])
    return ExperimentDesign(design, Ns, int(d.ns), np.arange(1, n_lines + 1), np.ones((n_lines, M_INPUTS), bool),
                            patterns, 2, None, band)


def run_experiment(ex: ExperimentDesign, sigma_d2: float, seed: int | None
                   ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The records of ``ex``, each ``ex.periods`` periods from rest: inputs and outputs ``(periods Ns, 2)`` (the
    first period is the transient the ETFE skips); record ``k`` of noise seed ``s`` draws with seed ``2 s + k``."""
    P = named.shell_ch3_modified()
    us, ys = [], []
    for k, pattern in enumerate(ex.patterns):
        u = np.tile(pattern, (ex.periods, 1))
        sd = None if seed is None else 2 * int(seed) + k
        res = P.simulate_with_disturbance(u, T, sigma_d2, sd)
        us.append(u)
        ys.append(res.y)
    return us, ys


def estimate_frf(ex: ExperimentDesign, us: list[np.ndarray], ys: list[np.ndarray]) -> Any:
    """The ETFE of the records (one transient period skipped in each), on the design's layout when it has one:
    on the zippered design each element is defined on its input's lines only, and those columns are the mask
    ``T_m`` the fits use (:func:`crident.estimation.mfd.frequency_data`)."""
    from crident.frequency import etfe

    F = etfe(us, ys, ex.Ns, T, skip=1, layout=ex.layout)
    got = F.defined.all(axis=1)
    if F.indices.tolist() != ex.harmonics.tolist() or not np.array_equal(got, ex.excited):
        raise InputError(f"the ETFE of the {ex.name} design defines the columns {got.astype(int).tolist()} on the "
                         f"lines {F.indices.tolist()}, not the design's mask T_m")
    return F


def step_spectra(indices: np.ndarray, Ns: int) -> np.ndarray:
    """The setpoint step spectra of the weights: ``r - d = e_k / (1 - z^-1)``, a unit step of setpoint ``k``
    (``d = 0``), one column per setpoint, on the lines ``z = exp(j 2 pi i / Ns)``; shape (lines, p, p) complex
    (``V_l = I / (1 - z^-1)``)."""
    z = np.exp(2j * np.pi * np.asarray(indices, dtype=float) / Ns)
    return np.eye(len(R0))[None, :, :] / (1.0 - 1.0 / z)[:, None, None]


# ---------------------------------------------------------------------------------------------- fits
def mpc_for(model: Any, uwt: tuple[float, float]) -> Any:
    """The unconstrained MPC (PH 35, MH 5, Ywt [1 1], ``uwt``) designed on ``model``."""
    from crident.control import MPC

    return MPC(model, T, PH=PH, MH=MH, Ywt=list(YWT), Uwt=list(uwt))


def mpc_controller(uwt: tuple[float, float]) -> Any:
    """``model -> controller``: the MPC of :func:`mpc_for` as a linear controller (redesigned on each model)."""
    return lambda model: mpc_for(model, uwt).as_linear_controller()


@dataclass
class FitOutcome:
    """One fit: the model (None when it failed), its status and how it was made."""

    model: Any
    status: str
    method: str
    iterations: int
    seconds: float
    stages: dict[str, str] = field(default_factory=dict)


FIT_METHOD = ("crident.estimation.crpe.crpe_fit: SK iteration (from the equation-error fit) then Gauss-Newton "
              "(weighted: steps kept at max rho < 1, (3.54)), full A, clarabel, eps1 = 1e-6, "
              "eps2 = 1e-8, at most 20 + 20 iterations")
SK_ITERATIONS = GN_ITERATIONS = 20
EPS1, EPS2 = 1e-6, 1e-8


def weights_of(controller: Any, indices: np.ndarray, Ns: int) -> Any:
    """``model -> (W2, W1)``: the output-error weights of the loop of ``model`` and ``controller`` (a
    controller or a callable ``model -> controller``), ``W2 = -Wy S~`` (lines, p, p) and
    ``W1 = C S~ V`` (lines, m, p), one column per setpoint step of :func:`step_spectra`, each column
    :func:`crident.estimation.crpe.control_relevant_weights` of that spectrum (without ``A^-1``)."""
    from crident.estimation.crpe import control_relevant_weights

    V = step_spectra(indices, Ns)
    w = 2 * np.pi * np.asarray(indices, dtype=float) / (Ns * T)

    def weights(model: Any) -> tuple[np.ndarray, np.ndarray]:
        cols = [control_relevant_weights(model, controller, V[:, :, k], w, T, list(YWT), include_denominator=False)
                for k in range(V.shape[2])]
        return cols[0][0], np.concatenate([c[1] for c in cols], axis=2)

    return weights


def fit_models(F: Any, uwt: tuple[float, float]) -> dict[str, FitOutcome]:
    """The unweighted and the weighted fit of order (1, 1, 1) to the ETFE ``F`` (the one place the fit is
    chosen; Figure 45).

    Both are :func:`crident.estimation.crpe.crpe_fit` (SK iteration from the equation-error fit, then
    Gauss-Newton).  Unweighted: no controller.  Weighted: the MPC of ``uwt`` redesigned on every iterate and
    the setpoint step spectra of :func:`step_spectra` (``r - d = V``, one column per setpoint: a post-weight
    ``m x p``), so the weights are those of :func:`weights_of`; the Gauss-Newton steps are kept at
    ``max rho < 1`` (3.54).  (One step direction alone, ``r = [1, 1]``, leaves the error across it
    unweighted: the fits then wander to unstable or sign-changed models whose MPC cannot be designed;
    measured while building this.)
    """
    from crident.estimation.crpe import crpe_fit

    out: dict[str, FitOutcome] = {}
    weighted = {"controller": mpc_controller(uwt), "spectrum": step_spectra(F.indices, F.Ns), "Wy": list(YWT)}
    for name, kw in (("unweighted", {}), ("weighted", weighted)):
        t0 = time.perf_counter()
        try:
            res = crpe_fit(F, *ORDERS, sk_iterations=SK_ITERATIONS,
                           gn_iterations=GN_ITERATIONS, eps1=EPS1, eps2=EPS2, **kw)
            out[name] = FitOutcome(res.model if res.ok else None, str(res.status), FIT_METHOD, res.iterations,
                                   time.perf_counter() - t0, dict(res.stages))
        except (InputError, SolveFailed) as exc:
            out[name] = FitOutcome(None, f"failed: {exc}", FIT_METHOD, 0, time.perf_counter() - t0)
    return out


# ---------------------------------------------------------------------------------------------- evaluation
def bands(n_lines: int) -> tuple[slice, slice]:
    """The low and the high frequencies: the first and the last quarter of the lines."""
    q = max(1, n_lines // 4)
    return slice(0, q), slice(n_lines - q, n_lines)


def loop_quantities(model: Any, controller: Any, indices: np.ndarray, Ns: int,
                    P_true: np.ndarray) -> dict[str, np.ndarray]:
    """Per line: the model response, the error ``E = P - P~``, the weights ``Wy S~`` and ``C S~ V``
    (:func:`weights_of`, the nominal loop of the model), the weighted error ``Wy S~ E C S~ V`` (lines, p, p)
    and the spectral radius (:func:`crident.estimation.crpe.spectral_radius`)."""
    from crident.estimation.crpe import spectral_radius

    Pm = model.line_response(indices, Ns, T)
    E = P_true - Pm
    pre, post = weights_of(controller, indices, Ns)(model)
    pre = -pre  # (3.56) carries a minus sign; the norms do not see it
    ew = pre @ E @ post
    rho = spectral_radius(E, model, controller, 2 * np.pi * np.asarray(indices, dtype=float) / (Ns * T), T)
    return {"Pm": Pm, "E": E, "pre": pre, "post": post, "ew": ew, "rho": rho}


DC_FACTOR = 10 ** 6
"""The DC limit of the weight is read at ``w_1 / DC_FACTOR`` (line 1 of a period ``DC_FACTOR Ns``); the step
spectrum and the controller's integrator are infinite at DC itself, their product in (3.53) is not."""


def weight_norms(pre: np.ndarray, post: np.ndarray) -> np.ndarray:
    """Per line, the factor by which the model error enters (3.53): the induced 2-norm of ``E -> pre E post``,
    ``sigma_max(pre) sigma_max(post)`` (``pre`` (lines, p, p), ``post`` (lines, m, k)); shape (lines,)."""
    return np.linalg.norm(pre, 2, axis=(1, 2)) * np.linalg.norm(post, 2, axis=(1, 2))


def dc_weight(model: Any, controller: Any, Ns: int) -> dict[str, float]:
    """The weight of :func:`weight_norms` at DC (its limit: read at ``w_1 / DC_FACTOR`` and ``w_1 /
    (DC_FACTOR / 10)``, both given so the convergence shows), with the pre- and post-weight norms there:
    ``Wy S~ -> 0`` (the MPC integrates) while ``C S~ V`` grows as ``1 / (1 - z^-1)``."""
    out: dict[str, float] = {}
    for key, f in (("weight", DC_FACTOR), ("weight_coarse", DC_FACTOR // 10)):
        pre, post = weights_of(controller, np.array([1]), Ns * f)(model)
        out[key] = float(weight_norms(pre, post)[0])
        if f == DC_FACTOR:
            out["pre"] = float(np.linalg.norm(pre[0], 2))
            out["post"] = float(np.linalg.norm(post[0], 2))
            out["w_rad_per_min"] = float(2 * np.pi / (Ns * f * T))
    return out


def evaluate_fit(fo: FitOutcome, uwt: tuple[float, float], indices: np.ndarray, Ns: int,
                 P_true: np.ndarray, keep_traces: bool, excited: np.ndarray | None = None) -> dict[str, Any]:
    """Every number of one fit (module notes); traces (``step``, ``track``) when ``keep_traces``; ``excited``
    (lines, m) is the design's mask ``T_m`` (default every column), for ``weighted_error_masked``."""
    from crident.control import simulate_loop

    P = named.shell_ch3_modified()
    row: dict[str, Any] = {"status": fo.status, "stages": fo.stages, "method": fo.method,
                           "iterations": fo.iterations, "fit_seconds": fo.seconds}
    if fo.model is None:
        return {**row, "ok": False}
    model = fo.model
    mpc = mpc_for(model, uwt)
    ctrl = mpc.as_linear_controller()
    q = loop_quantities(model, ctrl, indices, Ns, P_true)
    lo, hi = bands(indices.size)
    E = q["E"]
    absE2 = np.abs(E) ** 2
    rho = q["rho"]
    G_true, G_mod = P.gain(), model.gain()
    rel_gain = float(np.linalg.norm(G_mod - G_true, 2) / np.linalg.norm(G_true, 2))
    line_rel = np.sqrt(absE2.sum(axis=(1, 2)) / (np.abs(P_true) ** 2).sum(axis=(1, 2)))
    res = simulate_loop(P, ctrl, np.asarray(R0, dtype=float), T=T, N=TRACK_SAMPLES)
    off = res.offset_fraction
    long = simulate_loop(P, ctrl, np.asarray(R0, dtype=float), T=T, N=TRACK_LONG)
    off_long = long.offset_fraction
    weight = weight_norms(q["pre"], q["post"])
    Tm = np.ones(E.shape[::2], dtype=bool) if excited is None else np.asarray(excited, dtype=bool)
    ew_masked = q["pre"] @ (E * Tm[:, None, :]) @ q["post"]  # (3.58): T_m before the post-weight
    row.update({
        "ok": True,
        "weight_per_line": weight.tolist(), "weight_dc": dc_weight(model, ctrl, Ns),
        "theta": np.asarray(model.theta).tolist(),
        "gain": G_mod.tolist(), "gain_relative_error": rel_gain,
        "output_error": float(np.sqrt(absE2.sum())),
        "output_error_relative": float(np.sqrt(absE2.sum() / (np.abs(P_true) ** 2).sum())),
        "output_error_relative_low": float(np.sqrt(absE2[lo].sum() / (np.abs(P_true[lo]) ** 2).sum())),
        "output_error_relative_high": float(np.sqrt(absE2[hi].sum() / (np.abs(P_true[hi]) ** 2).sum())),
        "output_error_relative_per_line": line_rel.tolist(),
        "weighted_error": float(np.sqrt(np.sum(np.abs(q["ew"]) ** 2))),
        "weighted_error_masked": float(np.sqrt(np.sum(np.abs(ew_masked) ** 2))),
        "spectral_radius": rho.tolist(),
        "spectral_radius_max": float(rho.max()),
        "spectral_radius_low_max": float(rho[lo].max()), "spectral_radius_low_mean": float(rho[lo].mean()),
        "spectral_radius_high_max": float(rho[hi].max()), "spectral_radius_high_mean": float(rho[hi].mean()),
        "sv_pre": np.linalg.svd(q["pre"], compute_uv=False).tolist(),
        "sv_post": np.linalg.svd(q["post"], compute_uv=False).tolist(),
        "sv_error": np.linalg.svd(E, compute_uv=False).tolist(),
        "sv_error_low_max": float(np.linalg.svd(E[lo], compute_uv=False).max()),
        "sv_error_low_mean": float(np.linalg.svd(E[lo], compute_uv=False)[:, 0].mean()),
        "sv_error_high_max": float(np.linalg.svd(E[hi], compute_uv=False).max()),
        "model_poles_max_modulus": float(np.abs(model.poles()).max()),
        "loop_stable": bool(res.stable),
        "loop_max_pole_modulus": None if res.poles is None else float(np.abs(res.poles).max()),
        "offset": off.tolist(), "iae": np.asarray(res.iae).tolist(),
        "overshoot_pct": np.asarray(res.overshoot).tolist(),
        "settling_time": np.asarray(res.settling_time).tolist(),
        "offset_free": bool(res.stable and np.all(off <= OFFSET_TOL)),
        "offset_long": off_long.tolist(),
    })
    if keep_traces:
        steps = []
        for j in range(2):
            u = np.zeros((STEP_SAMPLES, 2))
            u[:, j] = 1.0
            steps.append(np.asarray(model.simulate(u)))
        row["_traces"] = {"step": steps, "track": res, "Pm": q["Pm"]}
    return row


def true_steps() -> list[np.ndarray]:
    """Open-loop unit steps of each input on the true plant, each (STEP_SAMPLES, 2)."""
    P = named.shell_ch3_modified()
    out = []
    for j in range(2):
        u = np.zeros((STEP_SAMPLES, 2))
        u[:, j] = 1.0
        out.append(P.simulate(u, T)[0])
    return out


def run_condition(ex: ExperimentDesign, condition: str, seed: int | None, keep_traces: bool) -> dict[str, Any]:
    """Experiment, ETFE, both fits and their evaluation for one condition and seed."""
    sigma = 0.0 if condition == "noise-free" else SIGMA_D2
    us, ys = run_experiment(ex, sigma, seed)
    F = estimate_frf(ex, us, ys)
    P_true = named.shell_ch3_modified().line_response(F.indices, ex.Ns, T)
    uwt = UWT[condition]
    fits = fit_models(F, uwt)
    G = F.response
    out: dict[str, Any] = {
        "condition": condition, "seed": -1 if seed is None else int(seed),
        "etfe_relative_error": float(np.sqrt(np.nansum(np.abs(G - P_true) ** 2) / np.sum(np.abs(P_true) ** 2))),
        "etfe_max_relative_error": float(np.nanmax(np.abs(G - P_true)) / np.abs(P_true).max()),
        "fits": {k: evaluate_fit(fo, uwt, F.indices, ex.Ns, P_true, keep_traces, ex.excited)
                 for k, fo in fits.items()},
    }
    fu, fw = out["fits"]["unweighted"], out["fits"]["weighted"]
    if fu.get("ok") and fw.get("ok"):  # how far apart the two models are, per band (NF1)
        D = fits["weighted"].model.line_response(F.indices, ex.Ns, T) - \
            fits["unweighted"].model.line_response(F.indices, ex.Ns, T)
        lo, hi = bands(F.indices.size)
        for name, b in (("low", lo), ("high", hi)):
            out[f"model_difference_{name}"] = float(np.sqrt(np.sum(np.abs(D[b]) ** 2) / np.sum(np.abs(P_true[b]) ** 2)))
    if keep_traces:
        out["_traces"] = {"u": us, "y": ys, "F": F, "P_true": P_true}
    return out


# ---------------------------------------------------------------------------------------------- summary
SCALARS = ("output_error", "output_error_relative", "output_error_relative_low", "output_error_relative_high",
           "weighted_error", "weighted_error_masked", "gain_relative_error", "spectral_radius_max",
           "spectral_radius_low_max", "spectral_radius_low_mean", "spectral_radius_high_max",
           "spectral_radius_high_mean", "sv_error_low_max", "sv_error_low_mean", "sv_error_high_max")
PER_OUTPUT = ("offset", "offset_long", "iae", "overshoot_pct")


def _stats(vals: list[float]) -> dict[str, float | None]:
    v = np.asarray([x for x in vals if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "median": None, "min": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()),
            "n": int(v.size)}


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per fit: mean/median/min/max over the seeds of every scalar, per output of offset/IAE/overshoot, the
    per-line spectral radius (median, min, max per line), the fraction of offset-free loops, and the paired
    fraction of seeds where the weighted fit beats the unweighted."""
    out: dict[str, Any] = {"seeds": [r["seed"] for r in runs],
                           "etfe_relative_error": _stats([r["etfe_relative_error"] for r in runs])}
    for k in FITS:
        rows = [r["fits"][k] for r in runs if r["fits"][k].get("ok")]
        agg: dict[str, Any] = {"n_ok": len(rows), "n": len(runs)}
        for key in SCALARS:
            agg[key] = _stats([x[key] for x in rows])
        for key in PER_OUTPUT:
            agg[key] = [_stats([x[key][i] for x in rows]) for i in range(2)]
        agg["offset_free_fraction"] = (sum(x["offset_free"] for x in rows) / len(runs)) if runs else None
        agg["stable_fraction"] = (sum(x["loop_stable"] for x in rows) / len(runs)) if runs else None
        if rows:
            rho = np.asarray([x["spectral_radius"] for x in rows])
            agg["spectral_radius_per_line"] = {"median": np.median(rho, axis=0).tolist(),
                                               "min": rho.min(axis=0).tolist(), "max": rho.max(axis=0).tolist()}
        out[k] = agg
    pairs = [(r["fits"]["unweighted"], r["fits"]["weighted"]) for r in runs
             if r["fits"]["unweighted"].get("ok") and r["fits"]["weighted"].get("ok")]
    out["pairs"] = len(pairs)
    if pairs:
        out["weighted_lower_weighted_error_fraction"] = sum(w["weighted_error"] < u["weighted_error"]
                                                            for u, w in pairs) / len(pairs)
        out["weighted_lower_iae_fraction"] = sum(sum(w["iae"]) < sum(u["iae"]) for u, w in pairs) / len(pairs)
    for key in ("gain_relative_error", "output_error_relative_low", "weighted_error",
                "weighted_error_masked"):
        # seeds (of those where both fits exist) in which the weighted fit's number is below the unweighted one's
        out[f"weighted_lower_{key}_count"] = int(sum(w[key] < u[key] for u, w in pairs))
    for k in FITS:
        rows = [r["fits"][k] for r in runs if r["fits"][k].get("ok")]
        if rows:
            wt = np.asarray([x["weight_per_line"] for x in rows])
            out[k]["weight_per_line"] = {"median": np.median(wt, axis=0).tolist(), "min": wt.min(axis=0).tolist(),
                                         "max": wt.max(axis=0).tolist()}
            out[k]["weight_dc"] = _stats([x["weight_dc"]["weight"] for x in rows])
    return out


def _strip(run: dict[str, Any]) -> dict[str, Any]:
    """A run without its traces (for the JSON)."""
    return {k: ({f: {kk: vv for kk, vv in v.items() if kk != "_traces"} for f, v in val.items()}
                if k == "fits" else val) for k, val in run.items() if k != "_traces"}


# ---------------------------------------------------------------------------------------------- claims
def _fmt(x: Any) -> str:
    return format_cell(x, digits=4, missing="n/a")


def _iae(row: dict[str, Any]) -> float:
    return float(sum(row["iae"]))


SEED_TESTS: dict[str, Any] = {
    "NY1": lambda u, w: w["output_error_relative_high"] > w["output_error_relative_low"],
    "NY2": lambda u, w: (u["gain_relative_error"] > 0.05 and w["gain_relative_error"] > 0.05
                         and abs(u["gain_relative_error"] - w["gain_relative_error"]) <= 0.10),
    "NY3": lambda u, w: bool(w["offset_free"]),
    "NY4": lambda u, w: _iae(u) > _iae(w),
    "NY5": lambda u, w: w["spectral_radius_high_mean"] <= 0.5 * u["spectral_radius_high_mean"],
    "NY6": lambda u, w: w["sv_error_low_mean"] < u["sv_error_low_mean"],
    "NY7": lambda u, w: w["weighted_error_masked"] < u["weighted_error_masked"],
    "NY8": lambda u, w: bool(w["offset_free"] and (not u["offset_free"] or _iae(u) > _iae(w))),
}
"""The test of each noisy claim in one seed, on the seed's unweighted (``u``) and weighted (``w``) rows.  A noisy
claim holds when its test holds in more than half of the seeds (a seed where a fit failed counts against it)."""


def seed_counts(runs: list[dict[str, Any]]) -> dict[str, int]:
    """For each noisy claim of :data:`SEED_TESTS`, the number of seeds in which its test holds."""
    pairs = [(r["fits"]["unweighted"], r["fits"]["weighted"]) for r in runs
             if r["fits"]["unweighted"].get("ok") and r["fits"]["weighted"].get("ok")]
    return {cid: int(sum(bool(t(u, w)) for u, w in pairs)) for cid, t in SEED_TESTS.items()}


def claims(nf: dict[str, Any], agg: dict[str, Any], runs: list[dict[str, Any]],
           departure: bool = False) -> list[dict[str, Any]]:
    """Each claim of Sections 7.2.1-7.2.2 (and the issue's acceptance on Shell) with the number that tests it and
    the verdict (``holds`` True/False, None when it cannot be judged).

    A noisy claim is judged over the seeds (:data:`SEED_TESTS`): ``seeds`` and ``holds_in`` give the count, and
    it holds when ``holds_in > seeds / 2``.  ``reading`` says what a failure means: on the thesis' design
    (``departure`` False) a claim that does not hold is a failure of the claim (the thesis' experiment and method
    are reproduced); on the full-column departure it is not a test of the thesis' claim.  ``evidence`` holds the
    numbers behind the verdict."""
    U, W = nf["fits"]["unweighted"], nf["fits"]["weighted"]
    nu, nw = agg["unweighted"], agg["weighted"]
    n = len(runs)
    counts = seed_counts(runs)
    out: list[dict[str, Any]] = []
    fail = ("not a test of the thesis' claim: the full-column design departs from its experiment" if departure
            else "a failure of the claim: the thesis' zippered experiment, mask T_m and weights are reproduced")

    def add(cid: str, section: str, text: str, test: str, measured: str, holds: bool | None,
            evidence: str = "") -> None:
        noisy = cid in SEED_TESTS
        out.append({"id": cid, "section": section, "claim": text, "test": test, "measured": measured,
                    "holds": holds, "seeds": n if noisy else None, "holds_in": counts[cid] if noisy else None,
                    "reading": "holds" if holds else (fail if holds is False else "not judged"),
                    "evidence": evidence or measured})

    def med(a: dict[str, Any], key: str, i: int | None = None) -> float | None:
        v = a[key] if i is None else a[key][i]
        return v["median"]

    def over(cid: str) -> bool:
        return bool(counts[cid] > n / 2)

    def tally(cid: str) -> str:
        return f"holds in {counts[cid]} of {n} seeds"

    ok = U.get("ok") and W.get("ok")
    if ok:
        # 7.2.1 noise-free
        d_lo, d_hi = nf["model_difference_low"], nf["model_difference_high"]
        add("NF1", "7.2.1", "The unweighted and weighted curvefits differ in the low-frequency area (Figure 47).",
            "relative difference of the two models' responses ||P~w - P~u|| / ||P|| on the low lines > on the high "
            "lines", f"low {_fmt(d_lo)}, high {_fmt(d_hi)} (relative output error on the low lines: unweighted "
            f"{_fmt(U['output_error_relative_low'])}, weighted {_fmt(W['output_error_relative_low'])})",
            bool(d_lo > d_hi))
        add("NF2", "7.2.1", "The weighted curves emphasise the low frequencies, so they have more accurate gains "
            "(Figure 48).", "relative steady-state gain error ||G~(1) - G(1)|| / ||G(1)||: weighted < unweighted",
            f"unweighted {_fmt(U['gain_relative_error'])}, weighted {_fmt(W['gain_relative_error'])}; the weight "
            f"at DC (the limit of sigma(Wy S~) sigma(C S~ V)) {_fmt(W['weight_dc']['weight'])} on the weighted "
            f"model's loop, {_fmt(W['weight_per_line'][-1])} on the top line",
            bool(W["gain_relative_error"] < U["gain_relative_error"]))
        add("NF3", "7.2.1", "With PH=35, MH=5, Ywt=[1 1], Uwt=[45 90] both models track without offset in y1 and "
            "y2 (Figure 49).", f"true loop stable and offset <= {OFFSET_TOL:g} of the step on both outputs, both fits",
            f"offsets unweighted {[_fmt(x) for x in U['offset']]}, weighted {[_fmt(x) for x in W['offset']]} "
            f"(after {TRACK_LONG} samples: unweighted {[_fmt(x) for x in U['offset_long']]}, weighted "
            f"{[_fmt(x) for x in W['offset_long']]})",
            bool(U["offset_free"] and W["offset_free"]))
        add("NF4", "7.2.1", "The spectral radius condition rho(E~ P~^-1 H~) < 1 holds for both fits in the low "
            "frequencies (Figure 50b).", "max of rho over the low lines < 1, both fits",
            f"unweighted {_fmt(U['spectral_radius_low_max'])}, weighted {_fmt(W['spectral_radius_low_max'])}",
            bool(U["spectral_radius_low_max"] < 1 and W["spectral_radius_low_max"] < 1))
        r_hi = W["spectral_radius_high_mean"] / max(U["spectral_radius_high_mean"], 1e-300)
        low_ok = W["spectral_radius_low_mean"] < U["spectral_radius_low_mean"]
        add("NF5", "7.2.1", "The spectral radius of the weighted model is lower than the unweighted in the low "
            "frequencies and similar in the high frequencies (Figure 50b).",
            "mean rho on the low lines: weighted < unweighted; on the high lines the ratio weighted/unweighted "
            "within [0.67, 1.5]",
            f"low: unweighted {_fmt(U['spectral_radius_low_mean'])}, weighted {_fmt(W['spectral_radius_low_mean'])}; "
            f"high ratio {_fmt(r_hi)}",
            bool(low_ok and 2 / 3 <= r_hi <= 1.5),
            f"low half {'holds' if low_ok else 'fails'}; high lines (harmonics 16-20) mean rho unweighted "
            f"{_fmt(U['spectral_radius_high_mean'])}, weighted {_fmt(W['spectral_radius_high_mean'])} (ratio "
            f"{_fmt(r_hi)}, {'inside' if 2 / 3 <= r_hi <= 1.5 else 'outside'} [0.67, 1.5]); per line: unweighted "
            f"{[_fmt(x) for x in U['spectral_radius'][-5:]]}, weighted {[_fmt(x) for x in W['spectral_radius'][-5:]]}")
        add("NF6", "issue 10 acceptance", "Noise-free: the weighted fit has the lower control-relevant weighted "
            "error.", "the fit's criterion (3.58), sqrt(sum_l ||Wy S~ (P - P~) T_m C S~ V||_F^2) with the design's "
            "mask T_m, each model with its own loop: weighted < unweighted",
            f"unweighted {_fmt(U['weighted_error_masked'])}, weighted {_fmt(W['weighted_error_masked'])} (on the "
            f"whole error, (3.53) without T_m: unweighted {_fmt(U['weighted_error'])}, weighted "
            f"{_fmt(W['weighted_error'])})",
            bool(W["weighted_error_masked"] < U["weighted_error_masked"]))
    else:
        out.append({"id": "NF", "section": "7.2.1", "claim": "noise-free claims", "test": "", "holds": None,
                    "measured": f"a noise-free fit failed: unweighted {U['status']}, weighted {W['status']}",
                    "seeds": None, "holds_in": None, "reading": "not judged", "evidence": ""})
    if nu["n_ok"] and nw["n_ok"]:
        tag = f"; judged per seed, holds when it holds in more than half of the {n} seeds"
        wl, wh = med(nw, "output_error_relative_low"), med(nw, "output_error_relative_high")
        add("NY1", "7.2.2", "Noisy: the weighted curvefits still emphasise the low frequency dynamics, with the most "
            "mismatch in the high frequencies (Figure 51).",
            "weighted fit: relative output error on the high lines > on the low lines" + tag,
            f"{tally('NY1')}; medians: weighted low {_fmt(wl)}, high {_fmt(wh)}", over("NY1"))
        gu, gw = med(nu, "gain_relative_error"), med(nw, "gain_relative_error")
        add("NY2", "7.2.2", "Noisy: no significant difference of the gains of the unweighted and weighted models; "
            "both have gain errors (Figure 52).",
            "relative gain errors both > 0.05 and within 0.10 of each other" + tag,
            f"{tally('NY2')}; medians: unweighted {_fmt(gu)}, weighted {_fmt(gw)}; the weighted gain error is below "
            f"the unweighted one's in {agg['weighted_lower_gain_relative_error_count']} of {n} seeds", over("NY2"))
        mo = [_fmt(med(nw, "offset", i)) for i in range(2)]
        mu = [_fmt(med(nu, "offset", i)) for i in range(2)]
        lw = [_fmt(med(nw, "offset_long", i)) for i in range(2)]
        lu = [_fmt(med(nu, "offset_long", i)) for i in range(2)]
        xo = [_fmt(nw["offset"][i]["max"]) for i in range(2)]
        settled = sum(1 for r in runs if r["fits"]["weighted"].get("ok") and r["fits"]["weighted"]["loop_stable"]
                      and max(r["fits"]["weighted"]["offset_long"]) <= OFFSET_TOL)
        track = (f"the weighted loop is within {OFFSET_TOL:g} after {TRACK_LONG} samples in {settled} of {n} seeds "
                 f"(slow rather than offset where it fails at {TRACK_SAMPLES}); offset-free loops (stable, "
                 f"offset <= {OFFSET_TOL:g} on both outputs after {TRACK_SAMPLES} "
                 f"samples): weighted {_fmt(nw['offset_free_fraction'])}, unweighted "
                 f"{_fmt(nu['offset_free_fraction'])} of the seeds; median offsets weighted {mo} (max {xo}), "
                 f"unweighted {mu}; after {TRACK_LONG} samples weighted {lw}, unweighted {lu}; stable loops "
                 f"weighted {_fmt(nw['stable_fraction'])}, unweighted {_fmt(nu['stable_fraction'])}")
        add("NY3", "7.2.2", "Noisy (Uwt=[24 48]): the MPC on the weighted model tracks without offset in y1 and y2 "
            "(Figure 53).", f"stable true loop and offset <= {OFFSET_TOL:g} on both outputs" + tag,
            f"{tally('NY3')}; {track}", over("NY3"))
        iu = [med(nu, "iae", i) for i in range(2)]
        iw = [med(nw, "iae", i) for i in range(2)]
        ou = [med(nu, "overshoot_pct", i) for i in range(2)]
        ow = [med(nw, "overshoot_pct", i) for i in range(2)]
        add("NY4", "7.2.2", "Noisy: the unweighted model suffers oscillation and slow responses in y1 and y2 "
            "(does worse than the weighted) (Figure 53).",
            "IAE summed over the outputs: unweighted > weighted" + tag,
            f"{tally('NY4')}; median IAE (min) unweighted {[_fmt(x) for x in iu]}, weighted "
            f"{[_fmt(x) for x in iw]}; median overshoot % unweighted {[_fmt(x) for x in ou]}, weighted "
            f"{[_fmt(x) for x in ow]}", over("NY4"))
        hu, hw = med(nu, "spectral_radius_high_mean"), med(nw, "spectral_radius_high_mean")
        ru, rw = nu.get("spectral_radius_per_line", {}), nw.get("spectral_radius_per_line", {})
        add("NY5", "7.2.2", "Noisy: the spectral radius of the weighted model is much lower than the unweighted in "
            "the high frequencies (Figure 54b).", "mean rho on the high lines: weighted <= half of unweighted" + tag,
            f"{tally('NY5')}; medians: unweighted {_fmt(hu)}, weighted {_fmt(hw)}", over("NY5"),
            f"{tally('NY5')}; median mean-rho on the high lines unweighted {_fmt(hu)}, weighted {_fmt(hw)} "
            f"(ratio {_fmt(hw / hu if hu else None)}); per-line medians on harmonics 16-20: unweighted "
            f"{[_fmt(x) for x in ru.get('median', [])[-5:]]}, weighted {[_fmt(x) for x in rw.get('median', [])[-5:]]}")
        eu, ew = med(nu, "sv_error_low_mean"), med(nw, "sv_error_low_mean")
        xu, xw = med(nu, "sv_error_low_max"), med(nw, "sv_error_low_max")
        add("NY6", "7.2.2", "Noisy: the model error of the weighted model is lower in the low frequencies "
            "(Figure 54a, bottom).", "largest singular value of P - P~ averaged over the low lines: weighted < "
            "unweighted" + tag, f"{tally('NY6')}; medians: unweighted {_fmt(eu)}, weighted {_fmt(ew)} (the maximum "
            f"over the low lines: unweighted {_fmt(xu)}, weighted {_fmt(xw)})", over("NY6"))
        wu, ww = med(nu, "weighted_error_masked"), med(nw, "weighted_error_masked")
        add("NY7", "issue 10 acceptance", "Noisy: the weighted fit has the lower control-relevant weighted error.",
            "the fit's criterion (3.58) with T_m against the true plant (as NF6): weighted < unweighted" + tag,
            f"{tally('NY7')}; medians: unweighted {_fmt(wu)}, weighted {_fmt(ww)}; on the whole error (3.53) the "
            f"weighted is lower in {agg['weighted_lower_weighted_error_count']} of {n} seeds (medians "
            f"{_fmt(med(nu, 'weighted_error'))}, {_fmt(med(nw, 'weighted_error'))})", over("NY7"))
        add("NY8", "issue 10 acceptance", "Noisy: the MPC on the weighted model tracks without offset while the "
            "unweighted one does worse.", "weighted loop offset-free and (the unweighted not offset-free or its IAE "
            "higher)" + tag, f"{tally('NY8')}; {track}", over("NY8"))
    else:
        out.append({"id": "NY", "section": "7.2.2", "claim": "noisy claims", "test": "", "holds": None,
                    "measured": "no noisy seed gave both fits", "seeds": n, "holds_in": 0,
                    "reading": "not judged", "evidence": ""})
    return out


CLAIM_IDS = ("NF1", "NF2", "NF3", "NF4", "NF5", "NF6", "NY1", "NY2", "NY3", "NY4", "NY5", "NY6", "NY7", "NY8")


# ---------------------------------------------------------------------------------------------- run
def run_design(ex: ExperimentDesign, seeds: list[int], bar: Any, keep_traces: bool
               ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The noise-free run and the noisy seeds of one design (traces of the first 20 seeds when ``keep_traces``)."""
    with interrupt.activity(f"chapter3 {ex.name} noise-free"):
        nf = run_condition(ex, "noise-free", None, keep_traces=keep_traces)
    if bar is not None:
        bar.update(1)
    tasks = [(ex, "noisy", sd, keep_traces and i < 20) for i, sd in enumerate(seeds)]
    with interrupt.activity(f"chapter3 {ex.name} noisy seeds"):
        noisy = sweep(condition_task, tasks, bar=bar, desc=f"chapter3 {ex.name} noisy seeds")
    return nf, noisy


def condition_task(task: tuple[ExperimentDesign, str, int | None, bool]) -> dict[str, Any]:
    """:func:`run_condition` of one ``(design, condition, seed, keep_traces)`` task (:func:`crident.executor.sweep`)."""
    ex, condition, seed, keep = task
    with interrupt.activity(f"chapter3 {ex.name} {condition} seed {seed}"):
        return run_condition(ex, condition, seed, keep_traces=keep)


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the noise-free case and the noisy seeds of the design (and of the other design when ``compare``); write
    ``chapter3.json``, ``chapter3.md`` and the figures (of the design).

    Returns
    -------
    list of dict
        One row per design, condition and fit (the aggregated numbers).
    """
    s = settings or Settings()
    require_int("seeds", s.seeds, 1)
    require_choice("design", s.design, DESIGNS)
    out = Path(out_dir)
    t0 = time.perf_counter()
    ex = experiment_design(s.design)
    others = [experiment_design(d) for d in DESIGNS if d != s.design] if s.compare else []
    seeds = [s.seed + i for i in range(s.seeds)]
    total = (1 + len(seeds)) * (1 + len(others))
    with progress_bar(progress, total, "chapter3", unit="run") as bar, interrupt.activity("chapter3"):
        nf, noisy = run_design(ex, seeds, bar, keep_traces=True)
        compared = [(o, *run_design(o, seeds, bar, keep_traces=False)) for o in others]
    with interrupt.deferred("writing chapter3"):
        doc = write_outputs(out, ex, nf, noisy, s, time.perf_counter() - t0, compared)
    rows = []
    for name, blk in ((ex.name, doc), *((o.name, doc["comparison"][o.name]) for o, _, _ in compared)):
        for cond, block in (("noise-free", blk["noise_free"]), ("noisy", blk["noisy"]["aggregate"])):
            for k in FITS:
                v = block["fits"][k] if cond == "noise-free" else block[k]
                rows.append({"case": f"{name}/{cond}/{k}", "feasible": True,
                             "weighted_error": v.get("weighted_error")})
    return rows


def _mask_text(ex: ExperimentDesign) -> list[str]:
    """Per line, the inputs ``T_m`` keeps (1-based)."""
    return ["+".join(str(j + 1) for j in np.flatnonzero(e)) for e in ex.excited]


def definitions(ex: ExperimentDesign) -> dict[str, Any]:
    """The settings of the reproduction, for the JSON."""
    if ex.name == "zippered":
        signal = ("standard zippered multisine (crident.signals.layouts.zippered, m = 2, ns = 10, hf = 0): input 1 "
                  "on the odd harmonics 1..19, input 2 on the even harmonics 2..20, unit cosine amplitudes, "
                  "Schroeder phases, each input scaled to unit rms")
        experiment = ("one record of three periods from rest, the first discarded (skip_cycles = 1); the two kept "
                      "cycles are the dataset; the ETFE defines each element on its input's lines only, and those "
                      "columns are the mask T_m (3.21)-(3.22) of every fit")
    else:
        signal = ("DEPARTURE from the thesis: a flat multisine s on harmonics 1..20 on both inputs, unit cosine "
                  "amplitudes, Schroeder phases, unit rms; record A u = [s, s], record B u = [s, -s] (2x2 Hadamard "
                  "across the two records)")
        experiment = ("each record two periods from rest, the first discarded (skip_cycles = 1); the two kept "
                      "cycles (one per direction) are the dataset; every element is defined on every line, so T_m "
                      "keeps every column (it never acts)")
    return {"plant": "shell_ch3_modified (3.81)", "T": T, "Ns": ex.Ns, "ns": ex.ns,
            "design": ex.name, "departure": ex.departure,
            "guideline": {"tau_L": TAU_L, "tau_H": TAU_H, "alpha": ALPHA, "beta": BETA, "m": M_INPUTS,
                          "band_rad_per_min": list(ex.w_band)},
            "harmonics": ex.harmonics.tolist(), "frequencies_rad_per_min": (2 * np.pi * ex.harmonics /
                                                                            (ex.Ns * T)).tolist(),
            "mask": _mask_text(ex),
            "signal": signal, "experiment": experiment,
            "sigma_d2": SIGMA_D2, "noise_seeds": "record k of seed s: 2 s + k",
            "orders": dict(zip(("a", "b", "d"), ORDERS, strict=True)),
            "mpc": {"PH": PH, "MH": MH, "Ywt": list(YWT), "Uwt": {k: list(v) for k, v in UWT.items()},
                    "constrained": False},
            "setpoint_step": list(R0),
            "weight_spectrum": "r - d = e_k / (1 - z^-1), a unit step of each setpoint k (V = I / (1 - z^-1)), d = 0",
            "weight_per_line": "sigma_max(Wy S~) sigma_max(C S~ V): the induced norm of E -> Wy S~ E C S~ V (3.53), "
                               f"on the loop of each fit's model; at DC its limit, read at w_1 / {DC_FACTOR:g}",
            "track_samples": TRACK_SAMPLES, "track_minutes": TRACK_SAMPLES * T, "step_samples": STEP_SAMPLES,
            "track_long_samples": TRACK_LONG,
            "offset": "|mean(r - y)| over the last 10 % of the samples / |r|", "offset_tolerance": OFFSET_TOL,
            "low_lines": "first quarter of the lines", "high_lines": "last quarter of the lines",
            "weighted_error": "sqrt(sum_l ||Wy S~ (P - P~) C S~ V||_F^2), each model with its own loop",
            "spectral_radius": "rho((P - P~) C S~) per line (3.54)",
            "noisy_claims": "judged per seed (SEED_TESTS); a claim holds when it holds in more than half of the seeds"}


def true_loop_weight(indices: np.ndarray, Ns: int, uwt: tuple[float, float]) -> dict[str, Any]:
    """The weight of :func:`weight_norms` on the loop of the TRUE plant (3.81) and the MPC designed on it: per line
    and at DC (a reference: the fits' weights are those of their own models)."""
    from crident.systems import loop_sensitivity

    P = named.shell_ch3_modified()
    ctrl = mpc_for(P, uwt).as_linear_controller()

    def at(idx: np.ndarray, n: int) -> np.ndarray:
        _, Ky = ctrl.loop_responses(idx, n, T)
        # the sampled response at the bins' frequencies (LinearPlant.line_response tabulates all n bins)
        S = loop_sensitivity(P.sampled_frequency_response(2 * np.pi * idx / (n * T), T), Ky)
        return weight_norms(np.diag(YWT)[None] @ S, Ky @ S @ step_spectra(idx, n))

    return {"per_line": at(np.asarray(indices), Ns).tolist(), "dc": float(at(np.array([1]), Ns * DC_FACTOR)[0])}


def design_block(ex: ExperimentDesign, nf: dict[str, Any], noisy: list[dict[str, Any]]) -> dict[str, Any]:
    """One design's results for the JSON: definitions, the noise-free run, the seeds, the claims."""
    agg = aggregate(noisy)
    return {"definitions": definitions(ex), "design": ex.name, "departure": ex.departure,
            "noise_free": _strip(nf), "noisy": {"per_seed": [_strip(r) for r in noisy], "aggregate": agg},
            "claims": claims(nf, agg, noisy, ex.departure)}


def finding(blk: dict[str, Any]) -> dict[str, Any]:
    """The gain and low-frequency numbers of one design (the departure's finding, and the thesis design's)."""
    nf, agg = blk["noise_free"]["fits"], blk["noisy"]["aggregate"]
    n = len(blk["noisy"]["per_seed"])

    def g(f: dict[str, Any], key: str) -> float | None:
        return f.get(key) if f.get("ok") else None

    return {"design": blk["design"], "departure": blk["departure"], "seeds": n, "pairs": agg["pairs"],
            "noise_free_gain_error": {k: g(nf[k], "gain_relative_error") for k in FITS},
            "noise_free_low_error": {k: g(nf[k], "output_error_relative_low") for k in FITS},
            "noisy_median_gain_error": {k: agg[k]["gain_relative_error"]["median"] for k in FITS},
            "weighted_lower_gain_error_seeds": agg["weighted_lower_gain_relative_error_count"],
            "weighted_lower_low_error_seeds": agg["weighted_lower_output_error_relative_low_count"],
            "noise_free_gain": {k: (nf[k].get("gain") if nf[k].get("ok") else None) for k in FITS}}


def write_outputs(out: Path, ex: ExperimentDesign, nf: dict[str, Any], noisy: list[dict[str, Any]], s: Settings,
                  seconds: float, compared: list[tuple[ExperimentDesign, dict[str, Any], list[dict[str, Any]]]]
                  | None = None) -> dict[str, Any]:
    """The figures, ``chapter3.json`` and ``chapter3.md``; returns the JSON document."""
    blk = design_block(ex, nf, noisy)
    figures = plot_all(out, ex, nf, noisy)
    others = {o.name: design_block(o, onf, onoisy) for o, onf, onoisy in (compared or [])}
    doc = {**blk, "quick": s.reduced, "seeds": [r["seed"] for r in noisy], "fit_method": FIT_METHOD,
           "true_loop_weight": {c: true_loop_weight(ex.harmonics, ex.Ns, UWT[c]) for c in CONDITIONS},
           "findings": [finding(blk), *(finding(b) for b in others.values())],
           "comparison": others, "notes": list(s.notes), "seconds": seconds,
           "figures": [str(p.relative_to(out)) for p in figures]}
    write_json(out / "chapter3.json", doc)
    atomic_write_text(out / "chapter3.md", report_markdown(doc))
    return doc


VERDICT = {True: "holds", False: "does not hold", None: "not judged"}


def _claims_table(cl: list[dict[str, Any]]) -> str:
    return markdown_table(["id", "section", "claim", "test", "measured", "seeds", "verdict"],
                          [[c["id"], c["section"], c["claim"], c["test"], c["measured"],
                            "-" if c["seeds"] is None else f"{c['holds_in']} of {c['seeds']}", VERDICT[c["holds"]]]
                           for c in cl])


def _finding_text(f: dict[str, Any]) -> str:
    nfg, low, med = f["noise_free_gain_error"], f["noise_free_low_error"], f["noisy_median_gain_error"]
    label = "full-column departure" if f["departure"] else "thesis' zippered design"
    return (f"{label}: noise-free gain error unweighted {_fmt(nfg['unweighted'])}, weighted {_fmt(nfg['weighted'])} "
            f"(low-line relative error {_fmt(low['unweighted'])} -> {_fmt(low['weighted'])}); noisy: the weighted "
            f"gain error is below the unweighted one's in {f['weighted_lower_gain_error_seeds']} of {f['seeds']} "
            f"seeds (median {_fmt(med['unweighted'])} -> {_fmt(med['weighted'])}), the low-line error in "
            f"{f['weighted_lower_low_error_seeds']} of {f['seeds']}")


def report_markdown(doc: dict[str, Any]) -> str:
    """Each claim beside the number that tests it (with the seed counts), the failures, the weight per line, the
    other design's finding, then the main numbers."""
    d = doc["definitions"]
    nf = doc["noise_free"]["fits"]
    agg = doc["noisy"]["aggregate"]
    n = len(doc["seeds"])
    title = "thesis design (zippered)" if not doc["departure"] else "DEPARTURE: full-column design"
    lines = [
        f"# Chapter 3, Section 7: control-relevant MFD fits of the modified Shell fractionator (3.81), {title}", "",
        f"T = {d['T']:g} min, Ns = {d['Ns']}, harmonics 1..{len(d['harmonics'])}: {d['signal']}; {d['experiment']}. "
        f"Noisy: sigma_d^2 = {d['sigma_d2']:g} on the disturbance channel over {n} seeds"
        f"{' (quick mode)' if doc['quick'] else ''}. Order [na nb nd] = [1 1 1]; MPC PH {PH}, MH {MH}, Ywt "
        f"{list(YWT)}, Uwt {list(UWT['noise-free'])} noise-free and {list(UWT['noisy'])} noisy; tracking test: "
        f"setpoint step r = {list(R0)}; weight spectrum {d['weight_spectrum']}; tracking on the true plant over "
        f"{TRACK_SAMPLES} samples.", "",
        f"Fits: `{doc['fit_method']}`, unweighted (W2 = I, W1 = I) and weighted (the MPC redesigned on every "
        "iterate). " + ("The mask T_m (3.21)-(3.22) per line (the input whose column is fitted): "
                        + ", ".join(f"{h}: u{m}" for h, m in zip(d["harmonics"], d["mask"], strict=True)) + "."
                        if not doc["departure"] else "T_m keeps every column on every line (it never acts)."), "",
        f"Noisy claims are judged per seed: each states in how many of the {n} seeds it holds, and it holds when it "
        "holds in more than half of them.", "",
    ]
    lines += ["## Claims", "", _claims_table(doc["claims"]), ""]
    failed = [c for c in doc["claims"] if c["holds"] is False]
    if failed:
        lines += ["## Claims that do not hold", "",
                  *[f"- **{c['id']}** ({c['reading']}): {c['evidence']}" for c in failed], ""]
    lines += _weight_section(doc)
    if doc["comparison"]:
        lines += ["## The other design", ""]
        for f in doc["findings"]:
            lines.append(f"- {_finding_text(f)}.")
        lines.append("")
        for name, blk in doc["comparison"].items():
            held = [c["id"] for c in blk["claims"] if c["holds"]]
            lost = [c["id"] for c in blk["claims"] if c["holds"] is False]
            label = "a departure from the thesis' experiment" if blk["departure"] else "the thesis' design"
            lines += [f"On the {name} design ({label}; {blk['definitions']['signal']}) the claims that hold are "
                      f"{', '.join(held) or 'none'}; that do not: {', '.join(lost) or 'none'}.", ""]
            if blk["departure"]:
                f = next(x for x in doc["findings"] if x["design"] == name)
                g = f["noise_free_gain_error"]
                if g["weighted"] is not None and g["unweighted"] is not None:
                    drift = ("drive the weighted fit to a larger" if g["weighted"] > g["unweighted"]
                             else "give the weighted fit a smaller")
                    lines += [f"Finding: on the full-column design the model-dependent weights {drift} "
                              f"gain error than the unweighted fit's ({_fmt(g['weighted'])} against "
                              f"{_fmt(g['unweighted'])} noise-free; weighted gain "
                              f"{[[_fmt(x) for x in r] for r in f['noise_free_gain']['weighted']]}, unweighted "
                              f"{[[_fmt(x) for x in r] for r in f['noise_free_gain']['unweighted']]}, true "
                              f"{[[_fmt(x) for x in r] for r in named.shell_ch3_modified().gain().tolist()]}); "
                              f"the weighted gain error is lower in {f['weighted_lower_gain_error_seeds']} of "
                              f"{f['seeds']} noisy seeds.", ""]
            lines += [_claims_table(blk["claims"]), ""]
    header = ["condition", "fit", "rel. output error", "low", "high", "weighted error", "gain error", "rho max",
              "rho low max", "offset y1", "offset y2", "IAE y1", "IAE y2", "offset-free"]
    body = []
    for k in FITS:
        v = nf[k]
        if v.get("ok"):
            body.append(["noise-free", k, v["output_error_relative"], v["output_error_relative_low"],
                         v["output_error_relative_high"], v["weighted_error"], v["gain_relative_error"],
                         v["spectral_radius_max"], v["spectral_radius_low_max"], v["offset"][0], v["offset"][1],
                         v["iae"][0], v["iae"][1], v["offset_free"]])
    for k in FITS:
        a = agg[k]
        if a["n_ok"]:
            body.append([f"noisy (median of {a['n_ok']})", k, a["output_error_relative"]["median"],
                         a["output_error_relative_low"]["median"], a["output_error_relative_high"]["median"],
                         a["weighted_error"]["median"], a["gain_relative_error"]["median"],
                         a["spectral_radius_max"]["median"], a["spectral_radius_low_max"]["median"],
                         a["offset"][0]["median"], a["offset"][1]["median"], a["iae"][0]["median"],
                         a["iae"][1]["median"], a["offset_free_fraction"]])
    lines += ["## Numbers", "", markdown_table(header, body), "",
              f"The weighted fit's steady-state gain error is below the unweighted one's in "
              f"{agg['weighted_lower_gain_relative_error_count']} of {n} noisy seeds (both fits in {agg['pairs']}); "
              f"its low-line output error in {agg['weighted_lower_output_error_relative_low_count']} of {n}.", "",
              f"ETFE relative error against the true plant (on the defined elements): noise-free "
              f"{doc['noise_free']['etfe_relative_error']:.3g}, noisy median "
              f"{_fmt(agg['etfe_relative_error']['median'])}.",
              "", "Figures: " + ", ".join(f"`{f}`" for f in doc["figures"]), "",
              f"Compute time (experiments, fits, evaluation of every design; without the figures) "
              f"{doc['seconds']:.1f} s.", ""]
    if doc["notes"]:
        lines += ["Notes:", "", *[f"- {x}" for x in doc["notes"]], ""]
    return "\n".join(lines)


def _weight_section(doc: dict[str, Any]) -> list[str]:
    """The weight per line (noise-free fits, the noisy medians, the true plant's loop) and at DC."""
    d, nf, agg = doc["definitions"], doc["noise_free"]["fits"], doc["noisy"]["aggregate"]
    ok = [k for k in FITS if nf[k].get("ok")]
    if not ok:
        return []
    tl = doc["true_loop_weight"]
    header = ["harmonic", "w (rad/min)", "T_m: input", *[f"noise-free {k}" for k in ok],
              *[f"noisy {k} (median)" for k in FITS if "weight_per_line" in agg[k]], "true plant's loop (noise-free)"]
    body = [["DC (limit)", 0.0, "-", *[nf[k]["weight_dc"]["weight"] for k in ok],
             *[agg[k]["weight_dc"]["median"] for k in FITS if "weight_per_line" in agg[k]], tl["noise-free"]["dc"]]]
    for i, h in enumerate(d["harmonics"]):
        body.append([h, d["frequencies_rad_per_min"][i], d["mask"][i], *[nf[k]["weight_per_line"][i] for k in ok],
                     *[agg[k]["weight_per_line"]["median"][i] for k in FITS if "weight_per_line" in agg[k]],
                     tl["noise-free"]["per_line"][i]])
    W = nf[ok[-1]]
    dc = W["weight_dc"]
    top = W["weight_per_line"][-1]
    return ["## The control-relevant weight per line", "",
            f"{d['weight_per_line']}. The weight is largest at DC, not vanishing there: on the {ok[-1]} model's "
            f"loop (noise-free) the pre-weight sigma(Wy S~) is {_fmt(dc['pre'])} at w = {dc['w_rad_per_min']:.3g} "
            f"rad/min (the MPC integrates, so S~ -> 0), but the post-weight sigma(C S~ V) is {_fmt(dc['post'])} "
            f"(V = I / (1 - z^-1) grows as S~ falls), and their product is {_fmt(dc['weight'])} at DC "
            f"({_fmt(dc['weight_coarse'])} ten times closer to w_1), against {_fmt(W['weight_per_line'][0])} on "
            f"harmonic 1 and {_fmt(top)} on harmonic {d['harmonics'][-1]}. On the true plant's loop it is "
            f"{_fmt(tl['noise-free']['dc'])} at DC (noise-free tuning) and {_fmt(tl['noisy']['dc'])} (noisy tuning). "
            "So the weighting emphasises the low frequencies and the gain; it does not de-emphasise DC.", "",
            markdown_table(header, body), ""]


# ---------------------------------------------------------------------------------------------- figures
STYLE = {"unweighted": {"ls": "--", "color": "tab:red"}, "weighted": {"ls": "-.", "color": "tab:blue"}}


def plot_all(out: Path, ex: ExperimentDesign, nf: dict[str, Any], noisy: list[dict[str, Any]]) -> list[Path]:
    """Figures 46-54 (noise-free 47-50, noisy 51-54 from the first seed; Figure 53 overlays up to 20 seeds)."""
    d = out / "chapter3"
    plot_experiment(d / "fig46.png", ex, nf, noisy[0] if noisy else None)
    paths = [d / "fig46.png"]
    for run, nums, title in ((nf, (47, 48, 49, 50), "noise-free"),
                             (noisy[0] if noisy else None, (51, 52, 53, 54), "noisy, sigma_d^2 = 2")):
        if run is None:
            continue
        many = noisy[:20] if run is not nf else [nf]
        names = [d / f"fig{n}.png" for n in nums]
        plot_fit(names[0], ex, run, f"Figure {nums[0]}: MFD fits [1 1 1], {title}")
        plot_steps(names[1], run, f"Figure {nums[1]}: open-loop unit steps, {title}")
        plot_tracking(names[2], many, f"Figure {nums[2]}: MPC tracking of r = {list(R0)} on the true plant, {title}")
        plot_weights(names[3], ex, run, f"Figure {nums[3]}: singular values and spectral radius, {title}")
        paths += names
    return paths


def _title(fig: Any, own: bool, ax: Any, title: str) -> None:
    """A figure's title: the suptitle of its own figure; with a caller's axes, ``ax``'s title (when given)."""
    if own:
        fig.suptitle(title, fontsize=9)
    elif ax is not None:
        ax.set_title(title, fontsize=9)


def plot_experiment(path: Path | None, ex: ExperimentDesign, nf: dict[str, Any], noisy: dict[str, Any] | None, *,
                    axes: Any = None) -> Any:
    """Figure 46: the kept cycles of the records in sequence (inputs, noise-free and noisy outputs), and the line
    amplitudes of each input (the zippered spectrum of Figure 13 on the thesis' design).

    Parameters
    ----------
    path : Path or None
    ex : ExperimentDesign
    nf, noisy : dict
        The noise-free run and a noisy one (or ``None``), with their ``_traces``.
    axes : sequence of matplotlib Axes, length 5, optional
        Draw into these (u1, u2, y1, y2, the line amplitudes): no figure is created and no file
        written.  Default a new figure, written to ``path`` when given (PNG, 90 dpi; ``path`` must be ``None``
        with ``axes``).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    fig, grid, own = panels("axes", axes, 5, 1, figsize=(10, 10), path=path, what="u1, u2, y1, y2, amplitudes")
    axes = grid[:, 0]
    Ns = ex.Ns
    u = np.vstack([x[Ns:] for x in nf["_traces"]["u"]])
    y = np.vstack([x[Ns:] for x in nf["_traces"]["y"]])
    t = np.arange(u.shape[0]) * T
    yn = None if noisy is None else np.vstack([x[Ns:] for x in noisy["_traces"]["y"]])
    for i in range(2):
        axes[i].step(t, u[:, i], where="post", lw=0.8)
        axes[i].set_ylabel(f"u{i + 1}")
        if yn is not None:
            axes[2 + i].plot(t, yn[:, i], color="0.6", lw=0.6, label=f"noisy (seed {noisy['seed']})")
        axes[2 + i].plot(t, y[:, i], color="k", lw=0.9, label="noise-free")
        axes[2 + i].set_ylabel(f"y{i + 1}")
        axes[2 + i].legend(fontsize=7, loc="upper right")
    for ax in axes[:4]:
        for c in range(1, u.shape[0] // Ns):
            ax.axvline(c * Ns * T, color="0.5", ls=":", lw=0.8)
    axes[3].set_xlabel("time (min): " + ("the two kept cycles" if not ex.departure
                                         else "cycle A [s, s] | cycle B [s, -s]"))
    Uk = np.abs(np.fft.rfft(ex.patterns[0], axis=0)) * 2 / Ns
    k = np.arange(1, ex.harmonics.max() + 4)
    for i, mk in ((0, "o"), (1, "s")):
        on = k[Uk[k, i] > 1e-9 * Uk.max()]
        axes[4].stem(on + (0.15 if i else -0.15), Uk[on, i], linefmt=f"C{i}-", markerfmt=f"C{i}{mk}", basefmt=" ",
                     label=f"u{i + 1}")
    axes[4].set_xlim(0, k[-1])
    axes[4].set_xlabel("harmonic i (w = 2 pi i / (Ns T))")
    axes[4].set_ylabel("cosine amplitude")
    axes[4].legend(fontsize=7)
    kind = "zippered orthogonal multisines" if not ex.departure else "full-column multisines (departure)"
    _title(fig, own, axes[0], f"Figure 46: open-loop experiment with {kind}, shell (3.81)")
    return finish(fig, own, path, dpi=90)


def plot_fit(path: Path | None, ex: ExperimentDesign, run: dict[str, Any], title: str, *, axes: Any = None) -> Any:
    """Figures 47/51: magnitude and phase per element: true plant, ETFE points, both fits.

    Parameters
    ----------
    path : Path or None
    ex : ExperimentDesign
    run : dict
        A run with its ``_traces`` and ``fits``.
    title : str
    axes : sequence of matplotlib Axes, length 8, optional
        Draw into these (4 x 2: magnitude then phase of g1j, then of g2j): no figure is created and no file
        written.  Default a new figure, written to ``path`` when given (PNG, 90 dpi; ``path`` must be ``None``
        with ``axes``).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    F = run["_traces"]["F"]
    w = F.frequencies
    wf = np.linspace(w[0], w[-1], 200)
    Pf = named.shell_ch3_modified().sampled_frequency_response(wf, T)
    fig, axes, own = panels("axes", axes, 4, 2, figsize=(10, 10), path=path, sharex=True,
                            what="magnitude then phase of g1j, then of g2j")
    for i in range(2):
        for j in range(2):
            am, ap = axes[2 * i, j], axes[2 * i + 1, j]
            am.loglog(wf, np.abs(Pf[:, i, j]), "k-", lw=1, label="true (3.81)")
            ap.semilogx(wf, np.unwrap(np.angle(Pf[:, i, j])), "k-", lw=1)
            on = np.isfinite(F.response[:, i, j])  # zippered: the element is defined on its input's lines only
            am.loglog(w[on], np.abs(F.response[on, i, j]), "kx", ms=4, label="ETFE")
            ap.semilogx(w[on], np.unwrap(np.angle(F.response[on, i, j])), "kx", ms=4)
            for k in FITS:
                fit = run["fits"][k]
                if not fit.get("ok"):
                    continue
                Gm = fit["_traces"]["Pm"] if "_traces" in fit else None
                if Gm is None:
                    continue
                am.loglog(w, np.abs(Gm[:, i, j]), label=k, **STYLE[k])
                ap.semilogx(w, np.unwrap(np.angle(Gm[:, i, j])), **STYLE[k])
            am.set_title(f"g{i + 1}{j + 1}", fontsize=9)
            am.set_ylabel("|g|")
            ap.set_ylabel("phase (rad)")
            if i == 0 and j == 0:
                am.legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("w (rad/min)")
    from matplotlib.ticker import NullFormatter

    for ax in np.ravel(axes):  # minor tick labels of a short log axis overlap
        ax.xaxis.set_minor_formatter(NullFormatter())
    _title(fig, own, None, title)
    return finish(fig, own, path, dpi=90)


def plot_steps(path: Path | None, run: dict[str, Any], title: str, *, axes: Any = None) -> Any:
    """Figures 48/52: open-loop unit steps of each input, plant and models.

    Parameters
    ----------
    path : Path or None
    run : dict
        A run with its ``fits``.
    title : str
    axes : sequence of matplotlib Axes, length 4, optional
        Draw into these (y_i after a step of u_j at [i, j]): no figure is created and no file
        written.  Default a new figure, written to ``path`` when given (PNG, 90 dpi; ``path`` must be ``None``
        with ``axes``).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    t = np.arange(STEP_SAMPLES) * T
    tru = true_steps()
    fig, axes, own = panels("axes", axes, 2, 2, figsize=(10, 6), path=path, sharex=True,
                            what="y_i after a step of u_j at [i, j]")
    for j in range(2):
        for i in range(2):
            ax = axes[i, j]
            ax.plot(t, tru[j][:, i], "k-", lw=1, label="plant (3.81)")
            for k in FITS:
                fit = run["fits"][k]
                if fit.get("ok") and "_traces" in fit:
                    ax.plot(t, fit["_traces"]["step"][j][:, i], label=k, **STYLE[k])
            ax.set_title(f"y{i + 1} after a unit step of u{j + 1}", fontsize=9)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (min)")
    _title(fig, own, None, title)
    return finish(fig, own, path, dpi=90)


def plot_tracking(path: Path | None, runs: list[dict[str, Any]], title: str, *, axes: Any = None) -> Any:
    """Figures 49/53: y1, y2 and u1, u2 of the MPC on each model applied to the true plant.

    Parameters
    ----------
    path : Path or None
    runs : list of dict
        The runs (the first bold).
    title : str
    axes : sequence of matplotlib Axes, length 4, optional
        Draw into these (y1, y2, u1, u2): no figure is created and no file
        written.  Default a new figure, written to ``path`` when given (PNG, 90 dpi; ``path`` must be ``None``
        with ``axes``).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    t = np.arange(TRACK_SAMPLES) * T
    fig, grid, own = panels("axes", axes, 4, 1, figsize=(9, 9), path=path, sharex=True, what="y1, y2, u1, u2")
    axes = grid[:, 0]
    for n, run in enumerate(runs):
        for k in FITS:
            fit = run["fits"][k]
            if not (fit.get("ok") and "_traces" in fit):
                continue
            res = fit["_traces"]["track"]
            if not res.stable:
                continue
            kw = dict(STYLE[k], lw=1.2 if n == 0 else 0.4, alpha=1.0 if n == 0 else 0.4,
                      label=k if n == 0 else None)
            for i in range(2):
                axes[i].plot(t, res.y[:, i], **kw)
                axes[2 + i].plot(t, res.u[:, i], **kw)
    for i in range(2):
        axes[i].axhline(R0[i], color="0.5", ls=":", lw=0.8)
        axes[i].set_ylabel(f"y{i + 1}")
        axes[2 + i].set_ylabel(f"u{i + 1}")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time (min)")
    _title(fig, own, axes[0], title + (f" ({len(runs)} seeds)" if len(runs) > 1 else ""))
    return finish(fig, own, path, dpi=90)


def plot_weights(path: Path | None, ex: ExperimentDesign, run: dict[str, Any], title: str, *,
                 axes: Any = None) -> Any:
    """Figures 50/54: (a) singular values of the weights (top) and of the model errors (bottom), (b) the spectral
    radius per line.

    Parameters
    ----------
    path : Path or None
    ex : ExperimentDesign
    run : dict
        A run with its ``fits``.
    title : str
    axes : sequence of matplotlib Axes, length 3, optional
        Draw into these (weights, model errors, spectral radius): no figure is created and no file
        written.  Default a new figure, written to ``path`` when given (PNG, 90 dpi; ``path`` must be ``None``
        with ``axes``).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    w = 2 * np.pi * ex.harmonics / (ex.Ns * T)
    fig, grid, own = panels("axes", axes, 3, 1, figsize=(8, 10), path=path, sharex=True,
                            what="weights, model errors, spectral radius")
    axes = grid[:, 0]
    for k in FITS:
        fit = run["fits"][k]
        if not fit.get("ok"):
            continue
        st = STYLE[k]
        pre = np.asarray(fit["sv_pre"])
        axes[0].loglog(w, pre[:, 0], label=f"{k}: sigma(Wy S~) max", **st)
        axes[0].loglog(w, pre[:, 1], color=st["color"], ls=":", label=f"{k}: sigma(Wy S~) min")
        post = np.asarray(fit["sv_post"])
        axes[0].loglog(w, post[:, 0], color=st["color"], ls="-", lw=0.8, label=f"{k}: sigma(C S~ V) max")
        axes[0].loglog(w, post[:, 1], color=st["color"], ls="-", lw=0.4, label=f"{k}: sigma(C S~ V) min")
        sv = np.asarray(fit["sv_error"])
        axes[1].loglog(w, sv[:, 0], label=f"{k}: sigma max(P - P~)", **st)
        axes[1].loglog(w, sv[:, 1], color=st["color"], ls=":", label=f"{k}: sigma min(P - P~)")
        axes[2].semilogx(w, fit["spectral_radius"], marker="o", ms=3, label=k, **st)
    axes[2].axhline(1.0, color="k", lw=0.8)
    axes[0].set_ylabel("weights (a, top)")
    axes[1].set_ylabel("model error (a, bottom)")
    axes[2].set_ylabel("rho(E C S~) (b)")
    axes[2].set_xlabel("w (rad/min)")
    for ax in axes:
        ax.legend(fontsize=6)
    _title(fig, own, axes[0], title)
    return finish(fig, own, path, dpi=90)
