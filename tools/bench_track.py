"""Benchmark the trackers' rate for 7 objects on 640x480 depth (issue 9 target: >= 30 Hz on CPU).

    .venv/bin/python tools/bench_track.py --scenes 5 --seconds 3 --write

Per scene (thesis preset, 7 objects, seeded): the moving protocol's frames (objects sliding and turning, an arm
sweeping through the view) are rendered first, the trackers are initialised from the ground-truth poses of the
first frame, then only ``tracker.update`` is timed, frame by frame, on the depth images, the trackers taking
turns on each frame (so a busy machine's drift hits them alike). Beside the registered trackers, the particle
tracker without its per-frame refinement (``refine_iterations=0``, the tracker before issue 22) and with 100
particles are timed too. In the same run the
bare ``mujoco.Renderer`` depth pass of the same scene is timed, so the ratio (tracking time / depth render time)
is comparable across machines. The pipeline's other stages are timed by ``tablesim evaluate`` (its report).
Writes "## Tracking rate" into docs/benchmarks.md with ``--write``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from tablesim.camera import DEFAULT_CAMERA  # noqa: E402
from tablesim.eval.replay import moving_frames  # noqa: E402
from tablesim.perception import stages  # noqa: E402
from tablesim.perception.track import ParticleTracker  # noqa: E402
from tablesim.perception.types import PoseEstimate  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.scene import sample_scene  # noqa: E402
from tablesim.seeding import sample_rng  # noqa: E402

from bench_render import machine, publish  # noqa: E402

SECTION = "## Tracking rate"


def bare_depth_ms(scene, width: int, height: int, repeats: int = 20) -> float:
    import mujoco

    r = mujoco.Renderer(scene.model, height, width)
    r.enable_depth_rendering()
    r.update_scene(scene.data, camera="head_camera")
    r.render()
    t0 = time.perf_counter()
    for _ in range(repeats):
        r.update_scene(scene.data, camera="head_camera")
        r.render()
    ms = (time.perf_counter() - t0) / repeats * 1000
    r.close()
    return ms


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--objects", type=int, default=7)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)

    camera = {"width": args.width, "height": args.height, "fy": DEFAULT_CAMERA.scaled(args.width, args.height).fy}
    preset = load_preset("thesis", camera=camera, num_objects=args.objects, exact=True)
    renderer = Renderer(args.width, args.height)
    trackers = {name: (lambda seed, name=name: stages.build("tracker", name, seed=seed))
                for name in stages.names("tracker")}
    trackers["particle, refine_iterations=0"] = lambda seed: ParticleTracker(seed=seed, refine_iterations=0)
    trackers["particle, particles=100"] = lambda seed: ParticleTracker(seed=seed, particles=100)
    per_frame = {t: [] for t in trackers}
    depth_ms = []
    load_before = os.getloadavg()
    for s in range(args.scenes):
        scene = sample_scene(preset, sample_rng(args.seed, s))
        depth_ms.append(bare_depth_ms(scene, args.width, args.height))
        frames = [f for _, f in moving_frames(scene, renderer, np.random.default_rng(s), 10.0, args.seconds)]
        first = frames[0]
        ests = [PoseEstimate(o.label, o.category_id, o.T_cam_obj, 1.0, o.instance_id) for o in first.objects]
        built = {name: make(s) for name, make in trackers.items()}
        for tr in built.values():
            tr.initialize(ests, first.camera, first.depth)
            tr.update(frames[1].depth, frames[1].camera)  # warm-up (first-use caches)
        names = list(built)
        for k, f in enumerate(frames[2:]):
            for name in names[k % len(names):] + names[: k % len(names)]:  # each takes its turn first
                t0 = time.perf_counter()
                built[name].update(f.depth, f.camera, 0.1)
                per_frame[name].append(time.perf_counter() - t0)
    renderer.close()
    bare = float(np.median(depth_ms))
    lines = [SECTION, "",
             f"`python tools/bench_track.py --scenes {args.scenes} --seconds {args.seconds:g} --objects "
             f"{args.objects}` on {machine()}: {args.objects} objects, {args.width}x{args.height} depth, moving "
             "protocol frames, `tracker.update` alone timed per frame (initialised from the true poses), the trackers "
             "taking turns on each frame; machine load average (1, 5, 15 min) "
             f"{' / '.join(f'{x:.2f}' for x in load_before)} before the run, "
             f"{' / '.join(f'{x:.2f}' for x in os.getloadavg())} after it.", "",
             "| tracker | ms / frame (median) | p90 ms | rate (Hz) | ms / object | x bare depth render |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, secs in per_frame.items():
        ms = np.array(secs) * 1000
        med = float(np.median(ms))
        lines.append(f"| {name} | {med:.1f} | {np.percentile(ms, 90):.1f} | {1000 / med:.0f} | "
                     f"{med / args.objects:.2f} | {med / bare:.2f} |")
    lines += ["", f"Bare `mujoco.Renderer` depth pass of the same scenes: {bare:.1f} ms.", ""]
    text = "\n".join(lines)
    return publish(text, args.write)


if __name__ == "__main__":
    raise SystemExit(main())
