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
