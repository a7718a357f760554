"""The monitoring session (issue 20): the spec, the halt rule, one cycle's analysis, user data, state and resume."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from monitoring_specs import JS, JS_SPA, SISO

from crident.errors import InputError
from crident.io import read_state
from crident.monitoring import STATE_FILE, Session, SessionSpec, decide
from crident.record import ExperimentRecord


def _spec(text: str = SISO, **session: object) -> SessionSpec:
    doc = tomllib.loads(text)
    doc["session"].update(session)
    return SessionSpec.from_dict(doc)


# ---------------------------------------------------------------------------------------------------- the spec
def test_spec_round_trips_through_toml(tmp_path: Path) -> None:
    for text in (SISO, JS):
        spec = _spec(text)
        path = spec.write_toml(tmp_path / "s.toml")
        again = SessionSpec.from_toml(path)
        assert again.to_dict() == spec.to_dict()
        assert again.to_toml() == spec.to_toml()


def test_an_array_design_is_written_as_its_cycle_exactly(tmp_path: Path) -> None:
    spec = _spec()
    x = np.random.default_rng(0).standard_normal((16, 1))
    spec.stages[0].design = x
    again = SessionSpec.from_toml(spec.write_toml(tmp_path / "s.toml"))
    assert np.array_equal(np.asarray(again.stages[0].design["cycle"]), x)  # repr-exact floats


def _edit(path: str, value: object, text: str = SISO) -> dict:
    doc = tomllib.loads(text)
    node: object = doc
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]  # type: ignore[index]
    if value is _DELETE:
        del node[keys[-1]]  # type: ignore[union-attr]
    else:
        node[keys[-1]] = value  # type: ignore[index]
    return doc


_DELETE = object()
BAD = [
    ("session.T", -1.0, r"session\.T must be > 0"),
    ("session.T", _DELETE, r"session\.T: the sampling time"),
    ("session.seed", 1.5, r"session\.seed must be an integer"),
    ("session.colour", 1, r"session\.colour: unknown key"),
    ("plant.name", "nope", r"plant\.name must be one of"),
    ("plant.noise_variance", -0.1, r"plant\.noise_variance must be >= 0"),
    ("plant.source", "file", r"plant\.source must be one of"),
    ("controller.MH", 30, r"controller\.MH must be an integer in 1\.\.20"),
    ("controller.Uwt", [0.1, float("nan")], r"controller\.Uwt"),
    ("weight.kind", "4.7", r"weight\.kind must be one of"),
    ("weight.Mp", 0, r"weight\.Mp must be > 0"),
    ("fit.order", [1, 1], r"fit\.order must be a list of 3 integers"),
    ("fit.kind", "narx", r"fit\.kind must be one of"),
    ("stages.0.max_cycles", 0, r"stages\[0\]\.max_cycles must be an integer >= 1"),
    ("stages.0.skip_cycles", 4, r"stages\[0\]\.skip_cycles must be an integer in 0\.\.3"),
    ("stages.1.kind", "half", r"stages\[1\]\.kind must be one of"),
    ("stages.0.uwt_scale", 0.0, r"stages\[0\]\.uwt_scale must be > 0"),
    ("stages.0.signal.Ns", 1.5, r"stages\[0\]\.signal\.Ns"),
    ("stages.0.signal", _DELETE, r"stages\[0\]: give exactly one design"),
    ("stages.0.cycle", [[1.0], [2.0]], r"stages\[0\]: give exactly one design"),
    ("stages.0.name", "a/b", r"stages\[0\]\.name"),
    ("stages.1.name", "s1", r"stages: stage names must differ"),
]


@pytest.mark.parametrize("path, value, pattern", BAD,
                         ids=[f"{b[0]}={'<deleted>' if b[1] is _DELETE else repr(b[1])}" for b in BAD])
def test_every_field_is_checked_and_named(path: str, value: object, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        SessionSpec.from_dict(_edit(path, value))


def test_estimator_and_policy_fields_are_checked() -> None:
    doc = tomllib.loads(SISO)
    for table, key, value, pattern in (("estimator", "level", 1.5, r"estimator\.level must be in \(0, 1\)"),
                                       ("estimator", "method", "arx", r"estimator\.method must be one of"),
                                       ("estimator", "method", "spa", r"stages\[0\]\.lags: estimator\.method = "
                                        "'spa' needs a lag window width"),
                                       ("estimator", "lags", 0, r"estimator\.lags must be None or an integer >= 1"),
                                       ("policy", "share", 0.0, r"policy\.share must be in \(0, 1\]")):
        d = dict(doc, **{table: {key: value}})
        with pytest.raises(InputError, match=pattern):
            SessionSpec.from_dict(d)


def test_a_missing_or_broken_spec_file_names_its_path(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        SessionSpec.from_toml(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("[session\n")
    with pytest.raises(InputError, match=r"bad\.toml: not valid TOML"):
        SessionSpec.from_toml(tmp_path / "bad.toml")


# ---------------------------------------------------------------------------------------------- the halt rule
def _analysis(n: int = 4, **change: object) -> dict:
    a = {"lines": np.arange(1, n + 1), "band": np.arange(1, n + 1), "rho": np.full(n, 0.5),
         "rs_upper": np.full(n, 0.5), "c_S": np.full(n, 2.0), "status_S": np.array(["available"] * n),
         "sigma_S": np.full(n, 1.0), "c_H": np.full(n, 2.0), "status_H": np.array(["available"] * n),
         "sigma_H": np.full(n, 1.0)}
    a.update(change)
    return a


def test_every_criterion_met_halts() -> None:
    d = decide(_analysis(), cycle=2, max_cycles=5, next_kind="open")
    assert (d.action, d.met, d.failed) == ("halt", True, {})


@pytest.mark.parametrize("change, criterion, lines", [
    ({"rho": np.array([0.5, 1.0, 0.5, 0.5])}, "small_gain", [2]),
    ({"rs_upper": np.array([0.5, 0.5, 0.5, np.nan])}, "robust_stability", [4]),
    ({"sigma_S": np.array([1.0, 2.5, 1.0, 3.0])}, "S_bound", [2, 4]),
    ({"sigma_H": np.array([3.0, 1.0, 1.0, 1.0])}, "H_bound", [1]),
    ({"status_S": np.array(["unavailable", "available", "available", "available"]),
      "c_S": np.array([np.nan, 2, 2, 2])}, "c_S_available", [1]),
    ({"band": np.arange(1, 6)}, "c_S_available", [5]),  # a band line that was not analysed
])
def test_a_failed_criterion_names_its_lines(change: dict, criterion: str, lines: list[int]) -> None:
    d = decide(_analysis(**change), cycle=2, max_cycles=5, next_kind=None)
    assert d.action == "continue" and not d.met
    assert d.failed[criterion] == lines


def test_the_share_of_lines_with_c_S_and_what_is_not_judged() -> None:
    st = np.array(["unavailable", "available", "unbounded", "available"])
    a = _analysis(status_S=st, c_S=np.array([np.nan, 2.0, np.inf, 2.0]), sigma_S=np.array([9.0, 1.0, 9.0, 1.0]))
    assert decide(a, cycle=1, max_cycles=3, next_kind=None, share=0.75).met  # 3 of 4, sigma only where finite
    assert decide(a, cycle=1, max_cycles=3, next_kind=None, share=0.8).failed == {"c_S_available": [1]}
    # H is judged only where c_H is finite: an unavailable c_H with a large sigma(H) does not fail
    b = _analysis(status_H=np.array(["unavailable"] * 4), c_H=np.full(4, np.nan), sigma_H=np.full(4, 9.0))
    assert decide(b, cycle=1, max_cycles=3, next_kind=None).met


def test_at_the_stage_end_the_session_moves_on() -> None:
    bad = _analysis(rho=np.full(4, 2.0))
    assert decide(bad, cycle=3, max_cycles=3, next_kind="open").action == "redesign"
    assert decide(bad, cycle=3, max_cycles=3, next_kind="closed").action == "switch"
    last = decide(bad, cycle=3, max_cycles=3, next_kind=None)
    assert (last.action, last.met) == ("halt", False) and last.failed["small_gain"] == [1, 2, 3, 4]
    assert decide(None, cycle=1, max_cycles=3, next_kind=None).failed == {"data": []}
    with pytest.raises(InputError, match="cycle must be an integer in 1..3"):
        decide(bad, cycle=4, max_cycles=3, next_kind=None)


# ------------------------------------------------------------------------------------------- one cycle's analysis
def test_the_analysis_agrees_with_independent_computations(tmp_path: Path) -> None:
    from crident.robust import etfe_bounds
    from crident.systems import sensitivities

    s = Session(_spec(JS), tmp_path / "out")
    s.run(cycles=3)
    a = s.last_analysis
    assert a is not None
    rec = s.stage_record(0)  # the stage's three cycles as written
    assert rec.period == 40 and rec.u.shape == (120, 2) and set(rec.extras) >= {"y_clean", "noise"}
    assert np.array_equal(rec.y, rec.extra("y_clean") + rec.extra("noise"))
    assert rec.provenance == {"source": "monitoring session", "session": s.spec.name, "stage": s.spec.stages[0].name,
                              "kind": s.spec.stages[0].kind, "cycles": [1, 2, 3]}
    b = etfe_bounds(rec.u, rec.y, 40, 8.0, skip_cycles=1, layout=s._design_object(0).layout)
    assert np.array_equal(b.radius, a.bound.radius, equal_nan=True)
    # S^ and H^ of the model loop from the closed-loop state space (not the per-line inverse of the analysis)
    sens = sensitivities(a.model, a.controller, lines=(a.lines, 40))
    assert np.allclose(sens.S, a.S_model, atol=1e-10) and np.allclose(sens.H, a.H_model, atol=1e-10)
    assert np.allclose(np.linalg.svd(sens.S, compute_uv=False)[:, 0], a.sigma_S, atol=1e-10)
    # the small gain from the definition, rho((P~ - P^) P^-1 H^)
    P = a.full_bound.estimate.response
    Em = (P - a.P_model) @ np.linalg.inv(a.P_model)
    rho = np.abs(np.linalg.eigvals(Em @ sens.H)).max(axis=1)
    assert np.allclose(rho, a.rho, rtol=1e-9)
    # every line's reported c_S is certified: mu at c is at most 1
    lb = a.loopshaping
    ok = lb.status["S"] == "available"
    assert np.all(lb.mu_at_c["S"][ok] <= 1.0 + 1e-9)
    saved = json.loads((tmp_path / "out" / "z1-c03" / "analysis.json").read_text())
    assert saved["lines"] == a.lines.tolist() and np.allclose(saved["rho"], a.rho)


def test_plots_are_written_per_analysed_cycle(tmp_path: Path) -> None:
    s = Session(_spec(SISO, plots=True), tmp_path / "out")
    s.run(cycles=3)
    folder = tmp_path / "out" / "s1-c03"
    for name in ("loopshaping.png", "etfe.png", "robustness.png"):
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "out" / "s1-c02" / "etfe.png").exists()  # not analysed: one kept cycle


# ------------------------------------------------------------------------------------------------- user data
def _cycles(out: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    from crident.io import read_signals_csv

    got = []
    for e in read_state(out / STATE_FILE)["entries"]:
        names, data = read_signals_csv(out / e["folder"] / "cycle.csv")
        u = data[:, [i for i, n in enumerate(names) if n.startswith("u")]]
        y = data[:, [i for i, n in enumerate(names) if n.startswith("y") and not n.startswith("y_")]]
        got.append((u, y))
    return got


@pytest.mark.parametrize("text", [SISO, JS, JS_SPA], ids=["siso", "jacobsen-skogestad", "jacobsen-skogestad-spa"])
def test_feeding_the_simulated_cycles_gives_the_same_analysis(text: str, tmp_path: Path) -> None:
    sim = Session(_spec(text), tmp_path / "sim")
    sim.run()
    doc = tomllib.loads(text)
    doc["plant"] = {"source": "user"}
    user = Session(SessionSpec.from_dict(doc), tmp_path / "user")
    for u, y in _cycles(tmp_path / "sim"):
        user.feed(u, y, T=float(doc["session"]["T"]))
    a, b = read_state(tmp_path / "sim" / STATE_FILE)["entries"], read_state(tmp_path / "user" / STATE_FILE)["entries"]
    assert [e["decision"] for e in a] == [e["decision"] for e in b]
    for ea, eb in zip(a, b, strict=True):
        if not ea["analysed"]:
            continue
        ja = json.loads((tmp_path / "sim" / ea["folder"] / "analysis.json").read_text())
        jb = json.loads((tmp_path / "user" / eb["folder"] / "analysis.json").read_text())
        for key in ("rho", "rs_upper", "sigma_S", "sigma_H", "c_S", "c_H"):
            x = np.array(ja[key], dtype=float)
            z = np.array(jb[key], dtype=float)
            assert np.allclose(x, z, rtol=1e-12, atol=1e-12, equal_nan=True), key
        assert ja["status_S"] == jb["status_S"]
    assert user.finished


def test_a_bad_user_cycle_is_refused_naming_the_cycle(tmp_path: Path) -> None:
    doc = tomllib.loads(SISO)
    doc["plant"] = {"source": "user"}
    s = Session(SessionSpec.from_dict(doc), tmp_path / "user")
    u = np.asarray(s.state["design"])
    y = 0.5 * u
    s.feed(u, y)
    with pytest.raises(InputError, match=r"s1 cycle 2: u_cycle has 31 samples; one cycle of the stage is Ns = 32"):
        s.feed(u[:-1], y[:-1])
    bad = y.copy()
    bad[3, 0] = np.nan
    with pytest.raises(InputError, match=r"s1 cycle 2: y_cycle.*(finite|NaN|nan)"):
        s.feed(u, bad)
    with pytest.raises(InputError, match=r"s1 cycle 2: the data's sampling time T = 2.0 min differs"):
        s.feed(u, y, T=2.0)
    with pytest.raises(InputError, match=r"s1 cycle 2: the record's period is 16 samples; the stage's period is 32"):
        s.feed(ExperimentRecord(u, y, 1.0, period=16))
    with pytest.raises(InputError, match=r"s1 cycle 2: y_cycle has 2 channel"):
        s.feed(u, np.hstack([y, y]))
    assert len(s.entries) == 1  # nothing refused was taken
    s.feed(ExperimentRecord(u, y, 1.0, period=32))
    assert [e["cycle"] for e in s.entries] == [1, 2]
    with pytest.raises(InputError, match="Session.feed"):
        s.step()


# ---------------------------------------------------------------------------------------------- state and resume
def test_a_truncated_or_corrupted_state_is_refused_with_its_path(tmp_path: Path) -> None:
    out = tmp_path / "out"
    Session(_spec(), out).run(cycles=3)
    path = out / STATE_FILE
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(InputError, match=rf"{path}: truncated or corrupted"):
        Session.resume(out)
    path.write_text(text.replace('"cycle":3', '"cycle":2').replace('"cycle": 3', '"cycle": 2'))
    with pytest.raises(InputError, match=rf"{path}: corrupted"):
        Session.resume(out)
    path.write_text(text)
    assert Session.resume(out).cycle_index == 3


def test_a_changed_spec_is_refused_naming_what_changed_unless_forced(tmp_path: Path) -> None:
    out = tmp_path / "out"
    Session(_spec(), out).run(cycles=2)
    doc = tomllib.loads(SISO)
    doc["stages"][0]["max_cycles"] = 5
    doc["weight"]["Mp"] = 3.0
    changed = SessionSpec.from_dict(doc)
    with pytest.raises(InputError, match=r"stages\[0\]\.max_cycles, weight\.Mp; pass force=True"):
        Session.resume(out, changed)
    s = Session.resume(out, changed, force=True)
    s.run()
    assert [e["cycle"] for e in s.entries if e["stage"] == 0] == [1, 2, 3, 4, 5]
    assert read_state(out / STATE_FILE)["spec"]["weight"]["Mp"] == 3.0
    with pytest.raises(InputError, match="holds a session already"):
        Session(_spec(), out)
    with pytest.raises(InputError, match="holds no session to resume"):
        Session.resume(tmp_path / "empty")


# ------------------------------------------------------------------------------------------ the closed-loop stage
class _Reference:
    """A closed-loop stage's design object: the reference cycle and a fixed controller."""

    kind = "closed"

    def __init__(self, Ns: int, controller: object) -> None:
        self.T = 1.0
        self.controller = controller
        self._r = 0.2 * np.sin(2 * np.pi * np.arange(Ns) / Ns)[:, None]

    def cycle(self, stage_index: int) -> np.ndarray:
        return self._r


def test_the_switch_checks_the_next_loop_and_an_unstable_one_halts(tmp_path: Path) -> None:
    from crident.plants.named import siso_table10

    from crident.systems import interconnect, to_discrete

    spec = _spec()
    s = Session(spec, tmp_path / "a")
    s.run()
    sw = [e for e in s.entries if e["decision"]["action"] == "switch"]
    assert len(sw) == 1 and sw[0]["next_loop"]["stable"] is True
    cl = interconnect(to_discrete(siso_table10(), 1.0), s.controller)  # the loop the closed-loop stage ran
    assert sw[0]["next_loop"]["spectral_radius"] == pytest.approx(cl.spectral_radius, rel=1e-12)
    assert sw[0]["next_loop"]["gate"]["action"] == "pass"  # the printed tuning passes the safety gate
    # positive feedback of gain 5 around 1/(10 s + 1): the loop is unstable.  The safety gate refuses it from the
    # data (the fitted model's loop is unstable: nominal), before the simulated plant is asked
    bad = _spec()
    bad.stages[1].design = _Reference(32, np.array([[-5.0]]))
    t = Session(bad, tmp_path / "b")
    t.run()
    last = t.entries[-1]
    assert (last["stage"], last["decision"]["action"], last["decision"]["met"]) == (0, "halt", False)
    gate = last["next_loop"]["gate"]
    assert "closed_loop_gate" in last["decision"]["failed"] and gate["action"] == "refused"
    assert gate["checks"][0]["nominal_stable"] is False and len(gate["checks"]) == 1  # a fixed controller: no detuning
    # with the gate off, the simulated plant's loop is judged: unstable, the session halts instead of switching
    bad.gate = "off"
    t = Session(bad, tmp_path / "c")
    t.run()
    last = t.entries[-1]
    assert (last["stage"], last["decision"]["action"], last["decision"]["met"]) == (0, "halt", False)
    assert "closed_loop" in last["decision"]["failed"] and last["next_loop"]["stable"] is False
    d = decide(_analysis(rho=np.full(4, 2.0)), cycle=3, max_cycles=3, next_kind="closed", next_stable=False)
    assert (d.action, d.met, d.failed["closed_loop"]) == ("halt", False, []) and "small_gain" in d.failed


def test_a_failed_fit_is_recorded_as_a_failed_analysis_never_as_a_result(tmp_path: Path) -> None:
    doc = tomllib.loads(SISO)
    doc["plant"]["noise_variance"] = 0.0  # noise-free data of a first-order plant: ARX [2 2 1] is rank deficient
    doc["fit"]["order"] = [2, 2, 1]
    s = Session(SessionSpec.from_dict(doc), tmp_path / "out")
    s.run()
    e3, e4 = s.entries[2], s.entries[3]
    assert not e3["analysed"] and e3["error"].startswith("solve failed: ARX fit")
    assert e3["decision"]["failed"] == {"analysis": []} and e3["decision"]["action"] == "continue"
    assert not (tmp_path / "out" / "s1-c03" / "analysis.json").exists()
    # no fitted model to design the closed-loop stage's controller on: the session halts there
    assert (e4["decision"]["action"], e4["decision"]["met"]) == ("halt", False)
    assert e4["next_loop"]["reason"] == "no fitted model to design the controller on"


class _Recipe:
    """A recipe's design: a flat multisine whose amplitude is set from the last fitted gain when the stage starts."""

    def __init__(self, Ns: int, ns: int) -> None:
        from crident.signals.layouts import flat

        self.layout = flat(Ns, 1.0, ns)
        self.T = 1.0
        self.seen: list[dict] = []

    def prepare(self, context: dict) -> None:
        self.seen.append(context)

    def cycle(self, stage_index: int) -> np.ndarray:
        gain = self.seen[-1]["gain"] if self.seen and self.seen[-1]["gain"] is not None else np.ones((1, 1))
        return self.layout.synthesize() / float(abs(gain[0, 0]))


def test_a_registered_recipe_round_trips_and_is_prepared_with_the_fitted_gain(tmp_path: Path) -> None:
    from crident.monitoring import DESIGN_RECIPES, register_design

    made: list[_Recipe] = []

    def factory(Ns: int, ns: int) -> _Recipe:
        made.append(_Recipe(Ns, ns))
        return made[-1]

    register_design("test-flat", factory)
    try:
        doc = tomllib.loads(SISO)
        doc["stages"][1] = {"name": "s2", "max_cycles": 3, "recipe": "test-flat", "params": {"Ns": 32, "ns": 4}}
        spec = SessionSpec.from_dict(doc)
        again = SessionSpec.from_toml(spec.write_toml(tmp_path / "s.toml"))
        assert again.to_dict() == spec.to_dict() and again.stages[1].design["params"] == {"Ns": 32, "ns": 4}
        s = Session(again, tmp_path / "out")
        s.run(cycles=4)  # stage 1 ends: redesign; stage 2 is prepared with stage 1's last fit
        assert s.stage_index == 1 and len(made) == 1
        ctx = made[0].seen[-1]
        assert ctx["stage"] == 1 and ctx["analysis"] is not None
        g = ctx["gain"]
        assert g.shape == (1, 1) and np.isclose(g[0, 0], ctx["model"].gain()[0, 0], rtol=1e-9)
        assert np.array_equal(np.asarray(s.state["design"]), made[0].cycle(1))
    finally:
        DESIGN_RECIPES.pop("test-flat", None)
    with pytest.raises(InputError, match=r"stages\[1\]\.recipe: unknown recipe 'test-flat'"):
        SessionSpec.from_dict(doc).stage_design(1)


def test_object_designs_are_written_with_layout_and_controller_and_rerun_the_same(tmp_path: Path) -> None:
    """A session whose stages are design objects writes a spec that reruns it as it is (the reproductions'
    ``session.toml``): the cycle exactly, the layout the ETFE reads, the closed-loop stage's controller."""
    spec = _spec()
    first = _Recipe(32, 5)
    first.prepare = lambda context: None  # type: ignore[method-assign]
    spec.stages[0].design = first
    spec.stages[1].design = _Reference(32, np.array([[0.5]]))  # an error feedback u = 0.5 (r - y)
    a = Session(spec, tmp_path / "a")
    a.run()
    again = SessionSpec.from_toml(spec.write_toml(tmp_path / "s.toml"))
    written = again.stages[0].design["layout"]
    assert written["lines"] == first.layout.to_dict()["lines"]  # every line; meta entries without a value dropped
    assert written["meta"] == {k: v for k, v in first.layout.to_dict()["meta"].items() if v is not None}
    assert again.stages[1].design["controller"]["D"] == [[0.5]]
    b = Session(again, tmp_path / "b")
    b.run()
    ea, eb = read_state(tmp_path / "a" / STATE_FILE)["entries"], read_state(tmp_path / "b" / STATE_FILE)["entries"]
    assert ea == eb and any(e["kind"] == "closed" and e["analysed"] for e in ea)
    for e in ea:
        if e["analysed"]:
            assert (tmp_path / "a" / e["folder"] / "analysis.json").read_bytes() == \
                (tmp_path / "b" / e["folder"] / "analysis.json").read_bytes()
    with pytest.raises(InputError, match=r"stages\[0\]\.layout: only a design given as cycle"):
        SessionSpec.from_dict(_edit("stages.0.layout", {"Ns": 4}))
    with pytest.raises(InputError, match=r"stages\[1\]\.controller\.D must be 1 x 1 finite numbers"):
        doc = tomllib.loads(again.to_toml())
        doc["stages"][1]["controller"]["D"] = [[float("nan")]]
        SessionSpec.from_dict(doc)


def test_the_summary_lists_every_stage_and_decision(tmp_path: Path) -> None:
    s = Session(_spec(), tmp_path / "out")
    summ = s.run()
    doc = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert doc["status"] == "finished" and doc["cycles"] == len(s.entries) == sum(st["cycles"] for st in doc["stages"])
    assert [st["final"] for st in doc["stages"]] == ["switch", "halt"] == [st["final"] for st in summ["stages"]]
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "## s1 (open loop, 4 of at most 4 cycles)" in md and "## s2 (closed loop, 3 of at most 3 cycles)" in md
    for e in s.entries:
        assert f"| {e['folder']} |" in md
        row = next(d for st in doc["stages"] for d in st["decisions"]
                   if st["name"] == e["stage_name"] and d["cycle"] == e["cycle"])
        assert row["action"] == e["decision"]["action"] and row["failed"] == e["decision"]["failed"]


def test_a_spec_built_in_python_is_checked_like_one_read_from_toml() -> None:
    from crident.monitoring import ControllerSpec, PlantSpec, StageSpec

    good = dict(name="py", T=1.0, plant=PlantSpec("simulate", "siso_table10", 0.01))
    x = np.ones((8, 1))
    spec = SessionSpec(stages=[StageSpec("a", design=x)], **good)
    assert spec.stages[0].max_cycles == 3 and spec.stages[0].design is x
    with pytest.raises(InputError, match=r"stages\[0\]\.max_cycles must be an integer >= 1"):
        SessionSpec(stages=[StageSpec("a", max_cycles=0, design=x)], **good)
    with pytest.raises(InputError, match=r"stages\[1\]\.design: a stage needs a design"):
        SessionSpec(stages=[StageSpec("a", design=x), StageSpec("b")], **good)
    with pytest.raises(InputError, match=r"stages\[0\]\.design must contain only finite values"):
        SessionSpec(stages=[StageSpec("a", design=np.full((4, 1), np.nan))], **good)
    with pytest.raises(InputError, match=r"controller\.MH must be an integer in 1\.\.5"):
        SessionSpec(stages=[StageSpec("a", design=x)], controller=ControllerSpec(PH=5, MH=6), **good)
    with pytest.raises(InputError, match=r"plant\.name must be one of"):
        SessionSpec(stages=[StageSpec("a", design=x)], name="py", T=1.0, plant=PlantSpec("simulate", "x", 0.0))


# ------------------------------------------------------------------------------------- the spectral-analysis bound
def test_spa_sessions_bound_is_spa_bounds_on_the_design_lines_with_the_stage_lags(tmp_path: Path) -> None:
    from crident.frequency import spa
    from crident.robust import spa_bounds

    spec = _spec(JS_SPA)
    assert (spec.stage_lags(0), spec.stage_lags(1)) == (12, 16)  # the stage's own, then the session's default
    s = Session(spec, tmp_path / "out")
    s.run(cycles=3)
    a = s.last_analysis
    assert a is not None and a.bound.method == "spa"
    rec = s.stage_record(0)
    lay = s._design_object(0).layout
    band = np.union1d(lay.excited_indices(0), lay.excited_indices(1))  # every line the zippered design excites
    assert np.array_equal(a.band, band)
    b = spa_bounds(rec.u, rec.y, 40, 12, 8.0, skip_cycles=1, lines=band)
    assert np.allclose(b.radius, a.bound.radius, rtol=1e-12, atol=0) and np.all(np.isfinite(b.radius))
    # the smoothing estimates every element on every line: no interpolation, the analysis on the whole band
    assert np.array_equal(a.lines, band) and np.array_equal(a.full_bound.radius, a.bound.radius)
    # (4.40) by hand: the mean of the per-cycle estimates of the kept cycles 2 and 3
    per = [spa(rec.u[k * 40:(k + 1) * 40], rec.y[k * 40:(k + 1) * 40], 40, 12, 8.0, lines=band).response
           for k in (1, 2)]
    assert np.allclose(a.bound.estimate.response, (per[0] + per[1]) / 2, rtol=1e-12, atol=1e-15)
    s.run()
    z2 = [e for e in s.entries if e["stage"] == 1 and e["analysed"]]
    assert z2 and json.loads((tmp_path / "out" / z2[-1]["folder"] / "analysis.json").read_text())["bound"][
        "method"] == "spa"


def test_a_lag_window_as_long_as_the_cycle_is_refused_naming_the_stage(tmp_path: Path) -> None:
    doc = tomllib.loads(JS_SPA)
    doc["stages"][0]["lags"] = 40
    with pytest.raises(InputError, match=r"stages\[0\]\.lags: the lag window \(40\) must be shorter than one cycle"):
        Session(SessionSpec.from_dict(doc), tmp_path / "out")
    doc["stages"][0]["lags"] = 1.5
    with pytest.raises(InputError, match=r"stages\[0\]\.lags must be None or an integer >= 1"):
        SessionSpec.from_dict(doc)


def test_a_changed_lag_window_is_a_changed_spec(tmp_path: Path) -> None:
    Session(_spec(JS_SPA), tmp_path / "out").run(cycles=2)
    doc = tomllib.loads(JS_SPA)
    doc["stages"][0]["lags"] = 10
    with pytest.raises(InputError, match=r"stages\[0\]\.lags"):
        Session.resume(tmp_path / "out", SessionSpec.from_dict(doc))


# ----------------------------------------------------------------------------------- the redesign from the fit
def _gamma_by_hand(K: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The low-gain direction (numpy's last right singular vector, first entry negative) and the (2.76) range
    along it: gamma_j = sqrt(|K_j1| |K_j2|) / |(K d~)_j|, d~ = sqrt(2) v."""
    v = np.linalg.svd(K)[2][-1]
    v = -v if v[0] > 0 else v
    g = np.sqrt(np.abs(K[:, 0]) * np.abs(K[:, 1])) / np.abs(K @ (np.sqrt(2) * v))
    return v, float(g.min()), float(g.max())


def test_suggest_redesign_from_a_known_gain() -> None:
    from crident.plants.named import jacobsen_skogestad

    from crident.monitoring import suggest_redesign

    # Model0 (2.46) and its printed range (2.78) [56.68, 88.60]
    r = suggest_redesign([[87.8, -86.4], [108.2, -109.6]])
    assert [round(x, 2) for x in r.gamma_range] == [56.68, 88.6] and r.gamma == pytest.approx((56.6777 + 88.6016) / 2,
                                                                                             abs=1e-3)
    plant = jacobsen_skogestad()
    K = np.asarray(plant.gain(), dtype=float)
    r = suggest_redesign(K, model=plant, T=8.0)
    v, lo, hi = _gamma_by_hand(K)
    assert np.allclose(r.direction, v, atol=1e-12) and r.gamma_range == pytest.approx((lo, hi), rel=1e-12)
    assert r.gamma == pytest.approx((lo + hi) / 2, rel=1e-12)
    assert np.allclose(r.singular_values, np.linalg.svd(K, compute_uv=False), rtol=1e-12)
    assert r.condition == pytest.approx(r.singular_values[0] / r.singular_values[1], rel=1e-12)
    assert r.tau_slowest == pytest.approx(194.0, rel=1e-9)  # the column's slow time constant, 194 min
    with pytest.raises(InputError, match="gain"):
        suggest_redesign([[1.0, np.nan], [0.0, 1.0]])


def test_the_session_records_the_suggested_redesign_from_its_fitted_gain(tmp_path: Path) -> None:
    from crident.monitoring.analysis import steady_state_gain
    from crident.systems import to_discrete

    s = Session(_spec(JS), tmp_path / "out")
    s.run(cycles=3)  # stage z1 ends: redesign
    e = s.entries[-1]
    assert e["decision"]["action"] == "redesign"
    K = steady_state_gain(to_discrete(s.last_analysis.model, 8.0))
    r = e["redesign"]
    assert np.allclose(r["gain"], K, rtol=1e-12)
    v, lo, hi = _gamma_by_hand(K)
    assert np.allclose(r["direction"], v, atol=1e-12) and r["gamma_range"] == pytest.approx([lo, hi], rel=1e-12)
    assert r["gamma"] == pytest.approx((lo + hi) / 2, rel=1e-12)
    assert "Redesign suggested by the fitted gain" in (tmp_path / "out" / "summary.md").read_text()
    assert json.loads((tmp_path / "out" / e["folder"] / "decision.json").read_text())["redesign"] == r
