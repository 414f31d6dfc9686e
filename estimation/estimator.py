"""The state estimator on a robot's sensors, and the harness hook that feeds its state to a controller.

:class:`StateEstimator` turns :class:`robots.sensors.SensorReading` samples into a
:class:`robots.plant.RobotState` (the type every controller reads): orientation and angular velocity
from the IMU, joints from the encoders, contacts from the contact flags, base position and linear
velocity from the :class:`~estimation.kalman.LinearKalmanFilter` (IMU acceleration as input, stance-point
kinematics of the measured joints, by Pinocchio, as measurement). A reading with a NaN or inf is
rejected (prediction only, with the previous acceleration) and counted.

:class:`EstimatedStateSource` is a :class:`robots.sim.StateSource`: the simulator steps it after every
physics step (sensors sample, the filter runs at the sensor rate) and the controller reads its state
instead of the truth. It keeps the estimate-vs-truth error for the metrics
(``estimator_vel_rmse``, ``estimator_drift_per_m``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import pinocchio as pin

from estimation.kalman import GRAVITY_WORLD, KalmanConfig, LinearKalmanFilter
from robots.model import Robot
from robots.plant import Plant, RobotState
from robots.sensors import SensorModel, SensorReading, Sensors, sample_batch, sample_period

__all__ = ["EstimatedStateSource", "EstimatorCounters", "StateEstimator"]

if TYPE_CHECKING:
    from estimation.batched import BatchedStateEstimator, EstimatorSlot


@dataclass
class EstimatorCounters:
    """What the estimator refused or left out (all counts)."""

    readings: int = 0
    rejected_readings: int = 0  # a NaN/inf reading: prediction only
    gated_points: int = 0  # stance-point measurements left out by the innovation gate
    forced_updates: int = 0  # updates that took every point after a run of gated samples


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis of (..., 3) arrays (np.cross's axis handling costs more than the product)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _quat_to_R(quat_wxyz: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, float))
    return R.reshape(3, 3)


def state_from_reading(
    t: float,
    r: SensorReading,
    R: np.ndarray,
    p_world: np.ndarray,
    v_world: np.ndarray,
    n_points: int,
    command: np.ndarray,
) -> RobotState:
    """A :class:`RobotState` at controller time ``t`` [s] from a sensor reading ``r``, the base rotation
    ``R`` (3, 3) (world <- base) and the filter's base position / velocity (3,) [m, m/s] in the world
    frame; ``n_points`` contact points (their force vectors are not measured: zeros (n_points, 3))."""
    w_body = r.gyro_body.copy()
    return RobotState(
        t=float(t),
        p_base_world=p_world,
        quat_base_wxyz=np.asarray(r.quat_imu_wxyz, float).copy(),
        R_world_base=R,
        v_base_world=v_world,
        w_base_world=R @ w_body,
        v_base_body=R.T @ v_world,
        w_base_body=w_body,
        gravity_body=-R[2, :].copy(),
        q_joints=r.q_joints.copy(),
        qd_joints=r.qd_joints.copy(),
        foot_contact=r.foot_contact.copy(),
        point_contact=r.point_contact.copy(),
        # Per-point force vectors are not measured (a Go2 foot sensor gives one normal force).
        f_contact_world=np.zeros((n_points, 3)),
        command=np.asarray(command, float).copy(),
    )


class StateEstimator:
    """Sensor readings -> :class:`RobotState`.

    Args:
        robot: the robot (Pinocchio model for the kinematics, contact points, feet).
        sample_dt: time between readings [s] (the sensor period).
        config: the filter's noise levels.

    The contact points' height when standing on the floor (``robot.q_nominal``; the Go2's foot-ball
    radius, 0 for the G1's sole corners) is the filter's floor-height measurement.

    The filter estimates the IMU's position and velocity (the accelerometer measures the acceleration of
    that point, so no angular acceleration is needed to move it to the base; on the Go2 the IMU sits
    5 cm from the base origin, where a trot's ~10 rad/s^2 would be ~0.5 m/s^2); the base's follow
    from the rigid offset ``p_imu_base``.
    """

    def __init__(self, robot: Robot, sample_dt: float, config: KalmanConfig | None = None) -> None:
        self.robot = robot
        self.sample_dt = float(sample_dt)
        self.model = robot.model
        self.data = self.model.createData()  # our own: Robot.data is shared
        self.frame_ids = robot.contact_frame_ids
        nc = len(self.frame_ids)
        self.point_height_m = float(robot.contact_positions(robot.q_nominal)[:, 2].min())
        self.kf = LinearKalmanFilter(nc, self.point_height_m, config)
        self.counters = EstimatorCounters()
        self._q = pin.neutral(self.model)  # base at the origin, identity: kinematics in the base frame
        self._v = np.zeros(self.model.nv)
        imu_frame = self.model.getFrameId(robot.config.imu_link or robot.config.base_link)
        pin.framesForwardKinematics(self.model, self.data, self._q)
        #: (3,) IMU position in the base frame [m] (the IMU site sits at its link's origin, robots.model).
        self.p_imu_base = self.data.oMf[imu_frame].translation.copy()
        self._last: SensorReading | None = None
        self._a_world = np.zeros(3)

    def _kinematics(self, r: SensorReading, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(nc, 3) point positions relative to the IMU, world axes, and (nc, 3) the IMU velocity each
        stance point implies (world), from the measured joints, gyro and orientation."""
        q, v, m, d = self._q, self._v, self.model, self.data
        q[7:] = r.q_joints
        v[3:6] = r.gyro_body
        v[6:] = r.qd_joints
        pin.forwardKinematics(m, d, q, v)
        nc = len(self.frame_ids)
        p_rel_body = np.empty((nc, 3))
        v_pt_body = np.empty((nc, 3))
        w_pt_body = np.empty((nc, 3))
        for i, f in enumerate(self.frame_ids):
            pin.updateFramePlacement(m, d, f)
            p_rel_body[i] = d.oMf[f].translation
            vel = pin.getFrameVelocity(m, d, f, pin.LOCAL_WORLD_ALIGNED)
            v_pt_body[i] = vel.linear
            w_pt_body[i] = vel.angular
        p_rel_body -= self.p_imu_base
        # The material point touching the floor: the contact frame minus the point height along world z
        # (a ball foot rolls: its centre moves with w_foot x (h e_z) while the touching point stays).
        v_pt_body += _cross(w_pt_body, -self.point_height_m * R[2, :])
        # The touching point is still: v_imu = -R (v_point_rel_base - w x r_imu).
        v_pt_body -= _cross(r.gyro_body, self.p_imu_base)
        return p_rel_body @ R.T, -(v_pt_body @ R.T)

    def reset(self, reading: SensorReading, p_base_xy_world: np.ndarray | None = None) -> None:
        """Start from a first (finite) reading; the world frame's horizontal origin is given by the base's
        ``p_base_xy_world`` (2,) [m]; its height comes from the stance points on the floor."""
        if not reading.is_finite():
            raise ValueError("the first sensor reading is not finite")
        R = _quat_to_R(reading.quat_imu_wxyz)
        p_rel, _ = self._kinematics(reading, R)
        stance = reading.point_contact if reading.point_contact.any() else np.ones(len(p_rel), bool)
        z = float(np.mean(self.point_height_m - p_rel[stance, 2]))
        xy = np.zeros(2) if p_base_xy_world is None else np.asarray(p_base_xy_world, float)
        p_imu = np.array([xy[0], xy[1], z]) + R @ self.p_imu_base
        p_imu[2] = z
        self.kf.reset(p_imu, np.zeros(3), p_imu + p_rel)
        self._last = reading
        self._a_world = R @ reading.acc_body + GRAVITY_WORLD
        self.counters = EstimatorCounters()

    def update(self, reading: SensorReading) -> None:
        """One sensor sample: predict over the sample period, then correct with the stance points."""
        c, kf = self.counters, self.kf
        c.readings += 1
        if not reading.is_finite() or self._last is None:
            c.rejected_readings += 1
            stance = self._last.point_contact if self._last is not None else np.zeros(kf.n_points, bool)
            kf.predict(self._a_world, self.sample_dt, stance)
            return
        R = _quat_to_R(reading.quat_imu_wxyz)
        self._a_world = R @ reading.acc_body + GRAVITY_WORLD
        stance = np.asarray(reading.point_contact, bool)
        kf.predict(self._a_world, self.sample_dt, stance)
        p_rel, v_meas = self._kinematics(reading, R)
        kf.update(stance, p_rel, v_meas)
        c.gated_points, c.forced_updates = kf.gated_points, kf.forced_updates
        self._last = reading

    def base_position_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) base position [m] and (3,) base velocity [m/s], world frame, from the filter's IMU point."""
        r = self._last
        R = _quat_to_R(r.quat_imu_wxyz)
        p = self.kf.p_world - R @ self.p_imu_base
        v = self.kf.v_world - R @ _cross(r.gyro_body, self.p_imu_base)
        return p, v

    def state(self, t: float, command: np.ndarray) -> RobotState:
        """The estimate as a :class:`RobotState` at controller time ``t`` [s] (from the last good reading)."""
        r = self._last
        if r is None:
            raise RuntimeError("StateEstimator.state before reset")
        p_world, v_world = self.base_position_velocity()
        return state_from_reading(t, r, _quat_to_R(r.quat_imu_wxyz), p_world, v_world, len(self.frame_ids), command)


class EstimatedStateSource:
    """A :class:`robots.sim.StateSource`: the controller reads a state estimator on :class:`Sensors`.

    Args:
        robot: the robot.
        sensor_model: the sensors' characteristics (:func:`robots.sensors.sensor_model`).
        rng: the sensor-noise source.
        config: the filter's noise levels.
        log_errors: keep the estimate-vs-truth error of every step for :meth:`metrics` (the RL
            environment, which needs no metrics, turns it off).

    The filter is the fast one (:class:`estimation.batched.BatchedStateEstimator`, bit for bit the
    :class:`StateEstimator`): a batch of one robot of its own, or robot ``i`` of a batch shared with
    other sources (:meth:`share`: the RL environments of a vec-env worker), whose owner then steps
    every source's reading together (:meth:`take_reading`).

    After a run, :meth:`metrics` gives ``estimator_vel_rmse`` (RMS of the base-velocity error, world
    frame, over every physics step after ``skip_s``) and ``estimator_drift_per_m`` (horizontal position
    error at the end, minus at the start, per metre travelled; None below 0.2 m travelled).
    """

    def __init__(
        self,
        robot: Robot,
        sensor_model: SensorModel,
        rng: np.random.Generator,
        config: KalmanConfig | None = None,
        log_errors: bool = True,
    ) -> None:
        self.robot, self.sensor_model, self.rng = robot, sensor_model, rng
        self.config = config
        self.log_errors = log_errors
        self.sensors: Sensors | None = None
        #: This source's robot in the filter batch (``base_position_velocity()``, ``state()``, ``counters``).
        self.estimator: EstimatorSlot | None = None
        self._batch: BatchedStateEstimator | None = None
        self._slot = 0
        #: Whether :meth:`step` leaves the filter update to the batch's owner (:meth:`share`).
        self.deferred = False
        self._pending: Plant | None = None  # shared: the plant whose sensors have a sample due

    #: The scenario's observation noise (``Perturbations.obs_noise``) goes into the raw sensors here
    #: (:class:`robots.sensors.Sensors`), not on the estimated state: the simulator adds none on top.
    noise_in_sensors = True

    def share(self, batch: BatchedStateEstimator, i: int) -> None:
        """Be robot ``i`` of ``batch`` (same robot, sensor period and filter config): :meth:`step`
        then only samples the sensors and keeps the reading for :meth:`take_reading`; the batch's owner
        samples and updates every source together (:meth:`update_batch`). No error log (``log_errors`` must
        be off)."""
        if self.log_errors:
            raise ValueError("a shared estimator keeps no error log: construct the source with log_errors=False")
        period = sample_period(self.sensor_model, self.robot.dt)
        if batch.robot is not self.robot or abs(batch.sample_dt - period) > 1e-12:
            raise ValueError("the shared estimator batch is for another robot or sensor period")
        self._batch, self._slot, self.deferred = batch, int(i), True

    @property
    def has_reading(self) -> bool:
        """Shared: whether the last :meth:`step` left a sensor sample due that :meth:`update_batch` has
        not taken yet."""
        return self._pending is not None

    def update_alone(self) -> None:
        """Shared: take this robot's due sample and update its filter on its own (the other robots of the
        batch get none), for a caller that steps one environment."""
        plant, self._pending = self._pending, None
        if plant is not None:
            reading = self.sensors.push(self.sensors.sample(plant.data))
            if reading is not None:
                self.estimator.update(reading)

    @staticmethod
    def update_batch(sources: list[EstimatedStateSource], batch: BatchedStateEstimator) -> None:
        """Shared sources of ``batch`` with a sample due (:attr:`has_reading`): sample their sensors together
        (:func:`robots.sensors.sample_batch`), put the samples through each one's delay line and update
        the batch with the readings released (each source's as its own :meth:`step` would)."""
        due = [s for s in sources if s._pending is not None]
        if not due:
            return
        sampled = sample_batch([s.sensors for s in due], [s._pending.data for s in due])
        released: list[SensorReading | None] = [None] * batch.n
        for s, reading in zip(due, sampled.readings, strict=True):
            s._pending = None
            released[s._slot] = s.sensors.push(reading)
        # The released readings are this sample's (no delay) or, behind a one-sample delay (the default
        # sensor model), the previous call's: then the batch reads their stacked rows instead of
        # stacking the readings again (identity-checked per robot; anything else is stacked anew).
        stacked = None
        for candidate in (sampled, batch.previous_sample):
            if candidate is not None and len(candidate.readings) == len(due):
                if all(released[s._slot] is r for s, r in zip(due, candidate.readings, strict=True)):
                    stacked = candidate
                    break
        batch.previous_sample = sampled
        if stacked is None:
            batch.update(released)
            return
        slots = [s._slot for s in due]
        order = None if slots == sorted(slots) else np.argsort(slots)
        batch.update(released, stacked=stacked, rows=order)

    def reset(self, plant: Plant) -> None:
        """New sensors on ``plant``'s model (its name maps, its perturbations' ``obs_noise`` on the raw
        channels), the filter initialised from a first reading at the plant's state."""
        self.sensors = Sensors(
            self.robot,
            plant.model,
            self.sensor_model,
            self.rng,
            plant_model=plant.plant_model,
            obs_noise=plant.perturbations.obs_noise,
        )
        from estimation.batched import BatchedStateEstimator, EstimatorSlot  # it imports this module

        b = self._batch
        if b is None or b.sample_dt != self.sensors.sample_dt:
            b = self._batch = BatchedStateEstimator(self.robot, 1, self.sensors.sample_dt, self.config)
            self._slot = 0
        self.estimator = EstimatorSlot(b, self._slot)
        self.estimator.reset(self.sensors.sample(plant.data), plant.data.qpos[:2].copy())
        self._pending = None
        self._t: list[float] = []
        self._v_err: list[np.ndarray] = []
        self._p_err0 = self.estimator.base_position_velocity()[0][:2] - plant.data.qpos[:2]
        self._p_true_prev = plant.data.qpos[:2].copy()
        self._distance = 0.0

    def step(self, plant: Plant) -> None:
        """After a physics step: a sensor sample when due, the filter update (or, shared, the reading kept
        for the batch), the error log."""
        if self.deferred:
            if self.sensors.tick():
                self._pending = plant  # sampled by update_batch, with the other sources'
            return
        reading = self.sensors.step(plant.data)
        if reading is not None:
            self.estimator.update(reading)
        if not self.log_errors:
            return
        d = plant.data
        p_est, v_est = self.estimator.base_position_velocity()
        self._t.append(float(d.time))
        self._v_err.append(v_est - d.qvel[:3])
        self._distance += float(np.linalg.norm(d.qpos[:2] - self._p_true_prev))
        self._p_true_prev = d.qpos[:2].copy()
        self._p_err = p_est[:2] - d.qpos[:2]

    def state(self, truth: RobotState) -> RobotState:
        """The estimated state at ``truth``'s time, with ``truth``'s command."""
        return self.estimator.state(truth.t, truth.command)

    def state_at(self, t: float, command: np.ndarray) -> RobotState:
        """The estimated state at time ``t`` [s] with ``command`` (3,): :meth:`state` of a true state with
        that time and command, without the true state."""
        return self.estimator.state(t, command)

    def metrics(self, skip_s: float = 0.5, min_distance_m: float = 0.2) -> dict[str, float | None]:
        """``estimator_vel_rmse`` [m/s] and ``estimator_drift_per_m`` [m/m] of the run so far."""
        if not self._t:
            return {"estimator_vel_rmse": None, "estimator_drift_per_m": None}
        t = np.asarray(self._t)
        err = np.asarray(self._v_err)
        mask = t >= t[0] + min(skip_s, 0.5 * (t[-1] - t[0]))
        rmse = float(np.sqrt(np.mean(np.sum(err[mask] ** 2, axis=1))))
        drift = None
        if self._distance >= min_distance_m:
            drift = float(np.linalg.norm(self._p_err - self._p_err0) / self._distance)
        return {"estimator_vel_rmse": rmse, "estimator_drift_per_m": drift}

    def info(self) -> dict[str, int]:
        """The estimator's counters (readings, rejected readings, gated points, forced updates)."""
        c = self.estimator.counters if self.estimator is not None else EstimatorCounters()
        return dict(vars(c))
