"""crident: plant-friendly multivariable system identification.

Subpackages
-----------
crident.signals
    Frequency grids, spectrum layouts, time-signal synthesis, PRBS, design guidelines and metrics.
crident.plants
    Linear MIMO plants (sums of first-order-plus-delay terms) and the named case-study plants.
crident.systems
    One discrete state space for plants, models and controllers; the closed loop, sensitivities and LFT.
crident.formulations
    Declarative optimization models assembled from signal, predictor, objective and limit blocks.
crident.solvers
    The solver registry (Ipopt through CasADi, Pyomo, Pólya lp continuation, Clarabel).

Conventions: time in minutes, frequencies in rad/min, signals as arrays of shape ``(N, channels)``,
deviation variables, periodic move sizes.
"""

from __future__ import annotations

import os as _os

__version__ = "0.1.0"

# The subpackages ``crident.formulations``, ``crident.solvers`` and ``crident.plants`` live in the
# top-level folders ``formulations/``, ``solvers/`` and ``plants/`` of the repository (mapped by
# ``[tool.setuptools.package-dir]``).  An installed wheel has them inside ``crident/``; when the package
# is imported straight from a source checkout (for example ``python -m pytest`` in the repository, which
# puts the checkout first on ``sys.path``) we extend ``__path__`` so that the same names resolve.
_here = _os.path.dirname(_os.path.abspath(__file__))
_root = _os.path.dirname(_here)
if not _os.path.isdir(_os.path.join(_here, "formulations")) and _os.path.isfile(
    _os.path.join(_root, "formulations", "__init__.py")
):
    __path__.append(_root)  # type: ignore[name-defined]  # noqa: F821

__all__ = ["__version__"]
