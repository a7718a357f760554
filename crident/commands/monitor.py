"""``crident monitor SPEC.toml --out DIR [--resume] [--force] [--cycles N]``: an identification-test monitoring session.

The spec is a :class:`crident.monitoring.SessionSpec` file (its module notes show one): the stage schedule, the
plant (a named plant with output noise and a seed), the controller (MPC or the PI of (2.132)), the performance
weight, the estimator and level, the model fit and the stopping policy.  The session runs cycle by cycle until
it halts: per cycle it runs the plant, bounds the ETFE, fits the model, designs the controller, computes the
small gain, RS and loopshaping bounds and decides (continue, redesign, switch to the closed-loop stage, halt).
A tqdm bar per stage shows the cycles.

Outputs (the session folder ``DIR``, which grows; :class:`crident.io.SessionDir`): ``DIR/state.json`` (saved
after every cycle), one folder per cycle ``DIR/<stage>-c<cycle>/`` (``cycle.csv``, ``analysis.json``,
``decision.json`` and the plots ``loopshaping.png``, ``etfe.png``, ``robustness.png``), ``DIR/summary.json`` and
``DIR/summary.md`` (every stage and decision) and ``DIR/manifest.json``.

``--resume`` continues a session where it stopped (a spec that differs from the saved one is refused, naming
what changed, unless ``--force``); ``--cycles N`` runs at most ``N`` more cycles.  A folder that holds a session
is refused without ``--resume``; a truncated or corrupted state file is refused naming its path (exit code 2).
Ctrl-C stops the run: the completed cycles are saved, one line says how to resume, the exit code is 130.
A spec with ``plant.source = "user"`` takes its cycles from Python (:meth:`crident.monitoring.Session.feed`)
and is refused here.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from crident.errors import InputError

__all__ = ["register", "run"]


def register(subparsers: Any) -> None:
    """Add the ``monitor`` subcommand to ``subparsers`` (an ``argparse`` subparsers action)."""
    p = subparsers.add_parser(
        "monitor", help="run an identification-test monitoring session (design, run, estimate, judge, decide; "
        "resumable)",
        description="Run the session of SPEC.toml cycle by cycle in the session folder --out until it halts.")
    p.add_argument("spec", type=Path, help="TOML session spec (crident.monitoring.SessionSpec)")
    p.add_argument("--out", type=Path, required=True, help="the session folder (grows; state.json saved after every "
                   "cycle)")
    p.add_argument("--resume", action="store_true", help="continue the session saved in --out")
    p.add_argument("--force", action="store_true", help="with --resume: continue with a spec that differs from the "
                   "saved one")
    p.add_argument("--cycles", type=int, default=None, help="run at most this many more cycles")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``crident monitor``; returns the exit code (0 when the session ran)."""
    from crident import interrupt
    from crident.errors import require_int
    from crident.io import check_out_dir
    from crident.monitoring import Session, SessionSpec

    out = check_out_dir(args.out)
    if args.force and not args.resume:
        raise InputError("--force: only with --resume (it accepts a changed spec for a saved session)")
    cycles = None if args.cycles is None else require_int("--cycles", args.cycles, 1)
    spec = SessionSpec.from_toml(args.spec)
    if spec.plant.source != "simulate":
        raise InputError("plant.source: 'user' sessions take their cycles from Python (Session.feed); the command "
                         "runs simulated sessions only")
    session = Session.resume(out, spec, force=args.force) if args.resume else Session(spec, out)
    bars: dict[int, Any] = {}

    def on_cycle(entry: dict[str, Any]) -> None:
        from tqdm import tqdm

        i = entry["stage"]
        if i not in bars:
            for b in bars.values():
                b.close()
            st = spec.stages[i]
            bars[i] = tqdm(total=st.max_cycles, initial=entry["cycle"] - 1, desc=st.name, unit="cycle",
                           leave=True, disable=None)
        bars[i].update(1)
        bars[i].set_postfix_str(entry["decision"]["action"])

    resume_cmd = f"crident monitor {shlex.quote(str(args.spec))} --out {shlex.quote(str(out))} --resume"
    try:
        summ = session.run(cycles, on_cycle=on_cycle)
    except interrupt.Interrupted as exc:
        raise interrupt.Interrupted(f"{exc.what}; resume with: {resume_cmd}") from exc
    finally:
        for b in bars.values():
            b.close()
    last = summ["entries"][-1] if summ["entries"] else None
    state = "halted" if summ["status"] == "finished" else "stopped"
    what = f"{last['stage_name']} cycle {last['cycle']}: {last['decision']['action']}" if last else "no cycle"
    print(f"session {summ['name']} {state} after {summ['cycles']} cycle(s) ({what}; halt rule met: {summ['met']}); "
          f"summary: {out / 'summary.md'}")
    if summ["status"] != "finished":
        print(f"continue with: {resume_cmd}")
    return 0
