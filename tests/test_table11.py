"""`crident reproduce table11 --quick`: the Jacobsen-Skogestad monitoring sessions (Chapter 4, Section 7)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.plants.named import jacobsen_skogestad

from crident.cli import main
from crident.io import read_state
from crident.monitoring import Session, SessionSpec
from crident.reproduce import table11
from crident.signals import guidelines
from crident.systems import to_discrete


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("t11")
    assert main(["reproduce", "table11", "--quick", "--seeds", "1", "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "table11.json").read_text())


def _claims(doc):
    return {c["id"]: c for c in doc["claims"]}


def test_quick_designs_from_the_guidelines(run):
    _, doc = run
    from crident.monitoring.designs import TABLE11_QUICK_TAU_H

    for r in doc["designs"]:
        k = r["stage"]
        f = guidelines.shifted_design if k == "3b" else guidelines.zippered_design
        g = f(15, TABLE11_QUICK_TAU_H[k], 2, 3, 2, T=8)
        assert (r["Ns"], r["ns"], r["D"]) == (g.Ns, g.ns, g.D)
    assert _claims(doc)["D2"]["holds"] is True


def test_claims_follow_from_the_sessions(run):
    out, doc = run
    c = _claims(doc)
    (r,) = doc["runs"]
    for path, names in table11.PATHS.items():
        summ = json.loads((out / r[path]["folder"] / "summary.json").read_text())
        for i, name in enumerate(names):
            acts = [e["decision"]["action"] for e in summ["entries"] if e["stage"] == i]
            st = next(s for s in r[path]["stages"] if s["stage"] == name)
            assert st["actions"] == acts
    s1 = [next(s for s in r["open"]["stages"] if s["stage"] == k)["actions"] for k in ("1", "2")]
    assert c["S1"]["holds"] == all(a[:-1] == ["continue"] * (len(a) - 1) and a[-1] == "redesign" for a in s1)
    # S2 from the stage-1 analysis file: the c_S status on the lowest lines
    st1 = next(s for s in r["open"]["stages"] if s["stage"] == "1")
    last = [e for e in json.loads((out / r["open"]["folder"] / "summary.json").read_text())["entries"]
            if e["stage"] == 0 and e["analysed"]][-1]
    a = json.loads((out / r["open"]["folder"] / last["folder"] / "analysis.json").read_text())
    order = np.argsort(a["lines"])[:table11.LOWEST]
    assert [a["status_S"][i] for i in order] == st1["lowest_status_S"]
    assert c["S2"]["holds"] == all(x not in ("available", "unbounded") for x in st1["lowest_status_S"])
    assert c["S4"]["holds"] is None and c["S4"]["measured"]
    assert doc["true_sigma_min"] == pytest.approx(np.linalg.svd(jacobsen_skogestad().gain(), compute_uv=False)[-1])


def test_stage3b_loop_stability_by_hand(run):
    """The closed-loop poles of the true plant and the 3b controller, formed by hand (u = C xc + D_y y); the
    session switched to 3b exactly when that loop is stable."""
    out, doc = run
    (r,) = doc["runs"]
    folder = out / r["closed"]["folder"]
    state = read_state(folder / "state.json")
    K = table11.stage3b_controller(state, SessionSpec.from_toml(folder / "session.toml"))
    P = to_discrete(jacobsen_skogestad(), table11.T)
    p = P.C.shape[0]
    By, Dy = K.B[:, p:], K.D[:, p:]  # inputs [r; y]
    A = np.block([[P.A + P.B @ Dy @ P.C, P.B @ K.C], [By @ P.C, K.A]])
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    loop = r["closed"]["loop_3b"]
    assert rho == pytest.approx(loop["max_pole"], rel=1e-9)
    # the session switches to 3b only through the gate (from the data) and with a stable simulated loop
    assert loop["ran"] == (loop["gate"]["action"] in ("pass", "detuned") and rho < 1)
    assert _claims(doc)["S5"]["holds"] == (loop["ran"] and rho < 1)
    if loop["ran"]:
        assert state["controller"] is not None and loop["uwt_scale_run"] == loop["gate"]["uwt_scale"]
        scales = [c["uwt_scale"] for c in loop["gate"]["checks"]]
        assert scales == [0.3 * table11.GATE_FACTOR ** i for i in range(len(scales))]
    # the printed tuning (no gate): the MPC on the stage-2 fit at Uwt scale 0.3, its loop formed by hand as above.
    # The model is stage 2's (its last analysed cycle's P^ on its lines), not the 3b cycles' later fits
    e2 = [e for e in state["entries"] if e["stage"] == 1 and e["analysed"]][-1]
    a2 = table11.read_analysis(folder / e2["folder"])
    P2 = np.asarray(a2["P_model"]["real"]) + 1j * np.asarray(a2["P_model"]["imag"])
    lines = np.asarray(a2["lines"])
    z = np.exp(1j * np.asarray(a2["frequencies"]) * table11.T)
    assert np.allclose(table11.stage2_model(state)(z), P2, rtol=1e-9, atol=1e-12) and lines.size
    Kp = table11.printed_3b_controller(state, SessionSpec.from_toml(folder / "session.toml"))
    By, Dy = Kp.B[:, p:], Kp.D[:, p:]
    A = np.block([[P.A + P.B @ Dy @ P.C, P.B @ Kp.C], [By @ P.C, Kp.A]])
    assert float(np.max(np.abs(np.linalg.eigvals(A)))) == pytest.approx(loop["printed"]["max_pole"], rel=1e-9)


def test_session_toml_reruns_as_it_is(run, tmp_path):
    out, doc = run
    (r,) = doc["runs"]
    folder = out / r["closed"]["folder"]
    summ = Session(SessionSpec.from_toml(folder / "session.toml"), tmp_path / "again").run()
    want = json.loads((folder / "summary.json").read_text())
    assert [e["decision"] for e in summ["entries"]] == [e["decision"] for e in want["entries"]]
    assert json.loads(json.dumps([e["numbers"] for e in summ["entries"]])) == [e["numbers"] for e in want["entries"]]
    assert (out / "table11" / "sigma_min.png").stat().st_size > 0


@pytest.mark.parametrize("argv, pattern", [
    (["table10", "--seeds", "3"], "--seeds: only fig35 takes it .*not table10"),
    (["table11", "--seeds", "0"], "--seeds: must be an integer >= 1"),
    (["table11", "--starts", "0"], "--starts"),
    (["table10", "--workers", "two"], "--workers: must be an integer >= 1, got 'two'"),
    (["table11", "--workers", "0"], "--workers: must be an integer in 1 .. 10000, got 0"),
])
def test_refusals(argv, pattern, tmp_path, capsys):
    import re

    code = main(["reproduce", *argv, "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and re.search(pattern, err), err
    assert not (tmp_path / "out").exists()


def test_sessions_run_the_thesis_estimator_and_the_stage2_mpc_at_3b(run):
    """Section 7: spectral analysis with a Hamming window at every stage (the quick mode's lags), the bound (4.39);
    stage 3b runs the stage-2 MPC, Uwt scale 0.3 of the text."""
    from crident.monitoring.designs import TABLE11_QUICK_LAGS, TABLE11_STAGES

    out, doc = run
    (r,) = doc["runs"]
    for path, names in table11.PATHS.items():
        spec = SessionSpec.from_toml(out / r[path]["folder"] / "session.toml")
        assert spec.method == "spa" and spec.form == "corrected"
        assert [spec.stage_lags(i) for i in range(len(names))] == [TABLE11_QUICK_LAGS[k] for k in names]
    assert spec.stages[-1].uwt_scale == TABLE11_STAGES["2"]["uwt_scale"] == 0.3
    assert r["closed"]["loop_3b"]["uwt_scale"] == 0.3 and r["closed"]["loop_3b"]["caption_scale"]["uwt_scale"] == 0.2
    summ = json.loads((out / r["open"]["folder"] / "summary.json").read_text())
    last = [e for e in summ["entries"] if e["analysed"]][-1]
    assert table11.read_analysis(out / r["open"]["folder"] / last["folder"])["bound"]["method"] == "spa"


def test_the_literal_bound_changes_the_radii_not_the_small_gain(run):
    """(4.39) as printed only shrinks the radius: rho(E_m H^) at the same cycle is the session's, the RS mu smaller."""
    out, doc = run
    (r,) = doc["runs"]
    st = next(s for s in r["open"]["stages"] if s["stage"] == "3a")
    summ = json.loads((out / r["open"]["folder"] / "summary.json").read_text())
    es = {e["cycle"]: e for e in summ["entries"] if e["stage"] == 2}
    assert [c["cycle"] for c in st["literal"]] == [c for c in table11.QUICK_LITERAL_CYCLES if c in es]
    for c in st["literal"]:
        n = es[c["cycle"]]["numbers"]
        assert c["max_rho"] == pytest.approx(n["max_rho"], rel=1e-12)
        assert c["max_rs_upper"] < n["max_rs_upper"]


def test_the_redesign_suggestions_are_the_sessions_and_come_from_the_fitted_gain(run):
    from crident.monitoring import suggest_redesign

    out, doc = run
    (r,) = doc["runs"]
    summ = json.loads((out / r["open"]["folder"] / "summary.json").read_text())
    for i, k in enumerate(("1", "2")):
        st = next(s for s in r["open"]["stages"] if s["stage"] == k)
        entry = [e for e in summ["entries"] if e["stage"] == i][-1]
        assert entry["decision"]["action"] == "redesign" and st["redesign"] == entry["redesign"]
        again = suggest_redesign(np.asarray(entry["redesign"]["gain"]))
        assert again.gamma == pytest.approx(entry["redesign"]["gamma"], rel=1e-12)
        assert np.allclose(again.direction, entry["redesign"]["direction"], atol=1e-12)
    assert set(_claims(doc)["R1"]["measured"][str(r["seed"])]) == {"1", "2"}  # JSON keys
