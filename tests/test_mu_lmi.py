"""The LMI form of mu's upper bound through the solver registry (crident.robust.lmi).

The LMI bound is computed from sigma_max(M) by Dinkelbach's levels, independently of the fast bound, and
must agree with it; the scaling the convex solver returns must satisfy the LMI it certifies.
"""

from __future__ import annotations

import numpy as np
import pytest
from crident.solvers import backend

from crident import formulations as F
from crident.errors import InputError
from crident.robust import mu
from crident.robust.lmi import MuLMI, mu_lmi, real_embedding


def _distillation_rp(w: np.ndarray) -> np.ndarray:
    """S&P's distillation RP matrix N(jw) (inverse-based controller, input uncertainty), (lines, 4, 4)."""
    s = 1j * w
    G = np.array([[87.8, -86.4], [108.2, -109.6]])[None] / (75 * s + 1)[:, None, None]
    t, sens = 0.7 / (s + 0.7), s / (s + 0.7)
    wI, wP = (s + 0.2) / (0.5 * s + 1), (s / 2 + 0.05) / s
    N = np.zeros((w.size, 4, 4), complex)
    N[:, :2, :2] = -(wI * t)[:, None, None] * np.eye(2)
    N[:, :2, 2:] = (wI * t)[:, None, None] * np.linalg.inv(G)
    N[:, 2:, :2] = -(wP * sens)[:, None, None] * G
    N[:, 2:, 2:] = (wP * sens)[:, None, None] * np.eye(2)
    return N


def test_real_embedding_keeps_the_spectrum():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    H = A + A.conj().T
    np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(real_embedding(H))),
                               np.sort(np.repeat(np.linalg.eigvalsh(H), 2)), atol=1e-12)


@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
def test_lmi_bound_agrees_with_the_fast_bound_at_20_frequencies(solver):
    w = np.logspace(-2, 1, 20)
    N = _distillation_rp(w)
    blocks = [[1, 1], [1, 1], [2, 2]]
    fast = mu(N, blocks)
    lmi = mu_lmi(N, blocks, solver=solver)
    assert np.all(lmi.converged)
    np.testing.assert_allclose(lmi.upper, fast.upper, rtol=1e-6)
    # the solver's scaling satisfies the LMI M^H X_L M - beta^2 X_R <= 0 at its own bound
    for k in range(w.size):
        XL, XR = lmi.D[k].conj().T @ lmi.D[k], lmi.D_right[k].conj().T @ lmi.D_right[k]
        lhs = N[k].conj().T @ XL @ N[k] - lmi.upper[k] ** 2 * XR
        assert np.max(np.linalg.eigvalsh(lhs)) <= 1e-9 * np.linalg.norm(XR, 2) * lmi.upper[k] ** 2


@pytest.mark.parametrize("solver", ["clarabel", "cvxpy"])
def test_lmi_with_repeated_scalar_and_rectangular_blocks(solver):
    rng = np.random.default_rng(1)
    blocks = [[2, 0], [1, 2], [2, 1]]
    M = rng.standard_normal((3, 5, 5)) + 1j * rng.standard_normal((3, 5, 5))
    fast = mu(M, blocks)
    lmi = mu_lmi(M, blocks, solver=solver)
    np.testing.assert_allclose(lmi.upper, fast.upper, rtol=1e-6)
    # the repeated block's D-scale is a full Hermitian matrix
    assert np.max(np.abs(lmi.D_right[:, 0, 1])) > 1e-6


def test_the_model_is_conic_and_refused_by_smooth_backends():
    f = F.Formulation(objective=MuLMI(np.eye(2), [[1, 1], [1, 1]], t=2.0))
    ok, why = backend("ipopt").accepts(f)
    assert not ok and "smooth" in why
    assert backend("clarabel").accepts(f)[0]


def test_lmi_bad_input():
    with pytest.raises(InputError, match="M has shape"):
        mu_lmi(np.eye(3), [[1, 1], [1, 1]])
    with pytest.raises(InputError, match="t must be"):
        MuLMI(np.eye(2), [[2, 2]], t=-1.0)
    with pytest.raises(InputError, match="max_levels"):
        mu_lmi(np.eye(2), [[2, 2]], max_levels=0)
