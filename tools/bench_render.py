"""Time per sample of scene drawing and rendering, split by stage; the floor later stages are measured against.

    python tools/bench_render.py [--preset thesis] [--samples 20] [--width 640 --height 480] [--no-write]

Stages: compose (choose, lay out, MjSpec compile, arm poses; summed over redraws), settle (physics until at
rest; summed over redraws), rgb (colour pass with shadows), ids+depth (one segmentation pass, ids and
depth buffers read together), amodal (extra
segmentation passes, one per layer of non-overlapping objects). For reference it also times MuJoCo's own
``mujoco.Renderer`` doing separate rgb, depth and segmentation renders of the same scenes. Writes the table
with the command and the machine to ``docs/benchmarks.md`` (section "Rendering floor").
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from tablesim.camera import DEFAULT_CAMERA  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.scene import sample_scene  # noqa: E402
from tablesim.seeding import sample_rng  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Rendering floor"


def bare_passes(scene, width, height) -> dict[str, float]:
    """Seconds for one rgb, one depth and one segmentation render with ``mujoco.Renderer`` (after warm-up)."""
    out = {}
    with mujoco.Renderer(scene.model, height, width) as r:
        for mode in ("rgb", "depth", "seg"):
            r.disable_depth_rendering()
            r.disable_segmentation_rendering()
            if mode == "depth":
                r.enable_depth_rendering()
            if mode == "seg":
                r.enable_segmentation_rendering()
            r.update_scene(scene.data, camera="head_camera")
            r.render()
            t0 = time.perf_counter()
            r.update_scene(scene.data, camera="head_camera")
            r.render()
            out[f"bare {mode}"] = time.perf_counter() - t0
    return out


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, MuJoCo {mujoco.__version__}, "
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}"
    )


def run(preset_name: str, samples: int, width: int, height: int) -> tuple[dict[str, list[float]], dict]:
    preset = load_preset(preset_name, camera=DEFAULT_CAMERA.scaled(width, height))
    times: dict[str, list[float]] = {}
    extra = {"layers": [], "objects": []}
    with Renderer(width, height) as renderer:
        renderer.render(sample_scene(preset, sample_rng(999, 0)))  # warm-up: GL context, shaders
        for i in range(samples):
            scene = sample_scene(preset, sample_rng(0, i))
            renderer.render(scene)
            row = {**scene.timings, **renderer.timings}
            if i < 5:
                row.update(bare_passes(scene, width, height))
            for k, v in row.items():
                times.setdefault(k, []).append(v)
            extra["objects"].append(len(scene.objects))
    return times, extra


def table(times: dict[str, list[float]]) -> str:
    lines = ["| stage | mean ms | median ms | samples |", "|---|---:|---:|---:|"]
    total = 0.0
    for k, v in times.items():
        lines.append(
            f"| {k} | {1000 * statistics.fmean(v):.1f} | {1000 * statistics.median(v):.1f} | {len(v)} |"
        )
        if not k.startswith("bare"):
            total += statistics.fmean(v)
    render = sum(statistics.fmean(times[k]) for k in ("rgb", "ids+depth", "amodal"))
    lines.append(f"| **total per sample** | {1000 * total:.1f} | | |")
    lines.append(f"| render only (rgb, ids+depth, amodal) | {1000 * render:.1f} | | |")
    return "\n".join(lines)


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """``"640x480,160x120"`` -> [(640, 480), (160, 120)] (a bench's ``--sizes``)."""
    return [tuple(int(x) for x in s.split("x")) for s in text.split(",") if s.strip()]


def command_line(tool: str, argv=None) -> str:
    """The command that ran ``tool`` (its ``__file__``) with ``argv`` (default: this process's arguments), as the
    sections quote it: ``python tools/NAME.py ARGS``."""
    return f"python tools/{Path(tool).name} " + " ".join(sys.argv[1:] if argv is None else argv)


def publish(text: str, write: bool) -> int:
    """Print a section and, when asked, put it into docs/benchmarks.md; the tools' exit status (0)."""
    print(text)
    if write:
        print(f"updated {write_section(text)}")
    return 0


def write_section(text: str, section: str | None = None) -> Path:
    """Replace (or append) a section of docs/benchmarks.md with ``text``; the section is named by ``section``
    or, by default, by the text's own first line (its ``## ...`` heading)."""
    section = section or text.splitlines()[0]
    if not section.startswith("## "):
        raise ValueError(f"expected a section heading like '## Name', found {section!r}")
    path = ROOT / "docs" / "benchmarks.md"
    body = (
        path.read_text()
        if path.exists()
        else "# Benchmarks\n\nEvery number here comes from a command in `tools/`.\n"
    )
    if section in body:
        start = body.index(section)
        nxt = body.find("\n## ", start + len(section))
        body = body[:start] + text.rstrip("\n") + "\n" + (body[nxt:] if nxt >= 0 else "")  # one blank line
    else:
        body = body.rstrip("\n") + "\n\n" + text
    path.parent.mkdir(exist_ok=True)
    path.write_text(body)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="thesis")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    times, extra = run(args.preset, args.samples, args.width, args.height)
    objs = statistics.fmean(extra["objects"])
    cmd = "python tools/bench_render.py " + " ".join(sys.argv[1:] if argv is None else argv)
    text = (
        f"{SECTION}\n\n`{cmd.strip()}` — preset `{args.preset}`, {args.width}x{args.height}, {args.samples} samples "
        f"(mean {objs:.1f} objects), seed 0, on {machine()}.\n\n{table(times)}\n\n"
        "`bare *` rows are MuJoCo's own `mujoco.Renderer` on the same scenes (first 5 samples), one mode per "
        "render, for reference. Our ids and depth come from one segmentation pass, read together.\n"
    )
    return publish(text, not args.no_write)


if __name__ == "__main__":
    sys.exit(main())
