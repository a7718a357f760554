"""Bad inputs to the Python API of crident.formulations: every case raises an InputError whose message
names the parameter (a table-driven corpus), plus the checks that need a build: outputs with no power,
NaN-safe residuals, and the memory estimate of a build."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from crident.formulations.controllers import DiscretePI, StaticGain
from crident.formulations.core import check_build_memory
from crident.plants import LinearPlant

from crident import formulations as F
from crident.errors import InputError
from crident.reproduce import table2
from crident.signals.layouts import flat, zippered

NAN, INF = float("nan"), float("inf")
L1 = flat(64, 1.0, 10)
L2 = zippered(2, 64, 1.0, 6)
P1 = LinearPlant([[(1.0, 5.0, 0.0)]])


def _f(**kw: Any) -> F.Formulation:
    return F.Formulation(F.Multisine(L1), [], F.CrestFactor(("u",)), **kw)


class _Dotted(F.Block):
    name = "my.block"

    def build(self, ctx: F.Context) -> None:  # pragma: no cover - refused before building
        pass


def _evaluation() -> F.Evaluation:
    f = _f()
    return f.evaluate(f.initial_point(np.random.default_rng(0)))


CASES: list[tuple[str, Callable[[], Any], str]] = [
    # Multisine
    ("ms-phases-nan", lambda: F.Multisine(L1, phases=[NAN] * L1.n_lines), r"Multisine\.phases must be finite"),
    ("ms-phases-inf", lambda: F.Multisine(L1, phases=[0.0] * 9 + [INF]), r"Multisine\.phases .*entry 9"),
    ("ms-phases-length", lambda: F.Multisine(L1, phases=[0.0, 1.0]), r"Multisine\.phases must have one entry"),
    ("ms-phases-text", lambda: F.Multisine(L1, phases=["a"] * 10), r"Multisine\.phases must be numbers"),
    ("ms-free", lambda: F.Multisine(L1, free="all"), r"Multisine\.free must be"),
    ("ms-name-empty", lambda: F.Multisine(L1, name=""), r"Multisine\.name must be a non-empty name"),
    ("ms-name-dot", lambda: F.Multisine(L1, name="u.1"), r"Multisine\.name .*'u\.1'"),
    ("ms-name-space", lambda: F.Multisine(L1, name="u 1"), r"Multisine\.name"),
    ("ms-layout", lambda: F.Multisine([1, 2, 3]), r"Multisine\.layout must be a Layout"),
    ("ms-snow-no-phases", lambda: F.Multisine(L1, free="snow"), r"Multisine\.phases is required"),
    # AmplitudeLimit
    ("al-max-abs-nan", lambda: F.AmplitudeLimit("y", max_abs=NAN), r"AmplitudeLimit\.max_abs .*not NaN"),
    ("al-max-abs-neg", lambda: F.AmplitudeLimit("y", max_abs=[0.5, -1.0]), r"AmplitudeLimit\.max_abs must be >= 0"),
    ("al-max-abs-text", lambda: F.AmplitudeLimit("y", max_abs="big"), r"AmplitudeLimit\.max_abs must be a number"),
    ("al-lower-nan", lambda: F.AmplitudeLimit("y", lower=[NAN, -1.0]), r"AmplitudeLimit\.lower .*NaN"),
    ("al-upper-nan", lambda: F.AmplitudeLimit("y", upper=NAN), r"AmplitudeLimit\.upper .*NaN"),
    ("al-upper-minus-inf", lambda: F.AmplitudeLimit("y", upper=-INF), r"AmplitudeLimit\.upper must be finite"),
    ("al-lower-plus-inf", lambda: F.AmplitudeLimit("y", lower=INF), r"AmplitudeLimit\.lower must be finite"),
    ("al-nothing", lambda: F.AmplitudeLimit("y"), r"AmplitudeLimit needs max_abs, lower or upper"),
    ("al-signal-bracket", lambda: F.AmplitudeLimit("y[1]", max_abs=1.0), r"AmplitudeLimit\.signal"),
    ("al-name-dot", lambda: F.AmplitudeLimit("y", max_abs=1.0, name="lim.y"), r"AmplitudeLimit\.name"),
    # MoveLimit
    ("ml-nan", lambda: F.MoveLimit("u", NAN), r"MoveLimit\.max_move must be a number, not NaN"),
    ("ml-inf", lambda: F.MoveLimit("u", [0.5, INF]), r"MoveLimit\.max_move must be finite"),
    ("ml-neg", lambda: F.MoveLimit("u", -0.1), r"MoveLimit\.max_move must be >= 0"),
    ("ml-name-space", lambda: F.MoveLimit("u", 0.5, name="move u"), r"MoveLimit\.name"),
    # Gain and controllers
    ("gain-nan", lambda: F.Gain([[1.0, NAN]]), r"Gain\.K must be a finite .* NaN or inf"),
    ("gain-1d", lambda: F.Gain([1.0, 2.0]), r"Gain\.K must be a finite non-empty 2-D matrix"),
    ("gain-empty", lambda: F.Gain(np.zeros((0, 2))), r"Gain\.K must be a finite non-empty"),
    ("gain-text", lambda: F.Gain([["a"]]), r"Gain\.K must be a 2-D matrix of numbers"),
    ("gain-name", lambda: F.Gain(np.eye(2), name=""), r"Gain\.name"),
    ("pi-kc-nan", lambda: DiscretePI([NAN, 1.0], [75.0, 75.0], 15.0), r"DiscretePI\.Kc must be a finite"),
    ("pi-tau-nan", lambda: DiscretePI([1.0], [NAN], 15.0), r"DiscretePI\.tau must be > 0"),
    ("pi-T-nan", lambda: DiscretePI([1.0], [75.0], NAN), r"DiscretePI\.T must be finite"),
    ("static-gain-inf", lambda: StaticGain([[INF]]), r"StaticGain\.K must be a finite"),
    # objectives
    ("lp-p-nan", lambda: F.LpCrestFactor(p=NAN), r"LpCrestFactor\.p must be finite"),
    ("lp-p-inf", lambda: F.LpCrestFactor(p=INF), r"LpCrestFactor\.p must be finite"),
    ("lp-p-odd", lambda: F.LpCrestFactor(p=3), r"LpCrestFactor\.p must be an even integer"),
    ("lp-ref-nan", lambda: F.LpCrestFactor(reference=NAN), r"LpCrestFactor\.reference must be finite"),
    ("lp-ref-zero", lambda: F.LpCrestFactor(reference=0.0), r"LpCrestFactor\.reference must be > 0"),
    ("lp-ref-neg", lambda: F.LpCrestFactor(reference=-1.0), r"LpCrestFactor\.reference must be > 0"),
    ("lp-root", lambda: F.LpCrestFactor(root="yes"), r"LpCrestFactor\.root must be True or False"),
    ("cf-aggregate", lambda: F.CrestFactor(("u",), aggregate="mean"), r"CrestFactor\.aggregate"),
    ("cf-no-signal", lambda: F.CrestFactor(()), r"CrestFactor\.signals must name at least one"),
    ("cf-signal-dot", lambda: F.CrestFactor(("u.x",)), r"CrestFactor\.signals\[0\]"),
    ("cf-channels-signal", lambda: F.CrestFactor(("u",), channels={"y": [0]}), r"CrestFactor\.channels names"),
    ("cf-channels-neg", lambda: F.CrestFactor(("u",), channels={"u": [-1]}), r"CrestFactor\.channels\['u'\]"),
    ("peak-empty", lambda: F.PeakAmplitude(()), r"PeakAmplitude\.signals must name"),
    # Recursion
    ("rec-outputs-0", lambda: F.Recursion(lambda o, y, u: u[0], 0), r"Recursion\.outputs .*>= 1"),
    ("rec-na-neg", lambda: F.Recursion(lambda o, y, u: u[0], 1, na=-1), r"Recursion\.na .*>= 0"),
    ("rec-nb-frac", lambda: F.Recursion(lambda o, y, u: u[0], 1, nb=1.5), r"Recursion\.nb .*integer"),
    ("rec-f", lambda: F.Recursion("arx", 1), r"Recursion\.f must be callable"),
    ("rec-init-nan", lambda: F.Recursion(lambda o, y, u: u[0], 1, init=NAN), r"Recursion\.init must be finite"),
    ("rec-outputs-bool", lambda: F.Recursion(lambda o, y, u: u[0], True), r"Recursion\.outputs"),
    # predictors and loops
    ("lss-plant", lambda: F.LinearSteadyState(object()), r"LinearSteadyState\.plant must have line_response"),
    ("lss-name", lambda: F.LinearSteadyState(P1, name="y-out"), r"LinearSteadyState\.name"),
    ("loop-signals", lambda: F.ClosedLoop(P1, StaticGain(np.eye(1)), signals=("u", "u", "e")),
     r"ClosedLoop\.signals must be three distinct"),
    ("loop-reference", lambda: F.ClosedLoop(P1, StaticGain(np.eye(1)), reference=""), r"ClosedLoop\.reference"),
    ("loop-name", lambda: F.ClosedLoop(P1, StaticGain(np.eye(1)), name="a.b"), r"ClosedLoop\.name"),
    # Formulation
    ("form-lift", lambda: _f(lift="yes"), r"Formulation\.lift must be True, False or None"),
    ("form-lift-int", lambda: _f(lift=1), r"Formulation\.lift"),
    ("form-name", lambda: _f(name=3), r"Formulation\.name must be a string"),
    ("form-part", lambda: F.Formulation(F.Multisine(L1), ["y"], F.CrestFactor()), r"must be a Block, got str"),
    ("form-user-block-name", lambda: F.Formulation(F.Multisine(L1), [], F.CrestFactor(), blocks=[_Dotted()]),
     r"block name of _Dotted .*'my\.block'"),
    ("form-duplicate", lambda: F.Formulation(F.Multisine(L1), [], F.CrestFactor(),
                                             [F.MoveLimit("u", 1.0), F.MoveLimit("u", 2.0)]), r"repeated"),
    ("form-no-objective", lambda: F.Formulation(F.Multisine(L1)).initial_point(np.random.default_rng(0)),
     r"no objective"),
    # named constructors
    ("named-max-du-nan", lambda: F.min_cf_u(L1, max_du=NAN), r"MoveLimit\.max_move"),
    ("named-y-limit-no-plant", lambda: F.min_cf_u(L1, max_abs_y=1.0), r"max_abs_y\) need a plant"),
    ("named-max-abs-y-nan", lambda: F.min_cf_y(L1, P1, max_abs_y=NAN), r"AmplitudeLimit\.max_abs"),
    ("named-lift", lambda: F.min_max_cf(L1, P1, lift="no"), r"Formulation\.lift"),
    ("named-free", lambda: F.min_cf_y(L1, P1, free="amplitudes"), r"Multisine\.free"),
    # evaluation and memory
    ("feasible-tol-nan", lambda: _evaluation().feasible(NAN), r"tol must be finite"),
    ("feasible-tol-neg", lambda: _evaluation().feasible(-1e-6), r"tol must be >= 0"),
    ("feasible-tol-text", lambda: _evaluation().feasible("small"), r"tol must be a number"),
    ("evaluate-size", lambda: _f().evaluate({"u.phase": np.zeros(3)}), r"variable 'u\.phase' must have 10"),
    ("evaluate-missing", lambda: _f().evaluate({}), r"no value given for variable 'u\.phase'"),
    ("estimate-realisation", lambda: _f().estimate_bytes("jax"), r"realisation must be one of"),
    ("memory-budget", lambda: check_build_memory(_f(), "casadi", budget=-1), r"budget must be > 0"),
    ("memory-formulation", lambda: check_build_memory("f", "casadi"), r"formulation must be a Formulation"),
]


def test_corpus_is_large_and_names_are_unique() -> None:
    assert len(CASES) >= 40
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize(("case", "call", "pattern"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_raises_input_error_naming_the_parameter(case: str, call: Callable[[], Any],
                                                           pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        call()


# ------------------------------------------------------------------------------- outputs with no power
@pytest.mark.parametrize(("plant", "channel"), [
    (LinearPlant([[0]]), "y1"),  # zero gain
    (LinearPlant([[(1.0, 1e300, 0.0)]]), "y1"),  # T/tau underflows: the response is exactly zero
    (LinearPlant([[(1.0, 5.0, 0.0)], [0]]), "y2"),  # a zero gain row
])
def test_an_output_with_no_power_is_refused_at_build_time(plant: LinearPlant, channel: str) -> None:
    for make in (F.min_cf_y, F.min_max_cf, lambda L, P: F.min_cf_y(L, P, lift=True, max_abs_y=1.0)):
        f = make(L1, plant)
        with pytest.raises(InputError, match=rf"signal 'y' channel {channel} has zero power on the layout's lines"):
            f.initial_point(np.random.default_rng(0))


def test_a_gain_with_a_zero_row_is_refused_by_the_rms_guard() -> None:
    f = F.Formulation(F.Multisine(L2), [F.Gain([[1.0, 0.5], [0.0, 0.0]])], F.CrestFactor(("v",)))
    with pytest.raises(InputError, match=r"signal 'v' channel v2 has zero power on the layout's lines \(rms 0"):
        f.initial_point(np.random.default_rng(0))
    lp = F.Formulation(F.Multisine(L2), [F.Gain([[0.0, 0.0]])], F.LpCrestFactor(("v",)))
    with pytest.raises(InputError, match=r"signal 'v' channel v1 has zero power"):
        lp.initial_point(np.random.default_rng(0))


# ---------------------------------------------------------------------------------- NaN-safe residuals
def test_nan_values_are_violations_wherever_they_are() -> None:
    f = F.min_cf_u(L1, max_du=10.0, max_abs_u=10.0)
    values = f.initial_point(np.random.default_rng(1))
    assert f.evaluate(values).feasible(1e-9)
    for name in values:
        v = {k: np.array(a, dtype=float) for k, a in values.items()}
        v[name][-1] = np.nan  # not the first entry, not the first family
        ev = f.evaluate(v)
        assert math.isnan(ev.max_residual)
        assert not ev.feasible(1e-6) and not ev.feasible(1e300)
    ev = F.Evaluation({}, {}, {}, 1.0, {"a": 0.0, "b": float("nan"), "c": 1e-9})
    assert math.isnan(ev.max_residual) and not ev.feasible()
    assert F.Evaluation({}, {}, {}, 1.0, {"a": 0.0, "c": 1e-9}).max_residual == 1e-9


# ------------------------------------------------------------------------------------ memory estimates
def test_a_huge_symbolic_build_is_refused_by_the_estimate_in_well_under_a_second() -> None:
    L = flat(65536, 1.0, 3000)
    f = F.min_cf_u(L)
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"needs an estimated (\d+\.?\d*) GiB .*use solver='polya', which "
                                         r"synthesises by FFT") as info:
        check_build_memory(f, "casadi")
    assert time.perf_counter() - t0 < 1.0
    gib = float(info.value.args[0].split("estimated ")[1].split(" GiB")[0])
    dense = 65536 * 2 * 3000 * 8 / 1024**3  # one channel's dense (Ns, 2n) float64 synthesis matrix
    assert gib > dense > 2.0
    assert f.signal._mats is None  # nothing was built symbolically
    with pytest.raises(InputError, match=r"pyomo realisation"):
        check_build_memory(f, "pyomo")
    assert check_build_memory(f, "numpy") < 2 * 1024**3  # FFT synthesis: megabytes


def test_estimate_of_600_lines_at_8192() -> None:
    f = F.min_cf_u(flat(8192, 1.0, 600))
    br = f.memory_breakdown("casadi")
    nnz = 8192 * 2 * 600
    assert br["synthesis_matrices"] == 12 * nnz + 4 * 8193
    assert f.estimate_bytes("casadi") == sum(br.values())
    assert f.estimate_bytes("numpy") < f.estimate_bytes("casadi") < f.estimate_bytes("pyomo")
    assert check_build_memory(f, "casadi", budget=2**40) == f.estimate_bytes("casadi")
    with pytest.raises(InputError, match=r"more than the memory budget of"):
        check_build_memory(f, "casadi", budget=10**6)


@pytest.mark.parametrize("layout", [zippered(2, 128, 1.0, 10), flat(256, 1.0, 40)], ids=["zippered", "flat"])
def test_estimate_matches_the_synthesis_matrices_actually_built(layout: Any) -> None:
    f = F.min_cf_u(layout)
    est = f.memory_breakdown("casadi")["synthesis_matrices"]
    f.build(F.CasadiOps())
    built = sum(M.data.nbytes + M.indices.nbytes + M.indptr.nbytes for M in f.signal._mats)
    # the estimate counts every entry of the nonzero lines; csr also drops the exact zeros of the basis
    # (sin 0 = 0 on the first sample), so it is a slight over-estimate
    assert built <= est <= 1.01 * built


def test_table2_cases_are_far_below_the_budget() -> None:
    for case in table2.CASES:
        f = table2.formulation(case)
        for realisation in ("casadi", "pyomo"):
            assert f.estimate_bytes(realisation) < 0.1 * 2 * 1024**3


def test_a_closed_loop_plant_with_a_zero_output_is_refused() -> None:
    P = LinearPlant([[(1.0, 5.0, 0.0), 0], [0, 0]])
    loop = F.closed_loop_min_max_cf(zippered(2, 64, 1.0, 6), P, StaticGain(np.eye(2)))
    with pytest.raises(InputError, match=r"signal 'y' channel y2 has zero power on the layout's lines"):
        loop.initial_point(np.random.default_rng(0))
