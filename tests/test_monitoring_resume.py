"""Kill and resume (issue 20): a session sent SIGKILL at a random moment and then resumed equals an uninterrupted
one, cycle for cycle and number for number; Ctrl-C saves, exits 130 and says how to resume."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from conftest import spawn
from monitoring_specs import JS, SISO

from crident.io import read_state
from crident.monitoring import STATE_FILE, Session, SessionSpec

ROOT = Path(__file__).resolve().parents[1]
ZYGOTE = """
import os, sys
from pathlib import Path
from crident.monitoring import Session, SessionSpec
import crident.robust, crident.estimation, crident.control, crident.record  # imported once, before any fork
for line in sys.stdin:
    spec_path, out = line.split()
    pid = os.fork()
    if pid == 0:  # the session, sent SIGKILL at a random moment by the test
        try:
            out = Path(out)
            s = Session.resume(out) if (out / "state.json").exists() else Session(SessionSpec.from_toml(spec_path), out)
            s.run()
        finally:
            os._exit(0)
    print("pid", pid, flush=True)
    _, status = os.waitpid(pid, 0)
    print("exit", status, flush=True)
"""
"""A child that imports crident once and forks one session per trial (so a trial does not pay the imports)."""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def _fingerprint(out: Path) -> dict[str, object]:
    """Everything a finished session wrote, but the manifest's times: the state, the summary, every cycle file's
    bytes, and the stages in the manifest's order."""
    files = {}
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if p.is_file() and rel not in ("manifest.json", STATE_FILE):
            files[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    man = json.loads((out / "manifest.json").read_text())
    return {"state": read_state(out / STATE_FILE), "files": files,
            "stages": [r["stage"] for r in man["runs"]],
            "manifest_files": sorted((f["name"], f["sha256"]) for f in man["files"])}


def _run_whole(spec: SessionSpec, out: Path) -> tuple[dict[str, object], float]:
    t = time.perf_counter()
    Session(spec, out).run()
    return _fingerprint(out), time.perf_counter() - t


class _Zygote:
    """The zygote process: every session of a test (the reference, each killed one, each resumed one) runs in a
    fork of it, so all of them compute in the same environment (one BLAS thread, the same imports)."""

    def __init__(self) -> None:
        self.proc = spawn([sys.executable, "-c", ZYGOTE], env=_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                          text=True)

    def start(self, spec_path: Path, out: Path) -> int:
        """Start (or, when ``out`` holds a state, resume) the session in a fork; its pid."""
        self.proc.stdin.write(f"{spec_path} {out}\n")
        self.proc.stdin.flush()
        word, pid = self.proc.stdout.readline().split()
        assert word == "pid"
        return int(pid)

    def wait(self) -> None:
        assert self.proc.stdout.readline().startswith("exit")

    def run(self, spec_path: Path, out: Path) -> float:
        """Run (or resume) a session to its end; the wall seconds it took."""
        t = time.perf_counter()
        self.start(spec_path, out)
        self.wait()
        return time.perf_counter() - t


@pytest.mark.parametrize("name, text, trials", [("siso", SISO, 10), ("jacobsen-skogestad", JS, 10)],
                         ids=["siso", "jacobsen-skogestad"])
def test_sigkill_at_a_random_moment_then_resume_equals_an_uninterrupted_session(name: str, text: str, trials: int,
                                                                                 tmp_path: Path) -> None:
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(text)
    zygote = _Zygote()
    seconds = zygote.run(spec_path, tmp_path / "ref")
    ref = _fingerprint(tmp_path / "ref")
    cycles = [(e["stage"], e["cycle"]) for e in ref["state"]["entries"]]
    assert len(cycles) == len(set(cycles)) and ref["state"]["status"] == "finished"
    rng = random.Random(20)
    killed_with_state = 0
    for trial in range(trials):
        out = tmp_path / f"trial{trial}"
        pid = zygote.start(spec_path, out)
        time.sleep(rng.uniform(0.0, 1.2 * seconds))
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        zygote.wait()
        if (out / STATE_FILE).exists():
            killed_with_state += 1
            before = read_state(out / STATE_FILE)["entries"]
            assert before == ref["state"]["entries"][:len(before)], f"trial {trial}: the saved cycles differ"
        zygote.run(spec_path, out)  # resumes from the state, or starts anew when the kill came before any save
        got = _fingerprint(out)
        assert got == ref, f"trial {trial}: the resumed session differs from the uninterrupted one"
        assert not [p.name for p in out.iterdir() if p.name.startswith(".")], f"trial {trial}: leftovers"
    assert killed_with_state >= trials // 2  # most kills land inside the session, not before its first save


def test_ctrl_c_saves_exits_130_and_says_how_to_resume(tmp_path: Path) -> None:
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(JS)
    out = tmp_path / "out"
    _Zygote().run(spec_path, tmp_path / "ref")  # the reference computes in the child's environment too
    ref = _fingerprint(tmp_path / "ref")
    child = spawn([sys.executable, "-m", "crident.cli", "monitor", str(spec_path), "--out", str(out)], env=_env(),
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline:  # wait for the first saved analysed cycle, then interrupt
        if (out / STATE_FILE).exists() and len(read_state(out / STATE_FILE)["entries"]) >= 3:
            break
        time.sleep(0.02)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err
    assert "resume with: crident monitor" in err and "--resume" in err
    state = read_state(out / STATE_FILE)
    assert state["status"] in ("interrupted", "finished")
    n = len(state["entries"])
    assert [(e["stage"], e["cycle"]) for e in state["entries"]] == \
        [(e["stage"], e["cycle"]) for e in ref["state"]["entries"][:n]]
    done = subprocess.run([sys.executable, "-m", "crident.cli", "monitor", str(spec_path), "--out", str(out),
                           "--resume"], env=_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert _fingerprint(out) == ref


def test_resume_in_process_equals_an_uninterrupted_session(tmp_path: Path) -> None:
    spec = SessionSpec.from_dict(tomllib.loads(SISO))
    ref, _ = _run_whole(spec, tmp_path / "ref")
    out = tmp_path / "out"
    Session(spec, out).run(cycles=3)
    for _ in range(2):
        Session.resume(out).run(cycles=1)
    Session.resume(out, spec).run()
    assert _fingerprint(out) == ref
