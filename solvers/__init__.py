"""The solver registry.

``solve(formulation, solver="auto"|name, starts=..., seed=..., options=...)`` dispatches a
:class:`crident.formulations.Formulation` to a registered backend and returns a verified
:class:`Result`.  Registered backends:

``ipopt``
    CasADi ``nlpsol("ipopt")`` on the model's expression graph, exact derivatives.
``pyomo``
    The same model as a Pyomo ``ConcreteModel`` (one ``Block`` per constraint block), solved by Ipopt
    through the ``.nl`` file read by ``casadi.NlpBuilder().import_nl``; ``backend("pyomo").build(model)``
    hands the Pyomo model to the user.
``polya``
    Guillaume et al. (1991) lp continuation with Levenberg-Marquardt steps and FFT evaluations, for
    unconstrained min CF(u).
``polya-ipopt``
    The constrained variant: p continuation with Ipopt subproblems (Section 8.2 of Chapter 2).
``clarabel``
    Convex models (LP, QP, SOCP, SDP): the sparse conic reduction of :mod:`crident.solvers.conic`, read
    once off the CasADi graph (or, for a block's explicit linear residual, straight from its matrices),
    solved by Clarabel's own API.
``cvxpy``
    The same conic reduction as a cvxpy problem (solver option ``solver=``, default CLARABEL).
``lstsq``
    Unconstrained convex quadratic models (the :class:`~crident.formulations.LeastSquares` block of an
    estimation) in closed form: QR and SVD of the block's explicit residual (no graph), else numpy's
    ``lstsq`` on the residual Jacobian of the graph; Clarabel and cvxpy are the cross-check.
``reduced-al``
    Min-max crest factors (or a Weyl discrepancy) with move and amplitude limits in the reduced space of the
    phases (:mod:`crident.solvers.reduced`: samples and gradients by FFT, closed loops and the time-domain
    stages of :mod:`crident.solvers.reduced_blocks` by adjoint passes, nothing lifted or compiled): an lp
    (log-sum-exp for Weyl rows) continuation under an augmented Lagrangian with SciPy's L-BFGS-B, then an SLP
    (targets) or SLSQP (Weyl rows) polish.
``reduced-sqp``
    The exact min-max crest factor with move and amplitude limits by sequential QP on the phases (diagonal
    Lagrangian curvature by FFT, dense interior-point QPs on the rows near the active peaks, a line search on
    the exact merit); ``solver="auto"`` picks it for the constrained crest-factor designs it covers.
``reduced-newton``
    Min-max crest factors with variable power (free snow amplitudes) and Weyl designs through the reduced
    space's time-domain stages, by sequential QP with the Lagrangian's full second-order model (exact for
    line forms and linear stages, Gauss-Newton through a NARX recursion), trust region in its metric.
``slsqp``
    SciPy's SLSQP on the same CasADi model (exact first derivatives): the baseline a user might try
    first, kept for benchmarks.

``solve()`` checks its arguments and the backend's options first (an
:class:`~crident.errors.InputError` naming the bad one) and returns a :class:`Result` whose ``ok`` is True
only for a converged, verified design; it warns (:class:`SolveWarning`) otherwise.  ``Result.signals``
are recomputed from the independent variables, the backend's own residuals kept in
``Result.solver_residuals``.

``available()`` lists the registered backends whose packages are installed (``available(details=True)``
maps every backend to ``""`` or the reason it is unavailable).  Search strategies (multistart,
relaxed-then-constrained, continuation on the limits, reweighting) are in
:mod:`crident.solvers.strategies`.
"""

from crident.solvers.base import (
    OK_STATUSES,
    STATUSES,
    Backend,
    RawSolution,
    Result,
    SolverError,
    SolveWarning,
    available,
    backend,
    check_solve_arguments,
    choose,
    register,
    register_unavailable,
    solve,
)
from crident.solvers.ipopt import DEFAULT_OPTIONS as IPOPT_DEFAULT_OPTIONS
from crident.solvers.ipopt import WARM_START_OPTIONS, IpoptBackend

register("ipopt", IpoptBackend)

try:  # optional backends register themselves when their modules import
    from crident.solvers.pyomo_backend import PyomoBackend

    register("pyomo", PyomoBackend)
except ModuleNotFoundError as exc:  # pragma: no cover
    register_unavailable("pyomo", f"cannot import: {exc}")
try:
    from crident.solvers.clarabel_backend import ClarabelBackend

    register("clarabel", ClarabelBackend)
except ModuleNotFoundError as exc:  # pragma: no cover
    register_unavailable("clarabel", f"cannot import: {exc}")
try:
    from crident.solvers.cvxpy_backend import CvxpyBackend

    register("cvxpy", CvxpyBackend)
except ModuleNotFoundError:  # pragma: no cover
    pass
try:
    from crident.solvers.polya_backend import PolyaBackend, PolyaIpoptBackend

    register("polya", PolyaBackend)
    register("polya-ipopt", PolyaIpoptBackend)
except ModuleNotFoundError as exc:  # pragma: no cover
    register_unavailable("polya", f"cannot import: {exc}")
    register_unavailable("polya-ipopt", f"cannot import: {exc}")
try:
    from crident.solvers.reduced_al import ReducedALBackend

    register("reduced-al", ReducedALBackend)
except ModuleNotFoundError as exc:  # pragma: no cover
    register_unavailable("reduced-al", f"cannot import: {exc}")
try:
    from crident.solvers.reduced_sqp import ReducedSQPBackend

    register("reduced-sqp", ReducedSQPBackend)
except ModuleNotFoundError as exc:  # pragma: no cover
    register_unavailable("reduced-sqp", f"cannot import: {exc}")
try:
    from crident.solvers.reduced_newton import ReducedNewtonBackend

    register("reduced-newton", ReducedNewtonBackend)
except ModuleNotFoundError as exc:  # pragma: no cover
    register_unavailable("reduced-newton", f"cannot import: {exc}")
from crident.solvers.lstsq_backend import LstsqBackend  # noqa: E402 - numpy and casadi, always present

register("lstsq", LstsqBackend)
try:
    from crident.solvers.slsqp import SlsqpBackend

    register("slsqp", SlsqpBackend)
except ModuleNotFoundError as exc:  # pragma: no cover
    register_unavailable("slsqp", f"cannot import: {exc}")

from crident.solvers import strategies  # noqa: E402

__all__ = [
    "IPOPT_DEFAULT_OPTIONS",
    "OK_STATUSES",
    "STATUSES",
    "WARM_START_OPTIONS",
    "Backend",
    "RawSolution",
    "Result",
    "SolveWarning",
    "SolverError",
    "available",
    "backend",
    "check_solve_arguments",
    "choose",
    "register",
    "register_unavailable",
    "solve",
    "strategies",
]
