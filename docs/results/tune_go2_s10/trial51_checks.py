"""Session 10 evidence (not a selection step): trial 51 of the Go2 command-range study (the re-ranking's
pick, unscheduled) on the acceptance runs and the gaits, beside the shipped scheduled default.

    PYTHONPATH=$PWD OPENBLAS_NUM_THREADS=1 python docs/results/tune_go2_s10/trial51_checks.py \
        > docs/results/tune_go2_s10/trial51_checks.jsonl

Each case is ``hwbc run go2 --controller classical ...`` (10 s, or the acceptance's 20 s) with trial 51's
parameters over the untuned config, as ``hwbc tune`` runs a trial (``EpisodeSpec.controller_options
["params"]``), and with ``classical`` (the scheduled trial 39). One JSON line per case.
"""

import json
import logging
from concurrent.futures import ProcessPoolExecutor

import optuna

from wbc.search_space import project_params

optuna.logging.set_verbosity(logging.WARNING)
_study = optuna.load_study(study_name=None, storage="sqlite:///docs/results/tune_go2_s10/study.db")
PARAMS = project_params(_study.trials[51].params)
# (label, gait, vx, vy, yaw rate, duration [s], lateral push [N] at 5 s for 0.2 s, state, seed)
CASES = [
    ("trot forward", "trot", 0.5, 0.0, 0.0, 20.0, 0.0, "truth", 0),
    ("trot sideways", "trot", 0.0, 0.3, 0.0, 20.0, 0.0, "truth", 0),
    ("turn", "trot", 0.0, 0.0, 0.8, 20.0, 0.0, "truth", 0),
    ("trot + 40 N push", "trot", 0.5, 0.0, 0.0, 20.0, 40.0, "truth", 0),
    *((f"trot {v}", "trot", v, 0.0, 0.0, 10.0, 0.0, "truth", 0) for v in (1.0, 1.5, 2.0, 2.5)),
    ("pace 0.5", "pace", 0.5, 0.0, 0.0, 10.0, 0.0, "truth", 0),
    ("bound 1.0", "bound", 1.0, 0.0, 0.0, 10.0, 0.0, "truth", 0),
    ("walk 0.3", "walk", 0.3, 0.0, 0.0, 10.0, 0.0, "truth", 0),
]


def run(job):
    from hwbc.runner import EpisodeSpec, run_episode
    from robots.sim import Perturbations, Push, constant_command

    which, (label, gait, vx, vy, wz, dur, push, state, seed) = job
    pert = Perturbations(pushes=(Push(5.0, 0.2, (0.0, push, 0.0)),)) if push else Perturbations()
    opts = {"gait": gait, **({"params": PARAMS} if which == "trial 51" else {})}
    spec = EpisodeSpec(robot="go2", controller="classical", duration_s=dur, command=constant_command(vx, vy, wz),
                       seed=seed, state=state, perturbations=pert, controller_options=opts)  # fmt: skip
    r = run_episode(spec)
    m = r["metrics"]
    rmse = {k: round(m[k], 4) for k in ("vx_rmse", "lin_vel_rmse", "yaw_rate_rmse")}
    return {"config": which, "case": label, "state": state, "fell": r["fell"], "fall_s": r["fall_time_s"],
            **rmse, "qp_failures": m["qp_failures"]}  # fmt: skip


if __name__ == "__main__":
    jobs = [(w, c) for c in CASES for w in ("trial 51", "classical (scheduled 39)")]
    with ProcessPoolExecutor(2) as pool:
        for row in pool.map(run, jobs):
            print(json.dumps(row), flush=True)
