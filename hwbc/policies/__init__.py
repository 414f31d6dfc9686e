"""Policies shipped with hybrid-wbc, installed as package data of ``hwbc.policies``.

* ``<robot>_<mode>/`` (``go2_hybrid/``, ``g1_hybrid/``): an exported residual policy (``policy.onnx`` and
  ``policy_meta.json``), the configs that trained it (``env_cfg.json``, ``train_cfg.json``, ...), its
  training curve and ``SUMMARY.md`` with the commands that made it.
* ``*.yaml``: external-policy specs (:func:`hwbc.external_policy.load_policy_spec`).

Found through :func:`importlib.resources.files`, so the same code works from a checkout and from an
installed wheel. The package-data globs in ``pyproject.toml`` list every file type kept here (tested).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["POLICIES_DIR"]

#: Folder of the shipped policies. A real directory (setuptools installs package data unzipped):
#: onnxruntime and the YAML's relative ``policy_path`` need file-system paths.
POLICIES_DIR: Path = Path(str(files(__name__)))
