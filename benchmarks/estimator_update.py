"""Cost of one state-estimator update per robot: the batched fast path, its Pinocchio-kinematics variant,
the exact path and one StateEstimator per robot, on the same recorded readings, in one process.

python benchmarks/estimator_update.py [--robot go2|g1] [--envs 16] [--env-steps 8] [--repeats 10]
    [--json out.json]

The readings are recorded from a ``pure_rl`` :class:`rl_residual.vec_env.ResidualVecEnv` (realistic
sensors, zero actions, ``--envs`` environments, ``--env-steps`` policy steps of 10 physics steps: one
reading per environment per physics step). Each variant starts from the same first readings and runs
the same sequence of :meth:`BatchedStateEstimator.update` calls (per robot for the per-robot filters);
the variants are alternated ``--repeats`` times and each figure is the lowest thread CPU time [us] per
robot per update (``time.thread_time``: other jobs on the cores hardly move it). The largest
difference of each variant's final state from the per-robot filters' is printed beside it.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import torch

from estimation import StateEstimator
from estimation.batched import BatchedStateEstimator
from rl_residual.vec_env import ResidualVecEnv
from robots import load_robot
from robots.io import atomic_write_json
from robots.sensors import SensorReading

VARIANTS = ("fast", "fast_pinocchio_kinematics", "exact", "per_robot")


def record(robot_name: str, n_envs: int, env_steps: int) -> tuple[float, list[list[SensorReading | None]]]:
    """The sample period [s] and the readings (one list of ``n_envs`` per update) of a pure_rl vec env."""
    env = ResidualVecEnv(robot_name, n_envs, "pure_rl", num_workers=0, seed=0)
    batch = env._local.estimator
    if batch is None:
        raise SystemExit("the environment has no batched estimator (EnvCfg.state must be 'estimated')")
    readings: list[list[SensorReading | None]] = []
    update = batch.update

    def recording(rs: list[SensorReading | None], *args, **kwargs) -> None:
        readings.append(list(rs))
        update(rs, *args, **kwargs)  # the stacked rows of the env's readings, when it passes them

    batch.update = recording
    actions = torch.zeros(n_envs, env.num_actions)
    for _ in range(env_steps):
        env.step(actions)
    env.close()
    return batch.sample_dt, [rs for rs in readings if all(r is not None for r in rs)]


def run(variant: str, robot_name: str, sample_dt: float, readings: list) -> tuple[float, np.ndarray]:
    """Thread CPU time per robot per update [us] and the final (n, n_state) filter states."""
    robot = load_robot(robot_name)
    n = len(readings[0])
    if variant == "per_robot":
        filters = [StateEstimator(robot, sample_dt) for _ in range(n)]
        for f, r in zip(filters, readings[0], strict=True):
            f.reset(r)
        t0 = time.thread_time()
        for rs in readings[1:]:
            for f, r in zip(filters, rs, strict=True):
                f.update(r)
        t = time.thread_time() - t0
        x = np.array([f.kf.x for f in filters])
    else:
        batch = BatchedStateEstimator(robot, n, sample_dt, exact=variant == "exact")
        batch.numpy_kinematics = variant != "fast_pinocchio_kinematics"
        for i, r in enumerate(readings[0]):
            batch.reset(i, r)
        t0 = time.thread_time()
        for rs in readings[1:]:
            batch.update(rs)
        t = time.thread_time() - t0
        x = batch.x.copy()
    return t / ((len(readings) - 1) * n) * 1e6, x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--env-steps", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.envs < 1 or args.env_steps < 1 or args.repeats < 1:
        raise SystemExit("--envs, --env-steps and --repeats must be >= 1")
    sample_dt, readings = record(args.robot, args.envs, args.env_steps)
    if len(readings) < 2:
        raise SystemExit("too few complete updates recorded; raise --env-steps")
    times: dict[str, list[float]] = {v: [] for v in VARIANTS}
    states: dict[str, np.ndarray] = {}
    for _ in range(args.repeats):
        for v in VARIANTS:
            t, x = run(v, args.robot, sample_dt, readings)
            times[v].append(t)
            states[v] = x
    ref = states["per_robot"]
    out = {
        "robot": args.robot,
        "robots": args.envs,
        "updates": len(readings) - 1,
        "us_per_robot_update": {v: min(ts) for v, ts in times.items()},
        "max_abs_state_diff_vs_per_robot": {v: float(np.max(np.abs(states[v] - ref))) for v in VARIANTS},
    }
    print(
        f"{args.robot}: {args.envs} robots, {out['updates']} updates, "
        f"thread CPU us per robot per update (lowest of {args.repeats})"
    )
    for v in VARIANTS:
        us, diff = out["us_per_robot_update"][v], out["max_abs_state_diff_vs_per_robot"][v]
        print(f"  {v:>28} {us:8.1f}   max |x - per_robot| {diff:.1e}")
    if args.json:
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
