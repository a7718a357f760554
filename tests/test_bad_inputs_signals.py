"""Bad-input corpus of the signal and plant layers (issue #8).

Every case calls the public API of :mod:`crident.signals` / :mod:`crident.plants` (or the ``crident
guideline`` / ``crident signal`` command line through :func:`crident.cli.main`) with one bad value and
asserts an :class:`crident.errors.InputError` (exit code 2 without a traceback for the CLI) whose message
names the parameter.  The last part holds inputs at the edge of the float range that must give a correct
result.
"""

from __future__ import annotations

import datetime
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from crident.plants import LinearPlant, get_plant, model0

from crident.cli import main
from crident.errors import InputError
from crident.signals import (
    Layout,
    Line,
    flat,
    frequency_grid,
    gamma_range,
    modified_zippered,
    notch,
    prbs_design,
    prbs_sequence,
    prbs_signal,
    random_phases,
    shifted,
    shifted_design,
    synthesize,
    zippered,
    zippered_design,
)
from crident.signals.gamma import gamma_range_envelope
from crident.signals.limits import NS_MAX, check_seed, estimate_bytes, memory_budget
from crident.signals.metrics import autocorrelation, ccf_se_bound, crest_factor, friendliness_index, power_spectrum
from crident.signals.prbs import NR_GEN_MAX
from crident.signals.prbs import estimate_bytes as prbs_estimate_bytes

NAN, INF = float("nan"), float("inf")
SHELL = dict(tau_L=48.0, tau_H=74.0, alpha=2.0, beta=3.0, m=2)


def _flat() -> Layout:
    return flat(20, 1.0, 3)


def _line(**kw: Any) -> Line:
    args: dict[str, Any] = dict(index=1, role="primary", channels=(0,), amplitude=(1.0,), offset=(0.0,))
    args.update(kw)
    return Line(**args)


# (case id, call, regex naming the parameter)
CASES: list[tuple[str, Callable[[], Any], str]] = [
    # --- PRBS generator
    ("prbs-amplitude-nan", lambda: prbs_signal(5, 1, amplitude=NAN), r"amplitude"),
    ("prbs-amplitude-inf", lambda: prbs_signal(5, 1, amplitude=INF), r"amplitude"),
    ("prbs-amplitude-neg", lambda: prbs_signal(5, 1, amplitude=-1.0), r"amplitude"),
    ("prbs-nr-40", lambda: prbs_signal(40, 1), r"nr"),
    ("prbs-nr-nan", lambda: prbs_sequence(NAN), r"nr"),
    ("prbs-nr-true", lambda: prbs_sequence(True), r"nr"),
    ("prbs-nr-32-too-long", lambda: prbs_sequence(32), r"nr.*2\*\*31"),
    ("prbs-switch-huge", lambda: prbs_signal(5, 10**12), r"switch_samples.*exceeds"),
    ("prbs-switch-zero", lambda: prbs_signal(5, 0), r"switch_samples"),
    ("prbs-switch-inf", lambda: prbs_signal(5, INF), r"switch_samples"),
    ("prbs-memory", lambda: prbs_signal(20, 1, channels=4, budget=1024), r"memory budget"),
    ("prbs-budget-nan", lambda: prbs_signal(5, 1, budget=NAN), r"budget"),
    ("prbs-seed-state-float", lambda: prbs_sequence(5, seed_state=1.5), r"seed_state"),
    ("prbs-seed-state-big", lambda: prbs_sequence(5, seed_state=32), r"seed_state"),
    ("prbs-channels-0", lambda: prbs_signal(5, 1, channels=0), r"channels"),
    ("prbs-D-neg", lambda: prbs_signal(5, 1, channels=2, D=-1), r"\bD\b"),
    # --- grid and layouts
    ("grid-T-nan", lambda: frequency_grid(10, NAN), r"\bT\b"),
    ("grid-Ns-inf", lambda: frequency_grid(INF, 1.0), r"Ns"),
    ("grid-Ns-nan", lambda: frequency_grid(NAN, 1.0), r"Ns"),
    ("grid-Ns-str", lambda: frequency_grid("a", 1.0), r"Ns"),
    ("flat-Ns-huge", lambda: flat(2**40, 1.0, 3), r"Ns.*2\*\*31"),
    ("flat-T-inf", lambda: flat(20, INF, 3), r"\bT\b"),
    ("flat-T-huge", lambda: flat(20, 1e305, 3), r"\bT\b"),
    ("flat-ns-nan", lambda: flat(20, 1.0, NAN), r"\bns\b"),
    ("flat-hf-nan", lambda: flat(20, 1.0, 3, hf=NAN), r"\bhf\b"),
    ("flat-amplitude-inf", lambda: flat(20, 1.0, 3, amplitude=INF), r"amplitude"),
    ("flat-amplitude-str", lambda: flat(20, 1.0, 3, amplitude="x"), r"amplitude"),
    ("notch-lf-inf", lambda: notch(40, 1.0, 6, 2, lf=INF), r"\blf\b"),
    ("notch-delta-nan", lambda: notch(40, 1.0, 6, NAN, lf=0.1), r"delta"),
    ("zippered-channels-true", lambda: zippered(True, 40, 1.0, 3), r"channels"),
    ("zippered-na-1.5", lambda: zippered(2, 40, 1.0, 3, na=1.5), r"\bna\b"),
    ("zippered-snow-nan", lambda: zippered(2, 40, 1.0, 3, na=2, snow=(NAN, 1.0)), r"snow"),
    ("zippered-snow-inf", lambda: zippered(2, 40, 1.0, 3, na=2, snow=(0.0, INF)), r"snow"),
    ("zippered-snow-str", lambda: zippered(2, 40, 1.0, 3, na=2, snow="ab"), r"snow"),
    ("zippered-suppress-nan", lambda: zippered(2, 40, 1.0, 3, suppress=(NAN,)), r"suppress"),
    ("mz-gamma-nan", lambda: modified_zippered(2, 60, 1.0, 6, gamma=NAN), r"gamma"),
    ("mz-gamma-inf", lambda: modified_zippered(2, 60, 1.0, 6, gamma=INF), r"gamma"),
    ("mz-direction-nan", lambda: modified_zippered(2, 60, 1.0, 6, direction=[NAN, 1.0]), r"direction"),
    ("mz-direction-str", lambda: modified_zippered(2, 60, 1.0, 6, direction=["a", 1.0]), r"direction"),
    ("mz-direction-huge", lambda: modified_zippered(2, 60, 1.0, 6, direction=[1e308, 1e308]), r"direction"),
    ("shifted-D-nan", lambda: shifted(2, 40, 1.0, 3, D=NAN), r"\bD\b"),
    ("shifted-T-neg", lambda: shifted(2, 40, -1.0, 3), r"\bT\b"),
    # --- user-built lines and layouts
    ("line-amplitude-nan", lambda: _line(amplitude=(NAN,)), r"Line.amplitude"),
    ("line-offset-inf", lambda: _line(offset=(INF,)), r"Line.offset"),
    ("line-bounds-nan", lambda: _line(role="snow", bounds=(0.0, NAN)), r"Line.bounds"),
    ("line-index-float", lambda: _line(index=1.5), r"Line.index"),
    ("line-channel-float", lambda: _line(channels=(0.5,)), r"Line.channels"),
    ("layout-nyquist", lambda: Layout(16, 1.0, 1, (_line(index=8),)), r"line 8 .*Nyquist line Ns/2"),
    ("layout-channels-nan", lambda: Layout(16, 1.0, NAN, (_line(),)), r"channels"),
    ("synth-phases-nan", lambda: _flat().synthesize(phases=[NAN, 0.0, 0.0]), r"phases"),
    ("synth-scales-nan", lambda: _flat().synthesize(scales=[1.0, NAN, 1.0]), r"scales"),
    ("synth-phases-shape", lambda: _flat().synthesize(phases=[0.0]), r"phases"),
    ("synthesize-fn-phases-inf", lambda: synthesize(_flat(), np.array([0.0, INF, 0.0])), r"phases"),
    ("scaled-nan", lambda: _flat().scaled(NAN), r"factor"),
    ("scaled-neg", lambda: _flat().scaled(-1.0), r"factor"),
    # --- seeds
    ("seed-negative", lambda: random_phases(_flat(), -1), r"seed"),
    ("seed-float", lambda: random_phases(_flat(), 1.5), r"seed"),
    ("seed-bool", lambda: random_phases(_flat(), True), r"seed"),
    ("seed-datetime", lambda: random_phases(_flat(), datetime.datetime(2026, 1, 1)), r"seed"),
    ("seed-str", lambda: synthesize(_flat(), "random", seed="0"), r"seed"),
    # --- guidelines
    ("guide-tau_L-nan", lambda: zippered_design(**dict(SHELL, tau_L=NAN)), r"tau_L"),
    ("guide-tau_H-inf", lambda: zippered_design(**dict(SHELL, tau_H=INF)), r"tau_H"),
    ("guide-alpha-nan", lambda: shifted_design(**dict(SHELL, alpha=NAN)), r"alpha"),
    ("guide-beta-inf", lambda: prbs_design(**dict(SHELL, beta=INF)), r"beta"),
    ("guide-tau-1e308", lambda: zippered_design(1e308, 1e308, 1.0, 3.0, 1), r"tau_H.*band edge"),
    ("guide-prbs-tau-1e308", lambda: prbs_design(1e308, 1e308, 1.0, 3.0, 1), r"tau_H.*band edge"),
    ("guide-beta-1e300", lambda: zippered_design(1.0, 10.0, 1.0, 1e300, 1), r"beta"),
    ("guide-alpha-huge", lambda: zippered_design(1.0, 10.0, 1e300, 3.0, 1), r"alpha.*exceeds.*2\*\*31"),
    ("guide-tau_L-tiny", lambda: shifted_design(1e-300, 1.0, 1.0, 3.0, 2), r"tau_L.*exceeds.*2\*\*31"),
    ("guide-alpha-overflow", lambda: zippered_design(1e-300, 1e-300, 1e10, 3.0, 1), r"alpha.*band edge"),
    ("guide-m-huge", lambda: zippered_design(**dict(SHELL, m=10**20)), r"\bm\b.*exceeds"),
    ("guide-T-tiny", lambda: zippered_design(**SHELL, T=1e-300), r"\bT\b.*exceeds.*2\*\*31"),
    ("guide-T-nan", lambda: zippered_design(**SHELL, T=NAN), r"\bT\b"),
    ("guide-Ns-huge", lambda: zippered_design(**SHELL, Ns=10**30), r"Ns.*2\*\*31"),
    ("guide-Ns-inf", lambda: zippered_design(**SHELL, Ns=INF), r"Ns"),
    ("guide-prbs-T-tiny", lambda: prbs_design(**SHELL, T=1e-300), r"\bT\b.*exceeds.*2\*\*31"),
    ("guide-prbs-alpha-huge", lambda: prbs_design(1.0, 10.0, 1e300, 3.0, 1), r"\(limit\) nr <= 31.*alpha"),
    ("guide-prbs-nr-limit", lambda: prbs_design(1.0, 1e12, 1.0, 3.0, 1), r"\(limit\) nr <= 31"),
    ("guide-delta-inf", lambda: zippered_design(**SHELL, delta=INF), r"delta"),
    # --- gamma
    ("gamma-K-nan", lambda: gamma_range([[1.0, NAN], [1.0, 2.0]]), r"\bK\b"),
    ("gamma-direction-inf", lambda: gamma_range([[1.0, 0.5], [1.0, 2.0]], direction=[INF, 1.0]), r"direction"),
    ("gamma-half-width-str", lambda: gamma_range_envelope([[1.0, 0.5], [1.0, 2.0]], half_width="x"),
     r"half_width"),
    # --- metrics
    ("metrics-lags-inf", lambda: autocorrelation(np.arange(10.0), lags=INF), r"lags"),
    ("metrics-tol-str", lambda: friendliness_index([1.0, 2.0, 3.0], tol="a"), r"\btol\b"),
    ("metrics-T-nan", lambda: power_spectrum(np.ones(8), NAN), r"\bT\b"),
    ("metrics-x-nan", lambda: crest_factor([1.0, NAN, 2.0]), r"\bx\b"),
    ("metrics-N-inf", lambda: ccf_se_bound(INF, 1), r"\bN\b"),
    # --- plants
    ("plant-K-nan", lambda: LinearPlant([[(NAN, 1.0, 0.0)]]), r"\bK\b"),
    ("plant-tau-zero", lambda: LinearPlant([[(1.0, 0.0, 0.0)]]), r"tau"),
    ("plant-tau-inf", lambda: LinearPlant([[(1.0, INF, 0.0)]]), r"tau"),
    ("plant-theta-neg", lambda: LinearPlant([[(1.0, 1.0, -1.0)]]), r"theta"),
    ("plant-T-nan", lambda: model0().line_response([1, 2], 64, NAN), r"\bT\b"),
    ("plant-name", lambda: get_plant("nope"), r"plant name"),
    ("plant-zero-gain-excitation", lambda: LinearPlant([[0, 0], [(1.0, 2.0, 0.0), 0]]).check_excitation(
        [1, 2, 3], 64, 1.0), r"output y1"),
    ("plant-tau-1e300-excitation", lambda: LinearPlant([[(1.0, 1e300, 0.0)]]).check_excitation(
        [1, 2, 3], 64, 1.0), r"output y1"),
    ("limits-seed-helper", lambda: check_seed(-3), r"seed"),
    ("limits-budget-env", lambda: memory_budget(0), r"budget"),
]


def test_corpus_is_large_enough() -> None:
    assert len(CASES) >= 50
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("call, pattern", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_raises_input_error_naming_the_parameter(call: Callable[[], Any], pattern: str) -> None:
    with pytest.raises(InputError) as info:
        call()
    assert re.search(pattern, str(info.value)), str(info.value)


# ---------------------------------------------------------------------------------------- CLI
GUIDE = ["guideline", "--tau-low", "48", "--tau-high", "74", "--alpha", "2", "--beta", "3", "--channels", "2"]

CLI_GUIDELINE = [
    ("tau-nan", ["guideline", "--kind", "zippered", "--tau-low", "nan", "--tau-high", "74", "--alpha", "2",
                 "--beta", "3", "--channels", "2"], r"tau_L"),
    ("tau-1e308", ["guideline", "--kind", "prbs", "--tau-low", "1e308", "--tau-high", "1e308", "--alpha", "1",
                   "--beta", "3", "--channels", "1"], r"tau_H"),
    ("alpha-inf", [*GUIDE[:6], "inf", *GUIDE[7:], "--kind", "shifted"], r"alpha"),
    ("alpha-huge", [*GUIDE[:6], "1e300", *GUIDE[7:], "--kind", "zippered"], r"alpha.*2\*\*31"),
    ("prbs-nr-limit", ["guideline", "--kind", "prbs", "--tau-low", "1", "--tau-high", "1e12", "--alpha", "1",
                       "--beta", "3", "--channels", "1"], r"\(limit\) nr <= 31"),
    ("T-tiny", [*GUIDE, "--kind", "zippered", "--T", "1e-300"], r"\bT\b.*2\*\*31"),
    ("Ns-huge", [*GUIDE, "--kind", "zippered", "--Ns", str(10**12)], r"Ns.*2\*\*31"),
]


@pytest.mark.parametrize("argv, pattern", [c[1:] for c in CLI_GUIDELINE], ids=[c[0] for c in CLI_GUIDELINE])
def test_cli_guideline_bad_input_exits_2(argv: list[str], pattern: str, capsys: pytest.CaptureFixture) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(pattern, err), err


CLI_SIGNAL = [
    ("T-nan", 'layout = "flat"\nNs = 20\nT = nan\nns = 3\n', r"\bT\b"),
    ("hf-inf", 'layout = "flat"\nNs = 20\nT = 1.0\nns = 3\nhf = inf\n', r"\bhf\b"),
    ("Ns-huge", 'layout = "flat"\nNs = 1099511627776\nT = 1.0\nns = 3\n', r"Ns.*2\*\*31"),
    ("seed-neg", 'layout = "flat"\nNs = 20\nT = 1.0\nns = 3\nphases = "random"\nseed = -1\n', r"seed"),
    ("seed-float", 'layout = "flat"\nNs = 20\nT = 1.0\nns = 3\nphases = "random"\nseed = 1.5\n', r"seed"),
    ("seed-datetime", 'layout = "flat"\nNs = 20\nT = 1.0\nns = 3\nphases = "random"\nseed = 2026-01-01\n',
     r"seed"),
    ("gamma-nan", 'layout = "modified-zippered"\nchannels = 2\nNs = 60\nT = 1.0\nns = 6\ngamma = nan\n',
     r"gamma"),
    ("prbs-nr-32", 'layout = "prbs"\nT = 1.0\nnr = 32\nswitch = 1\n', r"nr"),
    ("prbs-switch-huge", 'layout = "prbs"\nT = 1.0\nnr = 5\nswitch = 1000000000000\n', r"switch_samples"),
    ("prbs-amplitude-nan", 'layout = "prbs"\nT = 1.0\nnr = 5\nswitch = 1\namplitude = nan\n', r"amplitude"),
]


@pytest.mark.parametrize("body, pattern", [c[1:] for c in CLI_SIGNAL], ids=[c[0] for c in CLI_SIGNAL])
def test_cli_signal_bad_input_exits_2(body: str, pattern: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text("[signal]\n" + body)
    assert main(["signal", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(pattern, err), err
    assert not (tmp_path / "out" / "signals.csv").exists()


# ------------------------------------------------------------------------ correct at the edge
def test_guideline_at_tiny_time_constants_is_the_scaled_design() -> None:
    """The guideline is scale-invariant in time (T and tau scale together, Ns and ns stay): tau = 1e-300
    gives the design of tau = 1 with T scaled by 1e-300."""
    ref = zippered_design(1.0, 1.0, 1.0, 3.0, 1)
    tiny = zippered_design(1e-300, 1e-300, 1.0, 3.0, 1)
    assert (tiny.Ns, tiny.ns) == (ref.Ns, ref.ns)
    assert tiny.T == pytest.approx(ref.T * 1e-300, rel=1e-9)
    assert tiny.feasible and all(math.isfinite(q.lhs) and math.isfinite(q.rhs) for q in tiny.inequalities)
    p_ref, p_tiny = prbs_design(1.0, 1.0, 1.0, 3.0, 1), prbs_design(1e-300, 1e-300, 1.0, 3.0, 1)
    assert (p_tiny.Ns, p_tiny.nr) == (p_ref.Ns, p_ref.nr)


def test_guideline_limit_is_reported_as_an_inequality() -> None:
    for d in (zippered_design(**SHELL, T=4), shifted_design(**SHELL, T=4), prbs_design(**SHELL, T=4)):
        (q,) = [q for q in d.inequalities if q.name.startswith("(limit) Ns")]
        assert q.holds and q.lhs == d.Ns and q.rhs == NS_MAX
    (q,) = [q for q in prbs_design(**SHELL, T=4).inequalities if q.name.startswith("(limit) nr")]
    assert q.holds and q.lhs == 5 and q.rhs == NR_GEN_MAX == 31


def test_guideline_longest_prbs_is_generatable_in_size() -> None:
    """A fixed Ns = 2**31 - 1 gives nr = 31 (the shared limit), fast (no loop over k)."""
    d = prbs_design(**SHELL, T=4, Ns=2**31 - 1)
    assert d.nr == NR_GEN_MAX and d.Ns == 2**31 - 1 and d.Ns <= NS_MAX
    with pytest.raises(InputError, match="memory budget"):  # the generator refuses by memory, not by size
        prbs_signal(d.nr, d.switch_samples, channels=2, D=d.D)


def test_long_fixed_Ns_multisine_design_is_fast_and_feasible() -> None:
    d = zippered_design(**SHELL, Ns=2**30)
    assert d.feasible and d.Ns == 2**30 and d.ns == 10


def test_prbs_vectorised_equals_register_and_is_maximal() -> None:
    from crident.signals.prbs import _register_bits

    for nr in (2, 3, 9, 14, 18):
        for st in (1, 2**nr - 1, 5 % (2**nr - 1) + 1):
            ref = 2.0 * _register_bits(nr, st, 2**nr - 1) - 1.0
            np.testing.assert_array_equal(prbs_sequence(nr, st), ref)
    s = prbs_sequence(22)  # 4.2e6 values, vectorised
    assert s.sum() == 1.0
    k = np.arange(100, 5000)  # the recurrence s[k] = XOR_t s[k - t] of the feedback polynomial (22, 21)
    b = (s > 0).astype(int)
    np.testing.assert_array_equal(b[k], b[k - 22] ^ b[k - 21])


def test_estimate_bytes_and_budget() -> None:
    assert estimate_bytes(100, 3, work_rows=1) == 100 * 4 * 8
    assert prbs_estimate_bytes(5, 2, 3) == 31 * 9 + 62 * 8 * 4
    x = prbs_signal(5, 2, channels=3, budget=prbs_estimate_bytes(5, 2, 3))  # exactly the budget: allowed
    assert x.shape == (62, 3)
    need = prbs_estimate_bytes(5, 2, 4)
    with pytest.raises(InputError, match=rf"would need about .* \({need} bytes\)"):
        prbs_signal(5, 2, channels=4, budget=need - 1)


def test_memory_budget_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CRIDENT_MEMORY_BUDGET", "1000")
    assert memory_budget() == 1000
    with pytest.raises(InputError, match="memory budget of 1000 B"):
        prbs_signal(8, 1)
    monkeypatch.setenv("CRIDENT_MEMORY_BUDGET", "lots")
    with pytest.raises(InputError, match="CRIDENT_MEMORY_BUDGET"):
        memory_budget()


def test_seed_accepts_integers_and_integral_floats() -> None:
    L = _flat()
    np.testing.assert_array_equal(random_phases(L, 7), random_phases(L, np.int64(7)))
    np.testing.assert_array_equal(random_phases(L, 7), random_phases(L, 7.0))
    assert random_phases(L, None).shape == (3,)


def test_long_time_constant_plant_response_is_exact() -> None:
    """tau = 1e300 min: the ZOH coefficients by expm1 keep b1 = K T/tau instead of 0, so the response is
    the (tiny) integrator-like value, not zero."""
    from crident.plants.linear import zoh_term_coefficients

    a, b1, b2, d = zoh_term_coefficients(2.0, 1e300, 0.5, 1.0)
    assert a == 1.0 and b1 == pytest.approx(2.0 * 0.5e-300, rel=1e-12)
    assert b2 == pytest.approx(2.0 * 0.5e-300, rel=1e-12) and d == 0
    P = LinearPlant([[(1.0, 1e100, 0.0)]])
    power = P.check_excitation([1, 2], 64, 1.0)  # tiny but representable: accepted
    H = P.line_response([1, 2], 64, 1.0)[:, 0, 0]
    z = np.exp(-2j * np.pi * np.array([1, 2]) / 64)
    np.testing.assert_allclose(H, 1e-100 * z / (1 - z), rtol=1e-9)
    assert power[0] == pytest.approx(np.sum(np.abs(H) ** 2), rel=1e-12)


def test_gamma_range_is_scale_invariant_at_the_ends_of_the_float_range() -> None:
    """gamma_j does not change under K -> c K: Model0 scaled by 1e306 or 1e-300 gives (2.78)."""
    K = np.array([[87.8, -86.4], [108.2, -109.6]])
    ref = gamma_range(K)
    for c in (1e306, 1e-300):
        np.testing.assert_allclose(gamma_range(c * K), ref, rtol=1e-12)
    assert ref == pytest.approx((56.68, 88.60), abs=0.005)


def test_modified_zippered_bands_omit_the_dropped_nyquist_line() -> None:
    L = modified_zippered(2, 36, 1.0, 9)  # correlated line 3*6 = 18 = Ns/2
    assert L.meta["nyquist"]["dropped"] == [18]
    assert 18 not in L.meta["bands"]["primary"] and max(L.meta["bands"]["primary"]) == 17


def test_zero_gain_plant_is_legal_but_check_excitation_names_the_dead_output() -> None:
    P = LinearPlant([[(1.0, 2.0, 0.0), 0], [0, 0]])
    np.testing.assert_array_equal(P.gain(), [[1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(InputError, match="output y2"):
        P.check_excitation([1, 2, 3], 32, 1.0)
    assert model0().check_excitation([1, 2, 3], 210, 15.0).shape == (2,)
