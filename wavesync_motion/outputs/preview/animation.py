"""The scene's keyframes as one Meshcat animation command: a three.js clip per moving node.

Each moving node gets a position and a quaternion track (``xyzw``, signs kept
continuous so that three.js interpolates the short way) at the scene's keyframe
times [s], packed as float32 typed arrays.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .commands import f32
from .scene import Scene

__all__ = ["set_animation"]


def set_animation(scene: Scene, repetitions: int, play: bool = True) -> dict[str, Any]:
    """The ``set_animation`` command of ``scene``'s moving nodes, repeated ``repetitions`` times."""
    times = f32(scene.times)
    quats = _quat_xyzw(scene.T_moving[..., :3, :3])               # (k, m, 4)
    quats = _continuous(quats)
    clips = []
    for i, path in enumerate(scene.moving):
        tracks = [
            {"name": ".position", "type": "vector3", "times": times, "values": f32(scene.T_moving[:, i, :3, 3])},
            {"name": ".quaternion", "type": "quaternion", "times": times, "values": f32(quats[:, i])},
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
