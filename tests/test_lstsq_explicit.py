"""The explicit linear residual of LeastSquares (structure 'linear-residual'): lstsq, Clarabel and cvxpy read
``W Phi`` and ``W Y`` from the block, build no symbolic graph, and give the estimates of the graph path."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from crident.formulations import CasadiOps, Context, Formulation, LeastSquares, PyomoOps, SignalInfo
from crident.formulations import structure as S
from crident.formulations.blocks import Block
from crident.formulations.residual import LinearResidual, ResidualPart, explicit_residual
from crident.plants import MFD, NARXOrders
from crident.plants.arx import arx_regressors
from crident.solvers import cache, solve
from crident.solvers.conic import conic_reduction
from crident.solvers.lstsq_backend import solve_linear_residual

from crident.errors import InputError, SolveFailed
from crident.estimation import ARX, NARX, MFDFit
from crident.frequency import FrequencyResponse

BACKENDS = ("lstsq", "clarabel", "cvxpy")


def _arx_record(N: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 2 x 2 ARX [2, 2, 1] record with white equation noise."""
    g = np.random.default_rng(seed)
    u = g.standard_normal((N, 2))
    y = np.zeros((N, 2))
    A1, A2 = np.array([[-0.6, 0.1], [0.05, -0.5]]), np.array([[0.08, 0.0], [0.02, 0.06]])
    B1, B2 = np.array([[1.0, 0.3], [0.2, 0.8]]), np.array([[0.4, -0.1], [0.1, 0.3]])
    e = 0.1 * g.standard_normal((N, 2))
    for k in range(2, N):
        y[k] = -A1 @ y[k - 1] - A2 @ y[k - 2] + B1 @ u[k - 1] + B2 @ u[k - 2] + e[k]
    return u, y


class GraphLeastSquares(LeastSquares):
    """The same block without 'linear-residual': every backend takes it through the CasADi graph (the path of
    every LeastSquares before the explicit residual)."""

    _structure = LeastSquares._structure - {S.LINEAR_RESIDUAL}


class OldLeastSquares(GraphLeastSquares):
    """The block as it was built before the explicit residual: ``W (Phi theta_i - Y_i)`` per output, through
    the graph (the old path, word for word)."""

    def build(self, ctx: Context) -> None:
        n, p = self.n_regressors, self.n_outputs
        theta = ctx.variable("theta", n * p, init=0.0)
        cols = []
        for i in range(p):
            r = ctx.ops.matmul(self.Phi, theta[i * n:(i + 1) * n, :]) - ctx.const(self.Y[:, i:i + 1])
            if not np.all(self.weights[:, i] == 1.0):
                r = ctx.const(self.weights[:, i:i + 1]) * r
            cols.append(r)
        res = ctx.ops.hstack(cols)
        ctx.set_signal(self.residual, res, SignalInfo([f"{self.residual}{i + 1}" for i in range(p)]),
                       liftable=False)
        ctx.minimize_squares(res)


class NoGraphLeastSquares(LeastSquares):
    """The same block, refusing to build in a symbolic realisation: a solve that succeeds built no graph."""

    def build(self, ctx: Context) -> None:
        if isinstance(ctx.ops, (CasadiOps, PyomoOps)):
            raise AssertionError(f"a symbolic graph was built ({type(ctx.ops).__name__})")
        super().build(ctx)


def _theta(block: LeastSquares, solver: str, **kw: object) -> np.ndarray:
    f = Formulation(blocks=[block], lift=False)
    res = solve(f, solver=solver, **kw)
    assert res.ok, res.message
    return block.theta_matrix(res.values)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ------------------------------------------------------------------------------ the fast path is taken
@pytest.mark.parametrize("solver", BACKENDS)
def test_no_graph_is_built_and_the_fast_path_is_reported(solver: str) -> None:
    u, y = _arx_record(300)
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    block = NoGraphLeastSquares(Phi, Y, weights=np.linspace(0.5, 2.0, Phi.shape[0]), name="arx")
    f = Formulation(blocks=[block], lift=False)
    assert explicit_residual(f) is block.linear_residual()
    res = solve(f, solver=solver)
    assert res.ok
    keys = {k[1] for k in cache.entries(f)}
    assert "lstsq" not in keys  # the graph path's compiled Jacobian
    if solver == "lstsq":
        assert res.stats["kind"] == "explicit-residual" and res.stats["rank"] == Phi.shape[1] * 2
    else:
        assert conic_reduction(f).stats["objective_derivatives"] == "explicit residual"
    ref = np.linalg.lstsq(block.weights[:, :1] * Phi, block.weights[:, :1] * Y, rcond=None)[0]
    assert _rel(block.theta_matrix(res.values), ref) < 1e-8


@pytest.mark.parametrize("solver", ["ipopt", "pyomo"])
def test_the_same_model_still_builds_the_graph_for_smooth_backends(solver: str) -> None:
    u, y = _arx_record(200)
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    W = np.random.default_rng(2).uniform(0.5, 2.0, Y.shape)
    ref = np.column_stack([np.linalg.lstsq(W[:, i:i + 1] * Phi, W[:, i] * Y[:, i], rcond=None)[0] for i in range(2)])
    assert _rel(_theta(LeastSquares(Phi, Y, W), solver), ref) < 1e-7


def test_the_block_pickles_read_only_and_solves_on_workers() -> None:
    import pickle

    g = np.random.default_rng(16)
    block = LeastSquares(g.standard_normal((40, 3)), g.standard_normal((40, 2)), g.uniform(0.5, 2.0, (40, 2)))
    copy = pickle.loads(pickle.dumps(block))
    assert np.array_equal(copy.Phi, block.Phi) and not copy.Phi.flags.writeable and not copy.weights.flags.writeable
    f = Formulation(blocks=[block], lift=False)
    res = solve(f, solver="lstsq", starts=2, workers=2)
    assert res.ok and len(res.starts) == 2
    np.testing.assert_allclose(block.theta_matrix(res.values), _theta(copy, "lstsq"), atol=1e-13)


def test_a_model_with_more_than_the_residual_takes_the_graph() -> None:
    """A constraint on the residual: no explicit residual, the conic reduction reads the graph (and lstsq
    refuses the model)."""

    class CapFirst(Block):
        name = "cap"
        _reads = "signal"
        _structure = frozenset({S.LINEAR, S.SMOOTH, S.LIMITS, S.CONIC_NONNEGATIVE})

        def __init__(self) -> None:
            self.signal = "residual"

        def build(self, ctx: Context) -> None:
            ctx.add_le("first", ctx.signals["residual"][0:1, 0:1], np.array([[-0.5]]))

    g = np.random.default_rng(1)
    Phi, Y = g.standard_normal((40, 3)), g.standard_normal((40, 1))
    block = LeastSquares(Phi, Y)
    f = Formulation(blocks=[block, CapFirst()], lift=False)
    assert explicit_residual(f) is None
    res = solve(f, solver="clarabel")
    assert res.ok and conic_reduction(f).stats["objective_derivatives"] != "explicit residual"
    r = Phi @ block.theta_matrix(res.values) - Y
    assert r[0, 0] <= -0.5 + 1e-7


# ------------------------------------------------------------------------------ the same estimates
@pytest.mark.parametrize("weighted", [False, True])
def test_lstsq_estimates_equal_the_graph_path(weighted: bool) -> None:
    u, y = _arx_record(800, seed=3)
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    W = np.random.default_rng(4).uniform(0.1, 3.0, Y.shape) if weighted else None
    new = _theta(LeastSquares(Phi, Y, W), "lstsq")
    assert _rel(new, _theta(OldLeastSquares(Phi, Y, W), "lstsq")) < 1e-12
    assert _rel(new, _theta(GraphLeastSquares(Phi, Y, W), "lstsq")) < 1e-12


@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
def test_conic_data_equal_the_graph_path(solver: str) -> None:
    u, y = _arx_record(400, seed=5)
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    W = np.random.default_rng(6).uniform(0.1, 3.0, Y.shape)
    fn = Formulation(blocks=[LeastSquares(Phi, Y, W)], lift=False)
    fo = Formulation(blocks=[OldLeastSquares(Phi, Y, W)], lift=False)
    dn, do = conic_reduction(fn), conic_reduction(fo)
    assert abs(dn.P - do.P).max() <= 1e-12 * abs(do.P).max()
    assert np.max(np.abs(dn.q - do.q)) <= 1e-12 * np.max(np.abs(do.q))
    assert abs(dn.offset - do.offset) <= 1e-12 * do.offset
    assert _rel(_theta(fn.objective, solver), _theta(fo.objective, solver)) < 1e-8


def test_arx_fit_agrees_across_backends() -> None:
    u, y = _arx_record(600, seed=7)
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    ref = np.linalg.solve(Phi.T @ Phi, Phi.T @ Y)  # the normal equations, independently
    thetas = {s: ARX(2, 2, 1, solver=s).fit(u, y).theta_ for s in BACKENDS}
    for s, th in thetas.items():
        assert _rel(th, ref) < 1e-8, s
    assert ARX(2, 2, 1).fit(u, y).rank_ == Phi.shape[1]


def test_narx_block_diagonal_agrees_and_its_hessian_is_block_diagonal() -> None:
    g = np.random.default_rng(8)
    N = 500
    u = g.standard_normal((N, 2))
    y = np.zeros((N, 2))
    for k in range(2, N):
        y[k, 0] = 0.5 * y[k - 1, 0] + u[k - 1, 0] + 0.2 * u[k - 1, 0] * u[k - 2, 1] + 0.05 * g.standard_normal()
        y[k, 1] = -0.3 * y[k - 1, 1] + 0.1 * y[k - 1, 0] ** 2 + u[k - 1, 1] + 0.05 * g.standard_normal()
    orders = [NARXOrders.create(2, 2, ny_lin=1, nu_lin=1, ny_quad=1, nu_quad=1),
              NARXOrders.create(2, 2, ny_lin=(1, 2), nu_lin=0, ny_quad=1, nu_quad=0)]
    est = NARX(orders)
    f, block, Phis = est.formulation(u, y)
    sizes = [P.shape[1] for P in Phis]
    assert len(set(sizes)) == 2  # really different orders: one block-diagonal Phi
    P = conic_reduction(f).P
    assert sp.issparse(P) and P.nnz == sum(s * s for s in sizes)
    thetas = {s: NARX(orders, solver=s).fit(u, y).theta_ for s in BACKENDS}
    refs = [np.linalg.lstsq(Pi, Yi, rcond=None)[0] for Pi, Yi in
            zip(Phis, [block.Y[:Phis[0].shape[0], 0], block.Y[Phis[0].shape[0]:, 0]], strict=True)]
    for s, th in thetas.items():
        for i, ref in enumerate(refs):
            got = np.asarray(th[i], dtype=float).reshape(-1)
            assert _rel(got, ref) < 1e-8, (s, i)


def test_weighted_mfd_fit_agrees_across_backends() -> None:
    A = np.array([[[-0.8, 0.1], [0.05, -0.7]]])
    B = np.array([[[1.0, -0.5], [0.3, 0.8]], [[0.4, 0.2], [-0.6, 0.1]]])
    T = 2.0
    k = np.arange(20)
    w = 2 * np.pi * k / (64 * T)
    G = MFD(A, B, 1, T).frequency_response(w)
    G = G + 0.01 * np.random.default_rng(9).standard_normal(G.shape)  # not exact: the weights matter
    W = np.random.default_rng(10).uniform(0.2, 5.0, G.shape)
    frf = FrequencyResponse(G, k, 64, T, np.ones(G.shape, dtype=bool))
    thetas = {s: MFDFit(1, 2, 1, solver=s).fit(frf, weights=W).theta_ for s in BACKENDS}
    for s in BACKENDS[1:]:
        assert _rel(thetas[s], thetas["lstsq"]) < 1e-8, s
    unweighted = MFDFit(1, 2, 1).fit(frf).theta_
    assert _rel(unweighted, thetas["lstsq"]) > 1e-6


# ------------------------------------------------------------------------------ rank deficiency
def test_rank_deficient_regressor_is_refused_and_minimum_norm_on_request() -> None:
    g = np.random.default_rng(11)
    X = g.standard_normal((60, 3))
    Phi = np.hstack([X, X[:, :1] - 2.0 * X[:, 1:2]])  # rank 3 of 4
    Y = g.standard_normal((60, 2))
    f = Formulation(blocks=[LeastSquares(Phi, Y)], lift=False)
    with pytest.warns(UserWarning, match="rank-deficient"):
        res = solve(f, solver="lstsq")
    assert res.status == "failed" and not res.ok and res.stats["rank"] == 6
    res = solve(f, solver="lstsq", options={"minimum_norm": True})
    assert res.ok and res.status == "acceptable"
    np.testing.assert_allclose(f.objective.theta_matrix(res.values), np.linalg.pinv(Phi) @ Y, atol=1e-12)
    u = np.zeros((200, 2))
    u[:, 0] = np.random.default_rng(12).standard_normal(200)  # input 2 never moves
    y = np.cumsum(u, axis=0) * 0.1
    with pytest.raises(SolveFailed, match="rank-deficient"):
        ARX(1, 1, 1).fit(u, y)


def test_solve_linear_residual_matches_numpy_lstsq_for_any_shape() -> None:
    g = np.random.default_rng(13)
    for rows, n in ((50, 6), (4, 6), (6, 6)):
        A, B = g.standard_normal((rows, n)), g.standard_normal((rows, 2))
        C = g.standard_normal((rows + 3, 2))
        lr = LinearResidual("x", 2 * n + 2, [ResidualPart(A, B[:, 0], 0, n), ResidualPart(A, B[:, 1], n, 2 * n),
                                              ResidualPart(C, g.standard_normal(rows + 3), 2 * n, 2 * n + 2)])
        x, rank, sv = solve_linear_residual(lr)
        J = lr.jacobian().toarray()
        ref, _, rank_ref, sv_ref = np.linalg.lstsq(J, lr.target(), rcond=None)
        np.testing.assert_allclose(x, ref, atol=1e-12)
        assert rank == rank_ref
        np.testing.assert_allclose(sv, sv_ref[:sv.size], rtol=1e-12)  # a wide block has fewer, the rest are 0
        assert np.all(np.abs(sv_ref[sv.size:]) < 1e-12 * sv_ref[0])
        np.testing.assert_allclose(lr.residual(x), J @ x - lr.target(), atol=1e-13)


# ------------------------------------------------------------------------------ the block's data
def test_data_are_read_only_and_reassignment_changes_the_model() -> None:
    g = np.random.default_rng(14)
    Phi, Y = g.standard_normal((30, 2)), g.standard_normal((30, 1))
    block = LeastSquares(Phi, Y)
    Phi[0, 0] = 99.0  # the caller's array: the block holds a copy
    assert block.Phi[0, 0] != 99.0
    with pytest.raises(ValueError):
        block.Phi[0, 0] = 1.0
    f = Formulation(blocks=[block], lift=False)
    fp = f.fingerprint()
    t1 = _theta(block, "lstsq")
    block.Y = 2.0 * Y
    assert f.fingerprint() != fp
    np.testing.assert_allclose(_theta(block, "lstsq"), 2.0 * t1, atol=1e-12)
    block.Phi = g.standard_normal((31, 2))  # rows no longer match: refused when next built
    with pytest.raises(InputError, match="same rows"):
        block.linear_residual()


def test_linear_residual_refuses_malformed_parts() -> None:
    A, b = np.ones((3, 2)), np.ones(3)
    with pytest.raises(InputError, match="tile"):
        LinearResidual("x", 4, [ResidualPart(A, b, 0, 2), ResidualPart(A, b, 3, 5)])
    with pytest.raises(InputError, match="cover 2 entries"):
        LinearResidual("x", 4, [ResidualPart(A, b, 0, 2)])
    with pytest.raises(InputError, match="A must have shape"):
        LinearResidual("x", 3, [ResidualPart(A, b, 0, 3)])
    with pytest.raises(InputError, match="b must have shape"):
        LinearResidual("x", 2, [ResidualPart(A, np.ones(2), 0, 2)])
    with pytest.raises(InputError, match="finite"):
        LinearResidual("x", 2, [ResidualPart(np.full((3, 2), np.nan), b, 0, 2)])


def test_numpy_build_gives_the_declared_residual() -> None:
    """The block's algebra build and its declared matrices are the same residual (any realisation reads it)."""
    g = np.random.default_rng(15)
    Phi, Y, W = g.standard_normal((25, 3)), g.standard_normal((25, 2)), g.uniform(0, 2, (25, 2))
    block = LeastSquares(Phi, Y, W)
    f = Formulation(blocks=[block], lift=False)
    x = g.standard_normal(6)
    ev = f.evaluate({block.variable: x})
    r = block.linear_residual().residual(x)
    np.testing.assert_allclose(ev.signals["residual"].reshape(-1, order="F"), r, atol=1e-13)
    np.testing.assert_allclose(r, (W * (Phi @ x.reshape(2, 3).T - Y)).reshape(-1, order="F"), atol=1e-13)


def test_declared_summary_and_explicit_evaluation_equal_the_numpy_build() -> None:
    """A one-block least-squares model states its summary without a build (``declared_variables``) and is
    evaluated as ``A x - b`` without one (``Formulation._explicit_evaluation``): both equal what the numpy build
    gives (names, sizes, bounds, initialiser, block; the residual signal, its channels, the objective and the
    bound residuals), unweighted and weighted."""
    from crident.formulations.algebra import NumpyOps

    g = np.random.default_rng(3)
    u, y = g.standard_normal((200, 2)), g.standard_normal((200, 2))
    Phi, Y = arx_regressors(u, y, 2, 2, 1)
    for W in (None, g.uniform(0.5, 2.0, Y.shape)):
        block = LeastSquares(Phi, Y, W, name="fit")
        f = Formulation(blocks=[block], lift=False)
        declared = f._declared_summary()
        ctx = f.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
        assert list(declared.variables) == list(ctx.variables) and not ctx.constraints and not ctx.lifted
        for name, spec in ctx.variables.items():
            d = declared.variables[name]
            assert (d.size, d.init, d.block) == (spec.size, spec.init, spec.block)
            assert np.array_equal(d.lb, spec.lb) and np.array_equal(d.ub, spec.ub)
        x = {block.variable: g.standard_normal(block.n_regressors * block.n_outputs)}
        fast = f._explicit_evaluation(x)
        assert fast is not None
        built = f.build(NumpyOps(), values=dict(x), rng=None)
        R = np.asarray(built.signals[block.residual], dtype=float)
        assert list(fast.signals) == [block.residual]
        assert fast.channel_names[block.residual] == built.signal_info[block.residual].channels
        np.testing.assert_allclose(fast.signals[block.residual], R, rtol=0, atol=1e-13 * np.abs(R).max())
        assert fast.objective == pytest.approx(float(np.asarray(built.objective)), rel=1e-13)
        assert fast.residuals == {f"{block.variable}.bounds": 0.0}
        # anything else than exactly the variable goes the general way
        assert f._explicit_evaluation({**x, "other": np.zeros(1)}) is None
