"""The Weischedel-McAvoy methanol-ethanol distillation column (thesis Chapter 2, Section 9; Table 4).

A first-principles model written for crident: 27 trays, a total condenser and a partial reboiler, LV
configuration, inputs ``u = [L - L0, V - V0]`` (reflux and boilup deviations, mol/min), outputs
``y = [T21 - T21_0, T7 - T7_0]`` (tray temperature deviations in **degR**, unscaled: ``|y| <= 0.0085`` of
Table 8 is 0.0085 degR).  Time in minutes.

Model
-----
Stages ``j = 0..28``: the reboiler (0), trays 1..27 numbered from the bottom, the condenser (28).

* **States (56).**  Per tray the liquid holdup ``M_j`` and the methanol holdup ``m_j = M_j x_j`` (54), and the
  methanol holdups of the reboiler and the reflux drum (2), whose total holdups are held constant by perfect
  level loops (LV configuration: ``D = V_27 - L``, ``B = L_1 - V``).  That is the thesis' 56 ODEs: overall and
  component balances on the 27 trays plus the component balances of the two holdups the level loops fix.
  State order: ``[M_1..M_27, m_0..m_28]``.
* **VLE.**  Raoult's law with Antoine vapour pressures (:mod:`plants.column_data`, Smith-Van Ness-Abbott Table
  B.2).  Methanol-ethanol is a homologous pair of alcohols whose mixtures are nearly ideal (relative volatility
  1.6-1.8 here), so no activity model is used.
* **Temperatures** are bubble points ``sum_i x_i P_i^sat(T) = P_j``, solved by three Newton steps on
  ``ln sum_i x_i P_i^sat(T) - ln P_j`` from the mole-fraction average of the pure boiling points at ``P_j``
  (converged to machine precision; the residual is tested).  Murphree vapour efficiency ``E`` on the trays,
  the reboiler an ideal stage.
* **Pressure** falls linearly from the reboiler ``P_bot`` to the condenser ``P_top``.
* **Energy.**  Pseudo-steady-state energy balance on each tray (the tray enthalpy is taken at steady state,
  ``d(h_j)/dt = 0``, the overall mass balance eliminating ``dM_j/dt``):
  ``V_j (H_j - h_j) = V_{j-1} (H_{j-1} - h_j) + L_{j+1} (h_{j+1} - h_j) + F (h_F - h_j)``, which gives the
  vapour flows tray by tray from the boilup upwards.  Liquid enthalpy ``h = sum x_i cp_i (T - 25 degC)``,
  vapour ``H = h(y, T) + sum y_i lambda_i`` (constant latent heats).  Because methanol's latent heat is lower
  (35.21 against 38.56 kJ/mol) the vapour flow grows up the column: molar overflow is *not* constant, and
  ``dD/dV`` is about 1.1 rather than 1, which turns the low-gain input direction from ``[1 1]`` towards
  ``[1.1 1]`` (the thesis' estimate: ``[0.7331 0.6801]``, ratio 1.078).
* **Liquid flows** by the Francis weir formula ``L_j = k (M_j - M_w)^1.5`` (zero below the weir holdup).
  The reflux enters as saturated liquid at the drum temperature.
* **Feed** (1.5 mol/min, ``zF = 0.5``) on tray 14 with thermal condition ``q`` (enthalpy
  ``h_L(zF, T_bubble) + (1 - q) lambda(zF)``).

Calibration (:func:`calibrate`)
--------------------------------
Table 4 fixes ``L, V, F, zF`` and asks for ``xD = 0.99``, ``xB = 0.01`` and top/bottom temperatures 608.0 and
642.24 degR.  The overall balances then fix ``D = F (zF - xB) / (xD - xB) = 0.75`` mol/min, so ``V_27 = L + D =
4.134`` mol/min.  Four equations, four parameters, solved with the 56 steady-state equations at once (CasADi
Newton on 60 unknowns, exact Jacobian): the feed condition ``q`` (sets ``D``), the Murphree efficiency ``E``
(sets the purity), and ``P_top``, ``P_bot`` (set the temperatures).  Nothing is typed in: :func:`calibrate`
computes them.  The result (rounded): ``q = 1.046`` (a feed about 17 K subcooled: the latent-heat effect alone
raises the vapour from 3.856 to slightly more than 4.134 mol/min), ``E = 1.046`` (27 ideal trays with Raoult's
law fall just short of the 0.99/0.01 split at ``L/D = 4.5``; the smallest ``E`` over feed trays 13-17 is 1.043 at
tray 15, so the 4.6 % is an effective over-efficiency, as cross-flow trays can show, rather than a feed-location
artefact), ``P_top = 100.61`` kPa (1 atm at the condenser, as the 608.0 degR boiling point of nearly pure
methanol implies) and ``P_bot = 126.14`` kPa (0.91 kPa per stage).

Design choices (column "C" has no public data beyond Table 4) and why
----------------------------------------------------------------------
* Feed tray 14, the middle of 27 trays: ``zF = 0.5`` with a symmetric split (0.99/0.01) puts the feed
  composition mid-column, and it makes the measured trays 21 and 7 symmetric (seven trays above/below the feed),
  each in the steep part of its section's temperature profile (``x = 0.82`` and ``0.12``).
* Weir: ``M_w = 0.04`` mol and ``k = 183`` mol/min/mol^1.5, so a tray holds 0.109 mol in the rectifying and
  0.126 mol in the stripping section (3.19 mol on the trays), with a hydraulic lag ``dM/dL`` of 0.013 min per
  tray.  The holdups set the dominant (external-flow) time constant, which grows in proportion to them: these
  give 18.3 min, inside the 5-20 min range the thesis takes from Figure 37 (``tau_dom^L = 5``,
  ``tau_dom^H = 20``; with holdups five times larger it was 102 min).  The internal-flow (low-gain) mode is
  faster, 1.15 min: in a high-purity column the two modes are an order of magnitude apart.
* Reboiler and reflux-drum holdups of 0.5 mol each (40 s of bottoms or distillate flow): a few trays' worth,
  so they add little to the slow mode.
* High purity (0.99/0.01) with ``L/D = 4.5`` gives the strong interaction and ill-conditioning (gain condition
  number 191.5 against the thesis' 177.2 for (2.133); low-gain input direction ``[0.7399, 0.6727]`` against
  ``[0.7331, 0.6801]``); the asymmetric nonlinearity (a step that purifies a product moves the temperatures less
  than the opposite step: +0.01 mol/min of reflux moves T7 by -2.59 degR, -0.01 by +0.80 degR) follows from the
  saturation of the compositions near the pure components.
* Output units: degR.  The gain (-196.4, 214.4; -136.3, 152.2 degR per mol/min) is about 5.5 times the thesis'
  ARX estimate (2.133) in both singular values; ``DistillationColumn.scaled_like(K)`` rescales the outputs to a
  reference gain when limits such as ``|y| <= 0.0085`` are to keep the thesis' relation to the gains.

Simulation
----------
``simulate(u, T)`` integrates the ODEs under zero-order-hold inputs with CasADi's CVODES (BDF, Newton with the
exact Jacobian from algorithmic differentiation), one integrator call over the whole record (the controls are
piecewise constant on the output grid).  ``y[k] = y(kT)`` and the final state are returned, as
:meth:`plants.LinearPlant.simulate` does.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from crident.errors import InputError, SolveFailed, as_float_array, require_finite, require_int

from . import column_data as C

NSTAGES = C.N_TRAYS + 2  # reboiler, trays, condenser
NX = C.N_TRAYS + NSTAGES  # 27 total holdups + 29 methanol holdups = 56
NEWTON_STEPS = 3


def degc_to_degr(t_c: Any) -> Any:
    """Celsius to Rankine: ``(t + 273.15) 1.8``."""
    return (t_c + 273.15) * 1.8


def degr_to_degc(t_r: Any) -> Any:
    """Rankine to Celsius."""
    return t_r / 1.8 - 273.15


def _psat(i: int, t_c: Any) -> Any:
    """Vapour pressure of component ``i`` (kPa) at ``t_c`` (degC), Antoine (ln, kPa, degC)."""
    return ca.exp(C.ANTOINE_A[i] - C.ANTOINE_B[i] / (t_c + C.ANTOINE_C[i]))


def _tsat(i: int, p_kpa: Any) -> Any:
    """Boiling point (degC) of pure component ``i`` at ``p_kpa``."""
    return C.ANTOINE_B[i] / (C.ANTOINE_A[i] - ca.log(p_kpa)) - C.ANTOINE_C[i]


def bubble_point(x: Any, p_kpa: Any, steps: int = NEWTON_STEPS) -> Any:
    """Bubble-point temperature (degC) of a methanol-ethanol liquid of methanol fraction ``x`` at ``p_kpa``.

    Newton on ``g(T) = ln(x P1(T) + (1 - x) P2(T)) - ln P`` from ``x T1sat + (1 - x) T2sat`` (``steps``
    iterations; symbolic or numeric ``x``, ``p_kpa``).
    """
    t = x * _tsat(0, p_kpa) + (1 - x) * _tsat(1, p_kpa)
    lnp = ca.log(p_kpa)
    for _ in range(steps):
        p1 = x * _psat(0, t)
        p2 = (1 - x) * _psat(1, t)
        s = p1 + p2
        ds = p1 * C.ANTOINE_B[0] / (t + C.ANTOINE_C[0]) ** 2 + p2 * C.ANTOINE_B[1] / (t + C.ANTOINE_C[1]) ** 2
        t = t - (ca.log(s) - lnp) * s / ds
    return t


@dataclass(frozen=True)
class Calibration:
    """The four parameters computed from Table 4 by :func:`calibrate`.

    Attributes
    ----------
    q : float
        Feed thermal condition (1 = saturated liquid, 0 = saturated vapour).
    efficiency : float
        Murphree vapour efficiency of the trays.
    p_top, p_bottom : float
        Condenser and reboiler pressures, kPa.
    """

    q: float
    efficiency: float
    p_top: float
    p_bottom: float

    def to_dict(self) -> dict[str, float]:
        """The parameters as a plain dict."""
        return {"q": self.q, "efficiency": self.efficiency, "p_top_kpa": self.p_top, "p_bottom_kpa": self.p_bottom}


def _model(x: Any, L: Any, V: Any, par: Any, F: float = C.F_NOMINAL, zF: float = C.Z_FEED) -> dict[str, Any]:
    """The column's equations on symbols: ``x`` (56,), flows ``L``, ``V`` (mol/min) and ``par = [q, E, Ptop,
    Pbot]``; returns ``dx``, the stage temperatures (degC), flows and compositions."""
    q, E, ptop, pbot = par[0], par[1], par[2], par[3]
    n = C.N_TRAYS
    Mt = [x[i] for i in range(n)]
    mm = [x[n + j] for j in range(NSTAGES)]
    M = [C.REBOILER_HOLDUP] + Mt + [C.CONDENSER_HOLDUP]
    xs = [mm[j] / M[j] for j in range(NSTAGES)]
    P = [pbot + (ptop - pbot) * j / (NSTAGES - 1) for j in range(NSTAGES)]
    T = [bubble_point(xs[j], P[j]) for j in range(NSTAGES)]
    ystar = [xs[j] * _psat(0, T[j]) / P[j] for j in range(NSTAGES)]
    cp0, cp1 = C.CP_LIQUID
    l0, l1 = C.LATENT_HEAT

    def h_liq(z: Any, t: Any) -> Any:
        return (z * cp0 + (1 - z) * cp1) * (t - C.T_REF_C)

    def h_vap(z: Any, t: Any) -> Any:
        return h_liq(z, t) + z * l0 + (1 - z) * l1

    # liquid leaving each tray (Francis weir); index j = stage
    Lf: list[Any] = [None] * NSTAGES
    for j in range(1, n + 1):
        Lf[j] = C.WEIR_COEFFICIENT * ca.fmax(M[j] - C.WEIR_HOLDUP, 0) ** 1.5
    Lf[n + 1] = L  # reflux from the drum
    # feed
    tF = bubble_point(zF, P[C.FEED_TRAY])
    hF = h_liq(zF, tF) + (1 - q) * (zF * l0 + (1 - zF) * l1)
    # vapour composition (Murphree) and flows (energy balances) from the bottom up
    y: list[Any] = [ystar[0]]
    Vf: list[Any] = [V]
    hl = [h_liq(xs[j], T[j]) for j in range(NSTAGES)]
    for j in range(1, n + 1):
        y.append(y[j - 1] + E * (ystar[j] - y[j - 1]))
    Hv = [h_vap(y[j], T[j]) for j in range(n + 1)]
    for j in range(1, n + 1):
        rhs = Vf[j - 1] * (Hv[j - 1] - hl[j]) + Lf[j + 1] * (hl[j + 1] - hl[j])
        if j == C.FEED_TRAY:
            rhs = rhs + F * (hF - hl[j])
        Vf.append(rhs / (Hv[j] - hl[j]))
    D = Vf[n] - L
    B = Lf[1] - V
    dM = []
    dm = []
    # reboiler
    dm.append(Lf[1] * xs[1] - V * y[0] - B * xs[0])
    for j in range(1, n + 1):
        fm = F if j == C.FEED_TRAY else 0.0
        dM.append(Lf[j + 1] + Vf[j - 1] - Lf[j] - Vf[j] + fm)
        dm.append(Lf[j + 1] * xs[j + 1] + Vf[j - 1] * y[j - 1] - Lf[j] * xs[j] - Vf[j] * y[j] + fm * zF)
    dm.append(Vf[n] * y[n] - (L + D) * xs[n + 1])
    return {"dx": ca.vertcat(*dM, *dm), "T": ca.vertcat(*T), "x": ca.vertcat(*xs), "y": ca.vertcat(*y),
            "L": ca.vertcat(*Lf[1:]), "V": ca.vertcat(*Vf), "D": D, "B": B, "P": ca.vertcat(*P)}


@functools.lru_cache(maxsize=1)
def _functions() -> dict[str, ca.Function]:
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", 2)
    par = ca.SX.sym("par", 4)
    out = _model(x, u[0], u[1], par)
    T_r = degc_to_degr(out["T"])
    f = ca.Function("column_f", [x, u, par], [out["dx"]], ["x", "u", "par"], ["dx"])
    info = ca.Function("column_info", [x, u, par],
                       [T_r, out["x"], out["y"], out["L"], out["V"], out["D"], out["B"], out["P"]],
                       ["x", "u", "par"], ["T_degR", "xs", "ys", "L", "V", "D", "B", "P"])
    return {"f": f, "info": info}


def _initial_guess() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A start for the calibration Newton: holdups from the weir at constant flows, a linear-in-logit
    composition profile."""
    n = C.N_TRAYS
    Ltray = np.where(np.arange(1, n + 1) > C.FEED_TRAY, C.L_NOMINAL, C.L_NOMINAL + C.F_NOMINAL * 0.8)
    Mt = C.WEIR_HOLDUP + (Ltray / C.WEIR_COEFFICIENT) ** (2 / 3)
    s = np.linspace(-math.log(99), math.log(99), NSTAGES)
    xs = 1 / (1 + np.exp(-s))
    M = np.concatenate([[C.REBOILER_HOLDUP], Mt, [C.CONDENSER_HOLDUP]])
    return np.concatenate([Mt, xs * M]), np.array([0.8, 0.8, 101.3, 125.0])


def _par_tuple() -> tuple[float, ...]:
    cal = calibrate()[0]
    return (cal.q, cal.efficiency, cal.p_top, cal.p_bottom)


@functools.lru_cache(maxsize=1)
def calibrate() -> tuple[Calibration, NDArray[np.float64]]:
    """Compute ``q``, ``E``, ``P_top``, ``P_bot`` and the steady state from Table 4.

    Newton (CasADi ``rootfinder("newton")``, exact Jacobian) on the 56 steady-state equations and the four
    Table-4 conditions ``x_D = 0.99``, ``x_B = 0.01``, ``T_condenser = 608.0`` degR, ``T_reboiler = 642.24``
    degR, at ``L = 3.384``, ``V = 3.856`` mol/min.

    Returns
    -------
    Calibration
    ndarray, shape (56,)
        The nominal steady state.

    Raises
    ------
    SolveFailed
        When the Newton iteration does not converge.
    """
    fs = _functions()
    w = ca.SX.sym("w", NX + 4)
    x, par = w[:NX], w[NX:]
    u = ca.DM([C.L_NOMINAL, C.V_NOMINAL])
    T_r, xs = fs["info"](x, u, par)[:2]
    g = ca.vertcat(fs["f"](x, u, par), xs[NSTAGES - 1] - C.X_D_TARGET, xs[0] - C.X_B_TARGET,
                   (T_r[NSTAGES - 1] - C.T_TOP_DEGR) / 100, (T_r[0] - C.T_BOTTOM_DEGR) / 100)
    rf = ca.rootfinder("column_calibration", "newton", ca.Function("g", [w], [g]),
                       {"abstol": 1e-13, "max_iter": 100, "error_on_fail": False})
    x0, p0 = _initial_guess()
    sol = np.asarray(rf(np.concatenate([x0, p0]))).ravel()
    if not rf.stats()["success"]:
        raise SolveFailed(f"column calibration: Newton did not converge ({rf.stats().get('return_status')})")
    cal = Calibration(*[float(v) for v in sol[NX:]])
    return cal, sol[:NX]


@dataclass
class SteadyState:
    """A steady state of the column.

    Attributes
    ----------
    x : ndarray, shape (56,)
        State ``[M_1..M_27, m_0..m_28]`` (mol).
    u : ndarray, shape (2,)
        Absolute flows ``[L, V]`` (mol/min).
    T_degR, xs, ys : ndarray, shape (29,)
        Stage temperatures (degR), liquid and vapour methanol fractions, stage 0 = reboiler.
    L, V : ndarray
        Liquid leaving trays 1..27 and reflux (28,), vapour leaving stages 0..27 (28,), mol/min.
    D, B : float
        Distillate and bottoms, mol/min.
    residual : float
        ``max |dx/dt|`` at ``x`` (mol/min).
    """

    x: NDArray[np.float64]
    u: NDArray[np.float64]
    T_degR: NDArray[np.float64]
    xs: NDArray[np.float64]
    ys: NDArray[np.float64]
    L: NDArray[np.float64]
    V: NDArray[np.float64]
    D: float
    B: float
    pressure_kpa: NDArray[np.float64]
    residual: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def xD(self) -> float:
        """Distillate methanol fraction."""
        return float(self.xs[-1])

    @property
    def xB(self) -> float:
        """Bottoms methanol fraction."""
        return float(self.xs[0])

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary."""
        return {"L": float(self.u[0]), "V": float(self.u[1]), "xD": self.xD, "xB": self.xB, "D": self.D,
                "B": self.B, "T_top_degR": float(self.T_degR[-1]), "T_bottom_degR": float(self.T_degR[0]),
                "T21_degR": float(self.T_degR[C.OUTPUT_TRAYS[0]]), "T7_degR": float(self.T_degR[C.OUTPUT_TRAYS[1]]),
                "residual": self.residual}


@dataclass(frozen=True)
class Linearization:
    """The column linearised at a steady state: ``dx/dt = A dx + B du``, ``dy = C dx``.

    ``y`` is in the column's output units (degR / ``output_scale``).

    Attributes
    ----------
    A : ndarray, shape (56, 56)
    B : ndarray, shape (56, 2)
    C : ndarray, shape (2, 56)
    gain : ndarray, shape (2, 2)
        ``-C A^-1 B`` (output units per mol/min).
    singular_values : ndarray, shape (2,)
    U, Vt : ndarray, shape (2, 2)
        ``gain = U diag(s) Vt``; ``Vt[1]`` is the low-gain input direction.
    condition_number : float
    time_constants : ndarray, shape (56,)
        ``-1 / Re(lambda)`` of the eigenvalues of ``A``, largest first (min).
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    gain: NDArray[np.float64]
    singular_values: NDArray[np.float64]
    U: NDArray[np.float64]
    Vt: NDArray[np.float64]
    condition_number: float
    time_constants: NDArray[np.float64]

    @property
    def low_gain_direction(self) -> NDArray[np.float64]:
        """The input direction of the smallest singular value, sign chosen with a positive first entry."""
        v = self.Vt[1]
        return v if v[0] >= 0 else -v

    def discretize(self, T: float) -> tuple[NDArray[np.float64], ...]:
        """Exact ZOH discretisation ``(Ad, Bd, C, D)`` at ``T`` minutes (the :meth:`LinearPlant.discretize`
        convention: ``x[k+1] = Ad x[k] + Bd u[k]``, ``y[k] = C x[k]``)."""
        from scipy.linalg import expm

        T = require_finite("T", T, positive=True)
        n = self.A.shape[0]
        Mx = np.zeros((n + 2, n + 2))
        Mx[:n, :n] = self.A * T
        Mx[:n, n:] = self.B * T
        E = expm(Mx)
        return E[:n, :n], E[:n, n:], self.C.copy(), np.zeros((2, 2))

    def simulate(self, u: ArrayLike, T: float) -> NDArray[np.float64]:
        """The linearised response ``y[k]`` (N, 2) to deviation inputs ``u`` (N, 2) held over each sample,
        from the steady state."""
        Ad, Bd, Cd, _ = self.discretize(T)
        u = np.asarray(u, dtype=float)
        x = np.zeros(Ad.shape[0])
        y = np.empty((u.shape[0], 2))
        for k in range(u.shape[0]):
            y[k] = Cd @ x
            x = Ad @ x + Bd @ u[k]
        return y

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (gain, SVD, condition number, the five slowest time constants)."""
        return {"gain": self.gain.tolist(), "singular_values": self.singular_values.tolist(), "U": self.U.tolist(),
                "V": self.Vt.T.tolist(), "condition_number": self.condition_number,
                "low_gain_direction": self.low_gain_direction.tolist(),
                "time_constants_min": self.time_constants[:5].tolist()}


class DistillationColumn:
    """The Weischedel-McAvoy column (module docstring) as a plant: deviation inputs ``[dL, dV]`` (mol/min),
    deviation outputs ``[dT21, dT7]`` (degR), time in minutes.

    Parameters
    ----------
    rtol, atol : float
        CVODES relative and absolute tolerances (states in mol).  The defaults (1e-6, 1e-8) keep the outputs
        within about 1e-4 degR of a 1e-10 / 1e-12 integration on a 6-degR record (benchmarks/results_column.md).
    output_scale : float
        degR per output unit, ``> 0``: ``y = (T - T_nominal) / output_scale``.  1 (the default) gives degR.
        :meth:`scaled_like` picks the scale that gives the gain the largest singular value of a reference
        gain (e.g. the thesis' ARX estimate (2.133)), so that limits such as ``|y| <= 0.0085`` keep their
        relation to the plant's gains.

    Notes
    -----
    Unscaled, this model's gain is about 5.5 times the thesis' estimate (2.133) in both singular values, with
    the same directions (see the module docstring); the thesis does not state its output units.
    """

    input_names = ("L (reflux, mol/min)", "V (boilup, mol/min)")
    name = "weischedel-mcavoy"

    def __init__(self, rtol: float = 1e-6, atol: float = 1e-8, output_scale: float = 1.0) -> None:
        self.rtol = require_finite("rtol", rtol, positive=True)
        self.atol = require_finite("atol", atol, positive=True)
        self.output_scale = require_finite("output_scale", output_scale, positive=True)
        unit = "degR" if self.output_scale == 1.0 else f"degR/{self.output_scale:.6g}"
        self.output_names = (f"T21 ({unit})", f"T7 ({unit})")
        self.calibration, self._x_nominal = calibrate()
        self._par = np.array([self.calibration.q, self.calibration.efficiency, self.calibration.p_top,
                              self.calibration.p_bottom])
        self.u_nominal = np.array([C.L_NOMINAL, C.V_NOMINAL])
        self._integrators: dict[float, ca.Function] = {}
        self.nominal = self._steady_state_at(self._x_nominal, self.u_nominal)
        self._y_nominal = self.nominal.T_degR[list(C.OUTPUT_TRAYS)].copy()

    @classmethod
    def scaled_like(cls, K_ref: ArrayLike, **kwargs: Any) -> DistillationColumn:
        """The column with the ``output_scale`` that makes its gain's largest singular value that of ``K_ref``.

        Parameters
        ----------
        K_ref : array_like, shape (2, 2)
            A reference gain (output units per mol/min), finite, nonzero.
        **kwargs
            ``rtol``, ``atol`` of the constructor.
        """
        K = as_float_array("K_ref", K_ref, finite=False)
        if K.shape != (2, 2) or not np.all(np.isfinite(K)) or not np.any(K):
            raise InputError(f"K_ref must be a finite nonzero (2, 2) gain, got {np.shape(K_ref)}")
        if "output_scale" in kwargs:
            raise InputError("output_scale: scaled_like computes it from K_ref, do not pass it")
        s_ref = float(np.linalg.svd(K, compute_uv=False)[0])
        s_own = float(_linearize(tuple(calibrate()[1]), (C.L_NOMINAL, C.V_NOMINAL), _par_tuple()).singular_values[0])
        return cls(output_scale=s_own / s_ref, **kwargs)

    @property
    def shape(self) -> tuple[int, int]:
        """``(p, m) = (2, 2)``."""
        return 2, 2

    @property
    def x_nominal(self) -> NDArray[np.float64]:
        """The nominal steady state (56,), a copy."""
        return self._x_nominal.copy()

    # --- checks ---------------------------------------------------------------------------------------------------
    def _check_du(self, u: ArrayLike, name: str = "u") -> NDArray[np.float64]:
        u_arr = as_float_array(name, u, finite=False)
        if u_arr.ndim != 2 or u_arr.shape[1] != 2:
            raise InputError(f"{name} must have shape (N, m=2), got {np.shape(u)}")
        if u_arr.shape[0] < 1:
            raise InputError(f"{name} must have at least one sample (N >= 1)")
        as_float_array(name, u_arr)  # finite
        absolute = u_arr + self.u_nominal
        if np.any(absolute <= 0):
            k = int(np.argwhere(absolute <= 0)[0, 0])
            raise InputError(f"{name} must keep the flows L = {C.L_NOMINAL} + u1 and V = {C.V_NOMINAL} + u2 "
                             f"positive, sample {k} gives {absolute[k].tolist()}")
        return u_arr

    def _check_x(self, x0: ArrayLike | None) -> NDArray[np.float64]:
        if x0 is None:
            return self._x_nominal.copy()
        x = as_float_array("x0", x0, finite=False).reshape(-1)
        if x.shape != (NX,):
            raise InputError(f"x0 must have shape ({NX},) (the state [M_1..M_27, m_0..m_28]), got {np.shape(x0)}")
        if not np.all(np.isfinite(x)):
            raise InputError("x0 must contain only finite values")
        M = np.concatenate([[C.REBOILER_HOLDUP], x[:C.N_TRAYS], [C.CONDENSER_HOLDUP]])
        frac = x[C.N_TRAYS:] / M
        if np.any(x[:C.N_TRAYS] <= 0) or np.any(frac < 0) or np.any(frac > 1):
            raise InputError("x0 must have positive tray holdups and methanol holdups between 0 and the stage holdup")
        return x

    # --- steady states and linearisation ---------------------------------------------------------------------------
    def _steady_state_at(self, x: NDArray[np.float64], u_abs: NDArray[np.float64]) -> SteadyState:
        fs = _functions()
        T_r, xs, ys, Lf, Vf, D, B, P = (np.asarray(v, dtype=float).ravel() for v in fs["info"](x, u_abs, self._par))
        res = float(np.max(np.abs(np.asarray(fs["f"](x, u_abs, self._par)))))
        return SteadyState(x=x.copy(), u=np.asarray(u_abs, dtype=float).copy(), T_degR=T_r, xs=xs, ys=ys, L=Lf, V=Vf,
                           D=float(D[0]), B=float(B[0]), pressure_kpa=P, residual=res)

    def steady_state(self, u: ArrayLike = (0.0, 0.0)) -> SteadyState:
        """The steady state at constant deviation inputs ``u`` (2,) (Newton from the nominal state).

        Raises
        ------
        InputError
            ``u`` is not two finite numbers keeping the flows positive.
        SolveFailed
            Newton does not converge.
        """
        du = self._check_du(np.reshape(np.asarray(u, dtype=float), (1, -1)) if np.size(u) == 2 else u)[0]
        u_abs = self.u_nominal + du
        if not np.any(du):
            return self.nominal
        fs = _functions()
        x = ca.SX.sym("x", NX)
        rf = ca.rootfinder("column_ss", "newton", ca.Function("g", [x], [fs["f"](x, u_abs, self._par)]),
                           {"abstol": 1e-13, "max_iter": 200, "error_on_fail": False})
        sol = np.asarray(rf(self._x_nominal)).ravel()
        if not rf.stats()["success"]:
            raise SolveFailed(f"column steady state at u={du.tolist()}: Newton did not converge "
                              f"({rf.stats().get('return_status')})")
        return self._steady_state_at(sol, u_abs)

    def output(self, x: ArrayLike) -> NDArray[np.float64]:
        """Deviation outputs ``[T21, T7] - nominal`` (degR) of a state (56,) or states (N, 56)."""
        X = np.atleast_2d(np.asarray(x, dtype=float))
        T_r = np.asarray(_functions()["info"].map(X.shape[0])(X.T, np.tile(self.u_nominal, (X.shape[0], 1)).T,
                                                                  self._par)[0])
        return ((T_r[list(C.OUTPUT_TRAYS), :].T - self._y_nominal) / self.output_scale).reshape(X.shape[0], 2)

    def linearize(self, u: ArrayLike = (0.0, 0.0)) -> Linearization:
        """Jacobians at the steady state of ``u`` and the gain analysis (exact derivatives by CasADi)."""
        ss = self.steady_state(u)
        lin = _linearize(tuple(ss.x), tuple(ss.u), tuple(self._par))
        if self.output_scale == 1.0:
            return lin
        sc = self.output_scale
        return dataclasses.replace(lin, C=lin.C / sc, gain=lin.gain / sc, singular_values=lin.singular_values / sc)

    def gain(self) -> NDArray[np.float64]:
        """Steady-state gain of the linearisation at the nominal point (output units per mol/min), (2, 2)."""
        return self.linearize().gain

    def time_constants(self) -> NDArray[np.float64]:
        """The time constants ``-1/Re(lambda_i)`` of the linearisation at the nominal point, largest first (min)."""
        return self.linearize().time_constants

    # --- simulation ---------------------------------------------------------------------------------------------
    def _integrator(self, T: float) -> ca.Function:
        if T not in self._integrators:
            x = ca.SX.sym("x", NX)
            du = ca.SX.sym("du", 2)
            ode = _functions()["f"](x, du + ca.DM(self.u_nominal), self._par)
            self._integrators[T] = ca.integrator("column_zoh", "cvodes", {"x": x, "p": du, "ode": ode}, 0.0, T,
                                                 {"reltol": self.rtol, "abstol": self.atol, "max_num_steps": 20000})
        return self._integrators[T]

    def simulate(self, u: ArrayLike, T: float = 2.0, x0: ArrayLike | None = None, *,
                 progress: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Simulate the nonlinear column under zero-order-hold inputs (CVODES, BDF).

        Parameters
        ----------
        u : array_like, shape (N, 2)
            Deviation inputs ``[dL, dV]`` (mol/min) held on ``[kT, (k+1)T)``.
        T : float
            Sampling time, minutes, ``> 0``.
        x0 : array_like, shape (56,), optional
            Initial state (``None``: the nominal steady state).
        progress : bool
            Show a tqdm bar over the samples.

        Returns
        -------
        y : ndarray, shape (N, 2)
            ``y[k] = y(kT)``: deviations of ``T21`` and ``T7`` from their nominal values (degR).
        x_final : ndarray, shape (56,)
            The state at ``N T``, usable as ``x0`` to continue.

        Raises
        ------
        InputError
            Bad ``u`` (shape, non-finite, flows not positive), ``T`` or ``x0``.
        SolveFailed
            CVODES fails on an interval (the sample and CVODES' message are named).
        """
        T = require_finite("T", T, positive=True)
        U = self._check_du(u)
        x = self._check_x(x0)
        integ = self._integrator(T)
        N = U.shape[0]
        X = np.empty((N, NX))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=N, desc="column", unit="sample")
        try:
            for k in range(N):
                X[k] = x
                try:
                    x = np.asarray(integ(x0=x, p=U[k])["xf"], dtype=float).ravel()
                except RuntimeError as exc:
                    raise SolveFailed(f"column simulation: CVODES failed on sample {k} "
                                      f"(t = {k * T} min): {str(exc).splitlines()[-1]}") from None
                if bar is not None and (k % 50 == 49 or k == N - 1):
                    bar.update(50 if k % 50 == 49 else (k % 50) + 1)
        finally:
            if bar is not None:
                bar.close()
        return self.output(X), x

    # --- the stepped-plant protocol of crident.control.simulate (NonlinearPlant) ------------------------------
    def initial_state(self) -> NDArray[np.float64]:
        """The state a closed-loop run starts from: the nominal steady state (56,), a copy."""
        return self._x_nominal.copy()

    def advance(self, x: ArrayLike, u: ArrayLike, T: float) -> NDArray[np.float64]:
        """The state after the deviation input ``u`` (2,) held for ``T`` minutes from the state ``x`` (56,)
        (one CVODES interval, as one sample of :meth:`simulate`).

        Raises
        ------
        InputError
            Bad ``u`` (shape, non-finite, flows not positive), ``T`` or ``x``.
        SolveFailed
            CVODES fails on the interval.
        """
        T = require_finite("T", T, positive=True)
        U = self._check_du(np.reshape(np.asarray(u, dtype=float), (1, -1)))
        xk = self._check_x(x)
        try:
            return np.asarray(self._integrator(T)(x0=xk, p=U[0])["xf"], dtype=float).ravel()
        except RuntimeError as exc:
            raise SolveFailed(f"column advance: CVODES failed over T = {T} min: {str(exc).splitlines()[-1]}") from None

    def step_responses(self, size: float = 0.01, T: float = 2.0, N: int = 60) -> dict[str, NDArray[np.float64]]:
        """Responses to steps ``+size`` and ``-size`` in each input from the nominal steady state.

        Returns
        -------
        dict
            ``"t"`` (N,) minutes and ``"u1+", "u1-", "u2+", "u2-"``, each ``y`` (N + 1, 2) sampled at
            ``0, T, .., N T`` (the first row zero); ``"linear"`` the linearisation's response to ``+size``
            steps, (2, N + 1, 2) per input.
        """
        size = require_finite("size", size, positive=True)
        N = require_int("N", N, 1, integral_float=True)
        out: dict[str, NDArray[np.float64]] = {"t": np.arange(N + 1) * T}
        lin = self.linearize()
        linear = np.empty((2, N + 1, 2))
        for j in range(2):
            for sgn, tag in ((1.0, "+"), (-1.0, "-")):
                U = np.zeros((N + 1, 2))
                U[:, j] = sgn * size
                out[f"u{j + 1}{tag}"] = self.simulate(U, T)[0]
            U = np.zeros((N + 1, 2))
            U[:, j] = size
            linear[j] = lin.simulate(U, T)
        out["linear"] = linear
        return out

    def plot_step_responses(self, path: str | Path | None = None, size: float = 0.01, T: float = 2.0, N: int = 60,
                            *, axes: Any = None) -> Any:
        """Figure 37 (the Sriniwas et al. 1995 step responses, for this model): ``y1, y2`` after steps of
        ``+-size`` in ``u1`` and ``u2``, with the linearisation's response dashed.

        Parameters
        ----------
        path : str or path-like, optional
            Write the figure there (PNG, 110 dpi; the suffix names the format); not with ``axes``.
        size, T, N
            As :meth:`step_responses` (step size, sampling time in min, samples).
        axes : sequence of matplotlib Axes, length 4, optional
            Draw into these (row-major: ``y_i`` after a step in ``u_j`` at ``[i, j]``): no figure is created and no
            file written.  Default a new figure.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on (that of ``axes`` when given).
        """
        from crident._figures import finish, panels

        r = self.step_responses(size, T, N)
        fig, axes, own = panels("axes", axes, 2, 2, figsize=(9, 6), path=path,
                                what="y_i after a step in u_j at [i, j]", sharex=True)
        for i in range(2):
            for j in range(2):
                ax = axes[i, j]
                ax.plot(r["t"], r[f"u{j + 1}+"][:, i], label=f"+{size:g}")
                ax.plot(r["t"], r[f"u{j + 1}-"][:, i], label=f"-{size:g}")
                ax.plot(r["t"], r["linear"][j, :, i], "k--", lw=0.8, label="linear (+)")
                ax.plot(r["t"], -r["linear"][j, :, i], "k:", lw=0.8, label="linear (-)")
                ax.set_title(f"{self.output_names[i].split()[0]} after a step in {self.input_names[j].split()[0]}")
                ax.grid(True, alpha=0.3)
                if i == 1:
                    ax.set_xlabel("t (min)")
                if j == 0:
                    ax.set_ylabel(f"y{i + 1} ({self.output_names[i].split('(')[1].rstrip(')')})")
        axes[0, 0].legend(fontsize=7)
        if own:
            fig.suptitle("Weischedel-McAvoy column (this model): step responses (Figure 37)")
        return finish(fig, own, path, dpi=110)


@functools.lru_cache(maxsize=8)
def _linearize(x: Sequence[float], u: Sequence[float], par: Sequence[float]) -> Linearization:
    fs = _functions()
    xs = ca.SX.sym("x", NX)
    us = ca.SX.sym("u", 2)
    f = fs["f"](xs, us, ca.DM(par))
    T_r = fs["info"](xs, us, ca.DM(par))[0]
    yv = ca.vertcat(T_r[C.OUTPUT_TRAYS[0]], T_r[C.OUTPUT_TRAYS[1]])
    J = ca.Function("column_jac", [xs, us], [ca.jacobian(f, xs), ca.jacobian(f, us), ca.jacobian(yv, xs)])
    A, B, Cm = (np.asarray(v, dtype=float) for v in J(np.asarray(x), np.asarray(u)))
    K = -Cm @ np.linalg.solve(A, B)
    U, s, Vt = np.linalg.svd(K)
    ev = np.linalg.eigvals(A)
    tau = np.sort(-1.0 / ev.real)[::-1]
    for arr in (A, B, Cm, K, s, U, Vt, tau):  # shared through the cache: read-only
        arr.flags.writeable = False
    return Linearization(A=A, B=B, C=Cm, gain=K, singular_values=s, U=U, Vt=Vt,
                         condition_number=float(s[0] / s[-1]), time_constants=tau)


@functools.lru_cache(maxsize=1)
def weischedel_mcavoy() -> DistillationColumn:
    """The calibrated column with the default tolerances (built once and shared; it holds no run state)."""
    return DistillationColumn()
