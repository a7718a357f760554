"""Tests of ``crident guideline`` (crident/commands/guideline.py) through crident.cli.main."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from crident.cli import main

SHELL = ["--tau-low", "48", "--tau-high", "74", "--alpha", "2", "--beta", "3", "--channels", "2"]


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_zippered_json(capsys):
    out = _json(capsys, ["guideline", "--kind", "zippered", *SHELL, "--T", "4", "--json"])
    assert (out["ns"], out["Ns"], out["T"]) == (10, 698, 4.0)  # Table 1
    assert out["w_low"] == pytest.approx(1 / 222) and out["w_high"] == pytest.approx(2 / 48)
    assert "D" not in out and "T_sw" not in out
    names = [q["name"] for q in out["inequalities"]]
    assert "(2.42) (1+delta) w_high/w_low <= ns+delta" in names
    assert all(q["holds"] for q in out["inequalities"])
    assert all(set(q) == {"name", "lhs", "rhs", "holds"} for q in out["inequalities"])


def test_shifted_and_prbs_json(capsys):
    out = _json(capsys, ["guideline", "--kind", "shifted", *SHELL, "--T", "4", "--json"])
    assert (out["Ns"], out["D"], out["ns"]) == (350, 175, 10)  # Table 1
    out = _json(capsys, ["guideline", "--kind", "prbs", *SHELL, "--T", "4", "--json"])
    assert (out["T_sw"], out["nr"], out["Ns"], out["D"]) == (64.0, 5, 496, 248)  # Table 1
    assert out["ns"] is None


def test_delta_and_fixed_Ns_options(capsys):
    out = _json(capsys, ["guideline", "--kind", "zippered", *SHELL, "--T", "4", "--Ns", "800", "--json"])
    assert out["Ns"] == 800 and out["inputs"]["Ns"] == 800
    out = _json(capsys, ["guideline", "--kind", "zippered", *SHELL, "--T", "4", "--delta", "1", "--json"])
    assert out["inputs"]["delta"] == 1
    # (2.44): Ns >= 2 pi m (1+delta)/(w_low T) doubles with delta = 1
    assert out["Ns"] >= 2 * 697


def test_table_output(capsys):
    assert main(["guideline", "--kind", "prbs", *SHELL, "--T", "4"]) == 0
    text = capsys.readouterr().out
    assert "T_sw (min)" in text and "64" in text and "496" in text
    assert "(2.86) 2 pi beta tau_H/T_sw <= 2^nr - 1" in text


def test_infeasible_request_exits_2(capsys):
    assert main(["guideline", "--kind", "zippered", *SHELL, "--T", "80", "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "(2.43) T <= pi/w_high fails: 80 > 75.398" in captured.err


def test_bad_input_exits_2(capsys):
    argv = ["guideline", "--kind", "zippered", "--tau-low", "0", "--tau-high", "74", "--alpha", "2",
            "--beta", "3", "--channels", "2"]
    assert main(argv) == 2
    assert "tau_L must be finite and > 0" in capsys.readouterr().err


def test_help_via_subprocess():
    # the console script installed beside this interpreter (not whichever ``crident`` PATH finds first);
    # fall back to the module
    exe = Path(sys.executable).with_name("crident")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "crident.cli"]
    proc = subprocess.run([*cmd, "guideline", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for flag in ("--kind", "--tau-low", "--tau-high", "--alpha", "--beta", "--channels", "--delta",
                 "--T", "--Ns", "--json"):
        assert flag in proc.stdout
