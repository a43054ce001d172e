"""The Meshcat scene of a trajectory: where every visual is at every keyframe, and the camera.

:func:`build_scene` resamples the trajectory to the keyframe rate, runs the forward
kinematics of all keyframes at once, shifts the robot so that Meshcat's orbit camera
(which always looks at the world origin) looks at the upper body's centre, and
returns the setup commands (background, objects, static transforms, camera) with the
transforms (k, m, 4, 4) of the m visuals that move. The same scene feeds the HTML page
(:mod:`.page`) and the live viewer (:mod:`.viewer`).
"""
from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..._errors import InputError
from ...planning.trajectory import Trajectory
from ...robot_model.kinematics import joint_placements
from .commands import set_object, set_property, set_transform
from .visuals import Visual, preview_visuals

if TYPE_CHECKING:  # pragma: no cover
    from ...robot_model.model import Robot

__all__ = ["DEFAULT_FPS", "Scene", "build_scene"]

#: Keyframe rate of the exported animation [Hz]; the trajectory (100 Hz) is
#: subsampled to it (three.js interpolates between keys) to keep the page small.
DEFAULT_FPS = 30.0

#: Camera: azimuth from the robot's forward axis toward its left [deg], elevation [deg],
#: and the margin around the upper body's bounding box (1 = tight).
CAMERA_AZIMUTH_DEG = 20.0
CAMERA_ELEVATION_DEG = 12.0
CAMERA_MARGIN = 1.05
#: Meshcat's default perspective camera: vertical field of view [deg].
MESHCAT_FOV_DEG = 75.0
#: Page background (top and bottom of Meshcat's gradient), RGB in [0, 1].
BACKGROUND_RGB = (1.0, 1.0, 1.0)

_MESH_NODE = "/meshcat/wavesync"
_STATIC_EPS = 1e-9  # a visual whose transform changes less than this over the clip is static


# --------------------------------------------------------------------------- trajectories

def _columns(traj: Trajectory, robot: Robot) -> np.ndarray:
    """Index of each trajectory column in ``robot.joint_names``; errors name the file."""
    index = {n: i for i, n in enumerate(robot.joint_names)}
    unknown = [n for n in traj.joint_names if n not in index]
    if unknown:
        raise InputError(traj.source, "joint_names",
                         f"{len(unknown)} joint(s) not controlled by robot {robot.name!r}: {', '.join(unknown[:5])}"
                         f"{' ...' if len(unknown) > 5 else ''} (its joints: {', '.join(robot.joint_names)})")
    return np.array([index[n] for n in traj.joint_names], dtype=int)


def _resample(traj: Trajectory, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe times (k,) [s] from 0 and joint angles (k, n) at ``fps`` (never above the data's rate)."""
    rate_hz = traj.rate_hz
    if rate_hz is None:  # a Trajectory sets its rate on construction
        raise InputError(traj.source, "rate_hz", "the trajectory has no sample rate")
    if len(traj.t) == 1 or fps >= rate_hz:
        return traj.t - traj.t[0], np.array(traj.q)
    n = max(2, int(math.floor(traj.duration_s * fps + 1e-9)) + 1)
    times = np.linspace(0.0, traj.duration_s, n) if traj.duration_s > 0 else np.zeros(1)
    abs_t = traj.t[0] + times
    q = np.stack([np.interp(abs_t, traj.t, traj.q[:, j]) for j in range(traj.q.shape[1])], axis=1)
    return times, q


# --------------------------------------------------------------------------- scene


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """Everything Meshcat needs: setup commands and per-node keyframes."""

    setup: list[dict[str, Any]]          # lowered Meshcat commands (objects, static transforms, camera)
    times: np.ndarray                    # keyframe times (k,) [s], from 0
    moving: list[str]                    # Meshcat paths of the animated nodes
    T_moving: np.ndarray                 # their transforms (k, len(moving), 4, 4), root shift applied
    t0_s: float                          # the trajectory's first time stamp [s] (audio offset)


def _node(visual: Visual) -> str:
    return f"{_MESH_NODE}/{visual.name}"


def build_scene(traj: Trajectory, robot: Robot, fps: float, max_faces: int,
                cache_dir: str | os.PathLike | None) -> Scene:
    """The scene of ``traj`` on ``robot`` at ``fps`` keyframes per second (meshes of at most
    ``max_faces`` triangles, cached in ``cache_dir``).

    Raises:
        InputError: joints the robot does not control, or no frames.
    """
    import pinocchio as pin

    cols = _columns(traj, robot)
    times, q = _resample(traj, fps)
    visuals = preview_visuals(robot, max_faces=max_faces, cache_dir=cache_dir)
    model = robot.model
    data = model.createData()
    joint_ids = sorted({model.getJointId(v.joint) if v.joint != "universe" else 0 for v in visuals})
    slot = {j: k for k, j in enumerate(joint_ids)}
    q_ctrl = np.tile(np.asarray(robot.neutral, dtype=float), (len(q), 1))
    q_ctrl[:, cols] = q
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (len(q), 1))
    q_full[:, robot.q_index] = q_ctrl
    base_id = model.getFrameId(robot.profile.base_frame)
    T_world_base = None
    if len(q):
        pin.framesForwardKinematics(model, data, q_full[0])
        T_world_base = data.oMf[base_id].homogeneous.copy()
    T_world_joint = joint_placements(model, q_full, joint_ids)     # all keyframes at once
    if T_world_joint is None:        # a joint type numpy's kinematics does not play: Pinocchio's loop
        T_world_joint = np.empty((len(times), len(joint_ids), 4, 4))
        for k, x in enumerate(q_full):
            pin.forwardKinematics(model, data, x)
            for j in joint_ids:
                T_world_joint[k, slot[j]] = data.oMi[j].homogeneous
    T_local = np.stack([_meshcat_local(v) for v in visuals])
    ids = np.array([slot[model.getJointId(v.joint) if v.joint != "universe" else 0] for v in visuals])
    T_world_geom = T_world_joint[:, ids] @ T_local[None]            # (k, n_visuals, 4, 4)

    if T_world_base is None:  # _resample returns at least one keyframe
        raise InputError(traj.source, "t", "no frames to preview")
    look_at, cam_world = _camera(visuals, robot, T_world_geom, T_world_base)
    shift = np.eye(4)
    shift[:3, 3] = -look_at
    T_world_geom = shift[None, None] @ T_world_geom

    setup = [
        set_property("/Background", "top_color", list(BACKGROUND_RGB)),
        set_property("/Background", "bottom_color", list(BACKGROUND_RGB)),
        set_property("/Grid", "visible", False),
        set_property("/Axes", "visible", False),
        # Meshcat's camera sits in /Cameras/default/rotated (x, y, z)_rotated = (x, z, -y)_world
        # and orbits the world origin, where the root shift puts the upper body's centre.
        set_property("/Cameras/default/rotated/<object>", "position",
                      [float(cam_world[0]), float(cam_world[2]), float(-cam_world[1])]),
    ]
    moving, moving_idx = [], []
    for i, v in enumerate(visuals):
        setup.append(set_object(_node(v), v))
        setup.append(set_transform(_node(v), T_world_geom[0, i]))
        if np.max(np.abs(T_world_geom[:, i] - T_world_geom[0, i])) > _STATIC_EPS:
            moving.append(_node(v))
            moving_idx.append(i)
    return Scene(setup=setup, times=times, moving=moving, T_moving=T_world_geom[:, moving_idx],
                  t0_s=float(traj.t[0]))


def _meshcat_local(v: Visual) -> np.ndarray:
    """Placement of the Meshcat object in the joint frame (Meshcat cylinders run along y, URDF's along z)."""
    if v.kind != "cylinder":
        return v.T_joint_geom
    R_x = np.eye(4)
    R_x[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]
    return v.T_joint_geom @ R_x


def _camera(visuals: Sequence[Visual], robot: Robot, T_world_geom: np.ndarray,
            T_world_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Look-at point (3,) [m] (world) and camera position (3,) [m] relative to it.

    Frames the "upper body": the base and every link a controlled joint moves, over the
    whole clip; the camera looks from the robot's front, a little to its left and above.
    """
    model = robot.model
    moved = set()
    for name in robot.joint_names:
        moved.add(model.getJointId(name))
    for j in range(1, model.njoints):  # joints are numbered parents first
        if model.parents[j] in moved:
            moved.add(j)
    base_joint = model.frames[model.getFrameId(robot.profile.base_frame)].parentJoint
    keep = [i for i, v in enumerate(visuals)
            if (model.getJointId(v.joint) if v.joint != "universe" else 0) in moved | {base_joint}]
    if not keep:
        keep = list(range(len(visuals)))
    corners = np.stack([visuals[i].local_corners() for i in keep])                 # (m, 8, 3)
    T = T_world_geom[:, keep]                                                      # (k, m, 4, 4)
    pts = np.einsum("kmab,mcb->kmca", T[..., :3, :3], corners) + T[:, :, None, :3, 3]
    pts = pts.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    look_at = (lo + hi) / 2
    R = T_world_base[:3, :3]
    forward = R @ np.asarray(robot.profile.forward)
    up = R @ np.asarray(robot.profile.up)
    left = np.cross(up, forward)
    az, el = math.radians(CAMERA_AZIMUTH_DEG), math.radians(CAMERA_ELEVATION_DEG)
    direction = math.cos(el) * (math.cos(az) * forward + math.sin(az) * left) + math.sin(el) * up
    # The nearest distance at which every point is inside the view cone (for a square
    # window, the conservative case): a point at depth p·d along the view axis and
    # offset |p·u| across it needs distance >= p·d + margin·|p·u| / tan(fov/2).
    right = np.cross(direction, up)
    right /= np.linalg.norm(right)
    view_up = np.cross(right, direction)
    rel = pts - look_at
    across = np.maximum(np.abs(rel @ view_up), np.abs(rel @ right))
    distance = float(np.max(rel @ direction + CAMERA_MARGIN * across / math.tan(math.radians(MESHCAT_FOV_DEG) / 2)))
    return look_at, distance * direction
