"""A robot as one Pinocchio model and one MuJoCo scene built from the same URDF.

Conventions (written once here, tested by a round trip):

* Pinocchio configuration ``q = [p_base_world (3), quat_base_to_world xyzw (4), q_joints (nj)]`` and
  velocity ``v = [v_base_body (3), w_base_body (3), qd_joints (nj)]`` (free-flyer, LOCAL frame).
* MuJoCo ``qpos = [p_base_world (3), quat wxyz (4), joints in MuJoCo order]`` and
  ``qvel = [v_base_world (3), w_base_body (3), joint velocities]``.
* "Joint order" everywhere in this project is Pinocchio's order (``Robot.joint_names``); the maps to
  MuJoCo's ``qpos``/``qvel``/``ctrl`` indices are built from joint names.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np
import pinocchio as pin

from robots.config import RobotConfig, erd_share_dir, get_config
from robots.rotations import R_world_base_of, quat_wxyz_to_xyzw, quat_xyzw_to_wxyz
from robots.visual_meshes import add_visual_geoms

__all__ = ["Robot", "contact_forces_fext", "load_robot", "quat_wxyz_to_xyzw", "quat_xyzw_to_wxyz"]

# Collision bits: feet (1) touch the floor and each other; other robot geoms (2) touch only the
# floor, so the overlapping URDF meshes of the Go2 base and thighs never collide with each other.
_FOOT_BITS = 1
_BODY_BITS = 2
_FLOOR_NAME = "floor"


@dataclass(frozen=True)
class JointLimits:
    """Joint limits in joint order, (nj,) each: position [rad], velocity [rad/s], torque [N m]."""

    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    tau_max: np.ndarray


class Robot:
    """Pinocchio model + MuJoCo scene of one robot, and the maps between them.

    Attributes:
        config: the :class:`RobotConfig` it was built from.
        model: Pinocchio model with a free-flyer root and one OP_FRAME per contact point.
        joint_names: actuated joint names in Pinocchio order, (nj,).
        contact_frame_ids: Pinocchio frame ids of ``config.contact_points``.
        mj_model: compiled MuJoCo scene (free joint, floor, foot geoms, IMU sensors, motors).
        limits: :class:`JointLimits` from the URDF.
        q_nominal: (nq,) Pinocchio standing configuration, contacts on the floor.
        kp_default, kd_default: (nj,) default joint PD gains.
    """

    def __init__(self, config: RobotConfig, dt: float = 0.002) -> None:
        if not dt > 0.0:
            raise ValueError(f"physics timestep dt must be positive, got {dt}")
        self.config = config
        self.dt = float(dt)
        urdf_text = _scale_link_inertials(config.urdf_path.read_text(), config.link_mass_scale)
        self.model = self._build_pinocchio(urdf_text)
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(self.model.names[2:])
        self.nj = len(self.joint_names)
        self.nq, self.nv = self.model.nq, self.model.nv
        self.contact_names = tuple(c.name for c in config.contact_points)
        self.contact_frame_ids = tuple(self.model.getFrameId(n) for n in self.contact_names)
        self.contact_foot_index = np.array([config.feet.index(c.foot) for c in config.contact_points])
        self.foot_frame_ids = tuple(self.model.getFrameId(n) for n in config.foot_links)
        self.hip_frame_ids = tuple(self.model.getFrameId(n) for n in config.hip_links)
        self.limits = self._limits()
        self.kp_default = np.array([config.gain_for(config.kp, j) for j in self.joint_names])
        self.kd_default = np.array([config.gain_for(config.kd, j) for j in self.joint_names])
        self.mj_spec = self._build_scene(urdf_text)
        self.mj_model = self.mj_spec.compile()
        self.mj_model.opt.timestep = self.dt
        self._build_maps()
        self.q_nominal = self._nominal_configuration()

    # ------------------------------------------------------------------ Pinocchio
    def _build_pinocchio(self, urdf_text: str) -> pin.Model:
        model = pin.buildModelFromXML(urdf_text, pin.JointModelFreeFlyer())
        for c in self.config.contact_points:
            parent = model.frames[model.getFrameId(c.parent_link)]
            placement = parent.placement * pin.SE3(np.eye(3), np.array(c.p_point_link))
            model.addFrame(pin.Frame(c.name, parent.parentJoint, placement, pin.FrameType.OP_FRAME))
        names = list(model.names)
        for j in range(2, model.njoints):
            idx_v = model.joints[j].idx_v
            model.armature[idx_v] = self.config.gain_for(self.config.armature, names[j], default=0.0)
        return model

    def _limits(self) -> JointLimits:
        m = self.model
        return JointLimits(
            q_min=np.array(m.lowerPositionLimit[7:]),
            q_max=np.array(m.upperPositionLimit[7:]),
            qd_max=np.array(m.velocityLimit[6:]),
            tau_max=np.array(m.effortLimit[6:]),
        )

    @cached_property
    def mass(self) -> float:
        """Total mass [kg]."""
        return float(pin.computeTotalMass(self.model))

    # ------------------------------------------------------------------ MuJoCo
    def _build_scene(self, urdf_text: str) -> mujoco.MjSpec:
        cfg = self.config
        share = str(erd_share_dir())
        text = urdf_text.replace("package://example-robot-data/", share + "/")
        # MuJoCo reads no COLLADA: .dae visuals are removed here and added back after the collision
        # geoms as converted visual-only meshes (robots.visual_meshes; the collision meshes if that fails).
        has_dae = ".dae" in text
        urdf_with_visuals = text
        if has_dae:
            text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
        root = ET.fromstring(text)
        mj = ET.SubElement(root, "mujoco")
        ET.SubElement(mj, "compiler", discardvisual="false", fusestatic="false", strippath="false")
        spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))

        spec.option.timestep = self.dt
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 720

        base = spec.body(cfg.base_link)
        base.add_freejoint(name="root")
        foot_links = set(cfg.foot_links)
        for geom in spec.geoms:
            body_name = geom.parent.name
            is_collision = geom.contype != 0 or geom.conaffinity != 0
            if not is_collision:
                geom.group = 2
                continue
            if body_name in foot_links:
                geom.contype, geom.conaffinity = 0, 0
                geom.group = 3 if not has_dae else 2
            else:
                geom.contype, geom.conaffinity = 0, _BODY_BITS
                geom.group = 2 if has_dae else 3
            if has_dae:
                geom.rgba = [0.75, 0.75, 0.78, 1.0]
        if has_dae:
            shown = [g for g in spec.geoms if g.group == 2]
            if add_visual_geoms(spec, urdf_with_visuals):
                for g in shown:  # collision meshes hidden (group 3) behind the visuals, as for the G1
                    g.group = 3
        for c in cfg.contact_points:
            body = spec.body(c.parent_link)
            p = np.array(c.p_point_link, dtype=float)
            if cfg.foot_geom == "corner_spheres":
                p = p + np.array([0.0, 0.0, cfg.foot_radius])
            body.add_geom(
                name=f"{c.name}_geom",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[cfg.foot_radius, 0, 0],
                pos=p,
                contype=_FOOT_BITS,
                conaffinity=_FOOT_BITS,
                condim=3,
                friction=[cfg.friction, 0.005, 0.0001],
                rgba=[0.1, 0.1, 0.1, 1.0],
                group=0,
            )
            body.add_site(name=c.name, pos=np.array(c.p_point_link, dtype=float), size=[0.005, 0, 0])

        imu_body = spec.body(cfg.imu_link) if cfg.imu_link else base
        imu_body.add_site(name="imu", size=[0.01, 0, 0])
        for stype, name in (
            (mujoco.mjtSensor.mjSENS_GYRO, "imu_gyro"),
            (mujoco.mjtSensor.mjSENS_ACCELEROMETER, "imu_acc"),
            (mujoco.mjtSensor.mjSENS_FRAMEQUAT, "imu_quat"),
            (mujoco.mjtSensor.mjSENS_VELOCIMETER, "imu_vel"),
        ):
            spec.add_sensor(name=name, type=stype, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")

        spec.add_texture(
            name="grid",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.2, 0.3, 0.4],
            rgb2=[0.1, 0.2, 0.3],
            width=300,
            height=300,
            mark=mujoco.mjtMark.mjMARK_EDGE,
            markrgb=[0.8, 0.8, 0.8],
        )
        spec.add_material(name="grid", texrepeat=[1, 1], reflectance=0.1).textures[
            mujoco.mjtTextureRole.mjTEXROLE_RGB
        ] = "grid"
        spec.worldbody.add_geom(
            name=_FLOOR_NAME,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0, 0, 0.05],
            material="grid",
            contype=_FOOT_BITS | _BODY_BITS,
            conaffinity=_FOOT_BITS,
            condim=3,
            friction=[cfg.friction, 0.005, 0.0001],
        )
        spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)

        for j in spec.joints:
            if j.type == mujoco.mjtJoint.mjJNT_FREE:
                continue
            j.armature = cfg.gain_for(cfg.armature, j.name, default=0.0)
            j.damping = [cfg.joint_damping, 0.0, 0.0]
        tau_max = dict(zip(self.joint_names, self.limits.tau_max, strict=True))
        for name in self.joint_names:
            spec.add_actuator(
                name=name,
                target=name,
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
                ctrllimited=True,
                ctrlrange=[-tau_max[name], tau_max[name]],
            )
        return spec

    def _build_maps(self) -> None:
        m = self.mj_model
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.joint_names]
        missing = [n for n, i in zip(self.joint_names, jids, strict=True) if i < 0]
        if missing:
            raise RuntimeError(f"joints missing in the MuJoCo scene: {missing}")
        #: MuJoCo qpos / qvel address of each joint, in Pinocchio joint order.
        self.mj_qpos_idx = np.array([m.jnt_qposadr[i] for i in jids])
        self.mj_qvel_idx = np.array([m.jnt_dofadr[i] for i in jids])
        self.mj_ctrl_idx = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in self.joint_names])
        self.mj_base_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.config.base_link)
        self.mj_contact_site = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in self.contact_names])
        self.mj_contact_geom = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_geom") for n in self.contact_names]
        )
        self.mj_floor_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, _FLOOR_NAME)
        self.mj_foot_geoms = self.mj_contact_geom

    # ------------------------------------------------------------------ conversions
    def mj_to_pin(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo (qpos, qvel) -> Pinocchio (q (nq,), v (nv,))."""
        q = np.empty(self.nq)
        v = np.empty(self.nv)
        q[:3] = qpos[:3]
        q[3:7] = quat_wxyz_to_xyzw(qpos[3:7])
        q[7:] = qpos[self.mj_qpos_idx]
        R = R_world_base_of(q)
        v[:3] = R.T @ qvel[:3]
        v[3:6] = qvel[3:6]
        v[6:] = qvel[self.mj_qvel_idx]
        return q, v

    def pin_to_mj(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q, v) -> MuJoCo (qpos (nq,), qvel (nv,)); v defaults to zero."""
        qpos = np.zeros(self.mj_model.nq)
        qvel = np.zeros(self.mj_model.nv)
        qpos[:3] = q[:3]
        qpos[3:7] = quat_xyzw_to_wxyz(q[3:7])
        qpos[self.mj_qpos_idx] = q[7:]
        if v is not None:
            R = R_world_base_of(q)
            qvel[:3] = R @ v[:3]
            qvel[3:6] = v[3:6]
            qvel[self.mj_qvel_idx] = v[6:]
        return qpos, qvel

    def velocity_map_mj_to_pin(self, q: np.ndarray) -> np.ndarray:
        """(nv, nv) matrix T with ``v_pin = T @ qvel_mj`` (joint columns permuted by name)."""
        T = np.zeros((self.nv, self.mj_model.nv))
        R = R_world_base_of(q)
        T[:3, :3] = R.T
        T[3:6, 3:6] = np.eye(3)
        T[6 + np.arange(self.nj), self.mj_qvel_idx] = 1.0
        return T

    # ------------------------------------------------------------------ poses
    def joint_vector(self, values: dict[str, float]) -> np.ndarray:
        """(nj,) vector in joint order from a name -> value dict (missing names: 0)."""
        unknown = set(values) - set(self.joint_names)
        if unknown:
            raise ValueError(f"{self.config.name}: unknown joints {sorted(unknown)}")
        return np.array([values.get(n, 0.0) for n in self.joint_names])

    def contact_positions(self, q: np.ndarray) -> np.ndarray:
        """(nc, 3) contact-point positions in the world frame for configuration q."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array([self.data.oMf[f].translation for f in self.contact_frame_ids])

    def _nominal_configuration(self) -> np.ndarray:
        q = pin.neutral(self.model)
        q[7:] = self.joint_vector(self.config.nominal_joint_pos)
        q[7:] = np.clip(q[7:], self.limits.q_min, self.limits.q_max)
        q[2] = 0.0
        p = self.contact_positions(q)
        # Lowest point of the contact geometry on the floor: the sphere bottom for ball feet, the
        # corner itself for sole corners.
        offset = self.config.foot_radius if self.config.foot_geom == "sphere" else 0.0
        q[2] = offset - p[:, 2].min()
        return q

    @property
    def q_joints_nominal(self) -> np.ndarray:
        return self.q_nominal[7:].copy()

    def make_mj_data(self, q: np.ndarray | None = None) -> mujoco.MjData:
        """New MjData at configuration q (default: nominal), zero velocity, forward computed."""
        d = mujoco.MjData(self.mj_model)
        qpos, qvel = self.pin_to_mj(self.q_nominal if q is None else q)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(self.mj_model, d)
        return d

    def summary(self) -> dict:
        """Name, DoF, mass and contact frames, for listings."""
        return {
            "name": self.config.name,
            "description": self.config.description,
            "dof": self.nj,
            "mass_kg": round(self.mass, 3),
            "feet": list(self.config.feet),
            "contact_frames": list(self.contact_names),
            "nominal_base_height_m": round(float(self.q_nominal[2]), 4),
        }


def _scale_link_inertials(urdf_text: str, table: tuple[tuple[str, float], ...]) -> str:
    """The URDF with each link's mass and inertia tensor scaled by the first ``table`` regex that matches
    its name (CoM unchanged: a uniformly denser link). Both models are built from the result."""
    if not table:
        return urdf_text
    root = ET.fromstring(urdf_text)
    matched = set()
    for link in root.iter("link"):
        name = link.get("name", "")
        scale = next((float(k) for pattern, k in table if re.fullmatch(pattern, name)), None)
        inertial = link.find("inertial")
        if scale is None or inertial is None:
            continue
        matched.add(name)
        mass = inertial.find("mass")
        mass.set("value", repr(float(mass.get("value")) * scale))
        inertia = inertial.find("inertia")
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            if inertia is not None and inertia.get(key) is not None:
                inertia.set(key, repr(float(inertia.get(key)) * scale))
    if not matched:
        raise ValueError(f"link_mass_scale {table} matches no link with an inertial")
    return ET.tostring(root, encoding="unicode")


_CACHE: dict[tuple[str, float], Robot] = {}


def contact_forces_fext(robot: Robot, data: pin.Data, f_world: np.ndarray) -> list[pin.Force]:
    """Point forces at the robot's contact frames as Pinocchio external forces, one per joint.

    f_world: (n_contacts, 3) [N], world frame, in the order of ``robot.contact_frame_ids``. ``data`` must
    hold the frame placements of the configuration (``pin.framesForwardKinematics``). Each force is
    expressed in its parent joint's LOCAL frame, with the moment of its lever arm, as ``pin.aba`` and
    ``pin.rnea`` take ``fext``."""
    model = robot.model
    fext = [pin.Force.Zero() for _ in range(model.njoints)]
    for i, fid in enumerate(robot.contact_frame_ids):
        frame = model.frames[fid]
        oMi = data.oMi[frame.parentJoint]
        f_local = oMi.rotation.T @ f_world[i]
        p_local = oMi.actInv(data.oMf[fid].translation)
        fext[frame.parentJoint] += pin.Force(f_local, np.cross(p_local, f_local))
    return fext


def load_robot(name: str, dt: float = 0.002) -> Robot:
    """Build (once per name and dt) the :class:`Robot` registered under ``name``.

    Raises:
        ValueError: unknown robot name (the message lists the available robots) or dt <= 0.
    """
    config = get_config(name)
    if not dt > 0.0:
        raise ValueError(f"physics timestep dt must be positive, got {dt}")
    key = (config.name, float(dt))
    # A name re-registered with another config (robots.profiles.register_profile) is rebuilt.
    if key not in _CACHE or _CACHE[key].config != config:
        _CACHE[key] = Robot(config, dt)
    return _CACHE[key]
