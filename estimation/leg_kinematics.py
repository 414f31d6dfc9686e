"""Contact-point kinematics of N robots in numpy: what the estimator's per-robot Pinocchio calls give.

:class:`BatchedPointKinematics` evaluates, for a batch of joint readings, the positions, linear and
angular velocities of a robot's contact frames relative to its base (base at the origin, identity
orientation, base angular velocity = the gyro, zero base linear velocity: the frame
:meth:`estimation.batched.BatchedStateEstimator._kinematics_into` works in), all robots and all points at
once. It walks the kinematic tree from the free flyer to the contact frames' parent joints, one tree
depth at a time (every joint of that depth, every robot, in a few array operations), with the same
quantities Pinocchio's ``forwardKinematics`` + ``updateFramePlacement`` + ``getFrameVelocity``
(``LOCAL_WORLD_ALIGNED``) compute; the results agree to rounding (~1e-16 m, other summation orders:
``tests/test_leg_kinematics.py``). Only 1-dof revolute joints (``JointModelR{X,Y,Z}``,
``JointModelRevoluteUnaligned``) may sit between the base and a contact frame; anything else raises at
construction.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from estimation.estimator import _cross

__all__ = ["BatchedPointKinematics"]

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _joint_axis(joint: pin.JointModel) -> np.ndarray:
    """(3,) unit rotation axis of a 1-dof revolute joint, in its own frame."""
    name = joint.shortname()
    if name in _AXES:
        return np.array(_AXES[name])
    if name == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    raise ValueError(f"contact-point kinematics supports revolute joints only, got {name}")


class BatchedPointKinematics:
    """Base-frame kinematics of a robot's contact frames for a batch of joint readings.

    The contact frames' parent joints are the ends of L chains ("legs") of D joints from the free
    flyer (shorter chains are padded at their base with fixed identity joints); the walk down the
    chains is D steps of array operations over (N robots, L legs), the joints' sines, cosines and
    velocity terms are computed for every joint of the batch at once.

    Args:
        model: the Pinocchio model (free-flyer root: joint 1).
        frame_ids: the contact frames (nc,), in the order the outputs take.
    """

    def __init__(self, model: pin.Model, frame_ids: list[int]) -> None:
        parents = [model.frames[f].parentJoint for f in frame_ids]
        ends = sorted(set(parents))
        chains: list[list[int]] = []
        for j in ends:
            chain = []
            while j > 1:
                chain.append(j)
                j = model.parents[j]
            if j != 1:
                raise ValueError("the contact frames must hang below the free-flyer joint 1")
            chains.append(chain[::-1])
        L, D = len(chains), max(len(c) for c in chains)
        R0 = np.tile(np.eye(3), (L, D, 1, 1))  # (L, D, 3, 3) parent joint -> joint at q = 0
        p0 = np.zeros((L, D, 3))  # (L, D, 3) joint origin in the parent joint's frame [m]
        axis = np.zeros((L, D, 3))  # (L, D, 3) rotation axis, joint frame (zero: a padding joint)
        iq = np.zeros((L, D), dtype=int)  # into q_joints
        iv = np.zeros((L, D), dtype=int)  # into qd_joints
        for leg, chain in enumerate(chains):
            for d, j in enumerate(chain, start=D - len(chain)):
                R0[leg, d] = model.jointPlacements[j].rotation
                p0[leg, d] = model.jointPlacements[j].translation
                axis[leg, d] = _joint_axis(model.joints[j])
                iq[leg, d], iv[leg, d] = model.joints[j].idx_q - 7, model.joints[j].idx_v - 6
        # Rodrigues: R0 R(axis, q) = R0 + sin(q) R0 [a]x + (1 - cos(q)) R0 [a]x^2.
        K = np.array([[pin.skew(a) for a in row] for row in axis])
        self._R0, self._R0K, self._R0K2 = R0, R0 @ K, R0 @ K @ K
        self._p0, self._axis = p0, axis[..., None]
        self._iq, self._iv = iq.reshape(-1), iv.reshape(-1)
        self._L, self._D = L, D
        self._leg = np.array([ends.index(j) for j in parents])  # (nc,) leg of each contact frame
        self._frame_p = np.array([model.frames[f].placement.translation for f in frame_ids])[..., None]  # (nc, 3, 1)
        self.n_points = len(frame_ids)

    def __call__(
        self, q_joints: np.ndarray, qd_joints: np.ndarray, gyro_body: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Contact frames of N robots relative to their base, base axes.

        Args:
            q_joints: (N, nj) joint angles [rad]; qd_joints: (N, nj) joint rates [rad/s];
            gyro_body: (N, 3) base angular velocity [rad/s], base frame.

        Returns:
            (N, nc, 3) frame positions [m], (N, nc, 3) frame origin velocities [m/s] and (N, nc, 3)
            frame angular velocities [rad/s], all relative to the base, base axes.
        """
        n, L, D = q_joints.shape[0], self._L, self._D
        q = q_joints[:, self._iq].reshape(n, L, D, 1, 1)
        R_local = self._R0 + np.sin(q) * self._R0K + (1.0 - np.cos(q)) * self._R0K2  # (N, L, D, 3, 3)
        R = np.empty((n, L, D, 3, 3))  # joint frames, base axes
        R[:, :, 0] = R_local[:, :, 0]
        for d in range(1, D):
            np.matmul(R[:, :, d - 1], R_local[:, :, d], out=R[:, :, d])
        # Joint origins [m]: each the previous one plus its placement offset in the previous joint's axes.
        step = np.empty((n, L, D, 3))
        step[:, :, 0] = self._p0[:, 0]
        step[:, :, 1:] = np.matmul(R[:, :, :-1], self._p0[:, 1:, :, None])[..., 0]
        p = np.cumsum(step, axis=2)  # (N, L, D, 3)
        # Each joint's angular velocity about its world axis (N, L, D, 3).
        u = np.matmul(R, self._axis)[..., 0] * qd_joints[:, self._iv].reshape(n, L, D, 1)
        # A rigid chain: a point x moves at sum_d u_d x (x - p_d) + gyro x x = w x x - sum_d u_d x p_d.
        w = u.sum(axis=2) + gyro_body[:, None, :]  # (N, L, 3) the chain end's angular velocity
        m = _cross(u, p).sum(axis=2)  # (N, L, 3)
        leg = self._leg
        p_f = p[:, leg, D - 1] + np.matmul(R[:, leg, D - 1], self._frame_p)[..., 0]  # (N, nc, 3)
        w_f = w[:, leg]
        return p_f, _cross(w_f, p_f) - m[:, leg], w_f
