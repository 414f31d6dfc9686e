"""Joint friction identification: a chirp on a robot in the air, least squares on the dynamics residual.

The robot floats free of the floor (zero gravity, no contact: for the joint rows of the equations of
motion this is the hung robot, since the base motion is measured and enters the rigid-body model); every
joint follows a PD-tracked chirp around the nominal pose, each with its own phase. Per joint ``j``, the
torque the rigid-body model (Pinocchio RNEA at the measured ``q, v, a``, nominal armature included)
does not explain is fitted as

    tau_j - RNEA_j(q, v, a) = D_j qd_j + F_j sign(qd_j) + delta_armature_j qdd_j

by least squares, with standard errors from the residual variance. Samples slower than
``min_speed`` are left out: near rest dry friction sticks (any torque below ``F``), not ``F sign(qd)``.

The plant is the project's :class:`robots.plant.Plant`, so the robot to identify is given as
:class:`robots.plant.Perturbations` (``hwbc identify go2 --joint-damping 2 --joint-friction 0.3``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from robots import JointCommand, load_robot
from robots.plant import Perturbations, Plant

__all__ = ["ChirpCfg", "identify_joint_friction"]


@dataclass(frozen=True)
class ChirpCfg:
    """The excitation: ``q_ref = q_nominal + amplitude * sin(phase_j + 2 pi (f0 t + (f1 - f0) t^2 / (2 T)))``.

    Attributes:
        duration_s: T [s]. f0_hz, f1_hz: start and end frequency [Hz]. amplitude_rad: [rad].
        kp, kd: the tracking PD [N m/rad], [N m s/rad]. min_speed: samples with ``|qd| <`` this
            [rad/s] are not fitted. eps: smooth-sign scale of the friction model written out [rad/s].
    """

    duration_s: float = 4.0
    f0_hz: float = 0.3
    f1_hz: float = 3.0
    amplitude_rad: float = 0.3
    kp: float = 40.0
    kd: float = 1.0
    min_speed: float = 0.5
    eps: float = 0.05

    def __post_init__(self) -> None:
        values = (self.duration_s, self.f0_hz, self.f1_hz, self.amplitude_rad, self.kp, self.kd, self.min_speed)
        if not all(math.isfinite(x) and x > 0.0 for x in values) or not self.eps > 0.0:
            raise ValueError(f"chirp settings must be positive finite numbers, got {self}")


def _chirp_reference(robot, cfg: ChirpCfg, t: float) -> np.ndarray:
    nj = robot.nj
    phase = 2.0 * np.pi * (cfg.f0_hz * t + (cfg.f1_hz - cfg.f0_hz) * t * t / (2.0 * cfg.duration_s))
    offsets = 2.0 * np.pi * np.arange(nj) / nj
    q = robot.q_nominal[7:] + cfg.amplitude_rad * np.sin(phase + offsets)
    return np.clip(q, robot.limits.q_min, robot.limits.q_max)


def identify_joint_friction(
    robot_name: str, plant_perturbations: Perturbations | None = None, cfg: ChirpCfg | None = None, dt: float = 0.002
) -> dict:
    """Fit each joint's viscous damping, dry friction and armature from a chirp.

    Args:
        robot_name: a registered robot.
        plant_perturbations: the robot to identify (the plant-model fields matter; pushes are ignored).
        cfg: the excitation and fit settings.
        dt: physics timestep [s].

    Returns:
        ``{"robot", "samples", "joints": [{name, damping, damping_se, coulomb, coulomb_se, armature,
        armature_se, rms_residual, n_fit}], "friction_model": {damping, coulomb, eps}}`` (units: N m s/rad,
        N m, kg m^2, N m); ``friction_model`` is what ``hwbc run --friction-model`` reads.
    """
    cfg = cfg or ChirpCfg()
    robot = load_robot(robot_name, dt=dt)
    pert = plant_perturbations or Perturbations()
    q0 = robot.q_nominal.copy()
    q0[2] += 1.0
    plant = Plant(robot, Perturbations(**{**vars(pert), "pushes": ()}), q0)
    plant.model.opt.gravity[:] = 0.0  # the plant's own copy: in the air, no contact
    nj, n = robot.nj, int(round(cfg.duration_s / robot.dt))
    qs, vs, taus = np.empty((n + 1, robot.nq)), np.empty((n + 1, robot.nv)), np.empty((n, nj))
    v_world = np.empty((n + 1, 3))  # base linear velocity in the world frame: what MuJoCo integrates
    rot = np.empty((n, 3, 3))  # R_world_base
    zero = np.zeros(nj)
    kp, kd = np.full(nj, cfg.kp), np.full(nj, cfg.kd)
    touched = np.zeros(n, dtype=bool)
    at_limit = np.zeros((n, nj), dtype=bool)
    m = plant.model
    joint_of_dof = {int(dof): j for j, dof in enumerate(robot.mj_qvel_idx)}
    limit_type = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)
    for k in range(n):
        state = plant.observe(np.zeros(3))
        qs[k], vs[k] = state.q_pin(), state.v_pin()
        rot[k] = state.R_world_base
        v_world[k] = rot[k] @ state.v_base_body
        plant.set_command(JointCommand(_chirp_reference(robot, cfg, k * robot.dt), zero, zero, kp, kd))
        taus[k] = plant.step()
        d = plant.data
        touched[k] = d.ncon > 0
        for i in np.flatnonzero(d.efc_type[: d.nefc] == limit_type):
            at_limit[k, joint_of_dof[int(m.jnt_dofadr[d.efc_id[i]])]] = True
    state = plant.observe(np.zeros(3))
    qs[n], vs[n] = state.q_pin(), state.v_pin()
    v_world[n] = state.R_world_base @ state.v_base_body
    # The integrator (semi-implicit, damping implicit) steps v_{k+1} = v_k + dt a_k with the passive
    # forces at v_{k+1}: regress a_k on the state at k and the joint velocity at k + 1. MuJoCo steps the
    # base's linear velocity in the world frame, Pinocchio's acceleration is the derivative of the
    # base-frame twist: a_lin = R_k^T a_world - w_k x v_body_k, exactly (the difference of the
    # base-frame velocities is that only to O(dt), and on the G1, whose base spins under 29 chirping
    # joints, the O(dt) error left 0.3 N m in the hip and waist residuals and biased F by up to 40 %).
    acc = np.diff(vs, axis=0) / robot.dt
    a_world = np.diff(v_world, axis=0) / robot.dt
    acc[:, :3] = np.einsum("kji,kj->ki", rot, a_world) - np.cross(vs[:n, 3:6], vs[:n, :3])
    model = pin.Model(robot.model)
    model.gravity.setZero()  # as the plant's
    data = model.createData()
    residual = np.empty((n, nj))
    for k in range(n):
        residual[k] = taus[k] - pin.rnea(model, data, qs[k], vs[k], acc[k])[6:]
    qd, qdd = vs[1:, 6:], acc[:, 6:]
    armature0 = np.array(model.armature[6:])
    joints = []
    for j, name in enumerate(robot.joint_names):
        # Contacts (the feet can touch each other) and the joint's limit are not in the model: those
        # samples are left out.
        keep = (np.abs(qd[:, j]) >= cfg.min_speed) & ~touched & ~at_limit[:, j]
        X = np.column_stack([qd[keep, j], np.sign(qd[keep, j]), qdd[keep, j]])
        y = residual[keep, j]
        if keep.sum() < 10 * X.shape[1]:
            raise RuntimeError(f"joint {name}: too few moving samples ({int(keep.sum())}) to fit")
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        r = y - X @ coef
        dof = max(1, len(y) - X.shape[1])
        sigma2 = float(r @ r) / dof
        se = np.sqrt(np.diag(sigma2 * np.linalg.inv(X.T @ X)))
        joints.append(
            {
                "name": name,
                "damping": float(coef[0]),
                "damping_se": float(se[0]),
                "coulomb": float(coef[1]),
                "coulomb_se": float(se[1]),
                "armature": float(armature0[j] + coef[2]),
                "armature_se": float(se[2]),
                "rms_residual": float(np.sqrt(sigma2)),
                "n_fit": int(keep.sum()),
            }
        )
    exact = [(re.escape(j["name"]), j) for j in joints]
    return {
        "robot": robot.config.name,
        "samples": n,
        "samples_in_contact": int(touched.sum()),
        "chirp": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "plant_perturbations": pert.to_dict(),
        "joints": joints,
        "friction_model": {
            "damping": [[p, max(0.0, j["damping"])] for p, j in exact],
            "coulomb": [[p, max(0.0, j["coulomb"])] for p, j in exact],
            "eps": cfg.eps,
        },
    }
