"""Timed words of an utterance (:class:`Timings`) and how their stress times were found.

All times are in seconds from the start of the audio.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import limits
from .._errors import InputError
from .._io import as_float, brief
from .wav import SAMPLE_RATE_RANGE_HZ
from .words import Word

__all__ = ["START_JITTER_S", "STRESS_CENTER", "STRESS_ENERGY", "STRESS_PHONEMES", "STRESS_SOURCES", "Timings",
           "timings_from_obj"]

#: Imported word starts may go backwards by this much [s] (Whisper jitter); more is an error.
START_JITTER_S = 0.05

# stress_source values
STRESS_PHONEMES = "espeak-phonemes"
STRESS_ENERGY = "energy"
STRESS_CENTER = "center"
#: Every ``stress_source`` a timings file may name.
STRESS_SOURCES = (STRESS_PHONEMES, STRESS_ENERGY, STRESS_CENTER, "aligned")


@dataclass(frozen=True)
class Timings:
    """Timed words of an utterance.

    Attributes:
        words: the timed words in speaking order.
        stress_source: how ``stress_s`` was found: ``"espeak-phonemes"`` (TTS phoneme
            events), ``"energy"`` (peak of the short-time energy in the word),
            ``"center"`` (no audio: the word centre).
        sample_rate: sample rate of the matching audio [Hz], or None without audio.
        source: the file the timings were read from (named in error messages, e.g.
            when they do not match a script), or None; not compared.
    """

    words: tuple[Word, ...]
    stress_source: str = STRESS_CENTER
    sample_rate: int | None = None
    source: str | None = field(default=None, compare=False)

    @property
    def starts(self) -> np.ndarray:
        """Word start times [s], shape (n_words,)."""
        return np.array([w.start_s for w in self.words], dtype=float)

    @property
    def ends(self) -> np.ndarray:
        """Word end times [s], shape (n_words,)."""
        return np.array([w.end_s for w in self.words], dtype=float)

    @property
    def centers(self) -> np.ndarray:
        """Word centres (start + end) / 2 [s] (Eq. 2), shape (n_words,)."""
        return 0.5 * (self.starts + self.ends)

    @property
    def stresses(self) -> np.ndarray:
        """Stressed-vowel times [s] (a word's centre where unknown), shape (n_words,)."""
        return np.array([w.stress_or_centre_s for w in self.words], dtype=float)

    def to_json(self) -> dict:
        """``{"words": [{"word", "start", "end", "stress_s"}], "stress_source", "sample_rate"}``
        (times rounded to 1 µs)."""
        return {
            "words": [{"word": w.text, "start": round(w.start_s, 6), "end": round(w.end_s, 6),
                       "stress_s": round(w.stress_or_centre_s, 6)} for w in self.words],
            "stress_source": self.stress_source,
            "sample_rate": self.sample_rate,
        }

    @classmethod
    def from_json(cls, obj: Any, source: str = "<timings>") -> Timings:
        """Inverse of :meth:`to_json`; also accepts any format :func:`~.formats.load_timings` reads."""
        return timings_from_obj(obj, source)


def timings_from_obj(obj: Any, source: str) -> Timings:
    """Timings from a parsed JSON document in any format :func:`load_timings` reads.

    Args:
        obj: the parsed JSON.
        source: the file (or other origin) named in error messages.

    Raises:
        InputError: a malformed document, naming the entry.
    """
    entries: list[tuple[str, Any]] = []  # (field path, entry)
    own = isinstance(obj, Mapping) and "stress_source" in obj
    if isinstance(obj, Mapping) and isinstance(obj.get("segments"), list):
        segs, prefix = obj["segments"], "segments"
    elif isinstance(obj, list) and obj and isinstance(obj[0], Mapping) and "words" in obj[0]:
        segs, prefix = obj, ""
    else:
        segs, prefix = None, ""
    if segs is not None:
        for i, seg in enumerate(segs):
            where = f"{prefix}[{i}]"
            if not isinstance(seg, Mapping):
                raise InputError(source, where, f"expected a segment object, got {type(seg).__name__}")
            ws = seg.get("words")
            if not isinstance(ws, list):
                raise InputError(source, f"{where}.words", "no word timestamps (run Whisper with word timestamps on)")
            entries += [(f"{where}.words[{k}]", w) for k, w in enumerate(ws)]
    elif isinstance(obj, Mapping) and isinstance(obj.get("words"), list):
        entries = [(f"words[{k}]", w) for k, w in enumerate(obj["words"])]
    elif isinstance(obj, list):
        entries = [(f"[{k}]", w) for k, w in enumerate(obj)]
    else:
        raise InputError(source, "", "expected Whisper JSON (segments[].words[]) or a list of "
                                     "{word, start, end}")
    limits.check("WORDS", len(entries), source, "words", f"{len(entries):,} words")
    horizon = limits.limit("TIMELINE_S")
    words: list[Word] = []
    for where, e in entries:
        if not isinstance(e, Mapping):
            raise InputError(source, where, f"expected an object, got {type(e).__name__}")
        word = e.get("word", e.get("text"))
        if not isinstance(word, str):
            raise InputError(source, f"{where}.word", f"expected a string, got {type(word).__name__}")
        start = _seconds(e.get("start"), source, f"{where}.start")
        end = _seconds(e.get("end"), source, f"{where}.end")
        if end < start:
            raise InputError(source, f"{where}.end", f"{end} s is before the start {start} s")
        if end > horizon:
            limits.check("TIMELINE_S", end, source, f"{where}.end", f"{end:g} s")
        word = _strip_word(word)
        if not word:  # punctuation-only token ("...")
            continue
        if words and start < words[-1].start_s:
            if words[-1].start_s - start > START_JITTER_S:
                raise InputError(source, f"{where}.start",
                                 f"{start} s is before the previous word's start {words[-1].start_s} s")
            start = words[-1].start_s
            end = max(end, start)
        stress = e.get("stress_s") if own else None
        stress = _seconds(stress, source, f"{where}.stress_s") if stress is not None else 0.5 * (start + end)
        words.append(Word(start, end, stress_s=min(max(stress, start), end), text=word))
    if not words:
        raise InputError(source, "", "no timed words")
    stress_source = obj.get("stress_source", STRESS_CENTER) if own else STRESS_CENTER
    if stress_source not in STRESS_SOURCES:
        raise InputError(source, "stress_source", f"expected one of {STRESS_SOURCES}, got {brief(stress_source)}")
    sr = obj.get("sample_rate") if isinstance(obj, Mapping) else None
    lo, hi = SAMPLE_RATE_RANGE_HZ
    if sr is not None and (isinstance(sr, bool) or not isinstance(sr, int) or not lo <= sr <= hi):
        raise InputError(source, "sample_rate", f"expected an integer in [{lo}, {hi}] Hz or null, got {brief(sr)}")
    return Timings(tuple(words), stress_source, sr, source)


def _seconds(v: Any, source: str, where: str) -> float:
    t = as_float(v)
    if t is None:
        raise InputError(source, where, f"expected a time in seconds, got {brief(v)}")
    if not math.isfinite(t) or t < 0:
        raise InputError(source, where, f"expected a finite time >= 0 s, got {brief(v)}")
    return t


_EDGE_RE = re.compile(r"^[\W_]+|[\W_]+$")


def _strip_word(word: str) -> str:
    return _EDGE_RE.sub("", word.strip())
