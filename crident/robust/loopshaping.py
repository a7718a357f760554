"""Robust loopshaping bounds from identification data (thesis Chapter 4, Section 6, (4.81)-(4.115)).

The interconnection is the thesis' Figure 71: a square ``n x n`` plant known as a measured response ``P~``
(per frequency line) with additive uncertainty ``P = P~ + E Delta L`` (``Delta`` one complex scalar per
uncertain element, column-major, ``|delta_ij| <= 1``, radius ``l_ij``: (4.14)-(4.21) with the product read as
``E Delta L``), an optional input weight ``W_u`` and the sensitivity weight ``W_p``.  The disturbance enters
twice, so that ``mu`` of the robust-performance matrix ``M`` (4.86) bounds the sum of the weighted terms.
``M`` is written as a lower LFT of the loop's ``T`` (``S`` or ``H = I - S``),
``M = N11 + N12 T (I - N22 T)^-1 N21`` (4.79), with ``N`` independent of the controller:

on the data (``T = S~`` or ``H~``, (4.90)-(4.100))
    ``N11^H = [0; 0; W_p [E I I]]``, ``N12^H = [-L P~^-1; -W_u P~^-1; -W_p]``, ``N21 = [E I I]``,
    ``N22 = 0`` (without ``W_u`` its row and one ``I`` of ``N21`` are dropped); ``N11^S = N11^H + N12^H N21``,
    ``N12^S = -N12^H``;
on a fitted model ``P^`` (``T = S^`` or ``H^``, (4.101)-(4.112))
    ``N^H^``: ``N11 = N11^H``, ``N12 = N12^H P~ P^^-1 = [-L P^^-1; -W_u P^^-1; -W_p P~ P^^-1]`` ((4.104)
    prints ``N11``: a slip), ``N22 = -E_m``, ``E_m = (P~ - P^) P^^-1``; ``N^S^``: ``N11 = N11^S``,
    ``N12 = N12^S``, ``N21 = P^ P~^-1 N21`` ((4.111) prints ``P~ P^^-1``: a slip), ``N22 = E_s``,
    ``E_s = (P~ - P^) P~^-1``.

The bound ``c_T`` of (4.113)-(4.115) (``k = 1``): if ``mu_Delta(N11) < 1`` and ``sigma_max(T) <= c_T`` then
``mu_Delta(M) < 1`` (and ``det(I - N22 T) != 0``), where ``c_T`` is the largest ``c`` with
``mu_{diag(Delta, T)}([N11 N12; c N21 c N22]) <= 1``.  It is found per line on the D-scaling *upper* bound of
:func:`crident.robust.ssv.mu_upper` (non-decreasing in ``c``), so every reported ``c_T`` comes with a
certificate: the upper bound at ``c_T`` is at most 1.  The search starts from a small-gain bound that the
D-scaling of ``N11`` certifies, widens the bracket by a factor 8 until the bound exceeds 1 (or ``c_max``:
"unbounded") and closes it by Illinois false position on ``log mu`` against ``log c`` to ``rtol``.  A step
whose upper bound did not converge never counts as a pass.

Each line's status is one of

``"available"``
    ``mu(N11) < 1`` (upper bound) and a finite ``c_T``;
``"unavailable"``
    ``mu(N11) >= 1``: no bound on ``T`` gives robust performance there (the value is in ``mu_N11``);
``"unbounded"``
    the bound stays below 1 up to ``c_max``;
``"undefined"``
    the LFT needs the inverse of a (numerically) singular ``P~`` or ``P^`` on the line (flagged, not raised);
``"not_converged"``
    ``mu(N11)`` did not converge, so availability is not decided, or no ``c > 0`` passed with a converged
    upper bound.

For a SISO plant the closed forms (4.5) (Braatz et al. 1991) are :func:`siso_bounds`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident.errors import InputError, require_finite
from crident.robust.ssv import mu, mu_upper
from crident.robust.structure import BlockStructure

__all__ = ["LoopshapingBounds", "LoopshapingLFT", "STATUSES", "loopshaping_bounds", "loopshaping_lft",
           "siso_bounds", "lft_close"]

STATUSES = ("available", "unavailable", "unbounded", "undefined", "not_converged")
_COND_MAX = 1e12


# ----------------------------------------------------------------------------------------------- inputs
def _complex_lines(name: str, value: Any, lines: int | None = None, n: int | None = None) -> np.ndarray:
    """A finite complex ``(lines, n, n)`` stack (a ``FrequencyResponse``'s response is taken)."""
    raw = getattr(value, "response", value)
    try:
        A = np.asarray(raw, dtype=complex)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a complex array of shape (lines, n, n) or a FrequencyResponse") from exc
    if A.ndim == 2 and lines is None:
        A = A[None]
    if A.ndim != 3 or A.shape[1] != A.shape[2] or A.shape[0] == 0 or A.shape[1] == 0:
        raise InputError(f"{name} must have shape (lines, n, n) with a square plant (the LFTs need its inverse), "
                         f"got shape {A.shape}")
    if lines is not None and A.shape != (lines, n, n):
        raise InputError(f"{name} must have shape ({lines}, {n}, {n}) like the response, got {A.shape}")
    bad = ~np.isfinite(A)
    if np.any(bad):
        where = sorted({int(i) for i in np.argwhere(bad)[:, 0]})
        raise InputError(f"{name} must be finite: NaN or inf on {int(bad.sum())} entries, lines {where[:8]} "
                         "(an element the data do not define has no bound)")
    return A


def _weight(name: str, value: Any, lines: int, n: int) -> np.ndarray:
    """A weight as ``(lines, n, n)``: a scalar, one value per line ``(lines,)`` or a matrix per line."""
    try:
        W = np.asarray(value, dtype=complex)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be complex numbers: a scalar, (lines,) or (lines, n, n)") from exc
    if W.ndim == 0:
        W = np.broadcast_to(W, (lines,))
    if W.ndim == 1:
        if W.shape != (lines,):
            raise InputError(f"{name} must have one value per line ({lines},), got {W.shape}")
        W = W[:, None, None] * np.eye(n)
    elif W.shape != (lines, n, n):
        raise InputError(f"{name} must be a scalar, ({lines},) or ({lines}, {n}, {n}), got {W.shape}")
    if not np.all(np.isfinite(W)):
        raise InputError(f"{name} must be finite (NaN or inf found)")
    return np.array(W)


def _radii(value: Any, lines: int, n: int) -> tuple[np.ndarray, bool]:
    """Elementwise radii ``(lines, n, n)`` or lumped ``(lines,)``, nonnegative and finite."""
    try:
        R = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError("radii must be real numbers: (lines, n, n) elementwise or (lines,) lumped") from exc
    if R.ndim == 0:
        R = np.broadcast_to(R, (lines,))
    if R.shape not in ((lines, n, n), (lines,)):
        raise InputError(f"radii must have shape ({lines}, {n}, {n}) (per element) or ({lines},) (one lumped "
                         f"sigma_max bound per line), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise InputError("radii must be finite (NaN or inf found)")
    if np.any(R < 0):
        raise InputError("radii must be >= 0 (additive uncertainty radii)")
    return np.array(R), R.ndim == 1


def _inverse(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P^-1, ok)``: the inverse on the lines where ``cond(P) <= 1e12`` (zeros elsewhere)."""
    cond = np.linalg.cond(P)
    ok = np.isfinite(cond) & (cond <= _COND_MAX)
    inv = np.zeros_like(P)
    if np.any(ok):
        inv[ok] = np.linalg.inv(P[ok])
    return inv, ok


# ----------------------------------------------------------------------------------------------- LFT
@dataclass
class LoopshapingLFT:
    """The LFT ``M = N11 + N12 T (I - N22 T)^-1 N21`` of one loop transfer matrix, per line.

    Attributes
    ----------
    which : str
        ``"S"`` or ``"H"``.
    on : str
        ``"data"`` (``T`` of ``P~``) or ``"model"`` (``T`` of ``P^``, with the model error).
    N11 : numpy.ndarray
        ``(lines, q, q)`` complex, ``q = K + (n if W_u) + n`` (``K`` uncertainty scalars, or ``n`` lumped).
    N12 : numpy.ndarray
        ``(lines, q, n)``.
    N21 : numpy.ndarray
        ``(lines, n, q)``.
    N22 : numpy.ndarray
        ``(lines, n, n)``.
    blocks : numpy.ndarray of int
        The ``Delta`` structure of ``N11`` (``mussv`` rows): ``[1, 1]`` per uncertain element (or one
        ``[n, n]`` lumped), ``[n, n]`` for ``W_u`` when given, ``[n, n]`` for ``W_p``.
    defined : numpy.ndarray of bool
        ``(lines,)``: the inverse the LFT needs exists (``cond <= 1e12``); ``N`` is zero where it does not.
    elements : list of tuple of int
        The ``(i, j)`` of every uncertainty scalar, in ``Delta``'s order (column-major).
    """

    which: str
    on: str
    N11: np.ndarray
    N12: np.ndarray
    N21: np.ndarray
    N22: np.ndarray
    blocks: np.ndarray
    defined: np.ndarray
    elements: list[tuple[int, int]] = field(default_factory=list)

    @property
    def extended_blocks(self) -> np.ndarray:
        """The structure ``diag(Delta, T)`` of ``[N11 N12; N21 N22]``."""
        n = self.N22.shape[-1]
        return np.vstack([self.blocks, [[n, n]]])

    def stacked(self, c: np.ndarray | float = 1.0) -> np.ndarray:
        """``[N11 N12; c N21 c N22]`` per line, ``(lines, q + n, q + n)``; ``c`` scalar or ``(lines,)``."""
        cc = np.broadcast_to(np.asarray(c, dtype=float), (self.N11.shape[0],))[:, None, None]
        top = np.concatenate([self.N11, self.N12], axis=2)
        bot = cc * np.concatenate([self.N21, self.N22], axis=2)
        return np.concatenate([top, bot], axis=1)

    def close(self, T: np.ndarray) -> np.ndarray:
        """``M = N11 + N12 T (I - N22 T)^-1 N21`` for ``T`` ``(lines, n, n)`` (see :func:`lft_close`)."""
        return lft_close(self.N11, self.N12, self.N21, self.N22, T)


def lft_close(N11: np.ndarray, N12: np.ndarray, N21: np.ndarray, N22: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``N11 + N12 T (I - N22 T)^-1 N21`` per line (all arguments ``(lines, ., .)`` complex).

    Raises
    ------
    InputError
        ``I - N22 T`` singular (condition above 1e12) on some line: the interconnection is not well posed.
    """
    T = np.asarray(T, dtype=complex)
    if T.ndim == 2:
        T = np.broadcast_to(T, (N11.shape[0],) + T.shape)
    if T.shape != N22.shape:
        raise InputError(f"T must have shape {N22.shape} (per line, like N22), got {T.shape}")
    A = np.eye(N22.shape[-1])[None] - N22 @ T
    cond = np.linalg.cond(A)
    bad = np.flatnonzero(~np.isfinite(cond) | (cond > _COND_MAX))
    if bad.size:
        raise InputError(f"T: I - N22 T is singular on the lines {[int(i) for i in bad[:8]]}; the LFT is not "
                         "well posed there")
    return N11 + N12 @ T @ np.linalg.solve(A, N21)


def loopshaping_lft(response: Any, radii: Any, W_p: Any, *, which: str = "S", W_u: Any = None,
                    model: Any = None) -> LoopshapingLFT:
    """The LFT matrices of robust loopshaping on the measured response or on a fitted model.

    Parameters
    ----------
    response : FrequencyResponse or array_like, shape (lines, n, n)
        The measured response ``P~`` (the centre of the uncertainty set), complex, every element defined.
    radii : array_like, shape (lines, n, n) or (lines,)
        Additive uncertainty radii per element ``|p_ij - p~_ij| <= l_ij`` (one complex scalar block each;
        elements whose radius is zero on every line are left out), or one lumped bound
        ``sigma_max(P - P~) <= l`` per line (one full ``n x n`` block).
    W_p : complex, array_like (lines,) or (lines, n, n)
        Sensitivity performance weight on the lines (e.g. (4.116) evaluated at ``j w``).
    which : {"S", "H"}
        The loop transfer matrix ``T``.
    W_u : complex, array_like (lines,) or (lines, n, n), optional
        Input weight on ``C S``; absent (the thesis' case study) drops its block.
    model : FrequencyResponse or array_like (lines, n, n), optional
        A fitted model's response ``P^`` on the same lines: then ``T`` is ``S^`` or ``H^`` and the model error
        enters through ``N22`` ((4.101)-(4.112)).

    Returns
    -------
    LoopshapingLFT
        Lines where the needed inverse does not exist are marked in ``defined`` (not raised).
    """
    if which not in ("S", "H"):
        raise InputError(f"which must be 'S' or 'H', got {which!r}")
    P = _complex_lines("response", response)
    lines, n = P.shape[0], P.shape[1]
    Ph = None if model is None else _complex_lines("model", model, lines, n)
    R, lumped = _radii(radii, lines, n)
    Wp = _weight("W_p", W_p, lines, n)
    Wu = None if W_u is None else _weight("W_u", W_u, lines, n)
    eye = np.broadcast_to(np.eye(n, dtype=complex), (lines, n, n))
    if lumped:
        elements: list[tuple[int, int]] = []
        Lm = R[:, None, None] * eye  # (lines, n, n): z = l u
        E = np.array(eye)
        blocks = [[n, n]]
    else:
        elements = [(i, j) for j in range(n) for i in range(n) if np.any(R[:, i, j] > 0)]
        if not elements:
            raise InputError("radii must not all be zero (no uncertainty: nothing to bound)")
        K = len(elements)
        Lm = np.zeros((lines, K, n), complex)
        E = np.zeros((lines, n, K), complex)
        for k, (i, j) in enumerate(elements):
            Lm[:, k, j] = R[:, i, j]
            E[:, i, k] = 1.0
        blocks = [[1, 1]] * K
    if Wu is not None:
        blocks.append([n, n])
    blocks.append([n, n])
    K = Lm.shape[1]
    Pi, ok_t = _inverse(P)
    if Ph is not None:
        Phi, ok_h = _inverse(Ph)
    # rows: z (K), W_u channel (n, optional), W_p channel (n); columns: w (K), then the disturbance d once per
    # performance block (W_u's, W_p's), so that mu bounds the sum of the weighted terms
    N21 = np.concatenate([E, eye] + ([eye] if Wu is not None else []), axis=2)
    q = N21.shape[2]
    zeros_row = np.zeros((lines, K + (n if Wu is not None else 0), q), complex)
    N11H = np.concatenate([zeros_row, Wp @ N21], axis=1)

    def n12h(inv: np.ndarray, last: np.ndarray) -> np.ndarray:
        parts = [-Lm @ inv] + ([-Wu @ inv] if Wu is not None else []) + [-last]
        return np.concatenate(parts, axis=1)

    on = "data" if Ph is None else "model"
    if which == "H" and Ph is None:
        defined = ok_t
        N12 = n12h(Pi, Wp)
        N11, N22 = N11H, np.zeros((lines, n, n), complex)
    elif which == "S" and Ph is None:
        defined = ok_t
        N12H = n12h(Pi, Wp)
        N11, N12, N22 = N11H + N12H @ N21, -N12H, np.zeros((lines, n, n), complex)
    elif which == "H":
        defined = ok_h
        N12 = n12h(Phi, Wp @ P @ Phi)  # N12^H~ P~ P^^-1, (4.104) with N12
        N11 = N11H
        N22 = -(P - Ph) @ Phi  # -E_m
    else:
        defined = ok_t
        N12H = n12h(Pi, Wp)
        N11, N12 = N11H + N12H @ N21, -N12H
        N21 = Ph @ Pi @ N21  # P^ P~^-1 N21, (4.111) read as in (4.107)
        N22 = (P - Ph) @ Pi  # E_s
    zero = ~defined
    for A in (N11, N12, N21, N22):
        A[zero] = 0.0
    return LoopshapingLFT(which=which, on=on, N11=N11, N12=N12, N21=np.array(N21), N22=N22,
                          blocks=np.array(blocks, dtype=int), defined=defined, elements=elements)


def _reduce(M: np.ndarray, blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop the blocks whose rows or columns of ``M`` are zero on every line (``mu`` is unchanged: such a block
    makes ``M`` block triangular), so the upper bound need not chase a scaling that tends to 0 or infinity.
    Keeps at least one block."""
    S = BlockStructure(blocks)
    keep = []
    for i in range(len(S)):
        zero_rows = not np.any(M[:, S.rows[i], :])
        zero_cols = not np.any(M[:, :, S.cols[i]])
        keep.append(not (zero_rows or zero_cols))
    if not any(keep):
        keep[-1] = True
    if all(keep):
        return M, blocks
    rows = np.concatenate([np.arange(M.shape[1])[S.rows[i]] for i in range(len(S)) if keep[i]])
    cols = np.concatenate([np.arange(M.shape[2])[S.cols[i]] for i in range(len(S)) if keep[i]])
    return M[:, rows][:, :, cols], np.asarray(blocks)[np.array(keep)]


# ----------------------------------------------------------------------------------------------- SISO
def siso_bounds(w_p: Any, l_m: Any) -> tuple[np.ndarray, np.ndarray]:
    """The SISO sufficient loopshaping bounds (4.5) (Braatz et al. 1991).

    Parameters
    ----------
    w_p : array_like
        ``|w_P|`` (or complex ``w_P``; its modulus is taken) per line.
    l_m : array_like
        Multiplicative uncertainty radius ``l_m = l_a / |p~|`` per line, ``>= 0``.

    Returns
    -------
    c_H, c_S : numpy.ndarray
        ``(1 - |w_P|) / (|w_P| + l_m)`` and ``(1 - l_m) / (|w_P| + l_m)`` (negative where no bound exists).
    """
    w = np.abs(np.asarray(w_p, dtype=complex))
    lm = np.asarray(l_m, dtype=float)
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(lm))):
        raise InputError("w_p and l_m must be finite")
    if np.any(lm < 0):
        raise InputError("l_m must be >= 0 (a radius)")
    den = w + lm
    if np.any(den <= 0):
        raise InputError("|w_p| + l_m must be > 0 (no weight and no uncertainty bound nothing)")
    return (1.0 - w) / den, (1.0 - lm) / den


# ----------------------------------------------------------------------------------------------- result
def _jsonable(a: np.ndarray) -> list[Any]:
    out: list[Any] = []
    for v in np.asarray(a).tolist():
        if isinstance(v, float) and v != v:
            out.append(None)
        elif isinstance(v, float) and v in (float("inf"), float("-inf")):
            out.append("inf" if v > 0 else "-inf")
        else:
            out.append(v)
    return out


@dataclass
class LoopshapingBounds:
    """Robust loopshaping bounds per line for each requested ``T`` (keys ``"S"``, ``"H"``).

    Attributes
    ----------
    which : tuple of str
        The loop transfer matrices bounded.
    on : str
        ``"data"`` (bounds on ``sigma_max(S~)``, ``sigma_max(H~)``) or ``"model"`` (on ``S^``, ``H^``).
    frequencies : numpy.ndarray or None
        Line frequencies, rad/min, ``(lines,)`` (from a ``FrequencyResponse`` or given).
    c : dict of str to numpy.ndarray
        ``c_T`` per line ``(lines,)``: finite where available, ``inf`` where unbounded, ``nan`` otherwise.
    status : dict of str to numpy.ndarray
        One of :data:`STATUSES` per line.
    mu_N11, mu_N11_lower : dict of str to numpy.ndarray
        Upper and lower bounds of ``mu_Delta(N11)`` per line (``nan`` where undefined).
    mu_at_c : dict of str to numpy.ndarray
        The certificate: the upper bound of ``mu_{diag(Delta,T)}([N11 N12; c N21 c N22])`` at ``c = c_T``
        (at most 1; ``nan`` where no finite bound).
    c_fail : dict of str to numpy.ndarray
        The smallest ``c`` found to fail (the bracket's top): ``c_T <= c_true <= c_fail`` up to the upper
        bound's conservatism; ``inf`` where unbounded.
    t_singular : dict of str to numpy.ndarray
        ``1 / sigma_max(N22)``: the smallest ``sigma_max(T)`` for which ``det(I - N22 T)`` can vanish
        (``inf`` on the data, where ``N22 = 0``).
    det_flag : dict of str to numpy.ndarray of bool
        Lines where ``det(I - N22 T)`` can vanish within the bracket of the bound: ``t_singular <= c_fail``.
        Below ``c_T`` it cannot (the certificate's ``T`` block holds ``c N22``, so ``c_T sigma_max(N22) < 1``);
        for the ``T`` of an actual loop use :meth:`ill_posed`.
    converged : dict of str to numpy.ndarray of bool
        Every upper bound of the line converged (that of ``mu(N11)`` and, on an available line, every one of
        the search) and the bracket closed to ``rtol``; where not, a reported ``c_T`` is still certified
        (unconverged steps count as failures) but may be conservative.
    evaluations : dict of str to int
        Calls of the upper bound (each on all active lines).
    N22 : dict of str to numpy.ndarray
        ``N22`` per line ``(lines, n, n)`` (zero on the data), for :meth:`ill_posed`.
    rtol : float
    c_max : float
    """

    which: tuple[str, ...]
    on: str
    frequencies: np.ndarray | None
    c: dict[str, np.ndarray]
    status: dict[str, np.ndarray]
    mu_N11: dict[str, np.ndarray]
    mu_N11_lower: dict[str, np.ndarray]
    mu_at_c: dict[str, np.ndarray]
    c_fail: dict[str, np.ndarray]
    t_singular: dict[str, np.ndarray]
    det_flag: dict[str, np.ndarray]
    converged: dict[str, np.ndarray]
    evaluations: dict[str, int]
    rtol: float
    c_max: float
    N22: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def c_S(self) -> np.ndarray:
        """``c_S`` per line (see ``c``)."""
        return self._get(self.c, "S")

    @property
    def c_H(self) -> np.ndarray:
        """``c_H`` per line (see ``c``)."""
        return self._get(self.c, "H")

    def _get(self, d: dict[str, np.ndarray], key: str) -> np.ndarray:
        if key not in d:
            raise InputError(f"the bound on {key} was not computed (which={self.which})")
        return d[key]

    def mask(self, which: str, status: str = "available") -> np.ndarray:
        """``(lines,)`` bool: the lines of ``which`` with the given status."""
        if status not in STATUSES:
            raise InputError(f"status must be one of {STATUSES}, got {status!r}")
        return self._get(self.status, which) == status

    def satisfied(self, which: str, T: Any) -> np.ndarray:
        """Lines where a nominal ``T`` (``(lines, n, n)``) meets its bound: ``sigma_max(T) <= c_T`` on an
        available or unbounded line (``False`` elsewhere)."""
        c = self._get(self.c, which)
        Tv = np.asarray(T, dtype=complex)
        if Tv.ndim != 3 or Tv.shape[0] != c.shape[0]:
            raise InputError(f"T must have shape ({c.shape[0]}, n, n), got {Tv.shape}")
        s = np.linalg.norm(Tv, 2, axis=(1, 2))
        ok = np.isin(self.status[which], ("available", "unbounded"))
        with np.errstate(invalid="ignore"):
            return ok & (s <= np.where(np.isnan(c), -1.0, c))

    def ill_posed(self, which: str, T: Any) -> np.ndarray:
        """Lines where ``det(I - N22 T)`` vanishes (condition above 1e12) for the given ``T`` ``(lines, n, n)``:
        there the LFT of ``M`` in ``T`` does not exist (never on the data, where ``N22 = 0``)."""
        N22 = self._get(self.N22, which)
        Tv = np.asarray(T, dtype=complex)
        if Tv.shape != N22.shape:
            raise InputError(f"T must have shape {N22.shape}, got {Tv.shape}")
        if not np.all(np.isfinite(Tv)):
            raise InputError("T must be finite")
        cond = np.linalg.cond(np.eye(N22.shape[-1])[None] - N22 @ Tv)
        return ~np.isfinite(cond) | (cond > _COND_MAX)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``nan`` as ``null``, infinities as ``"inf"``)."""
        out: dict[str, Any] = {"on": self.on, "which": list(self.which), "rtol": self.rtol, "c_max": self.c_max,
                               "frequencies": None if self.frequencies is None else _jsonable(self.frequencies)}
        for k in self.which:
            out[k] = {"c": _jsonable(self.c[k]), "status": self.status[k].tolist(),
                      "mu_N11_upper": _jsonable(self.mu_N11[k]), "mu_N11_lower": _jsonable(self.mu_N11_lower[k]),
                      "mu_at_c": _jsonable(self.mu_at_c[k]), "c_fail": _jsonable(self.c_fail[k]),
                      "t_singular": _jsonable(self.t_singular[k]), "det_flag": self.det_flag[k].tolist(),
                      "converged": self.converged[k].tolist(), "evaluations": int(self.evaluations[k])}
        return out

    def to_json(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` to ``path``; returns the path."""
        p = Path(path)
        p.write_text(json.dumps(self.to_dict(), indent=1))
        return p

    # ------------------------------------------------------------------ display
    def __repr__(self) -> str:
        lines = next(iter(self.c.values())).shape[0] if self.c else 0
        avail = ", ".join(f"{k}: {int(self.mask(k).sum())}/{lines} available" for k in self.which)
        return f"LoopshapingBounds(on={self.on!r}, which={self.which}, lines={lines}, {avail}, rtol={self.rtol:g})"

    def _repr_html_(self) -> str:
        """The notebook view: per bounded ``T`` the lines of each status, the smallest available ``c_T`` and
        where it lies, the converged lines and the ``det`` flags; then ``c_T`` and the status on up to ten lines
        (the first and last five)."""
        from crident import _html as h

        lines = next(iter(self.c.values())).shape[0] if self.c else 0
        w = self.frequencies
        info = [("bounds on", self.on), ("T bounded", ", ".join(self.which)), ("lines", lines),
                ("rtol", self.rtol), ("c_max", self.c_max)]
        summary = []
        for k in self.which:
            c, st = self.c[k], self.status[k]
            av = st == "available"
            at = int(np.argmin(np.where(av, c, np.inf))) if av.any() else None
            where = "-" if at is None else (f"line {at}" + ("" if w is None else f" (w = {h.fmt(float(w[at]), 4)})"))
            summary.append([k, *(int((st == s).sum()) for s in STATUSES),
                            None if at is None else float(c[at]), where,
                            h.flag(bool(self.converged[k].all()), f"{int(self.converged[k].sum())} of {lines}"),
                            int(self.det_flag[k].sum()), int(self.evaluations[k])])
        head = ["T", *STATUSES, "smallest c_T", "at", "converged", "det flags", "mu evaluations"]
        rows = []
        for i in h.head_tail(lines):
            if i is None:
                rows.append(["...", "", *([""] * (2 * len(self.which)))])
                continue
            rows.append([i, None if w is None else float(w[i]),
                         *(v for k in self.which for v in (float(self.c[k][i]), str(self.status[k][i])))])
        per_line = h.table(["line", "w (rad/min)", *(f"{x}_{k}" for k in self.which for x in ("c", "status"))], rows)
        return h.fragment(f"crident LoopshapingBounds (on the {self.on})", h.fields(info),
                          h.section("Per T", h.table(head, summary)), h.section("Lines", per_line))

    def plot(self, path: str | Path | None = None, sigma: dict[str, Any] | None = None, title: str = "", *,
             axes: Any = None) -> Any:
        """Plot the bounds: per ``T``, ``c_T`` over frequency (unbounded lines on the top edge, unavailable
        and undefined lines shaded) with ``sigma_max(T)`` when given, and the bounds of ``mu(N11)``
        (:func:`crident.robust.plots.plot_loopshaping`).

        Parameters
        ----------
        path : str or Path, optional
            Image file (any format matplotlib writes); not with ``axes``.
        sigma : dict of str to array_like, optional
            ``sigma_max`` of the nominal ``S`` / ``H`` per line, ``(lines,)``, or the matrices ``(lines, n, n)``.
        title : str
        axes : sequence of matplotlib Axes, length ``len(which) + 1``, optional
            Draw into these; default a new figure.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from crident.robust.plots import plot_loopshaping

        return plot_loopshaping(self, path, sigma=sigma, title=title, axes=axes)


# ----------------------------------------------------------------------------------------------- bounds
def _bound_search(lft: LoopshapingLFT, active: np.ndarray, mu11: np.ndarray, rtol: float, c_max: float,
                  mu_tol: float, max_steps: int, max_outer: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Per line of ``active``: ``(c_T, c_fail, mu_at_c, converged, evaluations)``."""
    L = active.size
    lo = np.zeros(L)
    hi = np.full(L, np.inf)
    f_lo = np.full(L, np.log(np.maximum(mu11, 1e-300)))
    f_hi = np.full(L, np.nan)
    mu_lo = mu11.copy()
    conv = np.ones(L, bool)
    N11, N12, N21, N22 = (A[active] for A in (lft.N11, lft.N12, lft.N21, lft.N22))
    full = np.concatenate([np.concatenate([N11, N12], 2), np.concatenate([N21, N22], 2)], 1)
    n = N22.shape[1]
    # start: a small-gain estimate, mu11 + a c / (1 - b c) = 1 (unscaled, so only a guess)
    a = np.linalg.norm(N12, 2, axis=(1, 2)) * np.linalg.norm(N21, 2, axis=(1, 2))
    b = np.linalg.norm(N22, 2, axis=(1, 2))
    gap = 1.0 - mu11
    with np.errstate(divide="ignore", invalid="ignore"):
        c = gap / (a + gap * b)
    c = np.where(np.isfinite(c) & (c > 0), c, c_max)
    c = np.minimum(c, c_max)
    y = None
    side = np.zeros(L, int)  # Illinois: which end moved last (-1 lo, +1 hi)
    todo = np.ones(L, bool)
    evals = 0
    # T does not enter M where N12 = 0 or [N21 N22] = 0: M = N11 for every T
    unbounded = ~np.any(N12, axis=(1, 2)) | ~np.any(np.concatenate([N21, N22], 2), axis=(1, 2))
    todo &= ~unbounded
    blocks = lft.extended_blocks
    if np.any(todo):  # blocks with zero rows or columns on every searched line leave mu unchanged
        full_t, blocks = _reduce(full[todo], blocks)
        full = np.zeros((L,) + full_t.shape[1:], complex)
        full[todo] = full_t
    c_floor = 1e-12 * c  # no certified pass this far below the start: give up on the line
    for _ in range(max_steps):
        idx = np.flatnonzero(todo)
        if idx.size == 0:
            break
        Mc = full[idx].copy()
        Mc[:, -n:, :] *= c[idx][:, None, None]  # the T block (last, never dropped) takes the last n rows
        up, _DL, _DR, yy, ok, _st = mu_upper(Mc, blocks, tol=mu_tol, y0=None if y is None else y[idx],
                                             max_outer=max_outer)
        evals += 1
        if y is None:
            y = np.zeros((L, yy.shape[1]))
        y[idx] = yy
        conv[idx] &= ok
        passed = ok & (up <= 1.0)
        f = np.log(np.maximum(up, 1e-300))
        pi, fi = idx[passed], idx[~passed]
        lo[pi], f_lo[pi], mu_lo[pi] = c[pi], f[passed], up[passed]
        hi[fi], f_hi[fi] = c[fi], f[~passed]
        # Illinois: an end kept twice in a row has its value halved
        stay_hi = pi[side[pi] == -1]
        f_hi[stay_hi] *= 0.5
        stay_lo = fi[side[fi] == 1]
        f_lo[stay_lo] *= 0.5
        side[pi], side[fi] = -1, 1
        unb = idx[passed & (c[idx] >= c_max)]
        unbounded[unb] = True
        todo[unb] = False
        closed = np.isfinite(hi) & (hi <= lo * (1 + rtol))
        todo &= ~closed & ~((lo == 0) & (hi <= c_floor))
        open_top = todo & ~np.isfinite(hi)
        c[open_top] = np.minimum(np.where(lo[open_top] > 0, lo[open_top], c[open_top]) * 8.0, c_max)
        br = todo & np.isfinite(hi)
        if np.any(br):
            lo_b = np.where(lo[br] > 0, lo[br], hi[br] * 1e-6)
            x0, x1 = np.log(lo_b), np.log(hi[br])
            f0, f1 = f_lo[br], f_hi[br]
            with np.errstate(divide="ignore", invalid="ignore"):
                x = x1 - f1 * (x1 - x0) / (f1 - f0)
            mid = 0.5 * (x0 + x1)
            x = np.where(np.isfinite(x), x, mid)
            span = x1 - x0
            x = np.clip(x, x0 + 0.01 * span, x1 - 0.01 * span)
            # never step less than rtol/4 inside an end, so the bracket closes
            eps = np.log1p(rtol / 4)
            x = np.where(span > 2.5 * eps, np.clip(x, x0 + eps, x1 - eps), mid)
            c[br] = np.exp(x)
    conv &= ~todo & ((lo > 0) | unbounded)
    c_out = np.where(unbounded, np.inf, np.where(lo > 0, lo, np.nan))
    hi_out = np.where(unbounded, np.inf, hi)
    mu_c = np.where(unbounded | (lo > 0), mu_lo, np.nan)
    return c_out, hi_out, mu_c, conv, evals


def loopshaping_bounds(response: Any, radii: Any, W_p: Any, *, which: Sequence[str] = ("S", "H"), W_u: Any = None,
                       model: Any = None, frequencies: Any = None, rtol: float = 1e-3, mu_tol: float = 1e-6,
                       c_max: float = 1e6, max_steps: int = 80, mu_max_outer: int = 200,
                       lower: bool = True) -> LoopshapingBounds:
    """Robust loopshaping bounds ``c_S``, ``c_H`` per frequency line (thesis (4.81)-(4.115)).

    Parameters
    ----------
    response : FrequencyResponse or array_like, shape (lines, n, n)
        Measured response ``P~`` (every element defined; NaN is refused).
    radii : array_like, shape (lines, n, n) or (lines,)
        Additive uncertainty radii per element, or a lumped ``sigma_max`` bound per line
        (see :func:`loopshaping_lft`).
    W_p : complex, array_like (lines,) or (lines, n, n)
        Sensitivity weight on the lines.
    which : sequence of {"S", "H"}
        The loop transfer matrices to bound.
    W_u : optional
        Input weight (see :func:`loopshaping_lft`).
    model : FrequencyResponse or array_like (lines, n, n), optional
        Fitted model ``P^``: bound ``S^``, ``H^`` with the model error.
    frequencies : array_like (lines,), optional
        Line frequencies, rad/min, for plots and exports (taken from a ``FrequencyResponse`` by default).
    rtol : float
        Relative width of the final bracket ``c_fail <= c_T (1 + rtol)``, ``> 0``.
    mu_tol : float
        Relative tolerance of each upper bound of ``mu`` (:func:`crident.robust.ssv.mu_upper`), ``> 0``.
    c_max : float
        A bound still passing at ``c_max`` is reported ``"unbounded"``, ``> 0``.
    max_steps : int
        Upper-bound evaluations per ``T`` at most; a bracket not closed by then is reported unconverged.
    mu_max_outer : int
        Level updates of each upper bound at most (:func:`crident.robust.ssv.mu_upper`'s ``max_outer``).
    lower : bool
        Also compute the lower bound of ``mu(N11)`` (for the report; the status uses the upper bound).

    Returns
    -------
    LoopshapingBounds
    """
    rtol = require_finite("rtol", rtol, positive=True)
    mu_tol = require_finite("mu_tol", mu_tol, positive=True)
    c_max = require_finite("c_max", c_max, positive=True)
    for name, v in (("max_steps", max_steps), ("mu_max_outer", mu_max_outer)):
        if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 1:
            raise InputError(f"{name} must be an integer >= 1, got {v!r}")
    if isinstance(which, str):
        which = (which,)
    which = tuple(which)
    if not which or any(w not in ("S", "H") for w in which) or len(set(which)) != len(which):
        raise InputError(f"which must be a non-empty selection of 'S' and 'H' without repeats, got {which!r}")
    freq = frequencies
    if freq is None and hasattr(response, "frequencies"):
        freq = response.frequencies
    out: dict[str, dict[str, Any]] = {k: {} for k in ("c", "status", "mu", "mul", "muc", "cf", "ts", "det", "conv",
                                                       "ev", "N22")}
    lines = None
    for T in which:
        lft = loopshaping_lft(response, radii, W_p, which=T, W_u=W_u, model=model)
        lines = lft.N11.shape[0]
        status = np.full(lines, "undefined", dtype=object)
        c = np.full(lines, np.nan)
        mu_up, mu_lo = np.full(lines, np.nan), np.full(lines, np.nan)
        muc, cf = np.full(lines, np.nan), np.full(lines, np.nan)
        conv = np.zeros(lines, bool)
        evals = 0
        d = np.flatnonzero(lft.defined)
        if d.size:
            N11r, blocks_r = _reduce(lft.N11[d], lft.blocks)
            if lower:
                r = mu(N11r, blocks_r, tol=mu_tol, max_outer=int(mu_max_outer))
                up, lw, ok = r.upper, r.lower, r.upper_converged
            else:
                up, _DL, _DR, _y, ok, _s = mu_upper(N11r, blocks_r, tol=mu_tol, max_outer=int(mu_max_outer))
                lw = np.full(d.size, np.nan)
            mu_up[d], mu_lo[d] = up, lw
            conv[d] = ok
            status[d[~ok]] = "not_converged"
            status[d[ok & (up >= 1.0)]] = "unavailable"
            sel = ok & (up < 1.0)
            act = d[sel]
            if act.size:
                ct, chi, mc, cv, evals = _bound_search(lft, act, up[sel], rtol, c_max, mu_tol, int(max_steps),
                                                       int(mu_max_outer))
                c[act], cf[act], muc[act], conv[act] = ct, chi, mc, cv
                status[act] = np.where(np.isinf(ct), "unbounded", np.where(np.isnan(ct), "not_converged",
                                                                            "available"))
        s22 = np.linalg.norm(lft.N22, 2, axis=(1, 2))
        with np.errstate(divide="ignore"):
            ts = np.where(s22 > 0, 1.0 / np.where(s22 > 0, s22, 1.0), np.inf)
        ts[~lft.defined] = np.nan
        avail = np.isin(status, ("available", "unbounded"))
        det = avail & np.isfinite(ts) & (ts <= np.where(np.isnan(cf), np.inf, cf))
        for key, val in (("c", c), ("status", status.astype(str)), ("mu", mu_up), ("mul", mu_lo), ("muc", muc),
                         ("cf", cf), ("ts", ts), ("det", det), ("conv", conv), ("ev", evals), ("N22", lft.N22)):
            out[key][T] = val
    fr = None
    if freq is not None:
        fr = np.asarray(freq, dtype=float).reshape(-1)
        if fr.shape != (lines,) or not np.all(np.isfinite(fr)):
            raise InputError(f"frequencies must be {lines} finite values, one per line, got shape {fr.shape}")
    return LoopshapingBounds(which=which, on="data" if model is None else "model", frequencies=fr, c=out["c"],
                             status=out["status"], mu_N11=out["mu"], mu_N11_lower=out["mul"], mu_at_c=out["muc"],
                             c_fail=out["cf"], t_singular=out["ts"], det_flag=out["det"], converged=out["conv"],
                             evaluations=out["ev"], rtol=rtol, c_max=c_max, N22=out["N22"])
