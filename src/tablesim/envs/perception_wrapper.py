"""``PerceptionWrapper``: run a perception :class:`~tablesim.perception.pipeline.Pipeline` on every observation of
a ``TableTopEnv`` (``obs_mode`` ``rgbd`` or ``rgbd_seg``), and let ground-truth policies act on what it perceives.

On ``reset`` the wrapper runs ``pipeline.initialize``, on each ``step`` ``pipeline.update`` with
``dt = env.control_dt``, on the observation's ``rgb`` and ``depth`` with the env's camera (and, for segmenters
that read the ground truth, the env's rendered instance masks). It adds to the observation:

- ``estimated_poses`` (max_objects, 7) float32: world position (m, clipped like ``object_pose``) + quaternion
  (w, x, y, z), one row per estimate in track-id order; rows past the estimates are (0, 0, 0, 1, 0, 0, 0);
- ``estimated_valid`` (max_objects,) uint8: 1 where the row's estimate is not lost (lost rows keep their last
  pose and category, with valid 0);
- ``estimated_category`` (max_objects,) int64: the row's category id (0 = no estimate).

``info["perception"]``: ``estimates`` (tuple of ``Estimate``), ``timings`` (``StageTimes``, s per stage),
``reinitialized`` (this step), ``reinitialized_total``, ``new_tracks``, ``frame_ok``, ``detected``.

:func:`perceived_info` turns an ``info`` into one whose ``objects`` poses are the perceived ones, so
``ScriptedGraspPolicy`` (which reads only ``info``) grasps from perception; :class:`PerceivedPolicy` wraps a
policy that way.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tablesim.errors import ConfigError
from tablesim.geometry import invert, mat_to_quat, quat_to_mat
from tablesim.perception.pipeline import Pipeline, truth_of
from tablesim.perception.types import Observation

POSITION_BOUND = 3.0  # m, as TableTopEnv's object_pose: |x|, |y| <= 3, -1 <= z <= 3
IMAGE_MODES = ("rgbd", "rgbd_seg")


class PerceptionWrapper(gym.Wrapper):
    """Adds perceived object poses to a ``TableTopEnv``'s observations (see the module docstring).

    ``pipeline``: a ``Pipeline`` (default: ``Pipeline("gt", None, "mesh", "particle")``); ``max_objects``: rows of
    the estimate arrays (default the env's ``max_objects``); ``seed``: seeds the pipeline's generator on resets
    without a seed (a seeded reset reseeds it from that seed, so seeded episodes repeat exactly)."""

    def __init__(self, env: gym.Env, pipeline=None, max_objects: int | None = None, seed: int = 0):
        super().__init__(env)
        base = env.unwrapped
        mode = getattr(base, "obs_mode", None)
        if mode not in IMAGE_MODES:
            raise ConfigError(f"the perception wrapper needs an image obs_mode ({', '.join(IMAGE_MODES)}), "
                              f"found {mode!r}")
        if pipeline is None:

            pipeline = Pipeline("gt", None, "mesh", "particle")
        self.pipeline = pipeline
        self.max_objects = int(max_objects if max_objects is not None else base.max_objects)
        if self.max_objects < 1:
            raise ConfigError(f"expected max_objects >= 1, found {self.max_objects}")
        self.dt = float(base.control_dt)
        self._seeds = np.random.SeedSequence(seed)
        n, K = self.max_objects, int(base.num_categories)
        lo = np.tile(np.array([-POSITION_BOUND, -POSITION_BOUND, -1.0, -1, -1, -1, -1], np.float32), (n, 1))
        hi = np.tile(np.array([POSITION_BOUND, POSITION_BOUND, POSITION_BOUND, 1, 1, 1, 1], np.float32), (n, 1))
        obs_spaces = dict(env.observation_space.spaces)
        obs_spaces["estimated_poses"] = spaces.Box(lo, hi, dtype=np.float32)
        obs_spaces["estimated_valid"] = spaces.Box(0, 1, (n,), np.uint8)
        obs_spaces["estimated_category"] = spaces.Box(0, K, (n,), np.int64)
        self.observation_space = spaces.Dict(obs_spaces)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._seeds = np.random.SeedSequence(seed)
        rng = np.random.default_rng(self._seeds.spawn(1)[0])
        estimates = self.pipeline.initialize(self._frame(obs), rng=rng)
        return self._augment(obs, info, estimates)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        estimates = self.pipeline.update(self._frame(obs), dt=self.dt)
        obs, info = self._augment(obs, info, estimates)
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ helpers
    def _frame(self, obs: dict):
        """The observation as a pipeline frame: its rgb and depth, the env's camera and rendered ground truth."""

        base = self.env.unwrapped
        rendered = getattr(base, "frame", None)
        camera = rendered.camera if rendered is not None else base.scene.camera()
        truth = truth_of(rendered) if rendered is not None else None
        return Observation(obs.get("rgb"), obs.get("depth"), camera, truth)

    def _augment(self, obs: dict, info: dict, estimates) -> tuple[dict, dict]:
        n = self.max_objects
        pose = np.zeros((n, 7), np.float32)
        pose[:, 3] = 1.0
        valid, cat = np.zeros(n, np.uint8), np.zeros(n, np.int64)
        space = self.observation_space["estimated_poses"]
        for i, e in enumerate(sorted(estimates, key=lambda e: e.track_id)[:n]):
            T = e.T_world_obj
            row = np.concatenate([T[:3, 3], mat_to_quat(T[:3, :3])]).astype(np.float32)
            pose[i] = np.clip(row, space.low[i], space.high[i])
            valid[i], cat[i] = e.status != "lost", e.category_id
        obs = {**obs, "estimated_poses": pose, "estimated_valid": valid, "estimated_category": cat}
        last = self.pipeline.last_info
        info = {**info, "perception": {"estimates": tuple(estimates), **last}}
        return obs, info


def _perceived_poses(info: dict, obs: dict | None) -> list[tuple[int, np.ndarray]]:
    """(category id, T_world_obj 4x4) of every valid estimate: from ``info["perception"]`` when there, else from
    the observation's ``estimated_*`` arrays."""
    est = info.get("perception", {}).get("estimates")
    if est is not None:
        return [(int(e.category_id), np.asarray(e.T_world_obj, float)) for e in est if e.status != "lost"]
    if obs is None or "estimated_poses" not in obs:
        raise ConfigError("expected perceived poses in info['perception'] or obs['estimated_poses'] (run the env "
                          "inside a PerceptionWrapper), found neither")
    out = []
    for row, ok, c in zip(obs["estimated_poses"], obs["estimated_valid"], obs["estimated_category"]):
        if ok:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = quat_to_mat(row[3:]), row[:3]
            out.append((int(c), T))
    return out


def perceived_info(info: dict, obs: dict | None = None) -> dict:
    """A copy of ``info`` whose ``objects["T_world_obj"]`` / ``["T_cam_obj"]`` rows are the perceived poses.

    Each true instance gets the valid estimate of its category nearest to it (greedy, nearest pairs first, each
    estimate used once); the truth only names which perceived object is which. Instances no estimate matches
    get a zero pose (as padding rows have); ``objects["perceived"]`` (N,) bool says which rows were matched."""
    objs = info["objects"]
    n = int(objs["num_objects"])
    T_true = np.asarray(objs["T_world_obj"], float)
    perceived = _perceived_poses(info, obs)
    pairs = sorted((float(np.linalg.norm(T[:3, 3] - T_true[i, :3, 3])), i, j)
                   for i in range(n) for j, (c, T) in enumerate(perceived) if c == int(objs["category_id"][i]))
    T_world = np.zeros_like(T_true)
    matched, used = np.zeros(len(T_true), bool), set()
    for _, i, j in pairs:
        if not matched[i] and j not in used:
            T_world[i], matched[i] = perceived[j][1], True
            used.add(j)
    T_cam = np.zeros_like(T_world)
    if matched.any():
        T_cam_world = invert(np.asarray(info["T_world_cam"], float))
        T_cam[matched] = T_cam_world @ T_world[matched]
    return {**info, "objects": {**objs, "T_world_obj": T_world, "T_cam_obj": T_cam, "perceived": matched}}


class PerceivedPolicy:
    """Runs ``policy(obs, info)`` on :func:`perceived_info` instead of the ground truth (e.g. ScriptedGraspPolicy
    inside a ``PerceptionWrapper``)."""

    def __init__(self, policy):
        self.policy = policy

    def reset(self) -> None:
        self.policy.reset()

    def __call__(self, obs: dict, info: dict):
        return self.policy(obs, perceived_info(info, obs))
