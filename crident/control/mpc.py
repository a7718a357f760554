"""Model predictive control in the convention of the (old) MATLAB MPC Toolbox (``mpccon``/``mpcsim``).

The thesis (Chapter 3, Table 9) tunes its MPC controllers by the prediction horizon ``PH`` (the
toolbox's ``P``), the move horizon ``MH`` (``M``), the output weights ``Ywt`` and the move weights
``Uwt``.  This module implements exactly that controller on a discrete state-space model.

Convention (what :class:`MPC` computes at sample ``k``)
--------------------------------------------------------
Model.  ``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k)`` (strictly proper, ``D = 0``), sampling time
``T``: for a :class:`~crident.plants.LinearPlant` the exact zero-order-hold realisation
``plant.discretize(T)``, dead times included as delay-line states; any other object that has a discrete
state space (attributes ``A, B, C`` (``D`` zero or absent) and ``T``, or a ``discretize(T)`` method, or an
``(A, B, C, D)`` tuple with ``T`` given) works the same, e.g. a fitted ARX/MFD model.

Timing.  At sample ``k`` the controller receives the setpoint ``r(k)`` and the measurement ``y(k)``
(which depends on inputs up to ``u(k-1)`` only), and returns ``u(k) = u(k-1) + du(k)``, held over
``[kT, (k+1)T)``.

Disturbance estimate (DMC).  The controller runs the model open loop on the inputs it applied,
``xm(k) = A xm(k-1) + B u(k-1)``, and estimates an output disturbance ``d(k) = y(k) - C xm(k)`` that it
holds constant over the horizon.  This is the toolbox's default for step-response models, and it makes the
loop offset free: in a steady state ``du = 0`` forces ``r = y`` (see :meth:`MPC.gain`).

Predictions.  With the moves ``du(k), ..., du(k+MH-1)`` and ``u`` held after the last move
(``du(k+j) = 0`` for ``j >= MH``),

``yhat(k+j) = C A^j xm(k) + S_j u(k-1) + sum_{l=0}^{min(j, MH)-1} S_{j-l} du(k+l) + d(k)``,
``j = 1, ..., PH``, with ``S_i = sum_{q=0}^{i-1} C A^q B`` the model's step-response coefficients.
Stacked: ``Yhat = F + Theta dU`` with the free response ``F = Phi xm + Gamma u(k-1) + 1 (x) d``.

Objective.  The setpoint ``r(k)`` is held constant over the horizon, and

``J = sum_{j=1}^{PH} || diag(Ywt) (r(k) - yhat(k+j)) ||^2 + sum_{j=0}^{MH-1} || diag(Uwt) du(k+j) ||^2``

(the weights multiply the errors *before* squaring, as in ``mpccon``: ``Ywt = [1 1], Uwt = [45 90]`` of
Figure 49 weight the squared moves by ``45^2`` and ``90^2``).  Only ``du(k)`` is applied (receding
horizon).

Unconstrained, ``dU = (Theta' Wy^2 Theta + Wu^2)^{-1} Theta' Wy^2 E`` with ``E = 1 (x) r - F``; its first
``m`` rows give the linear control law of :meth:`MPC.as_linear_controller`, which depends on ``r`` and
``y`` only through ``r - y`` (a 1-DOF controller ``u = C(z) (r - y)``, ``C`` with an integrator at
``z = 1``).  Constrained (limits on ``u``, ``du`` and the predicted ``y`` over the horizon), the same
objective is a QP in ``dU`` built once by :func:`crident.solvers.parametric.compile_parametric_qp` and
re-solved at each step with new vectors (:meth:`MPC.step`).

Soft output limits (``output_limits="soft"``, the default; the MATLAB MPC Toolbox's approach).  Input and move
limits stay hard; the output limits are relaxed by one scalar slack ``eps >= 0`` shared by all output rows,
``y_min - eps V_min <= yhat(k+j) <= y_max + eps V_max`` (``V``: the equal concern for relaxation ``ecr``,
default 1; ``V = 0`` keeps a limit hard), and ``J`` gets ``+ rho_J eps``.  A model error that pushes ``y`` past
its limit then costs a slack instead of an infeasible QP (with hard limits the fallback holds ``u``, for good
when the error persists).

Predictions no move can change (zero rows of ``Theta``: the first samples of a dead time) are left out of the
soft QP (:attr:`MPC.fixed_output_rows`): their violation is already decided, and with one shared slack it would
license the same violation over the whole horizon (a 1x1 loop of the tests' kind with a 1-sample dead time,
``PH = 10``, ``MH = 2``, ``r = 1``, then settled 0.016 above its limit, with that slack at every step).

The penalty is exact.  With multipliers ``lambda`` of the hard QP's output rows (units of ``J / 2``), ``eps = 0``
is the soft optimum whenever the hard QP is feasible and ``rho_J / 2 > sum_i V_i lambda_i`` (the dual norm of
the max-violation that ``eps`` measures); on an infeasible step a weight above a second threshold makes ``eps``
the least slack any plan needs.  No a-priori bound on ``lambda`` exists (it grows as the active rows approach
dependence), so the default weight is relative to the step: ``rho_J / 2 = SLACK_WEIGHT_FACTOR alpha`` with
``alpha`` the scale of the step's QP (its ``q`` and ``b`` are divided by ``alpha``, so are its multipliers); in
those units ``sum_i V_i lambda_i / alpha`` was at most 170 on the tests' loops (Model0, the Shell fractionator,
the 1x1 cases), against the factor ``1e4``.  And the step checks: a slack above :data:`SLACK_TOL` makes it solve
the soft QP's rows as hard rows, and when that QP is feasible its plan is applied (it is the soft optimum above
the threshold) and ``hard_status`` logged; so ``eps > 0`` only where no plan meets the limits.  On such steps
the default weight gave the least slack (an LP) to 1e-7 on the tests' cases; a user ``slack_weight`` below the
second threshold trades a larger ``eps`` for tracking.  The weight's own entry of ``q`` does not set ``alpha``
(``scale_exclude`` of :func:`~crident.solvers.parametric.compile_parametric_qp`): ``1e4`` times the rest of
``q``, it would shrink the rest to the solver's tolerance.  ``output_limits="hard"`` is the QP without the slack
(and with the fixed rows), the behaviour before the option existed.

Sensitivities.  Following Chapter 3 ((3.52), (3.56)-(3.57)) the sensitivity is ``S = (I + P C)^{-1}``
(output disturbance to output) and the complementary sensitivity ``H = P C (I + P C)^{-1} = I - S``
(setpoint to output), both ``p x p``: :func:`crident.systems.sensitivities` of the model (the nominal
``S~, H~``) or another plant with :meth:`MPC.as_linear_controller`; the loop's poles are
``crident.systems.interconnect(plant, mpc).poles``.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from crident.errors import InputError, as_float_array, require_choice, require_finite, require_int
from crident.formulations.controllers import LinearController
from crident.solvers.base import OK_STATUSES
from crident.solvers.conic import Cone
from crident.solvers.parametric import ParametricSolver, compile_parametric_qp
from crident.systems import to_discrete

__all__ = ["MPC", "MPCWarning", "OUTPUT_LIMITS", "prediction_matrices"]

FALLBACKS = ("hold", "clip")
"""What :meth:`MPC.step` applies when the QP's status is not optimal: ``"hold"`` keeps ``u(k) = u(k-1)``;
``"clip"`` applies the unconstrained move clipped to the ``du`` and then the ``u`` limits (it ignores the
output limits)."""


OUTPUT_LIMITS = ("soft", "hard")
"""How :class:`MPC` takes ``y_min``/``y_max``: ``"soft"`` (default) relaxes them by one slack ``eps >= 0`` at an
exact-penalty cost (module notes, "Soft output limits"); ``"hard"`` keeps them as constraints, which a model
error can make infeasible (then the fallback applies)."""


SLACK_WEIGHT_FACTOR = 1e4
"""Default exact-penalty weight of the soft output limits, relative to the step: ``rho = SLACK_WEIGHT_FACTOR
alpha`` in the QP's units (``J / 2``; ``slack_weight = 2 rho``), ``alpha`` the scale of the step's QP
(:mod:`crident.solvers.parametric`).  In the scaled QP (identity Hessian, ``|q| <= 1``) the slack then costs
``1e4`` per unit, against an equal-concern-weighted multiplier sum ``sum_i V_i lambda_i`` of the hard QP of at
most 170 on the tests' loops (module notes)."""


SLACK_TOL = 1e-7
"""A slack ``eps`` above ``SLACK_TOL max(1, max |finite y limit|)`` counts as positive: the step then solves the
soft QP's rows as hard rows too and, when that is feasible, applies its solution (the weight was below the
exact-penalty threshold; ``MPC.log`` records ``hard_status``).  Below it the slack is the solver's tolerance."""


RESIDUAL_TOL = 1e-7
"""Largest violation of the limits (checked with numpy on the QP's rows) with which an ``"optimal"`` or
``"acceptable"`` QP solution is still applied; above it the step's status becomes ``"failed"``."""


CLARABEL_DEFAULTS: dict[str, Any] = {"equilibrate_enable": False}
"""Clarabel settings of the MPC's QP before the user's ``options`` (the backend's tight tolerances apply
too): the QP in ``z = L' dU`` has an identity Hessian and every solve is scaled
(:mod:`crident.solvers.parametric`), so Clarabel's equilibration only costs iterations (median 11 instead of
13 on the benchmark's Model0 steps, with the same accuracy)."""


class MPCWarning(UserWarning):
    """A constrained MPC step did not get an optimal QP solution and applied its fallback."""


# ---------------------------------------------------------------------------------------------- models
def _model_ss(model: Any, T: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A, B, C, T)`` of the prediction model through :func:`crident.systems.to_discrete`, strictly proper."""
    ss = to_discrete(model, T)
    if not ss.strictly_proper:
        raise InputError("model D must be zero: the MPC predictions assume a strictly proper model")
    return ss.A, ss.B, ss.C, ss.T


def prediction_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray, PH: int,
                        MH: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The stacked predictions ``Yhat = Phi x + Gamma u(k-1) + Theta dU`` (without the disturbance).

    Parameters
    ----------
    A, B, C : numpy.ndarray
        Discrete model, shapes (n, n), (n, m), (p, n).
    PH, MH : int
        Prediction and move horizons (``1 <= MH <= PH``).

    Returns
    -------
    Phi : numpy.ndarray, shape (PH p, n)
        Block row ``j - 1`` is ``C A^j``, ``j = 1..PH``.
    Gamma : numpy.ndarray, shape (PH p, m)
        Block row ``j - 1`` is the step-response coefficient ``S_j = sum_{q<j} C A^q B``.
    Theta : numpy.ndarray, shape (PH p, MH m)
        Block ``(j - 1, l)`` is ``S_{j-l}`` for ``j > l`` and zero otherwise (the move ``du(k+l)`` is held).
    """
    p, n = C.shape
    m = B.shape[1]
    Phi = np.zeros((PH * p, n))
    Gamma = np.zeros((PH * p, m))
    CA = C.copy()  # C A^q
    S = np.zeros((p, m))
    steps = [np.zeros((p, m))]  # S_0 = 0
    for j in range(1, PH + 1):
        S = S + CA @ B  # S_j = S_{j-1} + C A^{j-1} B
        CA = CA @ A  # C A^j
        Phi[(j - 1) * p:j * p] = CA
        Gamma[(j - 1) * p:j * p] = S
        steps.append(S)
    Theta = np.zeros((PH * p, MH * m))
    for j in range(1, PH + 1):
        for l in range(min(j, MH)):
            Theta[(j - 1) * p:j * p, l * m:(l + 1) * m] = steps[j - l]
    return Phi, Gamma, Theta


# ---------------------------------------------------------------------------------------------- linear form
def _vec(v: Any, size: int, name: str) -> np.ndarray:
    a = as_float_array(name, v, finite=False).reshape(-1)
    if a.size != size:
        raise InputError(f"{name} must have shape ({size},), got {np.shape(v)}")
    return as_float_array(name, a)


def _weights(w: Any, size: int, name: str, what: str) -> np.ndarray:
    a = as_float_array(name, w, finite=False)
    if a.ndim == 2 and a.shape == (size, size):
        if np.any(a - np.diag(np.diag(a))):
            raise InputError(f"{name} as a matrix must be diagonal (diag(weights))")
        a = np.diag(a)
    if a.ndim != 1 or a.size != size:
        raise InputError(f"{name} must have one weight per {what}: length {size}, got shape {np.shape(w)}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise InputError(f"{name} must be finite and >= 0, got {a.tolist()}")
    return a


def _limit(v: Any, size: int, name: str, fill: float) -> np.ndarray:
    if v is None:
        return np.full(size, fill)
    a = as_float_array(name, v, finite=False)
    if a.ndim == 0:
        a = np.full(size, float(a))
    if a.ndim != 1 or a.size != size:
        raise InputError(f"{name} must be a scalar or a vector of length {size}, got shape {np.shape(v)}")
    if np.any(np.isnan(a)):
        raise InputError(f"{name} must not contain NaN (use +-inf for no limit)")
    return a


def _ecr(v: Any, p: int) -> tuple[np.ndarray, np.ndarray]:
    """``(V_min, V_max)``, each ``(p,)``, from ``ecr``: a scalar, a vector of ``p`` values, or a dict with the keys
    ``"y_min"`` and/or ``"y_max"`` (a missing key: 1)."""
    if isinstance(v, dict):
        unknown = sorted(set(v) - {"y_min", "y_max"})
        if unknown:
            raise InputError(f"ecr as a dict takes the keys 'y_min' and 'y_max', got {unknown}")
        parts = [v.get("y_min", 1.0), v.get("y_max", 1.0)]
        names = ["ecr['y_min']", "ecr['y_max']"]
    else:
        parts, names = [v, v], ["ecr", "ecr"]
    out = []
    for part, name in zip(parts, names, strict=True):
        a = as_float_array(name, part)
        if a.ndim == 0:
            a = np.full(p, float(a))
        if a.shape != (p,):
            raise InputError(f"{name} (equal concern for relaxation) must be a scalar or one value per output, "
                             f"length {p}, got shape {np.shape(part)}")
        if np.any(a < 0):
            raise InputError(f"{name} (equal concern for relaxation) must be >= 0 (0: a hard limit), got {a.tolist()}")
        out.append(a)
    return out[0], out[1]


def _horizon(v: Any, name: str) -> int:
    return require_int(name, v)


# ---------------------------------------------------------------------------------------------- MPC
class MPC:
    """MPC with prediction horizon ``PH``, move horizon ``MH`` and weights ``Ywt``, ``Uwt`` (module notes).

    Parameters
    ----------
    model : LinearPlant or discrete state-space model
        The prediction model (anything :func:`crident.systems.to_discrete` takes, strictly proper); ``p`` outputs,
        ``m`` inputs.
    T : float, optional
        Sampling time (min); required for a ``LinearPlant``.
    PH : int
        Prediction horizon (samples), ``>= MH``.
    MH : int
        Move horizon (samples), ``1 <= MH <= PH``.
    Ywt : array_like, shape (p,)
        Output weights, ``>= 0`` (a diagonal ``(p, p)`` matrix is accepted).
    Uwt : array_like, shape (m,)
        Move weights, ``>= 0`` (a diagonal ``(m, m)`` matrix is accepted).  ``Uwt = 0`` is allowed only when
        the Hessian ``Theta' Wy^2 Theta`` is still positive definite.
    u_min, u_max, du_min, du_max : float or array_like (m,), optional
        Limits on the inputs ``u(k+j)`` and the moves ``du(k+j)``, ``j < MH`` (``u`` is held afterwards);
        ``+-inf`` or None for none.
    y_min, y_max : float or array_like (p,), optional
        Limits on the predicted outputs ``yhat(k+j)``, ``j = 1..PH``; soft or hard by ``output_limits``.
    output_limits : {"soft", "hard"}
        ``"soft"`` (default): ``y_min - eps V_min <= yhat <= y_max + eps V_max`` with one slack ``eps >= 0``
        for all output-limit rows, at the cost ``slack_weight eps`` added to ``J`` (an exact penalty: ``eps = 0``
        whenever the hard limits can be met; module notes).  ``"hard"``: the limits are constraints, which can
        make the QP infeasible (then the fallback applies).  Input and move limits are always hard.
    slack_weight : float, optional
        The penalty ``rho_J`` per unit of ``eps`` in ``J``'s units (``> 0``).  Default None: per step,
        ``2 SLACK_WEIGHT_FACTOR alpha`` (:data:`SLACK_WEIGHT_FACTOR`).
    ecr : float, array_like (p,) or dict, optional
        Equal concern for relaxation ``V >= 0`` (as in the MATLAB MPC Toolbox): a scalar or one value per
        output for both limits, or ``{"y_min": V_min, "y_max": V_max}``.  ``V = 0`` keeps that limit hard.
        Default 1.
    solver : str
        Registry backend of the constrained QP (``"clarabel"`` default, ``"cvxpy"``).
    options : dict, optional
        Backend options (for Clarabel after :data:`CLARABEL_DEFAULTS`).
    fallback : {"hold", "clip"}
        What a step applies when the QP status is not ok (:data:`FALLBACKS`).
    skip_qp_when_inactive : bool
        When True, a step first computes the unconstrained optimum and, if it satisfies every limit, uses
        it without calling the QP solver (it IS the QP's optimum, the QP being strictly convex); the step
        records the status ``"unconstrained"``.  Default False: every constrained step calls the solver.
    name : str

    Attributes
    ----------
    limit_rows : dict of str to numpy.ndarray
        The rows of ``G`` in :meth:`qp_data` of each limit family (``"du_max"``, ``"du_min"``, ``"u_max"``,
        ``"u_min"``, ``"y_max"``, ``"y_min"``; only families with a finite limit).
    soft : bool
        True when the compiled QP has the slack (soft output limits with a finite ``y`` limit and ``V > 0``).
    fixed_output_rows : numpy.ndarray of int
        With soft limits: the output rows of ``G`` (:meth:`qp_data`) that no move can change (zero rows of
        ``Theta``, the first samples of a dead time), left out of the soft QP (module notes).
    log : list of dict
        One record per :meth:`step` of a constrained MPC: ``k``, ``status``, ``iterations``, ``seconds``,
        ``residual``, ``fallback`` (None or the fallback applied), ``slack`` (the applied plan's ``eps``; 0
        without soft limits), ``slack_weight`` (``rho_J`` of the step, or None), ``hard_status`` (the status of
        the soft QP's rows solved as hard rows when the step did so because ``eps > 0``, else None).
    """

    def __init__(self, model: Any, T: float | None = None, *, PH: int, MH: int, Ywt: Any, Uwt: Any,
                 u_min: Any = None, u_max: Any = None, du_min: Any = None, du_max: Any = None,
                 y_min: Any = None, y_max: Any = None, output_limits: str = "soft", slack_weight: float | None = None,
                 ecr: Any = 1.0, solver: str = "clarabel", options: dict[str, Any] | None = None,
                 fallback: str = "hold", skip_qp_when_inactive: bool = False, name: str = "mpc") -> None:
        PH, MH = _horizon(PH, "PH"), _horizon(MH, "MH")
        if MH < 1:
            raise InputError(f"MH (move horizon) must be >= 1, got {MH}")
        if PH < 1:
            raise InputError(f"PH (prediction horizon) must be >= 1, got {PH}")
        if MH > PH:
            raise InputError(f"MH (move horizon) must be <= PH (prediction horizon), got MH = {MH} > PH = {PH}")
        A, B, C, T = _model_ss(model, T)
        p, m = C.shape[0], B.shape[1]
        self.model, self.T, self.PH, self.MH, self.name = model, T, PH, MH, str(name)
        self.A, self.B, self.C = A, B, C
        self.p, self.m, self.n = p, m, A.shape[0]
        self.Ywt = _weights(Ywt, p, "Ywt", "output")
        self.Uwt = _weights(Uwt, m, "Uwt", "input")
        self.fallback = require_choice("fallback", fallback, FALLBACKS)
        self.skip_qp_when_inactive = bool(skip_qp_when_inactive)
        self.Phi, self.Gamma, self.Theta = prediction_matrices(A, B, C, PH, MH)
        wy2 = np.tile(self.Ywt ** 2, PH)  # diag(Wy)^2 over the stacked outputs
        wu2 = np.tile(self.Uwt ** 2, MH)
        self._WTheta = self.Theta * wy2[:, None]  # Wy^2 Theta
        self.hessian = self.Theta.T @ self._WTheta + np.diag(wu2)  # Theta' Wy^2 Theta + Wu^2
        self.hessian = 0.5 * (self.hessian + self.hessian.T)
        ev = np.linalg.eigvalsh(self.hessian)
        if ev[0] <= 1e-12 * max(1.0, ev[-1]):
            raise InputError("Uwt: the QP Hessian Theta' Wy^2 Theta + Wu^2 is singular to working precision: "
                             f"its smallest eigenvalue {ev[0]:.3g} is at most 1e-12 max(1, largest {ev[-1]:.3g}); "
                             "give positive move weights Uwt, large enough against the model's gains")
        # the full unconstrained move plan dU = K_full E, E = 1 (x) r - F (module notes)
        self.K_full = np.linalg.solve(self.hessian, self._WTheta.T)
        self._ones = np.tile(np.eye(p), (PH, 1))  # 1 (x) I_p, shape (PH p, p)
        # limits
        self.u_min, self.u_max = _limit(u_min, m, "u_min", -np.inf), _limit(u_max, m, "u_max", np.inf)
        self.du_min, self.du_max = _limit(du_min, m, "du_min", -np.inf), _limit(du_max, m, "du_max", np.inf)
        self.y_min, self.y_max = _limit(y_min, p, "y_min", -np.inf), _limit(y_max, p, "y_max", np.inf)
        for lo, hi, a, b_ in (("u_min", "u_max", self.u_min, self.u_max), ("du_min", "du_max", self.du_min,
                              self.du_max), ("y_min", "y_max", self.y_min, self.y_max)):
            if np.any(a > b_):
                raise InputError(f"{lo} must be <= {hi} in every channel, got {a.tolist()} and {b_.tolist()}")
        if np.any(self.du_min > 0) or np.any(self.du_max < 0):
            raise InputError("du_min must be <= 0 <= du_max (holding the input must be allowed)")
        self.output_limits = require_choice("output_limits", output_limits, OUTPUT_LIMITS)
        self.slack_weight = None if slack_weight is None else require_finite("slack_weight", slack_weight,
                                                                              positive=True)
        self.ecr_min, self.ecr_max = _ecr(ecr, p)
        self.solver_name = solver
        self.options = dict(options or {})
        if solver == "clarabel":  # see CLARABEL_DEFAULTS
            self.options = {**CLARABEL_DEFAULTS, **self.options}
        self._qp: ParametricSolver | None = None
        self._qp_hard: ParametricSolver | None = None
        self.limit_rows: dict[str, np.ndarray] = {}
        self.fixed_output_rows = np.zeros(0, dtype=int)
        self.soft = False
        if self.constrained:
            self._qp = self._compile()
        self.log: list[dict[str, Any]] = []
        self._warned = False
        self.reset()

    # ------------------------------------------------------------------ design
    @property
    def constrained(self) -> bool:
        """True when any limit is finite."""
        return bool(any(np.any(np.isfinite(v)) for v in (self.u_min, self.u_max, self.du_min, self.du_max,
                                                          self.y_min, self.y_max)))

    @property
    def qp(self) -> ParametricSolver | None:
        """The compiled parametric QP (None without limits)."""
        return self._qp

    def gain(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The unconstrained control law ``du(k) = Ke (r - y) - Kx xm(k) - Ku u(k-1)``.

        Returns
        -------
        Ke : numpy.ndarray, shape (m, p)
            ``K1 (1 (x) I)``, ``K1`` the first ``m`` rows of ``K_full``.  Offset free: in a steady state
            ``Kx xm + Ku u = 0`` and ``du = 0`` give ``Ke (r - y) = 0``, so ``r = y`` when ``Ke`` has full
            column rank.
        Kx : numpy.ndarray, shape (m, n)
            ``K1 (Phi - 1 (x) C)``.
        Ku : numpy.ndarray, shape (m, m)
            ``K1 Gamma``.
        """
        K1 = self.K_full[:self.m]
        return K1 @ self._ones, K1 @ (self.Phi - self._ones @ self.C), K1 @ self.Gamma

    def as_linear_controller(self) -> LinearController:
        """The unconstrained MPC as a discrete linear controller (the LinearController protocol).

        State ``[xm(k); u(k-1)]`` (``n + m``), input ``[r(k); y(k)]``:
        ``u = (I - Ku) u(k-1) - Kx xm + Ke (r - y)``, ``xm+ = A xm + B u``.  It is 1-DOF (``u = C(z)(r - y)``)
        with an integrator (a pole at ``z = 1``).
        """
        Ke, Kx, Ku = self.gain()
        n, m = self.n, self.m
        Cc = np.hstack([-Kx, np.eye(m) - Ku])
        Dc = np.hstack([Ke, -Ke])
        Ac = np.vstack([np.hstack([self.A, np.zeros((n, m))]), np.zeros((m, n + m))]) + \
            np.vstack([self.B, np.eye(m)]) @ Cc
        Bc = np.vstack([self.B, np.eye(m)]) @ Dc
        return LinearController(Ac, Bc, Cc, Dc, self.T, name=f"{self.name} (unconstrained)")

    # ------------------------------------------------------------------ constrained QP
    def _compile(self) -> ParametricSolver:
        """The QP in ``dU`` (``MH m`` variables): ``min dU' Hs dU / 2 - (Wy^2 Theta)' E dU`` with rows
        ``A dU + s = b(u_prev, F)``, ``s >= 0``, built once; parameters ``E`` (``PH p``), ``u_prev`` (``m``)
        and ``F`` (``PH p``, the free response).  With soft output limits (:attr:`soft`) the variables are
        ``(dU, eps)``: the output rows get ``- V eps``, a row ``-eps <= 0`` is added, and ``q`` the parameter
        ``rho`` (the weight of ``eps``)."""
        m, MH, PH, p = self.m, self.MH, self.PH, self.p
        nv = MH * m
        L = np.kron(np.tril(np.ones((MH, MH))), np.eye(m))  # u(k+i) = u(k-1) + sum_{l<=i} du(k+l)
        I_u = np.tile(np.eye(m), (MH, 1))
        blocks_A, blocks_b0, blocks_u, blocks_F, blocks_v = [], [], [], [], []

        def add(Arows: np.ndarray, b0: np.ndarray, Bu: np.ndarray | None, BF: np.ndarray | None, tag: str,
                v: np.ndarray | None = None) -> None:
            keep = np.isfinite(b0)
            if not np.any(keep):
                return
            start = sum(a.shape[0] for a in blocks_A)
            self.limit_rows[tag] = np.arange(start, start + int(keep.sum()))
            blocks_A.append(Arows[keep])
            blocks_b0.append(b0[keep])
            blocks_u.append((Bu if Bu is not None else np.zeros((b0.size, m)))[keep])
            blocks_F.append((BF if BF is not None else np.zeros((b0.size, PH * p)))[keep])
            blocks_v.append((v if v is not None else np.zeros(b0.size))[keep])

        eye = np.eye(nv)
        add(eye, np.tile(self.du_max, MH), None, None, "du_max")
        add(-eye, -np.tile(self.du_min, MH), None, None, "du_min")
        add(L, np.tile(self.u_max, MH), -I_u, None, "u_max")  # L dU <= u_max - u_prev
        add(-L, -np.tile(self.u_min, MH), I_u, None, "u_min")  # -L dU <= u_prev - u_min
        eyeF = np.eye(PH * p)
        add(self.Theta, np.tile(self.y_max, PH), None, -eyeF, "y_max", np.tile(self.ecr_max, PH))  # <= y_max - F
        add(-self.Theta, -np.tile(self.y_min, PH), None, eyeF, "y_min", np.tile(self.ecr_min, PH))
        self._Am = np.vstack(blocks_A)
        self._b0 = np.concatenate(blocks_b0)
        self._Bu, self._BF = np.vstack(blocks_u), np.vstack(blocks_F)
        self._ecr_rows = np.concatenate(blocks_v)
        # solved in z = L' dU, Hessian = L L' (Cholesky): the QP's Hessian becomes I.  Model0's Hessian has
        # eigenvalues from 1 to 5e6, and an interior-point method stops on the duality gap, which bounds the
        # error of dU in the weak direction only by sqrt(gap / lambda_min); in z it is bounded uniformly.
        # dU = L^-T z afterwards (an exact map; the limits are rows A L^-T z, the same rows).
        Lc = np.linalg.cholesky(self.hessian)
        self._Lt_inv = np.linalg.inv(Lc.T)  # L^-T, (nv, nv) upper triangular
        self._QE = -np.linalg.solve(Lc, self._WTheta.T)
        self.soft = self.output_limits == "soft" and bool(np.any(self._ecr_rows > 0))
        finite_y = np.concatenate([self.y_min[np.isfinite(self.y_min)], self.y_max[np.isfinite(self.y_max)]])
        self._slack_tol = SLACK_TOL * max(1.0, float(np.max(np.abs(finite_y), initial=0.0)))
        return self._compile_qp(self.soft)

    def _compile_qp(self, soft: bool, keep: np.ndarray | None = None) -> ParametricSolver:
        """The parametric QP of :meth:`_compile`'s rows ``keep`` (default all), with the slack ``eps``
        (``soft``) or without."""
        nv = self.MH * self.m
        A = self._Am @ self._Lt_inv
        if soft:
            # output rows no move can change (zero rows of Theta: the first samples of a dead time) are left out:
            # their violation is already decided, and with the one shared slack it would license as much over the
            # horizon (module notes)
            y_rows = np.zeros(A.shape[0], dtype=bool)
            for tag in ("y_max", "y_min"):
                y_rows[self.limit_rows.get(tag, [])] = True
            zero = np.max(np.abs(self._Am), axis=1) <= 1e-12 * max(1.0, float(np.max(np.abs(self._Am))))
            self.fixed_output_rows = np.flatnonzero(y_rows & zero)
            keep = ~(y_rows & zero)
        elif keep is None:
            keep = np.ones(A.shape[0], dtype=bool)
        if not soft:
            return compile_parametric_qp(
                sp.identity(nv, format="csc"), np.zeros(nv), sp.csc_matrix(A[keep]), self._b0[keep],
                [Cone("nonnegative", int(keep.sum()), "mpc limits")], q_params={"E": self._QE},
                b_params={"u_prev": self._Bu[keep], "F": self._BF[keep]}, solver=self.solver_name,
                options=self.options)
        self._soft_keep = keep
        rows = int(keep.sum()) + 1
        P = sp.block_diag([sp.identity(nv), sp.csc_matrix((1, 1))], format="csc")
        As = np.block([[A[keep], -self._ecr_rows[keep, None]], [np.zeros((1, nv)), -np.ones((1, 1))]])
        e = np.zeros((nv + 1, 1))
        e[nv] = 1.0
        return compile_parametric_qp(
            P, np.zeros(nv + 1), sp.csc_matrix(As), np.append(self._b0[keep], 0.0),
            [Cone("nonnegative", rows, "mpc limits (soft output limits) and eps >= 0")],
            q_params={"E": np.vstack([self._QE, np.zeros((1, self._QE.shape[1]))]), "rho": e},
            b_params={"u_prev": np.vstack([self._Bu[keep], np.zeros((1, self.m))]),
                      "F": np.vstack([self._BF[keep], np.zeros((1, self._BF.shape[1]))])},
            solver=self.solver_name, options=self.options, scale_exclude=[nv])

    def _limits_hold(self, dU: np.ndarray, u_prev: np.ndarray, F: np.ndarray, tol: float = 0.0) -> bool:
        m, MH = self.m, self.MH
        dUm = dU.reshape(MH, m)
        u = u_prev + np.cumsum(dUm, axis=0)
        Y = (F + self.Theta @ dU).reshape(self.PH, self.p)
        return bool(np.all(dUm <= self.du_max + tol) and np.all(dUm >= self.du_min - tol)
                    and np.all(u <= self.u_max + tol) and np.all(u >= self.u_min - tol)
                    and np.all(Y <= self.y_max + tol) and np.all(Y >= self.y_min - tol))

    @property
    def u_prev(self) -> np.ndarray:
        """The last applied input ``u(k-1)``, ``(m,)`` (a copy)."""
        return self._u.copy()

    @property
    def model_state(self) -> np.ndarray:
        """The model state ``xm(k)`` run open loop on the applied inputs, ``(n,)`` (a copy)."""
        return self._xm.copy()

    def set_state(self, xm: Any, u_prev: Any) -> None:
        """Set the model state ``xm(k)`` (``(n,)``) and the last input ``u(k-1)`` (``(m,)``)."""
        self._xm, self._u = _vec(xm, self.n, "xm"), _vec(u_prev, self.m, "u_prev")

    def limits_hold(self, dU: Any, y: Any, tol: float = 0.0) -> bool:
        """Whether the plan ``dU`` (``(MH m,)``) meets every limit at the current state and measurement
        ``y`` (moves, inputs and predicted outputs), within ``tol``."""
        return self._limits_hold(_vec(dU, self.MH * self.m, "dU"), self._u, self.free_response(y), tol)

    def qp_data(self, r: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The step's QP in ``dU`` at the current state: ``min dU' H dU / 2 + g' dU`` s.t. ``G dU <= h``.

        Returns
        -------
        H : (MH m, MH m), g : (MH m,), G : (rows, MH m), h : (rows,)
            ``H = Theta' Wy^2 Theta + Wu^2``, ``g = -Theta' Wy^2 (1 (x) r - F)``; the rows of the finite limits
            (none without limits), the output limits as hard rows.  This is the problem the backend solves (in
            ``z = L' dU``) with hard output limits; with soft ones (:attr:`soft`) it solves it with the output
            rows relaxed by ``V eps`` and ``rho eps`` added (module notes), and :attr:`limit_rows` still index
            these rows.
        """
        F = self.free_response(y)
        E = self._ones @ _vec(r, self.p, "r") - F
        g = -self._WTheta.T @ E
        if self._qp is None:
            return self.hessian.copy(), g, np.zeros((0, self.MH * self.m)), np.zeros(0)
        h = self._b0 + self._Bu @ self._u + self._BF @ F
        return self.hessian.copy(), g, self._Am.copy(), h

    def free_response(self, y: Any) -> np.ndarray:
        """``F = Phi xm + Gamma u(k-1) + 1 (x) d`` with ``d = y - C xm`` at the current state, ``(PH p,)``."""
        d = _vec(y, self.p, "y") - self.C @ self._xm
        return self.Phi @ self._xm + self.Gamma @ self._u + self._ones @ d

    def plan(self, r: Any, y: Any, *, use_qp: bool | None = None) -> tuple[np.ndarray, str, dict[str, Any]]:
        """The move plan ``dU`` (``(MH m,)``) at the current state, without applying it.

        Parameters
        ----------
        r, y : array_like, shape (p,)
            Setpoint and measurement at this sample.
        use_qp : bool, optional
            Force (True) or skip (False) the QP; default: the QP when the MPC has limits.

        Returns
        -------
        dU : numpy.ndarray, shape (MH m,)
            Moves ``du(k), ..., du(k+MH-1)`` (the backend's last iterate or NaN when the status is not ok).
        status : str
            ``"unconstrained"`` (closed form), or the QP status (``"optimal"``, ``"acceptable"``,
            ``"infeasible"``, ``"max_iter"``, ``"failed"``; also ``"failed"`` when an ok solution violates a
            limit by more than :data:`RESIDUAL_TOL`).
        info : dict
            The QP's info (``iterations``, ``seconds``, ``residual``, ...), empty for the closed form.  With soft
            output limits also ``slack`` (``eps`` of the plan), ``slack_weight`` (``rho_J``) and ``hard_status``
            (when ``eps`` exceeded :data:`SLACK_TOL`: the status of the soft QP's rows solved as hard rows, else
            None; when that status is ok, its solution is the plan, ``slack`` is 0, and ``iterations`` and
            ``seconds`` add both solves).
        """
        r = _vec(r, self.p, "r")
        F = self.free_response(y)
        E = self._ones @ r - F
        if use_qp is None:
            use_qp = self.constrained
        if not use_qp:
            return self.K_full @ E, "unconstrained", {}
        if self._qp is None:
            raise InputError("use_qp=True needs limits: this MPC has no finite limit (no QP was built)")
        if self.skip_qp_when_inactive:
            dU = self.K_full @ E
            if self._limits_hold(dU, self._u, F):
                return dU, "unconstrained", {"iterations": 0, "seconds": 0.0, "residual": 0.0, "slack": 0.0}
        params = {"E": E, "u_prev": self._u, "F": F}
        if not self.soft:
            z, status, info = self._solve_checked(self._qp, params)
            return self._Lt_inv @ z, status, info
        nv = self.MH * self.m
        if self.slack_weight is None:  # SLACK_WEIGHT_FACTOR; the scale ignores the weight's own entry
            rho = SLACK_WEIGHT_FACTOR * self._qp.scale_of({**params, "rho": [0.0]})
        else:
            rho = 0.5 * self.slack_weight  # the QP's objective is J / 2
        x, status, info = self._solve_checked(self._qp, {**params, "rho": [rho]})
        eps = float(x[nv])
        info.update(slack=eps, slack_weight=2.0 * rho, hard_status=None)
        if status in OK_STATUSES and eps > self._slack_tol:
            # positive slack: the exact penalty is only exact above a threshold the step cannot know in advance,
            # so the hard QP decides; if it is feasible, its solution is the soft QP's optimum at any weight
            # above the threshold (module notes)
            if self._qp_hard is None:  # the soft QP's rows as hard rows: is there a plan with eps = 0?
                self._qp_hard = self._compile_qp(False, self._soft_keep)
            zh, st_h, info_h = self._solve_checked(self._qp_hard, params)
            info["hard_status"] = st_h
            if st_h in OK_STATUSES:  # the step's cost is both solves
                info_h.update(slack=0.0, slack_weight=2.0 * rho, hard_status=st_h,
                              iterations=info.get("iterations", 0) + info_h.get("iterations", 0),
                              seconds=info.get("seconds", 0.0) + info_h.get("seconds", 0.0),
                              message=f"{info_h.get('message', '')}; the soft QP's slack {eps:.3g} > 0 at the "
                                      f"weight {2.0 * rho:.3g} while the hard QP is feasible: its solution used")
                return self._Lt_inv @ zh, st_h, info_h
        return self._Lt_inv @ x[:nv], status, info

    def _solve_checked(self, qp: ParametricSolver, params: dict[str, Any]) -> tuple[np.ndarray, str, dict[str, Any]]:
        """``qp.solve(params)``, an ok status turned into ``"failed"`` when a row is violated by more than
        :data:`RESIDUAL_TOL`."""
        x, status, info = qp.solve(params)
        if status in OK_STATUSES and not info["residual"] <= RESIDUAL_TOL:
            info["message"] = f"{info.get('message', '')}; the limits are violated by {info['residual']:.3g} > " \
                              f"{RESIDUAL_TOL:g} (checked with numpy): not used"
            status = "failed"
        return x, status, info

    def reset(self, u0: Any = None) -> None:
        """Start from rest: model state at the steady state of ``u0`` (default 0), ``u(-1) = u0``; clears
        :attr:`log`."""
        u0 = np.zeros(self.m) if u0 is None else _vec(u0, self.m, "u0")
        self._u = u0.copy()
        if np.any(u0):
            try:
                self._xm = np.linalg.solve(np.eye(self.n) - self.A, self.B @ u0)
            except np.linalg.LinAlgError:
                raise InputError("u0: a nonzero start input needs a model without integrator (I - A is "
                                 "singular: no steady state)") from None
        else:
            self._xm = np.zeros(self.n)
        self._k = 0
        self.log = []

    def step(self, r: Any, y: Any) -> np.ndarray:
        """One sample: plan, apply ``du(k)`` (or the fallback), advance the model; ``(p,), (p,) -> (m,)``.

        A QP status that is not ok is never used: the step applies :attr:`fallback`, records it in
        :attr:`log` and warns (:class:`MPCWarning`) the first time.
        """
        dU, status, info = self.plan(r, y)
        fb = None
        if status != "unconstrained" and status not in OK_STATUSES:
            fb = self.fallback
            if fb == "hold":
                du = np.zeros(self.m)
            else:
                du0 = self.K_full[:self.m] @ (self._ones @ _vec(r, self.p, "r") - self.free_response(y))
                du = np.clip(du0, self.du_min, self.du_max)
                du = np.clip(self._u + du, self.u_min, self.u_max) - self._u
            if not self._warned:
                warnings.warn(f"{self.name}: QP status {status!r} at step {self._k} ({info.get('message', '')}); "
                              f"applied the fallback {fb!r} (every step is recorded in .log)", MPCWarning,
                              stacklevel=2)
                self._warned = True
        else:
            du = dU[:self.m]
        if self.constrained or status != "unconstrained":
            self.log.append({"k": self._k, "status": status, "iterations": info.get("iterations", 0),
                             "seconds": info.get("seconds", 0.0), "residual": info.get("residual", 0.0),
                             "fallback": fb, "slack": info.get("slack", 0.0) if fb is None else 0.0,
                             "slack_weight": info.get("slack_weight"), "hard_status": info.get("hard_status")})
        u = self._u + du
        self._xm = self.A @ self._xm + self.B @ u
        self._u = u
        self._k += 1
        return u.copy()

    @property
    def statuses(self) -> list[str]:
        """The status of every logged step."""
        return [rec["status"] for rec in self.log]

    @property
    def slacks(self) -> np.ndarray:
        """The slack ``eps`` of every logged step, ``(len(log),)`` (0 on hard or unconstrained steps)."""
        return np.array([rec["slack"] for rec in self.log], dtype=float)

    def __repr__(self) -> str:
        return (f"<MPC {self.name!r} PH={self.PH} MH={self.MH} Ywt={self.Ywt.tolist()} Uwt={self.Uwt.tolist()} "
                f"T={self.T} constrained={self.constrained}>")

