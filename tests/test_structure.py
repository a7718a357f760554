"""The structure vocabulary, cone constraint families and the formulation fingerprint."""

import numpy as np
import pytest
from crident.formulations import structure as S
from crident.formulations.algebra import Context

from crident import formulations as F
from crident import plants, solvers
from crident.signals import layouts


class NormBound(F.Block):
    """A user block: ``||u1|| <= radius`` (second-order cone) and ``[[r, x], [x, r]] >= 0`` (PSD)."""

    name = "norm_bound"

    def __init__(self, radius: float) -> None:
        self.radius = radius

    @property
    def structure(self) -> frozenset[str]:
        return frozenset({S.LINEAR, S.CONIC_SOC, S.CONIC_PSD})

    def build(self, ctx: Context) -> None:
        u = ctx.signal("u")
        x = ctx.ops.column(u, 0)
        ctx.add_soc("norm", ctx.const(np.array([[self.radius]])), x)
        a = x[0:1, :]
        r = ctx.const(np.array([[self.radius]]))
        ctx.add_psd("lmi", ctx.ops.vstack([ctx.ops.hstack([r, a]), ctx.ops.hstack([a, r])]))


def _model(radius: float) -> F.Formulation:
    L = layouts.zippered(1, Ns=32, T=1.0, ns=3, hf=0.0)
    return F.Formulation(F.Multisine(L), objective=F.CrestFactor(("u",)), blocks=[NormBound(radius)])


def test_cone_residuals_are_evaluated_with_numpy():
    f = _model(1e-3)
    x0 = f.initial_point(np.random.default_rng(0))
    ev = f.evaluate(x0)
    u = ev.signals["u"][:, 0]
    assert ev.residuals["norm_bound.norm"] == pytest.approx(np.linalg.norm(u) - 1e-3, rel=1e-12)
    assert ev.residuals["norm_bound.lmi"] == pytest.approx(max(abs(u[0]) - 1e-3, 0.0), rel=1e-12, abs=1e-15)
    assert _model(1e6).evaluate(x0).residuals["norm_bound.norm"] == 0.0


def test_nlp_backends_refuse_cones_by_structure():
    f = _model(1.0)
    assert S.SMOOTH not in f.structure and S.CONIC_SOC in f.structure
    for name in ("ipopt", "pyomo"):
        ok, why = solvers.backend(name).accepts(f)
        assert not ok and "norm_bound" in why and "smooth" in why


def test_fingerprint_changes_when_a_block_is_appended():
    P = plants.model0()
    L = layouts.zippered(2, Ns=210, T=15.0, ns=26)
    f = F.min_cf_y(L, P)
    before = f.fingerprint()
    assert f.fingerprint() == before
    f.limits.append(F.AmplitudeLimit("y", max_abs=0.5))
    assert f.fingerprint() != before


def test_vocabulary_is_documented():
    for term in (S.SMOOTH, S.LINEAR, S.CONIC_PSD, S.MINMAX, S.FIXED_POWER, S.CONVEX):
        assert S.describe(term)
    with pytest.raises(KeyError, match="unknown structure term"):
        S.describe("nonsense")
