"""The Go2's COLLADA visuals are converted to OBJ, cached, shown in the scene, and change no physics."""

import mujoco
import numpy as np

from robots.config import erd_share_dir
from robots.visual_meshes import VISUAL_GROUP, _quat_wxyz_of_rpy, dae_parts


def _visual_geoms(model: mujoco.MjModel) -> np.ndarray:
    ids = [g for g in range(model.ngeom) if model.geom_group[g] == VISUAL_GROUP and model.geom_dataid[g] >= 0]
    return np.array(ids)


def test_visual_geoms_are_contact_free_and_massless(go2):
    m = go2.mj_model
    vis = _visual_geoms(m)
    # 17 URDF visuals of 1-5 parts each (the DAE materials).
    assert len(vis) > 17
    assert not m.geom_contype[vis].any() and not m.geom_conaffinity[vis].any()
    # The collision meshes are hidden behind them (group 3), the foot spheres stay visible (group 0).
    collision = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    assert {int(m.geom_group[g]) for g in collision} <= {0, 3}


def test_physics_identical_without_the_visuals(go2):
    """The scene with its visual geoms deleted compiles to the same inertias and steps bit-identically."""
    spec = go2.mj_spec.copy()
    for g in list(spec.geoms):
        if g.group == VISUAL_GROUP and g.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(g)
    bare = spec.compile()
    bare.opt.timestep = go2.mj_model.opt.timestep
    full = go2.mj_model
    assert bare.ngeom < full.ngeom
    np.testing.assert_array_equal(bare.body_mass, full.body_mass)
    np.testing.assert_array_equal(bare.body_inertia, full.body_inertia)
    rng = np.random.default_rng(0)
    datas = [go2.make_mj_data() for _ in range(2)]
    for d in datas:
        d.qpos[2] += 0.05
    for _ in range(300):
        ctrl = rng.uniform(-5.0, 5.0, full.nu)
        for model, d in zip((bare, full), datas):
            d.ctrl[:] = ctrl
            mujoco.mj_step(model, d)
    assert datas[1].ncon > 0
    np.testing.assert_array_equal(datas[0].qpos, datas[1].qpos)
    np.testing.assert_array_equal(datas[0].qvel, datas[1].qvel)


def test_visuals_sit_on_their_collision_meshes(go2):
    """Each body's visual mesh and collision mesh occupy the same place (the DAE Y-up node transform and
    the URDF origins are applied): bounding-box centres within 2.5 cm in the body frame."""
    m, d = go2.mj_model, go2.make_mj_data()

    def body_box(geoms):
        pts = []
        for g in geoms:
            mesh = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
            R = d.geom_xmat[g].reshape(3, 3)
            b = m.geom_bodyid[g]
            Rb = d.xmat[b].reshape(3, 3)
            pts.append((v @ R.T + d.geom_xpos[g] - d.xpos[b]) @ Rb)
        pts = np.concatenate(pts)
        return 0.5 * (pts.min(0) + pts.max(0))

    vis = _visual_geoms(m)
    checked = 0
    for body in ("base", "FL_thigh", "RR_calf", "FR_thigh"):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        v = [g for g in vis if m.geom_bodyid[g] == b]
        c = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_group[g] == 3 and m.geom_dataid[g] >= 0]
        assert v and c, body
        assert np.linalg.norm(body_box(v) - body_box(c)) < 0.025, body
        checked += 1
    assert checked == 4


def test_conversion_is_cached_with_the_dae_colours(tmp_path, monkeypatch):
    monkeypatch.setenv("HWBC_CACHE_DIR", str(tmp_path))
    dae = erd_share_dir() / "robots/go2_description/visuals/base.dae"
    parts = dae_parts(dae)
    assert all(p.obj_path.is_file() and p.obj_path.is_relative_to(tmp_path) for p in parts)
    rgba = np.array([p.rgba for p in parts])
    # The grey shell (diffuse 0.67 0.69 0.77), the white logo and black parts of the DAE's materials.
    assert np.isclose(rgba[:, :3], [0.6717, 0.6924, 0.7743], atol=0.01).all(axis=1).any()
    assert (rgba[:, :3].max(axis=1) < 0.05).any() and (rgba[:, :3].min(axis=1) > 0.95).any()
    stamp = [p.obj_path.stat().st_mtime_ns for p in parts]
    again = dae_parts(dae)
    assert again == parts and [p.obj_path.stat().st_mtime_ns for p in again] == stamp


def test_urdf_rpy_quaternion():
    """The URDF's rpy convention R = Rz Ry Rx, checked against MuJoCo's own Euler conversion."""
    rpy = (0.3, -0.7, 1.9)
    q = np.zeros(4)
    mujoco.mju_euler2Quat(q, np.array(rpy), "XYZ")
    np.testing.assert_allclose(_quat_wxyz_of_rpy(rpy), q, atol=1e-12)
