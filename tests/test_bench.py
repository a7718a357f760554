"""``crident bench`` and :mod:`crident.executor`: the quick suite gives the same deterministic table, bit for bit,
on one process, a local pool of 2 workers and a real Dask ``LocalCluster`` of 2 worker processes; bad options
are refused naming the option."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from crident.cli import main
from crident.errors import InputError
from crident.executor import DaskExecutor, LocalPool, Serial, executor, star
from crident.reproduce import bench

# the quick suite, a second seed of one pair (seeded starts differ) and a pair the solver refuses
TASKS = [*bench.tasks(quick=True), ("table2-case1", "polya", 1), ("table2-case3", "polya", 0)]


@pytest.fixture(scope="module")
def serial_rows() -> list[dict]:
    return bench.run(Serial(), TASKS)


def _independent_check(rows: list[dict]) -> None:
    """Each row is what a direct solve in this process gives (the solver's own Result), in task order."""
    from crident import solvers

    assert [(r["problem"], r["solver"], r["seed"]) for r in rows] == TASKS
    r0 = rows[0]
    direct = solvers.solve(bench.PROBLEMS[r0["problem"]].build(), r0["solver"], starts=1, seed=r0["seed"])
    assert float(direct.objective).hex() == float(r0["objective"]).hex()
    assert direct.iterations == r0["iterations"]
    # the seeds give different starts: the two polya rows of table2-case1 differ
    a, b = (r for r in rows if r["problem"] == "table2-case1" and r["solver"] == "polya")
    assert a["seed"] == 0 and b["seed"] == 1 and a["objective"] != b["objective"]
    refused = rows[-1]
    assert not refused["accepted"] and not refused["ok"] and refused["status"] == "not accepted"
    assert "limit" in refused["message"] and math.isnan(refused["objective"])
    for r in rows[:-1]:
        assert r["accepted"] and r["ok"] and r["max_residual"] <= 1e-6 and np.isfinite(r["objective"])


def test_serial_rows_are_the_solvers_results(serial_rows: list[dict]) -> None:
    _independent_check(serial_rows)


def test_local_pool_same_table_bitwise(serial_rows: list[dict]) -> None:
    pool = bench.run(LocalPool(2, "spawn"), TASKS)  # fresh worker processes, one BLAS thread each
    assert bench.deterministic(pool) == bench.deterministic(serial_rows)
    one = bench.run(LocalPool(1, "fork"), TASKS[:2])
    assert bench.deterministic(one) == bench.deterministic(serial_rows[:2])


def test_dask_local_cluster_same_table_bitwise(serial_rows: list[dict]) -> None:
    pytest.importorskip("distributed")
    with DaskExecutor(workers=2) as ex:
        assert ex._cluster is not None and len(ex._client.scheduler_info()["workers"]) == 2
        rows = bench.run(ex, TASKS)
        # the tasks really ran on the cluster's worker processes, one BLAS thread each
        env = ex._client.run(lambda: __import__("os").environ.get("OPENBLAS_NUM_THREADS"))
        # --scheduler ADDRESS: a second client connects to the running cluster's scheduler
        with DaskExecutor(address=ex._cluster.scheduler_address) as remote:
            assert remote._cluster is None and remote.workers == 2
            again = bench.run(remote, TASKS[::-1])
    assert sorted(env.values()) == ["1", "1"]
    assert bench.deterministic(rows) == bench.deterministic(serial_rows)
    assert bench.deterministic(again) == bench.deterministic(serial_rows)[::-1]


def test_dask_unreachable_scheduler_named() -> None:
    pytest.importorskip("distributed")
    with pytest.raises(InputError, match="scheduler: cannot connect to 'tcp://127.0.0.1:9'"):
        with DaskExecutor(address="tcp://127.0.0.1:9", timeout=2):
            pass


def test_executor_keeps_task_order_not_completion_order() -> None:
    # the first task is the slowest: completion order is reversed, the results are not
    tasks = [(0.6, "a"), (0.3, "b"), (0.0, "c")]
    assert LocalPool(3, "fork").map(star(_sleep_then), tasks, progress=True) == ["a", "b", "c"]
    assert Serial().map(star(_sleep_then), tasks) == ["a", "b", "c"]


def _sleep_then(seconds: float, value: str) -> str:
    import time

    time.sleep(seconds)
    return value


def test_cli_quick_writes_the_table(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    code = main(["bench", "--serial", "--problems", "table2-case1", "--quick", "--out", str(out), "--no-progress"])
    assert code == 0
    doc = json.loads((out / "bench.json").read_text())
    assert doc["deterministic"] == list(bench.DETERMINISTIC) and doc["timings"] == list(bench.TIMINGS)
    assert [(r["problem"], r["solver"], r["seed"], r["ok"]) for r in doc["rows"]] == [
        ("table2-case1", "polya", 0, True), ("table2-case1", "reduced-al", 0, True)]
    csv = (out / "bench.csv").read_text().splitlines()
    assert csv[0].split(",") == list(bench.COLUMNS) and len(csv) == 3
    for line, row in zip(csv[1:], doc["rows"], strict=True):  # repr-exact, every message one CSV cell
        cells = line.split(",")
        assert len(cells) == len(bench.COLUMNS) and cells[bench.COLUMNS.index("message")] == row["message"]
        assert float(cells[bench.COLUMNS.index("objective")]) == row["objective"]
    md = (out / "bench.md").read_text()
    assert "| table2-case1 | polya |" in md and "| table2-case1 | reduced-al |" in md
    assert (out / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "2 tasks" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["--problems", "table9"], ["problems", "table9"]),
    (["--solvers", "nope"], ["solvers", "nope"]),
    (["--workers", "0"], ["--workers"]),
    (["--seeds", "x"], ["--seeds"]),
    (["--dask", "--serial"], ["--serial", "--dask"]),
    (["--serial", "--workers", "2"], ["workers", "serial"]),
    (["--quick", "--problems", "column-8192"], ["quick"]),
])
def test_cli_bad_options_named(tmp_path, capsys, argv, words) -> None:
    assert main(["bench", "--out", str(tmp_path / "x"), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("crident bench: error:") and all(w in err for w in words), err
    assert not (tmp_path / "x").exists()


def test_cli_list_and_missing_out(capsys) -> None:
    assert main(["bench", "--list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in bench.PROBLEMS) and "polya" in out
    assert main(["bench", "--quick"]) == 2
    assert "--out: required" in capsys.readouterr().err


def test_executor_bad_arguments() -> None:
    with pytest.raises(InputError, match="workers"):
        LocalPool(0)
    with pytest.raises(InputError, match="start_method"):
        LocalPool(1, "threads")
    with pytest.raises(InputError, match="executor"):
        executor("threads")
    with pytest.raises(InputError, match="scheduler"):
        executor("pool", address="tcp://x:1")
    with pytest.raises(InputError, match="scheduler"):
        DaskExecutor(address=" ")


def test_column_cases_have_the_thesis_sizes() -> None:
    # Table 11's stages: Ns = 916 with ns = na = 78 lines, Ns = 316 with 27 (benchmarks/bench_large.py)
    assert (bench.column_lines(916), bench.column_lines(316)) == (78, 27)
    assert [bench.PROBLEMS[f"column-{n}"].Ns for n in bench.COLUMN_SIZES] == [210, 316, 916, 2048, 8192]
    lay = bench.PROBLEMS["column-316"].build().signal.layout
    assert lay.Ns == 316 and lay.n_lines == 2 * 2 * 27


def _blas_threads(_task: object) -> int:
    from threadpoolctl import threadpool_info

    return max((int(i["num_threads"]) for i in threadpool_info()), default=1)


def test_every_executor_runs_tasks_on_one_blas_thread() -> None:
    """Threaded BLAS sums in another order: a task sees one thread in this process and in a forked worker,
    whatever this process' own pools hold (the reason the tables agree to the last bit)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2):
        assert Serial().map(_blas_threads, [0, 1]) == [1, 1]
        with LocalPool(1, "fork") as pool:
            assert pool.map(_blas_threads, [0]) == [1]
