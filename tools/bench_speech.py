"""Benchmark of the speech front end: offline scripting + eSpeak NG TTS + SIW.

    python tools/bench_speech.py [--quick]

Prints JSON: medians over repeated warm runs [s]. Target (issue 4): scripting + TTS
+ SIW of a 20-word sentence < 0.3 s warm.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import numpy as np

from wavesync_motion.planning.siw import SIW
from wavesync_motion.scripting.scripter import script_from_text
from wavesync_motion.speech import synthesize

#: 20 words.
SENTENCE_20 = ("Hello everyone, welcome to our research space where the robot will show you "
               "how large and small gestures can look.")
TARGET_20_WORDS_S = 0.3
#: SIW sampling rate of the benchmark [Hz] (the trajectory control rate).
SIW_RATE_HZ = 100.0


def _pipeline(text: str) -> dict[str, float]:
    t0 = time.perf_counter()
    script = script_from_text(text)
    t1 = time.perf_counter()
    speech = synthesize(script)
    t2 = time.perf_counter()
    wave = SIW.from_script(script, speech.timings)
    t = np.arange(0.0, speech.duration_s, 1.0 / SIW_RATE_HZ)
    wave(t)
    for j in range(len(script.segments)):
        wave.segment_peak(j)
    t3 = time.perf_counter()
    return {"script_s": t1 - t0, "tts_s": t2 - t1, "siw_s": t3 - t2, "total_s": t3 - t0,
            "audio_s": speech.duration_s}


def _medians(text: str, repeats: int) -> dict[str, float]:
    _pipeline(text)  # warm-up: wordfreq tables, eSpeak NG initialization
    runs = [_pipeline(text) for _ in range(repeats)]
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def run(quick: bool = False) -> dict:
    """Run the benchmark; returns medians [s] (``quick``: fewer repeats, no long dialogue)."""
    result: dict[str, Any] = {"sentence_20_words": _medians(SENTENCE_20, 5 if quick else 21)}
    result["sentence_20_words"]["n_words"] = len(script_from_text(SENTENCE_20).words)
    result["sentence_20_words"]["target_s"] = TARGET_20_WORDS_S
    result["sentence_20_words"]["ok"] = result["sentence_20_words"]["total_s"] < TARGET_20_WORDS_S
    if not quick:
        long = ("Our robot waves hello to everyone in the room and then it points at the very large screen. "
                "Attention, do not touch the cables! ") * 75  # 1,800 words
        result["dialogue_1800_words"] = _medians(long, 3)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, skip the 1,800-word dialogue")
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
