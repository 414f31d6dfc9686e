"""Named observation terms: raw quantities, then noise, scale, clip and history stacking.

Observation sources (one column per source; ``nj`` joints, ``nf`` feet, ``nc`` contact points):

=====================  ========  =====================================================  =========
source                 dim       meaning                                                group
=====================  ========  =====================================================  =========
ang_vel_body           3         IMU angular velocity, base frame [rad/s]               policy
projected_gravity      3         unit gravity direction, base frame                     policy
command                3         (vx [m/s], vy [m/s], yaw_rate [rad/s]), heading frame  policy
joint_pos_rel          nj        q - q_nominal [rad]                                    policy
joint_vel              nj        qd [rad/s]                                             policy
last_action            nj        previous policy action (raw, unscaled)                 policy
classical_q_des_rel    nj        classical q_des - q_nominal [rad]                      policy
gait_phase_sin/_cos    nf        sin / cos of the classical gait phase of each foot     policy
contact_plan           nf        1 where the classical gait plans stance                policy
lin_vel_body           3         base linear velocity, base frame [m/s]                 critic
base_height            1         base height above the floor [m]                        critic
foot_contact           nf        1 where a foot touches the floor                       critic
contact_forces         3 nc      floor force on each contact point / (m g), world       critic
friction               1         floor friction coefficient                             critic
payload                4         payload [kg] / 10 and its position in the base [m]     critic
push_force             3         push on the base / (m g), heading frame                critic
actuator_gains         3         motor strength, kp scale, kd scale                     critic
=====================  ========  =====================================================  =========

Terms are laid out in the order of the config, each as ``history`` blocks newest first; the
layout is named (:meth:`ObservationGroup.slice_of`), never sliced by magic numbers.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from rl_residual.config import ObsTermCfg
from robots import Robot
from robots.sim import RobotState

__all__ = ["GaitFeatures", "ObsContext", "ObservationGroup", "PrivilegedInfo", "compute_sources", "source_dims"]

_G = 9.81


@dataclass(frozen=True)
class GaitFeatures:
    """Gait information from a classical controller, each (n_feet,); zeros when it exposes none."""

    phase_sin: np.ndarray
    phase_cos: np.ndarray
    contact_plan: np.ndarray

    @classmethod
    def zeros(cls, n_feet: int) -> GaitFeatures:
        z = np.zeros(n_feet)
        return cls(z, z.copy(), z.copy())

    @classmethod
    def from_controller(
        cls, controller: object, n_feet: int, t: float, contact_foot_index: np.ndarray | None = None
    ) -> GaitFeatures:
        """Read ``controller.gait_features([t])`` if it exists; missing or mis-shaped keys give zeros.

        Per-contact-point values (G1: 4 points per foot) are reduced to feet with ``max`` through
        ``contact_foot_index`` (nc,).
        """
        fn = getattr(controller, "gait_features", None)
        if fn is None:
            return cls.zeros(n_feet)
        raw = (fn(t) if _takes_time(fn) else fn()) or {}

        def get(key: str) -> np.ndarray:
            v = np.asarray(raw.get(key, np.zeros(n_feet)), dtype=float).reshape(-1)
            if contact_foot_index is not None and v.shape == contact_foot_index.shape and v.size != n_feet:
                per_foot = np.full(n_feet, -np.inf)
                np.maximum.at(per_foot, contact_foot_index, v)
                v = per_foot
            return v if v.shape == (n_feet,) and np.all(np.isfinite(v)) else np.zeros(n_feet)

        return cls(get("phase_sin"), get("phase_cos"), get("contact_plan"))


_TAKES_TIME: dict[type, bool] = {}


def _takes_time(fn: Callable) -> bool:
    """Whether ``gait_features`` wants the time (``gait_features(t)``) or nothing (``gait_features()``)."""
    key = type(getattr(fn, "__self__", fn))
    if key not in _TAKES_TIME:
        params = inspect.signature(fn).parameters.values()
        _TAKES_TIME[key] = any(
            p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params
        )
    return _TAKES_TIME[key]


@dataclass(frozen=True)
class PrivilegedInfo:
    """Simulation parameters only the critic may see.

    Attributes:
        friction: floor friction coefficient. payload_kg: added base mass [kg].
        payload_com_body: (3,) payload position in the base frame [m].
        push_force_heading: (3,) current push on the base, heading frame [N].
        gains: (3,) motor strength, kp scale, kd scale.
    """

    friction: float
    payload_kg: float
    payload_com_body: np.ndarray
    push_force_heading: np.ndarray
    gains: np.ndarray

    @classmethod
    def nominal(cls, friction: float) -> PrivilegedInfo:
        return cls(friction, 0.0, np.zeros(3), np.zeros(3), np.ones(3))


@dataclass
class ObsContext:
    """Everything the observation sources are computed from, at one policy step.

    Attributes:
        state: true (noiseless) robot state; its ``command`` is the velocity command.
        q_joints_nominal: (nj,) [rad]. q_des_classical: (nj,) last classical target [rad] (None: no
            classical controller, the term is q_nominal, i.e. zeros). gait: see :class:`GaitFeatures`.
        last_action: (nj,) previous action. privileged: see :class:`PrivilegedInfo`.
        mass: total nominal robot mass [kg] (force normalisation).
    """

    state: RobotState
    q_joints_nominal: np.ndarray
    q_des_classical: np.ndarray | None
    gait: GaitFeatures
    last_action: np.ndarray
    privileged: PrivilegedInfo
    mass: float


def _q_des_rel(c: ObsContext) -> np.ndarray:
    if c.q_des_classical is None:
        return np.zeros_like(c.q_joints_nominal)
    return c.q_des_classical - c.q_joints_nominal


_SOURCES: dict[str, Callable[[ObsContext], np.ndarray]] = {
    "ang_vel_body": lambda c: c.state.w_base_body,
    "projected_gravity": lambda c: c.state.gravity_body,
    "command": lambda c: c.state.command,
    "joint_pos_rel": lambda c: c.state.q_joints - c.q_joints_nominal,
    "joint_vel": lambda c: c.state.qd_joints,
    "last_action": lambda c: c.last_action,
    "classical_q_des_rel": _q_des_rel,
    "gait_phase_sin": lambda c: c.gait.phase_sin,
    "gait_phase_cos": lambda c: c.gait.phase_cos,
    "contact_plan": lambda c: c.gait.contact_plan,
    "lin_vel_body": lambda c: c.state.v_base_body,
    "base_height": lambda c: c.state.p_base_world[2:3],
    "foot_contact": lambda c: c.state.foot_contact.astype(float),
    "contact_forces": lambda c: c.state.f_contact_world.reshape(-1) / (c.mass * _G),
    "friction": lambda c: np.array([c.privileged.friction]),
    # kg / 10 keeps the payload term O(1) next to the positions in metres.
    "payload": lambda c: np.concatenate([[c.privileged.payload_kg / 10.0], c.privileged.payload_com_body]),
    "push_force": lambda c: c.privileged.push_force_heading / (c.mass * _G),
    "actuator_gains": lambda c: c.privileged.gains,
}


def source_dims(robot: Robot) -> dict[str, int]:
    """Dimension of every observation source for ``robot``."""
    nj, nf, nc = robot.nj, len(robot.config.feet), len(robot.contact_names)
    return {
        "ang_vel_body": 3,
        "projected_gravity": 3,
        "command": 3,
        "joint_pos_rel": nj,
        "joint_vel": nj,
        "last_action": nj,
        "classical_q_des_rel": nj,
        "gait_phase_sin": nf,
        "gait_phase_cos": nf,
        "contact_plan": nf,
        "lin_vel_body": 3,
        "base_height": 1,
        "foot_contact": nf,
        "contact_forces": 3 * nc,
        "friction": 1,
        "payload": 4,
        "push_force": 3,
        "actuator_gains": 3,
    }


def compute_sources(ctx: ObsContext, names: tuple[str, ...] | set[str]) -> dict[str, np.ndarray]:
    """Raw (noiseless, unscaled) values of the named sources, float arrays."""
    return {n: np.asarray(_SOURCES[n](ctx), dtype=float) for n in names}


@dataclass(frozen=True)
class TermSlot:
    """Where one term lies in the flat group vector: ``[start, stop)`` = ``history`` blocks of ``dim``."""

    name: str
    dim: int
    history: int
    start: int

    @property
    def stop(self) -> int:
        return self.start + self.dim * self.history


class ObservationGroup:
    """One observation group (``policy`` or ``critic``): flat float32 vector of stacked terms.

    Each instance holds the history of one environment; :meth:`reset` fills every history slot
    with the current value (no zero padding that would look like a different state).

    Internally the current values of all terms form one vector (noise, scale and clip are applied
    to it at once) and a ring of the last ``max(history)`` such vectors; the output is gathered
    from the ring with an index array built once from the named layout.

    Args:
        name: group name. terms: the terms, in layout order. dims: source -> dimension
            (:func:`source_dims`).
    """

    def __init__(self, name: str, terms: tuple[ObsTermCfg, ...], dims: Mapping[str, int]) -> None:
        self.name = name
        self.terms = terms
        self.slots: dict[str, TermSlot] = {}
        scale, noise, clip, cur_start = [], [], [], []
        start = cur = 0
        for t in terms:
            dim = dims[t.source]
            s = np.asarray(t.scale, dtype=float)
            if s.ndim == 0:
                s = np.full(dim, float(s))
            elif s.shape != (dim,):
                raise ValueError(f"term {t.name}: scale has {s.size} entries, the source has dimension {dim}")
            scale.append(s)
            noise.append(np.full(dim, t.noise_std))
            clip.append(np.full(dim, t.clip))
            cur_start.append(cur)
            self.slots[t.name] = TermSlot(t.name, dim, t.history, start)
            start = self.slots[t.name].stop
            cur += dim
        self.size = start
        self.sources = tuple(t.source for t in terms)
        self._scale = np.concatenate(scale)  # (n_cur,)
        self._noise_std = np.concatenate(noise)
        self._clip = np.concatenate(clip)
        self._noisy = bool(self._noise_std.any())
        self._h_max = max(t.history for t in terms)
        self._ring = np.zeros((self._h_max, cur))  # row 0 = newest
        # Output entry j = ring[age[j], column[j]]: term blocks newest first, in layout order.
        age, column = [], []
        for t, c0 in zip(terms, cur_start):
            dim = self.slots[t.name].dim
            for h in range(t.history):
                age.extend([h] * dim)
                column.extend(range(c0, c0 + dim))
        self._gather = np.asarray(age) * cur + np.asarray(column)

    def slice_of(self, name: str) -> slice:
        """Slice of term ``name`` (all its history blocks) in the flat vector."""
        if name not in self.slots:
            raise KeyError(f"group {self.name!r} has no term {name!r}; terms: {', '.join(self.slots)}")
        s = self.slots[name]
        return slice(s.start, s.stop)

    def layout(self) -> list[dict]:
        """Named layout, for metadata and docs."""
        return [{"name": s.name, "dim": s.dim, "history": s.history, "start": s.start} for s in self.slots.values()]

    def _current(self, values: Mapping[str, np.ndarray], rng: np.random.Generator | None, level: float) -> np.ndarray:
        v = np.concatenate([values[src] for src in self.sources])
        if rng is not None and self._noisy and level > 0.0:
            v = v + rng.standard_normal(v.shape) * (self._noise_std * level)
        return np.clip(v * self._scale, -self._clip, self._clip)

    def reset(
        self, values: Mapping[str, np.ndarray], rng: np.random.Generator | None = None, noise_level: float = 0.0
    ) -> np.ndarray:
        """Start a new episode at ``values`` (source -> raw value); returns the flat (size,) float32 vector."""
        self._ring[:] = self._current(values, rng, noise_level)
        return self._flat()

    def compute(
        self, values: Mapping[str, np.ndarray], rng: np.random.Generator | None = None, noise_level: float = 0.0
    ) -> np.ndarray:
        """Push the current ``values`` into the history; returns the flat (size,) float32 vector."""
        if self._h_max > 1:
            self._ring[1:] = self._ring[:-1].copy()
        self._ring[0] = self._current(values, rng, noise_level)
        return self._flat()

    def _flat(self) -> np.ndarray:
        return self._ring.reshape(-1)[self._gather].astype(np.float32)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-entry (low, high) bounds, from the terms' clips (Gymnasium spaces)."""
        high = np.concatenate([np.full(s.dim * s.history, t.clip) for t, s in zip(self.terms, self.slots.values())])
        return (-high).astype(np.float32), high.astype(np.float32)
