"""Online joint-friction estimation for the classical controller (no plant knowledge).

The WBC's rigid-body model has no joint friction; a real joint (Go2: ~2 N m s/rad, ~0.3 N m) loses
torque to it. :class:`JointFrictionObserver` estimates, per joint, the viscous and dry coefficients
``(D, F)`` of ``tau_f = D qd + F tanh(qd / eps)`` from the controller's own model: over each control
period the joint torque residual

    d = tau_applied - RNEA(q, qd, qdd)_joint       (qdd: finite difference of the measured velocities)

is the friction torque on every joint whose chain carries no contact (a leg in swing, the waist and
arms: no contact force enters its row of the dynamics). A recursive least-squares fit with forgetting of
``d ~ [qd, tanh(qd / eps)] . (D, F)`` on those samples gives ``(D, F)``, bounded to physical ranges; the
controller feeds ``D qd_des + F tanh(qd_des / eps)`` forward in every phase (stance legs too, where
the contact forces make the residual unusable). ``tau_applied`` is the controller's own actuator law,
``clip(kp (q_des - q) + kd (qd_des - qd) + tau_ff)``, averaged over the period's end points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robots import JointCommand, Robot

__all__ = ["FrictionObserverConfig", "JointFrictionObserver"]


@dataclass(frozen=True)
class FrictionObserverConfig:
    """Parameters of :class:`JointFrictionObserver`.

    Attributes:
        enabled: estimate joint friction online and feed it forward (``ClassicalConfig.friction_observer``;
            on in the Go2 and G1 profiles, ``hwbc run --no-friction-observer`` turns it off). The gate
            (``gate_*``) keeps it from feeding forward what is not friction: on the frictionless plant,
            with actuator latency, sensor noise or pushes, it stays shut and the controller's commands
            are bit for bit those without the observer (docs/results/plant_realism.md, "Unknown joint
            friction").
        forgetting: RLS forgetting factor per used sample (0.998 at 250 Hz: a memory of ~2 s of samples).
        initial_variance: initial parameter variance of the RLS [(N m s/rad)^2, (N m)^2]: how fast the
            first samples move the estimate.
        max_damping: upper bound of the estimated D [N m s/rad] (lower bound 0: friction never drives).
        max_coulomb: upper bound of the estimated F [N m] (lower bound 0).
        max_residual: samples with |d| above this [N m] are skipped (impacts, slips).
        min_speed: samples with |qd| below this [rad/s] are skipped (near rest dry friction sticks: any
            torque below F, not ``F sign(qd)``).
        eps: velocity scale of the smooth sign [rad/s], as ``JointFrictionModel.eps``.
        gate_open: the estimate is fed forward only while the robot's friction statistic is above this
            [N m] (opened once it rises above ``gate_open``, shut when it falls below ``gate_close``;
            0 = always fed forward, the ungated observer). The statistic is the estimated friction
            torque at ``gate_speed``, ``D_j gate_speed + F_j``, averaged over the joints weighted by
            the (forgotten) sum of ``qd_j^2`` of their used samples (the information on ``D_j``: the
            joints that move fast, whose estimate is well excited, count most; a G1's slow arms
            little), less ``gate_sigmas`` standard deviations: one decision for the robot from all
            its sampled joints, so that small biases of the residual model (actuator latency: the
            applied torque is an older command; sensor noise) feed nothing, while the friction of a
            real joint opens it within a fraction of a second. 1.5 N m: on the frictionless Go2 the
            statistic reached 1.18 N m with 20 ms latency and 0.23 with sensor noise 1; D 1 N m s/rad
            and F 0.2 N m give ~2.1, D 2 / F 0.3 ~4.1.
        gate_close: see ``gate_open`` [N m] (<= ``gate_open``).
        gate_speed: joint speed [rad/s] of the statistic (a typical swing speed).
        gate_sigmas: the statistic compared with ``gate_open`` / ``gate_close`` is its lower confidence
            bound, the weighted mean minus this many standard deviations (from the RLS covariance and
            each joint's prediction-error variance): early, uncertain estimates open nothing.
        gate_min_samples: the gate does not open before the joints' (forgotten) sample counts sum to
            this (the first estimates, from a few samples at a large initial variance, swing widely;
            the statistic is not computed before).
    """

    enabled: bool = False
    forgetting: float = 0.998
    initial_variance: float = 1.0
    max_damping: float = 5.0
    max_coulomb: float = 1.0
    max_residual: float = 5.0
    min_speed: float = 0.0
    eps: float = 0.05
    gate_open: float = 1.5
    gate_close: float = 1.0
    gate_speed: float = 2.0
    gate_min_samples: float = 250.0
    gate_sigmas: float = 2.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gate_open) and 0.0 <= self.gate_close <= self.gate_open):
            raise ValueError(
                f"friction observer gate needs 0 <= gate_close <= gate_open [N m], "
                f"got {self.gate_close}, {self.gate_open}"
            )
        if not (np.isfinite(self.gate_sigmas) and self.gate_sigmas >= 0.0):
            raise ValueError(f"friction observer gate_sigmas must be >= 0, got {self.gate_sigmas}")
        if not (np.isfinite(self.gate_min_samples) and self.gate_min_samples >= 0.0):
            raise ValueError(f"friction observer gate_min_samples must be >= 0, got {self.gate_min_samples}")
        if not (np.isfinite(self.gate_speed) and self.gate_speed > 0.0):
            raise ValueError(f"friction observer gate_speed must be a positive number [rad/s], got {self.gate_speed}")
        if not 0.9 <= self.forgetting <= 1.0:
            raise ValueError(f"friction observer forgetting must be in [0.9, 1], got {self.forgetting}")
        for name in ("initial_variance", "max_damping", "max_coulomb", "max_residual", "eps"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"friction observer {name} must be a positive number, got {value}")
        if not (np.isfinite(self.min_speed) and self.min_speed >= 0.0):
            raise ValueError(f"friction observer min_speed must be >= 0 [rad/s], got {self.min_speed}")


#: Rows of the observer's state array (``JointFrictionObserver._S``, (10, n, nj)): the estimate (D, F),
#: the RLS covariance by columns ((P00, P10), (P01, P11)), and the forgotten sums (factor
#: ``forgetting`` per used sample) of 1 (the sample count), of qd^2 [rad^2/s^2] and of the squared
#: prediction error [N^2 m^2]; the samples used (not forgotten).
_TH, _PC0, _PC1, _COUNT, _INFO, _ERR2, _USED = slice(0, 2), slice(2, 4), slice(4, 6), 6, 7, 8, 9


class JointFrictionObserver:
    """Per-joint RLS estimate of ``(D, F)`` from the joint torque residual of the controller's model.

    The observer of ``n`` robots of one model (default 1): the state has a robot axis, and one
    :meth:`update_rows` / :meth:`command_rows` call updates all the robots stepped with the numpy calls
    of one (``wbc.batched``). :meth:`row` gives robot ``i``'s observer, a view of row ``i`` (updates on
    either write through); the single-robot methods (:meth:`update`, :meth:`command`, :meth:`skip`,
    :meth:`info`, ``damping``, ``coulomb``, ``gate_*``) act on row 0.

    Per joint the RLS update is the closed form of the 2x2 block (gain ``P phi / (lam + phi' P phi)``,
    ``P <- (P - gain (P phi)') / lam``), evaluated elementwise on every joint of a row at once and
    committed where the joint's sample is used; the state lives in one (10, n, nj) array (``_S``) so that
    the commit is one masked copy. The same arithmetic as the per-joint ``einsum`` form it replaced up to
    the rounding of a fused multiply-add (1e-15 N m; the gate's decisions and the commands while it is
    shut are unchanged: ``tests/test_friction_compensation.py``).

    Args:
        robot: the robot (its Pinocchio model is the controller's). config: see
            :class:`FrictionObserverConfig`. damping0, coulomb0: (nj,) prior estimates [N m s/rad, N m]
            (e.g. a given friction model; zeros otherwise). n: robots.
    """

    def __init__(
        self,
        robot: Robot,
        config: FrictionObserverConfig,
        damping0: np.ndarray | None = None,
        coulomb0: np.ndarray | None = None,
        *,
        n: int = 1,
    ) -> None:
        if n < 1:
            raise ValueError(f"friction observer needs n >= 1 robots, got {n}")
        self.robot, self.config, self.n = robot, config, int(n)
        nj, nq, nv = robot.nj, robot.model.nq, robot.model.nv
        self._theta0 = np.stack(
            [np.zeros(nj) if damping0 is None else damping0, np.zeros(nj) if coulomb0 is None else coulomb0]
        ).astype(float)  # (2, nj)
        self._tau_max = np.asarray(robot.limits.tau_max, dtype=float)
        self._datas = [robot.model.createData() for _ in range(n)]
        self._S = np.zeros((10, n, nj))  # the RLS state (rows: _TH, _PC0, _PC1, _COUNT, _INFO, _ERR2, _USED)
        self._warm = np.zeros(n, dtype=bool)  # the forgotten counts sum to gate_min_samples
        # The gate, per robot: open, statistic [N m], its maximum [N m], time open [s], first opening [s]
        # (NaN: never).
        self._gate = np.zeros(n, dtype=bool)
        self._stat = np.zeros(n)
        self._stat_max = np.zeros(n)
        self._open_s = np.zeros(n)
        self._opened_at = np.full(n, np.nan)
        # The stored period start (the last command): configuration, velocity, time, free joints, and
        # the joint positions / velocities at both ends of the period (0: start, 1: end) and the command.
        self._has_prev = np.zeros(n, dtype=bool)
        self._q0 = np.zeros((n, nq))
        self._v0 = np.zeros((n, nv))
        self._t0 = np.zeros(n)
        self._free0 = np.zeros((n, nj), dtype=bool)
        self._a0 = np.zeros((n, nj))  # the actuator torque at the period's start [N m]
        self._cmd = np.zeros((5, n, nj))  # kp, kd, q_des, qd_des, tau_ff
        self._tau_rnea = np.zeros((n, nj))
        self._new = np.zeros((10, n, nj))  # the RLS update before its commit
        self._inc = np.ones((3, n, nj))  # the forgotten sums' increments (1, qd^2, err^2)
        self._Pphi = np.zeros((2, n, nj))  # scratch
        self._sums = np.zeros((3, n, nj))  # scratch
        self._tiles: dict[int, tuple] = {}  # constants tiled to (B, nj), by B
        self._K = {  # 0-d constants (a Python float operand costs numpy a conversion per call)
            name: np.array(float(value))
            for name, value in (("half", 0.5), ("one", 1.0), ("lam", config.forgetting), ("eps", config.eps),
                                ("max_residual", config.max_residual), ("min_speed", config.min_speed),
                                ("gate_speed", config.gate_speed), ("gate_speed2", config.gate_speed**2))
        }  # fmt: skip
        self.reset()

    _ROW_ARRAYS = ("_warm", "_gate", "_stat", "_stat_max", "_open_s", "_opened_at", "_has_prev", "_q0", "_v0",
                   "_t0", "_free0", "_tau_rnea", "_a0")  # fmt: skip

    def row(self, i: int) -> JointFrictionObserver:
        """Robot ``i``'s observer: a one-row view of this one's state (updates on either write through)."""
        if not 0 <= i < self.n:
            raise IndexError(f"friction observer row {i} out of range (n = {self.n})")
        view = object.__new__(JointFrictionObserver)
        view.__dict__.update(self.__dict__)
        sl = slice(i, i + 1)
        for name in self._ROW_ARRAYS:
            setattr(view, name, getattr(self, name)[sl])
        view._S, view._new = self._S[:, sl], self._new[:, sl]
        view._cmd = self._cmd[:, sl]
        view._datas = self._datas[sl]
        view.n = 1
        return view

    def load_row(self, i: int, other: JointFrictionObserver) -> None:
        """Set row ``i`` to the state of ``other`` (a one-row observer of the same robot and config)."""
        if other.robot.model is not self.robot.model or other.config != self.config or other.n != 1:
            raise ValueError("load_row needs a one-row observer of the same robot model and config")
        sl = slice(i, i + 1)
        for name in self._ROW_ARRAYS:
            getattr(self, name)[sl] = getattr(other, name)
        for name in ("_S", "_cmd"):
            getattr(self, name)[:, sl] = getattr(other, name)

    def reset(self) -> None:
        """Forget everything (every row): the prior estimate, the initial variance, the gate shut."""
        S = self._S
        S[:] = 0.0
        S[_TH] = self._theta0[:, None, :]
        S[2] = S[5] = self.config.initial_variance  # P00, P11
        self._warm[:] = False
        for a in (self._stat, self._stat_max, self._open_s):
            a[:] = 0.0
        self._gate[:] = self.config.gate_open <= 0.0
        self._opened_at[:] = np.nan
        self._has_prev[:] = False

    # ------------------------------------------------------------------ one robot (row 0)
    def info(self) -> dict:
        """The current estimate (joint means) and the gate's state, for ``controller_info``."""
        return {
            "friction_damping_est_mean": float(self.damping.mean()),
            "friction_coulomb_est_mean": float(self.coulomb.mean()),
            "friction_gate_statistic": self.gate_statistic,
            "friction_gate_statistic_max": self.gate_statistic_max,
            "friction_gate_open_s": self.gate_open_s,
            "friction_gate_opened_at_s": self.gate_opened_at,
        }

    @property
    def theta(self) -> np.ndarray:
        """(nj, 2) estimated (D, F) per joint (a copy)."""
        return self._S[_TH, 0].T.copy()

    @property
    def damping(self) -> np.ndarray:
        """(nj,) estimated viscous coefficient [N m s/rad] (a view of the state)."""
        return self._S[0, 0]

    @property
    def coulomb(self) -> np.ndarray:
        """(nj,) estimated dry friction [N m] (a view of the state)."""
        return self._S[1, 0]

    @property
    def gate_is_open(self) -> bool:
        """Whether the estimate is fed forward now (see ``FrictionObserverConfig.gate_open``; shut: the
        controller sends its command without the observer, a given friction model included)."""
        return bool(self._gate[0])

    @property
    def gate_statistic(self) -> float:
        """The gate's statistic [N m] (its lower confidence bound; 0 before the warm-up)."""
        return float(self._stat[0])

    @property
    def gate_statistic_max(self) -> float:
        """The statistic's maximum since reset [N m] (after the warm-up: ``gate_min_samples``)."""
        return float(self._stat_max[0])

    @property
    def gate_open_s(self) -> float:
        """Time fed forward since reset [s]."""
        return float(self._open_s[0])

    @property
    def gate_opened_at(self) -> float | None:
        """The first opening since reset [s] (None: never)."""
        at = float(self._opened_at[0])
        return None if at != at else at

    @property
    def samples(self) -> int:
        """Joint samples used since reset."""
        return int(self._S[_USED, 0].sum())

    def update(self, q: np.ndarray, v: np.ndarray, t: float, free: np.ndarray) -> None:
        """One measurement: Pinocchio ``q`` (nq,), ``v`` (nv,) at time ``t`` [s]; ``free`` (nj,) bool marks
        the joints whose chain carries no contact now (a sample needs it free at both ends of the period).

        Uses the period since the last :meth:`command`; a first call (or a non-positive period) only
        stores nothing and returns.
        """
        if self._has_prev[0] and t - self._t0[0] > 0.0:
            self._update(q[None], v[None], np.array([float(t)]), free[None], None)

    def skip(self) -> None:
        """Drop the stored period (a command sent without :meth:`command`: the next update only stores)."""
        self._has_prev[0] = False

    def command(self, q: np.ndarray, v: np.ndarray, t: float, cmd: JointCommand, free: np.ndarray) -> None:
        """Store the command sent at ``q``, ``v``, ``t`` (the start of the next period) and the joints
        ``free`` (nj,) of contact then."""
        self._q0[0], self._v0[0], self._t0[0], self._free0[0] = q, v, t, free
        c = self._cmd
        c[0, 0], c[1, 0], c[2, 0], c[3, 0], c[4, 0] = cmd.kp, cmd.kd, cmd.q_des, cmd.qd_des, cmd.tau_ff
        lo, hi = self._limits(1)
        self._a0[0] = _actuator(c[:, 0], q[7:], v[6:], lo[0], hi[0])
        self._has_prev[0] = True

    # ------------------------------------------------------------------ several robots at once
    def skip_rows(self, rows: np.ndarray) -> None:
        """:meth:`skip` for the rows ``rows`` (B,) int."""
        self._has_prev[rows] = False

    def command_rows(self, rows: np.ndarray, q: np.ndarray, v: np.ndarray, t: np.ndarray,
                     cmds: list[JointCommand], free: np.ndarray) -> None:  # fmt: skip
        """:meth:`command` for the rows ``rows`` (B,) int: ``q`` (B, nq), ``v`` (B, nv), ``t`` (B,) [s],
        ``cmds`` B commands, ``free`` (B, nj) bool."""
        self._q0[rows], self._v0[rows], self._t0[rows], self._free0[rows] = q, v, t, free
        c = np.array([[c.kp, c.kd, c.q_des, c.qd_des, c.tau_ff] for c in cmds]).transpose(1, 0, 2)  # (5, B, nj)
        self._cmd[:, rows] = c
        self._a0[rows] = _actuator(c, q[:, 7:], v[:, 6:], *self._limits(len(rows)))
        self._has_prev[rows] = True

    def update_rows(self, rows: np.ndarray, q: np.ndarray, v: np.ndarray, t: np.ndarray, free: np.ndarray) -> None:
        """:meth:`update` for the rows ``rows`` (B,) int: ``q`` (B, nq), ``v`` (B, nv), ``t`` (B,) [s],
        ``free`` (B, nj) bool. Rows without a stored period, or with a non-positive one, are left alone."""
        rows = np.asarray(rows, dtype=int)
        ok = self._has_prev[rows] & (t - self._t0[rows] > 0.0)
        if not ok.all():
            rows, q, v, t, free = rows[ok], q[ok], v[ok], t[ok], free[ok]
        if len(rows) == self.n and (rows == np.arange(self.n)).all():
            self._update(q, v, t, free, None)
        elif len(rows):
            self._update(q, v, t, free, rows)

    def _limits(self, B: int) -> tuple[np.ndarray, np.ndarray]:
        """(-tau_max, tau_max), each (B, nj) (same-shape operands: numpy's broadcasting costs on arrays
        this small)."""
        hit = self._tiles.get(B)
        if hit is None:
            tm = np.tile(self._tau_max, (B, 1))
            hit = self._tiles[B] = (-tm, tm)
        return hit

    def _bounds(self, B: int) -> tuple[np.ndarray, np.ndarray]:
        """The estimate's bounds (low, high), each (2, B, nj): (D, F)."""
        hit = self._tiles.get(-B)
        if hit is None:
            cfg, nj = self.config, self.robot.nj
            hi = np.stack([np.full((B, nj), cfg.max_damping), np.full((B, nj), cfg.max_coulomb)])
            hit = self._tiles[-B] = (np.zeros_like(hi), hi)
        return hit

    def _update(self, q: np.ndarray, v: np.ndarray, t: np.ndarray, free: np.ndarray, rows: np.ndarray | None) -> None:
        """The update of the rows ``rows`` (None: all), each with a stored period of positive length.

        Every operation takes operands of one shape (B, nj) or 0-d constants (``_K``)."""
        cfg, K = self.config, self._K
        r = slice(None) if rows is None else rows
        B = len(t)
        v0 = self._v0[r]
        dt = t - self._t0[r]  # (B,) [s]
        for b, i in enumerate(range(B) if rows is None else rows):
            if self._gate[i]:  # the gate before this update's decision
                self._open_s[i] += float(dt[b])
        qdd = (v - v0) / (dt.reshape(()) if B == 1 else dt[:, None])
        v_mid = v0 + v
        v_mid *= K["half"]
        model, datas, q0 = self.robot.model, self._datas, self._q0[r]
        tau_rnea = self._tau_rnea[:B]
        for b, i in enumerate(range(B) if rows is None else rows):
            tau_rnea[b] = pin.rnea(model, datas[i], q0[b], v_mid[b], qdd[b])[6:]
        # The actuator law at both ends of the period, averaged (the start's stored by command()).
        cmd = self._cmd if rows is None else self._cmd[:, rows]
        d = _actuator(cmd, q[:, 7:], v[:, 6:], *self._limits(B))
        d += self._a0[r]
        d *= K["half"]
        d -= tau_rnea  # (B, nj) torque the joints lost [N m]
        qd = v_mid[:, 6:]
        # |d| < max_residual is False for a NaN or inf residual as well.
        use = np.abs(d) < K["max_residual"]
        use &= free
        use &= self._free0[r]
        if cfg.min_speed > 0.0:
            use &= np.abs(qd) >= K["min_speed"]
        lam = K["lam"]
        S = self._S if rows is None else self._S[:, rows]  # (10, B, nj)
        th, Pc = S[_TH], S[_PC0.start : _PC1.stop].reshape(2, 2, B, -1)  # Pc[j, i] = P[i, j]
        phi1 = np.tanh(qd / K["eps"])  # phi = (qd, tanh(qd / eps))
        Pphi = self._Pphi[:, :B]  # (2, B, nj): P phi
        np.multiply(Pc[0, 0], qd, out=Pphi[0])
        Pphi[0] += Pc[1, 0] * phi1
        np.multiply(Pc[0, 1], qd, out=Pphi[1])
        Pphi[1] += Pc[1, 1] * phi1
        den = qd * Pphi[0]
        den += phi1 * Pphi[1]
        den += lam
        gain = Pphi / den  # (2, B, nj)
        err = d - qd * th[0]
        err -= phi1 * th[1]  # (B, nj) prediction error [N m]
        new = self._new if rows is None else np.empty_like(S)
        x = new[_TH]
        np.multiply(gain, err, out=x)
        x += th
        lo, hi = self._bounds(B)
        np.minimum(np.maximum(x, lo, out=x), hi, out=x)
        x = new[_PC0.start : _PC1.stop].reshape(2, 2, B, -1)
        np.multiply(Pphi[:, None], gain[None], out=x)  # [j, i]: g_i (P phi)_j
        np.subtract(Pc, x, out=x)
        x /= lam
        # Forgotten sums (count, sum qd^2, sum err^2) and the plain sample count.
        inc = self._inc[:, :B]  # (3, B, nj), row 0 ones
        np.multiply(qd, qd, out=inc[1])
        np.multiply(err, err, out=inc[2])
        x = new[_COUNT:_USED]
        np.multiply(S[_COUNT:_USED], lam, out=x)
        x += inc
        np.add(S[_USED], K["one"], out=new[_USED])
        if rows is None:
            np.copyto(S, new, where=use)
        else:
            S = self._S[:, rows] = np.where(use, new, S)
        if not cfg.gate_open > 0.0:
            return
        # The gate's statistic: per joint (D gate_speed + F), averaged with the weights w_j = info_j / sum
        # info, less gate_sigmas standard deviations; its variance sum w_j^2 sigma_j^2 g' P_j g (RLS:
        # Cov(theta) = sigma^2 P, g = (gate_speed, 1); sigma_j^2 = sum err^2 / count), the joints
        # independent. Not before the warm-up (the forgotten sample counts only grow: once warm, a row
        # stays warm until reset).
        warm = self._warm[r]
        if not (warm[0] if B == 1 else warm.all()):
            warm = self._warm[r] = np.add.reduce(S[_COUNT], axis=-1) >= cfg.gate_min_samples
            if not warm.any():
                return
        info = S[_INFO]
        sums = self._sums[:, :B]  # (3, B, nj): the terms of sum info, of its mean's numerator, of its variance's
        sums[0] = info
        x = sums[1]
        np.multiply(S[0], K["gate_speed"], out=x)
        x += S[1]
        x *= info
        x = sums[2]  # info^2 sigma^2 g' P g (count >= 1 on a joint with samples; info = 0 on one without)
        np.add(S[3], S[4], out=x)  # g' P_j g = g^2 P00 + g (P10 + P01) + P11, g = (gate_speed, 1)
        x *= K["gate_speed"]
        x += S[2] * K["gate_speed2"]
        x += S[5]
        x *= info
        x *= info
        x *= S[_ERR2]
        x /= np.maximum(S[_COUNT], K["one"])
        wsum, mean_num, var_num = np.add.reduce(sums, axis=-1)  # (B,) each
        sig = cfg.gate_sigmas
        for b, i in enumerate(range(B) if rows is None else rows):
            if not warm[b]:
                continue
            ws = float(wsum[b])
            stat = float(mean_num[b]) / ws - sig * math.sqrt(float(var_num[b])) / ws
            self._stat[i] = stat
            if stat > self._stat_max[i]:
                self._stat_max[i] = stat
            if self._gate[i] and stat < cfg.gate_close:
                self._gate[i] = False
            elif not self._gate[i] and stat > cfg.gate_open:
                self._gate[i] = True
                if self._opened_at[i] != self._opened_at[i]:
                    self._opened_at[i] = float(t[b])


def _actuator(cmd: np.ndarray, qj: np.ndarray, qdj: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The controller's actuator law ``clip(kp (q_des - q) + kd (qd_des - qd) + tau_ff, lo, hi)`` [N m] of
    ``cmd`` (5, ...) = (kp, kd, q_des, qd_des, tau_ff) at joint positions ``qj`` and velocities ``qdj``,
    all of one shape (a new array)."""
    x = cmd[2] - qj
    x *= cmd[0]
    y = cmd[3] - qdj
    y *= cmd[1]
    x += y
    x += cmd[4]
    return np.minimum(np.maximum(x, lo, out=x), hi, out=x)  # = np.clip
