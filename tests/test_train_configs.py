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
    # The shipped residuals were trained on the true state (their metadata); their env files predate the key.
    meta = json.loads((ROOT / "hwbc" / "policies" / f"{robot}_hybrid" / "policy_meta.json").read_text())
    assert (retrain.state, retrain.sensors) == ("estimated", "realistic") and meta["state"] == "truth"
    dr, base = retrain.domain_rand, shipped.domain_rand
    # The plant is not the controller's model: damping and friction up to the compare's joint_friction
    # scenario (2.0 N m s/rad, 0.3 N m) and beyond, armature, link masses, CoM and contact softness.
    assert dr.joint_damping[1] >= 2.0 and dr.joint_friction[1] >= 0.3
    assert all(getattr(dr, k) != getattr(base, k) for k in PLANT_KEYS) and dr.contact_timeconst_s is not None
    plant = {k: getattr(base, k) for k in (*PLANT_KEYS, "contact_timeconst_s")}
    unchanged = replace(retrain, state=shipped.state, sensors=shipped.sensors, domain_rand=replace(dr, **plant))
    assert unchanged == shipped  # nothing else moved: the task, rewards, commands (turning) and gains
    assert retrain.commands.yaw_rate[1] > 0.0
