"""Residual-RL environment throughput: env steps/s (50 Hz policy steps, 10 physics substeps each).

python benchmarks/env_throughput.py [--robot go2] [--num-envs 16] [--steps 150] [--workers 1 2] [--json out.json]

Measured, each with 1 and 2 worker processes:

* ``hybrid``: classical controller + residual + actuator law + physics + observations/reward,
  actions from an rsl_rl-sized actor MLP (512, 256, 128) in the main process.
* ``pure_rl``: PD to nominal + action, no classical controller.
* ``physics_only``: the same substeps of ``mj_step`` with the actuator law on a fixed PD command:
  no controller, no observation, no reward, no policy (the ceiling).

The JSON holds ``<mode>_steps_per_s`` (best worker count), ``<mode>_parts_us`` and, per run, the
CPU time per env step [us], summed over the workers: ``physics_us`` (mj_step), ``classical_us``
(classical controller and its state), ``actuator_us`` (residual, latency buffer, actuator law,
pushes), ``obs_reward_us``, ``policy_us`` (actor inference in the main process, amortised over the
envs) and ``overhead_us`` (worker time not spent in those parts: IPC, waiting, batching); ``wall_us``
is the wall time per env step (1e6 / steps_per_s). ``hybrid_stand`` (when ClassicalController
exists) is hybrid on ``wbc.StandController``: the environment's own cost without MPC/QP.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import time

# Small matrices: threaded BLAS/OpenMP only oversubscribes the cores the worker processes need.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import mujoco
import numpy as np
import torch

from rl_residual.core import ClassicalFactory, default_classical_factory, factory_name, stand_factory
from rl_residual.vec_env import ResidualVecEnv, split_envs
from robots import apply_actuator_law, load_robot
from robots.io import atomic_write_json


def bench_env(
    robot_name: str,
    mode: str,
    num_envs: int,
    num_workers: int,
    steps: int,
    max_seconds: float,
    factory: ClassicalFactory | None = None,
    label: str | None = None,
) -> dict:
    """Env steps/s of one mode and worker count (``steps`` steps or ``max_seconds``), with the per-part split."""
    env = ResidualVecEnv(robot_name, num_envs, mode, num_workers=num_workers, classical_factory=factory, seed=0)
    obs_dim = env.obs_dims["policy"]
    actor = torch.nn.Sequential(
        torch.nn.Linear(obs_dim, 512),
        torch.nn.ELU(),
        torch.nn.Linear(512, 256),
        torch.nn.ELU(),
        torch.nn.Linear(256, 128),
        torch.nn.ELU(),
        torch.nn.Linear(128, env.num_actions),
    )
    torch.nn.init.zeros_(actor[-1].weight)  # zero residual: the robot keeps standing
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(3):  # warm-up
            obs, *_ = env.step(actor(obs["policy"]))
        env.reset_timing()
        t_policy = 0.0
        t0 = time.perf_counter()
        done = 0
        while done < steps and (done < 5 or time.perf_counter() - t0 < max_seconds):
            t1 = time.perf_counter()
            actions = actor(obs["policy"])
            t_policy += time.perf_counter() - t1
            obs, *_ = env.step(actions)
            done += 1
        wall = time.perf_counter() - t0
    parts = env.timing()
    classical = env.classical_name
    env.close()
    n = num_envs * done
    workers = max(1, num_workers)
    per_env = {k.removesuffix("_s") + "_us": v / n * 1e6 for k, v in parts.items()}
    # Worker time runs in parallel: per worker, the env-side parts take sum(parts)/workers of the wall.
    busy = sum(parts.values()) / workers
    return {
        "mode": label or mode,
        "num_envs": num_envs,
        "num_workers": num_workers,
        "timed_steps": done,
        "envs_per_worker": list(split_envs(num_envs, num_workers)),
        "steps_per_s": n / wall,
        "wall_us": wall / n * 1e6,
        **per_env,
        "policy_us": t_policy / n * 1e6,
        "overhead_us": max(0.0, wall - busy - t_policy) / n * 1e6 * workers,
        "classical": classical if mode == "hybrid" else None,
    }


def _physics_chunk(args: tuple[str, int, int, int]) -> float:
    """Seconds for ``n_envs`` scenes x ``steps`` env steps x ``substeps`` of mj_step + actuator law."""
    robot_name, n_envs, steps, substeps = args
    robot = load_robot(robot_name)
    controller = stand_factory(robot)
    models = [robot.mj_model for _ in range(n_envs)]
    datas = [robot.make_mj_data() for _ in range(n_envs)]
    from robots.sim import Simulator

    cmd = controller.compute(Simulator(robot, controller).observe(), 0.0)  # one fixed PD command
    qi, vi, ci, tau_max = robot.mj_qpos_idx, robot.mj_qvel_idx, robot.mj_ctrl_idx, robot.limits.tau_max
    t0 = time.perf_counter()
    for _ in range(steps):
        for m, d in zip(models, datas):
            for _ in range(substeps):
                d.ctrl[ci] = apply_actuator_law(cmd, d.qpos[qi], d.qvel[vi], tau_max)
                mujoco.mj_step(m, d)
    return time.perf_counter() - t0


def bench_physics(robot_name: str, num_envs: int, num_workers: int, steps: int, substeps: int) -> dict:
    chunks = [(robot_name, n, steps, substeps) for n in split_envs(num_envs, num_workers)]
    with mp.get_context("fork").Pool(len(chunks)) as pool:
        pool.map(_physics_chunk, [(robot_name, 1, 2, substeps)] * len(chunks))  # warm-up the workers
        t0 = time.perf_counter()
        busy = pool.map(_physics_chunk, chunks)
        wall = time.perf_counter() - t0
    n = num_envs * steps
    return {
        "mode": "physics_only",
        "num_envs": num_envs,
        "num_workers": num_workers,
        "steps_per_s": n / wall,
        "physics_us": sum(busy) / n * 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=150, help="timed env steps per run (at most)")
    parser.add_argument("--max-seconds", type=float, default=5.0, help="time box of one run [s]")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args()

    torch.set_num_threads(1)  # the workers use the other cores
    factory = default_classical_factory()
    fallback = factory is stand_factory
    if fallback:
        print(
            "NOTE: wbc.ClassicalController not found: hybrid uses wbc.StandController (50 Hz) as classical controller"
        )
    else:
        print(f"hybrid uses {factory_name(factory)}; hybrid_stand uses wbc.StandController (50 Hz): the env's own cost")
    robot = load_robot(args.robot)
    decimation = int(round(0.02 / robot.dt))
    runs = []
    modes = [("hybrid", factory), ("pure_rl", None)]
    if not fallback:
        modes.insert(1, ("hybrid_stand", stand_factory))
    for w in args.workers:
        for label, fac in modes:
            mode = "hybrid" if label.startswith("hybrid") else label
            runs.append(bench_env(args.robot, mode, args.num_envs, w, args.steps, args.max_seconds, fac, label))
        runs.append(bench_physics(args.robot, args.num_envs, w, args.steps, decimation))
    result: dict = {
        "robot": args.robot,
        "policy_hz": 50,
        "substeps": decimation,
        "classical": factory_name(factory),
        "classical_is_stand_fallback": fallback,
        "cpu_count": mp.cpu_count(),
        "platform": platform.platform(),
        "runs": runs,
    }
    cols = ("physics_us", "classical_us", "actuator_us", "obs_reward_us", "policy_us", "overhead_us")
    print(f"{'mode':>13} {'workers':>7} {'steps/s':>9} " + " ".join(f"{c[:-3]:>11}" for c in cols) + "  (us/env step)")
    for r in runs:
        print(
            f"{r['mode']:>13} {r['num_workers']:>7} {r['steps_per_s']:>9.0f} "
            + " ".join(f"{r.get(c, 0.0):>11.1f}" for c in cols)
        )
    for mode in sorted({r["mode"] for r in runs}):
        best = max((r for r in runs if r["mode"] == mode), key=lambda r: r["steps_per_s"])
        result[f"{mode}_steps_per_s"] = best["steps_per_s"]
        result[f"{mode}_best_workers"] = best["num_workers"]
        result[f"{mode}_parts_us"] = {k: v for k, v in best.items() if k.endswith("_us")}
        print(f"{mode}: {best['steps_per_s']:.0f} env steps/s (best: {best['num_workers']} workers)")
    if args.json:
        atomic_write_json(args.json, result)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
