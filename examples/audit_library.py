"""Audit a gesture library: joint limits, TOPP-RA bounds and self-collision of every clip.

    python examples/audit_library.py [OUT_DIR] [--library DIR] [--robot g1] [--all-emotions]

Every clip is checked as the scheduler would play it: prepared with the same function
as the pipeline (``wavesync_motion.gestures.preparation.prepare``), at the identity style and at
the largest amplitude (``--all-emotions``: also at the corners of every emotion's
ranges), at its nominal duration and at the shortest duration the scheduler may give
it. Writes ``OUT_DIR/audit.json`` (default: a temporary folder); exit code 1 when any
check is violated. ``wavesync audit library/g1`` is the same from the command line.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from wavesync_motion.checks import audit, audit_report
from wavesync_motion.gestures.location import default_folder
from wavesync_motion.robot_model.model import Robot


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path, help="output folder (default: a temporary one)")
    parser.add_argument("--library", type=Path, help="library folder (default: the robot's, library/<name>/ of the "
                                                     "project or next to its profile)")
    parser.add_argument("--robot", default="g1", help="robot name or profile .toml (default: g1)")
    parser.add_argument("--all-emotions", action="store_true", help="also every emotion's style corners")
    args = parser.parse_args(argv)
    folder = args.library or default_folder(Robot.load(args.robot))

    # One finding per checked quantity: subject (clip), case (style), check, value, limit, status.
    result = audit.audit(folder, args.robot, emotions=args.all_emotions, collisions=True)
    worst: dict[str, str] = {}
    for f in result["findings"]:
        if f.violated:
            worst[f.subject] = f"{f.check} = {f.value:.4g} (limit {f.limit:.4g}, {f.case}, {f.where})"
        else:
            worst.setdefault(f.subject, "ok")
    for label, status in sorted(worst.items()):
        print(f"{label:<12} {status}")

    out = args.out or Path(tempfile.mkdtemp(prefix="wavesync-audit-"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "audit.json").write_text(json.dumps(audit_report.to_json(result), indent=1) + "\n", encoding="utf-8")
    print(f"{result['robot'].name}: {len(worst)} clips audited, {result['violations']} violation(s); "
          f"wrote {out / 'audit.json'}")
    return 1 if result["violations"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
