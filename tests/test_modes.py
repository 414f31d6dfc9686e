"""Operating modes: ruckig transitions within their limits; the Go2 stands up from lying, trots and sits down."""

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
