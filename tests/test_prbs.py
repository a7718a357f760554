"""Tests of crident.signals.prbs: maximal-length LFSR sequences and multi-channel PRBS signals."""

from __future__ import annotations

import numpy as np
import pytest

from crident.signals.prbs import (
    NR_MAX,
    PRIMITIVE_TAPS,
    is_primitive,
    prbs_period,
    prbs_sequence,
    prbs_signal,
)


def _circular_autocorrelation(x: np.ndarray) -> np.ndarray:
    n = x.size
    return np.array([np.dot(x, np.roll(x, -lag)) for lag in range(n)]) / n


def test_table_covers_2_to_20_at_least():
    assert set(range(2, 21)) <= set(PRIMITIVE_TAPS)
    assert NR_MAX >= 20


@pytest.mark.parametrize("nr", sorted(PRIMITIVE_TAPS))
def test_every_tap_set_is_primitive(nr):
    assert is_primitive(nr)


def test_is_primitive_rejects_non_primitive_polynomials():
    # x^4 + x^2 + 1 = (x^2 + x + 1)^2 is reducible; x^4+x^3+x^2+x+1 is irreducible but of order 5
    assert not is_primitive(4, (4, 2))
    assert not is_primitive(4, (4, 3, 2, 1))
    assert is_primitive(4, (4, 1))  # the reciprocal of x^4 + x^3 + 1


@pytest.mark.parametrize("nr", range(2, 17))
def test_sequence_has_maximal_period(nr):
    """The register visits all 2^nr - 1 non-zero states: the first repeat of the sequence is at N."""
    n = 2**nr - 1
    s = prbs_sequence(nr)
    assert s.shape == (n,) and prbs_period(nr) == n
    assert set(np.unique(s)) == {-1.0, 1.0}
    # balance of an m-sequence: one more +1 than -1
    assert s.sum() == 1.0
    # no shorter period: the sequence differs from each of its proper cyclic shifts; checked via the
    # cyclic autocorrelation, which equals 1 only at lag 0 (a period p < N would give 1 at lag p)
    r = np.fft.ifft(np.abs(np.fft.fft(s)) ** 2).real / n
    assert r[0] == pytest.approx(1.0)
    np.testing.assert_allclose(r[1:], -1.0 / n, atol=1e-9)


@pytest.mark.parametrize("nr", [3, 5, 7])
def test_two_valued_autocorrelation_direct(nr):
    s = prbs_sequence(nr)
    r = _circular_autocorrelation(s)
    n = s.size
    assert r[0] == pytest.approx(1.0)
    np.testing.assert_allclose(r[1:], -1.0 / n)


def test_seed_gives_cyclic_shift_of_same_sequence():
    base = prbs_sequence(6)
    other = prbs_sequence(6, seed_state=0b101101)
    assert not np.array_equal(base, other)
    assert any(np.array_equal(np.roll(base, k), other) for k in range(base.size))


def test_bad_sequence_inputs():
    with pytest.raises(ValueError, match="nr"):
        prbs_sequence(1)
    with pytest.raises(ValueError, match="nr"):
        prbs_sequence(NR_MAX + 1)
    with pytest.raises(ValueError, match="nr"):
        prbs_sequence(4.5)
    with pytest.raises(ValueError, match="seed_state"):
        prbs_sequence(4, seed_state=0)
    with pytest.raises(ValueError, match="seed_state"):
        prbs_sequence(4, seed_state=16)


def test_signal_shape_hold_and_channel_delays():
    nr, k, m = 5, 16, 3  # Shell PRBS: 31 switch periods x 16 samples (T_sw = 64 min, T = 4 min)
    u = prbs_signal(nr, k, channels=m, D=166, amplitude=0.5)
    assert u.shape == (496, 3)
    assert set(np.unique(u)) == {-0.5, 0.5}
    base = u[:, 0]
    # each value is held for k samples
    np.testing.assert_array_equal(base.reshape(31, k), np.repeat(0.5 * prbs_sequence(nr)[:, None], k, 1))
    Ns = base.size
    for j in range(m):
        idx = (np.arange(Ns) - j * 166) % Ns
        np.testing.assert_array_equal(u[:, j], base[idx])


def test_signal_default_shift_is_Ns_over_m():
    u = prbs_signal(5, 16, channels=2)
    Ns = 496
    np.testing.assert_array_equal(u[:, 1], u[(np.arange(Ns) - Ns // 2) % Ns, 0])  # D = 248, Table 1
    single = prbs_signal(4, 1)
    assert single.shape == (15, 1)


def test_bad_signal_inputs():
    with pytest.raises(ValueError, match="switch_samples"):
        prbs_signal(4, 0)
    with pytest.raises(ValueError, match="channels"):
        prbs_signal(4, 1, channels=0)
    with pytest.raises(ValueError, match="channels"):
        prbs_signal(2, 1, channels=4)
    with pytest.raises(ValueError, match="D"):
        prbs_signal(4, 1, channels=2, D=-1)
    with pytest.raises(ValueError, match="amplitude"):
        prbs_signal(4, 1, amplitude=0.0)
