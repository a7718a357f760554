"""The ``pyomo`` backend: the model as a Pyomo ``ConcreteModel`` solved by Ipopt without an executable.

Every block of the formulation becomes one Pyomo ``Block`` holding its variables and constraints.
Pyomo writes the model as an AMPL ``.nl`` file; ``casadi.NlpBuilder().import_nl`` reads it and CasADi's
Ipopt (from the casadi wheel) solves it.  The ``.nl`` file's columns and rows are read from the symbol
map Pyomo returns with it (``v0, v1, ...``, ``c0, c1, ...``) and permuted into the ``ipopt`` backend's
layout: the formulation's flat vector (variables in declaration order) and its constraint families in order,
each column-major as CasADi flattens it, with the families' bounds.  Ipopt then sees the ``ipopt`` backend's
NLP (same sizes, order, bounds, sparsity; values equal to rounding), so from the same start both take the
same path as far as rounding allows (ARCHITECTURE.md, "The pyomo backend presents Ipopt the ipopt backend's
NLP").  ``PyomoBackend(layout="nl")`` keeps the ``.nl`` file's own order (for comparisons).

``PyomoBackend().build(formulation)`` returns the ``ConcreteModel`` for users to inspect, extend or
export; ``solve_once`` works on its own cached copy (``PyomoBackend().compiled(formulation,
options)[0].model`` is the model the solves write their solutions into).
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations.algebra import Context, PyomoOps, VariableVector, constraint_bounds
from crident.formulations.core import Formulation
from crident.solvers.base import RawSolution
from crident.solvers.ipopt import (
    DEFAULT_OPTIONS,
    SmoothBackend,
    check_memory,
    ipopt_status,
    json_stats,
    limit_casadi_blas_threads,
    nlpsol,
    split_options,
)

from crident.errors import InputError


def build_pyomo(formulation: Formulation) -> tuple[Any, Context]:
    """Build ``formulation`` as a Pyomo ``ConcreteModel`` (one ``Block`` per formulation block).

    Returns
    -------
    model : pyomo.environ.ConcreteModel
        With the objective as component ``crident_objective`` (minimised).
    ctx : Context
        The build context (variables and constraint families by name).
    """
    import pyomo.environ as pyo

    model = pyo.ConcreteModel(name=formulation.name)
    ctx = formulation.build(PyomoOps(), backend={"model": model})
    model.crident_objective = pyo.Objective(expr=ctx.objective, sense=pyo.minimize)
    return model, ctx


@dataclass
class _NLModel:
    """The ``.nl`` round trip and its Ipopt solver.

    With ``layout="ipopt"`` (the backend's) the solver's flat vector is the formulation's
    (:class:`~crident.formulations.algebra.VariableVector`, the ``ipopt`` backend's order) and its rows are
    the ipopt backend's (the order of the context's constraint families, column-major within a family), with
    their bounds.  With ``layout="nl"`` (for comparisons only) they are the ``.nl`` file's own.
    """

    model: Any
    ctx: Context
    solver: Any
    vector: VariableVector
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    columns: np.ndarray  # .nl column j -> position in the formulation's flat vector
    rows: np.ndarray  # .nl row j -> row of the ipopt backend's g
    layout: str
    build_seconds: float
    write_seconds: float

    @property
    def places(self) -> np.ndarray:
        """Position in the formulation's flat vector of each entry of the solver's ``x``."""
        return np.arange(self.vector.size) if self.layout == "ipopt" else self.columns

    @property
    def order(self) -> list[tuple[str, int]]:
        """``(variable name, index)`` of every entry of the solver's ``x``, in order."""
        names = [(n, i) for n, _, size in self.vector.layout for i in range(size)]
        return [names[k] for k in self.places]

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The solver's ``x`` of named values."""
        return self.vector.pack(values)[self.places]

    def unpack(self, x: np.ndarray, start: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Named values of the solver's ``x``; variables it does not hold (in the ``.nl`` layout, those that
        appear nowhere) keep their ``start`` values."""
        flat = self.vector.pack(start)
        flat[self.places] = np.asarray(x, dtype=float).reshape(-1)
        return self.vector.unpack(flat)


def family_rows(ctx: Context) -> np.ndarray:
    """Row of the ``ipopt`` backend's ``g`` of every entry of the Pyomo build's stacked constraint families.

    Both stack the families in the order of ``ctx.constraints``; within a family of shape ``(rows, cols)``
    Pyomo's entries are row-major (``Ops.order == "C"``) and CasADi's column-major, so Pyomo's entry ``i =
    a * cols + b`` is CasADi's ``a + b * rows``.  Returns an index array of the total row count.
    """
    out = []
    start = 0
    for c in ctx.constraints:
        rr, cc = c.shape if c.shape[0] * c.shape[1] == c.size else (c.size, 1)
        a, b = np.divmod(np.arange(c.size), cc)
        out.append(start + a + b * rr)
        start += c.size
    return np.concatenate(out) if out else np.zeros(0, dtype=int)


def _nl_layout(ctx: Context, smap: Any, n_columns: int, n_rows: int, vector: VariableVector,
               rows_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the ``.nl`` file's columns ``v0, v1, ...`` and rows ``c0, c1, ...`` (Pyomo's symbol map) sit in
    the ``ipopt`` backend's flat vector and ``g`` (``rows_of``: :func:`family_rows`): ``(columns, rows)``,
    index arrays over the ``.nl`` entries."""
    pos: dict[int, int] = {}
    for name, start, _ in vector.layout:
        for i, vd in enumerate(np.asarray(ctx.var_expr[name], dtype=object).reshape(-1)):
            pos[id(vd)] = start + i
    columns = _symbols(smap, "v", n_columns, pos, "column", "variable")
    row_of: dict[int, int] = {}
    start = 0
    model = ctx.backend["model"]
    for c in ctx.constraints:
        owner = ctx.backend["blocks"][c.block] if c.block else model
        comp = owner.component(PyomoOps._local(c.name, c.block))
        for i in range(c.size):
            row_of[id(comp[i])] = int(rows_of[start + i])
        start += c.size
    return columns, _symbols(smap, "c", n_rows, row_of, "row", "constraint")


def _symbols(smap: Any, prefix: str, n: int, where: dict[int, int], entry: str, what: str) -> np.ndarray:
    """Positions ``where[id(component)]`` of the ``.nl`` symbols ``prefix0 .. prefix{n-1}``."""
    out = np.empty(n, dtype=int)
    for j in range(n):
        comp = smap.bySymbol.get(f"{prefix}{j}")
        if comp is None or id(comp) not in where:
            raise RuntimeError(f"the .nl {entry} {prefix}{j} maps to no {what} of the formulation")
        out[j] = where[id(comp)]
    return out


def _nl_round_trip(formulation: Formulation, options: dict[str, Any], layout: str = "ipopt") -> _NLModel:
    """Build the Pyomo model, write it as ``.nl``, read it back with CasADi and create Ipopt's solver.

    ``layout="ipopt"``: on exactly the ``ipopt`` backend's layout (module notes): the ``.nl`` columns permuted
    into the formulation's variable order, its rows into the order of the constraint families, each row's
    constant (which the ``.nl`` writer moves into the row's bounds) put back so that ``g`` and its bounds are
    the formulation's, and a row the writer left out (no variables) kept as its constant.  ``layout="nl"``:
    the ``.nl`` file's columns, rows and bounds as they are (what this backend did before; comparisons)."""
    import casadi as ca
    import pyomo.environ as pyo

    user, budget = split_options(options)
    check_memory(formulation, "pyomo", budget)
    limit_casadi_blas_threads()
    t0 = time.perf_counter()
    model, ctx = build_pyomo(formulation)
    t1 = time.perf_counter()
    vector = VariableVector.of(ctx)
    rows_of = family_rows(ctx)
    lbg, ubg = np.empty(rows_of.size), np.empty(rows_of.size)
    lbg[rows_of], ubg[rows_of] = constraint_bounds(ctx)
    with tempfile.TemporaryDirectory(prefix="crident_nl_") as tmp:
        path = os.path.join(tmp, "model.nl")
        _, smap_id = model.write(path, format="nl")
        smap = model.solutions.symbol_map[smap_id]
        nl = ca.NlpBuilder()
        nl.import_nl(path, {"verbose": False})
        columns, rows = _nl_layout(ctx, smap, len(nl.x), len(nl.g), vector, rows_of)
    model.solutions.delete_symbol_map(smap_id)
    opts = {**DEFAULT_OPTIONS, **user}
    x = ca.vertcat(*nl.x)
    g = ca.vertcat(*nl.g) if len(nl.g) else ca.MX(0, 1)
    # The .nl reader gives scalar MX expressions; expanded to SX their derivatives are generated
    # about 3x faster (24 s -> 7 s for Table 2 case 3) and evaluate faster too.
    fg = ca.Function("crident_nl_fg", [x], [nl.f, g]).expand()
    if layout == "nl":
        xs = ca.SX.sym("x", columns.size)
        f_sx, g_sx = fg(xs)
        solver = nlpsol("crident_pyomo", "ipopt", {"x": xs, "f": f_sx, "g": g_sx}, opts, backend="pyomo")
        return _NLModel(model, ctx, solver, vector, np.asarray(nl.x_lb, float), np.asarray(nl.x_ub, float),
                        np.asarray(nl.g_lb, float), np.asarray(nl.g_ub, float), columns, rows, layout, t1 - t0,
                        time.perf_counter() - t1)
    xs = ca.SX.sym("x", vector.size)
    f_sx, g_nl = fg(xs[columns.tolist()] if columns.size else ca.SX(0, 1))
    # row r of the formulation: lhs_r = g_nl_j + (bound_r - bound_nl_j), the constant the writer moved
    bnl = np.where(np.isfinite(np.asarray(nl.g_ub, float)), np.asarray(nl.g_ub, float), np.asarray(nl.g_lb, float))
    shift = np.zeros(lbg.size)
    if rows.size:
        shift[rows] = ubg[rows] - bnl
    present = np.zeros(lbg.size, dtype=bool)
    present[rows] = True
    g_rows: list[Any] = [None] * lbg.size
    for j, r in enumerate(rows):
        g_rows[r] = g_nl[j] + float(shift[r]) if shift[r] != 0.0 else g_nl[j]
    if not present.all():  # rows without variables (the writer drops them): their constant values
        start = 0
        for c in ctx.constraints:
            for i in range(c.size):
                r = int(rows_of[start + i])
                if not present[r]:
                    g_rows[r] = ca.SX(float(pyo.value(c.lhs[i])))
            start += c.size
    g_sx = ca.vertcat(*g_rows) if g_rows else ca.SX(0, 1)
    solver = nlpsol("crident_pyomo", "ipopt", {"x": xs, "f": f_sx, "g": g_sx}, opts, backend="pyomo")
    t2 = time.perf_counter()
    return _NLModel(model, ctx, solver, vector, vector.lbx, vector.ubx, lbg, ubg, columns, rows, layout, t1 - t0,
                    t2 - t1)


class PyomoBackend(SmoothBackend):
    """Pyomo model, ``.nl`` file, ``casadi.NlpBuilder().import_nl``, Ipopt.

    Options are Ipopt/``nlpsol`` options as for the ``ipopt`` backend (checked the same way, with
    ``memory_budget`` in bytes for the build memory check of the Pyomo realisation).  The ``.nl`` round
    trip is done once per formulation and option set; later starts reuse it.

    Parameters
    ----------
    layout : {"ipopt", "nl"}
        ``"ipopt"`` (default, the registered backend): Ipopt sees the ``ipopt`` backend's NLP (the ``.nl``
        columns and rows permuted into its order).  ``"nl"``: the ``.nl`` file's own order, as this backend did
        before (for comparisons, ``benchmarks/bench_agree.py``).
    """

    name = "pyomo"

    def __init__(self, layout: str = "ipopt") -> None:
        if layout not in ("ipopt", "nl"):
            raise InputError(f"layout must be 'ipopt' (the ipopt backend's NLP) or 'nl' (the .nl file's own order), "
                             f"got {layout!r}")
        self.layout = layout

    def build(self, formulation: Formulation) -> Any:
        """The formulation as a Pyomo ``ConcreteModel`` (a fresh model each call)."""
        return build_pyomo(formulation)[0]

    def compiled(self, formulation: Formulation, options: dict[str, Any]) -> tuple[_NLModel, float]:
        """The ``.nl`` round trip of ``formulation`` (cached in :mod:`crident.solvers.cache` on the
        fingerprint and the options) and the seconds spent building it in this call."""
        from crident.solvers.cache import compiled

        kind = "pyomo-nl" if self.layout == "ipopt" else "pyomo-nl-own-order"
        return compiled(formulation, kind, options, lambda: _nl_round_trip(formulation, options, self.layout))

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        nlm, csecs = self.compiled(formulation, options)
        t0 = time.perf_counter()
        sol = nlm.solver(x0=nlm.pack(x0), lbx=nlm.lbx, ubx=nlm.ubx, lbg=nlm.lbg, ubg=nlm.ubg)
        values = nlm.unpack(np.asarray(sol["x"]).reshape(-1), x0)
        secs = time.perf_counter() - t0
        for n, arr in values.items():  # hand the solution to the Pyomo model, for the user
            for i, vd in enumerate(np.asarray(nlm.ctx.var_expr[n], dtype=object).reshape(-1)):
                vd.set_value(float(arr[i]), skip_validation=True)
        st = nlm.solver.stats()
        rs = str(st.get("return_status", ""))
        stats = json_stats(st)
        stats.update({"build_seconds": nlm.build_seconds if csecs else 0.0,
                      "nl_seconds": nlm.write_seconds if csecs else 0.0, "model": nlm.model})
        return RawSolution(
            values=values,
            status=ipopt_status(rs, bool(st.get("success", False))),
            iterations=int(st.get("iter_count", 0)),
            seconds=secs,
            message=rs,
            stats=stats,
            compile_seconds=csecs,
        )
