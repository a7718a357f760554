"""``crident reproduce table8`` in quick mode: cases A, B, D on the scaled nonlinear column (short periods)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crident.errors import InputError
from crident.reproduce import table8
from crident.signals.metrics import i_eval


def _read(path) -> dict[str, np.ndarray]:
    """``signals.csv`` as ``{"u": (Ns, 2), "y": (Ns, 2)}`` (header ``k,t_min,u1,u2,y1,y2``)."""
    from crident.io import read_signals_csv

    header, data = read_signals_csv(path)
    return {s: data[:, [header.index(f"{s}{j}") for j in (1, 2)]] for s in ("u", "y") if f"{s}1" in header}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[list, dict, object]:
    out = tmp_path_factory.mktemp("t8")
    s = table8.Settings.quick()
    s.cases = ("A", "B", "D")
    s.compare_pyomo = False
    s.mpc_samples = 20
    rows = table8.reproduce(out, s)
    return rows, json.loads((out / "table8.json").read_text()), out


def test_files_and_table5(run: tuple) -> None:
    rows, doc, out = run
    assert [r["case"] for r in rows] == ["A", "B", "D"]
    assert doc["table5"]["gamma_used"] == 15
    assert doc["table5"]["gain_estimate_eq_2_133"] == [[-35.18, 37.6], [-26.09, 28.55]]
    assert (out / "table8.md").read_text().startswith("# Table 8")
    for c in ("A", "B", "D"):
        assert (out / "table8" / c / "signals.csv").is_file()
        assert (out / "table8" / c / "design_vs_column.png").stat().st_size > 0
    assert (out / "table8" / "figure44.png").is_file()


def test_column_is_scaled_to_thesis_gain(run: tuple) -> None:
    _, doc, _ = run
    K = np.asarray(doc["column"]["gain"])
    s_ref = np.linalg.svd(np.asarray(doc["table5"]["gain_estimate_eq_2_133"]), compute_uv=False)[0]
    assert np.linalg.svd(K, compute_uv=False)[0] == pytest.approx(s_ref, rel=1e-6)


def test_designs_verified_against_own_predictor(run: tuple) -> None:
    rows, _, _ = run
    for r in rows[1:]:
        v = r["verification"]
        assert v["feasible"], (r["case"], v)
        assert v["max_residual"] <= 1e-6, (r["case"], v)
        # predictor recursions (NARX, D/E) hold their equations; the ARX cases B/C publish y as the ARX's
        # periodic steady state per line, an expression of u with no equation to hold
        assert v["residuals"].get("y.dynamics", 0.0) <= 1e-8
        # the design's own y holds the limits (tolerance of the verification)
        assert max(r["violations_design"].values()) <= 1e-6


def test_metrics_are_the_column_response(run: tuple) -> None:
    rows, _, out = run
    for r in rows:
        sig = _read(out / "table8" / r["case"] / "column.csv")
        y = sig["y"]
        assert r["metrics"]["y1"]["max"] == pytest.approx(float(y[:, 0].max()), abs=1e-15)
        cf = float(np.abs(y[:, 1]).max() / np.sqrt(np.mean(y[:, 1] ** 2)))
        assert r["metrics"]["y2"]["CF"] == pytest.approx(cf, rel=1e-12)
        if r["case"] != "A":
            exc = max(0.0, float(np.abs(y).max()) - table8.LIMITS["max_abs_y"])
            assert r["violations_column"]["abs_y"] == pytest.approx(exc, abs=1e-15)


def test_column_rerun_matches(run: tuple) -> None:
    """The column's third cycle under the designed u, simulated again here, is the reported response."""
    rows, _, out = run
    des = _read(out / "table8" / "B" / "signals.csv")
    colr = _read(out / "table8" / "B" / "column.csv")
    y, _ = table8.column().simulate(np.tile(des["u"], (3, 1)), 2.0)
    Ns = des["u"].shape[0]
    np.testing.assert_allclose(y[2 * Ns:], colr["y"], atol=1e-12)
    r = rows[1]
    assert r["I_eval_percent"] == pytest.approx(i_eval(colr["y"], des["y"]).tolist(), rel=1e-9)


def test_narx_vs_arx_and_mpc_reported(run: tuple) -> None:
    rows, doc, _ = run
    for r in rows[1:]:
        n = r["narx_vs_arx"]
        assert np.allclose(np.asarray(n["I_eval_arx"]) / np.asarray(n["I_eval_narx"]), n["ratio_arx_over_narx"])
        for cond in ("noise-free", "noisy"):
            assert len(r["mpc"][cond]["offset"]) == 2
    assert any(c["claim"].startswith("NARX beats ARX") for c in doc["claims"])


def test_bad_case_refused(tmp_path) -> None:
    s = table8.Settings.quick()
    s.cases = ("A", "Z")
    with pytest.raises(InputError, match="cases"):
        table8.reproduce(tmp_path, s)
