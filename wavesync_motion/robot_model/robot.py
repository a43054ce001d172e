"""Robots: a validated profile (`robots/<name>.toml`) plus its Pinocchio model.

A :class:`Robot` knows its controlled joints (waist + arms), the neutral pose, the
effective limits (URDF limits intersected with the profile's gesture-safe limits),
the SMPL-to-robot keypoint mapping and the curated self-collision pairs. All joint
arrays are in the order of :attr:`Robot.joint_names` and are read-only.

Adding a robot needs no code: a URDF and a profile (see the README, "Adding a robot").
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import itertools
import json
import logging
import os
import re
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import fast_simplification
import numpy as np

from .. import _paths
from .._errors import InputError, ProfileError, WavesyncError
from .._io import captured_native_stderr, native_excerpt, read_json, write_text_atomic
from ..checks.feasibility import position_report
from ..mocap.smpl import JOINT_INDEX as SMPL_JOINT_INDEX

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

logger = logging.getLogger(__name__)

#: Folder, next to a profile, that may ship its curated collision pairs.
SHIPPED_PAIRS_FOLDER = "collision_pairs"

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


#: Jerk limit per unit acceleration limit [1/s] for joints the profile gives no jerk
#: limit: a minimum-jerk move of duration T whose peak acceleration just reaches A
#: peaks in jerk at 60 h / T^3 with h = A T^2 / 5.7735, i.e. 10.39 A / T; for a
#: 0.5 s move (a brisk gesture stroke) that is 20.8 A, rounded down to 20 A.
JERK_PER_ACCELERATION_HZ = 20.0


#: Whether effort limits are enforced when the profile does not say
#: (``[limits.effort] enforce``). They are always reported (audit, ``audit.json``,
#: retargeting report); enforced, they also bound TOPP-RA, the retiming, the
#: composer's blends and the library build, which rejects a clip that needs more than
#: a limit to hold its poses against gravity (docs/dynamics.md). A profile whose URDF
#: effort values do not describe the robot's actuators turns it off with
#: ``enforce = false``.
ENFORCE_URDF_EFFORT = True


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
    against the URDF; :meth:`Robot.load` does that)."""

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
    :attr:`Robot.profile_hash`, computed without building the model."""
    return hashlib.sha256(profile.path.read_bytes() + profile.urdf_path.read_bytes()).hexdigest()


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wavesync-motion"


def _package_dirs() -> list[str]:
    """Pinocchio's ``package_dirs`` for a URDF already rewritten by
    :func:`urdf_with_resolved_meshes` (every mesh absolute, so none is searched)."""
    return [str(_paths.cmeel_share())]


# ------------------------------------------------------------ mesh resolution
#: The URDF geometry elements that hold meshes.
MESH_KINDS = ("visual", "collision")

#: URI schemes naming a file inside a package (``model://`` is Gazebo's spelling;
#: Pinocchio reads it like ``package://``).
PACKAGE_SCHEMES = ("package://", "model://")

_FILENAME_ATTRIBUTE = re.compile(r"""(\bfilename\s*=\s*)(["'])(.*?)\2""", re.DOTALL)


def package_roots(package: str, urdf_path: str | os.PathLike) -> list[Path]:
    """Candidate folders of the package ``package``, in search order.

    1. the URDF's ancestors, nearest first: an ancestor named ``package``, or an
       ancestor's sub-folder named ``package`` (a package beside the description);
    2. each entry of ``ROS_PACKAGE_PATH`` (``os.pathsep``-separated): the entry
       itself when named ``package``, else ``entry/package``;
    3. each prefix of ``AMENT_PREFIX_PATH`` (ROS 2): ``prefix/share/package``;
    4. example-robot-data's ``cmeel.prefix/share/package``.

    Only folders that exist are returned.
    """
    out: list[Path] = []

    def add(folder: Path) -> None:
        if folder not in out and folder.is_dir():
            out.append(folder)

    for folder in [*Path(urdf_path).resolve().parents,
                   *map(Path, filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)))]:
        add(folder if folder.name == package else folder / package)
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        add(Path(prefix) / "share" / package)
    with contextlib.suppress(InputError):   # example-robot-data missing: the other roots still count
        add(_paths.cmeel_share() / package)
    return out


def resolve_mesh(uri: str, urdf_path: str | os.PathLike) -> tuple[Path | None, list[Path]]:
    """The file a URDF ``<mesh filename>`` names, and the paths tried.

    ``package://pkg/rel`` (or ``model://``) is ``root/rel`` for the first root of
    :func:`package_roots` that has the file; ``file:///abs`` and absolute paths are
    themselves; any other path is relative to the URDF's own folder (where a URDF
    with ``./meshes/x.stl`` keeps its meshes).

    Returns:
        ``(path, tried)``: the resolved absolute path, or None when no candidate is a
        file; ``tried`` lists every candidate looked at, in order.
    """
    urdf = Path(urdf_path).resolve()
    for scheme in PACKAGE_SCHEMES:
        if uri.startswith(scheme):
            # "package:///pkg/..." (an extra slash, seen in example-robot-data) reads like "package://pkg/..."
            package, _, rel = uri[len(scheme):].lstrip("/").partition("/")
            tried = [root / rel for root in package_roots(package, urdf)] if package and rel else []
            return next((p.resolve() for p in tried if p.is_file()), None), tried
    path = Path(uri[len("file://"):] if uri.startswith("file://") else uri)
    path = path if path.is_absolute() else urdf.parent / path
    return (path.resolve() if path.is_file() else None), [path]


def urdf_meshes(urdf_path: str | os.PathLike, kinds: Sequence[str] = MESH_KINDS) -> dict[str, Path]:
    """The ``<mesh filename>`` values of a URDF that resolve → their files.

    Args:
        urdf_path: the URDF file.
        kinds: the geometry (``"visual"``, ``"collision"``) whose meshes must all be
            found; a missing mesh of another kind is left out (the collision model
            does not need the visual meshes).

    Raises:
        ProfileError: one line naming the URDF, the link and the mesh path, with the
            places looked in, for the first mesh of ``kinds`` that cannot be found
            (or a URDF that is not XML).
    """
    import xml.etree.ElementTree as ET

    urdf = Path(urdf_path)
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ProfileError(urdf, "", f"cannot parse the URDF ({exc})") from None
    found: dict[str, Path] = {}
    for link in root.iter("link"):
        for kind in MESH_KINDS:
            for k, element in enumerate(link.findall(kind)):
                for mesh in element.iter("mesh"):
                    uri = mesh.get("filename", "")
                    if uri in found:
                        continue
                    path, tried = resolve_mesh(uri, urdf)
                    if path is not None:
                        found[uri] = path
                    elif kind in kinds:
                        raise ProfileError(urdf, f"link {link.get('name', '')}: {kind}[{k}]",
                                           mesh_not_found(uri, tried))
    return found


def mesh_not_found(uri: str, tried: Sequence[Path]) -> str:
    """The message (one line) of a mesh :func:`resolve_mesh` did not find: where it looked, and
    the rule, so that the fix (the filename, the file, or a package path) is clear."""
    if not uri:
        return "mesh has an empty filename"
    looked = ", ".join(str(t) for t in tried[:4]) + (f" and {len(tried) - 4} more" if len(tried) > 4 else "")
    if uri.startswith(PACKAGE_SCHEMES):
        where = f"looked for {looked}" if tried else "no folder of that package name found"
        rule = ("package:// is searched in the URDF's ancestors, ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and "
                "example-robot-data")
    else:
        where = f"looked for {looked}"
        rule = "a relative path is read from the URDF's own folder"
    return f"mesh {uri[:300]!r} not found ({where}; {rule}): fix the filename or add the file"


def urdf_with_resolved_meshes(urdf_path: str | os.PathLike, kinds: Sequence[str] = MESH_KINDS) -> str:
    """The URDF's text with every mesh filename that resolves replaced by its absolute path.

    This is what every native loader (Pinocchio's geometry, PlaCo) reads, so meshes
    are resolved once, by :func:`resolve_mesh`, the same way for the IK, the
    collision model and the preview; nothing else of the file changes.

    Raises:
        ProfileError: a mesh of ``kinds`` that cannot be found (see :func:`urdf_meshes`).
    """
    from html import unescape
    from xml.sax.saxutils import quoteattr

    meshes = urdf_meshes(urdf_path, kinds)
    try:
        text = Path(urdf_path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(urdf_path, "", f"cannot read the URDF ({exc})") from None

    def absolute(match: re.Match) -> str:
        path = meshes.get(unescape(match.group(3)))
        return match.group(0) if path is None else match.group(1) + quoteattr(str(path))

    return _FILENAME_ATTRIBUTE.sub(absolute, text)


@contextlib.contextmanager
def native_loading(profile_path: str | os.PathLike, field: str, what: str) -> Iterator[None]:
    """Run URDF or mesh loading in C++ (Pinocchio/urdfdom, coal, PlaCo, qhull) quietly.

    What the native code prints to stderr is captured (and logged at debug level when
    the block succeeds); a ``RuntimeError``/``ValueError`` it raises becomes one
    :class:`ProfileError` line ``profile: field: what: excerpt``, the excerpt
    condensed from the captured output and the exception's own multi-line message
    (:func:`~._io.native_excerpt`). Our own errors pass through unchanged.
    """
    failure: BaseException | None = None
    with captured_native_stderr() as err:
        try:
            yield
        except WavesyncError:
            raise
        except (RuntimeError, ValueError) as exc:  # scipy's QhullError is a RuntimeError
            failure = exc
    if failure is not None:
        detail = native_excerpt(err.text, str(failure)) or type(failure).__name__
        raise ProfileError(profile_path, field, f"{what}: {detail}") from None
    if err.text.strip():
        logger.debug("%s: native output while loading: %s", profile_path, native_excerpt(err.text))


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
            ``[limits.effort]``, see :data:`ENFORCE_URDF_EFFORT`), not only reported.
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
    def torque_model(self):
        """The :class:`~.dynamics.TorqueModel` (RNEA, fixed base, locked joints at the
        neutral pose, gravity along ``-base.up``), built on first use."""
        from .dynamics import TorqueModel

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
        """The URDF's text with its mesh paths absolute (:func:`urdf_with_resolved_meshes`):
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

        :func:`~.feasibility.position_report` against the effective limits; values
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
        were recorded) is still read; its ``dropped`` is empty.
        """
        name = self.collision_pairs_file_name
        for folder in (_cache_dir(), self.profile.path.parent / SHIPPED_PAIRS_FOLDER):
            try:
                return CollisionCuration.from_json(json.loads(_paths.child(folder, name).read_text()))
            except (OSError, ValueError, TypeError, KeyError, RecursionError):  # missing or damaged: curate again
                continue
        curation = curate_collision_pairs(self)
        try:
            write_text_atomic(_paths.child(_cache_dir(), name), curation.to_text())
        except OSError as exc:  # a read-only cache is not an error
            logger.debug("cannot cache collision pairs: %s", exc)
        return curation

    @property
    def collision_pairs_file_name(self) -> str:
        """``collision_pairs_<robot>_<key>.json``: the key hashes the profile, the URDF
        and the curation settings, so a stale file is never used."""
        settings = dataclasses.asdict(self.profile.collisions)
        key = hashlib.sha256(json.dumps([self.profile_hash, settings], sort_keys=True).encode()).hexdigest()[:20]
        return f"collision_pairs_{self.name}_{key}.json"

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {self.n_joints} controlled joints)"


@functools.lru_cache(maxsize=8)
def _load_cached(path: str, _mtime_ns: int) -> Robot:
    return Robot(RobotProfile.from_file(path))


#: Faces of the simplified convex hulls used for collision checks. A G1 link's
#: exact hull has up to ~4,000 faces; 120 faces keep ~99% of its volume and make a
#: GJK distance query several times faster.
HULL_FACES = 120


def box_as_convex(box):
    """The coal ``Convex`` of a coal ``Box``'s eight corners (same solid, same distances).

    coal's support function of a ``Box`` (coal 3.0) scales the box's negative side by
    a function-local ``static`` that the *first* Box support query of the process
    fixes: 1 + 1e-10 if that query's direction has a zero component, else 1. Every
    later distance to any box then depends on which query came first, and PlaCo's
    self-collision constraint amplifies that 1e-10 into ~1e-4 rad of joint angle.
    A ``Convex`` support is a plain search over the vertices, with no such state, so
    collision models without boxes give distances (and an IK) that depend on the
    configuration alone, whatever was queried before in the process.
    """
    import coal

    half = np.asarray(box.halfSide, dtype=float).reshape(3)
    corners = coal.StdVec_Vec3s()
    corners.extend([half * np.array(signs, dtype=float) for signs in itertools.product((-1.0, 1.0), repeat=3)])
    convex = coal.Convex.convexHull(corners, False, "Qt")
    convex.setSweptSphereRadius(float(box.getSweptSphereRadius()))
    return convex


def convex_hull(geometry, max_faces: int = HULL_FACES):
    """A coal ``Convex`` around a mesh or a box (other shapes are returned as is).

    A mesh's hull (scipy's qhull) is decimated to about ``max_faces`` triangles with
    ``fast-simplification`` and re-hulled, so it stays convex; the profile's
    ``collisions.margin_m`` covers the small volume the decimation removes. A box
    becomes the exact hull of its corners (:func:`box_as_convex`: coal's own
    ``Box`` carries process-wide state into its distances).
    """
    import coal
    from scipy.spatial import ConvexHull

    if isinstance(geometry, coal.Box):
        return box_as_convex(geometry)
    if not isinstance(geometry, coal.BVHModelBase):
        return geometry
    vertices = np.array(geometry.vertices(), dtype=float)
    hull = ConvexHull(vertices)
    points = vertices[hull.vertices]
    if len(hull.simplices) > max_faces:
        reduced, _ = fast_simplification.simplify(vertices, hull.simplices, target_count=max_faces)
        points = reduced[ConvexHull(reduced).vertices]
    std_points = coal.StdVec_Vec3s()
    std_points.extend(points)
    return coal.Convex.convexHull(std_points, False, "Qt")


def use_convex_hulls(geom) -> None:
    """Replace every mesh and box of a Pinocchio ``GeometryModel`` by :func:`convex_hull`, in place."""
    for obj in geom.geometryObjects:
        obj.geometry = convex_hull(obj.geometry)


def build_collision_model(robot: Robot):
    """Pinocchio geometry model of the robot with convex-hull collision geometry.

    Meshes are replaced by their (simplified) convex hulls, which makes distance
    queries GJK-fast and is conservative up to the decimation.

    Meshes are found by :func:`resolve_mesh` (relative to the URDF, ``package://``
    in the usual ROS search).

    Raises:
        ProfileError: a mesh that cannot be found (naming the URDF, the link and the
            path), read, or has no 3-D hull, in one line (see :func:`native_loading`).
    """
    import pinocchio as pin

    text = robot.resolved_urdf(("collision",))   # a missing mesh: our one-line error, before the native loader
    with native_loading(robot.profile.path, "urdf", f"cannot load the collision meshes of {robot.urdf_path}"):
        geom = pin.buildGeomFromUrdfString(robot.model, text, pin.GeometryType.COLLISION,
                                           package_dirs=_package_dirs())
        use_convex_hulls(geom)
    return geom


def _link_of(model, geom_obj) -> str:
    return model.frames[geom_obj.parentFrame].name


#: Version of the curated-pairs file written by :meth:`CollisionCuration.to_json`.
#: Version 1 files (a bare JSON list of ``[link, link]`` pairs) are still read.
PAIRS_FILE_FORMAT = 2

#: Why a candidate pair was dropped (``DroppedPair.reason``).
DROP_NEUTRAL_CLEARANCE = "neutral_clearance"   # closer than neutral_clearance_m at the neutral pose
DROP_OUT_OF_REACH = "out_of_reach"             # never within reach_threshold_m in the samples

#: Left/right naming conventions, tried in order on a link name: each is a regex and a
#: swap table. A swap counts only when the swapped name is itself a link, so a
#: ``left`` inside an unrelated word never pairs up with anything.
_MIRROR_RULES: tuple[tuple[re.Pattern[str], Mapping[str, str]], ...] = (
    # left_elbow, arm_left_1_link, LeftArm, LEFT_HAND
    (re.compile(r"left|right|Left|Right|LEFT|RIGHT"),
     {"left": "right", "right": "left", "Left": "Right", "Right": "Left", "LEFT": "RIGHT", "RIGHT": "LEFT"}),
    # l_shoulder_1, shoulder_l, hand.R: a one-letter token
    (re.compile(r"(?<![A-Za-z0-9])[lrLR](?![A-Za-z0-9])"), {"l": "r", "r": "l", "L": "R", "R": "L"}),
    # LShoulderPitch, RElbow: an upper-case prefix before a capitalised word
    (re.compile(r"(?<![A-Za-z])[LR](?=[A-Z][a-z])"), {"L": "R", "R": "L"}),
)


def mirror_link(name: str, links: Sequence[str] | set[str]) -> str | None:
    """The left/right mirror of a link name among ``links``, or None.

    The first naming convention of :data:`_MIRROR_RULES` whose swap (every match in the
    name swapped at once) is another link of ``links`` wins: ``left_elbow_link`` ->
    ``right_elbow_link``, ``arm_left_2_link`` -> ``arm_right_2_link``, ``l_forearm``
    -> ``r_forearm``, ``LElbow`` -> ``RElbow``. A central link (``torso_link``) has no
    mirror.
    """
    for pattern, swap in _MIRROR_RULES:
        other = pattern.sub(lambda m, swap=swap: swap[m.group(0)], name)  # type: ignore[misc]
        if other != name and other in links:
            return other
    return None


@dataclasses.dataclass(frozen=True)
class DroppedPair:
    """A candidate link pair the curation leaves out.

    Attributes:
        links: the two link names (sorted).
        reason: :data:`DROP_NEUTRAL_CLEARANCE` or :data:`DROP_OUT_OF_REACH`.
        distance_m: the distance that decided it [m]: at the neutral pose for
            ``neutral_clearance``, the closest over the reach samples for
            ``out_of_reach``.
        neutral_distance_m: the distance at the neutral pose [m] (both reasons).
    """

    links: tuple[str, str]
    reason: str
    distance_m: float
    neutral_distance_m: float

    def describe(self) -> str:
        """``a-b 5.0 mm apart at the neutral pose`` (one line, mm)."""
        a, b = self.links
        if self.reason == DROP_NEUTRAL_CLEARANCE:
            return f"{a}-{b} {self.distance_m * 1e3:.1f} mm apart at the neutral pose"
        return f"{a}-{b} never closer than {self.distance_m * 1e3:.1f} mm"


@dataclasses.dataclass(frozen=True)
class AsymmetricPair:
    """A dropped pair whose left/right mirror is kept.

    Attributes:
        dropped: the dropped pair.
        mirror: the mirrored pair (kept), link names sorted.
        mirror_distance_m: the mirror's distance by the same measure as
            ``dropped.distance_m`` [m].
        advice: what to change in the profile to make the two sides agree.
    """

    dropped: DroppedPair
    mirror: tuple[str, str]
    mirror_distance_m: float
    advice: str

    def describe(self) -> str:
        """One line: the two pairs, their distances and the advice."""
        a, b = self.mirror
        return (f"asymmetric collision pairs: {self.dropped.describe()} is dropped ({self.dropped.reason}) "
                f"but its mirror {a}-{b} ({self.mirror_distance_m * 1e3:.1f} mm) is kept; {self.advice}")


@dataclasses.dataclass(frozen=True)
class CollisionCuration:
    """The result of :func:`curate_collision_pairs`, as recorded in the curated-pairs file.

    Attributes:
        pairs: the kept link pairs (each sorted, in sorted order).
        dropped: the candidates left out by distance, with their distances.
        excluded: the pairs the profile's ``collisions.exclude`` removes.
        asymmetric: dropped pairs whose mirror is kept (a warning each).
    """

    pairs: tuple[tuple[str, str], ...]
    dropped: tuple[DroppedPair, ...] = ()
    excluded: tuple[tuple[str, str], ...] = ()
    asymmetric: tuple[AsymmetricPair, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The curated-pairs file (format :data:`PAIRS_FILE_FORMAT`); distances in m."""
        def drop(d: DroppedPair) -> dict[str, Any]:
            return {"links": list(d.links), "reason": d.reason, "distance_m": round(d.distance_m, 6),
                    "neutral_distance_m": round(d.neutral_distance_m, 6)}
        return {
            "format": PAIRS_FILE_FORMAT,
            "pairs": [list(p) for p in self.pairs],
            "dropped": [drop(d) for d in self.dropped],
            "excluded": [list(p) for p in self.excluded],
            "asymmetric": [{"dropped": list(a.dropped.links), "reason": a.dropped.reason,
                            "distance_m": round(a.dropped.distance_m, 6), "mirror": list(a.mirror),
                            "mirror_distance_m": round(a.mirror_distance_m, 6), "advice": a.advice}
                           for a in self.asymmetric],
        }

    def to_text(self) -> str:
        """:meth:`to_json` as the file's text: one pair or record per line (a
        reviewable diff when a profile changes), deterministic bytes."""
        lines = ["{"]
        items = list(self.to_json().items())
        for n, (key, value) in enumerate(items):
            end = "," if n < len(items) - 1 else ""
            if isinstance(value, list) and value:
                rows = [json.dumps(v, sort_keys=True, allow_nan=False) for v in value]
                lines.append(f"  {json.dumps(key)}: [")
                lines += [f"    {r}," for r in rows[:-1]] + [f"    {rows[-1]}", f"  ]{end}"]
            else:
                lines.append(f"  {json.dumps(key)}: {json.dumps(value, allow_nan=False)}{end}")
        return "\n".join(lines + ["}"]) + "\n"

    @classmethod
    def from_json(cls, raw: Any) -> CollisionCuration:
        """Read a curated-pairs file: format 2 (this class) or format 1 (a bare list of
        pairs, without the dropped ones).

        Raises:
            ValueError: the data is neither.
        """
        def pair(p: Any) -> tuple[str, str]:
            if not (isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)):
                raise ValueError(f"expected [link, link], got {p!r:.80}")
            return (p[0], p[1])

        if isinstance(raw, list):
            return cls(tuple(pair(p) for p in raw))
        if not isinstance(raw, dict) or raw.get("format") != PAIRS_FILE_FORMAT:
            raise ValueError("not a curated collision-pairs file")
        dropped = tuple(DroppedPair(pair(d["links"]), str(d["reason"]), float(d["distance_m"]),
                                    float(d["neutral_distance_m"])) for d in raw.get("dropped", []))
        by_links = {d.links: d for d in dropped}
        asymmetric = tuple(AsymmetricPair(by_links[pair(a["dropped"])], pair(a["mirror"]),
                                          float(a["mirror_distance_m"]), str(a["advice"]))
                           for a in raw.get("asymmetric", []))
        return cls(tuple(pair(p) for p in raw["pairs"]), dropped,
                   tuple(pair(p) for p in raw.get("excluded", [])), asymmetric)

    def log(self, robot_name: str) -> None:
        """Report the curation: a summary and every pair dropped at the neutral pose at
        info level, the out-of-reach ones at debug level, each asymmetry as a warning."""
        near = [d for d in self.dropped if d.reason == DROP_NEUTRAL_CLEARANCE]
        far = [d for d in self.dropped if d.reason == DROP_OUT_OF_REACH]
        logger.info("%s: %d collision pairs kept; dropped %d in contact at the neutral pose, %d out of reach, "
                    "%d excluded by the profile", robot_name, len(self.pairs), len(near), len(far),
                    len(self.excluded))
        for d in near:
            logger.info("%s: collision pair dropped: %s (under collisions.neutral_clearance_m)", robot_name,
                        d.describe())
        for d in far:
            logger.debug("%s: collision pair dropped: %s", robot_name, d.describe())
        # At the neutral pose an asymmetry is one measured fact (the pose or the URDF is
        # not mirror-symmetric): a warning each. Out of reach, it is usually the random
        # sampling finding one side close and not the other: one warning for all.
        for a in self.asymmetric:
            if a.dropped.reason == DROP_NEUTRAL_CLEARANCE:
                logger.warning("%s: %s", robot_name, a.describe())
            else:
                logger.info("%s: %s", robot_name, a.describe())
        reach = [a for a in self.asymmetric if a.dropped.reason == DROP_OUT_OF_REACH]
        if reach:
            first = reach[0]
            logger.warning("%s: %d collision pair(s) dropped out of reach while their left/right mirror is kept "
                           "(e.g. %s, mirror %s at %.1f mm); more collisions.reach_samples or a larger "
                           "collisions.reach_threshold_m checks both sides; the curated-pairs file lists them",
                           robot_name, len(reach), first.dropped.describe(), "-".join(first.mirror),
                           first.mirror_distance_m * 1e3)


def _asymmetries(robot: Robot, curation_pairs: Sequence[tuple[str, str]], dropped: Sequence[DroppedPair],
                 distance_of: Mapping[tuple[str, str], tuple[float, float]],
                 links: Sequence[str]) -> list[AsymmetricPair]:
    """Dropped pairs whose mirror (both links swapped left/right) is kept.

    ``distance_of`` maps a candidate pair to (distance at neutral, closest in the
    reach samples) [m]. A pair that is its own mirror (left elbow vs right elbow) and
    a pair with no mirrored link are skipped.
    """
    settings = robot.profile.collisions
    kept = set(curation_pairs)
    out = []
    for d in dropped:
        a, b = d.links
        ma, mb = mirror_link(a, links) or a, mirror_link(b, links) or b
        mirror = tuple(sorted((ma, mb)))
        if mirror == d.links or (ma == a and mb == b) or mirror not in kept:
            continue
        neutral_m, closest_m = distance_of[mirror]
        if d.reason == DROP_NEUTRAL_CLEARANCE:
            other = neutral_m
            low = min(d.distance_m, other)
            advice = (f"to check both, set collisions.neutral_clearance_m below {low:.4f} m (now "
                      f"{settings.neutral_clearance_m} m) or move the neutral pose apart; to drop both, add "
                      f"{list(mirror)} to collisions.exclude")
        else:
            other = closest_m
            advice = (f"to check both, raise collisions.reach_threshold_m above {d.distance_m:.4f} m (now "
                      f"{settings.reach_threshold_m} m) or collisions.reach_samples; to drop both, add "
                      f"{list(mirror)} to collisions.exclude")
        out.append(AsymmetricPair(d, mirror, other, advice))
    return out


def curate_collision_pairs(robot: Robot) -> CollisionCuration:
    """Link pairs worth checking for self-collision, and the ones left out.

    A pair is kept when the links can move relative to each other under the
    controlled joints, are more than ``adjacent_depth`` joints apart, are not
    excluded by the profile, are at least ``neutral_clearance_m`` apart at the
    neutral pose (closer ones touch by design, e.g. a shoulder bracket on the torso)
    and come within ``reach_threshold_m`` of each other in some reach sample.

    Every pair dropped by distance is returned with that distance (and logged, see
    :meth:`CollisionCuration.log`); a dropped pair whose left/right mirror
    (:func:`mirror_link`) is kept is reported as asymmetric, with what to change in
    the profile. The rule stays per pair: the curation does not silently resolve an
    asymmetry either way (see docs/retargeting.md, "Collision pairs").
    """
    import pinocchio as pin

    model = robot.model
    settings = robot.profile.collisions
    geom = build_collision_model(robot)
    controlled = set(robot._joint_ids)

    def chain(joint_id: int) -> list[int]:
        out = []
        while joint_id > 0:
            out.append(joint_id)
            joint_id = model.parents[joint_id]
        return out

    links: dict[str, list[int]] = {}
    for gi, obj in enumerate(geom.geometryObjects):
        links.setdefault(_link_of(model, obj), []).append(gi)
    link_joint = {name: model.frames[geom.geometryObjects[g[0]].parentFrame].parentJoint for name, g in links.items()}
    excluded = {frozenset(p) for p in settings.exclude}
    for excluded_pair in excluded:
        for link in excluded_pair:
            if link not in links and not model.existFrame(link):
                raise ProfileError(robot.profile.path, "collisions.exclude",
                                   f"unknown link {link!r}; links with collision geometry: {', '.join(links)}")
    candidates: list[tuple[str, str]] = []
    for a, b in itertools.combinations(sorted(links), 2):
        if frozenset((a, b)) in excluded:
            continue
        ca, cb = chain(link_joint[a]), chain(link_joint[b])
        common = set(ca) & set(cb)
        path_a = [j for j in ca if j not in common]
        path_b = [j for j in cb if j not in common]
        if not (controlled & set(path_a + path_b)):
            continue  # rigidly attached to each other while gesturing
        if len(path_a) + len(path_b) <= settings.adjacent_depth:
            continue
        candidates.append((a, b))
    # Geometry pairs of the candidates, evaluated in C++ by pin.computeDistances.
    geom.removeAllCollisionPairs()
    owner_list: list[int] = []
    for k, (a, b) in enumerate(candidates):
        for i in links[a]:
            for j in links[b]:
                geom.addCollisionPair(pin.CollisionPair(i, j))
                owner_list.append(k)
    owners = np.array(owner_list)
    data = model.createData()
    gdata = pin.GeometryData(geom)

    def pair_distances(q_full: np.ndarray) -> np.ndarray:
        pin.computeDistances(model, data, geom, gdata, q_full)
        d = np.array([r.min_distance for r in gdata.distanceResults])
        out = np.full(len(candidates), np.inf)
        np.minimum.at(out, owners, d)
        return out

    at_neutral = pair_distances(np.array(robot.neutral_full))
    # Reachability: the closest each pair comes over seeded random configurations of
    # the controlled joints within their limits.
    rng = np.random.default_rng(settings.reach_seed)
    closest = np.full(len(candidates), np.inf)
    q_full = np.array(robot.neutral_full)
    for _ in range(settings.reach_samples):
        q_full[robot.q_index] = rng.uniform(robot.lower, robot.upper)
        closest = np.minimum(closest, pair_distances(q_full))
    kept: list[tuple[str, str]] = []
    dropped: list[DroppedPair] = []
    # distances recorded to the micrometre, so the curated-pairs file reads back equal
    neutral_um, closest_um = np.round(at_neutral, 6), np.round(closest, 6)
    for k, pair in enumerate(candidates):
        if at_neutral[k] < settings.neutral_clearance_m:
            dropped.append(DroppedPair(pair, DROP_NEUTRAL_CLEARANCE, float(neutral_um[k]), float(neutral_um[k])))
        elif closest[k] > settings.reach_threshold_m:
            dropped.append(DroppedPair(pair, DROP_OUT_OF_REACH, float(closest_um[k]), float(neutral_um[k])))
        else:
            kept.append(pair)
    distance_of = {pair: (float(neutral_um[k]), float(closest_um[k])) for k, pair in enumerate(candidates)}
    excluded_pairs = sorted(tuple(sorted(p)) for p in excluded)
    curation = CollisionCuration(tuple(kept), tuple(dropped), tuple(excluded_pairs),  # type: ignore[arg-type]
                                 tuple(_asymmetries(robot, kept, dropped, distance_of, list(links))))
    curation.log(robot.name)
    return curation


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
