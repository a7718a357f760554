"""The ClosedLoop composite: Model0 under the PI controller with steady-state decoupler (2.132).

Independent references: the closed-loop per-line gains ``(I + P C)^-1`` computed here and applied by a
LinearSteadyState block on the reference; the plant's own time-domain periodic steady state; the PI
difference equation in the time domain; and the same design solved through Ipopt and through Pyomo.
"""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations import (
    AmplitudeLimit,
    ClosedLoop,
    CrestFactor,
    Formulation,
    LinearSteadyState,
    MoveLimit,
    Multisine,
    NumpyOps,
)
from crident.formulations.controllers import DiscretePI, StaticGain, pi_with_decoupler
from crident.plants import model0
from crident.solvers import solve

from crident.errors import InputError
from crident.signals.layouts import zippered

T = 15.0


def layout():
    return zippered(2, 60, T, 6)


class _Gains:
    """A plant-like object whose line response is a closed-loop gain computed with (I + P C)^-1."""

    def __init__(self, which: str) -> None:
        self.which = which
        self.P = model0()
        self.C, self.D = pi_with_decoupler(self.P)

    def line_response(self, indices, Ns, T_):
        P = self.P.line_response(indices, Ns, T_)
        C = np.einsum("lij,ljk->lik", self.D.line_response(indices, Ns, T_), self.C.line_response(indices, Ns, T_))
        S = np.linalg.inv(np.eye(2)[None] + P @ C)  # output sensitivity (I + P C)^-1
        return C @ S if self.which == "u" else P @ C @ S


def loop_formulation(*limits, lift=None) -> Formulation:
    P = model0()
    C, D = pi_with_decoupler(P)
    return Formulation(blocks=[Multisine(layout(), name="r"), ClosedLoop(P, C, D), CrestFactor(("u", "y")),
                               *limits], lift=lift)


def test_pi_with_decoupler_is_2_132() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)
    K = P.gain()
    np.testing.assert_allclose(K @ D.K, np.diag(np.diag(K)), atol=1e-12)  # P(0) D_ss = diag(k11, k22)
    np.testing.assert_allclose(C.Kc, (1 - np.exp(-T / 25.0)) / np.diag(K), rtol=1e-15)
    np.testing.assert_allclose(C.a, np.exp(-T / 75.0), rtol=1e-15)
    z = np.exp(1j * 2 * np.pi * 3 / 60)
    R = C.line_response(np.array([3]), 60, T)
    assert R[0, 0, 0] == pytest.approx(C.Kc[0] * (z - C.a[0]) / (z - 1), rel=1e-14)
    assert R[0, 0, 1] == 0
    with pytest.raises(InputError, match="designed for T = 15"):
        C.line_response(np.array([3]), 60, 1.0)
    with pytest.raises(InputError, match="integrator"):
        C.line_response(np.array([0, 3]), 60, T)


@pytest.mark.parametrize("lift", [False, True])
def test_loop_of_equalities_equals_closed_loop_gains(lift: bool) -> None:
    """The loop written as equality constraints and the closed-loop gains (I + PC)^-1 applied to r give
    the same periodic u and y; they satisfy y = P u (the plant's time-domain periodic steady state) and
    the PI difference equation on e = r - y."""
    f = loop_formulation(lift=lift)
    ref = Formulation(blocks=[Multisine(layout(), name="r"), LinearSteadyState(_Gains("u"), input="r", name="u"),
                              LinearSteadyState(_Gains("y"), input="r", name="y"), CrestFactor(("u", "y"))])
    for seed in (0, 1):
        x = f.initial_point(np.random.default_rng(seed))
        ev = f.evaluate(x)
        # the lifted per-line values satisfy every loop equation
        for fam in ("loop.plant.dynamics_re", "loop.plant.dynamics_im", "loop.controller.law_re",
                    "loop.controller.law_im"):
            assert ev.residuals[fam] < 1e-12, fam
        assert ev.feasible(1e-12)
        er = ref.evaluate({"r.phase": x["r.phase"], "objective.t": [3.0]})
        for s in ("u", "y"):
            np.testing.assert_allclose(ev.signals[s], er.signals[s], rtol=0, atol=1e-9)
        u, y, e, r = (ev.signals[s] for s in "uyer")
        np.testing.assert_allclose(e, r - y, atol=1e-12)
        np.testing.assert_allclose(y, model0().periodic_steady_state(u, T), atol=1e-9)
        C, D = pi_with_decoupler(model0())
        v = np.linalg.solve(D.K, u.T).T  # the PI outputs before the decoupler
        np.testing.assert_allclose(v - np.roll(v, 1, axis=0), C.Kc * (e - C.a * np.roll(e, 1, axis=0)), atol=1e-12)
    # perturbing a lifted per-line variable violates the plant equations by exactly that amount
    x = f.complete(f.initial_point(np.random.default_rng(0)))
    x["loop.plant.y_lines"] = x["loop.plant.y_lines"] + 0.01
    assert f.evaluate(x).residuals["loop.plant.dynamics_re"] == pytest.approx(0.01, rel=1e-9)


def test_hierarchical_names_in_variables_pyomo_and_casadi() -> None:
    import pyomo.environ as pyo
    from crident.formulations import CasadiOps
    from crident.solvers.pyomo_backend import build_pyomo

    f = loop_formulation(MoveLimit("u", 0.6))
    assert f.lift
    names = set(f.variable_specs())
    assert {"loop.plant.y_lines", "loop.controller.u_lines", "loop.plant.y_samples", "loop.controller.u_samples",
            "loop.e_samples", "r.phase", "r.r_samples", "objective.t"} == names
    ctx = f.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
    assert {"loop.plant.dynamics_re", "loop.controller.law_im", "loop.plant.y_samples_definition"} <= {
        c.name for c in ctx.constraints}
    model, _ = build_pyomo(f)
    sub = model.loop.plant
    assert isinstance(sub, pyo.Block) and sub.parent_block() is model.loop
    assert isinstance(sub.y_lines, pyo.Var) and isinstance(sub.dynamics_re, pyo.Constraint)
    assert isinstance(model.loop.controller.u_samples, pyo.Var)
    cctx = f.build(CasadiOps("MX"))
    assert cctx.var_expr["loop.plant.y_lines"].name() == "loop.plant.y_lines"


def test_min_max_cf_with_limits_same_optimum_ipopt_and_pyomo() -> None:
    f = loop_formulation(MoveLimit("u", 0.58), AmplitudeLimit("y", max_abs=0.72))
    # the monotone barrier update follows the same central path in both (seed 0 with the adaptive
    # update ends in two different local optima: the .nl model orders and scales rows differently)
    x0 = f.initial_point(np.random.default_rng(1))
    opts = {"ipopt.mu_strategy": "monotone"}
    ri = solve(f, "ipopt", x0=x0, options=opts)
    rp = solve(f, "pyomo", x0=x0, options=opts)
    for r in (ri, rp):
        assert r.status == "optimal" and r.feasible
        u, y = r.signals["u"], r.signals["y"]
        cf = [np.max(np.abs(x[:, c])) / np.sqrt(np.mean(x[:, c] ** 2)) for x in (u, y) for c in range(2)]
        assert r.objective == pytest.approx(max(cf), rel=1e-12)  # the reported objective is the CF itself
        assert np.max(np.abs(np.diff(u, axis=0, append=u[:1]))) <= 0.58 + 1e-6
        assert np.max(np.abs(y)) <= 0.72 + 1e-6
    assert rp.objective == pytest.approx(ri.objective, rel=1e-6)
    for s in ("u", "y"):
        np.testing.assert_allclose(rp.signals[s], ri.signals[s], atol=1e-5)
    # better than the start, and the limits are active
    assert ri.objective < f.evaluate(x0).objective - 0.1


def test_polya_takes_the_unconstrained_loop_by_structure() -> None:
    """Without limits, u and y of the loop are multisines on r's lines (their line forms): the Pólya
    backend accepts the model and its result is verified by the loop's own equations."""
    f = loop_formulation()
    r = solve(f, "polya", seed=0)
    assert r.feasible and r.status == "optimal"
    cf = max(np.max(np.abs(x[:, c])) / np.sqrt(np.mean(x[:, c] ** 2)) for x in (r.signals["u"], r.signals["y"])
             for c in range(2))
    assert r.objective == pytest.approx(cf, rel=1e-12)
    assert r.objective < f.evaluate(f.initial_point(np.random.default_rng(0))).objective


def test_named_closed_loop_constructor_is_the_same_model() -> None:
    from crident.formulations import closed_loop_min_max_cf

    P = model0()
    C, D = pi_with_decoupler(P)
    f = closed_loop_min_max_cf(layout(), P, C, D, max_du=0.58, max_abs_y=0.72)
    g = loop_formulation(MoveLimit("u", 0.58), AmplitudeLimit("y", max_abs=0.72))
    assert [b.name for b in f.blocks] == [b.name for b in g.blocks]
    x = g.initial_point(np.random.default_rng(4))
    a, b = f.evaluate(x), g.evaluate(x)
    assert a.residuals == b.residuals and a.objective == b.objective


def test_closed_loop_bad_inputs() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)
    with pytest.raises(InputError, match="three distinct names"):
        ClosedLoop(P, C, D, signals=("u", "u", "e"))
    with pytest.raises(InputError, match="controller must have line_response"):
        Formulation(blocks=[Multisine(layout(), name="r"), ClosedLoop(P, object()), CrestFactor(("u",))]).evaluate(
            {"r.phase": np.zeros(12)})
    bad = DiscretePI([1.0, 1.0, 1.0], 75.0, T)
    with pytest.raises(InputError, match="controller response has shape"):
        Formulation(blocks=[Multisine(layout(), name="r"), ClosedLoop(P, bad), CrestFactor(("u",))]).initial_point(
            np.random.default_rng(0))
    with pytest.raises(InputError, match="StaticGain.K"):
        StaticGain(np.ones(3))
