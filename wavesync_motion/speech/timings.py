"""Timed words of an utterance (:class:`Timings`) and how their stress times were found.

All times are in seconds from the start of the audio.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..words import Word

__all__ = ["STRESS_CENTER", "STRESS_ENERGY", "STRESS_PHONEMES", "STRESS_SOURCES", "Timings"]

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
        from .formats import timings_from_obj  # formats imports this module

        return timings_from_obj(obj, source)
