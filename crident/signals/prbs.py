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

Size limits.  A generated signal must fit the shared limits of :mod:`crident.signals.limits`: the period
``Ns = (2**nr - 1) * switch_samples`` at most :data:`~crident.signals.limits.NS_MAX` ``= 2**31`` samples
(so ``nr = 32``, period ``2**32 - 1``, is in the tap table but cannot be generated), and the estimated
memory :func:`estimate_bytes` at most the memory budget (default 2 GiB, ``budget=`` or
``$CRIDENT_MEMORY_BUDGET``).  Both are checked before anything is allocated.  The sequence itself is
generated vectorised: a short prefix by the register, the rest by the recurrence
``s[k] = XOR_t s[k - 2**j t]`` of the squared feedback polynomial ``p(x)**(2**j) = p(x**(2**j))``, in
blocks that double in length (about ``log2(N)`` numpy operations).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crident.errors import InputError, require_finite, require_int
from crident.signals.limits import NS_MAX, check_budget, check_Ns_limit

PRIMITIVE_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5), 10: (10, 7),
    11: (11, 9), 12: (12, 11, 10, 4), 13: (13, 12, 11, 8), 14: (14, 13, 12, 2), 15: (15, 14),
    16: (16, 15, 13, 4), 17: (17, 14), 18: (18, 11), 19: (19, 18, 17, 14), 20: (20, 17), 21: (21, 19),
    22: (22, 21), 23: (23, 18), 24: (24, 23, 22, 17), 25: (25, 22), 26: (26, 6, 2, 1), 27: (27, 5, 2, 1),
    28: (28, 25), 29: (29, 27), 30: (30, 6, 4, 1), 31: (31, 28), 32: (32, 22, 2, 1),
}
"""Feedback taps per register length: the exponents ``t`` of the primitive polynomial
``1 + sum_t x**t`` over GF(2) (the standard maximal-length LFSR tap table)."""

NR_MIN = min(PRIMITIVE_TAPS)
NR_MAX = max(PRIMITIVE_TAPS)
"""Largest register in the tap table (32).  The longest *generatable* register is :data:`NR_GEN_MAX`."""

NR_GEN_MAX = max(nr for nr in PRIMITIVE_TAPS if 2**nr - 1 <= NS_MAX)
"""Longest register whose period fits :data:`~crident.signals.limits.NS_MAX` (31); shared with the
PRBS guideline (:func:`crident.signals.guidelines.prbs_design`)."""


def _check_nr(nr: Any) -> int:
    what = "number of shift-register cells"
    nr = require_int("nr", nr, what=what, integral_float=True, short_range=True)
    if not NR_MIN <= nr <= NR_MAX:
        raise InputError(f"nr ({what}) must be in {NR_MIN}..{NR_MAX}, got {nr}")
    return nr


def _check_int(name: str, value: Any, minimum: int) -> int:
    return require_int(name, value, minimum, integral_float=True, short_range=True)


def estimate_bytes(nr: int, switch_samples: int = 1, channels: int = 1) -> int:
    """Estimated peak memory of :func:`prbs_signal` (and, with the defaults, :func:`prbs_sequence`), bytes.

    The generator holds the bit sequence (1 byte per switching interval), the +/-1 sequence and the held
    base channel (8 bytes per value) and the output (8 bytes per sample and channel).

    Parameters
    ----------
    nr : int
        Number of shift-register cells.
    switch_samples : int, optional
        Samples per switching interval.
    channels : int, optional
        Number of channels.

    Returns
    -------
    int
        ``N (1 + 8) + Ns 8 (channels + 1)`` bytes with ``N = 2**nr - 1``, ``Ns = N switch_samples``.
    """
    period = 2 ** int(nr) - 1
    Ns = period * int(switch_samples)
    return period * 9 + Ns * 8 * (int(channels) + 1)


def _check_size(nr: int, switch_samples: int, channels: int, budget: Any, sequence_only: bool = False) -> None:
    period = 2**nr - 1
    Ns = period * switch_samples
    check_Ns_limit("nr, switch_samples", Ns, f"(2**{nr} - 1) x {switch_samples} samples")
    nbytes = 9 * period if sequence_only else estimate_bytes(nr, switch_samples, channels)
    check_budget(f"a PRBS of nr = {nr}, switch_samples = {switch_samples}, channels = {channels} "
                 f"(Ns = {Ns} samples)", nbytes, budget)


def _register_bits(nr: int, state: int, count: int) -> np.ndarray:
    """The first ``count`` output bits of the Galois register from ``state`` (a Python loop)."""
    mask = 0
    for t in PRIMITIVE_TAPS[nr]:
        mask |= 1 << (t - 1)
    bits = np.empty(count, dtype=np.int8)
    for k in range(count):
        bit = state & 1
        bits[k] = bit
        state >>= 1
        if bit:
            state ^= mask
    return bits


def _sequence_bits(nr: int, state: int) -> np.ndarray:
    """One period of output bits: a register prefix, then the squared-polynomial recurrence in doubling
    blocks (the output satisfies ``s[k] = XOR_{t in taps} s[k - t]``, hence ``s[k] = XOR_t s[k - q t]``
    for every ``q = 2**j``)."""
    period = 2**nr - 1
    taps = PRIMITIVE_TAPS[nr]
    prefix = min(period, 64 * nr)
    bits = np.empty(period, dtype=np.int8)
    bits[:prefix] = _register_bits(nr, state, prefix)
    n = prefix
    while n < period:
        q = 1 << max(0, (n // nr).bit_length() - 1)  # largest power of two with q * nr <= n
        block = min(q * min(taps), period - n)
        acc = bits[n - q * taps[0]: n - q * taps[0] + block].copy()
        for t in taps[1:]:
            np.bitwise_xor(acc, bits[n - q * t: n - q * t + block], out=acc)
        bits[n: n + block] = acc
        n += block
    return bits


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
        raise InputError(f"taps must lie in 1..nr and include nr = {nr}, got {taps}")
    p = 1
    for t in taps:
        p ^= 1 << t
    order = 2**nr - 1
    if _x_power_mod(order, p, nr) != 1:
        return False
    return all(_x_power_mod(order // q, p, nr) != 1 for q in _prime_factors(order))


def prbs_sequence(nr: int, seed_state: int | None = None, *, budget: int | None = None) -> np.ndarray:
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
    budget : int, optional
        Memory budget in bytes (default :func:`crident.signals.limits.memory_budget`, 2 GiB).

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
            raise InputError(f"seed_state must be in 1..2**nr - 1 = {period} (non-zero register), "
                             f"got {state}")
    _check_size(nr, 1, 1, budget, sequence_only=True)
    bits = _sequence_bits(nr, state)
    out = bits.astype(float)
    out *= 2.0
    out -= 1.0
    return out


def prbs_signal(
    nr: int,
    switch_samples: int,
    channels: int = 1,
    D: int | None = None,
    amplitude: float = 1.0,
    seed_state: int | None = None,
    *,
    budget: int | None = None,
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
    budget : int, optional
        Memory budget in bytes; the size ``Ns <= 2**31`` and the estimate :func:`estimate_bytes` are
        checked before anything is allocated.

    Returns
    -------
    numpy.ndarray
        Shape ``(Ns, channels)``, one period of the signal (dimensionless, scaled by ``amplitude``).
    """
    nr = _check_nr(nr)
    switch_samples = _check_int("switch_samples", switch_samples, 1)
    channels = _check_int("channels", channels, 1)
    amplitude = require_finite("amplitude", amplitude, positive=True)
    Ns = (2**nr - 1) * switch_samples
    if channels > Ns:
        raise InputError(f"channels must not exceed the period Ns = {Ns} samples, got {channels}")
    D = Ns // channels if D is None else _check_int("D", D, 0)
    _check_size(nr, switch_samples, channels, budget)
    base = np.repeat(prbs_sequence(nr, seed_state, budget=budget), switch_samples)
    out = np.empty((Ns, channels))
    for j in range(channels):
        out[:, j] = np.roll(base, (j * D) % Ns)
    return amplitude * out
