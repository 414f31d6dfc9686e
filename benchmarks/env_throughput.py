"""Residual-RL environment throughput: env steps/s (50 Hz policy steps, 10 physics substeps each).

python benchmarks/env_throughput.py [--robots go2 g1] [--modes MODE ...] [--other-modes MODE ...]
    [--num-envs 16] [--steps 150] [--max-seconds 5] [--workers 1 2] [--json out.json]

Modes, each with 1 and 2 worker processes (``--workers``):

* ``hybrid``: the classical controller of ``hwbc train``'s default base (``rl_classical_factory``;
  Go2: WBC 100 Hz, MPC 33 Hz) + residual + actuator law + physics + observations/reward, actions
  from an rsl_rl-sized actor MLP (512, 256, 128) in the main process.
* ``hybrid_full_rate``: the same on the full-rate ``classical`` base (``full_rate_classical_factory``:
  Go2 WBC 250 Hz, MPC 42 Hz), the one the shipped policies use.
* ``hybrid_full_rate_unbatched``: the same with each env's classical controller called on its own
  (``batch_classical=False``); ``hybrid*`` modes otherwise step a worker's controllers together
  (:class:`wbc.batched.BatchedClassicalController`, the same results). Not in the default modes.
* ``hybrid_stand``: hybrid on ``wbc.StandController`` (50 Hz): the environment's own cost without MPC/QP.
* ``pure_rl``: PD to nominal + action, no classical controller.
* ``physics_only``: the same substeps of ``mj_step`` with the actuator law on a fixed PD command:
  no controller, no observation, no reward, no policy (the ceiling).

The first robot of ``--robots`` runs ``--modes`` (default: all) and its keys are unsuffixed; every
other robot runs ``--other-modes`` (default: ``hybrid_full_rate physics_only``) with keys suffixed
``_<robot>`` (``hybrid_full_rate_steps_per_s_g1``). The JSON holds ``<mode>_steps_per_s`` (best
worker count), ``<mode>_best_workers``, ``<mode>_parts_us`` and, per run, the CPU time per env step
[us], summed over the workers: ``physics_us`` (mj_step), ``estimator_us`` (the sensors and the state
estimator of ``EnvCfg.state = "estimated"``, the default: a worker's filters stepped as one batch),
``classical_us`` (classical controller and
its state), ``actuator_us`` (residual, latency buffer, actuator law, pushes), ``obs_reward_us``,
``policy_us`` (actor inference in the main process, amortised over the envs) and ``overhead_us``
(worker time not spent in those parts: IPC, waiting, batching); ``wall_us`` is the wall time per env
step (1e6 / steps_per_s) and ``cpu_us`` the CPU time of the main process and the workers together
per env step (``/proc``), the figure to compare when other jobs share the cores.
``<mode>_estimator_share`` is ``estimator_us`` over the sum of the worker-side parts of the best run.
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

from rl_residual.core import (
    ClassicalFactory,
    default_classical_factory,
    factory_name,
    full_rate_classical_factory,
    stand_factory,
)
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
    batch_classical: bool = True,
) -> dict:
    """Env steps/s of one mode and worker count (``steps`` steps or ``max_seconds``), with the per-part split."""
    env = ResidualVecEnv(
        robot_name, num_envs, mode, num_workers=num_workers, classical_factory=factory, seed=0,
        batch_classical=batch_classical,
    )  # fmt: skip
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
        pids = [os.getpid(), *(proc.pid for proc in env._procs)]
        cpu0 = _cpu_seconds(pids)
        t0 = time.perf_counter()
        done = 0
        while done < steps and (done < 5 or time.perf_counter() - t0 < max_seconds):
            t1 = time.perf_counter()
            actions = actor(obs["policy"])
            t_policy += time.perf_counter() - t1
            obs, *_ = env.step(actions)
            done += 1
        wall = time.perf_counter() - t0
        cpu1 = _cpu_seconds(pids)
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
        "robot": robot_name,
        "num_envs": num_envs,
        "num_workers": num_workers,
        "timed_steps": done,
        "envs_per_worker": list(split_envs(num_envs, num_workers)),
        "steps_per_s": n / wall,
        "wall_us": wall / n * 1e6,
        **per_env,
        "policy_us": t_policy / n * 1e6,
        # CPU time of the main process and the workers per env step (None off Linux): unlike the wall
        # time it hardly moves when other jobs share the cores.
        "cpu_us": None if cpu0 is None or cpu1 is None else (cpu1 - cpu0) / n * 1e6,
        "overhead_us": max(0.0, wall - busy - t_policy) / n * 1e6 * workers,
        "classical": classical if mode == "hybrid" else None,
    }


def _cpu_seconds(pids: list[int]) -> float | None:
    """User + system CPU seconds consumed so far by the processes ``pids`` (``/proc``; None elsewhere)."""
    try:
        tick = os.sysconf("SC_CLK_TCK")
        total = 0
        for pid in pids:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15 of proc(5))
        return total / tick
    except (OSError, ValueError, IndexError):
        return None


def _physics_chunk(args: tuple[str, int, int, int]) -> tuple[float, float]:
    """Wall and CPU seconds for ``n_envs`` scenes x ``steps`` env steps x ``substeps`` of mj_step + actuator law."""
    robot_name, n_envs, steps, substeps = args
    robot = load_robot(robot_name)
    controller = stand_factory(robot)
    models = [robot.mj_model for _ in range(n_envs)]
    datas = [robot.make_mj_data() for _ in range(n_envs)]
    from robots.sim import Simulator

    cmd = controller.compute(Simulator(robot, controller).observe(), 0.0)  # one fixed PD command
    qi, vi, ci, tau_max = robot.mj_qpos_idx, robot.mj_qvel_idx, robot.mj_ctrl_idx, robot.limits.tau_max
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        for m, d in zip(models, datas):
            for _ in range(substeps):
                d.ctrl[ci] = apply_actuator_law(cmd, d.qpos[qi], d.qvel[vi], tau_max)
                mujoco.mj_step(m, d)
    return time.perf_counter() - t0, time.process_time() - c0


def bench_physics(robot_name: str, num_envs: int, num_workers: int, steps: int, substeps: int) -> dict:
    chunks = [(robot_name, n, steps, substeps) for n in split_envs(num_envs, num_workers)]
    with mp.get_context("fork").Pool(len(chunks)) as pool:
        pool.map(_physics_chunk, [(robot_name, 1, 2, substeps)] * len(chunks))  # warm-up the workers
        t0 = time.perf_counter()
        busy, cpu = zip(*pool.map(_physics_chunk, chunks))
        wall = time.perf_counter() - t0
    n = num_envs * steps
    return {
        "mode": "physics_only",
        "robot": robot_name,
        "num_envs": num_envs,
        "num_workers": num_workers,
        "steps_per_s": n / wall,
        "physics_us": sum(busy) / n * 1e6,
        "cpu_us": sum(cpu) / n * 1e6,
    }


#: The benchmark modes (see the module docstring).
MODES = ("hybrid", "hybrid_full_rate", "hybrid_stand", "pure_rl", "physics_only")
#: Modes run only when named (``--modes`` / ``--other-modes``).
EXTRA_MODES = ("hybrid_full_rate_unbatched",)


def mode_factory(label: str) -> ClassicalFactory | None:
    """The classical factory of a benchmark mode (None: no classical controller)."""
    return {
        "hybrid": default_classical_factory(),
        "hybrid_full_rate": full_rate_classical_factory,
        "hybrid_full_rate_unbatched": full_rate_classical_factory,
        "hybrid_stand": stand_factory,
    }.get(label)


def run_mode(robot: str, label: str, args: argparse.Namespace, workers: int) -> dict:
    """One benchmark run of mode ``label`` on ``robot`` with ``workers`` worker processes."""
    if label == "physics_only":
        decimation = int(round(0.02 / load_robot(robot).dt))
        return bench_physics(robot, args.num_envs, workers, args.steps, decimation)
    mode = "hybrid" if label.startswith("hybrid") else label
    return bench_env(
        robot, mode, args.num_envs, workers, args.steps, args.max_seconds, mode_factory(label), label,
        batch_classical=not label.endswith("_unbatched"),
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--robots", nargs="+", default=["go2", "g1"], help="the first gets --modes, the others --other-modes"
    )
    parser.add_argument("--robot", default=None, help="shorthand for --robots ROBOT (one robot, all --modes)")
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES + EXTRA_MODES)
    parser.add_argument(
        "--other-modes", nargs="+", default=["hybrid_full_rate", "physics_only"], choices=MODES + EXTRA_MODES
    )
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=150, help="timed env steps per run (at most)")
    parser.add_argument("--max-seconds", type=float, default=5.0, help="time box of one run [s]")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args()
    robots = [args.robot] if args.robot else args.robots
    for name in robots:
        try:
            load_robot(name)
        except Exception as e:  # unknown robot name: one line, non-zero exit
            parser.error(f"--robots: {e}")
    if args.num_envs < 1 or args.steps < 1 or min(args.workers) < 1:
        parser.error("--num-envs, --steps and --workers must be >= 1")

    torch.set_num_threads(1)  # the workers use the other cores
    factory = default_classical_factory()
    print(
        f"hybrid uses {factory_name(factory)}, hybrid_full_rate {factory_name(full_rate_classical_factory)}, "
        "hybrid_stand wbc.StandController (50 Hz): the env's own cost"
    )
    runs = []
    plan = [(robots[0], m) for m in args.modes] + [(r, m) for r in robots[1:] for m in args.other_modes]
    for w in args.workers:
        for robot, label in plan:
            runs.append(run_mode(robot, label, args, w))
    first = robots[0]
    result: dict = {
        "robot": first,
        "robots": robots,
        "policy_hz": 50,
        "substeps": int(round(0.02 / load_robot(first).dt)),
        "num_envs": args.num_envs,
        "classical": factory_name(factory),
        "cpu_count": mp.cpu_count(),
        "platform": platform.platform(),
        "runs": runs,
    }
    cols = (
        "physics_us",
        "estimator_us",
        "classical_us",
        "actuator_us",
        "obs_reward_us",
        "policy_us",
        "overhead_us",
        "cpu_us",
    )
    print(
        f"{'robot':>5} {'mode':>16} {'workers':>7} {'steps/s':>9} "
        + " ".join(f"{c[:-3]:>11}" for c in cols)
        + "  (us/env step)"
    )
    for r in runs:
        print(
            f"{r['robot']:>5} {r['mode']:>16} {r['num_workers']:>7} {r['steps_per_s']:>9.0f} "
            + " ".join(f"{r.get(c) or 0.0:>11.1f}" for c in cols)
        )
    for robot, label in plan:
        best = max((r for r in runs if r["mode"] == label and r["robot"] == robot), key=lambda r: r["steps_per_s"])
        suffix = "" if robot == first else f"_{robot}"
        result[f"{label}_steps_per_s{suffix}"] = best["steps_per_s"]
        result[f"{label}_best_workers{suffix}"] = best["num_workers"]
        result[f"{label}_parts_us{suffix}"] = {k: v for k, v in best.items() if k.endswith("_us")}
        side = sum(
            best.get(k) or 0.0 for k in ("physics_us", "estimator_us", "classical_us", "actuator_us", "obs_reward_us")
        )
        result[f"{label}_estimator_share{suffix}"] = (best.get("estimator_us") or 0.0) / side if side else None
        print(f"{label}{suffix}: {best['steps_per_s']:.0f} env steps/s (best: {best['num_workers']} workers)")
    if args.json:
        atomic_write_json(args.json, result)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
