"""The same command and seed gives the same result file in two processes (timings aside).

Two sources made runs differ in their last bits, growing to 1e-4 after 20 s of a perturbed closed loop:

- proxsuite's AVX2/AVX512 builds: results depend on where the heap puts ProxQP's work arrays
  (``qp/proxsuite_build.py``). The second process here starts with its heap shifted by one malloc
  and another hash seed, which changed the Go2 result after 3 s before the portable build was used.
- OpenBLAS's thread count: the CLI set it after numpy was imported, so a serial ``hwbc compare``
  ran two BLAS threads and its workers one (the MPC Hessian differed from 0.2 s on). The commands
  here run with the thread variables removed from the environment, so ``hwbc`` itself must set them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Measured wall-clock times: the only result fields that may differ between two identical runs.
TIMING_KEYS = frozenset({"wall_time_s", "realtime_factor", "control_ms_median", "control_ms_p99"})

# The second process: the heap shifted by one allocation before anything is imported.
_SHIFTED = (
    "import ctypes, runpy, sys; ctypes.CDLL(None).malloc(40); sys.argv = ['hwbc', *sys.argv[1:]]; "
    "runpy.run_module('hwbc.cli', run_name='__main__', alter_sys=True)"
)


def _env(hash_seed: str) -> dict[str, str]:
    env = {
        k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    }
    env.update(PYTHONPATH=str(ROOT), PYTHONHASHSEED=hash_seed, MUJOCO_GL="egl")
    return env


def _without_timings(obj):
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


def _canonical(path: Path) -> str:
    return json.dumps(_without_timings(json.loads(path.read_text())), sort_keys=True, indent=1)


def _run_pair(args_a: list[str], args_b: list[str], shift_b: bool = True) -> None:
    """Run ``hwbc ARGS`` in two processes at once (the second with a shifted heap and hash seed)."""
    cmd_b = [sys.executable, "-c", _SHIFTED, *args_b] if shift_b else [sys.executable, "-m", "hwbc.cli", *args_b]
    procs = [
        subprocess.Popen([sys.executable, "-m", "hwbc.cli", *args_a], env=_env("1"), cwd=ROOT, **_PIPES),
        subprocess.Popen(cmd_b, env=_env("2"), cwd=ROOT, **_PIPES),
    ]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]


_PIPES = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}


@pytest.mark.parametrize(
    "robot, args",
    [
        ("go2", ["--vx", "0.5", "--duration", "2", "--obs-noise", "1", "--latency-ms", "10", "--push-force", "40"]),
        ("g1", ["--vx", "0.3", "--duration", "1.5", "--obs-noise", "0.5", "--latency-ms", "10", "--push-force", "60"]),
    ],
)
def test_run_is_bit_identical_across_processes(tmp_path, robot, args):
    """`hwbc run` (classical MPC + WBC, observation noise, latency, a push at 1 s) twice."""
    args = ["run", robot, "--controller", "classical", *args, "--push-time", "1", "--seed", "3"]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    _run_pair([*args, "--json", str(a)], [*args, "--json", str(b)])
    ra = json.loads(a.read_text())
    # The run did what it says: noisy, pushed, and long enough for the push (a fall would end it early).
    assert ra["perturbations"]["obs_noise"] > 0 and ra["perturbations"]["pushes"]
    assert ra["simulated_s"] > 1.2
    assert ra["metrics"]["qp_failures"] is not None
    assert _canonical(a) == _canonical(b)


def test_compare_serial_equals_parallel(tmp_path):
    """`hwbc compare --workers 1` (episodes in the CLI process) == `--workers 2` (spawned workers)."""
    args = ["compare", "go2", "--controllers", "classical", "--scenarios", "combined", "--seeds", "1"]
    args += ["--duration", "1.2", "--no-progress"]
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    _run_pair([*args, "--workers", "1", "--out", str(serial)], [*args, "--workers", "2", "--out", str(parallel)], False)
    eps = [_without_timings(json.loads((d / "results.json").read_text())["episodes"]) for d in (serial, parallel)]
    assert len(eps[0]) == 1 and eps[0][0]["controller"] == "classical"
    assert eps[0][0]["perturbations"]["obs_noise"] > 0
    assert json.dumps(eps[0], sort_keys=True) == json.dumps(eps[1], sort_keys=True)
