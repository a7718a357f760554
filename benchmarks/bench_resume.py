"""Kill and resume (issue 20's acceptance): 20 sessions sent SIGKILL at seeded random moments, each resumed and
compared with an uninterrupted session, file for file (the state, every cycle's files, the manifest's files).

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_resume.py [--trials 10] [--out benchmarks/results_resume.md]

The trials are those of ``tests/test_monitoring_resume.py`` (the same code, ``tests/resume_trials.py``; the suite
runs 3 per scenario), here ``--trials`` per scenario on the quick SISO and Jacobsen-Skogestad specs of
``tests/monitoring_specs.py``, the kill moments stratified over the reference's wall time ``t_ref`` (trial ``i``
of ``n`` at a uniform moment in ``[i, i + 1] * 1.1 t_ref / n``, from ``random.Random(20)``). A trial that
differs raises (``AssertionError``), so a result file is only written when all of them agree.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from monitoring_specs import JS, SISO  # noqa: E402
from resume_trials import Zygote, kill_and_resume_trials  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=10, help="trials per scenario (two scenarios)")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("results_resume.md"))
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench-resume-"))
    results = {}
    t0 = time.perf_counter()
    try:
        for name, text in (("siso", SISO), ("jacobsen-skogestad", JS)):
            folder = root / name
            folder.mkdir()
            zygote = Zygote()
            try:
                results[name] = kill_and_resume_trials(zygote, text, folder, args.trials)
            finally:
                zygote.close()
    finally:
        shutil.rmtree(root, ignore_errors=True)
    total = time.perf_counter() - t0
    n = sum(len(r["trials"]) for r in results.values())
    lines = ["# Kill and resume: SIGKILL at a random moment, then resume", "",
             f"`benchmarks/bench_resume.py --trials {args.trials}`, Python {platform.python_version()}, "
             "OPENBLAS_NUM_THREADS=1, on the shared 2-core machine; every session (reference, killed, resumed) in "
             "a fork of one zygote process per scenario. Each resumed session's files equal the uninterrupted "
             "session's (state, summary, every cycle file's bytes, the manifest's stages and files), and the cycles "
             "saved before each kill are the reference's first cycles.", "",
             f"**{n} of {n} trials equal the uninterrupted session** ({total:.0f} s in all).", "",
             "| scenario | cycles | reference s | trials | kills after the first save | of which before the last |",
             "|---|---|---|---|---|---|"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['cycles']} | {r['reference_seconds']:.2f} | {len(r['trials'])} | "
                     f"{r['killed_with_state']} | {r['killed_midway']} |")
    lines += ["", "| scenario | trial | kill at, s | cycles saved at the kill | resume to the end, s |",
              "|---|---|---|---|---|"]
    for name, r in results.items():
        for i, t in enumerate(r["trials"]):
            saved = "none (started anew)" if t["saved"] is None else str(t["saved"])
            lines.append(f"| {name} | {i} | {t['delay']:.2f} | {saved} | {t['resume_seconds']:.2f} |")
    lines.append("")
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
