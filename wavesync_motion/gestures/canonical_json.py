"""The canonical JSON text of a library's files: the same library gives the same bytes.

Floats are rounded to :data:`SIGNIFICANT_DIGITS` significant digits
(:func:`round_floats`), keys are sorted and lists of numbers stay on one line
(:func:`dumps_json`), so BLAS or platform noise in the last bits of a build never
reaches ``manifest.json`` or a ``<label>.json`` clip file (format in ``docs/library.md``).
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["SIGNIFICANT_DIGITS", "dumps_json", "round_floats"]

SIGNIFICANT_DIGITS = 9
"""Floats are rounded to this many significant digits before they are written, so
BLAS/platform noise in the last bits does not change the files (float64 carries
~16; 9 keep sub-nanoradian angles)."""


def round_floats(obj: Any, digits: int = SIGNIFICANT_DIGITS) -> Any:
    """``obj`` with every float rounded to ``digits`` significant digits (JSON-able)."""
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not math.isfinite(x):
            raise ValueError(f"non-finite value {x!r} cannot be written")
        x = float(f"{x:.{digits}g}")
        return 0.0 if x == 0 else x
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return round_floats(obj.tolist(), digits)
    if isinstance(obj, Mapping):
        return {str(k): round_floats(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [round_floats(v, digits) for v in obj]
    return obj


def _dumps(obj: Any, indent: int = 0) -> str:
    """Deterministic JSON: sorted keys, one key per line, lists of numbers on one line.

    (``json.dumps(indent=2)`` puts every number of a joint trajectory on its own line.)
    """
    pad = "  " * (indent + 1)
    if isinstance(obj, Mapping):
        if not obj:
            return "{}"
        items = [f"{pad}{json.dumps(k)}: {_dumps(obj[k], indent + 1)}" for k in sorted(obj)]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(obj, list):
        if all(not isinstance(v, (Mapping, list)) for v in obj):
            return json.dumps(obj, allow_nan=False)
        return "[\n" + ",\n".join(pad + _dumps(v, indent + 1) for v in obj) + "\n" + "  " * indent + "]"
    return json.dumps(obj, allow_nan=False)


def dumps_json(obj: Any) -> str:
    """The bytes a library file holds for ``obj``: rounded floats, sorted keys, newline at end."""
    return _dumps(round_floats(obj)) + "\n"
