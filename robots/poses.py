"""Named joint poses of a robot (its profile's ``modes.poses``) placed on the floor."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from robots.model import Robot

__all__ = ["configuration_on_floor", "lowest_collision_point"]


def lowest_collision_point(robot: Robot, q: np.ndarray) -> float:
    """Height [m] of the lowest point of the robot's collision geometry at configuration ``q`` (nq,):
    mesh vertices, sphere bottoms and the bounding boxes of other primitives, world frame."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:], _ = robot.pin_to_mj(q)
    mujoco.mj_kinematics(m, d)
    z_min = np.inf
    for g in range(m.ngeom):
        if not (m.geom_contype[g] or m.geom_conaffinity[g]) or m.geom_bodyid[g] == 0:
            continue
        R = d.geom_xmat[g].reshape(3, 3)
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            i = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[i] : m.mesh_vertadr[i] + m.mesh_vertnum[i]]
            z = float((v @ R[2]).min() + d.geom_xpos[g, 2])
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            z = float(d.geom_xpos[g, 2] - m.geom_size[g, 0])
        else:  # the geom's local bounding box (centre, half sizes), its lowest corner
            c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            z = float(d.geom_xpos[g, 2] + R[2] @ c - np.abs(R[2]) @ h)
        z_min = min(z_min, z)
    return z_min


def configuration_on_floor(robot: Robot, q_joints: np.ndarray, clearance_m: float = 0.001) -> np.ndarray:
    """(nq,) Pinocchio configuration: base upright at the origin, joints ``q_joints`` (nj,), lowered until
    its lowest collision point is ``clearance_m`` above the floor (a lying pose rests on its body)."""
    q = pin.neutral(robot.model)
    q[7:] = q_joints
    q[2] = 0.0
    q[2] = clearance_m - lowest_collision_point(robot, q)
    return q
