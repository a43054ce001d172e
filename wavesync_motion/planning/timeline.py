"""Pauses on the speech timeline and the shifts they cause (paper Eq. 10).

A pause of ``delay_s`` seconds inserted just before word ``k`` moves word ``k``,
every later word and everything timed with them by ``delay_s``; pauses
accumulate along the words, and pauses before the same word add up. This is the one
implementation of that rule, used by the scheduler's delays
(:func:`~.wavefront.schedule`), the composer's delays and lead-in
(:func:`~.composer.compose`) and the silences inserted into the audio
(:func:`~.pauses.insert_pauses`).

All times are in seconds; word indices count from 0 in speaking order.
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from .._errors import InputError

__all__ = ["Pause", "merge_pauses", "pause_per_word", "pause_samples", "word_shifts"]


class Pause(NamedTuple):
    """Insert ``delay_s`` seconds of silence before word ``word_index``."""

    word_index: int
    delay_s: float


def pause_per_word(n_words: int, pauses: Iterable[tuple[int, float]]) -> np.ndarray:
    """Total pause [s] inserted just before each word.

    Args:
        n_words: number of words.
        pauses: ``(word_index, delay_s)`` pairs (e.g. :class:`Pause`), ``word_index``
            in ``0..n_words-1``; pairs with the same index add up, in the order given.

    Returns:
        shape (n_words,).

    Raises:
        InputError: a word index outside ``0..n_words-1``.
    """
    items = list(pauses)
    out = np.zeros(n_words)
    if items:
        idx = np.fromiter((k for k, _ in items), np.int64, len(items))
        delay = np.fromiter((d for _, d in items), float, len(items))
        bad = (idx < 0) | (idx >= n_words)
        if bad.any():
            raise InputError("pauses", f"[{int(np.argmax(bad))}]",
                             f"word index must be in 0..{n_words - 1}, got {int(idx[bad][0])}")
        np.add.at(out, idx, delay)
    return out


def pause_samples(n_words: int, pauses: Iterable[tuple[int, float]], sample_rate: int) -> np.ndarray:
    """Each word's total pause (:func:`pause_per_word`) rounded to whole audio samples.

    Args:
        n_words: number of words.
        pauses: ``(word_index, delay_s)`` pairs.
        sample_rate: of the audio [Hz].

    Returns:
        number of samples to insert before each word, int64, shape (n_words,).
    """
    return np.round(pause_per_word(n_words, pauses) * sample_rate).astype(np.int64)


def word_shifts(n_words: int, pauses: Iterable[tuple[int, float]], sample_rate: int | None = None) -> np.ndarray:
    """How far [s] each word moves when the pauses are inserted.

    Word ``i`` moves by the sum of every pause before words ``0..i``.

    Args:
        n_words: number of words.
        pauses: ``(word_index, delay_s)`` pairs, indices in ``0..n_words-1``.
        sample_rate: of the audio [Hz]; when given, each word's total pause is first
            rounded to whole samples (:func:`pause_samples`), so the words move
            exactly as much as the audio does.

    Returns:
        non-decreasing shifts, shape (n_words,).
    """
    if sample_rate:
        per_word = pause_samples(n_words, pauses, sample_rate) / float(sample_rate)
    else:
        per_word = pause_per_word(n_words, pauses)
    return np.cumsum(per_word)


def merge_pauses(*groups: Iterable[tuple[int, float]]) -> tuple[tuple[Pause, ...], float]:
    """Pauses from several sources as one list.

    Args:
        groups: sequences of ``(word_index, delay_s)`` pairs.

    Returns:
        ``(pauses, total_s)``: one :class:`Pause` per word index, delays at the same
        index added in the order given, sorted by word index; and the sum of all
        delays [s].
    """
    merged: dict[int, float] = {}
    for group in groups:
        for k, d in group:
            merged[k] = merged.get(k, 0.0) + d
    return tuple(Pause(k, merged[k]) for k in sorted(merged)), float(sum(merged.values()))
