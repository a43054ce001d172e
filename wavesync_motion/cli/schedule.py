"""``wavesync schedule SCRIPT.json --timings WORDS.json --out DIR``: schedule, compose, audit.

Writes ``DIR/schedule.json``, ``trajectory.npz``, ``trajectory.csv``, ``timings.json``
(with the inserted pauses), ``speech.wav`` (with ``--audio``), ``audit.json`` and
``pulses.png``; a thin wrapper over :func:`wavesync_motion.pipeline.plan.plan_dialogue`.
``--ros2-bag DIR`` / ``--ros2-yaml FILE`` also write a ROS 2 bag / a
``JointTrajectory`` YAML of them when the audit is ok.
Exit code 0 when the audit is ok, 1 when the files were written but the audit is
not ok (e.g. the ``no_wavefront`` ablation breaks the crossover rule), 2 on a user
error (nothing is written).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .export import add_ros2_options

EXIT_AUDIT_FAILED = 1


def register(subparsers) -> None:
    from ..planning.composition.params import DEFAULT_RATE_HZ
    from ..planning.schedule_types import ALIGNMENTS, MODES

    p = subparsers.add_parser("schedule", help="schedule gestures against timed speech and compose the trajectory",
                              description=__doc__.splitlines()[0])
    p.add_argument("script", type=Path, help="script JSON file (scene-file format)")
    p.add_argument("--timings", type=Path, required=True,
                   help="word timings: Whisper JSON, [{word,start,end}] JSON, timings.json or CSV")
    p.add_argument("--audio", type=Path, default=None, help="16-bit PCM WAV of the speech (pauses are inserted)")
    p.add_argument("--robot", default="g1", help="robot name or profile .toml path (default: g1)")
    p.add_argument("--library", type=Path, default=None,
                   help="gesture library folder (default: library/<name>/ of the project for a robot in robots/, "
                        "else library/<name>/ next to the --robot profile)")
    p.add_argument("--mode", choices=MODES, default="fluent",
                   help="fluent (speech first, the default), full (the paper) or an ablation")
    p.add_argument("--alignment", choices=ALIGNMENTS, default="stroke", help="peak alignment (default: stroke)")
    p.add_argument("--seed", type=int, default=0, help="style seed (default: 0)")
    p.add_argument("--rate-hz", type=float, default=DEFAULT_RATE_HZ, metavar="HZ",
                   help=f"control rate of the trajectory [Hz] (default: {DEFAULT_RATE_HZ:g})")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    add_ros2_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .._io import check_output_folder
    from ..pipeline.plan import plan_dialogue
    from ..pipeline.segment_gestures import load_library
    from ..robot_model.model import Robot
    from ..speech import load_timings, read_wav

    check_output_folder(args.out)        # before the work: an --out that cannot be written fails fast
    ros2 = any(x is not None for x in (args.ros2_bag, args.ros2_yaml, args.ros2_start_time))
    if ros2:
        from .export import check_ros2_options

        start_ns = check_ros2_options(args, args.out)
    robot = Robot.load(args.robot)
    audio = sr = None
    if args.audio is not None:
        audio, sr = read_wav(args.audio)
    timings = load_timings(args.timings, audio, sr)
    library = load_library(robot, args.library)
    result = plan_dialogue(args.script, timings, robot, library, mode=args.mode, alignment=args.alignment,
                           seed=args.seed, rate_hz=args.rate_hz, audio=audio, sample_rate=sr)
    result.write(args.out)
    a = result.audit
    print(f"wrote {args.out}: {len(result.plan.gestures)} gesture(s), {result.trajectory.duration_s:.2f} s at "
          f"{result.trajectory.rate_hz:g} Hz, total delay {1e3 * result.plan.total_delay_s:.0f} ms; audit "
          f"{'ok' if a.ok else 'NOT ok'} (velocity {a.max_velocity_ratio:.2f}, acceleration "
          f"{a.max_acceleration_ratio:.2f}, crossover violations {a.crossover_violations})")
    if ros2:
        from .export import write_ros2_outputs

        if not a.ok:
            print("no ROS 2 outputs: the audit is not ok (wavesync export writes them anyway)", file=sys.stderr)
        else:
            for line in write_ros2_outputs(args, args.out, robot, start_ns):
                print(line)
    return 0 if a.ok else EXIT_AUDIT_FAILED
