"""``hwbc tune``: search the classical controller's config on held-out scenarios (Optuna, TPE, SQLite).

What is searched is :data:`wbc.search_space.SEARCH_SPACE` (declared next to the configs). A trial = one
sample -> a :class:`~wbc.classical.ClassicalConfig` over the robot's untuned one -> every scenario of the
scenario file x every seed, run through :func:`hwbc.compare.run_job` (the comparison's episode runner,
its worker pool) -> one score.

The score is the rule the residual's checkpoint was chosen by (``hwbc/policies/go2_hybrid/SUMMARY.md``),
against the *untuned* config on the same episodes (the reference, run once per study):

1. nominal within a bound: on every perturbation-free scenario both the linear and the yaw-rate RMSE
   within ``nominal_bound`` (10 %) of the reference's; a sample outside it scores below every sample
   inside (by how far outside);
2. survival first, then tracking: +1 per *win* (more seeds survived, or the same survival with both RMSEs
   lower), and, so that a tuned baseline cannot trade one scenario's survival for another's, -1 per
   *survival loss* (fewer seeds survived; the checkpoint rule did not need it: the residual never lost one);
3. tie-break: the mean log ratio candidate / reference of both RMSEs over the perturbation scenarios,
   through ``0.5 tanh`` so that it orders samples with equal wins but never outweighs a win.

The untuned config scores 0 by construction (it is added to the study as trial 0 without being run again).

Output folder: ``study.db`` (Optuna SQLite storage: rerunning the same command continues the study,
several processes may share it), ``study.json`` (what the study is: robot, scenarios, seeds, space),
``reference.json`` (the untuned episodes' aggregates), ``best_config.json`` (best parameters, its score,
the study's summary; the form of ``wbc/tuned/<robot>.json``) and ``history.png`` (score per trial).

Re-ranking (``rerank=K``): a study run on one seed per scenario ranks configs on one push draw, one noise
draw; its best may fit those draws. The top K trials by study score (trial 0 excepted) are then run on
``rerank_seeds`` seeds (0 .. S-1, the same validation scenarios: still no comparison scenario), the
untuned config too (the reference of that ranking), and scored by the same rule; the best *eligible* row
of that ranking is ``best_config.json``'s config (ties: the higher study score). Eligible (:func:`eligible`):
what the acceptance comparison then asks, on the validation episodes: nominal within the bound, no survival
loss on any scenario and a tracking sum no larger than the untuned's. The untuned config is eligible by
construction, so a ranking where no trial is stays with it (a score's wins cannot buy a survival loss).
Its episodes are cached in ``rerank/episodes.json`` (keyed by parameters, scenario and seed), so an
interrupted re-ranking continues, and a larger K or a rerun reuses what ran; the table is ``rerank.md``
and ``best_config.json["rerank"]``.
``rerank_extra`` adds a second file's scenarios to the re-ranking only (held out from the search as well:
a failure mode the study's file under-samples, e.g. pushes during a turn, without changing what the study
is); cached episodes of a scenario whose definition changed are dropped (``rerank/scenarios.json``).
``rerank_include`` adds tuned-parameter files (``wbc/tuned/<robot>.json`` / ``best_config.json``'s form,
read with :func:`wbc.search_space.load_tuned`: data) to the re-ranking as candidate rows, each run with its
``speed_schedule_mps`` when it has one and scored by the same rule on the same episodes, labelled by its
file; one may be chosen, and ``best_config.json`` then carries its schedule. Why: a config built outside
the study (a study trial scheduled by speed, the shipped default) is scored by one command, not by hand.
Like ``rerank_extra`` it changes the re-ranking only, not the study (its fingerprint).

Restricted searches: ``fixed`` holds parameters at a value (not sampled; e.g. ``wbc_mu_ratio`` 1, whose
narrowed WBC cone both robots' studies found behind their falls), ``local`` narrows every range to a
trust region around the untuned point (:func:`wbc.search_space.restrict_space`). Both are part of what the
study is (its fingerprint) and of ``best_config.json``'s command; the fixed values are in every trial's
parameters (``user_attrs["fixed"]``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from hwbc.compare import TIMING_METRICS, EpisodeJob, _run_all, aggregate
from hwbc.scenarios import Scenario, load_scenarios
from robots import load_robot
from robots.io import OutputError, atomic_write_json, atomic_write_text, check_output_dir
from wbc.search_space import (
    LEGACY_SPACE,
    SEARCH_SPACE,
    Param,
    check_params,
    project_params,
    restrict_space,
    untuned_values,
)

__all__ = [
    "NOMINAL_BOUND",
    "TUNE_MARKERS",
    "eligible",
    "is_nominal",
    "rerank_table",
    "rerank_trials",
    "row_label",
    "score_against_reference",
    "tune",
]

#: Nominal tracking may be at most this much (relative) worse than the untuned config's.
NOMINAL_BOUND = 0.10
#: What a tuning folder holds: a folder with one of these is a study (``overwrite`` may replace it).
TUNE_MARKERS = ("study.json", "study.db")
_TRACKING = ("lin_vel_rmse", "yaw_rate_rmse")
_RMSE_FLOOR = 1e-4  # [m/s, rad/s] below this an RMSE is a standing robot's: ratios of two such are noise


def is_nominal(sc: Scenario) -> bool:
    """True when the scenario perturbs nothing (only commands): its tracking is held within the bound."""
    plain = Scenario(
        sc.name, sc.duration_s, sc.schedule, description=sc.description, scaled_for=sc.scaled_for, state=sc.state
    )
    return replace(sc, push_time_jitter_s=0.0, push_direction_jitter_deg=0.0) == plain


def _mean(agg: dict, metric: str) -> float | None:
    entry = agg.get(metric)
    return None if not isinstance(entry, dict) else entry.get("mean")


def score_against_reference(
    candidate: dict, reference: dict, nominal: Sequence[str], nominal_bound: float = NOMINAL_BOUND
) -> dict:
    """Score of ``candidate`` against ``reference``, both ``{scenario: metrics}`` aggregates of one
    controller (:func:`hwbc.compare.aggregate`'s inner level); ``nominal``: the perturbation-free scenarios.

    Returns a dict: ``value`` (higher is better; see the module docstring), ``wins``, ``losses``
    (scenario lists), ``mean_log_ratio``, ``nominal_ratio`` (largest RMSE ratio on a nominal scenario),
    ``nominal_ok``, ``survived`` / ``reference_survived`` (survival rates summed over scenarios),
    ``tracking_sum`` / ``reference_tracking_sum`` (sum of both RMSEs over all scenarios) and ``scenarios``
    (``{scenario: [survival rate, linear RMSE, yaw-rate RMSE]}`` of the candidate).
    """
    wins: list[str] = []
    losses: list[str] = []
    log_ratios: list[float] = []
    nominal_ratio = 0.0
    for sc, ref in reference.items():
        cand = candidate[sc]
        ratios = []
        for m in _TRACKING:
            c, r = _mean(cand, m), _mean(ref, m)
            if c is None or r is None:
                continue
            ratios.append(max(c, _RMSE_FLOOR) / max(r, _RMSE_FLOOR))
        s_c, s_r = cand["survival_rate"], ref["survival_rate"]
        if sc in nominal:
            # A fall where the reference walks is outside any bound on nominal tracking.
            nominal_ratio = max([nominal_ratio, *ratios, math.inf if s_c < s_r - 1e-9 else 0.0])
            continue
        if s_c > s_r + 1e-9 or (abs(s_c - s_r) <= 1e-9 and ratios and all(x < 1.0 for x in ratios)):
            wins.append(sc)
        elif s_c < s_r - 1e-9:
            losses.append(sc)
        log_ratios += [math.log(x) for x in ratios]
    mean_log_ratio = float(np.mean(log_ratios)) if log_ratios else 0.0
    nominal_ok = nominal_ratio <= 1.0 + nominal_bound + 1e-12
    value = len(wins) - len(losses) - 0.5 * math.tanh(mean_log_ratio)
    if not nominal_ok:
        # Below every sample within the bound (those score > -n_scenarios - 0.5), ordered by the excess
        # (a nominal fall: the lowest score, still finite for the storage).
        value = -len(reference) - 1.0 - min(nominal_ratio - 1.0 - nominal_bound, 100.0)

    def tracking_sum(aggs: dict) -> float:
        return float(sum(_mean(a, m) or 0.0 for a in aggs.values() for m in _TRACKING))

    return {
        "value": float(value),
        "wins": wins,
        "losses": losses,
        "mean_log_ratio": mean_log_ratio,
        "nominal_ratio": float(nominal_ratio),
        "nominal_ok": bool(nominal_ok),
        "survived": float(sum(candidate[s]["survival_rate"] for s in reference)),
        "reference_survived": float(sum(a["survival_rate"] for a in reference.values())),
        "tracking_sum": tracking_sum({s: candidate[s] for s in reference}),
        "reference_tracking_sum": tracking_sum(reference),
        # Per scenario: (survival rate, linear RMSE, yaw-rate RMSE) of the candidate.
        "scenarios": {
            s: [candidate[s]["survival_rate"], *(_mean(candidate[s], m) for m in _TRACKING)] for s in reference
        },
    }


def eligible(score: dict) -> bool:
    """True when a re-ranked config may be chosen (:func:`score_against_reference`'s dict): nominal
    within the bound, no survival loss, tracking sum <= the reference's (the untuned config: always)."""
    return bool(
        score["nominal_ok"] and not score["losses"] and score["tracking_sum"] <= score["reference_tracking_sum"] + 1e-12
    )


def _distributions(space: Sequence[Param] = SEARCH_SPACE) -> dict:
    import optuna

    return {p.name: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log) for p in space}


def _trial_params(t) -> dict:
    """A trial's full parameter point: its samples (projected, :func:`project_params`) and the parameters
    its study held fixed (``user_attrs["fixed"]``; trial 0: their untuned values)."""
    return {**t.user_attrs.get("fixed", {}), **project_params(t.params)}


def _suggest(trial, p: Param) -> float:
    return float(trial.suggest_float(p.name, p.low, p.high, log=p.log))


def _episodes(
    robot: str, scs: dict[str, Scenario], seeds: list[int], params: dict | None, dt: float, workers: int
) -> dict:
    """Aggregates ``{scenario: metrics}`` of the classical controller with ``params`` (None: untuned)."""
    opts = {"variant": "untuned"} if params is None else {"params": dict(params)}
    jobs = [
        EpisodeJob(i, robot, "classical", sc, seed, opts, dt)
        for i, (sc, seed) in enumerate((sc, seed) for sc in scs.values() for seed in seeds)
    ]
    episodes = _run_all(jobs, max(1, min(workers, len(jobs))), progress=False)
    return {sc: by_ctrl["classical"] for sc, by_ctrl in aggregate(episodes).items()}


def _study_description(
    robot: str,
    scenario_file: Path | Sequence[Path],
    scs: dict[str, Scenario],
    seeds: list[int],
    dt: float,
    space: Sequence[Param] = SEARCH_SPACE,
    fixed: dict[str, float] | None = None,
    local: float | None = None,
) -> dict:
    # A restricted search's fixed values and trust-region factor are part of what it is; an unrestricted
    # one's description has neither key, so the studies from before these options keep their fingerprints.
    restriction = {**({"fixed": dict(fixed)} if fixed else {}), **({"local": float(local)} if local else {})}
    return {
        "robot": robot,
        "controller": "classical",
        # One file: its path (the form of every study before several files were allowed); several: a list.
        "scenario_file": str(scenario_file) if isinstance(scenario_file, Path) else [str(f) for f in scenario_file],
        "scenarios": {k: s.to_dict() for k, s in scs.items()},
        "seeds": seeds,
        "dt": dt,
        "search_space": [asdict(p) for p in space],
        "nominal_bound": NOMINAL_BOUND,
        **restriction,
    }


def _fingerprint(desc: dict) -> str:
    # The scenario file's path is not part of what the study is: a copied file is the same study.
    key = {k: v for k, v in desc.items() if k != "scenario_file"}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]


def _prepare_dir(out: Path, fingerprint: str | Sequence[str], resume: bool, overwrite: bool) -> bool:
    """Check ``out`` for this study; returns True when it already holds it (the run continues it).
    ``fingerprint``: this study's, or several (the current space's and the legacy space's: either is it).

    Raises:
        OutputError: ``out`` holds another study (without ``overwrite``) or other files, or ``resume`` and
            no study is there.
    """
    existing = out / "study.json"
    if existing.is_file():
        try:
            fps = (fingerprint,) if isinstance(fingerprint, str) else tuple(fingerprint)
            same = json.loads(existing.read_text()).get("fingerprint") in fps
        except (json.JSONDecodeError, AttributeError):
            same = False
        if same and not overwrite:
            return True
        if not overwrite:
            raise OutputError(
                f"--out folder {out} holds a different study (other robot, scenarios, seeds or search space); "
                "pass --overwrite to replace it or choose another folder"
            )
    elif resume:
        raise OutputError(f"--resume: --out folder {out} holds no study to continue")
    check_output_dir(out, "--out folder", overwrite=overwrite, markers=TUNE_MARKERS)
    if overwrite and out.is_dir():
        import shutil

        shutil.rmtree(out)
    return False


def _load_scenario_files(files: Sequence[Path], robot_name: str, duration_s: float | None, flag: str) -> dict:
    """The scenarios of ``files`` (in order), scaled for ``robot_name`` (and cut to ``duration_s``).

    Raises:
        FileNotFoundError: a file is missing. ValueError: unreadable scenarios, or a name in two files
            (``flag`` names the option in the message).
    """
    scs: dict[str, Scenario] = {}
    for f in files:
        if not f.is_file():
            raise FileNotFoundError(f"scenario file not found: {f}")
        loaded = {k: s.scaled(robot_name) for k, s in load_scenarios(f).items()}
        if clash := sorted(set(loaded) & set(scs)):
            raise ValueError(f"{flag}: scenario(s) {', '.join(clash)} are in two of the files ({f})")
        scs.update(loaded)
    if duration_s is not None:
        scs = {k: s.with_duration(duration_s) for k, s in scs.items()}
    return scs


def tune(
    robot: str,
    scenario_file: str | os.PathLike | Sequence[str | os.PathLike],
    trials: int = 60,
    seeds: int = 1,
    out_dir: str | os.PathLike = "out/tune",
    workers: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    duration_s: float | None = None,
    sampler_seed: int = 0,
    dt: float = 0.002,
    rerank: int = 0,
    rerank_seeds: int = 3,
    rerank_extra: str | os.PathLike | None = None,
    fixed: dict[str, float] | None = None,
    local: float | None = None,
    rerank_include: Sequence[str | os.PathLike] | None = (),
) -> dict:
    """Run (or continue) a search until the study holds ``trials`` complete trials; returns the best config
    document written to ``out_dir/best_config.json``.

    Args:
        robot: registered robot. scenario_file: scenarios (:func:`hwbc.scenarios.load_scenarios` YAML), or
            several such files: the study runs all their scenarios (names distinct across the files), so
            a file kept for another purpose (the residual's checkpoint choice) need not change to add
            scenarios to a search. One file in a list is the same study as that file alone.
        trials: complete trials the study should hold at the end (the untuned trial 0 counts); a rerun
            of a finished study with a larger number continues it.
        seeds: seeds 0 .. seeds-1 per scenario.
        out_dir: the study folder (see the module docstring).
        workers: episode worker processes (default: one per core; 1 = in-process).
        resume: refuse to start a new study (``out_dir`` must hold this one).
        overwrite: replace a folder that holds another study.
        duration_s: run every scenario for this long instead (a shorter search; later events do not happen).
        sampler_seed: TPE's seed (offset by the trials already in the study, so a continued study does not
            repeat its first samples).
        rerank: after the search, re-run the top ``rerank`` trials on ``rerank_seeds`` seeds and choose the
            best config by that ranking (0: the study's best; see the module docstring).
        rerank_seeds: seeds 0 .. rerank_seeds-1 of the re-ranking; more than ``seeds``.
        rerank_extra: a scenario file whose scenarios the re-ranking runs besides the study's (names
            distinct from the study's); None: the study's scenarios only.
        rerank_include: tuned-parameter files (:func:`wbc.search_space.load_tuned`; ``speed_schedule_mps``
            included) the re-ranking scores besides the study's trials, each a row labelled by its path.
        fixed: ``{name: value}`` held constant, not sampled (e.g. ``wbc_mu_ratio`` 1: the WBC's cone
            never narrowed); trial 0 stays the untuned config.
        local: a local search: every range narrowed to ``[u / local, u * local]`` around the untuned
            value ``u`` (:func:`wbc.search_space.restrict_space`); None: the declared ranges.

    Raises:
        ValueError: unknown robot, unreadable scenarios, a scenario name in two files, trials/seeds < 1,
            rerank < 0, rerank_seeds <= seeds, a bad ``fixed`` or ``local`` (restrict_space),
            rerank_extra without rerank or with a scenario name of the study's, rerank_include without
            rerank, twice the same file, or a file that is not a valid tuned file of this robot
            (FileNotFoundError: missing); :class:`robots.io.OutputError` for the folder (see
            :func:`_prepare_dir`).
    """
    import optuna
    from tqdm import tqdm

    if int(trials) < 1 or int(seeds) < 1:
        raise ValueError(f"--trials and --seeds must be >= 1, got {trials} and {seeds}")
    if int(rerank) < 0:
        raise ValueError(f"--rerank must be >= 0 (0: no re-ranking), got {rerank}")
    if int(rerank) > 0 and int(rerank_seeds) <= int(seeds):
        raise ValueError(f"--rerank-seeds must exceed --seeds ({seeds}) to rank on more draws, got {rerank_seeds}")
    rob = load_robot(robot, dt=dt)
    name = rob.config.name
    files = [Path(scenario_file)] if isinstance(scenario_file, str | os.PathLike) else [Path(f) for f in scenario_file]
    if not files:
        raise ValueError("--scenario-file: at least one scenario file is needed")
    scs = _load_scenario_files(files, name, duration_s, "--scenario-file")
    # The study's description keeps one file as a path (older studies' form), several as a list.
    study_files: Path | list[Path] = files[0] if len(files) == 1 else files
    extra: dict[str, Scenario] = {}
    if rerank_extra is not None:
        if int(rerank) == 0:
            raise ValueError("--rerank-extra-scenarios needs --rerank K (it adds scenarios to the re-ranking)")
        extra = _load_scenario_files([Path(rerank_extra)], name, duration_s, "--rerank-extra-scenarios")
        if clash := sorted(set(extra) & set(scs)):
            raise ValueError(f"--rerank-extra-scenarios: scenario(s) {', '.join(clash)} are in the study's file too")
    included = _load_included(rob, rerank_include, int(rerank))
    seed_list = list(range(int(seeds)))
    base = untuned_values(_untuned(rob))
    fixed_p = check_params(fixed or {}, "--fix")
    space = restrict_space(base, fixed_p, local)
    desc = _study_description(name, study_files, scs, seed_list, dt, space, fixed_p, local)
    fp = _fingerprint(desc)
    # A study that searched the legacy space (contact_mu included) is the same study: it continues, and its
    # trials are used projected (wbc.search_space.project_params); new trials sample SEARCH_SPACE.
    legacy_fp = (
        _fingerprint(_study_description(name, study_files, scs, seed_list, dt, LEGACY_SPACE))
        if not fixed_p and local is None
        else fp
    )
    out = Path(out_dir)
    continuing = _prepare_dir(out, (fp, legacy_fp), resume, overwrite)
    if continuing and json.loads((out / "study.json").read_text()).get("fingerprint") == legacy_fp:
        fp = legacy_fp  # the storage's study name
    out.mkdir(parents=True, exist_ok=True)
    if not continuing:
        atomic_write_json(out / "study.json", {**desc, "fingerprint": fp})
    n_workers = (os.cpu_count() or 1) if workers is None else max(1, int(workers))
    nominal = [k for k, s in scs.items() if is_nominal(s)]

    ref_file = out / "reference.json"
    if ref_file.is_file():
        reference = json.loads(ref_file.read_text())["aggregates"]
    else:
        reference = _episodes(name, scs, seed_list, None, dt, n_workers)
        atomic_write_json(ref_file, {"aggregates": reference, "nominal": nominal})

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(
        f"sqlite:///{out.resolve() / 'study.db'}", engine_kwargs={"connect_args": {"timeout": 60}}
    )
    study_name = f"{name}-classical-{fp}"
    study = optuna.create_study(study_name=study_name, storage=storage, direction="maximize", load_if_exists=True)
    if not study.trials:
        # Trial 0 = the untuned config: its score against itself is known without running it. Its fixed
        # parameters keep their untuned values (a fixed value other than the untuned one is a sample's).
        ref_score = score_against_reference(reference, reference, nominal)
        study.add_trial(
            optuna.trial.create_trial(
                params={p.name: base[p.name] for p in space},
                distributions=_distributions(space),
                value=ref_score["value"],
                user_attrs={"score": ref_score, "fixed": {k: base[k] for k in fixed_p}},
            )
        )
    study.sampler = optuna.samplers.TPESampler(
        seed=int(sampler_seed) + len(study.trials), multivariate=True, n_startup_trials=10
    )

    def objective(trial) -> float:
        params = {**fixed_p, **{p.name: _suggest(trial, p) for p in space}}
        trial.set_user_attr("fixed", fixed_p)
        score = score_against_reference(_episodes(name, scs, seed_list, params, dt, n_workers), reference, nominal)
        trial.set_user_attr("score", score)
        return score["value"]

    def n_complete() -> int:
        return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))

    done = n_complete()
    failed = 0
    bar = tqdm(total=int(trials), initial=min(done, int(trials)), desc="trials", unit="trial", disable=not progress)
    try:
        while done < int(trials):
            # One trial at a time, so that other processes' trials count towards the total too.
            study.optimize(objective, n_trials=1, catch=(ValueError, RuntimeError, FloatingPointError))
            now = n_complete()
            # A sample the controller refuses fails its trial (Optuna records it as FAIL) and the search
            # goes on; a search where nothing completes stops.
            failed = failed + 1 if now == done else 0
            if failed > 10:
                raise RuntimeError(f"{failed} trials in a row failed; see {out / 'study.db'} (optuna trial states)")
            bar.update(max(0, min(now, int(trials)) - bar.n))
            bar.set_postfix(best=f"{study.best_value:.3f}")
            done = now
    finally:
        bar.close()
    doc = write_summary(study, out, desc, nominal)
    if int(rerank) > 0:
        rr_scs = {**scs, **extra}
        rr_nominal = [k for k, s in rr_scs.items() if is_nominal(s)]
        ranking = rerank_trials(
            study,
            name,
            rr_scs,
            list(range(int(rerank_seeds))),
            int(rerank),
            out,
            dt,
            n_workers,
            rr_nominal,
            progress,
            include=included,
        )
        doc = _apply_rerank(doc, ranking, out, None if rerank_extra is None else str(rerank_extra))
    return doc


def _load_included(rob, files: Sequence[str | os.PathLike] | None, rerank: int) -> list[dict]:
    """The ``--rerank-include`` files as candidate rows' configs: ``{"file": path as given, "params",
    "speed_schedule_mps"}`` (the schedule None when the file has none), each checked to build this robot's
    controller config, so that bad input fails before anything runs or is written.

    Raises:
        ValueError: files without ``rerank``, a file twice, not a tuned file of this robot (other robot,
            bad params or schedule; :func:`wbc.search_space.load_tuned`). FileNotFoundError: missing.
    """
    from wbc.search_space import classical_config, load_tuned

    files = [str(f) for f in files or ()]
    if files and rerank == 0:
        raise ValueError("--rerank-include needs --rerank K (it adds a config to the re-ranking)")
    if twice := sorted({f for f in files if files.count(f) > 1}):
        raise ValueError(f"--rerank-include: {', '.join(twice)} given twice")
    out = []
    for f in files:
        try:
            data = load_tuned(rob.config.name, f)
            sched = data.get("speed_schedule_mps")
            classical_config(rob, params=data["params"], speed_schedule_mps=sched)
        except (ValueError, FileNotFoundError) as e:
            raise type(e)(f"--rerank-include: {e}") from None
        out.append({"file": f, "params": dict(data["params"]), "speed_schedule_mps": sched})
    return out


# ---------------------------------------------------------------------------------------------- re-ranking
def _episode_key(
    params: dict | None, scenario: str, seed: int, speed_schedule_mps: Sequence[float] | None = None
) -> str:
    """Cache key of one re-ranking episode: the parameters (None: untuned), scenario, seed and speed
    schedule (``[v_tuned, v_untuned]`` [m/s] of an included tuned file; None: not scheduled). An unscheduled
    config's key is the one from before schedules (its cached episodes stay valid); a scheduled one's
    differs from the same parameters unscheduled (other episodes)."""
    p = None if params is None else {k: float(params[k]) for k in sorted(params)}
    key: list = [p, scenario, int(seed)]
    if speed_schedule_mps is not None:
        key.append([float(v) for v in speed_schedule_mps])
    return hashlib.sha256(json.dumps(key).encode()).hexdigest()[:16]


def _slim(ep: dict) -> dict:
    """What :func:`hwbc.compare.aggregate` reads of an episode (the cache keeps no logs, traces or timings)."""
    return {
        "scenario": ep["scenario"],
        "controller": ep["controller"],
        "seed": ep["seed"],
        "fell": bool(ep["fell"]),
        "fall_time_s": ep["fall_time_s"],
        # No wall-clock metrics: a cached episode is the same whichever run produced it.
        "metrics": {
            k: v
            for k, v in ep["metrics"].items()
            if k not in TIMING_METRICS and (v is None or isinstance(v, int | float))
        },
    }


def rerank_trials(
    study,
    robot: str,
    scs: dict[str, Scenario],
    seeds: list[int],
    k: int,
    out: Path,
    dt: float,
    workers: int,
    nominal: list[str],
    progress: bool = True,
    include: Sequence[dict] = (),
) -> list[dict]:
    """Score the study's top ``k`` complete trials (trial 0 excepted) and the ``include``d configs on
    ``seeds`` against the untuned config (trial 0) on the same episodes; returns the rows (trial 0
    included: score 0), best first (eligible rows, :func:`eligible`, before the others), ties by the study
    score, trials before included files (see :func:`rerank_table`): ``trial`` (None for an included
    file), ``study_value`` (None for an included file), ``params``, ``score``
    (:func:`score_against_reference`'s dict) and, for an included file, ``file`` and, when it has one,
    ``speed_schedule_mps``.

    ``include``: ``{"file": label, "params", "speed_schedule_mps": [v_tuned, v_untuned] or None}`` each
    (:func:`_load_included`), run as ``hwbc compare``'s classical controller with these options.

    Episodes are cached in ``out/rerank/episodes.json`` one trial at a time (interrupted: what ran is kept).
    """
    import optuna
    from tqdm import tqdm

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    ranked = sorted((t for t in complete if t.number != 0), key=lambda t: (-t.value, t.number))[:k]
    cache_file = out / "rerank" / "episodes.json"
    cache: dict[str, dict] = json.loads(cache_file.read_text()) if cache_file.is_file() else {}
    cache_file.parent.mkdir(parents=True, exist_ok=True)
    # The key names a scenario, not its definition: episodes of a scenario defined otherwise than when they
    # ran are dropped (a cache from before this record holds the study's scenarios, fingerprinted).
    defs_file = out / "rerank" / "scenarios.json"
    defs: dict[str, dict] = json.loads(defs_file.read_text()) if defs_file.is_file() else {}
    changed = {sc for sc in scs if sc in defs and defs[sc] != scs[sc].to_dict()}
    cache = {key: ep for key, ep in cache.items() if ep["scenario"] not in changed}
    atomic_write_json(defs_file, {**defs, **{sc: s.to_dict() for sc, s in scs.items()}})
    # (id, params, schedule): id = the trial number (None: the untuned) or an included file's label.
    # A legacy study's trials searched contact_mu: they run projected (the profile's value).
    configs: list[tuple[int | str | None, dict | None, list | None]] = [
        (None, None, None),
        *((t.number, _trial_params(t), None) for t in ranked),
        *((inc["file"], dict(inc["params"]), inc["speed_schedule_mps"]) for inc in include),
    ]
    pairs = [(sc, seed) for sc in scs for seed in seeds]
    total = len(configs) * len(pairs)
    cached = sum(_episode_key(p, sc, seed, v) in cache for _, p, v in configs for sc, seed in pairs)
    bar = tqdm(total=total, initial=cached, desc="re-rank episodes", unit="ep", disable=not progress)
    aggregates: dict[int | str | None, dict] = {}
    try:
        for ident, params, sched in configs:
            todo = [(sc, seed) for sc, seed in pairs if _episode_key(params, sc, seed, sched) not in cache]
            if todo:
                opts: dict = {"variant": "untuned"} if params is None else {"params": dict(params)}
                if sched is not None:
                    opts["speed_schedule_mps"] = list(sched)
                jobs = [EpisodeJob(i, robot, "classical", scs[sc], seed, opts, dt) for i, (sc, seed) in enumerate(todo)]
                for (sc, seed), ep in zip(
                    todo, _run_all(jobs, max(1, min(workers, len(jobs))), progress=False), strict=True
                ):
                    cache[_episode_key(params, sc, seed, sched)] = _slim(ep)
                # One config's episodes at a time: an interrupted re-ranking keeps the configs that finished.
                atomic_write_json(cache_file, cache)
                bar.update(len(todo))
            episodes = [cache[_episode_key(params, sc, seed, sched)] for sc, seed in pairs]
            aggregates[ident] = {sc: by_ctrl["classical"] for sc, by_ctrl in aggregate(episodes).items()}
    finally:
        bar.close()
    reference = aggregates[None]
    ref_row = score_against_reference(reference, reference, nominal)
    # The untuned config (trial 0, scored 0 by construction) is a candidate too, as in the study: when no
    # re-ranked trial beats it on more seeds, it stays the choice.
    untuned = next((t for t in complete if t.number == 0), None)
    rows = [
        {
            "trial": t.number,
            "study_value": float(t.value),
            "params": _trial_params(t),
            "score": score_against_reference(aggregates[t.number], reference, nominal),
        }
        for t in ranked
    ]
    if untuned is not None:
        rows.append(
            {
                "trial": 0,
                "study_value": float(untuned.value),
                "params": _trial_params(untuned),
                "score": ref_row,
            }
        )
    for inc in include:
        sched = inc["speed_schedule_mps"]
        rows.append(
            {
                "trial": None,
                "file": inc["file"],
                "study_value": None,
                "params": dict(inc["params"]),
                **({} if sched is None else {"speed_schedule_mps": list(sched)}),
                "score": score_against_reference(aggregates[inc["file"]], reference, nominal),
            }
        )

    def order(r: dict) -> tuple:
        # An included file has no study score: at an equal re-ranked score it ranks after the trials.
        study_value = -math.inf if r["study_value"] is None else r["study_value"]
        trial = math.inf if r["trial"] is None else r["trial"]
        return (not eligible(r["score"]), -r["score"]["value"], -study_value, trial, r.get("file", ""))

    # Eligible rows first (the untuned is one), then by score: an ineligible trial is never chosen.
    rows.sort(key=order)
    atomic_write_json(
        out / "rerank" / "ranking.json",
        {
            "seeds": seeds,
            "k": k,
            "scenarios": list(scs),
            **({"include": [inc["file"] for inc in include]} if include else {}),
            "reference": ref_row,
            "rows": rows,
        },
    )
    return rows


def row_label(row: dict) -> str:
    """A re-ranking row's name: its trial number (``0 (untuned)``) or its included file (and schedule)."""
    if row.get("trial") is None:
        sched = row.get("speed_schedule_mps")
        return row["file"] + ("" if sched is None else f" (speed schedule {sched[0]:g}-{sched[1]:g} m/s)")
    return "0 (untuned)" if row["trial"] == 0 else str(row["trial"])


def rerank_table(rows: list[dict]) -> str:
    """Markdown table of a re-ranking (rows as :func:`rerank_trials` returns them, best first; a row is
    named by :func:`row_label`): study score (an included file: none),
    re-ranked score, wins / survival losses, survival (summed over scenarios), tracking sum, nominal ratio,
    and per scenario survival rate / linear / yaw-rate RMSE."""
    if not rows:
        return ""
    scenarios = list(rows[0]["score"]["scenarios"])
    head = [
        # A row is a trial, the untuned config or an included file (--rerank-include).
        "trial or file" if any(r.get("trial") is None for r in rows) else "trial",
        "study score (1 seed)",
        "re-ranked score",
        "wins",
        "survival losses",
        "eligible",
        "survived",
        "tracking sum",
        "nominal ratio",
        *scenarios,
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cells(label: str, study_value: str, s: dict) -> list[str]:
        per = [
            f"{v[0]:.2f} / {v[1]:.3f} / {v[2]:.3f}" if v[1] is not None and v[2] is not None else f"{v[0]:.2f} / – / –"
            for v in (s["scenarios"][sc] for sc in scenarios)
        ]
        return [
            label,
            study_value,
            f"{s['value']:.3f}",
            ", ".join(s["wins"]) or "–",
            ", ".join(s["losses"]) or "–",
            "yes" if eligible(s) else "no",
            f"{s['survived']:g}",
            f"{s['tracking_sum']:.4f}",
            f"{s['nominal_ratio']:.3f}",
            *per,
        ]

    for r in rows:
        study_value = "–" if r["study_value"] is None else f"{r['study_value']:.3f}"
        lines.append("| " + " | ".join(cells(row_label(r), study_value, r["score"])) + " |")
    return "\n".join(lines) + "\n"


def _apply_rerank(doc: dict, rows: list[dict], out: Path, extra_file: str | None = None) -> dict:
    """``doc`` (:func:`write_summary`'s) with the re-ranking's best config, its score and the table;
    rewrites ``best_config.json`` and writes ``rerank.md``. ``extra_file``: the re-ranking's extra
    scenario file (``--rerank-extra-scenarios``), if any. A chosen included file's ``speed_schedule_mps``
    goes into ``best_config.json`` beside its parameters (copied to ``wbc/tuned/`` it runs as scored)."""
    ranking = json.loads((out / "rerank" / "ranking.json").read_text())
    best = rows[0]
    seeds = ranking["seeds"]
    include = ranking.get("include", [])
    sched = best.get("speed_schedule_mps")
    head = {"robot": doc["robot"], "params": dict(best["params"])}
    if sched is not None:
        head["speed_schedule_mps"] = list(sched)
    rest = {k: v for k, v in doc.items() if k not in ("robot", "params", "speed_schedule_mps")}
    doc = {
        **head,
        **rest,
        "score": best["score"],
        "study_score": doc["score"],
        "rerank": {
            "k": ranking["k"],
            "seeds": seeds,
            "scenarios": ranking.get("scenarios", doc["study"]["scenarios"]),
            "extra_scenario_file": extra_file,
            **({"include": include, "best_file": best.get("file")} if include else {}),
            "best_trial": best["trial"],
            "study_best_trial": doc["study"]["best_trial"],
            "rows": [
                {
                    "trial": r["trial"],
                    **{k: r[k] for k in ("file", "speed_schedule_mps") if k in r},
                    "study_value": r["study_value"],
                    **{
                        k: r["score"][k]
                        for k in ("value", "wins", "losses", "survived", "tracking_sum", "nominal_ratio")
                    },
                    "eligible": eligible(r["score"]),
                }
                for r in rows
            ],
            "reference": {k: ranking["reference"][k] for k in ("survived", "tracking_sum")},
        },
    }
    doc["study"] = {
        **doc["study"],
        "command": f"{doc['study']['command']} --rerank {ranking['k']} --rerank-seeds {len(seeds)}"
        + (f" --rerank-extra-scenarios {extra_file}" if extra_file else "")
        + "".join(f" --rerank-include {f}" for f in include),
    }
    table = rerank_table(rows)
    who = f", the untuned and {len(include)} included file(s)" if include else " and the untuned"
    atomic_write_text(
        out / "rerank.md",
        f"# Re-ranking of {doc['study']['name']}: top {ranking['k']} trials{who} on seeds "
        f"{seeds}\n\n`{doc['study']['command']}`\n\nBest first; per scenario: survival rate / lin. vel. RMSE [m/s] / "
        f"yaw-rate RMSE [rad/s] (means over the seeds). Eligible: no survival loss, tracking sum <= the "
        f"untuned's, nominal within the bound. Chosen (the best eligible): "
        f"{'trial ' if best['trial'] is not None else ''}{row_label(best)} "
        f"(the 1-seed study's best: trial {doc['study']['best_trial']}).\n\n{table}",
    )
    atomic_write_json(out / "best_config.json", doc)
    return doc


def _untuned(rob):
    from wbc.search_space import classical_config

    return classical_config(rob, "untuned")


def _scenario_file_flags(files: str | list[str]) -> str:
    """``--scenario-file A [--scenario-file B ...]`` for a study description's ``scenario_file``."""
    return " ".join(f"--scenario-file {f}" for f in ([files] if isinstance(files, str) else files))


def write_summary(study, out: Path, desc: dict, nominal: list[str]) -> dict:
    """Write ``best_config.json`` and ``history.png`` for ``study`` into ``out``; returns the document."""
    import optuna

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    best = study.best_trial
    doc = {
        "robot": desc["robot"],
        "params": _trial_params(best),
        # The tuned config becomes the ``classical`` controller's only by editing this to true after a
        # comparison on every scenario (wbc/search_space.py).
        "default": False,
        "score": best.user_attrs.get("score"),
        "study": {
            "name": study.study_name,
            "storage": str(out / "study.db"),
            "trials": len(study.trials),
            "complete": len(complete),
            "best_trial": best.number,
            "sampler": "TPE (multivariate, 10 startup trials)",
            "scenario_file": desc["scenario_file"],
            "scenarios": list(desc["scenarios"]),
            "nominal_scenarios": nominal,
            "seeds": desc["seeds"],
            "nominal_bound": desc["nominal_bound"],
            "command": (
                f"hwbc tune {desc['robot']} --controller classical {_scenario_file_flags(desc['scenario_file'])} "
                f"--trials {len(complete)} --seeds {len(desc['seeds'])}"
                + "".join(f" --fix {k}={v:g}" for k, v in desc.get("fixed", {}).items())
                + (f" --local {desc['local']:g}" if "local" in desc else "")
            ),
        },
    }
    atomic_write_json(out / "best_config.json", doc)
    _plot_history(complete, out / "history.png")
    return doc


def _plot_history(trials: list, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robots.io import atomic_write_bytes

    n = np.array([t.number for t in trials])
    v = np.array([t.value for t in trials])
    ok = np.array([bool((t.user_attrs.get("score") or {}).get("nominal_ok", True)) for t in trials])
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(n[ok], v[ok], "o", ms=4, alpha=0.7, label="trial")
    ax.plot(n[~ok], v[~ok], "x", ms=4, color="0.5", label="nominal outside the bound")
    ax.step(n, np.maximum.accumulate(v), where="post", color="C3", label="best so far")
    ax.axhline(0.0, color="0.5", lw=0.8, ls="--", label="untuned (trial 0)")
    ax.set_xlabel("trial")
    ax.set_ylabel("score (higher is better)")
    ax.set_title("hwbc tune: wins - survival losses - 0.5 tanh(mean log RMSE ratio)", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
