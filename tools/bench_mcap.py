"""MCAP recording overhead per env step and file size per frame (ROS 2 messages, ``tablesim.ros.mcap``).

    python tools/bench_mcap.py [--steps 30] [--sizes 640x480,160x120] [--no-write]

For each row one ``TableTopEnv`` (preset ``thesis``, ``rgbd`` obs without the visibility passes, as
``env-demo`` runs it; random ``joint_delta`` actions) steps ``--steps`` times after a warm-up; each step is timed
alone, then the recording of its frame (``frame_of_env`` + ``McapRecorder.write``: building, CDR encoding,
compression, file writes) is timed right after it, so both come from the same steps of one run. The ratio is
(step + record) / step. Finishing the file (last chunk, index) counts into the recording time. File size per
frame = (file bytes - bytes of a file of the first frame alone) / later frames, against the raw rgb + depth bytes
of a frame; the first frame alone (with the static transform and the mesh markers) is given beside it.
Writes the results with the command and machine to docs/benchmarks.md (section "MCAP recording").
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

from tablesim.envs.tabletop import TableTopEnv  # noqa: E402
from tablesim.ros.mcap import McapRecorder  # noqa: E402
from tablesim.ros.sources import frame_of_env  # noqa: E402

from bench_render import command_line, machine, parse_sizes, publish  # noqa: E402

SECTION = "## MCAP recording"
ROWS = (("zstd", False), ("zstd", True), ("lz4", False), ("none", False))  # (compression, point clouds)


def measure(width: int, height: int, steps: int, compression: str, points: bool, seed: int = 0) -> dict:
    env = TableTopEnv(width=width, height=height, visibility=False, max_episode_steps=None)
    env.action_space.seed(seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        try:
            obs, info = env.reset(seed=seed)
            env.step(env.action_space.sample())  # warm-up: GL context on first use
            first = frame_of_env(env, obs, info)  # it carries the static tf and the mesh markers too
            with McapRecorder(path.with_name("first.mcap"), points=points, compression=compression) as one:
                one.write(first)
            rec = McapRecorder(path, points=points, compression=compression)
            rec.write(first)
            t_step = t_rec = 0.0
            for _ in range(steps):
                t0 = time.perf_counter()
                obs, _, _, _, info = env.step(env.action_space.sample())
                t1 = time.perf_counter()
                rec.write(frame_of_env(env, obs, info))
                t2 = time.perf_counter()
                t_step, t_rec = t_step + t1 - t0, t_rec + t2 - t1
            t0 = time.perf_counter()
            rec.close()
            t_rec += time.perf_counter() - t0
            size, size_first = path.stat().st_size, path.with_name("first.mcap").stat().st_size
        finally:
            env.close()
    return {"step": t_step / steps, "record": t_rec / steps, "bytes": (size - size_first) / steps,
            "first": size_first, "raw": width * height * (3 + 4), "objects": len(first.objects),
            "joints": len(first.joints.names)}


def table(sizes, steps: int) -> str:
    rows = ["| size | compression | point cloud | ms / step | ms / record | (step + record) / step | "
            "kB / frame | raw rgb + depth kB | ratio to raw | first frame kB (+ markers) |",
            "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for w, h in sizes:
        for compression, points in ROWS:
            r = measure(w, h, steps, compression, points)
            rows.append(f"| {w}x{h} | {compression} | {'yes' if points else 'no'} | {1e3 * r['step']:.1f} | "
                        f"{1e3 * r['record']:.1f} | {(r['step'] + r['record']) / r['step']:.2f} | "
                        f"{r['bytes'] / 1e3:.1f} | {r['raw'] / 1e3:.0f} | {r['bytes'] / r['raw']:.2f} | "
                        f"{r['first'] / 1e3:.0f} |")
            print(rows[-1], flush=True)
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30, help="timed steps per row")
    ap.add_argument("--sizes", default="640x480,160x120")
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    sizes = parse_sizes(args.sizes)
    cmd = command_line(__file__, argv)
    text = "\n".join([
        f"{SECTION}\n\n`{cmd.strip()}` — `McapRecorder` on `TableTopEnv` (preset `thesis`, `rgbd` obs without "
        f"visibility passes, random `joint_delta` actions), {args.steps} steps per row after a warm-up, each "
        f"step and then the recording of its frame timed in the same run, on {machine()}.\n",
        table(sizes, args.steps),
        "\nA frame is rgb (`rgb8`) and depth (`32FC1`) images with their camera infos, `/tf` (the camera and "
        "every object's true pose), `JointState` (every hinge and slide joint of the robot), and with `point "
        "cloud` a `PointCloud2` (x, y, z, rgb of every valid pixel). The static transform and the mesh markers "
        "(`TRIANGLE_LIST`, locked to the object frames) are written with the first frame only (again when the "
        "objects change, e.g. a new episode): kB / frame counts the frames after it. The writer compresses "
        "chunks of 1 MiB, each holding several frames at the small sizes, so zstd and lz4 also find what "
        "consecutive frames share (here a static scene with moving arms). Recording = "
        "`frame_of_env` + `McapRecorder.write` (message dicts, `mcap_ros2`'s CDR encoding, chunk compression, "
        "writes) and the final `close`.\n",
    ])
    return publish(text, not args.no_write)


if __name__ == "__main__":
    sys.exit(main())
