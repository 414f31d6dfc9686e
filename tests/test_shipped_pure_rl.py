"""The shipped Go2 pure-RL policy (``hwbc/policies/go2_pure_rl``, issue 17 item 2): its configs are the stage
files that trained it, and it walks the real Go2 in MuJoCo on the estimated state with in-limit torques."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hwbc.runner import EpisodeSpec, default_policy, run_episode
from rl_residual import EnvCfg, PolicyMeta, TrainCfg
from robots import load_robot
from robots.sim import constant_command

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "hwbc" / "policies" / "go2_pure_rl"
TRAIN = ROOT / "examples" / "train"


def _env(path: Path) -> EnvCfg:
    return EnvCfg.from_dict(json.loads(path.read_text()), where=str(path))


def test_shipped_configs_are_the_stage_files():
    assert default_policy("go2", "pure_rl") == SHIPPED / "policy.onnx" and (SHIPPED / "policy.onnx").is_file()
    meta = PolicyMeta.from_json((SHIPPED / "policy_meta.json").read_text())
    assert (meta.robot, meta.mode, meta.classical) == ("go2", "pure_rl", "none")
    assert (meta.pure_rl_kp, meta.pure_rl_kd, meta.action_scale, meta.policy_dt) == (40.0, 1.0, 0.25, 0.02)
    # SUMMARY.md's commands: stage 1b from scratch, then stage 1c, then stage 2c (the shipped env config:
    # 1c with plant randomisation), one PPO config for all three.
    assert _env(SHIPPED / "env_cfg.json") == _env(TRAIN / "go2_pure_rl_stage2c.json")
    assert _env(SHIPPED / "stages" / "stage1c_env_cfg.json") == _env(TRAIN / "go2_pure_rl_stage1c.json")
    assert _env(SHIPPED / "stages" / "stage1b_env_cfg.json") == _env(TRAIN / "go2_pure_rl_stage1b.json")
    assert _env(SHIPPED / "env_cfg.json").domain_rand != _env(TRAIN / "go2_pure_rl_stage1c.json").domain_rand
    ppo = TrainCfg.from_dict(json.loads((SHIPPED / "ppo_cfg.json").read_text()))
    assert ppo == TrainCfg.from_dict(json.loads((TRAIN / "go2_pure_rl_ppo_stage1b.json").read_text()))
    # The actor reads only what the robot measures: no base linear velocity, no privileged term.
    sources = {t["source"] for t in json.loads((SHIPPED / "policy_meta.json").read_text())["policy_terms"]}
    assert not any("lin_vel" in s for s in sources), sources


@pytest.mark.slow
@pytest.mark.parametrize("vx", [0.4, 0.8])
def test_shipped_policy_walks_the_go2(vx):
    spec = EpisodeSpec(
        robot="go2",
        controller="pure_rl",
        duration_s=6.0,
        command=constant_command(vx, 0.0, 0.0),
        seed=1,
        state="estimated",  # what it was trained on: the robot's sensors
        sensors="realistic",
    )
    result = run_episode(spec, return_log=True)
    assert not result["fell"] and result["state"] == "estimated"
    m = result["metrics"]
    # It starts from standing; the error includes the acceleration to the command. Stage 2c's policy
    # walks faster than commanded on the nominal plant (trained on damped, frictional joints it does not
    # see): measured vx RMSE 0.041 (0.4), 0.182 (0.8); mean speed over the last 3 s 0.442 / 0.946 m/s.
    assert m["vx_rmse"] < 0.25 * max(vx, 0.5), m["vx_rmse"]
    log = result["_log"]
    vx_late = float(np.mean(log.v_base_world[log.n // 2 : log.n, 0]))
    assert abs(vx_late - vx) < 0.25 * vx, vx_late
    forward_m = log.p_base_world[log.n - 1, 0] - log.p_base_world[0, 0]  # it starts facing +x
    assert forward_m > 0.6 * vx * spec.duration_s, forward_m
    tau = np.asarray(log.tau[: log.n])
    limit = load_robot("go2").limits.tau_max
    assert np.isfinite(tau).all() and (np.abs(tau) <= limit + 1e-9).all()
