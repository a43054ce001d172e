"""Tests of wavesync_motion.gestures.style: coverage, ranges, ordering, seeding, limit capping."""
from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion import InputError
from wavesync_motion.gestures.dmp import DMP
from wavesync_motion.gestures.style import (
    EMOTION_ALIASES,
    EMOTION_RANGES,
    Style,
    StyleRanges,
    cap_style_to_limits,
    known_emotions,
    resolve_emotion,
    style_for_emotion,
)
from wavesync_motion.robot_model.joint_limits import position_report

#: Every ``emotion`` value of the paper's scene files (scenarios s1-s5) and the common emotion names.
SCENE_EMOTIONS = ["confident", "friendly", "happy", "neutral", "serious", "surprised", "thinking"]
ISSUE_EMOTIONS = ["neutral", "serious", "friendly", "happy", "confident", "surprised", "excited", "sad",
                  "calm", "concerned", "warning", "stern", "thoughtful"]
FIELDS = ("amplitude", "tempo", "anticipation", "offset", "perturbation")


def _clip(n_joints: int = 8, duration_s: float = 2.0, fps: float = 50.0):
    t = np.arange(int(duration_s * fps) + 1) / fps
    rng = np.random.default_rng(5)
    env = np.sin(np.pi * t / duration_s) ** 2
    beat = np.sin(2 * np.pi * t / duration_s * 2) * env
    return rng.uniform(-0.3, 0.3, n_joints) + np.outer(env, rng.uniform(-0.5, 0.5, n_joints)) \
        + np.outer(beat, rng.uniform(-0.2, 0.2, n_joints)), 1.0 / fps


@pytest.mark.parametrize("emotion", sorted(set(SCENE_EMOTIONS + ISSUE_EMOTIONS)))
def test_every_required_emotion_is_known(emotion, caplog):
    with caplog.at_level(logging.WARNING, logger="wavesync_motion.gestures.style"):
        key = resolve_emotion(emotion)
    assert key in EMOTION_RANGES and not caplog.records
    assert emotion in known_emotions()


def test_aliases_point_to_table_entries():
    assert set(EMOTION_ALIASES.values()) <= set(EMOTION_RANGES)
    assert resolve_emotion("  Happy ") == "happy"
    assert resolve_emotion("thinking") == "thoughtful"


def test_unknown_emotion_falls_back_to_neutral_with_warning(caplog):
    with caplog.at_level(logging.WARNING, logger="wavesync_motion.gestures.style"):
        style = style_for_emotion("flabbergasted", seed=3)
    assert style.emotion == "neutral"
    assert any("flabbergasted" in r.getMessage() for r in caplog.records)
    assert resolve_emotion(None) == "neutral"


@settings(max_examples=60, deadline=None)
@given(emotion=st.sampled_from(sorted(EMOTION_RANGES)), seed=st.integers(0, 2 ** 32 - 1))
def test_drawn_styles_lie_in_their_ranges(emotion, seed):
    style = style_for_emotion(emotion, seed)
    ranges = EMOTION_RANGES[emotion]
    for name in FIELDS:
        lo, hi = getattr(ranges, name)
        assert lo <= getattr(style, name) <= hi
    assert style.tau == pytest.approx(1.0 / style.tempo)
    assert style == style_for_emotion(emotion, seed)


def test_midpoints_without_variation():
    style = style_for_emotion("happy", seed=9, vary=False)
    for name in FIELDS:
        assert getattr(style, name) == pytest.approx(EMOTION_RANGES["happy"].midpoint(name))


def test_ranges_follow_the_papers_spirit():
    r = EMOTION_RANGES
    neutral = r["neutral"]
    for name in ("neutral", "serious"):
        assert abs(r[name].midpoint("amplitude") - 1.0) <= 0.1
        assert abs(r[name].midpoint("tempo") - 1.0) <= 0.1
    for name in ("happy", "confident", "surprised", "excited"):
        assert r[name].amplitude[0] > neutral.amplitude[1]
        assert r[name].tempo[0] > neutral.tempo[1] - 1e-12
        assert r[name].offset[0] > 0
    for name in ("sad",):
        assert r[name].amplitude[1] < neutral.amplitude[0]
        assert r[name].tempo[1] < neutral.tempo[0]
        assert r[name].offset[1] < 0
    assert r["excited"].amplitude[1] <= 1.5 and r["sad"].amplitude[0] >= 0.5  # keep gestures recognizable


def test_same_seed_same_motion_different_seed_different_motion():
    Y, dt = _clip()
    dmp = DMP.fit(Y, dt)
    direction = np.ones(dmp.n_dims)

    def motion(seed):
        style = style_for_emotion("friendly", seed)
        return dmp.rollout(rate_hz=100, tau=style.tau, modulation=style.modulation(dmp, direction, 0.4)).q

    a, b, c = motion(11), motion(11), motion(12)
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.allclose(a, c)


def test_modulation_without_direction_drops_offset():
    Y, dt = _clip()
    dmp = DMP.fit(Y, dt)
    mod = style_for_emotion("happy", 1).modulation(dmp)
    assert mod.offset == 0.0 and mod.weight_noise is not None


def test_cap_style_to_limits(caplog):
    Y, dt = _clip()
    dmp = DMP.fit(Y, dt)
    lower, upper = Y.min(axis=0) - 0.03, Y.max(axis=0) + 0.03
    style = style_for_emotion("excited", 2)
    direction = np.zeros(dmp.n_dims)
    direction[0] = 1.0
    nominal_q = dmp.rollout(rate_hz=100, tau=style.tau, modulation=style.modulation(dmp, direction, 0.5)).q
    assert not position_report(nominal_q, lower, upper).ok  # a 1.3x excursion leaves a 3 cm margin
    with caplog.at_level(logging.INFO, logger="wavesync_motion.gestures.style"):   # logged (info), not silent
        capped = cap_style_to_limits(style, dmp, lower, upper, direction=direction, label="wave")
    assert capped.amplitude < style.amplitude and "wave" in caplog.text
    assert 0 < capped.offset < style.offset  # the offset alone left the 3 cm margin on joint 0
    q = dmp.rollout(rate_hz=100, tau=capped.tau, modulation=capped.modulation(dmp, direction, 0.5)).q
    assert position_report(q, lower, upper).ok
    wide = cap_style_to_limits(style, dmp, lower - 1, upper + 1, direction=direction)
    assert wide == style


def test_style_validates():
    with pytest.raises(InputError, match="tempo"):
        Style("neutral", 1.0, 0.0, 0.0, 0.0, 0.0, 0)
    with pytest.raises(InputError, match="seed"):
        style_for_emotion("happy", seed=-1)


@pytest.mark.parametrize("emotion", sorted(EMOTION_RANGES))
def test_every_capped_style_stays_within_limits_at_any_tempo(emotion):
    Y, dt = _clip()
    dmp = DMP.fit(Y, dt)
    lower, upper = Y.min(axis=0) - 0.05, Y.max(axis=0) + 0.05
    direction = np.linspace(-1.0, 1.0, dmp.n_dims)
    for seed in range(3):
        style = cap_style_to_limits(style_for_emotion(emotion, seed), dmp, lower, upper,
                                    direction=direction, stroke_phase=0.45)
        mod = style.modulation(dmp, direction, 0.45)
        for tau in (style.tau, style.tau * 2 / 3):
            assert position_report(dmp.rollout(rate_hz=100, tau=tau, modulation=mod).q, lower, upper).ok


@pytest.mark.parametrize("ranges, field", [
    (((1.0, 0.9), (1, 1), (0, 0), (0, 0), (0, 0)), "amplitude"),
    (((-0.1, 1), (1, 1), (0, 0), (0, 0), (0, 0)), "amplitude"),
    (((1, 1), (0, 1), (0, 0), (0, 0), (0, 0)), "tempo"),
    (((1, 1), (1, 1), (0, 0), (0, float("nan")), (0, 0)), "offset"),
])
def test_style_ranges_raise_input_error(ranges, field):
    with pytest.raises(InputError) as err:
        StyleRanges(*ranges)
    assert err.value.source == "style ranges" and err.value.field == field
