"""Tests of the Pólya / Levenberg-Marquardt minimum crest-factor driver (crident.solvers.polya)."""

from __future__ import annotations

import numpy as np
import pytest
from crident.solvers.polya import (
    PolyaResult,
    _Component,
    channel_components,
    chirp_phases,
    crest_factors,
    p_schedule,
    polya_min_cf,
)
from scipy.optimize import minimize

from crident.signals.layout import Layout, Line


# ------------------------------------------------------------------------------------- layouts
def zippered(Ns: int, m: int, ns: int, nsec: int = 0, amp_sec: float = 0.1) -> Layout:
    """Standard zippered layout: channel j has primary lines j+1+m*k (k < ns), then secondary ones."""
    lines = []
    for j in range(m):
        for k in range(ns):
            lines.append(Line(j + 1 + m * k, "primary", (j,), (1.0,), (0.0,)))
        for k in range(ns, ns + nsec):
            lines.append(Line(j + 1 + m * k, "secondary", (j,), (amp_sec,), (0.0,)))
    return Layout(Ns=Ns, T=1.0, channels=m, lines=tuple(lines), kind="zippered")


def flat(Ns: int, n: int) -> Layout:
    """One channel, harmonics 1..n of equal amplitude."""
    return Layout(Ns=Ns, T=1.0, channels=1, lines=tuple(Line(k + 1, "primary", (0,), (1.0,), (0.0,))
                                                       for k in range(n)))


def correlated(Ns: int, n: int, seed: int = 0) -> Layout:
    """Two channels; every line drives both, with channel-1 amplitude and offset drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    lines = tuple(
        Line(k + 1, "correlated", (0, 1), (1.0, float(a)), (0.0, float(o)))
        for k, (a, o) in enumerate(zip(rng.uniform(0.5, 1.5, n), rng.uniform(0, 2 * np.pi, n), strict=True))
    )
    return Layout(Ns=Ns, T=1.0, channels=2, lines=lines, kind="correlated")


def exact_cf(layout: Layout, phases: np.ndarray, scales: np.ndarray | None = None) -> np.ndarray:
    """max|u_c| / rms(u_c) straight from the layout's synthesis (nan for a silent channel)."""
    u = layout.synthesize(phases, scales)
    rms = np.sqrt(np.mean(u**2, axis=0))
    with np.errstate(invalid="ignore"):
        return np.max(np.abs(u), axis=0) / rms


# --------------------------------------------------------------------------------------- tests
def test_result_cf_is_exact_crest_factor_of_returned_phases():
    lay = zippered(210, 2, 26, 26)
    res = polya_min_cf(lay)
    assert isinstance(res, PolyaResult)
    u = lay.synthesize(res.phases, res.scales)
    np.testing.assert_allclose(res.signals, u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.cf, exact_cf(lay, res.phases), rtol=1e-12)
    assert res.cf_max == pytest.approx(float(np.max(res.cf)), rel=1e-12)
    assert res.phases.shape == (lay.n_lines,)
    assert res.signals.shape == (210, 2)
    assert res.cf.shape == (2,)
    assert res.iterations > 0 and res.seconds > 0
    assert res.components == [(0,), (1,)]


def test_improves_on_schroeder_start():
    lay = zippered(210, 2, 26, 26)
    phi0 = chirp_phases(lay)
    cf0 = exact_cf(lay, phi0)
    res = polya_min_cf(lay, phases0=phi0)
    assert res.cf_start == pytest.approx(float(cf0.max()), rel=1e-9)
    # every channel is its own component, so each one must improve, and clearly
    assert np.all(res.cf < cf0 - 0.2)
    # history: best-so-far is non-increasing and ends at the result
    hist = np.array([h[1] for h in res.history])
    assert np.all(np.diff(hist) <= 1e-12)
    assert hist[-1] == pytest.approx(res.cf_max, rel=1e-9)


@pytest.mark.parametrize("n", [10, 23, 50])
def test_flat_spectrum_reaches_low_crest_factor(n):
    lay = flat(256, n)
    res = polya_min_cf(lay)
    assert res.cf_max < 1.5
    assert res.cf_max < exact_cf(lay, chirp_phases(lay))[0]


def test_chirp_phases_flat_formula_and_low_cf():
    n = 16
    lay = flat(128, n)
    phi = chirp_phases(lay)
    k = np.arange(n)
    expected = np.mod(-np.pi * k * (k + 1) / n, 2 * np.pi)
    d = np.angle(np.exp(1j * (phi - expected)))
    np.testing.assert_allclose(d, 0.0, atol=1e-9)
    assert exact_cf(lay, phi)[0] < 2.0 < exact_cf(lay, np.zeros(n))[0]


def test_coupled_channels_are_optimised_jointly():
    lay = correlated(128, 20, seed=1)
    assert channel_components(lay) == [(0, 1)]
    phi0 = chirp_phases(lay)
    cf0 = exact_cf(lay, phi0)
    res = polya_min_cf(lay, phases0=phi0)
    assert res.components == [(0, 1)]
    assert res.cf_max < cf0.max() - 0.1
    # optimising channel 0 alone (ignoring the coupling) leaves channel 1 worse than the joint optimum
    ch0 = Layout(Ns=128, T=1.0, channels=1,
                 lines=tuple(Line(ln.index, ln.role, (0,), (ln.amplitude[0],), (0.0,)) for ln in lay.lines))
    solo = polya_min_cf(ch0, phases0=phi0)
    cf_solo = exact_cf(lay, solo.phases)
    assert solo.cf_max < res.cf[0] + 1e-9  # channel 0 alone can do better ...
    assert res.cf_max < cf_solo.max()  # ... but the joint problem wins on the worst channel


def test_components_detected():
    lines = (
        Line(1, "primary", (0,), (1.0,), (0.0,)),
        Line(2, "primary", (1,), (1.0,), (0.0,)),
        Line(3, "correlated", (0, 2), (1.0, 0.5), (0.0, 1.0)),
        Line(4, "primary", (2,), (1.0,), (0.0,)),
        Line(5, "primary", (1,), (1.0,), (0.0,)),
        Line(6, "primary", (0,), (1.0,), (0.0,)),
    )
    lay = Layout(Ns=32, T=1.0, channels=4, lines=lines)
    assert channel_components(lay) == [(0, 2), (1,), (3,)]
    # a zero scale removes the link
    s = np.ones(6)
    s[2] = 0.0
    assert channel_components(lay, s) == [(0,), (1,), (2,), (3,)]
    res = polya_min_cf(lay)
    assert res.components == [(0, 2), (1,)]
    assert np.isnan(res.cf[3]) and np.isfinite(res.cf_max)
    np.testing.assert_allclose(res.cf[:3], exact_cf(lay, res.phases)[:3], rtol=1e-12)


def test_reproducible_with_seed():
    lay = zippered(128, 2, 12)
    a = polya_min_cf(lay, phases0="random", seed=7)
    b = polya_min_cf(lay, phases0="random", seed=np.random.default_rng(7))
    c = polya_min_cf(lay, phases0="random", seed=8)
    np.testing.assert_array_equal(a.phases, b.phases)
    assert a.cf_max == b.cf_max
    assert not np.allclose(a.phases, c.phases)


def test_schedules():
    np.testing.assert_array_equal(p_schedule("guillaume", 4, 1024), 4.0 * 2.0 ** np.arange(9))
    np.testing.assert_array_equal(p_schedule("guillaume", 4, 100), [4, 8, 16, 32, 64, 100])
    br = p_schedule("braun", 4, 64)
    np.testing.assert_array_equal(br[:6], [4, 6, 8, 12, 16, 22])
    assert br[-1] == 64 and np.all(np.diff(br) > 0) and np.all(np.diff(br) % 2 == 0)
    assert len(br) > len(p_schedule("guillaume", 4, 64))
    lay = flat(64, 12)
    res = polya_min_cf(lay, schedule=[4, 10, 30, 90], patience=None)
    assert [h[0] for h in res.history] == [4, 10, 30, 90]
    assert res.p_final == 90
    res_b = polya_min_cf(lay, schedule="braun", p_max=256)
    assert res_b.cf_max < exact_cf(lay, chirp_phases(lay))[0]


def test_gradient_and_gauss_newton_matrix_match_direct_formulas():
    rng = np.random.default_rng(0)
    lay = correlated(64, 9, seed=2)
    s = lay.initial_scales()
    phi = rng.uniform(0, 2 * np.pi, lay.n_lines)
    u = lay.synthesize(phi)
    rms = np.sqrt(np.mean(u**2, axis=0))
    comp = _Component(64, (0, 1), np.arange(9), lay.indices, lay.coefficient_matrix(s),
                      np.zeros((33, 2), complex), rms)
    y = comp.signals(phi)
    np.testing.assert_allclose(y, u / rms, atol=1e-12)
    p, M = 6.0, float(np.max(np.abs(y)))

    def F(ph):
        return np.sum(np.abs(comp.signals(ph) / M) ** p)

    g, H = comp.grad_hess(phi, y / M, p, M)
    h = 1e-6
    g_fd = np.array([(F(phi + h * e) - F(phi - h * e)) / (2 * h) for e in np.eye(9)])
    np.testing.assert_allclose(g, g_fd, rtol=1e-6, atol=1e-8)
    # H = p(p-1) sum_k |v|^(p-2) dv/dphi dv/dphi^T, with dv/dphi by finite differences
    Jc = np.stack([(comp.signals(phi + h * e) - comp.signals(phi - h * e)) / (2 * h * M)
                   for e in np.eye(9)], axis=-1)
    w2 = np.abs(y / M) ** (p - 2)
    H_direct = p * (p - 1) * np.einsum("kc,kci,kcj->ij", w2, Jc, Jc)
    np.testing.assert_allclose(H, H_direct, rtol=1e-6, atol=1e-6 * np.abs(H).max())


@pytest.mark.parametrize("solve", ["dense", "cg"])
def test_dense_and_cg_solves_both_improve(solve):
    lay = zippered(256, 2, 20, 20)
    phi0 = chirp_phases(lay)
    cf0 = exact_cf(lay, phi0)
    res = polya_min_cf(lay, phases0=phi0, solve=solve)
    np.testing.assert_allclose(res.cf, exact_cf(lay, res.phases), rtol=1e-12)
    assert np.all(res.cf < cf0 - 0.2)
    assert res.cf_max < 1.45


def test_cg_matvec_matches_dense_matrix():
    rng = np.random.default_rng(3)
    lay = correlated(64, 9, seed=5)
    phi = rng.uniform(0, 2 * np.pi, 9)
    u = lay.synthesize(phi)
    rms = np.sqrt(np.mean(u**2, axis=0))
    comp = _Component(64, (0, 1), np.arange(9), lay.indices, lay.coefficient_matrix(),
                      np.zeros((33, 2), complex), rms)
    y = comp.signals(phi)
    M = float(np.max(np.abs(y)))
    g, H = comp.grad_hess(phi, y / M, 10.0, M)
    g2, d, mv = comp.grad_op(phi, y / M, 10.0, M)
    x = rng.standard_normal(9)
    np.testing.assert_allclose(g2, g, rtol=1e-10, atol=1e-12 * np.abs(g).max())
    np.testing.assert_allclose(d, np.diag(H), rtol=1e-10)
    np.testing.assert_allclose(mv(x), H @ x, rtol=1e-10, atol=1e-12 * np.abs(H).max())


def test_nyquist_line_phase_kept_and_scales_used():
    lines = tuple(Line(k, "primary", (0,), (1.0,), (0.0,)) for k in range(1, 8)) + (
        Line(8, "snow", (0,), (1.0,), (0.0,), bounds=(0.0, 2.0)),
    )
    with pytest.raises(ValueError, match="Nyquist line"):  # refused by Layout (crident.signals.layout)
        Layout(Ns=16, T=1.0, channels=1, lines=lines)
    lay = Layout(Ns=17, T=1.0, channels=1, lines=lines)  # line 8 just below Nyquist
    phi0 = np.full(8, 0.3)
    scales = np.array([1, 1, 1, 1, 1, 1, 1, 0.5])
    res = polya_min_cf(lay, phases0=phi0, scales=scales)
    np.testing.assert_array_equal(res.scales, scales)
    np.testing.assert_allclose(res.cf, exact_cf(lay, res.phases, scales), rtol=1e-12)
    assert res.cf_max < exact_cf(lay, phi0, scales)[0]


def test_not_worse_than_slsqp_on_epigraph_form():
    """Independent check: SLSQP on min t s.t. -t rms <= u_k <= t rms, from the same start."""
    rng = np.random.default_rng(4)
    n, Ns = 10, 48
    amps = rng.uniform(0.5, 1.5, n)
    lay = Layout(Ns=Ns, T=1.0, channels=1,
                 lines=tuple(Line(k + 1, "primary", (0,), (float(amps[k]),), (0.0,)) for k in range(n)))
    phi0 = chirp_phases(lay)
    res = polya_min_cf(lay, phases0=phi0)

    k = np.arange(Ns)[:, None]
    w = 2 * np.pi * lay.indices[None, :] / Ns
    rms = np.sqrt(np.sum(amps**2) / 2)

    def u(x):
        return np.cos(w * k + x[:n]) @ amps

    def du(x):
        return -np.sin(w * k + x[:n]) * amps

    col_t = np.full((Ns, 1), rms)
    cons = [
        {"type": "ineq", "fun": lambda x: x[n] * rms - u(x), "jac": lambda x: np.hstack([-du(x), col_t])},
        {"type": "ineq", "fun": lambda x: x[n] * rms + u(x), "jac": lambda x: np.hstack([du(x), col_t])},
    ]
    x0 = np.append(phi0, np.max(np.abs(u(np.append(phi0, 0)))) / rms)
    sol = minimize(lambda x: x[n], x0, jac=lambda x: np.eye(n + 1)[n], constraints=cons, method="SLSQP",
                   options={"maxiter": 500, "ftol": 1e-10})
    cf_slsqp = float(exact_cf(lay, sol.x[:n])[0])
    assert cf_slsqp < x0[n]  # the reference optimiser did work
    assert res.cf_max <= cf_slsqp * 1.02


def test_crest_factors_helper():
    u = np.column_stack([np.cos(2 * np.pi * np.arange(64) / 64), np.zeros(64)])
    cf = crest_factors(u)
    assert cf[0] == pytest.approx(np.sqrt(2.0))
    assert np.isnan(cf[1])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"schedule": "fast"}, "schedule"),
        ({"schedule": [4, 4, 8]}, "increasing"),
        ({"schedule": [1, 4]}, ">= 2"),
        ({"schedule": []}, "at least one"),
        ({"p0": 1.0}, "p0"),
        ({"p0": 8, "p_max": 4}, "p_max"),
        ({"max_iter": 0}, "max_iter"),
        ({"tol": 0.0}, "tol"),
        ({"phases0": np.zeros(3)}, "phases0"),
        ({"phases0": "linear"}, "phases0"),
        ({"scales": -np.ones(12)}, "scales"),
        ({"scales": np.ones(5)}, "scales"),
        ({"patience": 0}, "patience"),
        ({"workers": 0}, "workers"),
        ({"blas_threads": 0}, "blas_threads"),
        ({"solve": "lu"}, "solve"),
    ],
)
def test_input_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        polya_min_cf(flat(64, 12), **kwargs)


def test_layout_validation():
    with pytest.raises(ValueError, match="layout"):
        polya_min_cf("not a layout")  # type: ignore[arg-type]
    dup = Layout(Ns=32, T=1.0, channels=1, lines=(Line(3, "primary", (0,), (1.0,), (0.0,)),
                                                  Line(3, "secondary", (0,), (0.5,), (1.0,))))
    with pytest.raises(ValueError, match="harmonic"):
        polya_min_cf(dup)
    silent = Layout(Ns=32, T=1.0, channels=1, lines=(Line(3, "primary", (0,), (0.0,), (0.0,)),))
    with pytest.raises(ValueError, match="no line of nonzero amplitude"):
        polya_min_cf(silent)


def test_named_starts_are_distinct_formulas():
    """``"chirp"`` (the default) is :func:`chirp_phases`; ``"schroeder"`` is the thesis' (2.112)."""
    from crident.signals.synthesis import schroeder_phases

    lay = zippered(64, 2, 6)
    for name, phases in (("chirp", chirp_phases(lay)), ("schroeder", schroeder_phases(lay))):
        u = lay.synthesize(phases)
        cf = np.max(np.abs(u), axis=0) / np.sqrt(np.mean(u**2, axis=0))
        assert polya_min_cf(lay, phases0=name, max_iter=1).cf_start == pytest.approx(cf.max(), rel=1e-12)
    assert not np.allclose(chirp_phases(lay), schroeder_phases(lay))
