"""The robot's sensors read directly, once per policy step, with no state estimator (``EnvCfg.estimator``).

A ``pure_rl`` policy that observes only what the robot measures (IMU angular velocity and orientation,
hence gravity; joint encoders; last actions; the command) needs no base position or linear velocity, so
it needs no state estimator. The estimated-state path (:class:`estimation.EstimatedStateSource`) samples
the sensors at their rate (Go2: 500 Hz, every physics step) and runs the Kalman filter on every sample:
about half of a ``pure_rl`` environment's CPU (``benchmarks/env_throughput.py``), all of it spent on a
base velocity that no policy term reads.

:class:`SensorStateSource` gives the policy the reading it would get on that path at the end of a policy
step -- the sample taken ``delay`` before the policy reads -- but takes only that sample: once per policy
step, at the physics step ``round(delay_s / dt)`` before the step's end. Its sensor model is the robot's,
re-rated to the policy rate so that each sample has the sensor rate's statistics:

* white noise: a density ``sigma`` [unit/sqrt(Hz)] at ``f`` Hz gives a per-sample std of
  ``sigma * sqrt(f)``; re-rated to ``f_p`` with ``sigma * sqrt(f / f_p)``, the per-sample std is the same;
* bias random walks: the increment over one policy period ``T`` is ``sigma_b * sqrt(T)``, the sum of the
  ``T f`` sensor-rate increments (the same walk, drawn in one increment);
* the per-sample noises (orientation, joint velocity, foot force, the scenario's ``obs_noise``), the
  encoder quantisation and the yaw drift do not depend on the rate.

What the filter would give (base position and linear velocity, their world/body forms) is NaN in the
state this source builds: nothing may read them (``EnvCfg`` refuses ``lin_vel_estimated`` with it, the
environment refuses it outside ``pure_rl``, where the classical base reads them).
"""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np

from estimation.estimator import state_from_reading
from robots import Robot
from robots.plant import Plant, RobotState
from robots.sensors import SensorModel, SensorReading, Sensors, sample_period

__all__ = ["SensorStateSource", "policy_rate_sensor_model"]


def policy_rate_sensor_model(model: SensorModel, physics_dt: float, policy_dt: float) -> SensorModel:
    """``model`` sampled once per ``policy_dt`` [s] with the per-sample statistics it has at its own rate
    (white-noise densities times ``sqrt(f_sensor / f_policy)``; see the module docstring).

    ``f_sensor`` is the rate the sensors really sample at on ``physics_dt`` (:func:`robots.sensors.sample_period`).
    """
    f_sensor = 1.0 / sample_period(model, physics_dt)
    f_policy = 1.0 / policy_dt
    k = math.sqrt(f_sensor / f_policy)
    return replace(
        model,
        rate_hz=f_policy,
        gyro_noise_density=model.gyro_noise_density * k,
        acc_noise_density=model.acc_noise_density * k,
    )


class SensorStateSource:
    """A state source for the RL environment: the sensors' reading, once per policy step, no filter.

    It has :class:`estimation.EstimatedStateSource`'s interface as :class:`rl_residual.core.ResidualEnvCore`
    uses it (``rng``, ``reset``, ``step`` after every physics step, ``state``, ``state_at``; never deferred).

    Args:
        robot: the robot (physics timestep ``robot.dt``).
        sensor_model: the robot's sensor model at its own rate (:func:`robots.sensors.sensor_model`).
        rng: the sensor-noise source (the environment replaces it per episode before :meth:`reset`).
        decimation: physics steps per policy step.

    Raises:
        ValueError: the sensor delay is a policy step or longer (the reading would belong to an earlier
            policy step; no preset has such a delay).
    """

    #: No batch to share: :meth:`step` samples on its own (the vec env batches only estimators).
    deferred = False
    #: Never a sample left for a batch owner to take.
    has_reading = False
    #: As on the estimated path: the episode's ``obs_noise`` is in the raw sensors.
    noise_in_sensors = True

    def __init__(self, robot: Robot, sensor_model: SensorModel, rng: np.random.Generator, decimation: int) -> None:
        self.robot, self.rng, self.decimation = robot, rng, int(decimation)
        policy_dt = self.decimation * robot.dt
        #: The sensor model re-rated to one sample per policy step.
        self.sensor_model = policy_rate_sensor_model(sensor_model, robot.dt, policy_dt)
        #: Physics steps between the sample and the end of its policy step (the sensors' delay).
        self.delay_steps = int(round(sensor_model.delay_s / robot.dt))
        if self.delay_steps >= self.decimation:
            raise ValueError(f"sensor delay {sensor_model.delay_s} s is not shorter than the policy step {policy_dt} s")
        # The physics step (counted from 1 in each policy step, mod decimation) after which the sample is taken.
        self._sample_phase = (self.decimation - self.delay_steps) % self.decimation
        self.sensors: Sensors | None = None
        #: The latest reading (the one the policy reads); None before :meth:`reset`.
        self.reading: SensorReading | None = None
        #: Samples taken since construction (one per reset and one per policy step).
        self.samples = 0
        self._steps = 0
        self._n_points = len(robot.contact_names)
        self._nan3 = np.full(3, np.nan)

    def reset(self, plant: Plant) -> None:
        """New sensors on ``plant``'s model (its perturbations' ``obs_noise`` on the raw channels) and a
        first reading at the plant's state (as the estimator's initial sample)."""
        self.sensors = Sensors(
            self.robot,
            plant.model,
            self.sensor_model,
            self.rng,
            plant_model=plant.plant_model,
            obs_noise=plant.perturbations.obs_noise,
        )
        self.reading = self.sensors.sample(plant.data)
        self.samples += 1
        self._steps = 0

    def step(self, plant: Plant) -> None:
        """After a physics step: the policy step's sample when this is its physics step."""
        self._steps += 1
        if self._steps % self.decimation == self._sample_phase:
            self.reading = self.sensors.sample(plant.data)
            self.samples += 1

    def state(self, truth: RobotState) -> RobotState:
        """The measured state at ``truth``'s time, with ``truth``'s command."""
        return self.state_at(truth.t, truth.command)

    def state_at(self, t: float, command: np.ndarray) -> RobotState:
        """The measured state at time ``t`` [s] with ``command`` (3,): orientation, angular velocity and
        gravity from the IMU reading, joints from the encoders, contact flags; base position and linear
        velocity NaN (not measured)."""
        r = self.reading
        if r is None:
            raise RuntimeError("SensorStateSource.state before reset")
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, np.asarray(r.quat_imu_wxyz, float))
        return state_from_reading(t, r, R.reshape(3, 3), self._nan3.copy(), self._nan3.copy(), self._n_points, command)
