"""Declarative optimization models assembled from blocks.

A :class:`Formulation` is a set of blocks connected by signal names (each block ``reads`` and
``publishes`` signals; the set is built in dependency order): a signal block that holds the decision
variables (:class:`Multisine`), predictor blocks that publish further signals
(:class:`LinearSteadyState`, :class:`Gain`, :class:`Recursion`, the composite :class:`ClosedLoop`, the
model recursions :class:`ARXPredictor` and :class:`NARXPredictor` of :mod:`crident.formulations.predictors`),
one objective block (:class:`CrestFactor`, :class:`PeakAmplitude`, :class:`LpCrestFactor`) and limit
blocks (:class:`AmplitudeLimit`, :class:`MoveLimit`); estimation is the objective block
:class:`LeastSquares`.  Every block is written once against the small
algebra of :mod:`crident.formulations.algebra`, so the same model builds into numpy (evaluation,
verification), CasADi (Ipopt) and Pyomo.
"""

from crident.formulations.algebra import (
    CasadiOps,
    Context,
    LineForm,
    NumpyOps,
    Ops,
    PyomoOps,
    SignalInfo,
)
from crident.formulations.blocks import (
    AmplitudeLimit,
    Block,
    ClosedLoop,
    Composite,
    CrestFactor,
    Gain,
    LinearSteadyState,
    LpCrestFactor,
    MoveLimit,
    Multisine,
    PeakAmplitude,
    Recursion,
)
from crident.formulations.core import Evaluation, Formulation, check_build_memory
from crident.formulations.estimation import LeastSquares
from crident.formulations.named import closed_loop_min_max_cf, min_cf_u, min_cf_y, min_max_cf
from crident.formulations.predictors import ARXPredictor, NARXPredictor
from crident.formulations.weyl import (
    CrestFactorBound,
    FromRest,
    RecursionFromRest,
    WeylDiscrepancy,
    min_cf_y_from_rest,
    weyl_design,
    weyl_feasible_start,
    weyl_feasible_starts,
    weyl_layout,
    weyl_start_points,
)

__all__ = [
    "AmplitudeLimit",
    "Block",
    "CasadiOps",
    "ClosedLoop",
    "Composite",
    "Context",
    "CrestFactor",
    "Evaluation",
    "Formulation",
    "Gain",
    "LeastSquares",
    "LineForm",
    "LinearSteadyState",
    "LpCrestFactor",
    "MoveLimit",
    "Multisine",
    "NumpyOps",
    "Ops",
    "PeakAmplitude",
    "PyomoOps",
    "Recursion",
    "SignalInfo",
    "check_build_memory",
    "closed_loop_min_max_cf",
    "min_cf_u",
    "min_cf_y",
    "min_max_cf",
    "ARXPredictor",
    "NARXPredictor",
    "CrestFactorBound",
    "FromRest",
    "RecursionFromRest",
    "WeylDiscrepancy",
    "min_cf_y_from_rest",
    "weyl_design",
    "weyl_feasible_start",
    "weyl_feasible_starts",
    "weyl_layout",
    "weyl_start_points",
]
