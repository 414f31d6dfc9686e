"""The Ray backend (robots.cluster, rl_residual.ray_vec_env): the same numbers as the local backend, a
failed or killed task retried once and then reported, a dead env worker reported, a clear error without Ray.

One local Ray instance (2 CPUs, no dashboard, a 100 MB object store) serves the whole module.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import hwbc.compare
from hwbc.cli import main
from hwbc.compare import compare, run_job, strip_timing
from hwbc.scenarios import PushSpec, Scenario

# Both Ray instances of `pytest -n 2` would start on the same 2 cores: keep the module on one worker.
pytestmark = pytest.mark.xdist_group("ray")

SHORT_PUSH = Scenario(
    "short_push",
    1.0,
    ((0.0, 0.0, 0.0, 0.0), (0.5, 0.2, 0.0, 0.0)),
    pushes=(PushSpec(0.3, 0.2, 90.0, 0.1),),
    push_direction_jitter_deg=20.0,
    obs_noise=0.5,
    description="a walk with a lateral push at 0.3 s (its direction and the sensor noise drawn per seed)",
)


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="the Ray backend needs the ray extra (pip install '.[ray]')")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        object_store_memory=100 * 1024**2,
        configure_logging=False,
    )
    # The fault-injecting task functions below live in this test module, which Ray workers cannot import.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    ray.shutdown()


# ------------------------------------------------------------------------------------------ compare
def test_compare_on_ray_gives_the_local_numbers(tmp_path, ray_instance):
    kw = {"scenarios": [SHORT_PUSH], "seeds": 2, "progress": False, "plots": False}
    local = compare("go2", ["classical", "hybrid"], out_dir=tmp_path / "local", workers=1, **kw)
    on_ray = compare("go2", ["classical", "hybrid"], out_dir=tmp_path / "ray", backend="ray", **kw)
    assert strip_timing(local) == strip_timing(on_ray)
    assert _without_timing_aggregates(local) == _without_timing_aggregates(on_ray)
    eps = on_ray["episodes"]
    assert [(e["controller"], e["seed"]) for e in eps] == [(c, s) for s in (0, 1) for c in ("classical", "hybrid")]
    # Real episodes: the push happened and was survived, and the seeds gave different runs.
    assert all(not e["fell"] and e["metrics"]["pushes_survived"] == 1 for e in eps)
    assert eps[0]["perturbations"]["pushes"] != eps[2]["perturbations"]["pushes"]
    assert eps[0]["metrics"]["lin_vel_rmse"] != eps[2]["metrics"]["lin_vel_rmse"]
    assert "errors" not in on_ray


def _without_timing_aggregates(results: dict) -> dict:
    return {
        sc: {c: {m: v for m, v in agg.items() if m not in hwbc.compare.TIMING_METRICS} for c, agg in by_c.items()}
        for sc, by_c in results["aggregates"].items()
    }


def _kill_worker_on_seed_1(job):
    """``run_job``, except that the worker process dies (as a crash or OOM kill would) on seed 1."""
    if job.seed == 1:
        os._exit(1)
    return run_job(job)


def test_an_episode_that_keeps_failing_is_an_error_row(tmp_path, monkeypatch, ray_instance):
    monkeypatch.setattr(hwbc.compare, "run_job", _kill_worker_on_seed_1)
    out = tmp_path / "cmp"
    res = compare(
        "go2", ["stand"], [SHORT_PUSH], seeds=2, out_dir=out, duration_s=0.2, progress=False, plots=False, backend="ray"
    )
    ok, failed = json.loads((out / "results.json").read_text())["episodes"]
    assert ok["seed"] == 0 and "error" not in ok and ok["simulated_s"] == pytest.approx(0.2)
    assert failed["seed"] == 1 and failed["attempts"] == 2 and "died" in failed["error"].lower()
    assert res["errors"] == [{"scenario": "short_push", "controller": "stand", "seed": 1, "error": failed["error"]}]
    assert res["aggregates"]["short_push"]["stand"]["torque_rms"]["n"] == 1  # the failed one is not averaged in
    assert "1 episode(s) failed" in (out / "results.md").read_text()


def _die_on_first_attempt(marker: str) -> str:
    path = Path(marker)
    if not path.exists():
        path.write_text("first attempt")
        os._exit(1)
    return f"{path.name}: second attempt"


def _raise_value_error(x: int) -> int:
    raise ValueError(f"bad input {x}")


def test_ray_map_retries_once_keeps_order_and_reports_progress(tmp_path, ray_instance):
    from robots.cluster import TaskFailure, ray_map

    done: list[int] = []
    markers = [str(tmp_path / f"m{i}") for i in range(3)]
    out = ray_map(_die_on_first_attempt, markers, on_done=done.append)
    assert out == [f"m{i}: second attempt" for i in range(3)]  # each worker died once, the retry ran it
    assert sorted(done) == [0, 1, 2]  # one progress tick per item, on its final result
    (failure,) = ray_map(_raise_value_error, [7])
    assert failure == TaskFailure("ValueError: bad input 7", 2)


# ------------------------------------------------------------------------------------------ training
def test_ray_env_workers_step_like_local_workers_and_a_dead_one_is_reported(ray_instance):
    from rl_residual.ray_vec_env import RayResidualVecEnv
    from rl_residual.vec_env import ResidualVecEnv

    kw = {"num_envs": 3, "mode": "hybrid", "num_workers": 2, "seed": 5}
    local = ResidualVecEnv("go2", **kw)
    remote = RayResidualVecEnv("go2", **kw)
    try:
        assert remote.envs_per_worker == local.envs_per_worker == (2, 1)
        for group in ("policy", "critic"):
            assert torch.equal(local.get_observations()[group], remote.get_observations()[group])
        # End the episodes a few steps in: the auto-reset inside step() must match as well.
        for env in (local, remote):
            env.episode_length_buf = torch.full((3,), env.max_episode_length - 3)
        gen = torch.Generator().manual_seed(0)
        dones = []
        for _ in range(5):
            actions = 0.2 * torch.randn(3, local.num_actions, generator=gen)
            (o1, r1, d1, e1), (o2, r2, d2, e2) = local.step(actions), remote.step(actions)
            for group in ("policy", "critic"):
                assert torch.equal(o1[group], o2[group])
            assert torch.equal(r1, r2) and torch.equal(d1, d2) and torch.equal(e1["time_outs"], e2["time_outs"])
            assert torch.equal(e1["reward_terms"], e2["reward_terms"])
            assert torch.equal(local.episode_length_buf, remote.episode_length_buf)
            dones.append(d2.numpy())
        assert np.all(np.isfinite(r2.numpy())) and np.stack(dones).any()  # the time limit did end episodes
        assert not torch.equal(o2["policy"][0], o2["policy"][1])  # environments differ (their own seeds)

        remote.kill_worker(1)
        with pytest.raises(RuntimeError, match=r"Ray env worker 1 \(envs 2\.\.2\) died"):
            remote.step(actions)
    finally:
        local.close()
        remote.close()


# ------------------------------------------------------------------------------------------ without Ray
@pytest.mark.parametrize("command", ["compare", "train"])
def test_backend_ray_without_ray_is_a_one_line_error(tmp_path, monkeypatch, capsys, command):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError, as when not installed
    assert main([command, "go2", "--backend", "ray", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "pip install 'hybrid-wbc[ray]'" in err
    assert not (tmp_path / "o").exists()
    assert main([command, "go2", "--ray-address", "auto", "--out", str(tmp_path / "o")]) == 2
    assert "--ray-address needs --backend ray" in capsys.readouterr().err
