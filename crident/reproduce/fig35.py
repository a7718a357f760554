"""Figures 34-36 of the thesis: end-use validation of the identification signals (Section 8.4.4, Chapter 2).

For each signal -- the four Table 2 designs (open loop) and the Table 3 reference (closed loop) -- the
experiment is run on the true plant, Model0 (2.46), a 2nd-order ARX model is estimated from it, a PI
controller with a steady-state decoupler is designed from the model and applied to the true plant, and a
setpoint-tracking test decides whether the model is good enough for control.

Definitions (every one a choice, stated):

* **Experiment**: three cycles of the signal, the first skipped (:func:`crident.estimation.run_experiment`);
  T = 15 min.  Open loop (Table 2): the designed ``u`` drives Model0.  Closed loop (Table 3): the designed
  reference ``r`` drives the loop of Model0 with the PI/decoupler of (2.132) designed from Model0 itself (the
  a priori model of the Table 3 design), the measurement noise enters the measured ``y`` that the controller
  sees and that the estimator gets, and the estimator gets the controller's ``u``.
* **Noise**: white Gaussian per output at SNR = -10 dB per channel, SNR = 10 log10(var(y) / var(noise)) with
  the population variances of the noise-free output over the two kept cycles (:mod:`crident.signals.noise`;
  closed loop: the noise-free closed-loop ``y``).  Seeds ``seed, seed+1, ...``: the same normalised noise
  sequence for every case (a paired comparison, as the thesis' "fixed noise source").
* **Model**: multivariable ARX [na=2, nb=2, nk=1] (full 2x2 polynomial matrices) by least squares through the
  registry (``lstsq``).  On noise-free data of Model0 (one time constant) the 2nd-order model is
  over-parameterised (a common factor of A and B): the minimum-norm least-squares solution is used, whose
  transfer function is the plant's; its rank is in the CSV.
* **Controller**: :func:`crident.control.pi_controller` of the model (lambda = 25, tau = 75, T = 15).
* **Tracking test**: a step of the setpoints to ``r = [0.05, -0.05]`` (the low-gain direction, the test of the
  thesis' Chapter 3) at t = 0 from rest, 100 samples (1500 min = 60 lambda) on the true plant, noise-free,
  through :func:`crident.control.simulate_loop`.
* **Metrics** per output, from :class:`crident.control.LoopResult`: offset = |mean of r - y over the last 10 %
  of the samples (10)| / |r_i| (a fraction of the step); IAE = sum_k |r_i - y_i(k)| T (min); overshoot = the
  peak excursion beyond the setpoint along the step as a fraction of the step; stable: every closed-loop
  pole of the true loop inside the unit circle (an unstable loop is not simulated; its metrics are inf).
* **Success**: the model's gain is not singular (its ``A(1)`` invertible, condition number of the gain
  below 1e9, and the decoupler design accepts it), the true loop is stable, and the offset of both outputs
  is at most 5 % of the step.

Outputs: ``fig35.json`` (definitions, per case and condition the summary, the claim's verdict), ``fig35.md``,
``fig35/metrics.csv`` (one row per case, condition and seed; seed -1 is the noise-free run; every summary
number is recomputed from it by :func:`summarize`) and the figures ``fig35/fig34_noise_free.png`` and
``fig35/<case>.png``.

Quick mode designs no Table 2 signal: each Table 2 case uses its formulation's layout at a seeded start point
(no search); the Table 3 reference is ``table3.design(quick=True)`` (its reduced grid, Ns = 70, one Ipopt
start, a few seconds); and few noise seeds; it is the mode of the tests.  ``--signals DIR`` reads the Table 2
signals of an earlier ``crident reproduce table2 --out DIR`` run instead of designing them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident import interrupt
from crident.errors import InputError, SolveFailed, require_int
from crident.estimation import ARX, run_experiment
from crident.io import write_json, write_table_csv
from crident.plants import model0
from crident.reproduce import table2
from crident.reproduce.common import _plt, _save, atomic_write_text, markdown_table, progress_bar, read_signals_csv

T = 15.0
LAMBDA = 25.0
TAU = 75.0
SNR_DB = -10.0
CYCLES, SKIP = 3, 1
ORDERS = (2, 2, 1)
SETPOINT = (0.05, -0.05)
HORIZON = 100
OFFSET_WINDOW = 10
OFFSET_TOL = 0.05
GAIN_COND_MAX = 1e9
CONDITIONS = ("noise-free", "noisy")

OPEN_LOOP = table2.CASES
CASES = (*OPEN_LOOP, "table3")
TITLES = {**{c: f"Table 2 {c}: {t}" for c, t in table2.TITLES.items()},
          "table3": "Table 3: closed loop, min max CF(u, y), zippered reference with snow"}
STANDARD = "case1"
MODIFIED = ("case2", "case3", "case4")

CSV_HEADER = ("case", "condition", "seed", "rank", "gain_singular", "stable", "spectral_radius", "offset_y1",
              "offset_y2", "iae_y1", "iae_y2", "overshoot_y1", "overshoot_y2", "g11", "g12", "g21", "g22",
              "success", "note")


@dataclass
class Settings:
    """What to run.

    Attributes
    ----------
    seeds : int
        Noise seeds per case (>= 1; the thesis' claim is judged over at least 50).
    seed : int
        First noise seed, and the seed of the signal designs.
    quick_designs : bool
        No signal design: each Table 2 case's layout at a seeded start point (see the module notes).
    signals_dir : Path or None
        Read the Table 2 signals of an earlier ``reproduce table2`` run (``DIR/table2/<case>/signals.csv``).
    cases : tuple of str
        Which cases (``case1`` .. ``case4``, ``table3``).
    table2_settings : table2.Settings or None
        The search of the Table 2 designs in full mode (default: ``table2.Settings()``).
    starts : int or None
        ``--starts``: the starts of every Table 2 design search (full mode).
    notes : list of str
        Notes carried into the summary.
    """

    seeds: int = 100
    seed: int = 0
    quick_designs: bool = False
    signals_dir: Path | None = None
    cases: tuple[str, ...] = CASES
    table2_settings: table2.Settings | None = None
    starts: int | None = None
    notes: list[str] = field(default_factory=list)

    @classmethod
    def quick(cls) -> Settings:
        """Few seeds (4), no signal design: the mode of the tests."""
        return cls(seeds=4, quick_designs=True)

    def set_starts(self, n: int) -> None:
        """Starts of the Table 2 designs (full mode)."""
        self.starts = int(n)


# ---------------------------------------------------------------------------------------------- signals
def table2_signal(case: str, s: Settings) -> tuple[np.ndarray, str]:
    """One period of the case's input ``u`` (shape ``(210, 2)``) and where it came from."""
    if s.signals_dir is not None:
        path = Path(s.signals_dir) / "table2" / case / "signals.csv"
        if not path.is_file():
            raise InputError(f"--signals: {path} not found (expected the output folder of `crident reproduce "
                             "table2 --out DIR`)")
        header, data = read_signals_csv(path)
        try:
            cols = [header.index("u1"), header.index("u2")]
        except ValueError:
            raise InputError(f"--signals: {path} has no columns u1, u2") from None
        if data.shape[0] > 1 and not math.isclose(data[1, 1] - data[0, 1], T, rel_tol=1e-9):
            raise InputError(f"--signals: {path} is sampled at {data[1, 1] - data[0, 1]} min, not T = {T}")
        return data[:, cols].copy(), str(path)
    f = table2.formulation(case)
    if s.quick_designs:
        x0 = f.initial_point(np.random.default_rng(s.seed))
        return np.asarray(f.evaluate(x0).signals["u"], dtype=float), "quick: the layout at a seeded start point"
    ts = s.table2_settings or table2.Settings()
    ts.seed = s.seed
    if s.starts is not None:
        ts.set_starts(s.starts)
    res = table2.solve_case(case, ts)
    return np.asarray(res.signals["u"], dtype=float), f"designed: {res.solver} {res.status}, objective " \
                                                       f"{res.objective:.4f}"


def table3_signal(s: Settings) -> tuple[np.ndarray | None, str]:
    """The Table 3 reference ``r`` (one period) or ``None`` with the reason it is missing."""
    try:
        from crident.reproduce import table3  # noqa: PLC0415 - written by another helper; optional
    except ImportError as exc:
        return None, f"crident.reproduce.table3 is not available ({exc}): the Table 3 case is left out"
    design = getattr(table3, "design", None)
    if design is None:
        return None, "crident.reproduce.table3 has no design(): the Table 3 case is left out"
    res = design(quick=s.quick_designs, seed=s.seed)
    sig = getattr(res, "signals", res)
    if "r" not in sig:
        return None, "table3.design() returned no reference 'r': the Table 3 case is left out"
    return np.asarray(sig["r"], dtype=float), f"table3.design(quick={s.quick_designs}, seed={s.seed})"


# ---------------------------------------------------------------------------------------------- control
def design_controller(model: Any) -> Any:
    """The PI with decoupler of (2.132) designed from ``model`` (lambda 25, tau 75, T 15)."""
    from crident.control import pi_controller

    return pi_controller(model, lam=LAMBDA, tau=TAU, T=T)


def tracking_test(plant: Any, controller: Any) -> dict[str, Any]:
    """The setpoint step on the true plant (see the module notes), through :func:`crident.control.simulate_loop`:
    stability, the largest closed-loop pole modulus, and per output the offset as a fraction of the step
    (``LoopResult.offset_fraction``, ``|offset| / |r|`` from rest, the mean error over the last 10 % = 10
    samples), the IAE (min) and the overshoot (fraction of the step, ``LoopResult.overshoot / 100``); ``y`` is the
    true output."""
    from crident.control import simulate_loop

    r = np.asarray(SETPOINT, dtype=float)
    res = simulate_loop(plant, controller, r, T=T, N=HORIZON)  # an unstable loop: stable False, its poles
    rho = float(np.abs(res.poles).max()) if res.poles is not None and res.poles.size else math.nan
    if not res.stable:
        inf = [math.inf] * r.size
        return {"stable": False, "spectral_radius": rho, "offset": inf, "iae": inf, "overshoot": inf, "y": None,
                "note": f"unstable loop: {res.reason}"}
    return {"stable": True, "spectral_radius": rho, "offset": res.offset_fraction.tolist(),
            "iae": res.iae.tolist(), "overshoot": (res.overshoot / 100.0).tolist(), "y": np.asarray(res.y),
            "note": ""}


# ---------------------------------------------------------------------------------------------- one run
def experiment(case: str, excitation: np.ndarray, snr: float | None, seed: int | None) -> tuple[np.ndarray,
                                                                                                 np.ndarray]:
    """The estimation record ``(u, y_measured)`` over the two kept cycles: open loop (Table 2) the designed ``u``
    on Model0; closed loop (Table 3) the designed ``r`` through the PI loop of Model0 designed from Model0, the
    noise on the measured ``y`` (:func:`crident.estimation.run_experiment` with ``controller=``)."""
    P = model0()
    controller = None if case != "table3" else design_controller(P)
    ex = run_experiment(P, excitation, CYCLES, SKIP, snr_db=snr, seed=seed, T=T, controller=controller)
    return np.array(ex.u), np.array(ex.y)


def evaluate(case: str, condition: str, excitation: np.ndarray, seed: int | None) -> dict[str, Any]:
    """Experiment, fit, design and tracking test of one case, condition and seed: a CSV row (dict) and the
    tracking trace under ``"y"``."""
    snr = None if condition == "noise-free" else SNR_DB
    u, y = experiment(case, excitation, snr, seed)
    est = ARX(*ORDERS, rank_deficient="minimum-norm" if snr is None else "raise")
    row: dict[str, Any] = {"case": case, "condition": condition, "seed": -1 if seed is None else int(seed)}
    try:
        est.fit(u, y, T=T)
    except (InputError, SolveFailed) as exc:  # a fit that fails is a failed design, reported
        return {**row, **_failed(f"fit failed: {exc}")}
    model = est.model_
    row["rank"] = int(est.rank_)
    try:
        G = model.gain()
        s = np.linalg.svd(G, compute_uv=False)
        if not (np.all(np.isfinite(G)) and s[-1] > 0 and s[0] / s[-1] < GAIN_COND_MAX):
            raise InputError(f"gain condition number {s[0] / max(s[-1], 1e-300):.3g} >= {GAIN_COND_MAX:g}")
        controller = design_controller(model)
    except InputError as exc:
        out = {**row, **_failed(f"singular model gain: {exc}")}
        out["rank"] = int(est.rank_)
        return out
    test = tracking_test(model0(), controller)
    off, iae, over = test["offset"], test["iae"], test["overshoot"]
    success = bool(test["stable"] and max(off) <= OFFSET_TOL)
    return {**row, "gain_singular": False, "stable": test["stable"], "spectral_radius": test["spectral_radius"],
            "offset_y1": off[0], "offset_y2": off[1], "iae_y1": iae[0], "iae_y2": iae[1], "overshoot_y1": over[0],
            "overshoot_y2": over[1], "g11": G[0, 0], "g12": G[0, 1], "g21": G[1, 0], "g22": G[1, 1],
            "success": success, "note": test["note"], "y": test["y"]}


def _failed(note: str) -> dict[str, Any]:
    nan = math.nan
    return {"rank": -1, "gain_singular": True, "stable": False, "spectral_radius": nan, "offset_y1": nan,
            "offset_y2": nan, "iae_y1": nan, "iae_y2": nan, "overshoot_y1": nan, "overshoot_y2": nan, "g11": nan,
            "g12": nan, "g21": nan, "g22": nan, "success": False, "note": note.replace(",", ";").replace("\n", " "),
            "y": None}


# ---------------------------------------------------------------------------------------------- summary
def summarize(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per ``case/condition``: counts and fractions of success, stability and singular gains, and medians of
    the metrics over the seeds whose loop is stable; computed from the CSV rows alone."""
    out: dict[str, dict[str, Any]] = {}
    keys = sorted({(r["case"], r["condition"]) for r in rows}, key=lambda k: (CASES.index(k[0]),
                                                                              CONDITIONS.index(k[1])))
    for case, cond in keys:
        rs = [r for r in rows if r["case"] == case and r["condition"] == cond]
        n = len(rs)
        st = [r for r in rs if bool(r["stable"])]

        def med(key: str, rows_: list[dict[str, Any]] = st) -> float | None:
            vals = [float(r[key]) for r in rows_ if math.isfinite(float(r[key]))]
            return float(np.median(vals)) if vals else None

        out[f"{case}/{cond}"] = {
            "case": case, "condition": cond, "n": n, "successes": sum(bool(r["success"]) for r in rs),
            "success_fraction": sum(bool(r["success"]) for r in rs) / n,
            "stable_fraction": len(st) / n,
            "gain_singular_fraction": sum(bool(r["gain_singular"]) for r in rs) / n,
            "median_offset_y1": med("offset_y1"), "median_offset_y2": med("offset_y2"),
            "median_iae_y1": med("iae_y1"), "median_iae_y2": med("iae_y2"),
            "median_overshoot_y1": med("overshoot_y1"), "median_overshoot_y2": med("overshoot_y2"),
        }
    return out


def claim(summary: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The thesis' claim against the noisy success fractions: the standard zippered model fails in most seeds
    (success < 1/2) and every modified zippered model succeeds in most (success > 1/2)."""
    std = summary.get(f"{STANDARD}/noisy")
    mods = {c: summary[f"{c}/noisy"] for c in MODIFIED if f"{c}/noisy" in summary}
    if std is None or len(mods) < len(MODIFIED):
        return {"holds": None, "text": "not judged: the run does not include case1 and all of case2-case4 noisy"}
    std_fails = std["success_fraction"] < 0.5
    mods_track = {c: v["success_fraction"] > 0.5 for c, v in mods.items()}
    holds = bool(std_fails and all(mods_track.values()))
    parts = [f"standard zippered (case1) succeeds in {std['successes']} of {std['n']} seeds "
             f"({std['success_fraction']:.0%}; {'fails in most' if std_fails else 'does not fail in most'})"]
    parts += [f"{c} succeeds in {mods[c]['successes']} of {mods[c]['n']} seeds ({mods[c]['success_fraction']:.0%}; "
              f"{'tracks in most' if ok else 'does not track in most'})" for c, ok in mods_track.items()]
    few = min(std["n"], *(v["n"] for v in mods.values())) < 50
    text = "; ".join(parts) + f". The claim {'holds' if holds else 'does not hold'}"
    text += " (fewer than 50 seeds: indicative only)." if few else "."
    out: dict[str, Any] = {"holds": holds, "seeds": std["n"], "text": text,
                           "counts": {c: [summary[f"{c}/noisy"]["successes"], summary[f"{c}/noisy"]["n"]]
                                      for c in (STANDARD, *MODIFIED)}}
    t3 = summary.get("table3/noisy")
    if t3 is not None:  # Figure 36: the closed-loop test's model performs well under noise
        ok = t3["success_fraction"] > 0.5
        out["figure36_holds"] = ok
        out["figure36_text"] = (f"Figure 36 (closed-loop Table 3 signal): succeeds in {t3['successes']} of "
                                f"{t3['n']} noisy seeds ({t3['success_fraction']:.0%}); the thesis' 'good performance "
                                "under noise' "
                                f"{'holds' if ok else 'does not hold'}.")
    return out


# ---------------------------------------------------------------------------------------------- run
def reproduce(out_dir: str | Path, settings: Settings | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run every case, write ``fig35.json``, ``fig35.md``, ``fig35/metrics.csv`` and the figures.

    Returns the summary rows (one per case and condition).
    """
    s = settings or Settings()
    require_int("seeds", s.seeds, 1)
    unknown = [c for c in s.cases if c not in CASES]
    if unknown:
        raise InputError(f"cases must be among {CASES}, got {unknown}")
    out = Path(out_dir)
    notes = list(s.notes)
    sources: dict[str, str] = {}
    excitations: dict[str, np.ndarray] = {}
    t0 = time.perf_counter()
    for case in s.cases:
        if case == "table3":
            r, why = table3_signal(s)
            if r is None:
                notes.append(why)
                continue
            excitations[case], sources[case] = r, why
        else:
            excitations[case], sources[case] = table2_signal(case, s)
    design_seconds = time.perf_counter() - t0
    seeds = [s.seed + i for i in range(s.seeds)]
    rows: list[dict[str, Any]] = []
    traces: dict[str, dict[str, list[np.ndarray]]] = {}
    total = len(excitations) * (1 + len(seeds))
    meta = {"sources": sources, "seeds": seeds, "quick": s.quick_designs, "notes": notes,
            "design_seconds": design_seconds}
    with progress_bar(progress, total, "fig35", unit="fit") as bar, interrupt.activity("fig35"):
        try:
            for case, exc in excitations.items():
                traces[case] = {c: [] for c in CONDITIONS}
                for cond, seed in [("noise-free", None), *[("noisy", sd) for sd in seeds]]:
                    with interrupt.activity(f"fig35 {case} {cond} seed {seed}"):
                        row = evaluate(case, cond, exc, seed)
                    y = row.pop("y")
                    if y is not None:
                        traces[case][cond].append(y)
                    rows.append(row)
                    if bar is not None:
                        bar.update(1)
        except interrupt.Interrupted as exc:  # the completed fits are written, marked partial
            if not rows:
                raise
            with interrupt.deferred():
                summary = write_outputs(out, rows, traces, meta, partial=exc.what)
            raise interrupt.Interrupted(exc.what, partial=list(summary.values())) from None
    with interrupt.deferred("writing fig35"):
        summary = write_outputs(out, rows, traces, meta)
    return list(summary.values())


def write_outputs(out: Path, rows: list[dict[str, Any]], traces: dict[str, dict[str, list[np.ndarray]]],
                  meta: dict[str, Any], partial: str = "") -> dict[str, dict[str, Any]]:
    """``fig35/metrics.csv``, the figures, ``fig35.json`` and ``fig35.md``; returns the summary."""
    write_table_csv(out / "fig35" / "metrics.csv", CSV_HEADER, [[r[k] for k in CSV_HEADER] for r in rows])
    summary = summarize(rows)
    figures = plot_all(out, {c: tr for c, tr in traces.items() if any(tr.values())})
    doc = {"definitions": definitions(),
           "cases": {c: {"title": TITLES[c], "signal": src} for c, src in meta["sources"].items()},
           "seeds": meta["seeds"], "quick": meta["quick"], "summary": summary, "claim": claim(summary),
           "notes": meta["notes"], "design_seconds": meta["design_seconds"], "metrics_csv": "fig35/metrics.csv",
           "figures": [str(p.relative_to(out)) for p in figures], "partial": bool(partial), "interrupted": partial}
    write_json(out / "fig35.json", doc)
    atomic_write_text(out / "fig35.md", report_markdown(doc))
    return summary


def definitions() -> dict[str, Any]:
    """The settings of the test, for the JSON."""
    return {"plant": "model0 (2.46)", "T": T, "cycles": CYCLES, "discarded": SKIP, "snr_db": SNR_DB,
            "snr_definition": "10 log10(var(y_clean)/var(noise)) per output over the kept cycles",
            "arx_orders": dict(zip(("na", "nb", "nk"), ORDERS, strict=True)), "controller": {
                "kind": "PI with steady-state decoupler (2.132)", "lambda": LAMBDA, "tau": TAU, "T": T},
            "setpoint": list(SETPOINT), "horizon_samples": HORIZON, "horizon_min": HORIZON * T,
            "offset_window_samples": OFFSET_WINDOW, "offset_tolerance": OFFSET_TOL,
            "gain_condition_max": GAIN_COND_MAX,
            "success": "gain not singular and stable true loop and offset <= 5 % of the step on both outputs"}


def report_markdown(doc: dict[str, Any]) -> str:
    """The summary beside the thesis' claim."""
    header = ["case", "condition", "n", "success", "stable", "singular gain", "offset y1", "offset y2",
              "IAE y1 (min)", "IAE y2 (min)", "overshoot y1", "overshoot y2"]
    body = [[v["case"], v["condition"], v["n"], v["success_fraction"], v["stable_fraction"],
             v["gain_singular_fraction"], v["median_offset_y1"], v["median_offset_y2"], v["median_iae_y1"],
             v["median_iae_y2"], v["median_overshoot_y1"], v["median_overshoot_y2"]] for v in doc["summary"].values()]
    d = doc["definitions"]
    verdict = doc["claim"]
    lines = [
        "# Figures 34-36: end-use validation (Model0, PI with decoupler from 2nd-order ARX models)", "",
        f"Three cycles per experiment, the first discarded; ARX [2, 2, 1]; PI (2.132) lambda {LAMBDA:g}, tau {TAU:g}, "
        f"T {T:g} min; setpoint step r = {list(SETPOINT)} "
        f"over {HORIZON} samples ({HORIZON * T:g} min); noisy: SNR = {SNR_DB} dB per output "
        f"({d['snr_definition']}) over {len(doc['seeds'])} seeds{' (quick mode)' if doc['quick'] else ''}.",
        f"Success: {d['success']} (offset = |mean(r - y)| over the last {OFFSET_WINDOW} samples / |r|). Medians "
        "of offset, IAE and overshoot over the seeds with a stable loop.", "",
        markdown_table(header, body),
        "## The thesis' claim", "",
        "Section 8.4.4: under SNR = -10 dB the model from the standard zippered signal fails the tracking test, "
        "while the models from the modified zippered signals track without offset.", "",
        f"Measured: {verdict['text']}", "",
        *([verdict["figure36_text"], ""] if "figure36_text" in verdict else []),
        "Signals: " + "; ".join(f"{c}: {v['signal']}" for c, v in doc["cases"].items()), "",
    ]
    if doc["notes"]:
        lines += ["Notes:", "", *[f"- {n}" for n in doc["notes"]], ""]
    if doc.get("partial"):
        lines += [f"**Partial run**: interrupted during {doc['interrupted']}; the table covers the fits completed.", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- figures
COLORS = {"case1": "tab:red", "case2": "tab:blue", "case3": "tab:green", "case4": "black", "table3": "tab:purple"}


def plot_all(out: Path, traces: dict[str, dict[str, list[np.ndarray]]]) -> list[Path]:
    """Figure 34 (the Table 2 cases noise-free, overlaid) and one figure per case with its noise-free and noisy
    tracking responses side by side (``case1.png`` .. ``case4.png`` as Figure 35 shows them, ``table3.png`` as
    Figure 36)."""
    paths = []
    t2 = [c for c in traces if c != "table3"]
    if t2:
        paths.append(_plot_overlay(out / "fig35" / "fig34_noise_free.png", {c: traces[c]["noise-free"] for c in t2},
                                   "Figure 34: controllers from models of noise-free data"))
    for c, tr in traces.items():
        paths.append(_plot_case(out / "fig35" / f"{c}.png", c, tr))
    return paths


def _t() -> np.ndarray:
    return np.arange(HORIZON) * T


def _plot_overlay(path: Path, per_case: dict[str, list[np.ndarray]], title: str) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, ax in enumerate(axes):
        ax.axhline(SETPOINT[i], color="0.5", ls="--", lw=0.8, label="setpoint")
        for c, ys in per_case.items():
            for k, y in enumerate(ys[:20]):
                ax.plot(_t(), y[:, i], color=COLORS[c], lw=1.2 if k == 0 else 0.4, alpha=1.0 if k == 0 else 0.4,
                        label=(f"{c}: first seed (bold)" if k == 0 else f"{c}: other seeds") if k <= 1 else None)
        ax.set_ylabel(f"y{i + 1}")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (min)")
    fig.suptitle(title, fontsize=9)
    return _save(plt, fig, path)


def _plot_case(path: Path, case: str, tr: dict[str, list[np.ndarray]]) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, squeeze=False)
    for j, cond in enumerate(CONDITIONS):
        for i in range(2):
            ax = axes[i, j]
            ax.axhline(SETPOINT[i], color="0.5", ls="--", lw=0.8, label="setpoint")
            for k, y in enumerate(tr[cond][:20]):
                ax.plot(_t(), y[:, i], color=COLORS[case], lw=1.2 if k == 0 else 0.4, alpha=1.0 if k == 0 else 0.4,
                        label=("first seed (bold)" if k == 0 else "other seeds") if k <= 1 else None)
            ax.set_ylabel(f"y{i + 1}")
            ax.legend(fontsize=7, loc="upper right")
            if i == 0:
                shown = f", first {min(20, len(tr[cond]))} shown" if len(tr[cond]) > 20 else ""
                ax.set_title(f"{cond} ({len(tr[cond])} stable loops{shown})", fontsize=9)
        axes[-1, j].set_xlabel("time (min)")
    fig.suptitle(TITLES[case], fontsize=9)
    return _save(plt, fig, path)
