"""Acoustic prominence: Praat's intensity contour (through ``praat-parselmouth``).

The ``fluent`` mode puts a gesture's stroke on the intensity peak of its emphasized
word, and the evaluation measures sync against the same peak. Praat's intensity is
the field's reference measure of loudness over time: the squared signal, mean
removed, smoothed by a Gaussian window of effective length ``3.2 / minimum_pitch``
(32 ms for :data:`MIN_PITCH_HZ`), in dB. parselmouth runs Praat's own C++ code
(no Praat install, no network).

The rule where lexical stress and the signal disagree (``docs/speech.md``): eSpeak
NG's stress time is a dictionary prediction of which syllable carries the stress;
the intensity peak is where the listener hears it. When both are known, the
acoustic peak wins; the lexical stress is used only without audio.
"""
from __future__ import annotations

import math

import numpy as np

from .._errors import InputError

__all__ = ["INTENSITY_STEP_S", "MIN_PITCH_HZ", "Intensity", "intensity", "intensity_peak"]

#: Praat's "minimum pitch" of the intensity analysis [Hz]: the window is 3.2 / 100 =
#: 32 ms, long enough to smooth the pitch periods of a voice down to 100 Hz.
MIN_PITCH_HZ = 100.0
#: Time step of the contour [s].
INTENSITY_STEP_S = 0.002

_SRC = "intensity"


class Intensity:
    """An intensity contour: frame times [s] and levels [dB], shape (n_frames,) each."""

    def __init__(self, t_s: np.ndarray, db: np.ndarray):
        self.t_s = np.asarray(t_s, dtype=float)
        self.db = np.asarray(db, dtype=float)

    def peak(self, start_s: float, end_s: float) -> float:
        """Time [s] of the loudest frame in ``[start_s, end_s]``, refined by a parabola
        through it and its neighbours; the span's centre when no frame lies inside."""
        if not (math.isfinite(start_s) and math.isfinite(end_s) and start_s <= end_s):
            raise InputError(_SRC, "start_s/end_s", f"expected start <= end, got [{start_s}, {end_s}]")
        lo, hi = np.searchsorted(self.t_s, [start_s, end_s], side="left")
        if hi <= lo:
            return 0.5 * (start_s + end_s)
        i = lo + int(np.argmax(self.db[lo:hi]))
        t = float(self.t_s[i])
        if 0 < i < len(self.db) - 1:
            y0, y1, y2 = self.db[i - 1], self.db[i], self.db[i + 1]
            den = y0 - 2.0 * y1 + y2
            if den < 0:
                t += 0.5 * (y0 - y2) / den * float(self.t_s[i + 1] - self.t_s[i])
        return min(max(t, start_s), end_s)


def intensity(audio: np.ndarray, sample_rate: int) -> Intensity:
    """Praat's intensity contour of ``audio`` (shape (n_samples,), any numeric dtype).

    Raises:
        InputError: an empty or non-finite signal, or a bad sample rate.
    """
    import parselmouth

    if not (isinstance(sample_rate, (int, np.integer)) and sample_rate > 0):
        raise InputError(_SRC, "sample_rate", f"expected a positive integer, got {sample_rate!r}")
    x = np.asarray(audio, dtype=float).ravel()
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise InputError(_SRC, "audio", "expected a non-empty, finite signal")
    if np.issubdtype(np.asarray(audio).dtype, np.integer):
        x = x / 32768.0
    if x.size < int(6.4 / MIN_PITCH_HZ * sample_rate) + 2:       # shorter than Praat's window
        return Intensity(np.array([0.5 * x.size / sample_rate]), np.array([0.0]))
    snd = parselmouth.Sound(x, sampling_frequency=float(sample_rate))
    it = snd.to_intensity(minimum_pitch=MIN_PITCH_HZ, time_step=INTENSITY_STEP_S, subtract_mean=True)
    return Intensity(np.asarray(it.xs()), np.asarray(it.values)[0])


def intensity_peak(audio: np.ndarray, sample_rate: int, start_s: float, end_s: float) -> float:
    """Time [s] of the intensity peak inside ``[start_s, end_s]`` (see :meth:`Intensity.peak`)."""
    return intensity(audio, sample_rate).peak(start_s, end_s)
