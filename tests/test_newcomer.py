"""The newcomer's path (issue 22): README's code runs as written, the spec example is feasible and its unscaled form
is refused before any solve, the feasibility pre-check is exact and never refuses a feasible design, the CLI's help
imports nothing heavy, ``crident design`` draws its progress bar on a terminal and says an infeasible design in one
line, bad inputs are refused by name, and a Ctrl-C during start-up prints no traceback."""

from __future__ import annotations

import doctest
import importlib
import json
import os
import re
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import spawn
from crident.formulations import AmplitudeLimit, CrestFactor, Formulation, LinearSteadyState, MoveLimit, Multisine
from crident.formulations import spec as spec_module
from crident.formulations.algebra import NumpyOps
from crident.formulations.precheck import InfeasibleLimits, check_limits, fixed_rms, unattainable_limits
from crident.plants import model0
from crident.solvers import solve
from specs import PLANT_HEAD

from crident.cli import main
from crident.errors import InputError
from crident.signals import layouts

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
       "OPENBLAS_NUM_THREADS": "1"}


def readme_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S)


def spec_example() -> str:
    """The TOML example of :mod:`crident.formulations.spec`'s docstring, as written."""
    doc = spec_module.__doc__
    body = doc[doc.index("    # min max_z"):doc.index("Tables and keys")]
    return textwrap.dedent(body)


# ------------------------------------------------------------------------------------------- README
@pytest.mark.parametrize("index", range(2))
def test_readme_python_block_runs_as_a_file(index: int, tmp_path: Path) -> None:
    blocks = readme_blocks()
    assert len(blocks) == 2
    script = tmp_path / f"readme_{index}.py"
    script.write_text(blocks[index], encoding="utf-8")
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=ENV, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Warning" not in r.stderr, r.stderr[-3000:]
    first = r.stdout.splitlines()[0].split()
    assert first[0] == "True"  # result.ok
    if index == 0:
        assert float(first[1]) <= 1e-6 and 1.0 <= float(first[2]) < 2.0 and r.stdout.splitlines()[1] == "ConcreteModel"
    else:
        assert r.stdout.strip() == "True ['e', 'r', 'u', 'y']"


def test_docstring_examples_run() -> None:
    found = 0
    for folder, package in (("crident", "crident"), ("formulations", "crident.formulations"),
                            ("solvers", "crident.solvers"), ("plants", "crident.plants")):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if ">>> " not in path.read_text(encoding="utf-8"):
                continue
            rel = path.relative_to(ROOT / folder).with_suffix("")
            name = ".".join([package, *rel.parts]).removesuffix(".__init__")
            res = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
            assert res.failed == 0, name
            found += res.attempted
    assert found >= 8  # crident.io's SessionDir and crident.signals.gamma's gamma_range examples at least


# ------------------------------------------------------------------------------ the spec example
def test_spec_example_builds_and_is_not_refused() -> None:
    f, kw = spec_module.formulation_from_spec(tomllib.loads(spec_example()))
    assert kw["solver"] == "ipopt" and kw["starts"] == 8
    assert unattainable_limits(f) == []
    ctx = f.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
    np.testing.assert_allclose(fixed_rms(ctx.signal_info["u"].lines), 0.985599 / 3.018388, rtol=2e-3)


def test_unscaled_spec_example_is_refused_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = spec_example().replace("amplitude = 0.001655", "")
    assert "amplitude =" not in text
    path = tmp_path / "case3.toml"
    path.write_text(text)
    t0 = time.perf_counter()
    code = main(["design", str(path), "--out", str(tmp_path / "out")])
    seconds = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2 and seconds < 5.0  # one Ipopt start alone takes longer; the full run took 34 minutes
    assert err.count("\n") == 1 and err.startswith("crident design: error: limits: limit_move_u (|du1| <= 0.5) "
                                                   "cannot hold for any phases")
    assert "rms(du1) = 194.8" in err and not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------- the pre-check
def _case3(max_du: float = 0.5, max_y: float = 0.5, max_dy: float = 0.5, scale: float = 0.001655) -> Formulation:
    L = layouts.modified_zippered(2, Ns=210, T=15.0, ns=26, na=26, gamma=64.5, direction=[1, 1], hf=0.1,
                                  coefficient="power").scaled(scale)
    return Formulation(Multisine(L), LinearSteadyState(model0()), CrestFactor(("y",)),
                       [MoveLimit("u", max_du), AmplitudeLimit("y", max_abs=max_y), MoveLimit("y", max_dy)])


def _signals(f: Formulation, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return f.evaluate(f.initial_point(rng)).signals


def test_fixed_rms_is_parseval_for_every_phase() -> None:
    f = _case3()
    ctx = f.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
    for seed in range(3):
        sig = _signals(f, seed)
        for s in ("u", "y"):
            x = sig[s]
            np.testing.assert_allclose(fixed_rms(ctx.signal_info[s].lines), np.sqrt(np.mean(x ** 2, axis=0)),
                                       rtol=1e-12)
            dx = x - np.roll(x, 1, axis=0)
            np.testing.assert_allclose(fixed_rms(ctx.signal_info[s].lines, moves=True),
                                       np.sqrt(np.mean(dx ** 2, axis=0)), rtol=1e-12)
            assert np.allclose(x.mean(axis=0), 0.0, atol=1e-12)


def test_precheck_never_refuses_a_point_that_meets_the_limits() -> None:
    x = _signals(_case3(), 7)
    du = np.abs(x["u"] - np.roll(x["u"], 1, axis=0)).max(axis=0)
    dy = np.abs(x["y"] - np.roll(x["y"], 1, axis=0)).max(axis=0)
    tight = _case3(max_du=list(du), max_y=list(np.abs(x["y"]).max(axis=0)), max_dy=list(dy))
    check_limits(tight)  # that very design meets them: no refusal
    lo, hi = x["y"].min(axis=0), x["y"].max(axis=0)
    L = tight.signal.layout
    asym = Formulation(Multisine(L), LinearSteadyState(model0()), CrestFactor(("y",)),
                       [AmplitudeLimit("y", lower=list(lo), upper=list(hi))])
    check_limits(asym)


def test_precheck_refuses_just_below_the_rms_and_names_the_bound() -> None:
    f = _case3()
    ctx = f.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
    ry = fixed_rms(ctx.signal_info["y"].lines)
    rdu = fixed_rms(ctx.signal_info["u"].lines, moves=True)
    check_limits(_case3(max_y=float(ry.max()) + 1e-4))  # y2 at its rms: not ruled out by this bound
    with pytest.raises(InfeasibleLimits, match=r"limit_abs_y \(\|y2\| <= 0\.37\) cannot hold .* rms\(y2\) = 0\.371"):
        check_limits(_case3(max_y=0.37, max_du=1.0, max_dy=1.0))
    with pytest.raises(InfeasibleLimits, match=r"limit_move_u \(\|du1\| <= 0\.3\) .* rms\(du1\) = 0\.3224") as e:
        check_limits(_case3(max_du=0.3, max_y=1.0, max_dy=1.0))
    assert [b.channel for b in e.value.bounds] == ["u1", "u2"] and e.value.bounds[0].rms == pytest.approx(rdu[0])
    assert isinstance(e.value, InputError)
    # a zero-mean signal cannot stay below a negative upper bound, and -lo*hi caps its variance
    L = f.signal.layout
    for kw, words in (({"upper": -0.01}, "takes both signs"), ({"lower": -0.1, "upper": 0.5}, "Bhatia-Davis")):
        g = Formulation(Multisine(L), LinearSteadyState(model0()), CrestFactor(("y",)), [AmplitudeLimit("y", **kw)])
        with pytest.raises(InfeasibleLimits, match=words):
            check_limits(g)


def test_precheck_skips_what_depends_on_the_phases() -> None:
    # free snow amplitudes: the power is not fixed, nothing is ruled out even for a tiny limit
    L = layouts.zippered(2, 64, 1.0, 8, na=4, hf=0.1, snow=(0.0, 1.0))
    g = Formulation(Multisine(L, free="phases+snow"), objective=CrestFactor(("u",)), limits=[MoveLimit("u", 1e-3)])
    assert unattainable_limits(g) == []


# ---------------------------------------------------------------------------- bad inputs to solve
def test_solve_refuses_none_unknown_x0_keys_and_too_many_starts() -> None:
    f = _case3()
    with pytest.raises(InputError, match="^formulation must be a crident.formulations.Formulation, got NoneType"):
        solve(None)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^x0: key 'u.phases' names no variable of the model; variables: u.phase"):
        solve(f, "ipopt", x0={"u.phases": np.zeros(52)})
    with pytest.raises(InputError, match=r"^x0\[1\]: key 'nope'"):
        solve(f, "ipopt", x0=[{"u.phase": np.zeros(52)}, {"nope": np.zeros(1)}])
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"^starts: 1000000000000 starts need an estimated .* GiB of start points"):
        solve(f, "ipopt", starts=10**12)
    assert time.perf_counter() - t0 < 5.0


def test_huge_starts_in_a_spec_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text(spec_example().replace("starts = 8", "starts = " + "1" + "0" * 30))
    assert main(["design", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("crident design: error: starts: 1" + "0" * 30 + " starts need")
    assert main(["design", str(path), "--out", str(tmp_path / "o"), "--starts", str(10**12)]) == 2
    assert "at most" in capsys.readouterr().err


# ------------------------------------------------------------------------------------ the command line
HELPS = [["--help"], ["design", "--help"], ["signal", "--help"], ["reproduce", "--help"], ["estimate", "--help"],
         ["estimate", "frf", "--help"], ["guideline", "--help"], ["monitor", "--help"], ["bench", "--help"]]
HEAVY = ("scipy", "casadi", "pyomo", "matplotlib", "crident.formulations", "crident.solvers", "crident.plants")


def test_help_imports_nothing_heavy() -> None:
    from crident.cli import COMMANDS

    assert set(COMMANDS) <= {a[0] for a in HELPS}, "every command's --help is checked"
    code = textwrap.dedent(f"""
        import contextlib, io, json, sys
        from crident.cli import main
        heavy = {HEAVY!r}
        out = {{}}
        for argv in {HELPS!r}:
            with contextlib.redirect_stdout(io.StringIO()) as buf:
                try:
                    main(argv)
                except SystemExit:
                    pass
            out[" ".join(argv)] = [m for m in sys.modules if m.split(".")[0] in heavy or m in heavy
                                   or any(m.startswith(h + ".") for h in heavy)]
            assert buf.getvalue(), argv
        print(json.dumps(out))
    """)
    r = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    loaded = json.loads(r.stdout)
    assert loaded == {" ".join(a): [] for a in HELPS}


def test_reproduce_help_is_plain_text_and_signal_help_lists_the_keys(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":func:" not in out and ":mod:" not in out
    assert re.search(r"^  table2 +Model0 open-loop designs", out, re.M)
    with pytest.raises(SystemExit):
        main(["signal", "--help"])
    out = capsys.readouterr().out
    from crident.signals.spec import SIGNAL_KEYS

    for key in [*SIGNAL_KEYS, "free"]:
        assert re.search(rf"^  {re.escape(key)} +\S", out, re.M), key


def test_signal_takes_a_design_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "case3.toml"
    path.write_text(spec_example())
    assert main(["signal", str(path), "--out", str(tmp_path / "sig")]) == 0
    info = json.loads((tmp_path / "sig" / "signal.json").read_text())
    assert "free" not in info["spec"] and info["Ns"] == 210
    x = np.loadtxt(tmp_path / "sig" / "signals.csv", delimiter=",", skiprows=1)[:, 2:]
    np.testing.assert_allclose(np.sqrt(np.mean(x ** 2, axis=0)), 0.985599 / 3.018388, rtol=2e-3)
    path.write_text(spec_example().replace('free = "phases"  ', 'free = "angles"  '))
    assert main(["signal", str(path), "--out", str(tmp_path / "sig2")]) == 2
    assert "signal.free" in capsys.readouterr().err


def test_estimate_frf_errors_begin_like_the_others(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["estimate", "frf", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith("crident estimate frf: error: ")


FAST = PLANT_HEAD + """free = "phases"

[objective]
kind = "crest-factor"
signals = ["y"]

[[limits]]
kind = "amplitude"
signal = "y"
max_abs = 1.3

[solver]
name = "ipopt"
starts = 2
seed = 0
"""


def test_design_draws_progress_on_a_terminal_only(tmp_path: Path) -> None:
    import fcntl
    import struct
    import termios

    from crident.commands.design import show_progress

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a terminal 120 columns wide
    try:
        with open(slave, "w", closefd=False) as tty, open(os.devnull, "w") as null:
            assert show_progress(None, tty) and not show_progress(None, null)
            assert not show_progress(False, tty) and show_progress(True, null)
        path = tmp_path / "fast.toml"
        path.write_text(FAST)
        cmd = [sys.executable, "-m", "crident.cli", "design", str(path), "--out"]
        p = subprocess.run([*cmd, str(tmp_path / "a")], env=ENV, stdout=subprocess.PIPE, stderr=slave,
                           timeout=300)
        assert p.returncode == 0
        os.set_blocking(master, False)
        drawn = b""
        with pytest.raises(BlockingIOError):
            while True:
                drawn += os.read(master, 65536)
        text = drawn.decode(errors="replace")
        assert "ipopt starts" in text and "2/2" in text and "iterations" in text and "<" in text  # tqdm: time left
        q = subprocess.run([*cmd, str(tmp_path / "b"), "--no-progress"], env=ENV, stdout=subprocess.PIPE,
                           stderr=slave, timeout=300)
        assert q.returncode == 0
        with pytest.raises(BlockingIOError):
            os.read(master, 65536)  # nothing drawn
    finally:
        os.close(master)
        os.close(slave)


def test_ctrl_c_during_start_up_prints_no_traceback(tmp_path: Path) -> None:
    path = tmp_path / "fast.toml"
    path.write_text(FAST)
    code = textwrap.dedent(f"""
        import os, signal, sys, threading
        from crident.cli import main   # the standard library only: main's imports come after the signal
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
        sys.exit(main(["design", {str(path)!r}, "--out", {str(tmp_path / 'o')!r}]))
    """)
    p = spawn([sys.executable, "-c", code], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err and err.count("\n") == 1 and "interrupted" in err, err


# ------------------------------------------------------------------------------------------- plots
def test_frf_phase_is_unwrapped_along_frequency() -> None:
    from crident.frequency import FrequencyResponse
    from crident.frequency.response import unwrapped_phase

    Ns, T, K, tau, theta = 400, 1.0, 2.0, 10.0, 12.0
    idx = np.arange(1, 120)
    w = 2 * np.pi * idx / (Ns * T)
    G = (K * np.exp(-1j * w * theta) / (1j * w * tau + 1))[:, None, None]
    defined = np.ones(G.shape, dtype=bool)
    defined[5:9] = False  # a gap: the unwrapping runs over the defined lines
    frf = FrequencyResponse(G, idx, Ns, T, defined)
    expected = -np.degrees(np.arctan(w * tau) + w * theta)  # the continuous phase of K e^(-theta s) / (tau s + 1)
    got = frf.phase_degrees()[:, 0, 0]
    assert expected.min() < -1000  # well past -180: the principal value would wrap several times
    np.testing.assert_allclose(got[defined[:, 0, 0]], expected[defined[:, 0, 0]], atol=1e-9)
    assert np.isnan(got[5:9]).all()
    wrapped = frf.phase_degrees(unwrap=False)[:, 0, 0]
    assert np.nanmax(np.abs(wrapped)) <= 180.0
    order = np.arange(idx.size)[::-1]  # the lines in any order give the same phases
    np.testing.assert_allclose(unwrapped_phase(G[order], w[order])[:, 0, 0], expected[order], atol=1e-9)


def test_table2_case_figure_shows_both_channels_and_labels_every_panel() -> None:
    from crident.reproduce import table2

    f = table2.formulation("case3")
    sig = f.evaluate(f.initial_point(np.random.default_rng(0))).signals
    fig = table2.signals_figure(table2.T, sig, "case3")
    try:
        fig.canvas.draw()
        axes = fig.axes
        assert len(axes) == 4 and all(ax.get_ylabel() for ax in axes)
        for ax in axes[0::2]:  # the time panels: channel 2 dashed, thinner, on top of channel 1
            one, two = ax.get_lines()[:2]
            assert one.get_linestyle() == "-" and two.get_linestyle() == "--"
            assert two.get_zorder() > one.get_zorder() and two.get_linewidth() < one.get_linewidth()
        for row in range(2):  # each legend outside every axes of its row: over no trace
            leg = axes[2 * row + 1].get_legend()
            box = leg.get_window_extent()
            assert [t.get_text() for t in leg.get_texts()] == [f"{'uy'[row]}1", f"{'uy'[row]}2"]
            assert all(box.x0 >= ax.get_window_extent().x1 for ax in axes[2 * row:2 * row + 2])
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_reproduction_bar_shows_what_runs_now() -> None:
    from crident import interrupt
    from crident.reproduce.common import progress_bar

    with progress_bar(True, 2, "table2", every=0.05) as bar, interrupt.activity("table2 case3"):
        with interrupt.activity("ipopt start 3 of 10"):
            deadline = time.monotonic() + 10
            while "ipopt start 3 of 10" not in str(bar.postfix) and time.monotonic() < deadline:
                time.sleep(0.02)
            assert "ipopt start 3 of 10" in str(bar.postfix)  # the case is not over, its start is shown
        bar.update(1)


def test_signals_figure_draws_into_given_axes_and_returns_their_figure() -> None:
    """Notebook use: the library's case figure takes a (rows, 2) axes grid and draws every channel there."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crident.signals.plots import signals_figure

    rng = np.random.default_rng(0)
    sig = {"u": rng.normal(size=(40, 2)), "y": rng.normal(size=(40, 2))}
    fig, axes = plt.subplots(2, 2)
    assert signals_figure(1.0, sig, axes=axes) is fig
    assert all(len(ax.get_lines()) == 2 for ax in axes.flat)  # two channels per panel, time and spectrum
    np.testing.assert_array_equal(axes[0, 0].get_lines()[1].get_ydata()[:40], sig["u"][:, 1])
    plt.close(fig)
