"""Left MFD (3.8)-(3.12), its regressor (3.20), zippering (3.21)-(3.22) and the equation-error LS fit."""

from __future__ import annotations

import control
import numpy as np
import pytest
from crident.formulations import ClosedLoop, CrestFactor, Formulation, LinearSteadyState, Multisine
from crident.formulations.controllers import pi_with_decoupler
from crident.plants import (
    MFD,
    ARXModel,
    mfd_regressor,
    model0,
    shell_ch3_modified,
    structural_parameters,
    zippered_permutation,
)
from scipy.signal import freqz, lfilter

from crident.control.mpc import MPC
from crident.errors import InputError, SolveFailed
from crident.estimation import MFDFit, mfd_problem
from crident.frequency import FrequencyResponse
from crident.signals.layouts import zippered

T = 2.0
A_FULL = np.array([[[-0.8, 0.1], [0.05, -0.7]], [[0.1, 0.0], [-0.02, 0.06]]])  # a = 2
B3 = np.array([[[1.0, -0.5], [0.3, 0.8]], [[0.4, 0.2], [-0.6, 0.1]], [[0.05, 0.1], [0.2, -0.3]]])  # b = 3
A_DIAG = np.array([[[-0.9, 0.0], [0.0, -0.6]]])


def _lines(n: int = 24, Ns: int = 64) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(n)
    return k, 2 * np.pi * k / (Ns * T)


def _frf(G: np.ndarray, k: np.ndarray, Ns: int, Ts: float, ex: np.ndarray | None = None) -> FrequencyResponse:
    """The response on bins ``k`` of ``Ns`` at ``Ts``, defined on the excited columns (default all)."""
    d = np.ones(G.shape, dtype=bool) if ex is None else np.broadcast_to(ex[:, None, :], G.shape)
    return FrequencyResponse(G, k, Ns, Ts, d)


def _zipper(n: int, m: int = 2) -> np.ndarray:
    ex = np.zeros((n, m), dtype=bool)
    ex[np.arange(n), np.arange(n) % m] = True
    return ex


def _poly(C: np.ndarray, zinv: np.ndarray, first: int) -> np.ndarray:
    """sum_k C[k] zinv^(first + k), shape (lines, *C.shape[1:])."""
    out = np.zeros((zinv.size, *C.shape[1:]), dtype=complex)
    for k in range(C.shape[0]):
        out += zinv[:, None, None] ** (first + k) * C[k][None]
    return out


# ---------------------------------------------------------------------------------------------- the model
def test_theta_layout_and_roundtrip() -> None:
    M = MFD(A_FULL, B3, 1, T)
    assert M.orders == (2, 3, 1) and M.shape == (2, 2)
    th = M.theta
    assert th.shape == (2, 2 * 3 + 2 * 2)  # p x (m b + p a), (3.11)
    np.testing.assert_array_equal(th[:, 0:2], B3[0])
    np.testing.assert_array_equal(th[:, 4:6], B3[2])
    np.testing.assert_array_equal(th[:, 6:8], A_FULL[0])
    np.testing.assert_array_equal(th[:, 8:10], A_FULL[1])
    M2 = MFD.from_theta(th, 2, 3, 1, 2, 2, T)
    np.testing.assert_array_equal(M2.A, M.A)
    np.testing.assert_array_equal(M2.B, M.B)
    assert M.n_parameters == 20
    assert MFD(A_DIAG, B3, 0, T, a_structure="diagonal").n_parameters == 2 * 2 * 3 + 2


def test_siso_response_and_simulation_match_scipy() -> None:
    A = np.array([[[-1.2]], [[0.35]]])
    B = np.array([[[0.5]], [[0.25]]])
    M = MFD(A, B, 3, T)
    w = np.linspace(0.0, np.pi / T, 9)
    _, h = freqz([0, 0, 0, 0.5, 0.25], [1.0, -1.2, 0.35], worN=w * T)
    np.testing.assert_allclose(M.frequency_response(w)[:, 0, 0], h, rtol=1e-12)
    u = np.random.default_rng(0).standard_normal((50, 1))
    np.testing.assert_allclose(M.simulate(u)[:, 0], lfilter([0, 0, 0, 0.5, 0.25], [1.0, -1.2, 0.35], u[:, 0]),
                               atol=1e-12)


def test_diagonal_mimo_elements_match_scipy() -> None:
    M = MFD(A_DIAG, B3, 2, T, a_structure="diagonal")
    w = np.linspace(0.01, 1.0, 7)
    H = M.frequency_response(w)
    for i in range(2):
        for j in range(2):
            _, h = freqz([0, 0, *B3[:, i, j]], [1.0, A_DIAG[0, i, i]], worN=w * T)
            np.testing.assert_allclose(H[:, i, j], h, rtol=1e-12)
    poles = M.poles()
    for r in (0.9, 0.6):  # the roots of 1 + a_i q^-1; the rest are the delay line's zeros
        assert np.min(np.abs(poles - r)) < 1e-12
    u = np.random.default_rng(4).standard_normal((16, 2))
    y = M.simulate(np.tile(u, (40, 1)))  # poles <= 0.9: 39 cycles of 16 samples leave ~1e-28 of transient
    np.testing.assert_allclose(M.periodic_steady_state(u), y[-16:], atol=1e-10)


def test_state_space_gain_lines_and_arx_agree() -> None:
    M = MFD(A_FULL, B3, 1, T)
    A, B, C, D = M.discretize(T)
    sys = control.ss(A, B, C, D, T)
    w = np.array([0.0, 0.1, 0.5, 1.2])
    H = M.frequency_response(w)
    for wi, Hi in zip(w, H, strict=True):
        np.testing.assert_allclose(sys(np.exp(1j * wi * T)), Hi, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(M.gain(), control.dcgain(sys), rtol=1e-10)
    np.testing.assert_allclose(M.gain(), H[0].real, rtol=1e-12)
    k, wl = _lines(10, 50)
    np.testing.assert_allclose(M.line_response(k, 50, T), M.frequency_response(wl), rtol=1e-12, atol=1e-14)
    arx = M.to_arx()
    assert isinstance(arx, ARXModel) and (arx.na, arx.nb, arx.nk) == (2, 3, 1)
    np.testing.assert_allclose(arx.frequency_response(w), H, rtol=1e-14)
    # a zero-delay B gives direct feedthrough
    assert np.allclose(MFD(A_FULL, B3, 0, T).discretize()[3], B3[0])


def test_regressor_is_3_20_and_equation_error_is_AG_minus_B() -> None:
    M = MFD(A_FULL, B3, 1, T)
    _, w = _lines(6)
    rng = np.random.default_rng(1)
    G = rng.standard_normal((6, 2, 2)) + 1j * rng.standard_normal((6, 2, 2))  # any response
    zinv = np.exp(-1j * w * T)
    Phi = M.regressor(G, w)
    assert Phi.shape == (6, 2 * 3 + 2 * 2, 2)
    np.testing.assert_allclose(Phi[:, 0:2], np.eye(2)[None] * zinv[:, None, None], rtol=1e-15)  # I q^-d
    np.testing.assert_allclose(Phi[:, 8:10], -G * zinv[:, None, None] ** 2, rtol=1e-15)  # -G q^-a
    Az = np.eye(2)[None] + _poly(A_FULL, zinv, 1)
    Bz = _poly(B3, zinv, 1)
    np.testing.assert_allclose(M.equation_error(G, w), Az @ G - Bz, atol=1e-13)
    np.testing.assert_allclose(M.equation_error(M.frequency_response(w), w), 0.0, atol=1e-13)


def test_zippered_permutation_and_structural_parameters() -> None:
    ex = _zipper(5)
    Tm = zippered_permutation(ex)
    assert Tm.shape == (5, 2, 2)
    np.testing.assert_array_equal(Tm[0], [[1, 0], [0, 0]])
    np.testing.assert_array_equal(Tm[1], [[0, 0], [0, 1]])
    assert structural_parameters([[1, 2], [0, 1]], [[1, 3], [2, 2]], [[4, 2], [7, 3]]) == (2, 3, 2)


def test_model_refusals() -> None:
    with pytest.raises(InputError, match="a_structure"):
        MFD(A_FULL, B3, 1, T, a_structure="banded")
    with pytest.raises(InputError, match="diagonal A_k"):
        MFD(A_FULL, B3, 1, T, a_structure="diagonal")
    with pytest.raises(InputError, match="d must be an integer >= 0"):
        MFD(A_FULL, B3, -1, T)
    with pytest.raises(InputError, match="T"):
        MFD(A_FULL, B3, 1, 0.0)
    with pytest.raises(InputError, match="A must have shape"):
        MFD(np.zeros((1, 3, 3)), B3, 1, T)
    with pytest.raises(InputError, match="finite"):
        MFD(A_FULL, B3 * np.nan, 1, T)
    with pytest.raises(InputError, match="theta must have shape"):
        MFD.from_theta(np.zeros((2, 9)), 2, 3, 1, 2, 2, T)
    with pytest.raises(InputError, match="b_ij"):
        structural_parameters([[1]], [[0]], [[1]])
    with pytest.raises(InputError, match="excited must be a boolean"):
        zippered_permutation(np.ones((3, 2)))
    with pytest.raises(InputError, match="b must be an integer >= 1"):
        mfd_regressor(np.zeros((1, 1, 1)), np.ones(1), 1, 0, 0)


# ---------------------------------------------------------------------------------------------- the fit
@pytest.mark.parametrize("solver", ["lstsq", "clarabel", "cvxpy"])
@pytest.mark.parametrize("weighted", [False, True])
def test_exact_mfd_recovered_full(solver: str, weighted: bool) -> None:
    M = MFD(A_FULL, B3, 1, T)
    k, w = _lines(24)
    G = M.frequency_response(w)
    W = np.random.default_rng(2).uniform(0.2, 5.0, G.shape) if weighted else None
    fit = MFDFit(2, 3, 1, solver=solver).fit(_frf(G, k, 64, T), weights=W)
    assert fit.result_.ok
    np.testing.assert_allclose(fit.theta_, M.theta, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fit.model_.frequency_response(w), G, atol=1e-8)
    assert np.max(np.abs(fit.equation_error_)) < 1e-8


@pytest.mark.parametrize("solver", ["lstsq", "clarabel", "cvxpy"])
@pytest.mark.parametrize("weighted", [False, True])
def test_exact_mfd_recovered_diagonal_zippered(solver: str, weighted: bool) -> None:
    """Each element only on the lines its input excites (3.21)-(3.22); the other entries are NaN."""
    M = MFD(A_DIAG, B3, 2, T, a_structure="diagonal")
    k, w = _lines(30)
    ex = _zipper(30)
    G = M.frequency_response(w)
    G[~np.broadcast_to(ex[:, None, :], G.shape)] = np.nan
    W = np.linspace(0.5, 3.0, 30) if weighted else None
    fit = MFDFit(1, 3, 2, a_structure="diagonal", solver=solver).fit(_frf(G, k, 64, T, ex), weights=W)
    np.testing.assert_allclose(fit.theta_, M.theta, rtol=0, atol=1e-8)
    assert fit.model_.a_structure == "diagonal"


def _dense_reference(G, w, Ts, a, b, d, W, ex) -> np.ndarray:
    """Independent dense numpy reference: min sum W^2 |A G - B|^2 over the excited pairs, theta (p, mb+pa),
    written per output with explicit loops (not through mfd_regressor)."""
    n_l, p, m = G.shape
    rows, rhs = [], [[] for _ in range(p)]
    wts = [[] for _ in range(p)]
    for i_l in range(n_l):
        z = np.exp(-1j * w[i_l] * Ts)
        for j in range(m):
            if not ex[i_l, j]:
                continue
            r = []
            for k in range(d, d + b):
                e = np.zeros(m)
                e[j] = 1.0
                r.extend(e * z ** k)
            for k in range(1, a + 1):
                r.extend(-G[i_l, :, j] * z ** k)
            rows.append(np.array(r))
            for i in range(p):
                rhs[i].append(G[i_l, i, j])
                wts[i].append(W[i_l, i, j])
    R = np.array(rows)
    theta = []
    for i in range(p):
        wi = np.array(wts[i])
        Ri = np.vstack([(wi[:, None] * R).real, (wi[:, None] * R).imag])
        yi = np.concatenate([(wi * np.array(rhs[i])).real, (wi * np.array(rhs[i])).imag])
        theta.append(np.linalg.lstsq(Ri, yi, rcond=None)[0])
    return np.array(theta)


def _shell_lines() -> tuple[np.ndarray, np.ndarray, float, np.ndarray, FrequencyResponse]:
    """The (3.81) Shell plant's response on the first 20 lines of Ns = 698 at T = 4, zippered over them."""
    Tp, Ns = 4.0, 698
    k = np.arange(1, 21)
    G = shell_ch3_modified().line_response(k, Ns, Tp)
    return G, 2 * np.pi * k / (Ns * Tp), Tp, _zipper(20), _frf(G, k, Ns, Tp, _zipper(20))


def test_shell_order1_fit_same_through_all_solvers_and_dense_reference() -> None:
    """(3.81) is not an order-1 MFD: the residual is not zero, so agreement is a real cross-check."""
    G, w, Tp, ex, F = _shell_lines()
    W = np.random.default_rng(5).uniform(0.5, 2.0, G.shape)
    thetas = {s: MFDFit(1, 1, 12, solver=s).fit(F, weights=W).theta_
              for s in ("lstsq", "clarabel", "cvxpy")}
    ref = _dense_reference(G, w, Tp, 1, 1, 12, W, ex)
    for s, th in thetas.items():
        np.testing.assert_allclose(th, ref, rtol=0, atol=1e-8, err_msg=s)
    unweighted = MFDFit(1, 1, 12).fit(F)
    assert np.max(np.abs(unweighted.theta_ - ref)) > 1e-4  # the weights change the fit

    def weighted_cost(fit: MFDFit) -> float:
        return float(np.sum((W * np.abs(fit.model_.equation_error(np.nan_to_num(G), w)))[
            np.broadcast_to(ex[:, None, :], G.shape)] ** 2))
    weighted = MFDFit(1, 1, 12).fit(F, weights=W, excited=ex)
    assert weighted_cost(weighted) < weighted_cost(unweighted)


def test_order_the_lines_cannot_determine_is_refused_with_counts() -> None:
    M = MFD(A_FULL, B3, 1, T)
    k, w = _lines(3)
    G = M.frequency_response(w)
    # full a=2, b=3: 10 parameters per output; 3 lines, all inputs: DC gives 2 real rows, two lines 4 each -> 10
    MFDFit(2, 3, 1).fit(_frf(G, k, 64, T))
    with pytest.raises(InputError, match=r"a=2, b=3, d=1 \(full A\) has 10 parameters per output \(20 in all\) "
                                         r"but the lines give only 5 real equations for output 1"):
        MFDFit(2, 3, 1).fit(_frf(G, k, 64, T), excited=_zipper(3))
    with pytest.raises(InputError, match="fewer equations than parameters"):
        MFDFit(2, 3, 1).fit(_frf(G[:2], k[:2], 64, T))


def test_fit_refusals() -> None:
    M = MFD(A_FULL, B3, 1, T)
    k, w = _lines(12)
    G = M.frequency_response(w)
    F = _frf(G, k, 64, T)
    G_nan = G.copy()
    G_nan[3, 1, 0] = np.nan
    with pytest.raises(InputError, match=r"G must be finite on every excited \(line, input\) pair; G\[3, 1, 0\]"):
        MFDFit(2, 3, 1).fit(_frf(G_nan, k, 64, T))
    with pytest.raises(InputError, match="weights must be finite and >= 0"):
        MFDFit(2, 3, 1).fit(F, weights=-np.ones(12))
    with pytest.raises(InputError, match="weights must have shape"):
        MFDFit(2, 3, 1).fit(F, weights=np.ones((12, 2)))
    with pytest.raises(InputError, match="frf must be a crident.frequency.FrequencyResponse"):
        MFDFit(2, 3, 1).fit(G)
    with pytest.raises(InputError, match="excited must be a boolean array"):
        MFDFit(2, 3, 1).fit(F, excited=np.ones((12, 2)))
    half = np.ones(G.shape, dtype=bool)
    half[4, 0, 1] = False
    with pytest.raises(InputError, match=r"frf: column 2 of line 4 \(bin 4\) is defined for some outputs only"):
        MFDFit(2, 3, 1).fit(FrequencyResponse(G, k, 64, T, half))
    with pytest.raises(InputError, match="a_structure"):
        MFDFit(1, 1, 1, a_structure="tri")
    with pytest.raises(InputError, match="a must be an integer >= 0"):
        MFDFit(-1, 1, 1)
    with pytest.raises(InputError, match="T"):
        mfd_problem(G, w, -1.0, 1, 1, 1)
    # enough equations but the same line repeated: rank deficient, refused with the rank
    Grep = np.repeat(G[2:3], 12, axis=0)
    with pytest.raises(SolveFailed, match="rank"):
        MFDFit(2, 3, 1).fit(_frf(Grep, np.repeat(k[2:3], 12), 64, T))


def test_fitted_mfd_serves_as_plant_for_design_blocks_pi_and_mpc() -> None:
    """Model0 sampled at T = 15 (one time constant, no delay) is exactly an MFD [a=1, b=1, d=1]: the fit from
    its line responses reproduces it, and the fitted model replaces the plant in the design blocks, the PI
    design and the MPC with the same results."""
    P, Ts, Ns = model0(), 15.0, 60
    k = np.arange(0, 12)
    G = P.line_response(k, Ns, Ts)
    M = MFDFit(1, 1, 1).fit(_frf(G, k, Ns, Ts)).model_
    np.testing.assert_allclose(M.gain(), P.gain(), rtol=1e-9)
    np.testing.assert_allclose(M.A[0], -np.exp(-Ts / 75.0) * np.eye(2), atol=1e-9)  # the pole of 1/(75 s + 1)
    C, D = pi_with_decoupler(M)
    C0, D0 = pi_with_decoupler(P)
    assert np.allclose(C.Kc, C0.Kc, rtol=1e-9) and np.allclose(D.K, D0.K, rtol=1e-9)
    L = zippered(2, Ns, Ts, 6)
    for make in (lambda plant: [Multisine(L, name="u"), LinearSteadyState(plant)],
                 lambda plant: [Multisine(L, name="r"), ClosedLoop(plant, C, D)]):
        f_model = Formulation(blocks=[*make(M), CrestFactor(("u", "y"))])
        f_true = Formulation(blocks=[*make(P), CrestFactor(("u", "y"))])
        x0 = f_true.initial_point(np.random.default_rng(0))
        em, et = f_model.evaluate(x0), f_true.evaluate(x0)
        for sig in ("u", "y"):
            assert np.max(np.abs(em.signals[sig] - et.signals[sig])) <= 1e-8
    kw = dict(PH=10, MH=3, Ywt=[1, 1], Uwt=[0.1, 0.1])
    idx = np.arange(1, 8)
    got = MPC(M, Ts, **kw).as_linear_controller().loop_responses(idx, Ns, Ts)
    ref = MPC(P, Ts, **kw).as_linear_controller().loop_responses(idx, Ns, Ts)
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, r, atol=1e-8)


# ---------------------------------------------------------------------------------------------- Sanathanan-Koerner
def test_sanathanan_koerner_exact_case_converges_to_the_true_model() -> None:
    from crident.estimation import sanathanan_koerner

    M = MFD(A_DIAG, B3, 2, T, a_structure="diagonal")
    k, w = _lines(30)
    ex = _zipper(30)
    G = M.frequency_response(w)
    G[~np.broadcast_to(ex[:, None, :], G.shape)] = np.nan
    sk = sanathanan_koerner(_frf(G, k, 64, T, ex), 1, 3, 2, tol=1e-10)
    assert sk.status == "converged" and sk.iterations <= 4
    np.testing.assert_allclose(sk.fit.theta_, M.theta, rtol=0, atol=1e-8)
    assert sk.history[-1]["output_error"] < 1e-9


def test_sanathanan_koerner_lowers_the_output_error_on_the_shell_plant() -> None:
    """(3.81) is not an order-1 MFD: the equation-error fit (the first SK step) over-weights high frequencies
    by |A|; the SK iterates are judged by the output error ``G - A^-1 B`` recomputed from the model here."""
    from crident.estimation import sanathanan_koerner

    G, w, Tp, ex, F = _shell_lines()
    sk = sanathanan_koerner(F, 1, 1, 12, excited=ex, max_iter=30, tol=1e-9)
    mask = np.broadcast_to(ex[:, None, :], G.shape)

    def oe(model) -> float:
        return float(np.sqrt(np.sum(np.abs((G - model.frequency_response(w))[mask]) ** 2)))

    first = MFDFit(1, 1, 12, a_structure="diagonal").fit(F)
    assert sk.history[0]["output_error"] == pytest.approx(oe(first.model_), rel=1e-9)
    assert oe(sk.fit.model_) == pytest.approx(min(h["output_error"] for h in sk.history), rel=1e-9)
    assert oe(sk.fit.model_) < 0.9 * oe(first.model_)
    assert sk.status in ("converged", "max_iter") and sk.iterations == len(sk.history)
    with pytest.raises(InputError, match="max_iter"):
        sanathanan_koerner(F, 1, 1, 12, max_iter=0)
