"""Estimators take the experiment record (issue 18, items 1b, 3, 7): the same estimate from a record and from the
raw arrays it came from (bitwise), several experiments stacked without a lag crossing a boundary, the ETFE's
excitation rule on logged (rounded, noisy) data, and ``crident estimate frf`` on the design's ``signals.csv``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from crident.plants import LinearPlant
from crident.plants.arx import arx_regressors
from crident.plants.named import shell_fractionator
from specs import DESIGN_SPEC

from crident.cli import main
from crident.errors import InputError
from crident.estimation import ARX, NARX, MFDFit, crpe_fit, sanathanan_koerner
from crident.estimation.mod import MoDModel
from crident.frequency import FrequencyResponse, arx_response, etfe, spa
from crident.frequency.etfe import FLOOR_FACTOR, noise_floor_split
from crident.io import write_signals_csv, write_table_csv
from crident.record import ExperimentRecord, read_record
from crident.signals import layouts

T, NS, CYCLES = 2.0, 60, 4


def _shell_data(seed: int = 0, noise: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    lay = layouts.zippered(2, NS, T, ns=8)
    rng = np.random.default_rng(seed)
    u = np.tile(lay.synthesize(phases=rng.uniform(0, 2 * np.pi, lay.n_lines)), (CYCLES, 1))
    y, _ = shell_fractionator().simulate(u, T)
    return u, y + noise * rng.standard_normal(y.shape)


def _same(a: FrequencyResponse, b: FrequencyResponse) -> bool:
    nv = (a.noise_variance is None and b.noise_variance is None) or \
        np.array_equal(a.noise_variance, b.noise_variance, equal_nan=True)
    return (np.array_equal(a.response, b.response, equal_nan=True) and np.array_equal(a.defined, b.defined)
            and np.array_equal(a.indices, b.indices) and a.Ns == b.Ns and a.T == b.T and nv)


# ------------------------------------------------------------------------------- record == raw arrays, bitwise
def test_arx_from_a_record_is_the_arx_from_its_arrays() -> None:
    u, y = _shell_data()
    rec = ExperimentRecord(u, y, T, period=NS)
    a = ARX(2, 3, 1).fit(rec, skip=1)
    b = ARX(2, 3, 1).fit(u, y, T, period=NS, skip=1)
    c = ARX(2, 3, 1).fit(u[NS:], y[NS:], T)  # skip=1 is the kept samples
    assert np.array_equal(a.theta_, b.theta_) and np.array_equal(a.theta_, c.theta_)
    assert np.array_equal(a.covariance_, b.covariance_) and a.model_.T == T


def test_narx_from_a_record_is_the_narx_from_its_arrays() -> None:
    u, y = _shell_data(1)
    rec = ExperimentRecord(u, y, T, period=NS)
    a, b = NARX().fit(rec), NARX().fit(u, y, T)
    assert all(np.array_equal(x, z) for x, z in zip(a.theta_, b.theta_, strict=True))
    assert np.array_equal(a.noise_variance_, b.noise_variance_)


def test_mod_from_a_record_is_the_mod_from_its_arrays() -> None:
    u, y = _shell_data(2)
    rec = ExperimentRecord(u, y, T, period=NS)
    a = MoDModel(1, 1, 1, k_min=10, k_max=60).fit(rec, skip=1)
    b = MoDModel(1, 1, 1, k_min=10, k_max=60).fit(u[NS:], y[NS:], T)
    assert a.T == b.T == T
    assert np.array_equal(a.predict(u, y), b.predict(u, y), equal_nan=True)


def test_etfe_spa_and_arx_response_from_a_record_are_those_of_its_arrays() -> None:
    u, y = _shell_data(3)
    rec = ExperimentRecord(u, y, T, period=NS)
    assert _same(etfe(rec, skip=1), etfe(u, y, NS, T, skip=1))
    assert _same(etfe(rec, skip=2), etfe(u, y, NS, T, skip_cycles=2))  # the former keyword still works
    assert _same(spa(rec, lags=20, skip=1), spa(u, y, NS, 20, T, skip=1))
    assert _same(spa(rec, lags=20, skip=1), spa(u[NS:], y[NS:], NS, 20, T))  # skip: whole cycles
    assert _same(arx_response(rec, na=2, nb=4, skip=1), arx_response(u, y, NS, T, na=2, nb=4, skip=1))
    with pytest.raises(InputError, match="skip: give skip"):
        etfe(rec, skip=1, skip_cycles=1)
    with pytest.raises(InputError, match="period: the ETFE needs the period"):
        etfe(u, y)
    with pytest.raises(InputError, match="disagrees with the record's"):
        etfe(rec, Ns=NS + 1)


def test_mfd_fit_from_a_record_is_the_fit_of_its_etfe() -> None:
    u, y = _shell_data(4)
    rec = ExperimentRecord(u, y, T, period=NS)
    a = MFDFit(1, 1, 1).fit(rec, skip=1)
    b = MFDFit(1, 1, 1).fit(u, y, T=T, period=NS, skip=1)
    c = MFDFit(1, 1, 1).fit(etfe(u, y, NS, T, skip=1))
    assert np.array_equal(a.theta_, b.theta_) and np.array_equal(a.theta_, c.theta_)
    with pytest.raises(InputError, match="skip: a FrequencyResponse is fitted as it is"):
        MFDFit(1, 1, 1).fit(etfe(rec), skip=1)
    F = etfe(rec, skip=1)
    sk, sk_ref = sanathanan_koerner(rec, 1, 1, 1, skip=1, max_iter=3), sanathanan_koerner(F, 1, 1, 1, max_iter=3)
    assert np.array_equal(sk.fit.theta_, sk_ref.fit.theta_)
    cr, cr_ref = crpe_fit(rec, 1, 1, 1, skip=1, solver="lstsq", sk_iterations=3, gn_iterations=3), \
        crpe_fit(F, 1, 1, 1, solver="lstsq", sk_iterations=3, gn_iterations=3)
    assert np.array_equal(cr.model.theta, cr_ref.model.theta) and cr.status == cr_ref.status


# ------------------------------------------------------------------------------- several experiments
def test_arx_stacks_experiments_without_a_lag_across_the_boundary() -> None:
    """Two experiments: Theta is numpy's least squares on the regressors of each experiment stacked, and differs
    from the fit of the concatenated arrays (whose first rows of the second experiment reach into the first)."""
    (u1, y1), (u2, y2) = _shell_data(5), _shell_data(6)
    rec = ExperimentRecord([u1, u2], [y1, y2], T, period=NS)
    got = ARX(2, 3, 1).fit(rec).theta_
    parts = [arx_regressors(u1, y1, 2, 3, 1), arx_regressors(u2, y2, 2, 3, 1)]
    Phi, Y = np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])
    np.testing.assert_allclose(got, np.linalg.lstsq(Phi, Y, rcond=None)[0], rtol=1e-9, atol=1e-12)
    glued = ARX(2, 3, 1).fit(np.vstack([u1, u2]), np.vstack([y1, y2]), T).theta_
    assert np.max(np.abs(glued - got)) > 1e-8
    assert np.array_equal(ARX(2, 3, 1).fit([u1, u2], [y1, y2], T).theta_, got)  # lists of arrays: the same record
    mod = MoDModel(1, 1, 1, k_min=10, k_max=60).fit(rec)
    assert mod.estimator_.N == 2 * (CYCLES * NS - 1)


def test_spa_pools_the_covariances_of_the_experiments() -> None:
    """A record of two equal experiments gives the estimate of one (the pooled covariances are the same)."""
    u, y = _shell_data(7)
    one = spa(ExperimentRecord(u, y, T, period=NS), lags=20)
    two = spa(ExperimentRecord([u, u], [y, y], T, period=NS), lags=20)
    np.testing.assert_allclose(two.response, one.response, rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------------------------- excitation on logged data
PLANT3 = LinearPlant([[[(1.0 + 0.3 * i - 0.2 * j, 5.0 + 3 * i + 2 * j, float(i + j))] for j in range(3)]
                      for i in range(3)])
SIGNS = (np.ones(3), np.array([1.0, -1.0, 1.0]), np.array([1.0, 1.0, -1.0]))


def _significant(x: np.ndarray, digits: int) -> np.ndarray:
    """``x`` rounded to ``digits`` significant digits (as a historian logs it)."""
    out = np.array(x, dtype=float)
    nz = out != 0
    scale = 10.0 ** (np.floor(np.log10(np.abs(out[nz]))) - digits + 1)
    out[nz] = np.round(out[nz] / scale) * scale
    return out


def _logged(lay, records: int, spoil: str, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``records`` experiments of 4 periods (the inputs' signs flipped per record, so correlated lines get
    independent directions), the plant's periodic outputs, then rounded (``"3"``/``"4"`` digits) or noisy."""
    u1 = lay.synthesize(phases=np.random.default_rng(seed).uniform(0, 2 * np.pi, lay.n_lines))
    us, ys = [], []
    rng = np.random.default_rng(seed + 1)
    for r in range(records):
        u = u1 * SIGNS[r]
        y = PLANT3.periodic_steady_state(u, 1.0)
        u, y = np.tile(u, (4, 1)), np.tile(y, (4, 1))
        if spoil == "noise":  # 1 % of the rms on every input and output sample
            u = u + 0.01 * u.std() * rng.standard_normal(u.shape)
            y = y + 0.01 * y.std() * rng.standard_normal(y.shape)
        else:
            u, y = _significant(u, int(spoil)), _significant(y, int(spoil))
        us.append(u)
        ys.append(y)
    return us, ys


LAYOUTS = {
    "zippered": (lambda: layouts.zippered(3, 150, 1.0, ns=8, na=3, hf=0.2), 1),
    "modified-zippered": (lambda: layouts.modified_zippered(3, 150, 1.0, ns=8), 3),
    "shifted": (lambda: layouts.shifted(3, 150, 1.0, ns=8), 3),
}


@pytest.mark.parametrize("spoil", ["3", "4", "noise"])
@pytest.mark.parametrize("kind", sorted(LAYOUTS))
def test_etfe_on_logged_data_defines_every_designed_line_and_no_other(kind: str, spoil: str) -> None:
    """3 inputs, period 150: every (line, input) pair the design excites is defined, and no other pair is (the
    data decide: the noise floor; with the layout given: the same).  The former rule (power above 1e-10 of the
    largest) counts the rounding noise as excitation and loses the lines."""
    make, records = LAYOUTS[kind]
    lay = make()
    us, ys = _logged(lay, records, spoil)
    designed = np.zeros((150 // 2 + 1, 3), dtype=bool)
    for j in range(3):
        designed[lay.excited_indices(j), j] = True
    lines = np.flatnonzero(designed.any(axis=1))
    for f in (etfe(us, ys, 150, 1.0), etfe(us, ys, 150, 1.0, layout=lay)):
        assert f.indices.tolist() == lines.tolist()
        assert np.array_equal(f.defined, np.broadcast_to(designed[lines][:, None, :], f.shape))
        truth = PLANT3.line_response(f.indices, 150, 1.0)[f.defined]
        assert np.sqrt(np.mean(np.abs(f.response[f.defined] - truth) ** 2) / np.mean(np.abs(truth) ** 2)) < 0.05
    if spoil != "noise":
        old = etfe(us, ys, 150, 1.0, excitation="power")
        assert not np.array_equal(old.indices, lines) or not old.defined.any()


def test_an_odd_period_keeps_its_last_bin() -> None:
    """Ns = 61: bin 30 lies below Nyquist (30.5); an input on it is estimated there."""
    u1 = np.cos(2 * np.pi * np.outer(np.arange(61), [3, 30]) / 61).sum(axis=1)
    plant = LinearPlant([[[(1.0, 4.0, 0.0)]]])
    y = plant.periodic_steady_state(u1[:, None], 1.0)
    f = etfe(np.tile(u1, 3), np.tile(y, (3, 1)), 61, 1.0)
    assert f.indices.tolist() == [3, 30]
    assert f.relative_error(plant.line_response(f.indices, 61, 1.0)) < 1e-10


def test_one_direction_leaves_correlated_lines_undefined_despite_noise() -> None:
    """A shifted design in one record: every line is shared by the three inputs, one direction only; noise must
    not pass for the missing directions."""
    lay = layouts.shifted(3, 150, 1.0, ns=8)
    us, ys = _logged(lay, 1, "noise")
    f = etfe(us, ys, 150, 1.0)
    assert f.indices.size == 8 and not f.defined.any()


def test_noise_floor_split_against_exponential_noise_and_flat_lines() -> None:
    """Lines 30 dB above exponentially distributed noise are split off exactly; a group of equal weaker lines
    (exact data) is no floor, so every line counts; an input without power excites nothing."""
    rng = np.random.default_rng(0)
    P = rng.exponential(1.0, 200)
    P[[3, 40, 77]] = 1e3 * np.median(P)
    assert np.flatnonzero(noise_floor_split(P)).tolist() == [3, 40, 77]
    exact = np.zeros(200)
    exact[:10], exact[10:20] = 1.0, 1e-3  # primary and 30 dB lower secondary lines, nothing else
    assert noise_floor_split(exact).sum() == 20
    assert noise_floor_split(np.zeros(50)).sum() == 0
    assert FLOOR_FACTOR == 100.0


# ------------------------------------------------------------------------------- crident estimate frf
DESIGN_PLANT = LinearPlant([[[(1.0, 10.0, 0.0)], [(0.5, 5.0, 2.0)]], [[(-0.4, 8.0, 1.0)], [(1.2, 20.0, 0.0)]]])


def _frf(out: Path) -> FrequencyResponse:
    return FrequencyResponse.from_dict(json.loads((out / "frf.json").read_text()))


def test_design_signals_csv_round_trip_through_estimate_frf(tmp_path: Path) -> None:
    """`crident design spec.toml --out D`; D's u with the plant's periodic response in the signals.csv format
    (two periods), and D/signals.csv itself (its y is the design's steady state of the same plant): the
    estimate is the plant's response on the designed lines to 1e-10."""
    spec = tmp_path / "spec.toml"
    spec.write_text(DESIGN_SPEC)
    assert main(["design", str(spec), "--out", str(tmp_path / "D")]) == 0
    u = read_record(tmp_path / "D" / "signals.csv").u
    y = DESIGN_PLANT.periodic_steady_state(u, 0.7)
    data = write_signals_csv(tmp_path / "sim.csv", 0.7, {"u": np.tile(u, (2, 1)), "y": np.tile(y, (2, 1))})
    designed = sorted(set(layouts.zippered(2, 48, 0.7, ns=6, na=4, hf=0.1).indices.tolist()))
    for name, path, skip in (("sim", data, "1"), ("design", tmp_path / "D" / "signals.csv", "0")):
        out = tmp_path / name
        assert main(["estimate", "frf", str(path), "--period", "48", "--skip-cycles", skip, "--out", str(out)]) == 0
        f = _frf(out)
        assert f.T == 0.7 and f.indices.tolist() == designed
        assert f.relative_error(DESIGN_PLANT.line_response(f.indices, 48, 0.7)) < 1e-10, name


def test_estimate_frf_pools_several_files_and_keeps_the_designed_lines_of_rounded_data(tmp_path: Path,
                                                                                         capsys) -> None:
    """Three files (a modified zippered design, one sign pattern each) logged to 4 significant digits, tags
    named on the command line: every designed pair defined, no other; the former rule (--excitation power)
    does not."""
    lay = layouts.modified_zippered(3, 150, 1.0, ns=8)
    us, ys = _logged(lay, 3, "4")
    paths = []
    for r, (u, y) in enumerate(zip(us, ys, strict=True)):
        paths.append(tmp_path / f"run{r}.csv")
        write_table_csv(paths[-1], ["Time", "FIC1", "FIC2", "FIC3", "TI1", "TI2", "TI3"],
                        np.column_stack([np.arange(u.shape[0]), u, y]).tolist())
    base = ["estimate", "frf", *map(str, paths), "--period", "150", "--inputs", "FIC1,FIC2,FIC3",
            "--outputs", "TI1,TI2,TI3"]
    assert main([*base, "--out", str(tmp_path / "floor")]) == 0
    ref = etfe(us, ys, 150, 1.0)
    f = _frf(tmp_path / "floor")
    assert np.array_equal(f.defined, ref.defined) and np.array_equal(f.indices, ref.indices)
    assert f.indices.size == len(set(lay.indices.tolist()))
    doc = json.loads((tmp_path / "floor" / "frf.json").read_text())
    assert doc["input_names"] == ["FIC1", "FIC2", "FIC3"] and doc["samples"] == [600, 600, 600]
    assert main([*base, "--excitation", "power", "--out", str(tmp_path / "power")]) == 0
    old = _frf(tmp_path / "power")
    assert old.shape != ref.shape or not np.array_equal(old.defined, ref.defined)
    assert main([*base, "--floor-factor", "-1", "--out", str(tmp_path / "bad")]) == 2
    assert "--floor-factor: floor_factor must be > 0" in capsys.readouterr().err
