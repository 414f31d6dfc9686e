"""Session 9 diagnosis (not a selection step): why the tuned default falls in the 2.5 m/s trot.

    PYTHONPATH=$PWD OPENBLAS_NUM_THREADS=1 python docs/results/session9_trot25_diag.py

The ``go2_gaits.py trot:2.5`` episode (true state, seed 0, 10 s) with the untuned config, the shipped tuned
one, and the tuned one with single parameters set back to the untuned value (factor 1), one JSON line each.
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor

from wbc.search_space import TUNED_DIR

SHIPPED = json.loads((TUNED_DIR / "go2.json").read_text())["params"]
VARIANTS = {
    "untuned": {name: 1.0 for name in SHIPPED},
    "tuned": dict(SHIPPED),
    "tuned, wbc_mu_ratio 1": {**SHIPPED, "wbc_mu_ratio": 1.0},
    "tuned, raibert_gain 1": {**SHIPPED, "raibert_gain": 1.0},
    "tuned, MPC weights 1": {
        **SHIPPED,
        **{k: 1.0 for k in SHIPPED if k.startswith("mpc_")},
    },
}


def run(name: str) -> dict:
    from hwbc.runner import EpisodeSpec, run_episode
    from robots.sim import constant_command

    spec = EpisodeSpec(
        robot="go2",
        controller="classical",
        duration_s=10.0,
        command=constant_command(2.5),
        seed=0,
        controller_options={"gait": "trot", "params": VARIANTS[name]},
    )
    r = run_episode(spec)
    m = r["metrics"]
    return {
        "variant": name,
        "fell": r["fell"],
        "fall_time_s": r["fall_time_s"],
        "vx_rmse": m["vx_rmse"],
        "lin_vel_rmse": m["lin_vel_rmse"],
    }


if __name__ == "__main__":
    with ProcessPoolExecutor(2) as pool:
        for row in pool.map(run, VARIANTS):
            print(json.dumps(row), flush=True)
