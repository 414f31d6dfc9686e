"""Robot profiles: the robot-specific data found by name (robots/profiles.py), read by each layer."""

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import torch

from hwbc.scenarios import RobotScaling, robot_scaling
from rl_residual import EnvCfg, ResidualVecEnv, TrainCfg
from rl_residual.core import fast_training_rates, rl_classical_factory
from robots import get_profile, load_robot, register_profile
from robots.dataclass_io import from_dict
from robots.profiles import RobotProfile, unregister_profile
from robots.sim import Perturbations, Simulator, constant_command
from wbc import ClassicalConfig, ClassicalController, default_classical_config

ROOT = Path(__file__).resolve().parent.parent
# default_classical_config, the RL training base's config, EnvCfg.for_robot and TrainCfg.for_robot of
# go2 and g1, dumped (dataclasses.asdict + json) by main's code at 08f73cf, before the profiles existed.
MAIN_DEFAULTS = json.loads((ROOT / "tests/data/robot_defaults_main.json").read_text())

HEAVY = "go2_heavy_base_test"


@pytest.mark.parametrize("name", ["go2", "g1"])
def test_profile_defaults_are_bit_identical_to_mains_hand_written_ones(name):
    """The README's measured tables stay valid: every default built from a profile equals, field by
    field and float by float, the config main's robot-name branches built."""
    robot = load_robot(name)
    ref = MAIN_DEFAULTS[name]
    # Changed on purpose since that dump (issue 18): the MPC's ProxQP outer-iteration limit, 1000 -> 100 (no
    # MPC solve in nominal runs or benchmarks/qp_failures.py needs more than 53 iterations in all). The
    # new fields (iteration limits, relaxed WBC fallback) are absent from the dump and take their defaults.
    # The G1's is 20 (its profile: a failing 240-variable MPC solve then stops at ~50 ms of CPU; successful
    # G1 solves need at most 9 outer iterations, so its runs are unchanged).
    max_iter = 20 if name == "g1" else 100
    # Also on purpose (issue 13): the joint-friction observer is on; its gate stays shut on the
    # frictionless plant, where the commands are then bit for bit those without it
    # (tests/test_friction_compensation.py; README's acceptance runs re-run: identical metrics).
    for key in ("classical", "rl_base"):
        ref = {
            **ref,
            key: {**ref[key], "mpc": {**ref[key]["mpc"], "max_iter": max_iter}, "friction_observer": {"enabled": True}},
        }
        # Changed on purpose (issue 21): the WBC's friction pyramid assumes the MPC's mu (the profile's
        # contact_mu, 0.4), not WBCConfig's default 0.5.
        ref[key] = {**ref[key], "wbc": {**ref[key]["wbc"], "mu": ref[key]["mpc"]["mu"]}}
        if name == "go2":
            # Also on purpose (issue 16): the trot's period and duty by commanded speed, the plain 0.5 s trot
            # up to 1 m/s, so the acceptance runs (|v| <= 0.5 m/s) are unchanged bit for bit; a flying trot
            # (duty 0.38) from 2 m/s.
            ref[key] = {
                **ref[key],
                "gait_period_scale_by_speed": ((1.0, 1.0), (1.5, 0.8)),
                "gait_duty_by_speed": ((1.5, 0.5), (2.0, 0.38)),
            }
        # Changed on purpose (issue 18): the G1's failed WBC QPs get the two-stage fallback (its profile).
        if name == "g1":
            ref[key]["wbc"] = {**ref[key]["wbc"], "lexicographic_fallback": True}
            # Also on purpose (issue 15): the G1's side-step and turn settings, used only while a lateral
            # velocity / a yaw rate is commanded; without one the walk is unchanged bit for bit
            # (tests/test_g1_walk.py), and so are the acceptance runs and scenarios without one.
            ref[key] = {
                **ref[key],
                "side_step": {
                    "enabled": True,
                    "min_lateral_speed": 0.05,
                    "max_position_error": 0.015,  # 0.02 until session 9 (vy RMSE on the estimated state)
                    "dcm_switch_fraction": 0.3,
                },
                "turn": {"enabled": True, "min_yaw_rate": 0.05, "extra_kp_yaw": 400.0, "extra_kd_yaw": 25.0},
                # Also on purpose (issue 15): the G1's fast walk, its period and duty by commanded speed (the
                # walk's own up to 0.5 m/s) and its fast_walk settings from 0.55 m/s; up to 0.5 m/s the walk
                # is unchanged bit for bit (tests/test_g1_walk.py), and so are the acceptance runs and
                # scenarios (all at |v| <= 0.5 m/s).
                "gait_period_scale_by_speed": ((0.5, 1.0), (0.8, 0.9)),
                "gait_duty_by_speed": ((0.5, 0.6), (0.8, 0.55)),
                "fast_walk": {"enabled": True, "min_forward_speed": 0.55, "w_base": 10.0, "dcm_switch_fraction": 0.3},
                # Also on purpose (issue 15, session 11): the G1's push recovery, switched on by a DCM error
                # |v_com - v_cmd| / w >= 0.13 m only; below it the walk is unchanged bit for bit
                # (tests/test_push_recovery.py), and so is every acceptance run without a push.
                "push_recovery": {
                    "enabled": True,
                    "min_dcm_error": 0.13,
                    "hold_s": 1.5,
                    "w_base": 10.0,
                    "max_clock_rate": 3.0,
                    "double_support_clock_rate": 3.0,
                },
            }
            # Also on purpose (issue 15, session 12): the G1's diamond friction pyramids and its start-up
            # weight shift; they change every G1 walk (README's G1 rows re-measured:
            # docs/results/g1_walk_acceptance_start_shift_session12.json). The residual bases keep the box
            # and no shift (rl_residual.core.residual_base_config: the shipped residuals' base, bit for bit).
            shift = {"enabled": key == "classical", "duration_s": 0.7, "shift_fraction": 0.3, "release_s": 0.35}
            pyramid = "diamond" if key == "classical" else "box"
            ref[key] = {
                **ref[key],
                "start_shift": shift,
                "mpc": {**ref[key]["mpc"], "pyramid": pyramid},
                "wbc": {**ref[key]["wbc"], "pyramid": pyramid},
            }
            # Also on purpose (issue 15, session 13): the G1's friction 0.4 -> 0.3 after a standing sole slips;
            # a walk in which none does is unchanged bit for bit (tests/test_slip_friction.py). Off under the
            # residual bases (residual_base_config), as the shift.
            ref[key]["slip_friction"] = {
                "enabled": key == "classical",
                "mu": 0.3,
                "min_yaw_rate": 1.0,
                "min_samples": 3,
                "min_stance_s": 0.1,
                "hold_s": 5.0,
            }
    where = "tests/data/robot_defaults_main.json"
    assert default_classical_config(robot) == from_dict(ClassicalConfig, ref["classical"], where=where)
    assert rl_classical_factory(robot).config == from_dict(ClassicalConfig, ref["rl_base"], where=where)
    assert EnvCfg.for_robot(name) == from_dict(EnvCfg, ref["env"], where=where)
    assert TrainCfg.for_robot(name) == from_dict(TrainCfg, ref["train"], where=where)


def test_model_dependent_profile_values_follow_the_model():
    g1 = load_robot("g1")
    cfg = default_classical_config(g1)
    assert cfg.base_height == float(g1.q_nominal[2]) - 0.064
    assert cfg.mpc.f_max == g1.mass * 9.81  # f_max_per_weight 1.0
    weights = dict(zip(g1.joint_names, cfg.wbc.posture_joint_weights, strict=True))
    assert weights["left_knee_joint"] == 1.0 and weights["right_ankle_roll_joint"] == 1.0
    assert weights["waist_yaw_joint"] == 100.0 and weights["left_elbow_joint"] == 100.0
    assert cfg.wbc.dt == cfg.control_dt
    assert robot_scaling("g1") == RobotScaling(0.8, 0.8) and robot_scaling("go2") == RobotScaling()
    assert fast_training_rates("go2") == (0.01, 3) and fast_training_rates("g1") is None


@pytest.fixture(scope="module")
def heavy_go2():
    """A third robot registered at runtime: the Go2 with a 10 % heavier base (mass and inertia)."""
    profile = RobotProfile(HEAVY, based_on="go2", robot_overrides={"link_mass_scale": (("base", 1.1),)})
    register_profile(profile)
    try:
        yield load_robot(HEAVY)
    finally:
        unregister_profile(HEAVY)


def test_a_profile_based_on_another_needs_no_code(heavy_go2):
    go2 = load_robot("go2")
    root = ET.fromstring(go2.config.urdf_path.read_text())
    m_base_urdf = float(root.find("link[@name='base']/inertial/mass").get("value"))
    # Pinocchio lumps the fixed links (IMU, head, ...) into the root body: 10 % of the base link is added.
    base = go2.model.inertias[go2.model.getJointId("root_joint")]
    heavy_base = heavy_go2.model.inertias[heavy_go2.model.getJointId("root_joint")]
    assert heavy_base.mass - base.mass == pytest.approx(0.1 * m_base_urdf, rel=1e-9)
    assert heavy_go2.mass - go2.mass == pytest.approx(0.1 * m_base_urdf, rel=1e-9)
    assert not np.allclose(heavy_base.inertia, base.inertia, rtol=1e-3)
    # MuJoCo is built from the same scaled URDF: its total mass and mass matrix equal Pinocchio's.
    m = heavy_go2.mj_model
    assert np.sum(m.body_mass) == pytest.approx(heavy_go2.mass, rel=1e-9)
    rng = np.random.default_rng(7)
    q = heavy_go2.q_nominal.copy()
    q[7:] = rng.uniform(heavy_go2.limits.q_min, heavy_go2.limits.q_max)
    d = heavy_go2.make_mj_data(q)
    M_mj = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M_mj)
    M_pin = pin.crba(heavy_go2.model, heavy_go2.model.createData(), q)
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    T = heavy_go2.velocity_map_mj_to_pin(q)  # v_pin = T qvel
    np.testing.assert_allclose(M_mj, T.T @ M_pin @ T, atol=1e-8, rtol=1e-7)
    # Every layer finds it by name; the controller's model-dependent values scale with the new mass.
    cfg = default_classical_config(heavy_go2)
    assert cfg == default_classical_config(go2, mpc=cfg.mpc)  # only the MPC's f_max (= m g) differs
    assert cfg.mpc.f_max == pytest.approx(heavy_go2.mass * 9.81) and cfg.mpc.f_max > go2.mass * 9.81
    assert EnvCfg.for_robot(HEAVY) == EnvCfg.for_robot("go2") and TrainCfg.for_robot(HEAVY) == TrainCfg.for_robot("go2")
    assert fast_training_rates(HEAVY) == fast_training_rates("go2")
    assert get_profile(HEAVY).robot.fall_height == get_profile("go2").robot.fall_height


def test_the_variant_trots_and_its_rl_env_steps(heavy_go2):
    sim = Simulator(heavy_go2, ClassicalController(heavy_go2), Perturbations(), constant_command(0.4), seed=0)
    log = sim.run(1.5).trim()
    assert not sim.fell
    assert log.p_base_world[-1, 0] - log.p_base_world[0, 0] > 0.25  # ~0.4 m/s after the start-up
    assert np.isfinite(log.tau).all()
    cfg = EnvCfg.for_robot(HEAVY)
    env = ResidualVecEnv(HEAVY, 2, "hybrid", cfg, num_workers=0, seed=3)  # the profile's 100 Hz training base
    obs = env.reset()
    for _ in range(5):
        obs, rew, dones, _ = env.step(torch.zeros(2, env.num_actions))
        assert torch.isfinite(rew).all() and torch.isfinite(obs["policy"]).all()
    assert not dones.any()
    env.close()


def test_profile_errors_name_the_key():
    with pytest.raises(ValueError, match="give exactly one of robot= and based_on="):
        RobotProfile("x")
    with pytest.raises(ValueError, match=r"unknown robot profile 'nope'; available profiles: .*go2"):
        register_profile(RobotProfile("bad_parent_test", based_on="nope"))
    with pytest.raises(ValueError, match="already registered"):
        register_profile(RobotProfile("go2", based_on="g1"))
    name = "go2_typo_test"
    register_profile(RobotProfile(name, based_on="go2", classical={"mpc": {"horizn": 12}}))
    try:
        with pytest.raises(
            ValueError, match=r"profile 'go2_typo_test' classical.mpc: .*unknown MPCConfig keys \['horizn'\]"
        ):
            default_classical_config(load_robot(name))
    finally:
        unregister_profile(name)


# Robot-name branches: a comparison of something with a robot's name literal, or a membership test.
_NAMES = r"""["'](?:g1|go2)["']"""
_BRANCH = re.compile(rf"(?:==|!=)\s*{_NAMES}|{_NAMES}\s*(?:==|!=)|\bin\s*[(\[{{]\s*{_NAMES}|startswith\(\s*{_NAMES}")


def test_no_robot_name_branches_in_shared_code():
    hits = []
    for pkg in ("robots", "mpc", "wbc", "rl_residual", "hwbc"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if path == ROOT / "robots/profiles.py":  # the profile data
                continue
            for i, line in enumerate(path.read_text().splitlines(), 1):
                if _BRANCH.search(line):
                    hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not hits, "robot-name branches (put the difference in robots/profiles.py):\n" + "\n".join(hits)
    assert _BRANCH.search('if robot.config.name == "g1":') and _BRANCH.search("name in ('go2', 'g1')")
