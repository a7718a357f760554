"""`crident reproduce weyl-model0 --quick`: files, limits on the simulated second cycle, metrics recomputed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from crident.plants import model0
from scipy.stats import qmc

from crident.cli import main
from crident.errors import InputError
from crident.io import read_signals_csv
from crident.reproduce import weyl_model0 as W
from crident.signals.uniformity import to_unit_box, weyl_sums


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("weyl") / "run"
    assert main(["reproduce", "weyl-model0", "--out", str(out), "--quick", "--no-progress"]) == 0
    return out


def test_files(run: Path) -> None:
    rows = json.loads((run / "weyl-model0.json").read_text())
    s = W.Settings.quick()
    assert [r["case"] for r in rows] == [c["case"] for c in W.cases(s)]
    for name in ("experiment1", "experiment1_one_sided", "experiment1_ch2_limits", "experiment2", "comparison",
                 "pareto"):
        assert (run / "weyl-model0" / f"{name}.png").stat().st_size > 1000
    md = (run / "weyl-model0.md").read_text()
    assert "Table 12" in md and "min_cf_y" in md and "slip" in md
    d = rows[0]["design"]
    assert d["limits"] == s.limits() and d["box_C_y"] == s.box  # the chosen limits are stated
    assert sorted({r["seed"] for r in rows}) == s.seed_list() == [0, 1]
    # two-sided by default; the one-sided print only in its labelled sensitivity cases
    for r in rows:
        if r["kind"] == "weyl":
            assert r["two_sided"] == (r["experiment"] != "1-one-sided"), r["case"]
    ch2 = [r for r in rows if r["experiment"] == "1-ch2-limits"]
    assert ch2 and all(r["limits"] == W.CH2_LIMITS and r["box"] == 0.5 for r in ch2)
    assert (run / "weyl-model0" / "summary.json").is_file()
    assert set(json.loads((run / "weyl-model0" / "pareto_seeds.json").read_text())["fronts"]) == {"0", "1"}


def test_every_design_holds_its_limits_and_equals_simulation(run: Path) -> None:
    s = W.Settings.quick()
    for r in json.loads((run / "weyl-model0.json").read_text()):
        assert r["ok"], (r["case"], r["status"])
        header, data = read_signals_csv(run / r["signals"])
        u = data[:, [header.index("u1"), header.index("u2")]]
        y_file = data[:, [header.index("y1"), header.index("y2")]]
        ysim, _ = model0().simulate(np.vstack([u, u]), s.T)
        y = ysim[s.Ns :]
        np.testing.assert_allclose(y_file, y, atol=1e-9)
        assert r["model_equals_simulation"] <= 1e-9
        lim = r["limits"]
        if lim["max_abs_u"] is not None:
            assert np.abs(u).max() <= lim["max_abs_u"] + 1e-6
        assert np.abs(np.diff(np.vstack([u[-1:], u]), axis=0)).max() <= lim["max_du"] + 1e-6
        assert np.abs(y).max() <= lim["max_abs_y"] + 1e-6
        assert np.abs(np.diff(ysim[s.Ns - 1 :], axis=0)).max() <= lim["max_dy"] + 1e-6
        assert r["limits_hold"]
        # metrics recomputed independently from the file, in the case's own box
        x = np.clip(to_unit_box(y, r["box"]), 0, 1)
        assert r["uniformity"]["l2_star"] == pytest.approx(qmc.discrepancy(x, method="L2-star"), rel=1e-9)
        edge = min(min(np.mean(x[:, c] <= 0.1), np.mean(x[:, c] >= 0.9)) for c in range(2))
        assert r["uniformity"]["min_edge_share"] == edge
        # the extras: wrap-around L2 (scipy), the L2-star in the own bounding box (scipy), max |S| over W(2)
        u_ = r["uniformity"]
        assert u_["wraparound_l2"] ** 2 == pytest.approx(qmc.discrepancy(x, method="WD"), rel=1e-9)
        own = (y - y.min(axis=0)) / (y.max(axis=0) - y.min(axis=0))
        assert u_["own_box_l2_star"] == pytest.approx(qmc.discrepancy(own, method="L2-star"), rel=1e-9)
        W_, S_ = weyl_sums(x, 2)
        assert u_["largest_weyl_sum_W2"] == pytest.approx(np.abs(S_).max(), rel=1e-12)
        assert u_["uniform_reference"]["l2_star_sq"] == pytest.approx((1 / 4 - 1 / 9) / s.Ns)
        if r["max_cf_y"] is not None:
            cf = np.abs(y).max(axis=0) / np.sqrt(np.mean(y**2, axis=0))
            assert cf.max() <= r["max_cf_y"] + 1e-6


def test_acceptance_and_medians(run: Path) -> None:
    rows = json.loads((run / "weyl-model0.json").read_text())
    acc = W.acceptance(rows)
    assert set(acc["weyl_beats_min_cf_y"]) == {"largest_weyl_sum", "l2_star", "occupancy"}
    assert set(acc["exp1_falls"]) >= {"largest_weyl_sum", "l2_star"}
    assert set(acc["one_sided_weyl_beats_min_cf_y"]) == {"largest_weyl_sum", "l2_star", "occupancy"}
    assert acc["limits_hold"] and acc["model_equals_simulation_1e-9"]
    # the medians recomputed from the rows
    for e in W.summary(rows):
        rs = [r for r in rows if W._group_key(r) == (e["experiment"], e["case"])]
        # quick mode: two seeds, the sensitivity cases on the first seed only
        assert e["n"] == len(rs) == (1 if e["experiment"] in ("1-one-sided", "1-ch2-limits") else 2)
        for k in (*W.SUMMARY_KEYS, *W.EXTRA_KEYS):
            assert e[k]["median"] == pytest.approx(np.median([r["uniformity"][k] for r in rs]), rel=1e-12)
    e1 = [e for e in W.summary(rows) if e["experiment"] == "1"]
    assert acc["exp1_falls"]["l2_star"]["from"] == e1[0]["l2_star"]["median"]
    assert acc["exp1_falls"]["l2_star"]["to"] == e1[-1]["l2_star"]["median"]
    assert acc["exp1_extra"]["wraparound_l2"]["to"] == e1[-1]["wraparound_l2"]["median"]
    f = acc["exp1_falls"]
    want = "holds" if f["largest_weyl_sum"]["falls"] and f["l2_star"]["falls"] else "does not hold"
    assert f"medians): **{want}**" in (run / "weyl-model0.md").read_text()
    # rescoring from the written signals reproduces the stored metrics
    again = W.rescore_rows(json.loads((run / "weyl-model0.json").read_text()), W.Settings.quick(), run)
    for r, q in zip(rows, again, strict=True):
        assert q["uniformity"]["l2_star"] == pytest.approx(r["uniformity"]["l2_star"], rel=1e-9)
        assert q["uniformity"]["wraparound_l2"] == pytest.approx(r["uniformity"]["wraparound_l2"], rel=1e-9)


def test_settings_refused() -> None:
    with pytest.raises(InputError, match="L"):
        W.Settings(exp1_L=(0,)).check()
    with pytest.raises(InputError, match="eps"):
        W.Settings(exp2_eps=(0.0,)).check()
    with pytest.raises(InputError, match="C_y"):
        W.Settings(box=0.0).check()
    with pytest.raises(InputError, match="seeds"):
        W.Settings(seeds=0).check()


@pytest.mark.parametrize("value", ["1,0.5,1", "1,0.5,1,0", "a,b,c,d", "1,0.5,nan,0.5"])
def test_cli_limits_refused(tmp_path: Path, value: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "weyl-model0", "--out", str(tmp_path / "x"), "--quick", "--limits", value]) == 2
    assert "--limits must be four" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_cli_limits_only_for_weyl(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "table3", "--out", str(tmp_path / "x"), "--quick", "--limits", "1,1,1,1"]) == 2
    assert "only weyl-model0" in capsys.readouterr().err


def test_pareto_files_of_the_run(run: Path) -> None:
    doc = json.loads((run / "weyl-model0" / "pareto.json").read_text())
    s = W.Settings.quick()
    assert [p["bound"] for p in doc["points"]] == list(s.pareto_cf)  # already tightest first, None last
    assert all(p["ok"] and p["cf_holds"] and p["limits_hold"] for p in doc["points"])
    assert (run / "weyl-model0" / "pareto.csv").read_text().startswith("bound,")
    assert "Pareto sweep" in (run / "weyl-model0.md").read_text()


def test_a_design_near_the_origin_gets_a_zoomed_inset_not_one_dot() -> None:
    """Points spanning 1 % of the box are drawn again in an inset whose limits hold every point; points that fill
    the box get none."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crident.reproduce.weyl_model0 import _zoom_inset

    rng = np.random.default_rng(1)
    fig, (a, b) = plt.subplots(1, 2)
    small = 0.005 * rng.uniform(-1, 1, size=(90, 2)) + 0.1
    inset = _zoom_inset(a, small, 0.5)
    assert inset is not None
    (x0, x1), (y0, y1) = inset.get_xlim(), inset.get_ylim()
    assert x0 <= small[:, 0].min() and small[:, 0].max() <= x1 and y0 <= small[:, 1].min() and small[:, 1].max() <= y1
    assert x1 - x0 < 0.05  # zoomed: far narrower than the box (1.0 wide)
    assert _zoom_inset(b, 0.5 * rng.uniform(-1, 1, size=(90, 2)), 0.5) is None
    plt.close(fig)
