"""Time-domain stages and objective rows of the reduced space: what follows the line-form signals.

:class:`~crident.solvers.reduced.ReducedSpace` synthesises every signal in line form by one inverse FFT of
the phases.  The blocks here read those samples and publish further signals that have no per-line form:
the response from rest of a linear model (:class:`~crident.formulations.FromRest`,
:class:`~crident.formulations.LoopFromRest`), the two periods from rest of a NARX / ARX model
(:class:`~crident.formulations.NARXPredictor` with ``transient="leading-cycle"``) and their second-period
moves (:class:`~crident.formulations.LeadingCycleMoves`), and the periodic steady state of an ARX model
(:class:`~crident.formulations.ARXPredictor`, ``transient="periodic"``: one complex solve per DFT bin).
Each stage gives its samples (``forward``), the transposed Jacobian applied to weights on what it
publishes (``adjoint``, batched over leading axes) and, where the stage is linear or the recursion's tangent
is cheap, forward-mode derivatives (:class:`~crident.solvers.reduced.Dual` samples).

The NARX recursion (polynomial terms of degree at most 2) runs once forward, sample by sample, keeping the
output lags of every step; its adjoint is one reverse pass over the same steps (``O(N)`` per output, with the
per-step Jacobians of the forward pass), vectorised over any number of weight vectors, so a whole block of
rows' Jacobian costs one pass.

:class:`WeylRows` are the rows of a :class:`~crident.formulations.WeylDiscrepancy` objective: every Weyl
cosine and sine sum (and their negatives where the block bounds them), their weighted adjoint and their
Jacobian in the points, normalised by the number of points (the mean sums, in ``[-1, 1]``).

A block is covered when :func:`stage_for` returns a stage for it; the blocks are recognised by class here
because each stage is an exact derivative rule for that block's documented equations (the tests compare
every stage with the CasADi graph of the block).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from crident.formulations.predictors import NARXPredictor
from crident.formulations.weyl import FromRest, LeadingCycleMoves, LoopFromRest, WeylDiscrepancy

from crident.errors import InputError

__all__ = ["ARXPeriodicStage", "FromRestStage", "LeadingMovesStage", "NARXStage", "Stage", "WeylRows",
           "stage_for"]


def _is_dual(x: Any) -> bool:
    from crident.solvers.reduced import Dual

    return isinstance(x, Dual)


def _lin(f: Any, x: Any) -> Any:
    from crident.solvers.reduced import lin

    return lin(f, x)


class Stage:
    """One covered block after the line-form signals.

    Attributes
    ----------
    block : Block
        The block.
    reads : tuple of str
        Signals it reads (line-form or published by an earlier stage).
    publishes : dict of str to int
        Published signals and their channel counts (rows: ``Ns``, or ``2 Ns`` for a NARX run's full record).
    second_order : bool
        True when :meth:`adjoint` takes :class:`~crident.solvers.reduced.Dual` weights and samples (exact
        Hessian-vector products through the stage).
    """

    block: Any
    reads: tuple[str, ...] = ()
    publishes: dict[str, int]
    second_order = True

    def forward(self, xs: dict[str, Any]) -> tuple[dict[str, Any], Any]:
        """The published samples from ``xs`` (arrays or duals) and a state for :meth:`adjoint`."""
        raise NotImplementedError

    def adjoint(self, xs: dict[str, Any], state: Any, grads: dict[str, Any]) -> dict[str, Any]:
        """Weights on the read signals from weights ``grads`` on the published ones (leading batch axes allowed;
        a missing published signal weighs zero)."""
        raise NotImplementedError


def _zeros_like_batch(grads: dict[str, Any], rows: int, cols: int) -> np.ndarray:
    lead: tuple[int, ...] = ()
    for g in grads.values():
        if g is not None:
            lead = tuple(np.shape(g.v if _is_dual(g) else g)[:-2])
            break
    return np.zeros((*lead, rows, cols))


# ------------------------------------------------------------------------------------------ FromRest
class FromRestStage(Stage):
    """:class:`~crident.formulations.FromRest` / :class:`~crident.formulations.LoopFromRest`: the folded
    impulse response ``y_f = sum_j M_j u_j`` (``Ns + 1`` rows: the sample before the last cycle, then the last
    cycle), a constant linear map of the input's samples; ``y``, ``dy`` (and the loop's ``u``, ``du``) are rows
    and differences of it."""

    def __init__(self, block: FromRest, Ns: int, T: float, m: int) -> None:
        self.block = block
        self.M = np.asarray(block.matrices(Ns, T), dtype=float)  # (q, m, Ns + 1, Ns)
        q, mm = self.M.shape[:2]
        if mm != m:
            raise InputError(f"block {block.name!r}: the model takes {mm} inputs, signal {block.input!r} has {m}")
        self.Ns = Ns
        self.reads = (block.input,)
        self.q = q
        if isinstance(block, LoopFromRest):
            p = int(block.outputs)
            groups = [(block.name, block.moves, list(range(p))), (block.control, block.control_moves,
                                                                  list(range(p, q)))]
            self.unlifted = (block.unlifted, list(range(p)))
        else:
            groups = [(block.name, block.moves, list(range(q)))]
            self.unlifted = (block.unlifted, list(range(q)))
        self.groups = groups
        pub: dict[str, int] = {}
        for sig, mv, cols in groups:
            pub[sig] = len(cols)
            if mv is not None:
                pub[mv] = len(cols)
        if self.unlifted[0] is not None:
            pub[self.unlifted[0]] = len(self.unlifted[1])
        self.publishes = pub
        # one matrix: yf[r, c] = sum_ij A[(r, c), (i, j)] u[i, j] (row-major flattening), a BLAS product
        self._A = np.ascontiguousarray(self.M.transpose(2, 0, 3, 1).reshape((Ns + 1) * q, Ns * m))

    def _apply(self, u: np.ndarray) -> np.ndarray:
        lead = u.shape[:-2]
        return (u.reshape(*lead, -1) @ self._A.T).reshape(*lead, self.Ns + 1, self.q)

    def _apply_t(self, g: np.ndarray) -> np.ndarray:
        lead = g.shape[:-2]
        return (g.reshape(*lead, -1) @ self._A).reshape(*lead, self.Ns, -1)

    def forward(self, xs: dict[str, Any]) -> tuple[dict[str, Any], Any]:
        u = xs[self.block.input]
        yf = _lin(self._apply, u)
        out: dict[str, Any] = {}
        for sig, mv, cols in self.groups:
            x = yf[..., :, cols]
            cur = x[..., 1:, :]
            out[sig] = cur
            if mv is not None:
                out[mv] = cur - x[..., :-1, :]
        if self.unlifted[0] is not None:
            out[self.unlifted[0]] = yf[..., 1:, :][..., :, self.unlifted[1]]
        return out, None

    def adjoint(self, xs: dict[str, Any], state: Any, grads: dict[str, Any]) -> dict[str, Any]:
        Gf = None

        def add(G: Any, rows: slice, cols: list[int], sign: float = 1.0) -> None:
            nonlocal Gf

            def place(a: np.ndarray) -> np.ndarray:
                out = np.zeros((*a.shape[:-2], self.Ns + 1, self.q))
                out[..., rows, cols] = sign * a
                return out

            P = _lin(place, G)
            Gf = P if Gf is None else Gf + P

        for sig, mv, cols in self.groups:
            if grads.get(sig) is not None:
                add(grads[sig], slice(1, None), cols)
            if mv is not None and grads.get(mv) is not None:
                add(grads[mv], slice(1, None), cols)
                add(grads[mv], slice(0, -1), cols, -1.0)
        if self.unlifted[0] is not None and grads.get(self.unlifted[0]) is not None:
            add(grads[self.unlifted[0]], slice(1, None), self.unlifted[1])
        if Gf is None:
            return {}
        return {self.block.input: _lin(self._apply_t, Gf)}


# ------------------------------------------------------------------------------------------ NARX
class NARXStage(Stage):
    """:class:`~crident.formulations.NARXPredictor` with ``transient="leading-cycle"``: two periods of the input
    from a zero past, the recursion ``y(k) = r(k) + B(k) z(k) + z(k)' Q z(k)`` in the output lags ``z(k)``
    (``r``: the constant and the input-only terms; ``B``: the output lags' coefficients, input-dependent through
    the cross products; ``Q``: the output-output products), run sample by sample; publishes the second period
    and the whole run as ``<name>.y`` (``2 Ns`` rows, what :class:`LeadingMovesStage` reads)."""

    second_order = False

    def __init__(self, block: NARXPredictor, Ns: int) -> None:
        if block.transient != "leading-cycle":
            raise InputError(f"the reduced space does not cover block {block.name!r} ({type(block).__name__}, "
                             f"transient={block.transient!r}): a NARX model's periodic orbit has no closed form; "
                             "it covers transient='leading-cycle' (and an ARX model's periodic steady state)")
        self.block = block
        self.Ns = Ns
        self.n = 2 * Ns
        p, m = block.model.shape
        self.p, self.m = p, m
        self.reads = (block.input,)
        self.full = f"{block.name}.y"
        self.publishes = {block.name: p, self.full: p}
        yf: dict[tuple[int, int], int] = {}
        uf: dict[tuple[int, int], int] = {}
        const = np.zeros(p)
        u_terms: list[tuple[int, ...]] = []
        u_theta: list[np.ndarray] = []
        ylin = np.zeros((p, 0))
        ylin_l: list[tuple[int, np.ndarray]] = []
        yu: list[tuple[int, int, np.ndarray]] = []
        yy: list[tuple[int, int, np.ndarray]] = []
        for term, th in zip(block.union_terms, block.Theta, strict=True):
            th = np.asarray(th, dtype=float)
            ys = [(c, lag) for s, c, lag in term if s == "y"]
            us = [(c, lag) for s, c, lag in term if s != "y"]
            if len(term) > 2:
                raise InputError(f"the reduced space does not cover block {block.name!r} ({type(block).__name__}): "
                                 f"a term of degree {len(term)} (it takes degree <= 2)")
            for c, lag in ys:
                if lag < 1:
                    raise InputError(f"block {block.name!r}: an output factor of lag {lag} (needs >= 1)")
                yf.setdefault((c, lag), len(yf))
            for c, lag in us:
                if lag < 0:
                    raise InputError(f"block {block.name!r}: an input factor of lag {lag} (needs >= 0)")
                uf.setdefault((c, lag), len(uf))
            if not term:
                const += th
            elif not ys:
                u_terms.append(tuple(uf[f] for f in us))
                u_theta.append(th)
            elif len(ys) == 1 and not us:
                ylin_l.append((yf[ys[0]], th))
            elif len(ys) == 1:
                yu.append((yf[ys[0]], uf[us[0]], th))
            else:
                yy.append((yf[ys[0]], yf[ys[1]], th))
        d, nu = len(yf), len(uf)
        self.yfac = np.array(list(yf), dtype=int).reshape(-1, 2)
        self.ufac = np.array(list(uf), dtype=int).reshape(-1, 2)
        self.d, self.nu = d, nu
        self.Lmax = int(self.yfac[:, 1].max()) if d else 0
        self.const = const
        ylin = np.zeros((p, d))
        for f, th in ylin_l:
            ylin[:, f] += th
        self.ylin = ylin
        # u-only terms: index pairs (-1: no second factor) and parameters
        self.ut_a = np.array([t[0] for t in u_terms], dtype=int)
        self.ut_b = np.array([t[1] if len(t) > 1 else -1 for t in u_terms], dtype=int)
        self.ut_th = np.array(u_theta, dtype=float).reshape(-1, p)
        self.yu_f = np.array([t[0] for t in yu], dtype=int)
        self.yu_g = np.array([t[1] for t in yu], dtype=int)
        self.yu_th = np.array([t[2] for t in yu], dtype=float).reshape(-1, p)
        Q = np.zeros((p, d, d))
        for a, b, th in yy:
            Q[:, a, b] += 0.5 * th
            Q[:, b, a] += 0.5 * th
        self.Q = Q
        self._rows = self.Lmax - self.yfac[:, 1] if d else np.zeros(0, int)
        self._chs = self.yfac[:, 0] if d else np.zeros(0, int)

    # the input factors of the two-period run, from rest
    def _ufactors(self, u: np.ndarray) -> np.ndarray:
        ue = np.concatenate([u, u], axis=-2)
        n = self.n
        U = np.zeros((*ue.shape[:-2], n, self.nu))
        for g, (c, lag) in enumerate(self.ufac):
            U[..., lag:, g] = ue[..., : n - lag, c]
        return U

    def _coefficients(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``r`` ``(n, p)`` and ``B`` ``(n, p, d)`` from the input factors ``U`` ``(n, nu)``."""
        n, p = self.n, self.p
        r = np.broadcast_to(self.const, (n, p)).copy()
        if self.ut_a.size:
            vals = U[:, self.ut_a] * np.where(self.ut_b >= 0, U[:, np.maximum(self.ut_b, 0)], 1.0)
            r += vals @ self.ut_th
        B = np.broadcast_to(self.ylin, (n, p, self.d)).copy()
        if self.yu_f.size:
            contrib = U[:, self.yu_g][:, None, :] * self.yu_th.T[None, :, :]  # (n, p, terms)
            E = np.zeros((self.yu_f.size, self.d))
            E[np.arange(self.yu_f.size), self.yu_f] = 1.0
            B += contrib @ E
        return r, B

    def _run(self, r: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The recursion: outputs ``(n, p)`` and the output lags ``Z`` ``(n, d)`` of every step."""
        n, p, d, L = self.n, self.p, self.d, self.Lmax
        yh = np.zeros((L + n, p))
        Z = np.zeros((n, d))
        rows, chs, Q = self._rows, self._chs, self.Q
        quad = bool(np.any(Q))
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(n):
                z = yh[k + rows, chs]
                Z[k] = z
                Bk = B[k] + Q @ z if quad else B[k]
                yh[L + k] = r[k] + Bk @ z
        return yh[L:], Z

    def _jacobians(self, U: np.ndarray, B: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per step ``dy(k)/dz(k)`` ``(n, p, d)`` and ``dy(k)/dU(k)`` ``(n, p, nu)``."""
        J = B + 2.0 * np.einsum("ifg,kg->kif", self.Q, Z)
        Ju = np.zeros((self.n, self.p, self.nu))
        for t, (a, b) in enumerate(zip(self.ut_a, self.ut_b, strict=True)):
            th = self.ut_th[t]
            if b < 0:
                Ju[:, :, a] += th[None, :]
            else:
                Ju[:, :, a] += th[None, :] * U[:, b:b + 1]
                Ju[:, :, b] += th[None, :] * U[:, a:a + 1]
        for t, (f, g) in enumerate(zip(self.yu_f, self.yu_g, strict=True)):
            Ju[:, :, g] += self.yu_th[t][None, :] * Z[:, f:f + 1]
        return J, Ju

    def forward(self, xs: dict[str, Any]) -> tuple[dict[str, Any], Any]:
        u = xs[self.block.input]
        dual = _is_dual(u)
        uv = u.v if dual else u
        U = self._ufactors(uv)
        r, B = self._coefficients(U)
        y, Z = self._run(r, B)
        J, Ju = self._jacobians(U, B, Z)
        state = (J, Ju)
        if dual:  # the tangent: dy(k) = J(k) dz(k) + Ju(k) dU(k), the same recursion, linear
            from crident.solvers.reduced import Dual

            dU = self._ufactors(u.d)
            base = np.einsum("kig,kg->ki", Ju, dU)
            n, L = self.n, self.Lmax
            dyh = np.zeros((L + n, self.p))
            for k in range(n):
                dyh[L + k] = base[k] + J[k] @ dyh[k + self._rows, self._chs]
            dy = dyh[L:]
            yd = Dual(y, dy)
            return {self.block.name: yd[self.Ns:], self.full: yd}, state
        return {self.block.name: y[self.Ns:], self.full: y}, state

    def adjoint(self, xs: dict[str, Any], state: Any, grads: dict[str, Any]) -> dict[str, Any]:
        J, Ju = state
        G2, Gf = grads.get(self.block.name), grads.get(self.full)
        if G2 is None and Gf is None:
            return {}
        if _is_dual(G2) or _is_dual(Gf):
            raise InputError(f"block {self.block.name!r} ({type(self.block).__name__}): the reduced space gives no "
                             "exact Hessian products through a NARX recursion")
        ref = G2 if G2 is not None else Gf
        lead = ref.shape[:-2]
        nb = int(np.prod(lead, dtype=int))
        n, L, p, Ns = self.n, self.Lmax, self.p, self.Ns

        def steps_first(G: np.ndarray) -> np.ndarray:  # (*lead, k, p) -> (k, p, batch)
            return np.asarray(G, dtype=float).reshape(nb, G.shape[-2], p).transpose(1, 2, 0)

        # the batch on the last axis: every step's slice is contiguous, the loop's work one small matrix product
        lam = np.zeros((L + n, p, nb))
        if Gf is not None:
            lam[L:] += steps_first(Gf)
        if G2 is not None:
            lam[L + Ns:] += steps_first(G2)
        rows, chs = self._rows, self._chs
        if self.d:
            JT = np.ascontiguousarray(J.transpose(0, 2, 1))  # (n, d, p)
            for k in range(n - 1, -1, -1):
                lam[k + rows, chs] += JT[k] @ lam[L + k]  # (d, batch)
        Ub = np.matmul(Ju.transpose(0, 2, 1), lam[L:])  # (n, nu, batch)
        ue = np.zeros((n, self.m, nb))
        for g, (c, lag) in enumerate(self.ufac):
            ue[: n - lag, c] += Ub[lag:, g]
        out = (ue[:Ns] + ue[Ns:]).transpose(2, 0, 1).reshape(*lead, Ns, self.m)
        return {self.block.input: np.ascontiguousarray(out)}


class LeadingMovesStage(Stage):
    """:class:`~crident.formulations.LeadingCycleMoves`: ``dy(k) = y(k) - y(k-1)`` over the second period of a
    leading-cycle NARX run (its ``<predictor>.y``)."""

    def __init__(self, block: LeadingCycleMoves, Ns: int, p: int) -> None:
        self.block = block
        self.Ns = Ns
        self.src = f"{block.predictor}.y"
        self.reads = (self.src,)
        self.publishes = {block.name: p}

    def forward(self, xs: dict[str, Any]) -> tuple[dict[str, Any], Any]:
        y = xs[self.src]
        Ns = self.Ns
        return {self.block.name: y[..., Ns:, :] - y[..., Ns - 1: 2 * Ns - 1, :]}, None

    def adjoint(self, xs: dict[str, Any], state: Any, grads: dict[str, Any]) -> dict[str, Any]:
        G = grads.get(self.block.name)
        if G is None:
            return {}
        Ns = self.Ns

        def place(a: np.ndarray) -> np.ndarray:
            out = np.zeros((*a.shape[:-2], 2 * Ns, a.shape[-1]))
            out[..., Ns:, :] += a
            out[..., Ns - 1: 2 * Ns - 1, :] -= a
            return out

        return {self.src: _lin(place, G)}


class ARXPeriodicStage(Stage):
    """:class:`~crident.formulations.ARXPredictor` / a linear :class:`~crident.formulations.NARXPredictor` with
    ``transient="periodic"``: the periodic steady state of ``y(k) = c + sum a y(k-l) + sum b u(k-l)``, on every
    DFT bin ``(I - A(z)) Y = B(z) U`` (the constant on bin 0): one real FFT and its inverse (exact, linear)."""

    def __init__(self, block: NARXPredictor, Ns: int) -> None:
        self.block = block
        p, m = block.model.shape
        self.reads = (block.input,)
        self.publishes = {block.name: p}
        z = np.exp(-2j * np.pi * np.arange(Ns // 2 + 1) / Ns)  # one sample of delay on each bin
        A = np.zeros((Ns // 2 + 1, p, p), dtype=complex)
        Bz = np.zeros((Ns // 2 + 1, p, m), dtype=complex)
        c = np.zeros(p)
        for term, th in zip(block.union_terms, block.Theta, strict=True):
            if not term:
                c += th
                continue
            (s, ch, lag), = term
            if s == "y":
                A[:, :, ch] += np.outer(z ** lag, th)
            else:
                Bz[:, :, ch] += np.outer(z ** lag, th)
        Mk = np.eye(p)[None] - A
        if np.any(np.abs(np.linalg.det(Mk)) < 1e-12):
            raise InputError(f"block {block.name!r}: the ARX model has a pole on a DFT bin of the period Ns={Ns} (no "
                             "periodic steady state)")
        self.H = np.linalg.solve(Mk, Bz)  # (bins, p, m)
        self.dc = np.linalg.solve(Mk[0], c) if np.any(c) else np.zeros(p)
        self.Ns = Ns

    def _apply(self, u: np.ndarray) -> np.ndarray:
        U = np.fft.rfft(u, axis=-2)
        return np.fft.irfft(np.einsum("kij,...kj->...ki", self.H, U), n=self.Ns, axis=-2)

    def _apply_t(self, g: np.ndarray) -> np.ndarray:
        # y = (1/Ns) F^H diag(H) F u with the full DFT F, a real map: its transpose is its adjoint,
        # (1/Ns) F^H diag(H^H) F, the same synthesis with the conjugate transposed bin responses
        G = np.fft.rfft(g, axis=-2)
        return np.fft.irfft(np.einsum("kij,...ki->...kj", np.conj(self.H), G), n=self.Ns, axis=-2)

    def forward(self, xs: dict[str, Any]) -> tuple[dict[str, Any], Any]:
        u = xs[self.block.input]
        y = _lin(self._apply, u)
        return {self.block.name: y + self.dc}, None

    def adjoint(self, xs: dict[str, Any], state: Any, grads: dict[str, Any]) -> dict[str, Any]:
        G = grads.get(self.block.name)
        if G is None:
            return {}
        return {self.block.input: _lin(self._apply_t, G)}


# ------------------------------------------------------------------------------------------ registry
def stage_for(block: Any, Ns: int, T: float, widths: dict[str, int]) -> Stage | None:
    """The stage of a covered time-domain block, or ``None`` when the block is not one of them."""
    if isinstance(block, FromRest):  # LoopFromRest too
        if block.input not in widths:
            return None
        return FromRestStage(block, Ns, float(block.T if block.T is not None else T), widths[block.input])
    if isinstance(block, NARXPredictor):
        if block.transient == "periodic" and block.model.linear:
            return ARXPeriodicStage(block, Ns)
        return NARXStage(block, Ns)
    if isinstance(block, LeadingCycleMoves):
        p = widths.get(block.predictor)
        if p is None or f"{block.predictor}.y" not in widths:
            raise InputError(f"block {block.name!r} (LeadingCycleMoves) reads {block.predictor!r}, which is not a "
                             "leading-cycle NARX/ARX predictor of the reduced space")
        return LeadingMovesStage(block, Ns, p)
    return None


# ------------------------------------------------------------------------------------------ Weyl rows
class WeylRows:
    """The constraint rows of a :class:`~crident.formulations.WeylDiscrepancy` objective, ``S(l) <= t``, as
    functions of its points ``y`` ``(N, p)``, divided by ``N`` (the mean sums): rows ``[S_cos, S_sin]``, then
    ``-S_cos`` (``two_sided``) and ``-S_sin`` (``two_sided`` or ``half``).

    Attributes
    ----------
    signal : str
    scale : float
        The block's rows are ``scale`` times these (``N``, or 1 for ``mean=True``).
    eps : float
        The block's ``eps`` in these units.
    n_rows : int
    """

    def __init__(self, block: WeylDiscrepancy, N: int, p: int) -> None:
        self.block = block
        self.signal = block.signal
        C = np.broadcast_to(np.asarray(block.box, dtype=float).reshape(-1), (p,)) if np.size(block.box) in (1, p) \
            else None
        if C is None:
            raise InputError(f"block {block.name!r}: box has {np.size(block.box)} values for {p} channels")
        W = block.vectors(p).astype(float)
        self.K = np.pi * W.T / C[:, None]  # (p, nW)
        self.offset = np.pi * W.sum(axis=1)
        self.nW = W.shape[0]
        self.N = N
        self.scale = 1.0 if block.mean else float(N)
        self.eps = float(block.eps) / self.scale
        self.cos_lower = bool(block.two_sided)
        self.sin_lower = bool(block.two_sided or block.half)
        self.n_rows = self.nW * (2 + int(self.cos_lower) + int(self.sin_lower))

    def _angles(self, y: Any) -> Any:
        return _lin(lambda a: a @ self.K, y) + self.offset

    def _trig(self, y: Any) -> tuple[Any, Any]:
        """``cos`` and ``sin`` of the angles at the points ``y``; for plain arrays those of the last points are
        kept (the rows and their adjoint at one point share them: half the trigonometric work)."""
        from crident.solvers.reduced import _cos, _sin

        if _is_dual(y):
            th = self._angles(y)
            return _cos(th), _sin(th)
        y = np.asarray(y, dtype=float)
        key = (y.shape, y.tobytes())
        memo = getattr(self, "_trig_cache", None)
        if memo is not None and memo[0] == key:
            return memo[1], memo[2]
        th = self._angles(y)
        c, s = np.cos(th), np.sin(th)
        self._trig_cache = (key, c, s)
        return c, s

    def values(self, y: Any) -> Any:
        """The rows (mean sums), ``(n_rows,)`` (array or dual)."""
        cos_, sin_ = self._trig(y)
        k = 1.0 / self.N
        c = _lin(lambda a: a.sum(axis=-2), cos_) * k
        s = _lin(lambda a: a.sum(axis=-2), sin_) * k
        parts = [c, s] + ([c * -1.0] if self.cos_lower else []) + ([s * -1.0] if self.sin_lower else [])
        if any(_is_dual(q) for q in parts):
            from crident.solvers.reduced import Dual

            return Dual(np.concatenate([q.v for q in parts], axis=-1), np.concatenate([q.d for q in parts], axis=-1))
        return np.concatenate(parts, axis=-1)

    def _split(self, w: Any) -> tuple[Any, Any]:
        nW = self.nW

        def part(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            wc, ws = a[..., :nW].copy(), a[..., nW:2 * nW].copy()
            o = 2 * nW
            if self.cos_lower:
                wc -= a[..., o:o + nW]
                o += nW
            if self.sin_lower:
                ws -= a[..., o:o + nW]
            return wc, ws

        if _is_dual(w):
            from crident.solvers.reduced import Dual

            (cv, sv), (cd, sd) = part(w.v), part(w.d)
            return Dual(cv, cd), Dual(sv, sd)
        return part(w)

    def adjoint(self, y: Any, w: Any) -> Any:
        """``sum_j w_j d row_j / dy``: an ``(N, p)`` weight on the points (array or dual)."""
        cos_, sin_ = self._trig(y)
        wc, ws = self._split(w)
        k = 1.0 / self.N
        inner = (sin_ * (wc * -1.0) + cos_ * ws) * k
        return _lin(lambda a: a @ self.K.T, inner)

    def jacobian(self, y: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``d row_j / dy`` for the rows ``rows``: shape ``(len(rows), N, p)``."""
        cos_, sin_ = self._trig(np.asarray(y, dtype=float))
        rows = np.asarray(rows, dtype=int)
        blk, j = rows // self.nW, rows % self.nW
        kinds = []
        o = 2
        lower_c = o if self.cos_lower else -1
        o += int(self.cos_lower)
        lower_s = o if self.sin_lower else -1
        for b in blk:
            kinds.append({0: (0, 1.0), 1: (1, 1.0), lower_c: (0, -1.0), lower_s: (1, -1.0)}[int(b)])
        kind = np.array([q[0] for q in kinds], dtype=int)
        sign = np.array([q[1] for q in kinds])
        S, C = sin_[:, j], cos_[:, j]  # (N, R)
        D = np.where(kind[None, :] == 0, -S, C) * (sign / self.N)[None, :]
        return np.einsum("nr,cr->rnc", D, self.K[:, j])
