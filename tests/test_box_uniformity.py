"""signals.uniformity.box_uniformity: the uniformity metrics of outputs in the box [-C, C) (5.18), clipped."""

from __future__ import annotations

import numpy as np
import pytest

from crident.errors import InputError
from crident.signals.uniformity import box_uniformity, l2_star_discrepancy, uniformity_metrics


def test_box_uniformity_is_the_clipped_unit_box_metrics() -> None:
    rng = np.random.default_rng(4)
    C = np.array([0.5, 2.0])
    y = rng.uniform(-1.0, 1.0, (200, 2)) * C * 1.2  # some samples leave the box
    m = box_uniformity(y, C, L=3, cells=5)
    outside = int(np.sum((np.abs(y) > C).any(axis=1)))
    assert outside > 0 and m["outside"] == outside and m["box"] == C.tolist()
    x = np.clip((y + C) / (2 * C), 0.0, 1.0)  # (5.18) by hand
    ref = uniformity_metrics(x, L=3, cells=5)
    for k, v in ref.items():
        assert m[k] == v, k
    assert m["l2_star"] == pytest.approx(l2_star_discrepancy(x), rel=1e-15)
    inside = box_uniformity(0.5 * y / 1.2, 1.0)
    assert inside["outside"] == 0 and inside["box"] == 1.0 and inside["weyl_L"] == 6


def test_box_refused() -> None:
    with pytest.raises(InputError, match="C"):
        box_uniformity(np.zeros((10, 2)), -1.0)
