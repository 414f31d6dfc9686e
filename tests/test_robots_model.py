"""Pinocchio and MuJoCo, built from the same URDF, describe the same robot."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from robots import available_robots, get_config, load_robot
from robots.model import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz


def random_configuration(robot, rng):
    q = pin.neutral(robot.model)
    q[:3] = rng.uniform(-1.0, 1.0, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    lo, hi = robot.limits.q_min, robot.limits.q_max
    q[7:] = rng.uniform(lo, hi)
    return q


def mj_state(robot, q, v=None):
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:], d.qvel[:] = robot.pin_to_mj(q, v)
    mujoco.mj_forward(robot.mj_model, d)
    return d


def test_unknown_robot_lists_available():
    with pytest.raises(ValueError, match="available robots: g1, go2"):
        load_robot("spot")
    assert available_robots() == ["g1", "go2"]


@pytest.mark.parametrize("dt", [0.0, -0.001])
def test_non_positive_dt_is_rejected(dt):
    with pytest.raises(ValueError, match="dt must be positive"):
        load_robot("go2", dt=dt)


def test_joint_maps_are_built_from_names(robot):
    m = robot.mj_model
    for i, name in enumerate(robot.joint_names):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert robot.mj_qpos_idx[i] == m.jnt_qposadr[jid]
        assert m.actuator_trnid[robot.mj_ctrl_idx[i], 0] == jid
    assert sorted(robot.mj_qpos_idx) == list(range(7, m.nq))


def test_state_conversion_round_trip(robot, rng):
    for _ in range(5):
        q = random_configuration(robot, rng)
        v = rng.normal(size=robot.nv)
        qpos, qvel = robot.pin_to_mj(q, v)
        q2, v2 = robot.mj_to_pin(qpos, qvel)
        np.testing.assert_allclose(q2, q, atol=1e-12)
        np.testing.assert_allclose(v2, v, atol=1e-12)
    quat = rng.normal(size=4)
    np.testing.assert_allclose(quat_wxyz_to_xyzw(quat_xyzw_to_wxyz(quat)), quat)


def test_kinematics_agree(robot, rng):
    """Contact frames (< 1e-6 m) and whole-body CoM agree at random configurations."""
    for _ in range(10):
        q = random_configuration(robot, rng)
        d = mj_state(robot, q)
        p_pin = robot.contact_positions(q)
        p_mj = d.site_xpos[robot.mj_contact_site]
        np.testing.assert_allclose(p_mj, p_pin, atol=1e-6)
        com_pin = pin.centerOfMass(robot.model, robot.data, q)
        np.testing.assert_allclose(d.subtree_com[0], com_pin, atol=1e-6)


def test_total_mass_agrees(robot):
    assert np.sum(robot.mj_model.body_mass) == pytest.approx(robot.mass, rel=1e-9)


def test_mass_matrix_and_gravity_agree(robot, rng):
    """M and gravity agree once MuJoCo's free-joint velocity (world linear, body angular) is mapped.

    ``v_pin = T qvel`` gives ``M_mj = T^T M_pin T`` and ``g_mj = T^T g_pin``. Rotor armature is in
    both models (Pinocchio's ``model.armature`` enters crba), so nothing else differs.
    """
    m = robot.mj_model
    for _ in range(5):
        q = random_configuration(robot, rng)
        d = mj_state(robot, q)
        M_mj = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M_mj)
        M_pin = pin.crba(robot.model, robot.data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        T = robot.velocity_map_mj_to_pin(q)
        np.testing.assert_allclose(M_mj, T.T @ M_pin @ T, atol=1e-8, rtol=1e-7)
        g_pin = pin.computeGeneralizedGravity(robot.model, robot.data, q)
        np.testing.assert_allclose(d.qfrc_bias, T.T @ g_pin, atol=1e-7, rtol=1e-7)


def test_limits_from_urdf(robot):
    lim = robot.limits
    assert np.all(lim.q_min < lim.q_max)
    assert np.all(lim.tau_max > 0) and np.all(lim.qd_max > 0)
    ctrl = robot.mj_model.actuator_ctrlrange[robot.mj_ctrl_idx]
    np.testing.assert_allclose(ctrl[:, 1], lim.tau_max)
    if robot.config.name == "go2":
        assert lim.tau_max.max() == pytest.approx(45.43)


def test_nominal_pose_touches_floor(robot):
    """Nominal pose: joints in limits, every contact on the floor, feet flat (G1), feet under hips (Go2)."""
    q = robot.q_nominal
    assert np.all(q[7:] >= robot.limits.q_min) and np.all(q[7:] <= robot.limits.q_max)
    p = robot.contact_positions(q)
    expected_z = robot.config.foot_radius if robot.config.foot_geom == "sphere" else 0.0
    np.testing.assert_allclose(p[:, 2], expected_z, atol=2e-3)
    d = mj_state(robot, q)
    mujoco.mj_forward(robot.mj_model, d)
    feet = set(robot.mj_contact_geom.tolist())
    touching = {int(c.geom1) for c in d.contact[: d.ncon]} | {int(c.geom2) for c in d.contact[: d.ncon]}
    assert feet <= touching | set()  # every foot geom is in contact with the floor at the nominal pose
    if robot.config.name == "go2":
        pin.framesForwardKinematics(robot.model, robot.data, q)
        hips = np.array([robot.data.oMf[f].translation for f in robot.hip_frame_ids])
        np.testing.assert_allclose(p[:, :2], hips[:, :2], atol=0.03)


def test_go2_nominal_matches_srdf(go2):
    import re

    srdf = (go2.config.urdf_path.parent.parent / "srdf" / "go2.srdf").read_text()
    state = re.search(r'<group_state name="standing".*?</group_state>', srdf, re.S).group(0)
    values = dict(re.findall(r'<joint name="(\w+)" value="([^"]+)"', state))
    assert float(values["root_joint"].split()[2]) == pytest.approx(go2.q_nominal[2], abs=2e-3)
    for i, name in enumerate(go2.joint_names):
        assert go2.q_nominal[7 + i] == pytest.approx(float(values[name]))


def test_config_validation():
    cfg = get_config("go2")
    assert cfg.gain_for(cfg.kp, "FL_calf_joint") > 0
    with pytest.raises(ValueError, match="available robots"):
        get_config("a1")


def test_nominal_pose_is_reproduced_by_mink_ik(robot):
    """mink (on the MuJoCo model) and the Pinocchio nominal pose agree: IK for the nominal base height
    and foot placement, started away from it, lands on contacts at the same places."""
    q_start = robot.q_nominal.copy()
    q_start[7:] += 0.05
    from robots.ik import solve_stance_ik

    result = solve_stance_ik(robot, float(robot.q_nominal[2]), q_init=q_start)
    assert result.converged, (result.foot_error, result.base_error)
    np.testing.assert_allclose(robot.contact_positions(result.q), robot.contact_positions(robot.q_nominal), atol=1e-4)


def test_mink_ik_lowers_the_base(robot):
    """A crouched keyframe: base 3 cm lower, same footholds; the legs fold, the feet stay put."""
    from robots.ik import solve_stance_ik

    h = float(robot.q_nominal[2]) - 0.03
    result = solve_stance_ik(robot, h)
    assert result.converged
    assert result.q[2] == pytest.approx(h, abs=1e-4)
    p = robot.contact_positions(result.q)
    np.testing.assert_allclose(p, robot.contact_positions(robot.q_nominal), atol=1e-3)
