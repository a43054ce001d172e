"""Audit a gesture library: joint limits, TOPP-RA bound and self-collision of every clip.

    python examples/audit_library.py [OUT_DIR] [--library DIR] [--robot g1]

Each clip's DMP rollout at its nominal duration, as demonstrated (no style), must stay
within the joint limits without self-collision, and the duration must be no shorter
than the path's TOPP-RA minimum, which must match the library's stored value (else the
library is stale). Writes ``OUT_DIR/audit.json`` (default: a temporary folder).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

import wavesync_motion as ws

STALE_REL_TOL = 0.02   # stored vs recomputed TOPP-RA minimum, relative


def audit_clip(clip: ws.Clip) -> dict:
    robot, n_keyframes = clip.robot, len(clip.keyframes)
    roll = clip.rollout(rate_hz=100.0)   # identity style, nominal duration; t_s (T,) [s], q (T, n) [rad]
    limits = ws.check_limits(roll.t_s, roll.q, robot.lower, robot.upper,
                             robot.velocity_limit, robot.acceleration_limit)
    # Shortest traversal of the same path, at rest at both ends, within the vel/acc limits [s]
    # (the path sampled at as many points as the clip has keyframes, as the library does).
    path = clip.rollout(t_s=np.linspace(0.0, clip.nominal_duration_s, n_keyframes)).q
    topp_s = ws.topp_min_duration(path, robot.velocity_limit, robot.acceleration_limit, label=clip.label)
    # Signed distance between the links' convex hulls, every 5th frame [m]; < 0 is a penetration.
    distance_m = float(np.min(ws.self_collision_distances(robot, roll.q, stride=5)))
    checks = {"limits": limits.ok, "self_collision": distance_m >= 0.0,
              "topp_bound": clip.nominal_duration_s >= topp_s,
              "topp_stored": abs(clip.topp_min_duration_s - topp_s) <= STALE_REL_TOL * topp_s}
    return {"label": clip.label, "ok": all(checks.values()), "checks": checks,
            "duration_s": roll.duration_s, "topp_min_s": topp_s, "velocity_ratio": limits.max_velocity_ratio,
            "acceleration_ratio": limits.max_acceleration_ratio, "min_self_distance_m": distance_m}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path, help="output folder (default: a temporary one)")
    parser.add_argument("--library", type=Path, help="library folder (default: the robot's shipped one)")
    parser.add_argument("--robot", default="g1", help="robot name or profile .toml (default: g1)")
    args = parser.parse_args(argv)
    robot = ws.Robot.load(args.robot)
    library = ws.GestureLibrary.load(args.library, robot) if args.library else ws.GestureLibrary.default(robot.name)
    rows = [audit_clip(clip) for clip in library]
    for r in rows:
        failed = ", ".join(name for name, ok in r["checks"].items() if not ok)
        print(f"{r['label']:<12} {'ok' if r['ok'] else 'FAIL (' + failed + ')':<6} D {r['duration_s']:.2f} s "
              f"(TOPP-RA {r['topp_min_s']:.2f} s), velocity {r['velocity_ratio']:.2f}, "
              f"acceleration {r['acceleration_ratio']:.2f}, min distance {1e3 * r['min_self_distance_m']:.0f} mm")
    out = args.out or Path(tempfile.mkdtemp(prefix="wavesync-audit-"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "audit.json").write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    n_failed = sum(not r["ok"] for r in rows)
    print(f"{robot.name}: {len(rows)} clips audited, {n_failed} failed; wrote {out / 'audit.json'}")
    return 0 if n_failed == 0 else 1   # 1: some clip fails a check


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
