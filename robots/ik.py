"""Differential IK on the MuJoCo model (mink): stance poses from a base height and foot placement.

Used to check the nominal standing pose and to build keyframes: the solver is independent of the
Pinocchio kinematics used by the controllers, so agreement is a real check.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from robots.model import Robot

__all__ = ["StanceIKResult", "solve_stance_ik"]


@dataclass(frozen=True)
class StanceIKResult:
    """Result of :func:`solve_stance_ik`.

    Attributes:
        q: (nq,) Pinocchio configuration. converged: errors below tolerance.
        foot_error: largest foot position error [m]. base_error: base position error [m].
        iterations: IK steps taken.
    """

    q: np.ndarray
    converged: bool
    foot_error: float
    base_error: float
    iterations: int


def solve_stance_ik(
    robot: Robot,
    base_height: float,
    p_feet_world: np.ndarray | None = None,
    q_init: np.ndarray | None = None,
    tol: float = 1e-5,
    max_iters: int = 400,
    solver: str = "daqp",
) -> StanceIKResult:
    """Joint angles that put the base at ``base_height`` (level, at the origin) and the feet at ``p_feet_world``.

    Feet are the robot's foot bodies (``config.foot_links``); their orientation is held level (flat
    soles for the humanoid). A posture task toward the nominal angles picks one solution of the
    redundant humanoid chain.

    Args:
        robot: the robot. base_height: target base height [m].
        p_feet_world: (n_feet, 3) foot-body origins [m]; default: those of the nominal pose.
        q_init: (nq,) Pinocchio start configuration; default: the nominal pose.
    """
    model = robot.mj_model
    qpos0, _ = robot.pin_to_mj(robot.q_nominal if q_init is None else q_init)
    configuration = mink.Configuration(model, q=qpos0)
    data_nominal = robot.make_mj_data()
    foot_bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in robot.config.foot_links]
    if p_feet_world is None:
        p_feet_world = np.array([data_nominal.xpos[b] for b in foot_bodies])
    p_feet_world = np.asarray(p_feet_world, dtype=float)
    if p_feet_world.shape != (len(foot_bodies), 3):
        raise ValueError(f"p_feet_world must have shape ({len(foot_bodies)}, 3), got {p_feet_world.shape}")

    base_task = mink.FrameTask(robot.config.base_link, "body", position_cost=10.0, orientation_cost=10.0)
    base_task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.identity(), np.array([0.0, 0.0, base_height])))
    # Ball feet (Go2) have no orientation to hold: a 3-DoF leg only places the point.
    foot_orientation_cost = 0.0 if robot.config.foot_geom == "sphere" else 1.0
    foot_tasks = []
    for name, b, p in zip(robot.config.foot_links, foot_bodies, p_feet_world, strict=True):
        task = mink.FrameTask(name, "body", position_cost=10.0, orientation_cost=foot_orientation_cost)
        R0 = data_nominal.xmat[b].reshape(3, 3)
        task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R0), p))
        foot_tasks.append(task)
    posture = mink.PostureTask(model, cost=1e-3)
    posture.set_target(qpos0)
    limits = [mink.ConfigurationLimit(model)]
    tasks = [base_task, *foot_tasks, posture]

    dt = 0.05
    foot_err = base_err = np.inf
    iterations = 0
    while iterations < max_iters:
        iterations += 1
        vel = mink.solve_ik(configuration, tasks, dt, solver=solver, damping=1e-6, limits=limits)
        configuration.integrate_inplace(vel, dt)
        d = configuration.data
        foot_err = float(max(np.linalg.norm(d.xpos[b] - p) for b, p in zip(foot_bodies, p_feet_world, strict=True)))
        base_err = float(np.linalg.norm(d.xpos[robot.mj_base_body] - np.array([0.0, 0.0, base_height])))
        if foot_err < tol and base_err < tol:
            break
    q, _ = robot.mj_to_pin(configuration.q, np.zeros(model.nv))
    return StanceIKResult(q, bool(foot_err < tol and base_err < tol), foot_err, base_err, iterations)
