"""crident.io.SessionDir: a session folder that grows by stages, and the atomic JSON state of a monitor."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from crident import io
from crident.errors import InputError


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _manifest(folder: Path) -> dict:
    return json.loads((folder / io.MANIFEST).read_text())  # valid JSON, or this raises


def test_stages_are_appended_and_never_remove_earlier_ones(tmp_path: Path) -> None:
    out = tmp_path / "session"
    s = io.SessionDir(out, command="crident monitor")
    assert s.stages() == [] and not out.exists()  # nothing created before a stage
    with s.stage("design") as st:
        io.write_json(st / "result.json", {"cf": 1.5})
        io.write_signals_csv(st / "signals.csv", 0.5, {"u": np.arange(4.0)})
    design = _snapshot(out / "design")
    assert _manifest(out)["runs"][0]["stage"] == "design"
    with io.SessionDir(out).stage("estimate") as st:  # a new SessionDir object: resuming the session
        io.write_json(st / "model.json", {"a": [0.1, 0.2]})
        (st / "plots").mkdir()
        (st / "plots" / "fit.txt").write_text("x")
    assert s.stages() == ["design", "estimate"]
    assert _snapshot(out / "design") == design  # the earlier stage is byte-identical
    doc = _manifest(out)
    assert doc["session"] is True and doc["complete"] is True
    assert [f["name"] for f in doc["files"]] == ["design/result.json", "design/signals.csv",
                                                  "estimate/model.json", "estimate/plots/fit.txt"]
    files = s.read_stage("estimate")
    assert sorted(files) == ["model.json", "plots/fit.txt"]
    assert json.loads(files["model.json"].read_text()) == {"a": [0.1, 0.2]}
    assert io.read_manifest(out) is not None  # the RunDir reader takes a session manifest too
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left


def test_an_existing_stage_is_refused_unless_replaced(tmp_path: Path) -> None:
    s = io.SessionDir(tmp_path / "s")
    for name, v in (("a", 1), ("b", 2)):
        with s.stage(name) as st:
            io.write_json(st / "x.json", v)
            (st / f"only_{v}.txt").write_text("old")
    with pytest.raises(InputError, match=r"stage 'a': .* exists already; pass replace=True"):
        s.stage("a")
    with s.stage("a", replace=True) as st:
        io.write_json(st / "x.json", 3)
    assert s.stages() == ["b", "a"]  # the rewritten stage moves to the end, b stays
    assert sorted(s.read_stage("a")) == ["x.json"]  # the old stage folder is replaced whole
    assert json.loads((tmp_path / "s" / "a" / "x.json").read_text()) == 3
    assert (tmp_path / "s" / "b" / "only_2.txt").read_text() == "old"
    assert [f["name"] for f in _manifest(tmp_path / "s")["files"]] == ["b/only_2.txt", "b/x.json", "a/x.json"]


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_an_interrupted_stage_leaves_no_file(tmp_path: Path, exc: BaseException) -> None:
    out = tmp_path / "s"
    s = io.SessionDir(out)
    with s.stage("first") as st:
        io.write_json(st / "x.json", 1)
    before = _snapshot(out)
    with pytest.raises(type(exc)):
        with s.stage("second") as st:
            io.write_json(st / "half.json", 2)
            raise exc
    assert _snapshot(out) == before  # no partial file, the manifest untouched
    assert sorted(p.name for p in out.iterdir()) == ["first", io.MANIFEST]
    assert s.stages() == ["first"]
    with pytest.raises(type(exc)):  # an interrupted replacement keeps the old stage
        with s.stage("first", replace=True) as st:
            io.write_json(st / "x.json", 99)
            raise exc
    assert _snapshot(out) == before


def test_partial_stage_and_bad_names(tmp_path: Path) -> None:
    s = io.SessionDir(tmp_path / "s")
    st = s.stage("cycle-1")
    with st:
        io.write_json(st / "x.json", 1)
        st.commit(partial=True)
    assert s.entry("cycle-1")["complete"] is False and _manifest(tmp_path / "s")["complete"] is False
    for bad in ("", "../up", "a/b", ".hidden", io.MANIFEST, 3):
        with pytest.raises(InputError, match=r"stage must be a folder name"):
            s.stage(bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"stage 'nope' is not in .*stages: \['cycle-1'\]"):
        s.read_stage("nope")


def test_read_stage_detects_a_changed_file_and_a_corrupted_manifest(tmp_path: Path) -> None:
    out = tmp_path / "s"
    s = io.SessionDir(out)
    with s.stage("a") as st:
        io.write_json(st / "x.json", [1, 2, 3])
    (out / "a" / "x.json").write_text("[1, 2, 4]\n")
    with pytest.raises(InputError, match=r"x.json differs from its manifest entry"):
        s.read_stage("a")
    assert sorted(s.read_stage("a", verify=False)) == ["x.json"]
    (out / io.MANIFEST).write_text('{"files": [')  # truncated
    with pytest.raises(InputError, match=r"manifest.json: not a valid manifest"):
        s.stages()


def test_a_run_dir_beside_a_session_keeps_the_stages(tmp_path: Path) -> None:
    out = tmp_path / "s"
    with io.SessionDir(out).stage("a") as st:
        io.write_json(st / "x.json", 1)
    with io.run_output(out) as rd:
        io.write_json(rd / "summary.json", 2)
    assert io.SessionDir(out).stages() == ["a"] and (out / "a" / "x.json").is_file()
    with io.SessionDir(out).stage("b") as st:
        io.write_json(st / "y.json", 3)
    assert io.SessionDir(out).stages() == ["a", "b"] and (out / "summary.json").is_file()


def test_state_round_trip_and_corruption_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "mon" / "state.json"
    state = {"cycle": 7, "theta": np.array([0.1 + 0.2, -1e-300]), "bad": np.nan, "name": "é"}
    io.write_state(p, state)
    back = io.read_state(p)
    assert back == {"cycle": 7, "theta": [0.1 + 0.2, -1e-300], "bad": None, "name": "é"}  # repr-exact floats
    assert io.read_state(tmp_path / "none.json", default=None) is None
    with pytest.raises(InputError, match=r"state file .*none.json: does not exist"):
        io.read_state(tmp_path / "none.json")
    text = p.read_text()
    p.write_text(text[: len(text) // 2])  # truncated
    with pytest.raises(InputError, match=rf"state file {p}: truncated or corrupted"):
        io.read_state(p)
    p.write_text(text.replace('"cycle": 7', '"cycle": 8'))  # valid JSON, wrong content
    with pytest.raises(InputError, match=rf"state file {p}: corrupted \(its SHA-256"):
        io.read_state(p)
    p.write_text('{"cycle": 7}')
    with pytest.raises(InputError, match=r"not a crident state file"):
        io.read_state(p)
    io.write_state(p, {"cycle": 9})  # overwriting a corrupted file gives a good one
    assert io.read_state(p) == {"cycle": 9} and sorted(x.name for x in p.parent.iterdir()) == ["state.json"]


def test_leftovers_of_a_killed_process_are_cleared_when_the_stage_is_reopened(tmp_path: Path) -> None:
    out = tmp_path / "s"
    s = io.SessionDir(out)
    with s.stage("a") as st:
        io.write_json(st / "x.json", 1)
    with s.stage("b") as st:
        io.write_json(st / "y.json", 2)
    # a process killed inside stage b's replacement: b moved aside, the new b still in its temporary folder
    aside = out / ".b.crident-old-zz"
    aside.mkdir()
    (out / "b").rename(aside / "b")
    (out / ".b.crident-tmp-zz").mkdir()
    (out / ".b.crident-tmp-zz" / "half.json").write_text("{")
    assert s.stages() == ["a", "b"]
    with pytest.raises(InputError, match="exists already"):  # b is in the manifest: still refused
        s.stage("b")
    with s.stage("c") as st:  # another stage leaves b's leftovers alone
        io.write_json(st / "z.json", 3)
    assert (aside / "b" / "y.json").is_file()
    assert sorted(s.recover("b")) == [".b.crident-old-zz", ".b.crident-tmp-zz"]
    assert s.read_stage("b")["y.json"].read_text() == "2\n"  # the old stage is back, intact
    assert sorted(p.name for p in out.iterdir()) == ["a", "b", "c", io.MANIFEST]


def test_a_failed_manifest_write_puts_the_stage_folder_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "s"
    s = io.SessionDir(out)
    with s.stage("a") as st:
        io.write_json(st / "x.json", 1)
    before = _snapshot(out)

    def broken(path, text):  # the disk fills up while the manifest is written
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io, "atomic_write_text", broken)
    for name, replace in (("a", True), ("b", False)):
        with pytest.raises(OSError, match="No space left"):
            with s.stage(name, replace=replace) as st:
                (st / "x.json").write_text("2\n")  # written; the failure comes at the commit
                seen = st
        assert not seen._open and seen.files  # it failed in the commit, after the files were listed
        assert _snapshot(out) == before  # the old stage a is back, no stage b, the manifest as it was
        assert sorted(p.name for p in out.iterdir()) == ["a", io.MANIFEST]
