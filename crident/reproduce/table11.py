"""Table 11 of the thesis: identification-test monitoring of the Jacobsen-Skogestad column (Chapter 4, Section 7).

Each noise seed runs two monitoring sessions (:class:`crident.monitoring.Session`) on
:func:`crident.plants.named.jacobsen_skogestad` with white output noise of variance 0.001 and ``T = 8`` min:

* the open-loop path, stages 1, 2, 3a (at most 3, 3 and 14 cycles);
* the closed-loop path, stages 1, 2, 3b (3b: "the MPC controller with tuning parameter used in Stage 2", Section
  7.4: the session's MPC designed on the stage-2 fit with the text's stage-2 scale 0.3; the captions of Figures
  103/104 and the JSON transcription say 0.2, and the loop with 0.2 is reported beside), with the shifted
  reference.  The two paths share stages 1 and 2 (the noise is seeded by ``(seed, stage, cycle)``, so those cycles
  are bitwise the same); a session halts when its rule is met, so 3a and 3b need their own.

The designs are :func:`crident.monitoring.designs.table11_design` (the guideline bands, the printed gammas and
directions, min-CF phases by Polya, the printed peaks).  Each session writes the ``session.toml`` it ran (its
folder is a session folder: ``crident monitor session.toml --out DIR`` reruns it as it is).  The estimator is the
thesis': spectral analysis with a Hamming window, 256 lags at stages 1 and 2, 128 at 3a, 64 at 3b, with the spread
bound of (4.39) in its corrected form (``estimator.method = "spa"``); the halt rule at stage 3a is also evaluated
with (4.39) as printed (``form = "literal"``, the extra ``1/Ns``) at cycles 5, 10 and 14, the thesis' analysis
points.  The session's model is an ARX ``[2 2 1]`` of the kept cycles with the stage's MPC (PH 35, MH 5, Ywt [1 1],
Uwt [0.05 0.03] times 0.5, 0.3, 0.13, 0.3), the small gain, structured RS and loopshaping on the model with ``W_p``
of (4.116).  The ARX, not the thesis' weighted MFD curvefit, is the session's model: measured on the spectral
analysis (seed 0), the weighted ``[1 1 1]`` MFD's stage-2 ``sigma_min`` is 0.021 against the ARX's 0.0136 and the
true 0.0139, and its MPC destabilises the true plant (largest pole 1.95).  The weighted and unweighted ``[1 1 1]``
MFD curvefits of each stage's last analysed cycle are computed beside it (the session's analysis with that fit) for
the ``sigma_min`` of their gains.  At each stage end the session records the gamma and direction its fitted gain
suggests (:func:`crident.monitoring.suggest_redesign`), reported beside the printed ones the next design runs.
Every stage drops its first cycle (``skip_cycles = 1``: the plant carries its state from the stage before), so
stage 3b runs 3 cycles to analyse the thesis' 2.

Before stage 3b the session runs the library's closed-loop safety gate (:mod:`crident.monitoring.gate`, policy
``gate = "detune"``): from the data only (no true plant), the stage-2 MPC must be nominally stable on the stage-2 fit
and keep ``rho(E_m H^) < 1`` on every line of the stage-2 band against the spectral estimate; otherwise its ``Uwt``
scale is doubled, at most 6 times.  A detuned 3b controller is a departure from the printed tuning, and the output
says so per seed (``S5``: the loop that ran; ``S5-printed``: the printed tuning's loop, no gate; ``S5-gate``: which
unstable printed loops the gate caught, and its false alarms).  Why a printed loop can be unstable (seed 0): its
closed-loop pole is at ``z = -1.037``, the Nyquist frequency (0.39 rad/min), above the stage-2 band (up to 0.27
rad/min).  The MPC at ``Uwt`` scale 0.3 has a loop bandwidth up to the Nyquist frequency (``sigma(H^)`` about 0.93 at
the band's top), and that seed's ARX has 3.7 times too little gain there in the high-gain direction (0.011 against
0.041).  That is an error of the fit outside the excited band, not of its low gain.  The thesis' weighted ``[1 1 1]``
MFD curvefit is no remedy: the MPC on it destabilises the true plant for 6 of seeds 0-9
(``benchmarks/results_monitoring_tables.md``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import interrupt
from crident.errors import InputError, require_int
from crident.io import atomic_write_text, read_signals_csv, read_state, write_json
from crident.reproduce.common import markdown_table, progress_bar, short
from crident.reproduce.paper import table

T = 8.0
NOISE_VARIANCE = 0.001
ORDERS = (1, 1, 1)
"""Orders ``[a b d]`` of the MFD curvefits reported beside the session's model."""
ARX_ORDER = (2, 2, 1)
"""The session's model: an ARX of the kept cycles (time-domain data: it sees the correlated lines)."""
SCHEDULE = {"1": 3, "2": 3, "3a": 14, "3b": 3}
"""Cycles run at most per stage (stage 3b: one transient cycle and the thesis' two)."""
QUICK_SCHEDULE = {"1": 3, "2": 3, "3a": 4, "3b": 3}
SKIP = 1
PATHS = {"open": ("1", "2", "3a"), "closed": ("1", "2", "3b")}
CAPTION_UWT_SCALE = 0.2
"""The stage-2 (and 3b) ``Uwt`` scale of the captions of Figures 82-87, 103, 104 and the JSON transcription; the text
says 0.3, which the sessions use.  The 3b loop with the captions' scale is reported beside."""
LITERAL_CYCLES = (5, 10, 14)
"""Stage 3a cycles (the thesis' intermediate analyses of Figures 96-100 and its halt) at which the halt rule is
also evaluated with (4.39) as printed (``form = "literal"``: the radius ``sqrt(K Ns/(K-1))`` times smaller)."""
QUICK_LITERAL_CYCLES = (4,)
LOWEST = 5
"""How many of the lowest band lines the stage-1 claim on ``c_S`` reads."""
RECIPE = "crident.monitoring.designs:table11_design"
GATE, GATE_FACTOR, GATE_STEPS = "detune", 2.0, 6
"""The closed-loop safety gate before stage 3b (:mod:`crident.monitoring.gate`): the stage-2 MPC must be nominally
stable on the stage-2 fit with ``rho(E_m H^) < 1`` on every line of the stage-2 band against the spectral estimate;
else its ``Uwt`` scale is doubled, at most 6 times (0.3 up to 19.2), a departure from the printed tuning that the
output states; with no step passing, stage 3b is refused."""
ESTIMATOR = "spa"
"""The response estimator of every stage: spectral analysis with a Hamming window (256, 256, 128, 64 lags) and the
bound of (4.39), as Section 7 says."""


@dataclass
class Settings:
    """How much to run.

    Attributes
    ----------
    seeds : int
        Noise seeds (``seed .. seed + seeds - 1``); the acceptance asks for 10.
    seed : int
        First noise seed.
    reduced : bool
        Short designs (:data:`crident.monitoring.designs.TABLE11_QUICK_TAU_H`) and at most 4 cycles at stage 3a.
    polya_starts : int
        Pólya's starts of each design (the design seed is 0 for every noise seed: one design per stage).
    plots : bool
        The sessions' per-cycle plots.
    workers : int
        Seeds run at once (:class:`crident.executor.LocalPool`; 1: in this process).  The seeds are independent
        (their own folders, noise seeded by seed, stage and cycle) and collected in seed order, so the numbers are
        the same for any worker count.
    notes : list of str
    """

    seeds: int = 10
    seed: int = 1
    reduced: bool = False
    polya_starts: int = 8
    plots: bool = True
    workers: int = 1
    notes: list[str] = field(default_factory=list)

    @classmethod
    def quick(cls) -> Settings:
        """Two seeds on the short designs, no per-cycle plots (the mode of the tests, ``--quick``)."""
        return cls(seeds=2, reduced=True, polya_starts=1, plots=False)

    def set_starts(self, n: int) -> None:
        """Pólya's starts per design."""
        self.polya_starts = require_int("--starts", n, 1)


def session_doc(path: str, noise_seed: int, s: Settings) -> dict[str, Any]:
    """The session spec (as a TOML document's dict) of one path and noise seed."""
    from crident.monitoring.designs import TABLE11_QUICK_LAGS, TABLE11_STAGES

    sched = QUICK_SCHEDULE if s.reduced else SCHEDULE
    stages = []
    for k in PATHS[path]:
        p = TABLE11_STAGES[k]
        stages.append({"name": f"stage{k}", "kind": p["loop"], "max_cycles": sched[k], "skip_cycles": SKIP,
                       "uwt_scale": p["uwt_scale"], "lags": TABLE11_QUICK_LAGS[k] if s.reduced else p["lags"],
                       "recipe": RECIPE,
                       "params": {"stage": k, "quick": s.reduced, "polya_starts": s.polya_starts}})
    return {"session": {"name": f"table11-{path}-seed{noise_seed}", "T": T, "seed": int(noise_seed),
                        "plots": s.plots},
            "plant": {"source": "simulate", "name": "jacobsen_skogestad", "noise_variance": NOISE_VARIANCE},
            "controller": {"kind": "mpc", "PH": 35, "MH": 5, "Ywt": [1.0, 1.0], "Uwt": [0.05, 0.03]},
            "weight": {"kind": "4.116"}, "estimator": {"method": ESTIMATOR, "level": 0.95},
            "fit": {"kind": "arx", "order": list(ARX_ORDER)},
            "policy": {"share": 1.0, "gate": GATE, "gate_factor": GATE_FACTOR, "gate_steps": GATE_STEPS},
            "stages": stages}


def _stage_record(folder: Path, entries: list[dict[str, Any]], stage: int) -> Any:
    """The record of one stage from its cycle folders (``cycle.csv``: the ``u``/``y`` columns)."""
    from crident.record import ExperimentRecord

    us, ys = [], []
    for e in entries:
        if e["stage"] != stage:
            continue
        header, data = read_signals_csv(folder / e["folder"] / "cycle.csv")
        ui = [i for i, h in enumerate(header) if h[:1] == "u" and h[1:].isdigit()]
        yi = [i for i, h in enumerate(header) if h[:1] == "y" and h[1:].isdigit()]
        us.append(data[:, ui])
        ys.append(data[:, yi])
    return ExperimentRecord(np.vstack(us), np.vstack(ys), T, period=us[0].shape[0])


def _mfd_fits(folder: Path, spec: Any, entries: list[dict[str, Any]], stage: int, design: Any) -> dict[str, Any]:
    """The weighted and unweighted ``[1 1 1]`` MFD curvefits of the stage's cycles on their ETFE: the session's
    analysis with each fit in place of its ARX (``sigma_min`` of the gain, the largest small-gain ``rho``)."""
    from crident.monitoring import FitSpec, analyse

    rec = _stage_record(folder, entries, stage)
    st = spec.stages[stage]
    out: dict[str, Any] = {}
    for key, w in (("weighted", True), ("unweighted", False)):
        try:
            a = analyse(rec, skip=st.skip_cycles, layout=getattr(design, "layout", None) if st.kind == "open"
                        else None, level=spec.level, fit=FitSpec("mfd", orders=ORDERS, weighted=w),
                        controller=spec.controller, T=spec.T, uwt_scale=st.uwt_scale, weight=spec.weight.weight(),
                        seed=spec.seed, method=spec.method, lags=spec.stage_lags(stage))
        except InputError as exc:
            out[key] = {"sigma_min_gain": None, "error": " ".join(str(exc).split())}
            continue
        out[key] = {"sigma_min_gain": a.to_dict()["sigma_min_gain"],
                    "max_rho": float(np.nanmax(a.rho)) if np.any(np.isfinite(a.rho)) else None}
    return out


def _literal_checks(folder: Path, spec: Any, entries: list[dict[str, Any]], stage: int, design: Any,
                    cycles: tuple[int, ...]) -> list[dict[str, Any]]:
    """The halt rule on the stage's first ``c`` cycles with the bound of (4.39) as printed (the session's analysis
    with ``form = "literal"``), at each ``c`` in ``cycles`` that the session ran."""
    from crident.monitoring import analyse, decide

    st = spec.stages[stage]
    es = [e for e in entries if e["stage"] == stage]
    out = []
    for c in cycles:
        if c > len(es) or c - st.skip_cycles < 2:
            continue
        rec = _stage_record(folder, es[:c], stage)
        try:
            a = analyse(rec, skip=st.skip_cycles, layout=getattr(design, "layout", None), level=spec.level,
                        fit=spec.fit, controller=spec.controller, T=spec.T, uwt_scale=st.uwt_scale,
                        weight=spec.weight.weight(), seed=spec.seed, method=spec.method, lags=spec.stage_lags(stage),
                        form="literal")
        except InputError as exc:
            out.append({"cycle": c, "met": False, "error": " ".join(str(exc).split())})
            continue
        d = decide(a.criteria(), cycle=c, max_cycles=st.max_cycles, next_kind=None, share=spec.share)
        avail = np.isin(a.loopshaping.status["S"], ("available", "unbounded"))
        out.append({"cycle": c, "met": bool(d.met), "failed": sorted(d.failed), "max_rho": float(np.nanmax(a.rho)),
                    "max_rs_upper": float(np.nanmax(a.rs_upper)), "c_S_available": int(avail.sum()),
                    "band_lines": int(a.band.size)})
    return out


def _estimate_error(folder: Path, spec: Any, entries: list[dict[str, Any]], stage: int, design: Any) -> dict[str, Any]:
    """Why the halt rule fails: the stage's response estimate against the true plant on its lines (the kept cycles of
    every cycle run): the median element error ``|P~ - P|``, the median radius, the true ``sigma_min`` and the median
    ``sigma_max((P~ - P) P^-1)``, the relative error of the estimate alone (a model fitted to ``P~`` inherits it)."""
    from crident.monitoring.analysis import design_lines
    from crident.plants.named import jacobsen_skogestad
    from crident.robust import etfe_bounds, spa_bounds

    st = spec.stages[stage]
    es = [e for e in entries if e["stage"] == stage]
    if len(es) - st.skip_cycles < 2:
        return {}
    rec = _stage_record(folder, es, stage)
    Ns = int(rec.period)
    layout = getattr(design, "layout", None) if st.kind == "open" else None
    if spec.method == "spa":
        b = spa_bounds(rec.u, rec.y, Ns, spec.stage_lags(stage), spec.T, level=spec.level, skip_cycles=st.skip_cycles,
                       lines=design_lines(rec, st.skip_cycles, layout), form=spec.form)
    else:
        b = etfe_bounds(rec.u, rec.y, Ns, spec.T, level=spec.level, skip_cycles=st.skip_cycles, layout=layout)
    est = b.estimate
    Pt = jacobsen_skogestad().line_response(est.indices, Ns, spec.T)
    err = np.abs(est.response - Pt)
    sv = np.linalg.svd(Pt, compute_uv=False)[:, -1]
    full = est.defined.all(axis=(1, 2))
    rel = np.linalg.norm((est.response[full] - Pt[full]) @ np.linalg.inv(Pt[full]), 2, axis=(1, 2))
    return {"cycles": len(es), "median_error": float(np.nanmedian(np.where(est.defined, err, np.nan))),
            "median_radius": float(np.nanmedian(b.radius)), "median_true_sigma_min": float(np.median(sv)),
            "median_relative_error": float(np.median(rel)) if rel.size else None}


def _ss(d: dict[str, Any]) -> Any:
    """A :class:`crident.systems.DiscreteSS` from the state file's matrices."""
    from crident.systems import DiscreteSS

    A = np.asarray(d["A"], dtype=float)
    D = np.asarray(d["D"], dtype=float)
    B = np.asarray(d["B"], dtype=float).reshape(A.shape[0], -1)
    C = np.asarray(d["C"], dtype=float).reshape(D.shape[0], A.shape[0])
    return DiscreteSS(A, B, C, D, float(d["T"]))


def stage3b_controller(state: dict[str, Any], spec: Any) -> Any:
    """The stage 3b controller: the one the session ran (the gate's, possibly detuned), or (when the session did not
    switch) the printed one, :func:`printed_3b_controller`."""
    if state.get("controller") is not None:
        return _ss(state["controller"])
    return printed_3b_controller(state, spec)


def stage2_model(state: dict[str, Any]) -> Any:
    """The stage-2 fitted model the 3b controller is designed on: the one the switching entry records
    (``next_loop["model"]``), else (no switch judged) the state's last fitted model; ``None`` without one."""
    from crident.monitoring.spec import ss_from_dict

    for e in reversed(state["entries"]):
        m = (e.get("next_loop") or {}).get("model")
        if m is not None:
            return ss_from_dict(m)
    return None if state.get("last_model") is None else _ss(state["last_model"])


def printed_3b_controller(state: dict[str, Any], spec: Any, uwt_scale: float | None = None) -> Any:
    """The session's MPC designed on the stage-2 fitted model (:func:`stage2_model`) with stage 3b's ``uwt_scale``
    (the printed tuning, before the gate), or with ``uwt_scale``; ``None`` without a fitted model."""
    from crident.monitoring import design_controller
    from crident.systems import to_discrete

    model = stage2_model(state)
    if model is None:
        return None
    sc = spec.stages[-1].uwt_scale if uwt_scale is None else uwt_scale
    return to_discrete(design_controller(model, spec.controller, spec.T, sc), spec.T)


def _true_loop(K: Any) -> dict[str, Any]:
    from crident.plants.named import jacobsen_skogestad
    from crident.systems import interconnect, to_discrete

    cl = interconnect(to_discrete(jacobsen_skogestad(), T), K)
    return {"stable": bool(cl.stable), "max_pole": float(np.max(np.abs(cl.poles)))}


def _loop_stable(state: dict[str, Any], spec: Any) -> dict[str, Any]:
    """The true plant under the stage 3b controller.

    ``stable``, ``max_pole``: the loop of the controller the session ran at 3b (else of the printed one); ``ran``:
    whether the session switched to stage 3b; ``uwt_scale``: the printed scale; ``uwt_scale_run``: the scale it ran;
    ``printed``: the printed tuning's loop on the true plant (no gate); ``caption_scale``: the same with the
    captions' 0.2; ``gate``: the safety gate's decision (from the data only) with its checks."""
    K = stage3b_controller(state, spec)
    ran = state.get("controller") is not None
    if K is None:
        return {"stable": None, "ran": ran, "error": "no stage-2 model in the state"}
    out: dict[str, Any] = {**_true_loop(K), "ran": ran, "uwt_scale": spec.stages[-1].uwt_scale}
    out["printed"] = {"uwt_scale": spec.stages[-1].uwt_scale, **_true_loop(printed_3b_controller(state, spec))}
    out["caption_scale"] = {"uwt_scale": CAPTION_UWT_SCALE,
                            **_true_loop(printed_3b_controller(state, spec, CAPTION_UWT_SCALE))}
    gates = [e["next_loop"]["gate"] for e in state["entries"] if (e.get("next_loop") or {}).get("gate")]
    g = gates[-1] if gates else None
    out["uwt_scale_run"] = None if not ran else (spec.stages[-1].uwt_scale if g is None else g["uwt_scale"])
    out["gate"] = None if g is None else {
        "action": g["action"], "uwt_scale": g["uwt_scale"], "reason": g["reason"],
        "checks": [{"uwt_scale": c["uwt_scale"], "nominal_radius": c["nominal_radius"], "max_rho": c["max_rho"],
                    "failed_lines": len(c["failed_lines"]), "band_lines": c["band_lines"]} for c in g["checks"]]}
    return out


def run_seed(out: Path, noise_seed: int, s: Settings, designs: dict[str, Any]) -> dict[str, Any]:
    """Both sessions of one noise seed; their per-stage numbers (``designs``: the stage designs by stage name, the
    ones the sessions build from their recipes, for the unweighted refit's layout)."""
    from crident.monitoring import Session, SessionSpec

    row: dict[str, Any] = {"seed": noise_seed}
    for path in PATHS:
        folder = out / "table11" / f"seed{noise_seed:02d}-{path}"
        spec = SessionSpec.from_dict(session_doc(path, noise_seed, s))
        t0 = time.perf_counter()
        sess = Session(spec, folder, command="crident reproduce table11")
        spec.write_toml(folder / "session.toml")
        with interrupt.activity(f"table11 seed {noise_seed} {path} path"):
            summ = sess.run()
        stages = []
        for i, name in enumerate(PATHS[path]):
            es = [e for e in summ["entries"] if e["stage"] == i]
            analysed = [e for e in es if e["analysed"]]
            last = analysed[-1] if analysed else None
            st: dict[str, Any] = {"stage": name, "cycles": len(es), "actions": [e["decision"]["action"] for e in es],
                                  "met": [bool(e["decision"]["met"]) for e in es],
                                  "errors": [e["error"] for e in es if e["error"]],
                                  "session_sigma_min_gain": None if last is None else
                                  last["numbers"]["sigma_min_gain"], "mfd": None}
            if last is not None:
                a = read_analysis(folder / last["folder"])
                lines = np.asarray(a["lines"], dtype=int)
                status = np.asarray(a["status_S"], dtype=object)
                order = np.argsort(lines)[:LOWEST]
                st["lowest_lines"] = lines[order].tolist()
                st["lowest_status_S"] = status[order].tolist()
                st["c_S_available_share"] = last["numbers"]["c_S_share"]
                st["max_rho"] = last["numbers"]["max_rho"]
                st["max_rs_upper"] = last["numbers"]["max_rs_upper"]
                st["failed"] = sorted(last["decision"]["failed"])
                if not (path == "closed" and name in ("1", "2")):  # the shared stages are refitted once
                    st["mfd"] = _mfd_fits(folder, spec, summ["entries"], i, designs[name])
                    st["estimate_error"] = _estimate_error(folder, spec, summ["entries"], i, designs[name])
                if path == "open" and name == "3a":
                    st["literal"] = _literal_checks(folder, spec, summ["entries"], i, designs[name],
                                                    QUICK_LITERAL_CYCLES if s.reduced else LITERAL_CYCLES)
            red = [e["redesign"] for e in es if e.get("redesign")]
            st["redesign"] = red[-1] if red else None
            halts = [e["cycle"] for e in es if e["decision"]["action"] == "halt" and e["decision"]["met"]]
            st["halt_cycle"] = halts[0] if halts else None
            stages.append(st)
        res: dict[str, Any] = {"folder": str(folder.relative_to(out)), "status": summ["status"], "stages": stages,
                               "seconds": time.perf_counter() - t0}
        if path == "closed":
            res["loop_3b"] = _loop_stable(read_state(folder / "state.json"), spec)
        row[path] = res
    return row


def _run_seed_task(out: Path, noise_seed: int, s: Settings) -> dict[str, Any]:
    """:func:`run_seed` in a worker process: the stage designs rebuilt there (they do not pickle; the design seed
    is 0, so they are the same designs, bit for bit)."""
    from crident.monitoring.designs import table11_design

    key = (s.reduced, s.polya_starts)
    if key not in _WORKER_DESIGNS:
        _WORKER_DESIGNS[key] = {k: table11_design(k, quick=s.reduced, polya_starts=s.polya_starts)
                                for k in ("1", "2", "3a", "3b")}
    return run_seed(out, noise_seed, s, _WORKER_DESIGNS[key])


_WORKER_DESIGNS: dict[tuple[bool, int], dict[str, Any]] = {}
"""The designs a worker process built, by ``(reduced, polya_starts)`` (one build per worker)."""


def read_analysis(folder: Path) -> dict[str, Any]:
    """A cycle folder's ``analysis.json``."""
    import json

    return json.loads((folder / "analysis.json").read_text())


def true_sigma_min() -> float:
    """``sigma_min`` of the true plant's steady-state gain."""
    from crident.plants.named import jacobsen_skogestad

    return float(np.linalg.svd(np.asarray(jacobsen_skogestad().gain(), dtype=float), compute_uv=False)[-1])


def design_rows(designs: dict[str, Any], quick: bool) -> list[dict[str, Any]]:
    """The four designs against the printed table (the sessions rebuild the same designs from their recipes)."""
    paper = {r["stage"]: r for r in table("table11_jacobsen_skogestad_monitoring")["rows"]}
    rows = []
    for k in ("1", "2", "3a", "3b"):
        d = designs[k]
        p = paper[k]
        g = d.guideline
        row = {"stage": k, "type": p["type"], "tau_H": g.inputs["tau_H"], "tau_L": g.inputs["tau_L"],
               "alpha": g.inputs["alpha"], "beta": g.inputs["beta"], "w_high": g.w_high, "w_low": g.w_low,
               "peak": d.peak.tolist(), "Ns": d.Ns, "ns": g.ns, "D": g.D, "cycle_hours": d.cycle_hours,
               "CF": [m["CF"] for m in d.metrics()], "scale": d.scale.tolist(),
               "effective_direction": d.info.get("effective_direction"), "paper": p}
        if not quick:
            dec = len(str(p["cycle_hours"]).split(".")[1])
            row["matches"] = {"Ns": d.Ns == p["Ns"], "ns": g.ns == p["ns"],
                              "w_low": abs(g.w_low - p["w_low"]) <= 5e-5, "w_high": abs(g.w_high - p["w_high"]) <= 5e-5,
                              "cycle_hours": round(d.cycle_hours, dec) == p["cycle_hours"],
                              "D": (g.D == p.get("D")) if k == "3b" else True}
        rows.append(row)
    # "uncorrelated harmonics at the Stage 1 magnitude" (Section 7.2): stage 2's uncorrelated line amplitude
    # after scaling against stage 1's line amplitude
    a1 = designs["1"].scale * designs["1"].layout.meta["amplitude"]
    a2 = designs["2"].scale * designs["2"].layout.meta["amplitude"]
    rows[1]["uncorrelated_over_stage1"] = (a2 / a1).tolist()
    return rows


def sigma_row(st: dict[str, Any]) -> dict[str, Any]:
    """``sigma_min`` of the gain of one stage's fits: the session's ARX, the weighted and unweighted MFD."""
    mfd = st.get("mfd") or {}
    return {"arx": st["session_sigma_min_gain"], "weighted": (mfd.get("weighted") or {}).get("sigma_min_gain"),
            "unweighted": (mfd.get("unweighted") or {}).get("sigma_min_gain")}


def claims(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """Each claim of the acceptance, stated as holding or not, from the numbers."""
    runs = doc["runs"]
    out: list[dict[str, Any]] = []

    def add(cid: str, claim: str, test: str, measured: Any, holds: bool | None) -> None:
        out.append({"id": cid, "claim": claim, "test": test, "measured": measured, "holds": holds})

    if not doc["quick"]:
        ok = all(all(r["matches"].values()) for r in doc["designs"])
        add("D1", "Table 11's designs come out of the guidelines exactly (Ns, ns, D, band limits, hours).",
            "every printed integer equal, band limits within the printed 4 digits, hours to the printed decimals",
            {r["stage"]: [r["Ns"], r["ns"], r["D"], round(r["w_low"], 4), round(r["cycle_hours"], 2)]
             for r in doc["designs"]}, ok)
    want = {"1": 0.4, "2": 12.0, "3a": 14.0, "3b": 0.2}
    pk = {r["stage"]: max(r["peak"]) for r in doc["designs"]}
    add("D2", "The peak inputs after scaling are 0.4, 12, 14 and |r| = 0.2.", "largest channel peak within 1e-9",
        pk, all(abs(pk[k] - v) <= 1e-9 for k, v in want.items()))
    seeds = [r["seed"] for r in runs]

    def stage(r: dict[str, Any], path: str, name: str) -> dict[str, Any]:
        return next(st for st in r[path]["stages"] if st["stage"] == name)

    cont = {r["seed"]: {k: stage(r, "open", k)["actions"] for k in ("1", "2")} for r in runs}
    holds = all(all(a == "continue" for a in acts[:-1]) and acts[-1] == "redesign" and not any(
        stage(r, "open", k)["met"]) for r, c in zip(runs, cont.values(), strict=True) for k, acts in c.items())
    add("S1", "Stages 1 and 2 decide 'continue' for every seed (the rule is not met; each moves on to the next "
        "stage after its cycles).", "every decision of stages 1 and 2 is 'continue', the last 'redesign', none "
        "met", cont, holds)
    low = {r["seed"]: stage(r, "open", "1").get("lowest_status_S") for r in runs}
    add("S2", f"At stage 1 the c_S bound is unavailable on the lowest lines ({LOWEST} lowest analysed lines).",
        "status of c_S^ on those lines is not 'available'/'unbounded', every seed", low,
        all(v is not None and all(x not in ("available", "unbounded") for x in v) for v in low.values()))
    h = {r["seed"]: stage(r, "open", "3a")["halt_cycle"] for r in runs}
    lim = (QUICK_SCHEDULE if doc["quick"] else SCHEDULE)["3a"]
    s3 = {r["seed"]: {"halt_cycle": h[r["seed"]], **{k: stage(r, "open", "3a").get(k) for k in (
        "max_rho", "max_rs_upper", "c_S_available_share", "failed")}, "estimate_error": stage(r, "open", "3a").get(
        "estimate_error")} for r in runs}
    add("S3", "Stage 3a halts by cycle 14 (thesis); the cycle where it halts, per seed.",
        f"the first cycle whose decision is a met halt, at most {lim} cycles run (None: not met); beside it the last "
        "analysed cycle's largest rho(E_m H^) and RS mu, the share of lines with c_S^, the failed criteria, and the "
        "SPA estimate against the true plant (median |P~ - P|, median radius, median true sigma_min, median "
        "sigma_max((P~ - P) P^-1))", s3, all(v is not None for v in h.values()))
    lit = {r["seed"]: stage(r, "open", "3a").get("literal") for r in runs}
    add("S3-literal", "Stage 3a with the bound of (4.39) as printed (its extra 1/Ns): is the halt rule met at the "
        "thesis' analysis points?", "the session's analysis with form 'literal' at stage 3a cycles "
        f"{list(QUICK_LITERAL_CYCLES if doc['quick'] else LITERAL_CYCLES)} (reported, no verdict: the literal form "
        "is a slip of the text)", lit, None)
    sv = {r["seed"]: {k: sigma_row(stage(r, "closed" if k == "3b" else "open", k)) for k in ("1", "2", "3a", "3b")}
          for r in runs}
    add("S4", f"sigma_min of the weighted and unweighted fits' gain per stage, against the true plant's "
        f"{doc['true_sigma_min']:.4g} (and the session's ARX model).", "reported (no verdict)", sv, None)
    loops = {r["seed"]: r["closed"]["loop_3b"] for r in runs}
    stab = {sd: {"ran": v.get("ran"), "stable": v.get("stable"), "max_pole": v.get("max_pole"),
                 "uwt_scale_run": v.get("uwt_scale_run"), "gate": (v.get("gate") or {}).get("action")}
            for sd, v in loops.items()}
    add("S5", "The stage 3b loop (the stage-2 MPC on the true plant) is stable for every seed.",
        "every seed runs stage 3b and the closed-loop poles of the true plant with the controller it ran are inside "
        "the unit circle: the stage-2 MPC at the text's Uwt scale 0.3, or the one the closed-loop safety gate "
        f"detuned (x{GATE_FACTOR:g} per step, at most {GATE_STEPS}: a departure from the printed tuning, "
        "uwt_scale_run)", stab, all(v.get("ran") is True and v.get("stable") is True for v in loops.values()))
    printed_ = {sd: {"uwt_scale": v["printed"]["uwt_scale"], "stable": v["printed"]["stable"],
                     "max_pole": v["printed"]["max_pole"], "caption_scale_0.2": v["caption_scale"]}
                for sd, v in loops.items() if "printed" in v}
    add("S5-printed", "The stage 3b loop with the printed tuning (the stage-2 MPC, Uwt scale 0.3, no gate) is stable "
        "for every seed.", "closed-loop poles of the true plant with the MPC on the stage-2 fit at scale 0.3 (beside "
        "it the captions' 0.2)", printed_, bool(printed_) and len(printed_) == len(loops) and all(
            v["stable"] for v in printed_.values()))
    bad = [sd for sd, v in printed_.items() if not v["stable"]]
    caught = [sd for sd in bad if loops[sd].get("gate") and loops[sd]["gate"]["action"] in ("detuned", "refused")]
    alarms = [sd for sd, v in printed_.items() if v["stable"] and loops[sd].get("gate")
              and loops[sd]["gate"]["action"] in ("detuned", "refused")]
    add("S5-gate", "The closed-loop safety gate (from the data only: nominal stability on the stage-2 fit and "
        "rho(E_m H^) < 1 on the stage-2 band) catches every printed 3b loop that is unstable on the true plant.",
        "seeds whose printed loop is unstable that the gate detuned or refused; beside it the false alarms (stable "
        "printed loops it detuned or refused)", {"unstable_printed": bad, "caught": caught, "false_alarms": alarms,
                                                 "gate": {sd: v.get("gate") for sd, v in loops.items()}},
        caught == bad)
    printed = {"1": {"gamma": 46.574, "gamma_range": [29.9906, 63.1574], "direction": [-0.7125, -0.7017]},
               "2": {"gamma": 69.45, "gamma_range": [54.25, 84.65], "direction": [-0.7070, -0.7072]}}
    red = {r["seed"]: {k: _short_redesign(stage(r, "open", k).get("redesign")) for k in ("1", "2")} for r in runs}
    add("R1", "The redesign after stages 1 and 2 from the fitted gain (gamma range, midpoint gamma, low-gain "
        f"direction), beside the printed values the next stage uses: {printed}.", "reported (no verdict): the "
        "session's suggestion at each stage end; the designs run the printed gamma and direction", red, None)
    _ = seeds
    return out


def _workers_used(ex: Any, workers: int, n: int) -> int:
    """The worker processes the seeds ran on: the executor's (a pool of the settings' ``workers``, or the ambient
    one of ``crident reproduce --workers/--dask``), else 1 (this process)."""
    if ex is None:
        return 1
    return int(min(getattr(ex, "workers", workers) or 1, n))


def _short_redesign(r: dict[str, Any] | None) -> dict[str, Any] | None:
    if not r or "error" in r:
        return r
    return {"gamma_range": [round(x, 4) for x in r["gamma_range"]], "gamma": round(r["gamma"], 4),
            "direction": [round(x, 4) for x in r["direction"]]}


def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run the sessions of every seed; write ``table11.json``, ``table11.md``, ``table11/sigma_min.png`` and the
    session folders ``table11/seedNN-open``, ``table11/seedNN-closed``.

    Returns
    -------
    list of dict
        One row per claim (``case`` = its id, ``holds``).
    """
    s = settings or Settings()
    require_int("seeds", s.seeds, 1)
    out = Path(out_dir)
    t0 = time.perf_counter()
    from crident.executor import LocalPool, current, star, sweep
    from crident.monitoring.designs import table11_design

    objs = {k: table11_design(k, quick=s.reduced, polya_starts=s.polya_starts) for k in ("1", "2", "3a", "3b")}
    designs = design_rows(objs, s.reduced)
    runs = []
    seeds = [s.seed + i for i in range(s.seeds)]
    workers = require_int("workers", s.workers, 1)
    _WORKER_DESIGNS[(s.reduced, s.polya_starts)] = objs  # this process (and forked workers) reuse the designs
    ex = None
    if workers > 1 and len(seeds) > 1 and current() is None:
        ex = LocalPool(min(workers, len(seeds)))
    with progress_bar(progress, len(seeds), "table11", unit="seed") as bar, interrupt.activity("table11"):
        runs = sweep(star(_run_seed_task), [(out, sd, s) for sd in seeds], executor=ex, bar=bar,
                     desc="table11 seeds")
    doc: dict[str, Any] = {"quick": s.reduced, "seeds": seeds, "T": T, "noise_variance": NOISE_VARIANCE,
                           "schedule": QUICK_SCHEDULE if s.reduced else SCHEDULE, "skip_cycles": SKIP,
                           "fit": {"session": {"kind": "arx", "order": list(ARX_ORDER)},
                                   "reported": {"kind": "mfd", "orders": list(ORDERS)}},
                           "true_sigma_min": true_sigma_min(), "designs": designs, "runs": runs,
                           "uwt_scale_stage2": {"used": 0.3, "text": 0.3, "captions_and_json":
                                                table("table11_jacobsen_skogestad_monitoring")["mpc"]["Uwt_scale"]
                                                ["2"]},
                           "workers": _workers_used(ex or current(), workers, len(seeds)),
                           "notes": list(s.notes)}
    doc["claims"] = claims(doc)
    plot_sigma_min(out / "table11" / "sigma_min.png", doc)
    doc["figures"] = [str(Path("table11") / "sigma_min.png")]
    doc["seconds"] = time.perf_counter() - t0
    with interrupt.deferred("writing table11"):
        write_json(out / "table11.json", doc)
        atomic_write_text(out / "table11.md", report_markdown(doc))
    return [{"case": c["id"], "feasible": True, "holds": c["holds"]} for c in doc["claims"]]


def plot_sigma_min(path: Path | None, doc: dict[str, Any], *, ax: Any = None) -> Any:
    """``sigma_min`` of the weighted and unweighted fits' gains per stage and seed, against the true plant's.

    Parameters
    ----------
    path : Path or None
        Write the figure there (PNG); ``None`` writes nothing (and must be ``None`` with ``ax``).
    doc : dict
        The reproduction's document (``runs``, ``true_sigma_min``).
    ax : matplotlib Axes, optional
        Draw into it: no figure is created and no file written.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from crident._figures import finish, panels

    stages = ["1", "2", "3a", "3b"]
    fig, grid, own = panels("ax", ax, 1, 1, figsize=(6, 3.5), path=path)
    ax = grid[0, 0]
    for j, key in enumerate(("arx", "weighted", "unweighted")):
        for i, k in enumerate(stages):
            vals = []
            for r in doc["runs"]:
                st = next(x for x in r["closed" if k == "3b" else "open"]["stages"] if x["stage"] == k)
                v = sigma_row(st)[key]
                if v is not None:
                    vals.append(v)
            ax.scatter([i + 0.12 * (j - 1)] * len(vals), vals, s=12, marker="osx"[j], color=f"C{j}",
                       label=(key if key == "arx" else f"MFD {key}") if i == 0 else None)
    ax.axhline(doc["true_sigma_min"], color="k", lw=0.8, ls="--", label="true plant")
    ax.set_xticks(range(len(stages)), [f"stage {k}" for k in stages])
    ax.set_yscale("log")
    ax.set_ylabel("sigma_min of the gain")
    ax.legend(fontsize=7)
    ax.set_title(f"Table 11: fitted low gain per stage ({len(doc['runs'])} seeds)", fontsize=9)
    return finish(fig, own, path, tight=False)


def _num(x: Any) -> str:
    return "-" if x is None else f"{x:.4g}"


def report_markdown(doc: dict[str, Any]) -> str:
    """The designs beside the table, the claims with their verdicts, the per-seed numbers."""
    verdict = {True: "holds", False: "does not hold", None: "reported"}
    lines = ["# Table 11: identification-test monitoring of the Jacobsen-Skogestad column", "",
             f"T = {doc['T']:g} min, output noise variance {doc['noise_variance']:g}, {len(doc['seeds'])} noise "
             f"seed(s){' (quick mode: short designs, not the thesis grid)' if doc['quick'] else ''}; cycles at most "
             f"{doc['schedule']}, the first of each stage skipped; the session's model: ARX [2 2 1] of the kept cycles "
             "(its gain is closer to the true low gain than the MFD curvefits'); the estimator: spectral analysis "
             "with a Hamming window (256/256/128/64 lags) and the bound (4.39), corrected form; the weighted and "
             "unweighted [1 1 1] MFD curvefits of the spectral estimate are reported beside it.", "",
             f"MPC Uwt scale of stage 2: the Section 7.2 text says {doc['uwt_scale_stage2']['text']}, the captions of "
             f"Figures 82/84/86/87 (and the JSON transcription) {doc['uwt_scale_stage2']['captions_and_json']}; "
             f"used: {doc['uwt_scale_stage2']['used']}, also at stage 3b, which runs the stage-2 MPC (Section 7.4; "
             "the captions of Figures 103/104 say 0.2: the loop with 0.2 is reported beside).", "", "## Designs", ""]
    body = []
    for r in doc["designs"]:
        p = r["paper"]
        body.append([r["stage"], p["type"], r["tau_H"], r["beta"], f"{r['w_low']:.4f} ({p['w_low']})",
                     f"{r['w_high']:.4f} ({p['w_high']})", f"{short(r['peak'])} ({p['amplitude']})",
                     f"{r['Ns']} ({p['Ns']})", f"{r['ns']} ({p['ns']})", r["D"],
                     f"{r['cycle_hours']:.2f} ({p['cycle_hours']})", short(r["CF"])])
    lines += [markdown_table(["stage", "type", "tau_H", "beta", "w_low (thesis)", "w_high (thesis)",
                              "peak (thesis)", "Ns (thesis)", "ns (thesis)", "D", "h/cycle (thesis)", "CF"], body), ""]
    lines += ["## Claims", "", markdown_table(["id", "claim", "test", "measured", "verdict"],
                                              [[c["id"], c["claim"], c["test"], short(c["measured"]),
                                                verdict[c["holds"]]] for c in doc["claims"]]), ""]
    body = []
    for r in doc["runs"]:
        for path in PATHS:
            for st in r[path]["stages"]:
                if path == "closed" and st["stage"] in ("1", "2"):
                    continue
                sv = sigma_row(st)
                body.append([r["seed"], st["stage"], st["cycles"], " ".join(st["actions"]), st["halt_cycle"],
                             st.get("c_S_available_share"), st.get("max_rho"), st.get("max_rs_upper"),
                             sv["arx"], sv["weighted"], sv["unweighted"], ", ".join(st.get("failed", []))])
    lines += ["## Per seed", "", markdown_table(["seed", "stage", "cycles", "decisions", "halt cycle",
                                                 "c_S share", "max rho", "max RS mu", "sigma_min ARX (session)",
                                                 "MFD weighted", "MFD unweighted", "failed (last analysed cycle)"],
                                                body),
              "", f"True plant sigma_min of the gain: {doc['true_sigma_min']:.4g}.", ""]
    body = []
    for r in doc["runs"]:
        v = r["closed"].get("loop_3b") or {}
        g = v.get("gate") or {}
        pr, cap = v.get("printed") or {}, v.get("caption_scale") or {}
        body.append([r["seed"], f"{pr.get('stable')} ({_num(pr.get('max_pole'))})",
                     f"{cap.get('stable')} ({_num(cap.get('max_pole'))})", g.get("action"),
                     "; ".join(f"{c['uwt_scale']:g}: {_num(c['max_rho'])}, {c['failed_lines']}/{c['band_lines']}"
                               for c in g.get("checks", [])), v.get("uwt_scale_run"), v.get("ran"),
                     f"{v.get('stable')} ({_num(v.get('max_pole'))})"])
    lines += ["## Stage 3b loop per seed (S5)", "",
              "The printed tuning's loop on the true plant (Uwt scale 0.3; the captions' 0.2 beside), the closed-loop "
              "safety gate's decision from the data (each check: Uwt scale: max rho(E_m H^), failed lines of the "
              "band), the scale stage 3b ran with, and that loop on the true plant.", "",
              markdown_table(["seed", "printed 0.3: stable (largest pole)", "captions 0.2", "gate",
                              "gate checks", "scale run", "3b ran", "run loop: stable (largest pole)"], body),
              "",
              "Session folders (each with the `session.toml` it ran): " + ", ".join(
                  f"`{r[p]['folder']}`" for r in doc["runs"] for p in PATHS), ""]
    return "\n".join(lines) + "\n"
