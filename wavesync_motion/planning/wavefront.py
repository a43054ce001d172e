"""Wavefront scheduler (paper Eq. 4, 6-10): numbers in, plan out.

The scheduler places one parabolic pulse per gesture on the speech timeline,
aligns its stroke peak with the gesture's target, and resolves conflicts between
consecutive gestures in time order: first by compressing the later gesture
around its peak (never below its lower bound, Eq. 7), then by the minimal delay
(Eq. 9) that is applied to that gesture, every later gesture and every later
word (Eq. 10).  It knows nothing of files, robots, TTS or Meshcat.

Entry point::

    plan = schedule(words, gestures, SchedulerParams())

with ``words`` a sequence of :class:`~.words.Word` (timings in the original, undelayed
timeline, per-word importance and segment membership) and ``gestures`` a
sequence of :class:`~.schedule_types.GestureRequest` (segment, nominal duration, stroke phase,
TOPP-RA lower bound, target word span).  The closed forms and their derivations
are in ``docs/scheduler.md``.

This module runs the steps (targets, bounds, aligned peaks, the resolution in time
order, the word shifts, the playing windows); the types it takes and returns are
:mod:`.schedule_types`, the validated input arrays :mod:`.schedule_inputs`, the closed
forms :mod:`.pulses`, and the ``fluent`` mode's resolution :mod:`.fluent`.

Pulse convention (Eq. 4): every pulse has unit height; a gesture of duration
``D`` and stroke phase ``phi`` rises over ``wL = phi*D`` seconds and falls over
``wR = (1-phi)*D`` seconds, as two half-parabolas meeting at the peak.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from .._errors import InputError
from ..speech.words import Word
from .fluent import Transition, fluent_pass
from .pulses import fitting_duration, overlap_peak, siw_argmax
from .schedule_inputs import (
    INPUT_SOURCE,
    GestureArrays,
    WordArrays,
    duration_bounds,
    gesture_arrays,
    word_arrays,
)
from .schedule_types import (
    SAFETY_MARGIN_S,
    DroppedGesture,
    GestureRequest,
    Plan,
    ScheduledGesture,
    ScheduledWord,
    SchedulerParams,
)
from .timeline import Pause, word_shifts

logger = logging.getLogger(__name__)

__all__ = [
    "Pause",
    "Word",
    "schedule",
]

# --------------------------------------------------------------------------- scheduler steps

def _targets(gestures: Sequence[GestureRequest], w: WordArrays, g: GestureArrays, sigma_s: float) -> np.ndarray:
    """Target time [s] of every gesture in the original timeline, shape (n_gestures,).

    One target word: its stress time; a phrase: the centre of its span; none: the
    global maximum of the segment's own SIW contribution s_j (vectorized over the
    gestures; the centre of the segment's words when all its weights are 0).

    Raises:
        InputError: a target span that is not an ordered span inside its segment.
    """
    n_g = len(gestures)
    target = np.empty(n_g)
    need_max = []
    for j, gr in enumerate(gestures):
        tw = gr.target_words
        if tw is None:
            need_max.append(j)
            continue
        a, b = int(tw[0]), int(tw[1])
        if not (g.first[j] <= a <= b < g.first[j] + g.n_words[j]):
            raise InputError(INPUT_SOURCE, f"gestures[{j}].target_words",
                             f"expected an ordered word span inside segment {gr.segment} "
                             f"(words {int(g.first[j])}..{int(g.first[j] + g.n_words[j] - 1)}), got {tw!r}")
        target[j] = w.stress[a] if a == b else 0.5 * (w.start[a] + w.end[b])
    if need_max:
        idx = np.asarray(need_max)
        first, count = g.first[idx], g.n_words[idx]
        cols = np.arange(int(count.max()))
        valid = cols[None, :] < count[:, None]
        wi = np.where(valid, first[:, None] + cols[None, :], first[:, None])
        a_pad = np.where(valid, w.alpha[wi], 0.0)
        tmax = siw_argmax(w.centre[wi], a_pad, sigma_s)
        flat = a_pad.sum(1) <= 0                          # all weights zero: no maximum exists
        mid = 0.5 * (w.start[first] + w.end[first + count - 1])
        target[idx] = np.where(flat, mid, tmax)
    for j, gr in enumerate(gestures):
        if gr.target_s is not None:
            ts = float(gr.target_s)
            lo, hi = float(w.start[g.first[j]]), float(w.end[g.first[j] + g.n_words[j] - 1])
            if not (math.isfinite(ts) and lo <= ts <= hi):
                raise InputError(INPUT_SOURCE, f"gestures[{j}].target_s",
                                 f"expected a time inside segment {gr.segment} ([{lo:.3f}, {hi:.3f}] s), got {ts!r}")
            target[j] = ts
    return target


def _aligned_peaks(w: WordArrays, g: GestureArrays, target: np.ndarray, upper: np.ndarray,
                   p: SchedulerParams) -> np.ndarray:
    """Stroke peak [s] of every gesture before conflicts are resolved, original
    timeline, shape (n_gestures,).

    ``no_siw``: phi * U_j after the segment's first word starts; ``stroke``: the target
    minus ``stroke_lead_s``; ``overlap``: the maximizer of Eq. 6 with the uncompressed
    duration U_j (the target when the segment has no weight).
    """
    if p.mode == "no_siw":
        return w.start[g.first] + g.phi * upper
    if p.alignment == "stroke":
        return target - p.stroke_lead_s
    peak0 = np.empty(len(target))
    for j in range(len(target)):
        sl = slice(int(g.first[j]), int(g.first[j] + g.n_words[j]))
        if w.alpha[sl].sum() <= 0:
            peak0[j] = target[j]
        else:
            peak0[j] = overlap_peak(float(upper[j]), float(g.phi[j]), w.centre[sl], w.alpha[sl], p.sigma_s)
    return peak0


def _resolve(peak0: np.ndarray, phi: np.ndarray, upper: np.ndarray, lower: np.ndarray,
             p: SchedulerParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resolve conflicts in time order (Eq. 7, 9, 10): one O(n) pass of plain floats.

    Each gesture keeps its upper bound if its crossover with the previous one is
    valid; else it is compressed around its peak, down to its lower bound; if that
    is not enough it is delayed by the minimal Delta_j (Eq. 9), which also moves
    every later gesture. ``no_wavefront`` resolves nothing.

    Args:
        peak0: aligned peaks [s], original timeline, shape (n_gestures,).
        phi: stroke phases, shape (n_gestures,).
        upper, lower: duration bounds [s], shape (n_gestures,) each.
        p: the parameters (rho_C, mode).

    Returns:
        ``(duration, peak, delay)`` [s], shape (n_gestures,) each: final durations,
        peaks in the final timeline, and each gesture's own delay Delta_j.
    """
    n_g = len(peak0)
    k = math.sqrt(1.0 - p.rho_C)
    resolve = p.mode != "no_wavefront"
    pk0, ph, up, lo = peak0.tolist(), phi.tolist(), upper.tolist(), lower.tolist()
    dur = [0.0] * n_g
    delay = [0.0] * n_g
    peak = [0.0] * n_g
    offset = 0.0
    prev_peak = prev_fall = 0.0
    for j in range(n_g):
        pj = pk0[j] + offset
        dj = up[j]
        if resolve and j > 0:
            gap = pj - prev_peak
            d_fit = fitting_duration(gap, prev_fall, ph[j], k)
            if d_fit < dj:
                if d_fit >= lo[j]:
                    dj = max(lo[j], d_fit - SAFETY_MARGIN_S)
                else:
                    dj = lo[j]
                    dl = prev_peak + k * (prev_fall + ph[j] * dj) - pj + SAFETY_MARGIN_S
                    delay[j] = dl
                    offset += dl
                    pj += dl
        dur[j] = dj
        peak[j] = pj
        prev_peak, prev_fall = pj, (1.0 - ph[j]) * dj
    return np.asarray(dur), np.asarray(peak), np.asarray(delay)


def _windows(peak: np.ndarray, rise: np.ndarray, fall: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Playing windows ``(crossover_in, crossover_out)`` [s], shape (n_gestures,) each.

    Each window is the pulse's support clamped at the crossovers with its
    neighbours, then made ordered by a running maximum over in_0, out_0, in_1, ...
    (``docs/scheduler.md``).

    Args:
        peak: peaks [s]; rise, fall: half-widths wL, wR [s]; shape (n_gestures,) each.
    """
    if len(peak) == 0:
        return np.zeros(0), np.zeros(0)
    g_start, g_end = peak - rise, peak + fall
    if len(peak) > 1:
        x = (peak[:-1] * rise[1:] + peak[1:] * fall[:-1]) / (fall[:-1] + rise[1:])
        raw_in = np.r_[g_start[0], np.maximum(g_start[1:], x)]
        raw_out = np.r_[np.minimum(g_end[:-1], x), g_end[-1]]
    else:
        raw_in, raw_out = g_start.copy(), g_end.copy()
    win = np.maximum.accumulate(np.column_stack([raw_in, raw_out]).ravel())
    return win[0::2], win[1::2]


def schedule(words: Sequence[Word], gestures: Sequence[GestureRequest],
             params: SchedulerParams | None = None, transition: Transition | None = None) -> Plan:
    """Schedule gestures against speech (WaveSync Eq. 4, 6-10).

    Args:
        words: the spoken words in time order, original timeline (see :class:`~.words.Word`).
        gestures: at most one gesture per segment, in increasing segment order;
            segments without a gesture carry speech only.
        params: scheduler parameters; defaults to :class:`SchedulerParams()`.
        transition: ``fluent`` only: ``transition(a, b)`` [s], the shortest move from
            request ``a``'s stroke (None: rest) to request ``b``'s; default: the
            constant ``params.min_transition_s``.

    Returns:
        The :class:`Plan`, every time in the final (delayed) timeline.

    Raises:
        InputError: naming the offending word/gesture field.

    Steps: targets, duration bounds, aligned peaks (original timeline), resolution
    in time order, then the pauses shift the words (Eq. 10) and the crossover
    windows are computed. Cost: O(n_words + n_gestures * m) numpy work (m = words of
    the largest segment) and one O(n_gestures) pass of float arithmetic for the
    resolution.
    """
    p = SchedulerParams() if params is None else params
    w = word_arrays(words)
    g = gesture_arrays(gestures, w)
    target = _targets(gestures, w, g, p.sigma_s)
    upper, lower = duration_bounds(g, p)
    peak0 = _aligned_peaks(w, g, target, upper, p)
    replaces: list[str | None] = [None] * len(gestures)
    dropped: tuple[DroppedGesture, ...] = ()
    if p.mode == "fluent":
        gestures, g, target, lower, dur, peak, delay, replaces, dropped = fluent_pass(
            w, g, gestures, target, upper, lower, peak0, p, transition)
    else:
        dur, peak, delay = _resolve(peak0, g.phi, upper, lower, p)
    rise = g.phi * dur
    fall = dur - rise
    g_start, g_end = peak - rise, peak + fall
    x_in, x_out = _windows(peak, rise, fall)

    # the pause Delta_j goes before the first word of gesture j's segment
    pauses = tuple(Pause(int(g.first[j]), float(delay[j])) for j in np.flatnonzero(delay > 0))
    shift = word_shifts(len(words), pauses)
    target_f = target + (shift[g.first] if len(gestures) else np.zeros(0))

    sched = tuple(
        ScheduledGesture(
            index=j, segment=int(g.segment[j]), label=gestures[j].label,
            target_s=float(target_f[j]), peak_s=float(peak[j]),
            start_s=float(g_start[j]), end_s=float(g_end[j]), stroke_phase=float(g.phi[j]),
            nominal_duration_s=float(g.d0[j]), duration_s=float(dur[j]), lower_bound_s=float(lower[j]),
            topp_min_duration_s=float(g.dtopp[j]), tau=float(dur[j] / g.d0[j]),
            crossover_in_s=float(x_in[j]), crossover_out_s=float(x_out[j]), delay_s=float(delay[j]),
            replaces=replaces[j],
        )
        for j in range(len(gestures))
    )
    s_start, s_end, s_stress = (w.start + shift).tolist(), (w.end + shift).tolist(), (w.stress + shift).tolist()
    al, sg = w.alpha.tolist(), w.segment.tolist()
    swords = tuple(ScheduledWord(i, sg[i], s_start[i], s_end[i], s_stress[i], al[i]) for i in range(len(words)))
    total = float(delay.sum())
    if total > 0:
        logger.debug("wavefront: %d pause(s), %.3f s in total", len(pauses), total)
    return Plan(gestures=sched, words=swords, pauses=pauses, total_delay_s=total, params=p, dropped=dropped)
