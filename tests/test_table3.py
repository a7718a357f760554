"""Table 3 (closed-loop design) in quick mode: the exported r, u, y obey the loop in periodic steady state,
checked in the time domain (the plant's state space and the PI difference equation iterated over cycles
from rest), every limit holds with periodic moves, and the exports follow the conventions."""

from __future__ import annotations

import json

import numpy as np
import pytest
from crident.formulations.controllers import pi_with_decoupler
from crident.plants import model0

from crident.cli import main
from crident.errors import InputError
from crident.reproduce import table3
from crident.reproduce.common import read_signals_csv

T = table3.T


@pytest.fixture(scope="module")
def quick():
    return table3.design(quick=True, seed=0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("t3")
    assert main(["reproduce", "table3", "--quick", "--out", str(out), "--no-progress"]) == 0
    return out


def simulate_loop_from_rest(r: np.ndarray, cycles: int) -> tuple[np.ndarray, np.ndarray]:
    """Time-domain closed loop: the plant's ZOH state space x+ = A x + B u, y = C x, and the PI with
    decoupler as its difference equation v(k) = v(k-1) + Kc (e(k) - a e(k-1)), u = D_ss v, e = r - y,
    driven by ``cycles`` periods of ``r`` from rest; returns the last period of u and y."""
    P = model0()
    A, B, Cp, _ = P.discretize(T)
    pi, dec = pi_with_decoupler(P, lam=25.0, tau=75.0, T=T)
    Kc, a, Dss = np.asarray(pi.Kc), np.asarray(pi.a), np.asarray(dec.K)
    Ns = r.shape[0]
    x = np.zeros(A.shape[0])
    v = np.zeros(2)
    e_prev = np.zeros(2)
    us, ys = np.zeros((cycles * Ns, 2)), np.zeros((cycles * Ns, 2))
    for k in range(cycles * Ns):
        y = Cp @ x
        e = r[k % Ns] - y
        v = v + Kc * (e - a * e_prev)
        u = Dss @ v
        us[k], ys[k] = u, y
        x = A @ x + B @ u
        e_prev = e
    return us[-Ns:], ys[-Ns:]


def test_design_dict_shapes_and_status(quick) -> None:
    d = quick
    Ns = table3.QUICK["Ns"]
    for k in ("r", "u", "y"):
        assert d[k].shape == (Ns, 2)
    assert d["status"] == "optimal" and d["feasible"] and d["ok"]
    assert set(d["limit_residuals"]) == {"limit_move_u.upper", "limit_move_u.lower", "limit_abs_u.upper",
                                         "limit_abs_u.lower", "limit_move_y.upper", "limit_move_y.lower",
                                         "limit_abs_y.upper", "limit_abs_y.lower"}
    assert max(d["limit_residuals"].values()) <= 1e-6
    # the reported crest factors are those of the arrays
    for s in ("u", "y", "r"):
        for c in range(2):
            x = d[s][:, c]
            assert d["cf"][f"{s}{c + 1}"] == pytest.approx(np.max(np.abs(x)) / np.sqrt(np.mean(x ** 2)), rel=1e-12)
    assert d["objective"] == pytest.approx(max(d["cf"][k] for k in ("u1", "u2", "y1", "y2")), rel=1e-12)
    # snow lines: the secondary band, amplitude scales within their bounds
    L = table3.layout(quick=True)
    ns = table3.QUICK["ns"]
    assert list(d["snow_indices"]) == list(range(2 * ns + 1, 2 * (ns + table3.QUICK["na"]) + 1))
    assert np.all(d["snow_scales"] >= table3.SNOW[0] - 1e-6) and np.all(d["snow_scales"] <= table3.SNOW[1] + 1e-6)
    assert L.Ns == Ns


def test_every_limit_holds_with_periodic_moves(quick) -> None:
    for s in ("u", "y"):
        x = quick[s]
        assert np.max(np.abs(x)) <= table3.LIMIT + 1e-6
        assert np.max(np.abs(x - np.roll(x, 1, axis=0))) <= table3.LIMIT + 1e-6
    # the design is pressed against some limit (else the scale would not matter)
    tight = [np.max(np.abs(quick[s])) for s in "uy"] + [np.max(np.abs(np.diff(quick[s], axis=0, append=quick[s][:1])))
                                                     for s in "uy"]
    assert max(tight) > table3.LIMIT - 1e-4


def test_loop_holds_in_periodic_steady_state_time_domain(quick) -> None:
    """u = D_ss PI (r - y) and y = P u, by simulating the loop from rest over 12 cycles (closed-loop poles
    0.918 and 0.819: the transient is below 1e-30 by then) and by the plant's own periodic steady state."""
    r, u, y = quick["r"], quick["u"], quick["y"]
    u_sim, y_sim = simulate_loop_from_rest(r, cycles=12)
    np.testing.assert_allclose(u_sim, u, rtol=0, atol=1e-8)
    np.testing.assert_allclose(y_sim, y, rtol=0, atol=1e-8)
    np.testing.assert_allclose(model0().periodic_steady_state(u, T), y, rtol=0, atol=1e-8)


def test_exports_signals_csv_and_json_with_the_thesis_rows(exported, quick) -> None:
    out = exported
    js = json.loads((out / "table3.json").read_text())
    assert len(js) == 1
    row = js[0]
    header, data = read_signals_csv(out / row["signals"])
    assert header == ["k", "t_min", "u1", "u2", "y1", "y2", "r1", "r2"]
    assert data.shape == (table3.QUICK["Ns"], 8)
    r, u, y = data[:, 6:8], data[:, 2:4], data[:, 4:6]
    np.testing.assert_allclose(r, quick["r"], atol=1e-12)  # same seed, same numbers
    np.testing.assert_allclose(u, quick["u"], atol=1e-12)
    u_sim, y_sim = simulate_loop_from_rest(r, cycles=12)
    np.testing.assert_allclose(u_sim, u, atol=1e-8)
    np.testing.assert_allclose(y_sim, y, atol=1e-8)
    assert set(row["metrics"]) == set(table3.SIGNALS) == set(row["paper"])
    assert row["paper"]["u1"]["CF"] == 1.3454 and row["paper"]["y1"]["CF"] == 1.2878
    assert row["design"]["snow_lines"] == [int(i) for i in quick["snow_indices"]]
    assert row["design"]["snow_bounds_relative"] == list(table3.SNOW)
    assert row["target"] == pytest.approx(1.3454 * 1.02)
    assert row["target_met"] == (max(row["metrics"][k]["CF"] for k in ("u1", "u2", "y1", "y2")) <= row["target"])
    md = (out / "table3.md").read_text()
    assert "snow on the secondary band" in md and "CF paper" in md
    assert (out / "table3" / "closed_loop" / "signals.png").is_file()


def test_scale_reads_the_table_rms_of_y1() -> None:
    """The primary amplitude gives the closed-loop y1 of the primary lines the table's rms; y2 then has
    the table's rms within 0.1 % (the reading is consistent)."""
    from crident import formulations as F

    L = table3.layout()
    P, C, D = table3.loop()
    f = F.Formulation(blocks=[F.Multisine(_primary(L), name="r"), F.ClosedLoop(P, C, D), F.CrestFactor(("y",))])
    y = f.evaluate(f.initial_point(np.random.default_rng(0))).signals["y"]
    rms = np.sqrt(np.mean(y ** 2, axis=0))
    paper = table3.paper_rows()
    assert rms[0] == pytest.approx(paper["y1"]["max"] / paper["y1"]["CF"], rel=1e-10)
    assert rms[1] == pytest.approx(paper["y2"]["max"] / paper["y2"]["CF"], rel=1e-3)


def _primary(L):
    from crident.signals import layouts

    return layouts.zippered(2, L.Ns, L.T, L.meta["ns"], amplitude=L.meta["amplitude"], hf=0.0, lf=0.0)


def test_bad_strategy_is_refused() -> None:
    with pytest.raises(InputError, match="strategy must be"):
        table3.design(quick=True, strategy="annealing")


def test_continuation_strategy_gives_a_verified_design() -> None:
    """The homotopy on the limits (strategies.continuation, factors 1.3, 1.1, 1): three stages, the last
    on the model itself, feasible with every limit."""
    d = table3.design(quick=True, strategy="continuation")
    assert d["ok"] and d["status"] == "optimal"
    assert [h["factor"] for h in d["result"].history] == [1.3, 1.1, 1.0]
    assert max(d["limit_residuals"].values()) <= 1e-6
    for s in ("u", "y"):
        x = d[s]
        assert np.max(np.abs(x)) <= table3.LIMIT + 1e-6
        assert np.max(np.abs(x - np.roll(x, 1, axis=0))) <= table3.LIMIT + 1e-6


def test_start_draws_snow_scales_uniformly_in_their_bounds() -> None:
    """The module notes' start: every snow scale drawn inside ``SNOW`` (spread over it, none at the upper
    bound the layout's own initial scale takes), phases in ``[0, 2 pi)``, a different draw per seed."""
    from crident.solvers import strategies

    f = table3.formulation(quick=True)
    L = table3.layout(quick=True)
    assert np.all(np.asarray(L.initial_scales())[np.asarray(L.free_mask)] == table3.SNOW[1])
    a0, a1 = (strategies.start_points(f, 1, s)[0]["r.scale"] for s in (0, 1))
    assert a0.size == int(np.sum(L.free_mask)) == 2 * table3.QUICK["na"]
    for a in (a0, a1):
        assert np.all((a >= table3.SNOW[0]) & (a < table3.SNOW[1]))
        assert np.min(a) < 0.25 * table3.SNOW[1] and np.max(a) > 0.75 * table3.SNOW[1]
    assert not np.allclose(a0, a1)
    ph = strategies.start_points(f, 1, 0)[0]["r.phase"]
    assert np.all((ph >= 0) & (ph < 2 * np.pi)) and np.ptp(ph) > np.pi


def test_reduced_newton_confirms_ipopts_quick_design_and_polishes_near_it(quick) -> None:
    """The reduced space is the same problem as Ipopt's lifted model: started at Ipopt's design (quick grid,
    seed 0) reduced-newton keeps a verified design with the same max CF(u, y) (measured: equal to 6e-10
    relative; the start is feasible, so this checks the two evaluations agree and the best feasible iterate is
    kept); started 0.05 rad of phase noise away (a max CF at least 1 % higher) it comes back,
    by its own steps, to a verified design no worse than Ipopt's (measured: 1.5367 against 1.5433)."""
    from crident import solvers

    d = quick
    assert d["ok"] and d["status"] == "optimal"
    f = table3.formulation(quick=True)
    x = {k: np.asarray(d["result"].values[k]) for k in ("r.phase", "r.scale")}
    r = solvers.solve(f, "reduced-newton", x0=x)
    assert r.ok and max(r.residuals.values()) <= 1e-6
    assert r.objective == pytest.approx(d["objective"], rel=1e-8)
    noisy = {"r.phase": x["r.phase"] + 0.05 * np.random.default_rng(1).standard_normal(x["r.phase"].size),
             "r.scale": x["r.scale"]}
    f0 = f.evaluate(f.complete({**f.initial_point(np.random.default_rng(0)), **noisy})).objective
    assert f0 > d["objective"] * 1.01  # the noise is a real move away
    r2 = solvers.solve(f, "reduced-newton", x0=noisy)
    assert r2.ok and max(r2.residuals.values()) <= 1e-6
    assert r2.objective <= d["objective"] * (1 + 1e-6)
