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


def _quintic(p0: float, v0: float, a0: float, pf: float, T: float) -> tuple[float, ...]:
    """The 6 coefficients of :func:`quintic_coefficients` for one column, in Python floats (a swing
    evaluation per foot and control tick: scalar arithmetic costs less than a dozen tiny numpy calls)."""
    h = pf - p0
    vT = v0 * T
    aT2 = a0 * T * T
    inv3 = 0.5 / T**3
    inv4 = inv3 / T
    inv5 = inv4 / T
    return (
        p0,
        v0,
        0.5 * a0,
        (20.0 * h - 12.0 * vT - 3.0 * aT2) * inv3,
        (-30.0 * h + 16.0 * vT + 3.0 * aT2) * inv4,
        (12.0 * h - 6.0 * vT - aT2) * inv5,
    )


def _eval(c: tuple[float, ...], tau: float) -> tuple[float, float, float]:
    """(p, v, a) of ``sum_i c_i tau^i`` (Horner)."""
    c0, c1, c2, c3, c4, c5 = c
    p = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
    v = c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5)))
    a = 2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5))
    return p, v, a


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
        p0 = [float(x) for x in p_liftoff_world]
        v0 = [0.0] * 3 if v_liftoff_world is None else [float(x) for x in v_liftoff_world]
        a0 = [0.0] * 3 if a_liftoff_world is None else [float(x) for x in a_liftoff_world]
        self.z_liftoff = p0[2]
        self.p_touchdown_world = np.asarray(p_touchdown_world, dtype=float).copy()
        self._pf = [float(x) for x in self.p_touchdown_world]
        self._plan(0.0, p0, v0, a0)

    @property
    def z_apex(self) -> float:
        """Apex height [m]."""
        return max(self.z_liftoff, self._pf[2]) + self.config.lift_height

    def _plan(self, t: float, p, v, a) -> None:
        """Re-plan every segment that has not ended from the state (p, v, a) (3 floats each) at time t."""
        T, t_apex = self.duration_s, self.t_apex
        pf = self._pf
        if T - t <= _MIN_REPLAN_TIME:
            return
        # Columns x, y, z-up, z-down (see the module docstring).
        if t < t_apex - _MIN_REPLAN_TIME:
            z_apex = self.z_apex
            self._c_up, self._t0_up = _quintic(p[2], v[2], a[2], z_apex, t_apex - t), t
            self._c_down, self._t0_down = _quintic(z_apex, 0.0, 0.0, pf[2], T - t_apex), t_apex
        elif t >= t_apex:
            self._c_down, self._t0_down = _quintic(p[2], v[2], a[2], pf[2], T - t), t
        self._c_x = _quintic(p[0], v[0], a[0], pf[0], T - t)
        self._c_y = _quintic(p[1], v[1], a[1], pf[1], T - t)
        self._t0_xy = t

    def _state(self, t: float) -> tuple[tuple[float, float, float], ...]:
        """((px, py, pz), (vx, vy, vz), (ax, ay, az)) at t (already clamped)."""
        tau = t - self._t0_xy
        x, y = _eval(self._c_x, tau), _eval(self._c_y, tau)
        z = _eval(self._c_up, t - self._t0_up) if t < self.t_apex else _eval(self._c_down, t - self._t0_down)
        return (x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2])

    def evaluate(self, t: float) -> SwingState:
        """Foot reference at time ``t`` since lift-off [s]; clamped to [0, duration_s].

        After touchdown it holds the foothold with zero velocity and acceleration.
        """
        p, v, a = self._state(min(max(float(t), 0.0), self.duration_s))
        return SwingState(np.array(p), np.array(v), np.array(a))

    def retarget(self, t: float, p_touchdown_world: np.ndarray) -> bool:
        """Move the foothold at time ``t`` since lift-off, continuously in position, velocity, acceleration.

        Returns:
            True if the trajectory was re-planned; False if the request came within
            ``config.retarget_freeze_s`` of touchdown (the old foothold is kept).
        """
        return self.retarget_evaluate(t, p_touchdown_world)[0]

    def retarget_evaluate(self, t: float, p_touchdown_world) -> tuple[bool, tuple[tuple[float, float, float], ...]]:
        """:meth:`retarget` at ``t``, then the reference at ``t`` as ((p), (v), (a)) float triples [world].

        The re-planned trajectory starts from the state at ``t``, so its value there is that state: one
        evaluation serves both (what the classical controller calls every tick for every swing foot).
        """
        t = min(max(float(t), 0.0), self.duration_s)
        state = self._state(t)
        if self.duration_s - t < self.config.retarget_freeze_s:
            return False, state
        self.p_touchdown_world = np.asarray(p_touchdown_world, dtype=float).copy()
        self._pf = [float(x) for x in self.p_touchdown_world]
        self._plan(t, *state)
        return True, state
