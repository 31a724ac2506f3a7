"""HDF5 episode recording overhead per env step and file size per step (``tablesim.envs.record.RecordEpisodes``).

    python tools/bench_record.py [--steps 30] [--episodes 2] [--sizes 640x480,160x120] [--no-write]

For each row one ``TableTopEnv`` (preset ``thesis``, ``ee_delta`` control, ``pick`` task, no visibility passes,
random actions) is wrapped as ``RecordEpisodes(Timed(env))``: ``Timed`` adds up the time of the plain
``reset`` / ``step`` beneath the recorder, so the plain step and the recorded one come from the same steps of
one run. Recording time = the wrapper's total (steps, resets, the final ``close`` that writes the last episode
and renames the file) less the plain calls in it; the ratio is (plain + recording) / plain, per step.
Writes the results with the command and machine to docs/benchmarks.md (section "HDF5 episode recording").
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gymnasium as gym  # noqa: E402

from tablesim.envs.record import RecordEpisodes  # noqa: E402
from tablesim.envs.tabletop import TableTopEnv  # noqa: E402

from bench_render import command_line, machine, parse_sizes, publish  # noqa: E402

SECTION = "## HDF5 episode recording"
ROWS = (("rgbd", "gzip"), ("rgbd", "none"), ("state", "gzip"))


class Timed(gym.Wrapper):
    """Adds up the seconds spent in the wrapped env's ``reset`` and ``step``."""

    def __init__(self, env):
        super().__init__(env)
        self.seconds = 0.0

    def reset(self, **kwargs):
        t0 = time.perf_counter()
        out = self.env.reset(**kwargs)
        self.seconds += time.perf_counter() - t0
        return out

    def step(self, action):
        t0 = time.perf_counter()
        out = self.env.step(action)
        self.seconds += time.perf_counter() - t0
        return out


def measure(width: int, height: int, obs_mode: str, compression: str, steps: int, episodes: int) -> dict:
    env = TableTopEnv(obs_mode=obs_mode, control_mode="ee_delta", task="pick", width=width, height=height,
                      visibility=False, max_episode_steps=steps)
    env.reset(seed=99)
    env.step(env.action_space.sample())  # warm-up: GL context on first use
    env.action_space.seed(0)
    timed = Timed(env)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demos.h5"
        rec = RecordEpisodes(timed, path, compression=compression)
        t0 = time.perf_counter()
        for k in range(episodes):
            rec.reset(seed=k)
            for _ in range(steps):
                rec.step(env.action_space.sample())
        rec.close()
        total = time.perf_counter() - t0
        size = path.stat().st_size
    n = steps * episodes
    plain = timed.seconds
    return {"plain": plain / n, "record": (total - plain) / n, "bytes": size / n}


def table(sizes, steps: int, episodes: int) -> str:
    rows = ["| size | obs | compression | ms / plain step (+ reset share) | ms / recording | (plain + recording) / "
            "plain | kB / step |", "|---|---|---|---:|---:|---:|---:|"]
    for w, h in sizes:
        for obs_mode, compression in ROWS:
            r = measure(w, h, obs_mode, compression, steps, episodes)
            rows.append(f"| {w}x{h} | {obs_mode} | {compression} | {1e3 * r['plain']:.1f} | "
                        f"{1e3 * r['record']:.2f} | {(r['plain'] + r['record']) / r['plain']:.3f} | "
                        f"{r['bytes'] / 1e3:.1f} |")
            print(rows[-1], flush=True)
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30, help="steps per episode")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--sizes", default="640x480,160x120")
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    sizes = parse_sizes(args.sizes)
    cmd = command_line(__file__, argv)
    load = os.getloadavg()[0]
    rows = table(sizes, args.steps, args.episodes)
    load = f"load average {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    text = "\n".join([
        f"{SECTION}\n\n`{cmd.strip()}` — `RecordEpisodes` on `TableTopEnv` (preset `thesis`, `ee_delta` "
        f"control, `pick` task, no visibility passes, random actions), {args.episodes} episodes of {args.steps} "
        f"steps per row after a warm-up; the plain `reset`/`step` calls beneath the recorder timed in the same "
        f"run, on {machine()} ({load}: a shared machine, so compare within a row).\n",
        rows,
        "\nRecording = per step: copying the observation (every key), the action and the MuJoCo state "
        "(`mj_getState`, `mjSTATE_INTEGRATION`) into a buffer; every 32 steps and at the episode's end: "
        "appending the buffered rows to resizable HDF5 datasets (chunks of about 64 kB or one image, gzip "
        "level 4 where `gzip`), plus the final `close`. The plain step column includes the share of "
        "`reset` (a new scene per episode). kB / step is the file's size over all steps.\n",
    ])
    return publish(text, not args.no_write)


if __name__ == "__main__":
    sys.exit(main())
