"""Tests of crident.formulations: the blocks, their three realisations (numpy, CasADi, Pyomo) and the
input checks.

Independent references: ``Layout.synthesize`` (FFT synthesis) for the multisine,
``LinearPlant.periodic_steady_state`` and a long time-domain ``LinearPlant.simulate`` for the linear
predictor, hand-built expected constraint families, and direct evaluation of the CasADi and Pyomo
expression graphs against the numpy realisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from crident.formulations import (
    AmplitudeLimit,
    Block,
    CasadiOps,
    Context,
    CrestFactor,
    Formulation,
    LinearSteadyState,
    LpCrestFactor,
    MoveLimit,
    Multisine,
    NumpyOps,
    PeakAmplitude,
    Recursion,
    min_cf_u,
    min_cf_y,
    min_max_cf,
)
from crident.plants import LinearPlant, model0, shell_fractionator
from userblocks import DiffLimit

from crident.signals.layout import Layout, Line
from crident.signals.layouts import modified_zippered, shifted, zippered


# ------------------------------------------------------------------------------------------ helpers
def custom_layout() -> Layout:
    """Two lines sharing bin 3 on channel 0, a line driving both channels with offsets, a line next to
    Nyquist (a Nyquist line itself is refused by Layout)."""
    Ns = 18
    lines = (
        Line(1, "primary", (0,), (1.0,), (0.0,)),
        Line(3, "primary", (0,), (0.7,), (0.4,)),
        Line(3, "secondary", (0, 1), (0.3, 1.2), (-1.0, 2.0)),
        Line(5, "correlated", (0, 1), (0.5, 0.9), (0.0, np.pi / 3)),
        Line(8, "primary", (1,), (0.6,), (np.pi,)),
    )
    return Layout(Ns=Ns, T=2.0, channels=2, lines=lines)


LAYOUTS = {
    "zippered": lambda: zippered(2, 64, 1.0, 6, delta=1, na=2),
    "modified_real": lambda: modified_zippered(2, 64, 1.0, 6, na=2, gamma=1.5, direction=[1.0, -0.5]),
    "modified_complex": lambda: modified_zippered(2, 64, 1.0, 6, na=2, gamma=1.5, direction=[1.0, -0.5j]),
    "shifted_default_D": lambda: shifted(3, 48, 1.0, 5, na=2),
    "shifted_D5": lambda: shifted(2, 32, 1.5, 4, delta=1, D=5),
    "custom": custom_layout,
}


def phase_values(L: Layout, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, L.n_lines)


def full_scales(L: Layout, free_scales: np.ndarray) -> np.ndarray:
    s = L.initial_scales().copy()
    s[L.free_mask] = free_scales
    return s


def crest(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x), axis=0) / np.sqrt(np.mean(x * x, axis=0))


def random_point(f: Formulation, seed: int) -> dict[str, np.ndarray]:
    """A random point: the formulation's own random start, with every unbounded variable perturbed
    (so that equality constraints and epigraph variables are not at special values)."""
    rng = np.random.default_rng(seed)
    vals = f.initial_point(rng)
    for name, spec in f.variable_specs().items():
        v = np.asarray(vals[name], dtype=float).copy()
        if not np.all(np.isfinite(spec.ub)):
            v = v + rng.uniform(0.1, 0.5, v.size)
        vals[name] = np.clip(v, spec.lb, spec.ub)
    return vals


def arx_f(a: float, b: float):
    def f(ops, y_past, u_past):
        return a * y_past[0] + b * u_past[1]

    return f


# ------------------------------------------------------------------------------------ Multisine
@pytest.mark.parametrize("key", sorted(LAYOUTS))
def test_multisine_signal_equals_synthesize(key: str) -> None:
    L = LAYOUTS[key]()
    f = min_cf_u(L)
    for seed in (0, 1):
        p = phase_values(L, seed)
        ev = f.evaluate({"u.phase": p, "objective.t": [2.0]})
        ref = L.synthesize(p)
        assert ev.signals["u"].shape == (L.Ns, L.channels)
        np.testing.assert_allclose(ev.signals["u"], ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))
    assert ev.channel_names["u"] == [f"u{j + 1}" for j in range(L.channels)]


def test_multisine_shifted_channels_are_delayed_copies() -> None:
    L = shifted(3, 48, 1.0, 5, na=2)  # D = 16
    p = phase_values(L, 3)
    u = min_cf_u(L).evaluate({"u.phase": p, "objective.t": [2.0]}).signals["u"]
    for c in range(3):
        np.testing.assert_allclose(u[:, c], np.roll(u[:, 0], 16 * c), atol=1e-12)


@pytest.mark.parametrize("free", ["phases+snow", "snow"])
def test_multisine_snow_scales_equal_synthesize(free: str) -> None:
    L = zippered(2, 32, 1.0, 4, delta=1, na=2, snow=(0.2, 1.5))
    nf = int(L.free_mask.sum())
    assert nf == 6
    p = phase_values(L, 5)
    s = np.random.default_rng(6).uniform(0.2, 1.5, nf)
    if free == "snow":
        sig = Multisine(L, free="snow", phases=p)
        vals = {"u.scale": s, "objective.t": [3.0]}
        assert not sig.free_phases and sig.free_scales and "linear" in sig.structure
    else:
        sig = Multisine(L, free="phases+snow")
        vals = {"u.phase": p, "u.scale": s, "objective.t": [3.0]}
        assert sig.free_phases and sig.free_scales and "linear" not in sig.structure
    f = Formulation(sig, objective=PeakAmplitude(("u",)))
    ev = f.evaluate(vals)
    np.testing.assert_allclose(ev.signals["u"], L.synthesize(p, full_scales(L, s)), atol=1e-12)
    # snow lines really are scaled: the default scales (upper bounds) give another signal
    assert np.abs(ev.signals["u"] - L.synthesize(p)).max() > 1e-3
    # the objective is the peak recomputed from the signal (the variable t is the model objective);
    # its residuals are the peak violation
    peak = np.abs(ev.signals["u"]).max()
    assert ev.model_objective == 3.0 and ev.objective == peak
    ev2 = f.evaluate({**vals, "objective.t": [peak - 0.1]})
    assert ev2.residuals["objective.peak_u_upper"] + 1e-12 >= 0.0
    assert max(ev2.residuals["objective.peak_u_upper"], ev2.residuals["objective.peak_u_lower"]) == \
        pytest.approx(0.1, abs=1e-12)


def test_multisine_start_phases_and_random_starts() -> None:
    L = zippered(2, 32, 1.0, 4)
    p0 = phase_values(L, 9)
    f = Formulation(Multisine(L, phases=p0), objective=CrestFactor(("u",)))
    for seed in (0, 1):
        np.testing.assert_array_equal(f.initial_point(np.random.default_rng(seed))["u.phase"], p0)
    g = min_cf_u(L)
    a = g.initial_point(np.random.default_rng(0))
    b = g.initial_point(np.random.default_rng(0))
    c = g.initial_point(np.random.default_rng(1))
    np.testing.assert_array_equal(a["u.phase"], b["u.phase"])
    assert not np.allclose(a["u.phase"], c["u.phase"])
    # the epigraph start is the start's own crest factor (a feasible start for the solvers)
    ev = g.evaluate(a)
    assert a["objective.t"][0] == pytest.approx(crest(ev.signals["u"]).max(), rel=1e-12)
    assert ev.feasible(1e-9)


def test_fixed_power_rms_equals_signal_rms() -> None:
    L = modified_zippered(2, 64, 1.0, 6, na=2, gamma=1.5, direction=[1.0, -0.5j])
    plant = model0()
    f = min_max_cf(L, plant)
    vals = f.initial_point(np.random.default_rng(2))
    ctx = f.build(NumpyOps(), values=dict(vals))
    for s in ("u", "y"):
        x = np.asarray(ctx.signals[s])
        np.testing.assert_allclose(ctx.signal_info[s].rms, np.sqrt(np.mean(x * x, axis=0)), rtol=1e-12)
    # a layout with two lines on one bin of a channel has phase-dependent power: no constant rms
    fc = min_cf_u(custom_layout())
    assert not fc.signal.fixed_power
    ctx = fc.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
    assert ctx.signal_info["u"].rms is None


def test_crest_factor_constraints_with_phase_dependent_power() -> None:
    """With no constant rms (shared bins), the CF epigraph uses the signal's own rms: at t = CF - eps
    the binding channel's constraint is violated by exactly eps * rms."""
    L = custom_layout()
    f = min_cf_u(L)
    p = phase_values(L, 4)
    u = L.synthesize(p)
    cf = crest(u)
    rms = np.sqrt(np.mean(u * u, axis=0))
    ev = f.evaluate({"u.phase": p, "objective.t": [cf.max()]})
    assert ev.feasible(1e-12)
    eps = 0.05
    ev = f.evaluate({"u.phase": p, "objective.t": [cf.max() - eps]})
    j = int(np.argmax(cf))
    viol = max(ev.residuals[f"objective.cf_u{j + 1}_upper"], ev.residuals[f"objective.cf_u{j + 1}_lower"])
    assert viol == pytest.approx(eps * rms[j], rel=1e-9)


def test_nyquist_line_free_phase_crest_factor_is_true_cf() -> None:
    with pytest.raises(ValueError, match="Nyquist line"):  # refused by Layout (crident.signals.layout)
        Layout(16, 1.0, 1, (Line(8, "primary", (0,), (1.0,), (0.0,)),))
    L = Layout(17, 1.0, 1, (Line(1, "primary", (0,), (1.0,), (0.0,)),
                            Line(3, "primary", (0,), (1.0,), (0.0,)),
                            Line(8, "primary", (0,), (1.0,), (0.0,))))
    f = min_cf_u(L)
    p = np.array([0.3, 1.0, np.pi / 2])  # at Ns = 17, line 8 is a full line (no Nyquist bin)
    u = L.synthesize(p)
    true_cf = crest(u).max()
    ev = f.evaluate({"u.phase": p, "objective.t": [0.99 * true_cf]})
    assert not ev.feasible(1e-6)  # t below the true CF must violate the epigraph


# ----------------------------------------------------------------------------- LinearSteadyState
@pytest.mark.parametrize(
    "case",
    ["model0_zippered", "model0_modified", "shell_T4_zippered", "shell_T4_shifted"],
)
def test_linear_steady_state_equals_plant(case: str) -> None:
    if case.startswith("model0"):
        plant, T = model0(), 1.0
    else:
        plant, T = shell_fractionator(), 4.0
        assert any(abs(t.theta / T - round(t.theta / T)) > 0 for t in plant.terms)  # fractional delays
    L = {
        "model0_zippered": lambda: zippered(2, 64, T, 6, delta=1, na=2),
        "model0_modified": lambda: modified_zippered(2, 64, T, 6, na=2, gamma=3.0),
        "shell_T4_zippered": lambda: zippered(2, 64, T, 5, delta=1, na=3),
        "shell_T4_shifted": lambda: shifted(2, 64, T, 8, na=2),
    }[case]()
    f = min_cf_y(L, plant)
    p = phase_values(L, 11)
    ev = f.evaluate({"u.phase": p, "objective.t": [3.0]})
    u, y = ev.signals["u"], ev.signals["y"]
    np.testing.assert_allclose(u, L.synthesize(p), atol=1e-12)
    ref = plant.periodic_steady_state(u, T)
    assert y.shape == ref.shape == (L.Ns, 2)
    assert np.abs(y - ref).max() <= 1e-9 * np.abs(ref).max()
    # independent time-domain check: simulate many periods from rest, compare the last one
    periods = int(np.ceil(40 * 75.0 / (L.Ns * T))) + 1
    ysim, _ = plant.simulate(np.tile(u, (periods, 1)), T)
    np.testing.assert_allclose(y, ysim[-L.Ns:], atol=1e-8 * np.abs(ref).max())
    # the published output rms (constant of the model) is the output's rms
    ctx = f.build(NumpyOps(), values={"u.phase": p, "objective.t": [3.0]})
    np.testing.assert_allclose(ctx.signal_info["y"].rms, np.sqrt(np.mean(y * y, axis=0)), rtol=1e-10)


def test_linear_steady_state_checks_plant_size_and_input() -> None:
    L = zippered(3, 48, 1.0, 4)
    with pytest.raises(ValueError, match="inputs must equal the layout's channels"):
        min_cf_y(L, model0()).evaluate({"u.phase": np.zeros(L.n_lines), "objective.t": [2.0]})
    L2 = zippered(2, 32, 1.0, 4)
    f = Formulation(Multisine(L2), [LinearSteadyState(model0(), input="v")], CrestFactor(("y",)))
    with pytest.raises(ValueError, match=r"signal 'v' is not defined by any block \(read by block 'y'\)"):
        f.initial_point(np.random.default_rng(0))


# ------------------------------------------------------------------------------------- Recursion
def test_recursion_residual_zero_at_exact_zoh_response() -> None:
    """The ARX recursion y(k) = a y(k-1) + b u(k-1) is the exact ZOH of K/(tau s + 1): its dynamics
    residual vanishes at the plant's periodic steady state and not elsewhere."""
    K, tau, T = 2.5, 7.0, 1.0
    a = np.exp(-T / tau)
    b = K * (1.0 - a)
    L = zippered(1, 32, T, 6)
    f = Formulation(Multisine(L), [Recursion(arx_f(a, b), outputs=1, na=1, nb=2)], CrestFactor(("y",)))
    p = phase_values(L, 1)
    u = L.synthesize(p)
    y = LinearPlant([[(K, tau, 0.0)]]).periodic_steady_state(u, T)
    ev = f.evaluate({"u.phase": p, "y.y": y[:, 0], "objective.t": [crest(y).max()]})
    assert ev.residuals["y.dynamics"] < 1e-12
    np.testing.assert_allclose(ev.signals["y"], y, atol=1e-14)
    assert ev.feasible(1e-9)
    # the residual is max |y(k) - a y(k-1) - b u(k-1)| with periodic indexing
    y2 = y[:, 0] + np.random.default_rng(0).normal(0, 0.1, L.Ns)
    ev2 = f.evaluate({"u.phase": p, "y.y": y2, "objective.t": [5.0]})
    direct = np.abs(y2 - a * np.roll(y2, 1) - b * np.roll(u[:, 0], 1)).max()
    assert ev2.residuals["y.dynamics"] == pytest.approx(direct, rel=1e-12)


# ------------------------------------------------------------------ realisations: CasADi and Pyomo


def _formulations() -> dict[str, Formulation]:
    Lz = zippered(2, 32, 1.0, 4, na=1, hf=0.3)
    Ls = zippered(2, 32, 1.0, 3, delta=1, na=1, snow=(0.2, 1.0))
    Lm = modified_zippered(2, 32, 1.0, 5, gamma=1.2, direction=[1.0, 0.5j])
    plant = model0()
    K, tau = 2.0, 5.0
    a = np.exp(-1.0 / tau)
    return {
        "min_cf_u": min_cf_u(Lz),
        "min_cf_u_sum": min_cf_u(Lz, aggregate="sum"),
        "min_cf_y_limits": min_cf_y(Lz, plant, max_du=[2.0, 2.2], max_abs_u=2.5, max_dy=6.0,
                                    max_abs_y=[7.0, 8.0]),
        "min_max_cf_snow": min_max_cf(Ls, plant, free="phases+snow", max_du=3.0),
        "min_cf_shell_modified": min_cf_y(Lm, shell_fractionator(), max_abs_y=9.0),
        "custom_shared_bins": min_cf_u(custom_layout(), max_abs_u=3.0),
        "peak_snow": Formulation(Multisine(Ls, free="snow", phases=phase_values(Ls, 0)),
                                 objective=PeakAmplitude(("u",)), limits=[MoveLimit("u", 4.0)]),
        "lp_cf": Formulation(Multisine(Lz), [LinearSteadyState(plant)], LpCrestFactor(("u", "y"), p=8,
                                                                                      reference=2.0)),
        "cf_channels": Formulation(Multisine(Lz), [LinearSteadyState(plant)],
                                   CrestFactor(("u", "y"), channels={"y": [1]})),
        "recursion": Formulation(Multisine(zippered(1, 32, 1.0, 5)),
                                 [Recursion(arx_f(a, K * (1 - a)), outputs=1)], CrestFactor(("y",)),
                                 [AmplitudeLimit("y", lower=-3.0, upper=2.0), MoveLimit("y", 1.0)]),
        "user_block": Formulation(Multisine(Lz), objective=CrestFactor(("u",)),
                                  limits=[AmplitudeLimit("u", max_abs=2.0, upper=[1.5, 1.8])],
                                  blocks=[DiffLimit("u", 0, 1, 2.5)]),
    }


FORMULATIONS = sorted(_formulations())


def _numpy_families(f: Formulation, vals: dict[str, np.ndarray]):
    ctx = f.build(NumpyOps(), values={k: np.asarray(v, float).copy() for k, v in vals.items()})
    fam = {c.name: (c.kind, np.asarray(c.lhs, float).reshape(-1), c.bound) for c in ctx.constraints}
    return fam, float(ctx.objective), ctx


@pytest.mark.parametrize("symbolic", ["MX", "SX"])
@pytest.mark.parametrize("key", FORMULATIONS)
def test_casadi_realisation_matches_numpy(key: str, symbolic: str) -> None:
    import casadi as ca

    f = _formulations()[key]
    vals = random_point(f, 7)
    fam, obj, nctx = _numpy_families(f, vals)
    ctx = f.build(CasadiOps(symbolic))
    assert list(ctx.variables) == list(nctx.variables)
    assert [c.name for c in ctx.constraints] == list(fam)
    names = list(ctx.variables)
    F = ca.Function("F", [ctx.var_expr[n] for n in names], [c.lhs for c in ctx.constraints] + [ctx.objective])
    out = F(*[ca.DM(np.asarray(vals[n], float)) for n in names])
    out = out if isinstance(out, (list, tuple)) else [out]
    Ns = f.signal.layout.Ns
    for c, val in zip(ctx.constraints, out[:-1], strict=True):
        kind, lhs_np, bound_np = fam[c.name]
        assert c.kind == kind and c.size == lhs_np.size
        k = lhs_np.size // Ns
        assert k * Ns == lhs_np.size
        # numpy flattens row-major, CasADi column-major: same entries, reordered
        np.testing.assert_allclose(np.asarray(val).reshape(-1), lhs_np.reshape(Ns, k).reshape(-1, order="F"),
                                   rtol=1e-10, atol=1e-10, err_msg=c.name)
        np.testing.assert_array_equal(c.bound, bound_np.reshape(Ns, k).reshape(-1, order="F"))
    assert float(out[-1]) == pytest.approx(obj, rel=1e-10)


@pytest.mark.parametrize("key", FORMULATIONS)
def test_pyomo_realisation_matches_numpy(key: str) -> None:
    import pyomo.environ as pyo
    from crident.solvers import backend
    from crident.solvers.pyomo_backend import build_pyomo

    f = _formulations()[key]
    vals = random_point(f, 8)
    fam, obj, nctx = _numpy_families(f, vals)
    model, ctx = build_pyomo(f)
    # one Pyomo Block per formulation block, named after it
    for b in f.blocks:
        blk = model.component(b.name)
        assert isinstance(blk, pyo.Block), b.name
    assert isinstance(backend("pyomo").build(f), pyo.ConcreteModel)
    for name, spec in ctx.variables.items():
        blk_name, local = name.split(".", 1)
        var = model.component(blk_name).component(local)
        assert isinstance(var, pyo.Var) and len(var) == spec.size
        for i in range(spec.size):
            var[i].set_value(float(np.asarray(vals[name]).reshape(-1)[i]), skip_validation=True)
            lb, ub = var[i].bounds
            assert (lb if lb is not None else -np.inf) == spec.lb[i]
            assert (ub if ub is not None else np.inf) == spec.ub[i]
    assert [c.name for c in ctx.constraints] == list(fam)
    for c in ctx.constraints:
        kind, lhs_np, bound_np = fam[c.name]
        blk_name, local = c.name.split(".", 1)
        con = model.component(blk_name).component(local)
        assert isinstance(con, pyo.Constraint) and len(con) == c.size
        got = np.empty(c.size)
        for i in range(c.size):
            cd = con[i]
            if kind == "le":
                assert cd.lower is None
                got[i] = pyo.value(cd.body) - pyo.value(cd.upper)
            else:
                assert pyo.value(cd.lower) == pyo.value(cd.upper)
                got[i] = pyo.value(cd.body) - pyo.value(cd.upper)
        np.testing.assert_allclose(got, lhs_np - bound_np, rtol=1e-10, atol=1e-10, err_msg=c.name)
    assert pyo.value(model.crident_objective) == pytest.approx(obj, rel=1e-10)
    assert model.crident_objective.sense == pyo.minimize


def test_constraint_families_named_and_complete() -> None:
    f = _formulations()["min_cf_y_limits"]
    ev = f.evaluate(random_point(f, 1))
    expected = {f"objective.cf_y{j}_{s}" for j in (1, 2) for s in ("upper", "lower")}
    expected |= {f"limit_{k}_{x}.{s}" for k in ("move", "abs") for x in ("u", "y")
                 for s in ("upper", "lower")}
    expected |= {"u.phase.bounds", "objective.t.bounds"}
    # with limits the signals are lifted (the default): their samples are variables with definitions
    assert f.lift
    expected |= {f"{b}.{s}_samples{x}" for b, s in (("u", "u"), ("y", "y"))
                 for x in ("_definition", ".bounds")}
    assert set(ev.residuals) == expected
    # residuals are the largest violations, recomputed here from the signals
    u, y, t = ev.signals["u"], ev.signals["y"], ev.values["objective.t"][0]
    du = u - np.roll(u, 1, axis=0)
    dy = y - np.roll(y, 1, axis=0)
    lim = {
        "limit_move_u.upper": np.max(du - [2.0, 2.2]), "limit_move_u.lower": np.max(-du - [2.0, 2.2]),
        "limit_abs_u.upper": np.max(u - 2.5), "limit_abs_u.lower": np.max(-u - 2.5),
        "limit_move_y.upper": np.max(dy - 6.0), "limit_move_y.lower": np.max(-dy - 6.0),
        "limit_abs_y.upper": np.max(y - [7.0, 8.0]), "limit_abs_y.lower": np.max(-y - [7.0, 8.0]),
    }
    for k, v in lim.items():
        assert ev.residuals[k] == pytest.approx(max(v, 0.0), abs=1e-12), k
    rms = np.sqrt(np.mean(y * y, axis=0))
    for j in range(2):
        assert ev.residuals[f"objective.cf_y{j + 1}_upper"] == pytest.approx(
            max(np.max(y[:, j] / rms[j] - t), 0.0), abs=1e-12)
    assert ev.model_objective == t
    assert ev.objective == pytest.approx(crest(y).max(), rel=1e-12)  # the CF recomputed, not t


def test_amplitude_limit_asymmetric_and_per_channel() -> None:
    f = _formulations()["user_block"]
    vals = random_point(f, 2)
    ev = f.evaluate(vals)
    u = ev.signals["u"]
    assert ev.residuals["limit_abs_u.upper"] == pytest.approx(max(np.max(u - [1.5, 1.8]), 0), abs=1e-12)
    assert ev.residuals["limit_abs_u.lower"] == pytest.approx(max(np.max(-u - 2.0), 0), abs=1e-12)
    d = u[:, 0] - u[:, 1]
    assert ev.residuals["diff.upper"] == pytest.approx(max(np.max(d) - 2.5, 0), abs=1e-12)
    assert ev.residuals["diff.lower"] == pytest.approx(max(np.max(-d) - 2.5, 0), abs=1e-12)


def test_amplitude_limit_with_one_unlimited_channel() -> None:
    L = zippered(2, 32, 1.0, 4)
    f = Formulation(Multisine(L), objective=CrestFactor(("u",)),
                    limits=[AmplitudeLimit("u", upper=[0.5, np.inf])])
    ev = f.evaluate(f.initial_point(np.random.default_rng(0)))
    assert "limit_abs_u.upper" in ev.residuals
    assert ev.residuals["limit_abs_u.upper"] == pytest.approx(np.max(ev.signals["u"][:, 0]) - 0.5)


# ----------------------------------------------------------------------------------- bad input
def test_bad_inputs_raise_clear_errors() -> None:
    L = zippered(2, 32, 1.0, 4)
    with pytest.raises(ValueError, match="free must be"):
        Multisine(L, free="bad")
    with pytest.raises(ValueError, match="phases is required"):
        Multisine(zippered(2, 32, 1.0, 3, na=1, snow=(0, 1)), free="snow")
    with pytest.raises(ValueError, match="needs a layout with snow lines"):
        Multisine(L, free="snow", phases=np.zeros(L.n_lines))
    with pytest.raises(ValueError, match="one entry per line"):
        Multisine(L, phases=np.zeros(L.n_lines + 1))
    with pytest.raises(ValueError, match="aggregate"):
        CrestFactor(("u",), aggregate="x")
    with pytest.raises(ValueError, match="at least one signal"):
        CrestFactor(())
    with pytest.raises(ValueError, match="even integer"):
        LpCrestFactor(("u",), p=3)
    with pytest.raises(ValueError, match="max_abs, lower or upper"):
        AmplitudeLimit("u")
    with pytest.raises(ValueError, match=">= 0"):
        AmplitudeLimit("u", max_abs=-1.0)
    with pytest.raises(ValueError, match=">= 0"):
        MoveLimit("u", -0.1)
    with pytest.raises(ValueError, match=r"block names must be unique; repeated: \['lim'\]"):
        Formulation(Multisine(L), objective=CrestFactor(("u",)),
                    limits=[MoveLimit("u", 1.0, name="lim"), AmplitudeLimit("u", max_abs=2.0, name="lim")])
    with pytest.raises(ValueError, match="repeated: \\['u'\\]"):
        Formulation(Multisine(L), [LinearSteadyState(model0(), name="u")], CrestFactor(("u",)))
    start = {"u.phase": np.zeros(L.n_lines), "objective.t": [2.0]}
    # limits of the wrong length are reported at build time, naming the parameter
    for lim, what in [(MoveLimit("u", [1.0, 2.0, 3.0]), "MoveLimit.max_move"),
                      (AmplitudeLimit("u", max_abs=[1.0, 2.0, 3.0]), "AmplitudeLimit.max_abs"),
                      (AmplitudeLimit("u", upper=[1.0]*3), "AmplitudeLimit.upper")]:
        f = Formulation(Multisine(L), objective=CrestFactor(("u",)), limits=[lim])
        with pytest.raises(ValueError, match=what + ".*one value per channel"):
            f.evaluate(start)
    with pytest.raises(ValueError, match="lower .* exceeds upper"):
        Formulation(Multisine(L), objective=CrestFactor(("u",)),
                    limits=[AmplitudeLimit("u", lower=1.0, upper=0.5)]).evaluate(start)
    # no objective
    f = Formulation(Multisine(L), limits=[MoveLimit("u", 1.0)])
    with pytest.raises(ValueError, match="no objective"):
        f.evaluate({"u.phase": np.zeros(L.n_lines)})
    with pytest.raises(ValueError, match="no objective"):
        f.initial_point(np.random.default_rng(0))

    class SecondObjective(Block):
        name = "extra_obj"

        def build(self, ctx: Context) -> None:
            ctx.minimize(ctx.signal("u")[0, 0])

    f = Formulation(Multisine(L), objective=CrestFactor(("u",)), blocks=[SecondObjective()])
    with pytest.raises(ValueError, match="objective is set twice"):
        f.evaluate(start)
    # unknown signal names list the known ones
    f = Formulation(Multisine(L), objective=CrestFactor(("y",)))
    with pytest.raises(ValueError, match=r"signal 'y' is not defined .* known: \['u'\]"):
        f.evaluate(start)
    # a CF channel selection outside the signal
    f = Formulation(Multisine(L), objective=CrestFactor(("u",), channels={"u": [2]}))
    with pytest.raises(ValueError, match="channel 2 is outside"):
        f.evaluate(start)
    # missing values and wrong sizes at evaluation
    with pytest.raises(ValueError, match="no value given"):
        min_cf_u(L).evaluate({"u.phase": np.zeros(L.n_lines)})
    with pytest.raises(ValueError, match="must have"):
        min_cf_u(L).evaluate({"u.phase": np.zeros(3), "objective.t": [2.0]})
    with pytest.raises(ValueError, match="need a plant"):
        min_cf_u(L, max_abs_y=1.0)


def test_non_block_part_raises_value_error() -> None:
    L = zippered(2, 32, 1.0, 4)
    with pytest.raises(ValueError, match="must be a Block"):
        Formulation(Multisine(L), objective=CrestFactor(("u",)), limits=["not a block"])


@dataclass
class _Named(Block):
    name: str = "plain"


def test_block_describe_and_structure() -> None:
    f = _formulations()["min_cf_y_limits"]
    d = f.describe()
    assert [b.name for b in f.blocks] == ["u", "y", "objective", "limit_move_u", "limit_abs_u",
                                          "limit_move_y", "limit_abs_y"]
    assert [b["block"] for b in d["blocks"]] == ["Multisine", "LinearSteadyState", "CrestFactor", "MoveLimit",
                                                 "AmplitudeLimit", "MoveLimit", "AmplitudeLimit"]
    assert {"smooth", "limits", "predictor", "min-max", "line-coefficients", "fixed-power"} <= set(d["structure"])
    assert "linear" not in d["structure"]  # the phases enter through cos/sin
    assert _Named().structure == frozenset({"smooth"}) and _Named().reads == _Named().publishes == ()
    assert _Named().describe() == {"block": "_Named", "name": "plain"}


def test_synthesize_lines_equals_the_sum_of_cosines() -> None:
    """The FFT synthesis of the numpy realisation against the direct cosine sum, with two lines on one
    bin and a line on the Nyquist bin."""
    from crident.formulations.blocks import synthesize_lines

    rng = np.random.default_rng(3)
    Ns = 16
    idx = np.array([1, 3, 3, 5, 8])
    coef = rng.normal(size=(5, 2)) + 1j * rng.normal(size=(5, 2))
    k = np.arange(Ns)
    direct = np.real(np.exp(1j * 2 * np.pi * np.outer(k, idx) / Ns) @ coef)
    np.testing.assert_allclose(synthesize_lines(idx, Ns, coef), direct, rtol=0, atol=1e-13)


def test_numpy_evaluation_builds_no_synthesis_matrix() -> None:
    """Evaluating (and verifying) a large design never builds the dense synthesis matrices, which at
    Ns = 8192 with ~2000 lines would take 8192 x 4000 doubles per channel; the symbolic build does."""
    L = zippered(2, 8192, 1.0, 1000, na=1000)
    f = min_cf_y(L, model0(), max_du=1.0)
    ev = f.evaluate(f.initial_point(np.random.default_rng(0)))
    assert f.signal._mats is None
    np.testing.assert_allclose(ev.signals["u"], L.synthesize(ev.values["u.phase"]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ev.signals["y"], model0().periodic_steady_state(ev.signals["u"], 1.0),
                               rtol=0, atol=1e-9)
    small = min_cf_u(zippered(2, 64, 1.0, 8))
    small.build(CasadiOps("SX"))
    assert small.signal._mats is not None


def test_lp_crest_factor_without_root_is_the_power_and_keeps_the_hessian_sparse() -> None:
    """``root=False`` gives ``(objective_root / s)^p`` at every point, and its Lagrangian Hessian on a
    lifted model has no dense sample-by-sample block (the root's rank-one term would fill it)."""
    import casadi as ca

    L = zippered(2, 64, 1.0, 8)
    lim = [MoveLimit("u", 2.0)]
    with_root = Formulation(Multisine(L), objective=LpCrestFactor(("u",), p=8, reference=1.5), limits=lim,
                            lift=True)
    power = Formulation(Multisine(L), objective=LpCrestFactor(("u",), p=8, reference=1.5, root=False),
                        limits=lim, lift=True)
    x = with_root.complete(with_root.initial_point(np.random.default_rng(4)))
    assert power.evaluate(x).objective == pytest.approx((with_root.evaluate(x).objective / 1.5) ** 8, rel=1e-12)
    nnz = {}
    for key, f in (("root", with_root), ("power", power)):
        ctx = f.build(CasadiOps("SX"))
        xs = ca.vertcat(*[ctx.var_expr[n] for n in ctx.variables])
        nnz[key] = ca.hessian(ctx.objective, xs)[0].nnz()
    samples = 64 * 2
    assert nnz["root"] >= samples**2  # the dense block of the root
    assert nnz["power"] <= 2 * samples + L.n_lines**2  # the samples' diagonal (and the phases' block)


def test_every_block_declares_its_structure_and_ports() -> None:
    from crident.formulations import structure as S

    L = zippered(2, 32, 1.0, 4)
    snow = zippered(2, 32, 1.0, 3, delta=1, na=1, snow=(0.2, 1.0))
    ms = Multisine(L)
    assert ms.structure == {S.SMOOTH, S.LINE_COEFFICIENTS, S.FIXED_POWER} and ms.publishes == ("u",)
    assert S.FIXED_POWER not in Multisine(custom_layout()).structure  # two lines on one bin
    assert Multisine(snow, free="snow", phases=np.zeros(snow.n_lines)).structure == {
        S.SMOOTH, S.LINE_COEFFICIENTS, S.LINEAR}
    assert Multisine(snow, free="phases+snow").structure == {S.SMOOTH, S.LINE_COEFFICIENTS}
    lss = LinearSteadyState(model0(), input="v", name="z")
    assert lss.structure == {S.SMOOTH, S.LINEAR, S.PREDICTOR, S.LINE_COEFFICIENTS}
    assert (lss.reads, lss.publishes) == (("v",), ("z",))
    cf = CrestFactor(("u", "y"))
    assert cf.structure == {S.SMOOTH, S.MINMAX, S.CREST_FACTOR, S.OBJECTIVE} and cf.targets == ("u", "y")
    pk = PeakAmplitude(("y",))
    assert {S.LINEAR, S.MINMAX, S.OBJECTIVE} <= pk.structure and S.CREST_FACTOR not in pk.structure
    for lim in (MoveLimit("y", 1.0), AmplitudeLimit("u", max_abs=1.0)):
        assert lim.structure == {S.SMOOTH, S.LINEAR, S.LIMITS}
    assert Recursion(arx_f(0.5, 1.0), outputs=1).structure == {S.SMOOTH, S.PREDICTOR}
    assert LpCrestFactor(("u",)).structure == {S.SMOOTH, S.OBJECTIVE}
    f = min_cf_y(L, model0(), max_du=1.0)
    assert S.LIMITS in f.structure and S.LINEAR not in f.structure and S.CONVEX not in f.structure
