"""Stage designs of the identification-test monitoring scenarios (thesis Chapter 4, Section 7; Tables 10 and 11).

A stage's design is one period of the signal the stage applies: the input ``u`` of an open-loop test, or the
reference ``r`` of a closed-loop test (:class:`StageDesign`, ``cycle`` of shape ``(Ns, m)``, with ``T``, ``Ns``
and ``kind`` ``"open"``/``"closed"``; the controller of a closed-loop stage is the session's, so the design
carries only its tuning).  Two families:

* :func:`guideline_stage` -- the Table 11 kind: the band from the guidelines of :mod:`crident.signals.guidelines`
  (zippered (2.38)-(2.45) or shifted (2.94)-(2.101)) at a fixed ``T``; the spectrum from
  :mod:`crident.signals.layouts` (standard or modified zippered with ``gamma`` and a direction, or shifted);
  the phases of ``min CF`` by Guillaume's lp continuation (the registry's ``polya`` backend through
  :func:`crident.solvers.strategies.polya_then_polish`, seeded starts); then every channel scaled to its peak
  (``|u| = [0.4 0.4]``, ``[12 12]``, ``[14 14]``, ``|r| = [0.2 0.2]``).
* :func:`limited_stage` -- the Table 10 kind: ``min CF(u)`` under a move and an amplitude limit as a
  constrained model through the registry (Ipopt, seeded starts), on a flat spectrum with snow (free amplitude
  scales on the lines above the band) or on fixed per-line amplitudes (the control-relevant spectrum of
  :func:`control_relevant_amplitudes`).

Readings (each a choice where the thesis is silent; the reproductions report them):

* Secondary band (Table 11, ``hf = 0.1``): as wide as the primary band (``na = ns``, the Table 2 reading), the
  coefficient read as a power ratio (``coefficient="power"``, amplitude ratio ``sqrt(0.1)``, as Table 2).
* Scaling: a standard zippered or shifted design has every channel multiplied by ``peak / max|u_c|``; a modified
  zippered one by one common factor that puts its larger channel peak at ``peak`` (the correlated lines dominate
  and peak along the direction, so per-channel factors would turn ``[-0.7125, -0.7017]`` into ``[-0.7071,
  -0.7071]``; the direction after scaling is reported as ``effective_direction``).  So stage 2's channel
  peaks are 12 and about 11.8 (the thesis prints ``|u| = [12 12]``).
* Stage 2's ``beta`` is 3: the printed 2 gives ``w_low = 0.00472``, ``Ns = 334``, ``ns = 29``, not the table's
  ``0.0031``, 500 and 43 (Section 7.2 says 3).
* Gammas and directions are the printed ones (46.574, ``[-0.7125, -0.7017]``; 69.45, ``[-0.7070, -0.7072]``);
  the thesis' (4.119) range is not recomputable from its printed ``K1`` (see :mod:`crident.signals.gamma`).
* The MPC ``Uwt`` scale of stage 2 is 0.3 in the Section 7.2 text and 0.2 in the captions of Figures 82, 84, 86
  and 87 (and in the JSON transcription); :data:`TABLE11_STAGES` keeps the text's 0.3, also for stage 3b, which
  runs "the MPC controller with tuning parameter used in Stage 2" (Section 7.4; its captions say 0.2).
* Table 10 prints neither ``T`` nor ``Ns``: the guideline's own largest ``T`` (7 min at stage 1) leaves no grid
  line above the band for the snow, so ``T = 2`` min (:data:`TABLE10_T`) on the guideline's band; stage 3's
  control-relevant spectrum lies on stage 2's band and grid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crident import formulations as F
from crident import solvers
from crident.errors import InputError, SolveFailed, as_float_array, require_choice, require_finite, require_int
from crident.signals import guidelines, layouts
from crident.signals.layout import Layout
from crident.signals.metrics import signal_metrics
from crident.solvers import strategies

__all__ = ["StageDesign", "TABLE10_QUICK_T", "TABLE10_STAGES", "TABLE10_T",
           "TABLE11_QUICK_LAGS", "TABLE11_QUICK_TAU_H", "TABLE11_STAGES", "TABLE11_T", "control_relevant_amplitudes",
           "guideline_stage", "limited_stage", "scale_channels", "table10_design", "table10_designs",
           "table11_design", "table11_designs"]

LOOPS = ("open", "closed")
SPECTRA = ("zippered", "modified-zippered", "shifted")


@dataclass(frozen=True)
class StageDesign:
    """One stage's designed period.

    Attributes
    ----------
    name : str
        The stage (``"1"``, ``"2"``, ``"3a"``, ...).
    kind : {"open", "closed"}
        An open-loop test applies ``cycle`` as the input ``u``; a closed-loop test as the reference ``r``.
    T : float
        Sampling time, minutes.
    Ns : int
        Samples per period.
    period : numpy.ndarray, shape (Ns, m)
        One period of ``u`` (open) or ``r`` (closed), read-only (also :meth:`cycle`, the session's protocol).
    layout : Layout
        The spectrum the period was synthesised from (amplitudes before :attr:`scale`).
    scale : numpy.ndarray, shape (m,)
        The factor applied to each channel after the design (``period = scale * synthesis``).
    guideline : crident.signals.guidelines.Design or None
        The guideline design behind the band (``None`` when the grid was given).
    result : crident.solvers.Result or None
        The verified solve of the phases (and snow scales).
    info : dict
        Stage data for the session and the reports: ``cycles``, ``gamma``, ``direction``, ``mpc`` tuning, the
        limits, the objective, ...
    """

    name: str
    kind: str
    T: float
    Ns: int
    period: np.ndarray
    layout: Layout
    scale: np.ndarray
    guideline: guidelines.Design | None = None
    result: Any = None
    info: dict[str, Any] = field(default_factory=dict)

    def cycle(self, stage_index: int = 0) -> np.ndarray:
        """One period ``(Ns, m)`` (:attr:`period`; ``stage_index`` is accepted for the session's design protocol,
        :func:`crident.monitoring.design_cycle`)."""
        return self.period

    @property
    def m(self) -> int:
        """Number of channels of :attr:`period`."""
        return int(self.period.shape[1])

    @property
    def cycle_hours(self) -> float:
        """One period in hours, ``Ns T / 60``."""
        return self.Ns * self.T / 60.0

    @property
    def peak(self) -> np.ndarray:
        """``max_k |cycle[k, c]|`` per channel, shape ``(m,)``."""
        return np.max(np.abs(self.period), axis=0)

    @property
    def max_move(self) -> np.ndarray:
        """Largest periodic move ``max_k |x(k) - x(k-1)|`` per channel (``x(-1) = x(Ns-1)``), shape ``(m,)``."""
        return np.max(np.abs(self.period - np.roll(self.period, 1, axis=0)), axis=0)

    def metrics(self) -> list[dict[str, float]]:
        """Per-channel ``CF``, ``PIPS``, ``max_dx``, ``max``, ``min`` of one period
        (:func:`crident.signals.metrics.signal_metrics`)."""
        return signal_metrics(self.period)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the period itself is not included: write it with :mod:`crident.io`)."""
        out: dict[str, Any] = {
            "stage": self.name, "kind": self.kind, "T": self.T, "Ns": self.Ns, "m": self.m,
            "cycle_hours": self.cycle_hours, "peak": self.peak.tolist(), "max_move": self.max_move.tolist(),
            "scale": self.scale.tolist(), "metrics": self.metrics(), "layout_kind": self.layout.kind,
            "lines": int(self.layout.n_lines), "info": _jsonable(self.info),
        }
        if self.guideline is not None:
            g = self.guideline
            out["guideline"] = {"kind": g.kind, "inputs": dict(g.inputs), "w_low": g.w_low, "w_high": g.w_high,
                                "ns": g.ns, "Ns": g.Ns, "T": g.T, "D": g.D,
                                "inequalities_hold": all(q.holds for q in g.inequalities)}
        if self.result is not None:
            r = self.result
            out["solve"] = {"solver": r.solver, "status": r.status, "ok": bool(r.ok), "objective": float(r.objective),
                            "seconds": float(r.seconds)}
        return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


def scale_channels(x: Any, peak: float | Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Scale every channel of a period to its peak: ``x[:, c] * peak[c] / max|x[:, c]|``.

    Parameters
    ----------
    x : array_like, shape (N, m)
        One period (finite, no channel identically zero).
    peak : float or sequence of float
        The peak ``max|x_c|`` wanted per channel (> 0), in the units of ``x``.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The scaled period ``(N, m)`` and the factors ``(m,)``.
    """
    a = as_float_array("x", x, ndim=2)
    p = np.broadcast_to(as_float_array("peak", peak, finite=True), (a.shape[1],)).astype(float)
    if np.any(p <= 0):
        raise InputError(f"peak must be > 0 per channel, got {p.tolist()}")
    top = np.max(np.abs(a), axis=0)
    if np.any(top == 0):
        raise InputError(f"x: channel {int(np.flatnonzero(top == 0)[0])} is identically zero and cannot be scaled")
    s = p / top
    return a * s, s


def _phases_min_cf(layout: Layout, polya_starts: int, seed: int, polish: bool) -> Any:
    """min max CF of a multisine's phases: Pólya (Guillaume's lp continuation) from seeded starts, optionally
    polished by Ipopt; a result that is not ok is refused."""
    f = F.min_cf_u(layout)
    r = strategies.polya_then_polish(f, starts=polya_starts, seed=seed, polish=polish)
    if not r.ok:
        raise SolveFailed(f"min CF phases of the {layout.kind} layout: {r.status} ({r.message})")
    return r


def guideline_stage(name: str, spectrum: str, tau_L: float, tau_H: float, alpha: float, beta: float, m: int, *,
                    T: float, peak: float | Sequence[float], loop: str = "open", gamma: float = 1.0,
                    direction: Sequence[float] | None = None, hf: float = 0.1, na: int | None = None,
                    coefficient: str = "power", scaling: str | None = None, polya_starts: int = 8, seed: int = 0,
                    polish: bool = False, info: Mapping[str, Any] | None = None) -> StageDesign:
    """A stage from the guidelines: band and grid, spectrum, min-CF phases, channels scaled to their peaks.

    Parameters
    ----------
    name : str
        The stage's name.
    spectrum : {"zippered", "modified-zippered", "shifted"}
        The spectrum: standard zippered (2.15)-(2.18), modified zippered (2.60)-(2.77) or shifted (2.92)-(2.93).
        The first two take their grid from :func:`crident.signals.guidelines.zippered_design`, the shifted one
        from :func:`~crident.signals.guidelines.shifted_design` (``D = Ns/m``).
    tau_L, tau_H : float
        Dominant time constants of the prior, minutes.
    alpha, beta : float
        Speed-up and settling-time factors of (2.7).
    m : int
        Channels (inputs, or references of a closed loop).
    T : float
        Sampling time, minutes.
    peak : float or sequence of float
        ``max|x_c|`` after scaling, per channel (units of the input or the reference).
    loop : {"open", "closed"}
        Whether the period is the input (open) or the reference (closed).
    gamma : float
        Correlated-to-uncorrelated coefficient ratio of a modified zippered spectrum (2.76).
    direction : sequence of float, optional
        Correlated input direction of a modified zippered spectrum (default ``[1]*m``).
    hf : float
        Relative coefficient of the secondary lines (read per ``coefficient``).
    na : int, optional
        Secondary lines per channel (standard zippered count); default ``ns`` (the band mirrored).
    coefficient : {"power", "amplitude"}
        How ``hf`` is read (:mod:`crident.signals.layouts`).
    scaling : {"channel", "common"}, optional
        ``"channel"``: every channel to its own ``peak``; ``"common"``: one factor for all channels, the largest
        channel peak at ``max(peak)`` (keeps a modified zippered design's correlated direction, which per-channel
        factors would turn).  Default ``"common"`` for a modified zippered spectrum, else ``"channel"``.
    polya_starts, seed : int
        Seeded starts of Pólya's min-CF continuation.
    polish : bool
        Polish Pólya's phases with Ipopt (slower at long periods).
    info : mapping, optional
        Extra stage data kept in :attr:`StageDesign.info` (cycles, MPC tuning, ...).

    Returns
    -------
    StageDesign
    """
    require_choice("spectrum", spectrum, SPECTRA)
    require_choice("loop", loop, LOOPS)
    m = require_int("m", m, 1)
    seed = require_int("seed", seed, 0)
    g = (guidelines.shifted_design if spectrum == "shifted" else guidelines.zippered_design)(
        tau_L, tau_H, alpha, beta, m, T=T)
    ns = int(g.ns)
    na = ns if na is None else require_int("na", na, 0)
    if spectrum == "zippered":
        lay = layouts.zippered(m, g.Ns, g.T, ns, na=na, hf=hf, lf=0.0, coefficient=coefficient)
    elif spectrum == "modified-zippered":
        lay = layouts.modified_zippered(m, g.Ns, g.T, ns, na=na, gamma=gamma, direction=direction, hf=hf, lf=0.0,
                                        coefficient=coefficient)
    else:
        lay = layouts.shifted(m, g.Ns, g.T, ns, na=na, hf=hf, lf=0.0, coefficient=coefficient)
    scaling = ("common" if spectrum == "modified-zippered" else "channel") if scaling is None else scaling
    require_choice("scaling", scaling, ("channel", "common"))
    res = _phases_min_cf(lay, polya_starts, seed, polish)
    cycle, s = scale_channels(res.signals["u"], peak)
    if scaling == "common":
        s = np.full(m, float(np.min(s)))
        cycle = np.asarray(res.signals["u"], dtype=float) * s
    cycle.setflags(write=False)
    meta: dict[str, Any] = {"spectrum": spectrum, "prior": {"tau_L": tau_L, "tau_H": tau_H, "alpha": alpha,
                                                             "beta": beta},
                            "hf": hf, "na": na, "coefficient": coefficient, "peak_wanted": list(np.broadcast_to(
                                np.asarray(peak, dtype=float), (m,))), "scaling": scaling,
                            "signal": "u" if loop == "open" else "r",
                            "polya_starts": polya_starts, "seed": seed}
    if spectrum == "modified-zippered":
        d = np.asarray(lay.meta["direction_re"], dtype=float)
        eff = d * s / np.linalg.norm(d * s)
        meta.update(gamma=gamma, direction=d.tolist(), effective_direction=eff.tolist(),
                    ns_prime=lay.meta["ns_prime"], na_prime=lay.meta["na_prime"])
    if spectrum == "shifted":
        meta["D"] = g.D
    meta.update(dict(info or {}))
    return StageDesign(name=str(name), kind=loop, T=float(g.T), Ns=int(g.Ns), period=cycle, layout=lay, scale=s,
                       guideline=g, result=res, info=meta)


# --------------------------------------------------------------------------------------------- Table 11
TABLE11_T = 8.0
"""Table 11's sampling time, minutes."""

TABLE11_STAGES: dict[str, dict[str, Any]] = {
    "1": {"spectrum": "zippered", "tau_H": 194.0, "tau_L": 15.0, "alpha": 2.0, "beta": 3.0, "peak": 0.4,
          "loop": "open", "cycles": 3, "uwt_scale": 0.5, "lags": 256},
    "2": {"spectrum": "modified-zippered", "tau_H": 106.0, "tau_L": 15.0, "alpha": 2.0, "beta": 3.0, "peak": 12.0,
          "loop": "open", "cycles": 3, "uwt_scale": 0.3, "gamma": 46.574, "direction": (-0.7125, -0.7017),
          "lags": 256},
    "3a": {"spectrum": "modified-zippered", "tau_H": 67.0, "tau_L": 15.0, "alpha": 2.0, "beta": 3.0, "peak": 14.0,
           "loop": "open", "cycles": 14, "uwt_scale": 0.13, "gamma": 69.45, "direction": (-0.7070, -0.7072),
           "lags": 128},
    "3b": {"spectrum": "shifted", "tau_H": 67.0, "tau_L": 15.0, "alpha": 2.0, "beta": 3.0, "peak": 0.2,
           "loop": "closed", "cycles": 2, "uwt_scale": 0.3, "lags": 64},
}
"""The Table 11 stages as stated in Section 7 and the table (stage 2's beta read as 3, its Uwt scale as the text's
0.3; stage 1 is the table's standard zippered design; ``cycles`` is the count run, at most, per stage; ``lags``
the Hamming window of the stage's spectral analysis, 256/256/128/64 as the text says).  Stage 3b runs "the MPC
controller with tuning parameter used in Stage 2" (Section 7.4), so its scale is stage 2's 0.3 of the text;
the captions of Figures 103/104 and the JSON transcription say 0.2, as their stage-2 captions do."""

TABLE11_QUICK_LAGS = {"1": 32, "2": 48, "3a": 32, "3b": 16}
"""The quick mode's lag windows (its periods are 114, 96, 76 and 38 samples; about the thesis' lags/Ns ratios)."""

TABLE11_MPC = {"PH": 35, "MH": 5, "Ywt": (1.0, 1.0), "Uwt": (0.05, 0.03)}
"""The MPC of Section 7 (MATLAB MPC Toolbox convention); ``Uwt`` is multiplied by the stage's ``uwt_scale``."""


TABLE11_QUICK_TAU_H = {"1": 24.0, "2": 20.0, "3a": 16.0, "3b": 16.0}
"""The quick mode's ``tau_H`` per stage (min): the same kinds of design on short periods (``Ns`` 114, 96, 76 and
38), for tests and a first look; not the thesis' designs."""


def table11_design(stage: str, *, quick: bool = False, polya_starts: int = 8, seed: int = 0,
                   polish: bool = False) -> StageDesign:
    """One Table 11 stage design on the Jacobsen-Skogestad column (T = 8 min, 2 inputs).

    Parameters
    ----------
    stage : {"1", "2", "3a", "3b"}
        The stage.
    quick : bool
        The short designs of :data:`TABLE11_QUICK_TAU_H` instead of the thesis' ``tau_H``.
    polya_starts, seed, polish
        See :func:`guideline_stage`.

    Returns
    -------
    StageDesign
        ``info`` holds ``cycles``, ``uwt_scale`` and the ``mpc`` tuning (``Uwt`` already scaled).
    """
    require_choice("stage", stage, tuple(TABLE11_STAGES))
    p = dict(TABLE11_STAGES[stage])
    if quick:
        p["tau_H"] = TABLE11_QUICK_TAU_H[stage]
    mpc = dict(TABLE11_MPC, Uwt=tuple(p["uwt_scale"] * u for u in TABLE11_MPC["Uwt"]))
    return guideline_stage(stage, p["spectrum"], p["tau_L"], p["tau_H"], p["alpha"], p["beta"], 2, T=TABLE11_T,
                           peak=p["peak"], loop=p["loop"], gamma=p.get("gamma", 1.0), direction=p.get("direction"),
                           hf=0.1, polya_starts=polya_starts, seed=seed, polish=polish,
                           info={"cycles": p["cycles"], "uwt_scale": p["uwt_scale"], "mpc": mpc, "quick": bool(quick)})


def table11_designs(*, quick: bool = False, polya_starts: int = 8, seed: int = 0,
                    polish: bool = False) -> dict[str, StageDesign]:
    """Every Table 11 stage (:func:`table11_design`), keyed ``"1"``, ``"2"``, ``"3a"``, ``"3b"``."""
    return {k: table11_design(k, quick=quick, polya_starts=polya_starts, seed=seed, polish=polish)
            for k in TABLE11_STAGES}


# --------------------------------------------------------------------------------------------- Table 10
def control_relevant_amplitudes(indices: Sequence[int], Ns: int, T: float, *, gain: float = 1.0, tau: float = 10.0,
                                tau_cl: float = 10.0) -> np.ndarray:
    """Per-line amplitude shape of a control-relevant input spectrum for a first-order model.

    ``|eta (1 - eta) / p|`` at ``w_i = 2 pi i / (Ns T)``, with ``p = gain / (tau s + 1)`` and the IMC-like
    closed loop ``eta = 1 / (tau_cl s + 1)`` (the thesis' nominal design of Section 2.2 has ``tau_cl = 10``): the
    prefilter of Rivera et al. (1992), which weights the lines by what the closed loop needs of the model.
    Normalised to a largest value of 1.

    Parameters
    ----------
    indices : sequence of int
        DFT lines (``>= 1``).
    Ns : int
        Samples per period.
    T : float
        Sampling time, minutes.
    gain, tau : float
        The model's gain and time constant (minutes), ``gain != 0``, ``tau > 0``.
    tau_cl : float
        The closed-loop time constant, minutes (> 0).

    Returns
    -------
    numpy.ndarray, shape (len(indices),)
        Relative amplitudes in ``(0, 1]``.
    """
    idx = as_float_array("indices", indices, ndim=1)
    if np.any(idx < 1) or np.any(idx != np.round(idx)):
        raise InputError("indices must be integers >= 1 (DFT lines)")
    Ns = require_int("Ns", Ns, 2)
    T = require_finite("T", T)
    tau, tau_cl, gain = require_finite("tau", tau), require_finite("tau_cl", tau_cl), require_finite("gain", gain)
    if T <= 0 or tau <= 0 or tau_cl <= 0 or gain == 0:
        raise InputError("T, tau and tau_cl must be > 0 and gain nonzero")
    s = 1j * 2 * np.pi * idx / (Ns * T)
    eta = 1.0 / (tau_cl * s + 1.0)
    a = np.abs(eta * (1.0 - eta) * (tau * s + 1.0) / gain)
    return a / a.max()


TABLE10_T = 2.0
"""Sampling time of the Table 10 designs, minutes (the thesis prints none; see the module docstring)."""

TABLE10_QUICK_T = 3.0
"""The quick mode's sampling time, minutes (periods of 126, 76 and 76 samples instead of 190, 114 and 114)."""

TABLE10_STAGES: dict[str, dict[str, Any]] = {
    "1": {"spectrum": "flat-snow", "tau_L": 5.0, "tau_H": 20.0, "alpha": 2.0, "beta": 3.0, "max_du": 0.5,
          "max_abs_u": 0.75, "cycles": 2},
    "2": {"spectrum": "flat-snow", "tau_L": 8.0, "tau_H": 12.0, "alpha": 2.0, "beta": 3.0, "max_du": 0.5,
          "max_abs_u": 1.5, "cycles": 2},
    "3": {"spectrum": "control-relevant", "tau_L": 8.0, "tau_H": 12.0, "alpha": 2.0, "beta": 3.0, "max_du": 0.7,
          "max_abs_u": 2.5, "cycles": 2},
}
"""The Table 10 stages: the priors of Section 2.2 (stage 2 narrowed to 8-12 min; alpha and beta kept at 2 and 3),
the limits of the table; stage 3's control-relevant spectrum on stage 2's band."""

SNOW_BOUNDS = (0.0, 2.0)
"""Bounds of a snow line's amplitude scale, relative to the primary amplitude (Table 10, stages 1-2)."""

SNOW_OFF = 1e-4
"""A snow line whose solved amplitude is below this fraction of the largest line's is left out of the design's
layout (the solver switched it off; an estimator reading the layout would find no power on it)."""

SNOW_PEAK_FRACTION = 0.6
"""Table 10 stages 1-2: the primary amplitude puts the rms of a period with every line at the primary amplitude
at this fraction of the amplitude limit (the snow scales then shape the spectrum within the limits)."""


def limited_stage(name: str, spectrum: str, tau_L: float, tau_H: float, alpha: float, beta: float, *, T: float,
                  max_du: float, max_abs_u: float, amplitudes: Sequence[float] | None = None,
                  snow: tuple[float, float] = SNOW_BOUNDS, solver: str = "ipopt", starts: int = 2, seed: int = 0,
                  info: Mapping[str, Any] | None = None) -> StageDesign:
    """A single-input stage ``min CF(u)`` subject to ``|du| <= max_du`` and ``|u| <= max_abs_u`` through the registry.

    Parameters
    ----------
    name : str
        The stage's name.
    spectrum : {"flat-snow", "control-relevant"}
        ``"flat-snow"``: primary lines ``1..ns`` of the guideline band at one amplitude, every line above it up
        to Nyquist a snow line (free amplitude scale in ``snow``, free phase); ``"control-relevant"``: lines
        ``1..ns`` with the relative amplitudes ``amplitudes`` (default :func:`control_relevant_amplitudes`), phases
        free.
    tau_L, tau_H, alpha, beta : float
        The prior of the band (:func:`crident.signals.guidelines.zippered_design`, ``m = 1``).
    T : float
        Sampling time, minutes.
    max_du, max_abs_u : float
        The move and amplitude limits (> 0), units of ``u``.
    amplitudes : sequence of float, optional
        Relative line amplitudes of the control-relevant spectrum (``ns`` values, > 0).
    snow : (float, float)
        Snow scale bounds of the flat spectrum.
    solver : str
        A registry backend that takes smooth models (``ipopt``, ``pyomo``).
    starts, seed : int
        Seeded starts of the solve.
    info : mapping, optional
        Extra stage data.

    Returns
    -------
    StageDesign
        The verified design; its ``layout`` is the spectrum as solved (a flat-snow design: every line at its solved
        amplitude, switched-off snow lines left out, see :data:`SNOW_OFF`).  A flat-snow design is the solver's; a
        control-relevant one (fixed relative amplitudes, so the crest factor does not depend on the scale) is
        scaled afterwards to the largest factor that meets both limits.  Either is multiplied by
        ``min(1, limit / value)`` so that both limits hold to rounding (the factor is reported; it is within the
        solver's tolerance of 1 for a solved design).

    Raises
    ------
    crident.solvers.SolveFailed
        When no start gives a verified design.
    """
    require_choice("spectrum", spectrum, ("flat-snow", "control-relevant"))
    max_du, max_abs_u = require_finite("max_du", max_du), require_finite("max_abs_u", max_abs_u)
    if max_du <= 0 or max_abs_u <= 0:
        raise InputError(f"max_du and max_abs_u must be > 0, got {max_du!r}, {max_abs_u!r}")
    g = guidelines.zippered_design(tau_L, tau_H, alpha, beta, 1, T=T)
    Ns, ns = int(g.Ns), int(g.ns)
    top = (Ns - 1) // 2  # the last line below Nyquist
    if spectrum == "flat-snow":
        na = top - ns
        if na < 1:
            raise InputError(f"T = {T:g} min leaves no line above the band (ns = {ns}, Ns = {Ns}) for the snow")
        A = SNOW_PEAK_FRACTION * max_abs_u * math.sqrt(2.0 / (ns + na))
        lay = layouts.zippered(1, Ns, g.T, ns, na=na, snow=snow, amplitude=A)
        f = F.Formulation(blocks=[F.Multisine(lay, free="phases+snow"), F.CrestFactor(("u",), lift_rms=True),
                                  F.MoveLimit("u", max_du), F.AmplitudeLimit("u", max_abs=max_abs_u)],
                          name=f"stage {name}: min CF(u), flat with snow")
    else:
        idx = np.arange(1, ns + 1)
        rel = control_relevant_amplitudes(idx, Ns, g.T) if amplitudes is None else as_float_array(
            "amplitudes", amplitudes, ndim=1, shape=(ns,))
        if np.any(rel <= 0):
            raise InputError("amplitudes must be > 0 on every line")
        lay = layouts.from_lines(Ns, g.T, idx.tolist(), rel.tolist())
        f = F.Formulation(blocks=[F.Multisine(lay, free="phases"), F.CrestFactor(("u",))],
                          name=f"stage {name}: min CF(u), control-relevant")
    res = solvers.solve(f, solver, starts=starts, seed=seed)
    if not res.ok:
        raise SolveFailed(f"stage {name}: {res.status} ({res.message})")
    u = np.asarray(res.signals["u"], dtype=float).reshape(Ns, 1)
    peak = float(np.max(np.abs(u)))
    move = float(np.max(np.abs(u - np.roll(u, 1, axis=0))))
    factor = min(max_abs_u / peak, max_du / move)
    if spectrum == "flat-snow":
        factor = min(1.0, factor)
    cycle = u * factor
    cycle.setflags(write=False)
    if spectrum == "flat-snow":
        # the spectrum as solved: every line at its solved amplitude, lines the solver switched off (snow scale
        # below 1e-4 of the largest amplitude) left out, so that the layout names exactly the excited lines
        amp = 2.0 * np.abs(np.fft.rfft(u[:, 0])) / Ns
        idx = np.array([ln.index for ln in lay.lines])
        keep = idx[amp[idx] > SNOW_OFF * amp[idx].max()]
        design_layout = lay
        lay = layouts.from_lines(Ns, g.T, keep.tolist(), amp[keep].tolist())
    meta = {"spectrum": spectrum, "prior": {"tau_L": tau_L, "tau_H": tau_H, "alpha": alpha, "beta": beta},
            "max_du": max_du, "max_abs_u": max_abs_u, "ns": ns, "lines": int(lay.n_lines), "solver": solver,
            "starts": starts, "seed": seed, "objective": float(res.objective), "post_factor": factor}
    if spectrum == "flat-snow":
        meta.update(snow=list(snow), snow_lines=int(top - ns), primary_amplitude=float(design_layout.meta["amplitude"]),
                    lines_off=int(len(design_layout.lines) - lay.n_lines))
    meta.update(dict(info or {}))
    return StageDesign(name=str(name), kind="open", T=float(g.T), Ns=Ns, period=cycle, layout=lay,
                       scale=np.array([factor]), guideline=g, result=res, info=meta)


def table10_design(stage: str, *, T: float = TABLE10_T, solver: str = "ipopt", starts: int = 2,
                   seed: int = 0, quick: bool = False) -> StageDesign:
    """One Table 10 stage design for ``p(s) = 1/(10 s + 1)`` (:func:`limited_stage` with :data:`TABLE10_STAGES`).

    Parameters
    ----------
    stage : {"1", "2", "3"}
        The stage.
    T : float
        Sampling time, minutes (default :data:`TABLE10_T`).
    solver, starts, seed
        See :func:`limited_stage`.
    quick : bool
        A coarser grid for tests and a first look: ``T`` = :data:`TABLE10_QUICK_T` (shorter periods), the same
        spectra and limits.

    Returns
    -------
    StageDesign
    """
    require_choice("stage", stage, tuple(TABLE10_STAGES))
    p = TABLE10_STAGES[stage]
    if quick:
        T = TABLE10_QUICK_T
    return limited_stage(stage, p["spectrum"], p["tau_L"], p["tau_H"], p["alpha"], p["beta"], T=T,
                         max_du=p["max_du"], max_abs_u=p["max_abs_u"], solver=solver, starts=starts, seed=seed,
                         info={"cycles": p["cycles"]})


def table10_designs(*, T: float = TABLE10_T, solver: str = "ipopt", starts: int = 2,
                    seed: int = 0) -> dict[str, StageDesign]:
    """Every Table 10 stage (:func:`table10_design`), keyed ``"1"``, ``"2"``, ``"3"``."""
    return {k: table10_design(k, T=T, solver=solver, starts=starts, seed=seed) for k in TABLE10_STAGES}
