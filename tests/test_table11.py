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
    assert loop["stable"] == (rho < 1) == loop["ran"]
    assert _claims(doc)["S5"]["holds"] == (rho < 1)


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
])
def test_refusals(argv, pattern, tmp_path, capsys):
    import re

    code = main(["reproduce", *argv, "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and re.search(pattern, err), err
    assert not (tmp_path / "out").exists()
