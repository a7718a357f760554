"""solvers.strategies.monotone_sweep: a loosening sequence of models solved with warm starts, against the closed
form; the kept (verified) start when a warm-started solve fails; a model that does not admit the previous design;
the refusals."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from crident.formulations import Block, Context, Formulation
from crident.solvers import strategies

from crident.errors import InputError


@dataclass
class BoundedQuadratic(Block):
    """min (x1 - 3)^2 + (x2 + 1)^2 subject to x1 + x2 <= b (a bound that loosens)."""

    b: float
    name: str = "q"

    def build(self, ctx: Context) -> None:
        x = ctx.variable("x", 2, lb=-50.0, ub=50.0, init=0.0)
        ctx.add_le("sum", ctx.ops.sum_rows(x), self.b)
        ctx.minimize((x[0, 0] - 3.0) ** 2 + (x[1, 0] + 1.0) ** 2)

    def describe(self) -> dict[str, Any]:
        return {"block": "BoundedQuadratic", "b": self.b}


def _optimum(b: float) -> tuple[np.ndarray, float]:
    """The closed form: the unconstrained optimum (3, -1) when 3 - 1 <= b, else its projection on x1 + x2 = b."""
    c = np.array([3.0, -1.0])
    if c.sum() <= b:
        return c, 0.0
    x = c - (c.sum() - b) / 2.0
    return x, float(np.sum((x - c) ** 2))


BOUNDS = (-2.0, 0.0, 1.0, 5.0)


def test_loosening_sweep_against_closed_form() -> None:
    forms = (Formulation(BoundedQuadratic(b), name=f"b={b}") for b in BOUNDS)  # a generator is fine
    points = strategies.monotone_sweep(forms, "ipopt", starts=2, seed=3)
    assert [p.warm_start for p in points] == [False, True, True, True]
    assert not any(p.kept_start for p in points)
    objs = [p.result.objective for p in points]
    for b, p in zip(BOUNDS, points, strict=True):
        x, obj = _optimum(b)
        assert p.result.ok and p.solver_status == p.result.status
        np.testing.assert_allclose(p.result.values["q.x"], x, atol=1e-6)
        assert p.result.objective == pytest.approx(obj, abs=1e-6)
        assert p.seconds > 0
    assert all(b <= a + 1e-6 for a, b in zip(objs, objs[1:], strict=False))  # never increases


def test_failed_warm_solve_keeps_the_verified_start() -> None:
    """Warm solves limited to one Ipopt iteration end at the iteration limit (not ok): each later point keeps the
    previous design, verified against its own (looser) model, so the objective stays that of the first point."""
    forms = [Formulation(BoundedQuadratic(b), name=f"b={b}") for b in BOUNDS]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        points = strategies.monotone_sweep(forms, "ipopt", warm_options={"ipopt.max_iter": 1})
    first = points[0].result
    x0, obj0 = _optimum(BOUNDS[0])
    assert first.ok and first.objective == pytest.approx(obj0, abs=1e-6)
    for f, p in zip(forms[1:], points[1:], strict=True):
        assert p.kept_start and p.warm_start
        assert p.solver_status != p.result.status and p.result.status == first.status
        assert p.result.ok and p.result.formulation is f
        np.testing.assert_array_equal(p.result.values["q.x"], first.values["q.x"])
        assert p.result.objective == pytest.approx(first.objective, rel=1e-12)
        assert p.result.max_residual == 0.0  # x1 + x2 = -2 is strictly inside b >= 0
    direct = strategies.verified_start(forms[2], first, points[2].result)
    np.testing.assert_array_equal(direct.values["q.x"], first.values["q.x"])


def test_tightening_model_is_not_kept() -> None:
    """A later model that does not admit the previous design: its own optimum is higher and is reported, not
    the infeasible start."""
    forms = [Formulation(BoundedQuadratic(b)) for b in (5.0, -2.0)]
    points = strategies.monotone_sweep(forms, "ipopt")
    assert not points[1].kept_start
    assert points[1].result.objective == pytest.approx(_optimum(-2.0)[1], abs=1e-6)


def test_cold_start_callable_and_refusals() -> None:
    seen: list[str] = []

    def x0(f: Formulation) -> dict[str, np.ndarray]:
        seen.append(f.name)
        return {"q.x": np.array([1.0, 1.0])}

    pts = strategies.monotone_sweep([Formulation(BoundedQuadratic(1.0), name="one")], "ipopt", x0=x0)
    assert seen == ["one"] and pts[0].result.ok
    with pytest.raises(InputError, match="at least one"):
        strategies.monotone_sweep([], "ipopt")
    with pytest.raises(InputError, match="tol"):
        strategies.monotone_sweep([Formulation(BoundedQuadratic(1.0))], "ipopt", tol=0.0)
