"""The G1's first step on a slippery floor (issue 15, friction x0.5): the diamond friction pyramid
(``mpc.friction_pyramid_faces``, MuJoCo's pyramidal cone) and the weight shift before the first step
(``ClassicalConfig.start_shift``)."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from mpc import MPCConfig, friction_pyramid_faces
from robots import load_robot
from robots.sim import Perturbations, Simulator, constant_command
from wbc import ClassicalController, WBCConfig, default_classical_config
from wbc.classical import StartShiftConfig

MU = 0.4


@pytest.fixture(scope="module")
def g1():
    return load_robot("g1")


def _slide_m(force_xy: tuple[float, float], mu: float = MU) -> float:
    """Horizontal travel [m] in 0.5 s of a 1 kg flat box (four corner contacts) on a plane, MuJoCo's
    pyramidal cone with condim 3 and friction ``mu``, under a constant horizontal force [N] at its CoM."""
    xml = f"""
    <mujoco><option timestep="0.001" cone="pyramidal"/>
      <worldbody>
        <geom type="plane" size="1 1 0.1" friction="{mu} 0.005 0.0001" condim="3"/>
        <body pos="0 0 0.02"><freejoint/>
          <geom type="box" size="0.1 0.05 0.01" mass="1" friction="{mu} 0.005 0.0001" condim="3"/>
        </body>
      </worldbody>
    </mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    for _ in range(200):  # settle
        mujoco.mj_step(m, d)
    p0 = d.qpos[:2].copy()
    d.xfrc_applied[1, :2] = force_xy
    for _ in range(500):
        mujoco.mj_step(m, d)
    return float(np.linalg.norm(d.qpos[:2] - p0))


def test_diamond_pyramid_is_mujocos_pyramidal_cone():
    """Along a diagonal MuJoCo's floor holds a tangential force up to ``mu f_z / sqrt(2)`` per axis
    (``|f_x| + |f_y| <= mu f_z``), which the diamond predicts and the box (``|f_x|, |f_y| <= mu f_z``) does
    not; along an axis both hold ``mu f_z``."""
    fz = 9.81
    box, diamond = friction_pyramid_faces(MU, "box"), friction_pyramid_faces(MU, "diamond")
    for direction in (np.array([1.0, 0.0]), np.array([1.0, 1.0]) / np.sqrt(2.0)):
        limit = MU * fz / np.abs(direction).sum()  # the diamond's edge along this direction [N]
        for scale, slides in ((0.9, False), (1.1, True)):
            f = scale * limit * direction
            inside = bool(np.all(diamond @ np.array([*f, fz]) <= 0.0))
            assert inside == (not slides)
            travel = _slide_m(tuple(f))
            # Sliding: 0.5 (0.1 mu g) t^2 = 4.9 cm in 0.5 s; sticking: the soft contact's creep, ~1 mm.
            assert (travel > 0.02) if slides else (travel < 2e-3), (direction, scale, travel)
    f_diag = 1.1 * MU * fz / np.sqrt(2.0) * np.array([1.0, 1.0]) / np.sqrt(2.0)
    assert np.all(box @ np.array([*f_diag, fz]) <= 0.0)  # the box would ask for it: the floor slides


def test_box_pyramid_faces_are_the_previous_ones():
    """The default (box) pyramid is the one the MPC and WBC always had, so the Go2 and every config that does
    not ask for the diamond keep their QPs bit for bit."""
    mu = 0.37
    np.testing.assert_array_equal(
        friction_pyramid_faces(mu), np.array([[1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu], [0.0, -1.0, -mu]])
    )
    go2 = default_classical_config(load_robot("go2"))
    assert go2.mpc.pyramid == go2.wbc.pyramid == "box"
    assert not go2.start_shift.enabled
    with pytest.raises(ValueError, match="pyramid"):
        friction_pyramid_faces(mu, "cone")
    with pytest.raises(ValueError, match="pyramid"):
        MPCConfig(pyramid="round")
    with pytest.raises(ValueError, match="pyramid"):
        WBCConfig(pyramid="round")


@pytest.mark.parametrize(
    "bad", [{"duration_s": 0.0}, {"release_s": -1.0}, {"duration_s": float("nan")}, {"shift_fraction": 2.0}]
)
def test_start_shift_config_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="start_shift"):
        StartShiftConfig(**bad)


def _walk(robot, config, duration, perturbations=None, state_source=None):
    """A 0.3 m/s walk: the log, the controller, and per control step the scheduled contacts (nfeet,), the
    WBC's and the MPC's forces (nc, 3) [N, world] and the true stance feet's yaw rates [rad/s]."""
    ctrl = ClassicalController(robot, config=config)
    sim = Simulator(robot, ctrl, perturbations, command=constant_command(0.3, 0.0, 0.0), seed=1)
    feet = [mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in robot.config.foot_links]
    rec = {"t": [], "contact": [], "f_wbc": [], "f_mpc": [], "yaw_rate": []}
    compute, record = ctrl.compute, ctrl._wbc_record

    def recorded(state, t):
        cmd = compute(state, t)
        rec["t"].append(t)
        rec["contact"].append(ctrl._contact_eff.copy())
        rec["f_mpc"].append(ctrl._f_mpc * ctrl._contact_eff[ctrl._idx][:, None])
        # cvel: (angular, linear) at the subtree CoM, world axes; the stance feet's spin about z.
        rates = [abs(sim.data.cvel[b][2]) for i, b in enumerate(feet) if ctrl._contact_eff[i]]
        rec["yaw_rate"].append(max(rates, default=0.0))
        return cmd

    def wbc_record(sol):
        record(sol)
        rec["f_wbc"].append(sol.f_world.copy())

    ctrl.compute, ctrl._wbc_record = recorded, wbc_record
    log = sim.run(duration)
    return sim, log, ctrl, {k: np.array(v) for k, v in rec.items()}


def test_g1_start_shift_stands_on_both_feet_and_moves_over_the_first_stance_foot(g1):
    """The G1 default: both feet stay scheduled down for one gait period (0.7 s) with the command held at zero,
    while the base moves toward the left foot (the first stance foot: the right one lifts first); the right
    foot lifts 0.07 s after the stand (the gait's own phase then), the left stays down until its own lift-off."""
    cfg = default_classical_config(g1)
    sh = cfg.start_shift
    assert sh.enabled and sh.duration_s == pytest.approx(0.7)
    sim, log, ctrl, rec = _walk(g1, cfg, 1.3)
    assert not sim.fell
    t, contact = rec["t"], rec["contact"]
    assert contact[t < sh.duration_s - 1e-6].all()
    lift_right = t[~contact[:, 1]][0]
    assert lift_right == pytest.approx(sh.duration_s + 0.07, abs=0.005)
    assert contact[t < lift_right + 0.2, 0].all()  # the left foot carries the first single support
    before = log.t < lift_right
    y0 = log.p_base_world[0, 1]
    p_left = log.p_contact_world[0, np.asarray(g1.contact_foot_index) == 0].mean(axis=0)
    shift = log.p_base_world[before, 1][-1] - y0
    # The reference moved 0.3 of the 0.12 m to the left sole: the base follows most of the 3.6 cm.
    assert 0.5 * sh.shift_fraction * (p_left[1] - y0) < shift < 1.5 * sh.shift_fraction * (p_left[1] - y0)
    assert abs(log.p_base_world[before, 0][-1] - log.p_base_world[0, 0]) < 0.02  # stood: no forward walk yet
    assert ctrl._shift_offset is None  # over (released 0.35 s after the stand)


@pytest.mark.slow
def test_g1_first_step_on_half_friction_does_not_spin_the_stance_foot(g1):
    """Friction x0.5 (the floor's mu 0.4 is the controller's ``contact_mu``), the true state: with the box
    pyramid the first stance foot spins about the normal (the WBC puts the sole corners' forces on the box's
    corners, sqrt(2) mu f_z); with the G1 default's diamond it stays below 2.5 rad/s, and the WBC's and the
    MPC's forces stay inside MuJoCo's cone."""
    cfg = default_classical_config(g1)
    assert cfg.mpc.pyramid == cfg.wbc.pyramid == "diamond"
    pert = Perturbations(friction_scale=0.5)
    box = replace(cfg, mpc=replace(cfg.mpc, pyramid="box"), wbc=replace(cfg.wbc, pyramid="box"))
    spins = {}
    for name, config in (("box", box), ("diamond", cfg)):
        sim, _, _, rec = _walk(g1, config, 1.6, pert)
        spins[name] = rec["yaw_rate"].max()
        if name == "diamond":
            assert not sim.fell
            faces = friction_pyramid_faces(cfg.wbc.mu, "diamond")
            for f in (rec["f_wbc"], rec["f_mpc"]):
                f = f.reshape(-1, 3)
                assert np.all(f @ faces.T <= 1e-6 * (1.0 + f[:, 2:3])), np.max(f @ faces.T)
    assert spins["box"] > 3.0, spins
    assert spins["diamond"] < 2.5, spins  # 1.75 (box: 7.8)
