"""The plot functions' shared plumbing: draw into a new figure, or into the axes a caller (a notebook) gives.

Every plot function of the package takes ``ax`` (one panel) or ``axes`` (several panels, a sequence or array of
the documented count) and returns the :class:`matplotlib.figure.Figure` it drew on:

- with ``ax``/``axes`` given it draws there only: it creates no figure, lays nothing out, writes no file (a
  ``path`` beside them is refused), so a notebook composes its own figure;
- without, :func:`panels` makes a bare :class:`~matplotlib.figure.Figure` (not through pyplot: no backend is
  switched, nothing is left in pyplot's figure list, so an inline notebook backend stays as it is) and
  :func:`finish` lays it out and, given a ``path``, writes it there (:func:`crident.io.save_figure`, atomic).

Base layer: numpy and :mod:`crident.errors` only (matplotlib and :mod:`crident.io` when a plot is drawn).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from crident.errors import InputError


def _describe(value: Any) -> str:
    try:
        n = np.asarray(value, dtype=object).size
    except (TypeError, ValueError):
        return type(value).__name__
    return f"{type(value).__name__} of {n}"


def panels(name: str, given: Any, rows: int, cols: int, *, figsize: tuple[float, float],
           path: str | Path | None = None, what: str = "", layout: str | None = None,
           **subplot_kw: Any) -> tuple[Any, np.ndarray, bool]:
    """The figure and the ``(rows, cols)`` grid of axes a plot draws on.

    Parameters
    ----------
    name : str
        The parameter's name in messages (``"ax"`` or ``"axes"``).
    given : matplotlib Axes, sequence or array of Axes, or None
        The caller's axes (``rows * cols`` of them, in row-major order, on one figure); ``None``: a new figure.
    rows, cols : int
        The grid the plot draws.
    figsize : tuple of float
        Size of a new figure, inches.
    path : str or path-like, optional
        The plot's output file; refused together with ``given`` (a caller's figure is never written).
    what : str, optional
        What the panels are, for the message of a wrong count (``"one per element, p x m"``).
    layout : str, optional
        The new figure's layout engine (``"constrained"``).
    **subplot_kw
        Passed to :meth:`matplotlib.figure.Figure.subplots` for a new figure (``sharex=True``, ...).

    Returns
    -------
    fig : matplotlib.figure.Figure
        The new figure, or the figure of the given axes.
    axes : ndarray of matplotlib Axes, shape (rows, cols)
    own : bool
        True for a new figure.

    Raises
    ------
    InputError
        ``given`` that is not ``rows * cols`` matplotlib Axes of one figure, or ``given`` with a ``path``.
    """
    if given is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize, layout=layout)
        axes = np.asarray(fig.subplots(rows, cols, squeeze=False, **subplot_kw), dtype=object)
        return fig, axes, True
    from matplotlib.axes import Axes

    n = rows * cols
    need = ("one matplotlib Axes" if n == 1 and name == "ax"
            else f"a sequence of {n} matplotlib Axes ({rows} x {cols}{': ' + what if what else ''})")
    if isinstance(given, Axes):
        flat = [given]
    elif isinstance(given, str | bytes):
        flat = []
    else:
        try:
            flat = list(np.asarray(given, dtype=object).ravel())
        except (TypeError, ValueError):
            flat = []
    if len(flat) != n or not all(isinstance(a, Axes) for a in flat):
        raise InputError(f"{name} must be {need}, got {_describe(given)}")
    figs = {id(a.get_figure(root=True)) for a in flat}
    if len(figs) != 1:
        raise InputError(f"{name}: every Axes must belong to one figure, got Axes of {len(figs)} figures")
    if path is not None:
        raise InputError(f"path: with {name} given the plot draws into that figure and writes no file; leave path "
                         "out and save the figure yourself (fig.savefig)")
    return flat[0].get_figure(root=True), np.array(flat, dtype=object).reshape(rows, cols), False


def finish(fig: Any, own: bool, path: str | Path | None, dpi: float | None = None, *, tight: bool = True) -> Any:
    """Lay out a plot's own figure (``tight_layout`` unless ``tight`` is False) and write it to ``path`` when one
    is given (:func:`crident.io.save_figure`); a caller's figure (``own`` False) is left as drawn.  Returns
    ``fig``."""
    if own:
        if tight:
            fig.tight_layout()
        if path is not None:
            from crident.io import save_figure

            save_figure(fig, path, dpi=dpi)
    return fig
