"""The pipeline's audit of a composed dialogue (``audit.json``): limits, self-collision
distances, crossover (Eq. 8) and compression (Eq. 7) rules.

:func:`audit_composition` reads the composer's final limit report, measures the
smallest self-collision distance [m] of the trajectory (convex hulls; every
``stride``-th sample) and the joint torques (RNEA) where the composer did not, and
counts the played gestures that break the scheduler's rules; :class:`Audit` holds
the numbers and says whether they are ``ok``.
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..checks.limit_checks import jerk_ratio
from ..checks.self_collision import min_self_distance
from ..planning.composition.composer import Composition
from ..planning.pulses import crossover_height

__all__ = [
    "COLLISION_STRIDE",
    "MIN_SELF_DISTANCE_M",
    "Audit",
    "audit_composition",
    "crossover_violations",
]

MIN_SELF_DISTANCE_M = 0.0
"""An audit is ``ok`` only if the convex hulls of the collision pairs never
interpenetrate (distance >= 0 m); the hulls already enclose the meshes."""

COLLISION_STRIDE = 1
"""Self-distances are computed on every ``COLLISION_STRIDE``-th sample (1 = all:
~0.06 ms per sample on the G1's 122 pairs, ~35 ms for scene S2 at 100 Hz)."""

CROSSOVER_TOL = 1e-6
"""Slack on rho_C when counting crossover violations (the scheduler's own margin is 1 ns)."""

COMPRESSION_TOL_S = 1e-9
"""Slack [s] on the lower bound when counting compression violations."""


@dataclass(frozen=True)
class Audit:
    """Feasibility and scheduling audit of a composed dialogue (``audit.json``).

    Attributes:
        max_velocity_ratio: max |v| / v_lim over joints and samples (finite differences).
        max_acceleration_ratio: max |a| / a_lim (second differences).
        position_limit_violations: (sample, joint) pairs outside the position limits.
        min_self_distance_m: smallest self-collision distance [m] (convex hulls).
        crossover_violations: consecutive played gestures whose crossover height
            exceeds rho_C (Eq. 8).
        compression_violations: gestures shorter than their lower bound L_j (Eq. 7).
        self_distance_stride: every how many samples the distance was evaluated.
        max_jerk_ratio: max |third difference| / the robot's jerk limit, per joint and
            sample (NaN without a robot); reported in every mode.
        jerk_limited: the mode plans within the jerk limits (``fluent``); only then
            does ``max_jerk_ratio`` enter ``ok`` (the paper's modes know no jerk limit).
        max_torque_ratio: max |tau| / effort limit over joints and samples (RNEA,
            :mod:`.dynamics`; NaN without a robot, 0 when no joint has an effort limit).
        torque_joint: the joint where it peaks ("" when none).
        torque_time_s: the time of the peak [s] (NaN when none).
        torque_limited: the robot's effort limits are enforced
            (:attr:`~.model.Robot.torque_limited`); only then does
            ``max_torque_ratio`` enter ``ok``.
        ok: all limits respected, no penetration, no crossover or compression violation.
    """

    max_velocity_ratio: float
    max_acceleration_ratio: float
    position_limit_violations: int
    min_self_distance_m: float
    crossover_violations: int
    compression_violations: int
    self_distance_stride: int = 1
    max_jerk_ratio: float = math.nan
    jerk_limited: bool = False
    max_torque_ratio: float = math.nan
    torque_joint: str = ""
    torque_time_s: float = math.nan
    torque_limited: bool = False

    @property
    def limits_ok(self) -> bool:
        """Velocity, acceleration and position limits (and jerk, when jerk-limited, and
        torque, when torque-limited) respected."""
        return self.max_velocity_ratio <= 1.0 and self.max_acceleration_ratio <= 1.0 \
            and self.position_limit_violations == 0 and not (self.jerk_limited and not self.max_jerk_ratio <= 1.0) \
            and not (self.torque_limited and not self.max_torque_ratio <= 1.0)

    @property
    def ok(self) -> bool:
        """See the class docstring."""
        return self.limits_ok and self.min_self_distance_m >= MIN_SELF_DISTANCE_M \
            and self.crossover_violations == 0 and self.compression_violations == 0

    def to_json(self) -> dict[str, Any]:
        """The ``audit.json`` object."""
        d = self.min_self_distance_m
        return {
            "max_velocity_ratio": self.max_velocity_ratio,
            "max_acceleration_ratio": self.max_acceleration_ratio,
            "position_limit_violations": self.position_limit_violations,
            "min_self_distance_m": d if math.isfinite(d) else None,
            "crossover_violations": self.crossover_violations,
            "compression_violations": self.compression_violations,
            "self_distance_stride": self.self_distance_stride,
            "max_jerk_ratio": self.max_jerk_ratio if math.isfinite(self.max_jerk_ratio) else None,
            "jerk_limited": self.jerk_limited,
            "max_torque_ratio": self.max_torque_ratio if math.isfinite(self.max_torque_ratio) else None,
            "torque_joint": self.torque_joint or None,
            "torque_time_s": self.torque_time_s if math.isfinite(self.torque_time_s) else None,
            "torque_limited": self.torque_limited,
            "ok": self.ok,
        }


def crossover_violations(comp: Composition) -> list[int]:
    """Played gestures (plan indices) whose crossover with the previous played one breaks
    rho_C (Eq. 8).

    ``fluent``: a co-articulated pair may overlap beyond rho_C; the rule then holds on
    the played windows, where both pulses reach over the shared transition: the time
    between the windows may take at most
    :attr:`~.schedule_types.SchedulerParams.coarticulation_fraction` of the peak gap.
    """
    plan = comp.plan
    played = [(j, w) for j, w in enumerate(comp.windows) if w is not None]
    rho_c = plan.params.rho_C
    out = []
    for (ia, wa), (ib, wb) in zip(played[:-1], played[1:]):
        a, b = plan.gestures[ia], plan.gestures[ib]
        if crossover_height(a.peak_s, a.fall_s, b.peak_s, b.rise_s) <= rho_c + CROSSOVER_TOL:
            continue
        gap = b.peak_s - a.peak_s
        if plan.params.mode == "fluent" and gap > 0 and \
                wb[0] - wa[1] <= plan.params.coarticulation_fraction * gap + CROSSOVER_TOL:
            continue
        out.append(ib)
    return out


def audit_composition(comp: Composition, robot=None, *, stride: int = COLLISION_STRIDE,
                      distances: dict | None = None,
                      self_distance: Callable[[np.ndarray], float] | None = None) -> Audit:
    """Audit a composition: its limit report, self-distances (with ``robot``) and
    the plan's crossover (Eq. 8) and compression (Eq. 7) rules over played gestures.

    ``distances``: a dict (e.g. :attr:`~.cache.ComposeCache.distances`) of the
    smallest self-distance [m] and the torque report by the trajectory's exact samples
    (and the robot and ``stride``), read and filled: both are pure functions of them.
    ``self_distance``: ``q (T, n_joints) -> float``, computing exactly what
    :func:`~.self_collision.min_self_distance` of every sample does, in its own way (the
    streaming planner's splits the samples with its look-ahead helper); for
    ``stride`` 1 only."""
    rep = comp.report
    tr = comp.trajectory
    digest = b""
    if robot is not None and distances is not None:
        h = hashlib.blake2b(robot.profile_hash.encode(), digest_size=16)
        for a in (tr.t, tr.q, tr.qd, tr.qdd):
            a = np.ascontiguousarray(a if a is not None else np.zeros(0), dtype=float)
            h.update(repr(a.shape).encode() + a.tobytes())
        digest = h.digest()
    def smallest() -> float:
        if self_distance is not None and int(stride) == 1:
            return float(self_distance(np.asarray(tr.q)))
        return min_self_distance(robot, tr.q, stride=stride)

    if robot is None:
        dmin = math.inf
    elif distances is None:
        dmin = smallest()
    else:
        if ("distance", int(stride), digest) not in distances:
            distances["distance", int(stride), digest] = smallest()
        dmin = distances["distance", int(stride), digest]
    if rep.max_jerk_ratio is not None:      # jerk-limited: the composer's final check measured it
        rj = rep.max_jerk_ratio
    else:
        rj = jerk_ratio(np.asarray(tr.t), np.asarray(tr.q), robot.jerk_limit) if robot is not None else math.nan
    plan = comp.plan
    xv = len(crossover_violations(comp))
    cv = sum(1 for g in plan.gestures if g.duration_s < g.lower_bound_s - COMPRESSION_TOL_S)
    torque = rep.torque                     # torque-limited: the composer's final check measured it
    if torque is None and robot is not None:
        if distances is None:
            torque = robot.torque_model.report(tr.t, tr.q, tr.qd, tr.qdd)
        else:
            if ("torque", digest) not in distances:
                distances["torque", digest] = robot.torque_model.report(tr.t, tr.q, tr.qd, tr.qdd)
            torque = distances["torque", digest]
    audit = Audit(rep.max_velocity_ratio, rep.max_acceleration_ratio, rep.position_violations, dmin, xv, cv,
                  int(stride), rj, rep.max_jerk_ratio is not None)
    if torque is None:
        return audit
    return replace(audit, max_torque_ratio=torque.max_torque_ratio, torque_joint=torque.joint,
                   torque_time_s=torque.time_s, torque_limited=rep.torque is not None)
