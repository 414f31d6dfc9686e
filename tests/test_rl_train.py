"""Residual-RL training: a tiny PPO run, checkpoint and export round trips, the harness controller."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import onnxruntime as ort
import pytest
import torch

from rl_residual import (
    CommandCfg,
    DomainRandCfg,
    EnvCfg,
    ObservationSizeError,
    PolicyLoadError,
    ResidualEnvCore,
    ResidualPolicyController,
    TrainCfg,
    load_policy,
    make_hybrid_controller,
    stand_factory,
)
from rl_residual.config import CLASSICAL_OBS_SOURCES
from rl_residual.observations import group_size
from rl_residual.training import latest_checkpoint, make_runner, train
from rl_residual.vec_env import ResidualVecEnv
from robots.sim import Simulator, constant_command

TINY = TrainCfg(num_steps_per_env=8, num_mini_batches=2, num_learning_epochs=2, hidden_dims=(32, 32))


@pytest.fixture(scope="module")
def run(go2, tmp_path_factory):
    out = tmp_path_factory.mktemp("rl_run")
    return train(
        go2,
        "hybrid",
        iterations=2,
        num_envs=4,
        num_workers=0,
        out_dir=out,
        seed=0,
        train_cfg=TINY,
        classical_factory=stand_factory,
    )


def test_training_writes_checkpoint_logs_and_exports(run):
    assert run.checkpoint == latest_checkpoint(run.out_dir) and run.checkpoint.name == "model_1.pt"
    assert list(run.out_dir.glob("events.out.tfevents.*")), "no TensorBoard log"
    assert run.onnx.is_file() and run.torchscript.is_file()
    assert not run.onnx.with_name("policy.onnx.data").exists(), "the ONNX export must be one file"


def test_checkpoint_loads_and_exports_match_the_torch_actor(go2, run):
    env = ResidualVecEnv(go2, 2, "hybrid", classical_factory=stand_factory)
    runner = make_runner(env, TINY, log_dir=None)
    runner.load(str(run.checkpoint))
    actor = runner.get_inference_policy()
    obs = torch.randn(16, env.obs_dims["policy"], generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        expected = actor(env.get_observations().__class__({"policy": obs}, batch_size=[16])).numpy()
    env.close()
    assert np.abs(expected).max() > 0  # trained: no longer the zero residual
    sess = ort.InferenceSession(str(run.onnx), providers=["CPUExecutionProvider"])
    got_onnx = np.concatenate([sess.run(None, {"obs": o[None].numpy()})[0] for o in obs])
    np.testing.assert_allclose(got_onnx, expected, atol=1e-5, rtol=0)
    for path in (run.torchscript, run.checkpoint):
        policy = load_policy(path)
        assert policy.obs_dim == obs.shape[1] and policy.num_actions == 12 and policy.meta.mode == "hybrid"
        np.testing.assert_allclose(policy(obs.numpy()), expected, atol=1e-5, rtol=0)


def test_hybrid_starts_as_the_classical_controller(go2):
    env = ResidualVecEnv(go2, 2, "hybrid", classical_factory=stand_factory)
    runner = make_runner(env, TINY, log_dir=None)
    actor = runner.alg.get_policy()
    obs = env.get_observations()
    assert torch.count_nonzero(actor(obs)) == 0  # zero mean residual
    actor(obs, stochastic_output=True)
    torch.testing.assert_close(actor.output_std, torch.full_like(actor.output_std, 0.2))
    env.close()


def test_policy_observation_size_mismatch_is_a_clear_error(go2, run):
    longer = tuple(replace(t, history=4) for t in EnvCfg().policy_terms)
    trained, asked = group_size(EnvCfg().policy_terms, go2), group_size(longer, go2)  # Go2: 207, 276
    assert load_policy(run.onnx).obs_dim == trained
    with pytest.raises(ObservationSizeError, match=rf"size {trained}.*size {asked}"):
        ResidualPolicyController(go2, run.onnx, stand_factory, env_cfg=EnvCfg(policy_terms=longer))
    with pytest.raises(ObservationSizeError, match=str(trained)):
        train(
            go2,
            "hybrid",
            1,
            2,
            0,
            run.out_dir / "resume",
            resume=run.checkpoint,
            env_cfg=EnvCfg(policy_terms=longer),
            train_cfg=TINY,
            classical_factory=stand_factory,
        )


def test_missing_or_corrupt_policy_is_a_clear_error(go2, tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_policy(tmp_path / "nope.onnx")
    for name in ("bad.onnx", "bad.pt"):
        (tmp_path / name).write_bytes(b"\x00garbage" * 10)
        with pytest.raises(PolicyLoadError, match="cannot load policy"):
            ResidualPolicyController(go2, tmp_path / name, stand_factory)
    with pytest.raises(ValueError, match="--policy"):
        make_hybrid_controller(go2)


def stand_250hz(robot):
    from wbc import StandController

    return StandController(robot, control_dt=0.004)


@pytest.mark.parametrize("factory", [stand_factory, stand_250hz], ids=["classical_50hz", "classical_250hz"])
def test_policy_controller_in_the_harness_equals_the_env(go2, run, factory):
    # The same exported policy driving the training env and the harness gives the same motion:
    # the controller builds the observation exactly as the env does, also when the classical
    # controller runs faster than the policy.
    policy = load_policy(run.onnx)
    # The policy's own action settings (Go2: residual_kp), nominal physics.
    cfg = policy.meta.env_cfg(
        EnvCfg(
            domain_rand=DomainRandCfg.nominal(), commands=CommandCfg.fixed(), init_joint_noise=0.0, init_base_vel=0.0
        )
    )
    assert cfg.state == policy.meta.state == "estimated"  # trained on the default, the estimated state
    cfg = replace(cfg, state="truth")  # the harness below reads the true state
    assert cfg.residual_kp == EnvCfg.for_robot("go2").residual_kp
    core = ResidualEnvCore(go2, "hybrid", cfg, factory, np.random.default_rng(0))
    obs, _ = core.reset()
    controller = ResidualPolicyController(go2, run.onnx, factory)
    sim = Simulator(go2, controller, command=constant_command())
    log = sim.run(0.3)
    assert controller.info()["policy_steps"] == 15 and not sim.fell
    for k in range(14):
        obs = core.step(policy(obs)).obs_policy
        np.testing.assert_allclose(core.data.qpos[go2.mj_qpos_idx], log.q_joints[10 * (k + 1)], atol=1e-9)


def test_pure_rl_runner_learns_an_iteration(go2):
    # The unitree_rl_gym recipe: no classical controller, std 1, no zero init.
    env = ResidualVecEnv(go2, 4, "pure_rl")
    # The registry's dimensions: no classical terms in pure_rl (Go2: 135 = 3 x (3 + 3 + 3 + 3 x 12)).
    pure_rl_terms = EnvCfg().terms_for("policy", "pure_rl")
    assert env.classical_factory is None and env.obs_dims["policy"] == group_size(pure_rl_terms, go2)
    assert {t.source for t in pure_rl_terms}.isdisjoint(CLASSICAL_OBS_SOURCES)
    runner = make_runner(env, TINY, log_dir=None)
    assert torch.count_nonzero(runner.alg.get_policy()(env.get_observations())) > 0
    runner.learn(num_learning_iterations=1)
    assert runner.current_learning_iteration == 0
    env.close()


def test_export_of_a_checkpoint_matches_the_end_of_training_export(run, tmp_path):
    """A run stopped early can be exported from its checkpoint: the same actor as train()'s own export."""
    from rl_residual import export_checkpoint

    onnx_path, jit_path = export_checkpoint(run.checkpoint, tmp_path, train_cfg=TINY)
    reference = load_policy(run.onnx)
    obs = np.random.default_rng(0).normal(size=(8, 1, reference.obs_dim)).astype(np.float32)
    expected = np.concatenate([reference(o) for o in obs])  # the ONNX export takes a batch of one
    assert np.abs(expected).max() > 0
    for path in (onnx_path, jit_path):
        policy = load_policy(path)
        np.testing.assert_allclose(np.concatenate([policy(o) for o in obs]), expected, atol=1e-5, rtol=0)


def _write_events(folder, steps, scalars: dict[str, float]) -> None:
    """TensorBoard events as rsl_rl writes them: each tag once per iteration in ``steps``."""
    from torch.utils.tensorboard import SummaryWriter

    w = SummaryWriter(str(folder))
    for i in steps:
        for tag, value in scalars.items():
            w.add_scalar(tag, value, i)
    w.close()


def test_training_summary_joins_resumed_stages(tmp_path):
    from rl_residual.summary import summarize_run

    # Stage 1 ran to iteration 9 but stage 2 resumed from checkpoint 5 and ran 6..14.
    for name, steps, value in (("s1", range(0, 10), 1.0), ("s2", range(6, 15), 2.0)):
        _write_events(
            tmp_path / name, steps, {"Train/mean_reward": value, "Perf/collection_time": 1.0, "Perf/learning_time": 0.5}
        )
    out = summarize_run([f"{tmp_path / 's1'}:5", str(tmp_path / "s2")], tmp_path / "sum", window=3)
    assert out["iterations"] == 6 + 9 and out["wall_time_s"] == pytest.approx(1.5 * 15)
    assert out["Train/mean_reward"] == {"first": 1.0, "last": 2.0}
    assert (tmp_path / "sum" / "training_curve.png").stat().st_size > 0
    with pytest.raises(ValueError, match="needs its bound"):
        summarize_run([str(tmp_path / "s1"), str(tmp_path / "s2")], tmp_path / "sum")


def test_training_summary_reads_rsl_rl_6_tags_and_marks(tmp_path):
    """rsl-rl-lib 6 logs ``Training/`` and ``Performance/`` tags; the summary reads them under the older names."""
    from rl_residual.summary import summarize_run

    for name, steps, value in (("c0", range(0, 10), 1.0), ("c1", range(10, 20), 3.0)):
        tags = {"Training/mean_reward": value, "Performance/collection_time": 2.0, "Performance/learning_time": 1.0}
        _write_events(tmp_path / name, steps, {**tags, "Performance/steps_per_second": 100.0 * value})
    out = summarize_run([f"{tmp_path / 'c0'}:9", str(tmp_path / "c1")], tmp_path / "sum", window=5, marks=[9])
    assert out["Train/mean_reward"] == {"first": 1.0, "last": 3.0} and out["marks"] == [9]
    assert out["iterations"] == 20 and out["wall_time_s"] == pytest.approx(60.0)
    assert out["env_steps_per_s_median"] == pytest.approx(200.0)
