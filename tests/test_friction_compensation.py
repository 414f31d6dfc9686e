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


class _PerJointReference:
    """The per-joint RLS of ``wbc.friction`` as first written (boolean-indexed ``einsum`` updates of the
    used joints, the gate from the normalised weights): what the vectorised observer must reproduce."""

    def __init__(self, robot, cfg: FrictionObserverConfig) -> None:
        import pinocchio as pin

        self.pin, self.robot, self.cfg, nj = pin, robot, cfg, robot.nj
        self.data = robot.model.createData()
        self.theta, self.P = np.zeros((nj, 2)), np.tile(np.eye(2) * cfg.initial_variance, (nj, 1, 1))
        self.count, self.info, self.err2 = np.zeros(nj), np.zeros(nj), np.zeros(nj)
        self.prev, self.gate_is_open, self.stat, self.stat_max, self.opened_at = None, False, 0.0, 0.0, None

    def update(self, q, v, t, free) -> None:
        if self.prev is None or not t - self.prev[2] > 0.0:
            return
        cfg, robot = self.cfg, self.robot
        q0, v0, t0, cmd, free0 = self.prev
        dt = t - t0
        v_mid = 0.5 * (v0 + v)
        tau_rnea = self.pin.rnea(robot.model, self.data, q0, v_mid, (v - v0) / dt)[6:]
        tm = robot.limits.tau_max

        def applied(qj, qdj):
            return np.clip(cmd.kp * (cmd.q_des - qj) + cmd.kd * (cmd.qd_des - qdj) + cmd.tau_ff, -tm, tm)

        d = 0.5 * (applied(q0[7:], v0[6:]) + applied(q[7:], v[6:])) - tau_rnea
        qd = v_mid[6:]
        use = free & free0 & np.isfinite(d) & (np.abs(d) < cfg.max_residual) & (np.abs(qd) >= cfg.min_speed)
        if not use.any():
            return
        phi = np.stack([qd, np.tanh(qd / cfg.eps)], axis=1)[use]
        P, theta, lam = self.P[use], self.theta[use], cfg.forgetting
        Pphi = np.einsum("nij,nj->ni", P, phi)
        gain = Pphi / (lam + np.einsum("ni,ni->n", phi, Pphi))[:, None]
        err = d[use] - np.einsum("ni,ni->n", phi, theta)
        self.theta[use] = np.clip(theta + gain * err[:, None], 0.0, [cfg.max_damping, cfg.max_coulomb])
        self.P[use] = (P - np.einsum("ni,nj->nij", gain, Pphi)) / lam
        n_prev = self.count[use]
        self.count[use] = lam * n_prev + 1.0
        self.info[use] = lam * self.info[use] + qd[use] ** 2
        self.err2[use] = (lam * n_prev * self.err2[use] + err**2) / self.count[use]
        if self.count.sum() >= cfg.gate_min_samples:
            w, g = self.info / self.info.sum(), np.array([cfg.gate_speed, 1.0])
            var = self.err2 * np.einsum("i,nij,j->n", g, self.P, g)
            self.stat = float(w @ (self.theta @ g)) - cfg.gate_sigmas * float(np.sqrt(w**2 @ var))
            self.stat_max = max(self.stat_max, self.stat)
            if self.gate_is_open and self.stat < cfg.gate_close:
                self.gate_is_open = False
            elif not self.gate_is_open and self.stat > cfg.gate_open:
                self.gate_is_open = True
                self.opened_at = self.opened_at if self.opened_at is not None else float(t)

    def command(self, q, v, t, cmd, free) -> None:
        self.prev = (q.copy(), v.copy(), float(t), cmd, free.copy())

    def skip(self) -> None:
        self.prev = None


def _record_observer_inputs(robot_name: str, pert: Perturbations, duration_s: float) -> list[tuple]:
    """The friction observer's calls (update / command / skip, with copies of their arguments) over the
    default classical walk, stepping from the start (the G1's start-up weight shift off: it stands 0.7 s, and
    a standing robot's joints do not move enough for the gate)."""
    from dataclasses import replace

    from wbc import ClassicalController

    robot = load_robot(robot_name)
    config = default_classical_config(robot)
    config = replace(config, start_shift=replace(config.start_shift, enabled=False))
    controller = ClassicalController(robot, config=config)
    obs, calls = controller._observer, []
    upd, cmd, skip = obs.update, obs.command, obs.skip

    def update(q, v, t, free):
        calls.append(("update", q.copy(), v.copy(), t, free.copy()))
        upd(q, v, t, free)

    def command(q, v, t, c, free):
        calls.append(("command", q.copy(), v.copy(), t, c, free.copy()))
        cmd(q, v, t, c, free)

    def skip_():
        calls.append(("skip",))
        skip()

    obs.update, obs.command, obs.skip = update, command, skip_
    from robots.sim import Simulator

    Simulator(robot, controller, command=constant_command(0.5), perturbations=pert).run(duration_s)
    return calls


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_vectorised_observer_matches_the_per_joint_reference(robot_name):
    # On a plant with joint friction (the gate opens at ~0.15 s) and one without (it stays shut), the
    # vectorised observer and the per-joint reference see the same calls: the same estimates to 1e-12
    # (the closed-form 2x2 products round like the einsum ones up to a fused multiply-add), the same
    # gate decisions at the same steps, the same statistic to 1e-12 N m.
    robot = load_robot(robot_name)
    cfg = default_classical_config(robot).friction_observer
    for pert, opens in ((Perturbations(joint_damping=2.0, joint_friction=0.3), True), (Perturbations(), False)):
        calls = _record_observer_inputs(robot_name, pert, 0.6)
        fast, ref = JointFrictionObserver(robot, cfg), _PerJointReference(robot, cfg)
        for call in calls:
            for obs in (fast, ref):
                getattr(obs, call[0])(*call[1:])
            if call[0] == "update":
                np.testing.assert_allclose(fast.theta, ref.theta, rtol=0.0, atol=1e-12)
                assert fast.gate_is_open == ref.gate_is_open
                assert fast.gate_statistic == pytest.approx(ref.stat, abs=1e-12)
        assert fast.gate_opened_at == ref.opened_at and (ref.opened_at is not None) == opens
        assert fast.gate_statistic_max == pytest.approx(ref.stat_max, abs=1e-12)


def test_observer_rows_update_like_independent_observers(go2):
    # Three robots' observers stepped as rows of one (wbc.batched): each row ends where its own
    # observer does, bit for bit (elementwise arithmetic; rows stepped in any subset and order).
    cfg = default_classical_config(go2).friction_observer
    calls = _record_observer_inputs("go2", Perturbations(joint_damping=2.0, joint_friction=0.3), 0.4)
    rng = np.random.default_rng(0)
    n, shift = 3, (0, 7, 31)  # row k replays the calls from its own offset (different states per row)
    many, single = JointFrictionObserver(go2, cfg, n=n), [JointFrictionObserver(go2, cfg) for _ in range(n)]
    pos = list(shift)
    while all(p < len(calls) for p in pos):
        rows = sorted(rng.choice(n, size=rng.integers(1, n + 1), replace=False))  # each makes its next call
        for kind in ("update", "command", "skip"):
            batch = [k for k in rows if calls[pos[k]][0] == kind]
            if not batch:
                continue
            args = [calls[pos[k]][1:] for k in batch]
            for k, a in zip(batch, args, strict=True):
                getattr(single[k], kind)(*a)
            b = np.array(batch)
            if kind == "update":
                many.update_rows(b, *(np.array([a[i] for a in args]) for i in range(4)))
            elif kind == "command":
                q, v, t, free = (np.array([a[i] for a in args]) for i in (0, 1, 2, 4))
                many.command_rows(b, q, v, t, [a[3] for a in args], free)
            else:
                many.skip_rows(b)
        for k in rows:
            pos[k] += 1
    for k in range(n):
        row = many.row(k)
        np.testing.assert_array_equal(row.theta, single[k].theta)
        assert row.info() == single[k].info()
