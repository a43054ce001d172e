"""The audit (``wavesync audit``): clean inputs pass, planted violations are caught (clip, library, schedule)."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion.checks import audit
from wavesync_motion.checks.findings import ABLATION, BINDING
from wavesync_motion.cli import audit as audit_cli

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
pytestmark = pytest.mark.numerics

FPS = 30.0


def _raise_motion(robot, amplitude: float = -0.6, n: int = 61) -> np.ndarray:
    """Rest -> right arm raised -> rest, shape (n, n_joints) [rad]."""
    env = np.sin(np.pi * np.linspace(0.0, 1.0, n)) ** 2
    q = np.tile(np.asarray(robot.neutral), (n, 1))
    q[:, robot.joint_names.index("right_shoulder_pitch_joint")] += amplitude * env
    return q


@pytest.fixture(scope="module")
def clip(g1):
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.mocap.robot_motion import RobotMotion

    lib = GestureLibrary(g1)
    return lib.add_robot_clip(RobotMotion(g1.joint_names, _raise_motion(g1), FPS),
                              {"label": "raise", "type": "beat", "hands": "right"})


def _write_clip(path: Path, robot, q: np.ndarray) -> Path:
    np.savez(path, joint_names=np.array(robot.joint_names), q=q, fps=np.float64(FPS))
    return path


# ----------------------------------------------------------------- robot-space clips

def test_clean_robot_clip_passes(tmp_path, g1, capsys):
    p = _write_clip(tmp_path / "ok.npz", g1, _raise_motion(g1))
    assert audit_cli.main([str(p), "--no-collisions"]) == 0
    assert "no limit excursions" in capsys.readouterr().out


def test_planted_position_and_velocity_excursions_by_joint_and_frame(tmp_path, g1, capsys):
    q = _raise_motion(g1)
    j = g1.joint_names.index("left_elbow_joint")
    q[20:23, j] = g1.upper[j] + 0.05                       # 3 frames above the upper limit
    p = _write_clip(tmp_path / "bad.npz", g1, q)
    res = audit.audit(p, "g1", collisions=False)
    pos = [e for e in res["excursions"] if e.kind == "above_upper"]
    assert [(e.joint, e.first_frame, e.last_frame) for e in pos] == [("left_elbow_joint", 20, 22)]
    assert pos[0].worst == pytest.approx(0.05)
    vel = [e for e in res["excursions"] if e.kind == "velocity" and e.joint == "left_elbow_joint"]
    assert {e.first_frame for e in vel} <= {19, 22}          # the jumps in and out of the plateau
    assert res["violations"] > 0
    out_json = tmp_path / "bad.json"
    assert audit_cli.main([str(p), "--no-collisions", "--json", str(out_json)]) == 1
    assert "left_elbow_joint" in capsys.readouterr().out
    data = json.loads(out_json.read_text())
    assert not data["ok"] and any(e["kind"] == "above_upper" for e in data["excursions"])


# ----------------------------------------------------------------- library clips

def test_library_clip_at_every_style_case_passes(clip):
    findings, worst = audit.audit_clip(clip, collisions=False)
    assert not [f for f in findings if f.violated], [f for f in findings if f.violated]
    cases = {f.case for f in findings}
    assert {"identity", "keyframes", "excited:high", "sad:low"} <= cases
    assert any(c.startswith("max_amplitude") for c in cases)
    assert worst["q"].shape[1] == clip.robot.n_joints


def test_library_clip_too_fast_is_caught(clip, g1, tmp_path):
    from wavesync_motion.gestures.clip import Clip

    data = copy.deepcopy(dict(clip.to_dict()))
    fast = 0.05 * data["nominal_duration_s"]                  # far below the TOPP-RA minimum
    data["nominal_duration_s"] = fast
    data["dmp"] = dict(data["dmp"], duration_s=fast)
    bad = Clip(data, g1, source="planted")
    findings, _ = audit.audit_clip(bad, emotions=False, collisions=False)
    checks = {f.check for f in findings if f.violated}
    assert {"velocity_ratio@D0", "acceleration_ratio@D0"} <= checks
    # the scheduler's bound L = max(rho_D D0, D_TOPP) is then set by TOPP-RA ...
    assert all(f.status == BINDING for f in findings if f.check == "topp_vs_rho_D_s")
    # ... and the clip played at L stays within the limits
    assert not [f for f in findings if f.violated and f.check.endswith("@L")]
    # the same through the command line, on a clip file
    path = tmp_path / "raise.json"
    path.write_text(json.dumps(data))
    assert audit_cli.main([str(path), "--robot", "g1", "--no-emotions", "--no-collisions"]) == 1


def test_stale_topp_minimum_is_caught(clip, g1):
    from wavesync_motion.gestures.clip import Clip

    data = copy.deepcopy(dict(clip.to_dict()))
    data["topp_min_duration_s"] = 0.5 * data["topp_min_duration_s"]
    findings, _ = audit.audit_clip(Clip(data, g1, source="planted"), emotions=False, collisions=False)
    assert [f.check for f in findings if f.violated] == ["topp_stored_s"]


# ----------------------------------------------------------------- schedules

def _plan(mode: str = "full"):
    from wavesync_motion.planning.schedule_types import GestureRequest, SchedulerParams
    from wavesync_motion.planning.wavefront import Word, schedule

    words = [Word(0.0, 0.35, 1.0, 0), Word(0.35, 0.7, 0.4, 0), Word(0.85, 1.2, 1.0, 1), Word(1.2, 1.55, 0.2, 1)]
    gestures = [GestureRequest(0, 2.0, 0.5, 0.9, (0, 0), "raise"), GestureRequest(1, 2.0, 0.45, 1.1, (2, 2), "raise")]
    return schedule(words, gestures, SchedulerParams(mode=mode))


def _write_output(out: Path, robot, sched: dict, q: np.ndarray | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "schedule.json").write_text(json.dumps(sched))
    if q is None:
        q = _raise_motion(robot, n=301)
    t = np.arange(q.shape[0]) / 100.0
    np.savez(out / "trajectory.npz", t=t, q=q, joint_names=np.array(robot.joint_names), rate=np.float64(100.0))
    return out


def test_clean_schedule_output_passes(tmp_path, g1):
    out = _write_output(tmp_path / "ok", g1, _plan().to_json(robot="g1"))
    res = audit.audit(out, collisions=False)
    assert res["kind"] == "schedule"
    assert res["violations"] == 0, [f for f in res["findings"] if f.violated]
    assert any(f.check == "crossover_height" for f in res["findings"])
    assert audit_cli.main([str(out), "--no-collisions"]) == 0


def test_planted_schedule_violations_are_caught(tmp_path, g1):
    sched = _plan().to_json(robot="g1")
    g = sched["gestures"]
    g[1]["peak_s"] = g[0]["peak_s"] + 0.1                      # crossover far above rho_C
    g[0]["duration_s"] = 0.3 * g[0]["nominal_duration_s"]      # compressed below rho_D
    q = _raise_motion(g1, n=301)
    j = g1.joint_names.index("waist_yaw_joint")
    q[150, j] = g1.upper[j] + 0.01                             # one sample beyond a limit
    res = audit.audit(_write_output(tmp_path / "bad", g1, sched, q), collisions=False)
    bad = {(f.subject, f.check) for f in res["findings"] if f.violated}
    assert ("schedule", "crossover_height") in bad
    assert ("schedule", "compression_ratio") in bad
    assert ("trajectory", "position_margin_rad") in bad
    assert ("trajectory", "velocity_ratio") in bad             # the spike is also a velocity jump
    where = next(f.where for f in res["findings"] if f.check == "position_margin_rad" and f.violated)
    assert where == "waist_yaw_joint @ frame 150"


def test_no_wavefront_crossover_breaks_are_ablation_not_violation(tmp_path, g1):
    sched = _plan("no_wavefront").to_json(robot="g1")
    g = sched["gestures"]
    g[1]["peak_s"] = g[0]["peak_s"] + 0.1
    res = audit.audit(_write_output(tmp_path / "nw", g1, sched), collisions=False)
    cross = [f for f in res["findings"] if f.check == "crossover_height"]
    assert cross and all(f.status == ABLATION for f in cross)


def test_plots_are_written(tmp_path, g1):
    p = _write_clip(tmp_path / "ok.npz", g1, _raise_motion(g1))
    assert audit_cli.main([str(p), "--no-collisions", "--plots", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "ok.png").stat().st_size > 1000


def test_bad_target_exit_code_2(tmp_path):
    assert audit_cli.main([str(tmp_path / "nothing.txt")]) == 2


def test_wavesync_audit_and_evaluate_commands(tmp_path, capsys):
    from wavesync_motion import _paths, cli

    clip_file = _paths.data_dir("library") / "g1" / "beat.json"
    assert cli.main(["audit", str(clip_file), "--robot", "g1", "--no-emotions", "--no-collisions"]) == 0
    assert "0 violation(s)" in capsys.readouterr().out
    assert cli.main(["audit", str(tmp_path / "missing")]) == 2
    assert "wavesync audit: error:" in capsys.readouterr().err
    assert cli.main(["evaluate", "--scenarios", str(tmp_path), "--out", str(tmp_path / "eval")]) == 2
    err = capsys.readouterr().err
    assert "wavesync evaluate: error:" in err and "no scenario files" in err
    assert not (tmp_path / "eval").exists()
