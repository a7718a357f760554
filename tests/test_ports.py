"""Ports (reads / publishes) and the dependency order, line forms through linear blocks (Gain,
LinearSteadyState chains), composites, structure-based acceptance, the epigraph helpers and the
recomputed objective."""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations import (
    AmplitudeLimit,
    Block,
    Composite,
    Context,
    CrestFactor,
    Formulation,
    Gain,
    LinearSteadyState,
    MoveLimit,
    Multisine,
    NumpyOps,
    PeakAmplitude,
    Recursion,
    min_cf_y,
    min_max_cf,
)
from crident.formulations import structure as S
from crident.formulations.controllers import StaticGain
from crident.plants import model0
from crident.solvers import backend, solve
from crident.solvers.polya_backend import stacked_layout

from crident.errors import InputError
from crident.signals.layouts import modified_zippered, zippered

D = np.array([[1.0, 0.5], [-0.3, 1.2]])


def layout():
    return zippered(2, 32, 1.0, 4, na=1, hf=0.3)


def test_blocks_in_any_order_build_the_same_model() -> None:
    L = layout()
    ref = min_cf_y(L, model0(), max_du=2.0, max_abs_y=5.0)
    shuffled = Formulation(blocks=[AmplitudeLimit("y", max_abs=5.0), CrestFactor(("y",)), MoveLimit("u", 2.0),
                                   LinearSteadyState(model0()), Multisine(L)])
    assert [b.name for b in shuffled.blocks][:2] == ["u", "y"]  # sources first, then what reads them
    assert shuffled.signal.name == "u" and shuffled.objective.name == "objective"
    assert {b.name for b in shuffled.limits} == {"limit_abs_y", "limit_move_u"} and shuffled.lift
    x = ref.initial_point(np.random.default_rng(0))
    a, b = ref.evaluate(x), shuffled.evaluate(x)
    assert set(a.residuals) == set(b.residuals)
    for k in a.residuals:
        assert a.residuals[k] == pytest.approx(b.residuals[k], abs=1e-12)
    np.testing.assert_array_equal(a.signals["y"], b.signals["y"])


def test_missing_signal_cycle_and_double_publisher_are_named() -> None:
    L = layout()
    f = Formulation(blocks=[Multisine(L), CrestFactor(("z",))])
    with pytest.raises(InputError, match=r"signal 'z' is not defined by any block \(read by block 'objective'\)"):
        f.initial_point(np.random.default_rng(0))
    with pytest.raises(InputError, match=r"blocks \['p', 'q'\].*signals \['p', 'q'\] in a cycle"):
        Formulation(blocks=[Multisine(L), Gain(D, input="q", name="p"), Gain(D, input="p", name="q"),
                            CrestFactor(("u",))], name="x")
    with pytest.raises(InputError, match="published by two blocks"):
        Formulation(Multisine(L), [Composite([Gain(D, name="y")], name="path"), LinearSteadyState(model0())],
                    CrestFactor(("u",)))


def test_gain_then_plant_chain_line_forms() -> None:
    """u -> Gain (a decoupler) -> v -> plant -> y: v = D u sample by sample, y the plant's periodic steady
    state of v, and both published in line form (equal to their samples)."""
    L = modified_zippered(2, 64, 1.0, 6, na=2, gamma=1.5, direction=[1.0, -0.5])
    f = Formulation(blocks=[Multisine(L), Gain(D, name="v"), LinearSteadyState(model0(), input="v", name="y"),
                            CrestFactor(("u", "v", "y"))])
    assert S.LINE_COEFFICIENTS in f.structure and S.LINEAR not in f.structure
    x = f.initial_point(np.random.default_rng(1))
    ctx = f.build(NumpyOps(), values=dict(x))
    u, v, y = (np.asarray(ctx.signals[s]) for s in "uvy")
    np.testing.assert_allclose(v, u @ D.T, atol=1e-13)
    np.testing.assert_allclose(y, model0().periodic_steady_state(v, 1.0), atol=1e-9)
    for s in "uvy":
        np.testing.assert_allclose(NumpyOps().synthesize(ctx.signal_info[s].lines), ctx.signals[s], atol=1e-12)
        x_ = np.asarray(ctx.signals[s])
        np.testing.assert_allclose(ctx.signal_info[s].rms, np.sqrt(np.mean(x_ * x_, axis=0)), rtol=1e-12)
    # the same chain with the decoupler as a LinearSteadyState of a static LTI object
    g = Formulation(blocks=[Multisine(L), LinearSteadyState(StaticGain(D), name="v"),
                            LinearSteadyState(model0(), input="v", name="y"), CrestFactor(("y",))])
    np.testing.assert_allclose(g.evaluate(x).signals["y"], y, atol=1e-12)
    with pytest.raises(InputError, match="has 2 columns; signal 'u' has 3"):
        Formulation(Multisine(zippered(3, 48, 1.0, 4)), [Gain(D)], CrestFactor(("u",))).initial_point(
            np.random.default_rng(0))
    rec = Recursion(lambda ops, yp, up: 0.5 * yp[0] + up[1], outputs=2, name="w")
    with pytest.raises(InputError, match="reads signal 'w', which has no per-line coefficient form"):
        Formulation(Multisine(layout()), [rec, LinearSteadyState(model0(), input="w", name="z")],
                    CrestFactor(("u",))).initial_point(np.random.default_rng(0))


def test_stacked_layout_is_built_from_the_line_forms() -> None:
    L = modified_zippered(2, 64, 1.0, 6, na=2, gamma=1.5, direction=[1.0, -0.5j])
    f = min_max_cf(L, model0())
    Ls = stacked_layout(f)
    C = L.amplitude_matrix() * np.exp(1j * L.offset_matrix())
    G = model0().line_response(L.indices, L.Ns, L.T)
    H = np.hstack([C, np.einsum("lpc,lc->lp", G, C)])  # independent: the plant's response by hand
    np.testing.assert_allclose(Ls.amplitude_matrix() * np.exp(1j * Ls.offset_matrix()), H, atol=1e-12)
    p = np.random.default_rng(2).uniform(0, 2 * np.pi, L.n_lines)
    ev = f.evaluate({"u.phase": p, "objective.t": [3.0]})
    np.testing.assert_allclose(Ls.synthesize(p), np.hstack([ev.signals["u"], ev.signals["y"]]), atol=1e-10)


def test_polya_accepts_by_structure_and_names_the_term() -> None:
    polya = backend("polya")
    L = layout()
    ok, why = polya.accepts(min_cf_y(L, model0()))
    assert ok, why
    chain = Formulation(blocks=[Multisine(L), Gain(D, name="v"), LinearSteadyState(model0(), input="v"),
                                CrestFactor(("v", "y"))])
    assert polya.accepts(chain)[0]  # any linear chain in line form
    ok, why = polya.accepts(min_cf_y(L, model0(), max_du=1.0))
    assert not ok and "'limits'" in why
    ok, why = polya.accepts(Formulation(Multisine(L), objective=PeakAmplitude(("u",))))
    assert not ok and "'crest-factor'" in why
    snow = zippered(2, 32, 1.0, 3, delta=1, na=1, snow=(0.2, 1.0))
    ok, why = polya.accepts(Formulation(Multisine(snow, free="phases+snow"), objective=CrestFactor(("u",))))
    assert not ok and "'fixed-power'" in why
    rec = Recursion(lambda ops, yp, up: 0.5 * yp[0] + up[1], outputs=2)
    ok, why = polya.accepts(Formulation(Multisine(L), [rec], CrestFactor(("y",))))
    assert not ok and "'line-coefficients'" in why
    assert not hasattr(Formulation, "features") and not hasattr(Multisine(L), "features")


class _LinearPeak(Block):
    """A user objective written with the epigraph helpers: min max_k,c |x_c(k)| as s >= |x|, t >= s."""

    name = "objective"

    @property
    def reads(self) -> tuple[str, ...]:
        return ("u",)

    @property
    def structure(self) -> frozenset[str]:
        return frozenset({S.SMOOTH, S.LINEAR, S.OBJECTIVE})

    def build(self, ctx: Context) -> None:
        s = ctx.epigraph_abs("abs", ctx.signal("u"))
        t = ctx.epigraph_max("peak", [s])
        ctx.minimize(t[0, 0])


def test_epigraph_helpers_give_the_peak_lp() -> None:
    L = zippered(2, 32, 1.0, 3, delta=1, na=2, snow=(0.2, 1.0))
    phases = np.random.default_rng(3).uniform(0, 2 * np.pi, L.n_lines)
    ref = Formulation(Multisine(L, free="snow", phases=phases), objective=PeakAmplitude(("u",)),
                      limits=[MoveLimit("u", 4.5)])
    mine = Formulation(blocks=[Multisine(L, free="snow", phases=phases), _LinearPeak(), MoveLimit("u", 4.5)])
    assert S.CONVEX in mine.structure
    x = mine.initial_point(np.random.default_rng(0))
    ev = mine.evaluate(x)
    # the start is on the epigraphs: s = |u|, t = max s
    assert {k for k in ev.residuals if k.startswith("objective.")} == {
        f"objective.{n}" for n in ("abs_upper", "abs_lower", "peak_0", "abs.bounds", "peak.bounds")}
    assert max(v for k, v in ev.residuals.items() if k.startswith("objective.")) <= 1e-12
    np.testing.assert_allclose(x["objective.abs"], np.abs(ev.signals["u"]).reshape(-1, order="F"), rtol=1e-14)
    assert x["objective.peak"][0] == pytest.approx(np.abs(ev.signals["u"]).max(), rel=1e-14)
    ra, rb = solve(ref, "clarabel"), solve(mine, "clarabel")
    assert ra.feasible and rb.feasible
    assert rb.values["objective.peak"][0] == pytest.approx(ra.objective, rel=1e-6)
    assert np.abs(rb.signals["u"]).max() == pytest.approx(ra.objective, rel=1e-6)


def test_objective_is_recomputed_from_the_signals() -> None:
    L = layout()
    f = min_max_cf(L, model0())
    x = f.initial_point(np.random.default_rng(0))
    cf = f.evaluate(x).objective
    x["objective.t"] = np.array([cf + 2.0])  # a loose epigraph variable: feasible, t far from the CF
    ev = f.evaluate(x)
    assert ev.feasible(1e-12) and ev.model_objective == cf + 2.0
    u, y = ev.signals["u"], ev.signals["y"]
    direct = max((np.max(np.abs(s), axis=0) / np.sqrt(np.mean(s * s, axis=0))).max() for s in (u, y))
    assert ev.objective == pytest.approx(direct, rel=1e-12)
    total = Formulation(Multisine(L), objective=CrestFactor(("u",), aggregate="sum"))
    e2 = total.evaluate(total.initial_point(np.random.default_rng(1)))
    assert e2.objective == pytest.approx(np.sum(np.max(np.abs(e2.signals["u"]), axis=0)
                                                / np.sqrt(np.mean(e2.signals["u"] ** 2, axis=0))), rel=1e-12)


def test_composite_children_get_hierarchical_names() -> None:
    L = layout()
    chain = Composite([LinearSteadyState(model0(), input="v", name="y"), Gain(D, name="v")], name="path")
    f = Formulation(Multisine(L), [chain], CrestFactor(("y",)), limits=[MoveLimit("y", 50.0)])
    assert chain.reads == ("u",) and set(chain.publishes) == {"v", "y"}
    assert S.LINEAR in chain.structure and S.PREDICTOR in chain.structure
    assert {"path.v.v_samples", "path.y.y_samples"} <= set(f.variable_specs())
    ev = f.evaluate(f.initial_point(np.random.default_rng(0)))
    np.testing.assert_allclose(ev.signals["y"], model0().periodic_steady_state(ev.signals["u"] @ D.T, 1.0),
                               atol=1e-9)


def test_variable_specs_follow_the_model() -> None:
    """No stale cache: the specs are memoised on the fingerprint, so extending a view shows at once."""
    L = zippered(1, 32, 1.0, 5)
    f = Formulation(Multisine(L), objective=CrestFactor(("u",)))
    assert set(f.variable_specs()) == {"u.phase", "objective.t"}
    f.outputs.append(Recursion(lambda ops, yp, up: 0.5 * yp[0] + up[1], outputs=1))
    assert set(f.variable_specs()) == {"u.phase", "objective.t", "y.y"}
    assert not hasattr(f, "_cache")  # compiled problems live in crident.solvers.cache, not on the model
