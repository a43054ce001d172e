"""Self-collision pair curation: which link pairs a robot's checks measure, and its files.

Checking every pair of links with collision geometry would spend most distance
queries on links that cannot meet (a wrist and an ankle) or that touch by design (a
shoulder bracket on the torso).
:func:`curate_collision_pairs` keeps the pairs the profile's ``[collisions]``
allows (:class:`~.profile.CollisionSettings`: joint distance, clearance at the
neutral pose [m], closest approach over seeded reach samples [m], exclusions) and
records every pair it drops with its distance; a dropped pair whose left/right
mirror (:func:`mirror_link`) is kept is reported as asymmetric, with what to change
in the profile. The result (:class:`CollisionCuration`) is read from, and written
to, a curated-pairs file (format :data:`PAIRS_FILE_FORMAT`) named by a key of the
profile, URDF and settings (:func:`pairs_file_name`, :func:`load_collision_curation`).
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .. import _paths
from .._errors import ProfileError
from .._io import write_text_atomic
from .collision import CollisionRobot, build_collision_model

logger = logging.getLogger(__name__)

#: Folder, next to a profile, that may ship its curated collision pairs.
SHIPPED_PAIRS_FOLDER = "collision_pairs"


class CurationRobot(CollisionRobot, Protocol):
    """What the curation reads of a robot (a :class:`~.model.Robot` is one)."""

    #: the profile's name
    name: str
    #: sha256 of the profile and URDF bytes
    profile_hash: str
    #: controlled joints, in order
    joint_names: tuple[str, ...]
    #: the neutral pose as a full configuration, shape (model.nq,) [rad]
    neutral_full: np.ndarray
    #: each controlled joint's index into a full configuration, shape (n,)
    q_index: np.ndarray
    #: effective position limits, shape (n,) [rad]
    lower: np.ndarray
    upper: np.ndarray


def _link_of(model, geom_obj) -> str:
    return model.frames[geom_obj.parentFrame].name


#: Version of the curated-pairs file written by :meth:`CollisionCuration.to_json`.
#: Version 1 files (a bare JSON list of ``[link, link]`` pairs) are still read.
PAIRS_FILE_FORMAT = 2

#: Why a candidate pair was dropped (``DroppedPair.reason``).
DROP_NEUTRAL_CLEARANCE = "neutral_clearance"   # closer than neutral_clearance_m at the neutral pose
DROP_OUT_OF_REACH = "out_of_reach"             # never within reach_threshold_m in the samples

#: Left/right naming conventions, tried in order on a link name: each is a regex and a
#: swap table. A swap counts only when the swapped name is itself a link, so a
#: ``left`` inside an unrelated word never pairs up with anything.
_MIRROR_RULES: tuple[tuple[re.Pattern[str], Mapping[str, str]], ...] = (
    # left_elbow, arm_left_1_link, LeftArm, LEFT_HAND
    (re.compile(r"left|right|Left|Right|LEFT|RIGHT"),
     {"left": "right", "right": "left", "Left": "Right", "Right": "Left", "LEFT": "RIGHT", "RIGHT": "LEFT"}),
    # l_shoulder_1, shoulder_l, hand.R: a one-letter token
    (re.compile(r"(?<![A-Za-z0-9])[lrLR](?![A-Za-z0-9])"), {"l": "r", "r": "l", "L": "R", "R": "L"}),
    # LShoulderPitch, RElbow: an upper-case prefix before a capitalised word
    (re.compile(r"(?<![A-Za-z])[LR](?=[A-Z][a-z])"), {"L": "R", "R": "L"}),
)


def mirror_link(name: str, links: Sequence[str] | set[str]) -> str | None:
    """The left/right mirror of a link name among ``links``, or None.

    The first naming convention of :data:`_MIRROR_RULES` whose swap (every match in the
    name swapped at once) is another link of ``links`` wins: ``left_elbow_link`` ->
    ``right_elbow_link``, ``arm_left_2_link`` -> ``arm_right_2_link``, ``l_forearm``
    -> ``r_forearm``, ``LElbow`` -> ``RElbow``. A central link (``torso_link``) has no
    mirror.
    """
    for pattern, swap in _MIRROR_RULES:
        other = pattern.sub(lambda m, swap=swap: swap[m.group(0)], name)  # type: ignore[misc]
        if other != name and other in links:
            return other
    return None


@dataclasses.dataclass(frozen=True)
class DroppedPair:
    """A candidate link pair the curation leaves out.

    Attributes:
        links: the two link names (sorted).
        reason: :data:`DROP_NEUTRAL_CLEARANCE` or :data:`DROP_OUT_OF_REACH`.
        distance_m: the distance that decided it [m]: at the neutral pose for
            ``neutral_clearance``, the closest over the reach samples for
            ``out_of_reach``.
        neutral_distance_m: the distance at the neutral pose [m] (both reasons).
    """

    links: tuple[str, str]
    reason: str
    distance_m: float
    neutral_distance_m: float

    def describe(self) -> str:
        """``a-b 5.0 mm apart at the neutral pose`` (one line, mm)."""
        a, b = self.links
        if self.reason == DROP_NEUTRAL_CLEARANCE:
            return f"{a}-{b} {self.distance_m * 1e3:.1f} mm apart at the neutral pose"
        return f"{a}-{b} never closer than {self.distance_m * 1e3:.1f} mm"


@dataclasses.dataclass(frozen=True)
class AsymmetricPair:
    """A dropped pair whose left/right mirror is kept.

    Attributes:
        dropped: the dropped pair.
        mirror: the mirrored pair (kept), link names sorted.
        mirror_distance_m: the mirror's distance by the same measure as
            ``dropped.distance_m`` [m].
        advice: what to change in the profile to make the two sides agree.
    """

    dropped: DroppedPair
    mirror: tuple[str, str]
    mirror_distance_m: float
    advice: str

    def describe(self) -> str:
        """One line: the two pairs, their distances and the advice."""
        a, b = self.mirror
        return (f"asymmetric collision pairs: {self.dropped.describe()} is dropped ({self.dropped.reason}) "
                f"but its mirror {a}-{b} ({self.mirror_distance_m * 1e3:.1f} mm) is kept; {self.advice}")


@dataclasses.dataclass(frozen=True)
class CollisionCuration:
    """The result of :func:`curate_collision_pairs`, as recorded in the curated-pairs file.

    Attributes:
        pairs: the kept link pairs (each sorted, in sorted order).
        dropped: the candidates left out by distance, with their distances.
        excluded: the pairs the profile's ``collisions.exclude`` removes.
        asymmetric: dropped pairs whose mirror is kept (a warning each).
    """

    pairs: tuple[tuple[str, str], ...]
    dropped: tuple[DroppedPair, ...] = ()
    excluded: tuple[tuple[str, str], ...] = ()
    asymmetric: tuple[AsymmetricPair, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The curated-pairs file (format :data:`PAIRS_FILE_FORMAT`); distances in m."""
        def drop(d: DroppedPair) -> dict[str, Any]:
            return {"links": list(d.links), "reason": d.reason, "distance_m": round(d.distance_m, 6),
                    "neutral_distance_m": round(d.neutral_distance_m, 6)}
        return {
            "format": PAIRS_FILE_FORMAT,
            "pairs": [list(p) for p in self.pairs],
            "dropped": [drop(d) for d in self.dropped],
            "excluded": [list(p) for p in self.excluded],
            "asymmetric": [{"dropped": list(a.dropped.links), "reason": a.dropped.reason,
                            "distance_m": round(a.dropped.distance_m, 6), "mirror": list(a.mirror),
                            "mirror_distance_m": round(a.mirror_distance_m, 6), "advice": a.advice}
                           for a in self.asymmetric],
        }

    def to_text(self) -> str:
        """:meth:`to_json` as the file's text: one pair or record per line (a
        reviewable diff when a profile changes), deterministic bytes."""
        lines = ["{"]
        items = list(self.to_json().items())
        for n, (key, value) in enumerate(items):
            end = "," if n < len(items) - 1 else ""
            if isinstance(value, list) and value:
                rows = [json.dumps(v, sort_keys=True, allow_nan=False) for v in value]
                lines.append(f"  {json.dumps(key)}: [")
                lines += [f"    {r}," for r in rows[:-1]] + [f"    {rows[-1]}", f"  ]{end}"]
            else:
                lines.append(f"  {json.dumps(key)}: {json.dumps(value, allow_nan=False)}{end}")
        return "\n".join(lines + ["}"]) + "\n"

    @classmethod
    def from_json(cls, raw: Any) -> CollisionCuration:
        """Read a curated-pairs file: format 2 (this class) or format 1 (a bare list of
        pairs, without the dropped ones).

        Raises:
            ValueError: the data is neither.
        """
        def pair(p: Any) -> tuple[str, str]:
            if not (isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)):
                raise ValueError(f"expected [link, link], got {p!r:.80}")
            return (p[0], p[1])

        if isinstance(raw, list):
            return cls(tuple(pair(p) for p in raw))
        if not isinstance(raw, dict) or raw.get("format") != PAIRS_FILE_FORMAT:
            raise ValueError("not a curated collision-pairs file")
        dropped = tuple(DroppedPair(pair(d["links"]), str(d["reason"]), float(d["distance_m"]),
                                    float(d["neutral_distance_m"])) for d in raw.get("dropped", []))
        by_links = {d.links: d for d in dropped}
        asymmetric = tuple(AsymmetricPair(by_links[pair(a["dropped"])], pair(a["mirror"]),
                                          float(a["mirror_distance_m"]), str(a["advice"]))
                           for a in raw.get("asymmetric", []))
        return cls(tuple(pair(p) for p in raw["pairs"]), dropped,
                   tuple(pair(p) for p in raw.get("excluded", [])), asymmetric)

    def log(self, robot_name: str) -> None:
        """Report the curation: a summary and every pair dropped at the neutral pose at
        info level, the out-of-reach ones at debug level, each asymmetry as a warning."""
        near = [d for d in self.dropped if d.reason == DROP_NEUTRAL_CLEARANCE]
        far = [d for d in self.dropped if d.reason == DROP_OUT_OF_REACH]
        logger.info("%s: %d collision pairs kept; dropped %d in contact at the neutral pose, %d out of reach, "
                    "%d excluded by the profile", robot_name, len(self.pairs), len(near), len(far),
                    len(self.excluded))
        for d in near:
            logger.info("%s: collision pair dropped: %s (under collisions.neutral_clearance_m)", robot_name,
                        d.describe())
        for d in far:
            logger.debug("%s: collision pair dropped: %s", robot_name, d.describe())
        # At the neutral pose an asymmetry is one measured fact (the pose or the URDF is
        # not mirror-symmetric): a warning each. Out of reach, it is usually the random
        # sampling finding one side close and not the other: one warning for all.
        for a in self.asymmetric:
            if a.dropped.reason == DROP_NEUTRAL_CLEARANCE:
                logger.warning("%s: %s", robot_name, a.describe())
            else:
                logger.info("%s: %s", robot_name, a.describe())
        reach = [a for a in self.asymmetric if a.dropped.reason == DROP_OUT_OF_REACH]
        if reach:
            first = reach[0]
            logger.warning("%s: %d collision pair(s) dropped out of reach while their left/right mirror is kept "
                           "(e.g. %s, mirror %s at %.1f mm); more collisions.reach_samples or a larger "
                           "collisions.reach_threshold_m checks both sides; the curated-pairs file lists them",
                           robot_name, len(reach), first.dropped.describe(), "-".join(first.mirror),
                           first.mirror_distance_m * 1e3)


def _asymmetries(robot: CurationRobot, curation_pairs: Sequence[tuple[str, str]], dropped: Sequence[DroppedPair],
                 distance_of: Mapping[tuple[str, str], tuple[float, float]],
                 links: Sequence[str]) -> list[AsymmetricPair]:
    """Dropped pairs whose mirror (both links swapped left/right) is kept.

    ``distance_of`` maps a candidate pair to (distance at neutral, closest in the
    reach samples) [m]. A pair that is its own mirror (left elbow vs right elbow) and
    a pair with no mirrored link are skipped.
    """
    settings = robot.profile.collisions
    kept = set(curation_pairs)
    out = []
    for d in dropped:
        a, b = d.links
        ma, mb = mirror_link(a, links) or a, mirror_link(b, links) or b
        mirror = tuple(sorted((ma, mb)))
        if mirror == d.links or (ma == a and mb == b) or mirror not in kept:
            continue
        neutral_m, closest_m = distance_of[mirror]
        if d.reason == DROP_NEUTRAL_CLEARANCE:
            other = neutral_m
            low = min(d.distance_m, other)
            advice = (f"to check both, set collisions.neutral_clearance_m below {low:.4f} m (now "
                      f"{settings.neutral_clearance_m} m) or move the neutral pose apart; to drop both, add "
                      f"{list(mirror)} to collisions.exclude")
        else:
            other = closest_m
            advice = (f"to check both, raise collisions.reach_threshold_m above {d.distance_m:.4f} m (now "
                      f"{settings.reach_threshold_m} m) or collisions.reach_samples; to drop both, add "
                      f"{list(mirror)} to collisions.exclude")
        out.append(AsymmetricPair(d, mirror, other, advice))
    return out


def curate_collision_pairs(robot: CurationRobot) -> CollisionCuration:
    """Link pairs worth checking for self-collision, and the ones left out.

    A pair is kept when the links can move relative to each other under the
    controlled joints, are more than ``adjacent_depth`` joints apart, are not
    excluded by the profile, are at least ``neutral_clearance_m`` apart at the
    neutral pose (closer ones touch by design, e.g. a shoulder bracket on the torso)
    and come within ``reach_threshold_m`` of each other in some reach sample.

    Every pair dropped by distance is returned with that distance (and logged, see
    :meth:`CollisionCuration.log`); a dropped pair whose left/right mirror
    (:func:`mirror_link`) is kept is reported as asymmetric, with what to change in
    the profile. The rule stays per pair: the curation does not silently resolve an
    asymmetry either way (see docs/retargeting.md, "Collision pairs").
    """
    import pinocchio as pin

    model = robot.model
    settings = robot.profile.collisions
    geom = build_collision_model(robot)
    controlled = {model.getJointId(n) for n in robot.joint_names}

    def chain(joint_id: int) -> list[int]:
        out = []
        while joint_id > 0:
            out.append(joint_id)
            joint_id = model.parents[joint_id]
        return out

    links: dict[str, list[int]] = {}
    for gi, obj in enumerate(geom.geometryObjects):
        links.setdefault(_link_of(model, obj), []).append(gi)
    link_joint = {name: model.frames[geom.geometryObjects[g[0]].parentFrame].parentJoint for name, g in links.items()}
    excluded = {frozenset(p) for p in settings.exclude}
    for excluded_pair in excluded:
        for link in excluded_pair:
            if link not in links and not model.existFrame(link):
                raise ProfileError(robot.profile.path, "collisions.exclude",
                                   f"unknown link {link!r}; links with collision geometry: {', '.join(links)}")
    candidates: list[tuple[str, str]] = []
    for a, b in itertools.combinations(sorted(links), 2):
        if frozenset((a, b)) in excluded:
            continue
        ca, cb = chain(link_joint[a]), chain(link_joint[b])
        common = set(ca) & set(cb)
        path_a = [j for j in ca if j not in common]
        path_b = [j for j in cb if j not in common]
        if not (controlled & set(path_a + path_b)):
            continue  # rigidly attached to each other while gesturing
        if len(path_a) + len(path_b) <= settings.adjacent_depth:
            continue
        candidates.append((a, b))
    # Geometry pairs of the candidates, evaluated in C++ by pin.computeDistances.
    geom.removeAllCollisionPairs()
    owner_list: list[int] = []
    for k, (a, b) in enumerate(candidates):
        for i in links[a]:
            for j in links[b]:
                geom.addCollisionPair(pin.CollisionPair(i, j))
                owner_list.append(k)
    owners = np.array(owner_list)
    data = model.createData()
    gdata = pin.GeometryData(geom)

    def pair_distances(q_full: np.ndarray) -> np.ndarray:
        pin.computeDistances(model, data, geom, gdata, q_full)
        d = np.array([r.min_distance for r in gdata.distanceResults])
        out = np.full(len(candidates), np.inf)
        np.minimum.at(out, owners, d)
        return out

    at_neutral = pair_distances(np.array(robot.neutral_full))
    # Reachability: the closest each pair comes over seeded random configurations of
    # the controlled joints within their limits.
    rng = np.random.default_rng(settings.reach_seed)
    closest = np.full(len(candidates), np.inf)
    q_full = np.array(robot.neutral_full)
    for _ in range(settings.reach_samples):
        q_full[robot.q_index] = rng.uniform(robot.lower, robot.upper)
        closest = np.minimum(closest, pair_distances(q_full))
    kept: list[tuple[str, str]] = []
    dropped: list[DroppedPair] = []
    # distances recorded to the micrometre, so the curated-pairs file reads back equal
    neutral_um, closest_um = np.round(at_neutral, 6), np.round(closest, 6)
    for k, pair in enumerate(candidates):
        if at_neutral[k] < settings.neutral_clearance_m:
            dropped.append(DroppedPair(pair, DROP_NEUTRAL_CLEARANCE, float(neutral_um[k]), float(neutral_um[k])))
        elif closest[k] > settings.reach_threshold_m:
            dropped.append(DroppedPair(pair, DROP_OUT_OF_REACH, float(closest_um[k]), float(neutral_um[k])))
        else:
            kept.append(pair)
    distance_of = {pair: (float(neutral_um[k]), float(closest_um[k])) for k, pair in enumerate(candidates)}
    excluded_pairs = sorted(tuple(sorted(p)) for p in excluded)
    curation = CollisionCuration(tuple(kept), tuple(dropped), tuple(excluded_pairs),  # type: ignore[arg-type]
                                 tuple(_asymmetries(robot, kept, dropped, distance_of, list(links))))
    curation.log(robot.name)
    return curation


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wavesync-motion"


def pairs_file_name(robot: CurationRobot) -> str:
    """``collision_pairs_<robot>_<key>.json``: the key hashes the profile, the URDF
    and the curation settings, so a stale file is never used."""
    settings = dataclasses.asdict(robot.profile.collisions)
    key = hashlib.sha256(json.dumps([robot.profile_hash, settings], sort_keys=True).encode()).hexdigest()[:20]
    return f"collision_pairs_{robot.name}_{key}.json"


def load_collision_curation(robot: CurationRobot) -> CollisionCuration:
    """The robot's :class:`CollisionCuration`, from its curated-pairs file or a fresh curation.

    Curation samples configurations (about 2 s), so its result is looked up first
    in ``$XDG_CACHE_HOME/wavesync-motion/``, then in the :data:`SHIPPED_PAIRS_FOLDER`
    next to the profile (shipped for the built-in robots, written by
    ``tools/curate_collision_pairs.py``), under :func:`pairs_file_name`; a missing or
    damaged file is passed over, and a fresh curation is cached in the former (a
    read-only cache is not an error). A format-1 file (a bare list of pairs, as
    shipped before the dropped pairs were recorded) is still read; its ``dropped``
    is empty.
    """
    name = pairs_file_name(robot)
    for folder in (_cache_dir(), robot.profile.path.parent / SHIPPED_PAIRS_FOLDER):
        try:
            return CollisionCuration.from_json(json.loads(_paths.child(folder, name).read_text()))
        except (OSError, ValueError, TypeError, KeyError, RecursionError):  # missing or damaged: curate again
            continue
    curation = curate_collision_pairs(robot)
    try:
        write_text_atomic(_paths.child(_cache_dir(), name), curation.to_text())
    except OSError as exc:  # a read-only cache is not an error
        logger.debug("cannot cache collision pairs: %s", exc)
    return curation
