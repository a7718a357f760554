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


def plot_loopshaping(bounds: LoopshapingBounds, path: str | Path, sigma: dict[str, Any] | None = None,
                     title: str = "") -> Path:
    """One panel per bounded ``T``: ``c_T`` over frequency (``sigma_max(T)`` beside it when given), lines that
    are unavailable / undefined / unconverged shaded, unbounded lines marked on the top edge; a last panel with
    the upper and lower bounds of ``mu(N11)`` and the unity line.  Returns the written path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    which = bounds.which
    lines = bounds.c[which[0]].shape[0]
    x = bounds.frequencies if bounds.frequencies is not None else np.arange(1, lines + 1, dtype=float)
    xlabel = "frequency (rad/min)" if bounds.frequencies is not None else "line"
    sig = {k: _sigma(k, v, lines) for k, v in (sigma or {}).items()}
    fig, axes = plt.subplots(len(which) + 1, 1, figsize=(7, 2.6 * (len(which) + 1)), sharex=True)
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
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
