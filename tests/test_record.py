"""The experiment record (crident.record): construction, cycles/merge/append identities, detrending, the
round trips (dict, JSON, CSV, pandas, signals.csv, `crident design`), historian exports and every refusal."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from crident.plants import model0
from hypothesis import given, settings
from hypothesis import strategies as st
from specs import DESIGN_SPEC

from crident.errors import InputError
from crident.estimation import run_experiment
from crident.io import write_signals_csv
from crident.record import ExperimentRecord, read_record, read_records


def data(N: int = 40, m: int = 2, p: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal((N, m)), rng.standard_normal((N, p))


def rich(seed: int = 0) -> ExperimentRecord:
    """Two experiments (3 and 2 cycles of 10), names, units, operating point, t0, a mask and an extra signal."""
    u1, y1 = data(30, seed=seed)
    u2, y2 = data(20, seed=seed + 1)
    m1 = np.zeros((30, 5), dtype=bool)
    m1[4, 1] = m1[17, 3] = True
    r1, r2 = np.arange(30.0)[:, None] / 7, np.arange(20.0)[:, None] / 3
    return ExperimentRecord([u1, u2], [y1, y2], 0.1, period=10, inputs=["F1", "F2"], outputs=["T1", "T2", "L1"],
                            input_units=["kg/h", None], output_units=["degC", "degC", "%"], u_op=[1.5, -2.0],
                            y_op=[300.0, 280.0, 50.0], t0=2.5, mask=[m1, None], extra={"r": [r1, r2]})


def refused(pattern: str, fn, *args, **kw) -> str:
    with pytest.raises(InputError) as info:
        fn(*args, **kw)
    msg = str(info.value)
    assert re.search(pattern, msg), msg
    return msg


# --------------------------------------------------------------------------------------- construction
def test_defaults_and_read_only_arrays() -> None:
    u, y = data()
    r = ExperimentRecord(u, y, 4.0)
    assert (r.T, r.period, r.t0, r.m, r.p, r.n_experiments, r.samples) == (4.0, None, 0.0, 2, 3, 1, (40,))
    assert r.inputs == ("u1", "u2") and r.outputs == ("y1", "y2", "y3")
    assert r.input_units == (None, None) and r.output_units == (None,) * 3 and r.mask is None and r.extras == ()
    np.testing.assert_array_equal(r.u_op, 0.0)
    np.testing.assert_array_equal(r.y_op, np.zeros(3))
    assert np.array_equal(r.u, u) and np.array_equal(r.y, y)
    assert r.u is not u and not r.u.flags.writeable and not r.y.flags.writeable
    with pytest.raises(ValueError):
        r.u[0, 0] = 1.0
    u[0, 0] = 99.0  # the record holds its own copy
    assert r.u[0, 0] != 99.0
    one = ExperimentRecord(np.arange(5.0), np.arange(5.0) * 2, 1.0)  # 1-D: one channel
    assert one.u.shape == (5, 1) and one.y.shape == (5, 1)
    no_y = ExperimentRecord(np.ones((4, 2)), np.zeros((4, 0)), 1.0)
    assert no_y.p == 0 and no_y.outputs == ()


def test_several_experiments() -> None:
    rec = rich()
    assert rec.n_experiments == 2 and rec.samples == (30, 20) and rec.n_cycles == (3, 2)
    (u0, y0), (u1, y1) = rec.experiments
    assert u0.shape == (30, 2) and y1.shape == (20, 3)
    assert np.isnan(u0[4, 1]) and np.isnan(y0[17, 1])  # masked samples are NaN
    refused(r"u: the record holds 2 experiments", lambda: rec.u)
    refused(r"y: the record holds 2 experiments", lambda: rec.y)
    e1 = rec.experiment(1)
    assert e1 == rec.experiment(-1) and e1.samples == (20,) and e1.mask is None  # experiment 1 has no masked sample
    assert np.array_equal(e1.extra("r"), np.arange(20.0)[:, None] / 3)
    assert e1.inputs == rec.inputs and e1.T == rec.T and np.array_equal(e1.y_op, rec.y_op)
    refused(r"experiment must be an integer in \[-2, 1\].*got 2", rec.experiment, 2)
    refused(r"extra\('r'\): the record holds 2 experiments", rec.extra, "r")
    refused(r"no signal 'q'.*\['r'\]", rec.extra, "q")
    assert np.array_equal(rec.extra("r", 0), np.arange(30.0)[:, None] / 7)


def test_construction_refusals() -> None:
    u, y = data()
    refused(r"^T must be > 0", ExperimentRecord, u, y, 0.0)
    refused(r"^T must be finite", ExperimentRecord, u, y, np.inf)
    refused(r"^period must be an integer >= 1, got 0", ExperimentRecord, u, y, 1.0, period=0)
    refused(r"^period must be an integer >= 1, got 2.5", ExperimentRecord, u, y, 1.0, period=2.5)
    refused(r"^u and y must have the same number of samples N, got 40 and 39", ExperimentRecord, u, y[:-1], 1.0)
    refused(r"^u and y must hold the same number of experiments, got 2 and 1", ExperimentRecord, [u, u], [y], 1.0)
    refused(r"^u\[1\] must have 2 columns", ExperimentRecord, [u, u[:, :1]], [y, y], 1.0)
    bad = u.copy()
    bad[3, 1] = np.nan
    refused(r"^u must hold finite samples: sample 3 of channel 2 is nan \(1 non-finite samples in all\)",
            ExperimentRecord, bad, y, 1.0)
    refused(r"^y\[1\] must hold finite samples where not masked: sample 2 of channel 2 is inf \(2 in all\)",
            ExperimentRecord, [u, u], [y, np.where(np.arange(40)[:, None] == 2, np.inf, y)], 1.0,
            mask=[None, np.eye(40, 5, dtype=bool)])
    refused(r"^inputs must name 2 channel\(s\), got 1", ExperimentRecord, u, y, 1.0, inputs=["a"])
    refused(r"channel names must be unique, 'a' is given twice", ExperimentRecord, u, y, 1.0, inputs=["a", "b"],
            outputs=["a", "c", "d"])
    refused(r"^inputs: channel name 't_min' is reserved", ExperimentRecord, u, y, 1.0, inputs=["t_min", "b"])
    refused(r"^outputs: channel name 'a,b' holds a comma", ExperimentRecord, u, y, 1.0, outputs=["a,b", "c", "d"])
    refused(r"^inputs: a channel name must be a non-empty string, got ''", ExperimentRecord, u, y, 1.0,
            inputs=["", "b"])
    refused(r"^output_units must give 3 unit\(s\)", ExperimentRecord, u, y, 1.0, output_units=["K"])
    refused(r"^u_op must have shape \(2,\)", ExperimentRecord, u, y, 1.0, u_op=[1.0, 2.0, 3.0])
    refused(r"^y_op must contain only finite values", ExperimentRecord, u, y, 1.0, y_op=[1.0, np.nan, 0.0])
    refused(r"^mask must have shape \(N, m \+ p\) = \(40, 5\), got \(40, 4\)", ExperimentRecord, u, y, 1.0,
            mask=[np.zeros((40, 4), dtype=bool)])
    refused(r"^mask must be a 2-D boolean array", ExperimentRecord, u, y, 1.0, mask=[np.zeros((40, 5))])
    refused(r"^extra\['r'\] must have the N = 40 samples of experiment 0, got 39", ExperimentRecord, u, y, 1.0,
            extra={"r": np.ones((39, 1))})
    refused(r"^extra\['y'\]: its column 'y1' clashes with a channel name", ExperimentRecord, u, y, 1.0,
            extra={"y": np.ones((40, 1))})
    refused(r"^extra\['r'\] must hold finite samples: sample 0", ExperimentRecord, u, y, 1.0,
            extra={"r": np.full((40, 1), np.nan)})
    refused(r"^u must hold at least one experiment", ExperimentRecord, [], [], 1.0)


def test_require_complete() -> None:
    rec = rich()
    assert rec.experiment(1).require_complete() is not None
    refused(r"^ARX\.fit: data must hold no missing sample: sample 4 of 'F2' in experiment 0 is masked \(2 masked in "
            r"all\)", rec.require_complete, "ARX.fit: data")
    assert rec.select(inputs=["F1"], outputs=["T1", "L1"]).require_complete().mask is None


def test_mask_marks_nan_and_a_mask_without_true_is_dropped() -> None:
    u, y = data(6, 1, 1)
    mk = np.zeros((6, 2), dtype=bool)
    assert ExperimentRecord(u, y, 1.0, mask=[mk]).mask is None
    mk[2, 0] = True
    r = ExperimentRecord(u, y, 1.0, mask=[mk])  # the masked value is dropped (stored as NaN)
    assert r.mask is not None and np.array_equal(r.mask[0], mk) and np.isnan(r.u[2, 0])
    assert np.array_equal(np.delete(r.u, 2, axis=0), np.delete(u, 2, axis=0))


# ------------------------------------------------------------------------------------ cycles, merge, append
def test_cycles_and_cycle() -> None:
    rec = rich()
    c = rec.cycles(skip=1)
    assert c.samples == (20, 10) and c.n_cycles == (2, 1)
    assert c.t0 == rec.t0 + 10 * rec.T
    (u0, y0), (u1, y1) = c.experiments
    (a0, b0), (a1, b1) = rec.experiments
    assert np.array_equal(u0, a0[10:], equal_nan=True) and np.array_equal(y1, b1[10:])
    assert np.array_equal(c.mask[0], rec.mask[0][10:]) and np.array_equal(c.extra("r", 1), rec.extra("r", 1)[10:])
    assert rec.cycles(0) == rec  # skip 0 keeps all
    k = rec.cycles(skip=1, count=1)
    assert k.samples == (10, 10)
    for e in (0, 1):
        uu, yy = rec.cycle(1, experiment=e)
        assert np.array_equal(k.experiments[e][0], uu, equal_nan=True)
        assert np.array_equal(k.experiments[e][1], yy, equal_nan=True)
    assert np.array_equal(rec.cycle(-1)[1], rec.experiments[0][1][20:])
    refused(r"cycles: skip=2 needs more than the 2 cycle\(s\) of experiment 1", rec.cycles, 2)
    refused(r"cycles: skip=1 and count=2 needs 3 cycles, experiment 1 has 2", rec.cycles, 1, 2)
    refused(r"^skip must be an integer >= 0, got -1", rec.cycles, -1)
    refused(r"^count must be an integer >= 1, got 0", rec.cycles, 0, 0)
    refused(r"cycle must be an integer in \[-2, 1\] \(experiment 1 has 2 whole cycles\), got 2", rec.cycle, 2, 1)
    u, y = data(25)
    part = ExperimentRecord(u, y, 1.0, period=10)
    assert part.n_cycles == (2,)
    refused(r"cycles: experiment 0 has 25 samples, not a whole number of cycles of period 10 \(2 cycles and 5 "
            r"samples\)", part.cycles, 1)
    nop = ExperimentRecord(u, y, 1.0)
    for fn in (nop.cycles, lambda: nop.n_cycles, lambda: nop.cycle(0)):
        refused(r"needs the period: the record has period=None", fn)


def test_merge() -> None:
    rec = rich()
    a, b = rec.experiment(0), rec.experiment(1)
    assert a.merge(b) == rec
    m = rec.merge(rec)
    assert m.samples == (30, 20, 30, 20) and m.experiment(2) == a and m.mask[3].shape == (20, 5)
    assert not m.mask[3].any()
    base = dict(period=10, inputs=["F1", "F2"], outputs=["T1", "T2", "L1"], input_units=["kg/h", None],
                output_units=["degC", "degC", "%"], u_op=[1.5, -2.0], y_op=[300.0, 280.0, 50.0],
                extra={"r": np.ones((10, 1))})
    u, y = data(10)
    ok = ExperimentRecord(u, y, 0.1, **base)
    assert a.merge(ok).samples == (30, 10)
    for change, pattern in ((dict(period=5), r"differ in period: 10 and 5"),
                            (dict(inputs=["F1", "F3"]), r"differ in inputs"),
                            (dict(output_units=["K", "degC", "%"]), r"differ in output_units"),
                            (dict(u_op=[1.5, -2.5]), r"differ in the operating point u_op"),
                            (dict(extra=None), r"differ in their extra signals: \['r'\] and \[\]")):
        other = ExperimentRecord(u, y, 0.1, **{**base, **change})
        refused("^merge: the records " + pattern, a.merge, other)
    refused(r"^merge: the records differ in T: 0.1 and 0.2", a.merge, ExperimentRecord(u, y, 0.2, **base))
    refused(r"^merge: other must be an ExperimentRecord, got tuple", a.merge, (u, y))


def test_append_cycle_by_cycle_is_bitwise_the_whole_record() -> None:
    u, y = data(50, seed=3)
    r = np.cumsum(u, axis=0)
    whole = ExperimentRecord(u, y, 0.25, period=10, inputs=["a", "b"], extra={"r": r})
    rec = ExperimentRecord(u[:10], y[:10], 0.25, period=10, inputs=["a", "b"], extra={"r": r[:10]})
    for c in range(1, 5):
        rec = rec.append(u[10 * c:10 * c + 10], y[10 * c:10 * c + 10], extra={"r": r[10 * c:10 * c + 10]})
    assert rec == whole
    assert all(a.tobytes() == b.tobytes() for a, b in zip(rec.experiments[0], whole.experiments[0], strict=True))
    # from an empty record, one sample at a time
    grow = ExperimentRecord(np.zeros((0, 2)), np.zeros((0, 3)), 0.25, period=10, inputs=["a", "b"],
                            extra={"r": np.zeros((0, 2))})
    for k in range(50):
        grow = grow.append(u[k:k + 1], y[k:k + 1], extra={"r": r[k:k + 1]})
    assert grow == whole
    # into one experiment of several, with masks
    two = rich()
    first, second = two.experiment(0), two.experiment(1)
    built = first.merge(second.cycles(0, 1))
    built = built.append(second.cycle(1)[0], second.cycle(1)[1], experiment=1, extra={"r": second.extra("r")[10:]})
    assert built == two
    # a record as the chunk: its mask and extras travel
    chunked = first.cycles(0, 1).append(first.cycles(1, 2))
    assert chunked == first
    refused(r"append: the record carries the extra signals \['r'\]; give their new samples as extra=",
            whole.append, u[:1], y[:1])
    refused(r"^u must have 2 columns", whole.append, u[:1, :1], y[:1], extra={"r": r[:1]})
    refused(r"^append: extra must hold the record's extra signals \['r'\], got \['q'\]", whole.append, u[:1], y[:1],
            extra={"q": r[:1]})
    refused(r"^append: the records differ in inputs", whole.append, ExperimentRecord(u, y, 0.25, period=10,
                                                                                   extra={"r": r}))
    refused(r"^u must hold finite samples: sample 0 of channel 1 is nan", ExperimentRecord(u, y, 1.0).append,
            np.full((1, 2), np.nan), y[:1])
    masked_chunk = ExperimentRecord(u, y, 1.0).append(np.full((1, 2), np.nan), y[:1],
                                                      mask=np.array([[True, True, False, False, False]]))
    assert masked_chunk.mask[0][:-1].sum() == 0 and masked_chunk.mask[0][-1].tolist() == [True, True, False, False,
                                                                                         False]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(0, 12), min_size=1, max_size=6), st.integers(0, 2**31 - 1))
def test_append_in_any_chunks_is_the_whole_record(cuts: list[int], seed: int) -> None:
    """Any split of the samples into chunks (empty ones included), appended in order: bitwise the whole record,
    masks and extra signals included; merge then experiment(i) gives each part back."""
    rng = np.random.default_rng(seed)
    N = sum(cuts)
    u, y = rng.standard_normal((N, 2)), rng.standard_normal((N, 1))
    mk = rng.random((N, 3)) < 0.1
    ex = rng.standard_normal((N, 1))
    whole = ExperimentRecord(u, y, 0.5, mask=[mk], extra={"r": ex})
    rec = ExperimentRecord(u[:0], y[:0], 0.5, extra={"r": ex[:0]})
    start = 0
    for c in cuts:
        sl = slice(start, start + c)
        rec = rec.append(u[sl], y[sl], mask=mk[sl], extra={"r": ex[sl]})
        start += c
    assert rec == whole
    parts = [whole, ExperimentRecord(u[:3], y[:3], 0.5, extra={"r": ex[:3]})]
    merged = parts[0].merge(parts[1])
    assert merged.experiment(0) == parts[0] and merged.experiment(1) == parts[1]


def test_absolute_select_and_of() -> None:
    rec = rich()
    for (ua, ya), (u, y) in zip(rec.absolute(), rec.experiments, strict=True):
        assert np.array_equal(ua, u + [1.5, -2.0], equal_nan=True) and np.array_equal(ya, y + [300.0, 280.0, 50.0],
                                                                                      equal_nan=True)
    s = rec.select(inputs=["F2"], outputs=[2, "T1"])
    assert s.inputs == ("F2",) and s.outputs == ("L1", "T1") and s.output_units == ("%", "degC")
    assert np.array_equal(s.y_op, [50.0, 300.0]) and np.array_equal(s.u_op, [-2.0])
    assert np.array_equal(s.experiments[0][1], rec.experiments[0][1][:, [2, 0]], equal_nan=True)
    assert np.array_equal(s.mask[0], rec.mask[0][:, [1, 4, 2]])
    assert rec.select() == rec
    refused(r"^inputs: no channel named 'F9' \(the channels are \['F1', 'F2'\]\)", rec.select, inputs=["F9"])
    refused(r"^outputs: 3 is neither a channel name nor an index in \[0, 2\]", rec.select, outputs=[3])
    refused(r"^outputs: a channel is selected twice", rec.select, outputs=["T1", 0])
    # of: THE coercion
    assert ExperimentRecord.of(rec) is rec and ExperimentRecord.of(rec, T=0.1, period=10) is rec
    u, y = data()
    raw = ExperimentRecord.of(u, y)
    assert raw.T == 1.0 and raw.period is None and np.array_equal(raw.u, u) and np.array_equal(raw.y, y)
    assert ExperimentRecord.of(u, y, T=4.0, period=20) == ExperimentRecord(u, y, 4.0, period=20)
    assert ExperimentRecord.of(ExperimentRecord(u, y, 4.0), period=20).period == 20
    refused(r"^T = 0.2 disagrees with the record's sampling time T = 0.1", ExperimentRecord.of, rec, T=0.2)
    refused(r"^period = 5 disagrees with the record's period 10", ExperimentRecord.of, rec, period=5)
    refused(r"^y: give either a record or the arrays", ExperimentRecord.of, rec, y)
    refused(r"^y: the outputs are required with raw arrays", ExperimentRecord.of, u)
    refused(r"^u must hold finite samples: sample 0 of channel 1 is inf", ExperimentRecord.of, np.full((3, 1), np.inf),
            np.ones(3))


# ----------------------------------------------------------------------------------------------- detrend
def test_detrend_against_scipy_and_identities() -> None:
    u, y = data(60, seed=5)
    k = np.arange(60.0)[:, None]
    rec = ExperimentRecord([u, u[:25] * 3], [y, y[:25] - 1], 1.0)
    for kind, sp in (("mean", "constant"), ("linear", "linear")):
        d = rec.detrend(kind)
        for (du, dy), (uu, yy) in zip(d.experiments, rec.experiments, strict=True):
            np.testing.assert_allclose(du, scipy.signal.detrend(uu, axis=0, type=sp), atol=1e-13)
            np.testing.assert_allclose(dy, scipy.signal.detrend(yy, axis=0, type=sp), atol=1e-13)
        np.testing.assert_allclose(d.detrend(kind).experiments[0][0], d.experiments[0][0], atol=1e-14)  # idempotent
    trend = ExperimentRecord(u + 4.0 - 0.3 * k, y + 2.0 + 0.05 * k, 1.0).detrend("linear")
    np.testing.assert_allclose(trend.u, ExperimentRecord(u, y, 1.0).detrend("linear").u, atol=1e-12)
    line = ExperimentRecord(7.0 - 0.3 * k, 0.5 * k, 1.0).detrend("linear")
    assert np.abs(line.u).max() <= 1e-12 and np.abs(line.y).max() <= 1e-12
    shifted = ExperimentRecord(u + 10.0, y, 1.0).detrend("mean")
    np.testing.assert_allclose(shifted.u, ExperimentRecord(u, y, 1.0).detrend("mean").u, atol=1e-13)
    assert rec.detrend("none") == rec
    refused(r"^detrend: kind must be one of mean, linear, none, got 'quadratic'", rec.detrend, "quadratic")


def test_detrend_skips_masked_samples_and_keeps_operating_point_and_extras() -> None:
    rec = rich()
    d = rec.detrend("mean")
    u0 = rec.experiments[0][0]
    np.testing.assert_allclose(d.experiments[0][0], u0 - np.nanmean(u0, axis=0), atol=1e-14)
    assert np.isnan(d.experiments[0][0][4, 1]) and np.array_equal(d.mask[0], rec.mask[0])
    assert np.array_equal(d.u_op, rec.u_op) and np.array_equal(d.extra("r", 0), rec.extra("r", 0))
    lin = rec.detrend("linear")
    col = rec.experiments[0][0][:, 1]
    keep = ~np.isnan(col)
    kk = np.arange(30.0)
    coef = np.polyfit(kk[keep], col[keep], 1)
    np.testing.assert_allclose(lin.experiments[0][0][keep, 1], col[keep] - np.polyval(coef, kk[keep]), atol=1e-13)


# ------------------------------------------------------------------------------------------- round trips
def test_dict_and_json_round_trip() -> None:
    rec = rich()
    assert ExperimentRecord.from_dict(rec.to_dict()) == rec
    assert ExperimentRecord.from_dict(json.loads(json.dumps(rec.to_dict(), allow_nan=False))) == rec
    plain = ExperimentRecord(*data(), 3.0)
    assert ExperimentRecord.from_dict(plain.to_dict()) == plain
    refused(r"^from_dict: the key 'T' is missing", ExperimentRecord.from_dict, {"inputs": [], "outputs": []})
    refused(r"^from_dict: 'experiments' must be a non-empty list", ExperimentRecord.from_dict,
            {"T": 1.0, "inputs": [], "outputs": [], "experiments": []})


def test_csv_round_trip(tmp_path: Path) -> None:
    for rec in (rich(), rich().experiment(1), ExperimentRecord(*data(), 1 / 3, period=8).cycles(0, 5)):
        path = rec.to_csv(tmp_path / "rec.csv")
        assert read_record(path) == rec
    again = rich().cycles(1)  # t0 = 3.5, T = 0.1: T is the record's exactly
    assert read_record(again.to_csv(tmp_path / "c.csv")) == again
    lines = (tmp_path / "c.csv").read_text().splitlines()
    assert lines[0].startswith("# crident-record {") and lines[1].startswith("experiment,k,t_min,F1,F2,T1,T2,L1,r1")


def test_pandas_round_trip() -> None:
    pd = pytest.importorskip("pandas")
    rec = rich()
    df = rec.to_pandas()
    assert list(df.columns) == ["experiment", "k", "t_min", "F1", "F2", "T1", "T2", "L1", "r1"] and len(df) == 50
    assert ExperimentRecord.from_pandas(df) == rec
    # a frame of the user's: tags, a DatetimeIndex at 30 s, NaN refused or masked
    idx = pd.date_range("2024-03-01 08:00", periods=6, freq="30s")
    frame = pd.DataFrame({"FIC1": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "TI1": [9.0, 8.0, np.nan, 6.0, 5.0, 4.0],
                          "XI": [0.0] * 6}, index=idx)
    got = ExperimentRecord.from_pandas(frame, inputs=["FIC1"], outputs=["TI1"], missing="mask")
    assert got.T == 0.5 and got.inputs == ("FIC1",) and got.outputs == ("TI1",) and got.mask[0][2].tolist() == [
        False, True]
    refused(r"^from_pandas: row 3 \(line 4\), tag 'TI1': nan is not a finite number", ExperimentRecord.from_pandas,
            frame, inputs=1, outputs=1)
    timed = frame.reset_index(names="Timestamp")
    got2 = ExperimentRecord.from_pandas(timed, inputs=1, outputs=["XI"])
    assert got2.T == 0.5 and got2.inputs == ("FIC1",) and np.array_equal(got2.u[:, 0], frame["FIC1"].to_numpy())
    refused(r"^from_pandas: df must be a pandas DataFrame, got dict", ExperimentRecord.from_pandas, {"a": [1]})


def test_signals_csv_round_trip(tmp_path: Path) -> None:
    u, y = data(37, seed=9)
    r = data(37, 1, 1, seed=10)[0]
    for T in (0.1, 4.0, 15.0, 1 / 3, 0.7):
        path = write_signals_csv(tmp_path / "signals.csv", T, {"u": u, "y": y, "r": r})
        rec = read_record(path)
        assert rec.T == T and rec.period is None and rec.t0 == 0.0  # T bitwise from t_min
        assert rec.u.tobytes() == u.tobytes() and rec.y.tobytes() == y.tobytes()
        assert rec.extras == ("r",) and rec.extra("r").tobytes() == r.tobytes()
        assert rec.inputs == ("u1", "u2") and rec.outputs == ("y1", "y2", "y3")
    u_only = read_record(write_signals_csv(tmp_path / "u.csv", 2.0, {"u": u}), period=37)
    assert u_only.p == 0 and u_only.u.tobytes() == u.tobytes() and u_only.n_cycles == (1,)
    other = read_record(write_signals_csv(tmp_path / "o.csv", 2.0, {"u": u, "loop.e": r, "y": y[:, :1]}))
    assert other.outputs == ("y1",) and other.extras == ("loop.e",) and other.extra("loop.e").tobytes() == r.tobytes()
    (tmp_path / "k.csv").write_text("k,u1,y1\n0,1.5,2\n1,2.5,3\n2,3.5,4\n")
    k_only = read_record(tmp_path / "k.csv", T=4.0)
    assert k_only.T == 4.0 and k_only.u[:, 0].tolist() == [1.5, 2.5, 3.5]
    (tmp_path / "kbad.csv").write_text("k,u1,y1\n0,1,2\n1,2,3\n3,3,4\n")
    refused(r"the sample column 'k' must count up by 1: row 3 \(line 4\)", read_record, tmp_path / "kbad.csv")




def test_design_signals_csv_round_trip(tmp_path: Path) -> None:
    """`crident design spec.toml --out D`, then read_record("D/signals.csv"): u and y bitwise the design's (the
    same seeded solve in this process), T = 0.7 exactly from t_min."""
    from crident.formulations.spec import formulation_from_spec, load_spec
    from crident.solvers import solve

    from crident.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text(DESIGN_SPEC)
    assert main(["design", str(spec), "--out", str(tmp_path / "D")]) == 0
    rec = read_record(tmp_path / "D" / "signals.csv")
    formulation, kw = formulation_from_spec(load_spec(spec))
    res = solve(formulation, **kw)
    assert rec.T == 0.7 and rec.samples == (48,) and (rec.m, rec.p) == (2, 2)
    assert rec.u.tobytes() == np.asarray(res.signals["u"], dtype=float).tobytes()
    assert rec.y.tobytes() == np.asarray(res.signals["y"], dtype=float).tobytes()
    assert ExperimentRecord.of(rec, period=48).n_cycles == (1,)


# ------------------------------------------------------------------------------------------- historian
HIST = """Timestamp,FIC-101.PV,FIC-102.PV,TI-201.PV,TI-202.PV,AI-9
,kg/h,kg/h,degC,degC,ppm
2024-05-02T10:00:00,10.5,20.0,150.25,140.0,3
2024-05-02T10:00:10,10.6,20.1,150.50,140.5,3
2024-05-02T10:00:20,10.7,BAD,150.75,141.0,3
2024-05-02T10:00:30,10.8,20.3,,141.5,3
2024-05-02T10:00:40,10.9,20.4,151.25,NaN,3
2024-05-02T10:00:50,11.0,20.5,151.50,142.5,3
"""


def test_historian_read_or_refused(tmp_path: Path) -> None:
    path = tmp_path / "hist.csv"
    path.write_text(HIST)
    ins, outs = ["FIC-101.PV", "FIC-102.PV"], ["TI-201.PV", "TI-202.PV"]
    msg = refused(r"hist\.csv: row 3 \(line 5\), tag 'FIC-102.PV': 'BAD' is not a finite number \(a missing or BAD "
                  r"sample\); missing='mask' keeps it masked", read_record, path, inputs=ins, outputs=outs)
    assert "10:00:20" not in msg
    refused(r"row 4 \(line 6\), tag 'TI-201.PV': '' is not a finite number", read_record, path, inputs=["FIC-101.PV"],
            outputs=["TI-201.PV"])
    refused(r"row 5 \(line 7\), tag 'TI-202.PV': 'NaN' is not a finite number", read_record, path,
            inputs=["FIC-101.PV"], outputs=["TI-202.PV"])
    rec = read_record(path, inputs=ins, outputs=outs, missing="mask", period=3)
    assert rec.T == 10 / 60 and rec.samples == (6,) and rec.n_cycles == (2,) and rec.t0 == 0.0
    assert rec.input_units == ("kg/h", "kg/h") and rec.output_units == ("degC", "degC")
    expected = np.zeros((6, 4), dtype=bool)
    expected[2, 1] = expected[3, 2] = expected[4, 3] = True
    assert np.array_equal(rec.mask[0], expected)
    assert np.isnan(rec.u[2, 1]) and np.isnan(rec.y[3, 0]) and np.isnan(rec.y[4, 1])
    assert rec.u[:, 0].tolist() == [10.5, 10.6, 10.7, 10.8, 10.9, 11.0] and rec.y[5].tolist() == [151.5, 142.5]
    # counts: the first columns after the time; outputs the rest when not given
    by_count = read_record(path, inputs=2, outputs=2, missing="mask")
    assert by_count == rec.with_period(None)
    rest = read_record(path, inputs=["FIC-101.PV"], missing="mask")
    assert rest.outputs == ("FIC-102.PV", "TI-201.PV", "TI-202.PV", "AI-9") and rest.output_units[-1] == "ppm"
    # the operating point: values minus u_op/y_op are the data, absolute() gives the values back
    op = read_record(path, inputs=["FIC-101.PV"], outputs=["AI-9"], u_op=[10.0], y_op=[3.0])
    values = np.array([10.5, 10.6, 10.7, 10.8, 10.9, 11.0])
    assert np.array_equal(op.u[:, 0], values - 10.0) and np.array_equal(op.y[:, 0], np.full(6, 0.0))
    assert np.array_equal(op.u_op, [10.0]) and np.array_equal(op.absolute()[0][0][:, 0], values - 10.0 + 10.0)
    refused(r"^inputs: .*hist\.csv has no tag 'FIC-103.PV' \(its tags are \['FIC-101.PV'", read_record, path,
            inputs=["FIC-103.PV"])
    refused(r"^outputs: .*has no tag 'TI-9'", read_record, path, inputs=ins, outputs=["TI-9"])
    refused(r"^outputs: the tag 'FIC-101.PV' is selected twice", read_record, path, inputs=ins,
            outputs=["FIC-101.PV"])
    refused(r"^inputs = 9: .* has 5 value column\(s\) left", read_record, path, inputs=9)
    refused(r"^inputs: .*hist\.csv has no u1\.\. columns; name the input tags", read_record, path)
    refused(r"^missing must be one of refuse, mask, got 'drop'", read_record, path, inputs=ins, missing="drop")
    # without the units row detection the units row is data: its empty time cell is refused naming the row
    refused(r"row 1 \(line 2\): the time column 'Timestamp' holds '', not a time", read_record, path,
            inputs=ins, units_row=False, missing="mask")
    refused(r"^T = 0.2 disagrees with the time column 'Timestamp'", read_record, path, inputs=ins, T=0.2,
            missing="mask")
    assert read_record(path, inputs=ins, outputs=outs, T=10 / 60, missing="mask") == rec.with_period(None)


def test_historian_time_columns(tmp_path: Path) -> None:
    def write(name: str, text: str) -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p

    numeric = write("num.csv", "time,A,B\n0,1,2\n30,2,3\n60,3,4\n90,4,5\n")
    rec = read_record(numeric, inputs=["A"], time_unit="s")
    assert rec.T == 0.5 and rec.outputs == ("B",)
    assert read_record(numeric, inputs=["A"]).T == 30.0  # minutes by default
    refused(r"^time_unit must be one of min, s, h, ms, got 'days'", read_record, numeric, inputs=["A"],
            time_unit="days")
    uneven = write("uneven.csv", "Timestamp,A,B\n2024-01-01 00:00:00,1,2\n2024-01-01 00:01:00,1,2\n"
                   "2024-01-01 00:02:00,1,2\n2024-01-01 00:03:30,1,2\n2024-01-01 00:04:30,1,2\n")
    refused(r"uneven\.csv: the time column 'Timestamp' is not uniform: row 4 \(line 5\) is 1\.5 min after the row "
            r"before", read_record, uneven, inputs=["A"])
    back = write("back.csv", "time,A,B\n0,1,2\n1,1,2\n0.5,1,2\n1.5,1,2\n")
    refused(r"the time column 'time' is not uniform: row 3 \(line 4\)", read_record, back, inputs=["A"])
    tag_t = write("tag_t.csv", "time,T,F\n0,350.5,2\n1,351.25,3\n")  # a tag named T is a tag, not the time
    assert read_record(tag_t, inputs=["F"], outputs=["T"]).y[:, 0].tolist() == [350.5, 351.25]
    kbad = write("kbad2.csv", "k,u1,y1\n0,1,2\nx,1,2\n")
    refused(r"kbad2\.csv: the sample column 'k' must hold numbers only", read_record, kbad)
    const = write("const.csv", "t_min,A,B\n5,1,2\n5,2,3\n5,3,4\n")
    msg = refused(r"const\.csv: the time column 't_min' is constant \(5\.0 on every row\): it gives no sampling time",
                  read_record, const, inputs=["A"])
    assert "--T" not in msg
    zulu = write("zulu.csv", "DateTime,A,B\n2024-01-01T00:00:00Z,1,2\n2024-01-01T00:00:02Z,1,2\n"
                 "2024-01-01T00:00:04Z,1,2\n")
    assert read_record(zulu, inputs=1).T == 2 / 60
    pi_style = write("pi.csv", "Time,A,B\n01-Jan-2024 00:00:00,1,2\n01-Jan-2024 00:05:00,1,2\n"
                     "01-Jan-2024 00:10:00,1,2\n")
    assert read_record(pi_style, inputs=1).T == 5.0
    unnamed = write("unnamed.csv", "when,A,B\n2024-01-01T00:00:00,1,2\n2024-01-01T00:01:00,1,2\n")
    assert read_record(unnamed, inputs=["A"]).T == 1.0  # a first column of timestamps is the time column
    mixed = write("mixed.csv", "time,A,B\n0,1,2\n2024-01-01T00:01:00,1,2\n")
    refused(r"row 2 \(line 3\): the time column 'time' holds '2024-01-01T00:01:00', not a number", read_record,
            mixed, inputs=["A"])
    single = write("single.csv", "time,A,B\n0,1,2\n")
    refused(r"the time column 'time' has 1 row\(s\), too few for a sampling time; give T=", read_record, single,
            inputs=["A"])
    assert read_record(single, inputs=["A"], T=2.0).T == 2.0
    chosen = write("chosen.csv", "A,B,clock\n1,2,0\n1,2,3\n1,2,6\n")
    assert read_record(chosen, inputs=["A"], time_column="clock").T == 3.0
    refused(r"^time_column: .*chosen\.csv has no column 'tick'", read_record, chosen, inputs=["A"], time_column="tick")
    none = read_record(chosen, inputs=["A"], outputs=["B"], time_column=None, T=2.0)
    assert none.T == 2.0 and none.samples == (3,)


def test_historian_file_shapes(tmp_path: Path) -> None:
    def write(name: str, text: str) -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p

    dup = write("dup.csv", "Timestamp,TI-1,TI-2,TI-1\n2024-01-01T00:00:00,1,2,3\n2024-01-01T00:01:00,1,2,3\n")
    refused(r"dup\.csv: the tag 'TI-1' heads columns 2 and 4 \(duplicate tags\)", read_record, dup, inputs=1)
    trailing = write("trailing.csv", '"Timestamp","A B","C",\n2024-01-01T00:00:00,1,2,\n2024-01-01T00:01:00,3,4,\n')
    rec = read_record(trailing, inputs=["A B"], outputs=["C"])
    assert rec.u[:, 0].tolist() == [1.0, 3.0] and rec.y[:, 0].tolist() == [2.0, 4.0]
    long_row = write("long.csv", "time,A,B\n0,1,2\n1,1,2,9\n")
    refused(r"long\.csv: line 3 has 4 cells, the header 3", read_record, long_row, inputs=["A"])
    short = write("short.csv", "time,A,B\n0,1,2\n1,1\n2,1,2\n")
    refused(r"row 2 \(line 3\), tag 'B': '' is not a finite number", read_record, short, inputs=["A"])
    assert read_record(short, inputs=["A"], missing="mask").mask[0][1].tolist() == [False, True]
    units = write("units.csv", "time,A,B\nmin,kg/h,\n0,1,2\n1,1,2\n")
    got = read_record(units, inputs=["A"])
    assert got.input_units == ("kg/h",) and got.output_units == (None,) and got.samples == (2,)
    forced = write("forced.csv", "time,A,B\nunit,1,2\n0,1,2\n1,1,2\n")
    assert read_record(forced, inputs=["A"], units_row=True).input_units == ("1",)
    refused(r"^units_row must be 'auto', True or False, got 'yes'", read_record, forced, inputs=["A"], units_row="yes")
    write("empty.csv", "")
    refused(r"empty\.csv: the file holds no header", read_record, tmp_path / "empty.csv")
    write("header.csv", "t,A,B\n")
    refused(r"header\.csv: the file holds no data row", read_record, tmp_path / "header.csv", inputs=["A"])
    refused(r"missing\.csv: cannot read the file", read_record, tmp_path / "missing.csv")


def test_historian_appended_cycle_by_cycle_equals_read_whole(tmp_path: Path) -> None:
    """A test's data arriving one cycle (one export) at a time, each file read and appended: bitwise the record
    read from the whole export, masked samples included."""
    rng = np.random.default_rng(4)
    N, P = 24, 8
    vals = np.round(rng.standard_normal((N, 3)) * 10, 3)
    cells = [[format(v, ".17g") for v in row] for row in vals]
    cells[5][2] = "Bad Input"
    cells[13][0] = ""
    stamps = [f"2024-06-01T12:{(k * 15) // 60:02d}:{(k * 15) % 60:02d}" for k in range(N)]
    head = "Timestamp,U1,Y1,Y2\n,%,degC,bar\n"
    whole_path = tmp_path / "whole.csv"
    whole_path.write_text(head + "".join(f"{t},{','.join(c)}\n" for t, c in zip(stamps, cells, strict=True)))
    kw = dict(inputs=["U1"], outputs=["Y1", "Y2"], missing="mask", period=P)
    whole = read_record(whole_path, **kw)
    assert whole.T == 0.25 and whole.mask[0].sum() == 2
    rec = None
    for c in range(N // P):
        part = tmp_path / f"cycle{c}.csv"
        part.write_text(head + "".join(f"{stamps[k]},{','.join(cells[k])}\n" for k in range(c * P, (c + 1) * P)))
        got = read_record(part, **kw)
        rec = got if rec is None else rec.append(got)
    assert rec == whole
    assert rec.u.tobytes() == whole.u.tobytes() and rec.y.tobytes() == whole.y.tobytes()


def test_read_records_merges_files(tmp_path: Path) -> None:
    rec = rich()
    a, b = rec.experiment(0).to_csv(tmp_path / "a.csv"), rec.experiment(1).to_csv(tmp_path / "b.csv")
    assert read_records([a, b]) == rec
    u, y = data(10)
    write_signals_csv(tmp_path / "s.csv", 0.1, {"u": u, "y": y})
    refused(r"^merge: the records differ in inputs", read_records, [a, tmp_path / "s.csv"])
    refused(r"^paths: give at least one file", read_records, [])


# ------------------------------------------------------------------------------------------ run_experiment
def test_run_experiment_returns_the_record() -> None:
    P = model0()
    u = np.random.default_rng(1).choice([-1.0, 1.0], size=(20, 2))
    rec = run_experiment(P, u, 4, skip=1, snr_db=0.0, seed=2, T=15.0)
    assert isinstance(rec, ExperimentRecord) and rec.period == 20 and rec.n_cycles == (3,) and rec.t0 == 300.0
    assert set(rec.extras) == {"y_clean", "noise"}
    whole = run_experiment(P, u, 4, skip=0, T=15.0)
    assert np.array_equal(rec.extra("y_clean"), whole.cycles(skip=1).y)
    assert np.array_equal(rec.y, rec.extra("y_clean") + rec.extra("noise"))
    C = __import__("crident.control", fromlist=["pi_controller"]).pi_controller(P, lam=25.0, tau=75.0, T=15.0)
    r = np.random.default_rng(3).standard_normal((20, 2)) * 0.1
    cl = run_experiment(P, r, 3, 1, T=15.0, controller=C)
    assert set(cl.extras) == {"y_clean", "noise", "r"} and np.array_equal(cl.extra("r"), np.tile(r, (2, 1)))
    refused(r"^u_cycle must have shape \(Ns, p=2\)", run_experiment, P, np.ones((5, 3)), T=15.0, controller=C)
    refused(r"^u_cycle must hold finite samples: sample 1 of channel 1 is nan", run_experiment, P,
            np.array([[0.0, 0.0], [np.nan, 0.0]]), T=15.0)


def test_provenance_travels_with_the_record_and_its_files(tmp_path: Path) -> None:
    prov = {"source": "plant test", "site": "unit 3", "tags": ["FIC1", "TI1"], "shift": {"day": 2, "ok": True},
            "gain": 0.5, "note": None}
    rec = rich().with_provenance(prov)
    assert rec.provenance == prov and rec.provenance is not rec.provenance  # a copy each time
    assert rec != rich() and rec.with_provenance(None) == rich()  # provenance counts in ==
    assert rec.cycles(1).provenance == prov and rec.experiment(0).provenance == prov
    assert rec.select(inputs=[0]).provenance == prov and rec.detrend().provenance == prov
    assert ExperimentRecord.from_dict(json.loads(json.dumps(rec.to_dict()))) == rec
    assert read_record(rec.to_csv(tmp_path / "p.csv")) == rec
    assert ExperimentRecord.from_pandas(rec.to_pandas()) == rec
    assert "provenance" not in rich().to_dict()  # no key for a record without one: its files are as before
    assert rec.with_provenance({"site": "unit 4", "run": 2}, update=True).provenance == {**prov, "site": "unit 4",
                                                                                         "run": 2}
    # merging records of two provenances keeps both; of one, keeps it
    a, b = rec.experiment(0), rec.experiment(1).with_provenance({"source": "other"})
    assert a.merge(b).provenance == {"merged": [prov, {"source": "other"}]}
    assert a.merge(rec.experiment(1)).provenance == prov
    assert a.merge(b.with_provenance(None)).provenance == {"merged": [prov, {}]}
    refused(r"^provenance: provenance\['gain'\] must be a finite number, got nan", rich().with_provenance,
            {"gain": float("nan")})
    refused(r"^provenance: provenance\['a'\]\[1\] must be plain JSON data .* got ndarray", rich().with_provenance,
            {"a": [1, np.zeros(2)]})
    refused(r"^provenance must be a mapping of plain JSON data, got list", rich().with_provenance, [1])


def test_run_experiment_records_how_the_data_were_made() -> None:
    P = model0()
    u = np.random.default_rng(1).choice([-1.0, 1.0], size=(20, 2))
    prov = run_experiment(P, u, 4, skip=1, snr_db=[10.0, 20.0], seed=2, T=15.0).provenance
    assert prov is not None and prov["source"] == "simulation" and prov["plant"] == P.name
    assert (prov["loop"], prov["cycles"], prov["skip"], prov["snr_db"], prov["seed"]) == ("open", 4, 1, [10.0, 20.0],
                                                                                         2)
    C = __import__("crident.control", fromlist=["pi_controller"]).pi_controller(P, lam=25.0, tau=75.0, T=15.0)
    cl = run_experiment(P, u * 0.1, 3, 1, T=15.0, controller=C).provenance
    assert cl is not None and cl["loop"].startswith("closed (") and cl["snr_db"] is None and cl["seed"] is None
