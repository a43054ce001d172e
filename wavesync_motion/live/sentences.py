"""Sentence ends in streamed text: how much of the text received so far is complete sentences.

The streaming planner commits whole sentences only (``docs/streaming.md``): a
sentence is complete when its closing punctuation (:data:`SENTENCE_END_CHARS`, with
any :data:`CLOSING_CHARS` after it) is followed by white space, or ends the text and
cannot be the start of a longer run (:func:`complete_prefix`).
"""
from __future__ import annotations

import re

__all__ = ["CLOSING_CHARS", "SENTENCE_END_CHARS", "complete_prefix", "ends_sentence"]

#: Characters that close a sentence (the offline scripter's sentence ends).
SENTENCE_END_CHARS = ".!?\u2026"
#: Characters that may follow the closing punctuation and still belong to the sentence.
CLOSING_CHARS = "\"')]}\u201d\u2019\u00bb"

_END_RUN = f"[{re.escape(SENTENCE_END_CHARS)}]+[{re.escape(CLOSING_CHARS)}]*"
#: A sentence end followed by white space: the next sentence has begun.
_END_BEFORE_SPACE_RE = re.compile(_END_RUN + r"(?=\s)")
#: A sentence end at the very end of the text received so far.
_END_AT_END_RE = re.compile(_END_RUN + r"\Z")


def complete_prefix(text: str) -> int:
    """Length of the longest prefix of ``text`` that consists of complete sentences.

    A sentence is complete when its closing punctuation (``. ! ? …``, with any closing
    quotes or brackets after it) is followed by white space, or ends the text. At the
    end of the text a closing run is held back when more of it may still come: a
    single ``.`` after a digit (``"3."`` of ``"3.5"``) and ``".."`` (an ellipsis being
    typed); ``"..."``, ``"!"``, ``"?"`` and ``"."`` after a letter complete it.

    Args:
        text: the text received so far.

    Returns:
        The number of characters (0 when no sentence is complete).
    """
    end = 0
    for m in _END_BEFORE_SPACE_RE.finditer(text):
        end = m.end()
    tail = _END_AT_END_RE.search(text)
    if tail is not None:
        run = tail.group(0).rstrip(CLOSING_CHARS)
        before = text[:tail.start()][-1:]
        held = run == ".." or (run == "." and before.isdigit())
        if not held:
            end = len(text)
    return end


def ends_sentence(text: str) -> bool:
    """Whether ``text`` (trailing white space aside) ends with a sentence's closing punctuation."""
    return _END_AT_END_RE.search(text.rstrip()) is not None
