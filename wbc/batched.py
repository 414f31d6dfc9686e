"""N classical controllers stepped together: the WBC QPs of robots with one contact layout assembled as one
batch, and every robot's QP solved in one call.

What stays per robot (each robot keeps its own :class:`wbc.classical.ClassicalController`, with its
episode state, its Pinocchio data, its MPC and its fallbacks): the stages before the WBC (state and
kinematics, command, contacts, reference, footholds, swing, the MPC at its rate: scalar Python and one
Pinocchio pass), the copy of its frame terms, and the output stage. What is batched: the WBC's QP
assembly (:func:`wbc.assembly.assemble` over the robots that share a stance mask this step: a few
groups per step) and the QP solves (``qp="sequential"``: each robot's warm-started ProxQP stream in
turn; ``qp="pool"``: proxsuite ``BatchQP`` + ``solve_in_parallel`` through :class:`qp.BatchProxQP`).

Every robot's command is bit for bit what its own ``ClassicalController.compute`` returns from the same
states (``tests/test_batched_controller.py`` checks 1e-8 over randomised closed loops and finds 0): the
batched assembly computes each robot's rows with the same operations as a batch of one (Pinocchio's
``log3`` per matrix), and each robot's QPs go through its own solver stream with its own warm starts.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Literal

import numpy as np

from qp import QPProblem
from robots import JointCommand, Robot
from robots.sim import RobotState
from wbc.assembly import FrameTerms, TaskTargets, WBCLayout, assemble, gather_frame_terms
from wbc.classical import ClassicalConfig, ClassicalController
from wbc.constraints import ContactSet
from wbc.friction import JointFrictionObserver
from wbc.qp import ProxQPSolver
from wbc.whole_body import WBCSolution, WholeBodyController

__all__ = ["BatchedClassicalController"]


class _Group:
    """The preallocated arrays of B robots sharing one stance mask: layout, frame terms, targets."""

    def __init__(self, layout: WBCLayout, terms: FrameTerms, targets: TaskTargets) -> None:
        self.layout, self.terms, self.targets = layout, terms, targets


class BatchedClassicalController:
    """``n`` :class:`ClassicalController` of one robot model whose control steps run together.

    Args:
        robot: the robot (every controller shares its model). n: number of robots.
        gait, config: as :class:`ClassicalController` (the same for every robot).
        controllers: alternatively, ``n`` existing controllers of ``robot`` with equal configs (the RL env
            wraps the ones its factory built); none may have solved a WBC QP yet when ``qp="pool"``.
        qp: ``"sequential"`` (default; each robot's ProxQP stream in turn, measured faster than the pool
            on one thread: README "Control-step cost") or ``"pool"`` (:class:`qp.BatchProxQP`).
        num_threads: threads of the pool's ``solve_in_parallel``.

    Attributes:
        controllers: the per-robot controllers (``reset``, ``info``, ``gait_features`` are theirs).
        timing: seconds spent, summed over calls: ``"robots"`` (the per-robot stages before the WBC),
            ``"wbc_assembly"`` (targets, frame-term copies, grouped assembly, checks), ``"wbc_solve"``
            (QP solves, the solutions' unpacking with any fallbacks, the output stage).
        clock: the clock of ``timing`` (``time.perf_counter``; ``time.thread_time`` for CPU time).
    """

    name = "classical_batched"

    def __init__(
        self,
        robot: Robot,
        n: int | None = None,
        gait: str | None = None,
        config: ClassicalConfig | None = None,
        *,
        controllers: Sequence[ClassicalController] | None = None,
        qp: Literal["sequential", "pool"] = "sequential",
        num_threads: int = 1,
    ) -> None:
        if controllers is None:
            if n is None or n < 1:
                raise ValueError(f"n must be >= 1, got {n}")
            controllers = [ClassicalController(robot, gait, config) for _ in range(n)]
        controllers = list(controllers)
        if not controllers:
            raise ValueError("need at least one controller")
        if n is not None and n != len(controllers):
            raise ValueError(f"n={n} but {len(controllers)} controllers given")
        for c in controllers:
            if not isinstance(c, ClassicalController):
                raise TypeError(f"expected ClassicalController, got {type(c).__name__}")
            if c.robot.model is not robot.model or c.config != controllers[0].config:
                raise ValueError("every controller must drive the same robot model with the same config")
        if qp not in ("sequential", "pool"):
            raise ValueError(f"qp must be 'sequential' or 'pool', got {qp!r}")
        if controllers[0].config.wbc.joint_limit_horizon_s is not None:
            # The batched assembly builds no joint-limit box: refused rather than silently dropped.
            raise ValueError("wbc.joint_limit_horizon_s is not supported by the batched WBC")
        self.robot = robot
        self.controllers = controllers
        self.n = len(controllers)
        self.control_dt = controllers[0].control_dt
        self.num_threads = int(num_threads)
        self._batch = None
        wcfg = controllers[0].wbc.config
        if qp == "pool" and all(isinstance(c.wbc.solver, ProxQPSolver) for c in controllers):
            from qp import BatchProxQP

            self._batch = BatchProxQP(self.n, max_iter=wcfg.max_iter, max_iter_in=wcfg.max_iter_in)
            for c, stream in zip(controllers, self._batch.solvers, strict=True):
                c.wbc.solver = stream
        w0 = controllers[0].wbc
        self._dims = (w0.nq, w0.nv, len(w0._slot_frame_ids), 1 + len(w0._swing_slots), w0.nj, w0.nc)
        self._groups: dict[tuple[bytes, int], _Group] = {}
        # The robots' friction observers as the rows of one (one update for every robot per step): each
        # controller keeps a one-row view (its reset, info and lone compute act on its row).
        self._observer: JointFrictionObserver | None = None
        obs0 = controllers[0]._observer
        if obs0 is not None:
            self._observer = JointFrictionObserver(robot, obs0.config, *obs0._theta0, n=self.n)
            for i, c in enumerate(controllers):
                self._observer.load_row(i, c._observer)
                c._observer = self._observer.row(i)
        self.timing = {"robots": 0.0, "wbc_assembly": 0.0, "wbc_solve": 0.0}
        self.clock = time.perf_counter

    def reset(self, i: int, state: RobotState) -> None:
        """Start robot ``i``'s episode at ``state`` (:meth:`ClassicalController.reset`)."""
        self.controllers[i].reset(state)

    def _group(self, key: tuple[bytes, tuple], B: int, wbc: WholeBodyController, contacts: ContactSet) -> _Group:
        g = self._groups.get((key, B))
        if g is None:
            nq, nv, n_frames, n_slots, nj, nc = self._dims
            layout = wbc.make_layout(contacts, batch=B)  # a member's WBC: the group's weights
            g = self._groups[(key, B)] = _Group(
                layout, FrameTerms(B, nq, nv, n_frames), TaskTargets.zeros(B, n_slots, nj, nc)
            )
        return g

    def compute(
        self, states: Sequence[RobotState], t: float | Sequence[float] | np.ndarray, robots: Sequence[int] | None = None
    ) -> list[JointCommand | Exception]:
        """One control step of the robots ``robots`` (default: all ``n``, in order) at ``states``.

        Args:
            states: one state per robot stepped. t: time [s], one for all or one per robot.
            robots: the robots stepped (distinct indices; the others keep their state).

        Returns:
            one :class:`JointCommand` per robot stepped, or the exception its controller raised (the
            other robots' commands are unaffected; a single controller would have raised it).
        """
        idx = range(self.n) if robots is None else robots
        if len(states) != len(idx):
            raise ValueError(f"expected {len(idx)} states, got {len(states)}")
        ts = np.broadcast_to(np.asarray(t, dtype=float), (len(idx),))
        clock = self.clock
        t_start = clock()
        out: list[JointCommand | Exception | None] = [None] * len(idx)
        # (slot in out, controller, t, begun, reference, contacts, t0) of the robots that reach the WBC.
        pending: list[tuple] = []
        for k, i in enumerate(idx):
            c = self.controllers[i]
            tk = float(ts[k])
            try:
                begun = c._compute_begin(states[k], tk)
                if isinstance(begun, JointCommand):
                    out[k] = begun
                    continue
                measured, q, v, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw = begun
                ref = c._wbc_reference(cmd, v_cmd_world, contact, p_sw, v_sw, a_sw)
            except Exception as exc:  # one robot's failure is its own (a lone controller would raise)
                out[k] = exc
                continue
            t0 = clock()
            bad = c.wbc._check_inputs(q, v, ref)
            if bad:
                sol = c.wbc._fallback(q, v, f"invalid input: {bad}", t0)
                out[k] = self._output(c, sol, contact, measured, tk)
                continue
            pending.append((k, c, tk, begun, ref, c.wbc.contact_set(ref.stance), t0))
        t_wbc = clock()
        # Robots grouped by stance mask, each group assembled in one batch.
        # The key holds the WBC's gains and weights too: a robot's WBC may change them with the command
        # (ClassicalConfig.fast_walk, ClassicalConfig.speed_schedule), and a layout carries them.
        groups: dict[tuple[bytes, tuple], list[int]] = {}
        for j, p in enumerate(pending):
            groups.setdefault((p[4].stance.tobytes(), p[1].wbc.layout_key), []).append(j)
        problems: list[QPProblem | WBCSolution | None] = [None] * len(pending)
        for key, members in groups.items():
            g = self._group(key, len(members), pending[members[0]][1].wbc, pending[members[0]][5])
            L, terms, targets = g.layout, g.terms, g.targets
            try:
                for b, j in enumerate(members):
                    _, c, _, begun, ref, contacts, _ = pending[j]
                    w = c.wbc
                    w.write_targets(ref, contacts, targets, b)
                    own = w.terms
                    terms.M[b], terms.h[b], terms.q[b], terms.v[b] = own.M[0], own.h[0], own.q[0], own.v[0]
                    gather_frame_terms(w.robot.model, w.state.data, w._slot_frame_ids, w._com_slot, L, terms, b)
                assemble(L, terms, targets, as_single=True)
            except (ValueError, IndexError, TypeError, RuntimeError) as exc:  # as WholeBodyController.prepare
                for j in members:
                    _, c, _, begun, _, _, t0 = pending[j]
                    problems[j] = c.wbc._fallback(begun[1], begun[2], f"QP build failed: {exc}", t0)
                continue
            for b, j in enumerate(members):
                _, c, _, begun, _, contacts, t0 = pending[j]
                contacts.Jc = L.Jc[b]
                checked = c.wbc.checked(begun[1], begun[2], QPProblem(*L.problem_arrays(b)), contacts, t0)
                problems[j] = checked if isinstance(checked, WBCSolution) else checked[0]
        t_solve = clock()
        to_solve = [j for j, p in enumerate(problems) if isinstance(p, QPProblem)]
        results: dict[int, object] = {}
        if self._batch is not None and to_solve:
            streams = [idx[pending[j][0]] for j in to_solve]
            solved = self._batch.solve([problems[j] for j in to_solve], checked=True, streams=streams,
                                       num_threads=self.num_threads)  # fmt: skip
            results = dict(zip(to_solve, solved, strict=True))
        else:
            for j in to_solve:
                solver = pending[j][1].wbc.solver
                p = problems[j]
                results[j] = solver.solve(p, checked=True) if isinstance(solver, ProxQPSolver) else solver.solve(p)
        sampled: list[tuple] = []  # (slot in out, controller, t, solution, gains, observer sample)
        for j, (k, c, tk, begun, _, contacts, t0) in enumerate(pending):
            measured, q, v, contact = begun[0], begun[1], begun[2], begun[5]
            p = problems[j]
            sol = p if isinstance(p, WBCSolution) else c.wbc.finish(q, v, p, contacts, results[j], t0)
            if self._observer is None:
                out[k] = self._output(c, sol, contact, measured, tk)
                continue
            sampled.append((k, c, tk, sol, contact, measured))
        if sampled:
            self._observed_outputs(sampled, idx, out)
        t_end = clock()
        self.timing["wbc_assembly"] += t_solve - t_wbc
        self.timing["wbc_solve"] += t_end - t_solve
        self.timing["robots"] += t_wbc - t_start
        return out  # type: ignore[return-value]

    def _observed_outputs(self, sampled: list[tuple], idx, out: list) -> None:
        """The output stage of the robots ``sampled`` ((slot in out, controller, t, WBC solution, contact,
        measured state) each) with one friction-observer update and one store for all of them: row by
        row what each controller's ``_stage_output`` does."""
        obs = self._observer
        kept = []  # (slot, controller, t, solution, gains, (q, v, free))
        for k, c, tk, sol, contact, measured in sampled:
            try:
                c._wbc_record(sol)
                kept.append((k, c, tk, sol, c._gains(contact), c._observer_sample(measured, contact)))
            except Exception as exc:  # one robot's failure is its own
                out[k] = exc
        if not kept:
            return
        rows = np.array([idx[s[0]] for s in kept])
        t = np.array([s[2] for s in kept])
        q = np.array([s[5][0] for s in kept])  # (B, nq)
        v = np.array([s[5][1] for s in kept])  # (B, nv)
        free = np.array([s[5][2] for s in kept])  # (B, nj)
        obs.update_rows(rows, q, v, t, free)
        done, cmds = [], []
        for b, (k, c, _, sol, (kp, kd), _) in enumerate(kept):
            try:
                cmd = c._last_cmd = out[k] = c._observed_command(sol, kp, kd)
            except Exception as exc:
                out[k] = exc
                obs.skip_rows(rows[b : b + 1])
                continue
            done.append(b)
            cmds.append(cmd)
        if done:
            d = np.array(done)
            obs.command_rows(rows[d], q[d], v[d], t[d], cmds, free[d])

    @staticmethod
    def _output(c: ClassicalController, sol: WBCSolution, contact, measured: RobotState, t: float):
        try:
            c._wbc_record(sol)
            return c._stage_output(sol, contact, measured, t)
        except Exception as exc:
            return exc
