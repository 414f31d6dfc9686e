"""``benchmarks/qp_failures.py``'s per-failure context summary (a pure function of the failure records)."""

from __future__ import annotations

import math

from benchmarks.qp_failures import RECOVERY_S, summarise_failures


def _failure(episode: int, time_to_fall_s: float | None, noise: float, feet: int, tilt: float, answer: str) -> dict:
    return {
        "episode": episode,
        "time_to_fall_s": time_to_fall_s,
        "obs_noise": noise,
        "feet_in_stance": feet,
        "tilt": tilt,
        "answer": answer,
    }


def test_summary_splits_late_failures_from_recoverable_ones() -> None:
    failures = [
        _failure(0, 0.05, 1.7, 1, 0.7, "previous"),  # last 0.1 s before a fall
        _failure(0, RECOVERY_S - 1e-9, 1.7, 1, 0.5, "lexicographic"),  # still inside the window
        _failure(0, RECOVERY_S, 1.7, 2, 0.2, "lexicographic"),  # just outside: counted as recoverable
        _failure(1, None, 0.2, 2, 0.05, "relaxed"),  # the episode never fell
        _failure(2, 1.5, 0.9, 1, 0.1, "previous"),
    ]
    s = summarise_failures(failures, fall_tilt=0.8)
    assert s["n"] == 5
    assert s["late_beyond_recovery"] == 2 and s["up_recoverable"] == 3
    assert s["before_fall"] == {"<0.1": 1, "<0.3": 1, "<0.5": 1, "no_fall": 1, ">=1.0": 1}
    assert s["by_obs_noise"] == {"0-0.5": 1, "0.5-1": 1, "1.5-2": 3}
    assert s["by_support"] == {"1": 3, "2": 2}
    assert s["by_answer"] == {"previous": 2, "lexicographic": 2, "relaxed": 1}
    assert s["episodes_with_failures"] == 3
    assert s["tilt_deg"]["past_half_fall_tilt"] == 2  # 0.7 and 0.5 rad > 0.4 rad
    assert math.isclose(s["tilt_deg"]["median"], math.degrees(0.2))


def test_summary_of_no_failures() -> None:
    s = summarise_failures([], fall_tilt=1.0)
    assert s["n"] == 0 and s["late_beyond_recovery"] == 0 and s["tilt_deg"]["median"] is None
