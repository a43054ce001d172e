"""A SIGKILL at every stage of ``wavesync say`` leaves the old outputs or the new ones,
never a mix, and the next run recovers. Split from test_hostile.py: these run whole
processes, so they run on a worker beside the rest of the suite.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from wavesync_motion import _io
from wavesync_motion.cli import main

#: one worker runs this module, so its module-scoped fixtures are built once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("hostile_kill")

TEXT = "Hello there, please stop."


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


STAGES = ("script", "speech", "schedule", "siw", "write", "staged", "swapped")


def _say_command(out: Path, text: str = TEXT) -> list[str]:
    return [sys.executable, "-m", "wavesync_motion.cli", "say", text, "--out", str(out), "-q", "--no-preview"]


def _unkilled_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != _io.KILL_AT_ENV}


@pytest.fixture(scope="module")
def first_outputs(tmp_path_factory) -> Path:
    """The outputs of one complete ``say`` run in a fresh process (every stage's "before")."""
    out = tmp_path_factory.mktemp("first") / "out"
    first = subprocess.run(_say_command(out), env=_unkilled_env(), capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    return out


@pytest.mark.parametrize("stage", STAGES)
def test_sigkill_at_every_stage_leaves_old_or_new_outputs(tmp_path, stage, first_outputs):
    out = tmp_path / "out"
    env = _unkilled_env()
    cmd = _say_command(out)
    shutil.copytree(first_outputs, out)            # the outputs of a complete earlier run
    before = _files(out)
    killed = subprocess.run(cmd[:4] + ["Stop right there, everyone."] + cmd[5:],
                            env={**env, _io.KILL_AT_ENV: stage}, capture_output=True, text=True, timeout=300)
    assert killed.returncode == -9, (killed.returncode, killed.stderr)
    if out.exists():
        after = _files(out)
        complete_new = set(after) == set(before) and after["script.json"] != before["script.json"]
        assert after == before or complete_new, f"mixed outputs after a kill at {stage!r}"
    else:
        assert stage == "swapped"                                       # between the two renames only
    # the recovery run in this process (warm, after whatever it ran before): the debris of the
    # kill is cleaned and the same inputs give the fresh process's bytes
    assert main(cmd[3:]) == 0
    assert _files(out) == before                                        # same inputs, same bytes
    assert not [p.name for p in tmp_path.iterdir() if p.name != "out"], "debris beside --out"
