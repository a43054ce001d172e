"""Curate a robot's self-collision pairs and ship them next to its profile.

``python tools/curate_collision_pairs.py --robot g1`` runs the profile's curation
rules (docs/retargeting.md, "Collision pairs") and writes
``robots/collision_pairs/collision_pairs_<robot>_<key>.json``, so a fresh machine
does not pay the ~2 s curation on its first run. The file records the kept pairs and
every dropped one with its distance and reason; the pairs dropped at the neutral pose
and any left/right asymmetry are printed. The key hashes the profile, the URDF
and the settings: after editing either, run this again (a test checks the shipped
files against a fresh curation).
"""
from __future__ import annotations

import argparse
import sys

from wavesync_motion._errors import WavesyncError
from wavesync_motion._io import write_text_atomic
from wavesync_motion.robot_model.collision_pairs import (
    DROP_NEUTRAL_CLEARANCE,
    SHIPPED_PAIRS_FOLDER,
    curate_collision_pairs,
)
from wavesync_motion.robot_model.model import Robot


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", action="append", help="robot name or profile (repeatable; default: g1 and talos)")
    args = ap.parse_args(argv)
    try:
        for name in args.robot or ["g1", "talos"]:
            robot = Robot.load(name)
            curation = curate_collision_pairs(robot)
            folder = robot.profile.path.parent / SHIPPED_PAIRS_FOLDER
            stale = sorted(folder.glob(f"collision_pairs_{robot.name}_*.json"))
            path = folder / robot.collision_pairs_file_name
            write_text_atomic(path, curation.to_text())
            for old in stale:
                if old != path:
                    old.unlink()
            near = sum(d.reason == DROP_NEUTRAL_CLEARANCE for d in curation.dropped)
            print(f"{robot.name}: {len(curation.pairs)} pairs -> {path} ({near} dropped at the neutral pose, "
                  f"{len(curation.dropped) - near} out of reach, {len(curation.asymmetric)} asymmetric)")
            for d in curation.dropped:
                if d.reason == DROP_NEUTRAL_CLEARANCE:
                    print(f"  dropped: {d.describe()}")
            for a in curation.asymmetric:
                if a.dropped.reason == DROP_NEUTRAL_CLEARANCE:
                    print(f"  warning: {a.describe()}")
            reach = len(curation.asymmetric) - sum(a.dropped.reason == DROP_NEUTRAL_CLEARANCE
                                                   for a in curation.asymmetric)
            if reach:
                print(f"  warning: {reach} pair(s) dropped out of reach while their left/right mirror is kept "
                      "(more collisions.reach_samples checks both sides); listed in the file under 'asymmetric'")
    except WavesyncError as exc:
        print(f"curate_collision_pairs: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
