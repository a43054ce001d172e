"""Declared input limits: checked before anything is allocated, each a one-line error.

Everything that grows with the input (speech, timelines, trajectories, plots) is
O(n) in memory, but n itself must be bounded: a 10 MB script or a timeline of 10⁶ s
would otherwise run for minutes and exhaust the memory before failing. Each limit
has a name, a documented default and an environment variable that raises it
(``WAVESYNC_MAX_<NAME>``, e.g. ``WAVESYNC_MAX_WORDS=20000``); the error names the
limit and the variable.

========================  =========  =======================================================
limit                      default    what
========================  =========  =======================================================
``JSON_BYTES``             16 MB      any JSON input file (script, timings, schedule, ...)
``SCRIPT_BYTES``           2 MB       a script file (about 50,000 words of scene-file JSON)
``TEXT_CHARS``             100,000    a text to speak or script: ``CHARS_PER_WORD`` (10) characters per
                                      word of ``WORDS``, and it follows ``WORDS`` when only that is raised
``WORDS``                  10,000     words of one text, script or timings file (about an hour)
``TIMELINE_S``             3,600 s    the end of any word timing or trajectory
``FRAMES``                 200,000    frames of a demonstration or robot-space clip
``NPZ_MEMBER_BYTES``       1 GB       one array of an ``.npz`` (declared size, before reading)
``RATE_HZ``                1,000 Hz   the trajectory's control rate (and at least 1 Hz)
``REQUEST_BYTES``          4 MB       the body of one ``wavesync serve`` request (a script of
                                      ``SCRIPT_BYTES`` and its JSON envelope)
``STREAM_MESSAGE_BYTES``   64 kB      one WebSocket message of a ``wavesync serve`` stream
========================  =========  =======================================================
"""
from __future__ import annotations

import math
import os

from ._errors import InputError, LimitExceeded

__all__ = ["CHARS_PER_WORD", "DEFAULTS", "check", "check_text", "count_words", "limit"]

DEFAULTS: dict[str, float] = {
    "JSON_BYTES": 16e6,
    "SCRIPT_BYTES": 2e6,
    "TEXT_CHARS": 100_000,
    "WORDS": 10_000,
    "TIMELINE_S": 3600.0,
    "FRAMES": 200_000,
    "NPZ_MEMBER_BYTES": 1e9,
    "RATE_HZ": 1000.0,
    "REQUEST_BYTES": 4e6,
    "STREAM_MESSAGE_BYTES": 65536,
}
"""The default of every limit (see the module doc)."""

CHARS_PER_WORD = 10
"""Characters per word that ``TEXT_CHARS`` allows a text of ``WORDS`` words (English
averages about 6 with the space and punctuation): unless set on its own,
``TEXT_CHARS`` is ``CHARS_PER_WORD`` times ``WORDS``, so the two never disagree
about an ordinary text, and the cheap character count bounds the word count's work."""

MIN_RATE_HZ = 1.0
"""The lowest control rate [Hz]."""


def _env(name: str) -> str:
    return f"WAVESYNC_MAX_{name}"


def limit(name: str) -> float:
    """The limit ``name`` (its environment variable, else its default).

    Raises:
        InputError: the variable is set but not a positive number.
    """
    raw = os.environ.get(_env(name))
    if raw is None:
        if name == "TEXT_CHARS" and _env("WORDS") in os.environ:
            return CHARS_PER_WORD * limit("WORDS")
        return DEFAULTS[name]
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputError(_env(name), "", f"expected a positive number, got {raw[:40]!r}")
    return value


def check(name: str, value: float, source: str | os.PathLike, field: str = "", what: str = "") -> None:
    """Raise a one-line :class:`LimitExceeded` (an :class:`InputError`) when ``value``
    exceeds the limit ``name``.

    Args:
        name: a key of :data:`DEFAULTS`.
        value: the measured size.
        source, field: where (the file and the field).
        what: the size in words, e.g. ``"12,345 words"`` (default: the number).
    """
    cap = limit(name)
    if value > cap:
        shown = what or f"{value:,.0f}"
        raise LimitExceeded(source, field, f"{shown} exceeds the limit {name} = {cap:,.0f} "
                                        f"(raise it with {_env(name)}=N)")


def count_words(text: str) -> int:
    """The words of ``text`` as the ``WORDS`` limit counts them: whitespace-separated."""
    return len(text.split())


def check_text(text: str, source: str | os.PathLike, field: str = "") -> None:
    """Check a text against ``TEXT_CHARS`` and then ``WORDS``, before any work on it
    (scripting, synthesis, planning): each is a one-line :class:`LimitExceeded`.

    Args:
        text: the text to speak or script.
        source, field: where it came from, for the error.
    """
    check("TEXT_CHARS", len(text), source, field, f"{len(text):,} characters")
    n = count_words(text)
    check("WORDS", n, source, field, f"{n:,} words")
