"""Design problems as TOML specs: :func:`load_spec` and :func:`formulation_from_spec`.

A spec describes one optimisation-based input design (the thesis' problems (2.123)-(2.129)): the plant,
the multisine whose phases (and snow amplitudes) are the decision variables, the objective, the limits
and the solver.  Table 2, case 3 of the thesis (min CF(y) of Model0 with a modified zippered input and
periodic move and amplitude limits) reads::

    # min max_z CF(y_z) subject to |du| <= 0.5, |y| <= 0.5, |dy| <= 0.5 (Table 2, case 3)
    [plant]
    name = "model0"                  # a registry name (crident.plants.PLANTS) ...
    # ... or elements[output][input] = [[K, tau, theta], ...]:
    # elements = [[[[87.8, 75.0, 0.0]], [[-86.4, 75.0, 0.0]]],
    #             [[[108.2, 75.0, 0.0]], [[-109.6, 75.0, 0.0]]]]

    [signal]                         # exactly the [signal] table of `crident signal` (no prbs)
    layout = "modified-zippered"
    channels = 2
    Ns = 210
    T = 15.0                         # minutes
    ns = 26
    na = 26
    gamma = 64.5
    direction = [1.0, 1.0]
    hf = 0.1
    coefficient = "power"
    free = "phases"                  # phases | phases+snow | snow

    [objective]
    kind = "crest-factor"            # crest-factor | peak
    signals = ["y"]                  # ["u"] | ["y"] | ["u", "y"]
    aggregate = "max"                # max | sum (crest-factor only)

    [[limits]]
    kind = "move"                    # periodic |x(k) - x(k-1)| <= max
    signal = "u"
    max = 0.5                        # a scalar or one value per channel

    [[limits]]
    kind = "amplitude"               # max_abs, or lower and/or upper
    signal = "y"
    max_abs = 0.5

    [[limits]]
    kind = "move"
    signal = "y"
    max = 0.5

    [solver]
    name = "ipopt"                   # auto | ipopt | pyomo | polya | polya-ipopt | clarabel
    starts = 8
    seed = 0
    tol = 1e-6                       # feasibility tolerance of the verification
    [solver.options]                 # passed to the backend unchanged
    "ipopt.max_iter" = 3000

Tables and keys
---------------
``[plant]`` (optional; needed for any objective or limit on ``y``)
    ``name`` (registry name) or ``elements`` (nested ``[output][input]`` lists of ``[K, tau, theta]``
    terms, as :class:`crident.plants.LinearPlant`), not both.  The plant's number of inputs must equal
    the signal's ``channels``.  With a plant, ``y`` (its periodic steady state) is always part of the
    model and of the outputs.
``[signal]`` (required)
    The keys of ``crident signal`` (see :mod:`crident.commands.signal`; validated by its
    :func:`~crident.commands.signal.validate_spec`, built by its
    :func:`~crident.commands.signal.build_layout`) plus ``free`` (default ``"phases"``).  ``prbs`` is
    refused: it has no phases to optimise.  ``phases`` (``zero`` | ``schroeder`` | ``random``, with
    ``seed``) sets the fixed phases when ``free = "snow"`` (default Schroeder); with free phases, an
    explicit ``phases`` key makes those phases the first start (``x0``), the other starts being random.
``[objective]`` (optional; default ``kind = "crest-factor"``, ``signals = ["u"]``, ``aggregate = "max"``)
    ``kind``, ``signals``, ``aggregate``.
``[[limits]]`` (optional, any number; at most one per ``kind`` and ``signal``)
    ``kind = "move"`` with ``signal`` and ``max``; ``kind = "amplitude"`` with ``signal`` and
    ``max_abs`` and/or ``lower`` / ``upper``.  Values are scalars or one per channel of the signal.
``[solver]`` (optional)
    ``name`` (default ``"auto"``), ``starts`` (default 1), ``seed`` (default 0), ``tol`` (default
    1e-6) and the table ``[solver.options]``.

Any other table or key, a value of the wrong type, a ``y`` objective or limit without a plant, or a
plant whose inputs differ from the signal's channels is a :class:`ValueError` whose message starts with
the offending key, for example ``limits[1].kind: unknown kind 'moves'; allowed: move, amplitude``
(``limits[i]`` counts the ``[[limits]]`` tables from 0, in file order).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from crident.formulations.blocks import (
    AmplitudeLimit,
    Block,
    CrestFactor,
    LinearSteadyState,
    MoveLimit,
    Multisine,
    PeakAmplitude,
)
from crident.formulations.core import Formulation

__all__ = ["OBJECTIVE_KINDS", "LIMIT_KINDS", "SOLVER_NAMES", "TABLES", "formulation_from_spec", "load_spec"]

TABLES = ("plant", "signal", "objective", "limits", "solver")
"""The top-level tables of a spec."""
PLANT_KEYS = ("name", "elements")
OBJECTIVE_KEYS = ("kind", "signals", "aggregate")
OBJECTIVE_KINDS = ("crest-factor", "peak")
AGGREGATES = ("max", "sum")
SIGNAL_NAMES = ("u", "y")
LIMIT_KINDS = ("move", "amplitude")
LIMIT_KEYS = {"move": ("kind", "signal", "max"), "amplitude": ("kind", "signal", "max_abs", "lower", "upper")}
SOLVER_KEYS = ("name", "starts", "seed", "tol", "options")
SOLVER_NAMES = ("auto", "ipopt", "pyomo", "polya", "polya-ipopt", "clarabel")
FREE = ("phases", "phases+snow", "snow")

_SIGNAL_INTS = ("channels", "Ns", "ns", "delta", "na", "seed", "shift", "nr", "switch")
_SIGNAL_NUMBERS = ("T", "hf", "lf", "gamma", "amplitude")
_SIGNAL_STRINGS = ("layout", "secondary", "coefficient", "phases", "free")
_SIGNAL_NUMBER_LISTS = ("direction", "snow")
_SIGNAL_INT_LISTS = ("suppress",)


# ------------------------------------------------------------------------------------------ reading
def load_spec(path: str | Path) -> dict[str, Any]:
    """Read a TOML spec file into a dict (not yet validated: see :func:`formulation_from_spec`).

    Raises
    ------
    ValueError
        When the file is not valid TOML (the message names the file and carries tomllib's message).
    FileNotFoundError
        When ``path`` does not exist.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        try:
            return tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not a valid TOML file: {exc}") from exc


# --------------------------------------------------------------------------------------- type checks
def _type_name(v: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _table(v: Any, key: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ValueError(f"{key}: must be a table, got {_type_name(v)} {v!r}")
    return v


def _keys(table: dict[str, Any], key: str, allowed: tuple[str, ...]) -> None:
    for k in table:
        if k not in allowed:
            raise ValueError(f"{key}.{k}: unknown key; allowed: {', '.join(allowed)}")


def _string(v: Any, key: str, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(v, str):
        raise ValueError(f"{key}: must be a string, got {_type_name(v)} {v!r}")
    if choices is not None and v not in choices:
        raise ValueError(f"{key}: unknown value {v!r}; allowed: {', '.join(choices)}")
    return v


def _int(v: Any, key: str, minimum: int | None = None) -> int:
    if not _is_int(v):
        raise ValueError(f"{key}: must be an integer, got {_type_name(v)} {v!r}")
    if minimum is not None and v < minimum:
        raise ValueError(f"{key}: must be >= {minimum}, got {v}")
    return v


def _number(v: Any, key: str) -> float:
    if not _is_number(v):
        raise ValueError(f"{key}: must be a number, got {_type_name(v)} {v!r}")
    if not math.isfinite(v):
        raise ValueError(f"{key}: must be finite, got {v!r}")
    return float(v)


def _channel_values(v: Any, key: str, n: int, nonneg: bool = False) -> float | list[float]:
    """A scalar or one number per channel (``n`` channels)."""
    if isinstance(v, list):
        vals = [_number(x, f"{key}[{i}]") for i, x in enumerate(v)]
        if len(vals) != n:
            raise ValueError(f"{key}: must be a scalar or one value per channel ({n}), "
                             f"got {len(vals)} values")
        out: float | list[float] = vals
    elif _is_number(v):
        out = _number(v, key)
        vals = [out]
    else:
        raise ValueError(f"{key}: must be a number or an array of numbers, got {_type_name(v)} {v!r}")
    if nonneg and any(x < 0 for x in vals):
        raise ValueError(f"{key}: must be >= 0, got {v!r}")
    return out


# ---------------------------------------------------------------------------------------- sections
def _signal_section(doc: dict[str, Any]) -> tuple[Any, str, dict[str, Any]]:
    from crident.commands.signal import ALLOWED_KEYS, build_layout, validate_spec

    if "signal" not in doc:
        raise ValueError("signal: the spec needs a [signal] table")
    sig = dict(_table(doc["signal"], "signal"))
    for k in sig:
        if k not in (*ALLOWED_KEYS, "free"):
            raise ValueError(f"signal.{k}: unknown key; allowed: {', '.join((*ALLOWED_KEYS, 'free'))}")
    for k, v in sig.items():
        key = f"signal.{k}"
        if k in _SIGNAL_INTS:
            _int(v, key)
        elif k in _SIGNAL_NUMBERS:
            _number(v, key)
        elif k in _SIGNAL_STRINGS:
            _string(v, key)
        elif k in _SIGNAL_NUMBER_LISTS or k in _SIGNAL_INT_LISTS:
            if not isinstance(v, list):
                raise ValueError(f"{key}: must be an array, got {_type_name(v)} {v!r}")
            check = _int if k in _SIGNAL_INT_LISTS else _number
            for i, x in enumerate(v):
                check(x, f"{key}[{i}]")
    free = _string(sig.pop("free", "phases"), "signal.free", FREE)
    if sig.get("layout") == "prbs":
        raise ValueError("signal.layout: 'prbs' has no phases to optimise; use `crident signal` for a PRBS, "
                         "or a multisine layout (flat, notch, zippered, modified-zippered, shifted)")
    try:
        validate_spec(sig)
    except ValueError as exc:
        raise ValueError(f"signal: {exc}") from exc
    try:
        layout = build_layout(sig)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"signal: {exc}") from exc
    return layout, free, sig


def _plant_section(doc: dict[str, Any]) -> Any:
    if "plant" not in doc:
        return None
    from crident.plants import LinearPlant, get_plant

    pl = _table(doc["plant"], "plant")
    _keys(pl, "plant", PLANT_KEYS)
    if ("name" in pl) == ("elements" in pl):
        raise ValueError("plant: give exactly one of plant.name (a registry name) and plant.elements")
    if "name" in pl:
        name = _string(pl["name"], "plant.name")
        try:
            return get_plant(name)
        except ValueError as exc:
            raise ValueError(f"plant.name: {exc}") from exc
    el = pl["elements"]
    if not isinstance(el, list):
        raise ValueError("plant.elements: must be an array elements[output][input] of [K, tau, theta] "
                         f"terms, got {_type_name(el)} {el!r}")
    try:
        return LinearPlant(el, name="spec")
    except (ValueError, TypeError) as exc:
        raise ValueError(f"plant.elements: {exc}") from exc


def _objective_section(doc: dict[str, Any], has_plant: bool) -> tuple[Block, str]:
    ob = _table(doc.get("objective", {}), "objective")
    _keys(ob, "objective", OBJECTIVE_KEYS)
    kind = _string(ob.get("kind", "crest-factor"), "objective.kind", OBJECTIVE_KINDS)
    sigs = ob.get("signals", ["u"])
    if isinstance(sigs, str):
        sigs = [sigs]
    if not isinstance(sigs, list) or not sigs:
        raise ValueError(f"objective.signals: must be a non-empty array of signal names (u, y), got {sigs!r}")
    for i, s in enumerate(sigs):
        _string(s, f"objective.signals[{i}]", SIGNAL_NAMES)
    if len(set(sigs)) != len(sigs):
        raise ValueError(f"objective.signals: repeated signal name in {sigs!r}")
    if "y" in sigs and not has_plant:
        raise ValueError("objective.signals: 'y' needs a [plant] table (y is the plant's response to u)")
    sigs = [s for s in SIGNAL_NAMES if s in sigs]  # canonical order u, y
    if kind == "peak":
        if "aggregate" in ob:
            raise ValueError("objective.aggregate: applies only to kind 'crest-factor'")
        return PeakAmplitude(tuple(sigs)), f"min peak({', '.join(sigs)})"
    agg = _string(ob.get("aggregate", "max"), "objective.aggregate", AGGREGATES)
    cfs = ", ".join(f"CF({s})" for s in sigs)
    label = f"min {cfs}" if len(sigs) == 1 and agg == "max" else f"min {agg}({cfs})"
    return CrestFactor(tuple(sigs), aggregate=agg), label


def _limits_section(doc: dict[str, Any], channels: dict[str, int]) -> list[Block]:
    raw = doc.get("limits", [])
    if not isinstance(raw, list):
        raise ValueError(f"limits: must be an array of tables ([[limits]]), got {_type_name(raw)}")
    out: list[Block] = []
    seen: dict[tuple[str, str], int] = {}
    for i, lim in enumerate(raw):
        key = f"limits[{i}]"
        lim = _table(lim, key)
        if "kind" not in lim:
            raise ValueError(f"{key}.kind: missing; allowed: {', '.join(LIMIT_KINDS)}")
        kind = lim["kind"]
        if not isinstance(kind, str) or kind not in LIMIT_KINDS:
            raise ValueError(f"{key}.kind: unknown kind {kind!r}; allowed: {', '.join(LIMIT_KINDS)}")
        _keys(lim, key, LIMIT_KEYS[kind])
        if "signal" not in lim:
            raise ValueError(f"{key}.signal: missing; allowed: {', '.join(SIGNAL_NAMES)}")
        sig = _string(lim["signal"], f"{key}.signal", SIGNAL_NAMES)
        if sig not in channels:
            raise ValueError(f"{key}.signal: a limit on 'y' needs a [plant] table "
                             "(y is the plant's response to u)")
        if (kind, sig) in seen:
            raise ValueError(f"{key}: a second {kind} limit on {sig!r} "
                             f"(limits[{seen[kind, sig]}] already sets one); merge them into one table")
        seen[kind, sig] = i
        n = channels[sig]
        if kind == "move":
            if "max" not in lim:
                raise ValueError(f"{key}.max: missing (the largest periodic move |{sig}(k) - {sig}(k-1)|)")
            out.append(MoveLimit(sig, _channel_values(lim["max"], f"{key}.max", n, nonneg=True)))
        else:
            if not any(k in lim for k in ("max_abs", "lower", "upper")):
                raise ValueError(f"{key}.max_abs: missing (give max_abs, or lower and/or upper)")
            kw = {k: _channel_values(lim[k], f"{key}.{k}", n, nonneg=(k == "max_abs"))
                  for k in ("max_abs", "lower", "upper") if k in lim}
            block = AmplitudeLimit(sig, **kw)
            try:
                block.bounds(n)
            except ValueError as exc:
                raise ValueError(f"{key}: {exc}") from exc
            out.append(block)
    return out


def _solver_section(doc: dict[str, Any]) -> dict[str, Any]:
    so = _table(doc.get("solver", {}), "solver")
    _keys(so, "solver", SOLVER_KEYS)
    kw: dict[str, Any] = {
        "solver": _string(so.get("name", "auto"), "solver.name", SOLVER_NAMES),
        "starts": _int(so.get("starts", 1), "solver.starts", minimum=1),
        "seed": _int(so.get("seed", 0), "solver.seed", minimum=0),
        "options": dict(_table(so.get("options", {}), "solver.options")),
        "tol": _number(so.get("tol", 1e-6), "solver.tol"),
    }
    if kw["tol"] <= 0:
        raise ValueError(f"solver.tol: must be > 0, got {kw['tol']}")
    return kw


# ------------------------------------------------------------------------------------------ building
def formulation_from_spec(spec: dict[str, Any]) -> tuple[Formulation, dict[str, Any]]:
    """Validate a spec (see the module docstring) and build its :class:`Formulation`.

    Parameters
    ----------
    spec : dict
        The parsed TOML document (for example from :func:`load_spec`).

    Returns
    -------
    formulation : Formulation
        Multisine signal block ``u``, the plant's steady state ``y`` when a plant is given, the
        objective and the limit blocks.
    solve_kwargs : dict
        Keyword arguments for :func:`crident.solvers.solve`: ``solver``, ``starts``, ``seed``,
        ``options``, ``tol`` and, when ``[signal]`` names ``phases`` for a design with free phases,
        ``x0`` (those phases as the first start).

    Raises
    ------
    ValueError
        Unknown table or key, wrong type or value, ``y`` without a plant, plant inputs that differ from
        the signal's channels; the message starts with the offending key.
    """
    doc = _table(spec, "spec")
    for k in doc:
        if k not in TABLES:
            raise ValueError(f"{k}: unknown table; allowed tables: {', '.join(TABLES)}")
    layout, free, sig = _signal_section(doc)
    plant = _plant_section(doc)
    channels = {"u": layout.channels}
    if plant is not None:
        p, m = plant.shape
        if m != layout.channels:
            raise ValueError(f"plant: the plant has {m} input(s) but [signal] has {layout.channels} "
                             "channel(s) (signal.channels); they must be equal")
        channels["y"] = p
    objective, label = _objective_section(doc, plant is not None)
    limits = _limits_section(doc, channels)
    kw = _solver_section(doc)

    from crident.signals.synthesis import phases_by_name

    phases = None
    if free == "snow" or "phases" in sig:
        phases = phases_by_name(layout, sig.get("phases", "schroeder"), sig.get("seed", 0))
    try:
        signal = Multisine(layout, free=free, phases=phases if free == "snow" else None)
    except ValueError as exc:
        raise ValueError(f"signal.free: {exc}") from exc
    if free != "snow" and phases is not None:
        kw["x0"] = {f"{signal.name}.phase": phases}
    outputs = [LinearSteadyState(plant)] if plant is not None else []
    return Formulation(signal, outputs, objective, limits, name=label), kw
