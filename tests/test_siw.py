"""SIW (Eq. 2-3): closed forms and brute force."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion import InputError
from wavesync_motion.outputs.plots import plot_siw
from wavesync_motion.planning.siw import (
    DEFAULT_SIGMA_S,
    SIW,
    peaks,
    segment_contribution,
    siw,
    wave_scale,
    word_centers,
)


def brute(t, c, w, sigma):
    return (np.asarray(w)[None, :] * np.exp(-0.5 * ((t[:, None] - np.asarray(c)[None, :]) / sigma) ** 2)).sum(1)


def test_single_word_is_a_unit_gaussian():
    t = np.linspace(-1, 1, 2001)
    s = siw(t, [0.0], [0.4], sigma=0.2)
    np.testing.assert_allclose(s, np.exp(-0.5 * (t / 0.2) ** 2), atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 8), st.floats(0.01, 1)), min_size=1, max_size=25),
       st.floats(0.03, 0.3))
def test_matches_brute_force_and_is_normalized(words, sigma):
    c = np.array([x for x, _ in words])
    w = np.array([a for _, a in words])
    t = np.linspace(-1, 9, 4001)
    raw = brute(t, c, w, sigma)
    scale = wave_scale(c, w, sigma)
    assert scale >= raw.max() - 1e-9  # the continuous maximum is at least the sampled one
    assert scale <= raw.max() * (1 + 1e-3) + 1e-9  # and the grid is fine enough to nearly reach it
    s = siw(t, c, w, sigma)
    np.testing.assert_allclose(s, raw / scale, atol=1e-7)
    assert s.min() >= 0 and s.max() <= 1 + 1e-9


def test_peaks_match_grid_maxima():
    rng = np.random.default_rng(3)
    c = np.sort(rng.uniform(0, 6, 18))
    w = rng.uniform(0.1, 1, 18)
    t = np.linspace(-1, 7, 800001)
    raw = brute(t, c, w, DEFAULT_SIGMA_S)
    interior = np.flatnonzero((raw[1:-1] > raw[:-2]) & (raw[1:-1] >= raw[2:])) + 1
    ps = peaks(c, w)
    assert len(ps) == len(interior)
    np.testing.assert_allclose([p.time_s for p in ps], t[interior], atol=2e-5)
    assert max(p.value for p in ps) == pytest.approx(1.0)


def test_segment_contributions_sum_to_the_wave():
    c = np.array([0.2, 0.5, 0.9, 1.3, 1.6])
    w = np.array([1.0, 0.3, 0.8, 0.2, 0.6])
    seg = np.array([0, 0, 1, 1, 2])
    t = np.linspace(0, 2, 501)
    total = sum(segment_contribution(t, c, w, seg, j) for j in range(3))
    np.testing.assert_allclose(total, siw(t, c, w), atol=1e-12)
    wave = SIW.build(c, w, seg)
    p1 = wave.segment_peak(1)
    assert p1.word_index == 2 and p1.time_s == pytest.approx(0.9, abs=0.02)
    assert wave.segment_peak(1).value <= 1.0


def test_equal_peaks_separate_only_beyond_two_sigma():
    sigma = 0.1
    assert len(peaks([0.0, 0.25], [1, 1], sigma)) == 2  # d > 2 sigma
    assert len(peaks([0.0, 0.15], [1, 1], sigma)) == 1  # d < 2 sigma: one merged peak


def test_centres_and_bad_input():
    np.testing.assert_allclose(word_centers([0, 1], [0.5, 2]), [0.25, 1.5])
    with pytest.raises(InputError):
        siw(np.zeros(3), [0, 1], [1], 0.1)
    with pytest.raises(InputError):
        siw(np.zeros(3), [0, 1], [1, 1], 0.0)
    assert np.all(siw(np.linspace(0, 1, 5), [0.5], [0.0]) == 0)
    assert peaks([], []) == ()


def test_long_dialogue_is_fast_and_consistent():
    rng = np.random.default_rng(0)
    c = np.cumsum(rng.uniform(0.2, 0.5, 1800))
    w = rng.uniform(0, 1, 1800)
    wave = SIW.build(c, w)
    t = np.linspace(0, c[-1] + 1, 20000)
    s = wave(t)
    assert s.max() <= 1 + 1e-9 and s.max() > 0.95
    k = rng.integers(0, 20000, 50)
    np.testing.assert_allclose(s[k], brute(t[k], c, w, DEFAULT_SIGMA_S) / wave.scale, atol=1e-7)


def test_plot_writes_png(tmp_path):
    wave = SIW.build([0.2, 0.6, 1.1], [1.0, 0.4, 0.7], [0, 0, 1])
    out = tmp_path / "siw.png"
    plot_siw(out, wave, ["Hello", "everyone", "welcome"], emphasized=[0, 2])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
