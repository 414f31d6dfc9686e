"""Constant-speed tracking of a controller or policy: does it walk at the speed it is told?

    OPENBLAS_NUM_THREADS=1 python benchmarks/speed_tracking.py [--robot go2] [--controller pure_rl]
        [--policy A.onnx --policy B.onnx] [--speeds 0.2 0.5 0.8] [--duration 6] [--seeds 1]
        [--state estimated] [--workers 2] [--json out.json]

One episode per (policy, speed, seed): a constant forward command ``vx`` from standing, nominal plant,
realistic sensors. Prints, per run, whether it fell, the vx RMSE [m/s] (``robots.metrics``: after the
first 2 s) and the mean forward speed over the second half of the episode [m/s, world frame; every run
starts facing +x], so a bias (walking faster or slower than commanded) shows apart from oscillation.
``--policy`` (repeatable) compares policy files in one run; without it, the controller's default.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _episode(job: tuple[str, str, str | None, float, float, int, str]) -> dict:
    """One episode ``(robot, controller, policy, vx, duration, seed, state)`` -> its table row."""
    import numpy as np

    from hwbc.runner import EpisodeSpec, run_episode
    from robots.sim import constant_command

    robot, controller, policy, vx, duration, seed, state = job
    spec = EpisodeSpec(
        robot=robot,
        controller=controller,
        duration_s=duration,
        command=constant_command(vx, 0.0, 0.0),
        seed=seed,
        state=state,
        sensors="realistic",
        controller_options={"policy": policy} if policy else {},
    )
    r = run_episode(spec, return_log=True)
    log = r["_log"]
    vx_late = float(np.mean(log.v_base_world[log.n // 2 : log.n, 0]))
    return {
        "policy": policy or "default",
        "vx_cmd": vx,
        "seed": seed,
        "fell": r["fell"],
        "fall_time_s": r["fall_time_s"],
        "vx_rmse": r["metrics"]["vx_rmse"],
        "vx_mean_late": vx_late,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="go2")
    p.add_argument("--controller", default="pure_rl")
    p.add_argument("--policy", action="append", default=None, help="policy file (repeatable); default: the shipped one")
    p.add_argument("--speeds", type=float, nargs="+", default=[0.2, 0.3, 0.5, 0.6, 0.7, 0.8, 1.0])
    p.add_argument("--duration", type=float, default=6.0)
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    p.add_argument("--state", default="estimated", choices=("truth", "estimated"))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None)
    a = p.parse_args()
    if not (math.isfinite(a.duration) and a.duration > 2.0):
        p.error("--duration must be a finite number above 2 s (the metrics skip the first 2 s)")
    if not all(math.isfinite(v) for v in a.speeds):
        p.error("--speeds must be finite numbers [m/s]")
    if a.workers < 1:
        p.error("--workers must be >= 1")
    for f in a.policy or []:
        if not Path(f).is_file():
            p.error(f"--policy: no such file: {f}")
    if a.json and Path(a.json).exists():
        p.error(f"--json: {a.json} exists (not overwritten)")
    if a.json and not Path(a.json).resolve().parent.is_dir():
        p.error(f"--json: no folder {Path(a.json).parent}")
    jobs = [
        (a.robot, a.controller, pol, vx, a.duration, seed, a.state)
        for pol in (a.policy or [None])
        for vx in a.speeds
        for seed in a.seeds
    ]
    try:
        with ProcessPoolExecutor(a.workers) as pool:
            rows = list(pool.map(_episode, jobs))
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{a.robot} {a.controller}, {a.state} state, {a.duration:g} s from standing, seeds {a.seeds}\n")
    print("| policy | vx command [m/s] | seed | fell | vx RMSE [m/s] | mean vx, 2nd half [m/s] |")
    print("|---|---:|---:|---|---:|---:|")
    for r in rows:
        fell = f"at {r['fall_time_s']:.1f} s" if r["fell"] else "no"
        cells = (r["policy"], f"{r['vx_cmd']:.2f}", r["seed"], fell, f"{r['vx_rmse']:.3f}", f"{r['vx_mean_late']:.3f}")
        print("| " + " | ".join(map(str, cells)) + " |")
    if a.json:
        from robots.io import atomic_write_json

        run = {"robot": a.robot, "controller": a.controller, "state": a.state, "duration_s": a.duration}
        atomic_write_json(a.json, [{**run, **r} for r in rows])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
