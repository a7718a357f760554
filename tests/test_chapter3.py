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
from crident.systems import sensitivities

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
    for k in ("definitions", "design", "departure", "quick", "seeds", "fit_method", "noise_free", "noisy",
              "claims", "seconds", "figures", "comparison", "findings", "true_loop_weight"):
        assert k in doc, k
    assert doc["design"] == "zippered" and doc["departure"] is False
    assert doc["quick"] is True and doc["seeds"] == list(range(SEEDS))
    assert len(doc["noisy"]["per_seed"]) == SEEDS
    agg = doc["noisy"]["aggregate"]
    for fit in c3.FITS:
        nf = doc["noise_free"]["fits"][fit]
        for k in (*c3.SCALARS, "spectral_radius", "sv_pre", "sv_post", "sv_error", "offset", "iae", "gain",
                  "weight_per_line", "weight_dc"):
            assert k in nf, (fit, k)
        assert len(nf["spectral_radius"]) == 20 and len(nf["weight_per_line"]) == 20
        for k in c3.SCALARS:
            assert set(agg[fit][k]) == {"mean", "median", "min", "max", "n"}
        assert len(agg[fit]["spectral_radius_per_line"]["median"]) == 20
    other = doc["comparison"]["full-column"]
    assert other["departure"] is True and other["definitions"]["mask"] == ["1+2"] * 20
    assert len(other["noisy"]["per_seed"]) == SEEDS and [c["id"] for c in other["claims"]] == list(c3.CLAIM_IDS)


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
    """The guideline gives the thesis' Ns = 698 and ns = 10; the zippered design (Figure 13, Section 7.1) puts
    input 1 on the odd and input 2 on the even harmonics 1..20, ns = 10 lines each, no power elsewhere, one
    record of three periods; the mask T_m is that assignment."""
    assert (ex.Ns, ex.ns, ex.name, ex.departure, ex.periods) == (698, 10, "zippered", False, 3)
    assert ex.harmonics.tolist() == list(range(1, 21)) and ex.patterns.shape == (1, 698, 2)
    u = ex.patterns[0]
    np.testing.assert_allclose(np.sqrt(np.mean(u ** 2, axis=0)), 1.0, rtol=1e-12)
    power = np.abs(np.fft.rfft(u, axis=0)) ** 2  # (bins, inputs)
    on = np.zeros_like(power, dtype=bool)
    on[1:21:2, 0] = True  # input 1: harmonics 1, 3, .., 19
    on[2:21:2, 1] = True  # input 2: harmonics 2, 4, .., 20
    assert np.all(power[on] > 1e-3 * power.max()) and np.all(power[~on] < 1e-20 * power.max())
    np.testing.assert_array_equal(ex.excited, on[1:21])
    assert c3.definitions(ex)["mask"] == ["1", "2"] * 10


def test_full_column_design_is_the_departure() -> None:
    """Both inputs on every harmonic 1..20 with the Hadamard pattern over two records: every line has two
    independent directions, and T_m keeps every column."""
    fc = c3.experiment_design("full-column")
    assert fc.departure and fc.excited.all() and fc.patterns.shape == (2, 698, 2) and fc.periods == 2
    s = fc.patterns[0][:, 0]
    np.testing.assert_array_equal(fc.patterns[0], np.column_stack([s, s]))
    np.testing.assert_array_equal(fc.patterns[1], np.column_stack([s, -s]))
    S = np.fft.rfft(s)
    U = np.stack([np.fft.rfft(p, axis=0)[1:21] for p in fc.patterns], axis=1)  # (lines, records, inputs)
    assert np.all(np.linalg.svd(U, compute_uv=False)[:, -1] > 0.5 * np.abs(S[1:21]))
    with pytest.raises(InputError, match="design must be one of"):
        c3.experiment_design("hadamard")


@pytest.mark.parametrize("design", c3.DESIGNS)
def test_noise_free_etfe_is_the_true_line_response(design: str) -> None:
    """On the zippered design each element is defined on its input's lines only (the mask), and equals the true
    response there; the full-column design defines every element."""
    ex = c3.experiment_design(design)
    us, ys = c3.run_experiment(ex, 0.0, None)
    F = c3.estimate_frf(ex, us, ys)
    assert F.indices.tolist() == list(range(1, 21))
    np.testing.assert_array_equal(F.defined.all(axis=1), ex.excited)
    np.testing.assert_array_equal(F.defined.any(axis=1), ex.excited)
    truth = named.shell_ch3_modified().line_response(F.indices, ex.Ns, c3.T)
    on = F.defined
    assert np.max(np.abs(F.response[on] - truth[on]) / np.abs(truth[on])) < 1e-8
    assert np.all(np.isnan(F.response[~on]))


def test_noisy_experiment_is_seeded(ex: c3.ExperimentDesign) -> None:
    a = c3.run_experiment(ex, c3.SIGMA_D2, 5)[1]
    b = c3.run_experiment(ex, c3.SIGMA_D2, 5)[1]
    d = c3.run_experiment(ex, c3.SIGMA_D2, 6)[1]
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.allclose(a[0], d[0])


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
    S, H, _ = sensitivities(fo.model, mpc, lines=(idx, Ns))
    Pm = fo.model.line_response(idx, Ns, c3.T)
    W1 = np.linalg.solve(Pm, H)  # P~^-1 H~
    z = np.exp(2j * np.pi * idx / Ns)
    E = P_true - Pm
    e = S @ E @ W1 / (1 - 1 / z)[:, None, None]  # Wy = I, V = I / (1 - z^-1)
    assert row["weighted_error"] == pytest.approx(float(np.sqrt(np.sum(np.abs(e) ** 2))), rel=1e-8)
    # (3.58): on line l of the zippered design only the column of its input enters, E[:, j] W1[j, :]
    j = (idx - 1) % 2  # input 1 on the odd harmonics
    em = np.stack([np.outer(S[l] @ E[l][:, j[l]], W1[l][j[l]]) for l in range(idx.size)]) / (1 - 1 / z)[:, None, None]
    masked = c3.evaluate_fit(fo, c3.UWT["noise-free"], idx, Ns, P_true, keep_traces=False,
                             excited=F.defined.all(axis=1))
    assert masked["weighted_error_masked"] == pytest.approx(float(np.sqrt(np.sum(np.abs(em) ** 2))), rel=1e-8)
    assert row["weighted_error_masked"] == pytest.approx(row["weighted_error"], rel=1e-12)  # no mask: all columns
    C = mpc.as_linear_controller().line_response(idx, Ns, c3.T)
    rho = np.max(np.abs(np.linalg.eigvals(np.einsum("lmp,lpq,lqr->lmr", C, S, E))), axis=1)
    np.testing.assert_allclose(row["spectral_radius"], rho, rtol=1e-8)


def test_claims_page_has_every_claim(run: Path, doc: dict) -> None:
    md = (run / "chapter3.md").read_text()
    ids = [c["id"] for c in doc["claims"]]
    assert ids == list(c3.CLAIM_IDS)
    for c in doc["claims"]:
        assert set(c) == {"id", "section", "claim", "test", "measured", "holds", "seeds", "holds_in", "reading",
                          "evidence"}
        assert c["holds"] in (True, False, None)
        assert re.search(rf"\| {c['id']} \|.*\| (holds|does not hold|not judged) \|", md), c["id"]
        if c["id"].startswith("NY"):  # every claim under noise states the seeds and how many hold
            assert c["seeds"] == SEEDS and 0 <= c["holds_in"] <= SEEDS
            assert f"holds in {c['holds_in']} of {SEEDS} seeds" in c["measured"]
            assert re.search(rf"\| {c['id']} \|.*\| {c['holds_in']} of {SEEDS} \|", md), c["id"]
        if c["holds"] is False:
            assert c["reading"].startswith("a failure of the claim") and f"**{c['id']}**" in md
    assert "de-emphasise DC" not in md.replace("it does not de-emphasise DC", "")


def test_noisy_verdicts_are_the_seed_counts(doc: dict) -> None:
    """Each noisy claim's count recomputed from the per-seed rows by its own rule, and the verdict is the
    majority of the seeds."""
    rows = [(r["fits"]["unweighted"], r["fits"]["weighted"]) for r in doc["noisy"]["per_seed"]]
    own = {
        "NY3": [w["loop_stable"] and max(w["offset"]) <= c3.OFFSET_TOL for _, w in rows],
        "NY4": [sum(u["iae"]) > sum(w["iae"]) for u, w in rows],
        "NY5": [w["spectral_radius_high_mean"] <= 0.5 * u["spectral_radius_high_mean"] for u, w in rows],
        "NY7": [w["weighted_error_masked"] < u["weighted_error_masked"] for u, w in rows],
    }
    claims = {c["id"]: c for c in doc["claims"]}
    for cid, hits in own.items():
        assert claims[cid]["holds_in"] == sum(hits), cid
        assert claims[cid]["holds"] == (sum(hits) > len(rows) / 2), cid
    gain = sum(w["gain_relative_error"] < u["gain_relative_error"] for u, w in rows)
    agg = doc["noisy"]["aggregate"]
    assert agg["weighted_lower_gain_relative_error_count"] == gain
    assert doc["findings"][0]["weighted_lower_gain_error_seeds"] == gain


def test_weight_per_line_and_at_dc_recomputed(noise_free_fit: tuple, doc: dict) -> None:
    """The weight sigma(Wy S~) sigma(C S~ V) from the state-space sensitivities of the model's loop (python
    arrays, not the library's weight code), on the lines and at w_1 / DC_FACTOR; the JSON's noise-free rows
    are the same numbers."""
    F, fits = noise_free_fit
    for name in c3.FITS:
        model = fits[name].model
        mpc = c3.mpc_for(model, c3.UWT["noise-free"])
        for idx, Ns, want in ((F.indices, F.Ns, doc["noise_free"]["fits"][name]["weight_per_line"]),
                              (np.array([1]), F.Ns * c3.DC_FACTOR, [doc["noise_free"]["fits"][name]["weight_dc"][
                                  "weight"]])):
            S, H, _ = sensitivities(model, mpc, lines=(idx, Ns))
            W1 = np.linalg.solve(model.line_response(idx, Ns, c3.T), H)  # P~^-1 H~ = C S~
            V = 1.0 / (1.0 - np.exp(-2j * np.pi * idx / Ns))
            got = np.linalg.norm(S, 2, axis=(1, 2)) * np.linalg.norm(W1, 2, axis=(1, 2)) * np.abs(V)
            np.testing.assert_allclose(want, got, rtol=1e-6, err_msg=name)
    dc = doc["noise_free"]["fits"]["weighted"]["weight_dc"]
    assert dc["weight"] == pytest.approx(dc["weight_coarse"], rel=1e-3)  # the limit has converged


@pytest.mark.parametrize("argv, pattern", [
    (["--seeds", "0"], "--seeds: must be an integer >= 1"),
    (["--starts", "2"], "--starts: chapter3 has no multistart search"),
    (["--signals", "{tmp}"], "--signals: only fig35 takes it"),
    (["--design", "hadamard"], "--design must be one of zippered, full-column"),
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
    """The weighted fit minimises the control-relevant criterion (3.58) with the design's T_m: noise-free its
    value is below the unweighted model's (each with its own loop); NF6 says so."""
    nf = doc["noise_free"]["fits"]
    assert nf["weighted"]["weighted_error_masked"] < nf["unweighted"]["weighted_error_masked"]
    verdict = {c["id"]: c["holds"] for c in doc["claims"]}
    assert verdict["NF6"] is True


def test_verdicts_follow_their_numbers(doc: dict) -> None:
    """NF2 recomputed from the JSON numbers, on the thesis' design and on the departure."""
    for blk in (doc, doc["comparison"]["full-column"]):
        nf = blk["noise_free"]["fits"]
        verdict = {c["id"]: c["holds"] for c in blk["claims"]}
        assert verdict["NF2"] == (nf["weighted"]["gain_relative_error"] < nf["unweighted"]["gain_relative_error"])


def test_design_option(tmp_path: Path) -> None:
    """The full-column design as the design of the claims (``Settings(design="full-column")``, ``--design``): its
    block says it departs, and a claim that fails there is not read as a failure of the thesis' claim."""
    fc = c3.experiment_design("full-column")
    nf, noisy = c3.run_design(fc, [0], None, keep_traces=False)
    blk = c3.design_block(fc, nf, noisy)
    assert blk["design"] == "full-column" and blk["departure"] is True
    assert blk["definitions"]["signal"].startswith("DEPARTURE")
    assert any(c["holds"] is False for c in blk["claims"])
    for c in blk["claims"]:
        assert c["holds"] is not False or c["reading"].startswith("not a test of the thesis' claim"), c["id"]
    with pytest.raises(InputError, match="design must be one of"):
        c3.reproduce(tmp_path / "x", c3.Settings(design="both"))


def test_design_is_a_chapter3_option(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["reproduce", "table2", "--design", "zippered", "--out", str(tmp_path / "o")]) == 2
    assert "--design: only chapter3 takes it" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
