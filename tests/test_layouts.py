"""Layout constructors and phases, checked against independent computations (numpy FFT, direct sums)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crident.signals.layout import Layout, Line
from crident.signals.layouts import LAYOUTS, flat, modified_zippered, notch, shifted, zippered
from crident.signals.metrics import crest_factor
from crident.signals.synthesis import random_phases, schroeder_phases, synthesize, zero_phases

# Model0 steady-state gain, thesis eq. (2.47)
K_MODEL0 = np.array([[87.8, -86.4], [108.2, -109.6]])


def direct_cosines(layout: Layout, phases: np.ndarray) -> np.ndarray:
    """Independent synthesis: explicit cosine sums over the lines (no FFT)."""
    k = np.arange(layout.Ns)
    x = np.zeros((layout.Ns, layout.channels))
    for ln, p, s in zip(layout.lines, phases, layout.initial_scales(), strict=True):
        w = 2 * np.pi * ln.index / (layout.Ns * layout.T)
        for c, a, o in zip(ln.channels, ln.amplitude, ln.offset, strict=True):
            x[:, c] += s * a * np.cos(w * k * layout.T + p + o)
    return x


def all_layouts() -> list[Layout]:
    return [
        flat(64, 2.0, 10, hf=0.2),
        flat(64, 2.0, 32),  # primary line on Nyquist: dropped
        notch(80, 1.0, 12, delta=3, lf=0.3, hf=0.1),
        zippered(3, 120, 1.0, 6, delta=2, na=4, hf=0.1, lf=0.2),
        zippered(2, 48, 1.0, 8, delta=1, na=3),  # last line on Nyquist (2*(1+8+3) = 24): dropped
        zippered(2, 80, 1.0, 5, na=5, snow=(0.0, 0.3)),
        modified_zippered(2, 210, 15.0, 26, na=26, gamma=64.5),
        modified_zippered(3, 200, 1.0, 8, delta=1, na=4, gamma=3.0, direction=[1, -2, 0.5],
                          secondary="zippered"),
        modified_zippered(2, 60, 1.0, 6, gamma=2.0, direction=[1, 1j]),
        shifted(3, 90, 1.0, 10, delta=2, na=5),
        shifted(2, 40, 1.0, 5, na=15),  # line on Nyquist (20): dropped
    ]


# ---------------------------------------------------------------------------- synthesis basics
@pytest.mark.parametrize("layout", all_layouts(), ids=lambda L: f"{L.kind}-{L.channels}-{L.Ns}")
def test_synthesis_matches_direct_cosine_sum(layout: Layout) -> None:
    ph = random_phases(layout, seed=3)
    x = synthesize(layout, ph)
    ref = direct_cosines(layout, ph)
    assert x.shape == (layout.Ns, layout.channels)
    np.testing.assert_allclose(x, ref, atol=1e-9 * np.max(np.abs(ref)))


@pytest.mark.parametrize("layout", all_layouts(), ids=lambda L: f"{L.kind}-{L.channels}-{L.Ns}")
def test_parseval_every_layout(layout: Layout) -> None:
    """sum_k x_c(k)^2 = sum over harmonics of Ns |c_i|^2 / 2 (Ns Re(c)^2 on the Nyquist line)."""
    ph = random_phases(layout, seed=11)
    x = synthesize(layout, ph)
    s = layout.initial_scales()
    for c in range(layout.channels):
        coef: dict[int, complex] = {}
        for ln, p, sc in zip(layout.lines, ph, s, strict=True):
            if c in ln.channels:
                q = ln.channels.index(c)
                term = sc * ln.amplitude[q] * np.exp(1j * (p + ln.offset[q]))
                coef[ln.index] = coef.get(ln.index, 0) + term
        expected = sum(
            layout.Ns * (v.real**2 if 2 * i == layout.Ns else abs(v) ** 2 / 2) for i, v in coef.items()
        )
        assert np.sum(x[:, c] ** 2) == pytest.approx(expected, rel=1e-10)


# ---------------------------------------------------------------------------------- flat / notch
def test_flat_pattern_and_hf_readings() -> None:
    L = flat(100, 1.0, 8, hf=0.04, amplitude=2.0)
    assert [ln.index for ln in L.lines if ln.role == "primary"] == list(range(1, 9))
    # (2.12) runs the band to Ns/2 = 50; the Nyquist line is excluded and recorded
    assert [ln.index for ln in L.lines if ln.role == "secondary"] == list(range(9, 50))
    assert L.meta["nyquist"]["dropped"] == [50] and "Nyquist" in L.meta["nyquist"]["reason"]
    X = np.fft.rfft(synthesize(L)[:, 0])
    np.testing.assert_allclose(np.abs(X[1:9]), 100 * 2.0 / 2)
    np.testing.assert_allclose(np.abs(X[9:50]), 100 * 2.0 * 0.04 / 2)  # amplitude ratio (default)
    assert abs(X[50]) < 1e-9  # Nyquist bin carries nothing
    P = flat(100, 1.0, 8, hf=0.04, coefficient="power")
    assert P.lines[-2].amplitude[0] == pytest.approx(math.sqrt(0.04))  # power ratio -> sqrt
    assert flat(100, 1.0, 8).n_lines == 8  # hf = 0 omits the band


def test_notch_pattern() -> None:
    L = notch(60, 1.0, 10, delta=3, lf=0.25, hf=0.0)
    roles = {ln.index: (ln.role, ln.amplitude[0]) for ln in L.lines}
    expected = {i: ("lowfreq", 0.25) for i in (1, 2, 3)} | {i: ("primary", 1.0) for i in range(4, 11)}
    assert roles == expected
    assert notch(60, 1.0, 10, delta=3, lf=0.0).indices.min() == 4


# ---------------------------------------------------------------------------------- zippered
@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_zippered_channel_power_only_on_own_lines(m: int) -> None:
    delta, ns, na = 2, 5, 3
    Ns = 2 * m * (delta + ns + na) + 6
    L = zippered(m, Ns, 1.0, ns, delta=delta, na=na, hf=0.1, lf=0.2)
    x = synthesize(L, random_phases(L, seed=m))
    X = np.fft.rfft(x, axis=0)
    owned = []
    for c in range(m):
        j = c + 1  # thesis channel number
        low = [j + m * k for k in range(delta)]
        prim = [m * delta + j + m * k for k in range(ns)]
        sec = [m * (delta + ns) + j + m * k for k in range(na)]
        own = np.array(low + prim + sec)
        owned += list(own)
        other = np.setdiff1d(np.arange(Ns // 2 + 1), own)
        big = np.max(np.abs(X[:, c]))
        assert np.max(np.abs(X[other, c])) <= 1e-12 * big
        np.testing.assert_allclose(np.abs(X[prim, c]), Ns / 2, rtol=1e-10)
        np.testing.assert_allclose(np.abs(X[sec, c]), Ns * 0.1 / 2, rtol=1e-10)
        np.testing.assert_allclose(np.abs(X[low, c]), Ns * 0.2 / 2, rtol=1e-10)
        np.testing.assert_array_equal(L.excited_indices(c), np.sort(own))
    # the channels tile 1 .. m(delta+ns+na) exactly once
    assert sorted(owned) == list(range(1, m * (delta + ns + na) + 1))


def test_zippered_snow_lines() -> None:
    L = zippered(2, 80, 1.0, 5, delta=1, na=4, snow=(0.05, 0.4), amplitude=0.5)
    snow = [ln for ln in L.lines if ln.role == "snow"]
    assert len(snow) == 2 * (1 + 4)
    assert all(ln.bounds == (0.05, 0.4) and ln.amplitude == (0.5,) for ln in snow)
    assert L.free_mask.sum() == 10
    X = np.fft.rfft(synthesize(L), axis=0)
    i = snow[-1].index
    assert abs(X[i, snow[-1].channels[0]]) == pytest.approx(80 * 0.5 * 0.4 / 2)  # upper bound scale


# ------------------------------------------------------------------------ modified zippered
@pytest.mark.parametrize(
    "m,direction",
    [(2, None), (2, [1.0, -1.0]), (3, [1.0, -2.0, 0.5]), (3, [1.0, 1j, -1 - 1j]), (4, [0.3, 1.0, -0.7, 2.0])],
)
def test_modified_zippered_correlated_lines(m: int, direction) -> None:
    ns, gamma = 12, 7.5
    ns_p = (m * ns) // (m + 1)
    Ns = 2 * (m + 1) * ns_p + 10
    L = modified_zippered(m, Ns, 1.0, ns, gamma=gamma, direction=direction)
    assert L.meta["ns_prime"] == ns_p
    v = np.ones(m, dtype=complex) if direction is None else np.asarray(direction, dtype=complex)
    vhat = v / np.linalg.norm(v)
    x = synthesize(L, random_phases(L, seed=5))
    X = np.fft.rfft(x, axis=0)
    corr = np.array([(m + 1) * (k + 1) for k in range(ns_p)])  # (2.63)
    for k, i in enumerate(corr):
        # direction: complex coefficient ratios equal v_c / v_0
        np.testing.assert_allclose(X[i, :] / X[i, 0], v / v[0], rtol=1e-10)
        for c in range(m):
            unc = (m + 1) * k + c + 1  # uncorrelated line of channel c in the same group
            ratio = abs(X[i, c]) / abs(X[unc, c])
            assert ratio == pytest.approx(gamma * math.sqrt(m) * abs(vhat[c]), rel=1e-10)
    for c in range(m):
        unc = np.array([(m + 1) * k + c + 1 for k in range(ns_p)])
        own = np.union1d(unc, corr)
        other = np.setdiff1d(np.arange(Ns // 2 + 1), own)
        assert np.max(np.abs(X[other, c])) <= 1e-12 * np.max(np.abs(X[:, c]))
        # an uncorrelated line drives only its own channel
        others = [d for d in range(m) if d != c]
        if others:
            assert np.max(np.abs(X[np.ix_(unc, others)])) <= 1e-12 * np.max(np.abs(X))


def test_modified_zippered_model0_table2_design() -> None:
    """Table 2 design: m = 2, T = 15, ns = na = 26, Ns = 210, gamma = 64.5, secondary at 10%."""
    L = modified_zippered(2, 210, 15.0, 26, na=26, gamma=64.5, hf=0.1)
    assert L.meta["ns_prime"] == 17 and L.meta["na_prime"] == 17
    assert max(L.meta["bands"]["primary"]) == 51 <= 2 * 26
    assert max(L.indices) == 102 <= 104
    A = L.amplitude_matrix()
    corr = [l for l, ln in enumerate(L.lines) if ln.role == "correlated"]
    assert len(corr) == 34
    prim_corr = [l for l in corr if L.lines[l].index <= 51]
    np.testing.assert_allclose(A[prim_corr], 64.5)  # gamma times the primary amplitude, [1 1] direction
    sec_corr = [l for l in corr if L.lines[l].index > 51]
    np.testing.assert_allclose(A[sec_corr], 6.45)
    Z = modified_zippered(2, 210, 15.0, 26, na=26, gamma=64.5, secondary="zippered")
    sec = [ln for ln in Z.lines if ln.role == "secondary"]
    assert len(sec) == 52 and all(len(ln.channels) == 1 for ln in sec)
    assert sorted(ln.index for ln in sec) == list(range(52, 104))


@pytest.mark.parametrize(
    "direction,interval",
    [
        # (2.79): direction [1 1]
        (np.array([1.0, 1.0]), (62.21, 77.78)),
        # (2.78): exact low-gain input direction of (2.48)
        (np.linalg.svd(K_MODEL0)[2][1], (56.68, 88.60)),
    ],
)
def test_gamma_convention_reproduces_thesis_intervals(direction, interval) -> None:
    """With gamma = 1 the output coefficient on the correlated line, through K, compared with the mean of
    the uncorrelated ones, reproduces the gamma intervals (2.78)-(2.79): gamma is the thesis' gamma."""
    L = modified_zippered(2, 30, 1.0, 6, gamma=1.0, direction=direction)
    y = synthesize(L, random_phases(L, seed=0)) @ K_MODEL0.T
    Y = np.abs(np.fft.rfft(y, axis=0))
    g = [np.mean([Y[1, r], Y[2, r]]) / Y[3, r] for r in range(2)]  # lines 1, 2 uncorrelated, 3 correlated
    assert min(g) == pytest.approx(interval[0], abs=0.01)
    assert max(g) == pytest.approx(interval[1], abs=0.01)


# --------------------------------------------------------------------------------- shifted
@pytest.mark.parametrize("m,Ns,D", [(2, 40, None), (3, 90, None), (3, 64, 7), (4, 100, 25)])
def test_shifted_channels_are_delayed_copies(m: int, Ns: int, D) -> None:
    L = shifted(m, Ns, 1.0, 8, delta=1, na=3, D=D)
    Dv = Ns // m if D is None else D
    assert L.meta["D"] == Dv
    x = synthesize(L, random_phases(L, seed=2))
    for c in range(m):
        np.testing.assert_allclose(x[:, c], np.roll(x[:, 0], c * Dv), atol=1e-12 * np.max(np.abs(x)))


def test_shifted_nyquist_line_delay() -> None:
    L = shifted(2, 40, 1.0, 5, na=15, D=3)  # line 20 would be the Nyquist line: dropped
    assert max(L.indices) == 19 and L.meta["nyquist"]["dropped"] == [20]
    x = synthesize(L, random_phases(L, seed=4))
    np.testing.assert_allclose(x[:, 1], np.roll(x[:, 0], 3), atol=1e-12 * np.max(np.abs(x)))


NYQUIST_TOP = {
    # every constructor at an Ns where its top line is Ns/2
    "flat-primary": (lambda: flat(20, 1.0, 10), "primary"),
    "flat-secondary": (lambda: flat(20, 1.0, 4, hf=0.1), "secondary"),
    "notch": (lambda: notch(20, 1.0, 6, delta=2, lf=0.1, hf=0.1), "secondary"),
    "notch-primary": (lambda: notch(20, 1.0, 10, delta=2, lf=0.1), "primary"),
    "zippered": (lambda: zippered(2, 48, 1.0, 8, delta=1, na=3), "secondary"),
    "zippered-primary": (lambda: zippered(2, 40, 1.0, 10), "primary"),
    "zippered-snow": (lambda: zippered(2, 40, 1.0, 5, na=5, snow=(0.0, 0.3)), "snow"),
    "modified-zippered": (lambda: modified_zippered(2, 36, 1.0, 9), "correlated"),
    "modified-zippered-sec": (lambda: modified_zippered(2, 24, 1.0, 3, na=3, secondary="zippered"),
                              "secondary"),
    "shifted": (lambda: shifted(2, 40, 1.0, 5, na=15), "secondary"),
    "shifted-primary": (lambda: shifted(2, 40, 1.0, 20), "primary"),
}


@pytest.mark.parametrize("name", sorted(NYQUIST_TOP))
def test_every_constructor_drops_the_nyquist_line(name: str) -> None:
    """At an Ns where the pattern's top line is Ns/2, the line is dropped with the reason in meta; the
    samples then carry exactly the stated amplitudes (Parseval over the kept lines)."""
    make, role = NYQUIST_TOP[name]
    L = make()
    assert 2 * max(L.indices) < L.Ns
    assert L.meta["nyquist"]["dropped"] == [L.Ns // 2] and role in L.meta["nyquist"]["role"]
    x = synthesize(L, random_phases(L, seed=5))
    X = np.fft.rfft(x, axis=0)
    np.testing.assert_allclose(X[L.Ns // 2], 0.0, atol=1e-9)
    expected = 0.5 * L.Ns * np.sum(np.abs(L.coefficient_matrix()) ** 2, axis=0)
    if not any(len(ln.channels) > 1 for ln in L.lines) and len(set(L.indices)) == L.n_lines:
        np.testing.assert_allclose(np.sum(x**2, axis=0), expected, rtol=1e-10)


def test_no_nyquist_note_when_no_line_falls_on_it() -> None:
    assert flat(21, 1.0, 10, hf=0.1).meta["nyquist"] is None  # odd Ns has no Nyquist line
    assert zippered(2, 60, 1.0, 6).meta["nyquist"] is None


def test_user_built_layout_refuses_the_nyquist_line() -> None:
    from crident.errors import InputError

    with pytest.raises(InputError, match=r"line 8 \(primary\) is the Nyquist line Ns/2 = 8"):
        Layout(16, 1.0, 1, (Line(1, "primary", (0,), (1.0,), (0.0,)), Line(8, "primary", (0,), (1.0,), (0.0,))))
    ok = Layout(17, 1.0, 1, (Line(8, "primary", (0,), (1.0,), (0.0,)),))  # odd Ns: 8 < 8.5 is a full line
    assert ok.n_lines == 1


# ------------------------------------------------------------------------------ suppression
@pytest.mark.parametrize("ctor", sorted(LAYOUTS))
@pytest.mark.parametrize("suppress", [(2,), (3,), (2, 3), (2, 5)])
def test_suppression_removes_every_multiple(ctor: str, suppress) -> None:
    args = {
        "flat": dict(Ns=120, T=1.0, ns=20, hf=0.1),
        "notch": dict(Ns=120, T=1.0, ns=20, delta=3, lf=0.2, hf=0.1),
        "zippered": dict(channels=2, Ns=120, T=1.0, ns=12, delta=2, na=10),
        "modified-zippered": dict(channels=2, Ns=120, T=1.0, ns=12, delta=1, na=9, gamma=2.0),
        "shifted": dict(channels=2, Ns=120, T=1.0, ns=20, delta=2, na=10),
    }[ctor]
    full = LAYOUTS[ctor](**args)
    sup = LAYOUTS[ctor](**args, suppress=suppress)
    assert not any(i % h == 0 for i in sup.indices for h in suppress)
    keep = {i for i in full.indices if all(i % h for h in suppress)}
    assert set(sup.indices) == keep
    X = np.abs(np.fft.rfft(synthesize(sup, random_phases(sup, seed=1)), axis=0))
    mult = [i for i in range(1, sup.Ns // 2 + 1) if any(i % h == 0 for h in suppress)]
    assert np.max(X[mult]) <= 1e-12 * np.max(X)
    assert sup.meta["suppress"] == sorted(suppress)


# -------------------------------------------------------------------------------------- phases
def test_figure3_crest_factors() -> None:
    """Thesis Figure 3: 10 equal harmonics, CF 4.4721 (zero phases) and 1.8767 (Schroeder phases).

    Grid found by search (see crident.signals.synthesis): harmonics 1..10, Ns = 69, Schroeder phases
    (2.112) applied to sines."""
    L = flat(69, 1.0, 10)
    assert crest_factor(synthesize(L, zero_phases(L)))[0] == pytest.approx(4.4721, abs=5e-5)
    assert crest_factor(synthesize(L, schroeder_phases(L, trig="sin")))[0] == pytest.approx(1.8767, abs=5e-5)
    # independent: explicit sines with phi_i = 2 pi sum_{j<=i} j / 10
    k = np.arange(69)
    phi = [2 * np.pi * sum(j / 10 for j in range(1, i + 1)) for i in range(1, 11)]
    x = sum(np.sin(2 * np.pi * i * k / 69 + phi[i - 1]) for i in range(1, 11))
    assert np.max(np.abs(x)) / np.sqrt(np.mean(x**2)) == pytest.approx(1.8767, abs=5e-5)


def _schroeder_reference(indices: list[int], amps: list[float]) -> dict[int, float]:
    """(2.112) with a plain loop: phi_i = 2 pi sum_{j <= i} j alpha_j, alpha normalised power."""
    order = sorted(range(len(indices)), key=lambda q: indices[q])
    tot = sum(a * a for a in amps)
    out, acc = {}, 0.0
    for q in order:
        acc += indices[q] * amps[q] ** 2 / tot
        out[indices[q]] = (2 * np.pi * acc) % (2 * np.pi)
    return out


def test_schroeder_phases_per_channel_and_shared_lines() -> None:
    L = modified_zippered(3, 100, 1.0, 8, gamma=3.0, direction=[1.0, -2.0, 0.5])
    ph = schroeder_phases(L)
    A = L.amplitude_matrix()
    for c in range(3):
        rows = [l for l in range(L.n_lines) if A[l, c] > 0]
        ref = _schroeder_reference([L.lines[l].index for l in rows], [A[l, c] for l in rows])
        for l in rows:
            if c == min(L.lines[l].channels):  # shared lines use channel 0's ordering
                assert ph[l] == pytest.approx(ref[L.lines[l].index], abs=1e-12)


def test_random_phases_seeded() -> None:
    L = zippered(2, 60, 1.0, 10)
    a, b, c = random_phases(L, 7), random_phases(L, 7), random_phases(L, 8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert a.shape == (L.n_lines,) and np.all((a >= 0) & (a < 2 * np.pi))
    np.testing.assert_array_equal(synthesize(L, "random", seed=7), synthesize(L, a))


def test_amplitude_scale() -> None:
    a = synthesize(zippered(2, 60, 1.0, 10, na=3), "schroeder")
    b = synthesize(zippered(2, 60, 1.0, 10, na=3, amplitude=2.5), "schroeder")
    np.testing.assert_allclose(b, 2.5 * a, atol=1e-12)


# ------------------------------------------------------------------------------- refusals
@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: zippered(2, 40, 1.0, 8, na=3), r"m\*\(delta\+ns\+na\) <= Ns/2"),
        (lambda: flat(20, 1.0, 11), r"ns <= Ns/2"),
        (lambda: modified_zippered(2, 60, 1.0, 26, na=26), r"\(m\+1\)\*\(delta\+ns'\+na'\) <= Ns/2"),
        (lambda: shifted(2, 20, 1.0, 8, na=5), r"delta\+ns\+na <= Ns/2"),
        (lambda: zippered(0, 40, 1.0, 4), r"channels must be >= 1"),
        (lambda: modified_zippered(2, 60, 1.0, 6, direction=[1, 1, 1]), r"direction must have one entry per"),
        (lambda: modified_zippered(2, 60, 1.0, 6, direction=[0, 0]), r"direction must not be the zero"),
        (lambda: zippered(2, 60, 1.0, 6, na=2, hf=-0.1), r"hf must be .*>= 0"),
        (lambda: notch(60, 1.0, 6, 2, lf=-1.0), r"lf must be .*>= 0"),
        (lambda: modified_zippered(2, 60, 1.0, 6, gamma=-1.0), r"gamma must be .*>= 0"),
        (lambda: shifted(3, 100, 1.0, 6), r"D \(shift, samples\) defaults to Ns/m"),
        (lambda: shifted(2, 100, 1.0, 6, D=2.5), r"D must be an integer"),
        (lambda: zippered(2, 60, 1.0, 6, suppress=(1,)), r"suppress must hold integers >= 2"),
        (lambda: notch(60, 1.0, 4, delta=4, lf=0.1), r"delta must be < ns"),
        (lambda: modified_zippered(2, 60, 1.0, 1), r"ns' = floor\(m\*ns/\(m\+1\)\) = 0"),
        (lambda: zippered(2, 60, 1.0, 6, snow=(0.5, 0.1)), r"snow bounds"),
        (lambda: flat(60, 1.0, 6, coefficient="alpha"), r"coefficient must be one of"),
        (lambda: modified_zippered(2, 60, 1.0, 6, secondary="other"), r"secondary must be one of"),
        (lambda: flat(60, 1.0, 6, amplitude=0.0), r"amplitude must be finite and > 0"),
        (lambda: flat(60, 1.0, 0), r"ns must be >= 1"),
        (lambda: zippered(1, 12, 1.0, 1, suppress=(2.5,)), r"suppress must hold integers >= 2"),
    ],
)
def test_bad_inputs_raise(call, match) -> None:
    with pytest.raises(ValueError, match=match):
        call()


def test_everything_suppressed_raises() -> None:
    with pytest.raises(ValueError, match="no line left"):
        zippered(1, 20, 1.0, 1, delta=1, lf=0.0, suppress=(2,))  # the only line is harmonic 2
