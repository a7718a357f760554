"""crident.frequency: the FrequencyResponse object and the ETFE (3.2) from multi-cycle periodic data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.plants.named import model0, shell_fractionator

from crident.errors import InputError
from crident.frequency import FrequencyResponse, etfe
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
        path = fn(tmp_path / f"{name}.png", truth=model0().line_response(f.indices, NS, T))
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
    with pytest.raises(InputError, match="finite samples: sample 17 of channel 2"):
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
    with pytest.raises(InputError, match="skip_cycles = 3 leaves no cycle"):
        etfe(u, y, NS, T, skip_cycles=3)
