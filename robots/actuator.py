"""The one low-level actuator law shared by every controller, applied at physics rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JointCommand", "apply_actuator_law"]


@dataclass
class JointCommand:
    """What a controller sends to the joints, in joint (Pinocchio) order, each (nj,).

    Attributes:
        q_des: desired joint positions [rad].
        qd_des: desired joint velocities [rad/s].
        tau_ff: feed-forward torques [N m].
        kp: position gains [N m/rad].
        kd: velocity gains [N m s/rad].
    """

    q_des: np.ndarray
    qd_des: np.ndarray
    tau_ff: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    @classmethod
    def pd(cls, q_des: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> JointCommand:
        """Pure PD toward q_des with zero velocity and feed-forward."""
        n = len(q_des)
        return cls(
            np.asarray(q_des, float).copy(), np.zeros(n), np.zeros(n), np.asarray(kp, float), np.asarray(kd, float)
        )

    def validate(self, nj: int) -> None:
        """Raise ValueError if a field has the wrong shape or is not finite."""
        fields = (self.q_des, self.qd_des, self.tau_ff, self.kp, self.kd)
        total = 0.0
        for value in fields:
            if np.shape(value) != (nj,):
                break
            total += float(np.sum(value))
        else:
            if np.isfinite(total):  # a sum is finite only if every term is (fast path)
                return
        for name in ("q_des", "qd_des", "tau_ff", "kp", "kd"):
            value = np.asarray(getattr(self, name))
            if value.shape != (nj,):
                raise ValueError(f"JointCommand.{name} has shape {value.shape}, expected ({nj},)")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"JointCommand.{name} is not finite: {value}")

    def copy(self) -> JointCommand:
        return JointCommand(self.q_des.copy(), self.qd_des.copy(), self.tau_ff.copy(), self.kp.copy(), self.kd.copy())


def apply_actuator_law(
    cmd: JointCommand, q: np.ndarray, qd: np.ndarray, tau_max: np.ndarray, strength: np.ndarray | float = 1.0
) -> np.ndarray:
    """``tau = clip(strength * (kp (q_des - q) + kd (qd_des - qd) + tau_ff), -tau_max, tau_max)`` [N m].

    ``strength`` is the motor-strength scale used for domain randomisation (1 = nominal).
    A non-finite result (a NaN command slipped through) is replaced by zero torque.
    """
    tau = cmd.kp * (cmd.q_des - q) + cmd.kd * (cmd.qd_des - qd) + cmd.tau_ff
    tau = np.clip(strength * tau, -tau_max, tau_max)
    if not np.all(np.isfinite(tau)):
        tau = np.where(np.isfinite(tau), tau, 0.0)
    return tau
