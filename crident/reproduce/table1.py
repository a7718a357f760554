"""Table 1 of the thesis: PRBS, shifted and zippered multisines for the Shell fractionator (2.103).

Prior knowledge tau_H = 74, tau_L = 48 min, alpha = 2, beta = 3, m = 2, T = 4 min.  Every design comes
from the guidelines of :mod:`crident.signals.guidelines` (nothing is typed in):

* shifted PRBS (2.83)-(2.88): T_sw = 64 min, nr = 5, Ns = 31 x 16 = 496 samples, D = 248;
* shifted multisine (2.94)-(2.101): Ns = 350, D = 175, ns = 10 lines on every channel;
* zippered multisine (2.38)-(2.45): Ns = 698, ns = 10 lines per channel (channel 1 on the odd
  harmonics 1, 3, ..., 19, channel 2 on the even ones 2, ..., 20).

The multisines use Guillaume phasing with hf = 0 (no lines above the primary band): the phases
minimise the crest factor (Pólya multistart, then an Ipopt polish of the exact epigraph model).  The
outputs are the plant's periodic steady state.  The bandwidth requirement is checked for every design:
its first excited line at or below w_low and its last primary line at or above w_high (for the PRBS,
the guideline inequalities themselves).

The zippered CFs of the table (1.218, 1.244) are not reached: ten equal lines on the odd (even)
harmonics have a best crest factor of about 1.36 (1.40) here; the readings tried are listed in the
note of ``table1.md``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import formulations as F
from crident import interrupt
from crident.errors import require_int
from crident.plants import shell_fractionator
from crident.reproduce.common import (
    interrupted_table,
    markdown_table,
    plot_case,
    progress_bar,
    write_signals_csv,
    write_table,
)
from crident.reproduce.paper import table
from crident.reproduce.table2 import polya_then_polish
from crident.signals import guidelines, layouts
from crident.signals.metrics import signal_metrics
from crident.signals.prbs import prbs_signal

T = 4.0
PRIOR = {"tau_L": 48.0, "tau_H": 74.0, "alpha": 2.0, "beta": 3.0, "m": 2}
CASES = ("prbs", "shifted", "zippered")
PAPER_ROW = {"prbs": 0, "shifted": 1, "zippered": 2}


@dataclass
class Settings:
    """Search effort: Pólya starts per multisine, the seed and the Ipopt options of the polish."""

    polya_starts: int = 30
    seed: int = 0
    cases: tuple[str, ...] = CASES
    ipopt_options: dict[str, Any] = field(default_factory=dict)
    polish: bool = True

    @classmethod
    def quick(cls) -> Settings:
        """A few Pólya starts and no polish (a first look; the mode the tests use)."""
        return cls(polya_starts=4, polish=False)

    def set_starts(self, n: int) -> None:
        """Use ``n`` (an integer >= 1) Pólya starts per multisine."""
        self.polya_starts = require_int("starts:", n, 1, integral_float=True)


def design(kind: str) -> guidelines.Design:
    """The guideline design of one signal kind for the Shell prior knowledge."""
    return guidelines.design(kind, PRIOR["tau_L"], PRIOR["tau_H"], PRIOR["alpha"], PRIOR["beta"], PRIOR["m"], T=T)


def _bandwidth_check(freqs_first: float, freqs_last: float, d: guidelines.Design) -> list[dict[str, Any]]:
    return [
        {"name": "first excited line <= w_low", "lhs": freqs_first, "rhs": d.w_low,
         "holds": freqs_first <= d.w_low * (1 + 1e-12)},
        {"name": "last primary line >= w_high", "lhs": freqs_last, "rhs": d.w_high,
         "holds": freqs_last >= d.w_high * (1 - 1e-12)},
    ]


def solve_case(kind: str, settings: Settings | None = None) -> dict[str, Any]:
    """Design and (for multisines) optimise one signal; returns signals, metrics and checks."""
    s = settings or Settings()
    d = design(kind)
    plant = shell_fractionator()
    t0 = time.perf_counter()
    if kind == "prbs":
        u = prbs_signal(d.nr, d.switch_samples, channels=PRIOR["m"], D=d.D)
        checks = [i.to_dict() for i in d.inequalities]
        solver, status, feasible = "none (PRBS)", "designed", True
    else:
        if kind == "shifted":
            L = layouts.shifted(PRIOR["m"], d.Ns, T, d.ns, D=d.D, na=0, hf=0.0)
        else:
            L = layouts.zippered(PRIOR["m"], d.Ns, T, d.ns, na=0, hf=0.0)
        agg = "sum" if kind == "zippered" else "max"
        f = F.Formulation(F.Multisine(L), objective=F.CrestFactor(("u",), aggregate=agg),
                          name=f"min CF(u), {kind}")
        res = polya_then_polish(f, s)
        u = res.signals["u"]
        fr = L.frequencies
        prim = np.array([ln.role == "primary" for ln in L.lines])
        checks = _bandwidth_check(float(fr.min()), float(fr[prim].max()), d)
        solver, status, feasible = "polya + ipopt", res.status, res.feasible
    y = plant.periodic_steady_state(u, T)
    secs = time.perf_counter() - t0
    names = [f"u{j + 1}" for j in range(u.shape[1])] + [f"y{j + 1}" for j in range(y.shape[1])]
    mets = signal_metrics(np.column_stack([u, y]))
    return {"design": d, "u": u, "y": y, "checks": checks, "solver": solver, "status": status, "feasible": feasible,
            "seconds": secs, "metrics": {n: {k: float(m[k]) for k in ("CF", "PIPS", "max_dx", "max", "min")}
                                          for n, m in zip(names, mets, strict=True)}}


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the three designs; write ``table1.json``, ``table1.md``, per-case CSV and PNG files.

    Raises
    ------
    crident.interrupt.Interrupted
        On Ctrl-C: the cases completed before it are written, every row ``"partial": true``; ``partial``
        holds their rows (``None`` if none).
    """
    s = settings or Settings()
    out = Path(out_dir)
    paper = table("table1_shell_design_parameters")["rows"]
    rows: list[dict[str, Any]] = []
    with progress_bar(progress, len(s.cases), "table1") as bar, interrupt.activity("table1"):
        try:
            for kind in s.cases:
                with interrupt.activity(f"table1 {kind}"):
                    r = solve_case(kind, s)
                    with interrupt.deferred(f"writing table1 {kind}"):  # the case's files and its row, or none
                        rows.append(_case_row(kind, r, out, paper))
                if bar is not None:
                    bar.update(1)
        except interrupt.Interrupted as exc:
            raise interrupted_table(exc, out, "table1", rows, report_markdown) from None
    write_table(out, "table1", rows, report_markdown)
    return rows


def _case_row(kind: str, r: dict[str, Any], out: Path, paper: list[dict[str, Any]]) -> dict[str, Any]:
    """Write the case's ``signals.csv`` and figure; returns its JSON row."""
    d: guidelines.Design = r["design"]
    sig = {"u": r["u"], "y": r["y"]}
    csv = write_signals_csv(out / "table1" / kind / "signals.csv", T, sig)
    plot_case(out / "table1" / kind / "signals.png", T, sig, title=f"Table 1: {kind} (Shell fractionator)")
    p = paper[PAPER_ROW[kind]]
    return {
        "case": kind,
        "design": {"T": d.T, "Ns": d.Ns, "ns": d.ns, "D": d.D, "T_sw": d.T_sw, "nr": d.nr,
                   "w_low": d.w_low, "w_high": d.w_high, "cycle_min": d.Ns * d.T},
        "bandwidth": r["checks"],
        "bandwidth_met": all(c["holds"] for c in r["checks"]),
        "solver": r["solver"], "status": r["status"], "feasible": r["feasible"],
        "solve_seconds": r["seconds"], "metrics": r["metrics"],
        "paper": {"Ns": p["Ns"], "D": p["D"], "cycle_min": p["cycle_min"], "CF": p["CF"],
                  "w_low": p["w_low"], "w_high": p["w_high"], **({"T_sw": p["T_sw"]} if "T_sw" in p else {})},
        "signals": str(csv.relative_to(out)),
    }


def report_markdown(rows: list[dict[str, Any]]) -> str:
    """The Markdown report of :func:`reproduce`'s rows (ours beside the thesis, and the note on the gap)."""
    header = ["signal", "Ns", "Ns paper", "D", "D paper", "cycle (min)", "paper", "CF u1", "CF u2", "CF paper",
              "bandwidth met"]
    body = [[r["case"], r["design"]["Ns"], r["paper"]["Ns"], r["design"]["D"] or 0, r["paper"]["D"],
             r["design"]["cycle_min"], r["paper"]["cycle_min"], r["metrics"]["u1"]["CF"], r["metrics"]["u2"]["CF"],
             " / ".join(f"{c:.3f}" for c in r["paper"]["CF"]), r["bandwidth_met"]] for r in rows]
    note = ("The zippered multisine puts ten equal lines on the odd (channel 1) and even (channel 2) harmonics "
            "1..20 of Ns = 698 (hf = 0); the best crest factors found (20 Polya starts: 1.365 and 1.401; the "
            "full run polishes the best with Ipopt) stay above the table's 1.218 and 1.244. Readings tried "
            "without matching both numbers: 20 lines per channel (1.356 / 1.376), ten more zippered lines at "
            "10% power above the band (1.266 / 1.282), a flat single channel of 10 lines (1.388); only a long "
            "secondary band (164 zippered lines at 10% amplitude) goes below (1.135 / 1.147), which contradicts "
            "the table's hf = 0. The gap is reported, not closed.")
    return "\n".join(["# Table 1: Shell fractionator signals (ours beside the thesis)", "",
                      markdown_table(header, body), "", note, ""])
