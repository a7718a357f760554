"""Table 10 of the thesis: the SISO identification-test monitoring scenario (Chapter 4, Section 2.2).

``p(s) = 1/(10 s + 1)`` (:func:`crident.plants.named.siso_table10`).  Three stages, each ``min CF(u)`` under the
table's move and amplitude limits through the registry (:func:`crident.monitoring.designs.table10_design`):

1. flat spectrum with snow above the band, ``|du| <= 0.5``, ``|u| <= 0.75`` (prior ``tau`` 5-20 min);
2. flat spectrum with snow, ``|du| <= 0.5``, ``|u| <= 1.5`` (prior narrowed to 8-12 min);
3. control-relevant spectrum, ``|du| <= 0.7``, ``|u| <= 2.5``.

The statistics of ``u`` and of the noise-free ``y`` (the periodic steady state of the plant) stand beside the
thesis' values.  The stages then run as one monitoring session (:class:`crident.monitoring.Session`, its
``session.toml`` written beside it): white output noise whose variance gives stage 1's ``y`` the table's SNR of
-10.8 dB, the PI of (2.132) with ``lambda = tau = 10`` min (the nominal ``eta = 1/(10 s + 1)`` of the text) on an
ARX ``[1 1 1]`` fit, the ETFE circles of (4.1) (Section 2.1: Bayard's ETFE confidence circle; the spectral
analysis of Section 3.2.2 is the case study's, Table 11), ``W_p`` of (4.6) with ``Mp = 2``, ``w_B = 0.1``,
``A = 0``; each stage drops its first cycle and analyses two (the thesis' "two cycles").  The decisions are
reported, not asserted (the RP claim of Figure 64 is doubtful, see the Chapter 4 notes).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import interrupt
from crident.io import atomic_write_text, write_json, write_signals_csv
from crident.reproduce.common import markdown_table, progress_bar, short
from crident.reproduce.paper import table

STAGES = ("1", "2", "3")
CYCLES = 3
SKIP = 1
SNR_STAGE1_DB = -10.80
PI = {"lam": 10.0, "tau": [10.0]}
CF_MARGIN = 1.05


@dataclass
class Settings:
    """How hard to search.

    Attributes
    ----------
    starts : int
        Seeded Ipopt starts of each stage design.
    seed : int
        Seed of the starts and of the session's noise.
    reduced : bool
        The coarser grid of :data:`crident.monitoring.designs.TABLE10_QUICK_T` (``--quick``).
    plots : bool
        The session's per-cycle plots.
    notes : list of str
    """

    starts: int = 2
    seed: int = 0
    reduced: bool = False
    plots: bool = True
    notes: list[str] = field(default_factory=list)

    @classmethod
    def quick(cls) -> Settings:
        """One start on the coarser grid, no per-cycle plots (the mode of the tests)."""
        return cls(starts=1, reduced=True, plots=False)

    def set_starts(self, n: int) -> None:
        """Ipopt starts per stage design."""
        from crident.errors import require_int

        self.starts = require_int("--starts", n, 1)


def paper_rows() -> dict[str, dict[str, Any]]:
    """Table 10 by stage (``"1"`` .. ``"3"``): ``{"u": {...}, "y": {...}, "stage": text}``."""
    return {str(i + 1): r for i, r in enumerate(table("table10_siso_monitoring")["rows"])}


def steady_output(u: np.ndarray, T: float) -> np.ndarray:
    """The plant's periodic steady state for the period ``u`` ``(Ns, 1)``: the last of enough periods from rest
    (the plant's pole ``exp(-T/10)`` decays below ``1e-16`` of the start)."""
    from crident.plants.named import siso_table10
    from crident.systems import to_discrete

    P = to_discrete(siso_table10(), T)
    Ns = u.shape[0]
    n = max(2, math.ceil(40.0 * 10.0 / (Ns * T)) + 1)
    y, _ = P.simulate(np.tile(u, (n, 1)), np.zeros(P.A.shape[0]))
    return y[-Ns:]


def stage_rows(designs: dict[str, Any]) -> list[dict[str, Any]]:
    """Each stage's limits, ``u`` and noise-free ``y`` metrics beside the thesis'."""
    from crident.monitoring.designs import TABLE10_STAGES
    from crident.signals.metrics import signal_metrics

    paper = paper_rows()
    rows = []
    for k in STAGES:
        d = designs[k]
        u = np.asarray(d.period)
        y = steady_output(u, d.T)
        lim = TABLE10_STAGES[k]
        mu, my = signal_metrics(u)[0], signal_metrics(y)[0]
        rows.append({"case": f"stage{k}", "stage": k, "spectrum": lim["spectrum"], "T": d.T, "Ns": d.Ns,
                     "ns": d.guideline.ns, "lines": int(d.layout.n_lines), "max_du": lim["max_du"],
                     "max_abs_u": lim["max_abs_u"], "u": mu, "y": my, "paper": paper[k],
                     "limits_met": bool(mu["max_dx"] <= lim["max_du"] + 1e-9
                                        and max(mu["max"], -mu["min"]) <= lim["max_abs_u"] + 1e-9),
                     "cf_target": paper[k]["u"]["CF"] * CF_MARGIN,
                     "cf_met": bool(mu["CF"] <= paper[k]["u"]["CF"] * CF_MARGIN),
                     "solve": d.to_dict().get("solve"), "post_factor": d.info["post_factor"],
                     "var_y": float(np.var(y)), "feasible": True})
    return rows


def session_doc(s: Settings, noise_variance: float) -> dict[str, Any]:
    """The session spec (a TOML document's dict)."""
    from crident.monitoring.designs import TABLE10_QUICK_T, TABLE10_T

    return {"session": {"name": "table10", "T": TABLE10_QUICK_T if s.reduced else TABLE10_T, "seed": int(s.seed),
                        "plots": s.plots},
            "plant": {"source": "simulate", "name": "siso_table10", "noise_variance": float(noise_variance)},
            "controller": {"kind": "pi", "lam": PI["lam"], "tau": PI["tau"]},
            "weight": {"kind": "4.6", "Mp": 2.0, "wB": 0.1, "A": 0.0},
            "estimator": {"method": "etfe", "level": 0.95}, "fit": {"kind": "arx", "order": [1, 1, 1]},
            "policy": {"share": 1.0},
            "stages": [{"name": f"stage{k}", "kind": "open", "max_cycles": CYCLES, "skip_cycles": SKIP,
                        "uwt_scale": 1.0, "recipe": "crident.monitoring.designs:table10_design",
                        "params": {"stage": k, "quick": s.reduced, "starts": s.starts, "seed": s.seed}}
                       for k in STAGES]}


def claims(rows: list[dict[str, Any]], session: dict[str, Any]) -> list[dict[str, Any]]:
    """The acceptance claims, each holding or not from the numbers; the decisions reported."""
    out = [{"id": "T1", "claim": "Each stage design meets its move and amplitude limits (1e-9).",
            "test": "max|du| <= limit + 1e-9 and max|u| <= limit + 1e-9",
            "measured": {r["stage"]: [r["u"]["max_dx"], max(r["u"]["max"], -r["u"]["min"])] for r in rows},
            "holds": all(r["limits_met"] for r in rows)},
           {"id": "T2", "claim": "CF(u) at or below the thesis' value + 5 % (1.144, 1.330, 1.745).",
            "test": "CF(u) <= 1.05 x the table's", "measured": {r["stage"]: r["u"]["CF"] for r in rows},
            "holds": all(r["cf_met"] for r in rows)},
           {"id": "T3", "claim": "PIPS, max, min and CF(y) beside the thesis' values.", "test": "reported",
            "measured": {r["stage"]: {"PIPS_u": r["u"]["PIPS"], "max_u": r["u"]["max"], "min_u": r["u"]["min"],
                                      "CF_y": r["y"]["CF"]} for r in rows}, "holds": None},
           {"id": "T4", "claim": "Fig. 64: after two cycles of stage 1 the data suffice (robust performance): the "
            "test can be halted.", "test": "the session's decision after stage 1's last cycle, ONE noise draw (the "
            "session's seed; reported, not judged: the thesis' RP claim is doubtful under (4.3)/(4.6))",
            "measured": session["stage_actions"].get("1"), "holds": None, "seeds": 1, "holds_in": None}]
    return out


def stage_design(task: tuple[str, bool, int, int]) -> Any:
    """One stage's design, ``(stage, quick, starts, seed)`` -> :func:`crident.monitoring.designs.table10_design`
    (a task of :func:`crident.executor.sweep`)."""
    from crident.monitoring.designs import table10_design

    k, quick, starts, seed = task
    return table10_design(k, quick=quick, starts=starts, seed=seed)


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Design the three stages, run the session; write ``table10.json``, ``table10.md``, ``table10/<stage>/
    signals.csv``, ``table10/stages.png`` and the session folder ``table10/session`` (with ``session.toml``).

    Returns
    -------
    list of dict
        One row per stage.
    """
    from crident.executor import sweep
    from crident.monitoring import Session, SessionSpec

    s = settings or Settings()
    out = Path(out_dir)
    t0 = time.perf_counter()
    with progress_bar(progress, len(STAGES) + 1, "table10", unit="step") as bar, interrupt.activity("table10"):
        designs = dict(zip(STAGES, sweep(stage_design, [(k, s.reduced, s.starts, s.seed) for k in STAGES], bar=bar,
                                         desc="table10 stage designs"), strict=True))
        rows = stage_rows(designs)
        design_seconds = time.perf_counter() - t0
        var_v = rows[0]["var_y"] / 10 ** (SNR_STAGE1_DB / 10)
        spec = SessionSpec.from_dict(session_doc(s, var_v))
        folder = out / "table10" / "session"
        sess = Session(spec, folder, command="crident reproduce table10")
        spec.write_toml(folder / "session.toml")
        summ = sess.run()
        if bar is not None:
            bar.update(1)
    for r in rows:
        r["snr_y_db"] = 10 * math.log10(r["var_y"] / var_v)
        write_signals_csv(out / "table10" / f"stage{r['stage']}" / "signals.csv", r["T"],
                          {"u": np.asarray(designs[r["stage"]].period),
                           "y": steady_output(np.asarray(designs[r["stage"]].period), r["T"])})
    session = {"folder": str(folder.relative_to(out)), "status": summ["status"], "noise_variance": var_v,
               "stage_actions": {k: [e["decision"]["action"] for e in summ["entries"] if e["stage"] == i]
                                 for i, k in enumerate(STAGES)},
               "entries": [{"folder": e["folder"], "action": e["decision"]["action"], "met": e["decision"]["met"],
                            "failed": sorted(e["decision"]["failed"]), "error": e["error"], "numbers": e["numbers"]}
                           for e in summ["entries"]]}
    doc = {"quick": s.reduced, "seed": s.seed, "starts": s.starts, "rows": rows, "session": session,
           "controller": PI, "weight": {"Mp": 2.0, "wB": 0.1, "A": 0.0}, "design_seconds": design_seconds,
           "notes": list(s.notes)}
    doc["claims"] = claims(rows, session)
    plot_stages(out / "table10" / "stages.png", designs)
    doc["figures"] = [str(Path("table10") / "stages.png")]
    doc["seconds"] = time.perf_counter() - t0
    with interrupt.deferred("writing table10"):
        write_json(out / "table10.json", doc)
        atomic_write_text(out / "table10.md", report_markdown(doc))
    return rows


def plot_stages(path: Path | None, designs: dict[str, Any], *, axes: Any = None) -> Any:
    """Figure 63's kinds: one period of each stage's ``u`` and noise-free ``y``, and their line amplitudes.

    Parameters
    ----------
    path : Path or None
        Write the figure there (PNG); ``None`` writes nothing (and must be ``None`` with ``axes``).
    designs : dict of str to design
        Per stage of :data:`STAGES` its design (``period``, ``T``, ``Ns``).
    axes : sequence of matplotlib Axes, length 2, optional
        Draw into these (the signals, then the line amplitudes): no figure is created and no file written.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``axes`` when given).
    """
    from crident._figures import finish, panels

    fig, grid, own = panels("axes", axes, 2, 1, figsize=(7, 5), path=path, what="the signals, the line amplitudes")
    ax = grid[:, 0]
    t_end = 0.0
    for k in STAGES:
        d = designs[k]
        u = np.asarray(d.period)[:, 0]
        y = steady_output(np.asarray(d.period), d.T)[:, 0]
        t = t_end + d.T * np.arange(d.Ns)
        ax[0].plot(t, u, lw=0.7, label=f"u, stage {k}")
        ax[0].plot(t, y, lw=0.7, ls="--", label=f"y, stage {k}")
        t_end = t[-1] + d.T
        A = 2 * np.abs(np.fft.rfft(u)) / d.Ns
        w = 2 * np.pi * np.arange(A.size) / (d.Ns * d.T)
        ax[1].semilogx(w[1:], 20 * np.log10(np.maximum(A[1:], 1e-12)), ".", ms=3, label=f"stage {k}")
    ax[0].set_xlabel("t (min)")
    ax[0].legend(fontsize=6, ncol=3)
    ax[1].set_xlabel("w (rad/min)")
    ax[1].set_ylabel("|U| (dB)")
    ax[1].set_ylim(-80, None)
    ax[1].legend(fontsize=6)
    if own:
        fig.suptitle("Table 10: stage designs (one period each), noise-free output", fontsize=9)
    return finish(fig, own, path, tight=False)


def report_markdown(doc: dict[str, Any]) -> str:
    """The stages beside the table, the claims, the session's decisions."""
    verdict = {True: "holds", False: "does not hold", None: "reported"}
    body = []
    for r in doc["rows"]:
        p = r["paper"]
        for x in ("u", "y"):
            m, q = r[x], p[x]
            body.append([r["stage"] if x == "u" else "", x, f"{m['CF']:.4f} ({q['CF']})", f"{m['PIPS']:.2f} "
                         f"({q['PIPS']})", f"{m['max_dx']:.4f} ({q['max_dx']})", f"{m['max']:.4f} ({q['max']})",
                         f"{m['min']:.4f} ({q['min']})",
                         (f"{r['snr_y_db']:.2f} ({q['SNR_db']})" if x == "y" else f"- ({q['SNR_db']})")])
    lines = ["# Table 10: SISO identification-test monitoring, 1/(10s+1)", "",
             f"{'Quick mode (coarser grid). ' if doc['quick'] else ''}Designs: min CF(u) under the table's limits "
             "through the registry (Ipopt, seeded starts); y is the plant's noise-free periodic steady state. "
             "Ours (thesis).", "",
             markdown_table(["stage", "x", "CF", "PIPS (%)", "max|dx|", "max x", "min x", "SNR dB"], body), "",
             markdown_table(["stage", "spectrum", "T (min)", "Ns", "ns", "lines", "|du| limit", "|u| limit"],
                            [[r["stage"], r["spectrum"], r["T"], r["Ns"], r["ns"], r["lines"], r["max_du"],
                              r["max_abs_u"]] for r in doc["rows"]]), "",
             "## Claims", "", markdown_table(["id", "claim", "test", "measured", "verdict"],
                                             [[c["id"], c["claim"], c["test"], short(c["measured"]),
                                               verdict[c["holds"]]] for c in doc["claims"]]), "",
             f"## Session (`{doc['session']['folder']}`, status {doc['session']['status']})", "",
             f"Noise variance {doc['session']['noise_variance']:.4g} (stage 1's y at {SNR_STAGE1_DB} dB); PI (2.132) "
             f"lambda = {PI['lam']:g}, tau = {PI['tau'][0]:g} min on an ARX [1 1 1] fit; W_p (4.6) Mp = 2, "
             "w_B = 0.1, A = 0.", "",
             markdown_table(["folder", "decision", "met", "failed", "note"],
                            [[e["folder"], e["action"], e["met"], ", ".join(e["failed"]), e["error"] or ""]
                             for e in doc["session"]["entries"]]), ""]
    return "\n".join(lines) + "\n"
