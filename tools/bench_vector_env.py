"""Steps per second of 2 envs in a Gymnasium ``AsyncVectorEnv`` against one env, in one run on one machine.

    python tools/bench_vector_env.py [--steps 40] [--width 320 --height 240] [--obs rgbd]

1. one ``TableTopEnv`` in this process (llvmpipe with its default threads), ``--steps`` random-action steps after
   one warm-up step;
2. ``gymnasium.vector.AsyncVectorEnv`` of 2 of them, ``context="spawn"`` (never fork after a GL context), each
   worker with ``LP_NUM_THREADS=1`` (set before the workers start, so each rasterizes on one core), the same
   number of vector steps (2 env steps each).
Env steps per second of both and their ratio go to docs/benchmarks.md, section "Vector envs".
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import tablesim  # noqa: E402,F401  (registers the env ids)

from bench_render import machine, publish  # noqa: E402

ENV_ID = "tablesim/TableTop-v0"


def _make(width: int, height: int, obs: str):
    def make():
        return gym.make(ENV_ID, width=width, height=height, obs_mode=obs, visibility=False)

    return make


def _rate(env, steps: int, seed: int) -> float:
    env.reset(seed=seed)
    env.step(env.action_space.sample())
    n = getattr(env, "num_envs", 1)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(env.action_space.sample())
    return steps * n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--obs", default="rgbd")
    ap.add_argument("--worker-threads", type=int, default=1, help="LP_NUM_THREADS of each worker (0: llvmpipe's "
                    "default, one per core)")
    args = ap.parse_args()
    one = _make(args.width, args.height, args.obs)()
    one.action_space.seed(0)
    single = _rate(one, args.steps, 0)
    one.close()
    if args.worker_threads:
        os.environ["LP_NUM_THREADS"] = str(args.worker_threads)  # the spawned workers read it when their GL starts
    vec = gym.vector.AsyncVectorEnv([_make(args.width, args.height, args.obs)] * 2, context="spawn")
    vec.action_space.seed(0)
    try:
        double = _rate(vec, args.steps, 0)
    finally:
        vec.close()
    threads = f"`LP_NUM_THREADS={args.worker_threads}`" if args.worker_threads else "llvmpipe's default threads"
    lines = ["## Vector envs", "",
             f"`python tools/bench_vector_env.py --steps {args.steps} --width {args.width} --height {args.height} "
             f"--obs {args.obs}` — `{ENV_ID}` ({args.obs}, no visibility passes, random actions), one env in the "
             f"process against `gymnasium.vector.AsyncVectorEnv` of 2 (`context=\"spawn\"`, {threads} per "
             f"worker), {args.steps} steps each after a warm-up, in one run on {machine()}.", "",
             "| | env steps / s | ratio |", "|---|---:|---:|",
             f"| 1 env | {single:.1f} | 1.00 |", f"| AsyncVectorEnv, 2 envs | {double:.1f} | {double / single:.2f} |",
             "", "`context=\"spawn\"` is required (a fork after a GL context is refused). The issue's goal is "
             "1.7x on 2 cores."]
    publish("\n".join(lines) + "\n", write=True)
    assert np.isfinite(double)


if __name__ == "__main__":
    main()
