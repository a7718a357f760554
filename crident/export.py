"""The export of a designed test signal for a plant's control system: engineering units, fades, CSV and MATLAB.

A design is one period of a signal in deviation variables (``crident design``'s ``signals.csv``).  What a
distributed control system or a historian replay loads is a sequence in engineering units, which
:func:`plant_export` builds per channel ``j``::

    value_j(n) = offset_j + scale_j * w(n) * x_j(n mod Ns)

with ``x`` the design (one period, ``Ns`` samples) repeated for ``fade + cycles + fade`` periods and ``w``
the fade envelope: ``w = 1`` over the ``cycles`` test periods; over the ``fade`` periods before and after,
``w`` rises from 0 to 1 (and falls back to 0) as ``sin(pi n / (2 F))^2`` (``F = fade Ns``, ``n`` counted
from the start of the fade-in; the fade-out is its mirror image in time).  So with ``fade >= 1`` the
sequence starts and ends at the offset, the steady state of the plant: the move from the steady state into
the first sample and from the last sample back to it are zero, and the test periods are the design itself.

:func:`write_export` writes ``<stem>.csv`` (header ``k,t_min,part,<name> [<unit>]...``: the sample, the
time in minutes, ``fade-in`` / ``test`` / ``fade-out``, then one column per channel; numbers repr-exact)
and ``<stem>.mat`` (:func:`scipy.io.savemat`: ``values`` ``(N, m)``, ``t_min`` ``(N, 1)``, ``part``
``(N, 1)`` (0 fade-in, 1 test, 2 fade-out), ``names``, ``units`` (cell arrays), ``offset``, ``scale``
``(1, m)``, ``design`` ``(Ns, m)`` (the period in deviation units), ``T``, ``Ns``, ``fade``, ``cycles``),
both atomically through :mod:`crident.io`.

In a design spec the ``[export]`` table (:data:`EXPORT_SCHEMA`, checked by :func:`export_options`) asks
``crident design`` for both files in its output folder.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crident.errors import InputError, as_signal, require_finite, require_int
from crident.io import atomic_write_text as _write_text
from crident.io import table_csv_text, write_mat
from crident.signals.spec import OPTIONAL, Key, Schema

__all__ = ["EXPORT_SCHEMA", "MAX_SAMPLES", "PARTS", "PlantExport", "export_options", "fade_envelope", "plant_export",
           "write_export"]

PARTS = ("fade-in", "test", "fade-out")
"""The parts of an exported sequence (the ``part`` column; ``part`` codes 0, 1, 2 in the ``.mat`` file)."""
_BAD_NAME_CHARS = ',"\n\r[]'
MAX_SAMPLES = 10**7
"""The most samples an export holds (``(2 fade + cycles) Ns``): about 80 MB per channel."""


def fade_envelope(Ns: int, fade: int, cycles: int) -> tuple[np.ndarray, np.ndarray]:
    """The amplitude envelope ``w`` and the part codes of a ``fade + cycles + fade`` period sequence.

    Parameters
    ----------
    Ns : int
        Samples per period, >= 1.
    fade : int
        Periods of fade-in and of fade-out, >= 0.
    cycles : int
        Test periods at full amplitude, >= 1.

    Returns
    -------
    w : numpy.ndarray, shape ((2 fade + cycles) Ns,)
        ``sin(pi n / (2 F))^2`` over the fade-in (``F = fade Ns``, ``w[0] = 0`` exactly), 1 over the test,
        the fade-in reversed in time over the fade-out (``w[-1] = 0`` exactly).
    part : numpy.ndarray of int8, same shape
        0 fade-in, 1 test, 2 fade-out.
    """
    Ns = require_int("Ns", Ns, 1, MAX_SAMPLES)
    fade = require_int("fade", fade, 0, MAX_SAMPLES)
    cycles = require_int("cycles", cycles, 1, MAX_SAMPLES)
    if (2 * fade + cycles) * Ns > MAX_SAMPLES:
        raise InputError(f"fade, cycles: (2 fade + cycles) Ns = {(2 * fade + cycles) * Ns} samples; an export holds "
                         f"at most {MAX_SAMPLES}")
    F = fade * Ns
    ramp = np.sin(np.pi * np.arange(F) / (2 * F)) ** 2 if F else np.zeros(0)
    w = np.concatenate([ramp, np.ones(cycles * Ns), ramp[::-1]])
    part = np.concatenate([np.zeros(F, np.int8), np.ones(cycles * Ns, np.int8), np.full(F, 2, np.int8)])
    return w, part


@dataclass
class PlantExport:
    """A design as a control system loads it (:func:`plant_export`).

    Attributes
    ----------
    values : numpy.ndarray, shape (N, m)
        Engineering units, ``N = (2 fade + cycles) Ns`` samples.
    t_min : numpy.ndarray, shape (N,)
        ``k T`` (minutes).
    part : numpy.ndarray of int8, shape (N,)
        0 fade-in, 1 test, 2 fade-out (:data:`PARTS`).
    design : numpy.ndarray, shape (Ns, m)
        The period in deviation (design) units.
    names, units : list of str
        Per channel (``m``).
    offset, scale : numpy.ndarray, shape (m,)
        ``values = offset + scale * w * design`` (repeated).
    T : float
        Sampling time (minutes).
    fade, cycles : int
        Periods of each fade and test periods.
    signal : str
        The design's signal exported (``"u"``, ``"r"``, ...).
    """

    values: np.ndarray
    t_min: np.ndarray
    part: np.ndarray
    design: np.ndarray
    names: list[str]
    units: list[str]
    offset: np.ndarray
    scale: np.ndarray
    T: float
    fade: int
    cycles: int
    signal: str = "u"

    @property
    def Ns(self) -> int:
        """Samples per period."""
        return int(self.design.shape[0])

    def test_values(self) -> np.ndarray:
        """The test periods alone, ``(cycles Ns, m)``: ``offset + scale * design`` repeated."""
        return self.values[self.part == 1]


def _per_channel(name: str, value: Any, m: int, *, nonzero: bool = False) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=object))
    if arr.ndim != 1 or arr.size not in (1, m):
        raise InputError(f"{name}: must be a scalar or one value per channel ({m}), got {value!r}")
    out = np.array([require_finite(f"{name}[{i}]" if arr.size > 1 else name, v) for i, v in enumerate(arr)])
    if nonzero and np.any(out == 0.0):
        raise InputError(f"{name}: must be nonzero in every channel (a zero scale erases the test), got {value!r}")
    return np.broadcast_to(out, (m,)).astype(float)


def _texts(name: str, value: Any, m: int, default: list[str], *, unique: bool, empty_ok: bool) -> list[str]:
    if value is None:
        return list(default)
    vals = [value] * m if isinstance(value, str) and not unique else value
    if isinstance(vals, str) or not isinstance(vals, Sequence) or len(vals) != m:
        raise InputError(f"{name}: must be {'a string or ' if not unique else ''}a list of {m} strings "
                         f"(one per channel), got {value!r}")
    out = []
    for i, v in enumerate(vals):
        if not isinstance(v, str):
            raise InputError(f"{name}[{i}]: must be a string, got {type(v).__name__} {v!r}")
        if (not v.strip() and not empty_ok) or any(c in v for c in _BAD_NAME_CHARS):
            raise InputError(f"{name}[{i}]: must be a {'non-empty ' if not empty_ok else ''}text without comma, "
                             f"quote, bracket or newline, got {v!r}")
        out.append(v.strip())
    if unique and len(set(out)) != len(out):
        raise InputError(f"{name}: channel names must be distinct, got {out!r}")
    return out


def _design_of(design: Any, T: float | None, signal: str) -> tuple[np.ndarray, float, list[str] | None]:
    """The period ``(Ns, m)``, ``T`` and default channel names of a Result, a mapping or an array."""
    if hasattr(design, "signals") and hasattr(design, "formulation"):  # a crident.solvers.Result
        if not getattr(design, "ok", False):
            raise InputError(f"design: the Result is not a verified optimal design (status {design.status!r}, "
                             f"feasible {design.feasible}); export only a design with Result.ok")
        if signal not in design.signals:
            raise InputError(f"signal: the design has no signal {signal!r}; it has {', '.join(design.signals)}")
        if T is None:
            for b in getattr(design.formulation, "blocks", ()):
                lay = getattr(b, "layout", None)
                if lay is not None and hasattr(lay, "T"):
                    T = float(lay.T)
                    break
        names = list(getattr(design, "channel_names", {}).get(signal, [])) or None
        return as_signal(f"design.signals[{signal!r}]", design.signals[signal], min_rows=1), _T(T), names
    if isinstance(design, Mapping):
        if signal not in design:
            raise InputError(f"signal: the design has no signal {signal!r}; it has {', '.join(map(str, design))}")
        return as_signal(f"design[{signal!r}]", design[signal], min_rows=1), _T(T), None
    return as_signal("design", design, min_rows=1), _T(T), None


def _T(T: float | None) -> float:
    if T is None:
        raise InputError("T: the sampling time (minutes) is needed for an array design")
    return require_finite("T", T, positive=True)


def plant_export(design: Any, T: float | None = None, *, signal: str = "u", names: Sequence[str] | None = None,
                 units: str | Sequence[str] | None = None, offset: float | Sequence[float] = 0.0,
                 scale: float | Sequence[float] = 1.0, fade: int = 0, cycles: int = 1) -> PlantExport:
    """The designed period in a control system's engineering units, with optional fade periods (module notes).

    Parameters
    ----------
    design : Result, mapping of str to array_like, or array_like of shape (Ns, m)
        A verified :class:`crident.solvers.Result` (refused unless ``ok``; ``T`` from its multisine's layout),
        a mapping of signals (``{"u": (Ns, m)}``) or one period ``(Ns, m)`` (deviation variables).
    T : float, optional
        Sampling time (minutes, > 0); required unless ``design`` is a Result.
    signal : str
        The signal of a Result or mapping to export (``"u"``; ``"r"`` for the setpoints of a closed-loop design).
    names : list of str, optional
        Channel names (tags), distinct; default ``u1 .. um`` (the Result's channel names).
    units : str or list of str, optional
        Engineering units per channel (one string for all); default none.
    offset : float or list of float
        The steady-state operating point per channel (engineering units); ``values = offset + scale * x``.
    scale : float or list of float
        Engineering units per design unit per channel, finite and nonzero.
    fade : int
        Periods of fade-in before and of fade-out after the test (>= 0; 0 for none).
    cycles : int
        Test periods at full amplitude (>= 1).

    Returns
    -------
    PlantExport

    Raises
    ------
    InputError
        A Result that is not ok, a missing signal or ``T``, a non-finite sample, a per-channel value of the
        wrong length, a zero or non-finite scale or offset, names that repeat or hold a comma, quote, bracket
        or newline, ``fade < 0`` or ``cycles < 1``.
    """
    if not isinstance(signal, str) or not signal:
        raise InputError(f"signal: must be a signal name such as 'u', got {signal!r}")
    x, T_, default_names = _design_of(design, T, signal)
    Ns, m = x.shape
    nm = _texts("names", names, m, default_names or [f"{signal}{j + 1}" for j in range(m)], unique=True,
                empty_ok=False)
    un = _texts("units", units, m, [""] * m, unique=False, empty_ok=True)
    off = _per_channel("offset", offset, m)
    sc = _per_channel("scale", scale, m, nonzero=True)
    w, part = fade_envelope(Ns, fade, cycles)
    periods = w.size // Ns
    values = off + sc * (w[:, None] * np.tile(x, (periods, 1)))
    return PlantExport(values=values, t_min=np.arange(w.size) * T_, part=part, design=np.array(x), names=nm,
                       units=un, offset=off, scale=sc, T=T_, fade=int(fade), cycles=int(cycles), signal=signal)


def _header(ex: PlantExport) -> list[str]:
    return ["k", "t_min", "part", *(f"{n} [{u}]" if u else n for n, u in zip(ex.names, ex.units, strict=True))]


def write_export(export: PlantExport, folder: str | Path, stem: str = "export") -> tuple[Path, Path]:
    """Write ``<stem>.csv`` and ``<stem>.mat`` into ``folder`` (atomic; module notes for the layout).

    Parameters
    ----------
    export : PlantExport
        From :func:`plant_export`.
    folder : str or Path
        The output folder (created if missing), e.g. a :class:`crident.io.RunDir`'s temporary folder.
    stem : str
        File name without suffix.

    Returns
    -------
    (Path, Path)
        The CSV and the MAT file.
    """
    if not isinstance(export, PlantExport):
        raise InputError(f"export: must be a PlantExport (from plant_export), got {type(export).__name__}")
    if not isinstance(stem, str) or not stem or any(c in stem for c in '/\\\0') or stem.startswith("."):
        raise InputError(f"stem: must be a plain file name without folder or leading dot, got {stem!r}")
    folder = Path(folder)
    rows = ([k, float(export.t_min[k]), PARTS[int(export.part[k])], *export.values[k].tolist()]
            for k in range(export.values.shape[0]))
    csv = _write_text(folder / f"{stem}.csv", table_csv_text(_header(export), rows))
    mat = write_mat(folder / f"{stem}.mat", {
        "values": export.values, "t_min": export.t_min[:, None], "part": export.part[:, None].astype(np.int8),
        "part_names": np.array(PARTS, dtype=object), "names": np.array(export.names, dtype=object),
        "units": np.array(export.units, dtype=object), "offset": export.offset[None, :],
        "scale": export.scale[None, :], "design": export.design, "T": export.T, "Ns": export.Ns,
        "fade": export.fade, "cycles": export.cycles, "signal": export.signal})
    return csv, mat


EXPORT_SCHEMA = Schema({
    "signal": Key("string", OPTIONAL, doc="the designed signal to export (default u; r, the setpoints, with [loop])"),
    "names": Key("strings", OPTIONAL, doc="channel names (tags), one per channel"),
    "units": Key("strings", OPTIONAL, doc="engineering units, one string or one per channel"),
    "offset": Key("number-or-numbers", 0.0, doc="steady-state operating point per channel (engineering units)"),
    "scale": Key("number-or-numbers", 1.0, doc="engineering units per design unit per channel (nonzero)"),
    "fade": Key("int", 0, minimum=0, doc="periods of fade-in before and fade-out after the test"),
    "cycles": Key("int", 1, minimum=1, doc="test periods at full amplitude"),
    "stem": Key("string", "export", doc="file name of <stem>.csv and <stem>.mat"),
}, doc="the export for a plant's control system (crident.export)")
"""The keys of a design spec's ``[export]`` table."""


def export_options(table: Any, where: str = "export", default_signal: str = "u") -> dict[str, Any]:
    """The checked ``[export]`` table as keyword arguments: ``stem`` plus those of :func:`plant_export`.

    A single ``units`` string is taken for every channel; the lengths of per-channel values are checked by
    :func:`plant_export` (the design's channels are known only then).
    """
    t = EXPORT_SCHEMA.check(table, where)
    t.setdefault("signal", default_signal)
    if "units" in t and len(t["units"]) == 1:
        t["units"] = t["units"][0]
    for k in ("fade", "cycles"):
        t[k] = require_int(f"{where}.{k}", t[k], 0 if k == "fade" else 1, MAX_SAMPLES)
    stem = t["stem"]
    if not stem or any(c in stem for c in '/\\\0') or stem.startswith("."):
        raise InputError(f"{where}.stem: must be a plain file name without folder or leading dot, got {stem!r}")
    return t
