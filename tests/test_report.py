"""The HTML pages: ``crident reproduce all``'s index and pages, ``crident design``'s ``report.html``, rendered in
headless Chromium (images load, tables have their rows, no link is broken; a screenshot of each page is written
into the run folder), and the generic reading of a reproduction's JSON (:mod:`crident.report`)."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path
from typing import Any

import pytest
from browser import broken_links, render, screenshot

from crident.cli import main
from crident.report import (
    Html,
    claims_of,
    comparisons_of,
    delta_class,
    markdown_to_html,
    solver_stats_of,
    table_html,
)

TWO = "gamma-ranges,table7"  # two cheap reproductions (table7 writes a figure; gamma-ranges has no solve)
SOLVED = "table10"  # a cheap reproduction with Ipopt solves and a monitoring session (its numbers' last bits)


def _without_times(v: Any) -> Any:
    """A reproduction's JSON without its wall times (the only numbers two runs may differ in)."""
    if isinstance(v, dict):
        return {k: _without_times(x) for k, x in v.items() if "seconds" not in k and k != "time"}
    if isinstance(v, list):
        return [_without_times(x) for x in v]
    return v


@pytest.fixture(scope="module")
def all_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("all") / "D"
    said = io.StringIO()
    with contextlib.redirect_stdout(said):  # two tables at once, each in a worker process (the default on 2 cores)
        assert main(["reproduce", "all", "--quick", "--only", f"{TWO},{SOLVED}", "--jobs", "2", "--out", str(out),
                     "--no-progress"]) == 0
    assert "(3 tables," in said.getvalue() and "2 at once)" in said.getvalue(), said.getvalue()
    return out


def _check_page(page: Path, shot: Path, images: bool = True) -> dict[str, Any]:
    seen = render(page)
    assert bool(seen["images"]) == images, f"{page.name}: {len(seen['images'])} image(s)"
    for img in seen["images"]:
        assert img["complete"] and img["naturalWidth"] > 0, f"{page.name}: image {img['src']} did not load"
    for t in seen["tables"]:
        assert t["header"] > 0 and t["rows"] > 1, f"{page.name}: a table without rows: {t}"
    assert broken_links(seen, page) == []
    screenshot(page, shot)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 1000
    return seen


def test_all_writes_the_index_and_each_tables_page_that_render_in_chromium(all_run: Path) -> None:
    names = {f["name"] for r in json.loads((all_run / "manifest.json").read_text())["runs"] for f in r["files"]}
    assert {"index.html", "table7.html", "gamma_ranges.html", "table7.json", "gamma_ranges.json"} <= names
    seen = _check_page(all_run / "index.html", all_run / "index.screenshot.png")
    # the summary has one row per table; the comparison tables one row per number of the thesis in the JSON
    summary = seen["tables"][0]
    assert summary["rows"] == 1 + 3
    n_comp = [len(comparisons_of(json.loads((all_run / f).read_text()))) for f in ("gamma_ranges.json",
                                                                                    "table7.json")]
    assert all(n > 0 for n in n_comp)
    assert [t["rows"] - 1 for t in seen["tables"][1:3]] == n_comp
    pngs = sorted(p.relative_to(all_run).as_posix() for p in all_run.rglob("*.png") if "screenshot" not in p.name)
    assert sorted(i["src"] for i in seen["images"]) == pngs  # every figure of the run, each once
    index = (all_run / "index.html").read_text()
    assert 'href="table7.html"' in index and 'href="gamma_ranges.html"' in index
    assert "<th>seconds</th><th>CPU seconds</th>" in index  # each table's wall and CPU time
    for name, figures in (("table7", True), ("gamma_ranges", False)):
        page = _check_page(all_run / f"{name}.html", all_run / f"{name}.screenshot.png", figures)
        assert any(link.endswith(f"/{name}.json") for link in page["links"])


def test_all_gives_the_numbers_of_the_single_reproductions(all_run: Path, tmp_path: Path) -> None:
    """``all`` ran the tables in two worker processes; each single reproduction runs here, in this process: every
    file is the same, the JSON but its wall times, the rest (Markdown, CSV, TOML, PNG) byte for byte."""
    runs = json.loads((all_run / "manifest.json").read_text())["runs"]
    for table, stem in (("gamma-ranges", "gamma_ranges"), ("table7", "table7"), (SOLVED, SOLVED)):
        one = tmp_path / table
        assert main(["reproduce", table, "--quick", "--out", str(one), "--no-progress"]) == 0
        ours = json.loads((all_run / f"{stem}.json").read_text())
        alone = json.loads((one / f"{stem}.json").read_text())
        assert _without_times(ours) == _without_times(alone)
        assert (all_run / f"{stem}.md").read_text() == (one / f"{stem}.md").read_text()
        files = [f["name"] for f in json.loads((one / "manifest.json").read_text())["files"]]
        (run,) = [r for r in runs if r["command"] == f"crident reproduce {table} --out {all_run} --quick"]
        assert sorted(f["name"] for f in run["files"]) == sorted(files)
        for name in files:
            if name.endswith(".json"):
                assert _without_times(json.loads((all_run / name).read_text())) == _without_times(
                    json.loads((one / name).read_text())), name
            else:
                assert (all_run / name).read_bytes() == (one / name).read_bytes(), name
    assert len([f for f in files if f.endswith(".csv")]) >= 3  # table10: the stages' signals and data


LOOP_SPEC = """
[plant]
name = "model0"
[signal]
layout = "zippered"
channels = 2
Ns = 40
T = 15.0
ns = 5
amplitude = 0.1
[loop]
decoupler = "steady-state"
[loop.controller]
kind = "pi"
lambda = 25.0
tau = 75.0
[objective]
signals = ["u", "y"]
[[limits]]
kind = "move"
signal = "u"
max = 0.5
[solver]
name = "ipopt"
[export]
fade = 1
cycles = 2
stem = "dcs"
"""


def test_design_report_renders_in_chromium_with_every_limit_and_the_export(tmp_path: Path) -> None:
    spec = tmp_path / "loop.toml"
    spec.write_text(LOOP_SPEC)
    out = tmp_path / "out"
    assert main(["design", str(spec), "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "design.json").read_text())
    seen = _check_page(out / "report.html", out / "report.screenshot.png")
    assert sorted(i["src"] for i in seen["images"]) == ["signals.png", "state_space.png"]
    rows = [t["rows"] - 1 for t in seen["tables"]]
    assert rows == [1, len(doc["residuals"]), len(doc["metrics"])]  # solver; every limit; CF and PIPS per channel
    links = {link.rsplit("/", 1)[-1] for link in seen["links"]}
    assert {"dcs.csv", "dcs.mat", "signals.csv", "design.json"} <= links
    text = (out / "report.html").read_text()
    for name, r in doc["residuals"].items():  # each limit with its own residual
        assert re.search(rf"<td>{re.escape(name)}</td><td class=\"num\">{r:.6g}</td>", text), name
    names = {f["name"] for f in json.loads((out / "manifest.json").read_text())["files"]}
    assert {"report.html", "signals.png", "state_space.png"} <= names


def test_comparisons_claims_and_solver_statistics_are_read_from_any_json() -> None:
    doc = {"rows": [{"case": "A", "metrics": {"u1": {"CF": 1.1}}, "paper": {"u1": {"CF": 1.0, "PIPS": 70.0}},
                     "solver": "ipopt", "status": "optimal", "solve_seconds": 2.5,
                     "starts": [{"iterations": 10}, {"iterations": 5}]},
                    {"equation": "(2.78)", "ours": [56.0, 90.0], "thesis": [56.68, 88.6]},
                    {"case": "B", "metrics": {"u1": {"CF": 1.5}, "u2": {"CF": 1.3}}, "paper": {"CF": [1.4, 1.3]}}],
           "claims": [{"id": "C1", "claim": "CF below 1.2", "test": "CF <= 1.2", "holds": True},
                      {"id": "C2", "claim": "beats the thesis", "holds": False, "measured": 1.1},
                      {"id": "C3", "claim": "reported", "holds": None}]}
    comp = comparisons_of(doc)
    assert [(c["row"], c["quantity"], c["thesis"], c["ours"]) for c in comp] == [
        ("A", "u1.CF", 1.0, 1.1), ("A", "u1.PIPS", 70.0, None), ("(2.78)", "0", 56.68, 56.0),
        ("(2.78)", "1", 88.6, 90.0), ("B", "u1.CF", 1.4, 1.5), ("B", "u2.CF", 1.3, 1.3)]
    assert comp[0]["delta"] == 1.1 - 1.0 and comp[0]["class"] == "warn"
    assert [c["class"] for c in comp[1:]] == ["none", "ok", "ok", "warn", "ok"]
    assert delta_class(1.0, 1.04) == "ok" and delta_class(1.0, 1.19) == "warn" and delta_class(1.0, 1.21) == "bad"
    cl = claims_of(doc)
    assert [(c["id"], c["holds"]) for c in cl] == [("C1", True), ("C2", False), ("C3", None)]
    assert "CF <= 1.2" in cl[0]["why"] and "1.1" in cl[1]["why"]
    assert solver_stats_of(doc) == [{"row": "A", "solver": "ipopt", "status": "optimal", "starts": 2,
                                     "iterations": 15, "seconds": 2.5}]


def test_text_is_escaped_and_markdown_tables_keep_their_rows() -> None:
    t = table_html(["a<b"], [["<script>x</script>"], [Html("<i>kept</i>")]])
    assert "&lt;script&gt;" in t and "<script>" not in t and "a&lt;b" in t and "<i>kept</i>" in t
    md = "# T\n\n| x | y |\n|---|---|\n| 1 | <b> |\n| 2 | `c` |\n\n- ![fig](a b.png) and [j](t.json)\n"
    h = markdown_to_html(md)
    assert h.count("<tr>") == 3 and "&lt;b&gt;" in h and "<code>c</code>" in h and "<h2>T</h2>" in h
    assert '<a href="t.json">j</a>' in h


def test_reproduce_all_refuses_unknown_tables_and_single_table_options(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "a")
    for argv, message in ((["all", "--only", "table7,nope"], "--only: nope is not a table; allowed: table1,"),
                          (["all", "--only", "table7,table7"], "--only: a table named twice"),
                          (["all", "--starts", "3"], "--starts: reproduce all runs every table with its own settings"),
                          (["table7", "--only", "table7"], "--only: only all takes it, not table7"),
                          (["table7", "--jobs", "2"], "--jobs: only all takes it, not table7"),
                          (["all", "--jobs", "0"], "--jobs: must be an integer in 1 .. 10000, got 0"),
                          (["all", "--jobs", "2", "--workers", "2"], "--jobs 2: the tables run in worker processes")):
        assert main(["reproduce", *argv, "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"crident reproduce: error: {message}") and err.count("\n") == 1, err
    assert not (tmp_path / "a").exists()


def test_reproduce_all_runs_two_tables_at_once_by_default_and_one_beside_a_sweep_executor() -> None:
    import argparse
    import os

    from crident.commands.reproduce import all_jobs

    def args(**kw: Any) -> argparse.Namespace:
        return argparse.Namespace(**{"jobs": None, "workers": None, "dask": False, "scheduler": None, **kw})

    assert all_jobs(args()) == min(2, os.cpu_count() or 1)
    assert all_jobs(args(jobs="3")) == 3 and all_jobs(args(workers="1")) == min(2, os.cpu_count() or 1)
    assert all_jobs(args(workers="2")) == 1 and all_jobs(args(dask=True)) == 1
    assert all_jobs(args(scheduler="tcp://h:1", jobs="1")) == 1


def test_a_failed_table_is_said_on_the_index(all_run: Path, tmp_path: Path) -> None:
    from crident.report import index_page

    files = [f["name"] for r in json.loads((all_run / "manifest.json").read_text())["runs"]
             if "reproduce table7 " in r["command"] for f in r["files"]]
    assert "table7.json" in files
    page = index_page(all_run, [{"name": "table7", "files": files, "page": "table7.html", "seconds": 1.0, "exit": 0,
                                 "error": None},
                                {"name": "table8", "files": [], "seconds": 2.0, "exit": 1,
                                 "error": "ValueError: <no column>"}], write_to=tmp_path)
    text = page.read_text()
    assert '<td class="bad">ValueError: &lt;no column&gt;</td>' in text
    assert '<p class="bad">ValueError: &lt;no column&gt;</p>' in text
    assert text.count('<td class="ok">done</td>') == 1
