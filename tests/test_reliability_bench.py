"""Smoke test of ``benchmarks/reliability.py --quick``: the soak runs, ends, and writes integer counts.

Not the acceptance thresholds (the full soak's table is in the README): a NaN burst may still stop a
controller today, which the watchdog must turn into a counted timeout rather than a hung soak.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "reliability.py"

COUNT_KEYS = (
    "episodes",
    "control_steps",
    "physics_steps",
    "nan_steps",
    "nonfinite_tau",
    "overlimit_tau",
    "invalid_commands",
    "exceptions",
    "hangs",
    "timeouts",
    "crashes",
    "falls",
)


def _run(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300
    )


def test_quick_soak_writes_integer_counts(tmp_path):
    out = tmp_path / "soak.json"
    proc = _run("--quick", "--json", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(out.read_text())
    assert set(data) >= {"settings", "rows", "skipped", "episodes", "wall_time_s"}
    assert data["settings"]["ranges"]["push_N"] == [0.0, 150.0]
    rows = {(r["robot"], r["controller"]): r for r in data["rows"]}
    assert set(rows) == {("go2", "classical"), ("go2", "stand")}
    for key, row in rows.items():
        for k in COUNT_KEYS:
            assert isinstance(row[k], int) and row[k] >= 0, (key, k, row[k])
        assert row["qp_failures"] is None or isinstance(row["qp_failures"], int)
        episodes = data["episodes"][f"{key[0]}/{key[1]}"]
        assert row["episodes"] == len(episodes) >= 1
        # Every count is the sum over the episodes; a finished episode has steps, a stopped one says why.
        for k in COUNT_KEYS:
            assert row[k] == sum(e[k] for e in episodes), (key, k)
        for e in episodes:
            assert e["control_steps"] > 0 or e["timeouts"] + e["exceptions"] + e["crashes"] == 1, e
            assert e["nan_steps"] <= e["control_steps"]
        # Whatever a NaN burst did, the harness never sent a non-finite or over-limit torque.
        assert row["nonfinite_tau"] == 0 and row["overlimit_tau"] == 0
    # The QP failures split into NaN-input calls (damped stand) and failed QPs built on finite input.
    c = rows[("go2", "classical")]
    assert c["qp_failures"] == c["nonfinite_inputs"] + c["qp_failures_finite_input"]
    assert c["nonfinite_inputs"] <= c["nan_steps"] and c["fallback_qp_answers"] >= 0
    # The standing PD controller has no QP, so no QP-failure count.
    assert rows[("go2", "stand")]["qp_failures"] is None
    assert rows[("go2", "stand")]["control_steps"] >= 40


def test_existing_output_is_refused(tmp_path):
    out = tmp_path / "soak.json"
    out.write_text("{}")
    proc = _run("--quick", "--json", str(out))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "exists" in proc.stderr
    assert out.read_text() == "{}"
