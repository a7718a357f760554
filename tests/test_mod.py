"""Model-on-Demand estimation (thesis Chapter 5, (5.1)-(5.5)): crident.estimation.mod."""

from __future__ import annotations

import numpy as np
import pytest

from crident.errors import InputError
from crident.estimation import LocalPolynomial, MoDModel, lagged_regressors
from crident.estimation.mod import BANDWIDTH_MARGIN, KERNELS, n_local_parameters
from crident.signals.metrics import i_eval


def _linear_record(N: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """y(t) = 0.3 + 0.7 y(t-1) - 0.1 y(t-2) + 0.5 u1(t-1) + 0.2 u1(t-2) - 0.4 u2(t-1) + 0.1 u2(t-2)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, (N, 2))
    y = np.zeros((N, 1))
    for t in range(2, N):
        y[t] = (0.3 + 0.7 * y[t - 1] - 0.1 * y[t - 2] + 0.5 * u[t - 1, 0] + 0.2 * u[t - 2, 0]
                - 0.4 * u[t - 1, 1] + 0.1 * u[t - 2, 1])
    return u, y


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_local_linear_is_exact_on_affine_data(kernel: str) -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(400, 3))
    a = np.array([1.5, -2.0, 0.25])
    lp = LocalPolynomial(X, 0.7 + X @ a, kernel=kernel, k_min=8, k_max=120)
    x = rng.normal(size=(20, 3))
    r = lp.predict(x)
    np.testing.assert_allclose(r.estimate[:, 0], 0.7 + x @ a, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.gradient[:, 0, :], np.tile(a, (20, 1)), rtol=0, atol=1e-8)
    assert np.all((r.k >= 8) & (r.k <= 120))


def test_local_quadratic_is_exact_on_quadratic_data() -> None:
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, size=(500, 2))

    def f(Z: np.ndarray) -> np.ndarray:
        return 1.0 + Z[:, 0] - 2 * Z[:, 1] + 0.5 * Z[:, 0] ** 2 - 1.5 * Z[:, 0] * Z[:, 1] + 2.0 * Z[:, 1] ** 2

    lp = LocalPolynomial(X, f(X), order=2, k_min=12, k_max=80)
    x = rng.uniform(-1, 1, size=(15, 2))
    np.testing.assert_allclose(lp.predict(x).estimate[:, 0], f(x), rtol=0, atol=1e-9)
    # the local linear model is not exact on curved data
    assert np.max(np.abs(LocalPolynomial(X, f(X), order=1, k_min=12, k_max=80).predict(x).estimate[:, 0]
                         - f(x))) > 1e-4


@pytest.mark.parametrize("kernel,criterion,order", [("tricube", "gcv", 1), ("uniform", "gcv", 1),
                                                    ("epanechnikov", "aic", 2), ("gaussian", "gcv", 0)])
def test_estimate_variance_and_criterion_match_a_direct_weighted_least_squares(kernel, criterion, order) -> None:
    """Recompute the chosen candidate's fit with numpy lstsq on the k nearest points (and every candidate's
    criterion), independently of the engine's normal-equation form."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 2))
    y = np.sin(X[:, 0]) + X[:, 1] ** 2 + 0.05 * rng.normal(size=300)
    lp = LocalPolynomial(X, y, order=order, kernel=kernel, criterion=criterion, k_min=10, k_max=150,
                         scaling="none")
    x = np.array([0.3, -0.2])
    r = lp.predict(x)
    dist = np.sqrt(np.sum((X - x) ** 2, axis=1))
    order_idx = np.argsort(dist)
    d = n_local_parameters(2, order)
    scores = []
    for k in lp.candidates:
        nb = order_idx[:k]
        h = (1 + BANDWIDTH_MARGIN) * dist[nb[-1]]
        kap = KERNELS[kernel](dist[nb] / h)
        D = X[nb] - x
        cols = [np.ones(k)] + ([D[:, 0], D[:, 1]] if order >= 1 else []) + \
            ([D[:, 0] ** 2, D[:, 0] * D[:, 1], D[:, 1] ** 2] if order >= 2 else [])
        A = np.column_stack(cols)
        sw = np.sqrt(kap)
        beta = np.linalg.lstsq(A * sw[:, None], y[nb] * sw, rcond=None)[0]
        res = y[nb] - A @ beta
        s2 = np.sum(kap * res**2) / kap.sum()
        n_eff = kap.sum()
        score = (s2 / (1 - d / n_eff) ** 2 if criterion == "gcv" else np.log(s2) + 2 * d / n_eff) \
            if n_eff > d else np.inf
        l_row = np.linalg.pinv(A * sw[:, None])[0] * sw  # y_hat = l @ y
        scores.append((score, k, beta[0], np.sum(kap * res**2) / max(n_eff - d, 1.0) * np.sum(l_row**2), h))
    best = min(scores, key=lambda s: s[0])
    assert r.k[0, 0] == best[1]
    np.testing.assert_allclose(r.estimate[0, 0], best[2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r.variance[0, 0], best[3], rtol=1e-6)
    np.testing.assert_allclose(r.criterion[0, 0], best[0], rtol=1e-6)
    np.testing.assert_allclose(r.bandwidth[0, 0], best[4], rtol=1e-12)


def test_known_noise_variance_gives_the_variance_of_the_linear_smoother() -> None:
    rng = np.random.default_rng(4)
    x = np.sort(rng.uniform(0, 1, 200))
    v = 0.01 * (1 + x)
    y = np.cos(3 * x) + np.sqrt(v) * rng.normal(size=200)
    lp = LocalPolynomial(x, y, noise_variance=v, k_min=5, k_max=60, kernel="epanechnikov", scaling="none")
    r = lp.predict(np.array([0.5]))
    k = int(r.k[0, 0])
    dist = np.abs(x - 0.5)
    nb = np.argsort(dist)[:k]
    w = KERNELS["epanechnikov"](dist[nb] / r.bandwidth[0, 0]) / v[nb]
    A = np.column_stack([np.ones(k), x[nb] - 0.5])
    sw = np.sqrt(w)
    l_row = np.linalg.pinv(A * sw[:, None])[0] * sw
    np.testing.assert_allclose(r.estimate[0, 0], l_row @ y[nb], rtol=1e-9)
    np.testing.assert_allclose(r.variance[0, 0], np.sum(l_row**2 * v[nb]), rtol=1e-8)


def test_scaled_distances_equal_the_transformed_regressors() -> None:
    rng = np.random.default_rng(5)
    X = rng.normal(size=(300, 2))
    y = np.tanh(X[:, 0]) * X[:, 1] + 0.01 * rng.normal(size=300)
    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    L = np.linalg.cholesky(M)
    x = rng.normal(size=(5, 2))
    a = LocalPolynomial(X, y, scaling=M, k_min=10, k_max=80).predict(x)
    b = LocalPolynomial(X @ L, y, scaling="none", k_min=10, k_max=80).predict(x @ L)
    np.testing.assert_allclose(a.estimate, b.estimate, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(a.k, b.k)
    # "std" scaling makes the neighbours independent of the units of a coordinate
    c = LocalPolynomial(X, y, k_min=10, k_max=80).predict(x)
    X2 = X * np.array([1000.0, 0.01])
    e = LocalPolynomial(X2, y, k_min=10, k_max=80).predict(x * np.array([1000.0, 0.01]))
    np.testing.assert_allclose(c.estimate, e.estimate, rtol=1e-8, atol=1e-12)
    # given per-coordinate scales s: M = diag(1/s^2)
    s = np.array([0.5, 2.0])
    f = LocalPolynomial(X, y, scaling=s, k_min=10, k_max=80).predict(x)
    g = LocalPolynomial(X, y, scaling=np.diag(1 / s**2), k_min=10, k_max=80).predict(x)
    np.testing.assert_allclose(f.estimate, g.estimate, rtol=1e-9, atol=1e-12)


def test_narx_regressors_follow_5_2() -> None:
    u, y = _linear_record(30, 0)
    Phi, Y = lagged_regressors(u, y, 2, 3, 1)
    model = MoDModel(2, 3, 1)
    assert model.n0 == 3
    t = 10
    np.testing.assert_array_equal(Phi[t - 3], [y[t - 1, 0], y[t - 2, 0], u[t - 1, 0], u[t - 1, 1], u[t - 2, 0],
                                               u[t - 2, 1], u[t - 3, 0], u[t - 3, 1]])
    np.testing.assert_array_equal(model.regressor(u, y, t), Phi[t - 3])
    np.testing.assert_array_equal(Y[:, 0], y[3:, 0])


def test_mod_model_is_exact_on_linear_data() -> None:
    """One-step prediction and free-run simulation of an affine ARX system from MoD with a local linear model."""
    u, y = _linear_record(1500, 6)
    uv, yv = _linear_record(200, 7)
    model = MoDModel(2, 2, 1, k_min=20, k_max=200).fit(u, y)
    yh = model.predict(uv, yv)
    assert np.all(np.isnan(yh[:2]))
    np.testing.assert_allclose(yh[2:], yv[2:], rtol=0, atol=1e-10)
    ys = model.simulate(uv, yv[:2])
    np.testing.assert_allclose(ys, yv, rtol=0, atol=1e-9)
    assert np.all(model.i_eval(uv, yv, kind="predict") < 1e-16)
    assert np.all(model.i_eval(uv, yv) < 1e-14)  # the default: the free run


def _nonlinear(N: int, seed: int, noise: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y(t) = 0.5 y(t-1) + tanh(2 u(t-1)) - 0.3 y(t-1) u(t-1)^2 + e(t); returns u, y and the noise-free
    one-step values m(phi(t))."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, (N, 1))
    y = np.zeros((N, 1))
    m = np.full((N, 1), np.nan)
    for t in range(1, N):
        m[t] = 0.5 * y[t - 1] + np.tanh(2 * u[t - 1]) - 0.3 * y[t - 1] * u[t - 1] ** 2
        y[t] = m[t] + noise * rng.normal()
    return u, y, m


def test_error_falls_as_the_data_grow_on_a_nonlinear_system() -> None:
    """RMS one-step error against the noise-free m(phi) on 200 validation samples, averaged over 4 seeds,
    for 250, 1000 and 4000 stored samples (noise std 0.02)."""
    sizes = (250, 1000, 4000)
    err = np.zeros(len(sizes))
    for seed in range(4):
        uv, yv, mv = _nonlinear(200, 100 + seed)
        for s, N in enumerate(sizes):
            u, y, _ = _nonlinear(N, seed)
            yh = MoDModel(1, 1, 1, k_min=8, k_max=120).fit(u, y).predict(uv, yv)
            err[s] += np.sqrt(np.mean((yh[1:] - mv[1:]) ** 2)) / 4
    assert err[0] > err[1] > err[2], err
    assert err[2] < 0.6 * err[0], err


def test_i_eval_is_the_percent_unexplained_variance() -> None:
    """The one fit measure (crident.signals.metrics.i_eval) is Chapter 5's percent unexplained variance, and
    MoDModel.i_eval is it of the model's one-step prediction / free run."""
    rng = np.random.default_rng(8)
    y = rng.normal(size=(50, 2))
    yh = y + 0.1 * rng.normal(size=(50, 2))
    yh[0] = np.nan
    ref = 100 * np.sum((y[1:] - yh[1:]) ** 2, axis=0) / np.sum((y[1:] - y[1:].mean(axis=0)) ** 2, axis=0)
    np.testing.assert_allclose(i_eval(y, yh), ref, rtol=1e-13)
    np.testing.assert_allclose(i_eval(y, np.tile(y.mean(axis=0), (50, 1))), 100.0)
    u = rng.uniform(-1, 1, (120, 1))
    yy = np.zeros((120, 1))
    for t in range(1, 120):
        yy[t] = 0.6 * yy[t - 1] + np.tanh(u[t - 1]) + 0.01 * rng.normal()
    model = MoDModel(1, 1, 1, k_min=10, k_max=60).fit(u[:80], yy[:80])
    uv, yv = u[80:], yy[80:]
    np.testing.assert_array_equal(model.i_eval(uv, yv, kind="predict"), i_eval(yv, model.predict(uv, yv)))
    ys = model.simulate(uv, yv[:1])
    ys[:1] = np.nan
    np.testing.assert_array_equal(model.i_eval(uv, yv), i_eval(yv, ys))
    with pytest.raises(InputError, match="kind"):
        model.i_eval(uv, yv, kind="one-step")


# ------------------------------------------------------------------ refusals
def _X() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(9)
    X = rng.normal(size=(50, 2))
    return X, X[:, 0]


@pytest.mark.parametrize("kwargs,pattern", [
    (dict(k_min=30, k_max=20), "k_min must be <= k_max"),
    (dict(k_min=2, k_max=20), "below the number of local parameters d = 3"),
    (dict(order=2, k_min=5, k_max=20), "below the number of local parameters d = 6"),
    (dict(k_min=5, k_max=51), "k_max = 51 is above the number of stored data N = 50"),
    (dict(kernel="cosine"), "kernel must be one of"),
    (dict(criterion="cv"), "criterion must be one of"),
    (dict(order=3), "order must be 0"),
    (dict(scaling=np.array([[1.0, 2.0], [2.0, 1.0]])), "positive definite"),
    (dict(scaling=np.array([1.0, 0.0])), "finite and > 0"),
    (dict(scaling="max"), "scaling must be"),
    (dict(weights=np.ones(50), noise_variance=np.ones(50)), "cannot both be given"),
    (dict(noise_variance=np.zeros(50)), "noise_variance must be finite and > 0"),
])
def test_refusals(kwargs, pattern) -> None:
    X, y = _X()
    with pytest.raises(InputError, match=pattern):
        LocalPolynomial(X, y, **kwargs)


def test_refuses_non_finite_data() -> None:
    X, y = _X()
    X[7, 1] = np.nan
    with pytest.raises(InputError, match="X must hold finite regressors: row 7"):
        LocalPolynomial(X, y)
    X, y = _X()
    y = y.copy()
    y[3] = np.inf
    with pytest.raises(InputError, match="y must hold finite responses: row 3"):
        LocalPolynomial(X, y)
    with pytest.raises(InputError, match="finite query"):
        LocalPolynomial(*_X()).predict(np.array([np.nan, 0.0]))


def test_refuses_a_regressor_order_the_data_cannot_fill() -> None:
    u, y = _linear_record(6, 0)
    with pytest.raises(InputError, match="needs more than n0 = 6 samples to fill one regressor, the record has 6"):
        MoDModel(2, 6, 1).fit(u, y)
    with pytest.raises(InputError, match="k_max = 200 is above the 4 regressor rows"):
        MoDModel(2, 2, 1, k_min=4, k_max=200).fit(u, y)
    with pytest.raises(InputError, match="u must hold finite samples.*sample 0 of channel 1"):
        u2 = u.copy()
        u2[0, 0] = np.nan
        MoDModel(1, 1, 1, k_min=3, k_max=4).fit(u2, y)


def test_localized_cp_matches_a_direct_computation() -> None:
    """Cp(k) = (sum w r^2 - n_k + 2 tau_k) / n_k with w = kappa / sigma^2 and tau_k = tr(G^+ X' diag(kappa w) X),
    recomputed for every candidate with lstsq; on pure noise its mean over seeds is tau_k / n_k (the
    kernel-weighted mean of the fitted values' variance over sigma^2: Cp is unbiased)."""
    rng = np.random.default_rng(10)
    x = np.sort(rng.uniform(0, 1, 150))
    v = 0.02 * (1 + 2 * x)
    y = np.sin(4 * x) + np.sqrt(v) * rng.normal(size=150)
    lp = LocalPolynomial(x, y, noise_variance=v, criterion="cp", k_min=3, k_max=80, scaling="none")
    r = lp.predict(np.array([0.4]))
    dist = np.abs(x - 0.4)
    order_idx = np.argsort(dist)
    scores = []
    for k in lp.candidates:
        nb = order_idx[:k]
        h = (1 + BANDWIDTH_MARGIN) * dist[nb[-1]]
        kap = KERNELS["tricube"](dist[nb] / h)
        w = kap / v[nb]
        A = np.column_stack([np.ones(k), x[nb] - 0.4])
        sw = np.sqrt(w)
        beta = np.linalg.lstsq(A * sw[:, None], y[nb] * sw, rcond=None)[0]
        res = y[nb] - A @ beta
        G = A.T @ (w[:, None] * A)
        tau = np.trace(np.linalg.pinv(G) @ (A.T @ ((kap * w)[:, None] * A)))
        scores.append(((np.sum(w * res**2) - kap.sum() + 2 * tau) / kap.sum(), k, beta[0]))
    best = min(scores, key=lambda s: s[0])
    assert r.k[0, 0] == best[1]
    np.testing.assert_allclose(r.criterion[0, 0], best[0], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(r.estimate[0, 0], best[2], rtol=1e-9)
    with pytest.raises(InputError, match="criterion='cp' needs the noise variances"):
        LocalPolynomial(x, y, criterion="cp")
    nb = order_idx[:30]
    kap = KERNELS["tricube"](dist[nb] / ((1 + BANDWIDTH_MARGIN) * dist[nb[-1]]))
    A = np.column_stack([np.ones(30), x[nb] - 0.4])
    tau = np.trace(np.linalg.pinv(A.T @ ((kap / v[nb])[:, None] * A)) @ (A.T @ ((kap**2 / v[nb])[:, None] * A)))
    cps = [LocalPolynomial(x, np.sqrt(v) * np.random.default_rng(s).normal(size=150), noise_variance=v,
                           criterion="cp", k_min=30, k_max=30, scaling="none").predict(np.array([0.4])).criterion[0, 0]
           for s in range(400)]
    np.testing.assert_allclose(np.mean(cps), tau / kap.sum(), rtol=0.1)
