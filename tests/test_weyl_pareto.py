"""The Pareto sweep between crest factor and discrepancy (`weyl_model0.pareto_sweep`), quick mode.

Checked against an independent simulation of Model0 from rest: every point's crest factor respects its bound
(1e-6) and its limits hold (1e-6) on the second cycle; the objective t (the largest constrained Weyl sum) does
not increase as the bound loosens (tolerance 1e-6: the sweep runs from the tightest bound to unbounded, each
solve warm-started from the design before it, which is feasible for the looser bound).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from crident.formulations import WeylDiscrepancy
from crident.plants import model0

from crident.errors import InputError
from crident.reproduce import weyl_model0 as W
from crident.signals.uniformity import l2_star_discrepancy, largest_weyl_sum, to_unit_box

TOL = 1e-6


def _cf(x: np.ndarray) -> np.ndarray:
    return np.abs(x).max(axis=0) / np.sqrt(np.mean(x * x, axis=0))


@pytest.fixture(scope="module")
def front_y() -> list[dict]:
    return W.pareto_sweep(W.Settings.quick(), bounds=(2.0, None, 1.3, 1.45, 1.6))


def _check_front(front: list[dict], s: W.Settings, signal: str) -> None:
    bounds = [r["bound"] for r in front]
    # tightest first, unbounded last
    assert bounds == sorted(b for b in bounds if b is not None) + ([None] if None in bounds else [])
    for i, r in enumerate(front):
        assert r["ok"] and r["feasible"], (r["bound"], r["status"])
        assert r["warm_start"] == (i > 0)
        u = np.asarray(r["u"])
        ysim, _ = model0().simulate(np.vstack([u, u]), s.T)
        y = ysim[s.Ns :]
        np.testing.assert_allclose(np.asarray(r["y"]), y, atol=1e-12)
        cf = {"u": _cf(u), "y": _cf(y)}
        np.testing.assert_allclose(r["cf_u"], cf["u"], rtol=1e-12)
        np.testing.assert_allclose(r["cf_y"], cf["y"], rtol=1e-12)
        if r["bound"] is not None:
            for sig in ("u", "y") if signal == "both" else (signal,):
                assert cf[sig].max() <= r["bound"] + TOL, (sig, r["bound"], cf[sig])
        assert r["cf_holds"] and r["limits_hold"]
        assert np.abs(u).max() <= s.max_abs_u + TOL
        assert np.abs(u - np.roll(u, 1, axis=0)).max() <= s.max_du + TOL
        assert np.abs(y).max() <= s.max_abs_y + TOL
        assert np.abs(ysim[s.Ns :] - ysim[s.Ns - 1 : -1]).max() <= s.max_dy + TOL
        x = np.clip(to_unit_box(y, s.box), 0, 1)
        assert r["uniformity"]["l2_star"] == pytest.approx(l2_star_discrepancy(x), rel=1e-9)
        assert r["largest_weyl_sum_own_L"] == pytest.approx(largest_weyl_sum(x, r["L"]), rel=1e-9)
    t = [r["objective"] for r in front]
    assert all(b <= a + TOL for a, b in zip(t, t[1:], strict=False)), t  # non-increasing as the bound loosens


def test_front_on_y(front_y: list[dict]) -> None:
    s = W.Settings.quick()
    _check_front(front_y, s, "y")
    # the tightest bound is active (the crest factor is what limits the discrepancy there), and the front moves
    assert max(front_y[0]["cf_y"]) == pytest.approx(1.3, abs=1e-4)
    assert front_y[0]["objective"] > front_y[-1]["objective"] + 1.0


def test_front_on_u_and_both() -> None:
    # seed 1: from seed 0's start Ipopt fails on CF(u), CF(y) <= 1.5 together (local solver; the sweep reports
    # such a point with its status, ok False)
    s = W.Settings.quick()
    s.seed = 1
    for sig in ("u", "both"):
        front = W.pareto_sweep(s, bounds=(1.5, 2.5), signal=sig)
        _check_front(front, s, sig)
        assert all(r["signal"] == sig for r in front)


def test_two_sided_front() -> None:
    s = W.Settings.quick()
    front = W.pareto_sweep(s, bounds=(1.4, None), two_sided=True)
    _check_front(front, s, "y")
    for r in front:  # t is the largest |S_cos|, |S_sin| over W(L); the modulus |S(l)| / Ns is at most sqrt(2) t / Ns
        assert r["two_sided"]
        y = np.asarray(r["y"])
        blk = WeylDiscrepancy(box=s.box, L=r["L"], two_sided=True)
        assert r["objective"] == pytest.approx(max(1e-3, blk.largest(y)), abs=1e-6)
        assert r["largest_weyl_sum_own_L"] <= np.sqrt(2) * r["objective"] / s.Ns + 1e-9


def test_files(front_y: list[dict], tmp_path: Path) -> None:
    s = W.Settings.quick()
    paths = W.write_pareto(tmp_path, front_y, s)
    assert paths["png"].stat().st_size > 1000
    doc = json.loads(paths["json"].read_text())
    assert [p["bound"] for p in doc["points"]] == [r["bound"] for r in front_y]
    assert doc["design"]["limits"] == s.limits()
    with paths["csv"].open() as fh:
        table = list(csv.DictReader(fh))
    assert list(table[0])[:4] == ["bound", "max_cf_u", "max_cf_y", "objective"]
    assert table[-1]["bound"] == "inf" and float(table[0]["bound"]) == 1.3
    np.testing.assert_allclose([float(t["objective"]) for t in table], [r["objective"] for r in front_y], rtol=1e-15)
    assert [t["status"] for t in table] == [r["status"] for r in front_y]
    md = "\n".join(W.pareto_markdown(front_y))
    assert "Pareto sweep" in md and "none" in md


def test_refusals() -> None:
    s = W.Settings.quick()
    with pytest.raises(InputError, match=">= 1"):
        W.pareto_sweep(s, bounds=(0.9,))
    with pytest.raises(InputError, match="distinct"):
        W.pareto_sweep(s, bounds=(1.5, 1.5))
    with pytest.raises(InputError, match="at least one bound"):
        W.pareto_sweep(s, bounds=())
    with pytest.raises(InputError, match="signal"):
        W.pareto_sweep(s, signal="e")
    with pytest.raises(InputError, match="tol"):
        W.pareto_sweep(s, tol=0.0)
    with pytest.raises(InputError, match="pareto_cf"):
        W.Settings(pareto_cf=(1.2, "a")).check()  # type: ignore[arg-type]
    with pytest.raises(InputError, match="pareto_signal"):
        W.Settings(pareto_signal="x").check()


def test_cli_pareto_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from crident.cli import main

    assert main(["reproduce", "table3", "--out", str(tmp_path / "x"), "--quick", "--pareto", "u"]) == 2
    assert "--pareto: only weyl-model0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    out = tmp_path / "none"
    # one seed (quick has two): what --pareto none leaves out does not depend on the number of seeds
    assert main(["reproduce", "weyl-model0", "--out", str(out), "--quick", "--no-progress", "--pareto", "none",
                 "--seeds", "1"]) == 0
    assert not (out / "weyl-model0" / "pareto.json").exists()
    assert "Pareto sweep" not in (out / "weyl-model0.md").read_text()


def test_pareto_fronts_same_on_any_worker_count() -> None:
    """The seeds' sweeps on a pool of 2 processes equal those run in this process (task order, each sweep
    carrying its seed), and each equals the single-seed sweep."""
    s = W.Settings.quick()
    s.pareto_cf = (2.0, None)
    serial = W.pareto_fronts(s, workers=1)
    pool = W.pareto_fronts(s, workers=2)
    assert list(serial) == list(pool) == s.seed_list()
    for seed in s.seed_list():
        for a, b in zip(serial[seed], pool[seed], strict=True):
            assert a["seed"] == seed and a["bound"] == b["bound"]
            assert a["objective"] == b["objective"] and a["u"] == b["u"]
    one = W.pareto_sweep(W.Settings(**{**s.__dict__, "seed": 1}))
    assert [p["objective"] for p in one] == [p["objective"] for p in serial[1]]
    with pytest.raises(InputError, match="workers"):
        W.pareto_fronts(s, workers=0)
