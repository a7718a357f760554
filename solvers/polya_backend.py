"""The Pólya backends.

``polya``
    Guillaume et al. (1991): lp-norm continuation with Levenberg-Marquardt steps and FFT evaluations
    (:func:`crident.solvers.polya.polya_min_cf`), for *unconstrained* min CF(u) over the phases of a
    multisine of fixed power, and for min CF(y) / min max(CF(u), CF(y)) when y is a linear periodic
    steady state (the outputs are multisines on the same lines: :func:`stacked_layout`).
``polya-ipopt``
    The constrained variant of Section 8.2: the same continuation in ``p``, each lp problem (with every
    limit block of the model) solved by Ipopt warm-started from the previous one, then a last Ipopt
    solve of the exact epigraph crest-factor model from the lp solution.  It accepts any formulation
    whose objective is a :class:`~crident.formulations.CrestFactor` with ``aggregate="max"``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from crident.formulations.algebra import NumpyOps
from crident.formulations.blocks import LpCrestFactor
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.cache import compiled
from crident.solvers.ipopt import IpoptBackend

from crident import interrupt
from crident.errors import InputError, require_int
from crident.signals.layout import Layout


def _cf_objective(formulation: Formulation) -> Any:
    """The objective block, which must declare a min-max crest factor (structure terms, not a class)."""
    from crident.formulations import structure as S

    obj = formulation.objective
    if obj is None or not {S.MINMAX, S.CREST_FACTOR} <= obj.structure:
        raise InputError(f"the polya backends need an objective that declares '{S.MINMAX}' and "
                         f"'{S.CREST_FACTOR}', got {type(obj).__name__}")
    return obj


def _cf_targets(formulation: Formulation, signals: dict[str, np.ndarray]) -> np.ndarray:
    """The crest factor of every channel the objective targets (the block's own recomputation)."""
    return _cf_objective(formulation).crest_factors(signals)


def _minmax_objective(formulation: Formulation) -> Any:
    """The formulation's objective block when it declares a min-max (``None`` otherwise)."""
    from crident.formulations import structure as S

    obj = formulation.objective
    return obj if obj is not None and S.MINMAX in obj.structure else None


def stacked_layout(formulation: Formulation) -> Layout:
    """The layout whose channels are every channel the crest-factor objective targets.

    Built from the targets' per-line coefficient forms (``SignalInfo.lines``) of a numpy build: a
    signal in line form is a multisine on its lines whose line ``l`` carries ``coef[l, c] (w_cos[l] + j
    w_sin[l])`` on channel ``c``, with ``w = [a cos(phi); a sin(phi)]`` shared by every signal derived from
    the same multisine (a linear steady state, a gain, a closed loop).  Stacking the targets' ``coef``
    as channels of one layout turns min CF(y) and min max(CF(u), CF(y)) without limits into the problem
    the Pólya driver solves; its phases are the source multisine's phases.

    Raises
    ------
    InputError
        When a target has no line form, or the targets do not share one source (``w``).
    """
    from crident.formulations.algebra import NumpyOps

    from crident.errors import InputError
    from crident.signals.layout import Line

    obj = _minmax_objective(formulation)
    if obj is None:
        raise InputError("stacked_layout needs a formulation with a min-max objective")
    ctx = formulation.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
    forms = []
    for s in obj.targets:
        form = ctx.signal_info[s].lines
        if form is None:
            raise InputError(f"stacked_layout: target signal {s!r} has no per-line coefficient form")
        forms.append(form)
    first = forms[0]
    for s, form in zip(obj.targets, forms, strict=True):
        if form.w is not first.w or form.Ns != first.Ns or not np.array_equal(form.indices, first.indices):
            raise InputError(f"stacked_layout: target {s!r} is not derived from the same multisine as "
                             f"{obj.targets[0]!r}")
    H = np.hstack([f.coef for f in forms])
    roles = first.roles or ("primary",) * first.n_lines
    lines = []
    for l in range(first.n_lines):
        on = np.flatnonzero(np.abs(H[l]) > 0)
        lines.append(Line(int(first.indices[l]), roles[l], tuple(int(c) for c in on),
                          tuple(float(a) for a in np.abs(H[l, on])), tuple(float(o) for o in np.angle(H[l, on]))))
    return Layout(first.Ns, first.T, H.shape[1], tuple(lines), kind=f"stacked {'+'.join(obj.targets)}")


class PolyaBackend(Backend):
    """Unconstrained min CF by lp continuation (Guillaume et al., 1991).

    Takes min CF(u), and also min CF(y) and min max(CF(u), CF(y)) when ``y`` is the linear periodic
    steady state of the multisine (see :func:`stacked_layout`).  Options are passed to
    :func:`~crident.solvers.polya.polya_min_cf` (``schedule``, ``p_max``, ``max_iter``, ``tol``, ...);
    ``start="x0"`` (default) starts from the registry's start point (random phases from the seed),
    ``start="schroeder"`` from Schroeder phases.
    """

    name = "polya"
    accepts_text = ("unconstrained min CF: a Multisine with free phases (fixed power), a CrestFactor objective on "
                    "the multisine and/or LinearSteadyState outputs of it, no limit blocks")

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        """Checks the structure: a ``min-max`` ``crest-factor`` objective over its ``targets`` (every
        channel), no ``limits``, a ``fixed-power`` source whose phases are the only free variables, and
        ``line-coefficients`` (and a constant rms) for every target in a numpy build."""
        from crident.formulations import structure as S

        st = formulation.structure
        obj = _minmax_objective(formulation)
        if obj is None or S.CREST_FACTOR not in obj.structure:
            return False, (f"its objective is not a '{S.MINMAX}' '{S.CREST_FACTOR}' objective (not a CrestFactor "
                           "on the multisine and/or linear steady-state outputs of it)")
        if getattr(obj, "channels", None) is not None:
            return False, "its crest-factor objective selects channels"
        if S.LIMITS in st:
            return False, f"it has limit blocks (structure '{S.LIMITS}'; use 'ipopt', 'pyomo' or 'polya-ipopt')"
        for b in formulation.blocks:
            if b is not obj and not ({S.LINE_COEFFICIENTS, S.LINEAR} & b.structure):
                return False, (f"block {b.name!r} publishes no '{S.LINE_COEFFICIENTS}' signals (e.g. a recursion): "
                               "every block but the objective must be in line form")
        if S.FIXED_POWER not in st:
            return False, (f"no block is '{S.FIXED_POWER}': its power depends on the phases (snow scales, a Nyquist "
                           "line, or two lines on one harmonic of a channel)")
        ctx = formulation.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
        for s in obj.targets:
            info = ctx.signal_info[s]
            if info.lines is None:
                return False, f"target {s!r} has no '{S.LINE_COEFFICIENTS}' form"
            if info.rms is None:
                return False, (f"target {s!r} is not '{S.FIXED_POWER}': two lines share a harmonic, so its power "
                               "depends on the phases")
        sig = formulation.signal
        free = set(ctx.variables) - set(ctx.lifted) - {f"{obj.name}.t"}
        if sig is None or free != {f"{sig.name}.phase"}:
            return False, f"its free variables {sorted(free)} are not only the phases of its source multisine"
        return True, ""

    def check_options(self, options: dict[str, Any]) -> None:
        """Refuse a name that is neither ``start`` nor a keyword of ``polya_min_cf`` (listing them)."""
        import inspect

        from crident.solvers.polya import polya_min_cf

        allowed = ["start", *[k for k in inspect.signature(polya_min_cf).parameters if k not in ("layout", "phases0")]]
        unknown = [k for k in options if k not in allowed]
        if unknown:
            raise InputError(f"unknown polya option(s) {unknown}; the polya backend takes {allowed}")

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        from crident.solvers.polya import polya_min_cf

        self.check_options(options)
        sig = formulation.signal
        if sig is None or not getattr(sig, "free_phases", False):
            raise InputError("the polya backend needs a signal block with free phases (see accepts)")
        opts = dict(options)
        start = opts.pop("start", "x0")
        if start not in ("x0", "chirp", "schroeder"):
            raise InputError(f"polya option start must be 'x0', 'chirp' or 'schroeder', got {start!r}")
        Ls, csecs = compiled(formulation, "polya-stacked", None, lambda: stacked_layout(formulation))
        phase_name = f"{sig.name}.phase"
        phases0 = start if start != "x0" else np.asarray(x0[phase_name], dtype=float)
        res = polya_min_cf(Ls, phases0=phases0, **opts)
        values = {k: np.asarray(v, dtype=float).copy() for k, v in x0.items()}
        values[phase_name] = np.asarray(res.phases, dtype=float)
        cfs = np.asarray(res.cf, dtype=float)
        obj = _cf_objective(formulation)
        values[f"{obj.name}.t"] = np.array([cfs.max()]) if obj.aggregate == "max" else cfs
        values = formulation.complete(values)
        return RawSolution(values=values, status="optimal", iterations=int(res.iterations),
                           seconds=float(res.seconds), message=f"p_final={res.p_final:g}",
                           stats={"history": res.history, "cf_start": res.cf_start}, compile_seconds=csecs)


class PolyaIpoptBackend(Backend):
    """Constrained Pólya continuation: lp problems with every limit, each solved by Ipopt.

    Options: ``schedule`` (sequence of even ``p``, default ``(4, 8, 16, 32, 64)``), ``reference``
    (scale of the lp surrogate, default: the start's own worst crest factor rounded to 0.1, so the
    same start gives the same solve whatever ran before), ``lp_max_iter`` (Ipopt iterations per lp
    problem, default 300: each lp problem only has to bring the iterate near the next one, and the
    last, exact solve polishes), and any ``ipopt`` backend option (prefixed as for ``nlpsol``, e.g.
    ``"ipopt.max_iter"``, which then applies to the last solve).

    The lp formulations and their compiled NLPs are kept in :mod:`crident.solvers.cache` under the
    model's fingerprint and ``(p, reference)``.
    """

    name = "polya-ipopt"
    accepts_text = "formulations whose objective is a CrestFactor with aggregate='max' (any limits, any predictor)"

    def __init__(self) -> None:
        self._ipopt = IpoptBackend()

    def check_options(self, options: dict[str, Any]) -> None:
        """``schedule``, ``reference``, ``lp_max_iter``; the rest as the ``ipopt`` backend checks them."""
        from crident.solvers.ipopt import check_nlpsol_options

        own = ("schedule", "reference", "lp_max_iter")
        check_nlpsol_options({k: v for k, v in options.items() if k not in own}, self.name)

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        from crident.formulations import structure as S

        obj = formulation.objective
        if obj is None or not {S.MINMAX, S.CREST_FACTOR} <= obj.structure or getattr(obj, "aggregate", "") != "max":
            return False, (f"its objective does not declare '{S.MINMAX}' and '{S.CREST_FACTOR}' with one bound over "
                           "every target (a CrestFactor with aggregate='max')")
        if obj.channels is not None:
            return False, "its crest-factor objective selects channels"
        return True, ""

    def lp_formulation(self, formulation: Formulation, p: int, reference: float) -> Formulation:
        """The lp surrogate of ``formulation``: the same blocks with the crest-factor objective replaced by
        :class:`LpCrestFactor` of order ``p`` scaled by ``reference`` (cached with the model)."""
        obj = _cf_objective(formulation)

        def build() -> Formulation:
            return Formulation(formulation.signal, formulation.outputs,
                               LpCrestFactor(obj.signals, p=p, reference=reference, name=obj.name + "_lp", root=False),
                               formulation.limits, formulation.extra, name=f"{formulation.name} [l{p}]",
                               lift=formulation.lift)

        return compiled(formulation, "polya-lp", None, build, extra=(int(p), float(reference)))[0]

    @staticmethod
    def reference_of(formulation: Formulation, x0: dict[str, np.ndarray]) -> float:
        """The default lp scale of a start: its worst targeted crest factor, at least 1, rounded to 0.1."""
        ev = formulation.evaluate(x0)
        return float(np.round(max(1.0, _cf_targets(formulation, ev.signals).max()), 1))

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        opts = dict(options)
        schedule: Sequence[int] = tuple(int(p) for p in opts.pop("schedule", (4, 8, 16, 32, 64)))
        for p in schedule:
            if p < 2 or p % 2:
                raise ValueError(f"polya-ipopt schedule entries must be even integers >= 2, got {p}")
        ref = opts.pop("reference", None)
        lp_iter = opts.pop("lp_max_iter", 300)
        lp_iter = require_int("polya-ipopt option lp_max_iter", lp_iter, 1, integral_float=True)
        lp_opts = {**opts, "ipopt.max_iter": lp_iter}
        if ref is None:
            ref = self.reference_of(formulation, x0)
        elif isinstance(ref, bool) or not isinstance(ref, (int, float, np.integer, np.floating)) or not ref > 0:
            raise InputError(f"polya-ipopt option reference must be a number > 0, got {ref!r}")
        t0 = time.perf_counter()
        values = {k: np.asarray(v, dtype=float).copy() for k, v in x0.items()}
        iters = 0
        csecs = 0.0
        history = []
        for p in schedule:
            fp = self.lp_formulation(formulation, p, float(ref))
            start = {k: v for k, v in values.items() if k in fp.variable_specs()}
            raw = self._ipopt.solve_once(fp, start, lp_opts)
            interrupt.after_solve(raw.message, f"polya-ipopt l{p} subproblem")  # else the next one runs on
            iters += raw.iterations
            csecs += raw.compile_seconds
            values.update(raw.values)
            ev = fp.evaluate(raw.values)
            history.append((p, float(_cf_targets(formulation, ev.signals).max()), raw.status))
        # the exact epigraph model from the lp solution
        ev = formulation.evaluate({**x0, **values})
        obj = _cf_objective(formulation)
        values[f"{obj.name}.t"] = np.array([_cf_targets(formulation, ev.signals).max()])
        final = self._ipopt.solve_once(formulation, {**x0, **values}, opts)
        iters += final.iterations
        csecs += final.compile_seconds
        return RawSolution(values=final.values, status=final.status, iterations=iters,
                           seconds=time.perf_counter() - t0 - csecs, message=final.message,
                           stats={"history": history, "reference": float(ref)}, compile_seconds=csecs)
