"""A clip: one gesture of a library, as its ``<label>.json`` file holds it (:class:`Clip`).

A :class:`Clip` holds the gesture's meaning (label, type, tags, synonyms, hands: its
:class:`~.sidecar.Sidecar`'s), its raw retargeted joint trajectory
(:attr:`Clip.keyframes`), its DMP, the stroke phase φ, the nominal duration and the
TOPP-RA minimum duration of its nominal path. Its styled rollouts
(:meth:`Clip.rollout`, a :class:`ClipRollout`) stay within the robot's position
limits. How a demonstration becomes a clip is :mod:`.clip_build`.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._errors import InfeasibleGesture, InputError
from .canonical_json import round_floats
from .dmp import DMP
from .preparation import PreparedGesture, cap_style, prepare, resolve_style
from .sidecar import Sidecar
from .style import Style

__all__ = ["CLIP_FORMAT", "Clip", "ClipRollout"]

logger = logging.getLogger(__name__)

#: Format tag of a clip file.
CLIP_FORMAT = "wavesync-clip/1"


@dataclasses.dataclass(frozen=True)
class ClipRollout:
    """A styled DMP rollout of a clip.

    Attributes:
        t_s: sample times [s] from the gesture start, shape (n_steps,).
        q: positions [rad], shape (n_steps, n_joints).
        qd: velocities [rad/s], shape (n_steps, n_joints).
        qdd: accelerations [rad/s²], shape (n_steps, n_joints).
        duration_s: rollout duration D [s].
        tau: DMP time scale ``D / clip.nominal_duration_s``.
        stroke_time_s: stroke instant φ·D [s] from the start.
        style: the style applied (after :meth:`Clip.capped_style`).
        velocity_ratio: max |qd| / velocity limit over joints and samples.
        acceleration_ratio: max |qdd| / acceleration limit.
    """

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    duration_s: float
    tau: float
    stroke_time_s: float
    style: Style
    velocity_ratio: float
    acceleration_ratio: float

    @property
    def feasible(self) -> bool:
        """Within the velocity and acceleration limits (positions always are)."""
        return self.velocity_ratio <= 1.0 and self.acceleration_ratio <= 1.0


class Clip:
    """One gesture of a library (immutable; arrays read-only).

    Attributes:
        label, type, hands, tags, synonyms: the sidecar's meaning.
        robot: the :class:`~.model.Robot` whose limits its rollouts honour.
        joint_names: joint order of every array, = ``robot.joint_names``.
        fps: frame rate of :attr:`keyframes` [Hz].
        keyframes: the raw retargeted trajectory, shape (n_frames, n_joints) [rad]
            (for the ``no_dmp`` ablation and audits).
        dmp: the DMP, with ``dmp.duration_s == nominal_duration_s``.
        demo_duration_s: duration of the demonstration [s].
        nominal_duration_s: nominal DMP duration [s] (see :func:`~.clip_build.nominal_duration`).
        stroke_phase: φ in (0, 1), the stroke instant as a fraction of the duration.
        stroke_source: ``"sidecar"`` (``stroke_s``) or ``"detected"``.
        topp_min_duration_s: TOPP-RA minimum duration [s] of the nominal path.
        record: everything else the clip file holds (reports, source hash), as a mapping.
    """

    def __init__(self, data: Mapping[str, Any], robot, source: str = "clip"):
        d = dict(data)
        if d.get("format") != CLIP_FORMAT:
            raise InputError(source, "format", f"expected {CLIP_FORMAT!r}, got {d.get('format')!r}")
        try:
            meaning = Sidecar.from_dict({k: d[k] for k in ("label", "type", "hands", "tags", "synonyms")}, source)
            self.label, self.type, self.hands = meaning.label, meaning.type, meaning.hands
            self.tags, self.synonyms = meaning.tags, meaning.synonyms
            self.joint_names = tuple(d["joint_names"])
            self.fps = float(d["fps"])
            kf = np.array(d["keyframes"], dtype=float)
            self.dmp = DMP.from_dict(d["dmp"], source=source)
            self.demo_duration_s = float(d["demo_duration_s"])
            self.nominal_duration_s = float(d["nominal_duration_s"])
            self.topp_min_duration_s = float(d["topp_min_duration_s"])
            self.stroke_phase = float(d["stroke"]["phase"])
            self.stroke_source = str(d["stroke"]["source"])
        except KeyError as exc:
            raise InputError(source, str(exc.args[0]), "missing") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(source, "", f"malformed clip ({exc})") from None
        if self.joint_names != tuple(robot.joint_names):
            raise InputError(source, "joint_names", f"clip joints {list(self.joint_names)} differ from "
                                                    f"{robot.name}'s {list(robot.joint_names)}")
        if kf.ndim != 2 or kf.shape[1] != len(self.joint_names) or kf.shape[0] < 4:
            raise InputError(source, "keyframes", f"expected shape (n_frames >= 4, {len(self.joint_names)}), "
                                                  f"got {kf.shape}")
        if not 0.0 < self.stroke_phase < 1.0:
            raise InputError(source, "stroke.phase", f"expected in (0, 1), got {self.stroke_phase}")
        if abs(self.dmp.duration_s - self.nominal_duration_s) > 1e-6 * self.nominal_duration_s:
            raise InputError(source, "dmp.duration_s", f"{self.dmp.duration_s} != nominal_duration_s "
                                                       f"{self.nominal_duration_s}")
        kf.setflags(write=False)
        self.keyframes = kf
        self.robot = robot
        self.record: Mapping[str, Any] = d
        self._caps: dict[tuple[str, Style, bool], Style] = {}

    # ----------------------------------------------------------------- basics
    def to_dict(self) -> dict[str, Any]:
        """The clip file's contents (JSON-able; rounded when written)."""
        return dict(self.record)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Clip):
            return NotImplemented
        return round_floats(self.to_dict()) == round_floats(other.to_dict())

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (f"Clip({self.label!r}, {self.type}, {self.hands} hand(s), nominal {self.nominal_duration_s:.2f} s, "
                f"stroke phase {self.stroke_phase:.2f})")

    @property
    def keyframe_times_s(self) -> np.ndarray:
        """Times [s] of :attr:`keyframes` at the demonstration's speed, shape (n_frames,)."""
        return np.arange(self.keyframes.shape[0]) / self.fps

    def stroke_time(self, duration_s: float | None = None) -> float:
        """Stroke instant [s] from the start of a rollout of ``duration_s`` (default nominal)."""
        return self.stroke_phase * (self.nominal_duration_s if duration_s is None else float(duration_s))

    # ----------------------------------------------------------------- style
    def prepared(self, style: Style | str | None = None, seed: int = 0) -> PreparedGesture:
        """The clip prepared for scheduling with ``style`` (:func:`~.preparation.prepare`,
        cached on the clip): capped style, nominal duration and lower bounds, exactly
        what the pipeline schedules."""
        return prepare(self, style, self.robot, seed=seed)

    def capped_style(self, style: Style | str | None = None, seed: int = 0, *, collisions: bool = False) -> Style:
        """``style`` reduced to stay within the robot's position limits (closed form)
        and, with ``collisions``, clear of the body (:func:`~.preparation.cap_style`; what
        the pipeline plays is ``prepared(style).style``, with collisions). Cached."""
        resolved = resolve_style(style, seed, self.label)
        key = ("cap", resolved, collisions)
        if key not in self._caps:
            self._caps[key] = cap_style(self, resolved, self.robot, collisions=collisions)
        return self._caps[key]

    def nominal_styled_duration(self, style: Style | str | None = None, seed: int = 0) -> float:
        """Styled nominal duration D0 [s]: ``nominal_duration_s / tempo``, slowed only
        where the robot's limits demand."""
        return self.prepared(style, seed).nominal_duration_s

    def topp_min_duration(self, style: Style | str | None = None, seed: int = 0) -> float:
        """TOPP-RA minimum duration [s] of the styled path (D_TOPP of the scheduler's
        lower bound). Raises :class:`~.topp.ToppraFailure` when TOPP-RA fails."""
        return self.prepared(style, seed).topp_min_duration_s

    def min_duration(self, style: Style | str | None = None, seed: int = 0) -> float:
        """Shortest duration [s] at which the styled rollout, time-scaled uniformly (what
        ``duration_s`` does), stays within the velocity and acceleration limits."""
        return self.prepared(style, seed).uniform_min_duration_s

    # ----------------------------------------------------------------- rollouts
    def rollout(self, style: Style | str | None = None, rate_hz: float = 100.0, duration_s: float | None = None,
                *, seed: int = 0, t_s: np.ndarray | None = None, strict: bool = False) -> ClipRollout:
        """The styled DMP rollout, within the robot's position limits.

        Args:
            style: a :class:`~.style.Style`, an emotion name (drawn with ``seed``) or
                None (the identity style). It is capped first (:meth:`capped_style`),
                which holds for every duration.
            rate_hz: sample rate [Hz] when ``t_s`` is None.
            duration_s: rollout duration D [s]; default the styled nominal duration.
            seed: seed of the style draw when ``style`` is an emotion name.
            t_s: explicit sample times [s] in [0, D], shape (n_steps,).
            strict: raise :class:`~._errors.InfeasibleGesture` when the rollout
                exceeds the velocity or acceleration limits (else a warning is logged;
                see :meth:`min_duration` for the shortest feasible D).
        """
        capped = self.capped_style(style, seed)
        D = capped.nominal_duration(self.dmp) if duration_s is None else float(duration_s)
        if not (math.isfinite(D) and D > 0):
            raise InputError(self.label, "duration_s", f"expected > 0, got {duration_s!r}")
        tau = D / self.dmp.duration_s
        mod = capped.modulation(self.dmp, self.robot.posture_direction, self.stroke_phase)
        r = self.dmp.rollout(t_s, tau=tau, rate_hz=rate_hz, modulation=mod, derivatives=True)
        if r.qd is None or r.qdd is None:  # derivatives=True always fills them
            raise RuntimeError("DMP.rollout(derivatives=True) returned no derivatives")
        vr = float(np.max(np.abs(r.qd) / self.robot.velocity_limit, initial=0.0))
        ar = float(np.max(np.abs(r.qdd) / self.robot.acceleration_limit, initial=0.0))
        out = ClipRollout(r.t_s, r.q, r.qd, r.qdd, D, tau, self.stroke_phase * D, capped, vr, ar)
        if not out.feasible:
            msg = (f"rollout of {D:.3f} s exceeds the limits (velocity ratio {vr:.2f}, acceleration ratio "
                   f"{ar:.2f}); shortest feasible duration {D * max(vr, math.sqrt(ar)):.3f} s")
            if strict:
                raise InfeasibleGesture(self.label, msg)
            logger.warning("%s: %s", self.label, msg)
        return out
