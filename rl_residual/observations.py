"""Named observation terms: one registry (:data:`OBS_TERMS`), then noise, scale, clip and history stacking.

Every observation term is declared once, in :data:`OBS_TERMS`: its function of the
:class:`ObsContext`, its dimension, its left-right mirror rule (:mod:`rl_residual.symmetry`), whether
it is privileged (critic only) and whether it needs a classical base controller. The valid-name lists
and checks of :mod:`rl_residual.config`, the mirror maps and the external-policy adapter's terms
(:mod:`hwbc.external_policy`) are derived from it; this table is generated from it
(:func:`observation_table`, checked by a test). ``nj`` joints, ``nf`` feet, ``nc`` contact points;
group ``policy`` terms may be policy observations, ``critic`` ones only critic observations,
``external`` ones only the adapter provides; ``classical`` terms are dropped in ``pure_rl``.

===================  ====  ===============================================================  ========  =========
term                 dim   meaning                                                          group     needs
===================  ====  ===============================================================  ========  =========
ang_vel_body         3     IMU angular velocity, base frame [rad/s]                         policy
projected_gravity    3     unit gravity direction, base frame                               policy
command              3     (vx [m/s], vy [m/s], yaw_rate [rad/s]), heading frame            policy
joint_pos_rel        nj    q - q_nominal [rad]                                              policy
joint_vel            nj    qd [rad/s]                                                       policy
last_action          nj    previous policy action (raw, unscaled)                           policy
classical_q_des_rel  nj    classical q_des - q_nominal [rad]                                policy    classical
gait_phase_sin       nf    sin of the classical gait phase of each foot                     policy    classical
gait_phase_cos       nf    cos of the classical gait phase of each foot                     policy    classical
contact_plan         nf    1 where the classical gait plans stance                          policy    classical
lin_vel_estimated    3     base linear velocity from the state estimator, base frame [m/s]  policy
lin_vel_body         3     base linear velocity, base frame [m/s]                           critic
base_height          1     base height above the floor [m]                                  critic
foot_contact         nf    1 where a foot touches the floor                                 critic
contact_forces       3 nc  floor force on each contact point / (m g), world                 critic
friction             1     floor friction coefficient                                       critic
payload              4     payload [kg] / 10 and its position in the base [m]               critic
push_force           3     push on the base / (m g), heading frame                          critic
actuator_gains       3     motor strength, kp scale, kd scale                               critic
gait_clock           2     sin, cos of 2 pi phase of a gait clock (external policies)       external
===================  ====  ===============================================================  ========  =========

Terms are laid out in the order of the config, each as ``history`` blocks newest first; the
layout is named (:meth:`ObservationGroup.slice_of`), never sliced by magic numbers.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robots import Robot
from robots.sim import RobotState
from robots.symmetry import POLAR_SIGN, PSEUDO_SIGN

if TYPE_CHECKING:
    from rl_residual.config import ObsTermCfg

__all__ = [
    "NC3",
    "NF",
    "NJ",
    "OBS_TERMS",
    "GaitFeatures",
    "ObsContext",
    "ObsTerm",
    "ObservationGroup",
    "PerRobot",
    "PrivilegedInfo",
    "compute_sources",
    "group_size",
    "observation_table",
    "source_dims",
]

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
    """Everything the observation terms are computed from, at one policy step.

    Attributes:
        state: robot state (the env: for the policy group what the controllers read, the estimator's on
            an estimated state (``EnvCfg.state``), for the critic group the truth; the external-policy
            adapter: the state the harness gives the controller); its ``command`` is the velocity command.
        q_joints_nominal: (nj,) reference angles of ``joint_pos_rel`` [rad]. q_des_classical: (nj,) last
            classical target [rad] (None: no classical controller, the term is zeros). gait: see
            :class:`GaitFeatures`.
        last_action: (nj,) previous action. privileged: see :class:`PrivilegedInfo`.
        mass: total nominal robot mass [kg] (force normalisation).
        clock_phase: phase in [0, 1) of a gait clock (``gait_clock``); None = no clock (the env: its
            gait comes from the classical controller).
    """

    state: RobotState
    q_joints_nominal: np.ndarray
    q_des_classical: np.ndarray | None
    gait: GaitFeatures
    last_action: np.ndarray
    privileged: PrivilegedInfo
    mass: float
    clock_phase: float | None = None


@dataclass(frozen=True)
class PerRobot:
    """A dimension that depends on the robot: ``fn(robot) -> int``, written ``symbol`` in the tables."""

    symbol: str
    fn: Callable[[Robot], int]

    def __call__(self, robot: Robot) -> int:
        return int(self.fn(robot))


NJ = PerRobot("nj", lambda r: r.nj)  # one value per joint, in the robot's joint order
NF = PerRobot("nf", lambda r: len(r.config.feet))  # one value per foot
NC3 = PerRobot("3 nc", lambda r: 3 * len(r.contact_names))  # a 3-vector per contact point

#: A mirror rule: "joints" (the joint map: twin joint, axis sign), "feet" (the foot map), "contact_vectors"
#: (3 per contact point, world frame: a polar vector at the twin point), or a sign vector (dim,) for a
#: vector that stays where it is. See :mod:`rl_residual.symmetry`.
MirrorRule = str | np.ndarray


def _signs(*s: float) -> np.ndarray:
    a = np.array(s, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class ObsTerm:
    """One observation term, declared once in :data:`OBS_TERMS`.

    Attributes:
        name: the term's name (= ``ObsTermCfg.source``).
        fn: ``ObsContext -> (dim,)`` raw value (noiseless, unscaled).
        dim: its size, an int or a :class:`PerRobot` (``robot -> int``).
        mirror: how the left-right mirror acts on it (:data:`MirrorRule`); None = no rule.
        doc: meaning, frame and unit (the observation table).
        privileged: simulation ground truth or a randomised parameter: critic only.
        needs_classical: read from the classical controller (dropped where none runs, ``pure_rl``).
        needs_clock: reads :attr:`ObsContext.clock_phase` (external policies; not an env source).
    """

    name: str
    fn: Callable[[ObsContext], np.ndarray]
    dim: int | PerRobot
    mirror: MirrorRule | None
    doc: str
    privileged: bool = False
    needs_classical: bool = False
    needs_clock: bool = False

    def dim_for(self, robot: Robot) -> int:
        """The term's size for ``robot``."""
        return self.dim(robot) if isinstance(self.dim, PerRobot) else int(self.dim)

    @property
    def dim_symbol(self) -> str:
        return self.dim.symbol if isinstance(self.dim, PerRobot) else str(self.dim)


def _q_des_rel(c: ObsContext) -> np.ndarray:
    if c.q_des_classical is None:
        return np.zeros_like(c.q_joints_nominal)
    return c.q_des_classical - c.q_joints_nominal


def _gait_clock(c: ObsContext) -> np.ndarray:
    if c.clock_phase is None:
        raise ValueError("the gait_clock observation term needs a gait clock (ObsContext.clock_phase)")
    return np.array([np.sin(2.0 * np.pi * c.clock_phase), np.cos(2.0 * np.pi * c.clock_phase)])


def _register(*terms: ObsTerm) -> dict[str, ObsTerm]:
    out: dict[str, ObsTerm] = {}
    for t in terms:
        if t.name in out:
            raise ValueError(f"observation term {t.name!r} registered twice")
        out[t.name] = t
    return out


#: Every observation term, in the order of the tables and of the valid-name lists.
OBS_TERMS: dict[str, ObsTerm] = _register(
    ObsTerm("ang_vel_body", lambda c: c.state.w_base_body, 3, PSEUDO_SIGN, "IMU angular velocity, base frame [rad/s]"),
    ObsTerm("projected_gravity", lambda c: c.state.gravity_body, 3, POLAR_SIGN, "unit gravity direction, base frame"),
    ObsTerm(
        "command",
        lambda c: c.state.command,
        3,
        _signs(1.0, -1.0, -1.0),
        "(vx [m/s], vy [m/s], yaw_rate [rad/s]), heading frame",
    ),
    ObsTerm("joint_pos_rel", lambda c: c.state.q_joints - c.q_joints_nominal, NJ, "joints", "q - q_nominal [rad]"),
    ObsTerm("joint_vel", lambda c: c.state.qd_joints, NJ, "joints", "qd [rad/s]"),
    ObsTerm("last_action", lambda c: c.last_action, NJ, "joints", "previous policy action (raw, unscaled)"),
    ObsTerm("classical_q_des_rel", _q_des_rel, NJ, "joints", "classical q_des - q_nominal [rad]", needs_classical=True),
    ObsTerm(
        "gait_phase_sin",
        lambda c: c.gait.phase_sin,
        NF,
        "feet",
        "sin of the classical gait phase of each foot",
        needs_classical=True,
    ),
    ObsTerm(
        "gait_phase_cos",
        lambda c: c.gait.phase_cos,
        NF,
        "feet",
        "cos of the classical gait phase of each foot",
        needs_classical=True,
    ),
    ObsTerm(
        "contact_plan",
        lambda c: c.gait.contact_plan,
        NF,
        "feet",
        "1 where the classical gait plans stance",
        needs_classical=True,
    ),
    ObsTerm(
        "lin_vel_estimated",
        lambda c: c.state.v_base_body,
        3,
        POLAR_SIGN,
        "base linear velocity from the state estimator, base frame [m/s]",
    ),
    ObsTerm(
        "lin_vel_body",
        lambda c: c.state.v_base_body,
        3,
        POLAR_SIGN,
        "base linear velocity, base frame [m/s]",
        privileged=True,
    ),
    ObsTerm(
        "base_height",
        lambda c: c.state.p_base_world[2:3],
        1,
        _signs(1.0),
        "base height above the floor [m]",
        privileged=True,
    ),
    ObsTerm(
        "foot_contact",
        lambda c: c.state.foot_contact.astype(float),
        NF,
        "feet",
        "1 where a foot touches the floor",
        privileged=True,
    ),
    ObsTerm(
        "contact_forces",
        lambda c: c.state.f_contact_world.reshape(-1) / (c.mass * _G),
        NC3,
        "contact_vectors",
        "floor force on each contact point / (m g), world",
        privileged=True,
    ),
    ObsTerm(
        "friction",
        lambda c: np.array([c.privileged.friction]),
        1,
        _signs(1.0),
        "floor friction coefficient",
        privileged=True,
    ),
    ObsTerm(
        "payload",
        # kg / 10 keeps the payload term O(1) next to the positions in metres.
        lambda c: np.concatenate([[c.privileged.payload_kg / 10.0], c.privileged.payload_com_body]),
        4,
        _signs(1.0, 1.0, -1.0, 1.0),  # (mass, x, y, z in the base frame)
        "payload [kg] / 10 and its position in the base [m]",
        privileged=True,
    ),
    ObsTerm(
        "push_force",
        lambda c: c.privileged.push_force_heading / (c.mass * _G),
        3,
        POLAR_SIGN,
        "push on the base / (m g), heading frame",
        privileged=True,
    ),
    ObsTerm(
        "actuator_gains",
        lambda c: c.privileged.gains,
        3,
        _signs(1.0, 1.0, 1.0),
        "motor strength, kp scale, kd scale",
        privileged=True,
    ),
    # The half-period shift of a one-clock biped gait (left swing <-> right swing): sin, cos flip.
    ObsTerm(
        "gait_clock",
        _gait_clock,
        2,
        _signs(-1.0, -1.0),
        "sin, cos of 2 pi phase of a gait clock (external policies)",
        needs_clock=True,
    ),
)


def source_dims(robot: Robot) -> dict[str, int]:
    """Dimension of every observation term for ``robot``."""
    return {name: t.dim_for(robot) for name, t in OBS_TERMS.items()}


def group_size(terms: tuple[ObsTermCfg, ...], robot: Robot) -> int:
    """Length of the flat vector of a group of ``terms`` for ``robot`` (history blocks included)."""
    return sum(OBS_TERMS[t.source].dim_for(robot) * t.history for t in terms)


def compute_sources(ctx: ObsContext, names: tuple[str, ...] | set[str]) -> dict[str, np.ndarray]:
    """Raw (noiseless, unscaled) values of the named terms, float arrays."""
    terms = OBS_TERMS
    return {n: np.asarray(terms[n].fn(ctx), dtype=float) for n in names}


def observation_table() -> str:
    """The observation table of the module docstring, generated from :data:`OBS_TERMS` (a test checks
    that the docstring holds it)."""
    rows = [
        (
            t.name,
            t.dim_symbol,
            t.doc,
            "critic" if t.privileged else "external" if t.needs_clock else "policy",
            "classical" if t.needs_classical else "",
        )
        for t in OBS_TERMS.values()
    ]
    head = ("term", "dim", "meaning", "group", "needs")
    widths = [max(len(r[i]) for r in (head, *rows)) for i in range(len(head))]
    rule = "  ".join("=" * w for w in widths)

    def line(r: tuple[str, ...]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()

    return "\n".join([rule, line(head), rule, *(line(r) for r in rows), rule])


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
        self._neg_clip = -self._clip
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
        v *= self._scale
        # np.clip(v, -clip, clip) without its wrapper (the same min(max(v, lo), hi)), in place.
        np.maximum(v, self._neg_clip, out=v)
        return np.minimum(v, self._clip, out=v)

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
