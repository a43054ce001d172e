#!/usr/bin/env python
"""Benchmarks of the wavefront scheduler and TOPP-RA, and the alignment simulation.

    python tools/bench_scheduler.py [--quick] [--scenarios DIR]

prints one JSON object:

* ``scheduler``: median latency of :func:`wavesync_motion.planning.wavefront.schedule`
  (inputs built beforehand) for n = 3, 14, 100, 1000, 10000 random gestures, and
  the growth exponent b of ``time ~ n**b`` fitted on n >= 100 (1 = linear);
* ``topp``: median TOPP-RA time per 7- and 17-joint gesture;
* ``scenes``: on the paper's five scenes with synthetic timings (0.35 s per
  word, 2 s gestures, phi = 0.5), how far each alignment mode puts the stroke
  peak from the emphasized word, delays, and rho_C violations without the
  wavefront (see :func:`simulate_scenes`).

``run(quick)`` returns the same dict (``tools/bench.py`` calls it).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_timing import median_seconds

from wavesync_motion.checks.topp import topp_min_duration
from wavesync_motion.planning.schedule_types import GestureRequest, SchedulerParams
from wavesync_motion.planning.wavefront import Word, schedule

SIZES = (3, 14, 100, 1000, 10000)
"""Numbers of gestures of the latency benchmark."""

SCENE_WORD_S = 0.35
"""Synthetic duration of every word in the scene simulation [s]."""

SCENE_SEGMENT_GAP_S = 0.15
"""Synthetic silence between two segments in the scene simulation [s] (a prosodic break)."""

SCENE_GESTURE_S = 2.0
"""Nominal gesture duration in the scene simulation [s] (the reference library's clips are ~2 s)."""


# --------------------------------------------------------------------------- random dialogues

def random_dialogue(n_gestures: int, seed: int = 0) -> tuple[list[Word], list[GestureRequest]]:
    """A random dialogue with one gesture per segment.

    2-5 words of 0.25-0.45 s per segment, weights in [0.1, 1], 80 % of gestures
    name a target word (the rest target the maximum of s_j), D0 in [1.2, 2.8] s,
    phi in [0.35, 0.65], D_TOPP in [0.3, 1.6] s.
    """
    rng = np.random.default_rng(seed)
    words: list[Word] = []
    gestures: list[GestureRequest] = []
    t = 0.0
    for s in range(n_gestures):
        first = len(words)
        for _ in range(int(rng.integers(2, 6))):
            d = float(rng.uniform(0.25, 0.45))
            words.append(Word(t, t + d, float(rng.uniform(0.1, 1.0)), s))
            t += d
        t += float(rng.uniform(0.0, 0.2))
        k = int(rng.integers(first, len(words)))
        gestures.append(GestureRequest(
            segment=s, nominal_duration_s=float(rng.uniform(1.2, 2.8)),
            stroke_phase=float(rng.uniform(0.35, 0.65)), topp_min_duration_s=float(rng.uniform(0.3, 1.6)),
            target_words=(k, k) if rng.random() < 0.8 else None, label=f"g{s}"))
    return words, gestures


def _median_time(fn, repeats: int) -> float:
    return median_seconds(fn, repeats, warmup=True)


def bench_scheduler(quick: bool = False, params: SchedulerParams | None = None) -> dict[str, Any]:
    """Median schedule() latency per size and the fitted growth exponent."""
    out: dict[str, Any] = {"sizes": list(SIZES), "median_s": [], "repeats": []}
    for n in SIZES:
        words, gestures = random_dialogue(n, seed=n)
        reps = (5 if quick else 30) if n <= 1000 else (2 if quick else 7)
        out["median_s"].append(_median_time(lambda w=words, g=gestures: schedule(w, g, params), reps))
        out["repeats"].append(reps)
    n = np.array(SIZES, dtype=float)
    t = np.array(out["median_s"])
    sel = n >= 100
    out["growth_exponent"] = float(np.polyfit(np.log(n[sel]), np.log(t[sel]), 1)[0])
    out["per_gesture_us_at_10000"] = 1e6 * out["median_s"][-1] / SIZES[-1]
    return out


def _gesture_path(n_joints: int, seed: int, n_points: int = 120) -> np.ndarray:
    """A smooth rest-to-rest gesture-like joint path [rad], shape (n_points, n_joints)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_points)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    bump = np.sin(np.pi * s) ** 2
    amp = rng.uniform(-0.8, 0.8, (3, n_joints))
    return 0.3 * mj[:, None] * amp[0] + bump[:, None] * amp[1] + 0.1 * np.sin(3 * np.pi * s)[:, None] * amp[2]


def bench_topp(quick: bool = False) -> dict[str, Any]:
    """Median TOPP-RA time per gesture (7 and 17 joints, 2 rad/s, 8 rad/s^2)."""
    out: dict[str, Any] = {}
    topp_min_duration(_gesture_path(7, 99), np.full(7, 2.0), np.full(7, 8.0))   # warm-up: imports toppra
    for n_joints in (7, 17):
        times, durations = [], []
        for seed in range(3 if quick else 15):
            q = _gesture_path(n_joints, seed)
            t0 = time.perf_counter()
            durations.append(topp_min_duration(q, np.full(n_joints, 2.0), np.full(n_joints, 8.0)))
            times.append(time.perf_counter() - t0)
        out[f"{n_joints}_joints"] = {"median_s": statistics.median(times), "max_s": max(times),
                                     "median_duration_s": statistics.median(durations)}
    return out


# --------------------------------------------------------------------------- scene simulation

_PUNCT = re.compile(r"[^\w']+")


def _tokens(text: str) -> list[str]:
    return [w for w in (_PUNCT.sub("", x).lower() for x in text.split()) if w]


def scene_inputs(scene: dict) -> tuple[list[Word], list[GestureRequest], list[str | None]]:
    """Synthetic timings for a scene file: :data:`SCENE_WORD_S` per word,
    :data:`SCENE_SEGMENT_GAP_S` between segments, 2 s gestures with phi = 0.5."""
    words: list[Word] = []
    gestures: list[GestureRequest] = []
    emph: list[str | None] = []
    t = 0.0
    for s, seg in enumerate(scene["sequence"]):
        toks = _tokens(seg["text"])
        weights = {k.lower(): float(v) for k, v in seg.get("word_importance", {}).items()}
        first = len(words)
        for tok in toks:
            words.append(Word(t, t + SCENE_WORD_S, weights.get(tok, 0.0), s))
            t += SCENE_WORD_S
        t += SCENE_SEGMENT_GAP_S
        if (seg.get("body_language") or {}).get("action") is None:
            continue
        target = None
        if seg.get("emphasized_word"):
            want = _tokens(seg["emphasized_word"])
            for i in range(len(toks) - len(want) + 1):
                if toks[i:i + len(want)] == want:
                    target = (first + i, first + i + len(want) - 1)
                    break
        gestures.append(GestureRequest(s, SCENE_GESTURE_S, 0.5, 0.0, target, seg["body_language"]["action"]))
        emph.append(seg.get("emphasized_word"))
    return words, gestures, emph


def _pair_violations(plan) -> int:
    return int(np.count_nonzero(plan.crossover_heights() > plan.params.rho_C + 1e-9))


def simulate_scenes(scenarios_dir: str | os.PathLike) -> dict[str, Any]:
    """How far each alignment lands from the emphasized word on the five scenes.

    For every scene and alignment (``stroke``, ``overlap``) in ``full`` mode:
    |peak - target| per gesture (delays move a gesture and its words together,
    so this is also the aligned, pre-conflict distance), total delay, and the
    number of consecutive pairs breaking rho_C with the wavefront disabled.
    """
    files = sorted(Path(scenarios_dir).glob("s*.json"))
    res: dict[str, Any] = {"scenes": {}, "word_s": SCENE_WORD_S, "gesture_s": SCENE_GESTURE_S}
    miss: dict[str, list[float]] = {"stroke": [], "overlap": []}
    pairs = viol_nw = 0
    for f in files:
        scene = json.loads(f.read_text(encoding="utf-8"))
        words, gestures, emph = scene_inputs(scene)
        row: dict[str, Any] = {"gestures": len(gestures)}
        for al in ("stroke", "overlap"):
            plan = schedule(words, gestures, SchedulerParams(alignment=al))
            d = [abs(g.peak_s - g.target_s) for g, e in zip(plan.gestures, emph) if e]
            miss[al].extend(d)
            nw = schedule(words, gestures, SchedulerParams(alignment=al, mode="no_wavefront"))
            row[al] = {"miss_ms": [round(1e3 * x, 1) for x in d], "total_delay_s": plan.total_delay_s,
                       "rho_C_violations_no_wavefront": _pair_violations(nw),
                       "rho_C_violations_full": _pair_violations(plan),
                       "schedule_s": _median_time(
                           lambda w=words, g=gestures, a=al: schedule(w, g, SchedulerParams(alignment=a)), 20)}
            if al == "stroke":
                pairs += max(0, len(gestures) - 1)
                viol_nw += row[al]["rho_C_violations_no_wavefront"]
        res["scenes"][scene.get("scenario", f.stem)] = row
    res["gestures"] = len(miss["stroke"])
    res["consecutive_pairs"] = pairs
    res["rho_C_violations_no_wavefront_stroke"] = viol_nw
    for al, d in miss.items():
        res[f"{al}_median_miss_ms"] = 1e3 * statistics.median(d) if d else None
        res[f"{al}_max_miss_ms"] = 1e3 * max(d) if d else None
    return res


def _default_scenarios() -> Path | None:
    env = os.environ.get("WAVESYNC_SCENARIOS")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parent.parent / "scenarios")
    for c in candidates:
        if c.is_dir() and any(c.glob("s*.json")):
            return c
    return None


def run(quick: bool = False, scenarios_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """All figures as one JSON-ready dict (see the module docstring).

    ``scenarios_dir`` defaults to ``$WAVESYNC_SCENARIOS`` or ``<project>/scenarios``;
    the scene simulation is skipped (``"scenes": null``) when neither exists.
    """
    sc = Path(scenarios_dir) if scenarios_dir is not None else _default_scenarios()
    return {
        "quick": quick,
        "scheduler": bench_scheduler(quick),
        "scheduler_overlap_14": _median_time(
            lambda: schedule(*random_dialogue(14, seed=14), SchedulerParams(alignment="overlap")), 5 if quick else 20),
        "topp": bench_topp(quick),
        "scenes": simulate_scenes(sc) if sc is not None else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--scenarios", default=None, help="folder with the scene files s*.json")
    a = ap.parse_args(argv)
    json.dump(run(a.quick, a.scenarios), sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
