"""The ``clarabel`` backend: convex formulations (LP, QP, SOCP, SDP) solved by Clarabel's own API.

The model is not written again: :func:`crident.solvers.conic.conic_reduction` reads it once off the
CasADi graph into ``min q'x + x'Px/2 s.t. A x + s = b, s in K`` (sparse), and this backend hands that to
``clarabel.DefaultSolver`` with the cones as ``ZeroConeT``, ``NonnegativeConeT``, ``SecondOrderConeT``
and ``PSDTriangleConeT`` (the reduction's PSD rows are already Clarabel's scaled upper triangle).

A solve that does not reach ``Solved``/``AlmostSolved`` reports Clarabel's status (``"infeasible"`` for
a primal infeasibility certificate, ``"max_iter"`` for iteration/time limits, ``"failed"`` otherwise,
with Clarabel's status text in ``message``) and returns Clarabel's last iterate, or NaN values when that
is not finite; never the start point.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp
from crident.formulations.core import Formulation
from crident.solvers.base import Backend, RawSolution
from crident.solvers.conic import ConicData, conic_reduction, convex_accepts

from crident import interrupt
from crident.errors import InputError

CLARABEL_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "acceptable",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible",
    "DualInfeasible": "failed",
    "AlmostDualInfeasible": "failed",
    "MaxIterations": "max_iter",
    "MaxTime": "max_iter",
}
"""Clarabel status text to the normalised status (anything else, e.g. ``NumericalError``, is
``"failed"``)."""

DEFAULT_OPTIONS: dict[str, Any] = {"verbose": False, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
"""Settings applied before the user's options: quiet, and tolerances tighter than Clarabel's own
(``1e-8``), so that on a smooth optimum (a norm objective, where the error in ``x`` goes with the square
root of the gap) ``x`` is right to about ``1e-7``; a solve that reaches only Clarabel's reduced
tolerances reports ``AlmostSolved`` (status ``"acceptable"``)."""


def _setting_names(settings: Any) -> dict[str, Any]:
    return {k: getattr(settings, k) for k in dir(settings)
            if not k.startswith("_") and not callable(getattr(settings, k))}


def clarabel_settings(options: dict[str, Any]) -> Any:
    """``clarabel.DefaultSettings`` with :data:`DEFAULT_OPTIONS` and then ``options`` applied.

    Parameters
    ----------
    options : dict
        Clarabel settings by name (``{"max_iter": 200, "tol_gap_abs": 1e-9, "verbose": True}``).

    Raises
    ------
    InputError
        When a name is not a Clarabel setting (all unknown names are listed), or a value has the wrong
        type (an ``int`` setting takes an integer, a ``float`` one a real number, a ``bool`` one
        ``True``/``False``, a ``str`` one a string).
    """
    import clarabel

    settings = clarabel.DefaultSettings()
    known = _setting_names(settings)
    merged = {**DEFAULT_OPTIONS, **dict(options)}
    unknown = sorted(k for k in merged if k not in known)
    if unknown:
        raise InputError(f"unknown Clarabel settings {unknown}; Clarabel's settings are {sorted(known)}")
    for k, v in merged.items():
        default = known[k]
        ok: bool
        if isinstance(default, bool):
            ok = isinstance(v, (bool, np.bool_))
            v = bool(v) if ok else v
        elif isinstance(default, int):
            ok = isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
            v = int(v) if ok else v
        elif isinstance(default, float):
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
            v = float(v) if ok else v
        elif isinstance(default, str):
            ok = isinstance(v, str)
        else:
            ok = True
        if not ok:
            raise InputError(f"Clarabel setting {k!r} must be of type {type(default).__name__}, "
                             f"got {type(v).__name__} {v!r}")
        try:
            setattr(settings, k, v)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"Clarabel setting {k!r} refused the value {v!r}: {exc}") from exc
    return settings


def clarabel_cones(data: ConicData) -> list[Any]:
    """The reduction's cones as Clarabel cone objects, in row order."""
    import clarabel

    make = {"zero": clarabel.ZeroConeT, "nonnegative": clarabel.NonnegativeConeT,
            "soc": clarabel.SecondOrderConeT, "psd": clarabel.PSDTriangleConeT}
    return [make[c.kind](c.dim) for c in data.cones]


class ClarabelBackend(Backend):
    """Clarabel (interior point for conic programs) on the conic reduction of a convex formulation.

    Options are Clarabel ``DefaultSettings`` attributes (``{"max_iter": 200, "tol_gap_abs": 1e-9}``);
    unknown names and wrong types raise :class:`~crident.errors.InputError`.
    """

    name = "clarabel"
    accepts_text = ("convex formulations (structure term 'convex', checked on the graph): affine constraints, "
                    "second-order and PSD cones, a linear or convex quadratic objective (e.g. peak minimisation "
                    "over snow-line amplitudes with fixed phases)")

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        return convex_accepts(formulation)

    def check_options(self, options: dict[str, Any]) -> None:
        clarabel_settings(options)

    def compile_parametric(self, problem: Any, options: dict[str, Any]) -> Any:
        """One ``DefaultSolver`` updated in place per solve (:class:`crident.solvers.parametric.ClarabelParametric`)."""
        from crident.solvers.parametric import ClarabelParametric

        return ClarabelParametric(problem, options)

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        import clarabel

        settings = clarabel_settings(options)
        data = conic_reduction(formulation)
        t0 = time.perf_counter()
        P = sp.triu(data.P, format="csc")
        with interrupt.deferred("clarabel solve"):  # the callback polls the flag once per iteration
            try:
                solver = clarabel.DefaultSolver(P, data.q, data.A.tocsc(), data.b, clarabel_cones(data), settings)
            except Exception as exc:  # Clarabel checks the values of its settings here ("Bad settings: ...")
                if "settings" in str(exc).lower():
                    raise InputError(f"Clarabel refused the settings {sorted(options)}: {exc}") from exc
                raise
            solver.set_termination_callback(interrupt.stop_requested)
            sol = solver.solve()
        st = str(sol.status)
        interrupt.after_solve(st, "clarabel solve")  # CallbackTerminated: a user stop (also outside a guard)
        status = CLARABEL_STATUS.get(st, "failed")
        x = np.asarray(sol.x, dtype=float).reshape(-1)
        if x.size != data.n or not np.all(np.isfinite(x)):
            x = np.full(data.n, np.nan)
        message = f"Clarabel status {st}"
        if status not in ("optimal", "acceptable"):
            message += f" (primal residual {sol.r_prim:.3g}, dual residual {sol.r_dual:.3g}; values: Clarabel's " \
                       "last iterate)"
        return RawSolution(
            values=data.unpack(x),
            status=status,
            iterations=int(sol.iterations),
            seconds=time.perf_counter() - t0,
            message=message,
            stats={"clarabel_status": st, "objective": float(sol.obj_val) + data.offset,
                   "solve_time": float(sol.solve_time), "cones": len(data.cones), "rows": data.m},
        )
