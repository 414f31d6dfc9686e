"""Operating modes: ruckig transitions within their limits; the Go2 stands up from lying, trots and sits down."""

from dataclasses import replace

import numpy as np
import pytest

from hwbc.cli import main
from hwbc.runner import EpisodeSpec, run_episode
from robots.sim import constant_command
from wbc import StandController
from wbc.modes import ModeController, ModesConfig, plan_joint_trajectory


@pytest.mark.parametrize("seed", [0, 1])
def test_ruckig_trajectory_respects_its_limits(seed):
    """Rest to rest between random joint vectors: within the velocity, acceleration and jerk limits at
    1 ms samples, exact end points, no overshoot, and time-optimal: as long as its slowest joint alone."""
    rng = np.random.default_rng(seed)
    n = 12
    q0, q1 = rng.uniform(-2.0, 2.0, n), rng.uniform(-2.0, 2.0, n)
    v, a, j = rng.uniform(0.5, 2.0, n), rng.uniform(2.0, 10.0, n), rng.uniform(20.0, 100.0, n)
    traj = plan_joint_trajectory(q0, q1, v, a, j)
    dt = 1e-3
    t = np.arange(0.0, traj.duration_s + dt, dt)
    q, qd, qdd = (np.array(x) for x in zip(*(traj.at(ti) for ti in t)))
    tol = 1e-6
    assert (np.abs(qd) <= v * (1 + tol)).all()
    assert (np.abs(qdd) <= a * (1 + tol)).all()
    # Mean jerk over each sample interval (the acceleration is piecewise linear in time).
    assert (np.abs(np.diff(qdd, axis=0)) / dt <= j * (1 + 1e-3)).all()
    np.testing.assert_allclose(q[0], q0, atol=1e-12)
    np.testing.assert_allclose(q[-1], q1, atol=1e-9)
    np.testing.assert_allclose(qd[-1], 0.0, atol=1e-9)
    lo, hi = np.minimum(q0, q1), np.maximum(q0, q1)
    assert ((q >= lo - 1e-9) & (q <= hi + 1e-9)).all()
    alone = [plan_joint_trajectory(q0[i : i + 1], q1[i : i + 1], v[i], a[i], j[i]).duration_s for i in range(n)]
    assert traj.duration_s == pytest.approx(max(alone), rel=1e-9)


def test_profile_poses_are_within_the_joint_limits(go2, g1):
    for robot, pose in ((go2, "lying"), (g1, "crouched")):
        mc = ModeController(robot, StandController(robot), start=pose)
        q = mc.pose(pose)
        assert ((q >= robot.limits.q_min) & (q <= robot.limits.q_max)).all()
        # The transition velocity limit is the configured one, capped by the URDF's.
        assert (mc.max_velocity <= robot.limits.qd_max).all()
    with pytest.raises(ValueError, match=r"modes\.max_jerk must be a positive"):
        ModesConfig.for_robot("go2", max_jerk=0.0)


@pytest.mark.slow
def test_go2_stands_up_from_lying_trots_and_sits_down(go2):
    spec = EpisodeSpec(
        robot="go2",
        controller="classical",
        duration_s=5.0,
        command=constant_command(0.3, 0.0, 0.0),
        start="lying",
        sit_down_at_s=3.5,
    )
    r = run_episode(spec, return_log=True)
    log = r.pop("_log")
    assert not r["fell"] and r["simulated_s"] == pytest.approx(5.0)
    modes = [m["mode"] for m in r["modes"]["timeline"]]
    assert modes == ["damping", "stand_up", "stand", "locomotion", "sit_down", "damping"]
    t0, t1 = r["modes"]["locomotion_start_s"], r["modes"]["locomotion_end_s"]
    assert r["metrics_phase"] == {"phase": "locomotion", "start_s": t0, "end_s": t1}
    # It starts on its belly, stands at the nominal height, ends on the floor again.
    assert log.p_base_world[0, 2] < 0.12 and r["final_base_height_m"] < 0.12
    walking = (log.t > t0) & (log.t < t1)
    assert abs(np.median(log.p_base_world[walking, 2]) - go2.q_nominal[2]) < 0.02
    # The command applies during locomotion only: zero while it stands up.
    assert not log.command[log.t < t0].any() and (log.command[walking, 0] == 0.3).all()
    # Resting damped on the floor, no joint beyond its limits (MuJoCo's soft limit: < 0.01 rad under load).
    q_end = np.array(r["final_q_joints"])
    assert (q_end >= go2.limits.q_min - 0.01).all() and (q_end <= go2.limits.q_max + 0.01).all()
    assert np.isfinite(log.tau).all() and (np.abs(log.tau) <= go2.limits.tau_max + 1e-9).all()


def test_cli_unknown_start_pose_is_one_line(capsys):
    assert main(["run", "go2", "--start", "sitting", "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "hwbc: error: go2 has no start pose 'sitting'; its poses: lying"


def test_stop_mode_ramps_the_command_to_zero_then_waits_for_all_feet(g1):
    """The stop before a sit-down (G1 profile): the gated command falls linearly from its value to zero over
    ``stop_ramp_s``, and the sit-down starts only once every foot has stood ``stop_settle_s``."""
    from robots.sim import Simulator

    cfg = ModesConfig.for_robot("g1", stop_max_speed=np.inf)  # the state below stands still anyway
    assert cfg.stop_ramp_s > 0.0 and cfg.stop_settle_s > 0.0 and cfg.sit_pose == "crouched"
    mc = ModeController(g1, StandController(g1, control_dt=0.004), cfg, sit_down_at_s=1.0)
    gated = mc.gate(constant_command(0.3, 0.1, 0.2))
    state = Simulator(g1, mc, command=gated).observe()
    mc.reset(state)
    assert mc.mode.value == "locomotion"
    np.testing.assert_allclose(gated(0.5), [0.3, 0.1, 0.2])
    one_up, down = np.array([True, False]), np.array([True, True])
    for t, feet in ((1.0, one_up), (1.3, one_up), (1.4, down)):
        mc.compute(replace(state, t=t, foot_contact=feet), t)
        assert mc.mode.value == "stop"
    assert mc.locomotion_end_s == pytest.approx(1.0)
    np.testing.assert_allclose(gated(1.0 + 0.5 * cfg.stop_ramp_s), [0.15, 0.05, 0.1])
    np.testing.assert_allclose(gated(1.0 + cfg.stop_ramp_s), 0.0)
    t_settled = 1.4 + cfg.stop_settle_s
    mc.compute(replace(state, t=t_settled - 0.01, foot_contact=down), t_settled - 0.01)
    assert mc.mode.value == "stop"  # down, but not yet for stop_settle_s
    moving = replace(state, t=t_settled, foot_contact=down, v_base_world=np.array([0.15, 0.0, 0.0]))
    mc.config = replace(cfg, stop_max_speed=0.1)
    assert not mc._stopped(moving, t_settled - 1.0)  # every foot down for long enough, but the base moves
    mc.config = cfg
    mc.compute(replace(state, t=t_settled, foot_contact=down), t_settled)
    assert mc.mode.value == "sit_down"


@pytest.mark.slow
def test_g1_walk_stops_in_double_support_and_sits_down(g1):
    """Walking at 0.3 m/s, then sitting down mid-stride: the walk stops (command ramp, both feet down), then
    the ruckig crouch. Without the stop (a crouch from mid-step) it fell 1.07 s after the sit-down time."""
    spec = EpisodeSpec(
        robot="g1",
        controller="classical",
        duration_s=6.5,
        command=constant_command(0.3, 0.0, 0.0),
        start="crouched",
        sit_down_at_s=4.1,
    )
    r = run_episode(spec, return_log=True)
    log = r.pop("_log")
    assert not r["fell"]
    timeline = {m["mode"]: m["start_s"] for m in r["modes"]["timeline"]}
    assert list(timeline)[-4:] == ["locomotion", "stop", "sit_down", "hold"]
    # The sit-down starts at rest on both feet, side by side: every sole corner down, feet within 5 cm fore-aft.
    k = int(np.searchsorted(log.t, timeline["sit_down"]))
    assert log.point_contact[k].all() and np.linalg.norm(log.v_base_world[k]) < 0.12  # stop_max_speed 0.1
    assert timeline["sit_down"] - timeline["stop"] < 0.5 * ModesConfig.for_robot("g1").stop_timeout_s
    x = log.p_contact_world[k, :, 0]
    assert abs(x[:4].mean() - x[4:].mean()) < 0.05
    # It ends crouched: the base as low as the crouched start pose, the joints at the pose, within the limits.
    assert r["final_base_height_m"] == pytest.approx(log.p_base_world[0, 2], abs=0.02)
    q_end = np.array(r["final_q_joints"])
    # The crouch's joints (hip pitch, knee, ankle pitch) at the pose; the rest (ankle roll with the feet
    # where the walk left them) need not be.
    crouch = [
        i for i, j in enumerate(g1.joint_names) if j.endswith(("hip_pitch_joint", "knee_joint", "ankle_pitch_joint"))
    ]
    pose = ModeController(g1, StandController(g1)).pose("crouched")
    np.testing.assert_allclose(q_end[crouch], pose[crouch], atol=0.08)
    assert (log.q_joints >= g1.limits.q_min - 0.01).all() and (log.q_joints <= g1.limits.q_max + 0.01).all()
    assert np.isfinite(log.tau).all() and (np.abs(log.tau) <= g1.limits.tau_max + 1e-9).all()
