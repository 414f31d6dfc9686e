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
        enabled: estimate joint friction online and feed it forward (``ClassicalConfig.friction_observer``,
            ``hwbc run --friction-observer``). Off by default: it keeps the Go2 trot and the G1 walk up
            under unknown friction, but on the frictionless plant it costs tracking under actuator
            latency and sensor noise (the residual model assumes neither) and the G1's 100 N push
            falls with it (docs/results/plant_realism.md, "Unknown joint friction").
        forgetting: RLS forgetting factor per used sample (0.998 at 250 Hz: a memory of ~2 s of samples).
        initial_variance: initial parameter variance of the RLS [(N m s/rad)^2, (N m)^2]: how fast the
            first samples move the estimate.
        max_damping: upper bound of the estimated D [N m s/rad] (lower bound 0: friction never drives).
        max_coulomb: upper bound of the estimated F [N m] (lower bound 0).
        max_residual: samples with |d| above this [N m] are skipped (impacts, slips).
        min_speed: samples with |qd| below this [rad/s] are skipped (near rest dry friction sticks: any
            torque below F, not ``F sign(qd)``).
        eps: velocity scale of the smooth sign [rad/s], as ``JointFrictionModel.eps``.
    """

    enabled: bool = False
    forgetting: float = 0.998
    initial_variance: float = 1.0
    max_damping: float = 5.0
    max_coulomb: float = 1.0
    max_residual: float = 5.0
    min_speed: float = 0.0
    eps: float = 0.05

    def __post_init__(self) -> None:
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

    def skip(self) -> None:
        """Drop the stored period (a command sent without :meth:`command`: the next update only stores)."""
        self._prev = None

    def command(self, q: np.ndarray, v: np.ndarray, t: float, cmd: JointCommand, free: np.ndarray) -> None:
        """Store the command sent at ``q``, ``v``, ``t`` (the start of the next period) and the joints
        ``free`` (nj,) of contact then."""
        self._prev = (q.copy(), v.copy(), float(t), cmd, free.copy())
