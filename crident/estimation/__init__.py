"""crident.estimation: estimators that solve through the solver registry (above ``crident.solvers``).

:class:`ARX` fits a MIMO ARX model by least squares as a formulation (the
:class:`~crident.formulations.LeastSquares` block) through any backend that accepts it (``lstsq`` by
default; ``clarabel`` and ``cvxpy`` agree).  :func:`run_experiment` runs several cycles of a periodic
input (or, with a controller, reference) on a plant, skips the first and adds measurement noise at a prescribed
SNR per output; it returns a :class:`crident.record.ExperimentRecord`.  The
fitted models are plain :class:`crident.plants.ARXModel` objects.  :class:`MFDFit` fits a left
:class:`crident.plants.MFD` to a frequency response by the equation-error weighted least squares of Chapter 3;
:func:`crpe_fit` (module :mod:`crident.estimation.crpe`) is the control-relevant fit of Sections 3-6: the
Kronecker weighted least squares (3.63)-(3.68), the SK iteration, Gauss-Newton and the weights (3.56)-(3.57).
:class:`MoDModel` is the Model-on-Demand NARX estimator of Chapter 5 (local polynomial regression with an
adaptive bandwidth, :class:`LocalPolynomial`); it is closed form and does not go through the registry.
"""

from crident.estimation.arx import ARX
from crident.estimation.crpe import (
    CRPEResult,
    IterationResult,
    KroneckerProblem,
    control_relevant_weights,
    crpe_fit,
    gauss_newton,
    kronecker_problem,
    output_error_jacobian,
    sk_iterations,
    spectral_radius,
    weighted_output_error,
)
from crident.estimation.experiment import run_experiment
from crident.estimation.mfd import MFDFit, MFDProblem, SKResult, mfd_problem, sanathanan_koerner
from crident.estimation.mod import (
    LocalEstimate,
    LocalPolynomial,
    MoDModel,
    lagged_regressors,
    percent_unexplained_variance,
)
from crident.estimation.narx import NARX

__all__ = ["ARX", "CRPEResult", "IterationResult", "KroneckerProblem", "MFDFit", "MFDProblem",
           "SKResult", "control_relevant_weights", "crpe_fit", "gauss_newton", "kronecker_problem", "mfd_problem",
           "output_error_jacobian", "run_experiment", "sanathanan_koerner", "sk_iterations", "spectral_radius",
           "weighted_output_error",
           "LocalEstimate", "LocalPolynomial", "MoDModel", "lagged_regressors", "percent_unexplained_variance",
           "NARX"]
