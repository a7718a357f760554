"""Bad input to every command: exit code 2, one line naming the parameter or the path, no traceback, no files.

Each case runs ``crident.cli.main(argv)`` in-process (an argparse refusal is a ``SystemExit(2)``); a few run
the real console command in a subprocess.  The last tests check that the accepted neighbours of the refused
values give correct results.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crident import io
from crident.cli import main

FLAT = 'layout = "flat"\nT = 1.0\nNs = 16\nns = 3\n'
PRBS = 'layout = "prbs"\nT = 4.0\nnr = 3\nswitch = 2\n'
DESIGN = "[signal]\n" + FLAT + "\n"
GUIDE = ["--kind", "zippered", "--tau-low", "48", "--tau-high", "74", "--alpha", "2", "--beta", "3",
         "--channels", "2"]


def _g(**change: str) -> list[str]:
    """The guideline arguments with some values replaced (``tau_low="0"`` -> ``--tau-low 0``)."""
    argv = list(GUIDE)
    for k, v in change.items():
        opt = "--" + k.replace("_", "-")
        if opt in argv:
            argv[argv.index(opt) + 1] = v
        else:
            argv += [opt, v]
    return ["guideline", *argv]


# (id, argv, pattern): guideline takes no files
GUIDELINE = [
    ("tau-low-0", _g(tau_low="0"), r"--tau-low: tau_L must be finite and > 0"),
    ("tau-low-nan", _g(tau_low="nan"), r"--tau-low: tau_L"),
    ("tau-low-inf", _g(tau_low="inf"), r"--tau-low: tau_L"),
    ("tau-low-above-high", _g(tau_low="80"), r"--tau-low: tau_L must not exceed tau_H"),
    ("tau-high-neg", _g(tau_high="-74"), r"tau_H"),
    ("alpha-0", _g(alpha="0"), r"--alpha: alpha must be finite and > 0"),
    ("beta-neg", _g(beta="-3"), r"--beta: beta must be finite and > 0"),
    ("channels-0", _g(channels="0"), r"--channels: m \(number of input channels\)"),
    ("delta-neg", _g(delta="-1"), r"--delta: delta"),
    ("T-0", _g(T="0"), r"--T: T must be finite and > 0"),
    ("T-nan", _g(T="nan"), r"--T: T must be finite"),
    ("T-above-nyquist", _g(T="100"), r"--T: T = 100 .*\(2\.43\)"),
    ("Ns-1", _g(Ns="1"), r"--Ns: Ns \(samples per period\) must be an integer >= 2"),
    ("tau-low-text", _g(tau_low="abc"), r"argument --tau-low: invalid float value: 'abc'"),
    ("Ns-float", _g(Ns="2.5"), r"argument --Ns: invalid int value: '2.5'"),
    ("kind-unknown", _g(kind="chirp"), r"argument --kind: invalid choice: 'chirp'"),
]

# (id, [signal] body, pattern)
SIGNAL = [
    ("prbs-T-string", PRBS.replace("T = 4.0", 'T = "4"'), r"signal\.T: must be a number, got string '4'"),
    ("prbs-T-zero", PRBS.replace("T = 4.0", "T = 0.0"), r"signal\.T: must be > 0"),
    ("prbs-T-neg", PRBS.replace("T = 4.0", "T = -4"), r"signal\.T: must be > 0"),
    ("prbs-T-nan", PRBS.replace("T = 4.0", "T = nan"), r"signal\.T: must be finite"),
    ("prbs-T-inf", PRBS.replace("T = 4.0", "T = inf"), r"signal\.T: must be finite"),
    ("prbs-T-missing", PRBS.replace("T = 4.0\n", ""), r"layout 'prbs' needs the key 'T'"),
    ("prbs-nr-string", PRBS.replace("nr = 3", 'nr = "3"'), r"signal\.nr: must be an integer, got string"),
    ("prbs-nr-bool", PRBS.replace("nr = 3", "nr = true"), r"signal\.nr: must be an integer, got boolean"),
    ("prbs-nr-float", PRBS.replace("nr = 3", "nr = 3.0"), r"signal\.nr: must be an integer, got float"),
    ("prbs-nr-1", PRBS.replace("nr = 3", "nr = 1"), r"\bnr\b.*must be in 2\.\.32"),
    ("prbs-nr-40", PRBS.replace("nr = 3", "nr = 40"), r"\bnr\b.*must be in 2\.\.32"),
    ("prbs-switch-0", PRBS.replace("switch = 2", "switch = 0"), r"switch"),
    ("prbs-switch-string", PRBS.replace("switch = 2", 'switch = "2"'), r"signal\.switch: must be an integer"),
    ("prbs-shift-neg", PRBS + "channels = 2\nshift = -3\n", r"\bD must be >= 0"),
    ("prbs-amplitude-string", PRBS + 'amplitude = "big"\n', r"signal\.amplitude: must be a number"),
    ("prbs-amplitude-nan", PRBS + "amplitude = nan\n", r"signal\.amplitude: must be finite"),
    ("prbs-channels-0", PRBS + "channels = 0\n", r"signal\.channels: must be >= 1"),
    ("prbs-seed", PRBS + "seed = 1\n", r"key 'seed' does not apply to layout 'prbs'"),
    ("prbs-datetime-seed", PRBS + "seed = 1979-05-27T07:32:00Z\n", r"signal\.seed: must be an integer, got datetime"),
    ("seed-datetime", FLAT + 'phases = "random"\nseed = 1979-05-27T07:32:00Z\n',
     r"signal\.seed: must be an integer, got datetime"),
    ("seed-date", FLAT + 'phases = "random"\nseed = 1979-05-27\n', r"signal\.seed: must be an integer, got date"),
    ("seed-neg", FLAT + 'phases = "random"\nseed = -1\n', r"signal\.seed: must be >= 0, got -1"),
    ("seed-float", FLAT + 'phases = "random"\nseed = 1.5\n', r"signal\.seed: must be an integer, got float 1\.5"),
    ("Ns-float", FLAT.replace("Ns = 16", "Ns = 16.0"), r"signal\.Ns: must be an integer, got float"),
    ("Ns-neg", FLAT.replace("Ns = 16", "Ns = -16"), r"\bNs\b.*must be >= 2"),
    ("Ns-huge", FLAT.replace("Ns = 16", "Ns = 10000000000000"), r"\bNs\b.*2\*\*31"),
    ("ns-0", FLAT.replace("ns = 3", "ns = 0"), r"\bns must be >= 1"),
    ("hf-inf", FLAT + "hf = inf\n", r"signal\.hf: must be finite"),
    ("amplitude-neg", FLAT + "amplitude = -1.0\n", r"\bamplitude must be finite and > 0"),
    ("phases-unknown", FLAT + 'phases = "clever"\n', r"key 'phases' must be one of"),
    ("suppress-neg", FLAT + "suppress = [-1]\n", r"\bsuppress must hold integers >= 2"),
    ("direction-string", 'layout = "modified-zippered"\nchannels = 2\nT = 1.0\nNs = 64\nns = 4\n'
     'direction = ["a", 1.0]\n', r"signal\.direction\[0\]: must be a number"),
    ("snow-reversed", 'layout = "zippered"\nchannels = 2\nT = 1.0\nNs = 64\nns = 4\nna = 4\nsnow = [2.0, 1.0]\n',
     r"\bsnow bounds must satisfy"),
    ("flat-two-channels", FLAT + "channels = 2\n", r"key 'channels' must be 1"),
    ("layout-unknown", FLAT.replace('"flat"', '"chirp"'), r"unknown layout 'chirp'"),
    ("key-unknown", FLAT + "colour = 1\n", r"signal\.colour: unknown key"),
    ("custom-index-nyquist", 'layout = "custom"\nT = 1.0\nNs = 32\nlines = [[40, 1.0]]\n',
     r"signal\.lines\[0\]\.index: must lie in 1\.\.Ns/2-1"),
    ("custom-amplitude-nan", 'layout = "custom"\nT = 1.0\nNs = 32\nlines = [[3, nan]]\n',
     r"signal\.lines\[0\]\.amplitude: must be finite"),
    ("custom-channel-table", 'layout = "custom"\nT = 1.0\nNs = 32\nlines = [[3, 1.0, {a = 1}]]\n',
     r"signal\.lines\[0\]\.channels"),
]

# (id, design spec text, extra argv, pattern)
DESIGN_CASES = [
    ("tol-0", DESIGN + "[solver]\ntol = 0.0\n", [], r"solver\.tol: must be > 0"),
    ("tol-nan", DESIGN + "[solver]\ntol = nan\n", [], r"solver\.tol: must be finite"),
    ("tol-inf", DESIGN + "[solver]\ntol = inf\n", [], r"solver\.tol: must be finite"),
    ("tol-string", DESIGN + '[solver]\ntol = "small"\n', [], r"solver\.tol: must be a number"),
    ("starts-0", DESIGN + "[solver]\nstarts = 0\n", [], r"solver\.starts: must be >= 1"),
    ("starts-bool", DESIGN + "[solver]\nstarts = true\n", [], r"solver\.starts: must be an integer, got boolean"),
    ("starts-float", DESIGN + "[solver]\nstarts = 2.0\n", [], r"solver\.starts: must be an integer, got float"),
    ("seed-neg", DESIGN + "[solver]\nseed = -1\n", [], r"solver\.seed: must be >= 0"),
    ("seed-date", DESIGN + "[solver]\nseed = 1979-05-27\n", [], r"solver\.seed: must be an integer, got date"),
    ("name-unknown", DESIGN + '[solver]\nname = "cplex"\n', [], r"solver\.name: unknown value 'cplex'"),
    ("options-not-table", DESIGN + "[solver]\noptions = 3\n", [], r"solver\.options: must be a table"),
    ("option-table", DESIGN + '[solver.options]\n"ipopt.max_iter" = {a = 1}\n', [],
     r"solver\.options\.ipopt\.max_iter: must be a string, number or boolean"),
    ("option-date", DESIGN + "[solver.options]\nwhen = 1979-05-27\n", [], r"solver\.options\.when: .*got date"),
    ("option-array-of-tables", DESIGN + "[solver.options]\nx = [{a = 1}]\n", [], r"solver\.options\.x\[0\]:"),
    ("solver-key-unknown", DESIGN + "[solver]\nthreads = 4\n", [], r"solver\.threads: unknown key"),
    ("limit-max-nan", DESIGN + '[[limits]]\nkind = "move"\nsignal = "u"\nmax = nan\n', [],
     r"limits\[0\]\.max: must be finite"),
    ("limit-max-neg", DESIGN + '[[limits]]\nkind = "move"\nsignal = "u"\nmax = -1.0\n', [],
     r"limits\[0\]\.max: must be >= 0"),
    ("limit-upper-inf", DESIGN + '[[limits]]\nkind = "amplitude"\nsignal = "u"\nupper = inf\n', [],
     r"limits\[0\]\.upper: must be finite"),
    ("limit-lower-above-upper", DESIGN + '[[limits]]\nkind = "amplitude"\nsignal = "u"\nlower = 1.0\nupper = 0.5\n',
     [], r"limits\[0\]: .*lower .* exceeds upper"),
    ("limit-y-without-plant", DESIGN + '[[limits]]\nkind = "move"\nsignal = "y"\nmax = 1.0\n', [],
     r"limits\[0\]\.signal: a limit on 'y' needs a \[plant\]"),
    ("limit-kind-missing", DESIGN + '[[limits]]\nsignal = "u"\nmax = 1.0\n', [], r"limits\[0\]\.kind: missing"),
    ("limit-per-channel-count", DESIGN + '[[limits]]\nkind = "move"\nsignal = "u"\nmax = [1.0, 2.0]\n', [],
     r"limits\[0\]\.max: must be a scalar or one value per channel \(1\)"),
    ("objective-unknown", DESIGN + '[objective]\nkind = "fastest"\n', [], r"objective\.kind: unknown value"),
    ("free-unknown", DESIGN.replace("ns = 3\n", 'ns = 3\nfree = "all"\n'), [], r"signal\.free: unknown value 'all'"),
    ("prbs-refused", "[signal]\n" + PRBS, [], r"signal\.layout: 'prbs' has no phases to optimise"),
    ("table-unknown", DESIGN + "[plot]\nx = 1\n", [], r"plot: unknown table"),
    ("no-signal", "[solver]\nstarts = 1\n", [], r"signal: the spec needs a \[signal\] table"),
    ("loop-without-plant", DESIGN + '[loop.controller]\nkind = "pi"\nlambda = 25.0\ntau = 75.0\n', [],
     r"loop: a closed-loop design needs the \[plant\] table"),
    ("loop-controller-unknown", '[plant]\nname = "model0"\n' + DESIGN.replace("layout = ", "channels = 2\nlayout = ")
     .replace('"flat"', '"zippered"') + '[loop.controller]\nkind = "lqr"\n', [],
     r"loop\.controller\.kind: unknown kind 'lqr'; allowed: pi, mpc"),
    ("export-fade-neg", DESIGN + "[export]\nfade = -1\n", [], r"export\.fade: must be >= 0"),
    ("export-key-unknown", DESIGN + '[export]\nunit = "kg/h"\n', [], r"export\.unit: unknown key"),
    ("cli-starts-0", DESIGN, ["--starts", "0"], r"--starts: must be an integer >= 1, got 0"),
    ("cli-seed-neg", DESIGN, ["--seed", "-1"], r"--seed: must be an integer >= 0, got -1"),
    ("cli-solver-unknown", DESIGN, ["--solver", "gurobi"], r"--solver: unknown value 'gurobi'"),
    ("cli-starts-text", DESIGN, ["--starts", "many"], r"argument --starts: invalid int value: 'many'"),
]

# (id, argv after "reproduce", pattern); {out} and {file} are replaced
REPRODUCE = [
    ("starts-0", ["table1", "--quick", "--out", "{out}", "--starts", "0"], r"--starts: must be an integer >= 1"),
    ("seed-neg", ["table2", "--quick", "--out", "{out}", "--seed", "-2"], r"--seed: must be an integer >= 0"),
    ("table-unknown", ["table9", "--out", "{out}"], r"argument table: invalid choice: 'table9'"),
    ("starts-text", ["table1", "--out", "{out}", "--starts", "x"], r"argument --starts: invalid int value"),
    ("out-missing", ["table1"], r"the following arguments are required: --out"),
    ("out-a-file", ["table1", "--quick", "--out", "{file}"], r"--out: {file} is not a folder \(it is a file\)"),
    ("out-under-a-file", ["gamma-ranges", "--out", "{file}/sub"], r"--out: {file}/sub is not a folder \(a file is"),
]


def _run(argv: list[str], capsys: pytest.CaptureFixture) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses the command line
        code = exc.code
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err + cap.out
    return code, cap.err


def _refused(code: int, err: str, pattern: str) -> None:
    assert code == 2, err
    assert re.search(pattern, err), (pattern, err)
    assert err.strip().count("\n") == 0 or "usage:" in err  # one line (argparse adds its usage line)


@pytest.mark.parametrize("argv, pattern", [c[1:] for c in GUIDELINE], ids=[c[0] for c in GUIDELINE])
def test_guideline(argv: list[str], pattern: str, capsys: pytest.CaptureFixture) -> None:
    code, err = _run(argv, capsys)
    _refused(code, err, pattern)


@pytest.mark.parametrize("body, pattern", [c[1:] for c in SIGNAL], ids=[c[0] for c in SIGNAL])
def test_signal(body: str, pattern: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec, out = tmp_path / "s.toml", tmp_path / "out"
    spec.write_text("[signal]\n" + body)
    code, err = _run(["signal", str(spec), "--out", str(out)], capsys)
    _refused(code, err, pattern)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]  # nothing written, no temporaries


@pytest.mark.parametrize("text, extra, pattern", [c[1:] for c in DESIGN_CASES], ids=[c[0] for c in DESIGN_CASES])
def test_design(text: str, extra: list[str], pattern: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec, out = tmp_path / "d.toml", tmp_path / "out"
    spec.write_text(text)
    code, err = _run(["design", str(spec), "--out", str(out), *extra], capsys)
    _refused(code, err, pattern)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.toml"]


@pytest.mark.parametrize("argv, pattern", [c[1:] for c in REPRODUCE], ids=[c[0] for c in REPRODUCE])
def test_reproduce(argv: list[str], pattern: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    sub = {"{out}": str(tmp_path / "out"), "{file}": str(f)}
    argv = ["reproduce", *(sub.get(a, a.replace("{file}", str(f))) for a in argv)]
    code, err = _run(argv, capsys)
    _refused(code, err, pattern.replace("{file}", re.escape(str(f))))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"] and f.read_text() == "x"


# ------------------------------------------------------------------------------------ output places
def _places(tmp_path: Path) -> dict[str, tuple[str, str]]:
    """Bad output places and bad spec paths: (the argument, the expected message)."""
    f = tmp_path / "file"
    f.write_text("x")
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    return {
        "out-a-file": (str(f), rf"--out: {re.escape(str(f))} is not a folder \(it is a file\)"),
        "out-under-a-file": (str(f / "a" / "b"), rf"--out: {re.escape(str(f))}/a/b is not a folder \(a file is in"),
        "out-unwritable": ("/sys/crident-out", r"--out: the folder /sys is not writable"),
        "spec-a-folder": (str(folder), rf"{re.escape(str(folder))}: is a folder, not a spec file"),
        "spec-missing": (str(tmp_path / "nope.toml"), r"nope\.toml: no such spec file"),
        "spec-bad-toml": ("BAD", r"not a valid TOML file"),
        "spec-not-utf8": ("BIN", r"not a valid TOML file"),
    }


@pytest.mark.parametrize("command", ["signal", "design"])
@pytest.mark.parametrize("case", ["out-a-file", "out-under-a-file", "out-unwritable", "spec-a-folder",
                                  "spec-missing", "spec-bad-toml", "spec-not-utf8"])
def test_output_places_and_spec_paths(command: str, case: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    if case == "out-unwritable" and not Path("/sys").is_dir():
        pytest.skip("needs the read-only /sys of Linux")
    good = tmp_path / "good.toml"
    good.write_text("[signal]\n" + FLAT)
    value, pattern = _places(tmp_path)[case]
    if value == "BAD":
        value = str(tmp_path / "bad.toml")
        Path(value).write_text("[signal\nlayout = flat\n")
    elif value == "BIN":
        value = str(tmp_path / "bin.toml")
        Path(value).write_bytes(b"[signal]\nlayout = \"\xff\xfe\"\n")
    spec, out = (value, str(tmp_path / "out")) if case.startswith("spec") else (str(good), value)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, err = _run([command, spec, "--out", out], capsys)
    _refused(code, err, pattern)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_reproduce_unwritable_out(capsys: pytest.CaptureFixture) -> None:
    if not Path("/sys").is_dir():
        pytest.skip("needs the read-only /sys of Linux")
    code, err = _run(["reproduce", "gamma-ranges", "--out", "/sys/crident-out"], capsys)
    _refused(code, err, r"--out: the folder /sys is not writable")


@pytest.mark.parametrize("args, pattern", [
    (["signal", "{spec}", "--out", "{file}"], r"--out: .*file is not a folder"),
    (["design", "{spec}", "--out", "{out}", "--starts", "0"], r"--starts: must be an integer >= 1"),
    (["reproduce", "table1", "--out", "{file}/x"], r"--out: .*file/x is not a folder"),
], ids=["signal-out-file", "design-starts", "reproduce-out-under-file"])
def test_console_command_in_a_subprocess(args: list[str], pattern: str, tmp_path: Path) -> None:
    spec, f = tmp_path / "s.toml", tmp_path / "file"
    spec.write_text("[signal]\n" + FLAT)
    f.write_text("x")
    sub = {"{spec}": str(spec), "{file}": str(f), "{out}": str(tmp_path / "out"), "{file}/x": f"{f}/x"}
    r = subprocess.run([sys.executable, "-m", "crident.cli", *(sub.get(a, a) for a in args)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stdout == ""
    assert re.search(pattern, r.stderr) and r.stderr.count("\n") == 1, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "s.toml"]


# ------------------------------------------------------------------------------ accepted neighbours
def test_prbs_with_an_integer_T_is_accepted_and_exact(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec, out = tmp_path / "s.toml", tmp_path / "out"
    spec.write_text("[signal]\n" + PRBS.replace("T = 4.0", "T = 4") + "channels = 2\nshift = 7\n")
    assert main(["signal", str(spec), "--out", str(out)]) == 0
    header, data = io.read_signals_csv(out / "signals.csv")
    assert header == ["k", "t_min", "u1", "u2"] and data.shape == (14, 4)  # (2**3 - 1) * 2 samples
    np.testing.assert_array_equal(data[:, 1], 4.0 * data[:, 0])
    np.testing.assert_array_equal(data[:, 3], np.roll(data[:, 2], 7))  # channel 2 is channel 1 shifted by D
    assert set(np.abs(data[:, 2:]).ravel()) == {1.0}
    man = io.read_manifest(out)
    assert man["complete"] and [f["name"] for f in man["files"]] == ["signal.json", "signals.csv"]


def test_seed_zero_and_random_phases_repeat(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text("[signal]\n" + FLAT + 'phases = "random"\nseed = 0\n')
    assert main(["signal", str(spec), "--out", str(tmp_path / "a")]) == 0
    assert main(["signal", str(spec), "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "signals.csv").read_bytes() == (tmp_path / "b" / "signals.csv").read_bytes()


def test_design_accepts_scalar_and_array_options_and_a_finite_tol(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture) -> None:
    spec, out = tmp_path / "d.toml", tmp_path / "out"
    spec.write_text(DESIGN + '[solver]\nname = "ipopt"\nstarts = 1\ntol = 1e-4\n'
                    '[solver.options]\n"ipopt.max_iter" = 200\n"ipopt.print_level" = 0\n'
                    '[[limits]]\nkind = "amplitude"\nsignal = "u"\nlower = -2.0\nupper = 2.0\n')
    code = main(["design", str(spec), "--out", str(out)])
    doc = json.loads((out / "design.json").read_text())
    assert code == 0 and doc["tol"] == 1e-4 and doc["solve"]["options"] == {"ipopt.max_iter": 200,
                                                                              "ipopt.print_level": 0}
    _, data = io.read_signals_csv(out / "signals.csv")
    assert np.all(np.abs(data[:, 2]) <= 2.0 + 1e-4)



# ----------------------------------------------------------------------------------------------- crident monitor
MONITOR = [  # (id, how the spec text changes, extra arguments, a session saved first, pattern)
    ("bad-T", ("T = 1.0", "T = -1.0"), [], False, r"session\.T must be > 0"),
    ("unknown-plant", ('name = "siso_table10"', 'name = "nope"'), [], False, r"plant\.name must be one of"),
    ("user-source", ('name = "siso_table10"', 'source = "user"'), [], False, r"plant\.source: 'user' sessions"),
    ("force-alone", None, ["--force"], False, r"--force: only with --resume"),
    ("cycles-zero", None, ["--cycles", "0"], False, r"--cycles must be an integer >= 1"),
    ("resume-nothing", None, ["--resume"], False, r"holds no session to resume"),
    ("exists", None, [], True, r"holds a session already .*--resume"),
    ("changed-spec", ("ns = 5\n\n", "ns = 6\n\n"), ["--resume"], True,
     r"differs from the session's saved spec in stages\[0\]\.signal\.ns"),
]


@pytest.mark.parametrize("change, extra, saved, pattern", [c[1:] for c in MONITOR], ids=[c[0] for c in MONITOR])
def test_monitor(change: tuple[str, str] | None, extra: list[str], saved: bool, pattern: str, tmp_path: Path,
                 capsys: pytest.CaptureFixture) -> None:
    from monitoring_specs import SISO

    spec, out = tmp_path / "m.toml", tmp_path / "out"
    spec.write_text(SISO)
    if saved:
        assert main(["monitor", str(spec), "--out", str(out), "--cycles", "1"]) == 0
        capsys.readouterr()
    before = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    if change is not None:
        assert change[0] in SISO
        spec.write_text(SISO.replace(change[0], change[1], 1))
    code, err = _run(["monitor", str(spec), "--out", str(out), *extra], capsys)
    _refused(code, err, pattern)
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == before  # nothing written


def test_monitor_refuses_a_corrupted_state_naming_its_path(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from monitoring_specs import SISO

    spec, out = tmp_path / "m.toml", tmp_path / "out"
    spec.write_text(SISO)
    assert main(["monitor", str(spec), "--out", str(out), "--cycles", "1"]) == 0
    state = out / "state.json"
    state.write_text(state.read_text()[:-40])
    code, err = _run(["monitor", str(spec), "--out", str(out), "--resume"], capsys)
    _refused(code, err, re.escape(str(state)) + ": truncated or corrupted")
