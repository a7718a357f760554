"""The same seed gives bitwise the same files: ``crident signal`` and ``crident design`` run twice."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from specs import PLANT_HEAD

from crident.cli import main

DESIGN = PLANT_HEAD + """
[objective]
kind = "crest-factor"
signals = ["u", "y"]

[[limits]]
kind = "move"
signal = "y"
max = 2.0

[solver]
name = "{solver}"
starts = 3
seed = 11
"""

TIMING = ("seconds", "solve_seconds", "compile_seconds", "time", "build_seconds", "nl_seconds")


def _strip(obj: object) -> object:
    """The JSON without wall-clock fields (the only thing allowed to differ between two runs)."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMING and not k.startswith("t_")}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


@pytest.mark.parametrize("solver", ["ipopt", "polya-ipopt"])
def test_design_twice_with_one_seed_gives_the_same_bytes(tmp_path: Path, solver: str) -> None:
    spec = tmp_path / "d.toml"
    spec.write_text(DESIGN.format(solver=solver))
    for run in ("a", "b"):
        assert main(["design", str(spec), "--out", str(tmp_path / run)]) == 0
    a, b = tmp_path / "a", tmp_path / "b"
    assert (a / "signals.csv").read_bytes() == (b / "signals.csv").read_bytes()
    ja, jb = (json.loads((d / "design.json").read_text()) for d in (a, b))
    assert _strip(ja) == _strip(jb)


def test_signal_twice_with_one_seed_gives_the_same_bytes(tmp_path: Path) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text('[signal]\nlayout = "zippered"\nchannels = 2\nNs = 64\nT = 1.0\nns = 8\nhf = 0.1\n'
                    'phases = "random"\nseed = 5\n')
    for run in ("a", "b"):
        assert main(["signal", str(spec), "--out", str(tmp_path / run)]) == 0
    for name in ("signals.csv", "signal.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
