"""robots.dataclass_io: one typed loader for every config that goes through JSON/YAML."""

import json
from pathlib import Path

import pytest

from hwbc.scenarios import SCENARIOS, PushSpec, RobotScaling, Scenario, load_scenarios
from mpc import FootstepConfig, MPCConfig, SwingConfig
from rl_residual.config import CommandCfg, DomainRandCfg, EnvCfg, ObsTermCfg, RewardCfg, TrainCfg
from rl_residual.policy import PolicyMeta
from robots import ContactPoint, RobotConfig, get_profile, load_robot
from robots.dataclass_io import ConfigError, from_dict, to_dict
from robots.profiles import PROFILES, RobotProfile
from robots.sim import Perturbations, Push
from wbc import ClassicalConfig, WBCConfig, default_classical_config

ROOT = Path(__file__).resolve().parent.parent


def _configs():
    go2, g1 = load_robot("go2"), load_robot("g1")
    out = [
        default_classical_config(go2),
        default_classical_config(g1),
        MPCConfig.for_robot(g1),
        WBCConfig(),
        FootstepConfig(),
        SwingConfig(),
        EnvCfg.for_robot("go2"),
        EnvCfg.for_robot("g1"),
        EnvCfg(domain_rand=DomainRandCfg.nominal()),  # friction None
        CommandCfg.fixed(0.3),
        RewardCfg().with_weights(torques=-1e-3),
        ObsTermCfg("command", scale=(2.0, 2.0, 0.25)),
        TrainCfg.for_robot("g1"),
        TrainCfg(mirror_loss_coeff=0.5, hidden_dims=(64, 32)),
        Perturbations(pushes=(Push(1.0, 0.2, (10.0, -5.0, 0.0)),), payload_kg=2.0, payload_com_body=(0.1, 0.0, 0.05)),
        RobotScaling(0.8, 0.7),
        ContactPoint("c", "link", (0.0, 0.1, -0.2), "left"),
        *SCENARIOS.values(),
        *(p.robot for p in PROFILES.values()),
    ]
    for path in sorted(ROOT.glob("hwbc/policies/*/policy_meta.json")):
        out.append(PolicyMeta.from_json(path.read_text()))
    return out


def test_every_config_round_trips_through_json():
    for cfg in _configs():
        text = json.dumps(to_dict(cfg))
        back = from_dict(type(cfg), json.loads(text), where="round_trip.json")
        assert back == cfg, type(cfg).__name__
        assert json.dumps(to_dict(back)) == text


def test_perturbations_keep_the_payload_position():
    p = Perturbations(payload_kg=1.0, payload_com_body=(0.03, 0.0, 0.05))
    assert to_dict(p)["payload_com_body"] == [0.03, 0.0, 0.05] and p.to_dict() == to_dict(p)


def test_shipped_policy_files_load_and_keep_their_format():
    """The shipped run files are read by the loader and written back unchanged (same JSON)."""
    metas = sorted(ROOT.glob("hwbc/policies/*/policy_meta.json"))
    assert len(metas) >= 2
    for path in metas:
        meta = PolicyMeta.from_json(path.read_text())
        assert json.loads(meta.to_json()) == json.loads(path.read_text())
        env_path = path.parent / "env_cfg.json"
        raw = json.loads(env_path.read_text())
        cfg = EnvCfg.from_dict(raw, where=str(env_path))
        _assert_subset(raw, cfg.to_dict())  # every key of the file (older files lack newer keys), value for value
    ppo = ROOT / "hwbc/policies/go2_hybrid/ppo_cfg.json"
    raw = json.loads(ppo.read_text())
    assert TrainCfg.from_dict(raw, where=str(ppo)).to_dict() == raw


def _assert_subset(raw: dict, dumped: dict) -> None:
    for k, v in raw.items():
        if isinstance(v, dict):
            _assert_subset(v, dumped[k])
        else:
            assert dumped[k] == v, k


def test_unknown_key_and_wrong_type_name_the_file_and_key(tmp_path):
    path = tmp_path / "env_cfg.json"
    path.write_text(json.dumps({"domain_rand": {"frcition": [0.2, 1.0]}}))
    with pytest.raises(ValueError) as e:
        EnvCfg.from_dict(json.loads(path.read_text()), where=str(path))
    msg = str(e.value)
    assert msg.startswith(f"{path}: domain_rand: unknown DomainRandCfg keys ['frcition']; valid keys: ")
    assert "friction" in msg and "\n" not in msg
    with pytest.raises(ConfigError, match=r"env_cfg.json: rewards.tracking_sigma: expected a float, got str 'wide'"):
        EnvCfg.from_dict({"rewards": {"tracking_sigma": "wide"}}, where="env_cfg.json")
    with pytest.raises(ConfigError, match=r"cfg.json: policy_terms\[1\].history: expected an int, got float 1.5"):
        EnvCfg.from_dict({"policy_terms": [{"source": "command"}, {"source": "joint_vel", "history": 1.5}]}, "cfg.json")
    with pytest.raises(ConfigError, match=r"x.yaml: pushes: expected a bool, got int 1"):
        from_dict(DomainRandCfg, {"pushes": 1}, where="x.yaml")
    with pytest.raises(ConfigError, match=r"x.yaml: friction\[0\]: expected a float, got bool True"):
        from_dict(DomainRandCfg, {"friction": [True, 1.0]}, where="x.yaml")
    with pytest.raises(ConfigError, match=r"x.yaml: payload_com_m: expected 3 values, got 2"):
        from_dict(DomainRandCfg, {"payload_com_m": [0.1, 0.1]}, where="x.yaml")
    with pytest.raises(ConfigError, match=r"x.yaml: foothold: expected one of \['raibert', 'capture_point'\]"):
        from_dict(ClassicalConfig, {"foothold": "zmp"}, where="x.yaml")
    # __post_init__'s own checks get the same prefix.
    with pytest.raises(ConfigError, match=r"x.yaml: commands: invalid CommandCfg: standing_prob must be in \[0, 1\]"):
        EnvCfg.from_dict({"commands": {"standing_prob": 2.0}}, where="x.yaml")
    with pytest.raises(ConfigError, match=r"x.yaml: parent_link: missing required ContactPoint field"):
        from_dict(ContactPoint, {"name": "c"}, where="x.yaml")


def test_partial_mappings_fill_from_base_or_defaults():
    g1 = TrainCfg.for_robot("g1")
    assert TrainCfg.from_dict({"entropy_coef": 0.0}, base=g1) == TrainCfg(init_std=0.1, entropy_coef=0.0)
    cfg = from_dict(EnvCfg, {"domain_rand": {"latency_s": [0, 0.01]}}, base=EnvCfg.for_robot("go2"))
    assert cfg.domain_rand.latency_s == (0.0, 0.01) and cfg.domain_rand.friction == (0.25, 1.25)
    assert cfg.residual_kp == 20.0
    # A robot config variant: one field changed, the rest from the base config.
    heavy = from_dict(RobotConfig, {"name": "x", "link_mass_scale": [["base", 1.1]]}, base=get_profile("go2").robot)
    assert heavy.link_mass_scale == (("base", 1.1),) and heavy.contact_points == get_profile("go2").robot.contact_points


def test_scenario_yaml_goes_through_the_loader(tmp_path):
    path = tmp_path / "mine.yaml"
    entry = (
        "- {name: a, duration_s: 2, schedule: [[0, 0.2, 0, 0]], pushes: [{t_s: 1, delta_v_mps: %s, direction_deg: 90}]}"
    )
    path.write_text(entry % "x")
    with pytest.raises(ValueError, match=r"mine.yaml: scenario 0: pushes\[0\].delta_v_mps: expected a float, got str"):
        load_scenarios(path)
    path.write_text(entry % "0.3")
    sc = load_scenarios(path)["a"]
    assert sc.pushes == (PushSpec(1.0, 0.3, 90.0),) and sc.duration_s == 2.0
    assert from_dict(Scenario, to_dict(sc)) == sc


def test_profiles_are_plain_data():
    """A profile round-trips through JSON too (its partial configs are plain nested lists and dicts)."""
    go2 = get_profile("go2")
    back = from_dict(RobotProfile, json.loads(json.dumps(to_dict(go2))))
    assert back.robot == go2.robot and json.dumps(to_dict(back)) == json.dumps(to_dict(go2))
