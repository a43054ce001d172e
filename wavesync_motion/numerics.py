"""Cross-machine numerical equality: the tolerances and the comparison of records.

Two runs on one machine give byte-identical files. Two machines (or two OpenBLAS
kernels, ``OPENBLAS_CORETYPE``) round differently in the last bit, and a few
computations amplify that: this module says how far results may differ and still be
"the same", and compares nested records (clips, manifests, schedules) under that rule.
The numbers and their reasons are in ``docs/determinism.md``.

A number ``b`` equals ``a`` when ``|a - b| <= ATOL + RTOL * max(|a|, |b|)``; strings,
integers, booleans and keys must match exactly. Paths of the record can get a
comparison of their own (a DMP is compared by its rollout, not by its weights).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["ATOL", "RTOL", "ROLLOUT_ATOL_RAD", "close", "compare_records"]

#: Absolute tolerance, in the unit of the field: [rad] for joint angles (measured worst
#: difference between kernels: keyframes equal, DMP rollouts 1.3e-8 rad; a target at a
#: grid midpoint of the IK could bring back ~4e-6 rad, docs/determinism.md), [s] for
#: durations, dimensionless for ratios. 1e-5 rad is 40x below the resolution of a
#: 14-bit joint encoder (3.8e-4 rad).
ATOL = 1e-5
#: Relative tolerance: for fields whose scale is large (errors in [mm], weights).
RTOL = 1e-5
#: Rollouts of two DMPs agree within this [rad] at every sample.
ROLLOUT_ATOL_RAD = ATOL

Comparator = Callable[[Any, Any, str], "list[str]"]


def close(a: float, b: float, atol: float = ATOL, rtol: float = RTOL) -> bool:
    """True when ``|a - b| <= atol + rtol * max(|a|, |b|)`` (NaN equals NaN)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= atol + rtol * max(abs(a), abs(b))


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def compare_records(a: Any, b: Any, path: str = "", *, special: Mapping[str, Comparator] | None = None,
                    ignore: frozenset[str] = frozenset(), atol: float = ATOL, rtol: float = RTOL) -> list[str]:
    """Differences between two JSON-like records beyond the tolerance.

    Args:
        a, b: nested dicts / lists / numbers / strings (e.g. two clip files' contents).
        path: the dotted path of ``a`` in its record (for the messages).
        special: comparators by dotted path (``"dmp"``), called as ``f(a, b, path)``.
        ignore: dotted paths not compared (e.g. integrity hashes of float text).
        atol, rtol: see :func:`close`.

    Returns:
        one line per difference, e.g. ``"keyframes[3][2]: 0.51 vs 0.52"``; empty when equal.
    """
    special = special or {}
    key = path.lstrip(".")
    if key in ignore:
        return []
    if key in special:
        return special[key](a, b, key)
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append(f"{key + '.' if key else ''}{k}: only in the {'first' if k in a else 'second'}")
            else:
                out += compare_records(a[k], b[k], f"{key}.{k}", special=special, ignore=ignore, atol=atol,
                                       rtol=rtol)
        return out
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"{key}: length {len(a)} vs {len(b)}"]
        if a and all(_is_number(x) for x in a) and all(_is_number(x) for x in b):
            return _compare_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float), key, atol, rtol)
        if a and all(isinstance(x, (list, tuple)) for x in a):
            fa: np.ndarray | None
            fb: np.ndarray | None
            try:
                fa, fb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            except (TypeError, ValueError):
                fa = fb = None
            if fa is not None and fb is not None and fa.shape == fb.shape and fa.ndim > 1:
                return _compare_arrays(fa, fb, key, atol, rtol)
        out = []
        for i, (x, y) in enumerate(zip(a, b)):
            out += compare_records(x, y, f"{key}[{i}]", special=special, ignore=ignore, atol=atol, rtol=rtol)
        return out
    if _is_number(a) and _is_number(b):
        if isinstance(a, int) and isinstance(b, int):
            return [] if a == b else [f"{key}: {a} vs {b}"]
        return [] if close(float(a), float(b), atol, rtol) else [f"{key}: {a!r} vs {b!r}"]
    return [] if a == b else [f"{key}: {str(a)[:60]!r} vs {str(b)[:60]!r}"]


def _compare_arrays(a: np.ndarray, b: np.ndarray, key: str, atol: float, rtol: float) -> list[str]:
    """One line for the worst element of two equal-shape arrays, if beyond tolerance."""
    if a.shape != b.shape:
        return [f"{key}: shape {a.shape} vs {b.shape}"]
    bound = atol + rtol * np.maximum(np.abs(a), np.abs(b))
    excess = np.abs(a - b) - bound
    if not np.any(excess > 0):
        return []
    i = np.unravel_index(int(np.argmax(excess)), a.shape)
    where = "".join(f"[{int(k)}]" for k in i)
    return [f"{key}{where}: {float(a[i])!r} vs {float(b[i])!r} ({int(np.sum(excess > 0))} element(s) differ)"]
