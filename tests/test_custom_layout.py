"""Custom layouts: arbitrary lines and amplitudes from Python (custom, from_lines) and TOML (layout = "custom")."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from crident.formulations.spec import formulation_from_spec

from crident.cli import main
from crident.errors import InputError
from crident.signals.layouts import custom, from_lines
from crident.signals.synthesis import schroeder_phases


def test_custom_spectrum_is_exactly_the_lines() -> None:
    L = custom(32, 0.5, [{"index": 3, "amplitude": 1.0, "channels": [0]},
                         {"index": 5, "amplitude": [0.5, 0.25], "channels": [0, 1], "offset": [0.0, np.pi / 2]},
                         {"index": 7, "amplitude": 2.0, "channels": [1]}], channels=2)
    assert (L.kind, L.channels, L.n_lines) == ("custom", 2, 3)
    ph = np.array([0.3, -1.0, 2.0])
    x = L.synthesize(ph)
    X = np.fft.rfft(x, axis=0) * 2 / 32  # cosine amplitude and phase per bin
    expect = np.zeros((17, 2), dtype=complex)
    expect[3, 0] = np.exp(0.3j)
    expect[5, 0] = 0.5 * np.exp(-1.0j)
    expect[5, 1] = 0.25 * np.exp(1j * (-1.0 + np.pi / 2))
    expect[7, 1] = 2.0 * np.exp(2.0j)
    np.testing.assert_allclose(X, expect, atol=1e-13)
    # the same signals directly in time: u_c(k) = sum a cos(w k T + phi + theta)
    k = np.arange(32)
    u1 = np.cos(2 * np.pi * 3 * k / 32 + 0.3) + 0.5 * np.cos(2 * np.pi * 5 * k / 32 - 1.0)
    np.testing.assert_allclose(x[:, 0], u1, atol=1e-13)


def test_from_lines_equals_custom_and_defaults_to_one_channel() -> None:
    a = from_lines(40, 1.0, [2, 4, 9], [1.0, 0.5, 0.1])
    b = custom(40, 1.0, [{"index": i, "amplitude": v, "channels": [0]} for i, v in ((2, 1.0), (4, 0.5), (9, 0.1))])
    assert a == b and a.channels == 1
    c = from_lines(40, 1.0, [2, 4], [1.0, [0.5, 0.5]], channels=[1, [0, 1]], offsets=[0.0, [0.0, 1.0]])
    assert c.channels == 2 and c.lines[1].offset == (0.0, 1.0)
    # a line without channels drives every channel
    d = custom(40, 1.0, [{"index": 3, "amplitude": 1.0}], channels=3)
    np.testing.assert_allclose(d.synthesize()[:, 0], d.synthesize()[:, 2])


@pytest.mark.parametrize(("lines", "kw", "pattern"), [
    ([{"index": 0, "amplitude": 1.0}], {}, r"lines\[0\]\.index: must lie in 1\.\.Ns/2-1"),
    ([{"index": 16, "amplitude": 1.0}], {}, r"lines\[0\]\.index: must lie in 1\.\.Ns/2-1 .* got 16"),
    ([{"index": 2.0, "amplitude": 1.0}], {}, r"lines\[0\]\.index: must be an integer"),
    ([{"index": 3, "amplitude": 1.0}, {"index": 4, "amplitude": -0.1}], {}, r"lines\[1\]\.amplitude: must be >= 0"),
    ([{"index": 3, "amplitude": float("nan")}], {}, r"lines\[0\]\.amplitude: must be finite"),
    ([{"index": 3, "amplitude": [1.0, 2.0], "channels": [0]}], {}, r"lines\[0\]\.amplitude: .*one value per channel"),
    ([{"index": 3, "amplitude": 1.0, "channels": [2]}], {"channels": 2}, r"lines\[0\]\.channels: channel 2 is outside"),
    ([{"index": 3, "amplitude": 1.0, "channels": [0, 0]}], {}, r"lines\[0\]\.channels: repeated"),
    ([{"index": 3, "amplitude": 1.0}, {"index": 3, "amplitude": 2.0}], {}, r"lines\[1\]: harmonic 3 on channel 0"),
    ([{"index": 3, "amplitude": 1.0, "colour": 1}], {}, r"lines\[0\]\.colour: unknown key"),
    ([{"amplitude": 1.0}], {}, r"lines\[0\]\.index: missing"),
    ([], {}, r"lines: a custom layout needs at least one line"),
])
def test_custom_validation(lines: list, kw: dict, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        custom(32, 1.0, lines, **kw)


def test_from_lines_lengths_must_agree() -> None:
    with pytest.raises(InputError, match=r"amplitudes: must have one entry per line \(2 indices\), got 1"):
        from_lines(32, 1.0, [1, 2], [1.0])


CUSTOM_PAIRS = """
[signal]
layout = "custom"
Ns = 48
T = 2.0
channels = 2
lines = [[1, 1.0, 0], [2, 1.0, 1], [3, 0.5], [7, 0.1, [0]]]
phases = "schroeder"
"""

CUSTOM_TABLES = """
[signal]
layout = "custom"
Ns = 48
T = 2.0
channels = 2
phases = "schroeder"
[[signal.lines]]
index = 1
amplitude = 1.0
channels = [0]
[[signal.lines]]
index = 2
amplitude = 1.0
channels = [1]
[[signal.lines]]
index = 3
amplitude = 0.5
[[signal.lines]]
index = 7
amplitude = 0.1
channels = [0]
"""


@pytest.mark.parametrize("body", [CUSTOM_PAIRS, CUSTOM_TABLES], ids=["pairs", "tables"])
def test_custom_toml_via_signal_cli(tmp_path: Path, body: str) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(body)
    assert main(["signal", str(spec), "--out", str(tmp_path / "o")]) == 0
    data = np.loadtxt(tmp_path / "o" / "signals.csv", delimiter=",", skiprows=1)
    L = from_lines(48, 2.0, [1, 2, 3, 7], [1.0, 1.0, [0.5, 0.5], 0.1], channels=[0, 1, [0, 1], 0])
    np.testing.assert_array_equal(data[:, 2:], L.synthesize(schroeder_phases(L)))
    info = json.loads((tmp_path / "o" / "signal.json").read_text())
    assert info["layout"]["kind"] == "custom" and len(info["layout"]["lines"]) == 4


def test_custom_toml_errors_name_the_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(CUSTOM_PAIRS.replace("[7, 0.1, [0]]", "[30, 0.1, [0]]"))
    assert main(["signal", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "signal.lines[3].index: must lie in 1..Ns/2-1" in capsys.readouterr().err
    spec.write_text(CUSTOM_PAIRS.replace("[3, 0.5]", "[3]"))
    assert main(["signal", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "signal.lines[2]: must be [index, amplitude]" in capsys.readouterr().err
    spec.write_text(CUSTOM_PAIRS.replace("Ns = 48", "ns = 4"))
    assert main(["signal", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "signal: key 'ns' does not apply to layout 'custom'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_custom_layout_in_a_design_spec() -> None:
    doc = tomllib.loads(CUSTOM_PAIRS + '\n[objective]\nkind = "crest-factor"\n')
    F, kw = formulation_from_spec(doc)
    L = F.signal.layout
    assert L.kind == "custom" and L.n_lines == 4 and L.channels == 2
    np.testing.assert_array_equal(kw["x0"]["u.phase"], schroeder_phases(L))
