"""Benchmark of schedule + compose + audit on the paper's scene S2 (G1, shipped library).

    python tools/bench_pipeline.py [--quick]

Prints JSON: warm medians [ms] of ``plan_dialogue`` (align, style/bounds from the
cache, schedule, compose at 100 Hz, pauses into timings and audio, audit with
self-distances on every sample) and of its parts. Target (issue 5): < 200 ms warm.
"""
from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench_timing import median_seconds

TARGET_MS = 200.0
RATE_HZ = 100.0


def _median_ms(fn: Callable[[], Any], repeats: int) -> float:
    return 1e3 * median_seconds(fn, repeats)


def run(quick: bool = False) -> dict[str, Any]:
    """S2 schedule + compose + audit, warm; returns a JSON-ready dict of medians [ms]."""
    from wavesync_motion._paths import project_root
    from wavesync_motion.checks.self_collision import self_collision_distances
    from wavesync_motion.pipeline.dialogue_audit import audit_composition
    from wavesync_motion.pipeline.plan import plan_dialogue
    from wavesync_motion.pipeline.segment_gestures import load_library
    from wavesync_motion.planning.composition.composer import compose
    from wavesync_motion.planning.composition.params import JointLimits
    from wavesync_motion.robot_model.model import Robot
    from wavesync_motion.scripting.script import Script
    from wavesync_motion.speech import synthesize

    repeats = 2 if quick else 30
    root = project_root() or Path(__file__).resolve().parent.parent
    robot = Robot.load("g1")
    library = load_library(robot)
    script = Script.from_json(root / "scenarios" / "s2_casual.json")
    speech = synthesize(script)

    def plan():
        return plan_dialogue(script, speech.timings, robot, library, audio=speech.audio,
                             sample_rate=speech.sample_rate, rate_hz=RATE_HZ)

    t0 = time.perf_counter()
    res = plan()
    cold_ms = 1e3 * (time.perf_counter() - t0)
    total = _median_ms(plan, repeats)
    limits = JointLimits.from_robot(robot)
    motions = [g.motion for g in res.gestures]
    # the composer on the scheduler's own plan: recover it by re-running the schedule-only path
    from dataclasses import replace

    from wavesync_motion.planning.schedule_types import GestureRequest, SchedulerParams
    from wavesync_motion.planning.wavefront import schedule
    from wavesync_motion.speech import align

    timings = align(script, speech.timings)
    words = [replace(w, alpha=a, segment=s)
             for w, a, s in zip(timings.words, script.weights, script.segment_of_word)]
    reqs = [GestureRequest(g.segment, g.nominal_duration_s, g.stroke_phase, g.lower_bound_s,
                           script.emphasis_spans[g.segment], g.label) for g in res.gestures]
    params = replace(SchedulerParams())
    sched_ms = _median_ms(lambda: schedule(words, reqs, params), repeats)
    plan0 = schedule(words, reqs, params)
    compose_ms = _median_ms(lambda: compose(plan0, motions, limits), repeats)
    comp = compose(plan0, motions, limits)
    audit_ms = _median_ms(lambda: audit_composition(comp, robot), repeats)
    q = comp.trajectory.q
    dist_ms = _median_ms(lambda: self_collision_distances(robot, q), repeats)
    dist2_ms = _median_ms(lambda: self_collision_distances(robot, q, stride=2), repeats)
    return {
        "scene": "S2",
        "rate_hz": RATE_HZ,
        "samples": int(len(res.trajectory.t)),
        "gestures": len(res.gestures),
        "repeats": repeats,
        "cold_ms": cold_ms,
        "plan_dialogue_ms": total,
        "schedule_ms": sched_ms,
        "compose_ms": compose_ms,
        "audit_ms": audit_ms,
        "self_distances_all_samples_ms": dist_ms,
        "self_distances_every_2nd_ms": dist2_ms,
        "target_ms": TARGET_MS,
        "meets_target": total < TARGET_MS,
        "audit_ok": res.audit.ok,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args()
    print(json.dumps(run(args.quick), indent=2))


if __name__ == "__main__":
    main()
