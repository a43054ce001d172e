"""numpy's batched forward kinematics agrees with Pinocchio's (wavesync_motion.robot_model.kinematics)."""
from __future__ import annotations

import numpy as np
import pytest

from wavesync_motion.robot_model.kinematics import joint_placements


@pytest.mark.parametrize("name", ["g1", "talos", "icub"])      # iCub: unaligned revolute joints
def test_joint_placements_match_pinocchio(name):
    import pinocchio as pin

    from wavesync_motion.robot_model.model import Robot

    robot = Robot.load(name)
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(4)
    q_full = np.tile(np.asarray(robot.neutral_full, dtype=float), (25, 1))
    q_full[:, robot.q_index] = rng.uniform(robot.lower, robot.upper, (25, robot.n_joints))
    ids = list(range(model.njoints))
    got = joint_placements(model, q_full, ids)
    assert got is not None and got.shape == (25, len(ids), 4, 4)
    for k, x in enumerate(q_full):
        pin.forwardKinematics(model, data, x)
        want = np.stack([data.oMi[j].homogeneous for j in ids])
        assert np.allclose(got[k], want, rtol=0, atol=1e-12)


def test_an_unsupported_joint_gives_none():
    import pinocchio as pin

    model = pin.Model()
    j = model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    assert joint_placements(model, np.tile(pin.neutral(model), (3, 1)), [j]) is None
