"""Preallocated, batch-ready assembly of the whole-body QP (the fast path of :mod:`wbc.whole_body`).

The same QP as the task/constraint objects of :mod:`wbc.tasks` and :mod:`wbc.constraints` summed by
:func:`wbc.qp.build_qp` (``tests/test_wbc_assembly.py`` checks them equal to 1e-10), written as a few
array operations over a leading batch dimension ``B`` (one robot: ``B = 1``):

1. Per robot, Pinocchio (:func:`gather_frame_terms`): one ``computeAllTerms`` pass (shared with the
   classical controller's state stage, see :class:`wbc.tasks.WBCState`) and, for the frames a contact
   layout needs, their LOCAL_WORLD_ALIGNED Jacobians and drifts ``Jdot v`` copied into
   :class:`FrameTerms` arrays.
2. Pure arrays (:func:`assemble`), vectorised over ``B`` robots that share one :class:`WBCLayout`
   (robots with different contact states form different groups): one stacked task Jacobian
   ``J_t (B, k, nv)`` gives ``H_aa = J_t^T W J_t`` and ``g_a = -J_t^T W b_t``; the posture task and the
   regularisation are diagonal and added as such; the dynamics, contact and torque rows are copied
   into the layout's preallocated ``H, g, A, b, C, l, u`` (their constant parts, the force block of H
   and the friction pyramids, are written once per layout).

Decision vector per robot: ``x = [a (nv), f (3 ns)]`` (free-flyer LOCAL accelerations, world-frame
forces of the ns stance points in contact-index order). Row order of the QP (as :func:`build_qp`):
equalities = 6 floating-base rows, then the held contacts' rows; inequalities = 5 pyramid rows per
stance point, then the nj torque-limit rows.

Task rows (``k`` of them per layout): base position (3: base frame or CoM), base orientation (3),
then per swing foot 3 (point foot) or 6 (sole: position + orientation). Each row ``r`` reads one
component ``comp[r]`` in 0..5 (linear x, y, z, angular x, y, z) of one *frame slot* ``frame[r]`` (a
Jacobian row, a drift and a velocity entry) and of one *target slot* ``slot[r]`` (0: the base, 1 + i:
foot i), with per-row weight, kp, kd::

    b_r = a_ref[slot, comp] + kp_r e[slot, comp] + kd_r (v_ref[slot, comp] - (J v)[frame, comp]) - drift[frame, comp]

with ``e = p_ref - p`` (linear) and ``log3(R_ref R^T)`` (angular), world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mpc import friction_pyramid_faces

__all__ = ["FrameTerms", "TaskGrid", "TaskTargets", "WBCLayout", "assemble", "gather_frame_terms", "log3_batch"]

_LWA = pin.LOCAL_WORLD_ALIGNED


class FrameTerms:
    """Model terms of B robots at their current states (batch axis first).

    Attributes:
        M: (B, nv, nv) joint-space inertia [kg, kg m^2]; h: (B, nv) nonlinear effects [N, N m].
        J: (B, nF, 6, nv) LOCAL_WORLD_ALIGNED Jacobians of the frame slots (rows linear, angular;
            the CoM slot, when there is one, holds ``J_com`` in its linear rows and zeros below).
        drift: (B, nF, 6) ``Jdot v`` of the frame slots (classical acceleration at a = 0) [m/s^2, rad/s^2].
        T: (B, nF, 4, 4) world placements of the frame slots (homogeneous); ``p`` (B, nF, 3) [m] and
            ``R`` (B, nF, 3, 3) world_R_frame are views of it (identity rotation for the CoM slot).
        q: (B, nq), v: (B, nv) the states (free-flyer LOCAL velocity).

    Slots a layout does not use are left as they were (finite) and never read.
    """

    def __init__(self, batch: int, nq: int, nv: int, n_frames: int) -> None:
        self.M = np.zeros((batch, nv, nv))
        self.h = np.zeros((batch, nv))
        self.J = np.zeros((batch, n_frames, 6, nv))
        self.drift = np.zeros((batch, n_frames, 6))
        self.T = np.zeros((batch, n_frames, 4, 4))
        self.T[:] = np.eye(4)
        self.p = self.T[..., :3, 3]
        self.R = self.T[..., :3, :3]
        self.q = np.zeros((batch, nq))
        self.v = np.zeros((batch, nv))


@dataclass
class TaskTargets:
    """Task references of B robots, by target slot (0: base, 1 + i: foot i), world frame.

    Attributes:
        p_ref: (B, nS, 3) position targets [m] (slot 0: base origin or CoM).
        R_ref: (B, nS, 3, 3) world_R targets (read for the slots with angular rows).
        v_ref: (B, nS, 6) [linear m/s, angular rad/s]; a_ref: (B, nS, 6) feed-forward accelerations.
        q_joints: (B, nj) posture targets [rad]; f_ref: (B, nc, 3) reference forces [N].
    """

    p_ref: np.ndarray
    R_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    q_joints: np.ndarray
    f_ref: np.ndarray

    @classmethod
    def zeros(cls, batch: int, n_slots: int, nj: int, nc: int) -> TaskTargets:
        R = np.zeros((batch, n_slots, 3, 3))
        R[:] = np.eye(3)
        return cls(
            p_ref=np.zeros((batch, n_slots, 3)),
            R_ref=R,
            v_ref=np.zeros((batch, n_slots, 6)),
            a_ref=np.zeros((batch, n_slots, 6)),
            q_joints=np.zeros((batch, nj)),
            f_ref=np.zeros((batch, nc, 3)),
        )


@dataclass(frozen=True)
class TaskGrid:
    """Where each (target slot, component) of the motion tasks reads its terms, and its gains (per robot).

    The motion tasks' rows are a subset of a fixed grid of ``nS x 6`` (target slot, component) pairs:
    slot 0 is the base (linear rows: base frame or CoM, angular rows: base frame), slot 1 + i foot i's
    swing frame. A contact layout picks its rows from the grid (the swing feet's).

    Attributes:
        frame: (nS, 6) frame slot of each pair; comp: (nS, 6) its component 0..5 (the column index).
        lin_frame: (nS,) frame slot whose origin the linear error reads.
        kp, kd, w: (nS, 6) gains [1/s^2], [1/s] and weights of the pairs.
        ang_slot, ang_frame: (nA,) target slots with angular rows (base, sole feet) and their frame slots.
    """

    frame: np.ndarray
    comp: np.ndarray
    lin_frame: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    w: np.ndarray
    ang_slot: np.ndarray
    ang_frame: np.ndarray


class WBCLayout:
    """Index arrays, constant blocks and preallocated QP arrays of one contact layout, for B robots.

    Built once per stance mask (and batch size) by :class:`wbc.whole_body.WholeBodyController`; the
    QP arrays ``H (B, n, n), g (B, n), A (B, n_eq, n), b (B, n_eq), C (B, n_in, n), l, u (B, n_in)``
    are overwritten in place by :func:`assemble` (their constant entries are written here once).

    Args:
        batch: B. nv: velocity dimension. nc: number of contact points.
        stance_idx: (ns,) stance contact points.
        grid: the robot's :class:`TaskGrid`; rows: (k,) flat indices into its ``nS * 6`` pairs.
        jac_slots, drift_slots: frame slots whose Jacobians / drifts the layout reads (placements: those
            of the grid's ``lin_frame`` and ``ang_frame``).
        point_slots: (ns,) frame slot of each stance point (rows of ``Jc``).
        held_frame, held_comp: (n_held,) frame slot and component of each held-contact row.
        diag_a: (nv,) diagonal added to H_aa (posture weights on the joints + acceleration regularisation).
        posture_w: (nj,) posture row weights ``w_posture * joint_weight``; kp_posture, kd_posture: gains.
        w_force, w_force_reg: force-task and force-regularisation weights; contact_kd: Baumgarte gain [1/s].
        mu, f_min, f_max: friction pyramid [-, N, N]; tau_max: (nj,) torque limits [N m].
        pyramid: the pyramid's shape (:func:`mpc.friction_pyramid_faces`).
    """

    def __init__(
        self,
        *,
        batch: int,
        nv: int,
        nc: int,
        stance_idx: np.ndarray,
        grid: TaskGrid,
        rows: np.ndarray,
        jac_slots: tuple[int, ...],
        drift_slots: tuple[int, ...],
        point_slots: np.ndarray,
        held_frame: np.ndarray,
        held_comp: np.ndarray,
        diag_a: np.ndarray,
        posture_w: np.ndarray,
        kp_posture: float,
        kd_posture: float,
        w_force: float,
        w_force_reg: float,
        contact_kd: float,
        mu: float,
        f_min: float,
        f_max: float,
        tau_max: np.ndarray,
        pyramid: str = "box",
    ) -> None:
        self.batch, self.nv, self.nc = batch, nv, nc
        self.nj = nv - 6
        self.stance_idx = np.asarray(stance_idx, dtype=int)
        self.ns = int(self.stance_idx.size)
        self.nf = 3 * self.ns
        self.n = nv + self.nf
        self.grid = grid
        self.rows = np.asarray(rows, dtype=int)
        self.row_frame = grid.frame.reshape(-1)[self.rows]
        self.row_comp = grid.comp.reshape(-1)[self.rows]
        self.row_w = grid.w.reshape(-1)[self.rows]
        self.jac_slots, self.drift_slots = tuple(jac_slots), tuple(drift_slots)
        # Placements are read for the frames the task errors use (not for contact points / held feet).
        self.pose_slots = tuple(dict.fromkeys((*grid.lin_frame.tolist(), *grid.ang_frame.tolist())))
        self.point_slots = np.asarray(point_slots, dtype=int)
        self.held_frame, self.held_comp = np.asarray(held_frame, dtype=int), np.asarray(held_comp, dtype=int)
        self.n_held = int(self.held_frame.size)
        self.diag_a = np.asarray(diag_a, dtype=float)
        self.posture_kp = np.asarray(posture_w, dtype=float) * float(kp_posture)
        self.posture_kd = np.asarray(posture_w, dtype=float) * float(kd_posture)
        self.w_force = float(w_force) if self.nf else 0.0
        self.contact_kd = float(contact_kd)
        self.tau_max = np.asarray(tau_max, dtype=float)
        self.neg_tau_max = -self.tau_max
        n, nf, ns, nj = self.n, self.nf, self.ns, self.nj
        self.n_eq, self.n_in = 6 + self.n_held, 5 * ns + nj
        self.H = np.zeros((batch, n, n))
        self.g = np.zeros((batch, n))
        self.A = np.zeros((batch, self.n_eq, n))
        self.b = np.zeros((batch, self.n_eq))
        self.C = np.zeros((batch, self.n_in, n))
        self.l = np.zeros((batch, self.n_in))
        self.u = np.zeros((batch, self.n_in))
        if nf:
            # Force block of H: the force task and its regularisation, both identities.
            self.H[:, nv:, nv:] = (self.w_force + float(w_force_reg)) * np.eye(nf)
            face = np.vstack([friction_pyramid_faces(mu, pyramid), [0.0, 0.0, 1.0]])
            self.C[:, : 5 * ns, nv:] = np.kron(np.eye(ns), face)
            self.l[:, : 5 * ns] = np.tile([-np.inf, -np.inf, -np.inf, -np.inf, f_min], ns)
            self.u[:, : 5 * ns] = np.tile([0.0, 0.0, 0.0, 0.0, f_max], ns)
        # Views of the blocks written every step.
        self.H_aa = self.H[:, :nv, :nv]
        self.H_aa_diag = np.einsum("bii->bi", self.H_aa)  # (B, nv) writable view of the diagonal
        self.g_a, self.g_j, self.g_f = self.g[:, :nv], self.g[:, 6:nv], self.g[:, nv:]
        self.A_base_a, self.A_base_f = self.A[:, :6, :nv], self.A[:, :6, nv:]
        self.A_held = self.A[:, 6:, :nv]
        self.b_base, self.b_held = self.b[:, :6], self.b[:, 6:]
        self.C_tau_a, self.C_tau_f = self.C[:, 5 * ns :, :nv], self.C[:, 5 * ns :, nv:]
        self.C_tau = self.C[:, 5 * ns :]
        self.l_tau, self.u_tau = self.l[:, 5 * ns :], self.u[:, 5 * ns :]
        self.Jc = np.zeros((batch, nf, nv))  # (B, 3 ns, nv) stance-point Jacobians (linear rows)
        n_slots = grid.frame.shape[0]
        self._e = np.zeros((batch, n_slots, 6))  # task errors per (slot, component)

    def problem_arrays(self, i: int = 0) -> tuple[np.ndarray, ...]:
        """(H, g, A, b, C, l, u) of robot ``i`` (views: overwritten by the next :func:`assemble`)."""
        return self.H[i], self.g[i], self.A[i], self.b[i], self.C[i], self.l[i], self.u[i]


def log3_batch(R: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors ``log3`` of rotation matrices R (..., 3, 3) [rad].

    ``theta / (2 sin theta) vee(R - R^T)``, with the Taylor series near theta = 0; within 1e-4 rad of
    pi (where that form loses its digits; a fallen robot) Pinocchio's ``log3`` per matrix.
    """
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos = np.clip(0.5 * (tr - 1.0), -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    t2 = theta * theta
    small = theta < 1e-4
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(small, 0.5 + t2 / 12.0 + 7.0 * t2 * t2 / 720.0, 0.5 * theta / np.sin(theta))
    out = k[..., None] * vee
    near_pi = theta > np.pi - 1e-4
    if near_pi.any():
        flat_R, flat_out = R.reshape(-1, 3, 3), out.reshape(-1, 3)
        for j in np.flatnonzero(near_pi.reshape(-1)):
            flat_out[j] = pin.log3(np.ascontiguousarray(flat_R[j]))
        out = flat_out.reshape(out.shape)
    return out


def gather_frame_terms(
    model: pin.Model,
    data: pin.Data,
    frame_ids: tuple[int, ...],
    com_slot: int | None,
    layout: WBCLayout,
    terms: FrameTerms,
    i: int = 0,
) -> None:
    """Copy robot ``i``'s Pinocchio terms (after ``computeAllTerms`` + ``updateFramePlacements`` at
    ``terms.q[i], terms.v[i]``, M and h already in ``terms``) for the slots ``layout`` reads.

    Args:
        frame_ids: Pinocchio frame id of each frame slot (the CoM slot's entry is ignored).
        com_slot: index of the CoM pseudo-slot, or None.
    """
    J, drift, T = terms.J[i], terms.drift[i], terms.T[i]
    oMf = data.oMf
    for s in layout.jac_slots:
        if s == com_slot:
            J[s, :3] = data.Jcom
            T[s, :3, 3] = data.com[0]
            continue
        J[s] = pin.getFrameJacobian(model, data, frame_ids[s], _LWA)
    for s in layout.pose_slots:
        if s != com_slot:
            T[s] = oMf[frame_ids[s]].homogeneous
    for s in layout.drift_slots:
        if s == com_slot:
            # computeAllTerms left the a = 0 drift in data.a: the ACCELERATION level reuses it.
            pin.centerOfMass(model, data, pin.ACCELERATION, False)
            drift[s, :3] = data.acom[0]
            continue
        drift[s] = pin.getFrameClassicalAcceleration(model, data, frame_ids[s], _LWA).vector


def assemble(layout: WBCLayout, terms: FrameTerms, targets: TaskTargets, *, as_single: bool = False) -> None:
    """Write the QP arrays of ``layout`` (B robots, one contact layout) from ``terms`` and ``targets``.

    Every array has the batch axis first; B is ``layout.batch``. Only the state-dependent entries are
    written (the constant ones were set when the layout was built).

    ``as_single``: every robot's rows bit for bit as a batch of one computes them (what the batched
    controller needs to return exactly what a controller of its own returns): Pinocchio's ``log3`` per
    matrix whatever B (otherwise :func:`log3_batch` above 4 matrices), and the matrix products one robot
    at a time (numpy's stacked matmul takes another path for B > 1, with other rounding: ~1e-14 in g).
    """
    L, G = layout, layout.grid
    nv, B = L.nv, L.batch
    M, h, J, v = terms.M, terms.h, terms.J, terms.v
    # Motion tasks on the whole (slot, component) grid, then the layout's rows picked from it.
    e = L._e  # (B, nS, 6)
    np.subtract(targets.p_ref, terms.p[:, G.lin_frame], out=e[:, :, :3])
    R_err = np.matmul(targets.R_ref[:, G.ang_slot], np.swapaxes(terms.R[:, G.ang_frame], -1, -2))  # (B, nA, 3, 3)
    if as_single or R_err.shape[0] * R_err.shape[1] <= 4:  # a few matrices: Pinocchio's log3 per matrix is cheaper
        for i in range(R_err.shape[0]):
            for j, slot in enumerate(G.ang_slot):
                e[i, slot, 3:] = pin.log3(R_err[i, j])
    else:
        e[:, G.ang_slot, 3:] = log3_batch(R_err)
    one = [slice(i, i + 1) for i in range(B)] if as_single and B > 1 else None  # per-robot products
    if one is None:
        V = np.matmul(J, v[:, None, :, None])  # (B, nF, 6, 1) frame velocities (LOCAL_WORLD_ALIGNED)
    else:
        V = np.concatenate([np.matmul(J[s], v[s, None, :, None]) for s in one])
    # b = a_ref + kp e + kd (v_ref - J v) - Jdot v on the grid.
    b_grid = (
        targets.a_ref + G.kp * e + G.kd * (targets.v_ref - V[:, G.frame, G.comp, 0]) - terms.drift[:, G.frame, G.comp]
    )
    b_t = b_grid.reshape(B, -1)[:, L.rows]  # (B, k)
    # g_a = -(J_t^T W b_t + posture), posture: w (kp (q_ref - q_j) - kd qd_j) on the joints.
    if one is None:
        Jt = J[:, L.row_frame, L.row_comp]  # (B, k, nv) stacked task Jacobian
        WJt = np.swapaxes(Jt * L.row_w[:, None], -1, -2)  # (B, nv, k)
        np.matmul(WJt, Jt, out=L.H_aa)
        np.matmul(WJt, b_t[:, :, None], out=L.g_a[:, :, None])
    else:
        # Gathered per robot, contiguous: the memory order of a fancy-indexed result (and so the product's
        # path) depends on B.
        for s in one:
            Jt = J[s][:, L.row_frame, L.row_comp]
            WJt = np.swapaxes(Jt * L.row_w[:, None], -1, -2)
            np.matmul(WJt, Jt, out=L.H_aa[s])
            np.matmul(WJt, np.ascontiguousarray(b_t[s])[:, :, None], out=L.g_a[s][:, :, None])
    L.H_aa_diag += L.diag_a
    L.g_j += L.posture_kp * (targets.q_joints - terms.q[:, 7:]) - L.posture_kd * v[:, 6:]
    np.negative(L.g_a, out=L.g_a)
    if L.nf:
        np.multiply(targets.f_ref[:, L.stance_idx].reshape(B, L.nf), -L.w_force, out=L.g_f)
        Jc = J[:, L.point_slots, :3].reshape(B, L.nf, nv)  # (B, 3 ns, nv)
        L.Jc = Jc
        JcT = np.swapaxes(Jc, -1, -2)
        np.negative(JcT[:, :6], out=L.A_base_f)
        np.negative(JcT[:, 6:], out=L.C_tau_f)
    L.A_base_a[:] = M[:, :6]
    np.negative(h[:, :6], out=L.b_base)
    if L.n_held:
        L.A_held[:] = J[:, L.held_frame, L.held_comp]
        np.negative(terms.drift[:, L.held_frame, L.held_comp], out=L.b_held)
        if L.contact_kd > 0.0:
            L.b_held -= L.contact_kd * V[:, L.held_frame, L.held_comp, 0]
    L.C_tau_a[:] = M[:, 6:]
    h_j = h[:, 6:]
    np.subtract(L.neg_tau_max, h_j, out=L.l_tau)
    np.subtract(L.tau_max, h_j, out=L.u_tau)
