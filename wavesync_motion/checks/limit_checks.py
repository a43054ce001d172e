"""Limit checks of sampled trajectories: position, velocity, acceleration and jerk ratios.

* :func:`check_limits` -- position, velocity and acceleration (and jerk) ratios of
  a trajectory as sampled at a control rate (times (T,) [s], positions (T, n_joints)
  [rad]), with each joint's worst samples (:class:`LimitReport`, :class:`JointWorst`).
* :func:`finite_differences` -- the velocities and accelerations those ratios are
  taken of: what a position-controlled joint does between two set points.
* :func:`third_differences`, :func:`jerk_ratio` -- joint jerk as a checker computes it
  from ``trajectory.npz``.
* :func:`uniform_scaling_min_duration` -- the shortest duration of a sampled clip
  under *uniform* time scaling (what a DMP's tau does) within the same limits;
  always >= D_TOPP (:mod:`.topp`).

Position excursions alone are :func:`~.joint_limits.position_report`'s.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._errors import InputError
from ..robot_model.joint_limits import position_report

if TYPE_CHECKING:
    from ..robot_model.dynamics import TorqueReport

__all__ = [
    "UNIFORM_BOUND_MARGIN",
    "JointWorst",
    "LimitReport",
    "check_limits",
    "finite_differences",
    "jerk_ratio",
    "limit_vector",
    "third_differences",
    "uniform_scaling_min_duration",
]


def limit_vector(name: str, v, n: int, src: str) -> np.ndarray:
    """Per-joint limits ``v`` as an array of shape (n,) (a scalar: the same for every
    joint), checked positive and finite; ``name`` and ``src`` name them in errors."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise InputError(src, name, f"expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a) & (a > 0)):
        raise InputError(src, name, f"expected positive finite limits, got {a.tolist()}")
    return a


def finite_differences(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity per interval and acceleration per interior frame of a sampled trajectory.

    ``v[i] = (q[i+1] - q[i]) / (t[i+1] - t[i])`` (shape (T-1, n)) is what a
    position-controlled joint does between two set points;
    ``acc[i-1] = (v[i] - v[i-1]) / ((t[i+1] - t[i-1]) / 2)`` (shape (T-2, n)) is
    the second difference at interior frame i (exact for quadratics, any spacing).
    """
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    acc = np.diff(v, axis=0) / (0.5 * (t[2:] - t[:-2]))[:, None] if len(t) > 2 else np.zeros((0, q.shape[1]))
    return v, acc


UNIFORM_BOUND_MARGIN = 0.02
"""Fraction of the velocity/acceleration limits withheld from every uniform-scaling
bound the library and the pipeline compute: a rollout at exactly that bound touches
the limits, and sampled checks of it must not fail by round-off (the library's audit
once flagged a clip at velocity ratio 1 + 1e-8)."""


def uniform_scaling_min_duration(t: np.ndarray, q: np.ndarray, vel_limit: np.ndarray, acc_limit: np.ndarray,
                                 margin: float = 0.0) -> float:
    """Shortest duration in [s] of a sampled clip under uniform time scaling.

    Scaling time by ``c`` scales velocities by ``1/c`` and accelerations by
    ``1/c**2``, so the clip of duration ``D`` stays within the limits iff
    ``D' >= D * max(max|v|/v_lim, sqrt(max|a|/a_lim))``.  Uses the finite
    differences of :func:`check_limits`.

    Args:
        t: sample times in [s], shape (T,), strictly increasing.
        q: joint positions in [rad], shape (T, n_joints).
        vel_limit: [rad/s], shape (n_joints,).
        acc_limit: [rad/s^2], shape (n_joints,).
        margin: fraction of the limits withheld, in [0, 1).
    """
    t, q = _check_tq(t, q, "uniform_scaling_min_duration")
    n = q.shape[1]
    v_lim = limit_vector("vel_limit", vel_limit, n, "uniform_scaling_min_duration") * (1.0 - margin)
    a_lim = limit_vector("acc_limit", acc_limit, n, "uniform_scaling_min_duration") * (1.0 - margin)
    v, acc = finite_differences(t, q)
    rv = float(np.max(np.abs(v) / v_lim, initial=0.0))
    ra = float(np.max(np.abs(acc) / a_lim, initial=0.0))
    return float((t[-1] - t[0]) * max(rv, np.sqrt(ra)))


@dataclass(frozen=True)
class JointWorst:
    """Worst samples of one joint.

    ``velocity_frame`` i refers to the interval [i, i+1]; ``acceleration_frame``
    i to the second difference centred on frame i; ``position_frame`` to the
    frame with the largest excursion beyond a limit (``position_excess_rad`` <= 0
    when the joint never leaves its limits: then it is the smallest clearance).
    """

    joint: int
    name: str
    velocity_ratio: float
    velocity_frame: int
    acceleration_ratio: float
    acceleration_frame: int
    position_excess_rad: float
    position_frame: int


@dataclass(frozen=True)
class LimitReport:
    """Limit check of a sampled trajectory (see :func:`check_limits`)."""

    max_velocity_ratio: float
    max_acceleration_ratio: float
    position_violations: int
    joints: tuple[JointWorst, ...]
    max_jerk_ratio: float | None = None
    torque: TorqueReport | None = None

    @property
    def max_torque_ratio(self) -> float | None:
        """Max |tau| / effort limit (:class:`~.dynamics.TorqueReport`), None when not checked."""
        return None if self.torque is None else self.torque.max_torque_ratio

    @property
    def ok(self) -> bool:
        """True when every ratio is <= 1 and no position leaves its limits (jerk, torque: when checked)."""
        return self.max_velocity_ratio <= 1.0 and self.max_acceleration_ratio <= 1.0 \
            and self.position_violations == 0 and (self.max_jerk_ratio is None or self.max_jerk_ratio <= 1.0) \
            and (self.torque is None or self.torque.ok)

    def worst_joint(self) -> JointWorst:
        """The joint with the largest velocity or acceleration ratio."""
        return max(self.joints, key=lambda j: max(j.velocity_ratio, j.acceleration_ratio))


def _check_tq(t, q, src: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise InputError(src, "t", f"expected shape (T >= 2,), got {t.shape}")
    if q.ndim != 2 or q.shape[0] != t.shape[0]:
        raise InputError(src, "q", f"expected shape ({t.shape[0]}, n_joints), got {q.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InputError(src, "q", "contains non-finite values")
    if np.any(np.diff(t) <= 0):
        raise InputError(src, "t", "sample times must be strictly increasing")
    return t, q


def third_differences(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Joint jerk as a checker computes it from ``trajectory.npz``: ``Δ³q / h³`` [rad/s^3].

    On uniformly spaced samples the third difference is a weighted mean of the true
    jerk over three steps (a B-spline kernel), so it never exceeds the true peak jerk.

    Args:
        t: sample times [s], shape (T,), uniformly spaced (the mean step is used).
        q: positions [rad], shape (T, n_joints).

    Returns:
        shape (T - 3, n_joints) (empty for fewer than 4 samples).
    """
    q = np.asarray(q, dtype=float)
    if len(t) < 4:
        return np.zeros((0, q.shape[1] if q.ndim == 2 else 1))
    h = (float(t[-1]) - float(t[0])) / (len(t) - 1)
    return np.diff(q, 3, axis=0) / h ** 3


def jerk_ratio(t: np.ndarray, q: np.ndarray, jerk: np.ndarray) -> float:
    """Largest |third difference| / jerk limit over joints and samples (:func:`third_differences`).

    Args:
        t: sample times [s], shape (T,), uniformly spaced.
        q: positions [rad], shape (T, n_joints).
        jerk: jerk limits [rad/s^3], shape (n_joints,).
    """
    d3 = third_differences(t, q)
    return float(np.max(np.abs(d3) / np.asarray(jerk, dtype=float), initial=0.0))


def check_limits(t: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 vel: np.ndarray, acc: np.ndarray, joint_names: tuple[str, ...] | None = None,
                 jerk: np.ndarray | None = None) -> LimitReport:
    """Position, velocity, acceleration (and jerk) ratios of a sampled joint trajectory.

    Args:
        t: sample times in [s], shape (T,), strictly increasing (any spacing).
        q: joint positions in [rad], shape (T, n_joints).
        lower, upper: position limits in [rad], shape (n_joints,).
        vel: velocity limits in [rad/s], shape (n_joints,).
        acc: acceleration limits in [rad/s^2], shape (n_joints,).
        joint_names: optional names, length n_joints.
        jerk: jerk limits in [rad/s^3], shape (n_joints,), or None (not checked);
            third differences on uniformly spaced samples (:func:`jerk_ratio`).

    Returns:
        A :class:`LimitReport`: maximum |v|/v_lim and |a|/a_lim over all joints
        and samples (finite differences, see :func:`finite_differences`), the number of
        (frame, joint) samples outside [lower, upper], and per-joint worst values.
    """
    src = "check_limits"
    t, q = _check_tq(t, q, src)
    n = q.shape[1]
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if lo.shape != (n,) or hi.shape != (n,):
        raise InputError(src, "lower/upper", f"expected shape ({n},), got {lo.shape} and {hi.shape}")
    if np.any(lo > hi):
        raise InputError(src, "lower/upper", "a lower limit exceeds its upper limit")
    v_lim = limit_vector("vel", vel, n, src)
    a_lim = limit_vector("acc", acc, n, src)
    names = tuple(joint_names) if joint_names is not None else tuple(f"joint{i}" for i in range(n))
    if len(names) != n:
        raise InputError(src, "joint_names", f"expected {n} names, got {len(names)}")

    v, a = finite_differences(t, q)
    rv = np.abs(v) / v_lim                                    # (T-1, n)
    ra = np.abs(a) / a_lim if len(a) else np.zeros((1, n))    # (T-2, n)
    excess = np.maximum(q - hi, lo - q)                       # > 0 outside the limits
    viol = position_report(q, lo, hi, source=src).violations

    iv, ia, ip = rv.argmax(0), ra.argmax(0), excess.argmax(0)
    cols = np.arange(n)
    joints = tuple(
        JointWorst(joint=int(i), name=names[i],
                   velocity_ratio=float(rv[iv[i], i]), velocity_frame=int(iv[i]),
                   acceleration_ratio=float(ra[ia[i], i]), acceleration_frame=int(ia[i]) + 1 if len(a) else 0,
                   position_excess_rad=float(excess[ip[i], i]), position_frame=int(ip[i]))
        for i in cols)
    rj = None if jerk is None else jerk_ratio(t, q, limit_vector("jerk", jerk, n, src))
    return LimitReport(max_velocity_ratio=float(rv.max()), max_acceleration_ratio=float(ra.max()),
                       position_violations=viol, joints=joints, max_jerk_ratio=rj)
