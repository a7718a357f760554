"""The ``pyomo`` backend: the model as a Pyomo ``ConcreteModel`` solved by Ipopt without an executable.

Every block of the formulation becomes one Pyomo ``Block`` holding its variables and constraints.
Pyomo writes the model as an AMPL ``.nl`` file; ``casadi.NlpBuilder().import_nl`` reads it and CasADi's
Ipopt (from the casadi wheel) solves it.  The variable order of the ``.nl`` file is read from the
symbol map Pyomo returns with it (``v0, v1, ...``), so solutions map back by name.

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
from crident.formulations.algebra import Context, PyomoOps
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
    model: Any
    ctx: Context
    solver: Any
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    order: list[tuple[str, int]]  # .nl column -> (variable name, index)
    build_seconds: float
    write_seconds: float


def _nl_round_trip(formulation: Formulation, options: dict[str, Any]) -> _NLModel:
    import casadi as ca

    user, budget = split_options(options)
    check_memory(formulation, "pyomo", budget)
    limit_casadi_blas_threads()
    t0 = time.perf_counter()
    model, ctx = build_pyomo(formulation)
    t1 = time.perf_counter()
    labels: dict[int, tuple[str, int]] = {}
    for name, expr in ctx.var_expr.items():
        for i, vd in enumerate(np.asarray(expr, dtype=object).reshape(-1)):
            labels[id(vd)] = (name, i)
    with tempfile.TemporaryDirectory(prefix="crident_nl_") as tmp:
        path = os.path.join(tmp, "model.nl")
        _, smap_id = model.write(path, format="nl")
        smap = model.solutions.symbol_map[smap_id]
        nl = ca.NlpBuilder()
        nl.import_nl(path, {"verbose": False})
    order = []
    nvar = len(nl.x)
    for j in range(nvar):
        vd = smap.bySymbol.get(f"v{j}")
        if vd is None or id(vd) not in labels:
            raise RuntimeError(f"the .nl column v{j} maps to no variable of the formulation")
        order.append(labels[id(vd)])
    model.solutions.delete_symbol_map(smap_id)
    opts = {**DEFAULT_OPTIONS, **user}
    x = ca.vertcat(*nl.x)
    g = ca.vertcat(*nl.g) if len(nl.g) else ca.MX(0, 1)
    # The .nl reader gives scalar MX expressions; expanded to SX their derivatives are generated
    # about 3x faster (24 s -> 7 s for Table 2 case 3) and evaluate faster too.
    fg = ca.Function("crident_nl_fg", [x], [nl.f, g]).expand()
    xs = ca.SX.sym("x", x.numel())
    f_sx, g_sx = fg(xs)
    solver = nlpsol("crident_pyomo", "ipopt", {"x": xs, "f": f_sx, "g": g_sx}, opts, backend="pyomo")
    t2 = time.perf_counter()
    return _NLModel(model, ctx, solver, np.asarray(nl.x_lb, float), np.asarray(nl.x_ub, float),
                    np.asarray(nl.g_lb, float), np.asarray(nl.g_ub, float), order, t1 - t0, t2 - t1)


class PyomoBackend(SmoothBackend):
    """Pyomo model, ``.nl`` file, ``casadi.NlpBuilder().import_nl``, Ipopt.

    Options are Ipopt/``nlpsol`` options as for the ``ipopt`` backend (checked the same way, with
    ``memory_budget`` in bytes for the build memory check of the Pyomo realisation).  The ``.nl`` round
    trip is done once per formulation and option set; later starts reuse it.
    """

    name = "pyomo"

    def build(self, formulation: Formulation) -> Any:
        """The formulation as a Pyomo ``ConcreteModel`` (a fresh model each call)."""
        return build_pyomo(formulation)[0]

    def compiled(self, formulation: Formulation, options: dict[str, Any]) -> tuple[_NLModel, float]:
        """The ``.nl`` round trip of ``formulation`` (cached in :mod:`crident.solvers.cache` on the
        fingerprint and the options) and the seconds spent building it in this call."""
        from crident.solvers.cache import compiled

        return compiled(formulation, "pyomo-nl", options, lambda: _nl_round_trip(formulation, options))

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        nlm, csecs = self.compiled(formulation, options)
        t0 = time.perf_counter()
        x_init = np.array([float(np.asarray(x0[n]).reshape(-1)[i]) for n, i in nlm.order])
        sol = nlm.solver(x0=x_init, lbx=nlm.lbx, ubx=nlm.ubx, lbg=nlm.lbg, ubg=nlm.ubg)
        xs = np.asarray(sol["x"]).reshape(-1)
        values = {n: np.zeros(spec.size) for n, spec in nlm.ctx.variables.items()}
        for (n, i), v in zip(nlm.order, xs, strict=True):
            values[n][i] = v
        # variables Pyomo dropped from the .nl file (appearing nowhere) keep their start values
        seen = {(n, i) for n, i in nlm.order}
        for n, spec in nlm.ctx.variables.items():
            for i in range(spec.size):
                if (n, i) not in seen:
                    values[n][i] = float(np.asarray(x0[n]).reshape(-1)[i])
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
