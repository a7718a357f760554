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
    s.cases = ("A", "B", "D", "F")
    s.compare_pyomo = False
    s.mpc_samples = 20
    rows = table8.reproduce(out, s)
    return rows, json.loads((out / "table8.json").read_text()), out


def test_files_and_table5(run: tuple) -> None:
    rows, doc, out = run
    assert [r["case"] for r in rows] == ["A", "B", "D", "F"]
    assert doc["table5"]["gamma_used"] == 15
    assert doc["table5"]["gain_estimate_eq_2_133"] == [[-35.18, 37.6], [-26.09, 28.55]]
    assert (out / "table8.md").read_text().startswith("# Table 8")
    for c in ("A", "B", "D", "F"):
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
        if r["case"] == "F":  # closed loop: no NARX comparison
            assert r["narx_vs_arx"] is None
            continue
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


def _snr(clean: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """SNR in dB per output, computed here: 10 log10 of the ratio of the population variances."""
    return 10.0 * np.log10(np.var(clean, axis=0) / np.var(noise, axis=0))


def test_noise_level_implied_by_the_thesis() -> None:
    """One absolute noise level (case A's Table 8 rms at A's SNR) gives the SNRs Figure 44 prints for B and C to
    0.05 dB and for F to 0.25 dB: the thesis' fixed noise source; D and E get the SNR it implies."""
    rows = table8.paper_rows()
    rms = {c: np.array([max(abs(rows[c][f"y{j}"]["max"]), abs(rows[c][f"y{j}"]["min"])) / rows[c][f"y{j}"]["CF"]
                        for j in (1, 2)]) for c in table8.CASES}
    sigma = rms["A"] / 10 ** (np.array([0.38, -0.53]) / 20)
    np.testing.assert_allclose(table8.thesis_noise_level(), sigma, rtol=1e-12)
    for c, tol in (("B", 0.05), ("C", 0.05), ("F", 0.25)):
        assert np.all(np.abs(20 * np.log10(rms[c] / sigma) - np.asarray(table8.THESIS_SNR[c])) <= tol), c
    for c in ("D", "E"):
        snr, source = table8.thesis_snr(c)
        assert source.startswith("implied")
        np.testing.assert_allclose(snr, 20 * np.log10(rms[c] / sigma), rtol=1e-12)
    assert table8.thesis_snr("B") == ([-4.34, -3.55], "printed (Figure 44)")


def test_noise_draws_seeded_by_case_and_index() -> None:
    draw = [np.random.default_rng(table8.noise_seed(0, c, i)).standard_normal(5) for c, i in
            (("B", 1), ("B", 1), ("B", 2), ("D", 1))]
    np.testing.assert_array_equal(draw[0], draw[1])
    assert not np.allclose(draw[0], draw[2]) and not np.allclose(draw[0], draw[3])
    with pytest.raises(InputError, match="case"):
        table8.noise_seed(0, "Z", 0)


def test_noisy_snr_is_the_thesis_per_case(run: tuple) -> None:
    """Every noisy draw's SNR, against the case's noise-free output, is the thesis' to 0.5 dB per output."""
    rows, doc, _ = run
    for r in rows:
        ns = r["mpc"]["noisy_seeds"]
        target = np.asarray(table8.thesis_snr(r["case"])[0])
        assert ns["snr_target_db"] == pytest.approx(target.tolist())
        assert ns["seeds"] == 3 == len(ns["per_seed"])
        for q in ns["per_seed"]:
            assert np.all(np.abs(np.asarray(q["snr_db"]) - target) <= 0.5), (r["case"], q)
    assert doc["noise"]["seeds"] == 3


def test_open_loop_noise_recomputed(run: tuple) -> None:
    """Case B's draw 1 rebuilt here (column rerun, the seeded noise): its SNR is the thesis' and the MPC test on
    it gives the reported offsets."""
    rows, _, out = run
    des = _read(out / "table8" / "B" / "signals.csv")
    col = table8.column()
    Ns = des["u"].shape[0]
    y, _ = col.simulate(np.tile(des["u"], (3, 1)), 2.0)
    v = np.random.default_rng(table8.noise_seed(0, "B", 1)).standard_normal(y.shape)
    v = v[Ns:] - v[Ns:].mean(axis=0)
    v = v / v.std(axis=0) * y[Ns:].std(axis=0) * 10 ** (-np.asarray(table8.THESIS_SNR["B"]) / 20)
    assert np.all(np.abs(_snr(y[Ns:], v) - np.asarray(table8.THESIS_SNR["B"])) <= 0.5)
    again = table8.mpc_test("B", col, np.tile(des["u"], (2, 1)), y[Ns:] + v, 20)
    q = rows[1]["mpc"]["noisy_seeds"]["per_seed"][1]
    np.testing.assert_allclose(again["offset"], q["offset"], rtol=1e-6)
    assert table8.tracks(again) == q["tracks"]


def test_closed_loop_snr_against_noise_free_loop(run: tuple) -> None:
    """Case F: the SNR is measured against the noise-free closed loop (rerun here), not the loop the noise
    disturbed."""
    rows, doc, out = run
    from crident.io import read_signals_csv

    header, data = read_signals_csv(out / "table8" / "F" / "signals.csv")
    ref = data[:, [header.index("r1"), header.index("r2")]]
    col = table8.column()
    rec = table8.run_on_column("F", col, {"r": ref}, doc["pi"]["Kc"])
    d = table8.noisy_data("F", col, rec, table8.THESIS_SNR["F"], table8.noise_seed(0, "F", 0), doc["pi"]["Kc"])
    clean = rec.cycles(table8.SKIP).y
    assert np.all(np.abs(_snr(clean, d["noise"]) - np.asarray(table8.THESIS_SNR["F"])) <= 0.5)
    assert d["snr_db"] == pytest.approx(_snr(clean, d["noise"]).tolist(), abs=1e-9)
    assert rows[-1]["mpc"]["noisy_seeds"]["per_seed"][0]["snr_db"] == pytest.approx(d["snr_db"], abs=1e-9)
    # the noise went round the loop: the measured u differs from the noise-free loop's
    assert np.abs(d["u"] - rec.cycles(table8.SKIP).u).max() > 1e-6


def test_noisy_claims_counted_from_the_draws(run: tuple) -> None:
    rows, doc, out = run
    md = (out / "table8.md").read_text()
    for r in rows:
        ns = r["mpc"]["noisy_seeds"]
        outcomes = [bool(np.all(np.isfinite(q["offset"])) and max(q["offset"]) <= table8.TRACK_OFFSET)
                    for q in ns["per_seed"]]
        assert [q["tracks"] for q in ns["per_seed"]] == outcomes
        assert ns["tracking"] == sum(outcomes)
        assert f"| {r['case']} |" in md and f"{ns['tracking']} / {ns['seeds']}" in md
        c = r["case"]
        if c in table8.THESIS_NOISY_TRACKS:
            cl = [x for x in doc["claims"] if x["claim"].startswith("noisy (SNR") and f"case {c} " in x["claim"]]
            assert len(cl) == 1
            assert cl[0]["ours"].startswith(f"tracks in {ns['tracking']} of {ns['seeds']} draws")
            agree = ns["tracking"] if table8.THESIS_NOISY_TRACKS[c] else ns["seeds"] - ns["tracking"]
            assert cl[0]["verdict"] == ("holds" if 2 * agree > ns["seeds"] else "does not hold")
    overall = [x for x in doc["claims"] if x["claim"].startswith("noisy: the zippered")]
    assert overall and overall[0]["verdict"] == "not computed"  # C is not in this run


def test_band_check_reported(run: tuple) -> None:
    """The column's response to case A's signal: the ratio to the thesis' output rms, and the column with every
    time constant scaled by c (sampled at T / c, rerun here) has the reported rms."""
    rows, doc, out = run
    b = doc["column_band"]
    np.testing.assert_allclose(b["ratio_to_thesis"], np.asarray(b["rms_y"]) / np.asarray(b["thesis_rms_y"]))
    assert b["time_constants_min"][0] > 10 * b["time_constants_min"][1]
    a = _read(out / "table8" / "A" / "signals.csv")
    col = table8.column()
    sc = b["scalings"][1]
    assert sc["time_constants_min"][1] == pytest.approx(5.0)
    y, _ = col.simulate(np.tile(a["u"], (3, 1)), 2.0 / sc["c"])
    Ns = a["u"].shape[0]
    np.testing.assert_allclose(np.sqrt(np.mean(y[Ns:] ** 2, axis=0)), sc["rms_y"], rtol=1e-9)
    assert "## The column's response in the band" in (out / "table8.md").read_text()


def test_noise_seeds_refused(tmp_path) -> None:
    s = table8.Settings.quick()
    s.noise_seeds = 0
    with pytest.raises(InputError, match="noise_seeds"):
        table8.reproduce(tmp_path, s)
