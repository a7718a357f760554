"""Plots of robust-analysis results (matplotlib, imported only when a plot is asked for)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from crident.errors import InputError

if TYPE_CHECKING:
    from crident.robust.loopshaping import LoopshapingBounds

__all__ = ["plot_loopshaping"]


def _sigma(name: str, value: Any, lines: int) -> np.ndarray:
    v = np.asarray(value)
    if v.ndim == 3:
        v = np.linalg.norm(v.astype(complex), 2, axis=(1, 2))
    v = np.asarray(v, dtype=float).reshape(-1)
    if v.shape != (lines,):
        raise InputError(f"sigma[{name!r}] must be (lines,) values or (lines, n, n) matrices with lines = {lines}, "
                         f"got {np.asarray(value).shape}")
    return v


def plot_loopshaping(bounds: LoopshapingBounds, path: str | Path | None = None, sigma: dict[str, Any] | None = None,
                     title: str = "", *, axes: Any = None) -> Any:
    """One panel per bounded ``T``: ``c_T`` over frequency (``sigma_max(T)`` beside it when given), lines that
    are unavailable / undefined / unconverged shaded, unbounded lines marked on the top edge; a last panel with
    the upper and lower bounds of ``mu(N11)`` and the unity line.

    Parameters
    ----------
    bounds : LoopshapingBounds
    path : str or path-like, optional
        Write the figure there (110 dpi; the suffix names the format); not with ``axes``.
    sigma : dict of str to array_like, optional
        ``sigma_max`` of the nominal ``S`` / ``H`` per line, ``(lines,)``, or the matrices ``(lines, n, n)``.
    title : str, optional
        The figure's title (of a new figure only).
    axes : sequence of matplotlib Axes, length ``len(bounds.which) + 1``, optional
        Draw into these (one per bounded ``T``, then the ``mu`` panel): no figure is created and no file written.
        Default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    from crident._figures import finish, panels

    which = bounds.which
    lines = bounds.c[which[0]].shape[0]
    x = bounds.frequencies if bounds.frequencies is not None else np.arange(1, lines + 1, dtype=float)
    xlabel = "frequency (rad/min)" if bounds.frequencies is not None else "line"
    sig = {k: _sigma(k, v, lines) for k, v in (sigma or {}).items()}
    fig, grid, own = panels("axes", axes, len(which) + 1, 1, figsize=(7, 2.6 * (len(which) + 1)), path=path,
                            what=f"one per bounded T of {list(which)}, then mu", sharex=True)
    axes = grid[:, 0]
    tilde = "~" if bounds.on == "data" else "^"
    for ax, k in zip(axes, which, strict=False):
        c, st = bounds.c[k], bounds.status[k]
        fin = np.isfinite(c) & (c > 0)
        ax.loglog(x[fin], c[fin], "b.-", label=f"c_{k}")
        if k in sig:
            ax.loglog(x, sig[k], "k-", label=f"sigma_max({k}{tilde})")
        top = np.nanmax(np.concatenate([c[fin], sig.get(k, np.array([1.0])), [1.0]]))
        unb = st == "unbounded"
        if np.any(unb):
            ax.loglog(x[unb], np.full(unb.sum(), 2 * top), "g^", label="unbounded")
        for name, colour in (("unavailable", "red"), ("undefined", "grey"), ("not_converged", "orange")):
            msk = st == name
            for i in np.flatnonzero(msk):
                lo_x = x[i - 1] if i > 0 else x[i] / 1.05
                hi_x = x[i + 1] if i + 1 < lines else x[i] * 1.05
                ax.axvspan(np.sqrt(lo_x * x[i]), np.sqrt(x[i] * hi_x), color=colour, alpha=0.2, lw=0,
                           label=name if i == np.flatnonzero(msk)[0] else None)
        ax.set_ylabel(f"bound on {k}{tilde}")
        ax.legend(fontsize=7, loc="best")
        ax.grid(True, which="both", alpha=0.3)
    ax = axes[-1]
    for k in which:
        ax.loglog(x, bounds.mu_N11[k], "-", label=f"mu(N11^{k}) upper")
        if np.any(np.isfinite(bounds.mu_N11_lower[k])):
            ax.loglog(x, bounds.mu_N11_lower[k], "--", label=f"mu(N11^{k}) lower")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_ylabel("mu")
    ax.set_xlabel(xlabel)
    ax.legend(fontsize=7, loc="best")
    ax.grid(True, which="both", alpha=0.3)
    if title and own:
        fig.suptitle(title)
    return finish(fig, own, path, dpi=110)
