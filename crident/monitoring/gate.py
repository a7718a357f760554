"""The closed-loop safety gate: before a closed-loop stage runs, check its controller against what the data know.

A closed-loop test closes a loop around the running plant, so the session checks the controller first, without
the true plant (which a real test does not have), on the last analysed cycle of the stage before:

* ``nominal``: the loop of the fitted model ``P^`` and the controller is stable (the eigenvalues of the
  interconnection, :func:`crident.systems.interconnect`);
* ``small_gain``: ``rho(E_m H^) < 1`` on every line of the band, with ``E_m = (P~ - P^) P^-1`` the relative
  error of the model against the nonparametric estimate ``P~`` and ``H^ = P^ C (I + P^ C)^-1`` the model loop's
  complementary sensitivity (``C`` the controller's feedback part).  Since ``det(I + P C) = det(I + P^ C)
  det(I + t E_m H^)`` on the path ``P = P^ + t (P~ - P^)``, ``0 <= t <= 1``, the condition keeps the return
  difference away from zero on that path: the generalized Nyquist criterion on the data (with the same unstable
  poles in ``P^`` and the plant, and the condition at every frequency, it proves the loop stable).  It is the
  thesis' own reading of Stage 2 (Section 7.2: the small-gain condition of the weighted model "possibly producing
  a much more nominally stable model").  A band line that was not analysed fails.

The check is on the band's lines only, where the data are: outside the band the data say nothing, so a loop fast
enough to reach beyond the band is judged only by the band's lines (a necessary, not a sufficient, check there).

If the check fails, :func:`gate_controller` either refuses (``mode = "refuse"``) or detunes by the stated rule
(``mode = "detune"``): the MPC's ``Uwt`` scale times ``factor``, at most ``steps`` times, until the check passes (a
departure from the printed tuning, recorded with every step); a controller the session cannot retune (a design's
own controller, a PI) is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crident.errors import InputError, require_choice, require_finite, require_int

__all__ = ["GATE_MODES", "GateCheck", "GateResult", "check_loop", "feedback_lines", "gate_controller"]

GATE_MODES = ("off", "refuse", "detune")
"""What the session does with a closed-loop stage's controller: no check; check and refuse (halt) on a failure;
check and detune the MPC by the stated rule, refusing when no step passes."""

_COND_MAX = 1e12


@dataclass(frozen=True)
class GateCheck:
    """One controller checked against the data.

    Attributes
    ----------
    uwt_scale : float or None
        The MPC's ``Uwt`` scale of this controller (``None``: not an MPC the session designed).
    nominal_stable : bool
        The loop of the fitted model and the controller is stable.
    nominal_radius : float
        Its largest closed-loop pole modulus.
    max_rho : float or None
        The largest ``rho(E_m H^)`` over the analysed lines (``None``: no line could be evaluated).
    failed_lines : list of int
        The band's DFT bins where ``rho(E_m H^) >= 1``, ``P^`` is singular, or no full estimate exists.
    band_lines : int
        Lines of the band.
    """

    uwt_scale: float | None
    nominal_stable: bool
    nominal_radius: float
    max_rho: float | None
    failed_lines: list[int]
    band_lines: int

    @property
    def failed(self) -> dict[str, list[int]]:
        """The failed criteria (``nominal``: no lines; ``small_gain``: its lines)."""
        out: dict[str, list[int]] = {}
        if not self.nominal_stable:
            out["nominal"] = []
        if self.failed_lines or self.band_lines == 0:
            out["small_gain"] = list(self.failed_lines)
        return out

    @property
    def passed(self) -> bool:
        """Both criteria hold."""
        return not self.failed

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields, with ``passed`` and ``failed``."""
        return {"uwt_scale": self.uwt_scale, "nominal_stable": self.nominal_stable,
                "nominal_radius": self.nominal_radius, "max_rho": self.max_rho,
                "failed_lines": list(self.failed_lines), "band_lines": self.band_lines, "passed": self.passed,
                "failed": self.failed}


@dataclass(frozen=True)
class GateResult:
    """The gate's decision on a closed-loop stage's controller.

    Attributes
    ----------
    mode : str
        One of :data:`GATE_MODES`.
    action : {"off", "pass", "detuned", "refused"}
        ``pass``: the controller as tuned passes; ``detuned``: a detuned one passes (``uwt_scale`` differs from
        ``printed_uwt_scale``); ``refused``: no controller passed (or the mode refuses).
    printed_uwt_scale : float or None
        The stage's ``uwt_scale`` (the printed tuning).
    uwt_scale : float or None
        The scale of the controller the stage runs (``None`` when refused or not an MPC).
    checks : list of GateCheck
        Every controller checked, the printed one first.
    reason : str
        One sentence.
    factor, steps : float, int
        The detuning rule.
    """

    mode: str
    action: str
    printed_uwt_scale: float | None
    uwt_scale: float | None
    checks: list[GateCheck] = field(default_factory=list)
    reason: str = ""
    factor: float = 2.0
    steps: int = 6

    @property
    def passed(self) -> bool:
        """The stage may run (``off``, ``pass`` or ``detuned``)."""
        return self.action != "refused"

    @property
    def failed(self) -> dict[str, list[int]]:
        """The failed criteria of the last check (empty when the stage may run)."""
        return {} if self.passed or not self.checks else self.checks[-1].failed

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (every check)."""
        return {"mode": self.mode, "action": self.action, "passed": self.passed,
                "printed_uwt_scale": self.printed_uwt_scale, "uwt_scale": self.uwt_scale,
                "departure": self.action == "detuned", "factor": self.factor, "steps": self.steps,
                "reason": self.reason, "checks": [c.to_dict() for c in self.checks]}


def feedback_lines(controller: Any, indices: Any, Ns: int, T: float, p: int) -> np.ndarray:
    """The feedback part ``C`` (``u = ... - C y``) of a controller on DFT lines, shape ``(lines, m, p)``.

    Parameters
    ----------
    controller : object
        Anything :func:`crident.systems.to_discrete` takes: 2-DOF with inputs ``[r; y]`` (``2p``, ``u = K_r r +
        K_y y``, so ``C = -K_y``) or an error feedback with ``p`` inputs (``u = K (r - y)``, ``C = K``).
    indices : array_like of int
        DFT bins.
    Ns : int
        Samples per period.
    T : float
        Sampling time, min.
    p : int
        Plant outputs.
    """
    from crident.systems import to_discrete

    K = to_discrete(controller, T)
    z = np.exp(2j * np.pi * np.asarray(indices, dtype=float) / int(Ns))
    G = np.asarray(K(z), dtype=complex).reshape(z.size, K.outputs, K.inputs)
    if K.inputs == p:
        return G
    if K.inputs == 2 * p:
        return -G[:, :, p:]
    raise InputError(f"controller: takes {K.inputs} inputs; the plant has p = {p} outputs (needs 2p inputs [r; y], "
                     "or p for an error feedback)")


def check_loop(model: Any, controller: Any, estimate: Any, *, T: float, band: Any = None,
               uwt_scale: float | None = None) -> GateCheck:
    """Check one controller against a fitted model and the data's response estimate (module notes).

    Parameters
    ----------
    model : object
        The fitted model (anything :func:`crident.systems.to_discrete` takes), ``p`` outputs, ``m`` inputs.
    controller : object
        The controller (see :func:`feedback_lines`).
    estimate : crident.frequency.FrequencyResponse
        The nonparametric estimate ``P~`` on its lines (elements not defined make a line fail).
    T : float
        Sampling time, min.
    band : array_like of int, optional
        The band's DFT bins (default the estimate's lines); bins without an estimate fail ``small_gain``.
    uwt_scale : float, optional
        Recorded with the check.

    Returns
    -------
    GateCheck
    """
    from crident.systems import interconnect, to_discrete

    T = require_finite("T", T, positive=True)
    P = to_discrete(model, T)
    p, m = P.outputs, P.inputs
    cl = interconnect(P, controller, T=T)
    lines = np.asarray(estimate.indices, dtype=np.int64).reshape(-1)
    band_v = lines if band is None else np.asarray(band, dtype=np.int64).reshape(-1)
    R = np.asarray(estimate.response, dtype=complex)
    if R.shape[1:] != (p, m):
        raise InputError(f"estimate: the response is {R.shape[1]}x{R.shape[2]}; the model is {p}x{m}")
    full = np.all(np.isfinite(R), axis=(1, 2))
    if getattr(estimate, "defined", None) is not None:
        full &= np.all(np.asarray(estimate.defined, dtype=bool), axis=(1, 2))
    rho = np.full(lines.size, np.nan)
    if full.any():
        z = np.exp(2j * np.pi * lines[full] / int(estimate.Ns))
        Ph = np.asarray(P(z), dtype=complex).reshape(z.size, p, m)
        C = feedback_lines(controller, lines[full], int(estimate.Ns), T, p)
        cond = np.linalg.cond(Ph)
        ok = np.isfinite(cond) & (cond <= _COND_MAX)
        if p == m and ok.any():
            L = Ph[ok] @ C[ok]
            H = L @ np.linalg.inv(np.eye(p) + L)
            Em = (R[full][ok] - Ph[ok]) @ np.linalg.inv(Ph[ok])
            r = np.full(z.size, np.nan)
            r[ok] = np.max(np.abs(np.linalg.eigvals(Em @ H)), axis=1)
            rho[full] = r
    with np.errstate(invalid="ignore"):
        bad = lines[~(rho < 1.0)]
    failed = np.union1d(bad, np.setdiff1d(band_v, lines)).astype(int).tolist()
    finite = rho[np.isfinite(rho)]
    return GateCheck(uwt_scale=None if uwt_scale is None else float(uwt_scale), nominal_stable=bool(cl.stable),
                     nominal_radius=float(cl.spectral_radius), max_rho=float(finite.max()) if finite.size else None,
                     failed_lines=failed, band_lines=int(band_v.size))


def gate_controller(model: Any, estimate: Any, *, T: float, mode: str = "detune", controller: Any = None,
                    controller_spec: Any = None, uwt_scale: float = 1.0, factor: float = 2.0, steps: int = 6,
                    band: Any = None) -> tuple[GateResult, Any]:
    """The gate on a closed-loop stage's controller (module notes).

    Parameters
    ----------
    model : object
        The fitted model of the last analysed cycle.
    estimate : crident.frequency.FrequencyResponse
        That cycle's nonparametric estimate ``P~``.
    T : float
        Sampling time, min.
    mode : {"off", "refuse", "detune"}
        See :data:`GATE_MODES`.
    controller : object, optional
        A fixed controller (a design's own): checked, never detuned.
    controller_spec : ControllerSpec, optional
        The session's controller, designed on ``model`` (:func:`crident.monitoring.design_controller`) when
        ``controller`` is not given; an MPC can be detuned.
    uwt_scale : float
        The stage's (printed) ``Uwt`` scale, ``> 0``.
    factor : float
        The detuning step: ``Uwt`` scale times ``factor``, ``> 1``.
    steps : int
        At most this many detuning steps, ``>= 0``.
    band : array_like of int, optional
        The band's DFT bins (see :func:`check_loop`).

    Returns
    -------
    (GateResult, controller or None)
        The decision and the controller the stage runs (``None`` when refused).
    """
    from crident.monitoring.analysis import design_controller

    mode = require_choice("mode", mode, GATE_MODES)
    uwt_scale = require_finite("uwt_scale", uwt_scale, positive=True)
    factor = require_finite("factor", factor, positive=True)
    if factor <= 1.0:
        raise InputError(f"factor must be > 1 (the Uwt scale grows by it at each detuning step), got {factor}")
    steps = require_int("steps", steps, 0)
    if controller is None and controller_spec is None:
        raise InputError("give the controller or the controller_spec to design it on the model")
    tunable = controller is None and getattr(controller_spec, "kind", None) == "mpc"
    printed = uwt_scale if controller is None else None
    K0 = controller if controller is not None else design_controller(model, controller_spec, T, uwt_scale)
    kw = {"mode": mode, "factor": factor, "steps": steps, "printed_uwt_scale": printed}
    if mode == "off":
        return GateResult(action="off", uwt_scale=printed, reason="the gate is off", **kw), K0
    checks = [check_loop(model, K0, estimate, T=T, band=band, uwt_scale=printed)]
    if checks[0].passed:
        return GateResult(action="pass", uwt_scale=printed, checks=checks,
                          reason="the controller as tuned passes: nominally stable on the fit, rho(E_m H^) < 1 on "
                                 "every band line", **kw), K0

    def why(c: GateCheck) -> str:
        return ", ".join(f"{k} ({len(v)} lines)" if v else k for k, v in c.failed.items())

    if mode == "refuse" or not tunable or steps == 0:
        what = ("the mode refuses" if mode == "refuse" else
                "no detuning step is allowed" if steps == 0 else "the controller cannot be retuned (not the "
                "session's MPC)")
        return GateResult(action="refused", uwt_scale=None, checks=checks,
                          reason=f"the controller fails {why(checks[0])}; {what}", **kw), None
    scale = uwt_scale
    for _ in range(steps):
        scale *= factor
        K = design_controller(model, controller_spec, T, scale)
        checks.append(check_loop(model, K, estimate, T=T, band=band, uwt_scale=scale))
        if checks[-1].passed:
            return GateResult(action="detuned", uwt_scale=scale, checks=checks,
                              reason=f"the printed tuning (Uwt scale {uwt_scale:g}) fails {why(checks[0])}; "
                                     f"detuned to Uwt scale {scale:g} ({len(checks) - 1} step(s) of x{factor:g}), "
                                     "a departure from the printed tuning", **kw), K
    return GateResult(action="refused", uwt_scale=None, checks=checks,
                      reason=f"the controller fails {why(checks[0])}, and still {why(checks[-1])} after {steps} "
                             f"detuning step(s) of x{factor:g} (Uwt scale {scale:g})", **kw), None
