"""The polynomial NARX of (2.135) with Table 6's orders, its least-squares fit through the registry and
I_eval (2.136): term counts, regressors against hand-written columns, exact recovery of known systems,
agreement of the backends, the ARX special case on Model0 data, and every refusal."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.plants import NARXModel, NARXOrders, model0, narx_regressors, narx_terms, table6_orders

from crident.errors import InputError, SolveFailed
from crident.estimation import ARX, NARX
from crident.signals.metrics import i_eval


def known_table6(seed: int = 0, dense: float = 0.004) -> NARXModel:
    """A stable 2 x 2 NARX with Table 6's orders: every one of the 55 parameters per output nonzero (a
    small random part) on top of a dominant, interacting, mildly nonlinear core."""
    o = table6_orders()
    terms = narx_terms(o[0])
    idx = {t: k for k, t in enumerate(terms)}
    rng = np.random.default_rng(seed)
    th = [dense * rng.uniform(-1, 1, len(terms)) for _ in range(2)]
    y = lambda c, lag: ("y", c, lag)  # noqa: E731
    u = lambda j, lag: ("u", j, lag)  # noqa: E731
    core = [{(y(0, 1),): 0.6, (y(0, 2),): 0.1, (y(1, 1),): 0.05, (u(0, 1),): 0.3, (u(1, 2),): 0.1,
             (y(0, 1), y(0, 1)): 0.05, (u(0, 1), u(1, 1)): 0.04, (y(1, 2), u(0, 2)): -0.03},
            {(y(1, 1),): 0.5, (y(0, 1),): 0.02, (u(0, 1),): 0.2, (u(1, 1),): -0.25, (u(1, 3),): 0.05,
             (y(1, 1), u(0, 1)): 0.04, (u(1, 1), u(1, 1)): -0.03, (y(0, 2), y(1, 1)): 0.02}]
    for i in range(2):
        for t, c in core[i].items():
            th[i][idx[t]] += c
    return NARXModel(th, o, 2.0, name="known")


def record(model: NARXModel, N: int = 400, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    u = np.random.default_rng(seed).uniform(-1.0, 1.0, (N, model.shape[1]))
    return u, model.simulate(u)


def independent_simulation(model: NARXModel, u: np.ndarray) -> np.ndarray:
    """A direct loop over the terms of (2.135) with zero past (written without the model's index plan)."""
    N, p = u.shape[0], model.shape[0]
    y = np.zeros((N, p))

    def val(sig: str, ch: int, lag: int, k: int) -> float:
        if k - lag < 0:
            return 0.0
        return float(y[k - lag, ch] if sig == "y" else u[k - lag, ch])

    for k in range(N):
        for i in range(p):
            acc = 0.0
            for term, c in zip(model.terms[i], model.theta[i], strict=True):
                v = c
                for f in term:
                    v *= val(*f, k)
                acc += v
            y[k, i] = acc
    return y


# --------------------------------------------------------------------------------------- terms, counts
def test_table6_gives_55_parameters_per_output_with_every_cross_product() -> None:
    o = table6_orders()
    assert o[0] == NARXOrders.from_row([4, 4, 4, 4, 2, 2, 1, 1, 1, 1])
    terms = narx_terms(o[0])
    assert len(terms) == 55
    by_degree = [sum(len(t) == d for t in terms) for d in (0, 1, 2)]
    assert by_degree == [1, 4 + 4 + 5 + 5, 36]  # constant, n'_y lags, rho..rho+n'_u lags, 8*9/2 products
    # input lags run rho .. rho + n'_u inclusive: u(k-1) .. u(k-5)
    assert sorted(f[2] for t in terms if len(t) == 1 for f in t if f[0] == "u" and f[1] == 0) == [1, 2, 3, 4, 5]
    pairs = {tuple(sorted((a[0] + str(a[1] + 1), b[0] + str(b[1] + 1)))) for a, b in (t for t in terms if len(t) == 2)}
    assert pairs == {("y1", "y1"), ("y2", "y2"), ("u1", "u1"), ("u2", "u2"), ("u1", "y1"), ("u2", "y1"),
                     ("u1", "y2"), ("u2", "y2"), ("y1", "y2"), ("u1", "u2")}
    assert len(set(terms)) == 55
    assert NARXModel([np.zeros(55)] * 2, o).n_parameters == [55, 55]


@pytest.mark.parametrize("seed", range(4))
def test_term_count_formula(seed: int) -> None:
    """1 + sum n'_y + sum (n'_u + 1) + q (q + 1) / 2 with q = sum n_y + sum (n_u + 1), for random orders."""
    rng = np.random.default_rng(seed)
    p, m = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    nyl, nul = rng.integers(0, 4, p), rng.integers(-1, 4, m)
    nyq, nuq, rho = rng.integers(0, 3, p), rng.integers(-1, 2, m), rng.integers(0, 3, m)
    o = NARXOrders.create(p, m, nyl, nul, nyq, nuq, rho)
    q = int(nyq.sum() + (nuq + 1).sum())
    assert len(narx_terms(o)) == 1 + nyl.sum() + (nul + 1).sum() + q * (q + 1) // 2
    assert len(narx_terms(NARXOrders.create(p, m, nyl, nul, nyq, nuq, rho, constant=False))) == len(narx_terms(o)) - 1


def test_regressors_equal_hand_written_columns() -> None:
    o = NARXOrders.create(2, 2, ny_lin=[1, 2], nu_lin=[0, 1], ny_quad=[1, 0], nu_quad=[0, -1], delay=[1, 2])
    rng = np.random.default_rng(3)
    u, y = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    Phi, Y, n0 = narx_regressors(u, y, o)
    assert n0 == 3  # u2(k-3) is the deepest lag
    k = np.arange(3, 30)
    y1, y2, u1, u2 = (lambda lag, c=c, s=s: s[k - lag, c] for s, c in ((y, 0), (y, 1), (u, 0), (u, 1)))
    z = [y1(1), u1(1)]  # quadratic regressor: y1(k-1) (n_y1 = 1), u1(k-1) (n_u1 = 0, rho = 1)
    expected = np.column_stack([np.ones(k.size), y1(1), y2(1), y2(2), u1(1), u2(2), u2(3),
                                z[0] * z[0], z[0] * z[1], z[1] * z[1]])
    np.testing.assert_array_equal(Phi, expected)
    np.testing.assert_array_equal(Y, y[3:])


# --------------------------------------------------------------------------------------- simulation
def test_simulate_and_predict_against_a_direct_loop() -> None:
    M = known_table6()
    u, y = record(M, 120)
    np.testing.assert_allclose(y, independent_simulation(M, u), rtol=0, atol=1e-13)
    yhat = M.predict(u, y)
    assert np.all(np.isnan(yhat[:5])) and not np.any(np.isnan(yhat[5:]))
    np.testing.assert_allclose(yhat[5:], y[5:], atol=1e-13)  # noise-free data: the one-step error is zero
    # the past is honoured: continuing a run from its last samples continues it
    y_rest = M.simulate(u[60:], y0=y[56:60], u0=u[55:60])
    np.testing.assert_allclose(y_rest, y[60:], atol=1e-13)


def test_from_arx_simulates_like_the_arx_model_on_model0_data() -> None:
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (200, 2))
    y, _ = model0().simulate(u, 1.0)
    arx = ARX(1, 1, 1).fit(u, y, 1.0).model_
    N = NARXModel.from_arx(arx)
    assert N.linear and N.n_parameters == [4, 4] and N.T == 1.0
    np.testing.assert_allclose(N.simulate(u), arx.simulate(u), atol=1e-10)
    uc = rng.uniform(-1, 1, (32, 2))
    np.testing.assert_allclose(N.periodic_response(uc), arx.periodic_steady_state(uc), atol=1e-10)
    # the NARX fit with the ARX's orders (no constant, no products) gives the ARX fit's parameters
    o = NARXOrders.create(2, 2, 1, 0, 0, -1, 1, constant=False)
    fit = NARX(o).fit(u, y, 1.0)
    for i in range(2):
        np.testing.assert_allclose(fit.theta_[i], N.theta[i], atol=1e-9)


def test_periodic_response_is_a_periodic_orbit() -> None:
    M = known_table6()
    u = np.random.default_rng(5).uniform(-1, 1, (40, 2))
    y = M.periodic_response(u)
    ly, lu = M.lags
    again = M.simulate(u, y0=y[-ly:], u0=u[-lu:])  # one more period from the orbit's end: the same period
    np.testing.assert_allclose(again, y, atol=1e-12)
    far = M.simulate(np.tile(u, (30, 1)))[-40:]  # a long run from rest converges to it
    np.testing.assert_allclose(far, y, atol=1e-10)


# --------------------------------------------------------------------------------------- estimation
def test_exact_recovery_of_a_table6_narx() -> None:
    M = known_table6()
    u, y = record(M, 400)
    ls = NARX().fit(u, y, T=2.0)
    for i in range(2):
        np.testing.assert_allclose(ls.theta_[i], M.theta[i], rtol=0, atol=1e-10)
    assert ls.model_.n_parameters == [55, 55] and ls.rank_ == [55, 55] and ls.model_.T == 2.0
    assert ls.result_.ok and ls.result_.solver == "lstsq"
    assert np.all(ls.noise_variance_ < 1e-25)
    np.testing.assert_allclose(ls.simulate(u), y, atol=1e-9)
    json.dumps(ls.model_.describe())


def small_narx(seed: int = 0) -> NARXModel:
    """A 2 x 2 NARX with 15 terms per output (n'_y = 1, n'_u = 0, n_y = 1, n_u = 0, rho = 1)."""
    o = NARXOrders.create(2, 2, 1, 0, 1, 0, 1)
    rng = np.random.default_rng(seed)
    th = [0.05 * rng.uniform(-1, 1, 15) for _ in range(2)]
    th[0][1] += 0.5  # y1(k-1)
    th[1][2] += 0.4  # y2(k-1)
    th[0][3] += 0.3  # u1(k-1)
    th[1][4] -= 0.3  # u2(k-1)
    return NARXModel(th, o, 1.0, name="small")


def test_lstsq_clarabel_cvxpy_agree() -> None:
    """The three backends on the same record (a 15-term model: the conic reduction of the 55-term fit
    takes seconds, see benchmarks/results_narx.md, where it is compared too)."""
    M = small_narx()
    u, y = record(M, 150, seed=3)
    y = y + 1e-3 * np.random.default_rng(9).normal(size=y.shape)  # noisy: the optimum is not the truth
    fits = {s: NARX(M.orders, solver=s).fit(u, y) for s in ("lstsq", "clarabel", "cvxpy")}
    ref = np.linalg.lstsq(narx_regressors(u, y, M.orders[0])[0], narx_regressors(u, y, M.orders[0])[1],
                          rcond=None)[0]
    for s, fit in fits.items():
        assert fit.result_.ok and fit.result_.solver == s
        for i in range(2):
            np.testing.assert_allclose(fit.theta_[i], ref[:, i], rtol=0, atol=1e-8)
    assert np.all(fits["lstsq"].noise_variance_ > 0)


def test_outputs_with_different_orders_fit_through_one_block_diagonal_problem() -> None:
    o1 = NARXOrders.create(2, 2, [2, 1], [1, 0], [1, 1], [0, -1], [1, 1])
    o2 = NARXOrders.create(2, 2, [1, 2], [0, 2], [0, 1], [-1, 0], [1, 2], constant=False)
    rng = np.random.default_rng(2)
    th = [0.05 * rng.uniform(-1, 1, len(narx_terms(o))) for o in (o1, o2)]
    th[0][1], th[1][1] = 0.5, 0.4  # y1(k-1) in output 1, y2(k-1) in output 2
    M = NARXModel(th, [o1, o2])
    u, y = record(M, 300, seed=4)
    est = NARX([o1, o2])
    assert not est.shared
    fit = est.fit(u, y)
    for i in range(2):
        np.testing.assert_allclose(fit.theta_[i], th[i], atol=1e-10)
    cl = NARX([o1, o2], solver="clarabel").fit(u, y)
    for i in range(2):
        np.testing.assert_allclose(cl.theta_[i], fit.theta_[i], atol=1e-8)


def test_narx_beats_arx_on_nonlinear_data() -> None:
    M = known_table6()
    u, y = record(M, 600, seed=7)
    u = 2.0 * u  # stronger excitation: the products matter
    y = M.simulate(u)
    narx = NARX().fit(u, y).model_
    arx = NARXModel.from_arx(ARX(2, 2, 1).fit(u, y).model_)
    i_n, i_a = narx.i_eval(u, y), arx.i_eval(u, y)
    assert np.all(i_n < 1e-12) and np.all(i_a > 1e-3)


# --------------------------------------------------------------------------------------- I_eval
def test_i_eval_against_an_independent_formula() -> None:
    rng = np.random.default_rng(0)
    y = rng.normal(size=(50, 2)) + [3.0, -1.0]
    yh = y + rng.normal(scale=0.2, size=y.shape)
    expected = 100.0 * np.mean((y - yh) ** 2, axis=0) / np.var(y, axis=0)
    np.testing.assert_allclose(i_eval(y, yh), expected, rtol=1e-13)
    np.testing.assert_allclose(i_eval(y, np.broadcast_to(y.mean(axis=0), y.shape)), [100.0, 100.0], rtol=1e-13)
    yh2 = yh.copy()
    yh2[:4] = np.nan  # a prediction's first rows are left out of both sums
    np.testing.assert_allclose(i_eval(y, yh2), i_eval(y[4:], yh[4:]), rtol=1e-13)
    M = known_table6()
    u, yy = record(M, 100)
    assert np.all(M.i_eval(u, yy) < 1e-20) and np.all(M.i_eval(u, yy, kind="predict") < 1e-20)


# --------------------------------------------------------------------------------------- refusals
def test_orders_refusals_name_the_order() -> None:
    with pytest.raises(InputError, match=r"ny_lin \(n'_y\)\[0\].*>= 0"):
        NARXOrders.create(2, 2, -1, 1)
    with pytest.raises(InputError, match=r"nu_lin \(n'_u\)\[1\].*>= -1"):
        NARXOrders.create(2, 2, 1, [1, -2])
    with pytest.raises(InputError, match=r"delay \(rho\) must have 2 entries"):
        NARXOrders.create(2, 2, 1, 1, delay=[1, 1, 1])
    with pytest.raises(InputError, match=r"ny_quad \(n_y\)\[0\].*integer"):
        NARXOrders.create(2, 2, 1, 1, ny_quad=True)
    with pytest.raises(InputError, match="constant must be True or False"):
        NARXOrders.create(1, 1, 1, 1, constant="yes")
    with pytest.raises(InputError, match="a Table 6 row for p=2, m=2 has 10 entries, got 3"):
        NARXOrders.from_row([1, 2, 3])
    with pytest.raises(InputError, match="orders must be given for each of the p=2 outputs"):
        NARX(table6_orders()[:1])
    with pytest.raises(InputError, match="orders must be a NARXOrders"):
        NARX(["x"])
    with pytest.raises(InputError, match="solver must be a backend name"):
        NARX(solver=3)


def test_model_refusals() -> None:
    o = table6_orders()
    with pytest.raises(InputError, match=r"theta\[1\] must have 55 entries \(the terms of output 2\), got 54"):
        NARXModel([np.zeros(55), np.zeros(54)], o)
    with pytest.raises(InputError, match="one parameter vector per output"):
        NARXModel([np.zeros(55)], o)
    with pytest.raises(InputError, match=r"theta\[0\] must contain only finite"):
        NARXModel([np.full(55, np.nan), np.zeros(55)], o)
    with pytest.raises(InputError, match="T must be > 0"):
        NARXModel([np.zeros(55)] * 2, o, T=0.0)
    M = known_table6()
    with pytest.raises(InputError, match=r"y0 must have ly=4 rows"):
        M.simulate(np.zeros((5, 2)), y0=np.zeros((3, 2)))
    with pytest.raises(InputError, match=r"u0 must have lu=5 rows"):
        M.simulate(np.zeros((5, 2)), u0=np.zeros((3, 2)))
    with pytest.raises(InputError, match="u must have 2 columns"):
        M.simulate(np.zeros((5, 3)))
    with pytest.raises(InputError, match="more than the period Ns=3"):
        M.periodic_response(np.zeros((3, 2)))
    with pytest.raises(InputError, match="kind must be 'simulate' or 'predict'"):
        M.i_eval(np.zeros((9, 2)), np.ones((9, 2)), kind="x")
    with pytest.raises(InputError, match="ARX model with A"):
        NARXModel.from_arx(type("X", (), {"A": np.zeros(2), "B": np.zeros(2), "nk": 1, "T": 1.0})())


def test_fit_refusals_name_the_counts() -> None:
    M = known_table6()
    u, y = record(M, 100)
    with pytest.raises(InputError, match=r"output 1 has 55 parameters but the data give 45 equations \(N=50 samples "
                                         r"minus n0=5 initial ones\)"):
        NARX().fit(u[:50], y[:50])
    with pytest.raises(InputError, match=r"more than n0=5 samples to give one equation, got N=5"):
        NARX().fit(u[:5], y[:5])
    bad = y.copy()
    bad[10, 1] = np.nan
    with pytest.raises(InputError, match="y must hold finite samples.*sample 10 of channel 2"):
        NARX().fit(u, bad)
    badu = u.copy()
    badu[3, 0] = np.inf
    with pytest.raises(InputError, match="u must hold finite samples.*sample 3 of channel 1"):
        NARX().fit(badu, y)
    with pytest.raises(InputError, match="same number of samples"):
        NARX().fit(u, y[:-1])
    with pytest.raises(InputError, match="y must have 2 columns"):
        NARX().fit(u, y[:, :1])
    with pytest.raises(InputError, match="T must be > 0"):
        NARX().fit(u, y, T=-1.0)
    with pytest.raises(SolveFailed, match="status 'failed'.*rank-deficient"):  # a constant input: no excitation
        NARX().fit(np.ones_like(u), y)
    with pytest.raises(SolveFailed, match=r"regressor matrix of output 1 has rank \d+ < 55 terms"):
        NARX(solver="clarabel").fit(np.ones_like(u), y)
    with pytest.raises(InputError, match="not fitted"):
        NARX().simulate(u)


def test_i_eval_refusals() -> None:
    y = np.arange(10.0).reshape(5, 2)
    with pytest.raises(InputError, match="yhat must have the shape of y"):
        i_eval(y, y[:, :1])
    with pytest.raises(InputError, match="no finite row"):
        i_eval(y, np.full_like(y, np.nan))
    with pytest.raises(InputError, match="without variation"):
        i_eval(np.ones((5, 2)), y)
    with pytest.raises(InputError, match="y must contain only finite"):
        i_eval(np.full((5, 2), np.inf), y)
