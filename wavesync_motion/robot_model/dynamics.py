"""Joint torques of the controlled joints: Pinocchio's RNEA against the effort limits.

The model is the robot's fixed-base Pinocchio model (:attr:`~.model.Robot.model`):
the base frame does not move, every joint outside the profile's controlled set is
locked at the neutral pose (position :attr:`~.model.Robot.neutral_full`, zero
velocity and acceleration), and gravity, 9.81 m/s², points along ``-base.up`` of
the profile (the base frame's up axis at the neutral pose, expressed in the model's
root frame). The torque of a controlled joint is then

    tau = M(q) qdd + C(q, qd) qd + g(q)          [N·m]

computed by the recursive Newton-Euler algorithm (``pin.rnea``): inverse dynamics
is what a torque check needs (the motion is given, the torque is asked), one O(n)
pass per sample, where forward dynamics (ABA) would answer the opposite question.

Limits: the URDF's ``<limit effort>`` of each controlled joint (0 or missing = no
limit), intersected with the profile's ``[limits.effort]`` (:attr:`~.model.Robot.effort_limit`).
Joints without a limit have ``inf`` and never bind.

For a path ``q(s)`` played with phase speed ``sd`` and acceleration ``sdd``,
``tau(s) = a(s) sdd + b(s) sd² + c(s)`` with ``a = M q_s``, ``b = M q_ss + C(q, q_s)
q_s`` and ``c = g(q)`` (:meth:`TorqueModel.path_coefficients`): TOPP-RA's torque
constraint and the retiming's closed-form bound both use these coefficients.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from .._errors import InfeasibleGesture, InputError
from .profile import RobotProfile

__all__ = ["GRAVITY_M_S2", "DynamicsRobot", "TorqueModel", "TorqueReport", "sampled_derivatives"]

GRAVITY_M_S2 = 9.81
"""Standard gravity [m/s²] (Pinocchio's default magnitude)."""


class DynamicsRobot(Protocol):
    """What a :class:`TorqueModel` reads of a robot (a :class:`~.model.Robot` is one).

    The robot model depends on this module (:attr:`~.model.Robot.torque_model`), not
    the reverse: a torque model needs only these members.
    """

    #: the robot's profile (its ``base.frame`` and ``base.up`` give gravity's direction)
    profile: RobotProfile
    #: the Pinocchio model (fixed base)
    model: Any
    #: controlled joints, in order
    joint_names: tuple[str, ...]
    #: effective effort limits, shape (n,) [N·m], ``inf`` where there is none
    effort_limit: np.ndarray
    #: the neutral pose as a full configuration, shape (model.nq,) [rad]
    neutral_full: np.ndarray
    #: each controlled joint's index into a full configuration, shape (n,)
    q_index: np.ndarray
    #: each controlled joint's index into a full velocity, shape (n,)
    v_index: np.ndarray

    def frame_id(self, frame: str) -> int:
        """Pinocchio frame index of ``frame``."""
        ...


@dataclasses.dataclass(frozen=True)
class TorqueReport:
    """Joint torques of a trajectory against the effort limits.

    Attributes:
        max_torque_ratio: max |tau| / effort limit over joints and samples (0 when no
            joint has a limit).
        joint: the joint where it peaks ("" when no joint has a limit).
        time_s: the sample time of the peak [s].
        frame: the sample index of the peak.
        max_abs_torque: per joint max |tau| [N·m], shape (n_joints,).
        ratios: per joint max |tau| / limit, shape (n_joints,) (0 without a limit).
        frames_over: samples with a ratio above 1 at any joint.
    """

    max_torque_ratio: float
    joint: str
    time_s: float
    frame: int
    max_abs_torque: np.ndarray
    ratios: np.ndarray
    frames_over: int = 0

    @property
    def ok(self) -> bool:
        """True when no torque exceeds its limit."""
        return self.max_torque_ratio <= 1.0

    def binding(self, joint_names: tuple[str, ...], threshold: float = 0.5) -> list[tuple[str, float]]:
        """``(joint, ratio)`` of the joints above ``threshold``, the largest first."""
        order = np.argsort(-self.ratios, kind="stable")
        return [(joint_names[i], float(self.ratios[i])) for i in order if self.ratios[i] > threshold]

    def describe(self) -> str:
        """One line, e.g. ``"torque ratio 1.42 at left_elbow_joint, t = 1.230 s"``."""
        if not self.joint:
            return "no effort limits"
        return f"torque ratio {self.max_torque_ratio:.3g} at {self.joint}, t = {self.time_s:.3f} s"

    def to_json(self) -> dict[str, Any]:
        """``{"max_torque_ratio", "torque_joint", "torque_time_s"}`` (the audit.json fields)."""
        return {"max_torque_ratio": self.max_torque_ratio, "torque_joint": self.joint or None,
                "torque_time_s": self.time_s if self.joint else None}


class TorqueModel:
    """Inverse dynamics (RNEA) of a robot's controlled joints (see the module doc).

    Attributes:
        joint_names: the controlled joints, in order.
        limit: effort limits [N·m], shape (n_joints,), ``inf`` where there is none.
        gravity: gravity in the model's root frame [m/s²], shape (3,).
    """

    def __init__(self, robot: DynamicsRobot):
        import pinocchio as pin

        self.joint_names = tuple(robot.joint_names)
        self.limit = np.array(robot.effort_limit, dtype=float)
        self.limit.setflags(write=False)
        self._model = pin.Model(robot.model)           # a copy: its gravity is ours to set
        self._data = self._model.createData()
        base = robot.frame_id(robot.profile.base_frame)
        data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, data, np.asarray(robot.neutral_full))
        up_root = data.oMf[base].rotation @ np.asarray(robot.profile.up, dtype=float)
        self.gravity = -GRAVITY_M_S2 * up_root / np.linalg.norm(up_root)
        self.gravity.setflags(write=False)
        self._model.gravity = pin.Motion(self.gravity, np.zeros(3))
        self._q_full = np.array(robot.neutral_full, dtype=float)
        self._q_index = np.asarray(robot.q_index)
        self._v_index = np.asarray(robot.v_index)
        self._nv = self._model.nv
        self._reduced = self._reduce(pin)

    def _reduce(self, pin) -> tuple[Any, Any, np.ndarray, np.ndarray] | None:
        """The model with every joint but the controlled ones locked at the neutral pose
        (``pin.buildReducedModel``: the locked bodies' inertias merged into their
        parents), its data, and each controlled joint's index into its q and v; None
        when that is not the model of the controlled joints alone (a joint of several
        coordinates). With the locked joints still, it is the same mechanism, so its
        torques are the full model's; RNEA runs over half of G1's joints."""
        m = self._model
        names = list(self.joint_names)
        locked = [j for j in range(1, m.njoints) if m.names[j] not in names]
        reduced = pin.buildReducedModel(m, locked, self._q_full) if locked else pin.Model(m)
        reduced.gravity = pin.Motion(self.gravity, np.zeros(3))
        if reduced.nq != len(names) or reduced.nv != len(names) \
                or any(not reduced.existJointName(n) for n in names):
            return None
        joints = [reduced.joints[reduced.getJointId(n)] for n in names]
        if any(j.nq != 1 or j.nv != 1 for j in joints):
            return None
        qi = np.array([j.idx_q for j in joints])
        vi = np.array([j.idx_v for j in joints])
        return reduced, reduced.createData(), qi, vi

    @property
    def n_joints(self) -> int:
        """Number of controlled joints."""
        return len(self.joint_names)

    @property
    def fingerprint(self) -> bytes:
        """A digest of everything the torques depend on: the model's joints, their
        placements and the bodies' inertias, gravity, the neutral pose of the locked
        joints, the controlled joints and their effort limits (equal digests, equal
        torques; a cache of answers that read torques is keyed by it)."""
        cached = self.__dict__.get("_fingerprint")
        if cached is None:
            import hashlib

            m = self._model
            h = hashlib.blake2b(digest_size=16)
            for k in range(m.njoints):
                h.update(m.joints[k].shortname().encode())
                h.update(np.asarray(m.jointPlacements[k].homogeneous, dtype=float).tobytes())
                inertia = m.inertias[k]
                h.update(np.array([inertia.mass, *inertia.lever, *np.ravel(inertia.inertia)], dtype=float).tobytes())
            for a in (self.gravity, self.limit, self._q_full, self._q_index, self._v_index):
                h.update(np.ascontiguousarray(a).tobytes())
            h.update("\0".join(self.joint_names).encode())
            cached = h.digest()
            self.__dict__["_fingerprint"] = cached
        return cached

    @property
    def limited(self) -> np.ndarray:
        """Indices of the joints with a finite effort limit, shape (m,)."""
        return np.flatnonzero(np.isfinite(self.limit))

    def _rows(self, name: str, x: Any, n_rows: int | None) -> np.ndarray:
        a = np.asarray(x, dtype=float)
        a = a[None, :] if a.ndim == 1 else a
        if a.ndim != 2 or a.shape[1] != self.n_joints or (n_rows is not None and a.shape[0] != n_rows):
            want = f"({n_rows if n_rows is not None else 'T'}, {self.n_joints})"
            raise InputError("joint_torques", name, f"expected shape {want} [controlled joints], got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError("joint_torques", name, "contains non-finite values")
        return a

    def torques(self, q: np.ndarray, qd: np.ndarray | None = None, qdd: np.ndarray | None = None) -> np.ndarray:
        """Joint torques [N·m] of the controlled joints, shape (T, n_joints).

        Args:
            q: positions [rad], shape (T, n_joints) (or (n_joints,)).
            qd: velocities [rad/s], same shape, or None (zero).
            qdd: accelerations [rad/s²], same shape, or None (zero).
        """
        import pinocchio as pin

        qs = self._rows("q", q, None)
        T = qs.shape[0]
        vs = np.zeros_like(qs) if qd is None else self._rows("qd", qd, T)
        accs = np.zeros_like(qs) if qdd is None else self._rows("qdd", qdd, T)
        out = np.empty((T, self.n_joints))
        if self._reduced is not None:
            model, data, qi, vi = self._reduced
            n = model.nq
            q_r, v_r, a_r = np.empty((T, n)), np.empty((T, n)), np.empty((T, n))
            q_r[:, qi], v_r[:, vi], a_r[:, vi] = qs, vs, accs
            for k in range(T):
                out[k] = pin.rnea(model, data, q_r[k], v_r[k], a_r[k])[vi]
            return out
        model, data, qi, vi = self._model, self._data, self._q_index, self._v_index
        q_full = self._q_full.copy()
        v_full, a_full = np.zeros(self._nv), np.zeros(self._nv)
        for k in range(T):
            q_full[qi], v_full[vi], a_full[vi] = qs[k], vs[k], accs[k]
            out[k] = pin.rnea(model, data, q_full, v_full, a_full)[vi]
        return out

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques g(q) [N·m] (the robot held still), shape (T, n_joints)."""
        return self.torques(q)

    def path_coefficients(self, q: np.ndarray, q_s: np.ndarray,
                          q_ss: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(a, b, c)`` with ``tau = a sdd + b sd² + c`` along a path, each (K, n_joints) [N·m].

        Args:
            q: the path's positions [rad], shape (K, n_joints).
            q_s, q_ss: its first and second derivatives by the path parameter, same shape.
        """
        c = self.torques(q)
        a = self.torques(q, None, q_s) - c
        b = self.torques(q, q_s, q_ss) - c
        return a, b, c

    def planning_limit(self, gravity: np.ndarray, margin: float) -> np.ndarray:
        """The effort limits a planner aims at [N·m], shape (n_joints,): the room above
        the path's gravity torques less ``margin``, ``L - margin (L - G)`` with ``G`` the
        largest |gravity torque| of each joint on the path (``gravity``, shape (K, n)).

        Withholding a fraction of the whole limit (as for velocities) would make a path
        whose gravity torque lies in the withheld band infeasible; withholding it from
        the room above gravity keeps the planned limit continuous and increasing in
        ``L``, and equal to ``(1 - margin) L`` where gravity is negligible.
        """
        g = np.minimum(np.abs(np.asarray(gravity, dtype=float)).max(axis=0, initial=0.0), self.limit)
        with np.errstate(invalid="ignore"):     # inf - inf where there is no limit
            return np.where(np.isfinite(self.limit), self.limit - margin * (self.limit - g), np.inf)

    def check_gravity(self, gravity: np.ndarray, label: str, where: Callable[[int, int], str]) -> None:
        """Raise :class:`InfeasibleGesture` when holding a sample still needs more than an
        effort limit (no duration fits).

        Args:
            gravity: gravity torques [N·m], shape (K, n_joints).
            label: for the error.
            where: ``where(sample, joint)``, the text after the joint's name that locates
                the worst sample (e.g. ``" at waypoint 3"``).
        """
        ratio = self.ratios(gravity)
        if float(ratio.max(initial=0.0)) > 1.0:
            k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            raise InfeasibleGesture(label, f"gravity alone needs {ratio[k, j]:.3f} x the effort limit of "
                                           f"{self.joint_names[j]}{where(int(k), int(j))}: no duration fits")

    def uniform_min_duration(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, duration_s: float,
                             margin: float, label: str = "gesture") -> float:
        """Shortest duration [s] to which a motion sampled at ``duration_s`` [s] can be
        uniformly time-scaled within the effort limits (0 when no joint has one).

        Played in ``D``, velocities scale by ``s = duration_s / D`` and accelerations by
        ``s²``, so ``tau = c + T s²`` with ``c`` the gravity torques and ``T`` the rest
        of the torques at ``duration_s``: each sample needs ``|c + T x| <= L`` with
        ``x = s²`` and ``L`` the :meth:`planning_limit`, a closed-form bound on ``x``
        (as in :class:`~.retiming.PathTorque`).

        Args:
            q, qd, qdd: the samples [rad, rad/s, rad/s²], shape (K, n_joints), at ``duration_s``.
            duration_s: the duration they were sampled at [s].
            margin: fraction of the room above gravity withheld (see :meth:`planning_limit`).
            label: for errors.

        Raises:
            InfeasibleGesture: gravity alone exceeds a limit (no duration fits).
        """
        m = self.limited
        if not len(m) or not len(q):
            return 0.0
        c = self.torques(q)
        self.check_gravity(c, label, lambda k, _: f" at sample {k}")
        dyn = self.torques(q, qd, qdd)[:, m] - c[:, m]
        lim = self.planning_limit(c, margin)[m]
        c = c[:, m]
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(dyn > 0, (lim - c) / dyn, np.where(dyn < 0, (lim + c) / -dyn, np.inf))
        x = float(np.min(room, initial=np.inf))
        if not math.isfinite(x):
            return 0.0
        if x <= 0.0:
            raise InfeasibleGesture(label, "the effort limits leave no room above gravity")
        return float(duration_s / math.sqrt(x))

    def ratios(self, tau: np.ndarray) -> np.ndarray:
        """|tau| / limit, shape of ``tau`` (0 where there is no limit)."""
        return np.abs(tau) / self.limit          # inf limit -> 0

    def report(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray | None = None,
               qdd: np.ndarray | None = None) -> TorqueReport:
        """The :class:`TorqueReport` of a sampled trajectory.

        Args:
            t: sample times [s], shape (T,), strictly increasing.
            q: positions [rad], shape (T, n_joints).
            qd, qdd: velocities [rad/s] and accelerations [rad/s²] of the same shape
                (analytic, when known); None: :func:`sampled_derivatives` of ``q``.
        """
        t = np.asarray(t, dtype=float)
        if qd is None or qdd is None:
            qd_fd, qdd_fd = sampled_derivatives(t, q)
            qd = qd_fd if qd is None else qd
            qdd = qdd_fd if qdd is None else qdd
        tau = self.torques(q, qd, qdd)
        r = self.ratios(tau)
        per_joint = r.max(axis=0, initial=0.0)
        if not len(self.limited) or not r.size:
            return TorqueReport(0.0, "", math.nan, 0, np.abs(tau).max(axis=0, initial=0.0), per_joint, 0)
        k, j = np.unravel_index(int(np.argmax(r)), r.shape)
        return TorqueReport(float(r[k, j]), self.joint_names[j], float(t[k]), int(k),
                            np.abs(tau).max(axis=0, initial=0.0), per_joint, int((r > 1.0).any(axis=1).sum()))


def sampled_derivatives(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations of a sampled trajectory at its samples.

    Velocity: second-order central differences (``np.gradient``, any spacing);
    acceleration: the second difference at interior samples (the one the limit checks
    use), its neighbour's at the two ends.

    Args:
        t: times [s], shape (T,), strictly increasing, T >= 1.
        q: positions [rad], shape (T, n_joints).

    Returns:
        ``(qd, qdd)`` [rad/s], [rad/s²], each shape (T, n_joints) (zero for T < 3 as
        far as they cannot be measured).
    """
    q = np.asarray(q, dtype=float)
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.zeros_like(q), np.zeros_like(q)
    qd = np.gradient(q, t, axis=0)
    if len(t) < 3:
        return qd, np.zeros_like(q)
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    acc = np.diff(v, axis=0) / (0.5 * (t[2:] - t[:-2]))[:, None]
    return qd, np.vstack([acc[:1], acc, acc[-1:]])
