"""Design problems as TOML specs: :func:`load_spec` and :func:`formulation_from_spec`.

A spec describes one optimisation-based input design (the thesis' problems (2.123)-(2.129)): the plant,
the multisine whose phases (and snow amplitudes) are the decision variables, the objective, the limits
and the solver.  Without ``amplitude`` the example below would keep lines of amplitude 1, y would swing by
hundreds and the feasibility pre-check of :mod:`crident.formulations.precheck` would refuse its limits before
any solve (``tests/test_newcomer.py`` builds it as written).  Table 2, case 3 of the thesis (min CF(y) of Model0
with a modified zippered input and periodic move and amplitude limits) reads::

    # min max_z CF(y_z) subject to |du| <= 0.5, |y| <= 0.5, |dy| <= 0.5 (Table 2, case 3)
    [plant]
    name = "model0"                  # a registry name (crident.plants.PLANTS) ...
    # ... or elements[output][input] = [[K, tau, theta], ...]:
    # elements = [[[[87.8, 75.0, 0.0]], [[-86.4, 75.0, 0.0]]],
    #             [[[108.2, 75.0, 0.0]], [[-109.6, 75.0, 0.0]]]]

    [signal]                         # the [signal] table of `crident signal` (no prbs), plus free
    layout = "modified-zippered"     # flat | notch | zippered | modified-zippered | shifted | custom
    channels = 2
    Ns = 210
    T = 15.0                         # minutes
    ns = 26
    na = 26
    gamma = 64.5
    direction = [1.0, 1.0]
    hf = 0.1
    coefficient = "power"
    amplitude = 0.001655             # cosine amplitude of a primary line: u1's rms is Table 2's 0.3265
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
    name = "ipopt"                   # auto or a registered backend (crident.solvers.available())
    starts = 8
    seed = 0
    tol = 1e-6                       # feasibility tolerance of the verification
    [solver.options]                 # passed to the backend unchanged
    "ipopt.max_iter" = 3000

Tables and keys
---------------
Every table is checked against a schema (:class:`crident.signals.spec.Schema`: its keys with their types,
defaults and allowed values) held in one registry, :data:`SCHEMAS`; ``[objective]`` and ``[[limits]]``
tables are dispatched on their ``kind`` to the schema and factory registered for it
(:func:`register_objective`, :func:`register_limit`), so a block kind a user registers is usable from TOML
like the built-in ones.  :func:`schema_text` lists them all.

``[plant]`` (optional; needed for any objective or limit on ``y``)
    ``name`` (registry name) or ``elements`` (nested ``[output][input]`` lists of ``[K, tau, theta]``
    terms, as :class:`crident.plants.LinearPlant`), not both.  The plant's number of inputs must equal
    the signal's ``channels``.  With a plant, ``y`` (its periodic steady state) is always part of the
    model and of the outputs.
``[signal]`` (required)
    The keys of ``crident signal`` (see :mod:`crident.signals.spec`, which validates and builds it) plus
    ``free`` (default ``"phases"``).  ``prbs`` is refused: it has no phases to optimise.  ``phases``
    (``zero`` | ``schroeder`` | ``random``, with ``seed`` | ``schroeder-weighted``) sets the fixed phases
    when ``free = "snow"`` (default: the power-weighted Schroeder phases,
    :func:`crident.signals.synthesis.schroeder_phases_weighted`); with free phases, an explicit
    ``phases`` key makes those phases the first start (``x0``), the other starts being random.
``[objective]`` (optional; default ``kind = "crest-factor"``, ``signals = ["u"]``, ``aggregate = "max"``)
    ``kind``, ``signals``, ``aggregate``.
``[[limits]]`` (optional, any number; at most one per ``kind`` and ``signal``)
    ``kind = "move"`` with ``signal`` and ``max``; ``kind = "amplitude"`` with ``signal`` and
    ``max_abs`` and/or ``lower`` / ``upper``.  Values are scalars or one per channel of the signal.
``[solver]`` (optional)
    ``name`` (default ``"auto"``; any string here: the name is checked against the solver registry,
    :func:`crident.solvers.available`, when the design is solved), ``starts`` (default 1), ``seed``
    (default 0, an integer >= 0), ``tol`` (default 1e-6, finite and > 0) and the table ``[solver.options]``
    (values: strings, numbers, booleans or arrays of them, passed to the backend unchanged).  Limit values
    must be finite, and ``lower <= upper``.
``[loop]`` (optional; a closed-loop design, the Python :class:`~crident.formulations.ClosedLoop`)
    The multisine of ``[signal]`` is then the reference ``r`` of the loop (``signal.channels`` = the plant's
    outputs) and ``u``, ``y`` (and ``e = r - y``) are the loop's periodic steady state; the plant is the
    spec's ``[plant]`` (required; ``name``, ``elements`` or a discrete state space ``A``, ``B``, ``C``,
    ``D`` at ``signal.T``).  Keys: ``controller`` (a table, below), ``decoupler`` (``"none"``, default;
    ``"steady-state"``, ``K^-1 diag(K)`` of (2.132); or a constant matrix, one row per plant input) and
    ``lift`` (default true: ``ClosedLoop(lift=True)`` in an unlifted formulation, Table 3's model).
    ``[loop.controller]`` is dispatched on ``kind`` (:data:`CONTROLLERS`, :func:`register_controller`):
    ``kind = "pi"`` with ``tau`` and either ``lambda`` (the (2.132) gains ``(1 - exp(-T/lambda)) / k_ii``,
    ``tuning = "thesis" | "pole"``) or ``Kc``; ``kind = "mpc"`` (registered by importing
    :mod:`crident.control`, as ``crident design`` does) with ``PH``, ``MH``, ``Ywt``, ``Uwt``: the
    unconstrained MPC of the plant as a linear controller.  A closed loop that is not stable is refused here.
    The same model in Python is ``Formulation(Multisine(layout, free=free, name="r"), [ClosedLoop(P, C, D,
    lift=True)], objective, limits, lift=False)`` with ``C, D = pi_with_decoupler(P, lam, tau, T)`` (or
    ``C = MPC(P, T, PH=, MH=, Ywt=, Uwt=).as_linear_controller()``, ``D = None``); it solves to bitwise the
    same design (``tests/test_loop_spec.py``).
``[export]`` (optional; :data:`crident.export.EXPORT_SCHEMA`, :func:`export_from_spec`)
    The files for a plant's control system that ``crident design`` writes beside the design
    (``<stem>.csv``, ``<stem>.mat``; :mod:`crident.export`): ``signal`` (default ``u``, ``r`` with
    ``[loop]``), ``names``, ``units``, ``offset``, ``scale``, ``fade`` (periods), ``cycles``, ``stem``.

Any other table or key, a value of the wrong type, a ``y`` objective or limit without a plant, or a
plant whose inputs differ from the signal's channels is a :class:`crident.errors.InputError` (a
``ValueError``) whose message starts with the offending key, for example
``limits[1].kind: unknown kind 'moves'; allowed: move, amplitude`` (``limits[i]`` counts the
``[[limits]]`` tables from 0, in file order).

Registering a block kind
------------------------
::

    from crident.formulations.spec import register_limit
    from crident.signals.spec import Key

    def rate_factory(table, ctx):          # table: checked, defaults filled; ctx: SpecContext
        n = ctx.channels_of(table["signal"], ctx.where)
        return MyRateLimit(table["signal"], ctx.channel_values(table["max"], "max", n))

    register_limit("rate", {"signal": Key("string", REQUIRED, choices=("u", "y")),
                            "max": Key("number-or-numbers", REQUIRED, minimum=0.0)}, rate_factory)

after which ``[[limits]] kind = "rate"`` is accepted (and ``kind`` is listed among the allowed ones).
"""


from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from crident.formulations.blocks import (
    AmplitudeLimit,
    Block,
    ClosedLoop,
    CrestFactor,
    LinearSteadyState,
    MoveLimit,
    Multisine,
    PeakAmplitude,
)
from crident.formulations.core import Formulation

from crident.errors import InputError, as_float_array
from crident.export import EXPORT_SCHEMA, export_options
from crident.signals.spec import (
    OPTIONAL,
    REQUIRED,
    SIGNAL_KEYS,
    Key,
    Schema,
    build_layout,
    check_signal_table,
    type_name,
)
from crident.signals.synthesis import DEFAULT_START_PHASES, phases_by_name

__all__ = [
    "LIMITS",
    "LIMIT_KINDS",
    "OBJECTIVES",
    "OBJECTIVE_KINDS",
    "SCHEMAS",
    "TABLES",
    "BlockKind",
    "CONTROLLERS",
    "LOOP_SCHEMA",
    "LoopContext",
    "SpecContext",
    "export_from_spec",
    "formulation_from_spec",
    "load_spec",
    "register_controller",
    "register_limit",
    "register_objective",
    "schema_text",
]

TABLES = ("plant", "signal", "objective", "limits", "solver", "loop", "export")
"""The top-level tables of a spec."""
SIGNAL_NAMES = ("u", "y")
"""Signals an objective or a limit may name (``y`` needs a plant)."""
FREE = ("phases", "phases+snow", "snow")
"""Values of ``signal.free``: the decision variables of the multisine."""
AGGREGATES = ("max", "sum")


# ------------------------------------------------------------------------------------ registries
@dataclass
class SpecContext:
    """What a block factory may know about the spec being built.

    Parameters
    ----------
    where : str
        The name of the table in the messages (``"objective"``, ``"limits[2]"``).
    channels : dict of str to int
        The published signals (``u``, and ``y`` with a plant) and their numbers of channels.
    """

    where: str
    channels: dict[str, int] = field(default_factory=dict)

    def channels_of(self, signal: str, key: str, what: str = "") -> int:
        """Number of channels of ``signal``; an :class:`InputError` at ``key`` when it is not published
        (``y`` without a plant)."""
        if signal not in self.channels:
            raise InputError(f"{key}: {what}{signal!r} needs a [plant] table (y is the plant's response to u)")
        return self.channels[signal]

    def channel_values(self, value: float | list[float], name: str, n: int) -> float | list[float]:
        """A checked ``number-or-numbers`` value that is a scalar or exactly one value per channel (``n``)."""
        if isinstance(value, list) and len(value) != n:
            raise InputError(f"{self.where}.{name}: must be a scalar or one value per channel ({n}), "
                             f"got {len(value)} values")
        return value


Factory = Callable[[dict[str, Any], SpecContext], Any]
"""``factory(table, ctx)``: the checked table (defaults filled in) and the context -> a :class:`Block`
(an objective factory may return ``(block, label)``, the label naming the formulation)."""


@dataclass(frozen=True)
class BlockKind:
    """A registered ``kind`` of ``[objective]`` or ``[[limits]]``: its schema and its factory."""

    name: str
    schema: Schema
    factory: Factory


OBJECTIVES: dict[str, BlockKind] = {}
"""Objective kinds, in registration order."""
LIMITS: dict[str, BlockKind] = {}
"""Limit kinds, in registration order."""
OBJECTIVE_KINDS = OBJECTIVES.keys()
"""The registered objective kinds (a live view of :data:`OBJECTIVES`)."""
LIMIT_KINDS = LIMITS.keys()
"""The registered limit kinds (a live view of :data:`LIMITS`)."""

_KIND_KEY = Key("string", REQUIRED, doc="the registered kind")


def _kind_schema(schema: Mapping[str, Key] | Schema, refuse: Mapping[str, str] | None) -> Schema:
    if isinstance(schema, Schema):
        keys, ref, doc = dict(schema.keys), dict(schema.refuse), schema.doc
    else:
        keys, ref, doc = dict(schema), {}, ""
    for k, v in keys.items():
        if not isinstance(v, Key):
            raise InputError(f"schema[{k!r}]: must be a crident.signals.spec.Key, got {type(v).__name__}")
    keys.pop("kind", None)
    ref.update(refuse or {})
    return Schema({"kind": _KIND_KEY, **keys}, ref, doc)


def _register(registry: dict[str, BlockKind], kind: str, schema: Mapping[str, Key] | Schema,
              factory: Factory, refuse: Mapping[str, str] | None) -> None:
    if not isinstance(kind, str) or not kind:
        raise InputError(f"kind: must be a non-empty string, got {kind!r}")
    if not callable(factory):
        raise InputError(f"factory: must be callable (table, ctx) -> Block, got {factory!r}")
    registry[kind] = BlockKind(kind, _kind_schema(schema, refuse), factory)


def register_objective(kind: str, schema: Mapping[str, Key] | Schema, factory: Factory, *,
                       refuse: Mapping[str, str] | None = None) -> None:
    """Make ``[objective] kind = <kind>`` available.

    Parameters
    ----------
    kind : str
        The name used in TOML (replaces an earlier registration of the same name).
    schema : mapping of str to Key, or Schema
        The keys of the table besides ``kind`` (added automatically).
    factory : callable
        ``factory(table, ctx)`` -> ``Block`` or ``(Block, label)``; ``table`` is checked against
        ``schema`` with the defaults filled in, ``ctx`` a :class:`SpecContext`.
    refuse : mapping of str to str, optional
        Keys refused with a specific reason (e.g. a key of another kind).

    Notes
    -----
    A ``ValueError`` raised by the factory (a block refusing a value of the spec) is reported as an
    :class:`InputError` at the table (``objective: ...``, ``limits[i]: ...``); any other exception
    propagates as the bug it is.
    """
    _register(OBJECTIVES, kind, schema, factory, refuse)


def register_limit(kind: str, schema: Mapping[str, Key] | Schema, factory: Factory, *,
                   refuse: Mapping[str, str] | None = None) -> None:
    """Make ``[[limits]] kind = <kind>`` available (parameters as :func:`register_objective`; the factory
    returns the limit :class:`Block`).  A limit whose schema has a ``signal`` key is checked generically:
    the signal must be published (``y`` needs a plant) and a spec holds at most one limit per ``kind``
    and ``signal``."""
    _register(LIMITS, kind, schema, factory, refuse)


@dataclass
class LoopContext:
    """What a controller factory of ``[loop.controller]`` may know (:func:`register_controller`).

    Parameters
    ----------
    where : str
        The table in the messages (``"loop.controller"``).
    plant : object
        The loop's plant (the spec's ``[plant]``: a :class:`crident.plants.LinearPlant` or a
        :class:`crident.systems.DiscreteSS`), ``shape = (p, m)``.
    T : float
        The sampling time of the reference (``signal.T``, minutes); the controller is designed for it.
    """

    where: str
    plant: Any
    T: float

    def per_channel(self, value: float | list[float], name: str, n: int) -> np.ndarray:
        """A checked ``number-or-numbers`` value as ``n`` floats (a scalar repeated), else an InputError."""
        if isinstance(value, list):
            if len(value) != n:
                raise InputError(f"{self.where}.{name}: must be a scalar or one value per channel ({n}), "
                                 f"got {len(value)} values")
            return np.array(value, dtype=float)
        return np.full(n, float(value))


CONTROLLERS: dict[str, BlockKind] = {}
"""Controller kinds of ``[loop.controller]`` (``pi`` here; ``mpc`` registered by :mod:`crident.control`)."""


def register_controller(kind: str, schema: Mapping[str, Key] | Schema, factory: Factory, *,
                        refuse: Mapping[str, str] | None = None) -> None:
    """Make ``[loop.controller] kind = <kind>`` available.

    Parameters
    ----------
    kind : str
        The name used in TOML.
    schema : mapping of str to Key, or Schema
        The keys besides ``kind``.
    factory : callable
        ``factory(table, ctx)`` -> a controller for :class:`crident.formulations.ClosedLoop` (``line_response``
        or ``loop_responses``); ``ctx`` a :class:`LoopContext`.
    refuse : mapping of str to str, optional
        Keys refused with a specific reason.
    """
    _register(CONTROLLERS, kind, schema, factory, refuse)


def _pi(table: dict[str, Any], ctx: LoopContext) -> Any:
    from crident.formulations.controllers import DiscretePI, pi_with_decoupler

    if ("Kc" in table) == ("lambda" in table):
        raise InputError(f"{ctx.where}: give exactly one of Kc (the gains) and lambda (the (2.132) tuning "
                         "Kc_i = (1 - exp(-T/lambda)) / k_ii)")
    if "Kc" in table:
        if "tuning" in table:
            raise InputError(f"{ctx.where}.tuning: applies only with lambda (the gains Kc are given)")
        m = ctx.plant.shape[1]
        return DiscretePI(ctx.per_channel(table["Kc"], "Kc", m), table["tau"], ctx.T)
    pi, _ = pi_with_decoupler(ctx.plant, lam=table["lambda"], tau=table["tau"], T=ctx.T,
                              tuning=table.get("tuning", "thesis"))
    return pi


register_controller("pi", {
    "Kc": Key("number-or-numbers", doc="proportional gains, a scalar or one per channel (or give lambda)"),
    "lambda": Key("number", minimum=0.0, exclusive=True,
                  doc="closed-loop time constant (min) of the (2.132) tuning Kc_i = (1 - exp(-T/lambda)) / k_ii"),
    "tau": Key("number-or-numbers", REQUIRED, minimum=0.0, exclusive=True, doc="integral times (min)"),
    "tuning": Key("string", choices=("thesis", "pole"), doc="with lambda: thesis (default) | pole"),
}, _pi)


_SIGNALS_KEY = Key("strings", ["u"], choices=SIGNAL_NAMES, doc="the signals of the objective (u, y)")


def _objective_signals(table: dict[str, Any], ctx: SpecContext) -> list[str]:
    sigs = table["signals"]
    if len(set(sigs)) != len(sigs):
        raise InputError(f"{ctx.where}.signals: repeated signal name in {sigs!r}")
    for s in sigs:
        ctx.channels_of(s, f"{ctx.where}.signals")
    return [s for s in SIGNAL_NAMES if s in sigs]  # canonical order u, y


def _crest_factor(table: dict[str, Any], ctx: SpecContext) -> tuple[Block, str]:
    sigs, agg = _objective_signals(table, ctx), table["aggregate"]
    cfs = ", ".join(f"CF({s})" for s in sigs)
    label = f"min {cfs}" if len(sigs) == 1 and agg == "max" else f"min {agg}({cfs})"
    if table.get("lift_rms"):
        return CrestFactor(tuple(sigs), aggregate=agg, lift_rms=True), label
    return CrestFactor(tuple(sigs), aggregate=agg), label


def _peak(table: dict[str, Any], ctx: SpecContext) -> tuple[Block, str]:
    sigs = _objective_signals(table, ctx)
    return PeakAmplitude(tuple(sigs)), f"min peak({', '.join(sigs)})"


_LIMIT_SIGNAL = Key("string", REQUIRED, choices=SIGNAL_NAMES, doc="the limited signal")


def _move(table: dict[str, Any], ctx: SpecContext) -> Block:
    n = ctx.channels[table["signal"]]
    return MoveLimit(table["signal"], ctx.channel_values(table["max"], "max", n))


def _amplitude(table: dict[str, Any], ctx: SpecContext) -> Block:
    sig = table["signal"]
    n = ctx.channels[sig]
    kw = {k: ctx.channel_values(table[k], k, n) for k in ("max_abs", "lower", "upper") if k in table}
    if not kw:
        raise InputError(f"{ctx.where}.max_abs: missing (give max_abs, or lower and/or upper)")
    block = AmplitudeLimit(sig, **kw)
    try:
        block.bounds(n)
    except ValueError as exc:
        raise InputError(f"{ctx.where}: {exc}") from exc
    return block


register_objective("crest-factor", {
    "signals": _SIGNALS_KEY,
    "aggregate": Key("string", "max", choices=AGGREGATES, doc="max | sum of the crest factors"),
    "lift_rms": Key("bool", False, doc="each channel's rms as a lifted variable (free snow amplitudes; "
                    "CrestFactor(lift_rms=True))"),
}, _crest_factor)
register_objective("peak", {"signals": _SIGNALS_KEY}, _peak,
                   refuse={"aggregate": "applies only to kind 'crest-factor'",
                           "lift_rms": "applies only to kind 'crest-factor'"})
register_limit("move", {
    "signal": _LIMIT_SIGNAL,
    "max": Key("number-or-numbers", REQUIRED, minimum=0.0,
               doc="the largest periodic move |x(k) - x(k-1)|, a scalar or one per channel"),
}, _move)
register_limit("amplitude", {
    "signal": _LIMIT_SIGNAL,
    "max_abs": Key("number-or-numbers", minimum=0.0, doc="bound on |x|, a scalar or one per channel"),
    "lower": Key("number-or-numbers", doc="lower bound on x"),
    "upper": Key("number-or-numbers", doc="upper bound on x"),
}, _amplitude)

PLANT_SCHEMA = Schema({
    "name": Key("string", doc="a registry name (crident.plants.PLANTS)"),
    "elements": Key("array", doc="elements[output][input] = [[K, tau, theta], ...]"),
    "A": Key("array", doc="a discrete state space at the signal's T: A (n, n), with B, C and optional D"),
    "B": Key("array", doc="B (n, m) of the state space"),
    "C": Key("array", doc="C (p, n) of the state space"),
    "D": Key("array", doc="D (p, m) of the state space (default zero)"),
}, doc="the plant (optional; needed for y; the loop's plant with [loop])")
SOLVER_SCHEMA = Schema({
    "name": Key("string", "auto", doc="auto or a registered backend (crident.solvers.available())"),
    "starts": Key("int", 1, minimum=1, doc="number of starts"),
    "seed": Key("int", 0, minimum=0, doc="seed of the random starts"),
    "tol": Key("number", 1e-6, minimum=0.0, exclusive=True, doc="feasibility tolerance of the verification"),
    "options": Key("table", {}, doc="backend options, passed unchanged"),
}, doc="the solver")
SIGNAL_EXTRA = {"free": Key("string", "phases", choices=FREE, doc="decision variables: " + " | ".join(FREE))}
LOOP_SCHEMA = Schema({
    "controller": Key("table", REQUIRED, doc="{kind = \"pi\", ...} or {kind = \"mpc\", ...} (CONTROLLERS)"),
    "decoupler": Key("any", "none", doc="none | steady-state (K^-1 diag(K), (2.132)) | a constant matrix [[..]]"),
    "lift": Key("bool", True, doc="u and y lifted by the loop in an unlifted model (Table 3's model)"),
}, doc="a closed-loop design: the multisine is the loop's reference r (optional)")
SCHEMAS: dict[str, Any] = {"plant": PLANT_SCHEMA, "signal": Schema({**SIGNAL_KEYS, **SIGNAL_EXTRA}),
                           "objective": OBJECTIVES, "limits": LIMITS, "solver": SOLVER_SCHEMA,
                           "loop": LOOP_SCHEMA, "export": EXPORT_SCHEMA}
"""The schema of every table (``objective`` and ``limits``: the registries of kinds)."""


def schema_text() -> str:
    """Every table, kind and key with its type, default and allowed values (plain text)."""
    def keys(schema: Schema, indent: str) -> list[str]:
        out = []
        for k, key in schema.keys.items():
            d = "required" if key.default is REQUIRED else ("optional" if key.default is OPTIONAL
                                                            else f"default {key.default!r}")
            ch = f", one of {', '.join(key.choices)}" if key.choices else ""
            out.append(f"{indent}{k} ({key.type}, {d}{ch}){': ' + key.doc if key.doc else ''}")
        return out

    def kinds(registry: Mapping[str, BlockKind], indent: str) -> list[str]:
        out = []
        for kind, bk in registry.items():
            out.append(f"{indent}kind = {kind!r}")
            out += keys(Schema({k: v for k, v in bk.schema.keys.items() if k != "kind"}), indent + "  ")
        return out

    lines: list[str] = []
    for t in TABLES:
        s = SCHEMAS[t]
        lines.append(f"[{t}]" if t != "limits" else "[[limits]]")
        if isinstance(s, Schema):
            lines += keys(s, "  ")
        else:
            lines += kinds(s, "  ")
        if t == "loop":
            lines.append("[loop.controller]")
            lines += kinds(CONTROLLERS, "  ")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------ reading
def load_spec(path: str | Path) -> dict[str, Any]:
    """Read a TOML spec file into a dict (not yet validated: see :func:`formulation_from_spec`).

    Raises
    ------
    InputError
        When the file does not exist, is a folder or cannot be read, or is not valid TOML (the message
        names the file and carries tomllib's message).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not a valid TOML file: {exc}") from exc
    except FileNotFoundError as exc:
        raise InputError(f"{path}: no such spec file") from exc
    except IsADirectoryError as exc:
        raise InputError(f"{path}: is a folder, not a spec file") from exc
    except (PermissionError, NotADirectoryError) as exc:
        raise InputError(f"{path}: cannot read the spec file: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a valid TOML file: {exc}") from exc


# ---------------------------------------------------------------------------------------- sections
def _signal_section(doc: dict[str, Any]) -> tuple[Any, str, dict[str, Any]]:
    if "signal" not in doc:
        raise InputError("signal: the spec needs a [signal] table")
    refuse = {"prbs": "'prbs' has no phases to optimise; use `crident signal` for a PRBS, or a multisine "
              "layout (flat, notch, zippered, modified-zippered, shifted, custom)"}
    sig = check_signal_table(doc["signal"], "signal", extra=SIGNAL_EXTRA, refuse_layouts=refuse)
    free = sig.pop("free")
    return build_layout(sig, "signal"), free, sig


def _plant_section(doc: dict[str, Any], T: float | None = None) -> Any:
    if "plant" not in doc:
        return None
    from crident.plants import LinearPlant, get_plant

    pl = PLANT_SCHEMA.check(doc["plant"], "plant")
    ss = [k for k in ("A", "B", "C", "D") if k in pl]
    if sum((("name" in pl), ("elements" in pl), bool(ss))) != 1:
        raise InputError("plant: give exactly one of plant.name (a registry name) and plant.elements, or a "
                         "state space (plant.A, B, C, optional D) instead of both")
    if ss:
        return _state_space_plant(pl, T)
    if "name" in pl:
        try:
            return get_plant(pl["name"])
        except (ValueError, KeyError) as exc:
            raise InputError(f"plant.name: {exc.args[0] if exc.args else exc}") from exc
    try:
        return LinearPlant(pl["elements"], name="spec")
    except (ValueError, TypeError) as exc:
        raise InputError(f"plant.elements: {exc}") from exc


def _state_space_plant(pl: dict[str, Any], T: float | None) -> Any:
    from crident.systems import DiscreteSS

    for k in ("A", "B", "C"):
        if k not in pl:
            raise InputError(f"plant.{k}: missing (a state-space plant needs A, B and C; D is optional)")
    mats = {}
    for k in ("A", "B", "C", "D"):
        if k in pl:
            mats[k] = as_float_array(f"plant.{k}", pl[k], ndim=2)
    if "D" not in mats:
        mats["D"] = np.zeros((mats["C"].shape[0], mats["B"].shape[1]))
    if T is None:
        raise InputError("plant: a state-space plant needs the sampling time of [signal] (signal.T)")
    try:
        return DiscreteSS(mats["A"], mats["B"], mats["C"], mats["D"], T, name="spec")
    except InputError as exc:
        raise InputError(f"plant: {exc}") from exc


def _call(bk: BlockKind, table: dict[str, Any], ctx: SpecContext) -> Any:
    """Run a factory; a ``ValueError`` of the block it builds (a value of the spec it refuses) becomes an
    :class:`InputError` at the table."""
    try:
        return bk.factory(table, ctx)
    except ValueError as exc:  # InputError included: prefix the table unless the message already names it
        if str(exc).startswith(ctx.where):
            raise
        raise InputError(f"{ctx.where}: {exc}") from exc


def _objective_section(doc: dict[str, Any], channels: dict[str, int]) -> tuple[Block, str]:
    raw = doc.get("objective", {})
    if not isinstance(raw, dict):
        Key("table").check(raw, "objective")
    kind = Key("string", "crest-factor", choices=tuple(OBJECTIVES)).check(raw.get("kind", "crest-factor"),
                                                                         "objective.kind")
    bk = OBJECTIVES[kind]
    table = bk.schema.check({"kind": kind, **raw}, "objective")
    made = _call(bk, table, SpecContext("objective", dict(channels)))
    block, label = made if isinstance(made, tuple) else (made, f"min {kind}")
    if not isinstance(block, Block):
        raise TypeError(f"the factory of objective kind {kind!r} returned {type(block).__name__}, not a Block")
    return block, label


def _limits_section(doc: dict[str, Any], channels: dict[str, int]) -> list[Block]:
    raw = doc.get("limits", [])
    if not isinstance(raw, list):
        raise InputError(f"limits: must be an array of tables ([[limits]]), got {type_name(raw)}")
    allowed = ", ".join(LIMITS)
    out: list[Block] = []
    seen: dict[tuple[str, str], int] = {}
    for i, lim in enumerate(raw):
        key = f"limits[{i}]"
        Key("table").check(lim, key)
        if "kind" not in lim:
            raise InputError(f"{key}.kind: missing; allowed: {allowed}")
        kind = lim["kind"]
        if not isinstance(kind, str) or kind not in LIMITS:
            raise InputError(f"{key}.kind: unknown kind {kind!r}; allowed: {allowed}")
        bk = LIMITS[kind]
        table = bk.schema.check(lim, key)
        if "signal" in table:
            sig = table["signal"]
            ctx_n = SpecContext(key, channels)
            ctx_n.channels_of(sig, f"{key}.signal", "a limit on ")
            if (kind, sig) in seen:
                raise InputError(f"{key}: a second {kind} limit on {sig!r} "
                                 f"(limits[{seen[kind, sig]}] already sets one); merge them into one table")
            seen[kind, sig] = i
        block = _call(bk, table, SpecContext(key, dict(channels)))
        if not isinstance(block, Block):
            raise TypeError(f"the factory of limit kind {kind!r} returned {type(block).__name__}, not a Block")
        out.append(block)
    return out


def _option_value(v: Any, key: str) -> Any:
    """A ``[solver.options]`` value: a string, number or boolean, or an array of them (a TOML date, time or
    table has no meaning to a backend)."""
    if isinstance(v, list):
        return [_option_value(x, f"{key}[{i}]") for i, x in enumerate(v)]
    if not isinstance(v, (str, int, float, bool)):
        raise InputError(f"{key}: must be a string, number or boolean (or an array of them), "
                         f"got {type_name(v)} {v!r}")
    return v


def _solver_section(doc: dict[str, Any]) -> dict[str, Any]:
    so = SOLVER_SCHEMA.check(doc.get("solver", {}), "solver")
    so["options"] = {k: _option_value(v, f"solver.options.{k}") for k, v in so["options"].items()}
    return {"solver": so["name"], "starts": so["starts"], "seed": so["seed"], "options": dict(so["options"]),
            "tol": so["tol"]}


def _decoupler(value: Any, plant: Any) -> Any:
    from crident.formulations.controllers import StaticGain, steady_state_decoupler

    if isinstance(value, str):
        if value == "none":
            return None
        if value == "steady-state":
            return steady_state_decoupler(plant)
        raise InputError(f"loop.decoupler: unknown value {value!r}; allowed: none, steady-state, or a matrix")
    K = as_float_array("loop.decoupler", value, ndim=2, layout="(m, m) (a constant matrix)")
    m = plant.shape[1]
    if K.shape[0] != m:
        raise InputError(f"loop.decoupler: must have one row per plant input ({m}), got shape {K.shape}")
    return StaticGain(K, name="decoupler")


def _loop_section(doc: dict[str, Any], plant: Any, T: float) -> ClosedLoop | None:
    """The ``[loop]`` table as a :class:`ClosedLoop` on the reference ``r`` (``None`` without it)."""
    if "loop" not in doc:
        return None
    lp = LOOP_SCHEMA.check(doc["loop"], "loop")
    if plant is None:
        raise InputError("loop: a closed-loop design needs the [plant] table (the plant of the loop)")
    raw = lp["controller"]
    allowed = ", ".join(CONTROLLERS)
    if "kind" not in raw:
        raise InputError(f"loop.controller.kind: missing; allowed: {allowed}")
    kind = raw["kind"]
    if not isinstance(kind, str) or kind not in CONTROLLERS:
        hint = " (kind 'mpc' is registered by importing crident.control)" if kind == "mpc" else ""
        raise InputError(f"loop.controller.kind: unknown kind {kind!r}; allowed: {allowed}{hint}")
    bk = CONTROLLERS[kind]
    table = bk.schema.check(raw, "loop.controller")
    ctx = LoopContext("loop.controller", plant, float(T))
    try:
        controller = bk.factory(table, ctx)
    except ValueError as exc:
        if str(exc).startswith("loop"):
            raise
        raise InputError(f"loop.controller: {exc}") from exc
    try:
        decoupler = _decoupler(lp["decoupler"], plant)
    except ValueError as exc:
        if str(exc).startswith("loop"):
            raise
        raise InputError(f"loop.decoupler: {exc}") from exc
    loop = ClosedLoop(plant, controller, decoupler, lift=True if lp["lift"] else None)
    try:
        poles = loop.poles(T)
    except ValueError as exc:
        raise InputError(f"loop: {exc}") from exc
    if poles is not None and poles.size and np.max(np.abs(poles)) >= 1.0:
        worst = poles[np.argsort(-np.abs(poles))][:3]
        raise InputError(f"loop: the closed loop is not stable (largest pole moduli {np.abs(worst).round(6).tolist()} "
                         ">= 1): it has no periodic steady state; retune loop.controller")
    return loop


def export_from_spec(spec: dict[str, Any]) -> dict[str, Any] | None:
    """The checked ``[export]`` table of a spec as keyword arguments (``stem`` and those of
    :func:`crident.export.plant_export`), or ``None`` when the spec has none.

    ``signal`` defaults to ``u`` (``r``, the setpoints, with ``[loop]``) and must be a published signal
    (``u``; ``y`` with a plant; ``r`` and ``e`` with a loop)."""
    if not isinstance(spec, dict) or "export" not in spec:
        return None
    loop = "loop" in spec
    opts = export_options(spec["export"], "export", default_signal="r" if loop else "u")
    published = ["u"] + (["y"] if "plant" in spec else []) + (["r", "e"] if loop else [])
    if opts["signal"] not in published:
        raise InputError(f"export.signal: unknown value {opts['signal']!r}; allowed: {', '.join(published)}")
    return opts


def _check_export(spec: dict[str, Any], channels: dict[str, int], layout: Any) -> None:
    """Check ``[export]`` against the design's channels before any solve (the export of a zero design of the
    same shape, so the messages are those of :func:`crident.export.plant_export`, at ``export.``)."""
    from crident.export import plant_export

    opts = export_from_spec(spec)
    if opts is None:
        return
    opts.pop("stem")
    sig = opts.pop("signal")
    n = channels.get(sig, layout.channels)  # r and e have the reference's channels
    try:
        plant_export(np.zeros((layout.Ns, n)), float(layout.T), **opts)
    except InputError as exc:
        raise InputError(f"export.{exc}") from exc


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
        Keyword arguments for :func:`crident.solvers.solve`: ``solver`` (a string, not yet checked
        against the solver registry), ``starts``, ``seed``, ``options``, ``tol`` and, when ``[signal]``
        names ``phases`` for a design with free phases, ``x0`` (those phases as the first start).

    Raises
    ------
    InputError
        Unknown table or key, wrong type or value, ``y`` without a plant, plant inputs that differ from
        the signal's channels; the message starts with the offending key.
    """
    if not isinstance(spec, dict):
        raise InputError(f"spec: must be a table, got {type_name(spec)}")
    for k in spec:
        if k not in TABLES:
            raise InputError(f"{k}: unknown table; allowed tables: {', '.join(TABLES)}")
    layout, free, sig = _signal_section(spec)
    plant = _plant_section(spec, float(layout.T))
    channels = {"u": layout.channels}
    looped = "loop" in spec
    if plant is not None:
        p, m = plant.shape
        if looped and p != layout.channels:
            raise InputError(f"plant: the loop's plant has {p} output(s) but [signal] (the reference r) has "
                             f"{layout.channels} channel(s) (signal.channels); they must be equal")
        if not looped and m != layout.channels:
            raise InputError(f"plant: the plant has {m} input(s) but [signal] has {layout.channels} "
                             "channel(s) (signal.channels); they must be equal")
        channels["u"] = m
        channels["y"] = p
    loop = _loop_section(spec, plant, float(layout.T))
    objective, label = _objective_section(spec, channels)
    limits = _limits_section(spec, channels)
    kw = _solver_section(spec)
    _check_export(spec, channels, layout)

    phases = None
    if free == "snow" or "phases" in sig:
        phases = phases_by_name(layout, sig.get("phases", DEFAULT_START_PHASES), sig.get("seed", 0))
    try:
        signal = Multisine(layout, free=free, phases=phases if free == "snow" else None,
                           **({"name": "r"} if loop is not None else {}))
    except ValueError as exc:
        raise InputError(f"signal.free: {exc}") from exc
    if free != "snow" and phases is not None:
        kw["x0"] = {f"{signal.name}.phase": phases}
    if loop is not None:  # Table 3's model: the loop lifts u and y, the formulation lifts nothing else
        return Formulation(signal, [loop], objective, limits, name=label,
                           lift=False if loop.lift else None), kw
    outputs = [LinearSteadyState(plant)] if plant is not None else []
    return Formulation(signal, outputs, objective, limits, name=label), kw
