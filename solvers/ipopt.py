"""The ``ipopt`` backend: CasADi ``nlpsol("ipopt")`` on the model's expression graph.

Derivatives are exact (CasADi's algorithmic differentiation).  The compiled solver is kept in the
solver-side cache (:mod:`crident.solvers.cache`, keyed on the formulation's fingerprint and the
options), so a multistart builds the graph once and a model changed after a solve is built again.

Reliability
-----------
Options
    :func:`check_nlpsol_options` refuses, before any build, an option CasADi's ``nlpsol`` or Ipopt does
    not know and a value of the wrong type (:class:`~crident.errors.InputError` naming the option); the
    types of Ipopt's options are read from Ipopt itself (:func:`ipopt_option_kind`), the values (ranges,
    valid settings) are checked by constructing the solver of a one-variable problem.
Memory
    Before building, :func:`~crident.formulations.core.check_build_memory` refuses a model whose
    estimated build memory exceeds the budget (the crident option ``memory_budget`` in bytes, not passed
    to ``nlpsol``; default ``$CRIDENT_MEMORY_BUDGET`` or 2 GiB), advising ``solver="polya"``.
Threads
    MUMPS calls the OpenBLAS bundled with CasADi (``libcasadi-tp-openblas``), which starts a thread per
    core; under MUMPS those threads spin (sys time half the user time, ``benchmarks/results_large.md``:
    7.5 s -> 5.5 s wall at Ns = 316 with one thread, the same iterations).  The first compilation of the
    ``ipopt`` or ``pyomo`` backend in a process sets that library's thread count to 1
    (:func:`limit_casadi_blas_threads`), unless ``OPENBLAS_NUM_THREADS`` is set in the environment (then
    the user's choice stands).  numpy's own BLAS is a different library and is not touched.  Measured
    on ``benchmarks/bench_large.py``'s problem at Ns = 316 (one start, 117 iterations either way, load
    4.5 on 2 cores): the solve took user 8.3 s + sys 3.4 s with the default threads, user 6.8 s + sys
    0.5 s with the limit (``OPENBLAS_NUM_THREADS=1``: user 6.4 s + sys 0.7 s).
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import io
import os
import re
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations.algebra import CasadiOps, Context, VariableVector, constraint_bounds
from crident.formulations.core import Formulation, check_build_memory
from crident.solvers.base import Backend, RawSolution

from crident.errors import InputError, require_int
from crident.signals.limits import memory_budget

IPOPT_STATUS = {
    "Solve_Succeeded": "optimal",
    "Solved_To_Acceptable_Level": "acceptable",
    "Infeasible_Problem_Detected": "infeasible",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "max_iter",
    "Maximum_WallTime_Exceeded": "max_iter",
}

DEFAULT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-8,
    "ipopt.constr_viol_tol": 1e-8,
    "ipopt.max_iter": 3000,
    "ipopt.mu_strategy": "adaptive",
}
"""Options the ``ipopt`` backend starts from (a user's ``options`` override them).  The adaptive
barrier update is the default: on Table 2 case 3 it takes 1.8 s and 138 iterations per start where
Ipopt's own monotone default takes 5-8 s and 390-620 iterations, and over relaxed Pólya starts it
also ended at lower crest factors (``benchmarks/results_solvers.md``)."""

WARM_START_OPTIONS: dict[str, Any] = {
    "ipopt.mu_strategy": "monotone",
    "ipopt.mu_init": 1e-8,
    "ipopt.bound_push": 1e-8,
    "ipopt.bound_frac": 1e-8,
}
"""Options for a warm start from a point that is already (nearly) optimal, e.g. polishing a Pólya
design: a small fixed barrier parameter and bound pushes keep Ipopt near the start.  (The adaptive
update ignores ``mu_init`` in effect and may wander off to another local optimum.)"""


CRIDENT_OPTIONS = ("memory_budget",)
"""Options the ``ipopt`` and ``pyomo`` backends take themselves (never passed to ``nlpsol``):
``memory_budget`` (bytes, > 0) of :func:`~crident.formulations.core.check_build_memory`."""


# ------------------------------------------------------------------------------ OpenBLAS threads
_BLAS: dict[str, Any] = {}
_BLAS_LOCK = threading.Lock()


def casadi_openblas() -> str | None:
    """Path of the OpenBLAS library bundled with CasADi that its Ipopt and MUMPS load, or None.

    The wheel ships ``libcasadi-tp-openblas.so``, ``.so.0`` and ``.so.0.3`` as three separate files (no
    symlinks); Ipopt and MUMPS need the soname ``libcasadi-tp-openblas.so.0``, so that is the copy whose
    thread count matters (setting it on ``.so`` changes a copy nothing uses: measured, the sys time of
    a Table 2 case 3 start stayed at 3.6 s)."""
    import casadi

    folder = os.path.dirname(casadi.__file__)
    names = glob.glob(os.path.join(folder, "libcasadi-tp-openblas*"))
    if not names:
        return None
    return min(names, key=lambda n: (not n.endswith(".so.0"), len(n)))


def limit_casadi_blas_threads(threads: int = 1, force: bool = False) -> dict[str, Any]:
    """Set the thread count of CasADi's bundled OpenBLAS (the BLAS of its MUMPS) once per process.

    Called by the ``ipopt`` and ``pyomo`` backends when they first compile.  The setting is
    process-global and applies to CasADi's own OpenBLAS only (numpy's BLAS is another library).

    Parameters
    ----------
    threads : int
        Thread count to set (>= 1; default 1: the threads spin under MUMPS).
    force : bool
        Set it again even when done before in this process (the first call's report is otherwise
        returned unchanged).

    Returns
    -------
    dict
        What was done: ``"threads"`` (the count set, or ``None`` when nothing was set), ``"previous"``
        (``openblas_get_num_threads()`` before, or ``None``), ``"library"`` (the path or ``None``) and
        ``"reason"`` (``"set"``, ``"OPENBLAS_NUM_THREADS is set"`` when the environment variable is set:
        the user's choice is kept, or why the library could not be used).
    """
    require_int("threads", threads, 1)
    with _BLAS_LOCK:
        if _BLAS and not force:
            return dict(_BLAS)
        report: dict[str, Any] = {"threads": None, "previous": None, "library": None, "reason": ""}
        env = os.environ.get("OPENBLAS_NUM_THREADS")
        if env is not None:
            report["reason"] = f"OPENBLAS_NUM_THREADS is set ({env!r}): left to the environment"
        else:
            path = casadi_openblas()
            report["library"] = path
            try:
                if path is None:
                    raise OSError("no libcasadi-tp-openblas next to casadi")
                lib = ctypes.CDLL(path)
                lib.openblas_get_num_threads.restype = ctypes.c_int
                report["previous"] = int(lib.openblas_get_num_threads())
                lib.openblas_set_num_threads(ctypes.c_int(int(threads)))
                report["threads"] = int(lib.openblas_get_num_threads())
                report["reason"] = "set"
            except (OSError, AttributeError) as exc:  # another CasADi build: nothing to do
                report["reason"] = f"not set: {exc}"
        _BLAS.clear()
        _BLAS.update(report)
        return dict(report)


# ------------------------------------------------------------------------------ option checks
_KINDS: dict[str, str | None] = {}
_CHECKED: dict[str, None] = {}
_OPT_LOCK = threading.RLock()


def _probe(opts: dict[str, Any], plugin: str = "ipopt") -> str:
    """Construct ``nlpsol(plugin)`` of a one-variable problem with ``opts``; ``""`` when it constructs,
    else CasADi's error and what Ipopt printed, cleaned of source paths."""
    import casadi as ca

    x = ca.MX.sym("x")
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            ca.nlpsol("crident_option_probe", plugin, {"x": x, "f": x * x}, opts)
    except RuntimeError as exc:
        lines = [re.sub(r"^\.*/?[\w/.-]*\.(cpp|hpp):\d+:\s*", "", ln).strip()
                 for ln in (str(exc) + "\n" + out.getvalue()).splitlines()]
        keep = [ln for ln in lines if ln and not ln.startswith(("Error calling", "###", "Category:"))]
        return "; ".join(dict.fromkeys(keep))[:600] or "refused"
    return ""


def ipopt_option_kind(name: str) -> str | None:
    """The type of Ipopt's option ``name``: ``"integer"``, ``"real"`` or ``"string"``, or ``None`` when
    Ipopt has no such option.

    Read from Ipopt itself (cached): CasADi converts each ``ipopt.*`` value to the type Ipopt registered
    for it, so a probe with a value of no Ipopt type (a dict) fails with the option's type named.
    """
    with _OPT_LOCK:
        if name not in _KINDS:
            err = _probe({"ipopt": {name: {"crident": 1}}, "print_time": False})
            kind = None
            for key, k in (("is_int()", "integer"), ("is_double()", "real"), ("is_string()", "string")):
                if key in err:
                    kind = k
            _KINDS[name] = kind
        return _KINDS[name]


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) and v == v


_CASADI_TYPES = {
    "OT_BOOL": ("True or False", lambda v: isinstance(v, (bool, np.bool_)) or (_is_int(v) and v in (0, 1))),
    "OT_INT": ("an integer", _is_int),
    "OT_DOUBLE": ("a real number", _is_real),
    "OT_STRING": ("a string", lambda v: isinstance(v, str)),
    "OT_DICT": ("a dict", lambda v: isinstance(v, dict)),
}
_IPOPT_TYPES = {"integer": ("an integer", _is_int), "real": ("a real number (not NaN)", _is_real),
                "string": ("a string", lambda v: isinstance(v, str))}


def split_options(options: dict[str, Any] | None) -> tuple[dict[str, Any], Any]:
    """``(nlpsol options, memory budget)``: the options without :data:`CRIDENT_OPTIONS`, and the
    ``memory_budget`` (``None`` when not given).

    An ``"ipopt"`` dict (``{"ipopt": {"max_iter": 5}}``, as a TOML dotted key ``ipopt.max_iter = 5``
    reads) is flattened to ``"ipopt.max_iter"`` keys: CasADi lets a flat key (a default of
    :data:`DEFAULT_OPTIONS`) override the same option given in the dict.
    """
    opts: dict[str, Any] = {}
    for k, v in dict(options or {}).items():
        if k == "ipopt" and isinstance(v, dict):
            opts.update({f"ipopt.{sub}": vv for sub, vv in v.items()})
        else:
            opts[k] = v
    return opts, opts.pop("memory_budget", None)


def check_budget_option(budget: Any) -> int | None:
    """The ``memory_budget`` option in bytes (``None`` when not given: the default budget applies).

    Raises
    ------
    InputError
        When it is not a finite number > 0.
    """
    if budget is None:
        return None
    if isinstance(budget, (bool, np.bool_)) or not _is_real(budget) or not np.isfinite(budget) or not budget > 0:
        raise InputError(f"options['memory_budget'] must be a number of bytes > 0, got {budget!r}")
    return memory_budget(budget)


def check_memory(formulation: Formulation, realisation: str, budget: Any = None) -> int:
    """:func:`~crident.formulations.core.check_build_memory` before a backend builds ``formulation``
    in ``realisation`` (``"casadi"`` or ``"pyomo"``), with the solver option to raise the budget named in
    the refusal.

    Parameters
    ----------
    budget : float, optional
        The ``memory_budget`` option (bytes, > 0); default ``$CRIDENT_MEMORY_BUDGET`` or 2 GiB.

    Returns
    -------
    int
        The estimated bytes, when within the budget.

    Raises
    ------
    InputError
        The estimate exceeds the budget (the message gives both, and advises ``solver="polya"``).
    """
    try:
        return check_build_memory(formulation, realisation, check_budget_option(budget))
    except InputError as exc:
        if "memory budget" not in str(exc):
            raise
        raise InputError(f"{exc}; through solve(), the budget is the backend option "
                         "options={'memory_budget': bytes}") from None


def check_nlpsol_options(options: dict[str, Any], backend: str = "ipopt", plugin: str = "ipopt") -> None:
    """Refuse options ``nlpsol(plugin)`` or Ipopt would refuse or misread, naming the option.

    Checks, in order: the keys are strings; ``memory_budget`` (:data:`CRIDENT_OPTIONS`) is a number
    > 0; every ``"ipopt.<name>"`` key (and every key of an ``"ipopt"`` dict) is an option of Ipopt
    (:func:`ipopt_option_kind`) with a value of its type (an integer for an integer option: ``1.5`` would
    be truncated; a real number, not NaN; a string); every other key is an ``nlpsol`` option of CasADi
    (``casadi.nlpsol_option_type``) with a value of its type; finally, the whole set (over
    :data:`DEFAULT_OPTIONS`) constructs the solver of a one-variable problem (Ipopt's ranges and valid
    settings).  Sets that passed are remembered.

    Raises
    ------
    InputError
        ``options[<name>]: ...`` with the rule and, for Ipopt's own refusals, Ipopt's explanation.
    """
    import casadi as ca
    from crident.solvers.cache import options_key

    if not isinstance(options, dict):
        raise InputError(f"options must be a dict, got {type(options).__name__}")
    bad = [k for k in options if not isinstance(k, str)]
    if bad:
        raise InputError(f"options keys must be strings (option names), got {bad!r}")
    opts, budget = split_options(options)
    check_budget_option(budget)
    with _OPT_LOCK:
        key = f"{plugin}:{options_key(opts)}"
        if key in _CHECKED:
            return
    flat = [(k, k[len("ipopt."):] if k.startswith("ipopt.") else "", v) for k, v in opts.items()]
    for shown, ip, v in flat:  # (option as named, Ipopt's name or "", value)
        if ip:
            kind = ipopt_option_kind(ip)
            if kind is None:
                raise InputError(f"options[{shown!r}]: Ipopt has no option {ip!r} (the {backend} backend passes "
                                 "'ipopt.<name>' options to Ipopt; see Ipopt's options reference)")
            what, ok = _IPOPT_TYPES[kind]
        else:
            try:
                t = ca.nlpsol_option_type(plugin, shown)
            except RuntimeError:
                raise InputError(f"options[{shown!r}]: not an option of CasADi's nlpsol('{plugin}') nor of the "
                                 f"{backend} backend (its own: {list(CRIDENT_OPTIONS)}; Ipopt's options are "
                                 "named 'ipopt.<name>')") from None
            what, ok = _CASADI_TYPES.get(t, ("", lambda v: True))
        if what and not ok(v):
            raise InputError(f"options[{shown!r}] must be {what}, got {type(v).__name__} {v!r}")
    merged = {**DEFAULT_OPTIONS, **opts}
    err = _probe(merged, plugin)
    if err:
        culprits = [(k, e) for k in opts if (e := _probe({**DEFAULT_OPTIONS, k: opts[k]}, plugin))]
        if culprits:
            raise InputError("; ".join(f"options[{k!r}] = {opts[k]!r} refused: {e}" for k, e in culprits))
        raise InputError(f"options {sorted(opts)} refused together by CasADi/Ipopt: {err}")
    with _OPT_LOCK:
        _CHECKED[key] = None


def ipopt_status(return_status: str, success: bool) -> str:
    """Normalised status of an Ipopt return status (see :data:`crident.solvers.base.STATUSES`)."""
    if return_status in IPOPT_STATUS:
        return IPOPT_STATUS[return_status]
    return "optimal" if success else "failed"


def smooth_reason(formulation: Formulation) -> tuple[bool, str]:
    """``(True, "")`` when every block of ``formulation`` declares the ``smooth`` structure term (an NLP
    backend can take it), else ``(False, reason)`` naming the blocks that do not."""
    from crident.formulations import structure as S

    rough = [b.name for b in formulation.blocks if S.SMOOTH not in b.structure]
    if rough:
        return False, (f"blocks {rough} are not '{S.SMOOTH}' ({S.describe(S.SMOOTH)}), e.g. they add "
                       "second-order or PSD cones: use a conic backend (clarabel, cvxpy)")
    return True, ""


class FlatVector:
    """The map between the flat vector of a compiled problem and the named variables (shared by the
    compiled problems of the CasADi backends): ``lbx``/``ubx`` bounds, ``pack``/``unpack``.

    A subclass has a ``vector`` attribute, a :class:`~crident.formulations.algebra.VariableVector`.
    """

    vector: VariableVector

    @property
    def lbx(self) -> np.ndarray:
        """Lower bounds of the flat vector, shape ``(n,)``."""
        return self.vector.lbx

    @property
    def ubx(self) -> np.ndarray:
        """Upper bounds of the flat vector, shape ``(n,)``."""
        return self.vector.ubx

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The flat vector ``(n,)`` of named values."""
        return self.vector.pack(values)

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The named values of a flat vector ``(n,)``."""
        return self.vector.unpack(x)


@dataclass
class CompiledNLP(FlatVector):
    """A CasADi NLP with its bounds and the map between the flat vector and named variables."""

    solver: Any
    vector: VariableVector
    lbg: np.ndarray
    ubg: np.ndarray
    ctx: Context
    build_seconds: float


def compile_casadi(formulation: Formulation, options: dict[str, Any] | None = None,
                   plugin: str = "ipopt") -> CompiledNLP:
    """Build the formulation into CasADi and create the ``nlpsol`` (cached per fingerprint and option
    set, see :func:`compiled_nlp`)."""
    return compiled_nlp(formulation, options, plugin)[0]


def compiled_nlp(formulation: Formulation, options: dict[str, Any] | None = None,
                 plugin: str = "ipopt") -> tuple[CompiledNLP, float]:
    """The cached CasADi NLP of ``formulation`` and the seconds spent compiling it in this call (0.0
    when it came from the cache of :mod:`crident.solvers.cache`)."""
    from crident.solvers.cache import compiled

    user, budget = split_options(options)
    opts = {**DEFAULT_OPTIONS, **user}
    key = opts if budget is None else {**opts, "memory_budget": budget}
    return compiled(formulation, f"casadi-{plugin}", key, lambda: _build_casadi(formulation, opts, plugin, budget))


def nlpsol(name: str, plugin: str, nlp: dict[str, Any], opts: dict[str, Any], backend: str = "ipopt") -> Any:
    """``casadi.nlpsol(name, plugin, nlp, opts)``, with CasADi's option errors raised as an
    :class:`~crident.errors.InputError` naming the option (:func:`check_nlpsol_options`), and CasADi's
    OpenBLAS limited to one thread on first use (:func:`limit_casadi_blas_threads`)."""
    import casadi as ca

    limit_casadi_blas_threads()
    try:
        return ca.nlpsol(name, plugin, nlp, opts)
    except RuntimeError:
        user = {k: v for k, v in opts.items() if k not in DEFAULT_OPTIONS or DEFAULT_OPTIONS[k] != v}
        check_nlpsol_options(user, backend, plugin)  # raises an InputError when an option is to blame
        raise


def _build_casadi(formulation: Formulation, opts: dict[str, Any], plugin: str, budget: Any = None) -> CompiledNLP:
    import casadi as ca

    check_memory(formulation, "casadi", budget)
    t0 = time.perf_counter()
    ctx = formulation.build(CasadiOps("MX"))
    vec = VariableVector.of(ctx)
    g = ca.vertcat(*[c.lhs for c in ctx.constraints]) if ctx.constraints else ca.MX(0, 1)
    lbg, ubg = constraint_bounds(ctx)
    nlp = {"x": ca.vertcat(*vec.exprs), "f": ctx.objective, "g": g}
    solver = nlpsol("crident_nlp", plugin, nlp, opts)
    return CompiledNLP(solver, vec, lbg, ubg, ctx, time.perf_counter() - t0)


def json_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """The scalar entries (numbers, strings, booleans) of a backend's stats dictionary."""
    out: dict[str, Any] = {}
    for k, v in stats.items():
        if isinstance(v, (bool, str)):
            out[str(k)] = v
        elif isinstance(v, (int, float, np.integer, np.floating)):
            out[str(k)] = v.item() if isinstance(v, np.generic) else v
    return out


class SmoothBackend(Backend):
    """Base of the backends on the smooth NLP (``ipopt``, ``pyomo``, ``slsqp``): they accept any
    formulation whose blocks are all smooth (:func:`smooth_reason`) and check ``nlpsol``/Ipopt options
    (:func:`check_nlpsol_options`; a subclass with other options overrides :meth:`check_options`)."""

    accepts_text = "any smooth formulation (every block of crident.formulations)"

    def accepts(self, formulation: Formulation) -> tuple[bool, str]:
        return smooth_reason(formulation)

    def check_options(self, options: dict[str, Any]) -> None:
        check_nlpsol_options(options, self.name)


class IpoptBackend(SmoothBackend):
    """Ipopt through CasADi ``nlpsol`` with exact derivatives.

    Options are passed to ``nlpsol`` as given (``"ipopt.max_iter"``, ``"ipopt.tol"``, ``"expand"``...);
    defaults: :data:`DEFAULT_OPTIONS`.  Unknown names and wrong types are refused
    (:func:`check_nlpsol_options`); ``memory_budget`` (bytes) sets the build memory budget.
    """

    name = "ipopt"

    def solve_once(self, formulation: Formulation, x0: dict[str, np.ndarray],
                   options: dict[str, Any]) -> RawSolution:
        comp, csecs = compiled_nlp(formulation, options)
        t0 = time.perf_counter()
        sol = comp.solver(x0=comp.pack(x0), lbx=comp.lbx, ubx=comp.ubx, lbg=comp.lbg, ubg=comp.ubg)
        secs = time.perf_counter() - t0
        st = comp.solver.stats()
        rs = str(st.get("return_status", ""))
        return RawSolution(
            values=comp.unpack(np.asarray(sol["x"]).reshape(-1)),
            status=ipopt_status(rs, bool(st.get("success", False))),
            iterations=int(st.get("iter_count", 0)),
            seconds=secs,
            message=rs,
            stats=json_stats(st),
            compile_seconds=csecs,
        )
