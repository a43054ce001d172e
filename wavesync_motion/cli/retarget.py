"""``wavesync retarget DEMO.npz --robot g1 --out OUT.npz [--report REPORT.json]``."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("retarget", help="retarget an AMASS/SMPL demonstration onto a robot (PlaCo IK)",
                       description="Retarget an AMASS/SMPL demonstration (.npz) onto a robot with PlaCo IK; "
                                   "writes the robot motion .npz and a quality report JSON.")
    p.add_argument("demo", help="AMASS .npz demonstration (poses, trans, betas, mocap_framerate)")
    p.add_argument("--robot", default="g1",
                   help="a built-in robot (g1, talos, icub, baxter) or a profile .toml (default: g1)")
    p.add_argument("--out", required=True, help="output robot motion .npz")
    p.add_argument("--report", help="report JSON (default: OUT with .report.json)")
    p.add_argument("--no-self-collision", action="store_true", help="disable self-collision avoidance")
    p.add_argument("--height", type=float, default=1.70, help="body height of the default skeleton [m]")
    p.add_argument("--smpl-model", help="SMPL model .npz for exact joints from the clip's betas (not shipped)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..mocap.retargeting import RetargetOptions, retarget_file
    from ..mocap.smpl import default_skeleton
    from ..robot_model.model import Robot

    robot = Robot.load(args.robot)
    default_skeleton(args.height)  # validate before the (slow) solver build
    options = RetargetOptions(self_collision=not args.no_self_collision, height_m=args.height,
                              smpl_model=args.smpl_model)
    out = Path(args.out)
    report_path = Path(args.report) if args.report else out.with_suffix(".report.json")
    report = retarget_file(args.demo, robot, out, report_path, options)
    hand = report.hand_position_error_mm
    coll = ("off" if report.min_self_distance_m is None
            else (f"min distance {report.min_self_distance_m * 1000:.1f} mm, "
                  f"{report.self_collision_frames} frames in contact"))
    print(f"retargeted {args.demo} onto {robot.name}: {report.frames} frames at {report.solve_fps:.0f} frames/s")
    print(f"  hand error mm: median {hand['median']:.1f}, p95 {hand['p95']:.1f}, max {hand['max']:.1f}")
    print(f"  joint-limit violations {report.joint_limit_violations}, velocity ratio {report.max_velocity_ratio:.2f}, "
          f"acceleration ratio {report.max_acceleration_ratio:.2f}")
    print(f"  self-collision: {coll}")
    print(f"  similarity to the demonstration {report.similarity:.3f} (hand paths), amplitude "
          f"{report.amplitude_ratio:.2f}" + (f", gesture scaled to {report.workspace_scale:.0%} to fit "
                                             f"{robot.name}'s reach" if report.workspace_scale < 1.0 else "")
          + ("" if report.hand_orientation else ", hand orientation given up"))
    if robot.calibration.virtual:
        print(f"  calibration: {robot.calibration.summary()}")
    print(f"  wrote {out} and {report_path}")
    return 0
