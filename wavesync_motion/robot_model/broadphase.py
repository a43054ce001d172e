"""Motion bounds for the self-collision queries: which pairs need an exact distance.

Every self-collision check asks for the smallest distance between the convex hulls
of curated link pairs (coal's GJK, through Pinocchio). One exact query costs about
1.5 us, but a frame has ~120 pairs and a long dialogue asks for ~10^5 frames, so the
exact queries alone took a third of a 1,800-word ``say``.

Bounding volumes do not help here: a humanoid's arms hang a few millimetres from its
thighs by design, so capsules around its links overlap in almost every frame (tried:
26 of 122 pairs per frame needed their exact distance, more than the bounds saved).
What does help is that the body moves little between two samples of a smooth
trajectory. When joint ``j`` (revolute) turns by ``dq_j``, no point of a body below
it moves more than ``|dq_j| * L_j``, with ``L_j`` any bound on the point's distance
from the joint: the lengths of the links between them plus the body's own extent.
Joints above both bodies of a pair move them together and leave their distance
alone. So a pair's distance at configuration ``q`` is at least

    d(q0) - sum_j |q_j - q0_j| * W[pair, j]

with ``q0`` the configuration of its last exact query and ``W`` the lever arms of
the joints between the pair's two bodies (zero elsewhere). A pair is queried again
only when that bound falls below what the caller needs (the smallest distance found
so far in the frame, or a clearance), so the minimum returned is the brute-force
minimum, bit for bit (the exact queries are history-free: see
:func:`~.self_collision.self_collision_distances`).

Only revolute joints (aligned or unaligned) are bounded. A model whose pairs move
through another joint type gets no bounds (``None``), and every pair is queried.
"""
from __future__ import annotations

import numpy as np

from .kinematics import joint_kind

__all__ = ["lever_arms"]

LEVER_PAD = 1.0 + 1e-9
"""Relative slack on the lever arms (rounding of the link lengths)."""

def _extent(geometry, placement) -> float:
    """Largest distance [m] of the geometry's points from its parent joint's origin."""
    if hasattr(geometry, "num_points") and int(geometry.num_points) > 0:
        pts = np.asarray(geometry.points(), dtype=float).reshape(-1, 3)
        world = pts @ np.asarray(placement.rotation).T + np.asarray(placement.translation)
        reach = float(np.max(np.linalg.norm(world, axis=1)))
    else:                              # primitives: the sphere around their local bounding box
        geometry.computeLocalAABB()
        centre = placement.act(np.asarray(geometry.aabb_center, dtype=float).reshape(3))
        reach = float(np.linalg.norm(centre)) + float(geometry.aabb_radius)
    swept = float(geometry.getSweptSphereRadius()) if hasattr(geometry, "getSweptSphereRadius") else 0.0
    return reach + swept


def lever_arms(model, geom, joint_ids) -> np.ndarray | None:
    """Lever arms ``W`` [m/rad], shape (n_pairs, n_controlled): how far the two bodies of
    each collision pair of ``geom`` can move apart or together per radian of each
    controlled joint (``joint_ids``, Pinocchio joint indices in the order of the
    trajectory's columns). None when a joint between two paired bodies is not revolute.
    """
    def chain(j: int) -> list[int]:          # joint j and its ancestors, j first
        out = []
        while j > 0:
            out.append(j)
            j = int(model.parents[j])
        return out

    link = np.array([np.linalg.norm(np.asarray(model.jointPlacements[j].translation)) for j in range(model.njoints)])
    column = {int(j): c for c, j in enumerate(joint_ids)}
    objects = geom.geometryObjects
    extent = [_extent(o.geometry, o.placement) for o in objects]
    W = np.zeros((len(geom.collisionPairs), len(column)))
    for k, pair in enumerate(geom.collisionPairs):
        ga, gb = int(pair.first), int(pair.second)
        ca, cb = chain(int(objects[ga].parentJoint)), chain(int(objects[gb].parentJoint))
        common = set(ca) & set(cb)
        for g, ch in ((ga, ca), (gb, cb)):
            reach = extent[g]                 # from the body's joint up the chain
            for j in ch:
                if j in common:
                    break
                if j in column:
                    kind = joint_kind(model.joints[j])
                    if kind is None or kind[0] != "revolute":
                        return None
                    W[k, column[j]] += reach * LEVER_PAD
                reach += link[j]              # joint j's origin sits this far from its parent's
    return W
