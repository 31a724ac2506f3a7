"""Keyboard teleoperation loop rate (``tablesim.envs.teleop.Teleop``) against a bare env step, in one run.

    python tools/bench_teleop.py [--steps 40] [--rounds 4] [--sizes 320x240,160x120] [--no-write]

For each image size one env (``make_teleop_env``: preset ``thesis``, ``ee_delta`` control, ``pick`` task, rgbd, no
visibility passes) runs, in ``--rounds`` interleaved rounds of ``--steps`` steps each (the loops' order rotated from
round to round, resets untimed): ``bare`` = ``env.step`` with the actions the key script gives; ``teleop`` =
``Teleop.tick`` per key of the same script and its ``status_line`` (keys -> action -> step -> state); ``teleop +
image`` = also the live head-camera PNG written atomically every tick (what the terminal UI does); ``teleop + image
+ record`` = also ``RecordEpisodes`` (HDF5, gzip). The ratio is the loop's time per step over the bare step's;
steps/s above the control rate (10 Hz) means the interactive loop keeps real time. Writes the results with the
command and machine to docs/benchmarks.md (section "Keyboard teleoperation loop").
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
from tablesim.envs.teleop import Teleop, image_writer, make_teleop_env, parse_keys, status_line  # noqa: E402

from bench_render import command_line, machine, parse_sizes, publish  # noqa: E402

SECTION = "## Keyboard teleoperation loop"
SCRIPT = "wwwwaaaaqqqqzzzzsssseeeexxxxdddd"  # moves on every axis, both ways: the arm stays in its workspace
MODES = ("bare", "teleop", "teleop + image", "teleop + image + record")


def keys(steps: int) -> list[str]:
    script = parse_keys(SCRIPT)
    return [script[i % len(script)] for i in range(steps)]


def timed_block(mode: str, env, steps: int, tmp: Path, seed: int) -> float:
    """Seconds of ``steps`` steps in ``mode`` (the reset before them untimed)."""
    ks = keys(steps)
    if mode == "bare":
        teleop = Teleop(env, seed=seed)
        teleop.reset()
        actions = [teleop.action([k]) for k in ks]
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        return time.perf_counter() - t0
    run = RecordEpisodes(KeepOpen(env), tmp / f"rec{seed}.h5") if mode.endswith("record") else env
    teleop = Teleop(run, seed=seed)
    teleop.reset()
    on_tick = image_writer(tmp / "live.png") if "image" in mode else None
    t0 = time.perf_counter()
    for k in ks:
        state = teleop.tick(k)
        if on_tick is not None:
            on_tick(state)
        status_line(state)  # what every UI prints
    if run is not env:
        run.close()  # writes the episode: part of recording's cost
    return time.perf_counter() - t0


class KeepOpen(gym.Wrapper):
    """The env, with ``close`` doing nothing: the recorder's ``close`` leaves it open for the next rows."""

    def close(self):
        pass


def parts(env, tmp: Path, n: int = 200) -> dict[str, float]:
    """Seconds per call of the loop's own parts, timed alone: the key table + action + state line, and the PNG."""
    teleop = Teleop(env, seed=0)
    state = teleop.reset()
    t0 = time.perf_counter()
    for k in keys(n):
        teleop.action([k])
        status_line(state)
    book = (time.perf_counter() - t0) / n
    write = image_writer(tmp / "live.png")
    t0 = time.perf_counter()
    for _ in range(n // 4):
        write(state)
    return {"bookkeeping": book, "png": (time.perf_counter() - t0) / (n // 4)}


def measure(width: int, height: int, steps: int, rounds: int) -> tuple[dict[str, float], dict[str, float]]:
    env = make_teleop_env(width=width, height=height)
    seconds = {m: 0.0 for m in MODES}
    with tempfile.TemporaryDirectory() as tmp:
        timed_block("teleop + image", env, 3, Path(tmp), 99)  # warm-up: GL context, PNG encoder
        for r in range(rounds):
            for m in MODES[r % len(MODES):] + MODES[:r % len(MODES)]:  # each loop takes each place in turn
                seconds[m] += timed_block(m, env, steps, Path(tmp), r)
        alone = parts(env, Path(tmp))
    env.close()
    return {m: s / (steps * rounds) for m, s in seconds.items()}, alone


def table(sizes, steps: int, rounds: int) -> str:
    rows = ["| size | loop | ms / step | steps / s | time per step / bare step |", "|---|---|---:|---:|---:|"]
    alone = []
    for w, h in sizes:
        r, a = measure(w, h, steps, rounds)
        for m in MODES:
            rows.append(f"| {w}x{h} | {m} | {1e3 * r[m]:.1f} | {1 / r[m]:.1f} | {r[m] / r['bare']:.3f} |")
            print(rows[-1], flush=True)
        alone.append(f"{w}x{h}: key table + action + state line {1e6 * a['bookkeeping']:.0f} us, PNG write "
                     f"{1e3 * a['png']:.1f} ms ({a['png'] / r['bare']:.3f} of a bare step)")
    return "\n".join(rows) + "\n\nTimed alone in the same run, per tick: " + "; ".join(alone) + "."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40, help="steps per mode and round")
    ap.add_argument("--rounds", type=int, default=4, help="interleaved rounds, the loops' order rotated each round")
    ap.add_argument("--sizes", default="320x240,160x120")
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    sizes = parse_sizes(args.sizes)
    cmd = command_line(__file__, argv)
    load = os.getloadavg()[0]
    rows = table(sizes, args.steps, args.rounds)
    load = f"load average {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    text = "\n".join([
        f"{SECTION}\n\n`{cmd.strip()}` — `Teleop` (tablesim teleop's loop) on `make_teleop_env` (preset `thesis`, "
        f"`ee_delta`, `pick`, rgbd, no visibility passes), key script `{SCRIPT}` repeated, {args.rounds} interleaved "
        f"rounds (the loops' order rotated) of {args.steps} steps per loop after a warm-up, resets untimed, on "
        f"{machine()} ({load}: a shared machine, so compare within a size).\n",
        rows,
        "\n`bare` = `env.step` with the script's actions; `teleop` adds the key table, the action and the state "
        "line; `+ image` writes the head camera's rgb as PNG (temporary file + rename) every tick, as the "
        "terminal UI does; `+ record` adds `RecordEpisodes` (HDF5, gzip). The interactive loop runs at the "
        "control rate (10 Hz): it keeps real time while steps / s stays above 10; below that (rendering on llvmpipe "
        "here) it runs as fast as the env steps, without catching up in bursts. On a shared machine the rows of one "
        "size differ by up to about 10 % from noise alone (`teleop` adds only the tens of microseconds timed alone "
        "above): read the overheads from the parts timed alone.\n",
    ])
    return publish(text, not args.no_write)


if __name__ == "__main__":
    sys.exit(main())
