"""Named constructors for the thesis' design problems (Section 8.3 of Chapter 2)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from crident.formulations.blocks import (
    AmplitudeLimit,
    Block,
    ClosedLoop,
    CrestFactor,
    LinearSteadyState,
    MoveLimit,
    Multisine,
)
from crident.formulations.core import Formulation

from crident.errors import InputError
from crident.signals.layout import Layout


def _limits(
    max_du: float | Sequence[float] | None = None,
    max_abs_u: float | Sequence[float] | None = None,
    max_dy: float | Sequence[float] | None = None,
    max_abs_y: float | Sequence[float] | None = None,
) -> list[Block]:
    out: list[Block] = []
    if max_du is not None:
        out.append(MoveLimit("u", max_du))
    if max_abs_u is not None:
        out.append(AmplitudeLimit("u", max_abs=max_abs_u))
    if max_dy is not None:
        out.append(MoveLimit("y", max_dy))
    if max_abs_y is not None:
        out.append(AmplitudeLimit("y", max_abs=max_abs_y))
    return out


def min_cf_u(layout: Layout, plant: Any | None = None, free: str = "phases", aggregate: str = "max",
             **limits: Any) -> Formulation:
    """min max_j CF(u_j) (2.123) subject to optional limits (2.124)-(2.125).

    Parameters
    ----------
    layout : Layout
        The input spectrum layout.
    plant : object, optional
        A plant with ``line_response``; when given, ``y`` is published (and may be limited) too.
    free : str
        Decision variables of the :class:`Multisine` block.
    aggregate : {"max", "sum"}
        Min-max over channels (thesis) or the sum of per-channel crest factors.
    **limits
        ``max_du``, ``max_abs_u``, ``max_dy``, ``max_abs_y`` (scalars or one per channel).
    """
    outputs = [LinearSteadyState(plant)] if plant is not None else []
    if plant is None and (limits.get("max_dy") is not None or limits.get("max_abs_y") is not None):
        raise InputError("limits on y (max_dy, max_abs_y) need a plant (plant=...)")
    return Formulation(Multisine(layout, free=free), outputs, CrestFactor(("u",), aggregate=aggregate),
                       _limits(**limits), name="min CF(u)")


def min_cf_y(layout: Layout, plant: Any, free: str = "phases", aggregate: str = "max", lift: bool | None = None,
             **limits: Any) -> Formulation:
    """min max_z CF(y_z) (2.126) subject to (2.124)-(2.125), (2.127)-(2.128)."""
    return Formulation(Multisine(layout, free=free), [LinearSteadyState(plant)],
                       CrestFactor(("y",), aggregate=aggregate), _limits(**limits), name="min CF(y)",
                       lift=lift)


def min_max_cf(layout: Layout, plant: Any, free: str = "phases", lift: bool | None = None,
               **limits: Any) -> Formulation:
    """min max_{j,z} {CF(u_j), CF(y_z)} (2.129) subject to (2.124)-(2.125), (2.127)-(2.128)."""
    return Formulation(Multisine(layout, free=free), [LinearSteadyState(plant)],
                       CrestFactor(("u", "y"), aggregate="max"), _limits(**limits),
                       name="min max(CF(u), CF(y))", lift=lift)


def closed_loop_min_max_cf(layout: Layout, plant: Any, controller: Any, decoupler: Any | None = None,
                           lift: bool | None = None, **limits: Any) -> Formulation:
    """min max_{j,z} {CF(u_j), CF(y_z)} of a closed loop ((2.130)-(2.131)): the multisine is the reference
    ``r`` and ``u``, ``y`` are the loop's periodic steady state under ``controller`` (and ``decoupler``).

    Parameters
    ----------
    layout : Layout
        The reference's spectrum layout (``p`` channels, one per plant output).
    plant, controller, decoupler
        See :class:`~crident.formulations.blocks.ClosedLoop`.
    lift : bool or None
        See :class:`Formulation`.
    **limits
        ``max_du``, ``max_abs_u``, ``max_dy``, ``max_abs_y`` (scalars or one per channel).
    """
    return Formulation(blocks=[Multisine(layout, name="r"), ClosedLoop(plant, controller, decoupler),
                               CrestFactor(("u", "y")), *_limits(**limits)],
                       name="closed-loop min max(CF(u), CF(y))", lift=lift)
