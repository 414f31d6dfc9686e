"""The residual retraining configs (issue 17 item 1, ``examples/train/<robot>_hybrid_retrain.json``): the
shipped policy's task, rewards and randomisation, plus the estimated state and the plant-realism ranges."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from rl_residual import EnvCfg

ROOT = Path(__file__).resolve().parents[1]
PLANT_KEYS = ("joint_damping", "joint_friction", "armature_scale", "link_mass_scale", "com_offset_m")


def _cfg(path: Path) -> EnvCfg:
    return EnvCfg.from_dict(json.loads(path.read_text()), where=str(path))


@pytest.mark.parametrize("robot", ["go2", "g1"])
def test_retrain_config_is_the_shipped_one_on_the_robots_sensors_with_plant_realism(robot):
    shipped = _cfg(ROOT / "hwbc" / "policies" / f"{robot}_hybrid" / "env_cfg.json")
    retrain = _cfg(ROOT / "examples" / "train" / f"{robot}_hybrid_retrain.json")
    # The shipped residuals were trained on the true state (their metadata and env files).
    meta = json.loads((ROOT / "hwbc" / "policies" / f"{robot}_hybrid" / "policy_meta.json").read_text())
    assert (retrain.state, retrain.sensors) == ("estimated", "realistic") and meta["state"] == shipped.state == "truth"
    dr, base = retrain.domain_rand, shipped.domain_rand
    # The plant is not the controller's model: damping and friction up to the compare's joint_friction
    # scenario (2.0 N m s/rad, 0.3 N m) and beyond, armature, link masses, CoM and contact softness.
    assert dr.joint_damping[1] >= 2.0 and dr.joint_friction[1] >= 0.3
    assert all(getattr(dr, k) != getattr(base, k) for k in PLANT_KEYS) and dr.contact_timeconst_s is not None
    plant = {k: getattr(base, k) for k in (*PLANT_KEYS, "contact_timeconst_s")}
    unchanged = replace(retrain, state=shipped.state, sensors=shipped.sensors, domain_rand=replace(dr, **plant))
    weights, shipped_weights = dict(retrain.rewards.weights), dict(shipped.rewards.weights)
    if weights["termination"] != shipped_weights["termination"]:
        # Go2 (session 13): on the sensors and the randomised plant the residual's per-step reward is about
        # -0.14 (the velocity-error penalties), a discounted -14 to go on (gamma 0.99), against a fall's
        # -200 x 0.02 s = -4: PPO learnt to fall (episodes shortened chunk after chunk). A fall must cost
        # more than going on does.
        assert -weights["termination"] * retrain.policy_dt >= 40.0
        rewards = replace(retrain.rewards, weights=tuple((n, shipped_weights[n]) for n, _ in retrain.rewards.weights))
        unchanged = replace(unchanged, rewards=rewards)
    assert unchanged == shipped  # nothing else moved: the task, rewards, commands (turning) and gains
    assert retrain.commands.yaw_rate[1] > 0.0


def test_long_run_script_resumes_an_exported_policy_in_chunks(tmp_path):
    """``examples/train/long_run.sh`` (the chunked, resumable long run): the first chunk starts from RESUME (an
    exported policy.onnx), the second resumes from the first chunk's checkpoint, numbered on from it."""
    import os
    import subprocess
    import sys

    root = tmp_path / "run"
    env = {
        **os.environ,
        "PY": sys.executable,
        "PYTHONPATH": str(ROOT),
        "NUM_ENVS": "2",
        "WORKERS": "0",
        "ENV_CFG": str(ROOT / "examples" / "train" / "go2_pure_rl_stage2c.json"),
        "TRAIN_CFG": str(ROOT / "examples" / "train" / "go2_pure_rl_ppo_stage1b.json"),
        "RESUME": str(ROOT / "hwbc" / "policies" / "go2_pure_rl" / "policy.onnx"),
        "EXTRA_ARGS": "--state estimated",
    }
    script = ROOT / "examples" / "train" / "long_run.sh"
    out = subprocess.run(["bash", str(script), str(root), "2", "1"], env=env, capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert f"chunk 0 -> {root}/c000, resume: {env['RESUME']}" in out.stdout
    first = sorted(p.name for p in (root / "c000").glob("model_*.pt"))
    assert first, out.stdout[-2000:]
    assert f"chunk 1 -> {root}/c001, resume: {root}/c000/{first[-1]}" in out.stdout
    assert sorted(p.name for p in (root / "c001").glob("model_*.pt"))
