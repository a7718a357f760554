"""The Weyl-discrepancy formulation (formulations.weyl): predictors from rest, the Weyl rows, solved designs."""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations.algebra import CasadiOps, NumpyOps
from crident.plants import LinearPlant, model0

from crident import formulations as F
from crident import solvers
from crident.errors import InputError
from crident.signals.uniformity import to_unit_box, weyl_sums

T = 15.0


def _point(f: F.Formulation, seed: int = 0, scale: float = 0.3) -> dict[str, np.ndarray]:
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    vals = dict(F.weyl_start_points(lay, 1, seed=seed, scale=(0.0, scale))[0])
    f.build(NumpyOps(), values=vals, rng=np.random.default_rng(seed))  # the other variables' initialisers
    return vals


def _small(**kw: object) -> F.Formulation:
    lay = F.weyl_layout(2, 24, T, 2, amplitude=0.5)
    opts = dict(L=1, eps=1e-3, box=1.0, max_abs_u=1.0, max_du=0.5, max_abs_y=1.0, max_dy=0.5)
    opts.update(kw)
    return F.weyl_design(lay, model0(), **opts)  # type: ignore[arg-type]


def test_layout_is_5_17() -> None:
    lay = F.weyl_layout(2, 60, T, 4)
    assert lay.n_lines == 2 * 2 * 4
    by_ch = {c: sorted(ln.index for ln in lay.lines if ln.channels == (c,)) for c in (0, 1)}
    assert by_ch[0] == [1, 3, 4, 6, 7, 9, 10, 12]  # j, (m+1)+j, ... and the correlated m+1, 2(m+1), ...
    assert by_ch[1] == [2, 3, 5, 6, 8, 9, 11, 12]
    assert all(ln.bounds == (0.0, 1.0) and ln.role == "snow" for ln in lay.lines)


@pytest.mark.parametrize("cycles", [1, 2, 3])
def test_from_rest_equals_simulation(cycles: int) -> None:
    P = model0()
    Ns = 30
    u = np.random.default_rng(cycles).normal(size=(Ns, 2))
    blk = F.FromRest(P, cycles=cycles)
    y, dy = blk.predict(u, T)
    ysim, _ = P.simulate(np.vstack([u] * cycles), T)
    last = ysim[(cycles - 1) * Ns :]
    np.testing.assert_allclose(y, last, atol=1e-9 * np.abs(last).max(), rtol=0)
    prev = ysim[(cycles - 1) * Ns - 1] if cycles > 1 else np.zeros(2)
    np.testing.assert_allclose(dy, np.diff(np.vstack([prev, last]), axis=0), atol=1e-9 * np.abs(last).max())


def test_from_rest_with_delays_matches_simulation() -> None:
    P = LinearPlant([[[(2.0, 10.0, 7.5)], [(-1.0, 5.0, 0.0)]]], name="delayed")
    u = np.random.default_rng(0).normal(size=(20, 2))
    y, _ = F.FromRest(P).predict(u, 3.0)
    np.testing.assert_allclose(y, P.simulate(np.vstack([u, u]), 3.0)[0][20:], atol=1e-12)


def test_formulation_outputs_equal_simulation_in_numpy_and_casadi() -> None:
    f = _small()
    vals = _point(f)
    ev = f.evaluate(vals)
    u, y = ev.signals["u"], ev.signals["y"]
    ysim, _ = model0().simulate(np.vstack([u, u]), T)
    np.testing.assert_allclose(y, ysim[24:], atol=1e-9)
    np.testing.assert_allclose(ev.signals["dy"], ysim[24:] - ysim[23:-1], atol=1e-9)
    # the CasADi graph gives the same Weyl rows as numpy
    import casadi as ca

    ctx = f.build(CasadiOps("SX"))
    xs = ca.vertcat(*[ctx.var_expr[k] for k in ctx.variables])
    xv = np.concatenate([np.asarray(vals[k], dtype=float).reshape(-1) for k in ctx.variables])
    cn = f.build(NumpyOps(), values=dict(vals), rng=None)
    for c_sym, c_num in zip(ctx.constraints, cn.constraints, strict=True):
        if c_sym.name.startswith("weyl."):
            got = np.asarray(ca.Function("g", [xs], [c_sym.lhs])(xv)).reshape(-1)
            np.testing.assert_allclose(got, np.asarray(c_num.lhs, dtype=float).reshape(-1), atol=1e-9)


def test_weyl_sums_equal_uniformity_module() -> None:
    f = _small(L=3)
    ev = f.evaluate(_point(f))
    y = ev.signals["y"]
    two = next(b for b in f.blocks if isinstance(b, F.WeylDiscrepancy))
    assert two.two_sided  # the default
    blk = F.WeylDiscrepancy(box=1.0, L=3, two_sided=False)  # the thesis' print
    c, s = blk.sums(y)
    W, S = weyl_sums(to_unit_box(y, 1.0), 3)
    np.testing.assert_array_equal(blk.vectors(2), W)
    np.testing.assert_allclose(c, len(y) * S.real, atol=1e-9)
    np.testing.assert_allclose(s, len(y) * S.imag, atol=1e-9)
    assert blk.largest(y) == pytest.approx(max(c.max(), np.abs(s).max()), abs=1e-12)
    # the half set with two-sided sine rows is the same bound; the two-sided bound is never lower and is the
    # largest of |S_cos|, |S_sin|
    half = F.WeylDiscrepancy(box=1.0, L=3, half=True, two_sided=False)
    assert half.largest(y) == pytest.approx(blk.largest(y), abs=1e-12)
    assert two.largest(y) == pytest.approx(max(np.abs(c).max(), np.abs(s).max()), abs=1e-12)
    big = len(y) * np.abs(S).max()  # max(|Re S|, |Im S|) <= |S| <= sqrt(2) max(|Re S|, |Im S|)
    assert big / np.sqrt(2) - 1e-9 <= two.largest(y) <= big + 1e-9
    assert len(half.vectors(2)) == 24 and len(blk.vectors(2)) == 48 == len(two.vectors(2))


def test_row_counts_thesis_L6() -> None:
    blk = F.WeylDiscrepancy(box=1.0, L=6, two_sided=False)
    assert blk.vectors(2).shape == (168, 2)
    f = F.weyl_design(F.weyl_layout(2, 40, T, 3), model0(), L=6, box=1.0, two_sided=False)
    ctx = f.build(NumpyOps(), values=_point(f), rng=None)
    rows = {c.name: c.size for c in ctx.constraints if c.name.startswith("weyl.")}
    assert rows == {"weyl.cos_upper": 168, "weyl.sin_upper": 168}
    # the default two-sided rows: both signs over the full W (672 rows); the half set writes each pair once
    for half, n in ((False, 168), (True, 84)):
        f2 = F.weyl_design(F.weyl_layout(2, 40, T, 3), model0(), L=6, box=1.0, half=half)
        ctx2 = f2.build(NumpyOps(), values=_point(f2), rng=None)
        rows2 = {c.name: c.size for c in ctx2.constraints if c.name.startswith("weyl.")}
        assert rows2 == {"weyl.cos_upper": n, "weyl.sin_upper": n, "weyl.cos_lower": n, "weyl.sin_lower": n}


@pytest.fixture(scope="module")
def solved() -> solvers.Result:
    f = _small(L=2, max_cf_y=2.5)
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    return solvers.solve(f, "ipopt", x0=F.weyl_start_points(lay, 1, seed=0, formulation=f))


def test_solved_design_holds_limits_on_second_cycle(solved: solvers.Result) -> None:
    assert solved.ok, solved.status
    assert {"y1", "y2", "y_points1", "y_points2", "dy1"} <= set(solved.metrics)  # distinct channel names
    u = solved.signals["u"]
    ysim, _ = model0().simulate(np.vstack([u, u]), T)
    y2 = ysim[24:]
    np.testing.assert_allclose(solved.signals["y"], y2, atol=1e-9)
    tol = 1e-6
    assert np.abs(u).max() <= 1.0 + tol
    assert np.abs(np.diff(np.vstack([u[-1:], u]), axis=0)).max() <= 0.5 + tol  # u(Ns) - u(Ns-1) included
    assert np.abs(y2).max() <= 1.0 + tol
    assert np.abs(ysim[24:] - ysim[23:-1]).max() <= 0.5 + tol  # (5.13): k = Ns-1 .. 2Ns-2
    cf = np.abs(y2).max(axis=0) / np.sqrt(np.mean(y2**2, axis=0))
    assert cf.max() <= 2.5 + tol
    blk = next(b for b in solved.formulation.blocks if isinstance(b, F.WeylDiscrepancy))
    t = float(solved.values["weyl.t"][0])
    assert blk.largest(y2) <= t + tol and t >= 1e-3
    assert solved.objective == pytest.approx(max(1e-3, blk.largest(y2)), abs=1e-9)


def test_ipopt_and_pyomo_same_optimum() -> None:
    # the same start near a local optimum (an Ipopt optimum, phases and scales perturbed): both backends
    # converge to the same optimum; from a random start they may end in different local optima
    f = _small(L=1, two_sided=True, max_abs_y=0.6, box=0.6)
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    first = solvers.solve(f, "ipopt", x0=F.weyl_start_points(lay, 1, seed=3, formulation=f))
    assert first.ok, first.status
    rng = np.random.default_rng(0)
    x0 = {"u.phase": first.values["u.phase"] + rng.normal(0.0, 0.002, lay.n_lines),
          "u.scale": np.clip(first.values["u.scale"] * (1 + rng.normal(0.0, 0.002, lay.n_lines)), 0.0, 1.0)}
    a = solvers.solve(f, "ipopt", x0=x0)
    b = solvers.solve(f, "pyomo", x0=x0)
    assert a.ok and b.ok, (a.status, b.status)
    assert a.objective > 1e-3 + 1e-4  # the bound eps is not what stops it: a real optimum
    assert b.objective == pytest.approx(a.objective, abs=1e-6)
    np.testing.assert_allclose(b.signals["y"], a.signals["y"], atol=1e-4)


def test_recursion_from_rest_equals_simulation() -> None:
    P = model0()
    a = np.exp(-T / 75.0)
    K = np.array([[87.8, -86.4], [108.2, -109.6]])

    def f(ops: object, y_past: list, u_past: list) -> object:  # (5.10)-(5.11)
        return y_past[0] * a + ops.rmatmul(u_past[1], (1 - a) * K.T)  # type: ignore[attr-defined]

    rec = F.RecursionFromRest(f, outputs=2, na=1, nb=2)
    lay = F.weyl_layout(2, 24, T, 2, amplitude=0.5)
    form = F.Formulation(blocks=[F.Multisine(lay, free="phases+snow"), rec, F.WeylDiscrepancy(box=1.0, L=1)])
    x0 = F.weyl_start_points(lay, 1, seed=1, scale=(0.0, 0.3))[0]
    u = np.asarray(form.build(NumpyOps(), values=dict(x0), rng=np.random.default_rng(0)).signals["u"])
    ysim, _ = P.simulate(np.vstack([u, u]), T)
    vals = dict(x0)
    vals["y.y"] = ysim.T.reshape(-1)  # per output, 2 Ns samples
    vals["weyl.t"] = np.array([1.0])
    ev = form.evaluate(vals)
    assert ev.residuals["y.dynamics"] <= 1e-9
    np.testing.assert_allclose(ev.signals["y"], ysim[24:], atol=1e-12)
    np.testing.assert_allclose(ev.signals["dy"], ysim[24:] - ysim[23:-1], atol=1e-12)


def test_any_predictor_publishing_y_plugs_in() -> None:
    lay = F.weyl_layout(2, 24, T, 2, amplitude=0.5)
    f = F.weyl_design(lay, predictor=F.LinearSteadyState(model0()), L=1, box=1.0, max_abs_y=1.0, max_dy=0.5)
    ev = f.evaluate(_point(f))
    u = ev.signals["u"]
    np.testing.assert_allclose(ev.signals["y"], model0().periodic_steady_state(u, T), atol=1e-9)
    assert "limit_move_y.upper" in ev.residuals  # periodic MoveLimit on y (no dy published)


def test_scaled_starts_meet_the_limits() -> None:
    f = _small()
    lay = next(b.layout for b in f.blocks if isinstance(b, F.Multisine))
    for x0 in F.weyl_start_points(lay, 3, seed=5, formulation=f, fraction=0.5):
        ev = f.evaluate(x0)
        assert np.abs(ev.signals["y"]).max() <= 0.5 + 1e-12
        assert np.abs(ev.signals["u"]).max() <= 0.5 + 1e-12
        assert max(v for k, v in ev.residuals.items() if k.startswith("limit_")) == 0.0
    a = F.weyl_start_points(lay, 2, seed=5)
    b = F.weyl_start_points(lay, 2, seed=5)
    np.testing.assert_array_equal(a[1]["u.phase"], b[1]["u.phase"])  # seeded


def test_refusals() -> None:
    with pytest.raises(InputError, match="L"):
        F.WeylDiscrepancy(L=0)
    with pytest.raises(InputError, match="eps"):
        F.WeylDiscrepancy(eps=0.0)
    with pytest.raises(InputError, match="eps"):
        F.WeylDiscrepancy(eps=-1e-3)
    with pytest.raises(InputError, match="C_z"):
        F.WeylDiscrepancy(box=0.0)
    with pytest.raises(InputError, match="C_z"):
        F.WeylDiscrepancy(box=[1.0, -2.0])
    with pytest.raises(InputError, match="box"):  # bad p: three box widths for two outputs
        f = _small(box=[1.0, 1.0, 1.0])
        f.evaluate(_point(f))
    with pytest.raises(InputError, match="p"):
        F.WeylDiscrepancy(box=1.0).vectors(0)
    with pytest.raises(InputError, match="max_cf"):
        F.CrestFactorBound(("y",), 0.9)
    with pytest.raises(InputError, match="discretize"):
        F.FromRest(object())
    with pytest.raises(InputError, match="cycles"):
        F.FromRest(model0(), cycles=0)
    with pytest.raises(InputError, match="ns"):
        F.weyl_layout(2, 20, T, 4)
    with pytest.raises(InputError, match="amplitude"):
        F.weyl_layout(2, 60, T, 4, amplitude=0.0)
    with pytest.raises(InputError, match="predictor"):
        F.weyl_design(F.weyl_layout(2, 24, T, 2), predictor=F.Gain(np.eye(2), name="z"))
    with pytest.raises(InputError, match="two_sided"):
        F.WeylDiscrepancy(two_sided="yes")  # type: ignore[arg-type]


def test_closed_loop_predictor_plugs_in() -> None:
    # Weyl in closed loop: the multisine is the reference r of the (2.132) PI loop, y its periodic steady state
    from crident.formulations.controllers import pi_with_decoupler

    P = model0()
    C, D = pi_with_decoupler(P, lam=25.0, tau=75.0, T=T)
    lay = F.weyl_layout(2, 24, T, 2, amplitude=0.5)
    f = F.weyl_design(lay, predictor=F.ClosedLoop(P, C, D), signal="r", L=1, box=1.0, max_abs_y=1.0, max_abs_u=1.0)
    vals = dict(F.weyl_start_points(lay, 1, seed=0, signal="r")[0])
    f.build(NumpyOps(), values=vals, rng=np.random.default_rng(0))
    ev = f.evaluate(vals)
    blk = next(b for b in f.blocks if isinstance(b, F.WeylDiscrepancy))
    assert ev.objective == pytest.approx(max(1e-3, blk.largest(ev.signals["y"])), abs=1e-12)
    assert {"u", "y", "e", "r"} <= set(ev.signals) and ev.signals["y"].shape == (24, 2)
