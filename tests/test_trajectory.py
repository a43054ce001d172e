"""The one Trajectory type and the trajectory.npz reader (wavesync_motion.planning.trajectory)."""
from __future__ import annotations

import numpy as np
import pytest

import wavesync_motion as ws
from wavesync_motion import InputError
from wavesync_motion.planning.trajectory import TRAJECTORY_FILE, Trajectory, load_trajectory


def _arrays(n: int = 50, rate: float = 100.0) -> dict[str, np.ndarray]:
    t = np.arange(n) / rate
    return {"t": t, "q": np.stack([np.sin(t), np.cos(t)], axis=1), "joint_names": np.array(["a_joint", "b_joint"]),
            "rate": np.float64(rate)}


def test_one_type_for_the_composer_the_file_and_the_preview():
    from wavesync_motion.outputs.preview import page, viewer
    from wavesync_motion.planning.composition import composer

    assert ws.Trajectory is Trajectory is composer.Trajectory is page.Trajectory is viewer.Trajectory
    assert ws.load_trajectory is load_trajectory is page.load_trajectory is viewer.load_trajectory


def test_file_round_trip(tmp_path):
    raw = _arrays()
    np.savez(tmp_path / TRAJECTORY_FILE, **raw)
    for source in (tmp_path, tmp_path / TRAJECTORY_FILE):
        tr = load_trajectory(source)
        np.testing.assert_array_equal(tr.t, raw["t"])
        np.testing.assert_array_equal(tr.q, raw["q"])
        assert tr.joint_names == ("a_joint", "b_joint") and tr.rate_hz == 100.0
        assert tr.qd is None and tr.qdd is None and tr.source == str(tmp_path / TRAJECTORY_FILE)
        assert tr.duration_s == pytest.approx(0.49)
    assert load_trajectory(tr) is tr


def test_rate_defaults_to_the_median_step():
    raw = _arrays(rate=50.0)
    del raw["rate"]
    assert load_trajectory(raw).rate_hz == pytest.approx(50.0)
    one = Trajectory(t=[0.0], q=[[0.1, 0.2]], joint_names=("a_joint", "b_joint"))
    assert one.rate_hz > 0 and one.duration_s == 0.0


def test_arrays_are_read_only_copies_and_construction_is_by_keyword():
    raw = _arrays()
    qd = np.zeros_like(raw["q"])
    tr = Trajectory(t=raw["t"], q=raw["q"], qd=qd, joint_names=("a_joint", "b_joint"), rate_hz=100.0)
    raw["q"][0, 0] = 5.0
    qd[0, 0] = 5.0
    assert tr.q[0, 0] == 0.0 and tr.qd[0, 0] == 0.0
    for a in (tr.t, tr.q, tr.qd):
        assert not a.flags.writeable
    with pytest.raises(TypeError):
        Trajectory(raw["t"], raw["q"], ("a_joint", "b_joint"), 100.0)                 # positional: refused


@pytest.mark.parametrize("change, field", [
    ({"q": np.zeros((3, 2))}, "q"),
    ({"t": np.zeros(50)}, "t"),
    ({"joint_names": np.array(["a_joint", "a_joint"])}, "joint_names"),
    ({"rate": np.float64(-1.0)}, "rate"),
    ({"q": np.full((50, 2), np.nan)}, "q"),
])
def test_bad_fields_are_named(change, field):
    with pytest.raises(InputError) as exc:
        load_trajectory({**_arrays(), **change})
    assert exc.value.field == field and exc.value.source == "<arrays>"


def test_derivatives_must_match_the_positions():
    raw = _arrays()
    with pytest.raises(InputError) as exc:
        Trajectory(t=raw["t"], q=raw["q"], qdd=np.zeros((3, 2)), joint_names=("a_joint", "b_joint"))
    assert exc.value.field == "qdd"
    with pytest.raises(InputError) as exc:
        Trajectory(t=raw["t"], q=raw["q"], joint_names=("a_joint", "b_joint"), rate_hz=0.0)
    assert exc.value.field == "rate_hz"
