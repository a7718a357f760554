"""Robustness conditions on frequency lines (thesis Chapter 4, Sections 2, 4 and 5).

Everything is evaluated per line on the nominal model's response ``P~`` (an estimate, ``(lines, p, m)``) and
the controller's ``C`` (``(lines, m, p)``, the feedback ``u = -C y``), with ``S = (I + P~ C)^-1``,
``H = P~ C S`` and ``C S = P~^-1 H``.

Weights: :func:`performance_weight` ``W_p = (s/M_s + w_b)/(s + w_b eps)`` ((4.6), (4.63); (4.116) is
:func:`weight_4_116`) and :func:`input_weight` ``W_u = (s + w_bc/M_u)/(eps_1 s + w_bc)`` (4.65), continuous
weights evaluated at ``s = j w`` on the lines.

Unstructured (one full perturbation):

* :func:`robust_stability`: output multiplicative ``sigma(H) l_O < 1`` (4.48)-(4.49), input multiplicative
  ``sigma(C S P~) l_I < 1`` (4.52)-(4.53) or its conservative ``kappa(P~) sigma(H) l_I < 1`` (4.55), additive
  ``sigma(C S) l_a < 1`` (4.58)-(4.59) (the printed ``l_I`` of (4.59) read ``l_a``).  Each is necessary and
  sufficient for its full-block set (Theorem 4.1), apart from (4.55).
* :func:`robust_performance`: the sufficient sums (4.67), (4.69), (4.71),
  ``sigma(W_p S) + sigma(W_u C S) + {sigma(l_O H), kappa sigma(l_I H), sigma(l_a C S)} < 1``.
* :func:`nominal_performance`: ``sigma(W_p S)`` and ``sigma(W_u C S)``, (4.60)-(4.64).

Structured (``mu``, Section 5), on the ``N``-``Delta`` interconnection of :func:`rp_interconnection`: the
generalized plant ``G`` of the additive set ``P = P~ + E Delta L`` ((4.17)-(4.21), with the product read
``E Delta L``, chapter notes §2.4) and the weights, closed by the controller with
:func:`crident.systems.lft`, is ``M`` of (4.86) (the typos of (4.85) corrected).  The disturbance enters twice,
once through ``Delta_u`` and once through ``Delta_p``, as in (4.86).  :func:`structured_rs` is
``mu(-L C S E)`` with ``p m`` complex scalars (``structure="elementwise"``) or one full block
(``"lumped"``: ``L = l_a I``, ``E = I``); :func:`structured_rp` adds the full performance blocks.  The SISO
measure (4.3) is :func:`siso_rp_measure`, the sufficient bounds (4.5) :func:`braatz_bounds`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from crident.errors import InputError, require_finite
from crident.robust.uncertainty import UncertaintyBound

KINDS = ("additive", "output", "input")
"""Unstructured uncertainty descriptions (4.7)-(4.9)."""

STRUCTURES = ("elementwise", "lumped")
"""``p m`` complex scalars ((4.16)-(4.21)) or one full additive block ((4.13))."""


# ------------------------------------------------------------------------------------------------- weights
@dataclass(frozen=True)
class Weight:
    """A first-order continuous weight ``W(s) = (b1 s + b0) / (a1 s + a0)``.

    Attributes
    ----------
    b1, b0, a1, a0 : float
        Coefficients (``s`` in rad/min).
    name : str
        What it weighs and the equation.
    """

    b1: float
    b0: float
    a1: float
    a0: float
    name: str = "W"

    def __call__(self, s: Any) -> NDArray[np.complex128]:
        """``W(s)`` at complex points ``s``."""
        s = np.asarray(s, dtype=complex)
        return (self.b1 * s + self.b0) / (self.a1 * s + self.a0)

    def frequency_response(self, w: Any) -> NDArray[np.complex128]:
        """``W(j w)`` at frequencies ``w`` (rad/min), shape of ``w``."""
        return self(1j * np.asarray(w, dtype=float))

    def on_lines(self, indices: Any, Ns: int, T: float) -> NDArray[np.complex128]:
        """``W(j w_k)`` on DFT bins, ``w_k = 2 pi k / (Ns T)``, shape ``(lines,)``."""
        return self.frequency_response(2 * np.pi * np.asarray(indices, dtype=float) / (Ns * T))

    def to_dict(self) -> dict[str, Any]:
        """``{name, b1, b0, a1, a0}``."""
        return {"name": self.name, "b1": self.b1, "b0": self.b0, "a1": self.a1, "a0": self.a0}


def performance_weight(Ms: float, wb: float, eps: float = 0.0) -> Weight:
    """``W_p = (s/M_s + w_b) / (s + w_b eps)``, (4.63) (and (4.6) with ``M_p``, ``w_B*``, ``A = eps``).

    Parameters
    ----------
    Ms : float
        Peak sensitivity allowed, ``> 0`` (``|W_p(j inf)| = 1/M_s``).
    wb : float
        Bandwidth, rad/min, ``> 0``.
    eps : float
        Steady-state bound ``|S(0)| <= eps``, ``>= 0`` (``0``: an integrator in the weight).
    """
    Ms = require_finite("Ms", Ms, positive=True)
    wb = require_finite("wb", wb, positive=True)
    eps = require_finite("eps", eps, nonnegative=True)
    return Weight(1.0 / Ms, wb, 1.0, wb * eps, name=f"W_p (4.63): M_s={Ms:g}, w_b={wb:g}, eps={eps:g}")


def input_weight(Mu: float, wbc: float, eps1: float) -> Weight:
    """``W_u = (s + w_bc/M_u) / (eps_1 s + w_bc)``, (4.65), on ``C S = P~^-1 H``.

    Parameters
    ----------
    Mu : float
        Largest gain of ``C S`` allowed at low frequency, ``> 0`` (``|W_u(0)| = 1/M_u``).
    wbc : float
        Controller bandwidth, rad/min, ``> 0``.
    eps1 : float
        High-frequency bound on ``|C S|``, ``> 0`` (``|W_u(j inf)| = 1/eps_1``).
    """
    Mu = require_finite("Mu", Mu, positive=True)
    wbc = require_finite("wbc", wbc, positive=True)
    eps1 = require_finite("eps1", eps1, positive=True)
    return Weight(1.0, wbc / Mu, eps1, wbc, name=f"W_u (4.65): M_u={Mu:g}, w_bc={wbc:g}, eps_1={eps1:g}")


def weight_4_116() -> Weight:
    """The case study's ``W_p = (0.25 s + 0.001)/(s + 1e-9)`` (4.116): (4.63) with ``M_s = 4``, ``w_b = 0.001``,
    ``eps = 1e-6`` (the printed ``1.0^-9`` read ``1e-9``)."""
    return performance_weight(4.0, 0.001, 1e-6)


def _weight_values(W: Any, n: int, w: NDArray[np.float64] | None, name: str) -> NDArray[np.complex128]:
    """A weight as ``(lines,)`` complex values: a :class:`Weight` (needs frequencies) or an array."""
    if W is None:
        return np.zeros(n, dtype=complex)
    if isinstance(W, Weight):
        if w is None:
            raise InputError(f"{name}: a Weight needs the lines' frequencies (pass w=, rad/min)")
        return W.frequency_response(w)
    v = np.asarray(W, dtype=complex)
    if v.ndim == 0:
        v = np.full(n, v)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be a Weight or finite values of shape (lines={n},), got shape {v.shape}")
    return v


# ---------------------------------------------------------------------------------------------- the loop
@dataclass(frozen=True)
class Loop:
    """The nominal loop on lines: ``P`` (lines, p, m), ``C`` (lines, m, p), ``S``, ``H = P C S``, ``CS = C S``.

    Build it with :func:`loop_lines`.  ``w`` (rad/min) is kept for the weights when known.
    """

    P: NDArray[np.complex128]
    C: NDArray[np.complex128]
    S: NDArray[np.complex128]
    H: NDArray[np.complex128]
    CS: NDArray[np.complex128]
    w: NDArray[np.float64] | None = None

    @property
    def lines(self) -> int:
        """Number of lines."""
        return self.P.shape[0]


def _complex_stack(name: str, X: Any, shape: tuple[int | None, ...]) -> NDArray[np.complex128]:
    A = np.asarray(X, dtype=complex)
    if A.ndim == 2 and len(shape) == 3:
        A = A[None]
    if A.ndim != len(shape) or any(s is not None and a != s for a, s in zip(A.shape, shape, strict=True)):
        raise InputError(f"{name} must have shape {tuple('n' if s is None else s for s in shape)} "
                         f"(lines, rows, cols), got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise InputError(f"{name} must be finite on every line (nan/inf found; undefined elements need a policy: "
                         f"spa_bounds on a common grid or interpolate_bounds)")
    return A


def loop_lines(P: Any, C: Any, w: Any = None) -> Loop:
    """The nominal loop ``S = (I + P C)^-1`` per line.

    Parameters
    ----------
    P : array_like of complex, shape (lines, p, m), or FrequencyResponse / UncertaintyBound
        The nominal response (every element defined).
    C : array_like of complex, shape (lines, m, p), or a controller
        The feedback controller on the same lines (``u = -C y``).  With ``P`` a response or a bound, a controller
        object is evaluated on its lines: ``Ky`` of ``loop_responses(indices, Ns, T)`` (the 2-DOF protocol,
        ``u = Kr r - Ky y``) or ``line_response(indices, Ns, T)`` (1-DOF, ``u = C (r - y)``).
    w : array_like, shape (lines,), optional
        Frequencies, rad/min (taken from ``P`` when it is a response or a bound).
    """
    if isinstance(P, UncertaintyBound):
        P = P.estimate
    if hasattr(P, "response") and hasattr(P, "frequencies"):
        w = P.frequencies if w is None else w
        if hasattr(C, "loop_responses"):
            C = C.loop_responses(P.indices, P.Ns, P.T)[1]
        elif hasattr(C, "line_response"):
            C = C.line_response(P.indices, P.Ns, P.T)
        P = P.response
    Pa = _complex_stack("P", P, (None, None, None))
    n, p, m = Pa.shape
    Ca = _complex_stack("C", C, (n, m, p))
    wv = None if w is None else np.asarray(w, dtype=float)
    if wv is not None and wv.shape != (n,):
        raise InputError(f"w must have shape (lines={n},), got {wv.shape}")
    Ip = np.eye(p)
    R = Ip + Pa @ Ca
    if np.any(np.abs(np.linalg.det(R)) < 1e-12):
        bad = np.flatnonzero(np.abs(np.linalg.det(R)) < 1e-12)
        raise InputError(f"C: I + P C is singular on line(s) {bad[:5].tolist()} (no nominal loop there)")
    S = np.linalg.inv(R)
    CS = Ca @ S
    return Loop(Pa, Ca, S, Pa @ CS, CS, wv)


def _smax(X: NDArray[np.complex128]) -> NDArray[np.float64]:
    return np.linalg.svd(X, compute_uv=False)[..., 0]


def _radius(bound: Any, n: int, name: str = "bound") -> NDArray[np.float64]:
    """A scalar bound per line: an :class:`UncertaintyBound` (its joint Frobenius radius, every line full) or
    values ``(lines,)`` / a scalar."""
    if isinstance(bound, UncertaintyBound):
        bound.require_full()
        v = bound.joint
    else:
        v = np.asarray(bound, dtype=float)
        if v.ndim == 0:
            v = np.full(n, float(v))
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"{name} must be finite radii >= 0 of shape (lines={n},), got shape {np.shape(v)}")
    return v


def multiplicative_from_additive(P: Any, la: Any, side: str = "output") -> NDArray[np.float64]:
    """``l_O`` (or ``l_I``) ``= l_a / sigma_min(P~)`` per line, an over-bound of ``sigma((P - P~) P~^-1)`` (or
    ``sigma(P~^-1 (P - P~))``) for a square ``P~`` when ``sigma(P - P~) <= l_a``."""
    if side not in ("output", "input"):
        raise InputError(f"side must be 'output' or 'input', got {side!r}")
    Pa = _complex_stack("P", P, (None, None, None))
    if Pa.shape[1] != Pa.shape[2]:
        raise InputError(f"P must be square for a multiplicative bound, got {Pa.shape[1:]}")
    smin = np.linalg.svd(Pa, compute_uv=False)[:, -1]
    return _radius(la, Pa.shape[0], "la") / smin


# ---------------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ConditionResult:
    """A per-line condition ``value < 1``.

    Attributes
    ----------
    name : str
        The condition and its equation.
    values : ndarray of float, shape (lines,)
        The left-hand side per line.
    terms : dict of str to ndarray
        The parts summed into ``values`` (robust performance), each ``(lines,)``.
    w : ndarray or None
        Frequencies, rad/min.
    """

    name: str
    values: NDArray[np.float64]
    terms: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    w: NDArray[np.float64] | None = None

    @property
    def holds(self) -> NDArray[np.bool_]:
        """``values < 1`` per line."""
        return self.values < 1.0

    @property
    def satisfied(self) -> bool:
        """Whether the condition holds on every line."""
        return bool(np.all(self.holds))

    @property
    def worst(self) -> float:
        """The largest value (the condition's margin is ``1 - worst``)."""
        return float(np.max(self.values))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: name, values, terms, w, satisfied, worst."""
        return {"name": self.name, "values": self.values.tolist(),
                "terms": {k: v.tolist() for k, v in self.terms.items()},
                "w": None if self.w is None else self.w.tolist(), "satisfied": self.satisfied, "worst": self.worst}


def _kind(kind: Any) -> str:
    if kind not in KINDS:
        raise InputError(f"kind must be one of {KINDS} (uncertainty description), got {kind!r}")
    return str(kind)


def robust_stability(loop: Loop, bound: Any, kind: str = "additive", *, conservative: bool = False
                     ) -> ConditionResult:
    """Unstructured robust stability per line, (4.48)-(4.59).

    Parameters
    ----------
    loop : Loop
        The nominal loop (:func:`loop_lines`).
    bound : UncertaintyBound or array_like, shape (lines,)
        ``l_a`` (a bound's joint radius), ``l_O`` or ``l_I`` by ``kind``.
    kind : {"additive", "output", "input"}
        ``sigma(C S) l_a``, ``sigma(H) l_O`` or ``sigma(C S P~) l_I``.
    conservative : bool
        For ``kind="input"``: ``kappa(P~) sigma(H) l_I`` (4.55) instead of (4.53).
    """
    kind = _kind(kind)
    ell = _radius(bound, loop.lines)
    if kind == "additive":
        v, name = _smax(loop.CS) * ell, "additive RS sigma(P^-1 H) l_a < 1 (4.59)"
    elif kind == "output":
        v, name = _smax(loop.H) * ell, "output multiplicative RS sigma(H) l_O < 1 (4.49)"
    elif conservative:
        sv = np.linalg.svd(loop.P, compute_uv=False)
        v, name = sv[:, 0] / sv[:, -1] * _smax(loop.H) * ell, "input multiplicative RS kappa(P) sigma(H) l_I < 1 (4.55)"
    else:
        v, name = _smax(loop.CS @ loop.P) * ell, "input multiplicative RS sigma(H_I) l_I < 1 (4.53)"
    return ConditionResult(name, v, {}, loop.w)


def nominal_performance(loop: Loop, Wp: Any, Wu: Any = None) -> ConditionResult:
    """``sigma(W_p S) + sigma(W_u C S)`` per line (each ``< 1`` is (4.60)/(4.61); ``terms`` has both)."""
    wp = np.abs(_weight_values(Wp, loop.lines, loop.w, "Wp"))
    wu = np.abs(_weight_values(Wu, loop.lines, loop.w, "Wu"))
    t = {"WpS": wp * _smax(loop.S), "WuCS": wu * _smax(loop.CS)}
    return ConditionResult("nominal performance sigma(W_p S) + sigma(W_u C S) (4.60)-(4.64)", t["WpS"] + t["WuCS"],
                           t, loop.w)


def robust_performance(loop: Loop, bound: Any, Wp: Any, Wu: Any = None, kind: str = "additive") -> ConditionResult:
    """The sufficient robust-performance sums (4.67) output, (4.69) input, (4.71) additive.

    Parameters
    ----------
    loop : Loop
    bound : UncertaintyBound or array_like, shape (lines,)
        ``l_a``, ``l_O`` or ``l_I`` by ``kind``.
    Wp, Wu : Weight or array_like, shape (lines,)
        Scalar weights on ``S`` and ``C S`` (``Wu=None``: no ``W_u`` term, the case study's choice).
    kind : {"additive", "output", "input"}
    """
    kind = _kind(kind)
    ell = _radius(bound, loop.lines)
    base = nominal_performance(loop, Wp, Wu).terms
    if kind == "additive":
        unc, name = ell * _smax(loop.CS), "additive RP (4.71)"
    elif kind == "output":
        unc, name = ell * _smax(loop.H), "output multiplicative RP (4.67)"
    else:
        sv = np.linalg.svd(loop.P, compute_uv=False)
        unc, name = sv[:, 0] / sv[:, -1] * ell * _smax(loop.H), "input multiplicative RP (4.69)"
    terms = {**base, "uncertainty": unc}
    return ConditionResult(name + ": sigma(W_p S) + sigma(W_u C S) + uncertainty term < 1",
                           base["WpS"] + base["WuCS"] + unc, terms, loop.w)


# --------------------------------------------------------------------------------------------- SISO (4.3)
def siso_rp_measure(p: Any, c: Any, lm: Any, wp: Any) -> NDArray[np.float64]:
    """``mu* = |eta* l_m| + |eps* w_P|`` per line (4.3), ``eps* = 1/(1 + p c)``, ``eta* = p c eps*``.

    Parameters
    ----------
    p, c : array_like of complex, shape (lines,)
        The model's and the controller's responses.
    lm : array_like of float, shape (lines,)
        Multiplicative radius (4.2), ``>= 0``.
    wp : array_like of complex, shape (lines,)
        ``w_P`` on the lines (e.g. ``performance_weight(2, 0.1).frequency_response(w)``, (4.6)).

    Returns
    -------
    ndarray, shape (lines,)
        The exact ``mu`` of the rank-one RP matrix with two complex scalar blocks; ``sup < 1`` is robust
        performance ((4.4) for every plant of the set).
    """
    p, c, wp = (np.atleast_1d(np.asarray(x, dtype=complex)) for x in (p, c, wp))
    lm = np.atleast_1d(np.asarray(lm, dtype=float))
    if not (p.shape == c.shape == wp.shape == lm.shape) or p.ndim != 1:
        raise InputError(f"p, c, lm and wp must be 1-D of one length, got {p.shape}, {c.shape}, {lm.shape}, "
                         f"{wp.shape}")
    if not all(np.all(np.isfinite(x)) for x in (p, c, wp, lm)) or np.any(lm < 0):
        raise InputError("p, c, wp must be finite and lm finite >= 0")
    eps = 1.0 / (1.0 + p * c)
    return np.abs(p * c * eps) * lm + np.abs(eps * wp)


def braatz_bounds(lm: Any, wp: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The sufficient SISO bounds (4.5): ``|eta*| < (1 - |w_P|)/(|w_P| + l_m)`` and
    ``|eps*| < (1 - l_m)/(|w_P| + l_m)``, per line (``(eta_bound, eps_bound)``; negative where none exists)."""
    lm = np.asarray(lm, dtype=float)
    a = np.abs(np.asarray(wp, dtype=complex))
    return (1.0 - a) / (a + lm), (1.0 - lm) / (a + lm)


# ------------------------------------------------------------------------------------ structured (mu)
@dataclass(frozen=True)
class Interconnection:
    """The ``M`` matrices of an ``M``-``Delta`` structure per line and the block structure.

    Attributes
    ----------
    M : ndarray of complex, shape (lines, rows, cols)
    blocks : ndarray of int, shape (K, 2)
        ``mussv`` rows (:class:`crident.robust.structure.BlockStructure`): ``[1, 1]`` complex scalars,
        ``[r, c]`` full blocks.
    labels : tuple of str
        What each block is (``"delta_ij"``, ``"Delta_a"``, ``"Delta_u"``, ``"Delta_p"``).
    w : ndarray or None
        Frequencies, rad/min.
    """

    M: NDArray[np.complex128]
    blocks: NDArray[np.int64]
    labels: tuple[str, ...]
    w: NDArray[np.float64] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``blocks``, ``labels``, ``w`` and ``M`` as ``{real, imag}`` nested lists (lines, rows, cols)."""
        return {"blocks": self.blocks.tolist(), "labels": list(self.labels),
                "w": None if self.w is None else self.w.tolist(),
                "M": {"real": self.M.real.tolist(), "imag": self.M.imag.tolist()}}


def _structure(loop: Loop, bound: Any, structure: str) -> tuple[NDArray[Any], NDArray[Any], list[list[int]],
                                                                 list[str]]:
    """``L`` (lines, nz, m) and ``E`` (p, nw) of the additive set and the uncertainty blocks."""
    if structure not in STRUCTURES:
        raise InputError(f"structure must be one of {STRUCTURES}, got {structure!r}")
    n, p, m = loop.P.shape
    if structure == "lumped":
        la = _radius(bound, n, "bound")
        L = la[:, None, None] * np.eye(m)[None]
        return L, np.eye(p), [[p, m]], ["Delta_a"]
    if isinstance(bound, UncertaintyBound):
        bound.require_full()
        r = bound.radius
    else:
        r = np.asarray(bound, dtype=float)
    if r.shape != (n, p, m) or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise InputError(f"bound: elementwise radii must be finite >= 0 of shape (lines, p, m) = {(n, p, m)}, "
                         f"got {np.shape(r)}")
    # column-major order (4.20): delta_11..delta_p1, delta_12, ..: L = blockdiag(l_1..l_m), E = [I .. I]
    L = np.zeros((n, p * m, m))
    for j in range(m):
        L[:, j * p:(j + 1) * p, j] = r[:, :, j]
    E = np.tile(np.eye(p), (1, m))
    labels = [f"delta_{i + 1}{j + 1}" for j in range(m) for i in range(p)]
    return L, E, [[1, 1]] * (p * m), labels


def rp_interconnection(loop: Loop, bound: Any, Wp: Any = None, Wu: Any = None, structure: str = "elementwise"
                       ) -> Interconnection:
    """``M`` of (4.86) per line, built as the generalized plant closed by the controller (:func:`crident.systems.lft`).

    The generalized plant maps ``[w; d_u; d_p; u]`` to ``[z; z_u; e; y]`` with ``y = P~ u + E w + d_u + d_p``,
    ``z = L u``, ``z_u = W_u u``, ``e = W_p y``; the lower LFT with ``u = -C y`` gives
    ``M = [-L C S; -W_u C S; W_p S] [E I I]`` on the columns present.  ``Wp=None`` drops the ``e`` row and the
    ``d_p`` column (robust stability only), ``Wu=None`` the ``z_u``/``d_u`` pair.

    Parameters
    ----------
    loop : Loop
    bound : UncertaintyBound or array_like
        Elementwise radii ``(lines, p, m)`` (``structure="elementwise"``) or one ``l_a`` per line (``"lumped"``).
    Wp, Wu : Weight or array_like, shape (lines,), optional
    structure : {"elementwise", "lumped"}

    Returns
    -------
    Interconnection
    """
    from crident.systems import lft

    n, p, m = loop.P.shape
    L, E, blocks, labels = _structure(loop, bound, structure)
    nz, nw = L.shape[1], E.shape[1]
    wp = None if Wp is None else _weight_values(Wp, n, loop.w, "Wp")
    wu = None if Wu is None else _weight_values(Wu, n, loop.w, "Wu")
    # outputs [z; z_u; e; y], inputs [w; d_u; d_p; u]
    rows = [nz] + ([m] if wu is not None else []) + ([p] if wp is not None else []) + [p]
    cols = [nw] + ([p] if wu is not None else []) + ([p] if wp is not None else []) + [m]
    G = np.zeros((n, sum(rows), sum(cols)), dtype=complex)
    ro = np.cumsum([0, *rows])
    co = np.cumsum([0, *cols])
    y_in = np.concatenate([np.broadcast_to(E, (n, p, nw))] + [np.broadcast_to(np.eye(p), (n, p, p))] *
                          (len(cols) - 2), axis=2)  # y from [w; d_u; d_p]
    G[:, :nz, co[-2]:] = L  # z = L u
    r = 1
    if wu is not None:
        G[:, ro[r]:ro[r + 1], co[-2]:] = wu[:, None, None] * np.eye(m)  # z_u = W_u u
        r += 1
    if wp is not None:
        G[:, ro[r]:ro[r + 1], :co[-2]] = wp[:, None, None] * y_in  # e = W_p y
        G[:, ro[r]:ro[r + 1], co[-2]:] = wp[:, None, None] * loop.P
    G[:, ro[-2]:, :co[-2]] = y_in  # y
    G[:, ro[-2]:, co[-2]:] = loop.P
    M = lft(G, -loop.C, kind="lower")
    if wu is not None:
        blocks, labels = [*blocks, [p, m]], [*labels, "Delta_u"]
    if wp is not None:
        blocks, labels = [*blocks, [p, p]], [*labels, "Delta_p"]
    return Interconnection(M, np.asarray(blocks, dtype=np.int64), tuple(labels), loop.w)


@dataclass(frozen=True)
class StructuredResult:
    """``mu`` bounds of a structured RS or RP test per line.

    Attributes
    ----------
    name : str
    upper, lower : ndarray of float, shape (lines,)
        ``mu`` upper and lower bounds (:func:`crident.robust.mu`).
    interconnection : Interconnection
    mu_result : MuResult
        The full result with certificates (``Delta`` with ``det(I - M Delta) = 0`` and ``||Delta|| = 1/lower``).
    """

    name: str
    upper: NDArray[np.float64]
    lower: NDArray[np.float64]
    interconnection: Interconnection
    mu_result: Any

    @property
    def holds(self) -> NDArray[np.bool_]:
        """``upper < 1`` per line: the condition is proven there."""
        return self.upper < 1.0

    @property
    def violated(self) -> NDArray[np.bool_]:
        """``lower >= 1`` per line: a perturbation of the set breaks the condition there (certificate)."""
        return self.lower >= 1.0

    @property
    def satisfied(self) -> bool:
        """``upper < 1`` on every line."""
        return bool(np.all(self.holds))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: name, blocks, labels, w, upper, lower, satisfied."""
        ic = self.interconnection
        return {"name": self.name, "blocks": ic.blocks.tolist(), "labels": list(ic.labels),
                "w": None if ic.w is None else ic.w.tolist(), "upper": self.upper.tolist(),
                "lower": self.lower.tolist(), "satisfied": self.satisfied}


def _mu(ic: Interconnection, name: str, seed: int) -> StructuredResult:
    from crident.robust.ssv import mu

    res = mu(ic.M, ic.blocks, seed=seed)
    return StructuredResult(name, np.atleast_1d(res.upper).astype(float), np.atleast_1d(res.lower).astype(float),
                            ic, res)


def structured_rs(loop: Loop, bound: Any, structure: str = "elementwise", *, seed: int = 0) -> StructuredResult:
    """Structured robust stability, ``mu(-L C S E) < 1`` per line (Theorem 4.2, (4.77)).

    ``structure="elementwise"``: ``p m`` complex scalars from the radii ``(lines, p, m)``; ``"lumped"``: one full
    block from one radius per line (then ``mu = sigma(l_a C S)``, the unstructured (4.59)).  ``seed`` seeds the
    lower bound's random starts.
    """
    return _mu(rp_interconnection(loop, bound, None, None, structure), f"structured RS ({structure})", seed)


def structured_rp(loop: Loop, bound: Any, Wp: Any, Wu: Any = None, structure: str = "elementwise", *,
                  seed: int = 0) -> StructuredResult:
    """Structured robust performance, ``mu_Delta(M) < 1`` per line on ``M`` of (4.86)
    (:func:`rp_interconnection`; ``Delta = diag(uncertainty, Delta_u, Delta_p)``)."""
    if Wp is None:
        raise InputError("Wp: structured robust performance needs a performance weight (use structured_rs for RS)")
    return _mu(rp_interconnection(loop, bound, Wp, Wu, structure), f"structured RP ({structure})", seed)
