"""Uncertainty bounds from identification data (crident.robust.uncertainty): coverage over noise seeds on the
thesis' plants and designs, the formulas against independent computations, the literal/corrected ratios at
Table 11's sizes, the full-matrix policy and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.plants import jacobsen_skogestad, siso_table10
from scipy import stats

from crident.errors import InputError
from crident.estimation import run_experiment
from crident.frequency import FrequencyResponse, spa
from crident.robust import (
    UncertaintyBound,
    arx_bounds,
    circle_radius,
    etfe_bounds,
    fisher_quantile,
    interpolate_bounds,
    normal_quantile,
    spa_bounds,
)
from crident.robust.uncertainty import F_LARGE_NU, coverage
from crident.signals import guidelines, layouts
from crident.signals.synthesis import synthesize

SEEDS = 200
QUICK_SEEDS = 100  # the single-record Jacobsen-Skogestad cases; benchmarks/bench_coverage.py runs 200 of each
NOISE_VARIANCE = 1e-3  # Chapter 4, Section 7: white noise of variance 0.001 on each output
V2 = np.array([-0.7070, -0.7072])  # Table 11, Stage 3a direction


def _signal(layout, amplitude):
    u = synthesize(layout, "schroeder")
    return u * (amplitude / np.abs(u).max(axis=0))


def _stage1():
    d = guidelines.zippered_design(15, 194, 2, 3, 2, T=8)
    assert (d.Ns, d.ns) == (916, 78)  # Table 11, Stage 1
    return d, layouts.zippered(2, d.Ns, d.T, d.ns, hf=0.1)


def _stage3a(direction=V2):
    d = guidelines.zippered_design(15, 67, 2, 3, 2, T=8)
    assert (d.Ns, d.ns) == (316, 27)  # Table 11, Stage 3a
    return d, layouts.modified_zippered(2, d.Ns, d.T, d.ns, gamma=69.45, direction=direction, hf=0.1)


def _siso_stage1():
    d = guidelines.zippered_design(5, 20, 2, 3, 1)  # Table 10, Stage 1: tau 5..20, alpha 2, beta 3
    return d, layouts.flat(d.Ns, d.T, d.ns)


def _bounds_over_seeds(plant, signals, design, cycles, noise_variance, seeds=SEEDS, seed=7, **kw):
    """ETFE bounds for ``seeds`` noise realisations on noise-free runs of the plant (one run per signal)."""
    runs = [run_experiment(plant, u, cycles=cycles, skip=1, T=design.T) for u in signals]
    if noise_variance is None:  # Table 10, Stage 1: SNR(y) = -10.8 dB
        noise_variance = float(np.var(runs[0].extra("y_clean"))) * 10 ** (10.8 / 10)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(seeds):
        ys = [r.extra("y_clean") + rng.normal(0.0, np.sqrt(noise_variance), r.extra("y_clean").shape) for r in runs]
        out.append(etfe_bounds([r.u for r in runs], ys, design.Ns, design.T, skip_cycles=0, **kw))
    truth = plant.line_response(out[0].estimate.indices, design.Ns, design.T)
    return out, truth


# ------------------------------------------------------------------------------------------------ coverage
def test_coverage_siso_table10_two_cycles():
    d, lay = _siso_stage1()
    bs, G = _bounds_over_seeds(siso_table10(), [_signal(lay, 0.7)], d, 3, None)
    c = coverage(bs, G)
    assert bs[0].cycles == 2 and np.all(bs[0].dof[bs[0].defined] == 2)  # F(2, 2) = 19: small-sample quantile
    assert c["elements"] == SEEDS * d.ns
    assert 0.93 <= c["element"] <= 0.97, c
    assert c["joint"] >= 0.94, c


def test_coverage_jacobsen_skogestad_stage1_zippered():
    d, lay = _stage1()
    bs, G = _bounds_over_seeds(jacobsen_skogestad(), [_signal(lay, 0.4)], d, 3, NOISE_VARIANCE, seeds=QUICK_SEEDS)
    c = coverage(bs, G)
    assert c["elements"] == QUICK_SEEDS * 2 * 2 * d.ns  # each column on its own 78 lines: 31200 elements
    assert c["joints"] == 0  # zippered: no line carries a full matrix
    assert 0.93 <= c["element"] <= 0.97, c


def test_coverage_jacobsen_skogestad_stage3a_modified_zippered():
    d, lay = _stage3a()
    bs, G = _bounds_over_seeds(jacobsen_skogestad(), [_signal(lay, 14.0)], d, 15, NOISE_VARIANCE, seeds=QUICK_SEEDS)
    c = coverage(bs, G)
    assert bs[0].cycles == 14
    # the correlated lines carry one direction: unresolved from one record, so undefined (not guessed)
    corr = np.array([ln.index for ln in lay.lines if len(ln.channels) > 1])
    assert not bs[0].defined[np.isin(bs[0].estimate.indices, corr)].any()
    assert 0.93 <= c["element"] <= 0.97, c


def test_coverage_joint_where_every_element_shares_the_lines():
    """Two Stage 3a records with orthogonal directions resolve the correlated lines: full matrices there."""
    d, lay = _stage3a(V2)
    _, lay_b = _stage3a(np.array([V2[1], -V2[0]]))
    bs, G = _bounds_over_seeds(jacobsen_skogestad(), [_signal(lay, 14.0), _signal(lay_b, 14.0)], d, 8,
                               NOISE_VARIANCE)
    c = coverage(bs, G)
    assert c["joints"] == SEEDS * (d.ns * 2 // 3)
    assert 0.93 <= c["element"] <= 0.97, c
    assert c["joint"] >= 0.94, c


# ----------------------------------------------------------------------------------- formulas, exactly
def _siso_record(seed=0, cycles=4):
    d, lay = _siso_stage1()
    r = run_experiment(siso_table10(), _signal(lay, 0.7), cycles=cycles, skip=0, T=d.T)
    y = r.extra("y_clean") + np.random.default_rng(seed).normal(0, 0.05, r.extra("y_clean").shape)
    return d, r.u, y


def test_etfe_radius_is_4_32_with_the_index_slips_corrected():
    """rho = 2 |W|^2 / (alpha K Ns) F(2, 2K - 2), |W|^2 = sum |Y - Ybar|^2 / (Ns (K - 1)), alpha = 2 Phi_u / Ns."""
    d, u, y = _siso_record(cycles=5)
    b = etfe_bounds(u, y, d.Ns, d.T, level=0.9, skip_cycles=1)
    K, Ns = 4, d.Ns
    U = np.fft.rfft(u.reshape(5, Ns)[1:], axis=1)[:, b.estimate.indices]
    Y = np.fft.rfft(y.reshape(5, Ns)[1:], axis=1)[:, b.estimate.indices]
    W2 = np.sum(np.abs(Y - Y.mean(axis=0)) ** 2, axis=0) / (Ns * (K - 1))
    alpha = 2 * (np.abs(U[0]) ** 2 / Ns) / Ns
    rho = 2 * W2 / (alpha * K * Ns) * stats.f.ppf(0.9, 2, 2 * K - 2)
    np.testing.assert_allclose(b.radius[:, 0, 0] ** 2, rho, rtol=1e-9)
    np.testing.assert_allclose(b.estimate.response[:, 0, 0], Y.mean(axis=0) / U[0], rtol=1e-9)
    # (4.1) from the same spectra: sigma^2 |W|^2 = W2 (DFT convention), Phi_u = |U|^2 / Ns, nu = 2(K - 1)
    np.testing.assert_allclose(circle_radius(W2, np.abs(U[0]) ** 2 / Ns, K, 2 * K - 2, 0.9), b.radius[:, 0, 0],
                               rtol=1e-9)
    np.testing.assert_allclose(b.multiplicative()[:, 0, 0], b.radius[:, 0, 0] / np.abs(b.estimate.response[:, 0, 0]))


def test_fisher_quantiles_and_the_large_nu_approximation():
    # closed form of F(2, nu): nu/2 ((1 - level)^(-2/nu) - 1)
    for nu in (2, 4, 26, 120, 1000):
        assert fisher_quantile(0.95, nu) == pytest.approx(nu / 2 * (0.05 ** (-2 / nu) - 1), rel=1e-9)
    assert fisher_quantile(0.95, 2) == pytest.approx(19.0)
    assert fisher_quantile(0.95, 120) > F_LARGE_NU > fisher_quantile(0.95, 10 ** 7)  # "F <= 3" is approximate
    assert normal_quantile(0.95) == pytest.approx(1.959964, abs=1e-6)
    assert normal_quantile(0.999) == pytest.approx(3.2905, abs=1e-4)


@pytest.mark.parametrize("stage, K, lags, expected", [("1", 2, 256, 42.8), ("3a", 14, 128, 18.4)])
def test_spa_literal_against_corrected_at_table11_sizes(stage, K, lags, expected):
    """(4.39) as printed carries an extra 1/Ns: its radius is sqrt(K Ns / (K - 1)) times smaller."""
    d, lay = _stage1() if stage == "1" else _stage3a()
    u0 = _signal(lay, 0.4 if stage == "1" else 14.0)
    r = run_experiment(jacobsen_skogestad(), u0, cycles=K + 1, skip=1, T=d.T)
    y = r.extra("y_clean") + np.random.default_rng(3).normal(0, np.sqrt(NOISE_VARIANCE), r.extra("y_clean").shape)
    lines = np.arange(1, 40)
    c = spa_bounds(r.u, y, d.Ns, lags, d.T, skip_cycles=0, lines=lines)
    lit = spa_bounds(r.u, y, d.Ns, lags, d.T, skip_cycles=0, lines=lines, form="literal")
    ratio = c.radius / lit.radius
    np.testing.assert_allclose(ratio, np.sqrt(K * d.Ns / (K - 1)), rtol=1e-10)
    assert ratio.min() == pytest.approx(expected, abs=0.05)
    # the corrected radius from an independent per-cycle computation
    Pk = np.stack([spa(r.u[k * d.Ns:(k + 1) * d.Ns], y[k * d.Ns:(k + 1) * d.Ns], d.Ns, lags, d.T, lines=lines).response
                   for k in range(K)])
    r2 = np.sum(np.abs(Pk - Pk.mean(axis=0)) ** 2, axis=0) / (K * (K - 1)) * stats.f.ppf(0.95, 2, 2 * K - 2)
    np.testing.assert_allclose(c.radius ** 2, r2, rtol=1e-9)
    np.testing.assert_allclose(c.estimate.response, Pk.mean(axis=0), rtol=1e-12)
    assert c.full.all() and np.isfinite(c.joint).all()  # spectral analysis: full matrices on a common grid


def test_arx_literal_carries_an_extra_one_over_n_cycle():
    d, u, y = _siso_record(cycles=5)
    c = arx_bounds(u, y, d.Ns, d.T, na=1, nb=2, skip_cycles=1)
    lit = arx_bounds(u, y, d.Ns, d.T, na=1, nb=2, skip_cycles=1, form="literal")
    np.testing.assert_allclose(c.radius / lit.radius, np.sqrt(4.0), rtol=1e-12)
    # kappa sqrt((na + nb)/(K Ns) Phi_v / Phi_u), from the model's own residual spectra (4.43)
    K, Ns = 4, d.Ns
    U = np.fft.rfft(u.reshape(5, Ns)[1:], axis=1)[:, c.estimate.indices]
    Y = np.fft.rfft(y.reshape(5, Ns)[1:], axis=1)[:, c.estimate.indices]
    G = c.estimate.response[:, 0, 0]
    phi_v = np.mean(np.abs(Y - G * U) ** 2, axis=0) / Ns
    phi_u = np.mean(np.abs(U) ** 2, axis=0) / Ns
    np.testing.assert_allclose(c.radius[:, 0, 0], 1.959964 * np.sqrt(3 / (K * Ns) * phi_v / phi_u), rtol=1e-6)


# ------------------------------------------------------------------------------------- lumped and joint
def test_lumped_frobenius_overbounds_sigma_and_max_does_not():
    rng = np.random.default_rng(0)
    L = 50
    G = rng.normal(size=(L, 2, 2)) + 1j * rng.normal(size=(L, 2, 2))
    r = rng.uniform(0.1, 1.0, (L, 2, 2))
    est = FrequencyResponse(G, np.arange(1, L + 1), 200, 1.0, np.ones((L, 2, 2), bool))
    b = UncertaintyBound(est, r, np.sqrt((r ** 2).sum(axis=(1, 2))), 0.95, 0.95, "test")
    # the worst error inside the circles: aligned phases reach sigma_max = sum over a rank-one pattern
    for _ in range(20):
        ph = np.exp(1j * rng.uniform(0, 2 * np.pi, (L, 2, 2)))
        err = r * ph * rng.uniform(0, 1, (L, 2, 2))
        assert np.all(np.linalg.svd(err, compute_uv=False)[:, 0] <= b.lumped("frobenius") + 1e-12)
    worst = np.ones((1, 2, 2))  # |e_ij| = 1 everywhere: sigma_max = 2, (4.22)'s max gives 1
    assert np.linalg.svd(worst, compute_uv=False)[0, 0] == pytest.approx(2 * b.subset([0]).lumped("max")[0] /
                                                                              r[0].max())


# -------------------------------------------------------------------------------------- full matrices
def test_interpolation_is_exact_on_a_line_in_frequency_and_adds_curvature():
    idx = np.arange(2, 40, 2)
    w = 2 * np.pi * idx / 100
    G = np.zeros((idx.size, 1, 1), complex)
    G[:, 0, 0] = (1 + 2j) * w + 0.5
    est = FrequencyResponse(G, idx, 100, 1.0, np.ones(G.shape, bool))
    b = UncertaintyBound(est, np.zeros(G.shape), np.zeros(idx.size), 0.95, 0.95, "test")
    tgt = np.arange(3, 37, 2)
    bi = interpolate_bounds(b, lines=tgt)
    wt = 2 * np.pi * tgt / 100
    np.testing.assert_allclose(bi.estimate.response[:, 0, 0], (1 + 2j) * wt + 0.5, atol=1e-12)
    np.testing.assert_allclose(bi.radius[:, 0, 0], 0.0, atol=1e-9)
    # a curved element: the interpolation error is covered by the added curvature term
    G2 = np.exp(3j * w)[:, None, None] / (1 + 2 * w[:, None, None])
    b2 = UncertaintyBound(FrequencyResponse(G2, idx, 100, 1.0, np.ones(G.shape, bool)), np.zeros(G.shape),
                          np.zeros(idx.size), 0.95, 0.95, "test")
    bi2 = interpolate_bounds(b2, lines=tgt)
    true = np.exp(3j * wt) / (1 + 2 * wt)
    ok = bi2.defined[:, 0, 0]
    assert ok.sum() == tgt.size
    assert np.all(np.abs(bi2.estimate.response[ok, 0, 0] - true[ok]) <= bi2.radius[ok, 0, 0])
    assert np.all(bi2.radius[ok, 0, 0] > 0)
    # outside the element's span: no extrapolation
    assert not interpolate_bounds(b2, lines=[1, 41]).defined.any()


def test_zippered_bound_needs_an_explicit_policy_for_full_matrices():
    d, lay = _stage1()
    bs, G = _bounds_over_seeds(jacobsen_skogestad(), [_signal(lay, 0.4)], d, 3, NOISE_VARIANCE, seeds=30)
    with pytest.raises(InputError, match="spa_bounds.*interpolate_bounds"):
        bs[0].require_full()
    bi = [interpolate_bounds(b) for b in bs]
    full = bi[0].full
    assert full.sum() >= bi[0].estimate.indices.size - 4  # all but the edges of the spans
    c = coverage([b.subset(full) for b in bi], G[full])
    assert c["element"] >= 0.95 and c["joint"] >= 0.94, c  # the added interpolation error keeps the coverage


# --------------------------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("level", [0.0, 1.0, 1.5, -0.1, float("nan"), "high"])
def test_level_outside_the_open_unit_interval_is_refused(level):
    d, u, y = _siso_record()
    for call in (lambda: etfe_bounds(u, y, d.Ns, d.T, level=level),
                 lambda: spa_bounds(u, y, d.Ns, 20, d.T, level=level),
                 lambda: arx_bounds(u, y, d.Ns, d.T, na=1, nb=2, level=level)):
        with pytest.raises(InputError, match="level"):
            call()


def test_a_single_kept_cycle_is_refused_where_a_spread_is_needed():
    d, u, y = _siso_record(cycles=2)
    with pytest.raises(InputError, match="needs >= 2 kept cycles"):
        etfe_bounds(u, y, d.Ns, d.T, skip_cycles=1)
    with pytest.raises(InputError, match="needs >= 2 kept cycles"):
        spa_bounds(u, y, d.Ns, 20, d.T, skip_cycles=1)


def test_nan_in_the_data_is_refused():
    d, u, y = _siso_record()
    y = y.copy()
    y[7, 0] = np.nan
    for call in (lambda: etfe_bounds(u, y, d.Ns, d.T), lambda: spa_bounds(u, y, d.Ns, 20, d.T),
                 lambda: arx_bounds(u, y, d.Ns, d.T, na=1, nb=2)):
        with pytest.raises(InputError, match="y"):
            call()


def test_bad_form_joint_and_center_are_refused():
    d, u, y = _siso_record()
    with pytest.raises(InputError, match="form"):
        spa_bounds(u, y, d.Ns, 20, d.T, form="printed")
    with pytest.raises(InputError, match="form"):
        arx_bounds(u, y, d.Ns, d.T, form="")
    with pytest.raises(InputError, match="joint"):
        etfe_bounds(u, y, d.Ns, d.T, joint="union")
    with pytest.raises(InputError, match="center"):
        spa_bounds(u, y, d.Ns, 20, d.T, center="median")
    with pytest.raises(InputError, match="one contiguous record"):
        arx_bounds([u, u], [y, y], d.Ns, d.T)
    with pytest.raises(InputError, match="input_spectrum"):
        circle_radius([1.0], [0.0], 2, 2)


# ------------------------------------------------------------------------------------------------ export
def test_to_dict_is_json_with_nulls_where_undefined():
    d, lay = _stage1()
    bs, _ = _bounds_over_seeds(jacobsen_skogestad(), [_signal(lay, 0.4)], d, 3, NOISE_VARIANCE, seeds=1)
    out = json.loads(json.dumps(bs[0].to_dict(), allow_nan=False))
    r = np.array(out["radius"], dtype=object)
    assert r.shape == bs[0].radius.shape
    assert (r == None).sum() == (~bs[0].defined).sum()  # noqa: E711
    assert all(j is None for j in out["joint"])
    assert out["level"] == 0.95 and out["method"] == "etfe" and out["cycles"] == 2
    d2, u, y = _siso_record()
    for b in (spa_bounds(u, y, d2.Ns, 20, d2.T), arx_bounds(u, y, d2.Ns, d2.T, na=1, nb=2),
              interpolate_bounds(etfe_bounds(u, y, d2.Ns, d2.T))):
        json.dumps(b.to_dict(), allow_nan=False)
