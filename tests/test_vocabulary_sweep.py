"""The shared checks of ``crident.errors`` in control, plants, formulations and the reproductions: each site
refuses with the shared message (the parameter and the rule), inputs that used to leak a bare numpy or
``int()`` error are now an ``InputError`` naming the parameter, and the accepted values are unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations.controllers import pi_with_decoupler
from crident.plants import ARXModel, DistillationColumn, model0

from crident import formulations as F
from crident.control import MPC, continuous_pi, simulate_loop
from crident.errors import InputError
from crident.reproduce import table1, table2

P0 = model0()
A1 = np.array([[[-0.5]]])  # y(k) - 0.5 y(k-1) = u(k-1)
B1 = np.array([[[1.0]]])


def _mpc(**kw: object) -> MPC:
    return MPC(P0, 15.0, **{"PH": 10, "MH": 3, "Ywt": [1, 1], "Uwt": [0.5, 0.5], **kw})


CASES = [
    ("mpc-fallback", lambda: _mpc(fallback="guess"), r"^fallback must be one of \("),
    ("mpc-output-limits", lambda: _mpc(output_limits="sometimes"), r"^output_limits must be one of \("),
    ("mpc-PH-float", lambda: _mpc(PH=10.0), r"^PH must be an integer, got 10\.0$"),
    ("mpc-Ywt-text", lambda: _mpc(Ywt="heavy"), r"^Ywt must be a numeric array"),
    ("mpc-u_max-text", lambda: _mpc(u_max="high"), r"^u_max must be a numeric array"),
    ("loop-N-bool", lambda: simulate_loop(P0, _mpc(), [0.0, 0.0], T=15.0, N=True),
     r"^N must be an integer >= 1, got True$"),
    ("loop-seed", lambda: simulate_loop(P0, _mpc(), [0.0, 0.0], T=15.0, N=3, noise=0.1, seed=-1),
     r"^seed must be None or an integer >= 0, got -1$"),
    ("arx-Ns-bool", lambda: ARXModel(A1, B1, 1, 1.0).line_response([0, 1], True, 1.0),
     r"^Ns must be an integer >= 1, got True$"),
    ("arx-nk", lambda: ARXModel(A1, B1, -1, 1.0), r"^nk must be an integer >= 0, got -1$"),
    ("plant-Ns-float", lambda: P0.line_response([0, 1], 8.0, 15.0), r"^Ns must be an integer >= 1, got 8\.0$"),
    ("column-N-text", lambda: DistillationColumn().step_responses(N="five"),
     r"^N must be an integer >= 1, got 'five'$"),
    ("table1-starts", lambda: table1.Settings().set_starts(0), r"^starts: must be an integer >= 1, got 0$"),
    ("table2-case", lambda: table2.formulation("case9"), r"^case must be one of \('case1'"),
    ("lp-root", lambda: F.LpCrestFactor(root=1), r"^LpCrestFactor\.root must be True or False, got 1$"),
    ("weyl-amplitude-text", lambda: F.weyl_layout(2, 24, 1.0, 2, amplitude="big"),
     r"^amplitude must be a numeric array"),
    ("pi-Kc-text", lambda: continuous_pi("big", 5.0, T=2.0), r"^Kc must be a numeric array"),
    ("pi-tau-text", lambda: continuous_pi([1.0, 1.0], "slow", T=2.0), r"^tau must be a numeric array"),
    ("plant-u-text", lambda: P0.simulate("steps", 15.0), r"^u must be a numeric array"),
    ("plant-u-nan", lambda: P0.simulate([[0.0, np.nan]], 15.0), r"^u must contain only finite values .*u\[0, 1\]"),
    ("column-x0-text", lambda: DistillationColumn().simulate(np.zeros((1, 2)), 2.0, x0="nominal"),
     r"^x0 must be a numeric array"),
    ("pi-tuning", lambda: pi_with_decoupler(P0, tuning="fast"), r"^tuning must be one of \('thesis', 'pole'\)"),
]


@pytest.mark.parametrize(("label", "call", "match"), CASES, ids=[c[0] for c in CASES])
def test_refused_with_the_shared_message(label: str, call, match: str) -> None:
    with pytest.raises(InputError, match=match):
        call()


def test_accepted_values_unchanged() -> None:
    assert _mpc(PH=np.int64(10)).PH == 10
    s = table1.Settings()
    s.set_starts(4.0)  # an integral float was and is accepted
    assert s.polya_starts == 4 and isinstance(s.polya_starts, int)
    H = ARXModel(A1, B1, 1, 1.0).line_response([0, 2], np.int32(4), 1.0)
    np.testing.assert_allclose(H[:, 0, 0], [1.0 / (1.0 - 0.5), -1.0 / (1.0 + 0.5)], rtol=1e-14)  # z = 1, z = -1
    lay = F.weyl_layout(2, 24, 1.0, 2, amplitude=[0.5, 0.25])
    assert lay.n_lines > 0
