"""The scheduler's inputs, validated and turned into arrays, and the duration bounds
read from them (Eq. 7).

The words become :class:`WordArrays` and the gesture requests :class:`GestureArrays`
(each field of shape (n_words,) or (n_gestures,), times in [s] of the original
timeline); a bad value raises :class:`~wavesync_motion.InputError` naming the offending
``words[i].<field>`` or ``gestures[j].<field>``. Both the paper's resolution
(:mod:`.wavefront`) and the ``fluent`` pass (:mod:`.fluent`) read them.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from .._errors import InputError
from ..speech.words import Word
from .schedule_types import GestureRequest, SchedulerParams

__all__ = [
    "INPUT_SOURCE",
    "GestureArrays",
    "WordArrays",
    "duration_bounds",
    "gesture_arrays",
    "word_arrays",
]

INPUT_SOURCE = "scheduler input"
"""What the scheduler's input errors name as their source."""


class WordArrays(NamedTuple):
    """The words as arrays in the original timeline, each of shape (n_words,)."""

    start: np.ndarray      # start times [s]
    end: np.ndarray        # end times [s]
    alpha: np.ndarray      # importance weights
    segment: np.ndarray    # segment indices, int64, non-decreasing
    stress: np.ndarray     # stressed-syllable times [s] (the centre where unknown)
    centre: np.ndarray     # centres t_c [s]


class GestureArrays(NamedTuple):
    """The gesture requests as arrays, each of shape (n_gestures,)."""

    segment: np.ndarray    # segment indices, int64, increasing
    d0: np.ndarray         # nominal durations D0 [s]
    phi: np.ndarray        # stroke phases in (0, 1)
    dtopp: np.ndarray      # TOPP-RA minimum durations [s]
    first: np.ndarray      # index of the first word of the gesture's segment
    n_words: np.ndarray    # number of words of the gesture's segment


def _column(items: Sequence[Any], attr: str, dtype: type, what: str) -> np.ndarray:
    """Attribute ``attr`` of every item as an array of ``dtype``, shape (len(items),)
    (``None`` becomes NaN in a float column).

    Raises:
        InputError: a value that is not a number, naming ``<what>[i].<attr>``.
    """
    try:
        return np.fromiter((getattr(x, attr) for x in items), dtype, len(items))
    except (TypeError, ValueError):
        i = next((i for i, x in enumerate(items) if not _is_number(getattr(x, attr), dtype)), 0)
        raise InputError(INPUT_SOURCE, f"{what}[{i}].{attr}", f"expected a number, got {items[i]}") from None


def _is_number(value: Any, dtype: type) -> bool:
    try:
        np.fromiter((value,), dtype, 1)
    except (TypeError, ValueError):
        return False
    return True


def word_arrays(words: Sequence[Word]) -> WordArrays:
    """Validate the words and turn them into arrays.

    Raises:
        InputError: a non-finite time or weight, ``end_s < start_s``, a stress time
            outside the word, a negative weight or segment, words out of time order
            or decreasing segments; naming ``words[i].<field>``.
    """
    n = len(words)
    start = _column(words, "start_s", float, "words")
    end = _column(words, "end_s", float, "words")
    alpha = _column(words, "alpha", float, "words")
    seg = _column(words, "segment", np.int64, "words")
    stress = _column(words, "stress_s", float, "words")            # None -> NaN -> the centre
    stress = np.where(np.isnan(stress), 0.5 * (start + end), stress)

    def bad(mask: np.ndarray, fld: str, what: str) -> None:
        if mask.any():
            i = int(np.argmax(mask))
            raise InputError(INPUT_SOURCE, f"words[{i}].{fld}", what.format(w=words[i]))

    bad(~(np.isfinite(start) & np.isfinite(end) & np.isfinite(stress) & np.isfinite(alpha)), "start_s",
        "expected finite times and weight, got {w}")
    bad(end < start, "end_s", "end before start: {w}")
    bad((stress < start) | (stress > end), "stress_s", "stress time outside [start_s, end_s]: {w}")
    bad(alpha < 0, "alpha", "expected a weight >= 0, got {w}")
    bad(seg < 0, "segment", "expected a segment index >= 0, got {w}")
    if n > 1:
        bad(np.r_[False, np.diff(start) < 0], "start_s", "words must be in time order; got {w} after an earlier start")
        bad(np.r_[False, np.diff(seg) < 0], "segment", "segment indices must not decrease along the words; got {w}")
    return WordArrays(start, end, alpha, seg, stress, 0.5 * (start + end))


def gesture_arrays(gestures: Sequence[GestureRequest], w: WordArrays) -> GestureArrays:
    """Validate the gesture requests, turn them into arrays and find each one's words.

    Raises:
        InputError: a non-positive duration, a phase outside (0, 1), a negative
            TOPP-RA duration, segments not increasing, or a segment without words;
            naming ``gestures[j].<field>``.
    """
    n_g = len(gestures)
    gseg = _column(gestures, "segment", np.int64, "gestures")
    d0 = _column(gestures, "nominal_duration_s", float, "gestures")
    phi = _column(gestures, "stroke_phase", float, "gestures")
    dtopp = _column(gestures, "topp_min_duration_s", float, "gestures")

    def gbad(mask: np.ndarray, fld: str, what: str) -> None:
        if mask.any():
            i = int(np.argmax(mask))
            raise InputError(INPUT_SOURCE, f"gestures[{i}].{fld}", what.format(g=gestures[i]))

    gbad(~(np.isfinite(d0) & (d0 > 0)), "nominal_duration_s", "expected a positive duration, got {g}")
    gbad(~((phi > 0) & (phi < 1)), "stroke_phase", "expected a phase in (0, 1), got {g}")
    gbad(~(np.isfinite(dtopp) & (dtopp >= 0)), "topp_min_duration_s", "expected a duration >= 0, got {g}")
    if n_g > 1:
        gbad(np.r_[False, np.diff(gseg) <= 0], "segment",
             "expected at most one gesture per segment, in increasing segment order; got {g}")
    first = np.searchsorted(w.segment, gseg, side="left")
    count = np.searchsorted(w.segment, gseg, side="right") - first
    gbad(count == 0, "segment", "the gesture's segment has no words: {g}")
    return GestureArrays(gseg, d0, phi, dtopp, first, count)


def duration_bounds(g: GestureArrays, p: SchedulerParams) -> tuple[np.ndarray, np.ndarray]:
    """Duration bounds ``(upper, lower)`` [s] of every gesture (Eq. 7), shape (n_gestures,) each.

    U_j = max(D0_j, D_TOPP,j) (a clip faster than TOPP-RA allows is slowed) and
    L_j = max(rho_D * D0_j, D_TOPP,j); ``no_dmp`` plays raw keyframes: U_j = L_j = D0_j.
    """
    if p.mode == "no_dmp":
        return g.d0.copy(), g.d0.copy()
    return np.maximum(g.d0, g.dtopp), np.maximum(p.rho_D * g.d0, g.dtopp)
