"""Reproduce the five gamma ranges of the thesis (2.78), (2.79), (2.134), (4.119), (4.122).

The gain matrices and directions are design inputs copied from the thesis; the ranges are computed
with :func:`crident.signals.gamma.gamma_range`.  The thesis ranges are listed beside them for
comparison, together with the spread that rounding of the printed gain matrix can cause.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from crident.io import atomic_write_text, write_json
from crident.signals.gamma import gamma_range, gamma_range_envelope, low_gain_direction

# Design inputs and printed results, transcribed from the thesis text.
_CASE_KEYS = ("equation", "plant", "K", "direction", "direction_label", "thesis", "K_decimals", "note")
"""The fields of a case: ``direction`` None = the exact low-gain direction of ``K``; ``K_decimals`` None = an
exact model (no rounding envelope), else the decimals ``K`` is printed with."""
MODEL0_K = [[87.8, -86.4], [108.2, -109.6]]  # (2.47), exact model coefficients
CASES: tuple[dict[str, Any], ...] = tuple(dict(zip(_CASE_KEYS, row, strict=True)) for row in (
    ("(2.78)", "Model0 (2.46)-(2.47)", MODEL0_K, None, "v_low (2.48)",  # 2nd column of V in (2.48)
     [56.68, 88.60], None, ""),
    ("(2.79)", "Model0 (2.46)-(2.47)", MODEL0_K, [1.0, 1.0], "[1 1]", [62.21, 77.78], None, ""),
    ("(2.134)", "Weischedel-McAvoy ARX gain estimate (2.133)", [[-35.18, 37.60], [-26.09, 28.55]],
     [1.0, 1.0], "[1 1]", [11.08, 15.03], 2,
     "text names v = [0.7331 0.6801] ~ [1 1]; only [1 1] reproduces the range"),
    ("(4.119)", "Jacobsen-Skogestad stage 2 gain estimate (4.117)", [[1.4636, -1.4625], [0.9832, -1.0328]],
     None, "v_low of (4.117)", [29.9906, 63.1574], 4,  # v_2 = [-0.7125 -0.7017] of (4.118)
     "not reproduced: ours is 1.6 % low at both ends, beyond the rounding of (4.117)"),
    ("(4.122)", "Jacobsen-Skogestad stage 3a gain estimate (4.120)", [[0.785, -0.771], [0.966, -0.978]],
     None, "v_low of (4.120)", [54.25, 84.65], 3, ""),  # v_2 = [-0.7070 -0.7072] of (4.121)
))


def reproduce(out_dir: str | Path | None = None) -> list[dict[str, Any]]:
    """Compute the five gamma ranges with the thesis values beside them.

    Parameters
    ----------
    out_dir : str or pathlib.Path, optional
        If given, ``gamma_ranges.json`` and ``gamma_ranges.md`` are written there (created if
        missing).

    Returns
    -------
    list of dict
        One row per range with keys ``equation``, ``plant``, ``K``, ``direction`` (the direction
        used, as numbers), ``direction_label``, ``ours`` ``[lo, hi]``, ``thesis`` ``[lo, hi]``,
        ``abs_diff`` ``[|dlo|, |dhi|]``, ``rounding_envelope`` (``[[lo_min, lo_max], [hi_min,
        hi_max]]`` over the rounding of the printed K, or ``None`` for an exact K),
        ``within_envelope`` (bool or ``None``) and ``note``.  All gamma values dimensionless.
    """
    rows: list[dict[str, Any]] = []
    for case in CASES:
        K = np.array(case["K"], dtype=float)
        d = low_gain_direction(K) if case["direction"] is None else np.array(case["direction"], float)
        lo, hi = gamma_range(K, d)
        th = case["thesis"]
        env = None
        inside = None
        if case["K_decimals"] is not None:
            (l0, l1), (h0, h1) = gamma_range_envelope(
                K, case["direction"], half_width=0.5 * 10.0 ** -case["K_decimals"]
            )
            env = [[l0, l1], [h0, h1]]
            inside = bool(l0 <= th[0] <= l1 and h0 <= th[1] <= h1)
        rows.append(
            {
                "equation": case["equation"],
                "plant": case["plant"],
                "K": case["K"],
                "direction": [float(x) for x in d],
                "direction_label": case["direction_label"],
                "ours": [lo, hi],
                "thesis": list(th),
                "abs_diff": [abs(lo - th[0]), abs(hi - th[1])],
                "rounding_envelope": env,
                "within_envelope": inside,
                "note": case["note"],
            }
        )
    if out_dir is not None:
        out = Path(out_dir)
        write_json(out / "gamma_ranges.json", rows)
        atomic_write_text(out / "gamma_ranges.md", _markdown(rows))
    return rows


def _markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "# Gamma ranges of the modified zippered spectrum (2.76)",
        "",
        "| eq. | plant / gain | direction | ours [lo, hi] | thesis [lo, hi] | abs diff | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        o, t, a = r["ours"], r["thesis"], r["abs_diff"]
        lines.append(
            f"| {r['equation']} | {r['plant']} | {r['direction_label']} | [{o[0]:.4f}, {o[1]:.4f}] | "
            f"[{t[0]:g}, {t[1]:g}] | [{a[0]:.4f}, {a[1]:.4f}] | {r['note']} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    for row in reproduce():
        print(row["equation"], row["ours"], row["thesis"], row["abs_diff"], row["within_envelope"])
