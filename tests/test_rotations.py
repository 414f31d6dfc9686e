"""robots.rotations: the quaternion conventions (MuJoCo wxyz, Pinocchio xyzw) and yaw, written once."""

import mujoco
import numpy as np
import pinocchio as pin

from robots.rotations import R_world_base_of, quat_wxyz_to_xyzw, quat_xyzw_to_wxyz, rot_z, yaw_of
from robots.sim import base_yaw


def test_mujoco_and_pinocchio_quaternions_give_the_same_rotation(rng):
    for _ in range(20):
        quat_wxyz = rng.normal(size=4)
        quat_wxyz /= np.linalg.norm(quat_wxyz)
        np.testing.assert_array_equal(quat_xyzw_to_wxyz(quat_wxyz_to_xyzw(quat_wxyz)), quat_wxyz)
        R_mj = np.zeros(9)
        mujoco.mju_quat2Mat(R_mj, quat_wxyz)
        q = np.concatenate([rng.normal(size=3), quat_wxyz_to_xyzw(quat_wxyz), rng.normal(size=5)])
        R = R_world_base_of(q)
        np.testing.assert_allclose(R, R_mj.reshape(3, 3), atol=1e-14)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        # The same quaternion through Pinocchio's own configuration -> placement map.
        np.testing.assert_array_equal(R, pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix())
        assert R.flags.c_contiguous


def test_yaw_agrees_with_the_mujoco_side_and_rot_z_inverts_it(rng):
    for _ in range(20):
        quat_wxyz = rng.normal(size=4)
        quat_wxyz /= np.linalg.norm(quat_wxyz)
        R_mj = np.zeros(9)
        mujoco.mju_quat2Mat(R_mj, quat_wxyz)
        qpos = np.concatenate([np.zeros(3), quat_wxyz])
        # robots.sim's yaw from the wxyz quaternion (a closed form) equals atan2 on the rotation.
        assert abs(np.angle(np.exp(1j * (yaw_of(R_mj.reshape(3, 3)) - base_yaw(qpos))))) < 1e-12
        yaw = rng.uniform(-np.pi, np.pi)
        assert abs(yaw_of(rot_z(yaw)) - yaw) < 1e-14
        # rot_z(yaw) R_x(roll) keeps the yaw (heading of the body x axis).
        R_roll = pin.rpy.rpyToMatrix(rng.uniform(-1.0, 1.0), 0.0, 0.0)
        assert abs(yaw_of(rot_z(yaw) @ R_roll) - yaw) < 1e-12
    yaws = rng.uniform(-4.0, 4.0, size=(2, 5))
    batch = rot_z(yaws)
    assert batch.shape == (2, 5, 3, 3)
    np.testing.assert_array_equal(batch[1, 3], rot_z(float(yaws[1, 3])))
    np.testing.assert_allclose(rot_z(0.3), pin.rpy.rpyToMatrix(0.0, 0.0, 0.3), atol=1e-15)
