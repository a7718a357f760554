"""crident.plants: linear MIMO plants (sums of first-order-plus-dead-time terms) and named case studies.

Main entry points: :class:`LinearPlant` (exact ZOH discretisation with fractional delays, sampled
and DFT-bin frequency responses, simulation, periodic steady state, gain analysis, python-control
conversion), the discrete MIMO :class:`ARXModel` that the estimators fit, the left MFD :class:`MFD`
(Chapter 3), and the named plants of the thesis with the registry :data:`PLANTS` / :func:`get_plant`.
"""

from .arx import ARXModel, arx_regressors
from .linear import DisturbedResponse, LinearPlant, Term, zoh_term_coefficients
from .mfd import MFD, mfd_regressor, structural_parameters, zippered_permutation
from .named import (
    PLANTS,
    get_plant,
    jacobsen_skogestad,
    model0,
    shell_ch3,
    shell_ch3_modified,
    shell_fractionator,
    siso_table10,
)
from .narx import NARXModel, NARXOrders, narx_regressors, narx_terms, table6_orders

__all__ = [
    "PLANTS",
    "ARXModel",
    "DisturbedResponse",
    "LinearPlant",
    "MFD",
    "Term",
    "get_plant",
    "jacobsen_skogestad",
    "model0",
    "shell_ch3",
    "shell_ch3_modified",
    "shell_fractionator",
    "siso_table10",
    "arx_regressors",
    "mfd_regressor",
    "structural_parameters",
    "zippered_permutation",
    "zoh_term_coefficients",
    "NARXModel",
    "NARXOrders",
    "narx_regressors",
    "narx_terms",
    "table6_orders",
]

# The Weischedel-McAvoy nonlinear distillation column (thesis Chapter 2, Section 9; Table 4).
from .column import (  # noqa: E402
    Calibration,
    DistillationColumn,
    Linearization,
    SteadyState,
    weischedel_mcavoy,
)

__all__ += ["Calibration", "DistillationColumn", "Linearization", "SteadyState", "weischedel_mcavoy"]
