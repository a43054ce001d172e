"""Preview a joint trajectory in Meshcat: a self-contained HTML page or a live viewer.

:func:`export_html` writes one HTML file that plays the animation in a browser with
no network: Meshcat's viewer script is inlined, the scene (light preview meshes,
per-link keyframes) is embedded as base64 msgpack commands, and ``speech.wav`` may be
embedded as an ``<audio>`` element that restarts with the animation. :func:`serve`
starts Meshcat's local server and plays the trajectory in real time.

Preview meshes are the URDF's ``<visual>`` geometry, placed on the Pinocchio model's
joints as ``pin.buildGeomFromUrdf(..., VISUAL)`` places them, decimated with
``fast_simplification`` to about :data:`DEFAULT_MAX_FACES` triangles each and cached
under ``$XDG_CACHE_HOME/wavesync-motion/preview/meshes/`` (keyed by the sha256 of the
mesh file, its scale and the decimation settings). A warm export therefore never
parses or decimates a full-resolution mesh.

Conventions: transforms are 4×4 homogeneous matrices ``T_world_geom`` in the world
frame of the fixed-base Pinocchio model; quaternions sent to three.js are ``xyzw``.
"""
from __future__ import annotations

import base64
import contextlib
import dataclasses
import hashlib
import html
import importlib.util
import io
import json
import logging
import math
import os
import signal
import subprocess
import threading
import time
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import fast_simplification
import numpy as np
import umsgpack

from .._errors import InputError, ProfileError
from .._io import captured_native_stderr, native_excerpt, write_npz_atomic, write_text_atomic
from ..planning.trajectory import Trajectory, load_trajectory
from ..robot_model.kinematics import joint_placements
from ..robot_model.meshes import mesh_not_found, resolve_mesh

if TYPE_CHECKING:  # pragma: no cover
    from ..robot_model.model import Robot

logger = logging.getLogger(__name__)

#: Keyframe rate of the exported animation [Hz]; the trajectory (100 Hz) is
#: subsampled to it (three.js interpolates between keys) to keep the page small.
DEFAULT_FPS = 30.0
#: Triangle budget of one preview mesh. 2,000 keeps the G1 (35 visuals, 290k
#: triangles at full resolution) at ~65k triangles, ~1.6 MB of base64 in the page.
DEFAULT_MAX_FACES = 2000
#: How many times the HTML animation repeats after loading (then it holds the last pose).
DEFAULT_REPETITIONS = 1000
#: Size budget of ``preview.html`` [bytes] at any dialogue length (see :func:`export_html`).
PREVIEW_MAX_BYTES = 10_000_000
#: The largest share of the budget the embedded audio (with the fixed parts: Meshcat's
#: script and the meshes) may take; longer audio is linked, not embedded.
AUDIO_MAX_SHARE = 0.75
#: Camera: azimuth from the robot's forward axis toward its left [deg], elevation [deg],
#: and the margin around the upper body's bounding box (1 = tight).
CAMERA_AZIMUTH_DEG = 20.0
CAMERA_ELEVATION_DEG = 12.0
CAMERA_MARGIN = 1.05
#: Meshcat's default perspective camera: vertical field of view [deg].
MESHCAT_FOV_DEG = 75.0
#: Page background (top and bottom of Meshcat's gradient), RGB in [0, 1].
BACKGROUND_RGB = (1.0, 1.0, 1.0)

#: Bump when the cache layout or the decimation algorithm changes.
_CACHE_VERSION = 2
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


# --------------------------------------------------------------------------- preview geometry

@dataclasses.dataclass(frozen=True, eq=False)
class Visual:
    """One visual element of the robot, ready for Meshcat.

    Attributes:
        name: Pinocchio's geometry name (unique), e.g. ``"pelvis_0"``.
        joint: the parent joint's name (``"universe"`` for the fixed base).
        T_joint_geom: placement in the parent joint's frame, shape (4, 4).
        rgba: colour, shape (4,) in [0, 1].
        kind: ``"mesh"``, ``"box"``, ``"sphere"`` or ``"cylinder"``.
        size: box lengths (3,) [m], sphere (radius,), cylinder (radius, length) [m];
            empty for meshes.
        vertices: mesh vertices (V, 3) [m], scale applied (float32); None otherwise.
        faces: mesh triangles (F, 3) (uint32); None otherwise.
    """

    name: str
    joint: str
    T_joint_geom: np.ndarray
    rgba: np.ndarray
    kind: str
    size: tuple[float, ...] = ()
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None

    @property
    def n_faces(self) -> int:
        """Number of triangles (0 for a primitive shape)."""
        return 0 if self.faces is None else len(self.faces)

    def local_corners(self) -> np.ndarray:
        """Corners of the geometry's bounding box in its own frame, shape (8, 3) [m]."""
        if self.kind == "mesh":
            if self.vertices is None:
                raise InputError(self.name, "vertices", "a mesh visual has no vertices")
            lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        elif self.kind == "box":
            hi = np.asarray(self.size) / 2
            lo = -hi
        elif self.kind == "sphere":
            hi = np.full(3, self.size[0])
            lo = -hi
        else:  # cylinder along z (URDF)
            hi = np.array([self.size[0], self.size[0], self.size[1] / 2])
            lo = -hi
        return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wavesync-motion" / "preview"


def preview_visuals(robot: Robot, max_faces: int = DEFAULT_MAX_FACES,
                    cache_dir: str | os.PathLike | None = None) -> tuple[Visual, ...]:
    """The robot's visual geometry with meshes decimated to ``max_faces`` triangles each.

    The URDF's ``<visual>`` elements are placed on the Pinocchio model's joints
    exactly as ``pin.buildGeomFromUrdf(..., VISUAL)`` places them (a test checks it);
    reading them directly skips the full-resolution mesh loading that Pinocchio does
    (1 s for the G1). Decimated meshes are cached (see the module docstring);
    ``cache_dir`` overrides ``$XDG_CACHE_HOME/wavesync-motion/preview``.

    Raises:
        InputError: a URDF visual that cannot be read (naming the URDF and the link).
    """
    if max_faces < 4:
        raise InputError("max_faces", "", f"expected at least 4 triangles per mesh, got {max_faces}")

    import pinocchio as pin

    root = Path(cache_dir) if cache_dir is not None else _cache_root()
    urdf = Path(robot.urdf_path)
    try:
        tree = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(str(urdf), "", f"cannot parse the URDF ({exc})") from None
    colors = {m.get("name"): _rgba(m, urdf) for m in tree.findall("material") if m.find("color") is not None}
    model = robot.model
    out = []
    for link in tree.findall("link"):
        name = link.get("name", "")
        visuals = link.findall("visual")
        if not visuals:
            continue
        if not model.existFrame(name, pin.FrameType.BODY):
            raise InputError(str(urdf), f"link {name}", "no body of that name in the Pinocchio model")
        frame = model.frames[model.getFrameId(name, pin.FrameType.BODY)]
        joint = model.names[frame.parentJoint]
        for k, visual in enumerate(visuals):
            where = f"link {name}: visual[{k}]"
            T_joint_geom = np.asarray(frame.placement.homogeneous) @ _origin(visual.find("origin"), urdf, where)
            material = visual.find("material")
            rgba: tuple[float, ...] = _DEFAULT_RGBA
            if material is not None:
                rgba = _rgba(material, urdf) if material.find("color") is not None \
                    else colors.get(material.get("name"), _DEFAULT_RGBA)
            geometry = visual.find("geometry")
            shape = geometry[0] if geometry is not None and len(geometry) else None
            common = dict(name=f"{name}_{k}", joint=joint, T_joint_geom=T_joint_geom, rgba=np.asarray(rgba))
            if shape is None:
                raise InputError(str(urdf), where, "no <geometry>")
            if shape.tag == "mesh":
                mesh_path = _resolve_uri(shape.get("filename", ""), urdf, where)
                scale = _floats(shape.get("scale", "1 1 1"), 3, urdf, f"{where}: mesh scale")
                vertices, faces = _preview_mesh(mesh_path, scale, max_faces, root / "meshes", where)
                out.append(Visual(kind="mesh", vertices=vertices, faces=faces, **common))
            elif shape.tag == "box":
                out.append(Visual(kind="box", size=_floats(shape.get("size"), 3, urdf, f"{where}: box size"),
                                  **common))
            elif shape.tag == "sphere":
                out.append(Visual(kind="sphere", size=_floats(shape.get("radius"), 1, urdf, f"{where}: radius"),
                                  **common))
            elif shape.tag == "cylinder":
                radius = _floats(shape.get("radius"), 1, urdf, f"{where}: radius")
                length = _floats(shape.get("length"), 1, urdf, f"{where}: length")
                out.append(Visual(kind="cylinder", size=radius + length, **common))
            else:
                logger.warning("preview: %s: %s has an unsupported geometry <%s>; skipped", urdf, where, shape.tag)
    return tuple(out)


#: Colour of a visual without a material (Pinocchio's default meshColor).
_DEFAULT_RGBA = (0.9, 0.9, 0.9, 1.0)


def _floats(text: str | None, n: int, urdf: Path, field: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in (text or "").split())
    except ValueError:
        values = ()
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise InputError(str(urdf), field, f"expected {n} numbers, got {text!r}")
    return values


def _rgba(element, urdf: Path) -> tuple[float, ...]:
    return _floats(element.find("color").get("rgba"), 4, urdf, f"material {element.get('name', '')}: rgba")


def _origin(element, urdf: Path, where: str) -> np.ndarray:
    import pinocchio as pin

    T = np.eye(4)
    if element is not None:
        T[:3, 3] = _floats(element.get("xyz", "0 0 0"), 3, urdf, f"{where}: origin xyz")
        T[:3, :3] = pin.rpy.rpyToMatrix(*_floats(element.get("rpy", "0 0 0"), 3, urdf, f"{where}: origin rpy"))
    return T


def _resolve_uri(uri: str, urdf: Path, where: str) -> Path:
    """The mesh file ``uri`` names: :func:`~.meshes.resolve_mesh`, the resolver the IK and
    the collision model use (relative to the URDF, ``package://`` in the ROS search).

    Raises:
        ProfileError: not found, naming the URDF, the link and the path (as
            :func:`~.meshes.urdf_meshes` does).
    """
    path, tried = resolve_mesh(uri, urdf)
    if path is None:
        raise ProfileError(str(urdf), where, mesh_not_found(uri, tried))
    return path


def _preview_mesh(path: Path, scale: Sequence[float], max_faces: int, mesh_cache: Path,
                  where: str) -> tuple[np.ndarray, np.ndarray]:
    """A decimated mesh, vertices (V, 3) [m] with ``scale`` applied and faces (F, 3), from the cache if there."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(str(path), "", f"cannot read the mesh of {where} ({exc})") from None
    scale_xyz = np.asarray(scale, dtype=float)
    settings = json.dumps([_CACHE_VERSION, max_faces, scale_xyz.round(9).tolist()]).encode()
    key = hashlib.sha256(data + settings).hexdigest()[:32]
    cached = mesh_cache / f"{key}.npz"
    if cached.is_file():
        try:
            with np.load(cached, allow_pickle=False) as npz:
                return npz["vertices"], npz["faces"]
        except (OSError, ValueError, KeyError):
            logger.warning("ignoring unreadable preview mesh cache %s", cached)
    if path.suffix.lower() == ".stl":
        vertices, faces = _read_stl(data, path)
        vertices = (vertices * scale_xyz).astype(np.float32)
    else:  # OBJ, DAE, ...: let coal (assimp, as Pinocchio does) read it, with the scale applied
        vertices, faces = _read_with_coal(path, scale_xyz)
    vertices, faces = _decimate(vertices, faces, max_faces)
    with contextlib.suppress(OSError):
        write_npz_atomic(cached, vertices=vertices, faces=faces)
    return vertices, faces


def _read_stl(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Binary or ASCII STL → merged vertices (V, 3) float32 and triangles (F, 3) uint32."""
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    if n >= 0 and len(data) == 84 + 50 * n:
        rec = np.frombuffer(data, dtype=np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]),
                            count=n, offset=84)
        corners = rec["v"].reshape(-1, 3)
    elif data.lstrip()[:5].lower() == b"solid":
        text = data.decode("ascii", errors="replace").split()
        vals = [text[i + 1:i + 4] for i, tok in enumerate(text) if tok == "vertex"]
        try:
            corners = np.array(vals, dtype=np.float32).reshape(-1, 3)
        except ValueError as exc:
            raise InputError(str(path), "vertex", f"malformed ASCII STL ({exc})") from None
        if len(corners) % 3:
            raise InputError(str(path), "facet", "ASCII STL vertex count is not a multiple of 3")
    else:
        raise InputError(str(path), "", "not a valid STL file (neither binary nor ASCII)")
    return _merge(corners.astype(np.float32))


def _merge(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle soup (3F, 3) → shared vertices and non-degenerate triangles."""
    rows = np.ascontiguousarray(corners).view(np.dtype((np.void, 12))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    vertices = corners[first]
    faces = inverse.reshape(-1, 3).astype(np.uint32)
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return vertices, faces[ok]


def _read_with_coal(path: Path, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import coal

    with captured_native_stderr() as err:
        try:
            bvh = coal.MeshLoader().load(str(path), scale)
        except (RuntimeError, ValueError) as exc:
            failure: Exception | None = exc
        else:
            failure = None
    if failure is not None:
        detail = native_excerpt(err.text, str(failure)) or type(failure).__name__
        raise InputError(str(path), "", f"cannot read the mesh ({detail})")
    vertices = np.asarray(bvh.vertices(), dtype=np.float32)
    faces = np.array([[t[0], t[1], t[2]] for t in (bvh.tri_indices(i) for i in range(bvh.num_tris))],
                     dtype=np.uint32).reshape(-1, 3)
    return vertices, faces


def _decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric decimation (fast_simplification) to about ``max_faces`` triangles.

    The quadric collapse refuses to go on for a few meshes (the G1's pelvis contour stops
    at 8.9k of 19k triangles); those are then clustered on a coarsening vertex grid.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float32)
    faces = np.ascontiguousarray(faces, dtype=np.uint32)
    if len(faces) > max_faces:
        v, f = fast_simplification.simplify(vertices, faces.astype(np.int32),
                                            target_reduction=1.0 - max_faces / len(faces))
        if len(f) > 0:
            vertices, faces = np.ascontiguousarray(v, dtype=np.float32), np.ascontiguousarray(f, dtype=np.uint32)
    if len(faces) > _CLUSTER_SLACK * max_faces:
        vertices, faces = _cluster(vertices, faces, max_faces)
    return vertices, faces


#: Decimation results above this multiple of the budget fall back to vertex clustering.
_CLUSTER_SLACK = 1.5


def _cluster(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices of each grid cell (coarser until within budget)."""
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    cells = 4.0 * math.sqrt(max_faces)  # a surface of n×n cells has ~2n² triangles; start finer
    while True:
        cell = diag / cells
        ijk = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
        keys = (ijk[:, 0] * (1 << 21) + ijk[:, 1]) * (1 << 21) + ijk[:, 2]
        _, inverse = np.unique(keys, return_inverse=True)
        counts = np.bincount(inverse).astype(np.float32)
        merged = np.stack([np.bincount(inverse, vertices[:, k]) for k in range(3)], axis=1) / counts[:, None]
        f = inverse[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        fs = np.sort(f, axis=1).astype(np.int64)
        _, first = np.unique((fs[:, 0] * (1 << 21) + fs[:, 1]) * (1 << 21) + fs[:, 2], return_index=True)
        f = f[np.sort(first)]
        if len(f) <= max_faces or cells <= 8:
            return merged.astype(np.float32), f.astype(np.uint32)
        cells /= 1.25


# --------------------------------------------------------------------------- scene

@dataclasses.dataclass(frozen=True, eq=False)
class _Scene:
    """Everything Meshcat needs: setup commands and per-node keyframes."""

    setup: list[dict[str, Any]]          # lowered Meshcat commands (objects, static transforms, camera)
    times: np.ndarray                    # keyframe times (k,) [s], from 0
    moving: list[str]                    # Meshcat paths of the animated nodes
    T_moving: np.ndarray                 # their transforms (k, len(moving), 4, 4), root shift applied
    t0_s: float                          # the trajectory's first time stamp [s] (audio offset)


def _node(visual: Visual) -> str:
    return f"{_MESH_NODE}/{visual.name}"


def _build_scene(traj: Trajectory, robot: Robot, fps: float, max_faces: int,
                 cache_dir: str | os.PathLike | None) -> _Scene:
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
        _set_property("/Background", "top_color", list(BACKGROUND_RGB)),
        _set_property("/Background", "bottom_color", list(BACKGROUND_RGB)),
        _set_property("/Grid", "visible", False),
        _set_property("/Axes", "visible", False),
        # Meshcat's camera sits in /Cameras/default/rotated (x, y, z)_rotated = (x, z, -y)_world
        # and orbits the world origin, where the root shift puts the upper body's centre.
        _set_property("/Cameras/default/rotated/<object>", "position",
                      [float(cam_world[0]), float(cam_world[2]), float(-cam_world[1])]),
    ]
    moving, moving_idx = [], []
    for i, v in enumerate(visuals):
        setup.append(_set_object(_node(v), v))
        setup.append(_set_transform(_node(v), T_world_geom[0, i]))
        if np.max(np.abs(T_world_geom[:, i] - T_world_geom[0, i])) > _STATIC_EPS:
            moving.append(_node(v))
            moving_idx.append(i)
    return _Scene(setup=setup, times=times, moving=moving, T_moving=T_world_geom[:, moving_idx],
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


# --------------------------------------------------------------------------- Meshcat commands

def _uuid(*parts: str) -> str:
    """Deterministic UUIDs so the same inputs give the same page."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "wavesync-motion/" + "/".join(parts)))


def _set_property(path: str, key: str, value: Any) -> dict[str, Any]:
    return {"type": "set_property", "path": path, "property": key, "value": value}


def _set_transform(path: str, T: np.ndarray) -> dict[str, Any]:
    return {"type": "set_transform", "path": path, "matrix": _f32(np.asarray(T).T.ravel())}


def _f32(a: np.ndarray):
    """A float32 typed array as Meshcat's msgpack extension (0x17 → Float32Array)."""
    return umsgpack.Ext(0x17, np.ascontiguousarray(a, dtype="<f4").tobytes())


def _u32(a: np.ndarray):
    return umsgpack.Ext(0x16, np.ascontiguousarray(a, dtype="<u4").tobytes())


def _set_object(path: str, v: Visual) -> dict[str, Any]:
    geom_uuid, mat_uuid, obj_uuid = (_uuid(v.name, part) for part in ("geometry", "material", "object"))
    geometry: dict[str, Any]
    if v.kind == "mesh":
        if v.vertices is None or v.faces is None:
            raise InputError(v.name, "vertices", "a mesh visual has no vertices or faces")
        geometry = {"uuid": geom_uuid, "type": "BufferGeometry",
                    "data": {"attributes": {"position": {"itemSize": 3, "type": "Float32Array",
                                                         "array": _f32(v.vertices.ravel()), "normalized": False}},
                             "index": {"itemSize": 1, "type": "Uint32Array", "array": _u32(v.faces.ravel()),
                                       "normalized": False}}}
    elif v.kind == "box":
        geometry = {"uuid": geom_uuid, "type": "BoxGeometry",
                    "width": v.size[0], "height": v.size[1], "depth": v.size[2]}
    elif v.kind == "sphere":
        geometry = {"uuid": geom_uuid, "type": "SphereGeometry", "radius": v.size[0],
                    "widthSegments": 20, "heightSegments": 20}
    else:
        geometry = {"uuid": geom_uuid, "type": "CylinderGeometry", "radiusTop": v.size[0],
                    "radiusBottom": v.size[0], "height": v.size[1], "radialSegments": 32}
    r, g, b, a = (float(c) for c in v.rgba)
    color = (int(round(255 * r)) << 16) | (int(round(255 * g)) << 8) | int(round(255 * b))
    material = {"uuid": mat_uuid, "type": "MeshPhongMaterial", "color": color, "reflectivity": 0.5,
                "side": 2, "transparent": a < 1.0, "opacity": a}
    return {"type": "set_object", "path": path,
            "object": {"metadata": {"version": 4.5, "type": "Object"},
                       "geometries": [geometry], "materials": [material],
                       "object": {"uuid": obj_uuid, "type": "Mesh", "geometry": geom_uuid, "material": mat_uuid,
                                  "matrix": [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]}}}


def _set_animation(scene: _Scene, repetitions: int, play: bool = True) -> dict[str, Any]:
    times = _f32(scene.times)
    quats = _quat_xyzw(scene.T_moving[..., :3, :3])               # (k, m, 4)
    quats = _continuous(quats)
    clips = []
    for i, path in enumerate(scene.moving):
        tracks = [
            {"name": ".position", "type": "vector3", "times": times, "values": _f32(scene.T_moving[:, i, :3, 3])},
            {"name": ".quaternion", "type": "quaternion", "times": times, "values": _f32(quats[:, i])},
        ]
        # fps 1: key times are in seconds (three.js scales them by 1/fps).
        clips.append({"path": path, "clip": {"fps": 1, "name": "default", "tracks": tracks}})
    return {"type": "set_animation", "path": "", "animations": clips,
            "options": {"play": play, "repetitions": repetitions}}


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) → unit quaternions (..., 4) in three.js order x, y, z, w.

    Shepperd's method: take the square root of the largest of 4w², 4x², 4y², 4z² and
    recover the other components from the off-diagonal sums/differences.
    """
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    four_sq = np.stack([1 + tr, 1 + 2 * m[:, 0, 0] - tr, 1 + 2 * m[:, 1, 1] - tr, 1 + 2 * m[:, 2, 2] - tr], axis=1)
    best = np.argmax(four_sq, axis=1)
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s01, s02, s12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    #            w    x    y    z    (times 4·q_best)
    table = {0: (None, d21, d02, d10), 1: (d21, None, s01, s02), 2: (d02, s01, None, s12), 3: (d10, s02, s12, None)}
    wxyz = np.empty((len(m), 4))
    for c, parts in table.items():
        sel = best == c
        qc = np.sqrt(np.maximum(four_sq[sel, c], 1e-300)) / 2
        for axis, part in enumerate(parts):
            wxyz[sel, axis] = qc if part is None else part[sel] / (4 * qc)
    wxyz /= np.linalg.norm(wxyz, axis=1, keepdims=True)
    return wxyz[:, [1, 2, 3, 0]].reshape(R.shape[:-2] + (4,))


def _continuous(quats: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions (k, m, 4) are in the same hemisphere."""
    out = np.array(quats)
    for k in range(1, len(out)):
        flip = np.sum(out[k] * out[k - 1], axis=-1) < 0
        out[k, flip] *= -1
    return out


def _pack(cmd: Mapping[str, Any]) -> bytes:
    return umsgpack.packb(cmd, force_float_precision="single")


# --------------------------------------------------------------------------- HTML export

_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; background: #ffffff; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#wavesync-note {{ position: fixed; left: 12px; bottom: 12px; z-index: 10; font: 12px sans-serif; color: #555; }}
#wavesync-sound {{ position: fixed; left: 12px; top: 12px; z-index: 10; font: 14px sans-serif;
  padding: 6px 10px; border: 1px solid #999; border-radius: 4px; background: #f4f4f4; cursor: pointer; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{meshcat_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = [{commands}];
  for (var i = 0; i < commands.length; i++) {{
    var raw = atob(commands[i]);
    var bytes = new Uint8Array(raw.length);
    for (var j = 0; j < raw.length; j++) bytes[j] = raw.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
}})();
</script>
{audio}
<script>
// preview.html#t=1.5 shows the pose at 1.5 s, paused (for stills and tests).
(function () {{
  var m = /[#&]t=([0-9.]+)/.exec(location.hash);
  if (!m) return;
  var audio = document.getElementById("wavesync-audio");
  if (audio) audio.pause();
  viewer.animator.pause();
  viewer.animator.seek(parseFloat(m[1]));
}})();
</script>
</body>
</html>
"""

_AUDIO = """<audio id="wavesync-audio" preload="auto" src="{src}"></audio>
<button id="wavesync-sound" type="button">&#9654; play with sound</button>
<script>
(function () {{
  var audio = document.getElementById("wavesync-audio");
  function restart() {{
    viewer.animator.reset();
    viewer.animator.play();
    audio.currentTime = {t0};
    return audio.play();
  }}
  document.getElementById("wavesync-sound").onclick = function () {{ restart(); }};
  // Browsers block sound before a user gesture; try once, keep the button either way.
  if (!/[#&]t=/.test(location.hash)) restart().catch(function () {{ viewer.animator.play(); }});
}})();
</script>"""


#: What ``embed(value, "js")`` escapes beyond JSON: a ``</script>`` or ``<!--`` inside a
#: string literal would end the script element; U+2028/2029 end a JS line.
_JS_UNSAFE = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}


def embed(value: Any, context: Literal["html", "js"]) -> str:
    """The one way a value enters the page.

    ``"html"``: text or an attribute value (``html.escape`` with quotes), for the title
    and attributes. ``"js"``: a JavaScript (JSON) literal that is safe inside a
    ``<script>`` element, for every string or number the scripts read: ``json.dumps``
    with ``<``, ``>``, ``&``, U+2028 and U+2029 as unicode escapes.
    """
    if context == "html":
        return html.escape(str(value), quote=True)
    if context == "js":
        text = json.dumps(value, ensure_ascii=False, allow_nan=False)
        for ch, esc in _JS_UNSAFE.items():
            text = text.replace(ch, esc)
        return text
    raise ValueError(f"unknown context {context!r}")


def _meshcat_js() -> str:
    """Meshcat's viewer bundle, found without importing ``meshcat`` (which loads zmq and tornado)."""
    spec = importlib.util.find_spec("meshcat")
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    for folder in folders:
        path = Path(folder) / "viewer" / "dist" / "main.min.js"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise InputError("meshcat", "viewer/dist/main.min.js", "Meshcat's viewer script is missing "
                                                           "(pip install meshcat)")


def _wav_bytes(audio: str | os.PathLike | bytes) -> bytes:
    from ..speech.wav import decode_wav

    if isinstance(audio, (bytes, bytearray)):
        data, source = bytes(audio), "<audio bytes>"
    else:
        source = str(audio)
        try:
            data = Path(audio).read_bytes()
        except OSError as exc:
            raise InputError(source, "", f"cannot read the audio ({exc})") from None
    if len(data) < 12 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        raise InputError(source, "", "not a RIFF/WAVE file")
    decode_wav(data, source)  # a corrupt file is an error, never embedded
    return data


def export_html(trajectory: str | os.PathLike | Mapping[str, Any] | Trajectory, robot: Robot,
                path: str | os.PathLike, audio: str | os.PathLike | bytes | None = None, *,
                fps: float = DEFAULT_FPS, max_faces: int = DEFAULT_MAX_FACES,
                repetitions: int = DEFAULT_REPETITIONS, cache_dir: str | os.PathLike | None = None,
                max_bytes: float = PREVIEW_MAX_BYTES) -> Path:
    """Write a self-contained HTML page that plays ``trajectory`` on ``robot``.

    The page needs no network: Meshcat's viewer script, the preview meshes, the
    keyframes and the audio are all inlined. It starts playing on load (muted unless
    the browser allows autoplay with sound; a button restarts it with sound).

    Args:
        trajectory: a ``trajectory.npz`` path, an output folder, arrays
            (``t`` (T,) [s], ``q`` (T, n) [rad], ``joint_names`` (n,)) or a
            :class:`Trajectory`; its joints must be controlled joints of ``robot``
            (the others stay at the neutral pose).
        robot: the robot to draw.
        path: the HTML file to write (atomically).
        audio: a WAV file (or its bytes) to embed, e.g. the output folder's
            ``speech.wav``; its time 0 is the trajectory's ``t = 0``. It is
            validated like :func:`~.speech.read_wav` reads it (16-bit PCM, a valid
            sample rate, whole frames); a corrupt file is an error.
        fps: keyframe rate [Hz] (subsampled from the trajectory; never upsampled).
        max_faces: triangle budget of each preview mesh.
        repetitions: how many times the animation loops.
        cache_dir: the preview mesh cache (default ``$XDG_CACHE_HOME/wavesync-motion/preview``).
        max_bytes: the page's size budget. A long dialogue stays within it: the audio
            is embedded while it takes at most :data:`AUDIO_MAX_SHARE` of it, else
            linked by name when it is a file next to the page (an output folder's
            ``speech.wav``), else left out; then the keyframes are decimated (every
            k-th kept). The page says which, in a note in its corner, and it is logged.

    Returns:
        ``path`` as a :class:`Path`.

    Raises:
        InputError: a missing or malformed trajectory or audio, or joint names the
            robot does not control (naming the file and the field).
    """
    if not fps > 0:
        raise InputError("fps", "", f"expected a positive keyframe rate [Hz], got {fps!r}")
    traj = load_trajectory(trajectory)
    wav = _wav_bytes(audio) if audio is not None else None
    scene = _build_scene(traj, robot, fps, max_faces, cache_dir)
    out = Path(path)

    def encode(cmds: Sequence[Mapping[str, Any]]) -> str:
        return ",\n".join(embed(base64.b64encode(_pack(c)).decode("ascii"), "js") for c in cmds)

    setup = encode(scene.setup)
    js = _meshcat_js()
    fixed = len(_PAGE) + len(_AUDIO) + len(js) + len(setup) + 2000
    notes = []
    src = None
    if wav is not None:           # embedded while it fits its share of the budget, else linked
        data_url = "data:audio/wav;base64," + base64.b64encode(wav).decode("ascii")
        if fixed + len(data_url) <= AUDIO_MAX_SHARE * max_bytes:
            src = data_url
        elif isinstance(audio, (str, os.PathLike)) and Path(audio).resolve().parent == out.resolve().parent:
            src = Path(audio).name
            notes.append(f"the audio is linked ({Path(audio).name}, next to this page), not embedded")
        else:
            notes.append("the audio is left out (too long to embed)")
    audio_html = "" if src is None else _AUDIO.format(src=embed(src, "html"),
                                                      t0=embed(round(max(0.0, scene.t0_s), 6), "js"))
    animation = encode([_set_animation(scene, repetitions=repetitions, play=True)])
    budget = max_bytes - fixed - len(audio_html)
    step = 1
    while len(animation) > budget and len(scene.times) // step > 2:
        step = max(step + 1, math.ceil(step * len(animation) / max(budget, 1)))
        thinned = dataclasses.replace(scene, times=scene.times[::step], T_moving=scene.T_moving[::step])
        animation = encode([_set_animation(thinned, repetitions=repetitions, play=True)])
    if step > 1:
        rate = fps / step
        notes.insert(0, f"keyframes decimated from {fps:g} to {rate:.3g} per second to stay under "
                        f"{max_bytes / 1e6:g} MB")
        logger.warning("%s: %s", out, "; ".join(notes))
    elif notes:
        logger.warning("%s: %s", out, "; ".join(notes))
    note_html = "" if not notes else f'<div id="wavesync-note">{embed("; ".join(notes), "html")}</div>'
    page = _PAGE.format(title=embed(f"wavesync preview: {robot.name}", "html"), meshcat_js=js,
                        commands=setup + ",\n" + animation, audio=audio_html + note_html)
    write_text_atomic(out, page)
    logger.info("wrote %s (%.1f MB, %d keyframes, %d moving links)", out, len(page) / 1e6,
                len(scene.times) // step, len(scene.moving))
    return out


# --------------------------------------------------------------------------- live viewer

class _Lowered:
    """Adapter: Meshcat's ViewerWindow.send wants an object with ``lower()``."""

    __slots__ = ("cmd",)

    def __init__(self, cmd: dict[str, Any]):
        self.cmd = cmd

    def lower(self) -> dict[str, Any]:
        return self.cmd


#: How long [s] the Meshcat server gets to stop after SIGTERM before it is killed.
SERVER_STOP_TIMEOUT_S = 5.0


def serve(trajectory: str | os.PathLike | Mapping[str, Any] | Trajectory, robot: Robot, *,
          loop: bool = True, fps: float = DEFAULT_FPS, max_faces: int = DEFAULT_MAX_FACES,
          zmq_url: str | None = None, on_url: Callable[[str], None] | None = None,
          cache_dir: str | os.PathLike | None = None, stop: threading.Event | None = None) -> str:
    """Play ``trajectory`` on ``robot`` in a live Meshcat viewer, in real time.

    Starts Meshcat's local server (or connects to ``zmq_url``), reports the viewer's
    URL through ``on_url`` (default: print it), then plays the clip at wall-clock
    speed, in a loop until interrupted (Ctrl-C, SIGTERM, or ``stop`` set) unless
    ``loop`` is False. The server stops with the process.

    Args:
        trajectory, robot, fps, max_faces, cache_dir: as for :func:`export_html`
            (``fps`` is the rate of transform updates [Hz]).
        loop: replay until interrupted; False plays once.
        zmq_url: an already running Meshcat server (``tcp://127.0.0.1:6000``).
        on_url: called with the viewer's URL once the scene is loaded.
        stop: an event that ends playback when set.

    Returns:
        The viewer's URL.
    """
    import meshcat

    if not fps > 0:
        raise InputError("fps", "", f"expected a positive update rate [Hz], got {fps!r}")
    traj = load_trajectory(trajectory)
    scene = _build_scene(traj, robot, fps, max_faces, cache_dir)
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own banner
        vis = meshcat.Visualizer(zmq_url=zmq_url)
    window = vis.window
    for cmd in scene.setup:
        window.send(_Lowered(cmd))
    url = vis.url()
    (on_url or (lambda u: print(u, flush=True)))(url)
    stop = stop or threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        def _terminate(signum, frame):  # SIGTERM → the same clean exit as Ctrl-C
            raise KeyboardInterrupt
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        while not stop.is_set():
            start = time.monotonic()
            for k, t in enumerate(scene.times):
                delay = start + t - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
                for i, path in enumerate(scene.moving):
                    window.send(_Lowered(_set_transform(path, scene.T_moving[k, i])))
            if not loop:
                break
            if scene.times[-1] == 0 and stop.wait(1.0 / fps):
                break
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        _close_window(window)
    return url


def _close_window(window) -> None:
    """Close Meshcat's socket without lingering and stop the server we started.

    Interrupted in the middle of a request, the REQ socket keeps an unsent message,
    and zmq's default linger made the interpreter's exit wait for it forever.
    """
    socket = getattr(window, "zmq_socket", None)
    if socket is not None:
        socket.close(linger=0)
    proc = getattr(window, "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=SERVER_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
