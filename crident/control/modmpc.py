"""Model-on-Demand model predictive control (MoD-MPC): a local linear model at every step inside the MPC QP.

Thesis Chapter 5, Sections 2.3 and 4.2 (the column's setpoint series with PH = 35, MH = 15, Ywt = I,
Uwt = 7 I), after Stenman (1999), "Model on Demand: algorithms, analysis and applications", and Braun,
Rivera and Stenman (2001, 2002): a :class:`~crident.estimation.mod.MoDModel` (NARX regressors (5.2), local
linear fit (5.4)) is linearised at every sample and the linearisation is the prediction model of an
ordinary :class:`~crident.control.mpc.MPC` step (same convention: PH, MH, Ywt, Uwt, limits on ``u``,
``du`` and the predicted ``y``; the constrained QP solved through the registry, Clarabel by default).

What :class:`MoDMPC` computes at sample ``k``
---------------------------------------------
Linearisation.  The regressor of the current sample ``phi(k) = [y(k-1) .. y(k-na), u(k-nk) ..
u(k-nk-nb+1)]`` is known at ``k`` (``nk >= 1``).  The MoD estimate there is ``beta_0`` with the local
gradient ``G = beta_1`` (``LocalEstimate.gradient``, ``(p, n)``), so near ``phi(k)`` the model is the affine
ARX model

``y(t) = sum_i Ay_i y(t-i) + sum_j Bu_j u(t-nk-j+1) + c``,   ``c = beta_0 - G phi(k)``,

with ``Ay_i`` and ``Bu_j`` the column blocks of ``G`` (:meth:`MoDMPC.linearize` returns it as a
:class:`~crident.plants.arx.ARXModel`, ``A_i = -Ay_i``, and the offset ``c``).

State space and the offset ``c``.  :meth:`ARXModel.discretize` gives the non-minimal realisation with the
state ``x(t) = [y(t-1); ..; y(t-na); u(t-1); ..; u(t-nk-nb+1)]``.  The offset is carried as ``p`` constant
states ``x_c(t+1) = x_c(t)`` that enter the output, ``y(t) = C x(t) + x_c(t)``, and the first output slot of
the state (:func:`affine_state_space`); their value ``x_c = c`` is part of the *state*, not of the matrices.
So the QP's Hessian and constraint matrix depend on the gradient ``G`` only, and ``c`` enters through the
free response (the ``q`` and ``b`` vectors) like the rest of the state.

State and disturbance.  The state is filled from a history of outputs and of the applied inputs, and the
gap ``d(k) = y(k) - yhat(k)`` between the measurement and the model is held constant over the horizon in
one of two ways:

* ``state="measured"`` (default): the measured outputs fill the state, so ``yhat(k) = C x(k) + c =
  beta_0`` is the one-step MoD prediction and ``d(k) = y(k) - beta_0`` its error.  ``d`` is held as an
  equation error of the ARX recursion: the offset state is ``x_c = c + d``, i.e. the local affine model is
  moved to pass through the current measurement, ``y = y(k) + G (phi - phi(k))``, and the MPC's own output
  disturbance is then zero.  (Adding ``d`` to the outputs instead, while the measured outputs drive the
  recursion, is not offset free: under a constant output disturbance ``w`` the one-step error is
  ``d = (I - sum_i Ay_i) w`` and the free response settles at ``y - sum_i Ay_i w`` rather than ``y``.)
  The linearisation point is where the plant is.
* ``state="model"``: the outputs of the MoD model run open loop on the applied inputs (the model's own
  ``beta_0`` of each step are its outputs) fill the state, ``d(k) = y(k) - ym(k)`` is added to the predicted
  outputs: the DMC estimate of the ordinary :class:`~crident.control.mpc.MPC`.  On data of a linear ARX
  system (where the local linear MoD model is the ARX model) this controller is the ordinary MPC of that
  ARX model, step for step, with any plant or disturbance.

Both are offset free in a steady state: there the free response with ``u`` held equals the current
measurement, so ``du = 0`` needs ``r = y``.  Without disturbance and with an exact model the two coincide.
At the first step after :meth:`MoDMPC.reset` the output history is filled with the first measurement and
the input history with ``u0`` (the plant is taken to be at rest).

QP reuse.  The MPC QP of a step is an ordinary :class:`~crident.control.mpc.MPC` of the affine state space
(its ``set_state`` / ``step``: prediction matrices, Hessian, fallback and the numpy check of the limits are
that class's).  Its parametric compile (:func:`crident.solvers.parametric.compile_parametric_qp`, one Clarabel
solver updated with new ``q, b``) is reused while the gradient stays within ``reuse_tol`` (relative, max
norm) of the one it was built for; otherwise the MPC (and its QP) is rebuilt.  On nonlinear data the
gradient changes at every step, so nearly every step rebuilds: :attr:`MoDMPC.log` records per step the
seconds of the MoD estimate, of the rebuild and of the QP (``benchmarks/bench_modmpc.py``).  The compile
(Clarabel's setup and KKT factorisation structure: a median of 12.6 ms of a 32 ms step at PH = 35, MH = 15,
2x2, on the loaded shared machine of ``benchmarks/results_modmpc.md``; 4 ms and 21 ms at the fastest) is
the price of a new model; ``skip_qp_when_inactive=True`` avoids it on the steps where the unconstrained
optimum of the local model meets every limit (then it is the QP's optimum).

It is a nonlinear controller: no poles, no ``line_response``; :func:`~crident.control.simulate.simulate_loop`
runs it (``reset()`` / ``step(r, y)``) and stops early at its bound.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from crident.control.mpc import MPC, MPCWarning
from crident.errors import InputError, require_choice, require_finite
from crident.plants.arx import ARXModel

__all__ = ["LocalARX", "MoDMPC", "affine_state_space"]

STATES = ("measured", "model")
"""What fills the output history of the state: the measurements, or the MoD model run open loop (DMC)."""


@dataclass(frozen=True)
class LocalARX:
    """The local affine ARX model of a MoD model at one regressor.

    Attributes
    ----------
    arx : ARXModel
        ``A(q) y = B(q) u`` from the local gradient (``A_i = -G_y,i``, ``B_j = G_u,j``), sampling time ``T``.
    offset : numpy.ndarray, shape (p,)
        ``c = beta_0 - G phi``: ``y(t) = (the ARX terms) + c``.
    estimate : numpy.ndarray, shape (p,)
        ``beta_0``, the MoD estimate at ``phi`` (= the affine model at ``phi``).
    gradient : numpy.ndarray, shape (p, n)
        ``G``, ``d y_hat / d phi``.
    regressor : numpy.ndarray, shape (n,)
        ``phi``.
    """

    arx: ARXModel
    offset: np.ndarray
    estimate: np.ndarray
    gradient: np.ndarray
    regressor: np.ndarray


def affine_state_space(arx: ARXModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of an ARX model with ``p`` constant offset states appended (module notes).

    The state is ``[x; x_c]`` with ``x`` the state of :meth:`ARXModel.discretize` and ``x_c = c`` constant:
    ``y(t) = C x(t) + x_c``, and ``x_c`` enters the first output slot of ``x(t+1)`` (when ``na >= 1``).

    Raises
    ------
    InputError
        When ``nk = 0`` (``D != 0``: the MPC needs a strictly proper model).
    """
    A, B, C, D = arx.discretize()
    if np.any(D != 0):
        raise InputError("the ARX model has nk = 0 (y(t) depends on u(t)): MoD-MPC needs nk >= 1")
    n = A.shape[0]
    p = C.shape[0]
    E = np.zeros((n, p))
    if arx.na >= 1:
        E[:p] = np.eye(p)
    Aa = np.block([[A, E], [np.zeros((p, n)), np.eye(p)]])
    Ba = np.vstack([B, np.zeros((p, B.shape[1]))])
    Ca = np.hstack([C, np.eye(p)])
    return Aa, Ba, Ca


class MoDMPC:
    """MoD-MPC: the MPC of :mod:`crident.control.mpc` on the local linear MoD model of every step (module notes).

    Parameters
    ----------
    mod_model : MoDModel
        A fitted :class:`~crident.estimation.mod.MoDModel` of order >= 1 (a local gradient) with ``nk >= 1``;
        ``p`` outputs, ``m`` inputs.
    T : float, optional
        Sampling time (min); default the model's, and it must equal the model's when given.
    PH, MH, Ywt, Uwt, u_min, u_max, du_min, du_max, y_min, y_max, output_limits, slack_weight, ecr, solver, \
    options, fallback
        As in :class:`~crident.control.mpc.MPC` (``1 <= MH <= PH``; weights per output / input, ``>= 0``;
        limits scalars or per channel; output limits soft by default).
    state : {"measured", "model"}
        What fills the output history of the state (:data:`STATES`, module notes).  Default ``"measured"``.
    reuse_tol : float
        The compiled QP of the previous step is reused while ``max |G - G_built| <= reuse_tol max(1,
        max |G_built|)``; ``0`` rebuilds whenever the gradient changes.  Default ``1e-9``.
    on_refused : {"raise", "previous"}
        What a step does when the MPC of its local model is refused (an ``InputError`` of :class:`MPC`, e.g. a
        QP Hessian of condition above 1e12 from an explosive local ARX model where the data are sparse):
        ``"raise"`` (default) propagates it; ``"previous"`` keeps the gradient of the last accepted local model,
        moved through the current estimate (``c = beta_0 - G_prev phi(k)``), and logs ``refused`` with the
        message.
    skip_qp_when_inactive : bool
        When True (and the MPC has limits), a step first computes the unconstrained optimum of the local model
        (an unconstrained :class:`MPC`, no QP compile) and, if it meets every limit, applies it (it IS the QP's
        optimum, the QP being strictly convex; status ``"unconstrained"``); only otherwise is the QP built
        and solved.  Default False: every step of a constrained MoD-MPC calls the solver.
    name : str

    Attributes
    ----------
    log : list of dict
        One record per :meth:`step`: ``k``, ``status`` (the MPC step's: ``"unconstrained"`` or the QP's),
        ``fallback``, ``slack`` (the MPC step's ``eps``), ``rebuilt`` (bool), ``estimate`` (``beta_0``),
        ``offset`` (``c`` of the local model), ``disturbance`` (``d = y - beta_0``), and the seconds ``t_model`` (MoD
        estimate and linearisation),
        ``t_build`` (MPC builds and QP compile; 0 when reused), ``t_qp`` (the QP solve as the backend reports it),
        ``t_step`` (all).
    rebuilds : int
        Number of constrained MPC (QP) builds since the last :meth:`reset` (the construction's one not counted).
    mpc : MPC
        The MPC of the last step (at construction: of the linearisation at the mean stored regressor).

    Raises
    ------
    InputError
        An unfitted model, order 0, ``nk = 0``, a regressor length that does not match the model's orders, a
        different ``T``, an unknown ``state``, a bad ``reuse_tol``, and every refusal of :class:`MPC`
        (horizons, weights, limits).
    """

    def __init__(self, mod_model: Any, T: float | None = None, *, PH: int, MH: int, Ywt: Any, Uwt: Any,
                 u_min: Any = None, u_max: Any = None, du_min: Any = None, du_max: Any = None,
                 y_min: Any = None, y_max: Any = None, output_limits: str = "soft", slack_weight: float | None = None,
                 ecr: Any = 1.0, solver: str = "clarabel",
                 options: dict[str, Any] | None = None, fallback: str = "hold", state: str = "measured",
                 reuse_tol: float = 1e-9, skip_qp_when_inactive: bool = False, on_refused: str = "raise",
                 name: str = "modmpc") -> None:
        est = getattr(mod_model, "estimator_", None)
        if est is None or not all(hasattr(mod_model, a) for a in ("na", "nb", "nk", "p", "m", "T")):
            raise InputError("mod_model must be a fitted MoDModel (call fit(u, y, T) first)")
        if est.order < 1:
            raise InputError(f"mod_model has local polynomial order {est.order}: MoD-MPC needs order >= 1 (a local "
                             f"linear model, the gradient)")
        self.na, self.nb, self.nk = int(mod_model.na), int(mod_model.nb), int(mod_model.nk)
        self.p, self.m = int(mod_model.p), int(mod_model.m)
        if self.nk < 1:
            raise InputError("mod_model has nk = 0 (y(t) depends on u(t)): MoD-MPC needs nk >= 1")
        n_phi = self.na * self.p + self.nb * self.m
        if est.n != n_phi:
            raise InputError(f"mod_model's stored regressors have {est.n} coordinates, but its orders na={self.na}, "
                             f"nb={self.nb} with p={self.p}, m={self.m} need na p + nb m = {n_phi}")
        Tm = float(mod_model.T)
        if T is not None and not math.isclose(require_finite("T", T, positive=True), Tm, rel_tol=1e-12):
            raise InputError(f"T = {T} differs from the MoD model's sampling time T = {Tm}")
        require_choice("state", state, STATES)
        if on_refused not in ("raise", "previous"):
            raise InputError(f"on_refused must be 'raise' or 'previous', got {on_refused!r}")
        self.on_refused = on_refused
        self.reuse_tol = require_finite("reuse_tol", reuse_tol, nonnegative=True)
        self.model, self.T, self.state, self.name = mod_model, Tm, state, str(name)
        self.L = self.nk + self.nb - 1  # past inputs in the state
        self.mpc_options = dict(PH=PH, MH=MH, Ywt=Ywt, Uwt=Uwt, u_min=u_min, u_max=u_max, du_min=du_min,
                                du_max=du_max, y_min=y_min, y_max=y_max, output_limits=output_limits,
                                slack_weight=slack_weight, ecr=ecr, solver=solver, options=options,
                                fallback=fallback)
        # the MPC of the linearisation at the mean stored regressor: checks every MPC argument now
        self._build(self.linearize(est.X.mean(axis=0)))
        self.PH, self.MH = self.mpc.PH, self.mpc.MH
        self.constrained = self.mpc.constrained
        self.skip_qp_when_inactive = bool(skip_qp_when_inactive)
        self._free_options = {k: v for k, v in self.mpc_options.items()
                              if not k.endswith(("_min", "_max")) and k not in ("output_limits", "slack_weight", "ecr")}
        self._mpc_free: MPC | None = None
        self._G_free = np.zeros(0)
        self.reset()

    # ------------------------------------------------------------------ model
    def linearize(self, phi: Any) -> LocalARX:
        """The local affine ARX model at the regressor ``phi`` (``(na p + nb m,)``, layout of (5.2))."""
        est = self.model.estimator_
        phi = np.asarray(phi, dtype=float).reshape(-1)
        if phi.size != est.n or not np.all(np.isfinite(phi)):
            raise InputError(f"phi must be a finite regressor of length {est.n}, got shape {np.shape(phi)}")
        le = est.predict(phi)
        beta0 = le.estimate[0].copy()
        G = le.gradient[0].copy()  # (p, n)
        p, m, na, nb = self.p, self.m, self.na, self.nb
        A = np.stack([-G[:, i * p:(i + 1) * p] for i in range(na)]) if na else np.zeros((0, p, p))
        B = np.stack([G[:, na * p + j * m:na * p + (j + 1) * m] for j in range(nb)])
        arx = ARXModel(A, B, self.nk, self.T, name=f"{self.name} local")
        return LocalARX(arx, beta0 - G @ phi, beta0, G, phi)

    def _build(self, local: LocalARX) -> None:
        Aa, Ba, Ca = affine_state_space(local.arx)
        self.mpc = MPC((Aa, Ba, Ca), self.T, name=f"{self.name} step", **self.mpc_options)
        self._G_built = local.gradient
        self._arx_built = local.arx

    def _reusable(self, G: np.ndarray, ref: np.ndarray | None = None) -> bool:
        ref = self._G_built if ref is None else ref
        if ref.shape != G.shape:
            return False
        return bool(np.max(np.abs(G - ref)) <= self.reuse_tol * max(1.0, float(np.max(np.abs(ref)))))

    def _free_plan(self, local: LocalARX, x: np.ndarray, r: Any, y: np.ndarray) -> tuple[np.ndarray | None, bool]:
        """The unconstrained plan's ``u(k)`` when it meets every limit (else None), and whether the
        unconstrained MPC was rebuilt (``skip_qp_when_inactive``)."""
        built = self._mpc_free is None or not self._reusable(local.gradient, self._G_free)
        if built:
            Aa, Ba, Ca = affine_state_space(local.arx)
            self._mpc_free = MPC((Aa, Ba, Ca), self.T, name=f"{self.name} step (unconstrained)", **self._free_options)
            self._G_free = local.gradient
        free, lim = self._mpc_free, self.mpc
        free.set_state(x, self._u)
        dU, _, _ = free.plan(r, y, use_qp=False)
        dUm = dU.reshape(self.MH, self.m)
        uu = self._u + np.cumsum(dUm, axis=0)
        Y = (free.free_response(y) + free.Theta @ dU).reshape(self.PH, self.p)
        ok = bool(np.all(dUm <= lim.du_max) and np.all(dUm >= lim.du_min) and np.all(uu <= lim.u_max)
                  and np.all(uu >= lim.u_min) and np.all(Y <= lim.y_max) and np.all(Y >= lim.y_min))
        return (self._u + dUm[0] if ok else None), built

    # ------------------------------------------------------------------ loop
    def reset(self, u0: Any = None) -> None:
        """Start at rest with ``u(-1) = u0`` (default 0); the output history is filled with the first
        measurement at the next :meth:`step`.  Clears :attr:`log` and :attr:`rebuilds`."""
        u0 = np.zeros(self.m) if u0 is None else np.asarray(u0, dtype=float).reshape(-1)
        if u0.shape != (self.m,) or not np.all(np.isfinite(u0)):
            raise InputError(f"u0 must be a finite vector of length m = {self.m}, got shape {np.shape(u0)}")
        self._u = u0.copy()
        self._uh = np.tile(u0, (max(self.L, 1), 1))  # u(k-1), u(k-2), ...
        self._yh: np.ndarray | None = None  # y(k-1), ..., y(k-na) (measured or model)
        self._k = 0
        self.log: list[dict[str, Any]] = []
        self.rebuilds = 0
        self._warned = False

    @property
    def u_prev(self) -> np.ndarray:
        """The last applied input ``u(k-1)``, ``(m,)`` (a copy)."""
        return self._u.copy()

    def regressor(self) -> np.ndarray:
        """The current regressor ``phi(k)`` from the histories (after the first :meth:`step`)."""
        if self._yh is None:
            raise InputError("regressor: no output history yet (call step first)")
        ys = [self._yh[i] for i in range(self.na)]
        us = [self._uh[self.nk - 1 + j] for j in range(self.nb)]
        return np.concatenate(ys + us)

    def step(self, r: Any, y: Any) -> np.ndarray:
        """One sample: linearise at ``phi(k)``, solve the MPC step of the local model, apply ``du(k)``;
        ``(p,), (p,) -> (m,)``.  A QP status that is not ok applies the MPC's fallback (warned once)."""
        t0 = time.perf_counter()
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != (self.p,) or not np.all(np.isfinite(y)):
            raise InputError(f"y must be a finite vector of length p = {self.p}, got shape {np.shape(y)}")
        if self._yh is None:
            self._yh = np.tile(y, (max(self.na, 1), 1))
        local = self.linearize(self.regressor())
        refused = None
        if self.on_refused == "previous" and not self._reusable(local.gradient):
            try:  # build now, so that a refused local model is replaced before the state is formed
                self._build(local)
                self.rebuilds += 1
            except InputError as exc:
                refused = str(exc)
                G = self._G_built
                local = LocalARX(self._arx_built, local.estimate - G @ local.regressor, local.estimate, G,
                                 local.regressor)
        t1 = time.perf_counter()
        d = y - local.estimate
        # measured: d is an equation error, folded into the offset state (module notes); model: DMC
        xc = local.offset + d if self.state == "measured" else local.offset
        x = np.concatenate([self._yh[:self.na].reshape(-1), self._uh[:self.L].reshape(-1), xc])
        u, rebuilt, t_build = None, False, 0.0
        rec: dict[str, Any] = {"status": "unconstrained", "fallback": None, "seconds": 0.0}
        if self.skip_qp_when_inactive and self.constrained:
            u, built = self._free_plan(local, x, r, y)
            t_build = time.perf_counter() - t1 if built else 0.0
        if u is None:
            t2 = time.perf_counter()
            rebuilt = not self._reusable(local.gradient)
            if rebuilt:
                self._build(local)
                self.rebuilds += 1
                t_build += time.perf_counter() - t2
            mpc = self.mpc
            mpc.set_state(x, self._u)
            n_log = len(mpc.log)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", MPCWarning)
                u = mpc.step(r, y)
            if len(mpc.log) > n_log:
                rec = mpc.log[-1]
            for w in caught:
                if issubclass(w.category, MPCWarning):
                    if not self._warned:
                        warnings.warn(f"{self.name}: step {self._k}: {w.message}", MPCWarning, stacklevel=2)
                        self._warned = True
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        # histories: the model's own output (its estimate) or the measurement
        y_hist = local.estimate if self.state == "model" else y
        if self.na:
            self._yh = np.vstack([y_hist[None, :], self._yh[:-1]])
        self._uh = np.vstack([u[None, :], self._uh[:-1]])
        self._u = u.copy()
        self.log.append({"k": self._k, "status": rec["status"], "fallback": rec.get("fallback"),
                         "slack": rec.get("slack", 0.0), "rebuilt": rebuilt,
                         "refused": refused,
                         "estimate": local.estimate, "offset": local.offset, "disturbance": d,
                         "t_model": t1 - t0, "t_build": t_build,
                         "t_qp": float(rec.get("seconds", 0.0)), "t_step": time.perf_counter() - t0})
        self._k += 1
        return u

    @property
    def statuses(self) -> list[str]:
        """The status of every logged step."""
        return [rec["status"] for rec in self.log]

    def __repr__(self) -> str:
        return (f"<MoDMPC {self.name!r} {self.model!r} PH={self.PH} MH={self.MH} state={self.state!r} "
                f"constrained={self.constrained}>")
