"""Multistart, the screened multistart and the reproductions' sweeps on :mod:`crident.executor` (issue 22): the same
Result, to the last bit, on one process, a local pool of 2 workers and a real Dask ``LocalCluster`` of 2 worker
processes; bad executors refused naming the argument; an unpicklable model refused naming the block."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from crident.formulations import CrestFactor, Formulation, Multisine, Recursion, min_cf_y
from crident.plants import model0
from crident.solvers import solve, strategies

from crident.errors import InputError
from crident.executor import DaskExecutor, LocalPool, Serial, current, star, sweep, using
from crident.signals import zippered


def small_cfy() -> Formulation:
    return min_cf_y(zippered(2, 32, 1.0, 4, na=1, hf=0.3), model0(), max_du=2.0, max_abs_u=2.4, max_abs_y=9.0)


def _same(a: Any, b: Any) -> None:
    assert float(a.objective).hex() == float(b.objective).hex()
    assert set(a.values) == set(b.values)
    for k, v in a.values.items():
        np.testing.assert_array_equal(b.values[k], v, err_msg=k)
    assert [s["objective"] for s in a.starts] == [s["objective"] for s in b.starts]
    assert [s["iterations"] for s in a.starts] == [s["iterations"] for s in b.starts]


@pytest.fixture(scope="module")
def serial() -> Any:
    return solve(small_cfy(), "ipopt", starts=3, seed=5, executor=Serial())


def test_serial_executor_is_the_in_process_multistart(serial: Any) -> None:
    # the serial executor runs the same solves as the plain loop; a multistart's verification picks the best
    plain = solve(small_cfy(), "ipopt", starts=3, seed=5)
    assert serial.ok and len(serial.starts) == 3
    assert float(serial.objective).hex() == float(plain.objective).hex()
    assert serial.objective == min(s["objective"] for s in serial.starts if s["feasible"])


def test_local_pool_and_workers_same_result_bitwise(serial: Any) -> None:
    _same(serial, solve(small_cfy(), "ipopt", starts=3, seed=5, executor=LocalPool(2, "fork")))
    _same(serial, solve(small_cfy(), "ipopt", starts=3, seed=5, workers=2))  # workers= maps to a local pool


def test_dask_local_cluster_same_result_bitwise(serial: Any) -> None:
    pytest.importorskip("distributed")
    with DaskExecutor(workers=2) as ex:
        r = solve(small_cfy(), "ipopt", starts=3, seed=5, executor=ex)
    _same(serial, r)


def test_bad_executor_refused_naming_it() -> None:
    f = small_cfy()
    with pytest.raises(InputError, match="^executor: must be a crident.executor.Executor"):
        solve(f, "ipopt", executor="pool")
    with pytest.raises(InputError, match="^executor: must be a crident.executor.Executor"):
        solve(f, "ipopt", executor=LocalPool)  # the class, not an instance
    with pytest.raises(InputError, match="^workers: give either workers or executor, not both"):
        solve(f, "ipopt", workers=2, executor=Serial())


def test_unpicklable_model_named_before_any_start() -> None:
    def arx(ops: Any, y_past: Any, u_past: Any) -> Any:  # a closure: does not pickle
        return 0.8 * y_past[0] + 0.4 * u_past[1]

    f = Formulation(Multisine(zippered(1, 32, 1.0, 5)), [Recursion(arx, outputs=1, na=1, nb=2)], CrestFactor(("y",)))
    with pytest.raises(InputError, match=r"a multistart on LocalPool\(2, 'spawn'\) needs a picklable formulation: "
                                         r"block 'y' \(Recursion\) does not pickle"):
        solve(f, "ipopt", starts=2, executor=LocalPool(2, "spawn"))
    r = solve(f, "ipopt", starts=2, executor=Serial())  # in this process nothing is pickled
    assert r.ok


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_screened_multistart_same_on_every_executor() -> None:
    f = small_cfy()
    kw = {"starts": 4, "seed": 3, "polish": 2,
          "screen_options": {"p_schedule": (8,), "max_outer": 1, "inner_maxiter": 10}}
    base = strategies.screened_multistart(f, **kw)
    pool = strategies.screened_multistart(f, executor=LocalPool(2, "fork"), **kw)  # the model pickled
    assert base.history[0]["scores"] == pool.history[0]["scores"] and len(base.history[0]["scores"]) == 4
    assert base.history[0]["polished"] == pool.history[0]["polished"]
    assert float(base.objective).hex() == float(pool.objective).hex()
    np.testing.assert_array_equal(base.values["u.phase"], pool.values["u.phase"])
    # the screening's score is F + penalty * v of its own numbers
    h = base.history[0]
    assert all(s == F + 10.0 * v for s, F, v in zip(h["scores"], h["objectives"], h["violations"], strict=True))


def _square_and_ambient(x: int) -> tuple[int, bool]:
    return x * x, current() is None


def test_sweep_uses_the_ambient_executor_and_tasks_see_none() -> None:
    assert current() is None
    assert sweep(_square_and_ambient, [3, 1, 2]) == [(9, True), (1, True), (4, True)]
    ex = LocalPool(2, "fork")
    seen: list[int] = []
    with using(ex):
        assert current() is ex
        out = sweep(_square_and_ambient, list(range(6)), on_result=lambda i, r: seen.append(i))
    assert current() is None
    assert out == [(i * i, True) for i in range(6)] and sorted(seen) == list(range(6))
    assert sweep(star(pow), [(2, 3), (3, 2)], executor=Serial()) == [8, 9]
    with pytest.raises(InputError, match="^executor: must be"):
        sweep(abs, [1], executor=2)  # type: ignore[arg-type]


# ------------------------------------------------------------------------- reproductions and the command line
def _numbers(doc: Any) -> Any:
    """A reproduction's JSON without its timings (wall and CPU seconds differ from run to run)."""
    if isinstance(doc, dict):
        return {k: _numbers(v) for k, v in doc.items() if "second" not in k}
    if isinstance(doc, list):
        return [_numbers(v) for v in doc]
    return doc


class _Count:
    def __init__(self) -> None:
        self.n = 0

    def update(self, k: int = 1) -> None:
        self.n += k


@pytest.mark.parametrize("case", ["case1", "case3"])
def test_table2_bar_counts_every_start(case: str) -> None:
    from crident.reproduce import table2

    s = table2.Settings(polya_starts=3, ipopt_starts=1, relaxed_starts=3, relaxed_keep=1, polya_ipopt_keep=0,
                        polish=True)
    bar = _Count()
    res, _ = table2._solve_case(case, s, bar)
    assert res.feasible
    assert bar.n == table2.case_starts(case, s) == (3 + 1 + 1 if case == "case1" else 3 + 1 + 0 + 1)


@pytest.mark.parametrize(("argv", "words"), [
    (["--workers", "0"], "--workers: must be an integer in 1 .. 10000, got 0"),
    (["--workers", "two"], "--workers: must be an integer >= 1, got 'two'"),
    (["--dask", "--scheduler", "tcp://127.0.0.1:9"], "--serial, --dask and --scheduler: choose at most one"),
])
def test_reproduce_executor_options_checked_before_any_work(tmp_path: Any, capsys: Any, argv: list[str],
                                                            words: str) -> None:
    from crident.cli import main

    code = main(["reproduce", "table2", "--quick", "--out", str(tmp_path / "o"), *argv])
    assert code == 2 and words in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_reproduce_on_workers_from_the_command_line(tmp_path: Any, monkeypatch: Any) -> None:
    """``crident reproduce chapter3 --workers 2``: its noise-seed sweeps on a local pool, the same JSON as the
    default run in this process (bar the timings)."""
    import json

    from crident.cli import main
    from crident.executor import THREAD_ENV

    for k, v in THREAD_ENV.items():  # as a test run's shell would set them: the pool forks instead of spawning
        monkeypatch.setenv(k, v)
    common = ["reproduce", "chapter3", "--quick", "--seeds", "2", "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "a")]) == 0
    assert main([*common, "--out", str(tmp_path / "b"), "--workers", "2"]) == 0
    a, b = (json.loads((tmp_path / d / "chapter3.json").read_text()) for d in "ab")
    assert [r["seed"] for r in a["noisy"]["per_seed"]] == [0, 1]
    assert a["noisy"]["per_seed"][0] != a["noisy"]["per_seed"][1]  # the seeds differ, so the order is checked too
    assert json.dumps(_numbers(a), sort_keys=True) == json.dumps(_numbers(b), sort_keys=True)
