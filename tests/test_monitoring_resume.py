"""Kill and resume (issue 20): a session sent SIGKILL at a random moment and then resumed equals an uninterrupted
one, cycle for cycle and number for number; Ctrl-C saves, exits 130 and says how to resume."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from conftest import spawn
from monitoring_specs import JS, JS_SPA, SISO
from resume_trials import Zygote, child_env, fingerprint, kill_and_resume_trials

from crident.io import read_state
from crident.monitoring import STATE_FILE, Session, SessionSpec

TRIALS = 3
"""Kill-and-resume trials per scenario on every run (6 in all, at seeded random moments); the 20 trials of issue 20's
acceptance are ``benchmarks/bench_resume.py`` (``benchmarks/results_resume.md``), on the same code."""


def _run_whole(spec: SessionSpec, out: Path) -> tuple[dict[str, object], float]:
    t = time.perf_counter()
    Session(spec, out).run()
    return fingerprint(out), time.perf_counter() - t


@pytest.mark.parametrize("text", [SISO, JS], ids=["siso", "jacobsen-skogestad"])
def test_sigkill_at_a_random_moment_then_resume_equals_an_uninterrupted_session(text: str, tmp_path: Path) -> None:
    got = kill_and_resume_trials(Zygote(spawn), text, tmp_path, TRIALS)
    assert len(got["trials"]) == TRIALS
    # most kills land after the first save, and at least one between the first save and the last
    assert got["killed_with_state"] >= TRIALS // 2 and got["killed_midway"] >= 1, got


def test_ctrl_c_saves_exits_130_and_says_how_to_resume(tmp_path: Path) -> None:
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(JS)
    out = tmp_path / "out"
    Zygote(spawn).run(spec_path, tmp_path / "ref")  # the reference computes in the child's environment too
    ref = fingerprint(tmp_path / "ref")
    child = spawn([sys.executable, "-m", "crident.cli", "monitor", str(spec_path), "--out", str(out)], env=child_env(),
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
                           "--resume"], env=child_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert fingerprint(out) == ref


def test_resume_in_process_equals_an_uninterrupted_session(tmp_path: Path) -> None:
    spec = SessionSpec.from_dict(tomllib.loads(SISO))
    ref, _ = _run_whole(spec, tmp_path / "ref")
    out = tmp_path / "out"
    Session(spec, out).run(cycles=3)
    for _ in range(2):
        Session.resume(out).run(cycles=1)
    Session.resume(out, spec).run()
    assert fingerprint(out) == ref


def test_a_resumed_session_does_not_rebuild_the_current_stage_design(tmp_path: Path, monkeypatch) -> None:
    """The resume overhead (issue 20: at most 2 s): a resumed session's cycles read the layout its state saved at the
    stage start instead of rebuilding the current stage's design (a Table 11 recipe runs Polya's search, about
    2 CPU s at ``Ns = 916``); it finishes equal to an uninterrupted session, and only the next stage is designed."""
    spec = SessionSpec.from_dict(tomllib.loads(JS_SPA))
    ref, _ = _run_whole(spec, tmp_path / "ref")
    out = tmp_path / "out"
    Session(spec, out).run(cycles=2)  # mid stage z1 (3 cycles)
    saved = read_state(out / STATE_FILE)
    assert saved["stage"] == 0 and saved["layout"]["Ns"] == 40 and len(saved["layout"]["lines"]) == 10
    built: list[int] = []
    design = SessionSpec.stage_design
    monkeypatch.setattr(SessionSpec, "stage_design", lambda self, i: built.append(i) or design(self, i))
    Session.resume(out).run()
    assert built == [1]
    assert fingerprint(out) == ref
