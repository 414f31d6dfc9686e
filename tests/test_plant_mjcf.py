"""Another MJCF model of the robot as the plant (``--plant-mjcf``, :meth:`PlantModel.from_mjcf`).

The "other model" is a variant of our own Go2 scene written to an MJCF file: every body, joint, geom,
site and actuator renamed, masses changed by +-10 %, joint damping added, other solver options, the
floor renamed, and the motors turned into position actuators (which the mapping turns back into torque
motors). The controller keeps the project's Pinocchio model.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hwbc.cli import main
from robots import load_robot
from robots.plant import Plant
from robots.plant_model import PlantModel, name_map_path
from robots.sim import Simulator, constant_command
from wbc import ClassicalController

PREFIX = "v_"
DAMPING = 0.3  # [N m s/rad], added on every hinge joint of the variant


def write_variant(
    tmp_path: Path,
    robot_name: str = "go2",
    *,
    drop_joint: str | None = None,
    drop_contact: str | None = None,
    anonymous_feet: bool = False,
) -> Path:
    """Our scene of ``robot_name`` renamed and modified (module docstring), as ``variant.xml`` plus its
    name map; ``drop_joint`` renames a joint out of reach of the map, ``drop_contact`` deletes a foot geom,
    ``anonymous_feet`` renames the foot geoms so that they are found by position."""
    robot = load_robot(robot_name)
    spec = robot.mj_spec.copy()
    for k, b in enumerate(spec.bodies):
        if b.name != "world":
            b.name = PREFIX + b.name
            b.mass *= 1.1 if k % 2 else 0.9
    renamed = {}
    for j in spec.joints:
        renamed[j.name] = j.name = ("other_" if j.name == drop_joint else PREFIX) + j.name
        if j.type != mujoco.mjtJoint.mjJNT_FREE:
            j.damping = [DAMPING, 0.0, 0.0]
    for g in spec.geoms:
        if g.name == "floor":
            g.name = "ground"  # found as the only plane
        elif g.name:
            g.name = PREFIX + g.name
    for k, c in enumerate(robot.contact_names):
        g = spec.geom(PREFIX + f"{c}_geom")
        if c == drop_contact:
            spec.delete(g)
        elif anonymous_feet:
            g.name = f"sole_{k}"
    for s in spec.sites:
        s.name = PREFIX + s.name
    for s in spec.sensors:
        s.objname = PREFIX + s.objname
    for a in spec.actuators:
        a.name = "act_" + a.name
        a.target = renamed[a.target]
        a.set_to_position(kp=30.0, kv=1.0)
    spec.option.iterations = 40
    spec.option.tolerance = 1e-9
    spec.option.impratio = 1.5
    path = tmp_path / "variant.xml"
    path.write_text(spec.to_xml())
    name_map_path(path).write_text(f'prefix: "{PREFIX}"\n')
    return path


@pytest.fixture(scope="module")
def variant(tmp_path_factory) -> Path:
    return write_variant(tmp_path_factory.mktemp("variant"))


def test_mapping_finds_everything_and_keeps_the_variants_physics(variant: Path) -> None:
    robot = load_robot("go2")
    pm = PlantModel.from_mjcf(robot, variant)
    m = pm.mj_model
    # Every joint, actuator and foot maps to the renamed element of the same robot part.
    for j, name in enumerate(robot.joint_names):
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.dof_jntid[pm.qvel_idx[j]])) == PREFIX + name
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, int(pm.ctrl_idx[j])) == "act_" + name
        assert m.actuator_trnid[pm.ctrl_idx[j], 0] == m.dof_jntid[pm.qvel_idx[j]]
    for k, c in enumerate(robot.contact_names):
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(pm.contact_geom[k])) == f"{PREFIX}{c}_geom"
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, pm.floor_geom) == "ground"
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, pm.base_body) == PREFIX + robot.config.base_link
    # The position actuators became torque motors: force = ctrl, within the robot's torque limits.
    assert np.all(m.actuator_biastype == int(mujoco.mjtBias.mjBIAS_NONE))
    np.testing.assert_array_equal(m.actuator_gainprm[pm.ctrl_idx, 0], 1.0)
    np.testing.assert_array_equal(m.actuator_gear[pm.ctrl_idx, 0], 1.0)
    np.testing.assert_array_equal(m.actuator_ctrlrange[pm.ctrl_idx, 1], robot.limits.tau_max)

    # The plant keeps the variant's masses, damping and solver options (not the robot's).
    plant = Plant(robot, plant_model=pm)
    own = robot.mj_model
    massive = own.body_mass > 0
    ratio = plant.model.body_mass[massive] / own.body_mass[massive]
    np.testing.assert_allclose(np.sort(np.unique(np.round(ratio, 12))), [0.9, 1.1])
    np.testing.assert_array_equal(plant.model.dof_damping[pm.qvel_idx], DAMPING)
    assert plant.model.opt.iterations == 40 and plant.model.opt.tolerance == 1e-9 and plant.model.opt.impratio == 1.5
    assert plant.model.opt.timestep == robot.dt
    # The nominal pose in the variant puts the feet where Pinocchio puts the robot's contact points.
    np.testing.assert_allclose(
        plant.data.site_xpos[pm.contact_site], robot.contact_positions(robot.q_nominal), atol=1e-9
    )
    # A torque command reaches the mapped joint as that torque (gear 1, no position-actuator bias).
    plant.data.ctrl[:] = 0.0
    plant.data.ctrl[pm.ctrl_idx[2]] = 5.0
    mujoco.mj_forward(plant.model, plant.data)
    np.testing.assert_allclose(plant.data.qfrc_actuator[pm.qvel_idx], np.eye(robot.nj)[2] * 5.0, atol=1e-12)


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_feet_found_by_position(tmp_path: Path, robot_name: str) -> None:
    """Unnamed feet (Menagerie's G1 soles) are the nearest collision geoms to the contact points: Go2's
    ball centres, G1's corner spheres one radius above the sole corners."""
    robot = load_robot(robot_name)
    pm = PlantModel.from_mjcf(robot, write_variant(tmp_path, robot_name, anonymous_feet=True))
    names = [mujoco.mj_id2name(pm.mj_model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in pm.contact_geom]
    assert names == [f"sole_{k}" for k in range(len(robot.contact_names))]
    assert len(pm.qpos_idx) == robot.nj == len(set(pm.ctrl_idx.tolist()))


def test_classical_trots_on_the_variant(variant: Path) -> None:
    robot = load_robot("go2")
    pm = PlantModel.from_mjcf(robot, variant)
    sim = Simulator(robot, ClassicalController(robot), command=constant_command(0.3), plant_model=pm)
    log = sim.run(1.5)
    assert not sim.fell and sim.invalid_commands == 0 and sim.nonfinite_states == 0
    assert log.n == round(1.5 / robot.dt)
    # It walked (forward, on its feet), and the contact flags came from the variant's foot geoms.
    assert log.p_base_world[-1, 0] - log.p_base_world[0, 0] > 0.15
    assert log.p_base_world[:, 2].min() > 0.8 * robot.q_nominal[2]
    frac = log.point_contact[log.n // 2 :].mean(axis=0)
    assert np.all((frac > 0.2) & (frac < 0.9)), frac  # each foot both in stance and in swing
    state = sim.observe()
    assert np.all(np.isfinite(state.f_contact_world))


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"drop_joint": "FR_thigh_joint"}, "joint FR_thigh_joint (as 'v_FR_thigh_joint') not found"),
        ({"drop_contact": "RL_contact"}, "contact RL_contact"),
    ],
)
def test_unmappable_variant_is_one_clear_error(tmp_path: Path, capsys, kwargs: dict, named: str) -> None:
    path = write_variant(tmp_path, **kwargs)
    with pytest.raises(ValueError, match=re.escape(named)):
        PlantModel.from_mjcf(load_robot("go2"), path)
    out = tmp_path / "out.json"
    argv = ["run", "go2", "--controller", "stand", "--duration", "0.1", "--plant-mjcf", str(path), "--json", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0] and "Traceback" not in err[0]
    assert not out.exists()


def test_cli_run_on_the_variant(variant: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    argv = [
        "run",
        "go2",
        "--controller",
        "stand",
        "--duration",
        "0.5",
        "--plant-mjcf",
        str(variant),
        "--json",
        str(out),
    ]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert not result["fell"] and result["plant"]["mjcf"] == str(variant)


def test_cli_compare_on_the_variant(variant: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    argv = ["compare", "go2", "--controllers", "stand", "--scenarios", "nominal", "--seeds", "1", "--duration", "0.5"]
    argv += ["--workers", "1", "--no-progress", "--plant-mjcf", str(variant), "--out", str(out)]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["plant_mjcf"] == str(variant)
    (episode,) = results["episodes"]
    assert not episode["fell"] and episode["plant"]["mjcf"] == str(variant)


def test_rl_env_steps_on_the_variant(variant: Path, tmp_path: Path, capsys) -> None:
    """``EnvCfg.plant_mjcf`` (``hwbc train --plant-mjcf``): the training environment's plant is the
    variant (its damping, its renamed sites), the controller and the observations keep the robot's names."""
    from dataclasses import replace

    from rl_residual import EnvCfg, ResidualEnvCore, stand_factory

    go2 = load_robot("go2")
    cfg = replace(EnvCfg.for_robot("go2"), episode_length_s=1.0)
    runs = {}
    for name, mjcf in (("own", None), ("variant", str(variant))):
        core = ResidualEnvCore(go2, "hybrid", replace(cfg, plant_mjcf=mjcf), stand_factory, np.random.default_rng(0))
        core.reset()
        results = [core.step(np.zeros(go2.nj)) for _ in range(10)]
        assert all(np.isfinite(r.obs_critic).all() and not r.terminated for r in results)
        runs[name] = (core, core.observe())
    core, state = runs["variant"]
    pm = core.plant.plant_model
    assert pm.source is not None and Path(pm.source) == variant
    dof = pm.qvel_idx
    np.testing.assert_allclose(core.model.dof_damping[dof], DAMPING)  # the variant's, kept under randomisation
    # The slip reward reads the plant's sites (on the variant's renamed bodies), not our scene's ids.
    assert core._slip_sites == [int(s) for s in pm.contact_site]
    body = core.model.site_bodyid[core._slip_sites[0]]
    assert mujoco.mj_id2name(core.model, mujoco.mjtObj.mjOBJ_BODY, body).startswith(PREFIX)
    assert np.all(state.foot_contact) and abs(state.p_base_world[2] - go2.q_nominal[2]) < 0.05  # it stands
    assert not np.allclose(state.q_joints, runs["own"][1].q_joints)  # on another plant
    # `hwbc train` checks the model before training: an unmappable one is one line and exit 2.
    bad = write_variant(tmp_path, drop_joint="FL_calf_joint")
    capsys.readouterr()
    assert main(["train", "go2", "--plant-mjcf", str(bad), "--iterations", "1", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "FL_calf_joint" in err[0]
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())
