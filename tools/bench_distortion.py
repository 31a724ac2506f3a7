"""Time per image with lens distortion against without, in one run on one machine.

    python tools/bench_distortion.py [--num 8] [--width 640 --height 480]

Rows: the thesis preset as it is (a pinhole), with a barrel lens (k1 = -0.3, k2 = 0.08, a canvas about 30 % larger
on each side) and with the TUM fr1 Kinect's lens (``kinect_v1_tum_fr1_lens``'s coefficients on the thesis K,
pincushion: a smaller canvas). Each row draws ``--num`` images with ``scene.sample_view`` (layout, settle, camera)
and renders them with one ``Renderer`` (rgb, ids + depth, amodal masks, then the remap), nothing written; rows
alternate sample by sample so that load on a shared machine falls on all of them alike. The lens maps are made
once per camera and process (``lens.lens_maps``, cached) before timing. Writes the section "Lens distortion" of
docs/benchmarks.md with the command and the machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tablesim import lens  # noqa: E402
from tablesim.camera import camera_model  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.scene import sample_view  # noqa: E402

from bench_render import machine, write_section  # noqa: E402

BARREL = [-0.3, 0.08, 0.002, -0.001, 0.0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num", type=int, default=8)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-write", action="store_true", help="print the section, leave docs/benchmarks.md alone")
    args = ap.parse_args()
    camera = {"width": args.width, "height": args.height}
    fr1 = list(camera_model("kinect_v1_tum_fr1_lens").fields["distortion"])
    rows = {"pinhole (thesis)": load_preset("thesis", camera=camera),
            "barrel lens": load_preset("thesis", camera={**camera, "distortion": BARREL}),
            "TUM fr1 lens": load_preset("thesis", camera={**camera, "distortion": fr1})}
    canvas = {}
    for name, preset in rows.items():
        intr = preset.intrinsics()
        t0 = time.perf_counter()
        ideal = lens.ideal_camera(intr)
        canvas[name] = (ideal.width, ideal.height, time.perf_counter() - t0)
    seconds, remap = dict.fromkeys(rows, 0.0), dict.fromkeys(rows, 0.0)
    with Renderer(args.width, args.height) as renderer:
        for preset in rows.values():  # one warm-up image per row (GL context, first draws)
            renderer.render(sample_view(preset, args.seed, 10_000))
        for i in range(args.num):
            for name, preset in rows.items():
                t0 = time.perf_counter()
                renderer.render(sample_view(preset, args.seed, i))
                seconds[name] += time.perf_counter() - t0
                remap[name] += renderer.timings.get("lens", 0.0)
    per = {name: s / args.num for name, s in seconds.items()}
    base = per["pinhole (thesis)"]
    lines = ["## Lens distortion", "",
             f"`python tools/bench_distortion.py --num {args.num} --width {args.width} --height {args.height}` — "
             f"{args.num} images per row (layout, settle, camera, then rgb + ids/depth + amodal masks on the ideal "
             f"canvas and the remap into the distorted image, one `Renderer`; nothing written), rows interleaved "
             f"sample by sample, on {machine()}.", "",
             "| row | canvas drawn (px) | lens maps, once (ms) | s per image | remap per image (ms) | vs pinhole |",
             "|---|---|---|---|---|---|"]
    for name in rows:
        w, h, t_maps = canvas[name]
        maps = f"{t_maps * 1000:.0f}" if rows[name].intrinsics().dist else "—"
        lines.append(f"| {name} | {w}x{h} | {maps} | {per[name]:.3f} | {remap[name] / args.num * 1000:.1f} | "
                     f"{per[name] / base:.2f}x |")
    lines += ["", "The remap column is the time of the remap itself (bilinear rgb, nearest ids, depth and amodal "
              "masks); the rest of the difference is the larger or smaller canvas MuJoCo draws (every pass draws "
              "all of its pixels) and sampling noise (the rows' scenes differ where a lens changes which arm poses "
              "are redrawn; a shared machine)."]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        print(f"wrote {write_section(text)}")


if __name__ == "__main__":
    main()
