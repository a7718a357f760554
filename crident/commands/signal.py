"""``crident signal SPEC.toml --out DIR``: synthesise one period of an identification input signal.

The spec file holds a ``[signal]`` table, for example::

    [signal]
    layout = "modified-zippered"   # flat | notch | zippered | modified-zippered | shifted | prbs
    channels = 2
    Ns = 210
    T = 15.0                       # minutes
    ns = 26
    na = 26
    gamma = 64.5
    direction = [1.0, 1.0]
    hf = 0.1
    phases = "schroeder"           # zero | schroeder | random (with seed)
    seed = 0

Keys (each layout accepts only the keys that apply to it; any other key is an error):

``layout``, ``channels``, ``Ns``, ``T``, ``ns``, ``delta``, ``na``, ``hf``, ``lf``, ``gamma``,
``direction``, ``secondary`` (``"modified"`` | ``"zippered"``), ``snow`` (``[low, high]``),
``coefficient`` (``"amplitude"`` | ``"power"``), ``suppress`` (list of ints), ``phases``, ``seed``,
``shift`` (``D`` in samples for ``shifted`` and ``prbs``), ``nr`` and ``switch`` (registers and switching
time in samples, for ``prbs``), ``amplitude``.

Defaults: ``phases = "schroeder"`` (2.112), ``seed = 0``, ``channels = 1``; the other defaults are those of
the constructors in :mod:`crident.signals.layouts`.  ``T`` is required by every layout (also ``prbs``,
whose period is ``(2**nr - 1) * switch`` samples).

Outputs: ``DIR/signals.csv`` (header ``k,t_min,u1..um``, exactly one period) and ``DIR/signal.json``
(the spec, the layout with its lines, the excited lines of each channel with their coefficients, the
phases and the metrics of every channel).
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from crident.signals.layout import Layout
from crident.signals.layouts import LAYOUTS
from crident.signals.metrics import signal_metrics
from crident.signals.synthesis import phases_by_name

LAYOUT_NAMES = (*LAYOUTS.keys(), "prbs")
PHASE_NAMES = ("zero", "schroeder", "random")

_COMMON = ("layout", "T", "amplitude")
_MULTISINE = ("Ns", "ns", "phases", "seed", "suppress", "coefficient")
KEYS_BY_LAYOUT: dict[str, tuple[str, ...]] = {
    "flat": (*_COMMON, *_MULTISINE, "channels", "hf"),
    "notch": (*_COMMON, *_MULTISINE, "channels", "delta", "lf", "hf"),
    "zippered": (*_COMMON, *_MULTISINE, "channels", "delta", "na", "hf", "lf", "snow"),
    "modified-zippered": (*_COMMON, *_MULTISINE, "channels", "delta", "na", "hf", "lf", "gamma",
                          "direction", "secondary"),
    "shifted": (*_COMMON, *_MULTISINE, "channels", "delta", "na", "hf", "lf", "shift"),
    "prbs": (*_COMMON, "channels", "nr", "switch", "shift"),
}
"""Keys each layout accepts in the ``[signal]`` table."""

ALLOWED_KEYS: tuple[str, ...] = (
    "layout", "channels", "ns", "Ns", "T", "delta", "na", "hf", "lf", "gamma", "direction", "secondary",
    "snow", "coefficient", "suppress", "phases", "seed", "shift", "nr", "switch", "amplitude",
)
"""Every key a ``[signal]`` table may hold (the union of :data:`KEYS_BY_LAYOUT`)."""
REQUIRED: dict[str, tuple[str, ...]] = {
    "flat": ("T", "Ns", "ns"),
    "notch": ("T", "Ns", "ns", "delta", "lf"),
    "zippered": ("T", "Ns", "ns"),
    "modified-zippered": ("T", "Ns", "ns"),
    "shifted": ("T", "Ns", "ns"),
    "prbs": ("T", "nr", "switch"),
}


def register(subparsers: Any) -> None:
    """Add the ``signal`` subcommand to ``subparsers`` (an ``argparse`` subparsers action)."""
    p = subparsers.add_parser(
        "signal",
        help="synthesise one period of a multisine (flat, notch, zippered, modified zippered, shifted) "
        "or PRBS input from a TOML spec",
        description="Read the [signal] table of SPEC.toml, synthesise one period and write "
        "DIR/signals.csv and DIR/signal.json.",
    )
    p.add_argument("spec", type=Path, help="TOML file with a [signal] table")
    p.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    p.set_defaults(func=handler)


def read_spec(path: Path) -> dict[str, Any]:
    """Read and validate the ``[signal]`` table of a TOML file.

    Raises
    ------
    ValueError
        Missing table, unknown key, key that does not apply to the layout, missing required key,
        unknown layout or phasing name.
    FileNotFoundError
        When ``path`` does not exist.
    """
    with open(path, "rb") as fh:
        doc = tomllib.load(fh)
    if "signal" not in doc or not isinstance(doc["signal"], dict):
        raise ValueError(f"{path}: the spec must contain a [signal] table")
    spec = dict(doc["signal"])
    return validate_spec(spec)


def validate_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """Check the keys of a ``[signal]`` table (see :data:`KEYS_BY_LAYOUT`); returns it unchanged."""
    unknown = sorted(k for k in spec if k not in ALLOWED_KEYS)
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r} in [signal]; allowed keys: {', '.join(ALLOWED_KEYS)}")
    if "layout" not in spec:
        raise ValueError(f"[signal] needs the key 'layout' (one of {', '.join(LAYOUT_NAMES)})")
    name = spec["layout"]
    if name not in KEYS_BY_LAYOUT:
        raise ValueError(f"unknown layout {name!r} for key 'layout'; allowed layouts: "
                         f"{', '.join(LAYOUT_NAMES)}")
    allowed = KEYS_BY_LAYOUT[name]
    extra = sorted(k for k in spec if k not in allowed)
    if extra:
        raise ValueError(f"key {extra[0]!r} does not apply to layout {name!r}; keys for {name!r}: "
                         f"{', '.join(allowed)}")
    missing = [k for k in REQUIRED[name] if k not in spec]
    if missing:
        raise ValueError(f"layout {name!r} needs the key {missing[0]!r} in [signal]")
    if "phases" in spec and spec["phases"] not in PHASE_NAMES:
        raise ValueError(f"key 'phases' must be one of {', '.join(PHASE_NAMES)}, got {spec['phases']!r}")
    if name in ("flat", "notch") and spec.get("channels", 1) != 1:
        raise ValueError(f"key 'channels' must be 1 for the single-channel layout {name!r}, "
                         f"got {spec['channels']!r}")
    return spec


def build_layout(spec: dict[str, Any]) -> Layout:
    """The :class:`Layout` of a validated multisine spec."""
    name = spec["layout"]
    kw: dict[str, Any] = {k: spec[k] for k in ("Ns", "T", "ns", "delta", "na", "hf", "lf", "gamma",
                                               "direction", "secondary", "snow", "suppress",
                                               "amplitude", "coefficient") if k in spec}
    if name in ("zippered", "modified-zippered", "shifted"):
        kw["channels"] = spec.get("channels", 1)
    if name == "shifted" and "shift" in spec:
        kw["D"] = spec["shift"]
    return LAYOUTS[name](**kw)


def _prbs(spec: dict[str, Any]) -> np.ndarray:
    from crident.signals.prbs import prbs_signal  # lazy: maintained in its own module

    ch = spec.get("channels", 1)
    return np.asarray(prbs_signal(spec["nr"], spec["switch"], channels=ch, D=spec.get("shift"),
                                  amplitude=float(spec.get("amplitude", 1.0))), dtype=float)


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def _excited_from_layout(layout: Layout, phases: np.ndarray) -> list[dict[str, Any]]:
    C = layout.coefficient_matrix() * np.exp(1j * phases)[:, None]
    w = layout.frequencies
    out = []
    for c in range(layout.channels):
        rows = []
        for l, ln in enumerate(layout.lines):
            if c not in ln.channels:
                continue
            p = ln.channels.index(c)
            rows.append({
                "index": int(ln.index), "omega_rad_min": float(w[l]), "role": ln.role,
                "shared": len(ln.channels) > 1, "amplitude": float(abs(C[l, c])),
                "offset": float(ln.offset[p]), "phase": float(phases[l]),
                "coefficient": [float(C[l, c].real), float(C[l, c].imag)],
                **({"bounds": list(ln.bounds)} if ln.bounds is not None else {}),
            })
        out.append({"channel": f"u{c + 1}", "lines": rows})
    return out


def _excited_from_fft(x: np.ndarray, T: float) -> list[dict[str, Any]]:
    N = x.shape[0]
    X = np.fft.rfft(x, axis=0)
    out = []
    for c in range(x.shape[1]):
        tol = 1e-9 * max(float(np.max(np.abs(X[1:, c]))), 1e-300)
        rows = []
        for i in np.flatnonzero(np.abs(X[:, c]) > tol):
            if i == 0:
                continue
            scale = 1.0 if 2 * i == N else 2.0
            rows.append({"index": int(i), "omega_rad_min": 2 * math.pi * i / (N * T),
                         "amplitude": float(scale * abs(X[i, c]) / N), "phase": float(np.angle(X[i, c])),
                         "coefficient": [float(scale * X[i, c].real / N), float(scale * X[i, c].imag / N)]})
        out.append({"channel": f"u{c + 1}", "mean": float(X[0, c].real / N), "lines": rows})
    return out


def make_signal(spec: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
    """Synthesise one period of a validated spec.

    Returns
    -------
    x : numpy.ndarray, shape (Ns, m)
        One period, one column per channel.
    info : dict
        JSON-ready description (spec, layout, excited lines per channel, phases, metrics).
    """
    T = float(spec["T"])
    if spec["layout"] == "prbs":
        x = _prbs(spec)
        if x.ndim == 1:
            x = x[:, None]
        info: dict[str, Any] = {"layout": None, "Ns": int(x.shape[0]), "T": T,
                                "excited": _excited_from_fft(x, T), "phases": None}
    else:
        layout = build_layout(spec)
        phases = phases_by_name(layout, spec.get("phases", "schroeder"), spec.get("seed", 0))
        x = layout.synthesize(phases)
        info = {"layout": layout.to_dict(), "Ns": layout.Ns, "T": layout.T,
                "excited": _excited_from_layout(layout, phases), "phases": phases.tolist()}
    info["spec"] = spec
    info["metrics"] = {f"u{c + 1}": m for c, m in enumerate(signal_metrics(x))}
    return x, info


def write_outputs(out: Path, x: np.ndarray, T: float, info: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``signals.csv`` and ``signal.json`` into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    N, m = x.shape
    csv = out / "signals.csv"
    table = np.column_stack([np.arange(N), np.arange(N) * T, x])
    header = ",".join(["k", "t_min", *[f"u{c + 1}" for c in range(m)]])
    fmt = ["%d", "%.17g"] + ["%.17g"] * m
    np.savetxt(csv, table, delimiter=",", header=header, comments="", fmt=fmt)
    js = out / "signal.json"
    js.write_text(json.dumps(_finite(info), indent=2, allow_nan=False) + "\n")
    return csv, js


def handler(args: argparse.Namespace) -> int:
    """Run ``crident signal``; returns the exit code (0 on success)."""
    spec = read_spec(args.spec)
    x, info = make_signal(spec)
    csv, js = write_outputs(args.out, x, float(spec["T"]), info)
    cfs = ", ".join(f"{k}: CF={v['CF']:.4f}" for k, v in info["metrics"].items())
    print(f"wrote {csv} and {js} ({x.shape[0]} samples x {x.shape[1]} channels; {cfs})")
    return 0
