"""The conic reduction shared by every convex backend (Clarabel, cvxpy).

A convex formulation is read ONCE off its CasADi ``SX`` graph into the standard conic form

``min  q'x + x'Px/2 + offset   s.t.   A x + s = b,   s in K = K_1 x K_2 x ... x K_p``

with each ``K_i`` a zero cone (equalities), a nonnegative cone (inequalities and finite variable
bounds), a second-order cone ``{(t, z): ||z||_2 <= t}`` or a cone of positive semidefinite matrices.
The data stay sparse from end to end: the Jacobian of the constraints and the Hessian of the objective
are taken symbolically (``casadi.jacobian``; the Hessian as the symmetric Jacobian of the gradient, or,
for an objective declared a sum of squares (``Context.minimize_squares``), ``P = 2 J_r'J_r`` from the
Jacobian ``J_r`` of its residuals, which is far cheaper and positive semidefinite by construction),
checked to be constants, evaluated once (``casadi.evalf``; the offsets at ``x = 0``) and their
compressed-column storage is handed straight to :mod:`scipy.sparse`; rows are split by kind with
vectorised masks.  No dense matrix of the model's size is ever formed.

A model that is an explicit residual (:func:`crident.formulations.residual.explicit_residual`: a
``least-squares`` block that also declares ``linear-residual`` and holds ``r = A x - b`` as constant matrices,
nothing else but variable bounds) is reduced without any graph: ``P = 2 A'A``, ``q = -2 A'b`` and
``offset = b'b`` from the block's sparse block-diagonal ``A`` (structural zeros dropped), the bounds as rows.

Conventions
-----------
Cone order
    All zero cones first, then the nonnegative cones, then second-order cones, then PSD cones (each
    group in declaration order; :attr:`ConicData.cones` lists them with the family they come from).
Rows of each kind (``s = b - A x``)
    ``eq``  ``lhs == bound``: ``s = bound - lhs = 0``.
    ``le``  ``lhs <= bound``: ``s = bound - lhs >= 0`` (rows with ``bound = +inf`` are dropped).
    bounds  ``x_j <= ub_j``: ``s = ub_j - x_j >= 0``; ``x_j >= lb_j``: ``s = x_j - lb_j >= 0``; a fixed
            variable (``lb_j == ub_j``) gives a zero-cone row ``s = lb_j - x_j = 0``.
    ``soc`` ``lhs = (t, z)`` with ``||z|| <= t``: ``s = lhs`` (so ``A = -J``, ``b = g0``).
    ``psd`` ``lhs = vec(M)`` (column-major, ``d x d``): ``s = svec(M)``, the *scaled upper triangle*
            that Clarabel's ``PSDTriangleConeT(d)`` uses: the entries ``(i, j)``, ``i <= j``, column by
            column (``(0,0), (0,1), (1,1), (0,2), (1,2), (2,2), ...``), off-diagonal entries multiplied
            by ``sqrt(2)`` and taken from the symmetric part ``(M_ij + M_ji) / 2``.  Then
            ``svec(X)'svec(Y) = trace(X Y)`` for symmetric ``X, Y``.  :func:`svec_matrix` is the map.
Objective
    ``P`` is the full symmetric Hessian (a backend that wants the upper triangle takes
    ``scipy.sparse.triu(P)``); ``offset`` is the objective at ``x = 0``.

Convexity
---------
The reduction refuses (with a reason naming the structure term of
:mod:`crident.formulations.structure`) constraints that are not affine in the variables (not
``'linear'``: a nonlinearity outside a declared cone), an objective that is not linear or quadratic, and
a Hessian that is not positive semidefinite (not ``'quadratic-objective'``).  The Hessian test is on the
rows and columns of ``P`` that have entries: first Gershgorin (a nonnegative diagonal that dominates
its row certifies it without any factorisation: the case of every sum of squares of lifted variables),
else a dense ``eigvalsh`` when that part has at most :data:`DENSE_EIG_MAX` rows, else the inertia of
``P + tol I`` from a sparse symmetric ``LDL'`` factorisation (SuperLU restricted to diagonal pivots: by
Sylvester's law the number of negative pivots is the number of eigenvalues below ``-tol``), and only
when that factorisation is not symmetric or hits an exactly zero pivot, the smallest eigenvalue by
``scipy.sparse.linalg.eigsh`` (Lanczos; when it does not converge, convexity is reported as not
certified).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from crident.formulations import structure as S
from crident.formulations.algebra import CasadiOps, pack_values, unpack_values
from crident.formulations.core import Formulation
from crident.formulations.residual import LinearResidual, explicit_residual

from crident.errors import InputError

CONE_KINDS = ("zero", "nonnegative", "soc", "psd")
"""The cone kinds of :class:`Cone`, in the order they appear in :attr:`ConicData.cones`."""

DENSE_EIG_MAX = 1000
"""Largest part of the Hessian (rows with entries) whose convexity is checked by a dense ``eigvalsh``."""

PSD_TOL = 1e-9
"""Relative tolerance of the Hessian test: eigenvalues above ``-PSD_TOL * max(1, max |P_ij|)`` count
as nonnegative."""


class NotConvex(InputError):
    """The formulation is not convex in the sense of the conic reduction; ``term`` is the structure term
    (:mod:`crident.formulations.structure`) it misses."""

    def __init__(self, message: str, term: str) -> None:
        super().__init__(message)
        self.term = term


@dataclass(frozen=True)
class Cone:
    """One cone of the product ``K``.

    Attributes
    ----------
    kind : str
        One of :data:`CONE_KINDS`.
    dim : int
        Number of rows for ``zero``, ``nonnegative`` and ``soc``; the matrix order ``d`` for ``psd``
        (which takes ``d (d + 1) / 2`` rows).
    name : str
        The constraint family it comes from (``"variable bounds"`` for the bound rows).
    """

    kind: str
    dim: int
    name: str

    @property
    def rows(self) -> int:
        """Rows of ``A`` this cone takes."""
        return self.dim * (self.dim + 1) // 2 if self.kind == "psd" else self.dim


@dataclass
class ConicData:
    """``min q'x + x'Px/2 + offset  s.t.  A x + s = b, s in cones`` (see the module notes).

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (n, n)
        Symmetric positive semidefinite Hessian of the objective.
    q : numpy.ndarray, shape (n,)
        Gradient of the objective at ``x = 0``.
    offset : float
        Objective at ``x = 0``.
    A : scipy.sparse.csc_matrix, shape (m, n)
        Constraint matrix, rows in the order of ``cones``.
    b : numpy.ndarray, shape (m,)
        Right-hand side.
    cones : list of Cone
        The cones, in row order.
    layout : list of (str, int, int)
        ``(variable name, start, size)`` of every named variable in ``x``.
    lbx, ubx : numpy.ndarray, shape (n,)
        The variable bounds (already rows of ``A``; kept for backends and reports).
    """

    P: sp.csc_matrix
    q: np.ndarray
    offset: float
    A: sp.csc_matrix
    b: np.ndarray
    cones: list[Cone]
    layout: list[tuple[str, int, int]]
    lbx: np.ndarray
    ubx: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.q.size)

    @property
    def m(self) -> int:
        """Number of rows of ``A``."""
        return int(self.b.size)

    def cone_slices(self) -> list[tuple[Cone, slice]]:
        """Every cone with its rows of ``A`` and ``b``."""
        out, pos = [], 0
        for c in self.cones:
            out.append((c, slice(pos, pos + c.rows)))
            pos += c.rows
        return out

    def objective(self, x: np.ndarray) -> float:
        """``q'x + x'Px/2 + offset`` at ``x`` (shape ``(n,)``)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        return float(self.q @ x + 0.5 * x @ (self.P @ x) + self.offset)

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The flat vector ``x`` of values by name."""
        return pack_values(self.layout, self.n, values)

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Values by variable name of the flat vector ``x`` (shape ``(n,)``, refused otherwise)."""
        return unpack_values(self.layout, x, self.n)


def svec_matrix(d: int) -> sp.csr_matrix:
    """The sparse map ``T`` with ``T @ vec(M) = svec(M)`` for a ``d x d`` matrix ``M`` (``vec``
    column-major; ``svec`` Clarabel's scaled upper triangle of the symmetric part, see the module notes).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (d (d + 1) / 2, d * d)
    """
    r, c = np.tril_indices(d)  # row-major lower triangle = column-major upper triangle with (i, j) = (c, r)
    i, j = c, r
    k = np.arange(i.size)
    off = i != j
    w = np.where(off, 1.0 / np.sqrt(2.0), 1.0)
    rows = np.concatenate([k, k[off]])
    cols = np.concatenate([i + j * d, (j + i * d)[off]])
    vals = np.concatenate([w, w[off]])
    return sp.csr_matrix((vals, (rows, cols)), shape=(i.size, d * d))


def _dm_to_csc(dm: Any) -> sp.csc_matrix:
    """A CasADi ``DM`` as a scipy CSC matrix, straight from its compressed-column storage."""
    spars = dm.sparsity()
    colind, row = spars.get_ccs()
    data = np.asarray(dm.nonzeros(), dtype=float)
    out = sp.csc_matrix((data, np.asarray(row, dtype=np.int64), np.asarray(colind, dtype=np.int64)),
                        shape=(spars.size1(), spars.size2()))
    out.eliminate_zeros()
    return out


def _dm_vector(dm: Any, size: int) -> np.ndarray:
    """A CasADi column ``DM`` (possibly structurally sparse) as a dense vector of ``size`` entries."""
    out = np.zeros(size)
    spars = dm.sparsity()
    _, row = spars.get_ccs()
    out[np.asarray(row, dtype=np.int64)] = np.asarray(dm.nonzeros(), dtype=float)
    return out


def _selection(idx: np.ndarray, n: int, sign: float = 1.0) -> sp.csr_matrix:
    """Rows ``e_idx'`` (times ``sign``) of the ``n x n`` identity."""
    k = idx.size
    return sp.csr_matrix((np.full(k, sign), (np.arange(k), idx)), shape=(k, n))


def _hessian_psd(P: sp.csc_matrix, tol: float) -> tuple[bool, str, str]:
    """``(psd, detail, how)``: whether ``P`` has no eigenvalue below ``-tol``, tested on its rows and
    columns with entries (see the module notes for the order of the tests)."""
    used = np.unique(P.indices)
    if used.size == 0:
        return True, "", "empty"
    Ps = P[used][:, used].tocsc()
    d = Ps.diagonal()
    off = np.asarray(abs(Ps).sum(axis=1)).reshape(-1) - np.abs(d)
    if np.all(d >= off):
        return True, "", "gershgorin"
    if used.size <= DENSE_EIG_MAX:
        lam = float(np.linalg.eigvalsh(Ps.toarray()).min())
        return lam >= -tol, f"its Hessian has eigenvalue {lam:.3g}", "dense eigvalsh"
    from scipy.sparse.linalg import ArpackNoConvergence, eigsh, splu

    try:  # inertia of Ps + tol I from a symmetric LDL' (SuperLU with diagonal pivots only)
        lu = splu((Ps + tol * sp.identity(used.size, format="csc")).tocsc(), permc_spec="MMD_AT_PLUS_A",
                   diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        if np.array_equal(lu.perm_r, lu.perm_c):
            neg = int(np.sum(lu.U.diagonal() < 0))
            return neg == 0, f"its Hessian has {neg} negative eigenvalue(s) below {-tol:.3g}", "sparse LDL inertia"
    except RuntimeError:  # an exactly singular pivot: decide by eigsh
        pass
    try:
        lam = float(eigsh(Ps, k=1, which="SA", tol=1e-8, maxiter=20 * used.size, return_eigenvectors=False)[0])
    except ArpackNoConvergence:
        return False, "convexity could not be certified", "eigsh (not converged)"
    return lam >= -tol, f"its Hessian has eigenvalue {lam:.3g}", "eigsh"


NUMERIC_JACOBIAN_MAX = 4_000_000
"""Residual Jacobians of a sum-of-squares objective with at most this many entries (rows x variables) are
evaluated numerically, by one batched evaluation of the residuals at the unit vectors; larger ones (and
residuals that fail the affinity check) are differentiated symbolically."""


def _residual_jacobian(r: Any, x: Any, n: int, r0: np.ndarray) -> sp.csr_matrix | None:
    """The Jacobian of the affine residuals ``r(x)`` (CasADi ``SX``, ``rows``) from ``r(e_i) - r(0)``.

    One batched evaluation (``Function.map``) at the ``n`` unit vectors instead of a symbolic Jacobian: for a
    dense least-squares block the symbolic Jacobian costs about 10x more (CasADi builds one derivative graph
    per variable).  Entries a residual does not depend on are exact zeros (the same operations at ``e_i`` and
    at ``0``); the others carry the rounding of one subtraction (relative ``1e-16``).  Affinity is checked at a
    seeded random point (``r(z) = r(0) + J z`` to ``1e-9`` relative); ``None`` (use the symbolic path, which
    decides and names the block) when it fails or the matrix would be too large.
    """
    import casadi as ca

    rows = int(r.shape[0])
    if n == 0 or rows * n > NUMERIC_JACOBIAN_MAX:
        return None
    fr = ca.Function("residuals", [x], [r])
    J = np.asarray(fr.map(n)(np.eye(n)), dtype=float).reshape(rows, n) - r0[:, None]
    z = np.random.default_rng(0).uniform(-1.0, 1.0, n)
    rz = np.asarray(fr(z), dtype=float).reshape(-1)
    pred = r0 + J @ z
    scale = max(1.0, float(np.max(np.abs(rz), initial=0.0)), float(np.max(np.abs(J), initial=0.0)))
    if not (np.all(np.isfinite(J)) and np.max(np.abs(rz - pred), initial=0.0) <= 1e-9 * scale):
        return None
    Js = sp.csr_matrix(J)
    Js.eliminate_zeros()
    return Js



def _bound_rows(lbx: np.ndarray, ubx: np.ndarray, n: int) -> tuple[list[tuple[sp.csr_matrix, np.ndarray, Cone]],
                                                                    list[tuple[sp.csr_matrix, np.ndarray, Cone]]]:
    """The rows of the variable bounds: ``([zero-cone rows of fixed variables], [nonnegative rows of the
    other finite bounds])``, each as ``(A, b, cone)`` (at most one of each; see the module notes)."""
    fixed = np.isfinite(lbx) & (lbx == ubx)
    has_ub = np.isfinite(ubx) & ~fixed
    has_lb = np.isfinite(lbx) & ~fixed
    zero, nonneg = [], []
    if fixed.any():
        idx = np.flatnonzero(fixed)
        zero.append((_selection(idx, n), lbx[idx], Cone("zero", int(idx.size), "variable bounds")))
    if has_ub.any() or has_lb.any():
        iu, il = np.flatnonzero(has_ub), np.flatnonzero(has_lb)
        nonneg.append((sp.vstack([_selection(iu, n), _selection(il, n, -1.0)], format="csr"),
                       np.concatenate([ubx[iu], -lbx[il]]), Cone("nonnegative", int(iu.size + il.size),
                                                                 "variable bounds")))
    return zero, nonneg


def _reduce_explicit(formulation: Formulation, data: LinearResidual) -> ConicData:
    """The conic data of an explicit residual (:func:`crident.formulations.residual.explicit_residual`):
    ``P = 2 A'A``, ``q = -2 A'b``, ``offset = b'b`` straight from the block's matrices (``A`` sparse, its
    structural zeros dropped: a block-diagonal regressor gives a block-diagonal ``P``), the variable bounds as
    rows; no graph is built."""
    spec = formulation.variable_specs()[data.variable]
    n = data.size
    A_r = data.jacobian()
    b = data.target()
    P = (2.0 * (A_r.T @ A_r)).tocsc()
    q = -2.0 * np.asarray(A_r.T @ b).reshape(-1)
    offset = float(b @ b)
    lbx, ubx = np.asarray(spec.lb, dtype=float), np.asarray(spec.ub, dtype=float)
    rows = [r for group in _bound_rows(lbx, ubx, n) for r in group]
    A = sp.vstack([r[0] for r in rows], format="csc") if rows else sp.csc_matrix((0, n))
    A.eliminate_zeros()
    bb = np.concatenate([r[1] for r in rows]) if rows else np.zeros(0)
    return ConicData(P=P, q=q, offset=offset, A=A, b=bb, cones=[r[2] for r in rows],
                     layout=[(data.variable, 0, n)], lbx=lbx, ubx=ubx,
                     stats={"hessian_check": "sum of squares (Gram matrix)", "constraint_rows": 0,
                            "objective_derivatives": "explicit residual"})


def _reduce(formulation: Formulation) -> ConicData:
    import casadi as ca

    explicit = explicit_residual(formulation)
    if explicit is not None:  # the block holds A and b: no graph
        return _reduce_explicit(formulation, explicit)
    ctx = formulation.build(CasadiOps("SX"))
    names = list(ctx.variables)
    specs = [ctx.variables[k] for k in names]
    sizes = [s.size for s in specs]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    layout = [(k, int(a), int(s)) for k, a, s in zip(names, starts[:-1], sizes, strict=True)]
    n = int(starts[-1])
    lbx = np.concatenate([s.lb for s in specs]) if specs else np.zeros(0)
    ubx = np.concatenate([s.ub for s in specs]) if specs else np.zeros(0)
    x = ca.vertcat(*[ctx.var_expr[k] for k in names]) if names else ca.SX(0, 1)
    fams = list(ctx.constraints)
    g = ca.vertcat(*[c.lhs for c in fams]) if fams else ca.SX(0, 1)
    f = ctx.objective
    if f.numel() != 1:
        raise InputError(f"the objective of block {ctx.objective_block!r} must be a scalar, got shape {f.shape}")
    J = ca.jacobian(g, x)
    if ca.depends_on(J, x):
        bad = [c for c in fams if not ca.is_linear(c.lhs, x)]
        blocks = sorted({c.block for c in bad})
        raise NotConvex(
            f"not '{S.CONVEX}': constraint families {[c.name for c in bad]} (blocks {blocks}) are nonlinear "
            f"in the decision variables outside a cone, so the model is not '{S.LINEAR}' ({S.describe(S.LINEAR)})",
            S.LINEAR,
        )
    squares = ctx.objective_squares
    if squares is not None:  # a sum of squares: P = 2 J'J and q = 2 J'r0 from the residuals' Jacobian
        r = ca.vec(squares)
        Jd = ca.evalf(J)
        g0d, r0d = ca.Function("conic_data", [x], [g, r])(np.zeros(n))
        r0 = _dm_vector(r0d, int(r.shape[0]))
        Jr_s = _residual_jacobian(r, x, n, r0)
        jacobian_how = "numeric" if Jr_s is not None else "symbolic"
        if Jr_s is None:
            Jr = ca.jacobian(r, x)
            if ca.depends_on(Jr, x):
                raise NotConvex(
                    f"not '{S.CONVEX}': the residuals of the sum-of-squares objective of block "
                    f"{ctx.objective_block!r} are not affine in the decision variables (not "
                    f"'{S.QUADRATIC_OBJECTIVE}': {S.describe(S.QUADRATIC_OBJECTIVE)})",
                    S.QUADRATIC_OBJECTIVE,
                )
            Jr_s = _dm_to_csc(ca.evalf(Jr)).tocsr()
        P = (2.0 * (Jr_s.T @ Jr_s)).tocsc()
        q = 2.0 * np.asarray(Jr_s.T @ r0).reshape(-1)
        offset = float(r0 @ r0)
    else:
        jacobian_how = "symbolic Hessian"
        grad = ca.gradient(f, x)
        H = ca.jacobian(grad, x, {"symmetric": True})
        if ca.depends_on(H, x):
            raise NotConvex(
                f"not '{S.CONVEX}': the objective of block {ctx.objective_block!r} is neither linear nor quadratic "
                f"in the decision variables (not '{S.QUADRATIC_OBJECTIVE}': {S.describe(S.QUADRATIC_OBJECTIVE)})",
                S.QUADRATIC_OBJECTIVE,
            )
        # J and H are constants (checked above): evaluated without a function; g, grad and f at x = 0
        Jd, Hd = ca.evalf(J), ca.evalf(H)
        g0d, gradd, f0 = ca.Function("conic_data", [x], [g, grad, f])(np.zeros(n))
        P = _dm_to_csc(Hd)
        P = ((P + P.T) * 0.5).tocsc()
        q = _dm_vector(gradd, n)
        offset = float(np.asarray(f0.nonzeros(), dtype=float).sum()) if f0.nnz() else 0.0
    A_g = _dm_to_csc(Jd).tocsr()
    mg = A_g.shape[0]
    g0 = _dm_vector(g0d, mg)
    for what, arr in (("constraint constants", g0), ("objective gradient", q), ("Hessian", P.data)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"the model's {what} at x = 0 are not finite: the conic reduction needs finite data")
    if squares is not None:
        how = "sum of squares (Gram matrix)"
    else:
        scale = max(1.0, float(np.max(np.abs(P.data), initial=0.0)))
        psd, detail, how = _hessian_psd(P, PSD_TOL * scale)
        if not psd:
            raise NotConvex(
                f"not '{S.CONVEX}': the quadratic objective of block {ctx.objective_block!r} is not convex "
                f"({detail}, {how}), so it is not '{S.QUADRATIC_OBJECTIVE}' ({S.describe(S.QUADRATIC_OBJECTIVE)})",
                S.QUADRATIC_OBJECTIVE,
            )

    # rows by kind, vectorised over the rows of every family
    unknown = sorted({c.kind for c in fams} - {"eq", "le", "soc", "psd"})
    if unknown:
        raise InputError(f"constraint kinds {unknown} are not known to the conic reduction (eq, le, soc, psd)")
    bound = np.concatenate([np.asarray(c.bound, dtype=float).reshape(-1) for c in fams]) if fams else np.zeros(0)
    rhs = bound - g0
    code = np.repeat(np.array([CONE_KINDS.index({"eq": "zero", "le": "nonnegative"}.get(c.kind, c.kind))
                               for c in fams], dtype=int), [c.size for c in fams]) if fams else np.zeros(0, int)
    fam_of_row = np.repeat(np.arange(len(fams)), [c.size for c in fams]) if fams else np.zeros(0, int)
    le = code == 1
    bad_le = le & (np.isnan(bound) | (bound == -np.inf))
    bad_eq = (code == 0) & ~np.isfinite(bound)
    if bad_le.any() or bad_eq.any():
        which = sorted({fams[i].name for i in fam_of_row[bad_le | bad_eq]})
        raise InputError(f"constraint families {which} have bounds that are NaN, -inf (for <=) or not finite "
                         "(for ==): every bound must be a number, +inf only as an upper bound")
    le_keep = le & (bound < np.inf)

    blocks_A: list[sp.spmatrix] = []
    blocks_b: list[np.ndarray] = []
    cones: list[Cone] = []

    def add(kind: str, rows_mask: np.ndarray) -> None:
        idx = np.flatnonzero(rows_mask)
        if idx.size == 0:
            return
        blocks_A.append(A_g[idx])
        blocks_b.append(rhs[idx])
        fam_ids, counts = np.unique(fam_of_row[idx], return_counts=True)
        cones.extend(Cone(kind, int(k), fams[i].name) for i, k in zip(fam_ids, counts, strict=True))

    fixed_rows, bound_rows = _bound_rows(lbx, ubx, n)
    add("zero", code == 0)
    for A_k, b_k, cone in fixed_rows:
        blocks_A.append(A_k)
        blocks_b.append(b_k)
        cones.append(cone)
    add("nonnegative", le_keep)
    for A_k, b_k, cone in bound_rows:
        blocks_A.append(A_k)
        blocks_b.append(b_k)
        cones.append(cone)
    row0 = np.concatenate([[0], np.cumsum([c.size for c in fams])]).astype(int)
    for i, c in enumerate(fams):  # one cone per family (a loop over families, not rows)
        if c.kind != "soc":
            continue
        if c.size < 1:
            raise InputError(f"second-order cone {c.name!r} must have at least one entry (t)")
        sl = slice(row0[i], row0[i + 1])
        blocks_A.append(-A_g[sl])
        blocks_b.append(-rhs[sl])
        cones.append(Cone("soc", int(c.size), c.name))
    for i, c in enumerate(fams):
        if c.kind != "psd":
            continue
        d = int(c.dim)
        if d < 1 or c.size != d * d:
            raise InputError(f"PSD family {c.name!r} must hold vec(M) of a d x d matrix, got {c.size} entries "
                             f"for d = {d}")
        T = svec_matrix(d)
        sl = slice(row0[i], row0[i + 1])
        blocks_A.append(-(T @ A_g[sl]))
        blocks_b.append(-(T @ rhs[sl]))
        cones.append(Cone("psd", d, c.name))
    A = sp.vstack(blocks_A, format="csc") if blocks_A else sp.csc_matrix((0, n))
    A.eliminate_zeros()
    b = np.concatenate(blocks_b) if blocks_b else np.zeros(0)
    return ConicData(P=P, q=q, offset=offset, A=A, b=b, cones=cones, layout=layout, lbx=lbx, ubx=ubx,
                     stats={"hessian_check": how, "constraint_rows": mg, "objective_derivatives": jacobian_how})


def conic_reduction(formulation: Formulation) -> ConicData:
    """The conic data of a convex formulation (built once per model, cached on its fingerprint).

    Parameters
    ----------
    formulation : Formulation
        The model.

    Returns
    -------
    ConicData

    Raises
    ------
    NotConvex
        When the model is not convex: nonlinear constraints outside a cone (term ``'linear'``), or an
        objective that is not linear or convex quadratic (``'quadratic-objective'``).  The message says
        which families or block.
    """
    from crident.solvers.cache import compiled

    def build() -> tuple[ConicData | None, str, str]:
        try:
            return _reduce(formulation), "", ""
        except NotConvex as exc:
            return None, str(exc), exc.term

    data, why, term = compiled(formulation, "conic-reduction", None, build)[0]
    if data is None:
        raise NotConvex(why, term)
    return data


def reduction_or_reason(formulation: Formulation) -> tuple[ConicData | None, str]:
    """``(data, "")`` for a convex formulation, ``(None, reason)`` otherwise (see :func:`conic_reduction`)."""
    try:
        return conic_reduction(formulation), ""
    except NotConvex as exc:
        return None, str(exc)


def convex_accepts(formulation: Formulation) -> tuple[bool, str]:
    """The ``accepts`` test of the convex backends: the structure's derived ``'convex'`` term, double
    checked by the reduction.

    A formulation whose blocks do not declare ``'linear'`` (or ``'quadratic-objective'``) has no
    ``'convex'`` term; it is then refused at once when its phases are decision variables, and otherwise
    accepted when the graph test of the reduction finds it convex (blocks written before the structure
    vocabulary declare only ``'smooth'``).
    """
    if S.CONVEX not in formulation.structure:
        undeclared = [b.name for b in formulation.blocks
                      if S.LINEAR not in b.structure and S.QUADRATIC_OBJECTIVE not in b.structure]
        declared = [b.name for b in formulation.blocks if b.name in undeclared and b.structure != {S.SMOOTH}]
        if declared:
            return False, (f"not '{S.CONVEX}': blocks {declared} declare neither '{S.LINEAR}' nor "
                           f"'{S.QUADRATIC_OBJECTIVE}' (e.g. its phases are decision variables, so the model is "
                           "nonconvex)")
        data, why = reduction_or_reason(formulation)
        if data is None:
            return False, f"{why}; blocks {undeclared} declare neither '{S.LINEAR}' nor '{S.QUADRATIC_OBJECTIVE}'"
        return True, ""
    data, why = reduction_or_reason(formulation)
    return data is not None, why
