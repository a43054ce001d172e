"""Composition: quintic blends, C2 continuity, limits on adversarial schedules, delays, determinism."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from wavesync_motion._errors import InfeasibleGesture
from wavesync_motion.checks.limit_checks import check_limits, uniform_scaling_min_duration
from wavesync_motion.gestures.dmp import DMP, max_amplitude
from wavesync_motion.gestures.modulation import Modulation
from wavesync_motion.planning.composition.blends import Blend, InfeasibleBlend, quintic_blend
from wavesync_motion.planning.composition.composer import InfeasibleTrajectory, compose
from wavesync_motion.planning.composition.motions import DMPMotion, KeyframeMotion
from wavesync_motion.planning.composition.params import ComposeParams, JointLimits
from wavesync_motion.planning.composition.pieces import GesturePiece
from wavesync_motion.planning.schedule_types import GestureRequest, SchedulerParams
from wavesync_motion.planning.wavefront import Word, schedule

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
pytestmark = pytest.mark.numerics


# --------------------------------------------------------------------------- synthetic gestures

def _mj(u):
    u = np.clip(u, 0.0, 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def synthetic_keyframes(rest: np.ndarray, delta: np.ndarray, duration_s: float = 1.6, fps: float = 50.0,
                        phi: float = 0.45, beat: float = 0.05) -> np.ndarray:
    """A rest -> stroke -> rest clip [rad], shape (n_frames, n_joints): minimum-jerk rise to
    ``rest + delta`` at phase ``phi``, fall back, plus a small 3 Hz beat."""
    s = np.linspace(0.0, 1.0, int(round(duration_s * fps)) + 1)
    b = np.where(s < phi, _mj(s / phi), 1.0 - _mj((s - phi) / (1.0 - phi)))
    wobble = beat * np.sin(2 * np.pi * 3 * s) * np.sin(np.pi * s) ** 2
    return rest + b[:, None] * delta[None, :] + wobble[:, None] * np.sign(delta)[None, :]


@dataclass(frozen=True, eq=False)
class SyntheticClip:
    """A library-like clip (label, DMP, stroke phase, raw keyframes)."""

    label: str
    dmp: DMP
    stroke_phase: float
    q: np.ndarray
    fps: float


# Joint displacements [rad] of the G1's arms that stay clear of the torso.
_G1_GESTURES = {
    "point": {"right_shoulder_pitch_joint": -0.9, "right_elbow_joint": -0.6, "right_shoulder_roll_joint": -0.2},
    "small": {"left_shoulder_pitch_joint": -0.5, "right_shoulder_pitch_joint": -0.5, "left_elbow_joint": -0.4,
              "right_elbow_joint": -0.4},
    "big": {"left_shoulder_roll_joint": 0.7, "right_shoulder_roll_joint": -0.7, "left_shoulder_pitch_joint": -0.4,
            "right_shoulder_pitch_joint": -0.4},
    "hello": {"right_shoulder_roll_joint": -0.9, "right_elbow_joint": -0.8, "right_shoulder_pitch_joint": -0.3},
    "beat": {"right_shoulder_pitch_joint": -0.4, "right_elbow_joint": -0.3, "waist_yaw_joint": 0.1},
}


class SyntheticLibrary:
    """``find(label) -> (clip, how)`` over a few synthetic G1 clips; unknown labels get ``beat``."""

    def __init__(self, robot, amplitude: float = 1.0, duration_s: float = 1.6):
        names = list(robot.joint_names)
        self.clips = {}
        for i, (label, disp) in enumerate(_G1_GESTURES.items()):
            delta = np.zeros(len(names))
            for k, v in disp.items():
                delta[names.index(k)] = amplitude * v
            phi = 0.4 + 0.04 * i
            q = synthetic_keyframes(robot.neutral, delta, duration_s + 0.15 * i, 50.0, phi)
            self.clips[label] = SyntheticClip(label, DMP.fit(q, 1 / 50.0), phi, q, 50.0)

    def find(self, label):
        if label in self.clips:
            return self.clips[label], "label"
        return self.clips["beat"], "fallback"


def _limits(n: int = 4, vel: float = 2.0, acc: float = 10.0) -> JointLimits:
    return JointLimits(np.full(n, -2.5), np.full(n, 2.5), np.full(n, vel), np.full(n, acc), np.zeros(n),
                       tuple(f"j{i}" for i in range(n)))


def _motions(n_gestures: int, n: int, rng, amp: float = 0.8, duration_s: float = 1.5):
    out = []
    for k in range(n_gestures):
        phi = float(rng.uniform(0.35, 0.6))
        delta = rng.uniform(-amp, amp, n)
        q = synthetic_keyframes(np.zeros(n), delta, duration_s + 0.2 * rng.random(), 50.0, phi)
        dmp = DMP.fit(q, 1 / 50.0)
        out.append(DMPMotion(dmp, Modulation(stroke_phase=phi), dmp.duration_s, phi, f"g{k}"))
    return out


def _uniform_bound(m, lim: JointLimits) -> float:
    t = np.linspace(0.0, m.nominal_duration_s, 1500)
    return uniform_scaling_min_duration(t, m.sample(t, m.nominal_duration_s)[0], lim.velocity, lim.acceleration,
                                        margin=0.02)


def _plan(motions, lim, word_s: float = 0.3, gap_s: float = 0.05, words_per_segment: int = 3,
          mode: str = "full", rho_C: float = 2 / 3, t0_s: float = 0.2):
    words, reqs, t = [], [], t0_s
    for j, m in enumerate(motions):
        first = len(words)
        for _ in range(words_per_segment):
            words.append(Word(t, t + word_s, 1.0 if len(words) == first + 1 else 0.3, j))
            t += word_s
        t += gap_s
        reqs.append(GestureRequest(j, m.nominal_duration_s, m.stroke_phase, _uniform_bound(m, lim),
                                   (first + 1, first + 1), m.label))
    return schedule(words, reqs, SchedulerParams(mode=mode, rho_C=rho_C))


# --------------------------------------------------------------------------- quintic

def test_quintic_matches_boundary_states_and_is_min_jerk_rest_to_rest():
    rng = np.random.default_rng(1)
    q0, v0, a0, q1, v1, a1 = rng.normal(size=(6, 5))
    T = 0.37
    c = quintic_blend(q0, v0, a0, q1, v1, a1, T)
    b = Blend(2.0, T, c, "handover", 0, 1)
    q, qd, qdd = b.evaluate(np.array([2.0, 2.0 + T]))
    np.testing.assert_allclose(q, [q0, q1], atol=1e-12)
    np.testing.assert_allclose(qd, [v0, v1], atol=1e-11)
    np.testing.assert_allclose(qdd, [a0, a1], atol=1e-10)
    # rest to rest: q0 + h (10u^3 - 15u^4 + 6u^5)
    z = np.zeros(5)
    b = Blend(0.0, T, quintic_blend(q0, z, z, q1, z, z, T), "start", None, 0)
    u = np.linspace(0, 1, 11)
    np.testing.assert_allclose(b.evaluate(u * T)[0], q0 + (q1 - q0) * _mj(u)[:, None], atol=1e-12)
    # its derivatives agree with finite differences
    t = np.linspace(0, T, 2001)
    q, qd, qdd = b.evaluate(t)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[5:-5], qd[5:-5], atol=1e-4)
    np.testing.assert_allclose(np.gradient(qd, t, axis=0)[5:-5], qdd[5:-5], atol=1e-3)


# --------------------------------------------------------------------------- continuity

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_c2_at_every_blend_boundary(seed):
    rng = np.random.default_rng(seed)
    lim = _limits()
    motions = _motions(4, 4, rng)
    plan = _plan(motions, lim, gap_s=0.0)                 # back-to-back segments: hand-overs
    comp = compose(plan, motions, lim, ComposeParams(rate_hz=1000.0))
    assert {b.kind for b in comp.blends} >= {"start", "handover", "end"}
    # analytic: both sides of every piece boundary agree in q, qd, qdd
    bounds = sorted({b.t0_s for b in comp.blends} | {b.t1_s for b in comp.blends})
    eps = 1e-7
    for tb in bounds:
        lo = [x[0] for x in comp.state_at(np.array([tb - eps]))]
        hi = [x[0] for x in comp.state_at(np.array([tb + eps]))]
        for k, (a, b) in enumerate(zip(lo, hi)):
            assert np.max(np.abs(a - b)) < [1e-5, 1e-4, 1e-3][k], (tb, k)
    # finite differences of the 1 kHz samples: no step in acceleration anywhere
    tr = comp.trajectory
    dt = 1.0 / tr.rate_hz
    acc = np.diff(tr.q, 2, axis=0) / dt**2
    jerk = np.abs(np.diff(acc, axis=0)) / dt                  # (T-3, n)
    near = np.zeros(len(jerk), bool)
    for tb in bounds:
        i = int(round(tb / dt))
        near[max(0, i - 3):i + 3] = True
    far_max = float(jerk[~near].max())
    assert float(jerk[near].max()) <= 2.0 * far_max + 1.0
    # the analytic derivatives agree with finite differences of q
    np.testing.assert_allclose(np.diff(tr.q, axis=0) / dt, 0.5 * (tr.qd[1:] + tr.qd[:-1]), atol=2e-3)
    np.testing.assert_allclose(acc, tr.qdd[1:-1], atol=5e-2)


def test_timeline_is_what_the_trajectory_samples():
    """The composition's Timeline (blends and played windows, in time order) evaluates to
    the sampled trajectory at the sample times, and to the rest pose outside its pieces."""
    rng = np.random.default_rng(3)
    lim = _limits()
    motions = _motions(3, 4, rng)
    comp = compose(_plan(motions, lim, gap_s=0.0), motions, lim)
    tl, tr = comp.timeline, comp.trajectory
    assert [pc for pc in tl.pieces if isinstance(pc, Blend)] == list(comp.blends)
    gestures = [pc for pc in tl.pieces if isinstance(pc, GesturePiece)]
    assert [(pc.t0_s, pc.t1_s) for pc in gestures] == [w for w in comp.windows if w is not None]
    starts = [pc.t0_s for pc in tl.pieces]
    assert starts == sorted(starts) and tl.end_s == comp.blends[-1].t1_s
    for got, sampled in zip(tl.evaluate(tr.t), (tr.q, tr.qd, tr.qdd)):
        np.testing.assert_array_equal(got, sampled)
    q, qd, qdd = comp.state_at(tl.end_s + 1.0)                              # a scalar time, after the motion
    assert q.shape == (1, 4)
    np.testing.assert_array_equal(q[0], lim.rest)
    assert not qd.any() and not qdd.any()


# --------------------------------------------------------------------------- limits

@pytest.mark.parametrize("seed", range(6))
def test_limits_on_adversarial_schedules(seed):
    """Very short gaps (no wavefront, 0.12 s words, no pause between segments) and the largest
    amplitude the position limits allow (up to 0.1 mrad): every boundary is bridged within
    every limit, by a lengthened hand-over or the via-rest fallback."""
    rng = np.random.default_rng(100 + seed)
    n = 5
    lim = _limits(n, vel=1.5, acc=6.0)
    base = _motions(5, n, rng, amp=2.0, duration_s=1.2)
    motions = []
    for m in base:
        a = max_amplitude(m.dmp, lim.lower + 1e-4, lim.upper - 1e-4, replace(m.modulation, amplitude=3.0))
        motions.append(replace(m, modulation=replace(m.modulation, amplitude=a)))
    plan = _plan(motions, lim, word_s=0.12, gap_s=0.0, words_per_segment=2, mode="no_wavefront")
    comp = compose(plan, motions, lim)
    tr = comp.trajectory
    rep = check_limits(tr.t, tr.q, lim.lower, lim.upper, lim.velocity, lim.acceleration)
    assert rep.ok, rep
    assert np.max(np.abs(tr.qd) / lim.velocity) <= 1.0 + 1e-9
    assert np.max(np.abs(tr.qdd) / lim.acceleration) <= 1.0 + 1e-9
    # blends were lengthened: delays were needed and recorded as pauses
    assert comp.plan.total_delay_s > plan.total_delay_s
    assert {b.kind for b in comp.blends} & {"handover", "via_rest"}
    # every stroke is still played, on its (shifted) target
    for g, w in zip(comp.plan.gestures, comp.windows):
        assert w[0] - 1e-9 <= g.peak_s <= w[1] + 1e-9


def test_lengthened_blend_delays_later_gestures_and_words():
    rng = np.random.default_rng(7)
    n = 4
    lim = _limits(n, vel=1.0, acc=4.0)
    motions = _motions(3, n, rng, amp=1.2)
    plan = _plan(motions, lim, gap_s=0.0, mode="no_wavefront")
    comp = compose(plan, motions, lim)
    added = [b.delay_s for b in comp.blends]
    assert sum(added) > 0                          # this scene needs more time than the hand-over gives
    new = comp.plan
    lead = comp.lead_in_s
    shift = lead
    for j, (g0, g1) in enumerate(zip(plan.gestures, new.gestures)):
        shift += sum(b.delay_s for b in comp.blends if b.after == j)
        assert g1.peak_s - g1.target_s == pytest.approx(g0.peak_s - g0.target_s, abs=1e-12)   # still on target
        assert g1.peak_s == pytest.approx(g0.peak_s + shift, abs=1e-12)
        assert g1.delay_s == pytest.approx(g0.delay_s + sum(b.delay_s for b in comp.blends if b.after == j))
        first = next(w for w in new.words if w.segment == g1.segment)
        first0 = plan.words[first.index]
        assert first.start_s == pytest.approx(first0.start_s + shift, abs=1e-12)
    assert new.total_delay_s == pytest.approx(plan.total_delay_s + sum(added) + lead)
    assert sum(p.delay_s for p in new.pauses) == pytest.approx(new.total_delay_s)


def test_motion_starts_at_zero_with_a_lead_in():
    rng = np.random.default_rng(3)
    lim = _limits()
    motions = _motions(2, 4, rng)
    plan = _plan(motions, lim, t0_s=0.0)
    assert plan.gestures[0].crossover_in_s < 0           # prepares before speech starts
    comp = compose(plan, motions, lim)
    assert comp.blends[0].t0_s == pytest.approx(0.0, abs=1e-12)
    assert comp.windows[0][0] == pytest.approx(comp.blends[0].duration_s)    # rest -> window start, from t = 0
    assert comp.lead_in_s > 0
    assert comp.plan.gestures[0].peak_s == pytest.approx(plan.gestures[0].peak_s + comp.lead_in_s)
    # the lead-in is shortened by starting later in the preparation, never earlier than planned
    assert comp.windows[0][0] - comp.lead_in_s >= plan.gestures[0].crossover_in_s - 1e-12
    assert comp.lead_in_s < -(plan.gestures[0].crossover_in_s - comp.blends[0].duration_s)
    assert comp.plan.pauses[0].word_index == 0
    np.testing.assert_allclose(comp.trajectory.q[0], lim.rest)
    np.testing.assert_allclose(comp.trajectory.q[-1], lim.rest, atol=1e-12)
    assert comp.trajectory.t[-1] >= comp.plan.words[-1].end_s


def test_too_fast_gesture_is_a_typed_error_not_a_trajectory():
    rng = np.random.default_rng(4)
    lim = _limits(4, vel=0.5, acc=2.0)
    motions = _motions(1, 4, rng, amp=1.0)
    words = [Word(0.2, 0.5, 1.0, 0)]
    plan = schedule(words, [GestureRequest(0, 0.3, motions[0].stroke_phase, 0.0, (0, 0), "g0")])
    with pytest.raises(InfeasibleGesture, match="g0.*velocity ratio"):
        compose(plan, motions, lim)
    assert not issubclass(InfeasibleTrajectory, InfeasibleGesture)   # the last-resort check is separate


def test_impossible_blend_is_a_typed_error():
    rng = np.random.default_rng(5)
    lim = _limits(4, vel=2.0, acc=10.0)
    motions = _motions(2, 4, rng, amp=1.5)
    plan = _plan(motions, lim)
    lim_far = replace(lim, rest=np.full(4, 2.4))           # rest far from every gesture
    with pytest.raises(InfeasibleBlend):
        compose(plan, motions, lim_far, ComposeParams(max_blend_s=0.3))


def test_keyframe_motion_plays_raw_clip_at_nominal_speed():
    rng = np.random.default_rng(6)
    q = synthetic_keyframes(np.zeros(3), rng.uniform(-0.5, 0.5, 3), 1.2, 30.0, 0.5)
    m = KeyframeMotion(q, 30.0, 0.5, "raw")
    assert m.nominal_duration_s == pytest.approx(1.2)
    t = np.arange(len(q)) / 30.0
    qq, qd, _ = m.sample(t, 1.2)
    np.testing.assert_allclose(qq, q, atol=1e-12)          # interpolates the keyframes
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)


def test_compose_is_deterministic():
    rng = np.random.default_rng(8)
    lim = _limits()
    motions = _motions(3, 4, rng)
    plan = _plan(motions, lim, gap_s=0.0)
    a, b = compose(plan, motions, lim), compose(plan, motions, lim)
    assert np.array_equal(a.trajectory.q, b.trajectory.q)
    assert a.plan == b.plan


def test_handover_time_comes_from_the_windows_before_any_delay():
    """A hand-over that needs more time than the gap is first taken from the
    retraction of one gesture and the preparation of the next (never past a stroke);
    only what the windows cannot give becomes a delay."""
    rng = np.random.default_rng(11)
    lim = _limits()
    motions = _motions(4, 4, rng)
    plan = _plan(motions, lim)
    comp = compose(plan, motions, lim)
    strict = compose(plan, motions, lim, ComposeParams(max_trim_fraction=0.0))
    assert all(b.delay_s > 0 for b in strict.blends if b.kind == "handover")   # every hand-over needs time
    assert comp.plan.total_delay_s < 0.6 * strict.plan.total_delay_s          # mostly found in the windows
    for g, w in zip(comp.plan.gestures, comp.windows):
        assert w[0] <= g.peak_s <= w[1]                                       # the stroke is always played
    assert comp.report.ok
