"""The complex structured singular value: both bounds with their certificates.

``mu(M, blocks)`` computes, per frequency line,

the upper bound
    ``min sigma_max(D_L M D_R^-1)`` over the structure's scalings (:mod:`crident.robust.structure`).  With
    ``X = D^H D`` this is ``sqrt(lambda*)``, ``lambda* = min_y lambda_max(G(y), H(y))``, the largest
    generalised eigenvalue of ``G(y) = M^H X_L(y) M`` against ``H(y) = X_R(y)``: quasiconvex in the linear
    parameters ``y`` of the scalings (the LMI ``M^H X_L M - beta^2 X_R <= 0``).  The start is Osborne's
    balancing of the matrix of block norms.  Then the method of centres for generalised eigenvalues (Boyd &
    El Ghaoui 1993) is run on all lines at once: for a level ``t`` above the current value, Newton's method
    finds the analytic centre ``y_c`` of ``{y : t H(y) - G(y) > 0, H(y) > 0, tr H(y) = n}`` (damped steps of
    the self-concordant barrier ``-log det(t H - G) - log det H`` on that slice), and the level moves to
    ``lambda(y_c) + theta (t - lambda(y_c))``.  The method needs no gradient of a largest singular value, so a
    multiple one at the optimum (the usual case with a gap between the bounds) costs nothing extra.  It
    stops when ``t - lambda(y_c) <= tol lambda(y_c)``; the returned bound is always
    ``sigma_max(D_L M D_R^-1)`` at the returned scaling, whether converged or not.
the lower bound
    the power iteration of Packard, Fan & Doyle (1988) / Young & Doyle for complex full and repeated scalar
    blocks, from several seeded random starts (drawn in the upper bound's scaled coordinates, so that
    ``D M D^-1`` gets the same starts) and one start from the upper bound's singular vectors; lines where the
    bounds still differ are searched again from more starts.  For a square structure ``Q = I`` is a candidate
    too, so the bound is never below ``rho(M)``.  Its
    vectors ``(a, w)`` define a structured ``Q`` with every block of norm 1 (``Q_i = w_i a_i^H / (|w_i| |a_i|)``
    for a full block, ``u_i I`` with ``u_i = a_i^H w_i / |a_i^H w_i|`` for a repeated scalar); the bound is
    ``rho(M Q)`` of the best start, and ``Delta = Q / lambda`` (``lambda`` the eigenvalue of ``M Q`` of largest
    modulus) is in the structure with ``||Delta|| = 1 / lower`` and ``det(I - M Delta) = 0``.

Both bounds are exact for one block: ``sigma_max(M)`` for a full block, ``rho(M)`` for a repeated scalar
(where the infimum over ``D`` is attained, i.e. ``M`` is not defective on its largest eigenvalues).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crident.errors import InputError, as_float_array, require_finite, require_int
from crident.robust.structure import BlockStructure, as_structure

__all__ = ["MuResult", "mu", "mu_upper", "mu_lower", "as_complex_lines"]


@dataclass
class MuResult:
    """Both bounds of ``mu`` per frequency line, with their certificates.

    Shapes are per line ``(lines, ...)``; for a 2-D ``M`` the leading axis is dropped (``upper`` is a float).

    Attributes
    ----------
    upper : numpy.ndarray
        Upper bound ``sigma_max(D M D_right^-1)``, ``(lines,)``.
    lower : numpy.ndarray
        Lower bound ``rho(M Q)``, ``(lines,)``; ``1 / ||Delta||``.
    D : numpy.ndarray
        Left scaling ``D_L`` (Hermitian positive definite, commutes with the structure), ``(lines, n_rows,
        n_rows)`` (``n_rows`` = rows of ``M``).
    D_right : numpy.ndarray
        Right scaling ``D_R``, ``(lines, n_cols, n_cols)``; equal to ``D`` for square blocks.
    Delta : numpy.ndarray
        Destabilising perturbation in the structure, ``(lines, n_cols, n_rows)``: ``det(I - M Delta) = 0``
        and ``||Delta|| = 1 / lower`` (zeros where ``lower`` is 0).
    converged : numpy.ndarray of bool
        Both bounds converged (``upper_converged & lower_converged``).
    upper_converged, lower_converged : numpy.ndarray of bool
        The method of centres met its tolerance; the power iteration reached a fixed point (or the upper
        bound).  A bound that did not converge is still a valid bound, only not the best one.
    iterations : numpy.ndarray of int
        Newton steps of the upper bound per line.
    lower_iterations : numpy.ndarray of int
        Power iterations of the lower bound per line (all its starts run together).
    structure : BlockStructure
    """

    upper: np.ndarray
    lower: np.ndarray
    D: np.ndarray
    D_right: np.ndarray
    Delta: np.ndarray
    converged: np.ndarray
    upper_converged: np.ndarray
    lower_converged: np.ndarray
    iterations: np.ndarray
    lower_iterations: np.ndarray
    structure: BlockStructure

    @property
    def gap(self) -> np.ndarray:
        """``(upper - lower) / upper`` (0 where both are 0)."""
        up = np.asarray(self.upper, dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(up > 0, (up - np.asarray(self.lower)) / np.where(up > 0, up, 1.0), 0.0)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready bounds and flags (the certificates are left out)."""
        return {"blocks": self.structure.array.tolist(), "upper": np.asarray(self.upper).tolist(),
                "lower": np.asarray(self.lower).tolist(), "converged": np.asarray(self.converged).tolist()}


# ----------------------------------------------------------------------------------------------- checks
def as_complex_lines(name: str, M: object) -> tuple[np.ndarray, bool]:
    """``M`` as a complex ``(lines, n, m)`` array and whether it was 2-D; non-numeric, non-finite or
    ill-shaped input is an :class:`~crident.errors.InputError` naming ``name``."""
    try:
        A = np.asarray(M, dtype=complex)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric (complex) array of shape (n, m) or (lines, n, m)") from exc
    if A.ndim not in (2, 3):
        raise InputError(f"{name} must have shape (n, m) or (lines, n, m), got {A.ndim} dimension(s) {A.shape}")
    if A.size == 0:
        raise InputError(f"{name} must not be empty, got shape {A.shape}")
    as_float_array(f"{name} (real part)", A.real)
    as_float_array(f"{name} (imaginary part)", A.imag)
    single = A.ndim == 2
    return (A[None] if single else A), single


# ----------------------------------------------------------------------------------------------- helpers
def _hermitian(y: np.ndarray, E: np.ndarray) -> np.ndarray:
    return (y @ E.reshape(E.shape[0], -1)).reshape(y.shape[0], E.shape[1], E.shape[2])


def _sqrtm(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(X^1/2, X^-1/2)`` of Hermitian positive definite ``X`` (batched)."""
    w, V = np.linalg.eigh(X)
    w = np.maximum(w, np.finfo(float).tiny)
    s = np.sqrt(w)
    Vh = np.conj(np.swapaxes(V, -1, -2))
    return (V * s[..., None, :]) @ Vh, (V / s[..., None, :]) @ Vh


def _gen_lambda(G: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of ``G`` against Hermitian positive definite ``H`` (batched); ``inf`` where ``H`` is
    not numerically positive definite."""
    out = np.full(G.shape[0], np.inf)
    w, V = np.linalg.eigh(H)
    ok = w[:, 0] > 1e-14 * np.abs(w[:, -1])
    if np.any(ok):
        Hm = (V[ok] / np.sqrt(w[ok])[:, None, :])  # H^-1/2 = V diag(w^-1/2) V^H, here V diag(w^-1/2)
        A = np.conj(np.swapaxes(Hm, -1, -2)) @ G[ok] @ Hm
        A = 0.5 * (A + np.conj(np.swapaxes(A, -1, -2)))
        out[ok] = np.linalg.eigvalsh(A)[:, -1]
    return out


def _block_norms(M: np.ndarray, S: BlockStructure) -> np.ndarray:
    K = len(S)
    B = np.zeros((M.shape[0], K, K))
    for i in range(K):
        for j in range(K):
            B[:, i, j] = np.sqrt(np.sum(np.abs(M[:, S.rows[i], S.cols[j]]) ** 2, axis=(1, 2)))
    return B


def osborne(M: np.ndarray, S: BlockStructure, sweeps: int = 12) -> np.ndarray:
    """Osborne's balancing of the matrix of block norms: ``d`` ``(lines, K)`` that (nearly) minimises the
    Frobenius norm of ``diag(d) B diag(d)^-1``, ``B_ij = ||M_ij||_F``.  The start of the upper bound."""
    B = _block_norms(M, S)
    L, K = B.shape[0], B.shape[1]
    d = np.ones((L, K))
    off = ~np.eye(K, dtype=bool)
    for _ in range(sweeps):
        for i in range(K):
            ratio = d[:, i][:, None] / d  # d_i / d_j
            r = np.sqrt(np.sum((B[:, i, :] * ratio) ** 2 * off[i], axis=1))
            c = np.sqrt(np.sum((B[:, :, i] / ratio) ** 2 * off[i], axis=1))
            good = (r > 0) & (c > 0)
            f = np.ones(L)
            f[good] = np.clip(np.sqrt(c[good] / r[good]), 1e-3, 1e3)
            d[:, i] *= f
        d /= np.exp(np.mean(np.log(d), axis=1, keepdims=True))
    return np.clip(d, 1e-150, 1e150)


def _null_basis(a: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``(m, m - 1)`` of ``{y : a' y = 0}``."""
    m = a.size
    Q, _ = np.linalg.qr(np.column_stack([a, np.eye(m)]))
    return Q[:, 1:m]


def _entries(E: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The nonzeros of a basis ``E`` ``(m, N, N)``: ``(p, q, value, owner)`` with ``E[owner][p, q] = value``."""
    k, p, q = np.nonzero(E)
    return p, q, E[k, p, q], k


def _pair(X: np.ndarray, Y: np.ndarray, ea: tuple, eb: tuple) -> np.ndarray:
    """``tr(E_a X F_b Y)`` for every pair of basis nonzeros, summed per parameter pair: ``(L, m, m)``."""
    pa, qa, va, ka = ea
    pb, qb, vb, kb = eb
    T = (va[:, None] * vb[None, :]) * X[:, qa[:, None], pb[None, :]] * Y[:, qb[None, :], pa[:, None]]
    return T


def _sandwich(X: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A' X_l B`` for every line of real ``X`` ``(L, n, p)`` (two 2-D products)."""
    L, n, p = X.shape
    XB = (X.reshape(L * n, p) @ B).reshape(L, n, B.shape[1])
    return (np.swapaxes(XB, 1, 2).reshape(L * B.shape[1], n) @ A).reshape(L, B.shape[1], A.shape[1]).swapaxes(1, 2)


class _Barrier:
    """Gradient and Hessian of ``-log det(t H(y) - G(y)) - log det H(y)``, ``G = M^H X_L M``, ``H = X_R``,
    from the sparse nonzeros of the scaling basis (every term is a trace ``tr(E_a X E_b Y)``).  For full
    blocks only (diagonal scalings) the traces are block sums of ``|F^-1|^2``, ``|F^-1 M^H|^2`` and
    ``|M F^-1 M^H|^2``."""

    def __init__(self, M: np.ndarray, EL: np.ndarray, ER: np.ndarray) -> None:
        self.M, self.Mh = M, np.conj(np.swapaxes(M, 1, 2))
        self.m, self.nL, self.nR = EL.shape[0], EL.shape[1], ER.shape[1]
        self.ELf, self.ERf = EL.reshape(self.m, -1), ER.reshape(self.m, -1)
        self.eL, self.eR = _entries(EL), _entries(ER)
        self.aggL = np.eye(self.m)[self.eL[3]]  # (nnz, m)
        self.aggR = np.eye(self.m)[self.eR[3]]
        self.diagonal = bool(np.all(self.eL[0] == self.eL[1]) and np.all(self.eR[0] == self.eR[1]))
        if self.diagonal:
            self.IL = np.zeros((self.nL, self.m))
            self.IL[self.eL[0], self.eL[3]] = self.eL[2].real
            self.IR = np.zeros((self.nR, self.m))
            self.IR[self.eR[0], self.eR[3]] = self.eR[2].real
            self.sizes = self.IR.sum(axis=0)

    def subset(self, idx: np.ndarray) -> _Barrier:
        out = object.__new__(_Barrier)
        out.__dict__.update(self.__dict__)
        out.M, out.Mh = self.M[idx], self.Mh[idx]
        return out

    def feasible(self, y: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``t H(y) - G(y) > 0`` and ``H(y) > 0`` per line."""
        L = y.shape[0]
        XL = (y @ self.ELf).reshape(L, self.nL, self.nL)
        H = (y @ self.ERf).reshape(L, self.nR, self.nR)
        F = t[:, None, None] * H - self.Mh @ XL @ self.M
        F = 0.5 * (F + np.conj(np.swapaxes(F, 1, 2)))
        ok = np.all(np.isfinite(F), axis=(1, 2))
        ev = np.full(L, -1.0)
        ev[ok] = np.linalg.eigvalsh(F[ok])[:, 0]
        if self.diagonal:
            hmin = np.min(y, axis=1)
        else:
            hmin = np.full(L, -1.0)
            hmin[ok] = np.linalg.eigvalsh(H[ok])[:, 0]
        return ok & (ev > 0) & (hmin > 0)

    def grad_hess(self, y: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        L = y.shape[0]
        XL = (y @ self.ELf).reshape(L, self.nL, self.nL)
        H = (y @ self.ERf).reshape(L, self.nR, self.nR)
        F = t[:, None, None] * H - self.Mh @ XL @ self.M
        Fi = np.linalg.inv(F)
        P = Fi @ self.Mh  # (L, nR, nL)
        Q = self.M @ P  # M F^-1 M^H
        tt = t[:, None, None]
        if self.diagonal:
            IL, IR = self.IL, self.IR
            fR = np.einsum("lii->li", Fi).real @ IR
            qL = np.einsum("lii->li", Q).real @ IL
            hd = 1.0 / np.maximum(np.einsum("lii->li", H).real, np.finfo(float).tiny)
            g = -(t[:, None] * fR - qL) - hd @ IR
            C = _sandwich(np.abs(P) ** 2, IR, IL)
            Hs = tt * tt * _sandwich(np.abs(Fi) ** 2, IR, IR) - tt * (C + np.swapaxes(C, 1, 2)) \
                + _sandwich(np.abs(Q) ** 2, IL, IL)
            Hs = Hs + np.einsum("lk,kq->lkq", (hd * hd) @ IR, np.eye(self.m))
            return g, Hs
        Hi = np.linalg.inv(H)
        Ph = np.conj(np.swapaxes(P, 1, 2))
        pR, qR, vR, _ = self.eR
        pL, qL, vL, _ = self.eL
        # gradient: -tr(F^-1 (t E_R - M^H E_L M)) - tr(H^-1 E_R), with tr(E X) = sum v X[q, p]
        fR = (vR * Fi[:, qR, pR]).real @ self.aggR
        hR = (vR * Hi[:, qR, pR]).real @ self.aggR
        qLv = (vL * Q[:, qL, pL]).real @ self.aggL
        g = -(t[:, None] * fR - qLv) - hR

        def agg(T: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
            return (A.T[None] @ T @ B[None]).real

        Hs = tt * tt * agg(_pair(Fi, Fi, self.eR, self.eR), self.aggR, self.aggR)
        C = agg(_pair(P, Ph, self.eR, self.eL), self.aggR, self.aggL)
        Hs = Hs - tt * (C + np.swapaxes(C, 1, 2))
        Hs = Hs + agg(_pair(Q, Q, self.eL, self.eL), self.aggL, self.aggL)
        Hs = Hs + agg(_pair(Hi, Hi, self.eR, self.eR), self.aggR, self.aggR)
        return g, Hs


def _center(bar: _Barrier, Z: np.ndarray, y: np.ndarray, t: np.ndarray,
            tol: float, max_steps: int) -> tuple[np.ndarray, int, np.ndarray]:
    """Analytic centre of ``{t H(y) - G(y) > 0, H(y) > 0}`` on the slice ``y + range(Z)`` (damped Newton);
    returns ``(y, steps, decrement)``."""
    dec = np.full(y.shape[0], np.inf)
    steps = 0
    for steps in range(1, max_steps + 1):  # noqa: B007
        g, Hs = bar.grad_hess(y, t)
        gr = g @ Z
        Hr = Z.T[None] @ Hs @ Z[None]
        Hr = 0.5 * (Hr + np.swapaxes(Hr, 1, 2))
        try:
            du = -np.linalg.solve(Hr, gr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            du = -np.einsum("lab,lb->la", np.linalg.pinv(Hr), gr)
        dec = np.sqrt(np.maximum(-np.einsum("la,la->l", du, gr), 0.0))
        step = np.where(dec < 0.25, 1.0, 1.0 / (1.0 + dec))
        dy = du @ Z.T
        for _ in range(40):  # the damped step stays in the domain in exact arithmetic; rounding may not
            cand = y + step[:, None] * dy
            bad = ~bar.feasible(cand, t)
            if not np.any(bad):
                break
            step[bad] *= 0.5
        else:
            cand[bad] = y[bad]
        y = cand
        if np.all(dec < tol):
            break
    return y, steps, dec


def mu_upper(M: np.ndarray, blocks: object, *, tol: float = 1e-11, theta: float = 0.05, max_outer: int = 200,
             y0: np.ndarray | None = None, center_tol: float = 0.3
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The D-scaling upper bound of ``mu`` (see the module notes).

    Parameters
    ----------
    M : numpy.ndarray
        Complex ``(lines, n_rows, n_cols)`` (or one ``(n_rows, n_cols)``).
    blocks : array_like or BlockStructure
    tol : float
        Relative gap ``(t - lambda) / lambda`` of the method of centres at which a line stops.
    theta : float
        Level update ``t <- lambda + theta (t - lambda)``, in ``(0, 1)``.
    max_outer : int
        Level updates at most.
    center_tol : float
        Newton decrement at which a centring stops (the centre only needs to be approximate).
    y0 : numpy.ndarray, optional
        Start parameters ``(lines, m)`` (a positive definite scaling), e.g. a neighbouring frequency's;
        a line starts from whichever of ``y0`` and Osborne's balancing gives the lower value.

    Returns
    -------
    upper, D_L, D_R, y, converged, steps
        ``(lines,)``, ``(lines, n_rows, n_rows)``, ``(lines, n_cols, n_cols)``, ``(lines, m)``, bool, int.
    """
    S = as_structure(blocks)
    M, _single = as_complex_lines("M", M)
    S.check_matrix(M)
    require_finite("tol", tol, positive=True)
    if not 0 < require_finite("theta", theta) < 1:
        raise InputError(f"theta must be in (0, 1), got {theta!r}")
    require_int("max_outer", max_outer, 1)
    require_finite("center_tol", center_tol, positive=True)
    L = M.shape[0]
    EL, ER, owner = S.parameter_basis()
    m = EL.shape[0]
    a = np.trace(ER, axis1=1, axis2=2).real
    nR = S.m_cols
    M0 = M
    # work on the balanced, unit-norm matrix (mu is invariant): y = 1 is Osborne's start there
    d = osborne(M0, S)
    dL = np.concatenate([np.repeat(d[:, i : i + 1], b.cols, axis=1) for i, b in enumerate(S.blocks)], axis=1)
    dR = np.concatenate([np.repeat(d[:, i : i + 1], b.rows, axis=1) for i, b in enumerate(S.blocks)], axis=1)
    M = dL[:, :, None] * M0 / dR[:, None, :]
    c = np.linalg.norm(M, 2, axis=(1, 2))
    M = M / np.where(c > 0, c, 1.0)[:, None, None]
    d2 = d[:, owner] ** 2  # y_original = y_balanced * d2 (each block's scaling times d_i^2)
    Mh = np.conj(np.swapaxes(M, 1, 2))

    def lam_of(yy: np.ndarray, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        return _gen_lambda(Mh[idx] @ _hermitian(yy, EL) @ M[idx], _hermitian(yy, ER))

    def normalised(yy: np.ndarray) -> np.ndarray:
        return yy * (nR / (yy @ a))[:, None]

    ident = S.identity_parameters()
    y = normalised(np.tile(ident, (L, 1)))
    lam = lam_of(y)
    lift = np.full(L, 0.25)
    yI = normalised(ident / d2)
    lamI = lam_of(yI)  # D = I: the bound never exceeds sigma_max(M)
    worse = ~(lam <= lamI)
    y[worse], lam[worse] = yI[worse], lamI[worse]
    if y0 is not None:
        y0 = np.asarray(y0, dtype=float)
        if y0.shape != (L, m):
            raise InputError(f"y0 must have shape ({L}, {m}), got {y0.shape}")
        y0 = normalised(y0 / d2)
        lam0 = lam_of(y0)
        better = lam0 < lam
        y[better], lam[better] = y0[better], lam0[better]
        lift[better] = 1e-4  # a warm start is near the optimum: start the level just above it
    smax = np.where(c > 0, 1.0, 0.0)
    floor = 1e-300 + (1e-15 * smax) ** 2  # absolute level below which lambda is zero
    converged = np.zeros(L, bool)
    steps = np.zeros(L, int)
    best_y, best = y.copy(), lam.copy()
    zero = smax == 0
    converged[zero] = True
    if m == 1:  # one full block: nothing to scale
        converged[:] = True
    active = np.flatnonzero(~converged)
    if active.size:
        Z = _null_basis(a)
        bar = _Barrier(M, EL, ER)
        t = lam[active] * (1 + lift[active]) + floor[active]
        ya = y[active]
        for _ in range(max_outer):
            ya, k, _dec = _center(bar.subset(active), Z, ya, t, center_tol, 60)
            steps[active] += k
            lc = lam_of(ya, active)
            imp = lc < best[active]
            best[active[imp]] = lc[imp]
            best_y[active[imp]] = ya[imp]
            gap = t - lc
            done = (gap <= tol * np.abs(lc)) | (gap <= floor[active]) | ~np.isfinite(lc)
            converged[active[done & np.isfinite(lc)]] = True
            keep = ~done
            if not np.any(keep):
                break
            active, ya = active[keep], ya[keep]
            t = lc[keep] + theta * gap[keep]
    best_y = best_y * d2
    best_y *= (nR / (best_y @ a))[:, None]
    XL, XR = _hermitian(best_y, EL), _hermitian(best_y, ER)
    DL, DR, DRi = np.zeros_like(XL), np.zeros_like(XR), np.zeros_like(XR)
    for i in range(len(S)):  # block by block: the scalings keep the structure's zeros exactly
        rs, cs = S.rows[i], S.cols[i]
        DL[:, rs, rs] = _sqrtm(XL[:, rs, rs])[0]
        DR[:, cs, cs], DRi[:, cs, cs] = _sqrtm(XR[:, cs, cs])
    upper = np.linalg.norm(DL @ M0 @ DRi, 2, axis=(1, 2))
    return upper, DL, DR, best_y, converged, steps


# ----------------------------------------------------------------------------------------------- lower bound
def _unit_q(a: np.ndarray, w: np.ndarray, S: BlockStructure) -> np.ndarray:
    """The structured ``Q`` (every block of norm 1) of the vectors ``a`` (rows of ``M``) and ``w`` (columns),
    ``(..., n_cols, n_rows)``."""
    Q = np.zeros((*a.shape[:-1], S.m_cols, S.m_rows), complex)
    tiny = np.finfo(float).tiny
    for i, b in enumerate(S.blocks):
        ai, wi = a[..., S.rows[i]], w[..., S.cols[i]]
        if b.kind == "full":
            na = np.linalg.norm(ai, axis=-1)[..., None, None]
            nw = np.linalg.norm(wi, axis=-1)[..., None, None]
            Q[..., S.cols[i], S.rows[i]] = wi[..., :, None] * np.conj(ai[..., None, :]) / np.maximum(na * nw, tiny)
        else:
            c = np.sum(np.conj(ai) * wi, axis=-1)
            u = np.where(np.abs(c) > tiny, c / np.maximum(np.abs(c), tiny), 1.0)
            Q[..., S.cols[i], S.rows[i]] = u[..., None, None] * np.eye(b.rows)
    return Q


def _aligned(a: np.ndarray, w: np.ndarray, S: BlockStructure, rows: bool) -> np.ndarray:
    """One half-step of the power iteration, block by block: with ``rows`` the vector ``z`` (rows of ``M``,
    shape of ``a``) that aligns ``a`` with ``w`` (a full block: ``a_i`` scaled to ``|w_i|``; a repeated block:
    ``w_i`` turned by the phase of ``a_i^H w_i``), else the vector ``b`` (columns, shape of ``w``) that aligns
    ``w`` with ``a`` the same way.  Batched over the leading axes."""
    tiny = np.finfo(float).tiny
    out = np.zeros_like(a if rows else w)
    for i, blk in enumerate(S.blocks):
        ai, wi = a[..., S.rows[i]], w[..., S.cols[i]]
        if blk.kind == "full":
            na = np.linalg.norm(ai, axis=-1, keepdims=True)
            nw = np.linalg.norm(wi, axis=-1, keepdims=True)
            part = ai * (nw / np.maximum(na, tiny)) if rows else wi * (na / np.maximum(nw, tiny))
        else:
            c = np.sum(np.conj(ai) * wi, axis=-1, keepdims=True)
            u = np.where(np.abs(c) > tiny, c / np.maximum(np.abs(c), tiny), 1.0)
            part = np.conj(u) * wi if rows else u * ai
        out[..., S.rows[i] if rows else S.cols[i]] = part
    return out


def _rho(M: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rho(M Q), the eigenvalue of largest modulus)`` (batched over leading axes)."""
    ev = np.linalg.eigvals(M @ Q)
    k = np.argmax(np.abs(ev), axis=-1)
    lam = np.take_along_axis(ev, k[..., None], axis=-1)[..., 0]
    return np.abs(lam), lam


def mu_lower(M: np.ndarray, blocks: object, *, starts: int = 4, seed: int | None = 0, max_iter: int = 400,
             check_every: int = 20, tol: float = 1e-10, start_vectors: tuple[np.ndarray, np.ndarray] | None = None,
             upper: np.ndarray | None = None, scaling: np.ndarray | None = None, reach: float = 1e-8
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The power-iteration lower bound of ``mu`` (see the module notes).

    Parameters
    ----------
    M : numpy.ndarray
        Complex ``(lines, n_rows, n_cols)``.
    blocks : array_like or BlockStructure
    starts : int
        Seeded random starts per line (besides ``start_vectors``).
    seed : int or None
        Seed of the random starts.
    max_iter, check_every : int
        Power iterations at most; ``rho(M Q)`` is evaluated every ``check_every`` of them.
    tol : float
        A line has converged when the value of its best current start changed by at most ``tol``
        (relative) between two checks (a fixed point), or its bound reached ``upper (1 - reach)``.
    start_vectors : (b, w), optional
        Extra starts ``(lines, n_cols)`` each (e.g. from the upper bound's singular vectors).
    upper : numpy.ndarray, optional
        The upper bound per line, to stop early.
    reach : float
        Relative distance to ``upper`` at which the bounds count as met (converged).
    scaling : numpy.ndarray, optional
        A right scaling ``D_R`` per line ``(lines, n_cols, n_cols)`` (the upper bound's): the random starts
        are drawn in its coordinates (``b = D_R^-1 b~``, ``w = D_R w~``), so that ``D M D^-1`` gets the same
        starts as ``M`` (the iteration is equivariant under the structure's scalings).

    Returns
    -------
    lower, Delta, converged, iterations
        ``(lines,)``, ``(lines, n_cols, n_rows)``, bool ``(lines,)``, int ``(lines,)``.
    """
    S = as_structure(blocks)
    M, _single = as_complex_lines("M", M)
    S.check_matrix(M)
    L, nL, nR = M.shape
    rng = np.random.default_rng(seed)
    bs = rng.standard_normal((L, starts, nR)) + 1j * rng.standard_normal((L, starts, nR))
    ws = rng.standard_normal((L, starts, nR)) + 1j * rng.standard_normal((L, starts, nR))
    if scaling is not None:  # random starts in the scaled coordinates: the same starts for D0 M D0^-1
        DR = np.asarray(scaling, dtype=complex)
        bs = np.einsum("lij,lsj->lsi", np.linalg.inv(DR), bs)
        ws = np.einsum("lij,lsj->lsi", DR, ws)
    if start_vectors is not None:
        bs = np.concatenate([start_vectors[0][:, None, :], bs], axis=1)
        ws = np.concatenate([start_vectors[1][:, None, :], ws], axis=1)
    Mh = np.conj(np.swapaxes(M, 1, 2))
    tiny = np.finfo(float).tiny
    b, w = bs, ws
    w = w / np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), tiny)
    best = np.zeros(L)
    best_Q = np.zeros((L, nR, nL), complex)
    best_lam = np.zeros(L, complex)
    prev = np.full(L, -np.inf)
    converged = np.zeros(L, bool)
    it = 0
    if S.square:  # Q = I is admissible: the bound is never below rho(M)
        best, best_lam = _rho(M, np.broadcast_to(np.eye(nR), (L, nR, nR)))
        best_Q[:] = np.eye(nR)
    act = np.arange(L)  # the lines still iterating
    its = np.zeros(L, int)
    Ma, Mha = M, Mh
    upper_arr = None if upper is None else np.asarray(upper, dtype=float)
    for it in range(1, max_iter + 1):
        a = np.einsum("lij,lsj->lsi", Ma, b)
        a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), tiny)
        z = _aligned(a, w, S, rows=True)
        w = np.einsum("lij,lsj->lsi", Mha, z)
        w = w / np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), tiny)
        b = _aligned(a, w, S, rows=False)
        its[act] = it
        if it % check_every == 0 or it == max_iter or it == 1:
            Q = _unit_q(a, w, S)
            r, lam = _rho(Ma[:, None], Q)
            n_act = act.size
            k = np.argmax(r, axis=1)
            rk = r[np.arange(n_act), k]
            imp = rk > best[act]
            best[act[imp]] = rk[imp]
            best_Q[act[imp]] = Q[np.arange(n_act), k][imp]
            best_lam[act[imp]] = lam[np.arange(n_act), k][imp]
            stalled = np.abs(rk - prev[act]) <= tol * np.maximum(rk, tiny)  # the iterate's value, not the best
            reached = np.zeros(n_act, bool) if upper_arr is None else best[act] >= upper_arr[act] * (1 - reach)
            done = (stalled & (it > 1)) | reached
            converged[act[done]] = True
            prev[act] = rk
            keep = ~done
            if not np.any(keep):
                break
            act, Ma, Mha, b, w = act[keep], Ma[keep], Mha[keep], b[keep], w[keep]
    Delta = np.zeros_like(best_Q)
    pos = best > 0
    Delta[pos] = best_Q[pos] / best_lam[pos][:, None, None]
    return best, Delta, converged, its


# ----------------------------------------------------------------------------------------------- mu
def mu(M: object, blocks: object, *, tol: float = 1e-11, starts: int = 4, seed: int | None = 0,
       max_iter: int = 400, max_outer: int = 200, warm: MuResult | None = None) -> MuResult:
    """Upper and lower bounds of the complex structured singular value, with certificates.

    Parameters
    ----------
    M : array_like
        Complex ``(n_rows, n_cols)`` or ``(lines, n_rows, n_cols)`` (one matrix per frequency line).
    blocks : array_like of int, shape (K, 2), or BlockStructure
        ``mussv``'s rows: ``[n, 0]`` a repeated complex scalar ``delta I_n``, ``[r, c]`` a full ``r x c``
        complex block (``[1, 1]`` a complex scalar).  ``M`` must be ``(sum c) x (sum r)``.
    tol : float
        Relative tolerance of the upper bound's method of centres (> 0); the lower bound stops at a fixed
        point (relative change ``max(1e-10, 10 tol)``) or when it meets the upper bound to ``max(1e-8, 10 tol)``.
    starts : int
        Random starts of the power iteration per line (>= 0), besides the start from the upper bound; lines
        whose bounds then differ by more than ``1e-6`` (relative) are searched again from ``4 starts + 8``.
    seed : int or None
        Seed of those starts.
    max_iter : int
        Power iterations at most (>= 1).
    max_outer : int
        Level updates of the upper bound's method of centres at most (>= 1).
    warm : MuResult, optional
        A result for the same structure and number of lines whose scalings start the upper bound (used
        where they give a lower value than Osborne's balancing).

    Returns
    -------
    MuResult
        ``upper`` (``sigma_max(D M D_right^-1)`` at the returned scalings), ``lower`` (``1/||Delta||``),
        certificates and convergence flags, per line.

    Notes
    -----
    The lines are computed together: every step is a batched numpy operation over the lines still
    running.  A sweep refined or repeated on the same lines starts from an earlier result through ``warm``.
    """
    S = as_structure(blocks)
    A, single = as_complex_lines("M", M)
    S.check_matrix(A)
    require_finite("tol", tol, positive=True)
    require_int("starts", starts, 0)
    require_int("max_iter", max_iter, 1)
    require_int("max_outer", max_outer, 1)
    L = A.shape[0]
    y0 = None
    if warm is not None:
        if not isinstance(warm, MuResult) or np.atleast_1d(warm.upper).shape != (L,):
            raise InputError(f"warm must be a MuResult of {L} line(s)")
        EL, ER, _ = S.parameter_basis()
        XR = np.asarray(warm.D_right).reshape(L, S.m_cols, S.m_cols)
        XR = np.conj(np.swapaxes(XR, 1, 2)) @ XR
        coeff = np.einsum("kij,lij->lk", np.conj(ER), XR).real
        y0 = np.linalg.solve(np.einsum("kij,qij->kq", np.conj(ER), ER).real, coeff.T).T
    upper, DL, DR, y, up_conv, steps = mu_upper(A, S, tol=tol, y0=y0, max_outer=int(max_outer))
    # singular vectors of the scaled matrix start the power iteration
    DRi = np.linalg.inv(DR)
    _U, _s, Vh = np.linalg.svd(DL @ A @ DRi)
    v = np.conj(Vh[:, 0, :])
    b0 = np.einsum("lij,lj->li", DRi, v)
    w0 = np.einsum("lij,lj->li", DR, v)
    seeds = np.random.SeedSequence(seed).spawn(2)
    lower, Delta, lo_conv, its = mu_lower(A, S, starts=int(starts), seed=seeds[0], max_iter=int(max_iter),
                                          start_vectors=(b0, w0), upper=upper, tol=max(1e-10, 10 * tol),
                                          reach=max(1e-8, 10 * tol),
                                          scaling=DR)
    gap = np.flatnonzero(lower < upper * (1 - 1e-6))
    if gap.size and starts > 0:  # a gap: search again from more starts on those lines
        lo2, De2, co2, it2 = mu_lower(A[gap], S, starts=4 * int(starts) + 8, seed=seeds[1], max_iter=int(max_iter),
                                      upper=upper[gap], tol=max(1e-10, 10 * tol), scaling=DR[gap],
                                      reach=max(1e-8, 10 * tol))
        better = lo2 > lower[gap]
        lower[gap[better]], Delta[gap[better]] = lo2[better], De2[better]
        lo_conv[gap[better]] = co2[better]
        its[gap] += it2
    res = MuResult(upper=upper, lower=lower, D=DL, D_right=DR, Delta=Delta, converged=up_conv & lo_conv,
                   upper_converged=up_conv, lower_converged=lo_conv, iterations=steps,
                   lower_iterations=its, structure=S)
    if single:
        res = MuResult(upper=float(upper[0]), lower=float(lower[0]), D=DL[0], D_right=DR[0], Delta=Delta[0],
                       converged=bool(res.converged[0]), upper_converged=bool(up_conv[0]),
                       lower_converged=bool(lo_conv[0]), iterations=int(steps[0]), lower_iterations=int(its[0]),
                       structure=S)
    return res
