"""Collision geometry: a robot's links as convex hulls, for coal's GJK distance queries.

:func:`build_collision_model` loads the URDF's collision geometry into a Pinocchio
``GeometryModel`` (meshes found by :mod:`.meshes`) and replaces every mesh by its
convex hull, decimated to about :data:`HULL_FACES` faces, and every box by the hull
of its corners (:func:`box_as_convex`); PlaCo's own collision model gets the same
hulls (:func:`use_convex_hulls`). Distances between hulls [m] are what every
self-collision check (the IK, the curation of :mod:`.collision_pairs`, the audit)
measures: conservative up to the decimation, which the profile's
``collisions.margin_m`` covers, and independent of what was queried before.
"""
from __future__ import annotations

import hashlib
import itertools
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .meshes import native_loading, resolved_package_dirs
from .profile import RobotProfile

__all__ = ["HULL_FACES", "CollisionRobot", "box_as_convex", "build_collision_model", "convex_hull",
           "use_convex_hulls"]


class CollisionRobot(Protocol):
    """What :func:`build_collision_model` reads of a robot (a :class:`~.model.Robot` is one)."""

    #: the robot's profile (its path names the robot in errors)
    profile: RobotProfile
    #: the Pinocchio model (fixed base)
    model: Any

    @property
    def urdf_path(self) -> Path:
        """The URDF the profile names."""
        ...

    def resolved_urdf(self, kinds: Sequence[str] = ...) -> str:
        """The URDF's text with the mesh paths of ``kinds`` absolute."""
        ...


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


#: The hull points of each mesh seen in this process, by its vertices' digest and the
#: face budget: PlaCo's collision model and the distance queries' hull the same meshes
#: (~0.4 s per robot), and a process builds several of each. The points are the same
#: numbers either way; coal's ``Convex`` is made anew from them every time.
_HULL_POINTS: dict[tuple, np.ndarray] = {}


def convex_hull(geometry, max_faces: int = HULL_FACES):
    """A coal ``Convex`` around a mesh or a box (other shapes are returned as is).

    A mesh's hull (scipy's qhull) is decimated to about ``max_faces`` triangles with
    ``fast-simplification`` and re-hulled, so it stays convex; the profile's
    ``collisions.margin_m`` covers the small volume the decimation removes. A box
    becomes the exact hull of its corners (:func:`box_as_convex`: coal's own
    ``Box`` carries process-wide state into its distances).
    """
    import coal
    import fast_simplification
    from scipy.spatial import ConvexHull

    if isinstance(geometry, coal.Box):
        return box_as_convex(geometry)
    if not isinstance(geometry, coal.BVHModelBase):
        return geometry
    vertices = np.array(geometry.vertices(), dtype=float)
    key = (hashlib.sha256(vertices.tobytes()).digest(), vertices.shape, max_faces)
    points = _HULL_POINTS.get(key)
    if points is None:
        hull = ConvexHull(vertices)
        points = vertices[hull.vertices]
        if len(hull.simplices) > max_faces:
            reduced, _ = fast_simplification.simplify(vertices, hull.simplices, target_count=max_faces)
            points = reduced[ConvexHull(reduced).vertices]
        points.setflags(write=False)
        _HULL_POINTS[key] = points
    std_points = coal.StdVec_Vec3s()
    std_points.extend(points)
    return coal.Convex.convexHull(std_points, False, "Qt")


def use_convex_hulls(geom) -> None:
    """Replace every mesh and box of a Pinocchio ``GeometryModel`` by :func:`convex_hull`, in place."""
    for obj in geom.geometryObjects:
        obj.geometry = convex_hull(obj.geometry)


def build_collision_model(robot: CollisionRobot):
    """Pinocchio geometry model of the robot with convex-hull collision geometry.

    Meshes are replaced by their (simplified) convex hulls, which makes distance
    queries GJK-fast and is conservative up to the decimation.

    Meshes are found by :func:`~.meshes.resolve_mesh` (relative to the URDF, ``package://``
    in the usual ROS search).

    Raises:
        ProfileError: a mesh that cannot be found (naming the URDF, the link and the
            path), read, or has no 3-D hull, in one line (see :func:`~.meshes.native_loading`).
    """
    import pinocchio as pin

    text = robot.resolved_urdf(("collision",))   # a missing mesh: our one-line error, before the native loader
    with native_loading(robot.profile.path, "urdf", f"cannot load the collision meshes of {robot.urdf_path}"):
        geom = pin.buildGeomFromUrdfString(robot.model, text, pin.GeometryType.COLLISION,
                                           package_dirs=resolved_package_dirs())
        use_convex_hulls(geom)
    return geom
