"""The evaluation (``wavesync evaluate``) in its smoke mode: tables, results.json, jerk.png, human annotations."""
from __future__ import annotations

import json

import pytest

from wavesync_motion.checks import evaluation as evaluate

#: one worker runs this module, so its module-scoped fixtures are built once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("evaluate")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    return out, evaluate.evaluate(out, quick=True)


def test_quick_run_writes_results_and_fig4(quick):
    out, res = quick
    assert (out / "jerk.png").stat().st_size > 1000
    data = json.loads((out / "results.json").read_text())
    assert data["scenarios"] == ["S1", "S5"]
    assert set(data["tables"]) == {f"{m}/stroke" for m in ("fluent", "full", "no_siw", "no_dmp", "no_wavefront")}
    assert data["references"] == ["t_c", "prominence"]
    assert "proxy t_c" in res["text"] and "proxy prominence" in res["text"]


def test_full_mode_scores_are_consistent(quick):
    _, res = quick
    tab = res["tables"]["full/stroke"]
    for ref in ("t_c", "prominence"):
        t = tab[ref]
        assert t["event_weighted"]["events"] == 4                  # S1: 3 events, S5: 1
        assert 0.0 <= t["scenario_average"]["hbs"] <= 1.0
        for s in t["scenarios"]:
            assert s["hbs"] >= 1.0 - s["mean_pam_ms"] / 1e3 - 1e-9  # clamping can only raise HbS
    kin = tab["kinematics"]
    assert kin["gestures"] == 4 and kin["max_velocity_ratio"] <= 1.0
    assert kin["jerk_rms_mean"] > 0 and kin["jerk_peak_max"] >= kin["jerk_rms_mean"]


def test_human_annotations_at_the_predicted_peaks_score_one(quick, tmp_path):
    _, res = quick
    runs = res["runs"]["full/stroke"]
    ann = {"timeline": "final", "trim": 0.1,
           "scenarios": {sid: [[e["peak_s"] + d for d in (-0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5)]
                               for e in r["events"]] for sid, r in runs.items()}}
    path = tmp_path / "ann.json"
    path.write_text(json.dumps(ann))
    again = evaluate.evaluate(tmp_path / "out", path, quick=True, modes=("full",))
    t = again["tables"]["full/stroke"]["human"]
    assert t["event_weighted"]["hbs"] == pytest.approx(1.0)         # the outliers are trimmed away
    assert t["scenario_average"]["mean_pam_ms"] == pytest.approx(0.0, abs=1e-6)
    assert "human consensus" in again["text"]


def test_annotation_file_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"S1": [1.0, 2.0]}))
    with pytest.raises(ValueError):
        evaluate.load_annotations(bad)
