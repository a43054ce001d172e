"""Tests of wavesync_motion.gestures.dmp: reproduction, exact tau scaling, Eq. 5, style ops, limits."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion import InfeasibleGesture, InputError
from wavesync_motion.gestures.dmp import DMP, max_amplitude
from wavesync_motion.gestures.dmp_basis import phase_basis
from wavesync_motion.gestures.modulation import ANTICIPATION_HALF_WIDTH, OFFSET_RAMP_FRACTION, Modulation
from wavesync_motion.robot_model.joint_limits import position_report

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from bench_dmp import gesture_clip  # noqa: E402  (the benchmark's clip is the test's clip)

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
pytestmark = pytest.mark.numerics


CLIPS = [(17, 3.0, 30.0), (10, 1.2, 100.0), (30, 2.0, 50.0), (12, 1.5, 30.0)]


@pytest.fixture(scope="module")
def clip():
    Y, dt = gesture_clip()
    return Y, dt, DMP.fit(Y, dt)


# --------------------------------------------------------------------------- reproduction


@pytest.mark.parametrize("n_joints,duration_s,fps", CLIPS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reproduces_demo_within_one_percent_of_range(n_joints, duration_s, fps, seed):
    Y, dt = gesture_clip(n_joints, duration_s, fps, seed)
    dmp = DMP.fit(Y, dt)
    rep = dmp.reproduction_error(Y, dt)
    assert rep.rms.shape == (n_joints,)
    assert rep.max_relative <= 0.01, rep.relative
    assert dmp.duration_s == pytest.approx(duration_s)


def test_lwr_fit_converges_with_more_bases():
    Y, dt = gesture_clip()
    errs = [DMP.fit(Y, dt, n_basis=n, method="lwr").reproduction_error(Y, dt).max_relative for n in (20, 60, 120)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.01


def test_still_joint_has_zero_error_and_zero_weights():
    Y, dt = gesture_clip(4)
    Y[:, 2] = 0.3
    dmp = DMP.fit(Y, dt)
    assert np.allclose(dmp.weights[2], 0.0, atol=1e-9)
    rep = dmp.reproduction_error(Y, dt)
    assert rep.relative[2] < 1e-7 and rep.rms[2] < 1e-9    # relative to MIN_RANGE_OF_MOTION


def test_fit_smoothest_meets_its_tolerance_with_the_largest_ridge():
    """The ridge is the root of a monotone error: at it the tolerance holds, a little
    above it does not; more smoothing gives a lower peak acceleration."""
    Y, dt = gesture_clip(5)
    Y = Y + 1e-3 * np.sin(np.arange(len(Y))[:, None] * 2.1)        # frame-rate ripple to smooth away
    dmp, ridge = DMP.fit_smoothest(Y, dt, 0.009)
    assert dmp.reproduction_error(Y, dt).max_relative <= 0.009
    above = DMP.fit(Y, dt, n_basis=dmp.n_basis, ridge=ridge * 1.01)
    assert above.reproduction_error(Y, dt).max_relative > 0.009
    rough = DMP.fit(Y, dt, n_basis=dmp.n_basis, ridge=1e-6)
    assert np.abs(dmp.rollout().qdd).max() < np.abs(rough.rollout().qdd).max()
    with pytest.raises(InputError, match="max_relative_rms"):
        DMP.fit_smoothest(Y, dt, 0.0)


# --------------------------------------------------------------------------- Eq. 5 and tau


def test_basis_responses_solve_the_transformation_system():
    """Cached convolution responses equal a high-accuracy ODE solution (brute force)."""
    from scipy.integrate import solve_ivp

    n, alpha = 12, 25.0
    b = phase_basis(n, alpha, np.log(100.0), 0.7)

    def rhs(s, x):
        phi = b.design(np.array([s]))[0]
        return np.concatenate([x[n:], phi - alpha * x[n:] - (alpha / 2) ** 2 * x[:n]])

    sol = solve_ivp(rhs, (0, 1), np.zeros(2 * n), t_eval=b.s[::64], rtol=1e-11, atol=1e-13, method="DOP853")
    assert np.allclose(sol.y[:n].T, b.R[::64], atol=1e-9 * np.abs(b.R).max())
    assert np.allclose(sol.y[n:].T, b.Rd[::64], atol=1e-9 * np.abs(b.Rd).max())


def test_rollout_integrates_eq5_in_real_time(clip):
    """tau_eq5^2 xdd = alpha (beta (g - x) - tau_eq5 xd) + f(z), with tau_eq5 = D."""
    from scipy.integrate import solve_ivp

    _, _, dmp = clip
    tau = 1.7
    D = dmp.rollout_duration(tau)
    b = dmp._basis
    a, beta = dmp.alpha_y, dmp.beta_y

    def rhs(t, x):
        n = dmp.n_dims
        f = dmp.weights @ b.design(np.array([t / D]))[0]
        acc = (a * (beta * (dmp.goal - x[:n]) - D * x[n:]) + f) / D ** 2
        return np.concatenate([x[n:], acc])

    t = np.linspace(0, D, 41)
    x0 = np.concatenate([dmp.start, dmp.start_velocity / tau])
    sol = solve_ivp(rhs, (0, D), x0, t_eval=t, rtol=1e-10, atol=1e-12, method="DOP853")
    r = dmp.rollout(t, tau=tau)
    assert np.allclose(r.q, sol.y[: dmp.n_dims].T, atol=1e-7)
    assert np.allclose(r.qd, sol.y[dmp.n_dims:].T, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(tau=st.floats(0.3, 4.0), amplitude=st.floats(0.0, 1.5), anticipation=st.floats(0.0, 0.3),
       offset=st.floats(-0.2, 0.2), phi=st.floats(0.1, 0.9))
def test_tau_scales_time_exactly(tau, amplitude, anticipation, offset, phi):
    Y, dt = gesture_clip(6, 2.0, 30.0, seed=3)
    dmp = DMP.fit(Y, dt)
    noise = dmp.weight_noise(0.05, np.random.default_rng(7))
    mod = Modulation(amplitude=amplitude, anticipation=anticipation, stroke_phase=phi, offset=offset,
                     direction=np.ones(6), weight_noise=noise)
    t1 = np.linspace(0.0, dmp.duration_s, 97)
    nominal = dmp.rollout(t1, modulation=mod)
    scaled = dmp.rollout(t1 * tau, tau=tau, modulation=mod)
    scale = max(1.0, float(np.abs(nominal.qdd).max()))
    assert np.allclose(scaled.q, nominal.q, rtol=0, atol=1e-12)
    assert np.allclose(scaled.qd * tau, nominal.qd, rtol=0, atol=1e-11 * scale)
    assert np.allclose(scaled.qdd * tau ** 2, nominal.qdd, rtol=0, atol=1e-11 * scale)
    assert scaled.duration_s == pytest.approx(tau * dmp.duration_s)


def test_derivatives_are_consistent(clip):
    _, _, dmp = clip
    t = np.linspace(0, dmp.rollout_duration(0.8), 24001)
    r = dmp.rollout(t, tau=0.8, modulation=Modulation(anticipation=0.2, stroke_phase=0.4))
    vel = np.gradient(r.q, t, axis=0)
    acc = np.gradient(r.qd, t, axis=0)
    assert np.abs(vel - r.qd)[2:-2].max() < 1e-5 * np.abs(r.qd).max()
    assert np.abs(acc - r.qdd)[2:-2].max() < 1e-5 * np.abs(r.qdd).max()


def test_rate_grid_and_phase_mapping(clip):
    _, _, dmp = clip
    r = dmp.rollout(rate_hz=100.0, tau=0.7)
    D = 0.7 * dmp.duration_s
    assert r.t_s[0] == 0.0 and r.t_s[-1] == pytest.approx(D)
    assert np.allclose(np.diff(r.t_s)[:-1], 0.01)
    assert dmp.time_of_phase(0.25, tau=0.7) == pytest.approx(0.25 * D)
    assert dmp.tau_for_duration(D) == pytest.approx(0.7)
    assert dmp.phase_of_time(dmp.time_of_phase(0.6, 2.0), 2.0) == pytest.approx(0.6)
    assert np.allclose(dmp.time_of_phase(np.array([0.0, 1.0]), 2.0), [0.0, 2 * dmp.duration_s])
    with pytest.raises(InputError, match="t_s"):
        dmp.rollout(np.array([0.0, D * 1.01]), tau=0.7)


# --------------------------------------------------------------------------- style operations


def test_amplitude_scales_excursion_from_baseline(clip):
    _, _, dmp = clip
    t = np.linspace(0, dmp.duration_s, 61)
    q0 = dmp.rollout(t, modulation=Modulation(amplitude=0.0)).q
    q1 = dmp.rollout(t).q
    for a in (0.5, 1.3):
        qa = dmp.rollout(t, modulation=Modulation(amplitude=a)).q
        assert np.allclose(qa - q0, a * (q1 - q0), atol=1e-12)
    # the unforced baseline starts at the start and converges to the goal
    assert np.allclose(q0[0], dmp.start)
    assert np.abs(q0[-1] - dmp.goal).max() < 1e-3 * np.ptp(q1, axis=0).max()


def test_offset_ramps_in_and_out_along_direction(clip):
    _, _, dmp = clip
    direction = np.zeros(dmp.n_dims)
    direction[[1, 4]] = [3.0, 4.0]  # normalized to (0.6, 0.8)
    mod = Modulation(offset=0.1, direction=direction)
    t = dmp.time_of_phase(np.array([0.0, OFFSET_RAMP_FRACTION, 0.5, 1 - OFFSET_RAMP_FRACTION, 1.0]))
    diff = dmp.rollout(t, modulation=mod).q - dmp.rollout(t).q
    assert np.allclose(diff[[0, -1]], 0.0, atol=1e-12)
    unit = direction / 5.0
    for row in diff[1:4]:
        assert np.allclose(row, 0.1 * unit, atol=1e-12)
    r = dmp.rollout(np.array([0.0, dmp.duration_s]), modulation=mod)
    assert np.allclose(r.qd, dmp.rollout(np.array([0.0, dmp.duration_s])).qd, atol=1e-12)


def test_anticipation_is_a_counter_movement_before_the_stroke(clip):
    _, _, dmp = clip
    phi, k = 0.45, 0.2
    w = ANTICIPATION_HALF_WIDTH
    s = np.linspace(0, 1, 1001)
    t = dmp.time_of_phase(s)
    nominal = dmp.rollout(t)
    styled = dmp.rollout(t, modulation=Modulation(anticipation=k, stroke_phase=phi))
    diff = styled.q - nominal.q
    outside = (s <= phi - 2 * w) | (s >= phi)
    assert np.allclose(diff[outside], 0.0, atol=1e-12)
    # at the bump's peak the pose is pulled back against the approach into the stroke
    approach = dmp.rollout(dmp.time_of_phase(np.array([phi - w, phi]))).q
    peak = np.argmin(np.abs(s - (phi - w)))
    assert np.allclose(diff[peak], -k * (approach[1] - approach[0]), atol=1e-9)
    # same pose and velocity at the stroke
    at = np.array([dmp.time_of_phase(phi)])
    a, b = dmp.rollout(at), dmp.rollout(at, modulation=Modulation(anticipation=k, stroke_phase=phi))
    assert np.allclose(a.q, b.q) and np.allclose(a.qd, b.qd)


def test_weight_noise_is_seeded_and_keeps_the_start(clip):
    _, _, dmp = clip
    n1 = dmp.weight_noise(0.05, np.random.default_rng(42))
    n2 = dmp.weight_noise(0.05, np.random.default_rng(42))
    n3 = dmp.weight_noise(0.05, np.random.default_rng(43))
    assert n1.shape == dmp.weights.shape
    assert np.array_equal(n1, n2) and not np.array_equal(n1, n3)
    assert np.allclose(n1[:, [0, -1]], 0.0)
    t = np.linspace(0, dmp.duration_s, 50)
    q1 = dmp.rollout(t, modulation=Modulation(weight_noise=n1)).q
    q2 = dmp.rollout(t, modulation=Modulation(weight_noise=n2)).q
    q0 = dmp.rollout(t).q
    assert np.array_equal(q1, q2)
    assert np.allclose(q1[0], q0[0])
    rom = np.ptp(q0, axis=0)
    assert 0 < np.abs(q1 - q0).max() < 0.5 * rom.max()
    assert np.all(np.abs(q1[-1] - q0[-1]) < 0.05 * rom + 1e-12)


# --------------------------------------------------------------------------- limits


def test_position_report_reports_without_clamping(clip):
    Y, _, _ = clip
    lower, upper = Y.min(axis=0), Y.max(axis=0)
    assert position_report(Y, lower, upper).ok
    upper2 = upper.copy()
    upper2[3] -= 0.05
    rep = position_report(Y, lower, upper2)
    assert not rep.ok and rep.joints == ("joint3",)
    assert rep.above[3] == pytest.approx(0.05) and rep.below.max() == 0.0
    assert rep.frames and rep.violations >= len(rep.frames) and "joint3" in rep.describe()
    assert rep.excess_rad == pytest.approx(0.05)
    with pytest.raises(InputError, match="lower"):
        position_report(Y, lower[:-1], upper)


def test_max_amplitude_is_the_largest_feasible_gain(clip):
    _, _, dmp = clip
    q = dmp.rollout(rate_hz=100).q
    lower, upper = q.min(axis=0) - 0.02, q.max(axis=0) + 0.02
    mod = Modulation(amplitude=2.0, anticipation=0.1, stroke_phase=0.4,
                     weight_noise=dmp.weight_noise(0.05, np.random.default_rng(0)))
    a = max_amplitude(dmp, lower, upper, mod)
    assert 1.0 < a < 2.0
    for tau in (0.67, 1.0, 1.8):
        styled = Modulation(amplitude=a, anticipation=0.1, stroke_phase=0.4, weight_noise=mod.weight_noise)
        assert position_report(dmp.rollout(rate_hz=100, tau=tau, modulation=styled).q, lower, upper).ok
    over = Modulation(amplitude=a * 1.01, anticipation=0.1, stroke_phase=0.4, weight_noise=mod.weight_noise)
    assert not position_report(dmp.rollout(rate_hz=500, modulation=over).q, lower, upper).ok
    # within limits already: the requested amplitude comes back
    assert max_amplitude(dmp, lower - 5, upper + 5, mod) == 2.0
    with pytest.raises(InfeasibleGesture, match="wave"):
        max_amplitude(dmp, lower + 1.0, upper + 2.0, mod, label="wave")


# --------------------------------------------------------------------------- serialization, validation


def test_to_dict_round_trip_is_exact_and_deterministic(clip):
    _, _, dmp = clip
    text = json.dumps(dmp.to_dict(), sort_keys=True)
    back = DMP.from_dict(json.loads(text))
    assert back == dmp
    assert json.dumps(back.to_dict(), sort_keys=True) == text
    t = np.linspace(0, dmp.duration_s, 33)
    assert np.array_equal(back.rollout(t).q, dmp.rollout(t).q)


def test_fit_is_deterministic_and_arrays_read_only(clip):
    Y, dt, dmp = clip
    assert DMP.fit(Y, dt) == dmp
    with pytest.raises(ValueError):
        dmp.weights[0, 0] = 1.0


@pytest.mark.parametrize("bad,field", [
    ({"format": "other"}, "format"),
    ({"weights": [[1.0]]}, "weights"),
    ({"goal": [0.0]}, "goal"),
    ({"duration_s": -1.0}, "duration_s"),
])
def test_from_dict_names_the_bad_field(clip, bad, field):
    _, _, dmp = clip
    d = {**dmp.to_dict(), **bad}
    with pytest.raises(InputError) as e:
        DMP.from_dict(d, source="wave.json")
    assert e.value.field == field and e.value.source == "wave.json"


def test_fit_rejects_bad_input():
    with pytest.raises(InputError, match="n_steps"):
        DMP.fit(np.zeros((2, 3)), 0.01, source="clip.npz")
    with pytest.raises(InputError, match="non-finite"):
        DMP.fit(np.full((10, 2), np.nan), 0.01)
    with pytest.raises(InputError, match="method"):
        DMP.fit(np.zeros((10, 2)), 0.01, method="gmr")
    with pytest.raises(InputError, match="direction"):
        Modulation(offset=0.1)
    with pytest.raises(InputError, match="stroke_phase"):
        Modulation(stroke_phase=1.0)


def test_basis_responses_on_a_grid_are_kept_and_are_the_computed_ones(clip):
    """A grid asked for again is answered from the basis's cache (the same read-only
    array), equal to computing it; short queries and many grids stay bounded."""
    from wavesync_motion.gestures import dmp_basis as basis_mod

    Y, dt, _ = clip
    basis = DMP.fit(Y, dt, n_basis=40)._basis
    grid = np.linspace(0.0, 1.0, 300)
    first = basis.evaluate(grid, 2)
    assert basis.evaluate(grid.copy(), 2) is first and not first.flags.writeable
    assert np.array_equal(first, basis._evaluate(grid, 2))
    assert basis.evaluate(grid, 0) is not first                      # another order, another entry
    few = np.linspace(0.0, 1.0, basis_mod._GRID_CACHE_MIN_POINTS - 1)
    assert basis.evaluate(few, 0) is not basis.evaluate(few, 0)      # short queries are not kept
    for n in range(400, 400 + 2 * basis_mod._GRID_CACHE_ENTRIES):
        basis.evaluate(np.linspace(0.0, 1.0, n), 0)
    assert len(basis.__dict__["_grid_cache"]) == basis_mod._GRID_CACHE_ENTRIES
