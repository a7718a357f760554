"""A run's files are written together (crident.io.RunDir / run_output) and output places are checked first."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import spawn

from crident import io
from crident.cli import main
from crident.errors import InputError

SIGNAL = '[signal]\nlayout = "flat"\nT = 1.0\nNs = 16\nns = 3\n'
DESIGN = '[signal]\nlayout = "flat"\nT = 1.0\nNs = 16\nns = 3\n\n[solver]\nstarts = 1\n'
GUIDE = ["guideline", "--kind", "zippered", "--tau-low", "48", "--tau-high", "74", "--alpha", "2", "--beta", "3",
         "--channels", "2"]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _no_temporaries(parent: Path) -> None:
    left = [p.name for p in parent.rglob("*") if "crident-tmp" in p.name or "crident-probe" in p.name]
    assert left == [], left


def test_manifest_lists_every_file_with_size_and_sha256(tmp_path: Path) -> None:
    out = tmp_path / "a" / "run"
    with io.run_output(out, "crident test") as rd:
        io.write_json(rd / "x.json", {"v": 1.5})
        (rd.path / "sub").mkdir()
        io.atomic_write_text(rd.path / "sub" / "y.md", "hello\n")
        assert not out.exists()  # nothing is in place before the end
    man = json.loads((out / io.MANIFEST).read_text())
    assert man["complete"] is True and man["command"] == "crident test" and man["time"].endswith("+00:00")
    names = [f["name"] for f in man["files"]]
    assert names == ["sub/y.md", "x.json"]
    for f in man["files"]:
        data = (out / f["name"]).read_bytes()
        assert f["bytes"] == len(data) and f["sha256"] == hashlib.sha256(data).hexdigest()
    assert sorted(_snapshot(out)) == ["manifest.json", "sub/y.md", "x.json"]
    assert (out.stat().st_mode & 0o777) == (0o777 & ~_umask())  # a plainly created folder, not mkdtemp's 0700
    _no_temporaries(tmp_path)


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_an_exception_leaves_the_old_folder_untouched(tmp_path: Path, exc: BaseException) -> None:
    out = tmp_path / "run"
    with io.run_output(out) as rd:
        io.atomic_write_text(rd / "a.txt", "old a\n")
        io.atomic_write_text(rd / "b.txt", "old b\n")
    before = _snapshot(out)
    with pytest.raises(type(exc)):
        with io.run_output(out) as rd:
            io.atomic_write_text(rd / "a.txt", "new a\n")
            raise exc
    assert _snapshot(out) == before
    _no_temporaries(tmp_path)
    fresh = tmp_path / "never"
    with pytest.raises(type(exc)):
        with io.run_output(fresh):
            raise exc
    assert not fresh.exists()
    _no_temporaries(tmp_path)


def test_stale_files_of_the_earlier_run_are_removed_and_reported(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with io.run_output(out) as rd:
        for n in ("keep.txt", "stale.txt", "deep/stale.csv"):
            io.atomic_write_text(rd.path / n, n)
    (out / "mine.txt").write_text("the user's own file")  # listed by no manifest: left alone
    with io.run_output(out) as rd:
        io.atomic_write_text(rd / "keep.txt", "v2")
    assert sorted(_snapshot(out)) == ["keep.txt", "manifest.json", "mine.txt"]
    assert (out / "keep.txt").read_text() == "v2" and not (out / "deep").exists()
    assert rd.summary == (f"replaced an earlier run in {out}: overwrote keep.txt; "
                          "removed the earlier run's deep/stale.csv, stale.txt")
    assert [f["name"] for f in io.read_manifest(out)["files"]] == ["keep.txt"]


def test_partial_commit_keeps_the_files_written_so_far(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        with io.run_output(out) as rd:
            io.atomic_write_text(rd / "case1.csv", "1\n")
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                rd.commit(partial=True)
                raise
    man = io.read_manifest(out)
    assert man["complete"] is False and [f["name"] for f in man["files"]] == ["case1.csv"]
    assert (out / "case1.csv").read_text() == "1\n"
    _no_temporaries(tmp_path)
    with pytest.raises(ValueError, match="commit"):
        rd.commit()  # a run folder commits once


def test_a_run_may_not_write_its_own_manifest(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="manifest.json"):
        with io.run_output(tmp_path / "run") as rd:
            (rd / io.MANIFEST).write_text("{}")
    assert not (tmp_path / "run").exists()
    _no_temporaries(tmp_path)


def test_check_out_dir_creates_nothing_and_names_the_path(tmp_path: Path) -> None:
    target = tmp_path / "x" / "y"
    assert io.check_out_dir(target) == target and not (tmp_path / "x").exists()
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(InputError, match=rf"^--out: {f} is not a folder \(it is a file\)$"):
        io.check_out_dir(f)
    with pytest.raises(InputError, match=rf"^--out: {f}/z is not a folder \(a file is in its path: {f}\)$"):
        io.check_out_dir(f / "z")
    _no_temporaries(tmp_path)


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="needs the read-only /sys of Linux")
def test_an_unwritable_folder_is_refused_even_for_root() -> None:
    with pytest.raises(InputError, match=r"^--out: the folder /sys is not writable"):
        io.check_out_dir("/sys/crident-out")


# ------------------------------------------------------------------------------------------- commands
def test_design_after_signal_removes_the_stale_signal_json(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    sig, des, out = tmp_path / "s.toml", tmp_path / "d.toml", tmp_path / "out"
    sig.write_text(SIGNAL)
    des.write_text(DESIGN)
    assert main(["signal", str(sig), "--out", str(out)]) == 0
    assert sorted(_snapshot(out)) == ["manifest.json", "signal.json", "signals.csv"]
    assert io.read_manifest(out)["command"] == f"crident signal {sig} --out {out}"
    capsys.readouterr()
    assert main(["design", str(des), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert sorted(_snapshot(out)) == ["design.json", "manifest.json", "report.html", "signals.csv", "signals.png",
                                      "state_space.png"]
    assert text.strip().splitlines()[-1] == (f"replaced an earlier run in {out}: overwrote signals.csv; "
                                             "removed the earlier run's signal.json")
    assert json.loads((out / "design.json").read_text())["signals_file"] == "signals.csv"
    _no_temporaries(tmp_path)


def test_design_checks_out_before_the_solve(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec = tmp_path / "d.toml"
    spec.write_text(DESIGN.replace("starts = 1", "starts = 1000000"))  # would run for hours
    blocker = tmp_path / "file"
    blocker.write_text("x")
    t0 = time.perf_counter()
    assert main(["design", str(spec), "--out", str(blocker / "sub")]) == 2
    assert time.perf_counter() - t0 < 5.0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--out: {blocker}/sub is not a folder" in err
    assert blocker.read_text() == "x"


def test_reproduce_writes_a_manifest_and_replaces_quietly_named(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "g"
    assert main(["reproduce", "gamma-ranges", "--out", str(out)]) == 0
    man = io.read_manifest(out)
    assert man["complete"] and [f["name"] for f in man["files"]] == ["gamma_ranges.json", "gamma_ranges.md"]
    capsys.readouterr()
    assert main(["reproduce", "gamma-ranges", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == (
        f"replaced an earlier run in {out}: overwrote gamma_ranges.json, gamma_ranges.md")


def test_broken_pipe_exits_quietly() -> None:
    cmd = [sys.executable, "-m", "crident.cli", *GUIDE]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader is gone before the command writes
    err = p.stderr.read().decode()
    p.stderr.close()
    assert p.wait(timeout=60) in (0, 141)
    assert "Traceback" not in err and "BrokenPipe" not in err and err == ""
    r = subprocess.run(["bash", "-c", f"{' '.join(cmd)} | head -1; echo rc=${{PIPESTATUS[0]}}"],
                       capture_output=True, text=True, timeout=60)
    assert r.stdout.splitlines()[0].split() == ["kind", "zippered"]
    assert r.stdout.splitlines()[-1] in ("rc=0", "rc=141") and r.stderr == ""


def test_ctrl_c_during_a_design_leaves_the_old_folder_and_no_temporary(tmp_path: Path) -> None:
    import signal

    spec, out = tmp_path / "d.toml", tmp_path / "out"
    spec.write_text(DESIGN.replace("starts = 1", "starts = 100000"))  # runs until interrupted
    out.mkdir()
    (out / "old.txt").write_text("old")
    p = spawn([sys.executable, "-m", "crident.cli", "design", str(spec), "--out", str(out)],
              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.perf_counter()
    while not list(tmp_path.glob(".out.crident-tmp-*")) and time.perf_counter() - t0 < 60:
        time.sleep(0.02)  # the run folder exists: the solve has started
    assert list(tmp_path.glob(".out.crident-tmp-*")), "the run never started"
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    p.wait(timeout=60)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["d.toml", "out"]
    assert _snapshot(out) == {"old.txt": b"old"}


def test_runs_that_share_no_file_coexist_in_one_folder(tmp_path: Path) -> None:
    out = tmp_path / "results"
    with io.run_output(out, "crident reproduce table1") as rd:
        io.write_json(rd / "table1.json", [1])
        (rd / "table1").mkdir()
        io.atomic_write_text(rd / "table1" / "a.md", "a")
    with io.run_output(out, "crident reproduce table2") as rd:
        io.write_json(rd / "table2.json", [2])
    assert (out / "table1.json").is_file() and (out / "table1" / "a.md").is_file() and (out / "table2.json").is_file()
    doc = json.loads((out / io.MANIFEST).read_text())
    assert [r["command"] for r in doc["runs"]] == ["crident reproduce table1", "crident reproduce table2"]
    # a later table1 run replaces only the earlier table1 run; its stale file goes, table2 stays
    with io.run_output(out, "crident reproduce table1") as rd:
        io.write_json(rd / "table1.json", [3])
    assert not (out / "table1" / "a.md").exists() and (out / "table2.json").is_file()
    doc = json.loads((out / io.MANIFEST).read_text())
    assert [r["command"] for r in doc["runs"]] == ["crident reproduce table2", "crident reproduce table1"]
