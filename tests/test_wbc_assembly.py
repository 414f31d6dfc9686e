"""The preallocated WBC assembly (wbc/assembly.py) against the task/constraint objects summed by build_qp.

Real models (Go2, G1), random states near the nominal pose, random references:
* the fast QP (H, g, A, b, C, l, u) equals the reference one to 1e-10 relative to each array's scale,
  for stance masks with point feet, sole feet held as surfaces, single corners, flight, and both
  position tasks (base frame, CoM);
* B robots assembled together in one batch layout equal B single-robot assemblies to 1e-12;
* the vectorised log3 equals Pinocchio's, near 0 and near pi too;
* the solution of the fast QP satisfies the KKT conditions and the physics checks of test_wbc_qp;
* the classical controller's one Pinocchio pass gives the CoM, the MPC state and the frame positions
  of separate ``centerOfMass`` / ``framesForwardKinematics`` passes to 1e-12.
"""

from __future__ import annotations

import zlib

import numpy as np
import pinocchio as pin
import pytest

from mpc import srb_state
from robots import load_robot
from robots.rotations import R_world_base_of
from robots.sim import RobotState
from tests.test_wbc_qp import check_kkt, check_physics, random_state, reference_for
from wbc import ClassicalController
from wbc.assembly import FrameTerms, TaskTargets, assemble, gather_frame_terms, log3_batch
from wbc.whole_body import WBCConfig, WholeBodyController

STANCES = {
    "go2": [[1, 1, 1, 1], [1, 0, 0, 1], [0, 1, 1, 0], [1, 1, 1, 0], [0, 0, 0, 0]],
    # G1: both soles, left sole, right sole, one corner of the left foot + right sole, flight.
    "g1": [[1] * 8, [1] * 4 + [0] * 4, [0] * 4 + [1] * 4, [1, 0, 0, 0] + [1] * 4, [0] * 8],
}


@pytest.fixture(scope="module")
def robots() -> dict:
    return {name: load_robot(name) for name in ("go2", "g1")}


def random_reference(wbc: WholeBodyController, stance: list[int], rng: np.random.Generator):
    """A reference with every field away from its default (tilted base target, moving swing targets)."""
    ref = reference_for(wbc, [bool(s) for s in stance])
    nfeet = len(wbc.swing_frame_ids)
    ref.p_base_world = ref.p_base_world + 0.05 * rng.standard_normal(3)
    ref.v_base_world, ref.a_base_world = rng.standard_normal(3), rng.standard_normal(3)
    ref.R_base_world = pin.exp3(0.3 * rng.standard_normal(3))
    ref.w_base_world, ref.dw_base_world = rng.standard_normal(3), rng.standard_normal(3)
    ref.p_swing_world = ref.p_swing_world + 0.05 * rng.standard_normal((nfeet, 3))
    ref.v_swing_world, ref.a_swing_world = rng.standard_normal((nfeet, 3)), rng.standard_normal((nfeet, 3))
    ref.R_swing_world = np.array([pin.exp3(0.2 * rng.standard_normal(3)) for _ in range(nfeet)])
    ref.q_joints = ref.q_joints + 0.1 * rng.standard_normal(wbc.nj)
    ref.f_world = ref.f_world + rng.standard_normal(ref.f_world.shape)
    return ref


def assert_same_problem(fast, slow, tol: float = 1e-10) -> None:
    for name, a, b in zip("H g A_eq b_eq C l u".split(), fast[:7], slow[:7], strict=True):  # no box bounds
        assert a.shape == b.shape, (name, a.shape, b.shape)
        finite = np.isfinite(b)
        assert np.array_equal(np.isfinite(a), finite), name  # the same infinite bounds
        assert np.array_equal(a[~finite], b[~finite]), name
        scale = max(1.0, float(np.max(np.abs(b[finite]), initial=0.0)))
        assert np.max(np.abs(a[finite] - b[finite]), initial=0.0) <= tol * scale, name


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
@pytest.mark.parametrize("position_task", ["base", "com"])
def test_fast_assembly_equals_build_qp(robots, robot_name: str, position_task: str) -> None:
    robot = robots[robot_name]
    wbc = WholeBodyController(robot, WBCConfig(position_task=position_task, contact_kd=7.0))
    rng = np.random.default_rng(zlib.crc32(f"{robot_name}-{position_task}".encode()))
    for stance in STANCES[robot_name]:
        for _ in range(3):
            q, v = random_state(robot, rng, scale=2.0)
            ref = random_reference(wbc, stance, rng)
            fast = [np.array(a, copy=True) for a in wbc.build(q, v, ref)[0]]
            slow = wbc.build_reference(q, v, ref)[0]
            assert_same_problem(fast, slow)


def test_default_sole_orientation_is_the_base_yaw(robots) -> None:
    """R_swing_world None: the G1's swing sole targets a flat sole under the base heading (both paths)."""
    wbc = WholeBodyController(robots["g1"])
    rng = np.random.default_rng(3)
    q, v = random_state(wbc.robot, rng)
    ref = random_reference(wbc, STANCES["g1"][1], rng)
    ref.R_swing_world = None
    fast = [np.array(a, copy=True) for a in wbc.build(q, v, ref)[0]]
    assert_same_problem(fast, wbc.build_reference(q, v, ref)[0])


def test_base_position_weight_set_later_equals_the_configured_one(robots) -> None:
    """``set_base_position_weight`` (ClassicalConfig.fast_walk) on a WBC with cached layouts gives the QP of
    a WBC configured with that weight, on the fast and the reference path, and back again."""
    robot = robots["g1"]
    wbc, heavy = WholeBodyController(robot), WholeBodyController(robot, WBCConfig(w_base=10.0))
    rng = np.random.default_rng(15)
    for stance in STANCES["g1"][:3]:
        q, v = random_state(robot, rng)
        ref = random_reference(wbc, stance, rng)
        light = [np.array(a, copy=True) for a in wbc.build(q, v, ref)[0]]  # caches this stance's layout
        wbc.set_base_position_weight(10.0)
        fast = [np.array(a, copy=True) for a in wbc.build(q, v, ref)[0]]
        assert_same_problem(fast, [np.array(a, copy=True) for a in heavy.build(q, v, ref)[0]], tol=1e-12)
        assert_same_problem(fast, wbc.build_reference(q, v, ref)[0])
        assert not np.allclose(fast[0], light[0])  # the Hessian changed
        wbc.set_base_position_weight(1.0)
        assert_same_problem([np.array(a, copy=True) for a in wbc.build(q, v, ref)[0]], light, tol=0.0)
    with pytest.raises(ValueError, match="base position weight"):
        wbc.set_base_position_weight(float("nan"))


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_batch_assembly_equals_single_robots(robots, robot_name: str) -> None:
    """B = 5 robots in one batch layout (one contact layout, different states and references) give the
    QPs of 5 single-robot assemblies: the batch axis is only a leading dimension."""
    robot = robots[robot_name]
    wbc = WholeBodyController(robot)
    rng = np.random.default_rng(zlib.crc32(robot_name.encode()))
    B = 5
    stance = STANCES[robot_name][1]
    _, contacts = wbc.layout(np.array(stance, dtype=bool))
    batch = wbc.make_layout(contacts, batch=B)
    terms = FrameTerms(B, wbc.nq, wbc.nv, len(wbc._slot_frame_ids))
    targets = TaskTargets.zeros(B, wbc.targets.p_ref.shape[1], wbc.nj, wbc.nc)
    singles = []
    for i in range(B):
        q, v = random_state(robot, rng, scale=2.0)
        ref = random_reference(wbc, stance, rng)
        singles.append([np.array(a, copy=True) for a in wbc.build(q, v, ref)[0]])
        # The per-robot Pinocchio part, then the robot's row of the batch arrays.
        wbc.update_state(q, v)
        terms.M[i], terms.h[i], terms.q[i], terms.v[i] = wbc.state.M, wbc.state.h, q, v
        gather_frame_terms(robot.model, wbc.state.data, wbc._slot_frame_ids, wbc._com_slot, batch, terms, i)
        wbc.write_targets(ref, contacts, targets, i)
    assemble(batch, terms, targets)  # B * n_angular > 4: the vectorised log3
    for i in range(B):
        assert_same_problem(batch.problem_arrays(i), singles[i], tol=1e-12)


def test_log3_batch_matches_pinocchio() -> None:
    rng = np.random.default_rng(0)
    axes = rng.standard_normal((40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate(
        [[0.0, 1e-9, 1e-5, 1e-4], rng.uniform(0, np.pi, 30), np.pi - np.array([1e-3, 1e-5, 1e-7, 0, 0, 0])]
    )
    R = np.array([pin.exp3(a * w) for a, w in zip(angles, axes, strict=True)]).reshape(2, 20, 3, 3)
    expected = np.array([pin.log3(r) for r in R.reshape(-1, 3, 3)]).reshape(2, 20, 3)
    got = log3_batch(R)
    # Near pi the axis sign is ambiguous: compare the rotations the vectors give.
    np.testing.assert_allclose(got[np.abs(got).sum(-1) < 3.0], expected[np.abs(got).sum(-1) < 3.0], atol=1e-9)
    back = np.array([pin.exp3(w) for w in got.reshape(-1, 3)]).reshape(R.shape)
    np.testing.assert_allclose(back, R, atol=1e-9)


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_fast_solution_satisfies_kkt_and_physics(robots, robot_name: str) -> None:
    robot = robots[robot_name]
    wbc = WholeBodyController(robot)
    rng = np.random.default_rng(zlib.crc32(f"kkt-{robot_name}".encode()))
    for stance in STANCES[robot_name][:3]:
        ref = reference_for(wbc, [bool(s) for s in stance])
        q, v = random_state(robot, rng)
        wbc.update_state(q, v)
        sol = wbc.solve(q, v, ref, state_ready=True)
        check_physics(wbc, q, v, ref, sol)
        check_kkt(sol.problem, sol.qp.x, sol.qp.y, sol.qp.z)
        # The same solution as from the reference QP (solved cold by the same backend) to 1e-6.
        slow = wbc.build_reference(q, v, ref)[0]
        x_slow = wbc._relaxed_solver.solve(slow).x
        np.testing.assert_allclose(sol.qp.x, x_slow, atol=1e-6 * max(1.0, np.abs(x_slow).max()))


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_one_pinocchio_pass_gives_the_separate_passes_results(robots, robot_name: str) -> None:
    """The classical state stage (one computeAllTerms) against centerOfMass + framesForwardKinematics."""
    robot = robots[robot_name]
    ctrl = ClassicalController(robot)
    rng = np.random.default_rng(zlib.crc32(f"pass-{robot_name}".encode()))
    model, data = robot.model, robot.model.createData()
    for _ in range(5):
        q, v = random_state(robot, rng, scale=2.0)
        R = R_world_base_of(q)
        nfeet, nc = len(robot.config.feet), len(robot.contact_frame_ids)
        state = RobotState(
            t=0.0,
            p_base_world=q[:3].copy(),
            quat_base_wxyz=np.array([q[6], q[3], q[4], q[5]]),
            R_world_base=R,
            v_base_world=R @ v[:3],
            w_base_world=R @ v[3:6],
            v_base_body=v[:3].copy(),
            w_base_body=v[3:6].copy(),
            gravity_body=R.T @ np.array([0.0, 0.0, -1.0]),
            q_joints=q[7:].copy(),
            qd_joints=v[6:].copy(),
            foot_contact=np.ones(nfeet, dtype=bool),
            point_contact=np.ones(nc, dtype=bool),
            f_contact_world=np.zeros((nc, 3)),
        )
        ctrl.reset(state)
        _, q_used, v_used, x0, p_contact, p_swing = ctrl._stage_state(state)
        np.testing.assert_allclose(q_used, q, atol=1e-15)
        np.testing.assert_allclose(x0, srb_state(model, data, q_used, v_used), rtol=0, atol=1e-12)
        pin.framesForwardKinematics(model, data, q_used)
        np.testing.assert_allclose(p_contact, [data.oMf[f].translation for f in robot.contact_frame_ids], atol=1e-12)
        np.testing.assert_allclose(p_swing, [data.oMf[f].translation for f in ctrl.wbc.swing_frame_ids], atol=1e-12)
