"""The ``fluent`` mode's resolution: speech first (``docs/scheduler.md``, "Fluent mode";
``docs/fluent.md``).

The same targets, bounds and aligned peaks as the paper's scheduler, a different pass in
time order: a gesture that cannot follow the previous one by the crossover rule even
compressed to its bound is co-articulated with it (the stroke-to-stroke transition
takes the overlap, at most :attr:`~.schedule_types.SchedulerParams.coarticulation_fraction`
of the peak gap); a stroke may lag its target by ``max_stroke_lag_s``; any time still
missing becomes a pause within the budget (per boundary, before the first word, in
total). Each gesture takes the first of its variants (the request, then its fallback)
that fits; when none does, the less important of the two gestures gives way
(:class:`~.schedule_types.DroppedGesture`).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from .pulses import fitting_duration
from .schedule_inputs import GestureArrays, WordArrays, duration_bounds, gesture_arrays
from .schedule_types import SAFETY_MARGIN_S, DroppedGesture, GestureRequest, SchedulerParams

__all__ = [
    "FLUENT_START_SHARE",
    "Transition",
    "fluent_pass",
]

FLUENT_START_SHARE = 1.0
"""``fluent``: the share of the first gesture's preparation that the approach from
rest may replace: all of it (rest has no pulse to cross, so rho_C does not apply);
a gesture that starts the speech may reach its stroke by a time-optimal approach."""


Transition = Callable[[GestureRequest | None, GestureRequest], float]
"""``transition(a, b)``: the shortest move [s] from gesture ``a``'s stroke (None: the
rest pose) to gesture ``b``'s stroke within the robot's limits."""


@dataclass(frozen=True)
class _Variant:
    """One way to play a segment's gesture: the request or its fallback, with its bounds."""

    request: GestureRequest
    phi: float
    upper: float
    lower: float
    peak0: float          # aligned peak [s], original timeline
    fallback: bool


@dataclass(frozen=True)
class _Placed:
    """A kept gesture of the fluent pass."""

    j: int
    variant: _Variant
    peak: float           # final timeline [s]
    duration: float
    delay: float          # its own delay [s]
    offset_before: float  # the cumulative delay before it was placed [s]

    @property
    def fall(self) -> float:
        return (1.0 - self.variant.phi) * self.duration


def _importance(w: WordArrays, g: GestureArrays, gestures: Sequence[GestureRequest]) -> list[tuple[float, float]]:
    """Per gesture: (weight of its emphasized word or phrase, mean weight of its segment).

    The emphasis weight is the largest alpha in ``target_words`` (the segment's largest
    without a target); ties go to the segment's mean weight; compared as tuples.
    """
    out = []
    for j, gr in enumerate(gestures):
        sl = slice(int(g.first[j]), int(g.first[j] + g.n_words[j]))
        seg = w.alpha[sl]
        tw = gr.target_words
        emph = float(w.alpha[int(tw[0]):int(tw[1]) + 1].max()) if tw is not None else float(seg.max())
        out.append((emph, float(seg.mean())))
    return out


def _fit_fluent(prev: _Placed | None, pj: float, v: _Variant, p: SchedulerParams,
                transition: Transition) -> tuple[float, float]:
    """Duration [s] and the delay [s] a variant needs to follow ``prev`` (None: the rest
    pose at t = 0) with its peak at ``pj``.

    After a gesture: the paper's crossover rule with compression first (Eq. 7-8: no
    co-articulation needed); when even the lower bound overlaps beyond rho_C, the
    gesture is compressed to its bound and co-articulated, which needs a peak gap of
    ``T / f`` (``f`` = :attr:`SchedulerParams.coarticulation_fraction`, ``T`` the
    stroke-to-stroke transition). From rest: the preparation must fit after t = 0, or
    the approach ``T_rest`` must take at most :data:`FLUENT_START_SHARE` of it.
    """
    f = p.coarticulation_fraction
    if prev is None:
        dur = min(v.upper, max(v.lower, pj / v.phi)) if v.phi > 0 else v.upper
        need_before = min(v.phi * dur, transition(None, v.request) / FLUENT_START_SHARE)
        return dur, max(0.0, need_before - pj)
    gap = pj - prev.peak
    k = math.sqrt(1.0 - p.rho_C)
    d_fit = fitting_duration(gap, prev.fall, v.phi, k)
    if d_fit >= v.lower:
        return min(v.upper, max(v.lower, d_fit - SAFETY_MARGIN_S)), 0.0
    need_gap = transition(prev.variant.request, v.request) / f
    # co-articulated: the transition takes the overlap, so the gesture keeps its own
    # (uncompressed) duration: compression would only add jerk
    return v.upper, max(0.0, need_gap - gap) + (SAFETY_MARGIN_S if need_gap > gap else 0.0)


def _resolve_fluent(variants: Sequence[Sequence[_Variant]], importance: Sequence[tuple[float, float]],
                    p: SchedulerParams, transition: Transition,
                    speech_s: float = math.inf) -> tuple[list[_Placed], list[DroppedGesture]]:
    """The fluent pass, in time order (``docs/scheduler.md``, "Fluent mode").

    Each gesture takes the first of its variants (the request, then its fallback)
    that fits after the last kept gesture: its stroke may land up to
    ``max_stroke_lag_s`` after its target (the voice goes on), and any time still
    missing becomes a pause, within the budget
    (``max_lead_in_s`` before the first gesture, ``max_pause_s`` elsewhere, and what
    is left of ``max_silence_fraction * speech_s`` [s] in total). When
    none fits, the less important of the two gives way: the new gesture is dropped,
    or the kept one is (its delay undone) and the new one is tried again against the
    gesture before it.
    """
    kept: list[_Placed] = []
    dropped: list[DroppedGesture] = []
    offset = 0.0
    for j, options in enumerate(variants):
        while True:
            prev = kept[-1] if kept else None
            budget = p.max_lead_in_s if prev is None else p.max_pause_s
            budget = max(0.0, min(budget, p.max_silence_fraction * speech_s - offset))
            placed = None
            needs = []
            for v in options:
                pj = v.peak0 + offset
                dur, need = _fit_fluent(prev, pj, v, p, transition)
                pause = max(0.0, need - p.max_stroke_lag_s)     # the stroke lags first, the voice waits last
                needs.append(pause)
                if pause <= budget + 1e-12:
                    placed = _Placed(j, v, pj + need, dur, pause, offset)
                    break
            if placed is not None:
                offset += placed.delay
                kept.append(placed)
                if placed.variant.fallback:
                    req = options[0].request
                    dropped.append(DroppedGesture(
                        req.segment, req.label, "replaced", placed.variant.request.label,
                        f"needed a {1e3 * needs[0]:.0f} ms pause (budget {1e3 * budget:.0f} ms)"))
                break
            req = options[0].request
            why = f"needed a {1e3 * min(needs):.0f} ms pause (budget {1e3 * budget:.0f} ms)"
            if prev is None or importance[j] <= importance[prev.j]:
                preq = None if prev is None else prev.variant.request
                after = "the start" if preq is None else f"{preq.label!r} (segment {preq.segment})"
                dropped.append(DroppedGesture(req.segment, req.label, "dropped", None,
                                              f"{why} after {after}, which is at least as important"))
                break
            kept.pop()
            offset = prev.offset_before
            preq = variants[prev.j][0].request
            # a replaced gesture that now gives way is dropped instead
            dropped = [d for d in dropped if d.segment != preq.segment]
            dropped.append(DroppedGesture(preq.segment, preq.label, "dropped", None,
                                          f"gave way to the more important {req.label!r} (segment {req.segment}), "
                                          f"which {why}"))
    dropped.sort(key=lambda d: d.segment)
    return kept, dropped


def fluent_pass(w: WordArrays, g: GestureArrays, gestures: Sequence[GestureRequest], target: np.ndarray,
                upper: np.ndarray, lower: np.ndarray, peak0: np.ndarray, p: SchedulerParams,
                transition: Transition | None):
    """Run :func:`_resolve_fluent` and return what ``schedule`` needs of the kept gestures:
    ``(requests, arrays, target, lower, duration, peak, delay, replaces, dropped)``."""
    trans: Transition = transition or (lambda a, b: p.min_transition_s)
    variants: list[list[_Variant]] = []
    for j, gr in enumerate(gestures):
        opts = [_Variant(gr, float(g.phi[j]), float(upper[j]), float(lower[j]), float(peak0[j]), False)]
        fb = gr.fallback
        if fb is not None:
            fa = gesture_arrays([replace(fb, segment=gr.segment, fallback=None)], w)
            fu, fl = duration_bounds(fa, p)
            opts.append(_Variant(fb, float(fa.phi[0]), float(fu[0]), float(fl[0]), float(peak0[j]), True))
        variants.append(opts)
    speech = float(w.end.max() - w.start.min()) if len(w.start) else 0.0
    kept, dropped = _resolve_fluent(variants, _importance(w, g, gestures), p, trans, speech)
    idx = np.array([k.j for k in kept], dtype=np.int64)
    reqs = [k.variant.request for k in kept]
    arr = GestureArrays(g.segment[idx], np.array([k.variant.request.nominal_duration_s for k in kept], dtype=float),
                        np.array([k.variant.phi for k in kept], dtype=float),
                        np.array([k.variant.request.topp_min_duration_s for k in kept], dtype=float),
                        g.first[idx], g.n_words[idx])
    reqs = [replace(r, segment=int(gs)) for r, gs in zip(reqs, arr.segment)]
    replaces = [gestures[k.j].label if k.variant.fallback else None for k in kept]
    return (reqs, arr, target[idx], np.array([k.variant.lower for k in kept], dtype=float),
            np.array([k.duration for k in kept], dtype=float), np.array([k.peak for k in kept], dtype=float),
            np.array([k.delay for k in kept], dtype=float), replaces, tuple(dropped))
