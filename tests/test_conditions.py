"""Robustness conditions (crident.robust.conditions): the weights, the unstructured RS conditions against the
perturbations that break them, the RP sums against random plants of the set, and the structured tests on the
N-Delta interconnection (mu) against closed forms and their certificates."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.plants import jacobsen_skogestad

from crident.errors import InputError
from crident.estimation import run_experiment
from crident.robust import (
    braatz_bounds,
    etfe_bounds,
    input_weight,
    loop_lines,
    multiplicative_from_additive,
    nominal_performance,
    performance_weight,
    robust_performance,
    robust_stability,
    rp_interconnection,
    siso_rp_measure,
    spa_bounds,
    structured_rp,
    structured_rs,
    weight_4_116,
)
from crident.signals import guidelines, layouts
from crident.signals.synthesis import synthesize

RNG = np.random.default_rng(11)


def _random_loop(n=40, p=2, m=2, scale=1.0, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, p, m)) + 1j * rng.normal(size=(n, p, m))
    C = scale * (rng.normal(size=(n, m, p)) + 1j * rng.normal(size=(n, m, p)))
    return loop_lines(P, C, w=np.geomspace(1e-3, 1.0, n))


def _rand_delta(rng, shape, smax):
    """Random complex matrices with sigma_max exactly ``smax`` per line."""
    D = rng.normal(size=shape) + 1j * rng.normal(size=shape)
    return D * (smax / np.linalg.svd(D, compute_uv=False)[:, :1])[:, :, None]


# ---------------------------------------------------------------------------------------------- weights
def test_weights_4_63_4_65_and_4_116():
    W = weight_4_116()
    assert (W.b1, W.b0, W.a1, W.a0) == pytest.approx((0.25, 0.001, 1.0, 1e-9))
    assert abs(W.frequency_response(1e-12)) == pytest.approx(1e6, rel=1e-3)  # |S(0)| <= eps = 1e-6
    assert abs(W.frequency_response(1e9)) == pytest.approx(0.25, rel=1e-6)  # 1/M_s
    wP = performance_weight(2.0, 0.1)  # (4.6) with A = 0: (s/2 + 0.1)/s
    w = np.geomspace(1e-3, 10, 7)
    np.testing.assert_allclose(wP.frequency_response(w), (1j * w / 2 + 0.1) / (1j * w), rtol=1e-14)
    Wu = input_weight(2.0, 0.05, 0.1)
    assert abs(Wu.frequency_response(0.0)) == pytest.approx(0.5)  # 1/M_u
    assert abs(Wu.frequency_response(1e9)) == pytest.approx(10.0, rel=1e-6)  # 1/eps_1
    np.testing.assert_allclose(W.on_lines([3, 5], 316, 8.0), W.frequency_response(2 * np.pi * np.array([3, 5]) / 2528))
    json.dumps(W.to_dict())
    with pytest.raises(InputError, match="Ms"):
        performance_weight(0.0, 0.1)
    with pytest.raises(InputError, match="eps1"):
        input_weight(2.0, 0.1, -1.0)


# -------------------------------------------------------------------------------- unstructured RS
def _perturbed_plant(loop, ell, Delta, kind):
    P = loop.P
    if kind == "additive":
        return P + ell[:, None, None] * Delta
    if kind == "output":
        return (np.eye(P.shape[1]) + ell[:, None, None] * Delta) @ P
    return P @ (np.eye(P.shape[2]) + ell[:, None, None] * Delta)


@pytest.mark.parametrize("kind", ["additive", "output", "input"])
def test_rs_value_is_the_inverse_of_the_smallest_destabilising_perturbation(kind):
    loop = _random_loop(scale=0.3)
    ell = np.full(loop.lines, 0.8)
    rs = robust_stability(loop, ell, kind)
    Mx = {"additive": loop.CS, "output": loop.H, "input": loop.CS @ loop.P}[kind]
    U, s, Vh = np.linalg.svd(ell[:, None, None] * Mx)
    # Delta = -v1 u1^H / sigma_1 makes I + (perturbed P) C singular, with sigma(Delta) = 1 / value
    D = -np.einsum("li,lj->lij", Vh[:, 0].conj(), U[:, :, 0].conj()) / s[:, :1, None]
    Pp = _perturbed_plant(loop, ell, D, kind)
    smin = np.linalg.svd(np.eye(2) + Pp @ loop.C, compute_uv=False)[:, -1]
    np.testing.assert_allclose(smin, 0.0, atol=1e-10)
    np.testing.assert_allclose(np.linalg.svd(D, compute_uv=False)[:, 0], 1 / rs.values, rtol=1e-10)
    assert 0 < rs.holds.sum() < loop.lines  # both kinds of lines are present
    # within the set (sigma(Delta) <= 1) on lines where the condition holds, the loop never becomes singular
    for _ in range(30):
        Dr = _rand_delta(RNG, (loop.lines, 2, 2), 1.0)
        smin = np.linalg.svd(np.eye(2) + _perturbed_plant(loop, ell, Dr, kind) @ loop.C, compute_uv=False)[:, -1]
        assert np.all(smin[rs.holds] > 1e-9)


def test_input_condition_4_55_is_conservative():
    loop = _random_loop(scale=0.3, seed=2)
    ell = np.full(loop.lines, 0.2)
    exact = robust_stability(loop, ell, "input")
    cons = robust_stability(loop, ell, "input", conservative=True)
    assert np.all(cons.values >= exact.values * (1 - 1e-12))


def test_multiplicative_from_additive_overbounds():
    loop = _random_loop(seed=3)
    la = np.full(loop.lines, 0.1)
    lo = multiplicative_from_additive(loop.P, la)
    for _ in range(20):
        D = _rand_delta(RNG, (loop.lines, 2, 2), 0.1)
        assert np.all(np.linalg.svd(D @ np.linalg.inv(loop.P), compute_uv=False)[:, 0] <= lo * (1 + 1e-12))


# ------------------------------------------------------------------------------------ unstructured RP
@pytest.mark.parametrize("with_wu", [False, True])
def test_rp_sum_4_71_bounds_every_plant_of_the_set(with_wu):
    loop = _random_loop(scale=0.2, seed=4)
    Wp = np.full(loop.lines, 0.3 + 0.1j)
    Wu = np.full(loop.lines, 0.05) if with_wu else None
    ell = np.full(loop.lines, 0.3)
    rp = robust_performance(loop, ell, Wp, Wu, "additive")
    assert rp.holds.any()
    np.testing.assert_allclose(rp.values, sum(rp.terms.values()))
    wp, wu = np.abs(Wp), (np.abs(Wu) if with_wu else 0.0)
    for _ in range(50):
        Pp = loop.P + ell[:, None, None] * _rand_delta(RNG, (loop.lines, 2, 2), RNG.uniform(0, 1))
        Sp = np.linalg.inv(np.eye(2) + Pp @ loop.C)
        perf = wp * np.linalg.svd(Sp, compute_uv=False)[:, 0] + wu * np.linalg.svd(loop.C @ Sp, compute_uv=False)[:, 0]
        assert np.all(perf[rp.holds] < 1.0)
    nominal = nominal_performance(loop, Wp, Wu)
    assert np.all(nominal.values <= rp.values)


# ------------------------------------------------------------------------------------------ structured
def test_lumped_structured_rs_is_the_unstructured_additive_condition():
    loop = _random_loop(scale=0.3, seed=5)
    la = np.full(loop.lines, 0.5)
    st = structured_rs(loop, la, "lumped")
    np.testing.assert_allclose(st.upper, robust_stability(loop, la).values, rtol=1e-8)
    np.testing.assert_allclose(st.lower, st.upper, rtol=1e-6)


def test_elementwise_rs_certificate_destabilises_a_plant_of_the_set():
    loop = _random_loop(scale=0.3, seed=6)
    r = RNG.uniform(0.2, 0.6, (loop.lines, 2, 2))
    st = structured_rs(loop, r)
    lumped = structured_rs(loop, np.sqrt((r ** 2).sum(axis=(1, 2))), "lumped")
    assert np.all(st.upper <= lumped.upper * (1 + 1e-8))  # the structure is never worse than the Frobenius block
    assert np.all(st.lower <= st.upper * (1 + 1e-8))
    # the lower bound's Delta (4 scalars, ||Delta|| = 1/lower) gives P = P~ + E Delta L with I + P C singular
    D = st.mu_result.Delta  # (lines, 4, 4), diagonal
    ok = st.lower > 0
    d = np.einsum("lii->li", D)  # delta_11, delta_21, delta_12, delta_22 (column-major, (4.20))
    err = np.stack([np.stack([d[:, 0] * r[:, 0, 0], d[:, 2] * r[:, 0, 1]], -1),
                    np.stack([d[:, 1] * r[:, 1, 0], d[:, 3] * r[:, 1, 1]], -1)], 1)
    Pp = loop.P + err
    smin = np.linalg.svd(np.eye(2) + Pp @ loop.C, compute_uv=False)[:, -1]
    np.testing.assert_allclose(smin[ok], 0.0, atol=1e-7)
    np.testing.assert_allclose(np.abs(d[ok]).max(axis=1), 1 / st.lower[ok], rtol=1e-6)


def test_rp_interconnection_is_4_86():
    loop = _random_loop(scale=0.3, seed=7)
    r = RNG.uniform(0.1, 0.4, (loop.lines, 2, 2))
    Wp, Wu = weight_4_116(), input_weight(2.0, 0.05, 0.1)
    ic = rp_interconnection(loop, r, Wp, Wu)
    n = loop.lines
    L = np.zeros((n, 4, 2))
    L[:, 0:2, 0], L[:, 2:4, 1] = r[:, :, 0], r[:, :, 1]
    E = np.tile(np.eye(2), (1, 2))
    wp = Wp.frequency_response(loop.w)[:, None, None]
    wu = Wu.frequency_response(loop.w)[:, None, None]
    CS, S = loop.CS, loop.S
    I2 = np.broadcast_to(np.eye(2), (n, 2, 2))
    right = np.concatenate([np.broadcast_to(E, (n, 2, 4)), I2, I2], axis=2)  # [E I I]
    M = np.concatenate([-L @ CS, -wu * CS, wp * S], axis=1) @ right
    np.testing.assert_allclose(ic.M, M, atol=1e-12)
    assert ic.blocks.tolist() == [[1, 1]] * 4 + [[2, 2], [2, 2]]
    assert ic.labels == ("delta_11", "delta_21", "delta_12", "delta_22", "Delta_u", "Delta_p")


def test_siso_rp_mu_equals_4_3_and_the_sum_4_71():
    n = 30
    p = RNG.normal(size=n) + 1j * RNG.normal(size=n)
    c = RNG.normal(size=n) + 1j * RNG.normal(size=n)
    lm = RNG.uniform(0, 1, n)
    wp = RNG.normal(size=n) + 1j * RNG.normal(size=n)
    loop = loop_lines(p[:, None, None], c[:, None, None])
    st = structured_rp(loop, (lm * np.abs(p))[:, None, None], wp)
    closed = siso_rp_measure(p, c, lm, wp)
    np.testing.assert_allclose(st.upper, closed, rtol=1e-7)
    np.testing.assert_allclose(robust_performance(loop, lm * np.abs(p), wp).values, closed, rtol=1e-12)
    eta_b, eps_b = braatz_bounds(lm, wp)
    eps, eta = 1 / (1 + p * c), p * c / (1 + p * c)
    both = (np.abs(eta) < eta_b) & (np.abs(eps) < eps_b)
    assert np.all(closed[both] < 1)  # (4.5) is sufficient for mu* < 1


def test_structured_tests_on_identified_jacobsen_skogestad():
    """A bound from data (spectral analysis on a common grid, every element) through RS and RP."""
    d = guidelines.zippered_design(15, 67, 2, 3, 2, T=8)
    lay = layouts.modified_zippered(2, d.Ns, d.T, d.ns, gamma=69.45, direction=[-0.707, -0.7072], hf=0.1)
    u = synthesize(lay, "schroeder")
    u *= 14 / np.abs(u).max(axis=0)
    plant = jacobsen_skogestad()
    r = run_experiment(plant, u, cycles=6, skip=1, T=d.T)
    y = r.extra("y_clean") + np.random.default_rng(0).normal(0, np.sqrt(1e-3), r.extra("y_clean").shape)
    b = spa_bounds(r.u, y, d.Ns, 128, d.T, skip_cycles=0, lines=np.arange(1, 40))
    G0 = plant.gain()
    w = b.frequencies
    C = 0.002 / (1j * w)[:, None, None] * np.linalg.inv(G0)[None]  # integral decoupling control
    loop = loop_lines(b, C)
    el = structured_rs(loop, b)
    lu = structured_rs(loop, b, "lumped")
    assert np.all(el.upper <= lu.upper * (1 + 1e-8))
    np.testing.assert_allclose(lu.upper, robust_stability(loop, b).values, rtol=1e-8)
    rp = structured_rp(loop, b, weight_4_116())
    assert rp.upper.shape == (39,) and np.all(rp.upper >= el.upper * (1 - 1e-8))
    json.dumps(rp.to_dict(), allow_nan=False)
    json.dumps(robust_performance(loop, b, weight_4_116()).to_dict(), allow_nan=False)


def test_loop_of_a_controller_object_is_the_systems_loop():
    """``loop_lines(response, controller)`` uses the controller's ``Ky``: the same S as crident.systems."""
    from crident.control import pi_controller
    from crident.frequency import FrequencyResponse
    from crident.systems import sensitivities

    plant = jacobsen_skogestad()
    K = pi_controller(plant, lam=200.0, tau=194.0, T=8.0)
    idx, Ns = np.arange(1, 60), 316
    G = plant.line_response(idx, Ns, 8.0)
    loop = loop_lines(FrequencyResponse(G, idx, Ns, 8.0, np.ones(G.shape, bool)), K)
    ref = sensitivities(plant, K, lines=(idx, Ns), T=8.0)
    np.testing.assert_allclose(loop.S, ref.S, atol=1e-9)
    np.testing.assert_allclose(loop.H, ref.T, atol=1e-9)
    ic = rp_interconnection(loop, np.full(idx.size, 0.01), weight_4_116(), structure="lumped")
    json.dumps(ic.to_dict(), allow_nan=False)


# -------------------------------------------------------------------------------------------- refusals
def test_refusals_name_the_parameter():
    loop = _random_loop(n=5)
    with pytest.raises(InputError, match="kind"):
        robust_stability(loop, np.ones(5), "multiplicative")
    with pytest.raises(InputError, match="structure"):
        structured_rs(loop, np.ones(5), "diagonal")
    with pytest.raises(InputError, match="Wp"):
        structured_rp(loop, np.ones((5, 2, 2)), None)
    with pytest.raises(InputError, match="bound"):
        robust_stability(loop, np.ones(4))
    with pytest.raises(InputError, match="bound"):
        structured_rs(loop, -np.ones((5, 2, 2)))
    P = loop.P.copy()
    P[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="P must be finite"):
        loop_lines(P, loop.C)
    with pytest.raises(InputError, match="C must have shape"):
        loop_lines(loop.P, loop.C[:, :1])


def test_a_zippered_bound_is_refused_until_a_full_matrix_policy_is_chosen():
    d = guidelines.zippered_design(15, 194, 2, 3, 2, T=8)
    lay = layouts.zippered(2, d.Ns, d.T, d.ns, hf=0.1)
    u = synthesize(lay, "schroeder")
    r = run_experiment(jacobsen_skogestad(), 0.4 * u / np.abs(u).max(axis=0), cycles=3, skip=1, T=d.T)
    y = r.extra("y_clean") + np.random.default_rng(1).normal(0, 0.03, r.extra("y_clean").shape)
    b = etfe_bounds(r.u, y, d.Ns, d.T, skip_cycles=0)
    C = np.broadcast_to(np.eye(2), (b.radius.shape[0], 2, 2))
    with pytest.raises(InputError, match="interpolate_bounds"):
        robust_stability(loop_lines(np.nan_to_num(b.estimate.response), C), b)
