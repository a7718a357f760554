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
* **Signal** (Figure 46, "orthogonal multisines", hf = 0): one flat multisine ``s`` on the harmonics 1..20
  (:func:`crident.signals.flat`, unit cosine amplitudes, Schroeder phases), scaled to unit rms (the thesis
  gives no amplitude).  Both inputs carry the same lines with the 2x2 Hadamard pattern across two cycles:
  cycle A is ``u = [s, s]``, cycle B is ``u = [s, -s]``, so every line carries two independent directions
  and the ETFE resolves all four elements on every line (:func:`crident.frequency.etfe`).
* **Experiment / transient**: each pattern is its own record of two periods from rest, the first period
  discarded (``skip_cycles=1``) -- a leading transient cycle; the dataset used is the two kept cycles, one per
  direction ("the dataset of 2 cycles").  A contiguous A-B record would not do: the switch from A to B leaves
  a transient in the B cycle.  After one period (1400 min, 23 slowest time constants past the 60 min
  delay) the transient is below 1e-9 of the response.
* **Noise**: ``sigma_d^2 = 2.0`` on the disturbance input (:meth:`LinearPlant.simulate_with_disturbance`),
  white Gaussian per sample; noise seed ``s`` draws the disturbance of record A with seed ``2 s`` and of
  record B with seed ``2 s + 1``.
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
  ``weighted_error`` = ``sqrt(sum_l ||Wy S~ (P - P~) C S~ V||_F^2)`` ((3.53), each model with its own loop);
  ``spectral_radius`` = ``rho((P - P~) C S~)`` per line ((3.54), ``P~^-1 H~ = C S~``); singular values of the
  pre-weight ``Wy S~``, of the post-weight ``C S~ V`` and of the error ``P - P~``; the steady-state gain error
  ``||G(1) - G~(1)||_2 / ||G(1)||_2``; open-loop unit steps of each input over 150 samples (600 min); MPC
  tracking of ``R0`` on the TRUE plant (3.81) over :data:`TRACK_SAMPLES` samples
  (:func:`crident.control.simulate_loop`): offset = ``|mean(r - y)|`` over the last 10 % of the samples (a
  fraction of the unit step), IAE = ``sum |r - y| T`` (min), overshoot (% of the step).
* **Low / high frequencies**: the first and the last quarter of the lines (harmonics 1-5 and 16-20,
  0.0022-0.0113 and 0.036-0.045 rad/min).

Outputs: ``chapter3.json`` (definitions, the noise-free run, the noisy runs per seed and aggregated
mean/median/min/max, the claims with their numbers and verdicts), ``chapter3.md`` (each claim of Sections
7.2.1-7.2.2 beside the number that tests it) and ``chapter3/fig46.png`` .. ``chapter3/fig54.png``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import interrupt
from crident.errors import InputError, SolveFailed, require_int
from crident.io import write_json
from crident.plants import named
from crident.reproduce.common import _plt, _save, atomic_write_text, format_cell, markdown_table, progress_bar
from crident.signals import flat, synthesize, zippered_design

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
"""Row ``k``: the signs of the two inputs in record ``k`` (cycle A, cycle B)."""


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
    notes : list of str
        Notes carried into the summary.
    """

    seeds: int = 20
    seed: int = 0
    reduced: bool = False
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
    Ns : int
        Period (samples).
    ns : int
        Lines per channel of the zippered design (the band's size).
    harmonics : ndarray of int, shape (m ns,)
        The excited harmonics, the same on both inputs.
    s : ndarray, shape (Ns,)
        One period of the multisine (unit rms).
    patterns : ndarray, shape (2, Ns, 2)
        One period of the input of record A (``[s, s]``) and of record B (``[s, -s]``).
    w_band : tuple of float
        The band (2.7), rad/min.
    """

    Ns: int
    ns: int
    harmonics: np.ndarray
    s: np.ndarray
    patterns: np.ndarray
    w_band: tuple[float, float]


def experiment_design() -> ExperimentDesign:
    """The band from the guideline code, the lines and the orthogonal multisine pair (module notes)."""
    d = zippered_design(TAU_L, TAU_H, ALPHA, BETA, M_INPUTS, T=T)
    if (d.Ns, d.ns) != (NS_THESIS, NS_LINES_THESIS):  # the thesis' design; a change of the guideline code shows
        raise InputError(f"the guideline gives Ns = {d.Ns}, ns = {d.ns}; the thesis has Ns = {NS_THESIS}, "
                         f"ns = {NS_LINES_THESIS}")
    n_lines = M_INPUTS * d.ns
    layout = flat(d.Ns, T, n_lines)
    s = synthesize(layout, "schroeder")[:, 0]
    s = s / np.sqrt(np.mean(s ** 2))
    patterns = np.stack([np.column_stack([h[0] * s, h[1] * s]) for h in HADAMARD])
    return ExperimentDesign(int(d.Ns), int(d.ns), np.arange(1, n_lines + 1), s, patterns, (d.w_low, d.w_high))


def run_experiment(ex: ExperimentDesign, sigma_d2: float, seed: int | None
                   ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Records A and B, each two periods from rest: inputs ``(2 Ns, 2)`` and outputs ``(2 Ns, 2)`` (the first
    period is the transient the ETFE skips)."""
    P = named.shell_ch3_modified()
    us, ys = [], []
    for k in range(2):
        u = np.tile(ex.patterns[k], (2, 1))
        sd = None if seed is None else 2 * int(seed) + k
        res = P.simulate_with_disturbance(u, T, sigma_d2, sd)
        us.append(u)
        ys.append(res.y)
    return us, ys


def estimate_frf(ex: ExperimentDesign, us: list[np.ndarray], ys: list[np.ndarray]) -> Any:
    """The ETFE of the two records (one transient period skipped in each)."""
    from crident.frequency import etfe

    return etfe(us, ys, ex.Ns, T, skip=1)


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


def evaluate_fit(fo: FitOutcome, uwt: tuple[float, float], indices: np.ndarray, Ns: int,
                 P_true: np.ndarray, keep_traces: bool) -> dict[str, Any]:
    """Every number of one fit (module notes); traces (``step``, ``track``) when ``keep_traces``."""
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
    row.update({
        "ok": True,
        "theta": np.asarray(model.theta).tolist(),
        "gain": G_mod.tolist(), "gain_relative_error": rel_gain,
        "output_error": float(np.sqrt(absE2.sum())),
        "output_error_relative": float(np.sqrt(absE2.sum() / (np.abs(P_true) ** 2).sum())),
        "output_error_relative_low": float(np.sqrt(absE2[lo].sum() / (np.abs(P_true[lo]) ** 2).sum())),
        "output_error_relative_high": float(np.sqrt(absE2[hi].sum() / (np.abs(P_true[hi]) ** 2).sum())),
        "output_error_relative_per_line": line_rel.tolist(),
        "weighted_error": float(np.sqrt(np.sum(np.abs(q["ew"]) ** 2))),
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
        "fits": {k: evaluate_fit(fo, uwt, F.indices, ex.Ns, P_true, keep_traces) for k, fo in fits.items()},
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
           "weighted_error", "gain_relative_error", "spectral_radius_max", "spectral_radius_low_max",
           "spectral_radius_low_mean", "spectral_radius_high_max", "spectral_radius_high_mean",
           "sv_error_low_max", "sv_error_low_mean", "sv_error_high_max")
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
    if pairs:
        out["weighted_lower_weighted_error_fraction"] = sum(w["weighted_error"] < u["weighted_error"]
                                                            for u, w in pairs) / len(pairs)
        out["weighted_lower_iae_fraction"] = sum(sum(w["iae"]) < sum(u["iae"]) for u, w in pairs) / len(pairs)
    return out


def _strip(run: dict[str, Any]) -> dict[str, Any]:
    """A run without its traces (for the JSON)."""
    return {k: ({f: {kk: vv for kk, vv in v.items() if kk != "_traces"} for f, v in val.items()}
                if k == "fits" else val) for k, val in run.items() if k != "_traces"}


# ---------------------------------------------------------------------------------------------- claims
def _fmt(x: Any) -> str:
    return format_cell(x, digits=4, missing="n/a")


def claims(nf: dict[str, Any], agg: dict[str, Any]) -> list[dict[str, Any]]:
    """Each claim of Sections 7.2.1-7.2.2 (and the issue's acceptance on Shell) with the number that tests it and
    the verdict (``holds`` True/False, None when it cannot be judged)."""
    U, W = nf["fits"]["unweighted"], nf["fits"]["weighted"]
    nu, nw = agg["unweighted"], agg["weighted"]
    seeds = len(agg["seeds"])
    out: list[dict[str, Any]] = []

    def add(cid: str, section: str, text: str, test: str, measured: str, holds: bool | None) -> None:
        out.append({"id": cid, "section": section, "claim": text, "test": test, "measured": measured,
                    "holds": holds})

    def med(a: dict[str, Any], key: str, i: int | None = None) -> float | None:
        v = a[key] if i is None else a[key][i]
        return v["median"]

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
            f"unweighted {_fmt(U['gain_relative_error'])}, weighted {_fmt(W['gain_relative_error'])}",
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
        add("NF5", "7.2.1", "The spectral radius of the weighted model is lower than the unweighted in the low "
            "frequencies and similar in the high frequencies (Figure 50b).",
            "mean rho on the low lines: weighted < unweighted; on the high lines the ratio weighted/unweighted "
            "within [0.67, 1.5]",
            f"low: unweighted {_fmt(U['spectral_radius_low_mean'])}, weighted {_fmt(W['spectral_radius_low_mean'])}; "
            f"high ratio {_fmt(r_hi)}",
            bool(W["spectral_radius_low_mean"] < U["spectral_radius_low_mean"] and 2 / 3 <= r_hi <= 1.5))
        add("NF6", "issue 10 acceptance", "Noise-free: the weighted fit has the lower control-relevant weighted "
            "error.", "weighted_error (3.53): weighted < unweighted",
            f"unweighted {_fmt(U['weighted_error'])}, weighted {_fmt(W['weighted_error'])}",
            bool(W["weighted_error"] < U["weighted_error"]))
    else:
        out.append({"id": "NF", "section": "7.2.1", "claim": "noise-free claims", "test": "", "holds": None,
                    "measured": f"a noise-free fit failed: unweighted {U['status']}, weighted {W['status']}"})
    if nu["n_ok"] and nw["n_ok"]:
        tag = f" (median over {seeds} seeds)"
        wl, wh = med(nw, "output_error_relative_low"), med(nw, "output_error_relative_high")
        add("NY1", "7.2.2", "Noisy: the weighted curvefits still emphasise the low frequency dynamics, with the most "
            "mismatch in the high frequencies (Figure 51).",
            "weighted fit: relative output error on the high lines > on the low lines" + tag,
            f"weighted low {_fmt(wl)}, high {_fmt(wh)}", bool(wh > wl))
        gu, gw = med(nu, "gain_relative_error"), med(nw, "gain_relative_error")
        add("NY2", "7.2.2", "Noisy: no significant difference of the gains of the unweighted and weighted models; "
            "both have gain errors (Figure 52).",
            "median relative gain errors both > 0.05 and within 0.10 of each other" + tag,
            f"unweighted {_fmt(gu)}, weighted {_fmt(gw)}", bool(gu > 0.05 and gw > 0.05 and abs(gu - gw) <= 0.10))
        add("NY3", "7.2.2", "Noisy (Uwt=[24 48]): the MPC on the weighted model tracks without offset in y1 and y2 "
            "(Figure 53).", f"fraction of seeds with a stable true loop and offset <= {OFFSET_TOL:g} on both outputs "
            "> 0.5", f"weighted {_fmt(nw['offset_free_fraction'])}, unweighted {_fmt(nu['offset_free_fraction'])}; "
            f"median offsets weighted {[_fmt(med(nw, 'offset', i)) for i in range(2)]}, unweighted "
            f"{[_fmt(med(nu, 'offset', i)) for i in range(2)]} (after {TRACK_LONG} samples: weighted "
            f"{[_fmt(med(nw, 'offset_long', i)) for i in range(2)]}, unweighted "
            f"{[_fmt(med(nu, 'offset_long', i)) for i in range(2)]})",
            bool((nw["offset_free_fraction"] or 0) > 0.5))
        iu = [med(nu, "iae", i) for i in range(2)]
        iw = [med(nw, "iae", i) for i in range(2)]
        ou = [med(nu, "overshoot_pct", i) for i in range(2)]
        ow = [med(nw, "overshoot_pct", i) for i in range(2)]
        worse = all(v is not None for v in (*iu, *iw)) and sum(iu) > sum(iw)  # type: ignore[arg-type]
        add("NY4", "7.2.2", "Noisy: the unweighted model suffers oscillation and slow responses in y1 and y2 "
            "(does worse than the weighted) (Figure 53).",
            "median IAE summed over the outputs: unweighted > weighted; fraction of seeds where the weighted IAE is "
            "lower" + tag,
            f"IAE unweighted {[_fmt(x) for x in iu]}, weighted {[_fmt(x) for x in iw]}; overshoot % unweighted "
            f"{[_fmt(x) for x in ou]}, weighted {[_fmt(x) for x in ow]}; weighted lower in "
            f"{_fmt(agg.get('weighted_lower_iae_fraction'))} of the seeds", bool(worse))
        hu, hw = med(nu, "spectral_radius_high_mean"), med(nw, "spectral_radius_high_mean")
        add("NY5", "7.2.2", "Noisy: the spectral radius of the weighted model is much lower than the unweighted in "
            "the high frequencies (Figure 54b).", "median mean-rho on the high lines: weighted <= half of unweighted"
            + tag, f"unweighted {_fmt(hu)}, weighted {_fmt(hw)}", bool(hw <= 0.5 * hu))
        eu, ew = med(nu, "sv_error_low_mean"), med(nw, "sv_error_low_mean")
        xu, xw = med(nu, "sv_error_low_max"), med(nw, "sv_error_low_max")
        add("NY6", "7.2.2", "Noisy: the model error of the weighted model is lower in the low frequencies "
            "(Figure 54a, bottom).", "largest singular value of P - P~ averaged over the low lines: weighted < "
            "unweighted" + tag, f"unweighted {_fmt(eu)}, weighted {_fmt(ew)} (its maximum over the low lines: "
            f"unweighted {_fmt(xu)}, weighted {_fmt(xw)})", bool(ew < eu))
        wu, ww = med(nu, "weighted_error"), med(nw, "weighted_error")
        frac = agg.get("weighted_lower_weighted_error_fraction")
        add("NY7", "issue 10 acceptance", "Noisy: the weighted fit has the lower control-relevant weighted error.",
            "median weighted_error (3.53): weighted < unweighted; paired fraction of seeds" + tag,
            f"unweighted {_fmt(wu)}, weighted {_fmt(ww)}; weighted lower in {_fmt(frac)} of the seeds",
            bool(ww < wu))
        add("NY8", "issue 10 acceptance", "Noisy: the MPC on the weighted model tracks without offset while the "
            "unweighted one does worse.", "offset-free fraction weighted > 0.5 and (offset-free fraction unweighted "
            "< weighted or median IAE unweighted > weighted)" + tag,
            f"offset-free weighted {_fmt(nw['offset_free_fraction'])}, unweighted {_fmt(nu['offset_free_fraction'])}",
            bool((nw["offset_free_fraction"] or 0) > 0.5 and ((nu["offset_free_fraction"] or 0) <
                                                              (nw["offset_free_fraction"] or 0) or worse)))
    else:
        out.append({"id": "NY", "section": "7.2.2", "claim": "noisy claims", "test": "", "holds": None,
                    "measured": "no noisy seed gave both fits"})
    return out


CLAIM_IDS = ("NF1", "NF2", "NF3", "NF4", "NF5", "NF6", "NY1", "NY2", "NY3", "NY4", "NY5", "NY6", "NY7", "NY8")


# ---------------------------------------------------------------------------------------------- run
def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the noise-free case and the noisy seeds; write ``chapter3.json``, ``chapter3.md`` and the figures.

    Returns
    -------
    list of dict
        One row per condition and fit (the aggregated numbers).
    """
    s = settings or Settings()
    require_int("seeds", s.seeds, 1)
    out = Path(out_dir)
    t0 = time.perf_counter()
    ex = experiment_design()
    seeds = [s.seed + i for i in range(s.seeds)]
    with progress_bar(progress, 1 + len(seeds), "chapter3", unit="run") as bar, interrupt.activity("chapter3"):
        with interrupt.activity("chapter3 noise-free"):
            nf = run_condition(ex, "noise-free", None, keep_traces=True)
        if bar is not None:
            bar.update(1)
        noisy = []
        for i, sd in enumerate(seeds):
            with interrupt.activity(f"chapter3 noisy seed {sd}"):
                noisy.append(run_condition(ex, "noisy", sd, keep_traces=i < 20))
            if bar is not None:
                bar.update(1)
    with interrupt.deferred("writing chapter3"):
        doc = write_outputs(out, ex, nf, noisy, s, time.perf_counter() - t0)
    rows = []
    for cond, block in (("noise-free", doc["noise_free"]), ("noisy", doc["noisy"]["aggregate"])):
        for k in FITS:
            v = block["fits"][k] if cond == "noise-free" else block[k]
            rows.append({"case": f"{cond}/{k}", "feasible": True, "weighted_error": v.get("weighted_error")})
    return rows


def definitions(ex: ExperimentDesign) -> dict[str, Any]:
    """The settings of the reproduction, for the JSON."""
    return {"plant": "shell_ch3_modified (3.81)", "T": T, "Ns": ex.Ns, "ns": ex.ns,
            "guideline": {"tau_L": TAU_L, "tau_H": TAU_H, "alpha": ALPHA, "beta": BETA, "m": M_INPUTS,
                          "band_rad_per_min": list(ex.w_band)},
            "harmonics": ex.harmonics.tolist(), "frequencies_rad_per_min": (2 * np.pi * ex.harmonics /
                                                                            (ex.Ns * T)).tolist(),
            "signal": "flat multisine on harmonics 1..20, unit cosine amplitudes, Schroeder phases, scaled to unit "
                      "rms; record A u = [s, s], record B u = [s, -s] (2x2 Hadamard across the two cycles)",
            "experiment": "each record two periods from rest, the first discarded (skip_cycles = 1); the two kept "
                          "cycles (one per direction) are the dataset",
            "sigma_d2": SIGMA_D2, "noise_seeds": "record A: 2 s, record B: 2 s + 1 (seed s)",
            "orders": dict(zip(("a", "b", "d"), ORDERS, strict=True)),
            "mpc": {"PH": PH, "MH": MH, "Ywt": list(YWT), "Uwt": {k: list(v) for k, v in UWT.items()},
                    "constrained": False},
            "setpoint_step": list(R0),
            "weight_spectrum": "r - d = e_k / (1 - z^-1), a unit step of each setpoint k (V = I / (1 - z^-1)), d = 0",
            "track_samples": TRACK_SAMPLES, "track_minutes": TRACK_SAMPLES * T, "step_samples": STEP_SAMPLES,
            "track_long_samples": TRACK_LONG,
            "offset": "|mean(r - y)| over the last 10 % of the samples / |r|", "offset_tolerance": OFFSET_TOL,
            "low_lines": "first quarter of the lines", "high_lines": "last quarter of the lines",
            "weighted_error": "sqrt(sum_l ||Wy S~ (P - P~) C S~ V||_F^2), each model with its own loop",
            "spectral_radius": "rho((P - P~) C S~) per line (3.54)"}


def write_outputs(out: Path, ex: ExperimentDesign, nf: dict[str, Any], noisy: list[dict[str, Any]], s: Settings,
                  seconds: float) -> dict[str, Any]:
    """The figures, ``chapter3.json`` and ``chapter3.md``; returns the JSON document."""
    agg = aggregate(noisy)
    figures = plot_all(out, ex, nf, noisy)
    doc = {"definitions": definitions(ex), "quick": s.reduced, "seeds": [r["seed"] for r in noisy],
           "fit_method": FIT_METHOD,
           "noise_free": _strip(nf), "noisy": {"per_seed": [_strip(r) for r in noisy], "aggregate": agg},
           "claims": claims(nf, agg), "notes": list(s.notes), "seconds": seconds,
           "figures": [str(p.relative_to(out)) for p in figures]}
    write_json(out / "chapter3.json", doc)
    atomic_write_text(out / "chapter3.md", report_markdown(doc))
    return doc


def report_markdown(doc: dict[str, Any]) -> str:
    """Each claim beside the number that tests it, then the main numbers."""
    d = doc["definitions"]
    nf = doc["noise_free"]["fits"]
    agg = doc["noisy"]["aggregate"]
    verdict = {True: "holds", False: "does not hold", None: "not judged"}
    lines = [
        "# Chapter 3, Section 7: control-relevant MFD fits of the modified Shell fractionator (3.81)", "",
        f"T = {d['T']:g} min, Ns = {d['Ns']}, harmonics 1..{len(d['harmonics'])} on both inputs "
        f"(orthogonal multisines, {d['signal']}); {d['experiment']}. Noisy: sigma_d^2 = {d['sigma_d2']:g} on the "
        f"disturbance channel over {len(doc['seeds'])} seeds{' (quick mode)' if doc['quick'] else ''}. "
        f"Order [na nb nd] = [1 1 1]; MPC PH {PH}, MH {MH}, Ywt {list(YWT)}, Uwt {list(UWT['noise-free'])} "
        f"noise-free and {list(UWT['noisy'])} noisy; tracking test: setpoint step r = {list(R0)}; weight spectrum "
        f"{d['weight_spectrum']}; tracking on the true plant over {TRACK_SAMPLES} samples.", "",
        f"Fits: `{doc['fit_method']}`, unweighted (W2 = I, W1 = I) and weighted (the MPC redesigned on every "
        "iterate).", "",
    ]
    lines += ["## Claims", "",
              markdown_table(["id", "section", "claim", "test", "measured", "verdict"],
                             [[c["id"], c["section"], c["claim"], c["test"], c["measured"], verdict[c["holds"]]]
                              for c in doc["claims"]]), ""]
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
              f"ETFE relative error against the true plant: noise-free {doc['noise_free']['etfe_relative_error']:.3g}, "
              f"noisy median {_fmt(agg['etfe_relative_error']['median'])}.", "",
              "Figures: " + ", ".join(f"`{f}`" for f in doc["figures"]), "",
              f"Compute time (experiments, fits, evaluation; without the figures) {doc['seconds']:.1f} s.", ""]
    if doc["notes"]:
        lines += ["Notes:", "", *[f"- {n}" for n in doc["notes"]], ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- figures
STYLE = {"unweighted": {"ls": "--", "color": "tab:red"}, "weighted": {"ls": "-.", "color": "tab:blue"}}


def plot_all(out: Path, ex: ExperimentDesign, nf: dict[str, Any], noisy: list[dict[str, Any]]) -> list[Path]:
    """Figures 46-54 (noise-free 47-50, noisy 51-54 from the first seed; Figure 53 overlays up to 20 seeds)."""
    d = out / "chapter3"
    paths = [plot_experiment(d / "fig46.png", ex, nf, noisy[0] if noisy else None)]
    for run, nums, title in ((nf, (47, 48, 49, 50), "noise-free"),
                             (noisy[0] if noisy else None, (51, 52, 53, 54), "noisy, sigma_d^2 = 2")):
        if run is None:
            continue
        many = noisy[:20] if run is not nf else [nf]
        paths.append(plot_fit(d / f"fig{nums[0]}.png", ex, run, f"Figure {nums[0]}: MFD fits [1 1 1], {title}"))
        paths.append(plot_steps(d / f"fig{nums[1]}.png", run, f"Figure {nums[1]}: open-loop unit steps, {title}"))
        paths.append(plot_tracking(d / f"fig{nums[2]}.png", many, f"Figure {nums[2]}: MPC tracking of r = "
                                   f"{list(R0)} on the true plant, {title}"))
        paths.append(plot_weights(d / f"fig{nums[3]}.png", ex, run, f"Figure {nums[3]}: singular values and "
                                  f"spectral radius, {title}"))
    return paths


def plot_experiment(path: Path, ex: ExperimentDesign, nf: dict[str, Any], noisy: dict[str, Any] | None) -> Path:
    """Figure 46: the kept cycles of records A and B in sequence: inputs, noise-free and noisy outputs."""
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    Ns = ex.Ns
    t = np.arange(2 * Ns) * T
    u = np.vstack([x[Ns:] for x in nf["_traces"]["u"]])
    y = np.vstack([x[Ns:] for x in nf["_traces"]["y"]])
    yn = None if noisy is None else np.vstack([x[Ns:] for x in noisy["_traces"]["y"]])
    for i in range(2):
        axes[i].step(t, u[:, i], where="post", lw=0.8)
        axes[i].set_ylabel(f"u{i + 1}")
        if yn is not None:
            axes[2 + i].plot(t, yn[:, i], color="0.6", lw=0.6, label=f"noisy (seed {noisy['seed']})")
        axes[2 + i].plot(t, y[:, i], color="k", lw=0.9, label="noise-free")
        axes[2 + i].set_ylabel(f"y{i + 1}")
        axes[2 + i].legend(fontsize=7, loc="upper right")
    for ax in axes:
        ax.axvline(Ns * T, color="0.5", ls=":", lw=0.8)
    axes[-1].set_xlabel("time (min): cycle A [s, s] | cycle B [s, -s]")
    fig.suptitle("Figure 46: open-loop experiment with orthogonal multisines, shell (3.81)", fontsize=9)
    return _save(plt, fig, path)


def plot_fit(path: Path, ex: ExperimentDesign, run: dict[str, Any], title: str) -> Path:
    """Figures 47/51: magnitude and phase per element: true plant, ETFE points, both fits."""
    plt = _plt()
    F = run["_traces"]["F"]
    w = F.frequencies
    wf = np.linspace(w[0], w[-1], 200)
    Pf = named.shell_ch3_modified().sampled_frequency_response(wf, T)
    fig, axes = plt.subplots(4, 2, figsize=(10, 10), sharex=True)
    for i in range(2):
        for j in range(2):
            am, ap = axes[2 * i, j], axes[2 * i + 1, j]
            am.loglog(wf, np.abs(Pf[:, i, j]), "k-", lw=1, label="true (3.81)")
            ap.semilogx(wf, np.unwrap(np.angle(Pf[:, i, j])), "k-", lw=1)
            am.loglog(w, np.abs(F.response[:, i, j]), "kx", ms=4, label="ETFE")
            ap.semilogx(w, np.unwrap(np.angle(F.response[:, i, j])), "kx", ms=4)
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
    fig.suptitle(title, fontsize=9)
    return _save(plt, fig, path)


def plot_steps(path: Path, run: dict[str, Any], title: str) -> Path:
    """Figures 48/52: open-loop unit steps of each input, plant and models."""
    plt = _plt()
    t = np.arange(STEP_SAMPLES) * T
    tru = true_steps()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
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
    fig.suptitle(title, fontsize=9)
    return _save(plt, fig, path)


def plot_tracking(path: Path, runs: list[dict[str, Any]], title: str) -> Path:
    """Figures 49/53: y1, y2 and u1, u2 of the MPC on each model applied to the true plant."""
    plt = _plt()
    t = np.arange(TRACK_SAMPLES) * T
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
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
    fig.suptitle(title + (f" ({len(runs)} seeds)" if len(runs) > 1 else ""), fontsize=9)
    return _save(plt, fig, path)


def plot_weights(path: Path, ex: ExperimentDesign, run: dict[str, Any], title: str) -> Path:
    """Figures 50/54: (a) singular values of the weights (top) and of the model errors (bottom), (b) the spectral
    radius per line."""
    plt = _plt()
    w = 2 * np.pi * ex.harmonics / (ex.Ns * T)
    fig, axes = plt.subplots(3, 1, figsize=(8, 10), sharex=True)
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
    fig.suptitle(title, fontsize=9)
    return _save(plt, fig, path)
