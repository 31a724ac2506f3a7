"""``tablesim env-demo``: run a policy in ``tablesim/TableTop-v0`` and write a GIF of the head camera beside an
overview camera.

    run_env_demo("scripted", episodes=1, out="demo.gif", seed=0)

The head camera image is the env's own ``rgb`` observation; the overview is MuJoCo's renderer with a free
camera looking at the robot and table from the front-right. Frames are written with Pillow (``.gif``) or
imageio-ffmpeg (``.mp4``, the ``video`` extra: ``pip install 'tablesim[video]'``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tablesim.errors import ConfigError, unknown
from tablesim.viz import check_video_path, write_video

POLICIES = ("random", "scripted")
OVERVIEW = {"lookat": (0.55, 0.0, 0.85), "distance": 2.3, "azimuth": 200.0, "elevation": -28.0}


def _overview_camera():
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = OVERVIEW["lookat"]
    cam.distance, cam.azimuth, cam.elevation = OVERVIEW["distance"], OVERVIEW["azimuth"], OVERVIEW["elevation"]
    return cam


def make_demo_env(width: int = 320, height: int = 240, max_steps: int = 100, preset: str = "thesis",
                  robot: str | None = None):
    """The demo's env: a ``pick`` task with ``ee_delta`` control, rgbd observations, no visibility passes
    (``robot``: None = the preset's, or ``baxter`` | ``baxter_mesh``)."""
    from tablesim.envs.tabletop import TableTopEnv

    return TableTopEnv(preset=preset, obs_mode="rgbd", control_mode="ee_delta", task="pick", width=width,
                       height=height, max_episode_steps=max_steps, visibility=False, robot=robot)


def make_policy(policy: str, env, seed: int):
    """``scripted`` (``ScriptedGraspPolicy`` on the env's catalog) or ``random`` (seeded) for a demo env."""
    from tablesim.envs.policies import RandomPolicy, ScriptedGraspPolicy

    if policy not in POLICIES:
        raise unknown("policy", policy, POLICIES)

    if policy == "scripted":
        return ScriptedGraspPolicy(env.catalog)
    return RandomPolicy(env.action_space, seed)


def record_episode(env, policy, seed: int, max_steps: int, on_step=None, first_step: int = 0
                   ) -> tuple[list[np.ndarray], dict]:
    """Frames (H, 2W, 3) uint8 (head camera | overview) of one episode and its last info (``env`` may be a
    wrapper, e.g. ``McapRecordWrapper``). ``on_step(step, env, info, reward)``, when given, sees every
    observation (the reset one with reward 0), ``step`` counted from ``first_step``, ``env`` unwrapped:
    ``env.frame`` is the head camera's rendered :class:`~tablesim.frame.Frame`."""
    import mujoco

    obs, info = env.reset(seed=seed)
    policy.reset()
    scene = env.unwrapped.scene
    H, W = obs["rgb"].shape[:2]
    overview = mujoco.Renderer(scene.model, H, W)
    cam = _overview_camera()
    frames, reward = [], 0.0
    try:
        for step in range(max_steps + 1):
            overview.update_scene(scene.data, camera=cam)
            frames.append(np.concatenate([obs["rgb"], overview.render()], axis=1))
            if on_step is not None:
                on_step(first_step + step, env.unwrapped, info, reward)
            if step == max_steps:
                break
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            if terminated or truncated:
                overview.update_scene(scene.data, camera=cam)
                frames.append(np.concatenate([obs["rgb"], overview.render()], axis=1))
                if on_step is not None:
                    on_step(first_step + step + 1, env.unwrapped, info, reward)
                break
    finally:
        overview.close()
    return frames, info


def run_env_demo(
    policy: str = "scripted",
    episodes: int = 1,
    out: str | Path = "demo.gif",
    seed: int = 0,
    width: int = 320,
    height: int = 240,
    max_steps: int = 100,
    preset: str = "thesis",
    on_step=None,
    record: str | Path | None = None,
    record_points: bool = False,
    robot: str | None = None,
) -> dict:
    """Run ``episodes`` of ``policy`` (``random`` | ``scripted``) in a ``pick`` env with ``ee_delta`` control
    from seeds ``seed, seed + 1, ...`` and write them, one after the other, to the GIF or MP4 ``out``; ``on_step`` as
    in :func:`record_episode` (steps counted on across episodes, one per GIF frame); with ``record`` also every
    step to that MCAP file (ROS 2 messages, :mod:`tablesim.ros.mcap`; ``record_points``: with point clouds);
    ``robot`` as in :class:`~tablesim.envs.tabletop.TableTopEnv`.

    Returns ``{"path": Path, "frames": int, "successes": [bool, ...], "record": path or None}``."""
    if policy not in POLICIES:
        raise unknown("policy", policy, POLICIES)
    out = check_video_path(out)
    if episodes < 1:
        raise ConfigError(f"expected episodes >= 1, found {episodes}")
    env = make_demo_env(width, height, max_steps, preset, robot)
    run = env
    frames, successes = [], []
    try:
        if record is not None:
            from tablesim.ros.mcap import McapRecordWrapper

            run = McapRecordWrapper(env, record, points=record_points)
        pol = make_policy(policy, env, seed)
        for k in range(episodes):
            ep, info = record_episode(run, pol, seed + k, max_steps, on_step, len(frames))
            frames += ep
            successes.append(bool(info.get("success", False)))
    finally:
        run.close()
    write_video(out, frames, env.metadata["render_fps"])
    return {"path": out, "frames": len(frames), "successes": successes,
            "record": None if record is None else Path(record)}
