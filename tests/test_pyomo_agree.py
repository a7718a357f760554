"""The ``pyomo`` backend hands Ipopt the ``ipopt`` backend's NLP (issues #11, #12: "same optimum from the same
start").

Pyomo's ``.nl`` writer orders the columns its own way (nonlinear variables first, ...) and the rows too
(nonlinear rows first), and Pyomo's constraint families are row-major where CasADi's are column-major.  The
backend permutes the ``.nl`` columns into the formulation's variable order and its rows into the ipopt
backend's row order, so the two NLPs have the same layout, bounds and sparsity, and the same ``g`` and
Jacobian values: bitwise on the Weyl design, to rounding on a NARX design (the ``.nl`` file keeps a row's
linear terms apart, by column, so a row that sums many of them is summed in another order).  Checked here
directly, and through Ipopt: with the limited-memory Hessian (Ipopt then evaluates only ``f``, ``g`` and their
first derivatives) the two backends take the same path from a random start of a nonconvex Weyl design,
iterate for iterate; before the permutation (the ``.nl`` order) that start ended at another optimum through
pyomo (7.59858 against 7.60078, 656 against 433 iterations).  The exact Hessians differ in the last bits only
(their summation orders differ: CasADi's MX graph against the SX graph of the ``.nl`` file);
``benchmarks/results_agree.md`` measures how Ipopt's path amplifies that.
"""

from __future__ import annotations

from collections.abc import Iterator

import casadi as ca
import numpy as np
import pytest
from crident.formulations import AmplitudeLimit
from crident.plants import NARXModel, model0
from crident.solvers import base
from crident.solvers.ipopt import compiled_nlp
from crident.solvers.pyomo_backend import PyomoBackend, family_rows
from test_predictors import design as narx_design
from test_predictors import small_narx

from crident import formulations as F
from crident import solvers
from crident.errors import InputError

T = 15.0
LBFGS = {"ipopt.hessian_approximation": "limited-memory"}


def weyl_l1() -> tuple[F.Formulation, object]:
    """Weyl Model0 design (5.12)-(5.21), L = 1, on a short cycle (Ns = 24, 8 snow lines), the thesis' one-sided
    rows (the instance whose .nl order ends elsewhere from seed 5; the two-sided default ends at one optimum)."""
    lay = F.weyl_layout(2, 24, T, 2, amplitude=1.0)
    f = F.weyl_design(lay, model0(), L=1, eps=1e-3, box=1.0, max_abs_u=1.0, max_du=0.5, max_abs_y=1.0, max_dy=0.5,
                      two_sided=False)
    return f, lay


def dense_narx() -> NARXModel:
    """The 2 x 2 NARX of test_predictors with every coefficient nonzero (its zeros set to 1e-3): a fitted NARX
    (Table 8) has none.  With exact zeros the two Jacobian patterns differ: CasADi's product with a dense
    constant keeps the zeros as structural nonzeros, Pyomo drops the zero terms."""
    M = small_narx()
    return NARXModel([np.where(th == 0.0, 1e-3, th) for th in M.theta], M.orders, M.T, name="dense")


def narx_limited() -> F.Formulation:
    """min CF(y) through a 2 x 2 NARX predictor (2-D equality families, the periodic recursion) with |y| limits."""
    f = narx_design(dense_narx(), "periodic")
    return F.Formulation(f.signal, f.outputs, f.objective, [AmplitudeLimit("y", max_abs=0.42)])


def _points(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.0, 1.0, n), rng.normal(0.0, 2.0, n)]


@pytest.mark.parametrize("which", ["weyl", "narx"])
def test_pyomo_nlp_has_the_ipopt_backends_layout_and_values(which: str) -> None:
    f = weyl_l1()[0] if which == "weyl" else narx_limited()
    ci, _ = compiled_nlp(f, {})
    cp, _ = PyomoBackend().compiled(f, {})
    # the .nl file's own order is not the formulation's: the permutations are doing something
    assert not np.array_equal(cp.columns, np.arange(cp.columns.size)) or not np.array_equal(
        cp.rows, np.arange(cp.rows.size))
    # same variable order (names, places, sizes) and bounds; same rows and row bounds
    assert cp.vector.layout == ci.vector.layout
    np.testing.assert_array_equal(cp.lbx, ci.lbx)
    np.testing.assert_array_equal(cp.ubx, ci.ubx)
    np.testing.assert_array_equal(cp.lbg, ci.lbg)
    np.testing.assert_array_equal(cp.ubg, ci.ubg)
    assert sorted(cp.columns.tolist()) == list(range(ci.vector.size))  # every variable is a column
    assert sorted(cp.rows.tolist()) == list(range(ci.lbg.size))  # every row is there once
    assert cp.order == [(n, i) for n, _, s in ci.vector.layout for i in range(s)]
    lam = np.random.default_rng(7).normal(size=ci.lbg.size)
    for x in _points(ci.vector.size, 3):
        gi, gp = (np.asarray(c.solver.get_function("nlp_g")(x, [])).ravel() for c in (ci, cp))
        Ji, Jp = (c.solver.get_function("nlp_jac_g")(x, [])[1] for c in (ci, cp))
        assert Ji.sparsity() == Jp.sparsity()
        Ji, Jp = np.asarray(ca.densify(Ji)), np.asarray(ca.densify(Jp))
        if which == "weyl":  # row r is the same constraint, to the last bit
            np.testing.assert_array_equal(gp, gi)
            np.testing.assert_array_equal(Jp, Ji)
        else:  # the .nl keeps a row's linear terms apart, by column: a NARX row sums them in another order
            scale = np.abs(gi).max() + np.abs(x).max()
            np.testing.assert_allclose(gp, gi, rtol=0, atol=1e-14 * scale)
            np.testing.assert_allclose(Jp, Ji, rtol=0, atol=1e-14 * np.abs(Ji).max())
        Hi, Hp = (c.solver.get_function("nlp_hess_l")(x, [], 1.0, lam) for c in (ci, cp))
        assert Hi.sparsity() == Hp.sparsity()
        Hi, Hp = np.asarray(ca.densify(Hi)), np.asarray(ca.densify(Hp))
        assert np.abs(Hp - Hi).max() <= 1e-13 * np.abs(Hi).max()  # the summation order only


def test_family_rows_is_the_column_major_place_of_each_entry() -> None:
    f = narx_limited()
    cp, _ = PyomoBackend().compiled(f, {})
    rows = family_rows(cp.ctx)
    assert sorted(rows.tolist()) == list(range(rows.size))
    start = 0
    for c in cp.ctx.constraints:
        r, k = c.shape
        assert r * k == c.size
        if k > 1:  # Pyomo's entry (a, b) = a * k + b is CasADi's a + b * r
            assert rows[start + 1] == start + r and rows[start + k] == start + 1
        start += c.size
    assert any(c.shape[1] > 1 for c in cp.ctx.constraints)  # the NARX's dynamics rows are (Ns, p)


@pytest.fixture
def own_order() -> Iterator[str]:
    """The pyomo backend on the ``.nl`` file's own columns and rows (what it did before), registered for one
    test."""
    name = "pyomo-own-order-test"
    solvers.register(name, lambda: PyomoBackend(layout="nl"), requires=("pyomo",))
    try:
        yield name
    finally:
        for d in (base._REGISTRY, base._INSTANCES, base._REQUIRES):
            d.pop(name, None)


def test_same_path_and_optimum_from_a_random_start_weyl(own_order: str) -> None:
    # a seeded start of weyl_start_points (not near an optimum)
    f, lay = weyl_l1()
    x0 = F.weyl_start_points(lay, 1, seed=5, formulation=f)
    a = solvers.solve(f, "ipopt", x0=x0, options=LBFGS)
    b = solvers.solve(f, "pyomo", x0=x0, options=LBFGS)
    c = solvers.solve(f, own_order, x0=x0, options=LBFGS)
    assert a.ok and b.ok and c.ok, (a.status, b.status, c.status)
    # on the .nl file's own order the same start ends at another local optimum
    assert abs(c.objective - a.objective) > 1e-4 and c.iterations != a.iterations
    assert a.iterations == b.iterations > 50
    assert b.objective == pytest.approx(a.objective, abs=1e-6)
    for k in a.values:
        np.testing.assert_allclose(b.values[k], a.values[k], rtol=0, atol=1e-6)
    # the start was not already at that optimum
    assert np.abs(np.angle(np.exp(1j * (a.values["u.phase"] - x0[0]["u.phase"])))).max() > 0.5


def test_layout_must_be_ipopt_or_nl() -> None:
    with pytest.raises(InputError, match=r"layout must be 'ipopt'.*'nl'.*got 'casadi'"):
        PyomoBackend(layout="casadi")


def test_table8_compare_backends_reports_both_option_sets() -> None:
    from crident.plants import ARXModel

    from crident.reproduce import table8

    # case D's formulation on a small ARX model as the predictor (its linear NARX), the layout scaled by it
    arx = ARXModel(-0.7 * np.eye(2)[None], np.array([[[3.0, 1.0], [0.5, 2.5]]]), 1, table8.T)
    narx = NARXModel.from_arx(arx)
    s = table8.Settings(Ns=24, ns=3, compare_Ns=None, y_cf_room=2.2)
    out = table8.compare_backends(s, {"arx": arx, "narx": narx}, 15.0)
    assert set(out["runs"]) == set(table8.COMPARE_RUNS)
    for label, rr in out["runs"].items():
        i, p = rr["ipopt"], rr["pyomo"]
        assert rr["options"] == table8.COMPARE_RUNS[label]
        assert rr["objective_difference"] == pytest.approx(abs(i["objective"] - p["objective"]), abs=1e-15)
        assert rr["same_iterations"] == (i["iterations"] == p["iterations"])
        assert rr["same_optimum"] == (i["ok"] and p["ok"] and rr["objective_difference"] <= 1e-6
                                      and rr["max_phase_difference"] <= 1e-6)
    assert out["same_optimum"] == out["runs"]["monotone"]["same_optimum"]
    assert out["same_optimum_default"] == out["runs"]["default"]["same_optimum"]
    assert out["ipopt"] == out["runs"]["default"]["ipopt"]
    assert out["ipopt_mx_vs_sx"]["ok"]
    # this small design with a linear predictor is not chaotic: every run agrees
    assert out["same_optimum"] and out["same_optimum_default"], out["runs"]
