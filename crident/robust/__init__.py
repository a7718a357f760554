"""Robust analysis: uncertainty bounds from identification data (:mod:`crident.robust.uncertainty`) and the
robustness conditions (:mod:`crident.robust.conditions`), thesis Chapter 4."""

from crident.robust.uncertainty import (
    UncertaintyBound,
    arx_bounds,
    check_level,
    circle_radius,
    etfe_bounds,
    fisher_quantile,
    interpolate_bounds,
    normal_quantile,
    spa_bounds,
)

__all__ = ["UncertaintyBound", "arx_bounds", "check_level", "circle_radius", "etfe_bounds", "fisher_quantile",
           "interpolate_bounds", "normal_quantile", "spa_bounds"]
