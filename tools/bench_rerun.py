"""Time and file size of logging rendered samples to a rerun recording (``tablesim.rerun_log``), raw and PNG.

    python tools/bench_rerun.py [--samples 10] [--width 640 --height 480] [--no-write]

Renders ``samples`` scenes of the ``thesis`` preset (seeds 0..n-1; rendering is not timed), then logs them with
``RerunLog.frame`` (rgb, depth, segmentation, pinhole, camera pose, object meshes at their true poses) in two
ways: every sample alone into a fresh ``.rrd`` (open, log, close: the time to write one sample's file and its
size), and all samples one after the other on the ``image`` timeline of one ``.rrd`` (time and bytes per frame,
the file's fixed part counted in). Each way raw (``Image``, float32 ``DepthImage``: exact) and with
``compress`` (PNG rgb, 16-bit millimetre PNG depth). Logging is asynchronous: each time includes the closing
flush, i.e. until the data is in the file. Writes the table to ``docs/benchmarks.md`` (section "rerun logging").
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from tablesim.camera import DEFAULT_CAMERA  # noqa: E402
from tablesim.catalog import load_catalog  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.rerun_log import RerunLog, open_stream, rerun  # noqa: E402
from tablesim.scene import sample_scene  # noqa: E402
from tablesim.seeding import sample_rng  # noqa: E402

from bench_render import command_line, machine, publish  # noqa: E402

SECTION = "## rerun logging"


def frames(samples: int, width: int, height: int) -> list:
    preset = load_preset("thesis", camera=DEFAULT_CAMERA.scaled(width, height))
    with Renderer(width, height) as renderer:
        return [renderer.render(sample_scene(preset, sample_rng(0, i))) for i in range(samples)]


def one_file_each(frames, compress: bool, folder: Path) -> tuple[list[float], list[int]]:
    """Seconds (open, log, close) and bytes of one fresh .rrd per frame."""
    catalog, secs, sizes = load_catalog(), [], []
    for k, frame in enumerate(frames):
        path = folder / f"one_{compress}_{k}.rrd"
        t0 = time.perf_counter()
        log = RerunLog(open_stream("bench", path), catalog, compress=compress)
        log.set_time("image", k)
        log.frame(frame)
        log.close()
        secs.append(time.perf_counter() - t0)
        sizes.append(path.stat().st_size)
    return secs, sizes


def one_timeline(frames, compress: bool, folder: Path) -> tuple[float, int]:
    """Seconds and bytes per frame of all frames on one recording's timeline."""
    path = folder / f"timeline_{compress}.rrd"
    t0 = time.perf_counter()
    log = RerunLog(open_stream("bench", path), load_catalog(), compress=compress)
    for k, frame in enumerate(frames):
        log.set_time("image", k)
        log.frame(frame)
    log.close()
    return (time.perf_counter() - t0) / len(frames), path.stat().st_size // len(frames)


def empty_size(folder: Path) -> int:
    path = folder / "empty.rrd"
    RerunLog(open_stream("bench", path), load_catalog()).close()
    return path.stat().st_size


def table(frames) -> tuple[str, int]:
    lines = ["| images | one sample per file: ms (median) | KB per file (mean) | timeline: ms / frame | "
             "timeline: KB / frame |", "|---|---:|---:|---:|---:|"]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        one_file_each(frames[:1], False, folder)  # warm-up: the SDK's threads, the catalog
        for compress in (False, True):
            secs, sizes = one_file_each(frames, compress, folder)
            per_frame, per_bytes = one_timeline(frames, compress, folder)
            name = "PNG (`compress`)" if compress else "raw (exact)"
            lines.append(f"| {name} | {1000 * statistics.median(secs):.1f} | {statistics.fmean(sizes) / 1024:.0f} | "
                         f"{1000 * per_frame:.1f} | {per_bytes / 1024:.0f} |")
        empty = empty_size(folder)
    return "\n".join(lines), empty


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    rendered = frames(args.samples, args.width, args.height)
    objects = statistics.fmean(len(f.objects) for f in rendered)
    text, empty = table(rendered)
    cmd = command_line(__file__, argv)
    raw = args.width * args.height * (3 + 4 + 1) / 1024
    text = (
        f"{SECTION}\n\n`{cmd.strip()}` — `RerunLog.frame` of {args.samples} rendered `thesis` samples, "
        f"{args.width}x{args.height} (mean {objects:.1f} objects), rerun-sdk {rerun().__version__}, on {machine()}."
        f"\n\n{text}\n\nEach time runs until the data is in the file (the closing flush included). A sample's "
        f"images are {raw:.0f} KB as arrays (rgb, float32 depth, uint8 class image); rerun's file encoding "
        f"compresses them (LZ4). An empty recording (view coordinates, class annotations, the default layout) is "
        f"{empty / 1024:.1f} KB. On the timeline every frame is a new scene, as in `tablesim view`, so most objects' "
        f"meshes are sent again (an entity's mesh is sent when it first appears; a tracking run sends each once). "
        f"On a machine shared with other work, as this one was, the times vary by up to 2x from run to run.\n"
    )
    return publish(text, not args.no_write)


if __name__ == "__main__":
    sys.exit(main())
