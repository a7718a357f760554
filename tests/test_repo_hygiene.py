"""The repository's text files carry no merge-conflict markers (a half-resolved merge must not land)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUFFIXES = {".py", ".md", ".toml", ".rst", ".txt", ".cfg", ".json", ".yml", ".yaml"}
SKIP = {".git", "_build", "__pycache__", ".pytest_cache", ".ruff_cache"}
MARKER = re.compile(r"^(<{7} |>{7} |={7}$)")


def _files() -> list[Path]:
    out = []
    for p in ROOT.rglob("*"):
        if p.is_file() and p.suffix in SUFFIXES and not SKIP & set(p.relative_to(ROOT).parts):
            out.append(p)
    return out


def test_no_merge_conflict_markers() -> None:
    bad = []
    for p in _files():
        lines = p.read_text(errors="replace").splitlines()
        for i, line in enumerate(lines, 1):
            if MARKER.match(line) and not (line.startswith("=") and p.suffix == ".rst"):
                bad.append(f"{p.relative_to(ROOT)}:{i}: {line[:40]}")
    assert len(_files()) > 50
    assert not bad, "merge-conflict markers:\n" + "\n".join(bad)
