"""Pauses on the speech timeline: shifts, sample rounding, merging."""
from __future__ import annotations

import numpy as np
import pytest

from wavesync_motion import InputError
from wavesync_motion.planning.timeline import Pause, merge_pauses, pause_per_word, pause_samples, word_shifts


def test_a_pause_moves_its_word_and_every_later_one():
    np.testing.assert_array_equal(word_shifts(4, [Pause(1, 0.25)]), [0.0, 0.25, 0.25, 0.25])
    np.testing.assert_allclose(word_shifts(4, [(1, 0.25), (3, 0.5), (1, 0.25)]), [0.0, 0.5, 0.5, 1.0])
    np.testing.assert_array_equal(word_shifts(3, []), np.zeros(3))
    np.testing.assert_array_equal(word_shifts(0, []), np.zeros(0))


def test_with_a_sample_rate_each_word_moves_by_whole_samples():
    sr = 100
    assert pause_samples(2, [(0, 0.004), (0, 0.004), (1, 0.0149)], sr).tolist() == [1, 1]
    np.testing.assert_allclose(word_shifts(2, [(0, 0.004), (0, 0.004), (1, 0.0149)], sr), [0.01, 0.02])
    np.testing.assert_allclose(pause_per_word(2, [(0, 0.004), (0, 0.004)]), [0.008, 0.0])


@pytest.mark.parametrize("bad", [[(3, 0.1)], [(-1, 0.1)]])
def test_word_indices_are_checked(bad):
    with pytest.raises(InputError, match="word index"):
        word_shifts(3, bad)


def test_merged_pauses_are_sorted_and_add_up_per_word():
    pauses, total = merge_pauses([Pause(0, 0.1)], [Pause(2, 0.2), Pause(5, 0.3)], [(2, 0.05)])
    assert pauses == (Pause(0, 0.1), Pause(2, pytest.approx(0.25)), Pause(5, 0.3))
    assert total == pytest.approx(0.65)
    assert merge_pauses() == ((), 0.0)
