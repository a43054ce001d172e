"""The whole job in one call: script + timings (+ audio) + robot + library -> outputs.

::

    result = plan_dialogue(script, timings, robot, library, mode="fluent", seed=0)
    result.plan, result.trajectory, result.timings, result.audio, result.audit
    result.write("out/")      # schedule.json, trajectory.npz/.csv, timings.json,
                              # speech.wav (with audio), audit.json, pulses.png

Steps (``docs/composition.md``):

1. align the timings to the script's words (:func:`~.speech.align`);
2. per segment with a gesture: retrieve the clip (``library.find(label)``), draw
   its emotion's style from the seed (:func:`~.style.style_for_emotion`, one
   independent seed per segment), and prepare it (:func:`~.gesture.prepare`: the
   style capped to the position limits and to self-collision clearance, the
   nominal duration and the lower bounds, cached on the clip);
   ``fluent`` also retimes it, prepares the library's beat as its fallback and
   targets the emphasized word's intensity peak (:mod:`.speech.prosody`);
3. schedule (:func:`~.wavefront.schedule`);
4. compose (:func:`~.compose.compose`), which may add pauses of its own; ``fluent``:
   when the composed result breaks the pause budget or the co-articulation rule,
   the gesture there is replaced by its beat or dropped (recorded in
   ``plan.dropped``) and steps 3-4 run again;
5. insert every pause into the timings and the audio (:func:`~.speech.insert_pauses`);
6. audit: limits, self-collision distances, crossover and compression rules.

**Lower bound.** (``fluent``: the retimed path's minimum within the velocity,
acceleration and jerk limits, :mod:`.retiming`; the rest of this paragraph is the
paper's modes.) The bound given to the scheduler as ``topp_min_duration_s`` is
``max(D_TOPP, D_uniform)`` of the styled clip (the scheduler takes the max with
rho_D * D0): D_TOPP is TOPP-RA's optimal *non-uniform* retiming, but a DMP's tau
scales time *uniformly*, for which :func:`~.limit_checks.uniform_scaling_min_duration`
is the exact bound, and it is never below D_TOPP.  ``schedule.json`` reports both
(``topp_min_duration_s`` is TOPP-RA's own value, ``uniform_min_duration_s`` the
uniform one, ``lower_bound_s`` the scheduler's L_j).

The library is anything with ``find(label) -> (clip, how)``; a clip provides
``label``, ``dmp`` (:class:`~.dmp.DMP`), ``stroke_phase`` and, for ``no_dmp``,
raw ``keyframes`` (n_frames, n_joints) at ``fps`` (see :class:`ClipLike`).
"""
from __future__ import annotations

import hashlib
import io
import logging
import math
import os
from collections.abc import Callable, Collection
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np

from .._errors import InputError
from .._io import staged_outputs, write_json_atomic, write_npz_atomic, write_text_atomic
from ..checks.limit_checks import jerk_ratio
from ..checks.self_collision import min_self_distance, self_collision_clear
from ..gestures.dmp import DMP
from ..gestures.library import GestureLibrary
from ..gestures.preparation import STYLE_CLEARANCE_M, PreparedGesture, prepare_many
from ..planning.compose import (
    DEFAULT_RATE_HZ,
    FINE_TRIM_STEPS,
    ComposeCache,
    ComposeMemo,
    ComposeParams,
    Composition,
    GestureMotion,
    JointLimits,
    Trajectory,
    compose,
    rest_to_rest_time,
)
from ..planning.jerkmove import jerk_limited_move
from ..planning.wavefront import (
    ALIGNMENTS,
    FLUENT_START_SHARE,
    MODES,
    Alignment,
    DroppedGesture,
    GestureRequest,
    Mode,
    Plan,
    SchedulerParams,
    crossover_height,
    schedule,
)
from ..robot_model.robot import Robot
from ..scripting.script import Script
from ..speech import Timings, align, insert_pauses, load_timings, write_wav
from ..speech.prosody import intensity

logger = logging.getLogger(__name__)

__all__ = [
    "MIN_SELF_DISTANCE_M",
    "Audit",
    "ClipLike",
    "DialogueResult",
    "SegmentGesture",
    "audit_composition",
    "crossover_violations",
    "load_library",
    "plan_dialogue",
    "gesture_jobs",
    "prepare_gestures",
]

MIN_SELF_DISTANCE_M = 0.0
"""An audit is ``ok`` only if the convex hulls of the collision pairs never
interpenetrate (distance >= 0 m); the hulls already enclose the meshes."""

COLLISION_STRIDE = 1
"""Self-distances are computed on every ``COLLISION_STRIDE``-th sample (1 = all:
~0.06 ms per sample on the G1's 122 pairs, ~35 ms for scene S2 at 100 Hz)."""

CROSSOVER_TOL = 1e-6
"""Slack on rho_C when counting crossover violations (the scheduler's own margin is 1 ns)."""

COMPRESSION_TOL_S = 1e-9
"""Slack [s] on the lower bound when counting compression violations."""

FALLBACK_LABEL = "beat"
"""``fluent``: the library clip tried in place of a gesture that does not fit the pause
budget, before it is dropped (a beat is short and needs little preparation)."""

FALLBACK_SEED_SEGMENT = 2 ** 32 - 1
"""The segment index whose style seed the fallback beats use (no real segment has it)."""

MAX_COARTICULATION_TRIM = 0.95
"""``fluent``: cap on the composer's trim fraction (rho_C near 1 would allow all of it)."""

_SEED_STREAM = 7
"""SeedSequence key of the per-segment style seeds (independent of other streams)."""


# --------------------------------------------------------------------------- library protocol

class ClipLike(Protocol):
    """What the pipeline needs from a library clip."""

    label: str
    dmp: DMP
    stroke_phase: float
    keyframes: np.ndarray  # raw keyframes [rad], shape (n_frames, n_joints) (``no_dmp``)
    fps: float         # keyframe rate [Hz]


def load_library(robot, path: str | os.PathLike | None = None):
    """The gesture library at ``path``, or at ``robot``'s default folder
    (:func:`~.library.default_folder`: ``library/<name>/`` of the project for a
    profile in ``robots/``, else next to the profile).

    Raises:
        InputError: no library there, naming the folder and how to build it.
    """
    if path is None:
        return GestureLibrary.for_robot(robot)
    return GestureLibrary.load(path, robot)


# --------------------------------------------------------------------------- gestures

@dataclass(frozen=True, eq=False)
class SegmentGesture:
    """One segment's gesture: where it came from and its :class:`~.gesture.PreparedGesture`.

    Attributes:
        segment: segment index.
        requested: the script's action (may differ from the clip's label after retrieval).
        how: how the library found it (``library.find``'s second value).
        seed: the style seed of this segment.
        prepared: the styled, bounded gesture (shared with every other use of the
            same clip and style: it is cached on the clip).
    """

    segment: int
    requested: str
    how: str
    seed: int
    prepared: PreparedGesture

    @property
    def label(self) -> str:
        """The clip's label."""
        return self.prepared.label

    @property
    def emotion(self) -> str | None:
        """The style's emotion (None for raw keyframes)."""
        return self.prepared.emotion

    @property
    def motion(self) -> GestureMotion:
        """What the composer plays."""
        return self.prepared.motion

    @property
    def nominal_duration_s(self) -> float:
        """D0 [s]."""
        return self.prepared.nominal_duration_s

    @property
    def stroke_phase(self) -> float:
        """φ in (0, 1)."""
        return self.prepared.stroke_phase

    @property
    def topp_min_duration_s(self) -> float:
        """TOPP-RA minimum time of the styled path [s]."""
        return self.prepared.topp_min_duration_s

    @property
    def uniform_min_duration_s(self) -> float:
        """Uniform time-scaling minimum [s]."""
        return self.prepared.uniform_min_duration_s

    @property
    def lower_bound_s(self) -> float:
        """The bound passed to the scheduler [s]: max(D_TOPP, D_uniform), or the retimed
        path's minimum in ``fluent`` (:attr:`~.gesture.PreparedGesture.lower_bound_s`)."""
        return self.prepared.lower_bound_s


def _segment_seed(seed: int, segment: int) -> int:
    return int(np.random.SeedSequence([int(seed), _SEED_STREAM, int(segment)]).generate_state(1)[0])


# --------------------------------------------------------------------------- audit

@dataclass(frozen=True)
class Audit:
    """Feasibility and scheduling audit of a composed dialogue (``audit.json``).

    Attributes:
        max_velocity_ratio: max |v| / v_lim over joints and samples (finite differences).
        max_acceleration_ratio: max |a| / a_lim (second differences).
        position_limit_violations: (sample, joint) pairs outside the position limits.
        min_self_distance_m: smallest self-collision distance [m] (convex hulls).
        crossover_violations: consecutive played gestures whose crossover height
            exceeds rho_C (Eq. 8).
        compression_violations: gestures shorter than their lower bound L_j (Eq. 7).
        self_distance_stride: every how many samples the distance was evaluated.
        max_jerk_ratio: max |third difference| / the robot's jerk limit, per joint and
            sample (NaN without a robot); reported in every mode.
        jerk_limited: the mode plans within the jerk limits (``fluent``); only then
            does ``max_jerk_ratio`` enter ``ok`` (the paper's modes know no jerk limit).
        max_torque_ratio: max |tau| / effort limit over joints and samples (RNEA,
            :mod:`.dynamics`; NaN without a robot, 0 when no joint has an effort limit).
        torque_joint: the joint where it peaks ("" when none).
        torque_time_s: the time of the peak [s] (NaN when none).
        torque_limited: the robot's effort limits are enforced
            (:attr:`~.robot.Robot.torque_limited`); only then does
            ``max_torque_ratio`` enter ``ok``.
        ok: all limits respected, no penetration, no crossover or compression violation.
    """

    max_velocity_ratio: float
    max_acceleration_ratio: float
    position_limit_violations: int
    min_self_distance_m: float
    crossover_violations: int
    compression_violations: int
    self_distance_stride: int = 1
    max_jerk_ratio: float = math.nan
    jerk_limited: bool = False
    max_torque_ratio: float = math.nan
    torque_joint: str = ""
    torque_time_s: float = math.nan
    torque_limited: bool = False

    @property
    def limits_ok(self) -> bool:
        """Velocity, acceleration and position limits (and jerk, when jerk-limited, and
        torque, when torque-limited) respected."""
        return self.max_velocity_ratio <= 1.0 and self.max_acceleration_ratio <= 1.0 \
            and self.position_limit_violations == 0 and not (self.jerk_limited and not self.max_jerk_ratio <= 1.0) \
            and not (self.torque_limited and not self.max_torque_ratio <= 1.0)

    @property
    def ok(self) -> bool:
        """See the class docstring."""
        return self.limits_ok and self.min_self_distance_m >= MIN_SELF_DISTANCE_M \
            and self.crossover_violations == 0 and self.compression_violations == 0

    def to_json(self) -> dict[str, Any]:
        """The ``audit.json`` object."""
        d = self.min_self_distance_m
        return {
            "max_velocity_ratio": self.max_velocity_ratio,
            "max_acceleration_ratio": self.max_acceleration_ratio,
            "position_limit_violations": self.position_limit_violations,
            "min_self_distance_m": d if math.isfinite(d) else None,
            "crossover_violations": self.crossover_violations,
            "compression_violations": self.compression_violations,
            "self_distance_stride": self.self_distance_stride,
            "max_jerk_ratio": self.max_jerk_ratio if math.isfinite(self.max_jerk_ratio) else None,
            "jerk_limited": self.jerk_limited,
            "max_torque_ratio": self.max_torque_ratio if math.isfinite(self.max_torque_ratio) else None,
            "torque_joint": self.torque_joint or None,
            "torque_time_s": self.torque_time_s if math.isfinite(self.torque_time_s) else None,
            "torque_limited": self.torque_limited,
            "ok": self.ok,
        }


def crossover_violations(comp: Composition) -> list[int]:
    """Played gestures (plan indices) whose crossover with the previous played one breaks
    rho_C (Eq. 8).

    ``fluent``: a co-articulated pair may overlap beyond rho_C; the rule then holds on
    the played windows, where both pulses reach over the shared transition: the time
    between the windows may take at most
    :attr:`~.wavefront.SchedulerParams.coarticulation_fraction` of the peak gap.
    """
    plan = comp.plan
    played = [(j, w) for j, w in enumerate(comp.windows) if w is not None]
    rho_c = plan.params.rho_C
    out = []
    for (ia, wa), (ib, wb) in zip(played[:-1], played[1:]):
        a, b = plan.gestures[ia], plan.gestures[ib]
        if crossover_height(a.peak_s, a.fall_s, b.peak_s, b.rise_s) <= rho_c + CROSSOVER_TOL:
            continue
        gap = b.peak_s - a.peak_s
        if plan.params.mode == "fluent" and gap > 0 and \
                wb[0] - wa[1] <= plan.params.coarticulation_fraction * gap + CROSSOVER_TOL:
            continue
        out.append(ib)
    return out


def audit_composition(comp: Composition, robot=None, *, stride: int = COLLISION_STRIDE,
                      distances: dict | None = None,
                      self_distance: Callable[[np.ndarray], float] | None = None) -> Audit:
    """Audit a composition: its limit report, self-distances (with ``robot``) and
    the plan's crossover (Eq. 8) and compression (Eq. 7) rules over played gestures.

    ``distances``: a dict (e.g. :attr:`~.compose.ComposeCache.distances`) of the
    smallest self-distance [m] and the torque report by the trajectory's exact samples
    (and the robot and ``stride``), read and filled: both are pure functions of them.
    ``self_distance``: ``q (T, n_joints) -> float``, computing exactly what
    :func:`~.self_collision.min_self_distance` of every sample does, in its own way (the
    streaming planner's splits the samples with its look-ahead helper); for
    ``stride`` 1 only."""
    rep = comp.report
    tr = comp.trajectory
    digest = b""
    if robot is not None and distances is not None:
        h = hashlib.blake2b(robot.profile_hash.encode(), digest_size=16)
        for a in (tr.t, tr.q, tr.qd, tr.qdd):
            a = np.ascontiguousarray(a if a is not None else np.zeros(0), dtype=float)
            h.update(repr(a.shape).encode() + a.tobytes())
        digest = h.digest()
    def smallest() -> float:
        if self_distance is not None and int(stride) == 1:
            return float(self_distance(np.asarray(tr.q)))
        return min_self_distance(robot, tr.q, stride=stride)

    if robot is None:
        dmin = math.inf
    elif distances is None:
        dmin = smallest()
    else:
        if ("distance", int(stride), digest) not in distances:
            distances["distance", int(stride), digest] = smallest()
        dmin = distances["distance", int(stride), digest]
    if rep.max_jerk_ratio is not None:      # jerk-limited: the composer's final check measured it
        rj = rep.max_jerk_ratio
    else:
        rj = jerk_ratio(np.asarray(tr.t), np.asarray(tr.q), robot.jerk_limit) if robot is not None else math.nan
    plan = comp.plan
    xv = len(crossover_violations(comp))
    cv = sum(1 for g in plan.gestures if g.duration_s < g.lower_bound_s - COMPRESSION_TOL_S)
    torque = rep.torque                     # torque-limited: the composer's final check measured it
    if torque is None and robot is not None:
        if distances is None:
            torque = robot.torque_model.report(tr.t, tr.q, tr.qd, tr.qdd)
        else:
            if ("torque", digest) not in distances:
                distances["torque", digest] = robot.torque_model.report(tr.t, tr.q, tr.qd, tr.qdd)
            torque = distances["torque", digest]
    audit = Audit(rep.max_velocity_ratio, rep.max_acceleration_ratio, rep.position_violations, dmin, xv, cv,
                  int(stride), rj, rep.max_jerk_ratio is not None)
    if torque is None:
        return audit
    return replace(audit, max_torque_ratio=torque.max_torque_ratio, torque_joint=torque.joint,
                   torque_time_s=torque.time_s, torque_limited=rep.torque is not None)


# --------------------------------------------------------------------------- result

@dataclass(frozen=True, eq=False)
class DialogueResult:
    """Everything :func:`plan_dialogue` produced.

    Attributes:
        robot_name: the robot's name.
        plan: the final plan (scheduler + composer delays), final timeline.
        composition: the composer's result (blends, windows, lead-in).
        trajectory: the sampled trajectory (t from 0, same clock as the audio).
        timings: word timings with every pause inserted.
        audio: the audio with the pauses (int16, (n_samples,)), or None.
        sample_rate: of ``audio`` [Hz], or None.
        audit: the audit.
        gestures: the prepared gestures, one per plan gesture.
        emphasized_words: per plan gesture, the emphasized word or phrase (or None).
        seed: the seed used.
    """

    robot_name: str
    plan: Plan
    composition: Composition
    trajectory: Trajectory
    timings: Any
    audio: np.ndarray | None
    sample_rate: int | None
    audit: Audit
    gestures: tuple[SegmentGesture, ...]
    emphasized_words: tuple[str | None, ...]
    seed: int
    _siw: Any = field(default=None, repr=False)
    robot_profile: str = ""
    profile_hash: str = ""

    def schedule_json(self) -> dict[str, Any]:
        """The ``schedule.json`` object (:meth:`Plan.to_json` plus the pipeline's fields)."""
        doc = self.plan.to_json(robot=self.robot_name, emphasized_words=list(self.emphasized_words))
        doc.update({"seed": self.seed, "rate_hz": self.trajectory.rate_hz,
                    "lead_in_s": self.composition.lead_in_s})
        if self.profile_hash:      # what a reader of the folder may load (Robot.from_record)
            doc.update({"robot_profile": self.robot_profile, "profile_hash": self.profile_hash})
        for g, pg, w in zip(doc["gestures"], self.gestures, self.composition.windows):
            g["topp_min_duration_s"] = pg.topp_min_duration_s
            g["uniform_min_duration_s"] = pg.uniform_min_duration_s
            if pg.prepared.retimed_min_duration_s is not None:
                g["retimed_min_duration_s"] = pg.prepared.retimed_min_duration_s
            g["emotion"] = pg.emotion
            g["requested_action"] = pg.requested
            g["played_s"] = None if w is None else [w[0], w[1]]
        doc["blends"] = [{"kind": b.kind, "before": b.before, "after": b.after, "t0_s": b.t0_s,
                          "duration_s": b.duration_s, "delay_s": b.delay_s} for b in self.composition.blends]
        return doc

    def timings_json(self) -> dict[str, Any]:
        """The ``timings.json`` object: the shifted words and the pauses."""
        doc = self.timings.to_json()
        doc["pauses"] = [{"word_index": int(p.word_index), "delay_s": float(p.delay_s)} for p in self.plan.pauses]
        doc["total_delay_s"] = self.plan.total_delay_s
        if self.audio is not None and self.sample_rate:
            doc["audio_duration_s"] = round(len(self.audio) / self.sample_rate, 6)
        return doc

    def write(self, out_dir: str | os.PathLike, *, plot: bool = True) -> list[Path]:
        """Write every output file into ``out_dir``; returns their paths.

        All or nothing (:func:`~._io.staged_outputs`): the files are written into a
        staging folder beside ``out_dir``, which then replaces ``out_dir`` as a whole
        (an existing output folder's old files never mix with the new ones). A
        failure leaves ``out_dir`` as it was.

        Raises:
            InputError: ``out_dir`` is a non-empty folder that is not a wavesync output folder.
            OutputError: the disk is full, read-only, ...
        """
        out = Path(out_dir)
        with staged_outputs(out) as tmp:
            names = self.write_files(tmp, plot=plot)
        return [out / n for n in names]

    def write_files(self, folder: Path, *, plot: bool = True) -> list[str]:
        """Write the output files into an existing (staging) ``folder``; their names, sorted."""
        tr = self.trajectory
        write_json_atomic(folder / "schedule.json", self.schedule_json())
        derivatives = {k: np.asarray(v) for k, v in (("qd", tr.qd), ("qdd", tr.qdd)) if v is not None}
        write_npz_atomic(folder / "trajectory.npz", t=np.asarray(tr.t), q=np.asarray(tr.q),
                         joint_names=np.array(tr.joint_names), rate=np.float64(tr.rate_hz), **derivatives)
        write_text_atomic(folder / "trajectory.csv", trajectory_csv(tr))
        write_json_atomic(folder / "timings.json", self.timings_json())
        if self.audio is not None and self.sample_rate:
            write_wav(folder / "speech.wav", self.audio, self.sample_rate)
        write_json_atomic(folder / "audit.json", self.audit.to_json())
        if plot:
            self.plot_pulses(folder / "pulses.png")
        return sorted(f.name for f in folder.iterdir() if f.is_file())

    def plot_pulses(self, path: Path) -> None:
        """Write ``pulses.png`` (the schedule, see :func:`~.plots.plot_pulses`) to ``path``."""
        from ..outputs.plots import plot_pulses  # looked up per call (tests patch it)

        plot_pulses(self.plan, path, title=f"{self.robot_name}: {self.plan.params.mode}, {self.plan.params.alignment}; "
                                           f"total delay {1e3 * self.plan.total_delay_s:.0f} ms, "
                                           f"audit {'ok' if self.audit.ok else 'NOT ok'}")


def trajectory_csv(tr: Trajectory) -> str:
    """CSV text: header ``t,<joint names>``, one row per sample, 9 significant digits."""
    buf = io.StringIO()
    buf.write(",".join(("t",) + tuple(tr.joint_names)) + "\n")
    np.savetxt(buf, np.column_stack([tr.t, tr.q]), delimiter=",", fmt="%.9g")
    return buf.getvalue()


# --------------------------------------------------------------------------- the pipeline

def plan_dialogue(script, timings, robot, library, *, mode: str = "fluent", alignment: str = "stroke",
                  seed: int = 0, rate_hz: float = DEFAULT_RATE_HZ, audio: np.ndarray | None = None,
                  sample_rate: int | None = None, scheduler: SchedulerParams | None = None,
                  compose_params: ComposeParams | None = None,
                  collision_stride: int = COLLISION_STRIDE, first_segment: int = 0,
                  compose_cache: ComposeCache | None = None,
                  self_distance: Callable[[np.ndarray], float] | None = None) -> DialogueResult:
    """Schedule, compose and audit a dialogue.

    Args:
        script: a :class:`~.script.Script` or a path to a script JSON file.
        timings: :class:`~.speech.Timings` (any word list; aligned to the script
            here) or a path readable by :func:`~.speech.load_timings`.
        robot: a :class:`~.robot.Robot` or a robot name / profile path.
        library: anything with ``find(label) -> (clip, how)`` (see the module doc),
            or None for :func:`load_library` of the robot.
        mode: ``fluent`` (default: speech first, docs/fluent.md), ``full`` (the
            paper), ``no_siw``, ``no_dmp`` or ``no_wavefront``.
        alignment: ``stroke`` or ``overlap``.
        seed: non-negative integer; the same inputs and seed give the same outputs.
        rate_hz: control rate of the trajectory [Hz].
        audio: the speech, int16 (n_samples,), or None.
        sample_rate: of ``audio`` [Hz].
        scheduler: scheduler parameters (rho_D, rho_C, sigma, ...); ``mode`` and
            ``alignment`` override its own.
        compose_params: composer parameters; ``rate_hz`` and the audio rate override.
        collision_stride: self-distance evaluation stride (1 = every sample).
        first_segment: index of the script's first segment within a longer dialogue
            that is planned piece by piece (:mod:`.streaming`): segment ``j`` draws
            the style seed of segment ``first_segment + j``, so a piece styles its
            gestures as the whole dialogue planned at once would. 0 for a whole script.
        compose_cache: a :class:`~.compose.ComposeCache` shared with other dialogues
            planned under the same robot and mode (:mod:`.streaming` keeps one per
            process): the composer's pure answers and the audit's self-distance are
            looked up by their exact inputs, so the result is the one without it.
            None (default): nothing is kept beyond this call.
        self_distance: the audit's smallest self-distance of every sample, computed
            another way (:func:`audit_composition`); None: in this process.

    Raises:
        InputError: bad inputs (unknown mode, unalignable timings, missing clip, ...).
        InfeasibleGesture: a gesture or blend cannot respect the robot's limits
            (subclasses: ``ToppraFailure``, ``InfeasibleBlend``).
        InfeasibleTrajectory: the composed trajectory fails its limit check; nothing
            is returned (or written).

    ``no_wavefront``: the scheduler does not resolve conflicts, so a later gesture
    cuts in at the (clamped) crossover; the composer still bridges every cut with a
    C2 blend within the limits (lengthened, with a pause, if needed), because the
    robot's limits are not part of the ablation.  The audit then reports the
    crossover violations and ``ok`` is False.
    """
    if mode not in MODES:
        raise InputError("plan_dialogue", "mode", f"expected one of {MODES}, got {mode!r}")
    if alignment not in ALIGNMENTS:
        raise InputError("plan_dialogue", "alignment", f"expected one of {ALIGNMENTS}, got {alignment!r}")
    if int(seed) != seed or seed < 0:
        raise InputError("plan_dialogue", "seed", f"expected a non-negative integer, got {seed!r}")
    if int(first_segment) != first_segment or first_segment < 0:
        raise InputError("plan_dialogue", "first_segment", f"expected a non-negative integer, got {first_segment!r}")
    if not isinstance(script, Script):
        script = Script.from_json(script)
    if not isinstance(robot, Robot):
        robot = Robot.load(robot)
    if not isinstance(timings, Timings):
        timings = load_timings(timings, audio, sample_rate)
    if library is None:
        library = load_library(robot)
    timings = align(script, timings)
    fluent = mode == "fluent"
    limits = JointLimits.from_robot(robot, jerk=fluent)
    params = replace(scheduler or SchedulerParams(), mode=cast(Mode, mode), alignment=cast(Alignment, alignment))
    cp = compose_params or ComposeParams()
    if fluent:     # co-articulated hand-overs may take the share of the gap that rho_C allows
        cp = replace(cp, max_trim_fraction=min(MAX_COARTICULATION_TRIM, params.coarticulation_fraction),
                     transitions="jerk_limited", max_start_trim_fraction=FLUENT_START_SHARE,
                     trim_steps=FINE_TRIM_STEPS)
    cp = replace(cp, rate_hz=float(rate_hz), audio_rate_hz=int(sample_rate) if audio is not None and sample_rate
                 else cp.audio_rate_hz)

    # ---- gestures (fluent: retimed, with a beat to fall back on, strokes on the intensity peak)
    contour = intensity(audio, int(sample_rate)) if fluent and audio is not None and sample_rate else None
    beat = _fallback_clip(library) if fluent else None
    chosen: dict[int, tuple[SegmentGesture, SegmentGesture | None]] = {}
    requests: list[GestureRequest] = []
    spans = script.emphasis_spans
    picked, missing = _pick_gestures(script, robot, library, seed, first_segment)
    styled, needs_fb, fb_list, fb_seed = _prepare_picked(picked, beat, robot, mode, seed)
    fb_prepared = iter(fb_list)
    for (j, seg, _, how, seg_seed), one, need in zip(picked, styled, needs_fb):
        pg = SegmentGesture(j, seg.action, how, seg_seed, one)
        fb = SegmentGesture(j, seg.action, "fallback", fb_seed, next(fb_prepared)) if need else None
        chosen[j] = (pg, fb)
        target_s = None
        if contour is not None and spans[j] is not None:
            a, b = spans[j]
            target_s = contour.peak(timings.words[a].start_s, timings.words[b].end_s)
        requests.append(_request(pg, spans[j], target_s, None if fb is None else _request(fb, spans[j], target_s)))

    # ---- words, schedule and composition; fluent: within the pause budget
    seg_of = script.segment_of_word
    words = [replace(w, alpha=a, segment=s) for w, a, s in zip(timings.words, script.weights, seg_of)]

    clearance = _clearance(robot) if compose_cache is not None else _clearance_function(robot)
    transition = _transition(robot, limits, cp, compose_cache.transitions if compose_cache is not None else None) \
        if fluent else None
    # a recomposition reuses what the earlier ones computed (and a cache, what other dialogues did)
    memo = compose_cache.memo(limits) if compose_cache is not None else ComposeMemo()
    extra_dropped: list[DroppedGesture] = []
    while True:
        plan = schedule(words, requests, params, transition)
        prepared = [_played_as(chosen[g.segment], g.replaces is not None) for g in plan.gestures]
        comp = compose(plan, [pg.motion for pg in prepared], limits, cp, clearance=clearance, memo=memo)
        over = _over_budget(comp, params, cp) if fluent else []
        if not over:
            break
        for item in over:
            requests, note = _give_way(requests, item, comp)
            earlier = next((d for d in extra_dropped if d.segment == note.segment), None)
            if earlier is not None:   # its fallback gave way too: one record, the requested gesture dropped
                extra_dropped.remove(earlier)
                note = DroppedGesture(note.segment, earlier.label, "dropped", None,
                                      f"{earlier.reason}; its fallback {earlier.replacement!r}: {note.reason}")
            extra_dropped.append(note)
            if note.action == "replaced":
                chosen[note.segment] = (cast(SegmentGesture, chosen[note.segment][1]), None)
    if extra_dropped or missing:
        merged = tuple(sorted(tuple(missing) + comp.plan.dropped + tuple(extra_dropped), key=lambda d: d.segment))
        comp = replace(comp, plan=replace(comp.plan, dropped=merged))
    emphasized = [script.segments[g.segment].emphasized_word for g in comp.plan.gestures]

    # ---- speech with the pauses (the scheduler's, the composer's and the lead-in)
    new_timings, new_audio = insert_pauses(timings, audio, sample_rate if audio is not None else None,
                                           [(p.word_index, p.delay_s) for p in comp.plan.pauses])
    audit = audit_composition(comp, robot, stride=collision_stride,
                              distances=compose_cache.distances if compose_cache is not None else None,
                              self_distance=self_distance)
    if not audit.ok:
        logger.warning("audit not ok: %s", audit.to_json())
    return DialogueResult(robot.name, comp.plan, comp, comp.trajectory, new_timings, new_audio,
                          int(sample_rate) if audio is not None and sample_rate else None, audit,
                          tuple(prepared), tuple(emphasized), int(seed),
                          robot_profile=str(robot.profile.path), profile_hash=robot.profile_hash)


def _clearance_function(robot: Robot) -> Callable[[np.ndarray], float]:
    """``clearance(q (K, n_joints)) -> float`` [m]: how far the configurations stay beyond
    :data:`~.gesture.STYLE_CLEARANCE_M` (blends keep the same clearance as styled
    gestures); when they do not, by how much the first configuration that comes closer
    misses it (negative: the composer asks only whether it is >= 0)."""
    def clearance(q: np.ndarray) -> float:
        return self_collision_clear(robot, q, STYLE_CLEARANCE_M)[1] - STYLE_CLEARANCE_M

    return clearance


_CLEARANCES: dict[tuple, Callable[[np.ndarray], float]] = {}


def _clearance(robot: Robot) -> Callable[[np.ndarray], float]:
    """One clearance function per robot profile and collision pairs, so that a
    :class:`~.compose.ComposeCache` answers its questions across dialogues."""
    key = (robot.profile_hash, tuple(tuple(p) for p in robot.collision_pairs))
    if key not in _CLEARANCES:
        _CLEARANCES[key] = _clearance_function(robot)
    return _CLEARANCES[key]


# --------------------------------------------------------------------------- gestures

_Picked = tuple[int, Any, Any, str, int]
"""(segment index, segment, clip, how the library found it, style seed)."""


def _pick_gestures(script: Script, robot: Robot, library, seed: int, first_segment: int
                   ) -> tuple[list[_Picked], list[DroppedGesture]]:
    """The clip of each segment with an action, and the records of the actions the
    library lacks (replaced within type, or none)."""
    picked: list[_Picked] = []
    missing: list[DroppedGesture] = []
    for j, seg in enumerate(script.segments):
        if seg.action is None:
            continue
        found = library.find(seg.action)
        clip, how = found if isinstance(found, tuple) else (found, "label")
        if clip is None and how == "none":
            missing.append(_missing_gesture(j, seg.action, None, robot.name))
            continue
        if clip is None:
            raise InputError("library", seg.action, f"no clip for the action of segment {j}")
        if how == "type":
            missing.append(_missing_gesture(j, seg.action, clip, robot.name))
        picked.append((j, seg, clip, str(how), _segment_seed(seed, int(first_segment) + j)))
    return picked, missing


def _picked_jobs(picked: list[_Picked], beat: Any, seed: int
                 ) -> tuple[list[tuple[Any, str | None, int]], list[bool], list[tuple[Any, str | None, int]], int]:
    """What the picked gestures need prepared: their ``(clip, emotion, style seed)``,
    whether each needs a fallback beat, the beats' jobs (one per gesture that needs
    one, in order) and the beats' style seed."""
    # one beat per emotion (its style drawn from the dialogue's seed), prepared once and
    # shared by every segment: a fallback is small, and most are never played
    fb_seed = _segment_seed(seed, FALLBACK_SEED_SEGMENT)
    jobs = [(clip, seg.emotion, seg_seed) for _, seg, clip, _, seg_seed in picked]
    needs_fb = [beat is not None and str(beat.label) != str(clip.label) for _, _, clip, _, _ in picked]
    fallbacks = [(beat, seg.emotion, fb_seed) for (_, seg, *_), need in zip(picked, needs_fb) if need]
    return jobs, needs_fb, fallbacks, fb_seed


def _prepare_picked(picked: list[_Picked], beat: Any, robot: Robot, mode: str, seed: int
                    ) -> tuple[list[PreparedGesture], list[bool], list[PreparedGesture], int]:
    """The picked gestures prepared, whether each needs a fallback beat, the beats
    (one per gesture that needs one, in order) and the beats' style seed."""
    jobs, needs_fb, fallback_jobs, fb_seed = _picked_jobs(picked, beat, seed)
    styled = prepare_many(jobs, robot, raw=mode == "no_dmp", retime=mode == "fluent")   # in parallel on long dialogues
    fallbacks = prepare_many(fallback_jobs, robot, retime=True)
    return styled, needs_fb, fallbacks, fb_seed


def prepare_gestures(script: Script, robot: Robot, library, *, mode: str = "fluent", seed: int = 0,
                     first_segment: int = 0, segments: Collection[int] | None = None) -> None:
    """Prepare the gestures :func:`plan_dialogue` of the same arguments will prepare
    (each segment's clip and style, ``fluent``'s fallback beats), ahead of it: they are
    cached on their clips, where :func:`plan_dialogue` then finds them. They depend on
    the script alone, not on the speech, so the streaming planner prepares them while
    the speech is being synthesized, and those of a sentence's first segments while the
    rest of the sentence is still arriving.

    Args:
        segments: indices into ``script.segments`` of the segments whose gestures to
            prepare (None: all). A gesture depends on its segment's action, emotion
            and index alone, so a script of the first segments of a text prepares
            those segments' gestures of the whole text.

    Raises:
        InputError, InfeasibleGesture: as :func:`plan_dialogue` would.
    """
    jobs = gesture_jobs(script, robot, library, mode=mode, seed=seed, first_segment=first_segment,
                        segments=segments)
    for raw, retime in dict.fromkeys((raw, retime) for *_, raw, retime in jobs):     # in parallel on long scripts
        prepare_many([(clip, style, style_seed) for clip, style, style_seed, r, t in jobs if (r, t) == (raw, retime)],
                     robot, raw=raw, retime=retime)


def gesture_jobs(script: Script, robot: Robot, library, *, mode: str = "fluent", seed: int = 0,
                 first_segment: int = 0, segments: Collection[int] | None = None
                 ) -> list[tuple[Any, str | None, int, bool, bool]]:
    """What :func:`prepare_gestures` of the same arguments prepares, as
    ``(clip, emotion, style seed, raw, retime)`` arguments of :func:`~.gesture.prepare`:
    the segments' gestures, then ``fluent``'s fallback beats (one per emotion, for the
    gestures that are not the beat itself, as :func:`plan_dialogue` prepares them).

    Raises:
        InputError: as :func:`plan_dialogue` would.
    """
    picked, _ = _pick_gestures(script, robot, library, seed, first_segment)
    if segments is not None:
        wanted = set(segments)
        picked = [p for p in picked if p[0] in wanted]
    jobs, _, fallbacks, _ = _picked_jobs(picked, _fallback_clip(library) if mode == "fluent" else None, seed)
    raw, retime = mode == "no_dmp", mode == "fluent"
    return [(*job, raw, retime) for job in jobs] + [(*job, False, True) for job in fallbacks]


# --------------------------------------------------------------------------- fluent helpers

def _played_as(pair: tuple[SegmentGesture, SegmentGesture | None], fallback: bool) -> SegmentGesture:
    """The segment's gesture as the plan plays it: the requested one or its fallback."""
    if not fallback:
        return pair[0]
    if pair[1] is None:        # the scheduler replaces only requests that carry a fallback
        raise RuntimeError(f"segment {pair[0].segment}: replaced without a fallback")
    return pair[1]


def _missing_gesture(segment: int, action: str, clip: Any, robot_name: str) -> DroppedGesture:
    """The record of a gesture the library lacks: replaced by ``clip``, another of its
    type (``library.find``'s ``"type"``), or dropped when ``clip`` is None."""
    from ..gestures.library import SAME_TYPE_FALLBACK, requested_type

    kind = requested_type(action)
    if clip is None:
        if kind is None:
            why = f"no gesture for {action!r} and no beat to fall back on"
        elif kind in SAME_TYPE_FALLBACK:
            why = f"no {action!r} gesture and no other {kind}"
        else:
            why = f"no {action!r} gesture (a missing {kind} gesture has no stand-in)"
        return DroppedGesture(segment, action, "dropped", None, f"the {robot_name} library has {why}")
    return DroppedGesture(segment, action, "replaced", str(clip.label),
                          f"the {robot_name} library has no {action!r} gesture; {clip.label!r} is another {kind}")


def _fallback_clip(library) -> Any:
    """The clip the ``fluent`` mode falls back on: the library's :data:`FALLBACK_LABEL`
    clip, else another clip of type beat; None when the library has no beat (the
    gesture is then dropped rather than replaced by a gesture of another type)."""
    try:
        found = library.find(FALLBACK_LABEL)
    except InputError:
        return None
    clip, how = found if isinstance(found, tuple) else (found, "label")
    if clip is None:
        return None
    is_beat = str(getattr(clip, "label", "")) == FALLBACK_LABEL or getattr(clip, "type", None) == "beat"
    return clip if is_beat else None


def _request(pg: SegmentGesture, span: tuple[int, int] | None, target_s: float | None,
             fallback: GestureRequest | None = None) -> GestureRequest:
    return GestureRequest(segment=pg.segment, nominal_duration_s=pg.nominal_duration_s,
                          stroke_phase=pg.stroke_phase, topp_min_duration_s=pg.lower_bound_s,
                          target_words=span, label=pg.label, target_s=target_s,
                          stroke_pose=pg.prepared.stroke_pose, fallback=fallback)


def _transition(robot: Robot, limits: JointLimits, cp: ComposeParams, shared: dict | None = None):
    """The scheduler's stroke-to-stroke transition estimate [s]: the composer's own
    jerk-limited move between the two stroke poses at rest (the rest pose for None),
    at least the composer's shortest blend. ``shared``: a dict of these estimates by
    the exact poses and parameters, kept across dialogues under the same limits
    (:attr:`~.compose.ComposeCache.transitions`)."""
    rest = np.asarray(robot.neutral, dtype=float)
    zero = np.zeros_like(rest)
    cache: dict[tuple[int, int], float] = {}

    def transition(a: GestureRequest | None, b: GestureRequest) -> float:
        qa = rest if a is None or a.stroke_pose is None else np.asarray(a.stroke_pose)
        qb = rest if b.stroke_pose is None else np.asarray(b.stroke_pose)
        key = (id(a.stroke_pose) if a is not None else 0, id(b.stroke_pose))
        exact = (qa.tobytes(), qb.tobytes(), cp.min_blend_s, cp.limit_fraction) if shared is not None else None
        if key not in cache and exact in (shared or {}):
            cache[key] = shared[exact]          # type: ignore[index]
        if key not in cache:
            assert limits.jerk is not None
            move = jerk_limited_move((qa, zero, zero), (qb, zero, zero), limits.velocity, limits.acceleration,
                                     limits.jerk)
            t = move.duration_s if move is not None else rest_to_rest_time(qb - qa, limits, cp.limit_fraction)
            cache[key] = max(cp.min_blend_s, t)
            if shared is not None:
                shared[exact] = cache[key]
        return cache[key]

    return transition


def _over_budget(comp: Composition, params: SchedulerParams, cp: ComposeParams) -> list[tuple[int, str]]:
    """The played gestures (plan indices) that, after composition, break the budget or
    the co-articulation rule, each with why; empty when all is within it.

    Local breaks first, all of them at once (each is a property of one boundary): the
    lead-in, each boundary's own pause, each co-articulated hand-over; when only the
    total is over, the gesture with the largest pause. The composer rounds its delays
    up to whole audio samples: one sample of slack each."""
    tol = 1.0 / cp.audio_rate_hz if cp.audio_rate_hz else 1e-9
    played = [j for j, w in enumerate(comp.windows) if w is not None]

    def why(pause: float, budget: float) -> str:
        return f"its transition needed a {1e3 * pause:.0f} ms pause after composition (budget {1e3 * budget:.0f} ms)"

    local: dict[int, str] = {}
    if played and comp.lead_in_s > params.max_lead_in_s + tol:
        local[played[0]] = why(comp.lead_in_s, params.max_lead_in_s)
    for j, g in enumerate(comp.plan.gestures):
        if g.delay_s > params.max_pause_s + tol:
            local.setdefault(j, why(g.delay_s, params.max_pause_s))
    for j in crossover_violations(comp):
        local.setdefault(j, "its co-articulated transition took more of the stroke-to-stroke gap than rho_C allows")
    if local:
        return sorted(local.items())
    words = comp.plan.words
    speech = (words[-1].end_s - words[0].start_s - comp.plan.total_delay_s) if words else 0.0
    total = comp.plan.total_delay_s
    if played and total > params.max_silence_fraction * speech + tol * (1 + len(played)):
        own = [(comp.lead_in_s if j == played[0] else 0.0) + comp.plan.gestures[j].delay_s for j in played]
        k = int(np.argmax(own))
        return [(played[k], f"the total silence ({1e3 * total:.0f} ms) exceeded "
                            f"{100 * params.max_silence_fraction:.1f} % of the speech; "
                            f"its pause was the largest ({1e3 * own[k]:.0f} ms)")]
    return []


def _give_way(requests: list[GestureRequest], over: tuple[int, str], comp: Composition
              ) -> tuple[list[GestureRequest], DroppedGesture]:
    """The requests with the over-budget gesture replaced by its fallback (if it is not
    already played as one) or dropped, and the record of it."""
    j, why = over
    g = comp.plan.gestures[j]
    out = []
    note = None
    for r in requests:
        if r.segment != g.segment:
            out.append(r)
        elif g.replaces is None and r.fallback is not None:
            out.append(r.fallback)        # the same segment, targets and words; no fallback of its own
            note = DroppedGesture(g.segment, r.label, "replaced", r.fallback.label, why)
        else:
            note = DroppedGesture(g.segment, g.replaces or r.label, "dropped", None, why)
    assert note is not None
    return out, note
