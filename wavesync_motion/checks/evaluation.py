"""Objective evaluation of the paper's Sec. 4.2: PAM, HbS (Table 2) and jerk (Fig. 4).

    wavesync evaluate [--annotations FILE] [--out DIR] [--robot g1] [--seed 0]
                      [--scenarios DIR] [--trim 0.1] [--quick]

(``python tools/evaluate.py`` runs the same.)

Runs the five scenarios of ``scenarios/`` (S1-S5, 14 gesture events) through the
whole pipeline (offline eSpeak NG speech -> schedule -> composition -> audit) in the
four modes ``full``, ``no_siw``, ``no_dmp``, ``no_wavefront``, each with the default
``stroke`` alignment and with the paper's ``overlap`` alignment (Eq. 6), and prints
one Table-2-style table per mode and alignment: events, mean and median PAM, HbS per
scenario, the unweighted scenario average and the event-weighted (pooled) scores,
plus the total inserted pause, the number of compressions, the maximal velocity
ratio and the RMS and peak jerk J(t) (Eq. 14) of the commanded trajectory.

The predicted gesture peak T^_i is the scheduled stroke peak (``peak_s`` of the
final plan, final timeline). References T*_i:

* ``--annotations FILE``: human press times, ``{"S1": [[t, ...], ...], ...}`` (per
  scenario, per gesture event in order, a list of annotators' times in [s]), or
  ``{"timeline": "speech"|"final", "trim": 0.1, "scenarios": {...}}``. Times on the
  ``speech`` timeline (default: the synthesized audio without pauses) are mapped
  onto each mode's final timeline through its inserted pauses. Consensus =
  trimmed mean (``--trim``, default 0.1 from each end).
* without annotations, two proxies, both reported and named in the table titles:
  ``t_c``, the emphasized word's (phrase's) centre in the final timeline (the
  paper's Eq. 2), and ``prominence``, Praat's intensity peak inside the word
  (:mod:`~.speech.prosody`), computed from the final audio.

Then the fluency comparison, ``fluent`` against ``full`` (:data:`FLUENCY_MODES`), on
the five scenarios and on the sentences and dialogues of ``scenarios/texts.json``
(scripted by the offline scripter): inserted silence (lead-in included) as a share
of the final audio, requested gestures performed as requested / replaced by a beat /
dropped, sync (|stroke peak - intensity peak of the emphasized word|: median, p90,
max), the peak per-joint jerk (third differences at the control rate) against the
robot's jerk limits, the audits and the run time. The paper's Fig. 4 claim is
checked per scenario: each mode's RMS jerk against ``no_dmp``'s.

Writes ``results.json``, ``jerk.png`` (J(t) of ``fluent``, ``full`` and ``no_dmp`` for
S1, the paper's Fig. 4) and ``timelines.png`` (both modes' timelines of S1) into
``--out`` (default ``out/evaluation``). A mode that
fails on a scenario (e.g. an infeasible gesture) is reported with its error and
left out of that mode's scores.
"""
from __future__ import annotations

import json
import logging
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import read_json, write_text_atomic
from .._paths import data_dir
from ..gestures.store import GestureLibrary
from ..outputs.plots import plot_jerk, plot_timelines
from ..pipeline.plan import plan_dialogue
from ..planning.composition.motions import KeyframeMotion
from ..planning.schedule_types import MODES
from ..robot_model.model import Robot
from ..scripting.script import Script
from ..scripting.scripter import script_from_text
from ..speech import synthesize
from ..speech.prosody import intensity
from .limit_checks import third_differences
from .metrics import (
    DEFAULT_TRIM,
    HBS_TOLERANCE_S,
    consensus,
    event_weighted,
    jerk,
    jerk_summary,
    scenario_average,
    scenario_scores,
    to_final_timeline,
)

logger = logging.getLogger(__name__)

__all__ = ["ALIGNMENTS", "PROXIES", "clip_jerk", "evaluate", "load_annotations",
           "load_scenarios", "run_one", "score_mode"]

ALIGNMENTS = ("stroke", "overlap")
PROXIES = ("t_c", "prominence")
COMPRESSION_TOL_S = 1e-6
"""A gesture counts as compressed when its scheduled duration is this much [s]
below its nominal duration."""
QUICK_SCENARIOS = ("S1", "S5")
_NOT_IN_JSON = ("trajectory", "final_word_starts", "result")
"""Keys of a run record kept for the figures, not written to results.json."""
FLUENCY_MODES = ("fluent", "full")
"""The modes the fluency comparison puts side by side."""
TEXTS_FILE = "texts.json"
"""Sentences and dialogues of the fluency comparison, in the scenarios folder."""
QUICK_TEXTS = 3
"""Sentences of ``texts.json`` the ``--quick`` fluency comparison runs."""


def load_scenarios(folder: Path, only: Sequence[str] | None = None) -> list[tuple[str, Any, Path]]:
    """(scenario id, Script, file) of ``folder/s*.json`` in file order."""
    out = []
    for f in sorted(Path(folder).glob("s*.json")):
        sid = read_json(f).get("scenario", f.stem.split("_")[0].upper())
        if only and sid not in only:
            continue
        out.append((sid, Script.from_json(f), f))
    if not out:
        raise InputError(str(folder), "", "no scenario files s*.json")
    return out


def load_annotations(path: Path) -> tuple[dict[str, list[list[float]]], str, float | None]:
    """``(press times per scenario and event, timeline, trim or None)``."""
    raw = read_json(path)
    timeline, trim = "speech", None
    if isinstance(raw, dict) and "scenarios" in raw:
        timeline = raw.get("timeline", "speech")
        trim = raw.get("trim")
        raw = raw["scenarios"]
    if timeline not in ("speech", "final"):
        raise ValueError(f"{path}: timeline must be 'speech' or 'final', got {timeline!r}")
    if not isinstance(raw, dict) or not all(isinstance(v, list) and all(isinstance(e, list) for e in v)
                                            for v in raw.values()):
        raise ValueError(f"{path}: expected {{scenario: [[press times of event 1], ...]}}")
    return {str(k): [[float(t) for t in e] for e in v] for k, v in raw.items()}, timeline, trim


def _span_times(timings, span: tuple[int, int]) -> tuple[float, float]:
    w = timings.words
    return float(w[span[0]].start_s), float(w[span[1]].end_s)


def run_one(script, speech, robot, library, mode: str, alignment: str, seed: int) -> dict[str, Any]:
    """One scenario in one mode: the pipeline result reduced to what the tables need."""
    t0 = time.perf_counter()
    res = plan_dialogue(script, speech.timings, robot, library, mode=mode, alignment=alignment, seed=seed,
                        audio=speech.audio, sample_rate=speech.sample_rate)
    elapsed = time.perf_counter() - t0
    spans = script.emphasis_spans
    audio, sample_rate = res.audio, res.sample_rate
    if audio is not None and sample_rate is None:
        raise InputError("plan_dialogue", "sample_rate", "the result has audio but no sample rate")
    events = []
    contour = intensity(audio, sample_rate) if audio is not None and sample_rate is not None else None
    for g in res.plan.gestures:
        span = spans[g.segment]
        if span is None:
            continue
        start, end = _span_times(res.timings, span)
        events.append({"segment": g.segment, "label": g.label, "peak_s": g.peak_s,
                       "t_c": 0.5 * (start + end),
                       "prominence": contour.peak(start, end) if contour is not None else 0.5 * (start + end),
                       "span_s": [start, end]})
    tr = res.trajectory
    js = jerk_summary(tr.t, tr.q)
    requested = sum(1 for seg in script.segments if seg.action is not None)
    audio_s = len(audio) / sample_rate if audio is not None and sample_rate else float(tr.t[-1])
    d3 = third_differences(np.asarray(tr.t), np.asarray(tr.q))    # per joint, as a checker measures it
    return {
        "events": events,
        "requested": requested,
        "replaced": sum(d.action == "replaced" for d in res.plan.dropped),
        "dropped": sum(d.action == "dropped" for d in res.plan.dropped),
        "audio_s": audio_s,
        "max_joint_jerk_ratio": float(np.max(np.abs(d3) / robot.jerk_limit, initial=0.0)),
        "max_joint_jerk": float(np.max(np.abs(d3), initial=0.0)),
        "total_pause_s": float(sum(p.delay_s for p in res.plan.pauses)),
        "total_delay_s": float(res.plan.total_delay_s),
        "compressions": int(sum(g.duration_s < g.nominal_duration_s - COMPRESSION_TOL_S for g in res.plan.gestures)),
        "gestures": len(res.plan.gestures),
        "audit": res.audit.to_json(),
        "jerk_rms": js.rms, "jerk_peak": js.peak,
        "trajectory": (np.asarray(tr.t), np.asarray(tr.q)),
        "final_word_starts": res.timings.starts,
        "seconds": elapsed,
        "result": res,          # the whole DialogueResult (figures); not written to results.json
    }


def score_mode(runs: dict[str, dict[str, Any]], reference: str, annotations=None, original_starts=None,
               timeline: str = "speech", trim: float = DEFAULT_TRIM) -> dict[str, Any]:
    """Table rows of one mode against one reference (a proxy name or ``"human"``)."""
    scores = []
    for sid, r in runs.items():
        if "error" in r:
            continue
        pred = [e["peak_s"] for e in r["events"]]
        ref: np.ndarray | list[float]
        if reference == "human":
            events = annotations.get(sid)
            if events is None:
                continue
            if len(events) != len(pred):
                raise ValueError(f"annotations of {sid}: {len(events)} events, the schedule has {len(pred)}")
            ref = np.array([consensus(e, trim) for e in events])
            if timeline == "speech":
                ref = np.asarray(to_final_timeline(ref, original_starts[sid], r["final_word_starts"]))
        else:
            ref = [e[reference] for e in r["events"]]
        scores.append(scenario_scores(sid, pred, ref, HBS_TOLERANCE_S))
    return {"scenarios": [s.to_json() for s in scores], "scenario_average": scenario_average(scores),
            "event_weighted": event_weighted(scores)}


def _kinematics(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in runs.values() if "error" not in r]
    if not ok:
        return {}
    return {"total_pause_s": sum(r["total_pause_s"] for r in ok),
            "compressions": sum(r["compressions"] for r in ok),
            "gestures": sum(r["gestures"] for r in ok),
            "max_velocity_ratio": max(r["audit"]["max_velocity_ratio"] for r in ok),
            "max_acceleration_ratio": max(r["audit"]["max_acceleration_ratio"] for r in ok),
            "jerk_rms_mean": float(np.mean([r["jerk_rms"] for r in ok])),
            "jerk_peak_max": max(r["jerk_peak"] for r in ok),
            "audit_ok": sum(bool(r["audit"]["ok"]) for r in ok),
            "runs": len(ok)}


def format_table(title: str, table: dict[str, Any], kin: dict[str, Any], errors: dict[str, str]) -> str:
    lines = [title, f"{'Scen.':<14}{'Events':>7}{'Mean PAM':>12}{'Median PAM':>13}{'HbS':>8}"]
    for s in table["scenarios"]:
        lines.append(f"{s['scenario']:<14}{s['events']:>7}{s['mean_pam_ms']:>9.1f} ms{s['median_pam_ms']:>10.1f} ms"
                     f"{s['hbs']:>8.3f}")
    for sid, err in errors.items():
        lines.append(f"{sid:<14}  failed: {err}")
    for name, key in (("Scenario Avg.", "scenario_average"), ("Event-weighted", "event_weighted")):
        a = table[key]
        if a["events"]:
            lines.append(f"{name:<14}{a['events']:>7}{a['mean_pam_ms']:>9.1f} ms{a['median_pam_ms']:>10.1f} ms"
                         f"{a['hbs']:>8.3f}")
    if kin:
        lines.append(f"  pauses {kin['total_pause_s']:.3f} s, compressions {kin['compressions']}/{kin['gestures']}, "
                     f"max velocity ratio {kin['max_velocity_ratio']:.3f}, jerk RMS {kin['jerk_rms_mean']:.2f} / "
                     f"peak {kin['jerk_peak_max']:.2f} rad/s^3, audit ok {kin['audit_ok']}/{kin['runs']}")
    return "\n".join(lines)


def clip_jerk(library, rate_hz: float = 100.0) -> dict[str, Any]:
    """Jerk (Eq. 14) of every clip at equal timing: its DMP rollout against its raw
    keyframes played the way ``no_dmp`` plays them (``KeyframeMotion``: a clamped C2
    spline), both over the clip's nominal duration, unstyled, at ``rate_hz``.

    The scenario runs compare modes whose gestures last differently (``full``
    compresses, ``no_dmp`` never does: jerk scales with 1/tau^3); this isolates what
    the DMP encoding itself does to smoothness.
    """
    rows = {}
    for clip in library:
        d = float(clip.nominal_duration_s)
        t = np.linspace(0.0, d, int(round(d * rate_hz)) + 1)
        j_dmp = jerk(t, clip.dmp.rollout(t, derivatives=False).q)
        raw = KeyframeMotion(np.asarray(clip.keyframes), float(clip.fps), float(clip.stroke_phase), clip.label)
        j_raw = jerk(t, raw.sample(t, d)[0])
        rows[clip.label] = {"dmp_rms": float(np.sqrt(np.mean(j_dmp ** 2))), "dmp_peak": float(j_dmp.max()),
                            "keyframes_rms": float(np.sqrt(np.mean(j_raw ** 2))), "keyframes_peak": float(j_raw.max())}
    ratios = [r["dmp_rms"] / r["keyframes_rms"] for r in rows.values() if r["keyframes_rms"] > 0]
    return {"clips": rows, "dmp_smoother": int(sum(x < 1.0 for x in ratios)), "n": len(ratios),
            "median_rms_ratio": float(np.median(ratios)) if ratios else None}


def evaluate(out_dir: Path, annotations: Path | None = None, *, robot_name: str = "g1", seed: int = 0,
             scenarios_dir: Path | None = None, trim: float | None = None, quick: bool = False,
             modes: Sequence[str] = MODES, alignments: Sequence[str] = ALIGNMENTS,
             library_dir: Path | None = None) -> dict[str, Any]:
    """Run everything; returns the ``results.json`` object (also written with ``jerk.png``)."""
    robot = Robot.load(robot_name)
    library = GestureLibrary.load(library_dir, robot) if library_dir else GestureLibrary.for_robot(robot)
    scen = load_scenarios(scenarios_dir or data_dir("scenarios"), QUICK_SCENARIOS if quick else None)
    if quick:
        alignments = alignments[:1]
    ann, timeline, ann_trim = (load_annotations(annotations) if annotations else (None, "speech", None))
    trim = trim if trim is not None else (ann_trim if ann_trim is not None else DEFAULT_TRIM)
    references = ("human",) if ann else PROXIES

    speeches = {sid: synthesize(script) for sid, script, _ in scen}
    original_starts = {sid: sp.timings.starts for sid, sp in speeches.items()}
    all_runs: dict[str, dict[str, dict[str, Any]]] = {}
    results: dict[str, Any] = {"robot": robot.name, "seed": seed, "tau_s": HBS_TOLERANCE_S,
                               "references": list(references), "trim": trim if ann else None,
                               "annotation_timeline": timeline if ann else None,
                               "scenarios": [sid for sid, _, _ in scen], "runs": {}, "tables": {}}
    text = []
    for alignment in alignments:
        for mode in modes:
            key = f"{mode}/{alignment}"
            runs: dict[str, dict[str, Any]] = {}
            for sid, script, _ in scen:
                try:
                    runs[sid] = run_one(script, speeches[sid], robot, library, mode, alignment, seed)
                except Exception as exc:  # a failing mode is a result, reported in the table
                    logger.warning("%s %s: %s: %s", sid, key, type(exc).__name__, exc)
                    runs[sid] = {"error": f"{type(exc).__name__}: {exc}"}
            all_runs[key] = runs
            errors = {sid: r["error"] for sid, r in runs.items() if "error" in r}
            kin = _kinematics(runs)
            results["runs"][key] = {sid: {k: v for k, v in r.items() if k not in _NOT_IN_JSON}
                                    for sid, r in runs.items()}
            results["tables"][key] = {"kinematics": kin, "errors": errors}
            for ref in references:
                table = score_mode(runs, ref, ann, original_starts, timeline, trim)
                results["tables"][key][ref] = table
                title = (f"== mode {mode}, alignment {alignment}; reference: "
                         + {"t_c": "proxy t_c (emphasized word centre, final timeline)",
                            "prominence": "proxy prominence (Praat intensity peak in the word, final audio)",
                            "human": f"human consensus (trimmed mean, trim {trim:g})"}[ref]
                         + f"; tau = {HBS_TOLERANCE_S:g} s ==")
                text.append(format_table(title, table, kin, errors))
    out_dir.mkdir(parents=True, exist_ok=True)
    first = scen[0][0] if quick else "S1"
    jerk_png = plot_jerk([(name, all_runs.get(f"{m}/{alignments[0]}")) for name, m in
                          (("WaveSync fluent", "fluent"), ("WaveSync (full)", "full"), ("w/o DMP (no_dmp)", "no_dmp"))],
                         out_dir / "jerk.png", first)
    results["fig4"] = fig4_check(all_runs, alignments[0])
    text.append(format_fig4(results["fig4"]))
    flu = fluency(robot, library, scen, speeches, seed, quick=quick)
    results["fluency"] = {k: v for k, v in flu.items() if k != "s1_results"}
    text.append(format_fluency(results["fluency"]))
    timeline_png = plot_timelines([(m, r) for m, r in flu["s1_results"].items()], out_dir / "timelines.png",
                                  f"{first}: the same speech and gestures, fluent against full")
    cj = clip_jerk(library)
    results["clip_jerk"] = cj
    text.append(f"== jerk of the clips at equal timing (nominal duration, unstyled, 100 Hz) ==\n"
                f"DMP smoother than its raw keyframes (RMS jerk) on {cj['dmp_smoother']} of {cj['n']} clips; "
                f"median RMS ratio DMP / keyframes {cj['median_rms_ratio']:.3f}")
    results["machine"] = {"python": platform.python_version(), "numpy": np.__version__,
                          "platform": platform.platform()}
    results["text"] = "\n\n".join(text)
    write_text_atomic(out_dir / "results.json", json.dumps(results, indent=1, default=_json_default) + "\n")
    results["files"] = [str(out_dir / "results.json"), str(jerk_png), str(timeline_png)]
    return results


def fig4_check(all_runs: dict[str, dict[str, dict[str, Any]]], alignment: str) -> dict[str, Any]:
    """The paper's Fig. 4 claim per scenario: each mode's RMS jerk against ``no_dmp``'s."""
    ref = all_runs.get(f"no_dmp/{alignment}", {})
    out: dict[str, Any] = {}
    for mode in ("fluent", "full"):
        runs = all_runs.get(f"{mode}/{alignment}", {})
        rows = {sid: {"rms": r["jerk_rms"], "no_dmp_rms": ref[sid]["jerk_rms"],
                      "lower": bool(r["jerk_rms"] < ref[sid]["jerk_rms"])}
                for sid, r in runs.items() if "error" not in r and sid in ref and "error" not in ref[sid]}
        every = bool(rows) and all(x["lower"] for x in rows.values())
        out[mode] = {"scenarios": rows, "lower_on_every_scenario": every}
    return out


def format_fig4(fig4: dict[str, Any]) -> str:
    lines = ["== Fig. 4: RMS jerk J(t) against no_dmp, per scenario (rad/s^3) =="]
    for mode, res in fig4.items():
        cells = ", ".join(f"{sid} {x['rms']:.0f} vs {x['no_dmp_rms']:.0f}" for sid, x in res["scenarios"].items())
        verdict = "yes" if res["lower_on_every_scenario"] else "NO"
        lines.append(f"{mode:<7} lower on every scenario: {verdict} ({cells})")
    return "\n".join(lines)


def fluency_items(scenarios: Sequence[tuple[str, Any, Path]], quick: bool = False,
                  texts: Path | None = None) -> list[tuple[str, Any]]:
    """(name, Script) of the fluency comparison: the scenarios, then ``texts.json``'s
    sentences (``T01``...) and dialogues (``D1``...) through the offline scripter."""
    items: list[tuple[str, Any]] = [(sid, script) for sid, script, _ in scenarios]
    path = texts or data_dir("scenarios") / TEXTS_FILE
    if path.is_file():
        doc = read_json(path)
        sentences = list(doc.get("sentences", []))
        dialogues = list(doc.get("dialogues", []))
        if quick:
            sentences, dialogues = sentences[:QUICK_TEXTS], []
        items += [(f"T{i + 1:02d}", script_from_text(t)) for i, t in enumerate(sentences)]
        items += [(f"D{i + 1}", script_from_text(t)) for i, t in enumerate(dialogues)]
    return items


def fluency(robot, library, scenarios, speeches: dict[str, Any], seed: int, *, quick: bool = False,
            modes: Sequence[str] = FLUENCY_MODES) -> dict[str, Any]:
    """The fluency comparison (module doc): per mode, the totals over every item and
    the per-item rows; ``s1_results`` holds each mode's first-scenario result (for
    the timelines figure)."""
    items = fluency_items(scenarios, quick)
    speech = dict(speeches)
    out: dict[str, Any] = {"items": [name for name, _ in items], "modes": {}, "s1_results": {}}
    for mode in modes:
        rows: dict[str, dict[str, Any]] = {}
        for k, (name, script) in enumerate(items):
            sp = speech.get(name) or speech.setdefault(name, synthesize(script))
            try:
                r = run_one(script, sp, robot, library, mode, "stroke", seed)
            except Exception as exc:  # reported, like a failing mode in the tables
                rows[name] = {"error": f"{type(exc).__name__}: {exc}"}
                continue
            if k == 0:
                out["s1_results"][mode] = r["result"]
            offs = [abs(e["peak_s"] - e["prominence"]) for e in r["events"]]
            played = r["gestures"]
            rows[name] = {"audio_s": r["audio_s"], "silence_s": r["total_pause_s"],
                          "silence_pct": 100.0 * r["total_pause_s"] / r["audio_s"],
                          "requested": r["requested"], "performed": played - r["replaced"],
                          "replaced": r["replaced"], "dropped": r["dropped"], "sync_s": offs,
                          "max_joint_jerk": r["max_joint_jerk"], "max_joint_jerk_ratio": r["max_joint_jerk_ratio"],
                          "jerk_rms": r["jerk_rms"], "audit_ok": bool(r["audit"]["ok"]), "seconds": r["seconds"]}
        ok = [x for x in rows.values() if "error" not in x]
        sync = np.array([o for x in ok for o in x["sync_s"]], dtype=float)
        silence_pct = [x["silence_pct"] for x in ok]
        req = sum(x["requested"] for x in ok)
        out["modes"][mode] = {
            "rows": {k: {kk: vv for kk, vv in v.items() if kk != "sync_s"} for k, v in rows.items()},
            "silence_pct_total": 100.0 * sum(x["silence_s"] for x in ok) / max(1e-9, sum(x["audio_s"] for x in ok)),
            "silence_pct_max": max(silence_pct, default=0.0),
            "requested": req, "performed": sum(x["performed"] for x in ok),
            "replaced": sum(x["replaced"] for x in ok), "dropped": sum(x["dropped"] for x in ok),
            "performed_pct": 100.0 * sum(x["performed"] for x in ok) / max(1, req),
            "sync_median_ms": 1e3 * float(np.median(sync)) if sync.size else None,
            "sync_p90_ms": 1e3 * float(np.percentile(sync, 90)) if sync.size else None,
            "sync_max_ms": 1e3 * float(sync.max()) if sync.size else None,
            "max_joint_jerk": max((x["max_joint_jerk"] for x in ok), default=0.0),
            "max_joint_jerk_ratio": max((x["max_joint_jerk_ratio"] for x in ok), default=0.0),
            "audit_ok": sum(x["audit_ok"] for x in ok), "runs": len(ok),
            "errors": {k: v["error"] for k, v in rows.items() if "error" in v},
            "seconds": sum(x["seconds"] for x in ok)}
    return out


def format_fluency(flu: dict[str, Any]) -> str:
    lines = [f"== fluency: {len(flu['items'])} items (the scenarios, sentences and dialogues), stroke alignment ==",
             f"{'mode':<8}{'silence':>9}{'max item':>10}{'performed':>15}{'repl.':>6}{'drop.':>6}"
             f"{'sync med/p90/max':>22}{'peak jerk':>11}{'/limit':>8}{'audit':>8}{'time':>8}"]
    for mode, m in flu["modes"].items():
        sync = ("     n/a" if m["sync_median_ms"] is None else
                f"{m['sync_median_ms']:.0f}/{m['sync_p90_ms']:.0f}/{m['sync_max_ms']:.0f} ms")
        lines.append(f"{mode:<8}{m['silence_pct_total']:>8.2f}%{m['silence_pct_max']:>9.2f}%"
                     f"{m['performed']:>6}/{m['requested']:<3} {m['performed_pct']:>3.0f}%{m['replaced']:>6}"
                     f"{m['dropped']:>6}{sync:>22}{m['max_joint_jerk']:>11.0f}{m['max_joint_jerk_ratio']:>8.2f}"
                     f"{m['audit_ok']:>5}/{m['runs']:<2}{m['seconds']:>7.1f}s")
        for k, err in m["errors"].items():
            lines.append(f"  {k}: failed: {err}")
    lines.append("silence: inserted pauses incl. lead-in / final audio; performed: as requested (not replaced, "
                 "not dropped); sync: |stroke peak - intensity peak of the emphasized word|; peak jerk: "
                 "per joint, third differences at the control rate [rad/s^3]")
    return "\n".join(lines)


def _json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(type(x).__name__)
