"""``hwbc view``: a controller live in MuJoCo's interactive viewer, driven from the keyboard.

The simulation is the harness's (:class:`robots.sim.Simulator`, the same plant and controller calls as
``hwbc run``); the viewer is MuJoCo's passive viewer (``mujoco.viewer.launch_passive``), synced from the
harness's frame callback and paced to real time. Keys (:data:`KEYS`, a GLFW key code -> action table):

* arrows / W A S D: forward/backward and left/right velocity command, in steps of ``speed_step`` [m/s];
* Q / E: yaw rate left / right, in steps of ``yaw_step`` [rad/s]; X or space: stop (zero command);
* G: the next gait of the robot: a controller with ``request_gait`` (the classical ones) switches on the
  fly as ``--gait-schedule`` does (feet in stance stay down, swinging feet land, then the new gait starts
  its cycle; the overlay shows ``old -> new`` until then); any other controller that takes a ``gait``
  (hybrid, pure_rl) is rebuilt with it and reset on the current state (a restart of the gait cycle);
* P: a push, a lateral base velocity change of ``push_dv`` [m/s] (an impulse, heading frame).

A status overlay (labels floating above the robot, drawn in the viewer's user scene) shows the command,
the measured base velocity (heading frame, 0.2 s low-pass) and the controller's median compute time
(MPC + WBC for the classical controller); the same line is printed every simulated second.
A machine without a display (no ``DISPLAY`` / ``WAYLAND_DISPLAY``) gets a one-line error.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["KEYS", "KeyboardCommand", "check_display", "switch_gait", "view"]

# GLFW key codes (glfw.KEY_*), written out so that parsing keys needs no window system.
_KEY = {"up": 265, "down": 264, "left": 263, "right": 262, "space": 32}
_KEY.update({c.lower(): ord(c) for c in "WASDQEXGP"})

#: key name -> action of :meth:`KeyboardCommand.on_key`.
KEYS = {
    "up": "vx+",
    "w": "vx+",
    "down": "vx-",
    "s": "vx-",
    "left": "vy+",
    "a": "vy+",
    "right": "vy-",
    "d": "vy-",
    "q": "yaw+",
    "e": "yaw-",
    "x": "stop",
    "space": "stop",
    "g": "gait",
    "p": "push",
}


def check_display() -> None:
    """Raise a ValueError (one line) when there is no display to open a window on."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ValueError(
            "hwbc view needs a display (DISPLAY is not set: a headless machine); "
            "record a video instead: hwbc run ROBOT --video out.mp4, or run under Xvfb (xvfb-run hwbc view ...)"
        )


@dataclass
class KeyboardCommand:
    """The velocity command the keys set, and the requests (gait switch, push) they leave for the loop.

    Attributes:
        command: (3,) ``(vx [m/s], vy [m/s], yaw_rate [rad/s])`` in the heading frame.
        speed_step, yaw_step: change per key press. max_speed, max_yaw_rate: bounds of the command.
        gait_requests, push_requests: presses not yet handled by the simulation loop.
    """

    command: np.ndarray = field(default_factory=lambda: np.zeros(3))
    speed_step: float = 0.1
    yaw_step: float = 0.2
    max_speed: float = 2.0
    max_yaw_rate: float = 2.0
    gait_requests: int = 0
    push_requests: int = 0

    def on_key(self, keycode: int) -> str | None:
        """Apply one key press (a GLFW key code); returns the action, or None for an unbound key."""
        name = next((k for k, code in _KEY.items() if code == keycode), None)
        action = KEYS.get(name) if name else None
        c = self.command
        if action in ("vx+", "vx-"):
            c[0] = np.clip(
                c[0] + (self.speed_step if action == "vx+" else -self.speed_step), -self.max_speed, self.max_speed
            )
        elif action in ("vy+", "vy-"):
            c[1] = np.clip(
                c[1] + (self.speed_step if action == "vy+" else -self.speed_step), -self.max_speed, self.max_speed
            )
        elif action in ("yaw+", "yaw-"):
            c[2] = np.clip(
                c[2] + (self.yaw_step if action == "yaw+" else -self.yaw_step), -self.max_yaw_rate, self.max_yaw_rate
            )
        elif action == "stop":
            c[:] = 0.0
        elif action == "gait":
            self.gait_requests += 1
        elif action == "push":
            self.push_requests += 1
        c[:] = np.round(c, 6)  # no 0.30000000000000004 in the overlay
        return action


class _Closed(Exception):
    """The viewer window was closed: ends the harness's run from inside its frame callback."""


class _TimedController:
    """The controller the harness calls, timed (median of the last 250 calls for the overlay); ``inner`` can
    be replaced between calls (a gait switch)."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.name, self.control_dt = inner.name, inner.control_dt
        self.times_s: deque[float] = deque(maxlen=250)
        self._started = False

    def reset(self, state: object) -> None:
        """The first reset goes to the controller; a later one (the next harness chunk) restarts only a
        walking controller: an operating-mode machine goes on where it is (it would lie down and stand up
        again), and so does a controller that switches gaits on the fly (``request_gait``: a reset would
        take it back to its first gait)."""
        if self._started and hasattr(self.inner, "timeline"):
            loco = self.inner.locomotion
            walking = self.inner.locomotion_start_s is not None and self.inner.locomotion_end_s is None
            if walking and not hasattr(loco, "request_gait"):
                loco.reset(state)
            return
        if self._started and hasattr(self.inner, "request_gait"):
            return
        self._started = True
        self.inner.reset(state)

    def compute(self, state: object, t: float) -> object:
        t0 = time.perf_counter()
        cmd = self.inner.compute(state, t)
        self.times_s.append(time.perf_counter() - t0)
        return cmd

    def info(self) -> dict:
        return self.inner.info() if hasattr(self.inner, "info") else {}

    @property
    def upright(self) -> bool:
        """The inner controller's (an operating-mode controller lying on the floor: False)."""
        return getattr(self.inner, "upright", True)


def _yaw(qpos: np.ndarray) -> float:
    w, x, y, z = qpos[3:7]
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


#: Simulated seconds per harness run: the viewer runs chunk after chunk (each a fresh run log, the
#: controller reset on the current state) until the window closes, so the log stays bounded.
_CHUNK_S = 60.0


def view(
    robot_name: str,
    controller: str = "classical",
    command: tuple[float, float, float] = (0.0, 0.0, 0.0),
    duration_s: float | None = None,
    gait: str | None = None,
    push_dv: float = 0.5,
    realtime: bool = True,
    controller_options: dict | None = None,
    start: str | None = None,
) -> dict:
    """Run ``controller`` on ``robot_name`` in the interactive viewer until the window closes (or
    ``duration_s`` simulated seconds, or a fall). ``start``: a pose of the robot's profile to start in
    (``wbc.modes``: it stands up first; the keys' command applies once it walks).

    Returns:
        ``{"simulated_s", "fell", "command", "status"}``: the last status line, for scripts and tests.

    Raises:
        ValueError: no display, an unknown robot/controller/gait.
    """
    check_display()
    import mujoco
    import mujoco.viewer

    from hwbc.runner import check_control_rate, make_controller
    from mpc.gait import available_gaits
    from robots import load_robot
    from robots.sim import Simulator

    robot = load_robot(robot_name)
    options = dict(controller_options or {})
    if gait:
        options["gait"] = gait
    locomotion = make_controller(controller, robot, **options)
    modes = None
    if start is not None:
        from wbc.modes import ModeController

        modes = ModeController(robot, locomotion, start=start)
    timed = _TimedController(modes or locomotion)
    check_control_rate(timed, robot.dt)
    keys = KeyboardCommand(command=np.array(command, dtype=float))
    schedule = (lambda t: keys.command) if modes is None else modes.gate(lambda t: keys.command)
    sim = Simulator(robot, timed, command=schedule, q0=None if modes is None else modes.q_start)
    gaits = list(available_gaits(len(robot.config.feet)))
    gait_now = gait or getattr(getattr(locomotion, "config", None), "gait", None)
    if not isinstance(gait_now, str):
        gait_now = getattr(gait_now, "name", None)
    frame_every = max(1, int(round(1.0 / (60.0 * robot.dt))))  # 60 frames per simulated second
    wall0 = time.perf_counter()
    state = {"line": "", "printed": -1.0, "v_head": np.zeros(2)}
    alpha = 1.0 - math.exp(-frame_every * robot.dt / 0.2)  # 0.2 s low-pass of the measured velocity

    def status(d: mujoco.MjData) -> tuple[str, str]:
        """(labels, values) of the overlay, one line per quantity."""
        c, s = math.cos(_yaw(d.qpos)), math.sin(_yaw(d.qpos))
        v = np.array([c * d.qvel[0] + s * d.qvel[1], -s * d.qvel[0] + c * d.qvel[1]])
        state["v_head"] += alpha * (v - state["v_head"])
        ms = 1e3 * float(np.median(timed.times_s)) if timed.times_s else float("nan")
        cmd, vh = keys.command, state["v_head"]
        rows = (
            ("time", f"{d.time:.2f} s"),
            ("command", f"vx {cmd[0]:+.2f}  vy {cmd[1]:+.2f} m/s  yaw {cmd[2]:+.2f} rad/s"),
            ("measured", f"vx {vh[0]:+.2f}  vy {vh[1]:+.2f} m/s"),
            (f"{timed.name} time", f"{ms:.2f} ms (median, last 250 calls)"),
            ("gait", _gait_label(modes.locomotion if modes is not None else timed.inner, gait_now)),
            ("keys", "arrows/WASD velocity, Q/E yaw, X stop, G gait, P push"),
        )
        return "\n".join(k for k, _ in rows), "\n".join(v for _, v in rows)

    threads_before = set(threading.enumerate())
    # The side panels off (Tab / Shift-Tab show them): the robot and the overlay fill the window.
    with mujoco.viewer.launch_passive(
        sim.model, sim.data, key_callback=keys.on_key, show_left_ui=False, show_right_ui=False
    ) as handle:
        with handle.lock():
            handle.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            handle.cam.trackbodyid = sim.plant.plant_model.base_body
            handle.cam.distance = 3.0 * float(robot.q_nominal[2]) + 0.6
            handle.cam.elevation, handle.cam.azimuth = -15.0, 135.0

        def on_frame(d: mujoco.MjData) -> None:
            nonlocal gait_now
            if not handle.is_running():
                raise _Closed
            for _ in range(keys.push_requests):  # an impulse: the base's lateral velocity changes by push_dv
                yaw = _yaw(d.qpos)
                d.qvel[0] -= math.sin(yaw) * push_dv
                d.qvel[1] += math.cos(yaw) * push_dv
            keys.push_requests = 0
            current = modes.locomotion if modes is not None else timed.inner
            if keys.gait_requests and gait_now in gaits and _switches_gaits(current, controller):
                gait_now = gaits[(gaits.index(gait_now) + keys.gait_requests) % len(gaits)]
                switched = switch_gait(
                    current,
                    gait_now,
                    lambda name: make_controller(controller, robot, **{**options, "gait": name}),
                    sim.observe,
                    walking=modes is None or modes.locomotion_start_s is not None,
                )
                if modes is None:
                    timed.inner = switched
                else:
                    modes.locomotion = switched
            keys.gait_requests = 0
            labels, values = status(d)
            state["line"] = "  ".join(
                f"{k} {v}" for k, v in zip(labels.split("\n"), values.split("\n"), strict=True) if k != "keys"
            )
            if d.time - state["printed"] >= 1.0:
                state["printed"] = d.time
                print(state["line"], flush=True)
            _draw_status(
                handle,
                [f"{k}: {v}" for k, v in zip(labels.split("\n"), values.split("\n"), strict=True)],
                d.qpos[:3] + (0.0, 0.0, 0.5 * float(robot.q_nominal[2]) + 0.15),
            )
            handle.sync()
            if realtime:
                ahead = d.time - (time.perf_counter() - wall0)
                if ahead > 0.0:
                    time.sleep(ahead)

        remaining = math.inf if duration_s is None else float(duration_s)
        try:
            while remaining > 1e-9 and handle.is_running() and not sim.fell:
                chunk = min(_CHUNK_S, remaining)
                sim.run(chunk, on_frame=on_frame, frame_every=frame_every)
                remaining -= chunk
        except _Closed:
            pass
    # The viewer's render thread outlives the closed handle for a moment; an interpreter that exits while
    # it still runs crashes in the GL teardown (measured under Xvfb: SIGSEGV at exit, 3 runs of 3 without
    # this join, 0 of 3 with it).
    for thread in set(threading.enumerate()) - threads_before:
        thread.join(timeout=10.0)
    return {
        "simulated_s": float(sim.data.time),
        "fell": bool(sim.fell),
        "command": keys.command.tolist(),
        "status": state["line"],
    }


def _draw_status(handle: object, lines: list[str], p_world: np.ndarray) -> None:
    """The status lines as labels of invisible geoms in the viewer's user scene, stacked above
    ``p_world`` (3,) [m].

    Not ``Handle.set_texts``: it spin-waits on the render loop, and under Xvfb (MuJoCo 4.0.1) that wait
    never ended (measured: a plain set_texts/sync loop hung on its first call). The user scene is
    written under the viewer's lock and drawn at the next sync. A label holds at most 99 characters.
    """
    import mujoco

    with handle.lock():
        scn = handle.user_scn
        n = min(len(lines), scn.maxgeom)
        for k in range(n):
            g = scn.geoms[k]
            pos = np.asarray(p_world, dtype=float) + (0.0, 0.0, -0.05 * k)
            mujoco.mjv_initGeom(
                g,
                mujoco.mjtGeom.mjGEOM_SPHERE,
                np.array([1e-3, 0.0, 0.0]),
                pos,
                np.eye(3).ravel(),
                np.zeros(4, np.float32),
            )
            g.label = lines[k][:99]
        scn.ngeom = n


def _gait_options(controller: str) -> tuple[str, ...]:
    """The options of a controller factory that switch gaits (the classical ones take ``gait``)."""
    return ("gait",) if controller in ("classical", "hybrid", "pure_rl") else ()


def _switches_gaits(locomotion: object, controller: str) -> bool:
    """Whether the G key can switch this controller's gait (on the fly, or by rebuilding it)."""
    return hasattr(locomotion, "request_gait") or "gait" in _gait_options(controller)


def switch_gait(
    locomotion: object,
    gait: str,
    rebuild: Callable[[str], object],
    observe: Callable[[], object],
    walking: bool = True,
) -> object:
    """The G key: switch ``locomotion`` to ``gait``; returns the controller to run from now on.

    A walking controller with ``request_gait`` (:class:`wbc.ClassicalController`) is asked for the gait and
    kept: it switches at the next instant all feet stand, its MPC, filters and gait clock going on (no
    reset). Any other is replaced by ``rebuild(gait)``, reset on ``observe()`` (the current state) when
    ``walking``; one not yet walking (an operating-mode machine standing up: its reset on entering
    locomotion would drop a request) is rebuilt and left for that reset.
    """
    if walking and hasattr(locomotion, "request_gait"):
        locomotion.request_gait(gait)
        return locomotion
    switched = rebuild(gait)
    if walking:
        switched.reset(observe())
    return switched


def _gait_label(locomotion: object, gait_now: str | None) -> str:
    """The overlay's gait: the one running, ``running -> requested`` while a switch waits for the feet."""
    running = locomotion.info().get("gait") if hasattr(locomotion, "request_gait") else None
    if not isinstance(running, str) or running == gait_now:
        return gait_now or "-"
    return f"{running} -> {gait_now}"
