"""2-DOF controllers in ClosedLoop (U = D (Kr R - Ky Y)), the closed-loop poles and the refusals.

Independent references: the 1-DOF block for Kr = Ky; python-control (the continuous plant discretised by
``control.c2d`` and the controllers as discrete transfer functions) evaluated on the DFT bins of the
exported reference; python-control's own feedback poles; the same snow design through Ipopt and Pyomo.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from crident.formulations import (
    AmplitudeLimit,
    ClosedLoop,
    CrestFactor,
    Formulation,
    MoveLimit,
    Multisine,
)
from crident.formulations.controllers import DiscretePI, LinearController, pi_with_decoupler
from crident.plants import model0
from crident.solvers import solve

from crident.errors import InputError
from crident.signals.layouts import zippered
from crident.systems import interconnect

T = 15.0


def continuous_model0_zoh() -> control.StateSpace:
    """Model0 (2.46), K / (75 s + 1), as a continuous state space (x' = -x/75 + K u / 75, y = x),
    discretised by python-control's ZOH."""
    K = model0().gain()
    return control.c2d(control.ss(-np.eye(2) / 75.0, K / 75.0, np.eye(2), np.zeros((2, 2))), T, method="zoh")


def small_layout(snow=None):
    return zippered(2, 40, T, 5, na=4, snow=snow, amplitude=0.3)


class TwoPI:
    """A 2-DOF controller made of two decentralised PIs: U = PI_r R - PI_y Y (per the protocol)."""

    def __init__(self, pr: DiscretePI, py: DiscretePI, name: str = "two_pi") -> None:
        self.pr, self.py, self.name = pr, py, name

    def loop_responses(self, indices, Ns, T_):
        return self.pr.line_response(indices, Ns, T_), self.py.line_response(indices, Ns, T_)

    def transfer(self) -> tuple[control.TransferFunction, control.TransferFunction]:
        """The two PIs as discrete python-control MIMO transfer functions (diagonal)."""
        def tf(pi):
            num = [[[pi.Kc[i], -pi.Kc[i] * pi.a[i]] if i == j else [0.0] for j in range(2)] for i in range(2)]
            den = [[[1.0, -1.0] if i == j else [1.0] for j in range(2)] for i in range(2)]
            return control.tf(num, den, T)
        return tf(self.pr), tf(self.py)


class SameTwice:
    """A 1-DOF controller dressed as 2-DOF: Kr = Ky = C."""

    def __init__(self, c) -> None:
        self.c = c

    def loop_responses(self, indices, Ns, T_):
        C = self.c.line_response(indices, Ns, T_)
        return C, C.copy()


def two_pi() -> tuple[TwoPI, object]:
    P = model0()
    pi, D = pi_with_decoupler(P)
    py = DiscretePI(pi.Kc * 0.8, 60.0, T)  # feedback part: other gains and integral times than the reference part
    return TwoPI(pi, py), D


def loop_model(controller, decoupler, layout=None, free="phases", limits=(), lift=None) -> Formulation:
    return Formulation(blocks=[Multisine(layout or small_layout(), free=free, name="r"),
                               ClosedLoop(model0(), controller, decoupler),
                               CrestFactor(("u", "y"), lift_rms=free != "phases"), *limits], lift=lift)


def test_kr_equal_ky_is_the_1dof_loop() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)
    one = loop_model(C, D)
    two = loop_model(SameTwice(C), D)
    assert two.blocks[1].two_dof and not one.blocks[1].two_dof
    for seed in (0, 3):
        x = one.initial_point(np.random.default_rng(seed))
        a, b = one.evaluate(x), two.evaluate(x)
        assert b.feasible(1e-12)
        for s in ("u", "y", "e"):
            np.testing.assert_allclose(b.signals[s], a.signals[s], rtol=0, atol=1e-12)
        assert b.objective == pytest.approx(a.objective, rel=1e-12)


def test_kr_ne_ky_matches_python_control_on_the_bins() -> None:
    """U_k = (I + D Ky(z) P(z))^-1 D Kr(z) R_k on every DFT bin of the exported r, with P the continuous
    plant discretised by control.c2d (ZOH) and the controllers as transfer functions."""
    K, D = two_pi()
    f = loop_model(K, D)
    x = f.initial_point(np.random.default_rng(1))
    ev = f.evaluate(x)
    assert ev.feasible(1e-12)
    r, u, y = ev.signals["r"], ev.signals["u"], ev.signals["y"]
    Ns = r.shape[0]
    Pd = continuous_model0_zoh()
    Tr, Ty = K.transfer()
    R, U, Y = (np.fft.fft(s, axis=0) for s in (r, u, y))
    Dk = np.asarray(D.K)
    checked = 0
    for k in range(1, Ns // 2):
        if np.linalg.norm(R[k]) < 1e-9:
            continue
        z = np.exp(2j * np.pi * k / Ns)
        Pz, Krz, Kyz = Pd(z), Tr(z), Ty(z)
        Uk = np.linalg.solve(np.eye(2) + Dk @ Kyz @ Pz, Dk @ Krz @ R[k])
        np.testing.assert_allclose(U[k], Uk, rtol=0, atol=1e-9 * max(1.0, np.linalg.norm(Uk)))
        np.testing.assert_allclose(Y[k], Pz @ Uk, rtol=0, atol=1e-9 * max(1.0, np.linalg.norm(Uk)))
        checked += 1
    assert checked == small_layout().n_lines
    # and the loop is really 2-DOF: the 1-DOF loop with the reference PI alone gives another u
    one = loop_model(K.pr, D).evaluate({"r.phase": x["r.phase"], "objective.t": x["objective.t"]})
    assert np.max(np.abs(one.signals["u"] - u)) > 1e-3


def test_2dof_linear_controller_matches_time_simulation() -> None:
    """A 2-DOF LinearController (the PI on r, another PI on y, then the decoupler): the loop's u and y
    equal the last cycle of crident.control.simulate_loop run from rest over 20 cycles of r."""
    from crident.control import simulate_loop

    K, D = two_pi()
    # one integrator per channel: u = Dss [(Kr (1 - a_r) r - Ky (1 - a_y) y) / (z - 1) + Kr r - Ky y]
    (kr, ar), (ky, ay), Dss = (K.pr.Kc, K.pr.a), (K.py.Kc, K.py.a), np.asarray(D.K)
    B = np.hstack([np.diag(kr * (1 - ar)), -np.diag(ky * (1 - ay))])
    ctrl = LinearController(np.eye(2), B, Dss, Dss @ np.hstack([np.diag(kr), -np.diag(ky)]), T, name="two")
    assert not ctrl.is_one_dof
    f = loop_model(ctrl, None)
    ev = f.evaluate(f.initial_point(np.random.default_rng(4)))
    r, u, y = ev.signals["r"], ev.signals["u"], ev.signals["y"]
    # the same loop given as the two PIs' line responses with the decoupler applied after
    ev2 = loop_model(K, D).evaluate({"r.phase": f.initial_point(np.random.default_rng(4))["r.phase"],
                                     "objective.t": [3.0]})
    np.testing.assert_allclose(ev2.signals["u"], u, atol=1e-12)
    cycles = 20
    sim = simulate_loop(model0(), ctrl, np.tile(r, (cycles, 1)), T=T)
    assert sim.stable
    np.testing.assert_allclose(sim.u[-r.shape[0]:], u, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sim.y[-r.shape[0]:], y, rtol=0, atol=1e-8)


def test_closed_loop_poles_match_python_control() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)
    poles = interconnect(P, C, D, T).poles
    Pd = continuous_model0_zoh()
    Cd = control.append(*(control.ss(control.tf([C.Kc[i], -C.Kc[i] * C.a[i]], [1.0, -1.0], T)) for i in range(2)))
    L = Pd * control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.asarray(D.K), T) * Cd
    ref = control.poles(control.feedback(L, np.eye(2)))
    # the plant's realisation has one state per element (4, python-control's 2): the two extra poles are
    # the plant's own exp(-T/75), modes that neither r nor u reach; the distinct poles agree
    assert poles.size == ref.size + 2
    for z in ref:
        assert np.min(np.abs(poles - z)) < 1e-8
    extra = [z for z in poles if np.min(np.abs(ref - z)) > 1e-8]
    assert not extra or np.allclose(extra, np.exp(-T / 75.0), atol=1e-9)
    assert np.sum(np.isclose(poles, np.exp(-T / 75.0), atol=1e-9)) == 4
    # (2.132) as written, Kc = (1 - exp(-T/lambda)) / k_ii: the decoupled loops have the pole
    # 1 - (1 - exp(-T/lambda)) (1 - exp(-T/75)) = 0.918 (a 178 min closed-loop time constant)
    a = np.exp(-T / 75.0)
    np.testing.assert_allclose(np.sort(np.abs(ref))[-2:], 1 - (1 - np.exp(-T / 25.0)) * (1 - a), atol=1e-9)
    assert np.max(np.abs(poles)) < 1


def test_ipopt_and_pyomo_same_optimum_with_snow_and_2dof() -> None:
    K, D = two_pi()
    f = loop_model(K, D, layout=small_layout(snow=(0.0, 3.0)), free="phases+snow",
                   limits=(MoveLimit("u", 0.5), AmplitudeLimit("u", max_abs=0.5), MoveLimit("y", 0.5),
                           AmplitudeLimit("y", max_abs=0.5)), lift=True)
    x0 = f.initial_point(np.random.default_rng(2))
    opts = {"ipopt.mu_strategy": "monotone"}
    ri = solve(f, "ipopt", x0=x0, options=opts)
    rp = solve(f, "pyomo", x0=x0, options=opts)
    for r in (ri, rp):
        assert r.status == "optimal" and r.feasible and r.ok
        for s in ("u", "y"):
            x = r.signals[s]
            assert np.max(np.abs(x)) <= 0.5 + 1e-6
            assert np.max(np.abs(x - np.roll(x, 1, axis=0))) <= 0.5 + 1e-6
    assert rp.objective == pytest.approx(ri.objective, rel=1e-6)
    np.testing.assert_allclose(rp.values["r.scale"], ri.values["r.scale"], atol=1e-4)
    assert ri.objective < f.evaluate(x0).objective - 0.05


def test_lifted_rms_is_the_same_model() -> None:
    """CrestFactor(lift_rms=True) has the same optimum value as the rms inside every row: at any point
    the lifted rms equals the rms of the samples, and the objective recomputed is the crest factor."""
    K, D = two_pi()
    lay = small_layout(snow=(0.0, 3.0))
    a = Formulation(blocks=[Multisine(lay, free="phases+snow", name="r"), ClosedLoop(model0(), K, D),
                            CrestFactor(("u", "y"))], lift=True)
    b = loop_model(K, D, layout=lay, free="phases+snow", lift=True)
    x = a.initial_point(np.random.default_rng(5))
    ea, eb = a.evaluate(x), b.evaluate(b.complete(x))
    assert eb.objective == pytest.approx(ea.objective, rel=1e-12)
    assert eb.feasible(1e-10)
    vb = b.complete(x)
    np.testing.assert_allclose(vb["objective.rms_u1"], np.sqrt(np.mean(eb.signals["u"][:, 0] ** 2)), rtol=1e-12)
    with pytest.raises(InputError, match="CrestFactor.lift_rms must be True or False"):
        CrestFactor(("u",), lift_rms="yes")


# ------------------------------------------------------------------------------------------ refusals
def static_2dof(Dr, Dy) -> LinearController:
    """A static 2-DOF law u = Dr r + Dy y as a LinearController (no state)."""
    return LinearController(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((2, 0)), np.hstack([Dr, Dy]), T, name="ss")


def build(controller, decoupler=None, **kw) -> None:
    f = Formulation(blocks=[Multisine(small_layout(), name="r"), ClosedLoop(model0(), controller, decoupler, **kw),
                            CrestFactor(("u", "y"))])
    f.initial_point(np.random.default_rng(0))


def test_unstable_nominal_loop_is_refused_naming_the_poles() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)
    wrong_sign = DiscretePI(-C.Kc * 3.0, 75.0, T)  # positive feedback
    poles = interconnect(P, wrong_sign, D, T).poles
    assert np.max(np.abs(poles)) > 1
    with pytest.raises(InputError, match=r"unstable, closed-loop poles on or outside the unit circle: .*\|z\| = 1\.\d"):
        build(wrong_sign, D)
    # a static state-space 2-DOF controller u = Dss G (r - y), G = 20 / k_ii: on each decoupled loop the
    # pole is a - k_ii (1 - a) G = 0.819 - 3.63 < -1
    Dss, G = np.asarray(D.K), np.diag(20.0 / np.diag(P.gain()))
    high = static_2dof(Dss @ G, -Dss @ G)
    a = np.exp(-T / 75.0)
    np.testing.assert_allclose(np.min(interconnect(P, high, None, T).poles.real), a - 20.0 * (1 - a), atol=1e-9)
    with pytest.raises(InputError, match="unstable"):
        build(high)
    # the same loop is accepted when the check is switched off (the per-line maths exists)
    build(high, check_stability=False)


def test_singular_line_is_refused_naming_the_bin() -> None:
    P = model0()
    lay = small_layout()
    bad_bin = int(lay.indices[3])

    class Cancels:
        name = "cancels"

        def line_response(self, indices, Ns, T_):
            Pl = P.line_response(indices, Ns, T_)
            out = np.repeat(np.eye(2)[None].astype(complex), len(indices), axis=0) * 1e-3
            k = int(np.flatnonzero(np.asarray(indices) == bad_bin)[0])
            out[k] = -np.linalg.inv(Pl[k])  # I + C P = 0 on that line
            return out

    with pytest.raises(InputError, match=rf"singular on the reference lines \(DFT bins\) \[{bad_bin}\]"):
        build(Cancels())


def test_controller_dimension_mismatches_are_refused() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)
    three = DiscretePI([1e-3] * 3, 75.0, T)
    with pytest.raises(InputError, match=r"controller \(Kr\) response has shape \(18, 3, 3\); expected \(18, None"):
        build(TwoPI(three, three))

    class ThreeControls:
        def loop_responses(self, indices, Ns, T_):
            K = np.zeros((len(indices), 3, 2), dtype=complex)
            K[:, :2, :] = C.line_response(indices, Ns, T_)
            return K, K

    with pytest.raises(InputError, match="gives 3 inputs, the plant takes 2"):
        build(ThreeControls())

    class BadKy(TwoPI):
        def loop_responses(self, indices, Ns, T_):
            Kr, Ky = super().loop_responses(indices, Ns, T_)
            return Kr, Ky[:, :, :1]

    with pytest.raises(InputError, match=r"controller \(Ky\) response has shape"):
        build(BadKy(C, C))

    class NotAPair:
        def loop_responses(self, indices, Ns, T_):
            return C.line_response(indices, Ns, T_)

    with pytest.raises(InputError, match="must return a pair"):
        build(NotAPair())
    with pytest.raises(InputError, match="takes 3 inputs"):  # state space of the wrong size (neither 2p nor p)
        interconnect(P, type("SS", (), {"A": np.eye(1), "B": np.ones((1, 3)), "C": np.ones((2, 1)),
                                        "D": np.zeros((2, 3)), "T": T})(), None, T)


def test_check_stability_options() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)

    class LinesOnly:
        name = "lines_only"

        def line_response(self, indices, Ns, T_):
            return C.line_response(indices, Ns, T_)

    build(LinesOnly(), D)  # default: checked where possible, else only the lines
    with pytest.raises(InputError, match="check_stability=True needs state-space forms"):
        build(LinesOnly(), D, check_stability=True)
    build(C, D, check_stability=True)  # the PI has a state-space form
    with pytest.raises(InputError, match="check_stability must be None, True or False"):
        ClosedLoop(P, C, D, check_stability="yes")


# ------------------------------------------------------------------------------------------ MPC
def test_closed_loop_design_with_the_unconstrained_mpc_ipopt_and_pyomo() -> None:
    """Model0 under the unconstrained MPC (PH = 35, MH = 5, unit weights): its LinearController form in
    ClosedLoop; the snow design with limits solves through Ipopt and Pyomo to the same optimum, and the
    exported u, y are the loop's: the last cycle of crident.control.simulate_loop from rest."""
    from crident.control import simulate_loop
    from crident.control.mpc import MPC

    P = model0()
    K = MPC(P, T, PH=35, MH=5, Ywt=[1.0, 1.0], Uwt=[1.0, 1.0]).as_linear_controller()
    assert isinstance(K, LinearController)
    poles = interconnect(P, K, None, T).poles
    assert np.max(np.abs(poles)) < 1
    f = Formulation(blocks=[Multisine(small_layout(snow=(0.0, 3.0)), free="phases+snow", name="r"),
                            ClosedLoop(P, K), CrestFactor(("u", "y"), lift_rms=True),
                            MoveLimit("u", 1.0), AmplitudeLimit("y", max_abs=1.0)], lift=True)
    x0 = f.initial_point(np.random.default_rng(0))
    opts = {"ipopt.mu_strategy": "monotone"}
    ri = solve(f, "ipopt", x0=x0, options=opts)
    rp = solve(f, "pyomo", x0=x0, options=opts)
    for r in (ri, rp):
        assert r.status == "optimal" and r.ok
        u, y = r.signals["u"], r.signals["y"]
        assert np.max(np.abs(u - np.roll(u, 1, axis=0))) <= 1.0 + 1e-6
        assert np.max(np.abs(y)) <= 1.0 + 1e-6
    assert rp.objective == pytest.approx(ri.objective, rel=1e-6)
    assert ri.objective < f.evaluate(x0).objective - 0.05
    r = ri.signals["r"]
    sim = simulate_loop(P, K, np.tile(r, (30, 1)), T=T)
    assert sim.stable
    np.testing.assert_allclose(sim.u[-r.shape[0]:], ri.signals["u"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(sim.y[-r.shape[0]:], ri.signals["y"], rtol=0, atol=1e-8)


def test_loop_lifts_u_and_y_itself() -> None:
    """ClosedLoop(lift=True) in an unlifted formulation: u and y lifted under their usual names, r and e
    not; the same evaluation as the fully lifted model."""
    P = model0()
    C, D = pi_with_decoupler(P)
    lim = (MoveLimit("u", 0.5), AmplitudeLimit("y", max_abs=0.5))
    full = Formulation(blocks=[Multisine(small_layout(), name="r"), ClosedLoop(P, C, D), CrestFactor(("u", "y")),
                               *lim], lift=True)
    own = Formulation(blocks=[Multisine(small_layout(), name="r"), ClosedLoop(P, C, D, lift=True),
                              CrestFactor(("u", "y")), *lim], lift=False)
    names = set(own.variable_specs())
    assert {"loop.controller.u_samples", "loop.plant.y_samples"} <= names
    assert not {"r.r_samples", "loop.e_samples"} & names
    assert set(full.variable_specs()) - names == {"r.r_samples", "loop.e_samples"}
    x = full.initial_point(np.random.default_rng(0))
    a, b = full.evaluate(x), own.evaluate({k: v for k, v in x.items() if k in names})
    for s in ("u", "y", "e", "r"):
        np.testing.assert_allclose(b.signals[s], a.signals[s], atol=1e-12)
    assert b.objective == pytest.approx(a.objective, rel=1e-12) and b.feasible(1e-12) == a.feasible(1e-12)
    with pytest.raises(InputError, match="ClosedLoop.lift must be None or True"):
        ClosedLoop(P, C, D, lift=False)
