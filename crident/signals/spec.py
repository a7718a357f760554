"""The ``[signal]`` table of the TOML specs, and the schema vocabulary every spec table is checked with.

A ``[signal]`` table is read by ``crident signal`` and, plus ``free``, by ``crident design``; the design
example of :mod:`crident.formulations.spec` (Table 2, case 3) shows one, a two-channel modified zippered
multisine (``layout`` is one of :data:`LAYOUT_NAMES`, ``phases`` one of
:data:`crident.signals.synthesis.PHASE_NAMES`; every key is listed in :data:`SIGNAL_KEYS`).

A ``custom`` layout lists its lines, either as ``lines = [[k, a], [k, a, c], ...]`` (harmonic ``k``,
cosine amplitude ``a``, optional zero-based channel ``c`` or list of channels; default every channel) or
as an array of tables::

    [signal]
    layout = "custom"
    Ns = 64
    T = 1.0
    channels = 2
    [[signal.lines]]
    index = 3
    amplitude = 1.0
    channels = [0]
    [[signal.lines]]
    index = 5
    amplitude = [0.5, 0.25]        # one per channel of the line
    channels = [0, 1]
    offset = [0.0, 1.5707963267948966]

(keys of a line: see :func:`crident.signals.layouts.custom`).

Schema vocabulary
-----------------
A :class:`Schema` maps each key of a table to a :class:`Key` (type, default, allowed values, minimum);
:meth:`Schema.check` validates a table generically, and every message starts with the offending key,
e.g. ``signal.Ns: must be an integer, got float 48.0``.  The spec tables of
:mod:`crident.formulations.spec` use the same vocabulary.

Errors are :class:`crident.errors.InputError`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from crident.errors import InputError
from crident.signals.layout import Layout
from crident.signals.layouts import COEFFICIENT_MODES, LAYOUTS, SECONDARY_PATTERNS, custom
from crident.signals.synthesis import PHASE_NAMES

__all__ = [
    "ALLOWED_KEYS",
    "KEYS_BY_LAYOUT",
    "LAYOUT_NAMES",
    "OPTIONAL",
    "REQUIRED",
    "REQUIRED_KEYS",
    "SIGNAL_KEYS",
    "Key",
    "Schema",
    "build_layout",
    "check_signal_table",
    "type_name",
]


class _Sentinel:
    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return self.name


REQUIRED = _Sentinel("REQUIRED")
"""Default of a key that must be given."""
OPTIONAL = _Sentinel("OPTIONAL")
"""Default of a key that may be absent (and is then left out of the checked table)."""

TYPES = ("int", "number", "string", "bool", "table", "array", "ints", "numbers", "strings", "number-or-numbers",
         "any")
"""Value types of a :class:`Key`: scalars, ``table``, ``array`` (any items), arrays of ``ints``, ``numbers``
or ``strings`` (a single string is taken as a one-element array), ``number-or-numbers`` (a scalar or an
array of numbers, e.g. one value per channel) and ``any`` (checked by the table's builder)."""


def type_name(v: Any) -> str:
    """The TOML name of the type of ``v`` (``integer``, ``float``, ``string``, ``array``, ``table`` ...)."""
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Key:
    """The schema of one key of a spec table.

    :meth:`check` returns the value of the key checked against its type, ``choices`` and ``minimum``
    (an :class:`~crident.errors.InputError` that names the key otherwise).

    Parameters
    ----------
    type : str
        One of :data:`TYPES`.
    default : object, optional
        The value when the key is absent; :data:`REQUIRED` (must be given) or :data:`OPTIONAL` (default:
        may be absent, no value filled in).
    choices : tuple of str, optional
        Allowed values of a ``string`` (or of every item of ``strings``).
    minimum : float, optional
        Smallest allowed value of a number (of every item of an array of numbers).
    exclusive : bool, optional
        ``True`` when the value must be strictly above ``minimum``.
    doc : str, optional
        One line for the documentation, and the hint of the "missing" message of a required key.
    """

    type: str
    default: Any = OPTIONAL
    choices: tuple[str, ...] | None = None
    minimum: float | None = None
    exclusive: bool = False
    doc: str = ""

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise InputError(f"Key.type: unknown value {self.type!r}; allowed: {', '.join(TYPES)}")

    # ------------------------------------------------------------------------------------ checks
    def _bound(self, v: float, key: str, shown: Any) -> None:
        if self.minimum is None:
            return
        if self.exclusive and not v > self.minimum:
            raise InputError(f"{key}: must be > {self.minimum:g}, got {shown!r}")
        if not self.exclusive and not v >= self.minimum:
            raise InputError(f"{key}: must be >= {self.minimum:g}, got {shown!r}")

    def _number(self, v: Any, key: str) -> float:
        if not _is_number(v):
            raise InputError(f"{key}: must be a number, got {type_name(v)} {v!r}")
        if not math.isfinite(v):
            raise InputError(f"{key}: must be finite, got {v!r}")
        return float(v)

    def _int(self, v: Any, key: str) -> int:
        if not _is_int(v):
            raise InputError(f"{key}: must be an integer, got {type_name(v)} {v!r}")
        return int(v)

    def _string(self, v: Any, key: str) -> str:
        if not isinstance(v, str):
            raise InputError(f"{key}: must be a string, got {type_name(v)} {v!r}")
        if self.choices is not None and v not in self.choices:
            raise InputError(f"{key}: unknown value {v!r}; allowed: {', '.join(self.choices)}")
        return v

    def check(self, v: Any, key: str) -> Any:
        """The checked value ``v`` of the key named ``key`` (the full path, for the messages).

        Raises
        ------
        InputError
            Wrong type, value not among ``choices``, value below ``minimum``.
        """
        t = self.type
        if t == "any":
            return v
        if t == "int":
            out = self._int(v, key)
            self._bound(out, key, v)
            return out
        if t == "number":
            num = self._number(v, key)
            self._bound(num, key, v)
            return num
        if t == "string":
            return self._string(v, key)
        if t == "bool":
            if not isinstance(v, bool):
                raise InputError(f"{key}: must be a boolean (true or false), got {type_name(v)} {v!r}")
            return v
        if t == "table":
            if not isinstance(v, dict):
                raise InputError(f"{key}: must be a table, got {type_name(v)} {v!r}")
            return dict(v)
        if t == "number-or-numbers":
            if isinstance(v, list):
                vals = [self._number(x, f"{key}[{i}]") for i, x in enumerate(v)]
                for x in vals:
                    self._bound(x, key, v)
                return vals
            if not _is_number(v):
                raise InputError(f"{key}: must be a number or an array of numbers, got {type_name(v)} {v!r}")
            num = self._number(v, key)
            self._bound(num, key, v)
            return num
        if t == "strings" and isinstance(v, str):
            v = [v]
        if not isinstance(v, list):
            raise InputError(f"{key}: must be an array, got {type_name(v)} {v!r}")
        if t == "array":
            return list(v)
        if t == "strings":
            if not v:
                allowed = f" ({', '.join(self.choices)})" if self.choices else ""
                raise InputError(f"{key}: must be a non-empty array of strings{allowed}, got {v!r}")
            return [self._string(x, f"{key}[{i}]") for i, x in enumerate(v)]
        item = self._int if t == "ints" else self._number
        out_list = [item(x, f"{key}[{i}]") for i, x in enumerate(v)]
        for x in out_list:
            self._bound(x, key, v)
        return out_list


@dataclass(frozen=True)
class Schema:
    """The keys of one spec table (in documentation order) and the keys it refuses with a reason.

    Parameters
    ----------
    keys : mapping of str to Key
        Every key the table may hold.
    refuse : mapping of str to str, optional
        Keys that are refused with a specific reason (e.g. ``{"aggregate": "applies only to kind
        'crest-factor'"}``) instead of the generic "unknown key".
    doc : str, optional
        One line describing the table.
    """

    keys: Mapping[str, Key]
    refuse: Mapping[str, str] = field(default_factory=dict)
    doc: str = ""

    @property
    def allowed(self) -> tuple[str, ...]:
        """The key names, in order."""
        return tuple(self.keys)

    def check(self, table: Any, where: str) -> dict[str, Any]:
        """Validate ``table`` (named ``where`` in the messages) and fill in the defaults.

        Returns
        -------
        dict
            The checked values; absent :data:`OPTIONAL` keys are left out.

        Raises
        ------
        InputError
            ``where.key: unknown key; allowed: ...``, ``where.key: missing``, or the message of
            :meth:`Key.check`.
        """
        if not isinstance(table, dict):
            raise InputError(f"{where}: must be a table, got {type_name(table)} {table!r}")
        for k in table:
            if k in self.refuse:
                raise InputError(f"{where}.{k}: {self.refuse[k]}")
            if k not in self.keys:
                raise InputError(f"{where}.{k}: unknown key; allowed: {', '.join(self.keys)}")
        out: dict[str, Any] = {}
        for k, spec in self.keys.items():
            if k in table:
                out[k] = spec.check(table[k], f"{where}.{k}")
            elif spec.default is REQUIRED:
                hint = f"; allowed: {', '.join(spec.choices)}" if spec.choices else (
                    f" ({spec.doc})" if spec.doc else "")
                raise InputError(f"{where}.{k}: missing{hint}")
            elif spec.default is not OPTIONAL:
                out[k] = spec.default
        return out


# ----------------------------------------------------------------------------------- [signal]
LAYOUT_NAMES: tuple[str, ...] = (*LAYOUTS.keys(), "prbs", "custom")
"""Every ``layout`` of a ``[signal]`` table."""

SIGNAL_KEYS: dict[str, Key] = {
    "layout": Key("string", REQUIRED, doc=f"one of {', '.join(LAYOUT_NAMES)}"),
    "channels": Key("int", minimum=1, doc="number of input channels m (default 1)"),
    "ns": Key("int", doc="primary lines per channel"),
    "Ns": Key("int", doc="samples per period"),
    "T": Key("number", minimum=0.0, exclusive=True, doc="sampling time, minutes"),
    "delta": Key("int", doc="low-frequency lines"),
    "na": Key("int", doc="secondary lines"),
    "hf": Key("number", doc="relative coefficient of the secondary lines"),
    "lf": Key("number", doc="relative coefficient of the low-frequency lines"),
    "gamma": Key("number", doc="correlated-harmonic factor of the modified zippered spectrum"),
    "direction": Key("numbers", doc="input direction v, one entry per channel"),
    "secondary": Key("string", doc=f"secondary-band pattern, {' | '.join(SECONDARY_PATTERNS)}"),
    "snow": Key("numbers", doc="[low, high] amplitude-scale bounds of the snow lines"),
    "coefficient": Key("string", doc=f"reading of hf/lf, {' | '.join(COEFFICIENT_MODES)}"),
    "suppress": Key("ints", doc="harmonic multiples to drop"),
    "phases": Key("string", doc=f"phasing rule, {' | '.join(PHASE_NAMES)}"),
    "seed": Key("int", minimum=0, doc="seed of random phases, an integer >= 0"),
    "shift": Key("int", doc="shift D in samples (shifted, prbs)"),
    "nr": Key("int", doc="PRBS register length"),
    "switch": Key("int", doc="PRBS switching time, samples"),
    "amplitude": Key("number", doc="cosine amplitude of a primary line (PRBS level)"),
    "lines": Key("array", doc="custom lines: [[k, a], [k, a, c], ...] or [[signal.lines]] tables"),
}
"""Type of every key a ``[signal]`` table may hold."""

_COMMON = ("layout", "T", "amplitude")
_MULTISINE = ("Ns", "ns", "phases", "seed", "suppress", "coefficient")
KEYS_BY_LAYOUT: dict[str, tuple[str, ...]] = {
    "flat": (*_COMMON, *_MULTISINE, "channels", "hf"),
    "notch": (*_COMMON, *_MULTISINE, "channels", "delta", "lf", "hf"),
    "zippered": (*_COMMON, *_MULTISINE, "channels", "delta", "na", "hf", "lf", "snow"),
    "modified-zippered": (*_COMMON, *_MULTISINE, "channels", "delta", "na", "hf", "lf", "gamma",
                          "direction", "secondary"),
    "shifted": (*_COMMON, *_MULTISINE, "channels", "delta", "na", "hf", "lf", "shift"),
    "custom": ("layout", "T", "Ns", "channels", "lines", "phases", "seed"),
    "prbs": (*_COMMON, "channels", "nr", "switch", "shift"),
}
"""Keys each layout accepts in the ``[signal]`` table."""

ALLOWED_KEYS: tuple[str, ...] = tuple(SIGNAL_KEYS)
"""Every key a ``[signal]`` table may hold (the union of :data:`KEYS_BY_LAYOUT`)."""

REQUIRED_KEYS: dict[str, tuple[str, ...]] = {
    "flat": ("T", "Ns", "ns"),
    "notch": ("T", "Ns", "ns", "delta", "lf"),
    "zippered": ("T", "Ns", "ns"),
    "modified-zippered": ("T", "Ns", "ns"),
    "shifted": ("T", "Ns", "ns"),
    "custom": ("T", "Ns", "lines"),
    "prbs": ("T", "nr", "switch"),
}
"""Keys each layout needs."""


def check_signal_table(table: Any, where: str = "signal", extra: Mapping[str, Key] | None = None,
                       refuse_layouts: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Validate a ``[signal]`` table; returns a checked copy (no defaults filled in).

    Parameters
    ----------
    table : dict
        The table as parsed from TOML.
    where : str, optional
        Its name in the messages (default ``"signal"``).
    extra : mapping of str to Key, optional
        Further keys the caller accepts (``crident design`` adds ``free``); they apply to every layout
        and are checked, defaults included, by their :class:`Key`.
    refuse_layouts : mapping of str to str, optional
        Layouts the caller does not take, with the reason (``signal.layout: <reason>``).

    Raises
    ------
    InputError
        Not a table, unknown key, wrong type, unknown layout, a key that does not apply to the layout, a
        missing required key, an unknown phasing rule, more than one channel on a single-channel layout;
        the message starts with the offending key (``signal.Ns: ...``) or with ``signal:`` for a rule of
        the layout.
    """
    extra = dict(extra or {})
    keys = {**SIGNAL_KEYS, **extra}
    if not isinstance(table, dict):
        raise InputError(f"{where}: must be a table, got {type_name(table)} {table!r}")
    for k in table:
        if k not in keys:
            raise InputError(f"{where}.{k}: unknown key; allowed: {', '.join(keys)}")
    out = {k: keys[k].check(v, f"{where}.{k}") for k, v in table.items()}
    for k, spec in extra.items():
        if k not in out and spec.default is not OPTIONAL and spec.default is not REQUIRED:
            out[k] = spec.default
    if "layout" not in out:
        raise InputError(f"{where}: [{where}] needs the key 'layout' (one of {', '.join(LAYOUT_NAMES)})")
    name = out["layout"]
    if refuse_layouts and name in refuse_layouts:
        raise InputError(f"{where}.layout: {refuse_layouts[name]}")
    if name not in KEYS_BY_LAYOUT:
        raise InputError(f"{where}: unknown layout {name!r} for key 'layout'; allowed layouts: "
                         f"{', '.join(LAYOUT_NAMES)}")
    allowed = (*KEYS_BY_LAYOUT[name], *extra)
    bad = [k for k in out if k not in allowed]
    if bad:
        raise InputError(f"{where}: key {bad[0]!r} does not apply to layout {name!r}; keys for {name!r}: "
                         f"{', '.join(allowed)}")
    missing = [k for k in REQUIRED_KEYS[name] if k not in out]
    if missing:
        raise InputError(f"{where}: layout {name!r} needs the key {missing[0]!r} in [{where}]")
    if "phases" in out and out["phases"] not in PHASE_NAMES:
        raise InputError(f"{where}: key 'phases' must be one of {', '.join(PHASE_NAMES)}, got {out['phases']!r}")
    if name in ("flat", "notch") and out.get("channels", 1) != 1:
        raise InputError(f"{where}: key 'channels' must be 1 for the single-channel layout {name!r}, "
                         f"got {out['channels']!r}")
    return out


def _custom_lines(raw: list[Any], where: str) -> list[dict[str, Any]]:
    """``[k, a]`` / ``[k, a, c]`` pairs and line tables as the line dicts of :func:`layouts.custom`."""
    lines: list[dict[str, Any]] = []
    for i, ln in enumerate(raw):
        if isinstance(ln, dict):
            lines.append(dict(ln))
        elif isinstance(ln, list) and len(ln) in (2, 3):
            d: dict[str, Any] = {"index": ln[0], "amplitude": ln[1]}
            if len(ln) == 3:
                d["channels"] = ln[2]
            lines.append(d)
        else:
            raise InputError(f"{where}.lines[{i}]: must be [index, amplitude], [index, amplitude, channel] or a "
                             f"table with index and amplitude, got {ln!r}")
    return lines


def build_layout(table: dict[str, Any], where: str = "signal") -> Layout:
    """The :class:`Layout` of a checked multisine ``[signal]`` table (see :func:`check_signal_table`).

    Raises
    ------
    InputError
        ``prbs`` (a time-domain signal, no layout) or a parameter the layout constructor refuses; the
        message starts with ``signal:`` (or ``signal.lines[i]...`` for a custom line).
    """
    name = table["layout"]
    if name == "prbs":
        raise InputError(f"{where}.layout: 'prbs' is a time-domain signal without a spectrum layout")
    try:
        if name == "custom":
            try:
                return custom(table["Ns"], table["T"], _custom_lines(table["lines"], where),
                              channels=table.get("channels"))
            except InputError as exc:
                msg = str(exc)
                raise InputError(f"{where}.{msg}" if msg.startswith("lines") else f"{where}: {msg}") from exc
        kw: dict[str, Any] = {k: table[k] for k in ("Ns", "T", "ns", "delta", "na", "hf", "lf", "gamma",
                                                    "direction", "secondary", "snow", "suppress",
                                                    "amplitude", "coefficient") if k in table}
        if name in ("zippered", "modified-zippered", "shifted"):
            kw["channels"] = table.get("channels", 1)
        if name == "shifted" and "shift" in table:
            kw["D"] = table["shift"]
        return LAYOUTS[name](**kw)
    except InputError as exc:
        if str(exc).startswith(where):
            raise
        raise InputError(f"{where}: {exc}") from exc
    except (ValueError, TypeError) as exc:
        raise InputError(f"{where}: {exc}") from exc
