"""All benchmarks in one command: JSON plus a readable table, targets beside the figures.

    python tools/bench.py [--quick] [--json FILE] [--markdown FILE] [--skip SECTION,...]

Sections (each a median of repeated runs; the machine is recorded):

* ``retarget``  -- PlaCo retargeting frames/s with self-collision on and off
  (``tools/bench_retarget.py``);
* ``dmp``       -- DMP fit + rollout against ``movement_primitives`` on the same clip
  in the same run: speed ratio and both reproduction errors (``tools/bench_dmp.py``);
* ``scheduler`` -- ``schedule()`` latency for n = 3, 14, 100, 1 000, 10 000 gestures
  with the fitted growth exponent, and TOPP-RA time per gesture
  (``tools/bench_scheduler.py``);
* ``speech``    -- scripting + TTS + SIW of a 20-word sentence (``tools/bench_speech.py``);
* ``library``   -- a full library build (``tools/bench_library.py``; skipped by ``--quick``);
* ``pipeline``  -- ``tools/bench_pipeline.py`` when present, and in any case the
  S2 scene's schedule + compose + audit (warm) and the warm API text -> trajectory
  of a 10-word sentence, with the stage breakdown of what ``wavesync say`` does;
* ``say``       -- a cold ``wavesync say`` of 10 words as a subprocess;
* ``long``      -- a 1,800-word ``wavesync say`` as a subprocess (wall time, peak RSS of
  the child, preview size) and a 10 MB script's rejection time (skipped by ``--quick``);
* ``ros2``      -- ``wavesync export OUT --ros2-bag DIR`` of the quick-start sentence's
  output folder, in process with the robot loaded: reading the folder and writing
  the bag (median, and the first call with the ``rosbags`` import), and the YAML;
* ``streaming`` -- :class:`~wavesync_motion.live.streaming.StreamingPlanner`, warm, in process:
  latency from the moment a first sentence's text is complete (its last word
  arrives, the words :data:`STREAM_WORD_PACE_S` apart like an LLM's; a word that
  arrives while the planner is busy waits, and that counts) to its committed chunk,
  for sentences the process has never planned (median and max over the 20 held-out
  sentences of ``scenarios/heldout.json`` and the 20 of ``scenarios/texts.json``; the
  target figure), the same with the words fed back to back (the sentences of
  ``texts.json``'s dialogues), the time of each feed of a word that
  completes no sentence (the look-ahead's cost, p50 / p95 / max), the same latency
  for one sentence repeated (the process's caches answer it), and a 10-minute
  dialogue fed word by word, planned faster than real time by the reported factor
  (``--quick``: 3 + 3 sentences, 30 s);
* ``serve``     -- ``wavesync serve`` on loopback (``tools/bench_serve.py``): the first
  committed chunk over ``WS /stream`` after a new sentence's last word is sent, the
  words paced like an LLM's (warm, median; also in a burst, and repeated), and 200
  ``POST /say`` from 4 concurrent clients (``--quick``: 4): p50 / p99 latency,
  errors, the server's RSS before and after;
* ``fluency``   -- ``fluent`` and ``full`` side by side on the five scenes and the
  sentences and dialogues of ``scenarios/texts.json`` (``--quick``: S1, S5 and three
  sentences): inserted silence, gestures performed, sync, peak jerk, run time
  (``evaluation.fluency``, the same numbers ``wavesync evaluate`` prints).

* ``torque``    -- what enforcing the effort limits costs: the warm ``plan_dialogue`` of
  the S2 scene on the G1 with the limits enforced (TOPP-RA and retiming bounds, blends
  checked and slowed, the final RNEA check) and with ``enforce = false``, side by side,
  the ratio, and the final check's own time.

``--markdown FILE`` writes the table as Markdown (the body of ``docs/benchmarks.md``).
Exit code 0 (targets missed are reported, not failed).
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

TOOLS = Path(__file__).resolve().parent
if str(TOOLS) not in sys.path:
    sys.path.insert(0, str(TOOLS))

from bench_timing import median_seconds  # noqa: E402  (tools/ is on the path now)

SECTIONS = ("retarget", "dmp", "scheduler", "speech", "library", "pipeline", "say", "long", "streaming", "fluency",
            "ros2", "torque", "serve")

SENTENCE_10 = "Hello everyone, welcome to our research space and the big screen."
"""The 10-word sentence of the ``wavesync say`` / warm API targets."""

QUICKSTART = "Hello everyone, welcome to our research space."
"""The README's quick-start sentence (the ROS 2 bag target)."""

#: Speed targets: (section, description, path into the results, comparison, value).
TARGETS: tuple[tuple[str, str, tuple, str, float], ...] = (
    ("retarget", "retargeting with self-collision [frames/s]", ("retarget", "self_collision_on", "frames_per_s"),
     ">=", 1000.0),
    ("retarget", "retargeting without self-collision [frames/s]", ("retarget", "self_collision_off", "frames_per_s"),
     ">=", 5000.0),
    ("dmp", "DMP fit+rollout speed vs movement_primitives [x]", ("dmp", "speed_ratio"), ">=", 10.0),
    ("scheduler", "schedule 14 gestures [ms]", ("scheduler", "scheduler", "median_ms_14"), "<", 1.0),
    ("scheduler", "schedule 10 000 gestures [s]", ("scheduler", "scheduler", "median_s_10000"), "<", 1.0),
    ("scheduler", "scheduler growth exponent (linear)", ("scheduler", "scheduler", "growth_exponent"), "<=", 1.15),
    ("pipeline", "S2 schedule+compose+audit, warm [ms]", ("pipeline", "s2_plan_ms"), "<", 200.0),
    ("speech", "script+TTS+SIW of 20 words, warm [ms]", ("speech", "sentence_20_words", "total_ms"), "<", 300.0),
    ("say", "wavesync say, 10 words, cold [s]", ("say", "cold_s"), "<", 5.0),
    ("pipeline", "API text -> trajectory, 10 words, warm [s]", ("pipeline", "text_to_trajectory_s"), "<", 1.0),
    ("library", "library build [s]", ("library", "build_s"), "<", 60.0),
    ("long", "wavesync say, 1,800 words [s]", ("long", "say_s"), "<", 20.0),
    ("long", "wavesync say, 1,800 words: peak RSS [GB]", ("long", "peak_rss_gb"), "<", 1.5),
    ("long", "preview.html of 1,800 words [MB]", ("long", "preview_mb"), "<=", 10.0),
    ("long", "10 MB script rejected [s]", ("long", "reject_10mb_script_s"), "<", 1.0),
    ("streaming", "streaming: first committed chunk after its sentence ends, new sentences, warm [ms]",
     ("streaming", "first_chunk_ms"), "<=", 50.0),
    ("streaming", "streaming: 10-minute dialogue, planned faster than real time [x]",
     ("streaming", "realtime_factor"), ">=", 20.0),
    ("fluency", "fluent: inserted silence, worst item [% of the audio]",
     ("fluency", "modes", "fluent", "silence_pct_max"), "<=", 3.0),
    ("fluency", "fluent: requested gestures performed [%]", ("fluency", "modes", "fluent", "performed_pct"),
     ">=", 80.0),
    ("fluency", "fluent: sync median [ms]", ("fluency", "modes", "fluent", "sync_median_ms"), "<=", 30.0),
    ("fluency", "fluent: sync p90 [ms]", ("fluency", "modes", "fluent", "sync_p90_ms"), "<=", 80.0),
    ("fluency", "fluent: peak joint jerk / limit", ("fluency", "modes", "fluent", "max_joint_jerk_ratio"),
     "<=", 1.0),
    ("ros2", "ROS 2 bag of the quick-start sentence, warm [ms]", ("ros2", "bag_ms"), "<", 200.0),
    ("torque", "torque check (RNEA, whole trajectory) / plan_dialogue S2 warm [%]",
     ("torque", "check_overhead_pct"), "<", 20.0),
    ("serve", "serve: first committed chunk over WS /stream, new sentences, warm [ms]", ("serve", "ws_first_chunk_ms"),
     "<=", 50.0),
    ("serve", "serve: POST /say load, 4 clients: errors", ("serve", "load", "errors"), "<=", 0.0),
    ("serve", "serve: server RSS growth over the /say load [MB]", ("serve", "load", "rss_growth_mb"),
     "<=", 20.0),   # allocator noise: the warm-up pass has filled every cache with the same sentences
)


def machine() -> dict[str, Any]:
    """CPU model, cores, Python and library versions."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from importlib import metadata

    versions = {}
    for mod, dist in (("numpy", "numpy"), ("scipy", "scipy"), ("toppra", "toppra"), ("pinocchio", "pin"),
                      ("placo", "placo"), ("movement_primitives", "movement-primitives")):
        try:
            versions[mod] = metadata.version(dist)
        except metadata.PackageNotFoundError:   # an optional package missing is a fact, not an error
            versions[mod] = None
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    return {"cpu": cpu, "cores": os.cpu_count(), "usable_cores": affinity, "python": platform.python_version(),
            "platform": platform.platform(), **versions}


def _median_time(fn: Callable[[], Any], repeats: int) -> float:
    return median_seconds(fn, repeats)


# --------------------------------------------------------------------------- sections

def bench_scheduler_section(quick: bool) -> dict[str, Any]:
    res = importlib.import_module("bench_scheduler").run(quick)
    s = res["scheduler"]
    by_n = dict(zip(s["sizes"], s["median_s"]))
    s["median_ms_14"] = 1e3 * by_n.get(14, float("nan"))
    s["median_s_10000"] = by_n.get(10000, float("nan"))
    return res


def bench_speech_section(quick: bool) -> dict[str, Any]:
    res = importlib.import_module("bench_speech").run(quick)
    res["sentence_20_words"]["total_ms"] = 1e3 * res["sentence_20_words"]["total_s"]
    return res


def bench_pipeline_section(quick: bool) -> dict[str, Any]:
    """S2 plan (schedule + compose + audit) warm, text -> trajectory warm, stage breakdown."""
    from wavesync_motion._paths import project_root
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.pipeline.plan import plan_dialogue
    from wavesync_motion.robot_model.model import Robot
    from wavesync_motion.scripting.script import Script
    from wavesync_motion.scripting.scripter import script_from_text
    from wavesync_motion.speech import synthesize

    repeats = 2 if quick else 15
    out: dict[str, Any] = {"repeats": repeats}
    out["bench_pipeline"] = importlib.import_module("bench_pipeline").run(quick)

    stages: dict[str, float] = {}
    t0 = time.perf_counter()
    robot = Robot.load("g1")
    stages["robot_load_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    library = GestureLibrary.default("g1")
    stages["library_load_s"] = time.perf_counter() - t0

    root = project_root() or Path.cwd()
    s2 = Script.from_json(root / "scenarios" / "s2_casual.json")
    sp2 = synthesize(s2)
    plan_dialogue(s2, sp2.timings, robot, library, audio=sp2.audio, sample_rate=sp2.sample_rate)   # warm caches
    out["s2_plan_ms"] = 1e3 * _median_time(
        lambda: plan_dialogue(s2, sp2.timings, robot, library, audio=sp2.audio, sample_rate=sp2.sample_rate),
        repeats)

    def text_to_trajectory():
        script = script_from_text(SENTENCE_10)
        speech = synthesize(script)
        return plan_dialogue(script, speech.timings, robot, library, audio=speech.audio,
                             sample_rate=speech.sample_rate)

    text_to_trajectory()
    out["text_to_trajectory_s"] = _median_time(text_to_trajectory, repeats)

    # the stages of `wavesync say` (warm, in process), each a median
    holder: dict[str, Any] = {}

    def st_script():
        holder["script"] = script_from_text(SENTENCE_10)

    def st_tts():
        holder["speech"] = synthesize(holder["script"])

    def st_plan():
        sp = holder["speech"]
        holder["res"] = plan_dialogue(holder["script"], sp.timings, robot, library, audio=sp.audio,
                                      sample_rate=sp.sample_rate)

    tmp = Path(tempfile.mkdtemp(prefix="wavesync-bench-"))
    try:
        def st_write():
            holder["res"].write(tmp / "out")

        for name, fn in (("script_s", st_script), ("tts_s", st_tts), ("schedule_compose_audit_s", st_plan),
                         ("write_outputs_s", st_write)):
            stages[name] = _median_time(fn, repeats)
        from wavesync_motion.outputs.preview.page import export_html

        wav = tmp / "out" / "speech.wav"
        export_html(tmp / "out", robot, tmp / "preview.html", audio=wav if wav.is_file() else None)  # mesh cache
        stages["preview_html_s"] = _median_time(
            lambda: export_html(tmp / "out", robot, tmp / "preview.html", audio=wav if wav.is_file() else None),
            max(1, repeats // 3))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["say_stages"] = stages
    out["sentence"] = SENTENCE_10
    return out


def bench_say_section(quick: bool) -> dict[str, Any]:
    """Cold ``wavesync say`` (a fresh interpreter: imports, robot, library, everything)."""
    exe = shutil.which("wavesync", path=str(Path(sys.executable).parent)) or shutil.which("wavesync")
    cmd = [exe] if exe else [sys.executable, "-m", "wavesync_motion.cli"]
    times, rc, err = [], 0, ""
    for _ in range(1 if quick else 3):
        tmp = Path(tempfile.mkdtemp(prefix="wavesync-say-"))
        try:
            t0 = time.perf_counter()
            p = subprocess.run(cmd + ["say", SENTENCE_10, "--out", str(tmp / "out")], capture_output=True,
                               text=True, timeout=300)
            times.append(time.perf_counter() - t0)
            rc, err = p.returncode, p.stderr[-500:]
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        if rc != 0:
            break
    out = {"cold_s": statistics.median(times), "runs": len(times), "returncode": rc,
           "command": " ".join(Path(cmd[0]).name if i == 0 else c for i, c in enumerate(cmd)) +
           f' say "{SENTENCE_10}" --out TMP'}
    if rc != 0:
        out["stderr"] = err
        out["cold_s"] = None
    return out


def bench_ros2_section(quick: bool) -> dict[str, Any]:
    """The ROS 2 outputs of the quick-start sentence: read the output folder + write the bag."""
    from wavesync_motion.outputs import ros2
    from wavesync_motion.pipeline.say import say
    from wavesync_motion.robot_model.model import Robot

    tmp = Path(tempfile.mkdtemp(prefix="wavesync-ros2-"))
    try:
        t0 = time.perf_counter()
        robot = Robot.load("g1")
        robot_s = time.perf_counter() - t0
        out = tmp / "out"
        say(QUICKSTART, robot=robot, out_dir=out, preview=False)
        n = [0]

        def bag() -> None:
            n[0] += 1
            ros2.write_bag(out, tmp / f"bag{n[0]}", robot)

        t0 = time.perf_counter()
        bag()                                  # the first: imports rosbags, builds its type store
        first_s = time.perf_counter() - t0
        bag_s = _median_time(bag, 3 if quick else 10)
        yaml_s = _median_time(lambda: ros2.write_yaml(out, tmp / "t.yaml"), 3 if quick else 10)
        plan = ros2.read_output(out)
        mcap = next((tmp / "bag1").glob("*.mcap"))
        return {"bag_ms": 1e3 * bag_s, "first_bag_ms": 1e3 * first_s, "yaml_ms": 1e3 * yaml_s,
                "robot_load_ms": 1e3 * robot_s, "points": len(plan.trajectory.t),
                "duration_s": plan.trajectory.duration_s, "mcap_kb": mcap.stat().st_size / 1e3,
                "sentence": QUICKSTART}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_torque_section(quick: bool) -> dict[str, Any]:
    """What enforcing the effort limits costs a warm ``plan_dialogue`` (S2 on the G1):
    the same plan with the limits enforced (TOPP-RA and retiming bounds, blends checked
    and slowed, the final check) and with ``enforce = false``, side by side."""
    import dataclasses

    from wavesync_motion._paths import project_root
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.pipeline.plan import plan_dialogue
    from wavesync_motion.robot_model.model import Robot
    from wavesync_motion.scripting.script import Script
    from wavesync_motion.speech import synthesize

    repeats = 5 if quick else 15
    robot = Robot.load("g1")
    free = Robot(dataclasses.replace(robot.profile, effort_enforced=False))
    s2 = Script.from_json((project_root() or Path.cwd()) / "scenarios" / "s2_casual.json")
    sp = synthesize(s2)
    out: dict[str, Any] = {"repeats": repeats}
    for name, bot in (("enforced", robot), ("not_enforced", free)):
        library = GestureLibrary.load((project_root() or Path.cwd()) / "library" / "g1", robot=bot)

        def plan(bot=bot, library=library):
            return plan_dialogue(s2, sp.timings, bot, library, audio=sp.audio, sample_rate=sp.sample_rate)

        tr = plan().trajectory                               # warm caches
        out[f"plan_{name}_ms"] = 1e3 * _median_time(plan, repeats)
        out[f"samples_{name}"] = len(tr.t)
    tm = robot.torque_model
    out["final_check_ms"] = 1e3 * _median_time(lambda: tm.report(tr.t, tr.q, tr.qd, tr.qdd), repeats)
    # the check: RNEA over the whole trajectory, against the plan without it
    out["check_overhead_pct"] = 100.0 * out["final_check_ms"] / (out["plan_enforced_ms"] - out["final_check_ms"])
    # enforcement as a whole (blends slowed, bounds): a planning feature, reported
    out["enforcement_overhead_pct"] = 100.0 * (out["plan_enforced_ms"] / out["plan_not_enforced_ms"] - 1.0)
    return out


def _long_text(n_words: int) -> str:
    """``n_words`` words of the fluency texts, repeated (ends with a full stop)."""
    from wavesync_motion._paths import data_dir

    doc = json.loads((data_dir("scenarios") / "texts.json").read_text(encoding="utf-8"))
    words = " ".join(doc["dialogues"] + doc["sentences"]).split()
    text = " ".join((words * (n_words // len(words) + 1))[:n_words])
    return text if text.endswith(".") else text + "."


def bench_long_section(quick: bool) -> dict[str, Any]:
    """A long ``say`` in a child process (its peak RSS from ``getrusage``) and a huge script's rejection."""
    import resource

    if quick:
        return {"skipped": "--quick (a 1,800-word say takes about a minute)"}
    exe = shutil.which("wavesync", path=str(Path(sys.executable).parent)) or shutil.which("wavesync")
    cmd = [exe] if exe else [sys.executable, "-m", "wavesync_motion.cli"]
    tmp = Path(tempfile.mkdtemp(prefix="wavesync-long-"))
    try:
        text = _long_text(1800)
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t0 = time.perf_counter()
        p = subprocess.run(cmd + ["say", text, "--out", str(tmp / "out"), "-q"], capture_output=True, text=True,
                           timeout=1800)
        say_s = time.perf_counter() - t0
        rss_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        preview = tmp / "out" / "preview.html"
        seg = {"text": "word " * 50, "emphasized_word": None, "word_importance": {},
               "body_language": {"action": None}}
        big = tmp / "big.json"
        big.write_text(json.dumps({"sequence": [seg] * 40_000}))
        t0 = time.perf_counter()
        r = subprocess.run(cmd + ["say", "--script", str(big), "--out", str(tmp / "big"), "-q"], capture_output=True,
                           text=True, timeout=300)
        reject_s = time.perf_counter() - t0
        return {"words": 1800, "say_s": say_s if p.returncode in (0, 1) else None, "returncode": p.returncode,
                "peak_rss_gb": rss_kb / 1e6 if rss_kb > before else None,
                "preview_mb": preview.stat().st_size / 1e6 if preview.is_file() else None,
                "script_mb": big.stat().st_size / 1e6, "reject_10mb_script_s": reject_s,
                "reject_returncode": r.returncode, "note": "times include the interpreter start"}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


#: The first sentence of the streaming latency figure (10 words, one sentence).
STREAM_FIRST = SENTENCE_10
#: Gap between the words of the streaming latency figure [s]: ~33 words/s, an LLM
#: streaming ~45 tokens/s (the same as the service's figure, tools/bench_serve.py).
STREAM_WORD_PACE_S = 0.03
#: ``--quick`` (a smoke test: every figure measured, on few samples): sentences per
#: set of the streaming latencies, and the length of the streamed dialogue [s].
QUICK_SENTENCES = 3
QUICK_DIALOGUE_S = 30.0
#: Dialogue length of the streaming throughput figure [s of speech] (``--quick``: 60).
STREAM_DIALOGUE_S = 600.0


def bench_streaming_section(quick: bool) -> dict[str, Any]:
    """First-chunk latency (warm) and a long streamed dialogue's real-time factor."""
    from wavesync_motion._errors import WavesyncError
    from wavesync_motion._paths import data_dir
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.live.streaming import StreamingPlanner
    from wavesync_motion.robot_model.model import Robot

    robot = Robot.load("g1")
    library = GestureLibrary.default("g1")
    cpu: list[float] = []
    word_feeds: list[float] = []

    def first_chunk(text: str, pace_s: float = 0.0) -> float:
        """[s] from the arrival of the word that completes the text's first sentence to
        its chunk. The words arrive ``pace_s`` [s] apart (0: each as soon as the feed
        before it returned); a word that arrives while the planner is still busy with
        an earlier one waits, and that wait counts. Each feed of a word that completes
        no sentence is timed into ``word_feeds``."""
        planner = StreamingPlanner(robot, library)
        start = time.perf_counter()
        for k, w in enumerate(text.split(" ")):
            arrival = start + k * pace_s
            now = time.perf_counter()
            if now < arrival:
                time.sleep(arrival - now)
            c0, t0 = time.process_time(), time.perf_counter()
            chunks = planner.feed(w + " ")
            done = time.perf_counter()
            if chunks:                            # its full stop arrived: the sentence is complete
                cpu.append(time.process_time() - c0)   # this process only (speech is in a helper's fork)
                assert chunks[0].index == 0
                return done - (max(arrival, start) if pace_s else t0)
            word_feeds.append(done - t0)
        raise AssertionError(f"no sentence completed in {text!r}")

    first_chunk(STREAM_FIRST)                     # warm: robot, library, speech engine
    cpu.clear()
    word_feeds.clear()
    # sentences this process has not planned: nothing of them is cached but what other
    # texts left (prepared gestures of the same clip, emotion and segment)
    sets = {name: json.loads((data_dir("scenarios") / f"{name}.json").read_text(encoding="utf-8"))["sentences"]
            for name in ("heldout", "texts")}
    novel = {name: [first_chunk(x, STREAM_WORD_PACE_S) for x in (v[:QUICK_SENTENCES] if quick else v)]
             for name, v in sets.items()}
    every = [x for v in novel.values() for x in v]
    novel_cpu = list(cpu)
    feeds = sorted(word_feeds)
    # the same latency, words fed back to back (a text that is already there), on the
    # sentences of texts.json's dialogues, new to the process too
    dialogues = json.loads((data_dir("scenarios") / "texts.json").read_text(encoding="utf-8"))["dialogues"]
    burst_set = [x for d in dialogues for x in re.split(r"(?<=[.!?])\s+", d.strip()) if x]
    burst = [first_chunk(x) for x in burst_set[:QUICK_SENTENCES if quick else 20]]
    cpu.clear()
    repeats = 2 if quick else 15
    lat = sorted(first_chunk(STREAM_FIRST) for _ in range(repeats))
    latency = {"first_chunk_ms": 1e3 * statistics.median(every), "first_chunk_max_ms": 1e3 * max(every),
               "first_chunk_cpu_ms": 1e3 * statistics.median(novel_cpu), "first_chunk_sentences": len(every),
               **{f"{name}_first_chunk_ms": 1e3 * statistics.median(v) for name, v in novel.items()},
               **{f"{name}_first_chunk_max_ms": 1e3 * max(v) for name, v in novel.items()},
               "word_pace_s": STREAM_WORD_PACE_S,
               "burst_first_chunk_ms": 1e3 * statistics.median(burst), "burst_first_chunk_max_ms": 1e3 * max(burst),
               "burst_sentences": len(burst),
               "word_feed_p50_ms": 1e3 * feeds[len(feeds) // 2],
               "word_feed_p95_ms": 1e3 * feeds[min(len(feeds) - 1, round(0.95 * (len(feeds) - 1)))],
               "word_feed_max_ms": 1e3 * feeds[-1], "word_feeds": len(feeds),
               "repeat_first_chunk_ms": 1e3 * statistics.median(lat), "repeat_first_chunk_min_ms": 1e3 * lat[0],
               "repeat_first_chunk_cpu_ms": 1e3 * statistics.median(cpu), "repeats": repeats,
               "repeat_sentence": STREAM_FIRST}
    # a dialogue of the target length, word by word (the speech length is measured, not assumed)
    target_s = QUICK_DIALOGUE_S if quick else STREAM_DIALOGUE_S
    text = _long_text(int(target_s * 2.9))             # ~2.9 words/s at eSpeak NG's 175 words/min
    planner = StreamingPlanner(robot, library)
    pieces = text.split(" ")
    chunks = []
    t0 = time.perf_counter()
    try:
        for k, w in enumerate(pieces):
            chunks += planner.feed(w + (" " if k + 1 < len(pieces) else ""))
        chunks += planner.close()
    except WavesyncError as exc:       # the latency figures stand; the dialogue's failure is recorded
        return {**latency, "dialogue_words": len(pieces), "dialogue_error": f"{type(exc).__name__}: {exc}",
                "dialogue_failed_at_s": planner.t_committed_s}
    wall = time.perf_counter() - t0
    speech_s = chunks[-1].t1
    return {**latency, "dialogue_words": len(pieces), "dialogue_s": speech_s, "dialogue_chunks": len(chunks),
            "dialogue_wall_s": wall, "realtime_factor": speech_s / wall if wall > 0 else None}


def bench_fluency_section(quick: bool) -> dict[str, Any]:
    """``fluent`` against ``full`` (see the module doc)."""
    from wavesync_motion._paths import data_dir
    from wavesync_motion.checks.evaluation import QUICK_SCENARIOS, fluency, load_scenarios
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.robot_model.model import Robot
    from wavesync_motion.speech import synthesize

    robot = Robot.load("g1")
    library = GestureLibrary.default("g1")
    scen = load_scenarios(data_dir("scenarios"), QUICK_SCENARIOS if quick else None)
    speeches = {sid: synthesize(script) for sid, script, _ in scen}
    fluency(robot, library, scen[:1], speeches, 0, quick=True)          # warm caches (prepared gestures)
    res = fluency(robot, library, scen, speeches, 0, quick=quick)
    res.pop("s1_results", None)
    for m in res["modes"].values():
        m.pop("rows", None)
    t = {k: res["modes"][k]["seconds"] for k in ("fluent", "full")}
    res["time_ratio"] = t["fluent"] / t["full"] if t["full"] > 0 else None
    return res


def run(quick: bool = False, skip: Sequence[str] = ()) -> dict[str, Any]:
    """Every section not in ``skip``; a failing section records its error."""
    runners: dict[str, Callable[[], dict[str, Any]]] = {
        "retarget": lambda: importlib.import_module("bench_retarget").run(quick),
        "dmp": lambda: importlib.import_module("bench_dmp").run(quick),
        "scheduler": lambda: bench_scheduler_section(quick),
        "speech": lambda: bench_speech_section(quick),
        "library": lambda: ({"skipped": "--quick (a full build takes tens of seconds)"} if quick else
                            importlib.import_module("bench_library").run(False)),
        "pipeline": lambda: bench_pipeline_section(quick),
        "say": lambda: bench_say_section(quick),
        "long": lambda: bench_long_section(quick),
        "streaming": lambda: bench_streaming_section(quick),
        "fluency": lambda: bench_fluency_section(quick),
        "ros2": lambda: bench_ros2_section(quick),
        "torque": lambda: bench_torque_section(quick),
        "serve": lambda: importlib.import_module("bench_serve").run(quick),
    }
    res: dict[str, Any] = {"quick": quick, "machine": machine(), "command": "python tools/bench.py"
                           + (" --quick" if quick else ""), "sections_s": {}}
    for name in SECTIONS:
        if name in skip:
            res[name] = {"skipped": "--skip"}
            continue
        t0 = time.perf_counter()
        try:
            res[name] = runners[name]()
        except Exception as exc:    # one broken section must not hide the others
            res[name] = {"error": f"{type(exc).__name__}: {exc}"}
        res["sections_s"][name] = time.perf_counter() - t0
    res["targets"] = targets(res)
    return res


def _get(res: dict[str, Any], path: tuple) -> Any:
    cur: Any = res
    for k in path:
        if not isinstance(cur, dict) or k not in cur:
            return None
        cur = cur[k]
    return cur


def targets(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target with the measured value and whether it is met (None: not measured)."""
    ops = {">=": lambda a, b: a >= b, "<": lambda a, b: a < b, "<=": lambda a, b: a <= b}
    out = []
    for section, desc, path, op, value in TARGETS:
        v = _get(res, path)
        ok = None if not isinstance(v, (int, float)) or v != v else bool(ops[op](v, value))
        note = ""
        if v is None:
            sec = res.get(section, {})
            note = sec.get("skipped") or sec.get("error") or "not measured"
        out.append({"target": desc, "measured": v, "goal": f"{op} {value:g}", "met": ok, "note": note})
    dmp = res.get("dmp", {})
    if "ours" in dmp:
        ours, theirs = dmp["ours"]["max_rel_rms"], dmp["movement_primitives"]["max_rel_rms"]
        out.append({"target": "DMP reproduction error <= movement_primitives (max rel. RMS)",
                    "measured": ours, "goal": f"<= {theirs:.3g}", "met": ours <= theirs, "note": ""})
    return out


# --------------------------------------------------------------------------- tables

def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _med_max(d: dict[str, Any], name: str) -> str:
    """``"<name>_ms / <name>_max_ms"`` of a section, as the report prints a median and its maximum."""
    return f"{_fmt(d[f'{name}_ms'], 3)} / {_fmt(d[f'{name}_max_ms'], 3)}"


def rows(res: dict[str, Any]) -> list[tuple[str, str]]:
    """(figure, value) pairs of the detailed table."""
    r: list[tuple[str, str]] = []
    rt = res.get("retarget", {})
    for k in ("self_collision_on", "self_collision_off"):
        if k in rt:
            x = rt[k]
            r.append((f"retarget {k.replace('_', ' ')}: frames/s (median of {x['repeats']}, {x['clips']} clips, "
                      f"{x['frames']} frames)", _fmt(x["frames_per_s"])))
            r.append((f"retarget {k.replace('_', ' ')}: median hand error [mm]", _fmt(x["median_hand_error_mm"])))
    d = res.get("dmp", {})
    if "ours" in d:
        r.append((f"DMP fit+rollout, ours [ms] ({d['clip']['n_joints']} joints, {d['clip']['n_frames']} frames, "
                  f"{d['n_basis']} bases)", _fmt(d["ours"]["median_ms"])))
        r.append(("DMP fit+rollout, movement_primitives [ms]", _fmt(d["movement_primitives"]["median_ms"])))
        r.append(("DMP speed ratio [x]", _fmt(d["speed_ratio"])))
        r.append(("DMP max rel. RMS error, ours / movement_primitives",
                  f"{_fmt(d['ours']['max_rel_rms'])} / {_fmt(d['movement_primitives']['max_rel_rms'])}"))
    s = res.get("scheduler", {})
    if "scheduler" in s:
        for n, t in zip(s["scheduler"]["sizes"], s["scheduler"]["median_s"]):
            r.append((f"schedule n = {n} [ms]", _fmt(1e3 * t)))
        r.append(("scheduler growth exponent (n >= 100)", _fmt(s["scheduler"]["growth_exponent"], 3)))
        for k, v in s.get("topp", {}).items():
            r.append((f"TOPP-RA per gesture, {k.replace('_', ' ')} [ms]", _fmt(1e3 * v["median_s"])))
    sp = res.get("speech", {})
    if "sentence_20_words" in sp:
        x = sp["sentence_20_words"]
        r.append(("speech 20 words: script + TTS + SIW [ms]",
                  f"{_fmt(1e3 * x['script_s'])} + {_fmt(1e3 * x['tts_s'])} + {_fmt(1e3 * x['siw_s'])} "
                  f"= {_fmt(x['total_ms'])}"))
    lb = res.get("library", {})
    if "build_s" in lb:
        r.append((f"library build, {lb.get('robot')} ({lb.get('jobs')} jobs) [s]", _fmt(lb["build_s"])))
    p = res.get("pipeline", {})
    if "s2_plan_ms" in p:
        r.append(("S2 schedule + compose + audit, warm [ms]", _fmt(p["s2_plan_ms"])))
        r.append(("API text -> trajectory, 10 words, warm [ms]", _fmt(1e3 * p["text_to_trajectory_s"])))
        for k, v in p["say_stages"].items():
            r.append((f"say stage {k[:-2].replace('_', ' ')} [ms]", _fmt(None if v is None else 1e3 * v)))
    say = res.get("say", {})
    if "cold_s" in say:
        r.append(("wavesync say, 10 words, cold [s]", _fmt(say["cold_s"])))
    lo = res.get("long", {})
    if "say_s" in lo:
        r.append(("wavesync say, 1,800 words (cold, subprocess) [s]", _fmt(lo["say_s"], 3)))
        r.append(("  its peak RSS [GB]", _fmt(lo["peak_rss_gb"], 3)))
        r.append(("  its preview.html [MB]", _fmt(lo["preview_mb"], 3)))
        r.append((f"a {lo['script_mb']:.0f} MB script rejected (cold, subprocess) [s]",
                  _fmt(lo["reject_10mb_script_s"], 3)))
    st = res.get("streaming", {})
    if "first_chunk_ms" in st:
        r.append((f"streaming: first chunk of a first sentence not planned before, after its last word, words "
                  f"{1e3 * st['word_pace_s']:.0f} ms apart, warm [ms] (median / max of "
                  f"{st['first_chunk_sentences']}: held-out and texts.json)",
                  _med_max(st, "first_chunk")))
        for name in ("heldout", "texts"):
            if f"{name}_first_chunk_ms" in st:
                r.append((f"  {name}: median / max [ms]", _med_max(st, f"{name}_first_chunk")))
        r.append(("  CPU in the planner's process, median [ms]", _fmt(st["first_chunk_cpu_ms"], 3)))
        if "burst_first_chunk_ms" in st:
            r.append((f"  words fed back to back instead ({st['burst_sentences']} sentences of the dialogues): "
                      "median / max [ms]", _med_max(st, "burst_first_chunk")))
        r.append((f"streaming: feed of a word that ends no sentence (look-ahead) p50 / p95 / max [ms] "
                  f"({st['word_feeds']} feeds)", f"{_fmt(st['word_feed_p50_ms'], 3)} / "
                  f"{_fmt(st['word_feed_p95_ms'], 3)} / {_fmt(st['word_feed_max_ms'], 3)}"))
        r.append((f"streaming: first chunk of one sentence planned {st['repeats']} times, warm [ms] "
                  f"(median / min; CPU median)", f"{_fmt(st['repeat_first_chunk_ms'], 3)} / "
                  f"{_fmt(st['repeat_first_chunk_min_ms'], 3)}; {_fmt(st['repeat_first_chunk_cpu_ms'], 3)}"))
        if "dialogue_error" in st:
            r.append((f"streaming: {st['dialogue_words']} words fed word by word: failed after "
                      f"{st['dialogue_failed_at_s']:.0f} s of speech", st["dialogue_error"][:120]))
        else:
            r.append((f"streaming: {st['dialogue_words']} words ({st['dialogue_s']:.0f} s of speech, "
                      f"{st['dialogue_chunks']} chunks) fed word by word [s]", _fmt(st["dialogue_wall_s"], 3)))
            r.append(("streaming: faster than real time [x]", _fmt(st["realtime_factor"], 3)))
    fl = res.get("fluency", {})
    for mode, m in fl.get("modes", {}).items():
        r.append((f"{mode}: silence total / worst item [% of the audio] ({len(fl['items'])} items)",
                  f"{_fmt(m['silence_pct_total'], 3)} / {_fmt(m['silence_pct_max'], 3)}"))
        r.append((f"{mode}: performed as requested / replaced / dropped (of {m['requested']})",
                  f"{m['performed']} / {m['replaced']} / {m['dropped']}"))
        r.append((f"{mode}: sync median / p90 / max [ms]",
                  f"{_fmt(m['sync_median_ms'], 3)} / {_fmt(m['sync_p90_ms'], 3)} / {_fmt(m['sync_max_ms'], 3)}"))
        r.append((f"{mode}: peak joint jerk [rad/s^3] (÷ limit)",
                  f"{_fmt(m['max_joint_jerk'])} ({_fmt(m['max_joint_jerk_ratio'], 3)})"))
        r.append((f"{mode}: run time, all items [s]", _fmt(m["seconds"], 3)))
    if fl.get("time_ratio") is not None:
        r.append(("fluent / full run time [x]", _fmt(fl["time_ratio"], 3)))
    ro = res.get("ros2", {})
    if "bag_ms" in ro:
        r.append((f"ROS 2 bag, quick-start sentence ({ro['points']} points, {ro['duration_s']:.2f} s, "
                  f"{ro['mcap_kb']:.0f} kB): read folder + write bag, warm [ms]", _fmt(ro["bag_ms"], 3)))
        r.append(("  the first bag of the process (rosbags import, type store) [ms]", _fmt(ro["first_bag_ms"], 3)))
        r.append(("  JointTrajectory YAML [ms]", _fmt(ro["yaml_ms"], 3)))
    sv = res.get("serve", {})
    if "ws_first_chunk_ms" in sv:
        r.append((f"serve: first chunk over WS /stream after a new sentence's last word, words "
                  f"{1e3 * sv['ws_word_pace_s']:.0f} ms apart, warm [ms] (median / max of "
                  f"{sv['ws_first_chunk_sentences']} held-out)",
                  _med_max(sv, "ws_first_chunk")))
        r.append(("  new sentences, words sent in one burst: median / max [ms]", _med_max(sv, "ws_burst_first_chunk")))
        r.append((f"  one sentence repeated {sv['ws_repeats']} times: median / min / max [ms]",
                  f"{_fmt(sv['ws_repeat_first_chunk_ms'], 3)} / {_fmt(sv['ws_repeat_first_chunk_min_ms'], 3)} / "
                  f"{_fmt(sv['ws_repeat_first_chunk_max_ms'], 3)}"))
        ld = sv["load"]
        r.append((f"serve: {ld['requests']} POST /say, {ld['clients']} clients, preview on: p50 / p99 [s]",
                  f"{_fmt(ld['p50_s'], 3)} / {_fmt(ld['p99_s'], 3)}"))
        r.append(("  errors; throughput [requests/s]", f"{ld['errors']}; {_fmt(ld['throughput_per_s'], 3)}"))
        r.append(("  server RSS before / after [MB]", f"{_fmt(ld['rss_before_mb'])} / {_fmt(ld['rss_after_mb'])}"))
    return r


def text_table(res: dict[str, Any]) -> str:
    m = res["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), Python {m['python']}, "
             f"numpy {m['numpy']}", ""]
    w = max(len(k) for k, _ in rows(res)) if rows(res) else 10
    lines += [f"{k:<{w}}  {v}" for k, v in rows(res)]
    lines += ["", f"{'target':<58} {'goal':>10} {'measured':>12}  met"]
    for t in res["targets"]:
        lines.append(f"{t['target']:<58} {t['goal']:>10} {_fmt(t['measured']):>12}  "
                     f"{_fmt(t['met']) if t['met'] is not None else '- ' + t['note'][:60]}")
    return "\n".join(lines)


def markdown(res: dict[str, Any]) -> str:
    m = res["machine"]
    out = [f"Machine: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), {m['platform']}; "
           f"Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, toppra {m['toppra']}, "
           f"pinocchio {m['pinocchio']}, placo {m['placo']}, movement_primitives {m['movement_primitives']}.",
           "", "| target | goal | measured | met |", "| --- | --- | --- | --- |"]
    for t in res["targets"]:
        met = _fmt(t["met"]) if t["met"] is not None else f"— ({t['note']})"
        out.append(f"| {t['target']} | {t['goal']} | {_fmt(t['measured'])} | {met} |")
    out += ["", "| figure | value |", "| --- | --- |"]
    out += [f"| {k} | {v} |" for k, v in rows(res)]
    return "\n".join(out) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few repeats, no library build (smoke test)")
    ap.add_argument("--json", dest="json_path", default=None, help="write the JSON here (default: stdout)")
    ap.add_argument("--markdown", default=None, help="write the Markdown tables here")
    ap.add_argument("--skip", default="", help=f"comma-separated sections to skip ({', '.join(SECTIONS)})")
    a = ap.parse_args(argv)
    skip = [s for s in a.skip.split(",") if s]
    unknown = sorted(set(skip) - set(SECTIONS))
    if unknown:
        ap.error(f"unknown section(s) {unknown}; known: {', '.join(SECTIONS)}")
    res = run(a.quick, skip)
    doc = json.dumps(res, indent=1, default=lambda x: x.tolist() if isinstance(x, np.ndarray) else str(x))
    if a.json_path:
        Path(a.json_path).write_text(doc + "\n", encoding="utf-8")
    else:
        print(doc)
    print(text_table(res), file=sys.stderr if not a.json_path else sys.stdout)
    if a.markdown:
        Path(a.markdown).write_text(markdown(res), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
