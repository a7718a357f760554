"""`crident reproduce table10 --quick`: the SISO monitoring stages and their session (Chapter 4, Table 10)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crident.cli import main
from crident.io import read_signals_csv
from crident.monitoring import Session, SessionSpec
from crident.monitoring.designs import TABLE10_STAGES
from crident.reproduce.paper import table


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("t10")
    assert main(["reproduce", "table10", "--quick", "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "table10.json").read_text())


def _periodic_first_order(u: np.ndarray, T: float, tau: float = 10.0) -> np.ndarray:
    """The exact periodic steady state of y(k+1) = a y(k) + (1 - a) u(k), a = exp(-T/tau) (ZOH of 1/(tau s + 1))."""
    a = np.exp(-T / tau)
    N = u.size
    y0 = sum(a ** (N - 1 - j) * (1 - a) * u[j] for j in range(N)) / (1 - a ** N)
    y = np.empty(N)
    y[0] = y0
    for k in range(N - 1):
        y[k + 1] = a * y[k] + (1 - a) * u[k]
    return y


def test_table10_limits_and_claims_from_the_signals(run):
    out, doc = run
    paper = table("table10_siso_monitoring")["rows"]
    claims = {c["id"]: c for c in doc["claims"]}
    for r in doc["rows"]:
        k = r["stage"]
        header, data = read_signals_csv(out / "table10" / f"stage{k}" / "signals.csv")
        u = data[:, header.index("u1")]
        y = data[:, header.index("y1")]
        lim = TABLE10_STAGES[k]
        moves = np.abs(u - np.roll(u, 1))
        assert moves.max() <= lim["max_du"] + 1e-9 and np.abs(u).max() <= lim["max_abs_u"] + 1e-9
        cf = np.abs(u).max() / np.sqrt(np.mean(u * u))
        assert cf == pytest.approx(r["u"]["CF"], rel=1e-12)
        assert r["cf_met"] == (cf <= 1.05 * paper[int(k) - 1]["u"]["CF"])
        # y is the plant's periodic steady state (an independent closed form)
        assert np.max(np.abs(y - _periodic_first_order(u, r["T"]))) <= 1e-9
        assert r["y"]["CF"] == pytest.approx(np.abs(y).max() / np.sqrt(np.mean(y * y)), rel=1e-9)
    assert claims["T1"]["holds"] is True
    assert claims["T2"]["holds"] == all(r["cf_met"] for r in doc["rows"])
    assert claims["T3"]["holds"] is None and claims["T4"]["holds"] is None
    assert claims["T4"]["seeds"] == 1  # a claim under noise states its number of draws
    assert "holds" in (out / "table10.md").read_text()


def test_table10_noise_gives_the_table_snr(run):
    _, doc = run
    r1 = doc["rows"][0]
    assert r1["snr_y_db"] == pytest.approx(-10.80, abs=1e-9)
    assert doc["session"]["noise_variance"] == pytest.approx(r1["var_y"] / 10 ** (-1.08), rel=1e-12)


def test_table10_session_toml_reruns_as_it_is(run, tmp_path):
    out, doc = run
    spec = SessionSpec.from_toml(out / doc["session"]["folder"] / "session.toml")
    assert spec.method == "etfe"  # Section 2.1: the ETFE circles of (4.1), not the case study's spectral analysis
    summ = Session(spec, tmp_path / "again").run()
    want = json.loads((out / doc["session"]["folder"] / "summary.json").read_text())
    assert [e["decision"] for e in summ["entries"]] == [e["decision"] for e in want["entries"]]
    assert json.loads(json.dumps([e["numbers"] for e in summ["entries"]])) == [e["numbers"] for e in want["entries"]]
