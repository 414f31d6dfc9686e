"""The state estimator of N robots stepped together: the fast path of :class:`~estimation.StateEstimator`.

:class:`BatchedStateEstimator` holds N copies of :class:`~estimation.estimator.StateEstimator` +
:class:`~estimation.kalman.LinearKalmanFilter` as arrays with a leading batch dimension (``x`` (N, n),
``P`` (N, n, n)) and updates every robot that has a reading in one pass: the sensor readings are per
robot, the leg kinematics per robot through Pinocchio (exact path) or for the whole batch in numpy
(:class:`estimation.leg_kinematics.BatchedPointKinematics`, fast path), the Kalman predict and update
are numpy calls on the whole batch. Two update paths (``tests/test_estimation_batched.py`` checks both
against one ``StateEstimator`` per robot, fed the same readings, over closed-loop episodes):

* ``exact=True``: **bit for bit** what N ``StateEstimator``s compute: every matrix product is the same
  BLAS call on the same operands, slice by slice (``np.matmul`` on stacks calls ``gemm``/``gemv`` per
  matrix with the inner strides of the 2-D case), every elementwise operation the same expression. The
  single filter's shapes depend on how many points are in stance and kept by the gate, so the robots
  are grouped by those counts. :class:`~estimation.EstimatedStateSource` uses it for its one robot
  (``hwbc run``/``compare``: their results are unchanged).
* ``exact=False`` (the RL environments of a vec-env worker, :mod:`rl_residual.vec_env`): fixed shapes
  whatever the stance and gating pattern (:meth:`BatchedStateEstimator._update_masked`), the same
  posterior to rounding (~1e-14 over an episode), a few dozen numpy calls for the whole batch.

Where the single filter builds ``H`` from a loop per point, the batch takes rows of the constant full
measurement matrix (all points; the filter is linear and ``H`` depends on nothing but which points
count), which is the same matrix.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv as _dposv

from estimation.estimator import EstimatorCounters, _cross, state_from_reading
from estimation.kalman import _ROWS, GRAVITY_WORLD, KalmanConfig
from estimation.leg_kinematics import BatchedPointKinematics
from robots.model import Robot
from robots.plant import RobotState
from robots.sensors import SensorBatch, SensorReading

__all__ = ["BatchedStateEstimator", "EstimatorSlot"]


def _quat_to_R(quat_wxyz: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, quat_wxyz)
    return R.reshape(3, 3)


def _spd_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(g, m, r) solutions of the symmetric positive definite systems ``A[j] X = B[j]`` ((g, m, m), (g, m, r)):
    LAPACK's Cholesky solve per matrix (``dposv``); LU (``np.linalg.solve``) where one is not positive
    definite to rounding."""
    out = np.empty(B.shape)
    for j in range(A.shape[0]):
        _, x, info = _dposv(A[j], B[j], lower=1)
        out[j] = x if info == 0 else np.linalg.solve(A[j], B[j])
    return out


class BatchedStateEstimator:
    """N state estimators of one robot model, as arrays.

    Args:
        robot: the robot (Pinocchio model, contact points, IMU link).
        n: number of robots in the batch.
        sample_dt: time between readings [s] (the sensor period, the same for all).
        config: the filter's noise levels (the same for all).

    Attributes:
        x: (n, n_state) filter states ``[p_imu_world, v_imu_world, b_acc_world, p_points_world]``
            (:class:`~estimation.kalman.LinearKalmanFilter`); P: (n, n_state, n_state) covariances.
        counters: per robot, :class:`~estimation.estimator.EstimatorCounters`.
        last_nis / last_dof: (n,) the last accepted innovation's squared Mahalanobis distance (NaN if
            none) and its rows, per robot.
    """

    def __init__(
        self, robot: Robot, n: int, sample_dt: float, config: KalmanConfig | None = None, exact: bool = True
    ) -> None:
        if n < 1:
            raise ValueError(f"a batch needs at least one robot, got n={n}")
        self.robot, self.n = robot, int(n)
        self.exact = bool(exact)
        self.sample_dt = float(sample_dt)
        self.config = c = config or KalmanConfig()
        self.model = robot.model
        self.data = self.model.createData()  # our own: Robot.data is shared
        self.frame_ids = list(robot.contact_frame_ids)
        self.n_points = nc = len(self.frame_ids)
        self.point_height_m = float(robot.contact_positions(robot.q_nominal)[:, 2].min())
        self._q = pin.neutral(self.model)  # base at the origin, identity: kinematics in the base frame
        self._v = np.zeros(self.model.nv)
        imu_frame = self.model.getFrameId(robot.config.imu_link or robot.config.base_link)
        pin.framesForwardKinematics(self.model, self.data, self._q)
        #: (3,) IMU position in the base frame [m].
        self.p_imu_base = self.data.oMf[imu_frame].translation.copy()
        self._w_imu_cross = None
        self._point_kinematics = BatchedPointKinematics(self.model, self.frame_ids)
        #: The fast path's leg kinematics: numpy over the batch (True) or Pinocchio per robot, as the
        #: exact path (``benchmarks/estimator_update.py`` compares the two).
        self.numpy_kinematics = True
        # (3, 9): row i is the skew matrix of the i-th unit vector ([b]x = b @ this, reshaped).
        self._skew_basis = np.array([pin.skew(e) for e in np.eye(3)]).reshape(3, 9)
        self._skew_p_imu = pin.skew(self.p_imu_base)
        # The filter's constants (LinearKalmanFilter's, for every robot).
        self.o = 9 if c.acc_bias else 6
        self.n_state = ns = self.o + 3 * nc
        self._gate = c.gate_threshold
        dt = self.sample_dt
        if c.acc_bias:
            F = np.eye(ns)
            F[0:3, 3:6] = dt * np.eye(3)
            F[0:3, 6:9] = -0.5 * dt * dt * np.eye(3)
            F[3:6, 6:9] = -dt * np.eye(3)
            self._F = F
            self._F_T = np.ascontiguousarray(F.T)
        self._q_base = np.empty(self.o)
        self._q_base[0:3] = c.process_pos**2 * dt
        self._q_base[3:6] = c.process_vel**2 * dt
        if c.acc_bias:
            self._q_base[6:9] = c.process_acc_bias**2 * dt
        # The measurement matrix of every point (7 rows each: p_i - p, v, p_i,z), and its variances.
        H = np.zeros((_ROWS * nc, ns))
        r = np.empty(_ROWS * nc)
        for i in range(nc):
            o, col = _ROWS * i, self.o + 3 * i
            H[o : o + 3, 0:3] = -np.eye(3)
            H[o : o + 3, col : col + 3] = np.eye(3)
            H[o + 3 : o + 6, 3:6] = np.eye(3)
            H[o + 6, col + 2] = 1.0
            r[o : o + 3] = c.meas_pos**2
            r[o + 3 : o + 6] = c.meas_vel**2
            r[o + 6] = c.meas_height**2
        self._H_full, self._r_full = H, r
        self._eye_rows = np.eye(_ROWS * nc, dtype=bool)
        # The fast path's rows: each point's position (3) and height (1), then the first point's
        # velocity rows (every point's are the same rows of H).
        per_point = [_ROWS * i + j for i in range(nc) for j in (0, 1, 2, 6)]
        self._collapsed_rows = np.array(per_point + [3, 4, 5])
        self._eye_c = np.eye(4 * nc + 3, dtype=bool)
        self._H_c = H[self._collapsed_rows]
        self._H_c_T = np.ascontiguousarray(self._H_c.T)
        # Point i's 7-row block (position, velocity, height) in the compact rows, and its place in the
        # block-diagonal (7 nc, 7 nc) matrix of the gate.
        v0 = 4 * nc
        self._block_rows = np.array([[4 * i, 4 * i + 1, 4 * i + 2, v0, v0 + 1, v0 + 2, 4 * i + 3] for i in range(nc)])
        self._r_block = np.diag(r[:_ROWS])  # (7, 7) one point's measurement variances
        self._eye = np.eye(ns)
        self._diag = np.diag_indices(ns)
        # Per robot.
        self.x = np.zeros((self.n, ns))
        self.P = np.tile(np.eye(ns), (self.n, 1, 1))
        self._gated_run = np.zeros(self.n, dtype=int)
        self.gated_points = np.zeros(self.n, dtype=int)
        self.forced_updates = np.zeros(self.n, dtype=int)
        self.last_nis = np.full(self.n, math.nan)
        self.last_dof = np.zeros(self.n, dtype=int)
        self.counters = [EstimatorCounters() for _ in range(self.n)]
        self._last: list[SensorReading | None] = [None] * self.n
        self._R_last = np.tile(np.eye(3), (self.n, 1, 1))
        self._a_world = np.zeros((self.n, 3))
        self._stance_last = np.zeros((self.n, nc), dtype=bool)
        #: The last :func:`robots.sensors.sample_batch` of this batch's sources
        #: (:meth:`EstimatedStateSource.update_batch`: the stacked rows of readings released a sample later).
        self.previous_sample: SensorBatch | None = None

    # ------------------------------------------------------------------ per robot
    def _kinematics_into(self, r: SensorReading, p_body: np.ndarray, v_body: np.ndarray, w_body: np.ndarray) -> None:
        """Point positions / velocities / angular velocities of the measured joints, base frame, (nc, 3) each."""
        q, v, m, d = self._q, self._v, self.model, self.data
        q[7:] = r.q_joints
        v[3:6] = r.gyro_body
        v[6:] = r.qd_joints
        pin.forwardKinematics(m, d, q, v)
        update, velocity, frame = pin.updateFramePlacement, pin.getFrameVelocity, pin.LOCAL_WORLD_ALIGNED
        for i, f in enumerate(self.frame_ids):
            p_body[i] = update(m, d, f).translation  # it returns the placement it updated
            vel = velocity(m, d, f, frame)
            v_body[i] = vel.linear
            w_body[i] = vel.angular

    def _kinematics(
        self,
        readings: Sequence[SensorReading],
        R: np.ndarray,
        gyro: np.ndarray,
        q: np.ndarray | None = None,
        qd: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(G, nc, 3) point positions relative to the IMU, world axes, and (G, nc, 3) the IMU velocity each
        stance point implies (world), of G readings with their (G, 3, 3) orientations and (G, 3) gyros
        (:meth:`StateEstimator._kinematics` per robot); ``q``/``qd``: their (G, nj) joint readings stacked
        (the fast path stacks them itself when not given)."""
        g, nc = len(readings), self.n_points
        if self.exact or not self.numpy_kinematics:
            p_rel_body = np.empty((g, nc, 3))
            v_pt_body = np.empty((g, nc, 3))
            w_pt_body = np.empty((g, nc, 3))
            for j, r in enumerate(readings):
                self._kinematics_into(r, p_rel_body[j], v_pt_body[j], w_pt_body[j])
        else:
            # The fast path: every robot's chains in numpy (Pinocchio's values to ~1e-15 m).
            if q is None or qd is None:
                q = np.array([r.q_joints for r in readings])
                qd = np.array([r.qd_joints for r in readings])
            p_rel_body, v_pt_body, w_pt_body = self._point_kinematics(q, qd, gyro)
            # The same corrections as below in a few BLAS products (a x b = a @ [b]x for row vectors).
            p_rel_body -= self.p_imu_base
            S_floor = (R[:, 2, :] @ self._skew_basis).reshape(g, 3, 3) * -self.point_height_m  # [-h R_z]x
            v_pt_body += np.matmul(w_pt_body, S_floor)
            v_pt_body -= (gyro @ self._skew_p_imu)[:, None, :]
            Rt = np.ascontiguousarray(R.transpose(0, 2, 1))
            return np.matmul(p_rel_body, Rt), -np.matmul(v_pt_body, Rt)
        p_rel_body -= self.p_imu_base
        # The material point touching the floor: the contact frame minus the point height along world z.
        v_pt_body += _cross(w_pt_body, -self.point_height_m * R[:, None, 2, :])
        # The touching point is still: v_imu = -R (v_point_rel_base - w x r_imu).
        v_pt_body -= _cross(gyro, self.p_imu_base)[:, None, :]
        Rt = R.transpose(0, 2, 1)
        return np.matmul(p_rel_body, Rt), -np.matmul(v_pt_body, Rt)

    def reset(self, i: int, reading: SensorReading, p_base_xy_world: np.ndarray | None = None) -> None:
        """Start robot ``i`` from a first (finite) reading (:meth:`StateEstimator.reset`)."""
        if not reading.is_finite():
            raise ValueError("the first sensor reading is not finite")
        c, nc = self.config, self.n_points
        R = _quat_to_R(reading.quat_imu_wxyz)
        p_rel, _ = self._kinematics([reading], R[None], reading.gyro_body[None])
        p_rel = p_rel[0]
        stance = reading.point_contact if reading.point_contact.any() else np.ones(nc, bool)
        z = float(np.mean(self.point_height_m - p_rel[stance, 2]))
        xy = np.zeros(2) if p_base_xy_world is None else np.asarray(p_base_xy_world, float)
        p_imu = np.array([xy[0], xy[1], z]) + R @ self.p_imu_base
        p_imu[2] = z
        # LinearKalmanFilter.reset
        bias = [np.zeros(3)] if c.acc_bias else []
        self.x[i] = np.concatenate([p_imu, np.zeros(3), *bias, (p_imu + p_rel).reshape(-1)])
        bias_var = [np.full(3, c.init_acc_bias_std**2)] if c.acc_bias else []
        diag = np.concatenate(
            [np.full(3, c.init_pos_std**2), np.full(3, c.init_vel_std**2), *bias_var] + [np.full(3 * nc, c.meas_pos**2)]
        )
        self.P[i] = np.diag(diag)
        self._gated_run[i] = 0
        self.gated_points[i] = self.forced_updates[i] = 0
        self.last_nis[i], self.last_dof[i] = math.nan, 0
        self._last[i] = reading
        self._R_last[i] = R
        self._stance_last[i] = np.asarray(reading.point_contact, bool)
        self._a_world[i] = R @ reading.acc_body + GRAVITY_WORLD
        self.counters[i] = EstimatorCounters()

    # ------------------------------------------------------------------ the batch
    def update(
        self,
        readings: Sequence[SensorReading | None],
        stacked: SensorBatch | None = None,
        rows: np.ndarray | None = None,
    ) -> None:
        """One sensor sample of every robot whose entry in ``readings`` (n,) is not None: predict over
        the sample period, then correct with the stance points (:meth:`StateEstimator.update` each).

        ``stacked``: the readings' fields already stacked (:func:`robots.sensors.sample_batch`), row
        ``rows[k]`` holding the k-th present reading's (robots in ascending order; ``rows`` None: row k);
        the same update without stacking the readings again."""
        present = [i for i, r in enumerate(readings) if r is not None]
        if not present:
            return
        # Every reading's arrays stacked once: the finiteness check of all (SensorReading.is_finite's
        # test, row by row) and the update's inputs.
        rs_all = [readings[i] for i in present]
        if stacked is not None:
            pick = (lambda a: a) if rows is None else (lambda a: a[rows])
            acc_all, gyro_all = pick(stacked.acc_body), pick(stacked.gyro_body)
            q_all, qd_all = pick(stacked.q_joints), pick(stacked.qd_joints)
            parts = [acc_all, gyro_all, q_all, qd_all, pick(stacked.quat_imu_wxyz)]
            finite = np.isfinite(pick(stacked.t))
            if stacked.f_foot is not None:
                parts.append(pick(stacked.f_foot))
            stance_all = pick(stacked.point_contact)
        else:
            acc_all = np.array([r.acc_body for r in rs_all])
            gyro_all = np.array([r.gyro_body for r in rs_all])
            q_all = np.array([r.q_joints for r in rs_all])
            qd_all = np.array([r.qd_joints for r in rs_all])
            parts = [acc_all, gyro_all, q_all, qd_all, np.array([r.quat_imu_wxyz for r in rs_all])]
            finite = np.isfinite(np.array([r.t for r in rs_all]))
            stance_all = None
        for a in parts:
            finite &= np.isfinite(a).all(axis=1)
        if stacked is None:
            for j, r in enumerate(rs_all):
                if r.f_foot is not None and finite[j]:
                    finite[j] = bool(np.isfinite(r.f_foot).all())
        good: list[int] = []
        good_rows: list[int] = []  # rows of the stacked arrays of the good readings
        rejected: list[int] = []
        for j, i in enumerate(present):
            self.counters[i].readings += 1
            if finite[j] and self._last[i] is not None:
                good.append(i)
                good_rows.append(j)
            else:
                self.counters[i].rejected_readings += 1
                rejected.append(i)
        if rejected:
            # Prediction only, with the previous acceleration and stance (zeros before any reading).
            ids = np.array(rejected)
            stance = np.array([self._stance_last[i] if self._last[i] is not None else np.zeros(self.n_points, bool)
                               for i in rejected])  # fmt: skip
            self._predict(ids, self._a_world[ids], stance)
        if not good:
            return
        ids = np.array(good)
        rs = [readings[i] for i in good]
        R = np.empty((len(rs), 3, 3))
        for j, r in enumerate(rs):
            mujoco.mju_quat2Mat(R[j].reshape(-1), r.quat_imu_wxyz)
        if len(good_rows) == len(present):
            acc, gyro, q, qd = acc_all, gyro_all, q_all, qd_all
            stance = stance_all
        else:
            acc, gyro, q, qd = acc_all[good_rows], gyro_all[good_rows], q_all[good_rows], qd_all[good_rows]
            stance = None if stance_all is None else stance_all[good_rows]
        if stance is None:
            stance = np.array([r.point_contact for r in rs], dtype=bool)
        a_world = np.matmul(R, acc[:, :, None])[:, :, 0] + GRAVITY_WORLD
        self._a_world[ids] = a_world
        self._predict(ids, a_world, stance)
        p_rel, v_meas = self._kinematics(rs, R, gyro, q, qd)
        if self.exact:
            self._update(ids, stance, p_rel, v_meas)
        else:
            self._update_masked(ids, stance, p_rel, v_meas)
        for j, i in enumerate(good):
            c = self.counters[i]
            c.gated_points, c.forced_updates = int(self.gated_points[i]), int(self.forced_updates[i])
            self._last[i] = rs[j]
        self._R_last[ids] = R
        self._stance_last[ids] = stance

    def _predict(self, ids: np.ndarray, a_world: np.ndarray, stance: np.ndarray) -> None:
        """:meth:`LinearKalmanFilter.predict` of the robots ``ids`` (G,) with (G, 3) accelerations [m/s^2]
        and (G, nc) stance flags."""
        c, dt = self.config, self.sample_dt
        every = len(ids) == self.n  # ids ascending and unique: all robots, no gather
        x = self.x if every else self.x[ids]
        a = a_world - x[:, 6:9] if c.acc_bias else a_world
        x[:, 0:3] += x[:, 3:6] * dt + 0.5 * dt * dt * a
        x[:, 3:6] += a * dt
        P = self.P if every else self.P[ids]
        if c.acc_bias:
            # The exact path keeps the single filter's operands; the fast path a contiguous F^T (BLAS).
            P = np.matmul(np.matmul(self._F, P), self._F.T if self.exact else self._F_T)
        else:
            P[:, 0:3, :] += dt * P[:, 3:6, :]
            P[:, :, 0:3] += dt * P[:, :, 3:6]
        q = np.empty((len(ids), self.n_state))
        q[:, : self.o] = self._q_base
        point_q = np.where(stance, c.process_point_stance**2, c.process_point_swing**2) * dt
        q[:, self.o :] = np.repeat(point_q, 3, axis=1)
        P[:, self._diag[0], self._diag[1]] += q
        if every:
            self.P = P
        else:
            self.x[ids] = x
            self.P[ids] = P

    def _update(self, ids: np.ndarray, stance: np.ndarray, p_rel: np.ndarray, v_meas: np.ndarray) -> None:
        """:meth:`LinearKalmanFilter.update` of the robots ``ids`` (G,), grouped by their number of stance
        points (the shapes of the single filter's matrices)."""
        counts = stance.sum(axis=1)
        nc = self.n_points
        # Each point's 7 measurements (p_rel, v, floor height), as LinearKalmanFilter._rows lays them out.
        z_all = np.empty((len(ids), nc, _ROWS))
        z_all[:, :, 0:3] = p_rel
        z_all[:, :, 3:6] = v_meas
        z_all[:, :, 6] = self.point_height_m
        z_all = z_all.reshape(len(ids), _ROWS * nc)
        final: dict[int, list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = {}
        for k in np.unique(counts):
            k = int(k)
            if k == 0:
                continue  # no stance point: no update, the gate's run is unchanged
            sel = np.flatnonzero(counts == k)
            g = sel.size
            pts = np.nonzero(stance[sel])[1].reshape(g, k)  # (g, k) stance point indices, ascending
            rows = (_ROWS * pts[:, :, None] + np.arange(_ROWS)).reshape(g, _ROWS * k)  # (g, 7k)
            H = self._H_full[rows]  # (g, 7k, n)
            z = np.take_along_axis(z_all[sel], rows, axis=1)
            r = self._r_full[rows]
            x = self.x[ids[sel]]
            P = self.P[ids[sel]]
            y = z - np.matmul(H, x[:, :, None])[:, :, 0]
            D = np.zeros((g, _ROWS * k, _ROWS * k))
            ar = np.arange(_ROWS * k)
            D[:, ar, ar] = r
            S = np.matmul(np.matmul(H, P), H.transpose(0, 2, 1)) + D
            keep = np.ones((g, k), dtype=bool)
            if math.isfinite(self._gate):
                ak = np.arange(k)
                blocks = S.reshape(g, k, _ROWS, k, _ROWS)[:, ak, :, ak, :]  # (k, g, 7, 7)
                blocks = blocks.transpose(1, 0, 2, 3).reshape(g * k, _ROWS, _ROWS)
                yk = y.reshape(g * k, _ROWS)
                d2 = np.einsum("ki,ki->k", yk, np.linalg.solve(blocks, yk[..., None])[..., 0])
                keep = (d2 <= self._gate).reshape(g, k)
            n_gated_all = k - keep.sum(axis=1)
            if not n_gated_all.any():
                # The common case: every stance point kept, the group's matrices as they are.
                self._gated_run[ids[sel]] = 0
                final.setdefault(_ROWS * k, []).append((ids[sel], H, y, r, S, P))
                continue
            for j in range(g):
                i = int(ids[sel[j]])
                kj = keep[j]
                n_gated = int(n_gated_all[j])
                if n_gated == k:
                    self._gated_run[i] += 1
                    if self._gated_run[i] <= self.config.max_gated_samples:
                        self.gated_points[i] += n_gated
                        self.last_nis[i], self.last_dof[i] = math.nan, 0
                        continue
                    self.forced_updates[i] += 1
                    kj = np.ones(k, dtype=bool)
                    n_gated = 0
                self.gated_points[i] += n_gated
                self._gated_run[i] = 0
                if n_gated:
                    sub = (_ROWS * np.flatnonzero(kj)[:, None] + np.arange(_ROWS)).reshape(-1)
                    entry = (np.array([i]), H[j][sub][None], y[j][sub][None], r[j][sub][None],
                             S[j][np.ix_(sub, sub)][None], P[j][None])  # fmt: skip
                else:
                    entry = (np.array([i]), H[j : j + 1], y[j : j + 1], r[j : j + 1], S[j : j + 1], P[j : j + 1])
                final.setdefault(entry[2].shape[1], []).append(entry)
        for entries in final.values():
            self._correct(entries)

    def _update_masked(self, ids: np.ndarray, stance: np.ndarray, p_rel: np.ndarray, v_meas: np.ndarray) -> None:
        """:meth:`LinearKalmanFilter.update` of the robots ``ids`` (G,) in fixed shapes, whatever their stance
        and gating pattern: the gate on every point's 7-row block as the single filter's, then one update
        of every point's position and height rows and one mean velocity measurement (the information of
        the k stance points' velocity rows), the rows of the points out of stance or gated out replaced
        by decoupled identity rows (zero measurement row, zero innovation, unit variance) that solve to
        exactly zero gain. The same posterior as the single filter's to rounding (~1e-15: other
        summation orders; ``tests/test_estimation_batched.py``); ``last_nis``/``last_dof`` are those of
        this equivalent 4k + 3-row innovation."""
        g, nc, c = len(ids), self.n_points, self.config
        every = g == self.n
        x = self.x if every else self.x[ids]
        P = self.P if every else self.P[ids]
        # Compact rows: each point's position (3) and height (1) rows, then the velocity rows (3), which
        # are the same for every point; the 7-row block of point i is rows self._block_rows[i].
        Hc, m = self._H_c, self._H_c.shape[0]
        z = np.empty((g, nc, _ROWS))
        z[:, :, 0:3] = p_rel
        z[:, :, 3:6] = v_meas
        z[:, :, 6] = self.point_height_m
        y = z.reshape(g, _ROWS * nc) - x @ self._H_full.T  # (g, 7 nc): every point's innovation
        HP = np.matmul(Hc, P)  # (g, m, n)
        # Contiguous operands throughout: numpy's stacked matmul hands those to BLAS, a transposed view
        # goes through its own loop (measured 2-4x slower on these (16, 21, 21) stacks).
        S0 = np.matmul(HP, self._H_c_T)  # (g, m, m), no measurement noise yet
        keep = stance.copy()
        if math.isfinite(self._gate):
            # Each point's own 7-row block, as the single filter's gate, all blocks of the batch at once.
            br = self._block_rows
            blocks = S0[:, br[:, :, None], br[:, None, :]] + self._r_block  # (g, nc, 7, 7)
            # One batched LAPACK solve over every block (measured 2-3x cheaper than a Cholesky written
            # over the batch in numpy, 64-128 blocks); the single filter's own call.
            yk = y.reshape(g * nc, _ROWS)
            sol_k = np.linalg.solve(blocks.reshape(g * nc, _ROWS, _ROWS), yk[..., None])[..., 0]
            d2 = np.einsum("ki,ki->k", yk, sol_k).reshape(g, nc)
            keep &= d2 <= self._gate
        k = stance.sum(axis=1)
        n_kept = keep.sum(axis=1)
        rid = ids  # robot of each row
        none_kept = (k > 0) & (n_kept == 0)
        if none_kept.any():
            for j in np.flatnonzero(none_kept):
                i = rid[j]
                self._gated_run[i] += 1
                if self._gated_run[i] <= c.max_gated_samples:
                    self.gated_points[i] += k[j]
                    self.last_nis[i], self.last_dof[i] = math.nan, 0
                else:
                    self.forced_updates[i] += 1
                    keep[j] = stance[j]
            n_kept = keep.sum(axis=1)
        active = n_kept > 0
        # Points gated out of an update that went ahead (a run of fully gated samples is counted above).
        self.gated_points[rid[active]] += k[active] - n_kept[active]
        self._gated_run[rid[active]] = 0
        if not active.any():
            return
        # The update: the kept points' position and height rows and one velocity measurement, the mean of
        # the kept points' (k equal rows of variance s^2 carry the information of their mean with
        # variance s^2 / k: the same posterior with 4k + 3 rows instead of 7k).
        kept = np.maximum(n_kept, 1)
        y_c = y[:, self._collapsed_rows]
        y_c[:, -3:] = np.einsum("gk,gki->gi", keep / kept[:, None], y.reshape(g, nc, _ROWS)[:, :, 3:6])
        r_c = np.empty((g, m))
        r_c[:, :-3] = self._r_full[self._collapsed_rows[:-3]]
        r_c[:, -3:] = (c.meas_vel**2 / kept)[:, None]
        use = np.empty((g, m), dtype=bool)
        use[:, :-3] = np.repeat(keep, 4, axis=1)
        use[:, -3:] = active[:, None]
        d = np.arange(m)
        S0[:, d, d] += r_c
        S_c = np.where(use[:, :, None] & use[:, None, :], S0, self._eye_c)
        rhs = np.empty((g, m, self.n_state + 1))
        rhs[:, :, :-1] = np.where(use[:, :, None], HP, 0.0)
        rhs[:, :, -1] = np.where(use, y_c, 0.0)
        sol = _spd_solve(S_c, rhs)
        K = np.ascontiguousarray(sol[:, :, :-1].transpose(0, 2, 1))  # (g, n, m), zero columns for the rows out
        y_used = rhs[:, :, -1]
        nis = np.einsum("gm,gm->g", y_used, sol[:, :, -1])
        x_new = x + np.matmul(K, y_used[:, :, None])[:, :, 0]
        # P - K H P, symmetrised: with the gain that is optimal to rounding (K = P H^T S^-1, solved above)
        # the same matrix as the single filter's Joseph form (I - K H) P (I - K H)^T + K R K^T to
        # rounding (~1e-16 relative per update), at a quarter of its products (G1: 33 states, 35 rows).
        # The zero columns of K for the rows out drop their (unmasked) H P rows.
        P_new = P - np.matmul(K, HP)
        P_new = 0.5 * (P_new + P_new.transpose(0, 2, 1))
        if not active.all():
            x_new = np.where(active[:, None], x_new, x)
            P_new = np.where(active[:, None, None], P_new, P)
        self.x[ids] = x_new
        self.P[ids] = P_new
        # The collapsed innovation's NIS (4 k + 3 rows), not the single filter's 7 k-row one.
        self.last_nis[rid[active]] = nis[active]
        self.last_dof[rid[active]] = 4 * n_kept[active] + 3

    def _correct(self, entries: list[tuple[np.ndarray, ...]]) -> None:
        """The gain and the Joseph-form covariance of robots with the same number of kept rows m: entries
        of (robots (g,), H (g, m, n), y (g, m), r (g, m), S (g, m, m), P (g, n, n))."""
        if len(entries) == 1:
            i, H, y, r, S, P = entries[0]
        else:
            i, H, y, r, S, P = (np.concatenate(parts) for parts in zip(*entries, strict=True))
        PHt = np.matmul(P, H.transpose(0, 2, 1))
        # One solve for the gain and the innovation's NIS: S^-1 [H P, y].
        sol = np.linalg.solve(S, np.concatenate([PHt.transpose(0, 2, 1), y[:, :, None]], axis=2))
        K = sol[:, :, :-1].transpose(0, 2, 1)
        self.last_nis[i] = np.matmul(y[:, None, :], sol[:, :, -1:])[:, 0, 0]
        self.last_dof[i] = y.shape[1]
        self.x[i] = self.x[i] + np.matmul(K, y[:, :, None])[:, :, 0]
        # Joseph form: stays symmetric positive definite with the gated, badly scaled rows.
        IKH = self._eye - np.matmul(K, H)
        P = np.matmul(np.matmul(IKH, P), IKH.transpose(0, 2, 1)) + np.matmul(K * r[:, None, :], K.transpose(0, 2, 1))
        self.P[i] = 0.5 * (P + P.transpose(0, 2, 1))

    # ------------------------------------------------------------------ reading the estimate
    def base_position_velocity(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(3,) base position [m] and (3,) base velocity [m/s] of robot ``i``, world frame."""
        r, R = self._last[i], self._R_last[i]
        p = self.x[i, 0:3] - R @ self.p_imu_base
        v = self.x[i, 3:6] - R @ _cross(r.gyro_body, self.p_imu_base)
        return p, v

    def state(self, i: int, t: float, command: np.ndarray) -> RobotState:
        """Robot ``i``'s estimate as a :class:`RobotState` at controller time ``t`` [s]
        (:meth:`StateEstimator.state`)."""
        r = self._last[i]
        if r is None:
            raise RuntimeError("BatchedStateEstimator.state before reset")
        p_world, v_world = self.base_position_velocity(i)
        return state_from_reading(t, r, self._R_last[i].copy(), p_world, v_world, self.n_points, command)


class EstimatorSlot:
    """Robot ``i`` of a :class:`BatchedStateEstimator`, with :class:`StateEstimator`'s reading interface
    (``base_position_velocity()``, ``state(t, command)``, ``counters``, ``kf``-like ``x``/``P``)."""

    def __init__(self, batch: BatchedStateEstimator, i: int) -> None:
        self.batch, self.i = batch, int(i)
        self.sample_dt = batch.sample_dt

    @property
    def counters(self) -> EstimatorCounters:
        return self.batch.counters[self.i]

    @property
    def x(self) -> np.ndarray:
        """(n_state,) this robot's filter state (a view)."""
        return self.batch.x[self.i]

    @property
    def P(self) -> np.ndarray:
        """(n_state, n_state) this robot's covariance (a view)."""
        return self.batch.P[self.i]

    @property
    def last_reading(self) -> SensorReading | None:
        """The last reading the filter took (None before reset)."""
        return self.batch._last[self.i]

    #: :class:`StateEstimator`'s name of :attr:`last_reading` (read by tests and tools).
    _last = last_reading

    def reset(self, reading: SensorReading, p_base_xy_world: np.ndarray | None = None) -> None:
        self.batch.reset(self.i, reading, p_base_xy_world)

    def update(self, reading: SensorReading) -> None:
        """This robot alone (the others get no reading)."""
        readings: list[SensorReading | None] = [None] * self.batch.n
        readings[self.i] = reading
        self.batch.update(readings)

    def base_position_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        return self.batch.base_position_velocity(self.i)

    def state(self, t: float, command: np.ndarray) -> RobotState:
        return self.batch.state(self.i, t, command)
