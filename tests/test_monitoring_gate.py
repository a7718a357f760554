"""The closed-loop safety gate (crident.monitoring.gate): caught and passed loops checked against closed-loop poles
computed independently (numpy eigenvalues of the loop formed by hand)."""

from __future__ import annotations

import numpy as np
import pytest

from crident.errors import InputError
from crident.frequency import FrequencyResponse
from crident.monitoring import ControllerSpec, check_loop, design_controller, gate_controller
from crident.systems import DiscreteSS, to_discrete

NS = 256


def _first_order(gain: float = 1.0) -> DiscreteSS:
    """1/(10 s + 1) sampled with a zero-order hold at T = 1 min (x+ = a x + b u, y = x), times ``gain``."""
    a = np.exp(-0.1)
    return DiscreteSS(np.array([[a]]), np.array([[gain * (1 - a)]]), np.eye(1), np.zeros((1, 1)), 1.0)


def _data(P: DiscreteSS, Ns: int = NS) -> FrequencyResponse:
    """The plant's exact response on every line ``1 .. Ns/2 - 1`` (the estimate ``P~`` of noise-free data)."""
    idx = np.arange(1, Ns // 2)
    R = P(np.exp(2j * np.pi * idx / Ns))
    return FrequencyResponse(R, idx, Ns, P.T, np.ones(R.shape, dtype=bool))


def _static_loop_radius(P: DiscreteSS, K: np.ndarray) -> float:
    """The largest closed-loop pole of a strictly proper plant under ``u = K (r - y)``: eig(A - B K C)."""
    return float(np.max(np.abs(np.linalg.eigvals(P.A - P.B @ K @ P.C))))


def test_a_loop_unstable_on_the_plant_is_caught_and_a_stable_one_passes() -> None:
    plant = _first_order()
    model = _first_order(0.5)  # the fit has half the plant's gain
    est = _data(plant)
    a, b = float(plant.A[0, 0]), float(plant.B[0, 0])
    for k, stable in ((30.0, False), (5.0, True)):
        K = np.array([[k]])
        pole = a - b * k  # the closed loop x+ = (a - b k) x, by hand
        assert (abs(pole) < 1) is stable
        assert _static_loop_radius(plant, K) == pytest.approx(abs(pole), rel=1e-12)
        c = check_loop(model, K, est, T=1.0)
        # the model's own loop is stable in both cases (a - b k / 2): only the data can tell
        assert c.nominal_stable and c.nominal_radius == pytest.approx(abs(a - 0.5 * b * k), rel=1e-9)
        assert c.passed is stable
        if not stable:
            # the failing lines are the high ones, where |E_m H^| = |P k / (2 + P k)| >= 1 (closed form per line)
            z = np.exp(2j * np.pi * est.indices / NS)
            Pz = b / (z - a)
            want = est.indices[np.abs(Pz * k / (2 + Pz * k)) >= 1]
            assert c.failed_lines == want.tolist() and want.size and c.failed == {"small_gain": want.tolist()}
    # an unstable model loop fails "nominal" whatever the data say
    c = check_loop(model, np.array([[-5.0]]), est, T=1.0)
    assert not c.nominal_stable and "nominal" in c.failed


def test_a_passed_check_means_a_stable_plant_loop() -> None:
    """Sufficiency on dense lines: over seeded random gain errors and controller gains, every loop the gate passes is
    stable on the plant (the small-gain path P^ -> P~); and the gate catches every unstable one here."""
    rng = np.random.default_rng(20)
    plant = _first_order()
    est = _data(plant)
    passed = caught = 0
    for g, k in zip(rng.uniform(0.3, 2.0, 40), rng.uniform(0.5, 45.0, 40), strict=True):
        c = check_loop(_first_order(g), np.array([[k]]), est, T=1.0)
        r = _static_loop_radius(plant, np.array([[k]]))
        if c.passed:
            passed += 1
            assert r < 1
        elif r >= 1:
            caught += 1
    assert passed >= 10 and caught >= 5


def test_a_mimo_loop_is_judged_on_the_data() -> None:
    """Jacobsen-Skogestad at T = 8 min: a decoupling static controller, with a fit that has half the gain of the
    second input; the unstable loop (eig(A - B K C)) is caught, the stable one passes."""
    from crident.plants.named import jacobsen_skogestad

    P = to_discrete(jacobsen_skogestad(), 8.0)
    model = DiscreteSS(P.A, P.B @ np.diag([1.0, 0.5]), P.C, P.D, 8.0)
    G = P.C @ np.linalg.solve(np.eye(P.A.shape[0]) - P.A, P.B)
    est = _data(P)
    for k, stable in ((0.05, True), (5.0, False)):
        K = k * np.linalg.inv(G)
        assert (_static_loop_radius(P, K) < 1) is stable
        assert check_loop(model, K, est, T=8.0).passed is stable


def test_the_gate_detunes_by_the_stated_rule_or_refuses() -> None:
    from crident.plants.named import jacobsen_skogestad

    P = to_discrete(jacobsen_skogestad(), 8.0)
    model = DiscreteSS(P.A, P.B @ np.diag([1.0, 0.5]), P.C, P.D, 8.0)
    est = _data(P)
    cs = ControllerSpec.from_dict({"kind": "mpc", "PH": 35, "MH": 5, "Ywt": [1.0, 1.0], "Uwt": [0.05, 0.03]})
    res, K = gate_controller(model, est, T=8.0, mode="detune", controller_spec=cs, uwt_scale=0.3, factor=2.0,
                             steps=6)
    scales = [c.uwt_scale for c in res.checks]
    assert scales == [0.3 * 2.0 ** i for i in range(len(scales))] and len(scales) >= 2
    assert [c.passed for c in res.checks] == [False] * (len(scales) - 1) + [True]
    assert res.action == "detuned" and res.uwt_scale == scales[-1] and res.to_dict()["departure"] is True
    K_want = to_discrete(design_controller(model, cs, 8.0, scales[-1]), 8.0)
    Kd = to_discrete(K, 8.0)
    assert np.array_equal(Kd.A, K_want.A) and np.array_equal(Kd.D, K_want.D)
    # the refusing mode, and too few steps: no controller
    res, K = gate_controller(model, est, T=8.0, mode="refuse", controller_spec=cs, uwt_scale=0.3)
    assert res.action == "refused" and K is None and len(res.checks) == 1 and "small_gain" in res.failed
    res, K = gate_controller(model, est, T=8.0, mode="detune", controller_spec=cs, uwt_scale=0.3,
                             steps=len(scales) - 2)
    assert res.action == "refused" and K is None and len(res.checks) == len(scales) - 1
    # the printed tuning that passes is kept as it is
    res, K = gate_controller(model, est, T=8.0, mode="detune", controller_spec=cs, uwt_scale=scales[-1])
    assert res.action == "pass" and res.uwt_scale == scales[-1] and len(res.checks) == 1
    with pytest.raises(InputError, match="factor must be > 1"):
        gate_controller(model, est, T=8.0, controller_spec=cs, factor=1.0)
    with pytest.raises(InputError, match="mode"):
        gate_controller(model, est, T=8.0, controller_spec=cs, mode="maybe")


def test_the_spec_reads_and_writes_the_gate() -> None:
    import tomllib

    from monitoring_specs import SISO

    from crident.monitoring import SessionSpec

    doc = tomllib.loads(SISO)
    assert "gate" not in SessionSpec.from_dict(doc).to_dict()["policy"]  # the default (refuse) is not written
    doc["policy"] = {"gate": "detune", "gate_factor": 3.0, "gate_steps": 2}
    s = SessionSpec.from_dict(doc)
    assert (s.gate, s.gate_factor, s.gate_steps) == ("detune", 3.0, 2)
    assert SessionSpec.from_dict(tomllib.loads(s.to_toml())).to_dict() == s.to_dict()
    for bad, msg in (({"gate": "sometimes"}, "policy.gate"), ({"gate_factor": 0.5}, "policy.gate_factor"),
                     ({"gate_steps": -1}, "policy.gate_steps")):
        doc["policy"] = bad
        with pytest.raises(InputError, match=msg):
            SessionSpec.from_dict(doc)
