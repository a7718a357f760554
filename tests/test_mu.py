"""The complex structured singular value, crident.robust.mu.

Every bound is checked against an independent computation: numpy's singular values and eigenvalues for one
block, the closed form of a rank-one matrix, the published Skogestad & Postlethwaite values, the certificates'
own identities (the scaling reproduces the upper bound, the perturbation is in the structure with norm
1/lower and makes I - M Delta singular), and Slycot's AB13MD when it imports.
"""

from __future__ import annotations

import numpy as np
import pytest

from crident.errors import InputError
from crident.robust import BlockStructure, mu


def _crandn(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _random_structure(rng: np.random.Generator, k: int, max_n: int) -> list[list[int]]:
    """``k`` blocks (full square, full rectangular or repeated scalar) of total size at most ``max_n``."""
    while True:
        rows = []
        for _ in range(k):
            kind = rng.integers(3)
            if kind == 0:
                n = int(rng.integers(1, 3))
                rows.append([n, n])
            elif kind == 1:
                rows.append([int(rng.integers(1, 3)), int(rng.integers(1, 3))])
            else:
                rows.append([int(rng.integers(1, 3)), 0])
        S = BlockStructure(rows)
        if max(S.m_rows, S.m_cols) <= max_n:
            return rows


def _random_scaling(rng: np.random.Generator, S: BlockStructure, lines: int) -> tuple[np.ndarray, np.ndarray]:
    """A structured ``(D_L, D_R)`` per line (positive scalars on full blocks, any invertible matrix on a
    repeated scalar block), far from the identity."""
    DL = np.zeros((lines, S.m_rows, S.m_rows), complex)
    DR = np.zeros((lines, S.m_cols, S.m_cols), complex)
    for i, b in enumerate(S.blocks):
        if b.kind == "full":
            d = np.exp(rng.uniform(-2, 2, lines))
            DL[:, S.rows[i], S.rows[i]] = d[:, None, None] * np.eye(b.cols)
            DR[:, S.cols[i], S.cols[i]] = d[:, None, None] * np.eye(b.rows)
        else:
            A = np.eye(b.rows) + 0.7 * _crandn(rng, lines, b.rows, b.rows)
            DL[:, S.rows[i], S.rows[i]] = A
            DR[:, S.cols[i], S.cols[i]] = A
    return DL, DR


def _check_certificates(M: np.ndarray, S: BlockStructure, r) -> None:
    """The identities every result must satisfy, on all lines at once."""
    up, lo = np.asarray(r.upper), np.asarray(r.lower)
    smax = np.linalg.norm(M, 2, axis=(1, 2))
    assert np.all(lo <= up * (1 + 1e-9)), np.max(lo / up)
    assert np.all(up <= smax * (1 + 1e-9))
    if S.square:
        rho = np.max(np.abs(np.linalg.eigvals(M)), axis=1)
        assert np.all(rho <= lo * (1 + 1e-9) + 1e-300)
    # the scaling reproduces the upper bound and commutes with the structure
    scaled = r.D @ M @ np.linalg.inv(r.D_right)
    np.testing.assert_allclose(np.linalg.norm(scaled, 2, axis=(1, 2)), up, rtol=1e-10)
    for i, b in enumerate(S.blocks):
        mask = np.zeros((S.m_rows, S.m_rows), bool)
        mask[S.rows[i], S.rows[i]] = True
        off = np.abs(r.D[:, S.rows[i], :][:, :, ~mask[S.rows[i].start]])
        assert off.size == 0 or np.max(off) == 0.0
        if b.kind == "full":
            blk = r.D[:, S.rows[i], S.rows[i]]
            np.testing.assert_allclose(blk, blk[:, :1, :1] * np.eye(b.cols), atol=1e-12 * np.max(np.abs(blk)))
    # Delta: in the structure, norm 1/lower, I - M Delta singular
    Delta = r.Delta
    pattern = np.zeros((S.m_cols, S.m_rows), bool)
    for i, b in enumerate(S.blocks):
        pattern[S.cols[i], S.rows[i]] = True
        if b.kind == "repeated":
            blk = Delta[:, S.cols[i], S.rows[i]]
            np.testing.assert_allclose(blk, blk[:, :1, :1] * np.eye(b.rows), atol=1e-12 / np.min(lo))
    assert np.all(Delta[:, ~pattern] == 0)
    norms = np.linalg.norm(Delta, 2, axis=(1, 2))
    np.testing.assert_allclose(norms * lo, 1.0, rtol=1e-8)
    I = np.eye(S.m_rows)
    smin = np.linalg.svd(I - M @ Delta, compute_uv=False)[:, -1]
    assert np.all(smin <= 1e-8 * (1 + np.linalg.norm(M @ Delta, 2, axis=(1, 2)))), np.max(smin)


# ---------------------------------------------------------------------------------------- exact cases
def test_one_full_block_is_the_largest_singular_value():
    rng = np.random.default_rng(0)
    for shape in ((4, 4), (3, 5), (6, 2)):
        M = _crandn(rng, 10, *shape)
        r = mu(M, [[shape[1], shape[0]]])
        smax = np.linalg.norm(M, 2, axis=(1, 2))
        np.testing.assert_allclose(r.upper, smax, rtol=1e-12)
        np.testing.assert_allclose(r.lower, smax, rtol=1e-12)
        assert np.all(r.converged)


def test_one_repeated_scalar_block_is_the_spectral_radius():
    rng = np.random.default_rng(1)
    M = _crandn(rng, 20, 5, 5)
    r = mu(M, [[5, 0]])
    rho = np.max(np.abs(np.linalg.eigvals(M)), axis=1)
    np.testing.assert_allclose(r.upper, rho, rtol=1e-12)
    np.testing.assert_allclose(r.lower, rho, rtol=1e-12)
    assert np.all(r.converged)
    _check_certificates(M, BlockStructure([[5, 0]]), r)


def test_skogestad_postlethwaite_example_8_5():
    M = np.array([[2.0, 2.0], [-1.0, -1.0]])
    r = mu(M, [[1, 1], [1, 1]])
    assert r.upper == pytest.approx(3.0, rel=1e-12)
    assert r.lower == pytest.approx(3.0, rel=1e-12)
    assert np.linalg.norm(M, 2) == pytest.approx(np.sqrt(10.0), rel=1e-14)
    assert r.converged and isinstance(r.upper, float)


def test_rank_one_closed_forms():
    """mu(a b^H) = sum_i ||a_i|| ||b_i|| over full blocks, sum_i |b_i^H a_i| over repeated scalars."""
    rng = np.random.default_rng(2)
    full = BlockStructure([[1, 1], [2, 3], [1, 2], [2, 2]])
    a, b = _crandn(rng, 30, full.m_rows), _crandn(rng, 30, full.m_cols)
    M = a[:, :, None] * np.conj(b[:, None, :])
    exact = sum(np.linalg.norm(a[:, full.rows[i]], axis=1) * np.linalg.norm(b[:, full.cols[i]], axis=1)
                for i in range(len(full)))
    r = mu(M, full.array)
    np.testing.assert_allclose(r.lower, exact, rtol=1e-9)
    np.testing.assert_allclose(r.upper, exact, rtol=1e-8)
    rep = BlockStructure([[2, 0], [3, 0], [1, 1]])
    a, b = _crandn(rng, 30, rep.m_rows), _crandn(rng, 30, rep.m_cols)
    M = a[:, :, None] * np.conj(b[:, None, :])
    exact = sum(np.abs(np.sum(np.conj(b[:, rep.cols[i]]) * a[:, rep.rows[i]], axis=1)) for i in range(len(rep)))
    r = mu(M, rep.array)
    np.testing.assert_allclose(r.lower, exact, rtol=1e-9)
    assert np.all(r.upper >= exact * (1 - 1e-9))
    _check_certificates(M, rep, r)


def test_distillation_robust_performance_sweep():
    """S&P's distillation column with the inverse-based controller (Section 8.12, the Table 8.1 program):
    input uncertainty diag(delta_1, delta_2), w_I = (s + 0.2)/(0.5 s + 1), performance w_P = (s/2 + 0.05)/s,
    K = 0.7/s G^-1.  NP: max |w_P S| = 0.5; RS: mu = max |w_I T| = 0.524 (0.53 printed); RP peak 5.77."""
    w = np.logspace(-3, 3, 61)
    s = 1j * w
    G = np.array([[87.8, -86.4], [108.2, -109.6]])[None] / (75 * s + 1)[:, None, None]
    t, sens = 0.7 / (s + 0.7), s / (s + 0.7)
    wI, wP = (s + 0.2) / (0.5 * s + 1), (s / 2 + 0.05) / s
    N = np.zeros((61, 4, 4), complex)
    N[:, :2, :2] = -(wI * t)[:, None, None] * np.eye(2)
    N[:, :2, 2:] = (wI * t)[:, None, None] * np.linalg.inv(G)
    N[:, 2:, :2] = -(wP * sens)[:, None, None] * G
    N[:, 2:, 2:] = (wP * sens)[:, None, None] * np.eye(2)
    rp = mu(N, [[1, 1], [1, 1], [2, 2]])
    assert np.all(rp.converged)
    assert np.max(rp.gap) <= 1e-6  # three complex blocks: mu equals the upper bound
    assert np.max(rp.upper) == pytest.approx(5.77, abs=0.005)
    rs = mu(N[:, :2, :2], [[1, 1], [1, 1]])
    np.testing.assert_allclose(rs.upper, np.abs(wI * t), rtol=1e-10)
    assert np.max(rs.upper) == pytest.approx(0.53, abs=0.01)
    nominal = mu(N[:, 2:, 2:], [[2, 2]])
    assert np.max(nominal.upper) == pytest.approx(0.5, abs=1e-6)


# ---------------------------------------------------------------------------------------- properties
TIGHT = ([[1, 1], [1, 1]], [[1, 1], [1, 1], [1, 1]], [[2, 2], [1, 1], [3, 3]], [[2, 3], [3, 2]],
         [[2, 0], [2, 2]], [[1, 2], [2, 1], [2, 2]], [[3, 0], [1, 1]])


@pytest.mark.parametrize("blocks", TIGHT)
def test_bounds_meet_when_2s_plus_f_at_most_3(blocks):
    """mu equals its upper bound for 2 S + F <= 3 (S repeated scalars, F full blocks)."""
    rng = np.random.default_rng(abs(hash(str(blocks))) % 2**32)
    S = BlockStructure(blocks)
    M = _crandn(rng, 100 // len(TIGHT) + 1, S.m_rows, S.m_cols)
    r = mu(M, blocks, starts=6)
    assert np.max(r.gap) <= 1e-6, np.sort(r.gap)[-3:]
    assert np.all(r.upper_converged)


def test_bounds_and_certificates_on_1000_random_matrices():
    rng = np.random.default_rng(3)
    total = 0
    while total < 1000:
        blocks = _random_structure(rng, int(rng.integers(2, 8)), 10)
        S = BlockStructure(blocks)
        M = _crandn(rng, 125, S.m_rows, S.m_cols) * np.exp(rng.uniform(-3, 3))
        r = mu(M, blocks, starts=1, max_iter=100, tol=1e-9)
        _check_certificates(M, S, r)
        total += M.shape[0]


def test_bounds_are_invariant_under_structured_scalings():
    rng = np.random.default_rng(4)
    for blocks in ([[1, 1], [2, 0], [2, 2]], [[2, 3], [1, 1], [1, 2]], [[1, 1]] * 5):
        S = BlockStructure(blocks)
        M = _crandn(rng, 30, S.m_rows, S.m_cols)
        DL, DR = _random_scaling(rng, S, 30)
        M2 = DL @ M @ np.linalg.inv(DR)
        r1, r2 = mu(M, blocks), mu(M2, blocks)
        np.testing.assert_allclose(r2.upper, r1.upper, rtol=1e-8)
        np.testing.assert_allclose(r2.lower, r1.lower, rtol=1e-8)
        _check_certificates(M2, S, r2)


def test_lower_bound_is_a_valid_bound_from_every_start():
    """Every Delta of the structure of norm 1 gives rho(M Delta) <= mu <= upper: the lower bound's local
    search is compared with 200 random admissible perturbations per line."""
    rng = np.random.default_rng(5)
    S = BlockStructure([[1, 1], [2, 0], [2, 3], [1, 1]])
    M = _crandn(rng, 10, S.m_rows, S.m_cols)
    r = mu(M, S)
    Q = S.random_delta(rng, 200 * 10).reshape(10, 200, S.m_cols, S.m_rows)
    rho = np.max(np.abs(np.linalg.eigvals(M[:, None] @ Q)), axis=-1).max(axis=1)
    assert np.all(rho <= r.upper * (1 + 1e-9))
    assert np.all(r.lower >= rho * (1 - 1e-9))


def test_warm_start_reproduces_the_bound_in_fewer_steps():
    rng = np.random.default_rng(6)
    M = _crandn(rng, 20, 6, 6)
    blocks = [[1, 1], [2, 0], [3, 3]]
    cold = mu(M, blocks)
    warm = mu(M * (1 + 1e-3), blocks, warm=cold)
    np.testing.assert_allclose(warm.upper, cold.upper * (1 + 1e-3), rtol=1e-9)
    assert np.sum(warm.iterations) < np.sum(cold.iterations)


# ---------------------------------------------------------------------------------------- Slycot
def test_agrees_with_slycot_ab13md():
    slycot = pytest.importorskip("slycot")
    rng = np.random.default_rng(7)
    for _ in range(50):
        sizes = [int(v) for v in rng.integers(1, 4, rng.integers(2, 5))]
        n = sum(sizes)
        M = _crandn(rng, n, n)
        bound = slycot.ab13md(M, np.array(sizes), np.full(len(sizes), 2))[0]
        r = mu(M, [[k, k] for k in sizes])
        assert r.upper == pytest.approx(bound, rel=1e-4)


# ---------------------------------------------------------------------------------------- bad input
def test_bad_input_is_refused():
    M = np.eye(3)
    with pytest.raises(InputError, match="M has shape .* blocks"):
        mu(M, [[1, 1], [1, 1]])
    with pytest.raises(InputError, match="M \\(real part\\)"):
        mu(np.array([[np.nan, 0], [0, 1]]), [[1, 1], [1, 1]])
    with pytest.raises(InputError, match="M \\(imaginary part\\)"):
        mu(np.array([[complex(0.0, np.inf), 0], [0, 1]]), [[1, 1], [1, 1]])
    with pytest.raises(InputError, match="blocks row 1 .* negative"):
        mu(M, [[1, 1], [-2, 0]])
    with pytest.raises(InputError, match="blocks row 0 .* r >= 1"):
        mu(M, [[0, 3]])
    with pytest.raises(InputError, match="blocks must hold integers"):
        mu(M, [[1.5, 1], [1.5, 2]])
    with pytest.raises(InputError, match="blocks must have shape"):
        mu(M, [[1, 1, 1]])
    with pytest.raises(InputError, match="M must have shape"):
        mu(np.ones((2, 2, 2, 2)), [[2, 2]])
    with pytest.raises(InputError, match="tol"):
        mu(M, [[3, 3]], tol=-1.0)
    with pytest.raises(InputError, match="starts"):
        mu(M, [[3, 3]], starts=-1)


def test_a_bound_that_did_not_converge_is_reported_so():
    rng = np.random.default_rng(8)
    M = _crandn(rng, 5, 6, 6)
    r = mu(M, [[1, 1]] * 6, max_outer=1, max_iter=1)
    assert not np.any(r.upper_converged) and not np.any(r.converged)
    assert not np.any(r.lower_converged)
    full = mu(M, [[1, 1]] * 6)
    assert np.all(r.upper >= full.upper * (1 - 1e-12))  # still a valid upper bound, only not the least
    assert np.all(r.lower <= full.upper * (1 + 1e-9))
