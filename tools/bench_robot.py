"""Env step and reset time with the mesh Baxter (``robot="baxter_mesh"``) against the primitive one, in one run.

    python tools/bench_robot.py [--steps 20] [--sizes 320x240] [--modes rgbd,state] [--rounds 2] [--no-write]

For each size and obs mode, ``TableTopEnv`` (preset ``thesis``, ``joint_delta``, task ``observe``) is timed on both
robots in alternating rounds (primitive, mesh, primitive, mesh, ...: a busy machine's drift hits both alike):
``--steps`` random-action steps after one warm-up step, and 2 resets after a warm-up reset. Reported: the mean ms
over the rounds per robot and the ratio mesh / primitive. Needs robosuite's files (``pip install --no-deps
robosuite==1.5.2``). Writes the table with the command and machine to docs/benchmarks.md (section "Mesh robot").
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tablesim.envs.tabletop import TableTopEnv  # noqa: E402

from bench_render import command_line, machine, parse_sizes, publish  # noqa: E402

SECTION = "## Mesh robot (baxter_mesh)"
ROBOTS = ("baxter", "baxter_mesh")
RESETS = 2


def seconds(robot: str, obs_mode: str, width: int, height: int, steps: int, seed: int) -> tuple[float, float]:
    """Mean seconds per ``step`` and per ``reset`` of one env with ``robot``."""
    env = TableTopEnv(robot=robot, obs_mode=obs_mode, width=width, height=height, max_episode_steps=None)
    try:
        env.action_space.seed(seed)
        env.reset(seed=seed + 100)  # warm-up: GL and render contexts, the mesh files' first decode
        t0 = time.perf_counter()
        for k in range(RESETS):
            env.reset(seed=seed + k)
        t_reset = (time.perf_counter() - t0) / RESETS
        env.step(env.action_space.sample())
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(env.action_space.sample())
        return (time.perf_counter() - t0) / steps, t_reset
    finally:
        env.close()


def table(sizes, modes, steps: int, rounds: int) -> str:
    rows = ["| size | obs mode | primitive ms / step | mesh ms / step | step ratio | primitive ms / reset | "
            "mesh ms / reset | reset ratio |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for w, h in sizes:
        for mode in modes:
            t = {r: [] for r in ROBOTS}
            for _ in range(rounds):
                for r in ROBOTS:
                    t[r].append(seconds(r, mode, w, h, steps, seed=0))
            step = {r: statistics.fmean(s for s, _ in t[r]) for r in ROBOTS}
            reset = {r: statistics.fmean(x for _, x in t[r]) for r in ROBOTS}
            rows.append(f"| {w}x{h} | {mode} | {1e3 * step['baxter']:.0f} | {1e3 * step['baxter_mesh']:.0f} | "
                        f"**{step['baxter_mesh'] / step['baxter']:.2f}** | {1e3 * reset['baxter']:.0f} | "
                        f"{1e3 * reset['baxter_mesh']:.0f} | {reset['baxter_mesh'] / reset['baxter']:.2f} |")
            print(rows[-1], flush=True)
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20, help="timed steps per env")
    ap.add_argument("--sizes", default="320x240")
    ap.add_argument("--modes", default="rgbd,state")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds per robot")
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    sizes = parse_sizes(args.sizes)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    cmd = command_line(__file__, argv)
    text = "\n".join([
        f"{SECTION}\n\n`{cmd.strip()}` — `TableTopEnv(robot=...)` (preset `thesis`, `joint_delta`, task `observe`, "
        f"image modes with the default amodal visibility passes), {args.steps} random-action steps and {RESETS} "
        f"resets per env after a warm-up, robots alternating over {args.rounds} rounds (means), one run, on "
        f"{machine()}.\n",
        table(sizes, modes, args.steps, args.rounds),
        "\nThe mesh robot draws robosuite's Rethink meshes (56 mesh geoms, about 460k triangles with both "
        "grippers and the pedestal) where the primitive robot draws 61 primitive shapes; its physics is the "
        "primitive robot's (same bodies, joints and collision shapes), so `state`, which renders nothing, costs "
        "the same per step. On a software renderer every colour, shadow and segmentation pass pays for the "
        "triangles. A reset also compiles the meshes into each new scene (MuJoCo's asset cache keeps the decoded "
        "files after the first).\n",
    ])
    return publish(text, not args.no_write)


if __name__ == "__main__":
    sys.exit(main())
