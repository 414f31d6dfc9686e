"""Linear Kalman filter on body position, velocity, accelerometer bias and contact-point positions (MIT
Cheetah style, plus the bias).

State ``x = [p_world (3), v_world (3), b_acc_world (3), p_point_world (3 nc)]`` of one point of the base
(the estimator tracks the IMU: the accelerometer measures that point's acceleration); the accelerometer
bias ``b_acc_world`` only with ``KalmanConfig.acc_bias`` (default; MIT's filter has none). Go2: 4 feet,
21 states (18 without the bias); G1: 8 sole corners, 33. Following Cheetah-Software's
``LinearKFPositionVelocityEstimator`` and legged_control's ``LinearKalmanFilter`` (Flayols et al. 2017):

* prediction: constant acceleration over the sample, ``a_world = R a_imu + g - b_acc_world`` (the
  accelerometer's specific force rotated to the world, gravity added back), points and bias constant;
* process noise: white acceleration on p and v, a small random walk on stance points (slip) and a
  large one on swing points (they are free until their next touchdown re-anchors them);
* measurement, per stance point ``i``: its position relative to the base
  ``p_i - p = R r_i(q)`` (forward kinematics of the measured joints, IMU orientation), the base
  velocity ``v = -R (J_i(q) qd + w x r_i)`` (the point does not move), and its height on the flat
  floor ``p_i,z = h`` (``h`` = the point's height when standing: the foot-ball radius of the Go2);
* gating: a stance point whose innovation has a squared Mahalanobis distance (its own 7-row block)
  above the ``gate_probability`` chi-square quantile is left out of the update (a slipping foot, an
  impact); counted. If every stance point is left out for ``max_gated_samples`` samples in a row, the
  next update takes them all (so a real, large change cannot lock the filter out).

Units: SI throughout; noise densities are continuous-time (``sigma * sqrt(dt)`` per sample of length dt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.stats import chi2

__all__ = ["GRAVITY_WORLD", "KalmanConfig", "LinearKalmanFilter"]

#: (3,) gravity acceleration in the world frame [m/s^2].
GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])

#: Measurement rows per stance point: position (3), velocity (3), height (1).
_ROWS = 7


@dataclass(frozen=True)
class KalmanConfig:
    """Noise levels of the filter (MIT / legged_control defaults where they exist).

    Attributes:
        process_pos: white noise on the base position [m/sqrt(s)].
        process_vel: white acceleration noise on the base velocity [m/s/sqrt(s)] (accelerometer noise plus
            what the model leaves out: the accelerometer bias). 0.01 (MIT Cheetah-Software's
            imu_process_noise_velocity is 0.02): the IMU integrates the velocity to a few mm/s over 3 s
            here, the kinematic velocity of a stance foot is the noisy part (0.04-0.09 m/s RMS: soft
            contacts, impacts, slip). Measured, realistic sensors: 0.5 doubled the Go2 trot's velocity
            error; 0.02 -> 0.01 took the G1 walk's vx RMSE from 0.060 to 0.035 m/s (10 s, truth 0.029),
            the Go2 trot's unchanged.
        process_point_stance: random walk of a stance point [m/sqrt(s)] (rolling, slip). 0.2, not
            MIT's small value: MuJoCo's feet slip (README's ``foot_slip``, ~0.05 m/s on a Go2 trot), and
            tightly held stance points drag the base position with them: 6 s at 0.5 m/s (Go2) / 0.3 m/s
            (G1), realistic sensors: 0.01 drifted 5.2 % / 2.0 % of the distance, 0.2 0.7 % / 0.7 %, with the
            same velocity error.
        process_point_swing: random walk of a swing point [m/sqrt(s)] (large: a swing foot is free).
        meas_pos: std of the kinematic position of a point [m] (legged_control: 0.005).
        meas_vel: std of the kinematic base velocity from one point [m/s] (legged_control: 0.1).
        meas_height: std of a stance point's height on the floor [m] (legged_control: 0.01).
        init_pos_std / init_vel_std: initial standard deviations [m], [m/s].
        gate_probability: chi-square quantile of the per-point innovation gate (1: no gating).
        max_gated_samples: consecutive samples with every stance point gated before all are taken.
        acc_bias: also estimate the accelerometer bias (3 more states, world axes, a random walk of
            ``process_acc_bias`` [m/s^2/sqrt(s)] from ``init_acc_bias_std`` [m/s^2]); the kinematic
            velocity makes it observable. Not in MIT's filter. With the realistic sensors the G1 walk's
            vx RMSE went from 0.075 to 0.045 m/s (10 s, truth 0.029), the Go2 trot's unchanged.
    """

    process_pos: float = 0.02
    process_vel: float = 0.01
    process_point_stance: float = 0.2
    process_point_swing: float = 2.0
    meas_pos: float = 0.005
    meas_vel: float = 0.1
    meas_height: float = 0.01
    init_pos_std: float = 0.01
    init_vel_std: float = 0.1
    gate_probability: float = 0.9999
    max_gated_samples: int = 10
    acc_bias: bool = True
    process_acc_bias: float = 0.01
    init_acc_bias_std: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"KalmanConfig.{f.name} must be a finite positive number, got {v!r}")
        if self.gate_probability > 1.0:
            raise ValueError(f"KalmanConfig.gate_probability must be in (0, 1], got {self.gate_probability}")

    @property
    def gate_threshold(self) -> float:
        """Squared Mahalanobis distance above which a point's 7-row innovation is rejected."""
        return math.inf if self.gate_probability >= 1.0 else float(chi2.ppf(self.gate_probability, _ROWS))


class LinearKalmanFilter:
    """The filter itself: :meth:`predict` with the world acceleration, :meth:`update` with kinematics.

    Args:
        n_points: contact points carried in the state.
        point_height_m: height of a stance point above the floor [m] (the height measurement).
        config: noise levels.

    Attributes:
        x: (6 [+ 3 bias] + 3 n_points,) state; P: its covariance. o: index of the first point state.
        gated_points: point measurements left out by the gate so far; forced_updates: updates that took
            every point after ``max_gated_samples`` gated samples.
        last_nis: squared Mahalanobis distance of the last accepted innovation (NaN if none), and
            last_dof its number of rows (normalised innovation squared, for consistency checks);
            last_innovation / last_innovation_cov: that innovation (last_dof,) and its covariance.
    """

    def __init__(self, n_points: int, point_height_m: float = 0.0, config: KalmanConfig | None = None) -> None:
        self.n_points = int(n_points)
        self.config = config or KalmanConfig()
        #: Index of the first contact-point state (after p, v and, if estimated, the accelerometer bias).
        self.o = 9 if self.config.acc_bias else 6
        self.n = self.o + 3 * self.n_points
        self.point_height_m = float(point_height_m)
        self._gate = self.config.gate_threshold
        self.x = np.zeros(self.n)
        self.P = np.eye(self.n)
        self.gated_points = 0
        self.forced_updates = 0
        self._gated_run = 0
        self.last_nis = math.nan
        self.last_dof = 0
        self.last_innovation = np.zeros(0)
        self.last_innovation_cov = np.zeros((0, 0))

    # ------------------------------------------------------------------ views
    @property
    def p_world(self) -> np.ndarray:
        """(3,) position of the tracked point [m], world frame."""
        return self.x[0:3]

    @property
    def v_world(self) -> np.ndarray:
        """(3,) velocity of the tracked point [m/s], world frame."""
        return self.x[3:6]

    @property
    def p_points_world(self) -> np.ndarray:
        """(n_points, 3) point positions [m]."""
        return self.x[self.o :].reshape(self.n_points, 3)

    @property
    def acc_bias_world(self) -> np.ndarray:
        """(3,) estimated accelerometer bias, world axes [m/s^2] (zeros when not estimated)."""
        return self.x[6:9] if self.config.acc_bias else np.zeros(3)

    # ------------------------------------------------------------------ filter
    def reset(self, p_world: np.ndarray, v_world: np.ndarray, p_points_world: np.ndarray) -> None:
        """Start from a position/velocity and point positions (n_points, 3), with the initial covariances."""
        c = self.config
        bias = [np.zeros(3)] if c.acc_bias else []
        self.x = np.concatenate([p_world, v_world, *bias, np.asarray(p_points_world, float).reshape(-1)])
        bias_var = [np.full(3, c.init_acc_bias_std**2)] if c.acc_bias else []
        diag = np.concatenate(
            [np.full(3, c.init_pos_std**2), np.full(3, c.init_vel_std**2), *bias_var]
            + [np.full(3 * self.n_points, c.meas_pos**2)]
        )
        self.P = np.diag(diag)
        self._gated_run = 0

    def predict(self, a_world: np.ndarray, dt: float, stance: np.ndarray) -> None:
        """Propagate over ``dt`` [s] with the base acceleration ``a_world`` (3,) [m/s^2] (gravity included);
        ``stance`` (n_points,) bool chooses each point's process noise."""
        c, x = self.config, self.x
        a = a_world - x[6:9] if c.acc_bias else a_world
        x[0:3] += x[3:6] * dt + 0.5 * dt * dt * a
        x[3:6] += a * dt
        P = self.P
        if c.acc_bias:
            F = np.eye(self.n)
            F[0:3, 3:6] = dt * np.eye(3)
            F[0:3, 6:9] = -0.5 * dt * dt * np.eye(3)
            F[3:6, 6:9] = -dt * np.eye(3)
            P = self.P = F @ P @ F.T
        else:
            # F = [[I, dt I, 0], [0, I, 0], [0, 0, I]]: only the p-rows and p-columns change.
            P[0:3, :] += dt * P[3:6, :]
            P[:, 0:3] += dt * P[:, 3:6]
        q = np.empty(self.n)
        q[0:3] = c.process_pos**2 * dt
        q[3:6] = c.process_vel**2 * dt
        if c.acc_bias:
            q[6:9] = c.process_acc_bias**2 * dt
        point_q = np.where(np.asarray(stance, bool), c.process_point_stance**2, c.process_point_swing**2) * dt
        q[self.o :] = np.repeat(point_q, 3)
        P[np.diag_indices(self.n)] += q

    def update(
        self,
        stance: np.ndarray,
        p_rel_world: np.ndarray,
        v_base_meas_world: np.ndarray,
        height_world: np.ndarray | None = None,
    ) -> tuple[int, int]:
        """Correct with the stance points' kinematics.

        Args:
            stance: (n_points,) bool, the points that count.
            p_rel_world: (n_points, 3) point position relative to the tracked point, world axes [m] (``R r_i``).
            v_base_meas_world: (n_points, 3) velocity of the tracked point that each point's kinematics
                implies [m/s].
            height_world: (n_points,) floor height under each point [m] (default: ``point_height_m``,
                a flat floor).

        Returns:
            (points used, points gated).
        """
        idx = np.flatnonzero(np.asarray(stance, bool))
        if idx.size == 0:
            return 0, 0
        heights = np.full(self.n_points, self.point_height_m) if height_world is None else height_world
        H, z, r = self._rows(idx, p_rel_world, v_base_meas_world, heights)
        y = z - H @ self.x
        S = H @ self.P @ H.T + np.diag(r)
        keep = np.ones(idx.size, dtype=bool)
        if math.isfinite(self._gate):
            # Each point's own 7-row block of S, all points in one batched solve.
            k = idx.size
            blocks = S.reshape(k, _ROWS, k, _ROWS)[np.arange(k), :, np.arange(k), :]  # (k, 7, 7)
            yk = y.reshape(k, _ROWS)
            keep = np.einsum("ki,ki->k", yk, np.linalg.solve(blocks, yk[..., None])[..., 0]) <= self._gate
        n_gated = int((~keep).sum())
        if not keep.any():
            self._gated_run += 1
            if self._gated_run <= self.config.max_gated_samples:
                self.gated_points += n_gated
                self.last_nis, self.last_dof = math.nan, 0
                return 0, n_gated
            self.forced_updates += 1
            keep[:] = True
            n_gated = 0
        self.gated_points += n_gated
        self._gated_run = 0
        if n_gated:
            rows = np.concatenate([np.arange(_ROWS * k, _ROWS * (k + 1)) for k in np.flatnonzero(keep)])
            H, y, r, S = H[rows], y[rows], r[rows], S[np.ix_(rows, rows)]
        PHt = self.P @ H.T
        # One solve for the gain and the innovation's NIS: S^-1 [H P, y].
        sol = np.linalg.solve(S, np.column_stack([PHt.T, y]))
        K = sol[:, :-1].T
        self.last_nis = float(y @ sol[:, -1])
        self.last_dof = y.size
        self.last_innovation, self.last_innovation_cov = y, S
        self.x = self.x + K @ y
        # Joseph form: stays symmetric positive definite with the gated, badly scaled rows.
        IKH = np.eye(self.n) - K @ H
        self.P = IKH @ self.P @ IKH.T + (K * r) @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        return int(keep.sum()), n_gated

    def _rows(
        self, idx: np.ndarray, p_rel_world: np.ndarray, v_base_meas_world: np.ndarray, heights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H (7k, n), z (7k,), measurement variances r (7k,) of the points ``idx`` (7 rows each)."""
        c, k = self.config, idx.size
        H = np.zeros((_ROWS * k, self.n))
        z = np.empty(_ROWS * k)
        r = np.empty(_ROWS * k)
        eye = np.eye(3)
        for j, i in enumerate(idx):
            o, col = _ROWS * j, self.o + 3 * i
            H[o : o + 3, 0:3] = -eye  # p_i - p
            H[o : o + 3, col : col + 3] = eye
            H[o + 3 : o + 6, 3:6] = eye  # v
            H[o + 6, col + 2] = 1.0  # p_i,z
            z[o : o + 3] = p_rel_world[i]
            z[o + 3 : o + 6] = v_base_meas_world[i]
            z[o + 6] = heights[i]
            r[o : o + 3] = c.meas_pos**2
            r[o + 3 : o + 6] = c.meas_vel**2
            r[o + 6] = c.meas_height**2
        return H, z, r
