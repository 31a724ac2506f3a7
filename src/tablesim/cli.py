"""The ``tablesim`` console script.

tablesim show --preset thesis --seed 0 --out preview.png
"""

from __future__ import annotations

import argparse
import sys
import time

from tablesim.errors import TablesimError


def _cmd_show(args: argparse.Namespace) -> int:
    from tablesim.render import Renderer
    from tablesim.scene import load_preset, sample_scene
    from tablesim.seeding import sample_rng
    from tablesim.viz import contact_sheet, write_png

    overrides = {}
    if args.num is not None:
        overrides.update(num_objects=args.num, exact=True)
    camera = {k: v for k, v in (("width", args.width), ("height", args.height), ("fy", args.fy)) if v}
    preset = load_preset(args.preset, camera=camera, **overrides)
    t0 = time.perf_counter()
    scene = sample_scene(preset, sample_rng(args.seed, args.index))
    intr = scene.intrinsics
    with Renderer(intr.width, intr.height) as renderer:
        frame = renderer.render(scene)
    sheet = contact_sheet(frame, [0.5 * o.cls.diameter for o in scene.objects])
    path = write_png(args.out, sheet)
    print(
        f"wrote {path} ({preset.name}, seed {args.seed}, {len(frame.objects)} objects, "
        f"{time.perf_counter() - t0:.2f} s)"
    )
    for o in frame.objects:
        t = o.T_cam_obj[:3, 3]
        print(
            f"  {o.instance_id:2d} {o.label:10s} hue {o.hue:5.1f}  visib {o.visib_fract:.2f}  "
            f"t_cam = ({t[0]:+.3f}, {t[1]:+.3f}, {t[2]:.3f}) m"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tablesim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="render one sample and write a contact sheet PNG")
    show.add_argument("--preset", default="thesis", help="preset name (scenes/presets) or YAML path")
    show.add_argument("--seed", type=int, default=0)
    show.add_argument("--index", type=int, default=0, help="sample index within the seed")
    show.add_argument("--num", type=int, default=None, help="exactly this many objects")
    show.add_argument("--width", type=int, default=None)
    show.add_argument("--height", type=int, default=None)
    show.add_argument("--fy", type=float, default=None, help="focal length in pixels (fx = fy)")
    show.add_argument("--out", default="preview.png")
    show.set_defaults(func=_cmd_show)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except TablesimError as exc:
        print(f"tablesim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
