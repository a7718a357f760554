"""Control-relevant MFD fitting (Chapter 3, (3.31)-(3.78)): Kronecker weighted LS, SK, Gauss-Newton, weights."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from crident.formulations.controllers import DiscretePI
from crident.plants import MFD, mfd_regressor, shell_ch3_modified

from crident.control import pi_controller
from crident.control.mpc import MPC
from crident.errors import InputError
from crident.estimation import (
    MFDFit,
    control_relevant_weights,
    crpe_fit,
    gauss_newton,
    kronecker_problem,
    output_error_jacobian,
    sk_iterations,
    spectral_radius,
    weighted_output_error,
)
from crident.frequency import FrequencyResponse

T = 2.0
A1 = np.array([[[-0.8, 0.1], [0.05, -0.7]]])  # full A, a = 1
A2 = np.array([[[-0.8, 0.1], [0.05, -0.7]], [[0.1, 0.0], [-0.02, 0.06]]])  # a = 2
B2 = np.array([[[1.0, -0.5], [0.3, 0.8]], [[0.4, 0.2], [-0.6, 0.1]]])  # b = 2
A_DIAG = np.array([[[-0.9, 0.0], [0.0, -0.6]]])
SHELL_T, SHELL_NS = 4.0, 698


def _lines(n: int = 20, Ns: int = 64) -> np.ndarray:
    return 2 * np.pi * np.arange(1, n + 1) / (Ns * T)


def _F(G: np.ndarray, k: np.ndarray | None = None, Ns: int = 64, T_: float = T) -> FrequencyResponse:
    """``G`` on the bins ``k`` (default ``1..lines``) of ``Ns`` at ``T_``, every element defined."""
    k = np.arange(1, G.shape[0] + 1) if k is None else np.asarray(k)
    return FrequencyResponse(G, k, Ns, T_, np.ones(G.shape, dtype=bool))


def _shell_frf(n: int = 20) -> FrequencyResponse:
    return _F(_shell(n)[0], Ns=SHELL_NS, T_=SHELL_T)


def _zipper(n: int, m: int = 2) -> np.ndarray:
    ex = np.zeros((n, m), dtype=bool)
    ex[np.arange(n), np.arange(n) % m] = True
    return ex


def _cplx(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.normal(size=shape) + 1j * rng.normal(size=shape)


def _shell(n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(1, n + 1)
    return shell_ch3_modified().line_response(k, SHELL_NS, SHELL_T), 2 * np.pi * k / (SHELL_NS * SHELL_T)


def _mpc(T_: float, PH: int = 35, MH: int = 5, Uwt: tuple[float, float] = (45.0, 90.0)):  # noqa: ANN202
    return lambda m: MPC(m, T_, PH=PH, MH=MH, Ywt=[1, 1], Uwt=list(Uwt)).as_linear_controller()


def _dense_reference(G, w, T_, a, b, d, pre, post, ex, diagonal=False):  # noqa: ANN001, ANN202
    """Independent of the Kronecker algebra: the real LS columns are the weighted residual's response to each
    unit theta entry, computed by plain matrix products line by line."""
    n_l, p, m = G.shape
    G0 = np.where(ex[:, None, :], G, 0.0)
    Phi = mfd_regressor(G0, np.exp(-1j * w * T_), a, b, d)
    Tm = np.zeros((n_l, m, m))
    Tm[:, np.arange(m), np.arange(m)] = ex

    def resid(theta: np.ndarray) -> np.ndarray:
        E = np.stack([pre[i] @ (G0[i] - theta @ Phi[i]) @ Tm[i] @ post[i] for i in range(n_l)])
        return np.concatenate([E.real.ravel(), E.imag.ravel()])

    n = m * b + p * a
    r0 = resid(np.zeros((p, n)))
    free = [(i, j) for j in range(n) for i in range(p)
            if not (diagonal and j >= m * b and (j - m * b) % p != i)]
    cols = []
    for i, j in free:
        e = np.zeros((p, n))
        e[i, j] = 1.0
        cols.append(r0 - resid(e))
    x = np.linalg.lstsq(np.array(cols).T, r0, rcond=None)[0]
    theta = np.zeros((p, n))
    for (i, j), v in zip(free, x, strict=True):
        theta[i, j] = v
    return theta


# ---------------------------------------------------------------------------------------------- Kronecker LS
@pytest.mark.parametrize("zippered", [False, True])
def test_kronecker_weighted_step_same_theta_through_three_solvers_and_dense_reference(zippered: bool) -> None:
    G, w = _shell()
    rng = np.random.default_rng(3)
    pre, post = _cplx(rng, 20, 2, 2), _cplx(rng, 20, 2, 1)
    ex = _zipper(20) if zippered else np.ones((20, 2), dtype=bool)
    if zippered:
        G = np.where(ex[:, None, :], G, np.nan)  # unexcited entries are never read
    prob = kronecker_problem(G, w, SHELL_T, 1, 1, 12, pre=pre, post=post, excited=ex)
    thetas = {s: prob.solve(s) for s in ("lstsq", "clarabel", "cvxpy")}
    ref = _dense_reference(np.nan_to_num(G), w, SHELL_T, 1, 1, 12, pre, post, ex)
    for s, th in thetas.items():
        np.testing.assert_allclose(th, ref, rtol=0, atol=1e-8, err_msg=s)
    plain = kronecker_problem(G, w, SHELL_T, 1, 1, 12, excited=ex).solve("lstsq")
    assert np.max(np.abs(plain - ref)) > 1e-4  # the weights change the fit


def test_kronecker_diagonal_structure_matches_dense_reference() -> None:
    G, w = _shell()
    rng = np.random.default_rng(4)
    pre, post = _cplx(rng, 20, 2, 2), _cplx(rng, 20, 2, 2)
    ex = np.ones((20, 2), dtype=bool)
    prob = kronecker_problem(G, w, SHELL_T, 1, 1, 12, pre=pre, post=post, a_structure="diagonal")
    assert prob.parameters == 2 * 2 + 2
    th = prob.solve("clarabel")
    np.testing.assert_allclose(th, _dense_reference(G, w, SHELL_T, 1, 1, 12, pre, post, ex, diagonal=True),
                               rtol=0, atol=1e-8)
    assert th[0, 3] == 0.0 and th[1, 2] == 0.0  # off-diagonal of A_1 stays zero


@pytest.mark.parametrize("a_structure", ["full", "diagonal"])
@pytest.mark.parametrize("zippered", [False, True])
def test_identity_weights_reproduce_the_elementwise_problem(a_structure: str, zippered: bool) -> None:
    G, w = _shell()
    ex = _zipper(20) if zippered else None
    ref = MFDFit(1, 1, 12, a_structure=a_structure).fit(_shell_frf(), excited=ex).theta_
    th = kronecker_problem(G, w, SHELL_T, 1, 1, 12, excited=ex, a_structure=a_structure).solve("lstsq")
    np.testing.assert_allclose(th, ref, rtol=0, atol=1e-10)


def test_zippered_post_weight_is_restricted_to_the_excited_column() -> None:
    """T_m acts before W1 ((3.58)): on a zippered line only the excited column's term W2 E[:, j] W1[j] enters."""
    G, w = _shell()
    ex = _zipper(20)
    rng = np.random.default_rng(9)
    pre, post = _cplx(rng, 20, 2, 2), _cplx(rng, 20, 2, 1)
    prob = kronecker_problem(G, w, SHELL_T, 1, 1, 12, pre=pre, post=post, excited=ex)
    th = prob.solve("lstsq")
    M = MFD.from_theta(th, 1, 1, 12, 2, 2, SHELL_T)
    E = M.equation_error(G, w)
    j = np.arange(20) % 2
    direct = np.stack([pre[i] @ E[i][:, j[i]:j[i] + 1] * post[i, j[i], 0] for i in range(20)])
    blk = prob.block
    x = np.linalg.lstsq(prob.selection, th.reshape(-1, order="F"), rcond=None)[0]
    stacked = blk.Phi @ x - blk.Y[:, 0]
    assert np.sum(stacked ** 2) == pytest.approx(np.sum(np.abs(direct) ** 2), rel=1e-10)


def test_line_weights_scale_the_rows_of_their_line() -> None:
    G, w = _shell()
    rng = np.random.default_rng(11)
    pre, lam = _cplx(rng, 20, 2, 2), rng.uniform(0.5, 2.0, 20)
    a = kronecker_problem(G, w, SHELL_T, 1, 1, 12, pre=pre, line_weights=lam).solve("lstsq")
    b = kronecker_problem(G, w, SHELL_T, 1, 1, 12, pre=pre * lam[:, None, None]).solve("lstsq")
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    c = kronecker_problem(G, w, SHELL_T, 1, 1, 12, pre=pre, line_weights=np.full(20, 3.0)).solve("lstsq")
    np.testing.assert_allclose(c, kronecker_problem(G, w, SHELL_T, 1, 1, 12, pre=pre).solve("lstsq"), atol=1e-10)
    assert np.max(np.abs(a - c)) > 1e-6


# ---------------------------------------------------------------------------------------------- Jacobian
@pytest.mark.parametrize("a_structure", ["full", "diagonal"])
def test_output_error_jacobian_matches_finite_differences(a_structure: str) -> None:
    A = A2 if a_structure == "full" else np.concatenate([A_DIAG, 0.1 * A_DIAG])
    M = MFD(A, B2, 1, T, a_structure=a_structure)
    w = _lines(12)
    rng = np.random.default_rng(1)
    G = _cplx(rng, 12, 2, 2)
    pre, post = _cplx(rng, 12, 2, 2), _cplx(rng, 12, 2, 1)
    ex = _zipper(12)
    J = output_error_jacobian(M, G, w, pre=pre, post=post, excited=ex)
    S = kronecker_problem(G, w, T, 2, 2, 1, excited=np.ones((12, 2), dtype=bool), a_structure=a_structure).selection
    x0 = np.linalg.lstsq(S, M.theta.reshape(-1, order="F"), rcond=None)[0]

    def r(x: np.ndarray) -> np.ndarray:
        th = (S @ x).reshape(M.theta.shape, order="F")
        Mx = MFD.from_theta(th, 2, 2, 1, 2, 2, T, a_structure=a_structure)
        E = weighted_output_error(Mx, G, w, pre=pre, post=post, excited=ex)
        return np.concatenate([np.stack([e.T.ravel() for e in E]).ravel().real,
                               np.stack([e.T.ravel() for e in E]).ravel().imag])

    h = 1e-6
    fd = np.stack([(r(x0 + h * e) - r(x0 - h * e)) / (2 * h) for e in np.eye(x0.size)], axis=1)
    assert J.shape == fd.shape == (2 * 12 * 2 * 1, S.shape[1])
    assert np.linalg.norm(J - fd) <= 1e-6 * np.linalg.norm(J)


# ---------------------------------------------------------------------------------------------- weights
def _ss_of_mfd(M: MFD) -> control.StateSpace:
    A, B, C, D = M.discretize()
    return control.ss(A, B, C, D, M.T)


def test_control_relevant_weights_match_python_control_feedback() -> None:
    M = MFD(A1, B2[:1], 1, T)
    w = _lines(10)
    z = np.exp(1j * w * T)
    ctrl = MPC(M, T, PH=10, MH=2, Ywt=[1, 1], Uwt=[1, 2]).as_linear_controller()
    v = np.array([1.0, -0.5])
    pre, post = control_relevant_weights(M, ctrl, v, w, T, Wy=[2.0, 1.0])
    # the 1-DOF part of the controller (u = C (r - y)) and the sensitivity through python-control
    Cs = control.ss(ctrl.A, ctrl.B[:, :2], ctrl.C, ctrl.D[:, :2], T)
    Ps = _ss_of_mfd(M)
    Ssys = control.feedback(control.ss([], [], [], np.eye(2), T), Ps * Cs)
    for i in range(w.size):
        S = Ssys(z[i])
        C = Cs(z[i])
        Az = np.eye(2) + A1[0] / z[i]
        np.testing.assert_allclose(pre[i], -np.diag([2.0, 1.0]) @ S @ np.linalg.inv(Az), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(post[i, :, 0], C @ S @ v, rtol=1e-9, atol=1e-12)
    pre2, _ = control_relevant_weights(M, lambda m: ctrl, v, w, T, Wy=[2.0, 1.0], include_denominator=False)
    np.testing.assert_allclose(pre2, pre @ (np.eye(2)[None] + A1[0][None] / z[:, None, None]), atol=1e-12)


def test_weights_and_spectral_radius_with_a_pi_controller_by_direct_numpy() -> None:
    M = MFD(A1, B2[:1], 1, T)
    w = _lines(8)
    z = np.exp(1j * w * T)
    pi = pi_controller(M, lam=10.0, tau=8.0, T=T)
    spec = _cplx(np.random.default_rng(2), 8, 2)
    pre, post = control_relevant_weights(M, pi, spec, w, T)
    P = M.frequency_response(w)
    Kc = pi.frequency_response(w)[:, :, :2]  # the r part of a 1-DOF controller is C
    E = _cplx(np.random.default_rng(5), 8, 2, 2) * 0.1
    rho = spectral_radius(E, M, pi, w, T)
    for i in range(8):
        S = np.linalg.inv(np.eye(2) + P[i] @ Kc[i])
        Az = np.eye(2) + A1[0] / z[i]
        np.testing.assert_allclose(pre[i], -S @ np.linalg.inv(Az), rtol=1e-10)
        np.testing.assert_allclose(post[i, :, 0], Kc[i] @ S @ spec[i], rtol=1e-10)
        assert rho[i] == pytest.approx(np.max(np.abs(np.linalg.eigvals(E[i] @ Kc[i] @ S))), rel=1e-10)
        # P~^-1 H~ = C S~: the thesis' form of the same matrix
        H = P[i] @ Kc[i] @ S
        np.testing.assert_allclose(np.linalg.solve(P[i], H), Kc[i] @ S, rtol=1e-9, atol=1e-12)


def test_a_controller_with_only_line_response_is_read_on_the_dft_lines() -> None:
    """A DiscretePI (1-DOF, ``line_response(indices, Ns, T)`` only) on the Shell lines k / 698: the weights equal
    those of the same PI as a LinearController (evaluated at z = e^{j w T} directly)."""
    G, w = _shell()
    M = MFDFit(1, 1, 12).fit(_shell_frf()).model_
    pi = DiscretePI(Kc=[0.05, 0.03], tau=[50.0, 60.0], T=SHELL_T)
    pre, post = control_relevant_weights(M, pi, [1.0, -1.0], w, SHELL_T)
    pre2, post2 = control_relevant_weights(M, pi.as_linear_controller(), [1.0, -1.0], w, SHELL_T)
    np.testing.assert_allclose(pre, pre2, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(post, post2, rtol=1e-10, atol=1e-14)
    with pytest.raises(InputError, match="w: the controller takes DFT lines only"):
        control_relevant_weights(M, pi, [1.0, -1.0], w * np.sqrt(2.0), SHELL_T)


def test_a_spectrum_of_several_columns_gives_a_post_weight_of_as_many_columns() -> None:
    G, w = _shell()
    M = MFDFit(1, 1, 12).fit(_shell_frf()).model_
    V = _cplx(np.random.default_rng(7), 20, 2, 2)
    pre, post = control_relevant_weights(M, _mpc(SHELL_T), V, w, SHELL_T)
    assert post.shape == (20, 2, 2)
    for k in range(2):
        pk, qk = control_relevant_weights(M, _mpc(SHELL_T), V[:, :, k], w, SHELL_T)
        np.testing.assert_allclose(pk, pre, rtol=1e-12)
        np.testing.assert_allclose(qk[:, :, 0], post[:, :, k], rtol=1e-12)
    r = crpe_fit(_shell_frf(), 1, 1, 12, controller=_mpc(SHELL_T), spectrum=V, solver="lstsq", sk_iterations=3,
                 gn_iterations=3)
    assert r.ok, r.status


def test_mpc_accepts_an_mfd_model_and_weights_of_the_shell_case_are_finite() -> None:
    G, w = _shell()
    M = MFDFit(1, 1, 12).fit(_shell_frf()).model_
    pre, post = control_relevant_weights(M, _mpc(SHELL_T), [1.0, 1.0], w, SHELL_T)
    assert pre.shape == (20, 2, 2) and post.shape == (20, 2, 1)
    assert np.all(np.isfinite(pre)) and np.all(np.isfinite(post))


# ---------------------------------------------------------------------------------------------- iterations
@pytest.mark.parametrize("a_structure", ["full", "diagonal"])
def test_sk_lowers_the_output_error_on_the_non_representable_shell_case(a_structure: str) -> None:
    G, w = _shell()
    sk = sk_iterations(G, w, SHELL_T, 1, 1, 12, a_structure=a_structure, solver="lstsq", max_iterations=30,
                       tol=1e-9)
    assert sk.status in ("converged", "max_iterations")
    oe = [h["output_error"] for h in sk.history]
    first = MFDFit(1, 1, 12, a_structure=a_structure).fit(_shell_frf()).model_
    assert oe[0] == pytest.approx(np.linalg.norm(G - first.frequency_response(w)), rel=1e-9)
    assert min(oe) < 0.9 * oe[0]
    assert sk.model is not None
    assert np.linalg.norm(G - sk.model.frequency_response(w)) == pytest.approx(min(oe), rel=1e-12)


def test_gauss_newton_reaches_a_stationary_point_with_both_termination_tests() -> None:
    G, w = _shell()
    sk = sk_iterations(G, w, SHELL_T, 1, 1, 12, solver="lstsq", max_iterations=10)
    gn = gauss_newton(G, w, sk.model, solver="lstsq", max_iterations=100, eps1=1e-8, eps2=1e-13)
    assert gn.status == "converged", gn.status
    last = gn.history[-1]
    assert last["theta_change"] <= 1e-8 and last["error_change"] <= 1e-13
    assert gn.history[-2]["theta_change"] > 1e-8 or gn.history[-2]["error_change"] > 1e-13  # stopped at once
    assert gn.history[-1]["output_error"] <= gn.history[0]["output_error"]
    # stationary: the gradient J^T r of the output error vanishes at the result
    J = output_error_jacobian(gn.model, G, w)
    E = weighted_output_error(gn.model, G, w)
    r = np.concatenate([np.stack([e.T.ravel() for e in E]).ravel().real,
                        np.stack([e.T.ravel() for e in E]).ravel().imag])
    assert np.linalg.norm(J.T @ r) <= 1e-6 * np.linalg.norm(J) * np.linalg.norm(r)


# ---------------------------------------------------------------------------------------------- crpe_fit
@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("a_structure", ["full", "diagonal"])
def test_exactly_representable_mfd_is_recovered(weighted: bool, a_structure: str) -> None:
    """With the rank-one MPC post-weight, b = 2 leaves one direction per output undetermined (a failed status,
    test below), so the weighted cases use b = 1."""
    A = A2 if a_structure == "full" else A_DIAG
    B = B2[:1] if weighted else B2
    M = MFD(A, B, 2, T, a_structure=a_structure)
    w = _lines(16)
    G = M.frequency_response(w)
    kw = {"controller": _mpc(T, PH=12, MH=2, Uwt=(1.0, 2.0)), "spectrum": [1.0, 0.5]} if weighted else {}
    r = crpe_fit(_F(G), A.shape[0], B.shape[0], 2, a_structure=a_structure, **kw)
    assert r.ok and r.status == "converged", r.status
    np.testing.assert_allclose(r.model.theta, M.theta, rtol=0, atol=1e-8)
    assert r.output_error < 1e-8 and r.weighted_error < 1e-8
    assert set(r.stages) == {"sk", "gn"} and r.iterations == len(r.history)
    d = r.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["status"] == r.status and d["model"]["d"] == 2


def test_weighted_shell_fit_lowers_its_weighted_error() -> None:
    G, w = _shell()
    ctrl = _mpc(SHELL_T)
    plain = crpe_fit(_shell_frf(), 1, 1, 12, sk_iterations=10, gn_iterations=10)
    cr = crpe_fit(_shell_frf(), 1, 1, 12, controller=ctrl, spectrum=[1.0, 1.0], sk_iterations=10,
                  gn_iterations=10)
    assert plain.ok and cr.ok, (plain.status, cr.status)

    def weighted(model: MFD) -> float:
        W2, W1 = control_relevant_weights(model, ctrl, [1.0, 1.0], w, SHELL_T, include_denominator=False)
        return float(np.linalg.norm(weighted_output_error(model, G, w, pre=W2, post=W1)))

    assert weighted(cr.model) < weighted(plain.model)
    assert cr.weighted_error == pytest.approx(weighted(cr.model), rel=1e-10)
    assert plain.output_error <= cr.output_error  # the unweighted fit is the better open-loop fit


def test_weighted_step_that_does_not_determine_the_parameters_fails_with_the_rank() -> None:
    M = MFD(A2, B2, 2, T)
    w = _lines(16)
    r = crpe_fit(_F(M.frequency_response(w)), 2, 2, 2, controller=_mpc(T, PH=12, MH=2, Uwt=(1.0, 2.0)),
                 spectrum=[1.0, 0.5])
    assert not r.ok and r.status.startswith("failed: ") and "rank 14 < 16 free parameters" in r.status
    assert r.model is not None and r.history[0]["stage"] == "sk"  # the last good iterate, flagged by the status


def test_unweighted_sk_stage_then_weighted_gauss_newton() -> None:
    G, w = _shell()
    kw = {"controller": _mpc(SHELL_T), "spectrum": [1.0, 1.0], "solver": "lstsq"}
    r = crpe_fit(_shell_frf(), 1, 1, 12, sk_weighted=False, **kw)
    sk = sk_iterations(G, w, SHELL_T, 1, 1, 12, solver="lstsq", tol=1e-6)
    assert r.stages["sk"] == sk.status == "converged"
    np.testing.assert_allclose(np.array(r.history[len(sk.history) - 1]["theta"]), sk.history[-1]["theta"], atol=1e-12)
    gn = [h for h in r.history if h["stage"] == "gn"]
    assert r.ok and gn[-1]["weighted_error"] <= gn[0]["weighted_error"]


def test_a_controller_that_does_not_fit_the_model_is_refused() -> None:
    G, w = _shell()

    def bad(model: MFD):  # noqa: ANN202  a controller of the wrong size
        return pi_controller(np.eye(3), lam=10.0, tau=8.0, T=SHELL_T)

    with pytest.raises(InputError, match=r"controller: its responses must have shape \(lines=20, m=2, p=2\)"):
        crpe_fit(_shell_frf(), 1, 1, 12, controller=bad, spectrum=[1.0, 1.0])


def test_weighted_sk_that_reaches_a_model_without_a_loop_stops_and_gn_keeps_the_radius_condition() -> None:
    """Shell (3.81) at order [1, 1, 1]: the weighted SK (3.59) is a fixed-point iteration on model-dependent
    weights; here it reaches an iterate on which the MPC cannot be designed and stops with that status."""
    G, w = _shell()
    r = crpe_fit(_shell_frf(), 1, 1, 1, controller=_mpc(SHELL_T), spectrum=[1.0, 1.0], solver="lstsq")
    assert r.stages["sk"].startswith("stopped: the weights cannot be computed at SK iterate"), r.stages
    assert r.ok and "gn" in r.stages
    gn = [h for h in r.history if h["stage"] == "gn"]
    sk_best = min(h["weighted_error"] for h in r.history if h["stage"] == "sk")
    assert gn[0]["weighted_error"] == sk_best and r.weighted_error <= sk_best
    for prev, h in zip(gn, gn[1:], strict=False):  # accepted steps keep rho < 1 or do not raise it
        if h["step"] > 0:
            assert h["constraint"] < 1.0 or h["constraint"] <= prev["constraint"]
    assert r.spectral_radius == pytest.approx(gn[-1]["constraint"], rel=1e-12)


def test_finite_difference_weight_derivative_is_the_jacobian_of_the_criterion_and_lowers_it() -> None:
    from crident.estimation.crpe import _selection, _stack, _weight_jacobian

    G, w = _shell()
    ctrl = _mpc(SHELL_T)

    def weights(model: MFD):  # noqa: ANN202
        return control_relevant_weights(model, ctrl, [1.0, 1.0], w, SHELL_T, include_denominator=False)

    M = MFDFit(1, 1, 12).fit(_shell_frf()).model_
    S = _selection(2, 2, 1, 1, "full")
    W2, W1 = weights(M)
    J = output_error_jacobian(M, G, w, pre=W2, post=W1) + \
        _weight_jacobian(M, weights, G - M.frequency_response(w), np.ones((20, 2), dtype=bool), W2, W1, S) * -1.0
    x0 = S.T @ M.theta.reshape(-1, order="F")

    def r(x: np.ndarray) -> np.ndarray:
        Mx = MFD.from_theta((S @ x).reshape(M.theta.shape, order="F"), 1, 1, 12, 2, 2, SHELL_T)
        return _stack(weighted_output_error(Mx, G, w, pre=weights(Mx)[0], post=weights(Mx)[1]))

    h = 1e-5
    fd = np.stack([(r(x0 + h * e) - r(x0 - h * e)) / (2 * h) for e in np.eye(x0.size)], axis=1)
    assert np.linalg.norm(J - fd) <= 1e-4 * np.linalg.norm(fd)
    kw = {"controller": ctrl, "spectrum": [1.0, 1.0], "solver": "lstsq", "radius_constraint": False}
    fixed = crpe_fit(_shell_frf(), 1, 1, 12, **kw)
    full = crpe_fit(_shell_frf(), 1, 1, 12, weight_derivative="finite-difference", **kw)
    assert full.ok and full.weighted_error < fixed.weighted_error


# ---------------------------------------------------------------------------------------------- refusals
def test_refusals_name_the_parameter() -> None:
    M = MFD(A1, B2[:1], 1, T)
    w = _lines(6)
    G = M.frequency_response(w)
    with pytest.raises(InputError, match=r"a=2, b=2, d=1 \(full A\) has 8 parameters per output \(16 in all\) "
                                         r"but the lines give only 4 real equations per output"):
        crpe_fit(_F(G[:1]), 2, 2, 1)
    over = crpe_fit(_F(G[:3]), 2, 2, 1)  # enough equations, but an order-1 plant: rank deficient
    assert over.status.startswith("failed: ") and "rank 12 < 16" in over.status and over.model is None
    with pytest.raises(InputError, match="pre must have shape"):
        kronecker_problem(G, w, T, pre=np.ones((6, 2, 3)))
    with pytest.raises(InputError, match="post must have shape"):
        kronecker_problem(G, w, T, post=np.ones((6, 3, 1)))
    with pytest.raises(InputError, match="post must contain only finite"):
        kronecker_problem(G, w, T, post=np.full((6, 2, 1), np.inf))
    Gn = G.copy()
    Gn[2, 1, 0] = np.nan
    with pytest.raises(InputError, match=r"G must be finite .* G\[2, 1, 0\]"):
        crpe_fit(_F(Gn))
    with pytest.raises(InputError, match="frf must be a crident.frequency.FrequencyResponse"):
        crpe_fit(G)
    with pytest.raises(InputError, match="excited must be a boolean"):
        crpe_fit(_F(G), excited=np.ones((6, 2)))
    with pytest.raises(InputError, match="spectrum .* is required"):
        crpe_fit(_F(G), controller=_mpc(T, PH=5, MH=1))
    with pytest.raises(InputError, match="spectrum and Wy need a controller"):
        crpe_fit(_F(G), spectrum=[1.0, 1.0])
    with pytest.raises(InputError, match="spectrum .* must have shape"):
        crpe_fit(_F(G), controller=_mpc(T, PH=5, MH=1), spectrum=[1.0, 1.0, 1.0])
    with pytest.raises(InputError, match="Wy must be"):
        crpe_fit(_F(G), controller=_mpc(T, PH=5, MH=1), spectrum=[1.0, 1.0], Wy=np.ones(3))
    with pytest.raises(InputError, match="solver must be one of"):
        crpe_fit(_F(G), solver="ipopt")
    with pytest.raises(InputError, match="sk_iterations must be an integer"):
        crpe_fit(_F(G), sk_iterations=0)
    with pytest.raises(InputError, match="a_structure must be one of"):
        crpe_fit(_F(G), a_structure="banded")
    with pytest.raises(InputError, match="line_weights must be"):
        kronecker_problem(G, w, T, line_weights=-np.ones(6))
    with pytest.raises(InputError, match="controller must have loop_responses"):
        control_relevant_weights(M, 3.0, [1.0, 1.0], w, T)
    with pytest.raises(InputError, match="differs from the model's sampling time"):
        control_relevant_weights(M, _mpc(T, PH=5, MH=1), [1.0, 1.0], w, 2 * T)
    with pytest.raises(InputError, match=r"w: line 0 \(w = 0 rad/min\) is a pole of the controller"):
        crpe_fit(_F(G, np.r_[0, np.arange(2, 7)]), controller=_mpc(T, PH=5, MH=1), spectrum=[1.0, 1.0])
    with pytest.raises(InputError, match="E must have shape"):
        spectral_radius(np.ones((6, 2)), M, _mpc(T, PH=5, MH=1), w, T)
    with pytest.raises(InputError, match="model0 must be an MFD"):
        gauss_newton(G, w, "m")
    with pytest.raises(InputError, match="weight_derivative must be one of"):
        crpe_fit(_F(G), weight_derivative="exact")
