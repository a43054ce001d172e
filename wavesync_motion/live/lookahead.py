"""A forked helper process that prepares gestures ahead, on another core.

The streaming planner prepares the gestures of a sentence while its words are still
arriving (``prepare_ahead``). Done in the planner's own thread, a preparation
(~25-40 ms: the style's clearance, TOPP-RA) holds up the next word, and the word that
completes the sentence may wait for a guess. :class:`LookAheadHelper` runs them in a
process forked from the planner's: it inherits the robot, the library and the code,
receives only the job (a script and a few integers) and sends back the prepared
gestures, which the planner puts in its clips' caches. The planner's thread only
sends and collects.

**At a commit** the planner needs the group's gestures. The helper's queued jobs for
gestures the group does not have are cancelled. If the job it is running is one the
group needs, the planner prepares the others itself meanwhile, then waits for it.
If it is a guess the group does not need, the helper is paused (``SIGSTOP``) for the
commit, so that it takes no CPU from the speech synthesis and the plan, and resumed
after; the planner prepares what is missing itself.

**Results.** A prepared gesture is a pure function of its inputs, and the helper runs
the same code on the same inherited state, so what it sends back is what the planner
would compute, bit for bit (as :func:`~._parallel.fork_map`'s workers); objects the
planner already holds (the clips' DMPs and keyframes) come back as the planner's own
objects. A job that raises sends nothing back (the commit meets the error again). The
helper's log records are dropped: a guess's messages are noise.

**When there is one.** Only a process with two usable CPUs or more
(:func:`~._parallel.workers`, so ``WAVESYNC_WORKERS=1`` turns it off) and a single
thread forks a helper (a fork beside other threads can copy a lock one of them holds
and hang on it); otherwise the look-ahead runs in the planner's thread. One helper per
robot and library objects, shared by the process's planners, started on first use
(or by :func:`start`, which a service calls before it starts its threads), stopped
at exit or when its pipe closes.
"""
from __future__ import annotations

import atexit
import collections
import functools
import io
import logging
import multiprocessing
import os
import pickle
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from .._parallel import _Pickler, _Unpickler, workers

logger = logging.getLogger(__name__)

#: How long a commit waits for the helper's answers before it stops the helper [s]
#: (a job takes ~30 ms; a helper that takes this long is stuck).
WAIT_TIMEOUT_S = 30.0

#: The job numbers of the helper's "warm, ready" message and of a distance's answer.
_READY, _DISTANCE = -1, -2

#: A self-distance asked of the helper and not yet answered.
_PENDING = object()

#: Samples below which a trajectory's self-distance is not split with the helper
#: (each half at least this many; a round trip costs ~0.2 ms).
SPLIT_MIN_FRAMES = 50

#: The helpers of the process, by (robot, library) identity (None: none can run).
_HELPERS: dict[tuple[int, int], LookAheadHelper | None] = {}
_LOCK = threading.Lock()


def _locked(method):
    """``method`` under the helper's lock (planners in several threads share a helper)."""
    @functools.wraps(method)
    def locked(self, *args, **kwargs):
        with self.lock:
            return method(self, *args, **kwargs)

    return locked


class LookAheadHelper:
    """One forked process preparing the gestures of look-ahead jobs (module doc).

    Args:
        robot: the :class:`~.model.Robot` of the jobs.
        library: the :class:`~.store.GestureLibrary` of the jobs.

    Raises:
        OSError: the process cannot be forked.
    """

    def __init__(self, robot: Any, library: Any):
        self.robot = robot
        self.library = library
        parts: list[object] = [robot, library]
        for clip in library:
            parts += [clip] + [o for o in (getattr(clip, "dmp", None), getattr(clip, "keyframes", None))
                               if o is not None]
        self._shared = list({id(o): o for o in parts}.values())
        self._clips = {str(c.label): c for c in library}
        self._next = 0
        #: unanswered jobs, oldest first (the first is the one running): job -> its
        #: gestures as (segment, action, emotion), empty once cancelled
        self.sent: collections.OrderedDict[int, frozenset] = collections.OrderedDict()
        self.paused = False
        self.ready = False                            # warm (its first preparation built what it needs)
        self.lock = threading.RLock()                 # planners in several threads share it
        self._distance: Any = None                    # the helper's half of a self-distance
        ours, theirs = multiprocessing.Pipe()
        pid = os.fork()
        if pid == 0:                                  # the helper
            code = 0
            try:
                ours.close()
                _serve(theirs, self._shared, robot, library)
            except BaseException:                     # noqa: BLE001 - nothing to report to: exit
                code = 1
            finally:
                os._exit(code)
        theirs.close()
        self.pid = pid
        self._conn = ours
        self.alive = True

    # ---- the planner's side

    @_locked
    def submit(self, script: Any, mode: str, seed: int, first_segment: int, segments: range,
               keys: frozenset) -> None:
        """Queue the preparation of ``script.segments[i]`` for ``i`` in ``segments`` (as
        :func:`~.segment_gestures.prepare_gestures` would); ``keys`` name its gestures."""
        self.collect()                                # (a result the helper is sending)
        if not self.alive:
            return
        job = self._next
        self._next += 1
        if self._send(("job", job, script, mode, seed, first_segment, (segments.start, segments.stop))):
            self.sent[job] = keys

    @_locked
    def collect(self) -> None:
        """Put every result that has arrived into the clips' caches (never waits)."""
        while self.alive and self._poll(0.0):
            self._receive()

    @_locked
    def coming(self) -> set:
        """The gestures of the jobs sent, not cancelled and not yet answered."""
        return set().union(*self.sent.values()) if self.sent else set()

    @_locked
    def before_commit(self, keys: set) -> bool:
        """Cancel the jobs that prepare none of ``keys`` (the group's gestures), and
        pause the helper for the commit when the job it is running is such a guess.

        Returns:
            True when the job it is running is one of the group's (the caller then
            prepares the others and calls :meth:`wait`).
        """
        self.collect()
        if not self.alive or not self.sent:
            return False
        drop = [job for job, made in self.sent.items() if made and not made & keys]
        if drop and self._send(("cancel", drop)):
            for job in drop:
                self.sent[job] = frozenset()
        if not self.alive:
            return False
        running = next(iter(self.sent.values()))
        if not running:                               # a guess the group does not need
            self._signal(signal.SIGSTOP)
            self.paused = self.alive
            return False
        return True

    @_locked
    def wait(self, timeout_s: float = WAIT_TIMEOUT_S) -> None:
        """Wait until every job the group needs is answered (their gestures are then
        cached); a helper that takes longer than ``timeout_s`` [s] is stopped."""
        self._await(lambda: not any(self.sent.values()), timeout_s)

    @_locked
    def self_distance(self, q: Any) -> float | None:
        """The smallest self-distance [m] of the samples ``q`` (T, n_joints), exactly
        :func:`~.self_collision.min_self_distance`'s: the helper takes the second half of
        the samples while this thread takes the first (each half's minimum is exact, so
        their minimum is the whole one's). None when the helper is not idle."""
        import numpy as np

        from ..checks.self_collision import min_self_distance

        q = np.ascontiguousarray(q, dtype=float)
        self.collect()
        if not self.alive or self.paused or any(self.sent.values()) or len(q) < 2 * SPLIT_MIN_FRAMES:
            return None                               # (the helper is busy: all of it here)
        half = len(q) // 2
        self._distance = _PENDING
        if not self._send(("distance", q[half:])):
            return None
        mine = min_self_distance(self.robot, q[:half])
        self._await(lambda: self._distance is not _PENDING, WAIT_TIMEOUT_S)
        theirs, self._distance = self._distance, None
        return None if theirs is None or theirs is _PENDING else min(mine, float(theirs))

    @_locked
    def after_commit(self) -> None:
        """Resume a helper paused for the commit."""
        if self.paused:
            self.paused = False
            self._signal(signal.SIGCONT)

    @_locked
    def close(self) -> None:
        """Stop the helper (it exits when its end of the pipe closes)."""
        if self.alive:
            self.after_commit()
            self.alive = False
            self._conn.close()
            try:
                os.waitpid(self.pid, 0)
            except ChildProcessError:
                pass

    # ---- internals

    def _send(self, msg: tuple) -> bool:
        try:
            self._conn.send_bytes(pickle.dumps(msg, pickle.HIGHEST_PROTOCOL))
            return True
        except (OSError, ValueError):
            self._dead()
            return False

    def _poll(self, timeout: float) -> bool:
        try:
            return bool(self._conn.poll(timeout))
        except (OSError, EOFError, ValueError):
            self._dead()
            return False

    def _await(self, done: Callable[[], bool], timeout_s: float, *, stop: bool = True) -> None:
        """Receive the helper's messages until ``done()`` or ``timeout_s`` [s] have
        passed; then, with ``stop``, a helper that has not answered is stopped."""
        deadline = time.monotonic() + timeout_s
        while self.alive and not done():
            if not self._poll(max(0.0, deadline - time.monotonic())):
                if self.alive and stop:
                    logger.warning("look-ahead helper %d did not answer in %.0f s; stopped", self.pid, timeout_s)
                    self._kill()
                return
            self._receive()

    def _receive(self) -> None:
        from ..gestures.preparation import _cache_put, _clip_cache

        try:
            job, payload = pickle.loads(self._conn.recv_bytes())
        except (OSError, EOFError, ValueError):
            self._dead()
            return
        if job == _DISTANCE:                          # the answer :meth:`self_distance` waits for
            self._distance = payload
            return
        if job == _READY:
            self.ready = True
            return
        self.sent.pop(job, None)
        if payload is None:                           # cancelled, or it raised: the commit prepares it
            return
        for label, key, prepared in _Unpickler(io.BytesIO(payload), self._shared).load():
            cache = _clip_cache(self._clips[label]) if label in self._clips else None
            if cache is not None and key not in cache:
                if prepared.stroke_pose is not None:
                    prepared.stroke_pose.setflags(write=False)
                _cache_put(cache, key, prepared)

    def _signal(self, sig: int) -> None:
        try:
            os.kill(self.pid, sig)
        except ProcessLookupError:
            self._dead()

    def _kill(self) -> None:
        try:
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        self._dead()

    def _dead(self) -> None:
        if self.alive:
            logger.debug("look-ahead helper %d stopped; preparing in the planner's thread", self.pid)
            self.alive = False
            self.paused = False
            self.sent.clear()
            try:
                self._conn.close()
            except OSError:
                pass
            try:                                      # reap it if it has exited (no zombie)
                os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                pass


def _serve(conn: Any, shared: list[object], robot: Any, library: Any) -> None:
    """The helper's loop: read every message that has arrived, run the oldest job that
    is not cancelled, send its result; return when the planner's end closes."""
    from ..checks.self_collision import min_self_distance
    from ..gestures.preparation import _cache_slot, prepare
    from ..pipeline.segment_gestures import gesture_jobs

    logging.disable(logging.CRITICAL)
    os.environ["WAVESYNC_WORKERS"] = "1"              # no pools of its own
    ids = {id(o): k for k, o in enumerate(shared)}
    for clip in library:                              # warm: collision models, TOPP-RA constraints (~1 s)
        try:
            prepare(clip, None, robot, retime=True)
        except Exception:                             # noqa: BLE001 - a clip that fails warms nothing
            continue
        break
    conn.send_bytes(pickle.dumps((_READY, None), pickle.HIGHEST_PROTOCOL))
    queue: collections.deque = collections.deque()
    cancelled: set[int] = set()
    while True:
        while not queue or conn.poll(0.0):
            try:
                msg = pickle.loads(conn.recv_bytes())
            except EOFError:
                return
            if msg[0] == "cancel":
                cancelled.update(msg[1])
            elif msg[0] == "distance":                # urgent: answered before any job
                try:
                    answer: float | None = float(min_self_distance(robot, msg[1]))
                except Exception:                     # noqa: BLE001 - the planner computes it then
                    answer = None
                conn.send_bytes(pickle.dumps((_DISTANCE, answer), pickle.HIGHEST_PROTOCOL))
            else:
                queue.append(msg[1:])
        job, script, mode, seed, first_segment, (start, stop) = queue.popleft()
        payload: bytes | None = None
        if job in cancelled:
            cancelled.discard(job)
        else:
            try:
                out = []
                for clip, style, style_seed, raw, retime in gesture_jobs(
                        script, robot, library, mode=mode, seed=seed, first_segment=first_segment,
                        segments=range(start, stop)):
                    _, key, _ = _cache_slot(clip, style, robot, style_seed, raw, True, retime)
                    out.append((str(clip.label), key, prepare(clip, style, robot, seed=style_seed, raw=raw,
                                                               retime=retime)))
                buf = io.BytesIO()
                _Pickler(buf, ids).dump(out)
                payload = buf.getvalue()
            except Exception:                         # noqa: BLE001 - the commit meets it again
                payload = None
        conn.send_bytes(pickle.dumps((job, payload), pickle.HIGHEST_PROTOCOL))


def helper(robot: Any, library: Any, *, start: bool = True, wait_s: float = 0.0) -> LookAheadHelper | None:
    """The process's helper for ``robot`` and ``library`` once it is warm, started when
    ``start`` and the process may fork one (module doc); None where there is none, or
    while it warms up (waiting up to ``wait_s`` [s] for that)."""
    key = (id(robot), id(library))
    with _LOCK:
        if key not in _HELPERS and start:
            _HELPERS[key] = _fork(robot, library)
        found = _HELPERS.get(key)
        if found is None:
            return None
        with found.lock:
            found.collect()                           # its "ready" may have come
            found._await(lambda: found.ready, wait_s, stop=False)
        return found if found.alive and found.ready else None


def _fork(robot: Any, library: Any) -> LookAheadHelper | None:
    """A new helper, or None where the process may not fork one."""
    if not (workers() >= 2 and threading.active_count() == 1 and hasattr(os, "fork")
            and "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon):
        return None
    try:
        return LookAheadHelper(robot, library)
    except OSError as exc:
        logger.debug("no look-ahead helper (%s): preparing in the planner's thread", exc)
        return None


def start(robot: Any, library: Any) -> None:
    """Start the helper now (a service, before it starts its threads); it is used once
    it has warmed up (~1 s)."""
    helper(robot, library)


@atexit.register
def _stop_all() -> None:
    for h in list(_HELPERS.values()):
        if h is not None:
            h.close()
    _HELPERS.clear()
