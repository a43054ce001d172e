"""Streaming planner: gestures and speech planned while the text is still arriving.

A robot in conversation speaks before the whole answer exists (an LLM streams its
tokens). :class:`StreamingPlanner` takes the text piece by piece (any fragment, down to
one character, or whole :class:`~.script.Segment` objects), and as soon as a sentence
is complete (:func:`~.sentences.complete_prefix`) it plans that sentence, speech and
motion, and returns it as a :class:`~.chunk.Chunk` that never changes afterwards::

    planner = StreamingPlanner("g1", seed=0)
    for fragment in token_stream:
        for chunk in planner.feed(fragment):
            play(chunk)                      # chunk.audio, chunk.t / chunk.q, chunk.words
    for chunk in planner.close():            # the rest, then the planner is closed
        play(chunk)

**Commit rule** (``docs/streaming.md``). A chunk is one *commit group*: the sentences
that became complete in one :meth:`StreamingPlanner.feed` call (or the rest, at
:meth:`~StreamingPlanner.close`). The group is scripted, spoken and planned exactly as
:func:`~.plan.plan_dialogue` plans a whole dialogue, with the whole group as the
scheduler's look-ahead; its trajectory starts and ends at the rest pose with zero
velocity and acceleration, so chunks join C2 whatever comes next, and nothing in a
committed chunk depends on text that arrives later. The price: a gesture is never
compressed or delayed for a gesture of a later group, each group's arm returns to rest
before the next group speaks, and each group may have its own lead-in pause.
Streaming a whole text in one piece is therefore one group: the offline plan.

**Timeline** (:mod:`~.chunk`). Chunk ``k`` covers ``[t0, t1)`` on one global clock;
``t0`` is the previous chunk's ``t1`` (the first is 0).

Not thread-safe: one planner per conversation, fed from one thread. Planners in
several threads share the process's compose cache (:func:`shared_compose_cache`),
which locks its writes, the speech helper, which serves one group at a time, and the
look-ahead helper (``prepare_ahead``), which locks its pipe.
"""
from __future__ import annotations

import itertools
import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from .. import limits
from .._errors import InputError, WavesyncError
from ..pipeline.plan import DEFAULT_RATE_HZ, plan_dialogue
from ..pipeline.segment_gestures import load_library, prepare_gestures
from ..planning.composition.cache import ComposeCache, limits_fingerprint
from ..planning.composition.params import JointLimits
from ..planning.schedule_types import SchedulerParams
from ..robot_model.model import Robot
from ..scripting.script import Script, Segment, tokenize
from ..speech import Speech
from ..speech.synthesis import DEFAULT_RATE_WPM, synthesize_begin
from .chunk import Chunk, frozen_array, shift_gesture, shift_word
from .sentences import complete_prefix, ends_sentence

__all__ = ["StreamingPlanner", "shared_compose_cache"]

#: Words in a row at which the last segment of an incomplete sentence must keep its
#: gesture and emotion before ``prepare_ahead`` prepares it (the other segments' are
#: prepared at once). Replayed on the 118 sentences of the bench's long text
#: (docs/streaming.md): after 1 word 84 % of the final gestures are prepared ahead, and
#: 75 % as many preparations wasted; 2: 75 % / 36 %; 3: 72 % / 17 %; never: 40 % / 1 %.
LOOK_AHEAD_STEADY_WORDS = 3
#: The same when a look-ahead helper process prepares the guesses (docs/streaming.md):
#: a wasted guess then costs the helper's core, not the planner's time.
HELPER_STEADY_WORDS = 1

#: A feed that comes less than this after the previous one returned skips the
#: look-ahead [s]: its caller hands the text over back to back (a text that is already
#: there, a burst), and a guess would only take time from the commit to come. An LLM's
#: words come tens of milliseconds apart.
LOOK_AHEAD_IDLE_S = 0.002

#: The last white space of a text (the words before it are complete).
_LAST_SPACE_RE = re.compile(r"\s(?=\S*\Z)")


class StreamingPlanner:
    """Plans a dialogue sentence by sentence as its text arrives (module doc).

    Args:
        robot: a :class:`~.model.Robot`, a robot name or a profile path.
        library: a :class:`~.store.GestureLibrary`, a folder, or None for the robot's
            shipped library.
        mode: ``fluent`` (default), ``full``, ``no_siw``, ``no_dmp`` or ``no_wavefront``.
        seed: style seed; segment ``j`` of the dialogue draws the style seed it would
            draw offline, so the same text and seed give the same chunks.
        rate_hz: trajectory rate [Hz].
        scripter: text -> :class:`~.script.Script` for raw text; None is the offline
            scripter (:func:`~.scripter.script_from_text` with the library's vocabulary
            and gesture types). A scripter given here is called on complete sentences
            only (the offline one also on incomplete ones, see ``prepare_ahead``).
        alignment: ``stroke`` (default) or ``overlap``.
        voice, rate_wpm: eSpeak NG voice and speaking rate [words/min].
        scheduler: scheduler parameters (as :func:`~.plan.plan_dialogue`).
        synthesizer: script -> :class:`~.synthesis.Speech` of one commit group; None is
            eSpeak NG (:func:`~.synthesis.synthesize` with ``voice`` and ``rate_wpm``).
        min_words: look-ahead floor: complete sentences are held back until the group
            has at least this many words (:meth:`close` commits whatever is left).
            0 (default) commits every sentence as soon as it ends; a larger value
            trades latency for a scheduler that sees more of what follows.
        prepare_ahead: prepare gestures while their sentence is still arriving
            (default True): a fed segment's gesture at once, and from raw text (with
            the offline scripter), at every word it completes, the gestures it gives the
            sentence so far: every segment's but the last, and the last one's once the
            same gesture and emotion were found for it at
            :data:`LOOK_AHEAD_STEADY_WORDS` words in a row (:data:`HELPER_STEADY_WORDS`
            when a forked helper process prepares them on another core, which it does
            where the process has two CPUs and one thread: ``wavesync_motion.live.lookahead``)
            (docs/streaming.md). Gestures are cached by their exact inputs, so this
            changes when the work is done, never a chunk; a guess that the rest of
            the sentence proves wrong costs its preparation.

    Raises:
        InputError: unknown robot, library or mode.
    """

    def __init__(self, robot: str | os.PathLike | Robot = "g1", library=None, *, mode: str = "fluent",
                 seed: int = 0, rate_hz: float = DEFAULT_RATE_HZ,
                 scripter: Callable[[str], Script] | None = None, alignment: str = "stroke", voice: str = "en",
                 rate_wpm: int = DEFAULT_RATE_WPM, scheduler: SchedulerParams | None = None,
                 synthesizer: Callable[[Script], Speech] | None = None, min_words: int = 0,
                 prepare_ahead: bool = True):
        from ..planning.schedule_types import ALIGNMENTS, MODES

        if mode not in MODES:
            raise InputError("StreamingPlanner", "mode", f"expected one of {MODES}, got {mode!r}")
        if alignment not in ALIGNMENTS:
            raise InputError("StreamingPlanner", "alignment", f"expected one of {ALIGNMENTS}, got {alignment!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError("StreamingPlanner", "seed", f"expected a non-negative integer, got {seed!r}")
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not rate_hz > 0 \
                or not math.isfinite(rate_hz):
            raise InputError("StreamingPlanner", "rate_hz", f"expected a positive rate [Hz], got {rate_hz!r}")
        self.robot = robot if isinstance(robot, Robot) else Robot.load(robot)
        self.library = library if library is not None and not isinstance(library, (str, os.PathLike)) \
            else load_library(self.robot, library)
        self.mode = mode
        self.alignment = alignment
        self.seed = int(seed)
        self.rate_hz = float(rate_hz)
        self.voice = voice
        self.rate_wpm = rate_wpm
        self.scheduler = scheduler
        self._offline_scripter = scripter is None      # the only one asked about incomplete sentences
        if scripter is None:
            from ..scripting.scripter import script_from_text

            vocabulary, types = self.library.vocabulary(), self.library.types()

            def scripter(text: str) -> Script:
                return script_from_text(text, vocabulary, types)
        if isinstance(min_words, bool) or not isinstance(min_words, int) or min_words < 0:
            raise InputError("StreamingPlanner", "min_words", f"expected a non-negative integer, got {min_words!r}")
        self.min_words = min_words
        if not isinstance(prepare_ahead, bool):
            raise InputError("StreamingPlanner", "prepare_ahead", f"expected True or False, got {prepare_ahead!r}")
        self.prepare_ahead = prepare_ahead
        self._scripter: Callable[[str], Script] = scripter
        if synthesizer is None:
            kwargs = {"rate_wpm": rate_wpm} if rate_wpm != DEFAULT_RATE_WPM else {}

            def begin(script: Script) -> Callable[[], Speech]:
                return synthesize_begin(script, voice=voice, **kwargs)
        else:
            def begin(script: Script) -> Callable[[], Speech]:
                speech = synthesizer(script)
                return lambda: speech
        self._begin_speech: Callable[[Script], Callable[[], Speech]] = begin
        self._cache = shared_compose_cache(self.robot, jerk=mode == "fluent")
        self._buffer = ""                       # text received, not yet part of a complete sentence
        self._pending: list[Segment] = []       # segments received, waiting for their sentence's end
        self._samples = 0                       # trajectory samples committed
        self._segments = 0                      # segments committed
        self._chunks = 0
        self._sample_rate: int | None = None
        self._ahead_words = 0                   # words of the buffer already looked ahead at
        self._ahead_last: tuple | None = None   # the last segment's gesture (its _key) then
        self._ahead_run = 0                     # at how many words in a row it was found
        self._ahead_asked: set[tuple] = set()   # the gestures (_key) prepared for the sentence
        self._token = next(_PLANNERS)           # this planner's jobs, among all on the look-ahead helper
        self._returned_s = -math.inf            # when the last feed returned (perf_counter) [s]
        self._speech_s = 0.0                    # speech committed, pauses excluded [s]
        self._silence_s = 0.0                   # pauses committed (scheduler, composer, lead-ins) [s]
        self.closed = False

    # ---- public API

    @property
    def t_committed_s(self) -> float:
        """The latest commit time [s] (``t1`` of the last chunk; 0 before the first)."""
        return self._samples / self.rate_hz

    @property
    def buffered_text(self) -> str:
        """The text received that is not yet part of a complete sentence."""
        return self._buffer

    def feed(self, text_or_segment: str | Segment, *, prepare_ahead: bool | None = None) -> list[Chunk]:
        """Add text (any fragment) or a whole segment; return the chunks now final.

        A text fragment is appended to what was received; every sentence it completes
        is committed (one chunk for all of them). A :class:`~.script.Segment` is
        taken as scripted (after scripting any text received before it, as it is);
        it commits the segments received so far when its text ends a sentence.

        Args:
            text_or_segment: the next fragment or segment.
            prepare_ahead: this call's look-ahead. None: the planner's
                ``prepare_ahead``, except in a call that comes less than
                :data:`LOOK_AHEAD_IDLE_S` after the previous one returned (fragments
                handed over back to back: the text is already there, and a guess
                would only delay the next fragment). A caller that knows it already
                holds the next fragment passes False (the service does, for a burst).
                Chunks never depend on it.

        Raises:
            InputError: not a str or a Segment, the planner is closed, the received
                text exceeds the ``TEXT_CHARS`` limit, or the scripter rejects it.
        """
        try:
            return self._feed(text_or_segment, prepare_ahead)
        finally:
            self._returned_s = time.perf_counter()

    def _feed(self, text_or_segment: str | Segment, prepare_ahead: bool | None) -> list[Chunk]:
        """:meth:`feed`."""
        if self.closed:
            raise InputError("StreamingPlanner", "feed", "the planner is closed (close() was called)")
        if prepare_ahead is not None and not isinstance(prepare_ahead, bool):
            raise InputError("StreamingPlanner", "prepare_ahead", f"expected True or False, got {prepare_ahead!r}")
        ahead = self.prepare_ahead if prepare_ahead is None else prepare_ahead
        if prepare_ahead is None and time.perf_counter() - self._returned_s < LOOK_AHEAD_IDLE_S:
            ahead = False                       # fragments handed over back to back: the text is there
        helper = self._helper()
        if helper is not None:
            helper.collect()                    # what the look-ahead helper has finished
        if isinstance(text_or_segment, Segment):
            pending = self._pending + self._script(self._buffer) + [text_or_segment]
            self._reset_ahead()
            if not ends_sentence(text_or_segment.text) or self._held(pending):
                self._pending, self._buffer = pending, ""
                if ahead:
                    self._look_ahead(pending, range(len(pending)))      # received segments are final
                return []
            chunk = self._commit(pending, final=False)
            self._pending, self._buffer = [], ""
            return [chunk]
        if not isinstance(text_or_segment, str):
            raise InputError("StreamingPlanner", "feed",
                             f"expected a str or a Segment, got {type(text_or_segment).__name__}")
        buffer = self._buffer + text_or_segment
        limits.check_text(buffer, "StreamingPlanner", "feed")
        end = complete_prefix(buffer)
        if end == 0:
            self._buffer = buffer
            if ahead:
                self._look_ahead_text()
            return []
        pending = self._pending + self._script(buffer[:end])
        self._reset_ahead()
        if not pending or self._held(pending):     # only punctuation was completed, or too few words
            self._pending, self._buffer = pending, buffer[end:]
            if ahead:
                self._look_ahead_text()
            return []
        chunk = self._commit(pending, final=False)
        self._pending, self._buffer = [], buffer[end:]
        if ahead:
            self._look_ahead_text()
        return [chunk]

    def close(self) -> list[Chunk]:
        """Commit everything received (an unfinished sentence as it is) and close.

        Returns:
            One chunk with ``final=True``: the rest of the dialogue, or an empty chunk
            (``t0 == t1``, no samples) when every sentence was already committed.

        Raises:
            InputError: the planner is already closed.
        """
        if self.closed:
            raise InputError("StreamingPlanner", "close", "the planner is closed (close() was called)")
        pending = self._pending + self._script(self._buffer)
        chunk = self._commit(pending, final=True) if pending else self._empty_chunk()
        self._pending, self._buffer = [], ""
        self.closed = True
        return [chunk]

    # ---- internals

    def _held(self, pending: list[Segment]) -> bool:
        return sum(len(s.words) for s in pending) < self.min_words

    def _key(self, segments, j: int) -> tuple:
        """What names segment ``j``'s gesture within its group, among every planner's
        on the look-ahead helper: (planner, index, action, emotion)."""
        return self._token, j, segments[j].action, segments[j].emotion

    def _reset_ahead(self) -> None:
        """A sentence was completed: the look-ahead starts afresh on the text after it."""
        self._ahead_words, self._ahead_last, self._ahead_run = 0, None, 0
        self._ahead_asked.clear()

    def _look_ahead_text(self) -> None:
        """Prepare the gestures of the incomplete sentence received so far (the
        ``prepare_ahead`` rule), once per word it completes."""
        if not self._offline_scripter:
            return
        space = _LAST_SPACE_RE.search(self._buffer)
        cut = space.end() if space is not None else 0       # the words before the last white space
        n_words = len(tokenize(self._buffer[:cut])) if cut else 0
        if n_words <= self._ahead_words:
            return
        self._ahead_words = n_words
        try:
            guess = self._pending + self._script(self._buffer[:cut])
        except WavesyncError:
            return
        if len(guess) <= len(self._pending):
            return
        last = len(guess) - 1
        seen = self._key(guess, last)
        self._ahead_run = self._ahead_run + 1 if seen == self._ahead_last else 1
        self._ahead_last = seen
        helper = self._helper(start=True)
        steady = self._ahead_run >= (LOOK_AHEAD_STEADY_WORDS if helper is None else HELPER_STEADY_WORDS)
        # the gestures asked for before (their segment, action and emotion) are prepared;
        # in this thread one new one per word, so that a feed stays about one
        # preparation long (the helper takes them all)
        todo = [j for j in range(len(self._pending), len(guess) if steady else last)
                if guess[j].action is not None and self._key(guess, j) not in self._ahead_asked]
        for j in todo if helper is not None else todo[:1]:
            self._ahead_asked.add(self._key(guess, j))
            self._look_ahead(guess, range(j, j + 1))

    def _look_ahead(self, segments: list[Segment], which: range) -> None:
        """Prepare the gestures of ``segments[i]`` for ``i`` in ``which`` (as the group
        of ``segments`` would); a failure is left for the commit to meet."""
        if not which:
            return
        script = Script(segments=tuple(segments))
        helper = self._helper(start=True)
        if helper is not None:          # on the other core (docs/streaming.md), unless all are here
            if self._all_prepared(script, which):
                return
            keys = frozenset(self._key(segments, j) for j in which if segments[j].action is not None)
            if keys:
                helper.submit(script, self.mode, self.seed, self._segments, which, keys)
            return
        try:
            prepare_gestures(script, self.robot, self.library, mode=self.mode, seed=self.seed,
                             first_segment=self._segments, segments=which)
        except WavesyncError:
            pass

    def _all_prepared(self, script: Script, which: range) -> bool:
        """Whether the gestures of ``script.segments[i]``, ``i`` in ``which``, are cached."""
        from ..gestures.preparation import is_prepared
        from ..pipeline.segment_gestures import gesture_jobs

        try:
            jobs = gesture_jobs(script, self.robot, self.library, mode=self.mode, seed=self.seed,
                                first_segment=self._segments, segments=which)
        except WavesyncError:
            return False
        return all(is_prepared(clip, style, self.robot, seed=style_seed, raw=raw, retime=retime)
                   for clip, style, style_seed, raw, retime in jobs)

    def _self_distance(self, q: np.ndarray) -> float:
        """The audit's smallest self-distance [m] of ``q``, half of it in the look-ahead
        helper when it is idle (the same number: :meth:`~.lookahead.LookAheadHelper.self_distance`)."""
        from ..checks.self_collision import min_self_distance

        helper = self._helper()
        found = helper.self_distance(q) if helper is not None else None
        return min_self_distance(self.robot, q) if found is None else found

    def _helper(self, *, start: bool = False):
        """The process's look-ahead helper for this robot and library (started when
        ``start``), or None: the look-ahead then runs in this thread."""
        if not self.prepare_ahead and not start:
            return None
        from . import lookahead as _lookahead

        return _lookahead.helper(self.robot, self.library, start=start)

    def _prepare_group(self, script: Script) -> None:
        """The group's gestures, before it is planned (the speech is being
        synthesized): the helper's jobs for other gestures are cancelled; those it is
        preparing for the group are waited for while this thread prepares the rest."""
        helper = self._helper()
        if helper is not None:
            group = script.segments
            keys = {self._key(group, j) for j, seg in enumerate(group) if seg.action}
            if helper.before_commit(keys):
                coming = helper.coming()
                mine = [j for j, seg in enumerate(group) if seg.action and self._key(group, j) not in coming]
                try:
                    if mine:
                        prepare_gestures(script, self.robot, self.library, mode=self.mode, seed=self.seed,
                                         first_segment=self._segments, segments=mine)
                finally:
                    helper.wait()
        prepare_gestures(script, self.robot, self.library, mode=self.mode, seed=self.seed,
                         first_segment=self._segments)

    def _params(self, speech: Speech) -> SchedulerParams | None:
        """The scheduler parameters of the next group: ``fluent``'s silence budget is a
        share of the dialogue's speech so far, so a group may spend what the earlier
        groups left unused (the first group's budget is the offline one)."""
        if self.mode != "fluent" or self._speech_s == 0.0:
            return self.scheduler
        params = self.scheduler or SchedulerParams()
        words = speech.timings.words
        own = float(words[-1].end_s - words[0].start_s) if words else 0.0
        if own <= 0.0:
            return self.scheduler
        allowed = params.max_silence_fraction * (self._speech_s + own) - self._silence_s
        return replace(params, max_silence_fraction=max(params.max_silence_fraction, allowed / own))

    def _script(self, text: str) -> list[Segment]:
        """The segments of ``text`` (none when it has no words)."""
        if not text.strip() or not tokenize(text):
            return []
        script = self._scripter(text)
        if not isinstance(script, Script):
            raise InputError("StreamingPlanner", "scripter",
                             f"the scripter must return a Script, got {type(script).__name__}")
        return list(script.segments)

    def _rate_of_audio(self) -> int:
        if self._sample_rate is None:
            from ..speech._espeak import sample_rate

            self._sample_rate = int(sample_rate())
        return self._sample_rate

    def _empty_chunk(self) -> Chunk:
        n = len(self.robot.joint_names)
        t0 = self.t_committed_s
        empty = np.zeros((0, n))
        chunk = Chunk(self._chunks, t0, t0, frozen_array(np.zeros(0, np.int16)), self._rate_of_audio(), (),
                      frozen_array(np.zeros(0)), frozen_array(empty), frozen_array(empty), frozen_array(empty),
                      tuple(self.robot.joint_names), (), True, rate_hz=self.rate_hz, speech_end_s=t0)
        self._chunks += 1
        return chunk

    def _commit(self, segments: list[Segment], *, final: bool) -> Chunk:
        """Speak and plan ``segments`` as one group; the chunk (state advanced only on success)."""
        script = Script(segments=tuple(segments))
        finish = self._begin_speech(script)
        try:     # while the helper speaks: the gestures, which depend on the script alone
            self._prepare_group(script)
        except WavesyncError:
            pass                 # plan_dialogue meets it again and raises it
        finally:
            speech = finish()
        try:
            res = plan_dialogue(script, speech.timings, self.robot, self.library, mode=self.mode,
                                alignment=self.alignment, seed=self.seed, rate_hz=self.rate_hz,
                                audio=speech.audio, sample_rate=speech.sample_rate, scheduler=self._params(speech),
                                first_segment=self._segments, compose_cache=self._cache,
                                self_distance=self._self_distance)
        finally:
            helper = self._helper()
            if helper is not None:
                helper.after_commit()        # a look-ahead helper paused for the commit
        sr = int(res.sample_rate or speech.sample_rate)
        tr = res.trajectory
        audio = np.asarray(res.audio if res.audio is not None else speech.audio, dtype=np.int16)
        rate = self.rate_hz
        k0 = self._samples
        t0 = k0 / rate
        a0 = round(t0 * sr)
        n = max(len(tr.t), math.ceil(len(audio) * rate / sr))
        while round((k0 + n) * sr / rate) - a0 < len(audio):    # float rounding: never cut the speech
            n += 1
        t1 = (k0 + n) / rate
        q = np.asarray(tr.q, dtype=float)
        pad = n - q.shape[0]
        zeros = np.zeros((pad, q.shape[1]))
        qd = np.asarray(tr.qd, dtype=float) if tr.qd is not None else np.gradient(q, 1.0 / rate, axis=0)
        qdd = np.asarray(tr.qdd, dtype=float) if tr.qdd is not None else np.gradient(qd, 1.0 / rate, axis=0)
        q = np.vstack([q, np.repeat(q[-1:], pad, axis=0)])   # held at the rest pose it ends in
        qd = np.vstack([qd, zeros])
        qdd = np.vstack([qdd, zeros])
        n_audio = round(t1 * sr) - a0
        audio = np.concatenate([audio, np.zeros(n_audio - len(audio), np.int16)])
        words = tuple(shift_word(w, t0) for w in res.timings.words)
        doc = res.schedule_json()
        gestures = tuple(shift_gesture(g, t0, self._segments) for g in doc["gestures"])
        dropped = tuple({**d, "segment": int(d["segment"]) + self._segments}
                        for d in doc.get("dropped", []))
        chunk = Chunk(
            index=self._chunks, t0=t0, t1=t1, audio=frozen_array(audio), sample_rate=sr, words=words,
            t=frozen_array((k0 + np.arange(n)) / rate), q=frozen_array(q), qd=frozen_array(qd), qdd=frozen_array(qdd),
            joint_names=tuple(tr.joint_names), gestures=gestures, final=final,
            text=" ".join(s.text for s in segments), segments=tuple(segments), dropped=dropped, rate_hz=rate,
            audit_ok=bool(res.audit.ok), speech_end_s=t0 + len(res.audio if res.audio is not None else []) / sr,
            silence_s=float(res.plan.total_delay_s))
        self._samples += n
        self._segments += len(segments)
        self._chunks += 1
        self._sample_rate = sr
        words_in = speech.timings.words
        self._speech_s += float(words_in[-1].end_s - words_in[0].start_s) if words_in else 0.0
        self._silence_s += float(res.plan.total_delay_s)
        return chunk


_COMPOSE_CACHES: dict[bytes, ComposeCache] = {}
_PLANNERS = itertools.count()


def shared_compose_cache(robot: Robot, *, jerk: bool) -> ComposeCache:
    """The process's :class:`~.cache.ComposeCache` for ``robot``'s limits (with its jerk
    limits when ``jerk``: the ``fluent`` mode), shared by every planner's groups.

    Its answers are keyed by their exact inputs (see the class), so a chunk is the same
    whether or not other groups or planners were planned before it in the process; a
    group whose gestures, times and states recur (a greeting that opens every
    conversation) is answered without composing again.
    """
    limits = JointLimits.from_robot(robot, jerk=jerk)
    key = limits_fingerprint(limits) + robot.profile_hash.encode()
    if key not in _COMPOSE_CACHES:
        _COMPOSE_CACHES[key] = ComposeCache()
    return _COMPOSE_CACHES[key]
