"""Maximum-length pseudo-random binary sequences (PRBS) by a linear feedback shift register.

A shift register of ``nr`` cells with feedback taps given by a primitive polynomial over GF(2)
runs through all ``2**nr - 1`` non-zero states before repeating, so its output bit sequence is an
*m-sequence* of period ``N = 2**nr - 1`` (Godfrey, 1993; thesis Section 6.1).  Mapped to +/-1, one
period has ``2**(nr-1)`` values ``+1`` and ``2**(nr-1) - 1`` values ``-1`` and its periodic
autocorrelation is two-valued: ``1`` at lag 0 and ``-1/N`` at every other lag.

A PRBS *signal* holds each sequence value for ``switch_samples`` samples (the switching time
``T_sw = switch_samples * T``, eq. (2.84)) and a multi-channel PRBS delays the base channel by
``D, 2D, ...`` samples (thesis Section 6.1, "inputs numbered from 2 to m will be delayed by
[D, 2D, ..., (m-1)D]").

The feedback tap table :data:`PRIMITIVE_TAPS` covers ``nr = 2 .. 32``; :func:`is_primitive` verifies
each entry algebraically (the tests run it for all of them and check the period directly up to
``nr = 16``).
"""

from __future__ import annotations

import math
from numbers import Integral
from typing import Any

import numpy as np

PRIMITIVE_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1),
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 11, 10, 4),
    13: (13, 12, 11, 8),
    14: (14, 13, 12, 2),
    15: (15, 14),
    16: (16, 15, 13, 4),
    17: (17, 14),
    18: (18, 11),
    19: (19, 18, 17, 14),
    20: (20, 17),
    21: (21, 19),
    22: (22, 21),
    23: (23, 18),
    24: (24, 23, 22, 17),
    25: (25, 22),
    26: (26, 6, 2, 1),
    27: (27, 5, 2, 1),
    28: (28, 25),
    29: (29, 27),
    30: (30, 6, 4, 1),
    31: (31, 28),
    32: (32, 22, 2, 1),
}
"""Feedback taps per register length: the exponents ``t`` of the primitive polynomial
``1 + sum_t x**t`` over GF(2) (the standard maximal-length LFSR tap table)."""

NR_MIN = min(PRIMITIVE_TAPS)
NR_MAX = max(PRIMITIVE_TAPS)


def _check_nr(nr: Any) -> int:
    if isinstance(nr, bool) or not isinstance(nr, Integral | float) or int(nr) != nr:
        raise ValueError(f"nr (number of shift-register cells) must be an integer, got {nr!r}")
    nr = int(nr)
    if not NR_MIN <= nr <= NR_MAX:
        raise ValueError(f"nr (number of shift-register cells) must be in {NR_MIN}..{NR_MAX}, got {nr}")
    return nr


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral | float) or int(value) != value:
        raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return value


def prbs_period(nr: int) -> int:
    """Period ``2**nr - 1`` of the maximum-length sequence of an ``nr``-cell register.

    Parameters
    ----------
    nr : int
        Number of shift-register cells, ``2 <= nr <= 32``.

    Returns
    -------
    int
        Period in switching intervals.
    """
    return 2 ** _check_nr(nr) - 1


def _polymulmod(a: int, b: int, p: int, n: int) -> int:
    """Product of GF(2) polynomials ``a * b mod p`` (bit ``i`` = coefficient of ``x**i``, deg p = n)."""
    result = 0
    top = 1 << n
    while b:
        if b & 1:
            result ^= a
        b >>= 1
        a <<= 1
        if a & top:
            a ^= p
    return result


def _x_power_mod(e: int, p: int, n: int) -> int:
    """``x**e mod p`` over GF(2)."""
    result, base = 1, 0b10  # x itself; n >= 2 so x is already reduced
    while e:
        if e & 1:
            result = _polymulmod(result, base, p, n)
        base = _polymulmod(base, base, p, n)
        e >>= 1
    return result


def _prime_factors(n: int) -> list[int]:
    factors, d = [], 2
    while d * d <= n:
        if n % d == 0:
            factors.append(d)
            while n % d == 0:
                n //= d
        d += 1
    if n > 1:
        factors.append(n)
    return factors


def is_primitive(nr: int, taps: tuple[int, ...] | None = None) -> bool:
    """Whether the feedback polynomial ``1 + sum_t x**t`` is primitive over GF(2).

    A polynomial ``p`` of degree ``nr`` is primitive iff ``x**(2**nr - 1) = 1 (mod p)`` and
    ``x**((2**nr - 1)/q) != 1 (mod p)`` for every prime ``q`` dividing ``2**nr - 1``; then the
    register with these taps has maximal period ``2**nr - 1``.

    Parameters
    ----------
    nr : int
        Degree (number of register cells), ``>= 2``.
    taps : tuple of int, optional
        Exponents of the polynomial; default :data:`PRIMITIVE_TAPS[nr]`.

    Returns
    -------
    bool
    """
    nr = _check_int("nr", nr, 2)
    taps = PRIMITIVE_TAPS[_check_nr(nr)] if taps is None else tuple(int(t) for t in taps)
    if max(taps) != nr or min(taps) < 1:
        raise ValueError(f"taps must lie in 1..nr and include nr = {nr}, got {taps}")
    p = 1
    for t in taps:
        p ^= 1 << t
    order = 2**nr - 1
    if _x_power_mod(order, p, nr) != 1:
        return False
    return all(_x_power_mod(order // q, p, nr) != 1 for q in _prime_factors(order))


def prbs_sequence(nr: int, seed_state: int | None = None) -> np.ndarray:
    """One period of the maximum-length +/-1 sequence of an ``nr``-cell register.

    A Galois LFSR with the taps of :data:`PRIMITIVE_TAPS` is clocked ``2**nr - 1`` times; the output
    bit ``b`` is mapped to ``2 b - 1``.

    Parameters
    ----------
    nr : int
        Number of shift-register cells, ``2 <= nr <= 32``.
    seed_state : int, optional
        Initial register contents as an integer in ``1 .. 2**nr - 1`` (the all-zero state is the
        one state that does not generate an m-sequence).  Default all ones, ``2**nr - 1``.
        Different seeds give cyclic shifts of the same sequence.

    Returns
    -------
    numpy.ndarray
        Shape ``(2**nr - 1,)``, values in ``{-1.0, +1.0}``, one period of the sequence in
        switching intervals.
    """
    nr = _check_nr(nr)
    period = 2**nr - 1
    if seed_state is None:
        state = period
    else:
        state = _check_int("seed_state", seed_state, 1)
        if state > period:
            raise ValueError(f"seed_state must be in 1..2**nr - 1 = {period} (non-zero register), "
                             f"got {state}")
    mask = 0
    for t in PRIMITIVE_TAPS[nr]:
        mask |= 1 << (t - 1)
    bits = np.empty(period, dtype=np.int8)
    for k in range(period):
        bit = state & 1
        bits[k] = bit
        state >>= 1
        if bit:
            state ^= mask
    return 2.0 * bits.astype(float) - 1.0


def prbs_signal(
    nr: int,
    switch_samples: int,
    channels: int = 1,
    D: int | None = None,
    amplitude: float = 1.0,
    seed_state: int | None = None,
) -> np.ndarray:
    """Multi-channel PRBS signal: held m-sequence with periodically delayed channels.

    The base channel holds each value of :func:`prbs_sequence` for ``switch_samples`` samples, so one
    period is ``Ns = (2**nr - 1) * switch_samples`` samples (``T_sw = switch_samples * T``, eq. (2.84)).
    Channel ``j`` (0-based) is the base channel delayed periodically by ``j * D`` samples,
    ``u_j(k) = u_0((k - j D) mod Ns)`` (thesis Section 6.1).

    Parameters
    ----------
    nr : int
        Number of shift-register cells, ``2 <= nr <= 32``.
    switch_samples : int
        Samples per switching interval, ``T_sw / T >= 1``.
    channels : int, optional
        Number of input channels ``m >= 1`` (default 1), at most ``Ns``.
    D : int, optional
        Shift between consecutive channels in samples, ``>= 0``; default ``Ns // channels`` (the
        largest equal spacing over one period, e.g. 496 // 2 = 248 in Table 1 of the thesis).
    amplitude : float, optional
        Signal level, ``> 0``: the signal takes the values ``+amplitude`` and ``-amplitude``.
    seed_state : int, optional
        Initial register contents, see :func:`prbs_sequence`.

    Returns
    -------
    numpy.ndarray
        Shape ``(Ns, channels)``, one period of the signal (dimensionless, scaled by ``amplitude``).
    """
    switch_samples = _check_int("switch_samples", switch_samples, 1)
    channels = _check_int("channels", channels, 1)
    amplitude = float(amplitude)
    if not (amplitude > 0.0 and math.isfinite(amplitude)):
        raise ValueError(f"amplitude must be finite and > 0, got {amplitude!r}")
    base = np.repeat(prbs_sequence(nr, seed_state), switch_samples)
    Ns = base.size
    if channels > Ns:
        raise ValueError(f"channels must not exceed the period Ns = {Ns} samples, got {channels}")
    D = Ns // channels if D is None else _check_int("D", D, 0)
    out = np.empty((Ns, channels))
    for j in range(channels):
        out[:, j] = np.roll(base, (j * D) % Ns)
    return amplitude * out
