"""``run_experiment`` on a non-linear plant (the distillation column of Table 8): open and closed loop the
record holds exactly what the column's own simulation (``simulate``; ``simulate_loop``) gives, and a run the
column stops raises ``SolveFailed``.  The record keeps its arrays' memory order, so a reduction over its
channels equals the one over the simulated array bit for bit (the Table 8 numbers stay the same)."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import DistillationColumn

from crident.control import continuous_pi, simulate_loop
from crident.errors import SolveFailed
from crident.estimation import run_experiment
from crident.record import ExperimentRecord

T = 2.0
NS = 8


@pytest.fixture(scope="module")
def col() -> DistillationColumn:
    return DistillationColumn()


def _cycle(seed: int, scale: float = 0.003) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-scale, scale, (NS, 2))


def test_open_loop_on_the_column_is_its_simulation(col: DistillationColumn) -> None:
    u = _cycle(0)
    y_all, _ = col.simulate(np.tile(u, (3, 1)), T)
    rec = run_experiment(col, u, 3, 1, T=T)
    assert (rec.period, rec.samples, rec.t0) == (NS, (2 * NS,), NS * T)
    np.testing.assert_array_equal(rec.u, np.tile(u, (2, 1)))
    np.testing.assert_array_equal(rec.y, y_all[NS:])
    np.testing.assert_array_equal(rec.extra("noise"), 0.0)
    # the same sums as over the simulated array (its memory order kept): var and mean equal bit for bit
    assert np.array_equal(rec.y.var(axis=0), y_all[NS:].var(axis=0))
    whole = run_experiment(col, u, 3, 0, T=T)
    np.testing.assert_array_equal(whole.y, y_all)
    np.testing.assert_array_equal(whole.cycles(1).y, rec.y)


def test_closed_loop_on_the_column_is_simulate_loop(col: DistillationColumn) -> None:
    r = _cycle(1, 0.001)
    pi = continuous_pi([-0.02, 0.02], [5.0, 5.0], T=T)
    loop = simulate_loop(col, pi, np.tile(r, (2, 1)), T=T)
    assert loop.stable and loop.complete
    rec = run_experiment(col, r, 2, 1, T=T, controller=pi)
    np.testing.assert_array_equal(rec.u, loop.u[NS:])
    np.testing.assert_array_equal(rec.y, loop.y[NS:])
    np.testing.assert_array_equal(rec.extra("r"), r)
    assert not np.allclose(rec.u, 0.0)


class _Drain:
    """A controller that drives both flows far below zero (the column refuses the input)."""

    def reset(self) -> None:
        pass

    def step(self, r: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.array([-1e4, -1e4])


def test_a_run_the_column_stops_raises_solve_failed(col: DistillationColumn) -> None:
    with pytest.raises(SolveFailed, match="non-linear plant stopped at sample 1 of 16.*could not advance"):
        run_experiment(col, np.zeros((NS, 2)), 2, 1, T=T, controller=_Drain())


def test_a_masked_record_still_stores_nan_where_masked() -> None:
    # the memory-order path is only taken without a mask: a mask still puts NaN where it says
    u, y = np.ones((4, 1)), np.asfortranarray(np.arange(8.0).reshape(4, 2))
    mask = np.zeros((4, 3), dtype=bool)
    mask[2, 1] = True
    rec = ExperimentRecord(u, y, 1.0, mask=[mask])
    assert np.isnan(rec.y[2, 0]) and np.array_equal(rec.y[[0, 1, 3]], y[[0, 1, 3]])
    plain = ExperimentRecord(u, y, 1.0)
    assert plain.y.flags["F_CONTIGUOUS"] and not plain.y.flags.writeable
