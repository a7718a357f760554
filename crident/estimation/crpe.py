"""Control-relevant parameter estimation of a left MFD (thesis Chapter 3, Sections 3-6, (3.31)-(3.78)).

The weighted error of one line ``w_i`` is (3.55)/(3.58)

.. math::

    \\tilde E_w(w_i) = \\tilde W_2(w_i)\\, [G(w_i) - \\theta \\Phi(w_i)]\\, T_m(w_i)\\, W_1(w_i),

with the regressor (3.20) (:func:`crident.plants.mfd.mfd_regressor`, sign convention there), the zippered
mask ``T_m`` (3.22), a complex pre-weight ``W~2`` (``p x p``; it may carry ``A(theta_{t-1})^-1``, (3.56)) and a
complex post-weight ``W1`` (``m x k``).  By ``vec(X Y Z) = (Z^T (x) X) vec(Y)`` (Proposition 3.1; with the plain
transpose: the identity holds for complex ``Z`` as written, the thesis' remark "``Z^T`` means ``Z^H``" would
break it) the weighted error is linear in ``vec(theta)``:

.. math::

    vec(\\tilde E_w) = vec(\\tilde W_2 G T_m W_1) - [(\\Phi T_m W_1)^T \\otimes \\tilde W_2]\\, vec(\\theta)
    = G_\\omega - \\Phi_\\omega \\bar\\theta \\quad (3.63)-(3.64),

and the real and imaginary parts of all lines stacked (3.67)-(3.68) make one real least-squares problem
(3.66), the :class:`~crident.formulations.LeastSquares` block of :func:`kronecker_problem`, solved through the
registry (``clarabel`` through the conic reduction by default, ``cvxpy`` the cross-check, ``lstsq`` the dense
numpy reference).  ``vec`` is column-major; ``theta`` (``p x (m b + p a)``, layout (3.11)) has free entries
``x`` with ``vec(theta) = S x`` (``S = I`` for a full ``A``; a diagonal ``A`` keeps the diagonal of each
``A_k``).

Zippered data and mixing post-weights
-------------------------------------
``T_m`` acts before ``W1``, exactly as (3.58) writes: on line ``i`` only the excited columns of
``G - theta Phi`` enter, and ``W1`` then combines them; the columns of ``G`` that are not excited are never
read (they may be NaN).  With a zippered design (one input per line) and the control-relevant post-weight
``W1 = C S~ (r - d)`` (``m x 1``) this keeps the term of the excited input only,
``W~2 E[:, j] W1[j]``: the cross terms of the other inputs are not available on that line and are dropped
(restricted, not refused); the Shell case of Section 7 is such a zippered design.  Full-column data (both
inputs on every line over two +- records, every element on every line: the departure of ``reproduce chapter3
--design full-column``) give the complete ``E W1``.

Iterations
----------
:func:`sk_iterations` is the Sanathanan-Koerner iteration (3.31)-(3.33) (and its weighted form (3.59)):
step ``t`` solves the Kronecker problem with ``W~2 = W2(theta_{t-1}) A(theta_{t-1})^-1`` and
``W1(theta_{t-1})``; the first step is the unweighted equation-error fit.  It runs as
:func:`crident.solvers.strategies.reweighted` whose ``update`` rebuilds the rows of the one
``LeastSquares`` block from the last solve (the block's ``describe`` hashes its data, so every step is
compiled afresh).  For a full ``A`` the pre-weight mixes outputs, so the rows change, not only the
elementwise weights; for a diagonal ``A`` the same code runs with a diagonal pre-weight (the elementwise SK
of :func:`crident.estimation.mfd.sanathanan_koerner` is the special case ``W1 = I``).

:func:`gauss_newton` minimises the weighted output error ``||W2 (G - A^-1 B) T_m W1||`` ((3.59) at its fixed
point).  With ``P = A^-1 B``, ``dP = A^-1 (dB - dA P) = A^-1 d\\theta \\Phi(P)`` (the regressor (3.20) evaluated
on ``P`` instead of ``G``), so the Gauss-Newton step ``delta`` is again a Kronecker problem: target
``vec(W2 (G - P) T_m W1)``, regressor ``Phi(P)``, pre-weight ``W2 A^-1`` (:func:`output_error_jacobian` gives
the Jacobian itself).  The step treats the weights as fixed at the iterate (as (3.58) does).  A step is
accepted when it does not raise the criterion evaluated with the candidate's own weights (the controller
redesigned on the candidate); otherwise the step is damped in the Levenberg-Marquardt way (rows
``sqrt(mu) diag(||Phi_j||)`` with zero targets added to the same ``LeastSquares`` block, ``mu = 1e-4, 1e-3,
.., 1e3``; after a damped success the next iteration starts from ``mu / 10``, and from the undamped
Gauss-Newton step again once ``mu`` is back at ``1e-4``).  A candidate whose weights cannot be computed (no
loop, e.g. an MPC that cannot be designed on it) counts as no descent.  When no damping descends, the
iterate is kept and the status is ``"converged"`` if the undamped step is itself below ``eps1`` (a stationary
point to rounding), else ``"stalled: ..."``: with weights that depend on the model the fixed-weight
step need not descend the criterion (it happens on the weighted Shell case); the model is then the best
iterate found, not a certified stationary point.  It stops when both (3.77)
``||theta_{k+1} - theta_k|| <= eps1 ||theta_{k+1}||`` (Frobenius norms, not elementwise: a diagonal ``A``
has exact zeros) and (3.78) ``|J_{k+1} - J_k| <= eps2 J_{k+1}`` (``J`` the squared weighted error) hold, or
when ``J`` falls to rounding level (``J <= 1e-28`` times ``||W2 G T_m W1||^2``: an exact fit).

Control-relevant weights
------------------------
:func:`control_relevant_weights` gives (3.56)-(3.57) for the loop of the model and a controller:
``S~ = (I + P~ K_y)^-1``, pre ``-W_y S~ A^-1`` and post ``K_y S~ (r - d)``.  For a 1-DOF controller
(``u = C (r - y)``, ``K_r = K_y = C``) these are exactly the thesis' expressions.  For a 2-DOF controller
(``u = K_r r - K_y y``) the nominal input is ``(I + K_y P~)^-1 (K_r r - K_y d)``, which needs ``r`` and ``d``
separately; we use ``K_y`` throughout, which is exact for a disturbance-only spectrum (``r = 0``), and
the spectral radius uses the same ``K_y`` (the loop the model error ``E`` sees is ``-K_y S~``).
:func:`spectral_radius` is ``rho(E P~^-1 H~) = rho(E K_y S~)`` per line (3.54).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
from numpy.typing import NDArray

from crident.errors import InputError, SolveFailed, require_finite
from crident.estimation.mfd import _response_of, check_frequency_data, frequency_data
from crident.formulations import Formulation, LeastSquares
from crident.formulations.controllers import LinearController
from crident.frequency.response import FrequencyResponse
from crident.plants.mfd import A_STRUCTURES, MFD, mfd_regressor
from crident.solvers import SolveWarning, solve
from crident.solvers.strategies import reweighted
from crident.systems import loop_sensitivity

__all__ = ["CRPEResult", "IterationResult", "KroneckerProblem", "control_relevant_weights", "crpe_fit",
           "gauss_newton", "kronecker_problem", "output_error_jacobian", "sk_iterations", "spectral_radius",
           "weighted_output_error"]

Weights = Callable[[MFD], tuple[np.ndarray, np.ndarray]]
_SOLVERS = ("clarabel", "cvxpy", "lstsq")


# ------------------------------------------------------------------------------------------------ data checks
def _check_G(G: Any, w: Any, excited: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(G0, w, excited, mask)``: G with unexcited entries zeroed, checked (:func:`mfd.check_frequency_data`)."""
    Gv, wv, ex, mask = check_frequency_data(G, w, excited)
    return np.where(mask, Gv, 0.0), wv, ex, mask


def _check_weight(x: Any, name: str, shape: tuple[int, ...], rule: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=complex)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a complex array of shape {rule}, got {type(x).__name__}") from exc
    if a.shape != shape:
        raise InputError(f"{name} must have shape {rule} = {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must contain only finite values")
    return a


def _check_weights(pre: Any, post: Any, n_l: int, p: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    W2 = np.broadcast_to(np.eye(p, dtype=complex), (n_l, p, p)) if pre is None else \
        _check_weight(pre, "pre", (n_l, p, p), "(lines, p, p)")
    if post is None:
        W1 = np.broadcast_to(np.eye(m, dtype=complex), (n_l, m, m))
    else:
        W1 = np.asarray(post)
        if W1.ndim != 3 or W1.shape[:2] != (n_l, m) or W1.shape[2] < 1:
            raise InputError(f"post must have shape (lines={n_l}, m={m}, k) with k >= 1, got {np.shape(post)}")
        W1 = _check_weight(W1, "post", W1.shape, "(lines, m, k)")
    return W2, W1


def _check_solver(solver: Any) -> str:
    if not isinstance(solver, str) or solver not in _SOLVERS:
        raise InputError(f"solver must be one of {_SOLVERS}, got {solver!r}")
    return solver


def _check_orders(a: Any, b: Any, d: Any, a_structure: Any) -> tuple[int, int, int]:
    mfd_regressor(np.zeros((1, 1, 1)), np.ones(1), a, b, d)  # validates a >= 0, b >= 1, d >= 0
    if a_structure not in A_STRUCTURES:
        raise InputError(f"a_structure must be one of {A_STRUCTURES}, got {a_structure!r}")
    return int(a), int(b), int(d)


def _selection(p: int, m: int, a: int, b: int, a_structure: str) -> np.ndarray:
    """``S`` with ``vec(theta) = S x`` (column-major ``vec`` of the ``p x (m b + p a)`` theta)."""
    n = m * b + p * a
    free = np.ones((p, n), dtype=bool)
    if a_structure == "diagonal":
        for k in range(a):
            blk = free[:, m * b + k * p: m * b + (k + 1) * p]
            blk[~np.eye(p, dtype=bool)] = False
    idx = np.flatnonzero(free.reshape(-1, order="F"))
    S = np.zeros((p * n, idx.size))
    S[idx, np.arange(idx.size)] = 1.0
    return S


# ------------------------------------------------------------------------------------------------ Kronecker LS
@dataclass(frozen=True)
class KroneckerProblem:
    """The real-stacked Kronecker least-squares problem (3.66)-(3.68) of one weighted step.

    Attributes
    ----------
    formulation : Formulation
        ``Formulation(blocks=[block])``.
    block : LeastSquares
        ``Phi = [Re Phi_w; Im Phi_w] S`` (rows ``2 * lines * p * k``), ``Y = [Re G_w; Im G_w]`` (one column).
    selection : ndarray, shape (p n, n_free)
        ``vec(theta) = S x``.
    shape : tuple of int
        ``(p, m)``.
    orders : tuple of int
        ``(a, b, d)``.
    a_structure : str
    equations : int
        Real equations per output available from the lines (nonzero rows of ``[Re; Im] (Phi T_m W1)^T``).
    parameters : int
        Free parameters ``n_free``.
    """

    formulation: Formulation
    block: LeastSquares
    selection: np.ndarray
    shape: tuple[int, int]
    orders: tuple[int, int, int]
    a_structure: str
    equations: int
    parameters: int

    def theta(self, x: Any) -> NDArray[np.float64]:
        """``theta`` (``p x (m b + p a)``) of the free parameters ``x`` (shape ``(n_free,)``)."""
        p, m = self.shape
        a, b, _ = self.orders
        return (self.selection @ np.asarray(x, dtype=float).reshape(-1)).reshape((p, m * b + p * a), order="F")

    def solve(self, solver: str = "clarabel", options: dict[str, Any] | None = None) -> NDArray[np.float64]:
        """Solve through the registry; ``theta`` (``p x n``).

        Raises
        ------
        SolveFailed
            The stacked regressor is rank deficient or the backend's status is not ok (with the status).
        """
        _check_solver(solver)
        _check_rank(self.block, self.orders)
        with warnings.catch_warnings():  # a result that is not ok is raised below, with its status
            warnings.simplefilter("ignore", SolveWarning)
            res = solve(self.formulation, solver=solver, options=options)
        if not res.ok:
            raise SolveFailed(f"Kronecker MFD step through {solver!r} ended with status {res.status!r}: {res.message}")
        return self.theta(self.block.theta_matrix(res.values)[:, 0])


def _check_rank(block: LeastSquares, orders: tuple[int, int, int]) -> None:
    Phi = block.Phi * block.weights[:, :1]
    s = np.linalg.svd(Phi, compute_uv=False)
    rank = int(np.sum(s > s[0] * max(Phi.shape) * np.finfo(float).eps)) if s.size and s[0] > 0 else 0
    if rank < Phi.shape[1]:
        a, b, d = orders
        raise SolveFailed(f"MFD Kronecker step: the stacked regressor has rank {rank} < {Phi.shape[1]} free "
                          f"parameters (the lines do not determine the parameters of order a={a}, b={b}, d={d})")


def _kron_rows(Yc: np.ndarray, Phi_c: np.ndarray, W2: np.ndarray, W1: np.ndarray, ex: np.ndarray,
               line_weights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Complex rows: ``Gw`` (lines, p k), ``Phiw`` (lines, p k, p n), and ``Z = Phi T_m W1`` (lines, n, k)."""
    n_l, p, _ = Yc.shape
    TW1 = W1 * ex[:, :, None]  # T_m W1
    if line_weights is not None:
        TW1 = TW1 * line_weights[:, None, None]
    Z = Phi_c @ TW1  # (lines, n, k)
    Gw = (W2 @ Yc @ TW1).transpose(0, 2, 1).reshape(n_l, -1)  # column-major vec of (p, k)
    n, k = Z.shape[1], Z.shape[2]
    Phiw = np.einsum("ljc,lrs->lcrjs", Z, W2).reshape(n_l, k * p, n * p)
    return Gw, Phiw, Z


def _assemble(Yc: np.ndarray, Phi_c: np.ndarray, W2: np.ndarray, W1: np.ndarray, ex: np.ndarray,
              line_weights: np.ndarray | None, S: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    Gw, Phiw, Z = _kron_rows(Yc, Phi_c, W2, W1, ex, line_weights)
    Phiw = Phiw.reshape(-1, Phiw.shape[2]) @ S
    Gw = Gw.reshape(-1)
    Phi = np.vstack([Phiw.real, Phiw.imag])
    Y = np.concatenate([Gw.real, Gw.imag])[:, None]
    Zr = Z.transpose(0, 2, 1).reshape(-1, Z.shape[1])
    per_output = int(np.sum(np.any(Zr.real != 0.0, axis=1)) + np.sum(np.any(Zr.imag != 0.0, axis=1)))
    return Phi, Y, per_output


def kronecker_problem(G: Any, w: Any, T: float, a: int = 1, b: int = 1, d: int = 1, *, pre: Any = None,
                      post: Any = None, excited: Any = None, line_weights: Any = None, a_structure: str = "full",
                      name: str = "crpe") -> KroneckerProblem:
    """The weighted least-squares step (3.55)-(3.68) in the Kronecker form, as a ``LeastSquares`` formulation.

    Parameters
    ----------
    G : array_like of complex, shape (lines, p, m)
        Frequency response on the lines (entries of unexcited (line, input) pairs are not read).
    w : array_like, shape (lines,)
        Frequencies (rad/min), ``>= 0``.
    T : float
        Sampling time of the model (min), ``> 0``; ``q^-1 = e^{-j w T}``.
    a, b, d : int
        Structural parameters (3.8)-(3.12).
    pre : array_like of complex, shape (lines, p, p), optional
        ``W~2`` per line (default ``I``); it may include ``A(theta_{t-1})^-1`` (3.56).
    post : array_like of complex, shape (lines, m, k), optional
        ``W1`` per line (default ``I_m``, ``k = m``).
    excited : array_like of bool, shape (lines, m), optional
        ``T_m`` (3.22) as a mask (default all excited).  Applied before ``post`` (module notes).
    line_weights : array_like, shape (lines,), optional
        Nonnegative real factors per line (e.g. ``Delta w_i`` of (3.58)); default ones.
    a_structure : {"full", "diagonal"}
    name : str
        Block name.

    Returns
    -------
    KroneckerProblem

    Raises
    ------
    InputError
        Bad shapes or values (the message names ``G``, ``w``, ``pre``, ``post``, ``excited``,
        ``line_weights``), or an order the lines cannot determine: fewer real equations per output than
        parameters per output (both counts named).
    """
    a, b, d = _check_orders(a, b, d, a_structure)
    T = require_finite("T", T, positive=True)
    G0, wv, ex, _ = _check_G(G, w, excited)
    n_l, p, m = G0.shape
    W2, W1 = _check_weights(pre, post, n_l, p, m)
    lw = None
    if line_weights is not None:
        lw = np.asarray(line_weights, dtype=float)
        if lw.shape != (n_l,) or not np.all(np.isfinite(lw)) or np.any(lw < 0):
            raise InputError(f"line_weights must be finite, >= 0 and of shape (lines={n_l},), got "
                             f"{np.shape(line_weights)}")
    Phi_c = mfd_regressor(G0, np.exp(-1j * wv * T), a, b, d)
    S = _selection(p, m, a, b, a_structure)
    Phi, Y, per_output = _assemble(G0, Phi_c, W2, W1, ex, lw, S)
    n_out = m * b + (p * a if a_structure == "full" else a)
    if per_output < n_out:
        raise InputError(
            f"MFD order a={a}, b={b}, d={d} ({a_structure} A) has {n_out} parameters per output "
            f"({S.shape[1]} in all) but the lines give only {per_output} real equations per output ({n_l} lines, "
            f"{int(ex.sum())} excited (line, input) pairs, real and imaginary parts, without zero rows): fewer "
            "equations than parameters; use more lines or lower orders")
    keep = np.any(Phi != 0.0, axis=1) | np.any(Y != 0.0, axis=1)
    block = LeastSquares(Phi[keep], Y[keep], name=name)
    f = Formulation(blocks=[block], name=f"{name}_{a}_{b}_{d}_{a_structure}", lift=False)
    return KroneckerProblem(f, block, S, (p, m), (a, b, d), a_structure, per_output, S.shape[1])


# ------------------------------------------------------------------------------------------------ errors
def _zinv(w: np.ndarray, T: float) -> np.ndarray:
    return np.exp(-1j * w * T)


def _A_of(model: MFD, w: np.ndarray) -> np.ndarray:
    """``A(q^-1)`` per line, (lines, p, p)."""
    z = _zinv(w, model.T)
    p = model.shape[0]
    out = np.broadcast_to(np.eye(p, dtype=complex), (w.size, p, p)).copy()
    for k, Ak in enumerate(model.A):
        out += Ak[None] * z[:, None, None] ** (k + 1)
    return out


def weighted_output_error(model: MFD, G: Any, w: Any, *, pre: Any = None, post: Any = None,
                          excited: Any = None) -> NDArray[np.complex128]:
    """``W2 (G - A^-1 B) T_m W1`` per line, shape (lines, p, k) (the output error of (3.34), (3.59)).

    Parameters
    ----------
    model : MFD
    G, w, excited
        As :func:`kronecker_problem`.
    pre : array_like, shape (lines, p, p), optional
        ``W2`` (without ``A^-1``; default ``I``).
    post : array_like, shape (lines, m, k), optional
        ``W1`` (default ``I``).
    """
    G0, wv, ex, mask = _check_G(G, w, excited)
    n_l, p, m = G0.shape
    W2, W1 = _check_weights(pre, post, n_l, p, m)
    E = np.where(mask, G0 - model.frequency_response(wv), 0.0)
    return W2 @ E @ W1


def output_error_jacobian(model: MFD, G: Any, w: Any, *, pre: Any = None, post: Any = None,
                          excited: Any = None) -> NDArray[np.float64]:
    """Jacobian of the real-stacked weighted output error w.r.t. the free parameters.

    The residual is ``r(x) = [Re vec(E_w); Im vec(E_w)]`` with ``E_w = W2 (G - A^-1 B) T_m W1`` stacked line
    after line (``vec`` column-major per line, all real parts first), ``x`` the free entries of ``theta``
    (:attr:`KroneckerProblem.selection`).  Analytically ``dP = -A^-1 dA A^-1 B + A^-1 dB = A^-1 dtheta Phi(P)``,
    so ``dr/dx = -[Re; Im] [(Phi(P) T_m W1)^T (x) W2 A^-1] S``.

    Returns
    -------
    ndarray, shape (2 lines p k, n_free)
    """
    G0, wv, ex, _ = _check_G(G, w, excited)
    n_l, p, m = G0.shape
    W2, W1 = _check_weights(pre, post, n_l, p, m)
    a, b, d = model.orders
    P = model.frequency_response(wv)
    Phi_P = mfd_regressor(P, _zinv(wv, model.T), a, b, d)
    pre_t = W2 @ np.linalg.inv(_A_of(model, wv))
    _, Phiw, _ = _kron_rows(G0, Phi_P, pre_t, W1, ex, None)
    M = Phiw.reshape(-1, Phiw.shape[2]) @ _selection(p, m, a, b, model.a_structure)
    return -np.vstack([M.real, M.imag])


# ------------------------------------------------------------------------------------------------ weights
class _BadController(InputError):
    """A controller that does not fit the model (size, sampling time, protocol): the user's error, raised."""


def _controller_of(controller: Any, model: MFD) -> Any:
    if hasattr(controller, "loop_responses") or hasattr(controller, "line_response"):
        return controller
    if callable(controller):
        c = controller(model)
        if not (hasattr(c, "loop_responses") or hasattr(c, "line_response")):
            raise _BadController("controller: a callable must return a controller with loop_responses "
                             f"(a LinearController), got {type(c).__name__}")
        return c
    raise _BadController("controller must have loop_responses(indices, Ns, T) (a LinearController) or be a callable "
                     f"model -> controller, got {type(controller).__name__}")


def _dft_lines(w: np.ndarray, T: float) -> tuple[np.ndarray, int]:
    """Integer bins and ``Ns`` with ``2 pi i / Ns = w T`` (to 1e-10), for controllers that take DFT lines."""
    x = w * T / (2.0 * np.pi)
    fr = [Fraction(float(v)).limit_denominator(10 ** 6) for v in x]
    Ns = 1
    for f in fr:
        Ns = Ns * f.denominator // math.gcd(Ns, f.denominator)
        if Ns > 10 ** 7:
            break
    idx = np.rint(x * Ns).astype(np.int64) if Ns <= 10 ** 7 else np.zeros(x.size, dtype=np.int64)
    if Ns > 10 ** 7 or np.max(np.abs(idx / Ns - x)) > 1e-10:
        raise InputError("w: the controller takes DFT lines only (loop_responses(indices, Ns, T)) and w T / 2 pi "
                         "is not a set of rationals i / Ns with Ns <= 1e7; give the lines of one period")
    return idx, int(Ns)


def _frequencies(w: Any, T: float) -> tuple[np.ndarray, tuple[np.ndarray, int] | None]:
    """``(w, lines)``: the frequencies (rad/min) and, for a :class:`~crident.frequency.FrequencyResponse`, its
    integer bins ``(indices, Ns)`` (used as they are by controllers that take DFT lines; its ``T`` must be
    ``T``); ``lines`` is None for an array ``w``."""
    if isinstance(w, FrequencyResponse):
        if not np.isclose(w.T, T, rtol=1e-12, atol=0.0):
            raise InputError(f"w: the frequency response's sampling time {w.T} differs from T = {T}")
        return w.frequencies, (w.indices, int(w.Ns))
    wv = np.asarray(w, dtype=float).reshape(-1)
    if not np.all(np.isfinite(wv)):
        raise InputError("w must be finite (rad/min)")
    return wv, None


def _loop_at(ctrl: Any, w: np.ndarray, T: float, p: int, m: int,
             lines: tuple[np.ndarray, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(K_r, K_y)`` of the controller at ``z = e^{j w T}``, each (lines, m, p); ``lines`` (bins, Ns) are
    the DFT lines of ``w`` when known (else they are recovered from ``w``)."""
    if isinstance(ctrl, LinearController):
        if not np.isclose(ctrl.T, T, rtol=1e-12, atol=0.0):
            raise _BadController(f"controller: its sampling time {ctrl.T} differs from T = {T}")
        z = np.exp(1j * w * ctrl.T)
        lam = ctrl.poles()
        if lam.size and np.any(np.abs(z[:, None] - lam[None, :]) <= 1e-9):
            bad = int(np.argmax(np.any(np.abs(z[:, None] - lam[None, :]) <= 1e-9, axis=1)))
            raise _BadController(f"w: line {bad} (w = {w[bad]:.6g} rad/min) is a pole of the controller (an "
                                 "integrator at DC): its loop responses are infinite there; leave that line out")
        K = ctrl.frequency_response(w)
        Kr, Ky = K[:, :, :ctrl.p], -K[:, :, ctrl.p:]
    else:
        idx, Ns = _dft_lines(w, T) if lines is None else lines
        if hasattr(ctrl, "loop_responses"):
            Kr, Ky = ctrl.loop_responses(idx, Ns, T)
        else:
            Kr = Ky = ctrl.line_response(idx, Ns, T)
    Kr, Ky = np.asarray(Kr, dtype=complex), np.asarray(Ky, dtype=complex)
    if Ky.shape != (w.size, m, p) or Kr.shape != Ky.shape:
        raise _BadController(f"controller: its responses must have shape (lines={w.size}, m={m}, p={p}), got "
                         f"{Kr.shape} and {Ky.shape}")
    return Kr, Ky


def _spectrum(spectrum: Any, n_l: int, p: int) -> np.ndarray:
    try:
        v = np.asarray(spectrum, dtype=complex)
    except (TypeError, ValueError) as exc:
        raise InputError(f"spectrum must be a complex array of shape (lines, p) or (p,), got "
                         f"{type(spectrum).__name__}") from exc
    if v.shape == (p,):
        v = np.broadcast_to(v, (n_l, p))
    if v.ndim == 2 and v.shape == (n_l, p):
        v = v[:, :, None]
    if v.ndim != 3 or v.shape[:2] != (n_l, p) or v.shape[2] < 1:
        raise InputError(f"spectrum (r - d per line) must have shape (lines={n_l}, p={p}), (lines, p, k) or "
                         f"(p={p},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError("spectrum must contain only finite values")
    return v


def _Wy(Wy: Any, p: int) -> np.ndarray:
    if Wy is None:
        return np.eye(p)
    M = np.asarray(Wy, dtype=float)
    if M.shape == (p,):
        M = np.diag(M)
    if M.shape != (p, p) or not np.all(np.isfinite(M)):
        raise InputError(f"Wy must be a finite (p,) vector or (p, p) matrix with p = {p}, got {np.shape(Wy)}")
    return M


def control_relevant_weights(model: MFD, controller: Any, spectrum: Any, w: Any, T: float, Wy: Any = None, *,
                             include_denominator: bool = True) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """The control-relevant pre- and post-weights (3.56)-(3.57) of the loop of ``model`` and a controller.

    Parameters
    ----------
    model : MFD
        The nominal model ``P~ = A^-1 B`` (its ``T`` must equal ``T``).
    controller : LinearController or callable
        A fixed controller with ``loop_responses`` (or ``line_response``), or a callable
        ``model -> controller`` (e.g. ``lambda m: MPC(m, T, PH=35, MH=5, Ywt=[1, 1],
        Uwt=[45, 90]).as_linear_controller()``: the controller is redesigned on ``model``).
    spectrum : array_like of complex, shape (lines, p), (lines, p, k) or (p,)
        ``r - d`` per line (or one vector for all lines); ``k`` columns (e.g. one setpoint step per output)
        give a post-weight of ``k`` columns.
    w : array_like, shape (lines,), or FrequencyResponse
        Frequencies (rad/min), or a frequency response whose DFT lines (``indices``, ``Ns``) are the lines
        (controllers that take DFT lines then get them as they are).
    T : float
        Sampling time (min).
    Wy : array_like, shape (p,) or (p, p), optional
        Output weight (default ``I``).
    include_denominator : bool
        True (default): ``pre = -Wy S~ A^-1`` (``W~2`` of (3.56), for the Kronecker step); False:
        ``-Wy S~`` (the ``W2`` of the output error).

    Returns
    -------
    pre : ndarray of complex, shape (lines, p, p)
    post : ndarray of complex, shape (lines, m, k)
        ``K_y S~ (r - d)`` (``k = 1`` for a vector spectrum; ``C S~ (r - d)`` for a 1-DOF loop, module notes
        for 2-DOF).

    Raises
    ------
    InputError
        Bad shapes (``spectrum``, ``Wy``, ``w``), a controller of the wrong size or sampling time, or a
        singular ``I + P~ K_y`` on a line.
    """
    if not isinstance(model, MFD):
        raise InputError(f"model must be an MFD, got {type(model).__name__}")
    T = require_finite("T", T, positive=True)
    if not np.isclose(model.T, T, rtol=1e-12, atol=0.0):
        raise InputError(f"T = {T} differs from the model's sampling time {model.T}")
    wv, lines = _frequencies(w, T)
    p, m = model.shape
    v = _spectrum(spectrum, wv.size, p)
    W = _Wy(Wy, p)
    _, Ky = _loop_at(_controller_of(controller, model), wv, T, p, m, lines)
    S = loop_sensitivity(model.frequency_response(wv), Ky, wv)
    pre = -W[None] @ S
    if include_denominator:
        pre = pre @ np.linalg.inv(_A_of(model, wv))
    return pre, Ky @ S @ v


def spectral_radius(E: Any, model: MFD, controller: Any, w: Any, T: float) -> NDArray[np.float64]:
    """``rho(E P~^-1 H~) = rho(E K_y S~)`` per line, the condition (3.54) (it should stay below 1).

    Parameters
    ----------
    E : array_like of complex, shape (lines, p, m)
        The model error ``P - P~`` (e.g. ``G - model.frequency_response(w)``).
    model, controller, w, T
        As :func:`control_relevant_weights` (``w`` frequencies or a FrequencyResponse).

    Returns
    -------
    ndarray, shape (lines,)
    """
    if not isinstance(model, MFD):
        raise InputError(f"model must be an MFD, got {type(model).__name__}")
    T = require_finite("T", T, positive=True)
    wv, lines = _frequencies(w, T)
    p, m = model.shape
    Ev = _check_weight(E, "E", (wv.size, p, m), "(lines, p, m)")
    _, Ky = _loop_at(_controller_of(controller, model), wv, T, p, m, lines)
    S = loop_sensitivity(model.frequency_response(wv), Ky, wv)
    return np.max(np.abs(np.linalg.eigvals(Ev @ Ky @ S)), axis=1)


# ------------------------------------------------------------------------------------------------ iterations
class _IterationRecord:
    """What :class:`IterationResult` and :class:`CRPEResult` derive from their ``history`` and ``status``."""

    history: list[dict[str, Any]]
    status: str

    @property
    def iterations(self) -> int:
        """Number of completed iterations (of both stages for a :class:`CRPEResult`)."""
        return len(self.history)

    @property
    def ok(self) -> bool:
        """False when the status is ``failed: ...``."""
        return not self.status.startswith("failed")


@dataclass
class IterationResult(_IterationRecord):
    """The outcome of :func:`sk_iterations` or :func:`gauss_newton`.

    Attributes
    ----------
    model : MFD or None
        The last successful iterate (None when even the first solve failed).
    status : str
        ``"converged"``, ``"max_iterations"``, ``"failed: <reason>"`` or (Gauss-Newton only)
        ``"stalled: <reason>"`` (no descent along the Gauss-Newton direction; the module notes).
    history : list of dict
        Per iteration: ``stage``, ``iteration``, ``theta`` (list of lists), ``weighted_error`` (Frobenius norm
        of ``W2 (G - P) T_m W1`` with the weights of that iterate), ``output_error`` (of ``(G - P) T_m``),
        ``theta_change`` ((3.77), ``inf`` first), ``error_change`` ((3.78), ``inf`` first); Gauss-Newton adds
        ``step`` (1 for an accepted step, 0 when none descended) and ``damping`` (its Levenberg-Marquardt
        ``mu``, 0 for the plain Gauss-Newton step).
    stage : str
        ``"sk"`` or ``"gn"``.
    """

    model: MFD | None
    status: str
    history: list[dict[str, Any]] = field(default_factory=list)
    stage: str = "sk"


def _errors(model: MFD, G0: np.ndarray, wv: np.ndarray, ex: np.ndarray, W2: np.ndarray,
            W1: np.ndarray) -> tuple[float, float]:
    mask = np.broadcast_to(ex[:, None, :], G0.shape)
    E = np.where(mask, G0 - model.frequency_response(wv), 0.0)
    return float(np.linalg.norm(W2 @ E @ W1)), float(np.linalg.norm(E))


def _weights_of(weights: Weights | None, model: MFD, n_l: int, p: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    if weights is None:
        return _check_weights(None, None, n_l, p, m)
    W2, W1 = weights(model)
    return _check_weights(W2, W1, n_l, p, m)


def _record(stage: str, k: int, model: MFD, J: float, oe: float, prev: dict[str, Any] | None,
            **extra: Any) -> dict[str, Any]:
    th = model.theta
    if prev is None:
        dth = de = float("inf")
    else:
        th0 = np.asarray(prev["theta"])
        dth = float(np.linalg.norm(th - th0) / max(np.linalg.norm(th), 1e-300))
        de = float(abs(J ** 2 - prev["weighted_error"] ** 2) / max(J ** 2, 1e-300))
    return {"stage": stage, "iteration": k, "theta": th.tolist(), "weighted_error": J, "output_error": oe,
            "theta_change": dth, "error_change": de, **extra}


def _model(theta: np.ndarray, a: int, b: int, d: int, p: int, m: int, T: float, a_structure: str) -> MFD:
    return MFD.from_theta(theta, a, b, d, p, m, T, a_structure=a_structure, name=f"mfd[{a},{b},{d}]")


def sk_iterations(G: Any, w: Any, T: float, a: int = 1, b: int = 1, d: int = 1, *, excited: Any = None,
                  weights: Weights | None = None, a_structure: str = "full", solver: str = "clarabel",
                  max_iterations: int = 20, tol: float = 1e-8, options: dict[str, Any] | None = None,
                  model0: MFD | None = None) -> IterationResult:
    """The (weighted) Sanathanan-Koerner iteration (3.31)-(3.33), (3.59), full or diagonal ``A``.

    Step ``t`` solves :func:`kronecker_problem` with ``pre = W2(theta_{t-1}) A(theta_{t-1})^-1`` and
    ``post = W1(theta_{t-1})``; step 0 is the unweighted equation-error fit (``pre = I``, ``post = I``) unless
    ``model0`` is given.  The loop is :func:`crident.solvers.strategies.reweighted` (module notes).

    Parameters
    ----------
    G, w, T, a, b, d, excited, a_structure
        As :func:`kronecker_problem`.
    weights : callable, optional
        ``weights(model) -> (W2 (lines, p, p), W1 (lines, m, k))``, the output-error weights at an iterate
        (without ``A^-1``), e.g. ``control_relevant_weights(..., include_denominator=False)``; default
        ``I, I`` (the plain SK).
    solver : {"clarabel", "cvxpy", "lstsq"}
    max_iterations : int
        At most this many least-squares solves (>= 1).
    tol : float
        Stop (``"converged"``) when the relative change of ``theta`` is at most ``tol``.
    options : dict, optional
        Backend options.
    model0 : MFD, optional
        Start here instead of the equation-error fit.

    Returns
    -------
    IterationResult
        ``model`` is the iterate of lowest weighted output error.  A failed solve (rank deficiency, a backend
        status that is not ok, a singular ``A``) ends the iteration with ``"failed: ..."``; an iterate on which
        the weights cannot be computed (e.g. an MPC that cannot be designed on it: the model-dependent
        weights make the weighted SK a fixed-point iteration that need not converge) ends it with
        ``"stopped: ..."`` and the best earlier iterate (``ok`` stays True: no solve failed).
    """
    a, b, d = _check_orders(a, b, d, a_structure)
    T = require_finite("T", T, positive=True)
    _check_solver(solver)
    max_iterations = _check_count(max_iterations, "max_iterations")
    tol = require_finite("tol", tol, nonnegative=True)
    G0, wv, ex, _ = _check_G(G, w, excited)
    n_l, p, m = G0.shape
    history: list[dict[str, Any]] = []
    state: dict[str, Any] = {"best": None}

    def weights_and_rows(model: MFD | None) -> tuple[np.ndarray, np.ndarray, KroneckerProblem]:
        if model is None:
            return (*_check_weights(None, None, n_l, p, m),
                    kronecker_problem(G0, wv, T, a, b, d, excited=ex, a_structure=a_structure))
        try:
            W2, W1 = _weights_of(weights, model, n_l, p, m)
        except _BadController:
            raise
        except (InputError, np.linalg.LinAlgError) as exc:
            raise _NoWeights(f"the weights cannot be computed at SK iterate {len(history)}: {exc}") from exc
        pre = W2 @ np.linalg.inv(_A_of(model, wv))
        return W2, W1, kronecker_problem(G0, wv, T, a, b, d, pre=pre, post=W1, excited=ex, a_structure=a_structure)

    try:
        _, _, prob = weights_and_rows(model0)
        _check_rank(prob.block, prob.orders)
    except (SolveFailed, np.linalg.LinAlgError) as exc:
        return IterationResult(model0, f"failed: {exc}", history, "sk")
    f = prob.formulation
    blk = prob.block

    def update(_: Formulation, res: Any) -> float:
        if not res.ok:
            raise SolveFailed(f"SK step {len(history)} through {solver!r} ended with status {res.status!r}")
        theta = prob.theta(blk.theta_matrix(res.values)[:, 0])
        model = _model(theta, a, b, d, p, m, T, a_structure)
        W2, W1, nxt = weights_and_rows(model)
        J, oe = _errors(model, G0, wv, ex, W2, W1)
        history.append(_record("sk", len(history), model, J, oe, history[-1] if history else None))
        if state["best"] is None or J < state["best"][0]:
            state["best"] = (J, model)
        change = history[-1]["theta_change"]
        change = 1e300 if not np.isfinite(change) else change
        if change > tol and len(history) < max_iterations:
            _check_rank(nxt.block, nxt.orders)
            blk.Phi, blk.Y, blk.weights = nxt.block.Phi, nxt.block.Y, nxt.block.weights
        return change

    status = "max_iterations"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SolveWarning)
            res = reweighted(f, update, solver=solver, tol=tol, max_iter=max_iterations, options=options)
        if res.history and res.history[-1].get("converged"):
            status = "converged"
    except _BadController:
        raise
    except _NoWeights as exc:
        status = f"stopped: {exc}"
    except (SolveFailed, InputError, np.linalg.LinAlgError) as exc:
        status = f"failed: {exc}"
    best = state["best"][1] if state["best"] is not None else model0
    return IterationResult(best, status, history, "sk")


class _NoWeights(Exception):
    """An SK iterate on which the weights (the controller's loop) cannot be computed."""


def _check_count(v: Any, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise InputError(f"{name} must be an integer >= 1, got {v!r}")
    return int(v)


def _stack(Ew: np.ndarray) -> np.ndarray:
    """``[Re; Im]`` of the per-line column-major ``vec`` of ``Ew`` (lines, p, k), lines after lines."""
    v = Ew.transpose(0, 2, 1).reshape(-1)
    return np.concatenate([v.real, v.imag])


def _weight_jacobian(model: MFD, weights: Weights, E: np.ndarray, ex: np.ndarray, W2: np.ndarray, W1: np.ndarray,
                     S: np.ndarray) -> np.ndarray:
    """``-d/dx [W2(x) E W1(x)]`` with ``E = (G - P)`` held (forward differences of the weights), the sign of the
    Kronecker rows (``r(x + delta) ~ Y - Phi delta``)."""
    a, b, d = model.orders
    p, m = model.shape
    n_l = E.shape[0]
    ET = E * ex[:, None, :]
    r0 = _stack(W2 @ ET @ W1)
    x0 = S.T @ model.theta.reshape(-1, order="F")
    cols = []
    for j in range(x0.size):
        h = 1e-7 * max(1.0, abs(x0[j]))
        x = x0.copy()
        x[j] += h
        mj = _model((S @ x).reshape(model.theta.shape, order="F"), a, b, d, p, m, model.T, model.a_structure)
        W2j, W1j = _weights_of(weights, mj, n_l, p, m)
        cols.append((_stack(W2j @ ET @ W1j) - r0) / h)
    return -np.stack(cols, axis=1)


WEIGHT_DERIVATIVES = ("fixed", "finite-difference")
_LM_START, _LM_TRIES = 1e-4, 9  # damping after a failed Gauss-Newton step; attempts per iteration (to 1e3)


def _gn_step(Phi: np.ndarray, Y: np.ndarray, damping: np.ndarray, S: np.ndarray, shape: tuple[int, ...],
             solver: str, options: dict[str, Any] | None, k: int, orders: tuple[int, int, int, str]) -> np.ndarray:
    """The (damped) Gauss-Newton step through the registry: ``min ||Phi x - Y||^2 + ||diag(damping) x||^2``
    as one ``LeastSquares`` block (the damping as extra rows with zero targets)."""
    if np.any(damping > 0):
        Phi = np.vstack([Phi, np.diag(np.sqrt(damping))])
        Y = np.vstack([Y, np.zeros((Phi.shape[1], 1))])
    blk = LeastSquares(Phi, Y, name="gn")
    a, b, d, ast = orders
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SolveWarning)
        res = solve(Formulation(blocks=[blk], name=f"gn_{a}_{b}_{d}_{ast}", lift=False), solver=solver,
                    options=options)
    if not res.ok:
        raise SolveFailed(f"Gauss-Newton step {k} through {solver!r} ended with status {res.status!r}")
    return (S @ blk.theta_matrix(res.values)[:, 0]).reshape(shape, order="F")


def gauss_newton(G: Any, w: Any, model0: MFD, *, excited: Any = None, weights: Weights | None = None,
                 solver: str = "clarabel", max_iterations: int = 20, eps1: float = 1e-6, eps2: float = 1e-8,
                 options: dict[str, Any] | None = None, weight_derivative: str = "fixed",
                 constraint: Callable[[MFD], float] | None = None) -> IterationResult:
    """Gauss-Newton on the weighted output error ``||W2 (G - A^-1 B) T_m W1||^2`` from ``model0``.

    Each step is the Kronecker problem of the linearised residual (module notes), solved through the
    registry; the weights are recomputed at every iterate (``weights(model)``, default ``I, I``).  Stops with
    ``"converged"`` when both (3.77) (``eps1``) and (3.78) (``eps2``) hold, or at an exact fit.

    Parameters
    ----------
    G, w, excited
        As :func:`kronecker_problem`.
    model0 : MFD
        The start (e.g. the SK result); its orders, ``T`` and ``a_structure`` are kept.
    weights : callable, optional
        As :func:`sk_iterations`.
    solver : {"clarabel", "cvxpy", "lstsq"}
    max_iterations : int
    eps1, eps2 : float
        Thresholds of (3.77) and (3.78).
    options : dict, optional
    weight_derivative : {"fixed", "finite-difference"}
        ``"fixed"`` (the thesis, (3.58)-(3.59)): the step treats the weights as constants at the iterate.
        ``"finite-difference"``: the Jacobian adds the weights' own dependence on ``theta`` (forward
        differences, one weight evaluation per free parameter and iteration), a true Gauss-Newton step on the
        control-relevant criterion.
    constraint : callable, optional
        ``constraint(model) -> float``, e.g. the largest spectral radius (3.54) over the lines: a candidate is
        accepted only when it is below 1 (or, if the current iterate violates it, not larger than the
        current value).  ``history`` then has ``constraint`` per iteration.

    Returns
    -------
    IterationResult
        ``history[0]`` is the start; ``model`` the last accepted iterate.
    """
    if weight_derivative not in WEIGHT_DERIVATIVES:
        raise InputError(f"weight_derivative must be one of {WEIGHT_DERIVATIVES}, got {weight_derivative!r}")
    if not isinstance(model0, MFD):
        raise InputError(f"model0 must be an MFD, got {type(model0).__name__}")
    _check_solver(solver)
    max_iterations = _check_count(max_iterations, "max_iterations")
    eps1 = require_finite("eps1", eps1, nonnegative=True)
    eps2 = require_finite("eps2", eps2, nonnegative=True)
    G0, wv, ex, _ = _check_G(G, w, excited)
    n_l, p, m = G0.shape
    a, b, d = model0.orders
    if model0.shape != (p, m):
        raise InputError(f"model0 has shape {model0.shape}, G has (p, m) = {(p, m)}")
    T, ast = model0.T, model0.a_structure
    model = model0
    history: list[dict[str, Any]] = []
    try:
        W2, W1 = _weights_of(weights, model, n_l, p, m)
        J, oe = _errors(model, G0, wv, ex, W2, W1)
        scale = float(np.linalg.norm(W2 @ G0 @ (W1 * ex[:, :, None]))) ** 2
        extra: dict[str, Any] = {}
        c_now = float(constraint(model)) if constraint is not None else None
        if constraint is not None:
            extra["constraint"] = c_now
        history.append(_record("gn", 0, model, J, oe, None, step=0.0, damping=0.0, **extra))
        mu = 0.0
        for k in range(1, max_iterations + 1):
            if J ** 2 <= 1e-28 * max(scale, 1e-300):
                return IterationResult(model, "converged", history, "gn")
            P = model.frequency_response(wv)
            Phi_P = mfd_regressor(P, _zinv(wv, T), a, b, d)
            Az = _A_of(model, wv)
            pre = W2 @ np.linalg.inv(Az)
            mask = np.broadcast_to(ex[:, None, :], G0.shape)
            target = Az @ np.where(mask, G0 - P, 0.0)  # so that pre @ target = W2 (G - P)
            S = _selection(p, m, a, b, ast)
            Phi, Y, _ = _assemble(target, Phi_P, pre, W1, ex, None, S)
            if weights is not None and weight_derivative == "finite-difference":
                Phi = Phi + _weight_jacobian(model, weights, np.where(mask, G0 - P, 0.0), ex, W2, W1, S)
            keep = np.any(Phi != 0.0, axis=1) | np.any(Y != 0.0, axis=1)
            Phi, Y = Phi[keep], Y[keep]
            _check_rank(LeastSquares(Phi, Y, name="gn"), (a, b, d))
            colnorm = np.sqrt(np.sum(Phi ** 2, axis=0))  # Marquardt's scaling: the column norms
            new, first, mu0 = None, None, mu
            for _ in range(_LM_TRIES):
                delta = _gn_step(Phi, Y, mu * colnorm ** 2, S, model.theta.shape, solver, options, k, (a, b, d, ast))
                first = delta if first is None else first
                cand = _model(model.theta + delta, a, b, d, p, m, T, ast)
                cc = None
                try:  # the candidate's own weights: descent on the control-relevant criterion itself
                    Wc = _weights_of(weights, cand, n_l, p, m)
                    Jc, oec = _errors(cand, G0, wv, ex, *Wc)
                    cc = float(constraint(cand)) if constraint is not None else None
                except _BadController:
                    raise
                except (InputError, np.linalg.LinAlgError):
                    Jc = float("inf")  # no loop with this candidate (e.g. an MPC that cannot be designed)
                feasible = cc is None or (np.isfinite(cc) and (cc < 1.0 or cc <= c_now))
                if np.isfinite(Jc) and Jc <= J * (1.0 + 1e-12) and feasible:
                    new = (cand, Wc, Jc, oec, cc)
                    break
                mu = _LM_START if mu == 0.0 else mu * 10.0
            if new is None:  # no descent, from the Gauss-Newton step to the most damped one
                history.append(_record("gn", k, model, J, oe, history[-1], step=0.0, damping=mu, **extra))
                dth = float(np.linalg.norm(first) / max(np.linalg.norm(model.theta), 1e-300))
                if mu0 == 0.0 and dth <= eps1:  # the Gauss-Newton step itself is below (3.77): stationary
                    return IterationResult(model, "converged", history, "gn")
                return IterationResult(model, f"stalled: no descent of the weighted error from the Gauss-Newton "
                                       f"step (relative size {dth:.3g}) to the Levenberg-Marquardt damping "
                                       f"{mu / 10.0:.0e} at iteration {k}", history, "gn")
            step = 1.0
            used = mu
            mu = 0.0 if mu <= _LM_START else mu / 10.0
            model, (W2, W1), J, oe, c_now = new
            if constraint is not None:
                extra["constraint"] = c_now
            history.append(_record("gn", k, model, J, oe, history[-1], step=step, damping=used, **extra))
            h = history[-1]
            if h["theta_change"] <= eps1 and h["error_change"] <= eps2:
                return IterationResult(model, "converged", history, "gn")
    except _BadController:
        raise
    except (SolveFailed, InputError, np.linalg.LinAlgError) as exc:
        return IterationResult(model, f"failed: {exc}", history, "gn")
    return IterationResult(model, "max_iterations", history, "gn")


# ------------------------------------------------------------------------------------------------ entry
def _memoised(controller: Any) -> Any:
    """A controller design ``model -> controller`` that designs once per model (the weights and the spectral
    radius guard of one candidate share it); a fixed controller is returned as it is."""
    if hasattr(controller, "loop_responses") or hasattr(controller, "line_response") or not callable(controller):
        return controller
    memo: dict[bytes, Any] = {}

    def design(model: MFD) -> Any:
        key = np.ascontiguousarray(model.theta).tobytes()
        if key not in memo:
            if len(memo) >= 16:
                memo.clear()
            memo[key] = controller(model)
        return memo[key]

    return design


@dataclass
class CRPEResult(_IterationRecord):
    """The outcome of :func:`crpe_fit`.

    Attributes
    ----------
    model : MFD or None
        The fitted model (None only when the first solve failed).
    status : str
        The final stage's ``"converged"`` | ``"max_iterations"`` | ``"stalled: ..."`` | ``"failed: ..."`` (an SK
        failure stops the fit with its status).
    history : list of dict
        The SK then the Gauss-Newton iterations (``stage`` ``"sk"`` / ``"gn"``; fields of
        :class:`IterationResult`).
    weighted_error : float
        ``||W2 (G - P) T_m W1||_F`` of ``model`` with its own weights (``I, I`` unweighted).
    output_error : float
        ``||(G - P) T_m||_F``.
    stages : dict of str to str
        ``{"sk": status, "gn": status}``.
    spectral_radius : float or None
        ``max_w rho(E K_y S~)`` (3.54) of ``model`` with a controller (None unweighted).
    """

    model: MFD | None
    status: str
    history: list[dict[str, Any]]
    weighted_error: float
    output_error: float
    stages: dict[str, str]
    spectral_radius: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (model coefficients, status, stages, errors, history)."""
        mod = None
        if self.model is not None:
            a, b, d = self.model.orders
            mod = {"A": self.model.A.tolist(), "B": self.model.B.tolist(), "a": a, "b": b, "d": d,
                   "T": self.model.T, "a_structure": self.model.a_structure}
        hist = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in h.items()}
                for h in self.history]
        def num(v: float | None) -> float | None:
            return None if v is None or not np.isfinite(v) else float(v)

        return {"model": mod, "status": self.status, "stages": dict(self.stages), "iterations": self.iterations,
                "weighted_error": num(self.weighted_error), "output_error": num(self.output_error),
                "spectral_radius": num(self.spectral_radius), "history": hist}


def crpe_fit(frf: Any, a: int = 1, b: int = 1, d: int = 1, *, excited: Any = None,
             controller: Any = None, spectrum: Any = None, Wy: Any = None, a_structure: str = "full",
             solver: str = "clarabel", sk_iterations: int = 20, gn_iterations: int = 20, eps1: float = 1e-6,
             eps2: float = 1e-8, options: dict[str, Any] | None = None, sk_weighted: bool = True,
             weight_derivative: str = "fixed", radius_constraint: bool = True, skip: int | None = None,
             layout: Any = None) -> CRPEResult:
    """Control-relevant MFD fit (Figure 45): SK iteration, then Gauss-Newton on the weighted output error.

    Parameters
    ----------
    frf : crident.frequency.FrequencyResponse
        Frequency response on its DFT lines (entries of unexcited pairs not read); the sampling time is
        ``frf.T``, the frequencies ``frf.frequencies``, and a controller that takes DFT lines gets
        ``frf.indices`` and ``frf.Ns`` as they are.  A :class:`crident.record.ExperimentRecord` is fitted through
        its ETFE (:func:`crident.frequency.etfe` with ``skip`` whole cycles, default 1, and ``layout``).
    a, b, d : int
        Structural parameters (3.8)-(3.12).
    excited : array_like of bool, shape (lines, m), optional
        Zippered mask (3.22); default the columns ``frf`` defines.
    controller : LinearController or callable, optional
        None: unweighted (``W2 = I``, ``W1 = I``).  Else the controller of :func:`control_relevant_weights`
        (a callable is redesigned on every iterate); ``spectrum`` is then required.
    spectrum : array_like, shape (lines, p), (lines, p, k) or (p,)
        ``r - d`` per line (``k`` columns: a post-weight of ``k`` columns, e.g. a setpoint step in each output).
    Wy : array_like, shape (p,) or (p, p), optional
    a_structure : {"full", "diagonal"}
    solver : {"clarabel", "cvxpy", "lstsq"}
    sk_iterations, gn_iterations : int
        Iteration limits (>= 1).
    eps1, eps2 : float
        (3.77), (3.78).
    options : dict, optional
        Backend options.
    sk_weighted : bool
        With a controller: the SK stage is the weighted iteration (3.59) (default, the thesis) or, False, the
        plain output-error SK (3.31)-(3.33), the weights entering only in the Gauss-Newton stage.
    weight_derivative : {"fixed", "finite-difference"}
        Of :func:`gauss_newton` (``"fixed"``: the thesis).
    skip, layout : optional
        The ETFE's arguments when ``frf`` is a record (not with a response).
    radius_constraint : bool
        With a controller, Gauss-Newton accepts only steps that keep ``max_w rho(E K_y S~) < 1`` ((3.54),
        :func:`spectral_radius` with ``E = (G - P) T_m``, zero on the pairs that are not excited), the
        condition under which the weighted criterion approximates the closed-loop error (3.46).

    Returns
    -------
    CRPEResult

    Raises
    ------
    InputError
        Bad data or parameters (named), an order the lines cannot determine (counts named), a controller
        without a spectrum.
    """
    a, b, d = _check_orders(a, b, d, a_structure)
    frf = _response_of(frf, None, None, None, skip, layout)
    G, w, T, excited = frequency_data(frf, excited)
    T = require_finite("T", T, positive=True)
    _check_solver(solver)
    sk_n = _check_count(sk_iterations, "sk_iterations")
    gn_n = _check_count(gn_iterations, "gn_iterations")
    G0, wv, ex, _ = _check_G(G, w, excited)
    n_l, p, m = G0.shape
    weights: Weights | None = None
    if controller is not None:
        if spectrum is None:
            raise InputError("spectrum (r - d per line) is required with a controller")
        _spectrum(spectrum, n_l, p)
        _Wy(Wy, p)
        controller = _memoised(controller)

        def weights(model: MFD) -> tuple[np.ndarray, np.ndarray]:
            return control_relevant_weights(model, controller, spectrum, frf, T, Wy, include_denominator=False)
    elif spectrum is not None or Wy is not None:
        raise InputError("spectrum and Wy need a controller (controller=None is the unweighted fit)")
    if weight_derivative not in WEIGHT_DERIVATIVES:
        raise InputError(f"weight_derivative must be one of {WEIGHT_DERIVATIVES}, got {weight_derivative!r}")
    kronecker_problem(G0, wv, T, a, b, d, excited=ex, a_structure=a_structure)  # refuses undetermined orders
    mask = np.broadcast_to(ex[:, None, :], G0.shape)
    constraint = None
    if controller is not None and radius_constraint:
        def constraint(model: MFD) -> float:
            E = np.where(mask, G0 - model.frequency_response(wv), 0.0)
            return float(np.max(spectral_radius(E, model, controller, frf, T)))
    sk = sk_iterations_(G0, wv, T, a, b, d, excited=ex, weights=weights if sk_weighted else None,
                        a_structure=a_structure, solver=solver, max_iterations=sk_n, tol=eps1, options=options)
    history = list(sk.history)
    stages = {"sk": sk.status}
    final = sk
    if sk.ok and sk.model is not None:
        gn = gauss_newton(G0, wv, sk.model, excited=ex, weights=weights, solver=solver, max_iterations=gn_n,
                          eps1=eps1, eps2=eps2, options=options, weight_derivative=weight_derivative,
                          constraint=constraint)
        history += gn.history
        stages["gn"] = gn.status
        final = gn
    model = final.model
    if model is None:
        return CRPEResult(None, final.status, history, float("nan"), float("nan"), stages)
    try:
        W2, W1 = _weights_of(weights, model, n_l, p, m)
        J, oe = _errors(model, G0, wv, ex, W2, W1)
        rho = None if controller is None else float(np.max(spectral_radius(
            np.where(mask, G0 - model.frequency_response(wv), 0.0), model, controller, frf, T)))
    except (InputError, np.linalg.LinAlgError) as exc:
        return CRPEResult(model, f"failed: {exc}", history, float("nan"), float("nan"), stages)
    return CRPEResult(model, final.status, history, J, oe, stages, rho)


sk_iterations_ = sk_iterations  # crpe_fit's parameter of the same name shadows the function
