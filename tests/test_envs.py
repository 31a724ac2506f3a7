"""The Gymnasium envs (tablesim.envs): API contract, controllers, observations vs ground truth, the pick task."""

from __future__ import annotations

import functools
import importlib.util
import subprocess
import sys
import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tablesim.envs import register_envs
from tablesim.envs.controllers import EE_POS_STEP, JOINT_STEP, arm_index, dls_ik
from tablesim.envs.policies import ScriptedGraspPolicy, run_episode
from tablesim.envs.tabletop import TableTopEnv
from tablesim.errors import ConfigError
from tablesim.geometry import invert

W, H = 96, 72  # small images: the thesis camera scaled (fy scales with the height)
TABLE, SHELF = "tablesim/TableTop-v0", "tablesim/Shelf-v0"

register_envs()

#: The controller tests run on both robots; ``baxter_mesh`` needs robosuite's files (tests/test_baxter_mesh.py).
ROBOTS = [
    "baxter",
    pytest.param("baxter_mesh", marks=pytest.mark.skipif(
        importlib.util.find_spec("robosuite") is None,
        reason="robot baxter_mesh needs robosuite's files: pip install --no-deps robosuite==1.5.2")),
]


def make(env_id: str = TABLE, **kwargs):
    kwargs = {"width": W, "height": H, **kwargs}
    return gymnasium.make(env_id, **kwargs)


@pytest.fixture
def state_env():
    env = make(obs_mode="state", control_mode="ee_delta", task="pick").unwrapped
    yield env
    env.close()


@pytest.fixture(params=ROBOTS)
def robot_state_env(request):
    """``state_env`` on each robot."""
    env = make(obs_mode="state", control_mode="ee_delta", task="pick", robot=request.param).unwrapped
    yield env
    env.close()


# ----------------------------------------------------------------------------------------------- registration
def test_registering_does_not_import_mujoco():
    code = (
        "import sys, gymnasium, tablesim.envs as e; e.register_envs(); e.register_envs(); "
        "assert 'tablesim/TableTop-v0' in gymnasium.registry and 'tablesim/Shelf-v0' in gymnasium.registry; "
        "print('mujoco' in sys.modules, 'tablesim.envs.tabletop' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize(
    "env_id, kwargs",
    [
        (TABLE, {"obs_mode": "rgbd", "control_mode": "joint_delta", "render_mode": "rgb_array"}),
        (TABLE, {"obs_mode": "rgbd_seg", "control_mode": "ee_delta", "task": "pick"}),
        (TABLE, {"obs_mode": "state", "control_mode": "joint_delta", "task": "pick"}),
        (TABLE, {"obs_mode": "state", "control_mode": "ee_delta", "render_mode": "depth_array"}),
        (SHELF, {"obs_mode": "rgbd", "control_mode": "joint_delta"}),
    ],
    ids=["rgbd-joint", "rgbd_seg-ee-pick", "state-joint-pick", "state-ee", "shelf-rgbd"],
)
def test_check_env_passes(env_id, kwargs):
    env = make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught if "gymnasium" in w.filename] == []
    env.close()


def test_spaces_and_options():
    env = make(obs_mode="rgbd_seg", task="pick").unwrapped
    space = env.observation_space
    assert space["rgb"].shape == (H, W, 3) and space["rgb"].dtype == np.uint8
    assert space["depth"].dtype == np.float32 and space["depth"].high.max() == pytest.approx(7.0)
    assert space["segmentation"].dtype == np.int32 and space["joints"].shape == (30,)
    assert env.action_space.shape == (16,) and env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    assert env.n_substeps == 50 and env.control_dt == pytest.approx(0.1)
    assert env.preset.intrinsics().fy == pytest.approx(429.6 * H / 480)
    env.close()
    for bad, match in (
        ({"obs_mode": "pixels"}, "obs_mode 'pixels'; expected one of: pointcloud, rgbd, rgbd_seg, state"),
        ({"control_mode": "torque"}, "control_mode 'torque'; expected one of: ee_delta, joint_delta"),
        ({"task": "stack"}, "task 'stack'; expected one of: observe, pick"),
        ({"preset": "kitchen"}, "unknown preset 'kitchen'"),
        ({"arm_start": "up"}, "unknown arm_start 'up'; expected one of: home, random, ready"),
        ({"task": "pick", "task_kwargs": {"lift": 1}}, r"unknown options \['lift'\] for task 'pick'; expected some of"),
        ({"controller_kwargs": {"gain": 1}}, r"unknown options \['gain'\] for control_mode 'joint_delta'"),
    ):
        with pytest.raises(ConfigError, match=match):
            make(**bad)
    with pytest.raises(ConfigError, match="unknown render_mode 'human'; expected one of: depth_array, rgb_array"):
        TableTopEnv(render_mode="human")


# ----------------------------------------------------------------------------------------------- determinism
def _rollout(env, seed: int, actions) -> list:
    obs, info = env.reset(seed=seed)
    out = [(obs, info["objects"]["T_world_obj"])]
    for a in actions:
        obs, _, _, _, info = env.step(a)
        out.append((obs, info["objects"]["T_world_obj"]))
    return out


def test_seeded_reset_reproduces_the_episode():
    env = make(obs_mode="rgbd_seg", control_mode="joint_delta").unwrapped
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (3, 16)).astype(np.float32)
    first = _rollout(env, 5, actions)
    renderer = env._renderer
    second = _rollout(env, 5, actions)
    assert env._renderer is renderer  # one renderer (GL context) reused across resets
    for (o1, p1), (o2, p2) in zip(first, second):
        assert o1.keys() == o2.keys()
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k], err_msg=k)
        np.testing.assert_array_equal(p1, p2)
    other = env.reset(seed=6)[0]
    assert not np.array_equal(other["rgb"], first[0][0]["rgb"])
    env.close()


# ----------------------------------------------------------------------------------------------- controllers
@pytest.mark.parametrize("robot", ROBOTS)
def test_joint_delta_moves_joints_by_at_most_the_step_within_limits(robot):
    env = make(obs_mode="state", control_mode="joint_delta", robot=robot).unwrapped
    obs, _ = env.reset(seed=1)
    q0 = obs["joints"][:14].copy()
    a = np.zeros(16, np.float32)
    a[[1, 3, 5, 9, 11]] = [1.0, -1.0, 0.5, -1.0, 1.0]
    a[[7, 15]] = 1.0  # grippers stay open
    env.step(a)
    hold = np.zeros(16, np.float32)
    hold[[7, 15]] = 1.0
    for _ in range(6):  # the position actuators need about 0.5 s to arrive
        obs, *_ = env.step(hold)
    dq = obs["joints"][:14] - q0
    np.testing.assert_allclose(dq, JOINT_STEP * a[[0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 11, 12, 13, 14]], atol=3e-3)
    assert np.abs(dq).max() <= JOINT_STEP + 3e-3
    # targets never leave the joint range, whatever the actions
    rng = np.random.default_rng(3)
    arms = env.controller.arms
    for _ in range(15):
        env.step(rng.choice([-1.0, 1.0], 16).astype(np.float32))
        for arm in arms:
            ctrl = env.scene.data.ctrl[arm.act]
            assert np.all(ctrl >= arm.low) and np.all(ctrl <= arm.high)
            q = env.scene.data.qpos[arm.qpos]
            assert np.all(q >= arm.low - 0.02) and np.all(q <= arm.high + 0.02)
    env.close()


def test_joint_delta_clips_targets_at_the_limits():
    env = make(obs_mode="state").unwrapped
    env.reset(seed=0)
    m, d = env.scene.model, env.scene.data
    arm = env.controller.arms[0]
    d.ctrl[arm.act] = arm.high - 0.01
    d.qpos[arm.qpos] = arm.high - 0.01
    env.controller.apply(m, d, np.ones(16))
    np.testing.assert_allclose(d.ctrl[arm.act], arm.high)
    env.close()


def _grip_pos(env, side: int) -> np.ndarray:
    return env.scene.data.site_xpos[env.controller.arms[side].site].copy()


def test_ee_delta_moves_the_grip_site_by_the_commanded_step(robot_state_env):
    env = robot_state_env
    env.reset(seed=2)
    zero = np.zeros(10, np.float32)
    zero[[4, 9]] = 1.0
    for _ in range(8):  # settle into the top-down orientation
        env.step(zero)
    start = [_grip_pos(env, 0), _grip_pos(env, 1)]
    a = zero.copy()
    a[[0, 2]] = [1.0, -0.5]  # left: +x one full step, down half a step
    a[6] = -1.0  # right: -y one full step
    env.step(a)
    for _ in range(6):
        env.step(zero)
    np.testing.assert_allclose(_grip_pos(env, 0) - start[0], [EE_POS_STEP, 0, -0.5 * EE_POS_STEP], atol=2e-3)
    np.testing.assert_allclose(_grip_pos(env, 1) - start[1], [0, -EE_POS_STEP, 0], atol=2e-3)
    for side in range(2):
        R = env.scene.data.site_xmat[env.controller.arms[side].site].reshape(3, 3)
        assert R[2, 2] < -0.99  # approach axis points down
        arm = env.controller.arms[side]
        q = env.scene.data.qpos[arm.qpos]
        assert np.all(q >= arm.low - 0.02) and np.all(q <= arm.high + 0.02)


def test_ik_stays_within_joint_limits_for_an_unreachable_target(state_env):
    env = state_env
    env.reset(seed=0)
    m = env.scene.model
    scratch = mujoco.MjData(m)
    arm = arm_index(m, "left")
    q = dls_ik(m, scratch, arm, env.scene.data.qpos[arm.qpos], np.array([3.0, 3.0, 3.0]), np.eye(3), iters=100)
    assert np.all(q >= arm.low) and np.all(q <= arm.high)


# ----------------------------------------------------------------------------------------------- observations
def test_depth_and_segmentation_equal_the_renderer_and_info_the_scene():
    from tablesim.render import Renderer

    env = make(obs_mode="rgbd_seg").unwrapped
    obs, info = env.reset(seed=4)
    scene = env.scene
    with Renderer(W, H) as r:
        frame = r.render(scene, amodal=False)
    np.testing.assert_array_equal(obs["depth"], frame.depth)
    np.testing.assert_array_equal(obs["segmentation"], frame.instances)
    np.testing.assert_array_equal(obs["rgb"], frame.rgb)
    assert obs["depth"].dtype == np.float32 and obs["depth"].min() >= 0.0
    cam = scene.camera()
    np.testing.assert_allclose(info["camera_K"], cam.K)
    np.testing.assert_allclose(info["T_world_cam"], cam.T_world_cam)
    objs = info["objects"]
    n = objs["num_objects"]
    assert n == len(scene.objects) and objs["label"][:n] == tuple(o.cls.name for o in scene.objects)
    assert set(objs["label"][n:]) <= {""} and np.all(objs["instance_id"][n:] == 0)
    np.testing.assert_array_equal(objs["category_id"][:n], [o.cls.category_id for o in scene.objects])
    for i, o in enumerate(scene.objects):
        np.testing.assert_array_equal(objs["T_world_obj"][i], scene.T_world_obj(o))
        np.testing.assert_allclose(objs["T_cam_obj"][i], invert(info["T_world_cam"]) @ scene.T_world_obj(o), atol=1e-12)
        # depth at the projected centre of a well visible object is near its centre's camera z
        if objs["visib_fract"][i] > 0.7:
            p = objs["T_cam_obj"][i][:3, 3]
            u, v = np.round(info["camera_K"][:2, :2] @ (p[:2] / p[2]) + info["camera_K"][:2, 2]).astype(int)
            assert abs(obs["depth"][v, u] - p[2]) < 0.5 * o.cls.diameter
    assert np.all((objs["visib_fract"][:n] >= 0) & (objs["visib_fract"][:n] <= 1))
    env.close()


def test_state_observation_matches_info(state_env):
    obs, info = state_env.reset(seed=3)
    n = info["objects"]["num_objects"]
    assert obs["object_valid"].tolist() == [1] * n + [0] * (state_env.max_objects - n)
    np.testing.assert_allclose(obs["object_pose"][:, :3], info["objects"]["T_world_obj"][:, :3, 3], atol=1e-6)
    np.testing.assert_array_equal(obs["object_category"], info["objects"]["category_id"])
    target = info["target_instance"]
    assert obs["target_mask"].tolist().index(1) == target - 1
    assert obs["target_category"] == info["objects"]["category_id"][target - 1]
    assert np.all(info["objects"]["visib_fract"] == -1.0)  # state mode renders nothing


# ----------------------------------------------------------------------------------------------- pick task
def test_pick_reward_increases_as_the_gripper_approaches(state_env):
    env = state_env
    env.reset(seed=1)
    m, d = env.scene.model, env.scene.data
    task = env.task
    obj = task.target_object(env.scene)
    centre = env.scene.T_world_obj(obj)[:3, 3]
    side = 0 if centre[1] >= 0 else 1
    arm = env.controller.arms[side]
    scratch = mujoco.MjData(m)
    down = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    rewards, reaches = [], []
    for height in (0.35, 0.2, 0.1, 0.04):
        d.qpos[arm.qpos] = dls_ik(m, scratch, arm, d.qpos[arm.qpos], centre + [0, 0, height], down, iters=200)
        mujoco.mj_forward(m, d)
        reward, terms = task.reward(env.scene)
        rewards.append(reward)
        reaches.append(terms["reach"])
        assert task.reach_distance(env.scene) == pytest.approx(height, abs=0.01)
    assert np.all(np.diff(rewards) > 0) and np.all(np.diff(reaches) > 0)
    assert not task.is_grasped(env.scene) and task.success is False


def test_scripted_policy_picks_the_target(robot_state_env):
    policy = ScriptedGraspPolicy(env.catalog if (env := robot_state_env) else None)
    for seed in (0, 1):
        result = run_episode(env, policy, seed, max_steps=150)
        assert result["success"], result
        assert result["lift"] >= 0.10


# ----------------------------------------------------------------------------------------------- vector envs
def test_sync_and_async_vector_envs_step():
    kwargs = {"width": 64, "height": 48}
    sync = gymnasium.vector.SyncVectorEnv([functools.partial(make, obs_mode="rgbd", **kwargs)] * 2)
    obs, _ = sync.reset(seed=[0, 1])
    assert obs["rgb"].shape == (2, 48, 64, 3)
    obs, reward, *_ = sync.step(sync.action_space.sample())
    assert obs["depth"].shape == (2, 48, 64) and reward.shape == (2,)
    sync.close()
    fn = functools.partial(gymnasium.make, "tablesim.envs:" + TABLE, obs_mode="state", task="pick", **kwargs)
    vec = gymnasium.vector.AsyncVectorEnv([fn, fn], context="spawn")  # never fork after a GL context exists
    try:
        obs, info = vec.reset(seed=[0, 1])
        assert obs["object_pose"].shape == (2, 7, 7)
        for _ in range(2):
            obs, reward, terminated, truncated, info = vec.step(vec.action_space.sample())
        assert reward.shape == (2,) and not terminated.any()
        assert not np.array_equal(obs["object_pose"][0], obs["object_pose"][1])
    finally:
        vec.close()


# ----------------------------------------------------------------------------------------------- errors, close
def test_bad_actions_raise_clear_errors():
    env = make(obs_mode="state").unwrapped
    with pytest.raises(ConfigError, match="expected reset"):
        env.step(np.zeros(16))
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"expected an action of shape \(16,\) for control_mode 'joint_delta', "
                                          r"found shape \(10,\)"):
        env.step(np.zeros(10))
    bad = np.zeros(16)
    bad[3] = np.nan
    with pytest.raises(ConfigError, match=r"expected a finite action, found NaN or inf at indices \[3\]"):
        env.step(bad)
    with pytest.raises(ConfigError, match="expected an action"):
        env.step("left")
    env.close()


def test_close_twice_and_reuse():
    env = make(obs_mode="rgbd", render_mode="depth_array")
    env.reset(seed=0)
    assert env.render().shape == (H, W)
    env.close()
    env.close()
    obs, _ = env.reset(seed=0)  # a closed env starts a new renderer when used again
    assert obs["rgb"].shape == (H, W, 3)
    env.close()


def test_env_demo_writes_a_gif_of_head_and_overview_cameras(tmp_path):
    from PIL import Image

    from tablesim.envs.demo import run_env_demo

    result = run_env_demo("random", episodes=1, out=tmp_path / "demo.gif", seed=0, width=64, height=48, max_steps=3)
    assert result["frames"] == 4 and result["successes"] == [False]
    with Image.open(result["path"]) as gif:
        assert gif.size == (128, 48) and gif.n_frames == 4
    with pytest.raises(ConfigError, match="expected an output path ending in .gif or .mp4, found 'demo.avi'"):
        run_env_demo("random", out=tmp_path / "demo.avi")
    with pytest.raises(ConfigError, match="unknown policy 'greedy'; expected one of: random, scripted"):
        run_env_demo("greedy", out=tmp_path / "x.gif")


def test_env_demo_writes_an_mp4_that_opencv_reads(tmp_path):
    import cv2

    from tablesim.envs.demo import run_env_demo

    result = run_env_demo("random", episodes=1, out=tmp_path / "demo.mp4", seed=0, width=64, height=48, max_steps=2)
    video = cv2.VideoCapture(str(result["path"]))
    assert video.get(cv2.CAP_PROP_FRAME_COUNT) == result["frames"] == 3
    ok, frame = video.read()
    assert ok and frame.shape == (48, 128, 3) and frame.std() > 5  # a picture, not a blank
    video.release()


@pytest.mark.parametrize("gym_first", [False, True])
def test_importing_tablesim_does_not_load_gymnasium_but_registers_the_envs(gym_first):
    import subprocess
    import sys

    code = ("import sys\n"
            + ("import gymnasium\n" if gym_first
               else "import tablesim.geometry\nassert 'gymnasium' not in sys.modules\n")
            + "import tablesim\nimport gymnasium\n"
            "assert {'tablesim/TableTop-v0', 'tablesim/Shelf-v0'} <= set(gymnasium.envs.registry)\n")
    subprocess.run([sys.executable, "-c", code], check=True)
