"""Time per sample of the randomized preset against the thesis preset, and of N views per layout against N
separate samples, in one run on one machine.

    python tools/bench_randomize.py [--num 12] [--views 4] [--width 640 --height 480]

Each row draws ``--num`` images with ``scene.sample_view`` (layout, settle, camera) and renders them with one
``Renderer`` (rgb, ids + depth, amodal masks), nothing written; rows alternate presets sample by sample so that
load on a shared machine falls on all of them alike. Writes the section "Scene randomization" of
docs/benchmarks.md with the command and the machine.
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
from tablesim import paths  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.scene import sample_view  # noqa: E402

from bench_render import machine, publish  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num", type=int, default=12)
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    camera = {"width": args.width, "height": args.height}
    views_yaml = Path(tempfile.mkdtemp()) / "randomized_views.yaml"
    views_yaml.write_text((paths.scenes_dir() / "presets" / "randomized.yaml").read_text()
                          + f"views: {args.views}\n")
    rows = {"thesis": load_preset("thesis", camera=camera), "randomized": load_preset("randomized", camera=camera),
            f"randomized, {args.views} views per layout": load_preset(str(views_yaml), camera=camera)}
    seconds = dict.fromkeys(rows, 0.0)
    caches = {name: {} for name in rows}
    with Renderer(args.width, args.height) as renderer:
        for i in range(args.num):
            for name, preset in rows.items():
                t0 = time.perf_counter()
                renderer.render(sample_view(preset, args.seed, i, caches[name]))
                seconds[name] += time.perf_counter() - t0
    per = {name: s / args.num for name, s in seconds.items()}
    base = per["thesis"]
    lines = ["## Scene randomization", "",
             f"`python tools/bench_randomize.py --num {args.num} --views {args.views} --width {args.width} "
             f"--height {args.height}` — {args.num} images per row (layout, settle, camera, then rgb + ids/depth + "
             f"amodal masks with one `Renderer`; nothing written), rows interleaved sample by sample, on "
             f"{machine()}.", "",
             "| preset | s / image | ratio to thesis |", "|---|---:|---:|"]
    lines += [f"| {name} | {s:.3f} | {s / base:.2f} |" for name, s in per.items()]
    lines += ["", "`randomized` adds up to four lights (one casting shadows, as the thesis' key light), two "
              "procedural textures (a new render context per sample, whose first colour draw is thrown away) and "
              "a head pan; with views, one settle serves every view of a layout."]
    publish("\n".join(lines) + "\n", write=True)


if __name__ == "__main__":
    main()
