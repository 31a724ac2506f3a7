"""Your own objects: importing meshes and BOP model sets, poses in the model file's own frame, bad input.

Every input file is made here with trimesh (nothing downloaded): a PLY in millimetres whose origin lies far off
its centre, an open (non-watertight) cup in STL, a cylinder in OBJ, a BOP-style models folder.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tablesim.catalog import load_catalog
from tablesim.errors import AssetError, ConfigError
from tablesim.geometry import make_pose, project, transform
from tablesim.objects import add_objects, import_bop
from tablesim.objects.symmetry import detect_symmetries

from conftest import SMALL_CAMERA, rasterize

BOX_OFFSET_MM = np.array([200.0, -40.0, 15.0])  # the box PLY's centre, far from its file origin


def _box_mm() -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(80.0, 50.0, 30.0))
    box.apply_translation(BOX_OFFSET_MM)
    return box


def _open_cup() -> trimesh.Trimesh:
    """A 80 x 90 mm cup without its top cap (metres): open, not watertight."""
    cup = trimesh.creation.cylinder(radius=0.04, height=0.09, sections=48)
    return trimesh.Trimesh(cup.vertices, cup.faces[cup.face_normals[:, 2] < 0.5])


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("meshes")
    out = {"box": d / "box_mm.ply", "cup": d / "open_cup.stl", "can": d / "can.obj"}
    _box_mm().export(out["box"])
    _open_cup().export(out["cup"])
    trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64).export(out["can"])
    return out


@pytest.fixture(scope="module")
def catalog_dir(files, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cat") / "catalog"
    add_objects([files["box"]], root, units="mm")
    add_objects([files["cup"], files["can"]], root)
    return root


def _tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------------------------ import


def test_import_writes_a_catalog_with_the_builtin_layout(catalog_dir, files, tmp_path):
    assert {"catalog.json", "models_info.json", "meshes/box_mm.obj", "meshes/open_cup.obj"} <= set(_tree(catalog_dir))
    cat = load_catalog(catalog_dir)
    assert cat.names == ("box_mm", "open_cup", "can") and cat.category_ids == (1, 2, 3)
    box, cup = cat.get("box_mm"), cat.get("open_cup")
    assert np.allclose(box.extents, [0.08, 0.05, 0.03]) and np.allclose(box.T_obj_file[:3, 3], -BOX_OFFSET_MM / 1000)
    assert box.watertight and not cup.watertight
    for cls in cat:
        assert abs(cls.stable_probs.sum() - 1) < 1e-9 and len(cls.model_points) >= 1000
        centre = (cls.vertices.min(0) + cls.vertices.max(0)) / 2
        assert np.abs(centre).max() < 1e-6, "the model frame is the bounding-box centre"
    import mujoco  # an independent reader of the stored OBJ: MuJoCo itself, from the file

    spec = mujoco.MjSpec()
    spec.add_mesh(name="box", file=str(catalog_dir / "meshes" / "box_mm.obj"))
    vertices = spec.compile().mesh_vert
    size = np.sort(vertices.max(0) - vertices.min(0))  # MuJoCo turns a mesh to its principal axes
    assert len(vertices) == 8 and np.allclose(size, [0.03, 0.05, 0.08], atol=1e-6)
    # the same inputs give the same bytes
    again = tmp_path / "again"
    add_objects([files["box"]], again, units="mm")
    add_objects([files["cup"], files["can"]], again)
    assert _tree(again) == _tree(catalog_dir)


def test_an_open_cup_rests_upright_or_on_its_rim_or_side(catalog_dir):
    cup = load_catalog(catalog_dir).get("open_cup")
    downs = np.array([T[2, :3] for T in cup.stable_poses])  # the model axis each pose turns to point up
    assert len(cup.stable_poses) == 3
    assert any(np.allclose(d, [0, 0, 1], atol=1e-6) for d in downs) and any(np.allclose(d, [0, 0, -1]) for d in downs)
    assert cup.symmetries_continuous and np.allclose(cup.symmetries_continuous[0][0], [0, 0, 1])


def test_auto_symmetry_finds_box_cylinder_and_cube_groups_and_none_on_an_odd_shape():
    box, _ = detect_symmetries(trimesh.creation.box(extents=(0.08, 0.05, 0.03)))
    assert len(box) == 3 and all(np.isclose(np.trace(R), -1) for R in box)  # the three half turns
    cube, axes = detect_symmetries(trimesh.creation.box(extents=(0.05, 0.05, 0.05)))
    assert len(cube) == 23 and axes == []
    flips, axes = detect_symmetries(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64))
    assert axes == [(0.0, 0.0, 1.0)] and len(flips) == 1
    hexagon, axes = detect_symmetries(trimesh.creation.cylinder(radius=0.03, height=0.02, sections=6))
    assert axes == [] and sum(np.allclose(R[2], [0, 0, 1]) for R in hexagon) == 5  # 60..300 degrees about z
    odd = trimesh.util.concatenate([trimesh.creation.box(extents=(0.08, 0.05, 0.03)),
                                    trimesh.creation.box(extents=(0.02, 0.02, 0.02),
                                                         transform=make_pose(np.eye(3), [0.03, 0.02, 0.02]))])
    odd.vertices -= odd.bounds.mean(0)
    assert detect_symmetries(odd) == ([], [])


def test_declared_symmetry_modes(files, tmp_path):
    add_objects([files["can"]], tmp_path / "c", symmetry="none", names=["plain"])
    add_objects([files["can"]], tmp_path / "c", symmetry="z-continuous", names=["round"])
    cat = load_catalog(tmp_path / "c")
    assert not cat.get("plain").is_symmetric
    assert len(cat.get("round").symmetries_continuous) == 1 and len(cat.get("round").symmetries_discrete) == 1


def test_an_in_memory_mesh_with_its_own_origin_is_analysed_as_given_and_an_off_centre_one_refused(files, tmp_path):
    """``prepare`` takes a trimesh mesh (how tools/make_meshes.py hands over the built-ins) and ``origin='keep'``
    stores a centred mesh's own coordinates with a zero file origin; the catalog loads what it wrote."""
    from tablesim.objects.collision import CollisionConfig
    from tablesim.objects.importer import prepare, write_catalog

    hull = CollisionConfig(mode="hull")
    can = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64)
    kept = prepare(can, "can", 7, symmetry="z-continuous", sets=("mine",), collision=hull, origin="keep")
    assert kept.entry["file_origin"] == [0.0, 0.0, 0.0] and kept.entry["source"]["file"] == "meshes/can.obj"
    assert kept.entry["collision"] == "hull" and kept.files == {}
    write_catalog(tmp_path / "c", [kept], ["can"])
    loaded = load_catalog(tmp_path / "c").get("can")
    assert loaded.category_id == 7 and loaded.sets == ("mine",) and not loaded.has_file_offset
    assert np.abs(loaded.vertices - can.vertices).max() < 1e-9  # its own coordinates, to the stored 1 nm
    from_file = prepare(files["can"], "can", 7, symmetry="z-continuous", collision=hull, origin="keep")
    assert from_file.entry["file_origin"] == [0.0, 0.0, 0.0]
    assert np.allclose(from_file.entry["stable_poses"], kept.entry["stable_poses"], atol=1e-6)
    off = can.copy()
    off.apply_translation([0.01, 0.0, 0.0])
    with pytest.raises(ConfigError, match=r"centred on its bounding box to keep its origin.*origin='centre'"):
        prepare(off, "off", 8, collision=hull, origin="keep")
    centred = prepare(off, "off", 8, collision=hull)  # the default re-centres and records where the origin was
    assert np.allclose(centred.entry["file_origin"], [-0.01, 0.0, 0.0])


def _bop_models(folder: Path) -> Path:
    """A BOP models folder: obj 5 (the off-centre box, mm, with its half turns about its own centre) and obj 12
    (a cylinder with a continuous z axis), as a BOP data set gives them."""
    folder.mkdir(parents=True)
    _box_mm().export(folder / "obj_000005.ply")
    can = trimesh.creation.cylinder(radius=30.0, height=100.0, sections=64)
    can.apply_translation([0.0, 0.0, 50.0])  # origin at the base, as many CAD models have it
    can.export(folder / "obj_000012.ply")
    half_turns = []
    for R in (np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):
        half_turns.append(make_pose(R, BOX_OFFSET_MM - R @ BOX_OFFSET_MM).ravel().tolist())  # about (200, -40, 15)
    info = {"5": {"diameter": 100.0, "symmetries_discrete": half_turns},
            "12": {"diameter": 116.6, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}
    (folder / "models_info.json").write_text(json.dumps(info))
    return folder


def test_import_bop_keeps_obj_ids_and_maps_its_symmetries_into_the_model_frame(tmp_path):
    models = _bop_models(tmp_path / "models")
    assert import_bop(models, tmp_path / "cat") == ["obj_000005", "obj_000012"]
    cat = load_catalog(tmp_path / "cat")
    assert cat.category_ids == (5, 12)
    box = cat.by_id(5)
    assert len(box.symmetries_discrete) == 4
    for S in box.symmetries_discrete:  # each maps the model (centred) onto itself: a rotation about the centre
        assert np.allclose(S[:3, 3], 0, atol=1e-9)
        moved = transform(S, box.vertices)
        assert np.abs(np.sort(moved, axis=0) - np.sort(box.vertices, axis=0)).max() < 1e-9
    can = cat.by_id(12)
    axis, offset = can.symmetries_continuous[0]
    assert np.allclose(axis, [0, 0, 1]) and np.allclose(offset, 0, atol=1e-9)
    from tablesim.dataset.bop import models_info

    info = models_info(cat)  # what a dataset's models/ says: the file frame again, as BOP gave it
    assert np.allclose(np.reshape(info["5"]["symmetries_discrete"], (-1, 16)),
                       json.loads((models / "models_info.json").read_text())["5"]["symmetries_discrete"], atol=1e-6)
    assert np.allclose([info["12"]["min_x"], info["12"]["min_z"]], [-30.0, 0.0], atol=1e-6)
    with pytest.raises(ConfigError, match="obj_000005.ply: expected a new class name"):
        import_bop(models, tmp_path / "cat")


# --------------------------------------------------------------------------------------------- bad input


def test_bad_input_is_a_clear_error_naming_the_file_and_leaves_the_catalog_as_it_was(catalog_dir, files, tmp_path):
    before = _tree(catalog_dir)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    flat = tmp_path / "flat.stl"
    trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]]).export(flat)
    cases = [
        (tmp_path / "missing.obj", AssetError, "expected a mesh file at .*missing.obj, found none"),
        (garbage, AssetError, "garbage.ply"),
        (empty, AssetError, "empty.obj"),
        (flat, AssetError, "flat.stl, found a flat or degenerate one"),
        (files["box"], AssetError, r"box_mm.ply, found 80 m with --units m; .*pass --units mm"),  # mm read as m
    ]
    for path, error, message in cases:
        with pytest.raises(error, match=message):
            add_objects([files["can"], path], catalog_dir, names=["fine", "bad"])  # one good file, one bad
    with pytest.raises(ConfigError, match=r"can.obj: expected a new class name, found 'can' already in"):
        add_objects([files["can"]], catalog_dir)
    with pytest.raises(ConfigError, match="expected --units one of"):
        add_objects([files["can"]], catalog_dir, units="inch", names=["x"])
    assert _tree(catalog_dir) == before
    with pytest.raises(ConfigError, match="built-in"):
        from tablesim.paths import assets_dir

        add_objects([files["can"]], assets_dir(), names=["x"])


def test_builtin_meshes_are_still_checked_to_be_watertight(tmp_path, files):
    from tablesim.catalog import load_mesh

    open_obj = tmp_path / "open.obj"
    _open_cup().export(open_obj)
    with pytest.raises(AssetError, match="expected a watertight mesh"):
        load_mesh(open_obj)
    assert len(load_mesh(open_obj, solid=False)[1]) > 0


# ----------------------------------------------------------------------------------- datasets and poses


@pytest.fixture(scope="module")
def dataset(catalog_dir, tmp_path_factory):
    from tablesim.dataset.generate import GenerateConfig, generate

    d = tmp_path_factory.mktemp("ds")
    preset = d / "presets" / "mine.yaml"
    preset.parent.mkdir()
    preset.write_text(f"catalog: {catalog_dir}\nclasses: [box_mm, open_cup, can]\nnum_objects: 3\nexact: true\n"
                      "layout: spread\nrandom_arms: false\n")
    out = d / "data"
    generate(out, GenerateConfig(num=2, preset=str(preset), seed=0, split="train=0.5,val=0.5", shard_size=1,
                                 camera=dict(SMALL_CAMERA)), show_progress=False)
    return out


def test_a_preset_names_its_catalog_relative_to_its_file(catalog_dir, tmp_path):
    from tablesim.presets import load_preset

    preset = tmp_path / "p" / "mine.yaml"
    preset.parent.mkdir()
    (tmp_path / "p" / "c").symlink_to(catalog_dir)
    preset.write_text("catalog: c\nclasses: [box_mm]\n")
    loaded = load_preset(preset)
    assert Path(loaded.catalog) == (tmp_path / "p" / "c").resolve()
    assert loaded.object_catalog().names == ("box_mm", "open_cup", "can")


def test_stored_poses_reproject_the_model_file_as_given(dataset, files):
    """The BOP pose of the off-centre box projects the PLY file's own vertices (mm, origin 20 cm away) onto its
    amodal mask; the models/ PLY is that file's geometry, in its frame."""
    from tablesim.codecs import read_mask_png
    from tablesim.dataset import bop
    from tablesim.io import read_json

    original = trimesh.load(files["box"], process=False)
    model = trimesh.load(dataset / "bop" / "models" / "obj_000001.ply", process=False)  # an independent reader
    assert np.allclose(model.bounds, original.bounds, atol=1e-3)
    info = json.loads((dataset / "bop" / "models" / "models_info.json").read_text())["1"]
    assert np.allclose([info["min_x"], info["min_y"], info["min_z"]], original.bounds[0], atol=1e-6)
    for flat in info["symmetries_discrete"]:  # the half turns about the box centre, in the file's frame
        S = np.reshape(flat, (4, 4))
        assert np.allclose(S[:3, :3] @ BOX_OFFSET_MM + S[:3, 3], BOX_OFFSET_MM, atol=1e-6)
    checked = 0
    for scene in sorted((dataset / "bop").glob("*/0000*")):
        gts, cams = bop.load_scene_gt(scene / "scene_gt.json"), bop.load_scene_camera(scene / "scene_camera.json")
        for im_id, entries in gts.items():
            for gt_id, gt in enumerate(entries):
                if gt["obj_id"] != 1:
                    continue
                T = make_pose(gt["cam_R_m2c"], gt["cam_t_m2c"].ravel() / 1000)
                uv = project(cams[im_id]["cam_K"], transform(T, original.vertices / 1000))
                mask = read_mask_png(scene / "mask" / f"{im_id:06d}_{gt_id:06d}.png")
                raster = rasterize(uv, original.faces, mask.shape)
                assert (raster & mask).sum() / (raster | mask).sum() >= 0.95
                checked += 1
    assert checked == 2
    coco = read_json(dataset / "coco" / "train.json")
    box_ann = next(a for a in coco["annotations"] if a["category_id"] == 1)
    record = read_json(dataset / "records" / "0000000.json")
    T_obj = np.reshape(next(o for o in record["objects"] if o["category_id"] == 1)["T_cam_obj"], (4, 4))
    assert np.allclose(np.asarray(box_ann["T_cam_obj"]), T_obj @ make_pose(np.eye(3), -BOX_OFFSET_MM / 1000))


def test_the_reader_check_and_evaluate_use_the_datasets_catalog(dataset, catalog_dir):
    from tablesim.dataset.check import run_check
    from tablesim.dataset.reader import DatasetReader
    from tablesim.io import read_json

    manifest = read_json(dataset / "dataset.json")
    assert manifest["catalog"] == str(catalog_dir.resolve())
    reader = DatasetReader(dataset)
    assert reader.catalog.names == ("box_mm", "open_cup", "can")
    for sample in reader.split("train"):
        record = read_json(dataset / "records" / f"{sample.image_id - 1:07d}.json")
        for gt, obj in zip(sample.gts, record["objects"], strict=True):
            assert np.allclose(gt.T_cam_obj.ravel(), obj["T_cam_obj"], atol=1e-6), "back in the model frame"
    assert run_check(dataset) == 0
    from tablesim.eval.harness import EvalConfig, evaluate

    report = evaluate(EvalConfig(data=str(dataset), split="val", segmenter="gt", pose=("mask",)),
                      dataset.parent / "eval", show_progress=False)
    print(sorted(report))


def test_amodal_masks_of_imported_models_equal_their_projection(catalog_dir):
    """At 320x240 (the objects some 300 px each), the open cup included: IoU >= 0.99 under MuJoCo's fill rule."""
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    preset = load_preset("thesis", camera={"width": 320, "height": 240}, catalog=str(catalog_dir),
                         classes=("box_mm", "open_cup", "can"), num_objects=3, exact=True, random_arms=False)
    with Renderer(320, 240) as renderer:
        frame = renderer.render(sample_scene(preset, sample_rng(5, 0)))
    cat = load_catalog(catalog_dir)
    assert sorted(o.label for o in frame.objects) == ["box_mm", "can", "open_cup"]
    for o in frame.objects:
        cls = cat.get(o.label)
        amodal = frame.amodal_mask(o.instance_id)
        raster = rasterize(project(frame.camera.K, transform(o.T_cam_obj, cls.vertices)), cls.faces, frame.shape)
        assert raster.sum() > 150
        assert (raster & amodal).sum() / (raster | amodal).sum() >= 0.99, o.label


def test_cli_objects_add_list_show(files, tmp_path, capsys):
    from PIL import Image

    from tablesim.cli import main

    root = tmp_path / "cli"
    assert main(["objects", "add", str(files["box"]), "--units", "mm", "--name", "crate", "--catalog", str(root)]) == 0
    assert main(["objects", "list", "--catalog", str(root)]) == 0
    assert "crate" in capsys.readouterr().out
    png = tmp_path / "crate.png"
    assert main(["objects", "show", "crate", "--catalog", str(root), "--out", str(png)]) == 0
    image = np.asarray(Image.open(png).convert("RGB"))  # read by another library than the writer's
    assert image.shape == (256 * 3, 1024, 3) and image.std() > 10  # 4 views, then 6 stable poses in 2 rows
    assert main(["objects", "add", str(files["box"]), "--catalog", str(root)]) == 2  # mm read as m: refused
    assert "--units mm" in capsys.readouterr().err
    assert main(["objects", "add", str(files["box"]), "--units", "mm", "--name", "crate2", "--origin", "keep",
                 "--catalog", str(root)]) == 2  # its origin is a corner: it cannot keep it
    assert "keep its origin" in capsys.readouterr().err
    assert main(["objects", "add", str(files["can"]), "--origin", "keep", "--catalog", str(root)]) == 0
    entry = {c["name"]: c for c in json.loads((root / "catalog.json").read_text())["classes"]}
    assert entry["can"]["file_origin"] == [0.0, 0.0, 0.0] and entry["crate"]["file_origin"] != [0.0, 0.0, 0.0]


def test_the_diameter_of_a_dense_scan_is_exact_without_an_all_pairs_matrix():
    from tablesim.catalog import mesh_diameter

    ellipsoid = trimesh.creation.icosphere(subdivisions=6, radius=0.04)  # 40962 hull vertices, poles on z
    ellipsoid.vertices *= [1.0, 0.7, 1.3]
    assert abs(mesh_diameter(ellipsoid.vertices) - 2 * 1.3 * 0.04) < 1e-12


def test_the_env_draws_its_presets_imported_objects(catalog_dir, tmp_path):
    from gymnasium.utils.env_checker import check_env

    from tablesim.envs.tabletop import TableTopEnv

    preset = tmp_path / "mine.yaml"
    preset.write_text(f"catalog: {catalog_dir}\nclasses: [box_mm, open_cup, can]\nnum_objects: 3\nexact: true\n")
    env = TableTopEnv(preset=str(preset), obs_mode="state", width=160, height=120)
    _, info = env.reset(seed=0)
    assert env.catalog.names == ("box_mm", "open_cup", "can")
    assert sorted(o.cls.name for o in env.scene.objects) == ["box_mm", "can", "open_cup"]
    check_env(env)
    env.close()
