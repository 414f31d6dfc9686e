"""The residual-RL ``VecEnv`` with its env workers as Ray actors (``hwbc train --backend ray``).

:class:`RayResidualVecEnv` is :class:`rl_residual.vec_env.ResidualVecEnv` with one change: each block of
environments lives in a Ray actor (one CPU, anywhere in the cluster) instead of a local worker process.
The actor runs the very same per-worker code (``vec_env._EnvBatch``: its cores, classical controllers and
auto-reset), built from the same block spec (robot, mode, config, classical factory, the block's seed
sequences), so observations and rewards equal the local workers' for the same seed; the PPO learner stays
in the calling process. Local workers share the step's arrays with the main process (``vec_env._SharedArrays``);
an actor may be on another machine, so it keeps the arrays of its own rows and every call carries them:
``step`` sends each actor its rows of the actions and gets back its rows of the results (observations,
rewards, terms, ends, episode steps), which are written into the main process's arrays. The actors step
in parallel, like the local workers.

A dead actor (its process or node gone) is reported as a RuntimeError naming the actor and its
environments at the next call; Ray never restarts it (a restarted actor would silently start new
episodes from new seeds).
"""

from __future__ import annotations

import inspect
import multiprocessing as mp
from dataclasses import replace
from typing import Any

import numpy as np

from rl_residual.vec_env import ResidualVecEnv, _BatchSpec, _EnvBatch, _SharedArrays

__all__ = ["RayResidualVecEnv"]


#: Commands after which the actor's rows of the result arrays travel back with the result.
_WRITES_ROWS = ("step", "reset")


class _BatchWorker:
    """The body of one Ray actor: a block of environments (``_EnvBatch``) on arrays of its own rows."""

    def __init__(self, spec: _BatchSpec, dims: tuple[int, int, int, int]) -> None:
        n = len(spec.seeds)
        self.shared = _SharedArrays(None, n, *dims)  # (nj, policy, critic, terms) columns, this block's rows
        self.io = self.shared.arrays()
        self.results = [k for k in self.shared.layout if k != "actions"]
        self.batch = _EnvBatch(replace(spec, rows=(0, n)), self.shared)

    def ready(self) -> None:
        """A no-op whose result says that the block was built."""

    def handle(self, cmd: str, payload: object) -> tuple[object, dict[str, np.ndarray] | None]:
        """``(result, rows)``: the block's result and, after a step or reset, its rows of the result arrays.
        A step's payload is the block's actions (n, nj)."""
        if cmd == "step":
            self.io["actions"][:] = payload
            payload = None
        out = self.batch.handle(cmd, payload)
        rows = {k: self.io[k].copy() for k in self.results} if cmd in _WRITES_ROWS else None
        return out, rows


class _ActorConnection:
    """A Ray actor behind the pipe protocol of ``vec_env._worker_main``: ``send((cmd, payload))`` submits
    the call, ``recv()`` returns ``("ok", result)`` or ``("error", text)``."""

    def __init__(self, ray: Any, actor: Any, label: str, io: dict[str, np.ndarray], rows: tuple[int, int]) -> None:
        self._ray = ray
        self.actor = actor
        self.label = label
        self._io = io  # the main process's arrays: this block's rows are [rows[0], rows[1])
        self._rows = slice(*rows)
        self._ref = actor.ready.remote()  # the first recv() waits for the block to be built
        self._reply: tuple | None = None  # the pending call's reply, when fetched together with the others'
        self.alive = True

    def send(self, message: tuple[str, object]) -> None:
        cmd, payload = message
        if cmd == "close":
            self.kill()
            return
        if cmd == "step":
            payload = self._io["actions"][self._rows].copy()
        self._ref = self.actor.handle.remote(cmd, payload)

    def recv(self) -> tuple[str, object]:
        ref, self._ref = self._ref, None
        if ref is None:
            return ("error", f"nothing was sent to the Ray env worker {self.label}")
        exceptions = self._ray.exceptions
        try:
            reply, self._reply = (self._ray.get(ref), None) if self._reply is None else (self._reply[0], None)
            if reply is None:  # ready()
                return ("ok", None)
            out, rows = reply
            for name, block in (rows or {}).items():
                self._io[name][self._rows] = block
            return ("ok", out)
        except exceptions.RayActorError as e:  # the actor's process or node is gone (or its __init__ raised)
            self.alive = False
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            return ("error", f"the Ray env worker {self.label} died ({type(e).__name__}: {first})")
        except exceptions.RayTaskError as e:  # the block raised: the worker's traceback
            return ("error", f"Ray env worker {self.label}:\n{e}")

    def kill(self) -> None:
        if self.alive:
            self.alive = False
            try:
                self._ray.kill(self.actor, no_restart=True)
            except Exception:  # already gone, or Ray already shut down: nothing left to stop
                pass

    def close(self) -> None:
        """The pipe's close(): nothing to release (``send(("close", None))`` ends the actor)."""

    # The process-like side (ResidualVecEnv.close joins, then terminates what is still alive).
    def join(self, timeout: float | None = None) -> None:
        """Nothing to wait for: ``ray.kill`` ends the actor."""

    def is_alive(self) -> bool:
        return self.alive

    def terminate(self) -> None:
        self.kill()


class RayResidualVecEnv(ResidualVecEnv):
    """:class:`ResidualVecEnv` whose ``num_workers`` env workers are Ray actors in the running Ray instance.

    Takes :class:`ResidualVecEnv`'s arguments (``start_method`` is ignored); ``num_workers`` must be >= 1.
    Start or join Ray first (``robots.cluster.ray_session``).

    Raises:
        ValueError: Ray is not installed or not running, or ``num_workers`` < 1.
        RuntimeError: an actor could not build its environments, or died (at the call that finds it).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        from robots.cluster import require_ray

        ray = require_ray()
        if not ray.is_initialized():
            raise ValueError("RayResidualVecEnv needs a running Ray instance (robots.cluster.ray_session)")
        bound = inspect.signature(ResidualVecEnv.__init__).bind(self, *args, **kwargs)
        if bound.arguments.get("num_workers", 0) < 1:
            raise ValueError("RayResidualVecEnv needs num_workers >= 1 (0 steps the environments in-process)")
        self._ray = ray
        super().__init__(*args, **kwargs)

    def _make_shared(self, ctx: mp.context.BaseContext | None) -> _SharedArrays:
        return super()._make_shared(None)  # the actors share no memory with this process: plain buffers

    def _start_workers(self, specs: list[_BatchSpec], ctx: mp.context.BaseContext) -> None:
        ray = self._ray
        # max_restarts=0: a restarted actor would start new episodes from new seeds; a death is an error.
        actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_BatchWorker)
        dims = (self.num_actions, self.obs_dims["policy"], self.obs_dims["critic"], len(self.reward_terms))
        for i, spec in enumerate(specs):
            a, b = spec.rows
            conn = _ActorConnection(ray, actor_cls.remote(spec, dims), f"{i} (envs {a}..{b - 1})", self._io, spec.rows)
            self._conns.append(conn)
            self._procs.append(conn)
        try:
            for conn in self._conns:
                self._receive(conn)
        except BaseException:
            self.close()
            raise

    def _call(self, cmd: str, payloads: list | None = None) -> list:
        """:meth:`ResidualVecEnv._call`, with every actor's reply fetched by one ``ray.get`` (one round of
        Ray's object fetching per step instead of one per actor); if any call failed, nothing is kept and
        each connection fetches, and reports, its own."""
        if self._closed:
            raise RuntimeError("the environment is closed")
        payloads = payloads or [None] * len(self.envs_per_worker)
        for conn, p in zip(self._conns, payloads):
            conn.send((cmd, p))
        pending = [conn for conn in self._conns if conn._ref is not None]
        try:
            replies = self._ray.get([conn._ref for conn in pending])
        except Exception:  # an actor died or raised: recv() below names it
            replies = None
        for conn, reply in zip(pending, replies or ()):
            conn._reply = (reply,)
        return [self._receive(conn) for conn in self._conns]

    def kill_worker(self, index: int) -> None:
        """Kill env worker ``index``'s actor (as a crash would): the next call reports it (fault tests)."""
        self._ray.kill(self._conns[index].actor, no_restart=True)
