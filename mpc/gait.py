"""Periodic gaits as data, and a scheduler that turns time into contact flags and phases.

A foot's cycle phase ``phi in [0, 1)`` starts at touchdown (``phi = 0``); the foot is in stance for
``phi < duty_factor`` and in swing for ``phi >= duty_factor``. Foot ``i`` touches down at
``t = (phase_offsets[i] + n) * period_s`` for every integer ``n``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GAITS", "Gait", "GaitScheduler", "available_gaits", "get_gait"]

# Phases within this distance of a boundary are snapped to it, so that t = k * dt sampling on an
# exact multiple of the period does not flip a contact flag through float round-off.
_PHASE_EPS = 1e-9


@dataclass(frozen=True)
class Gait:
    """A periodic gait.

    Attributes:
        name: registry name.
        period_s: cycle duration [s].
        duty_factor: fraction of the cycle each foot spends in stance, in (0, 1]; 1 means always in
            contact.
        phase_offsets: (n_feet,) touchdown time of each foot as a fraction of the period, in [0, 1),
            in the robot's foot order (Go2: FL, FR, RL, RR; G1: left, right).
    """

    name: str
    period_s: float
    duty_factor: float
    phase_offsets: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError(f"gait {self.name!r}: period_s must be positive, got {self.period_s}")
        if not 0.0 < self.duty_factor <= 1.0:
            raise ValueError(f"gait {self.name!r}: duty_factor must be in (0, 1], got {self.duty_factor}")
        if len(self.phase_offsets) == 0:
            raise ValueError(f"gait {self.name!r}: phase_offsets must name at least one foot")
        if any(not 0.0 <= o < 1.0 for o in self.phase_offsets):
            raise ValueError(f"gait {self.name!r}: phase_offsets must be in [0, 1), got {self.phase_offsets}")

    @property
    def n_feet(self) -> int:
        return len(self.phase_offsets)

    @property
    def stance_duration(self) -> float:
        """Stance time of each foot per cycle [s]."""
        return self.duty_factor * self.period_s

    @property
    def swing_duration(self) -> float:
        """Swing time of each foot per cycle [s] (0 for a gait that never lifts a foot)."""
        return (1.0 - self.duty_factor) * self.period_s


def _registry(*gaits: Gait) -> dict[int, dict[str, Gait]]:
    out: dict[int, dict[str, Gait]] = {}
    for g in gaits:
        out.setdefault(g.n_feet, {})[g.name] = g
    return out


#: Gaits by number of feet, then name. Quadruped offsets are in the order FL, FR, RL, RR.
GAITS: dict[int, dict[str, Gait]] = _registry(
    Gait("stand", 0.5, 1.0, (0.0, 0.0, 0.0, 0.0)),
    # MIT trot: 10 segments of 26 ms, diagonal pairs (FL, RR) and (FR, RL) half a period apart.
    Gait("trot", 0.5, 0.5, (0.0, 0.5, 0.5, 0.0)),
    # Longer stance than swing: short four-foot support phases between the diagonal pairs.
    Gait("walking_trot", 0.5, 0.6, (0.0, 0.5, 0.5, 0.0)),
    Gait("pace", 0.5, 0.5, (0.0, 0.5, 0.0, 0.5)),
    Gait("bound", 0.4, 0.5, (0.0, 0.0, 0.5, 0.5)),
    # All four feet together, with a flight phase of (1 - duty) * period between stances.
    Gait("pronk", 0.3, 0.5, (0.0, 0.0, 0.0, 0.0)),
    # Static walk (crawl), one foot in swing at a time in the lateral sequence RL, FL, RR, FR (the support
    # triangles of two successive swings overlap, so the CoM shifts once per side), with four-foot
    # phases of (duty - 0.75) * period between the swings in which the MPC shifts it (the diagonal
    # sequence FL, RL, FR, RR with duty 0.75 asked it to cross a diagonal at once: tilt 0.4 rad).
    Gait("walk", 1.2, 0.85, (0.25, 0.75, 0.0, 0.5)),
    Gait("stand", 0.8, 1.0, (0.0, 0.0)),
    # Biped walk: duty > 0.5 gives two double-support phases of (duty - 0.5) * period each. G1: steps of
    # 0.35 s (0.28 s single support); with 0.4 s steps the lateral capture-point errors grew step to step.
    Gait("walk", 0.7, 0.6, (0.0, 0.5)),
)


def available_gaits(n_feet: int) -> tuple[str, ...]:
    """Names of the registered gaits for ``n_feet`` feet."""
    return tuple(sorted(GAITS.get(n_feet, {})))


def get_gait(name: str, n_feet: int) -> Gait:
    """The registered gait ``name`` for a robot with ``n_feet`` feet.

    Raises:
        ValueError: no such gait for that number of feet (the message lists the available ones).
    """
    gaits = GAITS.get(n_feet, {})
    if name not in gaits:
        listing = ", ".join(f"{n} feet: {list(available_gaits(n))}" for n in sorted(GAITS))
        raise ValueError(f"unknown gait {name!r} for {n_feet} feet; available gaits: {listing}")
    return gaits[name]


class GaitScheduler:
    """Contact flags and phases of a periodic gait as functions of time ``t`` [s].

    Every query is a pure function of ``t`` (no internal clock), so the MPC, the footstep planner and
    the WBC can ask about different instants without disturbing each other.
    """

    def __init__(self, gait: Gait) -> None:
        self.gait = gait
        self._offsets = np.asarray(gait.phase_offsets, dtype=float)  # (n_feet,)
        self._last_t: float | None = None
        self._last_phase = np.zeros(self._offsets.shape)

    @property
    def n_feet(self) -> int:
        return self.gait.n_feet

    @property
    def stance_duration(self) -> float:
        """Stance time per cycle [s]."""
        return self.gait.stance_duration

    @property
    def swing_duration(self) -> float:
        """Swing time per cycle [s]."""
        return self.gait.swing_duration

    @property
    def always_in_contact(self) -> bool:
        return self.gait.duty_factor >= 1.0

    def phase(self, t: float) -> np.ndarray:
        """(n_feet,) cycle phase of each foot in [0, 1); 0 at touchdown."""
        # A control step asks for the same instant several times (contacts, footholds, swing): the
        # last one is kept (the same t gives the same phases; a copy, so callers may write to it).
        if self._last_t is not None and isinstance(t, float) and t == self._last_t:
            return self._last_phase.copy()
        phi = self._phase_times(t)
        if isinstance(t, float):
            self._last_t, self._last_phase = t, phi.copy()
        return phi

    def _phase_times(self, t: float | np.ndarray) -> np.ndarray:
        """(..., n_feet) phases at the times t (any shape)."""
        phi = np.mod(np.asarray(t, dtype=float)[..., None] / self.gait.period_s - self._offsets, 1.0)
        return np.where(phi > 1.0 - _PHASE_EPS, 0.0, phi)

    def contact_state(self, t: float) -> np.ndarray:
        """(n_feet,) bool, True where the foot is scheduled in stance at time t."""
        return self._in_stance(self.phase(t))

    def _in_stance(self, phi: np.ndarray) -> np.ndarray:
        if self.always_in_contact:
            return np.ones(phi.shape, dtype=bool)
        return phi < self.gait.duty_factor - _PHASE_EPS

    def stance_phase(self, t: float) -> np.ndarray:
        """(n_feet,) progress through the current stance in [0, 1] (0 at touchdown); 0 for swing feet."""
        phi = self.phase(t)
        return np.where(self._in_stance(phi), phi / self.gait.duty_factor, 0.0)

    def swing_phase(self, t: float) -> np.ndarray:
        """(n_feet,) progress through the current swing in [0, 1] (0 at lift-off); 0 for stance feet."""
        phi = self.phase(t)
        if self.always_in_contact:
            return np.zeros(self.n_feet)
        swing = (phi - self.gait.duty_factor) / (1.0 - self.gait.duty_factor)
        return np.where(self._in_stance(phi), 0.0, np.clip(swing, 0.0, 1.0))

    def time_to_touchdown(self, t: float) -> np.ndarray:
        """(n_feet,) time until each foot's next touchdown [s].

        Swing feet: the remaining swing time. Stance feet: the remaining stance plus a full swing.
        ``inf`` for a gait that never lifts a foot.
        """
        if self.always_in_contact:
            return np.full(self.n_feet, np.inf)
        return (1.0 - self.phase(t)) * self.gait.period_s

    def time_since_liftoff(self, t: float) -> np.ndarray:
        """(n_feet,) time since the foot lifted off [s] for swing feet; 0 for stance feet."""
        phi = self.phase(t)
        return np.where(self._in_stance(phi), 0.0, (phi - self.gait.duty_factor) * self.gait.period_s)

    def contact_plan(self, t: float, dt: float, horizon: int) -> np.ndarray:
        """(horizon, n_feet) bool contact flags at ``t + k * dt``, k = 0 .. horizon - 1.

        Step k of the MPC holds its forces over ``[t + k dt, t + (k + 1) dt)``; its flag is the one at
        the start of the interval (MIT's segment convention).
        """
        if horizon < 1 or not dt > 0.0:
            raise ValueError(f"contact_plan needs horizon >= 1 and dt > 0, got {horizon}, {dt}")
        return self._in_stance(self._phase_times(t + dt * np.arange(horizon)))
