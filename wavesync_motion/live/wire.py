"""The service's JSON on the wire: compact, no NaN, and a streamed chunk's message.

:func:`dumps` writes every JSON answer and message of ``wavesync serve`` (compact
separators; NaN and infinities refused, as JSON has none); :func:`chunk_json` writes a
:class:`~.chunk.Chunk`'s message of ``WS /stream`` (docs/serve.md), with ``orjson``
when it is installed.
"""
from __future__ import annotations

import json
from typing import Any

__all__ = ["chunk_json", "dumps"]


def dumps(obj: Any) -> str:
    """``obj`` as compact JSON (ValueError on NaN or an infinity)."""
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


#: A chunk's JSON fields that hold its trajectory (most of its bytes).
_ARRAY_FIELDS = ("t", "q", "qd", "qdd")


def chunk_json(chunk: Any, extra: dict[str, Any]) -> str:
    """A chunk's JSON message: :meth:`~.chunk.Chunk.to_json` and ``extra``.

    Written by ``orjson`` when it is installed (the ``serve`` extra): the trajectory
    arrays are ~0.45 MB of text for a 3-s chunk, which the ``json`` module takes
    ~11 ms to write (after ~1 ms of ``tolist``) and ``orjson`` ~0.6 ms from the arrays
    themselves: the same numbers (shortest round-trip floats; tested). ``orjson``
    writes NaN as null where ``json`` refuses it, so the arrays are checked finite and
    the other fields go through :func:`dumps` first.
    """
    import numpy as np

    try:
        import orjson
    except ImportError:                                 # the json module alone: slower, the same numbers
        return dumps({**chunk.to_json(), **extra})
    doc = {**chunk.to_json(arrays=False), **extra}
    dumps(doc)                                          # refused where json refuses it
    out: dict[str, Any] = {}
    for key, value in doc.items():
        out[key] = value
        if key == "joint_names":                        # the arrays where to_json puts them
            for name in _ARRAY_FIELDS:
                a = np.ascontiguousarray(getattr(chunk, name), dtype=float)
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"chunk {chunk.index}: {name} holds a non-finite value")
                out[name] = a
    return orjson.dumps(out, option=orjson.OPT_SERIALIZE_NUMPY).decode()
