"""Which of session 9's trial-18 factors makes the truth-state walk forward sway (acceptance lin. RMSE
0.057 -> 0.114)? Trial 18 with one factor set back to untuned at a time, vx 0.3, truth, 12 s."""

import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from hwbc.runner import EpisodeSpec, run_episode
from robots.sim import constant_command

t18 = json.load(open("docs/results/tune_g1/best_config.json"))["params"]
vx, vy, dur = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
state = sys.argv[4]
keys = sys.argv[5:] or ["__untuned__", "__t18__", *t18]


def run(params):
    opts = {"variant": "untuned"} if params is None else {"params": params}
    spec = EpisodeSpec(
        robot="g1",
        controller="classical",
        duration_s=dur,
        command=constant_command(vx, vy, 0.0),
        seed=1,
        controller_options=opts,
        state=state,
    )
    r = run_episode(spec)
    m = r["metrics"]
    return r["fell"], r["fall_time_s"], m["vx_rmse"], m["lin_vel_rmse"], m["yaw_rate_rmse"]


for k in keys:
    if k == "__untuned__":
        p = None
    elif k == "__t18__":
        p = dict(t18)
    else:
        p = {**t18, **{x: 1.0 for x in k.split("+")}}
    print(k, *[f"{x:.3f}" if isinstance(x, float) else x for x in run(p)], flush=True)
