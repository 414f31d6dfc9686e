"""Screen study trials on checks (i) and (ii): the vx 0.8 walk (10 s; estimated seeds 1-3, truth seed 1) and
benchmarks/acceptance.py's G1 rows (truth, 20 s), with the trial's parameters (same EpisodeSpecs as the scripts)."""

import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from hwbc.runner import EpisodeSpec, run_episode
from robots.sim import Perturbations, Push, constant_command

ACC = [
    ("stand still", 0, 0, 0, 0),
    ("walk forward", 0.3, 0, 0, 0),
    ("turn", 0, 0, 0.5, 0),
    ("walk + 60 N push", 0.3, 0, 0, 60),
    ("walk + 100 N push", 0.3, 0, 0, 100),
]


def job(a):
    label, params, vx, vy, wz, push, dur, seed, state = a
    pushes = (Push(5.0, 0.2, (0.0, push, 0.0)),) if push else ()
    opts = {"variant": "untuned"} if params is None else {"params": params}
    spec = EpisodeSpec(
        robot="g1",
        controller="classical",
        duration_s=dur,
        command=constant_command(vx, vy, wz),
        perturbations=Perturbations(pushes=pushes),
        seed=seed,
        controller_options=opts,
        state=state,
    )
    r = run_episode(spec)
    m = r["metrics"]
    return (label, r["fell"], r["fall_time_s"], m["vx_rmse"], m["lin_vel_rmse"], m["yaw_rate_rmse"], m["qp_failures"])


if __name__ == "__main__":
    import optuna

    out = Path("docs/results/tune_g1_s10")
    desc = json.loads((out / "study.json").read_text())
    st = optuna.load_study(
        study_name=f"g1-classical-{desc['fingerprint']}", storage=f"sqlite:///{(out / 'study.db').resolve()}"
    )
    jobs = []
    for n in sys.argv[1:]:
        params = dict(st.trials[int(n)].params)
        for s in (1, 2, 3):
            jobs.append((f"t{n} vx08 est s{s}", params, 0.8, 0, 0, 0, 10.0, s, "estimated"))
        jobs.append((f"t{n} vx08 truth s1", params, 0.8, 0, 0, 0, 10.0, 1, "truth"))
        for lab, vx, vy, wz, push in ACC:
            jobs.append((f"t{n} acc {lab}", params, vx, vy, wz, push, 20.0, 0, "truth"))
    with ProcessPoolExecutor(2) as pool:
        for row in pool.map(job, jobs):
            print(" | ".join(str(round(x, 4)) if isinstance(x, float) else str(x) for x in row), flush=True)
