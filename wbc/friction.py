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


class JointFrictionObserver:
    """Per-joint RLS estimate of ``(D, F)`` from the joint torque residual of the controller's model.

    Args:
        robot: the robot (its Pinocchio model is the controller's). config: see
            :class:`FrictionObserverConfig`. damping0, coulomb0: (nj,) prior estimates [N m s/rad, N m]
            (e.g. a given friction model; zeros otherwise).
    """

    def __init__(
        self,
        robot: Robot,
        config: FrictionObserverConfig,
        damping0: np.ndarray | None = None,
        coulomb0: np.ndarray | None = None,
    ) -> None:
        self.robot, self.config = robot, config
        nj = robot.nj
        self._theta0 = np.stack(
            [np.zeros(nj) if damping0 is None else damping0, np.zeros(nj) if coulomb0 is None else coulomb0], axis=1
        ).astype(float)
        self._lo = np.zeros(2)
        self._hi = np.array([config.max_damping, config.max_coulomb])
        self._data = robot.model.createData()
        self.reset()

    def reset(self) -> None:
        nj = self.robot.nj
        self.theta = self._theta0.copy()  # (nj, 2): (D, F) per joint
        self._P = np.tile(np.eye(2) * self.config.initial_variance, (nj, 1, 1))  # (nj, 2, 2)
        self._prev: tuple[np.ndarray, np.ndarray, float, JointCommand, np.ndarray] | None = None
        self.samples = 0  # joint samples used
        self._count = np.zeros(nj)  # (nj,) forgotten count of used samples per joint
        self._info = np.zeros(nj)  # (nj,) forgotten sum of qd^2 of the used samples [rad^2/s^2]
        self._err2 = np.zeros(nj)  # (nj,) forgotten mean of the squared prediction error [N^2 m^2]
        #: Whether the estimate is fed forward now (see ``FrictionObserverConfig.gate_open``; shut: the
        #: controller sends its command without the observer, a given friction model included).
        self.gate_is_open = self.config.gate_open <= 0.0
        self.gate_statistic = 0.0  # [N m]
        self.gate_statistic_max = 0.0  # [N m], since reset (after the warm-up: gate_min_samples)
        self.gate_open_s = 0.0  # [s] fed forward, since reset
        self.gate_opened_at: float | None = None  # [s] the first opening since reset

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
    def damping(self) -> np.ndarray:
        """(nj,) estimated viscous coefficient [N m s/rad]."""
        return self.theta[:, 0]

    @property
    def coulomb(self) -> np.ndarray:
        """(nj,) estimated dry friction [N m]."""
        return self.theta[:, 1]

    def update(self, q: np.ndarray, v: np.ndarray, t: float, free: np.ndarray) -> None:
        """One measurement: Pinocchio ``q`` (nq,), ``v`` (nv,) at time ``t`` [s]; ``free`` (nj,) bool marks
        the joints whose chain carries no contact now (a sample needs it free at both ends of the period).

        Uses the period since the last :meth:`command`; a first call (or a non-positive period) only
        stores nothing and returns.
        """
        prev = self._prev
        if prev is None:
            return
        q0, v0, t0, cmd, free0 = prev
        dt = t - t0
        if not dt > 0.0:
            return
        robot, cfg = self.robot, self.config
        if self.gate_is_open:
            self.gate_open_s += dt
        qdd = (v - v0) / dt
        v_mid = 0.5 * (v0 + v)
        tau_rnea = pin.rnea(robot.model, self._data, q0, v_mid, qdd)[6:]
        tau_max = robot.limits.tau_max

        def applied(qj: np.ndarray, qdj: np.ndarray) -> np.ndarray:
            raw = cmd.kp * (cmd.q_des - qj) + cmd.kd * (cmd.qd_des - qdj) + cmd.tau_ff
            return np.clip(raw, -tau_max, tau_max)

        tau_applied = 0.5 * (applied(q0[7:], v0[6:]) + applied(q[7:], v[6:]))
        d = tau_applied - tau_rnea  # (nj,) torque the joints lost [N m]
        qd = v_mid[6:]
        use = free & free0 & np.isfinite(d) & (np.abs(d) < cfg.max_residual) & (np.abs(qd) >= cfg.min_speed)
        if not use.any():
            return
        phi = np.stack([qd, np.tanh(qd / cfg.eps)], axis=1)[use]  # (n, 2)
        P, theta = self._P[use], self.theta[use]
        lam = cfg.forgetting
        Pphi = np.einsum("nij,nj->ni", P, phi)
        gain = Pphi / (lam + np.einsum("ni,ni->n", phi, Pphi))[:, None]
        err = d[use] - np.einsum("ni,ni->n", phi, theta)
        theta = np.clip(theta + gain * err[:, None], self._lo, self._hi)
        P = (P - np.einsum("ni,nj->nij", gain, Pphi)) / lam
        self._P[use], self.theta[use] = P, theta
        self.samples += int(use.sum())
        n_prev = self._count[use]
        self._count[use] = lam * n_prev + 1.0
        self._info[use] = lam * self._info[use] + qd[use] ** 2
        self._err2[use] = (lam * n_prev * self._err2[use] + err**2) / self._count[use]
        if cfg.gate_open > 0.0 and self._count.sum() >= cfg.gate_min_samples:
            # The statistic's lower confidence bound: each joint's (D gate_speed + F) has the variance
            # sigma_j^2 g^T P_j g (RLS: Cov(theta) = sigma^2 P, g = (gate_speed, 1)), the joints independent.
            w = self._info / self._info.sum()
            g = np.array([cfg.gate_speed, 1.0])
            var = self._err2 * np.einsum("i,nij,j->n", g, self._P, g)
            mean = float(w @ (self.theta @ g))
            self.gate_statistic = mean - cfg.gate_sigmas * float(np.sqrt(w**2 @ var))
            self.gate_statistic_max = max(self.gate_statistic_max, self.gate_statistic)
            if self.gate_is_open and self.gate_statistic < cfg.gate_close:
                self.gate_is_open = False
            elif not self.gate_is_open and self.gate_statistic > cfg.gate_open:
                self.gate_is_open = True
                if self.gate_opened_at is None:
                    self.gate_opened_at = float(t)

    def skip(self) -> None:
        """Drop the stored period (a command sent without :meth:`command`: the next update only stores)."""
        self._prev = None

    def command(self, q: np.ndarray, v: np.ndarray, t: float, cmd: JointCommand, free: np.ndarray) -> None:
        """Store the command sent at ``q``, ``v``, ``t`` (the start of the next period) and the joints
        ``free`` (nj,) of contact then."""
        self._prev = (q.copy(), v.copy(), float(t), cmd, free.copy())
