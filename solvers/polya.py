"""Minimum crest-factor phases by lp-norm continuation (Pólya's algorithm), Guillaume et al. (1991).

The crest factor of a channel is ``CF(u) = max_k |u(k)| / rms(u)``.  Because ``max`` is not smooth,
Guillaume et al. (1991) minimise the lp norm ``||u||_p`` for ``p = 4, 8, 16, ...`` instead: by Pólya's
theorem the lp minimisers tend to the Chebyshev (min-max) solution as ``p -> inf``.  Each lp problem
is solved by damped Gauss-Newton (Levenberg-Marquardt) steps on the phases, warm-started from the
previous ``p``; by default the first one from chirp phases (:func:`chirp_phases`, Schroeder's rule
written for coupled channels), or from the thesis' Schroeder phases (2.112) on request.  Braun et al. (2002)
increase ``p`` more slowly (small additive steps), which lets the iterate descend more gradually.

Multivariable layouts
---------------------
A :class:`~crident.signals.layout.Layout` line has one phase shared by every channel it drives.  The
channels are split into connected components of the graph "two channels are linked when a line drives
both".  The channels of one component are optimised jointly by minimising

.. math::

    F_p(\\phi) = \\sum_{c} \\sum_{k} |u_c(k) / r_c|^p,

whose p-th root tends to ``max_c CF(u_c)`` as ``p -> inf`` (``r_c`` is the rms of channel ``c``,
phase-invariant when no two lines share a harmonic on a channel).  Distinct components share no phase
and are solved independently, each minimising its own worst channel.

Numerics
--------
* Signals are evaluated by one ``irfft`` per channel; the gradient and the Gauss-Newton matrix by one
  ``fft`` of the weights ``w1 = sign(v)|v|^(p-1)`` and ``w2 = |v|^(p-2)`` per channel: with
  ``z_l = a_l e^{j(phi_l + theta_l)}`` and ``W = fft(w)``,

  .. math::

      g_l = -p \\, \\mathrm{Im}(z_l \\overline{W_1[i_l]}), \\qquad
      H_{lm} = \\tfrac{p(p-1)}{2} \\mathrm{Re}\\big(z_l \\bar z_m \\overline{W_2[i_l - i_m]}
               - z_l z_m \\overline{W_2[i_l + i_m]}\\big)

  (product-to-sum identity), ``O(Ns log Ns + n^2)`` per iteration.  ``H`` is the generalised
  Gauss-Newton matrix of ``F_p`` (the exact Hessian without the curvature of ``u`` in the phases); it
  equals Guillaume's ``J^T J`` for ``e = v^{p/2}`` up to the factor ``2(p-1)/p``, which the
  Levenberg-Marquardt damping absorbs.
* To avoid overflow the signals are normalised, ``v_c = u_c / (r_c M)`` with ``M`` the current worst
  crest factor of the component, so that ``max |v| = 1`` and ``1 <= F_p <= m Ns``.
* The damped system ``(H + lambda D) delta = -g`` (``D`` = diagonal of ``H``, floored) is solved per
  component, by a dense Cholesky factorisation (small components) or by Jacobi-preconditioned
  conjugate gradients whose matvecs ``H x = p(p-1)/M^2 J^T (w2 * J x)`` cost one ``irfft`` and one
  ``rfft`` per channel (large components, ``n`` beyond a few hundred lines at ``Ns = 8192``); the
  damping follows Nielsen's gain-ratio rule.  OpenBLAS is held to one thread while solving.
* The exact crest factor of every accepted iterate is tracked and the best one returned.
"""

from __future__ import annotations

import ctypes
import math
import os
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from crident import interrupt
from crident.errors import require_choice, require_int
from crident.signals.layout import Layout
from crident.signals.metrics import crest_factors  # the one crest factor (nan without power)

__all__ = ["PolyaResult", "polya_min_cf", "p_schedule", "chirp_phases", "channel_components"]

SCHEDULES = ("guillaume", "braun")
SOLVES = ("auto", "dense", "cg")
CG_MIN_LINES = 250
"""``solve="auto"`` uses conjugate gradients for a component of ``n > CG_MIN_LINES`` variable lines
when also ``n^2 > 10 Ns`` (forming and factorising the dense ``n x n`` system then costs more than the
FFT matvecs); measured crossover near ``n = 300`` at ``Ns = 8192``."""


@dataclass
class PolyaResult:
    """Result of :func:`polya_min_cf`.

    Attributes
    ----------
    phases : numpy.ndarray
        Shape ``(n_lines,)``, the phase of every line of the layout (rad), the best iterate seen.
    scales : numpy.ndarray
        Shape ``(n_lines,)``, the (fixed) amplitude scales used.
    signals : numpy.ndarray
        Shape ``(Ns, m)``, one period of ``layout.synthesize(phases, scales)``.
    cf : numpy.ndarray
        Shape ``(m,)``, exact crest factor ``max|u_c| / rms(u_c)`` of every channel (``nan`` for a
        channel without power).
    cf_max : float
        Largest of ``cf``.
    p_final : float
        Largest exponent ``p`` used (over all components).
    iterations : int
        Total number of Levenberg-Marquardt steps (accepted or rejected, all components).
    seconds : float
        Wall-clock time of the optimisation.
    history : list of tuple(float, float)
        ``(p, cf_max)`` after each ``p`` level: the best crest factor found so far.
    cf_start : float
        ``cf_max`` of the starting phases.
    components : list of tuple of int
        The channel sets solved jointly (connected components).
    """

    phases: np.ndarray
    scales: np.ndarray
    signals: np.ndarray
    cf: np.ndarray
    cf_max: float
    p_final: float
    iterations: int
    seconds: float
    history: list[tuple[float, float]] = field(default_factory=list)
    cf_start: float = float("nan")
    components: list[tuple[int, ...]] = field(default_factory=list)


# ---------------------------------------------------------------------------------------- helpers
def p_schedule(
    schedule: str | Sequence[float] = "guillaume", p0: float = 4.0, p_max: float = 1024.0
) -> np.ndarray:
    """The sequence of exponents ``p`` of the continuation.

    Parameters
    ----------
    schedule : {"guillaume", "braun"} or sequence of float
        ``"guillaume"``: ``p0, 2 p0, 4 p0, ...`` (doubling) up to ``p_max``.  ``"braun"``: slow
        additive increases ``p0, p0+2, p0+4, p0+8, p0+12, p0+18, ...`` (the even increment grows by 2
        every two levels) up to ``p_max``.  A sequence is used as given (strictly increasing, every
        ``p >= 2``; ``p0`` and ``p_max`` are then ignored).
    p0 : float
        First exponent (>= 2).
    p_max : float
        Last exponent (>= p0); the schedule ends with ``p_max`` itself.

    Returns
    -------
    numpy.ndarray
        Strictly increasing exponents, shape ``(n_levels,)``.
    """
    if isinstance(schedule, str):
        if schedule not in SCHEDULES:
            raise ValueError(
                f"schedule must be one of {SCHEDULES} or a sequence of exponents, got {schedule!r}"
            )
        p0 = float(p0)
        p_max = float(p_max)
        if not (math.isfinite(p0) and p0 >= 2.0):
            raise ValueError(f"p0 must be finite and >= 2, got {p0!r}")
        if not (math.isfinite(p_max) and p_max >= p0):
            raise ValueError(f"p_max must be finite and >= p0 = {p0}, got {p_max!r}")
        ps = [p0]
        if schedule == "guillaume":
            while ps[-1] * 2.0 <= p_max * (1 + 1e-12):
                ps.append(ps[-1] * 2.0)
        else:
            k = 1
            while True:
                step = 2.0 * ((k + 1) // 2)
                if ps[-1] + step > p_max * (1 + 1e-12):
                    break
                ps.append(ps[-1] + step)
                k += 1
        if ps[-1] < p_max:
            ps.append(p_max)
        return np.array(ps)
    try:
        arr = np.asarray(schedule, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"schedule must be one of {SCHEDULES} or a sequence of exponents, got {schedule!r}"
        ) from exc
    if arr.size == 0:
        raise ValueError("schedule must contain at least one exponent")
    if not np.all(np.isfinite(arr)) or np.any(arr < 2.0):
        raise ValueError(f"schedule exponents must be finite and >= 2, got {arr.tolist()}")
    if np.any(np.diff(arr) <= 0):
        raise ValueError(f"schedule exponents must be strictly increasing, got {arr.tolist()}")
    return arr


def channel_components(layout: Layout, scales: np.ndarray | None = None) -> list[tuple[int, ...]]:
    """Connected components of the channels: two channels are linked when a line drives both.

    Only lines with nonzero amplitude (``scale * A_lc > 0``) count.  Channels without any line form
    singleton components.

    Returns
    -------
    list of tuple of int
        Sorted channel tuples, ordered by their smallest channel.
    """
    amp = layout.amplitude_matrix() * layout._scales(scales)[:, None]
    parent = list(range(layout.channels))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for row in amp:
        chans = np.flatnonzero(row > 0)
        for c in chans[1:]:
            ra, rb = find(int(chans[0])), find(int(c))
            if ra != rb:
                parent[rb] = ra
    groups: dict[int, list[int]] = {}
    for c in range(layout.channels):
        groups.setdefault(find(c), []).append(c)
    return sorted((tuple(g) for g in groups.values()), key=lambda g: g[0])


def chirp_phases(layout: Layout, scales: np.ndarray | None = None) -> np.ndarray:
    """Chirp phases in the manner of Schroeder (1970), per connected component of channels: the start
    of the Pólya driver.

    Not the thesis' formula (2.112), which is :func:`crident.signals.schroeder_phases` (per channel,
    ``phi_i = 2 pi sum_{j<=i} j alpha_j``): this form works on the lines of a whole component of
    channels coupled by shared lines, in order of their harmonic, with the spacing of the harmonics.

    Within a component the lines are ordered by harmonic index ``i_k`` and given the chirp phases
    ``phi_k = phi_{k-1} - 2 pi (i_k - i_{k-1}) sum_{l<k} alpha_l`` with ``alpha_l`` the relative
    power of line ``l`` (its power summed over the channels, each channel normalised by its total
    power).  For ``n`` equally spaced lines of equal power this is ``phi_k = -pi k (k-1) / n``.

    Returns
    -------
    numpy.ndarray
        Shape ``(n_lines,)``, phases in ``[0, 2 pi)``.
    """
    s = layout._scales(scales)
    amp2 = (layout.amplitude_matrix() * s[:, None]) ** 2
    tot = amp2.sum(axis=0)
    rel = np.where(tot > 0, amp2 / np.where(tot > 0, tot, 1.0), 0.0)
    idx = layout.indices
    phases = np.zeros(layout.n_lines)
    for comp in channel_components(layout, s):
        power = rel[:, list(comp)].sum(axis=1)
        lines = np.flatnonzero(power > 0)
        if lines.size == 0:
            continue
        order = lines[np.lexsort((lines, idx[lines]))]
        alpha = power[order] / power[order].sum()
        cum = np.concatenate(([0.0], np.cumsum(alpha)[:-1]))
        di = np.concatenate(([0.0], np.diff(idx[order]).astype(float)))
        phases[order] = np.mod(-2.0 * np.pi * np.cumsum(di * cum), 2.0 * np.pi)
    return phases


_BLAS_SYMBOLS = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


_BLAS_CONTROLS: list[tuple[Any, Any]] | None = None


def _blas_controls() -> list[tuple[Any, Any]]:
    """``(get, set)`` thread-count functions of the OpenBLAS libraries loaded in this process."""
    global _BLAS_CONTROLS
    if _BLAS_CONTROLS is not None:
        return _BLAS_CONTROLS
    controls: list[tuple[Any, Any]] = []
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and "/" in ln})
    except OSError:
        paths = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in _BLAS_SYMBOLS:
            get = getattr(lib, get_name, None)
            put = getattr(lib, set_name, None)
            if get is not None and put is not None:
                controls.append((get, put))
                break
    _BLAS_CONTROLS = controls
    return controls


@contextmanager
def _blas_threads(n: int | None) -> Iterator[None]:
    """Limit the OpenBLAS libraries loaded in this process to ``n`` threads for the block.

    The LM systems are small (hundreds of unknowns) and solved thousands of times: OpenBLAS'
    threading there only costs, badly so on a loaded machine.  Works on Linux for the OpenBLAS builds
    that NumPy and SciPy wheels bundle (found in ``/proc/self/maps``); elsewhere it does nothing.
    The limit is process-wide while the block runs.
    """
    if n is None:
        yield
        return
    restore: list[tuple[Any, int]] = []
    try:
        for get, put in _blas_controls():
            restore.append((put, int(get())))
            put(int(n))
        yield
    finally:
        for put, old in restore:
            put(old)


# ------------------------------------------------------------------------------------ component
class _Component:
    """The jointly optimised part of a layout: some channels and the variable lines driving them."""

    def __init__(
        self,
        Ns: int,
        chans: tuple[int, ...],
        var_lines: np.ndarray,
        idx: np.ndarray,
        coef: np.ndarray,
        fixed_spec: np.ndarray,
        rms: np.ndarray,
    ) -> None:
        # coef: (n_var, n_ch) complex  s_l A_lc e^{j theta_lc} (0 where not driven)
        self.Ns = Ns
        self.chans = chans
        self.var_lines = var_lines
        self.n = var_lines.size
        self.nch = len(chans)
        self.nf = Ns // 2 + 1
        self.rms = rms
        self.fixed_spec = fixed_spec  # (nf, nch), rfft convention
        nyq_half = np.where(2 * idx == Ns, 1.0, 0.5)
        self.per_ch: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        flat_pos, flat_line, flat_coef = [], [], []
        for c in range(self.nch):
            lines_c = np.flatnonzero(np.abs(coef[:, c]) > 0)
            i_c = idx[lines_c]
            zc = coef[lines_c, c] / rms[c]  # normalised amplitude * e^{j theta}
            D = np.mod(i_c[:, None] - i_c[None, :], Ns)
            S = np.mod(i_c[:, None] + i_c[None, :], Ns)
            self.per_ch.append((lines_c, i_c, zc, D, S, np.ix_(lines_c, lines_c)))
            flat_pos.append(i_c * self.nch + c)
            flat_line.append(lines_c)
            flat_coef.append(Ns * nyq_half[lines_c] * coef[lines_c, c] / rms[c])
        # every channel carries every variable line, in order: H blocks add without indexing
        self.whole = all(
            pc[0].size == self.n and np.array_equal(pc[0], np.arange(self.n)) for pc in self.per_ch
        )
        self.flat_pos = np.concatenate(flat_pos)
        self.flat_line = np.concatenate(flat_line)
        self.flat_coef = np.concatenate(flat_coef)
        self.flat_ch = np.concatenate([np.full(pc[0].size, c, dtype=int) for c, pc in enumerate(self.per_ch)])
        self.flat_i = np.concatenate([pc[1] for pc in self.per_ch])
        self.flat_z = np.concatenate([pc[2] for pc in self.per_ch])
        self.fixed_flat = (fixed_spec / rms[None, :]).reshape(-1)

    def signals(self, phi: np.ndarray) -> np.ndarray:
        """Normalised signals ``u_c / r_c``, shape ``(Ns, nch)``."""
        X = self.fixed_flat.copy()
        X[self.flat_pos] += self.flat_coef * np.exp(1j * phi[self.flat_line])
        u = np.fft.irfft(X.reshape(self.nf, self.nch), n=self.Ns, axis=0)
        return u

    def grad_op(
        self, phi: np.ndarray, v: np.ndarray, p: float, M: float
    ) -> tuple[np.ndarray, np.ndarray, Any]:
        """Gradient, diagonal of the Gauss-Newton matrix, and its matvec ``x -> H x`` (two FFTs/channel).

        Same ``H`` as :meth:`grad_hess`, never formed: ``H x = p(p-1)/M^2 J^T (w2 * (J x))`` where
        ``J x`` is one ``irfft`` and ``J^T r`` one ``rfft`` per channel.
        """
        Ns, nf, nch = self.Ns, self.nf, self.nch
        w2 = np.abs(v) ** (p - 2.0)
        W1 = np.fft.rfft(w2 * v, axis=0).reshape(-1)
        W2 = np.fft.fft(w2, axis=0)
        e = np.exp(1j * phi[self.flat_line])
        zq = self.flat_z * e  # per (line, channel) pair: a e^{j(phi + theta)} / r
        g = -np.bincount(self.flat_line, np.imag(zq * np.conj(W1[self.flat_pos])), minlength=self.n)
        g *= p / M
        # diag: 1/2 sum |z|^2 W2[0] - Re(z^2 W2c[2i])
        W2q0 = W2[0, self.flat_ch].real
        W2q2 = np.conj(W2[np.mod(2 * self.flat_i, Ns), self.flat_ch])
        dq = 0.5 * (np.abs(zq) ** 2 * W2q0 - np.real(zq * zq * W2q2))
        fac = p * (p - 1.0) / (M * M)
        diag = fac * np.bincount(self.flat_line, dq, minlength=self.n)
        xcoef = 1j * self.flat_coef * e
        pos, line = self.flat_pos, self.flat_line
        zconj = np.conj(zq)

        def matvec(x: np.ndarray) -> np.ndarray:
            X = np.zeros(nf * nch, dtype=complex)
            X[pos] = xcoef * x[line]
            r = np.fft.irfft(X.reshape(nf, nch), n=Ns, axis=0)
            r *= w2
            R = np.fft.rfft(r, axis=0).reshape(-1)[pos]
            out = np.bincount(line, np.imag(zconj * R), minlength=self.n)
            out *= fac
            return out

        return g, diag, matvec

    def grad_hess(self, phi: np.ndarray, v: np.ndarray, p: float, M: float) -> tuple[np.ndarray, np.ndarray]:
        """Gradient and Gauss-Newton matrix of ``sum_c sum_k |v_c(k)|^p`` in the phases.

        ``v = u_c / (r_c M)`` are the normalised signals at ``phi`` (``M`` the normalisation).
        """
        w2 = np.abs(v) ** (p - 2.0)
        w1 = w2 * v
        W1 = np.fft.fft(w1, axis=0)
        W2c = np.conj(np.fft.fft(w2, axis=0))
        g = np.zeros(self.n)
        H = None if self.whole else np.zeros((self.n, self.n))
        e = np.exp(1j * phi)
        for c, (lines_c, i_c, zc0, D, S, ix) in enumerate(self.per_ch):
            if lines_c.size == 0:
                continue
            z = zc0 * e[lines_c]
            g[lines_c] -= np.imag(z * np.conj(W1[i_c, c]))
            col = W2c[:, c]
            # Re(z_l conj(z_m) W[i_l - i_m] - z_l z_m W[i_l + i_m]), in place
            A = col[D]
            A *= np.conj(z)[None, :]
            B = col[S]
            B *= z[None, :]
            A -= B
            A *= z[:, None]
            if H is None:
                H = A.real.copy() if self.nch == 1 else A.real
                if self.nch > 1:
                    H = H.copy()
            elif self.whole:
                H += A.real
            else:
                H[ix] += A.real
        assert H is not None
        g *= p / M
        H *= 0.5 * p * (p - 1.0) / (M * M)
        return g, H


def _lp_objective(v: np.ndarray, p: float, guard: bool = False) -> float:
    """``sum |v|^p``; with ``guard``, ``inf`` instead of an overflow when ``max|v| > 1``."""
    a = np.abs(v)
    if guard:
        vmax = float(a.max())
        if vmax > 1.0 and p * math.log(vmax) > 600.0:
            return math.inf
    return float(np.sum(a**p))


def _pcg(
    matvec: Any, b: np.ndarray, shift: np.ndarray, precond: np.ndarray, rtol: float, maxit: int
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobi-preconditioned CG for ``(H + diag(shift)) x = b``; returns ``x`` and ``H x``."""
    x = np.zeros_like(b)
    Ax = np.zeros_like(b)
    r = b.copy()
    z = r / precond
    d = z.copy()
    rz = r @ z
    bnorm = math.sqrt(b @ b)
    for _ in range(maxit):
        Ad = matvec(d) + shift * d
        dAd = d @ Ad
        if not dAd > 0:
            break
        alpha = rz / dAd
        x += alpha * d
        Ax += alpha * Ad
        r -= alpha * Ad
        if math.sqrt(r @ r) <= rtol * bnorm:
            break
        z = r / precond
        rz_new = r @ z
        d *= rz_new / rz
        d += z
        rz = rz_new
    return x, Ax - shift * x


def _solve_component(
    comp: _Component,
    phi0: np.ndarray,
    ps: np.ndarray,
    max_iter: int,
    tol: float,
    patience: int | None,
    use_cg: bool = False,
) -> tuple[np.ndarray, float, list[float], int, float, float]:
    """Run the continuation on one component.

    Returns best phases, best cf, best cf after each level (padded to ``len(ps)``), steps, last p,
    starting cf.
    """
    phi = phi0.copy()
    y = comp.signals(phi)
    M = float(np.max(np.abs(y)))
    cf0 = M
    best_cf, best_phi = M, phi.copy()
    level_best: list[float] = []
    steps = 0
    p_last = float(ps[0])
    stall = 0
    lam = 1e-3
    if comp.n == 0:
        return best_phi, best_cf, [best_cf] * len(ps), 0, p_last, cf0

    def model(phi: np.ndarray, v: np.ndarray, p: float, M: float) -> tuple[np.ndarray, Any, np.ndarray]:
        if use_cg:
            g, d, mv = comp.grad_op(phi, v, p, M)
            return g, mv, d
        g, H = comp.grad_hess(phi, v, p, M)
        return g, H, H.diagonal().copy()

    for p in ps:
        p = float(p)
        p_last = p
        cf_before = best_cf
        v = y / M
        F = _lp_objective(v, p)
        g, H, d = model(phi, v, p, M)
        nu = 2.0
        lam = max(lam, 1e-6)
        for _ in range(max_iter):
            interrupt.check()  # worker threads never see SIGINT: the flag stops them
            steps += 1
            dmax = float(d.max())
            if not dmax > 0:
                break
            dd = np.maximum(d, 1e-8 * dmax)
            if use_cg:
                delta, Hdelta = _pcg(H, -g, lam * dd, (1.0 + lam) * dd, rtol=0.05, maxit=60)
            else:
                A = H.copy()
                A.flat[:: comp.n + 1] += lam * dd
                _, delta, info = _dposv(A, g, lower=0, overwrite_a=1, overwrite_b=0)
                if info != 0:
                    lam *= nu
                    nu *= 2.0
                    continue
                delta = -delta
                Hdelta = H @ delta
            pred = -(g @ delta + 0.5 * delta @ Hdelta)
            phi_t = phi + delta
            y_t = comp.signals(phi_t)
            F_t = _lp_objective(y_t / M, p, guard=True)
            if pred > 0 and F_t < F:
                rho = (F - F_t) / pred
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                rel = 1.0 - (F_t / F) ** (1.0 / p)
                phi, y = phi_t, y_t
                M = float(np.max(np.abs(y)))
                if M < best_cf:
                    best_cf, best_phi = M, phi.copy()
                if rel < tol:
                    break
                v = y / M
                F = _lp_objective(v, p)
                g, H, d = model(phi, v, p, M)
            else:
                lam *= nu
                nu *= 2.0
                if lam > 1e12:
                    break
        lam = min(lam, 1.0)
        level_best.append(best_cf)
        if patience is not None:
            stall = stall + 1 if best_cf >= cf_before * (1.0 - 1e-6) else 0
            if stall >= patience:
                break
    level_best += [best_cf] * (len(ps) - len(level_best))
    return best_phi, best_cf, level_best, steps, p_last, cf0


# ----------------------------------------------------------------------------------------- driver
def polya_min_cf(
    layout: Layout,
    phases0: np.ndarray | str | None = None,
    scales: np.ndarray | None = None,
    schedule: str | Sequence[float] = "guillaume",
    p0: float = 4.0,
    p_max: float = 1024.0,
    max_iter: int = 50,
    tol: float = 1e-5,
    seed: int | np.random.Generator | None = None,
    patience: int | None = 3,
    workers: int | None = None,
    blas_threads: int | None = 1,
    solve: str = "auto",
) -> PolyaResult:
    """Minimise the crest factor of a layout's signals over the phases of its lines (Pólya / LM).

    Solves ``min_phi max_c CF(u_c)`` per connected component of channels (see the module docstring)
    by minimising ``sum_c sum_k |u_c(k)/r_c|^p`` with Levenberg-Marquardt steps for an increasing
    sequence of ``p``, and returns the iterate of smallest exact crest factor seen.

    Parameters
    ----------
    layout : Layout
        The spectrum layout (``Ns`` samples, ``m`` channels, ``n_lines`` lines).
    phases0 : array_like of shape (n_lines,), or {"chirp", "schroeder", "random"}, optional
        Starting phases in rad.  ``None`` or ``"chirp"``: :func:`chirp_phases`; ``"schroeder"``: the
        thesis' (2.112), :func:`crident.signals.schroeder_phases`; ``"random"``: uniform in
        ``[0, 2 pi)`` drawn from ``seed``.
    scales : array_like of shape (n_lines,), optional
        Fixed amplitude scale of every line (>= 0); default ``layout.initial_scales()``.  Scales are
        not optimised.
    schedule : {"guillaume", "braun"} or sequence of float
        The exponents ``p`` (see :func:`p_schedule`).
    p0 : float
        First exponent for a named schedule (>= 2).
    p_max : float
        Last exponent for a named schedule (>= p0).
    max_iter : int
        Maximum Levenberg-Marquardt steps per exponent (>= 1).
    tol : float
        A level ends when an accepted step lowers the lp norm ``F_p^{1/p}`` by a relative amount
        below ``tol`` (> 0).
    seed : int or numpy.random.Generator, optional
        Randomness for ``phases0="random"`` (the only random choice).
    patience : int or None
        Stop a component's continuation after this many consecutive levels without improving its
        best crest factor (``None``: run the whole schedule).
    workers : int or None
        Threads over which independent components are spread (>= 1).  ``None``: one per core when
        at least two components have >= 100 lines, else 1 (threads cost more than they save on
        small problems).
    solve : {"auto", "dense", "cg"}
        How the damped system ``(H + lambda D) delta = -g`` is solved: ``"dense"`` forms ``H`` by the
        product-to-sum FFT formula and factorises it (Cholesky); ``"cg"`` never forms it and runs
        Jacobi-preconditioned conjugate gradients (relative residual 0.05, at most 60 iterations)
        with FFT matvecs; ``"auto"`` picks ``"cg"`` for large components (see :data:`CG_MIN_LINES`).
    blas_threads : int or None
        OpenBLAS threads while solving (default 1, the fastest for these small dense systems;
        ``None`` leaves the setting alone).

    Returns
    -------
    PolyaResult
        Best phases (lines that are not optimised keep their starting phase: lines of zero
        amplitude and Nyquist lines, whose power depends on the phase), signals and crest factors.

    Raises
    ------
    ValueError
        For a bad argument, a layout without power, or two lines on one harmonic of one channel
        (their combined power, hence ``rms``, would depend on the phases).
    """
    t_start = time.perf_counter()
    require_choice("solve", solve, SOLVES)
    require_int("blas_threads", blas_threads, 1, integral_float=True, optional=True)
    if not isinstance(layout, Layout):
        raise ValueError(f"layout must be a crident.signals.layout.Layout, got {type(layout).__name__}")
    ps = p_schedule(schedule, p0, p_max)
    max_iter = require_int("max_iter", max_iter, 1, integral_float=True)
    tol = float(tol)
    if not (tol > 0 and math.isfinite(tol)):
        raise ValueError(f"tol must be finite and > 0, got {tol!r}")
    require_int("patience", patience, 1, integral_float=True, optional=True)
    if workers is not None:
        require_int("workers", workers, 1, integral_float=True)
    n = layout.n_lines
    s = layout.initial_scales() if scales is None else np.asarray(scales, dtype=float).reshape(-1)
    if s.shape != (n,):
        raise ValueError(f"scales must have shape ({n},) (one per line), got {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError("scales must be finite and >= 0")
    phi_start = _start_phases(layout, phases0, s, seed)

    Ns = layout.Ns
    idx = layout.indices
    amp = layout.amplitude_matrix() * s[:, None]
    if n == 0 or not np.any(amp > 0):
        raise ValueError("layout has no line of nonzero amplitude: the crest factor is undefined")
    for c in range(layout.channels):
        used = idx[amp[:, c] > 0]
        if used.size != np.unique(used).size:
            dup = sorted({int(i) for i in used if np.sum(used == i) > 1})
            raise ValueError(
                f"channel {c} has two or more lines on harmonic(s) {dup}: its rms would depend on the "
                "phases; merge them into one line"
            )
    coef_all = layout.coefficient_matrix(s)
    nyq = 2 * idx == Ns
    variable = np.any(amp > 0, axis=1) & ~nyq
    u_start = layout.synthesize(phi_start, s)
    rms_all = np.sqrt(np.mean(u_start**2, axis=0))

    comps = channel_components(layout, s)
    jobs: list[tuple[tuple[int, ...], _Component]] = []
    for chans in comps:
        cl = list(chans)
        if not np.all(rms_all[cl] > 0):
            continue
        driving = np.any(amp[:, cl] > 0, axis=1)
        var_lines = np.flatnonzero(driving & variable)
        fixed_lines = np.flatnonzero(driving & ~variable)
        fixed_spec = _spectrum_of(layout, fixed_lines, phi_start, s)[:, cl]
        comp = _Component(Ns, chans, var_lines, idx[var_lines], coef_all[np.ix_(var_lines, cl)], fixed_spec,
                          rms_all[cl])
        jobs.append((chans, comp))

    def run(job: tuple[tuple[int, ...], _Component]) -> tuple[Any, ...]:
        comp = job[1]
        use_cg = solve == "cg" or (solve == "auto" and comp.n > CG_MIN_LINES and comp.n**2 > 10 * comp.Ns)
        return _solve_component(comp, phi_start[comp.var_lines], ps, max_iter, tol, patience, use_cg)

    if workers is None:
        big = sum(1 for j in jobs if j[1].n >= 100)
        workers = min(os.cpu_count() or 1, big) if big >= 2 else 1
    with _blas_threads(blas_threads):
        if workers > 1 and len(jobs) > 1:
            with ThreadPoolExecutor(max_workers=min(workers, len(jobs))) as ex:
                outs = list(ex.map(run, jobs))
        else:
            outs = [run(j) for j in jobs]

    phases = phi_start.copy()
    iterations = 0
    p_final = float(ps[0])
    level_cf = np.full(len(ps), -np.inf)
    cf_start = -np.inf
    for (_, comp), (bphi, _, lvl, steps, p_last, cf0) in zip(jobs, outs, strict=True):
        phases[comp.var_lines] = bphi
        iterations += steps
        p_final = max(p_final, p_last)
        level_cf = np.maximum(level_cf, np.asarray(lvl))
        cf_start = max(cf_start, cf0)
    n_levels = max(_levels_run(outs, ps), 1)
    history = [(float(ps[k]), float(level_cf[k])) for k in range(n_levels)]
    signals = layout.synthesize(phases, s)
    cf = crest_factors(signals)
    return PolyaResult(
        phases=phases,
        scales=s.copy(),
        signals=signals,
        cf=cf,
        cf_max=float(np.nanmax(cf)),
        p_final=p_final,
        iterations=iterations,
        seconds=time.perf_counter() - t_start,
        history=history,
        cf_start=float(cf_start),
        components=[j[0] for j in jobs],
    )


def _levels_run(outs: list[Any], ps: np.ndarray) -> int:
    k = 0
    for o in outs:
        k = max(k, int(np.searchsorted(ps, o[4])) + 1)
    return k


def _spectrum_of(layout: Layout, lines: np.ndarray, phases: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """rfft spectrum ``(Ns//2+1, m)`` of the given lines only."""
    keep = np.zeros(layout.n_lines, dtype=bool)
    keep[lines] = True
    return layout.spectrum(np.where(keep, phases, 0.0), np.where(keep, scales, 0.0))


def _start_phases(
    layout: Layout, phases0: Any, scales: np.ndarray, seed: int | np.random.Generator | None
) -> np.ndarray:
    n = layout.n_lines
    if phases0 is None or (isinstance(phases0, str) and phases0 == "chirp"):
        return chirp_phases(layout, scales)
    if isinstance(phases0, str):
        if phases0 == "schroeder":
            from crident.signals.synthesis import schroeder_phases

            return schroeder_phases(layout)
        if phases0 == "random":
            rng = np.random.default_rng(seed)
            return rng.uniform(0.0, 2.0 * np.pi, n)
        raise ValueError(f"phases0 must be an array, 'chirp', 'schroeder', 'random' or None, got {phases0!r}")
    p = np.asarray(phases0, dtype=float).reshape(-1)
    if p.shape != (n,):
        raise ValueError(f"phases0 must have shape ({n},) (one phase per line), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("phases0 must be finite")
    return p.copy()
