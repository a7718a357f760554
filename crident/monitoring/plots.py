"""Figures of an analysed cycle (matplotlib; written through :func:`crident.io.save_figure`, or drawn into a
caller's axes: :mod:`crident._figures`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_etfe", "plot_robustness"]


def plot_etfe(analysis: Any, path: str | Path | None = None, title: str = "", *, axes: Any = None) -> Any:
    """The ETFE per element in the complex plane with its confidence circles (the element's own lines), and
    the fitted model's response on the analysed lines.

    Parameters
    ----------
    analysis : crident.monitoring.analysis.CycleAnalysis
    path : str or path-like, optional
        Write the figure there (90 dpi; the suffix names the format); not with ``axes``.
    title : str, optional
        Leads the figure's title (of a new figure only).
    axes : sequence of matplotlib Axes, length p * m, optional
        Draw into these (row-major, one per element ``p_ij``): no figure is created and no file written.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    from crident._figures import finish, panels

    b = analysis.bound
    G = b.estimate.response
    p, m = G.shape[1:]
    fig, axes, own = panels("axes", axes, p, m, figsize=(4.0 * m, 3.6 * p), path=path,
                            what="one per element p_ij, outputs x inputs")
    t = np.linspace(0.0, 2.0 * np.pi, 49)
    for i in range(p):
        for j in range(m):
            ax = axes[i, j]
            d = b.defined[:, i, j]
            c, r = G[d, i, j], b.radius[d, i, j]
            for cc, rr in zip(c, r, strict=True):
                ax.plot(cc.real + rr * np.cos(t), cc.imag + rr * np.sin(t), color="0.7", lw=0.6)
            ax.plot(c.real, c.imag, "o", ms=3, color="C0", label="ETFE")
            Ph = analysis.P_model[:, i, j]
            ax.plot(Ph.real, Ph.imag, "-", color="C3", lw=1.0, label="model")
            ax.set_title(f"p{i + 1}{j + 1}")
            ax.set_xlabel("Re")
            ax.set_ylabel("Im")
            ax.set_aspect("equal", adjustable="datalim")
    axes[0, 0].legend(fontsize=7)
    if own:
        fig.suptitle(f"{title} ETFE and {b.level:.0%} circles ({b.cycles} cycles)".strip())
    return finish(fig, own, path, dpi=90)


def plot_robustness(analysis: Any, path: str | Path | None = None, title: str = "", *, ax: Any = None) -> Any:
    """``rho(E_m H^)`` (small gain) and the bounds of the structured RS ``mu`` per line, against 1.

    Parameters
    ----------
    analysis : crident.monitoring.analysis.CycleAnalysis
    path : str or path-like, optional
        Write the figure there (90 dpi); not with ``ax``.
    title : str, optional
        Leads the panel's title.
    ax : matplotlib Axes, optional
        Draw into it: no figure is created and no file written.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from crident._figures import finish, panels

    fig, grid, own = panels("ax", ax, 1, 1, figsize=(6.0, 3.6), path=path)
    ax = grid[0, 0]
    w = analysis.frequencies
    ax.semilogx(w, analysis.rho, "o-", ms=3, label="rho(E_m H^) (small gain)")
    ax.semilogx(w, analysis.rs_upper, "s-", ms=3, label="RS mu upper")
    ax.semilogx(w, analysis.rs_lower, "--", label="RS mu lower")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("w (rad/min)")
    ax.set_ylabel("per line")
    ax.legend(fontsize=7)
    ax.set_title(f"{title} robust stability".strip())
    return finish(fig, own, path, dpi=90)
