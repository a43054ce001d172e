"""Build a robot's gesture library from the demonstrations.

    python tools/build_library.py --robot g1 [--demos retarget/demos] [--out library/g1]
                                  [--jobs N] [--allow-rejects] [--log PATH]
    python tools/build_library.py --robot path/to/myrobot.toml [--out DIR]
    python tools/build_library.py --robot g1 --check [--rebuild]

``--out`` defaults to the robot's library folder: ``library/<name>/`` of the project
for a profile in ``robots/``, else ``library/<name>/`` next to the profile file
(where ``wavesync say --robot PROFILE`` looks without ``--library``).

``--check`` writes nothing: it compares the library's recorded build inputs (build
version, profile + URDF, settings, every demonstration and sidecar) with the current
ones and exits 1, listing why, when they differ. With ``--rebuild`` it also builds
in memory and compares the result numerically within the cross-CPU tolerance
(docs/determinism.md).

Each demonstration (``*.npz`` + ``*.toml`` sidecar) is retargeted (PlaCo IK), checked
against the robot's limits, fitted with a DMP and written to ``OUT/<label>.json``
with ``OUT/manifest.json`` (format: docs/library.md). Clips build in parallel over a
process pool; the output is deterministic (same inputs → byte-identical files).

Prints one table row per clip: frames, IK frames/s, hand error p95, DMP RMS %
(worst joint, of its range), nominal duration, TOPP-RA minimum of the nominal path,
stroke phase φ, limit violations (IK frames / DMP) and, for a robot retargeted to its
reach, the hand-path similarity and the workspace scale. Rejected demonstrations are listed
with a one-line reason; the exit code is 1 when any was rejected, unless
``--allow-rejects``. Timings go to the table and to the build log (default
``OUT/build.log``, git-ignored), never into the library files. When no clip is built
(every demonstration rejected, or none found), nothing is written, not even the log,
and the exit code is 2 with one line on stderr, with or without ``--allow-rejects``.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from wavesync_motion import _paths
from wavesync_motion._errors import WavesyncError
from wavesync_motion._io import write_text_atomic
from wavesync_motion.gestures.build import BuildResult, build_library
from wavesync_motion.gestures.location import default_folder
from wavesync_motion.gestures.staleness import compare_libraries, library_staleness, stale_message
from wavesync_motion.gestures.store import GestureLibrary


def table(result: BuildResult) -> list[str]:
    """The per-clip table rows (with header) of a build."""
    head = (f"{'label':<12} {'frames':>6} {'IK f/s':>7} {'hand p95':>8} {'DMP RMS':>7} {'demo':>5} {'nominal':>7} "
            f"{'TOPP-RA':>7} {'phi':>5} {'src':>4} {'viol IK/DMP':>11}")
    if any("similarity" in clip.record["retarget"] for clip in result.library):
        head += f" {'sim':>5} {'scale':>5}"
    rows = [head, "-" * len(head)]
    for clip in result.library:
        rec = clip.record
        rep = rec["retarget"]
        hand = rep.get("hand_position_error_mm")
        fps = result.timings.get(clip.label, {}).get("ik_frames_per_s")
        hand_s = f"{hand['p95']:.1f}mm" if hand else "-"
        fps_s = f"{fps:.0f}" if fps else "-"
        dmp_viol = "ok" if rec["dmp_fit"]["position_limit_ok"] else f"{rec['dmp_fit']['position_limit_excess_rad']:.3f}"
        rows.append(
            f"{clip.label:<12} {rep['frames']:>6} {fps_s:>7} {hand_s:>8} "
            f"{100 * rec['dmp_fit']['max_relative_rms']:>6.2f}% "
            f"{clip.demo_duration_s:>5.2f} {clip.nominal_duration_s:>6.2f}s {clip.topp_min_duration_s:>6.2f}s "
            f"{clip.stroke_phase:>5.2f} {'sc' if clip.stroke_source == 'sidecar' else 'det':>4} "
            f"{rep['joint_limit_violations']:>5}/{dmp_viol:<5}")
        if "similarity" in rep:   # robots retargeted to their reach
            rows[-1] += f" {rep['similarity']:>5.3f} {rep['workspace_scale']:>5.2f}"
    return rows


def no_clips_message(demos: Path, result: BuildResult) -> str:
    """The one-line reason a build produced no clip (nothing is written then)."""
    if not result.rejections:
        return f"{demos}: no demonstrations (*.npz) found; no library written"
    first = result.rejections[0]
    more = f" (and {len(result.rejections) - 1} more)" if len(result.rejections) > 1 else ""
    return (f"{demos}: no clip built, every demonstration was rejected; no library written. "
            f"First: [{first.kind}] {first.message}{more}")


def check(args: argparse.Namespace) -> int:
    """``--check``: exit 0 when the library is current, 1 (with the reasons) when stale."""
    try:
        from wavesync_motion.robot_model.model import Robot

        robot = Robot.load(args.robot)
        out = Path(args.out) if args.out else default_folder(robot)
        reasons = library_staleness(out, robot, args.demos)
        if not reasons and args.rebuild:
            fresh = build_library(robot.profile.path, args.demos, jobs=args.jobs).library
            reasons = compare_libraries(GestureLibrary.load(out, robot), fresh)
    except WavesyncError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if reasons:
        print(stale_message(out, robot, reasons), file=sys.stderr)
        return 1
    print(f"{out}: up to date")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="g1",
                   help="a built-in robot (g1, talos, icub, baxter) or a profile .toml path (default: g1)")
    p.add_argument("--demos", help="folder of demonstrations (default: retarget/demos)")
    p.add_argument("--out", help="output folder (default: library/<name>/ of the project for a profile in robots/, "
                                 "else library/<name>/ next to the profile)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: os.cpu_count())")
    p.add_argument("--allow-rejects", action="store_true", help="exit 0 even if demonstrations were rejected")
    p.add_argument("--log", help="build log with timings (default: OUT/build.log)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--check", action="store_true", help="only tell whether OUT is up to date (exit 1 if stale)")
    p.add_argument("--rebuild", action="store_true", help="with --check: also build and compare numerically")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.check:
        return check(args)

    try:
        from wavesync_motion._io import check_output_folder
        from wavesync_motion.robot_model.model import Robot

        robot = Robot.load(args.robot)     # a bad profile or an unwritable --out fails before any IK
        out = Path(args.out) if args.out else default_folder(robot)
        check_output_folder(out)
        demos = Path(args.demos) if args.demos else _paths.data_dir("retarget") / "demos"
        n_demos = len(list(demos.glob("*.npz"))) if demos.is_dir() else 1
        from tqdm import tqdm

        bar = tqdm(total=n_demos, desc=f"building {args.robot}", unit="clip", file=sys.stderr,
                   disable=args.no_progress)

        def progress(name: str) -> None:
            bar.set_postfix_str(name, refresh=False)
            bar.update(1)

        try:
            result = build_library(robot.profile.path, demos, jobs=args.jobs, progress=progress)
        finally:
            bar.close()
        if len(result.library) == 0:
            for r in result.rejections:
                print(f"REJECTED [{r.kind}] {r.message}")
            print(f"error: {no_clips_message(demos, result)}", file=sys.stderr)
            return 2
        result.library.save(out)
    except WavesyncError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = table(result)
    lines = [f"{robot.name}: {len(result.library)} clips built, {len(result.rejections)} rejected, "
             f"{result.elapsed_s:.1f} s with {args.jobs or os.cpu_count()} jobs -> {out}", *rows]
    for r in result.rejections:
        lines.append(f"REJECTED [{r.kind}] {r.message}")
    print("\n".join(lines))
    log = Path(args.log) if args.log else out / "build.log"
    write_text_atomic(log, "\n".join(lines) + "\n")
    if result.rejections and not args.allow_rejects:
        print(f"{len(result.rejections)} demonstration(s) rejected (use --allow-rejects to accept)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
