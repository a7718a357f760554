"""``crident signal SPEC.toml --out DIR`` end to end, through crident.cli.main."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from crident.cli import main
from crident.signals.layouts import modified_zippered, shifted, zippered
from crident.signals.metrics import crest_factor, max_move, signal_metrics
from crident.signals.synthesis import random_phases, schroeder_phases


def run(tmp_path: Path, body: str, name: str = "spec") -> tuple[int, Path]:
    spec = tmp_path / f"{name}.toml"
    spec.write_text(body)
    out = tmp_path / f"out_{name}"
    return main(["signal", str(spec), "--out", str(out)]), out


def read_csv(out: Path) -> tuple[list[str], np.ndarray]:
    lines = (out / "signals.csv").read_text().splitlines()
    return lines[0].split(","), np.loadtxt(out / "signals.csv", delimiter=",", skiprows=1, ndmin=2)


def test_modified_zippered_spec(tmp_path: Path) -> None:
    code, out = run(tmp_path, """
[signal]
layout = "modified-zippered"
channels = 2
Ns = 210
T = 15.0
ns = 26
na = 26
gamma = 64.5
direction = [1.0, 1.0]
hf = 0.1
phases = "schroeder"
""")
    assert code == 0
    header, data = read_csv(out)
    assert header == ["k", "t_min", "u1", "u2"]
    assert data.shape == (210, 4)  # exactly one period
    np.testing.assert_array_equal(data[:, 0], np.arange(210))
    np.testing.assert_allclose(data[:, 1], 15.0 * np.arange(210))
    L = modified_zippered(2, 210, 15.0, 26, na=26, gamma=64.5, direction=[1.0, 1.0], hf=0.1)
    np.testing.assert_allclose(data[:, 2:], L.synthesize(schroeder_phases(L)), rtol=1e-14, atol=1e-12)
    info = json.loads((out / "signal.json").read_text())
    assert info["layout"]["kind"] == "modified-zippered" and info["layout"]["meta"]["ns_prime"] == 17
    for c in range(2):
        exc = info["excited"][c]
        assert exc["channel"] == f"u{c + 1}"
        assert sorted({r["index"] for r in exc["lines"]}) == L.excited_indices(c).tolist()
        shared = [r for r in exc["lines"] if r["shared"]]
        assert len(shared) == 34 and all(r["role"] == "correlated" for r in shared)
        m = info["metrics"][f"u{c + 1}"]
        assert m["CF"] == pytest.approx(crest_factor(data[:, 2 + c]), rel=1e-12)
        assert m["max_dx"] == pytest.approx(max_move(data[:, 2 + c]), rel=1e-12)
        assert set(m) == {"CF", "PIPS", "max_dx", "max", "min", "f"}


def test_zippered_random_phases_reproducible(tmp_path: Path) -> None:
    body = """
[signal]
layout = "zippered"
channels = 3
Ns = 120
T = 2.0
ns = 6
delta = 1
na = 4
hf = 0.2
lf = 0.3
phases = "random"
seed = 12
suppress = [5]
"""
    c1, o1 = run(tmp_path, body, "a")
    c2, o2 = run(tmp_path, body, "b")
    assert c1 == c2 == 0
    _, d1 = read_csv(o1)
    _, d2 = read_csv(o2)
    np.testing.assert_array_equal(d1, d2)
    L = zippered(3, 120, 2.0, 6, delta=1, na=4, hf=0.2, lf=0.3, suppress=[5])
    np.testing.assert_allclose(d1[:, 2:], L.synthesize(random_phases(L, 12)), atol=1e-12)
    X = np.abs(np.fft.rfft(d1[:, 2:], axis=0))
    assert np.max(X[::5]) < 1e-9 * np.max(X)  # multiples of 5 suppressed (row 0 is DC)


def test_shifted_and_flat_specs(tmp_path: Path) -> None:
    code, out = run(tmp_path, """
[signal]
layout = "shifted"
channels = 2
Ns = 350
T = 4.0
ns = 20
shift = 175
hf = 0.0
""", "sh")
    assert code == 0
    _, d = read_csv(out)
    np.testing.assert_allclose(d[:, 3], np.roll(d[:, 2], 175), atol=1e-9)
    L = shifted(2, 350, 4.0, 20, D=175, hf=0.0)
    info = json.loads((out / "signal.json").read_text())
    assert info["layout"]["meta"]["D"] == 175
    assert [r["index"] for r in info["excited"][1]["lines"]] == L.excited_indices(1).tolist()
    code, out = run(tmp_path, "[signal]\nlayout = 'flat'\nNs = 69\nT = 1.0\nns = 10\nphases = 'zero'\n", "fl")
    assert code == 0
    _, d = read_csv(out)
    assert d.shape == (69, 3)
    assert json.loads((out / "signal.json").read_text())["metrics"]["u1"]["CF"] == pytest.approx(np.sqrt(20))


def test_prbs_spec(tmp_path: Path) -> None:
    prbs = pytest.importorskip("crident.signals.prbs")
    if not hasattr(prbs, "prbs_signal"):
        pytest.skip("prbs_signal not available yet")
    code, out = run(tmp_path, """
[signal]
layout = "prbs"
channels = 2
T = 4.0
nr = 5
switch = 16
shift = 248
amplitude = 0.5
""")
    assert code == 0
    header, d = read_csv(out)
    assert header == ["k", "t_min", "u1", "u2"] and d.shape == ((2**5 - 1) * 16, 4)
    np.testing.assert_allclose(np.abs(d[:, 2:]), 0.5)
    np.testing.assert_allclose(d[:, 3], np.roll(d[:, 2], 248))
    info = json.loads((out / "signal.json").read_text())
    assert info["metrics"]["u1"]["CF"] == pytest.approx(1.0)
    assert info["metrics"]["u1"] == pytest.approx(signal_metrics(d[:, 2])[0])


@pytest.mark.parametrize(
    "body,needle",
    [
        ("[signal]\nlayout = 'flat'\nNs = 64\nT = 1.0\nns = 5\ncolour = 'red'\n",
         "signal.colour: unknown key; allowed: layout, channels, ns, Ns, T, delta"),  # key first, as design
        ("[signal]\nlayout = 'chirp'\nNs = 64\nT = 1.0\nns = 5\n",
         "unknown layout 'chirp' for key 'layout'; allowed layouts: flat, notch, zippered, "
         "modified-zippered, shifted, prbs"),
        ("[signal]\nlayout = 'flat'\nNs = 64\nT = 1.0\nns = 5\ngamma = 2.0\n",
         "key 'gamma' does not apply to layout 'flat'"),
        ("[signal]\nlayout = 'zippered'\nNs = 64\nT = 1.0\n", "layout 'zippered' needs the key 'ns'"),
        ("[signal]\nlayout = 'flat'\nNs = 64\nT = 1.0\nns = 5\nphases = 'guillaume'\n",
         "key 'phases' must be one of zero, schroeder, random"),
        ("[other]\nx = 1\n", "must contain a [signal] table"),
        ("[signal]\nlayout = 'zippered'\nchannels = 2\nNs = 20\nT = 1.0\nns = 8\nna = 3\n",
         "m*(delta+ns+na) <= Ns/2"),
        ("[signal]\nlayout = 'modified-zippered'\nchannels = 2\nNs = 60\nT = 1.0\nns = 6\n"
         "direction = [1.0]\n",
         "direction must have one entry per channel"),
        ("[signal]\nlayout = 'notch'\nchannels = 2\nNs = 60\nT = 1.0\nns = 6\ndelta = 1\nlf = 0.1\n",
         "key 'channels' must be 1"),
        # the types are checked by the same schema as in design specs (key first)
        ("[signal]\nlayout = 'flat'\nNs = 64.0\nT = 1.0\nns = 5\n", "signal.Ns: must be an integer, got float 64.0"),
        ("[signal]\nlayout = 'prbs'\nT = 0.0\nnr = 5\nswitch = 2\n", "signal.T: must be > 0, got 0.0"),
        ("[signal]\nlayout = 'flat'\nNs = 64\nT = 1.0\nns = 5\nphases = 'schroeder-weighted'\nseed = 'a'\n",
         "signal.seed: must be an integer, got string 'a'"),
        ("[signal]\nlayout = \n", "not a valid TOML file"),
    ],
)
def test_bad_specs_are_refused(tmp_path: Path, capsys, body: str, needle: str) -> None:
    code, out = run(tmp_path, body)
    assert code == 2
    assert needle in capsys.readouterr().err
    assert not (out / "signals.csv").exists()


def test_allowed_keys_are_the_union_of_layout_keys() -> None:
    from crident.commands.signal import ALLOWED_KEYS, KEYS_BY_LAYOUT

    assert set(ALLOWED_KEYS) == {k for ks in KEYS_BY_LAYOUT.values() for k in ks}
    assert len(set(ALLOWED_KEYS)) == len(ALLOWED_KEYS)


def test_missing_spec_file(tmp_path: Path, capsys) -> None:
    assert main(["signal", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_the_signal_example_of_the_design_spec_runs_as_crident_signal(tmp_path: Path) -> None:
    # crident.signals.spec and crident signal refer to this one example (Table 2, case 3) for [signal]
    import textwrap
    import tomllib

    from crident.formulations import spec as S

    block = S.__doc__.split("reads::\n", 1)[1].split("\nTables and keys", 1)[0]
    sig = tomllib.loads(textwrap.dedent(block))["signal"]
    assert sig.pop("free") == "phases"
    body = "[signal]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in sig.items())
    code, out = run(tmp_path, body)
    assert code == 0
    layout = modified_zippered(2, 210, 15.0, 26, na=26, gamma=64.5, direction=[1.0, 1.0], hf=0.1,
                               coefficient="power", amplitude=0.001655)
    header, data = read_csv(out)
    assert header == ["k", "t_min", "u1", "u2"] and data.shape == (210, 4)
    np.testing.assert_allclose(data[:, 2:], layout.synthesize(schroeder_phases(layout)), rtol=0, atol=1e-12)
