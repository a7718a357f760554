"""Parametric convex QPs: compiled once, re-solved with new vectors.

A *parametric QP* is

.. math::

    \\min_x \\; \\tfrac12 x^T P x + q(\\theta)^T x
    \\quad \\text{s.t.} \\quad A x + s = b(\\theta),\\; s \\in K,

    q(\\theta) = q_0 + \\sum_k Q_k \\theta_k, \\qquad b(\\theta) = b_0 + \\sum_k B_k \\theta_k,

with ``P``, ``A`` and the cones ``K`` (the :class:`~crident.solvers.conic.Cone` kinds ``zero``,
``nonnegative`` and ``soc``) fixed, and only the vectors ``q`` and ``b`` depending, affinely, on named
parameter vectors ``theta_k``.  This is the problem a receding-horizon controller solves at every sample:
the Hessian and the constraint matrix come from the model and the horizons, the state and the reference
move only the linear term and the right-hand sides.

:func:`compile_parametric_qp` builds the problem ONCE through a backend of the registry
(:func:`crident.solvers.base.backend`; the backend's :meth:`~crident.solvers.base.Backend.compile_parametric`
hook) and returns a :class:`ParametricSolver` whose :meth:`~ParametricSolver.solve` takes the parameter
values and returns ``(x, status, info)``.  What "compiled once" means per backend, honestly:

``clarabel``
    one ``clarabel.DefaultSolver`` is built (equilibration, KKT assembly and the symbolic factorisation of
    the KKT matrix happen there); each solve calls ``DefaultSolver.update(q=..., b=...)``, which reuses that
    factorisation's structure, and then ``solve()``.  Clarabel is an interior-point method: it takes **no
    primal or dual warm start** — every solve starts from its own central initial point, so the iteration
    count does not fall when consecutive problems are close.  When Clarabel does not allow data updates
    (``is_data_update_allowed()`` is False, e.g. after presolve removed rows) the solver is rebuilt at each
    solve and ``info["rebuilt"]`` says so.  Presolve is off by default here for that reason.
``cvxpy``
    one ``cvxpy.Problem`` with ``cvxpy.Parameter`` objects for ``q`` and ``b`` (DPP form): cvxpy
    canonicalises it once and, at each solve, only maps the parameter values into the solver's data; the
    solver itself (default CLARABEL) is called afresh, again without a warm start.

Scaling.  Each solve is made scale free: with ``alpha = max(max |q(theta)|, 1e-2 max |b(theta)|)`` (1 when
that is 0) the backend solves for ``w`` with ``q / alpha`` and ``b / alpha`` and returns ``x = alpha w``
(exact: the cones are cones, and the objective is only divided by ``alpha^2``).  An interior-point method
stops on gaps that are absolute below an objective of 1 (Clarabel's relative gap divides by
``max(1, |objective|)``); without this a problem whose optimal value is small (an MPC step near its setpoint:
``|q|`` of 1e-4) stops with an ``x`` error near 1e-5, with it near 1e-12 on the tests' MPC problems.  The floor
``1e-2 max |b|`` (:attr:`ParametricSolver.scale_floor`) keeps the right-hand sides from growing without bound
as ``q`` goes to 0 (without it, and with a floor of 1e-6, Clarabel failed on some of the tests' MPC steps near a
steady state, where inactive limits become huge next to the solution; floors from 1e-4 to 1 all worked).
``info["scale"]`` is ``alpha``; ``ParametricSolver.normalize = False`` turns the scaling off.  Entries of ``q``
named by ``scale_exclude`` (:func:`compile_parametric_qp`) are left out of ``alpha`` (they are still divided by
it, so the scaling stays exact): an exact-penalty weight, orders of magnitude above the rest of ``q`` by design,
would otherwise set ``alpha`` and shrink the other entries to the solver's tolerance (the MPC's soft output limits,
:mod:`crident.control.mpc`).  :meth:`ParametricSolver.scale_of` gives ``alpha`` for parameter values.

Every solution is checked with numpy against the problem's own rows (``info["residual"]``: the largest
violation of ``A x + s = b, s in K``), and a status that is not ``"optimal"``/``"acceptable"`` is returned
as it is, with the backend's last iterate (or NaN); callers decide what to do with it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from crident.solvers.base import OK_STATUSES, backend
from crident.solvers.conic import PSD_TOL, Cone, ConicData, _hessian_psd

from crident import interrupt
from crident.errors import InputError, as_float_array

__all__ = ["ParametricQP", "ParametricSolver", "compile_parametric_qp", "PARAMETRIC_CONES"]

PARAMETRIC_CONES = ("zero", "nonnegative", "soc")
"""Cone kinds a parametric QP may use."""


def _dense_or_sparse(M: Any, shape: tuple[int, int], name: str) -> sp.csc_matrix:
    try:
        out = sp.csc_matrix(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a real matrix of shape {shape}: {exc}") from exc
    if out.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {out.shape}")
    if not np.all(np.isfinite(out.data)):
        raise InputError(f"{name} must contain only finite values")
    return out


def _vector(v: Any, size: int, name: str) -> np.ndarray:
    out = as_float_array(name, v, finite=False)
    if out.ndim > 1 or out.size != size:
        raise InputError(f"{name} must be a vector of length {size}, got shape {np.shape(v)}")
    return as_float_array(name, out.reshape(-1))


@dataclass
class ParametricQP(ConicData):
    """The data of a parametric QP (see the module notes): a :class:`~crident.solvers.conic.ConicData`
    (``q`` and ``b`` its values at zero parameters, one variable ``"x"``, no bounds, ``offset = 0``) with the
    affine parameter maps.  Built by :func:`compile_parametric_qp`.

    Attributes
    ----------
    q_params, b_params : dict of str to numpy.ndarray
        ``Q_k`` of shape ``(n, size_k)`` and ``B_k`` of shape ``(m, size_k)`` by parameter name.
    sizes : dict of str to int
        Length of every parameter vector.
    """

    q_params: dict[str, np.ndarray] = field(default_factory=dict)
    b_params: dict[str, np.ndarray] = field(default_factory=dict)
    sizes: dict[str, int] = field(default_factory=dict)

    def check_params(self, params: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The parameter values as float vectors, refused with an :class:`InputError` naming the parameter
        when one is missing, unknown, of the wrong length or not finite."""
        if not isinstance(params, Mapping):
            raise InputError(f"params must be a mapping of parameter names {sorted(self.sizes)} to vectors")
        unknown = sorted(set(params) - set(self.sizes))
        if unknown:
            raise InputError(f"unknown parameters {unknown}; this QP has {sorted(self.sizes)}")
        missing = sorted(set(self.sizes) - set(params))
        if missing:
            raise InputError(f"missing parameters {missing}; this QP needs {sorted(self.sizes)}")
        return {k: _vector(params[k], self.sizes[k], f"parameter {k!r}") for k in self.sizes}

    def vectors(self, params: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """``(q(theta), b(theta))`` for the parameter values ``params`` (checked)."""
        vals = self.check_params(params)
        q = self.q.copy()
        b = self.b.copy()
        for k, Q in self.q_params.items():
            q += Q @ vals[k]
        for k, Bk in self.b_params.items():
            b += Bk @ vals[k]
        return q, b

    def residual(self, x: np.ndarray, b: np.ndarray) -> float:
        """Largest violation of ``A x + s = b, s in K`` at ``x`` (``inf`` for a non-finite ``x``)."""
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            return float("inf")
        s = b - self.A @ x
        worst = 0.0
        for cone, sl in self.cone_slices():
            si = s[sl]
            if cone.kind == "zero":
                v = float(np.max(np.abs(si), initial=0.0))
            elif cone.kind == "nonnegative":
                v = float(max(0.0, -np.min(si, initial=0.0)))
            else:  # soc: ||s[1:]|| <= s[0]
                v = float(max(0.0, np.linalg.norm(si[1:]) - si[0]))
            worst = max(worst, v)
        return worst

    def objective_at(self, x: np.ndarray, q: np.ndarray) -> float:
        """``x'Px/2 + q'x`` for the linear term ``q = q(theta)``."""
        return float(0.5 * x @ (self.P @ x) + q @ x)


class ParametricSolver:
    """A compiled parametric QP.  Subclasses implement :meth:`_solve_vectors`.

    Attributes
    ----------
    qp : ParametricQP
        The problem data.
    backend_name : str
        The registry name of the backend that compiled it.
    compile_seconds : float
        Wall time of the compilation (s).
    """

    backend_name = "parametric"

    normalize = True
    scale_floor = 1e-2

    def __init__(self, qp: ParametricQP, options: dict[str, Any]) -> None:
        self.qp = qp
        self.options = dict(options)
        self.compile_seconds = 0.0
        self.scale_mask: np.ndarray | None = None  # entries of q that set alpha (None: all; module notes)

    def scale_of(self, params: Mapping[str, Any]) -> float:
        """The scale ``alpha`` of a solve with the parameter values ``params`` (module notes; 1 when
        :attr:`normalize` is off)."""
        return self._scale(*self.qp.vectors(params))

    def solve(self, params: Mapping[str, Any]) -> tuple[np.ndarray, str, dict[str, Any]]:
        """Solve for the parameter values ``params`` (name -> vector).

        Returns
        -------
        x : numpy.ndarray, shape (n,)
            The solution (the backend's last iterate, or NaN, when the status is not ok).
        status : str
            ``"optimal"``, ``"acceptable"``, ``"infeasible"``, ``"max_iter"`` or ``"failed"``.
        info : dict
            ``iterations``, ``seconds`` (wall time of the update and solve), ``objective``, ``residual``
            (numpy check of the rows), ``message`` (the backend's status text), ``rebuilt``, ``scale``.
        """
        q, b = self.qp.vectors(params)
        t0 = time.perf_counter()
        alpha = self._scale(q, b)
        x, status, info = self._solve_vectors(q / alpha, b / alpha)
        x = alpha * x
        info["seconds"] = time.perf_counter() - t0
        info["scale"] = alpha
        info["residual"] = self.qp.residual(x, b)
        info["objective"] = self.qp.objective_at(x, q) if np.all(np.isfinite(x)) else float("nan")
        info.setdefault("rebuilt", False)
        info["ok"] = status in OK_STATUSES
        return x, status, info

    def _scale(self, q: np.ndarray, b: np.ndarray) -> float:
        """The scale ``alpha`` of the solve (1 when :attr:`normalize` is off): ``max(max |q|, eps max |b|)``
        with ``eps =`` :attr:`scale_floor`, else 1 (see the module notes)."""
        if not self.normalize:
            return 1.0
        qs = q if self.scale_mask is None else q[self.scale_mask]
        a = max(float(np.max(np.abs(qs), initial=0.0)), self.scale_floor * float(np.max(np.abs(b), initial=0.0)))
        return a if a > 0.0 and np.isfinite(a) else 1.0

    def _solve_vectors(self, q: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, str, dict[str, Any]]:
        raise NotImplementedError  # pragma: no cover - interface


def compile_parametric_qp(
    P: Any,
    q: Any,
    A: Any,
    b: Any,
    cones: list[Cone],
    *,
    q_params: Mapping[str, Any] | None = None,
    b_params: Mapping[str, Any] | None = None,
    solver: str = "clarabel",
    options: Mapping[str, Any] | None = None,
    scale_exclude: Any = (),
) -> ParametricSolver:
    """Build a parametric QP once through the backend ``solver`` of the registry.

    Parameters
    ----------
    P : array_like or sparse, shape (n, n)
        Symmetric positive semidefinite Hessian (the full matrix; backends take what they need).
    q : array_like, shape (n,)
        Linear term at zero parameters.
    A : array_like or sparse, shape (m, n)
        Constraint matrix, rows in the order of ``cones`` (``m`` may be 0).
    b : array_like, shape (m,)
        Right-hand side at zero parameters.
    cones : list of Cone
        Row blocks; kinds ``zero``, ``nonnegative``, ``soc``; their rows must add up to ``m``.
    q_params, b_params : mapping of str to array_like, optional
        ``Q_k`` (``(n, size_k)``) and ``B_k`` (``(m, size_k)``): ``q(theta) = q + sum Q_k theta_k``,
        ``b(theta) = b + sum B_k theta_k``.  A name may appear in both (same ``size_k``).
    solver : str
        Registry name of the backend (``"clarabel"`` default, ``"cvxpy"``).
    options : mapping, optional
        Backend options, as for :func:`crident.solvers.solve` with that backend.
    scale_exclude : sequence of int, optional
        Indices of ``q`` that do not set the solve's scale ``alpha`` (module notes), e.g. a penalty weight.

    Returns
    -------
    ParametricSolver

    Raises
    ------
    InputError
        On shapes that do not fit, non-finite data, a non-symmetric ``P``, an unsupported cone kind, or
        a backend without parametric solves (a :class:`~crident.solvers.base.SolverError`).
    """
    qv = np.asarray(q, dtype=float).reshape(-1)
    n = qv.size
    if n < 1:
        raise InputError("q must have at least one entry (n >= 1 variables)")
    qv = _vector(qv, n, "q")
    bv = np.asarray(b, dtype=float).reshape(-1)
    m = bv.size
    bv = _vector(bv, m, "b") if m else bv
    Pm = _dense_or_sparse(P, (n, n), "P")
    if Pm.nnz:
        scale = max(1.0, float(abs(Pm).max()))
        if abs(Pm - Pm.T).max() > 1e-12 * scale:
            raise InputError("P must be symmetric")
        psd, detail, _how = _hessian_psd(Pm, PSD_TOL * scale)  # the conic reduction's convexity test
        if not psd:
            raise InputError(f"P must be positive semidefinite (a convex QP): {detail}")
    Am = _dense_or_sparse(A, (m, n), "A") if m else sp.csc_matrix((0, n))
    cones = list(cones)
    for c in cones:
        if not isinstance(c, Cone) or c.kind not in PARAMETRIC_CONES:
            raise InputError(f"cones must be Cone objects of kinds {PARAMETRIC_CONES}, got {c!r}")
    if sum(c.rows for c in cones) != m:
        raise InputError(f"the cones take {sum(c.rows for c in cones)} rows but A and b have {m}")
    sizes: dict[str, int] = {}
    qp_: dict[str, np.ndarray] = {}
    bp_: dict[str, np.ndarray] = {}
    for label, src, rows, dst in (("q_params", q_params, n, qp_), ("b_params", b_params, m, bp_)):
        for k, M in (src or {}).items():
            if not isinstance(k, str) or not k:
                raise InputError(f"{label} keys must be non-empty strings, got {k!r}")
            arr = as_float_array(f"{label}[{k!r}]", M, column=True, finite=False)
            if arr.ndim != 2 or arr.shape[0] != rows:
                raise InputError(f"{label}[{k!r}] must have {rows} rows, got shape {np.shape(M)}")
            arr = as_float_array(f"{label}[{k!r}]", arr)
            if k in sizes and sizes[k] != arr.shape[1]:
                raise InputError(f"parameter {k!r} has {sizes[k]} columns in q_params but {arr.shape[1]} in b_params")
            sizes[k] = arr.shape[1]
            dst[k] = arr
    problem = ParametricQP(P=Pm, q=qv, offset=0.0, A=Am, b=bv, cones=cones, layout=[("x", 0, n)],
                           lbx=np.full(n, -np.inf), ubx=np.full(n, np.inf), q_params=qp_, b_params=bp_, sizes=sizes)
    excl = np.asarray(scale_exclude, dtype=float).reshape(-1)
    if excl.size and (not np.all(excl == np.round(excl)) or np.any(excl < 0) or np.any(excl >= n)):
        raise InputError(f"scale_exclude must hold indices of q in [0, {n}), got {np.asarray(scale_exclude).tolist()}")
    be = backend(solver)
    t0 = time.perf_counter()
    compiled = be.compile_parametric(problem, dict(options or {}))
    compiled.compile_seconds = time.perf_counter() - t0
    if excl.size:
        mask = np.ones(n, dtype=bool)
        mask[excl.astype(int)] = False
        compiled.scale_mask = mask
    return compiled


class ClarabelParametric(ParametricSolver):
    """Clarabel: one ``DefaultSolver``, updated in place with ``update(q=..., b=...)`` (see the module
    notes; no warm start exists for Clarabel's interior-point iterations)."""

    backend_name = "clarabel"

    def __init__(self, qp: ParametricQP, options: dict[str, Any]) -> None:
        super().__init__(qp, options)
        from crident.solvers.clarabel_backend import clarabel_settings

        self._settings = clarabel_settings({"presolve_enable": False, **self.options})
        self._P = sp.triu(qp.P, format="csc")
        self._A = qp.A.tocsc()
        self._solver = self._build(qp.q, qp.b)
        self.update_allowed = bool(self._solver.is_data_update_allowed())

    def _build(self, q: np.ndarray, b: np.ndarray) -> Any:
        import clarabel
        from crident.solvers.clarabel_backend import clarabel_cones

        cones = clarabel_cones(self.qp)
        try:
            solver = clarabel.DefaultSolver(self._P, q, self._A, b, cones, self._settings)
        except Exception as exc:  # Clarabel checks its settings' values here
            if "settings" in str(exc).lower():
                raise InputError(f"Clarabel refused the settings {sorted(self.options)}: {exc}") from exc
            raise
        solver.set_termination_callback(interrupt.stop_requested)  # polled once per iteration
        return solver

    def _solve_vectors(self, q: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, str, dict[str, Any]]:
        from crident.solvers.clarabel_backend import CLARABEL_STATUS

        rebuilt = not self.update_allowed
        if rebuilt:
            self._solver = self._build(q, b)
        else:
            self._solver.update(q=q, b=b)
        with interrupt.deferred("clarabel parametric solve"):
            sol = self._solver.solve()
        st = str(sol.status)
        interrupt.after_solve(st, "clarabel parametric solve")
        status = CLARABEL_STATUS.get(st, "failed")
        x = np.asarray(sol.x, dtype=float).reshape(-1)
        if x.size != self.qp.n or not np.all(np.isfinite(x)):
            x = np.full(self.qp.n, np.nan)
        return x, status, {"iterations": int(sol.iterations), "message": f"Clarabel status {st}",
                           "backend_status": st, "solve_time": float(sol.solve_time), "rebuilt": rebuilt}


class CvxpyParametric(ParametricSolver):
    """cvxpy: one DPP ``Problem`` with ``Parameter`` objects for ``q`` and ``b``; each solve sets their
    values and calls the solver (option ``solver``, default CLARABEL) again."""

    backend_name = "cvxpy"

    def __init__(self, qp: ParametricQP, options: dict[str, Any], solver: str, verbose: bool,
                 settings: dict[str, Any]) -> None:
        super().__init__(qp, options)
        import cvxpy as cp

        self._solver_name, self._verbose, self._settings = solver, verbose, settings
        n, m = qp.n, qp.m
        x = cp.Variable(n, name="x")
        qpar = cp.Parameter(n, name="q")
        obj = qpar @ x
        if qp.P.nnz:
            obj = obj + 0.5 * cp.quad_form(x, qp.P, assume_PSD=True)
        cons: list[Any] = []
        bpar = None
        if m:
            bpar = cp.Parameter(m, name="b")
            A = qp.A.tocsr()
            for cone, sl in qp.cone_slices():
                rows = A[sl]
                if cone.kind == "zero":
                    cons.append(rows @ x == bpar[sl])
                elif cone.kind == "nonnegative":
                    cons.append(rows @ x <= bpar[sl])
                else:
                    s = bpar[sl] - rows @ x
                    cons.append(s[0] >= 0 if cone.dim == 1 else cp.SOC(s[0], s[1:]))
        if not cons:
            cons.append(cp.Constant(0.0) <= 1.0)
        self._x, self._q, self._b = x, qpar, bpar
        self._problem = cp.Problem(cp.Minimize(obj), cons)
        if not self._problem.is_dpp():  # pragma: no cover - the construction above is DPP
            raise InputError("the parametric cvxpy problem is not DPP")

    def _solve_vectors(self, q: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, str, dict[str, Any]]:
        import cvxpy as cp
        from crident.solvers.cvxpy_backend import CVXPY_STATUS, _solve_interruptibly

        self._q.value = q
        if self._b is not None:
            self._b.value = b
        try:
            _solve_interruptibly(self._problem, self._solver_name, self._verbose, self._settings)
            st, detail = str(self._problem.status), ""
        except cp.error.SolverError as exc:
            st, detail = "solver_error", f": {exc}"
        status = CVXPY_STATUS.get(st, "failed")
        val = self._x.value
        x = np.full(self.qp.n, np.nan) if val is None else np.asarray(val, dtype=float).reshape(-1)
        if not np.all(np.isfinite(x)):
            x = np.full(self.qp.n, np.nan)
        stats = getattr(self._problem, "solver_stats", None)
        iters = getattr(stats, "num_iters", None) if stats is not None else None
        return x, status, {"iterations": int(iters) if iters is not None else 0, "backend_status": st,
                           "message": f"cvxpy {self._solver_name} status {st}{detail}"}
