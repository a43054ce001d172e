"""Preparing a library clip for scheduling: style, nominal duration and lower bounds.

One place for what the scheduler needs to know about a gesture before it places it:

1. the style (an emotion's :class:`~.style.Style`) capped to the robot's position
   limits (:data:`POSITION_MARGIN_RAD` inside them) and, optionally, reduced until
   the styled path keeps :data:`STYLE_CLEARANCE_M` of self-collision clearance;
2. the styled nominal duration D0 (the clip's, divided by the style's tempo, slowed
   only where the limits demand);
3. the lower bounds: TOPP-RA's minimum time of the styled path
   (:data:`TOPP_PATH_POINTS` waypoints) and the uniform time-scaling bound (finite
   differences of the styled rollout at :data:`UNIFORM_BOUND_RATE_HZ`), which is what
   a DMP's tau can actually reach.

:func:`prepare` is used by the pipeline, the audit (``wavesync audit``) and the
library's :class:`~.clip.Clip` helpers, so all three see the same numbers. Results
are cached on the clip, keyed by style, robot and options.

Raw keyframes (the ``no_dmp`` ablation) are prepared by the same function
(``raw=True``): no style, the keyframes played as a clamped cubic spline.

With ``retime=True`` (the ``fluent`` mode) the styled path is played along a
TOPP-RA-shaped phase (:mod:`.retiming`) and its lower bound is that retiming's
shortest duration within the velocity, acceleration *and jerk* limits, instead of
uniform scaling's; the stroke's time fraction changes with the shape.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._errors import InputError
from .._parallel import fork_map
from ..checks.limit_checks import UNIFORM_BOUND_MARGIN, uniform_scaling_min_duration
from ..checks.self_collision import self_collision_clear
from ..checks.topp import ToppraFailure, topp_min_duration
from ..planning.composition.motions import DMPMotion, GestureMotion, KeyframeMotion
from ..planning.composition.params import JointLimits
from . import retiming
from .style import Style, cap_style_to_limits, style_for_emotion

if TYPE_CHECKING:
    from ..robot_model.model import Robot

__all__ = [
    "IDENTITY_STYLE",
    "POSITION_MARGIN_RAD",
    "STYLE_CLEARANCE_M",
    "TOPP_PATH_POINTS",
    "UNIFORM_BOUND_RATE_HZ",
    "PreparedGesture",
    "cap_style",
    "path_bounds",
    "prepare",
    "prepare_many",
    "resolve_style",
]

logger = logging.getLogger(__name__)

#: Styles are capped to the position limits shrunk by this much [rad]: the DMP's own
#: ``LIMIT_MARGIN`` (1e-6 rad) was measured to leave rollouts up to ~5e-7 rad outside
#: the limits at the largest amplitude (between its phase-grid nodes).
POSITION_MARGIN_RAD = 1e-4
#: Rate [Hz] of the styled rollout on which the uniform-scaling bound is measured.
UNIFORM_BOUND_RATE_HZ = 1000.0
#: Rate [Hz] at which the effort limits' part of the uniform-scaling bound samples a
#: gesture (analytic derivatives; torques are smooth, and the margin covers the rest).
UNIFORM_TORQUE_RATE_HZ = 100.0
#: Fraction of the room above gravity the uniform-scaling torque bound withholds
#: (what a 100 Hz grid can miss between its samples).
UNIFORM_TORQUE_MARGIN = 0.05
#: Waypoints of the styled path handed to TOPP-RA.
TOPP_PATH_POINTS = 100
#: Self-distance [m] a styled path must keep: 2 mm above the audit's 0 m covers the
#: path being checked at :data:`STYLE_COLLISION_RATE_HZ` only.
STYLE_CLEARANCE_M = 0.002
#: Rate [Hz] (at the styled nominal duration) of the path checked for self-collision;
#: positions do not depend on tau, so the check holds at every scheduled duration.
STYLE_COLLISION_RATE_HZ = 50.0
#: Bisection steps of the collision-aware style reduction (resolution 2^-8).
STYLE_COLLISION_STEPS = 8

#: The identity style: the clip as demonstrated (no modulation, no noise).
IDENTITY_STYLE = Style(emotion="neutral", amplitude=1.0, tempo=1.0, anticipation=0.0, offset=0.0,
                       perturbation=0.0, seed=0)

_CACHE_ATTR = "_prepared_gestures"
_CACHE_MAX = 256


@dataclass(frozen=True, eq=False)
class PreparedGesture:
    """A clip, styled and bounded, ready to schedule.

    Attributes:
        label: the clip's label.
        style: the capped style that :attr:`motion` plays, or None for raw keyframes.
        motion: what the composer plays (:class:`~.motions.DMPMotion` or
            :class:`~.motions.KeyframeMotion`).
        nominal_duration_s: D0 [s]: the clip's duration / the style's tempo, slowed
            to the lower bound where the robot's limits demand.
        stroke_phase: φ in (0, 1).
        topp_min_duration_s: TOPP-RA minimum time of the styled path [s].
        uniform_min_duration_s: uniform time-scaling minimum [s] (the exact bound for tau;
            with ``retime``, jerk limits included).
        retimed_min_duration_s: with ``retime``, the retimed path's minimum [s]
            (velocity, acceleration and jerk limits), else None.
        stroke_pose: the configuration at the stroke [rad], shape (n_joints,).
    """

    label: str
    style: Style | None
    motion: GestureMotion
    nominal_duration_s: float
    stroke_phase: float
    topp_min_duration_s: float
    uniform_min_duration_s: float
    retimed_min_duration_s: float | None = None
    stroke_pose: np.ndarray | None = None

    @property
    def emotion(self) -> str | None:
        """The style's emotion (None for raw keyframes)."""
        return None if self.style is None else self.style.emotion

    @property
    def lower_bound_s(self) -> float:
        """The scheduler's bound before rho_D * D0 [s]: max(D_TOPP, D_uniform), or the
        retimed minimum when the gesture is retimed."""
        if self.retimed_min_duration_s is not None:
            return self.retimed_min_duration_s
        return max(self.topp_min_duration_s, self.uniform_min_duration_s)


def resolve_style(style: Style | str | None, seed: int, label: str) -> Style:
    """A :class:`~.style.Style` from a style, an emotion name (drawn with ``seed``) or None (identity)."""
    if style is None:
        return IDENTITY_STYLE
    if isinstance(style, str):
        return style_for_emotion(style, seed)
    if not isinstance(style, Style):
        raise InputError(label, "style", f"expected a Style, an emotion name or None, got {style!r}")
    return style


def _direction(robot: Robot) -> np.ndarray | None:
    d = np.asarray(robot.posture_direction, dtype=float)
    return d if np.any(d) else None


def path_bounds(motion: GestureMotion, duration_s: float, limits: JointLimits, *,
                topp_path: np.ndarray | None = None, label: str = "gesture") -> tuple[float, float]:
    """TOPP-RA and uniform time-scaling minimum durations [s] of a motion's path.

    Args:
        motion: the motion, sampled at its nominal ``duration_s`` [s].
        duration_s: the motion's nominal duration [s].
        limits: the robot's velocity and acceleration limits.
        topp_path: waypoints for TOPP-RA, shape (n, n_joints) [rad]; default
            :data:`TOPP_PATH_POINTS` samples of the motion.
        label: for errors.

    Returns:
        ``(d_topp, d_uniform)``.

    Raises:
        ToppraFailure: TOPP-RA cannot parametrize the path.
    """
    d_uni, q = _uniform_bound(motion, duration_s, limits)
    path = q[np.linspace(0, len(q) - 1, TOPP_PATH_POINTS).round().astype(int)] if topp_path is None else topp_path
    d_topp = topp_min_duration(path, limits.velocity, limits.acceleration, label=label, torque=limits.torque)
    return d_topp, d_uni


def _uniform_bound(motion: GestureMotion, duration_s: float, limits: JointLimits) -> tuple[float, np.ndarray]:
    """The uniform-scaling bound [s] and the samples it was measured on, shape (n, n_joints)."""
    t = np.linspace(0.0, duration_s, max(2, int(math.ceil(duration_s * UNIFORM_BOUND_RATE_HZ)) + 1))
    q = motion.sample(t, duration_s)[0]
    d = uniform_scaling_min_duration(t, q, limits.velocity, limits.acceleration, margin=UNIFORM_BOUND_MARGIN)
    if limits.torque is not None:      # torques are smooth: a coarser grid, with analytic derivatives
        tt = np.linspace(0.0, duration_s, max(2, int(math.ceil(duration_s * UNIFORM_TORQUE_RATE_HZ)) + 1))
        qt, qdt, qddt = motion.sample(tt, duration_s)
        d = max(d, limits.torque.uniform_min_duration(qt, qdt, qddt, duration_s, UNIFORM_TORQUE_MARGIN,
                                                      label=motion.label))
    return d, q


def cap_style(clip: Any, style: Style, robot: Robot, *, collisions: bool = True) -> Style:
    """``style`` reduced to keep the clip's rollout inside the position limits
    (:data:`POSITION_MARGIN_RAD` inside) and, with ``collisions``, clear of the body.

    Position limits: :func:`~.style.cap_style_to_limits` (closed form, holds for every
    duration). Collisions: the style is blended towards the identity (amplitude 1, no
    offset, anticipation or noise; tempo kept) by bisection until the path keeps
    :data:`STYLE_CLEARANCE_M` (the clip itself does: the library rejects colliding
    demonstrations). Logged when it acts.
    """
    dmp, phi, label = clip.dmp, float(clip.stroke_phase), str(clip.label)
    direction = _direction(robot)
    lower = np.asarray(robot.lower, dtype=float) + POSITION_MARGIN_RAD
    upper = np.asarray(robot.upper, dtype=float) - POSITION_MARGIN_RAD
    capped = cap_style_to_limits(style, dmp, lower, upper, direction=direction, stroke_phase=phi, label=label)
    if not collisions:
        return capped
    n = max(8, int(math.ceil(capped.nominal_duration(dmp) * STYLE_COLLISION_RATE_HZ)) + 1)
    s = np.linspace(0.0, dmp.duration_s, n)

    def at(lam: float) -> Style:
        return dataclasses.replace(capped, amplitude=1.0 + lam * (capped.amplitude - 1.0), offset=lam * capped.offset,
                                   anticipation=lam * capped.anticipation, perturbation=lam * capped.perturbation)

    def clear(st: Style) -> bool:
        q = dmp.rollout(s, modulation=st.modulation(dmp, direction, phi), derivatives=False).q
        return self_collision_clear(robot, q, STYLE_CLEARANCE_M)[0]

    if clear(capped):
        return capped
    if not clear(at(0.0)):
        logger.warning("%s: the clip itself comes into self-collision; style left as is", label)
        return capped
    lo, hi = 0.0, 1.0
    for _ in range(STYLE_COLLISION_STEPS):
        mid = 0.5 * (lo + hi)
        if clear(at(mid)):
            lo = mid
        else:
            hi = mid
    logger.info("%s: %s style reduced to %.0f %% to avoid self-collision", label, capped.emotion, 100 * lo)
    return at(lo)


def _keyframes(clip: Any) -> tuple[np.ndarray, float]:
    q = getattr(clip, "keyframes", None)
    if q is None:
        raise InputError(f"clip {getattr(clip, 'label', '?')}", "keyframes", "no raw keyframes for the no_dmp ablation")
    return np.asarray(q, dtype=float), float(clip.fps)


def _prepare_raw(clip: Any, limits: JointLimits) -> PreparedGesture:
    label, phi = str(clip.label), float(clip.stroke_phase)
    q, fps = _keyframes(clip)
    motion = KeyframeMotion(q, fps, phi, label)
    d_raw = motion.nominal_duration_s
    d_uni = _uniform_bound(motion, d_raw, limits)[0]
    try:
        d_topp = topp_min_duration(q, limits.velocity, limits.acceleration, label=label, torque=limits.torque)
    except ToppraFailure as exc:      # raw keyframes can be too rough for TOPP-RA's spline
        d_topp = float(getattr(clip, "topp_min_duration_s", 0.0))
        logger.debug("%s: TOPP-RA on the raw keyframes failed (%s); using the clip's %.3f s", label,
                     exc.return_code, d_topp)
    # raw keyframes at their own speed, slowed uniformly only when that breaks the limits
    d0 = max(d_raw, d_uni)
    if d0 > d_raw:
        logger.info("%s: raw keyframes slowed from %.2f s to %.2f s to respect the limits", label, d_raw, d0)
    return PreparedGesture(label, None, motion, d0, phi, d_topp, d_uni, None, _stroke_pose(motion))


def _stroke_pose(motion: GestureMotion) -> np.ndarray:
    d = motion.nominal_duration_s
    q = motion.sample(np.array([motion.stroke_phase * d]), d)[0][0]
    q.setflags(write=False)
    return q


def _prepare_retimed(clip: Any, style: Style, robot: Robot, collisions: bool) -> PreparedGesture:
    label, phi, dmp = str(clip.label), float(clip.stroke_phase), clip.dmp
    capped = cap_style(clip, style, robot, collisions=collisions)
    mod = capped.modulation(dmp, _direction(robot), phi)
    rt = retiming.retime(dmp, mod, robot.velocity_limit, robot.acceleration_limit, robot.jerk_limit, label=label,
                         torque=robot.torque_model if robot.torque_limited else None)
    d_topp = rt.topp_min_duration_s
    if not math.isfinite(d_topp):
        d_topp = 0.0
    # the tempo's duration, slowed only where the limits demand (as for uniform scaling)
    d0 = max(capped.nominal_duration(dmp), rt.min_duration_s)
    motion = retiming.RetimedMotion.build(dmp, mod, rt.shape, d0, phi, label)
    return PreparedGesture(label, capped, motion, d0, motion.stroke_phase, d_topp, rt.uniform_min_duration_s,
                           rt.min_duration_s, _stroke_pose(motion))


def _prepare_styled(clip: Any, style: Style, robot: Robot, limits: JointLimits, collisions: bool) -> PreparedGesture:
    label, phi, dmp = str(clip.label), float(clip.stroke_phase), clip.dmp
    capped = cap_style(clip, style, robot, collisions=collisions)
    mod = capped.modulation(dmp, _direction(robot), phi)
    d0 = capped.nominal_duration(dmp)
    motion = DMPMotion(dmp, mod, d0, phi, label)
    d_topp, d_uni = path_bounds(motion, d0, limits, label=label)
    # The styled clip's nominal duration is its tempo's, slowed only where the robot's
    # limits demand (an expansive, quick style may ask for more than the robot can
    # do): the scheduler then compresses within [L, D0].
    if max(d_topp, d_uni) > d0:
        d0 = max(d_topp, d_uni)
        motion = DMPMotion(dmp, mod, d0, phi, label)
    return PreparedGesture(label, capped, motion, d0, phi, d_topp, d_uni, None, _stroke_pose(motion))


def prepare(clip: Any, style: Style | str | None, robot: Robot, *, seed: int = 0, raw: bool = False,
            collisions: bool = True, retime: bool = False) -> PreparedGesture:
    """Style a clip for ``robot`` and compute its nominal duration and lower bounds.

    Args:
        clip: a library :class:`~.clip.Clip` (or anything with ``label``, ``dmp``,
            ``stroke_phase`` and, for ``raw``, ``keyframes`` and ``fps``).
        style: a :class:`~.style.Style`, an emotion name (drawn with ``seed``) or None
            (the identity style). Ignored with ``raw``.
        robot: the :class:`~.model.Robot` whose effective limits apply.
        seed: seed of the style draw when ``style`` is an emotion name.
        raw: prepare the raw keyframes (the ``no_dmp`` ablation) instead of the DMP.
        collisions: also reduce the style until the path keeps
            :data:`STYLE_CLEARANCE_M` of self-collision clearance.
        retime: play the styled path along a TOPP-RA-shaped phase, bounded by the
            velocity, acceleration and jerk limits (:mod:`.retiming`; the ``fluent``
            mode). Ignored with ``raw``.

    Returns:
        the :class:`PreparedGesture`, cached on the clip (same arguments, same object).

    Raises:
        InfeasibleGesture: the style cannot be capped to the limits, or TOPP-RA fails.
    """
    cache, key, resolved = _cache_slot(clip, style, robot, seed, raw, collisions, retime)
    hit = cache.get(key) if cache is not None else None
    if hit is not None:
        return hit
    limits = JointLimits.from_robot(robot)
    if raw:
        prepared = _prepare_raw(clip, limits)
    elif retime:
        assert resolved is not None
        prepared = _prepare_retimed(clip, resolved, robot, collisions)
    else:
        assert resolved is not None
        prepared = _prepare_styled(clip, resolved, robot, limits, collisions)
    _cache_put(cache, key, prepared)
    return prepared


def prepare_many(jobs: Sequence[tuple[Any, Style | str | None, int]], robot: Robot, *, raw: bool = False,
                 collisions: bool = True, retime: bool = False) -> list[PreparedGesture]:
    """:func:`prepare` for each ``(clip, style, seed)`` of ``jobs``, the ones not yet
    cached in parallel (forked workers, see :func:`~._parallel.fork_map`; the results
    are a serial run's, bit for bit, and cached on their clips the same way).

    Returns:
        the prepared gestures, in the order of ``jobs``.
    """
    todo: dict[tuple[int, tuple], tuple[Any, Style | str | None, int, dict, tuple]] = {}
    for clip, style, seed in jobs:
        cache, key, _ = _cache_slot(clip, style, robot, seed, raw, collisions, retime)
        if cache is not None and key not in cache:
            todo.setdefault((id(clip), key), (clip, style, seed, cache, key))
    if todo:
        items = list(todo.values())
        parts = (getattr(item[0], name, None) for item in items for name in ("dmp", "keyframes"))
        shared = list({id(o): o for o in parts if o is not None}.values())
        done = fork_map(lambda i: prepare(items[i][0], items[i][1], robot, seed=items[i][2], raw=raw,
                                          collisions=collisions, retime=retime), len(items), shared=shared)
        for (_, _, _, cache, key), prepared in zip(items, done):
            if prepared.stroke_pose is not None:
                prepared.stroke_pose.setflags(write=False)
            _cache_put(cache, key, prepared)
    return [prepare(clip, style, robot, seed=seed, raw=raw, collisions=collisions, retime=retime)
            for clip, style, seed in jobs]


def is_prepared(clip: Any, style: Style | str | None, robot: Robot, *, seed: int = 0, raw: bool = False,
                collisions: bool = True, retime: bool = False) -> bool:
    """Whether :func:`prepare` of these arguments would answer from the clip's cache."""
    cache, key, _ = _cache_slot(clip, style, robot, seed, raw, collisions, retime)
    return cache is not None and key in cache


def _cache_slot(clip: Any, style: Style | str | None, robot: Robot, seed: int, raw: bool, collisions: bool,
                retime: bool) -> tuple[dict | None, tuple, Style | None]:
    """(the clip's cache, the key of these arguments in it, the resolved style)."""
    label = str(getattr(clip, "label", "gesture"))
    resolved = None if raw else resolve_style(style, seed, label)
    retimed = bool(retime) and not raw
    key = (resolved, bool(raw), bool(collisions) and not raw, retimed, robot.profile_hash)
    return _clip_cache(clip), key, resolved


def _cache_put(cache: dict | None, key: tuple, prepared: PreparedGesture) -> None:
    if cache is not None:
        if len(cache) >= _CACHE_MAX:
            cache.pop(next(iter(cache)))
        cache[key] = prepared


def _clip_cache(clip: Any) -> dict | None:
    """The clip's own cache of prepared gestures (None when the object takes no attributes)."""
    try:
        return clip.__dict__.setdefault(_CACHE_ATTR, {})
    except AttributeError:
        return None
