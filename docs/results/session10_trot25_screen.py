"""Session 10 screening (not a selection step): study trials on the Go2's 2.5 m/s trot from standstill.

    PYTHONPATH=$PWD OPENBLAS_NUM_THREADS=1 python docs/results/session10_trot25_screen.py 26:0,26:1,26:2 2.5 estimated
    STUDY=docs/results/tune_go2/study.db python docs/results/session10_trot25_screen.py 1039:0 2.5 estimated

Arguments: ``TRIAL:SEED,...`` (trial ``1000 + k`` = trial k with ``wbc_mu_ratio`` and ``raibert_gain`` back
at 1; -1 = the untuned config), the commanded vx [m/s] (default 2.5), the state (default truth). Each case
is ``hwbc run go2 --vx VX --duration 10 --seed SEED --state STATE`` with the trial's projected parameters
over the untuned config (``EpisodeSpec.controller_options["params"]``, as ``hwbc tune`` runs a trial: no
speed schedule). ``STUDY``: the Optuna storage (default: session 10's command-range study). One JSON line
per case.
"""

import json
import logging
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import optuna

from wbc.search_space import project_params

optuna.logging.set_verbosity(logging.WARNING)
STUDY = os.environ.get("STUDY", "docs/results/tune_go2_s10/study.db")
s = optuna.load_study(study_name=None, storage=f"sqlite:///{STUDY}")
trials = {t.number: project_params(t.params) for t in s.trials if t.value is not None}
for k in list(trials):
    trials[1000 + k] = {**trials[k], "wbc_mu_ratio": 1.0, "raibert_gain": 1.0}
IDS = [tuple(int(y) for y in x.split(":")) if ":" in x else (int(x), 0) for x in sys.argv[1].split(",")]
VX = float(sys.argv[2]) if len(sys.argv) > 2 else 2.5
STATE = sys.argv[3] if len(sys.argv) > 3 else "truth"


def run(ts: tuple[int, int]) -> dict:
    tid, seed = ts
    from hwbc.runner import EpisodeSpec, run_episode
    from robots.sim import constant_command

    params = trials[tid] if tid >= 0 else {}
    spec = EpisodeSpec(
        robot="go2",
        controller="classical",
        duration_s=10.0,
        command=constant_command(VX),
        seed=seed,
        controller_options={"gait": "trot", "params": params},
        state=STATE,
    )
    r = run_episode(spec)
    m = r["metrics"]
    return {
        "trial": tid,
        "seed": seed,
        "vx": VX,
        "state": STATE,
        "fell": r["fell"],
        "fall_s": r["fall_time_s"],
        "vx_rmse": round(m["vx_rmse"], 4),
        "lin": round(m["lin_vel_rmse"], 4),
    }


if __name__ == "__main__":
    with ProcessPoolExecutor(2) as pool:
        for row in pool.map(run, IDS):
            print(json.dumps(row), flush=True)
