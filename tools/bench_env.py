"""Environment step rate per observation mode against the bare render floor, and the scripted grasp's success.

    python tools/bench_env.py [--steps 30] [--sizes 640x480,160x120] [--pick-episodes 50] [--no-write]

1. floor: ``Renderer.render_rgb`` + ``Renderer.render_ids_depth`` of the head camera on the env's own scene
   (same process, same renderer size), the least any image observation costs;
2. ``TableTopEnv.step`` with random ``joint_delta`` actions for each obs mode (``rgbd`` with and without the
   amodal visibility passes, ``rgbd_seg``, ``state``), reported as steps/s and step time / floor time;
3. with ``--pick-episodes N``: ``ScriptedGraspPolicy`` over N seeded ``pick`` episodes (seeds 0..N-1,
   ``state`` obs, ``ee_delta``), success rate and per-class counts.
Writes the results with the command and machine to docs/benchmarks.md (section "Environment").
"""

from __future__ import annotations

import argparse
import collections
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402

from tablesim.envs.policies import ScriptedGraspPolicy, run_episode  # noqa: E402
from tablesim.envs.tabletop import TableTopEnv  # noqa: E402

from bench_render import command_line, machine, parse_sizes, publish  # noqa: E402

SECTION = "## Environment"
RESETS = 3  # timed resets per row (after one warm-up)
MODES = (("rgbd", True), ("rgbd", False), ("rgbd_seg", True), ("state", False))


def floor_seconds(env: TableTopEnv, reps: int) -> float:
    """Mean seconds of one rgb pass plus one ids+depth pass on ``env``'s current scene."""
    scene, r = env.scene, env.renderer
    g2i = np.zeros(scene.model.ngeom, np.int32)
    g2i[scene.object_geoms] = np.arange(1, len(scene.objects) + 1)
    cam = scene.camera()
    r.render_rgb(scene.model, scene.data, scene.camera_id)  # warm-up
    t0 = time.perf_counter()
    for _ in range(reps):
        r.render_rgb(scene.model, scene.data, scene.camera_id)
        r.render_ids_depth(scene.model, scene.data, scene.camera_id, g2i, cam.near, cam.far)
    return (time.perf_counter() - t0) / reps


def step_seconds(obs_mode: str, visibility: bool, width: int, height: int, steps: int, seed: int) -> dict:
    """Mean seconds per ``step`` and per ``reset`` of one env, and the render floor measured on its scene."""
    env = TableTopEnv(obs_mode=obs_mode, width=width, height=height, visibility=visibility, max_episode_steps=None)
    try:
        env.action_space.seed(seed)
        env.reset(seed=seed + 100)  # warm-up: GL context and render context are made on first use
        t0 = time.perf_counter()
        for k in range(RESETS):
            env.reset(seed=seed + k)
        t_reset = (time.perf_counter() - t0) / RESETS
        env.step(env.action_space.sample())  # warm-up
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(env.action_space.sample())
        t_step = (time.perf_counter() - t0) / steps
        floor = floor_seconds(env, max(5, steps // 3))
    finally:
        env.close()
    return {"step": t_step, "reset": t_reset, "floor": floor}


def pick_rate(episodes: int) -> tuple[float, dict, float]:
    """Success rate of the scripted policy over ``episodes`` seeded episodes, per-class (successes, tries),
    and the mean episode seconds."""
    env = TableTopEnv(obs_mode="state", control_mode="ee_delta", task="pick", max_episode_steps=150)
    policy = ScriptedGraspPolicy(env.catalog)
    per_class: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    wins = 0
    t0 = time.perf_counter()
    try:
        for seed in range(episodes):
            r = run_episode(env, policy, seed)
            wins += r["success"]
            per_class[r["target"]][0] += r["success"]
            per_class[r["target"]][1] += 1
    finally:
        env.close()
    return wins / episodes, dict(per_class), (time.perf_counter() - t0) / episodes


def steps_table(sizes, steps: int) -> str:
    rows = [
        "| size | obs mode | steps / s | ms / step | floor ms (rgb + ids+depth) | step / floor | reset ms |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for w, h in sizes:
        for mode, vis in MODES:
            t = step_seconds(mode, vis, w, h, steps, seed=0)
            name = f"{mode}{' + visibility' if vis else ''}"
            rows.append(
                f"| {w}x{h} | {name} | {1 / t['step']:.1f} | {1e3 * t['step']:.1f} | {1e3 * t['floor']:.1f} | "
                f"{t['step'] / t['floor']:.2f} | {1e3 * t['reset']:.0f} |"
            )
            print(rows[-1], flush=True)
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30, help="timed steps per obs mode and size")
    ap.add_argument("--sizes", default="640x480,160x120")
    ap.add_argument("--pick-episodes", type=int, default=0, help="also run the scripted grasp over N episodes")
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    sizes = parse_sizes(args.sizes)
    cmd = command_line(__file__, argv)
    parts = [
        f"{SECTION}\n\n`{cmd.strip()}` — `TableTopEnv` (preset `thesis`, `joint_delta`, task `observe`, 10 Hz "
        f"control = 50 physics steps of 2 ms), {args.steps} random-action steps per row after one warm-up, "
        f"on {machine()}.\n",
        steps_table(sizes, args.steps),
        "\nThe floor is one colour pass with shadows plus one segmentation pass (ids and depth read together) "
        "of the env's own scene by the env's renderer, timed in the same run. `+ visibility` adds the amodal "
        "passes that give `info[\"objects\"][\"visib_fract\"]` (default on for image modes; "
        "`visibility=False` turns it off). `state` renders nothing: its step is physics, control and ground "
        "truth only. Reset (mean of 3, after a warm-up) recomposes, compiles and settles a new scene and renders it.\n",
    ]
    if args.pick_episodes:
        rate, per_class, sec = pick_rate(args.pick_episodes)
        classes = ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in sorted(per_class.items()))
        parts.append(
            f"Scripted grasp (`ScriptedGraspPolicy`, ground-truth poses from `info`, `ee_delta`, task `pick`, "
            f"`state` obs, at most 150 steps): **{rate:.0%} success over {args.pick_episodes} seeded episodes** "
            f"(seeds 0..{args.pick_episodes - 1}; by target class: {classes}; "
            f"{statistics.fmean([sec]):.2f} s per episode).\n"
        )
    text = "\n".join(parts)
    return publish(text, not args.no_write)


if __name__ == "__main__":
    sys.exit(main())
