"""The estimator's numpy contact-point kinematics (estimation.leg_kinematics) against Pinocchio.

Random joint angles over the whole joint range and beyond, random joint rates and base angular
velocities, a batch of robots: positions, origin velocities and angular velocities of every contact
frame must be Pinocchio's ``forwardKinematics`` + ``updateFramePlacement`` + ``getFrameVelocity``
(``LOCAL_WORLD_ALIGNED``, base at the origin with the gyro as its angular velocity) to rounding.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from estimation.leg_kinematics import BatchedPointKinematics
from robots import load_robot


def _pinocchio_points(model: pin.Model, frames: list[int], q_joints, qd_joints, gyro):
    data = model.createData()
    q, v = pin.neutral(model), np.zeros(model.nv)
    q[7:], v[3:6], v[6:] = q_joints, gyro, qd_joints
    pin.forwardKinematics(model, data, q, v)
    p = np.array([pin.updateFramePlacement(model, data, f).translation for f in frames])
    vel = [pin.getFrameVelocity(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in frames]
    return p, np.array([x.linear for x in vel]), np.array([x.angular for x in vel])


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_point_kinematics_match_pinocchio(robot_name: str) -> None:
    robot = load_robot(robot_name)
    model, frames = robot.model, list(robot.contact_frame_ids)
    kin = BatchedPointKinematics(model, frames)
    rng = np.random.default_rng(11)
    n, nj = 12, model.nq - 7
    q = rng.uniform(-np.pi, np.pi, (n, nj))
    qd = rng.normal(0.0, 5.0, (n, nj))
    gyro = rng.normal(0.0, 2.0, (n, 3))
    p, v, w = kin(q, qd, gyro)
    assert p.shape == v.shape == w.shape == (n, len(frames), 3)
    for i in range(n):
        p_ref, v_ref, w_ref = _pinocchio_points(model, frames, q[i], qd[i], gyro[i])
        np.testing.assert_allclose(p[i], p_ref, rtol=0, atol=1e-13)
        np.testing.assert_allclose(v[i], v_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(w[i], w_ref, rtol=0, atol=1e-12)
    # At rest with the base still, nothing moves; at the nominal pose the points are the robot's own.
    p0, v0, w0 = kin(robot.q_joints_nominal[None], np.zeros((1, nj)), np.zeros((1, 3)))
    assert not v0.any() and not w0.any()
    np.testing.assert_allclose(p0[0], robot.contact_positions(robot.q_nominal) - robot.q_nominal[:3], atol=1e-12)


def test_point_kinematics_reject_prismatic_chains() -> None:
    """A joint the numpy walk does not model (here a prismatic one) is refused at construction."""
    model = pin.Model()
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    model.appendBodyToJoint(root, pin.Inertia.Random(), pin.SE3.Identity())
    slider = model.addJoint(root, pin.JointModelPX(), pin.SE3.Identity(), "slider")
    model.appendBodyToJoint(slider, pin.Inertia.Random(), pin.SE3.Identity())
    foot = model.addFrame(pin.Frame("foot", slider, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ValueError, match="revolute"):
        BatchedPointKinematics(model, [foot])


def test_estimator_update_benchmark_variants_agree() -> None:
    """``benchmarks/estimator_update.py``: on the same recorded readings the exact path is the per-robot
    filters bit for bit, the fast path (numpy or Pinocchio kinematics) equal to rounding."""
    from benchmarks.estimator_update import VARIANTS, record, run

    sample_dt, readings = record("go2", 3, 2)
    assert len(readings) >= 10 and all(len(rs) == 3 for rs in readings)
    states = {v: run(v, "go2", sample_dt, readings)[1] for v in VARIANTS}
    ref = states["per_robot"]
    assert np.array_equal(states["exact"], ref)
    for v in ("fast", "fast_pinocchio_kinematics"):
        np.testing.assert_allclose(states[v], ref, rtol=0, atol=1e-12)
    assert np.ptp(ref[:, 0]) > 0.0  # the robots' filters moved apart (different readings per robot)
