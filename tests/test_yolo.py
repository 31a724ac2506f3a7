"""``tablesim export yolo``: the Ultralytics images/ + labels/ + data.yaml layout of a small generated dataset."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
import yaml
from pycocotools import mask as mask_utils

from tablesim.catalog import load_catalog
from tablesim.cli import main
from tablesim.dataset.coco import mask_to_polygons
from tablesim.dataset.yolo import export_yolo, mask_polygon
from tablesim.errors import DatasetError
from tablesim.io import read_png

from conftest import small_dataset

SPLITS = ("train", "val")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = small_dataset(tmp_path_factory, "yolo", num=4, preset="clutter", seed=3, shard_size=2,
                         split="train=0.5,val=0.5")
    out = tmp_path_factory.mktemp("yolo_out") / "yolo"
    summary = export_yolo(root, out)
    return {"root": root, "out": out, "summary": summary}


def _coco(root, split):
    return json.loads((root / "coco" / f"{split}.json").read_text())


def _stem(image):
    return f"{image['scene_id']:06d}_{image['im_id']:06d}"


def _rasterize(line: str, width: int, height: int) -> tuple[int, np.ndarray]:
    values = line.split()
    xy = np.array([float(v) for v in values[1:]]).reshape(-1, 2) * [width, height]
    out = np.zeros((height, width), np.uint8)
    cv2.fillPoly(out, [np.round(xy).astype(np.int32)], 1)
    return int(values[0]), out.astype(bool)


def test_label_polygons_rasterize_back_to_the_masks(exported):
    root, out = exported["root"], exported["out"]
    ious, n = [], 0
    for split in SPLITS:
        data = _coco(root, split)
        for image in data["images"]:
            anns = sorted((a for a in data["annotations"] if a["image_id"] == image["id"]), key=lambda a: a["id"])
            lines = (out / "labels" / split / f"{_stem(image)}.txt").read_text().splitlines()
            assert len(lines) == len(anns)
            scene_dir = root / "bop" / split / f"{image['scene_id']:06d}"
            for ann, line in zip(anns, lines, strict=True):
                cls, got = _rasterize(line, image["width"], image["height"])
                assert cls == ann["category_id"] - 1
                truth = read_png(scene_dir / "mask_visib" / f"{image['im_id']:06d}_{ann['gt_id']:06d}.png",
                                 "gray") > 0
                iou = (got & truth).sum() / (got | truth).sum()
                assert iou >= 0.9, (split, image["id"], ann["id"], iou)
                ious.append(iou)
                n += 1
    assert n > 5 and np.mean(ious) > 0.97
    assert sum(s["instances"] for s in exported["summary"]["splits"].values()) == n


def test_every_image_has_its_label_file_and_the_same_bytes(exported):
    root, out = exported["root"], exported["out"]
    for split in SPLITS:
        images = _coco(root, split)["images"]
        assert images
        stems = {_stem(im) for im in images}
        assert {p.stem for p in (out / "images" / split).iterdir()} == stems
        assert {p.stem for p in (out / "labels" / split).iterdir()} == stems
        for im in images:
            assert (out / "images" / split / f"{_stem(im)}.png").read_bytes() == (root / im["file_name"]).read_bytes()


def test_data_yaml_names_the_catalog_and_the_splits(exported):
    out = exported["out"]
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert data["path"] == str(out.resolve())
    assert data["train"] == "images/train" and data["val"] == "images/val"
    assert (out / data["train"]).is_dir() and (out / data["val"]).is_dir()
    assert data["names"] == {c.category_id - 1: c.name for c in load_catalog()}


def test_mask_polygon_joins_parts_and_keeps_tiny_masks():
    mask = np.zeros((40, 60), bool)
    mask[5:15, 5:20] = True
    mask[25:35, 30:55] = True
    mask[2, 58] = True  # a one-pixel part
    poly = mask_polygon(mask)
    got = np.zeros(mask.shape, np.uint8)
    cv2.fillPoly(got, [np.round(poly).astype(np.int32)], 1)
    got = got.astype(bool)
    assert (got & mask).sum() == mask.sum()  # every pixel back; only the bridges' pixels are extra
    assert (got & ~mask).sum() <= 60  # the two bridges: about 20 + 30 pixels of line
    one = np.zeros((5, 5), bool)
    one[2, 3] = True
    assert len(mask_polygon(one)) >= 3 and np.allclose(mask_polygon(one), [3, 2])
    assert len(mask_polygon(np.zeros((5, 5), bool))) == 0


def test_cli_export_and_its_errors(exported, tmp_path, capsys):
    root = exported["root"]
    assert main(["export", "yolo", str(root), "--out", str(tmp_path / "y"), "--split", "val"]) == 0
    assert not (tmp_path / "y" / "images" / "train").exists()
    assert yaml.safe_load((tmp_path / "y" / "data.yaml").read_text())["train"] == "images/val"
    capsys.readouterr()
    assert main(["export", "yolo", str(root), "--out", str(tmp_path / "y")]) == 2
    assert "expected a new or empty output folder" in capsys.readouterr().err
    assert main(["export", "yolo", str(tmp_path / "nothing"), "--out", str(tmp_path / "z")]) == 2
    assert "expected a tablesim dataset" in capsys.readouterr().err
    with pytest.raises(DatasetError, match="expected splits among"):
        export_yolo(root, tmp_path / "w", ["test"])


def test_polygon_coco_gives_the_same_labels(exported, tmp_path):
    """A dataset generated with --polygons (COCO polygons, exact for masks without holes) exports the same labels."""
    root = tmp_path / "ds"
    shutil.copytree(exported["root"], root)
    for split in SPLITS:
        data = _coco(root, split)
        for ann in data["annotations"]:
            rle = {**ann["segmentation"], "counts": ann["segmentation"]["counts"].encode("ascii")}
            ann["segmentation"] = mask_to_polygons(mask_utils.decode(rle).astype(bool))
        (root / "coco" / f"{split}.json").write_text(json.dumps(data))
    export_yolo(root, tmp_path / "y")
    for split in SPLITS:
        for label in (exported["out"] / "labels" / split).iterdir():
            assert (tmp_path / "y" / "labels" / split / label.name).read_text() == label.read_text()


def test_bad_inputs_give_dataset_errors(exported, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(exported["root"], root)
    (tmp_path / "file").write_text("x")
    with pytest.raises(DatasetError, match="expected a new or empty output folder, found a file"):
        export_yolo(root, tmp_path / "file")
    with pytest.raises(DatasetError, match="could not write the YOLO export"):
        export_yolo(root, tmp_path / "file" / "y")
    data = _coco(root, "val")
    del data["images"][0]["scene_id"]
    (root / "coco" / "val.json").write_text(json.dumps(data))
    with pytest.raises(DatasetError, match="expected tablesim COCO files"):
        export_yolo(root, tmp_path / "y1", ["val"])
    manifest = json.loads((root / "dataset.json").read_text())
    manifest["files"]["coco"] = {}
    (root / "dataset.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="generate with --format coco,bop"):
        export_yolo(root, tmp_path / "y2")
