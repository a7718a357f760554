"""Signal metrics, correlations and spectra against direct numpy / scipy computations."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from crident.signals.layouts import shifted
from crident.signals.metrics import (
    METRIC_KEYS,
    acf_se_bound,
    acf_variance_bound,
    autocorrelation,
    ccf_se_bound,
    ccf_variance_bound,
    crest_factor,
    cross_power_spectrum,
    crosscorrelation,
    friendliness_index,
    max_move,
    pips,
    power_spectrum,
    signal_metrics,
    snr_db,
)
from crident.signals.synthesis import random_phases, synthesize


@pytest.fixture
def x2() -> np.ndarray:
    rng = np.random.default_rng(42)
    return rng.normal(size=(50, 3)) + np.array([0.0, 0.5, -2.0])


def test_crest_factor_and_pips_direct(x2: np.ndarray) -> None:
    for c in range(3):
        col = x2[:, c]
        cf = max(abs(v) for v in col) / np.sqrt(sum(v * v for v in col) / col.size)
        assert crest_factor(x2)[c] == pytest.approx(cf, rel=1e-13)
        rms2, mean = np.mean(col**2), np.mean(col)
        ref = 200 * np.sqrt(rms2 - mean**2) / (col.max() - col.min())
        assert pips(x2)[c] == pytest.approx(ref, rel=1e-13)
    assert isinstance(crest_factor(x2[:, 0]), float)
    assert crest_factor(x2[:, 0]) == pytest.approx(crest_factor(x2)[0])


def test_binary_signal_and_sine() -> None:
    b = np.array([1.0, -1, -1, 1, 1, 1, -1, -1])
    assert crest_factor(b) == pytest.approx(1.0)
    assert pips(b) == pytest.approx(100.0)
    k = np.arange(400)
    s = np.cos(2 * np.pi * 3 * k / 400)
    assert crest_factor(s) == pytest.approx(np.sqrt(2))
    assert pips(s) == pytest.approx(100 / np.sqrt(2))
    assert np.isnan(crest_factor(np.zeros(5)))
    assert np.isnan(pips(np.full(5, 2.0)))


def test_max_move_includes_wrap_around_step() -> None:
    ramp = np.linspace(0.0, 1.0, 11)  # steps of 0.1, wrap step 1.0 -> 0.0
    assert max_move(ramp) == pytest.approx(1.0)
    assert np.max(np.abs(np.diff(ramp))) == pytest.approx(0.1)  # non-periodic value would be 0.1
    x = np.column_stack([ramp, ramp[::-1] * 3])
    np.testing.assert_allclose(max_move(x), [1.0, 3.0])


def test_max_move_direct(x2: np.ndarray) -> None:
    N = x2.shape[0]
    ref = [max(abs(x2[k, c] - x2[k - 1, c]) for k in range(N)) for c in range(3)]  # k-1 = -1 wraps
    np.testing.assert_allclose(max_move(x2), ref, rtol=1e-14)


def test_friendliness_index() -> None:
    u = np.array([0.0, 0, 1, 1, 1, -1, -1, 0.0])  # transitions at k = 2, 5, 7 -> n_T = 3, N - 1 = 7
    assert friendliness_index(u) == pytest.approx(100 * (1 - 3 / 7))
    assert friendliness_index(u, periodic=True) == pytest.approx(100 * (1 - 3 / 8))  # wrap 0 -> 0
    assert friendliness_index(np.ones(10)) == pytest.approx(100.0)
    assert friendliness_index(np.arange(10.0)) == pytest.approx(0.0)
    assert friendliness_index(u + 1e-9 * np.arange(8), tol=1e-6) == pytest.approx(100 * (1 - 3 / 7))


def test_signal_metrics(x2: np.ndarray) -> None:
    ms = signal_metrics(x2)
    assert len(ms) == 3 and all(tuple(m) == METRIC_KEYS for m in ms)
    for c, m in enumerate(ms):
        assert m["max"] == x2[:, c].max() and m["min"] == x2[:, c].min()
        assert m["CF"] == pytest.approx(crest_factor(x2)[c])
        assert m["max_dx"] == pytest.approx(max_move(x2)[c])
        assert m["f"] == pytest.approx(0.0)
    assert len(signal_metrics(x2[:, 1])) == 1


# ------------------------------------------------------------------------------ correlation
def test_autocorrelation_direct_and_fft(x2: np.ndarray) -> None:
    N = x2.shape[0]
    r = autocorrelation(x2, lags=10)
    assert r.shape == (11, 3)
    np.testing.assert_allclose(r[0], 1.0)
    for c in range(3):
        b = x2[:, c] - x2[:, c].mean()
        direct = [sum(b[k] * b[(k - t) % N] for k in range(N)) / np.sum(b**2) for t in range(11)]
        np.testing.assert_allclose(r[:, c], direct, rtol=1e-12)
        B = np.fft.fft(b)
        via_fft = np.real(np.fft.ifft(np.abs(B) ** 2))[:11] / np.sum(b**2)
        np.testing.assert_allclose(r[:, c], via_fft, atol=1e-12)
    np.testing.assert_allclose(autocorrelation(x2[:, 0], lags=[-3, 3]), r[[3, 3], 0], rtol=1e-12)


def test_crosscorrelation_direct_and_delay() -> None:
    rng = np.random.default_rng(1)
    y = rng.normal(size=64)
    x = np.roll(y, 9) + 0.1 * rng.normal(size=64)  # x(k) ~ y(k - 9)
    r = crosscorrelation(x, y, lags=np.arange(-20, 21))
    assert np.arange(-20, 21)[np.argmax(r)] == 9
    a, b = x - x.mean(), y - y.mean()
    den = np.sqrt(np.sum(a**2) * np.sum(b**2))
    direct = [sum(a[k] * b[(k - t) % 64] for k in range(64)) / den for t in range(-20, 21)]
    np.testing.assert_allclose(r, direct, rtol=1e-12)
    # scipy: linear correlation of x with two periods of y gives the circular one
    full = scipy.signal.correlate(np.concatenate([a, a]), b, mode="valid")[:64] / den  # sum a(k+t) b(k)
    np.testing.assert_allclose(crosscorrelation(x, y, lags=np.arange(64)), full, atol=1e-12)
    assert np.all(np.abs(crosscorrelation(y, y, lags=30)) <= 1 + 1e-12)


def test_shifted_multisine_crosscorrelation_equals_delayed_autocorrelation() -> None:
    L = shifted(2, 120, 1.0, 20, D=60)
    x = synthesize(L, random_phases(L, seed=0))
    lags = np.arange(0, 40)
    cross = crosscorrelation(x[:, 1], x[:, 0], lags=lags + 60)
    np.testing.assert_allclose(cross, autocorrelation(x[:, 0], lags), atol=1e-12)


def test_correlation_bounds() -> None:
    assert acf_variance_bound(400) == pytest.approx(1 / 400)  # (2.105)
    assert acf_se_bound(400) == pytest.approx(3 / 20)  # (2.106)
    assert ccf_variance_bound(400, 100) == pytest.approx(3 / 300)  # (2.107)
    assert ccf_se_bound(400, 300) == pytest.approx(3 / 10)  # (2.108)
    np.testing.assert_allclose(ccf_se_bound(100, [1, 19, 64]), 3 / np.sqrt([99, 81, 36]))
    # white noise: its sample autocorrelation at k > 0 stays inside the 99% bound nearly always
    rng = np.random.default_rng(3)
    e = rng.normal(size=2000)
    r = autocorrelation(e, lags=50)[1:]
    assert np.mean(np.abs(r) <= acf_se_bound(2000)) == 1.0
    for bad in [lambda: ccf_se_bound(100, 0), lambda: ccf_variance_bound(100, 100), lambda: acf_se_bound(1)]:
        with pytest.raises(ValueError, match=r"k \(lag\)|N \(number of samples\)"):
            bad()


# --------------------------------------------------------------------------------- spectra
def test_power_spectrum_of_cosines_and_scipy() -> None:
    N, T = 90, 2.0
    k = np.arange(N)
    x = 1.5 * np.cos(2 * np.pi * 4 * k / N + 0.3) + 0.2 * np.cos(2 * np.pi * 11 * k / N - 1.0)
    w, P = power_spectrum(x, T)
    np.testing.assert_allclose(w, 2 * np.pi * np.arange(N // 2 + 1) / (N * T))
    # (2.14): A = lambda sqrt(2 alpha) gives Phi = lambda^2 alpha N / 2 = N A^2 / 4
    assert P[4] == pytest.approx(N * 1.5**2 / 4) and P[11] == pytest.approx(N * 0.2**2 / 4)
    assert np.max(np.delete(P, [4, 11])) < 1e-20
    f, Pxx = scipy.signal.periodogram(x, fs=1 / T, window="boxcar", detrend=False, scaling="spectrum")
    np.testing.assert_allclose(P[1:-1], Pxx[1:-1] * N / 2, rtol=1e-10, atol=1e-20)
    np.testing.assert_allclose(2 * np.pi * f, w)


def test_cross_power_spectrum() -> None:
    rng = np.random.default_rng(9)
    x = rng.normal(size=(64, 2))
    y = rng.normal(size=(64, 2))
    w, Pxy = cross_power_spectrum(x, y, 1.0)
    np.testing.assert_allclose(Pxy, np.fft.rfft(x, axis=0) * np.conj(np.fft.rfft(y, axis=0)) / 64)
    _, Pxx = cross_power_spectrum(x, x, 1.0)
    np.testing.assert_allclose(Pxx.real, power_spectrum(x, 1.0)[1], rtol=1e-12)
    _, Pcsd = scipy.signal.csd(x[:, 0], y[:, 0], fs=1.0, window="boxcar", nperseg=64, detrend=False,
                               scaling="spectrum")
    np.testing.assert_allclose(np.conj(Pxy[1:-1, 0]), Pcsd[1:-1] * 64 / 2, rtol=1e-10, atol=1e-12)
    # a shifted pair has cross power equal to the auto power in magnitude (Section 6.3, Figure 26)
    L = shifted(2, 80, 1.0, 10, D=40)
    u = synthesize(L, random_phases(L, seed=1))
    _, Pu = power_spectrum(u, 1.0)
    _, Pc = cross_power_spectrum(u[:, 1], u[:, 0], 1.0)
    np.testing.assert_allclose(np.abs(Pc), Pu[:, 0], atol=1e-9)


def test_snr_db() -> None:
    rng = np.random.default_rng(0)
    n = rng.normal(size=(500, 2))
    s = np.column_stack([10 * rng.normal(size=500) + 7.0, rng.normal(size=500)])
    ref = 10 * np.log10(np.var(s, axis=0) / np.var(n, axis=0))
    np.testing.assert_allclose(snr_db(s, n), ref)
    assert snr_db(3 * n[:, 0], n[:, 0]) == pytest.approx(20 * np.log10(3))


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: crest_factor(np.zeros((3, 2, 2))), r"x must have shape \(N,\) or \(N, channels\)"),
        (lambda: pips(np.array([1.0])), r"at least 2 samples"),
        (lambda: max_move(np.array([1.0, np.nan])), r"x must be finite"),
        (lambda: crosscorrelation(np.ones(5), np.ones(6)), r"same length"),
        (lambda: crosscorrelation(np.ones((5, 2)), np.ones((5, 2))), r"must be 1-D"),
        (lambda: autocorrelation(np.arange(5.0), lags=-1), r"lags must be an integer >= 0"),
        (lambda: autocorrelation(np.ones(5)), r"constant\) channel"),
        (lambda: power_spectrum(np.arange(5.0), T=0.0), r"T \(sampling time, minutes\)"),
        (lambda: cross_power_spectrum(np.ones(4), np.ones(5), 1.0), r"same shape"),
        (lambda: snr_db(np.arange(4.0), np.ones(4)), r"noise must have nonzero variance"),
        (lambda: friendliness_index(np.arange(4.0), tol=-1), r"tol must be >= 0"),
    ],
)
def test_metric_refusals(call, match) -> None:
    with pytest.raises(ValueError, match=match):
        call()
