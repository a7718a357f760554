"""crident.frequency: the FrequencyResponse object and the ETFE (3.2) from multi-cycle periodic data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.plants.named import model0, shell_fractionator

from crident.errors import InputError
from crident.frequency import FrequencyResponse, etfe
from crident.frequency import spectral as spa_mod
from crident.frequency.arx import arx_response
from crident.frequency.spectral import spa
from crident.signals import layouts

T = 4.0
NS = 200
SKIP = 3  # Model0 (tau = 75 min): three cycles of 800 min leave a transient below 1e-14 of the response


def _record(plant, layout, cycles, seed):
    rng = np.random.default_rng(seed)
    u1 = layout.synthesize(phases=rng.uniform(0, 2 * np.pi, layout.n_lines))
    u = np.tile(u1, (cycles, 1))
    y, _ = plant.simulate(u, T)
    return u, y


@pytest.mark.parametrize("plant", [model0(), shell_fractionator()], ids=["model0", "shell"])
@pytest.mark.parametrize("with_layout", [True, False], ids=["layout", "detected"])
def test_etfe_equals_line_response_on_noise_free_zippered_data(plant, with_layout):
    lay = layouts.zippered(2, NS, T, ns=10, na=3, hf=0.2)
    u, y = _record(plant, lay, SKIP + 3, seed=1)
    f = etfe(u, y, NS, T, skip_cycles=SKIP, layout=lay if with_layout else None)
    assert f.indices.tolist() == sorted(set(lay.indices.tolist()))
    truth = plant.line_response(f.indices, NS, T)
    assert f.relative_error(truth) < 1e-10
    # each element only on the lines its input excites (zippered: input j alone on its lines)
    for j in range(2):
        exc = np.isin(f.indices, lay.excited_indices(j))
        assert np.array_equal(f.defined[:, :, j], np.repeat(exc[:, None], 2, axis=1))
        assert np.all(np.isnan(f.response[~exc, :, j]))
    np.testing.assert_allclose(f.frequencies, 2 * np.pi * f.indices / (NS * T), rtol=0, atol=0)


def test_transient_is_what_skip_cycles_removes():
    lay = layouts.zippered(2, NS, T, ns=10)
    u, y = _record(model0(), lay, 4, seed=2)
    truth = model0().line_response(etfe(u, y, NS, T, skip_cycles=3).indices, NS, T)
    err0 = etfe(u, y, NS, T, skip_cycles=0).relative_error(truth)
    err3 = etfe(u, y, NS, T, skip_cycles=3).relative_error(truth)
    assert err0 > 1e-4 and err3 < 1e-10


def test_modified_zippered_correlated_lines_need_independent_directions():
    plant = model0()
    a = layouts.modified_zippered(2, NS, T, ns=9, gamma=1.0, direction=[1.0, 1.0])
    b = layouts.modified_zippered(2, NS, T, ns=9, gamma=1.0, direction=[1.0, -1.0])
    shared = sorted({ln.index for ln in a.lines if len(ln.channels) == 2})
    assert shared
    ua, ya = _record(plant, a, SKIP + 2, seed=3)
    ub, yb = _record(plant, b, SKIP + 2, seed=4)
    one = etfe(ua, ya, NS, T, skip_cycles=SKIP, layout=a)
    on_shared = np.isin(one.indices, shared)
    assert not one.defined[on_shared].any()  # one direction: the correlated lines stay undefined
    assert one.defined[~on_shared].any(axis=(1, 2)).all()
    assert one.relative_error(plant.line_response(one.indices, NS, T)) < 1e-10
    both = etfe([ua, ub], [ya, yb], NS, T, skip_cycles=SKIP, layout=a)
    on_shared = np.isin(both.indices, shared)
    assert both.defined[on_shared].all()  # two directions resolve the full 2x2 matrix
    assert both.relative_error(plant.line_response(both.indices, NS, T)) < 1e-10
    sv = both.singular_values()
    assert np.all(np.isfinite(sv[on_shared])) and np.all(np.isnan(sv[~on_shared]))


def test_noise_variance_matches_the_actual_error():
    """With white output noise, the cycle-to-cycle variance predicts the squared error against the truth
    (averaged over 40 lines x 2 outputs x 20 seeds: the ratio lies within 20 % of 1)."""
    plant = shell_fractionator()
    lay = layouts.zippered(2, NS, T, ns=10)
    u, y0 = _record(plant, lay, SKIP + 8, seed=5)
    ratios = []
    for seed in range(20):
        y = y0 + 0.3 * np.random.default_rng(seed).standard_normal(y0.shape)
        f = etfe(u, y, NS, T, skip_cycles=SKIP, layout=lay)
        truth = plant.line_response(f.indices, NS, T)
        assert f.noise_variance is not None and np.all(f.noise_variance[f.defined] > 0)
        ratios.append(np.mean(np.abs(f.response - truth)[f.defined] ** 2) / np.mean(f.noise_variance[f.defined]))
    assert abs(np.mean(ratios) - 1.0) < 0.2


def test_one_kept_cycle_gives_no_noise_variance():
    lay = layouts.zippered(2, NS, T, ns=5)
    u, y = _record(shell_fractionator(), lay, 2, seed=6)
    assert etfe(u, y, NS, T, skip_cycles=1).noise_variance is None


def test_to_dict_nulls_and_round_trip(tmp_path):
    lay = layouts.zippered(2, NS, T, ns=5)
    u, y = _record(model0(), lay, SKIP + 2, seed=7)
    f = etfe(u, y, NS, T, skip_cycles=SKIP)
    d = json.loads(json.dumps(f.to_dict(), allow_nan=False))
    re, im = np.array(d["response"]["real"], dtype=object), np.array(d["response"]["imag"], dtype=object)
    assert re.shape == f.shape and im.shape == f.shape
    assert np.array_equal(np.equal(re, None), ~f.defined)
    assert np.allclose(d["frequencies"], f.frequencies)
    g = FrequencyResponse.from_dict(d)
    assert np.array_equal(g.defined, f.defined)
    np.testing.assert_array_equal(g.response[g.defined], f.response[f.defined])
    for name, fn in (("mag", f.plot_magnitude), ("phase", f.plot_phase), ("sv", f.plot_singular_values)):
        path = tmp_path / f"{name}.png"
        assert fn(path, truth=model0().line_response(f.indices, NS, T)).axes
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------- refusals
def _good():
    lay = layouts.zippered(2, NS, T, ns=5)
    return (lay, *_record(shell_fractionator(), lay, 3, seed=8))


def test_refuses_record_shorter_than_a_period():
    _, u, y = _good()
    with pytest.raises(InputError, match="shorter than one period"):
        etfe(u[: NS - 1], y[: NS - 1], NS, T, skip_cycles=0)


def test_refuses_length_not_whole_periods():
    _, u, y = _good()
    with pytest.raises(InputError, match="not a whole number of periods"):
        etfe(u[:-1], y[:-1], NS, T)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_refuses_non_finite_samples(bad):
    _, u, y = _good()
    y = y.copy()
    y[17, 1] = bad
    with pytest.raises(InputError, match="finite samples.*sample 17 of channel 2"):
        etfe(u, y, NS, T)


def test_refuses_u_y_length_mismatch():
    _, u, y = _good()
    with pytest.raises(InputError, match="same number of samples"):
        etfe(u, y[:NS], NS, T)


def test_refuses_requested_line_without_power():
    lay, u, y = _good()
    free = [k for k in range(1, NS // 2) if k not in set(lay.indices.tolist())][0]
    with pytest.raises(InputError, match=f"no input has power on requested line.*{free}"):
        etfe(u, y, NS, T, lines=[int(lay.indices[0]), free])


def test_refuses_layout_line_the_data_do_not_excite():
    lay, u, y = _good()
    u = u.copy()
    u[:, 1] = 0.0
    with pytest.raises(InputError, match="input u2 has no power on line"):
        etfe(u, y, NS, T, layout=lay)


def test_refuses_skip_cycles_that_leave_nothing():
    _, u, y = _good()
    with pytest.raises(InputError, match="skip = 3 leaves no cycle"):
        etfe(u, y, NS, T, skip_cycles=3)


# ---------------------------------------------------------------------- spectral analysis (3.3), ARX (3.4)
def _white(plant, N, noise, seed):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, 2))
    y, _ = plant.simulate(u, T)
    return u, y + noise * rng.standard_normal(y.shape)


def _rms_error(f, truth):
    return float(np.sqrt(np.mean(np.abs(f.response - truth) ** 2) / np.mean(np.abs(truth) ** 2)))


def test_hamming_window_and_covariances_against_direct_sums():
    W = spa_mod.hamming_lag_window(4)
    np.testing.assert_allclose(W, 0.54 + 0.46 * np.cos(np.pi * np.arange(-4, 5) / 4), rtol=0, atol=1e-15)
    assert W[4] == 1.0 and abs(W[0] - 0.08) < 1e-15
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((50, 2)), rng.standard_normal((50, 3))
    R = spa_mod.covariances(a, b, 5)
    for t in range(-5, 6):
        direct = sum(np.outer(a[s + t], b[s]) for s in range(max(0, -t), min(50, 50 - t))) / 50
        np.testing.assert_allclose(R[t + 5], direct, rtol=0, atol=1e-12)


def test_spa_is_exact_for_a_static_gain():
    K = np.array([[1.5, -2.0], [0.3, 4.0]])
    u = np.random.default_rng(1).standard_normal((3000, 2))
    f = spa(u, u @ K.T, NS, 40, T)
    assert f.defined.all() and f.method == "spa"
    np.testing.assert_allclose(f.response, np.broadcast_to(K, f.shape), rtol=1e-10, atol=1e-10)


def test_spa_approaches_the_truth_as_data_grow():
    """Shell, white input, output noise 0.5: the rms relative error over bins 1..24 of Ns = 200 falls as
    (N, L) grow together; measured 0.206, 0.074, 0.040 for seed 0 (tolerance: monotone, last < 0.06)."""
    plant = shell_fractionator()
    idx = np.arange(1, 25)
    truth = plant.line_response(idx, NS, T)
    errs = [_rms_error(spa(*_white(plant, N, 0.5, seed=0), NS, L, T, lines=idx), truth)
            for N, L in ((2000, 50), (6000, 90), (18000, 150))]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 0.06, errs


def test_arx_response_is_exact_on_noise_free_model0():
    """Model0 (one time constant, no delay) is exactly ARX(1, 1, 1): noise-free data give the sampled
    response to 1e-8."""
    plant = model0()
    u, y = _white(plant, 400, 0.0, seed=2)
    f = arx_response(u, y, NS, T, na=1, nb=1, nk=1, lines=np.arange(1, 30))
    assert f.relative_error(plant.line_response(f.indices, NS, T)) < 1e-8


def test_high_order_arx_approaches_the_truth_as_data_and_order_grow():
    """Shell with output noise 0.5 (not an ARX noise model): the equation-error bias falls as the order
    grows with the data (rms relative error over bins 1..24; measured 0.174, 0.070, 0.029 for seed 0;
    tolerance: monotone, last < 0.05)."""
    plant = shell_fractionator()
    idx = np.arange(1, 25)
    truth = plant.line_response(idx, NS, T)
    errs = [_rms_error(arx_response(*_white(plant, N, 0.5, seed=0), NS, T, na=na, nb=nb, lines=idx), truth)
            for N, na, nb in ((1000, 2, 10), (3000, 6, 14), (8000, 12, 20))]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 0.05, errs


def test_spa_refuses_bad_lags():
    u, y = _white(shell_fractionator(), 100, 0.0, seed=3)
    with pytest.raises(InputError, match="lags must be an integer window width"):
        spa(u, y, NS, 100, T)


def test_etfe_is_the_averaged_dft_ratio_of_3_2_on_noisy_data():
    """(3.2): g_hl(w_i) = (1/r sum_s Y_h^s(w_i)) / U_l(w_i), computed here directly with numpy's rfft."""
    plant = shell_fractionator()
    lay = layouts.zippered(2, NS, T, ns=8)
    u, y = _record(plant, lay, 6, seed=9)
    y = y + 0.2 * np.random.default_rng(9).standard_normal(y.shape)
    f = etfe(u, y, NS, T, skip_cycles=2, layout=lay)
    Ybar = np.fft.rfft(y.reshape(6, NS, 2)[2:], axis=1).mean(axis=0)
    U = np.fft.rfft(u[:NS], axis=0)
    for l, k in enumerate(f.indices):
        j = int(np.flatnonzero(lay.amplitude_matrix()[lay.indices == k][0])[0])
        np.testing.assert_allclose(f.response[l, :, j], Ybar[k] / U[k, j], rtol=1e-12)


def test_harmonic_suppressed_grid_estimates_only_its_lines():
    plant = model0()
    lay = layouts.zippered(2, NS, T, ns=12, suppress=[2])
    assert not np.any(lay.indices % 2 == 0)
    u, y = _record(plant, lay, SKIP + 2, seed=10)
    f = etfe(u, y, NS, T, skip_cycles=SKIP)  # lines detected from the input power
    assert f.indices.tolist() == sorted(set(lay.indices.tolist()))
    assert f.relative_error(plant.line_response(f.indices, NS, T)) < 1e-10


def test_shifted_design_needs_several_experiments():
    """A shifted multisine drives every input on every line in one direction (thesis: "not applicable for
    ETFE"): one record leaves every element undefined; two records with different shifts resolve them."""
    plant = shell_fractionator()
    a = layouts.shifted(2, NS, T, ns=10, D=NS // 2)
    b = layouts.shifted(2, NS, T, ns=10, D=NS // 4)
    ua, ya = _record(plant, a, SKIP + 2, seed=11)
    ub, yb = _record(plant, b, SKIP + 2, seed=12)
    assert not etfe(ua, ya, NS, T, skip_cycles=SKIP, layout=a).defined.any()
    both = etfe([ua, ub], [ya, yb], NS, T, skip_cycles=SKIP)
    # directions [1, e^{-j pi k}] and [1, e^{-j pi k / 2}] coincide exactly on the bins k = 0 mod 4
    same = both.indices % 4 == 0
    assert same.any() and not both.defined[same].any() and both.defined[~same].all()
    assert both.relative_error(plant.line_response(both.indices, NS, T)) < 1e-10


def test_layout_check_reads_a_wide_designed_power_range():
    """A modified zippered design with gamma = 46.6 (Table 11 stage 2) has its correlated lines ~4300 times the
    uncorrelated ones in power: the layout check must not read the uncorrelated lines as the noise floor, and it
    still refuses an input with no power at all."""
    lay = layouts.modified_zippered(2, 96, 8.0, 9, na=9, gamma=46.574, direction=[-0.7125, -0.7017], hf=0.1, lf=0.0,
                                    coefficient="power")
    u1 = lay.synthesize(np.random.default_rng(0).uniform(0, 2 * np.pi, lay.n_lines))
    u = np.tile(u1, (3, 1))
    y = u @ np.array([[0.878, -0.864], [1.082, -1.096]]).T
    frf = etfe(u, y, 96, 8.0, layout=lay, skip_cycles=1)
    unc = [ln.index for ln in lay.lines if ln.role == "primary" and ln.channels == (0,)]
    assert np.all(frf.defined[np.isin(frf.indices, unc), :, 0])
    u[:, 1] = 0.0
    with pytest.raises(InputError, match="input u2 has no power on line"):
        etfe(u, y, 96, 8.0, layout=lay, skip_cycles=1)
