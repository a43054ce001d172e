"""Joint-torque ratios of the shipped libraries and of the paper's scenes S1-S5.

    python tools/torque_report.py [--robots g1,talos,icub,baxter] [--scenes g1,talos]

Per library clip: max |tau| / effort limit (RNEA, :mod:`wavesync_motion.robot_model.dynamics`) of the
identity-style rollout at its nominal duration D0 and at the shortest duration the
scheduler may give it, L = max(rho_D D0, D_TOPP, D_uniform), and the same with gravity
alone (the robot held still at each sample). Per scene (``scenarios/s*.json``, offline
speech, default ``fluent`` mode): the composed trajectory's ratio and the joint where
it peaks. The numbers of docs/dynamics.md.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def library_rows(robot_name: str) -> list[tuple]:
    from wavesync_motion.gestures.preparation import prepare
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.planning.schedule_types import DEFAULT_RHO_D

    lib = GestureLibrary.default(robot_name)
    tm = lib.robot.torque_model
    rows = []
    for clip in lib:
        g = prepare(clip, None, lib.robot, collisions=False)
        d0 = g.nominal_duration_s
        lower = max(DEFAULT_RHO_D * d0, g.topp_min_duration_s, g.uniform_min_duration_s)
        out = [clip.label]
        for d in (d0, lower):
            t = np.linspace(0.0, d, max(8, int(np.ceil(d * 100)) + 1))
            q, qd, qdd = g.motion.sample(t, d)
            rep = tm.report(t, q, qd, qdd)
            out += [rep.max_torque_ratio, rep.joint]
        grav = tm.ratios(tm.gravity_torques(q)).max(initial=0.0)
        rows.append((*out, float(grav)))
    return rows


def scene_rows(robot_name: str) -> list[tuple]:
    import wavesync_motion as ws
    from wavesync_motion.scripting.script import Script

    robot = ws.Robot.load(robot_name)
    library = ws.GestureLibrary.default(robot_name)
    rows = []
    for path in sorted((ROOT / "scenarios").glob("s[1-5]_*.json")):
        script = Script.from_json(path)
        speech = ws.synthesize(script)
        res = ws.plan_dialogue(script, speech.timings, robot, library, seed=0, audio=speech.audio,
                               sample_rate=speech.sample_rate)
        a = res.audit
        rows.append((path.stem, a.max_torque_ratio, a.torque_joint, a.torque_time_s))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", default="g1,talos,icub,baxter", help="libraries to measure")
    ap.add_argument("--scenes", default="g1,talos", help="robots to plan S1-S5 on")
    a = ap.parse_args(argv)
    for name in filter(None, a.robots.split(",")):
        print(f"\nlibrary/{name}: clip, ratio@D0, joint, ratio@L, joint, gravity-only@L")
        for label, r0, j0, rl, jl, grav in library_rows(name):
            print(f"  {label:<12} {r0:6.3f} {j0:<26} {rl:6.3f} {jl:<26} {grav:6.3f}")
    for name in filter(None, a.scenes.split(",")):
        print(f"\nscenes on {name}: scene, ratio, joint, time [s]")
        for scene, r, j, t in scene_rows(name):
            print(f"  {scene:<14} {r:6.3f} {j:<26} {t:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
