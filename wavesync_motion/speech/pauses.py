"""Silences inserted into timed speech at word boundaries (no time-stretching).

The shift of the words is :mod:`~wavesync_motion.planning.timeline`'s; this module validates
the pauses, rounds them to whole samples and puts the zeros into the audio, in the
gap before each delayed word. Audio has shape (n_samples,); times are in seconds.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from .._errors import InputError
from ..planning.timeline import Pause, pause_samples, word_shifts
from .timings import Timings

__all__ = ["insert_pauses", "pause_positions"]


def insert_pauses(timings: Timings, audio: np.ndarray | None, sample_rate: int | None,
                  boundary_delays: Sequence[tuple[int, float]] | Mapping[int, float]
                  ) -> tuple[Timings, np.ndarray | None]:
    """Insert silences before given words (no time-stretching).

    Args:
        timings: the words, n_words entries.
        audio: the matching waveform, shape (n_samples,), or None (timings only).
        sample_rate: of ``audio`` [Hz]; with a rate, every delay is rounded to a whole
            number of samples and the timings shift by exactly that much.
        boundary_delays: ``(word_index, delay_s)`` pairs (or a mapping): insert
            ``delay_s`` seconds of silence just before word ``word_index``, so every word
            with index >= ``word_index`` is shifted by ``delay_s``; shifts accumulate
            (pairs with the same index add up). ``word_index`` in ``0..n_words-1``,
            ``delay_s >= 0``. This is the scheduler's forward-propagation output.

    Returns:
        ``(timings, audio)``: shifted timings and the audio with zeros inserted in the
        middle of the gap before each delayed word (at its start when words touch);
        ``audio`` is None when None was given.

    Raises:
        InputError: bad index or delay.
    """
    items = list(boundary_delays.items()) if isinstance(boundary_delays, Mapping) else list(boundary_delays)
    n = len(timings.words)
    pauses = []
    for pos, item in enumerate(items):
        try:
            k, d = item
        except (TypeError, ValueError):
            raise InputError("boundary_delays", f"[{pos}]", f"expected (word_index, delay_s), got {item!r}") from None
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < n:
            raise InputError("boundary_delays", f"[{pos}]", f"word index must be an integer in 0..{n - 1}, got {k!r}")
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating)) or not math.isfinite(d) or d < 0:
            raise InputError("boundary_delays", f"[{pos}]", f"delay must be a finite number of seconds >= 0, got {d!r}")
        pauses.append(Pause(int(k), float(d)))
    if audio is not None and not sample_rate:
        raise InputError("sample_rate", "", "required together with audio")
    shift = word_shifts(n, pauses, sample_rate)
    new_words = tuple(replace(w, start_s=w.start_s + s, end_s=w.end_s + s,
                              stress_s=None if w.stress_s is None else w.stress_s + s)
                      for w, s in zip(timings.words, shift))
    new_timings = Timings(new_words, timings.stress_source,
                          timings.sample_rate if timings.sample_rate is not None else sample_rate, timings.source)
    if audio is None:
        return new_timings, None
    if not sample_rate:  # checked above; narrows the type
        raise InputError("sample_rate", "", "required together with audio")
    audio = np.asarray(audio)
    if audio.ndim != 1:
        raise InputError("audio", "", f"expected shape (n_samples,), got {audio.shape}")
    positions = pause_positions(timings, len(audio), sample_rate)
    n_ins = pause_samples(n, pauses, sample_rate)
    pieces, prev = [], 0
    for k in np.flatnonzero(n_ins):
        p = int(positions[k])
        pieces += [audio[prev:p], np.zeros(int(n_ins[k]), dtype=audio.dtype)]
        prev = p
    pieces.append(audio[prev:])
    return new_timings, np.concatenate(pieces)


def pause_positions(timings: Timings, n_samples: int, sample_rate: int) -> np.ndarray:
    """Sample index, for every word k, where a pause before word k is inserted: the
    middle of the gap between word k-1's end and word k's start (from 0 for k = 0),
    never before word k-1's end unless the words overlap; non-decreasing.
    Shape (n_words,)."""
    starts, ends = timings.starts, timings.ends
    prev_end = np.concatenate([[0.0], ends[:-1]])
    mid = np.where(starts > prev_end, 0.5 * (prev_end + starts), starts)
    pos = np.clip(np.round(mid * sample_rate).astype(np.int64), 0, n_samples)
    return np.maximum.accumulate(pos)
