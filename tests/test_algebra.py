"""The Ops contract: every public method of :class:`~crident.formulations.algebra.Ops` is realised by
numpy, CasADi MX, CasADi SX and Pyomo, and the realisations agree at random points.

The methods are enumerated from the class, and every one must have a case below: a new op cannot
skip the agreement test.  Each case builds an expression from variables of the realisation and the
harness evaluates it numerically (numpy directly, CasADi by a ``Function``, Pyomo by ``value``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from crident.formulations.algebra import CasadiOps, Context, LineForm, NumpyOps, Ops, PyomoOps, synthesize_lines

REALISATIONS = ["numpy", "casadi-MX", "casadi-SX", "pyomo"]


class Harness:
    """Variables of one realisation with known values, and numeric evaluation of its expressions."""

    def __init__(self, kind: str, values: dict[str, np.ndarray]) -> None:
        self.kind = kind
        self.values = values
        if kind == "numpy":
            self.ops: Ops = NumpyOps()
            self.ctx = Context(self.ops, values={f"t.{k}": v.reshape(-1, order="F") for k, v in values.items()})
        elif kind.startswith("casadi"):
            self.ops = CasadiOps(kind.split("-")[1])
            self.ctx = Context(self.ops)
        else:
            import pyomo.environ as pyo

            self.ops = PyomoOps()
            self.model = pyo.ConcreteModel()
            self.ctx = Context(self.ops, backend={"model": self.model})
        self.ctx.begin_block("t")
        self.vars: dict[str, Any] = {}

    def var(self, name: str) -> Any:
        """The variable ``name`` as a matrix expression of the shape of its value."""
        v = self.values[name]
        nr, nc = v.shape
        col = self.ctx.variable(name, nr * nc)
        if self.kind == "pyomo":
            for i, vd in enumerate(np.asarray(col, dtype=object).reshape(-1)):
                vd.set_value(float(v.reshape(-1, order="F")[i]))
        self.vars[name] = col
        return self.ops.hstack([col[c * nr : (c + 1) * nr, :] for c in range(nc)])

    def value(self, expr: Any) -> Any:
        if isinstance(expr, (int, np.integer)):
            return int(expr)
        if isinstance(expr, tuple):
            return tuple(self.value(e) for e in expr)
        if self.kind == "numpy":
            return np.asarray(expr, dtype=float)
        if self.kind.startswith("casadi"):
            ca = self.ops.ca  # type: ignore[attr-defined]
            names = list(self.vars)
            if isinstance(expr, ca.DM):
                return np.asarray(expr.full())
            f = ca.Function("f", [self.vars[n] for n in names], [expr])
            return np.asarray(f(*[self.values[n].reshape(-1, 1, order="F") for n in names]).full())
        import pyomo.environ as pyo

        a = np.asarray(expr, dtype=object)
        return np.vectorize(lambda e: float(pyo.value(e)), otypes=[float])(a) if a.size else a.astype(float)


def _form(h: Harness, n: int, m: int, rng: np.random.Generator) -> LineForm:
    idx = np.array([1, 3, 3, 5, 8][:n])
    coef = rng.normal(size=(n, m)) + 1j * rng.normal(size=(n, m))
    return LineForm(idx, 16, 1.0, h.var("w"), coef)


def _vals(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {"X": rng.normal(size=(5, 3)), "Y": rng.normal(size=(5, 3)), "P": rng.uniform(0.5, 2.0, (5, 3)),
            "w": rng.normal(size=(10, 1)), "re": rng.normal(size=(5, 2)), "im": rng.normal(size=(5, 2))}


M_DENSE = np.random.default_rng(7).normal(size=(4, 5))
M_SPARSE = sp.random(4, 5, density=0.4, random_state=8, format="csr")
R_MAT = np.random.default_rng(9).normal(size=(3, 2))


def _declare_constraint(h: Harness) -> Any:
    X = h.var("X")
    h.ctx.add_le("c", X, 1.0)
    spec = h.ctx.constraints[-1]
    if h.kind == "pyomo":  # the backend's own constraint object holds the same rows
        import pyomo.environ as pyo

        con = h.model.t.c
        body = np.array([pyo.value(con[i].body) for i in range(spec.size)])
        np.testing.assert_allclose(body, np.asarray([pyo.value(e) for e in spec.lhs]), rtol=1e-14)
    out = h.value(spec.lhs)
    return np.asarray(out).reshape(5, 3, order="C" if h.ops.order == "C" else "F")


def _begin_block(h: Harness) -> Any:
    h.ops.begin_block(h.ctx, "t.sub")
    h.ctx.block = "t.sub"
    if h.kind == "numpy":
        h.ctx.values["t.sub.v"] = np.array([1.5, -2.0])  # type: ignore[index]
    v = h.ctx.variable("v", 2, init=np.array([1.5, -2.0]))
    if h.kind == "numpy":
        return np.asarray(v)
    if h.kind == "pyomo":
        assert h.model.t.sub.v is not None  # the nested Pyomo Block holds the variable
        for i, vd in enumerate(np.asarray(v, dtype=object).reshape(-1)):
            vd.set_value([1.5, -2.0][i])
        return h.value(v)
    h.values["t.sub.v"] = np.array([[1.5], [-2.0]])
    h.vars["t.sub.v"] = v
    assert (v.name() if h.kind == "casadi-MX" else v[0].name()) == ("t.sub.v" if h.kind == "casadi-MX" else "t.sub.v_0")
    return h.value(v)


CASES: dict[str, Callable[[Harness, np.random.Generator], Any]] = {
    "declare_variable": lambda h, r: h.var("X"),
    "begin_block": lambda h, r: _begin_block(h),
    "declare_constraint": lambda h, r: _declare_constraint(h),
    "const": lambda h, r: h.ops.const(np.arange(6.0).reshape(2, 3)),
    "cos": lambda h, r: h.ops.cos(h.var("X")),
    "sin": lambda h, r: h.ops.sin(h.var("X")),
    "sqrt": lambda h, r: h.ops.sqrt(h.var("P")),
    "exp": lambda h, r: h.ops.exp(h.var("X")),
    "tanh": lambda h, r: h.ops.tanh(h.var("X")),
    "mul": lambda h, r: h.ops.mul(h.var("X"), h.var("Y")),
    "hstack": lambda h, r: h.ops.hstack([h.var("X"), h.var("Y")]),
    "vstack": lambda h, r: h.ops.vstack([h.var("X"), h.var("Y")]),
    "column": lambda h, r: h.ops.column(h.var("X"), 1),
    "rows": lambda h, r: h.ops.rows(h.var("X"), np.array([4, 0, 2])),
    "roll": lambda h, r: h.ops.hstack([h.ops.roll(h.var("X"), 2), h.ops.roll(h.var("Y"), -1)]),
    "nrows": lambda h, r: h.ops.nrows(h.var("X")),
    "ncols": lambda h, r: h.ops.ncols(h.var("X")),
    "sum_rows": lambda h, r: h.ops.sum_rows(h.var("X")),
    "flatten": lambda h, r: np.asarray(h.value(h.ops.flatten(h.var("X")))).reshape(5, 3, order=h.ops.order),
    "matmul": lambda h, r: h.ops.hstack([h.ops.matmul(M_DENSE, h.var("X")), h.ops.matmul(M_SPARSE, h.var("Y"))]),
    "rmatmul": lambda h, r: h.ops.rmatmul(h.var("X"), R_MAT),
    "split_lines": lambda h, r: h.ops.split_lines(_form(h, 5, 2, r)),
    "line_product": lambda h, r: h.ops.line_product(
        r.normal(size=(5, 3, 2)) + 1j * r.normal(size=(5, 3, 2)), h.var("re"), h.var("im")),
    "synthesize": lambda h, r: h.ops.synthesize(_form(h, 5, 2, r)),
    "synthesize_split": lambda h, r: h.ops.synthesize_split(np.array([1, 3, 3, 5, 8]), 16, h.var("re"), h.var("im")),
}


def public_methods() -> list[str]:
    return sorted(n for n, v in inspect.getmembers(Ops) if not n.startswith("_") and inspect.isfunction(v))


def test_every_public_op_has_a_case() -> None:
    assert public_methods() == sorted(CASES), "add a case for every new Ops method"
    # and every realisation implements every abstract one (no NotImplementedError left)
    for cls in (NumpyOps, CasadiOps, PyomoOps):
        for name in public_methods():
            assert callable(getattr(cls, name)), (cls, name)


@pytest.mark.parametrize("kind", REALISATIONS[1:])
@pytest.mark.parametrize("method", sorted(CASES))
def test_realisations_agree(method: str, kind: str) -> None:
    for seed in (0, 1):
        vals = _vals(np.random.default_rng(seed))
        ref_h = Harness("numpy", {k: v.copy() for k, v in vals.items()})
        ref = ref_h.value(CASES[method](ref_h, np.random.default_rng(100 + seed)))
        h = Harness(kind, {k: v.copy() for k, v in vals.items()})
        got = h.value(CASES[method](h, np.random.default_rng(100 + seed)))
        if isinstance(ref, tuple):
            assert isinstance(got, tuple) and len(got) == len(ref)
            for a, b in zip(got, ref, strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12, err_msg=method)
        elif isinstance(ref, int):
            assert got == ref
        else:
            np.testing.assert_allclose(np.asarray(got, dtype=float).reshape(np.shape(ref)), ref, rtol=1e-11,
                                       atol=1e-12, err_msg=method)


def test_numpy_values_are_the_direct_formulas() -> None:
    """The numpy realisation against direct formulas (so agreement means correctness)."""
    rng = np.random.default_rng(3)
    vals = _vals(rng)
    h = Harness("numpy", vals)
    X, Y = vals["X"], vals["Y"]
    np.testing.assert_allclose(h.value(h.ops.roll(h.var("X"), 2)), np.roll(X, 2, axis=0))
    np.testing.assert_allclose(h.value(h.ops.rmatmul(h.var("Y"), R_MAT)), Y @ R_MAT)
    form = LineForm(np.array([1, 3, 3, 5, 8]), 16, 1.0, h.var("w"), rng.normal(size=(5, 2)) + 0j)
    w = vals["w"].reshape(-1)
    Z = form.coef * (w[:5] + 1j * w[5:])[:, None]
    re, im = h.ops.split_lines(form)
    np.testing.assert_allclose(re + 1j * im, Z, rtol=1e-14)
    k = np.arange(16)
    direct = np.real(np.exp(1j * 2 * np.pi * np.outer(k, form.indices) / 16) @ Z)
    np.testing.assert_allclose(h.ops.synthesize(form), direct, atol=1e-13)
    np.testing.assert_allclose(synthesize_lines(form.indices, 16, Z), direct, atol=1e-13)
    # the symbolic synthesis (matrices) of the base class equals the FFT one on numpy inputs
    np.testing.assert_allclose(Ops.synthesize(h.ops, form), direct, atol=1e-13)
    np.testing.assert_allclose(Ops.synthesize_split(h.ops, form.indices, 16, re, im), direct, atol=1e-13)
    K = rng.normal(size=(5, 3, 2)) + 1j * rng.normal(size=(5, 3, 2))
    pr, pi = h.ops.line_product(K, re, im)
    np.testing.assert_allclose(pr + 1j * pi, np.einsum("lij,lj->li", K, Z), rtol=1e-12)
