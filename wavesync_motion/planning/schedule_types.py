"""The scheduler's vocabulary: what it is asked (:class:`GestureRequest`), how
(:class:`SchedulerParams`, the modes and alignments, their defaults) and what it answers
(:class:`Plan` of :class:`ScheduledGesture` and :class:`ScheduledWord`, with the
``fluent`` pass's :class:`DroppedGesture`).

Times are in [s]: a request's in the original (undelayed) speech timeline, a plan's in
the final one, every pause inserted before them applied. The scheduler itself
(Eq. 4, 6-10) is :func:`~.wavefront.schedule`; the ``fluent`` resolution is
:mod:`.fluent`; the closed forms both use are :mod:`.pulses`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .._errors import InputError
from .pulses import crossover_height, gauss_sum

# The SIW Gaussian width sigma of Eq. 3 [s] is the SIW module's (see docs/speech.md for
# why 0.1 s): the scheduler and the plotted wave must use one value.
from .siw import DEFAULT_SIGMA_S
from .timeline import Pause

__all__ = [
    "ALIGNMENTS",
    "DEFAULT_MAX_LEAD_IN_S",
    "DEFAULT_MAX_PAUSE_S",
    "DEFAULT_MAX_SILENCE_FRACTION",
    "DEFAULT_MAX_STROKE_LAG_S",
    "DEFAULT_MIN_TRANSITION_S",
    "DEFAULT_RHO_C",
    "DEFAULT_RHO_D",
    "DEFAULT_SIGMA_S",
    "MODES",
    "PAPER_MODES",
    "SAFETY_MARGIN_S",
    "DroppedGesture",
    "GestureRequest",
    "Plan",
    "ScheduledGesture",
    "ScheduledWord",
    "SchedulerParams",
]

DEFAULT_RHO_D = 2.0 / 3.0
"""Maximum compression ratio rho_D of Eq. 7: D_j >= rho_D * D0_j (paper: 2/3)."""

DEFAULT_RHO_C = 2.0 / 3.0
"""Maximum crossover level rho_C of Eq. 8 (paper: 2/3)."""

Alignment = Literal["stroke", "overlap"]
"""The type of :attr:`SchedulerParams.alignment` (one of :data:`ALIGNMENTS`)."""

Mode = Literal["fluent", "full", "no_siw", "no_dmp", "no_wavefront"]
"""The type of :attr:`SchedulerParams.mode` (one of :data:`MODES`)."""

ALIGNMENTS: tuple[Alignment, ...] = ("stroke", "overlap")
"""Peak-alignment modes: ``stroke`` (default) and ``overlap`` (Eq. 6 literally)."""

MODES: tuple[Mode, ...] = ("fluent", "full", "no_siw", "no_dmp", "no_wavefront")
"""``fluent`` (speech first: co-articulation and a pause budget, the default), ``full``
WaveSync as the paper has it, and the paper's three ablations (Section 3.1)."""

PAPER_MODES: tuple[Mode, ...] = ("full", "no_siw", "no_dmp", "no_wavefront")
"""The paper's modes (Eq. 7-10 as written)."""

DEFAULT_MAX_PAUSE_S = 0.15
"""``fluent``: most silence [s] inserted at one segment boundary. A pause under about
0.15-0.2 s is heard as part of the rhythm, not as a stop; 0.1 s keeps the total
within 3 % of the audio even with a pause every 3 s."""

DEFAULT_MAX_LEAD_IN_S = 0.15
"""``fluent``: most silence [s] before the first word, so the hands can start moving."""

DEFAULT_MAX_SILENCE_FRACTION = 0.025
"""``fluent``: most silence in total, as a fraction of the speech (first word start to
last word end), lead-in included: 2.5 %, so that with the audio's own edges the
inserted silence stays under 3 % of any output, however short."""

DEFAULT_MAX_STROKE_LAG_S = 0.06
"""``fluent``: how late [s] a stroke may land after its target before the voice waits
for it. Within 60 ms a stroke is still heard on its syllable (the sync target's p90
is 80 ms); it lets sentence-initial gestures be prepared without a lead-in."""

DEFAULT_MIN_TRANSITION_S = 0.3
"""``fluent``: the stroke-to-stroke transition time [s] assumed when ``schedule`` gets
no ``transition`` function (a quick minimum-jerk move)."""

SAFETY_MARGIN_S = 1e-9
"""Added to every delay (and taken off every compression when it does not cross
the lower bound) in [s], so that rounding never leaves a crossover a few ulps
above rho_C.  Far below any control period; irrelevant to the 1 ms minimality."""


# --------------------------------------------------------------------------- inputs

@dataclass(frozen=True)
class GestureRequest:
    """One gesture to schedule; at most one per segment, in segment order.

    Args:
        segment: index of the segment the gesture accompanies.
        nominal_duration_s: nominal duration D0 in [s] of the styled clip (> 0).
        stroke_phase: phase phi in (0, 1) of the stroke peak within the clip;
            0.5 is the paper's symmetric parabola.
        topp_min_duration_s: D_TOPP in [s], the TOPP-RA minimum traversal time of
            the styled clip under the robot's limits (0 if unknown).
        target_words: inclusive global word indices ``(first, last)`` of the
            emphasized word or phrase, inside the gesture's segment; ``None``
            targets the maximum of the segment's own SIW contribution s_j.
        label: the gesture's label (only carried through).
        target_s: an explicit target time [s] (original timeline), e.g. the
            emphasized word's acoustic prominence; overrides ``target_words``'
            stress time (the words still name the affiliate).
        stroke_pose: the configuration at the stroke [rad] (``fluent``: passed to
            the ``transition`` function), or None.
        fallback: ``fluent``: a cheaper gesture (e.g. a beat) for the same segment,
            tried before this one is dropped; its own ``fallback`` is ignored.
    """

    segment: int
    nominal_duration_s: float
    stroke_phase: float = 0.5
    topp_min_duration_s: float = 0.0
    target_words: tuple[int, int] | None = None
    label: str = ""
    target_s: float | None = None
    stroke_pose: Any = None
    fallback: GestureRequest | None = None


@dataclass(frozen=True)
class SchedulerParams:
    """Scheduler parameters (validated on construction).

    Args:
        rho_D: maximum compression ratio in (0, 1] (Eq. 7).
        rho_C: maximum crossover level in (0, 1] (Eq. 8); strictly increasing
            peaks need rho_C < 1.
        sigma_s: SIW Gaussian width sigma in [s] (Eq. 3), > 0.
        alignment: ``"stroke"`` puts the stroke peak on the target;
            ``"overlap"`` maximizes the integral of P_j * s_j (Eq. 6).
        stroke_lead_s: in ``stroke`` alignment, how much earlier in [s] than the
            target the stroke peak is placed (0 = on the target; negative lags).
        mode: ``"full"``, or an ablation ``"no_siw"``, ``"no_dmp"``,
            ``"no_wavefront"``, or ``"fluent"`` (see ``docs/scheduler.md``).
        max_pause_s: ``fluent``: most silence [s] inserted at one boundary.
        max_lead_in_s: ``fluent``: most silence [s] before the first word.
        max_silence_fraction: ``fluent``: most silence in total, as a fraction of the
            speech's duration.
        max_stroke_lag_s: ``fluent``: how late a stroke may land after its target
            before a pause is inserted for it.
        min_transition_s: ``fluent``: transition time [s] used without a
            ``transition`` function.
    """

    rho_D: float = DEFAULT_RHO_D
    rho_C: float = DEFAULT_RHO_C
    sigma_s: float = DEFAULT_SIGMA_S
    alignment: Alignment = "stroke"
    stroke_lead_s: float = 0.0
    mode: Mode = "full"
    max_pause_s: float = DEFAULT_MAX_PAUSE_S
    max_lead_in_s: float = DEFAULT_MAX_LEAD_IN_S
    max_silence_fraction: float = DEFAULT_MAX_SILENCE_FRACTION
    max_stroke_lag_s: float = DEFAULT_MAX_STROKE_LAG_S
    min_transition_s: float = DEFAULT_MIN_TRANSITION_S

    def __post_init__(self) -> None:
        src = "scheduler parameters"
        for name in ("rho_D", "rho_C"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise InputError(src, name, f"expected a number in (0, 1], got {v!r}")
        if not (isinstance(self.sigma_s, (int, float)) and math.isfinite(self.sigma_s) and self.sigma_s > 0):
            raise InputError(src, "sigma_s", f"expected a positive number of seconds, got {self.sigma_s!r}")
        if not (isinstance(self.stroke_lead_s, (int, float)) and math.isfinite(self.stroke_lead_s)):
            raise InputError(src, "stroke_lead_s", f"expected a finite number of seconds, got {self.stroke_lead_s!r}")
        if self.alignment not in ALIGNMENTS:
            raise InputError(src, "alignment", f"expected one of {ALIGNMENTS}, got {self.alignment!r}")
        if self.mode not in MODES:
            raise InputError(src, "mode", f"expected one of {MODES}, got {self.mode!r}")
        for name in ("max_pause_s", "max_lead_in_s", "max_silence_fraction", "max_stroke_lag_s",
                     "min_transition_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(src, name, f"expected a number of seconds >= 0, got {v!r}")

    @property
    def coarticulation_fraction(self) -> float:
        """``fluent``: the largest share of a stroke-to-stroke gap a transition may take,
        ``(1 - k) / k`` with ``k = sqrt(1 - rho_C)`` (inf for rho_C = 1).

        Two co-articulated gestures share the transition: each one's pulse reaches
        over it, so their crossover height is ``1 - (gap / (gap + T))^2``, and
        ``<= rho_C`` holds exactly when ``T <= (1 - k) / k * gap``.
        """
        k = math.sqrt(1.0 - self.rho_C)
        return math.inf if k == 0.0 else (1.0 - k) / k


# --------------------------------------------------------------------------- outputs

@dataclass(frozen=True)
class ScheduledGesture:
    """One scheduled gesture; every time is in [s] in the final (delayed) timeline.

    ``lower_bound_s`` is L_j = max(rho_D*D0_j, D_TOPP,j) (D0_j in ``no_dmp``);
    ``tau = duration_s / nominal_duration_s``; ``delay_s`` is this gesture's own
    delay Delta_j (the pause inserted before its segment), not the cumulative one.
    The gesture plays from ``crossover_in_s`` to ``crossover_out_s``. ``replaces``
    (``fluent``) names the requested gesture a fallback stands in for, else None.
    """

    index: int
    segment: int
    label: str
    target_s: float
    peak_s: float
    start_s: float
    end_s: float
    stroke_phase: float
    nominal_duration_s: float
    duration_s: float
    lower_bound_s: float
    topp_min_duration_s: float
    tau: float
    crossover_in_s: float
    crossover_out_s: float
    delay_s: float
    replaces: str | None = None

    @property
    def rise_s(self) -> float:
        """Half-width wL = phi * D in [s] of the ascending half-parabola."""
        return self.stroke_phase * self.duration_s

    @property
    def fall_s(self) -> float:
        """Half-width wR = (1 - phi) * D in [s] of the descending half-parabola."""
        return (1.0 - self.stroke_phase) * self.duration_s


@dataclass(frozen=True)
class ScheduledWord:
    """A word in the final timeline (shifted by every pause inserted before it)."""

    index: int
    segment: int
    start_s: float
    end_s: float
    stress_s: float
    alpha: float

    @property
    def centre_s(self) -> float:
        """Temporal centre t_c in [s]."""
        return 0.5 * (self.start_s + self.end_s)


@dataclass(frozen=True)
class DroppedGesture:
    """A requested gesture the ``fluent`` scheduler did not play as requested.

    Attributes:
        segment: its segment.
        label: the requested gesture.
        action: ``"dropped"`` or ``"replaced"`` (by ``replacement``).
        replacement: the fallback played instead, or None.
        reason: why, in words (the pause it would have needed, the gesture it gave way to).
    """

    segment: int
    label: str
    action: Literal["dropped", "replaced"]
    replacement: str | None
    reason: str

    def to_json(self) -> dict[str, Any]:
        """The ``schedule.json`` entry."""
        return {"segment": self.segment, "label": self.label, "action": self.action,
                "replacement": self.replacement, "reason": self.reason}


@dataclass(frozen=True)
class Plan:
    """The schedule: gestures and words in the final timeline, the pauses, and (``fluent``)
    the requested gestures that were dropped or replaced."""

    gestures: tuple[ScheduledGesture, ...]
    words: tuple[ScheduledWord, ...]
    pauses: tuple[Pause, ...]
    total_delay_s: float
    params: SchedulerParams = field(default_factory=SchedulerParams)
    dropped: tuple[DroppedGesture, ...] = ()

    def peak_gaps_s(self) -> np.ndarray:
        """p_{j+1} - p_j in [s], shape (n_gestures - 1,)."""
        p = np.array([g.peak_s for g in self.gestures], dtype=float)
        return np.diff(p)

    def crossover_heights(self) -> np.ndarray:
        """Height of P_{j+1} at its crossover with P_j, shape (n_gestures - 1,).

        Non-overlapping pulses give a height <= 0; inverted peaks give ``inf``.
        """
        g = self.gestures
        return np.array([crossover_height(a.peak_s, a.fall_s, b.peak_s, b.rise_s)
                         for a, b in zip(g[:-1], g[1:])], dtype=float)

    def siw(self, t_s: np.ndarray, normalize: bool = True) -> np.ndarray:
        """Full SIW s(t) (Eq. 3) of the shifted words at times ``t_s`` (shape (T,)).

        With ``normalize``, divided by its maximum over ``t_s`` and the word
        centres (the paper's normalization to [0, 1]).
        """
        t_s = np.asarray(t_s, dtype=float)
        c = np.array([w.centre_s for w in self.words], dtype=float)
        a = np.array([w.alpha for w in self.words], dtype=float)
        s = gauss_sum(t_s, c, a, self.params.sigma_s)
        if normalize and c.size:
            top = max(float(s.max(initial=0.0)), float(gauss_sum(c, c, a, self.params.sigma_s).max()))
            if top > 0:
                s = s / top
        return s

    def to_json(self, robot: str = "", emphasized_words: Sequence[str | None] | None = None) -> dict[str, Any]:
        """The plan as a JSON-ready dict in the ``schedule.json`` schema.

        Args:
            robot: robot name to record.
            emphasized_words: per gesture, the emphasized word or phrase (or None).
        """
        if emphasized_words is not None and len(emphasized_words) != len(self.gestures):
            raise InputError("to_json", "emphasized_words",
                             f"expected {len(self.gestures)} entries, got {len(emphasized_words)}")
        p = self.params
        out = []
        for g in self.gestures:
            out.append({
                "index": g.index, "segment": g.segment, "label": g.label,
                "emphasized_word": None if emphasized_words is None else emphasized_words[g.index],
                "target_s": g.target_s, "peak_s": g.peak_s, "start_s": g.start_s, "end_s": g.end_s,
                "stroke_phase": g.stroke_phase, "nominal_duration_s": g.nominal_duration_s,
                "duration_s": g.duration_s, "lower_bound_s": g.lower_bound_s,
                "topp_min_duration_s": g.topp_min_duration_s, "tau": g.tau,
                "crossover_in_s": g.crossover_in_s, "crossover_out_s": g.crossover_out_s,
                "delay_s": g.delay_s,
            })
            if g.replaces is not None:
                out[-1]["replaces"] = g.replaces
        doc = {
            "robot": robot, "mode": p.mode, "alignment": p.alignment,
            "rho_D": p.rho_D, "rho_C": p.rho_C, "sigma_s": p.sigma_s,
            "total_delay_s": self.total_delay_s, "gestures": out,
        }
        if p.mode == "fluent":
            doc.update({"max_pause_s": p.max_pause_s, "max_lead_in_s": p.max_lead_in_s,
                        "max_silence_fraction": p.max_silence_fraction, "max_stroke_lag_s": p.max_stroke_lag_s,
                        "dropped": [d.to_json() for d in self.dropped]})
        return doc
