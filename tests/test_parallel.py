"""Gestures prepared in forked workers are a serial run's, bit for bit (wavesync_motion._parallel)."""
from __future__ import annotations

import logging
import pickle

import numpy as np
import pytest

from wavesync_motion import _parallel
from wavesync_motion._errors import InputError
from wavesync_motion._parallel import fork_map, workers
from wavesync_motion.gestures import preparation as gesture

_log = logging.getLogger("wavesync_motion.test_parallel")


@pytest.fixture(scope="module")
def g1_library(g1):
    from wavesync_motion.pipeline.segment_gestures import load_library

    return load_library(g1)


def _square_and_log(i: int) -> int:
    _log.warning("item %d", i)
    return i * i


def test_fork_map_is_the_serial_map_with_its_logs_in_order(caplog):
    with caplog.at_level(logging.WARNING, logger="wavesync_motion.test_parallel"):
        got = fork_map(_square_and_log, 40, n_workers=2)
    assert got == [i * i for i in range(40)]
    assert [r.getMessage() for r in caplog.records if r.name == _log.name] == [f"item {i}" for i in range(40)]


def test_a_worker_failure_is_raised_in_the_parent():
    def boom(i: int) -> int:
        if i == 33:
            raise ValueError("item 33 is bad")
        return i

    with pytest.raises(ValueError, match="item 33 is bad"):
        fork_map(boom, 40, n_workers=2)


def test_shared_objects_come_back_as_the_parents_own():
    shared = [np.arange(5.0), {"a": 1}]
    got = fork_map(lambda i: (i, shared[i % 2]), 32, shared=shared, n_workers=2)
    assert all(obj is shared[i % 2] for i, obj in got)


def test_small_maps_run_here(monkeypatch):
    monkeypatch.setattr(_parallel.multiprocessing, "get_context",
                        lambda *_: pytest.fail("a pool for a handful of items"))
    assert fork_map(lambda i: -i, 5, n_workers=2) == [0, -1, -2, -3, -4]


@pytest.mark.parametrize("raw", ["0", "-2", "two", "1.5"])
def test_bad_worker_counts_are_one_line_errors(raw, monkeypatch):
    monkeypatch.setenv(_parallel.WORKERS_ENV, raw)
    with pytest.raises(InputError, match="WAVESYNC_WORKERS"):
        workers()


def test_worker_count_from_the_environment(monkeypatch):
    monkeypatch.setenv(_parallel.WORKERS_ENV, "3")
    assert workers() == 3
    monkeypatch.delenv(_parallel.WORKERS_ENV)
    assert 1 <= workers() <= _parallel.MAX_WORKERS


def test_prepare_many_in_workers_equals_prepare(g1, g1_library, monkeypatch):
    """Same gestures as a serial run (durations, bounds, sampled paths), cached on the clips."""
    clips = [g1_library.get(label) for label in g1_library.labels][:6]
    jobs = [(clips[i % len(clips)], ("neutral", "happy", "serious")[i % 3], 50_000 + i) for i in range(24)]
    monkeypatch.setenv(_parallel.WORKERS_ENV, "2")
    forked = gesture.prepare_many(jobs, g1, retime=True)
    for clip, _, _ in jobs:                                  # drop the caches: prepare again, serially
        clip.__dict__.pop(gesture._CACHE_ATTR, None)
    serial = [gesture.prepare(clip, style, g1, seed=seed, retime=True) for clip, style, seed in jobs]
    for a, b in zip(forked, serial):
        assert (a.label, a.nominal_duration_s, a.lower_bound_s, a.stroke_phase) == \
               (b.label, b.nominal_duration_s, b.lower_bound_s, b.stroke_phase)
        t = np.linspace(0.0, a.nominal_duration_s, 37)
        for x, y in zip(a.motion.sample(t, a.nominal_duration_s), b.motion.sample(t, b.nominal_duration_s)):
            assert np.array_equal(x, y)
        assert a.motion.dmp is b.motion.dmp                  # the clip's own DMP, not a copy
        assert not a.stroke_pose.flags.writeable
    again = gesture.prepare_many(jobs, g1, retime=True)
    assert all(x is y for x, y in zip(again, serial))        # cached: the same objects
    pickle.dumps(forked[0])


def test_hand_overs_in_workers_and_from_a_memo_give_the_serial_composition(g1, g1_library, monkeypatch):
    """Hand-overs computed side by side, or looked up in a memo of an earlier
    composition, give the composition of one process, bit for bit."""
    from wavesync_motion import _paths
    from wavesync_motion.pipeline.plan import plan_dialogue
    from wavesync_motion.planning.composition import composer
    from wavesync_motion.scripting.script import Script
    from wavesync_motion.speech import synthesize

    script = Script.from_json(_paths.data_dir("scenarios") / "s1_greeting.json")
    sp = synthesize(script)

    def run():
        return plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate, seed=0)

    monkeypatch.setenv(_parallel.WORKERS_ENV, "1")
    serial = run()
    monkeypatch.setattr(composer, "_PARALLEL_HANDOVERS", 2)
    monkeypatch.setenv(_parallel.WORKERS_ENV, "2")
    calls = []
    original = composer.fork_map
    monkeypatch.setattr(composer, "fork_map", lambda fn, n, **kw: calls.append(n) or original(fn, n, **kw))
    forked = run()
    assert calls and np.array_equal(forked.trajectory.q, serial.trajectory.q)
    assert forked.schedule_json() == serial.schedule_json()


def test_a_composition_from_a_memo_is_the_fresh_one(g1, g1_library, monkeypatch):
    """The pipeline's memo (states, blends, hand-overs) answers a second composition
    of the same plan exactly as a fresh composition would."""
    import wavesync_motion.pipeline.plan as pipeline
    from wavesync_motion import _paths
    from wavesync_motion.planning.composition import composer
    from wavesync_motion.scripting.script import Script
    from wavesync_motion.speech import synthesize

    script = Script.from_json(_paths.data_dir("scenarios") / "s2_casual.json")
    sp = synthesize(script)
    original = composer.compose
    checked = []

    def spy(plan, motions, limits, params=None, clearance=None, memo=None):
        fresh = original(plan, motions, limits, params, clearance=clearance)
        first = original(plan, motions, limits, params, clearance=clearance, memo=memo)
        hits = len(memo.handovers)
        again = original(plan, motions, limits, params, clearance=clearance, memo=memo)
        assert hits > 0 and len(memo.handovers) == hits          # the second one only looked up
        for comp in (first, again):
            assert np.array_equal(comp.trajectory.q, fresh.trajectory.q)
            assert [(x.t0_s, x.duration_s, x.kind, x.before, x.after) for x in comp.blends] == \
                   [(y.t0_s, y.duration_s, y.kind, y.before, y.after) for y in fresh.blends]
        checked.append(True)
        return again

    monkeypatch.setattr(pipeline, "compose", spy)
    pipeline.plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate, seed=0)
    assert checked
