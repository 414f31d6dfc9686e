"""Hard constraints of the whole-body QP and the contact set they depend on.

Decision vector ``x = [a (nv), f (3 ns)]``: generalised accelerations (free-flyer LOCAL convention)
and the world-frame forces of the ns stance contact points, in increasing contact-index order. A
:class:`Constraint` maps the state to rows over the whole x: equalities ``A x = b``
(:class:`EqualityTerm`) or double-sided inequalities ``l <= C x <= u`` (:class:`InequalityTerm`,
infinite bounds allowed).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from mpc import friction_pyramid_faces
from wbc.tasks import WBCState

__all__ = [
    "Constraint",
    "ContactAcceleration",
    "ContactSet",
    "EqualityTerm",
    "FloatingBaseDynamics",
    "FrictionPyramid",
    "InequalityTerm",
    "TorqueLimits",
]


class EqualityTerm(NamedTuple):
    """Rows ``A x = b``: A (k, n), b (k,)."""

    A: np.ndarray
    b: np.ndarray


class InequalityTerm(NamedTuple):
    """Rows ``l <= C x <= u``: C (k, n), l (k,), u (k,); +-inf for a missing side."""

    C: np.ndarray
    l: np.ndarray
    u: np.ndarray


class ContactSet:
    """Which contact points are in stance, and how their feet are held.

    Forces: one 3D world-frame force per stance point, ordered by contact index. Motion: a foot with a
    single stance point holds that point (3 rows, point contact); a foot with two or more stance points
    is held as a surface (6 rows on the foot frame), because zero acceleration of every corner of a
    rotating rigid foot is generally infeasible, while zero spatial acceleration of the foot is not.

    Attributes:
        stance: (nc,) bool stance flags.
        stance_idx: (ns,) indices of the stance points; nf = 3 ns force variables.
        point_frame_ids: (ns,) Pinocchio frame ids of the stance points.
        held: list of (frame_id, rows) with rows 3 (point, linear) or 6 (surface, linear + angular).
        swing_feet: indices of the feet with no stance point.
        Jc: (3 ns, nv) stacked LOCAL_WORLD_ALIGNED linear Jacobians of the stance points, set by
            :meth:`update`.
    """

    def __init__(
        self,
        stance: np.ndarray,
        contact_frame_ids: tuple[int, ...],
        contact_foot_index: np.ndarray,
        foot_frame_ids: tuple[int, ...],
        nv: int,
    ) -> None:
        stance = np.asarray(stance, dtype=bool)
        if stance.shape != (len(contact_frame_ids),):
            raise ValueError(f"stance must be ({len(contact_frame_ids)},) bool, got shape {stance.shape}")
        self.stance = stance
        self.stance_idx = np.flatnonzero(stance)
        self.ns = int(self.stance_idx.size)
        self.nf = 3 * self.ns
        self.nv = nv
        self.point_frame_ids = tuple(contact_frame_ids[i] for i in self.stance_idx)
        self.held: list[tuple[int, int]] = []
        self.swing_feet: list[int] = []
        for foot, foot_frame in enumerate(foot_frame_ids):
            on_ground = self.stance_idx[contact_foot_index[self.stance_idx] == foot]
            if on_ground.size == 0:
                self.swing_feet.append(foot)
            elif on_ground.size == 1:
                self.held.append((contact_frame_ids[on_ground[0]], 3))
            else:
                self.held.append((foot_frame, 6))
        self.n_held_rows = sum(r for _, r in self.held)
        self.eye_f = np.eye(self.nf)
        self.Jc = np.zeros((self.nf, nv))

    def update(self, state: WBCState) -> None:
        """Stack the stance-point Jacobians at the current state."""
        if self.ns:
            self.Jc = np.concatenate([state.frame_jacobian(f)[:3] for f in self.point_frame_ids])


class Constraint(ABC):
    """Maps the state and contact set to hard linear rows over x = [a, f]."""

    @abstractmethod
    def compute(self, state: WBCState, contacts: ContactSet) -> EqualityTerm | InequalityTerm:
        """Rows over the full x (n = nv + 3 ns columns)."""


class FloatingBaseDynamics(Constraint):
    """The 6 unactuated rows of the dynamics: ``M_b a - Jc_b^T f = -h_b`` (base wrench balance)."""

    def compute(self, state: WBCState, contacts: ContactSet) -> EqualityTerm:
        nv = contacts.nv
        A = np.empty((6, nv + contacts.nf))
        A[:, :nv] = state.M[:6]
        A[:, nv:] = contacts.Jc[:, :6].T
        A[:, nv:] *= -1.0
        return EqualityTerm(A, -state.h[:6])


class ContactAcceleration(Constraint):
    """Held contacts do not accelerate: ``J a + Jdot v = -kd J v`` (kd >= 0: velocity Baumgarte term [1/s]).

    Rows per held contact: 3 (point, world linear) or 6 (foot surface, world linear + angular).
    """

    def __init__(self, kd: float = 0.0) -> None:
        if not kd >= 0.0:
            raise ValueError(f"ContactAcceleration kd must be >= 0, got {kd}")
        self.kd = float(kd)

    def compute(self, state: WBCState, contacts: ContactSet) -> EqualityTerm:
        nv, nf = contacts.nv, contacts.nf
        A = np.zeros((contacts.n_held_rows, nv + nf))
        b = np.empty(contacts.n_held_rows)
        row = 0
        for fid, k in contacts.held:
            A[row : row + k, :nv] = state.frame_jacobian(fid)[:k]
            rhs = -state.frame_drift(fid)[:k]
            if self.kd > 0.0:
                rhs = rhs - self.kd * state.frame_velocity(fid)[:k]
            b[row : row + k] = rhs
            row += k
        return EqualityTerm(A, b)


class FrictionPyramid(Constraint):
    """Per stance point, flat ground with world-z normal: ``|f_x|, |f_y| <= mu f_z`` (``pyramid="box"``; or
    ``|f_x| + |f_y| <= mu f_z``, ``"diamond"``: :func:`mpc.friction_pyramid_faces`) and
    ``f_min <= f_z <= f_max`` [N]. Five rows per point (four pyramid faces, one normal bound)."""

    def __init__(self, mu: float, f_min: float = 0.0, f_max: float = np.inf, pyramid: str = "box") -> None:
        if not mu > 0.0:
            raise ValueError(f"friction coefficient mu must be > 0, got {mu}")
        if not 0.0 <= f_min <= f_max:
            raise ValueError(f"need 0 <= f_min <= f_max, got f_min={f_min}, f_max={f_max}")
        self.mu, self.f_min, self.f_max = float(mu), float(f_min), float(f_max)
        mu = self.mu
        self._face = np.vstack([friction_pyramid_faces(mu, pyramid), [0.0, 0.0, 1.0]])
        self._l = np.array([-np.inf, -np.inf, -np.inf, -np.inf, self.f_min])
        self._u = np.array([0.0, 0.0, 0.0, 0.0, self.f_max])
        self._cache: dict[tuple[int, int], InequalityTerm] = {}

    def compute(self, state: WBCState, contacts: ContactSet) -> InequalityTerm:
        key = (contacts.nv, contacts.ns)
        term = self._cache.get(key)
        if term is None:
            nv, ns = key
            C = np.zeros((5 * ns, nv + 3 * ns))
            C[:, nv:] = np.kron(np.eye(ns), self._face)
            term = InequalityTerm(C, np.tile(self._l, ns), np.tile(self._u, ns))
            self._cache[key] = term
        return term


class TorqueLimits(Constraint):
    """``-tau_max <= M_j a + h_j - Jc_j^T f <= tau_max`` on the joint rows of the dynamics [N m]."""

    def __init__(self, tau_max: np.ndarray) -> None:
        tau_max = np.asarray(tau_max, dtype=float)
        if not np.all(tau_max >= 0.0):
            raise ValueError("tau_max must be >= 0")
        self.tau_max = tau_max

    def compute(self, state: WBCState, contacts: ContactSet) -> InequalityTerm:
        nv = contacts.nv
        C = np.empty((nv - 6, nv + contacts.nf))
        C[:, :nv] = state.M[6:]
        C[:, nv:] = contacts.Jc[:, 6:].T
        C[:, nv:] *= -1.0
        h_j = state.h[6:]
        return InequalityTerm(C, -self.tau_max - h_j, self.tau_max - h_j)
