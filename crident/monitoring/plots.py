"""Figures of an analysed cycle (matplotlib, Agg; written through :func:`crident.io.save_figure`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_etfe", "plot_robustness"]


def _figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Any, np.ndarray]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def plot_etfe(analysis: Any, path: str | Path, title: str = "") -> Path:
    """The ETFE per element in the complex plane with its confidence circles (the element's own lines), and
    the fitted model's response on the analysed lines."""
    from crident.io import save_figure

    b = analysis.bound
    G = b.estimate.response
    p, m = G.shape[1:]
    fig, axes = _figure(p, m, (4.0 * m, 3.6 * p))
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
    fig.suptitle(f"{title} ETFE and {b.level:.0%} circles ({b.cycles} cycles)".strip())
    fig.tight_layout()
    return save_figure(fig, path, dpi=90)


def plot_robustness(analysis: Any, path: str | Path, title: str = "") -> Path:
    """``rho(E_m H^)`` (small gain) and the bounds of the structured RS ``mu`` per line, against 1."""
    from crident.io import save_figure

    fig, axes = _figure(1, 1, (6.0, 3.6))
    ax = axes[0, 0]
    w = analysis.frequencies
    ax.semilogx(w, analysis.rho, "o-", ms=3, label="rho(E_m H^) (small gain)")
    ax.semilogx(w, analysis.rs_upper, "s-", ms=3, label="RS mu upper")
    ax.semilogx(w, analysis.rs_lower, "--", label="RS mu lower")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("w (rad/min)")
    ax.set_ylabel("per line")
    ax.legend(fontsize=7)
    ax.set_title(f"{title} robust stability".strip())
    fig.tight_layout()
    return save_figure(fig, path, dpi=90)
