"""Appearance modes: an imported object's own texture (OBJ+MTL+PNG, GLB, PLY vertex colours), random textures per
sample, and hue, the thesis' default; masks never change with the look; the records say which look was drawn.

Every input file is made here with trimesh (OBJ+MTL+PNG, GLB, PLY with a ``TextureFile``, PLY with vertex colours,
STL): a box whose texture has four quadrants (red top-left, blue
bottom-right, green elsewhere) and whose UVs put its +z face in the red quadrant and every other face in the blue
one, so a texture drawn upside down or mirrored shows green.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.ndimage import binary_erosion

from tablesim.catalog import clear_catalog_cache, load_catalog
from tablesim.dataset.check import check_dataset
from tablesim.dataset.check.content import mean_hue
from tablesim.dataset.generate import GenerateConfig, generate
from tablesim.errors import AppearanceWarning, ConfigError
from tablesim.geometry import hue_distance, project, transform
from tablesim.objects import add_objects
from tablesim.presets import load_preset
from tablesim.seeding import sample_rng

from conftest import SMALL_CAMERA, rasterize

RED, GREEN, BLUE = (220, 30, 30), (30, 200, 30), (30, 30, 220)
HUE = {"red": 0.0, "blue": 240.0}
EXTENTS = (0.12, 0.10, 0.08)  # m


def quadrant_texture(side: int = 16) -> np.ndarray:
    img = np.empty((side, side, 3), np.uint8)
    img[:] = GREEN
    img[: side // 2, : side // 2] = RED  # top-left (v high, u low)
    img[side // 2:, side // 2:] = BLUE  # bottom-right (v low, u high)
    return img


def textured_box() -> trimesh.Trimesh:
    """A box with 4 vertices per face: its +z face maps into the red quadrant, the others into the blue one."""
    half = np.asarray(EXTENTS) / 2
    verts, faces, uvs = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            a, b = [k for k in range(3) if k != axis]
            corners = []
            for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[a], p[b] = sign * half[axis], s * half[a], t * half[b]
                corners.append(p)
            c = np.array(corners)
            k = len(verts)
            quad = [[k, k + 1, k + 2], [k, k + 2, k + 3]]
            if np.cross(c[1] - c[0], c[2] - c[0])[axis] * sign < 0:
                quad = [f[::-1] for f in quad]
            verts += corners
            faces += quad
            top = axis == 2 and sign > 0
            u0, v0 = (0.05, 0.55) if top else (0.55, 0.05)
            uvs += [[u0 + 0.4 * (s > 0), v0 + 0.4 * (t > 0)] for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    visual = trimesh.visual.TextureVisuals(uv=np.array(uvs), image=Image.fromarray(quadrant_texture()))
    return trimesh.Trimesh(np.array(verts), np.array(faces), visual=visual, process=False)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("looks")
    out = {"obj": d / "obj" / "tbox.obj", "glb": d / "gbox.glb", "ply": d / "vbox.ply", "gone": d / "gone" / "mbox.obj",
           "plain": d / "plain.stl"}
    for k in ("obj", "gone"):
        out[k].parent.mkdir()
        textured_box().export(out[k])
    textured_box().export(out["glb"])
    for name, texture in (("pbox", "pbox.png"), ("uvonly", None)):  # a PLY naming its texture; one with UVs only
        out[name] = d / f"{name}.ply"
        textured_box().export(out[name])
        if texture:
            out[name].write_bytes(out[name].read_bytes().replace(b"element vertex", f"comment TextureFile {texture}\n"
                                                                 "element vertex".encode(), 1))
            Image.fromarray(quadrant_texture()).save(d / texture)
    (out["gone"].parent / "material_0.png").unlink()  # the MTL names it; it is not there
    box = trimesh.creation.box(extents=EXTENTS)
    box.visual.vertex_colors = np.where((box.vertices[:, 2] > 0)[:, None], [*RED, 255], [*BLUE, 255]).astype(np.uint8)
    box.export(out["ply"])
    trimesh.creation.box(extents=(0.05, 0.06, 0.07)).export(out["plain"])
    return out


@pytest.fixture(scope="module")
def catalog_dir(files, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cat") / "catalog"
    add_objects([files["obj"], files["glb"], files["ply"], files["plain"], files["pbox"], files["uvonly"]], root)
    return root


def _preset(tmp_path: Path, catalog_dir: Path, appearance: str, name: str = "p", **fields) -> Path:
    body = {"scene": "table", "catalog": str(catalog_dir), "classes": ["tbox", "gbox", "plain"], "num_objects": 3,
            "exact": True, "layout": "spread", "random_arms": False, "appearance": appearance, "camera": SMALL_CAMERA,
            **fields}
    path = tmp_path / f"{name}_{appearance}.yaml"
    path.write_text(json.dumps(body))  # JSON is YAML
    return path


def _region_hue(rgb, mask):
    hue, frac = mean_hue(rgb, binary_erosion(mask))  # off the edges, where faces and background blend
    return hue, frac, int(binary_erosion(mask).sum())


# -------------------------------------------------------------------------------------------------- import


def test_import_keeps_texture_uvs_and_bakes_vertex_colours(catalog_dir):
    cat = load_catalog(catalog_dir)
    entry = {c["name"]: c for c in json.loads((catalog_dir / "catalog.json").read_text())["classes"]}
    assert entry["tbox"]["texture"]["from"] == "texture material_0.png"
    assert entry["gbox"]["texture"]["from"] == "embedded texture" and "texture" not in entry["plain"]
    assert entry["pbox"]["texture"]["from"] == "texture pbox.png"
    assert "texture" not in entry["uvonly"], "UVs without an image named are no look (trimesh invents a placeholder)"
    for name in ("tbox", "gbox", "pbox"):
        cls = cat.get(name)
        assert np.array_equal(cls.texture_image, quadrant_texture()), "the image is stored as given"
        up = cls.mesh.face_normals[:, 2] > 0.9
        assert up.sum() == 2 and cls.face_uv.shape == (len(cls.faces), 3, 2)
        assert (cls.face_uv[up, :, 0] < 0.5).all() and (cls.face_uv[up, :, 1] > 0.5).all(), "+z face: red quadrant"
        assert (cls.face_uv[~up, :, 0] > 0.5).all() and (cls.face_uv[~up, :, 1] < 0.5).all()
    ply = cat.get("vbox")
    assert "vertex colours" in entry["vbox"]["texture"]["from"]
    h, w = ply.texture_image.shape[:2]
    texel = ply.texture_image[((1 - ply.face_uv[:, 0, 1]) * h).astype(int), (ply.face_uv[:, 0, 0] * w).astype(int)]
    up = ply.mesh.face_normals[:, 2] > 0.9
    assert (texel[up] == RED).all(), "a face whose corners are all red bakes to red"
    assert (np.abs(texel[~up & (ply.mesh.face_normals[:, 2] < -0.9)].astype(int) - BLUE) <= 1).all()
    assert cat.get("plain").texture is None and cat.get("plain").face_uv is None


def test_a_missing_texture_file_warns_naming_it_and_the_class_falls_back_to_hue(files, catalog_dir, tmp_path):
    root = tmp_path / "cat"
    with pytest.warns(AppearanceWarning, match=r"material_0\.png"):
        add_objects([files["gone"]], root)
    assert load_catalog(root).get("mbox").texture is None
    copy = tmp_path / "copy"  # a catalog whose texture file was deleted after the import
    shutil.copytree(catalog_dir, copy)
    (copy / "textures" / "gbox.png").unlink()
    clear_catalog_cache()
    with pytest.warns(AppearanceWarning, match=r"gbox\.png"):
        cat = load_catalog(copy)
    assert cat.get("gbox").texture is None and cat.get("tbox").texture is not None
    from tablesim.scene import sample_scene

    scene = sample_scene(load_preset(_preset(tmp_path, copy, "texture")), sample_rng(0, 0))
    assert sorted(o.appearance for o in scene.objects) == ["hue", "hue", "texture"]  # gbox and plain fall back


def test_an_unknown_appearance_is_a_clear_error(tmp_path, catalog_dir):
    with pytest.raises(ConfigError, match=r"unknown appearance 'glossy'; expected one of: hue, random_texture"):
        load_preset(_preset(tmp_path, catalog_dir, "glossy"))


# -------------------------------------------------------------------------------------------------- rendering


@pytest.mark.parametrize("name", ["tbox", "gbox"])
def test_a_textured_box_shows_its_texture_colours_on_the_right_faces(name, catalog_dir, tmp_path):
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene

    camera = {"width": 200, "height": 150, "fy": 300.0}
    preset = load_preset(_preset(tmp_path, catalog_dir, "texture", classes=[name], num_objects=1, layout="clutter",
                                 random_lights=False, camera=camera))
    cls = load_catalog(catalog_dir).get(name)
    up = cls.mesh.face_normals[:, 2] > 0.9
    seen = set()
    with Renderer(camera["width"], camera["height"]) as renderer:
        for seed in range(12):
            frame = renderer.render(sample_scene(preset, sample_rng(seed, 0)))
            o = frame.objects[0]
            uv = project(frame.camera.K, transform(o.T_cam_obj, cls.vertices))
            visible = frame.instances == 1
            red = rasterize(uv, cls.faces[up], visible.shape) & visible
            for colour, region in (("red", red), ("blue", visible & ~red)):
                hue, frac, n = _region_hue(frame.rgb, region)
                if n < 15:
                    continue
                seen.add(colour)
                assert frac > 0.9 and float(hue_distance(hue, HUE[colour])) < 20, (seed, colour, hue, frac)
            if seen == {"red", "blue"}:
                break
    assert seen == {"red", "blue"}, "some draw shows both the +z face and another face"


def test_masks_and_depth_are_the_same_in_every_appearance_redraws_included(catalog_dir, tmp_path, renderer,
                                                                           monkeypatch):
    import tablesim.scene as scene_module

    problems = scene_module.Scene.problems
    calls = []

    def first_draw_invalid(self):  # every sample's first draw is redrawn: the streams must agree after it too
        calls.append(1)
        return ["forced redraw"] if len(calls) == 1 else problems(self)

    monkeypatch.setattr(scene_module.Scene, "problems", first_draw_invalid)
    frames, looks = {}, {}
    for mode in ("hue", "texture", "random_texture"):
        calls.clear()
        scene = scene_module.sample_scene(load_preset(_preset(tmp_path, catalog_dir, mode)), sample_rng(3, 0))
        assert len(calls) == 2
        frames[mode], looks[mode] = renderer.render(scene), [o.appearance for o in scene.objects]
    assert looks["texture"].count("texture") == 2 and "hue" in looks["texture"], "plain falls back to its hue"
    assert set(looks["random_texture"]) == {"random_texture"}
    for mode in ("texture", "random_texture"):
        assert np.array_equal(frames[mode].instances, frames["hue"].instances)
        assert np.array_equal(frames[mode].amodal, frames["hue"].amodal)
        assert np.array_equal(frames[mode].depth, frames["hue"].depth)
        textured = np.isin(frames["hue"].instances, [i + 1 for i, look in enumerate(looks[mode]) if look != "hue"])
        assert (frames[mode].rgb[textured] != frames["hue"].rgb[textured]).any(axis=-1).mean() > 0.5


# -------------------------------------------------------------------------------------------------- datasets


def _generate(out: Path, preset: Path, workers: int = 1, num: int = 2) -> Path:
    cfg = GenerateConfig(num=num, preset=str(preset), seed=5, split="train=1.0", shard_size=1)
    generate(out, cfg, workers=workers, show_progress=False)
    return out


def _digests(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*.png"))}


@pytest.fixture(scope="module")
def random_sets(catalog_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("rnd")
    preset = _preset(d, catalog_dir, "random_texture")
    return _generate(d / "one", preset), _generate(d / "two", preset, workers=2)


def test_random_textures_differ_per_sample_and_are_the_same_bytes_with_two_workers(random_sets, catalog_dir, tmp_path):
    from tablesim.scene import sample_scene

    one, two = random_sets
    assert _digests(one) == _digests(two) and len(_digests(one)) > 0
    preset = load_preset(_preset(tmp_path, catalog_dir, "random_texture"))
    drawn = [sample_scene(preset, sample_rng(5, i)).object_textures for i in range(2)]
    assert drawn[0] != drawn[1] and len(set(drawn[0])) == len(drawn[0]), "per object, per sample"
    records = [json.loads(p.read_text()) for p in sorted((one / "records").glob("0*.json"))]
    assert {r["appearance"] for r in records} == {"random_texture"}
    assert json.loads((one / "dataset.json").read_text())["tablesim_appearance"] == "random_texture"
    assert check_dataset(one) == []


def test_a_texture_dataset_records_its_appearance_and_passes_the_checker(catalog_dir, tmp_path):
    from tablesim.eval.harness import EvalConfig, evaluate

    root = _generate(tmp_path / "ds", _preset(tmp_path, catalog_dir, "texture"), num=2)
    coco = json.loads((root / "coco" / "train.json").read_text())
    assert {im["tablesim_appearance"] for im in coco["images"]} == {"texture"}
    names = {c["id"]: c["name"] for c in coco["categories"]}
    fell_back = {names[a["category_id"]] for a in coco["annotations"] if a.get("tablesim_appearance") == "hue"}
    assert fell_back == {"plain"}, "per object where it fell back"
    cams = json.loads((root / "bop" / "train" / "000000" / "scene_camera.json").read_text())
    gts = json.loads((root / "bop" / "train" / "000000" / "scene_gt.json").read_text())
    assert {c["tablesim_appearance"] for c in cams.values()} == {"texture"}
    assert {g.get("tablesim_appearance") for v in gts.values() for g in v} == {None, "hue"}
    assert check_dataset(root) == []
    with pytest.raises(ConfigError, match=r"color segmenter finds objects by their unique hues.*appearance: texture"):
        evaluate(EvalConfig(data=str(root), split="train", segmenter="color"), tmp_path / "eval", show_progress=False)


def test_a_simplified_drawn_mesh_falls_back_to_hue_and_random_uvs_follow_the_drawn_faces(catalog_dir):
    from dataclasses import replace

    from tablesim.appearance import look_of, mesh_uv

    cls = load_catalog(catalog_dir).get("tbox")
    assert look_of(cls, "texture") == "texture"
    drawn = (cls.vertices.copy(), cls.faces[:-2].copy())  # as if simplified at import: its UVs are gone
    simplified = replace(cls, visual=drawn)
    assert look_of(simplified, "texture") == "hue" and mesh_uv(simplified, "texture") is None
    assert mesh_uv(simplified, "random_texture").shape == (len(drawn[1]), 3, 2)
