"""State estimation on a robot's sensors (imports ``robots`` only).

* :class:`LinearKalmanFilter` / :class:`KalmanConfig`: base position and velocity and contact-point
  positions from IMU acceleration and stance-leg kinematics (MIT Cheetah / legged_control style).
* :class:`StateEstimator`: sensor readings (:mod:`robots.sensors`) -> the :class:`robots.plant.RobotState`
  every controller reads.
* :class:`EstimatedStateSource`: the :class:`robots.sim.StateSource` hook (``hwbc run --state estimated``).
* :mod:`estimation.batched`: :class:`~estimation.batched.BatchedStateEstimator`, the fast path: N robots'
  filters as arrays (an exact path bit for bit :class:`StateEstimator`, used for one robot by
  :class:`EstimatedStateSource`; a fixed-shape path equal to rounding, used for a vec-env worker's envs).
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
