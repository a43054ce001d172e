"""Tests of TOPP-RA minimum durations and sampled-trajectory limit checks."""
from __future__ import annotations

import numpy as np
import pytest

from wavesync_motion._errors import InfeasibleGesture, InputError
from wavesync_motion.checks.limit_checks import check_limits, uniform_scaling_min_duration
from wavesync_motion.checks.topp import STATIC_PATH_TOL_RAD, ToppraFailure, topp_min_duration

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
pytestmark = pytest.mark.numerics


def _gesture(n_joints: int, n_points: int = 120, seed: int = 0) -> np.ndarray:
    """A smooth rest-to-rest gesture path in [rad], shape (n_points, n_joints)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_points)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    bump = np.sin(np.pi * s) ** 2
    amp = rng.uniform(-0.8, 0.8, (2, n_joints))
    return 0.3 * mj[:, None] * amp[0] + bump[:, None] * amp[1]


@pytest.mark.parametrize("dist", [0.5, 2.0])
def test_topp_straight_line_matches_bang_bang(dist):
    q = np.linspace(0.0, dist, 50)[:, None]
    # acceleration-limited rest-to-rest: 2 sqrt(d / a)
    assert topp_min_duration(q, [100.0], [4.0], margin=0.0) == pytest.approx(2 * np.sqrt(dist / 4.0), rel=1e-4)
    # velocity-limited trapezoid: d / v + v / a
    assert topp_min_duration(q, [1.0], [4.0], margin=0.0) == pytest.approx(dist / 1.0 + 1.0 / 4.0, rel=1e-4)
    # the margin withholds a fraction of both limits: time scales by 1/sqrt(1-m) (acc-limited)
    assert topp_min_duration(q, [100.0], [4.0], margin=0.2) == pytest.approx(
        2 * np.sqrt(dist / 3.2), rel=1e-4)


@pytest.mark.parametrize("n_joints", [7, 17])
def test_topp_is_below_uniform_scaling_and_resampled_within_limits(n_joints):
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    q = _gesture(n_joints, seed=n_joints)
    vel, acc = np.full(n_joints, 2.0), np.full(n_joints, 8.0)
    d = topp_min_duration(q, vel, acc)                   # default margin
    t_clip = np.linspace(0.0, 2.0, len(q))
    assert 0 < d <= uniform_scaling_min_duration(t_clip, q, vel * 0.8, acc * 0.8) + 1e-9
    # the margin keeps the 100 Hz resampled TOPP-RA trajectory inside the real limits
    v, a = vel * 0.8, acc * 0.8
    inst = algo.TOPPRA([constraint.JointVelocityConstraint(np.column_stack([-v, v])),
                        constraint.JointAccelerationConstraint(np.column_stack([-a, a]))],
                       toppra.SplineInterpolator(np.linspace(0, 1, len(q)), q),
                       parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    assert traj.duration == pytest.approx(d, rel=1e-6)
    t = np.arange(0.0, traj.duration, 0.01)
    rep = check_limits(t, traj(t), np.full(n_joints, -3.0), np.full(n_joints, 3.0), vel, acc)
    assert rep.ok and rep.max_acceleration_ratio < 0.95


def test_topp_failure_is_a_typed_error_with_return_code(monkeypatch):
    import toppra.algorithm as algo

    original = algo.TOPPRA.compute_trajectory

    def uncontrollable(self, sd_start=0.0, sd_end=0.0):   # a start velocity no limit allows
        return original(self, 1e6, sd_end)

    monkeypatch.setattr(algo.TOPPRA, "compute_trajectory", uncontrollable)
    with pytest.raises(ToppraFailure) as info:
        topp_min_duration(_gesture(7), np.full(7, 2.0), np.full(7, 8.0), label="wave")
    assert info.value.return_code == "FailUncontrollable"
    assert isinstance(info.value, InfeasibleGesture) and info.value.label == "wave"
    assert "FailUncontrollable" in str(info.value)


def test_near_static_path_gets_analytic_bound_not_solver_failure():
    v, a = np.full(7, 2.0), np.full(7, 8.0)
    assert topp_min_duration(np.zeros((10, 7)), v, a) == 0.0
    s = np.linspace(0, 1, 60)
    q = np.sin(np.pi * s)[:, None] ** 2 * np.full(7, 0.3 * STATIC_PATH_TOL_RAD)
    d = topp_min_duration(q, v, a)
    assert 0 < d < 0.05
    # just above the threshold TOPP-RA itself answers, and agrees in magnitude
    d2 = topp_min_duration(q * 1.2 / 0.3, v, a)
    assert d < d2 < 0.1


def test_topp_input_validation():
    with pytest.raises(InputError, match="q_path"):
        topp_min_duration(np.zeros(5), [1.0], [1.0])
    with pytest.raises(InputError, match="vel_limit"):
        topp_min_duration(np.zeros((5, 2)), [1.0, 1.0, 1.0], [1.0, 1.0])
    with pytest.raises(InputError, match="acc_limit"):
        topp_min_duration(np.zeros((5, 2)), [1.0, 1.0], [1.0, -1.0])
    with pytest.raises(InputError, match="margin"):
        topp_min_duration(np.zeros((5, 2)), [1.0, 1.0], [1.0, 1.0], margin=1.0)


def test_check_limits_analytic_sine():
    w = 3.0
    t = np.arange(0.0, 4.0, 0.01)
    q = np.column_stack([np.sin(w * t), 0.5 * np.sin(w * t)])
    rep = check_limits(t, q, np.array([-0.9, -1.0]), np.array([0.9, 1.0]), np.array([6.0, 6.0]),
                       np.array([18.0, 18.0]), joint_names=("a", "b"))
    assert rep.max_velocity_ratio == pytest.approx(w / 6.0, rel=1e-3)
    assert rep.max_acceleration_ratio == pytest.approx(w * w / 18.0, rel=1e-3)
    assert rep.position_violations == int(np.count_nonzero(np.abs(q[:, 0]) > 0.9))
    ja, jb = rep.joints
    assert ja.name == "a" and ja.position_excess_rad == pytest.approx(1.0 - 0.9, abs=1e-3)
    assert jb.position_excess_rad < 0 and jb.velocity_ratio == pytest.approx(0.5 * w / 6.0, rel=1e-3)
    assert abs(np.cos(w * t[ja.velocity_frame])) > 0.99           # worst velocity at a zero crossing
    assert abs(np.sin(w * t[ja.acceleration_frame])) > 0.99       # worst acceleration at an extremum
    assert not rep.ok and rep.worst_joint().joint == 0


def test_check_limits_nonuniform_sampling_exact_for_quadratics():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.02, 200))
    q = (1.5 * t**2)[:, None]                                    # a = 3 everywhere
    rep = check_limits(t, q, [-1e3], [1e3], [1e3], [3.0])
    assert rep.max_acceleration_ratio == pytest.approx(1.0, rel=1e-9)
    assert rep.position_violations == 0


def test_uniform_scaling_min_duration_is_tight():
    t = np.linspace(0.0, 2.0, 201)
    q = _gesture(7, n_points=201, seed=5)
    vel, acc = np.full(7, 1.5), np.full(7, 6.0)
    d = uniform_scaling_min_duration(t, q, vel, acc)
    rep = check_limits(t * d / 2.0, q, np.full(7, -3.0), np.full(7, 3.0), vel, acc)
    assert max(rep.max_velocity_ratio, rep.max_acceleration_ratio) == pytest.approx(1.0, rel=1e-9)


def test_check_limits_validation():
    with pytest.raises(InputError, match="strictly increasing"):
        check_limits(np.array([0.0, 0.0, 1.0]), np.zeros((3, 1)), [0.0], [1.0], [1.0], [1.0])
    with pytest.raises(InputError, match=r"\(3, n_joints\)"):
        check_limits(np.arange(3.0), np.zeros((4, 1)), [0.0], [1.0], [1.0], [1.0])


def test_the_removed_alias_toppra_error_is_gone():
    """``ToppraError`` (the old name of ``ToppraFailure``) was removed, not kept as an alias."""
    import wavesync_motion as ws
    from wavesync_motion.checks import topp

    assert not hasattr(ws, "ToppraError") and not hasattr(topp, "ToppraError")
