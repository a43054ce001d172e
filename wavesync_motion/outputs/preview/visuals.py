"""The robot's visual geometry for the preview: the URDF's ``<visual>`` elements placed on
the Pinocchio model's joints.

:func:`preview_visuals` reads the URDF with ``xml.etree`` (no full-resolution mesh
loading) and places each visual exactly as ``pin.buildGeomFromUrdf(..., VISUAL)``
does: placement ``T_joint_geom`` (4, 4) in its parent joint's frame, colour, and a
mesh (decimated, :mod:`.meshes`) or a box, sphere or cylinder [m].
"""
from __future__ import annotations

import dataclasses
import logging
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..._errors import InputError, ProfileError
from ...robot_model.meshes import mesh_not_found, resolve_mesh
from .meshes import DEFAULT_MAX_FACES, cache_root, preview_mesh

if TYPE_CHECKING:  # pragma: no cover
    from ...robot_model.model import Robot

logger = logging.getLogger(__name__)

__all__ = ["Visual", "preview_visuals"]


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

    root = Path(cache_dir) if cache_dir is not None else cache_root()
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
                vertices, faces = preview_mesh(mesh_path, scale, max_faces, root / "meshes", where)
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
