"""Weighted least-squares tasks of the whole-body QP and the model state they read.

A :class:`Task` maps the robot state to one least-squares term ``weight * ||A x_block - b||^2`` over one
block of the decision vector ``x = [a (nv), f (3 ns)]``: ``block == "a"`` (generalised accelerations,
Pinocchio LOCAL free-flyer convention) or ``block == "f"`` (world-frame forces of the ns stance
contact points). Acceleration tasks follow the classical PD law in the world frame::

    a_des = a_ref + kp * (p_ref - p) + kd * (v_ref - v),   A = J,   b = a_des - Jdot v

with ``J`` the LOCAL_WORLD_ALIGNED frame Jacobian and ``Jdot v`` the classical frame acceleration at
``a = 0``. Targets are set on the task (``set_target``) before each solve.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Literal

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from wbc.constraints import ContactSet

__all__ = [
    "ComTask",
    "ContactForceTask",
    "FrameTask",
    "PostureTask",
    "RegularizationTask",
    "Task",
    "WBCState",
]

_LWA = pin.LOCAL_WORLD_ALIGNED


class WBCState:
    """Pinocchio quantities at one state (q, v), computed once per solve and shared by tasks/constraints.

    ``update`` runs one ``pin.computeAllTerms`` (which also leaves the zero-acceleration drift in
    ``data.a``) and one ``pin.updateFramePlacements``; frame Jacobians, velocities and drifts are then
    read per frame on demand and cached until the next ``update``.

    Attributes:
        q: (nq,) configuration; v: (nv,) velocity (free-flyer LOCAL convention).
        M: (nv, nv) joint-space inertia matrix (symmetric, armature included) [kg, kg m^2].
        h: (nv,) nonlinear effects C(q, v) v + g(q) [N, N m].
    """

    def __init__(
        self,
        model: pin.Model,
        data: pin.Data | None = None,
        M: np.ndarray | None = None,
        h: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.data = model.createData() if data is None else data
        self.nv = model.nv
        self.q = np.zeros(model.nq)
        self.v = np.zeros(model.nv)
        # M and h are written in place (they may be views into a caller's batch arrays: wbc.assembly).
        self.M = np.zeros((model.nv, model.nv)) if M is None else M
        self.h = np.zeros(model.nv) if h is None else h
        self._tril = np.tril_indices(model.nv, -1)
        self._mirror = _crba_fills_upper_only(model)
        self._jac: dict[int, np.ndarray] = {}
        self._drift: dict[int, np.ndarray] = {}
        self._com: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def update(self, q: np.ndarray, v: np.ndarray) -> None:
        """Recompute the model terms at (q (nq,), v (nv,)): one ``computeAllTerms`` (kinematics, frame
        placements, M, h, joint Jacobians, CoM position/velocity/Jacobian, the a = 0 drift)."""
        model, data = self.model, self.data
        self.q, self.v = q, v
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        M = self.M
        M[:] = data.M
        if self._mirror:  # older Pinocchio: crba fills the upper triangle only
            M[self._tril] = M.T[self._tril]
        self.h[:] = data.nle
        self._jac.clear()
        self._drift.clear()
        self._com = None

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """(6, nv) LOCAL_WORLD_ALIGNED Jacobian of a frame: rows [linear (world), angular (world)]."""
        J = self._jac.get(frame_id)
        if J is None:
            J = pin.getFrameJacobian(self.model, self.data, frame_id, _LWA)
            self._jac[frame_id] = J
        return J

    def frame_drift(self, frame_id: int) -> np.ndarray:
        """(6,) ``Jdot v`` of the frame in LOCAL_WORLD_ALIGNED: [classical linear acc, angular acc] at a = 0."""
        d = self._drift.get(frame_id)
        if d is None:
            d = pin.getFrameClassicalAcceleration(self.model, self.data, frame_id, _LWA).vector
            self._drift[frame_id] = d
        return d

    def frame_velocity(self, frame_id: int) -> np.ndarray:
        """(6,) frame velocity in LOCAL_WORLD_ALIGNED: [v_origin_world [m/s], w_world [rad/s]]."""
        return pin.getFrameVelocity(self.model, self.data, frame_id, _LWA).vector

    def frame_position(self, frame_id: int) -> np.ndarray:
        """(3,) frame origin in the world frame [m]."""
        return self.data.oMf[frame_id].translation

    def frame_rotation(self, frame_id: int) -> np.ndarray:
        """(3, 3) world_R_frame."""
        return self.data.oMf[frame_id].rotation

    def com(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """CoM (p_com_world (3,) [m], v_com_world (3,) [m/s], J_com (3, nv), Jdot_com v (3,) [m/s^2])."""
        if self._com is None:
            model, data = self.model, self.data
            # computeAllTerms left the a = 0 drift in data.a: the ACCELERATION level reuses it.
            pin.centerOfMass(model, data, pin.ACCELERATION, False)
            J = data.Jcom.copy()
            self._com = (data.com[0].copy(), J @ self.v, J, data.acom[0].copy())
        return self._com


def _crba_fills_upper_only(model: pin.Model) -> bool:
    """True when ``computeAllTerms`` leaves M's strict lower triangle unset (it must then be mirrored).

    Pinocchio 3 returns the full symmetric M; checked once per model at a random state, because the
    mirror costs about 8 us per call for the G1."""
    data = model.createData()
    rng = np.random.default_rng(0)
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    pin.computeAllTerms(model, data, q, rng.standard_normal(model.nv))
    M = data.M
    return not np.array_equal(M, M.T)


class Task(ABC):
    """One least-squares term ``weight * ||A x_block - b||^2``.

    Attributes:
        weight: scalar weight (>= 0) of the term in the QP cost.
        block: ``"a"`` (A has nv columns) or ``"f"`` (A has 3 ns columns, ns stance points).
    """

    block: Literal["a", "f"] = "a"

    def __init__(self, weight: float) -> None:
        if not weight >= 0.0:
            raise ValueError(f"{type(self).__name__}: weight must be >= 0, got {weight}")
        self.weight = float(weight)

    @abstractmethod
    def compute(self, state: WBCState, contacts: ContactSet) -> tuple[np.ndarray, np.ndarray]:
        """Return (A (k, nv or 3 ns), b (k,)) at the current state."""


def _gains(value: float | np.ndarray, size: int, name: str) -> np.ndarray:
    g = np.broadcast_to(np.asarray(value, dtype=float), (size,)).copy()
    if not np.all(g >= 0.0):
        raise ValueError(f"gain {name} must be >= 0, got {value}")
    return g


class FrameTask(Task):
    """PD tracking of a frame's position, orientation or both, in the world frame.

    Error conventions: position ``p_ref - p`` [m]; orientation ``log3(R_ref R^T)`` [rad] (world frame).
    Rows are [linear (3)] for ``"position"``, [angular (3)] for ``"orientation"``, [linear, angular]
    for ``"pose"``.
    """

    def __init__(
        self,
        frame_id: int,
        mode: Literal["position", "orientation", "pose"],
        kp: float | np.ndarray,
        kd: float | np.ndarray,
        weight: float,
        kp_rot: float | np.ndarray | None = None,
        kd_rot: float | np.ndarray | None = None,
    ) -> None:
        super().__init__(weight)
        if mode not in ("position", "orientation", "pose"):
            raise ValueError(f"FrameTask mode must be 'position', 'orientation' or 'pose', got {mode!r}")
        self.frame_id = int(frame_id)
        self.mode = mode
        self.kp, self.kd = _gains(kp, 3, "kp"), _gains(kd, 3, "kd")
        self.kp_rot = self.kp if kp_rot is None else _gains(kp_rot, 3, "kp_rot")
        self.kd_rot = self.kd if kd_rot is None else _gains(kd_rot, 3, "kd_rot")
        self._rows = {"position": slice(0, 3), "orientation": slice(3, 6), "pose": slice(0, 6)}[mode]
        self.p_ref_world = np.zeros(3)
        self.v_ref_world = np.zeros(3)
        self.a_ref_world = np.zeros(3)
        self.R_ref_world = np.eye(3)
        self.w_ref_world = np.zeros(3)
        self.dw_ref_world = np.zeros(3)

    def set_target(
        self,
        p_world: np.ndarray | None = None,
        v_world: np.ndarray | None = None,
        a_world: np.ndarray | None = None,
        R_world: np.ndarray | None = None,
        w_world: np.ndarray | None = None,
        dw_world: np.ndarray | None = None,
    ) -> None:
        """Set the reference: position [m], velocity [m/s], acceleration [m/s^2] of the frame origin,
        world_R_frame (3, 3), angular velocity [rad/s] and acceleration [rad/s^2], all in the world frame.
        Arguments left as None keep their previous value."""
        if p_world is not None:
            self.p_ref_world = p_world
        if v_world is not None:
            self.v_ref_world = v_world
        if a_world is not None:
            self.a_ref_world = a_world
        if R_world is not None:
            self.R_ref_world = R_world
        if w_world is not None:
            self.w_ref_world = w_world
        if dw_world is not None:
            self.dw_ref_world = dw_world

    def compute(self, state: WBCState, contacts: ContactSet) -> tuple[np.ndarray, np.ndarray]:
        fid = self.frame_id
        J = state.frame_jacobian(fid)[self._rows]
        drift = state.frame_drift(fid)
        vel = state.frame_velocity(fid)
        parts = []
        if self.mode != "orientation":
            e_p = self.p_ref_world - state.frame_position(fid)
            parts.append(self.a_ref_world + self.kp * e_p + self.kd * (self.v_ref_world - vel[:3]) - drift[:3])
        if self.mode != "position":
            e_R = pin.log3(self.R_ref_world @ state.frame_rotation(fid).T)
            parts.append(self.dw_ref_world + self.kp_rot * e_R + self.kd_rot * (self.w_ref_world - vel[3:]) - drift[3:])
        b = parts[0] if len(parts) == 1 else np.concatenate(parts)
        return J, b


class ComTask(Task):
    """PD tracking of the centre of mass in the world frame: rows (3,) of ``J_com a = a_des - Jdot_com v``."""

    def __init__(self, kp: float | np.ndarray, kd: float | np.ndarray, weight: float) -> None:
        super().__init__(weight)
        self.kp, self.kd = _gains(kp, 3, "kp"), _gains(kd, 3, "kd")
        self.p_ref_world = np.zeros(3)
        self.v_ref_world = np.zeros(3)
        self.a_ref_world = np.zeros(3)

    def set_target(self, p_world: np.ndarray, v_world: np.ndarray, a_world: np.ndarray) -> None:
        """CoM reference position [m], velocity [m/s], acceleration [m/s^2], world frame, (3,) each."""
        self.p_ref_world, self.v_ref_world, self.a_ref_world = p_world, v_world, a_world

    def compute(self, state: WBCState, contacts: ContactSet) -> tuple[np.ndarray, np.ndarray]:
        p, vcom, J, drift = state.com()
        a_des = self.a_ref_world + self.kp * (self.p_ref_world - p) + self.kd * (self.v_ref_world - vcom)
        return J, a_des - drift


class PostureTask(Task):
    """Joint-space PD toward a posture: rows (nj,) ``a_j = kp (q_ref - q_j) - kd qd_j``, scaled per joint.

    ``joint_weights`` (nj,) >= 0 multiplies each row's squared error (e.g. larger on G1 arms/waist).
    """

    def __init__(self, nv: int, kp: float, kd: float, weight: float, joint_weights: np.ndarray | None = None) -> None:
        super().__init__(weight)
        nj = nv - 6
        self.kp, self.kd = float(kp), float(kd)
        w = np.ones(nj) if joint_weights is None else np.asarray(joint_weights, dtype=float)
        if w.shape != (nj,) or not np.all(w >= 0.0):
            raise ValueError(f"joint_weights must be (nj,) = ({nj},) and >= 0, got shape {w.shape}")
        self._sqrt_w = np.sqrt(w)
        self._A = np.zeros((nj, nv))
        self._A[:, 6:] = np.diag(self._sqrt_w)
        self.q_ref = np.zeros(nj)

    def set_target(self, q_joints: np.ndarray) -> None:
        """Joint posture target (nj,) [rad], Pinocchio joint order."""
        self.q_ref = q_joints

    def compute(self, state: WBCState, contacts: ContactSet) -> tuple[np.ndarray, np.ndarray]:
        a_des = self.kp * (self.q_ref - state.q[7:]) - self.kd * state.v[6:]
        return self._A, self._sqrt_w * a_des


class ContactForceTask(Task):
    """Stance contact forces toward reference forces (e.g. from the MPC): rows (3 ns,) ``f = f_ref``."""

    block = "f"

    def __init__(self, weight: float, n_contacts: int) -> None:
        super().__init__(weight)
        self.f_ref_world = np.zeros((n_contacts, 3))

    def set_target(self, f_world: np.ndarray) -> None:
        """Reference forces (nc, 3) [N] in the world frame for every contact point (swing rows unused)."""
        self.f_ref_world = f_world

    def compute(self, state: WBCState, contacts: ContactSet) -> tuple[np.ndarray, np.ndarray]:
        return contacts.eye_f, self.f_ref_world[contacts.stance_idx].reshape(-1)


class RegularizationTask(Task):
    """Small Tikhonov term ``||x_block||^2`` that makes the QP strictly convex (block ``"a"`` or ``"f"``)."""

    def __init__(self, weight: float, block: Literal["a", "f"], nv: int) -> None:
        super().__init__(weight)
        if block not in ("a", "f"):
            raise ValueError(f"block must be 'a' or 'f', got {block!r}")
        self.block = block
        self._eye_a = np.eye(nv)
        self._zero_a = np.zeros(nv)

    def compute(self, state: WBCState, contacts: ContactSet) -> tuple[np.ndarray, np.ndarray]:
        if self.block == "a":
            return self._eye_a, self._zero_a
        return contacts.eye_f, np.zeros(contacts.nf)
