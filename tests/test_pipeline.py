"""The whole pipeline on the paper's scenes S1-S5 (shipped G1 library, offline TTS), its files and CLI."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion.checks.limit_checks import check_limits
from wavesync_motion.checks.self_collision import self_collision_distances
from wavesync_motion.pipeline.plan import plan_dialogue
from wavesync_motion.pipeline.segment_gestures import load_library
from wavesync_motion.scripting.script import Script
from wavesync_motion.speech import read_wav, synthesize
from wavesync_motion.speech.prosody import INTENSITY_STEP_S, intensity

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
pytestmark = pytest.mark.numerics

SCENES = ("s1_greeting", "s2_casual", "s3_descriptive", "s4_warning", "s5_thinking")
SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.fixture(scope="module")
def g1_library(g1):
    return load_library(g1)


@pytest.fixture(scope="module")
def speeches():
    out = {}
    for name in SCENES:
        script = Script.from_json(SCENARIOS / f"{name}.json")
        out[name] = (script, synthesize(script))
    return out


@pytest.mark.parametrize("mode", ["fluent", "full"])
@pytest.mark.parametrize("name", SCENES)
def test_paper_scenes_schedule_with_an_ok_audit(name, mode, g1, g1_library, speeches):
    script, sp = speeches[name]
    res = plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate, seed=0,
                        mode=mode)
    a = res.audit
    assert a.crossover_violations == 0 and a.compression_violations == 0
    assert a.ok, a
    tr = res.trajectory
    rep = check_limits(tr.t, tr.q, g1.lower, g1.upper, g1.velocity_limit, g1.acceleration_limit,
                       jerk=g1.jerk_limit if mode == "fluent" else None)
    assert rep.ok
    assert a.jerk_limited == (mode == "fluent") and (mode != "fluent" or a.max_jerk_ratio <= 1.0)
    assert np.min(self_collision_distances(g1, tr.q)) >= 0.0
    # one clock: trajectory and audio start together at 0; the motion covers the speech
    assert tr.t[0] == 0.0 and tr.t[-1] >= res.timings.words[-1].end_s - 1e-9
    # the new timings carry every pause; the audio grew by exactly their samples
    added = len(res.audio) - len(sp.audio)
    assert added == sum(round(p.delay_s * sp.sample_rate) for p in res.plan.pauses)
    # (the audio shifts by whole samples: at most half a sample per pause of drift)
    for w_plan, w_t in zip(res.plan.words, res.timings.words):
        assert w_t.start_s == pytest.approx(w_plan.start_s, abs=0.5 * len(res.plan.pauses) / sp.sample_rate + 1e-9)
    # strokes on their (shifted) targets (fluent: at most max_stroke_lag_s late), gestures in segment order
    lag = res.plan.params.max_stroke_lag_s if mode == "fluent" else 0.0
    for g in res.plan.gestures:
        assert g.target_s - 1e-9 <= g.peak_s <= g.target_s + lag + 1e-9
        assert g.crossover_in_s <= g.peak_s <= g.crossover_out_s
    if mode == "fluent":      # the targets are the emphasized words' intensity peaks in the final audio
        contour = intensity(res.audio, res.sample_rate)
        for g in res.plan.gestures:
            a, b = script.emphasis_spans[g.segment]
            peak = contour.peak(res.timings.words[a].start_s, res.timings.words[b].end_s)
            assert abs(g.target_s - peak) <= 1.5 / sp.sample_rate + 0.5 * INTENSITY_STEP_S


def test_files_are_complete_and_consistent(tmp_path, g1, g1_library, speeches):
    script, sp = speeches["s2_casual"]
    res = plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate)
    res.write(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["audit.json", "pulses.png", "schedule.json", "speech.wav", "timings.json", "trajectory.csv",
                     "trajectory.npz"]
    sched = json.loads((tmp_path / "schedule.json").read_text())
    for key in ("robot", "mode", "alignment", "rho_D", "rho_C", "sigma_s", "total_delay_s", "gestures"):
        assert key in sched
    g0 = sched["gestures"][0]
    for key in ("index", "segment", "label", "emphasized_word", "target_s", "peak_s", "start_s", "end_s",
                "stroke_phase", "nominal_duration_s", "duration_s", "lower_bound_s", "topp_min_duration_s", "tau",
                "crossover_in_s", "crossover_out_s", "delay_s"):
        assert key in g0
    assert g0["emphasized_word"] == "issue" and sched["robot"] == "g1"
    for g in sched["gestures"]:     # fluent: the retimed path's bound, which uniform scaling never beats
        assert g["lower_bound_s"] >= g["retimed_min_duration_s"] - 1e-12
        assert g["retimed_min_duration_s"] <= g["uniform_min_duration_s"] + 1e-12
    npz = np.load(tmp_path / "trajectory.npz")
    assert set(npz.files) == {"t", "q", "joint_names", "rate", "qd", "qdd"}    # the composer's derivatives
    assert tuple(npz["joint_names"]) == g1.joint_names and float(npz["rate"]) == 100.0
    np.testing.assert_array_equal(npz["q"], res.trajectory.q)
    np.testing.assert_array_equal(npz["qd"], res.trajectory.qd)
    np.testing.assert_array_equal(npz["qdd"], res.trajectory.qdd)
    csv = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert csv[0].split(",") == ["t", *g1.joint_names] and len(csv) == len(res.trajectory.t) + 1
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert [(p["word_index"], p["delay_s"]) for p in timings["pauses"]] == [tuple(p) for p in res.plan.pauses]
    audio, sr = read_wav(tmp_path / "speech.wav")
    assert sr == sp.sample_rate and np.array_equal(audio, res.audio)
    audit = json.loads((tmp_path / "audit.json").read_text())
    assert audit["ok"] is True
    for key in ("max_velocity_ratio", "max_acceleration_ratio", "position_limit_violations", "min_self_distance_m",
                "crossover_violations", "compression_violations"):
        assert key in audit


def test_seeded_determinism(tmp_path, g1, g1_library, speeches):
    script, sp = speeches["s3_descriptive"]
    a = plan_dialogue(script, sp.timings, g1, g1_library, seed=3)
    b = plan_dialogue(script, sp.timings, g1, g1_library, seed=3)
    c = plan_dialogue(script, sp.timings, g1, g1_library, seed=4)
    assert np.array_equal(a.trajectory.q, b.trajectory.q) and a.plan == b.plan
    assert not np.array_equal(a.trajectory.q, c.trajectory.q)
    a.write(tmp_path / "a", plot=False)
    b.write(tmp_path / "b", plot=False)
    for f in ("schedule.json", "trajectory.npz", "trajectory.csv", "timings.json", "audit.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


@pytest.mark.parametrize("mode", ["no_siw", "no_dmp", "no_wavefront"])
def test_ablations_write_feasible_trajectories(mode, g1, g1_library, speeches):
    script, sp = speeches["s2_casual"]
    res = plan_dialogue(script, sp.timings, g1, g1_library, mode=mode)
    assert res.audit.limits_ok                       # the robot's limits are never ablated
    if mode == "no_wavefront":
        assert res.audit.crossover_violations > 0 and not res.audit.ok
    else:
        assert res.audit.ok


def test_failed_write_leaves_nothing(tmp_path, monkeypatch, g1, g1_library, speeches):
    import wavesync_motion.outputs.plots as plots

    script, sp = speeches["s5_thinking"]
    res = plan_dialogue(script, sp.timings, g1, g1_library)

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots, "plot_pulses", boom)
    with pytest.raises(RuntimeError):
        res.write(tmp_path / "out")
    assert not (tmp_path / "out").exists()          # the folder it created is gone again
    # an existing folder keeps its earlier outputs untouched
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "schedule.json").write_text("earlier")
    with pytest.raises(RuntimeError):
        res.write(tmp_path / "old")
    assert [p.name for p in (tmp_path / "old").iterdir()] == ["schedule.json"]
    assert (tmp_path / "old" / "schedule.json").read_text() == "earlier"


def _brute_force_min_distance(robot, q: np.ndarray) -> float:
    """coal.distance over every geometry pair of every curated link pair, one by one."""
    import coal
    import pinocchio as pin

    from wavesync_motion.robot_model.collision import build_collision_model

    geom = build_collision_model(robot)
    data, gdata = robot.model.createData(), pin.GeometryData(geom)
    pin.updateGeometryPlacements(robot.model, data, geom, gdata, robot.full_configuration(q))
    links = {}
    for gi, obj in enumerate(geom.geometryObjects):
        links.setdefault(robot.model.frames[obj.parentFrame].name, []).append(gi)
    best = np.inf
    for a, b in robot.collision_pairs:
        for i in links[a]:
            for j in links[b]:
                ti = coal.Transform3s(gdata.oMg[i].rotation, gdata.oMg[i].translation)
                tj = coal.Transform3s(gdata.oMg[j].rotation, gdata.oMg[j].translation)
                best = min(best, coal.distance(geom.geometryObjects[i].geometry, ti, geom.geometryObjects[j].geometry,
                                               tj, coal.DistanceRequest(), coal.DistanceResult()))
    return best


def test_self_collision_distances_match_a_brute_force(g1):
    rng = np.random.default_rng(0)
    q = g1.neutral + 0.1 * rng.standard_normal((25, g1.n_joints))
    d = self_collision_distances(g1, q)
    for f in (0, 7, 24):
        assert d[f] == pytest.approx(_brute_force_min_distance(g1, q[f]), abs=1e-9)
    d3 = self_collision_distances(g1, q, stride=3)
    np.testing.assert_allclose(d3, d[[0, 3, 6, 9, 12, 15, 18, 21, 24]], atol=1e-12)
    assert len(self_collision_distances(g1, q[:5], stride=3)) == 3      # 0, 3 and the last frame


# --------------------------------------------------------------------------- CLI

def _timings_file(path: Path, sp) -> Path:
    doc = sp.timings.to_json()
    path.write_text(json.dumps(doc))
    return path


def test_cli_schedule_writes_everything(tmp_path, speeches):
    from wavesync_motion.cli import main
    from wavesync_motion.speech import write_wav

    script, sp = speeches["s1_greeting"]
    tfile = _timings_file(tmp_path / "words.json", sp)
    write_wav(tmp_path / "speech_in.wav", sp.audio, sp.sample_rate)
    out = tmp_path / "out"
    rc = main(["schedule", str(SCENARIOS / "s1_greeting.json"), "--timings", str(tfile), "--audio",
               str(tmp_path / "speech_in.wav"), "--seed", "1", "--out", str(out)])
    assert rc == 0
    assert {"schedule.json", "trajectory.npz", "trajectory.csv", "timings.json", "speech.wav", "audit.json",
            "pulses.png"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / "audit.json").read_text())["ok"] is True


def test_cli_no_wavefront_exits_1_and_user_errors_exit_2(tmp_path, speeches, capsys):
    from wavesync_motion.cli import main

    script, sp = speeches["s2_casual"]
    tfile = _timings_file(tmp_path / "words.json", sp)
    rc = main(["schedule", str(SCENARIOS / "s2_casual.json"), "--timings", str(tfile), "--mode", "no_wavefront",
               "--out", str(tmp_path / "ab")])
    assert rc == 1 and (tmp_path / "ab" / "trajectory.npz").exists()
    rc = main(["schedule", str(SCENARIOS / "s2_casual.json"), "--timings", str(tmp_path / "missing.json"),
               "--out", str(tmp_path / "bad")])
    assert rc == 2 and not (tmp_path / "bad").exists()
    assert "error" in capsys.readouterr().err


@pytest.mark.parametrize("mode, alignment", [("no_siw", "stroke"), ("full", "overlap")])
def test_blends_keep_clear_of_the_body(mode, alignment, g1, g1_library, speeches):
    """S3: a hand-over from a trimmed window once swept a hand through the torso
    (-16 mm in no_siw); the composer now refuses blends without clearance."""
    script, sp = speeches["s3_descriptive"]
    res = plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate,
                        mode=mode, alignment=alignment, seed=0)
    assert res.audit.min_self_distance_m >= 0.0 and res.audit.ok


def test_compose_checks_blends_with_the_clearance_function(g1, g1_library, speeches, monkeypatch):
    import wavesync_motion.pipeline.plan as pipeline
    from wavesync_motion.planning.composition import composer

    script, sp = speeches["s2_casual"]
    seen = []
    original = composer.compose

    def spy(plan, motions, limits, params=None, clearance=None, memo=None):
        def wrapped(q):
            seen.append(q.shape)
            return clearance(q)
        return original(plan, motions, limits, params, clearance=wrapped, memo=memo)

    monkeypatch.setattr(pipeline, "compose", spy)
    plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate, seed=0)
    assert seen and all(len(s) == 2 and s[1] == g1.n_joints and s[0] >= 3 for s in seen)


@pytest.mark.parametrize("first, second", [("no", "me"), ("hello", "present"), ("stop", "that"),
                                           ("welcome", "think")])
def test_gestures_around_a_speech_only_segment(first, second, g1, g1_library):
    """A long speech-only segment between two gestures: no single quintic bridges the
    gap within the limits (its boundary accelerations build up velocity), so the arm
    goes through the rest pose; the audit is ok, clear of the body."""
    script = Script.from_json({"sequence": [
        {"text": "No, I never said that.", "emphasized_word": "never", "body_language": {"action": first},
         "emotion": "serious"},
        {"text": "We talked about the weather and the long drive home for a while", "emphasized_word": None,
         "body_language": {"action": None}, "emotion": "neutral"},
        {"text": "and then you asked me", "emphasized_word": "me", "body_language": {"action": second},
         "emotion": "neutral"}]})
    sp = synthesize(script)
    res = plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate, seed=0)
    assert res.audit.ok, res.audit
    assert [g.label for g in res.plan.gestures] == [first, second]
