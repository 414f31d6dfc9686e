"""Fuzz the ``hwbc`` command line: every bad input ends in one line on stderr and exit code 2, before any
simulation starts; outputs are never overwritten silently; a Ctrl-C leaves the previous results."""

from __future__ import annotations

import json
import math
import random
import re

import pytest

import hwbc.compare
import hwbc.runner
from hwbc.cli import main

# Options of `hwbc run` and the values that lie outside their range (besides non-finite ones).
RUN_NUMBERS = {
    "--vx": ["100", "-10.5"],
    "--vy": ["11"],
    "--yaw-rate": ["-20"],
    "--friction": ["0", "-1"],
    "--payload": ["-1"],
    "--push-force": [],
    "--push-time": ["-1"],
    "--push-duration": ["0", "-0.1"],
    "--obs-noise": ["-0.1"],
    "--latency-ms": ["-1", "5000"],
    "--duration": ["0", "-1", "1e9"],
    "--dt": ["0", "-0.002", "1"],
    "--seed": ["-1", "1.5", "1e3"],
}
NON_FINITE = ["nan", "NaN", "-nan", "inf", "-inf", "+Infinity", "1e999"]
GARBAGE = ["abc", "", "0x1p3", "1,5", "--", " "]


def _fails_cleanly(argv: list[str], capsys, *, contains: str = "") -> str:
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, f"{argv}: exit {code}, stderr {err!r}"
    assert err.count("\n") == 1 and err.endswith("\n"), f"{argv}: not one line: {err!r}"
    assert "Traceback" not in err and not out, f"{argv}: {out!r} {err!r}"
    assert contains.lower() in err.lower(), f"{argv}: {err!r} lacks {contains!r}"
    return err


def _no_simulation(monkeypatch) -> None:
    """Any episode that starts fails the test: errors must come first."""

    def forbidden(*args, **kwargs):
        raise AssertionError("a simulation started")

    monkeypatch.setattr(hwbc.runner.Simulator, "run", forbidden)


@pytest.mark.parametrize("option", sorted(RUN_NUMBERS))
def test_run_numbers_are_finite_and_in_range(option, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    for value in NON_FINITE + GARBAGE + RUN_NUMBERS[option]:
        _fails_cleanly(["run", "go2", option, value], capsys, contains=f"argument {option}")


def test_random_bad_numbers(capsys, monkeypatch):
    """Seeded random bad values (non-finite spellings, out-of-range numbers, garbage) on random options
    of run, stand and compare."""
    _no_simulation(monkeypatch)
    rnd = random.Random(18)
    ranges = {  # option -> (lo, hi) of the valid values (None: unbounded)
        "--friction": (1e-12, None),
        "--payload": (0.0, None),
        "--obs-noise": (0.0, None),
        "--latency-ms": (0.0, 1000.0),
        "--duration": (1e-12, 3600.0),
        "--vx": (-10.0, 10.0),
        "--push-duration": (1e-12, None),
    }
    for _ in range(60):
        option = rnd.choice(sorted(ranges))
        lo, hi = ranges[option]
        kind = rnd.randrange(3)
        if kind == 0:
            value = rnd.choice(NON_FINITE)
        elif kind == 1:
            value = repr(lo - rnd.uniform(1e-3, 1e6)) if hi is None or rnd.random() < 0.5 else repr(hi * 1.001 + 1)
        else:
            value = "".join(rnd.choice("abcxyz+-_:/,e") for _ in range(rnd.randint(1, 8)))
            try:
                if math.isfinite(float(value)):
                    continue  # a valid number after all
            except ValueError:
                pass
        command = rnd.choice([["run", "go2"], ["stand", "g1"], ["compare", "go2", "--out", "unused"]])
        if command[0] != "run" and option == "--vx":
            continue
        if command[0] == "compare" and option != "--duration":
            continue
        _fails_cleanly([*command, option, value], capsys, contains=option)


@pytest.mark.parametrize(
    ("argv", "contains"),
    [
        (["compare", "go2", "--workers", "0"], "--workers"),
        (["compare", "go2", "--workers", "-3"], "--workers"),
        (["compare", "go2", "--seeds", "0"], "--seeds"),
        (["compare", "go2", "--video-duration", "nan"], "--video-duration"),
        (["compare", "go2", "--controllers", "magic", "--out", "{tmp}/c"], "available controllers"),
        (["compare", "go2", "--controllers", "stand", "--scenarios", "lava", "--out", "{tmp}/c"], "unknown scenario"),
        (["compare", "go2", "--controllers", "stand", "--dt", "0.003", "--out", "{tmp}/c"], "does not divide"),
        (["compare", "go2", "--controllers", "stand", "--scenarios", ",", "--out", "{tmp}/c"], "at least one scenario"),
        (["compare", "go2", "--controllers", ",", "--out", "{tmp}/c"], "at least one controller"),
        (["compare", "go2", "--controllers", "stand,stand", "--out", "{tmp}/c"], "listed twice"),
        (["run", "go2", "--gait", "moonwalk"], "moonwalk"),
        (["run", "go2", "--dt", "0.003"], "does not divide the classical controller's period 0.004"),
        (["run", "go2", "--controller", "classical", "--policy", "x.onnx"], "--policy is for"),
        (["run", "go2", "--controller", "hybrid", "--policy", "{tmp}/none.onnx"], "not found"),
        (["train", "go2", "--iterations", "0"], "--iterations"),
        (["train", "go2", "--num-envs", "0"], "--num-envs"),
        (["train", "go2", "--workers", "-1"], "--workers"),
        (["train", "go2", "--out", "{tmp}/t", "--resume", "{tmp}/none.pt"], "not found"),
        (["train", "go2", "--out", "{tmp}/t", "--env-cfg", "{tmp}/nan.json"], "--env-cfg"),
        (["train", "go2", "--out", "{tmp}/t", "--train-cfg", "{tmp}/huge.json"], "1e999 is not a finite number"),
        (["train", "go2", "--out", "{tmp}/t", "--train-cfg", "{tmp}/list.json"], "expected a JSON object"),
        (["train", "go2", "--out", "{tmp}/t", "--train-cfg", "{tmp}/bad.yaml"], "--train-cfg"),
        (["export", "{tmp}/none.pt"], "not found"),
        (["run", "go2", "--json", "/dev/null/x.json"], "not a folder"),
        (["run", "go2", "--json", "{tmp}"], "it is a folder"),
        (["run", "go2", "--video", "{tmp}/file.txt/v.mp4"], "not a folder"),
        (["run", "go2", "--json", "{tmp}/same", "--video", "{tmp}/same"], "same file"),
        (["compare", "go2", "--out", "{tmp}/file.txt"], "it is a file"),
        (["stand", "spot"], "available robots"),
        (["bogus"], "invalid choice"),
        (["run"], "required"),
    ],
)
def test_bad_inputs(argv, contains, tmp_path, capsys, monkeypatch):
    (tmp_path / "nan.json").write_text('{"action_scale": NaN}')
    (tmp_path / "list.json").write_text("[1, 2]")
    (tmp_path / "huge.json").write_text('{"entropy_coef": 1e999}')
    (tmp_path / "bad.yaml").write_text("a: [")
    (tmp_path / "file.txt").write_text("x")
    argv = [a.format(tmp=tmp_path) for a in argv]
    _no_simulation(monkeypatch)
    _fails_cleanly(argv, capsys, contains=contains)


SCENARIO_FILES = {
    "nan": ("- {name: x, duration_s: 1, friction_scale: .nan}", "friction_scale"),
    "dots": ("- {name: ../x, duration_s: 1}", "'../x' is not allowed"),
    "slash": ("- {name: a/b, duration_s: 1}", "not allowed"),
    "yaml": ("- {name: x, duration_s: 1", "not valid YAML"),
    "type": ("- {name: x, duration_s: [1]}", "duration_s"),
    "schedule": ("- {name: x, duration_s: 1, schedule: [[0, 1]]}", "schedule[0]"),
    "push": ("- {name: x, duration_s: 1, pushes: [{t_s: 1, delta_v_mps: .inf, direction_deg: 0}]}", "pushes[0]"),
    "field": ("- {name: x, duration_s: 1, gravity: 3}", "unknown Scenario keys"),
    "scalar": ("42", "expected a list"),
    "inf_duration": ("- {name: x, duration_s: .inf}", "duration_s"),
    "long": ("- {name: x, duration_s: 1.0e+9}", "duration_s: must be <= 3600"),
    "latency": ("- {name: x, duration_s: 1, latency_s: -0.1}", "latency"),
    "payload": ("- {name: x, duration_s: 1, payload_mass_fraction: -1}", "payload_mass_fraction"),
}


@pytest.mark.parametrize("case", sorted(SCENARIO_FILES))
def test_bad_scenario_files(case, tmp_path, capsys, monkeypatch):
    text, contains = SCENARIO_FILES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text + "\n")
    _no_simulation(monkeypatch)
    err = _fails_cleanly(["compare", "go2", "--scenario-file", str(path), "--out", str(tmp_path / "o")], capsys)
    assert str(path) in err and contains in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("edit", "contains"),
    [
        ("control_dt: .nan", "control_dt"),
        ("control_dt: [1]", "control_dt"),
        ("action: 3", "action"),
        ("observation: {a: 1}", "observation"),
        ("policy_path: g1_motion.pt\nrecurrent: maybe", "recurrent"),
        ("held: {kp: [{pattern: '(', value: 1}]}", "held.kp"),
        ("x: [", "not valid YAML"),
    ],
)
def test_bad_policy_specs(edit, contains, tmp_path, capsys, monkeypatch):
    from hwbc.external_policy import _POLICY_DIR

    text = (_POLICY_DIR / "unitree_g1.yaml").read_text() + "\n" + edit + "\n"  # the later key wins
    path = tmp_path / "spec.yaml"
    path.write_text(text)
    _no_simulation(monkeypatch)
    err = _fails_cleanly(["run", "g1", "--controller", "external", "--policy-spec", str(path)], capsys)
    assert str(path) in err and contains in err


def _snapshot(folder):
    return {p.relative_to(folder): (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.rglob("*") if p.is_file()}


def test_outputs_are_never_overwritten_silently(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    out = tmp_path / "results"
    out.mkdir()
    (out / "results.json").write_text('{"earlier": true}')
    (out / "notes.txt").write_text("mine")
    before = _snapshot(out)
    for argv in (
        ["compare", "go2", "--controllers", "stand", "--duration", "0.1", "--out", str(out)],
        ["train", "go2", "--out", str(out)],
        ["run", "go2", "--json", str(out / "results.json")],
        ["stand", "go2", "--video", str(out / "notes.txt")],
    ):
        _fails_cleanly(argv, capsys, contains="--overwrite")
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # no staging folder left behind
    monkeypatch.chdir(out)
    _fails_cleanly(["compare", "go2", "--out", ".", "--overwrite"], capsys, contains="current folder")
    assert _snapshot(out) == before


def _compare(out, *extra):
    args = ["compare", "go2", "--controllers", "stand", "--scenarios", "nominal", "--seeds", "1"]
    return main([*args, "--duration", "0.05", "--workers", "1", "--no-progress", "--out", str(out), *extra])


def test_compare_overwrite_replaces_the_folder_as_a_whole(tmp_path, capsys, monkeypatch):
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "stale.png").write_text("from an earlier run")
    err = _fails_cleanly(["compare", "go2", "--out", str(out), "--overwrite"], capsys)  # not a comparison folder
    assert "holds no results.json" in err and (out / "stale.png").exists()
    (out / "results.json").write_text("{}")
    assert _compare(out, "--overwrite") == 0
    capsys.readouterr()
    assert not (out / "stale.png").exists()
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["controllers"] == ["stand"] and len(results["episodes"]) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp"]

    # Ctrl-C in the middle of a second comparison: the first one's files stay, complete; nothing new.
    before = _snapshot(out)

    def interrupted(job):
        raise KeyboardInterrupt

    monkeypatch.setattr(hwbc.compare, "run_job", interrupted)
    assert _compare(out, "--overwrite") == 130
    _, err = capsys.readouterr()
    assert err == "hwbc: interrupted\n"
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp"]


def test_run_interrupted_writes_nothing(tmp_path, capsys, monkeypatch):
    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(hwbc.runner.Simulator, "run", interrupted)
    out = tmp_path / "r.json"
    assert main(["run", "go2", "--duration", "0.1", "--json", str(out), "--video", str(tmp_path / "v.mp4")]) == 130
    assert capsys.readouterr().err == "hwbc: interrupted\n"
    assert list(tmp_path.iterdir()) == []


def test_result_json_is_strict_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["stand", "go2", "--duration", "0.05", "--json", str(out)]) == 0
    capsys.readouterr()

    def strict(name):
        raise AssertionError(f"{name} in the result file")

    result = json.loads(out.read_text(), parse_constant=strict)
    assert result["duration_s"] == 0.05
    assert main(["stand", "go2", "--duration", "0.05", "--json", str(out)]) == 2  # exists: needs --overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main(["stand", "go2", "--duration", "0.05", "--json", str(out), "--overwrite"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]  # no temporary file left


def test_help_has_no_doubled_defaults(capsys):
    for command in ("stand", "run", "train", "compare", "export"):
        assert main([command, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "(default: " in text or command == "export"
        assert not re.search(r"default[^()]*\)\s*\(default", text), text


def test_staged_dir_and_atomic_writes(tmp_path):
    """The output primitives: a failed run leaves the previous folder, a finished one replaces it whole;
    JSON never holds NaN; no temporary file stays behind."""
    from robots.io import OutputError, atomic_write_json, staged_dir

    out = tmp_path / "out"
    with staged_dir(out) as stage:
        atomic_write_json(stage / "results.json", {"x": float("nan"), "y": [1.0, float("inf")], "z": 2.5})
        (stage / "old_only.txt").write_text("first run")
    assert json.loads((out / "results.json").read_text()) == {"x": None, "y": [1.0, None], "z": 2.5}
    before = _snapshot(out)
    with pytest.raises(RuntimeError), staged_dir(out, overwrite=True, markers=("results.json",)) as stage:
        atomic_write_json(stage / "results.json", {"half": True})
        raise RuntimeError("the run failed")
    assert _snapshot(out) == before
    with pytest.raises(OutputError, match="not empty"), staged_dir(out):
        pass
    with staged_dir(out, overwrite=True, markers=("results.json",)) as stage:
        atomic_write_json(stage / "results.json", {"second": True})
    assert sorted(p.name for p in out.iterdir()) == ["results.json"]  # replaced as a whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_train_stops_on_sigterm_as_on_ctrl_c(tmp_path, capsys, monkeypatch):
    """A background run (``nohup hwbc train ... &``) inherits an ignored SIGINT; ``kill PID`` (SIGTERM) must
    stop it as Ctrl-C does: exit 130, one line, nothing written, the previous SIGTERM handler back."""
    import os
    import signal
    import time

    import rl_residual

    def terminated(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5.0)  # the handler interrupts this
        raise AssertionError("SIGTERM did not interrupt training")

    monkeypatch.setattr(rl_residual, "train", terminated)
    before = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "run"
    assert main(["train", "go2", "--iterations", "1", "--num-envs", "1", "--out", str(out)]) == 130
    assert capsys.readouterr().err == "hwbc: interrupted\n"
    assert signal.getsignal(signal.SIGTERM) is before
    assert list(tmp_path.iterdir()) == []
