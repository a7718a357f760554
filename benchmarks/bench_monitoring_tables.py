"""Benchmark of issue 20's speed items, all in one command: the reproductions of Tables 10 and 11 and their cycles.

Usage::

    OPENBLAS_NUM_THREADS=1 nice -n 5 python benchmarks/bench_monitoring_tables.py \
        [--out benchmarks/results_monitoring_speed.md] [--keep DIR]

Targets (issue 20): one cycle's analysis (response, bound, fit, mu, loopshaping bounds, plots) at most 60 s;
``crident reproduce table11`` with one seed at most 20 min on 2 cores and its quick mode at most 2 min;
``crident reproduce table10`` at most 5 min and quick at most 30 s; resume overhead at most 2 s.

What runs:

* ``crident reproduce table10 --quick``, ``table10``, ``table11 --quick`` and ``table11 --seeds 1`` (noise seed 0,
  the full designs, 8 Polya starts), each as its own child process (``crident.cli.main`` with the argument list,
  the entry point of the ``crident`` script).  CPU seconds are ``resource.getrusage(RUSAGE_CHILDREN)`` differences
  (user + system, the child and anything it spawned), beside the wall seconds and the load average at start and end.
* Inside each child, the monitoring session's methods are wrapped by timers (a ``perf_counter`` and a
  ``process_time`` around the call; nothing else changes): every ``Session.step`` (simulate, analyse, decide,
  write, save), and within it ``analyse`` (the response, its bound, the fit, the controller, small gain, RS mu,
  loopshaping ``c_S``/``c_H``), ``CycleAnalysis.plot`` (the three plots), the closed-loop safety gate of a stage end
  (``Session._closed_loop``), the next stage's design (``Session._start_stage``) and the state save.  The cycles are
  those of the real stages: Table 11 stage 1 (``Ns = 916``, spectral analysis with 256 lags), 2, 3a (14 cycles,
  128 lags) and 3b (closed loop, 64 lags) of noise seed 0, and Table 10's three stages.  "One cycle's analysis" is
  ``analyse`` plus ``plot``; the whole step is given beside it, without and with the next stage's design.
* The resume overhead, in this process: the Table 11 seed-0 sessions (the ``session.toml`` the reproduction wrote)
  are rerun to a cycle in the middle of stage 1 (cycle 2 of 3, the ``Ns = 916`` design), of stage 3a (cycle 13 of
  14) and of stage 3b (cycle 2 of 3), and a copy of the folder is resumed 5 times: ``Session.resume`` (read and check
  the state, rebuild the spec) plus what the next cycle needs of the current stage's design (the layout the state
  saved, ``Session._stage_layout``; on code before it, the design object rebuilt).  A closed-loop stage reads no
  layout, so asking for it rebuilds the design and its row is an upper bound.  The next cycle after the resume is
  checked equal to the uninterrupted one's, its CPU given beside the uninterrupted one's, with the CPU of the design
  rebuild that the resume avoids.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from timing import shared_machine

TARGETS = {"cycle": 60.0, "table11_seed": 20 * 60.0, "table11_quick": 120.0, "table10": 300.0, "table10_quick": 30.0,
           "resume": 2.0}
COMMANDS = [("table10_quick", ["reproduce", "table10", "--quick"]), ("table10", ["reproduce", "table10"]),
            ("table11_quick", ["reproduce", "table11", "--quick"]),
            ("table11_seed", ["reproduce", "table11", "--seeds", "1"])]
RESUME_POINTS = [("open", 0, 2), ("open", 2, 13), ("closed", 2, 2)]
"""(path, stage index, cycles done in it) of the resumed snapshots: mid stage 1, 3a and 3b."""


# ---------------------------------------------------------------------------------------------------- child
def _child(record: Path, argv: list[str]) -> int:
    """Run ``crident`` with ``argv`` with the session's timers installed; write the records to ``record``."""
    import crident.monitoring as mon
    import crident.monitoring.session as ms
    from crident.cli import main
    from crident.monitoring.analysis import CycleAnalysis

    steps: list[dict[str, Any]] = []
    other: dict[str, list[float]] = {}
    cur: list[dict[str, Any]] = []

    def timed(kind: str, fn: Any) -> Any:
        def wrapper(*a: Any, **k: Any) -> Any:
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **k)
            finally:
                dw, dc = time.perf_counter() - w0, time.process_time() - c0
                tgt = cur[-1]["parts"] if cur else other
                acc = tgt.setdefault(kind, [0.0, 0.0])
                acc[0] += dw
                acc[1] += dc
        return wrapper

    step = ms.Session.step

    def timed_step(self: Any) -> Any:
        info = {"session": self.spec.name, "stage": self.spec.stages[self.stage_index].name, "Ns": self.Ns,
                "kind": self.spec.stages[self.stage_index].kind, "lags": self.spec.stage_lags(self.stage_index),
                "parts": {}}
        cur.append(info)
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            entry = step(self)
        finally:
            info["wall"], info["cpu"] = time.perf_counter() - w0, time.process_time() - c0
            cur.pop()
        n = entry["numbers"] or {}
        info.update(folder=entry["folder"], analysed=entry["analysed"], action=entry["decision"]["action"],
                    analysed_lines=n.get("analysed_lines"), band_lines=n.get("band_lines"))
        steps.append(info)
        return entry

    ms.Session.step = timed_step
    ms.analyse = timed("analyse", ms.analyse)
    mon.analyse = timed("reproduction_analyse", mon.analyse)  # the reproductions' re-analyses (MFD fits, literal)
    CycleAnalysis.plot = timed("plot", CycleAnalysis.plot)
    ms.Session._closed_loop = timed("closed_loop", ms.Session._closed_loop)
    ms.Session._start_stage = timed("start_stage", ms.Session._start_stage)
    ms.Session._save = timed("save", ms.Session._save)
    w0, c0 = time.perf_counter(), time.process_time()
    rc = 1
    try:
        rc = main(argv)
    finally:
        record.write_text(json.dumps({"rc": rc, "steps": steps, "outside_steps": other,
                                      "wall": time.perf_counter() - w0, "cpu": time.process_time() - c0}))
    return int(rc or 0)


# ---------------------------------------------------------------------------------------------------- parent
def _run_command(name: str, argv: list[str], out: Path) -> dict[str, Any]:
    rec = out / f"{name}.timers.json"
    full = [*argv, "--out", str(out / name), "--no-progress"]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    l0, w0, t0 = os.getloadavg(), time.perf_counter(), time.strftime("%H:%M:%S", time.gmtime())
    proc = subprocess.run([sys.executable, __file__, "--child", str(rec), "--", *full], capture_output=True,
                          text=True)
    wall = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    l1 = os.getloadavg()
    timers = json.loads(rec.read_text()) if rec.exists() else {"steps": []}
    return {"name": name, "command": "crident " + " ".join(full), "rc": proc.returncode,
            "stderr": proc.stderr[-2000:], "wall": wall, "start": t0,
            "cpu": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), "load": [l0[0], l1[0]],
            "timers": timers}


def _resume_trials(doc_folder: Path, path: str, stage: int, done: int, root: Path) -> dict[str, Any]:
    """Rerun the session of ``doc_folder`` to ``done`` cycles of ``stage``, then time its resume (median of 5)."""
    from crident.monitoring import Session, SessionSpec

    spec = SessionSpec.from_toml(doc_folder / "session.toml")
    live = root / f"{path}-s{stage}-c{done}-live"
    s = Session(spec, live)
    while not (s.stage_index == stage and s.cycle_index == done):
        s.step()
    snap = root / f"{path}-s{stage}-c{done}-snap"
    shutil.copytree(live, snap)
    w0, c0 = time.perf_counter(), time.process_time()
    ref = s.step()  # the uninterrupted session's next cycle
    ref_cpu = time.process_time() - c0
    walls, cpus, walls_state, cpus_state = [], [], [], []
    got, step_cpu, rebuild_cpu = None, None, None
    for i in range(5):
        d = root / f"{path}-s{stage}-c{done}-r{i}"
        shutil.copytree(snap, d)
        w0, c0 = time.perf_counter(), time.process_time()
        r = Session.resume(d)
        w1, c1 = time.perf_counter(), time.process_time()
        if hasattr(r, "_stage_layout"):  # what the next cycle reads of the design: the layout the state saved
            r._stage_layout(r.stage_index)
        else:  # before the state held the layout: the design rebuilt
            r._design_object(r.stage_index)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        walls_state.append(w1 - w0)
        cpus_state.append(c1 - c0)
        if i == 0:
            c0 = time.process_time()
            got = r.step()
            step_cpu = time.process_time() - c0
            c0 = time.process_time()
            r._design_object(stage)  # the rebuild of the stage's design that the resume no longer needs
            rebuild_cpu = time.process_time() - c0
    same = got is not None and json.dumps(got["numbers"], sort_keys=True) == json.dumps(ref["numbers"],
                                                                                          sort_keys=True) \
        and got["decision"] == ref["decision"]
    return {"session": spec.name, "stage": spec.stages[stage].name, "done": done,
            "state_bytes": (snap / "state.json").stat().st_size, "wall": statistics.median(walls),
            "cpu": statistics.median(cpus), "wall_max": max(walls), "cpu_max": max(cpus),
            "state_wall": statistics.median(walls_state), "state_cpu": statistics.median(cpus_state),
            "next_cycle_equal": bool(same), "ref_step_cpu": ref_cpu, "resumed_step_cpu": step_cpu,
            "rebuild_cpu": rebuild_cpu}


def _verdict(x: float, target: float) -> str:
    return "meets" if x <= target else "**misses**"


def _fmt_parts(p: dict[str, list[float]], k: str) -> str:
    v = p.get(k)
    return "-" if v is None else f"{v[1]:.2f}"


def report(cmds: list[dict[str, Any]], resumes: list[dict[str, Any]], started: str, ended: str) -> str:
    """The results page: one table per item and a verdict per item."""
    by = {c["name"]: c for c in cmds}
    lines = ["# Issue 20's speed items: the Tables 10 and 11 reproductions, their cycles and the resume", "",
             f"`OPENBLAS_NUM_THREADS=1 nice -n 5 python benchmarks/bench_monitoring_tables.py`, {started} - {ended} "
             f"UTC. {shared_machine()}.", "",
             "CPU seconds (user + system of the child process and its children, `getrusage(RUSAGE_CHILDREN)`; of this "
             "process for the resume and inside a child for a cycle, `process_time`) are the measure to compare "
             "with the targets: the wall seconds depend on the other engineers' jobs, so the load average (1 min, "
             "at start and end) stands beside them.", "",
             "## The commands", "",
             "| item | command | exit | CPU s | wall s | load (start, end) | target s | verdict (CPU) |",
             "|---|---|---|---|---|---|---|---|"]
    for c in cmds:
        t = TARGETS[c["name"]]
        lines.append(f"| {c['name']} | `{c['command']}` | {c['rc']} | {c['cpu']:.1f} | {c['wall']:.1f} | "
                     f"{c['load'][0]:.1f}, {c['load'][1]:.1f} | {t:g} | "
                     f"{_verdict(c['cpu'], t) if c['rc'] == 0 else '**failed**'} |")
    lines += ["", "## One cycle's analysis (inside the commands above)", "",
              "Every analysed cycle of the full runs (`table10`, `table11 --seeds 1`): `analyse` (response and bound, "
              "fit, controller, small gain, RS mu, loopshaping c_S/c_H) plus `plot` (three figures) is the item; "
              "the whole `Session.step` (simulate, analyse, decide, the cycle's folder, the state save) beside it, "
              "and the step with the gate and the next stage's design when the cycle ends a stage. CPU s unless "
              "said.", "",
              "| run | session | cycle | Ns | lags | lines (analysed/band) | analyse | plot | analysis (analyse "
              "+ plot) | analysis wall s | gate | next design | save | step | step wall s |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    worst: tuple[float, float, str] = (0.0, 0.0, "")
    for name in ("table10", "table11_seed"):
        c = by.get(name)
        if c is None:
            continue
        for s in c["timers"]["steps"]:
            if not s.get("analysed"):
                continue
            p = s["parts"]
            an = [p.get("analyse", [0, 0])[i] + p.get("plot", [0, 0])[i] for i in (0, 1)]
            if an[1] > worst[0]:
                worst = (an[1], an[0], f"{s['session']} {s['folder']}")
            lines.append(f"| {name} | {s['session']} | {s['folder']} | {s['Ns']} | {s['lags'] or '-'} | "
                         f"{s['analysed_lines']}/{s['band_lines']} | {_fmt_parts(p, 'analyse')} | "
                         f"{_fmt_parts(p, 'plot')} | {an[1]:.2f} | {an[0]:.2f} | {_fmt_parts(p, 'closed_loop')} | "
                         f"{_fmt_parts(p, 'start_stage')} | {_fmt_parts(p, 'save')} | {s['cpu']:.2f} | "
                         f"{s['wall']:.2f} |")
    steps = [s for n in ("table10", "table11_seed") if n in by for s in by[n]["timers"]["steps"]]
    worst_step = max(steps, key=lambda s: s["cpu"]) if steps else None
    if worst[2]:
        lines += ["", f"Largest one-cycle analysis: {worst[0]:.2f} CPU s ({worst[1]:.2f} s wall), {worst[2]}: "
                  f"{_verdict(worst[0], TARGETS['cycle'])} the 60 s target."]
    if worst_step is not None:
        lines.append(f"Largest whole step (with the gate and the next stage's design where it ends a stage): "
                     f"{worst_step['cpu']:.2f} CPU s ({worst_step['wall']:.2f} s wall), {worst_step['session']} "
                     f"{worst_step['folder']}.")
    for name in ("table11_seed",):
        c = by.get(name)
        if c is None:
            continue
        o = c["timers"].get("outside_steps", {})
        tot_steps = sum(s["cpu"] for s in c["timers"]["steps"])
        first, re_an = o.get("start_stage", [0, 0])[1], o.get("reproduction_analyse", [0, 0])[1]
        lines += ["", f"Where `{c['command']}` spends its {c['timers'].get('cpu', 0):.1f} CPU s (in the child): "
                  f"session steps {tot_steps:.1f} s; the sessions' first stage designs "
                  f"{first:.1f} s; the reproduction's re-analyses (MFD curvefits, literal (4.39)) {re_an:.1f} s; the "
                  "rest (imports, the reproduction's own four designs, the true-loop checks, the report) "
                  f"{c['timers'].get('cpu', 0) - tot_steps - first - re_an:.1f} s."]
    lines += ["", "## Resume overhead", "",
              "A copy of the session folder stopped mid-stage, resumed: `Session.resume` (state read and checked, "
              "spec rebuilt) plus what the next cycle needs of the current stage's design (the layout the state "
              "saved; before it did, the design rebuilt), median and largest of 5; the state part alone beside it. "
              "Then the next cycle, checked equal (numbers and decision) to the uninterrupted session's, its CPU "
              "beside the uninterrupted one's, and the CPU of rebuilding the stage's design, which the resume does "
              "not need.", "",
              "| session | stage, cycles done | state file bytes | resume overhead CPU s (median, max) | wall s "
              "(median, max) | state part CPU s | next cycle equal | next cycle CPU s: resumed, uninterrupted | "
              "design rebuild CPU s (not needed) | verdict (CPU) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in resumes:
        nxt = "-" if r.get("resumed_step_cpu") is None else f"{r['resumed_step_cpu']:.2f}, {r['ref_step_cpu']:.2f}"
        reb = "-" if r.get("rebuild_cpu") is None else f"{r['rebuild_cpu']:.2f}"
        lines.append(f"| {r['session']} | {r['stage']}, {r['done']} | {r['state_bytes']} | {r['cpu']:.3f}, "
                     f"{r['cpu_max']:.3f} | {r['wall']:.3f}, {r['wall_max']:.3f} | {r['state_cpu']:.3f} | "
                     f"{r['next_cycle_equal']} | {nxt} | {reb} | {_verdict(r['cpu'], TARGETS['resume'])} |")
    lines += ["", "## Verdicts", ""]
    for c in cmds:
        lines.append(f"- `{c['name']}`: {c['cpu']:.1f} CPU s ({c['wall']:.1f} s wall at load "
                     f"{c['load'][0]:.1f}-{c['load'][1]:.1f}) against {TARGETS[c['name']]:g} s: "
                     f"{_verdict(c['cpu'], TARGETS[c['name']]) if c['rc'] == 0 else 'failed'}.")
    if worst[2]:
        lines.append(f"- one cycle's analysis: at most {worst[0]:.2f} CPU s against 60 s: "
                     f"{_verdict(worst[0], TARGETS['cycle'])}.")
    if resumes:
        rw = max(resumes, key=lambda r: r["cpu"])
        lines.append(f"- resume overhead: at most {rw['cpu']:.3f} CPU s (median of 5; {rw['wall']:.3f} s wall) "
                     f"against 2 s: {_verdict(rw['cpu'], TARGETS['resume'])}.")
    return "\n".join(lines) + "\n"


def main() -> None:
    if "--child" in sys.argv:
        i = sys.argv.index("--child")
        sys.exit(_child(Path(sys.argv[i + 1]), sys.argv[sys.argv.index("--") + 1:]))
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("results_monitoring_speed.md"))
    ap.add_argument("--keep", type=Path, default=None, help="keep the runs' folders and timers there")
    ap.add_argument("--only", default=None, help="comma-separated items of the commands (default all)")
    ap.add_argument("--reuse", type=Path, default=None,
                    help="take the commands' results from DIR/bench.json (an earlier --keep DIR, waited for) and "
                    "their table11 seed-0 sessions; run only the resume part")
    args = ap.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench-monitoring-tables-"))
    root.mkdir(parents=True, exist_ok=True)
    started = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    want = None if args.only is None else set(args.only.split(","))
    cmds = []
    for name, argv in COMMANDS if args.reuse is None else []:
        if want is None or name in want:
            cmds.append(_run_command(name, argv, root))
            c = cmds[-1]
            print(f"{name}: rc {c['rc']}, {c['cpu']:.1f} CPU s, {c['wall']:.1f} s wall, load {c['load']}", flush=True)
    resumes = []
    seed_dir = (args.reuse or root) / "table11_seed" / "table11"
    if seed_dir.exists():
        for path, stage, done in RESUME_POINTS:
            resumes.append(_resume_trials(seed_dir / f"seed00-{path}", path, stage, done, root / "resume"))
            print(resumes[-1], flush=True)
    if args.reuse is not None:
        while not (args.reuse / "bench.json").exists():
            time.sleep(10)
        cmds = json.loads((args.reuse / "bench.json").read_text())["commands"]
    ended = time.strftime("%H:%M", time.gmtime())
    (root / "bench.json").write_text(json.dumps({"commands": cmds, "resumes": resumes}, indent=1))
    text = report(cmds, resumes, started, ended)
    args.out.write_text(text)
    print(text)
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
