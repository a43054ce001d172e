"""Emotion -> motion style (amplitude, tempo, anticipation, spatial offset, perturbation).

The paper (Sec. 2.2) modulates each gesture's DMP with emotion-dependent
parameters before scheduling. Each emotion here has a documented *range* per
parameter (:data:`EMOTION_RANGES`, table in ``docs/dmp.md``); a seeded draw picks
one value inside each range, so repeated gestures vary a little and the same seed
always gives the same style and the same weight noise.

Parameters and units:

* ``amplitude``: gain on the DMP forcing term (dimensionless; 1 = as demonstrated).
* ``tempo``: speed factor (dimensionless, > 0); the styled nominal duration is
  ``clip duration / tempo``, i.e. the DMP time scale is ``tau = 1 / tempo`` before
  the scheduler compresses it further.
* ``anticipation``: counter-movement before the stroke, as a fraction of the
  displacement leading into it (dimensionless, see :class:`~.modulation.Modulation`).
* ``offset``: spatial offset in [rad] along the robot's unit posture direction
  (positive = the profile's open/raised direction, negative = closed/lowered).
* ``perturbation``: relative standard deviation of the Gaussian weight noise
  (dimensionless, see :meth:`~.dmp.DMP.weight_noise`).
"""
from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np

from .._errors import InfeasibleGesture, InputError
from .dmp import DMP, max_amplitude
from .modulation import Modulation

__all__ = [
    "EMOTION_ALIASES",
    "EMOTION_RANGES",
    "NEUTRAL",
    "Style",
    "StyleRanges",
    "cap_style_to_limits",
    "known_emotions",
    "resolve_emotion",
    "style_for_emotion",
]

logger = logging.getLogger(__name__)

#: Emotion used for unknown or missing emotions.
NEUTRAL = "neutral"

_FIELDS = ("amplitude", "tempo", "anticipation", "offset", "perturbation")


@dataclass(frozen=True)
class StyleRanges:
    """Closed ranges ``(low, high)`` of every style parameter for one emotion.

    Units as in the module docstring: amplitude, tempo, anticipation and
    perturbation are dimensionless, offset is in [rad].
    """

    amplitude: tuple[float, float]
    tempo: tuple[float, float]
    anticipation: tuple[float, float]
    offset: tuple[float, float]
    perturbation: tuple[float, float]

    def __post_init__(self) -> None:
        for name in _FIELDS:
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise InputError("style ranges", name, f"expected finite low <= high, got ({lo}, {hi})")
        for name in ("amplitude", "anticipation", "perturbation"):
            if getattr(self, name)[0] < 0:
                raise InputError("style ranges", name, f"expected low >= 0, got {getattr(self, name)[0]}")
        if self.tempo[0] <= 0:
            raise InputError("style ranges", "tempo", f"expected low > 0, got {self.tempo[0]}")

    def midpoint(self, name: str) -> float:
        """Centre of the range of parameter ``name``."""
        lo, hi = getattr(self, name)
        return 0.5 * (lo + hi)


# Ranges in the paper's spirit (expansive/quick for positive high-arousal emotions,
# small/slow for low-arousal ones, near nominal for neutral/serious). They are
# design choices, not measured values; docs/dmp.md gives the reasoning.
EMOTION_RANGES: Mapping[str, StyleRanges] = MappingProxyType({
    #                   amplitude      tempo          anticipation   offset [rad]     perturbation
    "neutral": StyleRanges((0.95, 1.05), (0.95, 1.05), (0.00, 0.05), (-0.02, 0.02), (0.02, 0.04)),
    "serious": StyleRanges((0.90, 1.00), (0.90, 1.00), (0.00, 0.04), (-0.04, 0.00), (0.01, 0.03)),
    "friendly": StyleRanges((1.05, 1.15), (1.00, 1.10), (0.04, 0.10), (0.02, 0.06), (0.03, 0.05)),
    "happy": StyleRanges((1.15, 1.30), (1.10, 1.20), (0.08, 0.15), (0.04, 0.08), (0.04, 0.06)),
    "confident": StyleRanges((1.10, 1.25), (1.05, 1.15), (0.05, 0.12), (0.04, 0.08), (0.02, 0.04)),
    "surprised": StyleRanges((1.20, 1.35), (1.15, 1.30), (0.10, 0.20), (0.05, 0.10), (0.03, 0.06)),
    "excited": StyleRanges((1.25, 1.40), (1.20, 1.35), (0.10, 0.20), (0.05, 0.10), (0.05, 0.08)),
    "sad": StyleRanges((0.60, 0.80), (0.70, 0.85), (0.00, 0.03), (-0.10, -0.05), (0.01, 0.03)),
    "calm": StyleRanges((0.85, 0.95), (0.85, 0.95), (0.00, 0.04), (-0.02, 0.00), (0.01, 0.03)),
    "concerned": StyleRanges((0.80, 0.95), (0.85, 0.95), (0.02, 0.06), (-0.06, -0.02), (0.02, 0.04)),
    "stern": StyleRanges((1.00, 1.10), (1.00, 1.10), (0.05, 0.10), (0.00, 0.03), (0.00, 0.02)),
    "thoughtful": StyleRanges((0.75, 0.90), (0.80, 0.90), (0.00, 0.04), (-0.04, -0.01), (0.01, 0.03)),
})

#: Other spellings mapped onto a table entry (the scenes use ``thinking``).
EMOTION_ALIASES: Mapping[str, str] = MappingProxyType({
    "warning": "stern",
    "thinking": "thoughtful",
    "pensive": "thoughtful",
    "joyful": "happy",
    "enthusiastic": "excited",
    "worried": "concerned",
    "relaxed": "calm",
    "assertive": "confident",
    "astonished": "surprised",
    "unhappy": "sad",
})


def known_emotions() -> tuple[str, ...]:
    """Every accepted emotion name (table entries and aliases), sorted."""
    return tuple(sorted({*EMOTION_RANGES, *EMOTION_ALIASES}))


def resolve_emotion(emotion: str | None) -> str:
    """Canonical table key of ``emotion`` (case/space-insensitive, aliases applied).

    Unknown or empty emotions fall back to ``"neutral"`` with a logged warning.
    """
    key = "" if emotion is None else str(emotion).strip().lower().replace("_", " ")
    key = EMOTION_ALIASES.get(key, key)
    if key in EMOTION_RANGES:
        return key
    if emotion is not None and key:
        logger.warning("unknown emotion %r, using %r (known: %s)", emotion, NEUTRAL, ", ".join(known_emotions()))
    return NEUTRAL


@dataclass(frozen=True)
class Style:
    """Motion-style parameters of one gesture (units in the module docstring).

    Attributes:
        emotion: the resolved emotion key (e.g. ``"happy"``).
        amplitude: forcing-term gain, dimensionless.
        tempo: speed factor, dimensionless (> 0).
        anticipation: counter-movement fraction, dimensionless.
        offset: spatial offset along the posture direction in [rad].
        perturbation: relative std of the weight noise, dimensionless.
        seed: seed of the weight noise (the same seed gives the same motion).
    """

    emotion: str
    amplitude: float
    tempo: float
    anticipation: float
    offset: float
    perturbation: float
    seed: int

    def __post_init__(self) -> None:
        for name in _FIELDS:
            if not np.isfinite(getattr(self, name)):
                raise InputError("style", name, f"expected a finite number, got {getattr(self, name)!r}")
        if self.tempo <= 0:
            raise InputError("style", "tempo", f"expected > 0, got {self.tempo}")
        for name in ("amplitude", "anticipation", "perturbation"):
            if getattr(self, name) < 0:
                raise InputError("style", name, f"expected >= 0, got {getattr(self, name)}")

    @property
    def tau(self) -> float:
        """DMP time scale of the styled nominal duration, ``1 / tempo``."""
        return 1.0 / self.tempo

    def nominal_duration(self, dmp: DMP) -> float:
        """Styled nominal duration in [s]: ``dmp.duration_s / tempo``."""
        return dmp.duration_s / self.tempo

    def modulation(self, dmp: DMP, direction: np.ndarray | None = None, stroke_phase: float = 0.5) -> Modulation:
        """The DMP modulation of this style (weight noise drawn from ``seed``).

        Args:
            dmp: the gesture's DMP (sets the noise shape and scale).
            direction: unit posture direction, shape (dmp.n_dims,), from the robot
                profile; without it the offset is dropped (with a debug log).
            stroke_phase: stroke instant as a fraction of the duration, in (0, 1).
        """
        offset = self.offset
        if direction is None and offset != 0.0:
            logger.debug("no posture direction given; dropping the %s offset of %.3g rad", self.emotion, offset)
            offset = 0.0
        noise = None
        if self.perturbation > 0:
            noise = dmp.weight_noise(self.perturbation, np.random.default_rng(_noise_seed(self.seed)))
        return Modulation(amplitude=self.amplitude, anticipation=self.anticipation, stroke_phase=stroke_phase,
                          offset=offset, direction=direction, weight_noise=noise)


def _noise_seed(seed: int) -> np.random.SeedSequence:
    # An independent stream from the one that draws the style parameters.
    return np.random.SeedSequence([int(seed), 1])


def style_for_emotion(emotion: str | None, seed: int = 0, *, vary: bool = True) -> Style:
    """Draw the style of ``emotion`` from its ranges, seeded.

    Args:
        emotion: emotion name (see :func:`known_emotions`); unknown -> neutral with
            a warning.
        seed: non-negative integer; the same (emotion, seed) gives the same style
            and the same weight noise.
        vary: draw each parameter uniformly inside its range; with False use the
            range midpoints (the weight noise still follows ``seed``).
    """
    if int(seed) != seed or seed < 0:
        raise InputError("style", "seed", f"expected a non-negative integer, got {seed!r}")
    key = resolve_emotion(emotion)
    ranges = EMOTION_RANGES[key]
    if vary:
        u = np.random.default_rng(np.random.SeedSequence([int(seed), 0])).random(len(_FIELDS))
        values = {name: float(lo + ui * (hi - lo))
                  for name, ui, (lo, hi) in ((n, ui, getattr(ranges, n)) for n, ui in zip(_FIELDS, u))}
    else:
        values = {name: ranges.midpoint(name) for name in _FIELDS}
    return Style(emotion=key, seed=int(seed), **values)


#: Bisection steps when the spatial offset alone leaves the limits (resolution
#: 2^-20 of the requested offset).
OFFSET_BISECTION_STEPS = 20


def cap_style_to_limits(style: Style, dmp: DMP, lower: np.ndarray, upper: np.ndarray, *,
                        direction: np.ndarray | None = None, stroke_phase: float = 0.5,
                        label: str = "gesture") -> Style:
    """Return ``style`` reduced, if needed, so that its rollout stays within limits.

    The amplitude is capped at the largest feasible value (closed form,
    :func:`~.dmp.max_amplitude`). If the spatial offset alone already leaves the
    limits, the offset is first shrunk (bisection on its size) to the largest
    feasible one. Position limits do not depend on the tempo, so the result holds
    for every ``tau``. Logs a warning for every reduction.

    Args:
        style: the requested style.
        dmp: the gesture's DMP.
        lower: lower position limits, shape (dmp.n_dims,).
        upper: upper position limits, shape (dmp.n_dims,).
        direction: unit posture direction, shape (dmp.n_dims,), or None.
        stroke_phase: stroke instant as a fraction of the duration, in (0, 1).
        label: gesture name for messages.

    Raises:
        InfeasibleGesture: when even amplitude 0 without offset leaves the limits
            (the rest pose or the anticipation is outside them).
    """
    base = style.modulation(dmp, direction, stroke_phase)
    try:
        a = max_amplitude(dmp, lower, upper, base, label=label)
        offset = base.offset
    except InfeasibleGesture:
        if base.offset == 0.0:
            raise
        max_amplitude(dmp, lower, upper, replace(base, offset=0.0), label=label)  # raises if hopeless
        lo, hi = 0.0, 1.0
        for _ in range(OFFSET_BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            try:
                max_amplitude(dmp, lower, upper, replace(base, offset=mid * base.offset), label=label)
                lo = mid
            except InfeasibleGesture:
                hi = mid
        offset = lo * base.offset
        logger.info("%s: %s offset %.3g rad reduced to %.3g rad by position limits", label, style.emotion,
                       base.offset, offset)
        a = max_amplitude(dmp, lower, upper, replace(base, offset=offset), label=label)
    if a >= style.amplitude and offset == base.offset:
        return style
    if a < style.amplitude:
        logger.info("%s: %s amplitude %.3f capped to %.3f by position limits", label, style.emotion,
                       style.amplitude, a)
    return replace(style, amplitude=min(a, style.amplitude),
                   offset=offset if base.offset != 0.0 else style.offset)
