"""The decision after an analysed cycle: a pure function of the analysis (Chapter 4, Section 7).

Default halt rule (issue 20): on the band's lines

* ``small_gain``: ``rho(E_m H^) < 1`` on every line, ``E_m = (P~ - P^) P^-1``;
* ``robust_stability``: the upper bound of the structured RS test ``mu(-L C S~ E) < 1`` on every line;
* ``c_S_available``: ``c_S^`` available (or unbounded) on at least ``share`` of the band's lines;
* ``S_bound``: ``sigma_max(S^) <= c_S^`` on every line where ``c_S^`` is available;
* ``H_bound``: ``sigma_max(H^) <= c_H^`` on every line where ``c_H^`` is finite.

A line of the band that could not be analysed (no full matrix, a singular inverse) fails every criterion
that needs it.  When every criterion holds the session halts; otherwise it continues while the stage has
cycles left, and at the stage's last cycle it moves on: ``redesign`` (the next stage is open loop),
``switch`` (the next stage is a closed-loop test) or ``halt`` (no stage left; the failed criteria stay
recorded).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crident.errors import InputError, require_fraction, require_int

__all__ = ["ACTIONS", "CRITERIA", "Decision", "decide"]

ACTIONS = ("continue", "redesign", "switch", "halt")
"""The decisions: run another cycle, design the next (open-loop) stage, switch to the closed-loop stage, stop."""

CRITERIA = ("data", "analysis", "small_gain", "robust_stability", "c_S_available", "S_bound", "H_bound",
            "closed_loop_gate", "closed_loop")
"""The criteria of the halt rule, in the order they are reported: ``data`` (enough kept cycles to analyse),
``analysis`` (the analysis ran without a refusal or a failed solve), the five conditions of the rule,
``closed_loop_gate`` (the next stage's controller passes the safety gate of :mod:`crident.monitoring.gate`, judged
from the data only) and ``closed_loop`` (the simulated plant's loop with it is stable); the last two are judged
only when the session would switch to the closed-loop stage."""


@dataclass(frozen=True)
class Decision:
    """What the session does after a cycle, and why.

    Attributes
    ----------
    action : str
        One of :data:`ACTIONS`.
    met : bool
        Every criterion of the halt rule holds (the data suffice).
    failed : dict of str to list of int
        Per failed criterion, the DFT bins (lines) where it failed (empty for ``data``).
    reason : str
        One sentence.
    """

    action: str
    met: bool
    failed: dict[str, list[int]] = field(default_factory=dict)
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        """``{action, met, failed, reason}``."""
        return {"action": self.action, "met": self.met, "failed": {k: list(v) for k, v in self.failed.items()},
                "reason": self.reason}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Decision:
        """The inverse of :meth:`to_dict`."""
        return cls(d["action"], bool(d["met"]), {k: [int(x) for x in v] for k, v in d["failed"].items()},
                   d.get("reason", ""))


def _lines(name: str, v: Any, n: int, dtype: Any = float) -> np.ndarray:
    a = np.asarray(v, dtype=dtype).reshape(-1)
    if a.shape != (n,):
        raise InputError(f"{name} must have one value per analysed line ({n}), got shape {np.shape(v)}")
    return a


def decide(analysis: dict[str, Any] | None, *, cycle: int, max_cycles: int, next_kind: str | None,
           share: float = 1.0, next_stable: bool | None = None, failure: str | None = None,
           next_gate: bool | None = None) -> Decision:
    """The decision after cycle ``cycle`` (1-based within the stage) from the analysis' per-line numbers.

    Parameters
    ----------
    analysis : dict or None
        ``None`` when the cycle could not be analysed (too few kept cycles: criterion ``data``).  Otherwise
        per-line arrays over the analysed lines: ``lines`` (int bins), ``rho`` (``rho(E_m H^)``), ``rs_upper``,
        ``c_S``, ``status_S``, ``sigma_S``, ``c_H``, ``status_H``, ``sigma_H``; and ``band`` (the int bins of the
        stage's band; bins of the band not in ``lines`` count as failed).
    cycle : int
        Cycles run in the stage so far, ``>= 1``.
    max_cycles : int
        The stage's cycle limit, ``>= cycle``.
    next_kind : {"open", "closed"} or None
        The kind of the next stage, ``None`` for the last stage.
    share : float
        Share of the band's lines on which ``c_S`` must be available, in ``(0, 1]``.
    failure : str, optional
        Why the analysis of this cycle failed (with ``analysis`` None): the criterion ``analysis`` fails instead of
        ``data``.
    next_stable : bool or None
        Whether the loop of the next (closed-loop) stage is stable; ``False`` turns a ``switch`` into a ``halt``
        with the criterion ``closed_loop`` (``None``: not judged).
    next_gate : bool or None
        Whether the next (closed-loop) stage's controller passed the safety gate; ``False`` turns a ``switch`` into
        a ``halt`` with the criterion ``closed_loop_gate`` (``None``: not judged).

    Returns
    -------
    Decision
    """
    max_cycles = require_int("max_cycles", max_cycles, 1)
    cycle = require_int("cycle", cycle, 1, max_cycles)
    share = require_fraction("share", share, high_open=False)
    if next_kind not in (None, "open", "closed"):
        raise InputError(f"next_kind must be None, 'open' or 'closed', got {next_kind!r}")
    failed: dict[str, list[int]] = {}
    if analysis is None:
        failed["analysis" if failure else "data"] = []
    else:
        lines = np.asarray(analysis["lines"], dtype=np.int64).reshape(-1)
        n = lines.size
        band = np.asarray(analysis.get("band", lines), dtype=np.int64).reshape(-1)
        missing = np.setdiff1d(band, lines)
        rho = _lines("rho", analysis["rho"], n)
        rs = _lines("rs_upper", analysis["rs_upper"], n)
        cS = _lines("c_S", analysis["c_S"], n)
        stS = _lines("status_S", analysis["status_S"], n, object)
        sS = _lines("sigma_S", analysis["sigma_S"], n)
        cH = _lines("c_H", analysis["c_H"], n)
        stH = _lines("status_H", analysis["status_H"], n, object)
        sH = _lines("sigma_H", analysis["sigma_H"], n)

        def put(name: str, bad: np.ndarray, extra: np.ndarray = missing) -> None:
            b = np.union1d(lines[bad], extra).astype(int)
            if b.size:
                failed[name] = b.tolist()

        with np.errstate(invalid="ignore"):
            put("small_gain", ~(rho < 1.0))
            put("robust_stability", ~(rs < 1.0))
            availS = np.isin(stS, ("available", "unbounded"))
            if band.size == 0 or (availS.sum() < share * band.size - 1e-12):
                failed["c_S_available"] = np.union1d(lines[~availS], missing).astype(int).tolist()
            finite_S = availS & np.isfinite(cS)
            put("S_bound", finite_S & ~(sS <= cS), np.array([], dtype=np.int64))
            finite_H = np.isin(stH, ("available",)) & np.isfinite(cH)
            put("H_bound", finite_H & ~(sH <= cH), np.array([], dtype=np.int64))
    failed = {k: failed[k] for k in CRITERIA if k in failed}
    if not failed:
        return Decision("halt", True, {}, f"every criterion holds after cycle {cycle}: the data suffice")
    names = ", ".join(failed)
    if cycle < max_cycles:
        return Decision("continue", False, failed, f"not met ({names}); {max_cycles - cycle} cycle(s) left")
    if next_kind == "open":
        return Decision("redesign", False, failed, f"not met ({names}) after the stage's {max_cycles} cycles: "
                                                   "design the next stage")
    if next_kind == "closed" and next_gate is False:
        return Decision("halt", False, {**failed, "closed_loop_gate": []},
                        f"not met ({names}) after the stage's {max_cycles} cycles, and the next stage's controller "
                        "fails the closed-loop safety gate: the closed-loop test is refused")
    if next_kind == "closed" and next_stable is False:
        return Decision("halt", False, {**failed, "closed_loop": []},
                        f"not met ({names}) after the stage's {max_cycles} cycles, and the closed loop of the next "
                        "stage is not stable: the closed-loop test cannot run")
    if next_kind == "closed":
        return Decision("switch", False, failed, f"not met ({names}) after the stage's {max_cycles} cycles: "
                                                 "switch to the closed-loop test")
    return Decision("halt", False, failed, f"not met ({names}) and no stage left")
