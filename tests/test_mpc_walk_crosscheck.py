"""Our humanoid convex MPC against placo's walk pattern generator on one footstep plan (G1, 0.3 m/s, 8 steps).

Tolerances are the figures measured by ``python -m benchmarks.crosscheck.walk`` with margin (see the module
docstring of :mod:`benchmarks.crosscheck.walk` for why the two differ): CoM RMS 2.6 cm, max 6.1 cm, progress
-3.4 cm, sway 1.25 vs 2.13 cm, roll/pitch 2.2 deg. With the G1's default 0.4 s horizon our MPC falls on
this fixed plan (RMS 15 cm), so the bounds catch a broken MPC.
"""

import numpy as np
import pytest

from benchmarks.crosscheck.walk import (
    FootstepPlan,
    compare_trajectories,
    our_com_trajectory,
    placo_com_trajectory,
    straight_footstep_plan,
    support_margin,
    zmp_margins,
)
from mpc.footstep import foot_offsets_base

PLACO_TIMESTEP_S = 0.035


@pytest.fixture(scope="module")
def walk(g1):
    plan = straight_footstep_plan(0.3, 8, float(np.ptp(foot_offsets_base(g1)[:, 1])))
    ours = our_com_trajectory(plan, g1)
    ref = placo_com_trajectory(plan, g1, timestep_s=PLACO_TIMESTEP_S)
    return plan, ours, ref, compare_trajectories(g1, plan, ours, ref, ref_transition_s=PLACO_TIMESTEP_S)


def test_plan_timeline_matches_the_gait():
    plan = straight_footstep_plan(0.3, 8, 0.24)
    assert plan.n_footsteps == 10 and plan.sides[:3] == ("left", "right", "left")
    # G1 walk: 0.28 s single support, 0.07 s double support; start/end double supports of 0.28 s.
    assert plan.duration_s == pytest.approx(0.28 + 8 * 0.28 + 7 * 0.07 + 0.28)
    np.testing.assert_array_equal(plan.in_stance([0.1, 0.3, 0.58, 0.65]), [[1, 1], [0, 1], [1, 1], [1, 0]])
    # Feet advance 2 vx T_step per stride, the last step closes the feet; mean velocity over the walk.
    np.testing.assert_allclose(plan.p_sole_xy_world[-2:, 0], 7 * 0.3 * 0.35)
    np.testing.assert_allclose(plan.mean_velocity_xy, [7 * 0.3 * 0.35 / (8 * 0.28 + 7 * 0.07), 0.0])
    with pytest.raises(ValueError, match="alternate"):
        FootstepPlan(("left", "left", "right"), np.zeros((3, 2)), np.zeros(3), 0.28, 0.07, 0.28)


def test_support_margin_signs():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert support_margin(np.array([0.5, 0.25]), square) == pytest.approx(0.25)
    assert support_margin(np.array([1.5, 0.5]), square) == pytest.approx(-0.5)


def test_same_timeline(walk):
    plan, ours, ref, cmp = walk
    assert ours.n_failed_solves == 0
    np.testing.assert_allclose(ours.t, ref.t, atol=1e-9)
    assert ref.t[-1] == pytest.approx(plan.duration_s)
    # Both start at the feet midpoint at the same height; the LIPM keeps it exactly, the rigid body
    # within 2.2 cm over the compared window (RMS 0.5 cm; it sags 3.4 cm in the end double support).
    np.testing.assert_allclose(ours.p_com_world[0], ref.p_com_world[0], atol=1e-9)
    assert np.ptp(ref.p_com_world[:, 2]) < 1e-9
    window = (ours.t >= cmp.t_from) & (ours.t <= cmp.t_to)
    assert np.max(np.abs(ours.p_com_world[window, 2] - ref.p_com_world[0, 2])) < 0.035


def test_com_agrees_with_placo(walk):
    _, _, _, cmp = walk
    assert cmp.rms_xy < 0.04, cmp  # measured 2.6 cm
    assert cmp.max_xy < 0.09, cmp  # measured 6.1 cm
    assert cmp.rms_x < 0.03, cmp  # measured 1.9 cm
    assert abs(cmp.progress_error) < 0.055, cmp  # measured -3.4 cm (ours behind)
    assert cmp.max_roll_pitch < np.radians(5.0), cmp  # measured 2.2 deg


def test_lateral_sway_in_phase_and_smaller(walk):
    _, _, _, cmp = walk
    # Both sway towards the stance foot at every step; ours sways less (59 %): it tracks a straight CoM
    # line and keeps its CoP at the inner sole edge, placo tracks the ZMP to the foot centres.
    assert cmp.sway_towards_stance_ours == 1.0 and cmp.sway_towards_stance_ref == 1.0, cmp
    assert 0.015 < cmp.sway_ref < 0.03, cmp  # measured 2.13 cm
    assert 0.3 < cmp.sway_ours / cmp.sway_ref < 0.9, cmp  # measured 0.59
    assert abs(cmp.lateral_offset_ours) < 0.02, cmp  # measured -1.0 cm (a slow drift)


def test_zmp_inside_the_planned_support_polygon(g1, walk):
    plan, ours, ref, cmp = walk
    # Ours, over the whole walk: the CoP of the applied corner forces, which only stance corners carry.
    assert np.all(np.isfinite(ours.p_zmp_world))
    assert zmp_margins(g1, plan, ours).min() > -1e-6
    # placo's, with its 1 cm zmp_margin, but it reaches the new stance sole one placo timestep after a
    # lift-off (it constrains the ZMP at its timesteps only).
    assert cmp.zmp_margin_ref > 0.005, cmp  # measured 1.3 cm
    assert zmp_margins(g1, plan, ref, transition_s=PLACO_TIMESTEP_S).min() > 0.0
    assert zmp_margins(g1, plan, ref).min() < -0.05  # measured -9.7 cm without the transition allowance
