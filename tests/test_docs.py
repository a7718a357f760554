"""The documentation site (``docs/``): it builds with no warning, and its two tutorials run as written.

The build is ``sphinx-build -W --keep-going -b html docs OUT`` (every warning an error), in a subprocess.
Each tutorial's ``.. code-block:: python`` blocks are joined in order into one script, run in a fresh folder;
the tutorials assert their own results (limits met, residuals, exports read back, the session's decisions).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
       "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
TUTORIALS = ("design", "monitor")
TUTORIAL_SECONDS = 180.0  # both tutorials together (issue 22's acceptance)
_SECONDS: dict[str, float] = {}

_BLOCK = re.compile(r"^\.\. code-block:: python\n((?:[ \t]*\n|(?: {4}|\t).*\n)+)", re.M)


def code_blocks(path: Path) -> list[str]:
    """The ``.. code-block:: python`` blocks of an rst file, dedented, in order."""
    return [textwrap.dedent(m.group(1)) for m in _BLOCK.finditer(path.read_text(encoding="utf-8"))]


def test_code_blocks_are_extracted_whole() -> None:
    text = ".. code-block:: python\n\n    a = 1\n\n    def f():\n        return a\n\nprose\n\n" \
           ".. code-block:: python\n\n    print(f())\n"
    blocks = [textwrap.dedent(m.group(1)) for m in _BLOCK.finditer(text)]
    assert blocks == ["\na = 1\n\ndef f():\n    return a\n\n", "\nprint(f())\n"]


@pytest.mark.parametrize("name", TUTORIALS)
def test_tutorial_runs_as_written(name: str, tmp_path: Path) -> None:
    blocks = code_blocks(DOCS / "tutorials" / f"{name}.rst")
    assert len(blocks) >= 4, f"{name}.rst: only {len(blocks)} python blocks found"
    script = tmp_path / f"{name}.py"
    script.write_text("\n".join(blocks), encoding="utf-8")
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=ENV, capture_output=True, text=True,
                       timeout=TUTORIAL_SECONDS)
    _SECONDS[name] = time.perf_counter() - t0
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr, r.stderr[-3000:]
    assert r.stdout.strip(), "the tutorial printed nothing"
    if len(_SECONDS) == len(TUTORIALS):
        assert sum(_SECONDS.values()) <= TUTORIAL_SECONDS, _SECONDS


def test_the_documentation_builds_without_a_warning(tmp_path: Path) -> None:
    out = tmp_path / "html"
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                        str(out)], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-6000:]
    assert "WARNING" not in r.stderr, r.stderr[-6000:]
    # the API reference is built from the docstrings: public names of every module are there, with their text
    solvers = (out / "api" / "solvers.html").read_text(encoding="utf-8")
    assert 'id="crident.solvers.solve"' in solvers and "Result" in solvers
    for page, name in (("signals", "crident.signals.modified_zippered"), ("export", "crident.export.plant_export"),
                       ("monitoring", "crident.monitoring.Session"), ("plants", "crident.plants.LinearPlant")):
        assert f'id="{name}' in (out / "api" / f"{page}.html").read_text(encoding="utf-8"), (page, name)
    for name in TUTORIALS:
        html = (out / "tutorials" / f"{name}.html").read_text(encoding="utf-8")
        assert html.count('class="highlight-python') == len(code_blocks(DOCS / "tutorials" / f"{name}.rst"))
