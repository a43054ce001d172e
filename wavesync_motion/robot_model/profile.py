"""Robot profiles: the validated contents of ``robots/<name>.toml``.

A profile names the robot's URDF, base frame and axes, its controlled joints
(waist + arms), neutral and T-pose, the profile's gesture-safe limits (velocity
[rad/s], acceleration [rad/s²], jerk [rad/s³], position margin [rad], effort
[N·m]), the SMPL-to-robot keypoint mapping, the torso task, the posture and style
settings and how self-collision pairs are curated. :meth:`RobotProfile.from_file`
checks types and ranges (every error names the file and the field); the names it
lists are checked against the URDF when the :class:`~.model.Robot` is built.

Adding a robot needs no code: a URDF and a profile (see the README, "Adding a robot").
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import _paths
from .._errors import ProfileError
from .meshes import package_roots

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Built-in robot names (profiles shipped in ``robots/``).
BUILTIN_ROBOTS = ("g1", "talos", "icub", "baxter")
DEFAULT_ROBOT = "g1"

#: A robot's name: it names files and folders (``library/<name>/``, caches), so it is
#: restricted to lower-case letters, digits, ``_`` and ``-`` (no path separators, no
#: dots, nothing that HTML or a shell treats specially), at most 64 characters.
ROBOT_NAME_PATTERN = re.compile(r"[a-z0-9][a-z0-9_-]{0,63}")


def _valid_name(name: str, path: Path) -> str:
    if not ROBOT_NAME_PATTERN.fullmatch(name):
        raise ProfileError(path, "name", f"{name[:80]!r} is not a valid robot name (lower-case letters, digits, "
                                         "'_' and '-', starting with a letter or digit, at most 64 characters)")
    return name


#: Whether effort limits are enforced when the profile does not say
#: (``[limits.effort] enforce``). They are always reported (audit, ``audit.json``,
#: retargeting report); enforced, they also bound TOPP-RA, the retiming, the
#: composer's blends and the library build, which rejects a clip that needs more than
#: a limit to hold its poses against gravity (docs/dynamics.md). A profile whose URDF
#: effort values do not describe the robot's actuators turns it off with
#: ``enforce = false``.
ENFORCE_URDF_EFFORT = True


@dataclasses.dataclass(frozen=True)
class Keypoint:
    """One SMPL joint mapped to one robot frame.

    Attributes:
        human: SMPL joint name (e.g. ``"right_wrist"``).
        robot: robot frame name (e.g. ``"right_rubber_hand"``).
        anchor: the SMPL joint whose target this one hangs from (scaled segment), or
            None for keypoints that ride on the torso (shoulders).
        position_weight: soft position task weight [1/m]; 0 = no position task.
        orientation_weight: soft orientation task weight [1/rad]; 0 = none.
    """

    human: str
    robot: str
    anchor: str | None = None
    position_weight: float = 0.0
    orientation_weight: float = 0.0


@dataclasses.dataclass(frozen=True)
class TorsoMapping:
    """The profile's torso orientation task: which SMPL joint drives which robot frame."""

    human: str
    robot: str
    orientation_weight: float


@dataclasses.dataclass(frozen=True)
class CollisionSettings:
    """How self-collision pairs are curated (see the profile's ``[collisions]``).

    Attributes:
        adjacent_depth: links this many joints apart or fewer are never paired.
        neutral_clearance_m: pairs closer than this at the neutral pose are dropped [m].
        margin_m: distance the IK keeps between paired links [m].
        exclude: extra link pairs to drop.
        reach_samples: seeded random configurations used to find the pairs that can
            come close at all; pairs never within ``reach_threshold_m`` [m] of each
            other in any sample are dropped (e.g. a wrist and an ankle).
        reach_seed: the seed of those samples (the curation is deterministic).
    """

    adjacent_depth: int = 2
    neutral_clearance_m: float = 0.005
    margin_m: float = 0.01
    exclude: tuple[tuple[str, str], ...] = ()
    reach_samples: int = 2000
    reach_threshold_m: float = 0.03
    reach_seed: int = 0


@dataclasses.dataclass(frozen=True)
class RobotProfile:
    """The parsed contents of a robot profile TOML (validated for types, not yet
    against the URDF; :meth:`~.model.Robot.load` does that)."""

    name: str
    path: Path
    urdf_path: Path
    base_frame: str
    forward: tuple[float, float, float]
    up: tuple[float, float, float]
    controlled: tuple[str, ...]
    neutral: Mapping[str, float]
    tpose: Mapping[str, float]
    velocity_default: float
    velocity_joint: Mapping[str, float]
    acceleration_default: float
    acceleration_joint: Mapping[str, float]
    jerk_default: float | None
    jerk_joint: Mapping[str, float]
    position_margin: float
    keypoints: tuple[Keypoint, ...]
    torso: TorsoMapping | None
    posture_weight: float
    regularization: float
    collisions: CollisionSettings
    posture_direction: Mapping[str, float]
    description: str = ""
    #: ``[retarget] fit_to_reach``: True/False, or None ("auto": robots with arms
    #: shorter than the reference are retargeted to their reach).
    fit_to_reach: bool | None = None
    #: ``[retarget] velocity_stretch`` (>= 1): the IK may move the joints this many times
    #: faster than their velocity limits at the demonstration's speed (a slow robot
    #: follows the gesture's path; the library then slows the clip to its limits).
    velocity_stretch: float = 1.0
    #: ``[limits.effort]``: ``default`` [N·m] (None: the URDF's alone) and per-joint
    #: ``[limits.effort.joint]`` [N·m]; both intersected with the URDF's effort limits.
    effort_default: float | None = None
    effort_joint: Mapping[str, float] = dataclasses.field(default_factory=dict)
    #: ``[limits.effort] enforce`` (default :data:`ENFORCE_URDF_EFFORT`): torque limits
    #: are enforced (TOPP-RA bounds, composition, library build), not only reported.
    effort_enforced: bool = True

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> RobotProfile:
        """Read and validate a profile ``.toml``; errors name the file and the field."""
        path = Path(path)
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ProfileError(path, "", "profile file not found") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ProfileError(path, "", f"not valid TOML ({exc})") from None
        return cls.from_dict(raw, path)

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], path: Path) -> RobotProfile:
        """Validate a parsed profile (``path`` names it in errors and anchors relative paths)."""
        r = _Reader(raw, path)
        urdf = r.table("urdf")
        package = r.get(urdf, "urdf.package", str, None)
        rel = r.get(urdf, "urdf.path" if package else "urdf.file", str)
        if package is None:
            urdf_path = (path.parent / rel).resolve()
        elif package == "example-robot-data":
            urdf_path = _paths.cmeel_share() / "example-robot-data" / rel
        else:  # any other package: the search package:// meshes get (package_roots, from the profile)
            roots = package_roots(package, path) if package and "/" not in package else []
            found = next((root / rel for root in roots if (root / rel).is_file()), None)
            if found is None:
                looked = ", ".join(str(root / rel) for root in roots[:6]) or "no folder of that name found"
                raise ProfileError(path, "urdf.package", f"{rel} of package {package[:80]!r} not found ({looked}; "
                                                         "packages are searched in the profile's ancestors, "
                                                         "ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and example-robot-data;"
                                                         " use urdf.file for a path)")
            urdf_path = found.resolve()
        if not urdf_path.is_file():
            raise ProfileError(path, "urdf", f"URDF not found: {urdf_path}")
        base = r.table("base")
        joints = r.table("joints")
        controlled = tuple(r.get(joints, "joints.controlled", list))
        if not controlled or not all(isinstance(j, str) for j in controlled):
            raise ProfileError(path, "joints.controlled", "expected a non-empty list of joint names")
        if len(set(controlled)) != len(controlled):
            raise ProfileError(path, "joints.controlled", "duplicate joint names")
        limits = r.table("limits")
        vel = r.sub(limits, "limits.velocity")
        acc = r.sub(limits, "limits.acceleration")
        jerk = r.sub(limits, "limits.jerk", required=False)
        pos = r.sub(limits, "limits.position", required=False)
        effort = r.sub(limits, "limits.effort", required=False)
        keypoints = []
        for i, kp in enumerate(r.get(raw, "keypoints", list)):
            if not isinstance(kp, dict):
                raise ProfileError(path, f"keypoints[{i}]", "expected a table")
            keypoints.append(Keypoint(
                human=r.get(kp, f"keypoints[{i}].human", str),
                robot=r.get(kp, f"keypoints[{i}].robot", str),
                anchor=r.get(kp, f"keypoints[{i}].anchor", str, None),
                position_weight=r.number(kp, f"keypoints[{i}].position_weight", 0.0, lo=0.0),
                orientation_weight=r.number(kp, f"keypoints[{i}].orientation_weight", 0.0, lo=0.0),
            ))
        torso_raw = raw.get("torso")
        torso = None
        if torso_raw is not None:
            torso = TorsoMapping(r.get(torso_raw, "torso.human", str), r.get(torso_raw, "torso.robot", str),
                                 r.number(torso_raw, "torso.orientation_weight", 0.3, lo=0.0))
        posture = r.sub(raw, "posture", required=False)
        coll = r.sub(raw, "collisions", required=False)
        exclude = []
        for i, pair in enumerate(coll.get("exclude", [])):
            if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(x, str) for x in pair)):
                raise ProfileError(path, f"collisions.exclude[{i}]", f"expected [link, link], got {pair!r}")
            exclude.append((pair[0], pair[1]))
        style = r.sub(raw, "style", required=False)
        retarget = r.sub(raw, "retarget", required=False)
        fit = retarget.get("fit_to_reach", "auto")
        if not (isinstance(fit, bool) or fit == "auto"):
            raise ProfileError(path, "retarget.fit_to_reach", f"expected true, false or \"auto\", got {fit!r}")
        forward, up = r.vec3(base, "base.forward", (1.0, 0.0, 0.0)), r.vec3(base, "base.up", (0.0, 0.0, 1.0))
        if abs(float(np.dot(forward, up))) > 0.99:
            raise ProfileError(path, "base.forward", f"{list(forward)} is (nearly) parallel to base.up {list(up)}")
        return cls(
            name=_valid_name(r.get(raw, "name", str), path),
            description=r.get(raw, "description", str, ""),
            path=path,
            urdf_path=urdf_path,
            base_frame=r.get(base, "base.frame", str),
            forward=forward,
            up=up,
            controlled=controlled,
            neutral=r.joint_map(raw, "neutral"),
            tpose=r.joint_map(raw, "tpose"),
            velocity_default=r.number(vel, "limits.velocity.default", lo=1e-6),
            velocity_joint=r.joint_map(vel, "limits.velocity.joint", prefix="limits.velocity.joint", positive=True),
            acceleration_default=r.number(acc, "limits.acceleration.default", lo=1e-6),
            acceleration_joint=r.joint_map(acc, "limits.acceleration.joint", prefix="limits.acceleration.joint",
                                           positive=True),
            jerk_default=r.number(jerk, "limits.jerk.default", lo=1e-6) if "default" in jerk else None,
            jerk_joint=r.joint_map(jerk, "limits.jerk.joint", prefix="limits.jerk.joint", positive=True),
            position_margin=r.number(pos, "limits.position.margin", 0.0, lo=0.0),
            keypoints=tuple(keypoints),
            torso=torso,
            posture_weight=r.number(posture, "posture.weight", 0.002, lo=0.0),
            regularization=r.number(posture, "posture.regularization", 1e-5, lo=0.0),
            collisions=CollisionSettings(
                adjacent_depth=int(r.number(coll, "collisions.adjacent_depth", 2, lo=0)),
                neutral_clearance_m=r.number(coll, "collisions.neutral_clearance_m", 0.005, lo=0.0),
                margin_m=r.number(coll, "collisions.margin_m", 0.01, lo=0.0),
                exclude=tuple(exclude),
                reach_samples=int(r.number(coll, "collisions.reach_samples", 2000, lo=0)),
                reach_threshold_m=r.number(coll, "collisions.reach_threshold_m", 0.03, lo=0.0),
                reach_seed=int(r.number(coll, "collisions.reach_seed", 0, lo=0)),
            ),
            posture_direction=r.joint_map(style, "posture_direction", prefix="style.posture_direction"),
            fit_to_reach=None if fit == "auto" else bool(fit),
            velocity_stretch=r.number(retarget, "retarget.velocity_stretch", 1.0, lo=1.0),
            effort_default=r.number(effort, "limits.effort.default", lo=1e-6) if "default" in effort else None,
            effort_joint=r.joint_map(effort, "limits.effort.joint", prefix="limits.effort.joint", positive=True),
            effort_enforced=bool(r.get(effort, "limits.effort.enforce", bool, ENFORCE_URDF_EFFORT)),
        )


class _Reader:
    """Typed access to a TOML table with errors naming the profile file and field."""

    def __init__(self, raw: Mapping[str, Any], path: Path):
        self.raw, self.path = raw, path

    def table(self, key: str) -> Mapping[str, Any]:
        return self.sub(self.raw, key)

    def sub(self, parent: Mapping[str, Any], field: str, required: bool = True) -> Mapping[str, Any]:
        key = field.rsplit(".", 1)[-1]
        if key not in parent:
            if required:
                raise ProfileError(self.path, field, "missing table")
            return {}
        if not isinstance(parent[key], dict):
            raise ProfileError(self.path, field, f"expected a table, got {type(parent[key]).__name__}")
        return parent[key]

    _MISSING = object()

    def get(self, parent: Mapping[str, Any], field: str, kind: type | tuple[type, ...], default: Any = _MISSING) -> Any:
        key = field.rsplit(".", 1)[-1]
        if key not in parent:
            if default is self._MISSING:
                raise ProfileError(self.path, field, "missing")
            return default
        value = parent[key]
        if not isinstance(value, kind):
            names = " or ".join(k.__name__ for k in kind) if isinstance(kind, tuple) else kind.__name__
            raise ProfileError(self.path, field, f"expected {names}, got {type(value).__name__} {value!r}")
        return value

    def number(self, parent: Mapping[str, Any], field: str, default: Any = _MISSING, lo: float | None = None) -> float:
        key = field.rsplit(".", 1)[-1]
        if key not in parent and default is not self._MISSING:
            return float(default)
        value = self.get(parent, field, (int, float))
        if isinstance(value, bool) or not np.isfinite(value) or (lo is not None and value < lo):
            raise ProfileError(self.path, field, f"expected a finite number >= {lo}, got {value!r}")
        return float(value)

    def vec3(self, parent: Mapping[str, Any], field: str, default) -> tuple[float, float, float]:
        key = field.rsplit(".", 1)[-1]
        value = parent.get(key, list(default))
        if not (isinstance(value, list) and len(value) == 3 and all(isinstance(v, (int, float)) for v in value)):
            raise ProfileError(self.path, field, f"expected [x, y, z], got {value!r}")
        v = np.asarray(value, dtype=float)
        if np.linalg.norm(v) < 1e-9:
            raise ProfileError(self.path, field, "zero vector")
        v = v / np.linalg.norm(v)
        return (float(v[0]), float(v[1]), float(v[2]))

    def joint_map(self, parent: Mapping[str, Any], key: str, prefix: str | None = None,
                  positive: bool = False) -> Mapping[str, float]:
        prefix = prefix or key
        table = parent.get(key.rsplit(".", 1)[-1], {})
        if not isinstance(table, dict):
            raise ProfileError(self.path, prefix, "expected a table of joint = value")
        out = {}
        for name, value in table.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) \
                    or (positive and value <= 0):
                raise ProfileError(self.path, f"{prefix}.{name}",
                                   f"expected a {'positive ' if positive else ''}finite number, got {value!r}")
            out[name] = float(value)
        return out


def resolve_profile_path(name_or_path: str | os.PathLike) -> Path:
    """A built-in robot name (``"g1"``) or a profile file path → the profile file."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.is_file():
        if not candidate.is_file():
            raise ProfileError(candidate, "", "profile file not found")
        return candidate
    name = str(name_or_path)
    folder = _paths.data_dir("robots")
    path = folder / f"{name}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in folder.glob("*.toml"))
        raise ProfileError(name, "robot", f"unknown robot {name!r}; known robots: {', '.join(known)} "
                                          "(or pass a profile .toml path)")
    return path


def profile_digest(profile: RobotProfile) -> str:
    """sha256 (hex) of the profile file's bytes followed by its URDF's: a robot's
    :attr:`~.model.Robot.profile_hash`, computed without building the model."""
    return hashlib.sha256(profile.path.read_bytes() + profile.urdf_path.read_bytes()).hexdigest()

