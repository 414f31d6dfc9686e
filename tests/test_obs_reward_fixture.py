"""Observation vectors and rewards are bit-identical to the recorded ones (``tests/data/obs_reward_fixture.npz``).

The fixture was recorded from the code before the observation and reward terms moved into one registry
(``python tests/test_obs_reward_fixture.py`` writes it): the shipped policies (``hwbc/policies/go2_hybrid``,
``hwbc/policies/g1_hybrid``) consume these observations, so a refactor of the terms must not move a bit of
them, nor of the rewards PPO trained on. The cases run the shipped environment configs with their
randomisation (observation noise, friction, payload, gains), a pure-RL env with frequent pushes and
every reward term weighted, and the external-policy adapter's observation on an arbitrary G1 state.
"""

from __future__ import annotations

import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hwbc.policies import POLICIES_DIR
from rl_residual import DomainRandCfg, EnvCfg, ResidualEnvCore, RewardCfg
from rl_residual.core import CLASSICAL_BASES
from robots import load_robot

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "obs_reward_fixture.npz"
STEPS = 4

#: Every reward term with a non-zero weight (each one's value reaches the reward).
ALL_WEIGHTS = (
    ("track_lin_vel", 1.0),
    ("track_ang_vel", 0.5),
    ("lin_vel_error", -1.0),
    ("yaw_rate_error", -0.7),
    ("lin_vel_oscillation", -2.0),
    ("yaw_rate_oscillation", -0.3),
    ("lin_vel_z", -2.0),
    ("ang_vel_xy", -0.05),
    ("orientation", -1.0),
    ("base_height", -10.0),
    ("torques", -2e-4),
    ("action_rate", -0.01),
    ("residual", -0.1),
    ("foot_slip", -0.25),
    ("termination", -200.0),
)


def _shipped(robot: str) -> tuple[EnvCfg, str]:
    d = POLICIES_DIR / f"{robot}_hybrid"
    cfg = EnvCfg.from_dict(json.loads((d / "env_cfg.json").read_text()))
    return cfg, json.loads((d / "policy_meta.json").read_text())["classical"]


def _case(name: str) -> tuple[str, str, EnvCfg, str | None, int]:
    """(robot, mode, cfg, classical base name, seed) of a fixture case."""
    if name == "go2_hybrid_shipped":
        cfg, base = _shipped("go2")
        return "go2", "hybrid", cfg, base, 0
    if name == "g1_hybrid_shipped":
        cfg, base = _shipped("g1")
        return "g1", "hybrid", replace(cfg, init_base_vel=0.1), base, 1
    if name == "go2_pure_rl_pushes":
        cfg = EnvCfg.for_robot("go2")
        cfg = replace(
            cfg,
            domain_rand=replace(cfg.domain_rand, push_interval_s=(0.01, 0.03), push_duration_s=(0.02, 0.05)),
            rewards=RewardCfg(weights=ALL_WEIGHTS, oscillation_window_s=0.06),
        )
        return "go2", "pure_rl", cfg, None, 2
    if name == "g1_pure_rl_nominal":
        cfg = replace(EnvCfg.for_robot("g1"), domain_rand=DomainRandCfg.nominal())
        return "g1", "pure_rl", replace(cfg, rewards=RewardCfg(weights=ALL_WEIGHTS)), None, 3
    raise KeyError(name)


CASES = ("go2_hybrid_shipped", "g1_hybrid_shipped", "go2_pure_rl_pushes", "g1_pure_rl_nominal")


def rollout(name: str, robot=None) -> dict[str, np.ndarray]:
    """Reset and :data:`STEPS` steps with seeded random actions: observations, rewards, reward terms."""
    robot_name, mode, cfg, base, seed = _case(name)
    cfg = replace(cfg, state="truth")  # recorded on the true state (the observation and reward arithmetic)
    robot = robot or load_robot(robot_name)
    factory = None if base is None else CLASSICAL_BASES[base]
    core = ResidualEnvCore(robot, mode, cfg, factory, np.random.default_rng(seed))
    obs_p, obs_c = core.reset()
    actions = np.random.default_rng(100 + seed).uniform(-1.0, 1.0, (STEPS, robot.nj))
    pol, cri, rew, terms = [obs_p], [obs_c], [], []
    names = cfg.rewards.names
    for a in actions:
        res = core.step(a)
        pol.append(res.obs_policy)
        cri.append(res.obs_critic)
        rew.append(res.reward)
        terms.append([res.terms[n] for n in names])
    return {
        "policy": np.array(pol),
        "critic": np.array(cri),
        "reward": np.array(rew),
        "terms": np.array(terms),
        "term_names": np.array(names),
    }


def external_observation(g1, tmp_dir: Path) -> np.ndarray:
    """The unitree G1 adapter's observation at an arbitrary state and time, with a known last action
    (the bundled spec on a linear ONNX policy: the observation does not depend on the policy)."""
    import yaml
    from onnx import TensorProto, helper, numpy_helper

    from hwbc.external_policy import make_external_controller
    from robots.sim import Simulator, constant_command

    W = np.zeros((47, 12), dtype=np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "W"], ["actions"])],
        "linear_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 47])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 12])],
        [numpy_helper.from_array(W, "W")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 9
    (tmp_dir / "policy.onnx").write_bytes(model.SerializeToString())
    raw = yaml.safe_load((POLICIES_DIR / "unitree_g1.yaml").read_text())
    raw.update(policy_path="policy.onnx", recurrent=False)
    (tmp_dir / "spec.yaml").write_text(yaml.safe_dump(raw))
    ctrl = make_external_controller(g1, tmp_dir / "spec.yaml")
    sim = Simulator(g1, ctrl, command=constant_command(0.3, -0.2, 0.4))
    ctrl.reset(sim.observe())
    ctrl.last_action = np.random.default_rng(5).normal(size=12)
    rng = np.random.default_rng(7)
    m, d = sim.model, sim.data
    quat = np.array([0.95, 0.1, -0.2, 0.15])
    d.qpos[3:7] = quat / np.linalg.norm(quat)
    d.qpos[7:] += rng.uniform(-0.2, 0.2, m.nq - 7)
    d.qvel[:] = rng.normal(0.0, 1.0, m.nv)
    d.time = 1.234
    mujoco.mj_forward(m, d)
    state = sim.observe()
    return ctrl.observation(state, state.t)


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(FIXTURE) as f:
        return dict(f)


@pytest.mark.parametrize("name", CASES)
def test_observations_and_rewards_equal_the_recorded_ones(name, recorded, go2, g1):
    robot_name, mode, *_ = _case(name)
    got = rollout(name, {"go2": go2, "g1": g1}[robot_name])
    for key, value in got.items():
        want = recorded[f"{name}/{key}"]
        if mode == "hybrid" and key in ("reward", "terms"):
            # The classical controller's closed loop is not bit-identical from process to process
            # (~5e-14 on these float64 rewards, measured on the code the fixture was recorded with; the
            # float32 observations do not see it); pure_rl below is compared bit for bit.
            np.testing.assert_allclose(value, want, rtol=0, atol=1e-12, err_msg=f"{name}: {key}")
        else:
            np.testing.assert_array_equal(value, want, err_msg=f"{name}: {key}")


def test_external_policy_observation_equals_the_recorded_one(recorded, g1, tmp_path):
    pytest.importorskip("onnxruntime")
    np.testing.assert_array_equal(external_observation(g1, tmp_path), recorded["external_g1"])


if __name__ == "__main__":
    robots = {"go2": load_robot("go2"), "g1": load_robot("g1")}
    out = {}
    for case in CASES:
        for key, value in rollout(case, robots[_case(case)[0]]).items():
            out[f"{case}/{key}"] = value
    with tempfile.TemporaryDirectory() as tmp:
        out["external_g1"] = external_observation(robots["g1"], Path(tmp))
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(sys.argv[1] if len(sys.argv) > 1 else FIXTURE, **out)
    print({k: v.shape for k, v in out.items()})
