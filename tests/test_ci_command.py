"""CI runs exactly the README's test command (``.ci/run``), in parallel on two workers with pytest-xdist, whose
package is in the ``test`` extra."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = 'pip install -e ".[test]" && python -m pytest -q -n 2 --dist loadfile'


def test_readme_and_ci_run_the_same_parallel_test_command() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```bash\n(.*?)```", readme, re.S)
    assert block is not None and COMMAND in block.group(1).splitlines(), block
    ci = [line for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
          if "pytest" in line and not line.lstrip().startswith("#")]
    assert ci == [f"python -m {COMMAND}"], ci
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]
    assert any(re.fullmatch(r"pytest-xdist>=3(\.\d+)*", d) for d in extra["test"]), extra["test"]
