"""solvers.strategies.best_polya_phases / polya_then_polish: the per-channel-group best of seeded Pólya runs
(against the runs made here one by one), the verified design, the polish never worse; refusals."""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations import CrestFactor, Formulation, Multisine
from crident.solvers import strategies
from crident.solvers.polya import polya_min_cf

from crident.errors import InputError
from crident.signals import layouts
from crident.signals.metrics import crest_factors


def _model() -> Formulation:
    """min max CF(u) of a standard zippered pair: the two channels share no line (two independent groups)."""
    lay = layouts.zippered(2, 40, 2.0, 5, hf=0.0, lf=0.0)
    return Formulation(Multisine(lay), [], CrestFactor(("u",)), name="min CF(u)")


def test_best_phases_combine_the_best_start_of_each_channel() -> None:
    f = _model()
    lay = f.signal.layout
    starts, seed = 4, 11
    x = strategies.best_polya_phases(f, starts, seed)
    # the runs one by one, as the strategy seeds them
    cfs = []
    for ss in np.random.SeedSequence(seed).spawn(starts):
        ph0 = f.initial_point(np.random.default_rng(ss))["u.phase"]
        cfs.append(polya_min_cf(lay, phases0=ph0).cf)
    cfs = np.asarray(cfs)  # (starts, 2)
    got = crest_factors(lay.synthesize(x["u.phase"]))
    np.testing.assert_allclose(got, cfs.min(axis=0), rtol=1e-9)


def test_polya_then_polish_is_verified_and_never_worse() -> None:
    f = _model()
    plain = strategies.polya_then_polish(f, starts=3, seed=2, polish=False)
    pol = strategies.polya_then_polish(f, starts=3, seed=2)
    assert plain.solver == "polya" and plain.feasible
    assert pol.feasible and pol.objective <= plain.objective
    assert pol.objective == pytest.approx(float(crest_factors(pol.signals["u"]).max()), rel=1e-9)


def test_refusals() -> None:
    with pytest.raises(InputError, match="starts"):
        strategies.best_polya_phases(_model(), 0)
