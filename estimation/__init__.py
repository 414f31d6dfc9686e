"""State estimation on a robot's sensors (imports ``robots`` only).

* :class:`LinearKalmanFilter` / :class:`KalmanConfig`: base position and velocity and contact-point
  positions from IMU acceleration and stance-leg kinematics (MIT Cheetah / legged_control style).
* :class:`StateEstimator`: sensor readings (:mod:`robots.sensors`) -> the :class:`robots.plant.RobotState`
  every controller reads.
* :class:`EstimatedStateSource`: the :class:`robots.sim.StateSource` hook (``hwbc run --state estimated``).
"""

from estimation.estimator import EstimatedStateSource, EstimatorCounters, StateEstimator
from estimation.kalman import GRAVITY_WORLD, KalmanConfig, LinearKalmanFilter

__all__ = [
    "GRAVITY_WORLD",
    "EstimatedStateSource",
    "EstimatorCounters",
    "KalmanConfig",
    "LinearKalmanFilter",
    "StateEstimator",
]
