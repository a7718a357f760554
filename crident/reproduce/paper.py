"""The thesis' table numbers, shipped with the package (``crident/data/thesis_tables.json``).

They are reference values to compare against (and design inputs where the thesis states them); no
reproduction copies a result from here.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any


@lru_cache(maxsize=1)
def thesis_tables() -> dict[str, Any]:
    """All transcribed tables, keyed like ``"table2_model0_open_loop"``."""
    text = resources.files("crident").joinpath("data/thesis_tables.json").read_text()
    return json.loads(text)


def table(key: str) -> dict[str, Any]:
    """One transcribed table; a clear error lists the known keys."""
    t = thesis_tables()
    if key not in t:
        raise KeyError(f"no thesis table {key!r}; known: {sorted(k for k in t if k != 'about')}")
    return t[key]
