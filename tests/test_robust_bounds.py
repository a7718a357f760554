"""ETFE uncertainty bounds (thesis (4.1)-(4.2) and (4.23)-(4.35)), crident.robust.bounds.

The Fisher quantiles are checked against their closed form, and the bound against its own claim: over many
noise realisations of a known plant, the fraction of elements with |P - P~|^2 <= rho is 1 - gamma.
"""

from __future__ import annotations

import numpy as np
import pytest

from crident.errors import InputError
from crident.robust.bounds import etfe_bound, fisher_quantile, siso_circle


def test_fisher_quantiles_match_the_closed_form():
    # F(2, d) has the closed form (d/2) (gamma^(-2/d) - 1) for the 1 - gamma quantile
    for d in (2, 4, 26, 120, 1000):
        assert fisher_quantile(0.95, 2, d) == pytest.approx(d / 2 * (0.05 ** (-2 / d) - 1), rel=1e-10)
    assert fisher_quantile(0.95, 2, 120) == pytest.approx(3.072, abs=5e-4)  # "<= 3" in the text is inexact
    assert fisher_quantile(0.95, 2, 2) == pytest.approx(19.0, abs=1e-9)


def _experiments(rng, h, Ns, cycles, bins, sigma):
    """Two experiments of a 2x2 FIR plant (periodic steady state by circular convolution); experiment n1 drives
    input n1 with a random-phase multisine on ``bins``; white output noise of std ``sigma``."""
    p, m, _ = h.shape
    H = np.fft.fft(h, Ns, axis=2)  # (p, m, Ns)
    out = []
    for n1 in range(m):
        Uk = np.zeros(Ns, complex)
        Uk[bins] = np.exp(2j * np.pi * rng.random(bins.size))
        Uk[-bins] = np.conj(Uk[bins])
        u1 = np.fft.ifft(Uk).real
        u = np.zeros((Ns, m))
        u[:, n1] = u1
        y1 = np.fft.ifft(H[:, n1, :] * np.fft.fft(u1)[None], axis=1).real.T  # (Ns, p)
        U = np.tile(u, (cycles, 1))
        Y = np.tile(y1, (cycles, 1)) + sigma * rng.standard_normal((cycles * Ns, p))
        out.append((U, Y))
    return out, H


@pytest.mark.parametrize("cycles", [3, 6])
def test_the_bound_covers_the_true_plant_with_the_stated_probability(cycles):
    rng = np.random.default_rng(0)
    Ns, bins = 64, np.arange(1, 31, 3)
    h = rng.standard_normal((2, 2, 5))
    hits, total = 0, 0
    joint_hits, joint_total = 0, 0
    for _ in range(300):
        exps, H = _experiments(rng, h, Ns, cycles, bins, sigma=0.05)
        b = etfe_bound(exps, Ns, bins, confidence=0.95)
        true = np.moveaxis(H[:, :, bins], 2, 0)  # (lines, p, m)
        err2 = np.abs(true - b.P) ** 2
        hits += int(np.sum(err2 <= b.rho))
        total += err2.size
        smax = np.linalg.norm(true - b.P, 2, axis=(1, 2))
        joint_hits += int(np.sum(smax <= b.eps))
        joint_total += smax.size
    assert b.complete.all() and b.dof == 2 * (cycles - 1)
    assert hits / total == pytest.approx(0.95, abs=0.01)  # with F(2, inf) = 3 the coverage would be ~0.85
    assert joint_hits / joint_total >= b.probability  # (4.35) holds with at least (1 - gamma)^(p m)


def test_siso_circle_is_the_one_element_bound():
    rng = np.random.default_rng(1)
    Ns, bins, cycles = 32, np.array([1, 3, 5, 7]), 4
    h = rng.standard_normal((1, 1, 3))
    exps, _H = _experiments(rng, h, Ns, cycles, bins, sigma=0.1)
    b = etfe_bound(exps, Ns, bins)
    u, y = exps[0]
    Y = np.fft.fft(y[:, 0].reshape(cycles, Ns), axis=1)[:, bins]
    U = np.fft.fft(u[:Ns, 0])[bins]
    noise = np.sum(np.abs(Y - Y.mean(axis=0)) ** 2, axis=0) / (Ns * (cycles - 1))  # |W^|^2 of (4.33)
    eps, lm = siso_circle(b.P[:, 0, 0], noise, np.abs(U) ** 2 / Ns, cycles, nu=2 * (cycles - 1))
    np.testing.assert_allclose(eps, np.sqrt(b.rho[:, 0, 0]), rtol=1e-12)
    np.testing.assert_allclose(eps, b.eps, rtol=1e-12)
    np.testing.assert_allclose(lm, eps / np.abs(b.P[:, 0, 0]), rtol=1e-12)


def test_unexcited_elements_are_undefined():
    rng = np.random.default_rng(2)
    Ns = 32
    exps, _ = _experiments(rng, rng.standard_normal((2, 2, 2)), Ns, 3, np.array([2, 4]), 0.01)
    b = etfe_bound(exps, Ns, np.array([2, 3, 4]))
    assert b.complete.tolist() == [True, False, True]
    assert np.all(np.isnan(b.rho[1])) and b.eps[1] == 0.0


def test_bounds_bad_input():
    rng = np.random.default_rng(3)
    exps, _ = _experiments(rng, rng.standard_normal((1, 1, 2)), 16, 3, np.array([1, 2]), 0.01)
    with pytest.raises(InputError, match="whole number of periods"):
        etfe_bound(exps, 15, [1])
    with pytest.raises(InputError, match="at least 2"):
        etfe_bound(exps, 16, [1], skip=2)
    with pytest.raises(InputError, match="indices"):
        etfe_bound(exps, 16, [8])
    with pytest.raises(InputError, match="confidence"):
        etfe_bound(exps, 16, [1], confidence=1.5)
    with pytest.raises(InputError, match="input_spectrum"):
        siso_circle([1.0], [1.0], [0.0], 2, 2)
    with pytest.raises(InputError, match="n_cycle"):
        siso_circle([1.0], [1.0], [1.0], 0, 2)
