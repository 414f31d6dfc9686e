"""``hwbc view``: MuJoCo's interactive viewer under Xvfb (a screenshot shows the robot, keys change the
command), the keyboard map, and the one-line error of a headless machine."""

import os
import queue
import shutil
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hwbc.cli import main
from hwbc.viewer import KeyboardCommand

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def xvfb_display():
    """A virtual X display (Xvfb) on a free display number; skipped where Xvfb or xwd is missing (.ci/run
    installs them with apt-get when it can)."""
    missing = [tool for tool in ("Xvfb", "xwd") if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"{' and '.join(missing)} not installed (apt-get install xvfb x11-apps): no X server to test on")
    number = next(
        n for n in range(90, 300) if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists()
    )
    proc = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 10.0
    while not Path(f"/tmp/.X11-unix/X{number}").exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.skip(f"Xvfb did not start on :{number}")
        time.sleep(0.05)
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


def read_xwd(data: bytes) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an ``xwd`` dump (ZPixmap, 24/32 bits per pixel)."""
    h = struct.unpack(">25I", data[:100])
    header_size, byte_order, bits_per_pixel, bytes_per_line, ncolors = h[0], h[7], h[11], h[12], h[19]
    width, height = h[4], h[5]
    offset = header_size + 12 * ncolors
    rows = np.frombuffer(data[offset : offset + bytes_per_line * height], dtype=np.uint8).reshape(
        height, bytes_per_line
    )
    px = rows[:, : width * bits_per_pixel // 8].reshape(height, width, bits_per_pixel // 8)
    return px[..., [2, 1, 0]] if byte_order == 0 else px[..., [1, 2, 3]]  # LSBFirst: B G R x


@pytest.mark.slow
def test_view_under_xvfb_shows_the_robot_and_takes_keys(xvfb_display, tmp_path):
    env = {**os.environ, "DISPLAY": xvfb_display, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hwbc.cli",
            "view",
            "go2",
            "--controller",
            "classical",
            "--vx",
            "0.3",
            "--duration",
            # Long enough that the two key presses sent at 1 s land on a loaded CI machine: the viewer is
            # paced to real time, and xwd + xdotool can take over half a second there (a 1.6 s run lost them).
            "3.0",
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout], daemon=True).start()
    out, shots, keys_sent = [], [], False
    try:
        deadline = time.monotonic() + 240.0
        while (proc.poll() is None or not lines.empty()) and time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            out.append(line)
            if line.startswith(("time 1.", "time 2.")) and len(shots) < 2:
                # A screenshot at 1 s and one at 2 s of simulated time: on a loaded machine the first can
                # come before the window has drawn a frame.
                shots.append(
                    subprocess.run(["xwd", "-root", "-silent"], env=env, capture_output=True, check=True).stdout
                )
                if shutil.which("xdotool") and not keys_sent:  # press Up twice, once
                    keys_sent = True
                    win = subprocess.run(
                        ["xdotool", "search", "--name", "MuJoCo"], env=env, capture_output=True, text=True
                    ).stdout.split()
                    subprocess.run(["xdotool", "windowfocus", "--sync", win[0], "key", "Up", "Up"], env=env, check=True)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = "".join(out)
    assert proc.returncode == 0, text[-2000:]
    assert "viewer closed after 3.00 s simulated" in text
    status = [x for x in out if x.startswith("time ")]
    assert "command vx +0.30" in status[0] and "classical time" in status[0]
    assert shots, text[-2000:]

    def shows_the_robot(shot: bytes) -> bool:
        img = read_xwd(shot).astype(float)
        # Not a uniform (black or empty) frame, and the Go2's light grey shell is in it: pixels of low
        # saturation and high brightness (the floor is blue, the background black).
        grey = (img.min(axis=2) > 110) & (img.max(axis=2) - img.min(axis=2) < 40)
        return img.reshape(-1, 3).std(axis=0).min() > 10.0 and grey.mean() > 0.005

    assert any(shows_the_robot(shot) for shot in shots)
    if shutil.which("xdotool"):  # two Up presses: +0.2 m/s on the forward command
        assert "last command vx +0.50" in text, text[-500:]


def test_keyboard_command_map():
    import glfw

    k = KeyboardCommand()
    for key in (glfw.KEY_UP, glfw.KEY_UP, glfw.KEY_W, glfw.KEY_A, glfw.KEY_Q):
        k.on_key(key)
    np.testing.assert_allclose(k.command, [0.3, 0.1, 0.2])
    assert k.on_key(glfw.KEY_P) == "push" and k.push_requests == 1
    assert k.on_key(glfw.KEY_G) == "gait" and k.gait_requests == 1
    assert k.on_key(glfw.KEY_Z) is None
    k.on_key(glfw.KEY_X)
    assert not k.command.any()
    for _ in range(50):
        k.on_key(glfw.KEY_DOWN)
    assert k.command[0] == -k.max_speed


def test_view_without_display_is_one_line(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", "go2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("hwbc: error: hwbc view needs a display (DISPLAY is not set")


def test_g_key_switches_a_classical_controller_on_the_fly(go2):
    """The G key's switch (``hwbc.viewer.switch_gait``, no display needed): the classical controller is
    kept and asked for the gait (its clock, MPC and filters go on), switches once all feet stand, and trots
    into the bound without a fall; a harness chunk's reset does not take it back to the trot."""
    from hwbc.viewer import _gait_label, _TimedController, switch_gait
    from robots.sim import Simulator, constant_command
    from wbc import ClassicalController

    controller = ClassicalController(go2, "trot")
    timed = _TimedController(controller)
    sim = Simulator(go2, timed, command=constant_command(1.0))
    seen = {}

    def rebuild(name):
        raise AssertionError("a controller with request_gait is not rebuilt")

    def on_frame(d):
        if "switched" not in seen and d.time >= 1.0:
            seen["switched"] = switch_gait(controller, "bound", rebuild, sim.observe)
            seen["calls"] = controller.n_calls
            seen["label"] = _gait_label(controller, "bound")
        if "switched" in seen and "label_after" not in seen and controller.gait.name == "bound":
            seen["label_after"] = _gait_label(controller, "bound")
            seen["t_switch"] = d.time

    sim.run(3.0, on_frame=on_frame, frame_every=5)
    assert not sim.fell
    assert seen["switched"] is controller and controller.n_calls > seen["calls"]  # kept, never reset
    assert seen["label"] == "trot -> bound" and seen["label_after"] == "bound"
    assert 1.0 <= seen["t_switch"] <= 1.0 + controller._gait_mode("trot").gait.period_s
    assert controller.info()["gait"] == "bound" and controller.info()["gait_switches"] == 1
    timed.reset(sim.observe())  # the viewer's next chunk
    assert controller.gait.name == "bound" and controller.n_calls > seen["calls"]


def test_g_key_rebuilds_a_controller_without_request_gait(go2):
    from hwbc.viewer import switch_gait
    from robots.sim import Simulator
    from wbc import StandController

    built = []

    def rebuild(name):
        built.append(name)
        return StandController(go2)

    old = StandController(go2)
    state = Simulator(go2, old).observe()
    new = switch_gait(old, "bound", rebuild, lambda: state)
    assert built == ["bound"] and new is not old
