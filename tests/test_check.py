"""The dataset checker: a clean dataset passes; each deliberate corruption is found and named by its file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tablesim.dataset.check import Problem, check_dataset, format_problems, run_check
from tablesim.dataset.generate import GenerateConfig, generate

CAMERA = {"width": 160, "height": 120, "fy": 107.4}
SCENE = "bop/train/000000"


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("check") / "ds"
    generate(out, GenerateConfig(num=4, preset="clutter", shard_size=2, camera=dict(CAMERA)), show_progress=False)
    return out


@pytest.fixture
def ds(clean, tmp_path) -> Path:
    """A fresh copy of the clean dataset to corrupt."""
    dst = tmp_path / "ds"
    shutil.copytree(clean, dst)
    return dst


def paths(problems: list[Problem]) -> set[str]:
    return {p.path for p in problems}


def load(path: Path):
    return json.loads(path.read_text())


def save(path: Path, content) -> None:
    path.write_text(json.dumps(content))


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def coco_ann(ds: Path, k: int = 0) -> tuple[dict, dict]:
    coco = load(ds / "coco/train.json")
    return coco, coco["annotations"][k]


def test_clean_dataset_has_no_problems(clean, capsys):
    assert check_dataset(clean) == []
    assert run_check(clean) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"ok: {clean} (4 samples, ") and "annotations" in out


def test_records_are_not_needed(ds):
    shutil.rmtree(ds / "records")  # the work log: a user may delete it
    assert check_dataset(ds) == []
    assert str(Problem("a/b.png", "expected x, found y")) == "a/b.png: expected x, found y"


def test_deleted_mask_visib(ds):
    (ds / f"{SCENE}/mask_visib/000001_000002.png").unlink()
    problems = check_dataset(ds)
    assert f"{SCENE}/mask_visib/000001_000002.png" in paths(problems), format_problems(problems)


def test_wrong_bbox_in_coco(ds):
    coco, ann = coco_ann(ds, 3)
    ann["bbox"][0] += 2
    save(ds / "coco/train.json", coco)
    problems = [p for p in check_dataset(ds) if p.path == "coco/train.json"]
    assert any("bbox" in p.message and f"annotation {ann['id']} " in p.message for p in problems), problems


def test_wrong_area_in_coco(ds):
    coco, ann = coco_ann(ds, 1)
    ann["area"] += 5
    save(ds / "coco/train.json", coco)
    problems = [p for p in check_dataset(ds) if p.path == "coco/train.json"]
    assert any("area" in p.message and f"annotation {ann['id']} " in p.message for p in problems), problems


def test_wrong_instance_id_in_coco(ds):
    coco, ann = coco_ann(ds, 2)
    ann["tablesim_instance_id"] += 1
    save(ds / "coco/train.json", coco)
    problems = [p for p in check_dataset(ds) if p.path == "coco/train.json"]
    assert any("tablesim_instance_id" in p.message and f"annotation {ann['id']} " in p.message
               for p in problems), problems


@pytest.mark.parametrize("rel", [f"{SCENE}/rgb/000001.png", f"{SCENE}/depth/000002.png",
                                 f"{SCENE}/mask/000000_000003.png", "bop/val/000000/mask_visib/000000_000000.png"])
def test_truncated_png(ds, rel):
    truncate(ds / rel)
    problems = check_dataset(ds)
    named = [p for p in problems if p.path == rel]
    assert named and "corrupt or truncated" in named[0].message, format_problems(problems)


def test_truncated_scene_gt(ds):
    truncate(ds / f"{SCENE}/scene_gt.json")
    problems = check_dataset(ds)
    named = [p for p in problems if p.path == f"{SCENE}/scene_gt.json"]
    assert named and "valid JSON" in named[0].message, format_problems(problems)


def test_pose_moved_5cm(ds):
    info = load(ds / f"{SCENE}/scene_gt_info.json")["0"]
    gt = min(range(len(info)), key=lambda g: info[g]["bbox_obj"][2] if info[g]["px_count_all"] else 1e9)
    scene_gt = load(ds / f"{SCENE}/scene_gt.json")
    scene_gt["0"][gt]["cam_t_m2c"][0] += 50.0  # mm, along the image's x axis
    save(ds / f"{SCENE}/scene_gt.json", scene_gt)
    problems = [p for p in check_dataset(ds) if p.path == f"{SCENE}/scene_gt.json"]
    assert any(f"image 0, gt {gt}: expected the pose to reproject" in p.message for p in problems), problems


def test_depth_replaced_by_8bit_image(ds):
    rel = f"{SCENE}/depth/000000.png"
    cv2.imwrite(str(ds / rel), np.full((CAMERA["height"], CAMERA["width"]), 100, np.uint8))
    problems = check_dataset(ds)
    named = [p for p in problems if p.path == rel]
    assert named and "uint16" in named[0].message, format_problems(problems)


def test_missing_rgb(ds):
    rel = f"{SCENE}/rgb/000002.png"
    (ds / rel).unlink()
    problems = check_dataset(ds)
    assert rel in paths(problems), format_problems(problems)


def test_segmentation_of_another_object(ds):
    coco = load(ds / "coco/train.json")
    first = [a for a in coco["annotations"] if a["image_id"] == coco["images"][0]["id"]]
    a, b = first[0], next(x for x in first[1:] if x["segmentation"] != first[0]["segmentation"])
    a["segmentation"] = b["segmentation"]
    save(ds / "coco/train.json", coco)
    problems = [p for p in check_dataset(ds) if p.path == "coco/train.json"]
    assert any(f"annotation {a['id']} " in p.message and "annToMask" in p.message for p in problems), problems


def test_run_check_reports_a_corrupted_dataset(ds, capsys):
    (ds / f"{SCENE}/rgb/000000.png").unlink()
    truncate(ds / "coco/val.json")
    assert run_check(ds) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].endswith(f"problems in {ds}") and any(line.startswith("coco/val.json: ") for line in lines)


def test_max_problems_and_broken_manifest(ds):
    for p in sorted((ds / SCENE / "mask").glob("*.png")):
        p.unlink()
    assert len(check_dataset(ds, max_problems=3)) == 3
    truncate(ds / "dataset.json")
    problems = check_dataset(ds)
    assert "dataset.json" in paths(problems) and f"{SCENE}/mask/000000_000000.png" in paths(problems)


def test_not_a_dataset(tmp_path):
    missing = check_dataset(tmp_path / "nothing")
    assert len(missing) == 1 and "expected a dataset folder" in missing[0].message
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("hi")
    empty = check_dataset(tmp_path / "empty")
    assert len(empty) == 1 and empty[0].path == "dataset.json" and "notes.txt" in empty[0].message
    assert run_check(tmp_path / "nothing") == 1
