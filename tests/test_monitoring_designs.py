"""The monitoring stage designs of Tables 10 and 11 (crident.monitoring.designs), against the thesis' tables."""

from __future__ import annotations

import numpy as np
import pytest
from crident.solvers import SolveWarning

from crident.errors import InputError, SolveFailed
from crident.monitoring import designs as D
from crident.reproduce.paper import table
from crident.signals import guidelines


@pytest.fixture(scope="module")
def t11() -> dict[str, D.StageDesign]:
    return D.table11_designs(polya_starts=2, seed=0)


@pytest.fixture(scope="module")
def t10() -> dict[str, D.StageDesign]:
    return D.table10_designs(starts=1, seed=0)


def _paper11() -> dict[str, dict]:
    return {r["stage"]: r for r in table("table11_jacobsen_skogestad_monitoring")["rows"]}


def _line_amplitudes(x: np.ndarray) -> np.ndarray:
    """Cosine amplitude of every DFT line of each channel, shape (Ns//2 + 1, m) (independent of the synthesis)."""
    X = np.fft.rfft(x, axis=0) / x.shape[0]
    A = 2 * np.abs(X)
    A[0] /= 2
    return A


@pytest.mark.parametrize("stage", ["1", "2", "3a", "3b"])
def test_table11_guideline_numbers_are_the_printed_ones(t11, stage):
    d, p = t11[stage], _paper11()[stage]
    assert d.Ns == p["Ns"] and d.guideline.ns == p["ns"]
    assert d.T == table("table11_jacobsen_skogestad_monitoring")["T"] == 8.0
    assert abs(d.guideline.w_low - p["w_low"]) <= 5e-5 and abs(d.guideline.w_high - p["w_high"]) <= 5e-5
    decimals = len(str(p["cycle_hours"]).split(".")[1])  # 66.7 is printed to 1 decimal, the others to 2
    assert round(d.cycle_hours, decimals) == p["cycle_hours"]
    assert d.guideline.inputs["tau_H"] == p["tau_H"] and d.guideline.inputs["tau_L"] == p["tau_L"]
    assert all(q.holds for q in d.guideline.inequalities)
    if stage == "3b":
        assert d.guideline.D == p["D"] == 79 and d.kind == "closed"
    else:
        assert d.kind == "open"


def test_table11_stage2_beta_slip():
    p = _paper11()["2"]
    printed = guidelines.zippered_design(15, 106, 2, p["beta"], 2, T=8)
    assert (printed.Ns, printed.ns) == (334, 29) != (p["Ns"], p["ns"])
    assert D.TABLE11_STAGES["2"]["beta"] == 3


@pytest.mark.parametrize("stage,peak", [("1", 0.4), ("2", 12.0), ("3a", 14.0), ("3b", 0.2)])
def test_table11_peaks_after_scaling(t11, stage, peak):
    d = t11[stage]
    assert abs(float(d.peak.max()) - peak) <= 1e-9
    if stage in ("1", "3b"):  # independent (zippered) or identical (shifted) channels: each at its peak
        assert np.all(np.abs(d.peak - peak) <= 1e-9)
    else:  # one common factor keeps the correlated direction
        assert d.scale[0] == d.scale[1]
        v = np.asarray(D.TABLE11_STAGES[stage]["direction"])
        assert np.allclose(d.info["effective_direction"], v / np.linalg.norm(v), atol=1e-12)


@pytest.mark.parametrize("stage", ["1", "2", "3a", "3b"])
def test_table11_cycle_is_its_spectrum(t11, stage):
    """The period's DFT has the layout's lines at the layout's amplitudes times the scale, and nothing else."""
    d = t11[stage]
    A = _line_amplitudes(np.asarray(d.period))
    want = np.zeros_like(A)
    for ln in d.layout.lines:
        for c, a in zip(ln.channels, ln.amplitude, strict=True):
            want[ln.index, c] = a * d.scale[c]
    assert np.max(np.abs(A - want)) <= 1e-9 * max(1.0, float(np.max(want)))


def test_table11_modified_zippered_gamma_and_direction(t11):
    for stage in ("2", "3a"):
        d, p = t11[stage], _paper11()[stage]
        assert d.layout.kind == "modified-zippered"
        assert abs(d.layout.meta["gamma"] - p["gamma"]) <= 5e-3  # 46.574 / 69.45 printed as 46.57 / 69.45
        v = np.asarray(p["direction"]) / np.linalg.norm(p["direction"])
        assert np.allclose(d.layout.meta["direction_re"], v, atol=1e-15)
        # a correlated line carries gamma sqrt(m) |v_c| times the uncorrelated amplitude
        corr = [ln for ln in d.layout.lines if ln.role == "correlated" and ln.index < 3 * (d.layout.meta["ns_prime"]
                                                                                          + 1)]
        assert np.allclose(corr[0].amplitude, d.layout.meta["gamma"] * np.sqrt(2) * np.abs(v), rtol=1e-12)


def test_table11_shifted_channel_is_delayed_copy(t11):
    d = t11["3b"]
    x = np.asarray(d.period)
    assert np.max(np.abs(x[:, 1] - np.roll(x[:, 0], d.guideline.D))) <= 1e-12


def test_table11_mpc_tuning():
    # stage 2: the Section 7.2 text (captions say 0.2); 3b runs "the MPC controller with tuning parameter used in
    # Stage 2" (Section 7.4; its captions say 0.2)
    want = {"1": 0.5, "2": 0.3, "3a": 0.13, "3b": 0.3}
    for k, s in want.items():
        assert D.TABLE11_STAGES[k]["uwt_scale"] == s
    assert {k: D.TABLE11_STAGES[k]["lags"] for k in want} == {"1": 256, "2": 256, "3a": 128, "3b": 64}  # the text
    quick = D.table11_designs(quick=True, polya_starts=1)
    assert all(D.TABLE11_QUICK_LAGS[k] < quick[k].Ns for k in want)  # a lag window shorter than the quick cycle
    d = D.TABLE11_STAGES
    assert [d[k]["cycles"] for k in ("1", "2", "3a", "3b")] == [r["cycles"] for r in
                                                                  table("table11_jacobsen_skogestad_monitoring")["rows"]]


@pytest.mark.parametrize("stage", ["1", "2", "3"])
def test_table10_limits_and_crest_factor(t10, stage):
    d = t10[stage]
    row = table("table10_siso_monitoring")["rows"][int(stage) - 1]
    lim = D.TABLE10_STAGES[stage]
    assert d.result.ok
    assert float(d.max_move[0]) <= lim["max_du"] + 1e-9
    assert float(d.peak[0]) <= lim["max_abs_u"] + 1e-9
    # one limit is met with equality (the design uses the room the limits leave)
    assert min(lim["max_du"] - float(d.max_move[0]), lim["max_abs_u"] - float(d.peak[0])) <= 1e-6
    cf = d.metrics()[0]["CF"]
    assert cf <= row["u"]["CF"] * 1.05
    # the crest factor is the recomputed one of the period
    x = np.asarray(d.period)[:, 0]
    assert cf == pytest.approx(np.max(np.abs(x)) / np.sqrt(np.mean(x * x)), rel=1e-12)


def test_table10_spectra(t10):
    """Stages 1-2: flat primary band, snow only above it; stage 3: the control-relevant shape on the band."""
    for stage in ("1", "2"):
        d = t10[stage]
        A = _line_amplitudes(np.asarray(d.period))[:, 0]
        ns = d.guideline.ns
        prim = A[1:ns + 1]
        assert np.allclose(prim, prim[0], rtol=1e-9)
        assert np.all(A[ns + 1:] <= D.SNOW_BOUNDS[1] * prim[0] * (1 + 1e-9))
        assert np.max(A[ns + 1:]) > 1e-3 * prim[0]  # the snow is used
    d = t10["3"]
    A = _line_amplitudes(np.asarray(d.period))[:, 0]
    ns = d.guideline.ns
    shape = D.control_relevant_amplitudes(np.arange(1, ns + 1), d.Ns, d.T)
    assert np.allclose(A[1:ns + 1] / A[1:ns + 1].max(), shape, rtol=1e-9)
    assert np.max(A[ns + 1:]) <= 1e-9


def test_control_relevant_shape_closed_form():
    # tau = tau_cl: eta (1 - eta) / p = tau s / (tau s + 1)
    w = 2 * np.pi * np.arange(1, 6) / (50 * 2.0)
    a = D.control_relevant_amplitudes(np.arange(1, 6), 50, 2.0)
    want = 10 * w / np.sqrt(1 + (10 * w) ** 2)
    assert np.allclose(a, want / want.max(), rtol=1e-14)


def test_refusals():
    with pytest.raises(InputError, match="stage"):
        D.table11_design("4")
    with pytest.raises(InputError, match="stage"):
        D.table10_design("3a")
    with pytest.raises(InputError, match="peak"):
        D.scale_channels(np.ones((4, 2)), -1.0)
    with pytest.raises(InputError, match="channel 1"):
        D.scale_channels(np.c_[np.ones(4), np.zeros(4)], 1.0)
    with pytest.raises(InputError, match="max_du"):
        D.limited_stage("x", "flat-snow", 5, 20, 2, 3, T=2.0, max_du=0.0, max_abs_u=1.0)
    with pytest.warns(SolveWarning), pytest.raises(SolveFailed, match="stage x: infeasible"):
        # T = 7 leaves one snow line: |du| <= 0.5 cannot be met at that power, and it is never a normal result
        D.limited_stage("x", "flat-snow", 5, 20, 2, 3, T=7.0, max_du=0.5, max_abs_u=1.0, starts=1)
    with pytest.raises(InputError, match="spectrum"):
        D.guideline_stage("x", "prbs", 15, 67, 2, 3, 2, T=8.0, peak=1.0)


def test_table11_stage2_uncorrelated_lines_at_stage1_magnitude(t11):
    """Section 7.2: the uncorrelated harmonics of stage 2 at the stage-1 line magnitude give |u| = 12; with the
    printed peaks the two amplitudes agree to a few per cent (1.04 with these phases)."""
    a1 = t11["1"].scale * t11["1"].layout.meta["amplitude"]
    a2 = t11["2"].scale * t11["2"].layout.meta["amplitude"]
    assert np.all(np.abs(a2 / a1 - 1) < 0.06)
