"""The control-relevant fit on zippered periodic data (thesis (3.2), (3.21)-(3.22), (3.55)-(3.59)), end to end:
a zippered layout of :mod:`crident.signals.layouts`, a known MFD plant run over whole periods, the ETFE of
:mod:`crident.frequency` on the layout, and :func:`crident.estimation.crpe_fit` with the mask ``T_m`` the ETFE
defines.  Noise-free, so the ETFE is the true response on the designed lines and the fits recover the plant."""

from __future__ import annotations

import numpy as np
import pytest
from crident.plants import MFD

from crident.control.mpc import MPC
from crident.errors import InputError
from crident.estimation import crpe_fit
from crident.frequency import etfe
from crident.signals import layouts, synthesize

T, NS, NS_LINES = 2.0, 64, 8
A1 = np.array([[[-0.5, 0.1], [0.05, -0.4]]])  # full A, poles 0.35 .. 0.55: the transient is gone in one period
B1 = np.array([[[1.0, -0.5], [0.3, 0.8]]])


def _zippered_experiment() -> tuple[MFD, object, object]:
    plant = MFD(A1, B1, 1, T)
    lay = layouts.zippered(2, NS, T, NS_LINES, hf=0.0, lf=0.0)
    u = np.tile(synthesize(lay, "schroeder"), (3, 1))
    F = etfe(u, plant.simulate(u), NS, T, skip=1, layout=lay)
    return plant, lay, F


def test_zippered_etfe_is_the_true_response_on_the_designed_lines_only() -> None:
    plant, lay, F = _zippered_experiment()
    mask = lay.amplitude_matrix() > 0  # (lines, m): one input per line, input 1 on the odd harmonics
    assert F.indices.tolist() == lay.indices.tolist() == list(range(1, 2 * NS_LINES + 1))
    np.testing.assert_array_equal(mask[:, 0], F.indices % 2 == 1)
    np.testing.assert_array_equal(F.defined.all(axis=1), mask)
    np.testing.assert_array_equal(F.defined.any(axis=1), mask)
    truth = plant.line_response(F.indices, NS, T)
    on = np.broadcast_to(mask[:, None, :], truth.shape)
    assert np.max(np.abs(F.response[on] - truth[on])) < 1e-12 * np.abs(truth).max()
    assert np.all(np.isnan(F.response[~on]))


@pytest.mark.parametrize("weighted", [False, True])
def test_masked_fit_of_the_zippered_etfe_recovers_the_plant(weighted: bool) -> None:
    """Unweighted, and with the MPC's control-relevant weights and a post-weight of one column per setpoint step
    (``m x p``, as in Chapter 3): on each line ``T_m`` keeps the excited column only."""
    plant, lay, F = _zippered_experiment()
    kw = {}
    if weighted:
        z = np.exp(2j * np.pi * F.indices / NS)
        kw = {"controller": lambda m: MPC(m, T, PH=10, MH=2, Ywt=[1, 1], Uwt=[1.0, 2.0]).as_linear_controller(),
              "spectrum": np.eye(2)[None] / (1.0 - 1.0 / z)[:, None, None], "Wy": [1.0, 1.0]}
    r = crpe_fit(F, 1, 1, 1, **kw)
    assert r.ok and r.status == "converged", r.status
    np.testing.assert_allclose(r.model.theta, plant.theta, rtol=0, atol=1e-8)
    assert r.output_error < 1e-8
    # the same fit with the mask given explicitly from the layout is the same model
    r2 = crpe_fit(F, 1, 1, 1, excited=lay.amplitude_matrix() > 0, **kw)
    np.testing.assert_allclose(r2.model.theta, r.model.theta, rtol=0, atol=1e-12)


def test_without_the_mask_the_zippered_etfe_is_refused() -> None:
    """Every (line, input) pair marked excited would read the undefined (NaN) elements: refused, named."""
    _, _, F = _zippered_experiment()
    with pytest.raises(InputError, match="G must be finite on every excited"):
        crpe_fit(F, 1, 1, 1, excited=np.ones((F.indices.size, 2), dtype=bool))
