"""Tests of crident.signals.guidelines: the thesis design choices, minimality, and refusals.

Reference numbers are copied from the thesis (Lee & Rivera) with their table / equation:

* Model0 (Section 4.1, after (2.48)): tau_L = tau_H = 75, alpha = 7.5, beta = 3.33, T = 15 ->
  ns = 26, Ns = 210.  The text quotes w_low = 0.0167, w_high = 0.40 there, which is a slip: those
  are the Weischedel-McAvoy values (Table 7); tau = 75 gives 1/(3.33*75) = 0.0040 and 7.5/75 = 0.10.
* Shell fractionator (Table 1, Section 6): tau_H = 74, tau_L = 48, alpha = 2, beta = 3, T = 4,
  w_low = 0.0045, w_high = 0.0417; zippered Ns = 698, shifted Ns = 350 with D = 175, PRBS
  T_sw = 64, Ns = 496 (= 31 x 16), D = 248; Figure 22 (m = 3): D = 166 samples.
* Weischedel-McAvoy (Table 7, Section 9.1.4): tau_L = 5, tau_H = 20, alpha = 2, beta = 3, T = 2,
  w_low = 0.0167, w_high = 0.400; zippered Ns = 378, shifted Ns = 190, D = 95, ns = 25.
* Jacobsen-Skogestad (Table 11): T = 8, tau_L = 15, alpha = 2, beta = 3; stages tau_H = 194 / 106 /
  67 give zippered Ns = 916 / 500 / 316, ns = 78 / 43 / 27, w_low = 0.0017 / 0.0031 / 0.0050,
  w_high = 0.1333; stage 3b shifted Ns = 158, D = 79.  Table 11 prints beta = 2 for stage 2, a slip:
  w_low = 0.0031 = 1/(3 * 106) needs beta = 3.
"""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crident.signals.guidelines import (
    Design,
    InfeasibleDesignError,
    bandwidth,
    design,
    prbs_design,
    round_down_to_grid,
    shifted_design,
    zippered_design,
)

# ------------------------------------------------------------------------------------------------
# independent transcriptions of the thesis inequalities (not the module's code)


def zippered_ok(ns, Ns, T, w_low, w_high, m, delta=0):
    """(2.42)-(2.44) for a candidate (ns, Ns) at sampling time T."""
    eps = 1e-9
    return (
        (1 + delta) * w_high / w_low <= ns + delta + eps
        and ns + delta <= Ns / (2 * m) + eps
        and T <= math.pi / w_high + eps
        and T <= math.pi / (w_high - w_low) * (ns - 1) / (ns + delta) + eps
        and 2 * math.pi * m * (1 + delta) / (w_low * T) <= Ns + eps
        and Ns <= 2 * math.pi * m * (ns + delta) / (w_high * T) + eps
    )


def shifted_ok(ns, Ns, T, w_low, w_high, m, delta=0):
    """(2.96)/(2.99)-(2.101) for a candidate (ns, Ns) at sampling time T."""
    eps = 1e-9
    return (
        ns + delta >= max((1 + delta) * w_high / w_low, m / (2 * math.pi) * w_high / w_low) - eps
        and T <= min(math.pi / w_high, math.pi / (w_high - w_low) * (ns - 1) / (ns + delta)) + eps
        and max(2 * (ns + delta), 2 * math.pi * (1 + delta) / (w_low * T), m / (w_low * T)) <= Ns + eps
        and Ns <= 2 * math.pi * (ns + delta) / (w_high * T) + eps
    )


MODEL0 = dict(tau_L=75, tau_H=75, alpha=7.5, beta=3.33, m=2)
SHELL = dict(tau_L=48, tau_H=74, alpha=2, beta=3, m=2)
WM = dict(tau_L=5, tau_H=20, alpha=2, beta=3, m=2)


def js(tau_H):
    return dict(tau_L=15, tau_H=tau_H, alpha=2, beta=3, m=2)


# ------------------------------------------------------------------------------------------------
# bandwidth (2.7)


@pytest.mark.parametrize(
    "prior, w_low, w_high",
    [
        (SHELL, 0.0045, 0.0417),  # Table 1
        (WM, 0.0167, 0.400),  # Table 7
        (js(194), 0.0017, 0.1333),  # Table 11 stage 1
        (js(106), 0.0031, 0.1333),  # Table 11 stage 2 (needs beta = 3, not the printed 2)
        (js(67), 0.0050, 0.1333),  # Table 11 stage 3
        (MODEL0, 0.0040, 0.10),  # not the 0.0167 / 0.40 printed in Section 4.1 (slip)
    ],
)
def test_bandwidth_matches_tables(prior, w_low, w_high):
    lo, hi = bandwidth(prior["tau_L"], prior["tau_H"], prior["alpha"], prior["beta"])
    assert round(lo, 4) == w_low
    assert round(hi, 4) == w_high


def test_model0_quoted_band_is_the_weischedel_mcavoy_band():
    lo0, hi0 = bandwidth(75, 75, 7.5, 3.33)
    lo_wm, hi_wm = bandwidth(5, 20, 2, 3)
    assert (round(lo_wm, 4), round(hi_wm, 2)) == (0.0167, 0.40)
    assert abs(lo0 - 0.0167) > 0.01 and abs(hi0 - 0.40) > 0.25


def test_js_stage2_beta_slip():
    """With the printed beta = 2 stage 2 would give w_low = 0.0047 and a different design."""
    printed = zippered_design(15, 106, 2, 2, 2, T=8)
    assert round(printed.w_low, 4) == 0.0047
    assert (printed.ns, printed.Ns) != (43, 500)
    assert (zippered_design(15, 106, 2, 3, 2, T=8).ns, zippered_design(15, 106, 2, 3, 2, T=8).Ns) == (43, 500)


# ------------------------------------------------------------------------------------------------
# the thesis designs


@pytest.mark.parametrize(
    "label, prior, T, ns, Ns",
    [
        ("Model0 (Sec. 4.1)", MODEL0, 15, 26, 210),
        ("Shell (Table 1)", SHELL, 4, 10, 698),
        ("Weischedel-McAvoy (Table 7, Table 5 case A)", WM, 2, 25, 378),
        ("Jacobsen-Skogestad stage 1 (Table 11)", js(194), 8, 78, 916),
        ("Jacobsen-Skogestad stage 2 (Table 11)", js(106), 8, 43, 500),
        ("Jacobsen-Skogestad stage 3a (Table 11)", js(67), 8, 27, 316),
    ],
)
def test_zippered_thesis_choices(label, prior, T, ns, Ns):
    d = zippered_design(**prior, T=T)
    assert (d.ns, d.Ns) == (ns, Ns), label
    assert d.kind == "zippered" and d.D is None and d.T == T
    assert d.feasible
    assert zippered_ok(d.ns, d.Ns, d.T, d.w_low, d.w_high, prior["m"])


@pytest.mark.parametrize(
    "label, prior, T, ns, Ns, D",
    [
        ("Shell (Table 1)", SHELL, 4, 10, 350, 175),
        ("Weischedel-McAvoy (Table 7)", WM, 2, 25, 190, 95),
        ("Jacobsen-Skogestad stage 3b (Table 11)", js(67), 8, 27, 158, 79),
    ],
)
def test_shifted_thesis_choices(label, prior, T, ns, Ns, D):
    d = shifted_design(**prior, T=T)
    assert (d.ns, d.Ns, d.D) == (ns, Ns, D), label
    assert d.D * prior["m"] == d.Ns  # (2.93)
    assert shifted_ok(d.ns, d.Ns, d.T, d.w_low, d.w_high, prior["m"])


def test_model0_iteration_uses_2_45():
    """(2.42) gives ns = 25 but no integer Ns fits (2.44) at T = 15; (2.45) moves ns to 26."""
    d = zippered_design(**MODEL0, T=15)
    assert d.iterations == ((25, 210), (26, 210))
    lo = 2 * math.pi * 2 / (d.w_low * 15)
    assert lo > 209 and 2 * math.pi * 2 * 25 / (d.w_high * 15) < 210  # empty (2.44) interval at ns = 25
    (i245,) = [q for q in d.inequalities if q.name.startswith("(2.45)")]
    assert 25 < i245.lhs <= 26 and i245.holds


def test_weischedel_mcavoy_24_lines_close_the_interval_exactly():
    """w_high/w_low = 24 exactly; at ns = 24 the bounds of (2.44) coincide at 120 pi (no integer)."""
    d = zippered_design(**WM, T=2)
    assert d.iterations[0][0] == 24 and d.ns == 25


def test_shell_prbs():
    d = prbs_design(**SHELL, T=4)
    assert (d.T_sw, d.nr, d.Ns, d.switch_samples, d.D) == (64.0, 5, 496, 16, 248)  # Table 1
    assert d.Ns == (2**d.nr - 1) * d.switch_samples
    assert d.cycle_minutes == 1984.0  # Table 1, 1 cycle (min)
    assert d.ns is None
    # T_sw is the largest multiple of T within (2.84): one more T would break it
    assert d.T_sw <= 2.8 * 48 / 2 < d.T_sw + 4
    # nr is the smallest register with (2.88)
    assert 2 ** (d.nr - 1) - 1 < 2 * math.pi * 3 * 74 / d.T_sw <= 2**d.nr - 1


def test_shell_prbs_three_channels_figure22():
    d = prbs_design(48, 74, 2, 3, 3, T=4)
    assert (d.Ns, d.T_sw, d.D) == (496, 64.0, 166)  # Figure 22: D = 166 x T = 664 min


def test_prbs_shift_bound_binds_for_many_channels():
    """(2.87): with many channels m ceil(5 tau_H/T_sw) exceeds (2.86) and sets nr."""
    d = prbs_design(48, 74, 2, 3, 8, T=4)
    d_min = math.ceil(5 * 74 / 64)
    assert 2 ** (d.nr - 1) - 1 < 8 * d_min <= 2**d.nr - 1
    assert d.D * 4 >= 5 * 74  # (2.85) in minutes


# ------------------------------------------------------------------------------------------------
# minimality and general properties


def _brute_min(ok, T, w_low, w_high, m, quantum, delta=0):
    for Ns in range(quantum, 100000, quantum):
        for ns in range(1, Ns):
            if ok(ns, Ns, T, w_low, w_high, m, delta):
                return ns, Ns
    raise AssertionError("no design found")


@pytest.mark.parametrize("prior, T", [(MODEL0, 15), (SHELL, 4), (WM, 2), (js(67), 8), (SHELL, 20)])
def test_chosen_design_is_the_shortest(prior, T):
    z = zippered_design(**prior, T=T)
    assert (z.ns, z.Ns) == _brute_min(zippered_ok, T, z.w_low, z.w_high, prior["m"], 2)
    s = shifted_design(**prior, T=T)
    assert (s.ns, s.Ns) == _brute_min(shifted_ok, T, s.w_low, s.w_high, prior["m"], math.lcm(2, prior["m"]))


@settings(max_examples=40, deadline=None)
@given(
    tau_L=st.floats(1.0, 50.0),
    spread=st.floats(1.0, 4.0),
    alpha=st.floats(1.0, 4.0),
    beta=st.floats(2.0, 5.0),
    m=st.integers(1, 3),
    delta=st.integers(0, 2),
    frac=st.floats(0.2, 0.95),
    kind=st.sampled_from(["zippered", "shifted"]),
)
def test_random_designs_feasible_and_minimal(tau_L, spread, alpha, beta, m, delta, frac, kind):
    tau_H = tau_L * spread
    w_low, w_high = bandwidth(tau_L, tau_H, alpha, beta)
    T = frac * math.pi / w_high
    d = design(kind, tau_L, tau_H, alpha, beta, m, delta, T=T)
    ok = zippered_ok if kind == "zippered" else shifted_ok
    assert d.feasible and ok(d.ns, d.Ns, d.T, w_low, w_high, m, delta)
    quantum = 2 if kind == "zippered" else math.lcm(2, m)
    assert d.Ns % quantum == 0
    # no shorter admissible Ns admits any ns
    for Ns in range(quantum, d.Ns, quantum):
        assert not any(ok(ns, Ns, T, w_low, w_high, m, delta) for ns in range(1, Ns + 1))
    # and no smaller ns works with the chosen Ns
    assert not any(ok(ns, d.Ns, T, w_low, w_high, m, delta) for ns in range(1, d.ns))


def test_inequality_report_is_complete_and_named():
    d = zippered_design(**SHELL, T=4)
    names = [q.name for q in d.inequalities]
    assert "(2.42) (1+delta) w_high/w_low <= ns+delta" in names
    for eq in ("(2.42)", "(2.43)", "(2.44)", "(2.45)", "(2.38)"):
        assert any(n.startswith(eq) for n in names)
    for q in d.inequalities:
        assert q.holds == (q.lhs <= q.rhs * (1 + 1e-9))
    (lo,) = [q for q in d.inequalities if q.name == "(2.44) 2 pi m (1+delta)/(w_low T) <= Ns"]
    assert lo.lhs == pytest.approx(4 * math.pi * 222 / 4) and lo.rhs == 698
    s = shifted_design(**SHELL, T=4)
    assert any(q.name.startswith("(2.94)") for q in s.inequalities)
    assert any(q.name.startswith("(2.95) m/(w_low T)") for q in s.inequalities)
    p = prbs_design(**SHELL, T=4)
    assert {q.name[:6] for q in p.inequalities} >= {"(2.84)", "(2.85)", "(2.86)", "(2.87)"}


def test_to_dict_is_json_ready():
    for d in (zippered_design(**SHELL, T=4), shifted_design(**SHELL, T=4), prbs_design(**SHELL, T=4)):
        out = json.loads(json.dumps(d.to_dict(), allow_nan=False))
        assert {"w_low", "w_high", "ns", "T", "Ns", "inequalities"} <= set(out)
        assert all(set(q) == {"name", "lhs", "rhs", "holds"} for q in out["inequalities"])
        assert out["Ns"] == d.Ns
    assert "D" not in zippered_design(**SHELL, T=4).to_dict()
    assert prbs_design(**SHELL, T=4).to_dict()["T_sw"] == 64.0
    assert isinstance(zippered_design(**SHELL, T=4), Design)


# ------------------------------------------------------------------------------------------------
# free T, fixed Ns


def test_round_down_to_grid():
    assert round_down_to_grid(31.4159) == 30.0
    assert round_down_to_grid(7.85) == 7.0
    assert round_down_to_grid(0.785) == 0.7
    assert round_down_to_grid(67.2, lower=65) == 67.0
    assert round_down_to_grid(67.2, lower=67.1) == 67.2
    with pytest.raises(ValueError, match="x must"):
        round_down_to_grid(0.0)


def test_free_T_is_largest_allowed_rounded_down():
    d = zippered_design(**MODEL0)
    bound = min(math.pi / d.w_high, math.pi / (d.w_high - d.w_low) * 24 / 25)  # (2.43) at ns = 25
    assert d.T == 30.0 and d.T <= bound < 40.0
    assert (d.ns, d.Ns) == (26, 106)
    assert zippered_design(**MODEL0, T=30).Ns == d.Ns
    p = prbs_design(**SHELL)
    assert p.T == p.T_sw == 60.0  # 2.8 * 48/2 = 67.2 rounded down


def test_fixed_Ns_and_T():
    d = zippered_design(**SHELL, T=4, Ns=700)
    assert (d.ns, d.Ns) == (10, 700)
    d = zippered_design(**SHELL, T=4, Ns=1200)
    # ns grows with Ns through the upper bound of (2.44): ns >= w_high Ns T/(2 pi m)
    assert d.ns == math.ceil(d.w_high * 1200 * 4 / (4 * math.pi))
    assert zippered_ok(d.ns, 1200, 4, d.w_low, d.w_high, 2)


def test_fixed_Ns_free_T():
    d = zippered_design(**SHELL, Ns=698)
    assert d.ns == 10 and zippered_ok(d.ns, 698, d.T, d.w_low, d.w_high, 2)
    assert 4.0 <= d.T
    d = prbs_design(**SHELL, T=4, Ns=372)
    assert (d.T_sw, d.nr) == (48.0, 5)  # 31 x 12 samples: shorter than the thesis' 496


# ------------------------------------------------------------------------------------------------
# refusals


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(SHELL, tau_L=0), "tau_L must be finite and > 0"),
        (dict(SHELL, tau_L=-5), "tau_L must be finite and > 0"),
        (dict(SHELL, tau_H=0), "tau_H must be finite and > 0"),
        (dict(SHELL, alpha=0), "alpha must be finite and > 0"),
        (dict(SHELL, alpha=-1), "alpha must be finite and > 0"),
        (dict(SHELL, beta=0), "beta must be finite and > 0"),
        (dict(SHELL, m=0), r"m \(number of input channels\) must be an integer >= 1"),
        (dict(SHELL, m=1.5), r"m \(number of input channels\) must be an integer"),
        (dict(SHELL, delta=-1), r"delta .* must be an integer >= 0"),
        (dict(SHELL, delta=0.5), r"delta .* must be an integer >= 0"),
        (dict(SHELL, tau_L=80), r"tau_L must not exceed tau_H \(2.21"),
        (dict(SHELL, T=-4), "T must be finite and > 0"),
        (dict(SHELL, Ns=1), r"Ns .* must be an integer >= 2"),
    ],
)
@pytest.mark.parametrize("kind", ["zippered", "shifted", "prbs"])
def test_bad_input_is_refused(kind, kwargs, match):
    with pytest.raises(ValueError, match=match):
        design(kind, **kwargs)


def test_unknown_kind():
    with pytest.raises(ValueError, match="kind must be one of"):
        design("chirp", **SHELL, T=4)


def test_lines_above_nyquist_are_refused():
    # pi / w_high = 75.4 min for Shell
    with pytest.raises(InfeasibleDesignError, match=r"\(2.43\) T <= pi/w_high fails: 80 > 75.398"):
        zippered_design(**SHELL, T=80)
    with pytest.raises(InfeasibleDesignError, match=r"\(2.100\) T <= pi/w_high fails"):
        shifted_design(**SHELL, T=80)
    with pytest.raises(InfeasibleDesignError,
                       match=r"\(2.84\) T <= T_sw <= 2.8 tau_L/alpha fails: 70 > 67.2"):
        prbs_design(**SHELL, T=70)


def test_fixed_Ns_too_short_for_lines_is_refused():
    # T = 75 < pi/w_high: (2.44) lower bound 37.2 <= 38, but ns = 10 lines need 2m ns = 40 samples
    with pytest.raises(InfeasibleDesignError, match=r"\(2.42\) ns\+delta <= Ns/\(2m\) fails: 10 > 9.5"):
        zippered_design(**SHELL, T=75, Ns=38)
    with pytest.raises(InfeasibleDesignError, match=r"\(2.42\) ns\+delta <= Ns/\(2m\) fails: 10 > 7.5"):
        zippered_design(**SHELL, Ns=30)
    with pytest.raises(InfeasibleDesignError, match=r"\(2.44\) 2 pi m \(1\+delta\)/\(w_low T\) <= Ns fails: "
                                                    r"697.4\d* > 600"):
        zippered_design(**SHELL, T=4, Ns=600)
    with pytest.raises(InfeasibleDesignError, match=r"\(2.101\) 2 pi \(1\+delta\)/\(w_low T\) <= Ns fails"):
        shifted_design(**SHELL, T=4, Ns=300)
    with pytest.raises(InfeasibleDesignError, match=r"\(2.86\) 2 pi beta tau_H/T_sw <= 2\^nr - 1 fails"):
        prbs_design(**SHELL, T=4, Ns=124)  # 31 x 4: T_sw = 16 min is far too short for (2.86)
    with pytest.raises(InfeasibleDesignError, match="is not"):
        prbs_design(**SHELL, T=4, Ns=500)


def test_shifted_fixed_Ns_must_be_multiple_of_m():
    with pytest.raises(ValueError, match=r"Ns must be a multiple of m = 2 .*\(2.93\)"):
        shifted_design(**SHELL, T=4, Ns=351)


def test_infeasible_error_is_value_error():
    assert issubclass(InfeasibleDesignError, ValueError)


@pytest.mark.parametrize("tau_H", [74.0, 1e3, 1e5, 1e7, 1e9])
@pytest.mark.parametrize("m", [1, 3])
def test_prbs_guideline_and_generator_share_the_limit(tau_H, m):
    """Every PRBS design fits the generator's size limit (nr <= NR_GEN_MAX, Ns <= NS_MAX) and reports
    it; a request beyond it is refused with the limit inequality named, never with nr > 31."""
    from crident.errors import InputError
    from crident.signals.limits import NS_MAX
    from crident.signals.prbs import NR_GEN_MAX, _check_size

    try:
        d = prbs_design(1.0, tau_H, 1.0, 3.0, m)
    except InputError as exc:
        assert "(limit) nr <= 31" in str(exc)
        assert 2 * math.pi * 3.0 * tau_H / 2.8 > 2**NR_GEN_MAX - 1 or m * 5 * tau_H / 2.8 > 2**NR_GEN_MAX - 1
        return
    assert d.nr <= NR_GEN_MAX and d.Ns == (2**d.nr - 1) * d.switch_samples <= NS_MAX
    names = {q.name.split(" (")[0]: q for q in d.inequalities}
    assert names["(limit) nr <= 31"].holds and names["(limit) Ns <= 2**31 samples"].holds
    _check_size(d.nr, d.switch_samples, m, budget=2**62)  # the generator accepts the size
