"""The MuJoCo model a :class:`robots.plant.Plant` steps, and its name maps (sim2sim).

The controllers always keep the project's Pinocchio model (:class:`robots.model.Robot`). The plant they
act on is either the robot's own MuJoCo scene (:meth:`PlantModel.own`, the default) or another MuJoCo
model of the same robot read from an MJCF file (:meth:`PlantModel.from_mjcf`, ``--plant-mjcf``): then
its joints, free joint, base body, contact geoms, floor and actuators are mapped to the robot's by name
(checked; one ``ValueError`` names everything that could not be mapped), and the MJCF's own masses,
inertias, joint damping/friction/armature, contacts and solver options are kept. Only two things are
changed in the MJCF model:

* the physics timestep is the robot's ``dt`` (the controllers' schedule is built on it);
* each mapped actuator becomes a torque motor (gear 1, no dynamics, no bias, gain 1) whose ``ctrlrange``
  is the robot's torque limit (the one the actuator law clips to); an MJCF ``forcerange`` on the actuator
  is kept, so the tighter of the two acts. Position actuators (``<position>``) therefore lose their own
  PD: the controllers' command law (:func:`robots.actuator.apply_actuator_law`) replaces it.

Names are looked up as the robot's names, optionally through a small YAML name map beside the MJCF
(``<mjcf stem>.hwbc.yaml``, data only)::

    prefix: "go2/"            # prepended to every robot name not listed below (default "")
    joints: {FL_hip_joint: FL_hip}           # robot joint -> MJCF joint
    contacts: {FL_foot: FL}                  # robot contact point -> MJCF geom
    floor: floor                             # MJCF floor geom (default: "floor", else the only plane)
    contact_tolerance_m: 0.03                # nearest-geom match tolerance (default 0.03 m)

Actuators are found by their transmission (the one actuator acting on each mapped joint), the base body
as the body of the free joint. The IMU (for ``--state estimated``, :mod:`robots.sensors`) is put where
the robot's own scene has it: a site ``hwbc_imu`` at the origin of the body ``<prefix><imu_link>`` (the
base body when the IMU link is the base link or unnamed), with gyro, accelerometer and orientation
sensors ``hwbc_imu_gyro``, ``hwbc_imu_acc``, ``hwbc_imu_quat`` on it (the MJCF's own sensors are left
alone); when no such body exists, ``imu_prefix`` is ``None`` and an estimated state is refused.

A contact point that is neither in the map nor found as the geom
``<prefix><name>_geom`` / ``<prefix><name>`` is matched to the nearest collision geom at the nominal pose
(geom centre within ``contact_tolerance_m`` of the robot's contact point, computed by Pinocchio).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from robots.model import Robot
from robots.rotations import R_world_base_of, quat_xyzw_to_wxyz

__all__ = ["NAME_MAP_SUFFIX", "PlantModel", "name_map_path"]

#: The name map of ``scene.xml`` is ``scene.hwbc.yaml`` in the same folder.
NAME_MAP_SUFFIX = ".hwbc.yaml"
_DEFAULT_CONTACT_TOL_M = 0.03
_HINGE, _SLIDE, _FREE = (
    int(mujoco.mjtJoint.mjJNT_HINGE),
    int(mujoco.mjtJoint.mjJNT_SLIDE),
    int(mujoco.mjtJoint.mjJNT_FREE),
)
_TRN_JOINT, _PLANE = int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtGeom.mjGEOM_PLANE)
_MAP_KEYS = {"prefix", "joints", "contacts", "floor", "contact_tolerance_m"}
_FROM_MJCF: dict[tuple, tuple[Robot, PlantModel]] = {}  # PlantModel.of's cache


def name_map_path(mjcf: str | Path) -> Path:
    """Where the optional name map of ``mjcf`` lives (``<stem>.hwbc.yaml`` beside it)."""
    p = Path(mjcf)
    return p.with_name(p.stem + NAME_MAP_SUFFIX)


@dataclass(frozen=True)
class PlantModel:
    """A compiled MjModel and the maps from the robot's names to its indices.

    Attributes:
        mj_model: the nominal plant model (a :class:`~robots.plant.Plant` copies it and perturbs the copy).
        qpos_idx, qvel_idx, ctrl_idx: (nj,) MuJoCo qpos / qvel / ctrl index of each robot joint, in the
            robot's (Pinocchio) joint order.
        base_body: body id of the base (the free joint's body; its qpos / qvel are the first 7 / 6).
        contact_geom: (nc,) geom id of each robot contact point (``robot.contact_names`` order).
        contact_site: (nc,) site id at each contact point (logged contact positions).
        floor_geom: geom id of the floor.
        imu_prefix: the IMU's site and sensors are ``<imu_prefix>imu``, ``<imu_prefix>imu_gyro``, ...
            (``""``: the robot's own scene; ``"hwbc_"``: added to an MJCF; ``None``: no IMU could be placed).
        source: the MJCF path, or ``None`` for the robot's own scene.
        notes: what was changed in / assumed about the MJCF model (result files quote them).
    """

    mj_model: mujoco.MjModel
    qpos_idx: np.ndarray
    qvel_idx: np.ndarray
    ctrl_idx: np.ndarray
    base_body: int
    contact_geom: np.ndarray
    contact_site: np.ndarray
    floor_geom: int
    imu_prefix: str | None = ""
    source: str | None = None
    notes: tuple[str, ...] = field(default=())

    # ------------------------------------------------------------------ builders
    @classmethod
    def of(cls, robot: Robot, mjcf: str | Path | None) -> PlantModel:
        """:meth:`own` when ``mjcf`` is None, else :meth:`from_mjcf`, compiled once per process, robot
        and file version (every environment of a training worker steps the same model; a file changed
        since is read again).

        Raises:
            ValueError: see :meth:`from_mjcf`.
        """
        if mjcf is None:
            return cls.own(robot)
        path = Path(mjcf)
        stamp = path.stat().st_mtime_ns if path.is_file() else None
        key = (id(robot), robot.dt, str(path.resolve()), stamp)
        hit = _FROM_MJCF.get(key)
        if hit is None or hit[0] is not robot:  # the robot is kept in the entry so its id is not reused
            _FROM_MJCF[key] = hit = (robot, cls.from_mjcf(robot, path))
        return hit[1]

    @classmethod
    def own(cls, robot: Robot) -> PlantModel:
        """The robot's own MuJoCo scene and its maps (``robot.mj_*``): the nominal plant."""
        return cls(
            mj_model=robot.mj_model,
            qpos_idx=robot.mj_qpos_idx,
            qvel_idx=robot.mj_qvel_idx,
            ctrl_idx=robot.mj_ctrl_idx,
            base_body=int(robot.mj_base_body),
            contact_geom=robot.mj_contact_geom,
            contact_site=robot.mj_contact_site,
            floor_geom=int(robot.mj_floor_geom),
        )

    @classmethod
    def from_mjcf(cls, robot: Robot, path: str | Path) -> PlantModel:
        """Another MuJoCo model of ``robot`` from an MJCF file, mapped by name (see the module docstring).

        Raises:
            ValueError: the file cannot be read or compiled, its name map is malformed, or some joint,
                free joint, actuator, contact geom or the floor cannot be mapped (one message naming all
                of them, with the file).
        """
        path = Path(path)
        where = f"--plant-mjcf {path}"
        if not path.is_file():
            raise ValueError(f"{where}: no such file")
        names = _read_name_map(path)
        try:
            spec = mujoco.MjSpec.from_file(str(path))
            model = spec.compile()
        except Exception as e:  # mujoco raises ValueError, but be sure a parse error stays one line
            raise ValueError(f"{where}: MuJoCo cannot load it ({' '.join(str(e).split())})") from None
        prefix = names["prefix"]
        problems: list[str] = []

        # Joints and the free joint.
        jnames = [names["joints"].get(j, prefix + j) for j in robot.joint_names]
        jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in jnames]
        missing = [
            f"{ours}" + (f" (as {theirs!r})" if theirs != ours else "")
            for ours, theirs, i in zip(robot.joint_names, jnames, jids, strict=True)
            if i < 0
        ]
        if missing:
            problems.append(f"joint{'s' if len(missing) > 1 else ''} {', '.join(missing)} not found")
        for ours, theirs, i in zip(robot.joint_names, jnames, jids, strict=True):
            if i < 0:
                continue
            elif int(model.jnt_type[i]) not in (_HINGE, _SLIDE):
                problems.append(f"joint {ours} ({theirs!r} is not a hinge)")
        free = [i for i in range(model.njnt) if int(model.jnt_type[i]) == _FREE]
        if len(free) != 1 or model.jnt_qposadr[free[0]] != 0:
            problems.append(f"free joint (need exactly one, first in qpos; found {len(free)})")

        # Actuators, by transmission: exactly one per mapped joint, none on other joints.
        act_of_joint: dict[int, list[int]] = {}
        for a in range(model.nu):
            if int(model.actuator_trntype[a]) == _TRN_JOINT:
                act_of_joint.setdefault(int(model.actuator_trnid[a, 0]), []).append(a)
            else:
                problems.append(
                    f"actuator {_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)!r} (not a joint transmission)"
                )
        ctrl: list[int] = []
        for ours, i in zip(robot.joint_names, jids, strict=True):
            acts = act_of_joint.pop(i, []) if i >= 0 else []
            if i >= 0 and len(acts) != 1:
                problems.append(f"actuator of joint {ours} ({len(acts)} found, need 1)")
            ctrl.append(acts[0] if len(acts) == 1 else -1)
        for j, acts in act_of_joint.items():
            jn = _name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            an = [_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in acts]
            problems.append(f"actuators {an} on joint {jn!r}, not a joint of {robot.config.name}")

        # Floor: by name, else the one plane geom.
        floor_name = names["floor"]
        floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor_name or "floor")
        if floor < 0 and floor_name is None:
            planes = [g for g in range(model.ngeom) if int(model.geom_type[g]) == _PLANE]
            floor = planes[0] if len(planes) == 1 else -1
        if floor < 0:
            problems.append(
                f"floor (no geom {floor_name or 'floor'!r}" + ("" if floor_name else ", and not one plane geom") + ")"
            )

        if problems:
            raise ValueError(f"{where}: cannot map to {robot.config.name}: " + "; ".join(problems))

        # Contact geoms: by name, else the nearest collision geom at the nominal pose.
        qpos_idx = np.array([model.jnt_qposadr[i] for i in jids])
        qvel_idx = np.array([model.jnt_dofadr[i] for i in jids])
        data = mujoco.MjData(model)
        data.qpos[:] = _pin_to_qpos(model, qpos_idx, robot.q_nominal)
        mujoco.mj_kinematics(model, data)
        p_contacts = robot.contact_positions(robot.q_nominal)
        tol = names["contact_tolerance_m"]
        collision = [
            g
            for g in range(model.ngeom)
            if g != floor and model.geom_bodyid[g] != 0 and (model.geom_contype[g] or model.geom_conaffinity[g])
        ]
        geoms: list[int] = []
        for k, c in enumerate(robot.contact_names):
            wanted = names["contacts"].get(c)
            candidates = [wanted] if wanted else [f"{prefix}{c}_geom", f"{prefix}{c}"]
            g = next(
                (i for i in (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in candidates) if i >= 0), -1
            )
            if g < 0 and wanted:
                problems.append(f"contact {c} (no geom {wanted!r})")
            elif g < 0:
                d = [float(np.linalg.norm(data.geom_xpos[i] - p_contacts[k])) for i in collision]
                best = int(np.argmin(d)) if d else -1
                if best < 0 or d[best] > tol:
                    near = f"nearest collision geom {d[best] * 1e3:.0f} mm away" if d else "no collision geom"
                    problems.append(f"contact {c} (no geom {candidates[0]!r}, and {near} > {tol * 1e3:.0f} mm)")
                else:
                    g = collision[best]
            geoms.append(g)
        dup = sorted({robot.contact_names[k] for k, g in enumerate(geoms) if g >= 0 and geoms.count(g) > 1})
        if dup:
            problems.append(f"contacts {dup} map to the same geom")
        if problems:
            raise ValueError(f"{where}: cannot map to {robot.config.name}: " + "; ".join(problems))

        # The changes: timestep, torque motors, a site at each contact geom (logged contact positions).
        spec.option.timestep = robot.dt
        tau_max = robot.limits.tau_max
        for j, a in enumerate(ctrl):
            act = spec.actuators[a]
            act.set_to_motor()
            act.gear = [1.0, 0, 0, 0, 0, 0]
            act.ctrllimited = True
            act.ctrlrange = [-tau_max[j], tau_max[j]]
        for k, g in enumerate(geoms):
            body = spec.body(_name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])))
            if body is None:
                raise ValueError(f"{where}: the body of contact geom {robot.contact_names[k]} has no name")
            body.add_site(name=f"hwbc_contact_{k}", pos=model.geom_pos[g], size=[0.005, 0, 0])
        # The IMU at its link's origin, as in the robot's own scene (robots.model), on the same-named body.
        cfg = robot.config
        base_name = _name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.jnt_bodyid[free[0]]))
        imu_link = cfg.imu_link or cfg.base_link
        imu_body = spec.body(prefix + imu_link) or (spec.body(base_name) if imu_link == cfg.base_link else None)
        imu_prefix = None
        if imu_body is not None:
            imu_prefix = "hwbc_"
            imu_body.add_site(name="hwbc_imu", size=[0.01, 0, 0])
            for stype, sname in (
                (mujoco.mjtSensor.mjSENS_GYRO, "hwbc_imu_gyro"),
                (mujoco.mjtSensor.mjSENS_ACCELEROMETER, "hwbc_imu_acc"),
                (mujoco.mjtSensor.mjSENS_FRAMEQUAT, "hwbc_imu_quat"),
            ):
                spec.add_sensor(name=sname, type=stype, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="hwbc_imu")
        try:
            model = spec.compile()
        except Exception as e:
            raise ValueError(
                f"{where}: MuJoCo cannot compile it with torque motors ({' '.join(str(e).split())})"
            ) from None
        model.opt.timestep = robot.dt
        sites = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"hwbc_contact_{k}") for k in range(len(geoms))]
        )
        forcelimited = [robot.joint_names[j] for j, a in enumerate(ctrl) if model.actuator_forcelimited[a]]
        notes = (
            f"timestep set to dt {robot.dt:g} s; the MJCF's solver options, masses, joint and contact parameters kept",
            "actuators replaced by torque motors (gear 1), ctrlrange = the robot's torque limits"
            + (f"; the MJCF's forcerange kept on {forcelimited}" if forcelimited else ""),
            f"IMU site and sensors added at the origin of body {imu_body.name!r}"
            if imu_body is not None
            else f"no body {prefix + imu_link!r} for the IMU: no estimated state on this plant",
        )
        return cls(
            mj_model=model,
            qpos_idx=qpos_idx,
            qvel_idx=qvel_idx,
            ctrl_idx=np.array(ctrl),
            base_body=int(model.jnt_bodyid[free[0]]),
            contact_geom=np.array(geoms),
            contact_site=sites,
            floor_geom=int(floor),
            imu_prefix=imu_prefix,
            source=str(path),
            notes=notes,
        )

    # ------------------------------------------------------------------ conversions
    def pin_to_mj(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q, v) -> this model's (qpos (nq,), qvel (nv,)); v defaults to zero. MuJoCo
        coordinates the robot does not have keep ``qpos0`` and zero velocity."""
        qpos = _pin_to_qpos(self.mj_model, self.qpos_idx, q)
        qvel = np.zeros(self.mj_model.nv)
        if v is not None:
            qvel[:3] = R_world_base_of(q) @ v[:3]
            qvel[3:6] = v[3:6]
            qvel[self.qvel_idx] = v[6:]
        return qpos, qvel

    def summary(self) -> dict:
        """Plain-JSON description for result files."""
        m = self.mj_model
        return {"mjcf": self.source, "mass_kg": round(float(m.body_mass.sum()), 4), "notes": list(self.notes)}

    def copy_model(self) -> mujoco.MjModel:
        """A copy of :attr:`mj_model` (what a plant perturbs)."""
        return copy.copy(self.mj_model)


def _pin_to_qpos(model: mujoco.MjModel, qpos_idx: np.ndarray, q: np.ndarray) -> np.ndarray:
    qpos = model.qpos0.copy()
    qpos[:3] = q[:3]
    qpos[3:7] = quat_xyzw_to_wxyz(q[3:7])
    qpos[qpos_idx] = q[7:]
    return qpos


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i}"


def _read_name_map(mjcf: Path) -> dict:
    """The name map beside ``mjcf`` (defaults when there is none), type-checked; YAML is data only."""
    out = {"prefix": "", "joints": {}, "contacts": {}, "floor": None, "contact_tolerance_m": _DEFAULT_CONTACT_TOL_M}
    path = name_map_path(mjcf)
    if not path.is_file():
        return out
    import yaml

    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise ValueError(f"name map {path}: cannot read it ({' '.join(str(e).split())})") from None
    if not isinstance(data, dict):
        raise ValueError(f"name map {path}: expected a mapping, got {type(data).__name__}")
    unknown = set(data) - _MAP_KEYS
    if unknown:
        raise ValueError(f"name map {path}: unknown keys {sorted(unknown)} (known: {sorted(_MAP_KEYS)})")
    for key in ("joints", "contacts"):
        table = data.get(key, {}) or {}
        if not isinstance(table, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in table.items()):
            raise ValueError(f"name map {path}: {key} must map names to names")
        out[key] = dict(table)
    for key in ("prefix", "floor"):
        if key in data and not isinstance(data[key], str):
            raise ValueError(f"name map {path}: {key} must be a string")
        out[key] = data.get(key, out[key])
    tol = data.get("contact_tolerance_m", out["contact_tolerance_m"])
    if isinstance(tol, bool) or not isinstance(tol, int | float) or not 0.0 < tol <= 0.2:
        raise ValueError(f"name map {path}: contact_tolerance_m must be a number in (0, 0.2] m")
    out["contact_tolerance_m"] = float(tol)
    return out
