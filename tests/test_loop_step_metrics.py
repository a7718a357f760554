"""LoopResult's per-step metrics (step_metrics, step_summary, offset_fraction): on first-order loops whose
settling time and overshoot are known in closed form, and on a hand-made response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crident.control import LoopResult, simulate_loop
from crident.errors import InputError

T = 2.0


class Proportional:
    """``u = diag(kp) (r - y)``: no state."""

    def __init__(self, kp: list[float]) -> None:
        self.kp = np.asarray(kp, dtype=float)

    def reset(self) -> None:
        pass

    def step(self, r: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.kp * (np.asarray(r) - np.asarray(y))


def _first_order_loop(poles: tuple[float, float], setpoints: list[list[float]], step_samples: int) -> LoopResult:
    """Two integrators ``x+ = x + u`` under ``u = (1 - a_i) (r - y)``: each closed loop is ``y+ = a_i y + (1 - a_i)
    r``, so after a setpoint change ``|y(k) - r| = |y(0) - r| |a_i|^k`` exactly."""
    plant = (np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))
    r = np.repeat(np.asarray(setpoints, dtype=float), step_samples, axis=0)
    return simulate_loop(plant, Proportional([1.0 - poles[0], 1.0 - poles[1]]), r, T=T)


def _settling_samples(a: float, band: float) -> int:
    """The first k with |a|^k <= band: from there on the error stays inside the band (|a| < 1)."""
    return math.ceil(math.log(band) / math.log(abs(a)) - 1e-12)


@pytest.mark.parametrize("band", [0.05, 0.02])
def test_first_order_loops_closed_form(band: float) -> None:
    """y1 (pole 0.6) approaches without overshoot; y2 (pole -0.5) overshoots by |a| = 50 % on the first sample.
    Both settle after ceil(log(band) / log|a|) samples of every step, whatever the step's size or sign."""
    a = (0.6, -0.5)
    s = 20
    res = _first_order_loop(a, [[1.0, 2.0], [-0.5, 2.0], [-0.5, -1.0], [-0.5, -1.0]], s)
    assert res.stable and res.complete
    steps = res.step_metrics(s, band=band)
    assert [st["step"] for st in steps] == [0, 1, 2, 3] and all(st["completed"] for st in steps)
    k1, k2 = _settling_samples(a[0], band), _settling_samples(a[1], band)
    # step 0: both outputs move
    assert steps[0]["settling_time"] == [k1 * T, k2 * T]
    assert steps[0]["overshoot_pct"][0] == 0.0
    assert steps[0]["overshoot_pct"][1] == pytest.approx(50.0, rel=1e-12)
    assert steps[0]["interaction"] == [None, None] and steps[0]["t_start"] == 0.0
    # step 1: only y1 moves (down by 1.5 from y(20) = 1 - 0.6^20); y2 is decoupled: no interaction at all
    assert steps[1]["delta_r"] == [-1.5, 0.0] and steps[1]["t_start"] == s * T
    assert steps[1]["settling_time"] == [k1 * T, None] and steps[1]["overshoot_pct"][0] == 0.0
    y2_err = abs(res.y[s:2 * s, 1] - 2.0).max()  # what is left of step 0 in y2: 2 * 3 * 0.5^20 at most
    assert steps[1]["interaction"][1] == pytest.approx(y2_err, abs=0) and y2_err < 1e-5
    assert steps[1]["interaction_pct"][1] == pytest.approx(100 * y2_err / 1.5)
    # step 2: only y2 moves, by -3: the same overshoot and settling
    assert steps[2]["settling_time"][1] == k2 * T
    assert steps[2]["overshoot_pct"][1] == pytest.approx(50.0, rel=1e-9)
    # step 3: nothing moves
    assert steps[3]["settling_time"] == [None, None] and steps[3]["interaction_pct"] == [None, None]
    summary = res.step_summary(s, band=band)
    assert summary["mean_settling_time"] == pytest.approx((2 * k1 + 2 * k2) * T / 4)
    assert summary["unsettled"] == 0 and summary["completed_share"] == 1.0
    assert summary["mean_overshoot_pct"] == pytest.approx((0 + 50 + 0 + 50) / 4, rel=1e-9)


def test_unsettled_and_incomplete_steps() -> None:
    """A step too short to settle counts as the step's length in the summary; a run shorter than its setpoint
    series leaves the missing steps not completed."""
    a = (0.9, 0.6)
    res = _first_order_loop(a, [[1.0, 1.0]], 10)  # 0.9^10 = 0.35 > band: y1 does not settle in 10 samples
    st = res.step_metrics(10, band=0.05)[0]
    assert math.isnan(st["settling_time"][0]) and st["settling_time"][1] == _settling_samples(0.6, 0.05) * T
    sm = res.step_summary(10, band=0.05)
    assert sm["unsettled"] == 1 and sm["mean_settling_time"] == pytest.approx((10 * T + st["settling_time"][1]) / 2)
    cut = LoopResult(T, res.t[:15], np.vstack([res.r, res.r]), res.u[:15], res.y[:15], res.y_meas[:15], False,
                     reason="stopped")
    steps = cut.step_metrics(10)
    assert steps[0]["completed"] and not steps[1]["completed"] and "settling_time" not in steps[1]
    assert cut.step_summary(10)["completed_share"] == 0.5


def test_offset_fraction() -> None:
    """|offset| / |step|: a proportional loop around a first-order lag (no integrator) keeps the offset
    1 / (1 + K kp) of the step."""
    A, B = 0.5 * np.eye(1), 0.5 * np.eye(1)  # gain 1
    res = simulate_loop((A, B, np.eye(1), np.zeros((1, 1))), Proportional([3.0]), np.array([2.0]), T=T, N=200)
    np.testing.assert_allclose(res.offset_fraction, [1.0 / (1.0 + 3.0)], rtol=1e-12)
    flat = simulate_loop((A, B, np.eye(1), np.zeros((1, 1))), Proportional([3.0]), np.array([0.0]), T=T, N=20)
    assert np.isnan(flat.offset_fraction[0])


def test_hand_made_response() -> None:
    """Two steps of 10 samples: y1 follows r1 with a known overshoot and settles at sample 4; y2 has no step in
    the first step (interaction = its peak), then steps."""
    r = np.array([[1.0, 0.0]] * 10 + [[1.0, 2.0]] * 10)
    y = np.zeros((20, 2))
    y[:10, 0] = [0.0, 0.5, 1.3, 0.9, 1.01, 1.0, 1.0, 1.0, 1.0, 1.0]
    y[:10, 1] = [0.0, 0.1, -0.25, 0.05, 0, 0, 0, 0, 0, 0]
    y[10:, 0] = 1.0
    y[10:, 1] = [0.0, 1.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    res = LoopResult(T, np.arange(20) * T, r, np.zeros((20, 2)), y, y, True)
    st = res.step_metrics(10, band=0.05)
    assert st[0]["settling_time"][0] == 4 * T  # |y - 1| <= 0.05 from sample 4 on (0.9 at sample 3)
    assert st[0]["overshoot_pct"][0] == pytest.approx(30.0)
    assert st[0]["settling_time"][1] is None and st[0]["interaction"][1] == pytest.approx(0.25)
    assert st[0]["interaction_pct"][1] == pytest.approx(25.0)
    assert st[1]["settling_time"][1] == 2 * T and st[1]["overshoot_pct"][1] == 0.0
    assert st[1]["interaction"][0] == 0.0
    sm = res.step_summary(10, band=0.05)
    assert sm["mean_settling_time"] == pytest.approx(3 * T) and sm["unsettled"] == 0
    assert sm["mean_overshoot_pct"] == pytest.approx(15.0)
    res.band = 0.2  # the default band is the result's
    assert res.step_metrics(10)[0]["settling_time"][0] == 3 * T


@pytest.mark.parametrize("kw,match", [({"step_samples": 0}, "step_samples"), ({"step_samples": 2.5}, "step_samples"),
                                      ({"step_samples": 5, "band": 0.0}, "band"),
                                      ({"step_samples": 5, "band": 1.5}, "band")])
def test_refusals(kw: dict, match: str) -> None:
    res = _first_order_loop((0.5, 0.5), [[1.0, 1.0]], 10)
    with pytest.raises(InputError, match=match):
        res.step_metrics(**kw)
