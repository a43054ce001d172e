"""``wavesync preview OUT_DIR [--html FILE] [--serve]``: watch a trajectory in Meshcat.

``OUT_DIR`` holds ``trajectory.npz`` (or is the ``.npz`` itself); ``speech.wav`` beside
it is embedded in the HTML. Without ``--html`` or ``--serve``, writes
``OUT_DIR/preview.html``. The robot is ``--robot``, else the ``robot`` named in the
trajectory or in ``schedule.json`` beside it, else the G1.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import InputError


def register(subparsers) -> None:
    from ..outputs.preview.meshes import DEFAULT_MAX_FACES
    from ..outputs.preview.scene import DEFAULT_FPS

    p = subparsers.add_parser("preview", help="preview a trajectory in Meshcat (HTML file or live viewer)",
                              description="Preview OUT_DIR/trajectory.npz in Meshcat: a self-contained HTML "
                                          "file that plays offline, and/or a live viewer in real time.")
    p.add_argument("out_dir", type=Path, metavar="OUT_DIR", help="output folder holding trajectory.npz "
                                                                 "(or the .npz file)")
    p.add_argument("--html", type=Path, metavar="FILE",
                   help="write a self-contained HTML preview (default when --serve is not given: "
                        "OUT_DIR/preview.html)")
    p.add_argument("--serve", action="store_true", help="start a live Meshcat viewer, print its URL and play "
                                                        "the trajectory in real time until Ctrl-C")
    p.add_argument("--once", action="store_true", help="with --serve: play once, then exit")
    p.add_argument("--robot", help="a built-in robot (g1, talos, icub, baxter) or a profile .toml "
                                   "(default: the trajectory's "
                                   "or schedule.json's robot, else g1)")
    p.add_argument("--no-audio", action="store_true", help="do not embed speech.wav in the HTML")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS,
                   help=f"keyframe / update rate [Hz] (default: {DEFAULT_FPS:g})")
    p.add_argument("--max-faces", type=int, default=DEFAULT_MAX_FACES,
                   help=f"triangles per preview mesh (default: {DEFAULT_MAX_FACES})")
    p.set_defaults(func=run)


def _trajectory_path(out_dir: Path) -> Path:
    path = out_dir / "trajectory.npz" if out_dir.is_dir() else out_dir
    if not path.is_file():
        if out_dir.is_dir():
            raise InputError(str(out_dir), "trajectory.npz", "missing (not a complete output folder)")
        raise InputError(str(out_dir), "", "no such output folder or trajectory file")
    return path


def run(args: argparse.Namespace) -> int:
    from ..outputs.preview.page import export_html
    from ..outputs.preview.viewer import serve
    from ..planning.trajectory import load_trajectory
    from ..robot_model.model import Robot, recorded_robot
    from ..robot_model.profile import DEFAULT_ROBOT

    path = _trajectory_path(args.out_dir)
    trajectory = load_trajectory(path)
    robot = Robot.load(args.robot) if args.robot else (recorded_robot(path) or Robot.load(DEFAULT_ROBOT))
    html = args.html
    if html is None and not args.serve:
        html = path.parent / "preview.html"
    if html is not None:
        wav = path.parent / "speech.wav"
        audio = wav if wav.is_file() and not args.no_audio else None
        out = export_html(trajectory, robot, html, audio=audio, fps=args.fps, max_faces=args.max_faces)
        size_mb = out.stat().st_size / 1e6
        print(f"wrote {out} ({size_mb:.1f} MB, {trajectory.duration_s:.1f} s on {robot.name}"
              f"{', with audio' if audio else ''})", flush=True)
    if args.serve:
        serve(trajectory, robot, loop=not args.once, fps=args.fps, max_faces=args.max_faces,
              on_url=lambda url: print(f"meshcat viewer: {url} (Ctrl-C to stop)", flush=True))
    return 0
