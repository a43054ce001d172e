"""Forward kinematics of many configurations at once (numpy, one product per joint).

Pinocchio computes one configuration per call; the preview of a long dialogue needs
the joint placements of ~16,000 keyframes, and a Python loop over frames and joints
cost it ~2 s. :func:`joint_placements` computes ``oMi = oMparent * placement *
motion(q)`` for every frame in one array expression per joint. It plays the joints
humanoid URDFs use (revolute about an axis, aligned or not, and prismatic), and
returns None for a model with another joint type, so the caller keeps Pinocchio's
loop there. It agrees with Pinocchio to rounding (tests/test_kinematics.py).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["joint_kind", "joint_placements"]

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def joint_kind(jmodel) -> tuple[str, np.ndarray] | None:
    """("revolute" | "prismatic", unit axis) of a Pinocchio joint model, or None for any
    other joint type (or an unaligned joint without a usable axis)."""
    name = jmodel.shortname()
    table = {f"JointModelR{a}": ("revolute", a) for a in _AXES} | {f"JointModelP{a}": ("prismatic", a) for a in _AXES}
    if name in table:
        kind, a = table[name]
        return kind, np.array(_AXES[a])
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        concrete = jmodel if hasattr(jmodel, "axis") else jmodel.extract()   # the model's variant has no axis
        axis = np.asarray(concrete.axis, dtype=float).reshape(3)
        norm = float(np.linalg.norm(axis))
        if not np.isfinite(norm) or norm == 0.0:
            return None
        return ("revolute" if "Revolute" in name else "prismatic"), axis / norm
    return None


def joint_placements(model, q_full: np.ndarray, joint_ids: Sequence[int]) -> np.ndarray | None:
    """World placements of joints ``joint_ids`` at configurations ``q_full``.

    Args:
        model: a Pinocchio model (fixed base).
        q_full: configurations, shape (F, model.nq).
        joint_ids: Pinocchio joint indices (0 is the universe).

    Returns:
        homogeneous transforms, shape (F, len(joint_ids), 4, 4), or None when a joint
        on the way to one of them is not revolute or prismatic.
    """
    q_full = np.asarray(q_full, dtype=float)
    F = q_full.shape[0]
    needed: set[int] = set()
    for j in joint_ids:
        while j > 0 and j not in needed:
            needed.add(int(j))
            j = int(model.parents[j])
    R: dict[int, np.ndarray] = {0: np.broadcast_to(np.eye(3), (F, 3, 3))}
    p: dict[int, np.ndarray] = {0: np.zeros((F, 3))}
    for j in sorted(needed):                       # parents are numbered before their children
        kind_axis = joint_kind(model.joints[j])
        if kind_axis is None:
            return None
        kind, axis = kind_axis
        M = model.jointPlacements[j]
        R0, p0 = np.asarray(M.rotation), np.asarray(M.translation)
        x = q_full[:, model.joints[j].idx_q]
        Rp, pp = R[int(model.parents[j])], p[int(model.parents[j])]
        if kind == "revolute":
            K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
            c, s = np.cos(x)[:, None, None], np.sin(x)[:, None, None]
            R_loc = R0 @ (np.eye(3) + s * K + (1.0 - c) * (K @ K))      # Rodrigues
            p_loc = np.broadcast_to(p0, (F, 3))
        else:
            R_loc = np.broadcast_to(R0, (F, 3, 3))
            p_loc = p0 + x[:, None] * (R0 @ axis)
        R[j] = Rp @ R_loc
        p[j] = pp + np.einsum("fab,fb->fa", Rp, p_loc)
    out = np.zeros((F, len(joint_ids), 4, 4))
    for k, j in enumerate(joint_ids):
        out[:, k, :3, :3] = R[int(j)]
        out[:, k, :3, 3] = p[int(j)]
        out[:, k, 3, 3] = 1.0
    return out
