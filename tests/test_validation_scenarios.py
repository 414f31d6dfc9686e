"""The validation scenario files (held out for checkpoint choice and tuning) are disjoint from the
comparison's scenarios: no name, no definition and no push of a test scenario is copied, and the
turn-push file does what it is for (every push lands while a yaw rate is commanded)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from hwbc.scenarios import SCENARIOS, Scenario, available_scenarios, load_scenarios

EXAMPLES = Path(__file__).parents[1] / "examples"
FILES = (
    "validation_scenarios.yaml",
    "validation_turn_push.yaml",
    "g1_validation_scenarios.yaml",
    "g1_command_range_scenarios.yaml",
    "go2_command_range_scenarios.yaml",
)
TURN_PUSH = EXAMPLES / "validation_turn_push.yaml"


def _test_scenarios() -> dict[str, Scenario]:
    """The comparison's scenarios: the registry less what another test registered from an example file
    (``load_scenarios(register=True)``: same name and definition as in the file)."""
    files = [load_scenarios(EXAMPLES / f) for f in FILES]
    registered = {k for loaded in files for k, s in loaded.items() if SCENARIOS.get(k) == s}
    tests = {k: v for k, v in SCENARIOS.items() if k not in registered}
    assert {"push", "combined", "low_friction"} <= set(tests) and set(tests) <= set(available_scenarios())
    return tests


def _yaw_rate_at(sc: Scenario, t_s: float) -> float:
    """The commanded yaw rate [rad/s] at ``t_s`` (the schedule's last row started at or before it)."""
    rows = [r for r in sc.schedule if r[0] <= t_s]
    return float(rows[-1][3]) if rows else 0.0


@pytest.mark.parametrize("name", FILES)
def test_validation_file_is_disjoint_from_the_test_scenarios(name):
    """No validation scenario shares a name, a definition (under any name) or a push (time, size,
    direction) with a comparison scenario."""
    loaded = load_scenarios(EXAMPLES / name)
    tests = _test_scenarios()
    assert not set(loaded) & set(tests)
    test_pushes = {(p.t_s, p.delta_v_mps, p.direction_deg) for s in tests.values() for p in s.pushes}
    for sc in loaded.values():
        for ts in tests.values():
            assert replace(sc, name=ts.name, description=ts.description) != ts, (sc.name, ts.name)
        assert not {(p.t_s, p.delta_v_mps, p.direction_deg) for p in sc.pushes} & test_pushes, sc.name


def test_turn_push_file_pushes_during_turns():
    """Every push of the turn-push file starts, and stays within its time jitter, inside a segment with a
    yaw-rate command of at least 0.4 rad/s while walking (vx > 0), turning both ways over the file; the
    two validation files share no scenario name (the re-ranking runs both)."""
    loaded = load_scenarios(TURN_PUSH)
    assert len(loaded) >= 2
    signs = set()
    for sc in loaded.values():
        assert sc.pushes, sc.name
        for p in sc.pushes:
            for t in (p.t_s - sc.push_time_jitter_s, p.t_s + sc.push_time_jitter_s + p.duration_s):
                w = _yaw_rate_at(sc, t)
                assert abs(w) >= 0.4, (sc.name, p.t_s, t)
                signs.add(w > 0)
                vx = [r for r in sc.schedule if r[0] <= t][-1][1]
                assert vx > 0.0, (sc.name, p.t_s)
    assert signs == {True, False}
    assert not set(loaded) & set(load_scenarios(EXAMPLES / "validation_scenarios.yaml"))
