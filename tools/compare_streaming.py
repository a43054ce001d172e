"""Streaming plans against offline plans of the same text: what committing early costs.

    python tools/compare_streaming.py [--quick] [--min-words N] [--json FILE]

Items: the paper's scenes S1-S5 (their scripts fed segment by segment), the
multi-sentence dialogues of ``scenarios/texts.json`` and a long dialogue (the text of
``tools/bench.py``'s ``long`` section, 600 words here; ``--quick`` skips it), the
texts fed word by word to the offline scripter. The offline plan is
:func:`~wavesync_motion.pipeline.plan.plan_dialogue` of the whole script, eSpeak NG
speaking it at once. Per item:

* ``chunks``: committed chunks (the empty final one not counted);
* ``extra_silence_s``: how much later the last word ends streamed than offline [s]
  (the seams' returns to rest, per-group lead-ins, per-sentence synthesis);
* ``silence_pct``: inserted silence (pauses + seam waits) as % of the speech, offline / streamed;
* ``gestures_changed``: segments whose played gesture differs (another label,
  replaced, dropped or added), of the segments with a gesture in either plan;
* ``stroke_offset_ms``: per gesture played in both with the same label, the change
  of its stroke's offset from its target (``peak_s - target_s``): median / max |.| [ms].

Exit code 0.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

TOOLS = Path(__file__).resolve().parent
if str(TOOLS) not in sys.path:
    sys.path.insert(0, str(TOOLS))

#: Words of the long dialogue compared here (the ``long`` bench speaks 1,800; 600 keep
#: the comparison under a minute and already span ~40 sentences).
LONG_WORDS = 600


def _offline(script, robot, library, seed: int):
    from wavesync_motion.pipeline.plan import plan_dialogue
    from wavesync_motion.speech import synthesize

    sp = synthesize(script)
    return plan_dialogue(script, sp.timings, robot, library, seed=seed, audio=sp.audio, sample_rate=sp.sample_rate)


def _played(gestures) -> dict[int, tuple[str, float]]:
    """Segment index -> (label, stroke offset from its target [s]) of the played gestures."""
    out = {}
    for g in gestures:
        if g.get("played_s") is None:
            continue
        out[int(g["segment"])] = (str(g["label"]), float(g["peak_s"]) - float(g["target_s"] if g["target_s"]
                                                                            is not None else g["peak_s"]))
    return out


def compare_item(name: str, pieces, script, robot, library, *, seed: int = 0, min_words: int = 0) -> dict[str, Any]:
    """Stream ``pieces`` (text fragments or segments) and plan ``script`` offline; the figures."""
    from wavesync_motion.live.streaming import StreamingPlanner

    off = _offline(script, robot, library, seed)
    planner = StreamingPlanner(robot, library, seed=seed, min_words=min_words)
    t0 = time.perf_counter()
    chunks = []
    for p in pieces:
        chunks += planner.feed(p)
    chunks += planner.close()
    stream_s = time.perf_counter() - t0
    words_off = off.timings.words
    words_st = [w for c in chunks for w in c.words]
    speech_off = sum(w.end_s - w.start_s for w in words_off)
    end_off = float(words_off[-1].end_s)
    end_st = float(words_st[-1].end_s)
    # inserted silence: the plans' pauses (scheduler, composer, lead-ins) plus the seams' waits
    inserted_off = float(off.plan.total_delay_s)
    inserted_st = sum(c.silence_s for c in chunks)
    real = [c for c in chunks if len(c.t)]
    seam_wait = sum(c.t1 - c.speech_end_s for c in real[:-1])     # speech waits for the arm at each seam
    doc_off = off.schedule_json()
    p_off = _played(doc_off["gestures"])
    p_st = _played([g for c in chunks for g in c.gestures])
    segs = set(p_off) | set(p_st)
    changed = sum(1 for s in segs if p_off.get(s, (None,))[0] != p_st.get(s, (None,))[0])
    deltas = [abs(p_st[s][1] - p_off[s][1]) for s in segs if s in p_off and s in p_st and p_off[s][0] == p_st[s][0]]
    return {
        "item": name, "words": len(words_off), "chunks": sum(1 for c in chunks if len(c.t)),
        "speech_s": round(end_off, 3),
        "extra_silence_s": end_st - end_off,
        "silence_pct_offline": 100 * inserted_off / speech_off if speech_off else 0.0,
        "silence_pct_streamed": 100 * (inserted_st + seam_wait) / speech_off if speech_off else 0.0,
        "gestures": len(segs), "gestures_changed": changed,
        "stroke_offset_median_ms": 1e3 * statistics.median(deltas) if deltas else 0.0,
        "stroke_offset_max_ms": 1e3 * max(deltas) if deltas else 0.0,
        "stream_s": stream_s,
        "audit_ok": all(c.audit_ok for c in chunks) and bool(off.audit.ok),
    }


def run(quick: bool = False, min_words: int = 0, seed: int = 0) -> dict[str, Any]:
    from wavesync_motion._paths import data_dir
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.robot_model.model import Robot
    from wavesync_motion.scripting.script import Script
    from wavesync_motion.scripting.scripter import script_from_text

    robot = Robot.load("g1")
    library = GestureLibrary.default("g1")
    scen = data_dir("scenarios")
    rows = []
    for path in sorted(scen.glob("s[1-5]_*.json")):
        script = Script.from_json(path)
        rows.append(compare_item(path.stem.split("_")[0].upper(), list(script.segments), script, robot, library,
                                 seed=seed, min_words=min_words))
    texts = json.loads((scen / "texts.json").read_text(encoding="utf-8"))
    items = [(f"dialogue {i + 1}", t) for i, t in enumerate(texts["dialogues"])]
    if not quick:
        from bench import _long_text

        items.append((f"long ({LONG_WORDS} words)", _long_text(LONG_WORDS)))
    vocab, types = library.vocabulary(), library.types()
    for name, text in items:
        script = script_from_text(text, vocab, types)
        words = text.split(" ")
        pieces = [w + (" " if k + 1 < len(words) else "") for k, w in enumerate(words)]
        rows.append(compare_item(name, pieces, script, robot, library, seed=seed, min_words=min_words))
    return {"min_words": min_words, "seed": seed, "rows": rows}


def table(res: dict[str, Any]) -> str:
    head = ("| item | words | chunks | extra silence [s] | silence offline / streamed [%] | gestures changed | "
            "stroke offset change median / max [ms] |")
    out = [head, "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in res["rows"]:
        out.append(f"| {r['item']} | {r['words']} | {r['chunks']} | {r['extra_silence_s']:+.3f} | "
                   f"{r['silence_pct_offline']:.1f} / {r['silence_pct_streamed']:.1f} | "
                   f"{r['gestures_changed']} of {r['gestures']} | "
                   f"{r['stroke_offset_median_ms']:.1f} / {r['stroke_offset_max_ms']:.1f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="no long dialogue")
    ap.add_argument("--min-words", type=int, default=0, help="StreamingPlanner(min_words=...)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args(argv)
    res = run(args.quick, args.min_words)
    print(table(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
