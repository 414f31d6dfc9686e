"""``ClassicalConfig.slip_friction``: both QPs' friction coefficient lowered after a standing sole turns
about the vertical (it slips), issue 15's G1 walk on a floor less slippery-proof than its model's mu."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mpc import friction_pyramid_faces
from rl_residual.core import residual_base_config
from robots import load_robot
from robots.sim import Perturbations, Simulator, constant_command
from wbc import ClassicalController, default_classical_config
from wbc.classical import SlipFrictionConfig


@pytest.fixture(scope="module")
def g1():
    return load_robot("g1")


@pytest.mark.parametrize(
    "bad",
    [
        {"mu": 0.0},
        {"mu": float("nan")},
        {"min_yaw_rate": -1.0},
        {"hold_s": float("inf")},
        {"hold_s": 0.0},
        {"min_stance_s": 0.0},  # a swinging foot has stood 0 s: its turning would count
        {"min_samples": 0},
    ],
)
def test_slip_friction_config_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="slip_friction"):
        SlipFrictionConfig(**bad)


def test_slip_friction_must_lower_the_friction_and_needs_soles(g1):
    cfg = default_classical_config(g1)
    with pytest.raises(ValueError, match="below the MPC's mu"):
        replace(cfg, slip_friction=replace(cfg.slip_friction, mu=cfg.mpc.mu))
    go2 = load_robot("go2")
    go2_cfg = default_classical_config(go2)
    with pytest.raises(ValueError, match="flat soles"):  # a point foot turns as it rolls
        ClassicalController(go2, config=replace(go2_cfg, slip_friction=SlipFrictionConfig(enabled=True, mu=0.3)))


def test_slip_friction_scales_both_qps_and_restores_the_configs_objects(g1):
    """The scale reaches the MPC and the WBC (the friction is the initial gait's settings); back at 1 both
    run on the config's own objects again (a run after the hold is the run without it)."""
    cfg = default_classical_config(g1)
    ctrl = ClassicalController(g1, config=cfg)
    ctrl._mu_scale = cfg.slip_friction.mu / cfg.mpc.mu
    ctrl._apply_friction()
    assert ctrl.mpc.config.mu == pytest.approx(cfg.slip_friction.mu)
    assert ctrl.wbc.config.mu == pytest.approx(cfg.wbc.mu * ctrl._mu_scale)
    ctrl._mu_scale = 1.0
    ctrl._apply_friction()
    assert ctrl.mpc.config is cfg.mpc and ctrl.wbc.config == cfg.wbc


def test_slip_friction_is_the_g1_profiles_only_and_not_the_residual_base(g1):
    """On in the G1 profile (a lower mu than its 0.4), off for the Go2 and under the shipped residuals."""
    cfg = default_classical_config(g1)
    assert cfg.slip_friction.enabled and cfg.slip_friction.mu < cfg.mpc.mu
    assert not residual_base_config(cfg).slip_friction.enabled
    assert not default_classical_config(load_robot("go2")).slip_friction.enabled


def _walk(robot, config, duration, friction_scale=1.0):
    """A 0.3 m/s walk on the true state: the simulator, the log, the controller, and per control step the
    WBC's forces (nc, 3) [N, world] with the WBC's and the MPC's friction coefficients in use."""
    ctrl = ClassicalController(robot, config=config)
    sim = Simulator(
        robot, ctrl, Perturbations(friction_scale=friction_scale), command=constant_command(0.3, 0.0, 0.0), seed=1
    )
    rec = {"t": [], "f": [], "mu": [], "mpc_mu": []}
    compute, record = ctrl.compute, ctrl._wbc_record
    now = [0.0]

    def timed(state, t):
        now[0] = t
        return compute(state, t)

    def wbc_record(sol):
        record(sol)
        rec["t"].append(now[0])
        rec["f"].append(sol.f_world.copy())
        rec["mu"].append(ctrl.wbc.config.mu)
        rec["mpc_mu"].append(ctrl.mpc.config.mu)

    ctrl.compute, ctrl._wbc_record = timed, wbc_record
    log = sim.run(duration)
    return sim, log, ctrl, {k: np.array(v) for k, v in rec.items()}


def test_g1_slip_friction_changes_nothing_on_a_floor_that_holds(g1):
    """Friction x1: no standing sole turns, the lower friction never switches on, and the walk is the one
    without the option, bit for bit."""
    cfg = default_classical_config(g1)
    off = replace(cfg, slip_friction=replace(cfg.slip_friction, enabled=False))
    _, log_on, ctrl_on, _ = _walk(g1, cfg, 2.0)
    _, log_off, _, _ = _walk(g1, off, 2.0)
    assert ctrl_on.slip_events == 0
    np.testing.assert_array_equal(log_on.tau, log_off.tau)
    np.testing.assert_array_equal(log_on.p_base_world, log_off.p_base_world)


@pytest.mark.slow
def test_g1_slip_friction_keeps_the_forces_inside_the_real_floors_cone(g1):
    """Friction x0.4 (MuJoCo's pyramidal cone, mu = 0.8 x 0.4 = 0.32, below the controller's 0.4): a sole
    slips, the controller lowers both QPs' mu to 0.3, and from then on every WBC force is inside the diamond
    of 0.3, so inside the floor's real cone; the walk stays up (4 s, true state)."""
    cfg = default_classical_config(g1)
    sim, log, ctrl, rec = _walk(g1, cfg, 4.0, friction_scale=0.4)
    assert not sim.fell
    assert ctrl.slip_events >= 1
    pm = sim.plant.plant_model
    # MuJoCo's contact friction is the larger of the two geoms' (the sole corners' and the floor's).
    mu_floor = float(sim.model.geom_friction[[pm.floor_geom, *pm.contact_geom], 0].max())
    assert mu_floor == pytest.approx(0.32, abs=0.01)
    low = rec["mu"] < cfg.wbc.mu
    assert low.any() and np.all(rec["mu"][low] == pytest.approx(cfg.slip_friction.mu))
    np.testing.assert_array_equal(rec["mpc_mu"] < cfg.mpc.mu, low)  # both QPs, at the same steps
    assert cfg.slip_friction.mu < mu_floor
    faces = friction_pyramid_faces(cfg.slip_friction.mu, "diamond")
    f = rec["f"][low].reshape(-1, 3)
    assert np.all(f @ faces.T <= 1e-6 * (1.0 + f[:, 2:3])), np.max(f @ faces.T)
    assert np.all(np.isfinite(log.tau)) and np.all(np.abs(log.tau) <= g1.limits.tau_max + 1e-9)
