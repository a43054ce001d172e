"""How a script's word names a gesture: retrieval keys, find levels and fallbacks.

:meth:`~.store.GestureLibrary.find` looks a word up by exact label, then synonym,
then tag (:data:`FIND_LEVELS`); words are normalized (:func:`retrieval_key`: case,
punctuation, simple plural/-ing/-ed stemming) and multi-word phrases match labels
with underscores. A word naming a known gesture the library lacks
(:func:`requested_type`) gets another clip of its type only for the types of
:data:`SAME_TYPE_FALLBACK`; any other word gets the default beat
(:data:`DEFAULT_LABEL`).
"""
from __future__ import annotations

import re

from ..scripting.vocabulary import DEFAULT_TYPES
from .sidecar import GESTURE_TYPES

__all__ = ["DEFAULT_LABEL", "FIND_LEVELS", "SAME_TYPE_FALLBACK", "requested_type", "retrieval_key"]

#: Label of the fallback gesture (else the first clip of type ``beat``, else none).
DEFAULT_LABEL = "beat"

#: Gesture types whose clips may stand in for each other when the library lacks the
#: requested one: any beat marks the rhythm, any deictic points. An iconic or
#: metaphoric clip carries its own meaning (``small`` vs ``big``, ``stop`` vs
#: ``hello``): a missing one is no gesture, not another of its type.
SAME_TYPE_FALLBACK = ("beat", "deictic")

#: How :meth:`~.store.GestureLibrary.find` found a clip: the first three retrieve the word;
#: ``fallback`` is the default beat for a word naming no known gesture; ``type`` is
#: another clip of the type of a known gesture the library lacks; ``none`` means no
#: gesture (the clip is None).
FIND_LEVELS = ("label", "synonym", "tag", "fallback", "type", "none")


def requested_type(word: str | None) -> str | None:
    """The gesture type a script's action asks for, when it names a known gesture: a
    type name itself (``"deictic"``) or a label of the default vocabulary
    (:data:`~wavesync_motion.scripting.vocabulary.DEFAULT_TYPES`: ``"point"`` -> ``"deictic"``,
    ``"beat"`` -> ``"beat"``); None for any other word."""
    if word is None:
        return None
    key = str(word).strip().lower()
    if key in GESTURE_TYPES:
        return key
    return DEFAULT_TYPES.get(key)


_WORD_RE = re.compile(r"[a-z0-9]+")


def _stem(token: str) -> str:
    """Crude English stemming shared by the index and the queries (consistency over accuracy).

    Strips one of ``-ies`` (→ y), ``-ing``, ``-ed``, ``-es`` (after s/sh/ch/x/z), ``-s``;
    undoubles a final consonant (``stopping`` → ``stop``); drops a final silent ``e``
    (``wave``, ``waves``, ``waving``, ``waved`` → ``wav``).
    """
    t = token
    if len(t) > 4 and t.endswith("ies"):
        return t[:-3] + "y"
    if len(t) > 5 and t.endswith("ing"):
        t = t[:-3]
    elif len(t) > 4 and t.endswith("ed") and not t.endswith("eed"):
        t = t[:-2]
    elif len(t) > 4 and re.search(r"(ss|sh|ch|x|z)es$", t):
        t = t[:-2]
    elif len(t) > 3 and t.endswith("s") and not t.endswith(("ss", "us", "is")):
        t = t[:-1]
    if len(t) > 3 and t[-1] == t[-2] and t[-1] not in "aeiouls":   # stopp -> stop
        t = t[:-1]
    if len(t) > 3 and t.endswith("e") and not t.endswith("ee"):
        t = t[:-1]
    return t


def retrieval_key(text: str, stem: bool = True) -> str:
    """Retrieval key of a word or phrase: lower case, punctuation and ``_`` as spaces,
    each word stemmed unless ``stem`` is False (``"Safety-Lines!"`` and ``"safety_line"``
    → ``"safety lin"``)."""
    words = _WORD_RE.findall(str(text).lower().replace("_", " "))
    return " ".join(_stem(t) for t in words) if stem else " ".join(words)
