"""What the composer plays: a gesture as a :class:`GestureMotion`, sampled at any
scheduled duration.

The protocol asks for a label, the nominal duration D0 [s], the stroke phase phi and
``sample(t_local_s, duration_s) -> (q, qd, qdd)``, each (K, n_joints) in [rad], [rad/s],
[rad/s^2], the motion time-scaled to the duration D. :class:`DMPMotion` plays a styled
DMP rollout (exact time scaling through the DMP's tau); :class:`KeyframeMotion`, the
``no_dmp`` ablation's raw keyframes through a C2 spline. The composer knows nothing
else of a gesture (no library, no file).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..._errors import InputError
from ...gestures.dmp import DMP, Modulation

__all__ = [
    "DMPMotion",
    "GestureMotion",
    "KeyframeMotion",
]

@runtime_checkable
class GestureMotion(Protocol):
    """A gesture the composer can play at any duration.

    Attributes:
        label: the gesture's label (for messages).
        nominal_duration_s: D0 in [s], the styled clip's own duration.
        stroke_phase: phase phi in (0, 1) of the stroke within the clip.
    """

    @property
    def label(self) -> str:
        """The gesture's label (for messages)."""
        ...

    @property
    def nominal_duration_s(self) -> float:
        """D0 in [s], the styled clip's own duration."""
        ...

    @property
    def stroke_phase(self) -> float:
        """Phase phi in (0, 1) of the stroke within the clip."""
        ...

    def sample(self, t_local_s: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [rad], velocities [rad/s], accelerations [rad/s^2], each (K, n_joints).

        Args:
            t_local_s: times in [s] from the gesture's start, shape (K,), in [0, duration_s].
            duration_s: the scheduled duration D in [s] (the motion is time-scaled to it).
        """
        ...


@dataclass(frozen=True, eq=False)
class DMPMotion:
    """A styled DMP rollout, time-scaled uniformly to the scheduled duration.

    Attributes:
        dmp: the clip's DMP (nominal duration T = ``dmp.duration_s``).
        modulation: its style (amplitude, anticipation, offset, weight noise).
        nominal_duration_s: styled nominal duration D0 in [s] (``T / tempo``).
        stroke_phase: stroke phase phi in (0, 1).
        label: the gesture label.
    """

    dmp: DMP
    modulation: Modulation
    nominal_duration_s: float
    stroke_phase: float
    label: str = "gesture"

    def sample(self, t_local_s: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`GestureMotion.sample`; ``tau = duration_s / T`` (exact time scaling)."""
        t = np.clip(np.asarray(t_local_s, dtype=float), 0.0, duration_s)
        r = self.dmp.rollout(t, tau=self.dmp.tau_for_duration(duration_s), modulation=self.modulation)
        if r.qd is None or r.qdd is None:  # derivatives=True (the default) always fills them
            raise RuntimeError("DMP.rollout returned no derivatives")
        return r.q, r.qd, r.qdd


class KeyframeMotion:
    """Raw keyframes (the ``no_dmp`` ablation): a C2 cubic spline through the clip.

    The spline has zero end velocities (``bc_type="clamped"``: clips start and end
    at rest); asked for another duration it is scaled uniformly in time, but the
    ``no_dmp`` schedule always plays it at its nominal duration.

    Args:
        q: keyframes in [rad], shape (n_frames >= 2, n_joints).
        fps: keyframe rate in [Hz].
        stroke_phase: stroke phase phi in (0, 1).
        label: the gesture label.
    """

    def __init__(self, q: np.ndarray, fps: float, stroke_phase: float = 0.5, label: str = "gesture"):
        from scipy.interpolate import CubicSpline

        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[0] < 2:
            raise InputError(label, "q", f"expected shape (n_frames >= 2, n_joints), got {q.shape}")
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(label, "fps", f"expected > 0, got {fps!r}")
        self.label = label
        self.stroke_phase = float(stroke_phase)
        self.nominal_duration_s = (q.shape[0] - 1) / float(fps)
        t = np.arange(q.shape[0]) / float(fps)
        self._spline = CubicSpline(t, q, axis=0, bc_type="clamped")

    def sample(self, t_local_s: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`GestureMotion.sample`."""
        c = self.nominal_duration_s / duration_s
        t = np.clip(np.asarray(t_local_s, dtype=float) * c, 0.0, self.nominal_duration_s)
        return self._spline(t), self._spline(t, 1) * c, self._spline(t, 2) * (c * c)
