"""Measurement noise at a prescribed SNR (crident.signals.noise) and multi-cycle experiments.

The SNR is checked on the generated noise with crident.signals.metrics.snr_db (the same definition,
population variances over the reference rows).  Tolerance: the sample variance of N white Gaussian samples
has relative standard deviation sqrt(2 / (N - 1)); the sample ratio is allowed 5 of those (in dB,
10 log10(1 + 5 sqrt(2/(N-1)))), so a wrong scale (a factor 10 of power is 10 dB, amplitude vs power is a
factor 2 in dB) fails, while sampling error alone passes with probability 1 - 6e-7 per channel.
"""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import model0

from crident.errors import InputError
from crident.estimation import run_experiment
from crident.signals.metrics import snr_db
from crident.signals.noise import add_noise, measurement_noise, noise_std


def _tol_db(N: int) -> float:
    return 10.0 * np.log10(1.0 + 5.0 * np.sqrt(2.0 / (N - 1)))


def _clean(N: int = 4000) -> np.ndarray:
    t = np.arange(N)
    return np.column_stack([np.sin(2 * np.pi * t / 50.0), 3.0 * np.cos(2 * np.pi * t / 17.0) + 5.0])


@pytest.mark.parametrize("snr", [-10.0, 0.0, 20.0])
def test_snr_definition_holds_on_the_noise(snr: float) -> None:
    y = _clean()
    v = measurement_noise(y, snr, seed=1)
    got = snr_db(y, v)
    assert np.all(np.abs(got - snr) <= _tol_db(y.shape[0])), got
    # the standard deviation is std(y) 10^(-SNR/20), per channel (the offset 5 is not signal)
    np.testing.assert_allclose(noise_std(y, snr), np.std(y, axis=0) * 10 ** (-snr / 20), rtol=1e-14)


def test_per_channel_snr_exact_mode_and_reference_rows() -> None:
    y = _clean(1000)
    v = measurement_noise(y, [-10.0, 5.0], seed=2, reference=slice(500, None), exact=True)
    np.testing.assert_allclose(snr_db(y[500:], v[500:]), [-10.0, 5.0], atol=1e-10)
    assert v.shape == y.shape and np.all(v[:500] != 0)  # the whole record gets noise


def test_seeded_and_white() -> None:
    y = _clean(3000)
    a, b = measurement_noise(y, -10, seed=7), measurement_noise(y, -10, seed=7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, measurement_noise(y, -10, seed=8))
    yn, v = add_noise(y, -10, seed=7)
    assert np.array_equal(v, a) and np.array_equal(yn, y + a)
    # white: lag-1 autocorrelation within 5 / sqrt(N) of zero, mean within 5 sigma / sqrt(N)
    for c in range(2):
        x = a[:, c] - a[:, c].mean()
        assert abs(np.dot(x[1:], x[:-1]) / np.dot(x, x)) < 5 / np.sqrt(3000)
        assert abs(a[:, c].mean()) < 5 * a[:, c].std() / np.sqrt(3000)


def test_experiment_skips_the_first_cycle() -> None:
    P = model0()
    rng = np.random.default_rng(3)
    u = rng.choice([-1.0, 1.0], size=(60, 2))
    ex = run_experiment(P, u, cycles=3, skip=1, T=15.0)
    assert ex.u.shape == (120, 2) and (ex.period, ex.n_cycles, ex.T) == (60, (2,), 15.0)
    np.testing.assert_array_equal(ex.u, np.tile(u, (2, 1)))
    np.testing.assert_array_equal(ex.extra("noise"), 0.0)
    # after one period of Model0 (tau 75 = 5 samples of T = 15, 12 time constants) the record is periodic
    y_clean = ex.extra("y_clean")
    np.testing.assert_allclose(y_clean[:60], P.periodic_steady_state(u, 15.0), atol=1e-4 * np.abs(ex.y).max())
    y_sim, _ = P.simulate(np.tile(u, (3, 1)), 15.0)
    np.testing.assert_array_equal(y_clean, y_sim[60:])
    whole = run_experiment(P, u, cycles=3, skip=0, T=15.0)  # the transient kept: the whole run
    np.testing.assert_array_equal(whole.extra("y_clean"), y_sim)
    assert whole.cycles(skip=1).with_provenance(None) == ex.cycles(skip=0).with_provenance(None)  # the same data
    assert (whole.provenance["skip"], ex.provenance["skip"]) == (0, 1)  # made by different runs
    noisy = run_experiment(P, u, cycles=3, skip=1, snr_db=-10.0, seed=4, T=15.0)
    np.testing.assert_array_equal(noisy.extra("y_clean"), y_clean)
    np.testing.assert_array_equal(noisy.y, noisy.extra("y_clean") + noisy.extra("noise"))
    assert np.all(np.abs(snr_db(noisy.extra("y_clean"), noisy.extra("noise")) + 10.0) <= _tol_db(120))
    again = run_experiment(P, u, cycles=3, skip=1, snr_db=-10.0, seed=4, T=15.0)
    np.testing.assert_array_equal(again.y, noisy.y)


def test_refusals() -> None:
    y = _clean(100)
    with pytest.raises(InputError, match="snr_db must be finite"):
        measurement_noise(y, np.nan)
    with pytest.raises(InputError, match="p=2 entries"):
        measurement_noise(y, [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="zero variance in channel"):
        measurement_noise(np.ones((10, 2)), 0.0)
    with pytest.raises(InputError, match="at least 2 rows"):
        measurement_noise(y, 0.0, reference=slice(0, 1))
    P = model0()
    u = np.ones((10, 2))
    with pytest.raises(InputError, match="skip must be < cycles"):
        run_experiment(P, u, cycles=2, skip=2, T=15.0)
    with pytest.raises(InputError, match="skip must be an integer >= 0"):
        run_experiment(P, u, cycles=2, skip=-1, T=15.0)
    with pytest.raises(InputError, match="cycles must be an integer >= 1"):
        run_experiment(P, u, cycles=0, T=15.0)
    with pytest.raises(InputError, match=r"u_cycle must have shape \(Ns, m=2\)"):
        run_experiment(P, np.ones((10, 3)), T=15.0)
    with pytest.raises(InputError, match="T must be > 0"):
        run_experiment(P, u, T=-1.0)
