"""crident.systems: the one state-space conversion, closed loop, sensitivities and LFT, against independent
computations (python-control's feedback and forced_response on the discretised systems, the step-by-step
``crident.control.simulate_loop``, per-line matrix algebra)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from crident.formulations import ClosedLoop
from crident.formulations.controllers import StaticGain, pi_with_decoupler
from crident.plants import ARXModel, LinearPlant, named

import crident.control as cc
from crident.control import MPC, LinearController, pi_controller, simulate_loop
from crident.errors import InputError
from crident.systems import (
    DiscreteSS,
    NoStateSpace,
    interconnect,
    lft,
    loop_sensitivity,
    sensitivities,
    to_discrete,
)

control = pytest.importorskip("control")

T = 15.0


def feedthrough_plant() -> ARXModel:
    """A 2x2 ARX model with nk = 0: y(t) depends on u(t) (D = B_0 != 0)."""
    A1 = np.array([[[-0.8, 0.1], [0.05, -0.7]]])
    B = np.array([[[0.3, 0.1], [0.0, 0.2]], [[0.1, 0.0], [0.05, 0.1]]])
    return ARXModel(A1, B, 0, T, name="feedthrough")


def loops() -> dict[str, tuple[object, LinearController]]:
    """Model0 with the (2.132) PI, Model0 with the unconstrained MPC, a feedthrough plant with its (2.132) PI."""
    P = named.get_plant("model0")
    F = feedthrough_plant()
    return {"model0-pi": (P, pi_controller(P)),
            "model0-mpc": (P, MPC(P, T, PH=35, MH=5, Ywt=[1, 1], Uwt=[45, 90]).as_linear_controller()),
            "feedthrough-pi": (F, pi_controller(F, lam=30.0, tau=20.0, T=T))}


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(1.0, float(np.max(np.abs(b)))))


def reference_loop(plant: object, K: LinearController) -> tuple[object, object]:
    """python-control's closed loop of the discretised plant and the 1-DOF controller's error part:
    r -> y = feedback(P C, I), r -> u = feedback(C, P)."""
    A, B, C, D = plant.discretize(T)
    Pss = control.ss(A, B, C, D, T)
    p = K.p
    Ce = control.ss(K.A, K.B[:, :p], K.C, K.D[:, :p], T)
    return control.feedback(Pss * Ce, np.eye(p)), control.feedback(Ce, Pss)


@pytest.mark.parametrize("case", ["model0-pi", "model0-mpc", "feedthrough-pi"])
def test_loop_matches_python_control(case: str) -> None:
    """Poles (as a set, with multiplicities through det(zI - A)), and y, u from rest against python-control's
    feedback and forced_response, to 1e-12 relative."""
    plant, K = loops()[case]
    assert K.is_one_dof
    loop = interconnect(plant, K)
    Gy, Gu = reference_loop(plant, K)
    ours = np.sort_complex(loop.poles)
    ref = np.sort_complex(np.asarray(control.poles(Gy)))
    assert ours.size == ref.size
    for zk in np.exp(2j * np.pi * np.arange(6) / 6 + 0.05j):  # characteristic polynomials agree
        assert np.linalg.det(zk * np.eye(ours.size) - loop.system.A) == pytest.approx(
            np.linalg.det(zk * np.eye(ref.size) - np.asarray(Gy.A)), rel=1e-10)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-7)  # repeated poles split at sqrt(eps)
    assert loop.stable
    rng = np.random.default_rng(1)
    N = 200
    r = np.cumsum(rng.standard_normal((N, 2)), axis=0)
    y, u = loop.simulate(r)
    t = np.arange(N) * T
    y_ref = control.forced_response(Gy, T=t, U=r.T).outputs.T
    u_ref = control.forced_response(Gu, T=t, U=r.T).outputs.T
    assert rel(y, y_ref) <= 1e-12 and rel(u, u_ref) <= 1e-12, (rel(y, y_ref), rel(u, u_ref))
    # the design block's poles are the same construction
    np.testing.assert_array_equal(ClosedLoop(plant, K).poles(T), loop.poles)


@pytest.mark.parametrize("case", ["model0-pi", "model0-mpc"])
def test_loop_matches_simulate_loop_with_disturbances(case: str) -> None:
    """u and y with input and output disturbances and measurement noise equal the step-by-step simulation."""
    plant, K = loops()[case]
    rng = np.random.default_rng(3)
    N = 300
    r = np.cumsum(0.1 * rng.standard_normal((N, 2)), axis=0)
    du, dy, v = (0.01 * rng.standard_normal((N, 2)) for _ in range(3))
    res = simulate_loop(plant, K, r, T=T, d_u=du, d_y=dy, noise=v)
    loop = interconnect(plant, K)
    y, u = loop.simulate(r, du, dy, v)
    assert rel(y, res.y) <= 1e-12 and rel(u, res.u) <= 1e-12
    np.testing.assert_array_equal(res.poles, loop.poles)


def test_decoupler_and_controller_forms_give_one_loop() -> None:
    """(DiscretePI, StaticGain) with the decoupler given apart, the DiscretePI converted, a static matrix
    decoupler and the LinearController with the decoupler inside: the same closed-loop state space."""
    P = named.get_plant("model0")
    pi, dec = pi_with_decoupler(P)
    ref = interconnect(P, pi_controller(P)).system
    for controller, decoupler in ((pi, dec), (pi, dec.K), (pi.as_linear_controller(), dec)):
        got = interconnect(P, controller, decoupler, T=T).system
        for a, b in zip(got.discretize(), ref.discretize(), strict=True):
            np.testing.assert_array_equal(a, b)


def test_static_error_feedback_and_2dof() -> None:
    """A static matrix is an error feedback (p inputs); a 2-DOF controller's r -> y map is S P K_r per line."""
    P = named.get_plant("model0")
    K = 0.002 * np.linalg.inv(P.gain())
    a = interconnect(P, K, T=T).system
    b = interconnect(P, LinearController.static(K, T)).system
    for x, y in zip(a.discretize(), b.discretize(), strict=True):
        np.testing.assert_array_equal(x, y)
    rng = np.random.default_rng(4)
    n = 3
    Ac = rng.standard_normal((n, n))
    Ac *= 0.6 / np.abs(np.linalg.eigvals(Ac)).max()
    K2 = LinearController(Ac, 0.01 * rng.standard_normal((n, 4)), 0.01 * rng.standard_normal((2, n)),
                          0.002 * rng.standard_normal((2, 4)), T)
    idx, Ns = np.arange(1, 30), 120
    sens = sensitivities(P, K2, lines=(idx, Ns))
    Pl = P.line_response(idx, Ns, T)
    Kr, Ky = K2.loop_responses(idx, Ns, T)
    S = np.linalg.inv(np.eye(2)[None] + Pl @ Ky)
    np.testing.assert_allclose(sens.S, S, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sens.H, S @ Pl @ Kr, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sens.S + sens.T, np.broadcast_to(np.eye(2), S.shape), rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", ["model0-pi", "model0-mpc", "feedthrough-pi"])
def test_sensitivities_sum_to_identity_and_match_the_lines(case: str) -> None:
    """S + H = I on every line (DC included: the integrator makes S(1) = 0), and S = (I + P C)^-1, H = P C S from
    the plant's and the controller's own line responses off DC."""
    plant, K = loops()[case]
    Ns = 210
    idx = np.arange(Ns // 2 + 1)
    S, H, Tc = sensitivities(plant, K, lines=(idx, Ns))
    eye = np.broadcast_to(np.eye(2), S.shape)
    np.testing.assert_allclose(S + H, eye, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Tc, H, rtol=0, atol=1e-12)  # 1-DOF: H is the complementary sensitivity
    np.testing.assert_allclose(S[0], 0.0, atol=1e-10)
    Pl = plant.line_response(idx[1:], Ns, T)
    Cl = K.line_response(idx[1:], Ns, T)
    S_ind = loop_sensitivity(Pl, Cl)
    np.testing.assert_allclose(S[1:], S_ind, rtol=0, atol=1e-9)
    np.testing.assert_allclose(H[1:], Pl @ Cl @ S_ind, rtol=0, atol=1e-9)
    w = 2 * np.pi * idx[:7] / (Ns * T)  # the rad/min form: the same points
    np.testing.assert_allclose(sensitivities(plant, K, w).S, S[:7], rtol=0, atol=1e-12)


def test_frequency_response_follows_the_systems_sampling() -> None:
    """Continuous LinearPlant at s = jw; its discretisation, ARX/MFD models and controllers at z = e^{jwT} with
    their own T (python-control's evaluation of the same state space)."""
    P = named.get_plant("shell")
    w = np.linspace(0.001, 0.2, 9)
    Pd = to_discrete(P, 4.0)
    np.testing.assert_allclose(Pd.frequency_response(w), P.sampled_frequency_response(w, 4.0), rtol=1e-10,
                               atol=1e-12)
    F = feedthrough_plant()
    Fd = to_discrete(F)
    assert not Fd.strictly_proper and Fd.T == T
    ref = np.moveaxis(np.asarray(control.ss(Fd.A, Fd.B, Fd.C, Fd.D, T)(np.exp(1j * w * T))), -1, 0)
    np.testing.assert_allclose(F.frequency_response(w), ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Fd.frequency_response(w), ref, rtol=1e-12, atol=1e-14)
    K = pi_controller(named.get_plant("model0"))
    Kref = np.moveaxis(np.asarray(control.ss(K.A, K.B, K.C, K.D, T)(np.exp(1j * w * T))), -1, 0)
    np.testing.assert_allclose(K.frequency_response(w), Kref, rtol=1e-12)
    idx, Ns = np.array([1, 4, 9]), 60
    np.testing.assert_allclose(Fd.line_response(idx, Ns, T), F.line_response(idx, Ns, T), rtol=1e-12)


def test_series_and_simulate() -> None:
    """series is the product of responses; simulate is the difference equation (ARX's own simulate)."""
    F = feedthrough_plant()
    Fd = to_discrete(F)
    G = np.array([[1.0, 0.5], [-0.2, 2.0]])
    w = np.array([0.01, 0.1, 0.2])
    np.testing.assert_allclose(Fd.series(G).frequency_response(w), G @ Fd.frequency_response(w), rtol=1e-13)
    np.testing.assert_allclose(Fd.series(Fd).frequency_response(w), Fd.frequency_response(w) @
                               Fd.frequency_response(w), rtol=1e-12)
    u = np.random.default_rng(0).standard_normal((50, 2))
    np.testing.assert_allclose(Fd.simulate(u)[0], F.simulate(u), rtol=1e-12, atol=1e-13)


def _random_stack(rng: np.random.Generator, n: int, r: int, c: int) -> np.ndarray:
    return rng.standard_normal((n, r, c)) + 1j * rng.standard_normal((n, r, c))


@pytest.mark.parametrize("kind", ["lower", "upper"])
def test_lft_against_the_interconnection_equations(kind: str) -> None:
    """M w solves the interconnection [z; y_D] = N [w; u_D], u_D = Delta y_D, solved as one linear system."""
    rng = np.random.default_rng(7)
    n, nz, nw, a, b = 5, 2, 3, 2, 4  # Delta (a, b): b outputs of N into a inputs of N
    N = 0.3 * _random_stack(rng, n, nz + b, nw + a)
    Delta = 0.3 * _random_stack(rng, n, a, b)
    M = lft(N, Delta, kind)
    assert M.shape == (n, nz, nw)
    for i in range(n):
        for j in range(nw):
            wv = np.eye(nw)[j]
            if kind == "lower":
                N11, N12, N21, N22 = N[i, :nz, :nw], N[i, :nz, nw:], N[i, nz:, :nw], N[i, nz:, nw:]
            else:
                N11, N12, N21, N22 = N[i, b:, a:], N[i, b:, :a], N[i, :b, a:], N[i, :b, :a]
            # unknowns [y_D (b); u_D (a)]: y_D = N21 w + N22 u_D, u_D = Delta y_D
            Ablk = np.block([[np.eye(b), -N22], [-Delta[i], np.eye(a)]])
            sol = np.linalg.solve(Ablk, np.concatenate([N21 @ wv, np.zeros(a)]))
            z = N11 @ wv + N12 @ sol[b:]
            np.testing.assert_allclose(M[i, :, j], z, rtol=1e-12, atol=1e-13)
    # a single matrix broadcast over the lines
    np.testing.assert_allclose(lft(N, Delta[0], kind), np.stack([lft(N[i], Delta[0], kind) for i in range(n)]),
                               rtol=1e-14)


@pytest.mark.parametrize("kind", ["lower", "upper"])
def test_lft_of_state_spaces_is_the_lft_of_responses(kind: str) -> None:
    rng = np.random.default_rng(11)

    def random_ss(nx: int, p: int, m: int) -> DiscreteSS:
        A = rng.standard_normal((nx, nx))
        A *= 0.5 / np.abs(np.linalg.eigvals(A)).max()
        return DiscreteSS(A, rng.standard_normal((nx, m)), rng.standard_normal((p, nx)),
                          0.3 * rng.standard_normal((p, m)), 2.0)

    N, Delta = random_ss(4, 5, 4), random_ss(2, 2, 3)
    w = np.linspace(0.05, 1.5, 7)
    closed = lft(N, Delta, kind)
    np.testing.assert_allclose(closed.frequency_response(w),
                               lft(N.frequency_response(w), Delta.frequency_response(w), kind), rtol=1e-10, atol=1e-12)
    # a static Delta
    G = 0.2 * rng.standard_normal((2, 3))
    np.testing.assert_allclose(lft(N, G, kind).frequency_response(w), lft(N.frequency_response(w), G, kind),
                               rtol=1e-10, atol=1e-12)


def test_the_loop_is_the_lft_of_its_generalised_plant() -> None:
    """S from the LFT of the generalised plant [[I, -P], [I, -P]] (d_y, u -> y, e) with the controller equals
    :func:`sensitivities` (the two interconnections are built independently)."""
    plant, K = loops()["model0-mpc"]
    idx, Ns = np.arange(1, 40), 210
    Pl = plant.line_response(idx, Ns, T)
    Cl = K.line_response(idx, Ns, T)
    eye = np.broadcast_to(np.eye(2), Pl.shape)
    # inputs [d_y; u], outputs [y; e = -y]: y = d_y + P u
    N = np.block([[eye, Pl], [-eye, -Pl]])
    S = lft(N, Cl, "lower")
    np.testing.assert_allclose(S, sensitivities(plant, K, lines=(idx, Ns)).S, rtol=0, atol=1e-10)


def test_refusals() -> None:
    P = named.get_plant("model0")
    K = pi_controller(P)
    with pytest.raises(NoStateSpace, match="has no discrete state space"):
        to_discrete("model0", T)
    with pytest.raises(InputError, match="T .* is required to discretise"):
        to_discrete(P)
    with pytest.raises(InputError, match=r"differs from the sampling time .*dt == T"):
        to_discrete(feedthrough_plant(), 4.0)
    with pytest.raises(InputError, match="required with a state-space tuple"):
        to_discrete((np.eye(1), np.ones((1, 1)), np.ones((1, 1))))
    with pytest.raises(InputError, match="DiscreteSS.A must be square"):
        DiscreteSS(np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 2)), 0.0, 1.0)
    with pytest.raises(InputError, match="controller gives 2 controls; the plant has m = 1"):
        interconnect(LinearPlant([[(1.0, 10.0, 0.0)], [(2.0, 5.0, 0.0)]]), LinearController.static(np.eye(2), T))
    # u = -(y), y = u: I + K D_p = 0, an algebraic loop with no solution
    Dp = DiscreteSS(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], T, name="unit")
    with pytest.raises(InputError, match="singular algebraic loop I \\+ K D_p"):
        interconnect(Dp, LinearController.static([[-1.0]], T))
    with pytest.raises(InputError, match="exactly one of w"):
        sensitivities(P, K)
    mpc = MPC(LinearPlant([[(1.0, 10.0, 2.0), (0.5, 5.0, 0.0)]]), 1.0, PH=10, MH=3, Ywt=[1.0], Uwt=[0.1, 0.1])
    with pytest.raises(InputError, match="marginal mode at z = 1"):  # m > p: a pole at DC stays
        sensitivities(mpc.model, mpc, lines=(np.arange(2), 20))
    with pytest.raises(InputError, match=r"I \+ P~ K_y is singular on line 1 \(w = 0\.5 rad/min\)"):
        loop_sensitivity(np.ones((2, 1, 1)), np.array([[[1.0]], [[-1.0]]]), [0.1, 0.5])
    with pytest.raises(InputError, match=r"lft: I - N22 Delta is singular .* lines \[0\]"):
        lft(np.eye(2), np.array([[1.0]]))
    with pytest.raises(InputError, match="kind must be 'lower' or 'upper'"):
        lft(np.eye(2), np.eye(1), "middle")
    with pytest.raises(InputError, match="does not fit N"):
        lft(np.eye(2), np.eye(3))
    with pytest.raises(InputError, match="is a pole of the system"):
        DiscreteSS([[1.0]], [[1.0]], [[1.0]], [[0.0]], T).frequency_response([0.0])
    assert isinstance(StaticGain(np.eye(2)), StaticGain) and to_discrete(StaticGain(np.eye(2)), T).n == 0


def test_the_old_constructions_are_gone() -> None:
    """One interconnection: the four loop constructions and the state-space adapters are removed."""
    import crident.formulations as F
    import crident.formulations.weyl as W

    import crident.control.mpc as mpc_mod
    from crident.estimation import crpe

    for name in ("closed_loop_system", "closed_loop_poles", "plant_state_space", "discrete_state_space"):
        assert not hasattr(cc, name)
    assert not hasattr(mpc_mod, "discrete_state_space")
    for name in ("_closed_loop", "closed_loop_poles", "sensitivities", "sensitivities_at", "sensitivities_z"):
        assert not hasattr(MPC, name)
    assert not hasattr(F, "closed_loop_poles") and not hasattr(W, "DiscreteSystem")
    assert not hasattr(crpe, "_sensitivity")


def test_systems_sits_at_the_base_layer() -> None:
    """Importing crident.systems loads nothing of crident but crident.errors (formulations may import it)."""
    code = "import sys, crident.systems; print(sorted(m for m in sys.modules if m.startswith('crident.')))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['crident.errors', 'crident.systems']"
