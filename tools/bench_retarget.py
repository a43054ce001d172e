"""Benchmark: PlaCo retargeting throughput (frames/s) with self-collision on and off.

Every shipped demonstration (``retarget/demos/*.npz``) is retargeted onto the robot;
the figure is the median over repeats of (total frames / total solve time), one
core, solver already built (the one-off URDF/mesh load is reported separately).
Accuracy figures (median hand error, limit violations, velocity ratio, penetrating
frames) are reported beside it.

Usage: ``python tools/bench_retarget.py [--robot g1] [--quick]`` prints JSON.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

import numpy as np

from wavesync_motion._paths import data_dir
from wavesync_motion.mocap.retargeting import Retargeter, RetargetOptions
from wavesync_motion.mocap.smpl import load_amass
from wavesync_motion.robot_model.model import Robot


def _demos(quick: bool):
    paths = sorted((data_dir("retarget") / "demos").glob("*.npz"))
    return [load_amass(p) for p in (paths[:2] if quick else paths)]


def bench_mode(robot: Robot, motions, self_collision: bool, repeats: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    retargeter = Retargeter(robot, RetargetOptions(self_collision=self_collision))
    build_s = time.perf_counter() - t0
    rates, reports = [], []
    for _ in range(repeats):
        frames = solve = 0.0
        reports = []
        for m in motions:
            _, rep = retargeter.retarget(m)
            frames += rep.frames
            solve += rep.frames / rep.solve_fps
            reports.append(rep)
        rates.append(frames / solve)
    hand = np.array([r.hand_position_error_mm["median"] for r in reports])
    return {
        "frames_per_s": statistics.median(rates),
        "repeats": repeats,
        "solver_build_s": build_s,
        "clips": len(motions),
        "frames": int(sum(r.frames for r in reports)),
        "median_hand_error_mm": float(np.median(hand)),
        "worst_clip_median_hand_error_mm": float(hand.max()),
        "joint_limit_violations": int(sum(r.joint_limit_violations for r in reports)),
        "max_velocity_ratio": float(max(r.max_velocity_ratio for r in reports)),
        "self_collision_frames": (int(sum(r.self_collision_frames for r in reports)) if self_collision else None),
    }


def run(quick: bool = False, robot: str = "g1") -> dict[str, Any]:
    r = Robot.load(robot)
    motions = _demos(quick)
    repeats = 1 if quick else 5
    return {
        "robot": robot,
        "self_collision_on": bench_mode(r, motions, True, repeats),
        "self_collision_off": bench_mode(r, motions, False, repeats),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--quick", action="store_true", help="2 clips, 1 repeat")
    a = ap.parse_args(argv)
    json.dump(run(a.quick, a.robot), sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
