"""``crident reproduce fig35`` in quick mode: files, numbers recomputable from the CSV, noise-free tracking.

Quick mode designs no signal (each Table 2 case is its layout at a seeded start point) and runs 3 noise seeds;
the full run's numbers are in the report, not asserted here.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from crident.plants import model0

from crident.cli import main
from crident.control import pi_controller, simulate_loop
from crident.estimation import run_experiment
from crident.reproduce import fig35

SEEDS = 3


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fig35")
    assert main(["reproduce", "fig35", "--out", str(out), "--quick", "--seeds", str(SEEDS), "--no-progress"]) == 0
    return out


def _rows(out: Path) -> list[dict]:
    with (out / "fig35" / "metrics.csv").open() as fh:
        raw = list(csv.DictReader(fh))
    ints = ("seed", "rank")
    bools = ("gain_singular", "stable", "success")
    rows = []
    for r in raw:
        d: dict = {}
        for k, v in r.items():
            if k in ints:
                d[k] = int(v)
            elif k in bools:
                d[k] = v == "1"
            elif k in ("case", "condition", "note"):
                d[k] = v
            else:
                d[k] = float(v)
        rows.append(d)
    return rows


def test_files_written(run: Path) -> None:
    for name in ("fig35.json", "fig35.md", "manifest.json", "fig35/metrics.csv", "fig35/fig34_noise_free.png",
                 *(f"fig35/{c}.png" for c in fig35.OPEN_LOOP)):
        assert (run / name).is_file(), name
    assert (run / "fig35" / "case1.png").stat().st_size > 5000
    doc = json.loads((run / "fig35.json").read_text())
    assert doc["seeds"] == list(range(SEEDS)) and doc["quick"] is True
    assert doc["definitions"]["setpoint"] == list(fig35.SETPOINT)
    md = (run / "fig35.md").read_text()
    assert "The thesis' claim" in md and "indicative only" in md  # fewer than 50 seeds
    if "table3" in doc["cases"]:
        assert (run / "fig35" / "table3.png").is_file()
        assert "figure36_holds" in doc["claim"]
    else:
        assert any("Table 3 case is left out" in n for n in doc["notes"])
        assert "Table 3 case is left out" in md


def test_every_number_recomputable_from_the_csv(run: Path) -> None:
    doc = json.loads((run / "fig35.json").read_text())
    rows = _rows(run)
    assert len(rows) == len(doc["cases"]) * (1 + SEEDS)
    again = fig35.summarize(rows)
    assert again.keys() == doc["summary"].keys()
    for key, v in doc["summary"].items():
        for k, x in v.items():
            y = again[key][k]
            if isinstance(x, float):
                assert y == pytest.approx(x, rel=1e-12, abs=0.0), (key, k)
            else:
                assert x == y, (key, k)
    # the success rule, recomputed from the columns by hand
    for r in rows:
        ok = (not r["gain_singular"]) and r["stable"] and max(r["offset_y1"], r["offset_y2"]) <= fig35.OFFSET_TOL
        assert r["success"] == ok
        if not r["stable"]:
            assert math.isinf(r["iae_y1"]) or math.isnan(r["iae_y1"])
    for key, v in doc["summary"].items():
        case, cond = key.split("/")
        sel = [r for r in rows if r["case"] == case and r["condition"] == cond]
        assert v["success_fraction"] == sum(r["success"] for r in sel) / len(sel)
        assert v["successes"] == sum(r["success"] for r in sel) and v["n"] == len(sel)
    # the claim's verdict follows from the fractions
    verdict = doc["claim"]
    std = doc["summary"]["case1/noisy"]["success_fraction"]
    mods = [doc["summary"][f"{c}/noisy"]["success_fraction"] for c in fig35.MODIFIED]
    assert verdict["holds"] == (std < 0.5 and all(m > 0.5 for m in mods))
    # the claim states its count per case: k of n seeds
    for c in (fig35.STANDARD, *fig35.MODIFIED):
        k, n = doc["summary"][f"{c}/noisy"]["successes"], doc["summary"][f"{c}/noisy"]["n"]
        assert verdict["counts"][c] == [k, n] and f"succeeds in {k} of {n} seeds" in verdict["text"]
    md = (run / "fig35.md").read_text()
    for v in doc["summary"].values():
        assert re.search(rf"\| {v['case']} \| {v['condition']} \| {v['n']} \| {v['success_fraction']:.6g} \|", md)


def test_noise_free_case_tracks_without_offset_for_every_signal(run: Path) -> None:
    rows = [r for r in _rows(run) if r["condition"] == "noise-free"]
    assert {r["case"] for r in rows} >= set(fig35.OPEN_LOOP)
    K = model0().gain()
    # the noise-free model's gain is the plant's: its controller is the one designed from the true plant, whose
    # tracking test is computed here independently
    ref = simulate_loop(model0(), pi_controller(model0()), np.array(fig35.SETPOINT), T=fig35.T, N=fig35.HORIZON)
    ref_off = np.abs(ref.offset) / np.abs(fig35.SETPOINT)
    for r in rows:
        assert r["success"] and r["stable"], r
        G = np.array([[r["g11"], r["g12"]], [r["g21"], r["g22"]]])
        np.testing.assert_allclose(G, K, rtol=1e-8)
        assert max(r["offset_y1"], r["offset_y2"]) <= 1e-3
        np.testing.assert_allclose([r["offset_y1"], r["offset_y2"]], ref_off, rtol=1e-5)
        np.testing.assert_allclose([r["iae_y1"], r["iae_y2"]], ref.iae, rtol=1e-6)


def test_noisy_fit_of_one_seed_recomputed(run: Path) -> None:
    """One noisy row recomputed from scratch (experiment, fit, design, test) gives the CSV's numbers."""
    rows = [r for r in _rows(run) if r["condition"] == "noisy" and r["case"] == "case2" and r["seed"] == 1]
    assert len(rows) == 1
    u, _ = fig35.table2_signal("case2", fig35.Settings.quick())
    again = fig35.evaluate("case2", "noisy", u, 1)
    for k in ("g11", "g12", "g21", "g22", "offset_y1", "iae_y2"):
        assert again[k] == pytest.approx(rows[0][k], rel=1e-12), k


@pytest.mark.parametrize("argv, pattern", [
    (["table2", "--seeds", "3"], "--seeds: only fig35 takes it"),
    (["fig35", "--seeds", "0"], "--seeds: must be an integer >= 1"),
    (["fig35", "--signals", "{tmp}"], "has no table2/ folder"),
])
def test_refusals(argv: list[str], pattern: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    argv = ["reproduce", *[a.replace("{tmp}", str(tmp_path)) for a in argv], "--out", str(tmp_path / "out")]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and re.search(pattern, err), err
    assert not (tmp_path / "out").exists()


def test_closed_loop_experiment_path() -> None:
    """The Table 3 path (r through the PI loop of Model0 designed from Model0, noise on the measured y) on a
    zippered reference at a seeded start point, recomputed independently through simulate_loop; the noise-free
    model is exact and tracks."""
    from crident.signals.layouts import zippered
    from crident.signals.metrics import snr_db
    from crident.signals.noise import measurement_noise

    L = zippered(2, 60, fig35.T, 6)
    r = L.synthesize(np.random.default_rng(0).uniform(0, 2 * np.pi, L.n_lines))
    row = fig35.evaluate("table3", "noise-free", r, None)
    assert row["success"]
    np.testing.assert_allclose([[row["g11"], row["g12"]], [row["g21"], row["g22"]]], model0().gain(), rtol=1e-7)
    P, C0, rr, keep = model0(), pi_controller(model0()), np.tile(r, (3, 1)), slice(60, 180)
    clean = simulate_loop(P, C0, rr, T=fig35.T)
    u_c, y_c = fig35.experiment("table3", r, None, None)
    np.testing.assert_array_equal(u_c, clean.u[keep])
    np.testing.assert_array_equal(y_c, clean.y[keep])
    v = measurement_noise(clean.y, fig35.SNR_DB, 5, reference=keep)
    noisy = simulate_loop(P, C0, rr, T=fig35.T, noise=v)
    u_n, y_n = fig35.experiment("table3", r, fig35.SNR_DB, 5)
    np.testing.assert_array_equal(u_n, noisy.u[keep])  # the controller saw the noise
    np.testing.assert_array_equal(y_n, noisy.y_meas[keep])
    np.testing.assert_allclose(noisy.y_meas - noisy.y, v, atol=1e-15)
    assert not np.allclose(u_n, u_c)
    assert np.all(np.abs(snr_db(clean.y[keep], v[keep]) + 10.0) <= 10 * np.log10(1 + 5 * np.sqrt(2 / 119)))
    # the record of the closed-loop experiment: u, the measured y, the reference, the true output and the noise
    rec = run_experiment(P, r, 3, 1, snr_db=fig35.SNR_DB, seed=5, T=fig35.T, controller=C0)
    assert (rec.period, rec.samples, rec.T) == (60, (120,), fig35.T)
    np.testing.assert_array_equal(rec.extra("r"), rr[keep])
    np.testing.assert_array_equal(rec.extra("y_clean"), noisy.y[keep])
    np.testing.assert_array_equal(rec.extra("noise"), v[keep])


def test_every_drawn_style_is_explained_by_a_legend(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The bold first-seed trace, the thin other seeds and the setpoint each have a legend entry on every panel."""
    figs = []
    monkeypatch.setattr(fig35, "_save", lambda plt, fig, path: figs.append(fig) or path)
    rng = np.random.default_rng(0)
    ys = [rng.normal(size=(fig35.HORIZON, 2)) for _ in range(3)]
    fig35._plot_case(tmp_path / "c.png", "case1", {c: ys for c in fig35.CONDITIONS})
    fig35._plot_overlay(tmp_path / "o.png", {"case1": ys, "case2": ys}, "overlay")
    for fig in figs:
        for ax in fig.axes:
            legend = ax.get_legend()
            assert legend is not None
            texts = {t.get_text() for t in legend.get_texts()}
            widths = {round(line.get_linewidth(), 2) for line in ax.get_lines()}
            assert "setpoint" in texts
            assert any("first seed (bold)" in t for t in texts) and any("other seeds" in t for t in texts)
            assert widths == {0.8, 1.2, 0.4}
