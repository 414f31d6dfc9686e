"""Packaging: the shipped policies are package data, the CLI imports light, runtime code never imports benchmarks."""

from __future__ import annotations

import ast
import glob
import importlib.resources
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNTIME_PACKAGES = ("robots", "estimation", "qp", "mpc", "wbc", "rl_residual", "hwbc")
HEAVY_MODULES = ("mujoco", "pinocchio", "torch")


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_shipped_policies_resolve_through_importlib_resources():
    from hwbc.policies import POLICIES_DIR
    from hwbc.runner import default_policy

    folder = Path(str(importlib.resources.files("hwbc.policies")))
    assert folder == POLICIES_DIR == ROOT / "hwbc" / "policies"
    for robot in ("go2", "g1"):
        policy = default_policy(robot, "hybrid")
        assert policy.is_file() and policy.parent.parent == folder
        assert (policy.parent / "policy_meta.json").is_file()
    assert (folder / "unitree_g1.yaml").is_file()


def test_policies_package_is_found_and_its_globs_cover_every_file():
    from setuptools import find_packages

    tool = _pyproject()["tool"]["setuptools"]
    assert "hwbc.policies" in find_packages(str(ROOT), include=tool["packages"]["find"]["include"])
    folder = ROOT / "hwbc" / "policies"
    shipped = set()
    for pattern in tool["package-data"]["hwbc.policies"]:
        # setuptools expands package-data globs like this (build_py.find_data_files, recursive=True).
        shipped |= {Path(p) for p in glob.glob(pattern, root_dir=folder, recursive=True) if (folder / p).is_file()}
    files = {
        p.relative_to(folder)
        for p in folder.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    }
    assert files, "no shipped policy files found"
    assert files - shipped == set(), f"not covered by hwbc.policies package-data globs: {sorted(files - shipped)}"


def test_cli_import_and_parsing_do_not_import_the_models():
    """`hwbc --help` and argument parsing stay light: no mujoco, pinocchio or torch (a module check, no timing)."""
    code = (
        "import sys, hwbc, hwbc.cli\n"
        "parser = hwbc.cli.build_parser()\n"
        "parser.format_help()\n"
        "parser.parse_args(['run', 'go2', '--vx', '0.5'])\n"
        f"print(sorted(m for m in {HEAVY_MODULES!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_subcommand_help_lists_robots_controllers_and_scenarios(capsys):
    from hwbc.cli import main
    from hwbc.runner import available_controllers
    from hwbc.scenarios import available_scenarios
    from robots import available_robots

    assert main(["compare", "--help"]) == 0  # main returns argparse's exit code
    text = " ".join(capsys.readouterr().out.split())  # undo argparse's line wrapping
    assert "{" not in text.replace('{"entropy_coef"', "")
    for names in (available_robots(), available_controllers(), available_scenarios()):
        assert ", ".join(names) in text


def test_runtime_packages_do_not_import_benchmarks():
    offenders = []
    for package in RUNTIME_PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                offenders += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] == "benchmarks"]
    assert offenders == []
