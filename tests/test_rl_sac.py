"""SAC training of the residual (rsl_rl's OffPolicyRunner): a tiny run, export, resume, PPO-then-SAC, errors."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch
from tensordict import TensorDict

from hwbc.cli import TRAIN_ALGORITHMS, main
from rl_residual import PolicyLoadError, TrainCfg, load_policy, stand_factory
from rl_residual.config import ALGORITHMS, SacCfg
from rl_residual.training import (
    checkpoint_algorithm,
    default_train_cfg_dict,
    export_checkpoint,
    load_checkpoint_dict,
    load_into_runner,
    load_resume,
    make_runner,
    onnx_actor_checkpoint,
    train,
)
from rl_residual.vec_env import ResidualVecEnv

#: A SAC small enough for a test: 8 steps of 4 envs per iteration, updates from the first iteration on.
TINY_SAC = SacCfg(
    num_steps_per_env=8,
    hidden_dims=(32, 32),
    critic_hidden_dims=(32, 32),
    num_updates=2,
    batch_size=32,
    num_warmup_transitions=16,
    replay_buffer_capacity=2000,
)
TINY_PPO = TrainCfg(num_steps_per_env=8, num_mini_batches=2, num_learning_epochs=2, hidden_dims=(32, 32))


def _train(go2, out, cfg, algorithm, iterations=2, resume=None):
    return train(
        go2,
        "hybrid",
        iterations=iterations,
        num_envs=4,
        num_workers=0,
        out_dir=out,
        resume=resume,
        seed=0,
        train_cfg=cfg,
        classical_factory=stand_factory,
        algorithm=algorithm,
    )


@pytest.fixture(scope="module")
def sac_run(go2, tmp_path_factory):
    return _train(go2, tmp_path_factory.mktemp("sac") / "run", TINY_SAC, "sac")


@pytest.fixture(scope="module")
def ppo_run(go2, tmp_path_factory):
    return _train(go2, tmp_path_factory.mktemp("ppo") / "run", TINY_PPO, "ppo")


def _obs(n: int, dim: int) -> torch.Tensor:
    return torch.randn(n, dim, generator=torch.Generator().manual_seed(0))


def test_sac_run_writes_a_sac_checkpoint_and_a_loadable_export(sac_run):
    assert sac_run.checkpoint.name == "model_1.pt" and sac_run.iterations == 1
    ckpt = load_checkpoint_dict(sac_run.checkpoint)  # weights only
    assert checkpoint_algorithm(ckpt) == "sac" and ckpt["num_critic_updates"] == 2 * TINY_SAC.num_updates
    assert json.loads((sac_run.out_dir / "train_cfg.json").read_text())["algorithm"]["class_name"] == "SAC"
    assert SacCfg.from_dict(json.loads((sac_run.out_dir / "sac_cfg.json").read_text())) == TINY_SAC
    obs = _obs(16, 207).numpy()
    outs = []
    for path in (sac_run.onnx, sac_run.torchscript, sac_run.checkpoint):
        policy = load_policy(path)
        assert policy.obs_dim == 207 and policy.num_actions == 12 and policy.meta.mode == "hybrid"
        outs.append(np.stack([policy(o) for o in obs]))
    assert np.all(np.isfinite(outs[0])) and np.abs(outs[0]).max() > 0  # trained: no longer the zero residual
    assert np.abs(outs[0]).max() <= 1.0  # the squash: within the action bound (hybrid: 1, the env's clip)
    for other in outs[1:]:
        np.testing.assert_allclose(other, outs[0], atol=1e-5, rtol=0)


def test_sac_resume_continues_the_iteration_count_and_state(go2, sac_run, tmp_path):
    saved = load_checkpoint_dict(sac_run.checkpoint)
    env = ResidualVecEnv(go2, 4, "hybrid", classical_factory=stand_factory)
    try:
        runner = make_runner(env, TINY_SAC, None)
        load_into_runner(runner, saved)
        assert runner.current_learning_iteration == 1
        torch.testing.assert_close(runner.alg.log_alpha, saved["log_alpha"])  # temperature and critics carried
        torch.testing.assert_close(runner.alg.critics.state_dict(), saved["critic_state_dict"])
    finally:
        env.close()
    resumed = _train(go2, tmp_path / "resumed", TINY_SAC, "sac", iterations=1, resume=sac_run.checkpoint)
    assert resumed.checkpoint.name == "model_2.pt"
    assert load_checkpoint_dict(resumed.checkpoint)["num_critic_updates"] == 3 * TINY_SAC.num_updates


def test_fresh_sac_residual_starts_at_the_classical_base(go2):
    """Zero mean rows: the deterministic residual is exactly 0, and exploration is the policy's small noise
    about it from the first step (not rsl_rl's uniform +-1 warm-up actions)."""
    env = ResidualVecEnv(go2, 8, "hybrid", classical_factory=stand_factory)
    try:
        torch.manual_seed(0)
        runner = make_runner(env, TINY_SAC, None)
        actor = runner.alg.get_policy()
        obs = env.get_observations()
        assert torch.count_nonzero(actor(obs)) == 0
        with torch.inference_mode():
            explored = runner.alg.act(obs)  # the very first action of training
        # tanh(0.2 * N(0,1)): mean |a| ~ 0.16; uniform warm-up actions would have mean |a| = 0.5.
        assert 0.0 < float(explored.abs().mean()) < 0.25
    finally:
        env.close()


def test_ppo_then_sac_carries_the_actor_and_the_iteration(go2, ppo_run, tmp_path):
    ppo = load_policy(ppo_run.onnx)
    obs = _obs(32, ppo.obs_dim)
    a_ppo = np.clip(np.stack([ppo(o) for o in obs.numpy()]), -1.0, 1.0)
    env = ResidualVecEnv(go2, 4, "hybrid", classical_factory=stand_factory)
    try:
        runner = make_runner(env, TINY_SAC, None)
        load_into_runner(runner, load_checkpoint_dict(ppo_run.checkpoint))
        assert runner.current_learning_iteration == ppo_run.iterations
        with torch.inference_mode():
            a_sac = runner.alg.get_policy()(TensorDict({"policy": obs}, batch_size=[32])).numpy()
    finally:
        env.close()
    # b tanh(u / b) = u - u^3 / (3 b^2) + ...: within the cubic term (b = 1) of PPO's action u.
    bound = np.abs(a_ppo) ** 3 / 3.0 + 1e-5
    assert np.all(np.abs(a_sac - a_ppo) <= bound) and np.abs(a_ppo).max() > 0.01
    fine = _train(go2, tmp_path / "p2s", TINY_SAC, "sac", iterations=1, resume=ppo_run.checkpoint)
    assert fine.checkpoint.name == f"model_{ppo_run.iterations + 1}.pt"


def test_exported_ppo_onnx_resumes_as_its_actor(go2, ppo_run):
    """The shipped policies keep only policy.onnx: its weights (read as data) rebuild the same actor."""
    ckpt = load_resume(ppo_run.onnx)
    assert set(ckpt) == {"actor_state_dict", "iter"} and checkpoint_algorithm(ckpt) == "ppo"
    obs = _obs(16, 207)
    env = ResidualVecEnv(go2, 2, "hybrid", classical_factory=stand_factory)
    try:
        runner = make_runner(env, TINY_PPO, None)
        load_into_runner(runner, ckpt)
        assert runner.current_learning_iteration is None  # an export has no iteration: counting starts at 0
        with torch.inference_mode():
            got = runner.alg.get_policy()(TensorDict({"policy": obs}, batch_size=[16])).numpy()
    finally:
        env.close()
    sess = ort.InferenceSession(str(ppo_run.onnx), providers=["CPUExecutionProvider"])
    expected = np.concatenate([sess.run(None, {"obs": o[None].numpy()})[0] for o in obs])
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)


def test_wrong_algorithm_inputs_are_clear_errors(go2, sac_run, ppo_run, tmp_path):
    with pytest.raises(PolicyLoadError, match=r"SAC checkpoint.*--algorithm sac"):
        _train(go2, tmp_path / "a", TINY_PPO, "ppo", iterations=1, resume=sac_run.checkpoint)
    with pytest.raises(PolicyLoadError, match=r"not a PPO actor.*tanh"):
        onnx_actor_checkpoint(sac_run.onnx)
    with pytest.raises(ValueError, match="unknown algorithm 'ddpg'; available algorithms: ppo, sac"):
        _train(go2, tmp_path / "b", TINY_SAC, "ddpg")
    with pytest.raises(ValueError, match="takes a SacCfg"):
        _train(go2, tmp_path / "c", TINY_PPO, "sac")
    with pytest.raises(PolicyLoadError, match="hidden_dims must be the same"):
        _train(go2, tmp_path / "d", SacCfg(hidden_dims=(16, 16)), "sac", iterations=1, resume=ppo_run.checkpoint)
    assert TRAIN_ALGORITHMS == ALGORITHMS
    assert default_train_cfg_dict("hybrid", "sac")["algorithm"]["class_name"] == "SAC"


def test_cli_algorithm_errors_are_one_line(sac_run, tmp_path, capsys):
    assert main(["train", "go2", "--algorithm", "ddpg", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'ddpg'" in err and "ppo" in err and "sac" in err
    assert main(["train", "go2", "--out", str(tmp_path / "y"), "--resume", str(sac_run.checkpoint)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hwbc: error:") and "--algorithm sac" in err and len(err.splitlines()) == 1
    bad = tmp_path / "bad.json"
    bad.write_text('{"clip_param": 0.2}')  # a PPO key
    assert main(["train", "go2", "--algorithm", "sac", "--train-cfg", str(bad), "--out", str(tmp_path / "z")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--algorithm sac" in err and "clip_param" in err and len(err.splitlines()) == 1


def test_sac_export_runs_in_the_hybrid_controller(sac_run, tmp_path):
    out = tmp_path / "run.json"
    cmd = ["run", "go2", "--controller", "hybrid", "--policy", str(sac_run.onnx), "--state", "truth"]
    assert main([*cmd, "--duration", "0.2", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert not result["fell"]


def test_ended_episodes_report_their_final_observation(go2):
    """SAC bootstraps from an ended episode's last observation: extras["final_obs"], before the reset."""
    env = ResidualVecEnv(go2, 2, "hybrid", classical_factory=stand_factory)
    try:
        zero = torch.zeros(2, env.num_actions)
        _, _, dones, extras = env.step(zero)
        assert not dones.any() and "final_obs" not in extras
        env.episode_length_buf = torch.tensor([env.max_episode_length - 1, 0])  # env 0 times out next step
        before = env.get_observations().clone()
        obs, _, dones, extras = env.step(zero)
        assert dones.tolist() == [1, 0] and bool(extras["time_outs"][0])
        final = extras["final_obs"]
        torch.testing.assert_close(final["policy"][1], obs["policy"][1])  # not ended: its current observation
        torch.testing.assert_close(final["critic"][1], obs["critic"][1])
        # Ended: the last step's observation (newest history slot moved on from `before`), not the reset one.
        assert not torch.equal(final["policy"][0], obs["policy"][0])
        assert not torch.equal(final["policy"][0], before["policy"][0])
        for name in ("projected_gravity", "joint_pos_rel"):  # one step on: the newest slot is now one back
            torch.testing.assert_close(
                env.obs_term(final, "policy", name, 1)[0], env.obs_term(before, "policy", name, 0)[0]
            )
        assert torch.isfinite(final["policy"]).all() and torch.isfinite(final["critic"]).all()
    finally:
        env.close()


def test_export_of_a_sac_checkpoint_matches_the_end_of_training_export(sac_run, tmp_path):
    """``hwbc export`` of a SAC checkpoint reads the run's sac_cfg.json: the same actor as train()'s export."""
    onnx_path, _ = export_checkpoint(sac_run.checkpoint, tmp_path / "again")
    obs = _obs(8, 207).numpy()
    a, b = load_policy(sac_run.onnx), load_policy(onnx_path)
    np.testing.assert_allclose(np.stack([b(o) for o in obs]), np.stack([a(o) for o in obs]), atol=1e-6, rtol=0)
