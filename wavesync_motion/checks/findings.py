"""Audit findings: one checked quantity (:class:`Finding`) and one run of frames over a limit (:class:`Excursion`).

A finding's status is :data:`OK`, :data:`VIOLATION`, :data:`BINDING` or
:data:`ABLATION` (the last two informative). :func:`limit_findings` measures a
sampled trajectory against the robot's effective limits (position margin, velocity,
acceleration and torque ratios, each with the number of failing frames),
:func:`collision_finding` its smallest self-collision distance, and
:func:`excursions` every limit excursion by joint and run of frames; every audit
(:mod:`~wavesync_motion.checks.audit`) is made of them.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .limit_checks import check_limits, finite_differences
from .self_collision import self_collision_distances

__all__ = ["ABLATION", "BINDING", "OK", "VIOLATION", "Excursion", "Finding", "collision_finding", "excursion_runs",
           "excursions", "finding", "limit_findings", "self_distances", "torque_finding"]

OK, VIOLATION, BINDING, ABLATION = "ok", "VIOLATION", "binding", "ablation"

COLLISION_STRIDE = 2
"""Self-collision distances are evaluated on every 2nd control sample (50 Hz):
positions do not change faster than ~0.03 rad per 20 ms at gesture speeds."""

RATIO_TOL = 1e-9
"""Slack on the <= 1 ratio tests and the rho_C test (rounding only)."""


# --------------------------------------------------------------------------- findings

@dataclasses.dataclass(frozen=True)
class Finding:
    """One checked quantity.

    Attributes:
        subject: clip label, ``"trajectory"``, ``"schedule"`` or a file name.
        case: style case (``"identity"``, ``"happy:high"``, ...), gesture or ``""``.
        check: ``position_margin_rad``, ``velocity_ratio``, ``acceleration_ratio``,
            ``topp_vs_rho_D_s``, ``lower_bound_s``, ``topp_stored_s``,
            ``self_distance_m``, ``crossover``, ``compression``, ``window``, ...
        value: the measured value (unit in the check's name; ratios dimensionless).
        limit: what it is compared with.
        status: ``ok``, ``VIOLATION``, ``binding`` or ``ablation`` (informative).
        where: joint/frame or gesture of the worst sample.
        frames: for a check over sampled frames (limits, self-collision), the number of
            samples that fail it (any joint); None for a check on one number.
    """

    subject: str
    case: str
    check: str
    value: float
    limit: float
    status: str
    where: str = ""
    frames: int | None = None

    @property
    def violated(self) -> bool:
        """True when the finding is a violation (not ok, binding or an ablation)."""
        return self.status == VIOLATION


def finding(subject, case, check, value, limit, ok: bool, where: str = "", soft: str | None = None,
            frames: int | None = None) -> Finding:
    """A :class:`Finding` of ``value`` against ``limit``: :data:`OK` when ``ok``, else ``soft``
    (:data:`BINDING`, :data:`ABLATION`) or :data:`VIOLATION`."""
    return Finding(subject, case, check, float(value), float(limit), OK if ok else (soft or VIOLATION), where,
                   frames)


def limit_findings(robot, t: np.ndarray, q: np.ndarray, subject: str, case: str,
                   suffix: str = "") -> list[Finding]:
    """Position margin, velocity/acceleration ratios and torque ratio of a sampled trajectory."""
    rep = check_limits(t, q, robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit,
                       robot.joint_names)
    margin = np.minimum(q - robot.lower, robot.upper - q)                         # (T, n)
    f_, j_ = np.unravel_index(int(np.argmin(margin)), margin.shape)
    wv = max(rep.joints, key=lambda j: j.velocity_ratio)
    wa = max(rep.joints, key=lambda j: j.acceleration_ratio)
    frames = _failing_frames(robot, t, q)
    return [
        finding(subject, case, "position_margin_rad" + suffix, margin[f_, j_], 0.0, margin[f_, j_] >= -1e-9,
                f"{robot.joint_names[j_]} @ frame {f_}", frames=frames[0]),
        finding(subject, case, "velocity_ratio" + suffix, rep.max_velocity_ratio, 1.0,
                rep.max_velocity_ratio <= 1.0 + RATIO_TOL, f"{wv.name} @ frame {wv.velocity_frame}", frames=frames[1]),
        finding(subject, case, "acceleration_ratio" + suffix, rep.max_acceleration_ratio, 1.0,
                rep.max_acceleration_ratio <= 1.0 + RATIO_TOL, f"{wa.name} @ frame {wa.acceleration_frame}",
                frames=frames[2]),
        torque_finding(robot, t, q, subject, case, suffix),
    ]


def torque_finding(robot, t: np.ndarray, q: np.ndarray, subject: str, case: str, suffix: str = "") -> Finding:
    """Max |tau| / effort limit of a sampled trajectory (RNEA on finite differences,
    :meth:`~wavesync_motion.robot_model.dynamics.TorqueModel.report`): a violation over 1 whether or
    not the profile enforces the limits (``where`` says which)."""
    rep = robot.torque_model.report(t, q)
    if not rep.joint:
        return finding(subject, case, "torque_ratio" + suffix, 0.0, 1.0, True, "no effort limits", frames=0)
    enforced = "enforced" if robot.torque_limited else "reported, not enforced"
    return finding(subject, case, "torque_ratio" + suffix, rep.max_torque_ratio, 1.0,
                   rep.max_torque_ratio <= 1.0 + RATIO_TOL, f"{rep.joint} @ frame {rep.frame} ({enforced})",
                   frames=rep.frames_over)


def _failing_frames(robot, t: np.ndarray, q: np.ndarray) -> tuple[int, int, int]:
    """Samples of ``q`` (shape (T, n) [rad] at times ``t`` [s]) outside a position limit,
    over a velocity limit (intervals) and over an acceleration limit (second
    differences), each counted once whatever the number of joints."""
    pos = (q > robot.upper + 1e-9) | (q < robot.lower - 1e-9)
    vel, acc = finite_differences(t, q)
    over_v = np.abs(vel) / robot.velocity_limit > 1.0 + RATIO_TOL
    over_a = np.abs(acc) / robot.acceleration_limit > 1.0 + RATIO_TOL
    return int(pos.any(axis=1).sum()), int(over_v.any(axis=1).sum()), int(over_a.any(axis=1).sum())


def self_distances(robot, q: np.ndarray, stride: int = COLLISION_STRIDE) -> tuple[np.ndarray, np.ndarray]:
    """(frame indices, minimum self-collision distance [m] at them)."""
    idx = np.arange(0, q.shape[0], stride)
    if idx[-1] != q.shape[0] - 1:
        idx = np.append(idx, q.shape[0] - 1)
    return idx, self_collision_distances(robot, q, stride=stride)


def collision_finding(robot, q: np.ndarray, subject: str, case: str) -> Finding:
    """The smallest self-collision distance [m] of ``q`` (every :data:`COLLISION_STRIDE`-th
    frame and the last), with the number of those frames in collision."""
    idx, d = self_distances(robot, q)
    k = int(np.argmin(d))
    return finding(subject, case, "self_distance_m", d[k], 0.0, d[k] >= 0.0, f"frame {idx[k]}",
                   frames=int(np.sum(d < 0.0)))


# --------------------------------------------------------------------------- excursions (runs of frames)

@dataclasses.dataclass(frozen=True)
class Excursion:
    """A run of consecutive frames where one joint leaves one limit.

    ``first_frame``..``last_frame`` inclusive (velocity frame i = interval [i, i+1],
    acceleration frame i = second difference centred on i); ``worst`` is the largest
    excess (rad beyond the limit for positions, ratio for velocity/acceleration).
    """

    joint: str
    kind: str
    first_frame: int
    last_frame: int
    worst_frame: int
    worst: float


def excursion_runs(mask: np.ndarray, value: np.ndarray, joint: str, kind: str, offset: int = 0) -> list[Excursion]:
    """One :class:`Excursion` per run of consecutive True frames of ``mask``, its worst
    frame the largest ``value`` (frames counted from ``offset``)."""
    out: list[Excursion] = []
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return out
    breaks = np.flatnonzero(np.diff(idx) > 1)
    for seg in np.split(idx, breaks + 1):
        k = seg[int(np.argmax(value[seg]))]
        out.append(Excursion(joint, kind, int(seg[0]) + offset, int(seg[-1]) + offset, int(k) + offset,
                             float(value[k])))
    return out


def excursions(robot, t: np.ndarray, q: np.ndarray) -> list[Excursion]:
    """Every limit excursion of a sampled trajectory, by joint and run of frames."""
    vel, acc = finite_differences(t, q)
    v = np.abs(vel) / robot.velocity_limit
    a = np.abs(acc) / robot.acceleration_limit
    out: list[Excursion] = []
    for j, name in enumerate(robot.joint_names):
        above, below = q[:, j] - robot.upper[j], robot.lower[j] - q[:, j]
        out += excursion_runs(above > 1e-9, above, name, "above_upper")
        out += excursion_runs(below > 1e-9, below, name, "below_lower")
        out += excursion_runs(v[:, j] > 1.0 + RATIO_TOL, v[:, j], name, "velocity")
        out += excursion_runs(a[:, j] > 1.0 + RATIO_TOL, a[:, j], name, "acceleration", offset=1)
    return out
