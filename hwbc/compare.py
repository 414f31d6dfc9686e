"""Compare controllers on one robot over scenarios x seeds: same harness, perturbations and metrics for all.

Every episode goes through :func:`hwbc.runner.run_episode` (so through :class:`robots.sim.Simulator`, the
shared actuator law and :func:`robots.metrics.compute_metrics`); this module adds metrics that need the
scenario (largest push survived) or a common time base (rates resampled at 50 Hz), aggregates over seeds,
and writes ``results.json``, ``results.md``, PNG plots and optionally a side-by-side MP4.

Episodes run in parallel in spawned worker processes; each episode builds its own robot, controller and
simulator from (robot, controller, scenario, seed), so a parallel run gives the same numbers as a serial
one (except wall-clock timings). Scripts calling :func:`compare` with ``workers > 1`` need the usual
``if __name__ == "__main__":`` guard (spawn start method). ``backend="ray"`` runs the same episodes as Ray
tasks instead (:mod:`robots.cluster`: a local Ray instance or a cluster), with the same numbers; an episode
that fails twice there becomes an error row (``"error"``) in ``episodes`` and ``errors``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hwbc.runner import (
    COMPARE_STATE,
    CONTROLLERS,
    STATE_SOURCES,
    EpisodeSpec,
    check_control_rate,
    make_controller,
    plant_model_of,
    run_episode,
)
from hwbc.scenarios import Scenario, scenarios_for
from robots import load_robot
from robots.cluster import BACKENDS, TaskFailure
from robots.io import atomic_write_json, atomic_write_text, ignore_sigint, staged_dir
from robots.metrics import METRIC_NAMES, heading_velocity, moving_average
from robots.sim import Perturbations, RunLog

__all__ = [
    "ALL_METRIC_NAMES",
    "EXTRA_METRIC_NAMES",
    "METRIC_DIRECTION",
    "TABLE_METRICS",
    "EpisodeJob",
    "aggregate",
    "compare",
    "episode_extra_metrics",
    "markdown_table",
    "run_job",
    "strip_timing",
    "velocity_trace",
]

#: Metrics added to each episode's ``metrics`` by :func:`episode_extra_metrics`.
EXTRA_METRIC_NAMES = (
    "survived",
    "time_up_s",
    "distance_m",
    "q_des_rate_rms_50hz",
    "torque_rate_rms_50hz",
    "pushes_survived",
    "max_impulse_survived_Ns",
)

#: "min": lower is better, "max": higher is better, None: informative only (no best marked).
METRIC_DIRECTION: dict[str, str | None] = {
    "survival_rate": "max",
    "survived": "max",
    "time_up_s": "max",
    "fall_time_s": "max",
    "distance_m": None,
    "lin_vel_rmse": "min",
    "lin_vel_rmse_raw": "min",
    "vx_rmse": "min",
    "yaw_rate_rmse": "min",
    "base_height_mean": None,
    "base_height_drift": "min",
    "torque_rms": "min",
    "joint_power_mean": "min",
    "cost_of_transport": "min",
    "foot_slip": "min",
    "action_smoothness": "min",
    "q_des_rate_rms_50hz": "min",
    "torque_rate_rms_50hz": "min",
    "control_ms_median": "min",
    "control_ms_p99": "min",
    "qp_failures": "min",
    "pushes_survived": "max",
    "max_impulse_survived_Ns": "max",
}

#: Rows of ``results.md``, in order (rows whose values are all missing are left out).
TABLE_METRICS = (
    "survival_rate",
    "fall_time_s",
    "lin_vel_rmse",
    "yaw_rate_rmse",
    "cost_of_transport",
    "torque_rms",
    "joint_power_mean",
    "foot_slip",
    "action_smoothness",
    "q_des_rate_rms_50hz",
    "control_ms_median",
    "control_ms_p99",
    "qp_failures",
    "max_impulse_survived_Ns",
)

#: Result keys and metrics that measure the machine, not the controller (excluded from determinism checks).
TIMING_KEYS = ("wall_time_s", "realtime_factor")
TIMING_METRICS = ("control_ms_median", "control_ms_p99")

#: What a comparison folder holds: ``overwrite`` replaces only a folder with one of these (or an empty one).
OUTPUT_MARKERS = ("results.json", "results.md")

_COMMON_RATE_DT = 0.02  # [s] 50 Hz, the slowest control rate compared; rates are resampled to it
_PUSH_RECOVERY_S = 1.0  # [s] a push counts as survived if no fall happens within this after it ends


# ---------------------------------------------------------------------------------------------- episodes
@dataclass(frozen=True)
class EpisodeJob:
    """One episode to run (picklable: sent to worker processes).

    Attributes:
        index: position in the episode list (results are put back in this order).
        robot, controller: registered names. scenario: already scaled for the robot. seed: episode seed.
        controller_options: passed to the controller factory. dt: physics timestep [s].
        trace: return a downsampled velocity trace under ``"_trace"``. video: MP4 path or None.
        video_only: an extra, shortened run for the video, left out of the results.
        plant_mjcf: the plant's MJCF model (``EpisodeSpec.plant_mjcf``), or None for the robot's own.
        state, sensors: what the controller reads and the sensor preset (``EpisodeSpec.state``/``sensors``).
    """

    index: int
    robot: str
    controller: str
    scenario: Scenario
    seed: int
    controller_options: dict = field(default_factory=dict)
    dt: float = 0.002
    trace: bool = False
    video: str | None = None
    video_only: bool = False
    plant_mjcf: str | None = None
    state: str = COMPARE_STATE
    sensors: str = "realistic"


def run_job(job: EpisodeJob) -> dict:
    """Run one episode; returns the runner's result dict plus ``scenario``, ``seed``, the extra metrics."""
    robot = load_robot(job.robot, dt=job.dt)
    sc = job.scenario
    schedule = sc.command_schedule()
    pert = sc.perturbations(robot.mass, job.seed)
    spec = EpisodeSpec(
        robot=job.robot,
        controller=job.controller,
        duration_s=sc.duration_s,
        command=schedule,
        command_desc=schedule.to_list(),
        perturbations=pert,
        seed=job.seed,
        controller_options=dict(job.controller_options),
        dt=job.dt,
        plant_mjcf=job.plant_mjcf,
        # A scenario that fixes its state (a tuning file's acceptance run on the true state) overrides the run's.
        state=sc.state or job.state,
        sensors=job.sensors,
    )
    result = run_episode(spec, video=job.video, return_log=True)
    log: RunLog = result.pop("_log")
    # The registered name groups the aggregates; the controller's own name is kept when it differs.
    if result["controller"] != job.controller:
        result["controller_reported"] = result["controller"]
    result["controller"] = job.controller
    result["scenario"] = sc.name
    result["seed"] = job.seed
    result["metrics"].update(
        episode_extra_metrics(log, pert, result["fell"], result["fall_time_s"], result["simulated_s"])
    )
    if job.trace:
        result["_trace"] = velocity_trace(log)
    return result


def _rate_rms(x: np.ndarray, dt: float, every_s: float = _COMMON_RATE_DT) -> float | None:
    """RMS of the rate of change of (T, n) samples resampled every ``every_s`` [s] ([unit/s]); None if too short.

    Resampling at one common period makes a 50 Hz policy (steps every 10 physics samples) and a 500 Hz
    controller comparable; at physics rate the step-wise signal would look sqrt(10) times rougher.
    """
    k = max(1, int(round(every_s / dt)))
    xs = x[::k]
    if len(xs) < 2:
        return None
    return float(np.sqrt(np.mean((np.diff(xs, axis=0) / (k * dt)) ** 2)))


def episode_extra_metrics(
    log: RunLog, pert: Perturbations, fell: bool, fall_time_s: float | None, simulated_s: float
) -> dict[str, float | int | None]:
    """Metrics beyond :func:`robots.metrics.compute_metrics` (see :data:`EXTRA_METRIC_NAMES`).

    * ``survived`` 1/0; ``time_up_s`` [s]: fall time, or the simulated time without a fall.
    * ``distance_m`` [m]: horizontal path length of the base.
    * ``q_des_rate_rms_50hz`` [rad/s], ``torque_rate_rms_50hz`` [N m/s]: RMS rate of the joint targets and of
      the applied torques, resampled at 50 Hz (control-rate independent smoothness).
    * ``pushes_survived``, ``max_impulse_survived_Ns`` [N s]: pushes that ended inside the run with no fall
      before ``end + 1 s``, and the largest impulse among them (0 if none; None when no push).
    """
    out: dict[str, float | int | None] = {
        "survived": 0 if fell else 1,
        "time_up_s": float(fall_time_s) if fell and fall_time_s is not None else float(simulated_s),
        "distance_m": float(np.linalg.norm(np.diff(log.p_base_world[:, :2], axis=0), axis=1).sum()) if log.n else 0.0,
        "q_des_rate_rms_50hz": _rate_rms(log.q_des, log.dt) if log.n else None,
        "torque_rate_rms_50hz": _rate_rms(log.tau, log.dt) if log.n else None,
        "pushes_survived": None,
        "max_impulse_survived_Ns": None,
    }
    if pert.pushes:
        t_fall = float(fall_time_s) if fell and fall_time_s is not None else np.inf
        survived = [
            p.impulse
            for p in pert.pushes
            if p.start_s + p.duration_s <= simulated_s + 1e-9 and t_fall > p.start_s + p.duration_s + _PUSH_RECOVERY_S
        ]
        out["pushes_survived"] = len(survived)
        out["max_impulse_survived_Ns"] = float(max(survived)) if survived else 0.0
    return out


def velocity_trace(log: RunLog, every_s: float = _COMMON_RATE_DT, window_s: float = 0.2) -> dict[str, list]:
    """Downsampled base velocity vs command for plots: ``t`` [s], ``cmd`` and ``v`` as (T, 3) lists of
    (vx, vy [m/s] heading frame, yaw rate [rad/s]), ``v`` with the metrics' 0.2 s moving average."""
    if log.n == 0:
        return {"t": [], "cmd": [], "v": []}
    n = int(round(window_s / log.dt))
    v = np.column_stack([moving_average(heading_velocity(log), n), moving_average(log.w_base_world[:, 2], n)])
    k = max(1, int(round(every_s / log.dt)))
    return {
        "t": np.round(log.t[::k], 4).tolist(),
        "cmd": np.round(log.command[::k], 4).tolist(),
        "v": np.round(v[::k], 4).tolist(),
    }


# ---------------------------------------------------------------------------------------------- aggregation
def _mean_std(values: list) -> dict:
    xs = [float(v) for v in values if v is not None and np.isfinite(v)]
    if not xs:
        return {"mean": None, "std": None, "n": 0}
    # Population std (ddof 0): with a handful of seeds it is a spread, not an estimate.
    return {"mean": float(np.mean(xs)), "std": float(np.std(xs)), "n": len(xs)}


def aggregate(episodes: list[dict]) -> dict:
    """``{scenario: {controller: {metric: {"mean", "std", "n"}, "survival_rate": r}}}`` over seeds.

    Every metric is averaged over the episodes where it is defined (e.g. cost of transport needs 0.2 m
    travelled; runs that fell count with the part they ran). ``fall_time_s`` averages the falls only.
    Error rows (episodes that did not run, ``"error"``) are left out; ``results["errors"]`` lists them.
    """
    groups: dict[str, dict[str, list[dict]]] = {}
    for ep in (e for e in episodes if "error" not in e):
        groups.setdefault(ep["scenario"], {}).setdefault(ep["controller"], []).append(ep)
    out: dict = {}
    for sc, by_ctrl in groups.items():
        out[sc] = {}
        for ctrl, eps in by_ctrl.items():
            names = list(dict.fromkeys(k for ep in eps for k in ep["metrics"]))
            agg: dict = {m: _mean_std([ep["metrics"].get(m) for ep in eps]) for m in names}
            agg["fall_time_s"] = _mean_std([ep["fall_time_s"] for ep in eps if ep["fell"]])
            agg["survival_rate"] = float(np.mean([0.0 if ep["fell"] else 1.0 for ep in eps]))
            out[sc][ctrl] = agg
    return out


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "–"
    return f"{x:.{digits}g}"


def markdown_table(aggregates: dict, controllers: Sequence[str], metrics: Sequence[str] = TABLE_METRICS) -> str:
    """One Markdown table: a row per (scenario, metric), controllers side by side, the best in bold.

    A row is written when at least one controller has a value; "best" follows :data:`METRIC_DIRECTION`
    and is marked only when two or more controllers have a value.
    """
    lines = ["| scenario | metric | " + " | ".join(controllers) + " |", "|---|---|" + "---:|" * len(controllers)]
    for sc, by_ctrl in aggregates.items():
        for m in metrics:
            means: dict[str, float] = {}
            cells: dict[str, str] = {}
            for c in controllers:
                entry = by_ctrl.get(c, {}).get(m)
                if m == "survival_rate" and entry is not None:
                    means[c], cells[c] = float(entry), f"{entry:.2f}"
                elif isinstance(entry, dict) and entry.get("mean") is not None:
                    means[c] = entry["mean"]
                    cells[c] = f"{_fmt(entry['mean'])} ± {_fmt(entry['std'], 2)}"
            if not means:
                continue
            direction = METRIC_DIRECTION.get(m)
            if direction and len(means) > 1:
                best = min(means.values()) if direction == "min" else max(means.values())
                for c, v in means.items():
                    if np.isclose(v, best, rtol=1e-9, atol=1e-12):
                        cells[c] = f"**{cells[c]}**"
            row = [cells.get(c, "–") for c in controllers]
            lines.append(f"| {sc} | {m} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _state_words(meta: dict) -> str:
    state = meta.get("state", "truth")
    return f"estimated ({meta.get('sensors', 'realistic')} sensors)" if state == "estimated" else state


def _results_markdown(results: dict) -> str:
    meta = results["meta"]
    head = [
        f"# Controller comparison: {meta['robot']}",
        "",
        f"Controllers: {', '.join(meta['controllers'])}; seeds: {meta['seeds']}; "
        f"state: {_state_words(meta)}; "
        "mean ± std over seeds (population std); best per row in bold "
        "(lower is better except survival, fall time and impulses).",
        "",
        "| scenario | duration [s] | description |",
        "|---|---:|---|",
    ]
    for name, sc in meta["scenarios"].items():
        head.append(f"| {name} | {sc['duration_s']:g} | {sc['description']} |")
    table = markdown_table(results["aggregates"], meta["controllers"])
    errors = results.get("errors", [])
    if errors:
        table += f"\n**{len(errors)} episode(s) failed and are left out of the table:**\n\n"
        table += "".join(f"- {e['scenario']} / {e['controller']} / seed {e['seed']}: {e['error']}\n" for e in errors)
    return "\n".join(head) + "\n\n" + table


# ---------------------------------------------------------------------------------------------- parallel run
def _init_worker() -> None:
    # One thread per process: the episodes are the parallelism, and thread-count dependent reductions
    # would break "parallel == serial".
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    # Ctrl-C is the parent's: it stops the pool; a worker would only add a traceback of its own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_all(
    jobs: list[EpisodeJob],
    workers: int | None,
    progress: bool,
    backend: str = "local",
    ray_address: str | None = None,
) -> list[dict]:
    from tqdm import tqdm

    results: list[dict | None] = [None] * len(jobs)
    # Rendering episodes are the longest: start them first so the others fill the remaining workers.
    order = sorted(jobs, key=lambda j: j.video is None)
    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", disable=not progress)
    if workers is None and backend == "local":
        workers = min(os.cpu_count() or 1, len(jobs))
    try:
        if backend == "ray":
            from robots.cluster import ray_map, ray_session

            # Locally started: one CPU per worker; on a cluster, --workers caps the tasks in flight.
            with ray_session(ray_address, num_cpus=workers):
                ran = ray_map(run_job, order, max_in_flight=workers, on_done=lambda _: bar.update())
            for res, job in zip(ran, order, strict=True):
                results[job.index] = _error_row(job, res) if isinstance(res, TaskFailure) else res
        elif workers <= 1:
            for job in order:
                results[job.index] = run_job(job)
                bar.update()
        else:
            ctx = mp.get_context("spawn")  # fork would copy MuJoCo/EGL/torch state; spawn starts clean
            with ignore_sigint():  # the workers start with Ctrl-C ignored (see _init_worker)
                pool = ctx.Pool(workers, initializer=_init_worker)
            with pool:
                for res, job in zip(pool.imap(run_job, order, chunksize=1), order, strict=True):
                    results[job.index] = res
                    bar.update()
    finally:
        bar.close()
    return [r for r in results if r is not None]


def _error_row(job: EpisodeJob, failure: TaskFailure) -> dict:
    """The row of an episode whose task failed on every attempt."""
    return {
        "robot": job.robot,
        "controller": job.controller,
        "scenario": job.scenario.name,
        "seed": job.seed,
        "error": failure.error,
        "attempts": failure.attempts,
        "metrics": {},
    }


def _controller_options(
    controllers: Sequence[str],
    policy: str | os.PathLike | None,
    pure_rl_policy: str | os.PathLike | None,
    pure_rl_policy_spec: str | os.PathLike | None,
    external_policy_path: str | os.PathLike | None,
    controller_options: dict[str, dict] | None,
) -> dict[str, dict]:
    """Factory options per controller from compare()'s named arguments, then ``controller_options``."""
    opts: dict[str, dict] = {c: {} for c in controllers}
    for name, path in (("hybrid", policy), ("pure_rl", pure_rl_policy)):
        if name in opts and path is not None:
            opts[name]["policy"] = str(path)
    if "external" in opts:
        if pure_rl_policy_spec is not None:
            opts["external"]["spec"] = str(pure_rl_policy_spec)
        if external_policy_path is not None:
            opts["external"]["policy_path"] = str(external_policy_path)
    for c, extra in (controller_options or {}).items():
        if c not in opts:
            raise ValueError(f"options given for {c!r}, which is not among the controllers {list(controllers)}")
        opts[c].update(extra)
    return opts


def compare(
    robot: str,
    controllers: list[str],
    scenarios: list[str | Scenario] | str = "all",
    seeds: int | Sequence[int] = 3,
    out_dir: str | os.PathLike = "out/compare",
    policy: str | os.PathLike | None = None,
    pure_rl_policy_spec: str | os.PathLike | None = None,
    video: bool = False,
    workers: int | None = None,
    progress: bool = True,
    *,
    pure_rl_policy: str | os.PathLike | None = None,
    external_policy_path: str | os.PathLike | None = None,
    controller_options: dict[str, dict] | None = None,
    duration_s: float | None = None,
    video_scenario: str | None = None,
    video_duration_s: float | None = None,
    plots: bool = True,
    dt: float = 0.002,
    overwrite: bool = False,
    plant_mjcf: str | os.PathLike | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    state: str = COMPARE_STATE,
    sensors: str = "realistic",
) -> dict:
    """Run every controller on every scenario for every seed and write the comparison to ``out_dir``.

    Args:
        robot: registered robot name.
        controllers: registered controller names (``hwbc.runner.CONTROLLERS``).
        scenarios: scenario names, :class:`Scenario` objects, or ``"all"``; scaled for the robot.
        seeds: a count (seeds 0..n-1) or the seeds themselves.
        out_dir: where ``results.json``, ``results.md``, plots and videos go.
        policy: residual policy for the ``hybrid`` controller (default: the shipped one).
        pure_rl_policy_spec: policy YAML for the ``external`` controller, a pure-RL policy trained elsewhere
            (default for the G1: the bundled ``unitree_g1``); ``external_policy_path`` overrides the policy
            file the YAML names.
        pure_rl_policy: policy file for the ``pure_rl`` controller (ours, trained by ``hwbc train``;
            default: the shipped one).
        video: also write ``<scenario>_side_by_side.mp4`` (first seed of ``video_scenario``, default
            ``nominal`` when run, else the first scenario), one panel per controller. CPU rendering is slow
            (docs/results/notes.md; 30 frames per simulated second): ``video_duration_s``
            renders only the first seconds, in extra runs left out of the results.
        workers: worker processes (default: one per CPU core, at most one per episode; 1 = in-process);
            with ``backend="ray"``: the CPUs of a Ray instance started here, or the episodes in flight on a
            cluster (default: all).
        backend: ``local`` (worker processes here) or ``ray`` (Ray tasks, :mod:`robots.cluster`; same
            numbers; an episode failing twice becomes an error row).
        ray_address: the Ray cluster of ``backend="ray"`` (e.g. ``auto``, ``HOST:6379``); None starts a
            Ray instance on this machine.
        progress: show a tqdm bar over episodes.
        controller_options: ``{controller: {option: value}}`` for the factories.
        duration_s: run every scenario for this long instead (quick runs; later events do not happen).
        plots: write the PNG plots.
        dt: physics timestep [s]; must divide every controller's period.
        plant_mjcf: run every episode's plant on this MJCF model of the robot (the controllers keep their
            model; :meth:`robots.plant_model.PlantModel.from_mjcf`); checked before anything runs.
        state: what every controller reads: ``estimated`` (default, :data:`hwbc.runner.COMPARE_STATE`: the
            state estimator on the robot's sensors, as on the robot; a policy trained on the true state
            is measured on it too) or ``truth`` (the simulator's state). sensors: the sensor preset of
            an estimated state (``ideal`` or ``realistic``). Both are recorded in ``meta``.
        overwrite: replace a non-empty ``out_dir`` that holds an earlier comparison
            (:data:`OUTPUT_MARKERS`). Its contents are replaced as a whole once the comparison is
            complete (staging folder beside it): never a mix of two runs, and an error or Ctrl-C leaves
            it as it was.

    Raises:
        ValueError: unknown controllers or scenarios, no seeds, a dt that does not divide a controller's
            period, a bad policy, an unknown backend or Ray not installed; :class:`robots.io.OutputError`
            (a ValueError): ``out_dir`` is not empty and ``overwrite`` is False, or cannot be written.

    Returns:
        The results dict written to ``results.json`` (``meta``, ``episodes``, ``aggregates``, ``traces``)
        plus ``files`` (paths written).
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; available backends: {', '.join(BACKENDS)}")
    if backend == "ray":
        from robots.cluster import require_ray

        require_ray()  # before any work: a one-line error when Ray is not installed
    elif ray_address is not None:
        raise ValueError("ray_address is for backend='ray'")
    if not controllers:
        raise ValueError("give at least one controller")
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise ValueError(f"unknown controllers {unknown}; available controllers: {', '.join(sorted(CONTROLLERS))}")
    if len(set(controllers)) != len(controllers):
        raise ValueError(f"controllers listed twice: {controllers}")
    if state not in STATE_SOURCES:
        raise ValueError(f"unknown state source {state!r}; available: {', '.join(STATE_SOURCES)}")
    from robots.sensors import PRESETS

    if sensors not in PRESETS:
        raise ValueError(f"unknown sensor preset {sensors!r}; available: {', '.join(PRESETS)}")
    rob = load_robot(robot, dt=dt)
    name = rob.config.name
    scs: dict[str, Scenario] = {}
    for s in [scenarios] if isinstance(scenarios, str | Scenario) else scenarios:
        chosen = scenarios_for(name, s) if isinstance(s, str) else {s.name: s.scaled(name)}
        scs.update(chosen)
    if not scs:
        raise ValueError("give at least one scenario")
    if duration_s is not None:
        scs = {k: s.with_duration(duration_s) for k, s in scs.items()}
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    if not seed_list:
        raise ValueError("give at least one seed")
    opts = _controller_options(
        controllers, policy, pure_rl_policy, pure_rl_policy_spec, external_policy_path, controller_options
    )

    out = Path(out_dir)
    trace_sc = "nominal" if "nominal" in scs else next(iter(scs))
    video_sc = video_scenario or trace_sc
    if video and video_sc not in scs:
        raise ValueError(f"video scenario {video_sc!r} is not among the scenarios run: {list(scs)}")
    short_video = video and video_duration_s is not None and video_duration_s < scs[video_sc].duration_s
    # Every controller is built once here: a bad policy file or option, or a dt that does not divide a
    # controller's period, is reported before any episode runs.
    for c in controllers:
        check_control_rate(make_controller(c, rob, **opts[c]), rob.dt)
    plant_mjcf = None if plant_mjcf is None else str(plant_mjcf)
    if plant_mjcf is not None:
        pm = plant_model_of(rob, plant_mjcf)  # an unmappable model is reported before any episode runs
        if state == "estimated" and pm.imu_prefix is None:
            raise ValueError(
                f"--state estimated needs an IMU on the plant: {plant_mjcf} has no body for it (use --state truth)"
            )
    # Everything is written to a staging folder that replaces out_dir once complete: out_dir holds the
    # previous comparison or this one, never a mix, and a Ctrl-C leaves it as it was.
    with staged_dir(out, overwrite=overwrite, markers=OUTPUT_MARKERS) as stage:
        results, files = _run_and_write(
            name,
            controllers,
            scs,
            seed_list,
            opts,
            dt,
            stage,
            out,
            trace_sc,
            video,
            video_sc,
            short_video,
            video_duration_s,
            workers,
            progress,
            plots,
            plant_mjcf,
            backend,
            ray_address,
            state,
            sensors,
        )
    results["files"] = [str(out / Path(f).relative_to(stage)) for f in files]
    return results


def _run_and_write(
    name: str,
    controllers: list[str],
    scs: dict[str, Scenario],
    seed_list: list[int],
    opts: dict[str, dict],
    dt: float,
    out: Path,
    final_out: Path,
    trace_sc: str,
    video: bool,
    video_sc: str,
    short_video: bool,
    video_duration_s: float | None,
    workers: int | None,
    progress: bool,
    plots: bool,
    plant_mjcf: str | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    state: str = COMPARE_STATE,
    sensors: str = "realistic",
) -> tuple[dict, list[Path]]:
    """Run the episodes and write results, plots and videos into the staging folder ``out``, which becomes
    ``final_out`` afterwards."""
    jobs: list[EpisodeJob] = []
    for sc in scs.values():
        for seed in seed_list:
            for c in controllers:
                first = seed == seed_list[0]
                with_video = video and not short_video and first and sc.name == video_sc
                vid = str(out / "videos" / f"{sc.name}_{c}.mp4") if with_video else None
                trace = first and sc.name == trace_sc
                jobs.append(
                    EpisodeJob(
                        len(jobs),
                        name,
                        c,
                        sc,
                        seed,
                        opts[c],
                        dt,
                        trace=trace,
                        video=vid,
                        plant_mjcf=plant_mjcf,
                        state=state,
                        sensors=sensors,
                    )
                )
    if short_video:
        clip = scs[video_sc].with_duration(float(video_duration_s))
        for c in controllers:
            vid = str(out / "videos" / f"{video_sc}_{c}.mp4")
            jobs.append(
                EpisodeJob(
                    len(jobs),
                    name,
                    c,
                    clip,
                    seed_list[0],
                    opts[c],
                    dt,
                    video=vid,
                    video_only=True,
                    plant_mjcf=plant_mjcf,
                    state=state,
                    sensors=sensors,
                )
            )
    if video:
        (out / "videos").mkdir(parents=True, exist_ok=True)
    n_workers = None if workers is None else max(1, min(int(workers), len(jobs)))
    ran = _run_all(jobs, n_workers, progress, backend, ray_address)
    episodes = [ep for ep, job in zip(ran, jobs, strict=True) if not job.video_only]
    errors = [{k: ep[k] for k in ("scenario", "controller", "seed", "error")} for ep in ran if "error" in ep]

    traces = {ep["controller"]: ep.pop("_trace") for ep in episodes if "_trace" in ep}
    results = {
        "meta": {
            "robot": name,
            "controllers": list(controllers),
            "seeds": seed_list,
            "dt": dt,
            "scenarios": {k: s.to_dict() for k, s in scs.items()},
            "trace_scenario": trace_sc,
            "state": state,
            **({"sensors": sensors} if state == "estimated" else {}),
            **({"plant_mjcf": plant_mjcf} if plant_mjcf is not None else {}),
        },
        "episodes": episodes,
        "aggregates": aggregate(episodes),
        "traces": {"scenario": trace_sc, "seed": seed_list[0], "controllers": traces},
        **({"errors": errors} if errors else {}),
    }
    for ep in episodes:  # the paths the videos will have once the staging folder is final_out
        if "video" in ep:
            ep["video"] = str(final_out / Path(ep["video"]).relative_to(out))
    files = [out / "results.json", out / "results.md"]
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "results.md", _results_markdown(results))
    if plots:
        from hwbc import plots as plotting

        files += plotting.plot_all(results, out)
    if video and any(j.video and "error" not in ep for j, ep in zip(jobs, ran, strict=True)):
        from hwbc.plots import side_by_side_video

        rendered = [(Path(j.video), ep) for j, ep in zip(jobs, ran, strict=True) if j.video and "error" not in ep]
        labels = [
            f"{ep['controller']}: fell at {ep['fall_time_s']:.1f} s" if ep["fell"] else ep["controller"]
            for _, ep in rendered
        ]
        files.append(side_by_side_video([p for p, _ in rendered], labels, out / f"{video_sc}_side_by_side.mp4"))
    return results, files


def strip_timing(results_or_episodes: dict | list) -> list[dict]:
    """Episodes without wall-clock fields (for determinism checks: same seeds -> same numbers)."""
    eps = results_or_episodes["episodes"] if isinstance(results_or_episodes, dict) else results_or_episodes
    out = []
    for ep in eps:
        e = {k: v for k, v in ep.items() if k not in TIMING_KEYS}
        e["metrics"] = {k: v for k, v in ep["metrics"].items() if k not in TIMING_METRICS}
        out.append(e)
    return out


# Keep the metric names of robots.metrics visible next to the extras, for readers of the result file.
ALL_METRIC_NAMES = tuple(METRIC_NAMES) + EXTRA_METRIC_NAMES
