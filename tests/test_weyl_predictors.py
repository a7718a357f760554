"""Weyl designs with every predictor: ARX and NARX (leading cycle), a PI loop (periodic `ClosedLoop` and from
rest, `LoopFromRest`), and a shifted reference grid (the closed-loop case F of Table 8).

For each, the solved design holds its limits to 1e-6 on the second cycle of an independent simulation from
rest (the first move of the cycle reaching back into the first cycle, (5.13)), and its exported outputs equal
that simulation to 1e-9: a hand-written ARX recursion, `NARXModel.simulate`, and `crident.control.simulate_loop`.
"""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations.algebra import NumpyOps
from crident.formulations.controllers import pi_with_decoupler
from crident.formulations.weyl import LeadingCycleMoves, LoopFromRest
from crident.plants import ARXModel, NARXModel, model0
from crident.plants.narx import NARXOrders

from crident import formulations as F
from crident import solvers
from crident.control import simulate_loop
from crident.errors import InputError
from crident.signals import layouts
from crident.systems import DiscreteSS, interconnect

TOL = 1e-6  # limits, on the second cycle of the simulation from rest
EXACT = 1e-9  # exported outputs against the simulation
Ns = 24
LIMITS = {"max_abs_u": 1.0, "max_du": 0.5, "max_abs_y": 1.0, "max_dy": 0.3}


def _arx() -> ARXModel:
    A = np.array([[[-0.7, 0.1], [0.05, -0.6]]])  # A(q) = I + A1 q^-1
    B = np.array([[[0.5, 0.2], [0.3, -0.6]], [[0.1, 0.0], [0.0, 0.1]]])  # u(t-1), u(t-2)
    return ARXModel(A, B, 1, 1.0, name="arx2x2")


def _arx_by_hand(m: ARXModel, u: np.ndarray) -> np.ndarray:
    """``y(t) = -sum_i A_i y(t-i) + sum_j B_j u(t-nk-j+1)`` from rest, written out (independent of the package)."""
    N, p = u.shape[0], m.shape[0]
    y = np.zeros((N, p))
    for t in range(N):
        acc = np.zeros(p)
        for i, Ai in enumerate(m.A, start=1):
            if t - i >= 0:
                acc -= Ai @ y[t - i]
        for j, Bj in enumerate(m.B):
            k = t - m.nk - j
            if k >= 0:
                acc += Bj @ u[k]
        y[t] = acc
    return y


def _narx() -> NARXModel:
    o = NARXOrders.create(2, 2, 1, 0, 1, 0, 1)  # 15 terms per output: linear and quadratic in y(k-1), u(k-1)
    rng = np.random.default_rng(0)
    th = [0.05 * rng.uniform(-1, 1, 15) for _ in range(2)]
    th[0][1] += 0.5
    th[1][2] += 0.4
    th[0][3] += 0.6
    th[1][4] -= 0.6
    return NARXModel(th, o, 1.0, name="small narx")


def _check_limits(u2: np.ndarray, du2: np.ndarray, y2: np.ndarray, dy2: np.ndarray) -> None:
    assert np.abs(u2).max() <= LIMITS["max_abs_u"] + TOL
    assert np.abs(du2).max() <= LIMITS["max_du"] + TOL
    assert np.abs(y2).max() <= LIMITS["max_abs_y"] + TOL
    assert np.abs(dy2).max() <= LIMITS["max_dy"] + TOL


def _solve(f: F.Formulation, lay: object, signal: str = "u", seed: int = 0) -> solvers.Result:
    x0 = F.weyl_start_points(lay, 1, seed=seed, signal=signal, formulation=f)  # type: ignore[arg-type]
    res = solvers.solve(f, "ipopt", x0=x0)
    assert res.ok, (res.status, res.max_residual)
    blk = next(b for b in f.blocks if isinstance(b, F.WeylDiscrepancy))
    pts = res.signals[blk.signal]
    assert res.objective == pytest.approx(max(blk.eps, blk.largest(pts)), abs=1e-6)  # t is the largest sum
    return res


@pytest.mark.parametrize("kind", ["arx", "narx"])
def test_leading_cycle_predictor(kind: str) -> None:
    model = _arx() if kind == "arx" else _narx()
    pred = (F.ARXPredictor(model, transient="leading-cycle") if kind == "arx"
            else F.NARXPredictor(model, transient="leading-cycle"))
    lay = F.weyl_layout(2, Ns, 1.0, 2, amplitude=1.0)
    f = F.weyl_design(lay, predictor=pred, L=2, box=1.0, **LIMITS)
    assert any(isinstance(b, LeadingCycleMoves) for b in f.blocks)  # dy of the run from rest, not periodic
    res = _solve(f, lay)
    u = res.signals["u"]
    y = _arx_by_hand(model, np.vstack([u, u])) if kind == "arx" else model.simulate(np.vstack([u, u]))
    np.testing.assert_allclose(res.signals["y"], y[Ns:], atol=EXACT, rtol=0)
    np.testing.assert_allclose(res.signals["dy"], y[Ns:] - y[Ns - 1 : -1], atol=EXACT, rtol=0)
    assert res.residuals["y.dynamics"] <= EXACT and res.solver_residuals["y.dynamics"] <= TOL
    _check_limits(u, u - np.roll(u, 1, axis=0), y[Ns:], y[Ns:] - y[Ns - 1 : -1])
    # a limit binds: the design is shaped by its limits, not by the box alone
    margins = [LIMITS["max_abs_y"] - np.abs(y[Ns:]).max(),
               LIMITS["max_dy"] - np.abs(np.diff(y[Ns - 1 :], axis=0)).max(),
               LIMITS["max_abs_u"] - np.abs(u).max(), LIMITS["max_du"] - np.abs(u - np.roll(u, 1, axis=0)).max()]
    assert min(margins) <= 1e-4, margins


def test_leading_cycle_moves_differ_from_periodic_moves() -> None:
    # the first move of the second period reaches back into the first: with a slow model the transient of the
    # first period is still there, and the periodic wrap (y(2Ns-1) -> y(Ns)) is not that move
    model = _narx()
    lay = F.weyl_layout(2, 8, 1.0, 1, amplitude=1.0)
    f = F.weyl_design(lay, predictor=F.NARXPredictor(model, transient="leading-cycle"), L=1, box=1.0, **LIMITS)
    x0 = F.weyl_start_points(lay, 1, seed=2)[0]
    ev = f.evaluate(f.complete(dict(x0)))
    u = ev.signals["u"]
    y = model.simulate(np.vstack([u, u]))
    np.testing.assert_allclose(ev.signals["dy"], y[8:] - y[7:-1], atol=1e-12)
    assert np.abs(ev.signals["dy"][0] - (y[8] - y[15])).max() > 1e-6


def _pi_loop() -> tuple[object, object, DiscreteSS]:
    P = model0()
    pi, dec = pi_with_decoupler(P, lam=25.0, tau=75.0, T=15.0)
    ctrl = pi.as_linear_controller(dec)
    loop = interconnect(P, ctrl, T=15.0).channels("r")  # from r to [y; u]
    return P, ctrl, DiscreteSS(loop.A, loop.B, loop.C, loop.D, 15.0, name="Model0 PI loop")


@pytest.mark.parametrize("grid", ["weyl", "shifted"])
def test_closed_loop_from_rest(grid: str) -> None:
    P, ctrl, loop = _pi_loop()
    lay = (F.weyl_layout(2, Ns, 15.0, 2, amplitude=1.0) if grid == "weyl"
           else layouts.shifted(2, Ns, 15.0, 5, D=Ns // 2, hf=0.0, lf=0.0, amplitude=0.45))
    # the thesis' one-sided rows on the free grid: their optimum pushes the loop's du onto its limit, which shows
    # the limit acts on the du of the loop from rest (the two-sided default's optimum leaves it slack)
    f = F.weyl_design(lay, predictor=LoopFromRest(loop, outputs=2, unlifted="y_points"), signal="r", L=2, box=1.0,
                      two_sided=grid != "weyl", **LIMITS)
    res = _solve(f, lay, signal="r")
    r = res.signals["r"]
    if grid == "shifted":  # the channels of the reference are one signal delayed by D = Ns/2 (2.92)-(2.93)
        np.testing.assert_allclose(r[:, 1], np.roll(r[:, 0], Ns // 2), atol=1e-12)
    sim = simulate_loop(P, ctrl, np.vstack([r, r]), T=15.0)
    assert sim.stable
    y, u = sim.y, sim.u
    np.testing.assert_allclose(res.signals["y"], y[Ns:], atol=EXACT, rtol=0)
    np.testing.assert_allclose(res.signals["u"], u[Ns:], atol=EXACT, rtol=0)
    np.testing.assert_allclose(res.signals["du"], u[Ns:] - u[Ns - 1 : -1], atol=EXACT, rtol=0)
    np.testing.assert_allclose(res.signals["dy"], y[Ns:] - y[Ns - 1 : -1], atol=EXACT, rtol=0)
    _check_limits(u[Ns:], u[Ns:] - u[Ns - 1 : -1], y[Ns:], y[Ns:] - y[Ns - 1 : -1])
    assert "limit_move_u.upper" in res.residuals  # du of the loop from rest, not the periodic MoveLimit
    if grid == "weyl":  # free amplitudes: the move limit on u binds
        assert np.abs(u[Ns:] - u[Ns - 1 : -1]).max() >= LIMITS["max_du"] - 1e-4


@pytest.mark.parametrize("grid", ["weyl", "shifted"])
def test_closed_loop_periodic(grid: str) -> None:
    # ClosedLoop is the loop's periodic steady state, so it equals the late cycles of a run from rest, not the
    # second: this PI loop has closed-loop poles 0.82 (lambda = 25 min) and 0.92 (the integral time, 175 min)
    # per sample, so after one cycle of 24 samples the transient is still 0.92^24 = 0.13 of its size.  A
    # design on the periodic loop holds its limits on the periodic orbit (checked here against cycle 14 of 14);
    # for the second cycle from rest use LoopFromRest (test_closed_loop_from_rest).
    P, ctrl, _ = _pi_loop()
    pi, dec = pi_with_decoupler(P, lam=25.0, tau=75.0, T=15.0)
    lay = (F.weyl_layout(2, Ns, 15.0, 2, amplitude=1.0) if grid == "weyl"
           else layouts.shifted(2, Ns, 15.0, 5, D=Ns // 2, hf=0.0, lf=0.0, amplitude=0.45))
    f = F.weyl_design(lay, predictor=F.ClosedLoop(P, pi, dec), signal="r", L=2, box=1.0, **LIMITS)
    res = _solve(f, lay, signal="r")
    r = res.signals["r"]
    sim = simulate_loop(P, ctrl, np.vstack([r] * 14), T=15.0)
    y, u = sim.y[12 * Ns :], sim.u[12 * Ns :]  # cycles 13 and 14: the transient is below 1e-11
    np.testing.assert_allclose(res.signals["y"], y[Ns:], atol=EXACT, rtol=0)
    np.testing.assert_allclose(res.signals["u"], u[Ns:], atol=EXACT, rtol=0)
    _check_limits(u[Ns:], u[Ns:] - u[Ns - 1 : -1], y[Ns:], y[Ns:] - y[Ns - 1 : -1])
    assert np.abs(res.signals["y"] - sim.y[Ns : 2 * Ns]).max() > 1e-4  # not the second cycle from rest


def test_shifted_grid_open_loop() -> None:
    # the shifted multisine on the open-loop Model0 from rest: phases free, amplitudes fixed
    P = model0()
    lay = layouts.shifted(2, Ns, 15.0, 5, D=Ns // 2, hf=0.0, lf=0.0, amplitude=0.004)
    f = F.weyl_design(lay, P, L=2, box=1.0, **LIMITS)
    x0 = F.weyl_start_points(lay, 1, seed=0, formulation=f)
    assert set(x0[0]) == {"u.phase"}  # no free amplitude on this grid
    res = solvers.solve(f, "ipopt", x0=x0)
    assert res.ok, res.status
    u = res.signals["u"]
    y, _ = P.simulate(np.vstack([u, u]), 15.0)
    np.testing.assert_allclose(res.signals["y"], y[Ns:], atol=EXACT, rtol=0)
    _check_limits(u, u - np.roll(u, 1, axis=0), y[Ns:], y[Ns:] - y[Ns - 1 : -1])


def test_loop_from_rest_matches_simulation_without_solving() -> None:
    # the folded impulse response of the loop at a random reference, in numpy and with the formulation lifting
    P, ctrl, loop = _pi_loop()
    lay = F.weyl_layout(2, 12, 15.0, 1, amplitude=0.7)
    x0 = F.weyl_start_points(lay, 1, seed=4, signal="r")[0]
    for lift in (False, True):
        f = F.weyl_design(lay, predictor=LoopFromRest(loop, outputs=2, cycles=3), signal="r", L=1, lift=lift)
        ev = f.evaluate(f.complete(dict(x0)))
        r = ev.signals["r"]
        sim = simulate_loop(P, ctrl, np.vstack([r] * 3), T=15.0)
        np.testing.assert_allclose(ev.signals["y"], sim.y[24:], atol=1e-12)
        np.testing.assert_allclose(ev.signals["u"], sim.u[24:], atol=1e-12)


def test_refusals() -> None:
    _, _, loop = _pi_loop()
    with pytest.raises(InputError, match="sampled at T = 15"):
        loop.discretize(2.0)
    with pytest.raises(InputError, match="square"):
        DiscreteSS(np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 2)), 0.0, 1.0)
    with pytest.raises(InputError, match="T"):
        DiscreteSS(np.eye(1), 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(InputError, match="outputs"):
        LoopFromRest(loop, outputs=0)
    with pytest.raises(InputError, match="distinct"):
        LoopFromRest(loop, outputs=2, control="y")
    lay = F.weyl_layout(2, 12, 15.0, 1)
    with pytest.raises(InputError, match="at least one control"):  # all four loop outputs taken as y
        f = F.weyl_design(lay, predictor=LoopFromRest(loop, outputs=4), signal="r", L=1)
        f.build(NumpyOps(), values=F.weyl_start_points(lay, 1, signal="r")[0], rng=np.random.default_rng(0))
    lay1 = F.weyl_layout(2, Ns, 1.0, 2)
    f = F.Formulation(blocks=[F.Multisine(lay1, free="phases+snow"), F.NARXPredictor(_narx()),  # periodic
                              LeadingCycleMoves("y")])
    with pytest.raises(InputError, match="not a leading-cycle"):
        f.evaluate(F.weyl_start_points(lay1, 1)[0])


@pytest.mark.parametrize("kind", ["narx", "loop"])
def test_ipopt_and_pyomo_same_optimum(kind: str) -> None:
    # from the same start near an Ipopt optimum (its phases and scales perturbed) both backends reach the same
    # optimum; the Pyomo model reads the NARX recursion variable (LeadingCycleMoves) and the loop's folded
    # response like the CasADi one
    if kind == "narx":
        lay = F.weyl_layout(2, 12, 1.0, 1, amplitude=1.0)
        f = F.weyl_design(lay, predictor=F.NARXPredictor(_narx(), transient="leading-cycle"), L=1, box=1.0,
                          two_sided=True, **LIMITS)
        sig = "u"
    else:
        lay = F.weyl_layout(2, 12, 15.0, 1, amplitude=1.0)
        f = F.weyl_design(lay, predictor=LoopFromRest(_pi_loop()[2], outputs=2), signal="r", L=1, box=1.0,
                          two_sided=True, **LIMITS)
        sig = "r"
    first = _solve(f, lay, signal=sig, seed=3)
    rng = np.random.default_rng(0)
    x0 = {f"{sig}.phase": first.values[f"{sig}.phase"] + rng.normal(0.0, 0.002, lay.n_lines),
          f"{sig}.scale": np.clip(first.values[f"{sig}.scale"] * (1 + rng.normal(0.0, 0.002, lay.n_lines)), 0.0, 1.0)}
    a = solvers.solve(f, "ipopt", x0=x0)
    b = solvers.solve(f, "pyomo", x0=x0)
    assert a.ok and b.ok, (a.status, b.status)
    assert a.objective > 1e-3 + 1e-4  # a real optimum, not the bound eps
    assert b.objective == pytest.approx(a.objective, abs=1e-6)
    np.testing.assert_allclose(b.signals["y"], a.signals["y"], atol=1e-4)
