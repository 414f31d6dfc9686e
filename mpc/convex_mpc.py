"""Convex MPC on the single-rigid-body model (Di Carlo et al., IROS 2018; MIT Cheetah 3).

State (13,), world frame, named by :class:`StateIndex`::

    x = [roll, pitch, yaw (ZYX Euler of the base) [rad],
         p_com_world (3) [m], w_world (3) [rad/s], v_com_world (3) [m/s], g [m/s^2]]

The last entry is the gravity magnitude (+9.81) carried as a state so that the dynamics are linear,
``v_dot = sum f / m - g e_z``. Inputs are the ground-reaction forces of the contact points, world
frame [N]. Linearisation (as in the paper): small roll/pitch (``Theta_dot = R_z(yaw)^T w``), no
``w x I w`` term, inertia ``R_z(yaw) I_body R_z(yaw)^T`` at the current yaw, so ``A`` is constant
over the horizon; the lever arms may change per step, so ``B_k`` may.

The QP is condensed over the forces of the contacts in stance at each step only (swing contacts'
variables are eliminated, MIT's ``var_elim``):

    min_u  0.5 u^T H u + g^T u     s.t.  G u <= h   (friction pyramid),  lb <= u <= ub  (f_z bounds)

with ``X = A_qp x0 + B_qp u``, ``H = 2 (B_qp^T S B_qp + alpha I)``,
``g = 2 B_qp^T S (A_qp x0 - X_ref) - 2 alpha u_ref`` (``u_ref``: the weight shared without moment,
see :func:`build_mpc_qp`). :func:`build_mpc_qp` builds it; :class:`ConvexMPC` solves it (ProxQP dense,
one cached solver per problem size, warm-started) or with any qpsolvers backend by name.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg import expm

from qp import ProxQPSolver, QPProblem, QPResult, QpsolversSolver, kkt_residuals
from robots.rotations import R_world_base_of, rot_z

if TYPE_CHECKING:
    from robots import Robot

__all__ = [
    "BIPED_STATE_WEIGHTS",
    "MIT_STATE_WEIGHTS",
    "MPCQP",
    "STATE_DIM",
    "ConvexMPC",
    "MPCConfig",
    "MPCSolution",
    "SRBModel",
    "StateIndex",
    "build_mpc_qp",
    "continuous_dynamics",
    "discretize",
    "reference_trajectory",
    "srb_state",
]

STATE_DIM = 13
_MAX_CACHED_SOLVERS = 32
_PROXQP_EPS_INFEASIBLE = 1e-12


class StateIndex:
    """Slices of the 13-state vector."""

    RPY = slice(0, 3)
    POS = slice(3, 6)
    ANG_VEL = slice(6, 9)
    LIN_VEL = slice(9, 12)
    GRAVITY = 12
    YAW = 2


# --------------------------------------------------------------------------- model


@dataclass(frozen=True, eq=False)
class SRBModel:
    """Single rigid body: mass [kg], inertia about the CoM in the base frame (3, 3) [kg m^2], gravity [m/s^2]."""

    mass: float
    I_body: np.ndarray
    gravity: float = 9.81
    I_body_inv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        I_body = np.asarray(self.I_body, dtype=float)
        if not self.mass > 0.0:
            raise ValueError(f"mass must be positive, got {self.mass}")
        if I_body.shape != (3, 3) or not np.allclose(I_body, I_body.T) or np.linalg.eigvalsh(I_body).min() <= 0:
            raise ValueError("I_body must be a symmetric positive-definite (3, 3) matrix")
        if not self.gravity > 0.0:
            raise ValueError(f"gravity must be positive, got {self.gravity}")
        object.__setattr__(self, "I_body", I_body)
        object.__setattr__(self, "I_body_inv", np.linalg.inv(I_body))

    @classmethod
    def from_robot(cls, robot: Robot, q: np.ndarray | None = None, gravity: float = 9.81) -> SRBModel:
        """Total mass and composite (centroidal) inertia from Pinocchio at ``q`` (default ``robot.q_nominal``).

        ``ccrba`` gives the centroidal inertia in world-aligned axes; it is rotated into the base frame
        so that the MPC can rotate it by the current yaw.
        """
        q = robot.q_nominal if q is None else np.asarray(q, dtype=float)
        data = robot.model.createData()
        pin.ccrba(robot.model, data, q, np.zeros(robot.model.nv))
        R_base = R_world_base_of(q)
        I_world = np.array(data.Ig.inertia)
        I_body = R_base.T @ I_world @ R_base
        return cls(float(data.Ig.mass), 0.5 * (I_body + I_body.T), gravity)


def _skew(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors."""
    S = np.zeros(r.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -r[..., 2], r[..., 1]
    S[..., 1, 0], S[..., 1, 2] = r[..., 2], -r[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -r[..., 1], r[..., 0]
    return S


def continuous_dynamics(model: SRBModel, yaw: float, r_contact_com: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time ``x_dot = A x + B u`` of the linearised single rigid body.

    Args:
        model: mass and body inertia.
        yaw: yaw about which A and the world inertia are linearised [rad].
        r_contact_com: (nc, 3) lever arms ``p_contact - p_com``, world frame [m].

    Returns:
        A (13, 13), B (13, 3 nc) with u the stacked contact forces [N], world frame.
    """
    Rz = rot_z(yaw)
    A = np.zeros((STATE_DIM, STATE_DIM))
    A[0:3, 6:9] = Rz.T
    A[3:6, 9:12] = np.eye(3)
    A[11, StateIndex.GRAVITY] = -1.0
    I_world_inv = np.linalg.inv(Rz @ model.I_body @ Rz.T)
    nc = r_contact_com.shape[0]
    B = np.zeros((STATE_DIM, 3 * nc))
    B[6:9] = (I_world_inv @ _skew(r_contact_com)).transpose(1, 0, 2).reshape(3, 3 * nc)
    B[9:12] = np.tile(np.eye(3) / model.mass, nc)
    return A, B


def discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: ``expm([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]]``."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * dt)
    return E[:n, :n], E[:n, n:]


# --------------------------------------------------------------------------- config


#: MIT Cheetah's weights on (roll, pitch, yaw, x, y, z, wx, wy, wz, vx, vy, vz) errors.
MIT_STATE_WEIGHTS = (0.25, 0.25, 10.0, 2.0, 2.0, 50.0, 0.0, 0.0, 0.3, 0.2, 0.2, 0.1)
#: Heavier orientation and horizontal-velocity weights for a biped on small feet (see ``for_robot``).
BIPED_STATE_WEIGHTS = (10.0, 10.0, 10.0, 20.0, 20.0, 50.0, 1.0, 1.0, 0.3, 10.0, 10.0, 0.1)


@dataclass(frozen=True)
class MPCConfig:
    """Convex MPC parameters.

    Attributes:
        horizon: number of steps N (>= 1; >= 10 recommended).
        dt: step duration [s] (MIT: 0.026).
        mu: friction coefficient of the pyramid.
        pyramid: its shape, ``"box"`` or ``"diamond"`` (:func:`friction_pyramid_faces`).
        f_min, f_max: bounds on the normal force of each *contact point* in stance [N].
        state_weights: 12 diagonal weights on (roll, pitch, yaw, x, y, z, wx, wy, wz, vx, vy, vz)
            errors (MIT's defaults); the gravity state is not weighted.
        alpha: weight on the squared forces [1/N^2 relative to the state weights] (MIT: 4e-5).
        regularize_to_gravity: regularise the forces towards the moment-free split of the weight over
            the stance contacts rather than towards zero (MIT).
        backend: ``"proxqp"`` (cached ProxQP dense solver, warm-started) or the name of any
            installed qpsolvers backend (``qpsolvers.available_solvers``).
        eps_abs: absolute tolerance given to the solver, on the QP scaled to a unit mean Hessian
            diagonal (1e-6 leaves the forces within ~1e-5 N of the optimum).
        max_iter, max_iter_in: ProxQP's outer (augmented-Lagrangian) and inner (Newton) iteration limits
            per solve; a solve that reaches them fails (previous forces). They bound a solve's work at
            ``max_iter * max_iter_in`` iterations (ProxQP has no time limit of its own; it was 1000 x
            1500, about 30 s on NaN data). No solve in nominal runs or in 20,000 steps of the hard
            perturbation soak (``benchmarks/qp_failures.py``) needed more than 53 iterations in all.
        warm_start: start ProxQP from the previous solution shifted by one step.
    """

    horizon: int = 10
    dt: float = 0.025
    mu: float = 0.4
    pyramid: str = "box"
    f_min: float = 0.0
    f_max: float = 150.0
    state_weights: tuple[float, ...] = MIT_STATE_WEIGHTS
    alpha: float = 4e-5
    regularize_to_gravity: bool = True
    backend: str = "proxqp"
    eps_abs: float = 1e-6
    max_iter: int = 100
    max_iter_in: int = 100
    warm_start: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {self.horizon!r}")
        if not self.dt > 0.0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        if not self.mu > 0.0:
            raise ValueError(f"mu must be positive, got {self.mu}")
        if self.pyramid not in FRICTION_PYRAMIDS:
            raise ValueError(f"pyramid must be one of {', '.join(FRICTION_PYRAMIDS)}, got {self.pyramid!r}")
        if not 0.0 <= self.f_min <= self.f_max or not self.f_max > 0.0:
            raise ValueError(f"need 0 <= f_min <= f_max and f_max > 0, got f_min={self.f_min}, f_max={self.f_max}")
        if len(self.state_weights) != 12 or any(w < 0.0 for w in self.state_weights):
            raise ValueError(f"state_weights must be 12 non-negative numbers, got {self.state_weights}")
        if not self.alpha > 0.0:
            raise ValueError(f"alpha must be positive (it makes the QP strictly convex), got {self.alpha}")
        if not self.eps_abs > 0.0 or self.max_iter < 1 or self.max_iter_in < 1:
            raise ValueError("eps_abs must be positive and max_iter, max_iter_in >= 1")
        _check_backend(self.backend)

    @classmethod
    def for_robot(cls, robot: Robot, foot_load_ratio: float | None = None, **overrides) -> MPCConfig:
        """Config scaled to the robot; keyword ``overrides`` set any field and win over these defaults.

        * ``f_max = foot_load_ratio * m g / (contact points per foot)``: one foot can carry
          ``foot_load_ratio`` body weights. Default ratio 1.0 with four or more feet (Go2: 158 N), 1.5
          with fewer (a biped's single support carries the whole weight plus margin; G1: 123 N per
          sole corner).
        * Bipeds also get :data:`BIPED_STATE_WEIGHTS` and a 10 x 0.04 s horizon: with MIT's quadruped
          weights and 0.25 s, a tall robot on small feet lets a push grow into a fall (the horizon is
          shorter than its pendulum time sqrt(h/g) = 0.27 s). Tuned on the single-rigid-body closed
          loop of the tests, not on the full robot.
        """
        n_feet = len(robot.config.feet)
        if foot_load_ratio is None:
            foot_load_ratio = 1.0 if n_feet >= 4 else 1.5
        per_foot = len(robot.contact_names) / n_feet
        defaults: dict = {"f_max": foot_load_ratio * robot.mass * 9.81 / per_foot}
        if n_feet < 4:
            defaults.update(state_weights=BIPED_STATE_WEIGHTS, horizon=10, dt=0.04)
        return cls(**{**defaults, **overrides})


def _check_backend(name: str) -> None:
    if name == "proxqp":
        return
    import qpsolvers

    if name not in qpsolvers.available_solvers:
        raise ValueError(
            f"unknown QP backend {name!r}; use 'proxqp' (cached ProxQP dense) or an installed qpsolvers "
            f"backend: {sorted(qpsolvers.available_solvers)}"
        )


# --------------------------------------------------------------------------- reference and state


def reference_trajectory(
    x0: np.ndarray,
    v_cmd_body_xy: np.ndarray,
    yaw_rate: float,
    height: float,
    horizon: int,
    dt: float,
    gravity: float = 9.81,
) -> np.ndarray:
    """(horizon, 13) reference states x_1 .. x_N integrated from x0 under a velocity command.

    Args:
        x0: (13,) current state.
        v_cmd_body_xy: (2,) commanded CoM velocity in the yaw-aligned base frame [m/s].
        yaw_rate: commanded yaw rate [rad/s].
        height: commanded CoM height [m], world z.
        horizon: N.
        dt: step [s].
        gravity: value of the gravity state [m/s^2].

    Roll and pitch references are 0; the xy position starts at the measured one; each step's
    displacement uses the mid-step yaw (exact for a constant yaw rate up to O(dt^3)).
    """
    k = np.arange(1, horizon + 1)
    yaw0 = float(x0[StateIndex.YAW])
    yaw = yaw0 + yaw_rate * dt * k  # (N,)
    vx, vy = float(v_cmd_body_xy[0]), float(v_cmd_body_xy[1])
    yaw_mid = yaw - 0.5 * yaw_rate * dt
    dx = dt * (np.cos(yaw_mid) * vx - np.sin(yaw_mid) * vy)
    dy = dt * (np.sin(yaw_mid) * vx + np.cos(yaw_mid) * vy)
    X = np.zeros((horizon, STATE_DIM))
    X[:, 2] = yaw
    X[:, 3] = x0[3] + np.cumsum(dx)
    X[:, 4] = x0[4] + np.cumsum(dy)
    X[:, 5] = height
    X[:, 8] = yaw_rate
    X[:, 9] = np.cos(yaw) * vx - np.sin(yaw) * vy
    X[:, 10] = np.sin(yaw) * vx + np.cos(yaw) * vy
    X[:, StateIndex.GRAVITY] = gravity
    return X


def srb_state(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, gravity: float = 9.81) -> np.ndarray:
    """(13,) MPC state from a Pinocchio free-flyer configuration q (nq,) and LOCAL velocity v (nv,).

    Euler angles are ZYX (``R = R_z(yaw) R_y(pitch) R_x(roll)``) of the base; ``w_world = R w_base_body``;
    CoM position and velocity from ``pin.centerOfMass`` (world frame). Uses ``data`` as scratch.
    """
    pin.centerOfMass(model, data, q, v)
    return srb_state_from_com(q, v, data, gravity)


def srb_state_from_com(q: np.ndarray, v: np.ndarray, data: pin.Data, gravity: float = 9.81) -> np.ndarray:
    """(13,) MPC state as :func:`srb_state`, from the world-frame CoM position and velocity that a
    Pinocchio pass at (q, v) already left in ``data.com[0]``, ``data.vcom[0]`` (``centerOfMass`` or
    ``computeAllTerms``: the two agree to 1e-15 m, ``tests/test_wbc_assembly.py``)."""
    R = R_world_base_of(q)
    x = np.empty(STATE_DIM)
    x[StateIndex.RPY] = pin.rpy.matrixToRpy(R)
    x[StateIndex.POS] = data.com[0]
    x[StateIndex.ANG_VEL] = R @ v[3:6]
    x[StateIndex.LIN_VEL] = data.vcom[0]
    x[StateIndex.GRAVITY] = gravity
    return x


def base_twist_com_velocity(q: np.ndarray, v: np.ndarray, p_com_world: np.ndarray) -> np.ndarray:
    """(3,) world velocity [m/s] of the point ``p_com_world`` (3,) [m, world] rigidly attached to the base:
    ``v_base + w x (p_com - p_base)``, from a Pinocchio free-flyer configuration q (nq,) and LOCAL
    velocity v (nv,) (``v[0:3]``, ``v[3:6]``: the base's linear and angular velocity in the base frame).

    The CoM velocity without the joints' share ``J_com v - (that)``: it equals ``data.vcom`` when
    the joints do not move relative to the base, and carries none of the joint-velocity noise."""
    R = R_world_base_of(q)
    w_world = R @ v[3:6]
    return R @ v[0:3] + np.cross(w_world, p_com_world - q[0:3])


# --------------------------------------------------------------------------- QP


class MPCQP(NamedTuple):
    """A built condensed MPC problem: ``min 0.5 u^T H u + g^T u  s.t.  G u <= h,  lb <= u <= ub``.

    ``u`` stacks the (f_x, f_y, f_z) world-frame forces [N] of the stance contact-steps in row-major
    (step, contact) order; ``stance_steps[j], stance_contacts[j]`` name variable triple ``j``.
    """

    H: np.ndarray  # (n, n)
    g: np.ndarray  # (n,)
    G: np.ndarray  # (4 n / 3, n) friction pyramid
    h: np.ndarray  # (4 n / 3,)
    lb: np.ndarray  # (n,)
    ub: np.ndarray  # (n,)
    cost_const: float  # objective of u = 0, so that 0.5 u^T H u + g^T u + cost_const is the MPC cost
    A_qp: np.ndarray  # (N 13, 13) stacked A_d^k, k = 1..N
    B_qp: np.ndarray  # (N 13, n) condensed input map
    x0: np.ndarray  # (13,)
    x_ref: np.ndarray  # (N, 13)
    stance: np.ndarray  # (N, nc) bool
    stance_steps: np.ndarray  # (n / 3,) int
    stance_contacts: np.ndarray  # (n / 3,) int
    bounds_feasible: bool  # False if some stance contact has f_min > f_max

    @property
    def n_variables(self) -> int:
        return self.H.shape[0]

    def predicted_states(self, u: np.ndarray) -> np.ndarray:
        """(N, 13) states x_1 .. x_N for forces u (n,)."""
        X = self.A_qp @ self.x0
        if u.size:
            X = X + self.B_qp @ u
        return X.reshape(-1, STATE_DIM)

    def objective(self, u: np.ndarray) -> float:
        """MPC cost of u (tracking plus force regularisation), including the constant term."""
        return float(0.5 * u @ self.H @ u + self.g @ u + self.cost_const)

    def forces_world(self, u: np.ndarray) -> np.ndarray:
        """(N, nc, 3) forces [N]: u scattered to its stance contact-steps, zeros elsewhere."""
        F = np.zeros(self.stance.shape + (3,))
        F[self.stance_steps, self.stance_contacts] = u.reshape(-1, 3)
        return F

    def problem(self, scale: float = 1.0) -> QPProblem:
        """This QP in the shared form (:class:`qp.QPProblem`), objective times ``scale``:
        no equalities, ``-inf <= G u <= h`` as the C rows, ``lb <= u <= ub`` as the box.

        Duals of the scaled problem are ``scale`` times the duals of this one.
        """
        n, m = self.n_variables, self.G.shape[0]
        H, g = (self.H, self.g) if scale == 1.0 else (scale * self.H, scale * self.g)
        return QPProblem(H, g, _no_rows(n), _zeros_ro(0), self.G, _free_below(m), self.h, self.lb, self.ub)


@lru_cache(maxsize=8)
def _weighted_rows(horizon: int, weights: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the weighted rows of the stacked (N 13,) state error and the square roots of their
    weights (the gravity state is never weighted); constant per config, so built once."""
    s = np.tile(np.append(np.asarray(weights, dtype=float), 0.0), horizon)
    rows = np.flatnonzero(s)
    sqrt_s = np.sqrt(s[rows])
    rows.setflags(write=False)
    sqrt_s.setflags(write=False)
    return rows, sqrt_s


def _contact_bounds(f: np.ndarray | float, contacts: np.ndarray, nc: int) -> np.ndarray:
    """(n_pairs,) bound per stance contact-step from a scalar or (nc,) per-contact bound [N]."""
    if isinstance(f, float | int):
        return np.full(contacts.size, float(f))
    return np.broadcast_to(np.asarray(f, dtype=float), (nc,))[contacts]


@lru_cache(maxsize=64)
def _no_rows(n: int) -> np.ndarray:
    """(0, n) read-only: the MPC QP has no equality rows."""
    a = np.zeros((0, n))
    a.setflags(write=False)
    return a


@lru_cache(maxsize=64)
def _free_below(m: int) -> np.ndarray:
    """(m,) read-only -inf: the friction rows are one-sided (``G u <= h``)."""
    a = np.full(m, -np.inf)
    a.setflags(write=False)
    return a


@lru_cache(maxsize=64)
def _zeros_ro(m: int) -> np.ndarray:
    """(m,) read-only zeros (the friction rows' right-hand side)."""
    a = np.zeros(m)
    a.setflags(write=False)
    return a


#: The friction pyramids a controller may assume (:func:`friction_pyramid_faces`).
FRICTION_PYRAMIDS = ("box", "diamond")


def friction_pyramid_faces(mu: float, pyramid: str = "box") -> np.ndarray:
    """(4, 3) faces ``F`` of a friction pyramid on flat ground (world-z normal): ``F f <= 0`` for a contact
    force ``f`` (3,) [N, world].

    ``"box"``: ``|f_x|, |f_y| <= mu f_z``, circumscribing the Coulomb cone of ``mu`` (along the diagonals it
    allows ``sqrt(2) mu f_z``). ``"diamond"``: ``|f_x| + |f_y| <= mu f_z``, inscribed in it (``mu f_z / sqrt(2)``
    along the diagonals); it is MuJoCo's pyramidal cone (condim 3: ``f_n = sum a_k``, ``f_t1 = mu (a_1 - a_2)``,
    ``f_t2 = mu (a_3 - a_4)``, ``a_k >= 0``), so a controller that assumes it asks no more of the floor than
    it gives. Per sole corner the difference matters: the corner forces that make a yaw moment about the
    sole's centre lie along the diagonals.
    """
    if pyramid == "box":
        return np.array([[1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu], [0.0, -1.0, -mu]])
    if pyramid == "diamond":
        return np.array([[1.0, 1.0, -mu], [1.0, -1.0, -mu], [-1.0, 1.0, -mu], [-1.0, -1.0, -mu]])
    raise ValueError(f"unknown friction pyramid {pyramid!r}; available: {', '.join(FRICTION_PYRAMIDS)}")


@lru_cache(maxsize=64)
def _friction_block(n_pairs: int, mu: float, pyramid: str = "box") -> np.ndarray:
    G = np.kron(np.eye(n_pairs), friction_pyramid_faces(mu, pyramid))
    G.setflags(write=False)
    return G


@lru_cache(maxsize=8)
def _zoh_yaw0(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, Phi) at yaw 0 from one expm of [[A, I], [0, 0]] dt, with Phi = int_0^dt e^{A s} ds."""
    A = np.zeros((STATE_DIM, STATE_DIM))
    A[0:3, 6:9] = np.eye(3)
    A[3:6, 9:12] = np.eye(3)
    A[11, StateIndex.GRAVITY] = -1.0
    A_d, Phi = discretize(A, np.eye(STATE_DIM), dt)
    A_d.setflags(write=False)
    Phi.setflags(write=False)
    return A_d, Phi


def _zoh_at_yaw(dt: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH (A_d, Phi) at ``yaw``.

    ``A(yaw) = T^-1 A(0) T`` with ``T = diag(I, I, R_z^T, I, 1)``, so ``expm(A(yaw) dt) = T^-1 expm(A(0) dt) T``
    (and likewise Phi): one expm per dt, a 3x3 rotation of the w rows and columns per solve. Since
    B_k is constant within a step, ``B_d,k = Phi B_k`` equals the top-right block of
    ``expm([[A, B_k], [0, 0]] dt)`` for every k.
    """
    P, Phi = _powers_at_yaw(dt, 1, yaw)
    return P[1], Phi


@lru_cache(maxsize=8)
def _powers_yaw0(dt: float, horizon: int) -> np.ndarray:
    """(horizon + 1, 13, 13) read-only A_d^0 .. A_d^horizon at yaw 0."""
    A_d, _ = _zoh_yaw0(dt)
    P = np.empty((horizon + 1, STATE_DIM, STATE_DIM))
    P[0] = np.eye(STATE_DIM)
    for k in range(horizon):
        P[k + 1] = A_d @ P[k]
    P.setflags(write=False)
    return P


def _powers_at_yaw(dt: float, horizon: int, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d(yaw)^0 .. A_d(yaw)^horizon (horizon + 1, 13, 13), Phi(yaw) (13, 13)).

    ``A_d(yaw)^k = T^-1 A_d(0)^k T`` (see :func:`_zoh_at_yaw`): the yaw-0 powers are built once per
    (dt, horizon) and only their w rows and columns are rotated per solve, for all k in two products
    (batch-friendly: a leading batch of yaws would add one axis).
    """
    Rz = rot_z(yaw)
    P = _powers_yaw0(dt, horizon).copy()
    P[:, :, 6:9] = P[:, :, 6:9] @ Rz.T
    P[:, 6:9, :] = Rz @ P[:, 6:9, :]
    Phi = _zoh_yaw0(dt)[1].copy()
    Phi[:, 6:9] = Phi[:, 6:9] @ Rz.T
    Phi[6:9, :] = Rz @ Phi[6:9, :]
    return P, Phi


def _gravity_force_reference(r: np.ndarray, steps: np.ndarray, horizon: int, weight: float) -> np.ndarray:
    """(3 n_pairs,) vertical forces that carry ``weight`` [N] with zero moment about the CoM, per step.

    The least-norm correction of an even share ``weight / n_stance`` such that ``sum f_z = weight`` and
    ``sum r x f = 0`` (least squares where no such split exists, e.g. two diagonal feet off the CoM).
    Per step k with ``M_k`` the (3, n_k) rows (1, r_y, -r_x) of its contacts, ``M_k M_k^T`` and
    ``M_k f_z0`` are sums over the step's contacts: one (N, n_pairs) one-hot product gives them all.
    """
    n_pairs = steps.size
    S = (steps[None, :] == np.arange(horizon)[:, None]).astype(float)  # (N, n_pairs) step membership
    n_stance = S.sum(axis=1)
    fz0 = weight / n_stance[steps]  # (n_pairs,)
    rx, ry = r[:, 0], r[:, 1]
    R = np.empty((n_pairs, 3))  # columns of M: (1, r_y, -r_x) per contact-step
    R[:, 0] = 1.0
    R[:, 1] = ry
    R[:, 2] = -rx
    MMt = (S @ (R[:, :, None] * R[:, None, :]).reshape(n_pairs, 9)).reshape(horizon, 3, 3)
    resid = -(S @ (R * fz0[:, None]))  # b - M f_z0 with b = (weight, 0, 0)
    resid[:, 0] += weight
    # A tiny Tikhonov term keeps rank-deficient steps (one or collinear contacts) solvable; it moves
    # the result by ~1e-9 relative, well below any solver tolerance.
    diag = MMt.reshape(horizon, 9)[:, ::4]  # a view on the diagonals
    diag += 1e-9 * (1.0 + diag.sum(axis=1))[:, None]
    lam = np.linalg.solve(MMt, resid[..., None])[..., 0][steps]  # (n_pairs, 3)
    fz = fz0 + lam[:, 0] + ry * lam[:, 1] - rx * lam[:, 2]
    # A step whose contacts all lie on one side of the CoM (a biped's single support off the CoM) has
    # no moment-free vertical split: the least-squares one pulls on the far contacts and pushes
    # several body weights on the near ones, and the MPC follows that reference up to f_max (it
    # "jumps"). There the split is clipped to pushing forces and rescaled to carry the weight.
    neg = fz < 0.0
    if np.any(neg):
        bad = np.zeros(horizon, dtype=bool)
        bad[steps[neg]] = True
        sel = bad[steps]
        fz_c = np.maximum(fz, 0.0)
        total = np.bincount(steps, weights=fz_c, minlength=horizon)
        scale = np.where(total > 0.0, weight / np.maximum(total, 1e-12), 0.0)
        fz = np.where(sel, np.where(total[steps] > 0.0, fz_c * scale[steps], fz0), fz)
    u_ref = np.zeros((n_pairs, 3))
    u_ref[:, 2] = fz
    return u_ref.ravel()


def build_mpc_qp(
    model: SRBModel,
    config: MPCConfig,
    x0: np.ndarray,
    x_ref: np.ndarray,
    contact_plan: np.ndarray,
    p_contact_world: np.ndarray,
    f_min: np.ndarray | float | None = None,
    f_max: np.ndarray | float | None = None,
) -> MPCQP:
    """Build the condensed QP of one MPC solve.

    Args:
        model: single rigid body.
        config: horizon, dt, weights, friction and bounds.
        x0: (13,) current state.
        x_ref: (N, 13) reference for x_1 .. x_N (see :func:`reference_trajectory`).
        contact_plan: (N, nc) bool, True where contact c is in stance during step k.
        p_contact_world: (nc, 3) or (N, nc, 3) contact positions during each step [m], world frame:
            current positions for stance contacts, planned footholds for contacts that touch down
            within the horizon (rows of swing contact-steps are ignored).
        f_min, f_max: optional per-contact normal-force bounds [N], scalar or (nc,), overriding the
            config (e.g. a ramp on touchdown); ``f_min > f_max`` makes the QP infeasible, which
            :meth:`ConvexMPC.solve` reports.

    The force regulariser is ``alpha |u - u_ref|^2`` with ``u_ref`` the gravity-carrying, moment-free
    vertical split (``config.regularize_to_gravity``; MIT's ``alpha |u|^2`` otherwise, which biases the
    forces below the weight and makes the predicted body sag).

    Lever arms are ``r_kc = p_contact_kc - c_k`` with ``c_k`` the CoM at the start of step k: the
    measured one for k = 0, the reference ``x_ref[k - 1]`` after (Di Carlo's choice (iv)).
    """
    N, dt = config.horizon, config.dt
    x0 = np.asarray(x0, dtype=float)
    x_ref = np.asarray(x_ref, dtype=float)
    stance = np.asarray(contact_plan, dtype=bool)
    nc = stance.shape[1]
    if x0.shape != (STATE_DIM,) or x_ref.shape != (N, STATE_DIM) or stance.shape != (N, nc):
        raise ValueError(
            f"expected x0 (13,), x_ref ({N}, 13), contact_plan ({N}, nc); got {x0.shape}, {x_ref.shape}, {stance.shape}"
        )
    p_contact = np.broadcast_to(np.asarray(p_contact_world, dtype=float), (N, nc, 3))

    yaw = float(x0[StateIndex.YAW])
    P, Phi = _powers_at_yaw(dt, N, yaw)  # A_d^0 .. A_d^N (N + 1, 13, 13), Phi (13, 13)
    A_qp = P[1:].reshape(N * STATE_DIM, STATE_DIM)

    steps, contacts = np.nonzero(stance)  # row-major (step, contact): pairs sorted by step
    n_pairs = steps.size
    n = 3 * n_pairs

    c_start = np.vstack([x0[StateIndex.POS], x_ref[:-1, StateIndex.POS]])  # (N, 3)
    r = p_contact[steps, contacts] - c_start[steps]  # (n_pairs, 3)
    Rz = rot_z(yaw)
    I_world_inv = Rz @ model.I_body_inv @ Rz.T
    Bc_w = I_world_inv @ _skew(r)  # (n_pairs, 3, 3): rows w_dot of B
    Bd = Phi[:, 6:9] @ Bc_w + Phi[:, 9:12][None] / model.mass  # (n_pairs, 13, 3)

    # W[(m, row), (j, col)] = (A_d^m B_d,j)[row, col] in one GEMM; block (step i, pair j) of B_qp is
    # A_d^(i - k_j) B_d,j for i >= k_j, so pairs of step k take W's first N - k block rows.
    W = P[:N].reshape(N * STATE_DIM, STATE_DIM) @ Bd.transpose(1, 0, 2).reshape(STATE_DIM, n)
    B_qp = np.zeros((N * STATE_DIM, n))
    bounds = np.searchsorted(steps, np.arange(N + 1))
    for k in range(N):
        c0, c1 = 3 * bounds[k], 3 * bounds[k + 1]
        if c1 > c0:
            B_qp[k * STATE_DIM :, c0:c1] = W[: (N - k) * STATE_DIM, c0:c1]

    e = A_qp @ x0 - x_ref.ravel()  # free-response tracking error
    # Only weighted rows count (MIT leaves w_x, w_y and g unweighted: 30% of the rows), and
    # H = Bw^T Bw with Bw = sqrt(S) B_qp is a symmetric rank-k product (half a general GEMM).
    rows, sqrt_s = _weighted_rows(N, tuple(config.state_weights))
    Bw = sqrt_s[:, None] * B_qp[rows]
    ew = sqrt_s * e[rows]
    H = Bw.T @ Bw
    H *= 2.0
    H.flat[:: n + 1] += 2.0 * config.alpha  # the diagonal, without building index arrays
    g = 2.0 * (Bw.T @ ew)
    cost_const = float(ew @ ew)
    if config.regularize_to_gravity and n:
        u_ref = _gravity_force_reference(r, steps, N, model.mass * float(x0[StateIndex.GRAVITY]))
        g -= 2.0 * config.alpha * u_ref
        cost_const += config.alpha * float(u_ref @ u_ref)

    lo = _contact_bounds(config.f_min if f_min is None else f_min, contacts, nc)
    hi = _contact_bounds(config.f_max if f_max is None else f_max, contacts, nc)
    # f_x, f_y are bounded by the pyramid only: finite (redundant) box bounds on them slow ProxQP down
    # (docs/results/notes.md).
    lb = np.full((n_pairs, 3), -np.inf)
    ub = np.full((n_pairs, 3), np.inf)
    lb[:, 2] = lo
    ub[:, 2] = hi
    lb, ub = lb.ravel(), ub.ravel()
    G = _friction_block(n_pairs, float(config.mu), config.pyramid)
    return MPCQP(
        H=H,
        g=g,
        G=G,
        h=_zeros_ro(G.shape[0]),
        lb=lb,
        ub=ub,
        cost_const=cost_const,
        A_qp=A_qp,
        B_qp=B_qp,
        x0=x0,
        x_ref=x_ref,
        stance=stance,
        stance_steps=steps,
        stance_contacts=contacts,
        bounds_feasible=bool(np.all(lo <= hi)),
    )


# --------------------------------------------------------------------------- solve


def _objective_scale(qp: MPCQP) -> float:
    """Factor that brings the mean Hessian diagonal to 1 before a solve.

    The MPC Hessian is tiny (alpha ~ 4e-5 sets its smallest eigenvalues), so solvers' absolute
    tolerances would otherwise leave the forces loose by ~eps / (2 alpha) newtons. Scaling the
    objective does not move the minimiser; the duals are scaled back after the solve.
    """
    d = float(np.mean(np.diag(qp.H))) if qp.n_variables else 1.0
    return 1.0 / d if d > 0.0 else 1.0


def _failed_result(n: int, m: int, status: str) -> QPResult:
    """A failed :class:`qp.QPResult` of a problem never handed to a backend."""
    return QPResult(np.zeros(n), np.zeros(0), np.zeros(m), False, status, 0, math.inf, math.inf, 0.0, np.zeros(n))


@dataclass
class MPCSolution:
    """Result of one MPC solve.

    Attributes:
        forces_world: (N, nc, 3) contact forces over the horizon [N], world frame; zeros for swing.
        f_world_now: (nc, 3) forces to apply now (``forces_world[0]``).
        x_pred: (N, 13) predicted states x_1 .. x_N under ``forces_world``.
        success: the QP was solved to tolerance; if False the forces are the previous solution
            shifted by one step (or zeros) and are finite.
        status: solver status or the reason for failure.
        solve_time_s: time in the QP solver, ProxQP's update included [s]; build_time_s: time building
            the QP [s].
        iterations: solver iterations.
        primal_residual, dual_residual: infinity-norm KKT residuals of the returned forces.
        objective: MPC cost of the returned forces.
        n_variables: QP size (3 x number of stance contact-steps).
        backend: solver used.
        dt: MPC step [s].
        qp: the problem that was solved, for inspection.
    """

    forces_world: np.ndarray
    f_world_now: np.ndarray
    x_pred: np.ndarray
    success: bool
    status: str
    solve_time_s: float
    build_time_s: float
    iterations: int
    primal_residual: float
    dual_residual: float
    objective: float
    n_variables: int
    backend: str
    dt: float
    qp: MPCQP | None = field(default=None, repr=False)

    def force_at(self, t_since_solve_s: float) -> np.ndarray:
        """(nc, 3) planned forces [N] at a time after the solve (held per step; last step after the horizon)."""
        k = int(np.clip(t_since_solve_s // self.dt, 0, self.forces_world.shape[0] - 1))
        return self.forces_world[k]


class ConvexMPC:
    """Convex single-rigid-body MPC with a warm-started ProxQP (or qpsolvers) back end.

    Call :meth:`solve` once per MPC step (every ``config.dt``): the warm start shifts the previous
    solution by one step.

    Args:
        model: single rigid body (``SRBModel.from_robot(robot)``).
        config: MPC parameters (``MPCConfig.for_robot(robot)`` scales f_max to the robot).
        n_contacts: number of contact points nc.
    """

    def __init__(self, model: SRBModel, config: MPCConfig, n_contacts: int) -> None:
        if n_contacts < 1:
            raise ValueError(f"n_contacts must be >= 1, got {n_contacts}")
        self.model = model
        self.config = config
        self.n_contacts = int(n_contacts)
        # The shared QP layer: ProxQP kept warm per problem size and started from the shifted previous
        # solution (x0), or a qpsolvers backend (cold). The MPC QP is feasible by construction once its
        # bounds are (checked before the solve), and ProxQP's infeasibility test at its default 1e-4 has
        # fired on such problems: it is made strict.
        self._solver = (
            ProxQPSolver(
                config.eps_abs,
                0.0,
                config.max_iter,
                config.max_iter_in,
                warm_start="given",
                eps_infeasible=_PROXQP_EPS_INFEASIBLE,
                max_cached=_MAX_CACHED_SOLVERS,
            )
            if config.backend == "proxqp"
            else QpsolversSolver(config.backend, config.eps_abs)
        )
        self._prev_forces: np.ndarray | None = None  # (N, nc, 3) last successful solution

    def reset(self) -> None:
        """Forget the previous solution (warm start and fallback)."""
        self._prev_forces = None

    def with_backend(self, backend: str, **config_changes) -> ConvexMPC:
        """A new MPC on the same model with another backend (and other config fields changed)."""
        return ConvexMPC(self.model, replace(self.config, backend=backend, **config_changes), self.n_contacts)

    def build(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        contact_plan: np.ndarray,
        p_contact_world: np.ndarray,
        f_min: np.ndarray | float | None = None,
        f_max: np.ndarray | float | None = None,
    ) -> MPCQP:
        """:func:`build_mpc_qp` with this MPC's model and config."""
        contact_plan = np.asarray(contact_plan, dtype=bool)
        if contact_plan.ndim != 2 or contact_plan.shape[1] != self.n_contacts:
            raise ValueError(f"contact_plan must be (N, {self.n_contacts}), got {contact_plan.shape}")
        return build_mpc_qp(self.model, self.config, x0, x_ref, contact_plan, p_contact_world, f_min, f_max)

    def solve(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        contact_plan: np.ndarray,
        p_contact_world: np.ndarray,
        f_min: np.ndarray | float | None = None,
        f_max: np.ndarray | float | None = None,
    ) -> MPCSolution:
        """Build and solve one MPC problem; never raises on an infeasible or failed solve.

        Args: as :func:`build_mpc_qp`. Returns: :class:`MPCSolution`. NaN/inf in ``x0``, ``x_ref``,
        ``p_contact_world`` or the force bounds: no problem is built, ``success=False``, status
        ``"nonfinite_inputs: <names>"``, the previous forces shifted (or zeros) on the plan's stance.
        """
        t0 = time.perf_counter()
        bad = _nonfinite_names(x0=x0, x_ref=x_ref, p_contact_world=p_contact_world)
        bad += [n for n, f in (("f_min", f_min), ("f_max", f_max)) if f is not None and np.isnan(f).any()]
        if bad:
            return self._input_failure(np.asarray(contact_plan, dtype=bool), f"nonfinite_inputs: {', '.join(bad)}")
        qp = self.build(x0, x_ref, contact_plan, p_contact_world, f_min, f_max)
        return self.solve_qp(qp, build_time_s=time.perf_counter() - t0)

    def _shifted_previous(self, qp: MPCQP) -> np.ndarray | None:
        """Previous forces shifted one step, gathered on the new stance pattern; None if unavailable."""
        prev = self._prev_forces
        if prev is None or prev.shape != qp.stance.shape + (3,):
            return None
        shifted = np.concatenate([prev[1:], prev[-1:]])
        guess = shifted[qp.stance_steps, qp.stance_contacts]  # (n_pairs, 3)
        # A contact-step that was in swing gets an even share of the weight.
        missing = ~np.any(guess != 0.0, axis=1)
        if np.any(missing):
            n_stance = qp.stance.sum(axis=1)[qp.stance_steps[missing]]
            guess[missing] = [0.0, 0.0, 0.0]
            guess[missing, 2] = self.model.mass * self.model.gravity / np.maximum(n_stance, 1)
        return guess.ravel()

    def solve_qp(self, qp: MPCQP, build_time_s: float = 0.0) -> MPCSolution:
        """Solve a built problem with the configured backend and wrap it as an :class:`MPCSolution`."""
        n, m = qp.n_variables, qp.G.shape[0]
        backend = self.config.backend
        scale = 1.0
        if n == 0:
            result = _failed_result(0, 0, "no_stance_contacts")
        elif not qp.bounds_feasible:
            result = _failed_result(n, m, "infeasible_bounds")
        elif bad := _nonfinite_qp(qp):
            # Never handed to a backend: ProxQP iterates on NaN until its limits (seconds).
            result = _failed_result(n, m, f"nonfinite_data: {bad}")
        else:
            x_init = self._shifted_previous(qp) if self.config.warm_start else None
            scale = _objective_scale(qp)
            try:
                result = self._solver.solve(qp.problem(scale), checked=True, x0=x_init)
            except Exception as exc:  # a solver error must not escape a control loop
                result = _failed_result(n, m, f"error: {exc}")
        success = result.success and bool(np.all(np.isfinite(result.x)))
        if success:
            u = result.x
            forces = qp.forces_world(u)
            self._prev_forces = forces
            # The solver's residuals are those of the scaled problem: stationarity scales with it.
            primal, dual = result.primal_residual, result.dual_residual / scale
        else:
            forces = self._fallback_forces(qp)
            u = forces[qp.stance_steps, qp.stance_contacts].ravel()
            # Residuals of the fallback with zero duals: finite, and large when it is far from optimal
            # (inf when the problem's own data are not finite).
            if result.status.startswith("nonfinite_data"):
                primal = dual = math.inf
            else:
                kkt = kkt_residuals(qp.problem(), u, np.zeros(0), np.zeros(m), np.zeros(n))
                primal, dual = kkt.primal, kkt.dual
        x_pred = qp.predicted_states(u)
        return MPCSolution(
            forces_world=forces,
            f_world_now=forces[0].copy(),
            x_pred=x_pred,
            success=success,
            status=result.status,
            solve_time_s=result.solve_time,
            build_time_s=build_time_s,
            iterations=result.iterations,
            primal_residual=primal,
            dual_residual=dual,
            objective=qp.objective(u) if math.isfinite(primal) else math.inf,
            n_variables=n,
            backend=backend,
            dt=self.config.dt,
            qp=qp,
        )

    def _input_failure(self, contact_plan: np.ndarray, status: str) -> MPCSolution:
        """The failed solution of a call whose inputs hold NaN/inf (no problem built)."""
        N = self.config.horizon
        prev = self._prev_forces
        stance = contact_plan if contact_plan.shape == (N, self.n_contacts) else np.zeros((N, self.n_contacts), bool)
        if prev is None or prev.shape != stance.shape + (3,):
            forces = np.zeros(stance.shape + (3,))
        else:
            forces = np.concatenate([prev[1:], prev[-1:]]) * stance[..., None]
        return MPCSolution(
            forces_world=forces,
            f_world_now=forces[0].copy(),
            x_pred=np.zeros((N, STATE_DIM)),
            success=False,
            status=status,
            solve_time_s=0.0,
            build_time_s=0.0,
            iterations=0,
            primal_residual=math.inf,
            dual_residual=math.inf,
            objective=math.inf,
            n_variables=0,
            backend=self.config.backend,
            dt=self.config.dt,
            qp=None,
        )

    def _fallback_forces(self, qp: MPCQP) -> np.ndarray:
        prev = self._prev_forces
        if prev is None or prev.shape != qp.stance.shape + (3,):
            return np.zeros(qp.stance.shape + (3,))
        # Keep only contacts still in stance, so a swing foot is never asked to push.
        return np.concatenate([prev[1:], prev[-1:]]) * qp.stance[..., None]


def _nonfinite_names(**arrays: np.ndarray) -> list[str]:
    """Names of the arrays holding NaN/inf (one sum each: NaN/inf anywhere, or overflow, shows)."""
    return [k for k, a in arrays.items() if not math.isfinite(float(np.sum(np.asarray(a, dtype=float))))]


def _nonfinite_qp(qp: MPCQP) -> str:
    """Empty when the problem's data are usable by a solver: H, g, G, h finite; lb, ub NaN-free with
    lb < +inf and ub > -inf (infinite sides allowed). Else the offending names."""
    bad = _nonfinite_names(H=qp.H, g=qp.g, G=qp.G, h=qp.h)
    lo, hi = float(np.sum(qp.lb)), float(np.sum(qp.ub))
    if math.isnan(lo) or lo == math.inf:
        bad.append("lb")
    if math.isnan(hi) or hi == -math.inf:
        bad.append("ub")
    return ", ".join(bad)
