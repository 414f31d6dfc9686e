"""The A/B runner of session 13's G1 measurements (issue 15): G1 classical episodes under profile overrides.

    PYTHONPATH=$PWD python docs/results/g1_rob13/ab_runner.py TAG KALMAN_JSON CLASSICAL_JSON JOB...

JOB is ``val:NAME:SEED:STATE`` (a scenario of the G1 validation files, scaled for the G1 as ``hwbc compare`` and
``hwbc tune`` scale them; a scenario's own ``state`` wins), ``scen:NAME:SEED:STATE`` (a registered comparison
scenario) or ``case:NAME:SEED:STATE`` (a ``benchmarks/g1_walk_acceptance.py`` case). CLASSICAL_JSON is a partial
``ClassicalConfig`` merged into the G1 profile's (``benchmarks.g1_walk_acceptance.set_classical_overrides``),
KALMAN_JSON overrides ``estimation.kalman.KalmanConfig``'s defaults (``{}``: none). Two worker processes; one
line per episode: TAG, job, fell, fall time [s], lin. (vx for cases) and yaw-rate RMSE, slip events.

Session 13's validation runs (``validation_{candidate,baseline}.txt``):

    JOBS=$(for sc in val_nominal val_push val_payload val_low_friction val_latency val_sensor_noise val_combined \
        val_fast_walk val_side_step val_walk_forward val_fast_walk_truth val_side_step_truth; do \
        for s in 0 1 2; do echo -n "val:$sc:$s:estimated "; done; done)
    python docs/results/g1_rob13/ab_runner.py CAND2 '{}' '{}' $JOBS
    python docs/results/g1_rob13/ab_runner.py BASEV '{}' '{"slip_friction": {"enabled": false}}' $JOBS
"""

from __future__ import annotations

import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from concurrent.futures import ProcessPoolExecutor

VALIDATION_FILES = (
    "examples/g1_validation_scenarios.yaml",
    "examples/g1_command_range_scenarios.yaml",
    "examples/g1_command_range_truth.yaml",
)


def init(kalman: dict, classical: dict) -> None:
    """Worker initializer: the overrides, in this process."""
    import estimation.kalman as k

    if kalman:
        orig = k.KalmanConfig.__init__

        def patched(self, *a, **kw):
            for key, value in kalman.items():
                kw.setdefault(key, value)
            orig(self, *a, **kw)

        k.KalmanConfig.__init__ = patched
    if classical:
        sys.path.insert(0, os.getcwd())
        from benchmarks.g1_walk_acceptance import set_classical_overrides

        set_classical_overrides(classical)


def run(job: str) -> tuple:
    """One episode -> (job, fell, fall time [s], lin. or vx RMSE, yaw-rate RMSE, slip events)."""
    kind, name, seed, state = job.split(":")
    seed = int(seed)
    if kind == "case":
        from benchmarks.g1_walk_acceptance import run_case

        r = run_case((name, state, seed, 10.0))
        return (job, r["fell"], r["fall_time_s"], r["vx_rmse"], r["yaw_rate_rmse"], None)
    from hwbc.compare import EpisodeJob, run_job
    from hwbc.scenarios import load_scenarios, scenarios_for

    if kind == "val":
        scenarios = {}
        for path in VALIDATION_FILES:
            scenarios.update(load_scenarios(path))
        sc = scenarios[name].scaled("g1")
    else:
        sc = scenarios_for("g1", [name])[name]
    r = run_job(EpisodeJob(0, "g1", "classical", sc, seed, state=state))
    m = r["metrics"]
    return (
        job,
        r["fell"],
        r["fall_time_s"],
        m.get("lin_vel_rmse"),
        m.get("yaw_rate_rmse"),
        r["controller_info"].get("slip_events"),
    )


if __name__ == "__main__":
    tag, kalman, classical = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
    with ProcessPoolExecutor(2, initializer=init, initargs=(kalman, classical)) as ex:
        for res in ex.map(run, sys.argv[4:]):
            print(tag, *res, flush=True)
