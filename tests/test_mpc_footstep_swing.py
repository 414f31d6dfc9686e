"""Raibert footholds and quintic swing trajectories: boundary conditions, re-targeting, timing."""

import time

import numpy as np
import pytest

from mpc import (
    FootstepConfig,
    SwingConfig,
    SwingTrajectory,
    contact_offsets_foot,
    foot_offsets_base,
    foothold_height,
    footholds_to_contacts,
    hip_positions_world,
    lever_arm_positions,
    quintic_coefficients,
    raibert_footholds,
)

P_HIP = np.array([[0.19, 0.16, 0.3], [0.19, -0.16, 0.3], [-0.19, 0.16, 0.3], [-0.19, -0.16, 0.3]])
P_COM = np.array([0.0, 0.0, 0.3])


def _plan(v, v_cmd=None, yaw_rate=0.0, t_td=0.0, config=None):
    v = np.asarray(v, dtype=float)
    v_cmd = v if v_cmd is None else np.asarray(v_cmd, dtype=float)
    return raibert_footholds(P_HIP, P_COM, v, v_cmd, yaw_rate, 0.25, t_td, 0.02, config or FootstepConfig())


def test_zero_velocity_lands_under_hip():
    p = _plan([0.0, 0.0, 0.0])
    np.testing.assert_allclose(p[:, :2], P_HIP[:, :2], atol=1e-12)
    np.testing.assert_allclose(p[:, 2], 0.02)


def test_forward_velocity_shifts_by_half_stance_travel():
    v = np.array([0.4, 0.0, 0.0])
    p = _plan(v)  # v == v_cmd, touchdown now: shift v T_stance / 2 = 0.05 m
    np.testing.assert_allclose(p[:, :2] - P_HIP[:, :2], np.tile([0.05, 0.0], (4, 1)), atol=1e-12)
    # Velocity feedback: going faster than commanded steps further.
    p_fast = _plan(v, v_cmd=[0.2, 0.0, 0.0])
    np.testing.assert_allclose(p_fast[:, 0] - p[:, 0], 0.03 * 0.2, atol=1e-12)
    # Hip projection: touchdown 0.1 s ahead moves the hip by v_cmd * 0.1.
    p_later = _plan(v, t_td=0.1)
    np.testing.assert_allclose(p_later[:, 0] - p[:, 0], 0.04, atol=1e-12)


def test_yaw_rate_rotates_hips_and_adds_capture_term():
    p = _plan([0.0, 0.0, 0.0], yaw_rate=1.0, t_td=0.2)
    r = P_HIP[:, :2]
    c, s = np.cos(0.2), np.sin(0.2)
    np.testing.assert_allclose(p[:, :2], r @ np.array([[c, -s], [s, c]]).T, atol=1e-12)
    v = np.array([0.5, 0.0, 0.0])
    p_v = _plan(v, yaw_rate=1.0)
    # (h / 2g) (v x w): v along x, w along z -> -y shift of h/(2g) * 0.5.
    h = 0.3 - 0.02
    np.testing.assert_allclose(p_v[:, 1] - P_HIP[:, 1], -0.5 * h / 9.81 * 0.5, atol=1e-12)


def test_never_touching_down_keeps_hip():
    p = _plan([0.0, 0.0, 0.0], yaw_rate=1.0, t_td=np.inf)
    np.testing.assert_allclose(p[:, :2], P_HIP[:, :2], atol=1e-12)


def test_offset_clamped():
    cfg = FootstepConfig(max_offset=0.1)
    p = _plan([3.0, 1.0, 0.0], v_cmd=[0.0, 0.0, 0.0], config=cfg)
    d = np.linalg.norm(p[:, :2] - P_HIP[:, :2], axis=1)
    np.testing.assert_allclose(d, 0.1, atol=1e-12)
    with pytest.raises(ValueError):
        FootstepConfig(max_offset=0.0)


def test_robot_helpers(robot):
    off = foot_offsets_base(robot)
    assert off.shape == (len(robot.config.feet), 3)
    p_foot = hip_positions_world(robot.q_nominal[:3], 0.0, off)
    p_c = footholds_to_contacts(p_foot, 0.0, robot.contact_foot_index, contact_offsets_foot(robot))
    np.testing.assert_allclose(p_c, robot.contact_positions(robot.q_nominal), atol=1e-12)
    z_ground = foothold_height(robot) - (robot.config.foot_radius if robot.config.foot_geom == "sphere" else 0.0)
    assert z_ground == 0.0
    np.testing.assert_allclose(p_foot[:, 2], foothold_height(robot), atol=1e-9)


# ---------------------------------------------------------------------------------------------- swing

P0 = np.array([0.2, 0.15, 0.02])
PF = np.array([0.3, 0.12, 0.02])
V0 = np.array([0.1, -0.05, 0.2])


def test_quintic_boundary_conditions():
    c = quintic_coefficients(np.array([1.0]), np.array([2.0]), np.array([3.0]), np.array([-1.0]), 0.7)[:, 0]
    T = 0.7
    p = np.polyval(c[::-1], T)
    v = np.polyval(np.polyder(c[::-1]), T)
    a = np.polyval(np.polyder(c[::-1], 2), T)
    assert (p, v, a) == pytest.approx((-1.0, 0.0, 0.0), abs=1e-10)


def test_swing_boundary_conditions_and_apex():
    cfg = SwingConfig(lift_height=0.08)
    sw = SwingTrajectory(P0, PF, 0.25, cfg, v_liftoff_world=V0)
    s0 = sw.evaluate(0.0)
    np.testing.assert_allclose(s0.p_world, P0, atol=1e-12)
    np.testing.assert_allclose(s0.v_world, V0, atol=1e-12)
    np.testing.assert_allclose(s0.a_world, 0.0, atol=1e-9)
    sT = sw.evaluate(0.25)
    np.testing.assert_allclose(sT.p_world, PF, atol=1e-12)
    np.testing.assert_allclose(sT.v_world, 0.0, atol=1e-9)
    np.testing.assert_allclose(sT.a_world, 0.0, atol=1e-7)
    ts = np.linspace(0.0, 0.25, 501)
    z = np.array([sw.evaluate(t).p_world[2] for t in ts])
    assert z.max() == pytest.approx(0.02 + 0.08, abs=1e-9)
    assert ts[z.argmax()] == pytest.approx(0.125, abs=1e-3)
    # Holds the foothold after touchdown.
    np.testing.assert_allclose(sw.evaluate(0.4).p_world, PF)


def _numeric_derivative_check(sw, ts):
    h = 1e-6
    for t in ts:
        s = sw.evaluate(t)
        sp, sm = sw.evaluate(t + h), sw.evaluate(t - h)
        np.testing.assert_allclose((sp.p_world - sm.p_world) / (2 * h), s.v_world, atol=1e-5)
        np.testing.assert_allclose((sp.v_world - sm.v_world) / (2 * h), s.a_world, atol=1e-3)


def test_swing_derivatives_consistent():
    sw = SwingTrajectory(P0, PF, 0.25, v_liftoff_world=V0)
    _numeric_derivative_check(sw, np.linspace(0.01, 0.24, 16))  # avoids the apex, where the jerk jumps


@pytest.mark.parametrize("t_switch", [0.05, 0.125, 0.2])
def test_retarget_is_continuous(t_switch):
    sw = SwingTrajectory(P0, PF, 0.25, v_liftoff_world=V0)
    before = sw.evaluate(t_switch)
    new_target = PF + np.array([0.05, -0.03, 0.01])
    assert sw.retarget(t_switch, new_target)
    after = sw.evaluate(t_switch)
    np.testing.assert_allclose(after.p_world, before.p_world, atol=1e-12)
    np.testing.assert_allclose(after.v_world, before.v_world, atol=1e-9)
    np.testing.assert_allclose(after.a_world, before.a_world, atol=1e-6)
    end = sw.evaluate(0.25)
    np.testing.assert_allclose(end.p_world, new_target, atol=1e-12)
    np.testing.assert_allclose(end.v_world, 0.0, atol=1e-9)
    _numeric_derivative_check(sw, np.linspace(t_switch + 0.005, 0.245, 7))


def test_retarget_every_tick_stays_smooth():
    """The footstep planner moves the target every control tick: the path stays smooth."""
    dt = 0.002
    sw = SwingTrajectory(P0, PF, 0.25)
    ts = np.arange(0.0, 0.25 + 1e-12, dt)
    p = []
    for k, t in enumerate(ts):
        sw.retarget(t, PF + np.array([0.0004 * k, 0.0, 0.0]))
        p.append(sw.evaluate(t).p_world)
    p = np.array(p)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert step.max() < 2.0 * dt  # < 2 m/s everywhere
    assert not sw.retarget(0.24, PF)  # frozen in the last 30 ms
    np.testing.assert_allclose(sw.evaluate(0.25).v_world, 0.0, atol=1e-9)


@pytest.mark.benchmark
def test_swing_cost_per_call():
    """A wall-clock bound: off by default, run with ``pytest -m benchmark`` (``make bench-tests``)."""
    sw = SwingTrajectory(P0, PF, 0.25)
    n = 2000
    t0 = time.perf_counter()
    for k in range(n):
        t = 0.2 * k / n
        sw.retarget(t, PF)
        sw.evaluate(t)
    per_call = (time.perf_counter() - t0) / n
    # ~45 us on a quiet core of this machine; the bound leaves room for a loaded CI box.
    assert per_call < 200e-6, f"retarget + evaluate took {per_call * 1e6:.1f} us"


def test_lever_arm_positions_switch_at_touchdown():
    p_now = np.zeros((2, 3))
    p_next = np.ones((2, 3))
    plan = np.array([[1, 0], [1, 0], [0, 1], [0, 1], [1, 1]], dtype=bool)
    P = lever_arm_positions(p_now, p_next, plan)
    assert P.shape == (5, 2, 3)
    # Contact 0: in stance now, lifts off at step 2, lands at step 4 -> next position from step 4.
    np.testing.assert_array_equal(P[:, 0, 0], [0, 0, 0, 0, 1])
    # Contact 1: in swing now, lands at step 2.
    np.testing.assert_array_equal(P[:, 1, 0], [0, 0, 1, 1, 1])
