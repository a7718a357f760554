"""The linear (equation-error) weighted least-squares fit of a left MFD from a frequency response.

This is the first Sanathanan-Koerner step of Chapter 3 ((3.16)-(3.28)): with the regressor (3.20) the
equation error ``E~(w_i) = G(w_i) - theta Phi(w_i) = A G - B`` is linear in ``theta`` (3.11), and

.. math::

    \\hat\\theta = \\arg\\min_\\theta \\sum_i \\sum_{r, j} \\big(W_{i r j} |E~_{r j}(w_i)| \\big)^2
    \\quad \\text{over the excited (line, input) pairs}

(3.26)-(3.27), the complex residuals stacked as real and imaginary parts (3.28).  The zippered
permutation (3.21)-(3.22) keeps on line ``i`` only the columns ``j`` whose input is excited there
(``excited[i, j]``); the other entries of ``G`` are not read (they may be NaN).

The problem is the :class:`~crident.formulations.LeastSquares` formulation, solved through the registry
(``lstsq`` in closed form; ``clarabel`` and ``cvxpy`` through the conic reduction give the same ``theta``).
With a full ``A`` every output shares the regressor rows ``Phi(w_i)[:, j]^T`` (one ``LeastSquares`` column
per output, ``Theta = theta^T``); with a diagonal ``A`` the outputs have their own ``A`` entries and the rows
are block-diagonal over outputs (one column).

The Sanathanan-Koerner iteration for a diagonal ``A`` with elementwise weights is :func:`sanathanan_koerner`;
``weights`` here are elementwise factors on the equation error.  SK for a full ``A``, Gauss-Newton and the
matrix pre-/post-weights of the Kronecker form (3.63)-(3.68) are in :mod:`crident.estimation.crpe`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from crident.errors import InputError, SolveFailed, require_finite
from crident.formulations import Formulation, LeastSquares
from crident.frequency.response import FrequencyResponse
from crident.plants.mfd import A_STRUCTURES, MFD, mfd_regressor
from crident.solvers import SolveWarning, solve

__all__ = ["MFDFit", "MFDProblem", "SKResult", "frequency_data", "mfd_problem", "sanathanan_koerner"]


@dataclass(frozen=True)
class MFDProblem:
    """The least-squares data of one equation-error MFD fit.

    Attributes
    ----------
    formulation : Formulation
        ``Formulation(blocks=[block])``.
    block : LeastSquares
        Its block (``Phi`` real, rows = real and imaginary parts of the kept equations).
    equations : tuple of int
        Real equations per output (rows of ``Phi`` with a nonzero regressor and a nonzero weight).
    parameters_per_output : int
        ``m b + p a`` (full) or ``m b + a`` (diagonal).
    """

    formulation: Formulation
    block: LeastSquares
    equations: tuple[int, ...]
    parameters_per_output: int


def check_frequency_data(G: Any, w: Any, excited: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The checked data of a frequency-domain MFD fit: ``(G, w, excited, used)``.

    ``G`` complex ``(lines, p, m)``, ``w`` ``(lines,)`` finite ``>= 0`` rad/min, ``excited`` boolean
    ``(lines, m)`` (all True when None) and ``used`` its broadcast to ``G``'s shape; ``G`` must be finite on
    the used entries (the others are not read and may be NaN).  Raises :class:`InputError` naming the rule.
    """
    try:
        Gv = np.asarray(G, dtype=complex)
    except (TypeError, ValueError) as exc:
        raise InputError(f"G must be a complex array of shape (lines, p, m), got {type(G).__name__}") from exc
    if Gv.ndim != 3 or min(Gv.shape) < 1:
        raise InputError(f"G must have shape (lines, p, m) with every size >= 1, got {Gv.shape}")
    n_l, p, m = Gv.shape
    try:
        wv = np.asarray(w, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"w must be a real array of shape (lines={n_l},), got {type(w).__name__}") from exc
    if wv.shape != (n_l,) or not np.all(np.isfinite(wv)) or np.any(wv < 0):
        raise InputError(f"w must be {n_l} finite frequencies >= 0 (rad/min), one per line of G: w must have shape "
                         f"(lines={n_l},), got shape {np.shape(w)}")
    if excited is None:
        ex = np.ones((n_l, m), dtype=bool)
    else:
        ex = np.asarray(excited)
        if ex.shape != (n_l, m) or ex.dtype != bool:
            raise InputError(f"excited must be a boolean array of shape (lines={n_l}, m={m}), got "
                             f"{ex.dtype} {ex.shape}")
    used = np.broadcast_to(ex[:, None, :], Gv.shape)
    if not np.all(np.isfinite(Gv[used])):
        bad = np.argwhere(~np.isfinite(Gv) & used)[0]
        raise InputError(f"G must be finite on every excited (line, input) pair; G[{bad[0]}, {bad[1]}, {bad[2]}] "
                         "is not (mark the pair not excited or give a value)")
    return Gv, wv, ex, used


def frequency_data(frf: Any, excited: Any = None) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """``(G, w, T, excited)`` of a :class:`~crident.frequency.FrequencyResponse` for the MFD fits.

    ``G`` is ``frf.response`` (NaN where undefined), ``w = frf.frequencies`` (rad/min, from the integer bins:
    ``2 pi indices / (Ns T)``), ``T = frf.T``; ``excited`` (lines, m) defaults to the columns the response
    defines (``frf.defined[l, :, j]`` for every output).  Refused (:class:`InputError`): anything but a
    ``FrequencyResponse``, and, without ``excited``, a column defined for some outputs only.
    """
    if not isinstance(frf, FrequencyResponse):
        raise InputError(f"frf must be a crident.frequency.FrequencyResponse (e.g. of crident.frequency.etfe), "
                         f"got {type(frf).__name__}")
    if excited is None:
        full, some = frf.defined.all(axis=1), frf.defined.any(axis=1)
        if np.any(some & ~full):
            l, j = np.argwhere(some & ~full)[0]
            raise InputError(f"frf: column {j + 1} of line {l} (bin {int(frf.indices[l])}) is defined for some "
                             "outputs only; give excited= (lines, m) to say which (line, input) pairs to fit")
        excited = full
    return frf.response, frf.frequencies, float(frf.T), excited


def _response_of(data: Any, y: Any, T: Any, period: Any, skip: Any, layout: Any) -> Any:
    """``data`` when it is a frequency response (no data arguments allowed), else the ETFE of the record it
    is (or of the raw arrays ``(data, y)``)."""
    if isinstance(data, FrequencyResponse):
        given = [n for n, v in (("y", y), ("T", T), ("period", period), ("skip", skip), ("layout", layout))
                 if v is not None]
        if given:
            raise InputError(f"{given[0]}: a FrequencyResponse is fitted as it is; {', '.join(given)} belong to "
                             "data (a record or arrays u, y)")
        return data
    from crident.frequency.etfe import etfe
    from crident.record import ExperimentRecord

    if not isinstance(data, ExperimentRecord) and y is None:
        return data  # refused by frequency_data, naming frf
    return etfe(ExperimentRecord.of(data, y, T=T, period=period), skip=skip, layout=layout)


def _check_inputs(G: Any, w: Any, weights: Any, excited: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    Gv, wv, ex, used = check_frequency_data(G, w, excited)
    n_l, p, m = Gv.shape
    if weights is None:
        W = np.ones(Gv.shape)
    else:
        W = np.asarray(weights, dtype=float)
        if W.shape == (n_l,):
            W = np.broadcast_to(W[:, None, None], Gv.shape)
        if W.shape != Gv.shape:
            raise InputError(f"weights must have shape (lines={n_l},) or (lines, p, m)={Gv.shape}, got "
                             f"{np.shape(weights)}")
        if not np.all(np.isfinite(W)) or np.any(W < 0):
            raise InputError("weights must be finite and >= 0")
    return Gv, wv, np.array(W, dtype=float), ex


def mfd_problem(G: Any, w: Any, T: float, a: int, b: int, d: int, *, weights: Any = None, excited: Any = None,
                a_structure: str = "full", name: str = "mfd") -> MFDProblem:
    """Build the equation-error least-squares formulation of an MFD fit (see the module notes).

    Parameters
    ----------
    G : array_like of complex, shape (lines, p, m)
        Frequency response (e.g. an ETFE) on the lines.
    w : array_like, shape (lines,)
        The lines' frequencies in rad/min (``>= 0``).
    T : float
        Sampling time of the model (min), ``> 0``; ``q^-1 = e^{-j w T}``.
    a, b, d : int
        Structural parameters (3.8)-(3.12).
    weights : array_like, shape (lines,) or (lines, p, m), optional
        Nonnegative factors on the equation-error entries (default ones).
    excited : array_like of bool, shape (lines, m), optional
        The zippered permutation (3.22) as a mask: input ``j`` excited on line ``i`` (default all).
    a_structure : {"full", "diagonal"}
        ``A_k`` full (the thesis) or diagonal.

    Returns
    -------
    MFDProblem

    Raises
    ------
    InputError
        Bad shapes or values, or an order the lines cannot determine: fewer real equations than parameters
        for some output (the message names a, b, d and both counts).
    """
    if a_structure not in A_STRUCTURES:
        raise InputError(f"a_structure must be one of {A_STRUCTURES}, got {a_structure!r}")
    T = require_finite("T", T, positive=True)
    Gv, wv, W, ex = _check_inputs(G, w, weights, excited)
    n_l, p, m = Gv.shape
    G0 = np.where(np.broadcast_to(ex[:, None, :], Gv.shape), Gv, 0.0)  # unexcited columns are never read
    zinv = np.exp(-1j * wv * T)
    Phi_c = mfd_regressor(G0, zinv, a, b, d)  # (lines, n_full, m); validates a, b, d
    li, ji = np.nonzero(ex)  # kept (line, input) pairs, the rows of E~ T_m
    rows = Phi_c[li, :, ji]  # (K, m b + p a)
    Yc = G0[li, :, ji]  # (K, p)
    Wk = W[li, :, ji]  # (K, p)
    nB = m * b
    if a_structure == "full":
        n = nB + p * a
        Phi = np.vstack([rows.real, rows.imag])
        Y = np.vstack([Yc.real, Yc.imag])
        Wr = np.vstack([Wk, Wk])
        nonzero = np.any(Phi != 0.0, axis=1)
        equations = tuple(int(np.sum(nonzero & (Wr[:, i] > 0))) for i in range(p))
    else:
        n = nB + a
        K = li.size
        blocks = []
        for i in range(p):
            # output i: B rows, then -G[i, j] q^-k for its own a_k (the i-th diagonal of A_k)
            Ai = rows[:, nB + i::p][:, :a] if a else np.zeros((K, 0))
            blocks.append(np.hstack([rows[:, :nB], Ai]))
        Phi_o = [np.vstack([bk.real, bk.imag]) for bk in blocks]
        Phi = np.zeros((2 * K * p, n * p))
        for i in range(p):
            Phi[i * 2 * K:(i + 1) * 2 * K, i * n:(i + 1) * n] = Phi_o[i]
        Y = np.concatenate([np.concatenate([Yc[:, i].real, Yc[:, i].imag]) for i in range(p)])[:, None]
        Wr = np.concatenate([np.concatenate([Wk[:, i], Wk[:, i]]) for i in range(p)])[:, None]
        equations = tuple(int(np.sum(np.any(Phi_o[i] != 0.0, axis=1) & (Wr[i * 2 * K:(i + 1) * 2 * K, 0] > 0)))
                          for i in range(p))
    if min(equations) < n:
        i = int(np.argmin(equations))
        raise InputError(
            f"MFD order a={a}, b={b}, d={d} ({a_structure} A) has {n} parameters per output ({n * p} in all) but "
            f"the lines give only {equations[i]} real equations for output {i + 1} ({n_l} lines, {li.size} "
            f"excited (line, input) pairs, real and imaginary parts, without zero-weight and zero-regressor "
            f"rows): fewer equations than parameters; use more lines or lower orders")
    keep = np.any(Phi != 0.0, axis=1) | np.any(Y != 0.0, axis=1)  # drops the empty imaginary rows at DC
    block = LeastSquares(Phi[keep], Y[keep], Wr[keep], name=name)
    f = Formulation(blocks=[block], name=f"{name}_{a}_{b}_{d}_{a_structure}", lift=False)
    return MFDProblem(f, block, equations, n)


class MFDFit:
    """Equation-error (linear) weighted least-squares fit of a left MFD (the first SK step; module notes).

    Parameters
    ----------
    a, b, d : int
        Structural parameters (3.8)-(3.12): ``a >= 0``, ``b >= 1``, ``d >= 0``.
    a_structure : {"full", "diagonal"}
        ``A_k`` full (thesis Chapter 3) or diagonal.
    solver : str
        A registered backend that accepts the least-squares formulation (``lstsq`` default, ``clarabel``,
        ``cvxpy``).
    options : dict, optional
        Backend options.

    Attributes
    ----------
    model_ : MFD
        The fitted model (after :meth:`fit`).
    theta_ : ndarray, shape (p, m b + p a)
        ``[B_d ... B_{d+b-1} A_1 ... A_a]`` (3.11).
    result_ : crident.solvers.Result
        The verified solve (its ``status``).
    problem_ : MFDProblem
        The least-squares data, with the equation counts.
    equation_error_ : ndarray of complex, shape (lines, p, m)
        ``E~ = A G - B`` of the fit (zero on unexcited pairs).
    """

    def __init__(self, a: int = 1, b: int = 1, d: int = 1, *, a_structure: str = "full", solver: str = "lstsq",
                 options: dict[str, Any] | None = None) -> None:
        mfd_regressor(np.zeros((1, 1, 1)), np.ones(1), a, b, d)  # validates the orders
        if a_structure not in A_STRUCTURES:
            raise InputError(f"a_structure must be one of {A_STRUCTURES}, got {a_structure!r}")
        if not isinstance(solver, str):
            raise InputError(f"solver must be a backend name, got {solver!r}")
        self.a, self.b, self.d = int(a), int(b), int(d)
        self.a_structure = a_structure
        self.solver = solver
        self.options = dict(options or {})

    def __repr__(self) -> str:
        return f"MFDFit(a={self.a}, b={self.b}, d={self.d}, a_structure={self.a_structure!r}, solver={self.solver!r})"

    def fit(self, frf: Any, y: Any = None, *, T: float | None = None, period: int | None = None,
            skip: int | None = None, layout: Any = None, weights: Any = None, excited: Any = None) -> MFDFit:
        """Fit to a frequency response, or to the ETFE of a record.

        Parameters
        ----------
        frf : crident.frequency.FrequencyResponse, ExperimentRecord or array_like
            The response on its DFT lines (e.g. an ETFE); the model's sampling time is ``frf.T`` and the
            frequencies ``frf.frequencies`` (rad/min).  A :class:`crident.record.ExperimentRecord` (or raw
            arrays ``u`` with ``y``, through :meth:`ExperimentRecord.of`) is first turned into its ETFE
            (:func:`crident.frequency.etfe` with ``period``, ``T``, ``skip``, ``layout``).
        y, T, period, skip, layout : optional
            The ETFE's arguments when ``frf`` is data (``skip`` whole cycles, default 1); not with a response.
        weights : array_like, shape (lines,) or (lines, p, m), optional
            As :func:`mfd_problem`.
        excited : array_like of bool, shape (lines, m), optional
            The zippered mask (3.22); default the columns ``frf`` defines (:func:`frequency_data`).

        Returns
        -------
        MFDFit
            ``self`` with ``model_``, ``theta_``, ``result_``, ``problem_``, ``equation_error_``.

        Raises
        ------
        InputError
            Bad data or an order the lines cannot determine.
        SolveFailed
            The regressor is rank deficient (the lines do not determine the parameters) or the backend's
            status is not ok (the message carries it).
        """
        frf = _response_of(frf, y, T, period, skip, layout)
        G, w, T, excited = frequency_data(frf, excited)
        prob = mfd_problem(G, w, T, self.a, self.b, self.d, weights=weights, excited=excited,
                           a_structure=self.a_structure)
        blk = prob.block
        ranks = [int(np.linalg.matrix_rank(blk.Phi * blk.weights[:, i:i + 1])) for i in range(blk.n_outputs)]
        if min(ranks) < blk.n_regressors:
            raise SolveFailed(f"MFD fit: the weighted regressor has rank {min(ranks)} < {blk.n_regressors} "
                              f"regressors (the lines do not determine the parameters of order a={self.a}, "
                              f"b={self.b}, d={self.d})")
        with warnings.catch_warnings():  # a result that is not ok is raised below, with its status
            warnings.simplefilter("ignore", SolveWarning)
            res = solve(prob.formulation, solver=self.solver, options=self.options or None)
        if not res.ok:
            raise SolveFailed(f"MFD fit through {self.solver!r} ended with status {res.status!r}: {res.message}")
        Theta = blk.theta_matrix(res.values)  # (n, p) full, (n p, 1) diagonal
        Gv = np.asarray(G, dtype=complex)
        p, m = Gv.shape[1], Gv.shape[2]
        nB = m * self.b
        if self.a_structure == "full":
            theta = Theta.T
        else:
            n = prob.parameters_per_output
            th = Theta[:, 0].reshape(p, n)
            theta = np.zeros((p, nB + p * self.a))
            theta[:, :nB] = th[:, :nB]
            for k in range(self.a):
                theta[np.arange(p), nB + k * p + np.arange(p)] = th[:, nB + k]
        self.theta_ = theta
        self.model_ = MFD.from_theta(theta, self.a, self.b, self.d, p, m, T, a_structure=self.a_structure,
                                     name=f"mfd[{self.a},{self.b},{self.d}]")
        ex = np.ones((Gv.shape[0], m), dtype=bool) if excited is None else np.asarray(excited)
        G0 = np.where(ex[:, None, :], Gv, 0.0)
        self.equation_error_ = np.where(ex[:, None, :], self.model_.equation_error(G0, w), 0.0)
        self.result_ = res
        self.problem_ = prob
        return self


@dataclass(frozen=True)
class SKResult:
    """The outcome of :func:`sanathanan_koerner`.

    Attributes
    ----------
    fit : MFDFit
        The fit of lowest weighted output error over the iterations (its ``model_``, ``theta_``).
    status : str
        ``"converged"`` (relative change of ``theta`` at most ``tol``) or ``"max_iter"``.
    iterations : int
        Number of least-squares solves.
    history : list of dict
        Per solve: ``iteration``, ``output_error`` (weighted 2-norm of ``G - A^-1 B`` over the excited
        pairs), ``equation_error`` (weighted 2-norm of ``A G - B``), ``change`` (relative change of ``theta``).
    """

    fit: MFDFit
    status: str
    iterations: int
    history: list[dict[str, float]]


def _output_error(model: MFD, G: np.ndarray, w: np.ndarray, W: np.ndarray, ex: np.ndarray) -> float:
    mask = np.broadcast_to(ex[:, None, :], G.shape)
    E = np.where(mask, np.nan_to_num(G) - model.frequency_response(w), 0.0)
    return float(np.sqrt(np.sum((W * np.abs(E)) ** 2)))


def sanathanan_koerner(frf: Any, a: int = 1, b: int = 1, d: int = 1, *, weights: Any = None,
                       excited: Any = None, solver: str = "lstsq", max_iter: int = 20, tol: float = 1e-8,
                       skip: int | None = None, layout: Any = None) -> SKResult:
    """The Sanathanan-Koerner iteration for a left MFD with a diagonal ``A``.

    Each step solves the weighted equation-error problem of :func:`mfd_problem` with the weights divided by
    the previous denominator, ``W / |a_ii^{(k-1)}(e^{-j w T})|`` on output ``i``, so that at a fixed point
    the equation error ``A G - B`` weighted by ``A^{-1}`` is the output error ``G - A^{-1} B``.  The first
    step is the plain equation-error fit.  With a diagonal ``A`` the division is an elementwise weight;
    a full ``A`` needs the matrix pre-weight of the Kronecker form (3.63)-(3.68):
    :func:`crident.estimation.crpe.sk_iterations` (full or diagonal, with matrix weights).

    Parameters
    ----------
    frf : crident.frequency.FrequencyResponse or ExperimentRecord
        The response on its lines (``T``, frequencies and default ``excited`` from it, :func:`frequency_data`),
        or a record, fitted through its ETFE (``skip`` whole cycles, default 1, and ``layout``).
    a, b, d, weights, excited
        As :func:`mfd_problem`.
    solver : str
        Backend of every solve (``lstsq``, ``clarabel``, ``cvxpy``).
    max_iter : int
        At most this many solves (>= 1).
    tol : float
        Stop when ``||theta_k - theta_{k-1}|| <= tol ||theta_k||``.

    Returns
    -------
    SKResult
        The best fit by weighted output error, the status and the history.
    """
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise InputError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    tol = require_finite("tol", tol)
    if tol < 0:
        raise InputError(f"tol must be >= 0, got {tol!r}")
    frf = _response_of(frf, None, None, None, skip, layout)
    G, w, T, excited = frequency_data(frf, excited)
    T = require_finite("T", T, positive=True)
    Gv, wv, W, ex = _check_inputs(G, w, weights, excited)
    zinv = np.exp(-1j * wv * T)
    history: list[dict[str, float]] = []
    best: tuple[float, MFDFit] | None = None
    Wk, prev, status = W, None, "max_iter"
    for k in range(int(max_iter)):
        f = MFDFit(a, b, d, a_structure="diagonal", solver=solver).fit(frf, weights=Wk, excited=ex)
        theta = f.theta_
        change = float("inf") if prev is None else float(np.linalg.norm(theta - prev) /
                                                          max(np.linalg.norm(theta), 1e-300))
        oe = _output_error(f.model_, Gv, wv, W, ex)
        ee = float(np.sqrt(np.sum((W * np.abs(f.equation_error_)) ** 2)))
        history.append({"iteration": k, "output_error": oe, "equation_error": ee, "change": change})
        if best is None or oe < best[0]:
            best = (oe, f)
        if change <= tol:
            status = "converged"
            break
        A = f.model_.A  # (a, p, p), diagonal
        den = np.ones((wv.size, Gv.shape[1]), dtype=complex)
        for j in range(A.shape[0]):
            den += np.diagonal(A[j])[None, :] * zinv[:, None] ** (j + 1)
        if np.any(np.abs(den) < 1e-12):
            raise SolveFailed(f"Sanathanan-Koerner step {k}: the denominator vanishes on a line; no reweighting")
        Wk = W / np.abs(den)[:, :, None]
        prev = theta
    assert best is not None
    return SKResult(best[1], status, len(history), history)
