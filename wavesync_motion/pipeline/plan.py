"""The whole job in one call: script + timings (+ audio) + robot + library -> outputs.

::

    result = plan_dialogue(script, timings, robot, library, mode="fluent", seed=0)
    result.plan, result.trajectory, result.timings, result.audio, result.audit
    result.write("out/")      # schedule.json, trajectory.npz/.csv, timings.json,
                              # speech.wav (with audio), audit.json, pulses.png

Steps (``docs/composition.md``):

1. align the timings to the script's words (:func:`~.alignment.align`);
2. per segment with a gesture: retrieve the clip (``library.find(label)``), draw
   its emotion's style from the seed (:func:`~.style.style_for_emotion`, one
   independent seed per segment), and prepare it (:func:`~.preparation.prepare`: the
   style capped to the position limits and to self-collision clearance, the
   nominal duration and the lower bounds, cached on the clip);
   ``fluent`` also retimes it, prepares the library's beat as its fallback and
   targets the emphasized word's intensity peak (:mod:`.speech.prosody`);
3. schedule (:func:`~.wavefront.schedule`);
4. compose (:func:`~.composer.compose`), which may add pauses of its own; ``fluent``:
   when the composed result breaks the pause budget or the co-articulation rule,
   the gesture there is replaced by its beat or dropped (recorded in
   ``plan.dropped``) and steps 3-4 run again;
5. insert every pause into the timings and the audio (:func:`~.pauses.insert_pauses`);
6. audit: limits, self-collision distances, crossover and compression rules.

The steps' parts live beside this module: :mod:`.segment_gestures` (step 2),
:mod:`.pause_budget` (step 4's ``fluent`` rule), :mod:`.dialogue_audit` (step 6) and
:mod:`.result` (:class:`~.result.DialogueResult` and the files it writes).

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
raw ``keyframes`` (n_frames, n_joints) at ``fps`` (see :class:`~.segment_gestures.ClipLike`).
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from typing import cast

import numpy as np

from .._errors import InputError
from ..checks.self_collision import self_collision_clear
from ..gestures.preparation import STYLE_CLEARANCE_M
from ..planning.composition.blends import rest_to_rest_time
from ..planning.composition.cache import ComposeCache, ComposeMemo
from ..planning.composition.composer import compose
from ..planning.composition.params import DEFAULT_RATE_HZ, FINE_TRIM_STEPS, ComposeParams, JointLimits
from ..planning.fluent import FLUENT_START_SHARE
from ..planning.jerkmove import jerk_limited_move
from ..planning.schedule_types import (
    ALIGNMENTS,
    MODES,
    Alignment,
    DroppedGesture,
    GestureRequest,
    Mode,
    SchedulerParams,
)
from ..planning.wavefront import schedule
from ..robot_model.model import Robot
from ..scripting.script import Script
from ..speech import Timings, align, insert_pauses, load_timings
from ..speech.prosody import intensity
from .dialogue_audit import COLLISION_STRIDE, audit_composition
from .pause_budget import give_way, over_budget
from .result import DialogueResult
from .segment_gestures import SegmentGesture, fallback_clip, load_library, pick_gestures, prepare_picked

logger = logging.getLogger(__name__)

__all__ = ["plan_dialogue"]

MAX_COARTICULATION_TRIM = 0.95
"""``fluent``: cap on the composer's trim fraction (rho_C near 1 would allow all of it)."""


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
        timings: :class:`~.timings.Timings` (any word list; aligned to the script
            here) or a path readable by :func:`~.formats.load_timings`.
        robot: a :class:`~.model.Robot` or a robot name / profile path.
        library: anything with ``find(label) -> (clip, how)`` (see the module doc),
            or None for :func:`~.segment_gestures.load_library` of the robot.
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
        compose_cache: a :class:`~.cache.ComposeCache` shared with other dialogues
            planned under the same robot and mode (:mod:`.streaming` keeps one per
            process): the composer's pure answers and the audit's self-distance are
            looked up by their exact inputs, so the result is the one without it.
            None (default): nothing is kept beyond this call.
        self_distance: the audit's smallest self-distance of every sample, computed
            another way (:func:`~.dialogue_audit.audit_composition`); None: in this process.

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
    beat = fallback_clip(library) if fluent else None
    chosen: dict[int, tuple[SegmentGesture, SegmentGesture | None]] = {}
    requests: list[GestureRequest] = []
    spans = script.emphasis_spans
    picked, missing = pick_gestures(script, robot, library, seed, first_segment)
    styled, needs_fb, fb_list, fb_seed = prepare_picked(picked, beat, robot, mode, seed)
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
        over = over_budget(comp, params, cp) if fluent else []
        if not over:
            break
        for item in over:
            requests, note = give_way(requests, item, comp)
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
    :data:`~.preparation.STYLE_CLEARANCE_M` (blends keep the same clearance as styled
    gestures); when they do not, by how much the first configuration that comes closer
    misses it (negative: the composer asks only whether it is >= 0)."""
    def clearance(q: np.ndarray) -> float:
        return self_collision_clear(robot, q, STYLE_CLEARANCE_M)[1] - STYLE_CLEARANCE_M

    return clearance


_CLEARANCES: dict[tuple, Callable[[np.ndarray], float]] = {}


def _clearance(robot: Robot) -> Callable[[np.ndarray], float]:
    """One clearance function per robot profile and collision pairs, so that a
    :class:`~.cache.ComposeCache` answers its questions across dialogues."""
    key = (robot.profile_hash, tuple(tuple(p) for p in robot.collision_pairs))
    if key not in _CLEARANCES:
        _CLEARANCES[key] = _clearance_function(robot)
    return _CLEARANCES[key]


# --------------------------------------------------------------------------- requests and transitions

def _played_as(pair: tuple[SegmentGesture, SegmentGesture | None], fallback: bool) -> SegmentGesture:
    """The segment's gesture as the plan plays it: the requested one or its fallback."""
    if not fallback:
        return pair[0]
    if pair[1] is None:        # the scheduler replaces only requests that carry a fallback
        raise RuntimeError(f"segment {pair[0].segment}: replaced without a fallback")
    return pair[1]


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
    (:attr:`~.cache.ComposeCache.transitions`)."""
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
