"""crident.estimation: estimators that solve through the solver registry (above ``crident.solvers``).

:class:`ARX` fits a MIMO ARX model by least squares as a formulation (the
:class:`~crident.formulations.LeastSquares` block) through any backend that accepts it (``lstsq`` by
default; ``clarabel`` and ``cvxpy`` agree).  :func:`run_experiment` runs several cycles of a periodic
input on a plant, discards the first and adds measurement noise at a prescribed SNR per output.  The
fitted models are plain :class:`crident.plants.ARXModel` objects.
"""

from crident.estimation.arx import ARX
from crident.estimation.experiment import Experiment, run_experiment

__all__ = ["ARX", "Experiment", "run_experiment"]
