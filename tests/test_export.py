"""The export for a plant's control system (crident.export): CSV and MAT read back, fades, refusals, the CLI."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.io as sio
from crident.formulations.spec import export_from_spec, formulation_from_spec

from crident.cli import main
from crident.errors import InputError
from crident.export import PARTS, fade_envelope, plant_export, write_export

NS, M, T = 24, 3, 2.5
NAMES = ["FIC-101", "TIC-7", "PC 3"]
UNITS = ["kg/h", "degC", "bar(g)"]
OFFSET = np.array([1250.0, 351.25, -4.5])
SCALE = np.array([40.0, 0.125, -3.0])


@pytest.fixture
def design() -> np.ndarray:
    return np.random.default_rng(7).normal(size=(NS, M))


def test_csv_and_mat_read_back_to_the_design_in_engineering_units(design: np.ndarray, tmp_path: Path) -> None:
    ex = plant_export(design, T, names=NAMES, units=UNITS, offset=OFFSET.tolist(), scale=SCALE.tolist(),
                      fade=1, cycles=2)
    csv, mat = write_export(ex, tmp_path, "test1")
    assert (csv.name, mat.name) == ("test1.csv", "test1.mat")
    N = (2 + 2) * NS
    expected_test = np.tile(OFFSET + SCALE * design, (2, 1))  # independent of the envelope code
    df = pd.read_csv(csv)
    assert list(df.columns) == ["k", "t_min", "part"] + [f"{n} [{u}]" for n, u in zip(NAMES, UNITS, strict=True)]
    vals = df.iloc[:, 3:].to_numpy()
    assert vals.shape == (N, M)
    np.testing.assert_array_equal(df["k"].to_numpy(), np.arange(N))
    np.testing.assert_allclose(df["t_min"].to_numpy(), np.arange(N) * T, rtol=0, atol=1e-12)
    assert list(df["part"]) == ["fade-in"] * NS + ["test"] * 2 * NS + ["fade-out"] * NS
    test = vals[(df["part"] == "test").to_numpy()]
    np.testing.assert_allclose(test, expected_test, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vals, ex.values, rtol=1e-12, atol=1e-12)

    d = sio.loadmat(mat)
    np.testing.assert_allclose(d["values"], vals, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d["values"][d["part"][:, 0] == 1], expected_test, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(d["design"], design)
    np.testing.assert_array_equal(d["offset"][0], OFFSET)
    np.testing.assert_array_equal(d["scale"][0], SCALE)
    np.testing.assert_allclose(d["t_min"][:, 0], np.arange(N) * T, rtol=0, atol=1e-12)
    assert [str(x[0]) for x in d["names"].ravel()] == NAMES
    assert [str(x[0]) for x in d["units"].ravel()] == UNITS
    assert [str(x[0]) for x in d["part_names"].ravel()] == list(PARTS)
    assert (float(d["T"][0, 0]), int(d["Ns"][0, 0]), int(d["fade"][0, 0]), int(d["cycles"][0, 0])) == (T, NS, 1, 2)
    # the design in deviation units back from the test part: (value - offset) / scale
    np.testing.assert_allclose((d["values"][NS:2 * NS] - OFFSET) / SCALE, design, rtol=1e-12, atol=1e-12)


def test_fades_start_and_end_at_the_steady_state_with_zero_moves(design: np.ndarray) -> None:
    ex = plant_export(design, T, offset=OFFSET.tolist(), scale=SCALE.tolist(), fade=2, cycles=1)
    v = ex.values
    assert v.shape == (5 * NS, M)
    np.testing.assert_array_equal(v[0], OFFSET)  # the first sample is the steady state: a zero move into it
    np.testing.assert_array_equal(v[-1], OFFSET)  # and the last: a zero move back to it
    steady = np.vstack([OFFSET, v, OFFSET])
    moves = np.diff(steady, axis=0)
    np.testing.assert_array_equal(moves[0], 0.0)
    np.testing.assert_array_equal(moves[-1], 0.0)
    # the test part is the design, the faded parts the design times an envelope in [0, 1]
    F = 2 * NS
    np.testing.assert_array_equal(v[F:F + NS], OFFSET + SCALE * design)
    w_in = (v[:F] - OFFSET) / (SCALE * np.tile(design, (2, 1)))
    w_out = (v[F + NS:] - OFFSET) / (SCALE * np.tile(design, (2, 1)))
    np.testing.assert_allclose(w_in, np.tile(w_in[:, :1], (1, M)), atol=1e-12)  # one envelope for all channels
    w = w_in[:, 0]
    assert w[0] == 0.0 and np.all(np.diff(w) > 0) and w[-1] < 1.0
    np.testing.assert_allclose(w[F // 2], 0.5, atol=1e-12)  # sin(pi/4)^2: half way up at half the fade
    np.testing.assert_allclose(w_out[:, 0], w[::-1], atol=1e-12)  # the fade-out mirrors the fade-in
    # no fade: the design itself, repeated
    plain = plant_export(design, T, cycles=3)
    np.testing.assert_array_equal(plain.values, np.tile(design, (3, 1)))
    np.testing.assert_array_equal(plain.part, np.ones(3 * NS))


def test_fade_envelope_is_smooth_and_exact_at_the_ends() -> None:
    w, part = fade_envelope(10, 1, 2)
    assert w.size == 40 and w[0] == 0.0 and w[-1] == 0.0
    np.testing.assert_array_equal(w[10:30], 1.0)
    np.testing.assert_array_equal(part, [0] * 10 + [1] * 20 + [2] * 10)
    # sin^2 ramp: the envelope's own moves are largest mid-fade and vanish at the ends (smooth)
    dw = np.diff(w[:11])
    assert dw[0] < dw[4] and dw[-1] < dw[4]


def test_a_result_exports_with_its_T_and_channel_names_and_a_failed_one_is_refused(tmp_path: Path) -> None:
    from crident.solvers import solve

    spec = {"signal": {"layout": "zippered", "channels": 2, "Ns": 20, "T": 3.0, "ns": 4,
                       "amplitude": 0.5},
            "solver": {"name": "ipopt"}}
    f, kw = formulation_from_spec(spec)
    res = solve(f, **kw)
    assert res.ok
    ex = plant_export(res, offset=[5.0, 6.0], fade=1)
    assert ex.T == 3.0 and ex.names == ["u1", "u2"] and ex.signal == "u"
    np.testing.assert_allclose(ex.test_values(), 5.0 + np.array([0.0, 1.0]) + res.signals["u"], rtol=0, atol=1e-12)
    with pytest.raises(InputError, match=r"^signal: the design has no signal 'y'"):
        plant_export(res, signal="y")
    failed = dataclasses.replace(res, feasible=False)
    with pytest.raises(InputError, match=r"^design: the Result is not a verified optimal design"):
        plant_export(failed)


@pytest.mark.parametrize(("kwargs", "pattern"), [
    ({"T": None}, r"^T: the sampling time"),
    ({"T": -1.0}, r"^T must be > 0"),
    ({"offset": [1.0, 2.0]}, r"^offset: must be a scalar or one value per channel \(3\)"),
    ({"offset": [1.0, float("nan"), 2.0]}, r"^offset\[1\] must be finite"),
    ({"scale": [1.0, 0.0, 2.0]}, r"^scale: must be nonzero"),
    ({"scale": float("inf")}, r"^scale must be finite"),
    ({"names": ["a", "a", "b"]}, r"^names: channel names must be distinct"),
    ({"names": ["a", "b,c", "d"]}, r"^names\[1\]: must be a non-empty text without comma"),
    ({"names": ["a", "b"]}, r"^names: must be a list of 3 strings"),
    ({"units": ["kg", "m"]}, r"^units: must be a string or a list of 3 strings"),
    ({"units": ["kg", 3, "m"]}, r"^units\[1\]: must be a string"),
    ({"fade": -1}, r"^fade\b"),
    ({"fade": 1.5}, r"^fade\b"),
    ({"cycles": 0}, r"^cycles\b"),
    ({"cycles": 10**30}, r"^cycles\b"),
    ({"fade": 10**6}, r"^fade, cycles: .* at most 10000000"),
    ({"signal": ""}, r"^signal: must be a signal name"),
])
def test_refusals_name_the_parameter(design: np.ndarray, kwargs: dict, pattern: str) -> None:
    kw = {"T": T, **kwargs}
    with pytest.raises(InputError, match=pattern):
        plant_export(design, kw.pop("T"), **kw)


def test_refusals_of_the_design_and_the_writer(design: np.ndarray, tmp_path: Path) -> None:
    bad = design.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match=r"^design"):
        plant_export(bad, T)
    with pytest.raises(InputError, match=r"^signal: the design has no signal 'u'"):
        plant_export({"r": design}, T)
    with pytest.raises(InputError, match=r"^stem: "):
        write_export(plant_export(design, T), tmp_path, "../x")
    with pytest.raises(InputError, match=r"^export: must be a PlantExport"):
        write_export(design, tmp_path)  # type: ignore[arg-type]
    assert not list(tmp_path.iterdir())  # nothing written by a refusal


def test_spec_export_table_is_checked_before_the_solve() -> None:
    base = {"signal": {"layout": "flat", "channels": 1, "Ns": 20, "T": 1.0, "ns": 3}}
    assert export_from_spec(base) is None
    opts = export_from_spec({**base, "export": {"units": "kg/h", "fade": 1}})
    assert opts == {"signal": "u", "units": "kg/h", "offset": 0.0, "scale": 1.0, "fade": 1, "cycles": 1,
                    "stem": "export"}
    for table, pattern in [({"fades": 1}, r"^export\.fades: unknown key"),
                           ({"fade": -1}, r"^export\.fade: must be >= 0"),
                           ({"cycles": 0}, r"^export\.cycles: must be >= 1"),
                           ({"signal": "y"}, r"^export\.signal: unknown value 'y'; allowed: u"),
                           ({"stem": ".hidden"}, r"^export\.stem: must be a plain file name"),
                           ({"offset": "ten"}, r"^export\.offset: must be a number"),
                           ({"names": ["a", "b"]}, r"^export\.names: must be a list of 1 strings"),
                           ({"scale": 0.0}, r"^export\.scale: must be nonzero"),
                           ({"offset": [1.0, 2.0]}, r"^export\.offset: must be a scalar or one value per channel")]:
        with pytest.raises(InputError, match=pattern):
            formulation_from_spec({**base, "export": table})


LOOP_SPEC = """
[plant]
name = "model0"
[signal]
layout = "zippered"
channels = 2
Ns = 40
T = 15.0
ns = 5
amplitude = 0.1
[loop]
decoupler = "steady-state"
[loop.controller]
kind = "pi"
lambda = 25.0
tau = 75.0
[objective]
signals = ["u", "y"]
[[limits]]
kind = "move"
signal = "u"
max = 0.5
[solver]
name = "ipopt"
[export]
names = ["FC1", "FC2"]
units = "kg/h"
offset = [10.0, 20.0]
scale = [2.0, 4.0]
fade = 1
cycles = 2
stem = "dcs"
"""


def test_design_command_writes_the_export_of_the_loops_setpoints(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "loop.toml"
    spec.write_text(LOOP_SPEC)
    out = tmp_path / "out"
    assert main(["design", str(spec), "--out", str(out)]) == 0
    assert "export for the control system" in capsys.readouterr().out
    sig = pd.read_csv(out / "signals.csv")
    r = sig[["r1", "r2"]].to_numpy()  # a closed-loop design exports the reference (setpoints) by default
    df = pd.read_csv(out / "dcs.csv")
    test = df[df["part"] == "test"][["FC1 [kg/h]", "FC2 [kg/h]"]].to_numpy()
    np.testing.assert_allclose(test, np.tile([10.0, 20.0] + np.array([2.0, 4.0]) * r, (2, 1)), rtol=1e-12, atol=1e-12)
    d = sio.loadmat(out / "dcs.mat")
    np.testing.assert_allclose(d["values"], df.iloc[:, 3:].to_numpy(), rtol=1e-12, atol=1e-12)
    assert str(d["signal"][0]) == "r"
    np.testing.assert_array_equal(d["values"][0], [10.0, 20.0])
    np.testing.assert_array_equal(d["values"][-1], [10.0, 20.0])
    import json
    names = {f["name"] for f in json.loads((out / "manifest.json").read_text())["files"]}
    assert {"dcs.csv", "dcs.mat", "signals.csv", "design.json"} <= names
