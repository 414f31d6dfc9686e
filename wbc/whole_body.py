"""Torque-level QP whole-body controller (TSID / legged_control kind), one formulation for every robot.

Decision vector ``x = [a (nv), f (3 ns)]``: generalised accelerations (Pinocchio free-flyer LOCAL
convention, ``a[:3]`` base linear in the body frame) and the world-frame forces of the ns stance
contact points. Hard constraints: the 6 floating-base rows of the dynamics, zero acceleration of the
held contacts, friction pyramids with ``f_z >= f_min``, joint torque limits. Weighted tasks: base (or
CoM) position, base orientation, swing feet, contact forces toward a reference, posture, small
regularisation. Torques are recovered as ``tau = (M a + h - Jc^T f)[6:]``.

The QP is assembled by :mod:`wbc.assembly` into arrays preallocated per contact layout (batch-ready);
the task and constraint objects of :mod:`wbc.tasks` / :mod:`wbc.constraints` summed by
:func:`wbc.qp.build_qp` are the same QP in readable form (:meth:`WholeBodyController.build_reference`).

Failures: NaN/inf in the state, the reference or any QP array never reaches a solver. A QP that fails
(infeasible, or at ProxQP's iteration limits) is answered by a relaxed QP with the held contacts' rows
as a heavy least-squares task (always feasible: :meth:`WholeBodyController.relaxed_problem`) when its
contact slack is small, otherwise by the two-stage feasibility-first QP of :mod:`wbc.fallback` (the
smallest held-contact error the limits allow, then the tasks), and only if that fails too by the previous
torques. The primary QP is the same either way, so a run in which it never fails is unchanged by the
fallbacks.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
import pinocchio as pin

from mpc import FRICTION_PYRAMIDS
from robots.rotations import R_world_base_of, rot_z, yaw_of
from wbc.assembly import FrameTerms, TaskGrid, TaskTargets, WBCLayout, assemble, gather_frame_terms
from wbc.constraints import (
    Constraint,
    ContactAcceleration,
    ContactSet,
    FloatingBaseDynamics,
    FrictionPyramid,
    TorqueLimits,
)
from wbc.fallback import solve_lexicographic
from wbc.qp import ProxQPSolver, QPProblem, QPResult, QPSolver, build_qp, make_solver
from wbc.tasks import (
    ComTask,
    ContactForceTask,
    FrameTask,
    PostureTask,
    RegularizationTask,
    Task,
    WBCState,
)

if TYPE_CHECKING:
    from robots import Robot

__all__ = ["WBCConfig", "WBCReference", "WBCSolution", "WholeBodyController"]


@dataclass(frozen=True)
class WBCConfig:
    """Weights, gains and limits of the whole-body controller (validated at construction).

    Attributes:
        dt: controller period [s], used for the joint set-points ``q_des``, ``qd_des``.
        position_task: ``"base"`` (base-frame origin) or ``"com"`` (centre of mass) tracks ``p_base_world``.
        kp_base, kd_base: base/CoM position PD gains [1/s^2], [1/s]; w_base: weight.
        kp_base_rot, kd_base_rot: base orientation PD gains; w_base_rot: weight.
        kp_swing, kd_swing: swing-foot PD gains (position and, for surface feet, orientation); w_swing.
        w_force: weight of the contact-force reference task [per N^2]. Keep it well below w_posture: a
            force reference inconsistent with the motion tasks is otherwise tracked by swinging the
            joints the contacts do not pin (G1 arms and waist), which is unstable (docs/results/notes.md).
        kp_posture, kd_posture, w_posture: posture task; posture_joint_weights (nj,) or None (all 1).
        w_acc_reg, w_force_reg: regularisation of a and f (keeps the QP strictly convex).
        mu: friction coefficient of the pyramid; f_min, f_max: normal force bounds per point [N].
        pyramid: the pyramid's shape, ``"box"`` or ``"diamond"`` (:func:`mpc.friction_pyramid_faces`).
        contact_kd: velocity Baumgarte gain of the held contacts [1/s] (0: pure ``J a + Jdot v = 0``);
            without it a contact that slides keeps sliding, and the posture drifts until the robot falls.
        tau_limit_scale: fraction of the URDF torque limits the QP may use.
        solver: :func:`wbc.qp.make_solver` name (``"proxqp"``, ``"daqp"``, ``"osqp"``, ...).
        max_iter, max_iter_in: ProxQP's outer and inner iteration limits per solve attempt (``solver ==
            "proxqp"``); a solve that reaches them fails. They bound an attempt's work at
            ``max_iter * max_iter_in`` iterations (ProxQP has no time limit of its own).
        feasibility_tol: largest constraint violation accepted from a backend before reporting failure.
        relaxed_fallback: when the QP fails, solve a relaxed QP before falling back to the previous torques:
            the held contacts' no-acceleration rows become a least-squares task of weight
            ``w_contact_slack`` (their residual is the slack, reported in ``WBCSolution.slack``); the
            floating-base dynamics, friction pyramids and torque limits stay hard. That problem always
            has a solution (any f inside the pyramids and tau = 0 give a = M^-1 (S^T tau + Jc^T f - h)).
        w_contact_slack: weight of the relaxed contact rows (1e4: four orders above the base tasks, so
            the contacts are violated only as far as the hard limits force them to be).
        relaxed_max_slack: the relaxed solution is used only if its slack is at most this [m/s^2, rad/s^2];
            otherwise the previous torques follow. A small slack means the QP was all but feasible (or
            ProxQP stopped early) and the relaxed solution is close to the one that was asked for. A
            large one means the held feet cannot stay still: the robot is tipping or slipping. Answering
            those with the relaxed torques lost more episodes than the previous torques did (Go2
            `combined`, G1 100 N pushes; README "Failed QPs and non-finite input"). ``inf``: always use it.
        relaxed_solver: :func:`wbc.qp.make_solver` name for the relaxed QP. DAQP (dual active set, cold
            start) by default: the heavy contact rows make ProxQP reach its iteration limit on most
            relaxed G1 problems, while DAQP solves them all, to machine precision.
        w_torque_slack: None (default): off. Else, when the relaxed QP is not used, a second relaxation
            is tried before the previous torques: the QP with soft torque limits (slack of weight
            ``w_torque_slack`` per (N m)^2; contacts, friction pyramids and dynamics hard), its torques
            then clipped to the limits as the actuator clips any command
            (:meth:`WholeBodyController.torque_relaxed_problem`). Off because it loses survival: at 100
            it answers every G1 soak failure (0 previous-torque answers per 1,000 steps against 17.8),
            but falls in 7 of 12 G1 100 N push runs against 6 and loses a Go2 `combined` seed (README
            "Failed QPs and non-finite input").
        joint_limit_horizon_s: None (default): off. Else joint position limits as box bounds on the joint
            accelerations: ``q + qd h + a h^2 / 2`` stays within the model's limits less ``joint_limit_margin``
            [rad] over the horizon ``h`` [s] (a joint beyond them is driven back). The relaxed and fallback
            QPs drop them (a QP made infeasible by them is answered as before). Single-robot WBC only
            (issue 15: the G1's stance knees and waist ran into their limits, which the QP did not know, in
            every push and latency fall; docs/results/g1_push13/notes.md).
        joint_limit_margin: distance [rad] kept from each joint's limits by ``joint_limit_horizon_s``.
        lexicographic_fallback: when the relaxations above are not used, answer the failed QP by the
            feasibility-first two-stage QP of :mod:`wbc.fallback` (stage 1: the smallest held-contact
            acceleration error under the hard dynamics, friction pyramids and torque limits; stage 2:
            the tasks with that error held) before the previous torques; solved by ``relaxed_solver``.
            Its answer has ``relaxed=True`` and its status starts with ``"lexicographic"``. Off by default,
            on in the G1 profile: on the G1 it answers all but 1 of 118 soak failures and loses no
            episode (100 N push series, ``hwbc compare g1 ... --scenarios all --seeds 3``: the same falls);
            on the Go2 it loses `combined` seed 2, which survives 8 previous-torque answers
            (docs/results/qp_failures_lexicographic.md).
    """

    dt: float = 0.002
    position_task: Literal["base", "com"] = "base"
    kp_base: float = 100.0
    kd_base: float = 20.0
    w_base: float = 1.0
    kp_base_rot: float = 100.0
    kd_base_rot: float = 20.0
    w_base_rot: float = 1.0
    kp_swing: float = 400.0
    kd_swing: float = 40.0
    w_swing: float = 10.0
    w_force: float = 1e-5
    kp_posture: float = 25.0
    kd_posture: float = 10.0
    w_posture: float = 1e-3
    posture_joint_weights: tuple[float, ...] | None = None
    w_acc_reg: float = 1e-6
    w_force_reg: float = 1e-8
    mu: float = 0.5
    pyramid: str = "box"
    f_min: float = 1.0
    f_max: float = np.inf
    contact_kd: float = 10.0
    tau_limit_scale: float = 1.0
    solver: str = "proxqp"
    max_iter: int = 20
    max_iter_in: int = 20
    feasibility_tol: float = 1e-5
    relaxed_fallback: bool = True
    w_contact_slack: float = 1e4
    relaxed_max_slack: float = 1.0
    relaxed_solver: str = "daqp"
    w_torque_slack: float | None = None
    lexicographic_fallback: bool = False
    joint_limit_horizon_s: float | None = None
    joint_limit_margin: float = 0.02

    def __post_init__(self) -> None:
        if not self.dt > 0.0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if self.position_task not in ("base", "com"):
            raise ValueError(f"position_task must be 'base' or 'com', got {self.position_task!r}")
        for name in (
            "kp_base",
            "kd_base",
            "w_base",
            "kp_base_rot",
            "kd_base_rot",
            "w_base_rot",
            "kp_swing",
            "kd_swing",
            "w_swing",
            "w_force",
            "kp_posture",
            "kd_posture",
            "w_posture",
            "w_acc_reg",
            "w_force_reg",
            "contact_kd",
            "tau_limit_scale",
            "w_contact_slack",
            "relaxed_max_slack",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.w_acc_reg > 0.0 or not self.w_force_reg > 0.0:
            raise ValueError("w_acc_reg and w_force_reg must be > 0 (strict convexity)")
        if not self.mu > 0.0:
            raise ValueError(f"mu must be > 0, got {self.mu}")
        if self.pyramid not in FRICTION_PYRAMIDS:
            raise ValueError(f"pyramid must be one of {', '.join(FRICTION_PYRAMIDS)}, got {self.pyramid!r}")
        if self.w_torque_slack is not None and not self.w_torque_slack > 0.0:
            raise ValueError(f"w_torque_slack must be > 0 or None, got {self.w_torque_slack}")
        if self.max_iter < 1 or self.max_iter_in < 1:
            raise ValueError(f"max_iter and max_iter_in must be >= 1, got {self.max_iter}, {self.max_iter_in}")
        if not 0.0 <= self.f_min <= self.f_max:
            raise ValueError(f"need 0 <= f_min <= f_max, got {self.f_min}, {self.f_max}")
        if self.joint_limit_horizon_s is not None and not (
            math.isfinite(self.joint_limit_horizon_s) and self.joint_limit_horizon_s > 0.0
        ):
            raise ValueError(
                f"joint_limit_horizon_s must be a finite number > 0 or None, got {self.joint_limit_horizon_s}"
            )
        if not (math.isfinite(self.joint_limit_margin) and self.joint_limit_margin >= 0.0):
            raise ValueError(f"joint_limit_margin must be a finite number >= 0, got {self.joint_limit_margin}")


@dataclass
class WBCReference:
    """What the planner (MPC) asks of the WBC at one instant. World frame, SI units.

    Attributes:
        stance: (nc,) bool, contact points in stance (robot.contact_names order).
        p_base_world, v_base_world, a_base_world: (3,) base origin (or CoM, per ``position_task``)
            position [m], velocity [m/s], feed-forward acceleration [m/s^2].
        R_base_world: (3, 3) world_R_base target; w_base_world, dw_base_world: (3,) base angular
            velocity [rad/s] and acceleration [rad/s^2] in the world frame.
        p_swing_world, v_swing_world, a_swing_world: (nfeet, 3) swing-frame targets per foot (used only
            for feet with no stance point); the swing frame is the contact point for one-point feet
            (Go2) and the foot frame for multi-point feet (G1 ankle_roll_link).
        R_swing_world: (nfeet, 3, 3) world_R_foot targets of multi-point feet (ignored for one-point
            feet); None: a flat sole with the yaw of ``R_base_world``.
        f_world: (nc, 3) reference contact forces [N] (swing rows ignored).
        q_joints: (nj,) posture target [rad].
    """

    stance: np.ndarray
    p_base_world: np.ndarray
    R_base_world: np.ndarray
    q_joints: np.ndarray
    p_swing_world: np.ndarray
    f_world: np.ndarray
    v_base_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    a_base_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    w_base_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dw_base_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_swing_world: np.ndarray | None = None
    a_swing_world: np.ndarray | None = None
    R_swing_world: np.ndarray | None = None

    @classmethod
    def standing(
        cls,
        robot: Robot,
        q: np.ndarray | None = None,
        stance: np.ndarray | None = None,
        position_task: Literal["base", "com"] = "base",
    ) -> WBCReference:
        """Hold the pose q (default ``robot.q_nominal``) on the stance points (default: all), with reference
        forces that balance gravity at rest (min-norm over the stance points) and swing targets at the
        current swing frames."""
        q = robot.q_nominal if q is None else q
        model, data = robot.model, robot.model.createData()
        pin.framesForwardKinematics(model, data, q)
        nc = len(robot.contact_frame_ids)
        stance = np.ones(nc, dtype=bool) if stance is None else np.asarray(stance, dtype=bool)
        if position_task == "com":
            p = pin.centerOfMass(model, data, q).copy()
        else:
            p = q[:3].copy()
        swing_frames = _swing_frame_ids(robot)
        # Forces that balance gravity at rest (min-norm over the contacts), so the reference is consistent
        # with zero acceleration: standing exactly at q then needs no compromise between tasks.
        h_base = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))[:6]
        pin.computeJointJacobians(model, data, q)
        ids = [f for f, s in zip(robot.contact_frame_ids, stance, strict=True) if s]
        f_world = np.zeros((nc, 3))
        if ids:
            Jb = np.vstack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)[:3, :6] for f in ids])
            f_world[stance] = np.linalg.lstsq(Jb.T, h_base, rcond=None)[0].reshape(-1, 3)
        return cls(
            stance=stance,
            p_base_world=p,
            R_base_world=R_world_base_of(q),
            q_joints=q[7:].copy(),
            p_swing_world=np.array([data.oMf[f].translation for f in swing_frames]),
            R_swing_world=np.array([data.oMf[f].rotation for f in swing_frames]),
            f_world=f_world,
        )


@dataclass
class WBCSolution:
    """Result of one WBC solve.

    Attributes:
        a: (nv,) generalised accelerations (free-flyer LOCAL convention).
        f_world: (nc, 3) contact forces [N], world frame, zeros for swing points.
        tau: (nj,) joint torques [N m], always finite and within the torque limits.
        q_des, qd_des: (nj,) joint set-points one period ahead for the joint PD [rad], [rad/s].
        success: the QP was solved and its solution checked; False means a fallback is returned.
        relaxed: the QP failed and this is the relaxed QP's solution (``WBCConfig.relaxed_fallback``);
            False with ``success=False``: the previous (or static) torques.
        slack: largest residual of the held contacts' no-acceleration rows [m/s^2, rad/s^2] (0 when the
            QP succeeded, the relaxed solution's measured violation otherwise, inf for a fallback).
        status: human-readable status (backend status or the reason of failure).
        solve_time: build + QP wall time [s]; qp_time: QP backend only [s].
        iterations: backend iterations (-1 unknown); primal_residual, dual_residual: KKT infinity norms.
        problem, qp: the QP and its raw result (None for input failures), for inspection and tests. The
            primary QP's arrays are the layout's preallocated buffers: valid until the next solve with
            the same stance (copy them to keep them).
    """

    a: np.ndarray
    f_world: np.ndarray
    tau: np.ndarray
    q_des: np.ndarray
    qd_des: np.ndarray
    success: bool
    status: str
    solve_time: float
    qp_time: float = 0.0
    iterations: int = -1
    primal_residual: float = np.inf
    dual_residual: float = np.inf
    problem: QPProblem | None = None
    qp: QPResult | None = None
    relaxed: bool = False
    slack: float = 0.0


def _swing_frame_ids(robot: Robot) -> tuple[int, ...]:
    counts = np.bincount(robot.contact_foot_index, minlength=len(robot.foot_frame_ids))
    ids = []
    for foot, fid in enumerate(robot.foot_frame_ids):
        if counts[foot] == 1:
            ids.append(robot.contact_frame_ids[int(np.flatnonzero(robot.contact_foot_index == foot)[0])])
        else:
            ids.append(fid)
    return tuple(ids)


class WholeBodyController:
    """Torque QP whole-body controller for a :class:`robots.Robot`.

    Build once, call :meth:`solve` every control period. It owns its pinocchio.Data and QP solver
    (ProxQP kept warm per problem size by default).

    Attributes:
        swing_frame_ids: (nfeet,) frame tracked by each foot's swing task (see :class:`WBCReference`).
        tau_max: (nj,) torque limits used [N m] (URDF limits times ``config.tau_limit_scale``).
    """

    def __init__(self, robot: Robot, config: WBCConfig | None = None, solver: QPSolver | str | None = None) -> None:
        self.robot = robot
        self.config = cfg = WBCConfig() if config is None else config
        model = robot.model
        self.nv, self.nq, self.nj = model.nv, model.nq, model.nv - 6
        self.nc = len(robot.contact_frame_ids)
        self._init_frame_slots(robot)
        # Batch-of-one arrays of the fast assembly (wbc.assembly); WBCState writes M and h into them.
        self.terms = FrameTerms(1, self.nq, self.nv, len(self._slot_frame_ids))
        self.targets = TaskTargets.zeros(1, 1 + len(self._swing_slots), self.nj, self.nc)
        self.state = WBCState(model, M=self.terms.M[0], h=self.terms.h[0])
        if solver is None:
            solver = cfg.solver
        if isinstance(solver, str):
            limits = {"max_iter": cfg.max_iter, "max_iter_in": cfg.max_iter_in} if solver == "proxqp" else {}
            solver = make_solver(solver, **limits)
        self.solver = solver
        self.tau_max = np.asarray(robot.limits.tau_max, dtype=float) * cfg.tau_limit_scale
        # (nj,) joint position limits [rad] of the model (config.joint_limit_horizon_s)
        self._q_lower = np.asarray(model.lowerPositionLimit[7:], dtype=float).copy()
        self._q_upper = np.asarray(model.upperPositionLimit[7:], dtype=float).copy()
        if cfg.joint_limit_horizon_s is not None and not np.all(
            self._q_upper - self._q_lower > 2.0 * cfg.joint_limit_margin
        ):
            raise ValueError("joint_limit_margin leaves no room between some joint's limits")
        self._neg_tau_max = -self.tau_max
        self.base_frame_id = model.getFrameId(robot.config.base_link)
        self.swing_frame_ids = _swing_frame_ids(robot)
        counts = np.bincount(robot.contact_foot_index, minlength=len(robot.foot_frame_ids))
        self._swing_is_surface = counts > 1

        self._build_tasks(cfg)
        nfeet = len(self.swing_frame_ids)
        # (field, shape, may be None), stance first.
        self._reference_fields: tuple[tuple[str, tuple[int, ...], bool], ...] = (
            ("stance", (self.nc,), False),
            ("p_base_world", (3,), False),
            ("v_base_world", (3,), False),
            ("a_base_world", (3,), False),
            ("R_base_world", (3, 3), False),
            ("w_base_world", (3,), False),
            ("dw_base_world", (3,), False),
            ("q_joints", (self.nj,), False),
            ("p_swing_world", (nfeet, 3), False),
            ("v_swing_world", (nfeet, 3), True),
            ("a_swing_world", (nfeet, 3), True),
            ("R_swing_world", (nfeet, 3, 3), True),
            ("f_world", (self.nc, 3), False),
        )
        self._contact_sets: dict[bytes, ContactSet] = {}
        self._layouts: dict[bytes, tuple[WBCLayout, ContactSet]] = {}
        self._grid = self._task_grid()
        self._previous: WBCSolution | None = None
        # Its own solver (never the primary's: the primary QP's warm starts must not see relaxed problems).
        self._relaxed_solver = make_solver(cfg.relaxed_solver) if cfg.relaxed_fallback else None
        self._last_relaxed_slack = math.inf  # slack of a relaxed solution rejected by relaxed_max_slack
        self._lex_solver = make_solver(cfg.relaxed_solver) if cfg.lexicographic_fallback else None

    # ------------------------------------------------------------------ public
    def contact_set(self, stance: np.ndarray) -> ContactSet:
        """The (cached) :class:`ContactSet` of a stance mask (nc,) bool."""
        stance = np.asarray(stance, dtype=bool)
        key = stance.tobytes()
        cs = self._contact_sets.get(key)
        if cs is None:
            r = self.robot
            cs = ContactSet(stance, r.contact_frame_ids, r.contact_foot_index, r.foot_frame_ids, self.nv)
            self._contact_sets[key] = cs
        return cs

    def update_state(self, q: np.ndarray, v: np.ndarray) -> None:
        """Run this step's Pinocchio pass at (q (nq,), v (nv,)) (``computeAllTerms``, frame placements).

        A caller that needs the kinematics before the WBC (the classical controller's state stage:
        CoM, contact positions) calls this once and then ``solve(..., state_ready=True)`` with the same
        q and v, so a control step makes one Pinocchio pass; ``self.state.data`` holds its results.
        """
        self.state.update(q, v)
        self.terms.q[0] = q
        self.terms.v[0] = v

    def build(
        self, q: np.ndarray, v: np.ndarray, reference: WBCReference, *, state_ready: bool = False
    ) -> tuple[QPProblem, ContactSet]:
        """Update the model at (q, v) (unless ``state_ready``: :meth:`update_state` was called with them),
        write the task targets of ``reference`` and assemble the QP in the layout's preallocated arrays
        (:mod:`wbc.assembly`). The returned arrays are overwritten by the next build of the same layout."""
        if not state_ready:
            self.update_state(q, v)
        layout, contacts = self.layout(reference.stance)
        self.write_targets(reference, contacts)
        gather_frame_terms(self.robot.model, self.state.data, self._slot_frame_ids, self._com_slot, layout, self.terms)
        assemble(layout, self.terms, self.targets)
        contacts.Jc = layout.Jc[0]
        problem = QPProblem(*layout.problem_arrays())
        if self.config.joint_limit_horizon_s is not None:
            problem = problem._replace(**self._joint_limit_box(q, v, problem.H.shape[0]))
        return problem, contacts

    def build_reference(self, q: np.ndarray, v: np.ndarray, reference: WBCReference) -> tuple[QPProblem, ContactSet]:
        """The same QP from the task and constraint objects (:mod:`wbc.tasks`, :mod:`wbc.constraints`)
        summed by :func:`wbc.qp.build_qp`: the readable reference the fast :meth:`build` is tested against."""
        state = self.state
        self.update_state(q, v)
        contacts = self.contact_set(reference.stance)
        contacts.update(state)
        ref = reference
        self.position_task.set_target(ref.p_base_world, ref.v_base_world, ref.a_base_world)
        self.orientation_task.set_target(R_world=ref.R_base_world, w_world=ref.w_base_world, dw_world=ref.dw_base_world)
        tasks: list[Task] = [self.position_task, self.orientation_task]
        zeros = np.zeros(3)
        for foot in contacts.swing_feet:
            task = self.swing_tasks[foot]
            R = None
            if self._swing_is_surface[foot]:
                R = ref.R_swing_world[foot] if ref.R_swing_world is not None else _yaw_only(ref.R_base_world)
            task.set_target(
                ref.p_swing_world[foot],
                zeros if ref.v_swing_world is None else ref.v_swing_world[foot],
                zeros if ref.a_swing_world is None else ref.a_swing_world[foot],
                R,
                zeros,
                zeros,
            )
            tasks.append(task)
        self.posture_task.set_target(ref.q_joints)
        self.force_task.set_target(ref.f_world)
        tasks += [self.posture_task, self.force_task, *self.regularization]
        problem = build_qp(tasks, self.constraints, state, contacts)
        if self.config.joint_limit_horizon_s is not None:
            problem = problem._replace(**self._joint_limit_box(q, v, problem.H.shape[0]))
        return problem, contacts

    def _joint_limit_box(self, q: np.ndarray, v: np.ndarray, nx: int) -> dict[str, np.ndarray]:
        """``lb``, ``ub`` (nx,) of ``config.joint_limit_horizon_s``: joint accelerations [rad/s^2] that keep
        ``q + qd h + a h^2 / 2`` within the limits less the margin; the base and the forces are free.

        lb < ub always (the limits are more than twice the margin apart), so the box alone is feasible; a
        joint already beyond a limit gets an acceleration bound that drives it back."""
        cfg = self.config
        h = cfg.joint_limit_horizon_s
        qj, vj = q[7:], v[6:]
        ahead = qj + vj * h
        k = 2.0 / (h * h)
        lb = np.full(nx, -np.inf)
        ub = np.full(nx, np.inf)
        nv = self.nv
        lb[6:nv] = k * (self._q_lower + cfg.joint_limit_margin - ahead)
        ub[6:nv] = k * (self._q_upper - cfg.joint_limit_margin - ahead)
        # A joint without finite limits (continuous) stays free.
        lb[6:nv][~np.isfinite(self._q_lower)] = -np.inf
        ub[6:nv][~np.isfinite(self._q_upper)] = np.inf
        return {"lb": lb, "ub": ub}

    #: WBCConfig fields :meth:`retune` may change: gains, weights and the friction pyramid. The others
    #: shape the problem or its solver (task kinds, solver, limits, fallbacks) and stay as built.
    RETUNABLE_FIELDS = (
        "kp_base", "kd_base", "w_base", "kp_base_rot", "kd_base_rot", "w_base_rot", "kp_swing", "kd_swing",
        "w_swing", "w_force", "kp_posture", "kd_posture", "w_posture", "posture_joint_weights", "w_acc_reg",
        "w_force_reg", "contact_kd", "mu", "f_min", "f_max",
    )  # fmt: skip

    def retune(self, config: WBCConfig) -> None:
        """Use ``config``'s gains, weights and friction pyramid from the next solve on (the settings a
        controller schedules by the command, :attr:`wbc.classical.ClassicalConfig.speed_schedule`),
        keeping the solver, its warm starts and the previous solution (the fallback's). The QP of every
        later solve is the one a controller built with ``config`` would assemble.

        Raises:
            ValueError: ``config`` differs from the current one in a field outside :data:`RETUNABLE_FIELDS`.
        """
        if config == self.config:
            return
        fixed = self.fixed_fields_changed(config)
        if fixed:
            raise ValueError(f"WBC retune changes {', '.join(fixed)}: only gains, weights and mu may change")
        self.config = config
        self._build_tasks(config)
        self._grid = self._task_grid()
        self._layouts.clear()

    def fixed_fields_changed(self, config: WBCConfig) -> list[str]:
        """The fields outside :data:`RETUNABLE_FIELDS` in which ``config`` differs from the current one."""
        return [
            f.name
            for f in dataclasses.fields(WBCConfig)
            if f.name not in self.RETUNABLE_FIELDS and getattr(config, f.name) != getattr(self.config, f.name)
        ]

    @property
    def sole_feet(self) -> np.ndarray:
        """(n_feet,) bool: the feet that touch with a surface (several contact points: a sole), not a point."""
        return self._swing_is_surface.copy()

    @property
    def layout_key(self) -> tuple:
        """What a cached QP layout depends on besides the stance: the current gains, weights and pyramid
        (the batched controller groups robots by it; equal keys = interchangeable layouts)."""
        return (self.position_task.weight, self._gains_key)

    def set_base_position_weight(self, weight: float) -> None:
        """Set the weight of the base (or CoM) position task (``config.w_base`` at construction), a setting
        the caller changes with the command (:class:`wbc.classical.FastWalkConfig`). The cached QP layouts
        carry the task weights, so a new value drops them (each stance's is rebuilt at its next solve).

        Raises:
            ValueError: a weight that is not a finite number >= 0.
        """
        weight = float(weight)
        if weight == self.position_task.weight:
            return
        if not (math.isfinite(weight) and weight >= 0.0):
            raise ValueError(f"base position weight must be a finite number >= 0, got {weight}")
        self.position_task.weight = weight
        self._grid.w[0, :3] = weight
        self._layouts.clear()

    def layout(self, stance: np.ndarray) -> tuple[WBCLayout, ContactSet]:
        """The (cached) preallocated :class:`wbc.assembly.WBCLayout` and :class:`ContactSet` of a stance
        mask (nc,) bool."""
        stance = np.asarray(stance, dtype=bool)
        key = stance.tobytes()
        hit = self._layouts.get(key)
        if hit is None:
            contacts = self.contact_set(stance)
            hit = (self.make_layout(contacts, batch=1), contacts)
            self._layouts[key] = hit
        return hit

    def _init_frame_slots(self, robot: Robot) -> None:
        """Frame slots of the fast assembly: base, each foot's swing frame, the contact points, the feet
        held as surfaces (deduplicated), then the CoM pseudo-slot for ``position_task == "com"``."""
        model = robot.model
        base = model.getFrameId(robot.config.base_link)
        ids: list[int] = []

        def slot(fid: int) -> int:
            if fid not in ids:
                ids.append(fid)
            return ids.index(fid)

        self._base_slot = slot(base)
        self._swing_slots = tuple(slot(f) for f in _swing_frame_ids(robot))
        self._contact_slots = tuple(slot(f) for f in robot.contact_frame_ids)
        self._foot_slots = tuple(slot(f) for f in robot.foot_frame_ids)
        self._com_slot: int | None = None
        if self.config.position_task == "com":
            self._com_slot = len(ids)
            ids.append(-1)
        self._slot_frame_ids = tuple(ids)
        self._slot_of_frame = {f: i for i, f in enumerate(ids) if f >= 0}

    def _build_tasks(self, cfg: WBCConfig) -> None:
        """The tasks and constraints of ``cfg`` (its gains, weights and friction coefficient)."""
        # Read by layout_key at every batched step: built here, once per config.
        self._gains_key = tuple(getattr(cfg, f) for f in self.RETUNABLE_FIELDS)
        if cfg.position_task == "com":
            self.position_task: Task = ComTask(cfg.kp_base, cfg.kd_base, cfg.w_base)
        else:
            self.position_task = FrameTask(self.base_frame_id, "position", cfg.kp_base, cfg.kd_base, cfg.w_base)
        self.orientation_task = FrameTask(
            self.base_frame_id, "orientation", cfg.kp_base_rot, cfg.kd_base_rot, cfg.w_base_rot
        )
        self.swing_tasks = [
            FrameTask(fid, "pose" if surf else "position", cfg.kp_swing, cfg.kd_swing, cfg.w_swing)
            for fid, surf in zip(self.swing_frame_ids, self._swing_is_surface, strict=True)
        ]
        jw = None if cfg.posture_joint_weights is None else np.asarray(cfg.posture_joint_weights)
        self.posture_task = PostureTask(self.nv, cfg.kp_posture, cfg.kd_posture, cfg.w_posture, jw)
        self.force_task = ContactForceTask(cfg.w_force, self.nc)
        self.regularization = [
            RegularizationTask(cfg.w_acc_reg, "a", self.nv),
            RegularizationTask(cfg.w_force_reg, "f", self.nv),
        ]
        self.constraints: list[Constraint] = [
            FloatingBaseDynamics(),
            ContactAcceleration(cfg.contact_kd),
            FrictionPyramid(cfg.mu, cfg.f_min, cfg.f_max, cfg.pyramid),
            TorqueLimits(self.tau_max),
        ]

    def _task_grid(self) -> TaskGrid:
        """The (target slot, component) grid of the motion tasks (:class:`wbc.assembly.TaskGrid`)."""
        cfg = self.config
        n_slots = 1 + len(self._swing_slots)
        pos_slot = self._base_slot if self._com_slot is None else self._com_slot
        frame = np.zeros((n_slots, 6), dtype=int)
        frame[0, :3], frame[0, 3:] = pos_slot, self._base_slot
        frame[1:] = np.array(self._swing_slots)[:, None]
        kp, kd, w = (np.zeros((n_slots, 6)) for _ in range(3))
        kp[0, :3], kd[0, :3], w[0, :3] = cfg.kp_base, cfg.kd_base, cfg.w_base
        kp[0, 3:], kd[0, 3:], w[0, 3:] = cfg.kp_base_rot, cfg.kd_base_rot, cfg.w_base_rot
        kp[1:], kd[1:], w[1:] = cfg.kp_swing, cfg.kd_swing, cfg.w_swing
        ang = [0] + [1 + f for f in range(len(self._swing_slots)) if self._swing_is_surface[f]]
        return TaskGrid(
            frame=frame,
            comp=np.tile(np.arange(6), (n_slots, 1)),
            lin_frame=frame[:, 0].copy(),
            kp=kp,
            kd=kd,
            w=w,
            ang_slot=np.array(ang, dtype=int),
            ang_frame=frame[ang, 3].copy(),
        )

    def make_layout(self, contacts: ContactSet, batch: int) -> WBCLayout:
        """A new :class:`WBCLayout` of a contact set (task rows, slots, constants) for ``batch`` robots
        (the batched controller builds one per contact layout and group of robots)."""
        cfg, nv = self.config, self.nv
        pos_slot = self._base_slot if self._com_slot is None else self._com_slot
        # Task rows, in build_qp's order: base position, base orientation, then each swing foot's rows.
        rows = list(range(6))
        for foot in contacts.swing_feet:
            rows += [6 * (1 + foot) + c for c in range(6 if self._swing_is_surface[foot] else 3)]
        held = [(self._slot_of_frame[fid], c) for fid, k in contacts.held for c in range(k)]
        point_slots = [self._contact_slots[i] for i in contacts.stance_idx]
        swing = [self._swing_slots[f] for f in contacts.swing_feet]
        jac = [self._base_slot, pos_slot, *swing, *point_slots, *(f for f, _ in held)]
        drift = [self._base_slot, pos_slot, *swing, *(f for f, _ in held)]
        post_w = np.ones(self.nj) if cfg.posture_joint_weights is None else np.asarray(cfg.posture_joint_weights)
        # The posture task's rows are sqrt(w_j) (a_j - a_des_j): its Hessian is w_posture w_j on the joints.
        sqrt_w = np.sqrt(post_w)
        posture_w = cfg.w_posture * sqrt_w * sqrt_w
        diag_a = np.full(nv, cfg.w_acc_reg)
        diag_a[6:] += posture_w
        return WBCLayout(
            batch=batch,
            nv=nv,
            nc=self.nc,
            stance_idx=contacts.stance_idx,
            grid=self._grid,
            rows=np.array(rows, dtype=int),
            jac_slots=tuple(dict.fromkeys(jac)),
            drift_slots=tuple(dict.fromkeys(drift)),
            point_slots=np.array(point_slots, dtype=int),
            held_frame=np.array([f for f, _ in held], dtype=int),
            held_comp=np.array([c for _, c in held], dtype=int),
            diag_a=diag_a,
            posture_w=posture_w,
            kp_posture=cfg.kp_posture,
            kd_posture=cfg.kd_posture,
            w_force=cfg.w_force,
            w_force_reg=cfg.w_force_reg,
            contact_kd=cfg.contact_kd,
            mu=cfg.mu,
            f_min=cfg.f_min,
            f_max=cfg.f_max,
            tau_max=self.tau_max,
            pyramid=cfg.pyramid,
        )

    def write_targets(
        self, ref: WBCReference, contacts: ContactSet, targets: TaskTargets | None = None, i: int = 0
    ) -> None:
        """Write ``ref`` into row ``i`` of ``targets`` (default: this controller's batch of one)
        (:class:`wbc.assembly.TaskTargets`; slot 0: base, 1 + f: foot f)."""
        T = self.targets if targets is None else targets
        p, v, a = T.p_ref[i], T.v_ref[i], T.a_ref[i]
        p[0] = ref.p_base_world
        v[0, :3], v[0, 3:] = ref.v_base_world, ref.w_base_world
        a[0, :3], a[0, 3:] = ref.a_base_world, ref.dw_base_world
        T.R_ref[i, 0] = ref.R_base_world
        p[1:] = ref.p_swing_world
        # Swing feet: angular velocity and acceleration targets are zero (rows 3: of v_ref, a_ref stay 0).
        if ref.v_swing_world is None:
            v[1:, :3] = 0.0
        else:
            v[1:, :3] = ref.v_swing_world
        if ref.a_swing_world is None:
            a[1:, :3] = 0.0
        else:
            a[1:, :3] = ref.a_swing_world
        surface = [f for f in contacts.swing_feet if self._swing_is_surface[f]]
        if surface:
            R_flat = _yaw_only(ref.R_base_world) if ref.R_swing_world is None else None
            for foot in surface:
                T.R_ref[i, 1 + foot] = R_flat if R_flat is not None else ref.R_swing_world[foot]
        T.q_joints[i] = ref.q_joints
        T.f_ref[i] = ref.f_world

    def solve(self, q: np.ndarray, v: np.ndarray, reference: WBCReference, *, state_ready: bool = False) -> WBCSolution:
        """One WBC step at state (q (nq,), v (nv,)) toward ``reference``. Never raises on bad numbers:
        NaN/inf inputs, an infeasible QP or a backend failure give ``success=False`` and a finite fallback.

        ``state_ready``: :meth:`update_state` was just called with these q and v (one Pinocchio pass per
        control step); the solution's ``problem`` arrays are overwritten by the next solve of its layout."""
        t0 = time.perf_counter()
        prepared = self.prepare(q, v, reference, t0, state_ready=state_ready)
        if isinstance(prepared, WBCSolution):
            return prepared
        problem, contacts = prepared
        # ProxQP is told that the problem was checked (prepare did; the check is a noticeable part of a solve call).
        solver = self.solver
        result = solver.solve(problem, checked=True) if isinstance(solver, ProxQPSolver) else solver.solve(problem)
        return self.finish(q, v, problem, contacts, result, t0)

    def prepare(
        self, q: np.ndarray, v: np.ndarray, reference: WBCReference, t0: float, *, state_ready: bool = False
    ) -> tuple[QPProblem, ContactSet] | WBCSolution:
        """The first half of :meth:`solve`: check the inputs and build the QP (checked finite), or the
        fallback solution when either fails (``t0``: the solve's start, for ``solve_time``)."""
        bad = self._check_inputs(q, v, reference)
        if bad:
            return self._fallback(q, v, f"invalid input: {bad}", t0)
        try:
            problem, contacts = self.build(q, v, reference, state_ready=state_ready)
        except (ValueError, IndexError, TypeError, RuntimeError) as exc:
            return self._fallback(q, v, f"QP build failed: {exc}", t0)
        return self.checked(q, v, problem, contacts, t0)

    def checked(
        self, q: np.ndarray, v: np.ndarray, problem: QPProblem, contacts: ContactSet, t0: float
    ) -> tuple[QPProblem, ContactSet] | WBCSolution:
        """(problem, contacts) when every QP array is finite, else the fallback: NaN/inf never reaches a
        backend (the solvers check again)."""
        bad = problem.nonfinite()
        if bad:
            return self._fallback(q, v, f"QP build produced non-finite terms ({bad})", t0, problem)
        return problem, contacts

    def finish(
        self, q: np.ndarray, v: np.ndarray, problem: QPProblem, contacts: ContactSet, result: QPResult, t0: float
    ) -> WBCSolution:
        """The second half of :meth:`solve`: the solution from the primary QP's ``result`` (checked
        against the hard constraints), or the relaxed QP's, or the fallback."""
        # Checked here, whatever the backend says: a solution that breaks the hard constraints is a failure.
        viol = problem.max_violation(result.x)
        if not result.success or viol > self.config.feasibility_tol:
            status = result.status if not result.success else f"constraint violation {viol:.2e}"
            status = f"QP failed ({self.solver.name}): {status}"
            if self._relaxed_solver is not None and contacts.n_held_rows:
                self._last_relaxed_slack = math.inf
                relaxed = self._solve_relaxed(q, v, problem, contacts, status, t0)
                if relaxed is not None:
                    return relaxed
                if math.isfinite(self._last_relaxed_slack):
                    status += f"; relaxed QP slack {self._last_relaxed_slack:.2e} > {self.config.relaxed_max_slack:g}"
            if self._relaxed_solver is not None and self.config.w_torque_slack is not None:
                soft = self._solve_torque_relaxed(q, v, problem, contacts, status, t0)
                if soft is not None:
                    return soft
            if self._lex_solver is not None and contacts.n_held_rows:
                lex = self._solve_lexicographic(q, v, problem, contacts, status, t0)
                if lex is not None:
                    return lex
            return self._fallback(q, v, status, t0, problem, result)
        sol = self._from_x(q, v, result.x, contacts, result.status)
        sol.solve_time = time.perf_counter() - t0
        sol.qp_time, sol.iterations = result.solve_time, result.iterations
        sol.primal_residual, sol.dual_residual = result.primal_residual, result.dual_residual
        sol.problem, sol.qp = problem, result
        self._previous = sol
        return sol

    def reset(self) -> None:
        """Forget the previous solution (fallback) and, for ProxQP, the warm starts."""
        self._previous = None
        for solver in (self.solver, self._relaxed_solver):
            reset = getattr(solver, "reset", None)
            if callable(reset):
                reset()

    def relaxed_problem(self, problem: QPProblem, contacts: ContactSet) -> tuple[QPProblem, np.ndarray, np.ndarray]:
        """The feasibility-first relaxation of a WBC problem built for ``contacts``.

        The held contacts' rows ``A_c x = b_c`` (the equality rows after the 6 floating-base rows) move
        into the cost as ``w_contact_slack ||A_c x - b_c||^2``; everything else is unchanged. Returns the
        relaxed problem and (A_c, b_c), whose residual at a solution is the slack.
        """
        H, g, A, b, C, l, u = problem[:7]  # the WBC problems have no box bounds
        # Rows: FloatingBaseDynamics (6) first, then ContactAcceleration (self.constraints' order).
        if A.shape[0] != 6 + contacts.n_held_rows:
            raise ValueError(f"expected {6 + contacts.n_held_rows} equality rows, got {A.shape[0]}")
        A_c, b_c = A[6:], b[6:]
        w = self.config.w_contact_slack
        WAt = w * A_c.T
        relaxed = QPProblem(H + WAt @ A_c, g - WAt @ b_c, A[:6], b[:6], C, l, u)
        return relaxed, A_c, b_c

    def _solve_relaxed(
        self, q: np.ndarray, v: np.ndarray, problem: QPProblem, contacts: ContactSet, why: str, t0: float
    ) -> WBCSolution | None:
        """The relaxed QP's solution (``relaxed=True``, ``success=False``), or None if it failed too or its
        slack exceeds ``config.relaxed_max_slack`` (the status then says so).

        Solved by a solver of its own (``config.relaxed_solver``), so that the primary QP's warm starts
        never see it.
        """
        relaxed, A_c, b_c = self.relaxed_problem(problem, contacts)
        result = self._relaxed_solver.solve(relaxed)
        if not result.success or relaxed.max_violation(result.x) > self.config.feasibility_tol:
            return None
        slack = float(np.max(np.abs(A_c @ result.x - b_c), initial=0.0))
        if slack > self.config.relaxed_max_slack:
            self._last_relaxed_slack = slack
            return None
        sol = self._from_x(q, v, result.x, contacts, f"relaxed (contact slack {slack:.2e}) after {why}")
        sol.success, sol.relaxed, sol.slack = False, True, slack
        sol.solve_time = time.perf_counter() - t0
        sol.qp_time, sol.iterations = result.solve_time, result.iterations
        sol.primal_residual, sol.dual_residual = result.primal_residual, result.dual_residual
        sol.problem, sol.qp = relaxed, result
        return sol

    def torque_relaxed_problem(self, problem: QPProblem) -> QPProblem:
        """The WBC problem with soft torque limits, for ``x' = [x, s]`` with ``s`` (nj,) [N m].

        The torque-limit rows ``l <= C_tau x <= u`` (the last nj inequality rows, ``TorqueLimits``)
        become ``l <= C_tau x - s <= u`` with ``w_torque_slack ||s||^2`` in the cost; the dynamics,
        the held contacts and the friction pyramids stay hard. The commanded torques are then clipped
        to the limits (``_from_x``), which is what the actuator does with any command.
        """
        H, g, A, b, C, l, u = problem[:7]  # the WBC problems have no box bounds
        nx, nj = H.shape[0], self.nj
        H2 = np.zeros((nx + nj, nx + nj))
        H2[:nx, :nx] = H
        H2[nx:, nx:] = self.config.w_torque_slack * np.eye(nj)
        A2 = np.hstack([A, np.zeros((A.shape[0], nj))])
        C2 = np.hstack([C, np.zeros((C.shape[0], nj))])
        C2[-nj:, nx:] = -np.eye(nj)
        return QPProblem(H2, np.concatenate([g, np.zeros(nj)]), A2, b, C2, l, u)

    def _solve_torque_relaxed(
        self, q: np.ndarray, v: np.ndarray, problem: QPProblem, contacts: ContactSet, why: str, t0: float
    ) -> WBCSolution | None:
        """The soft-torque-limit QP's solution (``relaxed=True``, slack 0: the contacts are held), or None."""
        soft = self.torque_relaxed_problem(problem)
        result = self._relaxed_solver.solve(soft)
        if not result.success or soft.max_violation(result.x) > self.config.feasibility_tol:
            return None
        nx = problem.H.shape[0]
        excess = float(np.max(np.abs(result.x[nx:]), initial=0.0))
        sol = self._from_x(
            q, v, result.x[:nx], contacts, f"torque-relaxed (torque excess {excess:.2e} N m) after {why}"
        )
        sol.success, sol.relaxed, sol.slack = False, True, 0.0
        sol.solve_time = time.perf_counter() - t0
        sol.qp_time, sol.iterations = result.solve_time, result.iterations
        sol.primal_residual, sol.dual_residual = result.primal_residual, result.dual_residual
        sol.problem, sol.qp = soft, result
        return sol

    def _solve_lexicographic(
        self, q: np.ndarray, v: np.ndarray, problem: QPProblem, contacts: ContactSet, why: str, t0: float
    ) -> WBCSolution | None:
        """The two-stage feasibility-first answer (:func:`wbc.fallback.solve_lexicographic`; ``relaxed=True``,
        ``slack``: its held-contact acceleration error), or None when a stage failed."""
        lex = solve_lexicographic(problem, self._lex_solver, feasibility_tol=self.config.feasibility_tol)
        if not lex.success:
            return None
        sol = self._from_x(
            q, v, lex.x, contacts, f"lexicographic (contact slack {lex.slack:.2e}, {lex.status}) after {why}"
        )
        sol.success, sol.relaxed, sol.slack = False, True, lex.slack
        sol.solve_time = time.perf_counter() - t0
        sol.qp_time, sol.iterations = lex.solve_time, lex.iterations
        sol.primal_residual, sol.dual_residual = lex.result2.primal_residual, lex.result2.dual_residual
        sol.problem, sol.qp = lex.stage2, lex.result2
        return sol

    # ------------------------------------------------------------------ internals
    def _from_x(self, q: np.ndarray, v: np.ndarray, x: np.ndarray, contacts: ContactSet, status: str) -> WBCSolution:
        nv, state = self.nv, self.state
        a, f = x[:nv], x[nv:]
        tau = state.M[6:] @ a + state.h[6:]
        if f.size:
            tau -= contacts.Jc[:, 6:].T @ f
        # The backend meets the limits to its tolerance only; the command must meet them exactly.
        tau = np.minimum(np.maximum(tau, self._neg_tau_max), self.tau_max)
        f_world = np.zeros((self.nc, 3))
        f_world[contacts.stance_idx] = f.reshape(-1, 3)
        dt = self.config.dt
        qd, a_j = v[6:], a[6:]
        q_des, qd_des = q[7:] + qd * dt + 0.5 * a_j * dt * dt, qd + a_j * dt
        return WBCSolution(
            a=a.copy(),
            f_world=f_world,
            tau=tau,
            q_des=q_des,
            qd_des=qd_des,
            success=True,
            status=status,
            solve_time=0.0,
        )

    def _check_inputs(self, q: np.ndarray, v: np.ndarray, ref: WBCReference) -> str:
        """Empty string when the inputs are usable, else the reason (shape or NaN/inf, with the field name)."""
        q, v = np.asarray(q), np.asarray(v)
        if q.shape != (self.nq,) or v.shape != (self.nv,):
            return f"q must be ({self.nq},) and v ({self.nv},), got {q.shape} and {v.shape}"
        if not _finite(q, v):
            return "state q or v contains NaN or inf"
        total = 0.0
        for name, shape, optional in self._reference_fields:
            value = getattr(ref, name)
            if value is None:
                if optional:
                    continue
                return f"reference.{name} is missing"
            if not isinstance(value, np.ndarray):
                value = np.asarray(value)
            if value.shape != shape:
                return f"reference.{name} must have shape {shape}, got {value.shape}"
            if name != "stance":
                total += value.sum()
        if not math.isfinite(total):
            bad = [
                n
                for n, _, _ in self._reference_fields[1:]
                if getattr(ref, n) is not None and not _finite(np.asarray(getattr(ref, n), dtype=float))
            ]
            return f"reference {', '.join(bad) or 'fields'} contain NaN or inf"
        return ""

    def _fallback(
        self,
        q: np.ndarray,
        v: np.ndarray,
        status: str,
        t0: float,
        problem: QPProblem | None = None,
        result: QPResult | None = None,
    ) -> WBCSolution:
        """Previous solution's torques, else zero-acceleration static torques, clipped; joint set-points
        hold the current joint positions (or the previous set-points when the state is unusable)."""
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        state_ok = q.shape == (self.nq,) and v.shape == (self.nv,) and _finite(q, v)
        prev = self._previous
        if prev is not None:
            tau, f_world = prev.tau.copy(), prev.f_world.copy()
        elif state_ok:
            tau, f_world = self._static_torques(q)
        else:
            tau, f_world = np.zeros(self.nj), np.zeros((self.nc, 3))
        tau = np.clip(np.nan_to_num(tau, nan=0.0, posinf=0.0, neginf=0.0), -self.tau_max, self.tau_max)
        if state_ok:
            q_des, qd_des = q[7:].copy(), np.zeros(self.nj)
        elif prev is not None:
            q_des, qd_des = prev.q_des.copy(), np.zeros(self.nj)
        else:
            q_des, qd_des = self.robot.q_nominal[7:].copy(), np.zeros(self.nj)
        sol = WBCSolution(
            a=np.zeros(self.nv),
            f_world=f_world,
            tau=tau,
            q_des=q_des,
            qd_des=qd_des,
            success=False,
            status=status,
            solve_time=time.perf_counter() - t0,
            problem=problem,
            qp=result,
            slack=math.inf,
        )
        if result is not None:
            sol.qp_time, sol.iterations = result.solve_time, result.iterations
            sol.primal_residual, sol.dual_residual = result.primal_residual, result.dual_residual
        return sol

    def _static_torques(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Zero-velocity, zero-acceleration torques with all contacts carrying the base wrench (min-norm f)."""
        state = self.state
        state.update(q, np.zeros(self.nv))
        contacts = self.contact_set(np.ones(self.nc, dtype=bool))
        contacts.update(state)
        Jc = contacts.Jc
        f, *_ = np.linalg.lstsq(Jc[:, :6].T, state.h[:6], rcond=None)
        tau = state.h[6:] - Jc[:, 6:].T @ f
        f_world = f.reshape(-1, 3)
        return tau, f_world


def _finite(*arrays: np.ndarray) -> bool:  # arrays: numpy arrays (ndarray.sum is the cheap call)
    """True when every entry is finite (one sum per array: any NaN/inf makes it non-finite)."""
    for a in arrays:
        if not math.isfinite(a.sum()):
            return False
    return True


def _yaw_only(R: np.ndarray) -> np.ndarray:
    """world_R with the yaw of R and zero roll/pitch (a flat sole under the base heading)."""
    return rot_z(yaw_of(R))
