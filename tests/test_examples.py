"""The scripts in examples/ run as a user runs them: exit code 0 and their outputs."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
TIMEOUT_S = 600


def run_example(name: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=TIMEOUT_S)
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc


def test_build_library(tmp_path):
    proc = run_example("build_library.py", str(tmp_path / "lib"))
    manifest = json.loads((tmp_path / "lib" / "manifest.json").read_text())
    assert sorted(manifest["clips"]) == ["hello", "point", "stop"]
    assert all((tmp_path / "lib" / f"{label}.json").is_file() for label in manifest["clips"])
    assert "retrieves 'hello'" in proc.stdout


def test_schedule_dialogue(tmp_path):
    proc = run_example("schedule_dialogue.py", str(tmp_path / "out"))
    out = tmp_path / "out"
    assert {"schedule.json", "trajectory.npz", "speech.wav", "timings.json", "audit.json"} <= \
        {p.name for p in out.iterdir()}
    assert json.loads((out / "audit.json").read_text())["ok"] is True
    labels = [g["label"] for g in json.loads((out / "schedule.json").read_text())["gestures"]]
    assert labels == ["hello", "stop", "point"]
    with np.load(out / "trajectory.npz") as npz:
        assert npz["q"].shape[0] == npz["t"].shape[0] > 100
    assert "audit ok" in proc.stdout


def test_audit_library(tmp_path):
    proc = run_example("audit_library.py", str(tmp_path / "audit"), "--library", str(ROOT / "library" / "g1"))
    report = json.loads((tmp_path / "audit" / "audit.json").read_text())
    clips = json.loads((ROOT / "library" / "g1" / "manifest.json").read_text())["clips"]
    assert {f["subject"] for f in report["findings"]} == set(clips)
    assert report["ok"] is True and "21 clips audited, 0 violation(s)" in proc.stdout
