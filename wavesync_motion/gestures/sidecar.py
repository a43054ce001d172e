"""A demonstration's meaning: its ``<demo>.toml`` sidecar (:class:`Sidecar`), validated.

The sidecar names the clip (``label``: ``[a-z0-9_]``, not one of
:data:`RESERVED_LABELS`), its gesture type (:data:`GESTURE_TYPES`), the hand(s) that
carry it (:data:`HANDS`), the words that retrieve it (``tags``, ``synonyms``) and
optionally its stroke instant ``stroke_s`` [s] (see ``retarget/demos/README.md``).
A bad sidecar is :class:`~.errors.DemoRejected` with kind ``sidecar``.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import DemoRejected
from .sources import display_path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["GESTURE_TYPES", "HANDS", "RESERVED_LABELS", "Sidecar"]

GESTURE_TYPES = ("beat", "deictic", "iconic", "metaphoric")
HANDS = ("left", "right", "both")
_LABEL_RE = re.compile(r"^[a-z0-9][a-z0-9_]*$")

#: Labels whose clip file name is taken by the library itself.
RESERVED_LABELS = frozenset({"manifest"})
_SIDECAR_FIELDS = ("label", "type", "hands", "stroke_s", "tags", "synonyms", "description")


@dataclasses.dataclass(frozen=True)
class Sidecar:
    """What a demonstration means (its ``.toml`` sidecar, see retarget/demos/README.md).

    Attributes:
        label: unique clip label, ``[a-z0-9_]`` (what a script's action names).
        type: ``beat``, ``deictic``, ``iconic`` or ``metaphoric``.
        hands: ``left``, ``right`` or ``both``: the hand(s) that carry the gesture.
        tags: semantic tags.
        synonyms: words and phrases that retrieve the clip.
        stroke_s: stroke instant [s] from the clip start, or None (detected).
    """

    label: str
    type: str
    hands: str
    tags: tuple[str, ...] = ()
    synonyms: tuple[str, ...] = ()
    stroke_s: float | None = None

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> Sidecar:
        """Read and validate a sidecar ``.toml``; a bad one is :class:`DemoRejected` (``sidecar``)."""
        path = Path(path)
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DemoRejected(display_path(path), "", "sidecar not found (every demonstration needs a .toml "
                                                        "beside it)", "sidecar") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise DemoRejected(display_path(path), "", f"not valid TOML ({exc})", "sidecar") from None
        return cls.from_dict(raw, display_path(path))

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], source: str = "sidecar") -> Sidecar:
        """Validate a sidecar mapping; errors are :class:`DemoRejected` (kind ``sidecar``)."""
        def bad(field: str, msg: str) -> DemoRejected:
            return DemoRejected(source, field, msg, "sidecar")

        if not isinstance(raw, Mapping):
            raise bad("", f"expected a table, got {type(raw).__name__}")
        unknown = sorted(set(raw) - set(_SIDECAR_FIELDS))
        if unknown:
            raise bad(unknown[0], f"unknown field (known: {', '.join(_SIDECAR_FIELDS)})")
        for field in ("label", "type", "hands"):
            if field not in raw:
                raise bad(field, "missing")
            if not isinstance(raw[field], str):
                raise bad(field, f"expected a string, got {type(raw[field]).__name__} {raw[field]!r}")
        label = raw["label"]
        if not _LABEL_RE.match(label):
            raise bad("label", f"expected lower-case letters, digits and '_', got {label!r}")
        if label in RESERVED_LABELS:
            raise bad("label", f"{label!r} is reserved (its clip file would be the library's {label}.json)")
        if raw["type"] not in GESTURE_TYPES:
            raise bad("type", f"unknown type {raw['type']!r}; expected one of {', '.join(GESTURE_TYPES)}")
        if raw["hands"] not in HANDS:
            raise bad("hands", f"unknown hands {raw['hands']!r}; expected one of {', '.join(HANDS)}")
        words = {}
        for field in ("tags", "synonyms"):
            value = raw.get(field, [])
            if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
                raise bad(field, f"expected a list of non-empty strings, got {value!r}")
            words[field] = tuple(value)
        if not isinstance(raw.get("description", ""), str):
            raise bad("description", f"expected a string, got {raw['description']!r}")
        stroke = raw.get("stroke_s")
        if stroke is not None:
            if isinstance(stroke, bool) or not isinstance(stroke, (int, float)) or not math.isfinite(stroke) \
                    or stroke <= 0:
                raise bad("stroke_s", f"expected a positive number of seconds, got {stroke!r}")
            stroke = float(stroke)
        return cls(label=label, type=raw["type"], hands=raw["hands"], tags=words["tags"],
                   synonyms=words["synonyms"], stroke_s=stroke)

    def to_dict(self) -> dict[str, Any]:
        """The sidecar's fields as written into a clip file (``stroke_s`` only when given)."""
        d: dict[str, Any] = {"label": self.label, "type": self.type, "hands": self.hands, "tags": list(self.tags),
             "synonyms": list(self.synonyms)}
        if self.stroke_s is not None:
            d["stroke_s"] = self.stroke_s
        return d
