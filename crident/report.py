"""Static HTML pages of a run: the index of ``crident reproduce all``, one page per reproduction, and the design
report of ``crident design``.

The pages are plain HTML and CSS (no script): text escaped with :func:`html.escape`, links and images by paths
relative to the page, every file written atomically (:func:`crident.io.atomic_write_text`).  The reproductions'
pages are built generically from the files each reproduction writes (``TABLE.json``, ``TABLE.md``, PNGs): the
thesis' numbers are the ``paper`` (or ``thesis`` beside ``ours``) entries of the JSON, the claims any ``claims``
list, the solver statistics any entry with a ``solver`` and a status or a time.  So a reproduction needs no code
here to be shown.
"""

from __future__ import annotations

import html
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from crident.io import atomic_write_text

__all__ = ["CSS", "Html", "claims_of", "comparisons_of", "delta_class", "design_report", "index_page",
           "markdown_to_html", "page", "reproduction_page", "solver_stats_of", "table_html"]

CSS = """
body { font-family: sans-serif; margin: 1.5em; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 2px 6px; text-align: left; vertical-align: top; }
th { background: #eee; }
td.num { text-align: right; font-family: monospace; }
.ok { background: #c8f0c8; } .warn { background: #fbe7a1; } .bad { background: #f6b8b8; }
.none { background: #eee; }
img { max-width: 100%; border: 1px solid #ddd; margin: 4px 0; }
figure { margin: 0.5em 0 1em 0; } figcaption { font-size: 0.85em; color: #555; }
code { background: #f4f4f4; padding: 0 2px; }
"""
"""The one style sheet of every page (embedded, so a page is one file beside its images)."""

REL_OK = 0.05
"""Relative deltas at or below this are coloured ``ok`` (green)."""
REL_WARN = 0.20
"""Relative deltas above :data:`REL_OK` and at or below this are ``warn`` (amber); above it ``bad`` (red)."""


class Html(str):
    """Markup that :func:`table_html` puts into a cell as is (every other value is escaped)."""


def _e(v: Any) -> str:
    return html.escape(str(v), quote=True)


def _fmt(v: Any, digits: int = 6) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x, 4) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt(x, 4)}" for k, x in v.items()) + "}"
    return str(v)


def _href(path: str) -> str:
    """A relative path as a URL (each part percent-quoted)."""
    from urllib.parse import quote

    return "/".join(quote(p) for p in str(path).split("/"))


def table_html(header: Sequence[str], rows: Iterable[Sequence[Any]], classes: Iterable[Sequence[str]] | None = None,
               caption: str = "") -> str:
    """An HTML table: ``header`` cells, then one ``<tr>`` per row of ``rows``.

    Parameters
    ----------
    header : sequence of str
        The column titles (escaped).
    rows : iterable of sequences
        The cells: an :class:`Html` value goes in as markup, a number right-aligned (floats to 6 significant
        digits), anything else escaped.
    classes : iterable of sequences of str, optional
        Per row, per cell, a CSS class (``""`` for none), e.g. from :func:`delta_class`.
    caption : str, optional
        The table's caption (escaped).
    """
    out = ["<table>"]
    if caption:
        out.append(f"<caption>{_e(caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>")
    cls_rows = iter(classes) if classes is not None else None
    for r in rows:
        cls = list(next(cls_rows)) if cls_rows is not None else [""] * len(r)
        cells = []
        for v, c in zip(r, cls + [""] * (len(r) - len(cls)), strict=False):
            kinds = [c] if c else []
            if isinstance(v, int | float) and not isinstance(v, bool):
                kinds.append("num")
            attr = f' class="{" ".join(kinds)}"' if kinds else ""
            cells.append(f"<td{attr}>{v if isinstance(v, Html) else _e(_fmt(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def page(title: str, body: str) -> str:
    """A complete HTML document with :data:`CSS` and ``body`` (markup)."""
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{_e(title)}</title>\n'
            f"<style>{CSS}</style>\n</head>\n<body>\n<h1>{_e(title)}</h1>\n{body}\n</body>\n</html>\n")


# --------------------------------------------------------------------------------------------- Markdown
_INLINE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)|\[([^\]]+)\]\(([^)\s]+)\)|`([^`]+)`|\*\*([^*]+)\*\*")


def _inline(text: str) -> str:
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(_e(text[pos:m.start()]))
        if m.group(2) is not None:
            out.append(f'<img src="{_e(m.group(2))}" alt="{_e(m.group(1))}">')
        elif m.group(4) is not None:
            out.append(f'<a href="{_e(m.group(4))}">{_e(m.group(3))}</a>')
        elif m.group(5) is not None:
            out.append(f"<code>{_e(m.group(5))}</code>")
        else:
            out.append(f"<b>{_e(m.group(6))}</b>")
        pos = m.end()
    out.append(_e(text[pos:]))
    return "".join(out)


def _cells(line: str) -> list[str]:
    s = line.strip()
    s = s[1:] if s.startswith("|") else s
    s = s[:-1] if s.endswith("|") else s
    return [c.strip() for c in s.split("|")]


def markdown_to_html(text: str, shift: int = 1) -> str:
    """The Markdown the reproductions write (headings, paragraphs, ``-`` lists, pipe tables, code blocks,
    images, links, inline code, bold) as HTML; headings shifted down by ``shift`` levels (the page has its own
    ``<h1>``).  Everything else is escaped text."""
    lines = text.splitlines()
    out: list[str] = []
    para: list[str] = []
    i = 0

    def flush() -> None:
        if para:
            out.append("<p>" + _inline(" ".join(para)) + "</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        s = line.strip()
        if s.startswith("```"):
            flush()
            j = i + 1
            while j < len(lines) and not lines[j].strip().startswith("```"):
                j += 1
            out.append("<pre>" + _e("\n".join(lines[i + 1:j])) + "</pre>")
            i = j + 1
            continue
        m = re.match(r"(#{1,6})\s+(.*)", s)
        if m:
            flush()
            level = min(6, len(m.group(1)) + shift)
            out.append(f"<h{level}>{_inline(m.group(2))}</h{level}>")
        elif s.startswith("|"):
            flush()
            block = []
            while i < len(lines) and lines[i].strip().startswith("|"):
                block.append(lines[i])
                i += 1
            rows = [_cells(b) for b in block if not re.fullmatch(r"\|?[\s:|-]+\|?", b.strip())]
            if rows:
                head, body = rows[0], rows[1:]
                out.append(table_html(head, [[Html(_inline(c)) for c in r] for r in body]))
            continue
        elif re.match(r"[-*]\s+", s):
            flush()
            items = []
            while i < len(lines) and re.match(r"\s*[-*]\s+", lines[i]):
                items.append("<li>" + _inline(re.sub(r"^\s*[-*]\s+", "", lines[i])) + "</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        elif not s:
            flush()
        else:
            para.append(s)
        i += 1
    flush()
    return "\n".join(out)


# --------------------------------------------------------------------------- reading a reproduction's JSON
_LABEL_KEYS = ("case", "stage", "row", "equation", "id", "name", "signal", "experiment", "design")


def _label(d: Mapping[str, Any], where: str) -> str:
    for k in _LABEL_KEYS:
        v = d.get(k)
        if isinstance(v, str | int) and not isinstance(v, bool):
            return str(v) if not where else f"{where} {v}"
    return where or "-"


def _leaves(v: Any, path: tuple[str, ...] = ()) -> Iterable[tuple[tuple[str, ...], Any]]:
    if isinstance(v, Mapping):
        for k, x in v.items():
            yield from _leaves(x, (*path, str(k)))
    elif isinstance(v, list | tuple) and v and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
        for k, x in enumerate(v):
            yield (*path, str(k)), x
    else:
        yield path, v


def _get(d: Any, path: Sequence[str]) -> Any:
    for p in path:
        if isinstance(d, Mapping) and p in d:
            d = d[p]
        elif isinstance(d, list | tuple) and p.isdigit() and int(p) < len(d):
            d = d[int(p)]
        else:
            return None
    return d


def _number(v: Any) -> float | None:
    if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v)):
        return float(v)
    return None


def delta_class(thesis: float | None, ours: float | None) -> str:
    """The colour of a delta: ``ok`` when ``|ours - thesis| <= REL_OK max(|thesis|, 1e-12)``, ``warn`` up to
    :data:`REL_WARN`, ``bad`` above, ``none`` when either number is missing."""
    if thesis is None or ours is None:
        return "none"
    rel = abs(ours - thesis) / max(abs(thesis), 1e-12)
    return "ok" if rel <= REL_OK else "warn" if rel <= REL_WARN else "bad"


def _walk(doc: Any, where: str = "", depth: int = 0) -> Iterable[tuple[str, Mapping[str, Any]]]:
    if depth > 6:
        return
    if isinstance(doc, Mapping):
        yield where, doc
        here = _label(doc, where) if where or any(k in doc for k in _LABEL_KEYS) else where
        for k, v in doc.items():
            if k in ("paper", "thesis", "claims", "starts", "history", "values", "stats"):
                continue
            if isinstance(v, Mapping | list):
                yield from _walk(v, here if isinstance(v, list) else (f"{here} {k}".strip()), depth + 1)
    elif isinstance(doc, list):
        for v in doc:
            if isinstance(v, Mapping | list):
                yield from _walk(v, where, depth + 1)


def comparisons_of(doc: Any) -> list[dict[str, Any]]:
    """The thesis' numbers beside ours in a reproduction's JSON ``doc``.

    Every object with a ``paper`` entry gives one comparison per number in it, ours found at the same path in
    the object's ``metrics``, ``design`` or the object itself (a list ``paper.K = [a, b]`` per input: ours at
    ``metrics.u1.K``, ``metrics.u2.K``); an object with ``thesis`` and ``ours`` compares
    them entry by entry.

    Returns
    -------
    list of dict
        ``{"row", "quantity", "thesis", "ours", "delta", "class"}``: ``ours`` and ``delta`` ``None`` when ours
        is not there; ``class`` from :func:`delta_class`.
    """
    out: list[dict[str, Any]] = []
    for where, d in _walk(doc):
        if "paper" in d and isinstance(d["paper"], Mapping | list):
            pairs = []
            for path, tv in _leaves(d["paper"]):
                t = _number(tv)
                if t is None or not path:
                    continue
                ours = None
                for base in (d.get("metrics"), d.get("design"), d):
                    ours = _number(_get(base, path))
                    if ours is not None:
                        break
                if ours is None and len(path) >= 2 and path[-1].isdigit():  # a list per input: CF [u1, u2]
                    ch = f"u{int(path[-1]) + 1}"
                    ours = _number(_get(d.get("metrics"), (*path[:-2], ch, path[-2])))
                    path = (*path[:-2], ch, path[-2]) if ours is not None else path
                pairs.append((path, t, ours))
        elif "thesis" in d and "ours" in d:
            pairs = [(path, t, _number(_get(d["ours"], path))) for path, tv in _leaves(d["thesis"], ())
                     if (t := _number(tv)) is not None]
            pairs = [(p or ("value",), t, o if p else _number(d["ours"])) for p, t, o in pairs]
        else:
            continue
        label = _label(d, where)
        for path, t, o in pairs:
            out.append({"row": label, "quantity": ".".join(path), "thesis": t, "ours": o,
                        "delta": None if o is None else o - t, "class": delta_class(t, o)})
    return out


def claims_of(doc: Any) -> list[dict[str, Any]]:
    """Every claim of a reproduction's JSON ``doc``: the entries of any ``claims`` list (at any depth) that are
    objects with ``holds``, as ``{"id", "claim", "holds", "why"}`` (``holds`` True, False or None: reported
    only; ``why`` the test, the measured numbers and any note)."""
    found: list[dict[str, Any]] = []

    def visit(v: Any, depth: int) -> None:
        if depth > 8:
            return
        if isinstance(v, Mapping):
            for k, x in v.items():
                if k == "claims" and isinstance(x, list):
                    for c in x:
                        if isinstance(c, Mapping) and "holds" in c:
                            found.append(_claim(c))
                elif isinstance(x, Mapping | list):
                    visit(x, depth + 1)
        elif isinstance(v, list):
            for x in v:
                if isinstance(x, Mapping | list):
                    visit(x, depth + 1)

    visit(doc, 0)
    return found


def _claim(c: Mapping[str, Any]) -> dict[str, Any]:
    text = next((str(c[k]) for k in ("claim", "text", "statement", "what", "name") if k in c), "")
    why = []
    for k in ("test", "measured", "why", "reason", "note", "notes", "detail"):
        if c.get(k) not in (None, "", [], {}):
            why.append(f"{k}: {_fmt(c[k])}")
    holds = c.get("holds")
    return {"id": str(c.get("id", "")), "claim": text, "holds": holds if isinstance(holds, bool) else None,
            "why": "; ".join(why)}


def solver_stats_of(doc: Any) -> list[dict[str, Any]]:
    """The solves in a reproduction's JSON ``doc``: every object with a ``solver`` name and a ``status`` or a
    time, as ``{"row", "solver", "status", "starts", "iterations", "seconds"}`` (``starts`` the number of
    starts, ``iterations`` the total over them, ``seconds`` the solve time; ``None`` where not recorded)."""
    out = []
    for where, d in _walk(doc):
        if not isinstance(d.get("solver"), str) or not any(k in d for k in ("status", "solve_seconds", "seconds")):
            continue
        starts = d.get("starts")
        n = len(starts) if isinstance(starts, list) else _number(starts)
        its = _number(d.get("iterations"))
        if its is None and isinstance(starts, list):
            vals = [_number(s.get("iterations")) for s in starts if isinstance(s, Mapping)]
            its = sum(v for v in vals if v is not None) if any(v is not None for v in vals) else None
        secs = _number(d.get("solve_seconds", d.get("seconds")))
        out.append({"row": _label(d, where), "solver": d["solver"], "status": d.get("status"),
                    "starts": None if n is None else int(n), "iterations": None if its is None else int(its),
                    "seconds": secs})
    return out


# ------------------------------------------------------------------------------------ reproduction pages
def _holds_cell(h: bool | None) -> tuple[str, str]:
    return ("holds", "ok") if h is True else ("does not hold", "bad") if h is False else ("reported", "none")


def _sections(doc: Any, figures: Sequence[str], prefix: str = "") -> str:
    """The comparison, claims, solver and figure sections of one reproduction (paths relative to the page)."""
    parts = []
    comp = comparisons_of(doc)
    parts.append(f"<h3>The thesis' numbers beside ours ({len(comp)})</h3>")
    if comp:
        parts.append(table_html(["row", "quantity", "thesis", "ours", "delta", "relative"],
                                [[c["row"], c["quantity"], c["thesis"], c["ours"], c["delta"],
                                  None if c["ours"] is None else abs(c["delta"]) / max(abs(c["thesis"]), 1e-12)]
                                 for c in comp],
                                [["", "", "", "", c["class"], c["class"]] for c in comp]))
    else:
        parts.append("<p>No number of the thesis in this reproduction's JSON.</p>")
    cl = claims_of(doc)
    if cl:
        held = sum(c["holds"] is True for c in cl)
        lost = sum(c["holds"] is False for c in cl)
        parts.append(f"<h3>Claims: {held} hold, {lost} do not, {len(cl) - held - lost} reported</h3>")
        cells = [_holds_cell(c["holds"]) for c in cl]
        parts.append(table_html(["id", "claim", "verdict", "why"],
                                [[c["id"], c["claim"], v[0], c["why"]] for c, v in zip(cl, cells, strict=True)],
                                [["", "", v[1], ""] for v in cells]))
    st = solver_stats_of(doc)
    if st:
        parts.append(f"<h3>Solver statistics ({len(st)} solves)</h3>")
        parts.append(table_html(["row", "solver", "status", "starts", "iterations", "seconds"],
                                [[s["row"], s["solver"], s["status"], s["starts"], s["iterations"], s["seconds"]]
                                 for s in st]))
    if figures:
        parts.append(f"<h3>Figures ({len(figures)})</h3>")
        for f in figures:
            src = _href(prefix + f)
            parts.append(f'<figure><a href="{_e(src)}"><img src="{_e(src)}" alt="{_e(f)}"></a>'
                         f"<figcaption>{_e(f)}</figcaption></figure>")
    return "\n".join(parts)


def _load(folder: Path, name: str | None) -> Any:
    if name is None or not (folder / name).is_file():
        return None
    return json.loads((folder / name).read_text(encoding="utf-8"))


def _main_files(files: Sequence[str]) -> tuple[str | None, str | None, list[str]]:
    top_json = [f for f in files if "/" not in f and f.endswith(".json") and f != "manifest.json"]
    top_md = [f for f in files if "/" not in f and f.endswith(".md")]
    figs = sorted(f for f in files if f.lower().endswith(".png"))
    return (top_json[0] if top_json else None), (top_md[0] if top_md else None), figs


def reproduction_page(folder: str | Path, name: str, files: Sequence[str], write_to: str | Path | None = None) -> Path:
    """Write ``<stem>.html`` for the reproduction ``name`` whose files (relative to ``folder``) are ``files``:
    its Markdown report, then the comparison with the thesis, the claims, the solver statistics and every
    figure.  The page is written into ``write_to`` (default ``folder``; the links assume it ends up in
    ``folder``).  Returns the page's path."""
    folder = Path(folder)
    js, md, figs = _main_files(files)
    stem = Path(js or md or name).stem
    doc = _load(folder, js)
    body = ['<p><a href="index.html">index</a> · files: ' + ", ".join(
        f'<a href="{_e(_href(f))}">{_e(f)}</a>' for f in (js, md) if f) + "</p>"]
    if md:
        body.append(markdown_to_html((folder / md).read_text(encoding="utf-8"), shift=1))
    body.append("<h2>Summary</h2>")
    body.append(_sections(doc, figs))
    dest = Path(write_to or folder) / f"{stem}.html"
    atomic_write_text(dest, page(f"crident reproduce {name}", "\n".join(body)))
    return dest


def index_page(folder: str | Path, entries: Sequence[Mapping[str, Any]], title: str = "crident reproduce all",
               write_to: str | Path | None = None) -> Path:
    """Write ``index.html`` of a ``crident reproduce all`` run in ``folder``.

    Parameters
    ----------
    folder : str or Path
        The run folder (where the reproductions' files are).
    entries : sequence of dict
        One per reproduction: ``name``, ``files`` (its files relative to ``folder``), ``page`` (its own page,
        relative), ``seconds`` (wall time), ``cpu_seconds`` (optional: CPU time, its processes and their
        children), ``exit`` (its exit code) and ``error`` (a message, or ``None``).
    title : str, optional
        The page's title.
    write_to : str or Path, optional
        Where to write the page (default ``folder``).

    Returns
    -------
    Path
        The page.
    """
    folder = Path(folder)
    rows, classes, sections = [], [], []
    for e in entries:
        js, _, figs = _main_files(e.get("files", []))
        doc = _load(folder, js)
        comp, cl = comparisons_of(doc), claims_of(doc)
        worst = max((c["class"] for c in comp), key=("none", "ok", "warn", "bad").index, default="none")
        ok = e.get("error") is None and e.get("exit", 0) == 0
        link = Html(f'<a href="{_e(_href(e["page"]))}">{_e(e["name"])}</a>') if e.get("page") else e["name"]
        rows.append([link, "done" if ok else (e.get("error") or f"exit {e.get('exit')}"), e.get("seconds"),
                     e.get("cpu_seconds"), len(comp), sum(c["class"] == "ok" for c in comp),
                     sum(c["holds"] is True for c in cl), sum(c["holds"] is False for c in cl), len(figs)])
        classes.append(["", "ok" if ok else "bad", "", "", worst, "", "", "bad" if any(
            c["holds"] is False for c in cl) else "", ""])
        sections.append(f'<h2 id="{_e(e["name"])}">{_e(e["name"])}</h2>')
        if e.get("page"):
            sections.append(f'<p>Its own page: <a href="{_e(_href(e["page"]))}">{_e(e["page"])}</a></p>')
        if e.get("error"):
            sections.append(f'<p class="bad">{_e(e["error"])}</p>')
        if doc is not None or figs:
            sections.append(_sections(doc, figs))
    legend = (f"<p>Deltas: <span class=\"ok\">within {REL_OK:.0%}</span> of the thesis, "
              f"<span class=\"warn\">within {REL_WARN:.0%}</span>, <span class=\"bad\">further</span>, "
              "<span class=\"none\">ours not recorded</span>.</p>")
    summary = table_html(["reproduction", "run", "seconds", "CPU seconds", "thesis numbers", f"within {REL_OK:.0%}",
                          "claims hold", "claims do not", "figures"], rows, classes)
    dest = Path(write_to or folder) / "index.html"
    atomic_write_text(dest, page(title, legend + summary + "\n" + "\n".join(sections)))
    return dest


# ------------------------------------------------------------------------------------------ design report
def _design_figures(folder: Path, T: float, signals: Mapping[str, np.ndarray]) -> list[str]:
    """``signals.png`` (one cycle and the spectrum of each signal) and ``state_space.png`` into ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crident.io import ordered_signals, save_figure
    from crident.signals.plots import signals_figure

    names = ordered_signals(signals)
    fig = signals_figure(T, signals)
    fig.tight_layout()
    save_figure(fig, folder / "signals.png", dpi=80)
    # the state-space plot: y2 against y1 (u1 against y1 with one output, u2 against u1 without a plant)
    y = np.asarray(signals["y"]).reshape(len(signals["y"]), -1) if "y" in signals else None
    u = np.asarray(signals[names[0]]).reshape(len(signals[names[0]]), -1)
    if y is not None and y.shape[1] >= 2:
        a, b, la, lb = y[:, 0], y[:, 1], "y1", "y2"
    elif y is not None:
        a, b, la, lb = u[:, 0], y[:, 0], f"{names[0]}1", "y1"
    elif u.shape[1] >= 2:
        a, b, la, lb = u[:, 0], u[:, 1], f"{names[0]}1", f"{names[0]}2"
    else:
        a, b, la, lb = u[:-1, 0], u[1:, 0], f"{names[0]}1(k)", f"{names[0]}1(k+1)"
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(a, b, "o", ms=3, alpha=0.8)
    ax.set_xlabel(la)
    ax.set_ylabel(lb)
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.set_title("state space")
    fig.tight_layout()
    save_figure(fig, folder / "state_space.png", dpi=80)
    return ["signals.png", "state_space.png"]


def design_report(folder: str | Path, result: Any, T: float, *, title: str = "design", spec_file: str = "",
                  files: Sequence[str] = (), exported: Sequence[str] = (), not_exported: str = "") -> Path:
    """Write ``report.html`` (with ``signals.png`` and ``state_space.png``) of a design into ``folder``.

    Parameters
    ----------
    folder : str or Path
        Where the design's files are (the page links them by name).
    result : crident.solvers.Result
        The solve: its ``signals`` (arrays of shape (Ns, channels)), ``residuals`` and ``tol``, ``metrics``
        (CF, PIPS, max_dx, max, min per channel), ``status``, ``feasible``, ``ok``, ``solver``, ``objective``,
        ``starts`` and ``seconds``.
    T : float
        The sampling time (min).
    title : str, optional
        The page's title (the formulation's name).
    spec_file : str, optional
        The spec the design was read from (shown).
    files : sequence of str, optional
        The design's other files beside the page (``signals.csv``, ``design.json``), linked.
    exported : sequence of str, optional
        The files to load into the plant's control system (``[export]``), linked; none: ``not_exported`` says
        why.
    not_exported : str, optional
        Why nothing was exported.

    Returns
    -------
    Path
        The page.
    """
    folder = Path(folder)
    figs = _design_figures(folder, float(T), result.signals)
    ok = bool(getattr(result, "ok", result.feasible))
    body = []
    verdict = "verified: feasible and converged" if ok else "NOT verified: do not run this test"
    starts = result.starts if isinstance(result.starts, list) else []
    its_total = getattr(result, "iterations", None)
    body.append("<h2>Solver</h2>")
    body.append(table_html(["status", "feasible", "verdict", "solver", "objective", "max residual", "tol", "starts",
                            "iterations", "seconds"],
                           [[result.status, result.feasible, verdict, result.solver, result.objective,
                             result.max_residual, result.tol, len(starts), its_total, result.seconds]],
                           [["ok" if result.status in ("optimal", "acceptable") else "bad",
                             "ok" if result.feasible else "bad", "ok" if ok else "bad"] + [""] * 7]))
    if spec_file:
        body.append(f"<p>Spec: <code>{_e(spec_file)}</code></p>")
    body.append("<h2>What to load into the plant's control system</h2>")
    if exported:
        body.append("<ul>" + "".join(f'<li><a href="{_e(_href(f))}">{_e(f)}</a></li>' for f in exported) + "</ul>")
    else:
        body.append(f"<p>No export file: {_e(not_exported or 'the spec has no [export] table')}. The designed "
                    "signal in design units is <code>signals.csv</code> (one period).</p>")
    if files:
        body.append("<p>The design's files: " + ", ".join(
            f'<a href="{_e(_href(f))}">{_e(f)}</a>' for f in files) + "</p>")
    body.append("<h2>Every limit with its residual</h2>")
    res = dict(result.residuals)
    if not res:
        body.append("<p>The design has no constraint.</p>")
    body.append("" if not res else table_html(["constraint", "residual", "tol", "met"],
                           [[k, v, result.tol, bool(v <= result.tol)] for k, v in res.items()],
                           [["", "", "", "ok" if v <= result.tol else "bad"] for v in res.values()]))
    body.append("<h2>Crest factors and PIPS</h2>")
    met = result.metrics
    cols = ("CF", "PIPS", "max_dx", "max", "min")
    body.append(table_html(["channel", *cols], [[ch, *(m.get(c) for c in cols)] for ch, m in met.items()]))
    body.append("<h2>The signals, their spectrum and the state-space plot</h2>")
    for f in figs:
        body.append(f'<figure><img src="{_e(f)}" alt="{_e(f)}"><figcaption>{_e(f)}</figcaption></figure>')
    dest = folder / "report.html"
    atomic_write_text(dest, page(f"design report: {title}", "\n".join(body)))
    return dest
