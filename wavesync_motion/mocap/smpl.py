"""SMPL skeleton, AMASS loading and vectorized forward kinematics.

Conventions
-----------
* The 22 body joints of SMPL (hands, jaw and eyes are ignored), in SMPL's order
  (:data:`JOINT_NAMES`) with parents :data:`PARENTS`.
* SMPL's canonical rest frame is **y-up**, +z forward (the body faces +z), +x to the
  body's left. Rest joint positions ``J_rest`` (22, 3) are given in that frame.
* A pose is one axis-angle per joint: joint 0 is the global orientation (the root),
  the others are local rotations relative to the parent, in rest-frame axes:
  ``R[i] = R[parent] @ exp(pose[i])`` and
  ``p[i] = p[parent] + R[parent] @ (J_rest[i] - J_rest[parent])``; ``p[0] = trans + J_rest[0]``
  (the SMPL convention up to the pelvis offset, which we put at the origin of ``J_rest``).
* **AMASS data is z-up**: the recorded global orientation already contains the
  rotation from SMPL's y-up frame to the capture world. :func:`forward_kinematics`
  therefore returns positions in the *file's* world frame; :attr:`HumanMotion.up`
  says which axis is up (``"z"`` for AMASS, the default; pass ``up="y"`` for
  y-up exports). :meth:`HumanMotion.to_z_up` maps a y-up motion into z-up.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .. import limits
from .._errors import InputError
from .._io import open_npz

logger = logging.getLogger(__name__)

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)
#: Parent index of each body joint (-1 for the root).
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
N_JOINTS = 22
JOINT_INDEX: Mapping[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

#: Accepted widths of AMASS ``poses``: SMPL (24 joints), SMPL+H (52), SMPL-X (55).
POSE_WIDTHS = (72, 156, 165)

#: Frame rates [Hz] a demonstration (``mocap_framerate``) or a robot-space clip
#: (``fps``) may have, inclusive. Motion capture runs at 30-250 Hz; outside this
#: range the file is wrong (a rate of 1e-300 Hz makes a clip last ~1e300 s, 1e300 Hz
#: makes every velocity overflow).
FRAME_RATE_RANGE_HZ = (1.0, 1000.0)

#: Default body height of the anthropometric skeleton [m].
DEFAULT_HEIGHT_M = 1.70

# Joint-centre heights above the floor and lateral/forward offsets as fractions of
# body height H, after the segment-length table of D. A. Winter, "Biomechanics and
# Motor Control of Human Movement" (4th ed., Fig. 4.1, from Drillis & Contini 1966):
# shoulder 0.818 H, elbow 0.630 H, wrist 0.485 H, hip (greater trochanter) 0.530 H,
# knee 0.285 H, ankle 0.039 H, chin 0.870 H, shoulder width 0.259 H, hip width
# 0.191 H, upper arm 0.186 H, forearm 0.146 H, foot length 0.152 H. The trunk joints
# (spine1..3, neck, collars) split the trunk the way the SMPL template does.
# Values: (x = to the left, y = height above floor, z = forward), in units of H.
_ANTHROPOMETRIC_TABLE: Mapping[str, tuple[float, float, float]] = {
    "pelvis": (0.0, 0.530, 0.0),
    "left_hip": (0.048, 0.490, 0.0),
    "right_hip": (-0.048, 0.490, 0.0),
    "spine1": (0.0, 0.590, -0.005),
    "left_knee": (0.048, 0.285, 0.0),
    "right_knee": (-0.048, 0.285, 0.0),
    "spine2": (0.0, 0.660, 0.0),
    "left_ankle": (0.048, 0.039, -0.010),
    "right_ankle": (-0.048, 0.039, -0.010),
    "spine3": (0.0, 0.700, 0.010),
    "left_foot": (0.048, 0.010, 0.080),
    "right_foot": (-0.048, 0.010, 0.080),
    "neck": (0.0, 0.840, -0.005),
    "left_collar": (0.045, 0.790, 0.0),
    "right_collar": (-0.045, 0.790, 0.0),
    "head": (0.0, 0.905, 0.015),
    "left_shoulder": (0.110, 0.818, -0.005),
    "right_shoulder": (-0.110, 0.818, -0.005),
    "left_elbow": (0.110 + 0.186, 0.818, -0.005),
    "right_elbow": (-0.110 - 0.186, 0.818, -0.005),
    "left_wrist": (0.110 + 0.186 + 0.146, 0.818, -0.005),
    "right_wrist": (-0.110 - 0.186 - 0.146, 0.818, -0.005),
}


@dataclasses.dataclass(frozen=True)
class Skeleton:
    """Rest joint positions of a body.

    Attributes:
        joints: rest positions, shape (22, 3) [m], SMPL's y-up rest frame, pelvis at
            the origin.
        source: where they come from (``"anthropometric:1.70m"`` or a model file).
    """

    joints: np.ndarray
    source: str

    def __post_init__(self):
        joints = np.array(self.joints, dtype=float)
        if joints.shape != (N_JOINTS, 3):
            raise InputError(self.source, "joints", f"expected shape ({N_JOINTS}, 3) [m], got {joints.shape}")
        joints.setflags(write=False)
        object.__setattr__(self, "joints", joints)

    @property
    def offsets(self) -> np.ndarray:
        """Bone vectors ``J[i] - J[parent]`` (22, 3) [m]; row 0 is zero."""
        out = np.zeros_like(self.joints)
        for i, p in enumerate(PARENTS[1:], start=1):
            out[i] = self.joints[i] - self.joints[p]
        return out


def default_skeleton(height_m: float = DEFAULT_HEIGHT_M) -> Skeleton:
    """Skeleton from the anthropometric table for a body of ``height_m`` [m] (license-free)."""
    if not np.isfinite(height_m) or not 0.5 <= height_m <= 2.5:
        raise InputError("skeleton", "height_m", f"expected a body height in [0.5, 2.5] m, got {height_m}")
    table = np.array([_ANTHROPOMETRIC_TABLE[name] for name in JOINT_NAMES]) * height_m
    joints = table[:, [0, 1, 2]] - table[0]
    return Skeleton(joints, f"anthropometric:{height_m:.2f}m")


def skeleton_from_model(model_path: str | Path, betas: np.ndarray | None = None) -> Skeleton:
    """Exact rest joints of an SMPL model file for the given shape ``betas``.

    The model file (``.npz`` with ``v_template`` (V, 3), ``shapedirs`` (V, 3, B),
    ``J_regressor`` (24+, V), ``kintree_table`` (2, 24+)) is licensed by the
    Max Planck Institute: users supply it, the project never ships one.
    """
    path = Path(model_path)
    data = _open_npz(path)
    for key in ("v_template", "shapedirs", "J_regressor", "kintree_table"):
        if key not in data:
            raise InputError(path, key, "missing from the SMPL model file")
    v_template = np.asarray(data["v_template"], dtype=float)
    shapedirs = np.asarray(data["shapedirs"], dtype=float)
    regressor = data["J_regressor"]
    if hasattr(regressor, "toarray"):
        regressor = regressor.toarray()
    regressor = np.asarray(regressor, dtype=float)
    kintree = np.asarray(data["kintree_table"])
    if v_template.ndim != 2 or v_template.shape[1] != 3:
        raise InputError(path, "v_template", f"expected shape (V, 3), got {v_template.shape}")
    if shapedirs.ndim != 3 or shapedirs.shape[:2] != v_template.shape:
        raise InputError(path, "shapedirs", f"expected shape ({v_template.shape[0]}, 3, B), got {shapedirs.shape}")
    if regressor.ndim != 2 or regressor.shape[0] < N_JOINTS or regressor.shape[1] != v_template.shape[0]:
        raise InputError(path, "J_regressor", f"expected shape (>=22, {v_template.shape[0]}), got {regressor.shape}")
    parents = kintree[0, :N_JOINTS].astype(np.int64)
    parents[0] = -1
    if tuple(int(p) for p in parents) != PARENTS:
        raise InputError(path, "kintree_table", f"not the SMPL body tree: parents {parents.tolist()}")
    b = np.zeros(shapedirs.shape[2]) if betas is None else np.asarray(betas, dtype=float).ravel()
    n = min(b.size, shapedirs.shape[2])
    vertices = v_template + shapedirs[:, :, :n] @ b[:n]
    joints = regressor[:N_JOINTS] @ vertices
    return Skeleton(joints - joints[0], f"model:{path.name}")


@dataclasses.dataclass(frozen=True)
class HumanMotion:
    """A human body motion: SMPL body poses and root translation.

    Attributes:
        poses: axis-angle per joint, shape (n_frames, 22, 3) [rad]; joint 0 is the
            global orientation.
        trans: root translation, shape (n_frames, 3) [m].
        fps: frame rate [Hz].
        betas: shape coefficients (may be empty).
        gender: as recorded (``"neutral"`` when absent).
        up: the world's up axis, ``"z"`` (AMASS) or ``"y"``.
        source: the file it came from.
    """

    poses: np.ndarray
    trans: np.ndarray
    fps: float
    betas: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    gender: str = "neutral"
    up: str = "z"
    source: str = "<memory>"

    def __post_init__(self):
        for name in ("poses", "trans", "betas"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.poses.ndim != 3 or self.poses.shape[1:] != (N_JOINTS, 3):
            raise InputError(self.source, "poses", f"expected shape (n_frames, 22, 3), got {self.poses.shape}")
        if self.trans.shape != (self.poses.shape[0], 3):
            raise InputError(self.source, "trans", f"expected shape ({self.poses.shape[0]}, 3), got {self.trans.shape}")
        if self.up not in ("y", "z"):
            raise InputError(self.source, "up", f"expected 'y' or 'z', got {self.up!r}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.poses.shape[0])

    @property
    def duration_s(self) -> float:
        """Duration [s] from the first to the last frame."""
        return (self.n_frames - 1) / self.fps

    def to_z_up(self) -> HumanMotion:
        """The same motion in a z-up world (a no-op if already z-up).

        A y-up world maps to z-up by a +90° rotation about x (y → z, z → −y),
        applied to the root orientation and the translation.
        """
        if self.up == "z":
            return self
        r_up = _rot_x(np.pi / 2)
        root = rotation_matrices(self.poses[:, 0])
        poses = self.poses.copy()
        poses[:, 0] = matrix_to_axis_angle(r_up @ root)
        return dataclasses.replace(self, poses=poses, trans=self.trans @ r_up.T, up="z")


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_matrices(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, vectorized.

    Args:
        axis_angle: shape (..., 3) [rad].

    Returns:
        rotation matrices, shape (..., 3, 3).
    """
    aa = np.asarray(axis_angle, dtype=float)
    theta = np.linalg.norm(aa, axis=-1, keepdims=True)
    small = theta < 1e-8
    axis = np.where(small, 0.0, aa / np.where(small, 1.0, theta))
    theta = theta[..., 0]
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(aa.shape[:-1] + (3, 3))
    s = np.sin(theta)[..., None, None]
    c = (1.0 - np.cos(theta))[..., None, None]
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + s * k + c * (k @ k)


def matrix_to_axis_angle(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_matrices` (via scipy), shape (..., 3, 3) → (..., 3)."""
    from scipy.spatial.transform import Rotation

    rot = np.array(rot, dtype=float)  # a writable copy: scipy rejects read-only buffers
    flat = Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_rotvec()
    return flat.reshape(rot.shape[:-2] + (3,))


def forward_kinematics(poses: np.ndarray, trans: np.ndarray, skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions and orientations for all frames at once.

    The loop runs over the 22 joints of the tree (in topological order); every
    operation inside it is vectorized over frames.

    Args:
        poses: axis-angle, shape (n_frames, 22, 3) [rad].
        trans: root translation, shape (n_frames, 3) [m].
        skeleton: rest joints.

    Returns:
        ``(positions, rotations)``: shapes (n_frames, 22, 3) [m] and
        (n_frames, 22, 3, 3), in the motion's world frame.
    """
    poses = np.asarray(poses, dtype=float)
    trans = np.asarray(trans, dtype=float)
    local = rotation_matrices(poses)
    offsets = skeleton.offsets
    n = poses.shape[0]
    rotations = np.empty((n, N_JOINTS, 3, 3))
    positions = np.empty((n, N_JOINTS, 3))
    rotations[:, 0] = local[:, 0]
    positions[:, 0] = trans + skeleton.joints[0]
    for i in range(1, N_JOINTS):
        p = PARENTS[i]
        rotations[:, i] = rotations[:, p] @ local[:, i]
        positions[:, i] = positions[:, p] + rotations[:, p] @ offsets[i]
    return positions, rotations


def _open_npz(path: Path):
    return open_npz(path)


def _scalar(data, path: Path, key: str):
    arr = np.asarray(data[key])
    if arr.size != 1:
        raise InputError(path, key, f"expected a scalar, got shape {arr.shape}")
    return arr.reshape(()).item()


def read_frames(data, path: Path, key: str, widths: tuple[int, ...] | None = None) -> np.ndarray:
    """A per-frame array of an ``.npz``: numeric, shape (n_frames >= 2, width), finite.

    Args:
        data: the opened archive.
        key: the field (``"poses"``, ``"q"``, ...).
        widths: accepted widths (None: any).

    Raises:
        InputError: naming ``path`` and ``key``.
    """
    try:
        raw = np.asarray(data[key])
    except (ValueError, TypeError) as exc:   # e.g. an object array (allow_pickle=False)
        raise InputError(path, key, f"unreadable ({exc})") from None
    if raw.dtype.kind not in "iuf":
        raise InputError(path, key, f"expected real numbers, got dtype {raw.dtype}")
    arr = raw.astype(float)
    if arr.ndim != 2 or (widths is not None and arr.shape[1] not in widths):
        expected = "|".join(map(str, widths)) if widths else "width"
        raise InputError(path, key, f"expected shape (n_frames, {expected}), got {arr.shape}")
    if arr.shape[0] < 2:
        raise InputError(path, key, f"need at least 2 frames, got {arr.shape[0]}")
    limits.check("FRAMES", arr.shape[0], path, key, f"{arr.shape[0]:,} frames")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InputError(path, key, f"non-finite value (NaN or inf) at frame {bad}")
    return arr


def _read_betas(data, path: Path) -> np.ndarray:
    """Shape coefficients: a vector (B,) or one row (1, B) of finite reals (empty when absent)."""
    if "betas" not in data:
        return np.zeros(0)
    try:
        raw = np.asarray(data["betas"])
    except (ValueError, TypeError) as exc:
        raise InputError(path, "betas", f"unreadable ({exc})") from None
    if raw.dtype.kind not in "iuf" or not (raw.ndim == 1 or (raw.ndim == 2 and raw.shape[0] == 1)):
        raise InputError(path, "betas", f"expected a vector of real numbers, got dtype {raw.dtype} shape {raw.shape}")
    betas = raw.astype(float).ravel()
    if not np.all(np.isfinite(betas)):
        raise InputError(path, "betas", "non-finite value (NaN or inf)")
    return betas


def _read_gender(data, path: Path) -> str:
    if "gender" not in data:
        return "neutral"
    try:
        value = _scalar(data, path, "gender")
    except (ValueError, TypeError) as exc:
        raise InputError(path, "gender", f"unreadable ({exc})") from None
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if not isinstance(value, str):
        raise InputError(path, "gender", f"expected a string, got {value!r}")
    return value


def read_rate(data, path: Path, key: str) -> float:
    """A frame rate [Hz] within :data:`FRAME_RATE_RANGE_HZ` stored as a scalar under ``key``."""
    try:
        value = _scalar(data, path, key)
    except (TypeError, ValueError):
        raise InputError(path, key, "unreadable") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(path, key, f"expected a number, got {value!r}")
    rate = float(value)
    lo, hi = FRAME_RATE_RANGE_HZ
    if not (np.isfinite(rate) and lo <= rate <= hi):
        raise InputError(path, key, f"expected a frame rate in [{lo:g}, {hi:g}] Hz, got {rate:g}")
    return rate


def is_robot_motion_file(path: str | os.PathLike) -> bool:
    """True if ``path`` is a robot-space clip (has ``joint_names`` and ``q``), not SMPL."""
    data = _open_npz(Path(path))
    return "q" in data and "joint_names" in data


def load_amass(path: str | os.PathLike, up: str = "z") -> HumanMotion:
    """Load an AMASS ``.npz`` demonstration.

    Reads ``poses`` (T×72, T×156 or T×165 axis-angle; only the 22 body joints are
    kept), ``trans`` (T×3, zeros when absent), ``betas``, ``gender`` and
    ``mocap_framerate`` (or ``mocap_frame_rate``). Every problem is an
    :class:`InputError` naming the file and the field.

    Args:
        path: the ``.npz`` file.
        up: the file's up axis: ``"z"`` for AMASS (default), ``"y"`` for y-up exports.
    """
    path = Path(path)
    try:
        data = _open_npz(path)
        if "poses" not in data:
            raise InputError(path, "poses", "missing (not an AMASS/SMPL demonstration)")
        poses = read_frames(data, path, "poses", POSE_WIDTHS)
        n = poses.shape[0]
        trans = read_frames(data, path, "trans", (3,)) if "trans" in data else np.zeros((n, 3))
        if trans.shape[0] != n:
            raise InputError(path, "trans", f"expected shape ({n}, 3), got {trans.shape}")
        fps_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in data), None)
        if fps_key is None:
            raise InputError(path, "mocap_framerate", "missing frame rate (mocap_framerate or mocap_frame_rate)")
        fps = read_rate(data, path, fps_key)
        betas = _read_betas(data, path)
        gender = _read_gender(data, path)
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise InputError(path, "", f"truncated or unreadable .npz ({exc})") from None
    body = poses[:, : 3 * N_JOINTS].reshape(n, N_JOINTS, 3)
    return HumanMotion(poses=body, trans=trans, fps=fps, betas=betas, gender=gender, up=up, source=str(path))
