"""DCM-based step adjustment (``mpc.dcm_step_adjustment``) and the classical walk's push recovery
(``ClassicalConfig.push_recovery``): the step law's math on the LIPM, its gate, and the G1 under the
issue-15 pushes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mpc import dcm_step_adjustment, dcm_step_offset, periodic_step
from robots import load_robot
from robots.sim import Perturbations, Push, Simulator, constant_command
from wbc import ClassicalController, default_classical_config
from wbc.classical import PushRecoveryConfig

D, T, OMEGA = 0.118, 0.35, 3.8  # half step width [m], step time [s], LIPM frequency [1/s]
WIDE = (np.array([-5.0, -5.0]), np.array([5.0, 5.0]))  # step bounds that never bind [m]


@pytest.fixture(scope="module")
def g1():
    return load_robot("g1")


def _lipm_walk(xi_rel0: np.ndarray, v: np.ndarray, gain: float, n_steps: int, bounds=WIDE):
    """Steps of the LIPM (point foot, DCM ``xi(t) = u + (xi_0 - u) e^(w t)``) placed by
    ``dcm_step_adjustment`` at the nominal time T. Returns the DCM errors ``xi - u - b`` (n_steps + 1, 2) at
    each touchdown (relative to the foot that lands) and the steps (n_steps, 2). The first foot placed is
    the left one (side +1) from the right foot at the origin, whose DCM is ``xi_rel0`` now, T before the
    next touchdown."""
    u, xi, side = np.zeros(2), np.array(xi_rel0, dtype=float), 1.0
    errors = [xi - u - dcm_step_offset(v, -side, D, T, OMEGA)]
    steps = []
    for _ in range(n_steps):
        b = dcm_step_offset(v, side, D, T, OMEGA)
        r, t = dcm_step_adjustment(xi - u, b, periodic_step(v, side, D, T), *bounds, OMEGA, T, T, gain)
        assert t == pytest.approx(T)
        xi = u + (xi - u) * np.exp(OMEGA * t)  # the DCM at touchdown (continuous across it)
        u = u + r
        errors.append(xi - u - b)
        steps.append(r)
        side = -side
    return np.array(errors), np.array(steps)


@pytest.mark.parametrize("vy", [0.0, 0.2])
def test_dcm_step_adjustment_is_deadbeat_on_the_lipm(vy):
    """With gain 1 one step absorbs any DCM error: from the first touchdown on the DCM sits at the periodic
    gait's offset and every later step is the periodic gait's (``periodic_step``: length v_x T, the
    per-side widths of ``dcm_step_offset``)."""
    v = np.array([0.3, vy])
    xi0 = dcm_step_offset(v, -1.0, D, T, OMEGA) + np.array([0.12, -0.07])  # a pushed DCM
    errors, steps = _lipm_walk(xi0, v, 1.0, 5)
    assert np.linalg.norm(errors[0]) > 0.1
    np.testing.assert_allclose(errors[1:], 0.0, atol=1e-12)
    side = -1.0
    for r in steps[1:]:
        np.testing.assert_allclose(r, periodic_step(v, side, D, T), atol=1e-12)
        side = -side


@pytest.mark.parametrize("gain", [0.8, 0.9])
def test_a_damped_step_gain_contracts_the_dcm_error_by_one_minus_gain_times_e_wt(gain):
    """Below gain 1 the error left after a step is ``(1 - gain)`` of the error the step saw, and it grows by
    ``e^(w T)`` until the next: it contracts by ``(1 - gain) e^(w T)`` per step (< 1 for gain > 1 - e^(-w T))."""
    v = np.array([0.3, 0.0])
    xi0 = dcm_step_offset(v, -1.0, D, T, OMEGA) + np.array([0.1, 0.05])
    errors, _ = _lipm_walk(xi0, v, gain, 6)
    factor = (1.0 - gain) * np.exp(OMEGA * T)
    assert factor < 1.0
    # errors[k] is at the k-th touchdown; the first step sees errors[0] grown over T.
    np.testing.assert_allclose(errors[1], (1.0 - gain) * errors[0] * np.exp(OMEGA * T), atol=1e-12)
    np.testing.assert_allclose(errors[2:], errors[1:-1] * factor, atol=1e-12)


def test_dcm_step_adjustment_lands_earlier_when_the_nominal_step_is_out_of_bounds():
    """A DCM that diverges past the step bounds by the nominal touchdown: the step time is the latest at which
    the deadbeat step still fits (that step lies on the bound), so the step is still deadbeat; when even the
    earliest touchdown cannot fit, the earliest, with the step clipped to the bounds."""
    v = np.array([0.3, 0.0])
    side = 1.0
    b, r_nom = dcm_step_offset(v, side, D, T, OMEGA), periodic_step(v, side, D, T)
    lower, upper = np.array([-0.35, 0.0]), np.array([0.35, 0.45])
    xi_rel = np.array([0.2, 0.05])  # pushed forward: the deadbeat step at T is 0.2 e^(wT) - b_x ~ 0.7 m
    assert xi_rel[0] * np.exp(OMEGA * T) - b[0] > upper[0]
    r, t = dcm_step_adjustment(xi_rel, b, r_nom, lower, upper, OMEGA, T, 0.05)
    assert 0.05 < t < T
    deadbeat = xi_rel * np.exp(OMEGA * t) - b
    np.testing.assert_allclose(r, deadbeat, atol=1e-12)  # it fits at t: no clipping
    assert r[0] == pytest.approx(upper[0], abs=1e-9)  # the latest such time: on the length bound
    # Nothing fits: the earliest touchdown, clipped (the violation only grows with time).
    far = np.array([0.5, 0.05])
    r, t = dcm_step_adjustment(far, b, r_nom, lower, upper, OMEGA, T, 0.05)
    assert t == pytest.approx(0.05)
    assert r[0] == pytest.approx(upper[0])
    # A step that fits at the nominal time keeps it: the nominal gait's step (xi at its periodic offset).
    xi_nominal = (b + r_nom) * np.exp(-OMEGA * T)
    r, t = dcm_step_adjustment(xi_nominal, b, r_nom, lower, upper, OMEGA, T, 0.05)
    assert t == pytest.approx(T)
    np.testing.assert_allclose(r, r_nom, atol=1e-12)


def test_push_recovery_config_rejects_bad_values():
    for bad in (
        {"min_dcm_error": 0.0},
        {"hold_s": float("nan")},
        {"step_gain": 0.0},
        {"step_gain": 1.5},
        {"max_clock_rate": 0.5},
        {"double_support_clock_rate": float("inf")},
        {"min_swing_time_left": -0.1},
        {"w_base": -1.0},
        {"max_position_error": 0.0},
        {"dcm_switch_fraction": 2.0},
        {"max_step_length": 0.0},
        {"min_step_width": float("inf")},
    ):
        with pytest.raises(ValueError, match="push_recovery"):
            PushRecoveryConfig(**bad)


def test_g1_push_recovery_leaves_a_walk_without_a_large_dcm_error_unchanged(g1):
    """A walk whose DCM error stays below the gate (vx 0.3 m/s, no push) is bit for bit the walk without the
    push-recovery settings; the gate never opened."""
    cfg = default_classical_config(g1)
    assert cfg.push_recovery.enabled
    off = replace(cfg, push_recovery=replace(cfg.push_recovery, enabled=False))
    runs, ctrls = [], []
    for config in (cfg, off):
        ctrl = ClassicalController(g1, config=config)
        sim = Simulator(g1, ctrl, None, command=constant_command(0.3, 0.0, 0.0))
        runs.append(sim.run(2.0))
        ctrls.append(ctrl)
    np.testing.assert_array_equal(runs[0].q_joints, runs[1].q_joints)
    np.testing.assert_array_equal(runs[0].p_base_world, runs[1].p_base_world)
    assert ctrls[0].push_recoveries == 0
    assert 0.0 < ctrls[0].dcm_error_max < cfg.push_recovery.min_dcm_error


@pytest.mark.slow
@pytest.mark.parametrize("force", [(150.0, 0.0, 0.0), (0.0, 150.0, 0.0)], ids=["x", "+y"])
def test_g1_survives_150_n_pushes_with_dcm_step_adjustment(g1, force):
    """Issue 15's 150 N x 0.2 s pushes at 5 s into a 0.3 m/s walk (``hwbc run g1 --controller classical
    --vx 0.3 --push-force 150 --push-time 5 --push-duration 0.2 --push-direction x|y``, truth): it fell at
    5.71 s (x) and 6.17 s (+y) without the push recovery; with it, the gate opens, the steps come earlier,
    and it walks on, torques finite and within the limits."""
    ctrl = ClassicalController(g1)
    tau_ff = []  # the controller's feed-forward torques, before the actuator clips anything
    compute = ctrl.compute

    def recorded(state, t):
        cmd = compute(state, t)
        tau_ff.append(cmd.tau_ff.copy())
        return cmd

    ctrl.compute = recorded
    pert = Perturbations(pushes=(Push(5.0, 0.2, force),))
    sim = Simulator(g1, ctrl, pert, command=constant_command(0.3, 0.0, 0.0), seed=1)
    log = sim.run(7.0)
    assert not sim.fell
    assert ctrl.push_recoveries >= 1
    tau_ff = np.array(tau_ff)
    assert np.all(np.isfinite(tau_ff)) and np.all(np.isfinite(log.tau))
    assert np.all(np.abs(tau_ff) <= g1.limits.tau_max + 1e-9)
    v_late = log.v_base_world[log.t > 6.5, 0].mean()
    assert 0.0 < v_late < 0.8  # walking forward again, not vaulting
