"""Box filling and own-bounding-box uniformity (crident.signals.uniformity): exact counts, affine invariance,
scipy's L2-star on the mapped set, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import qmc

from crident.errors import InputError
from crident.signals.uniformity import (
    box_filling,
    box_uniformity,
    l2_star_discrepancy,
    largest_weyl_sum,
    own_box_uniformity,
    uniformity_metrics,
)


def test_box_filling_exact_counts() -> None:
    # 20 points on (k + 0.5)/20 in x, all at 0.5 in y: 2 of 20 in each x band, none in the y bands
    x = np.column_stack([(np.arange(20) + 0.5) / 20, np.full(20, 0.5)])
    f = box_filling(x, 0.1)
    assert f["edge_shares"] == [[0.1, 0.1], [0.0, 0.0]]
    assert f["min_edge_share"] == 0.0
    np.testing.assert_allclose(f["extent"], [[0.025, 0.975], [0.5, 0.5]])
    # a point exactly on the band's boundary counts; a wider band counts more
    assert box_filling([[0.2, 0.8]], 0.2)["edge_shares"] == [[1.0, 0.0], [0.0, 1.0]]


def test_box_filling_uniform_set_near_band() -> None:
    x = qmc.Sobol(2, seed=1).random_base2(10)
    f = box_filling(x, 0.1)
    # a direct count, independent of the function's vectorisation
    for c in range(2):
        assert f["edge_shares"][c][0] == sum(1 for v in x[:, c] if v <= 0.1) / len(x)
        assert f["edge_shares"][c][1] == sum(1 for v in x[:, c] if v >= 0.9) / len(x)
    assert abs(f["min_edge_share"] - 0.1) < 0.01


def test_uniformity_metrics_carry_filling() -> None:
    x = np.random.default_rng(0).random((50, 2))
    m = uniformity_metrics(x)
    f = box_filling(x)
    assert m["edge_shares"] == f["edge_shares"] and m["min_edge_share"] == f["min_edge_share"]


def test_own_box_is_affine_invariant_and_equals_the_mapped_set() -> None:
    rng = np.random.default_rng(3)
    y = rng.normal(size=(80, 2)) * [0.003, 0.01] + [0.001, -0.002]
    m = own_box_uniformity(y, L=4, cells=5)
    x = (y - y.min(axis=0)) / (y.max(axis=0) - y.min(axis=0))
    assert m["l2_star"] == pytest.approx(qmc.discrepancy(x, method="L2-star"), rel=1e-10)
    S = np.exp(2j * np.pi * x @ np.array([[l1, l2] for l1 in range(-4, 5) for l2 in range(-4, 5)
                                          if (l1, l2) != (0, 0)]).T).mean(axis=0)
    assert m["largest_weyl_sum"] == pytest.approx(np.abs(S).max(), abs=1e-12)
    z = own_box_uniformity(7.0 * y - 3.0, L=4, cells=5)  # the same set, scaled and shifted
    for k in ("largest_weyl_sum", "l2_star", "occupancy", "min_edge_share"):
        assert z[k] == pytest.approx(m[k], abs=1e-12)
    np.testing.assert_allclose(m["bounds"], np.column_stack([y.min(axis=0), y.max(axis=0)]))
    # in the own box every axis reaches both edges
    assert all(e == [0.0, 1.0] for e in box_filling(x)["extent"])


def test_underfilled_fixed_box_scores_worse_than_own_box() -> None:
    # a uniform set over [-0.5, 0.5]^2 in the box C = 1 only fills its middle
    y = qmc.Sobol(2, seed=0).random_base2(8) - 0.5
    fixed, own = box_uniformity(y, 1.0), own_box_uniformity(y)
    assert fixed["min_edge_share"] == 0.0 and own["min_edge_share"] > 0.08
    assert own["l2_star"] < fixed["l2_star"]
    assert own["largest_weyl_sum"] < largest_weyl_sum(np.clip((y + 1.0) / 2.0, 0, 1), 6)
    assert l2_star_discrepancy((y + 1.0) / 2.0) == pytest.approx(fixed["l2_star"], rel=1e-12)


def test_refusals() -> None:
    with pytest.raises(InputError, match="band"):
        box_filling([[0.5, 0.5]], 0.6)
    with pytest.raises(InputError, match="band"):
        box_filling([[0.5, 0.5]], 0.0)
    with pytest.raises(InputError, match="unit box"):
        box_filling([[1.5, 0.5]])
    with pytest.raises(InputError, match="nonzero range"):
        own_box_uniformity([[0.1, 0.2], [0.1, 0.3]])
