"""The session spec of an identification-test monitoring session (TOML in and out).

A spec file::

    [session]
    name = "siso"
    T = 1.0                     # sampling time, min (every stage)
    seed = 1                    # noise seed: cycle noise is SeedSequence([seed, stage, cycle])

    [plant]
    source = "simulate"         # or "user": the cycles come through Session.feed
    name = "siso_table10"       # a plant of plants.named (source = "simulate")
    noise_variance = 0.01       # white output noise per output

    [controller]
    kind = "mpc"                # PH, MH, Ywt, Uwt; or kind = "pi" with lam, tau (2.132)
    PH = 20
    MH = 3
    Ywt = [1.0]
    Uwt = [0.1]

    [weight]
    kind = "4.6"                # Mp, wB, A of (4.6)/(4.63); or kind = "4.116"
    Mp = 2.0
    wB = 0.1
    A = 0.0

    [estimator]
    method = "etfe"             # or "spa": Hamming-window spectral analysis with the bound (4.39)
    level = 0.95
    # lags = 64                 # spa: the lag window width (a stage's own ``lags`` overrides it)
    # form = "corrected"        # spa: or "literal", (4.39) as printed (an extra 1/Ns)

    [fit]
    kind = "arx"                # order = [na, nb, nk]; or kind = "mfd" with orders = [a, b, d]
    order = [2, 2, 1]
    weighted = false            # mfd only: the control-relevant (weighted) fit

    [policy]
    share = 1.0                 # share of the band's lines on which c_S must be available
    gate = "refuse"             # closed-loop safety gate (crident.monitoring.gate): "off", "refuse" or "detune"
    gate_factor = 2.0           # detune: the MPC's Uwt scale times this per step
    gate_steps = 6              # detune: at most this many steps

    [[stages]]
    name = "stage1"
    kind = "open"               # or "closed" (the cycle is the reference)
    max_cycles = 4
    skip_cycles = 1
    uwt_scale = 1.0
    # lags = 32                 # spa: this stage's lag window width
    [stages.signal]             # one of: a [signal] table (crident.signals.spec), cycle = [[...], ...]
    layout = "flat"             # (one period, (Ns, m)), or recipe = "module:function" with [stages.params]
    Ns = 64
    T = 1.0
    ns = 10

Every field is checked when read; an :class:`crident.errors.InputError` names the field (``stages[1].max_cycles``).
"""

from __future__ import annotations

import copy
import importlib
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crident.errors import (
    InputError,
    as_float_array,
    require_bool,
    require_choice,
    require_finite,
    require_fraction,
    require_int,
)

__all__ = ["ControllerSpec", "DESIGN_RECIPES", "FitSpec", "PlantSpec", "SessionSpec", "StageSpec", "WeightSpec",
           "register_design", "spec_differences"]

METHODS = ("etfe", "spa")
"""The response estimators of a session (``estimator.method``)."""

DESIGN_RECIPES: dict[str, Callable[..., Any]] = {}
"""Registered design recipes: name -> factory ``(**params) -> design`` (see :func:`register_design`)."""


def register_design(name: str, factory: Callable[..., Any]) -> None:
    """Register a design recipe for ``recipe = "name"`` in a stage of a spec.

    Parameters
    ----------
    name : str
        The recipe's name (no ``:``; a ``"module:function"`` recipe is imported instead).
    factory : callable
        ``factory(**params)`` returns a design: an array ``(Ns, m)`` of one period, or an object with
        ``cycle(stage_index) -> ndarray (Ns, m)`` (optionally ``layout``, ``T``, ``Ns``, ``kind``,
        ``controller``).
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise InputError(f"name must be a non-empty recipe name without ':', got {name!r}")
    if not callable(factory):
        raise InputError(f"factory must be callable, got {factory!r}")
    DESIGN_RECIPES[name] = factory


def _table(doc: Mapping[str, Any], key: str, where: str, required: bool = True) -> dict[str, Any]:
    v = doc.get(key)
    if v is None:
        if required:
            raise InputError(f"{where}: the spec needs a [{key}] table")
        return {}
    if not isinstance(v, dict):
        raise InputError(f"{where}.{key} must be a table, got {type(v).__name__}")
    return dict(v)


def _unknown(table: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for k in table:
        if k not in allowed:
            raise InputError(f"{where}.{k}: unknown key; allowed: {', '.join(allowed)}")


def _str(name: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise InputError(f"{name} must be a non-empty string, got {v!r}")
    return v


def _floats(name: str, v: Any, n: int | None = None) -> tuple[float, ...]:
    a = as_float_array(name, [v] if np.isscalar(v) else v, ndim=1)
    if n is not None and a.size != n:
        raise InputError(f"{name} must have {n} values, got {a.size}")
    if np.any(a < 0):
        raise InputError(f"{name} must be >= 0 everywhere, got {a.tolist()}")
    return tuple(float(x) for x in a)


def _ints(name: str, v: Any, n: int, low: int) -> tuple[int, ...]:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise InputError(f"{name} must be a list of {n} integers, got {v!r}")
    return tuple(require_int(f"{name}[{i}]", x, low) for i, x in enumerate(v))


# ------------------------------------------------------------------------------------------------ parts
@dataclass(frozen=True)
class PlantSpec:
    """Where the cycles come from.

    Attributes
    ----------
    source : {"simulate", "user"}
        A named plant simulated with seeded white output noise, or cycles supplied by
        :meth:`crident.monitoring.Session.feed`.
    name : str or None
        A plant of :data:`plants.named.PLANTS` (``source = "simulate"``).
    noise_variance : float
        Variance of the white noise on each output, ``>= 0`` (output units squared).
    """

    source: str = "simulate"
    name: str | None = None
    noise_variance: float = 0.0

    @classmethod
    def from_dict(cls, t: Mapping[str, Any], where: str = "plant") -> PlantSpec:
        _unknown(t, ("source", "name", "noise_variance"), where)
        source = require_choice(f"{where}.source", t.get("source", "simulate"), ("simulate", "user"))
        name = t.get("name")
        if source == "simulate":
            from crident.plants.named import PLANTS

            name = require_choice(f"{where}.name", name, tuple(PLANTS))
        elif name is not None:
            name = _str(f"{where}.name", name)
        var = require_finite(f"{where}.noise_variance", t.get("noise_variance", 0.0), nonnegative=True)
        return cls(source, name, var)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"source": self.source, "noise_variance": self.noise_variance}
        if self.name is not None:
            d["name"] = self.name
        return d

    def plant(self) -> Any:
        """A fresh instance of the named plant (``source = "simulate"``)."""
        from crident.plants.named import PLANTS

        if self.name is None:
            raise InputError("plant.name: a simulated session needs a named plant")
        return PLANTS[self.name]()


@dataclass(frozen=True)
class ControllerSpec:
    """The controller designed on each fitted model.

    Attributes
    ----------
    kind : {"mpc", "pi"}
        The unconstrained MPC (``PH``, ``MH``, ``Ywt``, ``Uwt``; :class:`crident.control.MPC`) or the PI with
        steady-state decoupler of (2.132) (``lam``, ``tau``; :func:`crident.control.pi_controller`).
    PH, MH : int
        Prediction and move horizons, samples.
    Ywt, Uwt : tuple of float
        Output and move weights (one per output / input; ``Uwt`` is scaled by each stage's ``uwt_scale``).
    lam : float
        PI closed-loop time constant, min.
    tau : tuple of float
        PI integral times, min (one value or one per input).
    """

    kind: str = "mpc"
    PH: int = 20
    MH: int = 3
    Ywt: tuple[float, ...] = (1.0,)
    Uwt: tuple[float, ...] = (0.1,)
    lam: float = 25.0
    tau: tuple[float, ...] = (75.0,)

    @classmethod
    def from_dict(cls, t: Mapping[str, Any], where: str = "controller") -> ControllerSpec:
        kind = require_choice(f"{where}.kind", t.get("kind", "mpc"), ("mpc", "pi"))
        if kind == "mpc":
            _unknown(t, ("kind", "PH", "MH", "Ywt", "Uwt"), where)
            PH = require_int(f"{where}.PH", t.get("PH", 20), 1)
            MH = require_int(f"{where}.MH", t.get("MH", 3), 1, PH)
            return cls("mpc", PH, MH, _floats(f"{where}.Ywt", t.get("Ywt", [1.0])),
                       _floats(f"{where}.Uwt", t.get("Uwt", [0.1])))
        _unknown(t, ("kind", "lam", "tau"), where)
        lam = require_finite(f"{where}.lam", t.get("lam", 25.0), positive=True)
        tau = _floats(f"{where}.tau", t.get("tau", [75.0]))
        if any(x <= 0 for x in tau):
            raise InputError(f"{where}.tau must be > 0 everywhere, got {list(tau)}")
        return cls("pi", lam=lam, tau=tau)

    def to_dict(self) -> dict[str, Any]:
        if self.kind == "mpc":
            return {"kind": "mpc", "PH": self.PH, "MH": self.MH, "Ywt": list(self.Ywt), "Uwt": list(self.Uwt)}
        return {"kind": "pi", "lam": self.lam, "tau": list(self.tau)}


@dataclass(frozen=True)
class WeightSpec:
    """The performance weight on ``S``: (4.6)/(4.63) ``W_p = (s/Mp + wB)/(s + wB A)`` or the case study's (4.116)."""

    kind: str = "4.6"
    Mp: float = 2.0
    wB: float = 0.1
    A: float = 0.0

    @classmethod
    def from_dict(cls, t: Mapping[str, Any], where: str = "weight") -> WeightSpec:
        kind = require_choice(f"{where}.kind", t.get("kind", "4.6"), ("4.6", "4.116"))
        if kind == "4.116":
            _unknown(t, ("kind",), where)
            return cls("4.116")
        _unknown(t, ("kind", "Mp", "wB", "A"), where)
        return cls("4.6", require_finite(f"{where}.Mp", t.get("Mp", 2.0), positive=True),
                   require_finite(f"{where}.wB", t.get("wB", 0.1), positive=True),
                   require_finite(f"{where}.A", t.get("A", 0.0), nonnegative=True))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "4.116"} if self.kind == "4.116" else {"kind": "4.6", "Mp": self.Mp, "wB": self.wB,
                                                                "A": self.A}

    def weight(self) -> Any:
        """The :class:`crident.robust.Weight`."""
        from crident.robust import performance_weight, weight_4_116

        return weight_4_116() if self.kind == "4.116" else performance_weight(self.Mp, self.wB, self.A)


@dataclass(frozen=True)
class FitSpec:
    """The model fitted at every analysed cycle.

    ``kind = "arx"``: :class:`crident.estimation.ARX` of ``order = (na, nb, nk)`` on the stage's kept cycles.
    ``kind = "mfd"``: :func:`crident.estimation.crpe_fit` of ``orders = (a, b, d)`` on the ETFE, unweighted or
    (``weighted``) with the control-relevant weights of the session's controller.
    """

    kind: str = "arx"
    order: tuple[int, int, int] = (2, 2, 1)
    orders: tuple[int, int, int] = (1, 1, 1)
    weighted: bool = False

    @classmethod
    def from_dict(cls, t: Mapping[str, Any], where: str = "fit") -> FitSpec:
        kind = require_choice(f"{where}.kind", t.get("kind", "arx"), ("arx", "mfd"))
        if kind == "arx":
            _unknown(t, ("kind", "order"), where)
            o = _ints(f"{where}.order", t.get("order", [2, 2, 1]), 3, 0)
            if o[0] < 0 or o[1] < 1:
                raise InputError(f"{where}.order: nb must be >= 1, got {list(o)}")
            return cls("arx", o)
        _unknown(t, ("kind", "orders", "weighted"), where)
        return cls("mfd", orders=_ints(f"{where}.orders", t.get("orders", [1, 1, 1]), 3, 1),
                   weighted=require_bool(f"{where}.weighted", t.get("weighted", False)))

    def to_dict(self) -> dict[str, Any]:
        if self.kind == "arx":
            return {"kind": "arx", "order": list(self.order)}
        return {"kind": "mfd", "orders": list(self.orders), "weighted": self.weighted}


@dataclass
class StageSpec:
    """One stage of the schedule.

    Attributes
    ----------
    name : str
        The stage's name (folder names ``<name>-c<cycle>``).
    kind : {"open", "closed"}
        Open loop (the design is the plant input) or closed loop (the design is the reference).
    max_cycles : int
        Cycles run at most in the stage, ``>= 1``.
    skip_cycles : int
        Leading cycles of the stage left out of its analysis (transient), ``>= 0``.
    uwt_scale : float
        Factor on the controller's ``Uwt`` at this stage, ``> 0``.
    lags : int or None
        The Hamming lag window width of the stage's spectral analysis (``estimator.method = "spa"``),
        ``1 <= lags < Ns``; ``None``: the session's ``estimator.lags``.
    design : Any
        One period: ``{"signal": {...}}`` (a ``[signal]`` table), ``{"cycle": [[...]]}``, ``{"recipe": name,
        "params": {...}}``, an array ``(Ns, m)``, or an object with ``cycle(stage_index) -> (Ns, m)`` and
        optionally ``layout`` (the ETFE's lines), ``T``, ``kind``, ``controller`` (closed loop) and
        ``prepare(context)``, called when the stage starts with ``{"stage", "analysis", "model", "gain"}`` of the
        last analysed cycle (``None`` before any): the hook of a redesign from the fitted gain.
    """

    name: str
    kind: str = "open"
    max_cycles: int = 3
    skip_cycles: int = 1
    uwt_scale: float = 1.0
    design: Any = None
    lags: int | None = None

    def to_dict(self, index: int = 0) -> dict[str, Any]:
        """The stage as plain data; a design given as an array or object is written as its ``cycle``."""
        d: dict[str, Any] = {"name": self.name, "kind": self.kind, "max_cycles": self.max_cycles,
                             "skip_cycles": self.skip_cycles, "uwt_scale": self.uwt_scale}
        if self.lags is not None:
            d["lags"] = self.lags
        des = self.design
        if isinstance(des, dict):
            d.update(copy.deepcopy(des))
        else:
            d["cycle"] = np.asarray(design_cycle(des, index), dtype=float).tolist()
            layout = getattr(des, "layout", None)
            if layout is not None:
                d["layout"] = layout.to_dict()
            K = getattr(des, "controller", None)
            if K is not None:
                from crident.systems import to_discrete

                d["controller"] = ss_to_dict(to_discrete(K, getattr(des, "T", None)))
        return d


_DESIGN_KEYS = ("signal", "cycle", "layout", "controller", "recipe", "params")


def ss_to_dict(K: Any) -> dict[str, Any]:
    """A discrete state space (``A``, ``B``, ``C``, ``D``, ``T``) as plain data, floats repr-exact in JSON and TOML."""
    n, k, p = K.A.shape[0], K.B.shape[1], K.C.shape[0]
    return {"A": np.asarray(K.A, float).tolist(), "B": np.asarray(K.B, float).tolist(),
            "C": np.asarray(K.C, float).tolist(), "D": np.asarray(K.D, float).tolist(), "T": float(K.T),
            "shape": [n, k, p]}


def ss_from_dict(d: Mapping[str, Any], where: str = "controller") -> Any:
    """The :class:`crident.systems.DiscreteSS` of :func:`ss_to_dict` (checked: shapes, finite entries, ``T``)."""
    from crident.systems import DiscreteSS

    if not isinstance(d, Mapping) or any(k not in d for k in ("A", "B", "C", "D", "T", "shape")):
        raise InputError(f"{where} must be a table with A, B, C, D, T and shape = [states, inputs, outputs]")
    n, k, p = _ints(f"{where}.shape", list(d["shape"]), 3, 0)

    def arr(key: str, r: int, c: int) -> np.ndarray:
        a = np.asarray(d[key], dtype=float) if np.size(d[key]) else np.zeros((r, c))
        if a.size != r * c or not np.all(np.isfinite(a)):
            raise InputError(f"{where}.{key} must be {r} x {c} finite numbers")
        return a.reshape(r, c)

    return DiscreteSS(arr("A", n, n), arr("B", n, k), arr("C", p, n), arr("D", p, k),
                      require_finite(f"{where}.T", d["T"], positive=True), name="controller")


class _CycleDesign:
    """A design given as one period, with its layout and controller when known."""

    def __init__(self, x: np.ndarray, layout: Any = None, controller: Any = None) -> None:
        self._x = x
        self.layout = layout
        self.controller = controller
        if layout is not None:
            self.T = float(layout.T)

    def cycle(self, stage_index: int) -> np.ndarray:
        return self._x


def _stage(t: Any, i: int, base: Path | None) -> StageSpec:
    where = f"stages[{i}]"
    if not isinstance(t, dict):
        raise InputError(f"{where} must be a table, got {type(t).__name__}")
    _unknown(t, ("name", "kind", "max_cycles", "skip_cycles", "uwt_scale", "lags", *_DESIGN_KEYS), where)
    from crident.io import check_stage_name

    name = _str(f"{where}.name", t.get("name", f"stage{i + 1}"))
    try:
        check_stage_name(name)
    except InputError as exc:
        raise InputError(f"{where}.name: {exc}") from exc
    kind = require_choice(f"{where}.kind", t.get("kind", "open"), ("open", "closed"))
    mc = require_int(f"{where}.max_cycles", t.get("max_cycles", 3), 1)
    sk = require_int(f"{where}.skip_cycles", t.get("skip_cycles", 1), 0, mc - 1)
    us = require_finite(f"{where}.uwt_scale", t.get("uwt_scale", 1.0), positive=True)
    lags = require_int(f"{where}.lags", t.get("lags"), 1, optional=True)
    given = [k for k in ("signal", "cycle", "recipe") if k in t]
    if len(given) != 1:
        raise InputError(f"{where}: give exactly one design: a [{where}.signal] table, cycle = [[...]] or "
                         f"recipe = \"name\"; got {given or 'none'}")
    des: dict[str, Any] = {k: copy.deepcopy(t[k]) for k in _DESIGN_KEYS if k in t}
    if "params" in des and "recipe" not in des:
        raise InputError(f"{where}.params: only a recipe takes params")
    for k in ("layout", "controller"):
        if k in des and "cycle" not in des:
            raise InputError(f"{where}.{k}: only a design given as cycle = [[...]] takes a {k} table")
    if "layout" in des:
        _layout_of(des["layout"], f"{where}.layout")
    if "controller" in des:
        ss_from_dict(des["controller"], f"{where}.controller")
    if "signal" in des:
        from crident.signals.spec import check_signal_table

        des["signal"] = check_signal_table(des["signal"], f"{where}.signal")
        if des["signal"]["layout"] == "prbs":
            raise InputError(f"{where}.signal.layout: a monitoring stage needs a multisine layout (the ETFE reads "
                             "its lines), not 'prbs'")
    elif "cycle" in des:
        as_float_array(f"{where}.cycle", des["cycle"], ndim=2, min_rows=2)
    else:
        _str(f"{where}.recipe", des["recipe"])
        if not isinstance(des.get("params", {}), dict):
            raise InputError(f"{where}.params must be a table")
    return StageSpec(name, kind, mc, sk, us, des, lags)


def _check_stage(st: Any, i: int) -> StageSpec:
    """A stage given in Python (a :class:`StageSpec` or a table) checked like one read from TOML."""
    if isinstance(st, Mapping):
        return _stage(dict(st), i, None)
    if not isinstance(st, StageSpec):
        raise InputError(f"stages[{i}] must be a StageSpec or a table, got {type(st).__name__}")
    if isinstance(st.design, Mapping):
        extra = {} if st.lags is None else {"lags": st.lags}
        return _stage({**st.design, "name": st.name, "kind": st.kind, "max_cycles": st.max_cycles,
                       "skip_cycles": st.skip_cycles, "uwt_scale": st.uwt_scale, **extra}, i, None)
    where = f"stages[{i}]"
    chk = _stage({"name": st.name, "kind": st.kind, "max_cycles": st.max_cycles, "skip_cycles": st.skip_cycles,
                  "uwt_scale": st.uwt_scale, "cycle": [[0.0], [0.0]],
                  **({} if st.lags is None else {"lags": st.lags})}, i, None)
    if st.design is None:
        raise InputError(f"{where}.design: a stage needs a design (an array (Ns, m) or an object with cycle())")
    if not (hasattr(st.design, "cycle") and callable(st.design.cycle)):
        as_float_array(f"{where}.design", st.design, ndim=2, min_rows=2)
    return StageSpec(chk.name, chk.kind, chk.max_cycles, chk.skip_cycles, chk.uwt_scale, st.design, chk.lags)


def design_cycle(design: Any, stage_index: int) -> np.ndarray:
    """One period ``(Ns, m)`` of a stage's design (see :class:`StageSpec`), checked finite."""
    if isinstance(design, dict):
        design = build_design(design, "design")
    if hasattr(design, "cycle") and callable(design.cycle):
        x = design.cycle(stage_index)
    else:
        x = design
    return as_float_array("design", x, ndim=2, min_rows=2)


class _SignalDesign:
    """A design from a ``[signal]`` table: its layout and one synthesised period."""

    def __init__(self, table: dict[str, Any], where: str) -> None:
        from crident.signals.spec import build_layout
        from crident.signals.synthesis import phases_by_name

        self.layout = build_layout(table, where)
        self.T = float(self.layout.T)
        self.Ns = int(self.layout.Ns)
        self._x = self.layout.synthesize(phases_by_name(self.layout, table.get("phases", "schroeder"),
                                                        table.get("seed", 0)))

    def cycle(self, stage_index: int) -> np.ndarray:
        return self._x


def _layout_of(d: Any, where: str) -> Any:
    from crident.signals.layout import Layout

    if not isinstance(d, Mapping):
        raise InputError(f"{where} must be a table (Layout.to_dict)")
    try:
        return Layout.from_dict(dict(d))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: not a layout ({exc!r})") from exc


def build_design(des: Mapping[str, Any], where: str) -> Any:
    """The design object of a stage's design table (``signal``, ``cycle`` or ``recipe``)."""
    if "signal" in des:
        return _SignalDesign(dict(des["signal"]), f"{where}.signal")
    if "cycle" in des:
        x = as_float_array(f"{where}.cycle", des["cycle"], ndim=2, min_rows=2)
        if "layout" not in des and "controller" not in des:
            return x
        return _CycleDesign(x, _layout_of(des["layout"], f"{where}.layout") if "layout" in des else None,
                            ss_from_dict(des["controller"], f"{where}.controller") if "controller" in des else None)
    name = des["recipe"]
    params = dict(des.get("params", {}))
    if name in DESIGN_RECIPES:
        factory = DESIGN_RECIPES[name]
    elif ":" in name:
        mod, _, attr = name.partition(":")
        try:
            factory = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as exc:
            raise InputError(f"{where}.recipe: cannot import {name!r} ({exc})") from exc
    else:
        raise InputError(f"{where}.recipe: unknown recipe {name!r}; registered: {sorted(DESIGN_RECIPES)} (or give "
                         "'module:function')")
    try:
        return factory(**params)
    except TypeError as exc:
        raise InputError(f"{where}.params: the recipe {name!r} refuses them ({exc})") from exc


# ------------------------------------------------------------------------------------------------ session
@dataclass
class SessionSpec:
    """Everything a monitoring session needs (see the module notes for the TOML form).

    Attributes
    ----------
    name : str
    T : float
        Sampling time of every stage, min.
    seed : int
        Seed of the simulated noise: the noise of cycle ``c`` of stage ``s`` is drawn from
        ``numpy.random.SeedSequence([seed, s, c])``.
    stages : list of StageSpec
    plant, controller, weight, fit : PlantSpec, ControllerSpec, WeightSpec, FitSpec
    method : str
        The response estimator: ``"etfe"`` (:func:`crident.robust.etfe_bounds`, (4.23)-(4.35)) or ``"spa"``
        (:func:`crident.robust.spa_bounds`: per-cycle Hamming-window spectral analysis and the spread bound of
        (4.39), corrected form, on the design's lines).
    lags : int or None
        The default lag window width of ``"spa"`` (a stage's ``lags`` overrides it); every stage needs one.
    form : {"corrected", "literal"}
        The spread bound of ``"spa"``: ``sum_k |P^k - P|^2 / (K (K-1))`` (default), or (4.39) as printed, with
        its extra ``1/Ns`` (a radius ``sqrt(K Ns / (K-1))`` times smaller; see :func:`crident.robust.spa_bounds`).
    level : float
        Confidence level of the bounds, in ``(0, 1)``.
    share : float
        Share of the band's lines on which ``c_S`` must be available for a halt, in ``(0, 1]``.
    plots : bool
        Write the per-cycle plots.
    gate : {"refuse", "detune", "off"}
        The closed-loop safety gate before a closed-loop stage (:mod:`crident.monitoring.gate`): refuse the stage
        (halt) when its controller fails the check, detune the MPC (``Uwt`` scale times ``gate_factor``, at most
        ``gate_steps`` times) until it passes, or no check.
    gate_factor : float
        The detuning step, ``> 1``.
    gate_steps : int
        At most this many detuning steps, ``>= 0``.
    """

    name: str
    T: float
    stages: list[StageSpec]
    plant: PlantSpec = field(default_factory=PlantSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    weight: WeightSpec = field(default_factory=WeightSpec)
    fit: FitSpec = field(default_factory=FitSpec)
    seed: int = 0
    method: str = "etfe"
    level: float = 0.95
    lags: int | None = None
    form: str = "corrected"
    share: float = 1.0
    plots: bool = True
    gate: str = "refuse"
    gate_factor: float = 2.0
    gate_steps: int = 6

    def __post_init__(self) -> None:
        self.name = _str("session.name", self.name)
        self.T = require_finite("session.T", self.T, positive=True)
        self.seed = require_int("session.seed", self.seed, 0)
        self.method = require_choice("estimator.method", self.method, METHODS)
        self.lags = require_int("estimator.lags", self.lags, 1, optional=True)
        self.form = require_choice("estimator.form", self.form, ("corrected", "literal"))
        if self.form != "corrected" and self.method != "spa":
            raise InputError(f"estimator.form: only method 'spa' has the form {self.form!r} (the ETFE bound is exact)")
        self.level = require_fraction("estimator.level", self.level)
        self.share = require_fraction("policy.share", self.share, high_open=False)
        self.plots = require_bool("session.plots", self.plots)
        from crident.monitoring.gate import GATE_MODES

        self.gate = require_choice("policy.gate", self.gate, GATE_MODES)
        self.gate_factor = require_finite("policy.gate_factor", self.gate_factor, positive=True)
        if self.gate_factor <= 1.0:
            raise InputError(f"policy.gate_factor must be > 1 (the Uwt scale grows by it per step), got "
                             f"{self.gate_factor}")
        self.gate_steps = require_int("policy.gate_steps", self.gate_steps, 0)
        if isinstance(self.stages, tuple):
            self.stages = list(self.stages)
        if not isinstance(self.stages, list) or not self.stages:
            raise InputError("stages: the spec needs at least one [[stages]] table")
        self.stages = [_check_stage(st, i) for i, st in enumerate(self.stages)]
        for name, part, kind in (("plant", self.plant, PlantSpec), ("controller", self.controller, ControllerSpec),
                                 ("weight", self.weight, WeightSpec), ("fit", self.fit, FitSpec)):
            if not isinstance(part, kind):
                raise InputError(f"{name} must be a {kind.__name__}, got {type(part).__name__}")
            kind.from_dict(part.to_dict(), name)  # a part built directly is checked like one read from TOML
        names = [s.name for s in self.stages]
        if len(set(names)) != len(names):
            raise InputError(f"stages: stage names must differ, got {names}")
        if self.method == "spa":
            for i, st in enumerate(self.stages):
                if st.lags is None and self.lags is None:
                    raise InputError(f"stages[{i}].lags: estimator.method = 'spa' needs a lag window width: give "
                                     "estimator.lags or the stage's lags")

    def stage_lags(self, index: int) -> int | None:
        """The lag window width of stage ``index`` (its own ``lags``, else ``estimator.lags``; ``None`` for
        ``"etfe"``)."""
        if self.method != "spa":
            return None
        own = self.stages[index].lags
        return own if own is not None else self.lags

    # -------------------------------------------------------------------- dict / TOML
    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], base: Path | None = None) -> SessionSpec:
        """A spec from a parsed TOML document (tables ``session``, ``plant``, ``controller``, ``weight``,
        ``estimator``, ``fit``, ``policy`` and the array ``stages``)."""
        if not isinstance(doc, Mapping):
            raise InputError(f"spec must be a table, got {type(doc).__name__}")
        _unknown(doc, ("session", "plant", "controller", "weight", "estimator", "fit", "policy", "stages"), "spec")
        s = _table(doc, "session", "spec")
        _unknown(s, ("name", "T", "seed", "plots"), "session")
        if "T" not in s:
            raise InputError("session.T: the sampling time (min) is required")
        est = _table(doc, "estimator", "spec", required=False)
        _unknown(est, ("method", "level", "lags", "form"), "estimator")
        pol = _table(doc, "policy", "spec", required=False)
        _unknown(pol, ("share", "gate", "gate_factor", "gate_steps"), "policy")
        raw = doc.get("stages")
        if not isinstance(raw, list) or not raw:
            raise InputError("stages: the spec needs at least one [[stages]] table")
        stages = [_stage(t, i, base) for i, t in enumerate(raw)]
        return cls(name=s.get("name", "session"), T=s["T"], seed=s.get("seed", 0), plots=s.get("plots", True),
                   stages=stages,
                   plant=PlantSpec.from_dict(_table(doc, "plant", "spec")),
                   controller=ControllerSpec.from_dict(_table(doc, "controller", "spec", required=False)),
                   weight=WeightSpec.from_dict(_table(doc, "weight", "spec", required=False)),
                   fit=FitSpec.from_dict(_table(doc, "fit", "spec", required=False)),
                   method=est.get("method", "etfe"), level=est.get("level", 0.95), lags=est.get("lags"),
                   form=est.get("form", "corrected"), share=pol.get("share", 1.0), gate=pol.get("gate", "refuse"),
                   gate_factor=pol.get("gate_factor", 2.0), gate_steps=pol.get("gate_steps", 6))

    def to_dict(self) -> dict[str, Any]:
        """The spec as plain data (what :meth:`from_dict` reads; arrays as lists)."""
        return {"session": {"name": self.name, "T": self.T, "seed": self.seed, "plots": self.plots},
                "plant": self.plant.to_dict(), "controller": self.controller.to_dict(),
                "weight": self.weight.to_dict(), "estimator": self._estimator_dict(),
                "fit": self.fit.to_dict(), "policy": self._policy_dict(),
                "stages": [st.to_dict(i) for i, st in enumerate(self.stages)]}

    def _policy_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"share": self.share}
        if self.gate != "refuse":
            d["gate"] = self.gate
        if self.gate_factor != 2.0:
            d["gate_factor"] = self.gate_factor
        if self.gate_steps != 6:
            d["gate_steps"] = self.gate_steps
        return d

    def _estimator_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"method": self.method, "level": self.level}
        if self.lags is not None:
            d["lags"] = self.lags
        if self.form != "corrected":
            d["form"] = self.form
        return d

    @classmethod
    def from_toml(cls, path: str | Path) -> SessionSpec:
        """Read and check a spec file.

        Raises
        ------
        InputError
            The file is missing, unreadable or not TOML (naming the path), or a field breaks its rule (named).
        """
        path = Path(path)
        try:
            with open(path, "rb") as fh:
                doc = tomllib.load(fh)
        except FileNotFoundError:
            raise InputError(f"spec {path}: does not exist") from None
        except IsADirectoryError:
            raise InputError(f"spec {path}: is a folder, not a TOML file") from None
        except OSError as exc:
            raise InputError(f"spec {path}: cannot be read ({exc})") from exc
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"spec {path}: not valid TOML ({exc})") from exc
        return cls.from_dict(doc, path.parent)

    def to_toml(self) -> str:
        """The spec as TOML text (floats repr-exact), read back equal by :meth:`from_toml`."""
        d = self.to_dict()
        lines: list[str] = []
        for key in ("session", "plant", "controller", "weight", "estimator", "fit", "policy"):
            lines += [f"[{key}]", *_toml_items(d[key]), ""]
        for st in d["stages"]:
            lines.append("[[stages]]")
            sub = {k: v for k, v in st.items() if isinstance(v, dict)}
            lines += _toml_items({k: v for k, v in st.items() if not isinstance(v, dict)})
            for k, v in sub.items():
                lines += [f"[stages.{k}]", *_toml_items(v)]
            lines.append("")
        return "\n".join(lines)

    def write_toml(self, path: str | Path) -> Path:
        """Write :meth:`to_toml` to ``path`` atomically; returns the path."""
        from crident.io import atomic_write_text

        return atomic_write_text(path, self.to_toml())

    def stage_design(self, index: int) -> Any:
        """The design object (or array) of stage ``index``."""
        des = self.stages[index].design
        return build_design(des, f"stages[{index}]") if isinstance(des, dict) else des


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise InputError(f"spec: a non-finite number {v!r} cannot be written to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    if isinstance(v, np.generic):
        return _toml_value(v.item())
    raise InputError(f"spec: a value of type {type(v).__name__} cannot be written to TOML")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def _toml_items(d: Mapping[str, Any]) -> list[str]:
    return [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d.items() if v is not None]


def spec_differences(old: Any, new: Any, path: str = "") -> list[str]:
    """The dotted paths where two spec dicts (:meth:`SessionSpec.to_dict`) differ."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for k in sorted(set(old) | set(new), key=str):
            p = f"{path}.{k}" if path else str(k)
            if k not in old or k not in new:
                out.append(p)
            else:
                out += spec_differences(old[k], new[k], p)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new) and \
            all(isinstance(x, dict) for x in old + new):
        return [d for i, (a, b) in enumerate(zip(old, new, strict=True))
                for d in spec_differences(a, b, f"{path}[{i}]")]
    return [] if old == new else [path]
