"""Tests of the wavefront scheduler: closed forms against brute force, invariants
over random dialogues (hypothesis), ablation semantics, input validation."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import trapezoid

from wavesync_motion._errors import InputError
from wavesync_motion.outputs.plots import plot_pulses
from wavesync_motion.planning.pulses import crossover_height, crossover_time, min_peak_gap, overlap_objective, pulse
from wavesync_motion.planning.schedule_types import GestureRequest, Plan, SchedulerParams
from wavesync_motion.planning.wavefront import Word, schedule

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
pytestmark = pytest.mark.numerics

TOL_S = 1e-7  # numerical slack of the invariant checks in [s]


# --------------------------------------------------------------------------- random dialogues

@st.composite
def dialogues(draw, max_segments: int = 10):
    """A random dialogue: words with timings/weights/segments and gestures on some segments."""
    n_seg = draw(st.integers(1, max_segments))
    words: list[Word] = []
    seg_words: list[list[int]] = []
    t = draw(st.floats(0.0, 1.0))
    for s in range(n_seg):
        idx = []
        for _ in range(draw(st.integers(1, 5))):
            dur = draw(st.floats(0.08, 0.5))
            stress = draw(st.one_of(st.none(), st.floats(0.0, 1.0)))
            words.append(Word(t, t + dur, draw(st.floats(0.0, 1.0)), s,
                              None if stress is None else t + stress * dur))
            idx.append(len(words) - 1)
            t += dur + draw(st.sampled_from([0.0, 0.0, 0.02, 0.1]))
        seg_words.append(idx)
        t += draw(st.sampled_from([0.0, 0.05, 0.3]))
    gestures = []
    for s in range(n_seg):
        if draw(st.integers(0, 4)) == 0 and n_seg > 1:  # ~80% of segments gesture
            continue
        d0 = draw(st.floats(0.4, 3.0))
        kind = draw(st.sampled_from(["word", "span", "none"]))
        ws = seg_words[s]
        if kind == "word":
            i = draw(st.sampled_from(ws))
            tw = (i, i)
        elif kind == "span":
            a = draw(st.sampled_from(ws))
            b = draw(st.sampled_from([w for w in ws if w >= a]))
            tw = (a, b)
        else:
            tw = None
        gestures.append(GestureRequest(
            segment=s, nominal_duration_s=d0, stroke_phase=draw(st.floats(0.15, 0.85)),
            topp_min_duration_s=draw(st.floats(0.0, 1.2)) * d0, target_words=tw, label=f"g{s}"))
    params = SchedulerParams(
        rho_D=draw(st.floats(0.3, 1.0)), rho_C=draw(st.floats(0.2, 0.95)),
        sigma_s=draw(st.floats(0.05, 0.3)), stroke_lead_s=draw(st.sampled_from([0.0, 0.05, -0.03])),
        alignment=draw(st.sampled_from(["stroke", "stroke", "stroke", "overlap"])),
        mode=draw(st.sampled_from(["full", "full", "full", "no_siw", "no_dmp"])))
    return words, gestures, params


def original_targets(words, gestures, params):
    """Targets in the original timeline, as a no-gesture-conflict schedule reports them."""
    solo = [schedule(words, [g], params).gestures[0].target_s for g in gestures]
    return np.array(solo)


def check_windows(plan: Plan, within_support: bool) -> None:
    x = np.array([[g.crossover_in_s, g.crossover_out_s] for g in plan.gestures]).ravel()
    assert np.all(np.diff(x) >= -1e-12), "crossover windows must be ordered and disjoint"
    if within_support:
        for g in plan.gestures:
            assert g.start_s - 1e-9 <= g.crossover_in_s <= g.peak_s + 1e-9
            assert g.peak_s - 1e-9 <= g.crossover_out_s <= g.end_s + 1e-9


def check_plan(words, gestures, params, plan: Plan) -> None:
    k = math.sqrt(1.0 - params.rho_C)
    gs = plan.gestures
    n = len(gs)
    assert n == len(gestures)
    d0 = np.array([g.nominal_duration_s for g in gestures])
    dt = np.array([g.topp_min_duration_s for g in gestures])
    if params.mode == "no_dmp":
        lo = up = d0
    else:
        lo, up = np.maximum(params.rho_D * d0, dt), np.maximum(d0, dt)
    dur = np.array([g.duration_s for g in gs])
    peaks = np.array([g.peak_s for g in gs])
    delays = np.array([g.delay_s for g in gs])
    # durations within [L_j, D0_j] (D_TOPP_j if the clip itself is too fast)
    assert np.all(dur >= lo - 1e-12) and np.all(dur <= up + 1e-12)
    assert np.allclose([g.lower_bound_s for g in gs], lo)
    assert np.allclose([g.tau for g in gs], dur / d0)
    # delays >= 0, first gesture never delayed
    assert np.all(delays >= 0) and (n == 0 or delays[0] == 0)
    for j in range(1, n):
        a, b = gs[j - 1], gs[j]
        need = k * (a.fall_s + b.rise_s)
        gap = b.peak_s - a.peak_s
        # every consecutive crossover valid (Eq. 8), height check too
        assert gap >= need - TOL_S
        assert crossover_height(a.peak_s, a.fall_s, b.peak_s, b.rise_s) <= params.rho_C + 1e-6
        if b.delay_s > 0:
            # delay only once compression is exhausted, and minimal: 1 ms less breaks Eq. 8
            assert b.duration_s == pytest.approx(lo[j], abs=1e-12)
            assert gap - 1e-3 < k * (a.fall_s + params_phi(b) * lo[j])
        elif b.duration_s < up[j] - 1e-9:
            # compressed to the *largest* duration that satisfies the crossover
            longer = min(up[j], b.duration_s + 1e-3)
            assert gap < k * (a.fall_s + params_phi(b) * longer) + 1e-9
    # peaks strictly increasing
    assert np.all(np.diff(peaks) > 0)
    # windows ordered, disjoint, inside each gesture's support
    check_windows(plan, within_support=True)
    # each delay shifts all later gestures and words by the same amount
    cum = np.cumsum(delays)
    t0 = original_targets(words, gestures, params)
    assert np.allclose(np.array([g.target_s for g in gs]) - t0, cum, atol=1e-9)
    if params.alignment == "stroke" and params.mode in ("full", "no_dmp"):
        assert np.allclose(peaks, np.array([g.target_s for g in gs]) - params.stroke_lead_s, atol=1e-9)
    shift = np.zeros(len(words))
    for pz in plan.pauses:
        shift[pz.word_index:] += pz.delay_s
    got = np.array([w.start_s - w0.start_s for w, w0 in zip(plan.words, words)])
    assert np.allclose(got, shift, atol=1e-9)
    assert plan.total_delay_s == pytest.approx(delays.sum())
    for pz in plan.pauses:            # a pause sits at the first word of the delayed gesture's segment
        seg = words[pz.word_index].segment
        assert pz.word_index == 0 or words[pz.word_index - 1].segment < seg
        assert any(g.segment == seg and g.delay_s == pz.delay_s for g in gs)


def params_phi(g) -> float:
    return g.stroke_phase


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(dialogues())
def test_random_dialogues_invariants(case):
    words, gestures, params = case
    plan = schedule(words, gestures, params)
    check_plan(words, gestures, params, plan)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(dialogues())
def test_no_wavefront_keeps_durations_and_orders_windows(case):
    words, gestures, params = case
    p = SchedulerParams(rho_D=params.rho_D, rho_C=params.rho_C, sigma_s=params.sigma_s,
                        alignment=params.alignment, mode="no_wavefront")
    plan = schedule(words, gestures, p)
    assert plan.total_delay_s == 0 and not plan.pauses
    for g, r in zip(plan.gestures, gestures):
        assert g.duration_s == max(r.nominal_duration_s, r.topp_min_duration_s)
    check_windows(plan, within_support=False)


# --------------------------------------------------------------------------- closed forms vs brute force

def _brute_crossover(pa, wla, wra, pb, wlb, wrb, h=1e-5):
    t = np.arange(pa, pb + h, h)
    fa = pulse(t, pa, wla + wra, wla / (wla + wra))
    fb = pulse(t, pb, wlb + wrb, wlb / (wlb + wrb))
    i = int(np.argmin(np.abs(fa - fb) + 1e3 * ((fa <= 0) & (fb <= 0))))
    return t[i], fb[i]


@settings(max_examples=200, deadline=None)
@given(st.floats(0.3, 3.0), st.floats(0.15, 0.85), st.floats(0.3, 3.0), st.floats(0.15, 0.85),
       st.floats(0.0, 1.0))
def test_crossover_closed_form_against_dense_sampling(da, phia, db, phib, frac):
    wla, wra, wlb, wrb = phia * da, (1 - phia) * da, phib * db, (1 - phib) * db
    pa = 1.0
    pb = pa + 1e-3 + frac * (wra + wlb - 2e-3)          # overlapping pulses, peaks in order
    tx, hx = _brute_crossover(pa, wla, wra, pb, wlb, wrb)
    assert crossover_time(pa, wra, pb, wlb) == pytest.approx(tx, abs=1e-3)
    assert crossover_height(pa, wra, pb, wlb) == pytest.approx(hx, abs=1e-3)
    assert pa <= crossover_time(pa, wra, pb, wlb) <= pb


@settings(max_examples=60, deadline=None)
@given(st.floats(0.3, 3.0), st.floats(0.15, 0.85), st.floats(0.3, 3.0), st.floats(0.15, 0.85),
       st.floats(0.2, 0.95))
def test_min_gap_closed_form_against_brute_force_delay(da, phia, db, phib, rho_c):
    """Smallest delay of pulse b (starting on top of a) found by dense search, vs the closed form."""
    wla, wra, wlb, wrb = phia * da, (1 - phia) * da, phib * db, (1 - phib) * db
    pa = 0.0
    need = min_peak_gap(wra, wlb, rho_c)
    # brute force on a 0.2 ms grid of delays around the answer, heights by dense sampling
    deltas = np.arange(max(1e-3, need - 5e-3), need + 5e-3, 2e-4)
    ok = []
    for d in deltas:
        _, hx = _brute_crossover(pa, wla, wra, pa + d, wlb, wrb, h=2e-5)
        ok.append(hx <= rho_c)
    ok = np.array(ok)
    assert ok[-1] and not ok[0]
    first_ok = deltas[int(np.argmax(ok))]
    assert first_ok == pytest.approx(need, abs=1e-3)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 2.0), st.floats(0.05, 1.0)), min_size=1, max_size=5),
       st.floats(0.8, 2.8), st.floats(0.2, 0.8), st.floats(0.08, 0.25))
def test_overlap_objective_and_argmax_against_numeric_integration(cw, dur, phi, sigma):
    c = np.array([x[0] for x in cw])
    a = np.array([x[1] for x in cw])
    # closed-form objective vs dense trapezoid integration
    h = 5e-4
    t = np.arange(c.min() - dur - 1.0, c.max() + dur + 1.0, h)
    s = np.exp(-0.5 * ((t[:, None] - c[None, :]) / sigma) ** 2) @ a
    peaks = np.linspace(c.min() - 0.5, c.max() + 0.5, 7)
    num = np.array([trapezoid(pulse(t, p, dur, phi) * s, t) for p in peaks])
    assert np.allclose(overlap_objective(peaks, dur, phi, c, a, sigma), num, rtol=1e-4, atol=1e-6)
    # the scheduler's Eq. 6 argmax vs a brute-force 1 ms search over t_start
    words = [Word(ci - 0.01, ci + 0.01, ai, 0) for ci, ai in sorted(zip(c, a))]
    plan = schedule(words, [GestureRequest(0, dur, phi, 0.0, None)],
                    SchedulerParams(alignment="overlap", sigma_s=sigma))
    cs = np.array([w.centre_s for w in words])
    als = np.array([w.alpha for w in words])
    grid = np.arange(cs.min() - dur, cs.max() + dur, 1e-3)
    f = overlap_objective(grid, dur, phi, cs, als, sigma)
    best = grid[int(np.argmax(f))]
    got = plan.gestures[0].peak_s
    f_got = overlap_objective(np.array([got]), dur, phi, cs, als, sigma)[0]
    # the grid's local maxima that tie with the global one (to 1e-6 relative): with
    # two near-equal words, either is the argmax (they differ below the optimizer's
    # tolerance); otherwise the scheduler must find the unique one to 1 ms
    interior = (f[1:-1] >= f[:-2]) & (f[1:-1] >= f[2:])
    maxima = grid[1:-1][interior & (f[1:-1] >= f.max() * (1 - 1e-6))]
    assert np.min(np.abs(maxima - got)) <= 1e-3 + 1e-9
    assert f_got >= f.max() * (1 - 1e-6)
    if np.ptp(maxima) <= 2e-3:                          # a unique maximum
        assert abs(got - best) <= 1e-3
        assert f_got >= f.max() - 1e-12


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 3.0), st.floats(0.05, 1.0)), min_size=1, max_size=6),
       st.floats(0.05, 0.3))
def test_siw_maximum_against_dense_grid(cw, sigma):
    cw = sorted(cw)
    words = [Word(c - 0.02, c + 0.02, a, 0) for c, a in cw]
    plan = schedule(words, [GestureRequest(0, 1.0)], SchedulerParams(sigma_s=sigma))
    c = np.array([w.centre_s for w in words])
    a = np.array([w.alpha for w in words])
    t = np.arange(c.min() - 0.1, c.max() + 0.1, 1e-4)
    s = np.exp(-0.5 * ((t[:, None] - c[None, :]) / sigma) ** 2) @ a
    got = plan.gestures[0].target_s
    s_got = float(np.exp(-0.5 * ((got - c) / sigma) ** 2) @ a)
    assert s_got >= s.max() - 1e-9
    near = t[s >= s.max() - 1e-6]                      # all grid points tied with the maximum
    assert near.min() - 1e-3 <= got <= near.max() + 1e-3


# --------------------------------------------------------------------------- worked cases

def _words(n_seg: int, per: int = 3, dt: float = 0.35) -> list[Word]:
    return [Word(dt * (s * per + k), dt * (s * per + k + 1), [1.0, 0.4, 0.5][k % 3], s)
            for s in range(n_seg) for k in range(per)]


def test_stroke_alignment_puts_peaks_on_targets_and_delays_move_words():
    words = _words(3)
    gs = [GestureRequest(s, 2.5, 0.5, 2.4, (3 * s, 3 * s), f"g{s}") for s in range(3)]
    plan = schedule(words, gs)
    for g, w in zip(plan.gestures, (0, 3, 6)):
        assert g.peak_s == pytest.approx(plan.words[w].stress_s)
        assert g.target_s == g.peak_s
    assert [p.word_index for p in plan.pauses] == [3, 6]
    assert plan.gestures[1].duration_s == 2.4        # D_TOPP dominates rho_D * D0
    assert plan.total_delay_s > 0


def test_stroke_lead_and_explicit_stress():
    words = [Word(0.0, 0.5, 1.0, 0, stress_s=0.1), Word(0.5, 0.9, 0.2, 0)]
    plan = schedule(words, [GestureRequest(0, 1.0, 0.3, 0.0, (0, 0))], SchedulerParams(stroke_lead_s=0.05))
    g = plan.gestures[0]
    assert g.target_s == pytest.approx(0.1) and g.peak_s == pytest.approx(0.05)
    assert g.start_s == pytest.approx(0.05 - 0.3) and g.end_s == pytest.approx(0.05 + 0.7)


def test_phrase_targets_centre_of_span():
    words = [Word(0.0, 0.3, 0.4, 0), Word(0.3, 0.6, 0.9, 0), Word(0.6, 1.0, 1.0, 0)]
    plan = schedule(words, [GestureRequest(0, 1.5, 0.5, 0.0, (1, 2))])
    assert plan.gestures[0].target_s == pytest.approx(0.65)


def test_non_adjacent_pulses_overlap_windows_still_ordered():
    # long - short - long: P_0 and P_2 overlap, the short middle gesture sits between
    words = [Word(0.35 * i, 0.35 * (i + 1), 1.0, i) for i in range(3)]
    gs = [GestureRequest(0, 3.0, 0.5, 0.0, (0, 0)), GestureRequest(1, 0.3, 0.5, 0.0, (1, 1)),
          GestureRequest(2, 3.0, 0.5, 0.0, (2, 2))]
    plan = schedule(words, gs, SchedulerParams(rho_C=0.9, rho_D=1.0))
    g0, g1, g2 = plan.gestures
    assert g0.end_s > g2.start_s                      # the non-adjacent pulses overlap
    check_windows(plan, within_support=True)
    assert g0.crossover_out_s <= g1.crossover_in_s <= g1.crossover_out_s <= g2.crossover_in_s


def test_segments_without_gesture_carry_speech_only():
    words = _words(3)
    plan = schedule(words, [GestureRequest(0, 1.0, 0.5, 0.0, (0, 0)), GestureRequest(2, 1.0, 0.5, 0.0, (6, 6))])
    assert [g.segment for g in plan.gestures] == [0, 2]
    assert len(plan.words) == 9


def test_ablations():
    words = _words(3)
    gs = [GestureRequest(s, 2.0, 0.4, 0.5, (3 * s + 2, 3 * s + 2), f"g{s}") for s in range(3)]
    no_siw = schedule(words, gs, SchedulerParams(mode="no_siw"))
    assert no_siw.gestures[0].start_s == pytest.approx(0.0)   # at the segment's first word
    no_dmp = schedule(words, gs, SchedulerParams(mode="no_dmp"))
    assert all(g.tau == 1.0 for g in no_dmp.gestures)
    nw = schedule(words, gs, SchedulerParams(mode="no_wavefront"))
    assert nw.total_delay_s == 0 and all(g.tau == 1.0 for g in nw.gestures)
    assert np.any(nw.crossover_heights() > nw.params.rho_C)    # conflicts cut over directly
    full = schedule(words, gs)
    assert np.all(full.crossover_heights() <= full.params.rho_C + 1e-9)


def test_overlap_mode_is_pulled_off_the_emphasized_word():
    words = [Word(0.35 * i, 0.35 * (i + 1), a, 0) for i, a in enumerate([1.0, 0.3, 0.8, 0.9])]
    g = GestureRequest(0, 2.0, 0.5, 0.0, (0, 0))
    stroke = schedule(words, [g]).gestures[0]
    ov = schedule(words, [g], SchedulerParams(alignment="overlap")).gestures[0]
    assert stroke.peak_s == pytest.approx(stroke.target_s)
    assert abs(ov.peak_s - ov.target_s) > 0.2


def test_to_json_schema_and_plot(tmp_path):
    words = _words(2)
    plan = schedule(words, [GestureRequest(0, 2.0, 0.5, 0.0, (0, 0), "hello"),
                            GestureRequest(1, 2.0, 0.5, 1.5, None, "welcome")])
    d = plan.to_json(robot="g1", emphasized_words=["Hello", None])
    json.dumps(d, allow_nan=False)
    assert set(d) == {"robot", "mode", "alignment", "rho_D", "rho_C", "sigma_s", "total_delay_s", "gestures"}
    assert set(d["gestures"][0]) == {
        "index", "segment", "label", "emphasized_word", "target_s", "peak_s", "start_s", "end_s",
        "stroke_phase", "nominal_duration_s", "duration_s", "lower_bound_s", "topp_min_duration_s", "tau",
        "crossover_in_s", "crossover_out_s", "delay_s"}
    out = tmp_path / "pulses.png"
    plot_pulses(plan, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_inputs_are_validated_with_named_fields():
    words = _words(2)
    with pytest.raises(InputError, match=r"gestures\[1\]\.segment"):
        schedule(words, [GestureRequest(1, 1.0), GestureRequest(1, 1.0)])
    with pytest.raises(InputError, match=r"target_words"):
        schedule(words, [GestureRequest(0, 1.0, target_words=(3, 3))])
    with pytest.raises(InputError, match=r"stroke_phase"):
        schedule(words, [GestureRequest(0, 1.0, stroke_phase=1.0)])
    with pytest.raises(InputError, match=r"words\[1\]\.stress_s"):
        schedule([Word(0, 1, 1, 0), Word(1, 2, 1, 0, stress_s=3.0)], [])
    with pytest.raises(InputError, match=r"segment"):
        schedule(words, [GestureRequest(5, 1.0)])
    with pytest.raises(InputError, match="rho_C"):
        SchedulerParams(rho_C=0.0)
    with pytest.raises(InputError, match="mode"):
        SchedulerParams(mode="fast")  # type: ignore[arg-type]


def test_empty_inputs():
    plan = schedule([], [])
    assert plan.gestures == () and plan.words == () and plan.total_delay_s == 0


def test_values_that_are_not_numbers_are_input_errors():
    with pytest.raises(InputError, match=r"words\[1\]\.start_s"):
        schedule([Word(0.0, 0.5, 1.0, 0), Word("soon", 1.0, 1.0, 0)], [])
    with pytest.raises(InputError, match=r"gestures\[0\]\.segment"):
        schedule([Word(0.0, 0.5, 1.0, 0)], [GestureRequest("first", 1.0)])
