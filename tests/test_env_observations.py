"""Observation layouts of the env (tablesim.envs.observations): point clouds, channel axes, flat poses; the
fork-after-GL guard."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tablesim.envs.tabletop import TableTopEnv
from tablesim.errors import ConfigError
from tablesim.geometry import project, transform

W, H = 64, 48


def _env(**kwargs):
    return TableTopEnv(**{"width": W, "height": H, **kwargs})


def _gym_warnings(caught) -> list[str]:
    return [str(w.message) for w in caught if "gymnasium" in w.filename and "render modes" not in str(w.message)]


# ----------------------------------------------------------------------------------------------- point clouds
def test_pointcloud_env_passes_check_env():
    env = _env(obs_mode="pointcloud", num_points=300, task="pick")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert _gym_warnings(caught) == []
    space = env.observation_space
    assert space["points"].shape == (300, 3) and space["points_rgb"].dtype == np.uint8
    assert space["points_instance"].shape == (300,) and space["points_instance"].dtype == np.int32
    env.close()


def test_camera_points_lie_on_their_pixels_and_world_points_are_them_moved():
    cam_env, world_env = _env(obs_mode="pointcloud", point_frame="camera", num_points=500), \
        _env(obs_mode="pointcloud", num_points=500)
    obs, info = cam_env.reset(seed=2)
    frame = cam_env.frame
    pts = obs["points"].astype(np.float64)
    uv = project(info["camera_K"], pts)
    u, v = np.round(uv).astype(int).T
    np.testing.assert_allclose(uv, np.stack([u, v], 1), atol=1e-3)  # each point is a pixel centre
    np.testing.assert_allclose(pts[:, 2], frame.depth[v, u], rtol=1e-6)
    np.testing.assert_array_equal(obs["points_rgb"], frame.rgb[v, u])
    np.testing.assert_array_equal(obs["points_instance"], frame.instances[v, u])
    assert len(set(zip(u, v))) == 500  # drawn without replacement
    wobs, winfo = world_env.reset(seed=2)  # the same episode seed draws the same pixels
    np.testing.assert_allclose(wobs["points"], transform(winfo["T_world_cam"], pts), atol=1e-5)
    # the points of an object lie within its diameter of its centre
    for i, label in enumerate(winfo["objects"]["label"][: winfo["objects"]["num_objects"]]):
        mine = wobs["points"][wobs["points_instance"] == i + 1]
        centre = winfo["objects"]["T_world_obj"][i][:3, 3]
        assert np.all(np.linalg.norm(mine - centre, axis=1) < world_env.catalog.get(label).diameter)
    cam_env.close()
    world_env.close()


def test_points_are_seeded_per_episode_and_fresh_per_step():
    env = _env(obs_mode="pointcloud", num_points=200)
    a = env.reset(seed=5)[0]["points"]
    b = env.step(np.zeros(16))[0]["points"]
    again = env.reset(seed=5)[0]["points"]
    np.testing.assert_array_equal(a, again)
    assert not np.array_equal(a, b)
    env.close()


def test_more_points_than_pixels_repeat_pixels():
    env = _env(obs_mode="pointcloud", num_points=H * W + 100, point_frame="camera")
    obs, _ = env.reset(seed=0)
    assert obs["points"].shape == (H * W + 100, 3) and np.all(obs["points"][:, 2] > 0.3)  # all on surfaces
    assert env.observation_space.contains(obs)
    env.close()


# ----------------------------------------------------------------------------------------------- layouts
def test_channel_axes_hold_the_same_images():
    plain = _env(obs_mode="rgbd_seg")
    base = plain.reset(seed=1)[0]
    for channels, shapes in (("last", {"rgb": (H, W, 3), "depth": (H, W, 1), "segmentation": (H, W, 1)}),
                             ("first", {"rgb": (3, H, W), "depth": (1, H, W), "segmentation": (1, H, W)})):
        env = _env(obs_mode="rgbd_seg", image_channels=channels)
        obs = env.reset(seed=1)[0]
        for key, shape in shapes.items():
            assert obs[key].shape == env.observation_space[key].shape == shape
            img = np.moveaxis(obs[key], 0, -1) if channels == "first" else obs[key]
            np.testing.assert_array_equal(img.reshape(base[key].shape), base[key])
        assert env.observation_space.contains(obs)
        env.close()
    assert base["depth"].shape == (H, W)  # the default stays as it was
    plain.close()


def test_flat_pose_is_the_poses_in_a_row():
    flat, plain = _env(obs_mode="state", flat_pose=True), _env(obs_mode="state")
    f, p = flat.reset(seed=3)[0], plain.reset(seed=3)[0]
    assert f["object_pose"].shape == (7 * plain.max_objects,)
    np.testing.assert_array_equal(f["object_pose"], p["object_pose"].reshape(-1))
    assert flat.observation_space.contains(f)
    flat.close()
    plain.close()


def test_bad_layout_options_raise():
    for bad, match in (({"image_channels": "middle"}, "unknown image_channels 'middle'; expected one of: None, "
                                                      "first, last"),
                       ({"num_points": 0}, "expected num_points an int >= 1, found 0"),
                       ({"point_frame": "robot"}, "unknown point_frame 'robot'; expected one of: camera, world")):
        with pytest.raises(ConfigError, match=match):
            _env(**bad)


# ----------------------------------------------------------------------------------------------- fork guard
FORK_CODE = """
import functools, gymnasium
from tablesim.envs.tabletop import TableTopEnv
make = functools.partial(TableTopEnv, obs_mode="rgbd", width=32, height=24)
env = make(); env.reset(seed=0); env.close()          # the parent has had a GL context
vec = gymnasium.vector.AsyncVectorEnv([make, make], context="fork")
try:
    vec.reset(seed=0)
except Exception as exc:
    print(type(exc).__name__, exc)
"""


def test_a_fork_after_a_gl_context_raises_instead_of_hanging():
    out = subprocess.run([sys.executable, "-c", FORK_CODE], capture_output=True, text=True, timeout=120)
    assert out.stdout.startswith("RenderError"), out.stdout + out.stderr[-2000:]
    assert "forked from process" in out.stdout and "start worker processes with 'spawn' or 'forkserver'" in out.stdout
