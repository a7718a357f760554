"""Uniformity metrics of a point set in the unit box: Weyl sums, the L2-star discrepancy, grid occupancy.

These score how evenly a set of points (the output samples of a design, mapped to ``[0, 1)^p`` by (5.18),
:func:`to_unit_box`) fills the box, whatever design produced them (Chapter 5, Section 3 of the thesis):

* :func:`weyl_sums`: the normalised Weyl sums ``S(l) = (1/N) sum_k exp(j 2 pi l . x_k)`` of (5.6) over the
  set ``W = {l in [-L, L]^p, l != 0}`` of (5.19)-(5.20) (:func:`weyl_set`); :func:`largest_weyl_sum` is
  ``max_l |S(l)|``.  By Weyl's criterion a sequence is equidistributed iff every ``S(l) -> 0``.
* :func:`l2_star_discrepancy`: the L2-star discrepancy by Warnock's formula (the root of
  ``integral over [0,1]^p of (#{x_k in [0, a)} / N - vol [0, a))^2 da``).
* :func:`wraparound_l2_discrepancy`: the wrap-around (periodic) L2 discrepancy; by its Fourier expansion it is
  a weighted sum of the Weyl sums, ``WD^2 = sum_{l != 0} w(l) |S(l)|^2`` with ``w(l) = (4/3)^(p - #{l_c != 0})
  prod_{l_c != 0} 1 / (2 pi^2 l_c^2)`` (:func:`wraparound_weights`), so :func:`wraparound_split` tells how much
  of it a finite ``W(L)`` carries.  The weights fall as ``1 / l_c^2``: the lowest frequencies dominate.
* :func:`weyl_shells`: the largest ``|S(l)|`` on each shell ``max_c |l_c| = 1 .. L`` (which frequencies a
  design balances).
* :func:`uniform_expectations`: the expected squared L2-star and wrap-around discrepancies of ``N`` independent
  uniform points, ``(2^-p - 3^-p) / N`` and ``((3/2)^p - (4/3)^p) / N`` (a reference for a designed set).
* :func:`cell_occupancy`: the share of the cells of a regular grid that hold at least one point.
* :func:`box_filling`: the share of points within a band (10 % of the width) of each edge of the box; a
  uniform set puts 10 % in each, a set that keeps away from the edges less.

:func:`uniformity_metrics` gathers them for one point set; :func:`box_uniformity` scores outputs in a fixed
box ``[-C, C)``, :func:`own_box_uniformity` in the set's own bounding box (so that a design that underfills a
fixed box is scored on how evenly it fills the region it reaches).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crident.errors import InputError, require_finite
from crident.signals.limits import require_int

__all__ = ["box_filling", "box_uniformity", "cell_occupancy", "l2_star_discrepancy", "largest_weyl_sum",
           "own_box_uniformity", "to_unit_box", "uniform_expectations", "uniformity_metrics", "weyl_set",
           "weyl_shells", "weyl_sums", "wraparound_l2_discrepancy", "wraparound_split", "wraparound_weights"]


def weyl_set(L: int, p: int, half: bool = False) -> NDArray[np.int64]:
    """The frequency set ``W = {l in {-L..L}^p, l != 0}`` of (5.19)-(5.20).

    Parameters
    ----------
    L : int
        Largest frequency per axis, ``>= 1``.
    p : int
        Dimension (number of outputs), ``>= 1``.
    half : bool
        Keep only one of each pair ``+-l`` (the one whose first nonzero entry is positive): ``S(-l)`` is the
        complex conjugate of ``S(l)``, so the half set carries the same information.

    Returns
    -------
    numpy.ndarray, shape ((2L+1)^p - 1, p) or half of it, int
        The vectors in lexicographic order.
    """
    L = require_int("L", L, 1, what="Weyl frequency bound (W = [-L, L]^p without 0)")
    p = require_int("p", p, 1, what="dimension of the point set")
    rows = [l for l in itertools.product(range(-L, L + 1), repeat=p) if any(l)]
    if half:
        rows = [l for l in rows if next(v for v in l if v != 0) > 0]
    return np.asarray(rows, dtype=np.int64).reshape(-1, p)


def _points(points: ArrayLike, what: str = "points") -> NDArray[np.float64]:
    try:
        x = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be an array of numbers, shape (N, p)") from exc
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise InputError(f"{what} must have shape (N, p) with N >= 1 and p >= 1, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError(f"{what} must be finite")
    return x


def _unit_points(points: ArrayLike) -> NDArray[np.float64]:
    x = _points(points)
    if np.any(x < 0.0) or np.any(x > 1.0):
        raise InputError(f"points must lie in the unit box [0, 1]^p (map them with to_unit_box); got values in "
                         f"[{x.min():.6g}, {x.max():.6g}]")
    return x


def to_unit_box(y: ArrayLike, C: float | ArrayLike) -> NDArray[np.float64]:
    """The change of variables (5.18): ``y_hat_c = (y_c + C_c) / (2 C_c)``, ``[-C, C) -> [0, 1)``.

    Parameters
    ----------
    y : array_like, shape (N, p)
        Samples (units of the output).
    C : float or array_like, shape (p,)
        Half-widths of the box ``C_z > 0`` (scalar or one per column).

    Returns
    -------
    numpy.ndarray, shape (N, p)
        The mapped samples (outside ``[0, 1)`` where ``|y| > C``: they are not clipped).
    """
    x = _points(y, "y")
    c = np.asarray(C, dtype=float).reshape(-1)
    if c.size == 1:
        c = np.full(x.shape[1], c[0])
    if c.shape != (x.shape[1],):
        raise InputError(f"C must be a scalar or one value per column ({x.shape[1]}), got {c.size} values")
    if not np.all(np.isfinite(c) & (c > 0)):
        raise InputError(f"C (the box half-width C_z of (5.18)) must be finite and > 0, got {c.tolist()}")
    return (x + c) / (2.0 * c)


def weyl_sums(points: ArrayLike, L: int, half: bool = False) -> tuple[NDArray[np.int64], NDArray[np.complex128]]:
    """Normalised Weyl sums ``S(l) = (1/N) sum_k exp(j 2 pi l . x_k)`` for every ``l`` of :func:`weyl_set`.

    Parameters
    ----------
    points : array_like, shape (N, p)
        The points (any real values: the sums are periodic in each coordinate with period 1).
    L : int
        Frequency bound, ``>= 1``.
    half : bool
        Only one of each ``+-l`` pair (see :func:`weyl_set`).

    Returns
    -------
    W : numpy.ndarray, shape (n_W, p), int
    S : numpy.ndarray, shape (n_W,), complex
        ``S.real`` and ``S.imag`` are the cosine and sine means of (5.7)-(5.8).
    """
    x = _points(points)
    W = weyl_set(L, x.shape[1], half)
    S = np.exp(2j * np.pi * (x @ W.T)).mean(axis=0)
    return W, S


def largest_weyl_sum(points: ArrayLike, L: int) -> float:
    """``max over l in W of |S(l)|`` (:func:`weyl_sums`), in ``[0, 1]``; 0 would be a perfectly balanced set
    for these frequencies."""
    _W, S = weyl_sums(points, L, half=True)
    return float(np.max(np.abs(S)))


def l2_star_discrepancy(points: ArrayLike) -> float:
    """The L2-star discrepancy of points in ``[0, 1]^p`` by Warnock's formula.

    ``D^2 = 3^-p - (2^(1-p) / N) sum_i prod_c (1 - x_ic^2) + (1 / N^2) sum_i sum_j prod_c (1 - max(x_ic, x_jc))``.
    The same quantity as ``scipy.stats.qmc.discrepancy(x, method="L2-star")``.

    Parameters
    ----------
    points : array_like, shape (N, p)
        Points in the closed unit box.

    Returns
    -------
    float
        ``D`` (the root), in ``[0, 3^(-p/2)]``.
    """
    x = _unit_points(points)
    n, p = x.shape
    t1 = 3.0 ** (-p)
    t2 = 2.0 ** (1 - p) / n * float(np.sum(np.prod(1.0 - x * x, axis=1)))
    t3 = 0.0
    for i0 in range(0, n, 512):  # blocks of rows: memory O(512 N p)
        xi = x[i0 : i0 + 512]
        t3 += float(np.sum(np.prod(1.0 - np.maximum(xi[:, None, :], x[None, :, :]), axis=2)))
    d2 = t1 - t2 + t3 / (n * n)
    return float(np.sqrt(max(d2, 0.0)))


def weyl_shells(points: ArrayLike, L: int) -> list[float]:
    """The largest ``|S(l)|`` (:func:`weyl_sums`) on each shell ``max_c |l_c| = k``, ``k = 1 .. L``.

    The running maximum of the list up to ``k`` is :func:`largest_weyl_sum` over ``W(k)``.

    Parameters
    ----------
    points : array_like, shape (N, p)
        The points (the sums are periodic with period 1 in each coordinate).
    L : int
        The outermost shell, ``>= 1``.

    Returns
    -------
    list of float
        ``L`` values in ``[0, 1]``, the shell ``k = 1`` first.
    """
    W, S = weyl_sums(points, L, half=True)
    shell = np.abs(W).max(axis=1)
    a = np.abs(S)
    return [float(a[shell == k].max()) for k in range(1, int(L) + 1)]


def wraparound_l2_discrepancy(points: ArrayLike) -> float:
    """The wrap-around L2 discrepancy of points in ``[0, 1]^p`` (Hickernell's periodic L2 discrepancy).

    ``WD^2 = -(4/3)^p + (1/N^2) sum_i sum_j prod_c (3/2 - |x_ic - x_jc| (1 - |x_ic - x_jc|))``, the same as
    ``scipy.stats.qmc.discrepancy(x, method="WD")`` (which returns ``WD^2``).  Its Fourier expansion is
    ``sum_{l != 0} w(l) |S(l)|^2`` over the Weyl sums (:func:`wraparound_weights`, :func:`wraparound_split`).

    Parameters
    ----------
    points : array_like, shape (N, p)
        Points in the closed unit box.

    Returns
    -------
    float
        ``WD`` (the root), in ``[0, sqrt((3/2)^p - (4/3)^p)]``.
    """
    x = _unit_points(points)
    n, p = x.shape
    t = 0.0
    for i0 in range(0, n, 512):  # blocks of rows: memory O(512 N p)
        a = np.abs(x[i0 : i0 + 512, None, :] - x[None, :, :])
        t += float(np.sum(np.prod(1.5 - a * (1.0 - a), axis=2)))
    return float(np.sqrt(max(t / (n * n) - (4.0 / 3.0) ** p, 0.0)))


def wraparound_weights(W: ArrayLike) -> NDArray[np.float64]:
    """The weights ``w(l) = (4/3)^(p - #{l_c != 0}) prod_{l_c != 0} 1 / (2 pi^2 l_c^2)`` of the Weyl sums in the
    squared wrap-around L2 discrepancy, ``WD^2 = sum_{l != 0} w(l) |S(l)|^2`` (from ``3/2 - t (1 - t) = 4/3 +
    B_2(t)`` and ``B_2(t) = sum_{h != 0} exp(j 2 pi h t) / (2 pi^2 h^2)`` for ``t`` in ``[0, 1]``).

    Parameters
    ----------
    W : array_like of int, shape (n, p)
        Frequency vectors (:func:`weyl_set`), none of them 0.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The weights; their sum over every ``l != 0`` is ``(3/2)^p - (4/3)^p``.
    """
    w = np.asarray(W)
    if w.ndim != 2 or not np.issubdtype(w.dtype, np.integer) or np.any(~np.any(w != 0, axis=1)):
        raise InputError("W must be an integer array of shape (n, p) without the zero vector")
    nz = w != 0
    f = np.where(nz, 1.0 / (2.0 * np.pi**2 * np.where(nz, w, 1).astype(float) ** 2), 4.0 / 3.0)
    return np.prod(f, axis=1)


def wraparound_split(points: ArrayLike, L: int) -> dict[str, Any]:
    """How much of the squared wrap-around L2 discrepancy the Weyl sums over ``W(L)`` carry.

    Parameters
    ----------
    points : array_like, shape (N, p)
        Points in the closed unit box.
    L : int
        Frequency bound of ``W(L)`` (:func:`weyl_set`), ``>= 1``.

    Returns
    -------
    dict
        ``wraparound_l2`` (``WD``, :func:`wraparound_l2_discrepancy`), ``total`` (``WD^2``), ``in_W``
        (``sum over W(L) of w(l) |S(l)|^2``), ``beyond_W`` (``total - in_W``, the frequencies outside ``W(L)``),
        ``beyond_W_bound`` (the sum of the weights outside ``W(L)``, ``(3/2)^p - (4/3 + b_L)^p`` with
        ``b_L = sum_{0 < |h| <= L} 1 / (2 pi^2 h^2)``: ``beyond_W`` lies in ``[0, beyond_W_bound]`` since
        ``|S| <= 1``), ``share_in_W`` (``in_W / total``, ``nan`` for ``total = 0``), ``L``.
    """
    x = _unit_points(points)
    p = x.shape[1]
    W, S = weyl_sums(x, L)
    in_w = float(np.sum(wraparound_weights(W) * np.abs(S) ** 2))
    d = wraparound_l2_discrepancy(x)
    total = d * d
    b = float(sum(1.0 / (np.pi**2 * h * h) for h in range(1, int(L) + 1)))
    return {"wraparound_l2": d, "total": total, "in_W": in_w, "beyond_W": total - in_w,
            "beyond_W_bound": 1.5**p - (4.0 / 3.0 + b) ** p, "share_in_W": in_w / total if total > 0 else float("nan"),
            "L": int(L)}


def uniform_expectations(N: int, p: int) -> dict[str, float]:
    """The expected squared discrepancies of ``N`` independent points uniform on ``[0, 1]^p``.

    ``E[L2-star^2] = (2^-p - 3^-p) / N`` (``E (F_N(a) - vol a)^2 = vol a (1 - vol a) / N`` integrated over the
    anchored boxes) and ``E[WD^2] = ((3/2)^p - (4/3)^p) / N`` (the kernel's diagonal against its mean).

    Parameters
    ----------
    N : int
        Number of points, ``>= 1``.
    p : int
        Dimension, ``>= 1``.

    Returns
    -------
    dict
        ``l2_star_sq``, ``l2_star_rms`` (its root), ``wraparound_sq``, ``wraparound_rms``, ``N``, ``p``.
    """
    n = require_int("N", N, 1, what="number of points")
    d = require_int("p", p, 1, what="dimension of the point set")
    l2 = (2.0**-d - 3.0**-d) / n
    wd = (1.5**d - (4.0 / 3.0) ** d) / n
    return {"l2_star_sq": l2, "l2_star_rms": float(np.sqrt(l2)), "wraparound_sq": wd,
            "wraparound_rms": float(np.sqrt(wd)), "N": n, "p": d}


def cell_occupancy(points: ArrayLike, cells: int | ArrayLike) -> dict[str, Any]:
    """Occupancy of a regular grid of cells over ``[0, 1)^p``.

    Parameters
    ----------
    points : array_like, shape (N, p)
        Points in the unit box (a point at exactly 1 counts in the last cell).
    cells : int or array_like of int
        Cells per axis (``>= 1``; scalar or one per axis).

    Returns
    -------
    dict
        ``occupied`` (share of cells with at least one point, in ``[0, 1]``), ``occupied_cells``,
        ``cells`` (total), ``empty_cells``, ``max_count`` (points in the fullest cell), ``counts`` (the
        array of counts, shape ``cells``).
    """
    x = _unit_points(points)
    n, p = x.shape
    c = np.asarray(cells).reshape(-1)
    if c.size == 1:
        c = np.full(p, c[0])
    if c.shape != (p,):
        raise InputError(f"cells must be an integer or one integer per axis ({p}), got {c.size} values")
    cc = np.array([require_int(f"cells[{i}]", v, 1, what="cells per axis") for i, v in enumerate(c)])
    idx = np.minimum((x * cc[None, :]).astype(np.int64), cc[None, :] - 1)
    counts = np.zeros(tuple(int(v) for v in cc), dtype=np.int64)
    np.add.at(counts, tuple(idx.T), 1)
    occ = int(np.count_nonzero(counts))
    total = int(counts.size)
    return {"occupied": occ / total, "occupied_cells": occ, "cells": total, "empty_cells": total - occ,
            "max_count": int(counts.max()), "counts": counts}


def box_filling(points: ArrayLike, band: float = 0.1) -> dict[str, Any]:
    """How far a point set reaches into the edges of the unit box: the share of points within ``band`` of
    each edge.

    Parameters
    ----------
    points : array_like, shape (N, p)
        Points in ``[0, 1]^p``.
    band : float
        Width of the band along each edge, a fraction of the box's width in ``(0, 0.5]``.

    Returns
    -------
    dict
        ``edge_shares``: list of ``p`` pairs ``[lower, upper]``, the share of points with ``x_c <= band`` and
        with ``x_c >= 1 - band`` (a uniform set: ``band`` each); ``min_edge_share``: the smallest of them;
        ``band``; ``extent``: per axis ``[min, max]`` of the points.
    """
    x = _unit_points(points)
    b = require_finite("band", band)
    if not 0.0 < b <= 0.5:
        raise InputError(f"band (the width of each edge band, a fraction of the box) must be in (0, 0.5], got {b}")
    lower = np.mean(x <= b, axis=0)
    upper = np.mean(x >= 1.0 - b, axis=0)
    shares = [[float(a), float(c)] for a, c in zip(lower, upper, strict=True)]
    return {"edge_shares": shares, "min_edge_share": float(min(min(v) for v in shares)), "band": b,
            "extent": [[float(lo), float(hi)] for lo, hi in zip(x.min(axis=0), x.max(axis=0), strict=True)]}


def uniformity_metrics(points: ArrayLike, L: int = 6, cells: int = 10) -> dict[str, Any]:
    """The three metrics of one point set in the unit box, JSON-ready.

    Parameters
    ----------
    points : array_like, shape (N, p)
        Points in ``[0, 1]^p`` (for outputs, :func:`to_unit_box` first).
    L : int
        Frequency bound of the largest Weyl sum (compare sets with the same ``L``).
    cells : int
        Cells per axis of the occupancy grid.

    Returns
    -------
    dict
        ``largest_weyl_sum`` (``max |S(l)|`` over ``W(L)``), ``weyl_L``, ``l2_star`` (Warnock),
        ``occupancy`` (share of occupied cells), ``cells_per_axis``, ``empty_cells``, ``max_count``, ``N``,
        ``edge_shares`` and ``min_edge_share`` (:func:`box_filling`, band 10 %).
    """
    x = _unit_points(points)
    occ = cell_occupancy(x, cells)
    fill = box_filling(x, 0.1)
    return {"largest_weyl_sum": largest_weyl_sum(x, L), "weyl_L": int(L), "l2_star": l2_star_discrepancy(x),
            "occupancy": occ["occupied"], "cells_per_axis": int(cells), "empty_cells": occ["empty_cells"],
            "max_count": occ["max_count"], "N": int(x.shape[0]), "edge_shares": fill["edge_shares"],
            "min_edge_share": fill["min_edge_share"]}


def box_uniformity(y: ArrayLike, C: float | ArrayLike, L: int = 6, cells: int = 10) -> dict[str, Any]:
    """:func:`uniformity_metrics` of outputs in the box ``[-C, C)``: ``y`` mapped to the unit box by (5.18)
    (:func:`to_unit_box`), points outside clipped onto it.

    Parameters
    ----------
    y : array_like, shape (N, p)
        Samples (units of the output).
    C : float or array_like, shape (p,)
        Half-widths of the box ``C_z > 0``.
    L, cells : int
        Of :func:`uniformity_metrics`.

    Returns
    -------
    dict
        :func:`uniformity_metrics` of the clipped points, with ``outside`` (how many samples left the box
        before clipping) and ``box`` (``C`` as given: a float, or a list per output).
    """
    x = to_unit_box(y, C)
    outside = int(np.sum(np.any((x < 0) | (x > 1), axis=1)))
    m = uniformity_metrics(np.clip(x, 0.0, 1.0), L=L, cells=cells)
    c = np.asarray(C, dtype=float)
    return {**m, "box": float(c) if c.ndim == 0 else c.tolist(), "outside": outside}


def own_box_uniformity(y: ArrayLike, L: int = 6, cells: int = 10) -> dict[str, Any]:
    """:func:`uniformity_metrics` of samples in their own bounding box: each column mapped to ``[0, 1]`` by
    ``(y_c - min y_c) / (max y_c - min y_c)``.

    Parameters
    ----------
    y : array_like, shape (N, p)
        Samples (units of the output); every column must span a nonzero range.
    L, cells : int
        Of :func:`uniformity_metrics`.

    Returns
    -------
    dict
        :func:`uniformity_metrics` of the mapped points, with ``bounds`` (per column ``[min, max]``, units of
        ``y``).
    """
    x = _points(y, "y")
    lo, hi = x.min(axis=0), x.max(axis=0)
    if not np.all(hi > lo):
        raise InputError(f"y: every column must span a nonzero range for its own bounding box, got ranges "
                         f"{(hi - lo).tolist()}")
    m = uniformity_metrics(np.clip((x - lo) / (hi - lo), 0.0, 1.0), L=L, cells=cells)
    return {**m, "bounds": [[float(a), float(b)] for a, b in zip(lo, hi, strict=True)]}
