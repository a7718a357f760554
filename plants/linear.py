"""Linear MIMO plants whose elements are sums of first-order-plus-dead-time terms.

Every transfer-function element of a :class:`LinearPlant` is

.. math::

    g_{ij}(s) = \\sum_{l} \\frac{K_l e^{-\\theta_l s}}{\\tau_l s + 1},

an empty sum meaning :math:`g_{ij} = 0`.  Time is in minutes, frequencies in rad/min and signals
are arrays of shape ``(N, channels)`` in deviation variables.

Zero-order-hold discretisation
------------------------------
With sampling time ``T`` and delay ``theta = d*T + f`` (integer ``d >= 0``, ``0 <= f < T``) the
input seen by a term, ``u(t - theta)``, equals ``u[k-d-1]`` on ``[kT, kT+f)`` and ``u[k-d]`` on
``[kT+f, (k+1)T)``.  Integrating ``tau x' = -x + K u(t - theta)`` over one sample gives the exact
recursion

.. math::

    x[k+1] = a x[k] + b_1 u[k-d] + b_2 u[k-d-1], \\qquad y[k] = x[k],

with :math:`a = e^{-T/\\tau}`, :math:`b_1 = K(1 - e^{-(T-f)/\\tau})` and
:math:`b_2 = K(e^{-(T-f)/\\tau} - a)` (so :math:`b_1 + b_2 = K(1-a)`; :math:`b_2 = 0` when ``f = 0``).
The exact discrete transfer function of the term is therefore

.. math::

    h(z) = z^{-d} \\frac{b_1 z^{-1} + b_2 z^{-2}}{1 - a z^{-1}},

which is the modified z-transform of the sampled first-order-plus-delay system.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from crident.errors import InputError, as_float_array, require_int

__all__ = ["DisturbedResponse", "LinearPlant", "Term", "zoh_term_coefficients"]

#: Relative tolerance used to decide that ``theta / T`` is an integer (so ``f = 0``).
_DELAY_INTEGER_RTOL = 1e-12


@dataclass(frozen=True)
class DisturbedResponse:
    """Result of :meth:`LinearPlant.simulate_with_disturbance`: ``y = y_u + y_d`` (all ``(N, p)``), ``d``
    ``(N, nd)`` the seeded disturbance samples."""

    y: NDArray[np.float64]
    y_u: NDArray[np.float64]
    y_d: NDArray[np.float64]
    d: NDArray[np.float64]


@dataclass(frozen=True)
class Term:
    """One first-order-plus-dead-time term ``K exp(-theta s) / (tau s + 1)``.

    Attributes
    ----------
    output : int
        Output (row) index ``i``, ``0 <= i < p``.
    input : int
        Input (column) index ``j``, ``0 <= j < m``.
    K : float
        Steady-state gain (output units per input unit).
    tau : float
        Time constant in minutes, ``> 0``.
    theta : float
        Dead time in minutes, ``>= 0``.
    """

    output: int
    input: int
    K: float
    tau: float
    theta: float


def _split_delay(theta: float, T: float) -> tuple[int, float]:
    """Split ``theta = d*T + f`` with integer ``d >= 0`` and ``0 <= f < T``.

    A ratio ``theta/T`` within ``_DELAY_INTEGER_RTOL`` of an integer is treated as an integer so that
    e.g. ``theta = 0.3, T = 0.1`` gives ``d = 3, f = 0`` despite floating-point rounding.
    """
    r = theta / T
    n = round(r)
    if abs(r - n) <= _DELAY_INTEGER_RTOL * max(1.0, abs(r)):
        return int(n), 0.0
    d = math.floor(r)
    f = theta - d * T
    if f < 0.0:  # pragma: no cover - guarded by the rounding above
        f = 0.0
    return int(d), float(f)


_EXPM1_BELOW = 1e-3
"""``T/tau`` below which the ZOH coefficients are computed by ``expm1`` (see :func:`zoh_term_coefficients`)."""


def zoh_term_coefficients(K: float, tau: float, theta: float, T: float) -> tuple[float, float, float, int]:
    """Exact zero-order-hold coefficients of ``K exp(-theta s)/(tau s + 1)``.

    Parameters
    ----------
    K : float
        Gain.
    tau : float
        Time constant in minutes, ``> 0``.
    theta : float
        Dead time in minutes, ``>= 0``.
    T : float
        Sampling time in minutes, ``> 0``.

    Returns
    -------
    a, b1, b2 : float
        Coefficients of ``h(z) = z^-d (b1 z^-1 + b2 z^-2) / (1 - a z^-1)``.
    d : int
        Whole-sample part of the delay, ``theta = d*T + f``.
    """
    _check_positive(T, "T")
    _check_positive(tau, "tau")
    if not (math.isfinite(theta) and theta >= 0):
        raise InputError(f"theta must be finite and >= 0, got {theta!r}")
    d, f = _split_delay(theta, T)
    a = math.exp(-T / tau)
    e = math.exp(-(T - f) / tau)
    # 1 - e and e - a lose digits (to 0 at tau = 1e300 min) when T/tau is tiny: there use expm1, which is
    # exact to rounding; elsewhere keep the plain differences (accurate to 1e-13 above 1e-3, and
    # bit-identical to earlier releases for the thesis plants)
    x1, x2 = (T - f) / tau, f / tau
    b1 = -K * math.expm1(-x1) if x1 < _EXPM1_BELOW else K * (1.0 - e)
    b2 = 0.0 if f == 0.0 else (K * e * -math.expm1(-x2) if x2 < _EXPM1_BELOW else K * (e - a))
    return a, b1, b2, d


def _check_positive(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a real number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _is_number(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _require_control():
    try:
        import control  # noqa: PLC0415
    except ImportError as exc:  # pragma: no cover - control is installed in the test environment
        raise ImportError(
            "python-control is required for this conversion; install it with `pip install control` "
            "or `pip install crident[control]`"
        ) from exc
    return control


class LinearPlant:
    """Linear MIMO plant with sum-of-first-order-plus-dead-time elements.

    Parameters
    ----------
    elements : sequence of sequences
        Nested ``elements[i][j]`` for output ``i`` (``p`` rows) and input ``j`` (``m`` columns).
        Each element is one of: ``0`` / ``None`` / ``[]`` (zero element, no terms); a list of
        ``(K, tau, theta)`` tuples (sum of terms); or a single ``(K, tau, theta)`` tuple.
        ``K`` is the gain, ``tau > 0`` the time constant (min), ``theta >= 0`` the dead time (min).
    input_names : sequence of str, optional
        ``m`` input names; default ``u1, ..., um``.
    output_names : sequence of str, optional
        ``p`` output names; default ``y1, ..., yp``.
    disturbance : LinearPlant or None, optional
        Disturbance channel with the same ``p`` outputs and its own inputs, such that the total
        output is ``y = P u + P_d d``.  Not included in :meth:`simulate` etc.; use
        :meth:`simulate_with_disturbance` (seeded white ``d``) or ``plant.disturbance`` directly.
    name : str, optional
        Label used in ``repr``.

    Raises
    ------
    ValueError
        If the nesting is ragged or empty, a term is not a 3-tuple of reals, ``tau <= 0``,
        ``theta < 0``, a value is not finite, the names have the wrong length, or the disturbance
        does not have ``p`` outputs.

    Notes
    -----
    The object is immutable; discretisations and DFT-bin responses are cached per sampling time.
    """

    def __init__(
        self,
        elements: Sequence[Sequence[Any]],
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        disturbance: LinearPlant | None = None,
        name: str = "",
    ) -> None:
        if isinstance(elements, (str, bytes)) or not isinstance(elements, Sequence) or len(elements) == 0:
            raise InputError("elements must be a non-empty nested list elements[p][m] of term lists")
        p = len(elements)
        m: int | None = None
        parsed: list[list[tuple[tuple[float, float, float], ...]]] = []
        for i, row in enumerate(elements):
            if isinstance(row, (str, bytes)) or not isinstance(row, Sequence) or len(row) == 0:
                raise InputError(f"elements[{i}] must be a non-empty list of elements (one per input)")
            if m is None:
                m = len(row)
            elif len(row) != m:
                raise InputError(
                    f"elements is ragged: row 0 has {m} inputs but row {i} has {len(row)}; "
                    "every row must have the same number of inputs m"
                )
            parsed.append([self._parse_element(el, i, j) for j, el in enumerate(row)])
        assert m is not None
        self._p = p
        self._m = m
        self._elements = tuple(tuple(r) for r in parsed)
        terms = []
        for i in range(p):
            for j in range(m):
                for K, tau, theta in self._elements[i][j]:
                    terms.append(Term(i, j, K, tau, theta))
        self._terms: tuple[Term, ...] = tuple(terms)
        self.input_names = self._parse_names(input_names, m, "u", "input_names")
        self.output_names = self._parse_names(output_names, p, "y", "output_names")
        if disturbance is not None:
            if not isinstance(disturbance, LinearPlant):
                raise InputError("disturbance must be a LinearPlant or None")
            if disturbance.shape[0] != p:
                raise InputError(
                    f"disturbance must have p={p} outputs like the plant, got {disturbance.shape[0]}"
                )
        self.disturbance = disturbance
        self.name = str(name)
        self._disc_cache: dict[float, Any] = {}
        self._line_cache: dict[tuple[int, float], NDArray[np.complex128]] = {}

    # ------------------------------------------------------------------ construction helpers
    @staticmethod
    def _parse_term(term: Any, i: int, j: int) -> tuple[float, float, float]:
        where = f"elements[{i}][{j}]"
        if isinstance(term, (str, bytes)) or not isinstance(term, Sequence) or len(term) != 3:
            raise InputError(f"each term in {where} must be a (K, tau, theta) tuple, got {term!r}")
        if not all(_is_number(v) for v in term):
            raise InputError(f"each term in {where} must contain real numbers (K, tau, theta), got {term!r}")
        K, tau, theta = (float(v) for v in term)
        if not math.isfinite(K):
            raise InputError(f"K in {where} must be finite, got {K!r}")
        if not (math.isfinite(tau) and tau > 0):
            raise InputError(f"tau in {where} must be finite and > 0, got {tau!r}")
        if not (math.isfinite(theta) and theta >= 0):
            raise InputError(f"theta in {where} must be finite and >= 0, got {theta!r}")
        return K, tau, theta

    @classmethod
    def _parse_element(cls, el: Any, i: int, j: int) -> tuple[tuple[float, float, float], ...]:
        if el is None or (_is_number(el) and el == 0):
            return ()
        if _is_number(el):
            raise InputError(
                f"elements[{i}][{j}] is the number {el!r}; only 0 is allowed as a number (zero element)"
            )
        if isinstance(el, (str, bytes)) or not isinstance(el, Sequence):
            raise InputError(f"elements[{i}][{j}] must be 0, a (K, tau, theta) tuple or a list of them")
        if len(el) == 3 and all(_is_number(v) for v in el):
            return (cls._parse_term(el, i, j),)
        return tuple(cls._parse_term(t, i, j) for t in el)

    @staticmethod
    def _parse_names(names: Sequence[str] | None, n: int, prefix: str, label: str) -> tuple[str, ...]:
        if names is None:
            return tuple(f"{prefix}{k + 1}" for k in range(n))
        if isinstance(names, str):
            names = [names]
        names = tuple(str(s) for s in names)
        if len(names) != n:
            raise InputError(f"{label} must have {n} entries, got {len(names)}")
        return names

    # ------------------------------------------------------------------ basic properties
    @property
    def shape(self) -> tuple[int, int]:
        """``(p, m)``: number of outputs and inputs."""
        return self._p, self._m

    @property
    def elements(self) -> tuple[tuple[tuple[tuple[float, float, float], ...], ...], ...]:
        """Validated terms ``elements[i][j] = ((K, tau, theta), ...)`` (empty tuple = zero element)."""
        return self._elements

    @property
    def terms(self) -> tuple[Term, ...]:
        """All terms in row-major order (output, input, term); this is also the state order."""
        return self._terms

    @property
    def has_delay(self) -> bool:
        """True if any term has ``theta > 0``."""
        return any(t.theta > 0 for t in self._terms)

    def __repr__(self) -> str:
        label = f" {self.name!r}" if self.name else ""
        dist = f", disturbance inputs={self.disturbance.shape[1]}" if self.disturbance is not None else ""
        return f"<LinearPlant{label} p={self._p} m={self._m} terms={len(self._terms)}{dist}>"

    def gain(self) -> NDArray[np.float64]:
        """Steady-state gain ``G(0)``.

        Returns
        -------
        ndarray, shape (p, m)
            Sum of the term gains ``K`` of every element.
        """
        G = np.zeros((self._p, self._m))
        for t in self._terms:
            G[t.output, t.input] += t.K
        return G

    # ------------------------------------------------------------------ frequency responses
    @staticmethod
    def _as_frequencies(w: ArrayLike, name: str = "w") -> NDArray[np.float64]:
        w_arr = np.asarray(w, dtype=float)
        if w_arr.ndim > 1:
            raise InputError(f"{name} must be a scalar or 1-D array of frequencies (rad/min)")
        w_arr = np.atleast_1d(w_arr)
        if not np.all(np.isfinite(w_arr)):
            raise InputError(f"{name} must contain only finite frequencies")
        return w_arr

    def frequency_response(self, w: ArrayLike) -> NDArray[np.complex128]:
        """Continuous-time frequency response ``G(j w)``.

        Parameters
        ----------
        w : array_like, shape (nw,)
            Frequencies in rad/min.

        Returns
        -------
        ndarray of complex, shape (nw, p, m)
        """
        w_arr = self._as_frequencies(w)
        G = np.zeros((w_arr.size, self._p, self._m), dtype=complex)
        s = 1j * w_arr
        for t in self._terms:
            G[:, t.output, t.input] += t.K * np.exp(-t.theta * s) / (t.tau * s + 1.0)
        return G

    def _term_zoh(self, T: float) -> list[tuple[Term, float, float, float, int]]:
        return [(t, *zoh_term_coefficients(t.K, t.tau, t.theta, T)) for t in self._terms]

    def _sampled_response_z(self, zinv: NDArray[np.complex128], T: float) -> NDArray[np.complex128]:
        """Evaluate the exact ZOH transfer matrix at given values of ``z^-1``."""
        H = np.zeros((zinv.size, self._p, self._m), dtype=complex)
        for t, a, b1, b2, d in self._term_zoh(T):
            H[:, t.output, t.input] += zinv ** (d + 1) * (b1 + b2 * zinv) / (1.0 - a * zinv)
        return H

    def sampled_frequency_response(self, w: ArrayLike, T: float) -> NDArray[np.complex128]:
        """Exact frequency response of the ZOH-discretised plant, ``H(e^{j w T})``.

        Parameters
        ----------
        w : array_like, shape (nw,)
            Frequencies in rad/min (values above ``pi/T`` alias as usual).
        T : float
            Sampling time in minutes, ``> 0``.

        Returns
        -------
        ndarray of complex, shape (nw, p, m)
            Sum over terms of ``z^-d (b1 z^-1 + b2 z^-2)/(1 - a z^-1)`` at ``z = e^{j w T}``.
        """
        T = _check_positive(T, "T")
        w_arr = self._as_frequencies(w)
        return self._sampled_response_z(np.exp(-1j * w_arr * T), T)

    def line_response(self, indices: ArrayLike, Ns: int, T: float) -> NDArray[np.complex128]:
        """Sampled frequency response on DFT bins of a period of ``Ns`` samples.

        Bin ``k`` corresponds to ``w_k = 2 pi k / (Ns T)`` rad/min, so for a periodic input with DFT
        coefficients ``U[k]`` (shape (m,)) the periodic steady-state output has ``Y[k] = H[k] @ U[k]``.

        Parameters
        ----------
        indices : array_like of int, shape (nk,)
            DFT bin indices (any integers; negative bins give the complex conjugate response).
        Ns : int
            Period length in samples, ``>= 1``.
        T : float
            Sampling time in minutes, ``> 0``; with ``Ns`` it places bin ``k`` at ``w_k = 2 pi k / (Ns T)``
            (the hold of the input over each sample is part of the response).

        Returns
        -------
        ndarray of complex, shape (nk, p, m)
            Bins ``k = 0 mod Ns`` return exactly :meth:`gain`; bins ``k = Ns/2 mod Ns`` (``z = -1``)
            return the (exactly real) real part.
        """
        Ns = self._check_Ns(Ns)
        T = _check_positive(T, "T")
        idx = np.atleast_1d(np.asarray(indices))
        if idx.ndim != 1 or not (np.issubdtype(idx.dtype, np.integer) or idx.size == 0):
            raise InputError("indices must be a 1-D array of integer DFT bin indices")
        full = self._line_table(Ns, T)
        return full[np.mod(idx.astype(np.int64), Ns)].copy()

    @staticmethod
    def _check_Ns(Ns: Any) -> int:
        return require_int("Ns", Ns, 1)

    def _line_table(self, Ns: int, T: float) -> NDArray[np.complex128]:
        """Cached response on all bins ``0..Ns-1`` (read-only array of shape (Ns, p, m))."""
        key = (Ns, T)
        H = self._line_cache.get(key)
        if H is None:
            k = np.arange(Ns)
            with np.errstate(divide="ignore", invalid="ignore"):  # a = 1 (tau >> T) at z = 1: replaced below
                H = self._sampled_response_z(np.exp(-2j * np.pi * k / Ns), T)
            H[0] = self.gain()  # z = 1: (b1 + b2)/(1 - a) = K exactly
            if Ns % 2 == 0:
                H[Ns // 2] = H[Ns // 2].real  # z = -1: real coefficients give a real response
            H.setflags(write=False)
            if len(self._line_cache) > 16:
                self._line_cache.clear()
            self._line_cache[key] = H
        return H

    def _rfft_lines(self, Ns: int, T: float) -> NDArray[np.complex128]:
        return self._line_table(Ns, T)[: Ns // 2 + 1]

    # ------------------------------------------------------------------ discretisation
    def _layout(self, T: float) -> dict[str, Any]:
        """State layout of the exact ZOH realisation (cached per ``T``)."""
        lay = self._disc_cache.get(T)
        if lay is not None:
            return lay
        zoh = self._term_zoh(T)
        nt = len(zoh)
        # delay-line length needed per input: u[k-d] and (if b2 != 0) u[k-d-1]
        L = [0] * self._m
        for t, _a, _b1, b2, d in zoh:
            L[t.input] = max(L[t.input], d + (1 if b2 != 0.0 else 0))
        offsets = np.cumsum([nt, *L]).tolist()
        lay = {"zoh": zoh, "n_terms": nt, "L": L, "offset": [int(o) for o in offsets[:-1]],
               "n": int(offsets[-1])}
        self._disc_cache[T] = lay
        return lay

    def n_states(self, T: float) -> int:
        """Number of states of :meth:`discretize` for sampling time ``T`` (min)."""
        return self._layout(_check_positive(T, "T"))["n"]

    def discretize(
        self, T: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Exact zero-order-hold state-space realisation, including fractional delays.

        Parameters
        ----------
        T : float
            Sampling time in minutes, ``> 0``.

        Returns
        -------
        A : ndarray, shape (n, n)
        B : ndarray, shape (n, m)
        C : ndarray, shape (p, n)
        D : ndarray, shape (p, m)
            Always zero (every term is strictly proper after ZOH sampling).

        Notes
        -----
        State ordering (``x[k]``):

        1. one state per term, in the order of :attr:`terms`, equal to that term's contribution
           to its output at sample ``k``, obeying ``x[k+1] = a x[k] + b1 u_j[k-d] + b2 u_j[k-d-1]``;
        2. for each input ``j`` in turn, a delay line ``u_j[k-1], u_j[k-2], ..., u_j[k-L_j]`` where
           ``L_j`` is the longest past input needed by the terms of input ``j``.

        ``y = C x`` sums the term states of each output.
        """
        T = _check_positive(T, "T")
        lay = self._layout(T)
        n, nt = lay["n"], lay["n_terms"]
        A = np.zeros((n, n))
        B = np.zeros((n, self._m))
        C = np.zeros((self._p, n))
        D = np.zeros((self._p, self._m))

        def add_input(row: int, j: int, lag: int, coef: float) -> None:
            if coef == 0.0:
                return
            if lag == 0:
                B[row, j] += coef
            else:
                A[row, lay["offset"][j] + lag - 1] += coef

        for r, (t, a, b1, b2, d) in enumerate(lay["zoh"]):
            A[r, r] = a
            add_input(r, t.input, d, b1)
            add_input(r, t.input, d + 1, b2)
            C[t.output, r] = 1.0
        for j in range(self._m):
            o, L = lay["offset"][j], lay["L"][j]
            if L:
                B[o, j] = 1.0
                for q in range(1, L):
                    A[o + q, o + q - 1] = 1.0
        assert nt == len(lay["zoh"])
        return A, B, C, D

    # ------------------------------------------------------------------ time-domain simulation
    def _check_u(self, u: ArrayLike, name: str = "u") -> NDArray[np.float64]:
        u_arr = as_float_array(name, u, finite=False)
        if u_arr.ndim == 1 and self._m == 1:
            u_arr = u_arr[:, None]
        if u_arr.ndim != 2 or u_arr.shape[1] != self._m:
            raise InputError(f"{name} must have shape (N, m={self._m}), got {u_arr.shape}")
        if u_arr.shape[0] < 1:
            raise InputError(f"{name} must have at least one sample (N >= 1)")
        return as_float_array(name, u_arr)  # finite

    def steady_state(self, u_const: ArrayLike, T: float) -> NDArray[np.float64]:
        """State of :meth:`discretize` at equilibrium under a constant input.

        Parameters
        ----------
        u_const : array_like, shape (m,)
            Constant input held since ``t = -inf``.
        T : float
            Sampling time in minutes, ``> 0``.

        Returns
        -------
        ndarray, shape (n,)
            Term states equal ``K u_j``; delay-line states equal ``u_j``.
        """
        T = _check_positive(T, "T")
        u_c = as_float_array("u_const", u_const, finite=False).reshape(-1)
        if u_c.shape != (self._m,) or not np.all(np.isfinite(u_c)):
            raise InputError(f"u_const must be a finite vector of length m={self._m}")
        lay = self._layout(T)
        x = np.zeros(lay["n"])
        for r, (t, *_rest) in enumerate(lay["zoh"]):
            x[r] = t.K * u_c[t.input]
        for j in range(self._m):
            o, L = lay["offset"][j], lay["L"][j]
            x[o:o + L] = u_c[j]
        return x

    def simulate(
        self, u: ArrayLike, T: float, x0: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Simulate the exact ZOH-discretised plant.

        Parameters
        ----------
        u : array_like, shape (N, m)
            Input samples ``u[k]`` held constant on ``[kT, (k+1)T)`` (1-D allowed when ``m == 1``).
        T : float
            Sampling time in minutes, ``> 0``.
        x0 : array_like, shape (n,), optional
            Initial state in the layout of :meth:`discretize` (see :meth:`steady_state`);
            ``None`` means zero (plant at rest, zero past inputs).

        Returns
        -------
        y : ndarray, shape (N, p)
            Sampled outputs ``y[k] = y(kT)``.
        x_final : ndarray, shape (n,)
            State after the last sample, ``x[N]``, usable as ``x0`` to continue the simulation.

        Notes
        -----
        Implemented per term with :func:`scipy.signal.lfilter` (no Python loop over samples); the
        result equals iterating ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k]``.
        """
        T = _check_positive(T, "T")
        u_arr = self._check_u(u)
        N = u_arr.shape[0]
        lay = self._layout(T)
        n = lay["n"]
        if x0 is None:
            x = np.zeros(n)
        else:
            x = as_float_array("x0", x0, finite=False).reshape(-1)
            if x.shape != (n,):
                raise InputError(f"x0 must have shape (n={n},) for T={T}, got {np.shape(x0)}")
            as_float_array("x0", x)  # finite
        Lmax = max(lay["L"]) if lay["L"] else 0
        # extended inputs: ue[Lmax + k, j] = u_j[k] for k >= -Lmax (past inputs from the delay line)
        ue = np.zeros((Lmax + N, self._m))
        ue[Lmax:] = u_arr
        for j in range(self._m):
            o, L = lay["offset"][j], lay["L"][j]
            if L:
                ue[Lmax - L:Lmax, j] = x[o:o + L][::-1]
        y = np.zeros((N, self._p))
        x_final = np.zeros(n)
        for r, (t, a, b1, b2, d) in enumerate(lay["zoh"]):
            col = ue[:, t.input]
            v = b1 * col[Lmax - d:Lmax - d + N]
            if b2 != 0.0:
                v = v + b2 * col[Lmax - d - 1:Lmax - d - 1 + N]
            # w[k] = a w[k-1] + v[k] with w[-1] = x[0]  =>  w[k] = x[k+1]
            w, _ = lfilter([1.0], [1.0, -a], v, zi=np.array([a * x[r]]))
            y[0, t.output] += x[r]
            if N > 1:
                y[1:, t.output] += w[:-1]
            x_final[r] = w[-1]
        for j in range(self._m):
            o, L = lay["offset"][j], lay["L"][j]
            if L:
                x_final[o:o + L] = ue[Lmax + N - L:Lmax + N, j][::-1]
        return y, x_final

    def simulate_with_disturbance(
        self, u: ArrayLike, T: float, sigma_d2: float, seed: int | None = None, *,
        x0: ArrayLike | None = None, xd0: ArrayLike | None = None,
    ) -> DisturbedResponse:
        """Simulate ``y = P u + P_d d`` with a seeded white Gaussian disturbance ``d`` of variance ``sigma_d2``.

        This is the disturbance channel of the Shell plants (3.79)/(3.81) (``plant.disturbance``, e.g.
        ``1.44 e^{-27s}/(40s+1)`` and ``1.83 e^{-15s}/(20s+1)`` from the upper reflux duty): the thesis' noisy
        experiments add ``sigma_d^2 = 2.0`` on it (Figure 46).  ``d[k]`` is drawn i.i.d. ``N(0, sigma_d2)``
        per sample and disturbance input, and held over each sample like ``u`` (both channels use the exact
        ZOH simulation of :meth:`simulate`).

        Parameters
        ----------
        u : array_like, shape (N, m)
            Plant inputs (1-D allowed when ``m == 1``).
        T : float
            Sampling time in minutes, ``> 0``.
        sigma_d2 : float
            Variance of each disturbance input (units of ``d`` squared), ``>= 0``; ``0`` gives ``d = 0``.
        seed : int or None
            Seed of ``numpy.random.default_rng``; the same seed gives the same ``d`` (``None``: fresh entropy).
        x0, xd0 : array_like, optional
            Initial states of the plant and of the disturbance channel (layouts of their :meth:`discretize`).

        Returns
        -------
        DisturbedResponse
            ``y`` (N, p) total output, ``y_u`` (N, p) the plant part ``P u``, ``y_d`` (N, p) the disturbance
            part ``P_d d``, and ``d`` (N, nd) the drawn disturbance.

        Raises
        ------
        InputError
            The plant has no disturbance channel, ``sigma_d2`` is negative or not finite, or ``u``/``T``/the
            states are bad (as in :meth:`simulate`).
        """
        if self.disturbance is None:
            raise InputError(f"plant {self.name!r} has no disturbance channel (disturbance=None): "
                             "simulate_with_disturbance needs one")
        if not _is_number(sigma_d2) or not math.isfinite(float(sigma_d2)) or float(sigma_d2) < 0:
            raise InputError(f"sigma_d2 must be a finite number >= 0 (a variance), got {sigma_d2!r}")
        y_u, _ = self.simulate(u, T, x0)
        N = y_u.shape[0]
        nd = self.disturbance.shape[1]
        d = math.sqrt(float(sigma_d2)) * np.random.default_rng(seed).standard_normal((N, nd))
        y_d, _ = self.disturbance.simulate(d, T, xd0)
        return DisturbedResponse(y=y_u + y_d, y_u=y_u, y_d=y_d, d=d)

    def periodic_steady_state(self, u: ArrayLike, T: float) -> NDArray[np.float64]:
        """Exact periodic steady-state output for a periodic input.

        Parameters
        ----------
        u : array_like, shape (Ns, m)
            One period of the periodic input sequence.
        T : float
            Sampling time in minutes, ``> 0``.

        Returns
        -------
        ndarray, shape (Ns, p)
            One period of the output once transients have died out, aligned with ``u`` (sample ``k``
            of the result corresponds to sample ``k`` of ``u``), computed as
            ``irfft(H[k] @ rfft(u)[k])`` with the sampled response on the DFT bins (DC bin = gain,
            Nyquist bin real).
        """
        T = _check_positive(T, "T")
        u_arr = self._check_u(u)
        Ns = u_arr.shape[0]
        U = np.fft.rfft(u_arr, axis=0)
        H = self._rfft_lines(Ns, T)
        Y = np.einsum("kpm,km->kp", H, U)
        return np.fft.irfft(Y, n=Ns, axis=0)

    def check_excitation(self, indices: ArrayLike, Ns: int, T: float, *, rtol: float = 1e-12) -> NDArray[np.float64]:
        """Refuse a plant whose outputs carry no power on the excited lines.

        A plant with a zero gain row (legal), or a time constant so long that ``T/tau`` underflows the
        sampled response, has an output with zero power on the lines: its crest factor ``max|y|/rms(y)``
        is undefined.  This check names the output before a formulation divides by that rms.

        Parameters
        ----------
        indices : array_like of int, shape (nk,)
            Excited DFT bins (the layout's line indices), ``1 <= k < Ns/2``.
        Ns : int
            Period in samples.
        T : float
            Sampling time in minutes, ``> 0``.
        rtol : float, optional
            An output is refused when its response power on the lines is ``<= rtol**2`` times the largest
            output's (or exactly zero, or not finite); default ``1e-12``.

        Returns
        -------
        ndarray, shape (p,)
            Response power per output, ``sum_k sum_j |H[k, i, j]|^2`` (output units squared per input unit
            squared), all positive.

        Raises
        ------
        InputError
            An output has zero or underflowing response power on the lines (the message names it).
        """
        rtol = float(rtol)
        if not (math.isfinite(rtol) and rtol >= 0):
            raise InputError(f"rtol must be finite and >= 0, got {rtol!r}")
        H = self.line_response(indices, Ns, T)
        power = np.sum(np.abs(H) ** 2, axis=(0, 2)) if H.size else np.zeros(self._p)
        top = float(np.max(power)) if power.size else 0.0
        for i, pw in enumerate(power):
            if not (math.isfinite(pw) and pw > 0.0 and pw > rtol**2 * top):
                raise InputError(
                    f"output {self.output_names[i]} of plant {self.name or 'LinearPlant'} has zero response "
                    f"power {pw:.3g} on the {H.shape[0]} excited lines at T = {T:g} min (a zero gain row, or "
                    f"T/tau underflowing): its crest factor 1/rms(y) is undefined")
        return power

    # ------------------------------------------------------------------ gain analysis
    def svd(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Singular value decomposition of the steady-state gain, ``G(0) = U diag(S) Vt``.

        Returns
        -------
        U : ndarray, shape (p, r)
            Output directions, ``r = min(p, m)``.
        S : ndarray, shape (r,)
            Singular values in decreasing order.
        Vt : ndarray, shape (r, m)
            Input directions as rows.

        Notes
        -----
        Sign convention: each input direction (row of ``Vt``) is signed so that its first
        non-negligible component is negative, with the matching column of ``U`` flipped too (so the
        product is unchanged).  This reproduces the MATLAB output printed in the thesis, e.g. (2.48).
        """
        G = self.gain()
        U, S, Vt = np.linalg.svd(G, full_matrices=False)
        for k in range(Vt.shape[0]):
            v = Vt[k]
            tol = 1e-12 * max(np.max(np.abs(v)), 1e-300)
            first = v[np.flatnonzero(np.abs(v) > tol)[0]]
            if first > 0:
                Vt[k] *= -1.0
                U[:, k] *= -1.0
        return U, S, Vt

    def high_gain_direction(self) -> NDArray[np.float64]:
        """Unit input direction of the largest singular value of the gain, shape (m,).

        Sign convention as in :meth:`svd` (first non-negligible component negative).
        """
        return self.svd()[2][0].copy()

    def low_gain_direction(self) -> NDArray[np.float64]:
        """Unit input direction of the smallest of the ``min(p, m)`` singular values, shape (m,).

        Sign convention as in :meth:`svd` (first non-negligible component negative).  For
        ``m > p`` the null space of the gain is not considered.
        """
        return self.svd()[2][-1].copy()

    def condition_number(self) -> float:
        """Ratio of largest to smallest of the ``min(p, m)`` gain singular values (``inf`` if singular)."""
        S = np.linalg.svd(self.gain(), compute_uv=False)
        return float(S[0] / S[-1]) if S[-1] > 0 else math.inf

    def rga(self) -> NDArray[np.float64]:
        """Relative gain array ``G(0) * inv(G(0)).T`` (element-wise product), shape (p, m).

        For non-square plants the pseudo-inverse is used (generalised RGA).

        Raises
        ------
        ValueError
            If the plant is square and its gain matrix is singular.
        """
        G = self.gain()
        if self._p == self._m:
            S = np.linalg.svd(G, compute_uv=False)
            if S[-1] <= S[0] * 1e3 * np.finfo(float).eps:
                raise InputError("rga requires a nonsingular steady-state gain matrix")
            return G * np.linalg.inv(G).T
        return G * np.linalg.pinv(G).T

    # ------------------------------------------------------------------ python-control interop
    def to_control(self, T: float | None = None, pade_order: int | None = None) -> Any:
        """Convert to a python-control system.

        Parameters
        ----------
        T : float, optional
            If given (min, ``> 0``), return the exact ZOH ``control.StateSpace`` of
            :meth:`discretize` with ``dt=T`` (delays included exactly).
        pade_order : int, optional
            Continuous case only: approximate every ``exp(-theta s)`` by a Pade approximant of this
            order (``control.pade``).  Required when the plant has delays and ``T`` is None.

        Returns
        -------
        control.TransferFunction or control.StateSpace
            Continuous MIMO ``TransferFunction`` (``T`` None) or discrete ``StateSpace``.

        Raises
        ------
        ValueError
            If ``T`` is None, the plant has delays and ``pade_order`` is not given, or
            ``pade_order`` is not a non-negative integer.
        ImportError
            If python-control is not installed.
        """
        control = _require_control()
        if T is not None:
            T = _check_positive(T, "T")
            A, B, C, D = self.discretize(T)
            return control.ss(A, B, C, D, T)
        if pade_order is not None:
            pade_order = require_int("pade_order", pade_order, 0)
        if self.has_delay and pade_order is None:
            raise InputError(
                "python-control has no pure delays: pass T for an exact discrete model or pade_order "
                "for a Pade approximation of the delays"
            )
        nums: list[list[NDArray[np.float64]]] = []
        dens: list[list[NDArray[np.float64]]] = []
        for i in range(self._p):
            nrow, drow = [], []
            for j in range(self._m):
                num, den = self._element_polynomials(self._elements[i][j], pade_order, control)
                nrow.append(num)
                drow.append(den)
            nums.append(nrow)
            dens.append(drow)
        return control.TransferFunction(nums, dens)

    @staticmethod
    def _element_polynomials(
        terms: tuple[tuple[float, float, float], ...], pade_order: int | None, control: Any
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Numerator/denominator (descending powers of s) of one element."""
        if not terms:
            return np.array([0.0]), np.array([1.0])
        if pade_order is None or all(th == 0 for _, _, th in terms):
            # group equal time constants so that the denominator has no repeated roots
            groups: dict[float, float] = {}
            for K, tau, _ in terms:
                groups[tau] = groups.get(tau, 0.0) + K
            taus = list(groups)
            den = np.array([1.0])
            for tau in taus:
                den = np.polymul(den, [tau, 1.0])
            num = np.array([0.0])
            for tau in taus:
                part = np.array([groups[tau]])
                for other in taus:
                    if other != tau:
                        part = np.polymul(part, [other, 1.0])
                num = np.polyadd(num, part)
            return np.atleast_1d(np.trim_zeros(num, "f")) if np.any(num) else np.array([0.0]), den
        total = None
        for K, tau, theta in terms:
            g = control.tf([K], [tau, 1.0])
            if theta > 0:
                pn, pd = control.pade(theta, int(pade_order))
                g = g * control.tf(pn, pd)
            total = g if total is None else total + g
        return np.asarray(total.num[0][0], dtype=float), np.asarray(total.den[0][0], dtype=float)

    @classmethod
    def from_control(cls, sys: Any, rtol: float = 1e-8, **kwargs: Any) -> LinearPlant:
        """Build a delay-free plant from a continuous python-control system.

        Every element must be a sum of first-order lags ``K/(tau s + 1)`` (strictly proper, real
        negative poles).  A ``TransferFunction`` element is reduced with ``minreal`` and expanded in
        partial fractions ``sum_l r_l/(s - p_l)`` with ``tau_l = -1/p_l`` and ``K_l = -r_l/p_l``
        (its poles must then be simple).  A ``StateSpace`` system is diagonalised,
        ``A = V diag(p) V^-1``, giving per mode ``r = (C v)(w^T B)``; terms of equal ``tau`` are merged.

        Parameters
        ----------
        sys : control.TransferFunction or control.StateSpace
            Continuous-time system (``dt`` 0 or None).
        rtol : float, optional
            Relative tolerance for imaginary parts, repeated poles and negligible residues.
        **kwargs
            Passed to :class:`LinearPlant` (``input_names``, ``output_names``, ``disturbance``, ``name``).

        Returns
        -------
        LinearPlant

        Raises
        ------
        ValueError
            If ``sys`` is discrete-time or not a python-control LTI system, or an element is not a
            sum of first-order lags (nonzero feedthrough / not strictly proper, complex, repeated
            (TF) or defective (SS), or non-negative poles).
        """
        control = _require_control()
        if not isinstance(sys, control.LTI):
            raise InputError("sys must be a python-control TransferFunction or StateSpace")
        if sys.dt not in (0, None):
            raise InputError(f"sys must be continuous-time (dt=0), got dt={sys.dt!r}")
        if isinstance(sys, control.StateSpace):
            elements = cls._terms_from_state_space(sys, rtol)
            return cls(elements, **kwargs)
        if not isinstance(sys, control.TransferFunction):
            raise InputError("sys must be a python-control TransferFunction or StateSpace")
        p, m = sys.noutputs, sys.ninputs
        elements = []
        for i in range(p):
            row = []
            for j in range(m):
                el = control.tf(sys.num[i][j], sys.den[i][j])
                num_all = np.atleast_1d(np.asarray(el.num[0][0], dtype=float))
                if np.any(num_all != 0):
                    el = el.minreal(tol=None)
                num = np.atleast_1d(np.asarray(el.num[0][0], dtype=float))
                den = np.atleast_1d(np.asarray(el.den[0][0], dtype=float))
                row.append(cls._first_order_terms(num, den, rtol, f"element ({i}, {j})"))
            elements.append(row)
        return cls(elements, **kwargs)

    @staticmethod
    def _terms_from_state_space(sys: Any, rtol: float) -> list[list[list[tuple[float, float, float]]]]:
        A = np.atleast_2d(np.asarray(sys.A, dtype=float))
        B = np.asarray(sys.B, dtype=float).reshape(A.shape[0], sys.ninputs)
        C = np.asarray(sys.C, dtype=float).reshape(sys.noutputs, A.shape[0])
        D = np.asarray(sys.D, dtype=float).reshape(sys.noutputs, sys.ninputs)
        p, m = D.shape
        scale = max(np.max(np.abs(D), initial=0.0), 1.0)
        if np.any(np.abs(D) > rtol * scale):
            raise InputError("sys has nonzero feedthrough D: elements must be strictly proper sums of lags")
        elements: list[list[list[tuple[float, float, float]]]] = [[[] for _ in range(m)] for _ in range(p)]
        if A.size == 0:
            return elements
        lam, V = np.linalg.eig(A)
        if np.any(np.abs(lam.imag) > rtol * np.maximum(np.abs(lam), 1.0)):
            raise InputError("sys has complex poles; only sums of K/(tau s + 1) are supported")
        if np.linalg.cond(V) > 1.0 / (rtol * 1e-4):
            raise InputError(
                "sys has a defective (repeated, non-diagonalisable) A; only sums of lags are supported"
            )
        lam = lam.real
        if np.any(lam >= 0):
            raise InputError("sys has a pole at s >= 0; tau > 0 requires poles in the open left half-plane")
        V = V.real
        W = np.linalg.inv(V)
        CV = C @ V  # (p, n)
        WB = W @ B  # (n, m)
        taus = -1.0 / lam
        for i in range(p):
            for j in range(m):
                K = -(CV[i] * WB[:, j]) / lam  # residue r = (C v)(w^T B), K = -r/p
                groups: dict[float, float] = {}
                for k in np.argsort(taus):
                    key = next((t for t in groups if abs(t - taus[k]) <= rtol * 1e2 * t), float(taus[k]))
                    groups[key] = groups.get(key, 0.0) + float(K[k])
                kscale = max((abs(v) for v in groups.values()), default=0.0)
                elements[i][j] = [
                    (Kg, tau, 0.0) for tau, Kg in groups.items() if abs(Kg) > rtol * max(kscale, 1e-300)
                ]
        return elements

    @staticmethod
    def _first_order_terms(
        num: NDArray[np.float64], den: NDArray[np.float64], rtol: float, where: str
    ) -> list[tuple[float, float, float]]:
        scale_n = np.max(np.abs(num)) if num.size else 0.0
        if scale_n == 0.0:
            return []
        lead = 0
        while lead < num.size - 1 and abs(num[lead]) <= 1e-12 * scale_n:  # numerically zero leading terms
            lead += 1
        num = num[lead:]
        den = np.trim_zeros(den, "f")
        if den.size == 0:
            raise InputError(f"{where} has a zero denominator")
        if num.size >= den.size:
            raise InputError(f"{where} is not strictly proper; only sums of K/(tau s + 1) are supported")
        poles = np.roots(den)
        if np.any(np.abs(poles.imag) > rtol * np.maximum(np.abs(poles), 1.0)):
            raise InputError(f"{where} has complex poles; only sums of K/(tau s + 1) are supported")
        poles = poles.real
        if np.any(poles >= 0):
            raise InputError(
                f"{where} has a pole at s >= 0; tau > 0 requires poles in the open left half-plane"
            )
        ps = np.sort(poles)
        if ps.size > 1 and np.any(np.diff(ps) <= rtol * 1e2 * np.abs(ps[1:])):
            raise InputError(
                f"{where} has repeated poles; only sums of distinct first-order lags are supported"
            )
        dden = np.polyder(den)
        terms = []
        res = np.polyval(num, poles) / np.polyval(dden, poles)
        res_scale = np.max(np.abs(res / poles))
        for r, pole in zip(res, poles, strict=True):
            K = -r / pole
            if abs(K) <= rtol * res_scale:  # cancelled pole/zero pair
                continue
            terms.append((float(K), float(-1.0 / pole), 0.0))
        return terms
