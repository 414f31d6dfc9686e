"""Visual meshes MuJoCo can read: COLLADA (``.dae``) URDF visuals converted to OBJ parts, cached.

MuJoCo reads STL, OBJ and MSH meshes only. The Go2's URDF visuals are COLLADA files with one sub-mesh
per material (grey shell, black joints, white logo); without a conversion its videos showed the
collision meshes. :func:`dae_parts` converts one DAE, with trimesh + pycollada, into one OBJ per
sub-mesh (the DAE's node transforms applied, so the parts are in the mesh file's frame like the DAE)
and the sub-mesh's diffuse colour; :func:`add_visual_geoms` adds them to a MuJoCo scene as visual-only
geoms (``contype = conaffinity = 0``, massless, group :data:`VISUAL_GROUP`): the collision geoms, the
inertias and hence the physics are those of the scene without them.

The parts are written once per DAE content into a cache folder (:func:`cache_dir`: ``$HWBC_CACHE_DIR``,
else ``$XDG_CACHE_HOME/hybrid-wbc``, else ``~/.cache/hybrid-wbc``), under a folder named by the DAE's
SHA-256 and the converter version, completed atomically (a rename): concurrent first uses (test workers)
each write their own temporary folder and one wins.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import tempfile
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["VISUAL_GROUP", "VisualPart", "add_visual_geoms", "cache_dir", "dae_parts", "urdf_dae_visuals"]

#: MuJoCo geom group of the converted visual meshes (rendered by default: groups 0-2 are visible).
VISUAL_GROUP = 1
#: Bumped when the conversion changes, so that stale caches are not read.
_CONVERTER_VERSION = 1


def cache_dir() -> Path:
    """Folder of converted meshes: ``$HWBC_CACHE_DIR``, ``$XDG_CACHE_HOME/hybrid-wbc`` or ``~/.cache/hybrid-wbc``."""
    if os.environ.get("HWBC_CACHE_DIR"):
        return Path(os.environ["HWBC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hybrid-wbc"


@dataclass(frozen=True)
class VisualPart:
    """One sub-mesh of a converted visual: an OBJ file (vertices in the DAE file's frame [m]) and its
    diffuse colour (4,) RGBA in [0, 1]."""

    obj_path: Path
    rgba: tuple[float, float, float, float]


def _part_rgba(geometry: object) -> tuple[float, float, float, float]:
    """Diffuse colour of a trimesh geometry (its material's main colour; per-face colours averaged)."""
    visual = getattr(geometry, "visual", None)
    material = getattr(visual, "material", None)
    color = getattr(material, "main_color", None)
    if color is None and visual is not None and getattr(visual, "kind", None) == "face":
        color = np.asarray(visual.face_colors).mean(axis=0)
    if color is None:
        return (0.75, 0.75, 0.78, 1.0)
    c = np.asarray(color, dtype=float).reshape(-1)[:4] / 255.0
    return tuple(float(x) for x in np.clip(np.r_[c, 1.0][:4], 0.0, 1.0))


def dae_parts(dae_path: Path) -> list[VisualPart]:
    """The OBJ parts of one COLLADA file, converted on first use and read from the cache after.

    Raises:
        ImportError: trimesh or pycollada is not installed (the caller falls back to collision meshes).
        ValueError: the file holds no triangle mesh.
    """
    dae_path = Path(dae_path)
    digest = hashlib.sha256(dae_path.read_bytes()).hexdigest()[:16]
    folder = cache_dir() / f"{dae_path.stem}-{digest}-v{_CONVERTER_VERSION}"
    manifest = folder / "parts.json"
    if not manifest.is_file():
        _convert(dae_path, folder)
    parts = json.loads(manifest.read_text())
    return [VisualPart(folder / p["obj"], tuple(p["rgba"])) for p in parts]


def _convert(dae_path: Path, folder: Path) -> None:
    import collada  # noqa: F401  (pycollada: trimesh's COLLADA reader needs it; fail early and clearly)
    import trimesh

    scene = trimesh.load(str(dae_path), force="scene")
    meshes = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    if not meshes:
        raise ValueError(f"{dae_path}: no triangle mesh")
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    entries = []
    for i, mesh in enumerate(meshes):
        name = f"part{i}.obj"
        # Geometry only (no normals, UVs or .mtl): MuJoCo computes the normals, the colour goes to the geom.
        mesh.export(tmp / name, file_type="obj", include_normals=False, include_color=False, include_texture=False)
        entries.append({"obj": name, "rgba": list(_part_rgba(mesh))})
    (tmp / "parts.json").write_text(json.dumps(entries, indent=1))
    try:
        os.rename(tmp, folder)
    except OSError:  # another process finished first: keep its folder
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()


@dataclass(frozen=True)
class _Visual:
    link: str
    dae_path: Path
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float]
    scale: tuple[float, float, float]


def urdf_dae_visuals(urdf_text: str) -> list[_Visual]:
    """The COLLADA ``<visual>`` elements of a URDF (mesh paths already absolute), in document order."""
    out = []
    for link in ET.fromstring(urdf_text).iter("link"):
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None or not mesh.get("filename", "").lower().endswith(".dae"):
                continue
            origin = vis.find("origin")
            xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
            rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
            scale = mesh.get("scale", "1 1 1")
            out.append(
                _Visual(
                    link.get("name", ""),
                    Path(re.sub(r"^file://", "", mesh.get("filename"))),
                    tuple(float(x) for x in xyz.split()),
                    tuple(float(x) for x in rpy.split()),
                    tuple(float(x) for x in scale.split()),
                )
            )
    return out


def _quat_wxyz_of_rpy(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) as a (4,) wxyz quaternion."""
    r, p, y = (0.5 * a for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def add_visual_geoms(spec: mujoco.MjSpec, urdf_text: str) -> bool:
    """Add the URDF's COLLADA visuals to ``spec`` as visual-only mesh geoms; False (nothing added, one
    warning) when they cannot be converted (trimesh/pycollada missing, an unreadable file).

    Each geom: ``contype = conaffinity = 0`` (no contact), density 0 and the bodies' URDF inertials kept
    (no mass), group :data:`VISUAL_GROUP`; so the compiled physics is that of the scene without them.
    """
    visuals = urdf_dae_visuals(urdf_text)
    if not visuals:
        return False
    try:
        converted = {v.dae_path: dae_parts(v.dae_path) for v in visuals}
    except (ImportError, OSError, ValueError) as e:
        warnings.warn(f"COLLADA visuals not converted ({e}); rendering the collision meshes", stacklevel=2)
        return False
    mesh_names: dict[tuple[Path, int, tuple], str] = {}
    for k, v in enumerate(visuals):
        body = spec.body(v.link)
        if body is None:
            continue
        for i, part in enumerate(converted[v.dae_path]):
            key = (v.dae_path, i, v.scale)
            if key not in mesh_names:
                mesh_names[key] = f"visual_{v.dae_path.stem}_{i}_{len(mesh_names)}"
                mesh = spec.add_mesh(name=mesh_names[key], file=str(part.obj_path))
                mesh.scale = list(v.scale)
                # Visual meshes need no volume: a shell inertia never fails on an open mesh.
                mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            body.add_geom(
                name=f"{v.link}_visual{k}_{i}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh_names[key],
                pos=list(v.pos),
                quat=list(_quat_wxyz_of_rpy(v.rpy)),
                rgba=list(part.rgba),
                contype=0,
                conaffinity=0,
                density=0.0,
                group=VISUAL_GROUP,
            )
    return True
