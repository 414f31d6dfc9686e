"""External-policy adapter: unitree_rl_gym's G1 observation, size checks, ONNX, and the policy walking."""

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from hwbc.external_policy import (
    ExternalPolicyController,
    ObservationSizeError,
    external_factory,
    load_policy_spec,
    make_external_controller,
)
from robots.sim import Simulator, constant_command


def _anchor_dir() -> Path:
    """unitree_rl_gym's files: $HWBC_UNITREE_RL_GYM, else ../shared beside the checkout, else /work/shared."""
    candidates = [
        os.environ.get("HWBC_UNITREE_RL_GYM", ""),
        Path(__file__).resolve().parents[2] / "shared" / "anchors" / "unitree_rl_gym",
        "/work/shared/anchors/unitree_rl_gym",
    ]
    for c in candidates:
        if c and (Path(c) / "g1_motion.pt").is_file():
            return Path(c)
    return Path(candidates[-1])


ANCHOR = _anchor_dir()
POLICY = ANCHOR / "g1_motion.pt"
DEPLOY = ANCHOR / "g1_deploy_mujoco.yaml"
SPEC = Path(__file__).parents[1] / "hwbc" / "policies" / "unitree_g1.yaml"

needs_policy = pytest.mark.skipif(not POLICY.exists(), reason="unitree_rl_gym G1 policy not available")


def unitree_gravity_orientation(quat_wxyz: np.ndarray) -> np.ndarray:
    """deploy_mujoco.py's get_gravity_orientation, verbatim formulas."""
    qw, qx, qy, qz = quat_wxyz
    return np.array([2 * (-qz * qx + qw * qy), -2 * (qz * qy + qw * qx), 1 - 2 * (qw * qw + qz * qz)])


def write_spec(tmp_path: Path, edit, name: str = "spec") -> Path:
    raw = yaml.safe_load(SPEC.read_text())
    raw["policy_path"] = str(POLICY)
    edit(raw)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@needs_policy
def test_bundled_spec_matches_the_deploy_config():
    deploy = yaml.safe_load(DEPLOY.read_text())
    spec = load_policy_spec("unitree_g1", policy_path=POLICY)
    assert spec.observation_size == deploy["num_obs"] == 47
    assert len(spec.action_joints) == deploy["num_actions"]
    np.testing.assert_allclose(spec.kp, deploy["kps"])
    np.testing.assert_allclose(spec.kd, deploy["kds"])
    np.testing.assert_allclose(spec.default_angles, deploy["default_angles"])
    assert spec.action_scale == deploy["action_scale"]
    assert spec.control_dt == pytest.approx(deploy["simulation_dt"] * deploy["control_decimation"])
    layout = dict(spec.observation_layout())
    assert layout["command"] == slice(6, 9) and layout["gait_phase_sin_cos"] == slice(45, 47)


@needs_policy
def test_observation_reproduces_unitree_deploy_formulas(g1):
    deploy = yaml.safe_load(DEPLOY.read_text())
    cmd = np.array([0.3, -0.2, 0.4])
    ctrl = make_external_controller(g1, SPEC, policy_path=POLICY)
    sim = Simulator(g1, ctrl, command=constant_command(*cmd))
    ctrl.reset(sim.observe())  # t = 0: the gait clock starts here
    first = ctrl.compute(sim.observe(), 0.0)
    legs = ctrl.action_idx
    action = (first.q_des[legs] - np.array(deploy["default_angles"])) / deploy["action_scale"]

    # An arbitrary state: tilted, moving base, perturbed joints, t = 1.234 s.
    rng = np.random.default_rng(7)
    m, d = sim.model, sim.data
    quat = np.array([0.95, 0.1, -0.2, 0.15])
    d.qpos[3:7] = quat / np.linalg.norm(quat)
    d.qpos[7:] += rng.uniform(-0.2, 0.2, m.nq - 7)
    d.qvel[:] = rng.normal(0.0, 1.0, m.nv)
    d.time = 1.234
    mujoco.mj_forward(m, d)
    state = sim.observe()

    # unitree_rl_gym's deploy_mujoco.py, with its 12 joints picked out of our 29-DoF qpos by name.
    names = ctrl.spec.action_joints
    jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    qj = d.qpos[[m.jnt_qposadr[j] for j in jids]]
    dqj = d.qvel[[m.jnt_dofadr[j] for j in jids]]
    phase = 1.234 % 0.8 / 0.8
    expected = np.concatenate(
        [
            d.qvel[3:6] * deploy["ang_vel_scale"],
            unitree_gravity_orientation(d.qpos[3:7]),
            cmd * np.array(deploy["cmd_scale"]),
            (qj - np.array(deploy["default_angles"])) * deploy["dof_pos_scale"],
            dqj * deploy["dof_vel_scale"],
            action,
            [np.sin(2 * np.pi * phase), np.cos(2 * np.pi * phase)],
        ]
    )
    np.testing.assert_allclose(ctrl.observation(state, state.t), expected, atol=1e-9)

    # The command: q_target = default + 0.25 action on the legs; the rest PD-held at zero.
    out = ctrl.compute(state, state.t)
    np.testing.assert_allclose(out.kp[legs], deploy["kps"])
    np.testing.assert_allclose(out.kd[legs], deploy["kds"])
    held = np.setdiff1d(np.arange(g1.nj), legs)
    np.testing.assert_array_equal(out.q_des[held], 0.0)
    assert np.all(out.kp[held] > 0.0) and np.all(out.tau_ff == 0.0)


@needs_policy
def test_observation_size_mismatch_names_both_sizes(tmp_path, g1):
    path = write_spec(tmp_path, lambda raw: raw["observation"].insert(0, {"term": "base_lin_vel", "scale": 2.0}))
    with pytest.raises(ObservationSizeError, match=r"give 50 values .* expects 47 inputs"):
        make_external_controller(g1, path)


def test_unknown_term_and_joint_are_clear_errors(tmp_path, g1):
    path = write_spec(tmp_path, lambda raw: raw["observation"].append({"term": "height_scan"}))
    with pytest.raises(ValueError, match="unknown observation term 'height_scan'; available terms:"):
        load_policy_spec(path)

    def rename(raw):
        raw["action"]["joints"][0] = "left_hip_pitch"

    path = write_spec(tmp_path, rename)
    with pytest.raises(ValueError, match=r"joints \['left_hip_pitch'\] are not joints of g1"):
        make_external_controller(g1, path)
    with pytest.raises(FileNotFoundError, match="policy file"):
        make_external_controller(g1, SPEC, policy_path=tmp_path / "missing.pt")


def linear_onnx(path: Path, n_in: int, n_out: int, rng: np.random.Generator) -> np.ndarray:
    """A (1, n_in) -> (1, n_out) ONNX policy ``obs @ W``; returns W."""
    from onnx import TensorProto, helper, numpy_helper

    W = rng.normal(0.0, 0.1, (n_in, n_out)).astype(np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "W"], ["actions"])],
        "linear_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, n_in])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, n_out])],
        [numpy_helper.from_array(W, "W")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 9
    path.write_bytes(model.SerializeToString())
    return W


def test_onnx_policy_runs_and_size_is_checked(tmp_path, g1):
    pytest.importorskip("onnxruntime")
    rng = np.random.default_rng(0)
    W = linear_onnx(tmp_path / "policy.onnx", 47, 12, rng)
    path = write_spec(tmp_path, lambda raw: raw.update(policy_path="policy.onnx", recurrent=False))
    ctrl = make_external_controller(g1, path)  # relative policy path: next to the YAML
    sim = Simulator(g1, ctrl, command=constant_command(0.5))
    state = sim.observe()
    ctrl.reset(state)
    obs = ctrl.observation(state, state.t)
    out = ctrl.compute(state, state.t)
    np.testing.assert_allclose(
        out.q_des[ctrl.action_idx], ctrl.q_default + 0.25 * (obs.astype(np.float32) @ W), rtol=1e-5, atol=1e-6
    )
    recurrent = write_spec(tmp_path, lambda raw: raw.update(policy_path="policy.onnx", recurrent=True), "rnn")
    with pytest.raises(ValueError, match="no way to clear its hidden state"):
        make_external_controller(g1, recurrent)
    linear_onnx(tmp_path / "policy.onnx", 45, 12, rng)
    with pytest.raises(ObservationSizeError, match=r"give 47 values .* expects 45 inputs"):
        make_external_controller(g1, path)


@needs_policy
def test_registry_factory_defaults_to_the_bundled_g1_spec(g1, go2):
    ctrl = external_factory(g1, policy=str(POLICY))  # the CLI's --policy
    assert ctrl.spec.name == "unitree_g1_walk" and ctrl.control_dt == pytest.approx(0.02)
    with pytest.raises(ValueError, match="needs a policy spec YAML for go2"):
        external_factory(go2)


@needs_policy
def test_compare_runs_the_external_controller(tmp_path):
    from hwbc.compare import compare

    res = compare(
        "g1",
        ["external"],
        ["nominal"],
        seeds=1,
        out_dir=tmp_path,
        external_policy_path=POLICY,
        duration_s=0.5,
        workers=1,
        progress=False,
        plots=False,
    )
    (ep,) = res["episodes"]
    assert ep["controller"] == "external" and ep["control_dt"] == pytest.approx(0.02) and not ep["fell"]
    assert ep["controller_info"]["policy_calls"] == 25


@pytest.mark.slow
@needs_policy
def test_unitree_g1_policy_walks_on_our_g1(g1):
    ctrl = make_external_controller(g1, "unitree_g1", policy_path=POLICY)
    sim = Simulator(g1, ctrl, command=constant_command(0.5))
    log = sim.run(4.0)
    assert not sim.fell
    # 0.5 m/s after a ~1 s start: more than 1.2 m forward, within 0.3 m of a straight line.
    assert log.p_base_world[-1, 0] > 1.2
    assert abs(log.p_base_world[-1, 1]) < 0.3
    assert isinstance(ctrl, ExternalPolicyController)
