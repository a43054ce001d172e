"""``wavesync say "TEXT" | --script FILE``: the whole pipeline, on embedded defaults.

Offline scripter (or an LLM with ``--llm``), eSpeak NG speech, SIW, Wavefront
schedule, composition, audit and preview, written to ``--out`` (default
``out/<slug>``). ``--ros2-bag DIR`` / ``--ros2-yaml FILE`` also write a ROS 2
bag / a ``JointTrajectory`` YAML of the outputs (when the audit is ok; see
:mod:`wavesync_motion.cli.export`). Exit code 0 when the audit is ok, 1 when
it is not (the files are written), 2 on bad input (nothing is written).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from .export import add_ros2_options

EXIT_AUDIT_FAILED = 1

_STAGE_TEXT = {
    "load": "loading the robot and its gesture library",
    "script": "scripting (importance, emphasis, gestures, emotion)",
    "speech": "speaking with eSpeak NG (word and stress timings)",
    "schedule": "scheduling, composing and auditing",
    "siw": "plotting the Semantic Importance Wave",
    "write": "writing the outputs",
    "preview": "exporting the HTML preview",
}

SUMMARY_LINES = 20
"""Gestures (and dropped ones) listed in the summary; the rest are in schedule.json."""


def register(sub: argparse._SubParsersAction) -> None:
    from ..planning.schedule_types import ALIGNMENTS, MODES
    from ..scripting.llm_config import DEFAULT_TIMEOUT_S, TIMEOUT_ENV
    from ..speech import DEFAULT_RATE_WPM

    p = sub.add_parser("say", help="speak a text with synchronized gestures (the main job)",
                       description=__doc__.splitlines()[0])
    p.add_argument("text", nargs="?", help="what the robot says")
    p.add_argument("--script", type=Path, help="a script JSON file instead of a text (scene-file format)")
    p.add_argument("--robot", default="g1", help="robot name or profile .toml path (default: g1)")
    p.add_argument("--library", type=Path, default=None,
                   help="gesture library folder (default: library/<name>/ of the project for a robot in robots/, "
                        "else library/<name>/ next to the --robot profile)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/<slug of the text>)")
    p.add_argument("--mode", choices=MODES, default="fluent",
                   help="fluent (speech first, the default), full (the paper) or an ablation")
    p.add_argument("--alignment", choices=ALIGNMENTS, default="stroke", help="peak alignment (default: stroke)")
    p.add_argument("--seed", type=int, default=0, help="style seed (default: 0)")
    p.add_argument("--voice", default="en", help="eSpeak NG voice (default: en)")
    p.add_argument("--rate-wpm", type=int, default=None, metavar="WPM",
                   help=f"speaking rate [words per minute] (default: {DEFAULT_RATE_WPM})")
    p.add_argument("--llm", action="store_true", help="script the text with an OpenAI-compatible LLM server")
    p.add_argument("--llm-url", help="LLM server URL (or WAVESYNC_LLM_URL)")
    p.add_argument("--llm-model", help="LLM model name (or WAVESYNC_LLM_MODEL)")
    p.add_argument("--llm-timeout", type=_seconds, default=None, metavar="SECONDS",
                   help="deadline of the whole LLM exchange, retries included [s] "
                        f"(or {TIMEOUT_ENV}; default: {DEFAULT_TIMEOUT_S:g})")
    p.add_argument("--llm-fallback", action="store_true", help="use the offline scripter if the LLM fails")
    p.add_argument("--no-preview", action="store_true", help="skip preview.html")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    add_ros2_options(p)
    p.set_defaults(func=run)


def _seconds(text: str) -> float:
    """A positive, finite number of seconds (``--llm-timeout``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    from .. import limits
    from .._errors import InputError

    if (args.text is None) == (args.script is None):
        raise InputError("say", "text", "give a TEXT or --script FILE (exactly one)")
    if args.text is not None and not args.text.strip():
        raise InputError("text", "", "nothing to say: the text is empty")
    # the declared size limits, before the heavy imports (robot, speech, scheduler)
    if args.text is not None:
        limits.check_text(args.text, "text")
    if args.script is not None and Path(args.script).is_file():
        size = Path(args.script).stat().st_size
        limits.check("SCRIPT_BYTES", size, args.script, "", f"{size:,} bytes")
    from ..pipeline.say import say, slug

    out = args.out
    if out is None:
        out = Path("out") / slug(args.text if args.text is not None else args.script.stem)
    llm = None
    if args.llm:
        from ..scripting.llm_config import LLMConfig

        llm = LLMConfig.from_env(args.llm_url, args.llm_model, timeout_s=args.llm_timeout)
    robot = args.robot
    ros2 = any(x is not None for x in (args.ros2_bag, args.ros2_yaml, args.ros2_start_time))
    if ros2:                  # before the slow stages: a bad bag folder or start time fails fast
        from ..robot_model.model import Robot
        from .export import check_ros2_options

        start_ns = check_ros2_options(args, out)
        robot = Robot.load(args.robot)
    started = time.perf_counter()

    def progress(stage: str) -> None:
        if not args.quiet:
            print(f"  [{time.perf_counter() - started:5.2f} s] {_STAGE_TEXT.get(stage, stage)}", file=sys.stderr)

    result = say(args.text, script=args.script, robot=robot, library=args.library, out_dir=out,
                 mode=args.mode, alignment=args.alignment, seed=args.seed, voice=args.voice,
                 rate_wpm=args.rate_wpm, llm=llm, llm_fallback=args.llm_fallback, preview=not args.no_preview,
                 progress=progress)
    d = result.dialogue
    audit = d.audit
    print(f"{d.robot_name}: {len(d.plan.gestures)} gesture(s) in {d.trajectory.duration_s:.2f} s of motion "
          f"({args.mode}, {args.alignment} alignment, seed {args.seed})")
    for g, word in list(zip(d.plan.gestures, d.emphasized_words))[:SUMMARY_LINES]:
        on = f"on {word!r}" if word else "on the segment's peak"
        print(f"  {g.label:12s} {on:28s} stroke {g.peak_s:6.2f} s (target {g.target_s:6.2f} s), "
              f"duration {g.duration_s:.2f} s (nominal {g.nominal_duration_s:.2f} s)")
    if len(d.plan.gestures) > SUMMARY_LINES:
        print(f"  ... {len(d.plan.gestures) - SUMMARY_LINES} more gesture(s) in schedule.json")
    for x in d.plan.dropped[:SUMMARY_LINES]:
        what = f"replaced by {x.replacement}" if x.action == "replaced" else "dropped"
        print(f"  {x.label:12s} (segment {x.segment}) {what}: {x.reason}")
    if len(d.plan.dropped) > SUMMARY_LINES:
        print(f"  ... {len(d.plan.dropped) - SUMMARY_LINES} more dropped or replaced gesture(s) in schedule.json")
    for note in result.grounding[:SUMMARY_LINES]:
        print(f"  {note}")
    if len(result.grounding) > SUMMARY_LINES:
        print(f"  ... {len(result.grounding) - SUMMARY_LINES} more stroke(s) put on their affiliate, in script.json")
    lead = d.composition.lead_in_s
    audio_s = len(d.audio) / d.sample_rate if d.audio is not None and d.sample_rate else 0.0
    share = f", {100 * d.plan.total_delay_s / audio_s:.1f} % of the audio" if audio_s else ""
    print(f"  silence inserted {d.plan.total_delay_s * 1000:.0f} ms{share} ({lead * 1000:.0f} ms before the first "
          f"word while the first gesture prepares, {(d.plan.total_delay_s - lead) * 1000:.0f} ms between segments)")
    jerk = f", jerk ratio {audit.max_jerk_ratio:.2f}" if audit.jerk_limited else ""
    print(f"  audit {'ok' if audit.ok else 'NOT ok'}: "
          f"velocity ratio {audit.max_velocity_ratio:.2f}, acceleration ratio {audit.max_acceleration_ratio:.2f}"
          f"{jerk}, min self-distance {audit.min_self_distance_m * 1000:.0f} mm")
    print(f"  wrote {len(result.files)} files to {out}/: {', '.join(f.name for f in result.files)}")
    if ros2:
        from .export import write_ros2_outputs

        if not audit.ok:
            print("  no ROS 2 outputs: the audit is not ok (wavesync export writes them anyway)", file=sys.stderr)
        else:
            for line in write_ros2_outputs(args, out, robot, start_ns):
                print(f"  {line}")
    return 0 if audit.ok else EXIT_AUDIT_FAILED
