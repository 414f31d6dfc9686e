"""Ray for the CPU work of sweeps and training (``--backend ray``): local processes are the default.

The classical controller in the loop is CPU work, so sweeps and training outgrow one machine by cores;
Ray (an optional dependency: ``pip install 'hybrid-wbc[ray]'``) spreads the same work over a cluster's
cores. This module holds what both users of Ray share: starting or joining a Ray instance
(:func:`ray_session`), and :func:`ray_map`, which runs a function on many items as Ray tasks with one
retry, reports completion to a progress callback and turns a task that failed twice into a
:class:`TaskFailure` (never a silent gap).

Ray reuses its worker processes across tasks, so per-process caches (``robots.load_robot``, the plant
models of ``hwbc.runner.plant_model_of``) are built once per worker process, not once per task.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from types import ModuleType
from typing import Any

__all__ = ["BACKENDS", "TaskFailure", "TaskTiming", "ray_map", "ray_session", "require_ray"]

#: ``--backend`` choices.
BACKENDS = ("local", "ray")

#: Object store of a Ray instance started here [bytes]: tasks pass small dicts, not arrays; the default
#: (30 % of the RAM) would reserve shared memory a shared machine needs elsewhere.
LOCAL_OBJECT_STORE_BYTES = 200 * 1024**2


def require_ray() -> ModuleType:
    """The ``ray`` module, or a one-line ValueError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--backend ray needs Ray, which is not installed: pip install 'hybrid-wbc[ray]' (or use --backend local)"
        ) from None
    return ray


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[ModuleType]:
    """Use the running Ray instance, or join ``address``, or start a local one with ``num_cpus`` CPUs.

    Args:
        address: a Ray cluster (``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``; see ``ray start --head``);
            None starts a Ray instance on this machine for the duration of the block.
        num_cpus: CPUs of a locally started instance (None: every core); ignored when joining a cluster.
            A locally started instance runs its workers at the caller's priority (Ray's default: nice 15).

    Yields the ``ray`` module. A Ray instance that this call started or joined is shut down (disconnected)
    at the end; one that was already running is left running.

    Raises:
        ValueError: Ray is not installed, or the cluster at ``address`` cannot be reached.
    """
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address is None:
        kwargs |= {"num_cpus": num_cpus, "object_store_memory": LOCAL_OBJECT_STORE_BYTES}
        # Ray runs its workers at nice 15 by default; on a machine shared with other work that starves them
        # (measured: training env steps/s 0.83x the local workers', which run at the caller's priority).
        kwargs["_system_config"] = {"worker_niceness": 0}
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"cannot start or join Ray at {address or 'this machine'}: {first}") from e
    try:
        yield ray
    finally:
        ray.shutdown()


@dataclass(frozen=True)
class TaskFailure:
    """A task that failed on every attempt: ``error`` is the last failure's one-line summary."""

    error: str
    attempts: int


@dataclass(frozen=True)
class TaskTiming:
    """Where one task's time went [s]: ``round_trip`` from submission to the result being back here,
    ``inside`` the function's own run in the worker (so ``round_trip - inside`` is Ray's overhead when the
    task started at once, i.e. with at most as many tasks in flight as free CPUs)."""

    round_trip: float
    inside: float


def _timed_call(fn: Callable[[Any], Any], item: Any) -> tuple[Any, float]:
    # MuJoCo's offscreen renderer (videos) must pick its GL backend before it is first imported.
    os.environ.setdefault("MUJOCO_GL", "egl")
    t0 = time.perf_counter()
    out = fn(item)
    return out, time.perf_counter() - t0


def _one_line(e: BaseException) -> str:
    """The innermost error of a Ray failure as ``Type: message`` (a RayTaskError wraps the worker's)."""
    cause = getattr(e, "cause", None)
    if isinstance(cause, BaseException):
        e = cause
    text = str(e).strip().splitlines()
    # A RayTaskError's text starts with its own header; its last line is the worker's exception.
    return f"{type(e).__name__}: {text[-1] if text else ''}".strip().rstrip(":")


def ray_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    max_in_flight: int | None = None,
    retries: int = 1,
    on_done: Callable[[int], None] | None = None,
    timings: list[TaskTiming | None] | None = None,
) -> list[Any]:
    """``[fn(item) for item in items]`` as Ray tasks (one CPU each) in the running Ray instance.

    Args:
        fn: a picklable function (module level); its result must be picklable.
        items: the arguments, one task each; results come back in this order.
        max_in_flight: at most this many tasks submitted at a time (None: all at once, Ray queues them).
        retries: a task that raised or whose worker died is run again this many times.
        on_done: called with the item's index once it has its final result (or failure): progress bars.
        timings: if given, filled with a :class:`TaskTiming` per item (None for a failure).

    Returns:
        One entry per item: ``fn``'s result, or a :class:`TaskFailure` after ``1 + retries`` failed attempts.
    """
    ray = require_ray()
    if not ray.is_initialized():
        raise RuntimeError("ray_map needs a running Ray instance (see ray_session)")
    remote = ray.remote(num_cpus=1, max_retries=0)(_timed_call)
    fn_ref = ray.put(fn)
    results: list[Any] = [None] * len(items)
    if timings is not None:
        timings[:] = [None] * len(items)
    attempts = [0] * len(items)
    pending: dict[Any, tuple[int, float]] = {}  # object ref -> (item index, submission time)
    queue = list(range(len(items)))
    queue.reverse()  # pop() from the end = first items first
    cap = len(items) if max_in_flight is None else max(1, int(max_in_flight))
    try:
        while queue or pending:
            while queue and len(pending) < cap:
                i = queue.pop()
                attempts[i] += 1
                pending[remote.remote(fn_ref, items[i])] = (i, time.perf_counter())
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            i, t_submit = pending.pop(ref)
            try:
                out, inside = ray.get(ref)
            except ray.exceptions.RayError as e:  # the function raised (RayTaskError) or its worker died
                if attempts[i] <= retries:
                    queue.append(i)  # run it again next
                    continue
                results[i] = TaskFailure(_one_line(e), attempts[i])
            else:
                results[i] = out
                if timings is not None:
                    timings[i] = TaskTiming(time.perf_counter() - t_submit, inside)
            if on_done is not None:
                on_done(i)
    except BaseException:
        for ref in pending:  # a Ctrl-C or an error here: leave no task of ours running on the cluster
            ray.cancel(ref, force=True)
        raise
    return results
