"""Steps per second of 2 envs in a Gymnasium ``AsyncVectorEnv`` against one env, in one run on one machine.

    python tools/bench_vector_env.py [--steps 40] [--rounds 5] [--width 320 --height 240] [--obs rgbd,state]

Per obs mode, one ``TableTopEnv`` in this process (llvmpipe with its default threads) and a
``gymnasium.vector.AsyncVectorEnv`` of 2 of them (``context="spawn"``, never fork after a GL context; each worker with
``LP_NUM_THREADS=1``, set before the workers start, so each rasterizes on one core), both alive, measured in
``--rounds`` alternating rounds of ``--steps`` random-action steps (10x as many for ``state``, whose steps are short)
after a reset and a warm-up step; medians. Besides the rates and their ratio: the cores the one env keeps busy (its
process CPU time, llvmpipe's rasterizer threads included, over its wall time), the workers' CPU time per env step
(from /proc), and the ceiling that leaves to 2 envs on this machine: cores / worker CPU per step, against the one
env's rate. Written to docs/benchmarks.md, section "Vector envs".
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

from bench_render import command_line, machine, publish  # noqa: E402

ENV_ID = "tablesim/TableTop-v0"


def _make(width: int, height: int, obs: str):
    def make():
        return gym.make(ENV_ID, width=width, height=height, obs_mode=obs, visibility=False)

    return make


def _rate(env, steps: int, seed: int) -> tuple[float, float]:
    """(env steps per second, cores this process kept busy meanwhile: CPU time / wall time)."""
    env.reset(seed=seed)
    env.step(env.action_space.sample())
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(env.action_space.sample())
    wall = time.perf_counter() - t0
    return steps / wall, (time.process_time() - c0) / wall


def _cpu_seconds(pid: int) -> float:
    """CPU time (user + system, all threads) of process ``pid`` so far, from /proc (Linux)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _vector_rate(vec, steps: int, seed: int) -> tuple[float, float]:
    """(env steps per second of ``vec``, CPU seconds its workers spent per env step)."""
    pids = [p.pid for p in vec.processes]
    vec.reset(seed=seed)
    vec.step(vec.action_space.sample())
    c0, t0 = sum(map(_cpu_seconds, pids)), time.perf_counter()
    for _ in range(steps):
        vec.step(vec.action_space.sample())
    wall, cpu = time.perf_counter() - t0, sum(map(_cpu_seconds, pids)) - c0
    n = steps * vec.num_envs
    return n / wall, cpu / n


def _spawn_vector(width: int, height: int, obs: str, worker_threads: int):
    """An ``AsyncVectorEnv`` of 2 (spawned) whose workers rasterize on ``worker_threads`` threads each (0: default)."""
    saved = os.environ.get("LP_NUM_THREADS")
    if worker_threads:
        os.environ["LP_NUM_THREADS"] = str(worker_threads)  # the spawned workers read it when their GL starts
    try:
        vec = gym.vector.AsyncVectorEnv([_make(width, height, obs)] * 2, context="spawn")
    finally:
        if saved is None:
            os.environ.pop("LP_NUM_THREADS", None)
        else:
            os.environ["LP_NUM_THREADS"] = saved
    vec.action_space.seed(0)
    return vec


def _measure(width: int, height: int, obs: str, steps: int, worker_threads: int, rounds: int) -> dict:
    """One env in this process and an ``AsyncVectorEnv`` of 2, measured in ``rounds`` alternating rounds (both
    alive throughout; the one waiting idles); medians over the rounds."""
    one = _make(width, height, obs)()
    one.action_space.seed(0)
    vec = _spawn_vector(width, height, obs, worker_threads)
    singles, busy, doubles, worker_cpu = [], [], [], []
    try:
        for r in range(rounds):
            rate, cores = _rate(one, steps, r)
            singles.append(rate), busy.append(cores)
            rate, cpu = _vector_rate(vec, steps, r)
            doubles.append(rate), worker_cpu.append(cpu)
    finally:
        vec.close()
        one.close()
    assert np.all(np.isfinite(doubles))
    ratios = np.array(doubles) / np.array(singles)
    return {"obs": obs, "single": float(np.median(singles)), "busy": float(np.median(busy)),
            "double": float(np.median(doubles)), "worker_cpu": float(np.median(worker_cpu)),
            "ratio": float(np.median(ratios)), "ratio_range": (float(ratios.min()), float(ratios.max()))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40, help="steps per round")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds of one env and 2 envs (medians)")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--obs", default="rgbd", help="obs modes, comma-separated (e.g. rgbd,state)")
    ap.add_argument("--worker-threads", type=int, default=1, help="LP_NUM_THREADS of each worker (0: llvmpipe's "
                    "default, one per core)")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    rows = [_measure(args.width, args.height, obs, args.steps * (10 if obs == "state" else 1), args.worker_threads,
                     args.rounds)
            for obs in args.obs.split(",")]
    threads = f"`LP_NUM_THREADS={args.worker_threads}`" if args.worker_threads else "llvmpipe's default threads"
    lines = ["## Vector envs", "",
             f"`{command_line(__file__, sys.argv[1:])}` — `{ENV_ID}` (no visibility passes, random actions), one env "
             f"in the process (llvmpipe's default threads) against `gymnasium.vector.AsyncVectorEnv` of 2 "
             f"(`context=\"spawn\"`, {threads} per worker), {args.steps} steps per round "
             f"({10 * args.steps} in `state`) after a reset and a warm-up step, in "
             f"{args.rounds} alternating rounds (medians; both alive throughout, the one waiting idles), in one run "
             f"on {machine()}. *Cores busy*: the one env's process CPU time (its rasterizer threads included) over its "
             f"wall time. *Ceiling*: the most 2 envs can give on {cores} cores, {cores} / (the workers' CPU time "
             f"per env step, from /proc) against the one env's rate.", "",
             "| obs | 1 env steps / s | cores busy (1 env) | 2 envs steps / s | worker CPU ms / env step | ratio "
             "| ratio over the rounds | ceiling |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        ceiling = cores / r["worker_cpu"] / r["single"]
        lo, hi = r["ratio_range"]
        lines.append(f"| {r['obs']} | {r['single']:.1f} | {r['busy']:.2f} | {r['double']:.1f} | "
                     f"{1e3 * r['worker_cpu']:.1f} | **{r['ratio']:.2f}** | {lo:.2f}-{hi:.2f} | {ceiling:.2f} |")
    lines += ["", "`context=\"spawn\"` is required (a fork after a GL context is refused). The issue's goal is "
              "1.7x on 2 cores."]
    publish("\n".join(lines) + "\n", write=True)

if __name__ == "__main__":
    main()
