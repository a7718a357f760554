"""crident reproduce table13 (quick mode): the designs verified against their own predictors, their limits held
on the predictor, the metrics and uniformity recomputed from the written signals, the column response
re-simulated, the claims' verdicts recomputed from the JSON's numbers, and the refusals (the step metrics are
``LoopResult.step_metrics``, tested in test_loop_step_metrics.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crident.errors import InputError
from crident.io import read_signals_csv
from crident.reproduce import table8, table13
from crident.signals.metrics import crest_factors
from crident.signals.uniformity import to_unit_box, uniformity_metrics

TOL = 1e-6


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("t13")
    s = table13.Settings.quick()
    rows = table13.reproduce(out, s)
    doc = json.loads((out / "table13.json").read_text())
    return out, s, rows, doc


def _csv(out, rel):
    """The columns of a written signals CSV by prefix: ``{"u": (N, m), "y": (N, p), ...}``."""
    header, data = read_signals_csv(out / rel)
    groups: dict[str, list[int]] = {}
    for i, h in enumerate(header):
        if h[:1] in "uyr" and h[1:].isdigit():
            groups.setdefault(h[0], []).append(i)
    return {k: data[:, idx] for k, idx in groups.items()}


def _signals(out, rel):
    sig = _csv(out, rel)
    return sig["u"], sig["y"]


def test_files_and_rows(run) -> None:
    out, s, rows, doc = run
    names = [r["row"] for r in doc["rows"]]
    assert names == ["A", "D", *[f"weyl_dy{v:g}" for v in s.weyl_dy]]
    assert doc["validation"]["row"] == "validation"
    for f in ("table13.md", "table13/validation.csv", "table13/figure110_spectra.png",
              "table13/figure111_state_space.png", "table13/figure113_115_mod_validation.png",
              "table13/figure116_modmpc.png"):
        assert (out / f).is_file(), f
    for n in names + ["validation"]:
        assert (out / "table13" / n / "signals.csv").is_file()
        assert (out / "table13" / n / "column.csv").is_file()
    md = (out / "table13.md").read_text()
    assert "Quick mode" in md and "Claims of Section 4" in md
    assert set(doc["choices"]) >= {"weyl", "weyl_dy", "validation", "mod", "modmpc", "uniformity"}


def test_paper_rows_are_the_thesis_table() -> None:
    p = table13.paper_rows()
    assert p["weyl"]["y1"]["CF"] == 1.79 and p["weyl"]["constraints"]["max_dy"] == 0.08
    assert p["D"]["u1"]["CF"] == 3.74 and p["A"]["y1"]["max"] == 0.0325


def test_designs_verified_and_limits_on_predictor(run) -> None:
    """Every constrained design is feasible, its residuals (recomputed) within 1e-6, and its predicted signals
    (signals.csv) hold the row's limits to 1e-6 by an independent computation."""
    out, s, rows, doc = run
    for r in [*doc["rows"], doc["validation"]]:
        if r["row"] == "A":
            continue
        assert r["feasible"], r["row"]
        assert r["verification"]["max_residual"] <= TOL, (r["row"], r["verification"])
        u, y = _signals(out, f"table13/{r['row']}/signals.csv")
        lim = r["limits"]
        assert np.abs(np.diff(u, axis=0, prepend=u[-1:])).max() <= lim["max_du"] + TOL
        assert np.abs(np.diff(y, axis=0, prepend=y[-1:])).max() <= lim["max_dy"] + TOL
        assert np.abs(y).max() <= lim["max_abs_y"] + TOL
        assert max(r["violations_predictor"].values()) <= TOL
    w = {r["row"]: r for r in doc["rows"]}
    assert w["weyl_dy0.08"]["limits"]["max_dy"] == 0.08 and w["weyl_dy0.008"]["limits"]["max_dy"] == 0.008
    assert doc["validation"]["limits"]["max_abs_y"] == s.val_box < s.box


def test_metrics_and_uniformity_from_column_signals(run) -> None:
    """Table 13's metrics and the uniformity metrics of each row equal an independent computation from the
    written column cycle; the column cycle is the column's response (re-simulated for one Weyl row)."""
    out, s, rows, doc = run
    for r in [*doc["rows"], doc["validation"]]:
        u, y = _signals(out, f"table13/{r['row']}/column.csv")
        for j in range(2):
            assert r["metrics"][f"y{j + 1}"]["CF"] == pytest.approx(crest_factors(y)[j], rel=1e-9)
            assert r["metrics"][f"u{j + 1}"]["max"] == pytest.approx(u[:, j].max(), rel=1e-12)
        x = to_unit_box(y, s.box)
        m = uniformity_metrics(np.clip(x, 0, 1), L=s.metric_L, cells=s.cells)
        un = r["uniformity_column"]
        assert un["l2_star"] == pytest.approx(m["l2_star"], rel=1e-9)
        assert un["largest_weyl_sum"] == pytest.approx(m["largest_weyl_sum"], rel=1e-9)
        assert un["occupancy"] == pytest.approx(m["occupancy"])
        assert un["outside"] == int(np.sum(np.any((x < 0) | (x > 1), axis=1)))
    name = f"weyl_dy{s.weyl_dy[-1]:g}"
    u1, _ = _signals(out, f"table13/{name}/signals.csv")
    uc, yc = _signals(out, f"table13/{name}/column.csv")
    y_all, _ = table8.column().simulate(np.tile(u1, (table8.CYCLES, 1)), table8.T)
    np.testing.assert_allclose(uc, u1, atol=1e-12)
    np.testing.assert_allclose(yc, y_all[-u1.shape[0]:], atol=1e-9)


def test_mod_and_modmpc_reported(run) -> None:
    out, s, rows, doc = run
    for r in doc["rows"]:
        m = r["mod"]
        assert (m["na"], m["nb"], m["nk"], m["order"], m["k_min"]) == (s.na, s.nb, s.nk, 1, 20)
        assert m["k_max"] == min(s.k_max, m["training_samples"] - max(s.na, s.nk + s.nb - 1))
        for key in ("unexplained_variance_predict_pct", "unexplained_variance_simulate_pct"):
            assert len(m[key]) == 2 and all(np.isfinite(v) and v >= 0 for v in m[key])
        mp = r["modmpc"]
        if mp["failed"] is None:
            assert mp["stable"] and mp["samples"] == len(table13.SETPOINTS) * s.step_samples
            sig = _csv(out, f"table13/mpc_{r['row']}.csv")
            np.testing.assert_allclose(np.asarray(sig["r"]), table13.setpoint_series(s.step_samples))
            assert len(mp["steps"]) == len(table13.SETPOINTS)
    # the Weyl MoD models give a stable MoD-MPC on the column even in quick mode
    assert all(r["modmpc"]["stable"] for r in doc["rows"] if r["row"].startswith("weyl"))


def test_claims_computed_from_numbers(run) -> None:
    """Each verdict equals the comparison of the JSON's own numbers, recomputed here."""
    out, s, rows, doc = run
    R = {r["row"]: r for r in doc["rows"]}
    by_text = {c["claim"]: c for c in doc["claims"]}
    assert len(doc["claims"]) == 5 * len(s.weyl_dy) + 1
    for w in (k for k in R if k.startswith("weyl")):
        uw, ud = R[w]["uniformity_column"], R["D"]["uniformity_column"]
        want = uw["largest_weyl_sum"] < ud["largest_weyl_sum"] and uw["l2_star"] < ud["l2_star"] and \
            uw["occupancy"] > ud["occupancy"]
        c = next(v for k, v in by_text.items() if k.startswith(f"{w}: Weyl beats"))
        assert c["verdict"] == ("holds" if want else "does not hold")
        for mode, key in (("one-step", "unexplained_variance_predict_pct"),
                          ("free-run", "unexplained_variance_simulate_pct")):
            v = {k: R[k]["mod"][key] for k in ("A", "D", w)}
            want = all(v[w][i] < v["D"][i] < v["A"][i] for i in range(2))
            c = next(x for k, x in by_text.items() if k.startswith(f"{w}: MoD") and mode in k)
            assert c["verdict"] == ("holds" if want else "does not hold")
        want = all(R[w]["metrics"][f"y{i}"]["CF"] > R["D"]["metrics"][f"y{i}"]["CF"] for i in (1, 2))
        c = next(x for k, x in by_text.items() if k.startswith(f"{w}: the Weyl design's output crest"))
        assert c["verdict"] == ("holds" if want else "does not hold")
        c = next(x for k, x in by_text.items() if k.startswith(f"{w}: MoD-MPC"))
        if not (R[w]["modmpc"].get("summary") and R["D"]["modmpc"].get("summary")):
            assert c["verdict"] == "not computed"  # a controller failed to build or step: nothing to compare
            continue
        sw, sd = R[w]["modmpc"]["summary"], R["D"]["modmpc"]["summary"]
        want = all(sw[k] < sd[k] for k in ("mean_settling_time", "mean_overshoot_pct", "mean_interaction_pct"))
        if R[w]["modmpc"]["stable"] and R["D"]["modmpc"]["stable"]:
            assert c["verdict"] == ("holds" if want else "does not hold")


@pytest.mark.parametrize("field,value,match", [
    ("k_min", 800, "k_min"), ("val_box", 0.0085, "val_box"), ("weyl_dy", (), "weyl_dy"), ("MH", 40, "MH"),
    ("weyl_L", 0, "weyl_L"), ("box", -1.0, "box"), ("na", -1, "na"), ("weyl_mean", 1, "weyl_mean"),
])
def test_bad_settings_refused(tmp_path, field, value, match) -> None:
    s = table13.Settings.quick()
    setattr(s, field, value)
    with pytest.raises(InputError, match=match):
        table13.reproduce(tmp_path, s)
    assert not any(tmp_path.iterdir())  # refused before any work
