"""Plant-model perturbations: joint damping and friction loss, armature, link masses, base CoM, contacts.

Each reaches the plant's MjModel copy with the right value and is undone on reset; the physics they
stand for is checked against the analytic law (a damped joint's torque is -D qd and dissipates exactly
the power sum D qd^2; a joint with friction loss F holds a torque below F and slides against F above).
"""

from __future__ import annotations

import json
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from hwbc.cli import main
from hwbc.scenarios import Scenario, available_scenarios, get_scenario, load_scenarios
from rl_residual import DomainRandCfg, EnvCfg, ResidualEnvCore
from robots import JointCommand, load_robot
from robots.dataclass_io import from_dict
from robots.plant import Perturbations, Plant, link_mass_factors

#: Every plant-model field at once (per-joint damping: the calves 3, every other joint 1 N m s/rad).
REALISTIC = Perturbations(
    joint_damping={".*calf.*": 3.0, ".*": 1.0},
    joint_friction=0.3,
    armature_scale=2.0,
    link_mass_scale=0.15,
    link_mass_seed=7,
    com_offset_body=(0.01, -0.02, 0.005),
    contact_timeconst_s=0.04,
)


def _zero_command(robot) -> JointCommand:
    z = np.zeros(robot.nj)
    return JointCommand(robot.q_nominal[7:].copy(), z.copy(), z.copy(), z.copy(), z.copy())


def test_each_parameter_reaches_the_model_copy_and_is_undone_on_reset(go2):
    nominal = go2.mj_model
    plant = Plant(go2, REALISTIC)
    m, dofs, b = plant.model, go2.mj_qvel_idx, go2.mj_base_body
    calf = np.array(["calf" in n for n in go2.joint_names])
    np.testing.assert_array_equal(m.dof_damping[dofs], np.where(calf, 3.0, 1.0))
    np.testing.assert_array_equal(m.dof_damping[:6], 0.0)  # the free joint is not a motor
    np.testing.assert_array_equal(m.dof_frictionloss[dofs], 0.3)
    np.testing.assert_array_equal(m.dof_frictionloss[:6], 0.0)
    np.testing.assert_array_equal(m.dof_armature[dofs], 2.0 * nominal.dof_armature[dofs])
    f = link_mass_factors(m.nbody - 1, 0.15, 7)
    np.testing.assert_array_equal(m.body_mass[1:], nominal.body_mass[1:] * f)
    np.testing.assert_array_equal(m.body_inertia[1:], nominal.body_inertia[1:] * f[:, None])
    assert m.body_mass[0] == 0.0 and np.all(np.abs(f - 1.0) <= 0.15) and np.ptp(f) > 0.1
    np.testing.assert_allclose(m.body_ipos[b], nominal.body_ipos[b] + (0.01, -0.02, 0.005), atol=1e-15)
    np.testing.assert_array_equal(m.geom_solref[:, 0], 0.04)
    # The damping torque MuJoCo applies is -D qd, per joint.
    rng = np.random.default_rng(0)
    plant.data.qvel[dofs] = rng.uniform(-3.0, 3.0, go2.nj)
    mujoco.mj_forward(m, plant.data)
    np.testing.assert_allclose(
        plant.data.qfrc_damper[dofs], -np.where(calf, 3.0, 1.0) * plant.data.qvel[dofs], rtol=0, atol=1e-12
    )
    plant.reset()
    for name in ("dof_damping", "dof_frictionloss", "dof_armature", "body_mass", "body_inertia", "body_ipos"):
        np.testing.assert_array_equal(getattr(m, name), getattr(nominal, name), err_msg=name)
    np.testing.assert_array_equal(m.geom_solref, nominal.geom_solref)
    # Re-perturbing does not accumulate: a second reset with the same perturbations gives the same model.
    plant.reset(REALISTIC)
    plant.reset(REALISTIC)
    np.testing.assert_array_equal(m.body_mass[1:], nominal.body_mass[1:] * f)
    np.testing.assert_array_equal(m.dof_armature[dofs], 2.0 * nominal.dof_armature[dofs])


def test_link_mass_draw_is_seeded_and_the_perturbations_round_trip(go2, g1):
    a, b, c = (link_mass_factors(39, 0.2, s) for s in (3, 3, 4))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # Two plants of the same robot and seed get the same masses; the JSON form gives the same plant.
    p = replace(REALISTIC, link_mass_seed=11, joint_damping={".*knee.*": 2.0, ".*": 1.0})
    again = from_dict(Perturbations, json.loads(json.dumps(p.to_dict())))
    assert again == p
    np.testing.assert_array_equal(Plant(g1, again).model.body_mass, Plant(g1, p).model.body_mass)
    assert p.to_dict()["joint_damping"] == [[".*knee.*", 2.0], [".*", 1.0]]


def test_bad_plant_parameters_are_refused(go2):
    with pytest.raises(ValueError, match="match no joint"):
        Plant(go2, Perturbations(joint_damping={".*knee.*": 1.0}))  # a G1 joint name
    for bad in (
        {"joint_friction": -0.1},
        {"joint_damping": {"(": 1.0}},
        {"link_mass_scale": 1.0},
        {"armature_scale": float("nan")},
        {"contact_timeconst_s": 0.0},
        {"com_offset_body": (0.0, float("inf"), 0.0)},
    ):
        with pytest.raises(ValueError):
            Perturbations(**bad)


def _floating(robot, pert: Perturbations, qd0: np.ndarray) -> Plant:
    """The robot 2 m up in zero gravity (no contacts, no gravity work), joints moving at ``qd0``."""
    q0 = robot.q_nominal.copy()
    q0[2] += 2.0
    v0 = np.zeros(robot.nv)
    v0[6:] = qd0
    plant = Plant(robot, pert, q0, v0)
    plant.model.opt.gravity[:] = 0.0
    plant.set_command(_zero_command(robot))
    return plant


def _kinetic_energy(plant: Plant) -> float:
    m, d = plant.model, plant.data
    mv = np.zeros(m.nv)
    mujoco.mj_mulM(m, d, mv, d.qvel)
    return 0.5 * float(d.qvel @ mv)


def _coast(plant: Plant, duration_s: float) -> tuple[float, float, float]:
    """Step a zero-command plant; returns (kinetic-energy loss, damping work -int sum D qd^2 dt, the
    implicit-Euler balance: damping work at the end-of-step velocity plus 1/2 dv^T M dv per step) [J]."""
    m, d, dt = plant.model, plant.data, plant.robot.dt
    mujoco.mj_forward(m, d)
    e0, work, balance = _kinetic_energy(plant), 0.0, 0.0
    for _ in range(int(round(duration_s / dt))):
        v_old = d.qvel.copy()
        plant.step()
        mujoco.mj_forward(m, d)
        qd = d.qvel[plant.robot.mj_qvel_idx]
        np.testing.assert_allclose(
            d.qfrc_damper[plant.robot.mj_qvel_idx], -m.dof_damping[plant.robot.mj_qvel_idx] * qd, rtol=0, atol=1e-12
        )
        power = float(d.qfrc_passive @ d.qvel)  # the damper's power: only it is passive here
        dv, m_dv = d.qvel - v_old, np.zeros(m.nv)
        mujoco.mj_mulM(m, d, m_dv, dv)
        work += power * dt
        balance += -power * dt + 0.5 * float(dv @ m_dv)
    return e0 - _kinetic_energy(plant), -work, balance


def test_a_damped_free_swinging_robot_dissipates_the_damping_power(go2):
    # No gravity, contact, motor or friction: the only power is the damper's, -sum D qd^2, so the kinetic
    # energy (rotors included) falls by its time integral; undamped it is conserved.
    D = 2.0
    qd0 = np.random.default_rng(1).uniform(-4.0, 4.0, go2.nj)
    start = _floating(go2, Perturbations(), qd0)
    mujoco.mj_forward(start.model, start.data)
    e0 = _kinetic_energy(start)
    fine = load_robot("go2", dt=0.0005)  # the continuous-time law needs a small step (light calves: D dt / I)
    loss, work, _ = _coast(_floating(fine, Perturbations(joint_damping=D), qd0), 0.2)
    assert loss > 0.5 * e0  # it really slows down
    np.testing.assert_allclose(loss, work, rtol=0.025)
    loss, work, _ = _coast(_floating(fine, Perturbations(), qd0), 0.2)
    assert abs(loss) < 1e-3 * e0 and work == 0.0
    # At the harness's step the implicit integrator (implicitfast: damping implicit) adds its own
    # dissipation, 1/2 dv^T M dv per step: with it the balance closes.
    loss, work, balance = _coast(_floating(go2, Perturbations(joint_damping=D), qd0), 0.2)
    assert abs(loss - balance) < 2e-4 * e0 and loss > 1.03 * work


def test_joint_friction_holds_below_its_level_and_slides_against_it_above(go2):
    F, j = 0.3, go2.joint_names.index("FL_calf_joint")
    dof = go2.mj_qvel_idx[j]
    results = {}
    for tau in (0.2, 0.5):
        for friction in (0.0, F):
            plant = _floating(go2, Perturbations(joint_friction={"FL_calf_joint": friction}), np.zeros(go2.nj))
            cmd = _zero_command(go2)
            cmd.tau_ff[j] = tau
            plant.set_command(cmd)
            for _ in range(50):  # 0.1 s
                plant.step()
            mujoco.mj_forward(plant.model, plant.data)
            results[tau, friction] = (abs(plant.data.qvel[dof]), plant.data.qfrc_constraint[dof])
    # Below F the joint sticks (the soft constraint lets it creep), free it spins up.
    assert results[0.2, F][0] < 0.02 * results[0.2, 0.0][0]
    np.testing.assert_allclose(results[0.2, F][1], -0.2, atol=0.01)
    # Above F it slides, and the friction force is exactly F against the motion.
    assert results[0.5, F][0] > 0.2 * results[0.5, 0.0][0]
    np.testing.assert_allclose(results[0.5, F][1], -F, rtol=1e-6)


def test_scenarios_joint_friction_and_model_mismatch(tmp_path):
    assert {"joint_friction", "model_mismatch"} <= set(available_scenarios())
    p = get_scenario("joint_friction").perturbations(16.0, 0)
    assert p.joint_damping == ((".*", 2.0),) and p.joint_friction == ((".*", 0.3),)
    mm = get_scenario("model_mismatch")
    draws = [mm.perturbations(16.0, s) for s in range(3)]
    assert draws[0] == mm.perturbations(16.0, 0)  # per seed, whatever the controller
    for d in draws:
        assert 0.5 <= d.armature_scale <= 2.0 and d.link_mass_scale == 0.15 and d.contact_timeconst_s == 0.04
        np.testing.assert_allclose(np.linalg.norm(d.com_offset_body), 0.02)
    assert len({d.link_mass_seed for d in draws}) == 3 and len({d.armature_scale for d in draws}) == 3
    # The other scenarios keep a nominal plant model.
    assert get_scenario("push").perturbations(16.0, 0).joint_damping == ()
    # A scenario file: per-joint-group damping as a mapping, xyz CoM offset; round trip through to_dict.
    path = tmp_path / "s.yaml"
    path.write_text(
        "- name: stiff_knees\n  duration_s: 2\n  joint_damping: {'.*knee.*': 2.5, '.*': 1}\n"
        "  com_offset_m: [0.01, 0, 0]\n  armature_scale: [0.8, 1.2]\n"
    )
    s = load_scenarios(path)["stiff_knees"]
    assert s.joint_damping == ((".*knee.*", 2.5), (".*", 1.0))
    assert s.perturbations(30.0, 0).com_offset_body == (0.01, 0.0, 0.0)
    assert from_dict(Scenario, s.to_dict()) == s
    path.write_text("- name: bad\n  duration_s: 2\n  joint_friction: {'.*': -1}\n")
    with pytest.raises(ValueError, match="joint_friction"):
        load_scenarios(path)


def test_domain_randomisation_of_the_plant_model(go2):
    # Unset (the default) the plant-model ranges draw nothing: the episode is what it was before they
    # existed. Set, each is drawn within its range, after every other draw.
    def params(dr: DomainRandCfg, seed: int):
        core = ResidualEnvCore(go2, "pure_rl", EnvCfg(domain_rand=dr), None, np.random.default_rng(seed))
        return core.sample_params(), core.rng.uniform()

    base = DomainRandCfg()
    assert base.joint_damping is None and base.link_mass_scale is None
    ranged = replace(
        base,
        joint_damping=(1.0, 2.0),
        joint_friction=(0.2, 0.3),
        armature_scale=(0.5, 2.0),
        link_mass_scale=(0.1, 0.15),
        com_offset_m=(0.0, 0.02),
        contact_timeconst_s=(0.02, 0.04),
    )
    (a, next_a), (b, next_b) = params(base, 5), params(ranged, 5)
    a_dict, b_dict = a.perturbations.to_dict(), Perturbations(**{**vars(b.perturbations), **_NOMINAL_PLANT}).to_dict()
    assert a_dict == b_dict
    assert next_a != next_b  # the ranged config drew more
    p = b.perturbations
    assert 1.0 <= p.joint_damping[0][1] <= 2.0 and 0.2 <= p.joint_friction[0][1] <= 0.3
    assert 0.5 <= p.armature_scale <= 2.0 and 0.1 <= p.link_mass_scale <= 0.15
    assert np.linalg.norm(p.com_offset_body) <= 0.02 and 0.02 <= p.contact_timeconst_s <= 0.04
    with pytest.raises(ValueError, match="link_mass_scale"):
        DomainRandCfg(link_mass_scale=(0.5, 1.5))


_NOMINAL_PLANT = {
    "joint_damping": (),
    "joint_friction": (),
    "armature_scale": 1.0,
    "link_mass_scale": 0.0,
    "link_mass_seed": 0,
    "com_offset_body": (0.0, 0.0, 0.0),
    "contact_timeconst_s": None,
}


def test_cli_plant_options_reach_the_result_file(tmp_path, capsys):
    out = tmp_path / "r.json"
    argv = ["stand", "go2", "--duration", "0.05", "--json", str(out), "--joint-damping", "2", "--joint-friction"]
    assert main([*argv, "0.3", "--com-offset", "0.02", "--link-mass-scale", "0.1", "--seed", "4"]) == 0
    pert = json.loads(out.read_text())["perturbations"]
    assert pert["joint_damping"] == [[".*", 2.0]] and pert["joint_friction"] == [[".*", 0.3]]
    assert pert["link_mass_scale"] == 0.1 and pert["link_mass_seed"] == 4
    np.testing.assert_allclose(np.linalg.norm(pert["com_offset_body"]), 0.02)
    capsys.readouterr()
    for bad in (
        ["--joint-damping", "nan"],
        ["--joint-friction", "-1"],
        ["--armature-scale", "inf"],
        ["--link-mass-scale", "1"],
        ["--com-offset", "0.1,0.2"],
        ["--contact-softness", "0.001"],  # below 2 physics steps
        ["--motor-strength", "0"],
    ):
        assert main(["stand", "go2", "--duration", "0.05", *bad]) == 2, bad
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err


# ---------------------------------------------------------------------------------------------- compensation
def test_friction_feedforward_adds_exactly_the_model_and_nothing_by_default(go2):
    from robots.plant import observe_state
    from wbc import ClassicalController, default_classical_config
    from wbc.classical import JointFrictionModel, friction_feedforward

    plant = Plant(go2)
    state = observe_state(go2, plant.model, plant.data, np.array([0.5, 0.0, 0.0]))
    state.qd_joints = np.random.default_rng(2).uniform(-2.0, 2.0, go2.nj)  # a moving robot
    model = JointFrictionModel(damping={".*calf.*": 1.5, ".*": 2.0}, coulomb=0.3, eps=0.05)
    assert JointFrictionModel().damping == () and default_classical_config(go2).friction_compensation == (
        JointFrictionModel()
    )
    plain = ClassicalController(go2)
    compensated = ClassicalController(go2, config=replace(default_classical_config(go2), friction_compensation=model))
    cmds = []
    for ctrl in (plain, compensated):
        ctrl.reset(state)
        cmds.append(ctrl.compute(state, 0.0))
    a, b = cmds
    np.testing.assert_allclose(b.qd_des, a.qd_des, rtol=0, atol=1e-9)
    calf = np.array(["calf" in n for n in go2.joint_names])
    expected = np.where(calf, 1.5, 2.0) * a.qd_des + 0.3 * np.tanh(a.qd_des / 0.05)
    np.testing.assert_allclose(b.tau_ff - a.tau_ff, expected, rtol=0, atol=1e-8)
    np.testing.assert_allclose(
        friction_feedforward(a.qd_des, np.full(go2.nj, 2.0), np.zeros(go2.nj), 0.05, np.full(go2.nj, 0.1)),
        np.clip(2.0 * a.qd_des, -0.1, 0.1),
    )


def test_friction_compensation_keeps_the_damped_trot_up(go2):
    # Joint damping 2 N m s/rad and friction loss 0.3 N m topple the classical trot at ~4 s (vx 0.5; 4.0 s
    # since both friction pyramids assume mu 0.4, ~3 s with the WBC's at 0.5); with the friction model as
    # feed-forward it walks on (both without the friction observer, which would find the friction itself:
    # tests/test_friction_compensation.py).
    from robots.sim import Simulator, constant_command
    from wbc import ClassicalController, default_classical_config
    from wbc.classical import JointFrictionModel
    from wbc.friction import FrictionObserverConfig

    pert = Perturbations(joint_damping=2.0, joint_friction=0.3)
    plain = replace(default_classical_config(go2), friction_observer=FrictionObserverConfig(enabled=False))
    config = replace(plain, friction_compensation=JointFrictionModel(2.0, 0.3))
    runs = {}
    for name, cfg in (("plain", plain), ("compensated", config)):
        ctrl = ClassicalController(go2, config=cfg)
        sim = Simulator(go2, ctrl, pert, constant_command(0.5), seed=0)
        log = sim.run(4.5)
        runs[name] = (sim.fell, log.p_base_world[-1, 0])
    assert runs["plain"][0] and not runs["compensated"][0]
    assert runs["compensated"][1] > 1.0  # it walked (0.5 m/s for 4.5 s)


def test_identify_recovers_known_joint_friction_and_armature(tmp_path, capsys):
    from hwbc.cli import read_friction_model
    from hwbc.identify import ChirpCfg, identify_joint_friction

    true_damping = {".*calf.*": 1.5, ".*": 2.0}
    pert = Perturbations(joint_damping=true_damping, joint_friction=0.3, armature_scale=1.5)
    result = identify_joint_friction("go2", pert)
    go2 = load_robot("go2")
    for j, a0 in zip(result["joints"], go2.model.armature[6:], strict=True):
        d = 1.5 if "calf" in j["name"] else 2.0
        assert abs(j["damping"] - d) < 0.1 * d and abs(j["coulomb"] - 0.3) < 0.03, j
        assert abs(j["armature"] - 1.5 * a0) < 0.1 * 1.5 * a0, j
        assert j["damping_se"] < 0.05 and j["n_fit"] > 1000
    # The nominal robot has nothing to find.
    nominal = identify_joint_friction("go2", cfg=None)
    assert max(abs(j["damping"]) + abs(j["coulomb"]) for j in nominal["joints"]) < 1e-3
    # The G1 too (29 joints chirping spin its base: the base acceleration enters the joint rows exactly).
    g1 = load_robot("g1")
    pert = Perturbations(joint_damping=1.0, joint_friction=0.3, armature_scale=1.5)
    result = identify_joint_friction("g1", pert, ChirpCfg(duration_s=3.0))
    for j, a0 in zip(result["joints"], g1.model.armature[6:], strict=True):
        assert abs(j["damping"] - 1.0) < 0.1 and abs(j["coulomb"] - 0.3) < 0.03, j
        assert abs(j["armature"] - 1.5 * a0) < 0.1 * 1.5 * a0, j
    nominal = identify_joint_friction("g1", cfg=ChirpCfg(duration_s=1.0))
    assert max(abs(j["damping"]) + abs(j["coulomb"]) for j in nominal["joints"]) < 1e-3
    # The file `hwbc identify --json` writes is what `hwbc run --friction-model` reads.
    out = tmp_path / "fit.json"
    assert main(["identify", "go2", "--joint-friction", "0.3", "--duration", "2", "--json", str(out)]) == 0
    model = read_friction_model(out)
    damping, coulomb = model.per_joint(go2)
    np.testing.assert_allclose(coulomb, 0.3, atol=0.03)
    np.testing.assert_allclose(damping, 0.0, atol=0.05)
    capsys.readouterr()
    assert main(["identify", "go2", "--json", str(out)]) == 2  # no silent overwrite
    assert main(["run", "go2", "--controller", "stand", "--friction-model", str(out)]) == 2  # classical only
