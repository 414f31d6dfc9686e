"""Gain scheduling by the commanded speed (``ClassicalConfig.speed_schedule``, a tuned file's
``speed_schedule_mps``):

* a retuned WBC assembles the QP of a WBC built with the new config (fast and reference path), with its
  layouts cached before; a retune that would change the problem's structure is refused;
* a schedule entry may change only the scheduled settings; speeds must increase;
* ``scheduled_config`` blends the tuned parameters to the untuned ones between the two speeds;
* closed loop: below the first speed the controller is bit for bit the unscheduled one; above the last it
  runs the untuned config's settings, and the Go2 tuned config keeps the 2.5 m/s flying trot up.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from hwbc.runner import EpisodeSpec, run_episode
from mpc import get_gait
from robots import load_robot
from robots.plant import Plant
from robots.sim import constant_command
from tests.test_wbc_assembly import STANCES, assert_same_problem, random_reference
from tests.test_wbc_qp import random_state
from wbc import ClassicalController, default_classical_config
from wbc.search_space import SCHEDULE_LEVELS, apply_params, load_tuned, scheduled_config, untuned_values
from wbc.whole_body import WBCConfig, WholeBodyController

FIELDS = ("q_des", "qd_des", "tau_ff", "kp", "kd")


@pytest.fixture(scope="module")
def go2():
    return load_robot("go2")


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_retuned_wbc_builds_the_qp_of_its_new_config(robot_name: str) -> None:
    robot = load_robot(robot_name)
    a = WBCConfig(mu=0.4)
    b = replace(a, mu=0.3, kp_base=60.0, kd_base=12.0, w_swing=3.0, w_force=0.02, w_posture=0.3, kp_swing=250.0)
    wbc, fresh = WholeBodyController(robot, a), WholeBodyController(robot, b)
    rng = np.random.default_rng(21)
    for stance in STANCES[robot_name][:3]:
        q, v = random_state(robot, rng)
        ref = random_reference(wbc, stance, rng)
        before = [np.array(x, copy=True) for x in wbc.build(q, v, ref)[0]]  # caches the layout
        wbc.retune(b)
        fast = [np.array(x, copy=True) for x in wbc.build(q, v, ref)[0]]
        assert_same_problem(fast, [np.array(x, copy=True) for x in fresh.build(q, v, ref)[0]], tol=1e-12)
        assert_same_problem(fast, wbc.build_reference(q, v, ref)[0])
        assert not np.allclose(fast[0], before[0]) and not np.allclose(fast[4], before[4])  # H and the cone
        wbc.retune(a)
        assert_same_problem([np.array(x, copy=True) for x in wbc.build(q, v, ref)[0]], before, tol=0.0)
    assert wbc.layout_key != fresh.layout_key
    with pytest.raises(ValueError, match="position_task"):
        wbc.retune(replace(a, position_task="com"))


def test_schedule_entries_give_only_the_scheduled_settings(go2) -> None:
    base = default_classical_config(go2)
    faster = replace(base, footstep=replace(base.footstep, k_velocity=0.01), kp_swing=20.0)
    assert replace(base, speed_schedule=((0.5, faster),)).speed_schedule[0][1] is faster
    # An entry's other settings are not used: the config's own stand at every level, also after a change
    # made once the schedule was built (hwbc run --no-friction-observer / --friction-model do that).
    cfg = replace(base, speed_schedule=((0.5, replace(faster, mpc_every=base.mpc_every + 1)),))
    observer = replace(cfg.friction_observer, enabled=not cfg.friction_observer.enabled)
    ctrl = ClassicalController(go2, config=replace(cfg, friction_observer=observer))
    level = ctrl._level_configs[1]
    assert level.mpc_every == base.mpc_every and level.friction_observer == observer
    assert level.footstep.k_velocity == 0.01 and level.kp_swing == 20.0
    with pytest.raises(ValueError, match="increasing"):
        replace(base, speed_schedule=((0.5, faster), (0.5, base)))
    with pytest.raises(ValueError, match="without its own schedule"):
        replace(base, speed_schedule=((0.5, replace(base, speed_schedule=((1.0, base),))),))


def test_scheduled_config_blends_tuned_to_untuned(go2) -> None:
    base = default_classical_config(go2)
    params = {"wbc_mu_ratio": 0.8, "raibert_gain": 0.4, "mpc_alpha": 4.0}
    cfg = scheduled_config(go2, base, params, (0.6, 1.2))
    tuned = apply_params(go2, base, params)
    assert replace(cfg, speed_schedule=()) == tuned
    speeds = [v for v, _ in cfg.speed_schedule]
    assert len(speeds) == SCHEDULE_LEVELS and 0.6 < speeds[0] and speeds[-1] < 1.2
    assert cfg.speed_schedule[-1][1] == base
    k = [c.footstep.k_velocity for _, c in cfg.speed_schedule]
    mu = [c.wbc.mu for _, c in cfg.speed_schedule]
    assert tuned.footstep.k_velocity < k[0] < k[-2] < base.footstep.k_velocity  # monotone, geometric
    assert np.isclose(k[2] / tuned.footstep.k_velocity, (1 / 0.4) ** (3 / SCHEDULE_LEVELS))
    ratio = untuned_values(base)["wbc_mu_ratio"]
    assert np.isclose(mu[2], base.mpc.mu * (0.8 + (ratio - 0.8) * 3 / SCHEDULE_LEVELS))  # linear
    with pytest.raises(ValueError, match="v_tuned < v_untuned"):
        scheduled_config(go2, base, params, (1.2, 0.6))


def _closed_loop(robot, cfg_a, cfg_b, cmd, duration_s: float):
    """Two controllers on two identical plants under the same command; max |command difference| and the
    controllers at the end."""
    plants = [Plant(robot), Plant(robot)]
    ctrls = [ClassicalController(robot, config=cfg_a), ClassicalController(robot, config=cfg_b)]
    for p, c in zip(plants, ctrls, strict=True):
        c.reset(p.observe(cmd))
    dec = int(round(ctrls[0].control_dt / robot.dt))
    diff = 0.0
    for k in range(int(round(duration_s / robot.dt))):
        if k % dec == 0:
            outs = []
            for p, c in zip(plants, ctrls, strict=True):
                s = p.observe(cmd)
                outs.append(c.compute(s, s.t))
                p.set_command(outs[-1])
            diff = max(diff, max(float(np.abs(getattr(outs[0], f) - getattr(outs[1], f)).max()) for f in FIELDS))
        for p in plants:
            p.step()
    assert not any(p.fallen() for p in plants)
    return diff, ctrls


def test_below_the_schedule_the_controller_is_the_unscheduled_one(go2) -> None:
    base = default_classical_config(go2)
    params = {"wbc_mu_ratio": 0.85, "raibert_gain": 0.4, "kp_swing": 1.5}
    plain = apply_params(go2, base, params)
    diff, ctrls = _closed_loop(go2, plain, scheduled_config(go2, base, params, (0.6, 1.2)), np.array([0.5, 0, 0]), 1.5)
    assert diff == 0.0 and ctrls[1]._level == 0


def test_above_the_schedule_the_controller_runs_the_untuned_settings(go2) -> None:
    base = default_classical_config(go2)
    params = {"wbc_mu_ratio": 0.85, "raibert_gain": 0.4, "kp_swing": 1.5, "gait_period": 1.1}
    cfg = scheduled_config(go2, base, params, (0.1, 0.3))
    _, ctrls = _closed_loop(go2, cfg, cfg, np.array([0.5, 0.0, 0.0]), 1.5)
    c = ctrls[0]
    assert c._level == SCHEDULE_LEVELS
    assert c.wbc.config == base.wbc and c.mpc.config == base.mpc
    assert c.config.footstep == base.footstep and c.config.kp_swing == base.kp_swing
    untuned_period = base.gait_period_s or get_gait(base.gait, len(go2.config.feet)).period_s
    assert c._base_period == pytest.approx(untuned_period) and cfg.gait_period_s != pytest.approx(untuned_period)
    c.reset(Plant(go2).observe(np.zeros(3)))  # a new episode starts at the tuned settings
    assert c._level == 0 and c.wbc.config == cfg.wbc and c.config.footstep == cfg.footstep


def test_go2_tuned_schedule_keeps_the_flying_trot_up() -> None:
    """The shipped Go2 tuned parameters narrow the WBC's cone and lower the Raibert gain: unscheduled they
    fall at 2.5 m/s (session 9, 5.61 s); scheduled back to the untuned settings above 1.2 m/s they trot."""
    tuned = load_tuned("go2")
    assert tuned is not None and tuned.get("speed_schedule_mps") is not None
    spec = EpisodeSpec(robot="go2", controller="classical_tuned", duration_s=8.0, command=constant_command(2.5))
    r = run_episode(spec)
    assert not r["fell"] and r["metrics"]["vx_rmse"] < 0.1


@pytest.mark.parametrize("bad", [[1.2, 0.6], [0.6], [0.0, 1.0], ["0.6", 1.2], [0.6, float("inf")]])
def test_tuned_file_with_a_bad_speed_schedule_is_refused(tmp_path, bad) -> None:
    f = tmp_path / "go2.json"
    f.write_text(json.dumps({"params": {"raibert_gain": 0.5}, "speed_schedule_mps": bad}))
    with pytest.raises(ValueError, match="speed_schedule_mps must be"):
        load_tuned("go2", f)


def test_gait_switch_at_a_scheduled_level_keeps_the_wbc_in_use(go2) -> None:
    """``trot>bound>trot`` at 1.0 m/s with the scheduled tuned config (the benchmark's case): the switch to
    the bound happens at a level above 0, whose WBC gains are not the bound config's; it keeps the gains
    in use (the bound is not scheduled), and the schedule resumes on the trot."""
    from hwbc.runner import make_controller

    ctrl = make_controller("classical_tuned", go2, gait_schedule=((0.0, "trot"), (2.0, "bound"), (4.0, "trot")))
    plant = Plant(go2)
    cmd = np.array([1.0, 0.0, 0.0])
    ctrl.reset(plant.observe(cmd))
    dec = int(round(ctrl.control_dt / go2.dt))
    levels = set()
    for k in range(int(round(5.0 / go2.dt))):
        if k % dec == 0:
            s = plant.observe(cmd)
            plant.set_command(ctrl.compute(s, s.t))
            levels.add((ctrl.gait.name, ctrl._level))
        plant.step()
    assert not plant.fallen() and ctrl.info()["gait_switches"] >= 1
    assert ("bound", 4) in levels and ("trot", 4) in levels, levels  # 1.0 m/s: level 4 of 6


def test_reset_restores_level_0_in_a_gait_with_a_lead_in(go2) -> None:
    """The Go2's pace starts behind a trot lead-in (profile data), where the schedule does not run: after
    an episode at a higher level, ``reset`` must still give the pace its level-0 config and period."""
    base = default_classical_config(go2, "pace")
    params = {"raibert_gain": 0.5, "gait_period": 1.2, "kp_swing": 1.5}
    cfg = scheduled_config(go2, base, params, (0.1, 0.3))
    assert cfg.lead_in_gait == "trot"
    _, ctrls = _closed_loop(go2, cfg, cfg, np.array([0.5, 0.0, 0.0]), 1.5)
    c = ctrls[0]
    assert c._level == SCHEDULE_LEVELS and c.gait.name == "pace"
    c.reset(Plant(go2).observe(np.zeros(3)))
    assert c.gait.name == "trot"  # the lead-in
    assert c._level == 0 and c.config.footstep == cfg.footstep and c.config.kp_swing == cfg.kp_swing
    assert c._base_period == pytest.approx(cfg.gait_period_s) and c.wbc.config == cfg.wbc
