"""formulations.weyl_feasible_start(s): a start made feasible by shrinking its line scales, every variable
completed and t at the start's own largest Weyl sum; on Model0 from rest and on a NARX predictor that diverges
on a large start."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import NARXModel, NARXOrders, model0

from crident import formulations as F
from crident.errors import InputError, SolveFailed

T = 15.0


def _design(amplitude: float = 3.0) -> F.Formulation:
    lay = F.weyl_layout(2, 24, T, 2, amplitude=amplitude)
    return F.weyl_design(lay, model0(), L=1, eps=1e-3, box=1.0, max_abs_u=1.0, max_du=0.5, max_abs_y=1.0,
                         max_dy=0.5)


def _worst(f: F.Formulation, x: dict[str, np.ndarray]) -> float:
    with np.errstate(all="ignore"):
        res = np.array(list(f.evaluate(x).residuals.values()), dtype=float)
    return float(np.inf) if not np.all(np.isfinite(res)) else float(res.max(initial=0.0))


def _weyl_block(f: F.Formulation) -> F.WeylDiscrepancy:
    return next(b for b in f.blocks if isinstance(b, F.WeylDiscrepancy))


def test_shrinks_to_the_first_feasible_scale() -> None:
    """A start of full line scales at amplitude 3 breaks the limits; the feasible start has the same phases and
    the scales times 0.7^k, feasible at k and not at k - 1; every variable is given, t is the largest sum of
    the start's own signals (max(eps, ...)), so the model's own residuals are all within 1e-9."""
    f = _design()
    lay = f.signal.layout
    start = {"u.phase": np.random.default_rng(3).uniform(0, 2 * np.pi, lay.n_lines), "u.scale": np.ones(lay.n_lines)}
    assert _worst(f, start) > 1e-9
    x = F.weyl_feasible_start(f, start)
    assert set(x) == set(f.variable_specs())
    np.testing.assert_array_equal(x["u.phase"], start["u.phase"])
    k = round(np.log(x["u.scale"][0]) / np.log(0.7))
    assert k >= 1
    np.testing.assert_allclose(x["u.scale"], 0.7 ** k, rtol=1e-12)
    assert _worst(f, x) <= 1e-9
    assert _worst(f, {**start, "u.scale": x["u.scale"] / 0.7}) > 1e-9
    ev = f.evaluate(x)
    w = _weyl_block(f)
    assert x[f"{w.name}.t"][0] == pytest.approx(w.objective_value(ev.signals), rel=1e-14)
    # a start inside the limits is returned unshrunk
    y = F.weyl_feasible_start(f, {**start, "u.scale": x["u.scale"]})
    np.testing.assert_array_equal(y["u.scale"], x["u.scale"])


def test_feasible_starts_are_seeded_weyl_start_points() -> None:
    """weyl_feasible_starts = weyl_start_points of the model's multisine, each through weyl_feasible_start."""
    f = _design()
    xs = F.weyl_feasible_starts(f, 3, seed=5)
    ref = F.weyl_start_points(f.signal.layout, 3, seed=5, formulation=f)
    assert len(xs) == 3
    for x, r in zip(xs, ref, strict=True):
        np.testing.assert_array_equal(x["u.phase"], r["u.phase"])
        assert _worst(f, x) <= 1e-9
        np.testing.assert_array_equal(x["u.scale"], F.weyl_feasible_start(f, r)["u.scale"])
    again = F.weyl_feasible_starts(f, 3, seed=5)
    for a, b in zip(xs, again, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


def test_diverging_narx_start_is_shrunk() -> None:
    """A NARX with a quadratic output term (y1+ = 0.5 y1 + 0.6 u1 + 0.4 y1^2 + ...) diverges on a full-scale
    start: the leading-cycle predictor's outputs are not finite there; the feasible start is bounded, inside
    the limits, and its t is the largest Weyl sum."""
    o = NARXOrders.create(2, 2, 1, 0, 1, 0, 1)  # constant, y(k-1), u(k-1), then the 10 products of them
    th = [np.zeros(15), np.zeros(15)]
    th[0][1], th[0][3], th[0][5] = 0.5, 0.6, 0.4
    th[1][2], th[1][4] = 0.4, -0.6
    model = NARXModel(th, o, 1.0, name="diverging narx")
    lay = F.weyl_layout(2, 20, 1.0, 2, amplitude=4.0)
    f = F.weyl_design(lay, predictor=F.NARXPredictor(model, transient="leading-cycle"), L=1, box=1.0,
                      max_abs_u=4.0, max_du=8.0, max_abs_y=1.0, max_dy=2.0)
    start = {"u.phase": np.zeros(lay.n_lines), "u.scale": np.ones(lay.n_lines)}
    with np.errstate(all="ignore"):
        y_big = model.simulate(np.vstack([f.evaluate(start).signals["u"]] * 2))
    assert not np.all(np.isfinite(y_big)) or np.abs(y_big).max() > 1e6
    assert _worst(f, start) == np.inf
    x = F.weyl_feasible_start(f, start)
    assert _worst(f, x) <= 1e-9
    ev = f.evaluate(x)
    assert np.abs(ev.signals["y"]).max() <= 1.0 + 1e-9
    w = _weyl_block(f)
    assert x[f"{w.name}.t"][0] == pytest.approx(w.objective_value(ev.signals), rel=1e-14)


@pytest.mark.parametrize("kw,match", [({"shrink": 1.0}, "shrink"), ({"shrink": 0.0}, "shrink"),
                                      ({"tries": 0}, "tries"), ({"tol": -1.0}, "tol")])
def test_refusals(kw: dict, match: str) -> None:
    f = _design()
    start = F.weyl_start_points(f.signal.layout, 1, seed=0)[0]
    with pytest.raises(InputError, match=match):
        F.weyl_feasible_start(f, start, **kw)


def test_no_scale_and_no_feasible_start() -> None:
    f = _design()
    start = F.weyl_start_points(f.signal.layout, 1, seed=0)[0]
    with pytest.raises(InputError, match="u.scale"):
        F.weyl_feasible_start(f, {"u.phase": start["u.phase"]})
    big = {"u.phase": start["u.phase"], "u.scale": np.ones_like(start["u.scale"])}
    with pytest.raises(SolveFailed, match="2 shrinkings"):
        F.weyl_feasible_start(f, big, tries=2, shrink=0.99)
