"""Swing-foot trajectories in the world frame, re-targetable mid-swing.

Why quintic polynomials rather than ruckig: a quintic is fixed by position, velocity and acceleration
at both ends over a *given* duration, so it takes exactly the swing time by construction (no time-
optimal profile to stretch), costs a few microseconds in closed form, and re-planning from the
current (p, v, a) keeps position, velocity *and* acceleration continuous when the foothold moves.

* xy: one quintic from the current state to the foothold, with zero velocity and acceleration at
  touchdown.
* z: two rest-to-rest quintics joined at the apex (``apex_fraction`` of the swing, velocity and
  acceleration zero there): up from the lift-off height to ``max(z_liftoff, z_touchdown) +
  lift_height``, then down to the touchdown height.

Time ``t`` is the time since lift-off [s], as given by ``GaitScheduler.time_since_liftoff``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["SwingConfig", "SwingState", "SwingTrajectory", "quintic_coefficients"]

# Below this remaining time a segment is not re-planned (its boundary value problem is singular).
_MIN_REPLAN_TIME = 1e-4


@dataclass(frozen=True)
class SwingConfig:
    """Swing trajectory shape.

    Attributes:
        lift_height: apex height above the higher of the lift-off and touchdown heights [m].
        apex_fraction: fraction of the swing duration at which the apex is reached, in (0, 1).
        retarget_freeze_s: a new foothold given less than this before touchdown is ignored, so a late
            change does not ask for an unbounded acceleration [s].
    """

    lift_height: float = 0.08
    apex_fraction: float = 0.5
    retarget_freeze_s: float = 0.03

    def __post_init__(self) -> None:
        if self.lift_height < 0.0:
            raise ValueError(f"lift_height must be >= 0, got {self.lift_height}")
        if not 0.0 < self.apex_fraction < 1.0:
            raise ValueError(f"apex_fraction must be in (0, 1), got {self.apex_fraction}")
        if self.retarget_freeze_s < 0.0:
            raise ValueError(f"retarget_freeze_s must be >= 0, got {self.retarget_freeze_s}")


class SwingState(NamedTuple):
    """Foot reference at one instant, world frame: position [m], velocity [m/s], acceleration [m/s^2]."""

    p_world: np.ndarray  # (3,)
    v_world: np.ndarray  # (3,)
    a_world: np.ndarray  # (3,)


def quintic_coefficients(
    p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, pf: np.ndarray, duration: float | np.ndarray
) -> np.ndarray:
    """(6, k) coefficients c of ``p(tau) = sum_i c_i tau^i`` from (p0, v0, a0) to (pf, 0, 0) in ``duration``.

    Args:
        p0, v0, a0, pf: (k,) initial position, velocity, acceleration and final position.
        duration: segment duration(s) [s] > 0, scalar or (k,).
    """
    T = duration
    h = pf - p0
    vT = v0 * T
    aT2 = a0 * T * T
    inv = 0.5 / T**3
    c = np.empty((6, h.shape[0]))
    c[0] = p0
    c[1] = v0
    c[2] = 0.5 * a0
    c[3] = (20.0 * h - 12.0 * vT - 3.0 * aT2) * inv
    inv = inv / T
    c[4] = (-30.0 * h + 16.0 * vT + 3.0 * aT2) * inv
    inv = inv / T
    c[5] = (12.0 * h - 6.0 * vT - aT2) * inv
    return c


def _basis(tau: float) -> np.ndarray:
    """(3, 6) rows: powers of tau and their first and second derivatives."""
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    return np.array(
        [
            [1.0, tau, t2, t3, t4, t4 * tau],
            [0.0, 1.0, 2.0 * tau, 3.0 * t2, 4.0 * t3, 5.0 * t4],
            [0.0, 0.0, 2.0, 6.0 * tau, 12.0 * t2, 20.0 * t3],
        ]
    )


class SwingTrajectory:
    """One foot's swing from lift-off to a foothold over a fixed duration.

    Args:
        p_liftoff_world: (3,) foot position at lift-off [m].
        p_touchdown_world: (3,) foothold [m].
        duration_s: swing duration [s] > 0.
        config: shape parameters.
        v_liftoff_world: (3,) foot velocity at lift-off [m/s] (default zero).
        a_liftoff_world: (3,) foot acceleration at lift-off [m/s^2] (default zero).
    """

    def __init__(
        self,
        p_liftoff_world: np.ndarray,
        p_touchdown_world: np.ndarray,
        duration_s: float,
        config: SwingConfig = SwingConfig(),
        v_liftoff_world: np.ndarray | None = None,
        a_liftoff_world: np.ndarray | None = None,
    ) -> None:
        if not duration_s > 0.0:
            raise ValueError(f"swing duration must be positive, got {duration_s}")
        self.config = config
        self.duration_s = float(duration_s)
        self.t_apex = config.apex_fraction * self.duration_s
        p0 = np.asarray(p_liftoff_world, dtype=float)
        v0 = np.zeros(3) if v_liftoff_world is None else np.asarray(v_liftoff_world, dtype=float)
        a0 = np.zeros(3) if a_liftoff_world is None else np.asarray(a_liftoff_world, dtype=float)
        self.z_liftoff = float(p0[2])
        self.p_touchdown_world = np.asarray(p_touchdown_world, dtype=float).copy()
        self._plan(0.0, p0, v0, a0)

    @property
    def z_apex(self) -> float:
        """Apex height [m]."""
        return max(self.z_liftoff, float(self.p_touchdown_world[2])) + self.config.lift_height

    def _plan(self, t: float, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """Re-plan every segment that has not ended from the state (p, v, a) at time t."""
        T, t_apex = self.duration_s, self.t_apex
        pf = self.p_touchdown_world
        z_apex = self.z_apex
        if T - t <= _MIN_REPLAN_TIME:
            return
        # One vectorised solve for the columns x, y, z-up, z-down (see the module docstring).
        if t < t_apex - _MIN_REPLAN_TIME:
            p0 = np.array([p[0], p[1], p[2], z_apex])
            v0 = np.array([v[0], v[1], v[2], 0.0])
            a0 = np.array([a[0], a[1], a[2], 0.0])
            p1 = np.array([pf[0], pf[1], z_apex, pf[2]])
            dur = np.array([T - t, T - t, t_apex - t, T - t_apex])
            c = quintic_coefficients(p0, v0, a0, p1, dur)
            self._c_up, self._t0_up = c[:, 2], t
            self._c_down, self._t0_down = c[:, 3], t_apex
        else:
            p0 = np.array([p[0], p[1], p[2]])
            v0 = np.array([v[0], v[1], v[2]])
            a0 = np.array([a[0], a[1], a[2]])
            c = quintic_coefficients(p0, v0, a0, pf, np.full(3, T - t))
            if t >= t_apex:
                self._c_down, self._t0_down = c[:, 2], t
        self._c_xy, self._t0_xy = c[:, :2], t

    def evaluate(self, t: float) -> SwingState:
        """Foot reference at time ``t`` since lift-off [s]; clamped to [0, duration_s].

        After touchdown it holds the foothold with zero velocity and acceleration.
        """
        t = min(max(float(t), 0.0), self.duration_s)
        B_xy = _basis(t - self._t0_xy)
        out = np.empty((3, 3))  # rows p, v, a; columns x, y, z
        out[:, :2] = B_xy @ self._c_xy
        if t < self.t_apex:
            out[:, 2] = _basis(t - self._t0_up) @ self._c_up
        else:
            out[:, 2] = _basis(t - self._t0_down) @ self._c_down
        return SwingState(out[0], out[1], out[2])

    def retarget(self, t: float, p_touchdown_world: np.ndarray) -> bool:
        """Move the foothold at time ``t`` since lift-off, continuously in position, velocity, acceleration.

        Returns:
            True if the trajectory was re-planned; False if the request came within
            ``config.retarget_freeze_s`` of touchdown (the old foothold is kept).
        """
        t = min(max(float(t), 0.0), self.duration_s)
        if self.duration_s - t < self.config.retarget_freeze_s:
            return False
        state = self.evaluate(t)
        self.p_touchdown_world = np.asarray(p_touchdown_world, dtype=float).copy()
        self._plan(t, state.p_world, state.v_world, state.a_world)
        return True
