"""Table 7 of the thesis: zippered and shifted multisine design parameters for the Weischedel-McAvoy column.

Prior knowledge (Section 9.1): ``tau_dom^L = 5``, ``tau_dom^H = 20`` min, ``alpha = 2``, ``beta = 3``,
``delta = 0``, ``m = 2`` inputs, ``T = 2`` min.  Both rows come from :mod:`crident.signals.guidelines`
(nothing is typed in): the zippered design (2.38)-(2.45) and the shifted design (2.94)-(2.101), with every
guideline inequality reported with both sides.  The thesis' values stand beside ours.

The prior is also checked against the nonlinear column of :mod:`crident.plants.column`: the time constants of
its linearisation at the Table 4 point (the dominant one must lie in ``[tau_L, tau_H]``), and its step
responses are drawn (Figure 37).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crident import interrupt
from crident.errors import InputError
from crident.reproduce.common import markdown_table, progress_bar, write_table
from crident.reproduce.paper import table
from crident.signals import guidelines

T = 2.0
PRIOR = {"tau_L": 5.0, "tau_H": 20.0, "alpha": 2.0, "beta": 3.0, "m": 2, "delta": 0}
CASES = ("zippered", "shifted")
PAPER_ROW = {"zippered": 0, "shifted": 1}
PAPER_SIGNAL = {"zippered": "Multisine (zippered)", "shifted": "Multisine (shifted)"}


@dataclass
class Settings:
    """Table 7 has no search: ``seed`` is accepted (and unused) for the common command line; ``model_check``
    computes the column's time constants beside the design."""

    seed: int = 0
    model_check: bool = True

    @classmethod
    def quick(cls) -> Settings:
        """The same closed-form designs (there is nothing to shorten)."""
        return cls()

    def set_starts(self, n: int) -> None:
        """Refused: the guidelines are closed-form, there are no starts."""
        raise InputError(f"--starts: table7 has no search (the guideline designs are closed-form), got {n!r}")


def design(kind: str) -> guidelines.Design:
    """The guideline design of one signal kind for the column's prior knowledge."""
    return guidelines.design(kind, PRIOR["tau_L"], PRIOR["tau_H"], PRIOR["alpha"], PRIOR["beta"], PRIOR["m"],
                             PRIOR["delta"], T=T)


def case_row(kind: str) -> dict[str, Any]:
    """One row of Table 7: our design, its inequalities, and the thesis' row."""
    d = design(kind)
    p = table("table7_weischedel_mcavoy_design_parameters")["rows"][PAPER_ROW[kind]]
    if p["signal"] != PAPER_SIGNAL[kind]:  # the transcription's row order is part of the contract
        raise RuntimeError(f"thesis Table 7 row {PAPER_ROW[kind]} is {p['signal']!r}, expected {PAPER_SIGNAL[kind]!r}")
    ours = {"alpha": PRIOR["alpha"], "beta": PRIOR["beta"], "w_low": d.w_low, "w_high": d.w_high, "T": d.T,
            "Ns": d.Ns, "cycle_min": d.Ns * d.T, "D": d.D, "ns": d.ns}
    paper = {k: p.get(k) for k in ("alpha", "beta", "w_low", "w_high", "T", "Ns", "cycle_min", "D", "ns")}
    match = {
        "w_low": abs(d.w_low - p["w_low"]) <= 5e-5,  # the thesis prints 4 significant digits
        "w_high": abs(d.w_high - p["w_high"]) <= 5e-4,
        "Ns": d.Ns == p["Ns"],
        "cycle_min": abs(d.Ns * d.T - p["cycle_min"]) < 1e-9,
        "D": d.D == p["D"],
    }
    if p.get("ns") is not None:
        match["ns"] = d.ns == p["ns"]
    return {"case": kind, "signal": PAPER_SIGNAL[kind], "prior": dict(PRIOR, T=T), "design": ours,
            "inequalities": [i.to_dict() for i in d.inequalities],
            "inequalities_hold": all(i.holds for i in d.inequalities),
            "candidates": [list(c) for c in d.iterations], "paper": paper, "matches_paper": match,
            "all_match": all(match.values())}


def model_check(out: Path | None = None) -> dict[str, Any]:
    """The column model's time constants against the prior ``[tau_L, tau_H]`` (min); with ``out``, its step
    responses (Figure 37, steps of +-0.01 mol/min over 120 min) in ``out/table7/figure37.png``."""
    from crident.plants import weischedel_mcavoy

    col = weischedel_mcavoy()
    lin = col.linearize()
    tau = lin.time_constants
    row = {"model": "crident.plants.column (Weischedel-McAvoy, Table 4 point)",
           "time_constants_min": tau[:4].tolist(), "dominant_min": float(tau[0]),
           "dominant_in_prior_range": bool(PRIOR["tau_L"] <= tau[0] <= PRIOR["tau_H"]),
           "gain_degR_per_mol_min": lin.gain.tolist(), "singular_values": lin.singular_values.tolist(),
           "condition_number": lin.condition_number, "low_gain_direction": lin.low_gain_direction.tolist()}
    if out is not None:
        png = out / "table7" / "figure37.png"
        col.plot_step_responses(png, size=0.01, T=T, N=60)
        row["figure37"] = str(png.relative_to(out))
    return row


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Compute both designs; write ``table7.json`` (the rows), ``table7.md`` and ``table7/figure37.png``.

    Returns
    -------
    list of dict
        One row per signal kind (``zippered``, ``shifted``): ``design``, ``paper``, ``matches_paper``,
        ``inequalities`` and, on the first row, ``model_check`` when asked.
    """
    s = settings or Settings()
    out = Path(out_dir)
    rows: list[dict[str, Any]] = []
    with progress_bar(progress, len(CASES), "table7") as bar, interrupt.activity("table7"):
        for kind in CASES:
            rows.append(case_row(kind))
            if bar is not None:
                bar.update(1)
        if s.model_check:
            rows[0]["model_check"] = model_check(out)
    write_table(out, "table7", rows, report_markdown)
    return rows


def report_markdown(rows: list[dict[str, Any]]) -> str:
    """The Markdown report of :func:`reproduce`'s rows (ours beside the thesis)."""
    header = ["signal", "alpha_s", "beta_s", "w_low", "paper", "w_high", "paper", "T (min)", "Ns", "paper",
              "1 cycle (min)", "paper", "D", "paper", "ns", "inequalities hold", "matches"]
    body = []
    for r in rows:
        d, p = r["design"], r["paper"]
        body.append([r["signal"], d["alpha"], d["beta"], round(d["w_low"], 4), p["w_low"], round(d["w_high"], 4),
                     p["w_high"], d["T"], d["Ns"], p["Ns"], d["cycle_min"], p["cycle_min"], d["D"], p["D"], d["ns"],
                     r["inequalities_hold"], r["all_match"]])
    lines = ["# Table 7: Weischedel-McAvoy column, multisine design parameters (ours beside the thesis)", "",
             f"Prior: tau_L = {PRIOR['tau_L']:g}, tau_H = {PRIOR['tau_H']:g} min, alpha = {PRIOR['alpha']:g}, "
             f"beta = {PRIOR['beta']:g}, delta = {PRIOR['delta']}, m = {PRIOR['m']}, T = {T:g} min "
             "(crident.signals.guidelines).", "", markdown_table(header, body)]
    mc = rows[0].get("model_check") if rows else None
    if mc:
        lines += ["", f"Model check ({mc['model']}): time constants "
                  f"{', '.join(f'{t:.3g}' for t in mc['time_constants_min'])} min; dominant {mc['dominant_min']:.3g} "
                  f"min {'inside' if mc['dominant_in_prior_range'] else 'OUTSIDE'} [tau_L, tau_H]; gain condition "
                  f"number {mc['condition_number']:.4g}, low-gain input direction "
                  f"[{mc['low_gain_direction'][0]:.4f}, {mc['low_gain_direction'][1]:.4f}]."]
    return "\n".join(lines) + "\n"
