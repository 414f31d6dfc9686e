"""The batched state estimator (estimation.batched) against the per-robot one (estimation.StateEstimator).

Closed loop: vec-env workers' environments (pure_rl, realistic sensors, per-episode observation noise,
different seeds, resets mid-episode) whose actions feed back the estimated joint velocities; every
filter update of the batch is shadowed by one :class:`StateEstimator` per environment on the same
readings. The exact path must be bit for bit the per-robot filter, the fast (masked) path equal to
1e-10; the environments' rollouts must not depend on how the estimators are batched.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from estimation import StateEstimator
from estimation.batched import BatchedStateEstimator
from rl_residual.config import EnvCfg
from rl_residual.vec_env import ResidualVecEnv
from robots.sensors import Sensors, sample_batch

N_ENVS = 3


def _feedback_actions(env: ResidualVecEnv, k: int, gen: torch.Generator) -> torch.Tensor:
    """Actions that read the estimate (damping on the estimated joint velocities), plus noise."""
    qd = torch.tensor(np.array([c.measured_state(c.observe()).qd_joints for c in env._local.cores]))
    return (0.4 * (torch.rand(env.num_envs, env.num_actions, generator=gen) - 0.5) - 0.02 * qd).float()


def _shadowed_rollout(robot: str, exact: bool, steps: int, reset_every: int) -> dict[str, float]:
    """Steps a vec env with a shared estimator batch and a reference StateEstimator per environment fed
    the same readings; returns the largest differences seen (state, covariance, base p/v, counters)."""
    cfg = EnvCfg(episode_length_s=1.2)  # episodes end inside the run: resets of some envs mid-run
    env = ResidualVecEnv(robot, N_ENVS, "pure_rl", cfg=cfg, num_workers=0, seed=7)
    batch: BatchedStateEstimator = env._local.estimator
    assert batch is not None and batch.n == N_ENVS
    batch.exact = exact
    refs: list[StateEstimator | None] = [None] * N_ENVS
    worst = {"x": 0.0, "P": 0.0, "pv": 0.0, "counters": 0.0, "updates": 0, "resets": 0, "gated": 0}
    reset0, update0 = batch.reset, batch.update

    def compare(i: int) -> None:
        ref = refs[i]
        for key, a, b in (("x", batch.x[i], ref.kf.x), ("P", batch.P[i], ref.kf.P)):
            worst[key] = max(worst[key], float(np.max(np.abs(a - b))))
        p, v = batch.base_position_velocity(i)
        pr, vr = ref.base_position_velocity()
        worst["pv"] = max(worst["pv"], float(np.max(np.abs(np.r_[p - pr, v - vr]))))
        if vars(batch.counters[i]) != vars(ref.counters):
            worst["counters"] += 1

    def reset(i: int, reading, p_xy=None) -> None:
        reset0(i, reading, p_xy)
        refs[i] = StateEstimator(batch.robot, batch.sample_dt)
        refs[i].reset(reading, p_xy)
        worst["resets"] += 1
        compare(i)

    def update(readings, *args, **kwargs) -> None:
        update0(readings, *args, **kwargs)
        for i, r in enumerate(readings):
            if r is not None:
                refs[i].update(r)
                compare(i)
                worst["updates"] += 1

    batch.reset, batch.update = reset, update
    env.reset()
    gen = torch.Generator().manual_seed(3)
    for k in range(steps):
        if k and k % reset_every == 0:
            env._local.cores[k % N_ENVS].reset()  # a reset mid-episode, out of step with the others
        env.step(_feedback_actions(env, k, gen))
    worst["gated"] = int(batch.gated_points.sum())
    env.close()
    return worst


@pytest.mark.parametrize("robot", ["go2", "g1"])
@pytest.mark.parametrize("exact", [True, False])
def test_batched_estimator_equals_per_robot(robot: str, exact: bool) -> None:
    worst = _shadowed_rollout(robot, exact, steps=70, reset_every=25)
    # Every env was updated at every physics step but the one after each reset (the 2 ms delay).
    assert worst["updates"] > 0.9 * 70 * 10 * N_ENVS
    assert worst["resets"] >= N_ENVS + 2  # the first ones, the forced ones and the episode ends
    assert worst["gated"] > 0  # the gate's branches ran (impacts of a random policy)
    assert worst["counters"] == 0
    if exact:
        assert worst["x"] == 0.0 and worst["P"] == 0.0 and worst["pv"] == 0.0, worst
    else:
        assert worst["x"] <= 1e-10 and worst["P"] <= 1e-10 and worst["pv"] <= 1e-10, worst


def _rollout(robot: str, **kw) -> np.ndarray:
    env = ResidualVecEnv(robot, N_ENVS, "pure_rl", cfg=EnvCfg(episode_length_s=0.6), num_workers=0, seed=2, **kw)
    env.reset()
    gen = torch.Generator().manual_seed(5)
    out = []
    for _ in range(40):
        obs, rew, done, _ = env.step(torch.rand(N_ENVS, env.num_actions, generator=gen) - 0.5)
        out.append(torch.cat([obs["policy"], obs["critic"], rew[:, None], done[:, None].float()], 1).numpy())
    env.close()
    return np.array(out)


def test_exact_batch_rollout_is_bit_identical_to_per_env_filters(monkeypatch: pytest.MonkeyPatch) -> None:
    """The vec env with its estimators batched (exact path) steps exactly as one filter per env."""
    per_env = _rollout("go2", batch_estimator=False)
    init = BatchedStateEstimator.__init__

    def exact_init(self, *args, **kwargs) -> None:
        init(self, *args, **{**kwargs, "exact": True})

    monkeypatch.setattr(BatchedStateEstimator, "__init__", exact_init)
    np.testing.assert_array_equal(_rollout("go2", batch_estimator=True), per_env)


def test_fast_batch_rollout_matches_per_env_filters() -> None:
    """pure_rl: the estimate feeds only the observations, so the fast path's rounding stays at rounding."""
    per_env = _rollout("go2", batch_estimator=False)
    fast = _rollout("go2", batch_estimator=True)
    np.testing.assert_allclose(fast, per_env, rtol=0, atol=1e-5)  # float32 observations


def test_sensor_noise_is_one_draw_per_sample() -> None:
    """Sensors draw a sample's white noise in one call: the same numbers as a call per channel."""
    from robots import load_robot
    from robots.plant import Perturbations, Plant
    from robots.sensors import sensor_model

    go2 = load_robot("go2")
    plant = Plant(go2)
    plant.reset(Perturbations(obs_noise=1.0))
    sensors = Sensors(go2, plant.model, sensor_model("go2"), np.random.default_rng(4), obs_noise=1.0)
    scales, where = sensors._noise
    assert list(where) == [
        "gyro_bias", "acc_bias", "gyro", "acc", "orientation", "scenario_gyro", "scenario_tilt", "qd",
        "scenario_q", "scenario_qd", "foot_force",
    ]  # fmt: skip
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    one = rng_a.standard_normal(scales.size) * scales
    per_channel = np.concatenate([rng_b.normal(0.0, scales[s.start], s.stop - s.start) for s in where.values()])
    np.testing.assert_array_equal(one, per_channel)


def test_lower_sensor_rate_option() -> None:
    """``EnvCfg.sensor_rate_hz``: the sensors (and the filter) sample every k-th physics step."""
    with pytest.raises(ValueError, match="sensor_rate_hz"):
        EnvCfg(sensor_rate_hz=0.0)
    env = ResidualVecEnv("go2", 2, "pure_rl", cfg=EnvCfg(sensor_rate_hz=100.0), num_workers=0, seed=1)
    env.reset()
    batch = env._local.estimator
    assert batch.sample_dt == pytest.approx(0.01) and env._local.cores[0].state_source.sensors.every == 5
    for _ in range(10):  # 0.2 s: 20 readings per env, less the delay line's
        env.step(torch.zeros(2, env.num_actions))
    assert all(c.readings == 20 for c in batch.counters), [c.readings for c in batch.counters]
    assert np.all(np.isfinite(batch.x)) and np.all(np.linalg.eigvalsh(batch.P) > 0)
    env.close()


@pytest.mark.parametrize("robot", ["go2", "g1"])
def test_stacked_readings_update_is_bit_identical(robot: str) -> None:
    """``sample_batch``'s stacked rows are its readings' fields, and the batch update that reads them
    (what the vec env's shared estimator does behind the sensors' one-sample delay) is bit for bit the
    update that stacks the readings itself, robots in any order."""
    env = ResidualVecEnv(robot, 4, "pure_rl", num_workers=0, seed=5)
    gen = torch.Generator().manual_seed(2)
    for k in range(6):
        env.step(_feedback_actions(env, k, gen))
    cores = env._local.cores
    batch: BatchedStateEstimator = env._local.estimator
    twin = BatchedStateEstimator(batch.robot, batch.n, batch.sample_dt, batch.config, exact=False)
    for name, value in vars(batch).items():  # the filter's state (arrays, counters, last readings)
        if isinstance(value, np.ndarray | list):
            setattr(twin, name, copy.deepcopy(value))
    order = [2, 0, 3, 1]  # the due sources out of slot order
    for _ in range(5):
        for c in cores:
            c.plant.step()
        sampled = sample_batch([cores[i].state_source.sensors for i in order], [cores[i].plant.data for i in order])
        for j, r in enumerate(sampled.readings):
            for name in ("gyro_body", "acc_body", "quat_imu_wxyz", "q_joints", "qd_joints", "point_contact"):
                assert np.array_equal(getattr(sampled, name)[j], getattr(r, name))
            assert sampled.t[j] == r.t
        readings = [None] * batch.n
        for j, i in enumerate(order):
            readings[i] = sampled.readings[j]
        batch.update(readings, stacked=sampled, rows=np.argsort(order))
        twin.update(readings)
        assert np.array_equal(batch.x, twin.x) and np.array_equal(batch.P, twin.P)
        assert [vars(c) for c in batch.counters] == [vars(c) for c in twin.counters]
    env.close()
