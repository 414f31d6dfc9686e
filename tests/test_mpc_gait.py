"""Gaits as data and the scheduler: phases, contact flags, durations, contact plans."""

import numpy as np
import pytest

from mpc import GAITS, Gait, GaitScheduler, available_gaits, get_gait


def test_registry_has_required_gaits():
    assert {"stand", "trot", "walking_trot", "pace", "bound"} <= set(available_gaits(4))
    assert {"stand", "walk"} <= set(available_gaits(2))
    for n_feet, gaits in GAITS.items():
        for g in gaits.values():
            assert g.n_feet == n_feet


def test_unknown_gait_lists_available():
    with pytest.raises(ValueError, match="trot"):
        get_gait("gallop_backwards", 4)
    with pytest.raises(ValueError, match="available"):
        get_gait("trot", 2)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(period_s=0.0, duty_factor=0.5, phase_offsets=(0.0,)),
        dict(period_s=0.5, duty_factor=0.0, phase_offsets=(0.0,)),
        dict(period_s=0.5, duty_factor=1.5, phase_offsets=(0.0,)),
        dict(period_s=0.5, duty_factor=0.5, phase_offsets=(1.0,)),
        dict(period_s=0.5, duty_factor=0.5, phase_offsets=()),
    ],
)
def test_gait_validation(kwargs):
    with pytest.raises(ValueError):
        Gait("bad", **kwargs)


def test_trot_diagonal_pairs_in_phase():
    sched = GaitScheduler(get_gait("trot", 4))
    for t in np.linspace(0.0, 2.0, 157):
        c = sched.contact_state(t)
        ph = sched.phase(t)
        assert c[0] == c[3] and c[1] == c[2]  # FL-RR, FR-RL
        assert c[0] != c[1]  # duty 0.5: exactly one pair in stance
        assert ph[0] == pytest.approx(ph[3]) and ph[1] == pytest.approx(ph[2])
        assert np.all((ph >= 0.0) & (ph < 1.0))


def test_pace_and_bound_pairs():
    pace = GaitScheduler(get_gait("pace", 4))
    bound = GaitScheduler(get_gait("bound", 4))
    for t in np.linspace(0.0, 1.0, 51):
        c = pace.contact_state(t)
        assert c[0] == c[2] and c[1] == c[3]  # left legs together
        c = bound.contact_state(t)
        assert c[0] == c[1] and c[2] == c[3]  # front legs together


def test_stand_always_in_contact():
    for n_feet in (4, 2):
        sched = GaitScheduler(get_gait("stand", n_feet))
        plan = sched.contact_plan(0.123, 0.025, 40)
        assert plan.all()
        assert np.all(sched.swing_phase(0.3) == 0.0)
        assert np.all(np.isinf(sched.time_to_touchdown(0.3)))
        assert sched.swing_duration == 0.0


@pytest.mark.parametrize("name,n_feet", [("trot", 4), ("walking_trot", 4), ("pace", 4), ("bound", 4), ("walk", 2)])
def test_contact_plan_respects_duty_factor(name, n_feet):
    gait = get_gait(name, n_feet)
    sched = GaitScheduler(gait)
    n_steps = 100  # dt = period / 100: duty * 100 is an integer for every registered gait
    plan = sched.contact_plan(0.0, gait.period_s / n_steps, n_steps)
    assert plan.shape == (n_steps, n_feet)
    np.testing.assert_allclose(plan.mean(axis=0), gait.duty_factor, atol=1e-12)
    # The plan is the contact state sampled at the step starts.
    t0 = 0.37
    plan = sched.contact_plan(t0, 0.026, 10)
    for k in range(10):
        np.testing.assert_array_equal(plan[k], sched.contact_state(t0 + 0.026 * k))


def test_biped_walk_has_double_support():
    gait = get_gait("walk", 2)
    assert gait.phase_offsets == (0.0, 0.5) and gait.duty_factor > 0.5
    sched = GaitScheduler(gait)
    plan = sched.contact_plan(0.0, gait.period_s / 200, 200)
    assert plan.any(axis=1).all()  # never both feet in the air
    double = plan.all(axis=1).mean()
    assert double == pytest.approx(2 * gait.duty_factor - 1.0, abs=1e-9)


def test_phases_and_timing_consistent():
    gait = get_gait("trot", 4)
    sched = GaitScheduler(gait)
    assert sched.stance_duration == pytest.approx(0.25) and sched.swing_duration == pytest.approx(0.25)
    t = 0.1  # FL, RR in stance 0.1 s after touchdown; FR, RL in swing 0.1 s after lift-off (offset 0.5)
    np.testing.assert_allclose(sched.phase(t), [0.2, 0.7, 0.7, 0.2])
    np.testing.assert_allclose(sched.stance_phase(t), [0.4, 0.0, 0.0, 0.4])
    np.testing.assert_allclose(sched.swing_phase(t), [0.0, 0.4, 0.4, 0.0])
    np.testing.assert_allclose(sched.time_since_liftoff(t), [0.0, 0.1, 0.1, 0.0])
    np.testing.assert_allclose(sched.time_to_touchdown(t), [0.4, 0.15, 0.15, 0.4])
    # Touchdown happens when time_to_touchdown says so.
    t_td = t + sched.time_to_touchdown(t)[1]
    assert not sched.contact_state(t_td - 1e-6)[1] and sched.contact_state(t_td + 1e-6)[1]
    assert sched.phase(t_td + 1e-6)[1] < 1e-4
