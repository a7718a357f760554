"""Small HTML fragments for notebook display (the ``_repr_html_`` of results, responses, records and sessions).

A fragment is one root element (``<div class="crident">``), well-formed as XML too (every tag closed, attributes
quoted, no named entity beyond those of :func:`html.escape`), with no script, no style sheet and no external
resource; every text goes through :func:`html.escape`.  The static pages of :mod:`crident.report` are full
documents with their own style sheet; this module is the base layer's (standard library only), so the record and
the solvers can use it.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence
from typing import Any

OK = "color:#070"
BAD = "color:#b00"


def esc(value: Any) -> str:
    """``str(value)`` escaped for HTML text and attribute values."""
    return html.escape(str(value), quote=True)


def fmt(value: Any, digits: int = 6) -> str:
    """A cell's text: floats to ``digits`` significant digits (``nan``, ``inf`` as such), ``None`` as ``-``,
    booleans ``True``/``False``, sequences comma-separated; anything else ``str``."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else str(value)
    if isinstance(value, list | tuple):
        return ", ".join(fmt(v, 4) for v in value)
    if hasattr(value, "dtype") and getattr(value, "ndim", 1) == 0:  # a numpy scalar
        return fmt(value.item(), digits)
    return str(value)


class Raw(str):
    """Markup that :func:`table` and :func:`fields` put into a cell as is (every other value is escaped)."""


def cell(value: Any, digits: int = 6) -> str:
    """The escaped text of a value (:func:`fmt`), or a :class:`Raw` value as it is."""
    return value if isinstance(value, Raw) else esc(fmt(value, digits))


def flag(ok: bool, text: str | None = None) -> Raw:
    """``text`` (default the boolean) in green when ``ok``, else red and bold."""
    t = esc(ok if text is None else text)
    return Raw(f'<span style="{OK}">{t}</span>' if ok else f'<strong style="{BAD}">{t}</strong>')


def table(header: Sequence[str], rows: Iterable[Sequence[Any]], caption: str = "") -> str:
    """A ``<table>`` with a header row and one ``<tr>`` per row (cells through :func:`cell`)."""
    out = ["<table>"]
    if caption:
        out.append(f"<caption>{esc(caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>")
    out += ["<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows]
    out.append("</table>")
    return "".join(out)


def fields(pairs: Iterable[tuple[str, Any]]) -> str:
    """A two-column table of ``(name, value)`` pairs."""
    return "<table>" + "".join(f"<tr><th>{esc(k)}</th><td>{cell(v)}</td></tr>" for k, v in pairs) + "</table>"


def section(title: str, body: str) -> str:
    """A titled part of a fragment (``title`` escaped, ``body`` markup)."""
    return f"<div><strong>{esc(title)}</strong>{body}</div>"


def head_tail(n: int, k: int = 5) -> list[int | None]:
    """The rows a long per-line table shows: all of ``0 .. n-1`` when ``n <= 2 k``, else the first ``k``, ``None``
    (a "..." row) and the last ``k``."""
    return list(range(n)) if n <= 2 * k else [*range(k), None, *range(n - k, n)]


def fragment(title: str, *parts: str) -> str:
    """The one root element: a bold ``title`` (escaped) over the ``parts`` (markup)."""
    return f'<div class="crident"><p><strong>{esc(title)}</strong></p>{"".join(parts)}</div>'


def limited(rows: Sequence[Any], limit: int) -> tuple[list[Any], str]:
    """The first ``limit`` rows and a note of how many are left out (``""`` for none)."""
    rows = list(rows)
    if len(rows) <= limit:
        return rows, ""
    return rows[:limit], f"<p>... and {len(rows) - limit} more</p>"
