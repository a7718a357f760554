"""The weyl-model0 run over several seeds in parts (a loaded machine): run named designs, merge parts, rescore.

``run OUT TASK...``: each TASK a case of ``weyl_model0.cases(SETTINGS)`` (``exp1_L6_s3``, ``min_cf_y_s0``, ...) or
``pareto_s<seed>`` (one Pareto sweep); every completed design is appended to ``OUT/rows.jsonl`` at once, so an
interrupted part keeps what it finished.  Run two parts side by side for two cores.

``merge OUT SOURCE...``: each SOURCE a ``weyl-model0.json`` (rows), a ``pareto_seeds.json`` (fronts) or a
``rows.jsonl`` of ``run``; a later source replaces an earlier one's case or seed.  Every row and Pareto point is
rescored from its written second cycle with today's metrics (``weyl_model0.rescore_rows``), then
``OUT/weyl-model0.json``, ``OUT/weyl-model0.md`` and ``OUT/weyl-model0/{summary,pareto_seeds}.json`` are written
by the library's ``summary``, ``acceptance``, ``pareto_summary`` and ``report_markdown``.

SETTINGS: ``Settings()`` with Figure 108's L (2, 6), Figure 109's eps (1e-2, 1e-6), five seeds and the Pareto
bounds (1.3, 1.5, 1.8, none), as in ``benchmarks/results_weyl.md``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from crident.io import write_json
from crident.reproduce import weyl_model0 as W

SETTINGS = W.Settings(exp1_L=(2, 6), exp2_eps=(1e-2, 1e-6), seed=0, seeds=5, pareto_cf=(1.3, 1.5, 1.8, None))


def run(out: Path, tasks: list[str]) -> None:
    s = SETTINGS
    out.mkdir(parents=True, exist_ok=True)
    by = {c["case"]: c for c in W.cases(s)}
    unknown = [t for t in tasks if t not in by and not t.startswith("pareto_s")]
    if unknown:
        raise SystemExit(f"unknown tasks {unknown}; cases: {sorted(by)}")
    info = W.design_info(s)
    for t in tasks:
        t0 = time.perf_counter()
        if t.startswith("pareto_s"):
            rec: dict[str, Any] = {"task": t, "seed": int(t[len("pareto_s"):]),
                                   "front": W.pareto_sweep(replace(s, seed=int(t[len("pareto_s"):])))}
        else:
            res = W.solve_case(s, by[t])
            row = W.case_row(s, out, by[t], res, time.perf_counter() - t0)
            row["design"] = info
            row["signals"] = str(out / row["signals"])  # absolute: the merge reads it from anywhere
            rec = {"task": t, "row": row}
        with open(out / "rows.jsonl", "a") as fh:
            fh.write(json.dumps(rec) + "\n")
        print("done", t, round(time.perf_counter() - t0, 1), time.strftime("%H:%M:%S"), flush=True)


def merge(out: Path, sources: list[Path]) -> None:
    s = SETTINGS
    rows: dict[str, dict[str, Any]] = {}
    fronts: dict[int, list[dict[str, Any]]] = {}
    for src in sources:
        if src.suffix == ".jsonl":
            for line in src.read_text().splitlines():
                rec = json.loads(line)
                if "front" in rec:
                    fronts[int(rec.get("seed", rec["task"][len("pareto_s"):]))] = rec["front"]
                else:
                    r = rec["row"]
                    r["signals"] = str(src.parent / r["signals"])  # relative paths: to the part's folder
                    rows[r["case"]] = r
        else:
            doc = json.loads(src.read_text())
            if isinstance(doc, list):
                for r in doc:
                    r["signals"] = str(src.parent / r["signals"])
                    rows[r["case"]] = r
            else:
                fronts.update({int(k): v for k, v in doc["fronts"].items()})
    order = {c["case"]: i for i, c in enumerate(W.cases(s))}
    merged = sorted(rows.values(), key=lambda r: order.get(r["case"], len(order)))
    W.rescore_rows(merged, s, "/")
    for front in fronts.values():
        for p in front:
            p["uniformity"] = W.metrics(np.asarray(p["y"]), s)
    fronts = dict(sorted(fronts.items()))
    info = W.design_info(s)
    for r in merged:
        r["design"] = {**r["design"], "seeds": sorted({int(x["seed"]) for x in merged})}
    (out / W.NAME).mkdir(parents=True, exist_ok=True)
    write_json(out / f"{W.NAME}.json", merged)
    write_json(out / W.NAME / "summary.json", {"design": info, "summary": W.summary(merged),
                                               "acceptance": W.acceptance(merged),
                                               "pareto": W.pareto_summary(fronts)})
    write_json(out / W.NAME / "pareto_seeds.json", {"design": info, "fronts": {str(k): v for k, v in fronts.items()}})
    (out / f"{W.NAME}.md").write_text(W.report_markdown(merged, fronts))
    print(len(merged), "rows;", len(fronts), "Pareto sweeps (seeds", sorted(fronts), ")")


if __name__ == "__main__":
    cmd, target, *rest = sys.argv[1:]
    if cmd == "run":
        run(Path(target), rest)
    elif cmd == "merge":
        merge(Path(target), [Path(x) for x in rest])
    else:
        raise SystemExit("usage: bench_weyl_seeds.py run OUT TASK... | merge OUT SOURCE...")
