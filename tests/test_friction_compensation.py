"""The classical controller's joint-friction observer (wbc.friction): convergence and closed loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hwbc.runner import EpisodeSpec, run_episode
from robots import JointCommand, load_robot
from robots.plant import Perturbations, Plant
from robots.sim import constant_command
from wbc import default_classical_config
from wbc.friction import FrictionObserverConfig, JointFrictionObserver

D_TRUE, F_TRUE = 2.0, 0.3


def _free_fall_sines(robot, pert: Perturbations, cfg: FrictionObserverConfig, duration_s: float = 3.0):
    """The robot falls freely, far above the floor: no contact, so every joint row of the dynamics is
    tau - friction = RNEA(q, qd, qdd) (gravity enters only through the measured base acceleration). Each
    joint tracks its own sine at 4 ms, like the controller; the observer sees nothing but its commands
    and the measured state. Returns (plant, observer)."""
    q0 = robot.q_nominal.copy()
    q0[2] += 60.0
    plant = Plant(robot, pert, q0)
    obs = JointFrictionObserver(robot, cfg)
    nj, steps = robot.nj, 2  # physics steps per control period
    free = np.ones(nj, dtype=bool)
    kp, kd = np.full(nj, 30.0), np.full(nj, 1.0)
    phase = 2.0 * np.pi * np.arange(nj) / nj
    t = 0.0
    for _ in range(int(duration_s / (steps * robot.dt))):
        state = plant.observe(np.zeros(3))
        q, v = state.q_pin(), state.v_pin()
        obs.update(q, v, t, free)
        w = 2.0 * np.pi * 1.5
        q_des = robot.q_joints_nominal + 0.25 * np.sin(w * t + phase)
        cmd = JointCommand(q_des, 0.25 * w * np.cos(w * t + phase), np.zeros(nj), kp, kd)
        obs.command(q, v, t, cmd, free)
        plant.set_command(cmd)
        for _ in range(steps):
            plant.step()
        t += steps * robot.dt
    assert plant.data.ncon == 0
    return plant, obs


def test_observer_estimate_converges_to_the_plant_friction_in_free_fall(go2):
    cfg = FrictionObserverConfig(enabled=True, min_speed=0.5)
    _, obs = _free_fall_sines(go2, Perturbations(joint_damping=D_TRUE, joint_friction=F_TRUE), cfg)
    assert obs.samples > 100 * go2.nj
    # Measured: D 1.96-1.97, F 0.306-0.315 on every joint (without min_speed F comes out ~0.245: the
    # samples near rest, where dry friction sticks, pull it down).
    np.testing.assert_allclose(obs.damping, D_TRUE, rtol=0.05)
    np.testing.assert_allclose(obs.coulomb, F_TRUE, atol=0.03)
    assert obs.gate_is_open  # no gate configured: always fed forward


def test_observer_gate_feeds_forward_only_a_real_friction(go2):
    # The statistic is D * gate_speed + F averaged over the sampled joints: 2 * 2 + 0.3 = 4.3 N m here,
    # ~0 on the frictionless plant.
    cfg = FrictionObserverConfig(enabled=True, gate_open=1.0, gate_close=0.7)
    _, obs = _free_fall_sines(go2, Perturbations(joint_damping=D_TRUE, joint_friction=F_TRUE), cfg, 1.0)
    assert obs.gate_is_open and obs.gate_opened_at < 0.3
    assert obs.gate_statistic == pytest.approx(2.0 * obs.damping.mean() + obs.coulomb.mean(), rel=0.05)
    _, obs = _free_fall_sines(go2, Perturbations(), cfg, 1.0)
    assert not obs.gate_is_open and obs.gate_opened_at is None and obs.gate_statistic_max < 0.3
    assert obs.info()["friction_gate_open_s"] == 0.0


def test_observer_keeps_go2_trotting_on_an_unknown_friction_plant():
    # Without the observer this plant topples the trot at ~3 s (docs/results/plant_realism.md); with it
    # (`hwbc run --friction-observer`) and no friction model given the trot tracks as on the nominal plant.
    for name in ("go2", "g1"):  # on by default, with its gate
        observer = default_classical_config(load_robot(name)).friction_observer
        assert observer.enabled and observer.gate_open > 0.0
    spec = EpisodeSpec(
        robot="go2",
        controller="classical",
        controller_options={"friction_observer": True},
        duration_s=3.0,
        command=constant_command(0.5),
        perturbations=Perturbations(joint_damping=D_TRUE, joint_friction=F_TRUE),
    )
    r = run_episode(spec)
    assert not r["fell"] and r["metrics"]["qp_failures"] == 0
    assert r["metrics"]["lin_vel_rmse"] < 0.1
    assert r["controller_info"]["friction_damping_est_mean"] == pytest.approx(D_TRUE, rel=0.25)


def test_cli_friction_observer_reaches_the_result_file(tmp_path):
    from hwbc.cli import main

    out = tmp_path / "run.json"
    assert main(["run", "go2", "--duration", "0.1", "--friction-observer", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["friction_observer"] is True and "friction_damping_est_mean" in r["controller_info"]


def test_observer_config_is_validated():
    for bad in (
        {"forgetting": 0.5},
        {"max_damping": -1.0},
        {"min_speed": float("nan")},
        {"eps": 0.0},
        {"gate_open": 0.5, "gate_close": 0.7},
        {"gate_speed": 0.0},
    ):
        with pytest.raises(ValueError, match="friction observer"):
            FrictionObserverConfig(**bad)


def test_gated_observer_is_bit_identical_while_its_gate_stays_shut():
    # On the frictionless plant the gate's statistic stays below gate_open (docs/results/plant_realism.md),
    # so the controller with the gated observer sends exactly the commands of the one without it.
    from wbc.friction import FrictionObserverConfig as Cfg

    taus = {}
    for name, observer in (("off", Cfg(enabled=False)), ("gated", Cfg(enabled=True, gate_open=1.5, gate_close=1.0))):
        spec = EpisodeSpec(
            robot="go2",
            controller="classical",
            duration_s=1.0,
            command=constant_command(0.5),
            controller_options={"friction_observer": observer},
        )
        r = run_episode(spec, return_log=True)
        taus[name] = r["_log"].tau
        info = r["controller_info"]
    assert info.get("friction_gate_opened_at_s") is None and 0.0 < info["friction_gate_statistic_max"] < 1.5
    np.testing.assert_array_equal(taus["gated"], taus["off"])
