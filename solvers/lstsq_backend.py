"""The ``lstsq`` backend: unconstrained convex quadratic models in closed form (numpy QR/SVD).

A model is accepted when its structure is an unconstrained quadratic objective: the terms
``quadratic-objective`` and the derived ``convex``, none of ``limits``, ``min-max``, ``cone:soc`` or
``cone:psd``, and, in the built model, no constraint family and no finite variable bound (a lifted
signal's defining equalities count as constraints).  The reason of a refusal names the missing or
offending term.

Three closed forms, chosen by the structure:

* the model is an explicit residual (:func:`crident.formulations.residual.explicit_residual`: the objective
  block declares ``least-squares`` and ``linear-residual`` and holds ``r = A x - b`` as constant matrices):
  no graph is built.  Every distinct diagonal block ``A_k`` of ``A`` (parts that share a matrix are solved
  together, one column of targets each) is reduced by one Householder QR of ``[A_k | B_k]`` (numpy
  ``qr(mode="r")``, ``Q`` never formed), and ``min ||R11 x - R12||`` by the SVD of the small ``R11``, whose
  singular values are those of ``A_k``: the condition number is that of ``A``, not its square;
* the objective block declares ``least-squares`` only (a residual signal ``r(x) = J x + r0`` named by its
  ``residual`` attribute, objective ``||r||^2``): ``J`` and ``r0`` are read off the CasADi graph
  (exact, constant) and ``min ||J x + r0||`` is solved by ``numpy.linalg.lstsq`` (an SVD of ``J``);
* otherwise the conic reduction's ``min q'x + x'Px/2`` is solved from ``P x = -q`` by ``lstsq``.

The rank rule is numpy ``lstsq``'s on the whole matrix in every form: singular values at most ``rcond``
times the largest one (over all blocks) count as zero, ``rcond`` by default machine precision times the
larger dimension of ``A``.  A rank-deficient ``A``, ``J`` (or ``P``) does not determine ``x``: the solve
reports status ``"failed"`` with the rank in its message (the values are the minimum-norm solution), never a
normal result, unless the option ``minimum_norm=True`` asks for that minimiser (status ``"acceptable"``;
e.g. an over-parameterised ARX model on noise-free data, whose minimisers all share one transfer function).
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.algebra import CasadiOps
from crident.formulations.core import Formulation
from crident.formulations.residual import LinearResidual, explicit_residual
from crident.solvers.base import Backend, RawSolution
from crident.solvers.cache import compiled

from crident.errors import InputError, require_bool

__all__ = ["LstsqBackend", "least_squares_data", "solve_linear_residual"]

FORBIDDEN = (S.LIMITS, S.MINMAX, S.CONIC_SOC, S.CONIC_PSD)
"""Structure terms that make a model constrained (or not a plain quadratic)."""

OPTIONS = {"rcond": float, "minimum_norm": bool}
"""Options: ``rcond`` (relative singular-value cut-off of ``lstsq``; default numpy's ``rcond=None``, machine
precision times the larger dimension) and ``minimum_norm`` (default False: a rank-deficient problem is
reported as ``"failed"``; True: its minimum-norm minimiser is returned with status ``"acceptable"``, a true
minimiser of the objective, one of many, with the rank in the message)."""


def least_squares_data(formulation: Formulation) -> dict[str, Any]:
    """The closed-form data of an accepted model (cached on its fingerprint).

    Returns
    -------
    dict
        ``{"kind": "residual", "J": (M, n), "r0": (M,)}`` for a ``least-squares`` objective, else
        ``{"kind": "quadratic", "P": (n, n), "q": (n,)}``; with ``"layout"`` (name, start, size) of the
        flat variable vector.
    """

    def build() -> dict[str, Any]:
        import casadi as ca

        ctx = formulation.build(CasadiOps("MX"))  # MX: a constant matrix product stays one node
        names = list(ctx.variables)
        sizes = [ctx.variables[k].size for k in names]
        starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        layout = [(k, int(a), int(s)) for k, a, s in zip(names, starts[:-1], sizes, strict=True)]
        x = ca.vertcat(*[ctx.var_expr[k] for k in names])
        n = int(starts[-1])
        obj = next((b for b in formulation.blocks if b.name == ctx.objective_block), None)
        residual = getattr(obj, "residual", None) if obj is not None and S.LEAST_SQUARES in obj.structure else None
        if residual is not None:
            r = ca.vec(ctx.signals[residual])
            J = ca.jacobian(r, x)
            if ca.depends_on(J, x):
                raise InputError(f"the residual {residual!r} of block {obj.name!r} is not affine in the decision "
                                 f"variables, so the block is not '{S.LEAST_SQUARES}'")
            Jd, r0 = ca.Function("residual_data", [x], [J, r])(np.zeros(n))
            return {"kind": "residual", "J": np.asarray(Jd.full(), dtype=float),
                    "r0": np.asarray(r0.full(), dtype=float).reshape(-1), "layout": layout, "n": n}
        from crident.solvers.conic import conic_reduction

        data = conic_reduction(formulation)
        return {"kind": "quadratic", "P": data.P.toarray(), "q": np.asarray(data.q, dtype=float), "layout": layout,
                "n": n}

    return compiled(formulation, "lstsq", None, build)[0]


@functools.lru_cache(maxsize=64)
def _strictly_lower(rows: int, cols: int) -> np.ndarray:
    """Boolean mask of the entries below the diagonal of a ``rows x cols`` matrix (read-only, cached)."""
    mask = np.tri(rows, cols, -1, dtype=bool)
    mask.setflags(write=False)
    return mask


def solve_linear_residual(data: LinearResidual, rcond: float | None = None) -> tuple[np.ndarray, int, np.ndarray]:
    """``min ||A x - b||`` of an explicit residual, block by block (see the module notes).

    Parameters
    ----------
    data : LinearResidual
        The residual ``r = A x - b``.
    rcond : float, optional
        Relative cut-off of the singular values (numpy ``lstsq``'s meaning, on the whole ``A``); default
        machine precision times ``max(rows, size)``.

    Returns
    -------
    x : numpy.ndarray, shape (size,)
        The minimiser (the minimum-norm one when ``A`` is rank deficient).
    rank : int
        Numerical rank of ``A``.
    sv : numpy.ndarray
        Singular values of ``A`` (of every distinct block, once per part), largest first; fewer than ``size``
        when a block has fewer rows than columns.
    """
    groups: dict[int, tuple[np.ndarray, list[int]]] = {}
    for k, part in enumerate(data.parts):
        if part.stop > part.start:
            groups.setdefault(id(part.A), (part.A, []))[1].append(k)
    from scipy.linalg import lapack

    factors = []
    for A, ks in groups.values():
        rows, ncol = A.shape
        if rows == 0:  # no equations: nothing determined (the minimum-norm values are zeros)
            factors.append((ks, np.zeros((0, 0)), np.zeros(0), np.zeros((0, ncol)), np.zeros((0, len(ks)))))
            continue
        M = np.empty((rows, ncol + len(ks)), order="F")  # [A | B] in LAPACK's order: one copy
        M[:, :ncol] = A
        for j, k in enumerate(ks):
            M[:, ncol + j] = data.parts[k].b
        qr, _tau, _work, info = lapack.dgeqrf(M, overwrite_a=True)  # Householder QR; Q is never formed
        if info != 0:  # pragma: no cover - LAPACK refuses only malformed arguments
            raise RuntimeError(f"LAPACK dgeqrf failed with info {info}")
        r = min(rows, ncol)
        R11 = qr[:r, :ncol].copy()
        R11[_strictly_lower(r, ncol)] = 0.0  # the Householder vectors below the diagonal
        U, s, Vt = np.linalg.svd(R11, full_matrices=False)
        factors.append((ks, U, s, Vt, qr[:r, ncol:]))  # R12: rows i < r <= ncol <= column j, all above the diagonal
    if len(factors) == 1:  # one matrix (shared by every part): its singular values, each once per part
        sv = np.repeat(factors[0][2], len(factors[0][0]))
    else:
        sv = np.sort(np.concatenate([np.repeat(s, len(ks)) for ks, _, s, _, _ in factors]))[::-1] \
            if factors else np.zeros(0)
    cut = (np.finfo(float).eps * max(data.rows, data.size) if rcond is None else float(rcond)) * \
        (float(sv[0]) if sv.size else 0.0)
    x = np.zeros(data.size)
    rank = 0
    for ks, U, s, Vt, R12 in factors:
        keep = s > cut
        rank += int(np.count_nonzero(keep)) * len(ks)
        X = Vt[keep].T @ ((U[:, keep].T @ R12) / s[keep][:, None])
        for j, k in enumerate(ks):
            part = data.parts[k]
            x[part.start:part.stop] = X[:, j]
    return x, rank, sv


class LstsqBackend(Backend):
    """Closed-form solution of unconstrained convex quadratic models (see the module notes).

    Options: ``rcond`` (float, ``>= 0``), the relative cut-off below which singular values count as zero.
    """

    name = "lstsq"
    accepts_text = ("unconstrained quadratic objectives (structure 'quadratic-objective' and 'convex', no "
                    "'limits', 'min-max' or cones, no constraint family, no finite variable bound), e.g. the "
                    "LeastSquares block of an ARX estimation")
    requires = ("numpy", "casadi")
    native_solves = False  # numpy factorisations of the model's size (the graph path builds once, cached)
    takes_starts = False  # the closed form ignores x0

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        st = formulation.structure
        for term in (S.QUADRATIC_OBJECTIVE, S.CONVEX):
            if term not in st:
                return False, f"the model is not '{term}' ({S.describe(term)})"
        bad = [t for t in FORBIDDEN if t in st]
        if bad:
            return False, (f"the model has the term '{bad[0]}' ({S.describe(bad[0])}): the closed form takes no "
                           "constraints")
        summary = formulation.summary()  # the memoised numpy build
        families = summary.constraint_families
        if families:
            fams = [name for name, _kind, _rows in families]
            kinds = sorted({kind for _name, kind, _rows in families})
            term = S.CONIC_ZERO if kinds == ["eq"] else S.CONIC_NONNEGATIVE
            return False, (f"the model has constraint families {fams[:5]} (term '{term}': {S.describe(term)}; a "
                           "lifted signal adds equalities, build with lift=False): the closed form takes none")
        specs = summary.variables
        bounded = [k for k, v in specs.items() if np.any(np.isfinite(v.lb)) or np.any(np.isfinite(v.ub))]
        if bounded:
            return False, (f"variables {bounded[:5]} have finite bounds ('{S.LIMITS}': {S.describe(S.LIMITS)}): the "
                           "closed form takes none")
        return True, ""

    def check_options(self, options: dict[str, Any]) -> None:
        unknown = sorted(k for k in options if k not in OPTIONS)
        if unknown:
            raise InputError(f"unknown lstsq options {unknown}; lstsq takes {sorted(OPTIONS)}")
        if "minimum_norm" in options:
            require_bool("lstsq option 'minimum_norm'", options["minimum_norm"])
        if "rcond" in options:
            v = options["rcond"]
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not v >= 0:
                raise InputError(f"lstsq option 'rcond' must be a number >= 0, got {v!r}")

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray], options: dict[str, Any]) -> RawSolution:
        rcond = options.get("rcond")
        explicit = explicit_residual(formulation)
        if explicit is not None:  # the block holds A and b: no graph, no cache entry
            t0 = time.perf_counter()
            x, rank, sv = solve_linear_residual(explicit, rcond)
            return self._raw(x, rank, sv, explicit.size, [(explicit.variable, 0, explicit.size)], "residual Jacobian",
                             "explicit-residual", options, t0, 0.0)
        t_c = time.perf_counter()
        data = least_squares_data(formulation)
        t0 = time.perf_counter()
        if data["kind"] == "residual":
            J, r0 = data["J"], data["r0"]
            x, _res, rank, sv = np.linalg.lstsq(J, -r0, rcond=rcond)
            what = "residual Jacobian"
        else:
            x, _res, rank, sv = np.linalg.lstsq(data["P"], -data["q"], rcond=rcond)
            what = "Hessian"
        return self._raw(x, rank, sv, data["n"], data["layout"], what, data["kind"], options, t0, t0 - t_c)

    @staticmethod
    def _raw(x: np.ndarray, rank: int, sv: np.ndarray, n: int, layout: list[tuple[str, int, int]], what: str,
             kind: str, options: dict[str, Any], t0: float, compile_seconds: float) -> RawSolution:
        cond = float(sv[0] / sv[-1]) if sv.size >= n and sv.size and sv[-1] > 0 else float("inf")
        if rank < n:
            status = "acceptable" if options.get("minimum_norm", False) else "failed"
            message = (f"rank-deficient {what}: rank {rank} of {n} variables (the data do not determine them; "
                       "values: the minimum-norm solution)")
        else:
            status = "optimal"
            how = "the block's matrices, QR and SVD" if kind == "explicit-residual" else "numpy lstsq"
            message = f"closed form ({what}, {how}), condition number {cond:.3g}"
        values = {name: x[a:a + s].copy() for name, a, s in layout}
        return RawSolution(values=values, status=status, iterations=1, seconds=time.perf_counter() - t0,
                           message=message, stats={"rank": int(rank), "condition_number": cond, "kind": kind},
                           compile_seconds=compile_seconds)
