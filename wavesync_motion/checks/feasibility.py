"""Kinematic feasibility: TOPP-RA minimum durations and limit checks of sampled trajectories.

* :func:`topp_min_duration` -- the shortest time in which a joint path can be
  traversed under velocity and acceleration limits (TOPP-RA, time-optimal path
  parametrization by reachability analysis).  This is D_TOPP of the scheduler's
  lower bound L_j = max(rho_D * D0_j, D_TOPP,j).
* :func:`uniform_scaling_min_duration` -- the shortest duration of the same clip
  under *uniform* time scaling (what a DMP's tau does); always >= D_TOPP.
* :func:`check_limits` -- position, velocity and acceleration ratios of a
  trajectory as sampled at a control rate.
* :func:`self_collision_distances` -- minimum self-collision distance per frame
  (convex hulls, coal through Pinocchio's geometry model).

TOPP-RA (``toppra``) is imported where used; its ``None`` results become a typed
:class:`ToppraError` carrying the return code.
"""
from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._errors import InfeasibleGesture, InputError
from .._parallel import MIN_ITEMS_PER_WORKER, fork_map, workers
from ..robot_model.broadphase import lever_arms
from ..robot_model.collision import build_collision_model
from ..robot_model.joint_limits import position_report

if TYPE_CHECKING:
    from ..robot_model.dynamics import TorqueModel, TorqueReport

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_LIMIT_MARGIN",
    "JointWorst",
    "LimitReport",
    "ToppraError",
    "ToppraFailure",
    "check_limits",
    "jerk_ratio",
    "min_self_distance",
    "self_collision_clear",
    "third_differences",
    "self_collision_distances",
    "topp_min_duration",
    "uniform_scaling_min_duration",
]

DEFAULT_LIMIT_MARGIN = 0.2
"""Fraction of the velocity and acceleration limits withheld from TOPP-RA.

TOPP-RA enforces the acceleration limit only at its grid points; between them
the resampled trajectory overshoots by 4-17 % (measured on 7-joint gestures), so
planning at 80 % of the limits keeps the result below 1.17 * 0.8 = 0.94 of them."""

TOPP_GRIDPOINTS_MIN = 100
"""Minimum number of TOPP-RA grid points (toppra's own default)."""

TOPP_GRID_MAX_ERR = 1e-3
"""toppra's interpolation-error threshold [rad] when it proposes grid points."""

STATIC_PATH_TOL_RAD = 1e-3
"""A path whose every joint stays within this [rad] of its start is near-static.

TOPP-RA reports ``FailUncontrollable`` on such paths (probe: a 0.3 mrad bump on 7
joints fails, a 1 mrad bump succeeds); they are answered without the solver by
the analytic lower bound ``max_j max(e_j / v_j, sqrt(2 e_j / a_j))`` of the
largest excursions e_j (reaching e_j from rest), which is below 0.05 s at 1 mrad
under gesture-scale limits -- far below any rho_D * D0."""

class ToppraFailure(InfeasibleGesture):
    """TOPP-RA failed to parametrize a gesture's path.

    Args:
        label: the gesture's label.
        return_code: the name of toppra's ``ParameterizationReturnCode``
            (``"FailUncontrollable"``, ``"ErrForwardPassFail"``, ...).
        detail: what was attempted.
    """

    def __init__(self, label: str, return_code: str, detail: str = ""):
        self.return_code = return_code
        super().__init__(label, f"TOPP-RA returned {return_code}" + (f" ({detail})" if detail else ""))


#: The earlier name of :class:`ToppraFailure` (it read like toppra's own exception).
ToppraError = ToppraFailure


def _limits(name: str, v, n: int, src: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise InputError(src, name, f"expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a) & (a > 0)):
        raise InputError(src, name, f"expected positive finite limits, got {a.tolist()}")
    return a


#: A waypoint that moves less than this fraction of the path's largest step from the
#: last kept waypoint belongs to a hold and is dropped (see :func:`hold_free_parameter`).
HOLD_STEP_FRACTION = 1e-2


def hold_free_parameter(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints and path parameter for TOPP-RA, with the holds of a gesture removed.

    A gesture often pauses (a hold at the stroke): there, with a time-uniform
    parameter, dq/ds and d²q/ds² vanish together and TOPP-RA reports
    ``FailUncontrollable``. A minimum-time parametrization never holds, so the
    geometric path without the hold has the same minimum time. Waypoints closer than
    :data:`HOLD_STEP_FRACTION` of the largest step to the last kept one are dropped;
    the parameter stays proportional to the original index (time), normalized to
    [0, 1], so a reversal (a beat's turnaround) is kept as it is.

    Args:
        q: waypoints, shape (n_points, n_joints) [rad], uniformly spaced in time.

    Returns:
        ``(q_kept, s)``: shapes (k, n_joints) and (k,), k >= 3.
    """
    step = np.linalg.norm(np.diff(q, axis=0), axis=1)
    tol = HOLD_STEP_FRACTION * float(step.max(initial=0.0))
    kept = [0]
    for i in range(1, q.shape[0] - 1):
        if np.linalg.norm(q[i] - q[kept[-1]]) > tol:
            kept.append(i)
    kept.append(q.shape[0] - 1)
    idx = np.array(kept)
    if idx.size < 3:  # a straight segment: a midpoint for the spline
        return np.vstack([q[0], 0.5 * (q[0] + q[-1]), q[-1]]), np.array([0.0, 0.5, 1.0])
    return q[idx], idx / idx[-1]


def topp_min_duration(q_path: np.ndarray, vel_limit: np.ndarray, acc_limit: np.ndarray,
                      margin: float = DEFAULT_LIMIT_MARGIN, label: str = "gesture",
                      gridpoints: int = TOPP_GRIDPOINTS_MIN, torque: TorqueModel | None = None) -> float:
    """Minimum traversal time in [s] of a joint path, at rest at both ends.

    Args:
        q_path: waypoints of the path in [rad], shape (n_points, n_joints), in
            path order (e.g. a clip's frames); parametrized uniformly in [0, 1]
            and interpolated by a cubic spline.
        vel_limit: effective joint velocity limits in [rad/s], shape (n_joints,)
            (or a scalar for all joints).
        acc_limit: effective joint acceleration limits in [rad/s^2], shape (n_joints,).
        margin: fraction of both limits withheld, in [0, 1) (see
            :data:`DEFAULT_LIMIT_MARGIN`).
        label: the gesture's label, for errors.
        gridpoints: minimum number of TOPP-RA grid points.
        torque: the robot's :class:`~.dynamics.TorqueModel` to bound the joint
            torques too (:func:`torque_bound`), or None (kinematic limits only).

    Returns:
        The duration in [s]; for a near-static path (:data:`STATIC_PATH_TOL_RAD`)
        the analytic lower bound described there (0.0 for a static one).

    Raises:
        InputError: malformed path or limits.
        ToppraError: TOPP-RA could not parametrize the path (with its return code).
        InfeasibleGesture: with ``torque``, gravity alone exceeds an effort limit
            somewhere on the path (no duration fits).
    """
    src = f"topp_min_duration({label})"
    q = np.asarray(q_path, dtype=float)
    if q.ndim != 2 or q.shape[0] < 2 or q.shape[1] < 1:
        raise InputError(src, "q_path", f"expected shape (n_points >= 2, n_joints >= 1), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError(src, "q_path", "contains non-finite values")
    if not 0.0 <= margin < 1.0:
        raise InputError(src, "margin", f"expected a fraction in [0, 1), got {margin!r}")
    n = q.shape[1]
    v = _limits("vel_limit", vel_limit, n, src) * (1.0 - margin)
    a = _limits("acc_limit", acc_limit, n, src) * (1.0 - margin)
    if torque is not None:
        _check_gravity(torque, q, label)
    excursion = np.max(np.abs(q - q[0]), axis=0)                       # (n_joints,)
    if float(excursion.max()) < STATIC_PATH_TOL_RAD:
        return float(np.max(np.maximum(excursion / v, np.sqrt(2.0 * excursion / a))))

    t0 = time.perf_counter()
    last: ToppraFailure | None = None
    for waypoints in _topp_attempts(q):
        try:
            duration = _topp_once(waypoints, v, a, label, gridpoints, torque, margin)
            break
        except ToppraFailure as exc:
            if exc.return_code != "FailUncontrollable":
                raise
            last = exc
    else:
        assert last is not None
        raise last
    logger.debug("TOPP-RA %s: %.3f s in %.1f ms", label, duration, 1e3 * (time.perf_counter() - t0))
    return duration


#: Resampling factors of the waypoints tried after a ``FailUncontrollable``: the
#: original waypoints first, then the same time-uniform path at about 2x and 4x the
#: points (a cubic spline through the originals, which it contains).
TOPP_RESAMPLE_FACTORS = (1, 2, 4)


def _topp_attempts(q: np.ndarray) -> Iterator[np.ndarray]:
    """The original waypoints, then denser samplings of the same time-uniform path.

    TOPP-RA's ``FailUncontrollable`` on a path that a slow traversal clearly follows
    (velocity and acceleration boxes only, at rest at both ends) is numerical: it
    comes from how the holds and the grid fall on the waypoints, and the same path
    at another sampling goes through (a TALOS clip failed at 73 waypoints and gave
    2.59 s at 74). Each attempt is deterministic, so the result is too.
    """
    from scipy.interpolate import CubicSpline

    n = q.shape[0]
    spline = None
    for factor in TOPP_RESAMPLE_FACTORS:
        if factor == 1:
            yield q
            continue
        spline = spline or CubicSpline(np.arange(n, dtype=float), q, axis=0)
        yield spline(np.linspace(0.0, n - 1.0, factor * (n - 1) + 1))


TORQUE_CHECK_SAMPLES = 200
"""Samples of a kinematic TOPP-RA solution at which its torques are checked before the
torque constraint is added (see :func:`topp_min_duration`)."""


def _check_gravity(torque: TorqueModel, q: np.ndarray, label: str) -> None:
    """Raise :class:`InfeasibleGesture` when holding a waypoint of ``q`` (shape (K, n))
    still needs more than an effort limit: no duration makes that path feasible."""
    torque.check_gravity(torque.gravity_torques(q), label,
                         lambda k, j: f" ({torque.limit[j]:g} N·m) at waypoint {k}")


def _torque_constraint(torque: TorqueModel, q: np.ndarray, margin: float):
    """TOPP-RA's torque constraint (``JointTorqueConstraint``) on the joints with an
    effort limit, its coefficients computed for all grid points at once
    (:meth:`~.dynamics.TorqueModel.path_coefficients`) instead of three Python calls of
    an inverse-dynamics callback per grid point. The limits are
    :meth:`~.dynamics.TorqueModel.planning_limit` of the path ``q`` (shape (K, n)): the
    room above its gravity torques less ``margin``."""
    import toppra.constraint as constraint

    m = torque.limited
    lim = torque.planning_limit(torque.gravity_torques(q), margin)[m]
    n = torque.n_joints

    class _VectorizedTorque(constraint.JointTorqueConstraint):
        def compute_constraint_params(self, path, gridpoints):
            a, b, c = torque.path_coefficients(path(gridpoints), path(gridpoints, 1), path(gridpoints, 2))
            F = np.vstack([np.eye(len(m)), -np.eye(len(m))])
            return a[:, m], b[:, m], c[:, m], F, np.concatenate([lim, lim]), None, None

    return _VectorizedTorque(None, np.column_stack([-np.full(n, np.inf), np.full(n, np.inf)]), np.zeros(n))


def _torque_over(torque: TorqueModel, traj, margin: float) -> bool:
    """Do the torques of a TOPP-RA trajectory exceed the planning limits
    (:meth:`~.dynamics.TorqueModel.planning_limit`)?"""
    ts = np.linspace(0.0, float(traj.duration), TORQUE_CHECK_SAMPLES)
    q = traj(ts)
    tau = torque.torques(q, traj(ts, 1), traj(ts, 2))
    return bool(np.any(np.abs(tau) > torque.planning_limit(torque.gravity_torques(q), margin)))


def _topp_once(q: np.ndarray, v: np.ndarray, a: np.ndarray, label: str, gridpoints: int,
               torque: TorqueModel | None = None, margin: float = DEFAULT_LIMIT_MARGIN) -> float:
    """One TOPP-RA solve of the waypoints ``q`` (shape (n_points, n_joints)) at rest at
    both ends, under joint velocity / acceleration boxes ``v``, ``a`` (shape (n_joints,)).

    With ``torque``: the kinematic solution first; only when its torques exceed the
    limits (less ``margin``) is it solved again with the torque constraint added. The
    bound is the larger of the two, and a path on which torque does not bind gets
    exactly the kinematic answer."""
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    n = q.shape[1]
    q, ss = hold_free_parameter(q)
    kinematic = [constraint.JointVelocityConstraint(np.column_stack([-v, v])),
                 constraint.JointAccelerationConstraint(np.column_stack([-a, a]))]
    try:
        path = toppra.SplineInterpolator(ss, q)
        instance = algo.TOPPRA(kinematic, path, parametrizer="ParametrizeConstAccel",
                               gridpt_max_err_threshold=TOPP_GRID_MAX_ERR, gridpt_min_nb_points=gridpoints)
        traj = instance.compute_trajectory(0.0, 0.0)
        if traj is not None and torque is not None and len(torque.limited) and _torque_over(torque, traj, margin):
            instance = algo.TOPPRA(kinematic + [_torque_constraint(torque, q, margin)], path,
                                   parametrizer="ParametrizeConstAccel",
                                   gridpt_max_err_threshold=TOPP_GRID_MAX_ERR, gridpt_min_nb_points=gridpoints)
            traj = instance.compute_trajectory(0.0, 0.0)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:   # toppra's own failures
        raise ToppraFailure(label, "ErrUnknown", f"{type(exc).__name__}: {exc}") from exc
    if traj is None:
        code = instance.problem_data.return_code
        raise ToppraFailure(label, getattr(code, "name", str(code)), f"{n} joints, {q.shape[0]} waypoints")
    duration = float(traj.duration)
    if not np.isfinite(duration) or duration <= 0:
        raise ToppraFailure(label, "ErrUnknown", f"non-positive duration {duration!r}")
    return duration


def _differences(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    v_lim = _limits("vel_limit", vel_limit, n, "uniform_scaling_min_duration") * (1.0 - margin)
    a_lim = _limits("acc_limit", acc_limit, n, "uniform_scaling_min_duration") * (1.0 - margin)
    v, acc = _differences(t, q)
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
        and samples (finite differences, see ``_differences``), the number of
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
    v_lim = _limits("vel", vel, n, src)
    a_lim = _limits("acc", acc, n, src)
    names = tuple(joint_names) if joint_names is not None else tuple(f"joint{i}" for i in range(n))
    if len(names) != n:
        raise InputError(src, "joint_names", f"expected {n} names, got {len(names)}")

    v, a = _differences(t, q)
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
    rj = None if jerk is None else jerk_ratio(t, q, _limits("jerk", jerk, n, src))
    return LimitReport(max_velocity_ratio=float(rv.max()), max_acceleration_ratio=float(ra.max()),
                       position_violations=viol, joints=joints, max_jerk_ratio=rj)


# --------------------------------------------------------------------------- self-collision
# Pinocchio is imported inside these functions, never at module top, so that the
# scheduler and the limit checks stay importable without it.

_COLLISION_CACHE: dict[tuple, tuple] = {}

_PARALLEL_MIN_FRAMES = 8192
"""Frames from which :func:`self_collision_distances` splits the work over forked
workers (an audit of a long dialogue; shorter checks are not worth a fork)."""

_DENSE_QUERY_FRACTION = 0.3
"""When more than this fraction of a frame's pairs need an exact distance, all are
queried in one Pinocchio call (its C++ loop beats a Python loop over most pairs)."""


def _collision_setup(robot, pairs: Sequence[Sequence[str]]) -> tuple:
    """(geometry model with the pairs' geometry pairs, geometry data, model data, broad
    phase or None), cached per (profile hash, pairs): building the convex hulls takes
    ~1 s, adding the pairs ~1 ms, and neither depends on the configuration.

    GJK's warm start from the previous query of a pair (coal's cached guess, on by
    default in Pinocchio's requests) is switched off: with it, a distance depended on
    which configurations had been queried before (by up to ~1e-6 m), so the same
    trajectory could be judged differently in two runs.
    """
    import pinocchio as pin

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


def self_collision_distances(robot, q: np.ndarray, pairs=None, stride: int = 1, *,
                             exact_below: float | None = None) -> np.ndarray:
    """Minimum self-collision distance per frame of a joint trajectory.

    Distances between the convex hulls of the robot's collision geometry (coal,
    through Pinocchio's ``GeometryModel``) over the curated link pairs, the geometry
    model and its pairs built once per robot and pair set (the retargeting report
    and the audits call this one function). A pair is queried again only when a
    bound on how far it can have moved since its last query (:mod:`.broadphase`)
    lets it come closer than the best distance found in the frame: the result is
    the minimum over all pairs, bit for bit, at a fraction of the queries on
    smooth trajectories.

    Args:
        robot: a :class:`~.robot.Robot`.
        q: controlled joint angles in [rad], shape (n_frames, n_joints) (or (n_joints,)).
        pairs: link-name pairs (default: ``robot.collision_pairs``).
        stride: evaluate every ``stride``-th frame only (the first and the last
            always); >= 1.
        exact_below: a distance [m] under which results must be exact, or None
            (always exact). A frame whose distance is at least ``exact_below`` may
            report any lower bound of it that is itself >= ``exact_below`` (the
            pairs the motion bounds prove clear are not queried): for checks of a
            clearance, which only ask whether the minimum reaches it.

    Returns:
        shape (n_evaluated,) [m]: ``q[::stride]`` plus the last frame when it is not
        on the stride; negative values are penetrations; ``inf`` without pairs.
    """
    import pinocchio as pin

    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.ndim != 2 or q.shape[1] != robot.n_joints:
        raise InputError("self_collision_distances", "q", f"expected shape (n_frames, {robot.n_joints}), got {q.shape}")
    if int(stride) != stride or stride < 1:
        raise InputError("self_collision_distances", "stride", f"expected an integer >= 1, got {stride!r}")
    idx = np.arange(0, q.shape[0], int(stride))
    if idx.size and idx[-1] != q.shape[0] - 1:
        idx = np.append(idx, q.shape[0] - 1)
    pairs = robot.collision_pairs if pairs is None else pairs
    geom, gdata, data, lever = _collision_setup(robot, pairs)
    if not geom.collisionPairs:
        return np.full(idx.size, np.inf)
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (idx.size, 1))
    q_full[:, robot.q_index] = q[idx]
    out = np.empty(idx.size)
    results = gdata.distanceResults
    if lever is None:          # no motion bounds for this model: every pair, every frame
        for k in range(idx.size):
            i_min = pin.computeDistances(robot.model, data, geom, gdata, q_full[k])  # index of the closest pair
            out[k] = results[i_min].min_distance
        return out
    ceiling = np.inf if exact_below is None else float(exact_below)
    qs = q[idx]
    n_workers = workers()
    if idx.size < _PARALLEL_MIN_FRAMES or n_workers < 2:
        return _bounded_distances(robot, geom, gdata, data, lever, qs, q_full, ceiling)
    # a long trajectory (an audit): chunks in forked workers; distances are history-free,
    # so the result is the serial one
    n_chunks = MIN_ITEMS_PER_WORKER * n_workers
    cuts = np.linspace(0, idx.size, n_chunks + 1).round().astype(int)
    parts = fork_map(lambda c: _bounded_distances(robot, geom, gdata, data, lever, qs[cuts[c]:cuts[c + 1]],
                                                  q_full[cuts[c]:cuts[c + 1]], ceiling), n_chunks)
    return np.concatenate(parts)


def self_collision_clear(robot, q: np.ndarray, margin_m: float, pairs=None) -> tuple[bool, float]:
    """Whether every frame of ``q`` keeps ``margin_m`` of self-collision clearance, and a
    distance [m] that shows it: exactly ``min(self_collision_distances(robot, q, pairs,
    exact_below=margin_m)) >= margin_m``, but it stops at the first frame that comes
    closer (a clearance check only asks yes or no, and half of a bisection's candidates
    fail).

    Args:
        robot: a :class:`~.robot.Robot`.
        q: controlled joint angles in [rad], shape (n_frames, n_joints).
        margin_m: the clearance [m].
        pairs: link-name pairs (default: ``robot.collision_pairs``).

    Returns:
        ``(clear, distance)``: clear, with the smallest distance as
        :func:`self_collision_distances` reports it with ``exact_below=margin_m``;
        or not, with the exact distance (< ``margin_m``) of the first frame that comes
        closer than the margin.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.ndim != 2 or q.shape[1] != robot.n_joints:
        raise InputError("self_collision_clear", "q", f"expected shape (n_frames, {robot.n_joints}), got {q.shape}")
    pairs = robot.collision_pairs if pairs is None else pairs
    geom, gdata, data, lever = _collision_setup(robot, pairs)
    if lever is None or not geom.collisionPairs or q.shape[0] >= _PARALLEL_MIN_FRAMES:
        d = float(np.min(self_collision_distances(robot, q, pairs, exact_below=margin_m), initial=np.inf))
        return d >= margin_m, d
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (q.shape[0], 1))
    q_full[:, robot.q_index] = q
    out = _bounded_distances(robot, geom, gdata, data, lever, q, q_full, float(margin_m), stop_below=True)
    d = float(np.min(out, initial=np.inf))
    return d >= margin_m, d


def min_self_distance(robot, q: np.ndarray, pairs=None, stride: int = 1) -> float:
    """The smallest self-collision distance [m] over a joint trajectory, exactly
    ``float(np.min(self_collision_distances(robot, q, pairs, stride)))``, faster.

    A minimum over the whole trajectory needs no frame's own minimum: a pair is queried
    only when its motion bound (:mod:`.broadphase`) lets it come closer than the
    smallest distance found *so far in the trajectory*. Every pair and frame left out
    is then provably at least that far apart, and the result is the smallest exact
    distance among those queried, the brute-force minimum bit for bit (the queries
    are history-free). An audit, which reports this one number, skips every frame in
    which the arms move away from the body or rest.

    Args:
        robot: a :class:`~.robot.Robot`.
        q: controlled joint angles in [rad], shape (n_frames, n_joints) (or (n_joints,)).
        pairs: link-name pairs (default: ``robot.collision_pairs``).
        stride: evaluate every ``stride``-th frame only (the first and the last always).

    Returns:
        The distance [m] (negative: a penetration); ``inf`` without pairs.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.ndim != 2 or q.shape[1] != robot.n_joints:
        raise InputError("min_self_distance", "q", f"expected shape (n_frames, {robot.n_joints}), got {q.shape}")
    if int(stride) != stride or stride < 1:
        raise InputError("min_self_distance", "stride", f"expected an integer >= 1, got {stride!r}")
    pairs = robot.collision_pairs if pairs is None else pairs
    geom, gdata, data, lever = _collision_setup(robot, pairs)
    if lever is None or not geom.collisionPairs:
        return float(np.min(self_collision_distances(robot, q, pairs, stride), initial=np.inf))
    idx = np.arange(0, q.shape[0], int(stride))
    if idx.size and idx[-1] != q.shape[0] - 1:
        idx = np.append(idx, q.shape[0] - 1)
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (idx.size, 1))
    q_full[:, robot.q_index] = q[idx]
    qs = q[idx]
    n_workers = workers()
    if idx.size < _PARALLEL_MIN_FRAMES or n_workers < 2:
        return _bounded_minimum(robot, geom, gdata, data, lever, qs, q_full)
    # a long trajectory: chunks in forked workers, the minimum of their exact minima
    n_chunks = MIN_ITEMS_PER_WORKER * n_workers
    cuts = np.linspace(0, idx.size, n_chunks + 1).round().astype(int)
    parts = fork_map(lambda c: _bounded_minimum(robot, geom, gdata, data, lever, qs[cuts[c]:cuts[c + 1]],
                                                q_full[cuts[c]:cuts[c + 1]]), n_chunks)
    return float(min(parts, default=np.inf))


def _bounded_minimum(robot, geom, gdata, data, lever: np.ndarray, qs: np.ndarray, q_full: np.ndarray) -> float:
    """The smallest distance over the frames ``qs`` (F, n_joints) of
    :func:`min_self_distance` (``q_full`` (F, nq) the same frames as full configurations)."""
    import pinocchio as pin

    results = gdata.distanceResults
    n_pairs = len(lever)
    last_q = np.empty((n_pairs, qs.shape[1]))   # configuration of each pair's last exact query
    last_d = np.full(n_pairs, -np.inf)          # its distance then (-inf: never queried)
    best = np.inf
    for k in range(len(qs)):
        moved = np.einsum("pj,pj->p", np.abs(qs[k] - last_q), lever) if k else np.zeros(n_pairs)
        bound = last_d - moved
        cand = np.flatnonzero(bound < best)
        if not cand.size:                       # no pair can come closer than the best so far
            continue
        if len(cand) > _DENSE_QUERY_FRACTION * n_pairs:   # most pairs to query: all of them, in one call
            pin.computeDistances(robot.model, data, geom, gdata, q_full[k])
            last_d[:] = [r.min_distance for r in results]
            last_q[:] = qs[k]
            best = min(best, float(last_d.min()))
            continue
        pin.updateGeometryPlacements(robot.model, data, geom, gdata, q_full[k])
        for pair in cand[np.argsort(bound[cand], kind="stable")]:
            if bound[pair] >= best:             # no pair left can come closer
                break
            pin.computeDistance(geom, gdata, int(pair))
            d = results[int(pair)].min_distance
            last_d[pair], last_q[pair] = d, qs[k]
            best = min(best, d)
    return float(best)


def _bounded_distances(robot, geom, gdata, data, lever: np.ndarray, qs: np.ndarray, q_full: np.ndarray,
                       ceiling: float, *, stop_below: bool = False) -> np.ndarray:
    """The per-frame minimum of :func:`self_collision_distances` over ``qs`` (F, n_joints)
    (``q_full`` (F, nq) the same frames as full configurations), exact below ``ceiling``;
    with ``stop_below``, only up to the first frame below ``ceiling`` (a shorter array)."""
    import pinocchio as pin

    out = np.empty(len(qs))
    results = gdata.distanceResults
    n_pairs = len(lever)
    last_q = np.empty((n_pairs, qs.shape[1]))   # configuration of each pair's last exact query
    last_d = np.full(n_pairs, -np.inf)          # its distance then (-inf: never queried)
    for k in range(len(qs)):
        moved = np.einsum("pj,pj->p", np.abs(qs[k] - last_q), lever) if k else np.zeros(n_pairs)
        bound = last_d - moved
        if bound.min() >= ceiling:              # every pair keeps the ceiling: a lower bound suffices
            out[k] = bound.min()
            continue
        # the frame's minimum is at most any pair's distance, itself at most last_d + moved
        upper = float(np.min(np.where(np.isfinite(last_d), last_d + moved, np.inf)))
        cand = np.flatnonzero((bound < ceiling) & (bound <= upper))
        if len(cand) > _DENSE_QUERY_FRACTION * n_pairs:   # most pairs to query: all of them, in one call
            pin.computeDistances(robot.model, data, geom, gdata, q_full[k])
            last_d[:] = [r.min_distance for r in results]
            last_q[:] = qs[k]
            out[k] = last_d.min()
            if stop_below and out[k] < ceiling:
                return out[:k + 1]
            continue
        pin.updateGeometryPlacements(robot.model, data, geom, gdata, q_full[k])
        best = float(bound[bound >= ceiling].min(initial=np.inf))
        for pair in cand[np.argsort(bound[cand], kind="stable")]:
            if bound[pair] >= best:             # no pair left can come closer: best is the minimum
                break
            pin.computeDistance(geom, gdata, int(pair))
            d = results[int(pair)].min_distance
            last_d[pair], last_q[pair] = d, qs[k]
            best = min(best, d)
        out[k] = best
        if stop_below and best < ceiling:
            return out[:k + 1]
    return out
