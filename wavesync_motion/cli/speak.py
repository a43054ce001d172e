"""``wavesync speak TEXT | --script FILE --out DIR``: offline TTS with word timings.

Writes ``DIR/speech.wav`` (16-bit mono) and ``DIR/timings.json``
(``{"words": [{"word", "start", "end", "stress_s"}], "stress_source", "sample_rate", ...}``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import InputError
from .._io import check_output_folder, staged_outputs, write_json_atomic


def register(subparsers) -> None:
    from ..speech import DEFAULT_RATE_WPM

    p = subparsers.add_parser("speak", help="speak a text or script offline (eSpeak NG) and time every word",
                              description="Speak a text or a script offline (eSpeak NG); write "
                                          "DIR/speech.wav and DIR/timings.json.")
    p.add_argument("text", nargs="?", help="the text to speak (or use --script)")
    p.add_argument("--script", type=Path, help="a script JSON file (scene-file format)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--voice", default="en", help="eSpeak NG voice (default: en)")
    p.add_argument("--rate-wpm", type=int, default=None, metavar="WPM",
                   help=f"speaking rate [words per minute] (default: {DEFAULT_RATE_WPM})")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..scripting.script import Script
    from ..speech import DEFAULT_RATE_WPM, synthesize, write_wav

    if (args.text is None) == (args.script is None):
        raise InputError("speak", "", "give either TEXT or --script FILE")
    check_output_folder(args.out)
    source = Script.from_json(args.script) if args.script is not None else args.text
    rate = DEFAULT_RATE_WPM if args.rate_wpm is None else args.rate_wpm
    speech = synthesize(source, voice=args.voice, rate_wpm=rate)
    out: Path = args.out
    doc = speech.timings.to_json()
    doc.update({"audio_duration_s": round(speech.duration_s, 6), "voice": args.voice, "rate_wpm": rate,
                "text": speech.text})
    with staged_outputs(out) as staging:   # both files or neither
        write_wav(staging / "speech.wav", speech.audio, speech.sample_rate)
        write_json_atomic(staging / "timings.json", doc)
    print(f"wrote {out / 'speech.wav'} ({speech.duration_s:.2f} s) and {out / 'timings.json'} "
          f"({len(speech.timings.words)} words)")
    return 0
