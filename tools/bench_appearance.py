"""Render time per image with textured objects against the same objects in their hues, in one run on one machine.

    python tools/bench_appearance.py [--num 12] [--objects 5] [--width 640 --height 480] [--texture-px 512]
    python tools/bench_appearance.py --make-catalog DIR   # only the meshes and DIR/catalog (for `tablesim show`)

Makes a catalog of its own in a temporary folder (trimesh, nothing downloaded): a textured box (OBJ+MTL+PNG), a
textured cylinder (GLB, embedded texture) and an icosphere with vertex colours (PLY, baked), each texture
``--texture-px`` a side. Three rows draw the same ``--num`` scenes (``--objects`` objects, repeats allowed) with
``appearance: hue``, ``texture`` and ``random_texture``, each with its own ``Renderer`` (so no row rebuilds another's
render context), interleaved sample by sample so that load on a shared machine falls on all of them alike. Times:
``Renderer.render`` alone (rgb, ids + depth, amodal masks) and the whole sample (layout, settle, compose, render).
Writes the section "Appearance: textured vs hue objects" of docs/benchmarks.md with the command and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from PIL import Image  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tablesim.appearance import box_uv  # noqa: E402
from tablesim.objects import add_objects  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.scene import sample_scene  # noqa: E402
from tablesim.seeding import sample_rng  # noqa: E402

from bench_render import machine, publish  # noqa: E402

MODES = ("hue", "texture", "random_texture")


def _image(px: int, seed: int) -> Image.Image:
    rng = np.random.default_rng(seed)
    cells = rng.integers(0, 256, size=(8, 8, 3), dtype=np.uint8)
    return Image.fromarray(np.kron(cells, np.ones((px // 8, px // 8, 1), np.uint8)))


def _cylindrical_uv(mesh: trimesh.Trimesh) -> np.ndarray:
    v = mesh.vertices
    u = (np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi)) % 1.0
    return np.column_stack([u, (v[:, 2] - v[:, 2].min()) / np.ptp(v[:, 2])])


def make_catalog(folder: Path, px: int) -> list[str]:
    """Three textured meshes imported into ``folder / "catalog"``; their class names."""
    solid = trimesh.creation.box(extents=(0.08, 0.06, 0.05))
    box = trimesh.Trimesh(solid.triangles.reshape(-1, 3), np.arange(len(solid.faces) * 3).reshape(-1, 3),
                          process=False)  # a vertex per face corner, so each face has UVs of its own
    uv = box_uv(solid.vertices, solid.faces).reshape(-1, 2) / 0.08 + 0.5
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=_image(px, 1))
    can = trimesh.creation.cylinder(radius=0.035, height=0.1, sections=48)
    can.visual = trimesh.visual.TextureVisuals(uv=_cylindrical_uv(can), image=_image(px, 2))
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    ball.visual.vertex_colors = np.random.default_rng(3).integers(0, 256, size=(len(ball.vertices), 4), dtype=np.uint8)
    (folder / "box").mkdir()
    files = [folder / "box" / "tex_box.obj", folder / "tex_can.glb", folder / "tex_ball.ply"]
    for mesh, path in zip((box, can, ball), files):
        mesh.export(path)
    return add_objects(files, folder / "catalog")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num", type=int, default=12)
    ap.add_argument("--objects", type=int, default=5)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--texture-px", type=int, default=512)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--make-catalog", metavar="DIR", help="only write the three meshes and their catalog into DIR "
                    "(DIR/catalog), e.g. for `tablesim show`, and stop")
    args = ap.parse_args()
    if args.make_catalog:
        folder = Path(args.make_catalog)
        folder.mkdir(parents=True, exist_ok=True)
        print(f"wrote {folder / 'catalog'}: {', '.join(make_catalog(folder, args.texture_px))}")
        return
    folder = Path(tempfile.mkdtemp())
    names = make_catalog(folder, args.texture_px)
    camera = {"width": args.width, "height": args.height}
    presets = {}
    for mode in MODES:
        path = folder / f"{mode}.yaml"
        path.write_text(json.dumps({"scene": "table", "catalog": "catalog", "classes": names,
                                    "num_objects": args.objects, "exact": True, "repeats": True,
                                    "appearance": mode}))
        presets[mode] = load_preset(str(path), camera=camera)
    renderers = {mode: Renderer(args.width, args.height) for mode in MODES}
    render = dict.fromkeys(MODES, 0.0)
    total = dict.fromkeys(MODES, 0.0)
    try:
        for i in range(args.num):
            for mode in MODES:
                t0 = time.perf_counter()
                scene = sample_scene(presets[mode], sample_rng(args.seed, i))
                t1 = time.perf_counter()
                renderers[mode].render(scene)
                t2 = time.perf_counter()
                render[mode] += t2 - t1
                total[mode] += t2 - t0
    finally:
        for r in renderers.values():
            r.close()
    per_r = {m: s / args.num for m, s in render.items()}
    per_t = {m: s / args.num for m, s in total.items()}
    lines = ["## Appearance: textured vs hue objects", "",
             f"`python tools/bench_appearance.py --num {args.num} --objects {args.objects} --width {args.width} "
             f"--height {args.height} --texture-px {args.texture_px}` — the same {args.num} scenes of "
             f"{args.objects} imported objects (a textured OBJ box, a GLB cylinder, a PLY sphere with vertex colours "
             f"baked; textures {args.texture_px} px) in each appearance, one `Renderer` per row, rows interleaved "
             f"sample by sample, on {machine()}.", "",
             "| appearance | render s / image | ratio to hue | whole sample s | ratio to hue |",
             "|---|---:|---:|---:|---:|"]
    lines += [f"| {m} | {per_r[m]:.3f} | {per_r[m] / per_r['hue']:.2f} | {per_t[m]:.3f} | "
              f"{per_t[m] / per_t['hue']:.2f} |" for m in MODES]
    lines += ["", "Render = `Renderer.render` (rgb, ids + depth, amodal masks). `texture` uploads the classes' "
              "textures once per render context (one context serves the dataset; its first colour draw is thrown "
              "away, `Renderer._warm_up`); `random_texture` paints new textures into each sample's model, and the "
              "renderer uploads just those (dynamic textures, `tablesim.render.DYNAMIC_TEXTURE_PREFIX`) into the "
              "context it has: before that, a new context per sample (and its throw-away draw) made it 2.5x hue."]
    publish("\n".join(lines) + "\n", write=True)


if __name__ == "__main__":
    main()
