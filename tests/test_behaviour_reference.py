"""The paper's five scenes give the same plans and trajectories as the reference
outputs saved in ``tests/data/reference_scenes.npz``, within the cross-CPU tolerance
(docs/determinism.md). A refactor must not change behaviour; an intended change of
behaviour regenerates the reference and says so in its commit:

    python tests/test_behaviour_reference.py --regenerate
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import _paths
from wavesync_motion.numerics import ATOL, compare_records

REFERENCE = Path(__file__).parent / "data" / "reference_scenes.npz"
SCENES = _paths.data_dir("scenarios")
#: The paper's modes; each scene in each, seed 0, stroke alignment.
MODES = ("full", "no_siw", "no_dmp", "no_wavefront")

pytestmark = pytest.mark.numerics


def run_scenes() -> dict[str, np.ndarray]:
    """``{"<scene>/<mode>/schedule": JSON text, ".../t", ".../q"}`` for every scene and mode."""
    from wavesync_motion.gestures.library import GestureLibrary
    from wavesync_motion.pipeline.plan import plan_dialogue
    from wavesync_motion.robot_model.robot import Robot
    from wavesync_motion.scripting.script import Script
    from wavesync_motion.speech import synthesize

    robot = Robot.load("g1")
    library = GestureLibrary.default("g1")
    out: dict[str, np.ndarray] = {}
    for f in sorted(SCENES.glob("s*.json")):
        script = Script.from_json(f)
        speech = synthesize(script)
        for mode in MODES:
            res = plan_dialogue(script, speech.timings, robot, library, mode=mode, seed=0, audio=speech.audio,
                                sample_rate=speech.sample_rate)
            key = f"{f.stem}/{mode}"
            doc = res.schedule_json()
            for provenance in ("robot_profile", "profile_hash"):   # where the robot came from, not behaviour
                doc.pop(provenance, None)
            out[f"{key}/schedule"] = np.array(json.dumps(doc, sort_keys=True))
            out[f"{key}/timings"] = np.array(json.dumps(res.timings_json(), sort_keys=True))
            out[f"{key}/t"] = np.asarray(res.trajectory.t)
            out[f"{key}/q"] = np.asarray(res.trajectory.q)
    return out


@pytest.fixture(scope="module")
def fresh():
    return run_scenes()


def test_scenes_match_the_reference_outputs(fresh):
    with np.load(REFERENCE) as z:
        ref = {k: z[k] for k in z.files}
    assert sorted(fresh) == sorted(ref)
    differences = []
    for key in sorted(ref):
        if key.endswith(("/schedule", "/timings")):
            differences += [f"{key}: {d}" for d in compare_records(json.loads(str(ref[key])),
                                                                    json.loads(str(fresh[key])))]
        elif ref[key].shape != fresh[key].shape:
            differences.append(f"{key}: shape {ref[key].shape} vs {fresh[key].shape}")
        else:
            worst = float(np.max(np.abs(ref[key] - fresh[key]), initial=0.0))
            if worst > ATOL:
                differences.append(f"{key}: differs by {worst:.3g}")
    assert not differences, "\n".join(differences[:20])


if __name__ == "__main__":
    if sys.argv[1:] != ["--regenerate"]:
        raise SystemExit(__doc__)
    np.savez_compressed(REFERENCE, **run_scenes())
    print(f"wrote {REFERENCE}")
