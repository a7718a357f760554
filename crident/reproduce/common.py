"""Shared output code of the reproductions.

Conventions (see the package README): ``signals.csv`` has the header ``k,t_min,u1..um,y1..yp[,r1..rm]``
and exactly one period; JSON rows carry the case, design parameters, constraints, solver, status,
solve_seconds, metrics per signal {CF, PIPS, max_dx, max, min}, the paper's values and the signals
file's path.  The files are written by :mod:`crident.io` (one writer for every command: repr-exact
numbers, atomic writes); :func:`write_signals_csv`, :func:`read_signals_csv`, :func:`write_json` and
:func:`ordered_signals` are its functions, re-exported here.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from crident.io import (
    SIGNAL_ORDER,
    atomic_write_text,
    ordered_signals,
    read_signals_csv,
    save_figure,
    write_json,
    write_signals_csv,
)

__all__ = ["METRIC_COLUMNS", "SIGNAL_ORDER", "atomic_write_text", "format_cell", "markdown_table", "mark_partial",
           "ordered_signals", "plot_case", "plot_state_space", "progress_bar", "read_signals_csv", "short",
           "write_json", "write_signals_csv"]

METRIC_COLUMNS = ("CF", "PIPS", "max_dx", "max", "min")


def short(v: Any) -> str:
    """A claim's numbers in a Markdown line: floats to 4 significant digits, lists and dicts recursively."""
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(short(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {short(x)}" for k, x in v.items()) + "}"
    return str(v)


def format_cell(v: Any, digits: int = 6, missing: str = "") -> str:
    """One value of a table or a claim: ``missing`` for None, a float to ``digits`` significant digits, else
    ``str(v)``."""
    if v is None:
        return missing
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub Markdown table (cells by :func:`format_cell`)."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(format_cell(v) for v in r) + " |" for r in rows]
    return "\n".join(out) + "\n"


@contextlib.contextmanager
def progress_bar(enabled: bool, total: int, desc: str, unit: str = "case", every: float = 1.0) -> Iterator[Any]:
    """A tqdm bar on stderr (``None`` when not ``enabled``) that is closed on leaving the block, and erased
    when the block ends with an exception (an interrupt: the one line saying what was stopped follows).

    While the block runs, the bar shows what is running now (:func:`crident.interrupt.current_activity`, e.g.
    ``table2 case3`` then ``ipopt start 3 of 10``), refreshed every ``every`` seconds, so a case that takes
    minutes still shows which start it is at and the time that passed."""
    bar = None
    stop = None
    watcher = None
    if enabled:
        import threading

        from tqdm import tqdm

        from crident import interrupt

        bar = tqdm(total=total, desc=desc, unit=unit)
        stop = threading.Event()

        def show() -> None:
            shown = ""
            while not stop.wait(every):
                now = interrupt.current_activity()
                if now != shown:
                    bar.set_postfix_str(now if now != "run" else "", refresh=True)
                    shown = now

        watcher = threading.Thread(target=show, name=f"{desc}-progress", daemon=True)
        watcher.start()

    def finish() -> None:
        if stop is not None and watcher is not None:
            stop.set()
            watcher.join()

    try:
        yield bar
    except BaseException:
        finish()
        if bar is not None:
            bar.leave = False
            bar.close()
        raise
    finish()
    if bar is not None:
        bar.close()


def mark_partial(rows: list[dict[str, Any]], what: str) -> None:
    """Mark the rows of an interrupted reproduction: each row is complete, the table is not
    (``"partial": true`` and ``"interrupted"``, what the interrupt stopped)."""
    for r in rows:
        r.update(partial=True, interrupted=what)


def write_table(out: Path, name: str, rows: list[dict[str, Any]], report: Any) -> None:
    """``out/<name>.json`` (the rows) and ``out/<name>.md`` (``report(rows)``), each written atomically."""
    write_json(out / f"{name}.json", rows)
    atomic_write_text(out / f"{name}.md", report(rows))


def interrupted_table(exc: Any, out: Path, name: str, rows: list[dict[str, Any]], report: Any) -> Any:
    """After an interrupt: the completed rows written marked partial (under a deferred interrupt, so both
    files or neither), and the :class:`crident.interrupt.Interrupted` to raise, carrying the rows."""
    from crident import interrupt

    if rows:
        with interrupt.deferred():
            mark_partial(rows, exc.what)
            write_table(out, name, rows, report)
    return interrupt.Interrupted(exc.what, partial=rows or None)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: str | Path) -> Path:
    """Lay out ``fig``, write it to ``path`` as PNG (90 dpi; parent folders created, atomic:
    :func:`crident.io.save_figure`), close it."""
    try:
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return save_figure(fig, path, dpi=90)


def plot_case(path: str | Path | None, T: float, signals: Mapping[str, np.ndarray], title: str = "", *,
              axes: Any = None) -> Any:
    """One figure per case: one cycle in time (left) and the power spectra (right) of every signal
    (:func:`crident.signals.plots.signals_figure`).

    Parameters
    ----------
    path : str or path-like or None
        Write the figure there (PNG, 90 dpi, laid out); ``None`` (or ``axes`` given, then ``path`` must be
        ``None``) writes nothing.
    T : float
        Sampling time, minutes.
    signals : dict of str to ndarray
        One period of every signal, arrays ``(Ns, channels)``.
    title : str, optional
    axes : sequence of matplotlib Axes, length 2 len(signals), optional
        Draw into these (as :func:`~crident.signals.plots.signals_figure`); default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    from crident._figures import finish, panels
    from crident.signals.plots import signals_figure

    if axes is not None:
        panels("axes", axes, len(signals), 2, figsize=(1, 1), path=path, what="per signal, one cycle and its spectrum")
    fig = signals_figure(T, signals, title, axes=axes)
    return finish(fig, axes is None, path, dpi=90)


def plot_state_space(path: str | Path | None, outputs: Mapping[str, np.ndarray], title: str = "", *,
                     ax: Any = None) -> Any:
    """Output state-space plot (y2 against y1) of several cases in one figure (Figure 29).

    Parameters
    ----------
    path : str or path-like or None
        Write the figure there (PNG, 90 dpi); ``None`` writes nothing (and must be ``None`` with ``ax``).
    outputs : dict of str to ndarray
        Per case (the legend's label) its outputs, shape ``(Ns, 2)`` or more columns (the first two drawn).
    title : str, optional
        The panel's title.
    ax : matplotlib Axes, optional
        Draw into it: no figure is created and no file written.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from crident._figures import finish, panels

    fig, grid, own = panels("ax", ax, 1, 1, figsize=(5.5, 5.5), path=path)
    ax = grid[0, 0]
    markers = ("o", "+", "*", "x", "s", "^")
    for i, (label, y) in enumerate(outputs.items()):
        y = np.asarray(y)
        ax.plot(y[:, 0], y[:, 1], markers[i % len(markers)], ms=4, label=label, alpha=0.8)
    ax.set_xlabel("y1")
    ax.set_ylabel("y2")
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)
    return finish(fig, own, path, dpi=90)
