"""A small algebra in which every constraint block is written once.

A block builds its part of a model through a :class:`Context`, which hands out decision variables,
keeps named signals (arrays of shape ``(N, channels)``) and collects constraints and the objective.
Every operation that depends on the backend is a method of an :class:`Ops` realisation:

``NumpyOps``
    plain ``numpy`` arrays: evaluation at a point, initial points and the verification of a solution
    against the model's own constraints;
``CasadiOps``
    CasADi ``MX`` (or ``SX``) expressions: the expression graph handed to Ipopt (exact derivatives), and
    the source of the linear structure read off for Clarabel;
``PyomoOps``
    ``numpy`` object arrays of Pyomo expressions inside one (nested) Pyomo ``Block`` per block.

The contract: the backend hooks (:meth:`Ops.declare_variable`, :meth:`Ops.begin_block`,
:meth:`Ops.declare_constraint`, :meth:`Ops.const`) and every function a block may use beyond ``+ - *``
(``cos``, ``exp``, ``matmul``, ``rmatmul``, ``mul``, ``synthesize`` ...) are methods of :class:`Ops`,
implemented by every realisation.  Where the numpy realisation takes a fast path (the FFT synthesis of
per-line signals, :func:`crident.signals.layout.synthesize_lines`, the signal layer's one line synthesis)
it is the numpy implementation of the same method, tested to agree with the symbolic one
(``tests/test_algebra.py``).  A block that sticks to these works with every backend.

Per-line coefficient form
-------------------------
Signals that are multisines on known lines carry a :class:`LineForm` in their :class:`SignalInfo`:
channel ``c`` is ``Re sum_l coef[l, c] (w_cos[l] + j w_sin[l]) exp(j 2 pi i_l k / Ns)``, with ``w =
[w_cos; w_sin]`` (``2 n`` entries, an expression of the realisation) shared by every signal derived from
the same multisine and ``coef`` a constant complex ``(n, channels)`` array.  A linear block maps the
form to its output by multiplying ``coef`` (:class:`~crident.formulations.blocks.LinearSteadyState`,
:class:`~crident.formulations.blocks.Gain`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from crident.errors import InputError
from crident.signals.layout import line_basis, synthesize_lines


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
    numeric right-hand side (same size).  ``shape`` is the ``(rows, columns)`` of the family before
    flattening: entry ``(a, b)`` is ``lhs[a * columns + b]`` in a realisation whose ``Ops.order`` is ``"C"``
    (numpy, Pyomo) and ``lhs[a + b * rows]`` in one whose order is ``"F"`` (CasADi).
    """

    name: str
    block: str
    kind: str
    lhs: Any
    bound: np.ndarray
    size: int
    dim: int = 0
    shape: tuple[int, int] = (0, 0)

    @property
    def conic(self) -> bool:
        """True for second-order cone and PSD families (which NLP backends cannot take)."""
        return self.kind in ("soc", "psd")


@dataclass
class LineForm:
    """Per-line coefficient form of a signal (see the module notes).

    Attributes
    ----------
    indices : numpy.ndarray
        Harmonic index of every line, shape ``(n,)`` (lines may share an index).
    Ns : int
        Samples per period.
    T : float
        Sampling time (time units of the plant).
    w : Any
        The shared vector ``[w_cos; w_sin]`` of the realisation, shape ``(2 n, 1)``; for a multisine
        ``[a cos(phi); a sin(phi)]`` (scales ``a``, phases ``phi``).
    coef : numpy.ndarray
        Complex ``(n, channels)``: channel ``c`` carries ``coef[l, c] (w_cos[l] + j w_sin[l])`` on line
        ``l``.
    roles : tuple of str, optional
        The role of every line (``"primary"``, ...) when known (kept for layouts built from the form).
    scales : numpy.ndarray, optional
        ``|w_l|`` (shape ``(n,)``) when the amplitudes are constants of the model (no free scale), so
        that the power of a channel is fixed when no two lines share a harmonic.
    """

    indices: np.ndarray
    Ns: int
    T: float
    w: Any
    coef: np.ndarray
    roles: tuple[str, ...] | None = None
    scales: np.ndarray | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_lines(self) -> int:
        return int(np.asarray(self.indices).size)

    @property
    def channels(self) -> int:
        return int(self.coef.shape[1])

    def mapped(self, K: np.ndarray) -> LineForm:
        """The form of the output of a per-line linear map: ``K`` of shape ``(n, p, channels)``
        (``out_l = K_l x_l``), or a constant ``(p, channels)`` matrix for every line."""
        K = np.asarray(K)
        if K.ndim == 2:
            coef = self.coef @ K.T
        else:
            coef = np.einsum("lpc,lc->lp", K, self.coef)
        return LineForm(self.indices, self.Ns, self.T, self.w, coef, self.roles, self.scales)

    def with_w(self, w: Any) -> LineForm:
        """The same lines and coefficients on another shared vector ``w`` (the synthesis matrices,
        which depend only on the lines and ``coef``, are shared)."""
        return LineForm(self.indices, self.Ns, self.T, w, self.coef, self.roles, self.scales, self._cache)

    @property
    def unique_harmonics(self) -> bool:
        """True when no two lines share a harmonic index."""
        return int(np.unique(np.asarray(self.indices)).size) == self.n_lines

    def fixed_rms(self) -> np.ndarray | None:
        """The rms per channel when it is a constant of the model (fixed scales, one line per harmonic),
        else ``None``."""
        if self.scales is None or not self.unique_harmonics:
            return None
        return self.power(self.scales)

    def matrices(self) -> list[sp.csr_matrix]:
        """Per channel the sparse ``(Ns, 2 n)`` matrix ``M_c`` with ``x_c = M_c w`` (built once per form
        and shared by :meth:`with_w`)."""
        if "matrices" not in self._cache:
            E = line_basis(self.indices, self.Ns)
            mats = []
            for c in range(self.channels):
                Z = E * self.coef[:, c][None, :]
                mats.append(sp.csr_matrix(np.hstack([Z.real, -Z.imag])))
            self._cache["matrices"] = mats
        return self._cache["matrices"]

    def power(self, scales: np.ndarray) -> np.ndarray:
        """rms per channel when the line ``l`` has amplitude ``scales[l]`` (phases do not matter when no
        two lines share a harmonic): ``sqrt(sum_l |coef_lc scales_l|^2 / 2)``.  Lines lie below the
        Nyquist bin (a :class:`~crident.signals.layout.Layout` refuses a line on ``Ns/2``, whose power
        would depend on its phase)."""
        return np.sqrt(0.5 * np.sum(np.abs(self.coef * np.asarray(scales)[:, None]) ** 2, axis=0))


@dataclass
class SignalInfo:
    """What is known of a signal without solving.

    Attributes
    ----------
    channels : list of str
        Channel names.
    rms : numpy.ndarray, optional
        For signals of fixed power, the rms per channel (a constant of the model).
    lines : LineForm, optional
        The per-line coefficient form, for signals that are multisines on known lines.
    """

    channels: list[str]
    rms: np.ndarray | None = None
    lines: LineForm | None = None


ELEMENTWISE = ("cos", "sin", "sqrt", "exp", "tanh")
"""The elementwise functions of :class:`Ops`; a realisation maps each name to its function in ``_functions``."""


def _elementwise(fname: str) -> Callable[[Ops, Any], Any]:
    """The :class:`Ops` method ``fname``: the realisation's function of that name applied to ``x``."""

    def op(self: Ops, x: Any) -> Any:
        try:
            f = self._functions[fname]
        except KeyError:  # pragma: no cover - interface
            raise NotImplementedError(f"{type(self).__name__} does not realise {fname}") from None
        return f(x)

    op.__name__ = fname
    op.__qualname__ = f"Ops.{fname}"
    op.__doc__ = f"Elementwise ``{fname}`` of an expression (same shape)."
    return op


class Ops:
    """Operations a block may use beyond arithmetic, and the backend hooks; realised per backend.

    Every public method is implemented (or inherited from a generic implementation written on the
    others) by every realisation; ``tests/test_algebra.py`` enumerates them and compares the
    realisations at random points.
    """

    name = "abstract"
    order = "C"  # entry order of flatten(): "C" row-major, "F" column-major

    # ---- backend hooks
    def declare_variable(self, ctx: Context, spec: VariableSpec) -> Any:  # pragma: no cover - interface
        """Create the variable ``spec`` in the backend; returns its column expression ``(size, 1)``."""
        raise NotImplementedError

    def begin_block(self, ctx: Context, name: str) -> None:
        """Start the part of the model of block ``name`` (a dotted path for nested blocks)."""

    def declare_constraint(self, ctx: Context, spec: ConstraintSpec) -> None:
        """Hand the constraint family ``spec`` to the backend (nothing to do for numpy and CasADi, whose
        families are read off the context)."""

    def const(self, a: Any) -> Any:
        """A constant in the realisation's own type (CasADi ``DM``; float arrays otherwise)."""
        return np.asarray(a, dtype=float)

    # ---- elementwise functions (:data:`ELEMENTWISE`, from the realisation's ``_functions``)
    _functions: dict[str, Callable[[Any], Any]] = {}
    cos = _elementwise("cos")
    sin = _elementwise("sin")
    sqrt = _elementwise("sqrt")
    exp = _elementwise("exp")
    tanh = _elementwise("tanh")

    def mul(self, x: Any, y: Any) -> Any:
        """Elementwise product of two expressions of the same shape (e.g. two signals)."""
        return x * y

    # ---- shapes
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
        """Number of rows of a 2-D expression."""
        return int(x.shape[0])

    def ncols(self, x: Any) -> int:
        """Number of columns of a 2-D expression."""
        return int(x.shape[1])

    def sum_rows(self, x: Any) -> Any:  # pragma: no cover - interface
        """Sum over the rows: shape ``(1, ncols)``."""
        raise NotImplementedError

    def flatten(self, x: Any) -> Any:  # pragma: no cover - interface
        """All entries as one vector, row-major order for numpy-like, column-major for CasADi; only
        used for constraint families, whose entry order is the backend's own."""
        raise NotImplementedError

    # ---- linear maps
    def matmul(self, M: np.ndarray | sp.spmatrix, x: Any) -> Any:
        """Constant matrix (dense or sparse) times expression: ``M @ x``."""
        return M @ x

    def rmatmul(self, x: Any, M: np.ndarray) -> Any:
        """Expression times constant matrix: ``x @ M`` (e.g. a static gain on every sample)."""
        return np.asarray(x) @ np.asarray(M, dtype=float)

    # ---- per-line forms
    def split_lines(self, form: LineForm) -> tuple[Any, Any]:
        """Real and imaginary parts of the per-line complex amplitudes ``X[l, c] = coef[l, c] (w_cos[l]
        + j w_sin[l])`` of a line form: two ``(n, channels)`` expressions."""
        n = form.n_lines
        wc, ws = form.w[0:n, :], form.w[n : 2 * n, :]
        re, im = [], []
        for c in range(form.channels):
            a = self.const(form.coef[:, c].real.reshape(-1, 1))
            b = self.const(form.coef[:, c].imag.reshape(-1, 1))
            re.append(a * wc - b * ws)
            im.append(a * ws + b * wc)
        return self.hstack(re), self.hstack(im)

    def line_product(self, K: np.ndarray, re: Any, im: Any) -> tuple[Any, Any]:
        """Per-line complex matrix product ``out_l = K_l x_l`` on split amplitudes.

        ``K`` is complex ``(n, p, q)``, ``re`` and ``im`` are ``(n, q)`` expressions (the real and
        imaginary parts of ``x``); returns the parts of ``out`` (``(n, p)`` each)."""
        K = np.asarray(K, dtype=complex)
        n, p, q = K.shape
        ore, oim = [], []
        for i in range(p):
            sr: Any = 0.0
            si: Any = 0.0
            for j in range(q):
                a = self.const(K[:, i, j].real.reshape(-1, 1))
                b = self.const(K[:, i, j].imag.reshape(-1, 1))
                xr, xi = self.column(re, j), self.column(im, j)
                sr = sr + (a * xr - b * xi)
                si = si + (a * xi + b * xr)
            ore.append(sr)
            oim.append(si)
        return self.hstack(ore), self.hstack(oim)

    def synthesize(self, form: LineForm) -> Any:
        """The samples ``(Ns, channels)`` of a signal in line form (symbolic: ``M_c w`` per channel)."""
        return self.hstack([self.matmul(M, form.w) for M in form.matrices()])

    def synthesize_split(self, indices: np.ndarray, Ns: int, re: Any, im: Any) -> Any:
        """The samples ``(Ns, m)`` of ``x_c(k) = Re sum_l (re[l, c] + j im[l, c]) exp(j 2 pi i_l k / Ns)``
        for split per-line amplitudes ``re``, ``im`` (``(n, m)`` expressions)."""
        E = line_basis(indices, Ns)
        Er, Ei = E.real, -E.imag
        cols = [self.matmul(Er, self.column(re, c)) + self.matmul(Ei, self.column(im, c))
                for c in range(self.ncols(re))]
        return self.hstack(cols)


def _dense_or_sparse(M: Any) -> Any:
    return M.toarray() if sp.issparse(M) else np.asarray(M, dtype=float)


class _ArrayOps(Ops):
    """Shapes of the realisations on ``numpy`` arrays of entries of type ``dtype`` (numbers or Pyomo
    expressions)."""

    dtype: type = float

    def hstack(self, cols: Sequence[Any]) -> Any:
        return np.hstack([np.asarray(c, dtype=self.dtype).reshape(np.shape(c)[0], -1) for c in cols])

    def vstack(self, rows: Sequence[Any]) -> Any:
        return np.vstack([np.asarray(r, dtype=self.dtype) for r in rows])

    def flatten(self, x: Any) -> Any:
        return np.asarray(x, dtype=self.dtype).reshape(-1)


class NumpyOps(_ArrayOps):
    """Realisation on ``numpy`` arrays (evaluation and verification)."""

    name = "numpy"
    _functions = {f: getattr(np, f) for f in ELEMENTWISE}

    def declare_variable(self, ctx: Context, spec: VariableSpec) -> Any:
        """Value of the variable from ``ctx.values``, else from its initialiser (stored back)."""
        if ctx.values is not None and spec.name in ctx.values:
            v = np.asarray(ctx.values[spec.name], dtype=float).reshape(-1)
            if v.shape != (spec.size,):
                raise InputError(f"value of variable {spec.name!r} must have {spec.size} entries, got {v.shape}")
        else:
            if ctx.rng is None:
                raise InputError(f"no value given for variable {spec.name!r}")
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

    def sum_rows(self, x: Any) -> Any:
        return np.sum(x, axis=0, keepdims=True)

    def synthesize(self, form: LineForm) -> Any:
        """By one inverse FFT: ``O(Ns log Ns)`` time and ``O(Ns m)`` memory (no synthesis matrix)."""
        w = np.asarray(form.w, dtype=float).reshape(-1)
        n = form.n_lines
        return synthesize_lines(form.indices, form.Ns, form.coef * (w[:n] + 1j * w[n:])[:, None])

    def synthesize_split(self, indices: np.ndarray, Ns: int, re: Any, im: Any) -> Any:
        """By one inverse FFT."""
        return synthesize_lines(indices, Ns, np.asarray(re, dtype=float) + 1j * np.asarray(im, dtype=float))


class CasadiOps(Ops):
    """Realisation on CasADi ``MX`` (or ``SX``) expressions."""

    name = "casadi"
    order = "F"

    def __init__(self, symbolic: str = "MX") -> None:
        import casadi as ca

        if symbolic not in ("MX", "SX"):
            raise InputError(f"CasadiOps symbolic must be 'MX' or 'SX', got {symbolic!r}")
        self.ca = ca
        self.sym = getattr(ca, symbolic)
        self._functions = {f: getattr(ca, f) for f in ELEMENTWISE}

    def declare_variable(self, ctx: Context, spec: VariableSpec) -> Any:
        """A symbol named after the variable's full (dotted) name."""
        return self.sym.sym(spec.name, spec.size, 1)

    def const(self, a: Any) -> Any:
        return self.ca.DM(np.asarray(a, dtype=float))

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

    def sum_rows(self, x: Any) -> Any:
        return self.ca.sum1(x)

    def flatten(self, x: Any) -> Any:
        return self.ca.vec(x)

    def _dm(self, M: Any) -> Any:
        if sp.issparse(M):
            M = sp.csc_matrix(M)
            return self.ca.DM(self.ca.Sparsity(M.shape[0], M.shape[1], M.indptr, M.indices), M.data)
        return self.ca.DM(np.asarray(M, dtype=float))

    def matmul(self, M: np.ndarray | sp.spmatrix, x: Any) -> Any:
        return self.ca.mtimes(self._dm(M), x)

    def rmatmul(self, x: Any, M: np.ndarray) -> Any:
        return self.ca.mtimes(x, self._dm(M))


class PyomoOps(_ArrayOps):
    """Realisation on ``numpy`` object arrays of Pyomo expressions, one nested Pyomo ``Block`` per block.

    The build's ``backend`` dict holds the ``ConcreteModel`` under ``"model"``; the blocks created are
    kept under ``"blocks"`` by their dotted names.
    """

    name = "pyomo"
    dtype = object

    def __init__(self) -> None:
        import pyomo.environ as pyo

        self.pyo = pyo
        self._functions = {f: np.frompyfunc(getattr(pyo, f), 1, 1) for f in ELEMENTWISE}

    def begin_block(self, ctx: Context, name: str) -> None:
        """Create the Pyomo ``Block`` of ``name``; ``a.b`` is the sub-``Block`` ``b`` of block ``a``."""
        model = ctx.backend["model"]
        blocks = ctx.backend.setdefault("blocks", {})
        parent, path = model, ""
        for part in name.split("."):
            path = f"{path}.{part}" if path else part
            if path not in blocks:
                blk = self.pyo.Block(concrete=True)
                parent.add_component(part, blk)
                blocks[path] = blk
            parent = blocks[path]

    @staticmethod
    def _local(full: str, block: str) -> str:
        return full[len(block) + 1 :] if block else full

    def declare_variable(self, ctx: Context, spec: VariableSpec) -> Any:
        """A Pyomo ``Var`` indexed ``0 .. size-1`` in the block's Pyomo ``Block``."""
        pyo = self.pyo
        owner = ctx.backend["blocks"][spec.block] if spec.block else ctx.backend["model"]
        lb = [None if not np.isfinite(b) else float(b) for b in spec.lb]
        ub = [None if not np.isfinite(b) else float(b) for b in spec.ub]
        start = np.clip(0.0, spec.lb, spec.ub)
        var = pyo.Var(range(spec.size), bounds=lambda m, i: (lb[i], ub[i]), initialize=lambda m, i: float(start[i]))
        owner.add_component(self._local(spec.name, spec.block), var)
        return np.array([[var[i]] for i in range(spec.size)], dtype=object)

    def declare_constraint(self, ctx: Context, spec: ConstraintSpec) -> None:
        """A Pyomo ``Constraint`` indexed ``0 .. size-1`` (``<=`` or ``==``) in the block's ``Block``."""
        if spec.conic:
            raise InputError(f"constraint family {spec.name!r} is a cone ({spec.kind}): the Pyomo realisation "
                             "takes only equalities and inequalities")
        pyo = self.pyo
        owner = ctx.backend["blocks"][spec.block] if spec.block else ctx.backend["model"]
        lhs = spec.lhs
        b = spec.bound
        if spec.kind == "le":
            con = pyo.Constraint(range(spec.size), rule=lambda m, i: lhs[i] <= float(b[i]))
        else:
            con = pyo.Constraint(range(spec.size), rule=lambda m, i: lhs[i] == float(b[i]))
        owner.add_component(self._local(spec.name, spec.block), con)

    def sum_rows(self, x: Any) -> Any:
        x = np.asarray(x, dtype=object)
        return np.array([[self.pyo.quicksum(x[:, j].tolist()) for j in range(x.shape[1])]], dtype=object)

    def matmul(self, M: np.ndarray | sp.spmatrix, x: Any) -> Any:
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

    def rmatmul(self, x: Any, M: np.ndarray) -> Any:
        xt = np.asarray(x, dtype=object).T
        return self.matmul(np.asarray(M, dtype=float).T, xt).T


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
        """The flat vector of values by name (:func:`pack_values`)."""
        return pack_values(self.layout, self.size, values)

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Values by name of the flat vector ``x`` (:func:`unpack_values`)."""
        return unpack_values(self.layout, x)


def pack_values(layout: Sequence[tuple[str, int, int]], size: int, values: dict[str, np.ndarray]) -> np.ndarray:
    """The flat decision vector of ``size`` entries holding ``values[name]`` at ``layout``'s ``(name,
    start, length)`` places (zeros elsewhere); shared by :class:`VariableVector` and the conic data."""
    x = np.zeros(size)
    for name, a, n in layout:
        x[a : a + n] = np.asarray(values[name], dtype=float).reshape(-1)
    return x


def unpack_values(layout: Sequence[tuple[str, int, int]], x: Any, size: int | None = None) -> dict[str, np.ndarray]:
    """Inverse of :func:`pack_values`: copies of the slices of the flat vector ``x`` by name.  With ``size``
    given, an ``x`` of another length is refused (an :class:`~crident.errors.InputError`)."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if size is not None and x.size != size:
        raise InputError(f"x must have {size} entries (the variables of the model), got {x.size}")
    return {name: x[a : a + n].copy() for name, a, n in layout}


def constraint_bounds(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """``(lbg, ubg)`` of the stacked constraint families: ``-inf <= lhs <= ub`` or ``lhs == value``."""
    if not ctx.constraints:
        return np.zeros(0), np.zeros(0)
    conic = [c.name for c in ctx.constraints if c.conic]
    if conic:
        raise InputError(f"constraint families {conic} are cones (soc/psd): they have no NLP bounds; use a conic "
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
        Backend-specific state (the Pyomo model and its blocks, ...), read by the ``ops`` hooks.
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
        self.objective_squares: Any = None
        self.block = ""
        self.lift_signals = False
        self.lifted: set[str] = set()

    def begin_block(self, name: str) -> None:
        """Start the part of the model that belongs to (top-level) block ``name``."""
        self.block = name
        self.ops.begin_block(self, name)

    @contextlib.contextmanager
    def scope(self, name: str) -> Iterator[str]:
        """Build a sub-block: inside, the current block is ``<block>.<name>`` (hierarchical variable and
        constraint names, a nested Pyomo ``Block``); the outer block is restored afterwards."""
        if not name or "." in name:
            raise InputError(f"sub-block name must be non-empty without '.', got {name!r}")
        outer = self.block
        self.block = f"{outer}.{name}" if outer else name
        self.ops.begin_block(self, self.block)
        try:
            yield self.block
        finally:
            self.block = outer

    def _full(self, name: str) -> str:
        return f"{self.block}.{name}" if self.block else name

    def variable(
        self,
        name: str,
        size: int,
        lb: float | np.ndarray = -np.inf,
        ub: float | np.ndarray = np.inf,
        init: Callable[[np.random.Generator, Context], np.ndarray] | np.ndarray | float | None = None,
        lifted: bool = False,
    ) -> Any:
        """Declare a decision-variable vector of the current block; returns a column ``(size, 1)``.

        ``lifted=True`` marks a variable whose value is a function of the others, computed by its
        ``init`` (a callable of the numpy build): :meth:`Formulation.complete` recomputes it."""
        full = self._full(name)
        if full in self.variables:
            raise InputError(f"variable {full!r} declared twice: block names must be unique")
        lbv = np.broadcast_to(np.asarray(lb, dtype=float), (size,)).copy()
        ubv = np.broadcast_to(np.asarray(ub, dtype=float), (size,)).copy()
        if np.any(lbv > ubv):
            raise InputError(f"variable {full!r} has a lower bound above its upper bound")
        spec = VariableSpec(full, int(size), lbv, ubv, init, self.block)
        self.variables[full] = spec
        expr = self.ops.declare_variable(self, spec)
        self.var_expr[full] = expr
        if lifted:
            self.lifted.add(full)
        return expr

    def _constraint(self, name: str, kind: str, lhs: Any, bound: Any, dim: int = 0) -> None:
        shape = (self.ops.nrows(lhs), self.ops.ncols(lhs))
        flat = self.ops.flatten(lhs)
        bfull = np.broadcast_to(np.asarray(bound, dtype=float), shape)
        bvec = np.asarray(bfull).reshape(-1, order=self.ops.order)
        full = self._full(name)
        spec = ConstraintSpec(full, self.block, kind, flat, bvec.copy(), int(bvec.size), int(dim),
                              (int(shape[0]), int(shape[1])))
        self.constraints.append(spec)
        self.ops.declare_constraint(self, spec)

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
            raise InputError(f"add_soc({name!r}): t must be (1, 1) and x a column (n, 1)")
        self._constraint(name, "soc", self.ops.vstack([t, x]), 0.0)

    def add_psd(self, name: str, M: Any) -> None:
        """``M`` (a symmetric ``(n, n)`` expression) is positive semidefinite.  Stored as ``vec(M)``
        column-major; only the symmetric part of ``M`` counts."""
        n = self.ops.nrows(M)
        if self.ops.ncols(M) != n:
            raise InputError(f"add_psd({name!r}): M must be square, got {n} x {self.ops.ncols(M)}")
        cols = self.ops.vstack([self.ops.column(M, j) for j in range(n)])  # vec(M), column-major
        self._constraint(name, "psd", cols, 0.0, dim=n)

    def epigraph_abs(self, name: str, x: Any) -> Any:
        """Elementwise epigraph of ``|x|``: a new variable ``s`` of the shape of ``x`` (``>= 0``) with
        ``-s <= x <= s`` (families ``<name>_upper`` and ``<name>_lower``); returns ``s``.

        Minimising (a sum of) ``s`` gives ``s = |x|`` at the optimum; the model stays linear in ``x``."""
        nr, nc = self.ops.nrows(x), self.ops.ncols(x)

        def init(_rng: np.random.Generator, _ctx: Context) -> np.ndarray:
            return np.abs(np.asarray(x, dtype=float)).reshape(-1, order="F")

        v = self.variable(name, nr * nc, lb=0.0, init=init)
        S = self.ops.hstack([v[c * nr : (c + 1) * nr, :] for c in range(nc)])
        self.add_le(f"{name}_upper", x - S, 0.0)
        self.add_le(f"{name}_lower", -x - S, 0.0)
        return S

    def epigraph_max(self, name: str, terms: Sequence[Any]) -> Any:
        """Epigraph of a maximum: a new scalar variable ``t`` (``(1, 1)``) with ``x <= t`` for every
        entry of every expression in ``terms`` (family ``<name>_<i>`` per term); returns ``t``."""
        if not terms:
            raise InputError(f"epigraph_max({name!r}): terms must hold at least one expression")

        def init(_rng: np.random.Generator, _ctx: Context) -> np.ndarray:
            return np.array([max(float(np.max(np.asarray(x, dtype=float))) for x in terms)])

        t = self.variable(name, 1, init=init)
        for i, x in enumerate(terms):
            ones = self.ops.const(np.ones((self.ops.nrows(x), self.ops.ncols(x))))
            self.add_le(f"{name}_{i}", x - ones * t[0, 0], 0.0)
        return t

    def minimize(self, expr: Any) -> None:
        """Set the objective (a scalar expression) of the model."""
        if self.objective is not None:
            raise InputError(
                f"the objective is set twice (by blocks {self.objective_block!r} and {self.block!r})"
            )
        self.objective = expr
        self.objective_block = self.block

    def minimize_squares(self, residuals: Any) -> Any:
        """Set the objective to the sum of squares of ``residuals`` (a 2-D expression, shape ``(rows, cols)``);
        returns that scalar expression.

        The objective is ``sum_c sum_k residuals[k, c]^2``, built with this context's ops like any other.  The
        residuals are also kept (``objective_squares``), so that a reader that needs the quadratic form, such
        as the conic reduction of the convex backends, takes ``P = 2 J'J``, ``q = 2 J'r(0)`` from the
        Jacobian ``J`` of the residuals instead of differentiating the objective twice (far cheaper for a
        dense least-squares fit, and ``P`` is positive semidefinite by construction).
        """
        ncols = self.ops.ncols(residuals)
        total: Any = 0.0
        for c in range(ncols):
            col = residuals[:, c:c + 1]
            total = total + self.ops.sum_rows(self.ops.mul(col, col))
        expr = total[0, 0] if ncols else total
        self.minimize(expr)
        self.objective_squares = residuals
        return expr

    def set_signal(self, name: str, expr: Any, info: SignalInfo, liftable: bool = True) -> None:
        """Publish a signal (array ``(N, channels)``) under ``name`` for later blocks.

        When the context lifts signals (``lift_signals``; see :class:`Formulation`), a liftable
        signal becomes a variable tied to its expression by equality constraints (:meth:`lift`).
        """
        if name in self.signals:
            raise InputError(f"signal {name!r} is defined twice")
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

        v = self.variable(name, nr * nc, init=init, lifted=True)
        V = self.ops.hstack([v[c * nr : (c + 1) * nr, :] for c in range(nc)])
        self.add_eq(f"{name}_definition", V - expr, 0.0)
        return V

    def signal(self, name: str) -> Any:
        """A published signal; a clear error names the known ones."""
        if name not in self.signals:
            raise InputError(f"signal {name!r} is not defined by any earlier block; known: {sorted(self.signals)}")
        return self.signals[name]

    def const(self, a: Any) -> Any:
        """A constant in the realisation's own type (see :meth:`Ops.const`)."""
        return self.ops.const(a)
