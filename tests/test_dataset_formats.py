"""COCO and BOP writers/loaders on a few real 160x120 clutter samples (one object made fully occluded)."""

from __future__ import annotations

import dataclasses
import json
import random

import cv2
import numpy as np
import pytest
import trimesh
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO

from tablesim.catalog import load_catalog
from tablesim.codecs import uncompressed_rle
from tablesim.dataset import bop, coco
from tablesim.dataset.files import BOP_DIR, COCO_DIR, parse_split, sample_paths, split_ranges
from tablesim.dataset.sample import write_sample
from tablesim.errors import DatasetError
from tablesim.geometry import mask_bbox
from tablesim.io import read_png

from conftest import SMALL_CAMERA, rasterize

NUM = 3
SPLIT = "train=0.67,val=0.33"  # train: samples 0, 1; val: sample 2
SEED = 11
HIDDEN = (0, 1)  # (sample, instance id) made fully occluded


def _hide(frame, instance_id: int):
    """The frame with one instance fully occluded: its pixels become background, its GT says so."""
    instances = np.where(frame.instances == instance_id, 0, frame.instances).astype(np.int32)
    objects = tuple(
        dataclasses.replace(o, px_count_visib=0, visib_fract=0.0, bbox_visib=(0, 0, 0, 0))
        if o.instance_id == instance_id else o
        for o in frame.objects
    )
    return dataclasses.replace(frame, instances=instances, objects=objects)


def _write_annotations(root, records, catalog, polygons=False):
    by_split: dict[str, list] = {}
    for r in records:
        by_split.setdefault(r["split"], []).append(r)
    for split, recs in by_split.items():
        coco.write_coco(root / COCO_DIR / f"{split}.json", coco.build_coco(recs, catalog, root, polygons=polygons))
    bop_root = root / BOP_DIR
    bop.write_models(bop_root, catalog)
    bop.write_camera(bop_root, records[0])
    scenes: dict[tuple, list] = {}
    for r in records:
        scenes.setdefault((r["split"], r["scene_id"]), []).append(r)
    for (split, scene_id), recs in scenes.items():
        bop.write_scene(bop_root, split, scene_id, recs, categories=coco.coco_categories(catalog),
                        canonical=bop.canonical_obj_ids(catalog))
    for split, recs in by_split.items():
        bop.write_targets(bop_root, split, recs)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, renderer):
    from tablesim.presets import load_preset
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    root = tmp_path_factory.mktemp("formats")
    preset = load_preset("clutter", camera=dict(SMALL_CAMERA))
    ranges = split_ranges(NUM, parse_split(SPLIT))
    catalog = load_catalog()
    records, frames = [], []
    for i in range(NUM):
        frame = renderer.render(sample_scene(preset, sample_rng(SEED, i)))
        if i == HIDDEN[0]:
            frame = _hide(frame, HIDDEN[1])
        records.append(write_sample(root, frame, sample_paths(i, ranges)))
        frames.append(frame)
    _write_annotations(root, records, catalog)
    return {"root": root, "records": records, "frames": frames, "catalog": catalog}


def _mask(root, rel) -> np.ndarray:
    return read_png(root / rel, expect="gray") > 0


def _records_of(dataset, split):
    return [r for r in dataset["records"] if r["split"] == split]


# ------------------------------------------------------------------------------------------------------- COCO


def test_coco_round_trip_reproduces_masks_areas_and_boxes(dataset):
    root, catalog = dataset["root"], dataset["catalog"]
    all_ann_ids = []
    for split in ("train", "val"):
        c = coco.load_coco(root / COCO_DIR / f"{split}.json")
        cats = c.loadCats(c.getCatIds())
        assert [k["id"] for k in cats] == list(range(1, len(catalog) + 1))
        assert [k["name"] for k in cats] == list(catalog.names)
        recs = {r["index"] + 1: r for r in _records_of(dataset, split)}
        assert sorted(c.getImgIds()) == sorted(recs)
        ann_ids = [a["id"] for a in c.dataset["annotations"]]
        assert ann_ids == list(range(1, len(ann_ids) + 1))
        all_ann_ids.append(ann_ids)
        n_visible = sum(o["px_count_visib"] > 0 for r in recs.values() for o in r["objects"])
        assert len(ann_ids) == n_visible
        for ann in c.dataset["annotations"]:
            r = recs[ann["image_id"]]
            obj = r["objects"][ann["gt_id"]]
            truth = _mask(root, obj["mask_visib"])
            decoded = c.annToMask(ann).astype(bool)
            assert np.array_equal(decoded, truth)
            assert ann["area"] == int(truth.sum()) > 0
            assert ann["bbox"] == list(mask_bbox(truth))
            assert ann["bbox_amodal"] == list(mask_bbox(_mask(root, obj["mask"])))
            assert ann["category_id"] == obj["category_id"] and ann["iscrowd"] == 0
            assert ann["tablesim_instance_id"] == obj["instance_id"] == ann["gt_id"] + 1
            assert np.allclose(np.array(ann["T_cam_obj"]).ravel(), obj["T_cam_obj"])
            assert 0 < ann["visib_fract"] <= 1 and isinstance(ann["hue"], float)
    assert all(ids[0] == 1 for ids in all_ann_ids)


#: names other tools reserve: COCO's own annotation keys (only as COCO means them) and FiftyOne's Detection
#: attributes and names its COCO importer refuses ("Invalid attribute name 'instance_id'").
RESERVED = {"id", "attributes", "label", "bounding_box", "mask", "mask_path", "confidence", "index", "tags",
            "instance", "instance_id", "score", "filepath", "metadata"}
COCO_KEYS = {"id", "image_id", "category_id", "segmentation", "area", "bbox", "iscrowd"}


def test_coco_extra_fields_clash_with_no_reserved_name(dataset):
    for split in ("train", "val"):
        data = json.loads((dataset["root"] / COCO_DIR / f"{split}.json").read_text())
        for ann in data["annotations"]:
            assert set(ann) - COCO_KEYS == {"T_cam_obj", "visib_fract", "bbox_amodal", "hue", "tablesim_instance_id",
                                            "gt_id"}
            assert not (set(ann) - COCO_KEYS) & RESERVED


def test_coco_images_point_at_the_stored_files(dataset):
    root = dataset["root"]
    data = json.loads((root / COCO_DIR / "train.json").read_text())
    for image, r in zip(data["images"], _records_of(dataset, "train")):
        assert image["id"] == r["index"] + 1 and image["file_name"] == r["rgb"]
        assert (image["width"], image["height"]) == (160, 120)
        assert read_png(root / image["file_name"], expect="rgb").shape == (120, 160, 3)
        assert read_png(root / image["depth_file"], expect="depth").shape == (120, 160)
        assert np.allclose(np.array(image["cam_K"]).ravel(), r["cam_K"]) and np.array(image["cam_K"]).shape == (3, 3)
        assert np.array(image["T_world_cam"]).shape == (4, 4)
        assert image["depth_scale"] == r["depth_scale"]
        assert (image["split"], image["scene_id"], image["im_id"]) == ("train", r["scene_id"], r["im_id"])


def test_invisible_objects_get_no_annotation(dataset):
    root = dataset["root"]
    hidden_record = dataset["records"][HIDDEN[0]]
    hidden = hidden_record["objects"][HIDDEN[1] - 1]
    assert hidden["px_count_visib"] == 0 and hidden["px_count_all"] > 0
    assert not _mask(root, hidden["mask_visib"]).any()
    c = coco.load_coco(root / COCO_DIR / f"{hidden_record['split']}.json")
    anns = c.loadAnns(c.getAnnIds(imgIds=[hidden_record["index"] + 1]))
    gt_ids = {a["gt_id"] for a in anns}
    assert hidden["gt_id"] not in gt_ids
    assert gt_ids == {o["gt_id"] for o in hidden_record["objects"] if o["px_count_visib"] > 0}
    # its pose stays in the BOP ground truth
    scene = bop.scene_dir(root / BOP_DIR, hidden_record["split"], hidden_record["scene_id"])
    gts = bop.load_scene_gt(scene / "scene_gt.json")[hidden_record["im_id"]]
    assert len(gts) == len(hidden_record["objects"])
    info = bop.load_scene_gt_info(scene / "scene_gt_info.json")[hidden_record["im_id"]][hidden["gt_id"]]
    assert info["px_count_visib"] == 0 and info["bbox_visib"] == [-1, -1, -1, -1]


def test_polygon_mode_loads_and_matches_the_masks(dataset, tmp_path):
    root, catalog = dataset["root"], dataset["catalog"]
    recs = _records_of(dataset, "train")
    path = coco.write_coco(tmp_path / "poly.json", coco.build_coco(recs, catalog, root, polygons=True))
    c = coco.load_coco(path)
    by_id = {r["index"] + 1: r for r in recs}
    assert c.dataset["annotations"]
    for ann in c.dataset["annotations"]:
        assert isinstance(ann["segmentation"], list) and ann["segmentation"]
        assert all(len(p) >= 6 and len(p) % 2 == 0 for p in ann["segmentation"])
        truth = _mask(root, by_id[ann["image_id"]]["objects"][ann["gt_id"]]["mask_visib"])
        decoded = c.annToMask(ann).astype(bool)
        iou = (decoded & truth).sum() / (decoded | truth).sum()
        assert iou >= 0.9, (ann["id"], iou)


def test_polygons_are_exact_for_masks_without_holes():
    mask = np.zeros((20, 30), bool)
    mask[3:9, 4:12] = True
    mask[9:15, 10:11] = True  # a one-pixel-wide stem
    mask[0, 29] = True  # a single pixel in the corner
    polys = coco.mask_to_polygons(mask)
    assert len(polys) == 2 and all(len(p) >= 8 for p in polys)
    decoded = mask_utils.decode(mask_utils.merge(mask_utils.frPyObjects(polys, 20, 30))).astype(bool)
    assert np.array_equal(decoded, mask)
    ring = np.zeros((20, 30), bool)
    ring[2:12, 2:12] = True
    ring[5:8, 5:8] = False  # holes are filled (documented)
    decoded = mask_utils.decode(mask_utils.merge(mask_utils.frPyObjects(coco.mask_to_polygons(ring), 20, 30)))
    assert decoded.sum() == 100
    assert coco.mask_to_polygons(np.zeros((4, 4), bool)) == []


def test_rle_counts_equal_bops_uncompressed_rle():
    rng = np.random.default_rng(3)
    for k in range(50):
        mask = rng.random((17, 23)) < (0.02 * k)
        mask[0, 0] = k % 2 == 1  # runs starting with foreground (a leading 0 count) too
        assert bop.rle_counts(_rle(mask)["counts"]) == uncompressed_rle(mask)["counts"]
        assert np.array_equal(mask_utils.decode(mask_utils.frPyObjects(uncompressed_rle(mask), 17, 23)), mask)


def test_coco_skips_a_constructed_invisible_record():
    catalog = load_catalog()
    H, W = 8, 10
    visible = np.zeros((H, W), bool)
    visible[2:4, 3:6] = True

    def obj(gt, mask):
        return {"gt_id": gt, "instance_id": gt + 1, "category_id": 1, "hue": 10.0, "T_cam_obj": np.eye(4).ravel(),
                "px_count_visib": int(mask.sum()), "visib_fract": float(mask.any()), "bbox_obj": [0, 0, 1, 1],
                "bbox_visib": list(mask_bbox(mask)), "rle_visib": _rle(mask)}

    record = {"index": 4, "rgb": "a.png", "depth": "d.png", "width": W, "height": H, "depth_scale": 0.125,
              "cam_K": np.eye(3).ravel(), "T_world_cam": np.eye(4).ravel(), "split": "train", "scene_id": 0,
              "im_id": 4, "objects": [obj(0, np.zeros((H, W), bool)), obj(1, visible)]}
    data = coco.build_coco([record], catalog, None)
    assert [a["gt_id"] for a in data["annotations"]] == [1]
    assert data["annotations"][0]["id"] == 1 and data["images"][0]["id"] == 5
    bad = dict(record, objects=[dict(obj(1, visible), px_count_visib=5)])
    with pytest.raises(DatasetError, match="px_count_visib"):
        coco.build_coco([bad], catalog, None)
    with pytest.raises(DatasetError, match="twice"):
        coco.build_coco([record, record], catalog, None)


def _rle(mask):
    r = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(s) for s in r["size"]], "counts": r["counts"].decode("ascii")}


def test_coco_output_is_deterministic(dataset, tmp_path):
    root, catalog = dataset["root"], dataset["catalog"]
    recs = _records_of(dataset, "train")
    shuffled = list(reversed(recs))
    a = coco.write_coco(tmp_path / "a.json", coco.build_coco(recs, catalog, root))
    b = coco.write_coco(tmp_path / "b.json", coco.build_coco(shuffled, catalog, root))
    assert a.read_bytes() == b.read_bytes() == (root / COCO_DIR / "train.json").read_bytes()


def test_load_coco_names_the_bad_file(tmp_path):
    with pytest.raises(DatasetError, match="missing.json"):
        coco.load_coco(tmp_path / "missing.json")
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text('{"images": [')
    with pytest.raises(DatasetError, match="corrupt.json"):
        coco.load_coco(corrupt)
    not_coco = tmp_path / "not_coco.json"
    not_coco.write_text(json.dumps({"images": [], "categories": []}))
    with pytest.raises(DatasetError, match="not_coco.json.*annotations"):
        coco.load_coco(not_coco)
    bad_ann = tmp_path / "bad_ann.json"
    bad_ann.write_text(json.dumps({"images": [{"id": 1, "file_name": "x", "width": 2, "height": 2}],
                                   "categories": [{"id": 1, "name": "a"}], "annotations": [{"id": 1}]}))
    with pytest.raises(DatasetError, match="bad_ann.json"):
        coco.load_coco(bad_ann)


# -------------------------------------------------------------------------------------------------------- BOP


def _scene(dataset, r):
    return bop.scene_dir(dataset["root"] / BOP_DIR, r["split"], r["scene_id"])


def test_bop_files_parse_with_the_expected_keys_and_types(dataset):
    bop_root = dataset["root"] / BOP_DIR
    cam = bop.load_json(bop_root / "camera.json")
    assert set(cam) == {"cx", "cy", "depth_scale", "fx", "fy", "height", "width"}
    assert (cam["width"], cam["height"]) == (160, 120) and cam["fy"] == pytest.approx(SMALL_CAMERA["fy"])
    assert cam["cx"] == pytest.approx(79.5) and cam["cy"] == pytest.approx(59.5)
    for r in dataset["records"]:
        scene = _scene(dataset, r)
        cams = bop.load_scene_camera(scene / "scene_camera.json")
        gts = bop.load_scene_gt(scene / "scene_gt.json")
        infos = bop.load_scene_gt_info(scene / "scene_gt_info.json")
        assert all(isinstance(k, int) for d in (cams, gts, infos) for k in d)
        c = cams[r["im_id"]]
        assert set(c) == {"cam_K", "depth_scale", "cam_R_w2c", "cam_t_w2c"}
        assert c["cam_K"].shape == (3, 3) and c["cam_R_w2c"].shape == (3, 3) and c["cam_t_w2c"].shape == (3, 1)
        assert np.allclose(c["cam_K"].ravel(), r["cam_K"]) and c["depth_scale"] == r["depth_scale"]
        assert len(gts[r["im_id"]]) == len(infos[r["im_id"]]) == len(r["objects"])
        for gt, o in zip(gts[r["im_id"]], r["objects"]):
            canonical = {bop.TRUE_ROTATION_KEY} if gt["obj_id"] in bop.canonical_obj_ids(dataset["catalog"]) else set()
            assert set(gt) == {"obj_id", "cam_R_m2c", "cam_t_m2c"} | canonical and isinstance(gt["obj_id"], int)
            assert gt["obj_id"] == o["category_id"] and gt["cam_t_m2c"].shape == (3, 1)
        for gi in infos[r["im_id"]]:
            assert set(gi) == set(bop.GT_INFO_KEYS)
            assert all(isinstance(gi[k], int) for k in ("px_count_all", "px_count_valid", "px_count_visib"))
            assert all(isinstance(v, int) for v in gi["bbox_obj"] + gi["bbox_visib"])
    raw = json.loads((_scene(dataset, dataset["records"][0]) / "scene_gt.json").read_text())
    assert list(raw) == ["0", "1"]  # str(im_id) keys, numeric order


def test_bop_poses_are_in_mm_and_compose_with_the_world_pose(dataset):
    for r in dataset["records"]:
        scene = _scene(dataset, r)
        cam = bop.load_scene_camera(scene / "scene_camera.json")[r["im_id"]]
        gts = bop.load_scene_gt(scene / "scene_gt.json")[r["im_id"]]
        T_world_cam = np.array(r["T_world_cam"]).reshape(4, 4)
        assert np.allclose(cam["cam_R_w2c"], T_world_cam[:3, :3].T)
        assert np.allclose(cam["cam_R_w2c"] @ (T_world_cam[:3, 3:] * 1000) + cam["cam_t_w2c"], 0, atol=1e-6)
        for gt, o in zip(gts, r["objects"]):
            T_cam_obj = np.array(o["T_cam_obj"]).reshape(4, 4)
            T_world_obj = np.array(o["T_world_obj"]).reshape(4, 4)
            assert np.allclose(gt["cam_t_m2c"].ravel(), 1000 * T_cam_obj[:3, 3], atol=1e-9)
            R = gt.get(bop.TRUE_ROTATION_KEY, gt["cam_R_m2c"])  # a sphere's cam_R_m2c is the identity
            assert np.allclose(R, T_cam_obj[:3, :3], atol=1e-12)
            if bop.TRUE_ROTATION_KEY in gt:
                assert np.array_equal(gt["cam_R_m2c"], np.eye(3))
            assert 300 < gt["cam_t_m2c"][2, 0] < 7000  # mm: objects are a metre or so away
            assert np.allclose(cam["cam_R_w2c"] @ T_world_obj[:3, :3], R, atol=1e-9)
            t = cam["cam_R_w2c"] @ (T_world_obj[:3, 3:] * 1000) + cam["cam_t_w2c"]
            assert np.allclose(t, gt["cam_t_m2c"], atol=1e-6)


def test_projected_ply_models_land_in_their_masks(dataset):
    """PLY (mm) + cam_K + cam_R_m2c/cam_t_m2c reproduce the amodal mask (MuJoCo's pixel-centre fill rule); for a
    sphere the simulated rotation ``tablesim_cam_R_m2c`` (its canonical identity turns the tessellated mesh, a
    3 % IoU change on a 30-pixel sphere)."""
    root = dataset["root"]
    ious = []
    for r in dataset["records"]:
        scene = _scene(dataset, r)
        K = bop.load_scene_camera(scene / "scene_camera.json")[r["im_id"]]["cam_K"]
        for gt, o in zip(bop.load_scene_gt(scene / "scene_gt.json")[r["im_id"]], r["objects"]):
            model = bop.load_ply(bop.model_path(root / BOP_DIR, gt["obj_id"]))
            p = model["pts"] @ gt.get(bop.TRUE_ROTATION_KEY, gt["cam_R_m2c"]).T + gt["cam_t_m2c"].ravel()
            assert (p[:, 2] > 0).mean() >= 0.95
            uv = p @ K.T
            uv = uv[:, :2] / uv[:, 2:]
            full = _mask(root, o["mask"])
            inside = (uv >= -0.5).all(1) & (uv < [159.5, 119.5]).all(1)
            px = np.round(uv[inside]).astype(int)
            grown = cv2.dilate(full.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            assert grown[px[:, 1], px[:, 0]].mean() >= 0.95
            drawn = rasterize(uv, model["faces"], full.shape)
            ious.append((drawn & full).sum() / max((drawn | full).sum(), 1))
    assert min(ious) >= 0.97, ious


def test_depth_png_times_depth_scale_is_the_rendered_depth_in_mm(dataset):
    for r, frame in zip(dataset["records"], dataset["frames"]):
        scale = bop.load_scene_camera(_scene(dataset, r) / "scene_camera.json")[r["im_id"]]["depth_scale"]
        depth = bop.load_depth_mm(dataset["root"] / r["depth"], scale)
        assert depth.dtype == np.float32 and depth.shape == frame.depth.shape
        assert np.abs(depth - frame.depth.astype(np.float64) * 1000).max() <= scale / 2 + 1e-3
        assert np.array_equal(depth > 0, frame.depth > 0)


def test_scene_gt_info_matches_the_masks(dataset):
    root = dataset["root"]
    for r in dataset["records"]:
        infos = bop.load_scene_gt_info(_scene(dataset, r) / "scene_gt_info.json")[r["im_id"]]
        depth = read_png(root / r["depth"], expect="depth")
        for gi, o in zip(infos, r["objects"]):
            full, vis = _mask(root, o["mask"]), _mask(root, o["mask_visib"])
            assert gi["px_count_all"] == full.sum() and gi["px_count_visib"] == vis.sum()
            assert gi["px_count_valid"] == (full & (depth > 0)).sum()
            assert gi["visib_fract"] == pytest.approx(vis.sum() / max(full.sum(), 1))
            assert gi["bbox_visib"] == (list(mask_bbox(vis)) if vis.any() else [-1, -1, -1, -1])
            assert gi["bbox_obj"] == (list(mask_bbox(full)) if full.any() else [-1, -1, -1, -1])


def test_scene_gt_coco_follows_bop(dataset):
    root = dataset["root"]
    for split, scene_id in {(r["split"], r["scene_id"]) for r in dataset["records"]}:
        scene = bop.scene_dir(root / BOP_DIR, split, scene_id)
        data = bop.load_json(scene / "scene_gt_coco.json")
        recs = {r["im_id"]: r for r in dataset["records"] if r["split"] == split and r["scene_id"] == scene_id}
        assert sorted(im["id"] for im in data["images"]) == sorted(recs)
        for im in data["images"]:
            assert (scene / im["file_name"]).is_file() and im["file_name"] == f"rgb/{im['id']:06d}.png"
        c = COCO()
        c.dataset = data
        c.createIndex()
        assert [a["id"] for a in data["annotations"]] == list(range(1, len(data["annotations"]) + 1))
        expected = [(im, o) for im in sorted(recs) for o in recs[im]["objects"]
                    if o["px_count_visib"] > 0 and o["px_count_all"] > 0]
        assert len(data["annotations"]) == len(expected)
        for ann, (im_id, o) in zip(data["annotations"], expected):
            assert ann["image_id"] == im_id and ann["category_id"] == o["category_id"]
            assert np.array_equal(c.annToMask(ann).astype(bool), _mask(root, o["mask_visib"]))
            assert ann["area"] == o["px_count_visib"] and ann["bbox"] == o["bbox_obj"] and ann["iscrowd"] == 0
            assert ann["ignore"] == (o["visib_fract"] < 0.1)
            assert isinstance(ann["segmentation"]["counts"], list)  # bop_toolkit writes uncompressed RLE


def test_models_are_in_mm_and_match_the_catalog(dataset):
    bop_root, catalog = dataset["root"] / BOP_DIR, dataset["catalog"]
    info = bop.load_json(bop_root / "models" / "models_info.json", keys_to_int=True)
    assert sorted(info) == list(catalog.category_ids)
    for cls in catalog:
        entry = info[cls.category_id]
        assert entry["diameter"] == pytest.approx(cls.diameter * 1000, abs=1e-3)
        assert [entry[f"size_{a}"] for a in "xyz"] == pytest.approx(cls.extents * 1000, abs=1e-3)
        assert [entry[f"min_{a}"] for a in "xyz"] == pytest.approx(cls.vertices.min(0) * 1000, abs=1e-3)
        assert len(entry.get("symmetries_discrete", [])) == len(cls.symmetries_discrete) - 1
        assert len(entry.get("symmetries_continuous", [])) == len(cls.symmetries_continuous)
        for flat, S in zip(entry.get("symmetries_discrete", []), cls.symmetries_discrete[1:]):
            assert np.allclose(np.reshape(flat, (4, 4))[:3, 3], S[:3, 3] * 1000, atol=1e-6)
        path = bop.model_path(bop_root, cls.category_id)
        header = path.read_bytes().split(b"end_header")[0].decode()
        for line in ("format binary_little_endian 1.0", f"element vertex {len(cls.vertices)}", "property float nx",
                     f"element face {len(cls.faces)}", "property list uchar int vertex_indices"):
            assert line in header
        model = bop.load_ply(path)
        assert np.allclose(model["pts"], cls.vertices * 1000, atol=1e-3)
        assert np.array_equal(model["faces"], cls.faces)
        assert np.allclose(np.linalg.norm(model["normals"], axis=1), 1, atol=1e-5)
        other = trimesh.load(path, process=False)  # an independent PLY reader
        assert np.allclose(other.vertices, cls.vertices * 1000, atol=1e-3)
        assert np.array_equal(other.faces, cls.faces)


def test_load_ply_reads_ascii_as_well(tmp_path):
    path = tmp_path / "tri.ply"
    path.write_text("ply\nformat ascii 1.0\ncomment x\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                    "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    model = bop.load_ply(path)
    assert model["pts"].shape == (3, 3) and model["faces"].tolist() == [[0, 1, 2]] and "normals" not in model


def test_bop_output_is_deterministic(dataset, tmp_path):
    records, catalog = dataset["records"], dataset["catalog"]
    shuffled = list(records)
    random.Random(0).shuffle(shuffled)
    _write_annotations(tmp_path, shuffled, catalog)
    ours = dataset["root"] / BOP_DIR
    files = sorted(p.relative_to(ours) for p in ours.rglob("*.json")) + sorted(
        p.relative_to(ours) for p in (ours / "models").glob("*.ply"))
    assert len(files) > 10
    for rel in files:
        assert (tmp_path / BOP_DIR / rel).read_bytes() == (ours / rel).read_bytes(), rel


def test_write_scene_rejects_records_of_another_scene(dataset, tmp_path):
    records = dataset["records"]
    with pytest.raises(DatasetError, match="val"):
        bop.write_scene(tmp_path, "train", 0, records)
    with pytest.raises(DatasetError, match="unique im_ids"):
        bop.write_scene(tmp_path, "train", 0, [records[0], records[0]])


def test_bop_loaders_name_the_bad_file(dataset, tmp_path):
    r = dataset["records"][0]
    scene = _scene(dataset, r)
    for loader, name in ((bop.load_scene_camera, "scene_camera.json"), (bop.load_scene_gt, "scene_gt.json"),
                         (bop.load_scene_gt_info, "scene_gt_info.json")):
        broken = tmp_path / name
        broken.write_bytes((scene / name).read_bytes()[:-40])
        with pytest.raises(DatasetError, match=name):
            loader(broken)
        with pytest.raises(DatasetError, match="nothing_here"):
            loader(tmp_path / "nothing_here.json")
    wrong = tmp_path / "wrong_gt.json"
    wrong.write_text(json.dumps({"0": [{"obj_id": 1, "cam_R_m2c": [1, 0], "cam_t_m2c": [0, 0, 1]}]}))
    with pytest.raises(DatasetError, match="wrong_gt.json.*cam_R_m2c"):
        bop.load_scene_gt(wrong)
    depth = tmp_path / "depth.png"
    depth.write_bytes((dataset["root"] / r["depth"]).read_bytes()[:200])
    with pytest.raises(DatasetError, match="depth.png"):
        bop.load_depth_mm(depth, 0.125)
    ply = tmp_path / "obj_000001.ply"
    ply.write_bytes(bop.model_path(dataset["root"] / BOP_DIR, 1).read_bytes()[:-10])
    with pytest.raises(DatasetError, match="obj_000001.ply"):
        bop.load_ply(ply)
    with pytest.raises(DatasetError, match="none.ply"):
        bop.load_ply(tmp_path / "none.ply")


def test_models_eval_holds_the_same_models(dataset):
    bop_root = dataset["root"] / BOP_DIR
    names = sorted(p.name for p in (bop_root / "models").iterdir())
    assert names == sorted(p.name for p in (bop_root / "models_eval").iterdir())
    assert "models_info.json" in names and len(names) == len(dataset["catalog"]) + 1
    for name in names:
        assert (bop_root / "models_eval" / name).read_bytes() == (bop_root / "models" / name).read_bytes()


def test_targets_follow_enumerate_test_targets(dataset):
    """``{split}_targets_bop19.json`` as the toolkit's enumerate_test_targets.py makes it from scene_gt and
    scene_gt_info (visib_fract >= 0.1), and ``{split}_targets_bop24.json``: every image."""
    bop_root = dataset["root"] / BOP_DIR
    for split in ("train", "val"):
        want19, want24 = [], []
        for r in sorted(_records_of(dataset, split), key=lambda r: (r["scene_id"], r["im_id"])):
            scene = _scene(dataset, r)
            gts = bop.load_scene_gt(scene / "scene_gt.json")[r["im_id"]]
            infos = bop.load_scene_gt_info(scene / "scene_gt_info.json")[r["im_id"]]
            counts: dict = {}
            for gt, info in zip(gts, infos):
                if info["visib_fract"] >= 0.1:
                    counts[gt["obj_id"]] = counts.get(gt["obj_id"], 0) + 1
            want19 += [{"im_id": r["im_id"], "inst_count": n, "obj_id": o, "scene_id": r["scene_id"]}
                       for o, n in sorted(counts.items())]
            want24.append({"im_id": r["im_id"], "scene_id": r["scene_id"]})
        got19 = bop.load_json(bop_root / f"{split}_targets_bop19.json")
        assert got19 == want19 and len(got19) > 0
        assert bop.load_json(bop_root / f"{split}_targets_bop24.json") == want24
    hidden = dataset["records"][HIDDEN[0]]  # the fully occluded object is no target
    obj = hidden["objects"][HIDDEN[1] - 1]
    same = sum(o["category_id"] == obj["category_id"] and o["visib_fract"] >= 0.1 for o in hidden["objects"])
    t19 = bop.load_json(bop_root / f"{hidden['split']}_targets_bop19.json")
    mine = [t for t in t19 if (t["scene_id"], t["im_id"], t["obj_id"]) ==
            (hidden["scene_id"], hidden["im_id"], obj["category_id"])]
    assert [t["inst_count"] for t in mine] == ([same] if same else [])


def test_sphere_ground_truth_is_canonical_and_the_reader_keeps_the_true_rotation(dataset):
    (sphere_id,) = bop.canonical_obj_ids(dataset["catalog"])
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.3, -1.1, 0.7]))[0]
    T[:3, 3] = [0.1, 0.0, 0.9]
    record = {"index": 0, "objects": [{"T_cam_obj": T.ravel().tolist(), "category_id": sphere_id},
                                      {"T_cam_obj": T.ravel().tolist(), "category_id": 1}]}
    sphere, other = bop.scene_gt(record, bop.canonical_obj_ids(dataset["catalog"]))
    assert sphere["cam_R_m2c"] == np.eye(3).ravel().tolist()
    assert np.allclose(sphere[bop.TRUE_ROTATION_KEY], T[:3, :3].ravel()) and bop.TRUE_ROTATION_KEY not in other
    assert np.allclose(other["cam_R_m2c"], T[:3, :3].ravel())
