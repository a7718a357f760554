"""Bad input to the Weyl design and to Model-on-Demand, refused with an InputError naming the parameter and
the rule (issue 12: L < 1, epsilon <= 0, C_z <= 0; k_min > k_max, k_min below the number of local parameters,
a regressor order the data cannot fill)."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import model0

from crident import formulations as F
from crident.errors import InputError
from crident.estimation.mod import LocalPolynomial, MoDModel

LAY = F.weyl_layout(2, 24, 15.0, 2)


@pytest.mark.parametrize("kwargs,pattern", [
    (dict(L=0), r"WeylDiscrepancy\.L \(Weyl frequency bound of \(5\.19\)\) must be >= 1, got 0"),
    (dict(L=-2), r"WeylDiscrepancy\.L"),
    (dict(L=2.5), r"WeylDiscrepancy\.L"),
    (dict(eps=0.0), r"eps \(epsilon, the lower bound of t in \(5\.21\)\) must be > 0"),
    (dict(eps=-1e-3), r"eps .* must be > 0"),
    (dict(eps=float("nan")), r"eps"),
    (dict(box=0.0), r"box \(C_z of \(5\.18\)\) must be finite and > 0"),
    (dict(box=-1.0), r"C_z"),
    (dict(box=[1.0, 0.0]), r"C_z"),
    (dict(box=float("inf")), r"C_z"),
    (dict(max_cf_y=0.5), r"max_cf must be >= 1"),
])
def test_weyl_design_refuses(kwargs: dict, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        F.weyl_design(LAY, model0(), **kwargs)


def test_weyl_design_refuses_box_of_wrong_length() -> None:
    f = F.weyl_design(LAY, model0(), L=1, box=[1.0, 1.0, 1.0])
    with pytest.raises(InputError, match=r"box .* one value per channel \(2\)"):
        f.evaluate(F.weyl_start_points(LAY, 1)[0])


def _record(N: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, (N, 2))
    y = np.zeros((N, 1))
    for t in range(1, N):
        y[t] = 0.6 * y[t - 1] + 0.5 * u[t - 1, 0] - 0.3 * u[t - 1, 1]
    return u, y


def test_mod_k_min_above_k_max_refused_at_once() -> None:
    with pytest.raises(InputError, match="k_min must be <= k_max, got k_min = 30 > k_max = 20"):
        MoDModel(1, 1, 1, k_min=30, k_max=20)
    with pytest.raises(InputError, match="k_min must be <= k_max"):
        LocalPolynomial(np.random.default_rng(0).normal(size=(50, 2)), np.zeros(50), k_min=30, k_max=20)
    with pytest.raises(InputError, match="k_min must be an integer >= 1"):
        MoDModel(1, 1, 1, k_min=0)


def test_mod_k_min_below_local_parameters() -> None:
    # na = 1, nb = 1, two inputs, one output: 3 regressors, d = 4 (local linear), 10 (local quadratic)
    u, y = _record(100)
    with pytest.raises(InputError, match="k_min = 3 is below the number of local parameters d = 4"):
        MoDModel(1, 1, 1, k_min=3, k_max=50).fit(u, y)
    with pytest.raises(InputError, match="k_min = 8 is below the number of local parameters d = 10"):
        MoDModel(1, 1, 1, order=2, k_min=8, k_max=50).fit(u, y)
    MoDModel(1, 1, 1, k_min=4, k_max=50).fit(u, y)  # d itself is accepted


def test_mod_order_the_data_cannot_fill() -> None:
    u, y = _record(12)
    with pytest.raises(InputError, match="NARX order na=12, nb=1, nk=1 needs more than n0 = 12 samples"):
        MoDModel(12, 1, 1).fit(u, y)
    with pytest.raises(InputError, match="k_min = 20 is above the 9 regressor rows that NARX order na=3"):
        MoDModel(3, 1, 1, k_min=20).fit(u, y)  # Table 13's k_min = 20 on a record too short for it
    with pytest.raises(InputError, match="k_max = 756 is above the 11 regressor rows"):
        MoDModel(1, 1, 1, k_min=4, k_max=756).fit(u, y)  # Table 13's k_max
