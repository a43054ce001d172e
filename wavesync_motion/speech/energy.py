"""Stress times from the audio: the peak of the short-time energy inside each word.

Used for imported timings, which have no phoneme events. Audio has shape
(n_samples,); times are in seconds.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from .words import Word

__all__ = ["ENERGY_HOP_S", "ENERGY_WINDOW_S", "energy_envelope", "energy_stress"]

#: Short-time energy envelope used to find stressed syllables in imported timings:
#: window and hop [s]. 25 ms / 5 ms is the usual speech-analysis frame.
ENERGY_WINDOW_S = 0.025
ENERGY_HOP_S = 0.005


def energy_envelope(audio: np.ndarray, sample_rate: int) -> tuple[np.ndarray, np.ndarray]:
    """Short-time RMS envelope.

    Args:
        audio: waveform, shape (n_samples,), any numeric dtype.
        sample_rate: [Hz].

    Returns:
        ``(t, rms)``: frame centres [s] and RMS amplitude, both shape (n_frames,),
        frames of :data:`ENERGY_WINDOW_S` every :data:`ENERGY_HOP_S`.
    """
    x = np.asarray(audio, dtype=float).ravel()
    win = max(1, int(round(ENERGY_WINDOW_S * sample_rate)))
    hop = max(1, int(round(ENERGY_HOP_S * sample_rate)))
    csum = np.concatenate([[0.0], np.cumsum(x * x)])
    centers = np.arange(0, len(x), hop)
    lo = np.clip(centers - win // 2, 0, len(x))
    hi = np.clip(centers + win - win // 2, 0, len(x))
    rms = np.sqrt((csum[hi] - csum[lo]) / np.maximum(hi - lo, 1))
    return centers / sample_rate, rms


def energy_stress(words: Sequence[Word], audio: np.ndarray, sample_rate: int) -> tuple[Word, ...]:
    """Set each word's ``stress_s`` to the peak of the short-time energy inside it
    (the word centre when no frame falls inside)."""
    t, rms = energy_envelope(audio, sample_rate)
    out = []
    for w in words:
        lo, hi = np.searchsorted(t, [w.start_s, w.end_s], side="left")
        stress = float(t[lo + int(np.argmax(rms[lo:hi]))]) if hi > lo else w.centre_s
        out.append(replace(w, stress_s=min(max(stress, w.start_s), w.end_s)))
    return tuple(out)
