"""A DMP rollout's style operations (:class:`Modulation`) and their C3 profiles in phase.

A :class:`Modulation` scales the forcing term (``amplitude``), adds a counter-movement
before the stroke (``anticipation``: a bump, :func:`anticipation_bump`, of half-width
:data:`ANTICIPATION_HALF_WIDTH` of the duration), shifts the path along the robot's
posture direction (``offset``: ramped in and out over :data:`OFFSET_RAMP_FRACTION` of
the duration by :func:`offset_ramp`) and perturbs the forcing weights
(``weight_noise``). Every profile is C3 in the phase ``s = t / D`` and vanishes at the
start and the end, so a styled gesture still starts and ends at rest;
:meth:`~.dmp.DMP.rollout` applies them (the path stays affine in the amplitude).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._errors import InputError
from .dmp_basis import readonly

__all__ = ["ANTICIPATION_HALF_WIDTH", "OFFSET_RAMP_FRACTION", "Modulation", "anticipation_bump", "offset_ramp"]

#: Anticipation: half-width of the counter-movement bump, as a fraction of the
#: gesture duration (the bump spans [phi - 2w, phi], peaking at phi - w).
ANTICIPATION_HALF_WIDTH = 0.1
#: Spatial offset: ramp-in / ramp-out length, as a fraction of the duration. The
#: offset is fully applied on [r, 1 - r] and zero at the start and the end.
OFFSET_RAMP_FRACTION = 0.25

#: The source its errors name: the DMP's (a modulation is part of a DMP rollout).
_SOURCE = "dmp"


@dataclass(frozen=True, eq=False)
class Modulation:
    """Style operations applied to a DMP rollout (all optional, identity by default).

    Attributes:
        amplitude: gain on the forcing term (dimensionless, >= 0): scales the
            excursion from the spring baseline (for a gesture that starts and ends
            at rest: the excursion from rest). 1 = as demonstrated.
        anticipation: counter-movement size as a fraction (dimensionless, >= 0) of
            the displacement over the window leading into the stroke; applied as a
            C3 bump ``(1 - u^2)^4`` on ``[phi - 2w, phi]`` (w = ``ANTICIPATION_HALF_WIDTH``), so the
            pose and velocity at the stroke are unchanged.
        stroke_phase: stroke instant phi as a fraction of the duration, in (0, 1).
        offset: spatial offset along ``direction`` in [rad] (joint-space norm);
            ramped in and out with C3 (septic) smoothsteps over ``OFFSET_RAMP_FRACTION``
            of the duration, so start and end still meet the rest pose.
        direction: unit posture direction, shape (n_dims,) (normalized on the way
            in); required when ``offset != 0``.
        weight_noise: additive forcing-weight perturbation, shape (n_dims, n_basis)
            (see :meth:`~.dmp.DMP.weight_noise`), or None.
    """

    amplitude: float = 1.0
    anticipation: float = 0.0
    stroke_phase: float = 0.5
    offset: float = 0.0
    direction: np.ndarray | None = None
    weight_noise: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for name in ("amplitude", "anticipation", "stroke_phase", "offset"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise InputError(_SOURCE, name, f"expected a finite number, got {v!r}")
        if self.amplitude < 0:
            raise InputError(_SOURCE, "amplitude", f"expected >= 0, got {self.amplitude}")
        if self.anticipation < 0:
            raise InputError(_SOURCE, "anticipation", f"expected >= 0, got {self.anticipation}")
        if not 0.0 < self.stroke_phase < 1.0:
            raise InputError(_SOURCE, "stroke_phase", f"expected in (0, 1), got {self.stroke_phase}")
        if self.direction is not None:
            d = np.array(self.direction, dtype=float).ravel()
            n = float(np.linalg.norm(d))
            if not np.isfinite(n) or n == 0.0:
                raise InputError(_SOURCE, "direction", "expected a non-zero finite vector")
            object.__setattr__(self, "direction", readonly(d / n))
        elif self.offset != 0.0:
            raise InputError(_SOURCE, "direction", "a spatial offset needs a posture direction")
        if self.weight_noise is not None:
            object.__setattr__(self, "weight_noise", readonly(self.weight_noise))


def _smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Septic smoothstep on [0, 1] (clipped; C3: zero vel, acc and jerk at both ends).

    Returns S(u), dS/du, d2S/du2.
    """
    u = np.clip(u, 0.0, 1.0)
    v = 1.0 - u
    return (u ** 4 * (35.0 - 84.0 * u + 70.0 * u * u - 20.0 * u ** 3), 140.0 * (u * v) ** 3,
            420.0 * (u * v) ** 2 * (v - u))


def offset_ramp(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offset profile r(s): 0 at both ends, 1 on [r, 1 - r]; C3. d/ds and d2/ds2."""
    r = OFFSET_RAMP_FRACTION
    a, ad, add = _smoothstep(s / r)
    b, bd, bdd = _smoothstep((1.0 - s) / r)
    return a * b, (ad * b - a * bd) / r, (add * b - 2 * ad * bd + a * bdd) / (r * r)


def anticipation_bump(s: np.ndarray, center: float, half_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C3 compact bump (1 - u^2)^4, u = (s - center)/half_width, and d/ds, d2/ds2."""
    u = (s - center) / half_width
    w = np.where(np.abs(u) < 1.0, 1.0 - u * u, 0.0)
    w2 = w * w
    return w2 * w2, -8.0 * u * w2 * w / half_width, (-8.0 * w2 * w + 48.0 * u * u * w2) / half_width ** 2
