"""ARX models and their least-squares estimation (crident.plants.arx, crident.estimation, the lstsq backend).

Every check is against an independent computation: a scalar difference-equation loop written here, scipy's
``freqz`` per element, python-control's evaluation of the state space, numpy's ``lstsq`` and Clarabel / cvxpy
through the conic reduction, and Monte Carlo over seeded noise.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal
from crident.formulations import ClosedLoop, CrestFactor, Formulation, LeastSquares, LinearSteadyState, Multisine
from crident.formulations import structure as S
from crident.formulations.controllers import pi_with_decoupler
from crident.plants import ARXModel, arx_regressors, model0
from crident.solvers import SolverError, backend, solve

from crident.errors import InputError, SolveFailed
from crident.estimation import ARX, run_experiment
from crident.signals.layouts import zippered

A_TRUE = np.array([[[-1.2, 0.1], [0.05, -1.1]], [[0.4, 0.0], [0.02, 0.3]]])
B_TRUE = np.array([[[1.0, 0.5], [0.3, 0.8]], [[0.2, -0.1], [0.1, 0.4]]])


def true_model(nk: int = 1) -> ARXModel:
    return ARXModel(A_TRUE, B_TRUE, nk, 1.0, name="true")


def loop_simulate(A: np.ndarray, B: np.ndarray, nk: int, u: np.ndarray, e: np.ndarray | None = None) -> np.ndarray:
    """Independent scalar loop of y_i(t) = -sum_k sum_j A_k[i,j] y_j(t-k) + sum_k sum_j B_k[i,j] u_j(t-nk-k+1) + e."""
    na, p, _ = A.shape
    nb, _, m = B.shape
    N = u.shape[0]
    y = np.zeros((N, p))
    for t in range(N):
        for i in range(p):
            s = 0.0 if e is None else e[t, i]
            for k in range(1, na + 1):
                if t - k >= 0:
                    for j in range(p):
                        s -= A[k - 1, i, j] * y[t - k, j]
            for k in range(nb):
                lag = nk + k
                if t - lag >= 0:
                    for j in range(m):
                        s += B[k, i, j] * u[t - lag, j]
            y[t, i] = s
    return y


def test_model_is_stable() -> None:
    assert np.max(np.abs(true_model().poles())) < 0.95


@pytest.mark.parametrize("orders", [(2, 2, 1), (1, 3, 2), (2, 1, 0), (0, 3, 1)])
def test_noise_free_recovery_exact(orders: tuple[int, int, int]) -> None:
    na, nb, nk = orders
    rng = np.random.default_rng(1)
    A = A_TRUE if na == 2 else np.array([[[-0.5, 0.1], [0.05, -0.4]]])[:na]  # stable for every na
    B = rng.normal(size=(nb, 2, 2))
    u = rng.normal(size=(300, 2))
    y = loop_simulate(A, B, nk, u)
    est = ARX(na, nb, nk).fit(u, y, T=2.0)
    m = est.model_
    assert m.orders == orders and m.T == 2.0 and m.n_parameters == 2 * (2 * na + 2 * nb)
    assert np.max(np.abs(m.A - A), initial=0.0) <= 1e-10
    assert np.max(np.abs(m.B - B)) <= 1e-10
    assert np.max(np.abs(est.residuals_)) <= 1e-10


def test_simulate_and_predict_equal_the_difference_equation() -> None:
    rng = np.random.default_rng(2)
    u = rng.normal(size=(80, 2))
    e = 0.3 * rng.normal(size=(80, 2))
    m = true_model()
    y = loop_simulate(A_TRUE, B_TRUE, 1, u, e)  # noisy record
    assert np.max(np.abs(m.simulate(u) - loop_simulate(A_TRUE, B_TRUE, 1, u))) <= 1e-12
    # one-step prediction: y(t) - e(t) exactly, from t = n0 = 2
    yhat = m.predict(u, y)
    assert np.all(np.isnan(yhat[:2]))
    assert np.max(np.abs(yhat[2:] - (y[2:] - e[2:]))) <= 1e-12
    # state space of discretize iterates to the same free run
    Ad, Bd, Cd, Dd = m.discretize(1.0)
    x = np.zeros(Ad.shape[0])
    ys = []
    for k in range(80):
        ys.append(Cd @ x + Dd @ u[k])
        x = Ad @ x + Bd @ u[k]
    assert np.max(np.abs(np.array(ys) - m.simulate(u))) <= 1e-11
    # past values: continuing a run from its own past equals the whole run
    full = m.simulate(u)
    tail = m.simulate(u[40:], y0=full[38:40], u0=u[38:40])
    assert np.max(np.abs(tail - full[40:])) <= 1e-11


def test_frequency_response_equals_scipy_and_control() -> None:
    rng = np.random.default_rng(3)
    # diagonal A: every element is the SISO b_ij(q)/a_i(q), checked with scipy's freqz
    A = np.zeros((2, 2, 2))
    A[:, 0, 0], A[:, 1, 1] = [-1.1, 0.3], [-0.5, 0.06]
    B = rng.normal(size=(2, 2, 2))
    m = ARXModel(A, B, 2, 3.0)
    w = np.linspace(0.01, np.pi / 3.0, 17)
    H = m.frequency_response(w)
    for i in range(2):
        a = np.concatenate([[1.0], A[:, i, i]])
        for j in range(2):
            b = np.concatenate([[0.0, 0.0], B[:, i, j]])
            _, h = scipy.signal.freqz(b, a, worN=w * 3.0)
            assert np.max(np.abs(H[:, i, j] - h)) <= 1e-12
    # full A: python-control's evaluation of the state space
    mf = true_model()
    sys = control.ss(*mf.discretize(), 1.0)
    Hc = np.stack([sys(np.exp(1j * wk)) for wk in w])
    assert np.max(np.abs(mf.frequency_response(w) - Hc)) <= 1e-10
    assert np.max(np.abs(mf.gain() - control.dcgain(sys))) <= 1e-10
    # DFT lines: z = exp(j 2 pi i / Ns) is w = 2 pi i / (Ns T)
    idx = np.arange(1, 9)
    Hl = mf.line_response(idx, 40, 1.0)
    assert np.max(np.abs(Hl - mf.frequency_response(2 * np.pi * idx / 40.0))) <= 1e-13
    # periodic steady state = a long simulation's last period
    u = rng.normal(size=(40, 2))
    ys = mf.simulate(np.tile(u, (20, 1)))[-40:]
    assert np.max(np.abs(mf.periodic_steady_state(u) - ys)) <= 1e-9


def test_theta_layout_round_trip() -> None:
    m = true_model()
    again = ARXModel.from_theta(m.theta, 2, 2, 1, 2, 2, 1.0)
    assert np.array_equal(again.A, m.A) and np.array_equal(again.B, m.B)
    vec = m.theta.T.reshape(-1)  # vec(Theta): columns stacked
    assert np.array_equal(ARXModel.from_theta(vec, 2, 2, 1, 2, 2, 1.0).B, m.B)
    Phi, Y = arx_regressors(np.ones((5, 2)), np.ones((5, 2)), 2, 2, 1)
    assert Phi.shape == (3, 8) and Y.shape == (3, 2)


def _ls_data(seed: int = 4) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(200, 2))
    y = loop_simulate(A_TRUE, B_TRUE, 1, u, 0.2 * rng.normal(size=(200, 2)))
    return arx_regressors(u, y, 2, 2, 1)


def test_lstsq_clarabel_cvxpy_agree() -> None:
    Phi, Y = _ls_data()
    ref = np.linalg.lstsq(Phi, Y, rcond=None)[0]
    assert np.linalg.cond(Phi) < 1e3  # well conditioned
    thetas = {}
    for s in ("lstsq", "clarabel", "cvxpy"):
        block = LeastSquares(Phi, Y)
        res = solve(Formulation(blocks=[block]), s)
        assert res.ok, (s, res.status)
        thetas[s] = block.theta_matrix(res.values)
    for s, th in thetas.items():
        assert np.max(np.abs(th - ref)) <= 1e-8 * np.max(np.abs(ref)), s
    # the estimator gives the same Theta through each backend
    rng = np.random.default_rng(4)
    u = rng.normal(size=(200, 2))
    y = loop_simulate(A_TRUE, B_TRUE, 1, u, 0.2 * rng.normal(size=(200, 2)))
    ests = [ARX(2, 2, 1, solver=s).fit(u, y).theta_ for s in ("lstsq", "clarabel")]
    assert np.max(np.abs(ests[0] - ests[1])) <= 1e-8 * np.max(np.abs(ests[0]))


def test_weighted_least_squares_matches_scaled_rows() -> None:
    Phi, Y = _ls_data(5)
    w = np.linspace(0.5, 2.0, Phi.shape[0])
    block = LeastSquares(Phi, Y, weights=w)
    f = Formulation(blocks=[block])
    assert {S.QUADRATIC_OBJECTIVE, S.LINEAR, S.CONVEX, S.LEAST_SQUARES} <= f.structure
    res = solve(f, "lstsq")
    ref = np.linalg.lstsq(Phi * w[:, None], Y * w[:, None], rcond=None)[0]
    assert np.max(np.abs(block.theta_matrix(res.values) - ref)) <= 1e-10 * np.max(np.abs(ref))
    # objective = weighted sum of squares at the solution
    r = (Phi @ ref - Y) * w[:, None]
    assert res.objective == pytest.approx(float(np.sum(r**2)), rel=1e-10)
    assert np.allclose(res.signals["residual"], r, atol=1e-10)


def test_unbiased_within_standard_error_over_seeds() -> None:
    """Over 200 noise seeds the mean estimate lies within 3 standard errors (of the mean) of the truth, and the
    reported standard errors match the spread of the estimates (ratio within 0.8 .. 1.25).

    Least squares with lagged outputs as regressors is consistent, with a finite-sample bias of order 1/N; at
    N = 400 and this noise level it is below the resolution of 200 seeds (an error in the regressors, the
    covariance or the solve shows as many standard errors)."""
    rng = np.random.default_rng(6)
    N, seeds = 400, 200
    u = rng.normal(size=(N, 2))
    truth = true_model().theta
    est, se = [], []
    for s in range(seeds):
        e = 0.1 * np.random.default_rng(100 + s).standard_normal((N, 2))
        y = loop_simulate(A_TRUE, B_TRUE, 1, u, e) if s == 0 else _fast_sim(u, e)
        f = ARX(2, 2, 1).fit(u, y)
        est.append(f.theta_)
        se.append(f.standard_errors_)
    est, se = np.array(est), np.array(se)
    mean_se = se.mean(axis=0)
    z = (est.mean(axis=0) - truth) / (mean_se / np.sqrt(seeds))
    assert np.max(np.abs(z)) <= 3.0, z
    ratio = est.std(axis=0, ddof=1) / mean_se
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def _fast_sim(u: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The true ARX system driven by u and the equation error e (the model's own simulate plus the noise
    filtered through 1/A(q), by superposition)."""
    m = true_model()
    y = m.simulate(u)
    noise = ARXModel(A_TRUE, np.eye(2)[None], 0, 1.0).simulate(e)
    return y + noise


def test_fast_sim_equals_loop() -> None:
    rng = np.random.default_rng(7)
    u, e = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    assert np.max(np.abs(_fast_sim(u, e) - loop_simulate(A_TRUE, B_TRUE, 1, u, e))) <= 1e-11


def test_fitted_model_plugs_into_controllers_and_design_blocks() -> None:
    P = model0()
    rng = np.random.default_rng(8)
    u = rng.choice([-1.0, 1.0], size=(60, 2))
    ex = run_experiment(P, u, cycles=3, skip=1, T=15.0)
    # Model0 (one time constant) is exactly a first-order ARX model: full rank, exact
    m1 = ARX(1, 1, 1).fit(ex.u, ex.y, T=15.0).model_
    assert np.max(np.abs(m1.gain() - P.gain())) <= 1e-9
    idx = np.arange(1, 12)
    assert np.max(np.abs(m1.line_response(idx, 60, 15.0) - P.line_response(idx, 60, 15.0))) <= 1e-10
    # second order on noise-free data is over-parameterised (a common factor): the minimum-norm fit has the
    # same transfer function
    with pytest.raises(SolveFailed, match="rank-deficient"):
        ARX(2, 2, 1).fit(ex.u, ex.y, T=15.0)
    f2 = ARX(2, 2, 1, rank_deficient="minimum-norm").fit(ex.u, ex.y, T=15.0)
    assert f2.rank_ < 8
    assert np.max(np.abs(f2.model_.line_response(idx, 60, 15.0) - P.line_response(idx, 60, 15.0))) <= 1e-8
    C, D = pi_with_decoupler(m1)
    C0, D0 = pi_with_decoupler(P)
    assert np.allclose(C.Kc, C0.Kc, rtol=1e-9) and np.allclose(D.K, D0.K, rtol=1e-9)
    # the model as the plant of the design blocks: the same signals as the true plant's
    L = zippered(2, 60, 15.0, 6)
    for make in (lambda plant: [Multisine(L, name="u"), LinearSteadyState(plant)],
                 lambda plant: [Multisine(L, name="r"), ClosedLoop(plant, C, D)]):
        f_model = Formulation(blocks=[*make(m1), CrestFactor(("u", "y"))])
        f_true = Formulation(blocks=[*make(P), CrestFactor(("u", "y"))])
        x0 = f_true.initial_point(np.random.default_rng(0))
        em, et = f_model.evaluate(x0), f_true.evaluate(x0)
        for sig in ("u", "y"):
            assert np.max(np.abs(em.signals[sig] - et.signals[sig])) <= 1e-8


# ------------------------------------------------------------------------------------------------ refusals
def test_refuses_order_the_data_cannot_support() -> None:
    u, y = np.ones((10, 2)), np.ones((10, 2))
    with pytest.raises(InputError, match=r"na=4, nb=3, nk=1 has 28 parameters \(14 per output\).*12 equations"):
        ARX(4, 3, 1).fit(u, y)


@pytest.mark.parametrize("kw, match", [({"na": -1}, "na must be an integer >= 0"),
                                       ({"nb": 0}, "nb must be an integer >= 1"),
                                       ({"nk": 1.5}, "nk must be an integer >= 0"),
                                       ({"solver": 3}, "solver must be a backend name"),
                                       ({"rank_deficient": "ignore"}, "rank_deficient must be"),
                                       ({"solver": "clarabel", "rank_deficient": "minimum-norm"},
                                        "needs solver='lstsq'")])
def test_refuses_bad_estimator_arguments(kw: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        ARX(**kw)


def test_refuses_bad_data() -> None:
    rng = np.random.default_rng(9)
    u, y = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    with pytest.raises(InputError, match="same number of samples"):
        ARX().fit(u, y[:40])
    bad = y.copy()
    bad[3, 0] = np.nan
    with pytest.raises(InputError, match="y must hold finite samples.*sample 3 of channel 1"):
        ARX().fit(u, bad)
    with pytest.raises(InputError, match="T must be > 0"):
        ARX().fit(u, y, T=0.0)
    with pytest.raises(SolveFailed, match="rank-deficient residual Jacobian"):
        ARX().fit(np.zeros((50, 2)), y)  # no excitation
    with pytest.raises(SolveFailed, match="rank 4 < 8 regressors"):
        ARX(solver="clarabel").fit(np.zeros((50, 2)), y)
    with pytest.raises(InputError, match="not fitted"):
        ARX().predict(u, y)


def test_model_refusals() -> None:
    m = true_model()
    with pytest.raises(InputError, match="differs from the ARX model's sampling time"):
        m.line_response(np.arange(3), 10, 2.0)
    with pytest.raises(InputError, match="B must have shape"):
        ARXModel(A_TRUE, np.zeros((2, 2)), 1, 1.0)
    with pytest.raises(InputError, match="A must have shape"):
        ARXModel(np.zeros((1, 3, 3)), B_TRUE, 1, 1.0)
    with pytest.raises(InputError, match="singular A"):
        ARXModel(-np.eye(2)[None], B_TRUE, 1, 1.0).gain()  # A(q) = (1 - q^-1) I: integrating
    with pytest.raises(InputError, match="y0 must have na=2 rows"):
        m.simulate(np.ones((5, 2)), y0=np.zeros((1, 2)))
    with pytest.raises(InputError, match="theta must have shape"):
        ARXModel.from_theta(np.zeros(5), 2, 2, 1, 2, 2, 1.0)


def test_least_squares_block_refusals() -> None:
    with pytest.raises(InputError, match="same number of rows"):
        LeastSquares(np.ones((5, 2)), np.ones((4, 1)))
    with pytest.raises(InputError, match="weights must be finite and >= 0"):
        LeastSquares(np.ones((5, 2)), np.ones(5), weights=-np.ones(5))
    with pytest.raises(InputError, match="weights must have shape"):
        LeastSquares(np.ones((5, 2)), np.ones(5), weights=np.ones(4))
    with pytest.raises(InputError, match="Phi must contain only finite"):
        LeastSquares(np.full((5, 2), np.inf), np.ones(5))


def test_lstsq_backend_refusals() -> None:
    Phi, Y = _ls_data()
    be = backend("lstsq")
    # a model with limits is refused naming the term
    from crident.formulations import AmplitudeLimit

    f = Formulation(blocks=[LeastSquares(Phi, Y), AmplitudeLimit("residual", 1.0)], lift=False)
    ok, why = be.accepts(f)
    assert not ok and "'limits'" in why
    with pytest.raises(SolverError, match="does not accept"):
        solve(f, "lstsq")
    # lifting the residual adds equalities: refused naming cone:zero
    f2 = Formulation(blocks=[LeastSquares(Phi, Y)], lift=True)
    ok, why = be.accepts(f2)
    assert ok  # the residual is published unliftable: no equality
    with pytest.raises(InputError, match="unknown lstsq options"):
        solve(Formulation(blocks=[LeastSquares(Phi, Y)]), "lstsq", options={"tol": 1.0})
    with pytest.raises(InputError, match="'rcond' must be a number >= 0"):
        solve(Formulation(blocks=[LeastSquares(Phi, Y)]), "lstsq", options={"rcond": -1.0})
