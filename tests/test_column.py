"""Tests of the nonlinear Weischedel-McAvoy column (crident.plants.column) against Table 4 and independent
computations: numpy re-evaluations of the balances, bubble points and energy balances from the reported flows,
finite-difference gains from the steady-state solver, scipy's BDF as a second integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from crident.plants import DistillationColumn, weischedel_mcavoy
from crident.plants import column_data as C
from crident.plants.column import NSTAGES, NX, _functions

from crident.errors import InputError

TABLE4 = {"xD": 0.99, "xB": 0.01, "T_top": 608.0, "T_bottom": 642.24}


@pytest.fixture(scope="module")
def col() -> DistillationColumn:
    return weischedel_mcavoy()


@pytest.fixture(scope="module")
def ss(col):
    return col.nominal


@pytest.fixture(scope="module")
def lin(col):
    return col.linearize()


@pytest.fixture(scope="module")
def steps(col):
    return col.step_responses(size=0.01, T=2.0, N=40)


def _psat(i, t_c):
    return np.exp(C.ANTOINE_A[i] - C.ANTOINE_B[i] / (t_c + C.ANTOINE_C[i]))


# ----------------------------------------------------------------------------- Table 4 steady state
def test_table4_steady_state(ss):
    assert ss.xD == pytest.approx(TABLE4["xD"], abs=1e-3)
    assert ss.xB == pytest.approx(TABLE4["xB"], abs=1e-3)
    assert ss.T_degR[-1] == pytest.approx(TABLE4["T_top"], abs=1.0)
    assert ss.T_degR[0] == pytest.approx(TABLE4["T_bottom"], abs=1.0)
    assert ss.u.tolist() == [C.L_NOMINAL, C.V_NOMINAL]
    # temperatures rise monotonically from the condenser to the reboiler
    assert np.all(np.diff(ss.T_degR) < 0)
    assert ss.T_degR[C.OUTPUT_TRAYS[0]] < ss.T_degR[C.OUTPUT_TRAYS[1]]


def test_state_count_is_56(col):
    assert NX == 56
    assert col.x_nominal.shape == (56,)
    assert col.shape == (2, 2)


def test_mass_balances_close(ss):
    assert ss.residual < 1e-8
    F, zF = C.F_NOMINAL, C.Z_FEED
    assert ss.D + ss.B == pytest.approx(F, abs=1e-8)
    assert ss.D * ss.xD + ss.B * ss.xB == pytest.approx(F * zF, abs=1e-8)
    # per stage, recomputed with numpy from the reported flows and compositions
    L, V, x, y = ss.L, ss.V, ss.xs, ss.ys  # L[j-1] leaves stage j (j = 1..28); V[j] leaves stage j (0..27)
    n = C.N_TRAYS
    for j in range(1, n + 1):
        f = F if j == C.FEED_TRAY else 0.0
        total = L[j] + V[j - 1] - L[j - 1] - V[j] + f
        comp = L[j] * x[j + 1] + V[j - 1] * y[j - 1] - L[j - 1] * x[j] - V[j] * y[j] + f * zF
        assert abs(total) < 1e-8 and abs(comp) < 1e-8, j
    assert abs(L[0] * x[1] - V[0] * y[0] - ss.B * x[0]) < 1e-8  # reboiler
    assert abs(V[n] * y[n] - (L[n] + ss.D) * x[n + 1]) < 1e-8  # condenser


def test_bubble_points_and_vle(col, ss):
    """Every stage temperature solves sum x_i P_i(T) = P (numpy Antoine), and the vapour follows Murphree."""
    t = ss.T_degR / 1.8 - 273.15
    p = ss.xs * _psat(0, t) + (1 - ss.xs) * _psat(1, t)
    np.testing.assert_allclose(p, ss.pressure_kpa, rtol=1e-12)
    ystar = ss.xs * _psat(0, t) / ss.pressure_kpa
    E = col.calibration.efficiency
    assert ss.ys[0] == pytest.approx(ystar[0], rel=1e-12)
    for j in range(1, C.N_TRAYS + 1):
        assert ss.ys[j] == pytest.approx(ss.ys[j - 1] + E * (ystar[j] - ss.ys[j - 1]), rel=1e-12)
    # pressure: linear from the reboiler to the condenser
    np.testing.assert_allclose(np.diff(ss.pressure_kpa), np.diff(ss.pressure_kpa)[0], rtol=1e-10)
    assert ss.pressure_kpa[0] > ss.pressure_kpa[-1]


def test_energy_balances_hold(col, ss):
    """The pseudo-steady-state energy balance of every tray, recomputed with numpy enthalpies."""
    t = ss.T_degR / 1.8 - 273.15
    cp, lam = C.CP_LIQUID, C.LATENT_HEAT

    def hl(z, tc):
        return (z * cp[0] + (1 - z) * cp[1]) * (tc - C.T_REF_C)

    def hv(z, tc):
        return hl(z, tc) + z * lam[0] + (1 - z) * lam[1]

    q = col.calibration.q
    lo, hi = 50.0, 100.0  # the feed's bubble point at the feed-tray pressure, by bisection
    for _ in range(200):
        mid = (lo + hi) / 2
        f = C.Z_FEED * _psat(0, mid) + (1 - C.Z_FEED) * _psat(1, mid) - ss.pressure_kpa[C.FEED_TRAY]
        lo, hi = (lo, mid) if f > 0 else (mid, hi)
    tF = (lo + hi) / 2
    hF = hl(C.Z_FEED, tF) + (1 - q) * (C.Z_FEED * lam[0] + (1 - C.Z_FEED) * lam[1])
    L, V, x, y = ss.L, ss.V, ss.xs, ss.ys
    for j in range(1, C.N_TRAYS + 1):
        F_h = C.F_NOMINAL * hF if j == C.FEED_TRAY else 0.0
        into = L[j] * hl(x[j + 1], t[j + 1]) + V[j - 1] * hv(y[j - 1], t[j - 1]) + F_h
        out = L[j - 1] * hl(x[j], t[j]) + V[j] * hv(y[j], t[j])
        assert into == pytest.approx(out, rel=1e-10), j
    # the vapour grows up the column (methanol's smaller latent heat): D = V_27 - L = 0.75
    assert V[-1] > V[0] * 1.05


def test_calibration_parameters_are_physical(col):
    cal = col.calibration
    assert 0.9 < cal.q < 1.2  # near-saturated (slightly subcooled) liquid feed
    assert 0.9 < cal.efficiency < 1.1
    assert 95 < cal.p_top < cal.p_bottom < 140  # about 1 atm at the top
    assert set(cal.to_dict()) == {"q", "efficiency", "p_top_kpa", "p_bottom_kpa"}


def test_steady_state_solver_at_other_inputs(col, ss):
    s2 = col.steady_state([0.01, 0.0])
    assert s2.residual < 1e-8
    assert s2.xD > ss.xD  # more reflux: purer distillate, dirtier bottoms
    assert s2.xB > ss.xB
    assert col.steady_state((0.0, 0.0)) is col.nominal


# ----------------------------------------------------------------------------- linearisation
def test_gain_signs_and_conditioning(lin):
    K = lin.gain
    assert K[0, 0] < 0 and K[1, 0] < 0  # more reflux cools both trays
    assert K[0, 1] > 0 and K[1, 1] > 0  # more boilup heats both
    assert lin.condition_number > 50
    assert lin.condition_number == pytest.approx(lin.singular_values[0] / lin.singular_values[1])
    v = lin.low_gain_direction
    angle = math.degrees(math.acos(abs(v @ np.array([1.0, 1.0])) / math.sqrt(2)))
    assert angle < 10  # near [1 1]
    np.testing.assert_allclose(lin.U @ np.diag(lin.singular_values) @ lin.Vt, K, atol=1e-9)


def test_gain_matches_finite_difference_of_steady_states(col, lin):
    """The Jacobian gain against central differences of the nonlinear steady states (independent path)."""
    h = 1e-5
    G = np.empty((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        yp = col.steady_state(e).T_degR[list(C.OUTPUT_TRAYS)]
        ym = col.steady_state(-e).T_degR[list(C.OUTPUT_TRAYS)]
        G[:, j] = (yp - ym) / (2 * h)
    np.testing.assert_allclose(G, lin.gain, rtol=1e-4)


def test_dominant_time_constant_in_5_to_20_min(lin):
    tau = lin.time_constants
    assert 5.0 <= tau[0] <= 20.0
    assert np.all(tau > 0)  # stable
    assert tau[1] < tau[0]


def test_discretize_matches_expm(lin):
    from scipy.linalg import expm

    Ad, Bd, Cd, Dd = lin.discretize(2.0)
    np.testing.assert_allclose(Ad, expm(lin.A * 2.0), rtol=1e-9, atol=1e-12)
    # Bd = A^-1 (Ad - I) B
    np.testing.assert_allclose(Bd, np.linalg.solve(lin.A, (Ad - np.eye(NX)) @ lin.B), rtol=1e-6, atol=1e-10)
    assert Dd.shape == (2, 2) and not Dd.any()


# ----------------------------------------------------------------------------- simulation
def test_simulate_at_rest_stays_at_rest(col):
    y, xf = col.simulate(np.zeros((5, 2)), 2.0)
    assert y.shape == (5, 2)
    assert np.abs(y).max() < 1e-9
    np.testing.assert_allclose(xf, col.x_nominal, atol=1e-9)


def test_simulate_matches_linearisation_for_small_steps(col, lin):
    """Random steps of 1e-4 mol/min: the nonlinear response agrees with the ZOH linearisation within 1 % of its
    peak (measured 0.43 %); at 1e-2 mol/min the nonlinearity shows (measured 19 %, asserted > 5 %)."""
    rel = []
    for a in (1e-4, 1e-2):
        rng = np.random.default_rng(3)
        u = np.repeat(rng.choice([-a, a], size=(6, 2)), 5, axis=0)
        y, _ = col.simulate(u, 2.0)
        y_lin = lin.simulate(u, 2.0)
        assert np.abs(y[0]).max() < 1e-9
        rel.append(np.abs(y - y_lin).max() / np.abs(y_lin).max())
    assert rel[0] < 0.01
    assert rel[1] > 0.05


def test_column_runs_in_run_experiment(col):
    """The plant protocol of crident.estimation.run_experiment (shape, simulate -> (y, x_final))."""
    from crident.estimation.experiment import run_experiment

    u = np.column_stack([np.sin(np.arange(8) * np.pi / 4), np.cos(np.arange(8) * np.pi / 4)]) * 1e-3
    e = run_experiment(col, u, cycles=2, T=2.0)
    y_all, _ = col.simulate(np.tile(u, (2, 1)), 2.0)
    np.testing.assert_allclose(e.y, y_all[8:], atol=1e-12)


def test_simulate_against_scipy_bdf(col):
    """A second integrator (scipy BDF with the CasADi Jacobian) on four ZOH intervals."""
    import casadi as ca
    from scipy.integrate import solve_ivp

    fs = _functions()
    par = np.array([col.calibration.q, col.calibration.efficiency, col.calibration.p_top, col.calibration.p_bottom])
    xs = ca.SX.sym("x", NX)
    us = ca.SX.sym("u", 2)
    f = fs["f"](xs, us, par)
    jac = ca.Function("j", [xs, us], [ca.jacobian(f, xs)])
    u = np.array([[0.01, 0.0], [0.01, 0.01], [-0.01, 0.005], [0.0, -0.01]])
    x = col.x_nominal
    ys = []
    for k in range(u.shape[0]):
        ys.append(col.output(x)[0])
        ua = col.u_nominal + u[k]
        r = solve_ivp(lambda t, z, ua=ua: np.asarray(fs["f"](z, ua, par)).ravel(), (0, 2.0), x, method="BDF",
                      jac=lambda t, z, ua=ua: np.asarray(jac(z, ua)), rtol=1e-10, atol=1e-12)
        assert r.success
        x = r.y[:, -1]
    y, xf = col.simulate(u, 2.0)
    np.testing.assert_allclose(y, np.array(ys), atol=1e-4)
    np.testing.assert_allclose(xf, x, atol=1e-6)


def test_simulate_continues_from_x_final(col):
    u = np.column_stack([np.linspace(-0.01, 0.01, 8), np.linspace(0.01, -0.01, 8)])
    y, xf = col.simulate(u, 2.0)
    y1, x1 = col.simulate(u[:3], 2.0)
    y2, x2 = col.simulate(u[3:], 2.0, x0=x1)
    np.testing.assert_allclose(np.vstack([y1, y2]), y, atol=1e-12)
    np.testing.assert_allclose(x2, xf, atol=1e-12)


def test_step_responses_signs_and_asymmetry(steps, lin):
    K = lin.gain
    for j in range(2):
        up, dn = steps[f"u{j + 1}+"], steps[f"u{j + 1}-"]
        assert up.shape == (41, 2) and np.abs(up[0]).max() < 1e-9
        for i in range(2):
            assert np.sign(up[-1, i]) == np.sign(K[i, j]) and np.sign(dn[-1, i]) == -np.sign(K[i, j])
    # the asymmetric nonlinearity: +0.01 and -0.01 in L move T7 by amounts that differ by more than 50 %
    a, b = abs(steps["u1+"][-1, 1]), abs(steps["u1-"][-1, 1])
    assert max(a, b) > 1.5 * min(a, b)
    # the linearisation is the small-signal limit: the two nonlinear responses bracket it on average
    lin_final = steps["linear"][0, -1, 1]
    assert min(a, b) < abs(lin_final) < max(a, b)


def test_plot_step_responses_writes_png(col, tmp_path):
    p = tmp_path / "fig37.png"
    assert len(col.plot_step_responses(p, size=0.01, T=2.0, N=5).axes) == 4
    assert p.exists() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("u, match", [
    (np.zeros((4, 3)), "u must have shape"),
    (np.zeros(4), "u must have shape"),
    (np.zeros((0, 2)), "at least one sample"),
    (np.array([[0.0, np.nan]]), "finite"),
    (np.array([[0.0, np.inf]]), "finite"),
    (np.array([[-4.0, 0.0]]), "positive"),
])
def test_simulate_refuses_bad_u(col, u, match):
    with pytest.raises(InputError, match=match):
        col.simulate(u, 2.0)


@pytest.mark.parametrize("T", [0.0, -2.0, float("nan")])
def test_simulate_refuses_bad_T(col, T):
    with pytest.raises(InputError, match="T must"):
        col.simulate(np.zeros((2, 2)), T)


def test_simulate_refuses_bad_x0(col):
    with pytest.raises(InputError, match="x0 must have shape"):
        col.simulate(np.zeros((2, 2)), 2.0, x0=np.zeros(55))
    bad = col.x_nominal
    bad[3] = np.nan
    with pytest.raises(InputError, match="x0 must contain only finite"):
        col.simulate(np.zeros((2, 2)), 2.0, x0=bad)
    bad = col.x_nominal
    bad[C.N_TRAYS + 5] = -1.0
    with pytest.raises(InputError, match="x0 must have positive"):
        col.simulate(np.zeros((2, 2)), 2.0, x0=bad)


def test_refuses_bad_options(col):
    with pytest.raises(InputError, match="rtol"):
        DistillationColumn(rtol=0.0)
    with pytest.raises(InputError, match="size"):
        col.step_responses(size=-1.0)
    with pytest.raises(InputError, match="N must"):
        col.step_responses(N=0)
    with pytest.raises(InputError, match="u must"):
        col.steady_state([0.0, 0.0, 0.0])
    assert NSTAGES == 29


def test_scaled_like_matches_the_reference_singular_value(col, lin):
    K_thesis = np.array([[-35.18, 37.60], [-26.09, 28.55]])  # (2.133), the thesis' ARX gain estimate
    sc = DistillationColumn.scaled_like(K_thesis)
    s_ref = np.linalg.svd(K_thesis, compute_uv=False)
    lin_s = sc.linearize()
    assert lin_s.singular_values[0] == pytest.approx(s_ref[0], rel=1e-12)
    assert sc.output_scale == pytest.approx(lin.singular_values[0] / s_ref[0], rel=1e-12)
    np.testing.assert_allclose(lin_s.gain * sc.output_scale, lin.gain, rtol=1e-12)
    assert lin_s.condition_number == pytest.approx(lin.condition_number, rel=1e-12)
    u = np.full((3, 2), 0.01)
    np.testing.assert_allclose(sc.simulate(u, 2.0)[0] * sc.output_scale, col.simulate(u, 2.0)[0], atol=1e-12)
    assert "degR/" in sc.output_names[0]
    with pytest.raises(InputError, match="output_scale"):
        DistillationColumn(output_scale=-1.0)
    with pytest.raises(InputError, match="K_ref"):
        DistillationColumn.scaled_like(np.zeros((2, 2)))
