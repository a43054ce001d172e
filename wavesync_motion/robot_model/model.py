"""The robot: a validated profile (`robots/<name>.toml`) plus its Pinocchio model.

A :class:`Robot` knows its controlled joints (waist + arms), the neutral pose, the
effective limits (URDF limits intersected with the profile's gesture-safe limits),
the SMPL-to-robot keypoint mapping and the curated self-collision pairs. All joint
arrays are in the order of :attr:`Robot.joint_names` and are read-only.

The parts a robot is built from live beside it: the profile (:mod:`.profile`), mesh
resolution (:mod:`.meshes`), the collision model (:mod:`.collision`) and the curated
pairs (:mod:`.collision_pairs`), joint torques (:mod:`.dynamics`) and position-limit
reports (:mod:`.joint_limits`); none of them imports this module.

Adding a robot needs no code: a URDF and a profile (see the README, "Adding a robot").
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError, ProfileError
from .._io import read_json
from ..mocap.smpl import JOINT_INDEX as SMPL_JOINT_INDEX
from .collision_pairs import CollisionCuration, load_collision_curation, pairs_file_name
from .dynamics import TorqueModel
from .joint_limits import position_report
from .meshes import MESH_KINDS, native_loading, urdf_with_resolved_meshes
from .profile import BUILTIN_ROBOTS, DEFAULT_ROBOT, RobotProfile, profile_digest, resolve_profile_path

logger = logging.getLogger(__name__)

#: Jerk limit per unit acceleration limit [1/s] for joints the profile gives no jerk
#: limit: a minimum-jerk move of duration T whose peak acceleration just reaches A
#: peaks in jerk at 60 h / T^3 with h = A T^2 / 5.7735, i.e. 10.39 A / T; for a
#: 0.5 s move (a brisk gesture stroke) that is 20.8 A, rounded down to 20 A.
JERK_PER_ACCELERATION_HZ = 20.0


#: Largest magnitude [rad] of a ``[tpose]`` angle: a T-pose angle may lie outside the
#: joint limits (a virtual calibration pose), but not outside one turn either way;
#: larger values are almost always degrees.
TPOSE_MAX_ABS_RAD = 2.0 * np.pi


@dataclasses.dataclass(frozen=True)
class TposeCalibration:
    """How the profile's ``[tpose]`` relates to what the robot can reach.

    The T-pose calibrates hand orientations and limb lengths through forward
    kinematics only, so it may be a *virtual* pose outside the joint limits (a robot
    whose shoulder roll stops at 76° still has a well-defined hand orientation at
    90°). ``joints`` lists every controlled joint whose T-pose angle (listed, or the
    URDF zero when unlisted) lies outside the effective limits.

    Attributes:
        joints: per joint ``(tpose angle, nearest reachable angle)`` [rad].
    """

    joints: Mapping[str, tuple[float, float]] = dataclasses.field(default_factory=dict)

    @property
    def virtual(self) -> bool:
        """True when the robot cannot take its T-pose (some joint is out of its limits)."""
        return bool(self.joints)

    @property
    def max_difference_rad(self) -> float:
        """Largest |T-pose angle - reachable angle| [rad] (0 when reachable)."""
        return max((abs(t - r) for t, r in self.joints.values()), default=0.0)

    def to_json(self) -> dict[str, Any]:
        """``{"tpose": "reachable"|"virtual", "unreachable_joints": {joint: {...}}}``."""
        return {"tpose": "virtual" if self.virtual else "reachable",
                "unreachable_joints": {n: {"tpose_rad": t, "reachable_rad": r, "difference_rad": t - r}
                                       for n, (t, r) in self.joints.items()}}

    def summary(self) -> str:
        """One line: what the calibration did."""
        if not self.virtual:
            return "T-pose reachable: calibrated on it"
        parts = ", ".join(f"{n} {t:.3f} (reachable {r:.3f})" for n, (t, r) in self.joints.items())
        return (f"T-pose outside the joint limits: calibrated on it as a virtual pose (forward kinematics only; "
                f"the robot never takes it), the closest reachable pose differs in {parts} rad")


def _tpose_calibration(robot: Robot, q_tpose_full: np.ndarray) -> TposeCalibration:
    """The controlled joints whose T-pose angle lies outside the effective limits."""
    q = np.asarray(q_tpose_full)[robot.q_index]
    reach = np.clip(q, robot.lower, robot.upper)
    return TposeCalibration({n: (float(a), float(b)) for n, a, b in zip(robot.joint_names, q, reach)
                             if abs(a - b) > 1e-12})


def _readonly(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


class Robot:
    """A humanoid for gestures: profile + Pinocchio model (kinematics only).

    Attributes:
        name: the profile's name.
        profile: the parsed :class:`RobotProfile`.
        model: the full Pinocchio model (fixed base).
        joint_names: controlled joints, in order.
        neutral: their neutral pose, shape (n,) [rad].
        lower, upper: effective position limits (URDF minus the profile's margin),
            shape (n,) [rad].
        velocity_limit: effective velocity limits, shape (n,) [rad/s].
        acceleration_limit: effective acceleration limits, shape (n,) [rad/s²].
        jerk_limit: jerk limits, shape (n,) [rad/s³] (the profile's ``[limits.jerk]``;
            without one, :data:`JERK_PER_ACCELERATION_HZ` times the acceleration limit).
        urdf_velocity_limit: the URDF's own velocity limits, shape (n,) [rad/s].
        effort_limit: effective effort limits, shape (n,) [N·m]: the URDF's ``effort``
            (0 or missing = no limit) intersected with the profile's ``[limits.effort]``;
            ``inf`` where neither gives one.
        urdf_effort_limit: the URDF's own effort limits, shape (n,) [N·m] (0 = none).
        torque_limited: the effort limits are enforced (the profile has
            ``[limits.effort]``, see :data:`~.profile.ENFORCE_URDF_EFFORT`), not only reported.
        posture_direction: unit joint-space direction of the style offset, shape (n,).
        profile_hash: sha256 of the profile and URDF bytes (recorded in outputs).
        tpose_full: the T-pose as a full configuration (model.nq,) [rad], possibly
            outside the limits (a virtual calibration pose).
        calibration: the :class:`TposeCalibration` (which joints the T-pose puts out
            of reach).
    """

    def __init__(self, profile: RobotProfile):
        import pinocchio as pin

        self.profile = profile
        self.name = profile.name
        path = profile.path
        with native_loading(path, "urdf", f"cannot parse {profile.urdf_path}"):
            self.model = pin.buildModelFromUrdf(str(profile.urdf_path))
        model = self.model
        urdf_joints = [model.names[i] for i in range(1, model.njoints)]
        for field, names in (("joints.controlled", profile.controlled), ("neutral", profile.neutral),
                             ("tpose", profile.tpose), ("limits.velocity.joint", profile.velocity_joint),
                             ("limits.acceleration.joint", profile.acceleration_joint),
                             ("limits.jerk.joint", profile.jerk_joint),
                             ("limits.effort.joint", profile.effort_joint),
                             ("style.posture_direction", profile.posture_direction)):
            for name in names:
                if name not in urdf_joints:
                    raise ProfileError(path, field, f"unknown joint {name!r}; valid joints: {', '.join(urdf_joints)}")
                if model.joints[model.getJointId(name)].nq != 1:
                    raise ProfileError(path, field, f"joint {name!r} is not a 1-DoF joint")
        for name in itertools.chain(profile.velocity_joint, profile.acceleration_joint, profile.jerk_joint,
                                    profile.effort_joint, profile.posture_direction):
            if name not in profile.controlled:
                raise ProfileError(path, "joints.controlled", f"{name!r} has settings but is not controlled")
        frames = [model.frames[i].name for i in range(len(model.frames))]
        frame_set = set(frames)
        robot_frames = [("base.frame", profile.base_frame)]
        robot_frames += [(f"keypoints[{i}].robot", kp.robot) for i, kp in enumerate(profile.keypoints)]
        if profile.torso is not None:
            robot_frames.append(("torso.robot", profile.torso.robot))
        for field, frame in robot_frames:
            if frame not in frame_set:
                raise ProfileError(path, field, f"unknown frame {frame!r}; valid frames: {', '.join(frames)}")
        humans = {kp.human for kp in profile.keypoints}
        for i, kp in enumerate(profile.keypoints):
            for field, joint in ((f"keypoints[{i}].human", kp.human), (f"keypoints[{i}].anchor", kp.anchor)):
                if joint is not None and joint not in SMPL_JOINT_INDEX:
                    raise ProfileError(path, field,
                                       f"unknown SMPL joint {joint!r}; valid: {', '.join(SMPL_JOINT_INDEX)}")
            if kp.anchor is not None and kp.anchor not in humans:
                raise ProfileError(path, f"keypoints[{i}].anchor", f"anchor {kp.anchor!r} is not itself a keypoint")
        anchor_of = {kp.human: kp.anchor for kp in profile.keypoints}
        for i, kp in enumerate(profile.keypoints):
            seen, joint = {kp.human}, kp.anchor
            while joint is not None:
                if joint in seen:
                    raise ProfileError(path, f"keypoints[{i}].anchor", f"anchors form a cycle through {joint!r}")
                seen.add(joint)
                joint = anchor_of.get(joint)
        if profile.torso is not None and profile.torso.human not in SMPL_JOINT_INDEX:
            raise ProfileError(path, "torso.human", f"unknown SMPL joint {profile.torso.human!r}")

        self.joint_names: tuple[str, ...] = profile.controlled
        self._joint_ids = [model.getJointId(n) for n in self.joint_names]
        self.q_index = np.array([model.joints[j].idx_q for j in self._joint_ids])
        self.v_index = np.array([model.joints[j].idx_v for j in self._joint_ids])
        self.q_index.setflags(write=False)

        lo = model.lowerPositionLimit[self.q_index]
        hi = model.upperPositionLimit[self.q_index]
        margin = profile.position_margin
        self.urdf_lower, self.urdf_upper = _readonly(lo), _readonly(hi)
        self.lower = _readonly(lo + margin)
        self.upper = _readonly(hi - margin)
        if np.any(self.lower >= self.upper):
            bad = self.joint_names[int(np.argmax(self.lower >= self.upper))]
            raise ProfileError(path, "limits.position.margin", f"margin {margin} leaves no range for {bad!r}")
        self.urdf_velocity_limit = _readonly(model.velocityLimit[self.v_index])
        prof_v = np.array([profile.velocity_joint.get(n, profile.velocity_default) for n in self.joint_names])
        urdf_v = np.where(self.urdf_velocity_limit > 0, self.urdf_velocity_limit, np.inf)
        self.velocity_limit = _readonly(np.minimum(prof_v, urdf_v))
        self.acceleration_limit = _readonly(
            [profile.acceleration_joint.get(n, profile.acceleration_default) for n in self.joint_names])
        jerk_default = [profile.jerk_default if profile.jerk_default is not None
                        else JERK_PER_ACCELERATION_HZ * a for a in self.acceleration_limit]
        self.jerk_limit = _readonly([profile.jerk_joint.get(n, d) for n, d in zip(self.joint_names, jerk_default)])
        self.urdf_effort_limit = _readonly(model.effortLimit[self.v_index])
        urdf_e = np.where(self.urdf_effort_limit > 0, self.urdf_effort_limit, np.inf)   # 0 = no limit
        prof_e = np.array([profile.effort_joint.get(n, profile.effort_default if profile.effort_default is not None
                                                    else np.inf) for n in self.joint_names])
        self.effort_limit = _readonly(np.minimum(prof_e, urdf_e))
        self.torque_limited = bool(profile.effort_enforced)

        q_full = pin.neutral(model)
        for name, value in profile.neutral.items():
            q_full[model.joints[model.getJointId(name)].idx_q] = value
        self.neutral_full = _readonly(q_full)
        self.neutral = _readonly(q_full[self.q_index])
        outside = (self.neutral < self.lower) | (self.neutral > self.upper)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise ProfileError(path, f"neutral.{self.joint_names[k]}",
                               f"{self.neutral[k]:.4f} is outside the effective limits [{self.lower[k]:.4f}, "
                               f"{self.upper[k]:.4f}] (URDF minus limits.position.margin)")
        for name, value in profile.neutral.items():
            j = model.getJointId(name)
            i = model.joints[j].idx_q
            if not model.lowerPositionLimit[i] <= value <= model.upperPositionLimit[i]:
                raise ProfileError(path, f"neutral.{name}",
                                   f"{value} outside the URDF limits [{model.lowerPositionLimit[i]:.3f}, "
                                   f"{model.upperPositionLimit[i]:.3f}]")
        for name, value in profile.tpose.items():
            if abs(value) > TPOSE_MAX_ABS_RAD:
                hint = f"degrees? write {np.deg2rad(value):.4f}" if abs(value) <= 360 else "degrees?"
                raise ProfileError(path, f"tpose.{name}",
                                   f"{value} is not an angle in radians within [-2π, 2π] ({hint}); the T-pose "
                                   "may lie outside the joint limits, it is only used through forward kinematics")
        q_t = pin.neutral(model)  # the URDF zero, not the relaxed neutral: only the listed joints move
        for name, value in profile.tpose.items():
            q_t[model.joints[model.getJointId(name)].idx_q] = value
        self.tpose_full = _readonly(q_t)
        self.calibration = _tpose_calibration(self, q_t)
        if self.calibration.virtual:
            logger.info("%s: %s", path, self.calibration.summary())
        direction = np.array([profile.posture_direction.get(n, 0.0) for n in self.joint_names])
        norm = np.linalg.norm(direction)
        self.posture_direction = _readonly(direction / norm if norm > 0 else direction)
        self.profile_hash = profile_digest(profile)
        self._data = model.createData()

    # ----------------------------------------------------------------- loading
    @classmethod
    def load(cls, name_or_path: str | os.PathLike = DEFAULT_ROBOT) -> Robot:
        """Load a built-in robot (``"g1"``, ``"talos"``) or a profile ``.toml`` file.

        Profiles are validated against the URDF: an unknown joint or frame is a
        :class:`ProfileError` listing the valid names. Loaded robots are cached.
        """
        path = resolve_profile_path(name_or_path).resolve()
        return _load_cached(str(path), path.stat().st_mtime_ns)

    @classmethod
    def from_record(cls, name: Any, profile: Any = None, profile_hash: Any = None, *,
                    source: str | os.PathLike = "outputs") -> Robot:
        """The robot an output folder records (``schedule.json``: ``robot``,
        ``robot_profile``, ``profile_hash``), loaded only when it is what was recorded.

        In order: a built-in name whose built-in profile has the recorded hash (or no
        hash is recorded) is the built-in robot; else the recorded profile path, when
        it is a file whose profile + URDF hash equals the recorded one (a profile
        anywhere, e.g. a copy of a built-in one with the same name). An output folder
        is data, and a profile is code-like input, so a folder cannot make a reader
        load an arbitrary or changed profile.

        Raises:
            InputError: naming ``source`` and the field, with what to pass instead
                (``--robot``): no usable record, the recorded profile is not a file,
                or it (or its URDF) changed since (both hashes shown).
        """
        hint = "pass the robot explicitly (--robot NAME_OR_PROFILE)"
        recorded = isinstance(profile, str) and bool(profile) and isinstance(profile_hash, str) and bool(profile_hash)
        builtin = None
        if isinstance(name, str) and name in BUILTIN_ROBOTS:
            builtin = cls.load(name)
            if profile_hash is None or profile_hash == builtin.profile_hash:
                return builtin
        if not recorded:
            if builtin is not None:
                raise InputError(source, "profile_hash", f"recorded for a different {name!r} profile; {hint}")
            raise InputError(source, "robot", f"{str(name)[:80]!r} is not a built-in robot and no profile with "
                                              f"its hash is recorded; {hint}")
        path = Path(profile)
        if not path.is_file():
            raise InputError(source, "robot_profile", f"the recorded profile {profile[:200]} is not a file; {hint}")
        robot = cls.load(path)
        if robot.profile_hash != profile_hash:
            raise InputError(source, "profile_hash", f"the profile {profile[:200]} (or its URDF) changed since the "
                                                     f"outputs were written (recorded hash {profile_hash[:12]}, now "
                                                     f"{robot.profile_hash[:12]}); {hint}, or write them again")
        return robot

    @functools.cached_property
    def torque_model(self) -> TorqueModel:
        """The :class:`~.dynamics.TorqueModel` (RNEA, fixed base, locked joints at the
        neutral pose, gravity along ``-base.up``), built on first use."""
        return TorqueModel(self)

    @property
    def n_joints(self) -> int:
        """Number of controlled joints."""
        return len(self.joint_names)

    @property
    def urdf_path(self) -> Path:
        """The URDF the profile names."""
        return self.profile.urdf_path

    def resolved_urdf(self, kinds: Sequence[str] = MESH_KINDS) -> str:
        """The URDF's text with its mesh paths absolute (:func:`~.meshes.urdf_with_resolved_meshes`):
        what the native mesh loaders read; computed once per ``kinds``.

        Args:
            kinds: the geometry that must be complete: ``("collision",)`` for the
                collision model, both for PlaCo (it loads the visuals too).

        Raises:
            ProfileError: a mesh of ``kinds`` that cannot be found, naming the URDF,
                the link and the path.
        """
        key = tuple(kinds)
        if key not in self._resolved_urdfs:
            self._resolved_urdfs[key] = urdf_with_resolved_meshes(self.urdf_path, key)
        return self._resolved_urdfs[key]

    @functools.cached_property
    def _resolved_urdfs(self) -> dict[tuple[str, ...], str]:
        return {}

    def full_configuration(self, q: np.ndarray) -> np.ndarray:
        """Controlled joints (n,) → full Pinocchio configuration (model.nq,), others neutral."""
        q_full = np.array(self.neutral_full)
        q_full[self.q_index] = q
        return q_full

    def frame_placements(self, q: np.ndarray, frames: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of named frames in the base frame.

        Args:
            q: controlled joint angles, shape (n,) or (n_frames, n) [rad].
            frames: frame names.

        Returns:
            ``(positions, rotations)`` of shapes (n_frames, len(frames), 3) [m] and
            (n_frames, len(frames), 3, 3); the leading axis is dropped for 1-D ``q``.

        Raises:
            InputError: ``q`` does not have one column per controlled joint.
            ProfileError: an unknown frame name.
        """
        import pinocchio as pin

        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        qs = np.atleast_2d(q)
        if qs.shape[1] != self.n_joints:
            raise InputError("q", "", f"expected shape (..., {self.n_joints}) (the {self.n_joints} controlled "
                                      f"joints of {self.name}) [rad], got {q.shape}")
        ids = [self.frame_id(f) for f in frames]
        base_id = self.frame_id(self.profile.base_frame)
        pos = np.empty((len(qs), len(ids), 3))
        rot = np.empty((len(qs), len(ids), 3, 3))
        data = self._data
        for t, qt in enumerate(qs):
            pin.framesForwardKinematics(self.model, data, self.full_configuration(qt))
            base_inv = data.oMf[base_id].inverse()
            for k, fid in enumerate(ids):
                m = base_inv * data.oMf[fid]
                pos[t, k] = m.translation
                rot[t, k] = m.rotation
        return (pos[0], rot[0]) if single else (pos, rot)

    def frame_id(self, frame: str) -> int:
        """Pinocchio frame index of ``frame``; an unknown frame lists the valid ones."""
        if not self.model.existFrame(frame):
            names = [self.model.frames[i].name for i in range(len(self.model.frames))]
            raise ProfileError(self.profile.path, "frame", f"unknown frame {frame!r}; valid frames: {', '.join(names)}")
        return self.model.getFrameId(frame)

    def limit_report(self, q: np.ndarray, tolerance: float = 1e-9):
        """Position-limit excursions of a trajectory, shape (n_frames, n): never clamps.

        :func:`~.joint_limits.position_report` against the effective limits; values
        within ``tolerance`` [rad] of a limit (a solver sitting on it) are not excursions.
        """
        return position_report(q, self.lower, self.upper, tolerance=tolerance, joint_names=self.joint_names,
                               source=self.name)

    def complete(self, joint_names: Sequence[str], q: np.ndarray, source: str = "motion") -> np.ndarray:
        """A joint trajectory in this robot's joint order; joints it lacks at the neutral pose.

        Args:
            joint_names: the columns of ``q``, each one of :attr:`joint_names`.
            q: positions [rad], shape (n_frames, len(joint_names)), finite.
            source: the file or object named in errors.

        Returns:
            array, shape (n_frames, n_joints), a new array.

        Raises:
            InputError: an unknown joint (naming it and the valid ones), or a bad shape.
        """
        names = [str(n) for n in joint_names]
        unknown = [n for n in names if n not in self.joint_names]
        if unknown:
            raise InputError(source, "joint_names", f"unknown joint(s) {', '.join(unknown)}; {self.name} controls: "
                                                    f"{', '.join(self.joint_names)}")
        if len(set(names)) != len(names):
            raise InputError(source, "joint_names", "a joint is listed twice")
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != len(names) or not np.all(np.isfinite(q)):
            raise InputError(source, "q", f"expected finite values of shape (n_frames, {len(names)}), got {q.shape}")
        full = np.tile(np.asarray(self.neutral, dtype=float), (q.shape[0], 1))
        full[:, [self.joint_names.index(n) for n in names]] = q
        return full

    # --------------------------------------------------------- collision model
    @functools.cached_property
    def collision_pairs(self) -> tuple[tuple[str, str], ...]:
        """Curated self-collision link pairs (see the profile's ``[collisions]``).

        Curation samples configurations (about 2 s), so its result is looked up first
        in ``$XDG_CACHE_HOME/wavesync-motion/``, then in the ``collision_pairs/``
        folder next to the profile (shipped for the built-in robots, written by
        ``tools/curate_collision_pairs.py``), by a key of the profile, URDF and
        curation settings; a curation is cached in the former.
        """
        return self.collision_curation.pairs

    @functools.cached_property
    def collision_curation(self) -> CollisionCuration:
        """The curated pairs with the dropped ones and their distances, from the
        curated-pairs file (see :attr:`collision_pairs`) or a fresh curation.

        A format-1 file (a bare list of pairs, as shipped before the dropped pairs
        were recorded) is still read; its ``dropped`` is empty
        (:func:`~.collision_pairs.load_collision_curation`).
        """
        return load_collision_curation(self)

    @property
    def collision_pairs_file_name(self) -> str:
        """``collision_pairs_<robot>_<key>.json``: the key hashes the profile, the URDF
        and the curation settings, so a stale file is never used
        (:func:`~.collision_pairs.pairs_file_name`)."""
        return pairs_file_name(self)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {self.n_joints} controlled joints)"


@functools.lru_cache(maxsize=8)
def _load_cached(path: str, _mtime_ns: int) -> Robot:
    return Robot(RobotProfile.from_file(path))

def recorded_robot(path: str | os.PathLike) -> Robot | None:
    """The robot recorded with a trajectory or robot-space clip ``.npz`` (its ``robot``,
    ``robot_profile`` and ``profile_hash`` entries, else the ``schedule.json`` beside
    it), or None when neither records one.

    Loaded through :meth:`Robot.from_record`: a built-in name, or a recorded profile
    path whose profile + URDF hash matches the recorded one. An unreadable file gives
    None (its reader reports it properly).

    Raises:
        InputError: a record that names a robot which cannot be loaded as recorded.
    """
    path = Path(path)

    def text(npz, key: str) -> str | None:
        if key in npz.files and npz[key].shape == () and npz[key].dtype.kind == "U":
            return str(npz[key])
        return None

    try:
        with np.load(path, allow_pickle=False) as npz:
            rec = (text(npz, "robot"), text(npz, "robot_profile"), text(npz, "profile_hash"))
    except (OSError, ValueError, EOFError):
        return None
    if rec[0]:
        return Robot.from_record(*rec, source=path)
    schedule = path.parent / "schedule.json"
    if schedule.is_file():
        try:
            doc = read_json(schedule)
        except InputError:
            return None
        if isinstance(doc, dict) and doc.get("robot"):
            return Robot.from_record(doc.get("robot"), doc.get("robot_profile"), doc.get("profile_hash"),
                                     source=schedule)
    return None
