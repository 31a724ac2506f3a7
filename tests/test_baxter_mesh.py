"""The mesh Baxter (``robot="baxter_mesh"``, tablesim.robots): robosuite's Rethink meshes on the primitive robot's
links, the same joints, actuators and collision shapes, the head camera on the table, and a clear error without
robosuite. The controller tests that run on both robots are in tests/test_envs.py (``ROBOTS``)."""

from __future__ import annotations

import importlib.util
import sys
import types
import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tablesim import robots, scene
from tablesim.envs import register_envs
from tablesim.envs.tabletop import TableTopEnv
from tablesim.errors import AssetError, ConfigError, MissingExtraError
from tablesim.kinematics import ARM_JOINTS
from tablesim.presets import load_preset

W, H = 96, 72
HAS_ROBOSUITE = importlib.util.find_spec("robosuite") is not None
needs_robosuite = pytest.mark.skipif(
    not HAS_ROBOSUITE, reason=f"robot baxter_mesh needs robosuite's files: {robots.INSTALL}")

register_envs()


def _fake_find_spec(monkeypatch, found):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: found if name == "robosuite" else real(name, *a))
    scene.base_model.cache_clear()  # a model compiled before robosuite "went away" would hide the error


# ----------------------------------------------------------------------------------------------- bad input
def test_without_robosuite_the_mesh_robot_is_an_error_naming_the_extra_and_the_install(monkeypatch):
    _fake_find_spec(monkeypatch, None)
    with pytest.raises(MissingExtraError, match=r"'baxter' extra.*pip install --no-deps robosuite==1\.5\.2"):
        scene.base_spec("table", "baxter_mesh")
    with pytest.raises(MissingExtraError, match=r"robot 'baxter_mesh' needs robosuite"):
        TableTopEnv(robot="baxter_mesh", obs_mode="state", width=W, height=H)
    scene.base_model.cache_clear()
    TableTopEnv(obs_mode="state", width=W, height=H).close()  # the default robot needs nothing


def test_a_robosuite_without_baxter_s_files_is_an_asset_error(monkeypatch, tmp_path):
    _fake_find_spec(monkeypatch, types.SimpleNamespace(submodule_search_locations=[str(tmp_path)]))
    with pytest.raises(AssetError, match=r"expected robosuite's Baxter files .*robots/baxter/robot\.xml"):
        robots.robosuite_assets()


def test_an_unknown_robot_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown robot 'ur5'; expected one of: baxter, baxter_mesh"):
        load_preset("thesis", robot="ur5")
    with pytest.raises(ConfigError, match=r"unknown robot 'ur5'"):
        gymnasium.make("tablesim/TableTop-v0", robot="ur5", width=W, height=H)


# ----------------------------------------------------------------------------------------------- the model
def _pose(model, data, geom: int, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return data.geom_xpos[geom] - origin, data.geom_xmat[geom].reshape(3, 3)


@needs_robosuite
def test_every_baxter_mesh_sits_on_its_link_where_robosuite_puts_it():
    """At random arm joints, each visual mesh of robosuite's own Baxter model has one of ours at the same pose
    relative to the torso: both follow the URDF, and the meshes were moved onto the right bodies."""
    theirs = mujoco.MjModel.from_xml_path(str(robots.robosuite_assets() / robots.ROBOT_FILE))
    ours = scene.base_model("table", "baxter_mesh")
    d_theirs, d_ours = mujoco.MjData(theirs), mujoco.MjData(ours)
    rng = np.random.default_rng(0)
    for name in ARM_JOINTS:
        q = rng.uniform(-1.0, 1.0)
        d_theirs.qpos[theirs.joint(name).qposadr[0]] = q
        d_ours.qpos[ours.joint(name).qposadr[0]] = q
    mujoco.mj_forward(theirs, d_theirs)
    mujoco.mj_forward(ours, d_ours)
    o_theirs, o_ours = d_theirs.xpos[theirs.body("torso").id], d_ours.xpos[ours.body("robot_torso").id]
    visual = [g for g in range(theirs.ngeom) if theirs.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
              and theirs.geom_contype[g] == 0]
    assert len(visual) > 30
    for g in visual:
        mesh = "rs_baxter_" + mujoco.mj_id2name(theirs, mujoco.mjtObj.mjOBJ_MESH, theirs.geom_dataid[g])
        mine = np.flatnonzero((ours.geom_dataid == ours.mesh(mesh).id) & (ours.geom_type == mujoco.mjtGeom.mjGEOM_MESH))
        assert len(mine) == np.sum(theirs.geom_dataid[visual] == theirs.geom_dataid[g]), mesh  # each mesh once
        p, R = _pose(theirs, d_theirs, g, o_theirs)
        poses = [_pose(ours, d_ours, k, o_ours) for k in mine]
        err = min(np.linalg.norm(q - p) + np.abs(S - R).max() for q, S in poses)
        assert err < 1e-5, mesh


@needs_robosuite
@pytest.mark.parametrize("opening", [0.0, 0.045])
def test_the_gripper_s_fingertip_meshes_sit_on_the_colliding_pads(opening):
    """Closed and open, each Rethink fingertip mesh is at its finger's (hidden, colliding) pad: what the camera sees
    grasping is what physics grasps with."""
    model = scene.base_model("table", "baxter_mesh")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for side in ("left", "right"):
        for f in "lr":
            data.qpos[model.joint(f"{side}_finger_{f}").qposadr[0]] = opening
    mujoco.mj_forward(model, data)
    for side in ("left", "right"):
        for f in "lr":
            pad = data.geom_xpos[model.geom(f"{side}_finger_{f}_pad").id]
            tip = data.geom_xpos[model.geom(f"rs_gripper_{side}_{f}_finger_1").id]  # half_round_tip
            assert np.linalg.norm(tip - pad) < 0.01, (side, f, tip - pad)


def _robot_geoms(model) -> np.ndarray:
    return np.flatnonzero(model.body_rootid[model.geom_bodyid] == model.body("robot").id)


@needs_robosuite
def test_the_mesh_robot_keeps_the_joints_actuators_and_collision_shapes_and_draws_only_meshes():
    prim, mesh = scene.base_model("table", "baxter"), scene.base_model("table", "baxter_mesh")
    for kind, n in ((mujoco.mjtObj.mjOBJ_JOINT, "njnt"), (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu"),
                    (mujoco.mjtObj.mjOBJ_SITE, "nsite"), (mujoco.mjtObj.mjOBJ_CAMERA, "ncam")):
        names = [[mujoco.mj_id2name(m, kind, i) for i in range(getattr(m, n))] for m in (prim, mesh)]
        assert names[0] == names[1]
    np.testing.assert_array_equal(prim.jnt_range, mesh.jnt_range)
    np.testing.assert_array_equal(prim.actuator_gainprm, mesh.actuator_gainprm)
    np.testing.assert_array_equal(prim.body_mass, mesh.body_mass)
    np.testing.assert_array_equal(prim.key_qpos, mesh.key_qpos)

    def colliding(m):
        g = _robot_geoms(m)
        g = g[(m.geom_contype[g] | m.geom_conaffinity[g]) != 0]
        return sorted(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in g)

    assert colliding(prim) == colliding(mesh)
    g = _robot_geoms(mesh)
    drawn = g[mesh.geom_group[g] <= 2]
    drawn = drawn[[mujoco.mj_id2name(mesh, mujoco.mjtObj.mjOBJ_GEOM, i) not in robots.KEEP_VISIBLE for i in drawn]]
    assert (mesh.geom_contype[drawn] | mesh.geom_conaffinity[drawn]).max() == 0  # what is drawn never collides
    kinds = mesh.geom_type[drawn]
    assert (kinds == mujoco.mjtGeom.mjGEOM_MESH).sum() > 0.9 * len(drawn)  # drawn: meshes, a spacer, a bracket


def _table_fraction(model, data, camera: str = "head_camera") -> tuple[float, float]:
    """Fractions of the head camera's pixels that show the table top and the robot (geom segmentation)."""
    with mujoco.Renderer(model, H, W) as r:
        r.enable_segmentation_rendering()
        r.update_scene(data, camera=camera)
        seg = r.render()
    ids, kinds = seg[..., 0], seg[..., 1]
    geoms = ids[kinds == mujoco.mjtObj.mjOBJ_GEOM]
    table = (geoms == model.geom("table_top").id).sum() / ids.size
    return float(table), float(np.isin(geoms, _robot_geoms(model)).sum() / ids.size)


@needs_robosuite
def test_the_head_camera_sees_the_table_as_on_the_primitive_robot():
    seen = {}
    for robot in ("baxter", "baxter_mesh"):
        env = TableTopEnv(robot=robot, obs_mode="state", width=W, height=H)
        env.reset(seed=0)
        seen[robot] = _table_fraction(env.scene.model, env.scene.data)
        env.close()
    table, robot_px = seen["baxter_mesh"]
    assert table > 0.3  # the table top fills a good part of the image (objects on it hide some)
    assert table > seen["baxter"][0] - 0.02  # the meshes (the display's top edge below the camera) hide none of it
    assert 0 < robot_px < 0.1  # the robot: a little of the display at the image's bottom edge


@needs_robosuite
def test_check_env_passes_on_the_mesh_robot():
    # state observations and rgb_array renders: the spaces do not depend on the robot, its images are drawn once
    # per reset here (each mesh pass costs about 0.1 s on a software renderer, whatever the image size)
    env = gymnasium.make("tablesim/TableTop-v0", robot="baxter_mesh", obs_mode="state", control_mode="ee_delta",
                         render_mode="rgb_array", width=W, height=H)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught if "gymnasium" in w.filename] == []
    assert env.unwrapped.config["robot"] == "baxter_mesh"
    assert "robosuite" not in sys.modules  # its files are read, the package (and its heavy imports) never loaded
    env.close()


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF rpy -> rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@pytest.mark.parametrize("robot", [
    "baxter", pytest.param("baxter_mesh", marks=needs_robosuite)])
@pytest.mark.parametrize("pan", [0.0, 0.6])
def test_baxter_s_own_head_camera_sits_at_the_urdf_head_camera_frame(robot, pan):
    """``baxter_head_camera`` is baxter_description's ``head_camera`` frame (joint head_pan: xyz (0.06, 0, 0.686)
    about z from the torso; joint head_camera: xyz (0.12839, 0, 0.06368), rpy (1.75057, 0, pi/2) from the head),
    looking along that frame's z with the image upright; it turns with the head pan."""
    model = scene.base_model("table", robot)
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("head_pan").id]] = pan
    mujoco.mj_forward(model, data)
    torso = model.body("robot_torso").id
    R_torso, p_torso = data.xmat[torso].reshape(3, 3), data.xpos[torso]
    R_head = R_torso @ _rpy(0, 0, pan)
    p_head = p_torso + R_torso @ np.array([0.06, 0, 0.686])
    R_urdf = R_head @ _rpy(1.75057, 0, np.pi / 2)
    p_urdf = p_head + R_head @ np.array([0.12839, 0, 0.06368])
    cam = model.camera("baxter_head_camera").id
    R_cam = data.cam_xmat[cam].reshape(3, 3)
    np.testing.assert_allclose(data.cam_xpos[cam], p_urdf, atol=1e-6)
    np.testing.assert_allclose(-R_cam[:, 2], R_urdf[:, 2], atol=1e-5)  # MuJoCo looks along -z: the URDF frame's z
    np.testing.assert_allclose(R_cam[:, 0], -R_urdf[:, 0], atol=1e-5)  # image right: the robot's right at pan 0
    assert R_cam[2, 1] > 0.9  # image up is world up, tilted with the display
    down = np.degrees(np.arcsin(-R_urdf[2, 2]))
    assert down == pytest.approx(10.30, abs=0.01)  # the display's tilt below horizontal
    if pan == 0.0:
        np.testing.assert_allclose(data.cam_xpos[cam], [0.18839, 0, 1.67968], atol=1e-5)  # as the MJCF comment says
        table, _ = _table_fraction(model, data, camera="baxter_head_camera")
        assert table == 0.0  # with the thesis lens it looks over the table: why the default mount is pitched 64 deg
