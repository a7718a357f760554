"""Tests of crident.plants against independent computations (scipy.signal, python-control, analytic)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal as sig
from crident.plants import (
    PLANTS,
    LinearPlant,
    get_plant,
    jacobsen_skogestad,
    model0,
    shell_ch3,
    shell_ch3_modified,
    shell_fractionator,
    siso_table10,
)
from hypothesis import assume, given, settings
from hypothesis import strategies as st

control = pytest.importorskip("control")


# ----------------------------------------------------------------------------- helpers
def markov(A, B, C, D, n):
    """Impulse-response (Markov) parameters h[0..n-1], shape (n, p, m)."""
    out = [D]
    Ak_B = B
    for _ in range(n - 1):
        out.append(C @ Ak_B)
        Ak_B = A @ Ak_B
    return np.array(out)


def ss_freq(A, B, C, D, z):
    """C (zI - A)^-1 B + D at each z, shape (len(z), p, m)."""
    n = A.shape[0]
    return np.array([C @ np.linalg.solve(zk * np.eye(n) - A, B) + D for zk in z])


def continuous_ss(plant: LinearPlant):
    """Delay-free continuous state space: one state per term (independent of the package code)."""
    p, m = plant.shape
    terms = [(i, j, K, tau) for i in range(p) for j in range(m) for K, tau, _ in plant.elements[i][j]]
    n = len(terms)
    A = np.diag([-1.0 / tau for *_, tau in terms])
    B = np.zeros((n, m))
    C = np.zeros((p, n))
    for r, (i, j, K, tau) in enumerate(terms):
        B[r, j] = K / tau
        C[i, r] = 1.0
    return A, B, C, np.zeros((p, m))


DELAY_FREE = LinearPlant(
    [
        [[(2.0, 5.0, 0.0), (-0.5, 1.3, 0.0)], 0],
        [(1.5, 7.0, 0.0), [(0.7, 2.0, 0.0), (0.3, 11.0, 0.0), (-1.1, 0.4, 0.0)]],
        [[], (-3.0, 3.0, 0.0)],
    ]
)

FRACTIONAL = LinearPlant(
    [
        [[(2.0, 5.0, 0.7)], [(-1.2, 3.0, 4.3), (0.4, 9.0, 2.0)]],
        [[(1.5, 7.0, 6.0)], 0],
    ]
)


# ----------------------------------------------------------------------------- construction / validation
def test_shape_gain_and_zero_elements():
    assert DELAY_FREE.shape == (3, 2)
    G = DELAY_FREE.gain()
    np.testing.assert_allclose(G, [[1.5, 0.0], [1.5, -0.1], [0.0, -3.0]], atol=1e-15)
    assert DELAY_FREE.input_names == ("u1", "u2")
    assert DELAY_FREE.output_names == ("y1", "y2", "y3")
    assert not DELAY_FREE.has_delay and FRACTIONAL.has_delay


@pytest.mark.parametrize(
    ("elements", "match"),
    [
        ([[(1.0, 0.0, 0.0)]], "tau"),
        ([[(1.0, -2.0, 0.0)]], "tau"),
        ([[(1.0, 2.0, -1.0)]], "theta"),
        ([[(math.inf, 2.0, 0.0)]], "K"),
        ([[(math.nan, 2.0, 0.0)]], "K"),
        ([[(1.0, 2.0, 0.0), (1.0, 2.0, 0.0)], [(1.0, 2.0, 0.0)]], "ragged"),
        ([], "elements"),
        ([[]], "elements"),
        ([[(1.0, 2.0)]], "term"),
        ([[5.0]], "only 0"),
        ([["abc"]], "elements"),
    ],
)
def test_bad_elements_raise(elements, match):
    with pytest.raises(ValueError, match=match):
        LinearPlant(elements)


def test_bad_names_and_disturbance_raise():
    with pytest.raises(ValueError, match="input_names"):
        LinearPlant([[(1.0, 2.0, 0.0)]], input_names=["a", "b"])
    with pytest.raises(ValueError, match="output_names"):
        LinearPlant([[(1.0, 2.0, 0.0)]], output_names=["a", "b"])
    with pytest.raises(ValueError, match="disturbance must have p=2"):
        LinearPlant([[(1.0, 2.0, 0.0)], [0]], disturbance=siso_table10())


def test_bad_signal_arguments_raise():
    P = model0()
    with pytest.raises(ValueError, match=r"u must have shape \(N, m=2\)"):
        P.simulate(np.zeros((10, 3)), 15.0)
    with pytest.raises(ValueError, match=r"u must have shape"):
        P.simulate(np.zeros(10), 15.0)
    with pytest.raises(ValueError, match=r"u must have shape"):
        P.periodic_steady_state(np.zeros((10, 1)), 15.0)
    with pytest.raises(ValueError, match="T must be"):
        P.simulate(np.zeros((10, 2)), 0.0)
    with pytest.raises(ValueError, match="T must be"):
        P.discretize(-1.0)
    with pytest.raises(ValueError, match="x0 must have shape"):
        P.simulate(np.zeros((10, 2)), 15.0, x0=np.zeros(3))
    with pytest.raises(ValueError, match="Ns must be"):
        P.line_response([0, 1], 0, 15.0)
    with pytest.raises(ValueError, match="indices"):
        P.line_response([0.5], 10, 15.0)
    with pytest.raises(ValueError, match="u_const"):
        P.steady_state([1.0], 15.0)
    # 1-D input is accepted for SISO plants only
    y, _ = siso_table10().simulate(np.ones(5), 1.0)
    assert y.shape == (5, 1)


# ----------------------------------------------------------------------------- ZOH discretisation
def test_zoh_matches_scipy_cont2discrete_delay_free():
    T = 0.8
    A, B, C, D = DELAY_FREE.discretize(T)
    Ad, Bd, Cd, Dd, _ = sig.cont2discrete(continuous_ss(DELAY_FREE), T, method="zoh")
    h = markov(A, B, C, D, 60)
    h_ref = markov(Ad, Bd, Cd, Dd, 60)
    assert np.max(np.abs(h - h_ref)) < 1e-12
    w = np.linspace(0.01, np.pi / T, 37)
    z = np.exp(1j * w * T)
    np.testing.assert_allclose(
        DELAY_FREE.sampled_frequency_response(w, T), ss_freq(Ad, Bd, Cd, Dd, z), rtol=0, atol=1e-12
    )


def test_zoh_integer_delay_is_pure_shift_of_scipy_result():
    # theta = 3 T exactly: impulse response of the delay-free ZOH model shifted by 3 samples
    T = 2.0
    P = LinearPlant([[(1.7, 4.0, 6.0)]])
    P0 = LinearPlant([[(1.7, 4.0, 0.0)]])
    Ad, Bd, Cd, Dd, _ = sig.cont2discrete(continuous_ss(P0), T, method="zoh")
    h_ref = markov(Ad, Bd, Cd, Dd, 40)[:, 0, 0]
    h = markov(*P.discretize(T), 43)[:, 0, 0]
    np.testing.assert_allclose(h[3:], h_ref, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(h[:3], 0.0)
    assert P.n_states(T) == 1 + 3  # one lag state + three delay states


@pytest.mark.parametrize("T", [0.5, 1.0, 2.5, 4.0])
def test_fractional_delay_step_response_is_analytic(T):
    N = 80
    u = np.ones((N, 2))
    y, _ = FRACTIONAL.simulate(u, T)
    t = np.arange(N) * T
    ref = np.zeros((N, 2))
    for i in range(2):
        for j in range(2):
            for K, tau, theta in FRACTIONAL.elements[i][j]:
                ref[:, i] += np.where(t >= theta, K * (1.0 - np.exp(-(t - theta) / tau)), 0.0)
    assert np.max(np.abs(y - ref)) < 1e-12
    # the state-space realisation gives the same step response
    A, B, C, D = FRACTIONAL.discretize(T)
    x = np.zeros(A.shape[0])
    y_ss = np.empty_like(y)
    for k in range(N):
        y_ss[k] = C @ x + D @ u[k]
        x = A @ x + B @ u[k]
    assert np.max(np.abs(y_ss - ref)) < 1e-12


@settings(max_examples=25, deadline=None, derandomize=True)  # reproducible (seeded) examples
@given(
    K=st.floats(-5, 5),
    tau=st.floats(0.05, 50),
    theta=st.floats(0, 30),
    T=st.floats(0.1, 10),
)
def test_step_response_analytic_property(K, tau, theta, T):
    r = theta / T
    # delays within 1e-12 (relative) of a whole number of samples are snapped to it by design
    assume(r == round(r) or abs(r - round(r)) > 1e-9)
    P = LinearPlant([[(K, tau, theta)]])
    N = 30
    y, _ = P.simulate(np.ones((N, 1)), T)
    t = np.arange(N) * T
    # for samples within rounding of theta the two branches agree to O(|t - theta|/tau)
    ref = np.where(t >= theta, K * (1.0 - np.exp(-(t - theta) / tau)), 0.0)
    near = np.abs(t - theta) < 1e-8 * max(theta, 1.0)
    assert np.max(np.abs(y[~near, 0] - ref[~near]), initial=0.0) < 1e-11 * max(1.0, abs(K))


def test_sampled_frequency_response_equals_state_space_at_unit_circle():
    for plant, T in [(FRACTIONAL, 1.0), (FRACTIONAL, 2.5), (shell_ch3(), 4.0), (shell_fractionator(), 3.0)]:
        w = np.linspace(0.0, np.pi / T, 41)
        H = plant.sampled_frequency_response(w, T)
        H_ss = ss_freq(*plant.discretize(T), np.exp(1j * w * T))
        np.testing.assert_allclose(H, H_ss, rtol=0, atol=1e-11)
        np.testing.assert_allclose(H[0].real, plant.gain(), atol=1e-12)


def test_sampled_response_tends_to_continuous_for_small_T():
    # ZOH response = G(jw) * (1 - e^{-jwT})/(jwT) e^{...} -> G(jw) as T -> 0 (first-order accurate)
    w = np.array([0.01, 0.05, 0.2])
    G = shell_ch3().frequency_response(w)
    H = shell_ch3().sampled_frequency_response(w, 1e-3)
    np.testing.assert_allclose(H, G, rtol=0, atol=1e-3)


def test_continuous_frequency_response_vs_scipy_freqs():
    w = np.logspace(-3, 1, 25)
    G = FRACTIONAL.frequency_response(w)
    for i in range(2):
        for j in range(2):
            ref = np.zeros(w.size, dtype=complex)
            for K, tau, theta in FRACTIONAL.elements[i][j]:
                _, h = sig.freqs([K], [tau, 1.0], worN=w)
                ref += h * np.exp(-1j * w * theta)
            np.testing.assert_allclose(G[:, i, j], ref, rtol=1e-13, atol=1e-15)


# ----------------------------------------------------------------------------- simulation
def test_simulate_continues_from_x_final_and_steady_state():
    rng = np.random.default_rng(7)
    T = 2.5
    u = rng.standard_normal((50, 2))
    y_all, x_all = FRACTIONAL.simulate(u, T)
    y1, x1 = FRACTIONAL.simulate(u[:17], T)
    y2, x2 = FRACTIONAL.simulate(u[17:], T, x0=x1)
    np.testing.assert_allclose(np.vstack([y1, y2]), y_all, atol=1e-13)
    np.testing.assert_allclose(x2, x_all, atol=1e-13)
    uc = np.array([0.7, -1.3])
    xs = FRACTIONAL.steady_state(uc, T)
    y, xf = FRACTIONAL.simulate(np.tile(uc, (20, 1)), T, x0=xs)
    np.testing.assert_allclose(y, np.tile(FRACTIONAL.gain() @ uc, (20, 1)), atol=1e-13)
    np.testing.assert_allclose(xf, xs, atol=1e-13)


def test_simulate_matches_scipy_dlsim_from_random_state():
    rng = np.random.default_rng(3)
    T = 4.0
    P = shell_ch3_modified()
    A, B, C, D = P.discretize(T)
    x0 = rng.standard_normal(A.shape[0])
    u = rng.standard_normal((120, 2))
    y, xf = P.simulate(u, T, x0=x0)
    _, y_ref, x_ref = sig.dlsim((A, B, C, D, T), u, x0=x0)
    np.testing.assert_allclose(y, y_ref, atol=1e-12)
    np.testing.assert_allclose(xf, A @ x_ref[-1] + B @ u[-1], atol=1e-12)


# ----------------------------------------------------------------------------- periodic steady state
def multisine(Ns, m, seed, harmonics):
    rng = np.random.default_rng(seed)
    k = np.arange(Ns)[:, None]
    u = np.zeros((Ns, m))
    for j in range(m):
        phases = rng.uniform(0, 2 * np.pi, len(harmonics))
        for h, ph in zip(harmonics, phases, strict=True):
            u[:, j] += np.cos(2 * np.pi * h * k[:, 0] / Ns + ph)
    return u


def test_periodic_steady_state_model0_matches_long_simulation():
    P, T, Ns = model0(), 15.0, 210  # design of Section 2.4: T = 15 min, Ns = 210
    u = multisine(Ns, 2, seed=11, harmonics=range(1, 27))
    y_pss = P.periodic_steady_state(u, T)
    y_long, _ = P.simulate(np.tile(u, (60, 1)), T)
    assert np.max(np.abs(y_long[-Ns:] - y_pss)) < 1e-9


@pytest.mark.parametrize(("Ns", "T"), [(64, 4.0), (75, 4.0), (50, 2.5)])
def test_periodic_steady_state_with_delays_random_input(Ns, T):
    # random (non-band-limited) input: DC and Nyquist bins are excited too
    rng = np.random.default_rng(Ns)
    P = shell_ch3() if T == 4.0 else FRACTIONAL
    u = rng.standard_normal((Ns, 2)) + np.array([0.3, -0.2])
    y_pss = P.periodic_steady_state(u, T)
    n_per = int(np.ceil(60 * 60 / (Ns * T))) + 2  # >= 60 slowest time constants
    y_long, _ = P.simulate(np.tile(u, (n_per, 1)), T)
    assert np.max(np.abs(y_long[-Ns:] - y_pss)) < 1e-9


def test_periodic_steady_state_is_fixed_point_of_simulation():
    # simulating one period from the periodic state reproduces the periodic output: check via the
    # exact alternative x_per = (I - A^Ns)^-1 sum A^(Ns-1-k) B u[k]
    P, T, Ns = shell_fractionator(), 4.0, 40
    u = np.random.default_rng(5).standard_normal((Ns, 2))
    A, B, C, D = P.discretize(T)
    x = np.zeros(A.shape[0])
    for k in range(Ns):
        x = A @ x + B @ u[k]
    x_per = np.linalg.solve(np.eye(A.shape[0]) - np.linalg.matrix_power(A, Ns), x)
    y_ref, _ = P.simulate(u, T, x0=x_per)
    np.testing.assert_allclose(P.periodic_steady_state(u, T), y_ref, atol=1e-11)


def test_line_response_bins_and_large_problem_speed():
    P = model0()
    Ns, T = 210, 15.0
    idx = np.array([0, 1, 5, 104, 105, -3, 213])
    H = P.line_response(idx, Ns, T)
    w = 2 * np.pi * np.mod(idx, Ns) / (Ns * T)
    np.testing.assert_allclose(H, P.sampled_frequency_response(w, T), atol=1e-12)
    np.testing.assert_array_equal(H[0], P.gain())
    np.testing.assert_allclose(H[5], np.conj(P.line_response([3], Ns, T)[0]), atol=1e-13)
    assert np.all(P.line_response([105], Ns, T).imag == 0)  # Nyquist bin z = -1 is real
    # Ns = 8192, m = 6 stays vectorised (and cached): y is consistent with line_response
    big = LinearPlant([[[(1.0 + i + j, 10.0 + 3 * j, 2.0 * i)] for j in range(6)] for i in range(3)])
    u = np.random.default_rng(0).standard_normal((8192, 6))
    y = big.periodic_steady_state(u, 1.5)
    Y = np.fft.fft(y, axis=0)
    U = np.fft.fft(u, axis=0)
    k = np.array([0, 1, 100, 4096, 8000])
    np.testing.assert_allclose(
        Y[k], np.einsum("kpm,km->kp", big.line_response(k, 8192, 1.5), U[k]), rtol=1e-10, atol=1e-8
    )


# ----------------------------------------------------------------------------- gain analysis
def test_model0_svd_matches_thesis_2_48():
    U, S, Vt = model0().svd()
    # thesis (2.48): U, S, V (V printed as [.]^T, columns are input directions)
    np.testing.assert_allclose(np.round(S, 4), [197.2087, 1.3914], atol=0)
    np.testing.assert_allclose(np.round(U, 4), [[-0.6246, -0.7809], [-0.7809, 0.6246]], atol=0)
    np.testing.assert_allclose(np.round(Vt.T, 4), [[-0.7066, -0.7077], [0.7077, -0.7066]], atol=0)
    np.testing.assert_allclose(U @ np.diag(S) @ Vt, model0().gain(), atol=1e-12)
    np.testing.assert_allclose(model0().low_gain_direction(), Vt[1])
    np.testing.assert_allclose(model0().high_gain_direction(), Vt[0])
    assert math.isclose(model0().condition_number(), 197.2087 / 1.3914, rel_tol=1e-4)
    # the low-gain direction really has the smallest gain
    K = model0().gain()
    assert math.isclose(np.linalg.norm(K @ model0().low_gain_direction()), S[1], rel_tol=1e-12)


@pytest.mark.parametrize("factory", [model0, jacobsen_skogestad, shell_fractionator, shell_ch3])
def test_rga_rows_and_columns_sum_to_one(factory):
    P = factory()
    R = P.rga()
    np.testing.assert_allclose(R.sum(axis=0), 1.0, atol=1e-10)
    np.testing.assert_allclose(R.sum(axis=1), 1.0, atol=1e-10)
    K = P.gain()
    lam11 = 1.0 / (1.0 - K[0, 1] * K[1, 0] / (K[0, 0] * K[1, 1]))  # analytic 2x2 formula
    assert math.isclose(R[0, 0], lam11, rel_tol=1e-12)


def test_rga_singular_raises_and_generalised_rga():
    with pytest.raises(ValueError, match="nonsingular"):
        LinearPlant([[(1.0, 1.0, 0.0), (1.0, 1.0, 0.0)], [(2.0, 1.0, 0.0), (2.0, 1.0, 0.0)]]).rga()
    R = DELAY_FREE.rga()  # 3x2: G * pinv(G).T, columns sum to 1 when G has full column rank
    np.testing.assert_allclose(R.sum(axis=0), 1.0, atol=1e-12)


# ----------------------------------------------------------------------------- named plants
def test_named_plants_gains_and_registry():
    np.testing.assert_allclose(model0().gain(), [[87.8, -86.4], [108.2, -109.6]])  # (2.47)
    np.testing.assert_allclose(jacobsen_skogestad().gain(), [[0.878, -0.864], [1.082, -1.096]])
    np.testing.assert_allclose(shell_fractionator().gain(), [[1.77, 5.88], [5.72, 6.90]])  # (2.103)
    for f in (shell_ch3, shell_ch3_modified):  # (3.79), (3.81)
        P = f()
        np.testing.assert_allclose(P.gain(), [[4.05, 1.77], [5.39, 5.72]])
        assert P.disturbance is not None and P.disturbance.shape == (2, 1)
        np.testing.assert_allclose(P.disturbance.gain(), [[1.44], [1.83]])
        assert [t.theta for t in P.disturbance.terms] == [27.0, 15.0]
    assert [t.theta for t in shell_ch3().terms] == [27.0, 28.0, 18.0, 14.0]
    assert [t.theta for t in shell_ch3_modified().terms] == [50.0, 60.0, 50.0, 60.0]
    assert siso_table10().elements == ((((1.0, 10.0, 0.0),),),)
    for name, f in PLANTS.items():
        assert isinstance(f(), LinearPlant)
        assert get_plant(name).shape == f().shape
    with pytest.raises(ValueError, match="known names: .*model0"):
        get_plant("nope")


# ----------------------------------------------------------------------------- python-control
def test_to_control_discrete_matches_python_control_sampling_and_response():
    T = 0.8
    sysd = DELAY_FREE.to_control(T)
    assert sysd.dt == T
    w = np.linspace(0.01, 3.0, 20)
    H = DELAY_FREE.sampled_frequency_response(w, T)
    sysc = DELAY_FREE.to_control()
    for i in range(3):  # python-control's own ZOH sampling, element-wise (MIMO tf->ss needs slycot)
        for j in range(2):
            ref = control.sample_system(control.ss(sysc[i, j]), T, method="zoh")
            np.testing.assert_allclose(ref(np.exp(1j * w * T)), H[:, i, j], atol=1e-10)
    np.testing.assert_allclose(np.moveaxis(sysd(np.exp(1j * w * T)), -1, 0), H, atol=1e-12)
    # with fractional delays: python-control's own step response of the exported system is analytic
    sys_f = FRACTIONAL.to_control(2.5)
    resp = control.step_response(sys_f, T=np.arange(40) * 2.5)
    y_ours, _ = FRACTIONAL.simulate(np.tile([1.0, 0.0], (40, 1)), 2.5)
    np.testing.assert_allclose(resp.outputs[:, 0, :].T, y_ours, atol=1e-12)


def test_to_control_continuous_and_from_control_roundtrip():
    sysc = DELAY_FREE.to_control()
    w = np.logspace(-3, 1, 15)
    np.testing.assert_allclose(
        np.moveaxis(sysc(1j * w), -1, 0), DELAY_FREE.frequency_response(w), rtol=1e-10, atol=1e-12
    )
    back = LinearPlant.from_control(sysc)
    np.testing.assert_allclose(back.frequency_response(w), DELAY_FREE.frequency_response(w), atol=1e-10)
    np.testing.assert_allclose(back.gain(), DELAY_FREE.gain(), atol=1e-12)
    # MIMO state-space input (one state per term, repeated time constants): terms are merged
    A, B, C, D = continuous_ss(DELAY_FREE)
    back_ss = LinearPlant.from_control(control.ss(A, B, C, D))
    np.testing.assert_allclose(back_ss.frequency_response(w), DELAY_FREE.frequency_response(w), atol=1e-10)
    merged = LinearPlant([[[(1.0, 2.0, 0.0), (2.0, 2.0, 0.0)]]])
    (K, tau, theta), = LinearPlant.from_control(control.ss(*continuous_ss(merged))).elements[0][0]
    assert math.isclose(K, 3.0, rel_tol=1e-12) and math.isclose(tau, 2.0, rel_tol=1e-12) and theta == 0
    # transfer function with a cancelling pole/zero pair: (s+1)/((s+1)(2s+1)) -> 1/(2s+1)
    (K, tau, _), = LinearPlant.from_control(control.tf([1.0, 1.0], [2.0, 3.0, 1.0])).elements[0][0]
    assert math.isclose(K, 1.0, rel_tol=1e-10) and math.isclose(tau, 2.0, rel_tol=1e-10)


def test_to_control_with_delays_needs_pade_or_T():
    with pytest.raises(ValueError, match="pade_order"):
        shell_ch3().to_control()
    with pytest.raises(ValueError, match="pade_order must be"):
        shell_ch3().to_control(pade_order=-1)
    sysp = shell_ch3().to_control(pade_order=6)
    w = np.array([1e-3, 0.01, 0.03])  # Pade(6) is very accurate for w*theta <= 1
    np.testing.assert_allclose(np.moveaxis(sysp(1j * w), -1, 0), shell_ch3().frequency_response(w), atol=1e-6)


@pytest.mark.parametrize(
    ("sys_factory", "match"),
    [
        (lambda: control.tf([1.0], [1.0, 1.0], 1.0), "continuous"),
        (lambda: control.tf([1.0, 0.0], [1.0, 1.0]), "strictly proper"),
        (lambda: control.tf([1.0], [1.0, 0.2, 1.0]), "complex"),
        (lambda: control.tf([1.0], [1.0, -1.0]), "s >= 0"),
        (lambda: control.tf([1.0], [1.0, 2.0, 1.0]), "repeated"),
        (lambda: "not a system", "python-control"),
        (lambda: control.ss([[-1.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]]), "defective"),
        (lambda: control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.5]]), "feedthrough"),
    ],
)
def test_from_control_rejects_unsupported(sys_factory, match):
    with pytest.raises(ValueError, match=match):
        LinearPlant.from_control(sys_factory())
