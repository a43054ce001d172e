"""PAM / HbS (Eq. 11-13), the consensus reference, Table 2's two averages, jerk (Eq. 14)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion import InputError
from wavesync_motion.checks.metrics import (
    ScenarioScores,
    consensus,
    energy_prominence,
    event_weighted,
    hbs,
    jerk,
    jerk_summary,
    pam,
    scenario_average,
    scenario_scores,
    to_final_timeline,
)

# ----------------------------------------------------------------- consensus

def test_consensus_trims_one_press_from_each_end_of_ten():
    presses = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 9.0]      # one annotator pressed late
    assert consensus(presses) == pytest.approx(np.mean(presses[1:9]))
    assert consensus(presses, trim=0.0) == pytest.approx(np.mean(presses))
    assert consensus(presses, trim=0.2) == pytest.approx(np.mean(sorted(presses)[2:8]))


def test_consensus_matches_scipy_trim_mean():
    from scipy.stats import trim_mean

    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 7, 10, 13):
        x = rng.normal(2.0, 0.3, n)
        for trim in (0.0, 0.1, 0.25, 0.4):
            assert consensus(x, trim) == pytest.approx(trim_mean(x, trim))


@pytest.mark.parametrize("times, trim", [([], 0.1), ([1.0, math.nan], 0.1), ([1.0], 0.5), ([1.0], -0.1)])
def test_consensus_rejects_bad_input(times, trim):
    with pytest.raises(InputError):
        consensus(times, trim)


# ----------------------------------------------------------------- PAM / HbS

def test_pam_and_hbs_by_hand():
    d = pam([1.0, 2.5, 4.0], [1.2, 2.0, 6.0])
    np.testing.assert_allclose(d, [0.2, 0.5, 2.0])
    np.testing.assert_allclose(hbs(d), [0.8, 0.5, 0.0])               # tau = 1 s, 2 s clamps to 0
    np.testing.assert_allclose(hbs(d, tau_s=4.0), [0.95, 0.875, 0.5])


def test_clamping_is_per_event_before_averaging():
    s = scenario_scores("X", [0.0, 0.0], [0.5, 2.5])                   # PAM 0.5 s and 2.5 s
    assert s.mean_pam_s == pytest.approx(1.5)
    assert s.hbs == pytest.approx((0.5 + 0.0) / 2)                     # 0.25
    assert 1.0 - min(s.mean_pam_s, 1.0) == pytest.approx(0.0)          # the naive form would say 0
    assert s.hbs != pytest.approx(max(0.0, 1.0 - s.mean_pam_s))


def test_hbs_equals_one_minus_pam_when_no_event_exceeds_tau():
    s = scenario_scores("X", [0.1, 0.4, 0.9], [0.0, 0.0, 0.0])
    assert s.hbs == pytest.approx(1.0 - s.mean_pam_s)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 5.0), min_size=1, max_size=12), st.floats(0.1, 3.0))
def test_hbs_bounded_and_monotone(d, tau):
    h = hbs(np.array(d), tau)
    assert np.all((h >= 0) & (h <= 1))
    order = np.argsort(d)
    assert np.all(np.diff(h[order]) <= 1e-12)
    # the clamped mean is never below the naive 1 - mean(PAM)/tau
    assert h.mean() >= 1.0 - np.mean(d) / tau - 1e-12


def test_pam_rejects_mismatched_shapes_and_bad_tau():
    with pytest.raises(InputError):
        pam([1.0, 2.0], [1.0])
    with pytest.raises(InputError):
        hbs([0.1], tau_s=0.0)
    with pytest.raises(InputError):
        hbs([-0.1])


def _paper_table2() -> list[ScenarioScores]:
    # Per-scenario rows of the paper's Table 2 (mean PAM, median PAM, HbS) are
    # summaries; build scenarios whose event lists reproduce the two averages the
    # paper reports from its row values: the scenario average weighs S5 (1 event)
    # like S2 (4 events).
    rows = {"S1": 0.233, "S2": 0.113, "S3": 0.534, "S4": 0.319, "S5": 0.337}
    n = {"S1": 3, "S2": 4, "S3": 3, "S4": 3, "S5": 1}
    out = []
    for name, h in rows.items():
        d = np.full(n[name], 1.0 - h)                                   # every event at PAM = 1 - HbS < tau
        out.append(ScenarioScores(name, d, hbs(d)))
    return out


def test_event_weighted_differs_from_scenario_average_as_in_table2():
    scores = _paper_table2()
    avg, pooled = scenario_average(scores), event_weighted(scores)
    assert avg["events"] == pooled["events"] == 14
    assert avg["hbs"] == pytest.approx(0.3072, abs=1e-4)               # paper: 0.307
    assert pooled["hbs"] == pytest.approx(0.2891, abs=1e-4)            # paper: 0.289
    assert pooled["hbs"] == pytest.approx(sum(s.n_events * s.hbs for s in scores) / 14)


def test_scenario_average_of_medians_and_pooled_median_by_hand():
    a = scenario_scores("A", [0.0, 0.0, 0.0], [0.1, 0.2, 0.9])           # median 0.2
    b = scenario_scores("B", [0.0], [2.0])                               # median 2.0, HbS 0
    avg, pooled = scenario_average([a, b]), event_weighted([a, b])
    assert avg["median_pam_ms"] == pytest.approx(1e3 * (0.2 + 2.0) / 2)
    assert avg["mean_pam_ms"] == pytest.approx(1e3 * (0.4 + 2.0) / 2)
    assert pooled["median_pam_ms"] == pytest.approx(1e3 * np.median([0.1, 0.2, 0.9, 2.0]))
    assert avg["hbs"] == pytest.approx(((0.9 + 0.8 + 0.1) / 3 + 0.0) / 2)
    assert pooled["hbs"] == pytest.approx((0.9 + 0.8 + 0.1 + 0.0) / 4)
    assert a.to_json()["events"] == 3


def test_to_final_timeline_shifts_by_pauses_before():
    orig = [0.0, 0.5, 1.0, 1.5]
    final = [0.0, 0.5, 1.3, 1.8]                                         # 0.3 s pause before word 2
    np.testing.assert_allclose(to_final_timeline(np.array([-0.1, 0.2, 0.99, 1.0, 1.7]), orig, final),
                               [-0.1, 0.2, 0.99, 1.3, 2.0])
    assert to_final_timeline(1.2, orig, final) == pytest.approx(1.5)


# ----------------------------------------------------------------- jerk

@pytest.mark.parametrize("rate", [100.0, 37.0])
def test_jerk_of_a_quartic_is_exact_everywhere(rate):
    t = np.arange(0.0, 2.0, 1.0 / rate)
    c = np.array([[0.1, -0.3], [0.5, 0.2], [-1.0, 0.7], [2.0, -0.4], [0.3, 1.1]])   # q = sum c_k t^k
    q = sum(c[k] * t[:, None] ** k for k in range(5))
    d3 = 6 * c[3] + 24 * c[4] * t[:, None]
    np.testing.assert_allclose(jerk(t, q), np.linalg.norm(d3, axis=1), rtol=1e-6, atol=1e-6)


def test_jerk_exact_for_cubic_on_nonuniform_samples():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.005, 0.02, 200))
    q = 4.0 * t ** 3 - t                                                 # q''' = 24
    np.testing.assert_allclose(jerk(t, q), 24.0, rtol=1e-5)


def test_jerk_second_order_convergence_on_a_sine():
    errs = []
    for rate in (100.0, 200.0):
        t = np.arange(0.0, 1.0, 1.0 / rate)
        q = np.column_stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)])
        exact = (2 * np.pi) ** 3                                          # ||(-cos, sin)|| * w^3
        errs.append(np.max(np.abs(jerk(t, q)[2:-2] - exact)))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.1)
    assert errs[1] / (2 * np.pi) ** 3 < 1e-3


def test_jerk_summary_of_constant_jerk():
    t = np.linspace(0.0, 1.0, 101)
    s = jerk_summary(t, np.column_stack([t ** 3, 2 * t ** 3]))          # J = 6 * sqrt(5)
    assert s.rms == pytest.approx(6 * math.sqrt(5), rel=1e-6)
    assert s.peak == pytest.approx(6 * math.sqrt(5), rel=1e-6)


def test_jerk_rejects_bad_input():
    with pytest.raises(InputError):
        jerk(np.arange(4.0), np.zeros((4, 2)))
    with pytest.raises(InputError):
        jerk(np.array([0.0, 1.0, 1.0, 2.0, 3.0]), np.zeros((5, 1)))
    with pytest.raises(InputError):
        jerk(np.arange(6.0), np.zeros((5, 1)))


# ----------------------------------------------------------------- acoustics

def test_energy_prominence_finds_the_loud_burst():
    sr = 16000
    t = np.arange(int(1.0 * sr)) / sr
    audio = 0.05 * np.sin(2 * np.pi * 200 * t)
    audio[(t > 0.60) & (t < 0.62)] *= 10                                  # burst at 0.61 s
    assert energy_prominence(audio, sr, 0.4, 0.9) == pytest.approx(0.61, abs=0.01)
    assert energy_prominence(audio, sr, 0.1, 0.3) != pytest.approx(0.61, abs=0.05)
    assert energy_prominence(audio, sr, 0.3001, 0.3002) == pytest.approx(0.30015)
