"""The simulation harness: actuator law, stand, perturbations, CLI result file."""

import json

import numpy as np
import pytest

from hwbc.cli import build_parser, main
from robots import JointCommand, apply_actuator_law
from robots.metrics import compute_metrics
from robots.sim import Perturbations, Push, Simulator, fallback_command
from wbc import StandController, gravity_compensation


def test_actuator_law_clips_and_never_returns_nan():
    cmd = JointCommand(
        np.array([1.0, 0.0, np.nan]), np.zeros(3), np.array([0.0, 100.0, 0.0]), np.full(3, 10.0), np.ones(3)
    )
    tau = apply_actuator_law(cmd, np.zeros(3), np.array([0.0, 1.0, 0.0]), np.full(3, 5.0))
    np.testing.assert_allclose(tau, [5.0, 5.0, 0.0])
    with pytest.raises(ValueError, match="not finite"):
        cmd.validate(3)
    with pytest.raises(ValueError, match="shape"):
        JointCommand.pd(np.zeros(2), np.ones(2), np.ones(2)).validate(3)


def test_gravity_compensation_balances_weight(robot):
    tau, f = gravity_compensation(robot, robot.q_nominal)
    assert f[:, 2].sum() == pytest.approx(robot.mass * 9.81, rel=1e-6)
    assert np.all(np.abs(tau) <= robot.limits.tau_max)


@pytest.mark.slow
def test_stand_keeps_robot_up(robot):
    sim = Simulator(robot, StandController(robot))
    log = sim.run(5.0)
    m = compute_metrics(log)
    assert not sim.fell
    assert log.n == 2500
    assert m["base_height_drift"] < 0.01
    state = sim.observe()
    assert state.foot_contact.all()
    # The floor carries the weight: measured contact forces sum to m g.
    assert state.f_contact_world[:, 2].sum() == pytest.approx(robot.mass * 9.81, rel=0.02)


def test_payload_and_friction_change_the_model(go2):
    sim = Simulator(go2, StandController(go2), Perturbations(payload_kg=3.0, friction_scale=0.5))
    assert sim.model.body_mass.sum() == pytest.approx(go2.mass + 3.0)
    assert sim.model.geom_friction[go2.mj_floor_geom, 0] == pytest.approx(0.5 * go2.config.friction)
    assert go2.mj_model.body_mass.sum() == pytest.approx(go2.mass)  # the robot's own model stays nominal
    log = sim.run(1.0)
    assert not sim.fell
    assert log.p_base_world[-1, 2] < go2.q_nominal[2]  # sags under the payload


def test_push_moves_the_base_sideways(go2):
    push = Push(0.2, 0.2, (0.0, 60.0, 0.0))
    sim = Simulator(go2, StandController(go2), Perturbations(pushes=(push,)))
    log = sim.run(0.5)
    i = np.searchsorted(log.t, 0.4)
    assert log.v_base_world[i, 1] > 0.05
    assert push.impulse == pytest.approx(12.0)


def test_latency_delays_commands(go2):
    class Step:
        name, control_dt = "step", 0.002

        def reset(self, state):
            pass

        def compute(self, state, t):
            q = go2.q_joints_nominal + (0.3 if t >= 0.1 else 0.0)
            return JointCommand.pd(q, go2.kp_default, go2.kd_default)

        def info(self):
            return {}

    logs = {lat: Simulator(go2, Step(), Perturbations(latency_s=lat)).run(0.2) for lat in (0.0, 0.02)}
    first_change = {lat: log.t[np.argmax(np.abs(log.tau[:, 0] - log.tau[0, 0]) > 1.0)] for lat, log in logs.items()}
    assert first_change[0.02] - first_change[0.0] == pytest.approx(0.02, abs=0.0021)


def test_nan_command_is_replaced_and_counted(go2):
    class Broken(StandController):
        def compute(self, state, t):
            cmd = super().compute(state, t)
            cmd.tau_ff[:] = np.nan
            return cmd

    sim = Simulator(go2, Broken(go2))
    log = sim.run(0.2)
    assert sim.invalid_commands == 100
    assert np.all(np.isfinite(log.tau))
    assert not sim.fell


def test_observation_noise_is_seeded(go2):
    s1 = Simulator(go2, StandController(go2), Perturbations(obs_noise=1.0), seed=3)
    s2 = Simulator(go2, StandController(go2), Perturbations(obs_noise=1.0), seed=3)
    a = s1._noisy(s1.observe()).qd_joints
    b = s2._noisy(s2.observe()).qd_joints
    np.testing.assert_array_equal(a, b)
    assert np.abs(a).max() > 0.1


def test_cli_stand_writes_result_schema(tmp_path, capsys):
    out = tmp_path / "out.json"
    assert main(["stand", "go2", "--duration", "1", "--json", str(out), "--push-force", "20"]) == 0
    result = json.loads(out.read_text())
    for key in ("robot", "controller", "duration_s", "fell", "fall_time_s", "metrics"):
        assert key in result
    assert result["robot"] == "go2" and result["fell"] is False and result["fall_time_s"] is None
    for key in (
        "lin_vel_rmse",
        "yaw_rate_rmse",
        "base_height_mean",
        "torque_rms",
        "cost_of_transport",
        "foot_slip",
        "control_ms_median",
        "control_ms_p99",
        "qp_failures",
    ):
        assert key in result["metrics"]
    assert result["metrics"]["cost_of_transport"] is None  # standing still: no distance


def test_cli_errors_are_clear(capsys):
    assert main(["stand", "spot", "--duration", "1"]) == 2
    assert "available robots" in capsys.readouterr().err
    assert main(["stand", "go2", "--duration", "1", "--dt", "0"]) == 2
    assert "argument --dt: must be > 0" in capsys.readouterr().err
    assert main(["run", "go2", "--controller", "magic", "--duration", "1"]) == 2
    assert "available controllers" in capsys.readouterr().err


def test_cli_duration_defaults_are_per_command():
    # `stand` and `run` share their option parents; one's default must not leak into the other's.
    parser = build_parser()
    assert parser.parse_args(["stand", "go2"]).duration == 5.0
    assert parser.parse_args(["run", "go2"]).duration == 10.0


def test_video_is_rendered(tmp_path, go2):
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "stand.mp4"
    assert main(["stand", "go2", "--duration", "0.2", "--video", str(out)]) == 0
    assert out.stat().st_size > 1000


def test_nonfinite_state_never_reaches_the_controller(go2):
    # The command turns NaN at 0.1 s: from then on the controller is not called, the damped stand
    # (PD to the nominal pose, default gains, no feed-forward) holds instead, and each skip is counted.
    class Counting(StandController):
        calls = 0

        def compute(self, state, t):
            self.calls += 1
            assert state.is_finite()
            return super().compute(state, t)

    def command(t: float) -> np.ndarray:
        return np.array([np.nan if t > 0.099 else 0.0, 0.0, 0.0])

    controller = Counting(go2, control_dt=0.02)
    sim = Simulator(go2, controller, command=command)
    log = sim.run(0.2)
    assert controller.calls == 5 and sim.nonfinite_states == 5 and sim.invalid_commands == 0
    hold = fallback_command(go2)
    np.testing.assert_array_equal(hold.tau_ff, 0.0)
    first = int(round(0.1 / go2.dt))
    for i in range(first, log.n):
        np.testing.assert_array_equal(log.q_des[i], go2.q_joints_nominal)
        expected = apply_actuator_law(hold, log.q_joints[i], log.qd_joints[i], go2.limits.tau_max)
        np.testing.assert_array_equal(log.tau[i], expected)
    assert not np.array_equal(
        log.tau[first - 1],
        apply_actuator_law(hold, log.q_joints[first - 1], log.qd_joints[first - 1], go2.limits.tau_max),
    )
    assert not sim.fell
