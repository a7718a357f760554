"""Closed-loop time simulation of a discrete plant under any controller with ``reset()`` and ``step(r, y)``.

Loop, per sample ``k`` (plant strictly proper, ``y_k`` depends on the state only)::

    y_k      = C_p x_k + d_y[k]                 true output
    ym_k     = y_k + v[k]                        measurement (noise v)
    u_k      = controller.step(r[k], ym_k)       control
    x_{k+1}  = A_p x_k + B_p (u_k + d_u[k])      the plant sees the control plus the input disturbance

For a :class:`~crident.formulations.controllers.LinearController` the closed-loop poles (eigenvalues of the
interconnection :func:`crident.systems.interconnect`) are computed first: a loop with a pole of modulus >= 1 is
not simulated and is reported (``LoopResult.stable`` False, with the poles) or raised (:class:`UnstableLoop`).
For any other controller (e.g. a constrained MPC) the run stops as soon as the plant state or the control
leaves a bound, reported as unstable with the sample where it stopped.

Nonlinear plants (:class:`NonlinearPlant`).  A plant that is stepped rather than realised as a state space
(e.g. :class:`crident.plants.DistillationColumn`, integrated by CVODES under ZOH) gives ``shape -> (p, m)``,
``initial_state() -> x0``, ``advance(x, u, T) -> x_next`` (the state after ``u`` held over one sample) and
``output(x) -> y`` (``p`` numbers, strictly proper).  The loop is then::

    y_k      = output(x_k) + d_y[k]
    u_k      = controller.step(r[k], y_k + v[k])
    x_{k+1}  = advance(x_k, u_k + d_u[k], T)

No poles exist: the run stops at the bound on ``|u|`` and ``|y|`` (the state of a nonlinear plant is in its own
absolute units), or when ``advance`` raises (an integrator failure, a flow driven non-positive), reported as
unstable with the sample and the plant's message.  :class:`StateSpaceStepper` wraps any linear plant (anything
:func:`crident.systems.to_discrete` takes) in this protocol (same numbers as the linear path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from crident.errors import InputError, SolveFailed, require_finite, require_int
from crident.formulations.controllers import LinearController
from crident.systems import POLE_TOL, interconnect, to_discrete

__all__ = ["LoopResult", "NonlinearPlant", "StateSpaceStepper", "UnstableLoop", "as_controller", "is_nonlinear_plant",
           "simulate_loop"]

_POLE_TOL = POLE_TOL
"""A closed-loop pole with ``|pole| >= 1 - _POLE_TOL`` counts as unstable (:data:`crident.systems.POLE_TOL`)."""


class UnstableLoop(InputError):
    """The loop of this plant and controller is unstable; ``poles`` holds the closed-loop poles."""

    def __init__(self, message: str, poles: np.ndarray) -> None:
        super().__init__(message)
        self.poles = np.asarray(poles)


@runtime_checkable
class NonlinearPlant(Protocol):
    """A plant stepped under zero-order hold (module notes): ``shape``, ``initial_state``, ``advance``, ``output``.

    ``shape`` is ``(p, m)``; ``initial_state()`` the state the loop starts from (any array); ``advance(x, u, T)``
    the state after the input ``u`` ``(m,)`` held for ``T`` minutes from ``x``; ``output(x)`` the ``p`` outputs of
    the state ``x`` (any shape of ``p`` numbers, e.g. ``(1, p)``).
    """

    @property
    def shape(self) -> tuple[int, int]: ...

    def initial_state(self) -> Any: ...

    def advance(self, x: Any, u: np.ndarray, T: float) -> Any: ...

    def output(self, x: Any) -> Any: ...


def is_nonlinear_plant(plant: Any) -> bool:
    """True when ``plant`` follows :class:`NonlinearPlant` (``initial_state``, ``advance`` and ``output`` callable,
    and a ``shape``)."""
    return (all(callable(getattr(plant, a, None)) for a in ("initial_state", "advance", "output"))
            and hasattr(plant, "shape"))


class StateSpaceStepper:
    """A linear plant (anything :func:`crident.systems.to_discrete` takes, strictly proper) in the
    :class:`NonlinearPlant` protocol, sampled at ``T``: ``advance(x, u, T) = A x + B u``, ``output(x) = C x``.

    Parameters
    ----------
    plant : object
        A :class:`~crident.plants.LinearPlant`, a discrete model or an ``(A, B, C, D)`` tuple.
    T : float
        Sampling time (min), ``> 0``; ``advance`` refuses another ``T``.
    x0 : array_like, shape (n,), optional
        The initial state (default zero).
    """

    def __init__(self, plant: Any, T: float, x0: Any = None) -> None:
        self.T = require_finite("T", T, positive=True)
        self.A, self.B, self.C = _plant_ss(plant, self.T)
        n = self.A.shape[0]
        self.x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
        if self.x0.shape != (n,) or not np.all(np.isfinite(self.x0)):
            raise InputError(f"x0 must be a finite state of shape ({n},), got shape {np.shape(x0)}")
        self.name = f"{getattr(plant, 'name', 'plant') or 'plant'} (stepped)"

    @property
    def shape(self) -> tuple[int, int]:
        """``(p, m)``."""
        return self.C.shape[0], self.B.shape[1]

    def initial_state(self) -> np.ndarray:
        """The initial state (a copy), ``(n,)``."""
        return self.x0.copy()

    def advance(self, x: Any, u: Any, T: float) -> np.ndarray:
        """``A x + B u`` (``T`` must be the wrapper's)."""
        if not np.isclose(float(T), self.T, rtol=1e-12, atol=0.0):
            raise InputError(f"T = {T}: this stepper is sampled at T = {self.T}")
        return self.A @ np.asarray(x, dtype=float) + self.B @ np.asarray(u, dtype=float).reshape(-1)

    def output(self, x: Any) -> np.ndarray:
        """``C x``, ``(p,)``."""
        return self.C @ np.asarray(x, dtype=float)


def _plant_ss(plant: Any, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of ``plant`` at ``T`` (:func:`crident.systems.to_discrete`), strictly proper: in this loop the
    measured ``y_k`` may not depend on ``u_k`` (the closed loop of a plant with feedthrough is
    :func:`crident.systems.interconnect`)."""
    ss = to_discrete(plant, require_finite("T", T, positive=True))
    if not ss.strictly_proper:
        raise InputError("plant must be strictly proper (D = 0): the measured y_k may not depend on u_k")
    return ss.A, ss.B, ss.C


def _check_controller(ctrl: LinearController, T: float, p: int, m: int) -> None:
    if not np.isclose(ctrl.T, T, rtol=1e-12, atol=0.0):
        raise InputError(f"controller is sampled at T = {ctrl.T}, the loop at T = {T}")
    if ctrl.p != p or ctrl.m != m:
        raise InputError(f"controller has {ctrl.p} measured outputs and {ctrl.m} controls; the plant has p = {p} "
                         f"outputs and m = {m} inputs")


@dataclass
class LoopResult:
    """A closed-loop run.

    Attributes
    ----------
    T : float
        Sampling time (min).
    t : ndarray, shape (K,)
        Sample times ``k T`` of the simulated samples (``K = N`` unless the run was stopped or not run).
    r : ndarray, shape (N, p)
        Setpoints (all ``N`` requested samples).
    u : ndarray, shape (K, m)
        Controls computed by the controller (the plant receives ``u + d_u``).
    y : ndarray, shape (K, p)
        True outputs (with the output disturbance, without the measurement noise).
    y_meas : ndarray, shape (K, p)
        Measured outputs ``y + v`` (what the controller saw).
    stable : bool
        False when the closed-loop poles are not all inside the unit circle (nothing simulated, ``K = 0``) or a
        non-linear run blew past its bound (``K`` = samples up to the stop).
    poles : ndarray or None
        Closed-loop poles (complex), for a linear controller.
    reason : str
        Why the run is unstable ("" when stable).
    band : float
        Settling band, a fraction of the setpoint step (default 0.02, 2 %).
    info : dict
        Extra facts of the run (``plant_states``).
    d_u : ndarray, shape (N, m), or None
        The input disturbance given (see :attr:`u_plant`).
    """

    T: float
    t: np.ndarray
    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_meas: np.ndarray
    stable: bool
    poles: np.ndarray | None = None
    reason: str = ""
    band: float = 0.02
    info: dict[str, Any] = field(default_factory=dict)
    d_u: np.ndarray | None = None

    @property
    def u_plant(self) -> np.ndarray:
        """What the plant received, ``u + d_u`` (shape (K, m)); ``u`` when there was no input disturbance."""
        return self.u if self.d_u is None else self.u + self.d_u[: self.u.shape[0]]

    # ------------------------------------------------------------------ metrics
    @property
    def complete(self) -> bool:
        """True when every requested sample was simulated."""
        return self.y.shape[0] == self.r.shape[0]

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``r - y`` (true output) on the simulated samples, shape (K, p)."""
        return self.r[: self.y.shape[0]] - self.y

    def _nan(self) -> np.ndarray:
        return np.full(self.r.shape[1], np.nan)

    @property
    def offset(self) -> np.ndarray:
        """Mean of ``r - y`` over the last 10 % of the samples (at least one), per output, shape (p,);
        NaN when the run is unstable or incomplete."""
        if not (self.stable and self.complete) or self.y.shape[0] == 0:
            return self._nan()
        K = self.y.shape[0]
        tail = max(1, math.ceil(0.1 * K))
        return self.error[K - tail:].mean(axis=0)

    @property
    def iae(self) -> np.ndarray:
        """Integral of the absolute error ``sum_k |r_k - y_k| T`` (output units x min), per output, shape (p,)."""
        if not (self.stable and self.complete):
            return self._nan()
        return np.abs(self.error).sum(axis=0) * self.T

    @property
    def step_size(self) -> np.ndarray:
        """The setpoint step each output has to make, ``r[-1] - y[0]`` (the final setpoint less the starting
        output), shape (p,)."""
        if self.y.shape[0] == 0:
            return self._nan()
        return self.r[-1] - self.y[0]

    @property
    def overshoot(self) -> np.ndarray:
        """Peak excursion of ``y`` beyond the final setpoint, in the direction of the step, in % of the step,
        per output (0 when it never passes the setpoint; NaN for an output without a step, ``|step| <= 1e-12
        max(1, |r|)``, or an unstable run)."""
        if not (self.stable and self.complete):
            return self._nan()
        step = self.step_size
        rf = self.r[-1]
        out = self._nan()
        for i in range(step.size):
            if abs(step[i]) > 1e-12 * max(1.0, abs(rf[i])):
                beyond = np.sign(step[i]) * (self.y[:, i] - rf[i])
                out[i] = 100.0 * max(0.0, float(beyond.max())) / abs(step[i])
        return out

    @property
    def settling_time(self) -> np.ndarray:
        """Time (min) from which ``|y - r_final|`` stays within ``band`` times the step, per output; the band of
        an output without a step is ``band`` times the largest step.  NaN when it has not settled by the last
        sample (or no output steps, or the run is unstable)."""
        if not (self.stable and self.complete):
            return self._nan()
        step = np.abs(self.step_size)
        big = step.max() if step.size else 0.0
        out = self._nan()
        if big <= 0:
            return out
        for i in range(step.size):
            tol = self.band * (step[i] if step[i] > 1e-12 * big else big)
            inside = np.abs(self.y[:, i] - self.r[-1, i]) <= tol
            if inside[-1]:
                outside = np.flatnonzero(~inside)
                out[i] = 0.0 if outside.size == 0 else float((outside[-1] + 1) * self.T)
        return out

    @property
    def offset_fraction(self) -> np.ndarray:
        """``|offset|`` as a fraction of the step, ``|offset| / |step_size|`` per output, shape (p,); NaN for an
        output without a step (``|step| <= 1e-12 max(1, |r|)``) or an unstable or incomplete run."""
        off, step = self.offset, self.step_size
        out = self._nan()
        if self.y.shape[0] == 0:
            return out
        for i in range(step.size):
            if abs(step[i]) > 1e-12 * max(1.0, abs(self.r[-1, i])):
                out[i] = abs(off[i]) / abs(step[i])
        return out

    def step_metrics(self, step_samples: int, band: float | None = None) -> list[dict[str, Any]]:
        """Per-step metrics of a setpoint series whose setpoint may change every ``step_samples`` samples.

        Step ``j`` covers samples ``[j s, (j + 1) s)`` (``s = step_samples``); its setpoint change is
        ``delta_r = r[j s] - r[j s - 1]`` (``r[0]`` less zero for the first step: the loop starts at rest).  The
        step's samples are read as a run of their own (a :class:`LoopResult` starting at the step, the output at
        the step as its start), so that for each output with a change (``|delta_r| > 1e-12``):

        * ``settling_time`` (min, from the step): :attr:`settling_time` of the segment with ``band``, NaN when
          it does not settle within the step's samples;
        * ``overshoot_pct``: :attr:`overshoot` of the segment (% of the output's move ``r - y`` at the step);

        and for each output without a change the interaction: ``interaction``, its largest ``|y - r|`` during
        the step (output units), and ``interaction_pct``, that in % of the largest ``|delta_r|`` (None when no
        output changes).  Entries that do not apply are None.

        Parameters
        ----------
        step_samples : int
            Samples per step (``>= 1``); trailing samples that do not fill a step are ignored.
        band : float, optional
            Settling band, a fraction of the step in ``(0, 1)`` (default :attr:`band`).

        Returns
        -------
        list of dict
            One per step of ``r``: ``step`` (index), ``t_start`` (min), ``r`` and ``delta_r`` (lists of ``p``),
            ``completed`` (False when the run stopped before the step's end: nothing else then), and the lists
            of ``p`` ``settling_time``, ``overshoot_pct``, ``interaction``, ``interaction_pct``.
        """
        s = require_int("step_samples", step_samples, 1)
        band = self.band if band is None else require_finite("band", band, positive=True)
        if band >= 1.0:
            raise InputError(f"band must be a fraction of the step in (0, 1), got {band!r}")
        out: list[dict[str, Any]] = []
        K = self.y.shape[0]
        p = self.r.shape[1]
        for j in range(self.r.shape[0] // s):
            a, b = j * s, (j + 1) * s
            r_prev = self.r[a - 1] if a else np.zeros(p)
            step = self.r[a] - r_prev
            row: dict[str, Any] = {"step": j, "t_start": a * self.T, "r": self.r[a].tolist(), "delta_r": step.tolist()}
            if b > K:
                row["completed"] = False
                out.append(row)
                continue
            seg = LoopResult(self.T, self.t[a:b] - self.t[a], self.r[a:b], self.u[a:b], self.y[a:b],
                             self.y_meas[a:b], True, band=band)
            big = float(np.abs(step).max())
            moved = np.abs(step) > 1e-12
            st, ov = seg.settling_time, seg.overshoot
            exc = np.abs(self.y[a:b] - self.r[a:b]).max(axis=0)
            row.update(completed=True,
                       settling_time=[float(st[i]) if moved[i] else None for i in range(p)],
                       overshoot_pct=[float(ov[i]) if moved[i] else None for i in range(p)],
                       interaction=[None if moved[i] else float(exc[i]) for i in range(p)],
                       interaction_pct=[None if moved[i] or big == 0 else float(100 * exc[i] / big)
                                        for i in range(p)])
            out.append(row)
        return out

    def step_summary(self, step_samples: int, band: float | None = None) -> dict[str, float]:
        """Means over the completed steps of :meth:`step_metrics`.

        Returns
        -------
        dict
            ``mean_settling_time`` (min; an output that does not settle within its step counts as the step's
            length ``step_samples T``), ``unsettled`` (how many (step, output) moves did not settle),
            ``mean_overshoot_pct``, ``mean_interaction_pct`` (NaN when there is none) and ``completed_share``
            (completed steps / steps).
        """
        return _summarize_steps(self.step_metrics(step_samples, band), step_samples * self.T)

    def metrics(self) -> dict[str, Any]:
        """``stable``, ``offset``, ``iae``, ``overshoot_pct``, ``settling_time`` (lists per output, NaN as None in
        JSON) and the largest pole modulus."""
        return {"stable": bool(self.stable), "offset": self.offset.tolist(), "iae": self.iae.tolist(),
                "overshoot_pct": self.overshoot.tolist(), "settling_time": self.settling_time.tolist(),
                "max_pole_modulus": None if self.poles is None or self.poles.size == 0
                else float(np.abs(self.poles).max())}

    def to_dict(self, signals: bool = True) -> dict[str, Any]:
        """A JSON-ready dict: the metrics, the poles (``{"re": [...], "im": [...]}``), the reason, ``T`` and
        (``signals=True``) ``t``, ``r``, ``u``, ``y``, ``y_meas`` as nested lists."""
        d: dict[str, Any] = {"T": self.T, **self.metrics(), "reason": self.reason, "samples": int(self.y.shape[0]),
                             "requested_samples": int(self.r.shape[0])}
        d["poles"] = None if self.poles is None else {"re": self.poles.real.tolist(), "im": self.poles.imag.tolist()}
        if signals:
            d.update(t=self.t.tolist(), r=self.r.tolist(), u=self.u.tolist(), y=self.y.tolist(),
                     y_meas=self.y_meas.tolist())
        return d

    def plot(self, path: str | Path | None = None, title: str = "", *, axes: Any = None) -> Any:
        """Per output ``y``, ``y_meas`` and ``r`` against time, then the controls (one panel each).

        Parameters
        ----------
        path : str or path-like, optional
            Write the figure there (PNG, 90 dpi; the suffix names the format); not with ``axes``.
        title : str, optional
            The figure's title (with ``axes`` given: the first panel's), followed by ``UNSTABLE`` and the reason
            for an unstable loop.
        axes : sequence of matplotlib Axes, length p + 1, optional
            Draw into these (one per output, then the controls): no figure is created and no file written.
            Default a new figure.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on (that of ``axes`` when given).
        """
        from crident._figures import finish, panels

        p, m = self.r.shape[1], self.u.shape[1] if self.u.ndim == 2 else 0
        fig, axes, own = panels("axes", axes, p + 1, 1, figsize=(9, 2.4 * (p + 1)), path=path,
                                what="one per output, then the controls", layout="constrained", sharex=True)
        tr = np.arange(self.r.shape[0]) * self.T
        for i in range(p):
            ax = axes[i, 0]
            if self.y_meas.shape[0] and np.any(self.y_meas[:, i] != self.y[:, i]):
                ax.plot(self.t, self.y_meas[:, i], color="0.7", lw=0.7, label=f"y{i + 1} measured")
            ax.plot(self.t, self.y[:, i], lw=1.2, label=f"y{i + 1}")
            ax.step(tr, self.r[:, i], where="post", color="k", ls="--", lw=0.9, label=f"r{i + 1}")
            ax.legend(loc="best", fontsize=8)
        for j in range(m):
            axes[p, 0].step(self.t, self.u[:, j], where="post", lw=1.0, label=f"u{j + 1}")
        if m:
            axes[p, 0].legend(loc="best", fontsize=8)
        axes[p, 0].set_xlabel("time (min)")
        status = "" if self.stable else f" - UNSTABLE: {self.reason}"
        if own:
            fig.suptitle((title + status).strip() or "closed loop", fontsize=10)
        else:
            axes[0, 0].set_title((title + status).strip() or "closed loop", fontsize=10)
        return finish(fig, own, path, dpi=90, tight=False)


def _summarize_steps(steps: list[dict[str, Any]], horizon: float) -> dict[str, float]:
    """Means over the completed ``steps`` of :meth:`LoopResult.step_metrics` (an unsettled move counts as
    ``horizon``)."""
    st, ov, it = [], [], []
    unsettled = 0
    for r in steps:
        if not r.get("completed"):
            continue
        for v, d in zip(r["settling_time"], r["delta_r"], strict=True):
            if abs(d) > 1e-12:
                bad = v is None or not np.isfinite(v)
                unsettled += int(bad)
                st.append(horizon if bad else v)
        ov += [v for v in r["overshoot_pct"] if v is not None]
        it += [v for v in r["interaction_pct"] if v is not None]
    done = sum(1 for r in steps if r.get("completed"))
    return {"mean_settling_time": float(np.mean(st)) if st else float("nan"),
            "unsettled": unsettled,
            "mean_overshoot_pct": float(np.mean(ov)) if ov else float("nan"),
            "mean_interaction_pct": float(np.mean(it)) if it else float("nan"),
            "completed_share": done / max(1, len(steps))}


def _signal(name: str, value: Any, N: int, width: int) -> np.ndarray:
    """``value`` as (N, width): an (N, width) array, or a constant (width,) vector / scalar repeated."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a real array of shape ({N}, {width}) or ({width},)") from exc
    if a.ndim <= 1 and a.size in (1, width):
        a = np.broadcast_to(a.reshape(-1), (N, width))
    elif a.ndim == 1 and width == 1 and a.size == N:
        a = a[:, None]
    if a.shape != (N, width):
        raise InputError(f"{name} must have shape (N={N}, {width}) or ({width},), got {np.shape(value)}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must contain only finite values")
    return np.array(a, dtype=float)


def _noise(noise: Any, N: int, p: int, seed: int | None) -> np.ndarray:
    if noise is None:
        return np.zeros((N, p))
    a = np.asarray(noise, dtype=float)
    if a.ndim == 2:
        return _signal("noise", a, N, p)
    if a.ndim > 1 or a.size not in (1, p):
        raise InputError(f"noise must be samples of shape (N={N}, p={p}) or a std per output (a number or {p} "
                         f"numbers), got shape {a.shape}")
    std = np.broadcast_to(a.reshape(-1), (p,))
    if not np.all(np.isfinite(std)) or np.any(std < 0):
        raise InputError(f"noise std must be finite and >= 0 per output, got {std.tolist()}")
    seed = require_int("seed", seed, 0, optional=True)
    rng = np.random.default_rng(0 if seed is None else seed)
    return rng.standard_normal((N, p)) * std[None, :]


def as_controller(controller: Any) -> Any:
    """``controller`` as an object with ``reset()`` / ``step(r, y)``: a
    :class:`~crident.formulations.controllers.DiscretePI` (anything with ``as_linear_controller()``) or the pair
    ``(DiscretePI, StaticGain)`` of :func:`~crident.formulations.controllers.pi_with_decoupler` becomes a
    :class:`~crident.formulations.controllers.LinearController`; anything with ``reset`` and ``step`` is kept."""
    if isinstance(controller, tuple) and len(controller) == 2 and hasattr(controller[0], "as_linear_controller"):
        return controller[0].as_linear_controller(controller[1])
    if callable(getattr(controller, "step", None)) and callable(getattr(controller, "reset", None)):
        return controller
    if callable(getattr(controller, "as_linear_controller", None)):
        return controller.as_linear_controller()
    raise InputError(f"controller must have reset() and step(r, y) (or as_linear_controller()), got "
                     f"{type(controller).__name__}")


def simulate_loop(plant: Any, controller: Any, r: Any, *, T: float, N: int | None = None, d_u: Any = None,
                  d_y: Any = None, noise: Any = None, seed: int | None = None, x0: Any = None,
                  progress: bool = False, on_unstable: str = "report", bound: float = 1e6) -> LoopResult:
    """Simulate ``plant`` under ``controller`` for ``N`` samples (see the module docstring for the loop).

    Parameters
    ----------
    plant : LinearPlant, discrete state space or NonlinearPlant
        Anything :func:`crident.systems.to_discrete` takes (``p`` outputs, ``m`` inputs, strictly proper), or a plant
        of the :class:`NonlinearPlant` protocol (``initial_state``/``advance``/``output``, e.g. the
        :class:`~crident.plants.DistillationColumn`), stepped under ZOH (module notes; no poles then).
    controller : object
        ``reset()`` and ``step(r_k, y_k) -> u_k`` ((p,), (p,) -> (m,)); a
        :class:`~crident.formulations.controllers.LinearController` gets its closed-loop poles checked first.
        A ``DiscretePI`` or a ``(DiscretePI, StaticGain)`` pair is converted (:func:`as_controller`).
    r : array_like, shape (N, p) or (p,)
        Setpoints; a (p,) vector (or a number) is held for ``N`` samples.  For a SISO plant a 1-D array
        without ``N`` is the trajectory (N,).
    T : float
        Sampling time (min), > 0.
    N : int, optional
        Number of samples when ``r`` is constant (must match ``r`` if both are given).
    d_u : array_like, shape (N, m) or (m,), optional
        Input disturbance added to the control at the plant's input.
    d_y : array_like, shape (N, p) or (p,), optional
        Output disturbance added to the plant's output.
    noise : array_like, optional
        Measurement noise: samples of shape (N, p), or a standard deviation per output (a number or (p,)
        vector, >= 0) drawn as Gaussian white noise from ``numpy.random.default_rng(seed)``.
    seed : int, optional
        Seed of the noise draw (``None`` means 0: the same numbers on every call).
    x0 : array_like, shape (n_p,), optional
        Initial plant state (default zero: at rest; a nonlinear plant's ``initial_state()``); the controller
        is ``reset()``.
    progress : bool
        Show a tqdm bar over the samples.
    on_unstable : {"report", "raise"}
        For an unstable linear loop: return a ``LoopResult`` with ``stable=False`` and the poles (default), or
        raise :class:`UnstableLoop`.
    bound : float
        A non-linear run stops (``stable=False``) when ``|x_p|`` or ``|u|`` exceeds ``bound`` times
        ``max(1, largest |r|, |d_u|, |d_y|, |noise|)`` (for a :class:`NonlinearPlant`: ``|y|`` or ``|u|``).

    Returns
    -------
    LoopResult
    """
    T = require_finite("T", T, positive=True)
    if on_unstable not in ("report", "raise"):
        raise InputError(f"on_unstable must be 'report' or 'raise', got {on_unstable!r}")
    bound = require_finite("bound", bound, positive=True)
    controller = as_controller(controller)
    nonlinear = is_nonlinear_plant(plant)
    if nonlinear:
        try:
            p, m = (int(v) for v in plant.shape)
        except (TypeError, ValueError) as exc:
            raise InputError(f"plant.shape must be (p, m), got {getattr(plant, 'shape', None)!r}") from exc
        A = B = C = None
    else:
        A, B, C = _plant_ss(plant, T)
        p, m, n = C.shape[0], B.shape[1], A.shape[0]
    r_arr = np.asarray(r, dtype=float) if not isinstance(r, str) else None
    if r_arr is None:
        raise InputError("r must be a real array of shape (N, p) or (p,)")
    if N is not None:
        N = require_int("N", N, 1)
    if r_arr.ndim == 1 and p == 1 and N is None:
        r_arr = r_arr[:, None]  # a SISO setpoint trajectory
    if r_arr.ndim == 2:
        if N is not None and r_arr.shape[0] != N:
            raise InputError(f"r has {r_arr.shape[0]} samples but N = {N}")
        N = r_arr.shape[0]
    elif N is None:
        raise InputError(f"r of shape {r_arr.shape} is a constant setpoint: give N, the number of samples")
    if N < 1:
        raise InputError("r must have at least one sample (N >= 1)")
    r_arr = _signal("r", r_arr, N, p)
    du = np.zeros((N, m)) if d_u is None else _signal("d_u", d_u, N, m)
    dy = np.zeros((N, p)) if d_y is None else _signal("d_y", d_y, N, p)
    v = _noise(noise, N, p, seed)
    if nonlinear:
        x = np.array(plant.initial_state() if x0 is None else x0, dtype=float)
        n = int(x.size)
        if not np.all(np.isfinite(x)):
            raise InputError("x0 (or plant.initial_state()) must contain only finite values")
    else:
        x = np.zeros(n)
        if x0 is not None:
            x = np.asarray(x0, dtype=float).reshape(-1)
            if x.shape != (n,) or not np.all(np.isfinite(x)):
                raise InputError(f"x0 must have shape (n={n},) (the plant's state at T = {T}) with finite values, "
                                 f"got shape {np.shape(x0)}")

    poles = None
    if isinstance(controller, LinearController) and not nonlinear:
        _check_controller(controller, T, p, m)
        poles = interconnect((A, B, C, np.zeros((p, m))), controller, T=T).poles
        rho = float(np.abs(poles).max()) if poles.size else 0.0
        if rho >= 1.0 - _POLE_TOL:
            reason = f"closed-loop pole of modulus {rho:.6g} >= 1 (of {poles.size} poles)"
            if on_unstable == "raise":
                raise UnstableLoop(f"unstable loop of {getattr(plant, 'name', 'plant') or 'plant'} and "
                                   f"{getattr(controller, 'name', 'controller')}: {reason}", poles)
            return LoopResult(T, np.zeros(0), r_arr, np.zeros((0, m)), np.zeros((0, p)), np.zeros((0, p)), False,
                              poles, reason)

    scale = max(1.0, *(float(np.abs(a).max(initial=0.0)) for a in (r_arr, du, dy, v)))
    limit = bound * scale
    check = poles is None
    if isinstance(controller, LinearController) and nonlinear:
        _check_controller(controller, T, p, m)

    def output(state: np.ndarray) -> np.ndarray:
        if not nonlinear:
            return C @ state
        yk = np.asarray(plant.output(state), dtype=float).reshape(-1)
        if yk.shape != (p,):
            raise InputError(f"plant.output returned {yk.size} values; plant.shape says p = {p}")
        return yk
    u_out, y_out = np.zeros((N, m)), np.zeros((N, p))
    controller.reset()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=N, desc="simulate", unit="step")
    stopped = ""
    K = N
    try:
        for k in range(N):
            y_out[k] = output(x) + dy[k]
            u_k = np.asarray(controller.step(r_arr[k], y_out[k] + v[k]), dtype=float).reshape(-1)
            if u_k.shape != (m,):
                raise InputError(f"controller.step returned shape {u_k.shape}; the plant has m = {m} inputs")
            u_out[k] = u_k
            if not nonlinear:
                x = A @ x + B @ (u_k + du[k])
                size = np.abs(x).max(initial=0.0)
            elif not np.all(np.isfinite(u_k)):
                size = np.inf
            else:
                try:
                    x = np.asarray(plant.advance(x, u_k + du[k], T), dtype=float)
                except (InputError, SolveFailed) as exc:  # the plant refuses the input or its integrator fails
                    stopped = f"stopped at sample {k}: the plant could not advance: {exc}"
                    K = k + 1
                    break
                size = np.abs(y_out[k]).max(initial=0.0)
            if check and not (np.all(np.isfinite(u_k)) and np.abs(u_k).max(initial=0.0) <= limit and size <= limit):
                what = "|y|" if nonlinear else "|x|"
                stopped = (f"stopped at sample {k}: |u| or {what} beyond {limit:.3g} (bound {bound:g} x scale "
                           f"{scale:.3g})")
                K = k + 1
                break
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return LoopResult(T, np.arange(K) * T, r_arr, u_out[:K], y_out[:K], y_out[:K] + v[:K], not stopped, poles,
                      stopped, info={"plant_states": n, "nonlinear_plant": nonlinear},
                      d_u=None if d_u is None else du)
