"""Named case-study plants of the thesis (Lee & Rivera), as :class:`~crident.plants.LinearPlant`.

All coefficients are transcribed from the thesis text; equation numbers are cited per function.
Time constants and delays are in minutes.
"""

from __future__ import annotations

from collections.abc import Callable

from crident.errors import InputError

from .linear import LinearPlant

SHELL_CH3_ELEMENTS = [  # (3.79): (K, tau, theta), [output][input]
    [(4.05, 50.0, 27.0), (1.77, 60.0, 28.0)],
    [(5.39, 50.0, 18.0), (5.72, 60.0, 14.0)],
]
SHELL_CH3_MODIFIED_DELAYS = (50.0, 60.0)
"""The plant delays of (3.81), per input column (min)."""


def model0() -> LinearPlant:
    """Highly interactive high-purity distillation column ("Model0"), thesis Eq. (2.46).

    ``P(s) = 1/(75 s + 1) [[87.8, -86.4], [108.2, -109.6]]`` (Morari and Zafiriou, 1988); its gain
    (2.47) has singular values 197.2087 and 1.3914 per (2.48).

    Returns
    -------
    LinearPlant
        2 outputs, 2 inputs, no delays.
    """
    tau = 75.0  # (2.46)
    K = [[87.8, -86.4], [108.2, -109.6]]  # (2.46)/(2.47)
    return LinearPlant([[[(k, tau, 0.0)] for k in row] for row in K], name="model0")


def shell_fractionator() -> LinearPlant:
    """2x2 Shell heavy-oil fractionator of Chapter 2, thesis Eq. (2.103), names per (2.104).

    ``y = [[1.77 e^{-28s}/(60s+1), 5.88 e^{-27s}/(50s+1)],
    [5.72 e^{-14s}/(60s+1), 6.90 e^{-15s}/(40s+1)]] u`` with outputs (top end point, side end
    point) and inputs (side draw, bottoms reflux duty); the thesis uses ``T = 4`` min.

    Returns
    -------
    LinearPlant
        2 outputs, 2 inputs, no disturbance channel (none is given with (2.103)).
    """
    elements = [  # (2.103): (K, tau, theta)
        [(1.77, 60.0, 28.0), (5.88, 50.0, 27.0)],
        [(5.72, 60.0, 14.0), (6.90, 40.0, 15.0)],
    ]
    return LinearPlant(
        elements,
        input_names=["Side Draw", "Bottoms Reflux Duty"],
        output_names=["Top End Point", "Side End Point"],
        name="shell",
    )


def _shell_ch3_disturbance() -> LinearPlant:
    # (3.79) and (3.81) share the same disturbance column; input d = upper reflux duty per (3.80)
    return LinearPlant(
        [[(1.44, 40.0, 27.0)], [(1.83, 20.0, 15.0)]],
        input_names=["Upper Reflux Duty"],
        output_names=["Top End Point", "Side End Point"],
        name="shell_ch3_disturbance",
    )


def _shell_ch3_plant(elements: list[list[tuple[float, float, float]]], name: str) -> LinearPlant:
    """The Chapter 3 fractionator with the plant ``elements`` (``[output][input] = (K, tau, theta)``): the
    names of (3.80) and the disturbance channel shared by (3.79) and (3.81)."""
    return LinearPlant(
        elements,
        input_names=["Top Draw", "Side Draw"],
        output_names=["Top End Point", "Side End Point"],
        disturbance=_shell_ch3_disturbance(),
        name=name,
    )


def shell_ch3() -> LinearPlant:
    """Shell heavy-oil fractionator of Chapter 3, thesis Eq. (3.79), names per (3.80).

    ``y = [[4.05 e^{-27s}/(50s+1), 1.77 e^{-28s}/(60s+1)],
    [5.39 e^{-18s}/(50s+1), 5.72 e^{-14s}/(60s+1)]] u
    + [[1.44 e^{-27s}/(40s+1)], [1.83 e^{-15s}/(20s+1)]] d``
    with u = (top draw, side draw) and d = upper reflux duty.

    Returns
    -------
    LinearPlant
        2 outputs, 2 inputs, with a 1-input ``disturbance`` channel.
    """
    return _shell_ch3_plant(SHELL_CH3_ELEMENTS, "shell_ch3")


def shell_ch3_modified() -> LinearPlant:
    """Shell fractionator of (3.79) with increased plant delays, thesis Eq. (3.81).

    Same gains and time constants as :func:`shell_ch3`, but the plant delays become 50 min (first
    input column) and 60 min (second input column); the disturbance channel is unchanged
    (``1.44 e^{-27s}/(40s+1)``, ``1.83 e^{-15s}/(20s+1)``).

    Returns
    -------
    LinearPlant
        2 outputs, 2 inputs, with a 1-input ``disturbance`` channel.
    """
    elements = [[(K, tau, theta) for (K, tau, _), theta in zip(row, SHELL_CH3_MODIFIED_DELAYS, strict=True)]
                for row in SHELL_CH3_ELEMENTS]  # (3.81)
    return _shell_ch3_plant(elements, "shell_ch3_modified")


def jacobsen_skogestad() -> LinearPlant:
    """Jacobsen-Skogestad (1994) high-purity distillation column (thesis Chapter 4, Section 7).

    ``g11 = 0.878/(194s+1)``, ``g12 = -0.878/(194s+1) + 0.014/(15s+1)``,
    ``g21 = 1.082/(194s+1)``, ``g22 = -1.082/(194s+1) - 0.014/(15s+1)``; steady-state gain
    ``[[0.878, -0.864], [1.082, -1.096]]``.  The thesis uses the dominant time constants
    ``tau_H = 194`` and ``tau_L = 15`` min (Table 11) but does not print the model, so the
    coefficients follow Jacobsen and Skogestad (1994).

    Returns
    -------
    LinearPlant
        2 outputs, 2 inputs, no delays.
    """
    elements = [
        [[(0.878, 194.0, 0.0)], [(-0.878, 194.0, 0.0), (0.014, 15.0, 0.0)]],
        [[(1.082, 194.0, 0.0)], [(-1.082, 194.0, 0.0), (-0.014, 15.0, 0.0)]],
    ]
    return LinearPlant(elements, name="jacobsen_skogestad")


def siso_table10() -> LinearPlant:
    """First-order SISO plant ``p(s) = 1/(10 s + 1)`` of the monitoring example (Chapter 4, Table 10).

    Returns
    -------
    LinearPlant
        1 output, 1 input.
    """
    return LinearPlant([[[(1.0, 10.0, 0.0)]]], name="siso_table10")


#: Registry of the named plants: name -> constructor returning a fresh :class:`LinearPlant`.
PLANTS: dict[str, Callable[[], LinearPlant]] = {
    "model0": model0,
    "shell": shell_fractionator,
    "shell_ch3": shell_ch3,
    "shell_ch3_modified": shell_ch3_modified,
    "jacobsen_skogestad": jacobsen_skogestad,
    "siso_table10": siso_table10,
}

__all__ = ["PLANTS", "get_plant", *sorted(f.__name__ for f in PLANTS.values())]


def get_plant(name: str) -> LinearPlant:
    """Return a fresh instance of the named plant.

    Parameters
    ----------
    name : str
        One of the keys of :data:`PLANTS` (case-insensitive; ``-`` treated as ``_``).

    Raises
    ------
    ValueError
        If ``name`` is unknown; the message lists the known names.
    """
    key = str(name).strip().lower().replace("-", "_")
    if key not in PLANTS:
        raise InputError(f"unknown plant name {name!r}; known names: {', '.join(sorted(PLANTS))}")
    return PLANTS[key]()
