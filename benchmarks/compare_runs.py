"""Compare the JSON numbers of two reproduction run folders, field by field (issue 21: "every reproduction's
numbers stay at or below today's crest factors").

Usage::

    python benchmarks/compare_runs.py BASE NEW [--out FILE.md] [--json FILE] [--rtol 0] [--show-times]
                                               [--sub PATTERN REPL ...]

``BASE`` and ``NEW`` are output folders of ``crident reproduce ... --out DIR``: either one folder of a
``reproduce all`` run (``DIR/table2.json``, ``DIR/table2/case1/...``) or a folder of per-table runs, each in its
own subfolder with its own ``manifest.json`` (``DIR/table2/table2.json``; the subfolder name is then dropped,
so the two layouts compare).  ``manifest.json`` files are skipped (they hold file hashes and times).

Every JSON file present in both runs is flattened into ``path -> value`` (dicts by key; lists of dicts by a
naming field -- ``case``, ``name``, ``id``, ``label``, ``signal``, ``key`` -- when every element has a distinct
one, else by index).  Every numeric leaf (bool excluded) whose values differ by more than ``rtol`` relative is
listed.  Fields that are times (a key containing ``seconds``, ``time``, ``wall``, ``cpu``, ``elapsed``) are
not compared unless ``--show-times``.  Fields present in one run only are counted per file.

Each differing field gets a kind: ``CF`` (a key ``CF``/``cf``/``crest...`` or a path through ``CF``), ``obj``
(an ``objective``, minimised by the design), or ``other``; for ``CF`` and ``obj`` a ``worse`` mark says that
NEW's value is the higher one.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

NAME_KEYS = ("case", "name", "id", "label", "signal", "key")
TIME_RE = re.compile(r"seconds|time|wall|cpu|elapsed", re.IGNORECASE)
ROUNDOFF = 1e-9
"""Relative differences up to this are counted apart as round-off in the summary."""
CF_RE = re.compile(r"(^|[^A-Za-z])(CF|cf)([^A-Za-z]|$)|crest", re.IGNORECASE)


def json_files(root: Path) -> dict[str, Path]:
    """The JSON files of a run folder by their name relative to the run (per-table subfolders flattened)."""
    out: dict[str, Path] = {}
    for p in sorted(root.rglob("*.json")):
        if p.name == "manifest.json":
            continue
        rel = p.relative_to(root)
        sub = root / rel.parts[0]
        if len(rel.parts) > 1 and (sub / "manifest.json").exists() and sub != root:
            rel = Path(*rel.parts[1:])
        out.setdefault(rel.as_posix(), p)
    return out


def _list_key(items: list[Any]) -> str | None:
    if not items or not all(isinstance(x, dict) for x in items):
        return None
    for k in NAME_KEYS:
        vals = [x.get(k) for x in items]
        if all(isinstance(v, (str, int)) and not isinstance(v, bool) for v in vals) and len(set(vals)) == len(vals):
            return k
    return None


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """``path -> leaf`` of a JSON value (see the module notes for how lists are keyed)."""
    out: dict[str, Any] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list):
        key = _list_key(obj)
        for i, v in enumerate(obj):
            tag = f"[{key}={v[key]}]" if key else f"[{i}]"
            out.update(flatten(v, f"{prefix}{tag}"))
    else:
        out[prefix] = obj
    return out


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def kind(path: str) -> str:
    """``CF``, ``obj`` or ``other`` (module notes)."""
    parts = re.split(r"[.\[\]=]", path)
    if any(CF_RE.search(p) for p in parts if p):
        return "CF"
    last = [p for p in parts if p][-1] if parts else ""
    if "objective" in last.lower():
        return "obj"
    return "other"


def compare(base: Path, new: Path, rtol: float = 0.0, show_times: bool = False,
            subs: list[tuple[str, str]] | None = None) -> dict[str, Any]:
    """Every differing numeric field of the JSON files both runs have (module notes); ``subs`` are
    ``(pattern, replacement)`` regular-expression substitutions applied to NEW's field paths first (a case
    renamed, e.g. ``("_s0]", "]")``)."""
    fb, fn = json_files(base), json_files(new)
    files = sorted(set(fb) & set(fn))
    report: dict[str, Any] = {"only_base": sorted(set(fb) - set(fn)), "only_new": sorted(set(fn) - set(fb)),
                              "files": {}}
    for name in files:
        a = flatten(json.loads(fb[name].read_text()))
        b = flatten(json.loads(fn[name].read_text()))
        for pat, rep in subs or []:
            b = {re.sub(pat, rep, k): v for k, v in b.items()}
        diffs, equal, compared = [], 0, 0
        for p in sorted(set(a) & set(b)):
            va, vb = a[p], b[p]
            if not (is_number(va) and is_number(vb)):
                if is_number(va) != is_number(vb) and (va is not None or vb is not None):
                    diffs.append({"path": p, "base": va, "new": vb, "kind": kind(p), "rel": None, "worse": None})
                continue
            if TIME_RE.search(p.rsplit(".", 1)[-1]) and not show_times:
                continue
            compared += 1
            fa, fb_ = float(va), float(vb)
            if fa == fb_ or (math.isnan(fa) and math.isnan(fb_)):
                equal += 1
                continue
            rel = abs(fb_ - fa) / max(abs(fa), abs(fb_), 1e-300)
            if rel <= rtol:
                equal += 1
                continue
            k = kind(p)
            diffs.append({"path": p, "base": fa, "new": fb_, "kind": k, "rel": rel,
                          "worse": (fb_ > fa) if k in ("CF", "obj") else None})
        report["files"][name] = {"compared": compared, "equal": equal, "diffs": diffs,
                                 "only_base": len(set(a) - set(b)), "only_new": len(set(b) - set(a)),
                                 "only_base_paths": sorted(set(a) - set(b)), "only_new_paths": sorted(set(b) - set(a))}
    return report


def _fmt(v: Any) -> str:
    if is_number(v):
        return f"{v:.10g}"
    return "-" if v is None else str(v)


def _grouped(names: list[str]) -> str:
    """File names grouped by their first folder: ``table11/ (420 files)``."""
    if not names:
        return "none"
    groups: dict[str, int] = {}
    for n in names:
        head = n.split("/", 1)[0] + ("/" if "/" in n else "")
        groups[head] = groups.get(head, 0) + 1
    return ", ".join(f"`{h}`" + (f" ({c} files)" if h.endswith("/") else "") for h, c in groups.items())


def markdown(report: dict[str, Any], base: Path, new: Path, max_rows: int = 200) -> str:
    lines = [f"Base `{base}`, new `{new}`.", ""]
    if report["only_base"] or report["only_new"]:
        lines += [f"JSON files in base only: {_grouped(report['only_base'])}; in new only: "
                  f"{_grouped(report['only_new'])}.", ""]
    lines += ["| file | numeric fields compared | equal | differ | of them above 1e-9 rel. | CF fields higher in new "
              "(above 1e-9) | CF lower | objectives higher (above 1e-9) | objectives lower | fields base only / new "
              "only |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in report["files"].items():
        d = r["diffs"]
        big = sum(1 for x in d if x["rel"] is None or x["rel"] > ROUNDOFF)
        cfh = sum(1 for x in d if x["kind"] == "CF" and x["worse"])
        cfh9 = sum(1 for x in d if x["kind"] == "CF" and x["worse"] and x["rel"] > ROUNDOFF)
        oh9 = sum(1 for x in d if x["kind"] == "obj" and x["worse"] and x["rel"] > ROUNDOFF)
        cfl = sum(1 for x in d if x["kind"] == "CF" and x["worse"] is False)
        oh = sum(1 for x in d if x["kind"] == "obj" and x["worse"])
        ol = sum(1 for x in d if x["kind"] == "obj" and x["worse"] is False)
        lines.append(f"| {name} | {r['compared']} | {r['equal']} | {len(d)} | {big} | {cfh} ({cfh9}) | {cfl} | "
                     f"{oh} ({oh9}) | {ol} | "
                     f"{r['only_base']} / {r['only_new']} |")
    for name, r in report["files"].items():
        if not r["diffs"]:
            continue
        lines += ["", f"### {name}", "", "| field | kind | base | new | rel. diff | new higher (CF/obj) |",
                  "|---|---|---|---|---|---|"]
        rows = sorted(r["diffs"], key=lambda x: ({"CF": 0, "obj": 1, "other": 2}[x["kind"]], x["path"]))
        for x in rows[:max_rows]:
            mark = "" if x["worse"] is None else ("**yes**" if x["worse"] else "no")
            rel = "-" if x["rel"] is None else f"{x['rel']:.2e}"
            lines.append(f"| `{x['path']}` | {x['kind']} | {_fmt(x['base'])} | {_fmt(x['new'])} | {rel} | {mark} |")
        if len(rows) > max_rows:
            lines.append(f"| ... {len(rows) - max_rows} more | | | | | |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("base", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--out", type=Path, default=None, help="write the Markdown report here (else stdout)")
    ap.add_argument("--json", type=Path, default=None, help="also write the full report as JSON")
    ap.add_argument("--rtol", type=float, default=0.0, help="relative differences up to this are equal")
    ap.add_argument("--show-times", action="store_true", help="compare time fields too")
    ap.add_argument("--max-rows", type=int, default=200, help="differing fields listed per file at most")
    ap.add_argument("--sub", nargs=2, action="append", default=[], metavar=("PATTERN", "REPL"),
                    help="a regular-expression substitution on NEW's field paths, applied in order (repeatable), "
                         "e.g. --sub '_s0\\]' ']'")
    a = ap.parse_args(argv)
    for d in (a.base, a.new):
        if not d.is_dir():
            print(f"not a folder: {d}", file=sys.stderr)
            return 2
    rep = compare(a.base, a.new, a.rtol, a.show_times, [tuple(x) for x in a.sub])
    text = markdown(rep, a.base, a.new, a.max_rows)
    if a.out:
        a.out.write_text(text)
    else:
        print(text)
    if a.json:
        a.json.write_text(json.dumps(rep, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
