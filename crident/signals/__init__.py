"""Signals: frequency grids, spectrum layouts, synthesis, PRBS, design guidelines and metrics.

Layouts (:mod:`~crident.signals.layouts`) are plain data (:class:`Layout` of :class:`Line`) listing per
channel the lines, their role and coefficients; :func:`synthesize` turns a layout with phases into one
exact period of the time signals.  Guidelines (:mod:`~crident.signals.guidelines`) turn prior knowledge
(time constants, alpha, beta) into a design (ns, T, Ns, ...) with a report of every inequality.
"""

from crident.signals.gamma import gamma_range, low_gain_direction, output_gammas, scaled_direction
from crident.signals.guidelines import (
    Design,
    Inequality,
    InfeasibleDesignError,
    bandwidth,
    design,
    prbs_design,
    shifted_design,
    zippered_design,
)
from crident.signals.layout import ROLES, Layout, Line, frequency_grid, line_spectrum, synthesize_lines
from crident.signals.layouts import LAYOUTS, custom, flat, from_lines, modified_zippered, notch, shifted, zippered
from crident.signals.metrics import (
    autocorrelation,
    crest_factor,
    crest_factors,
    cross_power_spectrum,
    crosscorrelation,
    friendliness_index,
    i_eval,
    max_move,
    pips,
    power_spectrum,
    signal_metrics,
    snr_db,
)
from crident.signals.prbs import prbs_sequence, prbs_signal
from crident.signals.synthesis import (
    PHASE_NAMES,
    phases_by_name,
    random_phases,
    schroeder_phases,
    schroeder_phases_weighted,
    synthesize,
    zero_phases,
)
from crident.signals.uniformity import (
    box_uniformity,
    cell_occupancy,
    l2_star_discrepancy,
    largest_weyl_sum,
    to_unit_box,
    uniformity_metrics,
    weyl_set,
    weyl_sums,
)

__all__ = [
    "LAYOUTS",
    "PHASE_NAMES",
    "ROLES",
    "Design",
    "Inequality",
    "InfeasibleDesignError",
    "Layout",
    "Line",
    "autocorrelation",
    "bandwidth",
    "crest_factor",
    "crest_factors",
    "cross_power_spectrum",
    "crosscorrelation",
    "custom",
    "design",
    "flat",
    "from_lines",
    "frequency_grid",
    "friendliness_index",
    "gamma_range",
    "line_spectrum",
    "low_gain_direction",
    "max_move",
    "modified_zippered",
    "notch",
    "output_gammas",
    "phases_by_name",
    "pips",
    "power_spectrum",
    "prbs_design",
    "prbs_sequence",
    "prbs_signal",
    "random_phases",
    "scaled_direction",
    "schroeder_phases",
    "schroeder_phases_weighted",
    "shifted",
    "shifted_design",
    "i_eval",
    "signal_metrics",
    "snr_db",
    "synthesize",
    "synthesize_lines",
    "zero_phases",
    "zippered",
    "zippered_design",
    "cell_occupancy",
    "l2_star_discrepancy",
    "largest_weyl_sum",
    "to_unit_box",
    "box_uniformity",
    "uniformity_metrics",
    "weyl_set",
    "weyl_sums",
]
