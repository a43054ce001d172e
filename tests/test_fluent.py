"""The ``fluent`` mode: retiming, jerk-limited transitions, co-articulation, the pause
budget and the acoustic targets; properties over random dialogues."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion.checks.limit_checks import check_limits
from wavesync_motion.gestures.preparation import _direction, prepare
from wavesync_motion.gestures.retiming import RetimedMotion, retime
from wavesync_motion.pipeline.plan import plan_dialogue
from wavesync_motion.pipeline.segment_gestures import load_library
from wavesync_motion.planning.composition.params import JointLimits
from wavesync_motion.planning.jerkmove import RUCKIG_LIMIT_FRACTION, JerkLimitedMove, jerk_limited_move
from wavesync_motion.planning.schedule_types import GestureRequest, SchedulerParams
from wavesync_motion.planning.wavefront import schedule
from wavesync_motion.scripting.script import Script
from wavesync_motion.speech import Timings
from wavesync_motion.speech.prosody import intensity
from wavesync_motion.speech.words import Word

LABELS = ("hello", "welcome", "stop", "point", "think", "you", "big", "small", "present", "wait")


@pytest.fixture(scope="module")
def g1_library(g1):
    return load_library(g1)


# --------------------------------------------------------------------------- retiming

@pytest.mark.parametrize("label,emotion", [("hello", "happy"), ("present", "neutral"), ("stop", "angry"),
                                           ("beat", "sad")])
def test_retimed_dmp_passes_through_the_uniform_path(label, emotion, g1, g1_library):
    clip = g1_library.find(label)[0]
    pg = prepare(clip, emotion, g1, seed=3, retime=True)
    m = pg.motion
    assert isinstance(m, RetimedMotion) and not m.shape.is_uniform
    D = pg.nominal_duration_s
    t = np.linspace(0.0, D, 801)
    q = m.sample(t, D)[0]
    s = m.phase(t, D)
    assert np.all(np.diff(s) > 0) and s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-12)
    # every retimed configuration is the uniform rollout's at the same path phase
    uniform = clip.dmp.rollout(s * clip.dmp.duration_s, modulation=m.modulation, derivatives=False).q
    np.testing.assert_allclose(q, uniform, atol=1e-12)
    # the stroke is played at the stroke phase's time fraction
    t_stroke = m.stroke_phase * D
    assert m.phase(np.array([t_stroke]), D)[0] == pytest.approx(clip.stroke_phase, abs=1e-9)
    np.testing.assert_allclose(pg.stroke_pose, m.sample(np.array([t_stroke]), D)[0][0], atol=1e-12)


@pytest.mark.parametrize("label", ["hello", "everyone", "think", "you", "wide"])
def test_retimed_bound_holds_on_the_dense_output_and_beats_uniform(label, g1, g1_library):
    clip = g1_library.find(label)[0]
    pg = prepare(clip, "excited", g1, seed=1, retime=True)
    m = pg.motion
    rt = retime(clip.dmp, m.modulation, g1.velocity_limit, g1.acceleration_limit, g1.jerk_limit,
                torque=g1.torque_model)
    assert rt.min_duration_s == pytest.approx(pg.retimed_min_duration_s)
    assert rt.min_duration_s <= rt.uniform_min_duration_s + 1e-12
    D = rt.min_duration_s                       # the fastest the scheduler may play it
    rate = 4000.0
    t = np.arange(int(D * rate) + 1) / rate
    q, qd, qdd = m.sample(t, D)
    assert np.max(np.abs(qd) / g1.velocity_limit) <= 1.0
    assert np.max(np.abs(qdd) / g1.acceleration_limit) <= 1.0
    jerk = np.diff(qdd, axis=0) * rate
    assert np.max(np.abs(jerk) / g1.jerk_limit) <= 1.0
    # the analytic derivatives are the positions' (central differences at 4 kHz)
    np.testing.assert_allclose((q[2:] - q[:-2]) * rate / 2, qd[1:-1], atol=2e-3 * np.max(np.abs(qd)))


# --------------------------------------------------------------------------- jerk-limited moves

@given(seed=st.integers(0, 10_000), extra_s=st.floats(0.0, 1.5))
@settings(max_examples=40)
def test_jerk_limited_move_meets_both_states_within_the_limits(seed, extra_s):
    rng = np.random.default_rng(seed)
    n = 4
    v, a, j = np.full(n, 8.0), np.full(n, 150.0), np.full(n, 3000.0)
    s0 = (rng.normal(size=n), rng.uniform(-3, 3, n), rng.uniform(-60, 60, n))
    s1 = (rng.normal(size=n), rng.uniform(-3, 3, n), rng.uniform(-60, 60, n))
    fastest = jerk_limited_move(s0, s1, v, a, j)
    assert isinstance(fastest, JerkLimitedMove)
    move = jerk_limited_move(s0, s1, v, a, j, minimum_duration_s=fastest.duration_s + extra_s)
    assert move.duration_s == pytest.approx(fastest.duration_s + extra_s, rel=1e-9, abs=1e-9)
    x = move.evaluate(np.linspace(0.0, move.duration_s, 2001), order=3)
    for k in range(3):
        np.testing.assert_allclose(x[0, k], s0[k], atol=1e-9)
        np.testing.assert_allclose(x[-1, k], s1[k], atol=1e-7)
    frac = RUCKIG_LIMIT_FRACTION * (1 + 1e-9)
    assert np.all(np.abs(x[:, 1]) <= frac * v) and np.all(np.abs(x[:, 2]) <= frac * a)
    assert np.all(np.abs(x[:, 3]) <= frac * j + 1e-6)


# --------------------------------------------------------------------------- the scheduler

def _words(n: int, seg_len: int = 3, dt: float = 0.3, t0: float = 0.0) -> list[Word]:
    return [Word(t0 + dt * i, t0 + dt * i + 0.25, alpha=1.0 if i % seg_len == 1 else 0.3, segment=i // seg_len)
            for i in range(n)]


def test_fluent_scheduler_replaces_then_drops_by_importance():
    words = _words(12)
    beat = GestureRequest(segment=0, nominal_duration_s=1.0, stroke_phase=0.5, topp_min_duration_s=0.8, label="beat")
    gs = [GestureRequest(segment=k, nominal_duration_s=2.0, stroke_phase=0.4, topp_min_duration_s=1.2,
                         target_words=(3 * k + 1, 3 * k + 1), label=f"g{k}", fallback=beat) for k in range(4)]
    relaxed = schedule(words, gs, SchedulerParams(mode="fluent", min_transition_s=0.3))
    assert [g.label for g in relaxed.gestures] == ["g0", "g1", "g2", "g3"] and relaxed.dropped == ()
    tight = schedule(words, gs, SchedulerParams(mode="fluent", min_transition_s=0.8))
    segments = {g.segment for g in tight.gestures} | {d.segment for d in tight.dropped if d.action == "dropped"}
    assert segments == {0, 1, 2, 3}                           # every request accounted for
    assert all(d.reason for d in tight.dropped)
    for g in tight.gestures:                                  # replaced ones play the fallback
        rec = [d for d in tight.dropped if d.segment == g.segment]
        assert (g.label == "beat") == bool(rec) and (not rec or rec[0].action == "replaced")
    assert tight.total_delay_s <= SchedulerParams().max_silence_fraction * 3.55 + 1e-9
    full = schedule(words, gs, SchedulerParams(mode="full", min_transition_s=0.8))
    assert len(full.gestures) == 4 and full.total_delay_s > tight.total_delay_s


def test_fluent_scheduler_keeps_the_more_important_gesture():
    words = _words(6, t0=2.0)               # room to prepare the first gesture from rest
    words[1] = Word(words[1].start_s, words[1].end_s, alpha=0.2, segment=0)      # g0's emphasis is weak
    gs = [GestureRequest(segment=k, nominal_duration_s=2.0, stroke_phase=0.4, topp_min_duration_s=1.6,
                         target_words=(3 * k + 1, 3 * k + 1), label=f"g{k}") for k in range(2)]
    plan = schedule(words, gs, SchedulerParams(mode="fluent", min_transition_s=1.0))
    assert [g.label for g in plan.gestures] == ["g1"]
    assert plan.dropped[0].label == "g0" and "gave way" in plan.dropped[0].reason


def test_fluent_scheduler_lags_the_stroke_before_pausing():
    words = _words(6, t0=2.0)
    gs = [GestureRequest(segment=k, nominal_duration_s=2.0, stroke_phase=0.4, topp_min_duration_s=1.6,
                         target_words=(3 * k + 1, 3 * k + 1), label=f"g{k}") for k in range(2)]
    p = SchedulerParams(mode="fluent", min_transition_s=0.7)   # needs 0.7 / 0.732 = 0.956 s > the 0.9 s gap
    plan = schedule(words, gs, p)
    g0, g1 = plan.gestures
    assert plan.total_delay_s == 0.0 and g1.peak_s - g1.target_s == pytest.approx(0.956 - 0.9, abs=2e-3)
    assert g1.peak_s - g0.peak_s >= 0.7 / p.coarticulation_fraction - 1e-9


# --------------------------------------------------------------------------- acoustic targets

def test_intensity_peak_finds_the_loud_syllable():
    sr = 16000
    t = np.arange(int(0.8 * sr)) / sr
    env = 0.05 + 0.9 * np.exp(-0.5 * ((t - 0.42) / 0.03) ** 2) + 0.5 * np.exp(-0.5 * ((t - 0.2) / 0.03) ** 2)
    audio = (env * np.sin(2 * np.pi * 180 * t) * 20000).astype(np.int16)
    contour = intensity(audio, sr)
    assert contour.peak(0.1, 0.6) == pytest.approx(0.42, abs=0.006)
    assert contour.peak(0.1, 0.3) == pytest.approx(0.2, abs=0.006)   # inside a span: its own peak


# --------------------------------------------------------------------------- the whole pipeline

def _dialogue(draw_labels, sizes, gaps):
    """A script with one gesture per segment and synthetic word timings (no audio)."""
    seq, words, t = [], [], 0.0
    for k, (label, n) in enumerate(zip(draw_labels, sizes)):
        ws = [f"w{k}x{i}" for i in range(n)]
        seq.append({"text": " ".join(ws) + ".", "emphasized_word": ws[n // 2],
                    "word_importance": {w: (1.0 if i == n // 2 else 0.3) for i, w in enumerate(ws)},
                    "body_language": {"action": label}})
        for i, w in enumerate(ws):
            dur = 0.22 + 0.04 * ((k + i) % 3)
            words.append(Word(t, t + dur, text=w))
            t += dur + 0.02
        t += gaps[k]
    return Script.from_json({"sequence": seq}), Timings(tuple(words))


@given(labels=st.lists(st.sampled_from(LABELS), min_size=2, max_size=6),
       sizes=st.lists(st.integers(1, 5), min_size=6, max_size=6),
       gaps=st.lists(st.sampled_from([0.0, 0.05, 0.3]), min_size=6, max_size=6),
       seed=st.integers(0, 3))
@settings(max_examples=30)
def test_fluent_dialogues_keep_every_promise(labels, sizes, gaps, seed, g1, g1_library):
    script, timings = _dialogue(labels, sizes, gaps)
    res = plan_dialogue(script, timings, g1, g1_library, seed=seed)
    plan, comp, p = res.plan, res.composition, res.plan.params
    assert p.mode == "fluent" and res.audit.ok, res.audit
    # silence within the budget
    speech = timings.words[-1].end_s - timings.words[0].start_s
    tol = 1e-6
    assert comp.lead_in_s <= p.max_lead_in_s + tol
    assert all(g.delay_s <= p.max_pause_s + tol for g in plan.gestures)
    assert plan.total_delay_s <= p.max_silence_fraction * speech + 1e-3
    # every sample within velocity, acceleration and jerk limits, at the control rate and densely
    tr = res.trajectory
    assert check_limits(tr.t, tr.q, g1.lower, g1.upper, g1.velocity_limit, g1.acceleration_limit,
                        jerk=g1.jerk_limit).ok
    rate = 2000.0
    t = np.arange(int(tr.t[-1] * rate) + 1) / rate
    q, qd, qdd = comp.state_at(t)
    assert np.max(np.abs(qd) / g1.velocity_limit) <= 1.0 + 1e-9
    assert np.max(np.abs(qdd) / g1.acceleration_limit) <= 1.0 + 1e-9
    assert np.max(np.abs(np.diff(qdd, axis=0)) * rate / g1.jerk_limit) <= 1.0 + 1e-6
    # C2 everywhere: positions, velocities and accelerations have no jumps (finite differences agree)
    assert np.max(np.abs(np.diff(qd, axis=0)) / rate) < 1e-3 * np.max(g1.acceleration_limit)
    # strokes at their targets (at most max_stroke_lag_s late)
    for g in plan.gestures:
        assert g.target_s - 1e-9 <= g.peak_s <= g.target_s + p.max_stroke_lag_s + 1e-9
    # nothing dropped without a recorded reason
    requested = {j for j, s in enumerate(script.segments) if s.action is not None}
    played = {g.segment for g in plan.gestures}
    dropped = {d.segment for d in plan.dropped if d.action == "dropped"}
    assert played | dropped == requested and not played & dropped
    for d in plan.dropped:
        assert d.reason and d.label == script.segments[d.segment].action
        if d.action == "replaced":
            assert [g.label for g in plan.gestures if g.segment == d.segment] == [d.replacement]


def test_coarticulated_transitions_are_c2(g1, g1_library):
    script, timings = _dialogue(["hello", "welcome", "point", "think"], [2, 2, 3, 2, 0, 0], [0.0] * 6)
    res = plan_dialogue(script, timings, g1, g1_library)
    comp = res.composition
    handovers = [b for b in comp.blends if b.kind == "handover"]
    assert handovers, "expected co-articulated hand-overs"
    eps = 1e-7
    for b in comp.blends:
        for t0 in (b.t0_s, b.t1_s):
            left = comp.state_at(np.array([t0 - eps]))
            right = comp.state_at(np.array([t0 + eps]))
            for k, scale in enumerate((1e-5, 1e-3, 5e-2)):    # q [rad], qd [rad/s], qdd [rad/s^2]
                assert np.max(np.abs(left[k] - right[k])) < scale, (b.kind, t0, k)
    # a co-articulated hand-over never passes through the rest pose
    for b in handovers:
        mid = comp.state_at(np.array([0.5 * (b.t0_s + b.t1_s)]))[0][0]
        assert np.max(np.abs(mid - g1.neutral)) > 0.05


def test_audit_reports_jerk_in_every_mode(g1, g1_library):
    script, timings = _dialogue(["hello", "stop"], [2, 3, 0, 0, 0, 0], [0.3] * 6)
    fluent = plan_dialogue(script, timings, g1, g1_library, mode="fluent").audit.to_json()
    full = plan_dialogue(script, timings, g1, g1_library, mode="full").audit.to_json()
    assert fluent["jerk_limited"] is True and 0 < fluent["max_jerk_ratio"] <= 1.0
    assert full["jerk_limited"] is False and full["max_jerk_ratio"] > 0 and math.isfinite(full["max_jerk_ratio"])


def test_joint_limits_carry_jerk_only_when_asked(g1):
    assert JointLimits.from_robot(g1).jerk is None
    np.testing.assert_array_equal(JointLimits.from_robot(g1, jerk=True).jerk, g1.jerk_limit)
    assert _direction(g1) is not None


def test_fluent_is_deterministic(g1, g1_library):
    script, timings = _dialogue(["hello", "welcome", "you", "stop"], [2, 3, 2, 3, 0, 0], [0.0, 0.05, 0.0, 0, 0, 0])
    a = plan_dialogue(script, timings, g1, g1_library, seed=5)
    g1_library_fresh = load_library(g1)              # no prepared-gesture cache
    b = plan_dialogue(script, timings, g1, g1_library_fresh, seed=5)
    np.testing.assert_array_equal(a.trajectory.q, b.trajectory.q)
    assert a.schedule_json() == b.schedule_json()
