"""Additive uncertainty bounds from identification data, per frequency line (thesis Chapter 4, Section 3).

Every bound here is a confidence region of the true response ``P`` around an estimate ``P~`` on DFT lines:
a circle of radius ``r[l, i, j]`` per element (``|P_ij - P~_ij| <= r_ij``, (4.14), (4.31)) and, on lines where
every element is estimated, a joint radius ``e[l]`` on the Frobenius norm, which bounds ``sigma_max(P - P~)``
((4.28)-(4.30), (4.35)).  The confidence ``level`` is always a parameter.

Estimators
----------
:func:`etfe_bounds`, (4.1) and (4.23)-(4.35).  On a line excited by the inputs ``J``, the ETFE of
:func:`crident.frequency.etfe` is the least-squares solution over the ``K`` kept cycles of
``Y_c = P[:, J] U_c[J] + V_c``.  With white (or any stationary) output noise, the DFT ``V_c`` of a cycle is
circular complex Gaussian, independent from cycle to cycle, of variance ``s_i^2`` for output ``i``.  Then
``P~_ij - P_ij ~ CN(0, s_i^2 [(U^H U)^-1]_jj)`` and the residual variance ``s^_i^2`` over the ``K - |J|``
spare cycles is an independent ``s_i^2 chi^2_{2(K-|J|)} / (2(K-|J|))``, so

    ``|P~_ij - P_ij|^2 / (s^_i^2 [(U^H U)^-1]_jj) ~ F(2, 2(K - |J|))``

exactly, and the circle of radius ``r^2 = s^_i^2 [(U^H U)^-1]_jj F_level(2, 2(K-|J|))`` holds with
probability ``level``.  For one input (``|J| = 1``) this is (4.32)-(4.34) read with the index slips of the text
corrected (chapter notes §2.8): ``2 |W^|^2 / (alpha n_cycle N_s) F(2, 2 n_cycle - 2)`` with
``|W^|^2 = sum_c |Y_c - Y_bar|^2 / (N_s (n_cycle - 1))``, ``alpha = 2 Phi_u / N_s``, ``Phi_u = |U|^2 / N_s``,
which is the same number.  The SISO circle (4.1) is the ``1 x 1`` case (:func:`circle_radius` evaluates it from
given spectra).  The joint radius is ``sqrt(sum_ij r_ij^2)`` of circles drawn at the per-element level
``level**(1/(p m))`` ((4.35): ``1 - kappa = (1 - gamma)^{p m}``; ``joint="bonferroni"`` uses
``1 - (1 - level)/(p m)``, valid without independence between the elements).

:func:`spa_bounds`, (4.36)-(4.40): the spread of per-cycle spectral-analysis estimates ``P~^k``.  If the
``P~^k`` are independent with a common mean and circular complex spread ``s^2``, their mean ``P~`` (4.40)
has ``P~ - E P~ ~ CN(0, s^2 / K)`` and ``sum_k |P~^k - P~|^2 ~ s^2 chi^2_{2(K-1)} / 2``, so the corrected radius
is

    ``r^2 = sum_k |P~^k - P~|^2 / (K (K - 1)) F_level(2, 2K - 2)``  (form ``"corrected"``, default).

As printed, (4.39) is ``r^2 = (1/K) sum_k (P~^k - P~)^2 / (K N_s) F_level(2, 2K - 2)`` (form ``"literal"``, with
``|.|^2`` for the square, which must be a modulus for a radius).  The ``1/N_s`` belongs to (4.33), where ``W^``
is a DFT-domain quantity; the ``P~^k`` are already transfer-function values.  The literal radius is therefore
smaller by ``sqrt(K N_s / (K - 1))``: 18.4 times at Stage 3a of Table 11 (``K = 14``, ``N_s = 316``) and 42.8
times at Stage 1 (``K = 2``, ``N_s = 916``).  Neither form accounts for the bias of the lag window (smoothing
across lines), so this is a variance bound: its coverage is reported, not guaranteed.

:func:`arx_bounds`, (4.41)-(4.43): a high-order ARX model (Zhu 1989; Ljung's asymptotic variance
``(n/N) Phi_v / Phi_u`` with ``N = K N_s`` samples).  Form ``"corrected"`` (default):
``r = kappa sqrt((n_a + n_b) / (K N_s) Phi~_v / Phi_u)``; form ``"literal"`` as printed in (4.42),
``kappa sqrt((n_a + n_b) / K * 1 / (K N_s) * Phi~_v / Phi_u)``, which carries an extra ``1/K`` (a radius
``sqrt(K)`` times smaller).  ``kappa`` is the two-sided normal quantile of ``level`` (the thesis' 1.96 at 95 %);
``Phi_u = |U_j|^2 / N_s`` per element on the lines its input excites and ``Phi~_v`` the mean over cycles of
``|Y^k - P~ U^k|^2 / N_s`` (4.43).  An asymptotic approximation in the order: with low orders and output (not
equation) noise the ARX estimate is biased and the radius under-covers (measured in
``benchmarks/results_coverage.md``); reported, not guaranteed.

A full matrix per line
----------------------
A zippered design excites each input on its own lines, so the ETFE estimates each column on different lines
and no line carries a full matrix (``joint`` is ``nan`` there).  The policy is explicit, never a silent pairing
of neighbouring lines:

* ``spa_bounds(..., lines=grid)``: spectral analysis smooths across lines, so every element is estimated on
  any common grid (with the lag-window bias, which the bound does not cover);
* :func:`interpolate_bounds`: each element's centre and radius are interpolated linearly in frequency from
  its own two neighbouring estimated lines, and the interpolation error is added to the radius:
  ``(w - w_a)(w_b - w) / 2 * max|P''|``, with ``max|P''| / 2`` estimated by twice the largest second divided
  difference of the estimate over the neighbouring triples plus its own noise radius (a heuristic: it assumes
  the curvature does not more than double between neighbouring triples).  Targets outside an element's
  estimated span are not extrapolated (undefined).

:meth:`UncertaintyBound.require_full` refuses a bound without full matrices and names these policies.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from crident.errors import InputError, as_float_array, require_finite
from crident.frequency.data import as_records, check_period, cycle_spectra
from crident.frequency.etfe import RANK_RTOL, checked_excitation, etfe, select_lines
from crident.frequency.response import FrequencyResponse
from crident.frequency.spectral import spa

FORMS = ("corrected", "literal")
"""The two forms of the spectral-analysis (4.39) and ARX (4.42) radii."""

JOINT_RULES = ("sidak", "bonferroni")
"""How the per-element level of the joint (Frobenius) radius is chosen from the joint ``level``."""

CURVATURE_SAFETY = 2.0
"""Factor on the curvature estimate of :func:`interpolate_bounds`: a divided difference is ``P''/2`` at some point of
its triple, so it averages the curvature; the largest over the neighbouring triples, doubled, covers its variation
across the interval."""

F_LARGE_NU = 3.0
"""The thesis' "F <= 3 for 1 - kappa = .95 and nu > 120": an approximation, never used by the bounds here
(``F_.95(2, 120) = 3.072``, ``F_.95(2, inf) = 2.996``; use :func:`fisher_quantile`)."""


def check_level(level: Any, name: str = "level") -> float:
    """A confidence level as a float in the open interval ``(0, 1)``, else an :class:`InputError`."""
    v = require_finite(name, level)
    if not 0.0 < v < 1.0:
        raise InputError(f"{name} must lie in the open interval (0, 1) (a probability such as 0.95), got {level!r}")
    return v


def fisher_quantile(level: float, dof: Any) -> NDArray[np.float64] | float:
    """``F_level(2, dof)``, the ``level`` quantile of Fisher's distribution with 2 and ``dof`` degrees of freedom
    (scipy); ``nan`` where ``dof <= 0``.  For ``level = 0.95``: 19.0 at ``dof = 2``, 3.37 at 26, 3.07 at 120."""
    level = check_level(level)
    d = np.asarray(dof, dtype=float)
    out = np.where(d > 0, stats.f.ppf(level, 2.0, np.where(d > 0, d, 1.0)), np.nan)
    return float(out) if out.ndim == 0 else out


def normal_quantile(level: float) -> float:
    """The two-sided normal quantile ``kappa`` of (4.42): 1.96 at 0.95, 2.5758 at 0.99, 3.2905 at 0.999."""
    return float(stats.norm.ppf(0.5 + check_level(level) / 2.0))


def circle_radius(noise_spectrum: Any, input_spectrum: Any, n_cycle: int, dof: Any, level: float = 0.95
                  ) -> NDArray[np.float64]:
    """The SISO ETFE confidence radius (4.1), ``eps^2 = sigma^2 |W|^2 F_level(2, nu) / (Phi_u n_cycle)``.

    Parameters
    ----------
    noise_spectrum : array_like of float, shape (lines,)
        ``sigma^2 |W(e^{-j w T})|^2``, the output-noise spectrum on the lines (units of ``y^2``, the DFT
        convention ``Phi = E|V|^2 / N_s`` of a cycle of ``N_s`` samples).
    input_spectrum : array_like of float, shape (lines,)
        ``Phi_u = |U|^2 / N_s`` on the lines (units of ``u^2``), ``> 0``.
    n_cycle : int
        Cycles averaged, ``>= 1``.
    dof : int or array_like
        ``nu``, the degrees of freedom of the noise estimate (``2 (n_cycle - 1)`` for the cycle spread).
    level : float
        Confidence level in ``(0, 1)``.

    Returns
    -------
    ndarray of float, shape (lines,)
        ``eps`` (units of ``y/u``).  The multiplicative form (4.2) is ``eps / |p*|``.
    """
    phi_v = as_float_array("noise_spectrum", noise_spectrum, ndim=1)
    phi_u = as_float_array("input_spectrum", input_spectrum, ndim=1)
    if phi_u.shape != phi_v.shape:
        raise InputError(f"input_spectrum must have the shape of noise_spectrum {phi_v.shape}, got {phi_u.shape}")
    if np.any(phi_u <= 0) or np.any(phi_v < 0):
        raise InputError("input_spectrum must be > 0 and noise_spectrum >= 0 on every line")
    K = _count("n_cycle", n_cycle, 1)
    return np.sqrt(phi_v * fisher_quantile(level, dof) / (phi_u * K))


def _count(name: str, value: Any, minimum: int) -> int:
    if not (isinstance(value, numbers.Integral) and not isinstance(value, bool)) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_form(form: Any) -> str:
    if form not in FORMS:
        raise InputError(f"form must be one of {FORMS} ('literal' is the formula as printed), got {form!r}")
    return str(form)


def _joint_level(level: float, n: int, rule: str) -> float:
    if rule not in JOINT_RULES:
        raise InputError(f"joint must be one of {JOINT_RULES}, got {rule!r}")
    return level ** (1.0 / n) if rule == "sidak" else 1.0 - (1.0 - level) / n


def _nulls(a: NDArray[Any], ok: NDArray[np.bool_]) -> list[Any]:
    out = np.asarray(a, dtype=object)
    out[~ok | ~np.isfinite(np.asarray(a, dtype=float))] = None
    return out.tolist()


@dataclass(frozen=True)
class UncertaintyBound:
    """Additive uncertainty per frequency line: circles per element and a joint (Frobenius) radius.

    Attributes
    ----------
    estimate : FrequencyResponse
        The centre ``P~``, shape ``(lines, p, m)``; its ``defined`` mask says which elements are estimated.
    radius : ndarray of float, shape (lines, p, m)
        Per-element radius at ``level`` (units of the response, ``y/u``); ``nan`` where undefined.
    joint : ndarray of float, shape (lines,)
        Frobenius radius bounding ``||P - P~||_F`` (hence ``sigma_max(P - P~)``) at ``level``, from circles drawn
        at ``element_level_joint``; ``nan`` on lines where some element is not estimated.
    level : float
        Confidence of each circle and of the joint radius.
    element_level_joint : float
        Per-element level of the circles summed into ``joint``.
    method : str
        ``"etfe"``, ``"spa"``, ``"arx"`` or ``"interpolated"``.
    form : str
        ``"corrected"`` or ``"literal"`` (the ETFE bound is exact and always ``"corrected"``).
    cycles : int
        Kept cycles ``K`` (over all records).
    dof : ndarray of float, shape (lines, p, m)
        Denominator degrees of freedom of the Fisher quantile per element (``nan`` where none applies).
    notes : tuple of str
        What the bound assumes and what it leaves out.
    """

    estimate: FrequencyResponse
    radius: NDArray[np.float64]
    joint: NDArray[np.float64]
    level: float
    element_level_joint: float
    method: str
    form: str = "corrected"
    cycles: int = 0
    dof: NDArray[np.float64] | None = None
    notes: tuple[str, ...] = field(default=())

    @property
    def defined(self) -> NDArray[np.bool_]:
        """Elements with a finite radius, shape ``(lines, p, m)``."""
        return self.estimate.defined & np.isfinite(self.radius)

    @property
    def full(self) -> NDArray[np.bool_]:
        """Lines on which every element is estimated (the joint radius exists), shape ``(lines,)``."""
        return self.defined.all(axis=(1, 2))

    @property
    def frequencies(self) -> NDArray[np.float64]:
        """Frequency of every line, rad/min."""
        return self.estimate.frequencies

    def contains(self, truth: Any) -> NDArray[np.bool_]:
        """Whether ``truth`` (complex ``(lines, p, m)``) lies in each element's circle (``False`` where undefined)."""
        G = self._truth(truth)
        return self.defined & (np.abs(G - self.estimate.response) <= np.where(self.defined, self.radius, -1.0))

    def joint_contains(self, truth: Any) -> NDArray[np.bool_]:
        """Whether ``||truth - P~||_F <= joint`` on each line (``False`` where ``joint`` is undefined)."""
        G = self._truth(truth)
        err = np.sqrt(np.sum(np.abs(np.where(self.estimate.defined, G - self.estimate.response, 0.0)) ** 2,
                             axis=(1, 2)))
        return self.full & (err <= np.where(self.full, self.joint, -1.0))

    def _truth(self, truth: Any) -> NDArray[np.complex128]:
        G = np.asarray(truth, dtype=complex)
        if G.shape != self.radius.shape:
            raise InputError(f"truth must have the shape of the bound {self.radius.shape}, got {G.shape}")
        return G

    def multiplicative(self) -> NDArray[np.float64]:
        """Relative radius per element, ``r_ij / |P~_ij|`` ((4.2), (4.15)); ``nan`` where undefined."""
        mag = np.abs(self.estimate.response)
        return np.where(self.defined & (mag > 0), self.radius / np.where(mag > 0, mag, 1.0), np.nan)

    def lumped(self, rule: str = "frobenius") -> NDArray[np.float64]:
        """One bound ``l_a`` per line from the element circles, shape ``(lines,)`` (``nan`` if not full).

        ``"frobenius"``: ``sqrt(sum_ij r_ij^2) >= sigma_max(P - P~)`` whenever every circle holds (so with
        probability at least ``1 - p m (1 - level)``).  ``"max"``: ``max_ij r_ij`` as printed in (4.22), which is
        **not** an over-bound (a ``2 x 2`` error with ``|e_ij| <= l`` reaches ``sigma_max = 2 l``).
        """
        r = np.where(self.defined, self.radius, np.nan)
        if rule == "frobenius":
            out = np.sqrt(np.sum(r ** 2, axis=(1, 2)))
        elif rule == "max":
            out = np.max(np.where(np.isnan(r), -np.inf, r), axis=(1, 2))
        else:
            raise InputError(f"rule must be 'frobenius' or 'max' (4.22), got {rule!r}")
        return np.where(self.full, out, np.nan)

    def require_full(self) -> UncertaintyBound:
        """``self`` when every line carries a full matrix, else an :class:`InputError` naming the policies."""
        if not np.all(self.full):
            bad = self.estimate.indices[~self.full]
            raise InputError(f"bound: {bad.size} line(s) (e.g. {bad[:5].tolist()}) do not estimate every element "
                             f"(a zippered design estimates each input on its own lines); build full matrices "
                             f"explicitly with spa_bounds(..., lines=grid) or interpolate_bounds(bound), or keep "
                             f"only the full lines (bound.full)")
        return self

    def subset(self, mask: Any) -> UncertaintyBound:
        """The bound on the lines selected by a boolean mask or index array."""
        sel = np.arange(self.radius.shape[0])[np.asarray(mask)]
        e = self.estimate
        est = FrequencyResponse(e.response[sel], e.indices[sel], e.Ns, e.T, e.defined[sel],
                                None if e.noise_variance is None else e.noise_variance[sel], e.method)
        return UncertaintyBound(est, self.radius[sel], self.joint[sel], self.level, self.element_level_joint,
                                self.method, self.form, self.cycles, None if self.dof is None else self.dof[sel],
                                self.notes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: the estimate (:meth:`FrequencyResponse.to_dict`), ``radius`` and ``dof`` as nested lists
        ``(lines, p, m)`` and ``joint`` ``(lines,)`` with ``None`` where undefined, the levels, method, form,
        cycles and notes."""
        ok = self.defined
        return {
            "method": self.method,
            "form": self.form,
            "level": self.level,
            "element_level_joint": self.element_level_joint,
            "cycles": int(self.cycles),
            "estimate": self.estimate.to_dict(),
            "radius": _nulls(self.radius, ok),
            "joint": _nulls(self.joint, self.full),
            "dof": None if self.dof is None else _nulls(self.dof, ok),
            "notes": list(self.notes),
        }


def _finish(est: FrequencyResponse, var_like: NDArray[np.float64], dof: NDArray[np.float64], level: float,
            joint: str, method: str, form: str, K: int, notes: tuple[str, ...],
            quantile: Any = None) -> UncertaintyBound:
    """Radii ``sqrt(var_like * q(level))`` per element and the joint radius at the per-element level of ``joint``.
    ``quantile(level, dof)`` defaults to the Fisher quantile."""
    q = quantile or fisher_quantile
    p, m = est.shape[1:]
    ok = est.defined & np.isfinite(var_like) & np.isfinite(dof) & (dof > 0)
    v = np.where(ok, var_like, np.nan)
    radius = np.sqrt(v * q(level, np.where(ok, dof, 1.0)))
    lj = _joint_level(level, p * m, joint)
    rj = np.sqrt(np.sum(np.where(ok, v * q(lj, np.where(ok, dof, 1.0)), 0.0), axis=(1, 2)))
    full = ok.all(axis=(1, 2))
    return UncertaintyBound(est, np.where(ok, radius, np.nan), np.where(full, rj, np.nan), level, lj, method,
                            form, K, np.where(ok, dof, np.nan), notes)


def etfe_bounds(u: Any, y: Any, Ns: int, T: float = 1.0, *, level: float = 0.95, skip_cycles: int = 1,
                layout: Any = None, lines: Sequence[int] | None = None, joint: str = "sidak",
                rank_rtol: float = RANK_RTOL) -> UncertaintyBound:
    """ETFE circles per element and the joint Frobenius radius, (4.1), (4.23)-(4.35) (see the module notes).

    Parameters
    ----------
    u, y : array_like, shapes (N, m) and (N, p), or lists of such records
        Periodic input and output samples, a whole number of periods each (records pooled cycle by cycle).
    Ns : int
        Period, samples.
    T : float
        Sampling time, minutes.
    level : float
        Confidence of each circle and of the joint radius, in ``(0, 1)``.
    skip_cycles : int
        Cycles dropped at the start of every record (transient).
    layout : crident.signals.layout.Layout, optional
        The design (which input excites which line); otherwise the input power decides.
    lines : sequence of int, optional
        DFT bins to bound (default: every excited bin).
    joint : {"sidak", "bonferroni"}
        Per-element level of the joint radius: ``level**(1/(p m))`` as (4.35), or ``1 - (1 - level)/(p m)``.
    rank_rtol : float
        See :data:`crident.frequency.etfe.RANK_RTOL`.

    Returns
    -------
    UncertaintyBound
        Method ``"etfe"``; ``dof = 2 (K - |J|)``.  Elements of correlated lines that the kept cycles cannot
        resolve, or resolve without a spare cycle, are undefined.
    """
    level = check_level(level)
    _joint_level(level, 1, joint)
    Ns = check_period(Ns)
    records = as_records(u, y)
    U, _ = cycle_spectra(records, Ns, skip_cycles)
    K = U.shape[0]
    if K < 2:
        raise InputError(f"skip_cycles: the ETFE bound needs >= 2 kept cycles for the cycle-to-cycle noise spread, "
                         f"got {K} kept cycle (run more cycles or lower skip_cycles)")
    est = etfe(u, y, Ns, T, skip_cycles=skip_cycles, layout=layout, lines=lines, rank_rtol=rank_rtol)
    E = checked_excitation(U, layout)
    nJ = E[est.indices].sum(axis=1)  # inputs per line
    dof = np.broadcast_to((2.0 * (K - nJ))[:, None, None], est.shape).astype(float)
    notes = ("exact F(2, 2(K-|J|)) circles for circular Gaussian noise on each bin, independent between cycles",
             "joint radius: Frobenius sum (4.35) of circles at the per-element level")
    return _finish(est, est.noise_variance, dof, level, joint, "etfe", "corrected", K, notes)


def _kept_cycles(u: Any, y: Any, Ns: int, skip_cycles: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The kept cycles of one or several records, shapes ``(K, Ns, m)`` and ``(K, Ns, p)`` (checked)."""
    from crident.frequency.data import check_record

    us, ys = [], []
    recs = as_records(u, y)
    skip = _count("skip_cycles", skip_cycles, 0)
    for r, (a, b) in enumerate(recs):
        a, b = check_record(a, b, Ns, name=f"record {r + 1}" if len(recs) > 1 else "record")
        C = a.shape[0] // Ns
        if C <= skip:
            raise InputError(f"skip_cycles = {skip} leaves no cycle of record {r + 1} ({C} cycles)")
        us.append(a.reshape(C, Ns, -1)[skip:])
        ys.append(b.reshape(C, Ns, -1)[skip:])
    if len({x.shape[2] for x in us}) > 1 or len({x.shape[2] for x in ys}) > 1:
        raise InputError("every record must have the same inputs and outputs")
    return np.concatenate(us), np.concatenate(ys)


def spa_bounds(u: Any, y: Any, Ns: int, lags: int, T: float = 1.0, *, level: float = 0.95, skip_cycles: int = 1,
               lines: Sequence[int] | None = None, form: str = "corrected", center: str = "mean",
               joint: str = "sidak") -> UncertaintyBound:
    """Spectral-analysis bound from the spread of per-cycle estimates, (4.36)-(4.40) (module notes).

    Parameters
    ----------
    u, y : array_like, shapes (N, m) and (N, p), or lists of such records
        Periodic records, a whole number of periods each.
    Ns : int
        Period, samples (also the grid: lines are its DFT bins).
    lags : int
        Hamming lag window width of every estimate, ``1 <= lags < Ns`` (one cycle is the shortest record).
    T : float
        Sampling time, minutes.
    level : float
        Confidence in ``(0, 1)``.
    skip_cycles : int
        Cycles dropped at the start of every record.
    lines : sequence of int, optional
        The common grid (default every bin ``1 <= k < Ns/2``): every element is estimated on every line.
    form : {"corrected", "literal"}
        ``sum_k |P^k - P|^2 / (K (K-1))`` or (4.39) as printed, ``sum_k |P^k - P|^2 / (K^2 N_s)``.
    center : {"mean", "all"}
        ``P~`` as the mean of the per-cycle estimates (4.40), for which the corrected form is derived, or the
        estimate from all kept cycles at once ((4.38), same spread).
    joint : {"sidak", "bonferroni"}
        Per-element level of the joint radius.

    Returns
    -------
    UncertaintyBound
        Method ``"spa"``, ``dof = 2K - 2``.  The lag window's bias is not in the radius.
    """
    level = check_level(level)
    form = _check_form(form)
    if center not in ("mean", "all"):
        raise InputError(f"center must be 'mean' (4.40) or 'all' (4.38), got {center!r}")
    Ns = check_period(Ns)
    uc, yc = _kept_cycles(u, y, Ns, skip_cycles)
    K = uc.shape[0]
    if K < 2:
        raise InputError(f"skip_cycles: the spectral-analysis bound needs >= 2 kept cycles for the spread of "
                         f"per-cycle estimates, got {K} kept cycle")
    per = [spa(uc[k], yc[k], Ns, lags, T, lines=lines) for k in range(K)]
    Pk = np.stack([e.response for e in per])  # (K, lines, p, m)
    ok = np.all([e.defined for e in per], axis=0)
    Pm = Pk.mean(axis=0)
    if center == "mean":
        centre = Pm
    else:
        centre = spa(uc.reshape(-1, uc.shape[2]), yc.reshape(-1, yc.shape[2]), Ns, lags, T, lines=lines).response
    ss = np.sum(np.abs(Pk - centre[None]) ** 2, axis=0)
    var_like = ss / (K * (K - 1)) if form == "corrected" else ss / (K * K * Ns)
    idx = per[0].indices
    est = FrequencyResponse(np.where(ok, centre, np.nan), idx, Ns, float(T), ok & np.isfinite(centre),
                            np.where(ok, ss / (K * (K - 1)), np.nan), method="spa")
    dof = np.full(est.shape, 2.0 * (K - 1))
    notes = (f"spread of {K} per-cycle Hamming-window estimates ({lags} lags); the lag window's bias is not bounded",
             "form 'literal' is (4.39) as printed: an extra 1/Ns, a radius sqrt(K Ns/(K-1)) times smaller")
    return _finish(est, var_like, dof, level, joint, "spa", form, K, notes)


def arx_bounds(u: Any, y: Any, Ns: int, T: float = 1.0, *, na: int = 2, nb: int = 10, nk: int = 1,
               level: float = 0.95, skip_cycles: int = 1, lines: Sequence[int] | None = None,
               form: str = "corrected", joint: str = "sidak", solver: str = "lstsq") -> UncertaintyBound:
    """High-order ARX bound, (4.41)-(4.43) (module notes): ``kappa sqrt((na + nb)/(K Ns) Phi_v / Phi_u)``.

    Parameters
    ----------
    u, y : array_like, shapes (N, m) and (N, p)
        One periodic record, a whole number of periods.
    Ns : int
        Period, samples.
    T : float
        Sampling time, minutes.
    na, nb, nk : int
        ARX orders (:class:`crident.estimation.ARX`), fitted on the kept cycles.
    level : float
        Confidence in ``(0, 1)`` (``kappa`` its two-sided normal quantile, as the thesis).
    skip_cycles : int
        Cycles dropped at the start.
    lines : sequence of int, optional
        Bins to bound (default every bin some input excites).  An element is bounded where its input has power.
    form : {"corrected", "literal"}
        ``N = K Ns`` samples (Ljung), or (4.42) as printed with an extra ``1/K``.
    joint : {"sidak", "bonferroni"}
        Per-element level of the joint radius.
    solver : str
        Backend of the least-squares fit.

    Returns
    -------
    UncertaintyBound
        Method ``"arx"``: an asymptotic approximation, no Fisher quantile (``dof`` is ``nan``).
    """
    from crident.estimation import ARX

    level = check_level(level)
    form = _check_form(form)
    Ns = check_period(Ns)
    if len(as_records(u, y)) > 1:
        raise InputError("u, y: arx_bounds fits one contiguous record (several records would join at a seam)")
    uc, yc = _kept_cycles(u, y, Ns, skip_cycles)
    K, _, m = uc.shape
    p = yc.shape[2]
    U = np.fft.rfft(uc, axis=1)
    Y = np.fft.rfft(yc, axis=1)
    E = checked_excitation(U)
    idx = select_lines(E, Ns, lines)
    model = ARX(na, nb, nk, solver=solver).fit(uc.reshape(-1, m), yc.reshape(-1, p), T).model_
    G = model.line_response(idx, Ns, T)  # (L, p, m)
    V = Y[:, idx, :] - np.einsum("lij,klj->kli", G, U[:, idx, :])  # (K, L, p)
    phi_v = np.mean(np.abs(V) ** 2, axis=0) / Ns  # (L, p)
    phi_u = np.mean(np.abs(U[:, idx, :]) ** 2, axis=0) / Ns  # (L, m)
    exc = E[idx]  # (L, m)
    n = na + nb
    N = K * Ns if form == "corrected" else K * K * Ns
    with np.errstate(divide="ignore", invalid="ignore"):
        var_like = n / N * phi_v[:, :, None] / np.where(exc, phi_u, np.nan)[:, None, :]
    defined = np.broadcast_to(exc[:, None, :], G.shape).copy()
    est = FrequencyResponse(G, idx, Ns, float(T), defined, None, method="arx")
    notes = ("asymptotic ARX variance (n/N) Phi_v/Phi_u with n = na + nb as printed; kappa a normal quantile",
             "form 'literal' is (4.42) as printed: an extra 1/n_cycle")

    def kappa2(lv: float, _dof: Any) -> float:
        return normal_quantile(lv) ** 2

    return _finish(est, var_like, np.ones(G.shape), level, joint, "arx", form, K, notes, quantile=kappa2)


def interpolate_bounds(bound: UncertaintyBound, lines: Sequence[int] | None = None) -> UncertaintyBound:
    """Full matrices on a common grid by interpolation, the interpolation error added to the radius.

    Each element ``(i, j)`` is interpolated linearly in frequency between its two estimated lines ``a < w < b``
    around every target line ``w``: the centre ``lambda P~_a + (1 - lambda) P~_b`` and the radius
    ``lambda r_a + (1 - lambda) r_b + (w - w_a)(w_b - w) c``, where ``c`` bounds ``max|P''|/2`` on ``[w_a, w_b]`` by
    :data:`CURVATURE_SAFETY` times the largest modulus of the second divided differences over the triples of
    estimated lines centred from ``a - 1`` to ``b + 1``, each plus its own noise radius
    ``sum_t r_t / prod_{s != t} |w_t - w_s|``.  An element estimated on the target line keeps its own centre
    and radius.  Targets outside an element's estimated span stay undefined (no extrapolation).

    Parameters
    ----------
    bound : UncertaintyBound
        A per-element bound (e.g. :func:`etfe_bounds` of a zippered design).
    lines : sequence of int, optional
        Target DFT bins (default: every line of ``bound``).

    Returns
    -------
    UncertaintyBound
        Method ``"interpolated"``; the joint radius is the Frobenius sum of the (interpolated) radii, which holds
        whenever the circles it interpolates hold and the curvature estimate bounds ``|P''|``, so its confidence
        is at least ``1 - n (1 - level)`` over the ``n`` circles used, not exactly ``level``.
    """
    est = bound.estimate
    tgt = est.indices if lines is None else np.asarray(lines)
    if tgt.ndim != 1 or tgt.size == 0 or not np.issubdtype(tgt.dtype, np.integer):
        raise InputError(f"lines must be a non-empty 1-D list of integer DFT bins, got {lines!r}")
    w_all = 2 * np.pi * est.indices / (est.Ns * est.T)
    w_t = 2 * np.pi * tgt / (est.Ns * est.T)
    Lt = tgt.size
    p, m = est.shape[1:]
    C = np.full((Lt, p, m), np.nan + 0j)
    R = np.full((Lt, p, m), np.nan)
    ok = bound.defined
    for i in range(p):
        for j in range(m):
            sel = np.flatnonzero(ok[:, i, j])
            if sel.size == 0:
                continue
            w, g, r = w_all[sel], est.response[sel, i, j], bound.radius[sel, i, j]
            order = np.argsort(w)
            w, g, r = w[order], g[order], r[order]
            curv = np.full(w.size, np.nan)  # curvature bound of triple (t-1, t, t+1), indexed by t
            if w.size >= 3:
                w0, w1, w2 = w[:-2], w[1:-1], w[2:]
                d01, d02, d12 = w0 - w1, w0 - w2, w1 - w2
                dd = g[:-2] / (d01 * d02) - g[1:-1] / (d01 * d12) + g[2:] / (d02 * d12)
                noise = r[:-2] / np.abs(d01 * d02) + r[1:-1] / np.abs(d01 * d12) + r[2:] / np.abs(d02 * d12)
                curv[1:-1] = np.abs(dd) + noise
            k = est.indices[sel][order]
            b = np.searchsorted(k, tgt)
            bc = np.minimum(b, k.size - 1)
            hit = k[bc] == tgt
            C[hit, i, j], R[hit, i, j] = g[bc[hit]], r[bc[hit]]
            inner = ~hit & (b > 0) & (b < k.size)  # outside the element's estimated span: no extrapolation
            if not inner.any():
                continue
            bi = b[inner]
            ai = bi - 1
            near = curv[np.clip(np.stack([ai - 1, ai, bi, bi + 1]), 0, k.size - 1)]
            has = np.isfinite(near).any(axis=0)  # fewer than three estimated lines: no curvature estimate
            c_ab = CURVATURE_SAFETY * np.max(np.where(np.isfinite(near), near, -np.inf), axis=0)
            wt = w_t[inner]
            lam = (w[bi] - wt) / (w[bi] - w[ai])
            tt = np.flatnonzero(inner)[has]
            C[tt, i, j] = (lam * g[ai] + (1 - lam) * g[bi])[has]
            R[tt, i, j] = (lam * r[ai] + (1 - lam) * r[bi] + (wt - w[ai]) * (w[bi] - wt) * c_ab)[has]
    D = np.isfinite(R)
    new = FrequencyResponse(C, tgt.astype(np.int64), est.Ns, est.T, D, None, method="interpolated")
    full = D.all(axis=(1, 2))
    joint = np.where(full, np.sqrt(np.nansum(R ** 2, axis=(1, 2))), np.nan)
    notes = (*bound.notes, "interpolated linearly between each element's own estimated lines; the curvature "
             "error (second divided differences plus their noise) is added to the radius")
    return UncertaintyBound(new, R, joint, bound.level, bound.level, "interpolated", bound.form, bound.cycles,
                            None, notes)


def coverage(bounds: Sequence[UncertaintyBound], truth: Any) -> dict[str, Any]:
    """How often the truth lies in the circles and in the joint radius over several bounds (e.g. noise seeds).

    Parameters
    ----------
    bounds : sequence of UncertaintyBound
        Bounds on the same lines.
    truth : array_like of complex, shape (lines, p, m)
        The true response on those lines (e.g. ``plant.line_response(bound.estimate.indices, Ns, T)``).

    Returns
    -------
    dict
        ``element`` (fraction of defined elements inside their circles), ``elements`` (how many were tested),
        ``joint`` (fraction of full lines inside the joint radius, ``nan`` without full lines), ``joints``,
        ``level`` (the bounds' level).
    """
    if len(bounds) == 0:
        raise InputError("bounds must hold at least one UncertaintyBound")
    inside = n = j_in = j_n = 0
    for b in bounds:
        c = b.contains(truth)
        inside += int(c[b.defined].sum())
        n += int(b.defined.sum())
        j_in += int(b.joint_contains(truth)[b.full].sum())
        j_n += int(b.full.sum())
    return {"element": inside / n if n else float("nan"), "elements": n,
            "joint": j_in / j_n if j_n else float("nan"), "joints": j_n, "level": bounds[0].level}
