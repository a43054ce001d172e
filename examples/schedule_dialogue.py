"""Schedule gestures for a dialogue written in Python, and write every output.

    python examples/schedule_dialogue.py [OUT_DIR]

A script is a list of prosodic segments, each with at most one gesture: the words'
importance in [0, 1], the emphasized word (the gesture's stroke lands on its stressed
syllable), the gesture label from the robot's library, and an emotion (motion style).
Speech comes from eSpeak NG, offline; the Wavefront scheduler places the gestures
against its word timings, inserting short pauses where two gestures would collide.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import wavesync_motion as ws

# The scene-file format (the same JSON that ``wavesync say --script`` reads).
DIALOGUE = {"sequence": [
    {"text": "Hello everyone,", "emphasized_word": "Hello", "emotion": "friendly",
     "word_importance": {"hello": 1.0, "everyone": 0.6}, "body_language": {"action": "hello"}},
    {"text": "please stop right there.", "emphasized_word": "stop", "emotion": "serious",
     "word_importance": {"please": 0.3, "stop": 1.0, "right": 0.5, "there": 0.7},
     "body_language": {"action": "stop"}},
    {"text": "The exit is over that way.", "emphasized_word": "that way", "emotion": "neutral",
     "word_importance": {"exit": 0.8, "that": 0.9, "way": 0.9}, "body_language": {"action": "point"}},
]}


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path(tempfile.mkdtemp(prefix="wavesync-dialogue-"))
    script = ws.Script.from_json(DIALOGUE)        # validated; errors name the field
    robot = ws.Robot.load("g1")
    library = ws.GestureLibrary.default("g1")     # the shipped library (see build_library.py)

    speech = ws.synthesize(script, rate_wpm=160)  # audio + word and stress timings [s]
    result = ws.plan_dialogue(script, speech.timings, robot, library, seed=0, rate_hz=100.0,
                              audio=speech.audio, sample_rate=speech.sample_rate)

    # Each gesture's stroke (peak) against its target: the stressed syllable.
    for g in result.plan.gestures:
        print(f"{g.label:<6} stroke {g.peak_s:5.2f} s (target {g.target_s:5.2f} s), "
              f"duration {g.duration_s:.2f} s")
    a = result.audit
    print(f"{result.trajectory.duration_s:.2f} s of motion at {result.trajectory.rate_hz:g} Hz, "
          f"{1e3 * result.plan.total_delay_s:.0f} ms of pauses inserted; audit {'ok' if a.ok else 'NOT ok'} "
          f"(velocity ratio {a.max_velocity_ratio:.2f}, acceleration ratio {a.max_acceleration_ratio:.2f})")

    # schedule.json, trajectory.npz/.csv, timings.json, speech.wav, audit.json, pulses.png
    files = result.write(out)
    print(f"wrote {len(files)} files to {out}: {', '.join(sorted(f.name for f in files))}")
    return 0 if a.ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
