"""The word type shared by the speech front end and the scheduler.

A :class:`Word` is one spoken word on the speech timeline: its span, the time of its
stressed syllable and, for scheduling, its importance and prosodic segment. Speech
timings (:class:`~.timings.Timings`) hold words with ``alpha`` and ``segment`` left at
their defaults; the scheduler (:func:`~.wavefront.schedule`) takes words with the
script's weights and segments. This module imports nothing else of the package, so
the scheduler stays independent of TTS.

All times are in seconds from the start of the audio.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Word", "WordTiming"]


@dataclass(frozen=True)
class Word:
    """One spoken word.

    Args:
        start_s: start time [s].
        end_s: end time [s], ``>= start_s``.
        alpha: semantic importance weight (Eq. 3), ``>= 0`` (the paper uses [0, 1]);
            1.0 (all words alike) for words that come from speech alone.
        segment: index of the prosodic segment the word belongs to; along a list of
            words in time order it never decreases (0 for speech alone: one segment).
        stress_s: time [s] of the primary-stressed syllable, inside
            ``[start_s, end_s]``; ``None`` means the word's centre (the paper's t_c).
        text: the word, punctuation stripped; empty when only its times matter.
    """

    start_s: float
    end_s: float
    alpha: float = 1.0
    segment: int = 0
    stress_s: float | None = None
    text: str = ""

    @property
    def centre_s(self) -> float:
        """Temporal centre t_c = (start_s + end_s) / 2 (Eq. 2) [s]."""
        return 0.5 * (self.start_s + self.end_s)

    @property
    def stress_or_centre_s(self) -> float:
        """``stress_s``, or :attr:`centre_s` when the stress time is unknown [s]."""
        return self.centre_s if self.stress_s is None else self.stress_s


#: The speech timings' name of :class:`Word` (the same class).
WordTiming = Word
