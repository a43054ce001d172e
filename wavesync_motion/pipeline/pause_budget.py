"""``fluent``'s pause budget after composition: which played gestures break it, and how
they give way (replaced by their fallback beat, else dropped).

The scheduler plans within the budget (the lead-in, each boundary's pause, the total
silence as a share of the speech, the co-articulation rule) with estimated
transitions; the composer's exact blends may need more. :func:`over_budget` names the
gestures that then break it, with why; :func:`give_way` replaces or drops them for
the next round of :func:`~.plan.plan_dialogue`'s schedule-and-compose loop.
"""
from __future__ import annotations

import numpy as np

from ..planning.composition.composer import Composition
from ..planning.composition.params import ComposeParams
from ..planning.wavefront import DroppedGesture, GestureRequest, SchedulerParams
from .dialogue_audit import crossover_violations

__all__ = ["give_way", "over_budget"]


def over_budget(comp: Composition, params: SchedulerParams, cp: ComposeParams) -> list[tuple[int, str]]:
    """The played gestures (plan indices) that, after composition, break the budget or
    the co-articulation rule, each with why; empty when all is within it.

    Local breaks first, all of them at once (each is a property of one boundary): the
    lead-in, each boundary's own pause, each co-articulated hand-over; when only the
    total is over, the gesture with the largest pause. The composer rounds its delays
    up to whole audio samples: one sample of slack each."""
    tol = 1.0 / cp.audio_rate_hz if cp.audio_rate_hz else 1e-9
    played = [j for j, w in enumerate(comp.windows) if w is not None]

    def why(pause: float, budget: float) -> str:
        return f"its transition needed a {1e3 * pause:.0f} ms pause after composition (budget {1e3 * budget:.0f} ms)"

    local: dict[int, str] = {}
    if played and comp.lead_in_s > params.max_lead_in_s + tol:
        local[played[0]] = why(comp.lead_in_s, params.max_lead_in_s)
    for j, g in enumerate(comp.plan.gestures):
        if g.delay_s > params.max_pause_s + tol:
            local.setdefault(j, why(g.delay_s, params.max_pause_s))
    for j in crossover_violations(comp):
        local.setdefault(j, "its co-articulated transition took more of the stroke-to-stroke gap than rho_C allows")
    if local:
        return sorted(local.items())
    words = comp.plan.words
    speech = (words[-1].end_s - words[0].start_s - comp.plan.total_delay_s) if words else 0.0
    total = comp.plan.total_delay_s
    if played and total > params.max_silence_fraction * speech + tol * (1 + len(played)):
        own = [(comp.lead_in_s if j == played[0] else 0.0) + comp.plan.gestures[j].delay_s for j in played]
        k = int(np.argmax(own))
        return [(played[k], f"the total silence ({1e3 * total:.0f} ms) exceeded "
                            f"{100 * params.max_silence_fraction:.1f} % of the speech; "
                            f"its pause was the largest ({1e3 * own[k]:.0f} ms)")]
    return []


def give_way(requests: list[GestureRequest], over: tuple[int, str], comp: Composition
             ) -> tuple[list[GestureRequest], DroppedGesture]:
    """The requests with the over-budget gesture replaced by its fallback (if it is not
    already played as one) or dropped, and the record of it."""
    j, why = over
    g = comp.plan.gestures[j]
    out = []
    note = None
    for r in requests:
        if r.segment != g.segment:
            out.append(r)
        elif g.replaces is None and r.fallback is not None:
            out.append(r.fallback)        # the same segment, targets and words; no fallback of its own
            note = DroppedGesture(g.segment, r.label, "replaced", r.fallback.label, why)
        else:
            note = DroppedGesture(g.segment, g.replaces or r.label, "dropped", None, why)
    assert note is not None
    return out, note
