"""simulate_loop's nonlinear-plant hook (NonlinearPlant: initial_state / advance / output): a linear plant
stepped through the protocol equals the linear path; the column under a PI equals a loop stepped by hand with
the column's own ``simulate``; MoD-MPC runs on the column; refusals and stops are reported."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import named

from crident.control import (
    MPC,
    MoDMPC,
    StateSpaceStepper,
    is_nonlinear_plant,
    pi_controller,
    simulate_loop,
)
from crident.errors import InputError
from crident.estimation.mod import MoDModel
from crident.reproduce import table8


def test_linear_plant_through_protocol_equals_linear_path() -> None:
    """Model0 under its (2.132) PI and under a constrained MPC, with d_u, d_y and noise: the stepped wrapper
    gives the linear path's u and y to 1e-9."""
    P = named.get_plant("model0")
    T = 15.0
    N = 80
    rng = np.random.default_rng(3)
    r = np.tile([1.0, -0.5], (N, 1))
    d_u = 0.05 * rng.standard_normal((N, 2))
    d_y = 0.02 * rng.standard_normal((N, 2))
    step = StateSpaceStepper(P, T)
    assert is_nonlinear_plant(step) and not is_nonlinear_plant(P)
    for ctrl in (pi_controller(P), MPC(P, T=T, PH=20, MH=5, Ywt=[1, 1], Uwt=[0.1, 0.1], u_max=2.0, u_min=-2.0)):
        a = simulate_loop(P, ctrl, r, T=T, d_u=d_u, d_y=d_y, noise=[0.01, 0.01], seed=4)
        b = simulate_loop(step, ctrl, r, T=T, d_u=d_u, d_y=d_y, noise=[0.01, 0.01], seed=4)
        assert a.stable and b.stable and b.complete
        assert b.poles is None and b.info["nonlinear_plant"]
        np.testing.assert_allclose(b.y, a.y, atol=1e-9, rtol=0)
        np.testing.assert_allclose(b.u, a.u, atol=1e-9, rtol=0)
        np.testing.assert_allclose(b.y_meas, a.y_meas, atol=1e-9, rtol=0)
        np.testing.assert_allclose(b.settling_time, a.settling_time, equal_nan=True)
        np.testing.assert_allclose(b.overshoot, a.overshoot, equal_nan=True)


def test_unstable_nonlinear_run_stops_at_bound() -> None:
    """A PI of the wrong sign on the stepped Model0 has no pole check: the run stops at the bound."""
    P = named.get_plant("model0")
    step = StateSpaceStepper(P, 15.0)
    bad = pi_controller(P).series(-np.eye(2))  # positive feedback
    res = simulate_loop(step, bad, np.array([1.0, -0.5]), T=15.0, N=400, bound=100.0)
    assert not res.stable and "stopped at sample" in res.reason and not res.complete


@pytest.fixture(scope="module")
def column():
    return table8.column()


def _loop_by_hand(col, controller, r, T):
    """The reference: the column stepped sample by sample with its own ``simulate`` (one ZOH interval each),
    the controller's ``step(r[k], y(k))`` giving ``u(k)``."""
    controller.reset()
    x = col.x_nominal.copy()
    u = np.zeros((r.shape[0], 2))
    y = np.zeros((r.shape[0], 2))
    for k in range(r.shape[0]):
        y[k] = col.output(x)[0]
        u[k] = np.asarray(controller.step(r[k], y[k]), dtype=float).reshape(2)
        _, x = col.simulate(u[k:k + 1], T, x0=x)
    return u, y


def test_column_pi_loop_equals_a_loop_by_hand(column) -> None:
    """The column under table8's PI (2.137) through simulate_loop equals the column stepped by hand (1e-9)."""
    ctrl = table8.pi_2_137([0.02, -0.02])
    N = 12
    r = np.tile([0.004, -0.003], (N, 1))
    u_ref, y_ref = _loop_by_hand(column, ctrl, r, table8.T)
    res = simulate_loop(column, ctrl, r, T=table8.T)
    assert res.stable and res.complete and res.poles is None
    np.testing.assert_allclose(res.u, u_ref, atol=1e-9, rtol=0)
    np.testing.assert_allclose(res.y, y_ref, atol=1e-9, rtol=0)
    # advance is one sample of simulate
    x = column.initial_state()
    y_sim, x_sim = column.simulate(np.array([[0.01, -0.005]]), table8.T, x0=x)
    np.testing.assert_allclose(column.advance(x, [0.01, -0.005], table8.T), x_sim, atol=1e-12, rtol=0)
    np.testing.assert_allclose(column.output(x).reshape(-1), y_sim[0], atol=1e-12)


def test_column_advance_refuses_and_loop_reports(column) -> None:
    """A flow driven non-positive: advance raises InputError, simulate_loop reports the stop with its reason."""
    with pytest.raises(InputError, match="positive"):
        column.advance(column.initial_state(), [-1e3, 0.0], 2.0)

    class Push:
        def reset(self) -> None:
            pass

        def step(self, r, y):
            return np.array([-1e3, 0.0])

    res = simulate_loop(column, Push(), np.zeros(2), T=2.0, N=5)
    assert not res.stable and "could not advance" in res.reason and res.y.shape[0] == 1


def test_modmpc_runs_on_column(column) -> None:
    """MoD-MPC (a local linear MoD model of column data) tracks a small setpoint on the column through
    simulate_loop."""
    rng = np.random.default_rng(0)
    N = 240
    u = np.repeat(rng.uniform(-0.006, 0.006, (N // 4, 2)), 4, axis=0)
    y, _ = column.simulate(u, 2.0)
    mod = MoDModel(na=1, nb=1, nk=1, order=1, k_min=20, k_max=200).fit(u, y, T=2.0)
    ctrl = MoDMPC(mod, PH=15, MH=5, Ywt=[1, 1], Uwt=[2, 2])
    r = np.tile([0.002, -0.001], (40, 1))
    res = simulate_loop(column, ctrl, r, T=2.0)
    assert res.stable and res.complete
    assert np.all(np.abs(res.y[-5:] - r[-5:]) < 5e-4), res.y[-5:]


def test_modmpc_on_refused_keeps_previous_local_model(column) -> None:
    """A local model whose MPC is refused (here every rebuild is made invalid, MH > PH, after construction):
    on_refused="raise" propagates the InputError, "previous" keeps the last accepted gradient and logs the
    refusal; the loop on the column then completes."""
    rng = np.random.default_rng(1)
    u = np.repeat(rng.uniform(-0.006, 0.006, (60, 2)), 4, axis=0)
    y, _ = column.simulate(u, 2.0)
    mod = MoDModel(na=1, nb=1, nk=1, order=1, k_min=20, k_max=200).fit(u, y, T=2.0)
    r = np.tile([0.002, -0.001], (8, 1))
    with pytest.raises(InputError, match="on_refused"):
        MoDMPC(mod, PH=10, MH=4, Ywt=[1, 1], Uwt=[2, 2], on_refused="ignore")
    for mode in ("raise", "previous"):
        ctrl = MoDMPC(mod, PH=10, MH=4, Ywt=[1, 1], Uwt=[2, 2], on_refused=mode)
        G0 = ctrl._G_built.copy()
        ctrl.mpc_options["MH"] = 11  # any rebuild is now refused by MPC (MH > PH)
        if mode == "raise":
            with pytest.raises(InputError, match="MH"):
                simulate_loop(column, ctrl, r, T=2.0)
            continue
        res = simulate_loop(column, ctrl, r, T=2.0)
        assert res.stable and res.complete
        assert all(rec["refused"] and "MH" in rec["refused"] for rec in ctrl.log)
        np.testing.assert_array_equal(ctrl._G_built, G0)  # the construction's local model throughout
