"""placo's DynamicsSolver (an independent C++ torque-QP WBC) set up on our robots, for cross-checks
and as a timing anchor.

Same standing problem as :meth:`wbc.WBCReference.standing`: nominal pose at rest, contacts held
(hard), base pose task (weight 1), posture task (weight 1e-3), friction pyramid, torque limits on.
Go2 uses unilateral point contacts at the foot frames; G1 a planar contact per sole, at a sole frame
added at the centre of the four corners ((0.035, 0, -0.035) in the ankle-roll link, 0.17 x 0.05 m).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots import Robot
from robots.config import erd_share_dir

__all__ = ["G1_SOLE_IN_ANKLE", "PlacoStanding", "placo_robot", "placo_standing", "placo_standing_solver"]

G1_SOLE_IN_ANKLE = (0.035, 0.0, -0.035)
_SIDES = ("left", "right")


def placo_robot(robot: Robot, urdf_dir: Path, extra_links: str = ""):
    """placo RobotWrapper on the same URDF (package paths resolved), at the nominal pose, at rest."""
    import placo

    text = robot.config.urdf_path.read_text().replace("package://example-robot-data/", f"{erd_share_dir()}/")
    path = Path(urdf_dir) / f"{robot.config.name}.urdf"
    path.write_text(text.replace("</robot>", extra_links + "</robot>"))
    wrapper = placo.RobotWrapper(str(path), placo.Flags.ignore_collisions)
    if list(wrapper.joint_names()) != list(robot.joint_names):
        raise RuntimeError("placo and Pinocchio disagree on the joint order")
    wrapper.state.q = robot.q_nominal.copy()
    wrapper.state.qd = np.zeros(robot.nv)
    wrapper.update_kinematics()
    return wrapper


def _solver(robot: Robot, wrapper, dt: float):
    import placo

    solver = placo.DynamicsSolver(wrapper)
    solver.dt = dt
    solver.mask_fbase(False)
    solver.enable_torque_limits(True)
    solver.torque_cost = 0.0
    base = robot.config.base_link
    solver.add_frame_task(base, wrapper.get_T_world_frame(base)).configure("base", "soft", 1.0)
    joints = solver.add_joints_task()
    joints.set_joints({n: float(x) for n, x in zip(robot.joint_names, robot.q_nominal[7:], strict=True)})
    joints.configure("posture", "soft", 1e-3)
    return solver


@dataclass
class PlacoStanding:
    """A placo standing problem: ``wrapper`` (RobotWrapper), ``solver`` (DynamicsSolver), ``contacts``
    (point contacts per foot for Go2, planar contacts per sole for G1) and ``sole_frames`` (G1)."""

    wrapper: object
    solver: object
    contacts: list
    point_contacts: bool


def placo_standing(
    robot: Robot, urdf_dir: Path, mu: float = 0.5, reg: float = 1e-8, dt: float = 0.002
) -> PlacoStanding:
    """Build placo's standing problem for ``robot`` (the URDF copy is written into ``urdf_dir``)."""
    point = robot.config.foot_geom == "sphere"
    extra = ""
    if not point:
        x, y, z = G1_SOLE_IN_ANKLE
        extra = "".join(
            f'<link name="{s}_sole_centre"/><joint name="{s}_sole_centre_fixed" type="fixed">'
            f'<parent link="{link}"/><child link="{s}_sole_centre"/><origin xyz="{x} {y} {z}" rpy="0 0 0"/></joint>'
            for s, link in zip(_SIDES, robot.config.foot_links, strict=True)
        )
    wrapper = placo_robot(robot, urdf_dir, extra)
    solver = _solver(robot, wrapper, dt)
    contacts = []
    if point:
        for foot in robot.config.foot_links:
            task = solver.add_position_task(foot, wrapper.get_T_world_frame(foot)[:3, 3])
            task.configure(f"{foot}_contact", "hard", 1.0)
            c = solver.add_unilateral_point_contact(task)
            c.mu, c.weight_forces, c.weight_tangentials = mu, reg, reg
            contacts.append(c)
    else:
        for s in _SIDES:
            frame = f"{s}_sole_centre"
            task = solver.add_frame_task(frame, wrapper.get_T_world_frame(frame))
            task.configure(f"{s}_contact", "hard", 1.0)
            c = solver.add_planar_contact(task)
            c.mu, c.length, c.width = mu, 0.17, 0.05
            c.weight_forces, c.weight_tangentials, c.weight_moments = reg, reg, reg
            contacts.append(c)
    return PlacoStanding(wrapper, solver, contacts, point)


def placo_standing_solver(robot: Robot) -> Callable[[], None]:
    """A function doing one placo control step on the standing problem (``update_kinematics`` +
    ``solve(True)``: build, QP and integration), for timing beside our WBC."""
    tmp = tempfile.TemporaryDirectory(prefix="hwbc_placo_")
    problem = placo_standing(robot, Path(tmp.name))

    def step() -> None:
        problem.wrapper.update_kinematics()
        problem.solver.solve(True)

    step._keepalive = (tmp, problem)  # the URDF folder and the solver live as long as the step function
    return step
