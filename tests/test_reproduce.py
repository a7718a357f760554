"""Reproductions in quick mode: exports, limits, consistency of y with u, thesis numbers where reachable."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.plants import model0, shell_fractionator

from crident.cli import main
from crident.reproduce import table1, table2
from crident.reproduce.common import read_signals_csv


@pytest.fixture(scope="module")
def t2(tmp_path_factory):
    out = tmp_path_factory.mktemp("t2")
    s = table2.Settings.quick()
    s.cases = ("case1", "case2", "case3")
    rows = table2.reproduce(out, s)
    return out, rows


@pytest.fixture(scope="module")
def t1(tmp_path_factory):
    out = tmp_path_factory.mktemp("t1")
    return out, table1.reproduce(out, table1.Settings.quick())


def _csv(out, row):
    header, data = read_signals_csv(out / row["signals"])
    return header, data


def test_table2_exports_follow_conventions(t2):
    out, rows = t2
    assert (out / "table2.json").is_file() and (out / "table2.md").is_file()
    assert (out / "table2" / "state_space.png").stat().st_size > 1000
    js = json.loads((out / "table2.json").read_text())
    assert [r["case"] for r in js] == ["case1", "case2", "case3"]
    for r in js:
        keys = ("case", "design", "constraints", "solver", "status", "solve_seconds", "metrics", "paper", "signals")
        for key in keys:
            assert key in r
        assert set(r["metrics"]) == {"u1", "u2", "y1", "y2"}
        assert set(r["metrics"]["u1"]) == {"CF", "PIPS", "max_dx", "max", "min"}
        header, data = _csv(out, r)
        assert header == ["k", "t_min", "u1", "u2", "y1", "y2"]
        assert data.shape == (table2.NS, 6)  # exactly one period
        np.testing.assert_allclose(data[:, 1], data[:, 0] * table2.T)
        assert (out / "table2" / r["case"] / "signals.png").is_file()


def test_table2_exported_y_is_periodic_steady_state_of_exported_u(t2):
    out, rows = t2
    P = model0()
    for r in rows:
        _, data = _csv(out, r)
        u, y = data[:, 2:4], data[:, 4:6]
        y_ref = P.periodic_steady_state(u, table2.T)
        assert np.max(np.abs(y - y_ref)) <= 1e-9 * max(1.0, np.max(np.abs(y_ref)))


def test_table2_limits_hold_with_periodic_moves(t2):
    out, rows = t2
    r = next(r for r in rows if r["case"] == "case3")
    assert r["feasible"] and r["status"] in ("optimal", "acceptable")
    _, data = _csv(out, r)
    u, y = data[:, 2:4], data[:, 4:6]
    tol = 1e-6
    assert np.max(np.abs(u - np.roll(u, 1, axis=0))) <= 0.5 + tol
    assert np.max(np.abs(y - np.roll(y, 1, axis=0))) <= 0.5 + tol
    assert np.max(np.abs(y)) <= 0.5 + tol
    # the metrics in the JSON are those of the exported data (periodic max_dx)
    dx = np.max(np.abs(u[:, 0] - np.roll(u[:, 0], 1)))
    assert r["metrics"]["u1"]["max_dx"] == pytest.approx(dx, rel=1e-9)


def test_table2_unconstrained_cases_meet_thesis_within_two_percent(t2):
    _, rows = t2
    for r in rows:
        if r["case"] not in ("case1", "case2"):
            continue
        for sgl in ("u1", "u2"):
            assert r["metrics"][sgl]["CF"] <= 1.02 * r["paper"][sgl]["CF"], (r["case"], sgl)


def test_table2_reports_the_objective_without_limits(t2):
    """Case 3 reports the best relaxed (limit-free) objective of its Pólya starts: it is the objective
    of the case without limits at those phases, and no higher than the constrained design's; cases
    1 and 2 have no limits and report none."""
    out, rows = t2
    js = {r["case"]: r for r in json.loads((out / "table2.json").read_text())}
    assert js["case1"]["objective_without_limits"] is None and js["case2"]["relaxed_starts"] is None
    r3 = js["case3"]
    assert r3["relaxed_starts"] == table2.Settings.quick().relaxed_starts
    assert r3["objective_without_limits"] <= r3["objective"]
    f = table2.formulation("case3")
    relaxed = table2.relaxed_candidates(f, table2.Settings.quick())
    assert relaxed[0][0] == pytest.approx(r3["objective_without_limits"], rel=1e-12)
    free = table2.F.Formulation(f.signal, f.outputs, f.objective)
    y = free.evaluate(free.complete({"u.phase": relaxed[0][1], "objective.t": np.array([2.0])})).signals["y"]
    cf = np.max(np.abs(y), axis=0) / np.sqrt(np.mean(y**2, axis=0))
    assert cf.max() == pytest.approx(r3["objective_without_limits"], rel=1e-9)
    assert "lowest without any limit" in (out / "table2.md").read_text()


def test_table2_case_definitions():
    std, mod = table2.case_layouts()
    # Figure 28: identical uncorrelated line amplitudes in both layouts
    a_std = max(ln.amplitude[0] for ln in std.lines if ln.role == "primary")
    a_mod = max(ln.amplitude[0] for ln in mod.lines if ln.role == "primary")
    assert a_std == pytest.approx(a_mod, rel=1e-12)
    u = mod.synthesize(np.zeros(mod.n_lines))
    assert np.sqrt(np.mean(u[:, 0] ** 2)) == pytest.approx(table2.RMS_U_MODIFIED, rel=1e-12)
    with pytest.raises(ValueError, match="case must be one of"):
        table2.formulation("case9")


def test_table1_lengths_bandwidth_and_cfs(t1):
    out, rows = t1
    by = {r["case"]: r for r in rows}
    assert by["prbs"]["design"]["Ns"] == 496 and by["prbs"]["design"]["T_sw"] == 64 and by["prbs"]["design"]["nr"] == 5
    assert by["shifted"]["design"]["Ns"] == 350 and by["shifted"]["design"]["D"] == 175
    assert by["zippered"]["design"]["Ns"] == 698 and by["zippered"]["design"]["ns"] == 10
    for r in rows:
        assert r["bandwidth_met"], r["case"]
    assert by["prbs"]["metrics"]["u1"]["CF"] == pytest.approx(1.0)
    # shifted multisine: at or below the thesis + 2 % already in quick mode; both channels alike
    assert by["shifted"]["metrics"]["u1"]["CF"] <= 1.02 * 1.421
    assert by["shifted"]["metrics"]["u2"]["CF"] == pytest.approx(by["shifted"]["metrics"]["u1"]["CF"], rel=1e-9)
    P = shell_fractionator()
    for r in rows:
        header, data = _csv(out, r)
        assert header == ["k", "t_min", "u1", "u2", "y1", "y2"]
        np.testing.assert_allclose(data[:, 4:6], P.periodic_steady_state(data[:, 2:4], 4.0), atol=1e-9)
    _, data = _csv(out, by["shifted"])
    np.testing.assert_allclose(data[:, 3], np.roll(data[:, 2], 175), atol=1e-9)


def test_reproduce_cli_help_and_bad_table(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    assert "table2" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["reproduce", "table9", "--out", "x"])


def test_gamma_ranges_cli_writes_through_crident_io(tmp_path, capsys):
    from crident.reproduce import gamma_ranges

    assert main(["reproduce", "gamma-ranges", "--out", str(tmp_path)]) == 0
    rows = gamma_ranges.reproduce()
    js = json.loads((tmp_path / "gamma_ranges.json").read_text())
    assert [r["ours"] for r in js] == [list(r["ours"]) for r in rows]  # floats round-trip exactly
    assert (tmp_path / "gamma_ranges.md").read_text().startswith("# Gamma ranges")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gamma_ranges.json", "gamma_ranges.md",
                                                       "manifest.json"]  # no temporaries
    capsys.readouterr()
    blocker = tmp_path / "gamma_ranges.md"
    assert main(["reproduce", "gamma-ranges", "--out", str(blocker)]) == 2
    assert "--out:" in capsys.readouterr().err


def test_table1_signals_csv_is_repr_exact(t1):
    out, rows = t1
    for r in rows:
        _, data = _csv(out, r)
        np.testing.assert_array_equal(data[:, 1], data[:, 0] * table1.T)  # t_min = k T exactly
