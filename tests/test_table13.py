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
    assert "Quick mode" in md and "Claims of Section 4" in md and "slip" in md
    assert set(doc["choices"]) >= {"weyl", "weyl_dy", "validation", "mod", "modmpc", "uniformity", "equal_Ns",
                                   "noisy"}


def test_equal_terms(run) -> None:
    """Every row has the same period, points and k_max; the min CF(u) row peaks at Table 13's |u|; the
    validation input is a multisine on its own period with exactly the harmonics 1..val_top."""
    out, s, rows, doc = run
    for r in doc["rows"]:
        u, y = _signals(out, f"table13/{r['row']}/column.csv")
        assert r["Ns"] == s.Ns == u.shape[0] == r["measurement"]["points"] == r["uniformity_column"]["N"]
        assert r["mod"]["k_max"] == min(s.k_max, 2 * s.Ns)
        np.testing.assert_allclose(r["measurement"]["u_rms"], np.sqrt(np.mean(u**2, axis=0)), rtol=1e-9)
    assert all(c["holds"] for c in doc["setup_checks"])
    uA, _ = _signals(out, "table13/A/column.csv")
    np.testing.assert_allclose(np.abs(uA).max(axis=0), s.a_max_u, rtol=1e-12)
    uv, _ = _signals(out, "table13/validation/column.csv")
    assert uv.shape[0] == s.val_Ns != s.Ns
    P = np.abs(np.fft.rfft(uv, axis=0))
    lines = np.flatnonzero(P.max(axis=1) > 1e-9 * P.max())
    np.testing.assert_array_equal(lines, np.arange(1, s.val_top + 1))
    _, yv = _signals(out, "table13/validation/column.csv")
    assert abs(np.abs(yv).max() - s.val_box) <= 0.02 * s.val_box  # scaled on the column to its peak


def test_paper_rows_are_the_thesis_table() -> None:
    p = table13.paper_rows()
    assert p["weyl"]["y1"]["CF"] == 1.79 and p["weyl"]["constraints"]["max_dy"] == 0.08
    assert p["D"]["u1"]["CF"] == 3.74 and p["A"]["y1"]["max"] == 0.0325


def test_designs_verified_and_limits_on_predictor(run) -> None:
    """Every constrained design is feasible, its residuals (recomputed) within 1e-6, and its predicted signals
    (signals.csv) hold the row's limits to 1e-6 by an independent computation."""
    out, s, rows, doc = run
    for r in doc["rows"]:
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
    assert w["weyl_dy0.08"]["weyl"]["two_sided"]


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
        xc = np.clip(x, 0, 1)
        assert un["min_edge_share"] == min(min(np.mean(xc[:, c] <= 0.1), np.mean(xc[:, c] >= 0.9)) for c in range(2))
        xo = (y - y.min(axis=0)) / (y.max(axis=0) - y.min(axis=0))
        assert r["uniformity_own_box"]["l2_star"] == pytest.approx(uniformity_metrics(xo)["l2_star"], rel=1e-9)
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
    cl = doc["claims"]
    weyls = [k for k in R if k.startswith("weyl")]

    def find(row, start, computed=""):
        got = [c for c in cl if c["row"] == row and c["claim"].startswith(start) and computed in c["computed"]]
        assert len(got) == 1, (row, start, computed, len(got))
        return got[0]

    def verdict(ok):
        return "holds" if ok else "does not hold"

    for w in weyls:
        for key, where in (("uniformity_column", "fixed box"), ("uniformity_own_box", "own bounding box")):
            uw, ud = R[w][key], R["D"][key]
            want = uw["largest_weyl_sum"] < ud["largest_weyl_sum"] and uw["l2_star"] < ud["l2_star"] and \
                uw["occupancy"] > ud["occupancy"]
            assert find(w, "the use of the Weyl-based criterion", where)["verdict"] == verdict(want)
        want = all(R[w]["metrics"][f"y{i}"]["CF"] > R["D"]["metrics"][f"y{i}"]["CF"] for i in (1, 2))
        assert find(w, "the improvement in output state space")["verdict"] == verdict(want)
        for mode, key in (("one-step", "unexplained_variance_predict_pct"),
                          ("free-run", "unexplained_variance_simulate_pct")):
            v = {k: R[k]["mod"][key] for k in ("A", "D", w)}
            want = all(v[w][i] < v["D"][i] and v[w][i] < v["A"][i] for i in range(2))
            assert find(w, "the MoD model estimated from the Weyl", mode)["verdict"] == verdict(want)
            c = find(w, "sensitivity, not a thesis claim", mode)
            assert c["kind"] == "sensitivity"
            draws = {k: R[k]["mod_noisy"]["draws"] for k in ("A", "D", w)}
            assert [d["seed"] for d in draws[w]] == [s.noise_seed + j for j in range(s.noise_draws)]
            held = [all(draws[w][j][key][i] < draws["D"][j][key][i] < draws["A"][j][key][i] for i in range(2))
                    for j in range(s.noise_draws)]
            assert c["verdict"] == verdict(all(held))
            assert c["seeds"] == s.noise_draws and c["holds_in"] == sum(held)
            assert f"holds in {sum(held)} of {s.noise_draws} draws" in c["computed"]
            for k in ("A", "D", w):  # the reported value is the median over the draws
                np.testing.assert_allclose(R[k]["mod_noisy"][key], np.median([d[key] for d in draws[k]], axis=0))
        vw, vd = R[w]["mod"]["unexplained_variance_predict_pct"], R["D"]["mod"]["unexplained_variance_predict_pct"]
        want = all(0.5 <= x / 0.09 <= 2 for x in vw) and all(0.5 <= x / 0.5 <= 2 for x in vd)
        assert find(w, "a percent unexplained variance close to")["verdict"] == verdict(want)
        mw, md = R[w]["modmpc"], R["D"]["modmpc"]
        c = find(w, "While stable responses")
        assert c["verdict"].startswith(verdict(md["stable"] and mw["stable"]))
        if md["stable"] and mw["stable"]:
            assert ("only with a change" in c["verdict"]) == bool(md["refused_steps"] or mw["refused_steps"])
    for mode, key in (("one-step", "unexplained_variance_predict_pct"),
                      ("free-run", "unexplained_variance_simulate_pct")):
        v = {k: R[k]["mod"][key] for k in R}
        want = all(v["A"][i] > v[k][i] for k in R if k != "A" for i in range(2))
        assert find("A", "data resulting from the min CF(u)", mode)["verdict"] == verdict(want)
    # the thesis' MPC claim as stated (no stable response), and our widened reading as a separate changed claim
    ma = R["A"]["modmpc"]
    c = find("A", "the min CF(u) MoD model was not considered")
    assert c["verdict"] == verdict(not ma["stable"]) and not c["changed"]
    if ma.get("summary"):
        c = find("A", "changed claim")
        assert c["changed"] and c["verdict"] == verdict(ma["summary"]["unsettled"] > 0)


@pytest.mark.parametrize("field,value,match", [
    ("k_min", 800, "k_min"), ("val_box", 0.0085, "val_box"), ("weyl_dy", (), "weyl_dy"), ("MH", 40, "MH"),
    ("weyl_L", 0, "weyl_L"), ("box", -1.0, "box"), ("na", -1, "na"), ("weyl_mean", 1, "weyl_mean"),
    ("val_top", 20, "val_top"), ("a_max_u", 0.0, "a_max_u"), ("noise_std", -1.0, "noise_std"),
    ("noise_draws", 0, "noise_draws"),
])
def test_bad_settings_refused(tmp_path, field, value, match) -> None:
    s = table13.Settings.quick()
    setattr(s, field, value)
    with pytest.raises(InputError, match=match):
        table13.reproduce(tmp_path, s)
    assert not any(tmp_path.iterdir())  # refused before any work


def test_validation_input_and_scaling_refusals() -> None:
    s = table13.Settings.quick()
    K = np.array([[0.9, -1.1], [1.1, -0.9]])
    u = table13.validation_input(s, K)
    v = u @ K.T  # back in output coordinates: each channel a multisine of peak 1
    np.testing.assert_allclose(np.abs(v).max(axis=0), 1.0, rtol=1e-12)
    assert u.shape == (s.val_Ns, 2)
    with pytest.raises(InputError, match="gain"):
        table13.validation_input(s, np.ones((2, 2)))
    np.testing.assert_allclose(np.abs(table13.scale_to_peak(u, 0.002)).max(axis=0), 0.002, rtol=1e-12)
    with pytest.raises(InputError, match="nonzero"):
        table13.scale_to_peak(np.zeros((4, 2)), 0.002)
