"""Tests of the gamma range of the modified zippered spectrum (2.76)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crident.reproduce.gamma_ranges import reproduce
from crident.signals.gamma import (
    gamma_range,
    gamma_range_envelope,
    low_gain_direction,
    output_gammas,
    scaled_direction,
)
from crident.signals.layout import Layout, Line

K0 = np.array([[87.8, -86.4], [108.2, -109.6]])  # Model0 gain (2.47)
K_WM = np.array([[-35.18, 37.60], [-26.09, 28.55]])  # Weischedel-McAvoy estimate (2.133)
K_S2 = np.array([[1.4636, -1.4625], [0.9832, -1.0328]])  # Jacobsen-Skogestad stage 2 (4.117)
K_S3 = np.array([[0.785, -0.771], [0.966, -0.978]])  # Jacobsen-Skogestad stage 3a (4.120)


# ----------------------------------------------------------------- thesis ranges
def test_278_model0_exact_low_gain_direction() -> None:
    # (2.78): 56.68 <= gamma <= 88.60; ours 56.6777, 88.6016 -> equal at the printed 2 decimals.
    lo, hi = gamma_range(K0, low_gain_direction(K0))
    assert abs(lo - 56.68) <= 0.005 and abs(hi - 88.60) <= 0.005


def test_279_model0_11_direction() -> None:
    # (2.79): 62.21 <= gamma <= 77.78; ours 62.2123, 77.7841 -> equal at 2 decimals.
    lo, hi = gamma_range(K0, [1.0, 1.0])
    assert abs(lo - 62.21) <= 0.005 and abs(hi - 77.78) <= 0.005
    # gamma = 64.5 used in the thesis (Section 5.2.3) lies in the range
    assert lo < 64.5 < hi


def test_2134_weischedel_mcavoy() -> None:
    # (2.134): 11.08 <= gamma <= 15.03 with d = [1 1]; ours 11.0944, 15.0289.  K (2.133) is printed
    # to 2 decimals; the thesis values lie inside the spread that this rounding causes.
    lo, hi = gamma_range(K_WM, [1.0, 1.0])
    assert abs(lo - 11.08) <= 0.02 and abs(hi - 15.03) <= 0.005
    (l0, l1), (h0, h1) = gamma_range_envelope(K_WM, [1.0, 1.0], half_width=0.005)
    assert l0 <= 11.08 <= l1 and h0 <= 15.03 <= h1
    # gamma = 15 used for Figure 38 lies in the range
    assert lo < 15.0 < hi


def test_4122_stage3a() -> None:
    # (4.122): 54.25 <= gamma <= 84.65; ours 54.0725, 84.4036 (0.3 % low), inside the spread caused
    # by K (4.120) printed to 3 decimals (the low-gain output ~0.01 is very sensitive to it).
    lo, hi = gamma_range(K_S3)
    assert abs(lo - 54.25) / 54.25 < 0.005 and abs(hi - 84.65) / 84.65 < 0.005
    (l0, l1), (h0, h1) = gamma_range_envelope(K_S3, half_width=0.0005)
    assert l0 <= 54.25 <= l1 and h0 <= 84.65 <= h1


def test_4119_stage2_known_scale_mismatch() -> None:
    # (4.119): 29.9906 <= gamma <= 63.1574; ours 29.5121, 62.1792: 1.6 % low at both ends, outside
    # the rounding spread of K (4.117).  The ratio lo/hi agrees to 0.1 %, so only a common scale
    # differs (different gain or uncorrelated amplitudes in the thesis' computation).
    lo, hi = gamma_range(K_S2)
    assert 0.98 < lo / 29.9906 < 0.99 and 0.98 < hi / 63.1574 < 0.99
    assert abs((lo / hi) / (29.9906 / 63.1574) - 1.0) < 1e-3
    (l0, l1), (h0, h1) = gamma_range_envelope(K_S2, half_width=0.00005)
    assert not (l0 <= 29.9906 <= l1)
    # a uniform uncorrelated amplitude of 1.016 reproduces both ends to 0.05 % (gamma is linear in A)
    lo2, hi2 = gamma_range(K_S2, uncorrelated_amplitude=1.016)
    assert abs(lo2 / 29.9906 - 1) < 5e-4 and abs(hi2 / 63.1574 - 1) < 5e-4


def test_naive_amplitude_rule_is_not_the_thesis_rule() -> None:
    # the naive (2.76) reading -- per output, [min_c, max_c] |K_jc| / |(K v)_j| with unit v -- gives
    # intervals that do not contain the thesis end points; the rule implemented does.
    v = low_gain_direction(K0)
    ratio = np.abs(K0) / np.abs(K0 @ v)[:, None]
    assert not (ratio.min() <= 56.68 <= ratio.max())


def test_reproduce_rows_and_files(tmp_path) -> None:
    rows = reproduce(tmp_path)
    assert [r["equation"] for r in rows] == ["(2.78)", "(2.79)", "(2.134)", "(4.119)", "(4.122)"]
    for r in rows:
        assert r["abs_diff"] == pytest.approx(
            [abs(r["ours"][0] - r["thesis"][0]), abs(r["ours"][1] - r["thesis"][1])]
        )
        assert r["ours"][0] <= r["ours"][1]
    assert [r["within_envelope"] for r in rows] == [None, None, True, False, True]
    data = json.loads((tmp_path / "gamma_ranges.json").read_text())
    assert data[0]["thesis"] == [56.68, 88.60]
    assert "(4.122)" in (tmp_path / "gamma_ranges.md").read_text()


# ------------------------------------------------------------------- properties
def _output_powers(K: np.ndarray, d: np.ndarray, gamma: float, A: np.ndarray) -> np.ndarray:
    """Output line powers |Y_j(i)|^2 at harmonics 1, 2 (uncorrelated) and 3 (correlated)."""
    dt = scaled_direction(d)
    off = np.angle(dt) - np.angle(dt[0])
    lines = (
        Line(1, "primary", (0,), (float(A[0]),), (0.0,)),
        Line(2, "primary", (1,), (float(A[1]),), (0.0,)),
        Line(3, "correlated", (0, 1), tuple(float(x) for x in gamma * np.abs(dt)), tuple(off)),
    )
    lay = Layout(Ns=30, T=1.0, channels=2, lines=lines)
    u = lay.synthesize(phases=np.array([0.3, -1.1, 0.7]))
    y = u @ K.T  # static gain: y(k) = K u(k)
    Y = np.fft.rfft(y, axis=0)
    return np.abs(Y[[1, 2, 3]]) ** 2  # shape (3, n outputs)


@pytest.mark.parametrize(
    ("K", "d"), [(K0, None), (K0, [1.0, 1.0]), (K_WM, [1.0, 1.0]), (K_S3, None), (K_S2, [-0.7125, -0.7017])]
)
def test_inequality_276_holds_at_the_range_ends(K: np.ndarray, d: list[float] | None) -> None:
    # Synthesised signal through K: at gamma = gamma_j, output j's correlated line power is the
    # geometric mean (dB centre) of its uncorrelated line powers, so (2.76) holds for output j.
    d = low_gain_direction(K) if d is None else np.asarray(d)
    A = np.array([1.0, 1.0])
    g = output_gammas(K, d)
    lo, hi = gamma_range(K, d)
    assert {lo, hi} == {float(g.min()), float(g.max())}
    for j, gj in enumerate(g):
        P = _output_powers(K, d, float(gj), A)[:, j]
        assert P[2] == pytest.approx(np.sqrt(P[0] * P[1]), rel=1e-9)
        assert min(P[0], P[1]) <= P[2] * (1 + 1e-12) and P[2] <= max(P[0], P[1]) * (1 + 1e-12)
    # below gamma_min no output reaches its centre, above gamma_max every output exceeds it
    P_lo = _output_powers(K, d, 0.5 * lo, A)
    assert np.all(P_lo[2] < np.sqrt(P_lo[0] * P_lo[1]))
    P_hi = _output_powers(K, d, 2.0 * hi, A)
    assert np.all(P_hi[2] > np.sqrt(P_hi[0] * P_hi[1]))


def test_invariances() -> None:
    d = np.array([1.0, 0.8])
    base = gamma_range(K0, d)
    # direction norm and sign do not matter; a common phase does not either
    assert gamma_range(K0, 7.0 * d) == pytest.approx(base)
    assert gamma_range(K0, -d) == pytest.approx(base)
    assert gamma_range(K0, np.exp(0.4j) * d) == pytest.approx(base)
    # gamma is a ratio: K scale invariant, linear in the uncorrelated amplitude
    assert gamma_range(3.0 * K0, d) == pytest.approx(base)
    assert gamma_range(K0, d, uncorrelated_amplitude=2.0) == pytest.approx(2.0 * np.array(base))
    # per-channel amplitudes enter as their geometric mean (2 x 0.5 -> 1)
    assert gamma_range(K0, d, uncorrelated_amplitude=[2.0, 0.5]) == pytest.approx(base)
    # centres are ordered harmonic <= geometric <= arithmetic
    h = gamma_range(K0, d, center="harmonic")
    a = gamma_range(K0, d, center="arithmetic")
    assert h[0] <= base[0] <= a[0] and h[1] <= base[1] <= a[1]


def test_low_gain_direction_matches_248() -> None:
    v = low_gain_direction(K0)
    # second column of V in (2.48): [-0.7077, -0.7066]
    assert v == pytest.approx([-0.7077, -0.7066], abs=1e-4)
    assert np.linalg.norm(v) == pytest.approx(1.0)
    s = np.linalg.svd(K0, compute_uv=False)
    assert np.linalg.norm(K0 @ v) == pytest.approx(s[-1])  # 1.3914 in (2.48)
    # (2.80): K v = [-1.0866, 0.8691]
    assert K0 @ v == pytest.approx([-1.0866, 0.8691], abs=1e-4)
    # sign rule: first nonzero component negative, also for a flipped matrix and a zero first entry
    assert low_gain_direction(-K0)[0] < 0
    w = low_gain_direction(np.array([[5.0, 0.0], [0.0, 1.0]]))
    assert w == pytest.approx([0.0, -1.0])
    # complex K: first component real negative
    vc = low_gain_direction(K0 * np.exp(0.3j) + 1j * np.eye(2))
    assert abs(vc[0].imag) < 1e-12 and vc[0].real < 0


def test_scaled_direction() -> None:
    assert scaled_direction([1.0, 1.0]) == pytest.approx([1.0, 1.0])
    assert np.linalg.norm(scaled_direction([0.3, -2.0, 1.0])) == pytest.approx(np.sqrt(3.0))


# ------------------------------------------------------------------- input errors
@pytest.mark.parametrize(
    ("K", "d", "match"),
    [
        ([1.0, 2.0], [1.0, 1.0], "K must be a non-empty 2-D"),
        (np.zeros((0, 2)), [1.0, 1.0], "K must be a non-empty 2-D"),
        ([[1.0, np.nan], [1.0, 2.0]], [1.0, 1.0], "K must contain only finite"),
        ([["a", "b"], ["c", "d"]], [1.0, 1.0], "K must be a numeric"),
        (K0, [1.0, 1.0, 1.0], "direction must have length m = K.shape\\[1\\] = 2"),
        (K0, [0.0, 0.0], "direction must be nonzero"),
        (K0, [np.inf, 1.0], "direction must contain only finite"),
        ([[1.0, -1.0], [2.0, 1.0]], [1.0, 1.0], "output 0 is not excited"),
    ],
)
def test_gamma_range_input_errors(K: object, d: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gamma_range(K, d)


def test_option_errors() -> None:
    with pytest.raises(ValueError, match="uncorrelated_amplitude must be finite and > 0"):
        gamma_range(K0, [1.0, 1.0], uncorrelated_amplitude=[1.0, 0.0])
    with pytest.raises(ValueError, match="uncorrelated_amplitude must be a scalar or have length m = 2"):
        gamma_range(K0, [1.0, 1.0], uncorrelated_amplitude=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="center must be one of"):
        gamma_range(K0, [1.0, 1.0], center="median")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="half_width must be finite and >= 0"):
        gamma_range_envelope(K0, half_width=-1.0)
    with pytest.raises(ValueError, match="at most 9 entries"):
        gamma_range_envelope(np.ones((3, 4)), half_width=0.1)
    with pytest.raises(ValueError, match="K must be a non-empty 2-D"):
        low_gain_direction([1.0, 2.0])
