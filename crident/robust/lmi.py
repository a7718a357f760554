"""The LMI form of the upper bound of ``mu``, as a declarative model solved through the registry.

``mu_ub(M)^2 = min { t : M^H X_L M - t X_R <= 0 for some X = D^H D in the structure's commuting set, X > 0 }``
(:mod:`crident.robust.structure`).  ``t`` multiplies ``X``, so this is a generalised eigenvalue problem, not
one semidefinite program.  It is solved by Dinkelbach's iteration for generalised eigenvalues: at a level
``t_k`` the convex model :class:`MuLMI`

``min s  s.t.  s X_k - (M^H X_L(y) M - t_k X_R(y)) >= 0,  X_R(y) >= 0,  tr X_R(y) = n``

(a :class:`~crident.formulations.Formulation` with one block, written against the algebra with
``Context.add_psd``; every Hermitian inequality through its real embedding ``[[Re, -Im], [Im, Re]]``) gives a
scaling ``y_k``; the next level is its exact value ``t_{k+1} = lambda_max(M^H X_L M, X_R)`` at ``y_k``
(numpy), and ``X_{k+1} = X_R(y_k)`` normalises the next model.  The levels decrease to the optimum; the
iteration stops when two levels agree to ``rtol``.  Every returned bound is ``sigma_max(D_L M D_R^-1)`` at a
scaling the solver produced, so it is an upper bound of ``mu`` whatever the solver's accuracy; at
frequencies where the fast bound (:func:`crident.robust.mu`) is known it certifies it independently.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from crident import formulations as F
from crident.errors import InputError, SolveFailed, require_finite, require_int
from crident.formulations import structure as ST
from crident.formulations.algebra import Context
from crident.robust.ssv import _gen_lambda, _sqrtm, as_complex_lines, osborne
from crident.robust.structure import BlockStructure, as_structure

__all__ = ["MuLMI", "LMIResult", "mu_lmi", "real_embedding"]


def real_embedding(A: np.ndarray) -> np.ndarray:
    """``[[Re A, -Im A], [Im A, Re A]]``: a Hermitian ``A`` is positive semidefinite iff this real symmetric
    matrix is (its eigenvalues are ``A``'s, each twice)."""
    A = np.asarray(A, dtype=complex)
    return np.block([[A.real, -A.imag], [A.imag, A.real]])


class MuLMI(F.Block):
    """One level of the LMI upper bound: ``min s`` with ``s X_k - (M^H X_L(y) M - t X_R(y)) >= 0``,
    ``X_R(y) >= 0`` and ``tr X_R(y) = n`` (see the module notes).

    Parameters
    ----------
    M : numpy.ndarray
        Complex ``(n_rows, n_cols)``, one frequency.
    blocks : array_like or BlockStructure
        The structure (``mussv`` convention).
    t : float
        The level (a squared bound, > 0).
    X_norm : numpy.ndarray, optional
        Hermitian positive definite ``(n_cols, n_cols)`` that normalises ``s`` (default the identity).
    name : str
        Block name; the variables are ``<name>.y`` (the scaling parameters) and ``<name>.s``.
    """

    def __init__(self, M: np.ndarray, blocks: object, t: float, X_norm: np.ndarray | None = None,
                 name: str = "mu_lmi") -> None:
        self.S = as_structure(blocks)
        A, single = as_complex_lines("M", M)
        if not single:
            raise InputError(f"MuLMI takes one matrix M (n_rows, n_cols), got shape {A.shape}")
        self.S.check_matrix(A)
        self.M = A[0]
        self.t = require_finite("t", t, positive=True)
        n = self.S.m_cols
        self.X_norm = np.eye(n, dtype=complex) if X_norm is None else np.asarray(X_norm, dtype=complex)
        if self.X_norm.shape != (n, n):
            raise InputError(f"X_norm must have shape ({n}, {n}), got {self.X_norm.shape}")
        self.name = name

    @property
    def structure(self) -> frozenset[str]:
        return frozenset({ST.LINEAR, ST.CONIC_PSD, ST.OBJECTIVE})

    def describe(self) -> dict[str, object]:
        key = hashlib.sha1(np.ascontiguousarray(self.M).tobytes() + np.ascontiguousarray(self.X_norm).tobytes())
        return {"block": "MuLMI", "name": self.name, "blocks": self.S.array.tolist(), "t": self.t,
                "data": key.hexdigest()}

    def build(self, ctx: Context) -> None:
        S = self.S
        EL, ER, _owner = S.parameter_basis()
        m = EL.shape[0]
        a = np.trace(ER, axis1=1, axis2=2).real
        y0 = S.identity_parameters()
        y0 = y0 * (S.m_cols / (y0 @ a))
        y = ctx.variable("y", m, init=y0)
        Mh = np.conj(self.M.T)
        G = [Mh @ EL[k] @ self.M for k in range(m)]
        s0 = float(np.max(np.linalg.eigvalsh(sum(y0[k] * (G[k] - self.t * ER[k]) for k in range(m)))) + 1.0)
        s = ctx.variable("s", 1, init=np.array([s0]))
        lmi = s[0:1, :] * ctx.const(real_embedding(self.X_norm))
        for k in range(m):
            lmi = lmi + y[k : k + 1, :] * ctx.const(real_embedding(self.t * ER[k] - G[k]))
        ctx.add_psd("level", lmi)
        ctx.add_eq("normalisation", ctx.ops.matmul(a.reshape(1, -1), y), float(S.m_cols))
        pos = 0
        for i, b in enumerate(S.blocks):
            if b.kind == "full":
                ctx.add_ge(f"scale{i}", y[pos : pos + 1, :], 0.0)
                pos += 1
                continue
            k = b.rows * b.rows
            cs = S.cols[i]
            X = None
            for j in range(pos, pos + k):
                term = y[j : j + 1, :] * ctx.const(real_embedding(ER[j][cs, cs]))
                X = term if X is None else X + term
            ctx.add_psd(f"scale{i}", X)
            pos += k
        ctx.minimize(s[0, 0])


@dataclass
class LMIResult:
    """The LMI upper bound per line.

    Attributes
    ----------
    upper : numpy.ndarray
        ``sigma_max(D_L M D_R^-1)`` at the last scaling, ``(lines,)`` (a float for a 2-D ``M``).
    D, D_right : numpy.ndarray
        That scaling, ``(lines, n_rows, n_rows)`` and ``(lines, n_cols, n_cols)``.
    levels : list of list of float
        The levels ``sqrt(t_k)`` per line.
    converged : numpy.ndarray of bool
        Two levels agreed to ``rtol``.
    solver : str
    solves : int
        Convex solves in all.
    """

    upper: np.ndarray
    D: np.ndarray
    D_right: np.ndarray
    levels: list[list[float]]
    converged: np.ndarray
    solver: str
    solves: int
    structure: BlockStructure
    statuses: list[str] = field(default_factory=list)


def mu_lmi(M: object, blocks: object, *, solver: str = "clarabel", start: object = None, rtol: float = 1e-8,
           max_levels: int = 30, options: dict | None = None) -> LMIResult:
    """The LMI upper bound of ``mu`` through the solver registry (see the module notes).

    Parameters
    ----------
    M : array_like
        Complex ``(n_rows, n_cols)`` or ``(lines, n_rows, n_cols)``.
    blocks : array_like or BlockStructure
        ``mussv``'s block rows.
    solver : str
        A registered convex backend that takes PSD cones (``"clarabel"``, ``"cvxpy"``).
    start : float or array_like, optional
        A known upper bound per line (e.g. ``mu(M, blocks).upper``); the first level is its square.
        Default: ``sigma_max(M)`` (``D = I``).
    rtol : float
        Relative agreement of two successive levels (of ``t = bound^2``) that stops a line.
    max_levels : int
        Convex solves per line at most.
    options : dict, optional
        Backend options, passed to :func:`crident.solvers.solve`.

    Returns
    -------
    LMIResult

    Raises
    ------
    SolveFailed
        When a convex solve does not end ``ok`` (converged and verified).
    """
    from crident.solvers import solve  # above formulations; imported when called

    S = as_structure(blocks)
    A, single = as_complex_lines("M", M)
    S.check_matrix(A)
    require_finite("rtol", rtol, positive=True)
    require_int("max_levels", max_levels, 1)
    L = A.shape[0]
    smax = np.linalg.norm(A, 2, axis=(1, 2))
    if start is None:
        t0 = smax**2
    else:
        st = np.broadcast_to(np.asarray(start, dtype=float), (L,))
        if not np.all(np.isfinite(st)) or np.any(st < 0):
            raise InputError("start must hold finite nonnegative bounds, one per line")
        t0 = np.minimum(st, smax) ** 2
    EL, ER, _ = S.parameter_basis()
    ups, DLs, DRs, levels, conv, statuses = [], [], [], [], [], []
    solves = 0
    for line in range(L):
        # precondition: Osborne's balancing and unit norm (mu is invariant; the scaling is mapped back)
        d = osborne(A[line : line + 1], S)[0]
        dL = np.concatenate([np.full(b.cols, d[i]) for i, b in enumerate(S.blocks)])
        dR = np.concatenate([np.full(b.rows, d[i]) for i, b in enumerate(S.blocks)])
        Ml = dL[:, None] * A[line] / dR[None, :]
        c = float(np.linalg.norm(Ml, 2))
        Ml = Ml / c if c > 0 else Ml
        t = min(float(t0[line]) / c**2, 1.0) if c > 0 else 0.0
        Xn = np.eye(S.m_cols, dtype=complex)
        hist = [float(np.sqrt(t) * c)]
        best_y, best_t, ok = S.identity_parameters(), 1.0, smax[line] == 0
        while not ok and len(hist) <= max_levels:
            blk = MuLMI(Ml, S, t, Xn)
            res = solve(F.Formulation(objective=blk, name="mu_lmi"), solver=solver, options=options)
            solves += 1
            statuses.append(res.status)
            if not res.ok:
                raise SolveFailed(f"mu_lmi: the {solver} solve at line {line}, level {np.sqrt(t) * c:.6g} ended "
                                  f"{res.status!r} (not converged and verified): {res.message}")
            y = np.asarray(res.values["mu_lmi.y"], dtype=float)
            XR = np.einsum("k,kij->ij", y, ER)
            t_new = float(_gen_lambda((np.conj(Ml.T) @ np.einsum("k,kij->ij", y, EL) @ Ml)[None], XR[None])[0])
            if t_new < best_t:
                best_y, best_t = y, t_new
            hist.append(float(np.sqrt(max(t_new, 0.0)) * c))
            ok = t - t_new <= rtol * t  # the level no longer decreases
            t = min(t, t_new)
            Xn = XR * (S.m_cols / np.trace(XR).real)
        XL = np.einsum("k,kij->ij", best_y, EL)
        XR = np.einsum("k,kij->ij", best_y, ER)
        DL, DR = np.zeros_like(XL), np.zeros_like(XR)
        for i in range(len(S)):
            rs, cs = S.rows[i], S.cols[i]
            DL[rs, rs] = _sqrtm(XL[None, rs, rs])[0][0]
            DR[cs, cs] = _sqrtm(XR[None, cs, cs])[0][0]
        DL, DR = DL * dL[None, :], DR * dR[None, :]
        ups.append(float(np.linalg.norm(DL @ A[line] @ np.linalg.inv(DR), 2)))
        DLs.append(DL)
        DRs.append(DR)
        levels.append(hist)
        conv.append(ok)
    out = LMIResult(upper=np.array(ups), D=np.array(DLs), D_right=np.array(DRs), levels=levels,
                    converged=np.array(conv), solver=solver, solves=solves, structure=S, statuses=statuses)
    if single:
        out.upper, out.D, out.D_right, out.converged = float(ups[0]), DLs[0], DRs[0], bool(conv[0])
    return out
