"""Exports of infeasible designs are recomputed: ``Formulation.recompute`` drops every lifted variable,
recomputes the lifted samples from their definitions and evaluates, so the exported signals are always
the plant's response to the exported ``u`` (checked against ``LinearPlant.periodic_steady_state``, an
independent FFT computation), while the solver's own residuals are kept beside."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import model0

from crident.reproduce import table2


@pytest.fixture(scope="module")
def case3():  # noqa: ANN201
    f = table2.formulation("case3")
    assert f.lift and f.lifted(), "Table 2 case 3 is a lifted model"
    return f


def _inconsistent(f, seed: int = 5):  # noqa: ANN001, ANN202
    values = f.initial_point(np.random.default_rng(seed))
    bad = dict(values)
    lifted_y = [k for k in f.lifted() if k.endswith("y_samples")]
    assert lifted_y
    for k in lifted_y:  # an infeasible solver iterate: lifted y samples off their definition
        bad[k] = np.asarray(values[k]) + 0.8
    return values, bad, lifted_y


def test_recompute_exports_the_plant_response_to_the_exported_u(case3) -> None:  # noqa: ANN001
    f = case3
    _values, bad, lifted_y = _inconsistent(f)
    raw = f.evaluate(bad)
    # the raw values break the defining equality by exactly the perturbation
    defn = [k for k in raw.residuals if k.endswith("y_samples_definition")]
    assert defn and raw.residuals[defn[0]] == pytest.approx(0.8, abs=1e-9)
    assert not raw.feasible(1e-3)
    ev = f.recompute(bad)
    u = ev.signals["u"]
    y_ref = model0().periodic_steady_state(u, table2.T)
    np.testing.assert_allclose(ev.signals["y"], y_ref, rtol=0, atol=1e-9)
    assert float(np.max(np.abs(raw.signals["y"] - y_ref))) == pytest.approx(0.8, abs=1e-9)
    np.testing.assert_array_equal(ev.signals["u"], raw.signals["u"])  # u (the phases) is kept as given
    # the recomputed point satisfies the definitions; the solver's residuals are reported beside
    assert ev.residuals[defn[0]] < 1e-9
    assert ev.solver_residuals is not None and ev.solver_residuals[defn[0]] == pytest.approx(0.8, abs=1e-9)
    assert ev.solver_max_residual >= 0.8 - 1e-9
    for k in lifted_y:
        assert not np.allclose(ev.values[k], bad[k])


def test_recompute_of_consistent_values_changes_nothing(case3) -> None:  # noqa: ANN001
    f = case3
    values, _bad, _ = _inconsistent(f)
    a, b = f.evaluate(values), f.recompute(values)
    for s in a.signals:
        np.testing.assert_allclose(b.signals[s], a.signals[s], rtol=0, atol=1e-12)
    assert b.objective == pytest.approx(a.objective, rel=1e-12)
    assert b.residuals.keys() == a.residuals.keys() == b.solver_residuals.keys()
