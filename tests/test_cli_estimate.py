"""``crident estimate frf DATA.csv --period N --method etfe --out DIR`` end to end, through crident.cli.main."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from crident.plants.named import shell_fractionator

from crident.cli import main
from crident.commands.estimate import read_data
from crident.frequency import FrequencyResponse
from crident.io import write_table_csv
from crident.signals import layouts

T = 4.0
NS = 120


def _data(tmp_path: Path, cycles: int = 4, lead: str | None = "t_min", name: str = "data.csv",
          mutate=None) -> Path:
    plant = shell_fractionator()
    lay = layouts.zippered(2, NS, T, ns=6)
    u = np.tile(lay.synthesize(phases=np.random.default_rng(0).uniform(0, 2 * np.pi, lay.n_lines)), (cycles, 1))
    y, _ = plant.simulate(u, T)
    cols = [u[:, 0], u[:, 1], y[:, 0], y[:, 1]]
    header = ["u1", "u2", "y1", "y2"]
    if lead == "t_min":
        cols.insert(0, T * np.arange(u.shape[0]))
        header.insert(0, "t_min")
    elif lead == "k":
        cols.insert(0, np.arange(u.shape[0]).astype(float))
        header.insert(0, "k")
    data = np.column_stack(cols)
    if mutate is not None:
        header, data = mutate(header, data)
    path = tmp_path / name
    write_table_csv(path, header, data.tolist())
    return path


@pytest.mark.parametrize("lead", ["k", None])
def test_read_data_with_and_without_a_leading_column(tmp_path: Path, lead: str | None) -> None:
    ref = read_data(_data(tmp_path, lead="t_min", name="ref.csv"))
    rec = read_data(_data(tmp_path, lead=lead))
    assert ref.T == T and rec.T == 1.0  # the whole t_min column gives T; without one, 1
    assert ref.inputs == rec.inputs == ("u1", "u2") and ref.outputs == rec.outputs == ("y1", "y2")
    np.testing.assert_array_equal(rec.u, ref.u)
    np.testing.assert_array_equal(rec.y, ref.y)


@pytest.mark.parametrize("lead", ["t_min"])
def test_etfe_command_writes_frf_json_and_plots(tmp_path: Path, lead: str | None) -> None:
    data = _data(tmp_path, cycles=6, lead=lead)
    out = tmp_path / "out"
    args = ["estimate", "frf", str(data), "--period", str(NS), "--method", "etfe", "--skip-cycles", "3",
            "--out", str(out)]
    if lead != "t_min":
        args += ["--T", str(T)]
    assert main(args) == 0
    d = json.loads((out / "frf.json").read_text())
    f = FrequencyResponse.from_dict(d)
    assert f.T == T and f.Ns == NS
    re = np.array(d["response"]["real"], dtype=object)
    assert re.shape == (12, 2, 2)
    assert np.array_equal(np.equal(re, None), ~f.defined)
    np.testing.assert_allclose(d["frequencies"], 2 * np.pi * np.array(d["indices"]) / (NS * T))
    truth = shell_fractionator().line_response(f.indices, NS, T)
    assert f.relative_error(truth) < 1e-10
    for png in ("frf_magnitude.png", "frf_phase.png", "frf_singular_values.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    assert json.loads((out / "manifest.json").read_text())["complete"] is True


def _refused(capsys, args: list[str], pattern: str) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert pattern in err, err


def _args(data: Path, tmp_path: Path, *extra: str) -> list[str]:
    return ["estimate", "frf", str(data), "--period", str(NS), "--out", str(tmp_path / "out"), *extra]


def test_refuses_record_shorter_than_a_period(tmp_path, capsys):
    data = _data(tmp_path, mutate=lambda h, d: (h, d[: NS - 5]))
    _refused(capsys, _args(data, tmp_path), "shorter than one period")
    assert not (tmp_path / "out").exists()


def test_refuses_length_not_whole_periods(tmp_path, capsys):
    data = _data(tmp_path, mutate=lambda h, d: (h, d[:-3]))
    _refused(capsys, _args(data, tmp_path), "not a whole number of periods")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_refuses_non_finite_samples(tmp_path, capsys, bad):
    def mutate(h, d):
        d = d.copy()
        d[10, 3] = bad
        return h, d

    _refused(capsys, _args(_data(tmp_path, mutate=mutate), tmp_path), "row 11 (line 12), tag 'y1'")


def test_refuses_row_with_wrong_column_count(tmp_path, capsys):
    data = _data(tmp_path)
    lines = data.read_text().splitlines()
    lines[7] = lines[7] + ",1.0"
    data.write_text("\n".join(lines) + "\n")
    _refused(capsys, _args(data, tmp_path), "line 8")


def test_refuses_declared_channels_not_matching_columns(tmp_path, capsys):
    _refused(capsys, _args(_data(tmp_path), tmp_path, "--inputs", "5"), "--inputs: inputs = 5")
    _refused(capsys, _args(_data(tmp_path), tmp_path, "--inputs", "u1,u9"), "--inputs: inputs:")
    _refused(capsys, _args(_data(tmp_path), tmp_path, "--inputs", "u1,", "--outputs", "y1"),
             "--inputs must be a count or comma-separated tag names")


def test_tags_and_counts_select_the_channels_whatever_the_column_order(tmp_path):
    """A header u1,y1,u2,y2 read by tag names (or by the u*/y* default) gives the estimate of the ordered file
    bitwise; counts take the first value columns."""
    ref = _data(tmp_path, name="ref.csv")
    mixed = _data(tmp_path, name="mixed.csv", mutate=lambda h, d: (["t_min", "u1", "y1", "u2", "y2"], d[:, [0, 1, 3,
                                                                                                           2, 4]]))
    outs = {}
    for key, data, extra in (("ref", ref, ()), ("default", mixed, ()),
                             ("tags", mixed, ("--inputs", "u1,u2", "--outputs", "y1,y2")),
                             ("counts", ref, ("--inputs", "2", "--outputs", "2"))):
        assert main(["estimate", "frf", str(data), "--period", str(NS), "--out", str(tmp_path / key), *extra]) == 0
        outs[key] = json.loads((tmp_path / key / "frf.json").read_text())
    for key in ("default", "tags", "counts"):
        assert outs[key]["response"] == outs["ref"]["response"], key
    assert outs["tags"]["input_names"] == ["u1", "u2"] and outs["tags"]["output_names"] == ["y1", "y2"]


def test_time_column_rules_name_the_column_and_the_option(tmp_path, capsys):
    """T is the step of the whole time column: a non-uniform column is refused naming the row, a constant one
    naming the column (not --T), and a --T that disagrees with it naming --T."""
    def shifted(h, d):
        d = d.copy()
        d[7, 0] += 0.5
        return h, d

    _refused(capsys, _args(_data(tmp_path, mutate=shifted), tmp_path), "the time column 't_min' is not uniform: row 8")
    _refused(capsys, _args(_data(tmp_path, mutate=lambda h, d: (h, np.column_stack([np.full(len(d), 3.0),
                                                                                      d[:, 1:]]))), tmp_path),
             "DATA: " + str(tmp_path / "data.csv") + ": the time column 't_min' is constant (3.0 on every row)")
    _refused(capsys, _args(_data(tmp_path), tmp_path, "--T", "2.0"), "--T: T = 2.0 disagrees with the time column")


def test_refuses_requested_line_without_power(tmp_path, capsys):
    data = _data(tmp_path)
    # zippered ns = 6 on 2 inputs excites bins 1..12; bin 30 carries no power
    _refused(capsys, _args(data, tmp_path, "--lines", "1,2,30"), "--lines: no input has power on requested line")


def test_refuses_bad_period(tmp_path, capsys):
    data = _data(tmp_path)
    args = _args(data, tmp_path)
    args[args.index("--period") + 1] = "1"
    _refused(capsys, args, "--period: period must be an integer")


def test_spa_and_arx_methods_write_frf_json(tmp_path: Path) -> None:
    """The spa and arx methods run on the same periodic record and its excited lines.  The ARX(2, 10, 1)
    of noise-free Shell data has a regressor without full rank (full 2x2 A), so the record carries a
    little output noise.  Tolerances on the rms relative error: arx < 0.2; spa < 0.4 (measured 0.32 at L = 60:
    on a zippered multisine each bin carries one input, so the lag window smears neighbouring bins of the
    other input into Phi_u and Phi_yu, a bias that no L removes on this short grid)."""
    def noisy(h, d):
        d = d.copy()
        d[:, 3:] += 0.01 * np.random.default_rng(1).standard_normal(d[:, 3:].shape)
        return h, d

    data = _data(tmp_path, cycles=20, mutate=noisy)
    for method, extra, tol in (("spa", ["--lags", "60"], 0.4), ("arx", ["--na", "2", "--nb", "10"], 0.2)):
        out = tmp_path / method
        assert main(["estimate", "frf", str(data), "--period", str(NS), "--method", method, "--out", str(out),
                     *extra]) == 0
        d = json.loads((out / "frf.json").read_text())
        f = FrequencyResponse.from_dict(d)
        assert d["method"] == method and f.indices.tolist() == list(range(1, 13))
        truth = shell_fractionator().line_response(f.indices, NS, T)
        assert f.defined.all()
        rms = np.sqrt(np.mean(np.abs(f.response - truth) ** 2) / np.mean(np.abs(truth) ** 2))
        assert rms < tol, (method, rms)


def test_spa_needs_lags(tmp_path, capsys):
    _refused(capsys, _args(_data(tmp_path), tmp_path, "--method", "spa"), "--lags: --method spa needs")


def test_spa_and_arx_refuse_the_same_bad_records(tmp_path, capsys):
    data = _data(tmp_path, mutate=lambda h, d: (h, d[:-3]))
    _refused(capsys, _args(data, tmp_path, "--method", "spa", "--lags", "20"), "not a whole number of periods")
    _refused(capsys, _args(_data(tmp_path), tmp_path, "--method", "arx", "--lines", "40"),
             "--lines: no input has power on requested line")


def _signal_json(tmp_path: Path) -> Path:
    from crident.io import write_json

    path = tmp_path / "signal.json"
    write_json(path, {"layout": layouts.zippered(2, NS, T, ns=6).to_dict()})
    return path


def test_layout_from_signal_json(tmp_path: Path) -> None:
    data = _data(tmp_path, cycles=5)
    out = tmp_path / "out"
    assert main(["estimate", "frf", str(data), "--period", str(NS), "--skip-cycles", "3", "--layout",
                 str(_signal_json(tmp_path)), "--out", str(out)]) == 0
    f = FrequencyResponse.from_dict(json.loads((out / "frf.json").read_text()))
    lay = layouts.zippered(2, NS, T, ns=6)
    for j in range(2):
        assert np.array_equal(f.defined[:, 0, j], np.isin(f.indices, lay.excited_indices(j)))
    assert f.relative_error(shell_fractionator().line_response(f.indices, NS, T)) < 1e-10


def test_refuses_input_without_power_on_a_layout_line(tmp_path, capsys):
    def zero_u2(h, d):
        d = d.copy()
        d[:, 2] = 0.0
        return h, d

    data = _data(tmp_path, mutate=zero_u2)
    for method in (["--method", "etfe"], ["--method", "arx"]):
        _refused(capsys, _args(data, tmp_path, "--layout", str(_signal_json(tmp_path)), *method),
                 "--layout: input u2 has no power on line 2")


def test_failed_arx_solve_is_reported_with_its_status(tmp_path, capsys):
    """Noise-free Shell data and ARX(2, 10, 1) with full 2x2 A matrices: the regressor lacks full rank."""
    out = tmp_path / "out"
    code = main(["estimate", "frf", str(_data(tmp_path)), "--period", str(NS), "--method", "arx",
                 "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "the arx fit failed" in err and "status 'failed'" in err and "rank" in err, err
    assert not out.exists()
