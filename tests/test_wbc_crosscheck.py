"""Cross-check of the WBC against placo's DynamicsSolver (an independent C++ torque-QP WBC), standing.

Both solvers get the same problem: the robot at its nominal pose at rest, feet held (hard), base
pose task (weight 1), posture task (weight 1e-3), friction mu = 0.5, torque limits on, and the same
tiny force regularisation ``||f||^2`` (our ``w_force_reg`` with no force reference; placo's contact
``weight_forces = weight_tangentials (= weight_moments)``; placo's torque cost set to 0). At rest on
target both then keep a ~ 0 and pick the min-norm forces that balance gravity, so contact forces and
joint torques must agree.

* Go2: four unilateral point contacts at the foot frames (our contact points are the foot frames).
  Forces agree to 1e-3 N, torques to 1e-2 N m.
* G1: our four sole-corner point forces per foot (held as one 6D foot) against placo's planar
  contact (a wrench at a sole frame added at the corners' centre, (0.035, 0, -0.035) in the ankle
  roll link, 0.17 x 0.05 m). Compared per foot: total force and moment about that sole point
  (0.5 N, 0.05 N m), and joint torques (0.05 N m). The two parametrise the same wrench space
  differently (corner forces vs wrench), and placo's weak regularisation lets it accelerate by
  ~1e-3 rad/s^2 where we do not, hence the looser tolerances.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from benchmarks.crosscheck.placo_wbc import G1_SOLE_IN_ANKLE, placo_standing
from robots import load_robot
from wbc.whole_body import WBCConfig, WBCReference, WholeBodyController

placo = pytest.importorskip("placo")

REG = 1e-8
MU = 0.5


def our_solution(robot):
    wbc = WholeBodyController(robot, WBCConfig(w_force=0.0, w_force_reg=REG, mu=MU))
    sol = wbc.solve(robot.q_nominal, np.zeros(robot.nv), WBCReference.standing(robot))
    assert sol.success, sol.status
    return sol


def test_go2_standing_matches_placo(tmp_path: Path) -> None:
    robot = load_robot("go2")
    problem = placo_standing(robot, tmp_path, mu=MU, reg=REG)
    solver, contacts = problem.solver, problem.contacts
    res = solver.solve(False)
    assert res.success
    f_placo = np.array([c.wrench for c in contacts])
    sol = our_solution(robot)
    # Our contact points are the foot frames (zero offset), in the same order.
    np.testing.assert_allclose(sol.f_world, f_placo, atol=1e-3)
    np.testing.assert_allclose(sol.tau, res.tau[6:], atol=1e-2)


def test_g1_standing_matches_placo(tmp_path: Path) -> None:
    robot = load_robot("g1")
    sides = ("left", "right")
    problem = placo_standing(robot, tmp_path, mu=MU, reg=REG)
    solver, contacts = problem.solver, problem.contacts
    res = solver.solve(False)
    assert res.success
    sol = our_solution(robot)

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_nominal)
    for foot, (s, link) in enumerate(zip(sides, robot.config.foot_links, strict=True)):
        oMsole = data.oMf[robot.model.getFrameId(link)] * pin.SE3(np.eye(3), np.array(G1_SOLE_IN_ANKLE))
        # The soles are flat at the nominal pose, so placo's sole-frame wrench is also a world wrench.
        assert np.allclose(oMsole.rotation, np.eye(3), atol=1e-6)
        idx = np.flatnonzero(robot.contact_foot_index == foot)
        force = sol.f_world[idx].sum(axis=0)
        moment = sum(
            np.cross(data.oMf[robot.contact_frame_ids[i]].translation - oMsole.translation, sol.f_world[i]) for i in idx
        )
        wrench_placo = np.asarray(contacts[foot].wrench)
        np.testing.assert_allclose(force, wrench_placo[:3], atol=0.5, err_msg=s)
        np.testing.assert_allclose(moment, wrench_placo[3:], atol=0.05, err_msg=s)
    np.testing.assert_allclose(sol.tau, res.tau[6:], atol=0.05)
