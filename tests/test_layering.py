"""The layering rules of ARCHITECTURE.md, checked on the source: every ``.py`` under ``crident/``, ``formulations/``,
``solvers/`` and ``plants/`` is parsed with :mod:`ast` and every import at any depth (``import x``, ``from x
import y``, relative imports resolved, ``importlib.import_module("...")`` with a literal name) is checked against
the table :data:`RULES`.  A reproduction may not use another reproduction's private (``_name``) functions, except
those of ``crident.reproduce.common``.

A known violation that other work is removing is listed, by name, in :data:`ALLOWED`; an entry that no longer
matches anything fails the test too, so the list only shrinks.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"crident": "crident", "formulations": "crident.formulations", "solvers": "crident.solvers",
           "plants": "crident.plants"}
"""Source folder -> the package it is (``[tool.setuptools.package-dir]``)."""

BASE = ("crident.signals", "crident.plants", "crident.record", "crident.systems", "crident.errors", "crident.io",
        "crident.interrupt", "crident.executor")
ABOVE_SOLVERS = ("crident.estimation", "crident.frequency", "crident.control", "crident.robust",
                 "crident.monitoring")
TOP = ("crident.reproduce", "crident.commands", "crident.cli")


@dataclass(frozen=True)
class Rule:
    name: str
    modules: tuple[str, ...]  # the rule binds the modules in these packages
    never: tuple[str, ...]  # ... which never import these
    outside: bool = False  # bind every module *not* in ``modules`` instead


RULES = (
    Rule("the base layer (signals, plants, record, systems, errors, io, interrupt, executor) imports neither "
         "formulations nor solvers nor anything above", BASE,
         ("crident.formulations", "crident.solvers", *ABOVE_SOLVERS, *TOP)),
    Rule("crident.formulations never imports crident.solvers nor anything above", ("crident.formulations",),
         ("crident.solvers", *ABOVE_SOLVERS, *TOP)),
    Rule("crident.solvers never imports estimation, frequency, control, robust, monitoring, commands, cli, "
         "reproduce", ("crident.solvers",), (*ABOVE_SOLVERS, *TOP)),
    Rule("crident.frequency never imports formulations or solvers directly (it estimates through estimation)",
         ("crident.frequency",), ("crident.formulations", "crident.solvers")),
    Rule("nothing outside reproduce, commands and cli imports reproduce, commands or cli", TOP, TOP, outside=True),
)

ALLOWED: dict[tuple[str, str], str] = {
    # (file, imported module): why it is tolerated for now.  Empty: main satisfies every rule.
}
"""Known violations by name, each with its reason; the coordinator removes them once the code has moved."""


def _in(module: str, packages: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def sources() -> list[tuple[Path, str]]:
    """Every source file with its module name (``formulations/core.py`` -> ``crident.formulations.core``)."""
    out = []
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [] if rel.parts == ("__init__",) else [p for p in rel.parts if p != "__init__"]
            out.append((path, ".".join([package, *parts])))
    return out


def _package(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def imports(path: Path, module: str) -> list[tuple[int, str, tuple[str, ...]]]:
    """``(line, imported module, names)`` for every import in the file, at any depth; a ``from x import y``
    yields ``x`` with its names and also ``x.y`` (``y`` may be a submodule)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[tuple[int, str, tuple[str, ...]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, ()) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package(module, path).split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = tuple(a.name for a in node.names)
            out.append((node.lineno, target, names))
            out += [(node.lineno, f"{target}.{n}", ()) for n in names if n != "*"]
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute | ast.Name)
              and (node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            out.append((node.lineno, node.args[0].value, ()))
    return out


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else path.name


def rule_violations() -> tuple[list[str], set[tuple[str, str]]]:
    found, used = [], set()
    for path, module in sources():
        for line, target, _names in imports(path, module):
            if not target.startswith("crident"):
                continue
            for rule in RULES:
                binds = not _in(module, rule.modules) if rule.outside else _in(module, rule.modules)
                if binds and _in(target, rule.never) and not _in(target, (module,)):
                    key = (_rel(path), target)
                    if key in ALLOWED:
                        used.add(key)
                    else:
                        found.append(f"{_rel(path)}:{line}: imports {target} -- rule: {rule.name}")
    return found, used


def test_layering_rules() -> None:
    found, used = rule_violations()
    assert not found, "layering violations:\n" + "\n".join(found)
    stale = sorted(set(ALLOWED) - used)
    assert not stale, f"ALLOWED entries that match nothing any more (remove them): {stale}"


def _reproduction(module: str) -> bool:
    return _in(module, ("crident.reproduce",)) and module not in ("crident.reproduce", "crident.reproduce.common")


def private_uses(path: Path, module: str) -> list[str]:
    """Uses of another reproduction's ``_private`` names: ``from crident.reproduce.x import _f`` and ``x._f``
    through a name bound to a reproduction module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    bound: dict[str, str] = {}  # local name -> reproduction module
    out = []
    for line, target, names in imports(path, module):
        if _reproduction(target) and target != module:
            out += [f"{_rel(path)}:{line}: imports {target}.{n}" for n in names
                    if n.startswith("_") and not n.startswith("__")]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _reproduction(a.name) and a.asname:
                    bound[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                if _reproduction(full):
                    bound[a.asname or a.name] = full
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound
                and bound[node.value.id] != module and node.attr.startswith("_") and not node.attr.startswith("__")):
            out.append(f"{_rel(path)}:{node.lineno}: uses {bound[node.value.id]}.{node.attr}")
    return out


ALLOWED_PRIVATE: dict[str, str] = {
}
"""Known uses of another reproduction's private names, by ``file: module.name``; removed once the code moved."""


def test_no_reproduction_uses_another_reproductions_private_names() -> None:
    found = [msg for path, module in sources() if _in(module, ("crident.reproduce",))
             for msg in private_uses(path, module)]
    keys = {f"{m.split(':')[0]}: {m.rsplit(' ', 1)[1]}" for m in found}
    stale = sorted(set(ALLOWED_PRIVATE) - keys)
    assert not stale, f"ALLOWED_PRIVATE entries that match nothing any more (remove them): {stale}"
    found = [m for m in found if f"{m.split(':')[0]}: {m.rsplit(' ', 1)[1]}" not in ALLOWED_PRIVATE]
    assert not found, ("a reproduction uses another reproduction's private function (move it to the library or "
                       "to crident.reproduce.common):\n" + "\n".join(found))


# ----------------------------------------------------------------------- the checker itself catches violations
@pytest.mark.parametrize(("module", "code", "expected"), [
    ("crident.signals.x", "def f():\n    from crident.solvers import solve\n", "crident.solvers"),
    ("crident.signals.x", "import crident.formulations.core as c\n", "crident.formulations.core"),
    ("crident.formulations.x", "from ..solvers import base\n", "crident.solvers"),
    ("crident.formulations.x", "from crident import solvers\n", "crident.solvers"),
    ("crident.solvers.x", "from crident.control.mpc import MPC\n", "crident.control.mpc"),
    ("crident.estimation.x", "import importlib\nimportlib.import_module('crident.reproduce.table2')\n",
     "crident.reproduce.table2"),
])
def test_the_checker_sees_imports_at_any_depth(tmp_path: Path, module: str, code: str, expected: str) -> None:
    name = module.rpartition(".")[2]
    path = tmp_path / f"{name}.py"
    path.write_text(code)
    targets = [t for _line, t, _names in imports(path, module)]
    assert expected in targets
    assert any(_in(t, r.never) and (not _in(module, r.modules) if r.outside else _in(module, r.modules))
               for t in targets for r in RULES)


def test_the_checker_sees_private_uses(tmp_path: Path) -> None:
    path = tmp_path / "table9.py"
    path.write_text("from crident.reproduce import table2 as t2\nfrom crident.reproduce.table3 import _grid, ok\n"
                    "from crident.reproduce.common import _shared\nx = t2._polish(1) + t2.public()\n")
    found = private_uses(path, "crident.reproduce.table9")
    assert len(found) == 2 and "table3._grid" in found[0] and "table2._polish" in found[1]
