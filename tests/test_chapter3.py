"""``crident reproduce chapter3`` in quick mode (3 noise seeds): files, JSON keys, the exact noise-free ETFE, the
MPC loop on the true plant, the evaluation numbers recomputed independently, the claims page.

The full run's numbers are in the report, not asserted here.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from crident.plants import named

from crident.cli import main
from crident.control import simulate_loop
from crident.errors import InputError
from crident.reproduce import chapter3 as c3

SEEDS = 3


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("chapter3")
    assert main(["reproduce", "chapter3", "--out", str(out), "--quick", "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def doc(run: Path) -> dict:
    return json.loads((run / "chapter3.json").read_text())


@pytest.fixture(scope="module")
def ex() -> c3.ExperimentDesign:
    return c3.experiment_design()


def test_files_written(run: Path, doc: dict) -> None:
    for n in range(46, 55):
        p = run / "chapter3" / f"fig{n}.png"
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p
    assert (run / "chapter3.md").is_file() and (run / "manifest.json").is_file()
    assert sorted(doc["figures"]) == sorted(f"chapter3/fig{n}.png" for n in range(46, 55))


def test_json_keys(doc: dict) -> None:
    for k in ("definitions", "quick", "seeds", "fit_method", "noise_free", "noisy",
              "claims", "seconds", "figures"):
        assert k in doc, k
    assert doc["quick"] is True and doc["seeds"] == list(range(SEEDS))
    assert len(doc["noisy"]["per_seed"]) == SEEDS
    agg = doc["noisy"]["aggregate"]
    for fit in c3.FITS:
        nf = doc["noise_free"]["fits"][fit]
        for k in (*c3.SCALARS, "spectral_radius", "sv_pre", "sv_post", "sv_error", "offset", "iae", "gain"):
            assert k in nf, (fit, k)
        assert len(nf["spectral_radius"]) == 20
        for k in c3.SCALARS:
            assert set(agg[fit][k]) == {"mean", "median", "min", "max", "n"}
        assert len(agg[fit]["spectral_radius_per_line"]["median"]) == 20


def test_aggregate_recomputed_from_the_seeds(doc: dict) -> None:
    """Every aggregated statistic is the one of the per-seed values (here: median and max of two scalars, and
    the per-output IAE mean)."""
    agg = doc["noisy"]["aggregate"]
    for fit in c3.FITS:
        rows = [r["fits"][fit] for r in doc["noisy"]["per_seed"]]
        for k in ("weighted_error", "spectral_radius_max"):
            v = [r[k] for r in rows]
            assert agg[fit][k]["median"] == pytest.approx(float(np.median(v)), rel=1e-12)
            assert agg[fit][k]["max"] == pytest.approx(max(v), rel=1e-12)
        assert agg[fit]["iae"][1]["mean"] == pytest.approx(float(np.mean([r["iae"][1] for r in rows])), rel=1e-12)


def test_experiment_design(ex: c3.ExperimentDesign) -> None:
    """The guideline gives the thesis' Ns = 698 and ns = 10; both inputs carry harmonics 1..20 with the Hadamard
    pattern, so every line has two independent directions."""
    assert (ex.Ns, ex.ns) == (698, 10)
    assert ex.harmonics.tolist() == list(range(1, 21))
    assert np.sqrt(np.mean(ex.s ** 2)) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_array_equal(ex.patterns[0], np.column_stack([ex.s, ex.s]))
    np.testing.assert_array_equal(ex.patterns[1], np.column_stack([ex.s, -ex.s]))
    S = np.fft.rfft(ex.s)
    power = np.abs(S) ** 2
    assert np.all(power[1:21] > 1e-6 * power.max()) and np.all(power[21:] < 1e-20 * power.max())
    U = np.stack([np.fft.rfft(p, axis=0)[1:21] for p in ex.patterns], axis=1)  # (lines, records, inputs)
    assert np.all(np.linalg.svd(U, compute_uv=False)[:, -1] > 0.5 * np.abs(S[1:21]))


def test_noise_free_etfe_is_the_true_line_response(ex: c3.ExperimentDesign) -> None:
    us, ys = c3.run_experiment(ex, 0.0, None)
    F = c3.estimate_frf(ex, us, ys)
    assert F.indices.tolist() == list(range(1, 21)) and F.defined.all()
    truth = named.shell_ch3_modified().line_response(F.indices, ex.Ns, c3.T)
    assert np.max(np.abs(F.response - truth) / np.abs(truth)) < 1e-8


def test_noisy_experiment_is_seeded(ex: c3.ExperimentDesign) -> None:
    a = c3.run_experiment(ex, c3.SIGMA_D2, 5)[1]
    b = c3.run_experiment(ex, c3.SIGMA_D2, 5)[1]
    d = c3.run_experiment(ex, c3.SIGMA_D2, 6)[1]
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.allclose(a[1], d[1])


@pytest.fixture(scope="module")
def noise_free_fit(ex: c3.ExperimentDesign) -> tuple:
    us, ys = c3.run_experiment(ex, 0.0, None)
    F = c3.estimate_frf(ex, us, ys)
    fits = c3.fit_models(F, c3.UWT["noise-free"])
    return F, fits


def test_mpc_loop_on_the_true_plant(noise_free_fit: tuple) -> None:
    """The tracking run is the loop of the TRUE plant (3.81) and the MPC of the model: replaying the controller
    on the recorded (r, y) gives the recorded u, and the plant driven by that u gives the recorded y."""
    _, fits = noise_free_fit
    model = fits["unweighted"].model
    ctrl = c3.mpc_for(model, c3.UWT["noise-free"]).as_linear_controller()
    P = named.shell_ch3_modified()
    res = simulate_loop(P, ctrl, np.asarray(c3.R0), T=c3.T, N=c3.TRACK_SAMPLES)
    assert res.stable
    y_plant, _ = P.simulate(res.u, c3.T)
    assert np.max(np.abs(y_plant - res.y)) < 1e-9 * max(1.0, np.abs(res.y).max())
    ctrl.reset()
    u = np.array([ctrl.step(res.r[k], res.y_meas[k]) for k in range(c3.TRACK_SAMPLES)])
    assert np.max(np.abs(u - res.u)) < 1e-9 * max(1.0, np.abs(res.u).max())
    row = c3.evaluate_fit(fits["unweighted"], c3.UWT["noise-free"], np.arange(1, 21), 698,
                          P.line_response(np.arange(1, 21), 698, c3.T), keep_traces=False)
    assert row["iae"] == pytest.approx((np.abs(res.r - res.y).sum(axis=0) * c3.T).tolist(), rel=1e-12)


def test_weighted_error_and_spectral_radius_recomputed(noise_free_fit: tuple) -> None:
    """(3.53) through P~^-1 H~ (a linear solve with the model's response and the MPC's H) instead of C S~, and
    (3.54) as rho(C S~ E) (the eigenvalues of AB and BA agree)."""
    F, fits = noise_free_fit
    fo = fits["unweighted"]
    idx, Ns = F.indices, F.Ns
    P_true = named.shell_ch3_modified().line_response(idx, Ns, c3.T)
    row = c3.evaluate_fit(fo, c3.UWT["noise-free"], idx, Ns, P_true, keep_traces=False)
    mpc = c3.mpc_for(fo.model, c3.UWT["noise-free"])
    S, H = mpc.sensitivities(idx, Ns)
    Pm = fo.model.line_response(idx, Ns, c3.T)
    W1 = np.linalg.solve(Pm, H)  # P~^-1 H~
    z = np.exp(2j * np.pi * idx / Ns)
    E = P_true - Pm
    e = S @ E @ W1 / (1 - 1 / z)[:, None, None]  # Wy = I, V = I / (1 - z^-1)
    assert row["weighted_error"] == pytest.approx(float(np.sqrt(np.sum(np.abs(e) ** 2))), rel=1e-8)
    C = mpc.as_linear_controller().line_response(idx, Ns, c3.T)
    rho = np.max(np.abs(np.linalg.eigvals(np.einsum("lmp,lpq,lqr->lmr", C, S, E))), axis=1)
    np.testing.assert_allclose(row["spectral_radius"], rho, rtol=1e-8)


def test_claims_page_has_every_claim(run: Path, doc: dict) -> None:
    md = (run / "chapter3.md").read_text()
    ids = [c["id"] for c in doc["claims"]]
    assert ids == list(c3.CLAIM_IDS)
    for c in doc["claims"]:
        assert set(c) == {"id", "section", "claim", "test", "measured", "holds"}
        assert c["holds"] in (True, False, None)
        assert re.search(rf"\| {c['id']} \|.*\| (holds|does not hold|not judged) \|", md), c["id"]


@pytest.mark.parametrize("argv, pattern", [
    (["--seeds", "0"], "--seeds: must be an integer >= 1"),
    (["--starts", "2"], "--starts: chapter3 has no multistart search"),
    (["--signals", "{tmp}"], "--signals: only fig35 takes it"),
])
def test_cli_refusals(argv: list[str], pattern: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    args = ["reproduce", "chapter3", *[a.replace("{tmp}", str(tmp_path)) for a in argv], "--out",
            str(tmp_path / "out")]
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2 and re.search(pattern, err), err
    assert not (tmp_path / "out").exists()


def test_settings_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="seeds must be an integer >= 1"):
        c3.reproduce(tmp_path / "x", c3.Settings(seeds=0))


def test_weighted_fit_lowers_its_criterion(doc: dict) -> None:
    """The weighted fit minimises the control-relevant criterion: its weighted error is below the unweighted
    model's (each with its own loop), noise-free and in every quick seed; NF6 says so."""
    nf = doc["noise_free"]["fits"]
    assert nf["weighted"]["weighted_error"] < nf["unweighted"]["weighted_error"]
    for r in doc["noisy"]["per_seed"]:
        assert r["fits"]["weighted"]["weighted_error"] < r["fits"]["unweighted"]["weighted_error"], r["seed"]
    verdict = {c["id"]: c["holds"] for c in doc["claims"]}
    assert verdict["NF6"] is True and verdict["NY7"] is True


def test_verdicts_follow_their_numbers(doc: dict) -> None:
    """NF2 and NY3 recomputed from the JSON numbers."""
    nf = doc["noise_free"]["fits"]
    verdict = {c["id"]: c["holds"] for c in doc["claims"]}
    assert verdict["NF2"] == (nf["weighted"]["gain_relative_error"] < nf["unweighted"]["gain_relative_error"])
    rows = [r["fits"]["weighted"] for r in doc["noisy"]["per_seed"]]
    free = sum(r["loop_stable"] and max(r["offset"]) <= c3.OFFSET_TOL for r in rows) / len(rows)
    assert verdict["NY3"] == (free > 0.5)
