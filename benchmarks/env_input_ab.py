"""In-process A/B of session 9's env changes against their previous form (patched back in), alternated.

python benchmarks/env_input_ab.py --robot go2 --mode hybrid --reps 8 --steps 3 [--json out.json]

Variants, the same environments (16, in-process, full-rate classical base for ``hybrid``), alternated
rep by rep (ABBA) so that both see the same load: ``old`` builds the true state before every classical
command (``_noisy(measured_state(observe()))``) and re-stacks the sensor readings in the estimator
batch (``sample_many`` + ``update``); ``new`` is the tree's code (``_classical_input``: the estimate
from the time and command alone; ``EstimatedStateSource.update_batch``: the stacked rows of
``sample_batch``). The rollouts are bit for bit the same. CPU time per env step [us] (process time).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import torch

from estimation.estimator import EstimatedStateSource
from rl_residual.core import ResidualEnvCore, full_rate_classical_factory
from rl_residual.vec_env import ResidualVecEnv
from robots.io import atomic_write_json
from robots.sensors import sample_many

NEW_INPUT = ResidualEnvCore._classical_input
NEW_UPDATE = EstimatedStateSource.update_batch


def _old_input(self: ResidualEnvCore):
    return self._noisy(self.measured_state(self.observe()))


def _old_update(sources: list[EstimatedStateSource], batch) -> None:
    due = [s for s in sources if s._pending is not None]
    if not due:
        return
    readings = sample_many([s.sensors for s in due], [s._pending.data for s in due])
    released = [None] * batch.n
    for s, reading in zip(due, readings, strict=True):
        s._pending = None
        released[s._slot] = s.sensors.push(reading)
    batch.update(released)


def _use(variant: str) -> None:
    ResidualEnvCore._classical_input = NEW_INPUT if variant == "new" else _old_input
    EstimatedStateSource.update_batch = staticmethod(NEW_UPDATE if variant == "new" else _old_update)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--mode", default="hybrid", choices=("hybrid", "pure_rl"))
    parser.add_argument("--reps", type=int, default=8)
    parser.add_argument("--steps", type=int, default=3, help="env steps per variant per rep")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    factory = full_rate_classical_factory if args.mode == "hybrid" else None
    env = ResidualVecEnv(args.robot, 16, args.mode, num_workers=0, classical_factory=factory, seed=0)
    actions = torch.zeros(16, env.num_actions)
    for _ in range(3):
        env.step(actions)
    res: dict[str, list[float]] = {"old": [], "new": []}
    for r in range(args.reps):
        for variant in ("old", "new") if r % 2 == 0 else ("new", "old"):
            _use(variant)
            t0 = time.process_time()
            for _ in range(args.steps):
                env.step(actions)
            res[variant].append((time.process_time() - t0) / args.steps / 16 * 1e6)
    _use("new")
    med = {v: float(np.median(x)) for v, x in res.items()}
    low = {v: float(np.min(x)) for v, x in res.items()}
    out = {
        "robot": args.robot,
        "mode": args.mode,
        "reps": args.reps,
        "cpu_us_per_env_step_median": med,
        "cpu_us_per_env_step_min": low,
        "ratio_median_old_over_new": med["old"] / med["new"],
        "ratio_min_old_over_new": low["old"] / low["new"],
        "load_average": os.getloadavg()[0],
        "all": res,
    }
    print(f"{args.robot} {args.mode}: old {med['old']:.0f} new {med['new']:.0f} us/env step (median), "
          f"ratio {out['ratio_median_old_over_new']:.3f} (lows {out['ratio_min_old_over_new']:.3f})")  # fmt: skip
    if args.json:
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
