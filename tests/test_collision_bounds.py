"""The self-collision queries skip pairs by motion bounds, and still return the
brute-force minimum bit for bit (wavesync_motion.robot_model.broadphase, checks.self_collision)."""
from __future__ import annotations

import numpy as np
import pytest

from wavesync_motion.checks import self_collision
from wavesync_motion.checks.self_collision import self_collision_distances


def _brute(robot, q):
    """Every pair, every frame, in one Pinocchio call per frame."""
    import pinocchio as pin

    geom, gdata, data, _ = self_collision.collision_setup(robot, robot.collision_pairs)
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (len(q), 1))
    q_full[:, robot.q_index] = q
    return np.array([gdata.distanceResults[pin.computeDistances(robot.model, data, geom, gdata, x)].min_distance
                     for x in q_full])


def _all_pairs(robot, q):
    import pinocchio as pin

    geom, gdata, data, _ = self_collision.collision_setup(robot, robot.collision_pairs)
    q_full = np.asarray(robot.neutral_full, dtype=float).copy()
    out = []
    for x in q:
        q_full[robot.q_index] = x
        pin.computeDistances(robot.model, data, geom, gdata, q_full)
        out.append([r.min_distance for r in gdata.distanceResults])
    return np.array(out)


def _smooth(robot, n, seed):
    """A smooth excursion through the joint ranges, sampled at 50 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 50.0
    amp = 0.35 * (robot.upper - robot.lower)
    q = robot.neutral + amp * np.sin(rng.uniform(0.3, 1.5, robot.n_joints) * t + rng.uniform(0, 6, robot.n_joints))
    return np.clip(q, robot.lower, robot.upper)


def _rough(robot, n, seed):
    rng = np.random.default_rng(seed)
    return np.clip(robot.neutral + rng.normal(0.0, 0.4, (n, robot.n_joints)), robot.lower, robot.upper)


@pytest.mark.parametrize("name", ["g1", "talos"])
@pytest.mark.parametrize("kind", ["smooth", "rough"])
def test_distances_are_the_brute_force_minimum(name, kind, request):
    robot = request.getfixturevalue(name)
    q = (_smooth if kind == "smooth" else _rough)(robot, 240, seed=3)
    ref = _brute(robot, q)
    assert np.array_equal(self_collision_distances(robot, q), ref)
    strided = np.append(np.arange(0, len(q), 7), len(q) - 1)       # the last frame always
    assert np.array_equal(self_collision_distances(robot, q, stride=7), ref[strided])


@pytest.mark.parametrize("ceiling", [0.002, 0.01, 0.03])
def test_exact_below_is_exact_under_the_ceiling_and_a_bound_above(g1, ceiling):
    q = np.vstack([_smooth(g1, 200, seed=5), _rough(g1, 40, seed=6)])
    ref = _brute(g1, q)
    got = self_collision_distances(g1, q, exact_below=ceiling)
    under = ref < ceiling
    assert np.array_equal(got[under], ref[under])
    assert np.all(got[~under] >= ceiling) and np.all(got <= ref)
    assert under.any() and (~under).any()      # both cases exercised


def test_the_lever_arm_bound_holds_for_every_pair(g1, talos):
    for robot in (g1, talos):
        geom, _, _, lever = self_collision.collision_setup(robot, robot.collision_pairs)
        assert lever is not None and lever.shape == (len(geom.collisionPairs), robot.n_joints)
        q0, q1 = _rough(robot, 30, seed=8), _rough(robot, 30, seed=9)
        d0, d1 = _all_pairs(robot, q0), _all_pairs(robot, q1)
        moved = np.abs(q1 - q0) @ lever.T                        # (30, pairs)
        assert np.all(d1 >= d0 - moved - 1e-9)
        assert np.all(d1 <= d0 + moved + 1e-9)


def test_distances_do_not_depend_on_earlier_queries(g1):
    """The GJK warm start is off: the same frames give the same distances whatever came before."""
    q = _smooth(g1, 60, seed=11)
    first = self_collision_distances(g1, q)
    self_collision_distances(g1, _rough(g1, 50, seed=12))
    assert np.array_equal(self_collision_distances(g1, q[::-1])[::-1], first)
    assert np.array_equal(self_collision_distances(g1, q), first)


def test_a_model_without_bounds_queries_every_pair(g1, monkeypatch):
    q = _smooth(g1, 50, seed=13)
    ref = _brute(g1, q)
    key = next(k for k in self_collision._COLLISION_CACHE if k[0] == g1.profile_hash)
    geom, gdata, data, _ = self_collision._COLLISION_CACHE[key]
    monkeypatch.setitem(self_collision._COLLISION_CACHE, key, (geom, gdata, data, None))
    assert np.array_equal(self_collision_distances(g1, q), ref)


def test_long_trajectories_split_over_workers_give_the_serial_result(g1, monkeypatch):
    q = np.vstack([_smooth(g1, 300, seed=14), _rough(g1, 60, seed=15)])
    serial = self_collision_distances(g1, q)
    monkeypatch.setattr(self_collision, "_PARALLEL_MIN_FRAMES", 64)
    monkeypatch.setenv("WAVESYNC_WORKERS", "2")
    calls = []
    original = self_collision.fork_map
    monkeypatch.setattr(self_collision, "fork_map", lambda fn, n, **kw: calls.append(n) or original(fn, n, **kw))
    assert np.array_equal(self_collision_distances(g1, q), serial)
    assert np.array_equal(self_collision_distances(g1, q, exact_below=0.01)[serial < 0.01], serial[serial < 0.01])
    assert calls == [16, 16]


@pytest.mark.parametrize("name", ["g1", "talos"])
@pytest.mark.parametrize("kind", ["smooth", "rough"])
def test_trajectory_minimum_is_the_brute_force_minimum(name, kind, request):
    """min_self_distance prunes pairs against the best distance of the whole trajectory:
    the same number as the minimum of every pair in every frame."""
    robot = request.getfixturevalue(name)
    q = (_smooth if kind == "smooth" else _rough)(robot, 240, seed=21)
    ref = _brute(robot, q)
    assert self_collision.min_self_distance(robot, q) == float(ref.min())
    strided = np.append(np.arange(0, len(q), 7), len(q) - 1)
    assert self_collision.min_self_distance(robot, q, stride=7) == float(ref[strided].min())
    # the lowest frame moved to either end, and a trajectory at rest (no frame but the first queried)
    k = int(np.argmin(ref))
    for order in (np.r_[k, np.delete(np.arange(len(q)), k)], np.r_[np.delete(np.arange(len(q)), k), k]):
        assert self_collision.min_self_distance(robot, q[order]) == float(ref.min())
    rest = np.tile(robot.neutral, (30, 1))
    assert self_collision.min_self_distance(robot, rest) == float(_brute(robot, rest[:1])[0])


def test_trajectory_minimum_without_bounds_and_in_workers(g1, monkeypatch):
    q = np.vstack([_smooth(g1, 300, seed=22), _rough(g1, 60, seed=23)])
    ref = float(_brute(g1, q).min())
    monkeypatch.setattr(self_collision, "_PARALLEL_MIN_FRAMES", 64)
    monkeypatch.setenv("WAVESYNC_WORKERS", "2")
    assert self_collision.min_self_distance(g1, q) == ref
    key = next(k for k in self_collision._COLLISION_CACHE if k[0] == g1.profile_hash)
    geom, gdata, data, _ = self_collision._COLLISION_CACHE[key]
    monkeypatch.setitem(self_collision._COLLISION_CACHE, key, (geom, gdata, data, None))
    assert self_collision.min_self_distance(g1, q) == ref


@pytest.mark.parametrize("margin", [0.002, 0.01, 0.03])
def test_clearance_check_stops_at_the_first_frame_that_comes_closer(g1, margin, monkeypatch):
    q = np.vstack([_smooth(g1, 200, seed=24), _rough(g1, 40, seed=25)])
    ref = _brute(g1, q)
    full = self_collision_distances(g1, q, exact_below=margin)
    for part in (q, q[:40], q[ref >= margin]):          # failing and clear trajectories
        clear, d = self_collision.self_collision_clear(g1, part, margin)
        expected = float(np.min(self_collision_distances(g1, part, exact_below=margin)))
        assert clear == (expected >= margin)
        if clear:
            assert d == expected
        else:
            first = int(np.argmax(_brute(g1, part) < margin))
            assert d == float(_brute(g1, part[first:first + 1])[0]) < margin
    assert not self_collision.self_collision_clear(g1, q, margin)[0] and (full < margin).any()
