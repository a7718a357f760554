"""crident.io: the one writer of signals.csv and JSON (repr-exact, atomic, NaN policy), used by every command."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import crident.commands.design as design_cmd
import crident.commands.signal as signal_cmd
import crident.reproduce.common as common
from crident import io
from crident.cli import main
from crident.errors import InputError


def test_csv_is_repr_exact_and_ordered(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    sig = {"z": rng.normal(size=(9, 1)) * 1e-7, "r": rng.normal(size=(9, 2)), "y": rng.normal(size=(9, 2)) * 1e5,
           "u": rng.normal(size=9) / 3.0}
    p = io.write_signals_csv(tmp_path / "a" / "signals.csv", 0.1, sig)
    header, data = io.read_signals_csv(p)
    assert header == ["k", "t_min", "u1", "y1", "y2", "r1", "r2", "z1"]
    np.testing.assert_array_equal(data[:, 0], np.arange(9))
    np.testing.assert_array_equal(data[:, 1], np.arange(9) * 0.1)  # the float k*T itself, not a rounding
    expected = np.column_stack([sig["u"], sig["y"], sig["r"], sig["z"]])
    np.testing.assert_array_equal(data[:, 2:], expected)  # bit-exact round trip
    first = p.read_text().splitlines()[1].split(",")
    assert first[2] == format(float(sig["u"][0]), ".17g")


def test_csv_refuses_nan_and_mismatched_lengths(tmp_path: Path) -> None:
    u = np.ones((5, 2))
    u[3, 1] = np.inf
    with pytest.raises(ValueError, match=r"column u2 .*inf.* k = 3"):
        io.write_signals_csv(tmp_path / "signals.csv", 1.0, {"u": u})
    with pytest.raises(ValueError, match=r"signal 'y' has 4 samples, expected 5"):
        io.write_signals_csv(tmp_path / "signals.csv", 1.0, {"u": np.ones((5, 1)), "y": np.ones((4, 1))})
    assert list(tmp_path.iterdir()) == []  # nothing written, no temporary left behind


def test_writes_are_atomic(tmp_path: Path) -> None:
    p = tmp_path / "signals.csv"
    io.write_signals_csv(p, 1.0, {"u": np.zeros((3, 1))})
    before = p.read_bytes()
    with pytest.raises(TypeError):
        io.atomic_write_text(p, 12345)  # type: ignore[arg-type]  # fails inside the write
    assert p.read_bytes() == before  # the old complete file is still there
    assert sorted(x.name for x in tmp_path.iterdir()) == ["signals.csv"]  # no temporary file left


def test_json_maps_nonfinite_to_null_and_keeps_floats_exact(tmp_path: Path) -> None:
    x = 0.1 + 0.2
    obj = {"a": np.float64(x), "b": [np.nan, np.inf, -np.inf], "c": np.arange(3), "d": np.bool_(True),
           "e": tmp_path, "f": (1, 2)}
    p = io.write_json(tmp_path / "o.json", obj)
    back = json.loads(p.read_text())
    assert back["a"] == x and back["b"] == [None, None, None] and back["c"] == [0, 1, 2]
    assert back["d"] is True and back["e"] == str(tmp_path) and back["f"] == [1, 2]
    assert "NaN" not in p.read_text() and "Infinity" not in p.read_text()


def test_ensure_dir_refuses_a_file_in_the_way(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError, match=r"--out: .*file.* is not a folder"):
        io.ensure_dir(f)
    assert io.ensure_dir(tmp_path / "a" / "b").is_dir()


def test_one_writer_for_every_command(tmp_path: Path) -> None:
    # the duplicates are gone: the commands and the reproductions call crident.io
    assert not hasattr(design_cmd, "write_signals") and not hasattr(signal_cmd, "_finite")
    assert common.write_signals_csv is io.write_signals_csv and common.write_json is io.write_json
    assert common.read_signals_csv is io.read_signals_csv
    spec = tmp_path / "s.toml"
    spec.write_text("[signal]\nlayout = 'zippered'\nchannels = 2\nNs = 40\nT = 0.3\nns = 4\nna = 2\n")
    assert main(["signal", str(spec), "--out", str(tmp_path / "o")]) == 0
    _, data = io.read_signals_csv(tmp_path / "o" / "signals.csv")
    # byte for byte what crident.io writes for the same samples
    assert (tmp_path / "o" / "signals.csv").read_text() == io.signals_csv_text(0.3, {"u": data[:, 2:]})
    info = json.loads((tmp_path / "o" / "signal.json").read_text())
    assert info["T"] == 0.3 and math.isfinite(info["metrics"]["u1"]["CF"])


def test_layering_of_spec_and_io() -> None:
    code = ("import sys, crident.formulations.spec, crident.io, crident.signals.spec; "
            "bad = [m for m in sys.modules if m.startswith(('crident.commands', 'crident.cli', 'crident.solvers', "
            "'crident.reproduce'))]; print(bad)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
    code = ("import sys, crident.io, crident.signals.spec; "
            "print([m for m in sys.modules if m.startswith('crident.formulations')])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "[]", r.stderr
