"""Figures of designed signals: one cycle of every signal in time beside its power spectrum.

``signals_figure(T, signals, title="", axes=None)`` draws into a new figure (a bare matplotlib ``Figure``, not
through pyplot), or into ``axes`` (``2 len(signals)`` matplotlib axes, one row of two per signal) for a notebook's
own figure; it returns the figure either way.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

CHANNEL_STYLES = ({"color": "tab:blue", "lw": 1.6, "ls": "-", "zorder": 3},
                  {"color": "tab:orange", "lw": 1.0, "ls": "--", "zorder": 4})
"""Line styles of channel 1 and 2 in the case figures: in the modified zippered cases u1 and u2 nearly coincide
(the correlated lines dominate both), so channel 2 is dashed and thinner on top of a wider channel 1."""


def signals_figure(T: float, signals: Mapping[str, np.ndarray], title: str = "", axes: Any = None) -> Any:
    """The figure of one case: one cycle of every signal (left) and its power spectrum (right).

    Channel 1 is a wide solid line and channel 2 a thinner dashed one drawn over it (:data:`CHANNEL_STYLES`), so
    a channel that nearly equals the other stays visible (in the spectrum: circles and crosses of the same
    colours); each row's legend sits outside the axes, right of the row; every panel has a y label (the signal,
    in deviation units; the power ``|X_k|^2 / Ns``).

    Parameters
    ----------
    T : float
        Sampling time, minutes.
    signals : dict of str to ndarray
        One period of every signal, arrays ``(Ns, channels)``.
    title : str
        The figure's title.
    axes : sequence of matplotlib Axes, length 2 len(signals), optional
        Draw into these (a notebook's own figure; row-major, a ``(len(signals), 2)`` array works): the figure is
        neither laid out nor written.  Default a new :class:`~matplotlib.figure.Figure` (not through pyplot).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).

    Raises
    ------
    InputError
        ``axes`` that are not ``2 len(signals)`` matplotlib Axes of one figure.
    """
    from crident._figures import panels
    from crident.io import ordered_signals

    names = ordered_signals(signals)
    fig, axes, _own = panels("axes", axes, len(names), 2, figsize=(12, 2.6 * len(names)),
                             what="per signal, one cycle and its spectrum")
    for row, s in enumerate(names):
        x = np.asarray(signals[s], dtype=float).reshape(len(signals[s]), -1)
        Ns = x.shape[0]
        t = np.arange(Ns) * T
        w = 2 * np.pi * np.arange(Ns // 2 + 1) / (Ns * T)
        X = np.abs(np.fft.rfft(x, axis=0)) ** 2 / Ns
        for j in range(x.shape[1]):
            style = CHANNEL_STYLES[j] if j < len(CHANNEL_STYLES) else {"lw": 0.9}
            axes[row, 0].step(t, x[:, j], where="post", label=f"{s}{j + 1}", **style)
            nz = X[:, j] > 1e-12 * max(X.max(), 1e-300)
            marker = ("o", "x")[j % 2]
            axes[row, 1].semilogy(w[nz], X[nz, j], marker, ms=4 if marker == "o" else 5, mfc="none",
                                  label=f"{s}{j + 1}", color=style.get("color"))
        axes[row, 0].set_ylabel(f"{s} (deviation)")
        axes[row, 1].set_ylabel(f"|{s}_k|^2 / Ns")
        lines, labels = axes[row, 0].get_legend_handles_labels()  # one legend per row, beside it: no trace hidden
        axes[row, 1].legend(lines, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8,
                            borderaxespad=0.0)
    axes[-1, 0].set_xlabel("time (min)")
    axes[-1, 1].set_xlabel("frequency (rad/min)")
    axes[0, 0].set_title("one cycle")
    axes[0, 1].set_title("power spectrum")
    if title:
        fig.suptitle(title)
    return fig


