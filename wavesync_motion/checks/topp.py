"""TOPP-RA minimum durations: the shortest time in which a joint path can be traversed.

:func:`topp_min_duration` -- the shortest time in [s] in which a joint path
(waypoints (n_points, n_joints) [rad]) can be traversed at rest at both ends under
velocity and acceleration limits (and, given a torque model, effort limits):
TOPP-RA, time-optimal path parametrization by reachability analysis. This is
D_TOPP of the scheduler's lower bound L_j = max(rho_D * D0_j, D_TOPP,j).

The path is prepared for the solver here too: a gesture's holds removed
(:func:`hold_free_parameter`), denser samplings tried after a numerical
``FailUncontrollable``, the torque constraint vectorized over the grid points.

TOPP-RA (``toppra``) is imported where used; its ``None`` results become a typed
:class:`ToppraFailure` carrying the return code.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from .._errors import InfeasibleGesture, InputError
from .limit_checks import limit_vector

if TYPE_CHECKING:
    from ..robot_model.dynamics import TorqueModel

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_LIMIT_MARGIN",
    "HOLD_STEP_FRACTION",
    "STATIC_PATH_TOL_RAD",
    "ToppraFailure",
    "hold_free_parameter",
    "topp_min_duration",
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
        ToppraFailure: TOPP-RA could not parametrize the path (with its return code).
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
    v = limit_vector("vel_limit", vel_limit, n, src) * (1.0 - margin)
    a = limit_vector("acc_limit", acc_limit, n, src) * (1.0 - margin)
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
