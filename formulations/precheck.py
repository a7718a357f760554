"""A feasibility pre-check of a model's limits, before any solve: limits that no phase choice can meet.

With fixed line amplitudes (free phases only) the power of every signal in line form is a constant of the
model: by Parseval, channel ``c`` of a signal whose lines lie on distinct DFT bins strictly between 0 and
``Ns/2`` has ``rms(x_c)^2 = sum_l |coef_lc a_l|^2 / 2`` whatever the phases (``a_l`` the line's fixed scale),
and its mean is zero.  The same holds for the periodic moves ``dx(k) = x(k) - x(k-1)``, whose line ``l``
carries the factor ``|1 - exp(-j 2 pi i_l / Ns)| = 2 |sin(pi i_l / Ns)|``, and for every signal a linear
block derives from such a signal (:class:`~crident.formulations.LinearSteadyState`, ``Gain``: the per-line
coefficient form of :class:`~crident.formulations.algebra.LineForm`).  Two exact necessary conditions then
follow for any phases:

* ``max_k |x_c(k)| >= rms(x_c)``, so ``|x_c| <= b`` (an :class:`~crident.formulations.AmplitudeLimit`) and
  ``|dx_c| <= d`` (a :class:`~crident.formulations.MoveLimit`) cannot hold when ``b < rms(x_c)`` or
  ``d < rms(dx_c)``;
* for bounds ``lo <= x_c <= hi`` on a zero-mean signal, ``rms(x_c)^2 <= -lo hi`` (the Bhatia-Davis bound on
  the variance), which is the first rule when ``lo = -hi``, and needs ``lo <= 0 <= hi``.

Both are checked with the verification's tolerance added to the limit (a design counts as feasible with a
residual up to ``tol``), so a refusal is never a false one.  Signals whose power depends on the phases
(two lines on one bin, a line on bin 0 or ``Ns/2``) or on free amplitudes (snow lines with free scales)
are not checked: the pre-check only refuses what is certainly infeasible.

:func:`crident.solvers.solve` calls :func:`check_limits` before it builds anything for a backend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from crident.formulations.algebra import LineForm, NumpyOps
from crident.formulations.blocks import AmplitudeLimit, MoveLimit
from crident.formulations.core import Formulation

from crident.errors import InputError

__all__ = ["InfeasibleLimits", "LimitBound", "check_limits", "fixed_rms", "unattainable_limits"]


class InfeasibleLimits(InputError):
    """Limits that no choice of the free phases can meet (:func:`check_limits`); the message names the limit,
    the channel and the bound that rules it out.  ``bounds`` holds every :class:`LimitBound` found."""

    def __init__(self, message: str, bounds: list[LimitBound]) -> None:
        super().__init__(message)
        self.bounds = bounds


@dataclass(frozen=True)
class LimitBound:
    """One limit ruled out by the pre-check.

    Attributes
    ----------
    limit : str
        The limit block's name (``"limit_abs_y"``).
    channel : str
        The channel (``"y2"``).
    quantity : str
        ``"x"`` for an amplitude limit, ``"dx"`` for a move limit (``x`` the signal's name).
    limit_text : str
        The limit as a relation (``"|y2| <= 0.5"``, ``"-0.1 <= y2 <= 0.5"``).
    rms : float
        The fixed rms of the quantity (signal units).
    reason : str
        The bound that rules the limit out, in words.
    """

    limit: str
    channel: str
    quantity: str
    limit_text: str
    rms: float
    reason: str

    def __str__(self) -> str:
        return f"{self.limit} ({self.limit_text}) cannot hold for any phases: {self.reason}"


def _fixed_bins(form: LineForm) -> bool:
    """True when the form's power is a constant of the model: fixed scales, one line per DFT bin, no line on
    bin 0 or ``Ns/2`` (the rms and the zero mean then hold for every phase)."""
    if form.scales is None:
        return False
    Ns = int(form.Ns)
    k = np.mod(np.asarray(form.indices, dtype=np.int64), Ns)
    bins = np.minimum(k, Ns - k)
    if np.any(bins == 0) or np.any(2 * bins == Ns):
        return False
    return int(np.unique(bins).size) == bins.size


def fixed_rms(form: LineForm, moves: bool = False) -> np.ndarray | None:
    """The rms per channel of a signal in line form (``moves=True``: of its periodic moves), when it is the
    same for every phase; ``None`` otherwise (free scales, two lines on one bin, a line on bin 0 or ``Ns/2``).

    Parameters
    ----------
    form : LineForm
        The signal's per-line coefficient form.
    moves : bool
        The rms of ``x(k) - x(k-1)`` (periodic) instead of ``x``.

    Returns
    -------
    numpy.ndarray of shape (channels,) or None
        Signal units.
    """
    if not _fixed_bins(form):
        return None
    amp = np.abs(form.coef * np.asarray(form.scales, dtype=float)[:, None])
    if moves:
        amp = amp * (2.0 * np.abs(np.sin(np.pi * np.asarray(form.indices, dtype=float) / form.Ns)))[:, None]
    return np.sqrt(0.5 * np.sum(amp ** 2, axis=0))


def _num(v: float) -> str:
    return f"{v:.4g}"


def _amplitude_bounds(block: AmplitudeLimit, sig: str, names: list[str], rms: np.ndarray,
                      tol: float) -> list[LimitBound]:
    lo, hi = block.bounds(len(names))
    out = []
    for c, name in enumerate(names):
        if not (np.isfinite(lo[c]) or np.isfinite(hi[c])):
            continue
        text = (f"|{name}| <= {_num(hi[c])}" if lo[c] == -hi[c]
                else f"{_num(lo[c])} <= {name} <= {_num(hi[c])}")
        up, down = hi[c] + tol, tol - lo[c]  # the verification accepts a violation up to tol
        r = float(rms[c])
        slack = 1e-9 * r  # rounding of the rms itself
        if lo[c] == -hi[c]:
            if r - slack > up:
                out.append(LimitBound(block.name, name, "x", text, r,
                                      f"the fixed spectrum gives rms({name}) = {_num(r)} (Parseval), and "
                                      f"max|{name}| >= rms({name}) > {_num(hi[c])}"))
        elif r > slack and (up < 0 or down < 0):
            side = f"{name} <= {_num(hi[c])} < 0" if up < 0 else f"{name} >= {_num(lo[c])} > 0"
            out.append(LimitBound(block.name, name, "x", text, r,
                                  f"{name} has zero mean and rms {_num(r)} > 0, so it takes both signs; "
                                  f"{side} cannot hold"))
        else:
            with np.errstate(invalid="ignore"):
                cap = up * down
            if np.isfinite(cap) and r * r * (1 - 2e-9) > cap:
                out.append(LimitBound(block.name, name, "x", text, r,
                                      f"the fixed spectrum gives rms({name}) = {_num(r)} with zero mean, and a "
                                      f"zero-mean signal within [lo, hi] has rms^2 <= -lo*hi = {_num(cap)} "
                                      f"(Bhatia-Davis)"))
    return out


def _move_bounds(block: MoveLimit, sig: str, names: list[str], rms: np.ndarray, tol: float) -> list[LimitBound]:
    d = np.broadcast_to(np.asarray(block.max_move, dtype=float), (len(names),))
    out = []
    for c, name in enumerate(names):
        r = float(rms[c])
        if r * (1 - 1e-9) > d[c] + tol:
            out.append(LimitBound(block.name, name, "dx", f"|d{name}| <= {_num(d[c])}", r,
                                  f"the fixed spectrum gives rms(d{name}) = {_num(r)} for the periodic moves "
                                  f"(Parseval), and max|d{name}| >= rms(d{name}) > {_num(d[c])}"))
    return out


def unattainable_limits(formulation: Formulation, tol: float = 1e-6) -> list[LimitBound]:
    """The limits of ``formulation`` that no choice of its free phases can meet (see the module notes).

    Parameters
    ----------
    formulation : Formulation
        The model.  Only its :class:`~crident.formulations.AmplitudeLimit` and
        :class:`~crident.formulations.MoveLimit` blocks on signals of fixed power are checked.
    tol : float
        The verification's feasibility tolerance (a limit is ruled out only when even ``limit + tol`` is
        below the bound).

    Returns
    -------
    list of LimitBound
        Empty when nothing is ruled out (which does not mean the model is feasible).
    """
    limits = [b for b in formulation.limits if isinstance(b, (AmplitudeLimit, MoveLimit))]
    if not limits:
        return []
    ctx = formulation.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
    out: list[LimitBound] = []
    for block in limits:
        info = ctx.signal_info.get(block.signal)
        if info is None or info.lines is None:
            continue
        moves = isinstance(block, MoveLimit)
        rms = fixed_rms(info.lines, moves=moves)
        if rms is None or rms.size != len(info.channels):
            continue
        names = list(info.channels)
        if moves:
            out += _move_bounds(block, block.signal, names, rms, tol)
        else:
            out += _amplitude_bounds(block, block.signal, names, rms, tol)
    return out


def check_limits(formulation: Formulation, tol: float = 1e-6) -> None:
    """Refuse a model whose limits no phase choice can meet, at once and before any solve.

    Raises
    ------
    InfeasibleLimits
        (an :class:`~crident.errors.InputError`) naming the first limit ruled out, its channel and the bound
        (``limit_abs_y (|y1| <= 0.5) cannot hold for any phases: ... rms(y1) = 190.5 ...``), with how many
        more there are; every one is in its ``bounds``.
    """
    found = unattainable_limits(formulation, tol)
    if found:
        more = f" ({len(found) - 1} more limit(s) ruled out the same way)" if len(found) > 1 else ""
        raise InfeasibleLimits(f"limits: {found[0]}{more}; scale the signal down (its amplitude) or loosen "
                               "the limit", found)
