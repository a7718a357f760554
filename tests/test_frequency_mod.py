"""Model-on-Demand smoothing of ETFEs (issue 10; Stenman et al. 2000): crident.frequency.mod_smooth and
``crident estimate frf --method mod``."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from crident.plants.named import shell_fractionator

from crident.cli import main
from crident.commands.estimate import read_data
from crident.errors import InputError
from crident.frequency import FrequencyResponse, etfe, mod_smooth
from crident.io import write_table_csv
from crident.signals import layouts

T = 4.0
NS = 600


@cache
def _record() -> tuple[np.ndarray, np.ndarray]:
    """Five cycles of a zippered multisine (60 lines per input) on the Shell plant, noise free."""
    lay = layouts.zippered(2, NS, T, ns=60)
    u = np.tile(lay.synthesize(phases=np.random.default_rng(0).uniform(0, 2 * np.pi, lay.n_lines)), (5, 1))
    y, _ = shell_fractionator().simulate(u, T)
    return u, y


def _noisy_etfe(noise: float, seed: int) -> tuple[FrequencyResponse, np.ndarray]:
    u, y0 = _record()
    y = y0 + noise * np.random.default_rng(seed).normal(size=y0.shape)
    f = etfe(u, y, NS, T)
    return f, shell_fractionator().line_response(f.indices, NS, T)


def _mse(f: FrequencyResponse, truth: np.ndarray) -> float:
    return float(np.mean(np.abs(f.response - truth)[f.defined] ** 2))


def test_mod_smoothing_lowers_the_error_of_a_noisy_etfe() -> None:
    """Mean |G - G_true|^2 over the defined elements of the Shell ETFE (4 kept cycles, white output noise of
    std 0.5 and 5.0; the noise-free outputs have std 9.9 and 15.4), averaged over 6 seeds.  Measured when the
    test was written: noise 0.5, raw 4.37e-4, MoD with the ETFE's noise variance (localized Cp) 3.11e-4;
    noise 5.0, raw 4.37e-2, MoD (Cp) 1.91e-2, MoD without the variance (localized AIC) 1.53e-2.  (Without
    the variance the AIC window is too wide at the high SNR: 2.21e-3, worse than the raw 4.37e-4; that case
    is not asserted.)"""
    for noise, ratio in ((0.5, 0.85), (5.0, 0.6)):
        raw = cp = aic = 0.0
        for seed in range(6):
            f, truth = _noisy_etfe(noise, seed)
            raw += _mse(f, truth) / 6
            cp += _mse(mod_smooth(f), truth) / 6
            if noise > 1:
                aic += _mse(mod_smooth(f, use_noise_variance=False), truth) / 6
        assert cp < ratio * raw, (noise, raw, cp)
        if noise > 1:
            assert aic < 0.5 * raw, (raw, aic)


def test_smoothed_response_keeps_the_lines_and_reports_a_smaller_variance() -> None:
    f, _ = _noisy_etfe(5.0, 0)
    s = mod_smooth(f)
    assert s.method == "mod" and s.shape == f.shape
    np.testing.assert_array_equal(s.defined, f.defined)
    np.testing.assert_array_equal(s.indices, f.indices)
    assert np.all(np.isnan(s.response[~s.defined]))
    assert np.all(np.isfinite(s.noise_variance[s.defined]))
    # averaging neighbouring lines lowers the variance (the smoother's variance from the ETFE's, well below it)
    assert np.mean(s.noise_variance[s.defined]) < 0.5 * np.mean(f.noise_variance[f.defined])


def _synthetic(order: int, noise_variance: bool) -> tuple[FrequencyResponse, np.ndarray]:
    """A 1x2 response that is a polynomial of ``order`` in w on each element's lines (input 1 on the odd bins,
    input 2 on the even ones)."""
    idx = np.arange(1, 81)
    w = 2 * np.pi * idx / (NS * T)
    G = np.zeros((80, 1, 2), dtype=complex)
    G[:, 0, 0] = (1 + 2j) + (3 - 1j) * w + (order == 2) * (5 + 4j) * w**2
    G[:, 0, 1] = (-0.5 + 1j) - (2 + 2j) * w + (order == 2) * (-7 + 1j) * w**2
    defined = np.zeros((80, 1, 2), dtype=bool)
    defined[0::2, 0, 0] = True
    defined[1::2, 0, 1] = True
    nv = 0.01 * (1 + np.arange(80))[:, None, None] * np.ones((1, 1, 2)) if noise_variance else None
    return FrequencyResponse(G, idx, NS, T, defined, nv, "etfe"), G


@pytest.mark.parametrize("order,criterion,nv", [(1, None, True), (1, None, False), (1, "gcv", False),
                                                (2, "cp", True), (2, "aic", False), (1, "aic", True)])
def test_local_polynomial_reproduces_a_polynomial_response(order, criterion, nv) -> None:
    f, G = _synthetic(order, nv)
    s = mod_smooth(f, order=order, criterion=criterion, k_min=order + 3)
    np.testing.assert_allclose(s.response[s.defined], G[f.defined], rtol=0, atol=1e-10)


def test_log_axis_and_other_kernels_run() -> None:
    f, _ = _noisy_etfe(5.0, 1)
    for kw in (dict(axis="log"), dict(kernel="gaussian"), dict(kernel="uniform", k_max=9), dict(order=0)):
        s = mod_smooth(f, **kw)
        assert np.all(np.isfinite(s.response[s.defined]))


def test_refusals() -> None:
    f, _ = _synthetic(1, False)
    with pytest.raises(InputError, match="frf must be a FrequencyResponse"):
        mod_smooth(np.zeros((3, 1, 1)))
    with pytest.raises(InputError, match="axis must be one of"):
        mod_smooth(f, axis="mel")
    with pytest.raises(InputError, match="criterion 'cp' needs the noise variance of element G11"):
        mod_smooth(f, criterion="cp")
    with pytest.raises(InputError, match="k_min = 50 is above the 40 defined lines of element G11"):
        mod_smooth(f, k_min=50)
    with pytest.raises(InputError, match="order must be 0, 1 or 2"):
        mod_smooth(f, order=3)
    with pytest.raises(InputError, match="kernel must be one of"):
        mod_smooth(f, kernel="box")
    d = np.zeros((80, 1, 2), dtype=bool)
    d[:2, 0, 0] = True
    few = FrequencyResponse(f.response, f.indices, NS, T, d)
    with pytest.raises(InputError, match="element G11 has 2 defined lines, fewer than the 3"):
        mod_smooth(few)


# ------------------------------------------------------------------ CLI
def _csv(tmp_path: Path, noise: float, seed: int) -> Path:
    u, y0 = _record()
    y = y0 + noise * np.random.default_rng(seed).normal(size=y0.shape)
    path = tmp_path / "data.csv"
    write_table_csv(path, ["t_min", "u1", "u2", "y1", "y2"],
                    np.column_stack([T * np.arange(u.shape[0]), u, y]).tolist())
    return path


def test_cli_method_mod_writes_frf_json_and_plots(tmp_path: Path) -> None:
    data = _csv(tmp_path, 5.0, 3)
    base = ["estimate", "frf", str(data), "--period", str(NS)]
    assert main(base + ["--method", "mod", "--out", str(tmp_path / "mod")]) == 0
    d = json.loads((tmp_path / "mod" / "frf.json").read_text())
    assert d["method"] == "mod"
    assert d["options"] == {"order": 1, "kernel": "tricube", "k_min": None, "k_max": None, "criterion": None,
                            "axis": "linear"}
    s = FrequencyResponse.from_dict(d)
    rec = read_data(data)
    e = etfe(rec.u, rec.y, NS, T)
    truth = shell_fractionator().line_response(s.indices, NS, T)
    np.testing.assert_array_equal(s.defined, e.defined)
    assert _mse(s, truth) < 0.7 * _mse(e, truth)
    # the CLI's result is the library's
    np.testing.assert_allclose(s.response[s.defined], mod_smooth(e).response[e.defined], rtol=1e-12)
    for png in ("frf_magnitude.png", "frf_phase.png", "frf_singular_values.png"):
        assert (tmp_path / "mod" / png).read_bytes()[:4] == b"\x89PNG"


def test_cli_method_mod_refusals(tmp_path: Path, capsys) -> None:
    data = _csv(tmp_path, 5.0, 4)
    base = ["estimate", "frf", str(data), "--period", str(NS), "--method", "mod", "--out", str(tmp_path / "o")]
    assert main(base + ["--mod-order", "3"]) == 2
    assert "--method mod: order must be 0, 1 or 2" in capsys.readouterr().err
    assert main(base + ["--k-min", "500"]) == 2
    assert "--method mod: k_min = 500 is above the 60 defined lines of element G11" in capsys.readouterr().err
    assert main(base + ["--kernel", "box"]) == 2
    assert "kernel must be one of" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_log_axis_reproduces_a_response_linear_in_log_frequency() -> None:
    f, _ = _synthetic(1, True)
    G = (2 - 1j) + (0.5 + 3j) * np.log10(f.frequencies)[:, None, None] * np.ones((1, 1, 2))
    g = FrequencyResponse(G, f.indices, NS, T, f.defined, f.noise_variance)
    s = mod_smooth(g, axis="log", k_min=4)
    np.testing.assert_allclose(s.response[s.defined], g.response[g.defined], rtol=0, atol=1e-10)
    assert np.max(np.abs(mod_smooth(g, k_min=4, k_max=12).response - g.response)[g.defined]) > 1e-4
