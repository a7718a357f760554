"""Kill-and-resume trials (issue 20), shared by ``tests/test_monitoring_resume.py`` (a few trials on every run) and
``benchmarks/bench_resume.py`` (the 20 trials of the issue's acceptance, with a result file).

A trial starts a monitoring session in a fork of a zygote process, sends it SIGKILL at a seeded random moment,
resumes it (or starts it anew when the kill came before the first save) and compares everything it wrote with an
uninterrupted session's files (:func:`fingerprint`).
"""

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
from collections.abc import Callable
from pathlib import Path
from typing import Any

from crident.io import read_state
from crident.monitoring import STATE_FILE

ROOT = Path(__file__).resolve().parents[1]
ZYGOTE = """
import os, sys
from pathlib import Path
from crident.monitoring import Session, SessionSpec
import crident.robust, crident.estimation, crident.control, crident.record  # imported once, before any fork
print("ready", flush=True)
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


def child_env() -> dict[str, str]:
    """The environment of every child: this checkout first on the path, one BLAS thread."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def fingerprint(out: Path) -> dict[str, object]:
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


class Zygote:
    """The zygote process: every session of a trial set (the reference, each killed one, each resumed one) runs in
    a fork of it, so all of them compute in the same environment (one BLAS thread, the same imports).

    Parameters
    ----------
    spawn : callable
        Starts the zygote like :class:`subprocess.Popen` (the tests pass ``conftest.spawn``, which kills it when
        the test ends).
    """

    def __init__(self, spawn: Callable[..., subprocess.Popen[Any]] = subprocess.Popen) -> None:
        self.proc = spawn([sys.executable, "-c", ZYGOTE], env=child_env(), stdin=subprocess.PIPE,
                          stdout=subprocess.PIPE, text=True)
        # the imports done: a session's time (the reference's, from which the kill moments are drawn) is its own
        assert self.proc.stdout.readline() == "ready\n"

    def start(self, spec_path: Path, out: Path) -> int:
        """Start (or, when ``out`` holds a state, resume) the session in a fork; its pid."""
        self.proc.stdin.write(f"{spec_path} {out}\n")
        self.proc.stdin.flush()
        word, pid = self.proc.stdout.readline().split()
        assert word == "pid"
        return int(pid)

    def wait(self) -> None:
        """Wait for the forked session to end (finished or killed)."""
        assert self.proc.stdout.readline().startswith("exit")

    def run(self, spec_path: Path, out: Path) -> float:
        """Run (or resume) a session to its end; the wall seconds it took."""
        t = time.perf_counter()
        self.start(spec_path, out)
        self.wait()
        return time.perf_counter() - t

    def close(self) -> None:
        """End the zygote (its stdin closed: it leaves its loop)."""
        with contextlib.suppress(BrokenPipeError):
            self.proc.stdin.close()
        self.proc.wait(timeout=30)


def kill_and_resume_trials(zygote: Zygote, spec_text: str, folder: Path, trials: int,
                           seed: int = 20) -> dict[str, Any]:
    """Run an uninterrupted reference session, then ``trials`` sessions each sent SIGKILL at a random moment and
    resumed; assert that every resumed session's files equal the reference's and that the cycles saved before each
    kill are the reference's first cycles.

    The kill moments are stratified over the reference's wall time ``t_ref``: trial ``i`` of ``n`` is killed at a
    uniform random moment in ``[i, i + 1] * 1.1 t_ref / n`` after its start, so the trials cover the session from
    its first cycle (a kill before the first save: the session starts anew) to its end (the last one may come
    after it).

    Parameters
    ----------
    zygote : Zygote
        Runs every session.
    spec_text : str
        The session spec (TOML).
    folder : Path
        An empty folder for the reference and the trials.
    trials : int
        The number of kill-and-resume trials.
    seed : int
        Seeds the kill moments (:class:`random.Random`).

    Returns
    -------
    dict
        ``reference_seconds``, ``cycles`` (the reference's), ``killed_with_state`` (kills that came after the first
        save), ``killed_midway`` (after the first save and before the last), and per trial ``delay`` (s after the
        start), ``saved`` (cycles in the state at the kill, ``None`` when there was none), ``resume_seconds``.
    """
    spec_path = folder / "spec.toml"
    spec_path.write_text(spec_text)
    seconds = zygote.run(spec_path, folder / "ref")
    ref = fingerprint(folder / "ref")
    cycles = [(e["stage"], e["cycle"]) for e in ref["state"]["entries"]]
    assert len(cycles) == len(set(cycles)) and ref["state"]["status"] == "finished"
    rng = random.Random(seed)
    rows = []
    for trial in range(trials):
        out = folder / f"trial{trial}"
        delay = (trial + rng.random()) * 1.1 * seconds / trials
        pid = zygote.start(spec_path, out)
        time.sleep(delay)
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        zygote.wait()
        saved = None
        if (out / STATE_FILE).exists():
            before = read_state(out / STATE_FILE)["entries"]
            saved = len(before)
            assert before == ref["state"]["entries"][:len(before)], f"trial {trial}: the saved cycles differ"
        resume = zygote.run(spec_path, out)  # resumes from the state, or starts anew when the kill came first
        got = fingerprint(out)
        assert got == ref, f"trial {trial}: the resumed session differs from the uninterrupted one"
        assert not [p.name for p in out.iterdir() if p.name.startswith(".")], f"trial {trial}: leftovers"
        rows.append({"delay": delay, "saved": saved, "resume_seconds": resume})
    return {"reference_seconds": seconds, "cycles": len(cycles),
            "killed_with_state": sum(r["saved"] is not None for r in rows),
            "killed_midway": sum(r["saved"] is not None and r["saved"] < len(cycles) for r in rows), "trials": rows}
