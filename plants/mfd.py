"""Left matrix fraction descriptions ``y = A(q)^-1 B(q) u`` with structural parameters ``(a, b, d)``.

The parameterisation is the thesis' (Chapter 3, (3.8)-(3.12)), with ``xi^-1 = q^-1 = e^{-j w T}``:

.. math::

    B(q^{-1}) = \\sum_{k=d}^{d+b-1} B_k q^{-k}, \\quad B_k \\in \\mathbb{R}^{p\\times m}, \\qquad
    A(q^{-1}) = I_p + \\sum_{k=1}^{a} A_k q^{-k}, \\quad A_k \\in \\mathbb{R}^{p\\times p},

``d`` leading zero coefficients and ``b`` nonzero ones in ``B``, ``a`` in ``A``.  The parameter matrix is
(3.11) ``theta = [B_d ... B_{d+b-1} A_1 ... A_a]`` (``p x (m b + p a)``).  The thesis uses full ``A_k``
("full polynomial matrices are used in this chapter"); ``a_structure="diagonal"`` gives the diagonal
denominator of Rivera and Gaikwad (1995) (one denominator per output; ``A_k`` diagonal, ``theta`` keeps the
full ``p x p`` blocks with zero off-diagonals).  Per-element structural parameters reduce to the scalars
by (3.12), :func:`structural_parameters`.

Regressor and sign convention
-----------------------------
The equation error (3.16)/(3.18) is ``E~(w) = A G - B = G - theta Phi(w)`` with the regressor (3.20)

.. math::

    \\Phi(w) = [I_m q^{-d}; \\dots; I_m q^{-(d+b-1)}; -G(w) q^{-1}; \\dots; -G(w) q^{-a}]
    \\in \\mathbb{C}^{(m b + p a) \\times m},

the minus sign on the ``G`` rows making ``theta`` exactly (3.11) (the thesis leaves the sign to ``A_k``).
With orthogonal (zippered) multisines the error is taken only on the excited columns, (3.21)-(3.22):
``E~(w_i) T_m(w_i)`` with ``T_m(w_i) = diag(excited[i, :])`` (:func:`zippered_permutation`).

An MFD with these orders is exactly an ARX model ``A(q) y = B(q) u`` with ``na = a``, ``nb = b``, ``nk = d``
(:class:`~crident.plants.ARXModel`), which evaluates and realises it: :meth:`MFD.to_arx` always exists for
this structure, and the frequency responses, gain and state space below are the ARX model's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crident.errors import InputError, require_choice, require_finite, require_int

from .arx import ARXModel

__all__ = ["MFD", "mfd_regressor", "structural_parameters", "zippered_permutation"]

A_STRUCTURES = ("full", "diagonal")


def structural_parameters(a_ij: ArrayLike, b_ij: ArrayLike, d_ij: ArrayLike) -> tuple[int, int, int]:
    """The scalar structural parameters (3.12) from per-element ones.

    Parameters
    ----------
    a_ij : array_like of int, shape (p, p) or (p,)
        Denominator orders per element (or per output row).
    b_ij, d_ij : array_like of int, shape (p, m)
        Numerator coefficient counts and delays per element.

    Returns
    -------
    (a, b, d) : tuple of int
        ``a = max a_ij``, ``b = max b_ij``, ``d = min d_ij``.

    Notes
    -----
    The thesis defines ``b`` as the maximal count; a full ``B`` whose elements start at different delays
    needs ``max(d_ij + b_ij) - min d_ij`` coefficients to hold them all, which this function does not
    widen to (it reports (3.12) as written).
    """
    out = []
    for name, v, low in (("a_ij", a_ij, 0), ("b_ij", b_ij, 1), ("d_ij", d_ij, 0)):
        arr = np.asarray(v)
        if arr.size == 0 or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < low):
            raise InputError(f"{name} must be a non-empty integer array with entries >= {low}, got {v!r}")
        out.append(arr)
    return int(out[0].max()), int(out[1].max()), int(out[2].min())


def zippered_permutation(excited: ArrayLike) -> NDArray[np.float64]:
    """The permutation matrices ``T_m(w_i)`` of (3.22), one per line.

    Parameters
    ----------
    excited : array_like of bool, shape (lines, m)
        ``excited[i, j]``: input ``j`` has power on line ``i``.

    Returns
    -------
    ndarray, shape (lines, m, m)
        ``diag(excited[i])`` per line (a zippered design has one 1 per line).
    """
    e = np.asarray(excited)
    if e.ndim != 2 or e.dtype != bool:
        raise InputError(f"excited must be a boolean array of shape (lines, m), got {e.dtype} {e.shape}")
    out = np.zeros((*e.shape, e.shape[1]))
    idx = np.arange(e.shape[1])
    out[:, idx, idx] = e
    return out


def mfd_regressor(G: ArrayLike, zinv: ArrayLike, a: int, b: int, d: int) -> NDArray[np.complex128]:
    """The regressor ``Phi(w_i)`` of (3.20) per line (sign convention of the module notes).

    Parameters
    ----------
    G : array_like of complex, shape (lines, p, m)
        Frequency response ``G(w_i)``.
    zinv : array_like of complex, shape (lines,)
        ``q^-1 = e^{-j w_i T}`` per line.
    a, b, d : int
        Structural parameters (``a >= 0``, ``b >= 1``, ``d >= 0``).

    Returns
    -------
    ndarray of complex, shape (lines, m b + p a, m)
        ``[I q^-d; ...; I q^-(d+b-1); -G q^-1; ...; -G q^-a]``, so that ``G - theta Phi = A G - B``.
    """
    a, b, d = require_int("a", a, 0), require_int("b", b, 1), require_int("d", d, 0)
    Gv = np.asarray(G, dtype=complex)
    if Gv.ndim != 3:
        raise InputError(f"G must have shape (lines, p, m), got {Gv.shape}")
    n_l, p, m = Gv.shape
    z = np.asarray(zinv, dtype=complex).reshape(-1)
    if z.shape != (n_l,):
        raise InputError(f"zinv must have one value per line ({n_l}), got shape {np.shape(zinv)}")
    eye = np.eye(m)[None]
    rows = [eye * z[:, None, None] ** k for k in range(d, d + b)]
    rows += [-Gv * z[:, None, None] ** k for k in range(1, a + 1)]
    return np.concatenate(rows, axis=1)


class MFD:
    """A discrete left MFD ``y = A(q)^-1 B(q) u`` (see the module notes).

    Parameters
    ----------
    A : array_like, shape (a, p, p)
        ``A_1 .. A_a`` (``A_0 = I`` implied; ``a = 0`` allowed, shape ``(0, p, p)``, an FIR ``B``).
    B : array_like, shape (b, p, m)
        ``B_d .. B_{d+b-1}``, ``b >= 1``.
    d : int
        Leading zero coefficients of ``B`` (the delay in samples), ``>= 0``.
    T : float
        Sampling time (min), ``> 0``.
    a_structure : {"full", "diagonal"}
        ``"diagonal"`` requires every ``A_k`` to be diagonal.
    name : str
        Label.

    Raises
    ------
    InputError
        Bad shapes, non-finite coefficients, ``d < 0``, ``T <= 0``, an unknown ``a_structure``, or
        off-diagonal entries in a diagonal structure.
    """

    def __init__(self, A: ArrayLike, B: ArrayLike, d: int, T: float, *, a_structure: str = "full",
                 name: str = "mfd") -> None:
        require_choice("a_structure", a_structure, A_STRUCTURES)
        self.d = require_int("d", d, 0)
        self.T = require_finite("T", T, positive=True)
        self._arx = ARXModel(A, B, self.d, self.T, name=name)  # validates shapes and finiteness
        self.A, self.B = self._arx.A, self._arx.B
        if a_structure == "diagonal":
            off = self.A * (1.0 - np.eye(self.A.shape[1]))[None]
            if np.any(off != 0.0):
                raise InputError("a_structure='diagonal' needs diagonal A_k; A has nonzero off-diagonal entries")
        self.a_structure = a_structure
        self.name = str(name)

    # ------------------------------------------------------------------ structure and parameters
    @property
    def shape(self) -> tuple[int, int]:
        """``(p, m)``."""
        return self._arx.shape

    @property
    def orders(self) -> tuple[int, int, int]:
        """The structural parameters ``(a, b, d)``."""
        return int(self.A.shape[0]), int(self.B.shape[0]), self.d

    @property
    def theta(self) -> NDArray[np.float64]:
        """``[B_d ... B_{d+b-1} A_1 ... A_a]`` of (3.11), shape ``(p, m b + p a)``."""
        blocks = [*self.B, *self.A]
        return np.concatenate(blocks, axis=1)

    @property
    def n_parameters(self) -> int:
        """Free parameters: ``p (m b + p a)`` (full) or ``p m b + p a`` (diagonal)."""
        a, b, _ = self.orders
        p, m = self.shape
        return p * m * b + (p * p * a if self.a_structure == "full" else p * a)

    @classmethod
    def from_theta(cls, theta: ArrayLike, a: int, b: int, d: int, p: int, m: int, T: float,
                   **kwargs: Any) -> MFD:
        """The MFD of a parameter matrix ``theta`` (shape ``(p, m b + p a)``, layout (3.11))."""
        a, b, d = require_int("a", a, 0), require_int("b", b, 1), require_int("d", d, 0)
        th = np.asarray(theta, dtype=float)
        n = m * b + p * a
        if th.shape != (p, n):
            raise InputError(f"theta must have shape (p={p}, m b + p a={n}) for a={a}, b={b}, m={m}, "
                             f"got {th.shape}")
        B = np.stack([th[:, k * m:(k + 1) * m] for k in range(b)])
        A = np.stack([th[:, m * b + k * p: m * b + (k + 1) * p] for k in range(a)]) if a else np.zeros((0, p, p))
        return cls(A, B, d, T, **kwargs)

    def __repr__(self) -> str:
        a, b, d = self.orders
        p, m = self.shape
        return f"MFD({self.name!r}, p={p}, m={m}, a={a}, b={b}, d={d}, A {self.a_structure}, T={self.T})"

    def regressor(self, G: ArrayLike, w: ArrayLike) -> NDArray[np.complex128]:
        """``Phi(w_i)`` of (3.20) for a frequency response ``G`` (lines, p, m) at ``w`` (rad/min) with this
        model's orders and ``T`` (:func:`mfd_regressor`)."""
        a, b, d = self.orders
        return mfd_regressor(G, np.exp(-1j * np.asarray(w, dtype=float) * self.T), a, b, d)

    def equation_error(self, G: ArrayLike, w: ArrayLike) -> NDArray[np.complex128]:
        """``E~(w_i) = G - theta Phi(w_i) = A G - B`` (3.18), shape (lines, p, m)."""
        Gv = np.asarray(G, dtype=complex)
        return Gv - np.einsum("pn,lnm->lpm", self.theta, self.regressor(Gv, w))

    # ------------------------------------------------------------------ evaluation (through ARX)
    def to_arx(self) -> ARXModel:
        """The same model as an :class:`~crident.plants.ARXModel` (``na = a``, ``nb = b``, ``nk = d``)."""
        return ARXModel(self.A, self.B, self.d, self.T, name=self.name)

    def frequency_response(self, w: ArrayLike) -> NDArray[np.complex128]:
        """``A(e^{-j w T})^-1 B(e^{-j w T})`` at ``w`` (rad/min) with the model's own ``T``, shape (nw, p, m)."""
        return self._arx.frequency_response(w)

    def line_response(self, indices: ArrayLike, Ns: int, T: float) -> NDArray[np.complex128]:
        """Response on DFT lines ``2 pi i_l / (Ns T)`` (the :class:`~crident.plants.LinearPlant` convention)."""
        return self._arx.line_response(indices, Ns, T)

    def gain(self) -> NDArray[np.float64]:
        """Steady-state gain ``A(1)^-1 B(1)``, shape (p, m) (refused when ``A(1)`` is singular)."""
        return self._arx.gain()

    def discretize(self, T: float | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                          NDArray[np.float64], NDArray[np.float64]]:
        """A state space ``(A, B, C, D)`` like :meth:`LinearPlant.discretize` (that of :meth:`to_arx`)."""
        return self._arx.discretize(T)

    def periodic_steady_state(self, u: ArrayLike, T: float | None = None) -> NDArray[np.float64]:
        """Periodic steady-state output for one period ``u`` (shape (Ns, m))."""
        return self._arx.periodic_steady_state(u, T)

    def simulate(self, u: ArrayLike) -> NDArray[np.float64]:
        """Simulation from rest, shape (N, p)."""
        return self._arx.simulate(u)

    def poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of the state matrix of :meth:`discretize`."""
        return self._arx.poles()
