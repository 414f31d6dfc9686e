"""What a real robot measures: IMU (gyro, accelerometer, orientation estimate), joint encoders, foot contact.

A :class:`SensorModel` is the robot's sensor data sheet (noise densities, bias random walks, encoder
resolution, rate, delay); :class:`Sensors` reads MuJoCo's sensors at the scene's ``imu`` site
(``imu_gyro``, ``imu_acc``, ``imu_quat``, :mod:`robots.model`) and the joint state of a plant's MjData,
and corrupts them with that model into a :class:`SensorReading`, in the base frame.

The noise model is Kalibr's continuous-time IMU model (per axis): measurement = truth + bias + white
noise, the white noise of density ``sigma`` [unit/sqrt(Hz)] sampled at rate ``f`` has standard
deviation ``sigma * sqrt(f)``, and the bias is a random walk of density ``sigma_b`` (increment std
``sigma_b * sqrt(1/f)`` per sample), starting from a residual turn-on bias.

Presets (:func:`sensor_model`): ``ideal`` (no noise, no bias, no delay, the physics rate) and
``realistic`` (the defaults of :class:`SensorModel`, with the robot profile's ``sensors`` dict over
them). Where each default comes from is written beside it; numbers without a datasheet are marked as
assumptions.

Scenario noise (``Perturbations.obs_noise``, the ``sensor_noise`` scenario): on a robot, noise is in the
sensors, so :class:`Sensors` adds it to the raw channels, at ``obs_noise`` times the harness's levels
(:data:`robots.sim.OBS_NOISE_STD`, unitree_rl_gym's): the gyro (``w_base_body``), the encoders
(``q_joints``, ``qd_joints``) and the IMU's orientation about the horizontal axes (``gravity_body``: a
tilt error of that many radians moves the unit gravity vector by as much). The base linear velocity
is measured by no sensor: its noise comes out of the estimator.

Timing: MuJoCo computes ``sensordata`` in the ``mj_forward`` part of ``mj_step``, i.e. on the state
before the integration, so the IMU channels are one physics step older than the joint encoders (read
from ``qpos``/``qvel``); ``delay_s`` adds a transport delay to the whole reading.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import mujoco
import numpy as np

from robots.dataclass_io import from_dict
from robots.model import Robot
from robots.plant import contact_point_of_geom
from robots.plant_model import PlantModel
from robots.profiles import get_profile
from robots.sim import OBS_NOISE_STD

__all__ = [
    "PRESETS",
    "SensorBatch",
    "SensorModel",
    "SensorReading",
    "Sensors",
    "sample_batch",
    "sample_many",
    "sample_period",
    "sensor_model",
]

PRESETS = ("ideal", "realistic")


@dataclass(frozen=True)
class SensorModel:
    """One robot's sensor characteristics (the ``realistic`` defaults; ``ideal`` zeroes every noise term).

    Attributes:
        rate_hz: sample rate of the whole reading [Hz]. 500 Hz: the rate of Unitree's low-level state
            (``LowState``) on Go2 and G1 (Unitree SDK2 documentation).
        delay_s: transport delay of a reading [s] (rounded to physics steps). 2 ms: assumption (one
            low-level state message behind).
        gyro_noise_density: [rad/s/sqrt(Hz)]. 1.7e-4: the ADIS16448 figure of the EuRoC data set / Kalibr's
            example IMU (a typical MEMS gyro; Unitree publishes no IMU data sheet for Go2/G1).
        gyro_bias_random_walk: [rad/s^2/sqrt(Hz)]. 1.9e-5: same source.
        gyro_bias_init: std of the residual gyro bias after the start-up calibration [rad/s]. 1e-3:
            assumption.
        acc_noise_density: [m/s^2/sqrt(Hz)]. 2.0e-3: same source as the gyro (EuRoC/Kalibr).
        acc_bias_random_walk: [m/s^3/sqrt(Hz)]. 3.0e-3: same source.
        acc_bias_init: std of the residual accelerometer bias [m/s^2]. 0.02: assumption (about 2 mg after
            calibration; MEMS turn-on offsets are up to ~20 mg before).
        orientation_noise_rad: white noise of the IMU's orientation estimate per axis [rad]. 2e-3:
            assumption (an AHRS's short-term attitude noise).
        yaw_drift_rad_per_s: drift rate of the orientation estimate's yaw [rad/s] (a 6-axis AHRS has no
            absolute heading), random sign. 3e-4 (about 1 deg/min): assumption.
        encoder_resolution_rad: joint position quantisation step [rad]. 3e-5: assumption, a 15-bit rotor
            encoder behind a 6.33:1 gear (Go2's motor gear ratio) is 2 pi / 2^15 / 6.33 = 3.0e-5 rad.
        joint_velocity_noise: white noise on the joint velocities [rad/s]. 0.02: assumption (a finite
            difference of the quantised position at 500 Hz is 3e-5 * 500 = 0.015 rad/s).
        foot_force_sensor: whether the feet measure force (Go2: yes; G1: no, its contact flags stand for
            a contact estimator, see :class:`Sensors`).
        foot_force_noise_n: white noise on a measured foot force [N]. 2.0: assumption.
        contact_force_threshold_n: a contact point is in contact when its (measured) normal force
            exceeds this [N] (a 16 kg Go2 trotting carries ~80 N per stance foot).
    """

    rate_hz: float = 500.0
    delay_s: float = 0.002
    gyro_noise_density: float = 1.7e-4
    gyro_bias_random_walk: float = 1.9e-5
    gyro_bias_init: float = 1e-3
    acc_noise_density: float = 2.0e-3
    acc_bias_random_walk: float = 3.0e-3
    acc_bias_init: float = 0.02
    orientation_noise_rad: float = 2e-3
    yaw_drift_rad_per_s: float = 3e-4
    encoder_resolution_rad: float = 3e-5
    joint_velocity_noise: float = 0.02
    foot_force_sensor: bool = True
    foot_force_noise_n: float = 2.0
    contact_force_threshold_n: float = 15.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"SensorModel.{f.name} must be a finite number >= 0, got {v!r}")
        if self.rate_hz <= 0.0:
            raise ValueError(f"SensorModel.rate_hz must be positive, got {self.rate_hz}")

    @property
    def noise_fields(self) -> tuple[str, ...]:
        """The fields that ``ideal`` sets to zero."""
        keep = {"rate_hz", "foot_force_sensor", "contact_force_threshold_n"}
        return tuple(f.name for f in fields(self) if f.name not in keep)


def sensor_model(robot_name: str, preset: str = "realistic", physics_dt: float | None = None) -> SensorModel:
    """The sensor model of a robot: its profile's ``sensors`` dict over the :class:`SensorModel` defaults.

    ``ideal`` zeroes every noise, bias and delay term and samples at the physics rate ``1/physics_dt``
    (if given); the contact flags keep the robot's threshold (a decision, not a noise).

    Raises:
        ValueError: unknown preset or robot, or a wrong key in the profile's ``sensors`` dict.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown sensor preset {preset!r}; available: {', '.join(PRESETS)}")
    model = from_dict(SensorModel, dict(get_profile(robot_name).sensors), where=f"robot profile {robot_name!r} sensors")
    if preset == "ideal":
        model = replace(model, **{k: 0.0 for k in model.noise_fields})
        if physics_dt is not None:
            model = replace(model, rate_hz=1.0 / physics_dt)
    return model


def sample_period(model: SensorModel, physics_dt: float) -> float:
    """Time between two readings [s]: ``rate_hz`` rounded to a whole number of physics steps (>= 1)."""
    return max(1, round(1.0 / (model.rate_hz * physics_dt))) * physics_dt


@dataclass
class SensorReading:
    """One sample of the robot's sensors, base frame (the IMU's mounting rotation is removed).

    Attributes:
        t: time the sample was taken [s] (simulated time; older than "now" by the delay).
        gyro_body: (3,) angular velocity of the base, base frame [rad/s] (with bias and noise).
        acc_body: (3,) specific force (acceleration minus gravity) at the IMU, base frame [m/s^2]: a robot
            at rest reads (0, 0, +9.81) when level.
        quat_imu_wxyz: (4,) the IMU's orientation estimate of the base, world_R_base, ``wxyz``.
        q_joints / qd_joints: (nj,) encoder readings, joint order [rad], [rad/s].
        point_contact: (nc,) bool, contact point in contact (measured force over the threshold).
        foot_contact: (n_feet,) bool, any of the foot's points in contact.
        f_foot: (n_feet,) measured normal force per foot [N], or ``None`` (no force sensors).
    """

    t: float
    gyro_body: np.ndarray
    acc_body: np.ndarray
    quat_imu_wxyz: np.ndarray
    q_joints: np.ndarray
    qd_joints: np.ndarray
    point_contact: np.ndarray
    foot_contact: np.ndarray
    f_foot: np.ndarray | None = None

    def is_finite(self) -> bool:
        """Whether every number of the reading is finite (a NaN or inf reading is rejected downstream)."""
        arrays = [self.gyro_body, self.acc_body, self.quat_imu_wxyz, self.q_joints, self.qd_joints]
        if self.f_foot is not None:
            arrays.append(self.f_foot)
        return math.isfinite(self.t) and bool(np.isfinite(np.concatenate(arrays)).all())


def _sensor_adr(model: mujoco.MjModel, name: str) -> int:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if sid < 0:
        raise RuntimeError(f"sensor {name!r} missing in the MuJoCo scene")
    return int(model.sensor_adr[sid])


def _axis_angle_quat(axis_angle: np.ndarray) -> np.ndarray:
    """(4,) wxyz quaternion of a rotation vector [rad]."""
    q = np.empty(4)
    angle = math.sqrt(float(axis_angle.dot(axis_angle)))  # np.linalg.norm's own formula, without its checks
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    mujoco.mju_axisAngle2Quat(q, axis_angle / angle, angle)
    return q


class Sensors:
    """Samples a plant's MuJoCo data through a :class:`SensorModel`.

    Call :meth:`step` after every physics step: it takes a sample when one is due (every
    ``round(1 / (rate_hz * dt))`` steps), advances the biases, and returns the reading that the delay
    lets through now (``None`` when none is due). The noise comes from ``rng`` only, so a run is
    reproducible from its seed.

    Args:
        robot: the robot (physics timestep ``robot.dt``).
        model: the plant's MjModel (perturbations included: the contact forces are the plant's).
        sensor_model: the sensor characteristics.
        rng: the noise source.
        plant_model: the name maps of ``model`` (default: the robot's own scene; a
            :meth:`~robots.plant_model.PlantModel.from_mjcf` model has its IMU under ``imu_prefix``).
        obs_noise: the scenario's extra white noise on the raw channels, as a multiple of
            :data:`robots.sim.OBS_NOISE_STD` (see the module docstring); 0: none.
    """

    def __init__(
        self,
        robot: Robot,
        model: mujoco.MjModel,
        sensor_model: SensorModel,
        rng: np.random.Generator,
        plant_model: PlantModel | None = None,
        obs_noise: float = 0.0,
    ) -> None:
        self.robot, self.model, self.config, self.rng = robot, model, sensor_model, rng
        pm = plant_model or PlantModel.own(robot)
        self._base_body, self._qpos_idx, self._qvel_idx = int(pm.base_body), pm.qpos_idx, pm.qvel_idx
        self.every = max(1, round(1.0 / (sensor_model.rate_hz * robot.dt)))
        self.sample_dt = self.every * robot.dt
        if pm.imu_prefix is None:
            raise ValueError(f"the plant model {pm.source} has no IMU (no body for it, see robots.plant_model)")
        imu = pm.imu_prefix + "imu"
        self._adr_gyro = _sensor_adr(model, imu + "_gyro")
        self._adr_acc = _sensor_adr(model, imu + "_acc")
        self._adr_quat = _sensor_adr(model, imu + "_quat")
        a, b, q = self._adr_gyro, self._adr_acc, self._adr_quat
        self._sd_idx = np.r_[a : a + 3, b : b + 3, q : q + 4]  # gyro, acc, quat entries of sensordata
        self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, imu)
        if self._site < 0:
            raise RuntimeError(f"site {imu!r} missing in the MuJoCo scene")
        self._plant_model = plant_model
        self._geom_to_point = contact_point_of_geom(robot, plant_model)
        self._geom_to_point_order = robot.contact_names
        self._n_points, self._n_feet = len(robot.contact_names), len(robot.config.feet)
        self._floor = robot.mj_floor_geom if plant_model is None else plant_model.floor_geom
        self._wrench = np.zeros(6)
        self._delay_samples = round(sensor_model.delay_s / self.sample_dt)
        if not (math.isfinite(obs_noise) and obs_noise >= 0.0):
            raise ValueError(f"obs_noise must be a finite number >= 0, got {obs_noise!r}")
        self.obs_noise = float(obs_noise)
        self._noise = self._noise_layout()
        self.reset()

    def reset(self) -> None:
        """New biases and yaw-drift sign, empty delay line; the step counter restarts."""
        c, rng = self.config, self.rng
        self.gyro_bias = rng.normal(0.0, c.gyro_bias_init, 3) if c.gyro_bias_init > 0 else np.zeros(3)
        self.acc_bias = rng.normal(0.0, c.acc_bias_init, 3) if c.acc_bias_init > 0 else np.zeros(3)
        self._yaw_drift_sign = 1.0 if rng.random() < 0.5 else -1.0
        self._steps = 0
        self._queue: deque[SensorReading] = deque()

    def step(self, data: mujoco.MjData) -> SensorReading | None:
        """After a physics step: the reading released now (``None`` if no sample is due)."""
        if not self.tick():
            return None
        return self.push(self.sample(data))

    def tick(self) -> bool:
        """:meth:`step` in parts: count a physics step; whether a sample is due now (then :meth:`sample`,
        or :func:`sample_many` for many sensors, and :meth:`push`)."""
        due = self._steps % self.every == 0
        self._steps += 1
        return due

    def push(self, reading: SensorReading) -> SensorReading | None:
        """Put a new sample into the delay line; the reading released now (``None`` while it fills)."""
        self._queue.append(reading)
        if len(self._queue) > self._delay_samples:
            return self._queue.popleft()
        return None

    def _noise_layout(self) -> tuple[np.ndarray, dict[str, slice]]:
        """The scales of every white draw of one sample, in the order :meth:`sample` uses them, and each
        channel's slice: one ``standard_normal`` call times these scales gives the same numbers, bit for
        bit, as one ``rng.normal(0, scale, size)`` call per channel (numpy's normal is ``loc + scale * z``
        on the same stream), at a tenth of the calls."""
        c, dt, nj, nc = self.config, self.sample_dt, len(self._qpos_idx), len(self._geom_to_point_order)
        sq, level = math.sqrt(c.rate_hz), self.obs_noise
        parts: list[tuple[str, float, int]] = []
        if c.gyro_bias_random_walk > 0:
            parts.append(("gyro_bias", c.gyro_bias_random_walk * math.sqrt(dt), 3))
        if c.acc_bias_random_walk > 0:
            parts.append(("acc_bias", c.acc_bias_random_walk * math.sqrt(dt), 3))
        if c.gyro_noise_density:
            parts.append(("gyro", c.gyro_noise_density * sq, 3))
        if c.acc_noise_density:
            parts.append(("acc", c.acc_noise_density * sq, 3))
        if c.orientation_noise_rad > 0:
            parts.append(("orientation", c.orientation_noise_rad, 3))
        if level > 0:
            parts.append(("scenario_gyro", level * OBS_NOISE_STD["w_base_body"], 3))
            parts.append(("scenario_tilt", level * OBS_NOISE_STD["gravity_body"], 2))
        if c.joint_velocity_noise > 0:
            parts.append(("qd", c.joint_velocity_noise, nj))
        if level > 0:
            parts.append(("scenario_q", level * OBS_NOISE_STD["q_joints"], nj))
            parts.append(("scenario_qd", level * OBS_NOISE_STD["qd_joints"], nj))
        if c.foot_force_noise_n > 0:
            parts.append(("foot_force", c.foot_force_noise_n, nc))
        scales, where, o = [], {}, 0
        for name, scale, n in parts:
            scales.append(np.full(n, scale))
            where[name] = slice(o, o + n)
            o += n
        return (np.concatenate(scales) if scales else np.zeros(0)), where

    def _point_normal_forces(self, data: mujoco.MjData) -> np.ndarray:
        """(nc,) world-z contact force of the floor on each contact point [N] (the plant's contact
        solution; the same arithmetic as :func:`robots.plant.observe_state`'s ``f_contact_world[:, 2]``:
        each contact's ``frame.T @ wrench[:3]``, one matrix-vector product per contact, summed per point in
        contact order)."""
        return _point_normal_forces_many([self], [data])[0]

    def _floor_contacts(self, data: mujoco.MjData) -> tuple[list[int], list[int], list[float]]:
        """The contacts of ``data`` between the floor and a contact point: their indices, points and the
        sign of the force on the point (+1: the point's geom is the contact's second)."""
        idx: list[int] = []
        points: list[int] = []
        signs: list[float] = []
        n_con = data.ncon
        if n_con:
            floor, geom_to_point = self._floor, self._geom_to_point
            for i, (g1, g2) in enumerate(data.contact.geom[:n_con].tolist()):
                if g1 == floor and g2 in geom_to_point:
                    idx.append(i)
                    points.append(geom_to_point[g2])
                    signs.append(1.0)
                elif g2 == floor and g1 in geom_to_point:
                    idx.append(i)
                    points.append(geom_to_point[g1])
                    signs.append(-1.0)
        return idx, points, signs

    def sample(self, data: mujoco.MjData) -> SensorReading:
        """One corrupted sample of ``data`` now (advances the biases by one sample period)."""
        c, r = self.config, self.robot
        scales, where = self._noise
        noise = self.rng.standard_normal(scales.size) * scales if scales.size else scales
        sd = data.sensordata
        # The IMU site's frame -> the base frame (the site's mounting rotation, constant).
        R_world_base = data.xmat[self._base_body].reshape(3, 3)
        R_world_imu = data.site_xmat[self._site].reshape(3, 3)
        R_base_imu = R_world_base.T @ R_world_imu
        gyro = R_base_imu @ sd[self._adr_gyro : self._adr_gyro + 3]
        acc = R_base_imu @ sd[self._adr_acc : self._adr_acc + 3]
        quat_imu = sd[self._adr_quat : self._adr_quat + 4].copy()
        if "gyro_bias" in where:
            self.gyro_bias = self.gyro_bias + noise[where["gyro_bias"]]
        if "acc_bias" in where:
            self.acc_bias = self.acc_bias + noise[where["acc_bias"]]
        gyro = gyro + self.gyro_bias + (noise[where["gyro"]] if "gyro" in where else 0)
        acc = acc + self.acc_bias + (noise[where["acc"]] if "acc" in where else 0)
        # Orientation estimate of the base: the IMU's quaternion times the mounting rotation, then the
        # AHRS error (white noise, and a yaw drift about world z).
        R_imu_base = np.empty(4)
        mujoco.mju_mat2Quat(R_imu_base, R_base_imu.T.reshape(-1).copy())
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, quat_imu, R_imu_base)
        err = np.zeros(3)
        if "orientation" in where:
            err += noise[where["orientation"]]
        err[2] += self._yaw_drift_sign * c.yaw_drift_rad_per_s * float(data.time)
        if "scenario_gyro" in where:
            # The scenario's noise, on the raw channels (after the datasheet noise: independent draws).
            gyro = gyro + noise[where["scenario_gyro"]]
            err[:2] += noise[where["scenario_tilt"]]
        if err.any():
            mujoco.mju_mulQuat(quat, _axis_angle_quat(err), quat.copy())
        q = data.qpos[self._qpos_idx]
        if c.encoder_resolution_rad > 0:
            q = np.round(q / c.encoder_resolution_rad) * c.encoder_resolution_rad
        else:
            q = q.copy()
        qd = data.qvel[self._qvel_idx]
        qd = qd + noise[where["qd"]] if "qd" in where else qd.copy()
        if "scenario_q" in where:
            q = q + noise[where["scenario_q"]]
            qd = qd + noise[where["scenario_qd"]]
        # Contact: the floor's normal force on each contact point (the plant's contact solution).
        f_point = self._point_normal_forces(data)
        if "foot_force" in where:
            f_point = f_point + noise[where["foot_force"]]
        point_contact = f_point > c.contact_force_threshold_n
        foot_contact = np.zeros(self._n_feet, dtype=bool)
        foot_contact[r.contact_foot_index[point_contact]] = True  # a foot touches if one of its points does
        f_foot = None
        if c.foot_force_sensor:
            f_foot = np.zeros(self._n_feet)
            np.add.at(f_foot, r.contact_foot_index, f_point)
        return SensorReading(
            t=float(data.time),
            gyro_body=gyro,
            acc_body=acc,
            quat_imu_wxyz=quat / math.sqrt(float(quat.dot(quat))),  # np.linalg.norm's own formula
            q_joints=q,
            qd_joints=qd,
            point_contact=point_contact,
            foot_contact=foot_contact,
            f_foot=f_foot,
        )


class SensorBatch(NamedTuple):
    """The readings of n robots sampled together (:func:`sample_batch`) and their fields stacked: row j
    of every array is ``readings[j]``'s (the readings' arrays are views of these rows)."""

    readings: list[SensorReading]
    t: np.ndarray  # (n,) [s]
    gyro_body: np.ndarray  # (n, 3) [rad/s]
    acc_body: np.ndarray  # (n, 3) [m/s^2]
    quat_imu_wxyz: np.ndarray  # (n, 4)
    q_joints: np.ndarray  # (n, nj) [rad]
    qd_joints: np.ndarray  # (n, nj) [rad/s]
    point_contact: np.ndarray  # (n, nc) bool
    f_foot: np.ndarray | None  # (n, n_feet) [N], or None without foot force sensors


def _stacked(readings: list[SensorReading]) -> SensorBatch:
    """A :class:`SensorBatch` of readings taken one by one (their arrays stacked; the readings as they are)."""
    f_foot = None if readings[0].f_foot is None else np.array([r.f_foot for r in readings])
    return SensorBatch(
        readings,
        np.array([r.t for r in readings]),
        np.array([r.gyro_body for r in readings]),
        np.array([r.acc_body for r in readings]),
        np.array([r.quat_imu_wxyz for r in readings]),
        np.array([r.q_joints for r in readings]),
        np.array([r.qd_joints for r in readings]),
        np.array([r.point_contact for r in readings], dtype=bool),
        f_foot,
    )


def sample_many(sensors: Sequence[Sensors], datas: Sequence[mujoco.MjData]) -> list[SensorReading]:
    """``[s.sample(d) for s, d in zip(sensors, datas)]``, bit for bit, with the arithmetic on arrays of
    all the robots (the MuJoCo reads, the noise draws from each one's own generator, the quaternion
    products and the contact forces stay per robot).

    Sensors of different robots, sensor models or noise layouts (a scenario noise level of zero for
    some, not for others) are sampled one by one.
    """
    return sample_batch(sensors, datas).readings


def sample_batch(sensors: Sequence[Sensors], datas: Sequence[mujoco.MjData]) -> SensorBatch:
    """:func:`sample_many`'s readings and their fields as (n, ...) arrays, for a consumer of the whole
    batch (:meth:`estimation.BatchedStateEstimator.update`: no re-stacking of the readings)."""
    n = len(sensors)
    s0 = sensors[0]
    scales0, where = s0._noise
    if n == 1 or any(
        s.robot is not s0.robot or s.config != s0.config or s._noise[1] != where or s._site != s0._site
        for s in sensors[1:]
    ):
        return _stacked([s.sample(d) for s, d in zip(sensors, datas, strict=True)])
    c, r = s0.config, s0.robot
    noise = np.array([s.rng.standard_normal(scales0.size) * s._noise[0] for s in sensors]) if scales0.size else None
    base, site, sd_idx = s0._base_body, s0._site, s0._sd_idx
    R_world_base = np.array([d.xmat[base] for d in datas]).reshape(n, 3, 3)
    R_world_imu = np.array([d.site_xmat[site] for d in datas]).reshape(n, 3, 3)
    sd = np.array([d.sensordata[sd_idx] for d in datas])  # (n, 10): gyro, acc, quat
    R_base_imu = np.matmul(R_world_base.transpose(0, 2, 1), R_world_imu)
    gyro = np.matmul(R_base_imu, sd[:, 0:3, None])[:, :, 0]
    acc = np.matmul(R_base_imu, sd[:, 3:6, None])[:, :, 0]
    quat_imu = sd[:, 6:10]

    def channel(name: str) -> np.ndarray:
        return noise[:, where[name]]

    if "gyro_bias" in where:
        gyro_bias = np.array([s.gyro_bias for s in sensors]) + channel("gyro_bias")
    else:
        gyro_bias = np.array([s.gyro_bias for s in sensors])
    if "acc_bias" in where:
        acc_bias = np.array([s.acc_bias for s in sensors]) + channel("acc_bias")
    else:
        acc_bias = np.array([s.acc_bias for s in sensors])
    gyro = gyro + gyro_bias + (channel("gyro") if "gyro" in where else 0)
    acc = acc + acc_bias + (channel("acc") if "acc" in where else 0)
    R_imu_base_flat = R_base_imu.transpose(0, 2, 1).reshape(n, 9)
    times = np.array([d.time for d in datas])
    err = np.zeros((n, 3))
    if "orientation" in where:
        err += channel("orientation")
    err[:, 2] += np.array([s._yaw_drift_sign for s in sensors]) * c.yaw_drift_rad_per_s * times
    if "scenario_gyro" in where:
        gyro = gyro + channel("scenario_gyro")
        err[:, :2] += channel("scenario_tilt")
    quat = np.empty((n, 4))
    q_mount = np.empty(4)
    has_err = err.any(axis=1)
    for j in range(n):
        mujoco.mju_mat2Quat(q_mount, R_imu_base_flat[j])
        mujoco.mju_mulQuat(quat[j], quat_imu[j], q_mount)
        if has_err[j]:
            mujoco.mju_mulQuat(quat[j], _axis_angle_quat(err[j]), quat[j].copy())
    qpos_idx, qvel_idx = s0._qpos_idx, s0._qvel_idx
    q = np.array([d.qpos[qpos_idx] for d in datas])
    if c.encoder_resolution_rad > 0:
        q = np.round(q / c.encoder_resolution_rad) * c.encoder_resolution_rad
    qd = np.array([d.qvel[qvel_idx] for d in datas])
    if "qd" in where:
        qd = qd + channel("qd")
    if "scenario_q" in where:
        q = q + channel("scenario_q")
        qd = qd + channel("scenario_qd")
    f_point = _point_normal_forces_many(sensors, datas)
    if "foot_force" in where:
        f_point = f_point + channel("foot_force")
    point_contact = f_point > c.contact_force_threshold_n
    n_feet = s0._n_feet
    foot_contact = np.zeros((n, n_feet), dtype=bool)
    rows, points = np.nonzero(point_contact)
    foot_contact[rows, r.contact_foot_index[points]] = True
    f_foot = None
    if c.foot_force_sensor:
        f_foot = np.zeros((n, n_feet))
        np.add.at(
            f_foot, (np.repeat(np.arange(n), s0._n_points), np.tile(r.contact_foot_index, n)), f_point.reshape(-1)
        )
    out = []
    quat_unit = np.empty((n, 4))
    for j, s in enumerate(sensors):
        s.gyro_bias, s.acc_bias = gyro_bias[j], acc_bias[j]
        qj = quat[j]
        quat_unit[j] = qj / math.sqrt(float(qj.dot(qj)))  # np.linalg.norm's own formula, per reading
        out.append(
            SensorReading(
                t=float(times[j]),
                gyro_body=gyro[j],
                acc_body=acc[j],
                quat_imu_wxyz=quat_unit[j],
                q_joints=q[j],
                qd_joints=qd[j],
                point_contact=point_contact[j],
                foot_contact=foot_contact[j],
                f_foot=None if f_foot is None else f_foot[j],
            )
        )
    return SensorBatch(out, times, gyro, acc, quat_unit, q, qd, point_contact, f_foot)


def _point_normal_forces_many(sensors: Sequence[Sensors], datas: Sequence[mujoco.MjData]) -> np.ndarray:
    """(n, nc) :meth:`Sensors._point_normal_forces` of n robots (of one model), the products stacked."""
    s0 = sensors[0]
    n, nc = len(sensors), s0._n_points
    rows: list[int] = []
    points: list[int] = []
    signs: list[float] = []
    wrenches: list[np.ndarray] = []
    frames: list[np.ndarray] = []
    for j, (s, d) in enumerate(zip(sensors, datas, strict=True)):
        idx, pts, sg = s._floor_contacts(d)
        if not idx:
            continue
        wrench = np.empty((len(idx), 6))
        for k, i in enumerate(idx):
            mujoco.mj_contactForce(s.model, d, i, wrench[k])
        wrenches.append(wrench)
        frame = d.contact.frame
        # The floor contacts are usually the first ones (idx ascending): a slice, not a gather (the
        # same numbers; a list index on the contact array costs ~4 us a robot).
        frames.append(frame[: len(idx)] if idx[-1] == len(idx) - 1 else frame[idx])
        rows += [j] * len(idx)
        points += pts
        signs += sg
    if rows:
        wrench = np.concatenate(wrenches) if len(wrenches) > 1 else wrenches[0]
        frame = (np.concatenate(frames) if len(frames) > 1 else frames[0]).reshape(-1, 3, 3)
        f = np.asarray(signs)[:, None] * np.matmul(frame.transpose(0, 2, 1), wrench[:, :3, None])[:, :, 0]
        # The world-z force summed per (robot, point) in contact order: bincount adds its weights one by
        # one from zero, as np.add.at did on the 3-vectors (the same sums), at a fraction of its cost.
        key = np.asarray(rows) * nc + np.asarray(points)
        return np.bincount(key, weights=f[:, 2], minlength=n * nc).reshape(n, nc)
    return np.zeros((n, nc))
