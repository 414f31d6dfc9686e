"""rsl_rl ``VecEnv`` (rsl-rl-lib 6.1, tested): N residual-RL environments stepped in worker processes.

Each worker owns a contiguous block of environments (:class:`rl_residual.core.ResidualEnvCore`,
each with its own MjModel copy and classical controller) and steps them in lockstep: each
environment's step is a generator (:meth:`ResidualEnvCore.step_iter`) that yields the states whose
classical command it needs, and the block's ``ClassicalController`` bases compute the commands of one
instant together (:class:`wbc.batched.BatchedClassicalController`: the same commands as each
environment's own controller, ``tests/test_batched_controller.py``; ``batch_classical=False``: one
environment after the other). Their state estimators (``EnvCfg.state = "estimated"``) are one
:class:`estimation.batched.BatchedStateEstimator`, updated for all environments after each physics step
(each environment's own filter to rounding, ~1e-14, ``tests/test_estimation_batched.py``;
``batch_estimator=False``: one filter per environment, bit for bit the harness's). The actions
and the per-environment results (observations, rewards, terms, ends, episode steps) live in
shared-memory arrays of all ``num_envs`` rows (:class:`_SharedArrays`), each worker reading and
writing its own rows; a step is one short message to every worker and one back (the episodes that
ended and counters), so the workers run in parallel and nothing per-environment is pickled.
``num_workers=0`` steps every environment in-process (tests, debugging) on the same arrays.

Environment ``i`` draws from ``SeedSequence(seed).spawn(num_envs)[i]``: a rollout depends on the
seed only, not on how the environments are split across workers.

Contract (rsl_rl 6.1, ``rsl_rl/env/vec_env.py``): ``get_observations() -> TensorDict`` with groups
``policy`` and ``critic`` (batch ``[num_envs]``); ``step(actions) -> (obs, rewards, dones, extras)``
with ``extras["time_outs"]`` (bool, time-limit ends, bootstrapped by PPO) and ``extras["log"]``
(``"/reward/<term>"`` per-step means and, when episodes end, ``"/episode/..."`` statistics).
Environments that end are reset inside ``step`` and the returned observation is the new episode's.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import time
import traceback
from dataclasses import dataclass
from functools import cached_property
from multiprocessing.connection import Connection

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from estimation import EstimatedStateSource
from rl_residual.config import EnvCfg, validate_mode
from rl_residual.core import (
    ESTIMATOR_DUE,
    ClassicalFactory,
    ResidualEnvCore,
    default_classical_factory,
    factory_name,
)
from rl_residual.symmetry import ObservationMirror
from robots import Robot, load_robot

__all__ = ["ResidualVecEnv", "split_envs"]


def split_envs(num_envs: int, num_workers: int) -> tuple[int, ...]:
    """Environments per worker, as even as possible (``num_workers=0``: one in-process block)."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if num_workers < 0:
        raise ValueError(f"num_workers must be >= 0, got {num_workers}")
    n = max(1, min(num_workers, num_envs))
    base, extra = divmod(num_envs, n)
    return tuple(base + (1 if i < extra else 0) for i in range(n))


@dataclass(frozen=True)
class _BatchSpec:
    robot: str
    dt: float
    mode: str
    cfg: EnvCfg
    factory: ClassicalFactory | None
    seeds: tuple[np.random.SeedSequence, ...]
    rows: tuple[int, int]  # [start, stop) of this block in the shared arrays
    batch_classical: bool = True
    batch_estimator: bool = True


class _SharedArrays:
    """The per-environment arrays of a step, ``num_envs`` rows each, in shared memory (raw buffers made
    before the workers start; with ``fork`` they are inherited, with ``spawn`` passed at start).

    Fields: ``actions`` (num_envs, nj) float64 (main -> workers); ``policy`` (num_envs, P) and
    ``critic`` (num_envs, C) float32, ``final_policy`` / ``final_critic`` (the same, before an auto-reset:
    an ended episode's last observation, which off-policy learning bootstraps from), ``reward`` float32,
    ``terminated``/``truncated`` bool, ``terms``
    (num_envs, n_terms) float64, ``episode_step`` int64 (workers -> main).
    """

    def __init__(self, ctx: mp.context.BaseContext | None, num_envs: int, nj: int, p: int, c: int, n_terms: int):
        self.layout = {
            "actions": (np.float64, (num_envs, nj)),
            "policy": (np.float32, (num_envs, p)),
            "critic": (np.float32, (num_envs, c)),
            "final_policy": (np.float32, (num_envs, p)),
            "final_critic": (np.float32, (num_envs, c)),
            "reward": (np.float32, (num_envs,)),
            "terminated": (np.bool_, (num_envs,)),
            "truncated": (np.bool_, (num_envs,)),
            "terms": (np.float64, (num_envs, n_terms)),
            "episode_step": (np.int64, (num_envs,)),
        }
        self.raw = {}
        for name, (dtype, shape) in self.layout.items():
            nbytes = max(1, int(np.prod(shape)) * np.dtype(dtype).itemsize)
            # In-process (ctx None): a plain buffer; otherwise lock-free shared memory (each row has one writer).
            self.raw[name] = bytearray(nbytes) if ctx is None else ctx.RawArray(ctypes.c_char, nbytes)
        self._arrays: dict[str, np.ndarray] | None = None

    def __getstate__(self) -> dict:
        return {"layout": self.layout, "raw": self.raw, "_arrays": None}

    def arrays(self) -> dict[str, np.ndarray]:
        """name -> numpy view of the shared buffer (all rows)."""
        if self._arrays is None:
            self._arrays = {
                name: np.frombuffer(self.raw[name], dtype=dtype, count=int(np.prod(shape))).reshape(shape)
                for name, (dtype, shape) in self.layout.items()
            }
        return self._arrays


class _EnvBatch:
    """A block of environments with auto-reset; the same code runs in-process and in a worker.

    It reads its actions from, and writes its results into, its rows of the :class:`_SharedArrays`.
    """

    def __init__(self, spec: _BatchSpec, shared: _SharedArrays) -> None:
        robot = load_robot(spec.robot, dt=spec.dt)
        self.cores = [
            ResidualEnvCore(robot, spec.mode, spec.cfg, spec.factory, np.random.default_rng(s)) for s in spec.seeds
        ]
        self.term_names = spec.cfg.rewards.names
        a, b = spec.rows
        self.io = {name: array[a:b] for name, array in shared.arrays().items()}
        #: The block's classical controllers stepped together (when they are ClassicalControllers).
        self.batched = None
        controllers = [core.controller for core in self.cores]
        if spec.batch_classical and len(controllers) > 1:
            from wbc import ClassicalController
            from wbc.batched import BatchedClassicalController

            if all(type(c) is ClassicalController for c in controllers):
                self.batched = BatchedClassicalController(robot, controllers=controllers)
        #: The block's state estimators as one batch (when the environments read an estimated state).
        self.estimator = None
        sources = [core.state_source for core in self.cores]
        if spec.batch_estimator and len(sources) > 1 and all(isinstance(s, EstimatedStateSource) for s in sources):
            from estimation.batched import BatchedStateEstimator
            from robots.sensors import sample_period

            period = sample_period(sources[0].sensor_model, robot.dt)
            self.estimator = BatchedStateEstimator(robot, len(sources), period, sources[0].config, exact=False)
            for i, source in enumerate(sources):
                source.share(self.estimator, i)

    def reset(self) -> None:
        io = self.io
        for i, core in enumerate(self.cores):
            io["policy"][i], io["critic"][i] = core.reset()
        io["episode_step"][:] = 0

    def step(self) -> dict:
        """Step every environment with its row of ``actions``; returns the episodes that ended
        (``{return, length_s, fell}`` each), ``controller_errors`` (totals) and ``qp_failures`` (of the
        ended episodes)."""
        io = self.io
        actions, policy, critic, terms = io["actions"], io["policy"], io["critic"], io["terms"]
        final_policy, final_critic = io["final_policy"], io["final_critic"]
        reward, terminated, truncated, episode_step = (
            io["reward"],
            io["terminated"],
            io["truncated"],
            io["episode_step"],
        )
        names = self.term_names
        episodes: list[dict] = []
        controller_errors = qp_failures = 0
        if self.batched is None and self.estimator is None:
            results = [core.step(actions[i]) for i, core in enumerate(self.cores)]
        else:
            results = self._step_batched(actions)
        for i, core in enumerate(self.cores):
            res = results[i]
            reward[i] = res.reward
            terminated[i] = res.terminated
            truncated[i] = res.truncated
            t = res.terms
            terms[i] = [t[k] for k in names]
            if res.terminated or res.truncated:
                # The ended episode's last observation, before the reset overwrites it (SAC's next state).
                final_policy[i], final_critic[i] = res.obs_policy, res.obs_critic
                episodes.append(res.info["episode"])
                qp_failures += res.info.get("qp_failures", 0)
                obs_p, obs_c = core.reset()
            else:
                obs_p, obs_c = res.obs_policy, res.obs_critic
            controller_errors += core.controller_errors
            policy[i] = obs_p
            critic[i] = obs_c
            episode_step[i] = core.episode_step
        return {"controller_errors": controller_errors, "qp_failures": qp_failures, "episodes": episodes}

    def _step_batched(self, actions: np.ndarray) -> list:
        """Every environment's step, in lockstep: the classical commands they need at one instant are
        computed in one :meth:`BatchedClassicalController.compute` call (without a batched controller:
        each environment's own), and, after a physics step, their state estimators are updated in one
        :meth:`BatchedStateEstimator.update` call (each environment's results are the same as from its
        own controller and filter)."""
        n = len(self.cores)
        gens = [core.step_iter(actions[i]) for i, core in enumerate(self.cores)]
        results: list = [None] * n
        requests: dict[int, object] = {}

        def advance(i: int, answer: object) -> None:
            try:
                requests[i] = gens[i].send(answer)
            except StopIteration as stop:
                results[i] = stop.value

        for i in range(n):
            advance(i, None)
        clock = time.perf_counter
        while requests:
            robots = [i for i, q in requests.items() if q is not ESTIMATOR_DUE]
            if robots:
                # Classical commands first: those environments then run their physics step and join
                # the others at the estimator, so that the batch update covers them all.
                states = [requests.pop(i) for i in robots]
                if self.batched is None:
                    commands = [self.cores[i].compute_classical(s) for i, s in zip(robots, states, strict=True)]
                else:
                    t0 = clock()
                    commands = self.batched.compute(states, [s.t for s in states], robots=robots)
                    share = (clock() - t0) / len(robots)
                    for i in robots:
                        self.cores[i].timing["classical_s"] += share
                for i, cmd in zip(robots, commands, strict=True):
                    advance(i, cmd)
                continue
            due = list(requests)
            requests.clear()
            t0 = clock()
            EstimatedStateSource.update_batch([self.cores[i].state_source for i in due], self.estimator)
            share = (clock() - t0) / len(due)
            for i in due:
                self.cores[i].timing["estimator_s"] += share
                advance(i, None)
        return results

    def set_episode_steps(self, steps: np.ndarray) -> None:
        for core, s in zip(self.cores, steps):
            core.episode_step = int(s)

    def timing(self) -> dict:
        total: dict[str, float] = {}
        for core in self.cores:
            for k, v in core.timing.items():
                total[k] = total.get(k, 0.0) + v
        return total

    def reset_timing(self) -> None:
        for core in self.cores:
            core.timing = dict.fromkeys(core.timing, 0.0)

    def handle(self, cmd: str, payload: object) -> object:
        if cmd == "step":
            return self.step()
        if cmd == "reset":
            return self.reset()
        if cmd == "set_episode_steps":
            return self.set_episode_steps(payload)
        if cmd == "timing":
            return self.timing()
        if cmd == "reset_timing":
            return self.reset_timing()
        raise ValueError(f"unknown worker command {cmd!r}")


def _worker_main(conn: Connection, spec: _BatchSpec, shared: _SharedArrays) -> None:
    try:
        batch = _EnvBatch(spec, shared)
        conn.send(("ok", None))
    except Exception:
        conn.send(("error", traceback.format_exc()))
        conn.close()
        return
    while True:
        try:
            cmd, payload = conn.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if cmd == "close":
            break
        try:
            conn.send(("ok", batch.handle(cmd, payload)))
        except Exception:
            conn.send(("error", traceback.format_exc()))
    conn.close()


class ResidualVecEnv(VecEnv):
    """``num_envs`` residual-RL environments of one robot and one mode, as an rsl_rl ``VecEnv``.

    Args:
        robot: a :class:`Robot` or a registered robot name.
        num_envs: number of environments (``None``: ``num_workers * envs_per_worker``).
        mode: ``hybrid``, ``pure_rl`` or ``classical`` (see :mod:`rl_residual.config`).
        cfg: environment config (default :class:`EnvCfg`).
        num_workers: worker processes (0 = in-process); environments are split as evenly as
            possible (:attr:`envs_per_worker`).
        classical_factory: ``robot -> controller`` (default: ``wbc.ClassicalController`` if it
            exists, else ``wbc.StandController`` at 50 Hz). Must be picklable unless
            ``start_method="fork"``.
        seed: root seed of every environment's generator.
        device: torch device of the returned tensors.
        start_method: multiprocessing start method (``fork`` is fast and needs nothing picklable).
        envs_per_worker: alternative to ``num_envs``: environments in each worker process.
        batch_classical: a worker's environments step their ``ClassicalController`` bases together
            (:class:`wbc.batched.BatchedClassicalController`: the same results, less time); False: one
            after the other.
        batch_estimator: a worker's environments update their state estimators together
            (:class:`estimation.batched.BatchedStateEstimator`, fast path: the same estimates to
            rounding, less time); False: one filter per environment (bit for bit the harness's).

    Attributes:
        num_envs, num_actions, max_episode_length, episode_length_buf, device, cfg: the VecEnv contract.
        obs_layout: group name -> named term layout (see :meth:`ObservationGroup.layout`).
        obs_dims: group name -> flat dimension. reward_terms: logged reward term names.
    """

    def __init__(
        self,
        robot: Robot | str,
        num_envs: int | None,
        mode: str = "hybrid",
        cfg: EnvCfg | None = None,
        num_workers: int = 0,
        classical_factory: ClassicalFactory | None = None,
        seed: int = 0,
        device: str | torch.device = "cpu",
        start_method: str = "fork",
        envs_per_worker: int | None = None,
        batch_classical: bool = True,
        batch_estimator: bool = True,
    ) -> None:
        if envs_per_worker is not None:
            if envs_per_worker < 1:
                raise ValueError(f"envs_per_worker must be >= 1, got {envs_per_worker}")
            implied = max(1, num_workers) * envs_per_worker
            if num_envs is not None and num_envs != implied:
                raise ValueError(
                    f"num_envs={num_envs} contradicts num_workers={num_workers} x envs_per_worker={envs_per_worker}"
                )
            num_envs = implied
        if num_envs is None:
            raise ValueError("give num_envs, or envs_per_worker (num_envs = num_workers x envs_per_worker)")
        robot = load_robot(robot) if isinstance(robot, str) else robot
        self.robot = robot
        self.mode = validate_mode(mode)
        self.env_cfg = cfg or EnvCfg()
        if mode != "pure_rl" and classical_factory is None:
            classical_factory = default_classical_factory()
        self.classical_factory = classical_factory
        self.classical_name = factory_name(classical_factory) if classical_factory else "none"
        self.num_envs = int(num_envs)
        self.num_actions = robot.nj
        self.device = torch.device(device)
        self.num_workers = int(num_workers)
        self.envs_per_worker = split_envs(self.num_envs, self.num_workers)
        seeds = np.random.SeedSequence(seed).spawn(self.num_envs)
        specs, start = [], 0
        for n in self.envs_per_worker:
            specs.append(
                _BatchSpec(
                    robot.config.name,
                    robot.dt,
                    mode,
                    self.env_cfg,
                    classical_factory,
                    tuple(seeds[start : start + n]),
                    (start, start + n),
                    batch_classical,
                    batch_estimator,
                )
            )
            start += n
        self._local: _EnvBatch | None = None
        self._conns: list[Connection] = []
        self._procs: list[mp.process.BaseProcess] = []
        self._closed = False
        # A probe core gives the layout without stepping (cheap: one MjData, one controller).
        probe = ResidualEnvCore(robot, mode, self.env_cfg, classical_factory, np.random.default_rng(0))
        self.obs_layout = {"policy": probe.policy_group.layout(), "critic": probe.critic_group.layout()}
        self.obs_dims = {"policy": probe.policy_group.size, "critic": probe.critic_group.size}
        self._obs_terms = {"policy": probe.policy_group.terms, "critic": probe.critic_group.terms}
        self.max_episode_length = probe.max_episode_steps
        self.step_dt = self.env_cfg.policy_dt
        self.reward_terms = self.env_cfg.rewards.names
        del probe
        ctx = None if self.num_workers == 0 else mp.get_context(start_method)
        self._shared = self._make_shared(ctx)
        self._io = self._shared.arrays()
        if ctx is None:
            self._local = _EnvBatch(specs[0], self._shared)
        else:
            self._start_workers(specs, ctx)
        self.cfg = {
            "robot": robot.config.name,
            "mode": mode,
            "num_envs": self.num_envs,
            "num_workers": self.num_workers,
            "classical": self.classical_name,
            "seed": seed,
            **self.env_cfg.to_dict(),
        }
        self._episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self._obs = self.reset()

    # ------------------------------------------------------------------ workers
    # Two seams for other transports (rl_residual.ray_vec_env: Ray actors, with no memory shared).
    def _make_shared(self, ctx: mp.context.BaseContext | None) -> _SharedArrays:
        """The step's arrays of all ``num_envs`` rows: shared memory of ``ctx`` (a plain buffer for None)."""
        dims = (self.obs_dims["policy"], self.obs_dims["critic"], len(self.reward_terms))
        return _SharedArrays(ctx, self.num_envs, self.num_actions, *dims)

    def _start_workers(self, specs: list[_BatchSpec], ctx: mp.context.BaseContext) -> None:
        """One worker process per block (:func:`_worker_main`); fills ``_conns`` and ``_procs``. A worker is
        anything with ``send((cmd, payload))`` / ``recv() -> (status, payload)`` / ``close()`` that keeps
        its rows of ``self._shared`` up to date, beside a process-like ``join``/``is_alive``/``terminate``."""
        for spec in specs:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker_main, args=(child, spec, self._shared), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for conn in self._conns:
            self._receive(conn)

    def _receive(self, conn: Connection) -> object:
        try:
            status, payload = conn.recv()
        except EOFError as e:
            raise RuntimeError("a residual-RL worker process died (see its stderr)") from e
        if status == "error":
            raise RuntimeError(f"residual-RL worker failed:\n{payload}")
        return payload

    def _call(self, cmd: str, payloads: list | None = None) -> list:
        """Send ``cmd`` to every block (with its payload), then gather: the blocks run in parallel."""
        payloads = payloads or [None] * len(self.envs_per_worker)
        if self._local is not None:
            return [self._local.handle(cmd, payloads[0])]
        if self._closed:
            raise RuntimeError("the environment is closed")
        for conn, p in zip(self._conns, payloads):
            conn.send((cmd, p))
        return [self._receive(conn) for conn in self._conns]

    def _split(self, array: np.ndarray) -> list[np.ndarray]:
        bounds = np.cumsum((0, *self.envs_per_worker))
        return [array[bounds[i] : bounds[i + 1]] for i in range(len(self.envs_per_worker))]

    def close(self) -> None:
        """Stop the worker processes (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for conn in self._conns:
            try:
                conn.send(("close", None))
                conn.close()
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()

    def __enter__(self) -> ResidualVecEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ VecEnv
    @property
    def episode_length_buf(self) -> torch.Tensor:
        """(num_envs,) policy steps since each environment's last reset."""
        return self._episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl_rl writes random lengths here (init_at_random_ep_len): forward them to the environments.
        value = torch.as_tensor(value, device=self.device).long().clamp(0, self.max_episode_length - 1)
        self._episode_length_buf = value
        self._call("set_episode_steps", self._split(value.cpu().numpy()))

    def _to_obs(self, policy: np.ndarray, critic: np.ndarray) -> TensorDict:
        return TensorDict(
            {
                "policy": torch.from_numpy(policy).to(self.device),
                "critic": torch.from_numpy(critic).to(self.device),
            },
            batch_size=[self.num_envs],
            device=self.device,
        )

    def reset(self) -> TensorDict:
        """Reset every environment (new randomisation); returns the observations."""
        self._call("reset")
        io = self._io
        # Copies: the shared arrays are overwritten by the next step.
        self._obs = self._to_obs(io["policy"].copy(), io["critic"].copy())
        self._episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        return self._obs

    def get_observations(self) -> TensorDict:
        """Current observations: groups ``policy`` (num_envs, obs_dims["policy"]) and ``critic``."""
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Step every environment with ``actions`` (num_envs, num_actions); ended episodes are reset.

        Returns:
            obs (TensorDict), rewards (num_envs,) float32, dones (num_envs,) long, extras with
            ``time_outs`` (num_envs,) bool and ``log`` (dict of floats).
        """
        a = actions.detach().to("cpu", torch.float64).numpy()
        if a.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.num_actions}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions contain NaN or inf")
        io = self._io
        io["actions"][:] = a
        outs = self._call("step")
        # Copies: the shared arrays are overwritten by the next step.
        cat = {
            k: io[k].copy() for k in ("policy", "critic", "reward", "terminated", "truncated", "terms", "episode_step")
        }
        dones = torch.from_numpy(cat["terminated"] | cat["truncated"]).to(self.device)
        self._obs = self._to_obs(cat["policy"], cat["critic"])
        self._episode_length_buf = torch.from_numpy(cat["episode_step"]).to(self.device)
        truncated = torch.from_numpy(cat["truncated"]).to(self.device)
        log = {f"/reward/{name}": float(v) for name, v in zip(self.reward_terms, cat["terms"].mean(axis=0))}
        episodes = [e for o in outs for e in o["episodes"]]
        if episodes:
            log["/episode/return"] = float(np.mean([e["return"] for e in episodes]))
            log["/episode/length_s"] = float(np.mean([e["length_s"] for e in episodes]))
            log["/episode/fall_rate"] = float(np.mean([e["fell"] for e in episodes]))
            log["/classical/qp_failures_per_episode"] = float(sum(o["qp_failures"] for o in outs)) / len(episodes)
        log["/classical/errors_total"] = float(sum(o["controller_errors"] for o in outs))
        extras = {"time_outs": truncated, "log": log, "reward_terms": torch.from_numpy(cat["terms"]).to(self.device)}
        if bool(dones.any()):
            # rsl_rl's contract: the last observation of each ended episode (rows of the other environments:
            # their current observation). SAC needs it; PPO ignores it.
            ended = dones.cpu().numpy()[:, None]
            extras["final_obs"] = self._to_obs(
                np.where(ended, io["final_policy"], cat["policy"]).astype(np.float32),
                np.where(ended, io["final_critic"], cat["critic"]).astype(np.float32),
            )
        rewards = torch.from_numpy(cat["reward"]).to(self.device)
        return self._obs, rewards, dones.long(), extras

    @cached_property
    def mirror(self) -> ObservationMirror:
        """Left-right mirror of the observation groups and actions (rsl_rl's symmetry extension).

        Raises:
            ValueError: the robot is not left-right symmetric.
        """
        return ObservationMirror(self.robot, self.obs_layout, self._obs_terms)

    def obs_term(self, obs: TensorDict, group: str, name: str, step: int = 0) -> torch.Tensor:
        """Term ``name`` of ``obs[group]``, (num_envs, dim), ``step`` policy steps ago (0 = newest)."""
        for slot in self.obs_layout[group]:
            if slot["name"] == name:
                if not 0 <= step < slot["history"]:
                    raise ValueError(f"term {name} keeps {slot['history']} steps, asked for step {step}")
                start = slot["start"] + step * slot["dim"]
                return obs[group][:, start : start + slot["dim"]]
        names = ", ".join(s["name"] for s in self.obs_layout[group])
        raise KeyError(f"group {group!r} has no term {name!r}; terms: {names}")

    # ------------------------------------------------------------------ diagnostics
    def timing(self) -> dict[str, float]:
        """Seconds spent in physics / controller+actuator law / observations+reward, summed over envs."""
        total: dict[str, float] = {}
        for t in self._call("timing"):
            for k, v in t.items():
                total[k] = total.get(k, 0.0) + v
        return total

    def reset_timing(self) -> None:
        self._call("reset_timing")
