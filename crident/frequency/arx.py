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
from crident.frequency.data import _as_2d, check_period
from crident.frequency.response import FrequencyResponse


def arx_response(u: Any, y: Any, Ns: int, T: float = 1.0, *, na: int = 2, nb: int = 10, nk: int = 1,
                 lines: Sequence[int] | None = None, skip: int = 0, solver: str = "lstsq") -> FrequencyResponse:
    """Fit ``ARX(na, nb, nk)`` to ``(u, y)`` and return its response on DFT bins of a period of ``Ns``.

    Parameters
    ----------
    u, y : array_like, shapes (N, m) and (N, p)
        Input and output samples.
    Ns : int
        The grid (period in samples).
    T : float, optional
        Sampling time, minutes.
    na, nb, nk : int, optional
        ARX orders (output lags, input coefficients, input delay in samples).
    lines : sequence of int, optional
        Bins ``1 <= k < Ns/2`` (default: all).
    skip : int, optional
        Samples dropped at the start.
    solver : str, optional
        Backend of the least-squares fit (default ``"lstsq"``).

    Returns
    -------
    FrequencyResponse
        Method ``"arx"``, every element defined; ``noise_variance`` is ``None`` (the model's covariance
        is on the parameters, ``ARX.covariance_``).
    """
    from crident.estimation import ARX

    Ns = check_period(Ns)
    if not (np.isfinite(T) and T > 0):
        raise InputError(f"T must be a finite sampling time > 0 (minutes), got {T!r}")
    u = _as_2d("u", u)[skip:]
    y = _as_2d("y", y)[skip:]
    idx = np.arange(1, (Ns + 1) // 2) if lines is None else np.asarray(lines)
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer) or \
            np.any((idx < 1) | (2 * idx >= Ns)):
        raise InputError(f"lines must be integer DFT bins 1 <= k < Ns/2 = {Ns / 2:g}, got {lines!r}")
    model = ARX(na, nb, nk, solver=solver).fit(u, y, T).model_
    G = model.line_response(idx, Ns, T)
    return FrequencyResponse(G, idx.astype(np.int64), Ns, float(T), np.ones(G.shape, dtype=bool), None, method="arx")
