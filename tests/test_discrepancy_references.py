"""The discrepancy references of crident.signals.uniformity: the wrap-around L2 discrepancy against scipy and
against its Fourier expansion in the Weyl sums (an independent pairwise-kernel computation), the L2-star
against a brute-force integral on a small set, the closed-form expectations of uniform random points against
Monte Carlo, and the Weyl shells against the largest Weyl sum."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import qmc

from crident.errors import InputError
from crident.signals.uniformity import (
    l2_star_discrepancy,
    largest_weyl_sum,
    uniform_expectations,
    weyl_set,
    weyl_shells,
    wraparound_l2_discrepancy,
    wraparound_split,
    wraparound_weights,
)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_wraparound_equals_scipy(p: int) -> None:
    x = np.random.default_rng(p).random((40, p))
    assert wraparound_l2_discrepancy(x) ** 2 == pytest.approx(qmc.discrepancy(x, method="WD"), rel=1e-10)


def test_wraparound_split_is_the_truncated_kernel() -> None:
    """The Weyl-sum part over W(L) equals the pairwise kernel with B_2 truncated at |h| <= L (a different
    computation), the rest lies within the tail weights, and the weights sum to (3/2)^p - (4/3)^p."""
    x = np.random.default_rng(3).random((30, 2))
    for L in (1, 3, 8):
        sp = wraparound_split(x, L)
        d = x[:, None, :] - x[None, :, :]
        h = np.arange(1, L + 1)
        b2 = np.sum(np.cos(2 * np.pi * h * d[..., None]) / (np.pi**2 * h**2), axis=-1)
        kernel = np.mean(np.prod(4.0 / 3.0 + b2, axis=2)) - (4.0 / 3.0) ** 2
        assert sp["in_W"] == pytest.approx(kernel, rel=1e-10)
        assert 0.0 <= sp["beyond_W"] <= sp["beyond_W_bound"]
        assert sp["total"] == pytest.approx(wraparound_l2_discrepancy(x) ** 2, rel=1e-14)
        w = wraparound_weights(weyl_set(L, 2))
        assert sp["beyond_W_bound"] == pytest.approx(1.5**2 - (4 / 3) ** 2 - w.sum(), rel=1e-12)
    # the expansion converges to the closed form as L grows (the tail falls like 1 / L)
    assert wraparound_split(x, 100)["beyond_W"] < 0.2 * wraparound_split(x, 4)["beyond_W"]
    assert wraparound_split(x, 100)["share_in_W"] > 0.99


def test_l2_star_against_brute_force_integral() -> None:
    """Warnock's formula against the integral of (F_N(a) - a1 a2)^2 over a fine midpoint grid of anchors."""
    x = np.random.default_rng(5).random((7, 2))
    m = 800
    a = (np.arange(m) + 0.5) / m
    A1, A2 = np.meshgrid(a, a, indexing="ij")
    F = np.mean((x[:, 0][:, None, None] < A1) & (x[:, 1][:, None, None] < A2), axis=0)
    brute = np.sqrt(np.mean((F - A1 * A2) ** 2))
    assert l2_star_discrepancy(x) == pytest.approx(brute, rel=2e-3)


def test_uniform_expectations_against_monte_carlo() -> None:
    """The closed forms are the means of the squared discrepancies of seeded uniform sets (4 standard errors);
    the L2-star one differs from the wrap-around one, so the test tells them apart."""
    N, p, reps = 12, 2, 3000
    rng = np.random.default_rng(11)
    l2 = np.empty(reps)
    wd = np.empty(reps)
    for i in range(reps):
        x = rng.random((N, p))
        l2[i] = l2_star_discrepancy(x) ** 2
        wd[i] = wraparound_l2_discrepancy(x) ** 2
    e = uniform_expectations(N, p)
    assert abs(l2.mean() - e["l2_star_sq"]) <= 4 * l2.std() / np.sqrt(reps)
    assert abs(wd.mean() - e["wraparound_sq"]) <= 4 * wd.std() / np.sqrt(reps)
    assert e["l2_star_sq"] == pytest.approx((1 / 4 - 1 / 9) / N) and e["l2_star_rms"] ** 2 == e["l2_star_sq"]
    with pytest.raises(InputError, match="N"):
        uniform_expectations(0, 2)


def test_weyl_shells_running_max_is_largest_weyl_sum() -> None:
    x = np.random.default_rng(2).random((25, 2))
    sh = weyl_shells(x, 5)
    assert len(sh) == 5
    np.testing.assert_allclose(np.maximum.accumulate(sh), [largest_weyl_sum(x, L) for L in range(1, 6)],
                               rtol=1e-14)
    # a set balanced on the first shell: the 5 x 5 grid's sums vanish for every |l_c| < 5 ...
    g = (np.stack(np.meshgrid(np.arange(5), np.arange(5)), -1).reshape(-1, 2) + 0.5) / 5
    sh = weyl_shells(g, 5)
    assert max(sh[:4]) < 1e-12 and sh[4] == pytest.approx(1.0)  # ... and |S(5, 0)| = 1


def test_weights_refuse_the_zero_vector() -> None:
    with pytest.raises(InputError, match="zero vector"):
        wraparound_weights(np.array([[0, 0], [1, 0]]))
