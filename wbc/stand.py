"""Standing controller: joint PD to the nominal pose plus static gravity compensation."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from robots import JointCommand, Robot
from robots.sim import RobotState

__all__ = ["StandController", "gravity_compensation"]


def gravity_compensation(robot: Robot, q: np.ndarray, data: pin.Data | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques that hold configuration ``q`` statically on all contact points.

    The contact forces are the minimum-norm forces that balance the floating base rows of the
    gravity vector (``J_c,base^T f = g_base``); the joints then supply ``g_joints - J_c,joints^T f``.

    Returns:
        tau (nj,) [N m] and f_world (nc, 3) [N] (LOCAL_WORLD_ALIGNED contact forces).
    """
    model = robot.model
    data = data or model.createData()
    g = pin.computeGeneralizedGravity(model, data, q)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    Jc = np.vstack(
        [
            pin.getFrameJacobian(model, data, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            for f in robot.contact_frame_ids
        ]
    )  # (3 nc, nv)
    f = np.linalg.lstsq(Jc[:, :6].T, g[:6], rcond=None)[0]
    tau = g[6:] - Jc[:, 6:].T @ f
    return tau, f.reshape(-1, 3)


class StandController:
    """Holds the nominal joint pose with the default PD gains and gravity-compensation feed-forward.

    Args:
        robot: the robot.
        control_dt: control period [s].
        kp, kd: (nj,) gains; default the robot's.
    """

    name = "stand"

    def __init__(
        self, robot: Robot, control_dt: float = 0.002, kp: np.ndarray | None = None, kd: np.ndarray | None = None
    ) -> None:
        if not control_dt > 0.0:
            raise ValueError(f"control_dt must be positive, got {control_dt}")
        self.robot = robot
        self.control_dt = control_dt
        self.kp = robot.kp_default if kp is None else np.asarray(kp, float)
        self.kd = robot.kd_default if kd is None else np.asarray(kd, float)
        self._data = robot.model.createData()
        self.q_target = robot.q_joints_nominal
        self.nonfinite_inputs = 0  # calls whose base pose was NaN/inf or not a rotation (damped stand)

    def reset(self, state: RobotState) -> None:
        self.q_target = self.robot.q_joints_nominal

    def compute(self, state: RobotState, t: float) -> JointCommand:
        """The PD hold of ``q_target`` with gravity compensation at the measured base orientation.

        The command reads only the base pose (``p_base_world``, ``quat_base_wxyz``) from ``state``. If it
        is NaN/inf or the quaternion is not a rotation (norm off 1 by more than 0.1), the call returns the
        damped stand (as ``ClassicalController`` does: PD to the nominal joints with twice the default
        kd, plus the nominal pose's gravity torques clipped to the limits) and counts it in
        ``nonfinite_inputs``; the SVD in ``gravity_compensation`` would otherwise raise on NaN data.
        """
        nj = self.robot.nj
        if not _base_pose_ok(state):
            self.nonfinite_inputs += 1
            tau = gravity_compensation(self.robot, self.robot.q_nominal, self._data)[0]
            tau_max = self.robot.limits.tau_max
            return JointCommand(
                self.robot.q_joints_nominal,
                np.zeros(nj),
                np.clip(tau, -tau_max, tau_max),
                self.kp.copy(),
                2.0 * self.kd,
            )
        q = state.q_pin()
        q[7:] = self.q_target  # compensate gravity at the target pose: smoother than at the noisy measured one
        tau_ff, _ = gravity_compensation(self.robot, q, self._data)
        return JointCommand(self.q_target.copy(), np.zeros(nj), tau_ff, self.kp.copy(), self.kd.copy())

    def info(self) -> dict:
        """``nonfinite_inputs``: calls answered by the damped stand because the base pose was unusable."""
        return {"nonfinite_inputs": self.nonfinite_inputs}


def _base_pose_ok(state: RobotState) -> bool:
    """The base position is finite and the base quaternion (w, x, y, z) is a finite rotation."""
    p = np.asarray(state.p_base_world, dtype=float)
    quat = np.asarray(state.quat_base_wxyz, dtype=float)
    if not (math.isfinite(p.sum()) and math.isfinite(quat.sum())):
        return False
    return abs(float(np.linalg.norm(quat)) - 1.0) <= 0.1
