"""Position-limit excursions of a trajectory, and the self-collision model the distance
queries run on.

* :func:`position_report` -- how far each joint of a trajectory (n_frames, n_joints)
  [rad] leaves its position limits (reported, never clamped).
* :func:`collision_setup` -- the robot's collision geometry with the curated link
  pairs (convex hulls, coal through Pinocchio's ``GeometryModel``), cached per
  profile and pair set, for :mod:`.self_collision`.

TOPP-RA minimum durations are :mod:`.topp`'s, the sampled limit checks
:mod:`.limit_checks`', the self-collision distances :mod:`.self_collision`'s.
"""
from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._errors import InputError
from ..robot_model.broadphase import lever_arms

__all__ = [
    "POSITION_TOL_RAD",
    "PositionReport",
    "collision_setup",
    "position_report",
]

POSITION_TOL_RAD = 1e-9
"""Slack [rad] before a position counts as outside its limits (rounding only)."""


@dataclass(frozen=True, eq=False)
class PositionReport:
    """Position-limit excursions of a trajectory (reported, never clamped).

    Attributes:
        ok: True when every sample is within ``[lower, upper]`` (+ tolerance).
        below: how far each joint goes below its lower limit (>= 0) [rad], shape (n_joints,).
        above: how far each joint goes above its upper limit (>= 0) [rad], shape (n_joints,).
        violations: number of (frame, joint) samples outside the limits.
        frames: indices of the frames with a violation, sorted.
        joints: names of the joints that leave their limits, in joint order.
    """

    ok: bool
    below: np.ndarray
    above: np.ndarray
    violations: int
    frames: tuple[int, ...]
    joints: tuple[str, ...]

    @property
    def excess_rad(self) -> float:
        """The largest excursion beyond a limit [rad] (0 when within)."""
        return float(max(self.below.max(initial=0.0), self.above.max(initial=0.0)))

    def describe(self) -> str:
        """The violating joints and the largest excursion, e.g. ``"elbow, wrist (0.031 rad)"``."""
        return f"{', '.join(self.joints)} ({self.excess_rad:.3g} rad)" if self.joints else "within limits"


def position_report(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, *, tolerance: float = POSITION_TOL_RAD,
                    joint_names: Sequence[str] | None = None, source: str = "position_report") -> PositionReport:
    """Position-limit excursions of ``q`` (does not clamp).

    Args:
        q: positions [rad], shape (n_frames, n_joints).
        lower, upper: limits [rad], shape (n_joints,).
        tolerance: excursion [rad] still counted as within (a solver sitting on a limit).
        joint_names: names for :attr:`PositionReport.joints` (default ``joint<i>``).
        source: name used in errors.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        raise InputError(source, "q", f"expected shape (n_frames, n_joints), got {q.shape}")
    n = q.shape[1]
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if lo.shape != (n,) or hi.shape != (n,):
        raise InputError(source, "lower/upper", f"expected shape ({n},), got {lo.shape} and {hi.shape}")
    if np.any(lo > hi):
        raise InputError(source, "lower/upper", "a lower limit exceeds its upper limit")
    names = tuple(joint_names) if joint_names is not None else tuple(f"joint{i}" for i in range(n))
    bad = (q < lo - tolerance) | (q > hi + tolerance)
    below = np.maximum(lo - q.min(axis=0, initial=np.inf), 0.0)   # 0 for no frames
    above = np.maximum(q.max(axis=0, initial=-np.inf) - hi, 0.0)
    frames = tuple(int(f) for f in np.flatnonzero(bad.any(axis=1)))
    joints = tuple(names[j] for j in np.flatnonzero(bad.any(axis=0)))
    return PositionReport(not bad.any(), below, above, int(bad.sum()), frames, joints)


# --------------------------------------------------------------------------- self-collision model

_COLLISION_CACHE: dict[tuple, tuple] = {}


def collision_setup(robot, pairs: Sequence[Sequence[str]]) -> tuple:
    """(geometry model with the pairs' geometry pairs, geometry data, model data, broad
    phase or None), cached per (profile hash, pairs): building the convex hulls takes
    ~1 s, adding the pairs ~1 ms, and neither depends on the configuration.

    GJK's warm start from the previous query of a pair (coal's cached guess, on by
    default in Pinocchio's requests) is switched off: with it, a distance depended on
    which configurations had been queried before (by up to ~1e-6 m), so the same
    trajectory could be judged differently in two runs.
    """
    import pinocchio as pin

    from ..robot_model.robot import build_collision_model  # robot imports this module

    key = (robot.profile_hash, tuple(tuple(p) for p in pairs))
    hit = _COLLISION_CACHE.get(key)
    if hit is not None:
        return hit
    geom = build_collision_model(robot)
    geom.removeAllCollisionPairs()
    by_link: dict[str, list[int]] = {}
    for gi, obj in enumerate(geom.geometryObjects):
        by_link.setdefault(robot.model.frames[obj.parentFrame].name, []).append(gi)
    for a, b in pairs:
        for i in by_link.get(a, []):
            for j in by_link.get(b, []):
                geom.addCollisionPair(pin.CollisionPair(i, j))
    gdata = pin.GeometryData(geom)
    with warnings.catch_warnings():      # coal marks the switch deprecated, but it is the only one that acts
        warnings.simplefilter("ignore", DeprecationWarning)
        for request in gdata.distanceRequests:
            request.enable_cached_gjk_guess = False
    hit = (geom, gdata, robot.model.createData(), lever_arms(robot.model, geom, robot._joint_ids))
    _COLLISION_CACHE[key] = hit
    return hit
