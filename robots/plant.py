"""The actuated plant: one robot's MuJoCo physics under one set of perturbations.

Every loop that steps a robot (the harness :class:`robots.sim.Simulator`, the residual-RL environment
``rl_residual.core.ResidualEnvCore``) is "call the controller on schedule, then step the plant". The
:class:`Plant` owns what happens between a controller's :class:`~robots.actuator.JointCommand` and the
physics, at physics rate:

1. the command waits in a latency buffer (``Perturbations.latency_s``, rounded to physics steps);
2. its gains are scaled (``kp_scale``, ``kd_scale``: an actuator-gain error);
3. the shared actuator law :func:`robots.actuator.apply_actuator_law` gives the torques, scaled by
   ``motor_strength`` and clipped to the effort limits;
4. pushes act on the base as forces in the heading frame;
5. ``mj_step``; then :meth:`Plant.diverged` and :meth:`Plant.fallen` say whether the run is over.

Payload, friction and the plant-model errors (joint damping and friction loss, rotor armature, link
masses, base CoM, contact softness: what makes the real robot differ from the controller's model) are
written into the plant's own copy of its MjModel (the robot's model stays nominal);
:meth:`Plant.reset` restores the nominal values before applying new perturbations, so one plant serves
many randomised episodes without rebuilding or accumulating. That MjModel is the robot's own scene, or
another MuJoCo model of the robot with its own name maps (:class:`robots.plant_model.PlantModel`, sim2sim).

This module also holds what the true state of a plant looks like (:class:`RobotState`,
:func:`observe_state`); :mod:`robots.sim` re-exports all of it.
"""

from __future__ import annotations

import copy
import math
import re
import zlib
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

import mujoco
import numpy as np

from robots.actuator import JointCommand
from robots.dataclass_io import to_dict
from robots.model import Robot, quat_wxyz_to_xyzw
from robots.plant_model import PlantModel
from robots.rotations import yaw_of, yaw_of_quat_wxyz

__all__ = [
    "Perturbations",
    "Plant",
    "PlantModel",
    "Push",
    "RobotState",
    "base_yaw",
    "contact_point_of_geom",
    "joint_table",
    "observe_state",
    "random_direction",
]

#: A per-joint value as a table: ``((joint-name regex, value), ...)``, first full match wins, joints that
#: match nothing get 0 (the ``RobotConfig`` gain-table convention).
JointTable = tuple[tuple[str, float], ...]


def joint_table(value: float | Mapping[str, float] | JointTable, name: str = "value") -> JointTable:
    """``value`` as a :data:`JointTable`: a number applies to every joint (0 gives the empty table), a
    ``{regex: value}`` mapping or a table is kept in order.

    Raises:
        ValueError: a value that is not a finite number >= 0, or a regex that does not compile.
    """
    if isinstance(value, int | float) and not isinstance(value, bool):
        table: JointTable = () if value == 0.0 else ((".*", float(value)),)
    elif isinstance(value, Mapping):
        table = tuple((str(k), v) for k, v in value.items())
    else:
        table = tuple((str(k), v) for k, v in value)
    out = []
    for pattern, v in table:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0.0:
            raise ValueError(f"{name}: {pattern!r}: must be a finite number >= 0, got {v!r}")
        try:
            re.compile(pattern)
        except re.error as e:
            raise ValueError(f"{name}: {pattern!r} is not a regular expression ({e})") from None
        out.append((pattern, float(v)))
    return tuple(out)


def random_direction(rng: np.random.Generator) -> np.ndarray:
    """(3,) unit vector, uniform on the sphere (a normalised Gaussian draw)."""
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _view_or_none(array: np.ndarray, idx: np.ndarray) -> np.ndarray | None:
    """``array[idx]`` as a view (a basic slice) when ``idx`` is a contiguous increasing range, else None
    (the caller gathers with ``array[idx]``)."""
    idx = np.asarray(idx)
    if idx.ndim == 1 and idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return array[int(idx[0]) : int(idx[0]) + idx.size]
    return None


def link_mass_factors(n_links: int, scale: float, seed: int) -> np.ndarray:
    """(n_links,) factors on the links' masses and inertias, uniform in ``[1 - scale, 1 + scale]``, drawn
    from a generator seeded by ``(seed, crc32("link_mass_scale"))`` (the same draw for the same seed)."""
    rng = np.random.default_rng([int(seed), zlib.crc32(b"link_mass_scale")])
    return 1.0 + scale * rng.uniform(-1.0, 1.0, n_links)


@dataclass(frozen=True)
class Push:
    """A constant force on the base over ``[start_s, start_s + duration_s)`` of simulated time.

    ``force`` is (3,) [N] in the heading (yaw-aligned base) frame: x forward, y left, z up.
    """

    start_s: float
    duration_s: float
    force: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and math.isfinite(self.duration_s)) or self.duration_s < 0.0:
            raise ValueError(f"push start, duration must be finite, duration >= 0: {self.start_s}, {self.duration_s}")
        if len(self.force) != 3 or not all(math.isfinite(f) for f in self.force):
            raise ValueError(f"push force must be three finite numbers [N], got {self.force}")

    def active(self, t: float) -> bool:
        """Whether the push acts at simulated time ``t`` [s]."""
        return self.start_s <= t < self.start_s + self.duration_s

    @property
    def impulse(self) -> float:
        """Magnitude of the impulse [N s]."""
        return float(np.linalg.norm(self.force) * self.duration_s)


@dataclass(frozen=True)
class Perturbations:
    """Everything that makes a run harder than nominal; the defaults change nothing.

    Attributes:
        pushes: forces on the base during the run.
        payload_kg: mass added to the base body [kg] (negative removes mass).
        payload_com_body: (3,) where the payload sits in the base frame [m].
        friction_scale: multiplies the floor and foot friction.
        latency_s: delay between a controller's command and the actuators [s] (rounded to steps).
        obs_noise: scale of the noise on what the controller observes (1 = the default levels of
            :data:`robots.sim.OBS_NOISE_STD`); applied by the loop that calls the controller, not by
            the plant.
        motor_strength: multiplies every actuator torque before clipping.
        kp_scale, kd_scale: multiply the commanded PD gains (actuator-gain error).
        joint_damping: viscous damping added to the joints' own [N m s/rad] (MuJoCo ``dof_damping``), a
            :data:`JointTable` (``joint_table(2.0)``: every joint).
        joint_friction: dry friction added to the joints' own [N m] (MuJoCo ``dof_frictionloss``), a
            :data:`JointTable`.
        armature_scale: multiplies every joint's rotor armature (the controllers keep the nominal one).
        link_mass_scale: every body's mass and inertia (CoM unchanged) times a factor uniform in
            ``1 +- link_mass_scale``, one per body, drawn by :func:`link_mass_factors` from
            ``link_mass_seed``.
        com_offset_body: (3,) shift of the base body's CoM, base frame [m] (before the payload is added).
        contact_timeconst_s: time constant of every contact (MuJoCo geom ``solref[0]``) [s]; ``None``
            keeps the model's (0.02 s). MuJoCo clamps it to at least 2 physics steps.
    """

    pushes: tuple[Push, ...] = ()
    payload_kg: float = 0.0
    payload_com_body: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction_scale: float = 1.0
    latency_s: float = 0.0
    obs_noise: float = 0.0
    motor_strength: float = 1.0
    kp_scale: float = 1.0
    kd_scale: float = 1.0
    joint_damping: JointTable = ()
    joint_friction: JointTable = ()
    armature_scale: float = 1.0
    link_mass_scale: float = 0.0
    link_mass_seed: int = 0
    com_offset_body: tuple[float, float, float] = (0.0, 0.0, 0.0)
    contact_timeconst_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "joint_damping", joint_table(self.joint_damping, "joint_damping"))
        object.__setattr__(self, "joint_friction", joint_table(self.joint_friction, "joint_friction"))
        scalars = (
            self.payload_kg,
            self.friction_scale,
            self.latency_s,
            self.obs_noise,
            self.motor_strength,
            self.kp_scale,
            self.kd_scale,
            self.armature_scale,
            self.link_mass_scale,
            0.0 if self.contact_timeconst_s is None else self.contact_timeconst_s,
        )
        if not all(math.isfinite(x) for x in scalars):
            raise ValueError(f"perturbations must be finite numbers, got {self}")
        if len(self.payload_com_body) != 3 or not all(math.isfinite(x) for x in self.payload_com_body):
            raise ValueError(f"payload_com_body must be three finite numbers [m], got {self.payload_com_body}")
        if self.friction_scale <= 0.0:
            raise ValueError(f"friction scale must be positive, got {self.friction_scale}")
        if self.latency_s < 0.0 or self.obs_noise < 0.0:
            raise ValueError("latency and observation noise must be >= 0")
        if self.motor_strength <= 0.0 or self.kp_scale < 0.0 or self.kd_scale < 0.0:
            raise ValueError("motor strength must be > 0 and gain scales >= 0")
        if self.armature_scale < 0.0:
            raise ValueError(f"armature scale must be >= 0, got {self.armature_scale}")
        if not 0.0 <= self.link_mass_scale < 1.0:
            raise ValueError(f"link mass scale must be in [0, 1) (factors 1 +- scale), got {self.link_mass_scale}")
        if len(self.com_offset_body) != 3 or not all(math.isfinite(x) for x in self.com_offset_body):
            raise ValueError(f"com_offset_body must be three finite numbers [m], got {self.com_offset_body}")
        if self.contact_timeconst_s is not None and not self.contact_timeconst_s > 0.0:
            raise ValueError(f"contact time constant must be > 0 s, got {self.contact_timeconst_s}")

    def to_dict(self) -> dict:
        """Plain-JSON form (every field, pushes as ``{start_s, duration_s, force}``)."""
        return to_dict(self)


@dataclass
class RobotState:
    """What a controller sees, at time ``t`` [s]. Joint arrays in joint (Pinocchio) order.

    Attributes:
        p_base_world: (3,) base origin [m]. quat_base_wxyz: (4,) base orientation (world_R_base).
        R_world_base: (3, 3) rotation base -> world. v_base_world / w_base_world: (3,) [m/s], [rad/s].
        v_base_body / w_base_body: (3,) the same in the base frame. gravity_body: (3,) unit gravity
            direction in the base frame (projected gravity). q_joints / qd_joints: (nj,).
        foot_contact: (n_feet,) bool, a foot touching the floor. point_contact: (nc,) bool per contact
            point. f_contact_world: (nc, 3) floor force on each contact point [N].
        command: (3,) commanded (vx, vy, yaw_rate) in the heading frame.
    """

    t: float
    p_base_world: np.ndarray
    quat_base_wxyz: np.ndarray
    R_world_base: np.ndarray
    v_base_world: np.ndarray
    w_base_world: np.ndarray
    v_base_body: np.ndarray
    w_base_body: np.ndarray
    gravity_body: np.ndarray
    q_joints: np.ndarray
    qd_joints: np.ndarray
    foot_contact: np.ndarray
    point_contact: np.ndarray
    f_contact_world: np.ndarray
    command: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def q_pin(self) -> np.ndarray:
        """(nq,) Pinocchio configuration."""
        return np.concatenate([self.p_base_world, quat_wxyz_to_xyzw(self.quat_base_wxyz), self.q_joints])

    def v_pin(self) -> np.ndarray:
        """(nv,) Pinocchio velocity (base twist in the base frame)."""
        return np.concatenate([self.v_base_body, self.w_base_body, self.qd_joints])

    @property
    def yaw(self) -> float:
        """Heading [rad] of the base x axis in the world."""
        return yaw_of(self.R_world_base)

    @property
    def tilt(self) -> float:
        """Angle between the base z axis and the world z axis [rad]."""
        return float(np.arccos(np.clip(self.R_world_base[2, 2], -1.0, 1.0)))

    def is_finite(self) -> bool:
        """Whether every number a controller may read (time, base pose and velocities in both frames,
        projected gravity, joints, contact forces, command) is finite."""
        values = [getattr(self, name) for name in _FLOAT_FIELDS]
        # A sum is finite only if every term is (fast path; the ufunc's reduce directly: np.sum's wrapper
        # costs more than the sum of these small arrays); an overflow falls through to the exact test.
        total = float(self.t)
        for v in values:
            total += float(_add_reduce(v, axis=None))
        return math.isfinite(total) or (
            math.isfinite(float(self.t)) and all(bool(np.all(np.isfinite(v))) for v in values)
        )


_add_reduce = np.add.reduce

_FLOAT_FIELDS = (
    "p_base_world",
    "quat_base_wxyz",
    "R_world_base",
    "v_base_world",
    "w_base_world",
    "v_base_body",
    "w_base_body",
    "gravity_body",
    "q_joints",
    "qd_joints",
    "f_contact_world",
    "command",
)


def contact_point_of_geom(robot: Robot, plant_model: PlantModel | None = None) -> dict[int, int]:
    """MuJoCo geom id of each contact geom -> contact point index (of ``plant_model``; default the robot's
    own scene)."""
    geoms = robot.mj_contact_geom if plant_model is None else plant_model.contact_geom
    return {int(g): i for i, g in enumerate(geoms)}


# The free joint is the scene's first joint (robots.model adds it to the base); its qpos is
# [p_world (3), quat wxyz (4)] and its qvel [v_world (3), w_body (3)] (robots.model conventions).
_BASE_POS = slice(0, 3)
_BASE_QUAT = slice(3, 7)
_BASE_LIN = slice(0, 3)
_BASE_ANG = slice(3, 6)


def observe_state(
    robot: Robot,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    command: np.ndarray,
    geom_to_point: dict[int, int] | None = None,
    plant_model: PlantModel | None = None,
) -> RobotState:
    """True :class:`RobotState` of ``data`` (what :meth:`Plant.observe` returns, for any MjData).

    ``geom_to_point`` is :func:`contact_point_of_geom` (computed if not given; pass it when calling often).
    ``plant_model`` gives the name maps of ``model`` when it is not the robot's own scene.
    """
    qpos, qvel = data.qpos, data.qvel
    quat = qpos[_BASE_QUAT].copy()
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, quat)
    R = R.reshape(3, 3)
    v_world = qvel[_BASE_LIN].copy()
    w_body = qvel[_BASE_ANG].copy()
    nc = len(robot.contact_names)
    point_contact = np.zeros(nc, dtype=bool)
    f_world = np.zeros((nc, 3))
    geom_to_point = contact_point_of_geom(robot, plant_model) if geom_to_point is None else geom_to_point
    n_con = data.ncon
    if n_con:
        floor = robot.mj_floor_geom if plant_model is None else plant_model.floor_geom
        # The contact arrays at once (a Python struct per contact costs more than the force itself).
        contacts = data.contact
        geoms = contacts.geom[:n_con].tolist()
        frames = None
        wrench = np.zeros(6)
        for i, (g1, g2) in enumerate(geoms):
            if g1 == floor and g2 in geom_to_point:
                k, sign = geom_to_point[g2], 1.0
            elif g2 == floor and g1 in geom_to_point:
                k, sign = geom_to_point[g1], -1.0
            else:
                continue
            if frames is None:
                frames = contacts.frame
            mujoco.mj_contactForce(model, data, i, wrench)
            f_world[k] += sign * frames[i].reshape(3, 3).T @ wrench[:3]
            point_contact[k] = True
    qpos_idx = robot.mj_qpos_idx if plant_model is None else plant_model.qpos_idx
    qvel_idx = robot.mj_qvel_idx if plant_model is None else plant_model.qvel_idx
    foot_contact = np.zeros(len(robot.config.feet), dtype=bool)
    foot_contact[robot.contact_foot_index[point_contact]] = True  # a foot touches if one of its points does
    return RobotState(
        t=float(data.time),
        p_base_world=qpos[_BASE_POS].copy(),
        quat_base_wxyz=quat,
        R_world_base=R,
        v_base_world=v_world,
        w_base_world=R @ w_body,
        v_base_body=R.T @ v_world,
        w_base_body=w_body,
        gravity_body=-R[2, :].copy(),
        q_joints=qpos[qpos_idx].copy(),
        qd_joints=qvel[qvel_idx].copy(),
        foot_contact=foot_contact,
        point_contact=point_contact,
        f_contact_world=f_world,
        command=np.asarray(command, dtype=float).copy(),
    )


def base_yaw(qpos: np.ndarray) -> float:
    """Yaw [rad] of the base from a MuJoCo ``qpos`` (free joint first)."""
    return yaw_of_quat_wxyz(qpos[_BASE_QUAT])


#: The MjModel fields :meth:`Plant.reset` restores from the nominal plant model before perturbing them.
_PERTURBED_FIELDS = (
    "body_mass",
    "body_inertia",
    "body_ipos",
    "geom_friction",
    "geom_solref",
    "dof_damping",
    "dof_frictionloss",
    "dof_armature",
)


class Plant:
    """One robot's physics (its own MjModel copy and MjData) under one :class:`Perturbations`.

    Per physics step: :meth:`actuate` (latency buffer, gain scales, actuator law with motor strength,
    pushes), then :meth:`integrate` (``mj_step``); :meth:`step` does both. Between steps the caller
    may give a new command with :meth:`set_command` (it enters the latency buffer at the next
    :meth:`actuate`).

    Args:
        robot: the robot; its MjModel is copied (the robot's own stays nominal), ``robot.dt`` is the
            physics timestep.
        perturbations: see :class:`Perturbations` (``obs_noise`` is the caller's business).
        q0: (nq,) initial Pinocchio configuration (default: the nominal pose).
        v0: (nv,) initial Pinocchio velocity (default: zero).
        plant_model: the MuJoCo model to step and its name maps (default: the robot's own scene,
            :meth:`PlantModel.own`; another MJCF model: :meth:`PlantModel.from_mjcf`). Its model is
            the nominal one the perturbations start from.
    """

    def __init__(
        self,
        robot: Robot,
        perturbations: Perturbations | None = None,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        plant_model: PlantModel | None = None,
    ) -> None:
        self.robot = robot
        #: The plant's MuJoCo model and name maps (``self.model`` is a perturbed copy of its ``mj_model``).
        self.plant_model = PlantModel.own(robot) if plant_model is None else plant_model
        pm = self.plant_model
        self.model = copy.copy(pm.mj_model)
        self.data = mujoco.MjData(self.model)
        self._base = pm.base_body
        self._geom_to_point = contact_point_of_geom(robot, pm)
        self._qpos_idx, self._qvel_idx, self._ctrl_idx = pm.qpos_idx, pm.qvel_idx, pm.ctrl_idx
        self._tau_max = robot.limits.tau_max
        # Per-physics-step fast path of :meth:`actuate`: views of the joint entries of the MjData (a slice
        # when the indices are contiguous, as in every scene here; gathered otherwise) and the negated
        # limit, so that a step allocates only its torque vector. The MjData of a plant is never replaced.
        self._neg_tau_max = -self._tau_max
        self._qpos_view = _view_or_none(self.data.qpos, self._qpos_idx)
        self._qvel_view = _view_or_none(self.data.qvel, self._qvel_idx)
        self._ctrl_view = _view_or_none(self.data.ctrl, self._ctrl_idx)
        self._xfrc_base = self.data.xfrc_applied[self._base]
        self._qpos_all, self._qvel_all = self.data.qpos, self.data.qvel
        self.reset(perturbations, q0, v0)

    # ------------------------------------------------------------------ episode
    def reset(
        self,
        perturbations: Perturbations | None = None,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
    ) -> None:
        """Start over: nominal model, then ``perturbations`` (default none), state ``(q0, v0)`` (Pinocchio
        convention; default the nominal pose at rest), an empty latency buffer and no command.

        Raises:
            ValueError: the payload would make the base mass non-positive.
        """
        pert = Perturbations() if perturbations is None else perturbations
        self._apply_to_model(pert)
        self.perturbations = pert
        # The union of the push windows, each end as Push.active computes it (None: no pushes).
        self._push_span = (
            (min(p.start_s for p in pert.pushes), max(p.start_s + p.duration_s for p in pert.pushes))
            if pert.pushes
            else None
        )
        r, m, d = self.robot, self.model, self.data
        #: Physics steps of delay between :meth:`set_command` and the actuators.
        self.latency_steps = int(round(pert.latency_s / r.dt))
        self._buffer: deque[JointCommand] = deque(maxlen=self.latency_steps + 1)
        self._command: JointCommand | None = None
        #: The command the actuators used at the last :meth:`actuate` (after latency and gain scales).
        self.applied_command: JointCommand | None = None
        #: Physics steps since :meth:`reset`.
        self.steps = 0
        mujoco.mj_resetData(m, d)
        q0 = r.q_nominal if q0 is None else q0
        d.qpos[:], d.qvel[:] = self.plant_model.pin_to_mj(q0, v0)
        mujoco.mj_forward(m, d)

    def _apply_to_model(self, pert: Perturbations) -> None:
        """The perturbations on the nominal model (every field they touch is first restored from the
        robot's): link masses, base CoM offset, payload, friction, joint damping and friction loss,
        armature, contact time constant.

        Only ``body_mass``, ``body_inertia``, ``body_ipos``, ``geom_friction``, ``geom_solref``,
        ``dof_damping``, ``dof_frictionloss`` and ``dof_armature`` change: MuJoCo's compile-time derived
        constants (``body_subtreemass``, the constraint solver's ``*_invweight0``) stay the nominal
        model's, as they always have here (``mj_setConst`` would recompute them and change the runs).

        Raises:
            ValueError: the payload would make the base mass non-positive; a joint-table regex that
                matches no joint.
        """
        m, nominal, b = self.model, self.plant_model.mj_model, self._base
        for name in _PERTURBED_FIELDS:
            getattr(m, name)[:] = getattr(nominal, name)
        if pert.link_mass_scale != 0.0:
            # Every body but the world; a massless body stays massless.
            f = link_mass_factors(m.nbody - 1, pert.link_mass_scale, pert.link_mass_seed)
            m.body_mass[1:] *= f
            m.body_inertia[1:] *= f[:, None]
        if any(pert.com_offset_body):
            m.body_ipos[b] += np.asarray(pert.com_offset_body, float)
        if pert.payload_kg != 0.0:
            m0 = m.body_mass[b]
            new_mass = m0 + pert.payload_kg
            if new_mass <= 0.0:
                raise ValueError(f"payload {pert.payload_kg} kg would make the base mass non-positive ({m0:.2f} kg)")
            # The payload is a point mass at payload_com_body: the base CoM moves toward it.
            p = np.asarray(pert.payload_com_body, float)
            m.body_ipos[b] = (m0 * m.body_ipos[b] + pert.payload_kg * p) / new_mass
            m.body_mass[b] = new_mass
        if pert.friction_scale != 1.0:
            m.geom_friction[:, 0] *= pert.friction_scale
        for table, field_name in ((pert.joint_damping, "dof_damping"), (pert.joint_friction, "dof_frictionloss")):
            if table:
                getattr(m, field_name)[self._qvel_idx] += self._per_joint(table, field_name)
        if pert.armature_scale != 1.0:
            m.dof_armature[self._qvel_idx] *= pert.armature_scale
        if pert.contact_timeconst_s is not None:
            m.geom_solref[:, 0] = pert.contact_timeconst_s

    def _per_joint(self, table: JointTable, what: str) -> np.ndarray:
        """(nj,) values of ``table`` per joint (Pinocchio order); a regex matching no joint is an error."""
        names = self.robot.joint_names
        out = np.zeros(len(names))
        used = set()
        for j, name in enumerate(names):
            for k, (pattern, value) in enumerate(table):
                if re.fullmatch(pattern, name):
                    out[j] = value
                    used.add(k)
                    break
        unused = [table[k][0] for k in range(len(table)) if k not in used]
        if unused:
            raise ValueError(f"{what}: {unused} match no joint of {self.robot.config.name} ({', '.join(names)})")
        return out

    # ------------------------------------------------------------------ observation
    def observe(self, command: np.ndarray) -> RobotState:
        """True state now (no noise), with ``command`` (3,) as its velocity command."""
        return observe_state(self.robot, self.model, self.data, command, self._geom_to_point, self.plant_model)

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    def push_force_heading(self) -> np.ndarray:
        """(3,) sum of the pushes acting now [N], heading frame (what the next :meth:`actuate` applies)."""
        f = np.zeros(3)
        t = float(self.data.time)
        for push in self.perturbations.pushes:
            if push.active(t):
                f += push.force
        return f

    def diverged(self) -> bool:
        """Whether the physics blew up (a non-finite position or velocity)."""
        # A sum is finite only if every entry is: one cheap check per step.
        return not math.isfinite(float(_add_reduce(self._qpos_all)) + float(_add_reduce(self._qvel_all)))

    def fallen(self) -> bool:
        """Base below the robot's ``fall_height`` or tilted beyond its ``fall_tilt``."""
        cfg = self.robot.config
        qpos = self._qpos_all
        quat = qpos[_BASE_QUAT]
        cos_tilt = 1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2)  # base z axis . world z axis
        return bool(qpos[2] < cfg.fall_height or cos_tilt < np.cos(cfg.fall_tilt))

    # ------------------------------------------------------------------ stepping
    def set_command(self, cmd: JointCommand) -> None:
        """The controller's command from now on; it reaches the actuators ``latency_steps`` later.

        The gain scales are applied here, once per command (they are constant per episode, so this
        equals scaling at the actuators).
        """
        pert = self.perturbations
        if pert.kp_scale != 1.0 or pert.kd_scale != 1.0:
            cmd = JointCommand(cmd.q_des, cmd.qd_des, cmd.tau_ff, cmd.kp * pert.kp_scale, cmd.kd * pert.kd_scale)
        self._command = cmd

    def actuate(self) -> np.ndarray:
        """Write this step's actuator torques and base pushes into the MjData; returns tau (nj,) [N m].

        The torques are :func:`robots.actuator.apply_actuator_law`'s, bit for bit (the same operations in
        the same order, tested), computed without its per-call temporaries: this runs at physics rate.

        Raises:
            RuntimeError: no command was set since :meth:`reset`.
        """
        cmd = self._command
        if cmd is None:
            raise RuntimeError("Plant.actuate before any set_command")
        buffer, d = self._buffer, self.data
        if self.latency_steps:
            if not buffer:
                # Before the first command has waited out the latency, the actuators hold it.
                buffer.extend([cmd] * buffer.maxlen)
            buffer.append(cmd)
            applied = buffer[0]
        else:
            applied = cmd  # no delay: the buffer would hold this command alone
        self.applied_command = applied
        q = d.qpos[self._qpos_idx] if self._qpos_view is None else self._qpos_view
        qd = d.qvel[self._qvel_idx] if self._qvel_view is None else self._qvel_view
        # kp (q_des - q) + kd (qd_des - qd) + tau_ff, then strength *, then the clip: as the shared law.
        tau = applied.q_des - q
        tau *= applied.kp
        damp = applied.qd_des - qd
        damp *= applied.kd
        tau += damp
        tau += applied.tau_ff
        tau *= self.perturbations.motor_strength
        np.maximum(tau, self._neg_tau_max, out=tau)
        np.minimum(tau, self._tau_max, out=tau)
        # A sum is finite only if every entry is (fast path); a NaN command gives zero torque.
        if not math.isfinite(float(_add_reduce(tau))):
            tau[~np.isfinite(tau)] = 0.0
        if self._ctrl_view is None:
            d.ctrl[self._ctrl_idx] = tau
        else:
            self._ctrl_view[:] = tau
        xfrc = self._xfrc_base
        xfrc[:] = 0.0
        if self._push_span is not None:
            t = float(d.time)
            # Outside [first start, last end) no push acts: most steps skip the per-push test.
            if self._push_span[0] <= t < self._push_span[1]:
                for push in self.perturbations.pushes:
                    if push.active(t):
                        yaw = yaw_of_quat_wxyz(self._qpos_all[_BASE_QUAT])
                        c, s = np.cos(yaw), np.sin(yaw)
                        fx, fy, fz = push.force
                        xfrc[:3] += (c * fx - s * fy, s * fx + c * fy, fz)
        return tau

    def integrate(self) -> None:
        """One physics step (``mj_step``) with what :meth:`actuate` wrote."""
        mujoco.mj_step(self.model, self.data)
        self.steps += 1

    def step(self) -> np.ndarray:
        """:meth:`actuate` then :meth:`integrate`; returns the torques applied over the step (nj,) [N m]."""
        tau = self.actuate()
        self.integrate()
        return tau
