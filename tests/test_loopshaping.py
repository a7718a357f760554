"""Robust loopshaping bounds (crident.robust.loopshaping): LFT identities, the SISO closed forms, the
certificate of c_T, the Jacobsen-Skogestad steady-state availability, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crident.errors import InputError
from crident.robust.loopshaping import (
    LoopshapingBounds,
    loopshaping_bounds,
    loopshaping_lft,
    siso_bounds,
)
from crident.robust.ssv import mu_upper
from crident.robust.structure import BlockStructure
from crident.systems import lft as systems_lft
from plants.named import jacobsen_skogestad


def _crandn(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _direct_M(P: np.ndarray, C: np.ndarray, R: np.ndarray, Wp: np.ndarray, Wu: np.ndarray | None) -> np.ndarray:
    """(4.85) with its typos corrected, straight from the loop: rows z = L u, W_u u, W_p y; columns w, d (, d)."""
    lines, n, _ = P.shape
    elements = [(i, j) for j in range(n) for i in range(n)]
    K = len(elements)
    L = np.zeros((lines, K, n), complex)
    E = np.zeros((lines, n, K), complex)
    for k, (i, j) in enumerate(elements):
        L[:, k, j] = R[:, i, j]
        E[:, i, k] = 1.0
    S = np.linalg.inv(np.eye(n) + P @ C)  # y = S (E w + d), u = -C y
    cols = [E, np.broadcast_to(np.eye(n), (lines, n, n))] * 1
    if Wu is not None:
        cols = cols + [np.broadcast_to(np.eye(n), (lines, n, n))]
    EII = np.concatenate(cols, axis=2)
    CS = C @ S
    rows = [-L @ CS @ EII] + ([-Wu @ CS @ EII] if Wu is not None else []) + [Wp @ S @ EII]
    return np.concatenate(rows, axis=1)


@pytest.mark.parametrize("n,with_wu", [(2, True), (2, False), (3, True)])
def test_lft_identities_on_data_and_model(n: int, with_wu: bool) -> None:
    rng = np.random.default_rng(7 + n)
    lines = 6
    Pt = _crandn(rng, lines, n, n)
    Ph = Pt + 0.2 * _crandn(rng, lines, n, n)
    C = _crandn(rng, lines, n, n)
    R = 0.1 + rng.random((lines, n, n))
    Wp = _crandn(rng, lines, n, n)
    Wu = _crandn(rng, lines, n, n) if with_wu else None
    M = _direct_M(Pt, C, R, Wp, Wu)
    St = np.linalg.inv(np.eye(n) + Pt @ C)
    Sh = np.linalg.inv(np.eye(n) + Ph @ C)
    for which, model, T in (("S", None, St), ("H", None, np.eye(n) - St), ("S", Ph, Sh), ("H", Ph, np.eye(n) - Sh)):
        lf = loopshaping_lft(Pt, R, Wp, which=which, W_u=Wu, model=model)
        assert lf.defined.all()
        got = lf.close(T)
        assert np.max(np.abs(got - M)) <= 1e-10 * max(1.0, np.max(np.abs(M)))
        # the same through the systems module's LFT of the stacked N
        N = lf.stacked(1.0)
        assert np.max(np.abs(systems_lft(N, T) - M)) <= 1e-10 * max(1.0, np.max(np.abs(M)))
        BlockStructure(lf.extended_blocks).check_matrix(N)
        if model is None:
            assert not np.any(lf.N22)


def _siso_grid(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    wp = np.linspace(0.03, 0.93, 20)
    lm = np.linspace(0.02, 0.92, 20)
    Wg, Lg = (a.ravel() for a in np.meshgrid(wp, lm))
    p = np.exp(2j * np.pi * rng.random(Wg.size)) * (0.2 + 2 * rng.random(Wg.size))
    w_c = Wg * np.exp(2j * np.pi * rng.random(Wg.size))
    return Wg, Lg, p, w_c


def test_siso_bisection_equals_closed_forms_on_20x20_grid() -> None:
    rng = np.random.default_rng(3)
    Wg, Lg, p, w_c = _siso_grid(rng)
    b = loopshaping_bounds(p[:, None, None], (Lg * np.abs(p))[:, None, None], w_c, rtol=1e-8, mu_tol=1e-10)
    c_H, c_S = siso_bounds(Wg, Lg)
    for k, ref in (("S", c_S), ("H", c_H)):
        assert np.all(b.status[k] == "available")
        assert b.converged[k].all()
        rel = np.abs(b.c[k] / ref - 1)
        assert rel.max() <= 1e-6, (k, rel.max())
        assert np.all(b.mu_at_c[k] <= 1.0)
    # the availability: mu(N11^S) = l_m and mu(N11^H) = |w_P| (one block each)
    assert np.allclose(b.mu_N11["S"], Lg, rtol=1e-8)
    assert np.allclose(b.mu_N11["H"], Wg, rtol=1e-8)


def test_siso_unavailable_where_the_closed_form_has_no_bound() -> None:
    p = np.array([1.0, 0.5j, 2.0])
    lm = np.array([0.2, 1.3, 0.1])
    wp = np.array([1.1, 0.3, 0.2])
    b = loopshaping_bounds(p[:, None, None], (lm * np.abs(p))[:, None, None], wp, rtol=1e-6, mu_tol=1e-9)
    assert b.status["H"].tolist() == ["unavailable", "available", "available"]
    assert b.status["S"].tolist() == ["available", "unavailable", "available"]
    assert np.isclose(b.mu_N11["H"][0], 1.1, rtol=1e-8) and np.isclose(b.mu_N11["S"][1], 1.3, rtol=1e-8)
    assert np.isnan(b.c_H[0]) and np.isnan(b.c_S[1])


def _js_lines(lines: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    w = np.logspace(-3, -0.5, lines)
    G = jacobsen_skogestad().frequency_response(w)
    s = 1j * w
    Wp = (0.25 * s + 0.001) / (s + 1e-9)
    R = 0.001 * (1.0 + 0.5 * np.arange(4).reshape(2, 2))[None] * np.ones((lines, 1, 1))
    return w, G, Wp, R


def test_random_T_below_099_c_keeps_the_closed_loop_upper_bound_below_one() -> None:
    rng = np.random.default_rng(11)
    w, G, Wp, R = _js_lines(5)
    Gh = G * (1 + 0.02 * _crandn(rng, *G.shape))
    for model in (None, Gh):
        b = loopshaping_bounds(G, R, Wp, model=model, rtol=1e-3, mu_tol=1e-6, lower=False)
        for k in ("S", "H"):
            lf = loopshaping_lft(G, R, Wp, which=k, model=model)
            ok = np.flatnonzero(b.status[k] == "available")
            assert ok.size >= 3
            per = 250 // ok.size + 1  # 250 per (T, data/model) case: 1000 in all
            idx = np.repeat(ok, per)[:250]
            T = _crandn(rng, idx.size, 2, 2)
            T *= (0.99 * b.c[k][idx] * rng.random(idx.size) ** 0.2 / np.linalg.norm(T, 2, axis=(1, 2)))[:, None, None]
            if k == "S" and model is None:  # also T on the sphere sigma_max = 0.99 c exactly
                T[::2] *= (0.99 * b.c[k][idx[::2]] / np.linalg.norm(T[::2], 2, axis=(1, 2)))[:, None, None]
            M = lf.N11[idx] + lf.N12[idx] @ T @ np.linalg.solve(np.eye(2) - lf.N22[idx] @ T, lf.N21[idx])
            up = mu_upper(M, lf.blocks, tol=1e-4)[0]
            assert up.max() < 1.0, (k, model is None, up.max())
            if model is not None:
                assert np.all(b.c[k][ok] * np.linalg.norm(lf.N22[ok], 2, axis=(1, 2)) < 1.0)


@pytest.mark.parametrize("l_el,expect", [(0.0065, "available"), (0.0075, "unavailable")])
def test_jacobsen_skogestad_steady_state_availability(l_el: float, expect: str) -> None:
    G0 = jacobsen_skogestad().gain()
    predicted = l_el * np.abs(G0).sum() / abs(np.linalg.det(G0))
    b = loopshaping_bounds(G0[None], np.full((1, 2, 2), l_el), np.array([0.25]), which=("S",), mu_tol=1e-8)
    assert np.isclose(b.mu_N11["S"][0], predicted, rtol=1e-5), (b.mu_N11["S"][0], predicted)
    assert b.status["S"][0] == expect
    if expect == "available":
        assert 0 < b.c_S[0] < np.inf and b.mu_at_c["S"][0] <= 1.0
    else:
        assert np.isnan(b.c_S[0])


def test_singular_response_is_flagged_per_line_not_raised() -> None:
    w, G, Wp, R = _js_lines(4)
    Gs = G.copy()
    Gs[1] = np.array([[1.0, 2.0], [2.0, 4.0]])
    b = loopshaping_bounds(Gs, R, Wp, rtol=1e-3)
    for k in ("S", "H"):
        assert b.status[k][1] == "undefined" and np.isnan(b.c[k][1])
        assert np.all(b.status[k][[0, 2, 3]] != "undefined")
    # on a model: H^ needs P^^-1 only, S^ needs P~^-1 only
    Ph = G.copy()
    Ph[2] = np.array([[1.0, 1.0], [1.0, 1.0]])
    lf_h = loopshaping_lft(G, R, Wp, which="H", model=Ph)
    lf_s = loopshaping_lft(G, R, Wp, which="S", model=Ph)
    assert lf_h.defined.tolist() == [True, True, False, True]
    assert lf_s.defined.all()


def test_bad_input_is_refused() -> None:
    w, G, Wp, R = _js_lines(3)
    Gn = G.copy()
    Gn[1, 0, 1] = np.nan
    with pytest.raises(InputError, match="response must be finite"):
        loopshaping_bounds(Gn, R, Wp)
    Rn = R.copy()
    Rn[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="radii"):
        loopshaping_bounds(G, Rn, Wp)
    with pytest.raises(InputError, match="radii must be >= 0"):
        loopshaping_bounds(G, -R, Wp)
    with pytest.raises(InputError, match="square"):
        loopshaping_bounds(np.ones((3, 2, 3)), np.ones((3, 2, 3)), Wp)
    with pytest.raises(InputError, match="W_p"):
        loopshaping_bounds(G, R, np.ones(5))
    with pytest.raises(InputError, match="which"):
        loopshaping_bounds(G, R, Wp, which=("T",))
    with pytest.raises(InputError, match="rtol"):
        loopshaping_bounds(G, R, Wp, rtol=0.0)
    with pytest.raises(InputError, match="model"):
        loopshaping_bounds(G, R, Wp, model=G[:2])
    with pytest.raises(InputError, match="l_m"):
        siso_bounds(0.5, -0.1)


def test_unconverged_optimiser_never_counts_as_a_pass() -> None:
    w, G, Wp, R = _js_lines(4)
    full = loopshaping_bounds(G, R, Wp, rtol=1e-3)
    # the bracket cannot close in two evaluations: reported unconverged, the bound is still certified
    short = loopshaping_bounds(G, R, Wp, rtol=1e-3, max_steps=2)
    for k in ("S", "H"):
        av = short.status[k] == "available"
        assert av.any() and not short.converged[k][av].any()
        assert np.all(short.mu_at_c[k][av] <= 1.0)
        assert np.all(short.c[k][av] <= full.c_fail[k][av])
    # upper bounds stopped after one level update: no line is reported available from them
    starved = loopshaping_bounds(G, R, Wp, rtol=1e-3, mu_max_outer=1, mu_tol=1e-12, lower=False)
    for k in ("S", "H"):
        bad = ~starved.converged[k]
        assert bad.any()
        ok_st = np.isin(starved.status[k], ("available", "unbounded"))
        assert np.all(np.isnan(starved.c[k][starved.status[k] == "not_converged"]))
        assert np.all(starved.mu_at_c[k][ok_st & np.isfinite(starved.c[k])] <= 1.0)


def test_unbounded_where_T_does_not_enter_and_w_p_zero_closed_forms() -> None:
    # SISO with w_P = 0: c_H = 1 / l_m and c_S = (1 - l_m) / l_m; on a line with a zero radius T enters
    # nothing (N12 = 0): unbounded
    p = np.array([[[1.0 + 0.5j]], [[0.4 - 1j]]])
    R = np.array([[[0.0]], [[0.3 * abs(0.4 - 1j)]]])
    b = loopshaping_bounds(p, R, np.zeros(2), c_max=1e4, rtol=1e-7, mu_tol=1e-10)
    assert b.status["H"].tolist() == ["unbounded", "available"]
    assert np.isinf(b.c_H[0]) and np.isclose(b.c_H[1], 1 / 0.3, rtol=1e-6)
    assert b.status["S"].tolist() == ["unbounded", "available"]
    assert np.isclose(b.c_S[1], (1 - 0.3) / 0.3, rtol=1e-6)
    assert not b.det_flag["S"].any() and np.all(np.isinf(b.t_singular["S"]))
    assert b.converged["S"].all() and b.converged["H"].all()


def test_export_plot_and_satisfied(tmp_path) -> None:
    w, G, Wp, R = _js_lines(6)
    G[2] = np.array([[1.0, 2.0], [2.0, 4.0]])
    b = loopshaping_bounds(G, R, Wp, frequencies=w, rtol=1e-3)
    assert isinstance(b, LoopshapingBounds)
    d = json.loads(json.dumps(b.to_dict(), allow_nan=False))
    assert d["S"]["status"][2] == "undefined" and d["S"]["c"][2] is None
    assert d["frequencies"] == pytest.approx(w.tolist())
    T = np.zeros((6, 2, 2), complex)
    sat = b.satisfied("S", T)
    assert sat.tolist() == np.isin(b.status["S"], ("available", "unbounded")).tolist()
    big = np.broadcast_to(np.eye(2) * 1e6, (6, 2, 2))
    assert not b.satisfied("S", big).any()
    out = tmp_path / "ls.png"
    assert len(b.plot(out, sigma={"S": np.full(6, 0.01)}).axes) == 3
    assert out.exists() and out.stat().st_size > 1000
    b.to_json(tmp_path / "ls.json")
    assert json.loads((tmp_path / "ls.json").read_text())["which"] == ["S", "H"]


def test_frequency_response_input_and_undefined_elements() -> None:
    from crident.frequency.response import FrequencyResponse

    plant = jacobsen_skogestad()
    idx, Ns, T = np.array([1, 3, 9, 27]), 316, 8.0
    G = plant.line_response(idx, Ns, T)
    fr = FrequencyResponse(G, idx, Ns, T, np.ones(G.shape, bool), method="spa")
    R = np.full(G.shape, 0.001)
    Wp = 0.3 * np.ones(4)
    b = loopshaping_bounds(fr, R, Wp, which=("S",), rtol=1e-3)
    assert np.allclose(b.frequencies, fr.frequencies)
    ref = loopshaping_bounds(G, R, Wp, which=("S",), rtol=1e-3)
    assert np.array_equal(b.status["S"], ref.status["S"]) and np.allclose(b.c_S, ref.c_S, equal_nan=True)
    defined = np.ones(G.shape, bool)
    defined[2, 1, 0] = False  # an element the data do not define (nan in the response): refused
    with pytest.raises(InputError, match=r"response must be finite.*lines \[2\]"):
        loopshaping_bounds(FrequencyResponse(G, idx, Ns, T, defined), R, Wp)


def test_model_bound_stays_inside_the_well_posed_set_and_ill_posed_T_is_flagged() -> None:
    # SISO model error e = (p~ - p^)/p~: N22 = e for S^, so c_S < 1/|e| (where 1 - e S^ can vanish)
    pt = np.ones((3, 1, 1), complex)
    ph = np.array([[[0.5]], [[0.9]], [[0.5 + 0.5j]]])
    b = loopshaping_bounds(pt, np.full((3, 1, 1), 1e-4), np.full(3, 1e-4), model=ph, rtol=1e-6, mu_tol=1e-10)
    e = (pt - ph)[:, 0, 0] / pt[:, 0, 0]
    assert np.allclose(b.t_singular["S"], 1 / np.abs(e))
    assert np.all(b.c_S < b.t_singular["S"]) and np.all(b.c_S > 0.99 * b.t_singular["S"])
    assert not b.det_flag["S"].any()
    T = (1 / e)[:, None, None]  # 1 - e T = 0
    assert b.ill_posed("S", T).all()
    assert not b.ill_posed("S", 0.99 * b.c_S[:, None, None] * np.ones((3, 1, 1))).any()
    assert not b.satisfied("S", T).any()


def test_lumped_radius_identity_and_it_is_the_more_conservative_bound() -> None:
    rng = np.random.default_rng(5)
    w, G, Wp, R = _js_lines(6)
    lines = G.shape[0]
    C = _crandn(rng, lines, 2, 2)
    lf = loopshaping_lft(G, np.full(lines, 0.01), Wp, which="S")
    assert lf.blocks.tolist() == [[2, 2], [2, 2]]
    S = np.linalg.inv(np.eye(2) + G @ C)
    EII = np.concatenate([np.broadcast_to(np.eye(2), (lines, 2, 2))] * 2, axis=2)
    M = np.concatenate([-0.01 * C @ S @ EII, Wp[:, None, None] * S @ EII], axis=1)  # L = l I, E = I
    assert np.max(np.abs(lf.close(S) - M)) <= 1e-10 * np.max(np.abs(M))
    # |p_ij - p~_ij| <= r_ij implies sigma_max(P - P~) <= ||R||_F: the lumped set contains the elementwise one
    el = loopshaping_bounds(G, R, Wp, rtol=1e-4, lower=False)
    lump = loopshaping_bounds(G, np.linalg.norm(R, axis=(1, 2)), Wp, rtol=1e-4, lower=False)
    for k in ("S", "H"):
        both = (el.status[k] == "available") & (lump.status[k] == "available")
        assert both.any()
        assert np.all(lump.c[k][both] <= el.c_fail[k][both])
        assert np.all(el.mu_N11[k] <= lump.mu_N11[k] * (1 + 1e-4))
