"""Comparison metrics on hand-made run logs with known answers, aggregation and the Markdown table."""

import numpy as np
import pytest

from hwbc.compare import aggregate, episode_extra_metrics, markdown_table
from robots.metrics import G, compute_metrics
from robots.sim import Perturbations, Push, RunLog

DT = 0.002
N = 1000  # 2 s


def straight_walk_log(robot, vx=0.6, cmd_vx=0.5, yaw_rate=0.2) -> RunLog:
    """A log of a base gliding along x at ``vx`` [m/s] (yaw 0, turning at ``yaw_rate``), command (cmd_vx, 0, 0).

    Joint 0 works at tau = 2 N m, qd = 3 rad/s (6 W); contact point 0 touches the floor and slides at
    0.05 m/s in x, the others are in the air.
    """
    log = RunLog(robot, N)
    log.dt = DT
    log.n = N
    log.t[:] = DT * np.arange(N)
    log.p_base_world[:, 0] = vx * log.t
    log.p_base_world[:, 2] = 0.3
    log.v_base_world[:, 0] = vx
    log.w_base_world[:, 2] = yaw_rate
    log.command[:, 0] = cmd_vx
    log.tau[:, 0] = 2.0
    log.qd_joints[:, 0] = 3.0
    log.point_contact[:, 0] = True
    log.p_contact_world[:, 0, 0] = 0.05 * log.t
    log.p_contact_world[:, 1:, 0] = 5.0 * log.t[:, None]  # fast, but never touching: no slip
    return log.trim()


def test_tracking_rmse_cost_of_transport_and_slip_have_known_values(go2):
    log = straight_walk_log(go2)
    m = compute_metrics(log, skip_s=0.5)
    assert m["lin_vel_rmse"] == pytest.approx(0.1)
    assert m["vx_rmse"] == pytest.approx(0.1)
    assert m["yaw_rate_rmse"] == pytest.approx(0.2)
    # CoT = sum(P) dt / (m g d): P = 6 W over N samples, d = 0.6 m/s over N - 1 steps.
    expected_cot = 6.0 * N * DT / (log.mass * G * 0.6 * DT * (N - 1))
    assert m["cost_of_transport"] == pytest.approx(expected_cot)
    assert m["joint_power_mean"] == pytest.approx(6.0)
    assert m["torque_rms"] == pytest.approx(np.sqrt(4.0 / go2.nj))
    assert m["foot_slip"] == pytest.approx(0.05)


def test_cost_of_transport_is_none_when_standing(go2):
    m = compute_metrics(straight_walk_log(go2, vx=0.0))
    assert m["cost_of_transport"] is None


def test_rates_at_50hz_do_not_depend_on_the_control_rate(go2):
    """A 1 rad/s ramp of q_des, sent at 500 Hz or held for 10 steps by a 50 Hz policy: same 50 Hz rate."""
    fast, slow = straight_walk_log(go2), straight_walk_log(go2)
    fast.q_des[:, 0] = 1.0 * fast.t
    slow.q_des[:, 0] = 1.0 * (np.floor(slow.t / 0.02 + 1e-9) * 0.02)
    extra = {
        k: episode_extra_metrics(log, Perturbations(), False, None, N * DT) for k, log in (("f", fast), ("s", slow))
    }
    expected = np.sqrt(1.0 / go2.nj)
    assert extra["f"]["q_des_rate_rms_50hz"] == pytest.approx(expected)
    assert extra["s"]["q_des_rate_rms_50hz"] == pytest.approx(expected)
    # The physics-rate metric sees the held steps as ~sqrt(10) rougher: a 0.02 rad jump every 10th sample.
    jumps = np.count_nonzero(np.diff(slow.q_des[:, 0]))
    physics_rate = np.sqrt(jumps * (0.02 / DT) ** 2 / ((N - 1) * go2.nj))
    assert compute_metrics(slow)["action_smoothness"] == pytest.approx(physics_rate)
    assert physics_rate == pytest.approx(np.sqrt(10.0) * expected, rel=0.01)
    assert extra["f"]["torque_rate_rms_50hz"] == pytest.approx(0.0)
    assert extra["f"]["distance_m"] == pytest.approx(0.6 * DT * (N - 1))


def test_largest_impulse_survived(go2):
    log = straight_walk_log(go2)
    pert = Perturbations(pushes=(Push(0.5, 0.1, (100.0, 0.0, 0.0)), Push(3.0, 0.1, (0.0, 200.0, 0.0))))
    # 10 N s at 0.5 s and 20 N s at 3.0 s.
    up = episode_extra_metrics(log, pert, False, None, 5.0)
    assert (up["pushes_survived"], up["max_impulse_survived_Ns"]) == (2, pytest.approx(20.0))
    assert up["survived"] == 1 and up["time_up_s"] == 5.0
    fell_after_second = episode_extra_metrics(log, pert, True, 3.5, 3.5)
    assert (fell_after_second["pushes_survived"], fell_after_second["max_impulse_survived_Ns"]) == (1, 10.0)
    assert fell_after_second["survived"] == 0 and fell_after_second["time_up_s"] == 3.5
    fell_at_first = episode_extra_metrics(log, pert, True, 1.2, 1.2)  # within 1 s of the first push's end
    assert (fell_at_first["pushes_survived"], fell_at_first["max_impulse_survived_Ns"]) == (0, 0.0)
    short = episode_extra_metrics(log, pert, False, None, 2.0)  # the second push never happened
    assert short["pushes_survived"] == 1
    assert episode_extra_metrics(log, Perturbations(), False, None, 2.0)["max_impulse_survived_Ns"] is None


def _episode(scenario, controller, seed, fell, rmse, cot=None):
    return {
        "scenario": scenario,
        "controller": controller,
        "seed": seed,
        "fell": fell,
        "fall_time_s": 1.5 if fell else None,
        "metrics": {"lin_vel_rmse": rmse, "cost_of_transport": cot, "qp_failures": None},
    }


def test_aggregate_schema_and_values():
    eps = [
        _episode("nominal", "a", 0, False, 0.1, 0.5),
        _episode("nominal", "a", 1, True, 0.3, None),
        _episode("nominal", "b", 0, False, 0.2, 0.4),
        _episode("nominal", "b", 1, False, 0.2, 0.6),
    ]
    agg = aggregate(eps)
    a, b = agg["nominal"]["a"], agg["nominal"]["b"]
    assert a["survival_rate"] == 0.5 and b["survival_rate"] == 1.0
    assert a["lin_vel_rmse"] == {"mean": pytest.approx(0.2), "std": pytest.approx(0.1), "n": 2}
    assert a["cost_of_transport"] == {"mean": 0.5, "std": 0.0, "n": 1}  # None values are left out
    assert a["qp_failures"] == {"mean": None, "std": None, "n": 0}
    assert a["fall_time_s"]["mean"] == 1.5 and b["fall_time_s"]["mean"] is None
    for by_ctrl in agg.values():
        for entry in by_ctrl.values():
            for k, v in entry.items():
                assert isinstance(v, float) if k == "survival_rate" else set(v) == {"mean", "std", "n"}


def test_markdown_table_one_row_per_metric_and_best_marked():
    eps = [_episode("nominal", "a", 0, False, 0.1, 0.5), _episode("nominal", "b", 0, True, 0.2, 0.4)]
    eps += [_episode("push", "a", 0, False, 0.3), _episode("push", "b", 0, False, 0.1)]
    table = markdown_table(aggregate(eps), ["a", "b"])
    rows = [r for r in table.splitlines()[2:]]
    cells = {(r.split("|")[1].strip(), r.split("|")[2].strip()): r.split("|")[3:5] for r in rows}
    # nominal: survival, fall time, rmse, CoT; push: survival, rmse (no CoT value, no fall): one row each.
    assert sorted(cells) == sorted(
        [
            ("nominal", "survival_rate"),
            ("nominal", "fall_time_s"),
            ("nominal", "lin_vel_rmse"),
            ("nominal", "cost_of_transport"),
            ("push", "survival_rate"),
            ("push", "lin_vel_rmse"),
        ]
    )
    best = {k: [("**" in c) for c in v] for k, v in cells.items()}
    assert best[("nominal", "survival_rate")] == [True, False]  # higher is better
    assert best[("nominal", "lin_vel_rmse")] == [True, False]  # lower is better
    assert best[("nominal", "cost_of_transport")] == [False, True]
    assert best[("push", "lin_vel_rmse")] == [False, True]
    assert best[("push", "survival_rate")] == [True, True]  # ties are all marked
    assert best[("nominal", "fall_time_s")] == [False, False]  # a single value is not "best"
