"""The structure vocabulary: what a block declares about the model it builds, and what backends check.

Every :class:`~crident.formulations.blocks.Block` declares a ``structure`` (a frozenset of the terms
below) describing the part of the model it adds.  :attr:`Formulation.structure
<crident.formulations.core.Formulation.structure>` combines them, and a backend's ``accepts`` checks the
combined set and names the missing or offending term in its reason.  A backend never recognises block
classes.

Terms a block declares about itself
-----------------------------------
``SMOOTH``
    Every expression the block adds is twice continuously differentiable in the decision variables
    (an NLP solver such as Ipopt can take it).  Conic constraints (second-order, PSD) are not smooth.
``LINEAR``
    The signals the block publishes and the constraints it adds are affine in the decision variables.
``QUADRATIC_OBJECTIVE``
    The block sets an objective that is linear or convex quadratic in the decision variables.
``CONIC_ZERO``, ``CONIC_NONNEGATIVE``, ``CONIC_SOC``, ``CONIC_PSD``
    The cones of the constraints the block adds: equalities, inequalities, second-order cones
    (``||x|| <= t``), positive semidefinite matrices.
``MINMAX``
    The block's objective is a min-max over a target set: ``min t`` with ``|x_c(k)| <= t * scale_c`` over
    named (signal, channel) targets (the crest-factor epigraph (2.119)-(2.120)).  Such a block has a
    ``targets`` attribute (signal names) and ``channels`` (``None`` for all channels).
``CREST_FACTOR``
    The min-max scales are the rms of each target: the objective is the crest factor (not the peak).
``OBJECTIVE``
    The block sets the model's objective (every formulation has exactly one such block).
``FIXED_POWER``
    The block publishes signals whose power (rms per channel) does not depend on the decision variables.
``LINE_COEFFICIENTS``
    The block publishes signals in per-line coefficient form (each channel a sum of cosines on known
    lines with coefficients linear in one shared vector ``w``; see ``SignalInfo.lines``).
``LIMITS``
    The block adds inequality limits on signals (amplitude, move size).
``PREDICTOR``
    The block publishes signals computed from other signals (a plant, a recursion, a closed loop).
``LEAST_SQUARES``
    The block's objective is the sum of squares of the entries of a signal it publishes, affine in the
    decision variables (a residual); the block names it in its ``residual`` attribute, so a closed-form
    backend can factor the residual's Jacobian instead of forming the normal equations.
``LINEAR_RESIDUAL``
    With ``LEAST_SQUARES``: the block also holds its residual as constant matrices, ``r = A x - b``, and
    gives them by its ``linear_residual()`` method (a
    :class:`~crident.formulations.residual.LinearResidual`), so a backend reads ``A`` and ``b`` without
    building any symbolic graph (:func:`~crident.formulations.residual.explicit_residual` says when the
    whole model is that residual).

A formulation is *convex* (``CONVEX``, derived, never declared) when every block is ``LINEAR`` except
objective blocks that are ``QUADRATIC_OBJECTIVE`` and blocks whose only nonlinearity is a declared cone.
"""

from __future__ import annotations

SMOOTH = "smooth"
LINEAR = "linear"
QUADRATIC_OBJECTIVE = "quadratic-objective"
CONIC_ZERO = "cone:zero"
CONIC_NONNEGATIVE = "cone:nonnegative"
CONIC_SOC = "cone:soc"
CONIC_PSD = "cone:psd"
MINMAX = "min-max"
CREST_FACTOR = "crest-factor"
OBJECTIVE = "objective"
FIXED_POWER = "fixed-power"
LINE_COEFFICIENTS = "line-coefficients"
LIMITS = "limits"
PREDICTOR = "predictor"
LEAST_SQUARES = "least-squares"
LINEAR_RESIDUAL = "linear-residual"
CONVEX = "convex"

VOCABULARY: dict[str, str] = {
    SMOOTH: "every expression is twice differentiable in the decision variables",
    LINEAR: "published signals and constraints are affine in the decision variables",
    QUADRATIC_OBJECTIVE: "the objective is linear or convex quadratic",
    CONIC_ZERO: "equality constraints",
    CONIC_NONNEGATIVE: "inequality constraints",
    CONIC_SOC: "second-order cone constraints ||x|| <= t",
    CONIC_PSD: "positive semidefinite matrix constraints",
    MINMAX: "a min-max objective over a target set of (signal, channel)",
    CREST_FACTOR: "the min-max is scaled by the rms of each target (a crest factor)",
    OBJECTIVE: "the block sets the objective of the model",
    FIXED_POWER: "signals whose power does not depend on the decision variables",
    LINE_COEFFICIENTS: "signals in per-line coefficient form",
    LIMITS: "inequality limits on signals",
    PREDICTOR: "signals computed from other signals",
    LEAST_SQUARES: "the objective is the sum of squares of an affine residual signal the block names",
    LINEAR_RESIDUAL: "the least-squares residual is held as constant matrices r = A x - b (linear_residual())",
    CONVEX: "derived: affine constraints, conic cones and a linear or convex quadratic objective",
}
"""Every term with a one-line meaning (``accepts`` reasons and the docs quote these)."""


def describe(term: str) -> str:
    """The one-line meaning of a vocabulary term (a ``KeyError`` names the known terms)."""
    if term not in VOCABULARY:
        raise KeyError(f"unknown structure term {term!r}; known: {sorted(VOCABULARY)}")
    return VOCABULARY[term]
