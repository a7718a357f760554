"""Ctrl-C through real processes: crident.interrupt stops a run at once and says so in one line.

Each test starts ``sys.executable -c SCRIPT`` in its own session, waits for the line ``started``, sends
SIGINT (to the whole process group where a terminal would) and checks the exit code (130), the time to
exit, the single stderr line and the files left behind.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from conftest import spawn

from crident import interrupt
from crident.errors import InputError

pytestmark = pytest.mark.skipif(os.name != "posix", reason="SIGINT to a process group is POSIX")


def _start(script: str, *args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    return spawn([sys.executable, "-c", textwrap.dedent(script), *args], stdout=subprocess.PIPE,
                 stderr=subprocess.PIPE, text=True, env=env)


def _wait_started(p: subprocess.Popen[str], timeout: float = 60.0) -> list[str]:
    """Lines of stdout up to and including ``started`` (fails if the child ends or takes too long)."""
    assert p.stdout is not None
    lines: list[str] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([p.stdout], [], [], max(0.0, end - time.monotonic()))
        if not ready:
            break
        line = p.stdout.readline()
        if not line:
            break
        lines.append(line.rstrip("\n"))
        if line.strip() == "started":
            return lines
    p.kill()
    out, err = p.communicate()
    raise AssertionError(f"child never printed 'started': {lines} {out} {err}")


def _finish(p: subprocess.Popen[str], timeout: float = 5.0) -> tuple[float, str, str]:
    t0 = time.monotonic()
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        raise AssertionError(f"did not end within {timeout} s after SIGINT; stderr: {err[-2000:]}") from None
    return time.monotonic() - t0, out, err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    assert len(lines) == 1, lines
    return lines[0]


IPOPT_MULTISTART = """
import json, sys
import casadi as ca
import numpy as np
from crident import interrupt

out = sys.argv[1]
rng = np.random.default_rng(1)
n, m = 150, 75
A = ca.DM(rng.standard_normal((n, n)) / np.sqrt(n))
B = ca.DM(rng.standard_normal((m, n)) / np.sqrt(n))
x = ca.MX.sym("x", n)
z = ca.mtimes(A, x)
f = ca.sumsqr(ca.sin(3 * z)) + 0.01 * ca.sumsqr(x) - ca.sum1(ca.cos(5 * z))
g = ca.sin(ca.mtimes(B, x)) * ca.cos(ca.mtimes(B, x ** 2))
base = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-30,
        "ipopt.acceptable_tol": 1e-30, "ipopt.acceptable_iter": 10 ** 6}
short = ca.nlpsol("short", "ipopt", {"x": x, "f": f, "g": g}, {**base, "ipopt.max_iter": 3})
long = ca.nlpsol("long", "ipopt", {"x": x, "f": f, "g": g}, {**base, "ipopt.max_iter": 10 ** 6})
starts, statuses = 4, []
done = []
with interrupt.guard():
    try:
        for i in range(starts):
            solver = short if i == 0 else long
            if i == 1:
                print("started", flush=True)
            what = f"ipopt start {i + 1} of {starts}"
            with interrupt.activity(what):
                sol = solver(x0=np.random.default_rng(i).uniform(-1, 1, n), lbg=-0.3, ubg=0.3)
                st = solver.stats()
                statuses.append(st["return_status"])
                interrupt.after_solve(st["return_status"])
            done.append({"start": i, "status": st["return_status"], "objective": float(sol["f"]),
                         "iterations": int(st["iter_count"])})
        interrupt.atomic_write_text(out, json.dumps({"partial": False, "starts": done}))
    except interrupt.Interrupted as exc:
        interrupt.atomic_write_text(out, json.dumps({"partial": True, "interrupted": exc.what, "starts": done}))
        print("statuses", json.dumps(statuses), flush=True)
        print(f"demo: {exc}; kept {len(done)} completed start(s) in {out}", file=sys.stderr)
        sys.exit(interrupt.EXIT_CODE)
print("finished without interrupt", flush=True)
"""


def test_ipopt_multistart_interrupt_stops_and_keeps_completed_starts(tmp_path: Path) -> None:
    out = tmp_path / "starts.json"
    p = _start(IPOPT_MULTISTART, str(out))
    _wait_started(p)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    secs, stdout, err = _finish(p)
    assert p.returncode == interrupt.EXIT_CODE, (stdout, err)
    assert secs < 5.0
    line = _one_line(err)  # CasADi's KeyboardInterruptException warning is filtered out
    assert "interrupted during ipopt start 2 of 4" in line
    # CasADi returned the interrupted start as an ordinary failure: only the flag tells it apart
    statuses = json.loads(stdout.split("statuses", 1)[1])
    assert statuses == ["Maximum_Iterations_Exceeded", "NonIpopt_Exception_Thrown"]
    doc = json.loads(out.read_text())
    assert doc["partial"] is True and doc["interrupted"] == "ipopt start 2 of 4"
    assert [s["start"] for s in doc["starts"]] == [0] and doc["starts"][0]["iterations"] == 3
    assert [q.name for q in tmp_path.iterdir()] == ["starts.json"]  # no temporary file left


NUMPY_LOOP = """
import sys, time
import numpy as np
from crident import interrupt

target = sys.argv[1]
second = sys.argv[2] == "slow-cleanup"
rng = np.random.default_rng(0)
with interrupt.guard():
    try:
        with interrupt.activity("numpy loop"):
            print("started", flush=True)
            a = rng.standard_normal((60, 60))
            while True:  # never checks anything: the handler raises at the next bytecode
                a = np.tanh(a @ a.T / 60.0) + 0.01 * rng.standard_normal(a.shape)
    except interrupt.Interrupted as exc:
        with interrupt.atomic_path(target) as tmp:
            tmp.write_text("half of the output")
            print("cleanup", flush=True)
            if second:
                time.sleep(60)  # a slow cleanup: the second Ctrl-C exits at once
            tmp.write_text("the whole output")
        print(f"demo: {exc}", file=sys.stderr)
        sys.exit(interrupt.EXIT_CODE)
"""


def test_numpy_loop_interrupt_exits_130_with_one_line(tmp_path: Path) -> None:
    target = tmp_path / "result.txt"
    p = _start(NUMPY_LOOP, str(target), "fast-cleanup")
    _wait_started(p)
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    secs, _, err = _finish(p)
    assert p.returncode == 130 and secs < 5.0
    assert _one_line(err) == "demo: interrupted during numpy loop"
    assert target.read_text() == "the whole output"
    assert [q.name for q in tmp_path.iterdir()] == ["result.txt"]


def test_second_interrupt_is_a_hard_exit_that_leaves_no_file(tmp_path: Path) -> None:
    target = tmp_path / "result.txt"
    p = _start(NUMPY_LOOP, str(target), "slow-cleanup")
    _wait_started(p)
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    assert p.stdout is not None and p.stdout.readline().strip() == "cleanup"
    p.send_signal(signal.SIGINT)
    secs, _, err = _finish(p)
    assert p.returncode == 130 and secs < 2.0
    assert _one_line(err) == "crident: interrupted again during numpy loop: exiting at once"
    assert list(tmp_path.iterdir()) == []  # neither the target nor the temporary file


NATIVE_CALL = """
import hashlib
from crident import interrupt

with interrupt.guard():
    with interrupt.activity("a native call"):
        print("started", flush=True)
        # releases the GIL and never checks for signals, like Clarabel's solve or CasADi's nlpsol build
        hashlib.pbkdf2_hmac("sha256", b"key", b"salt", 400_000_000)
print("native call returned")
"""


def test_second_interrupt_exits_during_a_native_call() -> None:
    p = _start(NATIVE_CALL)
    _wait_started(p)
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)  # recorded by the watchdog; the Python handler cannot run yet
    time.sleep(0.3)
    assert p.poll() is None
    p.send_signal(signal.SIGINT)
    secs, out, err = _finish(p, timeout=2.0)
    assert p.returncode == 130 and secs < 2.0
    assert "native call returned" not in out
    assert _one_line(err) == "crident: interrupted again during a native call: exiting at once"


PROCESS_POOL = """
import json, multiprocessing, os, sys, time
from concurrent.futures import as_completed
from crident import interrupt

def work(seconds):
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        k += sum(range(1000))
    return os.getpid(), seconds

out = sys.argv[1]
done = []
with interrupt.guard():
    try:
        with interrupt.activity("the process pool (4 tasks)"):
            with interrupt.process_pool(2, mp_context=multiprocessing.get_context("fork")) as ex:
                futs = [ex.submit(work, s) for s in (0.05, 30.0, 30.0, 30.0)]
                print("pids", json.dumps(sorted(ex._processes)), flush=True)
                for fut in as_completed(futs):
                    done.append(fut.result())
                    if len(done) == 1:
                        print("started", flush=True)
    except interrupt.Interrupted as exc:
        interrupt.atomic_write_text(out, json.dumps({"partial": True, "done": done}))
        print(f"demo: {exc}", file=sys.stderr)
        sys.exit(interrupt.EXIT_CODE)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead; /proc says so
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_process_pool_interrupt_from_the_terminal_group(tmp_path: Path) -> None:
    out = tmp_path / "done.json"
    p = _start(PROCESS_POOL, str(out))
    lines = _wait_started(p)
    pids = json.loads(next(ln for ln in lines if ln.startswith("pids")).split(" ", 1)[1])
    assert len(pids) == 2 and all(_alive(q) for q in pids)
    time.sleep(0.3)
    os.killpg(p.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: parent and workers
    secs, _, err = _finish(p)
    assert p.returncode == 130 and secs < 5.0
    assert _one_line(err) == "demo: interrupted during the process pool (4 tasks)"  # no worker traceback
    doc = json.loads(out.read_text())
    assert doc["partial"] is True and [d[1] for d in doc["done"]] == [0.05] and doc["done"][0][0] in pids
    deadline = time.monotonic() + 2.0
    while any(_alive(q) for q in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(q) for q in pids)  # the workers were terminated, not orphaned


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_process_pool_workers_end_when_their_parent_is_killed(tmp_path: Path, sig: int) -> None:
    # SIGKILL/SIGTERM of the parent alone: no exception reaches process_pool, so only the workers' own watch of
    # their parent ends them (without it they compute on, orphaned, to the end of their 30 s tasks)
    p = _start(PROCESS_POOL, str(tmp_path / "done.json"))
    lines = _wait_started(p)
    pids = json.loads(next(ln for ln in lines if ln.startswith("pids")).split(" ", 1)[1])
    assert len(pids) == 2 and all(_alive(q) for q in pids)
    os.kill(p.pid, sig)
    p.communicate(timeout=10)
    deadline = time.monotonic() + 5.0
    while any(_alive(q) for q in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [q for q in pids if _alive(q)]
    for q in left:
        os.kill(q, signal.SIGKILL)
    assert not left, f"workers {left} outlived their killed parent"


# ------------------------------------------------------------------ in-process: the flag and statuses
def test_after_solve_and_check_without_an_interrupt_return_normally() -> None:
    with interrupt.guard():
        assert not interrupt.interrupted()
        interrupt.check("nothing")
        interrupt.after_solve("Solve_Succeeded")
        interrupt.after_solve("NonIpopt_Exception_Thrown")  # a genuine failure is not an interrupt
        with pytest.raises(interrupt.Interrupted, match="interrupted during clarabel"):
            interrupt.after_solve("CallbackTerminated", "clarabel")
        assert interrupt.interrupted()
        with pytest.raises(interrupt.Interrupted):
            interrupt.check("the next start")
    assert not interrupt.interrupted()
    interrupt.check("code after the guard")  # no stale interrupt once the guard is left
    with pytest.raises(InputError, match="what"):
        with interrupt.activity(""):
            pass


def test_guard_restores_the_previous_handler_and_stderr() -> None:
    before, err_before = signal.getsignal(signal.SIGINT), sys.stderr
    with interrupt.guard():
        assert signal.getsignal(signal.SIGINT) is not before
        with interrupt.guard():  # nested: shares the outer one
            pass
        assert signal.getsignal(signal.SIGINT) is not before
    assert signal.getsignal(signal.SIGINT) is before and sys.stderr is err_before
    seen = []

    def other_thread() -> None:
        with interrupt.guard():  # outside the main thread: installs nothing
            seen.append(signal.getsignal(signal.SIGINT))

    t = threading.Thread(target=other_thread)
    t.start()
    t.join()
    assert seen == [before]
    with interrupt.guard():  # and the main thread's next guard is still the outermost one
        assert signal.getsignal(signal.SIGINT) is not before


def test_deferred_records_and_raises_at_the_end() -> None:
    with interrupt.guard():
        ran_to_end = False
        with pytest.raises(interrupt.Interrupted, match="the critical part"):
            with interrupt.deferred("the critical part"):
                signal.raise_signal(signal.SIGINT)
                assert interrupt.interrupted() and interrupt.stop_requested({"iter": 3})
                ran_to_end = True
        assert ran_to_end


def test_clarabel_termination_callback_stops_within_an_iteration() -> None:
    clarabel = pytest.importorskip("clarabel")
    import numpy as np
    import scipy.sparse as sp

    n = 40
    rng = np.random.default_rng(3)
    P = sp.csc_matrix(sp.triu(sp.identity(n)))
    A = sp.csc_matrix(rng.standard_normal((2 * n, n)))
    b = rng.uniform(0.5, 1.0, 2 * n)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    calls = []

    def callback(info: object) -> bool:
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)  # Ctrl-C during the solve
        return interrupt.stop_requested(info)

    with interrupt.guard():
        with pytest.raises(interrupt.Interrupted, match="clarabel"):
            with interrupt.deferred("clarabel"):
                solver = clarabel.DefaultSolver(P, rng.standard_normal(n), A, b, [clarabel.NonnegativeConeT(2 * n)],
                                                settings)
                solver.set_termination_callback(callback)
                sol = solver.solve()
                status = str(sol.status)
                interrupt.after_solve(status, "clarabel")
    assert status == "CallbackTerminated" and len(calls) == 2


def test_atomic_path_replaces_completely_or_not_at_all(tmp_path: Path) -> None:
    target = tmp_path / "a" / "out.json"
    interrupt.atomic_write_text(target, "first")
    mask = os.umask(0)
    os.umask(mask)
    assert target.read_text() == "first" and target.stat().st_mode & 0o777 == 0o666 & ~mask
    with pytest.raises(interrupt.Interrupted):
        with interrupt.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise interrupt.Interrupted("writing")
    assert target.read_text() == "first"  # the old content, not half of the new
    assert [q.name for q in target.parent.iterdir()] == ["out.json"]
