"""``TableTopEnv``: the tablesim scenes behind Gymnasium's ``reset`` / ``step`` (ids ``tablesim/TableTop-v0``,
``tablesim/Shelf-v0``).

Each ``reset`` recomposes a scene from the preset (``tablesim.scene.sample_scene``) with a generator derived
from ``self.np_random``, lets it settle and puts the arms in the ``ready`` pose (``arm_start``: grippers down
beside the workspace, out of the camera's way), the ``home`` keyframe or random poses (dataset style).
Each ``step`` is ``controller.apply`` -> ``control_dt / 0.002`` physics steps -> ``task.after_step`` ->
observation (rendered with one ``tablesim.render.Renderer`` owned by the env).

Observation (``spaces.Dict``):
- ``joints`` (30,) float32: arm joint positions (rad, left s0..w2 then right), arm joint velocities (rad/s,
  clipped to +-``MAX_JOINT_SPEED``), gripper finger openings (m, left, right; 0 closed .. 0.045 open).
- ``rgbd`` / ``rgbd_seg``: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 planar z in metres, 0 = no
  measurement, bounds [0, far]; with ``rgbd_seg`` also ``segmentation`` (H, W) int32 instance ids
  (0 = background, 1..n as in ``info["objects"]``).
- ``state`` (no images): ``object_pose`` (max_objects, 7) float32 = world position (m) + quaternion
  (w, x, y, z) (with ``flat_pose``: one (7 max_objects,) vector), ``object_valid`` (max_objects,) uint8,
  ``object_category`` (max_objects,) int64 (0 = none).
- ``pointcloud``: ``points`` (num_points, 3) float32 m in the ``point_frame`` (world | OpenCV camera),
  ``points_rgb`` (num_points, 3) uint8, ``points_instance`` (num_points,) int32, drawn from the pixels with
  depth each step by a generator seeded from the episode's (``tablesim.envs.observations.sample_points``).
- ``image_channels`` (image modes): None = the shapes above; ``"last"`` = depth and segmentation (H, W, 1);
  ``"first"`` = rgb (3, H, W), depth and segmentation (1, H, W) (what Stable-Baselines3's CNN takes).
- The ``pick`` task adds ``target_category`` (Discrete(K + 1)) and, with ``state``, ``target_mask``.

Info: ``camera_K`` (3, 3), ``T_world_cam`` (4, 4, OpenCV camera frame), ``T_world_grip`` (2, 4, 4) grip-site
poses (left, right), ``objects`` = dict of per-object arrays ordered by instance id (``instance_id``,
``label``, ``category_id``, ``T_world_obj`` (N, 4, 4), ``T_cam_obj`` (N, 4, 4), ``visib_fract`` (N,): BOP's
visible fraction from amodal masks when ``visibility`` is on, else -1 = not computed), padded to
N = ``max_objects`` rows after the first ``num_objects`` (instance id 0, zero poses), plus the task's
info (``pick``: ``target_instance``, ``reward_terms``, ``is_grasped``, ``lift``, ``success``).
"""

from __future__ import annotations

import functools

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from tablesim.envs import observations
from tablesim.envs.controllers import GRIPPER_OPEN, LIMIT_MARGIN, SIDES, arm_index, make_controller, ready_pose
from tablesim.envs.tasks import make_task
from tablesim.errors import ConfigError, unknown
from tablesim.geometry import make_pose, mat_to_quat
from tablesim.presets import load_preset
from tablesim.scene import base_model, sample_scene
from tablesim.seeding import stream

OBS_MODES = ("rgbd", "rgbd_seg", "state", "pointcloud")
RENDER_MODES = ("rgb_array", "depth_array")
ARM_STARTS = ("ready", "home", "random")
MAX_SCENE_DRAWS = 20  # scenes drawn at reset until the task accepts one (then the last is used)
PHYSICS_DT = 0.002  # s, the scenes' timestep
MAX_JOINT_SPEED = 10.0  # rad/s, bound of the joint velocity observation
JOINT_RANGE_SLACK = 0.05  # rad added to the joint ranges for the observation bounds (soft limits)
POSITION_BOUND = 3.0  # m: object positions are clipped to |x|, |y| <= 3, -1 <= z <= 3


class TableTopEnv(gym.Env):
    """The Baxter-like robot at a table (``preset="thesis"``) or shelf (``preset="shelf"``), seen by its head
    RGB-D camera. See the module docstring for observations and info, ``tablesim.envs.controllers`` for
    actions and ``tablesim.envs.tasks`` for rewards.

    Parameters
    ----------
    preset : preset name or YAML path (``tablesim.presets.load_preset``)
    num_objects : objects per scene (the preset's ``exact`` rule applies); None = the preset's
    obs_mode : ``rgbd`` | ``rgbd_seg`` | ``state``
    control_mode : ``joint_delta`` | ``ee_delta``
    task : ``observe`` | ``pick``; ``task_kwargs`` set its fields (e.g. ``{"lift_height": 0.05}``)
    width, height : image size in pixels; fy : focal length in px (None = the preset's, scaled to ``height``)
    control_freq : control steps per second (physics runs at 2 ms)
    render_mode : ``rgb_array`` | ``depth_array`` | None
    max_episode_steps : truncate after this many steps (None = never)
    arm_start : ``ready`` (grippers down beside the workspace, well-conditioned for ``ee_delta``) | ``home``
        (the keyframe: arms stretched, a kinematic singularity for top-down Cartesian steps) | ``random``
    visibility : compute ``visib_fract`` (amodal passes); None = on for image modes, off for ``state``
    controller_kwargs : options of the controller (e.g. ``{"step": 0.1}`` or ``{"pos_step": 0.01}``)
    num_points, point_frame : ``pointcloud`` mode: points per observation, ``world`` | ``camera`` frame
    image_channels : None | ``last`` | ``first``: a channel axis on depth/segmentation (see the module docs)
    flat_pose : ``state`` mode: ``object_pose`` as one flat vector
    robot : ``baxter`` (primitives) | ``baxter_mesh`` (Rethink's meshes from robosuite's package files, the
        ``baxter`` extra; same joints, actuators, camera and collision shapes: ``tablesim.robots``); None = the
        preset's (``baxter`` unless its YAML says ``robot:``)

    ``config`` holds the constructor's arguments (what ``RecordEpisodes`` writes, to make the env again).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(
        self,
        preset: str = "thesis",
        num_objects: int | None = None,
        obs_mode: str = "rgbd",
        control_mode: str = "joint_delta",
        task: str = "observe",
        width: int = 640,
        height: int = 480,
        fy: float | None = None,
        control_freq: float = 10.0,
        render_mode: str | None = None,
        max_episode_steps: int | None = 200,
        arm_start: str = "ready",
        visibility: bool | None = None,
        task_kwargs: dict | None = None,
        controller_kwargs: dict | None = None,
        num_points: int = 4096,
        point_frame: str = "world",
        image_channels: str | None = None,
        flat_pose: bool = False,
        robot: str | None = None,
    ):
        self.config = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        if obs_mode not in OBS_MODES:
            raise unknown("obs_mode", obs_mode, OBS_MODES)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise unknown("render_mode", render_mode, RENDER_MODES)
        if not control_freq > 0 or PHYSICS_DT * round(1.0 / (control_freq * PHYSICS_DT)) <= 0:
            raise ConfigError(f"expected control_freq in (0, {1 / PHYSICS_DT:.0f}] Hz, found {control_freq!r}")
        if arm_start not in ARM_STARTS:
            raise unknown("arm_start", arm_start, ARM_STARTS)
        self.obs_mode, self.render_mode, self.arm_start = obs_mode, render_mode, arm_start
        if point_frame not in observations.POINT_FRAMES:
            raise unknown("point_frame", point_frame, observations.POINT_FRAMES)
        self.num_points, self.point_frame = observations.check_num_points(num_points), point_frame
        self.image_channels = observations.check_image_channels(image_channels)
        self.flat_pose = bool(flat_pose)
        self._points_rng = None
        self.preset = self._make_preset(preset, num_objects, int(width), int(height), fy, arm_start == "random", robot)
        self.n_substeps = max(1, round(1.0 / (control_freq * PHYSICS_DT)))
        self.control_dt = self.n_substeps * PHYSICS_DT
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.control_dt}
        self.max_episode_steps = max_episode_steps
        self.visibility = obs_mode != "state" if visibility is None else bool(visibility)
        self.controller = make_controller(control_mode, **(controller_kwargs or {}))
        self.task = make_task(task, **(task_kwargs or {}))
        self.catalog = self.preset.object_catalog()  # the preset's catalog: (default) the built-in one
        self.max_objects = self.preset.num_objects
        self.num_categories = max(self.catalog.category_ids)
        self.action_space = spaces.Box(-1.0, 1.0, (self.controller.action_dim,), np.float32)
        self.observation_space = self._observation_space()
        self.scene = None
        self.frame = None
        self._renderer = None
        self._steps = 0

    # ------------------------------------------------------------------ configuration
    @staticmethod
    def _make_preset(name, num_objects, width, height, fy, random_arms, robot):
        if fy is None:
            fy = load_preset(name).camera.scaled(width, height).fy
        overrides = {"random_arms": bool(random_arms)}
        if robot is not None:
            overrides["robot"] = robot
        if num_objects is not None:
            overrides["num_objects"] = int(num_objects)
        camera = {"width": width, "height": height, "fy": float(fy)}
        return load_preset(name, camera=camera, **overrides)

    def _observation_space(self) -> spaces.Dict:
        H, W = self.preset.intrinsics().shape
        n, K = self.max_objects, self.num_categories
        obs: dict[str, spaces.Space] = {"joints": self._joint_space()}
        if self.obs_mode == "state":
            lo = np.tile(np.array([-POSITION_BOUND, -POSITION_BOUND, -1.0, -1, -1, -1, -1], np.float32), (n, 1))
            hi = np.tile(np.array([POSITION_BOUND, POSITION_BOUND, POSITION_BOUND, 1, 1, 1, 1], np.float32), (n, 1))
            if self.flat_pose:
                lo, hi = observations.flat_pose(lo), observations.flat_pose(hi)
            obs["object_pose"] = spaces.Box(lo, hi, dtype=np.float32)
            obs["object_valid"] = spaces.Box(0, 1, (n,), np.uint8)
            obs["object_category"] = spaces.Box(0, K, (n,), np.int64)
        elif self.obs_mode == "pointcloud":
            b = observations.points_bound(self.preset.camera.far, POSITION_BOUND, self.point_frame)
            N = self.num_points
            obs["points"] = spaces.Box(-b, b, (N, 3), np.float32)
            obs["points_rgb"] = spaces.Box(0, 255, (N, 3), np.uint8)
            obs["points_instance"] = spaces.Box(0, n, (N,), np.int32)
        else:
            shape = functools.partial(observations.channel_shape, hw=(H, W), channels=self.image_channels)
            obs["rgb"] = spaces.Box(0, 255, shape("rgb"), np.uint8)
            obs["depth"] = spaces.Box(0.0, self.preset.camera.far, shape("depth"), np.float32)
            if self.obs_mode == "rgbd_seg":
                obs["segmentation"] = spaces.Box(0, n, shape("segmentation"), np.int32)
        obs.update(self.task.observation_space(n, K, self.obs_mode == "state"))
        return spaces.Dict(obs)

    def _joint_space(self) -> spaces.Box:
        base = base_model(self.preset.scene, self.preset.robot)
        arms = [arm_index(base, s) for s in SIDES]
        slack = JOINT_RANGE_SLACK + LIMIT_MARGIN
        lo = np.concatenate([a.low - slack for a in arms] + [np.full(14, -MAX_JOINT_SPEED), [0.0, 0.0]])
        hi = np.concatenate([a.high + slack for a in arms] + [np.full(14, MAX_JOINT_SPEED), [GRIPPER_OPEN + 0.005] * 2])
        return spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scene_seed = int(self.np_random.integers(2**63))
        scene_rng = np.random.default_rng(scene_seed)
        if self.obs_mode == "pointcloud":
            self._points_rng = stream(scene_seed, purpose="env_points")
        for _ in range(MAX_SCENE_DRAWS):  # the task may need something in the scene (pick: a graspable object)
            self.scene = sample_scene(self.preset, scene_rng, self.catalog)
            if self.task.accepts(self.scene):
                break
        if self.arm_start == "ready":
            self._put_arms_ready()
        self.controller.reset(self.scene.model, self.scene.data)
        self.task.reset(self.scene, self.np_random)
        mujoco.mj_forward(self.scene.model, self.scene.data)
        self._steps = 0
        return self._observe(), self._info()

    def step(self, action):
        if self.scene is None:
            raise ConfigError("expected reset() before step(), found no episode started")
        action = self._check_action(action)
        model, data = self.scene.model, self.scene.data
        self.controller.apply(model, data, action)
        mujoco.mj_step(model, data, nstep=self.n_substeps)
        mujoco.mj_forward(model, data)  # contacts and site poses at the new state, for the task and info
        self.task.after_step(self.scene)
        self._steps += 1
        obs = self._observe()
        reward, _ = self.task.reward(self.scene)
        terminated = self.task.terminated()
        truncated = self.max_episode_steps is not None and self._steps >= self.max_episode_steps
        return obs, reward, terminated, truncated, self._info()

    def render(self):
        """The head camera's rgb (H, W, 3) uint8 (``rgb_array``) or depth (H, W) float32 m (``depth_array``)."""
        if self.render_mode is None or self.scene is None:
            return None
        if self.frame is None:
            self.frame = self.renderer.render(self.scene, amodal=False)
        return (self.frame.rgb if self.render_mode == "rgb_array" else self.frame.depth).copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.frame = None

    # ------------------------------------------------------------------ helpers
    def _put_arms_ready(self) -> None:
        """Arm joints and their position targets to the ``ready`` pose (objects untouched: the arms stay
        high above the boards)."""
        m, d = self.scene.model, self.scene.data
        for side, q in zip(SIDES, _ready_poses(self.preset.scene, self.preset.robot)):
            arm = arm_index(m, side)
            d.qpos[arm.qpos], d.ctrl[arm.act] = q, q
            d.qvel[arm.dof] = 0.0

    @property
    def renderer(self):
        """The env's one ``Renderer`` (created on first use; recreated only when the image size changes)."""
        from tablesim.render import Renderer

        intr = self.preset.intrinsics()
        if self._renderer is not None and (self._renderer.width, self._renderer.height) != (intr.width, intr.height):
            self._renderer.close()
            self._renderer = None
        if self._renderer is None:
            self._renderer = Renderer(intr.width, intr.height)
        return self._renderer

    def _check_action(self, action) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"expected an action of {self.action_space.shape} floats, found {action!r}") from exc
        if a.shape != self.action_space.shape:
            raise ConfigError(
                f"expected an action of shape {self.action_space.shape} for control_mode "
                f"{self.controller.name!r}, found shape {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ConfigError(f"expected a finite action, found NaN or inf at indices {bad}")
        return np.clip(a, -1.0, 1.0)

    def _observe(self) -> dict:
        obs = {"joints": self._joints()}
        self.frame = None
        if self.obs_mode == "state":
            obs.update(self._object_state())
            if self.flat_pose:
                obs["object_pose"] = observations.flat_pose(obs["object_pose"])
            if self.visibility:
                self.frame = self.renderer.render(self.scene, amodal=True)
        elif self.obs_mode == "pointcloud":
            self.frame = self.renderer.render(self.scene, amodal=self.visibility)
            obs.update(self._points())
        else:
            self.frame = self.renderer.render(self.scene, amodal=self.visibility)
            layout = functools.partial(observations.with_channels, channels=self.image_channels)
            obs["rgb"] = layout("rgb", self.frame.rgb.copy())
            obs["depth"] = layout("depth", self.frame.depth.copy())
            if self.obs_mode == "rgbd_seg":
                obs["segmentation"] = layout("segmentation", self.frame.instances.copy())
        obs.update(self.task.observation(self.scene, self.max_objects, self.obs_mode == "state"))
        return obs

    def _points(self) -> dict:
        pts = observations.sample_points(self.frame, self.num_points, self._points_rng, self.point_frame)
        space = self.observation_space["points"]
        pts["points"] = np.clip(pts["points"], space.low, space.high)
        return pts

    def _joints(self) -> np.ndarray:
        d = self.scene.data
        arms = self.controller.arms
        q = np.concatenate([d.qpos[a.qpos] for a in arms])
        qd = np.clip(np.concatenate([d.qvel[a.dof] for a in arms]), -MAX_JOINT_SPEED, MAX_JOINT_SPEED)
        grip = np.array([d.qpos[a.finger_qpos] for a in arms])
        space = self.observation_space["joints"]
        return np.clip(np.concatenate([q, qd, grip]).astype(np.float32), space.low, space.high)

    def _object_state(self) -> dict:
        n = self.max_objects
        pose = np.zeros((n, 7), np.float32)
        pose[:, 3] = 1.0
        valid, cat = np.zeros(n, np.uint8), np.zeros(n, np.int64)
        for i, o in enumerate(self.scene.objects):
            T = self.scene.T_world_obj(o)
            p = np.clip(T[:3, 3], [-POSITION_BOUND, -POSITION_BOUND, -1.0], POSITION_BOUND)
            pose[i] = np.concatenate([p, mat_to_quat(T[:3, :3])])
            valid[i], cat[i] = 1, o.cls.category_id
        return {"object_pose": pose, "object_valid": valid, "object_category": cat}

    def _info(self) -> dict:
        cam = self.scene.camera()
        d = self.scene.data
        grips = [make_pose(d.site_xmat[a.site].reshape(3, 3), d.site_xpos[a.site]) for a in self.controller.arms]
        info = {
            "camera_K": cam.K,
            "T_world_cam": cam.T_world_cam.copy(),
            "T_world_grip": np.stack(grips),
            "objects": self._objects_info(cam),
        }
        info.update(self.task.info(self.scene))
        return info

    def _objects_info(self, cam) -> dict:
        """Per-object ground truth, padded to ``max_objects`` rows (so vector envs can stack it): rows past
        ``num_objects`` have instance id 0, label "", zero poses and visible fraction -1."""
        objs, n = self.scene.objects, self.max_objects
        T_world = np.zeros((n, 4, 4))
        T_world[: len(objs)] = [self.scene.T_world_obj(o) for o in objs]
        T_cam = np.zeros((n, 4, 4))
        T_cam[: len(objs)] = cam.T_cam_world @ T_world[: len(objs)]
        visib = np.full(n, -1.0)
        if self.frame is not None and self.visibility:
            visib[: len(objs)] = [s.visib_fract for s in self.frame.objects]
        ids, cats = np.zeros(n, np.int64), np.zeros(n, np.int64)
        ids[: len(objs)] = [o.instance_id for o in objs]
        cats[: len(objs)] = [o.cls.category_id for o in objs]
        labels = tuple(o.cls.name for o in objs) + ("",) * (n - len(objs))
        return {
            "num_objects": len(objs),
            "instance_id": ids,
            "label": labels,
            "category_id": cats,
            "T_world_obj": T_world,
            "T_cam_obj": T_cam,
            "visib_fract": visib,
        }


@functools.lru_cache(maxsize=4)
def _ready_poses(scene: str, robot: str) -> tuple[np.ndarray, np.ndarray]:
    """``ready`` joint poses (7,) of the left and right arm for a base scene (robot only, no objects)."""
    model = base_model(scene, robot)
    return tuple(ready_pose(model, side) for side in SIDES)
