"""Self-collision distances of joint trajectories (convex hulls, coal through Pinocchio).

* :func:`self_collision_distances` -- the minimum self-collision distance [m] per
  frame of a trajectory (n_frames, n_joints) [rad], over the robot's curated link
  pairs.
* :func:`min_self_distance` -- the smallest of them over the whole trajectory, the
  same number, faster.
* :func:`self_collision_clear` -- whether every frame keeps a clearance, stopping at
  the first frame that does not.

Every query is exact where it matters: a pair is queried again only when a bound on
how far it can have moved since its last query (:mod:`.broadphase`) lets it matter.
Long trajectories (an audit of a long dialogue) are split over forked workers; the
queries are history-free, so the result is the serial one. The geometry model and
its pairs come from :func:`collision_setup`, built once per robot and
pair set.

Pinocchio is imported inside these functions, never at module top, so that the
scheduler and the limit checks stay importable without it.
"""
from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from .._errors import InputError
from .._parallel import MIN_ITEMS_PER_WORKER, fork_map, workers
from ..robot_model.broadphase import lever_arms
from ..robot_model.collision import build_collision_model

__all__ = ["collision_setup", "min_self_distance", "self_collision_clear", "self_collision_distances"]

_PARALLEL_MIN_FRAMES = 8192
"""Frames from which :func:`self_collision_distances` splits the work over forked
workers (an audit of a long dialogue; shorter checks are not worth a fork)."""

_DENSE_QUERY_FRACTION = 0.3
"""When more than this fraction of a frame's pairs need an exact distance, all are
queried in one Pinocchio call (its C++ loop beats a Python loop over most pairs)."""


def self_collision_distances(robot, q: np.ndarray, pairs=None, stride: int = 1, *,
                             exact_below: float | None = None) -> np.ndarray:
    """Minimum self-collision distance per frame of a joint trajectory.

    Distances between the convex hulls of the robot's collision geometry (coal,
    through Pinocchio's ``GeometryModel``) over the curated link pairs, the geometry
    model and its pairs built once per robot and pair set (the retargeting report
    and the audits call this one function). A pair is queried again only when a
    bound on how far it can have moved since its last query (:mod:`.broadphase`)
    lets it come closer than the best distance found in the frame: the result is
    the minimum over all pairs, bit for bit, at a fraction of the queries on
    smooth trajectories.

    Args:
        robot: a :class:`~.model.Robot`.
        q: controlled joint angles in [rad], shape (n_frames, n_joints) (or (n_joints,)).
        pairs: link-name pairs (default: ``robot.collision_pairs``).
        stride: evaluate every ``stride``-th frame only (the first and the last
            always); >= 1.
        exact_below: a distance [m] under which results must be exact, or None
            (always exact). A frame whose distance is at least ``exact_below`` may
            report any lower bound of it that is itself >= ``exact_below`` (the
            pairs the motion bounds prove clear are not queried): for checks of a
            clearance, which only ask whether the minimum reaches it.

    Returns:
        shape (n_evaluated,) [m]: ``q[::stride]`` plus the last frame when it is not
        on the stride; negative values are penetrations; ``inf`` without pairs.
    """
    import pinocchio as pin

    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.ndim != 2 or q.shape[1] != robot.n_joints:
        raise InputError("self_collision_distances", "q", f"expected shape (n_frames, {robot.n_joints}), got {q.shape}")
    if int(stride) != stride or stride < 1:
        raise InputError("self_collision_distances", "stride", f"expected an integer >= 1, got {stride!r}")
    idx = np.arange(0, q.shape[0], int(stride))
    if idx.size and idx[-1] != q.shape[0] - 1:
        idx = np.append(idx, q.shape[0] - 1)
    pairs = robot.collision_pairs if pairs is None else pairs
    geom, gdata, data, lever = collision_setup(robot, pairs)
    if not geom.collisionPairs:
        return np.full(idx.size, np.inf)
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (idx.size, 1))
    q_full[:, robot.q_index] = q[idx]
    out = np.empty(idx.size)
    results = gdata.distanceResults
    if lever is None:          # no motion bounds for this model: every pair, every frame
        for k in range(idx.size):
            i_min = pin.computeDistances(robot.model, data, geom, gdata, q_full[k])  # index of the closest pair
            out[k] = results[i_min].min_distance
        return out
    ceiling = np.inf if exact_below is None else float(exact_below)
    qs = q[idx]
    n_workers = workers()
    if idx.size < _PARALLEL_MIN_FRAMES or n_workers < 2:
        return _bounded_distances(robot, geom, gdata, data, lever, qs, q_full, ceiling)
    # a long trajectory (an audit): chunks in forked workers; distances are history-free,
    # so the result is the serial one
    n_chunks = MIN_ITEMS_PER_WORKER * n_workers
    cuts = np.linspace(0, idx.size, n_chunks + 1).round().astype(int)
    parts = fork_map(lambda c: _bounded_distances(robot, geom, gdata, data, lever, qs[cuts[c]:cuts[c + 1]],
                                                  q_full[cuts[c]:cuts[c + 1]], ceiling), n_chunks)
    return np.concatenate(parts)


def self_collision_clear(robot, q: np.ndarray, margin_m: float, pairs=None) -> tuple[bool, float]:
    """Whether every frame of ``q`` keeps ``margin_m`` of self-collision clearance, and a
    distance [m] that shows it: exactly ``min(self_collision_distances(robot, q, pairs,
    exact_below=margin_m)) >= margin_m``, but it stops at the first frame that comes
    closer (a clearance check only asks yes or no, and half of a bisection's candidates
    fail).

    Args:
        robot: a :class:`~.model.Robot`.
        q: controlled joint angles in [rad], shape (n_frames, n_joints).
        margin_m: the clearance [m].
        pairs: link-name pairs (default: ``robot.collision_pairs``).

    Returns:
        ``(clear, distance)``: clear, with the smallest distance as
        :func:`self_collision_distances` reports it with ``exact_below=margin_m``;
        or not, with the exact distance (< ``margin_m``) of the first frame that comes
        closer than the margin.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.ndim != 2 or q.shape[1] != robot.n_joints:
        raise InputError("self_collision_clear", "q", f"expected shape (n_frames, {robot.n_joints}), got {q.shape}")
    pairs = robot.collision_pairs if pairs is None else pairs
    geom, gdata, data, lever = collision_setup(robot, pairs)
    if lever is None or not geom.collisionPairs or q.shape[0] >= _PARALLEL_MIN_FRAMES:
        d = float(np.min(self_collision_distances(robot, q, pairs, exact_below=margin_m), initial=np.inf))
        return d >= margin_m, d
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (q.shape[0], 1))
    q_full[:, robot.q_index] = q
    out = _bounded_distances(robot, geom, gdata, data, lever, q, q_full, float(margin_m), stop_below=True)
    d = float(np.min(out, initial=np.inf))
    return d >= margin_m, d


def min_self_distance(robot, q: np.ndarray, pairs=None, stride: int = 1) -> float:
    """The smallest self-collision distance [m] over a joint trajectory, exactly
    ``float(np.min(self_collision_distances(robot, q, pairs, stride)))``, faster.

    A minimum over the whole trajectory needs no frame's own minimum: a pair is queried
    only when its motion bound (:mod:`.broadphase`) lets it come closer than the
    smallest distance found *so far in the trajectory*. Every pair and frame left out
    is then provably at least that far apart, and the result is the smallest exact
    distance among those queried, the brute-force minimum bit for bit (the queries
    are history-free). An audit, which reports this one number, skips every frame in
    which the arms move away from the body or rest.

    Args:
        robot: a :class:`~.model.Robot`.
        q: controlled joint angles in [rad], shape (n_frames, n_joints) (or (n_joints,)).
        pairs: link-name pairs (default: ``robot.collision_pairs``).
        stride: evaluate every ``stride``-th frame only (the first and the last always).

    Returns:
        The distance [m] (negative: a penetration); ``inf`` without pairs.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.ndim != 2 or q.shape[1] != robot.n_joints:
        raise InputError("min_self_distance", "q", f"expected shape (n_frames, {robot.n_joints}), got {q.shape}")
    if int(stride) != stride or stride < 1:
        raise InputError("min_self_distance", "stride", f"expected an integer >= 1, got {stride!r}")
    pairs = robot.collision_pairs if pairs is None else pairs
    geom, gdata, data, lever = collision_setup(robot, pairs)
    if lever is None or not geom.collisionPairs:
        return float(np.min(self_collision_distances(robot, q, pairs, stride), initial=np.inf))
    idx = np.arange(0, q.shape[0], int(stride))
    if idx.size and idx[-1] != q.shape[0] - 1:
        idx = np.append(idx, q.shape[0] - 1)
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (idx.size, 1))
    q_full[:, robot.q_index] = q[idx]
    qs = q[idx]
    n_workers = workers()
    if idx.size < _PARALLEL_MIN_FRAMES or n_workers < 2:
        return _bounded_minimum(robot, geom, gdata, data, lever, qs, q_full)
    # a long trajectory: chunks in forked workers, the minimum of their exact minima
    n_chunks = MIN_ITEMS_PER_WORKER * n_workers
    cuts = np.linspace(0, idx.size, n_chunks + 1).round().astype(int)
    parts = fork_map(lambda c: _bounded_minimum(robot, geom, gdata, data, lever, qs[cuts[c]:cuts[c + 1]],
                                                q_full[cuts[c]:cuts[c + 1]]), n_chunks)
    return float(min(parts, default=np.inf))


def _bounded_minimum(robot, geom, gdata, data, lever: np.ndarray, qs: np.ndarray, q_full: np.ndarray) -> float:
    """The smallest distance over the frames ``qs`` (F, n_joints) of
    :func:`min_self_distance` (``q_full`` (F, nq) the same frames as full configurations)."""
    import pinocchio as pin

    results = gdata.distanceResults
    n_pairs = len(lever)
    last_q = np.empty((n_pairs, qs.shape[1]))   # configuration of each pair's last exact query
    last_d = np.full(n_pairs, -np.inf)          # its distance then (-inf: never queried)
    best = np.inf
    for k in range(len(qs)):
        moved = np.einsum("pj,pj->p", np.abs(qs[k] - last_q), lever) if k else np.zeros(n_pairs)
        bound = last_d - moved
        cand = np.flatnonzero(bound < best)
        if not cand.size:                       # no pair can come closer than the best so far
            continue
        if len(cand) > _DENSE_QUERY_FRACTION * n_pairs:   # most pairs to query: all of them, in one call
            pin.computeDistances(robot.model, data, geom, gdata, q_full[k])
            last_d[:] = [r.min_distance for r in results]
            last_q[:] = qs[k]
            best = min(best, float(last_d.min()))
            continue
        pin.updateGeometryPlacements(robot.model, data, geom, gdata, q_full[k])
        for pair in cand[np.argsort(bound[cand], kind="stable")]:
            if bound[pair] >= best:             # no pair left can come closer
                break
            pin.computeDistance(geom, gdata, int(pair))
            d = results[int(pair)].min_distance
            last_d[pair], last_q[pair] = d, qs[k]
            best = min(best, d)
    return float(best)


def _bounded_distances(robot, geom, gdata, data, lever: np.ndarray, qs: np.ndarray, q_full: np.ndarray,
                       ceiling: float, *, stop_below: bool = False) -> np.ndarray:
    """The per-frame minimum of :func:`self_collision_distances` over ``qs`` (F, n_joints)
    (``q_full`` (F, nq) the same frames as full configurations), exact below ``ceiling``;
    with ``stop_below``, only up to the first frame below ``ceiling`` (a shorter array)."""
    import pinocchio as pin

    out = np.empty(len(qs))
    results = gdata.distanceResults
    n_pairs = len(lever)
    last_q = np.empty((n_pairs, qs.shape[1]))   # configuration of each pair's last exact query
    last_d = np.full(n_pairs, -np.inf)          # its distance then (-inf: never queried)
    for k in range(len(qs)):
        moved = np.einsum("pj,pj->p", np.abs(qs[k] - last_q), lever) if k else np.zeros(n_pairs)
        bound = last_d - moved
        if bound.min() >= ceiling:              # every pair keeps the ceiling: a lower bound suffices
            out[k] = bound.min()
            continue
        # the frame's minimum is at most any pair's distance, itself at most last_d + moved
        upper = float(np.min(np.where(np.isfinite(last_d), last_d + moved, np.inf)))
        cand = np.flatnonzero((bound < ceiling) & (bound <= upper))
        if len(cand) > _DENSE_QUERY_FRACTION * n_pairs:   # most pairs to query: all of them, in one call
            pin.computeDistances(robot.model, data, geom, gdata, q_full[k])
            last_d[:] = [r.min_distance for r in results]
            last_q[:] = qs[k]
            out[k] = last_d.min()
            if stop_below and out[k] < ceiling:
                return out[:k + 1]
            continue
        pin.updateGeometryPlacements(robot.model, data, geom, gdata, q_full[k])
        best = float(bound[bound >= ceiling].min(initial=np.inf))
        for pair in cand[np.argsort(bound[cand], kind="stable")]:
            if bound[pair] >= best:             # no pair left can come closer: best is the minimum
                break
            pin.computeDistance(geom, gdata, int(pair))
            d = results[int(pair)].min_distance
            last_d[pair], last_q[pair] = d, qs[k]
            best = min(best, d)
        out[k] = best
        if stop_below and best < ceiling:
            return out[:k + 1]
    return out


# --------------------------------------------------------------------------- self-collision model

_COLLISION_CACHE: dict[tuple, tuple] = {}


def collision_setup(robot, pairs: Sequence[Sequence[str]]) -> tuple:
    """(geometry model with the pairs' geometry pairs, geometry data, model data, broad
    phase or None), cached per (profile hash, pairs): building the convex hulls takes
    ~1 s, adding the pairs ~1 ms, and neither depends on the configuration.

    GJK's warm start from the previous query of a pair (coal's cached guess, on by
    default in Pinocchio's requests) is switched off: with it, a distance depended on
    which configurations had been queried before (by up to ~1e-6 m), so the same
    trajectory could be judged differently in two runs.
    """
    import pinocchio as pin

    key = (robot.profile_hash, tuple(tuple(p) for p in pairs))
    hit = _COLLISION_CACHE.get(key)
    if hit is not None:
        return hit
    geom = build_collision_model(robot)
    geom.removeAllCollisionPairs()
    by_link: dict[str, list[int]] = {}
    for gi, obj in enumerate(geom.geometryObjects):
        by_link.setdefault(robot.model.frames[obj.parentFrame].name, []).append(gi)
    for a, b in pairs:
        for i in by_link.get(a, []):
            for j in by_link.get(b, []):
                geom.addCollisionPair(pin.CollisionPair(i, j))
    gdata = pin.GeometryData(geom)
    with warnings.catch_warnings():      # coal marks the switch deprecated, but it is the only one that acts
        warnings.simplefilter("ignore", DeprecationWarning)
        for request in gdata.distanceRequests:
            request.enable_cached_gjk_guess = False
    hit = (geom, gdata, robot.model.createData(), lever_arms(robot.model, geom, robot._joint_ids))
    _COLLISION_CACHE[key] = hit
    return hit
