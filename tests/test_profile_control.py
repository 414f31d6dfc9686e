"""Smoke test of benchmarks/profile_control.py: a short closed loop, every stage reported (no timings asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from benchmarks.profile_control import STAGES, _exclusive, _instrument, profile_once
from robots import load_robot
from robots.sim import Simulator, constant_command
from wbc import ClassicalController

ROOT = Path(__file__).resolve().parent.parent


def test_profile_reports_every_stage():
    out = profile_once("go2", 0.2, 0.5)
    assert not out["fell"]
    assert out["control_steps"] == 50  # 0.2 s at 250 Hz
    assert set(out["stages"]) == set(STAGES)
    # The MPC stages run on the MPC steps only (every mpc_every = 6 WBC periods), the others every step.
    assert out["stages"]["MPC solve"]["calls"] == out["mpc_solves"] == 9
    for name in STAGES:
        st = out["stages"][name]
        assert set(st) == {"calls", "median_us", "p99_us", "mean_us_per_step"}
        if not name.startswith("MPC"):
            assert st["calls"] == 50
    for key in ("control_step", "control_step_with_mpc", "control_step_without_mpc"):
        assert out[key]["median_us"] > 0.0


def test_instrumented_controller_gives_the_same_commands():
    """The timing wrappers change nothing: same commands as an untimed controller, bit for bit, and the
    exclusive stage times add up to the whole step."""
    robot = load_robot("go2")
    runs = []
    for timed in (False, True):
        controller = ClassicalController(robot)
        prof = _instrument(controller) if timed else None
        sim = Simulator(robot, controller, command=constant_command(0.5, 0.0, 0.0))
        log = sim.run(0.1)
        runs.append(np.concatenate([log.tau.ravel(), log.q_des.ravel()]))
    assert runs[0].tobytes() == runs[1].tobytes()
    for step in prof.steps:
        parts = _exclusive(step)
        assert sum(v for v in parts.values() if v is not None) == step["total"]


def test_bad_input_exits_2(tmp_path):
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "profile_control.py"), "--duration", "-1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    existing = tmp_path / "out.json"
    existing.write_text(json.dumps({"keep": 1}))
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "profile_control.py"), "--json", str(existing)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and json.loads(existing.read_text()) == {"keep": 1}
