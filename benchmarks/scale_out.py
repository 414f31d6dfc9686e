"""Local processes vs Ray: compare episodes/s, training env steps/s and Ray's per-task overhead.

python benchmarks/scale_out.py [--json OUT.json] [--workers 1 2] [--episodes 4] [--episode-s 2]
                               [--num-envs 8] [--steps 30] [--repeats 3] [--ray-address ADDR]

Measured, for each worker count, local and Ray interleaved in one process (the same Ray instance for all):

* ``compare``: episodes/s of ``--episodes`` Go2 classical episodes (the ``nominal`` schedule cut to
  ``--episode-s`` seconds, seeds 0..n-1) through ``hwbc.compare``'s local worker pool (1 worker: in the
  calling process) and through :func:`robots.cluster.ray_map` with at most ``workers`` tasks in flight.
  ``overhead_ms``: Ray's cost per task, the median of (submission to result) - (the episode's own run in
  the worker), with as many tasks in flight as CPUs so that no task waits in a queue; ``overhead_frac``
  divides it by the median episode time. The Ray task workers are started before each timed run (a
  long sweep starts them once); the local pool of 2+ workers is spawned inside it, as in every
  ``hwbc compare`` call. ``ray_start_s``: starting (or joining) the Ray instance, once per run.
* ``train``: env steps/s (50 Hz policy steps, summed over the environments) of ``--num-envs`` Go2 hybrid
  residual environments (the default classical base) split over ``workers`` local worker processes
  (:class:`rl_residual.vec_env.ResidualVecEnv`) vs Ray actors (:class:`rl_residual.ray_vec_env.RayResidualVecEnv`),
  random residual actions: both built, 3 untimed steps each, then ``--repeats`` rounds of ``--steps``
  timed steps of each in turn. ``local_call_ms`` / ``ray_call_ms``: the round trip of a command that does
  no work to every worker (pipes vs Ray actor calls): the transport's part of every step.
  ``local_beside_ms`` / ``ray_beside_ms``: wall time per step minus the environments' own work (their
  timers, summed over envs and divided by the workers: exact for 1 worker), i.e. the transport and the
  main process; their difference is what Ray adds per step, much less noisy on a shared machine than
  the steps/s ratio.

Without ``--ray-address`` a Ray instance with ``max(--workers)`` CPUs is started here; with it (a cluster
started by ``ray start --head``) the Ray side runs there and the local side here.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import torch

from hwbc.compare import EpisodeJob, _run_all, run_job
from hwbc.scenarios import scenarios_for
from robots.cluster import TaskTiming, ray_map, ray_session
from robots.io import atomic_write_json


def compare_jobs(n: int, episode_s: float) -> list[EpisodeJob]:
    """``n`` Go2 classical episodes of the nominal schedule cut to ``episode_s`` [s], seeds 0..n-1."""
    (sc,) = scenarios_for("go2", "nominal").values()
    sc = sc.with_duration(episode_s)
    return [EpisodeJob(i, "go2", "classical", sc, seed=i) for i in range(n)]


def bench_compare_local(jobs: list[EpisodeJob], workers: int) -> float:
    """Episodes/s through the local backend (``hwbc.compare._run_all``)."""
    t0 = time.perf_counter()
    _run_all(jobs, workers, progress=False)
    return len(jobs) / (time.perf_counter() - t0)


def bench_compare_ray(jobs: list[EpisodeJob], workers: int) -> tuple[float, list[TaskTiming]]:
    """Episodes/s through Ray tasks (at most ``workers`` in flight) and each task's timing."""
    timings: list = []
    t0 = time.perf_counter()
    out = ray_map(run_job, jobs, max_in_flight=workers, timings=timings)
    wall = time.perf_counter() - t0
    failed = [r for r in out if not isinstance(r, dict)]
    if failed:
        raise RuntimeError(f"{len(failed)} Ray episodes failed: {failed[0]}")
    return len(jobs) / wall, timings


def bench_train(env_classes: dict[str, type], num_envs: int, workers: int, steps: int, repeats: int) -> dict:
    """Env steps/s of ``num_envs`` Go2 hybrid environments on ``workers`` workers of each class in
    ``env_classes``: all built first, then ``repeats`` rounds of ``steps`` timed steps of each in turn
    (interleaved: every side sees the same machine load). Returns ``{name: [steps/s per round]}``."""
    envs = {name: cls("go2", num_envs, "hybrid", num_workers=workers, seed=0) for name, cls in env_classes.items()}
    try:
        gen = torch.Generator().manual_seed(0)
        actions = [0.2 * torch.randn(num_envs, envs["local"].num_actions, generator=gen) for _ in range(steps)]
        for env in envs.values():  # warm-up: first solves, first messages
            for a in actions[:3]:
                env.step(a)
        out: dict[str, list[float]] = {name: [] for name in envs}
        out |= {f"{name}_call_ms": [] for name in envs} | {f"{name}_beside_ms": [] for name in envs}
        for _ in range(repeats):
            for name, env in envs.items():
                env.reset_timing()
                t0 = time.perf_counter()
                for a in actions:
                    env.step(a)
                wall = time.perf_counter() - t0
                out[name].append(steps * num_envs / wall)
                # Wall time per step beside the environments' own work (physics, controller, observations,
                # rewards; summed over the envs of the one worker with 1 worker): transport and main process.
                out[f"{name}_beside_ms"].append(
                    1e3 * (wall - sum(env.timing().values()) / len(env.envs_per_worker)) / steps
                )
                # The transport alone: a command that does no work (each worker sums its timers), to every worker.
                for _ in range(10):
                    t0 = time.perf_counter()
                    env.timing()
                    out[f"{name}_call_ms"].append(1e3 * (time.perf_counter() - t0))
        return out
    finally:
        for env in envs.values():
            env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", default=None, metavar="OUT.json", help="write the results here")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--episodes", type=int, default=4, help="compare episodes per measurement")
    parser.add_argument("--episode-s", type=float, default=2.0, help="simulated seconds per episode")
    parser.add_argument("--num-envs", type=int, default=8, help="training environments")
    parser.add_argument("--steps", type=int, default=30, help="timed env steps per training round")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved local/ray rounds (medians reported)")
    parser.add_argument("--ray-address", default=None, help="a Ray cluster (default: start one here)")
    args = parser.parse_args()
    torch.set_num_threads(1)  # the workers use the other cores

    from rl_residual.ray_vec_env import RayResidualVecEnv
    from rl_residual.vec_env import ResidualVecEnv

    jobs = compare_jobs(args.episodes, args.episode_s)
    t0 = time.perf_counter()
    with ray_session(args.ray_address, num_cpus=max(args.workers)) as ray:
        ray_start_s = time.perf_counter() - t0
        rows: dict = {"compare": {}, "train": {}}
        for w in args.workers:
            samples: dict[str, list] = {"local": [], "ray": [], "overhead_ms": [], "episode_s": []}
            for _ in range(args.repeats):  # interleaved: both sides see the same machine load
                samples["local"].append(bench_compare_local(jobs, w))
                # Start the task workers first (imports, robot model: once per worker process, as in a long
                # sweep); Ray ends idle task workers while the training actors below hold the CPUs.
                ray_map(run_job, compare_jobs(w, 0.1), max_in_flight=w)
                eps, timings = bench_compare_ray(jobs, w)
                samples["ray"].append(eps)
                samples["overhead_ms"] += [1e3 * (t.round_trip - t.inside) for t in timings]
                samples["episode_s"] += [t.inside for t in timings]
            tr = bench_train(
                {"local": ResidualVecEnv, "ray": RayResidualVecEnv}, args.num_envs, w, args.steps, args.repeats
            )
            med = {k: statistics.median(v) for k, v in samples.items()}
            rows["compare"][w] = {
                "local_episodes_per_s": med["local"],
                "ray_episodes_per_s": med["ray"],
                "ray_over_local": med["ray"] / med["local"],
                "overhead_ms": med["overhead_ms"],
                "episode_s": med["episode_s"],
                "overhead_frac": med["overhead_ms"] / 1e3 / med["episode_s"],
                "samples": samples,
            }
            tmed = {k: statistics.median(v) for k, v in tr.items()}
            rows["train"][w] = {
                "local_steps_per_s": tmed["local"],
                "ray_steps_per_s": tmed["ray"],
                "ray_over_local": tmed["ray"] / tmed["local"],
                "local_call_ms": tmed["local_call_ms"],
                "ray_call_ms": tmed["ray_call_ms"],
                "local_beside_ms": tmed["local_beside_ms"],
                "ray_beside_ms": tmed["ray_beside_ms"],
                "step_ms": 1e3 * args.num_envs / tmed["local"],
                "samples": tr,
            }
        cluster = ray.cluster_resources()
    result = {
        "settings": vars(args),
        "ray_version": ray.__version__,
        "ray_start_s": ray_start_s,
        "ray_cluster_cpus": cluster.get("CPU"),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "load_average_end": os.getloadavg(),
        **rows,
    }
    print(f"Ray {ray.__version__}: started/joined in {ray_start_s:.1f} s, {cluster.get('CPU')} CPUs")
    print(f"{'workers':>7} {'local ep/s':>10} {'ray ep/s':>9} {'ray/local':>9} {'overhead':>9} {'of episode':>10}")
    for w, r in rows["compare"].items():
        print(
            f"{w:>7} {r['local_episodes_per_s']:>10.3f} {r['ray_episodes_per_s']:>9.3f} {r['ray_over_local']:>9.3f} "
            f"{r['overhead_ms']:>7.1f}ms {100 * r['overhead_frac']:>9.2f}%"
        )
    print(f"{'workers':>7} {'local steps/s':>13} {'ray steps/s':>11} {'ray/local':>9} {'pipe call':>9} {'ray call':>9}")
    for w, r in rows["train"].items():
        print(
            f"{w:>7} {r['local_steps_per_s']:>13.1f} {r['ray_steps_per_s']:>11.1f} {r['ray_over_local']:>9.3f} "
            f"{r['local_call_ms']:>7.2f}ms {r['ray_call_ms']:>7.2f}ms  (step: {r['step_ms']:.1f} ms; beside the envs: "
            f"local {r['local_beside_ms']:.1f} ms, ray {r['ray_beside_ms']:.1f} ms)"
        )
    if args.json:
        atomic_write_json(args.json, result)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
