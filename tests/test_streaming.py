"""The streaming planner: its contract, seams, immutability, and equality with the offline plan."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import InputError
from wavesync_motion.checks.limit_checks import check_limits
from wavesync_motion.live.chunk import Chunk
from wavesync_motion.live.sentences import complete_prefix
from wavesync_motion.live.streaming import StreamingPlanner
from wavesync_motion.pipeline.plan import plan_dialogue
from wavesync_motion.pipeline.segment_gestures import load_library
from wavesync_motion.scripting.script import Script, Segment
from wavesync_motion.scripting.scripter import script_from_text
from wavesync_motion.speech import synthesize

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
#: numerics; and one worker runs this module, so its module-scoped fixtures are built once (--dist loadgroup)
pytestmark = [pytest.mark.numerics, pytest.mark.xdist_group("streaming")]

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
THREE = ("Hello everyone, welcome to our research space. This issue may seem small, but it has significant "
         "consequences. Stop right there!")


@pytest.fixture(scope="module")
def g1_library(g1):
    return load_library(g1)


def _stream(planner: StreamingPlanner, pieces) -> list[Chunk]:
    chunks: list[Chunk] = []
    for p in pieces:
        chunks += planner.feed(p)
    return chunks + planner.close()


def _stream_ahead(planner: StreamingPlanner, pieces) -> list[Chunk]:
    """:func:`_stream` with the look-ahead asked for in every feed (fed back to back, a
    feed would skip it: ``LOOK_AHEAD_IDLE_S``)."""
    chunks: list[Chunk] = []
    for p in pieces:
        chunks += planner.feed(p, prepare_ahead=True)
    return chunks + planner.close()


@pytest.fixture(scope="module")
def word_by_word(g1, g1_library):
    """THREE fed word by word, with a copy of every chunk taken when it was returned."""
    planner = StreamingPlanner(g1, g1_library, seed=0)
    chunks, copies, fed_after = [], [], []
    words = THREE.split(" ")
    for k, w in enumerate(words):
        new = planner.feed(w + (" " if k + 1 < len(words) else ""))
        chunks += new
        copies += [copy.deepcopy(c) for c in new]
        fed_after += [k] * len(new)
    new = planner.close()
    chunks += new
    copies += [copy.deepcopy(c) for c in new]
    return planner, chunks, copies, fed_after


def test_complete_prefix_rules():
    assert complete_prefix("Hello there") == 0
    assert complete_prefix("Hello there. And") == len("Hello there.")
    assert complete_prefix("Stop!") == 5 and complete_prefix('He said "stop." Then') == len('He said "stop."')
    assert complete_prefix("It is 3.") == 0            # "3.5" may follow
    assert complete_prefix("Wait..") == 0              # an ellipsis being typed
    assert complete_prefix("Wait...") == 7 and complete_prefix("Wait\u2026") == 5
    assert complete_prefix("One. Two? Three") == len("One. Two?")


def test_contract_fields_and_json(word_by_word, g1):
    _, chunks, _, _ = word_by_word
    assert [c.index for c in chunks] == list(range(len(chunks)))
    assert [c.final for c in chunks] == [False] * (len(chunks) - 1) + [True]
    for c in chunks:
        n = len(c.t)
        assert c.q.shape == c.qd.shape == c.qdd.shape == (n, len(g1.joint_names))
        assert c.joint_names == tuple(g1.joint_names)
        assert c.audio.dtype == np.int16 and c.audio.ndim == 1 and c.sample_rate > 0
        assert len(c.audio) == round(c.t1 * c.sample_rate) - round(c.t0 * c.sample_rate)
        assert not c.q.flags.writeable and not c.audio.flags.writeable
        for w in c.words:
            assert c.t0 <= w.start_s <= w.end_s <= c.speech_end_s + 1e-9 <= c.t1 + 1e-9
        for g in c.gestures:
            assert {"label", "segment", "start_s", "stroke_s", "end_s"} <= set(g)
            assert c.t0 - 1e-9 <= g["played_s"][0] <= g["played_s"][1] <= c.t1 + 1e-9
        doc = json.loads(json.dumps(c.to_json()))
        assert doc["t0"] == c.t0 and doc["t1"] == c.t1 and len(doc["q"]) == n and "audio" not in doc
    # one chunk per sentence (each completes in its own feed), plus the empty final one
    assert [c.text for c in chunks[:3]] == ["Hello everyone, welcome to our research space.",
                                            "This issue may seem small, but it has significant consequences.",
                                            "Stop right there!"]
    assert chunks[-1].duration_s == 0.0 and len(chunks[-1].t) == 0


def test_global_times_contiguous(word_by_word):
    _, chunks, _, _ = word_by_word
    assert chunks[0].t0 == 0.0
    for a, b in zip(chunks, chunks[1:]):
        assert b.t0 == a.t1
    t = np.concatenate([c.t for c in chunks])
    rate = chunks[0].rate_hz
    np.testing.assert_allclose(np.diff(t), 1.0 / rate, rtol=0, atol=1e-9)
    audio = np.concatenate([c.audio for c in chunks])
    assert len(audio) == round(chunks[-1].t1 * chunks[0].sample_rate)
    # word times increase across chunks; segments count over the whole dialogue
    starts = [w.start_s for c in chunks for w in c.words]
    assert starts == sorted(starts)
    segs = [g["segment"] for c in chunks for g in c.gestures]
    assert segs == sorted(segs) and max(segs) >= 3


def test_c2_at_seams_and_limits(word_by_word, g1):
    _, chunks, _, _ = word_by_word
    t = np.concatenate([c.t for c in chunks])
    q = np.concatenate([c.q for c in chunks])
    qd = np.concatenate([c.qd for c in chunks])
    qdd = np.concatenate([c.qdd for c in chunks])
    dt = 1.0 / chunks[0].rate_hz
    seams = np.cumsum([len(c.t) for c in chunks if len(c.t)])[:-1]
    assert len(seams) >= 2
    for k in seams:     # the seam: both sides at rest, nothing jumps
        for arr, lim in ((q, g1.velocity_limit), (qd, g1.acceleration_limit)):
            assert np.all(np.abs(arr[k] - arr[k - 1]) <= lim * dt + 1e-9)
        assert np.all(np.abs(qdd[k] - qdd[k - 1]) <= g1.jerk_limit * dt + 1e-9)
        np.testing.assert_array_equal(qd[k - 1], 0.0)
        np.testing.assert_array_equal(qd[k], 0.0)
    # the whole concatenated plan within the position, velocity, acceleration and jerk limits
    rep = check_limits(t, q, g1.lower, g1.upper, g1.velocity_limit, g1.acceleration_limit, jerk=g1.jerk_limit)
    assert rep.ok, rep


def test_committed_chunks_never_change(word_by_word):
    _, chunks, copies, fed_after = word_by_word
    assert fed_after[0] == THREE.split(" ").index("space.")     # committed as soon as its sentence ended
    for c, snap in zip(chunks, copies):
        for name in ("t", "q", "qd", "qdd", "audio"):
            np.testing.assert_array_equal(getattr(c, name), getattr(snap, name))
        assert (c.t0, c.t1, c.words, c.gestures, c.final) == (snap.t0, snap.t1, snap.words, snap.gestures, snap.final)


def test_one_piece_equals_the_offline_plan(g1, g1_library):
    """S1's text: default synthesis on both sides."""
    text = " ".join(s.text for s in Script.from_json(SCENARIOS / "s1_greeting.json").segments)
    planner = StreamingPlanner(g1, g1_library, seed=3)
    chunks = planner.feed(text) + planner.close()
    script = script_from_text(text, g1_library.vocabulary(), g1_library.types())
    sp = synthesize(script)
    off = plan_dialogue(script, sp.timings, g1, g1_library, seed=3, audio=sp.audio, sample_rate=sp.sample_rate)
    _assert_offline(chunks, off)


def test_one_piece_of_three_sentences_equals_the_offline_plan(g1, g1_library):
    """Three sentences in one feed are one group: the offline plan, each side with its own synthesis
    (eSpeak NG speaks every text from the same fresh state)."""
    script = script_from_text(THREE, g1_library.vocabulary(), g1_library.types())
    planner = StreamingPlanner(g1, g1_library, seed=0)
    chunks = planner.feed(THREE) + planner.close()
    sp = synthesize(script)
    off = plan_dialogue(script, sp.timings, g1, g1_library, seed=0, audio=sp.audio, sample_rate=sp.sample_rate)
    _assert_offline(chunks, off)


def _assert_offline(chunks, off):
    assert len(chunks) == 2 and chunks[1].final and len(chunks[1].t) == 0
    c = chunks[0]
    tr = off.trajectory
    n = len(tr.t)
    np.testing.assert_array_equal(c.t[:n], tr.t)
    np.testing.assert_array_equal(c.q[:n], tr.q)
    np.testing.assert_array_equal(c.qd[:n], tr.qd)
    np.testing.assert_array_equal(c.qdd[:n], tr.qdd)
    np.testing.assert_array_equal(c.audio[:len(off.audio)], off.audio)
    assert c.words == tuple(off.timings.words)
    # past the offline plan: the rest pose held and silence, to the next trajectory sample
    np.testing.assert_array_equal(c.q[n:], np.repeat(tr.q[-1:], len(c.q) - n, axis=0))
    assert not np.any(c.audio[len(off.audio):]) and len(c.t) - n <= 1 + len(off.audio) * c.rate_hz / c.sample_rate
    doc = off.schedule_json()["gestures"]
    assert [g["label"] for g in c.gestures] == [g["label"] for g in doc]
    assert [g["stroke_s"] for g in c.gestures] == [g["peak_s"] for g in doc]


def test_word_by_word_s2_text(g1, g1_library):
    text = " ".join(s.text for s in Script.from_json(SCENARIOS / "s2_casual.json").segments)
    planner = StreamingPlanner(g1, g1_library)
    pieces = [w + " " for w in text.split(" ")]
    out = [planner.feed(p) for p in pieces]
    assert all(not o for o in out[:-1]) and len(out[-1]) == 1      # one sentence: committed at its full stop
    chunks = out[-1] + planner.close()
    assert tuple(w.text for w in chunks[0].words) == Script.from_json(SCENARIOS / "s2_casual.json").words
    assert chunks[0].audit_ok and chunks[0].gestures and chunks[1].final


def test_char_by_char_and_segments(g1, g1_library):
    """Single characters, and segments fed as objects (a segment ending a sentence commits)."""
    planner = StreamingPlanner(g1, g1_library)
    chunks = _stream(planner, list("Stop! Wait"))
    assert [c.text for c in chunks] == ["Stop!", "Wait"] and chunks[-1].final
    script = Script.from_json(SCENARIOS / "s5_thinking.json")
    planner = StreamingPlanner(g1, g1_library)
    got = [planner.feed(seg) for seg in script.segments]
    assert [len(g) for g in got] == [1, 1]          # "Wait a moment..." and "Let's see what we can do."
    assert got[1][0].t0 == got[0][0].t1 and [s.text for s in got[1][0].segments] == ["Let's see what we can do."]
    assert all(g["segment"] == 0 for g in got[0][0].gestures + got[0][0].dropped)
    # held back until 8 words: one group, the offline plan of the scene
    planner = StreamingPlanner(g1, g1_library, min_words=8)
    assert planner.feed(script.segments[0]) == []
    (one,) = planner.feed(script.segments[1])
    sp = synthesize(script)
    off = plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate)
    np.testing.assert_array_equal(one.q[:len(off.trajectory.q)], off.trajectory.q)


def test_feed_after_close_raises(g1, g1_library):
    planner = StreamingPlanner(g1, g1_library)
    planner.feed("Hello")
    assert planner.close()[0].final
    with pytest.raises(InputError, match="closed"):
        planner.feed("more")
    with pytest.raises(InputError, match="closed"):
        planner.close()


@pytest.mark.parametrize("bad", [3, None, b"bytes", ["Hello."], {"text": "Hello."}])
def test_bad_input(bad, g1, g1_library):
    planner = StreamingPlanner(g1, g1_library)
    with pytest.raises(InputError, match="expected a str or a Segment"):
        planner.feed(bad)
    assert planner.feed("Fine.")            # the planner is still usable


def test_bad_arguments(g1, g1_library):
    with pytest.raises(InputError, match="mode"):
        StreamingPlanner(g1, g1_library, mode="fast")
    with pytest.raises(InputError, match="seed"):
        StreamingPlanner(g1, g1_library, seed=-1)
    with pytest.raises(InputError, match="rate_hz"):
        StreamingPlanner(g1, g1_library, rate_hz=0)


def test_punctuation_only_and_empty_close(g1, g1_library):
    planner = StreamingPlanner(g1, g1_library)
    assert planner.feed("... ") == [] and planner.feed("") == []
    (last,) = planner.close()
    assert last.final and last.t0 == last.t1 == 0.0 and last.q.shape == (0, len(g1.joint_names))


def test_segment_after_unfinished_text(g1, g1_library):
    planner = StreamingPlanner(g1, g1_library)
    assert planner.feed("Hello everyone") == []
    seg = Segment(text="stop!", words=("stop",), weights=(1.0,), emphasis=(0, 0), action="stop")
    (chunk,) = planner.feed(seg)
    assert [w.text for w in chunk.words] == ["Hello", "everyone", "stop"] and chunk.segments[-1] == seg


#: A feed for the history tests: two sentences, word by word.
HISTORY_FEED = [w + " " for w in "Hello everyone, welcome to our research space. Stop right there!".split(" ")]


def _digest(chunks) -> str:
    import hashlib

    h = hashlib.sha256()
    for c in chunks:
        h.update(json.dumps(c.to_json(), sort_keys=True).encode())
        h.update(np.ascontiguousarray(c.audio).tobytes())
    return h.hexdigest()


def test_chunks_do_not_depend_on_what_the_process_planned_before(g1, g1_library):
    """The composer's cache is shared by every planner of the process and keyed by exact
    inputs: the same feed gives the same chunks in a fresh process, with an empty cache,
    and after other planners (and the same feed) filled it."""
    import subprocess
    import sys

    from wavesync_motion.live import streaming

    code = ("import json, sys; sys.path.insert(0, 'tests'); import test_streaming as t; "
            "from wavesync_motion.live.streaming import StreamingPlanner; "
            "print(t._digest(t._stream(StreamingPlanner('g1', seed=2), t.HISTORY_FEED)))")
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           cwd=Path(__file__).resolve().parent.parent).stdout.split()[-1]
    streaming._COMPOSE_CACHES.clear()
    empty = _digest(_stream(StreamingPlanner(g1, g1_library, seed=2), HISTORY_FEED))
    cache = streaming.shared_compose_cache(g1, jerk=True)
    assert cache.states and cache.clearances and cache.distances
    _stream(StreamingPlanner(g1, g1_library, seed=0), [THREE])          # other text, other styles
    _stream(StreamingPlanner(g1, g1_library, seed=2), ["Stop right there! ", "Hello everyone."])
    sizes = {k: len(getattr(cache, k)) for k in ("states", "blends", "moves", "distances")}
    again = _digest(_stream(StreamingPlanner(g1, g1_library, seed=2), HISTORY_FEED))
    assert {k: len(getattr(cache, k)) for k in sizes} == sizes           # answered from the cache alone
    assert fresh == empty == again


def test_own_synthesizer_gives_the_default_chunks(g1, g1_library):
    """The default speech is begun before the gestures are prepared and finished after; a
    synthesizer of one's own is called as it is. Both give the same chunks."""
    own = _stream(StreamingPlanner(g1, g1_library, seed=4, synthesizer=lambda script: synthesize(script)),
                  HISTORY_FEED)
    default = _stream(StreamingPlanner(g1, g1_library, seed=4), HISTORY_FEED)
    assert _digest(own) == _digest(default)


def _is_prepared(robot, library, segment: Segment, index: int, seed: int) -> bool:
    """Whether the fluent gesture of ``segment``, segment ``index`` of its dialogue, is
    in its clip's cache of prepared gestures."""
    from wavesync_motion.gestures.preparation import is_prepared
    from wavesync_motion.pipeline.segment_gestures import _segment_seed

    found = library.find(segment.action)
    clip = found[0] if isinstance(found, tuple) else found
    return is_prepared(clip, segment.emotion, robot, seed=_segment_seed(seed, index), retime=True)


def _wait_for_helper(robot, library) -> None:
    """Let the look-ahead helper (if the process has one) finish and hand over its jobs."""
    from wavesync_motion.live import lookahead as _lookahead

    helper = _lookahead.helper(robot, library, start=False)
    if helper is not None:
        helper.wait()
        helper.collect()


def test_gestures_are_prepared_while_their_sentence_arrives(g1, g1_library):
    """Before the sentence ends, the gestures of its first segments are prepared (the
    last one once it held for two words); with ``prepare_ahead=False`` none is."""
    text = "Hello everyone, welcome to our research space and the big screen."
    final = [(j, s) for j, s in enumerate(script_from_text(text, g1_library.vocabulary(), g1_library.types())
                                           .segments) if s.action]
    assert len(final) >= 3
    head = text.split(" ")[:-1]              # every word but "screen."
    off = StreamingPlanner(g1, g1_library, seed=901, prepare_ahead=False)
    for w in head:
        assert off.feed(w + " ") == []
    assert not any(_is_prepared(g1, g1_library, s, j, 901) for j, s in final)
    per_call = StreamingPlanner(g1, g1_library, seed=905)          # on, but not for these calls
    for w in head:
        assert per_call.feed(w + " ", prepare_ahead=False) == []
    assert not any(_is_prepared(g1, g1_library, s, j, 905) for j, s in final)
    with pytest.raises(InputError, match="prepare_ahead"):
        per_call.feed("screen.", prepare_ahead=1)
    on = StreamingPlanner(g1, g1_library, seed=902)
    for w in head:
        assert on.feed(w + " ", prepare_ahead=True) == []
    _wait_for_helper(g1, g1_library)
    early = [j for j, s in final if j < final[-1][0]]
    assert early and all(_is_prepared(g1, g1_library, s, j, 902) for j, s in final if j in early)
    # the chunks are the same either way: word by word and prepared ahead, or in one piece
    a = _stream_ahead(StreamingPlanner(g1, g1_library, seed=903), [w + " " for w in text.split(" ")])
    b = _stream(StreamingPlanner(g1, g1_library, seed=903, prepare_ahead=False), [text])
    assert _digest(a) == _digest(b)


def test_back_to_back_feeds_skip_the_look_ahead(g1, g1_library):
    """Fragments handed over back to back (the text is already there) are not looked
    ahead at; with the caller idle between them (an LLM's pace) they are."""
    import time

    from wavesync_motion.live import streaming

    text = "Hello everyone, welcome to our research space and the big screen."
    first = next((j, s) for j, s in enumerate(script_from_text(text, g1_library.vocabulary(),
                                                                 g1_library.types()).segments) if s.action)
    head = text.split(" ")[:-1]
    burst = StreamingPlanner(g1, g1_library, seed=906)
    burst.feed("")                                   # then every word at once: within LOOK_AHEAD_IDLE_S
    for w in head:
        burst.feed(w + " ")
    _wait_for_helper(g1, g1_library)
    assert not _is_prepared(g1, g1_library, first[1], first[0], 906)
    paced = StreamingPlanner(g1, g1_library, seed=907)
    for w in head:
        time.sleep(2 * streaming.LOOK_AHEAD_IDLE_S)
        paced.feed(w + " ")
    _wait_for_helper(g1, g1_library)
    assert _is_prepared(g1, g1_library, first[1], first[0], 907)


def test_received_segments_are_prepared_at_once(g1, g1_library):
    script = Script.from_json(SCENARIOS / "s2_casual.json")
    planner = StreamingPlanner(g1, g1_library, seed=904)
    first = script.segments[0]
    assert first.action and not first.text.rstrip().endswith((".", "!", "?"))
    assert planner.feed(first) == []
    _wait_for_helper(g1, g1_library)
    assert _is_prepared(g1, g1_library, first, 0, 904)


def test_own_scripter_sees_complete_sentences_only(g1, g1_library):
    seen: list[str] = []

    def scripter(text: str) -> Script:
        seen.append(text)
        return script_from_text(text, g1_library.vocabulary(), g1_library.types())

    _stream(StreamingPlanner(g1, g1_library, scripter=scripter), HISTORY_FEED)
    assert seen and all(complete_prefix(t) == len(t.rstrip()) for t in seen)
    with pytest.raises(InputError, match="prepare_ahead"):
        StreamingPlanner(g1, g1_library, prepare_ahead="yes")


_HELPER_RUN = ("import json, sys; sys.path.insert(0, 'tests'); import test_streaming as t; "
               "from wavesync_motion.live import lookahead as _lookahead; from wavesync_motion.live.streaming import StreamingPlanner; "
               "from wavesync_motion.gestures.store import GestureLibrary; from wavesync_motion.robot_model.model import Robot; "
               "robot = Robot.load('g1'); library = GestureLibrary.default('g1'); "
               "_lookahead.helper(robot, library, wait_s=60.0); "
               "digest = t._digest(t._stream_ahead(StreamingPlanner(robot, library, seed=6), t.HISTORY_FEED)); "
               "h = _lookahead.helper(robot, library, start=False); "
               "print(json.dumps({'digest': digest, 'helper': h is not None}))")


def test_look_ahead_helper_gives_the_same_chunks():
    """With the look-ahead helper process (two CPUs) and without it (WAVESYNC_WORKERS=1,
    the look-ahead in the planner's thread), the chunks are the same bytes."""
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    runs = {}
    for workers in ("2", "1"):
        env = {**os.environ, "WAVESYNC_WORKERS": workers}
        out = subprocess.run([sys.executable, "-c", _HELPER_RUN], capture_output=True, text=True, check=True,
                             cwd=root, env=env).stdout.strip().splitlines()[-1]
        runs[workers] = json.loads(out)
    assert runs["2"]["helper"] and not runs["1"]["helper"]
    assert runs["2"]["digest"] == runs["1"]["digest"]


def _helper_off_thread_check() -> None:
    """The body of the next test, run in a fresh process (one thread: a helper is forked)."""
    import os
    import signal

    from wavesync_motion.gestures import preparation as gesture
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.live import lookahead as _lookahead
    from wavesync_motion.robot_model.model import Robot

    g1, g1_library = Robot.load("g1"), GestureLibrary.default("g1")
    helper = _lookahead.helper(g1, g1_library, wait_s=60.0)
    assert helper is not None and helper.alive and helper.ready
    calls = []
    original = gesture._prepare_retimed
    gesture._prepare_retimed = lambda *a, **k: calls.append(1) or original(*a, **k)
    text = "Hello everyone, welcome to our research space and the big screen."
    head = text.split(" ")[:-1]
    planner = StreamingPlanner(g1, g1_library, seed=911)
    for w in head:
        assert planner.feed(w + " ", prepare_ahead=True) == []
    _wait_for_helper(g1, g1_library)
    final = [(j, s) for j, s in enumerate(script_from_text(text, g1_library.vocabulary(), g1_library.types())
                                           .segments) if s.action]
    assert not calls, "the planner's process prepared a guess itself"
    assert all(_is_prepared(g1, g1_library, s, j, 911) for j, s in final[:-1])
    # the helper dies mid-sentence: the planner goes on alone, the chunks unchanged
    gesture._prepare_retimed = original
    pieces = [w + " " for w in THREE.split(" ")]
    killed = StreamingPlanner(g1, g1_library, seed=912)
    chunks = []
    for k, w in enumerate(pieces):
        if k == 3:
            os.kill(helper.pid, signal.SIGKILL)
        chunks += killed.feed(w, prepare_ahead=True)
    chunks += killed.close()
    assert not helper.alive
    alone = _stream(StreamingPlanner(g1, g1_library, seed=912, prepare_ahead=False), pieces)
    assert len(chunks) == 4 and _digest(chunks) == _digest(alone)
    # a fresh helper splits an audit's self-distance with the planner: the same number
    from wavesync_motion.checks.self_collision import min_self_distance

    _lookahead._HELPERS.clear()
    helper = _lookahead.helper(g1, g1_library, wait_s=60.0)
    assert helper is not None
    for c in chunks:
        if len(c.q) >= 2 * _lookahead.SPLIT_MIN_FRAMES:
            assert helper.self_distance(c.q) == min_self_distance(g1, c.q)
    print("ok")


def test_look_ahead_helper_prepares_off_the_planner_thread():
    """The guesses are prepared in the helper: the planner's process never runs a
    preparation for them, and finds them in its clips' caches. A helper that dies is
    replaced by the planner's own thread, with the same chunks. (In a fresh process:
    this one may run other tests' threads, beside which no helper is forked.)"""
    import os
    import subprocess
    import sys

    code = "import sys; sys.path.insert(0, 'tests'); import test_streaming as t; t._helper_off_thread_check()"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent.parent, env={**os.environ, "WAVESYNC_WORKERS": "2"})
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr[-3000:]


def test_service_chunk_json_is_to_json(word_by_word):
    """The service writes a chunk's JSON with orjson from the arrays themselves: the same
    document, float for float, as the json module writes from ``Chunk.to_json()``, in
    the same key order; a non-finite trajectory is refused, as json refuses it."""
    from dataclasses import replace

    from wavesync_motion.live.wire import chunk_json, dumps

    _, chunks, _, _ = word_by_word
    extra = {"type": "chunk", "audio_bytes": 2, "audio_format": "s16le"}
    for c in chunks:
        fast, slow = json.loads(chunk_json(c, extra)), json.loads(dumps({**c.to_json(), **extra}))
        assert fast == slow and list(fast) == list(slow)
    bad = replace(chunks[0], q=np.where(np.arange(chunks[0].q.size).reshape(chunks[0].q.shape) == 5, np.nan,
                                        chunks[0].q))
    with pytest.raises(ValueError):
        chunk_json(bad, extra)
