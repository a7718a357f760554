"""A small algebra in which every constraint block is written once.

A block builds its part of a model through a :class:`Context`, which hands out decision variables,
keeps named signals (arrays of shape ``(N, channels)``) and collects constraints and the objective.
The context delegates the few operations blocks need to an *ops* realisation:

``NumpyOps``
    plain ``numpy`` arrays: evaluation at a point, initial points and the verification of a solution
    against the model's own constraints;
``CasadiOps``
    CasADi ``MX`` expressions: the expression graph handed to Ipopt (exact derivatives), and the
    source of the linear structure read off for Clarabel;
``PyomoOps``
    ``numpy`` object arrays of Pyomo expressions inside one Pyomo ``Block`` per constraint block.

Operations on signals use ordinary arithmetic (``+ - *`` and ``@`` with constant matrices), which all
three realisations support; the functions below (``cos``, ``sqrt``, ``roll``, ``hstack`` ...) cover the
rest.  A block that sticks to these works with every backend.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class VariableSpec:
    """A decision-variable vector: name, size, bounds and initialiser."""

    name: str
    size: int
    lb: np.ndarray
    ub: np.ndarray
    init: Callable[[np.random.Generator, Context], np.ndarray] | np.ndarray | None
    block: str


@dataclass
class ConstraintSpec:
    """A named constraint family.

    ``kind='le'``: ``lhs <= bound``; ``kind='eq'``: ``lhs == bound``; ``kind='soc'``: the second-order
    cone ``||lhs[1:]||_2 <= lhs[0]`` (``bound`` zeros); ``kind='psd'``: ``lhs`` is ``vec(M)`` of a
    symmetric ``dim x dim`` matrix (column-major) and ``M`` is positive semidefinite (``bound`` zeros).
    ``lhs`` is the backend's expression, flattened to a vector of ``size`` entries; ``bound`` is the
    numeric right-hand side (same size).
    """

    name: str
    block: str
    kind: str
    lhs: Any
    bound: np.ndarray
    size: int
    dim: int = 0

    @property
    def conic(self) -> bool:
        """True for second-order cone and PSD families (which NLP backends cannot take)."""
        return self.kind in ("soc", "psd")


@dataclass
class SignalInfo:
    """What is known of a signal without solving: channel names and, for signals of fixed power, the
    rms per channel (a constant of the model)."""

    channels: list[str]
    rms: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)


class Ops:
    """Operations a block may use beyond arithmetic; realised per backend."""

    name = "abstract"
    order = "C"  # entry order of flatten(): "C" row-major, "F" column-major

    def cos(self, x: Any) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def sin(self, x: Any) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def sqrt(self, x: Any) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def hstack(self, cols: Sequence[Any]) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def vstack(self, rows: Sequence[Any]) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def column(self, x: Any, j: int) -> Any:
        """Column ``j`` of a 2-D array, as a column (shape ``(N, 1)``)."""
        return x[:, j : j + 1]

    def rows(self, x: Any, idx: np.ndarray) -> Any:
        """Rows ``idx`` of a 2-D array."""
        return x[np.asarray(idx, dtype=int), :]

    def roll(self, x: Any, shift: int) -> Any:
        """Periodic shift of the rows: ``out[k] = x[k - shift]`` (as ``numpy.roll`` along axis 0)."""
        n = self.nrows(x)
        idx = (np.arange(n) - shift) % n
        return self.rows(x, idx)

    def nrows(self, x: Any) -> int:
        return int(x.shape[0])

    def ncols(self, x: Any) -> int:
        return int(x.shape[1])

    def sum_rows(self, x: Any) -> Any:  # pragma: no cover - interface
        """Sum over the rows: shape ``(1, ncols)``."""
        raise NotImplementedError

    def flatten(self, x: Any) -> Any:  # pragma: no cover - interface
        """All entries as one vector, row-major order for numpy-like, column-major for CasADi; only
        used for constraint families, whose entry order is the backend's own."""
        raise NotImplementedError

    def matmul(self, M: np.ndarray, x: Any) -> Any:
        """Constant matrix times expression."""
        return M @ x


class NumpyOps(Ops):
    """Realisation on ``numpy`` arrays (evaluation and verification)."""

    name = "numpy"

    def cos(self, x: Any) -> Any:
        return np.cos(x)

    def sin(self, x: Any) -> Any:
        return np.sin(x)

    def sqrt(self, x: Any) -> Any:
        return np.sqrt(x)

    def hstack(self, cols: Sequence[Any]) -> Any:
        return np.hstack([np.asarray(c).reshape(np.shape(c)[0], -1) for c in cols])

    def vstack(self, rows: Sequence[Any]) -> Any:
        return np.vstack(rows)

    def sum_rows(self, x: Any) -> Any:
        return np.sum(x, axis=0, keepdims=True)

    def flatten(self, x: Any) -> Any:
        return np.asarray(x, dtype=float).reshape(-1)


class CasadiOps(Ops):
    """Realisation on CasADi ``MX`` (or ``SX``) expressions."""

    name = "casadi"
    order = "F"

    def __init__(self, symbolic: str = "MX") -> None:
        import casadi as ca

        self.ca = ca
        self.sym = getattr(ca, symbolic)

    def cos(self, x: Any) -> Any:
        return self.ca.cos(x)

    def sin(self, x: Any) -> Any:
        return self.ca.sin(x)

    def sqrt(self, x: Any) -> Any:
        return self.ca.sqrt(x)

    def hstack(self, cols: Sequence[Any]) -> Any:
        return self.ca.horzcat(*cols)

    def vstack(self, rows: Sequence[Any]) -> Any:
        return self.ca.vertcat(*rows)

    def rows(self, x: Any, idx: np.ndarray) -> Any:
        idx = [int(i) for i in np.asarray(idx, dtype=int)]
        return x[idx, :]

    def roll(self, x: Any, shift: int) -> Any:
        n = self.nrows(x)
        s = shift % n
        if s == 0:
            return x
        return self.ca.vertcat(x[n - s :, :], x[: n - s, :])

    def nrows(self, x: Any) -> int:
        return int(x.shape[0])

    def ncols(self, x: Any) -> int:
        return int(x.shape[1])

    def sum_rows(self, x: Any) -> Any:
        return self.ca.sum1(x)

    def flatten(self, x: Any) -> Any:
        return self.ca.vec(x)

    def matmul(self, M: np.ndarray, x: Any) -> Any:
        import scipy.sparse as sp

        if sp.issparse(M):
            M = M.tocsc()
            Mc = self.ca.DM(self.ca.Sparsity(M.shape[0], M.shape[1], M.indptr, M.indices), M.data)
        else:
            Mc = self.ca.DM(np.asarray(M, dtype=float))
        return self.ca.mtimes(Mc, x)


class PyomoOps(Ops):
    """Realisation on ``numpy`` object arrays of Pyomo expressions."""

    name = "pyomo"

    def __init__(self) -> None:
        import pyomo.environ as pyo

        self.pyo = pyo
        self._cos = np.frompyfunc(pyo.cos, 1, 1)
        self._sin = np.frompyfunc(pyo.sin, 1, 1)
        self._sqrt = np.frompyfunc(pyo.sqrt, 1, 1)

    def cos(self, x: Any) -> Any:
        return self._cos(x)

    def sin(self, x: Any) -> Any:
        return self._sin(x)

    def sqrt(self, x: Any) -> Any:
        return self._sqrt(x)

    def hstack(self, cols: Sequence[Any]) -> Any:
        return np.hstack([np.asarray(c, dtype=object).reshape(np.shape(c)[0], -1) for c in cols])

    def vstack(self, rows: Sequence[Any]) -> Any:
        return np.vstack(rows)

    def sum_rows(self, x: Any) -> Any:
        x = np.asarray(x, dtype=object)
        return np.array([[self.pyo.quicksum(x[:, j].tolist()) for j in range(x.shape[1])]], dtype=object)

    def flatten(self, x: Any) -> Any:
        return np.asarray(x, dtype=object).reshape(-1)

    def matmul(self, M: np.ndarray, x: Any) -> Any:
        import scipy.sparse as sp

        x = np.asarray(x, dtype=object)
        M = sp.csr_matrix(M)
        out = np.empty((M.shape[0], x.shape[1]), dtype=object)
        for j in range(x.shape[1]):
            col = x[:, j]
            for i in range(M.shape[0]):
                lo, hi = M.indptr[i], M.indptr[i + 1]
                terms = [float(M.data[k]) * col[M.indices[k]] for k in range(lo, hi)]
                out[i, j] = self.pyo.quicksum(terms, linear=None) if terms else 0.0
        return out


# --------------------------------------------------------------------------------------------------
# Variable and constraint declaration per realisation.  Kept beside the arithmetic so that adding a
# backend means adding one class here, not touching the blocks.


def _declare_numpy(ctx: Context, spec: VariableSpec) -> Any:
    if ctx.values is not None and spec.name in ctx.values:
        v = np.asarray(ctx.values[spec.name], dtype=float).reshape(-1)
        if v.shape != (spec.size,):
            raise ValueError(f"value of variable {spec.name!r} must have {spec.size} entries, got {v.shape}")
    else:
        if ctx.rng is None:
            raise ValueError(f"no value given for variable {spec.name!r}")
        init = spec.init
        if callable(init):
            v = np.asarray(init(ctx.rng, ctx), dtype=float).reshape(-1)
        elif init is None:
            lo = np.where(np.isfinite(spec.lb), spec.lb, np.nan)
            hi = np.where(np.isfinite(spec.ub), spec.ub, np.nan)
            v = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), np.where(np.isfinite(lo), lo, 0))
            v = np.where(np.isnan(v), np.where(np.isfinite(hi), hi, 0.0), v)
        else:
            v = np.broadcast_to(np.asarray(init, dtype=float), (spec.size,)).copy()
        v = np.clip(v, spec.lb, spec.ub)
        if ctx.values is not None:
            ctx.values[spec.name] = v
    return v.reshape(-1, 1)


NumpyOps.declare_variable = staticmethod(_declare_numpy)  # type: ignore[attr-defined]


def _declare_casadi(ctx: Context, spec: VariableSpec) -> Any:
    ops: CasadiOps = ctx.ops  # type: ignore[assignment]
    return ops.sym.sym(spec.name, spec.size, 1)


CasadiOps.declare_variable = staticmethod(_declare_casadi)  # type: ignore[attr-defined]


def _declare_pyomo(ctx: Context, spec: VariableSpec) -> Any:
    pyo = ctx.ops.pyo  # type: ignore[attr-defined]
    blk = ctx.backend["blocks"][spec.block]
    local = spec.name.split(".", 1)[-1]
    lb = [None if not np.isfinite(b) else float(b) for b in spec.lb]
    ub = [None if not np.isfinite(b) else float(b) for b in spec.ub]
    start = np.clip(0.0, spec.lb, spec.ub)
    var = pyo.Var(range(spec.size), bounds=lambda m, i: (lb[i], ub[i]), initialize=lambda m, i: float(start[i]))
    blk.add_component(local, var)
    return np.array([[var[i]] for i in range(spec.size)], dtype=object)


PyomoOps.declare_variable = staticmethod(_declare_pyomo)  # type: ignore[attr-defined]


@dataclass
class VariableVector:
    """The flat decision vector of a built model: where each named variable sits, and its bounds.

    Backends that hand a single vector to a solver (Ipopt, Clarabel, SLSQP) use :meth:`pack` and
    :meth:`unpack` to move between it and the values by name.
    """

    layout: list[tuple[str, int, int]]  # (name, start, size) in declaration order
    lbx: np.ndarray
    ubx: np.ndarray
    exprs: list[Any]

    @classmethod
    def of(cls, ctx: Context) -> VariableVector:
        layout, lbx, ubx, exprs = [], [], [], []
        pos = 0
        for name, spec in ctx.variables.items():
            layout.append((name, pos, spec.size))
            pos += spec.size
            lbx.append(spec.lb)
            ubx.append(spec.ub)
            exprs.append(ctx.var_expr[name])
        return cls(layout, np.concatenate(lbx) if lbx else np.zeros(0),
                   np.concatenate(ubx) if ubx else np.zeros(0), exprs)

    @property
    def size(self) -> int:
        return int(self.lbx.size)

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        x = np.zeros(self.size)
        for name, a, n in self.layout:
            x[a : a + n] = np.asarray(values[name], dtype=float).reshape(-1)
        return x

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        x = np.asarray(x, dtype=float).reshape(-1)
        return {name: x[a : a + n].copy() for name, a, n in self.layout}


def constraint_bounds(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """``(lbg, ubg)`` of the stacked constraint families: ``-inf <= lhs <= ub`` or ``lhs == value``."""
    if not ctx.constraints:
        return np.zeros(0), np.zeros(0)
    conic = [c.name for c in ctx.constraints if c.conic]
    if conic:
        raise ValueError(f"constraint families {conic} are cones (soc/psd): they have no NLP bounds; use a conic "
                         "backend (clarabel, cvxpy)")
    lbg = np.concatenate([np.full(c.size, -np.inf) if c.kind == "le" else c.bound for c in ctx.constraints])
    ubg = np.concatenate([c.bound for c in ctx.constraints])
    return lbg, ubg


class Context:
    """What a block sees while it builds: variables, signals, constraints and the objective.

    Parameters
    ----------
    ops : Ops
        The realisation (numpy, CasADi, Pyomo).
    values : dict, optional
        ``numpy`` realisation only: values of the variables by name; missing ones are initialised
        (with ``rng``) and stored back.
    rng : numpy.random.Generator, optional
        Random source for initialisers.
    backend : dict, optional
        Backend-specific state (the Pyomo model and its blocks, ...).
    """

    def __init__(
        self,
        ops: Ops,
        values: dict[str, np.ndarray] | None = None,
        rng: np.random.Generator | None = None,
        backend: dict[str, Any] | None = None,
    ) -> None:
        self.ops = ops
        self.values = values
        self.rng = rng
        self.backend = backend if backend is not None else {}
        self.variables: dict[str, VariableSpec] = {}
        self.var_expr: dict[str, Any] = {}
        self.signals: dict[str, Any] = {}
        self.signal_info: dict[str, SignalInfo] = {}
        self.constraints: list[ConstraintSpec] = []
        self.objective: Any = None
        self.objective_block: str | None = None
        self.data: dict[Any, Any] = {}
        self.block = ""
        self.lift_signals = False
        self.lifted: set[str] = set()

    @property
    def numeric(self) -> bool:
        """True when expressions are plain numbers (numpy realisation)."""
        return isinstance(self.ops, NumpyOps)

    def begin_block(self, name: str) -> None:
        """Start the part of the model that belongs to block ``name``."""
        self.block = name
        hook = getattr(self.ops, "begin_block", None)
        if hook is not None:
            hook(self, name)

    def variable(
        self,
        name: str,
        size: int,
        lb: float | np.ndarray = -np.inf,
        ub: float | np.ndarray = np.inf,
        init: Callable[[np.random.Generator, Context], np.ndarray] | np.ndarray | float | None = None,
    ) -> Any:
        """Declare a decision-variable vector of the current block; returns a column ``(size, 1)``."""
        full = f"{self.block}.{name}" if self.block else name
        if full in self.variables:
            raise ValueError(f"variable {full!r} declared twice: block names must be unique")
        lbv = np.broadcast_to(np.asarray(lb, dtype=float), (size,)).copy()
        ubv = np.broadcast_to(np.asarray(ub, dtype=float), (size,)).copy()
        if np.any(lbv > ubv):
            raise ValueError(f"variable {full!r} has a lower bound above its upper bound")
        spec = VariableSpec(full, int(size), lbv, ubv, init, self.block)
        self.variables[full] = spec
        expr = self.ops.declare_variable(self, spec)  # type: ignore[attr-defined]
        self.var_expr[full] = expr
        return expr

    def _constraint(self, name: str, kind: str, lhs: Any, bound: Any, dim: int = 0) -> None:
        shape = (self.ops.nrows(lhs), self.ops.ncols(lhs))
        flat = self.ops.flatten(lhs)
        bfull = np.broadcast_to(np.asarray(bound, dtype=float), shape)
        bvec = np.asarray(bfull).reshape(-1, order=self.ops.order)
        full = f"{self.block}.{name}" if self.block else name
        spec = ConstraintSpec(full, self.block, kind, flat, bvec.copy(), int(bvec.size), int(dim))
        self.constraints.append(spec)
        hook = getattr(self.ops, "declare_constraint", None)
        if hook is not None:
            hook(self, spec)

    def add_le(self, name: str, lhs: Any, ub: Any) -> None:
        """Constraint family ``lhs <= ub`` (elementwise; ``ub`` broadcasts to ``lhs``)."""
        self._constraint(name, "le", lhs, ub)

    def add_ge(self, name: str, lhs: Any, lb: Any) -> None:
        """Constraint family ``lhs >= lb``, stored as ``-lhs <= -lb``."""
        self._constraint(name, "le", -lhs, -np.asarray(lb, dtype=float))

    def add_eq(self, name: str, lhs: Any, value: Any) -> None:
        """Constraint family ``lhs == value``."""
        self._constraint(name, "eq", lhs, value)

    def add_soc(self, name: str, t: Any, x: Any) -> None:
        """Second-order cone ``||x||_2 <= t``: ``t`` a ``(1, 1)`` expression, ``x`` a column ``(n, 1)``."""
        if self.ops.ncols(x) != 1 or self.ops.nrows(t) != 1 or self.ops.ncols(t) != 1:
            raise ValueError(f"add_soc({name!r}): t must be (1, 1) and x a column (n, 1)")
        self._constraint(name, "soc", self.ops.vstack([t, x]), 0.0)

    def add_psd(self, name: str, M: Any) -> None:
        """``M`` (a symmetric ``(n, n)`` expression) is positive semidefinite.  Stored as ``vec(M)``
        column-major; only the symmetric part of ``M`` counts."""
        n = self.ops.nrows(M)
        if self.ops.ncols(M) != n:
            raise ValueError(f"add_psd({name!r}): M must be square, got {n} x {self.ops.ncols(M)}")
        cols = self.ops.vstack([self.ops.column(M, j) for j in range(n)])  # vec(M), column-major
        self._constraint(name, "psd", cols, 0.0, dim=n)

    def minimize(self, expr: Any) -> None:
        """Set the objective (a scalar expression) of the model."""
        if self.objective is not None:
            raise ValueError(
                f"the objective is set twice (by blocks {self.objective_block!r} and {self.block!r})"
            )
        self.objective = expr
        self.objective_block = self.block

    def set_signal(self, name: str, expr: Any, info: SignalInfo, liftable: bool = True) -> None:
        """Publish a signal (array ``(N, channels)``) under ``name`` for later blocks.

        When the context lifts signals (``lift_signals``; see :class:`Formulation`), a liftable
        signal becomes a variable tied to its expression by equality constraints (:meth:`lift`).
        """
        if name in self.signals:
            raise ValueError(f"signal {name!r} is defined twice")
        if liftable and self.lift_signals:
            expr = self.lift(f"{name}_samples", expr)
        self.signals[name] = expr
        self.signal_info[name] = info

    def lift(self, name: str, expr: Any) -> Any:
        """Replace a 2-D expression by a new variable ``V`` of the same shape and the equality
        ``V == expr``; returns ``V``.

        Lifting trades dense nonlinear constraint rows for sparse ones: limits and crest-factor rows on
        a lifted signal touch one or two variables each, and only the defining equalities are dense.
        For Ipopt this keeps the KKT factorisation cheap on long signals with many limits.
        """
        nr, nc = self.ops.nrows(expr), self.ops.ncols(expr)
        value = expr

        def init(_rng: np.random.Generator, _ctx: Context) -> np.ndarray:
            return np.asarray(value, dtype=float).reshape(-1, order="F")

        v = self.variable(name, nr * nc, init=init)
        self.lifted.add(f"{self.block}.{name}" if self.block else name)
        V = self.ops.hstack([v[c * nr : (c + 1) * nr, :] for c in range(nc)])
        self.add_eq(f"{name}_definition", V - expr, 0.0)
        return V

    def signal(self, name: str) -> Any:
        """A published signal; a clear error names the known ones."""
        if name not in self.signals:
            raise ValueError(f"signal {name!r} is not defined by any earlier block; known: {sorted(self.signals)}")
        return self.signals[name]

    def const(self, a: Any) -> Any:
        """A constant in the realisation's own type (CasADi ``DM``; arrays otherwise)."""
        if self.ops.name == "casadi":
            return self.ops.ca.DM(np.asarray(a, dtype=float))  # type: ignore[attr-defined]
        return np.asarray(a, dtype=float)


def _pyomo_begin_block(ctx: Context, name: str) -> None:
    pyo = ctx.ops.pyo  # type: ignore[attr-defined]
    model = ctx.backend["model"]
    blocks = ctx.backend.setdefault("blocks", {})
    if name not in blocks:
        blk = pyo.Block(concrete=True)
        model.add_component(name.replace(".", "_"), blk)
        blocks[name] = blk


def _pyomo_declare_constraint(ctx: Context, spec: ConstraintSpec) -> None:
    pyo = ctx.ops.pyo  # type: ignore[attr-defined]
    blk = ctx.backend["blocks"][spec.block]
    local = spec.name.split(".", 1)[-1]
    lhs = spec.lhs
    b = spec.bound
    if spec.kind == "le":
        con = pyo.Constraint(range(spec.size), rule=lambda m, i: lhs[i] <= float(b[i]))
    else:
        con = pyo.Constraint(range(spec.size), rule=lambda m, i: lhs[i] == float(b[i]))
    blk.add_component(local, con)


PyomoOps.begin_block = staticmethod(_pyomo_begin_block)  # type: ignore[attr-defined]
PyomoOps.declare_constraint = staticmethod(_pyomo_declare_constraint)  # type: ignore[attr-defined]
