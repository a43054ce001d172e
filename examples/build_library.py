"""Build a small gesture library from three human demonstrations.

    python examples/build_library.py [OUT_DIR]

Each demonstration in ``retarget/demos`` is an SMPL body motion (``<label>.npz``)
with a sidecar saying what it means (``<label>.toml``: label, hands, stroke time,
synonyms). Building a clip retargets the motion onto the robot (PlaCo IK), checks
it against the joint limits, fits a DMP and computes its TOPP-RA minimum duration.
The library is written to OUT_DIR (default: a new temporary folder) as
``manifest.json`` plus one ``<label>.json`` per clip, then loaded back.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import wavesync_motion as ws
from wavesync_motion.gestures.build import build_library

DEMOS = Path(__file__).resolve().parents[1] / "retarget" / "demos"
LABELS = ("hello", "point", "stop")   # any of the demonstrations in DEMOS


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path(tempfile.mkdtemp(prefix="wavesync-library-"))

    # One call builds every clip (jobs=1: in this process; the default is a process
    # pool). A demonstration that breaks the robot's limits is rejected with a reason
    # instead of stopping the build.
    result = build_library("g1", [DEMOS / f"{label}.npz" for label in LABELS], jobs=1)
    for rejected in result.rejections:
        print(f"rejected {rejected.source}: {rejected.message}")
    result.library.save(out)

    # Load it back as the pipeline would (checks the robot and every file's sha256).
    library = ws.GestureLibrary.load(out, ws.Robot.load("g1"))
    print(f"{library!r} in {out} (built in {result.elapsed_s:.1f} s)")
    print(f"{'label':<8} {'nominal [s]':>11} {'TOPP-RA min [s]':>15} {'stroke phase':>12}")
    for clip in library:
        print(f"{clip.label:<8} {clip.nominal_duration_s:>11.2f} {clip.topp_min_duration_s:>15.2f} "
              f"{clip.stroke_phase:>12.2f}")

    # Retrieval by word: a synonym from the sidecar finds its clip.
    clip, how = library.find("hi")
    print(f"the word 'hi' retrieves {clip.label!r} (by {how})")
    return 0 if len(library) == len(LABELS) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
