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
sequence of :class:`GestureRequest` (segment, nominal duration, stroke phase,
TOPP-RA lower bound, target word span).  The closed forms and their derivations
are in ``docs/scheduler.md``.

Pulse convention (Eq. 4): every pulse has unit height; a gesture of duration
``D`` and stroke phase ``phi`` rises over ``wL = phi*D`` seconds and falls over
``wR = (1-phi)*D`` seconds, as two half-parabolas meeting at the peak.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal, NamedTuple

import numpy as np

from .._errors import InputError
from ..speech.words import Word

# The SIW Gaussian width sigma of Eq. 3 [s] is the SIW module's (see docs/speech.md for
# why 0.1 s): the scheduler and the plotted wave must use one value.
from .siw import DEFAULT_SIGMA_S
from .siw import _raw as _siw_raw
from .timeline import Pause, word_shifts

logger = logging.getLogger(__name__)

__all__ = [
    "ALIGNMENTS",
    "DEFAULT_RHO_C",
    "DEFAULT_RHO_D",
    "DEFAULT_SIGMA_S",
    "MODES",
    "PAPER_MODES",
    "DroppedGesture",
    "GestureRequest",
    "Pause",
    "Plan",
    "ScheduledGesture",
    "ScheduledWord",
    "SchedulerParams",
    "Word",
    "crossover_height",
    "crossover_time",
    "min_peak_gap",
    "overlap_objective",
    "pulse",
    "schedule",
    "segment_siw",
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

FLUENT_START_SHARE = 1.0
"""``fluent``: the share of the first gesture's preparation that the approach from
rest may replace: all of it (rest has no pulse to cross, so rho_C does not apply);
a gesture that starts the speech may reach its stroke by a time-optimal approach."""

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

OVERLAP_COARSE_STEP_S = 5e-3
"""Grid step in [s] of the first pass of the Eq. 6 search (the objective is smooth
on the scale of sigma, so a 5 ms grid brackets the global maximum)."""

OVERLAP_FINE_STEP_S = 5e-5
"""Grid step in [s] of the refinement pass around the best coarse point; a
parabolic vertex on the three best fine points then gives well below 1 ms."""

_ARGMAX_MAX_ITER = 100
_ARGMAX_TOL_S = 1e-8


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
        s = _gauss_sum(t_s, c, a, self.params.sigma_s)
        if normalize and c.size:
            top = max(float(s.max(initial=0.0)), float(_gauss_sum(c, c, a, self.params.sigma_s).max()))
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


# --------------------------------------------------------------------------- closed forms

def min_peak_gap(fall_a_s: Any, rise_b_s: Any, rho_C: float) -> Any:
    """Smallest p_b - p_a in [s] for a valid crossover (Eq. 8 in closed form).

    ``sqrt(1 - rho_C) * (wR_a + wL_b)``; works on floats or arrays.
    """
    return math.sqrt(1.0 - rho_C) * (fall_a_s + rise_b_s)


def crossover_time(peak_a_s: float, fall_a_s: float, peak_b_s: float, rise_b_s: float) -> float:
    """Time in [s] where the falling half of pulse a meets the rising half of pulse b.

    ``(p_a*wL_b + p_b*wR_a) / (wR_a + wL_b)``, a convex combination of the peaks.
    """
    return (peak_a_s * rise_b_s + peak_b_s * fall_a_s) / (fall_a_s + rise_b_s)


def crossover_height(peak_a_s: float, fall_a_s: float, peak_b_s: float, rise_b_s: float) -> float:
    """Height of both pulses at :func:`crossover_time` (unit-height pulses).

    ``1 - ((p_b - p_a)/(wR_a + wL_b))**2``; ``<= 0`` when the pulses do not overlap
    (the crossover is then trivially valid) and ``inf`` when ``p_b < p_a`` (no
    crossover between the peaks exists: invalid for any rho_C).
    """
    gap = peak_b_s - peak_a_s
    if gap < 0:
        return math.inf
    return 1.0 - (gap / (fall_a_s + rise_b_s)) ** 2


def pulse(t_s: np.ndarray, peak_s: float, duration_s: float, stroke_phase: float = 0.5) -> np.ndarray:
    """Unit-height asymmetric pulse P(t) (Eq. 4) at times ``t_s`` (any shape); 0 outside."""
    t_s = np.asarray(t_s, dtype=float)
    wl, wr = stroke_phase * duration_s, (1.0 - stroke_phase) * duration_s
    u = t_s - peak_s
    w = np.where(u < 0, wl, wr)
    return np.clip(1.0 - (u / w) ** 2, 0.0, None)


def _gauss_sum(t_s: np.ndarray, centres_s: np.ndarray, alphas: np.ndarray, sigma_s: float) -> np.ndarray:
    """sum_k alpha_k exp(-(t - c_k)^2 / 2 sigma^2), shape of ``t_s``.

    The SIW module's blocked sum (kernels truncated at ``siw.KERNEL_SUPPORT_SIGMAS``):
    memory O(len(t) + n_words), whatever the dialogue's length."""
    c = np.asarray(centres_s, dtype=float)
    order = np.argsort(c, kind="stable")
    return _siw_raw(np.asarray(t_s, dtype=float), c[order], np.asarray(alphas, dtype=float)[order], float(sigma_s))


def segment_siw(t_s: np.ndarray, words: Sequence[Word], segment: int, sigma_s: float = DEFAULT_SIGMA_S) -> np.ndarray:
    """The segment's own (unnormalized) SIW contribution s_j(t) at ``t_s``."""
    ws = [w for w in words if w.segment == segment]
    return _gauss_sum(t_s, np.array([w.centre_s for w in ws]), np.array([w.alpha for w in ws]), sigma_s)


def _half_parabola_gauss(a: np.ndarray, b: np.ndarray, d: np.ndarray, w: np.ndarray, sigma: float) -> np.ndarray:
    """int_a^b (1 - (u - d)^2 / w^2) exp(-u^2 / 2 sigma^2) du, elementwise.

    Uses the truncated Gaussian moments M0, M1, M2 (u measured from the word centre).
    """
    from scipy.special import erf

    s2 = sigma * sigma
    ea = np.exp(-0.5 * a * a / s2)
    eb = np.exp(-0.5 * b * b / s2)
    m0 = sigma * math.sqrt(math.pi / 2.0) * (erf(b / (sigma * math.sqrt(2.0))) - erf(a / (sigma * math.sqrt(2.0))))
    m1 = s2 * (ea - eb)
    m2 = s2 * m0 + s2 * (a * ea - b * eb)
    iw2 = 1.0 / (w * w)
    return (1.0 - d * d * iw2) * m0 + 2.0 * d * iw2 * m1 - iw2 * m2


def overlap_objective(peak_s: np.ndarray, duration_s: float, stroke_phase: float,
                      centres_s: np.ndarray, alphas: np.ndarray, sigma_s: float) -> np.ndarray:
    """Eq. 6 objective int P(t) s_j(t) dt in closed form, for candidate peaks.

    Args:
        peak_s: candidate peak times in [s], shape (G,).
        duration_s: pulse duration D in [s].
        stroke_phase: phi in (0, 1).
        centres_s: word centres t_c of the segment in [s], shape (m,).
        alphas: their weights, shape (m,).
        sigma_s: SIW sigma in [s].

    Returns:
        The objective, shape (G,).
    """
    p = np.asarray(peak_s, dtype=float).reshape(-1, 1)
    c = np.asarray(centres_s, dtype=float).reshape(1, -1)
    wl, wr = stroke_phase * duration_s, (1.0 - stroke_phase) * duration_s
    d = p - c
    left = _half_parabola_gauss(d - wl, d, d, np.full_like(d, wl), sigma_s)
    right = _half_parabola_gauss(d, d + wr, d, np.full_like(d, wr), sigma_s)
    return (left + right) @ np.asarray(alphas, dtype=float)


def _overlap_peak(duration_s: float, stroke_phase: float, centres_s: np.ndarray, alphas: np.ndarray,
                  sigma_s: float) -> float:
    """Argmax over the peak of :func:`overlap_objective` (Eq. 6), to well below 1 ms."""
    lo = float(centres_s.min()) - duration_s
    hi = float(centres_s.max()) + duration_s
    grid = np.arange(lo, hi + OVERLAP_COARSE_STEP_S, OVERLAP_COARSE_STEP_S)
    f = overlap_objective(grid, duration_s, stroke_phase, centres_s, alphas, sigma_s)
    best = float(grid[int(np.argmax(f))])
    fine = best + np.arange(-OVERLAP_COARSE_STEP_S, OVERLAP_COARSE_STEP_S + OVERLAP_FINE_STEP_S / 2,
                            OVERLAP_FINE_STEP_S)
    ff = overlap_objective(fine, duration_s, stroke_phase, centres_s, alphas, sigma_s)
    i = int(np.argmax(ff))
    if 0 < i < len(fine) - 1:
        y0, y1, y2 = ff[i - 1], ff[i], ff[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            return float(fine[i] + 0.5 * OVERLAP_FINE_STEP_S * (y0 - y2) / den)
    return float(fine[i])


def _siw_argmax(centres: np.ndarray, alphas: np.ndarray, sigma: float) -> np.ndarray:
    """Global maximizer of each row's Gaussian sum, vectorized over rows.

    Args:
        centres: word centres in [s], shape (n, m) (padding repeats a real centre).
        alphas: weights, shape (n, m) (0 for padding).
        sigma: Gaussian width in [s].

    Returns:
        shape (n,). Runs a safeguarded Newton / mean-shift ascent from every
        centre at once (in 1-D an equal-width Gaussian mixture has at most m
        modes and every mode is reached from some centre) and keeps the best.
    """
    x = centres.copy()                                  # (n, m) starting points
    s2 = sigma * sigma
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_ARGMAX_MAX_ITER):
            dd = centres[:, None, :] - x[:, :, None]    # (n, m_start, m_word)
            e = alphas[:, None, :] * np.exp(-0.5 * dd * dd / s2)
            g0 = e.sum(-1)
            g1 = (e * dd).sum(-1)
            g2 = (e * (dd * dd - s2)).sum(-1)
            shift = np.where(g0 > 0, g1 / g0, 0.0)      # mean-shift: monotone ascent
            newton = np.where(g2 < 0, -s2 * g1 / g2, np.inf)
            step = np.where(np.abs(newton) <= 0.5 * sigma, newton, shift)
            x = x + step
            if float(np.abs(step).max(initial=0.0)) < _ARGMAX_TOL_S:
                break
    dd = centres[:, None, :] - x[:, :, None]
    val = (alphas[:, None, :] * np.exp(-0.5 * dd * dd / s2)).sum(-1)
    return x[np.arange(x.shape[0]), np.argmax(val, axis=1)]


# --------------------------------------------------------------------------- inputs as arrays

_SRC = "scheduler input"


class _Words(NamedTuple):
    """The words as arrays in the original timeline, each of shape (n_words,)."""

    start: np.ndarray      # start times [s]
    end: np.ndarray        # end times [s]
    alpha: np.ndarray      # importance weights
    segment: np.ndarray    # segment indices, int64, non-decreasing
    stress: np.ndarray     # stressed-syllable times [s] (the centre where unknown)
    centre: np.ndarray     # centres t_c [s]


class _Gestures(NamedTuple):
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
        raise InputError(_SRC, f"{what}[{i}].{attr}", f"expected a number, got {items[i]}") from None


def _is_number(value: Any, dtype: type) -> bool:
    try:
        np.fromiter((value,), dtype, 1)
    except (TypeError, ValueError):
        return False
    return True


def _word_arrays(words: Sequence[Word]) -> _Words:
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
            raise InputError(_SRC, f"words[{i}].{fld}", what.format(w=words[i]))

    bad(~(np.isfinite(start) & np.isfinite(end) & np.isfinite(stress) & np.isfinite(alpha)), "start_s",
        "expected finite times and weight, got {w}")
    bad(end < start, "end_s", "end before start: {w}")
    bad((stress < start) | (stress > end), "stress_s", "stress time outside [start_s, end_s]: {w}")
    bad(alpha < 0, "alpha", "expected a weight >= 0, got {w}")
    bad(seg < 0, "segment", "expected a segment index >= 0, got {w}")
    if n > 1:
        bad(np.r_[False, np.diff(start) < 0], "start_s", "words must be in time order; got {w} after an earlier start")
        bad(np.r_[False, np.diff(seg) < 0], "segment", "segment indices must not decrease along the words; got {w}")
    return _Words(start, end, alpha, seg, stress, 0.5 * (start + end))


def _gesture_arrays(gestures: Sequence[GestureRequest], w: _Words) -> _Gestures:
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
            raise InputError(_SRC, f"gestures[{i}].{fld}", what.format(g=gestures[i]))

    gbad(~(np.isfinite(d0) & (d0 > 0)), "nominal_duration_s", "expected a positive duration, got {g}")
    gbad(~((phi > 0) & (phi < 1)), "stroke_phase", "expected a phase in (0, 1), got {g}")
    gbad(~(np.isfinite(dtopp) & (dtopp >= 0)), "topp_min_duration_s", "expected a duration >= 0, got {g}")
    if n_g > 1:
        gbad(np.r_[False, np.diff(gseg) <= 0], "segment",
             "expected at most one gesture per segment, in increasing segment order; got {g}")
    first = np.searchsorted(w.segment, gseg, side="left")
    count = np.searchsorted(w.segment, gseg, side="right") - first
    gbad(count == 0, "segment", "the gesture's segment has no words: {g}")
    return _Gestures(gseg, d0, phi, dtopp, first, count)


# --------------------------------------------------------------------------- scheduler steps

def _targets(gestures: Sequence[GestureRequest], w: _Words, g: _Gestures, sigma_s: float) -> np.ndarray:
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
            raise InputError(_SRC, f"gestures[{j}].target_words",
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
        tmax = _siw_argmax(w.centre[wi], a_pad, sigma_s)
        flat = a_pad.sum(1) <= 0                          # all weights zero: no maximum exists
        mid = 0.5 * (w.start[first] + w.end[first + count - 1])
        target[idx] = np.where(flat, mid, tmax)
    for j, gr in enumerate(gestures):
        if gr.target_s is not None:
            ts = float(gr.target_s)
            lo, hi = float(w.start[g.first[j]]), float(w.end[g.first[j] + g.n_words[j] - 1])
            if not (math.isfinite(ts) and lo <= ts <= hi):
                raise InputError(_SRC, f"gestures[{j}].target_s",
                                 f"expected a time inside segment {gr.segment} ([{lo:.3f}, {hi:.3f}] s), got {ts!r}")
            target[j] = ts
    return target


def _bounds(g: _Gestures, p: SchedulerParams) -> tuple[np.ndarray, np.ndarray]:
    """Duration bounds ``(upper, lower)`` [s] of every gesture (Eq. 7), shape (n_gestures,) each.

    U_j = max(D0_j, D_TOPP,j) (a clip faster than TOPP-RA allows is slowed) and
    L_j = max(rho_D * D0_j, D_TOPP,j); ``no_dmp`` plays raw keyframes: U_j = L_j = D0_j.
    """
    if p.mode == "no_dmp":
        return g.d0.copy(), g.d0.copy()
    return np.maximum(g.d0, g.dtopp), np.maximum(p.rho_D * g.d0, g.dtopp)


def _aligned_peaks(w: _Words, g: _Gestures, target: np.ndarray, upper: np.ndarray,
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
            peak0[j] = _overlap_peak(float(upper[j]), float(g.phi[j]), w.centre[sl], w.alpha[sl], p.sigma_s)
    return peak0


def _fitting_duration(gap_s: float, prev_fall_s: float, phi: float, k: float) -> float:
    """The largest D [s] with ``k * (wR_prev + phi * D) <= gap`` (Eq. 8 in closed form,
    ``k = sqrt(1 - rho_C)``); +-inf for k = 0 (rho_C = 1: any non-negative gap)."""
    if k > 0.0:
        return (gap_s / k - prev_fall_s) / phi
    return math.inf if gap_s >= 0.0 else -math.inf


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
            d_fit = _fitting_duration(gap, prev_fall, ph[j], k)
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


# --------------------------------------------------------------------------- fluent mode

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


def _importance(w: _Words, g: _Gestures, gestures: Sequence[GestureRequest]) -> list[tuple[float, float]]:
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
    d_fit = _fitting_duration(gap, prev.fall, v.phi, k)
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


def _fluent(w: _Words, g: _Gestures, gestures: Sequence[GestureRequest], target: np.ndarray, upper: np.ndarray,
            lower: np.ndarray, peak0: np.ndarray, p: SchedulerParams, transition: Transition | None):
    """Run :func:`_resolve_fluent` and return what ``schedule`` needs of the kept gestures:
    ``(requests, arrays, target, lower, duration, peak, delay, replaces, dropped)``."""
    trans: Transition = transition or (lambda a, b: p.min_transition_s)
    variants: list[list[_Variant]] = []
    for j, gr in enumerate(gestures):
        opts = [_Variant(gr, float(g.phi[j]), float(upper[j]), float(lower[j]), float(peak0[j]), False)]
        fb = gr.fallback
        if fb is not None:
            fa = _gesture_arrays([replace(fb, segment=gr.segment, fallback=None)], w)
            fu, fl = _bounds(fa, p)
            opts.append(_Variant(fb, float(fa.phi[0]), float(fu[0]), float(fl[0]), float(peak0[j]), True))
        variants.append(opts)
    speech = float(w.end.max() - w.start.min()) if len(w.start) else 0.0
    kept, dropped = _resolve_fluent(variants, _importance(w, g, gestures), p, trans, speech)
    idx = np.array([k.j for k in kept], dtype=np.int64)
    reqs = [k.variant.request for k in kept]
    arr = _Gestures(g.segment[idx], np.array([k.variant.request.nominal_duration_s for k in kept], dtype=float),
                    np.array([k.variant.phi for k in kept], dtype=float),
                    np.array([k.variant.request.topp_min_duration_s for k in kept], dtype=float),
                    g.first[idx], g.n_words[idx])
    reqs = [replace(r, segment=int(gs)) for r, gs in zip(reqs, arr.segment)]
    replaces = [gestures[k.j].label if k.variant.fallback else None for k in kept]
    return (reqs, arr, target[idx], np.array([k.variant.lower for k in kept], dtype=float),
            np.array([k.duration for k in kept], dtype=float), np.array([k.peak for k in kept], dtype=float),
            np.array([k.delay for k in kept], dtype=float), replaces, tuple(dropped))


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
    w = _word_arrays(words)
    g = _gesture_arrays(gestures, w)
    target = _targets(gestures, w, g, p.sigma_s)
    upper, lower = _bounds(g, p)
    peak0 = _aligned_peaks(w, g, target, upper, p)
    replaces: list[str | None] = [None] * len(gestures)
    dropped: tuple[DroppedGesture, ...] = ()
    if p.mode == "fluent":
        gestures, g, target, lower, dur, peak, delay, replaces, dropped = _fluent(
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
