"""A/B: Go2 ``pure_rl`` env steps/s with and without the state estimator (``EnvCfg.estimator``).

python examples/train/go2_pure_rl_estimator_ab.py [--num-envs 32] [--steps 60] [--reps 3] [--workers 1 2]
    [--env-cfg examples/train/go2_pure_rl_stage1.json] [--json out.json]

The same env config with ``estimator`` true (the sensors at 500 Hz and the Kalman filter, a worker's
filters as one batch) and false (:mod:`rl_residual.sensor_state`: one sensor reading per policy step, no
filter), alternated ``--reps`` times per worker count in one process, so that both see the same load
of a shared machine. Zero actions (the actor's cost is the same for both). Reported per run: wall env
steps/s and the CPU time per env step [us] of this process and its workers together (``/proc``, the
figure to compare when other jobs share the cores); the summary gives the medians and their ratios.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import torch

from rl_residual.config import EnvCfg
from rl_residual.vec_env import ResidualVecEnv
from robots import load_robot

_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pids: list[int]) -> float:
    """User + system CPU seconds of these processes (``/proc/PID/stat`` fields 14 and 15)."""
    total = 0
    for pid in pids:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])
    return total / _TICK


def measure(cfg: EnvCfg, num_envs: int, workers: int, steps: int, seed: int = 0) -> dict:
    """Wall env steps/s and CPU us per env step of ``steps`` policy steps of ``num_envs`` envs."""
    robot = load_robot("go2")
    env = ResidualVecEnv(robot, num_envs, "pure_rl", cfg, workers, None, seed=seed)
    try:
        actions = torch.zeros(num_envs, robot.nj)
        for _ in range(5):  # warm-up (first resets, caches)
            env.step(actions)
        pids = [os.getpid(), *(p.pid for p in mp.active_children())]
        c0, t0 = _cpu_s(pids), time.perf_counter()
        for _ in range(steps):
            env.step(actions)
        wall, cpu = time.perf_counter() - t0, _cpu_s(pids) - c0
    finally:
        env.close()
    n = steps * num_envs
    return {"steps_per_s": n / wall, "cpu_us_per_step": 1e6 * cpu / n}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env-cfg", default="examples/train/go2_pure_rl_stage1.json")
    parser.add_argument("--num-envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=60, help="timed policy steps per run")
    parser.add_argument("--reps", type=int, default=3, help="A/B alternations per worker count")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    base = EnvCfg.from_dict(json.loads(Path(args.env_cfg).read_text()), where=args.env_cfg)
    cfgs = {"estimator": replace(base, estimator=True), "no_estimator": replace(base, estimator=False)}
    runs: list[dict] = []
    for workers in args.workers:
        for rep in range(args.reps):
            order = list(cfgs) if rep % 2 == 0 else list(reversed(cfgs))
            for name in order:
                r = measure(cfgs[name], args.num_envs, workers, args.steps)
                runs.append({"variant": name, "workers": workers, "rep": rep, **r})
                print(
                    f"workers {workers} rep {rep} {name:13s} {r['steps_per_s']:7.0f} env steps/s "
                    f"{r['cpu_us_per_step']:7.0f} CPU us/step",
                    flush=True,
                )
    summary = {}
    for workers in args.workers:
        med = {
            name: {
                k: float(np.median([r[k] for r in runs if r["variant"] == name and r["workers"] == workers]))
                for k in ("steps_per_s", "cpu_us_per_step")
            }
            for name in cfgs
        }
        med["speedup_wall"] = med["no_estimator"]["steps_per_s"] / med["estimator"]["steps_per_s"]
        med["speedup_cpu"] = med["estimator"]["cpu_us_per_step"] / med["no_estimator"]["cpu_us_per_step"]
        summary[f"workers_{workers}"] = med
        print(
            f"workers {workers}: median env steps/s {med['estimator']['steps_per_s']:.0f} -> "
            f"{med['no_estimator']['steps_per_s']:.0f} ({med['speedup_wall']:.2f}x), CPU us/step "
            f"{med['estimator']['cpu_us_per_step']:.0f} -> {med['no_estimator']['cpu_us_per_step']:.0f} "
            f"({med['speedup_cpu']:.2f}x)"
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "runs": runs, "summary": summary}, indent=1))


if __name__ == "__main__":
    main()
