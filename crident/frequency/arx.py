"""Frequency responses of high-order ARX models, thesis Chapter 3, (3.4).

A high-order ARX model fitted by :class:`crident.estimation.ARX` (least squares through the solver
registry) is evaluated on the DFT lines of a period: ``G(e^{j w_k})`` from
:meth:`crident.plants.ARXModel.line_response`.  With the orders high enough for the plant, the estimate
approaches the truth as the data grow.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from crident.errors import InputError
from crident.frequency.data import grid_record
from crident.frequency.response import FrequencyResponse


def arx_response(u: Any, y: Any = None, Ns: int | None = None, T: float | None = None, *, na: int = 2,
                 nb: int = 10, nk: int = 1, lines: Sequence[int] | None = None, skip: int = 0,
                 solver: str = "lstsq") -> FrequencyResponse:
    """Fit ``ARX(na, nb, nk)`` to ``(u, y)`` and return its response on DFT bins of a period of ``Ns``.

    Parameters
    ----------
    u : ExperimentRecord or array_like, shape (N, m)
        A :class:`crident.record.ExperimentRecord` (several experiments are stacked by
        :meth:`crident.estimation.ARX.fit`), or the input samples (with ``y``).
    y : array_like, shape (N, p)
        Output samples (with raw ``u`` only).
    Ns : int, optional
        The grid (period in samples; default the record's period).
    T : float, optional
        Sampling time, minutes: the record's (must match when given), default 1 for raw arrays.
    na, nb, nk : int, optional
        ARX orders (output lags, input coefficients, input delay in samples).
    lines : sequence of int, optional
        Bins ``1 <= k < Ns/2`` (default: all).
    skip : int, optional
        Whole cycles of the period ``Ns`` dropped at the start of every experiment, default 0.
    solver : str, optional
        Backend of the least-squares fit (default ``"lstsq"``).

    Returns
    -------
    FrequencyResponse
        Method ``"arx"``, every element defined; ``noise_variance`` is ``None`` (the model's covariance
        is on the parameters, ``ARX.covariance_``).
    """
    from crident.estimation import ARX

    rec, Ns = grid_record(u, y, Ns, T, skip, "the ARX response")
    T = rec.T
    idx = np.arange(1, (Ns + 1) // 2) if lines is None else np.asarray(lines)
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer) or \
            np.any((idx < 1) | (2 * idx >= Ns)):
        raise InputError(f"lines must be integer DFT bins 1 <= k < Ns/2 = {Ns / 2:g}, got {lines!r}")
    model = ARX(na, nb, nk, solver=solver).fit(rec).model_
    G = model.line_response(idx, Ns, T)
    return FrequencyResponse(G, idx.astype(np.int64), Ns, float(T), np.ones(G.shape, dtype=bool), None, method="arx")
