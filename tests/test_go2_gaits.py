"""Go2 gaits on the one classical controller (issue 16): pace, bound, pronk, a static walk, and gait
switches on the fly, in closed loop on the true state."""

import numpy as np
import pytest

import hwbc.runner
from hwbc.cli import main
from mpc import GaitScheduler, get_gait
from robots.metrics import compute_metrics
from robots.sim import Simulator, constant_command
from wbc import ClassicalController


def _run(robot, controller, vx, duration):
    sim = Simulator(robot, controller, command=constant_command(vx))
    log = sim.run(duration)
    return sim, log


def _mean_vx(log, t_from):
    """Mean forward velocity [m/s] from ``t_from`` to the end (from the displacement: no cycle ripple)."""
    k = int(np.searchsorted(log.t, t_from))
    return float((log.p_base_world[-1, 0] - log.p_base_world[k, 0]) / (log.t[-1] - log.t[k]))


@pytest.mark.slow
@pytest.mark.parametrize(("gait", "vx"), [("walk", 0.3), ("pace", 0.5), ("bound", 1.0), ("pronk", 0.5)])
def test_go2_gait_walks_without_falling(go2, gait, vx):
    controller = ClassicalController(go2, gait)
    sim, log = _run(go2, controller, vx, 3.0)
    assert not sim.fell
    assert controller.info()["gait"] == gait  # the pace's trot lead-in is over
    # The commanded speed over the last 1.5 s, within 20 % (the 10 s acceptance figure is vx RMSE < 0.1).
    assert _mean_vx(log, 1.5) == pytest.approx(vx, rel=0.2)
    assert np.all(np.isfinite(log.tau)) and np.all(np.abs(log.tau) <= go2.limits.tau_max + 1e-9)


@pytest.mark.slow
def test_go2_trot_bound_trot_switch_on_the_fly(go2):
    controller = ClassicalController(go2, "trot", gait_schedule=((0.0, "trot"), (1.5, "bound"), (3.0, "trot")))
    gaits = []
    original = controller._stage_contacts

    def record(state, t, cmd):  # the gait in use and the contact flags at each control step
        out = original(state, t, cmd)
        gaits.append((controller.gait.name, out[1].copy()))
        return out

    controller._stage_contacts = record
    sim, log = _run(go2, controller, 1.0, 5.0)
    assert not sim.fell
    assert controller.info()["gait_switches"] == 2 and controller.gait.name == "trot"
    names = [g for g, _ in gaits]
    switches = [k for k in range(1, len(names)) if names[k] != names[k - 1]]
    assert [names[k] for k in switches] == ["bound", "trot"]
    # The bound leaves through a four-foot stance (switch_settle_s): all feet down before the trot.
    settle = round(controller._gait_mode("bound").config.switch_settle_s / controller.control_dt)
    assert all(gaits[k][1].all() for k in range(switches[1] - settle, switches[1]))
    assert names.index("bound") * controller.control_dt >= 1.5
    m = compute_metrics(log.window(4.0), skip_s=0.0)
    assert m["vx_rmse"] < 0.2  # back in the trot at the command


def test_request_gait_waits_for_all_feet_down(go2):
    """A request lands only once the swinging feet have touched down (open loop: scheduled contacts)."""
    controller = ClassicalController(go2, "trot")
    state = Simulator(go2, controller, command=constant_command(0.5)).observe()
    controller.reset(state)
    cmd = np.array([0.5, 0.0, 0.0])
    dt = controller.control_dt
    t = 0.0
    for _ in range(20):  # into the first trot swing
        controller._stage_contacts(state, t, cmd)
        t += dt
    controller.request_gait("pace")
    switched_at = None
    for _ in range(200):
        controller._stage_contacts(state, t, cmd)
        if controller.gait.name != "trot" or controller.config.gait == "pace":
            switched_at = t
            break
        t += dt
    # The trot's swing pair lands 0.25 s after its lift-off at t = 0; the pace then begins its lead-in.
    assert switched_at == pytest.approx(0.25, abs=dt)
    assert controller.config.gait == "pace" and controller.gait.name == "trot"  # pace config, trot lead-in
    with pytest.raises(ValueError, match="available gaits"):
        controller.request_gait("gallop")


def test_go2_walk_is_a_static_crawl():
    """One foot in swing at a time, four-foot phases between swings, lateral sequence RL, FL, RR, FR."""
    gait = get_gait("walk", 4)
    sched = GaitScheduler(gait)
    n = 1200
    plan = sched.contact_plan(0.0, gait.period_s / n, n)
    swinging = (~plan).sum(axis=1)
    assert swinging.max() == 1
    assert (swinging == 0).mean() == pytest.approx(4 * gait.duty_factor - 3.0, abs=1e-9)
    lift = [int(np.argmax(~plan[:, i])) for i in range(4)]  # first swing step of FL, FR, RL, RR
    order = [int(i) for i in np.argsort(lift)]
    k = order.index(2)
    assert order[k:] + order[:k] == [2, 0, 3, 1]  # cyclic: RL, FL, RR, FR


def test_pronk_lifts_all_feet_together():
    sched = GaitScheduler(get_gait("pronk", 4))
    plan = sched.contact_plan(0.0, 0.003, 200)
    assert np.all(plan.all(axis=1) | ~plan.any(axis=1))
    assert (~plan.any(axis=1)).any()  # a flight phase


@pytest.mark.parametrize(
    ("schedule", "contains"),
    [
        ("1:trot", "starts at time 0"),
        ("0:trot,2:bound,1:trot", "must increase"),
        ("0:trot,x:bound", "number expected"),
        ("0:trot,5", "T:GAIT"),
        ("0:trot,5:gallop", "gallop"),
    ],
)
def test_bad_gait_schedules_fail_in_one_line(schedule, contains, capsys, monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("a simulation started")

    monkeypatch.setattr(hwbc.runner.Simulator, "run", forbidden)
    code = main(["run", "go2", "--gait-schedule", schedule])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert contains in err


def test_gait_schedule_is_for_the_classical_controllers(capsys):
    assert main(["run", "go2", "--controller", "stand", "--gait-schedule", "0:trot"]) == 2
    assert "classical" in capsys.readouterr().err


def test_trot_duty_follows_the_commanded_speed(go2):
    """The profile's flying trot: duty 0.5 (the plain trot) up to 1.5 m/s, 0.38 from 2 m/s (a flight phase
    between the diagonal pairs), the cycle phase kept at the change."""
    controller = ClassicalController(go2, "trot")
    state = Simulator(go2, controller, command=constant_command(0.0)).observe()
    controller.reset(state)
    dt = controller.control_dt
    for vx, duty, period in ((1.5, 0.5, 0.4), (2.5, 0.38, 0.4), (1.75, 0.44, 0.4), (1.0, 0.5, 0.5)):
        t = 0.0
        for _ in range(5):
            before = controller.scheduler.phase(t - controller._gait_t0)
            controller._stage_contacts(state, t, np.array([vx, 0.0, 0.0]))
            assert controller.scheduler.phase(t - controller._gait_t0) == pytest.approx(before, abs=1e-9)
            t += dt
        assert controller.gait.duty_factor == pytest.approx(duty)
        assert controller.gait.period_s == pytest.approx(period)
    plan = GaitScheduler(controller.gait).contact_plan(0.0, 0.002, 250)  # back at 1 m/s: no flight phase
    assert plan.any(axis=1).all()
    with pytest.raises(ValueError, match="gait_duty_by_speed"):
        type(controller.config)(gait_duty_by_speed=((1.0, 0.5), (2.0, 1.2)))


@pytest.mark.slow
def test_go2_flying_trot_at_2_5_m_s(go2):
    """The trot at 2.5 m/s from a stand (a step command): the 0.5-duty trot fell at 2.97 s with its thighs
    at the torque limit; the flying trot holds the speed (10 s acceptance: vx RMSE 0.020)."""
    controller = ClassicalController(go2, "trot")
    sim, log = _run(go2, controller, 2.5, 4.0)
    assert not sim.fell
    assert controller.gait.duty_factor == pytest.approx(0.38)
    assert _mean_vx(log, 2.0) == pytest.approx(2.5, rel=0.05)
    assert np.all(np.isfinite(log.tau)) and np.all(np.abs(log.tau) <= go2.limits.tau_max + 1e-9)
