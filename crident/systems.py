"""Linear systems: one discrete state space, one closed loop, one set of sensitivities, one LFT.

Every plant, model and controller of crident that is linear and has a state space is put into one form,
:class:`DiscreteSS` (``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k) + D u(k)``, sampled at ``T`` minutes), by
one function, :func:`to_discrete`.  The rest of this module is built on that form:

* :func:`interconnect` closes the loop of a plant, a controller and an optional decoupler into a
  :class:`ClosedLoopSystem` (inputs ``[r; d_u; d_y; v]``, outputs ``[y; u]``, the convention of
  :func:`crident.control.simulate_loop`; plant feedthrough included), with its poles and stability;
* :func:`sensitivities` gives the output-side ``S = (I + P K_y)^-1``, ``H`` (setpoint to output) and
  ``T = I - S`` of that loop at frequencies or DFT lines (the thesis' ``S~`` and ``H~`` of (3.52));
  :func:`loop_sensitivity` is the same ``S`` from per-line responses when only responses are known;
* :func:`lft` is the linear fractional transformation (the ``N``-``Delta`` interconnection), lower and
  upper, on per-line matrix stacks and on state spaces.

Frequency responses follow python-control's convention: the system's own sampling decides.  A continuous
system (:class:`crident.plants.LinearPlant`) is evaluated at ``s = j w``; a discrete one (an ARX or MFD model,
a :class:`~crident.formulations.controllers.LinearController`, a :class:`DiscreteSS`) at ``z = e^{j w T}`` with
its own ``T``.  ``line_response(indices, Ns, T)`` is the DFT-line form ``z = e^{j 2 pi i / Ns}``.

Loop convention (per sample ``k``; ``P`` the plant, ``K`` the controller with the inputs ``[r; y]``)::

    y_k   = C_p x_k + D_p (u_k + d_u[k]) + d_y[k]      plant output
    ym_k  = y_k + v[k]                                  measurement
    u_k   = C_c xc_k + D_r r_k + D_y ym_k               control (a 1-DOF law has D_y = -D_r, B_y = -B_r)
    x_{k+1}  = A_p x_k + B_p (u_k + d_u[k])
    xc_{k+1} = A_c xc_k + B_r r_k + B_y ym_k

With plant feedthrough ``D_p`` the control solves ``(I - D_y D_p) u = ...``: the loop is refused when that
matrix is singular (an algebraic loop without a solution).

This module sits at the base layer: it imports numpy and crident.errors only and duck-types plants, models
and controllers, so :mod:`crident.formulations` and :mod:`crident.control` both use it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from crident.errors import InputError, require_finite

__all__ = ["ClosedLoopSystem", "DiscreteSS", "NoStateSpace", "POLE_TOL", "Sensitivities", "interconnect",
           "lft", "loop_sensitivity", "sensitivities", "to_discrete"]

POLE_TOL = 1e-10
"""A closed-loop pole with ``|pole| >= 1 - POLE_TOL`` counts as unstable (a marginal pole does not decay)."""

_NEAR_POLE = 1e-9
"""A frequency point within this distance of a closed-loop pole is refused by :meth:`ClosedLoopSystem.sensitivities`."""


class NoStateSpace(InputError):
    """The object has no discrete state-space form that :func:`to_discrete` knows (an ``InputError``)."""


def _same_T(a: float, b: float) -> bool:
    return bool(np.isclose(float(a), float(b), rtol=1e-12, atol=0.0))


def _dft_z(indices: Any, Ns: Any) -> np.ndarray:
    """``exp(j 2 pi i / Ns)`` for integer bins ``indices`` (1-D) and an integer ``Ns >= 1``."""
    idx = np.atleast_1d(np.asarray(indices))
    if idx.ndim != 1 or not (np.issubdtype(idx.dtype, np.integer) or idx.size == 0):
        raise InputError("indices must be a 1-D array of integer DFT bin indices")
    if isinstance(Ns, bool) or not isinstance(Ns, (int, np.integer)) or Ns < 1:
        raise InputError(f"Ns must be an integer >= 1, got {Ns!r}")
    return np.exp(1j * 2.0 * np.pi * idx / int(Ns))


def _frequencies(w: Any) -> np.ndarray:
    w_arr = np.atleast_1d(np.asarray(w, dtype=float))
    if w_arr.ndim != 1 or not np.all(np.isfinite(w_arr)):
        raise InputError("w must be a scalar or 1-D array of finite frequencies (rad/min)")
    return w_arr


# ------------------------------------------------------------------------------------------------ DiscreteSS
class DiscreteSS:
    """A discrete LTI system ``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k) + D u(k)`` sampled at ``T``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix (``n = 0`` for a static gain).
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    D : array_like, shape (p, m)
        Feedthrough (kept: the system need not be strictly proper).
    T : float
        Sampling time (min), ``> 0``.
    name : str
        Label.

    Raises
    ------
    InputError
        Shapes that do not fit, values that are not finite, or ``T`` not ``> 0``.
    """

    def __init__(self, A: Any, B: Any, C: Any, D: Any, T: float, name: str = "system") -> None:
        self.T = require_finite("DiscreteSS.T", T, positive=True)
        A_arr = np.asarray(A, dtype=float)
        if A_arr.size == 0:
            A_arr = np.zeros((0, 0))
        A_arr = np.atleast_2d(A_arr)
        n = A_arr.shape[0]
        if A_arr.ndim != 2 or A_arr.shape != (n, n):
            raise InputError(f"DiscreteSS.A must be square, got shape {A_arr.shape}")
        try:
            D_arr = np.atleast_2d(np.asarray(D, dtype=float))
            p, m = D_arr.shape if D_arr.ndim == 2 else (-1, -1)
            B_arr = np.asarray(B, dtype=float).reshape(n, m if n == 0 else -1)
            C_arr = np.asarray(C, dtype=float).reshape(p if n == 0 else -1, n)
            D_arr = D_arr.reshape(C_arr.shape[0], B_arr.shape[1])
        except (ValueError, TypeError) as exc:
            raise InputError(f"DiscreteSS: B, C, D do not fit A of shape {A_arr.shape} (B (n, m), C (p, n), "
                             f"D (p, m)): {exc}") from None
        for label, M in (("A", A_arr), ("B", B_arr), ("C", C_arr), ("D", D_arr)):
            if not np.all(np.isfinite(M)):
                raise InputError(f"DiscreteSS.{label} must contain only finite values")
        self.A, self.B, self.C, self.D = A_arr, B_arr, C_arr, D_arr
        self.name = str(name)

    # ------------------------------------------------------------------ shape
    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def inputs(self) -> int:
        """Number of inputs ``m``."""
        return self.B.shape[1]

    @property
    def outputs(self) -> int:
        """Number of outputs ``p``."""
        return self.C.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """``(outputs, inputs)``."""
        return self.outputs, self.inputs

    @property
    def strictly_proper(self) -> bool:
        """True when ``D`` is zero (``y(k)`` depends on past inputs only)."""
        return not np.any(self.D != 0.0)

    def __repr__(self) -> str:
        return f"<DiscreteSS {self.name!r} n={self.n} p={self.outputs} m={self.inputs} T={self.T:g}>"

    def check_T(self, T: float | None, what: str = "T") -> None:
        """Refuse a sampling time ``T`` other than the system's own (``None`` passes)."""
        if T is not None and not _same_T(require_finite(what, T, positive=True), self.T):
            raise InputError(f"{what} = {T}: {self.name!r} is sampled at T = {self.T}")

    def discretize(self, T: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` (the protocol of :meth:`crident.plants.LinearPlant.discretize`); ``T`` must be the
        system's own."""
        self.check_T(T)
        return self.A, self.B, self.C, self.D

    def gain(self) -> np.ndarray:
        """The steady-state gain ``C (I - A)^-1 B + D`` (the response at ``z = 1``), shape (p, m), real; an
        :class:`InputError` when ``z = 1`` is a pole (an integrator has no steady-state gain)."""
        return np.real(self(np.ones(1))[0])

    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A``, shape (n,), complex."""
        return np.linalg.eigvals(self.A) if self.n else np.zeros(0, dtype=complex)

    # ------------------------------------------------------------------ frequency domain
    def __call__(self, z: Any) -> np.ndarray:
        """``C (zI - A)^-1 B + D`` at the complex points ``z`` (shape (nz,)): shape (nz, p, m).

        A point exactly at a pole (``zI - A`` singular) is an ``InputError``; callers that can come near one refuse
        it with their own tolerance and message."""
        zz = np.atleast_1d(np.asarray(z, dtype=complex))
        out = np.broadcast_to(self.D.astype(complex), (zz.size, *self.D.shape)).copy()
        n = self.n
        if n == 0:
            return out
        M = zz[:, None, None] * np.eye(n)[None] - self.A[None]
        try:
            X = np.linalg.solve(M, np.broadcast_to(self.B.astype(complex), (zz.size, *self.B.shape)))
        except np.linalg.LinAlgError:
            raise InputError(f"{self.name!r}: a requested point z is a pole of the system (zI - A is singular); "
                             "its response is infinite there") from None
        return out + self.C[None] @ X

    def frequency_response(self, w: Any) -> np.ndarray:
        """The response at ``z = exp(j w T)``, ``w`` in rad/min (shape (nw,)): shape (nw, p, m) complex."""
        return self(np.exp(1j * _frequencies(w) * self.T))

    def line_response(self, indices: Any, Ns: int, T: float | None = None) -> np.ndarray:
        """The response on the DFT lines ``z = exp(j 2 pi i_l / Ns)`` (the convention of
        :meth:`crident.plants.LinearPlant.line_response`): shape (n_lines, p, m); ``T`` must be the system's."""
        self.check_T(T)
        return self(_dft_z(indices, Ns))

    # ------------------------------------------------------------------ time domain
    def simulate(self, u: Any, x0: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Run the system on the input samples ``u`` (shape (N, m)) from ``x0`` (default zero).

        Returns
        -------
        y : ndarray, shape (N, p)
        x : ndarray, shape (N + 1, n)
            The states ``x(0) .. x(N)``.
        """
        u_arr = np.asarray(u, dtype=float)
        if u_arr.ndim == 1 and self.inputs == 1:
            u_arr = u_arr[:, None]
        if u_arr.ndim != 2 or u_arr.shape[1] != self.inputs or not np.all(np.isfinite(u_arr)):
            raise InputError(f"u must be a finite array of shape (N, m={self.inputs}), got shape {np.shape(u)}")
        x = np.zeros(self.n) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
        if x.shape != (self.n,) or not np.all(np.isfinite(x)):
            raise InputError(f"x0 must be a finite state of shape ({self.n},), got shape {np.shape(x0)}")
        N = u_arr.shape[0]
        xs = np.zeros((N + 1, self.n))
        y = np.zeros((N, self.outputs))
        xs[0] = x
        for k in range(N):
            y[k] = self.C @ x + self.D @ u_arr[k]
            x = self.A @ x + self.B @ u_arr[k]
            xs[k + 1] = x
        return y, xs

    # ------------------------------------------------------------------ composition
    def subsystem(self, inputs: Any = None, outputs: Any = None, name: str | None = None) -> DiscreteSS:
        """The system restricted to the input columns ``inputs`` and output rows ``outputs`` (index arrays or
        slices; ``None``: all)."""
        ic = slice(None) if inputs is None else inputs
        oc = slice(None) if outputs is None else outputs
        return DiscreteSS(self.A, self.B[:, ic], self.C[oc], self.D[oc][:, ic], self.T, name=name or self.name)

    def series(self, other: Any) -> DiscreteSS:
        """``other`` after this system: ``y = other(self(u))``.  ``other`` is anything :func:`to_discrete` takes
        (a static matrix, a :class:`~crident.formulations.controllers.StaticGain`, a system sampled at ``T``);
        the state is ``[x_self; x_other]``."""
        o = to_discrete(other, self.T)
        if o.inputs != self.outputs:
            raise InputError(f"series: {o.name!r} takes {o.inputs} inputs, {self.name!r} gives {self.outputs} outputs")
        n1, n2 = self.n, o.n
        A = np.zeros((n1 + n2, n1 + n2))
        A[:n1, :n1] = self.A
        A[n1:, :n1] = o.B @ self.C
        A[n1:, n1:] = o.A
        B = np.vstack([self.B, o.B @ self.D])
        C = np.hstack([o.D @ self.C, o.C])
        return DiscreteSS(A, B, C, o.D @ self.D, self.T, name=f"{o.name}*{self.name}")


def _as_ss_arrays(A: Any, B: Any, C: Any, D: Any | None, T: float, name: str) -> DiscreteSS:
    if D is None:
        Bm = np.atleast_2d(np.asarray(B, dtype=float))
        Cm = np.atleast_2d(np.asarray(C, dtype=float))
        D = np.zeros((Cm.shape[0], Bm.shape[1]))
    return DiscreteSS(A, B, C, D, T, name=name)


def _static_gain(K: Any, T: float | None, name: str) -> DiscreteSS:
    Km = np.asarray(K, dtype=float)
    if Km.ndim != 2:
        raise NoStateSpace(f"a static gain must be a 2-D matrix, got shape {Km.shape}")
    if T is None:
        raise InputError("T (sampling time, min) is required for a static gain")
    return DiscreteSS(np.zeros((0, 0)), np.zeros((0, Km.shape[1])), np.zeros((Km.shape[0], 0)), Km, T, name=name)


def to_discrete(sys: Any, T: float | None = None, *, name: str | None = None) -> DiscreteSS:
    """The one conversion of a plant, model or controller to a :class:`DiscreteSS` at sampling time ``T``.

    Accepted, in this order:

    1. a :class:`DiscreteSS` (``T``, when given, must be its own);
    2. an object with ``as_linear_controller()`` (a ``DiscretePI``, the unconstrained ``MPC``): that controller;
    3. an object with ``discretize(T)`` (a :class:`~crident.plants.LinearPlant`: the exact ZOH realisation with
       its dead times as delay lines; an ``ARXModel``/``MFD``, whose ``T`` is its own); feedthrough is kept;
    4. a tuple ``(A, B, C)`` or ``(A, B, C, D)`` (``T`` required);
    5. an object with ``state_space() -> (A, B, C, D)`` or attributes ``A, B, C`` (``D`` optional, zero when
       absent), and a sampling time ``T`` or ``dt`` (a ``LinearController`` with its inputs ``[r; y]``, a
       python-control ``StateSpace``, a fitted model); a given ``T`` must equal it;
    6. a static gain: an object with a matrix ``K`` (a ``StaticGain``) or a 2-D array (``T`` required; no state).

    Parameters
    ----------
    sys : object
        See above.
    T : float, optional
        Sampling time (min), ``> 0``; required when ``sys`` carries none.
    name : str, optional
        Label of the result (default: the object's ``name``).

    Returns
    -------
    DiscreteSS

    Raises
    ------
    NoStateSpace
        ``sys`` has none of these forms (an :class:`~crident.errors.InputError`).
    InputError
        ``T`` missing or not ``> 0``, a sampling time other than the system's own, shapes or values that do not
        fit.
    """
    if T is not None:
        T = require_finite("T", T, positive=True)
    label = name or str(getattr(sys, "name", None) or type(sys).__name__)
    if isinstance(sys, DiscreteSS):
        sys.check_T(T)
        return sys if name is None else DiscreteSS(sys.A, sys.B, sys.C, sys.D, sys.T, name=name)
    if callable(getattr(sys, "as_linear_controller", None)):
        return to_discrete(sys.as_linear_controller(), T, name=name)
    if isinstance(sys, (np.ndarray, list)):
        return _static_gain(sys, T, name or "gain")

    def number(x: Any) -> float | None:
        return float(x) if isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) else None

    own = number(getattr(sys, "T", None))
    if own is None:
        own = number(getattr(sys, "dt", None))
    if own is not None and T is not None and not _same_T(T, own):
        raise InputError(f"T = {T} differs from the sampling time {own} of {label!r}: a discrete system is not "
                         "resampled (dt == T is required)")
    Tuse = T if T is not None else own
    if callable(getattr(sys, "discretize", None)):
        if Tuse is None:
            raise InputError(f"T (sampling time, min) is required to discretise {label!r}")
        A, B, C, D = sys.discretize(Tuse)
        return DiscreteSS(A, B, C, D, Tuse, name=label)
    if isinstance(sys, tuple):
        if len(sys) not in (3, 4):
            raise NoStateSpace(f"a state space as a tuple must be (A, B, C) or (A, B, C, D), got {len(sys)} entries")
        if T is None:
            raise InputError("T (sampling time, min) is required with a state-space tuple")
        return _as_ss_arrays(*sys[:3], sys[3] if len(sys) == 4 else None, T, label if name else "system")
    if callable(getattr(sys, "state_space", None)) and not all(hasattr(sys, k) for k in "ABC"):
        if own is None:
            raise InputError(f"{label!r} has state_space() but no sampling time (T or dt)")
        return _as_ss_arrays(*sys.state_space(), own, label)
    if all(hasattr(sys, k) for k in "ABC"):
        if own is None:
            raise InputError(f"{label!r} has A, B, C but no sampling time (T or dt); a continuous or unsampled "
                             "state space is not a discrete system")
        if own <= 0:
            raise InputError(f"{label!r} is sampled at {own}: a discrete system needs a sampling time > 0")
        return _as_ss_arrays(sys.A, sys.B, sys.C, getattr(sys, "D", None), own, label)
    if getattr(sys, "K", None) is not None:
        return _static_gain(sys.K, Tuse, label)
    raise NoStateSpace(f"{label!r} has no discrete state space: give an object with discretize(T), "
                       "as_linear_controller(), discrete A, B, C(, D) and T, an (A, B, C[, D]) tuple or a static "
                       "matrix")


# ------------------------------------------------------------------------------------------------ closed loop
_INPUT_NAMES = ("r", "d_u", "d_y", "v")
_OUTPUT_NAMES = ("y", "u")


@dataclass(frozen=True)
class ClosedLoopSystem:
    """A closed loop of :func:`interconnect`.

    Attributes
    ----------
    system : DiscreteSS
        State ``[x_p; x_c]``; inputs ``[r; d_u; d_y; v]`` (``p + m + p + p``); outputs ``[y; u]`` (``p + m``).
    plant : DiscreteSS
        The plant's state space (inputs ``u``, outputs ``y``).
    controller : DiscreteSS
        The controller with its decoupler, inputs ``[r; y]``, outputs ``u``.
    p, m : int
        Numbers of plant outputs and inputs.
    """

    system: DiscreteSS
    plant: DiscreteSS
    controller: DiscreteSS
    p: int
    m: int

    @property
    def T(self) -> float:
        """Sampling time (min)."""
        return self.system.T

    @property
    def poles(self) -> np.ndarray:
        """The closed-loop poles, eigenvalues of the loop's state matrix, shape (n_p + n_c,), complex."""
        return self.system.poles()

    @property
    def spectral_radius(self) -> float:
        """The largest pole modulus (0 for a loop without states)."""
        poles = self.poles
        return float(np.abs(poles).max()) if poles.size else 0.0

    @property
    def stable(self) -> bool:
        """True when every pole has modulus below ``1 - POLE_TOL``."""
        return self.spectral_radius < 1.0 - POLE_TOL

    def _slices(self, names: Sequence[str] | str | None, table: tuple[str, ...], sizes: tuple[int, ...],
                what: str) -> np.ndarray:
        if names is None:
            return np.arange(sum(sizes))
        names = (names,) if isinstance(names, str) else tuple(names)
        starts = np.concatenate([[0], np.cumsum(sizes)])
        out = []
        for nm in names:
            if nm not in table:
                raise InputError(f"{what} must be among {table}, got {nm!r}")
            i = table.index(nm)
            out.append(np.arange(starts[i], starts[i + 1]))
        return np.concatenate(out) if out else np.zeros(0, dtype=int)

    def channels(self, inputs: Sequence[str] | str | None = None,
                 outputs: Sequence[str] | str | None = None) -> DiscreteSS:
        """The loop from the named inputs (``"r"``, ``"d_u"``, ``"d_y"``, ``"v"``) to the named outputs (``"y"``,
        ``"u"``), e.g. ``channels("r")``: the loop from the reference to ``[y; u]``."""
        p, m = self.p, self.m
        ic = self._slices(inputs, _INPUT_NAMES, (p, m, p, p), "inputs")
        oc = self._slices(outputs, _OUTPUT_NAMES, (p, m), "outputs")
        return self.system.subsystem(ic, oc)

    def simulate(self, r: Any, d_u: Any = None, d_y: Any = None, v: Any = None,
                 x0: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """``(y, u)`` of the loop from rest (or the loop state ``x0``) for the samples ``r`` (N, p) and the
        optional disturbances ``d_u`` (N, m), ``d_y`` (N, p) and measurement noise ``v`` (N, p)."""
        r_arr = np.asarray(r, dtype=float)
        if r_arr.ndim != 2 or r_arr.shape[1] != self.p:
            raise InputError(f"r must have shape (N, p={self.p}), got {r_arr.shape}")
        N = r_arr.shape[0]

        def part(x: Any, k: int, label: str) -> np.ndarray:
            if x is None:
                return np.zeros((N, k))
            a = np.asarray(x, dtype=float)
            if a.shape != (N, k):
                raise InputError(f"{label} must have shape (N={N}, {k}), got {a.shape}")
            return a

        w = np.hstack([r_arr, part(d_u, self.m, "d_u"), part(d_y, self.p, "d_y"), part(v, self.p, "v")])
        out, _ = self.system.simulate(w, x0)
        return out[:, :self.p], out[:, self.p:]

    def sensitivities(self, w: Any = None, *, lines: tuple[Any, int] | None = None) -> Sensitivities:
        """``S``, ``H`` and ``T`` of this loop at the frequencies ``w`` (rad/min, ``z = e^{j w T}``) or on the DFT
        lines ``lines = (indices, Ns)`` (``z = e^{j 2 pi i / Ns}``); see :func:`sensitivities`."""
        if (w is None) == (lines is None):
            raise InputError("give exactly one of w (rad/min) and lines = (indices, Ns)")
        z = np.exp(1j * _frequencies(w) * self.T) if lines is None else _dft_z(*lines)
        lam = self.poles
        if lam.size and z.size and np.any(np.min(np.abs(z[:, None] - lam[None, :]), axis=1) < _NEAR_POLE):
            raise InputError("a requested frequency is within 1e-9 of a closed-loop pole: S and H are not computed "
                             "there (with more inputs than outputs, m > p, the loop keeps a marginal mode at z = 1, "
                             "DC, in the inputs' null direction; ask for lines off DC)")
        p, m = self.p, self.m
        G = self.system.subsystem(np.r_[0:p, p + m:2 * p + m, 2 * p + m:3 * p + m], np.arange(p))(z)
        return Sensitivities(S=G[:, :, p:2 * p], H=G[:, :, :p], T=-G[:, :, 2 * p:], z=z)


def _controller_ss(controller: Any, decoupler: Any, T: float | None, p: int) -> DiscreteSS:
    K = to_discrete(controller, T)
    if K.inputs == p:  # an error feedback e = r - y
        K = DiscreteSS(K.A, np.hstack([K.B, -K.B]), K.C, np.hstack([K.D, -K.D]), K.T, name=K.name)
    if K.inputs != 2 * p:
        raise InputError(f"controller state space takes {K.inputs} inputs; the plant has p = {p} outputs (needs 2p "
                         "inputs [r; y], or p for an error feedback)")
    return K if decoupler is None else K.series(decoupler)


def interconnect(plant: Any, controller: Any, decoupler: Any = None, T: float | None = None) -> ClosedLoopSystem:
    """The one closed-loop interconnection of a plant, a controller and an optional decoupler.

    Parameters
    ----------
    plant : object
        Anything :func:`to_discrete` takes (``p`` outputs, ``m`` inputs); feedthrough allowed.
    controller : object
        A controller :func:`to_discrete` takes: 2-DOF with the inputs ``[r; y]`` (``2p``; a
        :class:`~crident.formulations.controllers.LinearController`, the unconstrained MPC, a ``DiscretePI``) or an
        error feedback with ``p`` inputs (``u = K (r - y)``, e.g. a static matrix).
    decoupler : object, optional
        Applied after the controller (``u = D_ss K(z) ...``): a static matrix, a ``StaticGain`` or a system.
    T : float, optional
        Sampling time (min); default the controller's, else the plant's.

    Returns
    -------
    ClosedLoopSystem
        Inputs ``[r; d_u; d_y; v]``, outputs ``[y; u]`` (module notes).

    Raises
    ------
    InputError
        A missing state space (:class:`NoStateSpace`), sizes or sampling times that do not fit, or an algebraic
        loop ``I - D_y D_p`` (``I + K D_p`` for an error feedback) that is singular.
    """
    if T is None:
        Tc = getattr(controller, "T", None)
        T = float(Tc) if isinstance(Tc, (int, float, np.floating)) and not isinstance(Tc, bool) else None
    P = to_discrete(plant, T)
    p, m = P.outputs, P.inputs
    Kc = _controller_ss(controller, decoupler, P.T, p)
    if Kc.outputs != m:
        raise InputError(f"controller gives {Kc.outputs} controls; the plant has m = {m} inputs")
    Ap, Bp, Cp, Dp = P.A, P.B, P.C, P.D
    Ac, Cc = Kc.A, Kc.C
    Br, By = Kc.B[:, :p], Kc.B[:, p:]
    Dr, Dy = Kc.D[:, :p], Kc.D[:, p:]
    n_p, n_c = Ap.shape[0], Ac.shape[0]
    zpm, zpp = np.zeros((p, m)), np.zeros((p, p))
    # u = E ([Dy Cp, Cc] x + [Dr, Dy Dp, Dy, Dy] w), E = (I - Dy Dp)^-1, w = [r; d_u; d_y; v]
    Wx = np.hstack([Dy @ Cp, Cc])
    Ww = np.hstack([Dr, Dy @ Dp, Dy, Dy])
    if not P.strictly_proper:
        L = np.eye(m) - Dy @ Dp
        s = np.linalg.svd(L, compute_uv=False)
        if s.size and s[-1] <= 1e-12 * max(1.0, s[0]):
            raise InputError(f"the loop of {P.name!r} and {Kc.name!r} has a singular algebraic loop I + K D_p "
                             f"(I - D_y D_p has smallest singular value {s[-1]:.3g}): the control u(k) is not "
                             "determined by the plant's feedthrough")
        Wx = np.linalg.solve(L, Wx)
        Ww = np.linalg.solve(L, Ww)
    # y = [Cp, 0] x + Dp u + [0, Dp, I, 0] w
    Yx = np.hstack([Cp, np.zeros((p, n_c))]) + Dp @ Wx
    Yw = Dp @ Ww + np.hstack([zpp, Dp, np.eye(p), zpp])
    A = np.zeros((n_p + n_c, n_p + n_c))
    A[:n_p, :n_p] = Ap
    A[:n_p] += Bp @ Wx
    A[n_p:, n_p:] = Ac
    A[n_p:] += By @ Yx
    B = np.vstack([Bp @ Ww + np.hstack([np.zeros((n_p, p)), Bp, np.zeros((n_p, 2 * p))]),
                   np.hstack([Br, np.zeros((n_c, m + 2 * p))]) + By @ (Yw + np.hstack([zpp, zpm, zpp, np.eye(p)]))])
    C = np.vstack([Yx, Wx])
    D = np.vstack([Yw, Ww])
    system = DiscreteSS(A, B, C, D, P.T, name=f"loop of {P.name} and {Kc.name}")
    return ClosedLoopSystem(system=system, plant=P, controller=Kc, p=p, m=m)


# ------------------------------------------------------------------------------------------------ sensitivities
@dataclass(frozen=True)
class Sensitivities:
    """Output-side sensitivities of a loop at the points ``z`` (each ``(n, p, p)`` complex).

    Attributes
    ----------
    S : ndarray
        ``(I + P K_y)^-1``: output disturbance ``d_y`` to ``y`` (the thesis' ``S~``).
    H : ndarray
        Setpoint ``r`` to ``y``: ``S P K_r``, which is ``P C (I + P C)^-1`` for a 1-DOF loop (the thesis' ``H~``).
    T : ndarray
        The complementary sensitivity ``P K_y (I + P K_y)^-1 = I - S`` (minus the map from the measurement noise
        ``v`` to ``y``); equal to ``H`` for a 1-DOF loop.
    z : ndarray, shape (n,)
        The points (``e^{j w T}`` or ``e^{j 2 pi i / Ns}``).
    """

    S: np.ndarray
    H: np.ndarray
    T: np.ndarray
    z: np.ndarray

    def __iter__(self) -> Iterator[np.ndarray]:
        """``S, H, T = sensitivities(...)``."""
        return iter((self.S, self.H, self.T))


def sensitivities(plant: Any, controller: Any, w: Any = None, *, lines: tuple[Any, int] | None = None,
                  decoupler: Any = None, T: float | None = None) -> Sensitivities:
    """``S``, ``H`` and ``T`` of the loop of :func:`interconnect` at frequencies or DFT lines.

    They come from the closed-loop state space, so they are finite where the controller has its integrator
    (``S(1) = 0``, ``H(1) = I`` for an offset-free stable loop).

    Parameters
    ----------
    plant, controller, decoupler, T
        As :func:`interconnect`.
    w : array_like, shape (nw,), optional
        Frequencies (rad/min), ``z = e^{j w T}``.
    lines : (indices, Ns), optional
        DFT lines, ``z = e^{j 2 pi i / Ns}`` (give exactly one of ``w`` and ``lines``).

    Returns
    -------
    Sensitivities
        ``S``, ``H``, ``T`` each ``(n, p, p)``.

    Raises
    ------
    InputError
        As :func:`interconnect`, neither or both of ``w`` and ``lines``, or a point within 1e-9 of a closed-loop
        pole.
    """
    return interconnect(plant, controller, decoupler, T).sensitivities(w, lines=lines)


def loop_sensitivity(P: Any, Ky: Any, w: Any = None) -> np.ndarray:
    """``S = (I + P K_y)^-1`` per line from the responses ``P`` (n, p, m) and ``K_y`` (n, m, p).

    For loops known by their responses only (a controller with ``line_response``/``loop_responses``); a loop with
    state spaces is better served by :func:`sensitivities` (finite at a controller's integrator).

    Raises
    ------
    InputError
        Shapes that do not fit, or ``I + P K_y`` singular (condition above 1e14) on a line (named, with its
        frequency when ``w`` is given).
    """
    Pv, Kv = np.asarray(P, dtype=complex), np.asarray(Ky, dtype=complex)
    if Pv.ndim != 3 or Kv.ndim != 3 or Pv.shape[0] != Kv.shape[0] or Kv.shape[1:] != Pv.shape[:0:-1]:
        raise InputError(f"P must be (n, p, m) and K_y (n, m, p) on the same lines, got {Pv.shape} and {Kv.shape}")
    L = np.eye(Pv.shape[1])[None] + Pv @ Kv
    cond = np.linalg.cond(L) if L.shape[0] else np.zeros(0)
    if np.any(cond > 1e14):
        bad = int(np.argmax(cond))
        at = "" if w is None else f" (w = {np.asarray(w, dtype=float).reshape(-1)[bad]:.6g} rad/min)"
        raise InputError(f"controller: I + P~ K_y is singular on line {bad}{at}; the loop has no sensitivity there")
    return np.linalg.inv(L)


# ------------------------------------------------------------------------------------------------ LFT
def _lft_stack(N: np.ndarray, Delta: np.ndarray, kind: str) -> np.ndarray:
    a, b = Delta.shape[-2:]  # Delta maps b signals (out of N) to a signals (into N)
    rows, cols = N.shape[-2:]
    if b > rows or a > cols:
        raise InputError(f"lft: Delta of shape ({a}, {b}) does not fit N of shape ({rows}, {cols})")
    single = N.ndim == 2 and Delta.ndim == 2
    n = max(N.shape[0] if N.ndim == 3 else 1, Delta.shape[0] if Delta.ndim == 3 else 1)
    Nb = np.broadcast_to(N if N.ndim == 3 else N[None], (n, rows, cols))
    Db = np.broadcast_to(Delta if Delta.ndim == 3 else Delta[None], (n, a, b))
    if kind == "lower":  # the loop is the last b outputs and a inputs
        N11, N12 = Nb[:, :rows - b, :cols - a], Nb[:, :rows - b, cols - a:]
        N21, N22 = Nb[:, rows - b:, :cols - a], Nb[:, rows - b:, cols - a:]
    else:  # the first ones; F_u = N22 + N21 Delta (I - N11 Delta)^-1 N12 in the names of the lower form
        N11, N12 = Nb[:, b:, a:], Nb[:, b:, :a]
        N21, N22 = Nb[:, :b, a:], Nb[:, :b, :a]
    L = np.eye(b)[None] - N22 @ Db
    cond = np.linalg.cond(L) if n and b else np.zeros(n)
    bad = np.flatnonzero(~np.isfinite(cond) | (cond > 1e12))
    if bad.size:
        which = "N22" if kind == "lower" else "N11"
        raise InputError(f"lft: I - {which} Delta is singular (condition > 1e12) on the lines "
                         f"{[int(i) for i in bad[:8]]}: the interconnection is not well posed there")
    M = N11 + N12 @ Db @ np.linalg.solve(L, N21)
    return M[0] if single else M


def lft(N: Any, Delta: Any, kind: str = "lower", T: float | None = None) -> Any:
    """The linear fractional transformation of ``N`` closed by ``Delta`` (the ``N``-``Delta`` interconnection).

    ``N`` maps ``[w; u_D]`` to ``[z; y_D]`` and ``u_D = Delta y_D`` closes it.  The partition is read off
    ``Delta``'s shape ``(a, b)``: ``Delta`` takes ``b`` outputs of ``N`` and feeds ``a`` inputs.

    * ``kind="lower"``: the last ``b`` outputs and last ``a`` inputs of ``N`` are the loop's,
      ``F_l = N11 + N12 Delta (I - N22 Delta)^-1 N21``;
    * ``kind="upper"``: the first ones, ``F_u = N22 + N21 Delta (I - N11 Delta)^-1 N12``.

    Parameters
    ----------
    N : array_like, shape (r, c) or (n, r, c), or a system
        Complex matrices (one per line) or anything :func:`to_discrete` takes.
    Delta : array_like, shape (a, b) or (n, a, b), or a system
        Matrices (broadcast over the lines) or, with a system ``N``, a system or static matrix.
    kind : {"lower", "upper"}
    T : float, optional
        Sampling time for systems that carry none (tuples, static matrices).

    Returns
    -------
    ndarray or DiscreteSS
        ``(r - b, c - a)`` per line (the stack's shape), or the closed system (state ``[x_N; x_Delta]``).

    Raises
    ------
    InputError
        An unknown ``kind``, shapes that do not fit, or ``I - N22 Delta`` (``I - N11 Delta``) singular: on a
        line (named) for matrices, in the feedthrough (an ill-posed algebraic loop) for systems.
    """
    if kind not in ("lower", "upper"):
        raise InputError(f"lft: kind must be 'lower' or 'upper', got {kind!r}")
    is_sys = isinstance(N, DiscreteSS) or callable(getattr(N, "discretize", None)) or hasattr(N, "A") \
        or isinstance(N, tuple)
    if not is_sys:
        Nv, Dv = np.asarray(N, dtype=complex), np.asarray(Delta, dtype=complex)
        if Nv.ndim not in (2, 3) or Dv.ndim not in (2, 3):
            raise InputError(f"lft: N and Delta must be matrices or (lines, rows, cols) stacks, got {Nv.shape} and "
                             f"{Dv.shape}")
        if Nv.ndim == 3 and Dv.ndim == 3 and Nv.shape[0] != Dv.shape[0]:
            raise InputError(f"lft: N has {Nv.shape[0]} lines, Delta {Dv.shape[0]}")
        if not (np.all(np.isfinite(Nv)) and np.all(np.isfinite(Dv))):
            raise InputError("lft: N and Delta must be finite")
        return _lft_stack(Nv, Dv, kind)
    Ns = to_discrete(N, T)
    Ds = to_discrete(Delta, Ns.T)
    a, b = Ds.outputs, Ds.inputs
    r, c = Ns.outputs, Ns.inputs
    if b > r or a > c:
        raise InputError(f"lft: Delta with {a} outputs and {b} inputs does not fit N with {r} outputs and {c} inputs")
    if kind == "lower":
        zo, yo, wi, ui = np.arange(r - b), np.arange(r - b, r), np.arange(c - a), np.arange(c - a, c)
    else:
        zo, yo, wi, ui = np.arange(b, r), np.arange(b), np.arange(a, c), np.arange(a)
    A, B, C, D = Ns.A, Ns.B, Ns.C, Ns.D
    B1, B2, C1, C2 = B[:, wi], B[:, ui], C[zo], C[yo]
    D11, D12, D21, D22 = D[np.ix_(zo, wi)], D[np.ix_(zo, ui)], D[np.ix_(yo, wi)], D[np.ix_(yo, ui)]
    Ad, Bd, Cd, Dd = Ds.A, Ds.B, Ds.C, Ds.D
    L = np.eye(b) - D22 @ Dd
    s = np.linalg.svd(L, compute_uv=False)
    if s.size and s[-1] <= 1e-12 * max(1.0, s[0]):
        which = "D22" if kind == "lower" else "D11"
        raise InputError(f"lft: I - {which} D_Delta is singular (smallest singular value {s[-1]:.3g}): the "
                         "interconnection has an ill-posed algebraic loop")
    n1, n2 = A.shape[0], Ad.shape[0]
    # y_D = Li (C2 x + D22 Cd xd + D21 w), u_D = Cd xd + Dd y_D
    Yx = np.linalg.solve(L, np.hstack([C2, D22 @ Cd]))
    Yw = np.linalg.solve(L, D21)
    Ux = np.hstack([np.zeros((a, n1)), Cd]) + Dd @ Yx
    Uw = Dd @ Yw
    Acl = np.zeros((n1 + n2, n1 + n2))
    Acl[:n1, :n1] = A
    Acl[:n1] += B2 @ Ux
    Acl[n1:, n1:] = Ad
    Acl[n1:] += Bd @ Yx
    Bcl = np.vstack([B1 + B2 @ Uw, Bd @ Yw])
    Ccl = np.hstack([C1, np.zeros((zo.size, n2))]) + D12 @ Ux
    Dcl = D11 + D12 @ Uw
    return DiscreteSS(Acl, Bcl, Ccl, Dcl, Ns.T, name=f"lft({Ns.name}, {Ds.name})")
