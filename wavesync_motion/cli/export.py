"""``wavesync export OUT_DIR --ros2-bag DIR [--yaml FILE]``: ROS 2 outputs of an output folder.

Writes a ROS 2 bag (MCAP storage, the ``metadata.yaml`` that ``ros2 bag play``
reads; needs the ``ros2`` extra) and/or a ``trajectory_msgs/msg/JointTrajectory``
YAML for ``ros2 topic pub`` from ``OUT_DIR/trajectory.npz`` (with ``schedule.json``
and ``speech.wav`` when present); see :mod:`wavesync_motion.outputs.ros2` and docs/ros2.md.
Exit code 0, or 2 on bad input (nothing is written).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path
from typing import Any


def add_ros2_options(p: argparse.ArgumentParser, *, yaml_flag: str = "--ros2-yaml") -> None:
    """The ROS 2 output options shared by ``say``, ``schedule`` and ``export``."""
    p.add_argument("--ros2-bag", type=Path, default=None, metavar="DIR",
                   help="also write a ROS 2 bag (MCAP) of the plan to DIR (a new or empty folder, or a bag)")
    p.add_argument(yaml_flag, dest="ros2_yaml", type=Path, default=None, metavar="FILE",
                   help="also write the trajectory_msgs/msg/JointTrajectory as YAML for ros2 topic pub")
    p.add_argument("--ros2-start-time", default=None, metavar="TIME",
                   help="start of the bag's clock: epoch seconds or ISO-8601 (default: 0, the Unix epoch)")


def check_ros2_options(args: argparse.Namespace, out: Path | None = None) -> int:
    """Validate the ROS 2 options before any work; returns the start time [ns].

    Raises:
        InputError: a bad start time, a bag folder that may not be written (or is the
            output folder), ``rosbags`` missing.
    """
    from .._errors import InputError
    from ..outputs.ros2 import DEFAULT_START_NS, _typestore, check_bag_target, parse_start_time

    start_ns = DEFAULT_START_NS if args.ros2_start_time is None else parse_start_time(args.ros2_start_time)
    if args.ros2_bag is not None:
        if out is not None and Path(args.ros2_bag).absolute() == Path(out).absolute():
            raise InputError(args.ros2_bag, "", "the bag folder cannot be the output folder")
        check_bag_target(args.ros2_bag)
        _typestore()                 # rosbags is installed
    elif args.ros2_start_time is not None:
        raise InputError("--ros2-start-time", "", "only applies with --ros2-bag")
    return start_ns


def write_ros2_outputs(args: argparse.Namespace, out_dir: Any, robot: Any, start_ns: int) -> list[str]:
    """Write the bag and/or the YAML the options ask for, from an output folder (or
    its :class:`~wavesync_motion.outputs.ros2.PlanFiles`); one summary line each."""
    from ..outputs.ros2 import PlanFiles, read_output, write_bag, write_yaml

    if args.ros2_bag is None and args.ros2_yaml is None:
        return []
    plan = out_dir if isinstance(out_dir, PlanFiles) else read_output(out_dir)
    lines = []
    if args.ros2_bag is not None:
        s = write_bag(plan, args.ros2_bag, robot, start_ns=start_ns)
        when = _dt.datetime.fromtimestamp(start_ns // 10**9, _dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        audio = f", {s.counts.get('/wavesync/audio', 0)} audio chunks" if "/wavesync/audio" in s.counts else ""
        lines.append(f"wrote ROS 2 bag {s.path}: 1 joint trajectory ({len(plan.trajectory.joint_names)} joints, "
                     f"{len(plan.trajectory.t)} points), {s.counts['/joint_states']} joint states{audio}"
                     f"{', the schedule' if '/wavesync/schedule' in s.counts else ''}; "
                     f"{s.duration_ns / 1e9:.2f} s from {when}")
    if args.ros2_yaml is not None:
        path = write_yaml(plan, args.ros2_yaml)
        lines.append(f"wrote {path}: trajectory_msgs/msg/JointTrajectory, {len(plan.trajectory.t)} points")
    return lines


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a ROS 2 bag and/or JointTrajectory YAML of an output folder",
                       description=__doc__.splitlines()[0])
    p.add_argument("out_dir", type=Path, help="output folder of say or schedule (holding trajectory.npz)")
    p.add_argument("--robot", default=None,
                   help="robot name or profile .toml (default: the one recorded in schedule.json, else g1)")
    add_ros2_options(p, yaml_flag="--yaml")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .._errors import InputError
    from .._io import read_json
    from ..outputs.ros2 import read_output
    from ..robot_model.model import Robot, recorded_robot
    from ..robot_model.profile import DEFAULT_ROBOT

    if args.ros2_bag is None and args.ros2_yaml is None:
        raise InputError("export", "", "nothing to write: give --ros2-bag DIR and/or --yaml FILE")
    start_ns = check_ros2_options(args, args.out_dir)
    plan = read_output(args.out_dir)           # bad folders fail before the robot loads
    audit = args.out_dir / "audit.json"
    if audit.is_file():
        doc = read_json(audit)
        if isinstance(doc, dict) and doc.get("ok") is False:
            print(f"wavesync export: warning: {audit}: the audit is not ok; check the plan before playing it "
                  "on a robot", file=sys.stderr)
    robot = None
    if args.ros2_bag is not None:
        robot = Robot.load(args.robot) if args.robot else (
            recorded_robot(args.out_dir / "trajectory.npz") or Robot.load(DEFAULT_ROBOT))
    for line in write_ros2_outputs(args, plan, robot, start_ns):
        print(line)
    return 0
