"""Ctrl-C through the command line: ``crident design`` per backend family, ``crident reproduce table2`` and ``all``.

Each test starts a real ``python -m crident.cli`` in its own session, waits until it reports progress (the
tqdm bar on stderr, or Clarabel's own iteration log on stdout), sends SIGINT to the process group (what a
terminal's Ctrl-C does) and checks: exit code 130, a prompt end, one line on the terminal (the erased
progress bar leaves no line; no "Traceback"), and that no file claims a normal finish (``design.json``
absent or ``"partial": true``; the manifest ``complete: false``).
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import spawn
from crident.formulations import CrestFactor, Formulation, Multisine
from crident.solvers import Backend, RawSolution, register, solve
from crident.solvers import base as solver_base
from crident.solvers.strategies import start_points
from specs import PLANT_Y

from crident import interrupt
from crident.signals import layouts

pytestmark = pytest.mark.skipif(os.name != "posix", reason="SIGINT to a process group is POSIX")

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}

SMALL_PLANT_Y = PLANT_Y.replace("starts = 2\n", "starts = 200\n")

POLYA_U = """
[signal]
layout = "zippered"
channels = 2
Ns = 2048
T = 1.0
ns = 200
na = 4
hf = 0.1

[objective]
kind = "crest-factor"
signals = ["u"]

[solver]
name = "polya"
starts = 200
seed = 3
"""

# min peak(u) over 180 snow-line amplitudes with fixed phases: an LP of 181 variables and 1897 dense rows
# (about 4 s of Clarabel iterations after a conic reduction of about 10 s; verbose: Clarabel logs its iterations)
CLARABEL_PEAK = """
[signal]
layout = "zippered"
channels = 2
Ns = 384
T = 1.0
ns = 4
na = 90
hf = 0.1
free = "snow"
snow = [0.0, 1.0]

[objective]
kind = "peak"
signals = ["u"]

[solver]
name = "clarabel"

[solver.options]
verbose = true
"""


def _start(*args: str, cwd: Path | None = None) -> subprocess.Popen[bytes]:
    return spawn([sys.executable, "-m", "crident.cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                 env=ENV, cwd=cwd)


def _read_until(p: subprocess.Popen[bytes], stream: str, pattern: bytes, timeout: float = 90.0) -> bytes:
    """What ``p`` wrote to ``stream`` up to the first match of ``pattern`` (the child is killed on failure)."""
    f = getattr(p, stream)
    buf = b""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([f], [], [], max(0.0, end - time.monotonic()))
        if not ready:
            break
        chunk = os.read(f.fileno(), 65536)
        if not chunk:
            break
        buf += chunk
        if re.search(pattern, buf, re.M):
            return buf
    os.killpg(p.pid, signal.SIGKILL)
    out, err = p.communicate()
    raise AssertionError(f"never saw {pattern!r} on {stream}: {buf[-2000:]!r} {out[-2000:]!r} {err[-2000:]!r}")


def _interrupt(p: subprocess.Popen[bytes], timeout: float = 5.0) -> tuple[float, bytes, bytes]:
    """SIGINT to the process group; seconds until the process ended, and the rest of stdout and stderr."""
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        raise AssertionError(f"did not end within {timeout} s of SIGINT; stderr: {err[-2000:]!r}") from None
    return time.monotonic() - t0, out, err


def _terminal_line(err: bytes) -> str:
    """The one line the terminal shows: stderr has exactly one newline, and after the erased progress bar
    (carriage returns) the text of that line."""
    text = err.decode()
    assert "Traceback" not in text, text
    assert text.count("\n") == 1 and text.endswith("\n"), repr(text)
    last = text.rstrip("\n").split("\r")[-1]
    assert last.strip() and all(not seg.strip() or "starts" in seg or "table2" in seg
                                for seg in text.rstrip("\n").split("\r")[:-1]), repr(text)
    return last


def _progress(buf: bytes) -> int:
    done = re.findall(rb"\| *(\d+)/(\d+) \[", buf)
    return int(done[-1][0]) if done else 0


def _design_interrupted(tmp_path: Path, spec: str, solver: str, after: int) -> tuple[dict, dict, str, float]:
    path = tmp_path / "spec.toml"
    path.write_text(spec)
    out = tmp_path / "out"
    p = _start("design", str(path), "--out", str(out), "--solver", solver, "--progress")
    buf = _read_until(p, "stderr", rb"\| *([%d-9]|\d\d+)/200 \[" % after)
    seen = _progress(buf)
    secs, _, err = _interrupt(p)
    assert p.returncode == interrupt.EXIT_CODE, err
    line = _terminal_line(buf + err)
    doc = json.loads((out / "design.json").read_text())
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(doc["starts"]) >= seen  # every start the bar counted is in the file
    return doc, manifest, line, secs


@pytest.mark.parametrize("solver", ["ipopt", "pyomo"])
def test_design_interrupt_writes_the_completed_starts_marked_partial(tmp_path: Path, solver: str) -> None:
    doc, manifest, line, secs = _design_interrupted(tmp_path, SMALL_PLANT_Y, solver, after=2)
    n = len(doc["starts"])
    assert secs < 3.0
    assert doc["partial"] is True and doc["interrupted"].startswith(f"{solver} ")
    assert line == (f"crident design: interrupted during {doc['interrupted']} ({n} completed start(s) written to "
                    f"{tmp_path / 'out' / 'design.json'}, marked partial)")
    assert manifest["complete"] is False and {f["name"] for f in manifest["files"]} == {"design.json", "signals.csv"}
    assert [s["start"] for s in doc["starts"]] == list(range(n))  # starts 0..n-1, each run to its end
    # the same seed undisturbed: the very same starts (not changed by the interrupt), and a normal finish
    again = tmp_path / "again"
    r = subprocess.run([sys.executable, "-m", "crident.cli", "design", str(tmp_path / "spec.toml"), "--out",
                        str(again), "--solver", solver, "--starts", str(n)], capture_output=True, text=True, env=ENV,
                       timeout=120)
    full = json.loads((again / "design.json").read_text())
    assert r.returncode in (0, 1) and full["partial"] is False and full["interrupted"] == ""
    assert json.loads((again / "manifest.json").read_text())["complete"] is True
    assert [s["objective"] for s in full["starts"]] == [s["objective"] for s in doc["starts"]]
    assert full["objective"] == doc["objective"] and full["values"] == doc["values"]


def test_design_interrupt_polya(tmp_path: Path) -> None:
    doc, manifest, line, secs = _design_interrupted(tmp_path, POLYA_U, "polya", after=2)
    assert secs < 3.0 and manifest["complete"] is False
    assert doc["partial"] is True and doc["solver"] == "polya" and doc["interrupted"].startswith("polya ")
    assert line.startswith("crident design: interrupted during polya ") and "marked partial" in line
    assert doc["objective"] == min(s["objective"] for s in doc["starts"])  # the best of the completed starts


def test_design_interrupt_stops_a_clarabel_solve_within_an_iteration(tmp_path: Path) -> None:
    path = tmp_path / "peak.toml"
    path.write_text(CLARABEL_PEAK)
    out = tmp_path / "out"
    p = _start("design", str(path), "--out", str(out))
    before = _read_until(p, "stdout", rb"^\s+1\s+[+-]\d", timeout=120)  # Clarabel's iteration 1: it is solving
    secs, rest, err = _interrupt(p)
    log = (before + rest).decode()
    assert p.returncode == interrupt.EXIT_CODE
    assert "Terminated with status = CallbackTerminated" in log  # the solve was stopped, not run to its end
    assert "Solved" not in log.split("Terminated with status", 1)[1]
    assert secs < 2.5
    assert _terminal_line(err) == "crident design: interrupted during clarabel solve"
    assert not out.exists()  # no start completed: nothing is written, no manifest
    assert not list(tmp_path.glob(".out.crident-tmp-*"))  # and the run's temporary folder is gone


def test_reproduce_all_on_two_workers_interrupt_keeps_the_completed_tables_whole(tmp_path: Path) -> None:
    """Ctrl-C while ``reproduce all`` runs its tables on two worker processes: exit 130 at once, the tables completed
    before it in ``DIR`` (each a whole run of the manifest), nothing of the others, no index, no scratch folder."""
    out = tmp_path / "D"
    p = _start("reproduce", "all", "--quick", "--only", "table3,table7,table10,gamma-ranges", "--out", str(out))
    buf = _read_until(p, "stderr", rb"^  table(3|10): exit 0", timeout=240)  # the two longest run first
    end = time.monotonic() + 60
    while not (out / "manifest.json").is_file() and time.monotonic() < end:  # the parent has moved it into DIR
        time.sleep(0.1)
    secs, _, err = _interrupt(p)
    assert secs < 5.0 and p.returncode == interrupt.EXIT_CODE
    text = (buf + err).decode()
    assert "Traceback" not in text, text
    manifest = json.loads((out / "manifest.json").read_text())
    kept = [r["command"].split()[2] for r in manifest["runs"]]
    assert kept and all(r["complete"] for r in manifest["runs"])
    assert [r["command"] for r in manifest["runs"]] == [f"crident reproduce {t} --out {out} --quick" for t in kept]
    order = [t for t in ("table3", "table7", "table10", "gamma-ranges") if t in kept]
    assert text.rstrip("\n").splitlines()[-1] == (
        f"crident reproduce: interrupted during tables on 2 worker processes ({len(kept)} completed table(s) written "
        f"to {out}: {', '.join(order)}; no index.html)")
    for t in kept:
        assert re.search(rf"^  {t}: exit 0", text, re.M) and (out / f"{t.replace('-', '_')}.json").is_file()
    names = {f["name"] for r in manifest["runs"] for f in r["files"]}
    assert names == {n.relative_to(out).as_posix() for n in out.rglob("*") if n.is_file()} - {"manifest.json"}
    assert not (out / "index.html").exists() and len(kept) < 4
    assert not [n.name for n in tmp_path.iterdir() if n.name != "D"]  # no scratch or temporary folder is left


def test_reproduce_table2_interrupt_writes_completed_cases_marked_partial(tmp_path: Path) -> None:
    out = tmp_path / "res"
    p = _start("reproduce", "table2", "--quick", "--out", str(out))
    # the bar counts starts (quick: 5 + 5 + 9 + 9); past case1's 5 the first case is written
    buf = _read_until(p, "stderr", rb"\| *([6-9]|1[0-9]|2[0-7])/28 \[", timeout=120)
    secs, _, err = _interrupt(p)
    assert secs < 5.0 and p.returncode == interrupt.EXIT_CODE
    line = _terminal_line(buf + err)
    rows = json.loads((out / "table2.json").read_text())
    assert 1 <= len(rows) < 4 and [r["case"] for r in rows] == [f"case{i + 1}" for i in range(len(rows))]
    assert all(r["partial"] is True and r["interrupted"] == rows[0]["interrupted"] for r in rows)
    assert line == (f"crident reproduce: interrupted during {rows[0]['interrupted']} ({len(rows)} completed case(s) "
                    f"written to {out / 'table2.json'}, marked partial)")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is False
    names = {f["name"] for f in manifest["files"]}
    for r in rows:  # every completed case's files, nothing of the others
        assert {r["signals"], f"table2/{r['case']}/signals.png"} <= names
        assert (out / r["signals"]).read_text().startswith("k,t_min,u1,u2,y1,y2\n")
    assert not any(n.startswith(f"table2/case{len(rows) + 1}/") for n in names)
    assert "table2/state_space.png" not in names
    assert (out / "table2.md").read_text().count("| case1 |") == 4  # its rows, one per signal


POOL_SCRIPT = """
import json, sys
from crident import interrupt
from crident.formulations.spec import formulation_from_spec
from crident.solvers import solve
import tomllib

f, kw = formulation_from_spec(tomllib.loads(open(sys.argv[1]).read()))
try:
    solve(f, "ipopt", starts=200, seed=0, workers=2, progress=True)
except interrupt.Interrupted as exc:
    r = exc.partial
    print(json.dumps({"what": exc.what, "partial": r.partial, "interrupted": r.interrupted,
                      "starts": [s["start"] for s in r.starts], "objective": r.objective}))
    sys.exit(130)
"""


def test_process_pool_multistart_interrupt_keeps_the_collected_starts(tmp_path: Path) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(SMALL_PLANT_Y)
    p = spawn([sys.executable, "-c", textwrap.dedent(POOL_SCRIPT), str(spec)], stdout=subprocess.PIPE,
              stderr=subprocess.PIPE, env=ENV)
    buf = _read_until(p, "stderr", rb"\| *([3-9]|\d\d+)/200 \[")
    secs, out, err = _interrupt(p)
    assert p.returncode == 130 and secs < 5.0
    assert "Traceback" not in (buf + err).decode()  # no worker traceback either
    doc = json.loads(out.decode())
    assert doc["partial"] is True and doc["interrupted"] == doc["what"] == "ipopt starts on 2 worker processes"
    assert len(doc["starts"]) >= _progress(buf) and len(set(doc["starts"])) == len(doc["starts"])


# ------------------------------------------------------------------ in-process: solve() raises, never returns
class _SignalAfter(Backend):
    """A real (trivial) backend that sends this process SIGINT during its third solve."""

    name = "signal-after-2"
    requires = ()
    calls = 0

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        return True, ""

    def solve_once(self, formulation, x0, options):  # type: ignore[no-untyped-def]
        type(self).calls += 1
        if type(self).calls == 3:
            signal.raise_signal(signal.SIGINT)
        return RawSolution(values=formulation.complete(dict(x0)), status="optimal", iterations=1, seconds=0.0)


def test_solve_raises_interrupted_with_the_completed_starts() -> None:
    L = layouts.zippered(2, 32, 1.0, 4, na=0, hf=0.0)
    f = Formulation(Multisine(L), objective=CrestFactor(("u",)), name="min CF(u)")
    register(_SignalAfter.name, _SignalAfter)
    try:
        with pytest.raises(interrupt.Interrupted) as info:
            solve(f, _SignalAfter.name, starts=6, seed=1)
        assert _SignalAfter.calls == 3  # the run stopped in the third start: no further start ran
        part = info.value.partial
        assert part.partial is True and part.interrupted == info.value.what == "signal-after-2 start 3 of 6"
        assert [s["start"] for s in part.starts] == [0, 1]
        full = [f.evaluate(f.complete(dict(x))).objective for x in start_points(f, 6, 1)]
        assert part.objective == min(full[:2])  # the best of the two completed starts, recomputed
        assert part.to_dict()["partial"] is True
    finally:
        solver_base._REGISTRY.pop(_SignalAfter.name, None)
        solver_base._INSTANCES.pop(_SignalAfter.name, None)
        solver_base._REQUIRES.pop(_SignalAfter.name, None)
    # the guard is gone with the run: a later solve is not disturbed by a stale flag
    assert not interrupt.interrupted()
