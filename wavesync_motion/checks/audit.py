"""Audit the kinematic feasibility of gesture clips, libraries and schedules.

    wavesync audit (LIBRARY_DIR | OUT_DIR | CLIP.npz | CLIP.json) [--robot g1] [--json FILE] [--plots DIR]

(``python tools/audit_feasibility.py`` runs the same.)

What is checked, against the robot's *effective* limits (URDF limits minus the
profile's position margin, profile velocity/acceleration limits):

* **library** (a folder with ``manifest.json``, or one ``<label>.json`` clip file):
  every clip at the identity style, at the largest amplitude of the emotion table,
  and at the low and high corners of every emotion's ranges (``style.EMOTION_RANGES``),
  each prepared by :func:`~wavesync_motion.gestures.preparation.prepare`, the function the
  pipeline schedules with (style capped to the position limits and to self-collision
  clearance, nominal duration, lower bounds). Per case: position
  margin, velocity and acceleration ratios of the rollout at the *shortest duration
  the scheduler may give it*, L = max(rho_D * D0, D_TOPP) (Eq. 7), and at D0; the
  TOPP-RA minimum D_TOPP against rho_D * D0 (``binding`` when TOPP-RA, not rho_D,
  sets L); the shortest uniform time scaling that respects the limits against L;
  the self-collision minimum distance; the raw keyframes (``no_dmp``) at the clip's
  nominal duration; and the stored D_TOPP against a recomputation (stale libraries).
* **schedule output** (a folder with ``schedule.json`` and ``trajectory.npz``): the
  same limits on the composed trajectory (positions, velocities and accelerations by
  finite differences at the control rate, self-collision distances), plus the
  crossover rule (Eq. 8) between consecutive gestures and the compression bounds
  (Eq. 7) of every gesture in ``schedule.json``. In the ``no_wavefront`` ablation
  the crossover rule is not enforced by design: breaks are reported as ``ablation``,
  not as violations.
* **robot-space clip** (``.npz`` with ``joint_names``, ``q``, ``fps``): every limit
  excursion, by joint and by run of consecutive frames (position, velocity,
  acceleration; self-collision by frame).

Wherever velocities and accelerations are checked, so are the joint torques
(``torque_ratio``: Pinocchio's RNEA on the sampled motion, fixed base, gravity on,
against the URDF's effort limits intersected with the profile's ``[limits.effort]``;
see :mod:`wavesync_motion.robot_model.dynamics`); a ratio over 1 is a violation.

A table goes to stdout, JSON with every finding on request, per-joint plots on
request. Violations are counted one way: one per failed check (per case for library
styles), each check over sampled frames saying how many frames fail it; the last line
sums them up by check. By default the output fits one screen (at most
``TABLE_ROWS`` findings and ``EXCURSION_ROWS`` excursion runs, the worst first, then
the summary line); ``--all`` prints every row (for a library, every case). Exit code
1 when anything is violated, 0 otherwise (2 on bad input).

The findings and the limit checks they come from are :mod:`~.findings`'s; the
tables, the summary line and the JSON are :mod:`~.audit_report`'s; the options and
the printing are the CLI's (:mod:`wavesync_motion.cli.audit`).
"""
from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InfeasibleGesture, InputError
from .._io import read_json
from ..gestures.clip import Clip
from ..gestures.preparation import IDENTITY_STYLE, PreparedGesture, prepare
from ..gestures.store import GestureLibrary
from ..gestures.style import EMOTION_RANGES, Style
from ..mocap.robot_motion import load_robot_motion
from ..planning.pulses import crossover_height, crossover_time
from ..planning.schedule_types import DEFAULT_RHO_D
from ..planning.trajectory import load_trajectory as read_trajectory
from ..robot_model.model import Robot, recorded_robot
from .findings import (
    ABLATION,
    BINDING,
    OK,
    RATIO_TOL,
    VIOLATION,
    Excursion,
    Finding,
    collision_finding,
    excursion_runs,
    excursions,
    finding,
    limit_findings,
    self_distances,
)

logger = logging.getLogger(__name__)

__all__ = ["audit", "audit_clip", "audit_keyframes", "audit_output", "audit_robot_clip", "audit_schedule_json",
           "load_clips", "load_trajectory", "style_cases"]

CONTROL_RATE_HZ = 100.0
"""Rate [Hz] at which library rollouts are sampled (the composer's control rate)."""

TIME_TOL_S = 1e-6
"""Slack [s] in the schedule's duration and window comparisons (the JSON rounds)."""

TOPP_STALE_REL_TOL = 0.02
"""A stored TOPP-RA minimum more than 2 % below a recomputation is stale."""


# --------------------------------------------------------------------------- library

def style_cases(clip) -> list[tuple[str, Style]]:
    """(name, Style) of every audited style: identity, maximal amplitude, emotion corners."""
    cases: list[tuple[str, Style]] = [("identity", IDENTITY_STYLE)]
    amp = max(r.amplitude[1] for r in EMOTION_RANGES.values())
    cases.append((f"max_amplitude({amp:g})", dataclasses.replace(IDENTITY_STYLE, amplitude=amp)))
    for emotion, r in EMOTION_RANGES.items():
        for corner, k in (("low", 0), ("high", 1)):
            cases.append((f"{emotion}:{corner}", Style(emotion=emotion, amplitude=r.amplitude[k], tempo=r.tempo[k],
                                                     anticipation=r.anticipation[k], offset=r.offset[k],
                                                     perturbation=r.perturbation[k], seed=0)))
    return cases


def _sample(g: PreparedGesture, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(t, q)`` of a prepared gesture played in ``duration_s`` [s] at the control rate."""
    t = np.arange(0.0, duration_s + 1e-12, 1.0 / CONTROL_RATE_HZ)
    if duration_s - t[-1] > 1e-9:
        t = np.append(t, duration_s)
    return t, g.motion.sample(t, duration_s)[0]


def audit_keyframes(clip) -> list[Finding]:
    """The raw keyframes as the ``no_dmp`` ablation plays them.

    Positions of the frames themselves; velocities and accelerations of the clamped
    cubic spline through them (:func:`~wavesync_motion.gestures.preparation.prepare` with
    ``raw=True``) sampled at the control rate at D = max(D0, D_TOPP, D_uniform), the
    duration the scheduler gives it (D0 = the frames at their own rate). The frames'
    own finite-difference ratios (retargeting output at the demo rate) are reported
    as ``binding`` when above 1: the spline and the slow-down are what is played.
    """
    robot, label = clip.robot, clip.label
    q = np.asarray(clip.keyframes)
    raw = limit_findings(robot, clip.keyframe_times_s, q, label, "keyframes")
    out = [raw[0]] + [dataclasses.replace(f, status=BINDING, where=f.where + " (raw frames)") if f.violated else f
                      for f in raw[1:]]
    g = prepare(clip, None, robot, raw=True)
    d0 = g.motion.nominal_duration_s
    d = max(d0, g.topp_min_duration_s, g.uniform_min_duration_s)
    out.append(Finding(label, "keyframes", "lower_bound_s", d, d0, OK if d == d0 else BINDING,
                       f"no_dmp duration (D_TOPP {g.topp_min_duration_s:.3f}, D_uniform "
                       f"{g.uniform_min_duration_s:.3f}, D0 {d0:.3f})"))
    t, qs = _sample(g, d)
    out += limit_findings(robot, t, qs, label, "keyframes", suffix="@L")[1:]
    return out


def audit_clip(clip, rho_D: float = DEFAULT_RHO_D, emotions: bool = True,
               collisions: bool = True) -> tuple[list[Finding], dict[str, Any]]:
    """Every check of one library clip (see the module docstring).

    Returns the findings and, for plots, the worst-case rollout ``{"t", "q", "case"}``
    (the case with the highest velocity or acceleration ratio at L).
    """
    robot, label = clip.robot, clip.label
    out: list[Finding] = []
    worst: dict[str, Any] = {"score": -1.0}
    # the stored nominal D_TOPP against a recomputation on the nominal path
    fresh = prepare(clip, IDENTITY_STYLE, robot, collisions=False).topp_min_duration_s
    out.append(finding(label, "identity", "topp_stored_s", clip.topp_min_duration_s, fresh,
                       clip.topp_min_duration_s >= fresh * (1 - TOPP_STALE_REL_TOL), "stored vs recomputed"))
    out += audit_keyframes(clip)
    cases = style_cases(clip) if emotions else style_cases(clip)[:2]
    for name, style in cases:
        try:
            g = prepare(clip, style, robot, collisions=collisions)
        except InfeasibleGesture as exc:
            out.append(Finding(label, name, "style_feasible", math.nan, math.nan, VIOLATION, str(exc)))
            continue
        assert g.style is not None
        d0, d_topp, d_uniform = g.nominal_duration_s, g.topp_min_duration_s, g.uniform_min_duration_s
        lower = max(rho_D * d0, d_topp, d_uniform)
        capped_note = "amplitude capped; " if g.style.amplitude < style.amplitude else ""
        out.append(Finding(label, name, "topp_vs_rho_D_s", d_topp, rho_D * d0,
                           OK if d_topp <= rho_D * d0 else BINDING, capped_note + "D_TOPP vs rho_D*D0"))
        setter = ("rho_D" if lower == rho_D * d0 else "TOPP-RA" if lower == d_topp else "uniform scaling")
        out.append(Finding(label, name, "lower_bound_s", lower, rho_D * d0, OK if setter == "rho_D" else BINDING,
                           f"L set by {setter} (D_TOPP {d_topp:.3f}, D_uniform {d_uniform:.3f}, D0 {d0:.3f})"))
        t, q = _sample(g, lower)
        found = limit_findings(robot, t, q, label, name, suffix="@L")
        out += found
        score = max(found[1].value, found[2].value)
        if score > worst["score"]:
            worst = {"score": score, "t": t, "q": q, "case": f"{name} at L = {lower:.3f} s"}
        # at D0 = the clip's nominal duration / the style's tempo (before the preparation
        # slows a style the limits cannot follow): a violation for the clip as built (the
        # library promises a feasible nominal rollout); a styled clip is slowed to L
        tn, qn = _sample(g, g.style.nominal_duration(clip.dmp))
        soft = None if name == "identity" else BINDING
        for f in limit_findings(robot, tn, qn, label, name, suffix="@D0")[1:]:
            out.append(dataclasses.replace(f, status=soft, where=f.where + " (slowed to L)")
                       if f.violated and soft else f)
        if collisions:
            out.append(collision_finding(robot, qn, label, name))
    return out, worst


def load_clips(path: Path, robot_name: str | None):
    """The clips of a library folder or of one clip ``.json`` file."""
    if path.is_dir() or path.name == "manifest.json":
        return list(GestureLibrary.load(path, robot=robot_name))
    data = read_json(path)
    robot = Robot.load(robot_name or (read_json(path.parent / "manifest.json")["robot"]
                                      if (path.parent / "manifest.json").is_file() else "g1"))
    return [Clip(data, robot, source=str(path))]


# --------------------------------------------------------------------------- schedules

def audit_schedule_json(sched: dict[str, Any], subject: str = "schedule") -> list[Finding]:
    """Crossover (Eq. 8), compression (Eq. 7) and window checks of a ``schedule.json``."""
    out: list[Finding] = []
    mode = sched.get("mode", "full")
    rho_C, rho_D = float(sched["rho_C"]), float(sched["rho_D"])
    gs = sched["gestures"]
    soft = ABLATION if mode == "no_wavefront" else None
    compressed = 0
    for g in gs:
        name = f"#{g['index']} {g['label']}"
        d, d0, lb = float(g["duration_s"]), float(g["nominal_duration_s"]), float(g["lower_bound_s"])
        topp = float(g["topp_min_duration_s"])
        # the pipeline bounds uniform DMP time scaling too (schedule.json: uniform_min_duration_s);
        # fluent gestures are retimed, and their bound is the retiming's (retimed_min_duration_s)
        if g.get("retimed_min_duration_s") is not None:
            bound = float(g["retimed_min_duration_s"])
        else:
            bound = max(topp, float(g.get("uniform_min_duration_s") or 0.0))
        floor = d0 if mode == "no_dmp" else max(rho_D * d0, bound)
        ceil = max(d0, bound)
        compressed += d < d0 - TIME_TOL_S
        out.append(finding(subject, name, "compression_ratio", d / d0, floor / d0,
                           floor - TIME_TOL_S <= d <= ceil + TIME_TOL_S and lb >= floor - TIME_TOL_S
                           and d >= lb - TIME_TOL_S, f"D = {d:.3f} s, L = {lb:.3f} s, D0 = {d0:.3f} s"))
        out.append(finding(subject, name, "topp_min_vs_duration_s", bound, d, bound <= d + TIME_TOL_S,
                           f"D_TOPP {topp:.3f} s" + (f", bound {bound:.3f} s" if bound > topp else "")))
        out.append(finding(subject, name, "tau_consistency", float(g["tau"]), d / d0,
                           abs(float(g["tau"]) - d / d0) <= 1e-6 * max(1.0, d / d0)))
        w_in, w_out, p = float(g["crossover_in_s"]), float(g["crossover_out_s"]), float(g["peak_s"])
        out.append(finding(subject, name, "window_contains_peak", p, w_out,
                           w_in - TIME_TOL_S <= p <= w_out + TIME_TOL_S, f"[{w_in:.3f}, {w_out:.3f}] s", soft=soft))
    for a, b in zip(gs[:-1], gs[1:]):
        pa, pb = float(a["peak_s"]), float(b["peak_s"])
        fall = (1.0 - float(a["stroke_phase"])) * float(a["duration_s"])
        rise = float(b["stroke_phase"]) * float(b["duration_s"])
        h = crossover_height(pa, fall, pb, rise)
        tx = crossover_time(pa, fall, pb, rise) if pb >= pa else math.nan
        ok = h <= rho_C + RATIO_TOL and pa <= pb
        note = f"t_x = {tx:.3f} s between peaks {pa:.3f} and {pb:.3f} s"
        wa, wb = a.get("played_s"), b.get("played_s")
        if mode == "fluent" and not ok and pb > pa and wa and wb:
            # co-articulated: the transition between the played windows may take at most
            # (1 - k) / k of the peak gap (the crossover rule on the played windows)
            k = math.sqrt(1.0 - rho_C)
            share = (float(wb[0]) - float(wa[1])) / (pb - pa)
            ok = k == 0.0 or share <= (1.0 - k) / k + RATIO_TOL
            note = f"co-articulated: the transition takes {100 * share:.0f} % of the {pb - pa:.3f} s peak gap"
        out.append(finding(subject, f"#{a['index']}->#{b['index']}", "crossover_height", h, rho_C, ok, note, soft=soft))
        out.append(finding(subject, f"#{a['index']}->#{b['index']}", "windows_ordered",
                           float(b["crossover_in_s"]) - float(a["crossover_out_s"]), 0.0,
                           float(b["crossover_in_s"]) >= float(a["crossover_out_s"]) - TIME_TOL_S))
    total = sum(float(g["delay_s"]) for g in gs)
    out.append(Finding(subject, "", "compressions", float(compressed), float(len(gs)), OK, f"mode {mode}"))
    out.append(Finding(subject, "", "total_delay_s", float(sched.get("total_delay_s", total)), total, OK,
                       "sum of gesture delays (composer delays may add to the total)"))
    return out


def load_trajectory(path: Path, robot) -> tuple[np.ndarray, np.ndarray]:
    """``(t, q)`` of a ``trajectory.npz`` with its columns in the robot's joint order."""
    tr = read_trajectory(path)
    return np.asarray(tr.t), robot.complete(tr.joint_names, tr.q, source=str(path))


def audit_output(out_dir: Path, robot, collisions: bool = True) -> tuple[list[Finding], dict[str, Any]]:
    """Every check of a schedule output folder."""
    sched = read_json(out_dir / "schedule.json")
    findings = audit_schedule_json(sched)
    traj = out_dir / "trajectory.npz"
    plot: dict[str, Any] = {}
    if traj.is_file():
        t, q = load_trajectory(traj, robot)
        findings += limit_findings(robot, t, q, "trajectory", sched.get("mode", ""))
        if collisions:
            findings.append(collision_finding(robot, q, "trajectory", sched.get("mode", "")))
        plot = {"t": t, "q": q, "case": f"composed ({sched.get('mode', '')})"}
    else:
        findings.append(Finding("trajectory", "", "trajectory_present", math.nan, math.nan, VIOLATION,
                                f"{traj} missing"))
    return findings, plot


# --------------------------------------------------------------------------- robot-space clips

def audit_robot_clip(path: Path, robot, collisions: bool = True) -> tuple[list[Finding], list[Excursion], dict]:
    """Every limit excursion and the self-collision distances of a robot-space clip ``.npz``."""
    motion, _ = load_robot_motion(path, robot)
    q = np.asarray(motion.q)
    t = np.arange(q.shape[0]) / motion.fps
    subject = path.stem
    findings = limit_findings(robot, t, q, subject, "clip")
    exc = excursions(robot, t, q)
    if collisions:
        idx, d = self_distances(robot, q, stride=1)
        k = int(np.argmin(d))
        findings.append(finding(subject, "clip", "self_distance_m", d[k], 0.0, d[k] >= 0, f"frame {idx[k]}",
                                frames=int(np.sum(d < 0.0))))
        exc += excursion_runs(d < 0.0, -d, "(self-collision)", "penetration")   # stride 1: index = frame
    return findings, exc, {"t": t, "q": q, "case": "clip"}


# --------------------------------------------------------------------------- main

def audit(target: str | Path, robot_name: str | None = None, *, rho_D: float = DEFAULT_RHO_D,
          emotions: bool = True, collisions: bool = True) -> dict[str, Any]:
    """Audit a library folder, clip file, schedule output folder or robot-space clip.

    Returns ``{"kind", "target", "findings": [Finding], "excursions": [Excursion],
    "traces": {subject: {"t", "q", "case"}}, "robot"}``.
    """
    p = Path(target)
    res: dict[str, Any] = {"target": str(p), "findings": [], "excursions": [], "traces": {}}
    if (p.is_dir() and (p / "schedule.json").is_file()) or p.name == "schedule.json":
        out_dir = p if p.is_dir() else p.parent
        sched = read_json(out_dir / "schedule.json")
        robot = Robot.load(robot_name) if robot_name else (
            Robot.from_record(sched.get("robot"), sched.get("robot_profile"), sched.get("profile_hash"),
                              source=out_dir / "schedule.json") if sched.get("robot") else Robot.load("g1"))
        res["kind"] = "schedule"
        res["findings"], plot = audit_output(out_dir, robot, collisions)
        res["traces"]["trajectory"] = plot
    elif (p.is_dir() and (p / "manifest.json").is_file()) or p.suffix == ".json":
        clips = load_clips(p, robot_name)
        robot = clips[0].robot if clips else Robot.load(robot_name or "g1")
        res["kind"] = "library"
        for clip in clips:
            f, worst = audit_clip(clip, rho_D, emotions, collisions)
            res["findings"] += f
            res["traces"][clip.label] = worst
    elif p.suffix == ".npz":
        robot = Robot.load(robot_name) if robot_name else (recorded_robot(p) or Robot.load("g1"))
        res["kind"] = "clip"
        res["findings"], res["excursions"], res["traces"][p.stem] = audit_robot_clip(p, robot, collisions)
    else:
        raise InputError(str(p), "", "expected a library folder (manifest.json), a clip .json, an output folder "
                            "(schedule.json + trajectory.npz) or a robot-space clip .npz")
    res["robot"] = robot
    # one count: failed checks (a check over frames says how many in Finding.frames;
    # the excursions detail the same failures by joint and run, and are not added)
    res["violations"] = sum(f.violated for f in res["findings"])
    return res
