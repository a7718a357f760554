"""One cycle's analysis: the response and its bound, the fitted model, its controller, RS and loopshaping bounds.

:func:`analyse` chains the library (no computation of its own beyond the per-line products):

1. the response and its bound on the stage's record so far (``skip_cycles`` dropped):
   :func:`crident.robust.etfe_bounds` (``method="etfe"``), or :func:`crident.robust.spa_bounds`
   (``method="spa"``: a Hamming-window spectral analysis of each kept cycle with ``lags`` lags and the spread
   bound of (4.39), corrected form, on the lines the design excites: the lag window smooths across the lines,
   so every element is estimated on every line, also the correlated lines of a modified zippered design that
   the ETFE cannot resolve).  An ETFE bound that estimates some element only on its own lines (a zippered
   design) is made full by :func:`crident.robust.interpolate_bounds` (no extrapolation: lines outside an
   element's span are not analysed and fail the rule);
2. the model: :class:`crident.estimation.ARX` on the kept cycles, or :func:`crident.estimation.crpe_fit`
   (unweighted, or weighted with the session's controller redesigned on each iterate);
3. the controller on the model: :class:`crident.control.MPC` (``Uwt`` times the stage's scale, unconstrained,
   as a linear controller) or :func:`crident.control.pi_controller` (2.132);
4. on the full lines: the nominal loops of the data ``P~`` and of the model ``P^``
   (:func:`crident.robust.loop_lines`), the small gain ``rho(E_m H^)``, ``E_m = (P~ - P^) P^-1``, the
   structured RS test :func:`crident.robust.structured_rs` on ``P~`` with the element radii, and
   :func:`crident.robust.loopshaping_bounds` on the model (``c_S^``, ``c_H^`` with the model error).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crident.errors import InputError

__all__ = ["CycleAnalysis", "analyse", "design_controller", "design_lines", "fit_model", "steady_state_gain"]

_COND_MAX = 1e12


@dataclass
class CycleAnalysis:
    """The analysis after one cycle (per-line arrays over the analysed lines).

    Attributes
    ----------
    band : ndarray of int
        The DFT bins the stage's ETFE estimates (the band of the design).
    lines : ndarray of int
        The bins analysed (a full matrix on each), a subset of ``band``.
    frequencies : ndarray of float
        Frequencies of ``lines``, rad/min.
    bound : UncertaintyBound
        The ETFE or SPA bound on ``band`` (as estimated, before interpolation).
    full_bound : UncertaintyBound
        The bound on ``lines`` (full matrices, interpolated where needed).
    model : Any
        The fitted model (``plants.ARXModel`` or ``plants.MFD``).
    controller : Any
        The controller designed on ``model`` (a ``LinearController``).
    P_model : ndarray of complex, shape (lines, p, m)
        The model's response on ``lines``.
    rho : ndarray of float
        ``rho(E_m H^)`` per line (``nan`` where ``P^`` is singular).
    rs_upper, rs_lower : ndarray of float
        Bounds of ``mu`` of the structured RS test per line.
    loopshaping : LoopshapingBounds
        ``c_S^``, ``c_H^`` per line with their status.
    sigma_S, sigma_H : ndarray of float
        ``sigma_max`` of the model loop's ``S^`` and ``H^`` per line.
    cycles : int
        Cycles kept for the analysis.
    """

    band: np.ndarray
    lines: np.ndarray
    frequencies: np.ndarray
    bound: Any
    full_bound: Any
    model: Any
    controller: Any
    P_model: np.ndarray
    rho: np.ndarray
    rs_upper: np.ndarray
    rs_lower: np.ndarray
    loopshaping: Any
    sigma_S: np.ndarray
    sigma_H: np.ndarray
    S_model: np.ndarray
    H_model: np.ndarray
    cycles: int

    def criteria(self) -> dict[str, Any]:
        """The per-line arrays :func:`crident.monitoring.decide` reads."""
        lb = self.loopshaping
        return {"band": self.band, "lines": self.lines, "rho": self.rho, "rs_upper": self.rs_upper,
                "c_S": lb.c["S"], "status_S": lb.status["S"], "sigma_S": self.sigma_S,
                "c_H": lb.c["H"], "status_H": lb.status["H"], "sigma_H": self.sigma_H}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready numbers (NaN as null through :mod:`crident.io`): per-line arrays, the bound, the
        loopshaping bounds, the model's gain and the controller's poles."""
        lb = self.loopshaping
        gain = None
        if hasattr(self.model, "gain"):
            try:
                gain = np.asarray(self.model.gain(), dtype=float)
            except (InputError, np.linalg.LinAlgError, ValueError, ZeroDivisionError):
                gain = None
        return {
            "cycles": int(self.cycles),
            "band": self.band.tolist(),
            "lines": self.lines.tolist(),
            "frequencies": self.frequencies,
            "rho": self.rho,
            "rs_upper": self.rs_upper,
            "rs_lower": self.rs_lower,
            "sigma_S": self.sigma_S,
            "sigma_H": self.sigma_H,
            "c_S": lb.c["S"],
            "c_H": lb.c["H"],
            "status_S": list(lb.status["S"]),
            "status_H": list(lb.status["H"]),
            "P_model": {"real": self.P_model.real, "imag": self.P_model.imag},
            "model_gain": gain,
            "sigma_min_gain": (None if gain is None or gain.ndim != 2
                               else float(np.linalg.svd(gain, compute_uv=False)[-1])),
            "loopshaping": lb.to_dict(),
            "bound": self.bound.to_dict(),
            "full_bound": {"lines": self.full_bound.estimate.indices.tolist(), "radius": self.full_bound.radius,
                           "joint": self.full_bound.joint},
        }

    def __repr__(self) -> str:
        rho = self.rho[np.isfinite(self.rho)]
        top = f"{rho.max():.4g}" if rho.size else "nan"
        return (f"CycleAnalysis(cycles={self.cycles}, band={self.band.size} bins, lines={self.lines.size}, "
                f"model={type(self.model).__name__}, max rho={top})")

    def _repr_html_(self) -> str:
        """The notebook view: the cycles, the band and the analysed lines, the model and the controller, the
        largest ``rho(E_m H^)`` and RS ``mu`` with how many lines reach 1, the loopshaping bounds' availability;
        then the per-line numbers on up to ten lines (the first and last five)."""
        from crident import _html as h

        def top(v: np.ndarray) -> float | None:
            f = v[np.isfinite(v)]
            return float(f.max()) if f.size else None

        def reach(v: np.ndarray) -> str:
            with np.errstate(invalid="ignore"):
                return f"{int((v >= 1.0).sum())} of {v.size}"

        lb = self.loopshaping
        info = [("cycles kept", self.cycles), ("band (DFT bins)", self.band.size), ("lines analysed", self.lines.size),
                ("model", type(self.model).__name__), ("controller", type(self.controller).__name__),
                ("largest rho(E_m H^)", top(self.rho)), ("lines with rho >= 1", reach(self.rho)),
                ("largest RS mu (upper)", top(self.rs_upper)), ("lines with RS mu >= 1", reach(self.rs_upper))]
        for k in lb.which:
            info.append((f"c_{k} available", f"{int(lb.mask(k).sum())} of {lb.status[k].size}"))
        cols = ["bin", "w (rad/min)", "rho", "RS mu", "sigma_S", "c_S", "status_S", "sigma_H", "c_H", "status_H"]
        rows = []
        for i in h.head_tail(self.lines.size):
            if i is None:
                rows.append(["...", *([""] * (len(cols) - 1))])
                continue
            rows.append([int(self.lines[i]), float(self.frequencies[i]), float(self.rho[i]), float(self.rs_upper[i]),
                         float(self.sigma_S[i]), float(lb.c["S"][i]), str(lb.status["S"][i]),
                         float(self.sigma_H[i]), float(lb.c["H"][i]), str(lb.status["H"][i])])
        return h.fragment(f"crident CycleAnalysis ({self.cycles} cycles)", h.fields(info),
                          h.section("Lines", h.table(cols, rows)))

    def plot(self, folder: str | Path, title: str = "") -> list[Path]:
        """Write the cycle's figures into ``folder``: ``loopshaping.png`` (``sigma_max`` of ``S^``/``H^`` against
        ``c_S``/``c_H`` with the availability of each line), ``etfe.png`` (the ETFE with its circles and the
        model) and ``robustness.png`` (small gain and RS per line); returns the paths."""
        from crident.monitoring.plots import plot_etfe, plot_robustness

        folder = Path(folder)
        out = [folder / "loopshaping.png", folder / "etfe.png", folder / "robustness.png"]
        self.loopshaping.plot(out[0], sigma={"S": self.sigma_S, "H": self.sigma_H}, title=title)
        plot_etfe(self, out[1], title=title)
        plot_robustness(self, out[2], title=title)
        return out


def design_controller(model: Any, spec: Any, T: float, uwt_scale: float = 1.0) -> Any:
    """The controller of the session's :class:`~crident.monitoring.spec.ControllerSpec` on ``model``.

    Returns
    -------
    LinearController
        The unconstrained MPC (``Uwt * uwt_scale``) as a linear controller, or the (2.132) PI.
    """
    from crident.systems import to_discrete

    ss = to_discrete(model, T)
    p, m = ss.outputs, ss.inputs
    if spec.kind == "mpc":
        from crident.control import MPC

        Ywt = np.broadcast_to(np.asarray(spec.Ywt, float), (p,)) if len(spec.Ywt) in (1, p) else None
        Uwt = np.broadcast_to(np.asarray(spec.Uwt, float), (m,)) if len(spec.Uwt) in (1, m) else None
        if Ywt is None or Uwt is None:
            raise InputError(f"controller: Ywt needs 1 or {p} values and Uwt 1 or {m} (the plant has {p} outputs "
                             f"and {m} inputs), got {len(spec.Ywt)} and {len(spec.Uwt)}")
        mpc = MPC(model, T, PH=spec.PH, MH=spec.MH, Ywt=Ywt.copy(), Uwt=Uwt * float(uwt_scale))
        return mpc.as_linear_controller()
    from crident.control import pi_controller

    tau = spec.tau[0] if len(spec.tau) == 1 else np.asarray(spec.tau)
    gain = model if hasattr(model, "gain") else steady_state_gain(ss)
    return pi_controller(gain, lam=spec.lam, tau=tau, T=T)


def steady_state_gain(ss: Any) -> np.ndarray:
    """``C (I - A)^-1 B + D`` of a discrete state space, shape ``(p, m)``."""
    n = ss.A.shape[0]
    return ss.C @ np.linalg.solve(np.eye(n) - ss.A, ss.B) + ss.D if n else np.asarray(ss.D, dtype=float)


def fit_model(record: Any, bound: Any, spec: Any, controller_of: Any) -> Any:
    """The model of the session's :class:`~crident.monitoring.spec.FitSpec`: an ARX on the record's kept cycles
    (``record`` already without the skipped ones) or an MFD on the ETFE ``bound.estimate``."""
    if spec.kind == "arx":
        from crident.estimation import ARX

        na, nb, nk = spec.order
        return ARX(na, nb, nk).fit(record).model_
    from crident.estimation import crpe_fit

    a, b, d = spec.orders
    frf = bound.estimate
    if spec.weighted:
        res = crpe_fit(frf, a, b, d, controller=controller_of, spectrum=np.ones(frf.shape[1]))
    else:
        res = crpe_fit(frf, a, b, d)
    if res.model is None:
        raise InputError(f"fit: the MFD fit failed ({res.status})")
    return res.model


def _inv_lines(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cond = np.linalg.cond(P)
    ok = np.isfinite(cond) & (cond <= _COND_MAX)
    inv = np.zeros_like(P)
    if ok.any():
        inv[ok] = np.linalg.inv(P[ok])
    return inv, ok


def design_lines(record: Any, skip: int, layout: Any = None) -> np.ndarray:
    """The DFT bins a stage's design excites: the layout's lines, checked against the data (an input without power
    on a line its layout assigns to it is refused), or without a layout every line some input has power on.

    Parameters
    ----------
    record : crident.record.ExperimentRecord
        The stage's cycles so far (``period`` = the stage's ``Ns``).
    skip : int
        Leading cycles left out.
    layout : crident.signals.layout.Layout or None
        The stage's design layout.

    Returns
    -------
    ndarray of int
        Bins ``1 <= k < Ns/2``, ascending.
    """
    from crident.frequency.data import as_records, cycle_spectra
    from crident.frequency.etfe import checked_excitation, select_lines

    Ns = int(record.period)
    U, _ = cycle_spectra(as_records(record.u, record.y), Ns, skip)
    return select_lines(checked_excitation(U, layout), Ns)


def analyse(record: Any, *, skip: int, layout: Any, level: float, fit: Any, controller: Any, T: float,
            uwt_scale: float, weight: Any, seed: int = 0, method: str = "etfe",
            lags: int | None = None, form: str = "corrected") -> CycleAnalysis:
    """Analyse the stage's record so far (see the module notes).

    Parameters
    ----------
    record : crident.record.ExperimentRecord
        The stage's cycles so far (``period`` = the stage's ``Ns``).
    skip : int
        Leading cycles left out.
    layout : crident.signals.layout.Layout or None
        The stage's design layout (which input excites which line); ``None``: the data decide.
    level : float
        Confidence level of the bounds.
    fit, controller : FitSpec, ControllerSpec
        The session's model fit and controller.
    T : float
        Sampling time, min.
    uwt_scale : float
        The stage's factor on ``Uwt``.
    weight : crident.robust.Weight
        The performance weight on ``S``.
    seed : int
        Seed of the ``mu`` lower bound's starts.
    method : {"etfe", "spa"}
        The response estimator (module notes).
    lags : int, optional
        The lag window width of ``"spa"``, ``1 <= lags < Ns`` (required with it).
    form : {"corrected", "literal"}
        The spread bound of ``"spa"`` (:func:`crident.robust.spa_bounds`).

    Raises
    ------
    InputError
        Too few kept cycles, no line with a full matrix, a fit or controller design that fails, an unknown
        ``method`` or a bad ``lags``.
    """
    from crident.errors import require_choice, require_int
    from crident.robust import (
        etfe_bounds,
        interpolate_bounds,
        loop_lines,
        loopshaping_bounds,
        spa_bounds,
        structured_rs,
    )

    Ns = int(record.period)
    method = require_choice("method", method, ("etfe", "spa"))
    if method == "spa":
        lags = require_int("lags", lags, 1, Ns - 1, what="a lag window width below one cycle (Ns samples)")
        bound = spa_bounds(record.u, record.y, Ns, lags, T, level=level, skip_cycles=skip,
                           lines=design_lines(record, skip, layout), form=form)
    else:
        bound = etfe_bounds(record.u, record.y, Ns, T, level=level, skip_cycles=skip, layout=layout)
    band = bound.estimate.indices.astype(np.int64)
    full = bound if bool(np.all(bound.full)) else interpolate_bounds(bound)
    full = full.subset(full.full)
    if full.radius.shape[0] == 0:
        raise InputError("analysis: no line of the band carries a full response matrix (every element estimated "
                         "or interpolated); run more cycles or a design that excites every input")
    kept = record.cycles(skip)
    model = fit_model(kept, bound, fit, lambda m: design_controller(m, controller, T, uwt_scale))
    C = design_controller(model, controller, T, uwt_scale)
    est = full.estimate
    lines = est.indices.astype(np.int64)
    Ph = np.asarray(model.line_response(lines, est.Ns, est.T), dtype=complex)
    loop_d = loop_lines(est, C)
    loop_m = loop_lines(Ph, loop_d.C, est.frequencies)
    inv, ok = _inv_lines(Ph)
    Em = (est.response - Ph) @ inv
    rho = np.full(lines.size, np.nan)
    if ok.any():
        rho[ok] = np.max(np.abs(np.linalg.eigvals(Em[ok] @ loop_m.H[ok])), axis=1)
    rs = structured_rs(loop_d, full, seed=seed)
    wp = weight.on_lines(lines, est.Ns, est.T)
    lb = loopshaping_bounds(est, full.radius, wp, which=("S", "H"), model=Ph)
    sS = np.linalg.norm(loop_m.S, 2, axis=(1, 2))
    sH = np.linalg.norm(loop_m.H, 2, axis=(1, 2))
    return CycleAnalysis(band=band, lines=lines, frequencies=np.asarray(est.frequencies, float), bound=bound,
                         full_bound=full, model=model, controller=C, P_model=Ph, rho=rho,
                         rs_upper=np.asarray(rs.upper, float), rs_lower=np.asarray(rs.lower, float), loopshaping=lb,
                         sigma_S=sS, sigma_H=sH, S_model=loop_m.S, H_model=loop_m.H,
                         cycles=int(bound.cycles))
