"""End to end on imported classes: import three meshes, generate a dataset with a preset naming that catalog,
train the learned segmenter on it, evaluate it from the command line; and a dataset that moves keeps its catalog.

The meshes are made here with trimesh (a box, a cylinder and a cone, hull collision so no decomposition runs);
the dataset is eight 160x120 images and the model ``tests/test_learn.py``'s tiny one, trained for a few steps.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import trimesh

torch = pytest.importorskip("torch")

from tablesim.cli import main  # noqa: E402
from tablesim.dataset.files import dataset_catalog  # noqa: E402
from tablesim.errors import DatasetError  # noqa: E402
from tablesim.learn.checkpoint import load_checkpoint  # noqa: E402
from tablesim.learn.train import TrainConfig, train  # noqa: E402
from tablesim.objects import add_objects  # noqa: E402
from tablesim.objects.collision import CollisionConfig  # noqa: E402

from conftest import small_dataset  # noqa: E402

NAMES = ["brick", "tin", "cone"]
TINY = {"channels": [8, 16, 24, 32], "decoder": [24, 16, 8], "head": 8}  # tests/test_learn.py's


@pytest.fixture(scope="module")
def catalog_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("meshes")
    meshes = {"brick.stl": trimesh.creation.box(extents=(0.07, 0.045, 0.04)),
              "tin.ply": trimesh.creation.cylinder(radius=0.028, height=0.085, sections=32),
              "cone.obj": trimesh.creation.cone(radius=0.035, height=0.07, sections=32)}
    for file, mesh in meshes.items():
        mesh.export(d / file)
    root = tmp_path_factory.mktemp("cat") / "catalog"
    add_objects([d / f for f in meshes], root, names=NAMES, collision=CollisionConfig(mode="hull"))
    return root


@pytest.fixture(scope="module")
def dataset(catalog_dir, tmp_path_factory) -> Path:
    preset = tmp_path_factory.mktemp("presets") / "mine.yaml"
    preset.write_text(f"catalog: {catalog_dir}\nclasses: [{', '.join(NAMES)}]\nnum_objects: 3\nexact: true\n"
                      "layout: spread\nrandom_arms: false\n")
    return small_dataset(tmp_path_factory, "imported", num=8, preset=str(preset), seed=5, shard_size=4,
                         split="train=0.5,val=0.5")


@pytest.fixture(scope="module")
def checkpoint(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("train") / "imported.pt"
    train(TrainConfig(data=str(dataset), out=str(out), epochs=1, max_steps=2, augment="none", width=160, height=120,
                      batch_size=2, lr=5e-3, warmup_steps=1, workers=0, threads=2, model=dict(TINY),
                      classifier_epochs=0), log=lambda *_: None)
    return out


def test_training_on_imported_classes_takes_class_count_and_names_from_the_catalog(checkpoint, catalog_dir):
    from tablesim.catalog import load_catalog

    data = load_checkpoint(checkpoint, catalog=load_catalog(catalog_dir))  # checks the classes equal the catalog's
    assert data["class_names"] == NAMES and [int(i) for i in data["category_ids"]] == [1, 2, 3]
    assert data["model_config"]["num_classes"] == 3
    with pytest.raises(Exception, match="retrain"):  # not the built-in ten
        load_checkpoint(checkpoint)


def test_evaluate_scores_the_learned_segmenter_on_the_imported_classes_by_name(dataset, checkpoint, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["evaluate", "--data", str(dataset), "--segmenter", "learned", "--checkpoint", str(checkpoint),
                 "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "report.json").read_text())
    per_class = report["segmentation"]["iou"]["per_class"]
    val = json.loads((dataset / "coco" / "val.json").read_text())
    present = {c["name"] for c in val["categories"] if any(a["category_id"] == c["id"] for a in val["annotations"])}
    assert present and set(per_class) == present and present <= set(NAMES)
    assert {c["name"] for c in val["categories"]} == set(NAMES)
    table = (out / "report.md").read_text()
    assert all(f"| {name} |" in table for name in present)
    capsys.readouterr()
    # the shipped checkpoint knows the ten built-in classes, not these: a clear error, no report
    assert main(["evaluate", "--data", str(dataset), "--segmenter", "learned", "--out", str(tmp_path / "shipped"),
                 "--quiet"]) == 2
    assert "retrain it with tablesim train" in capsys.readouterr().err


def test_a_moved_dataset_still_finds_its_catalog_and_one_whose_catalog_is_gone_fails_clearly(dataset, catalog_dir,
                                                                                            tmp_path):
    moved = tmp_path / "elsewhere" / "ds"
    shutil.copytree(dataset, moved)
    manifest = json.loads((moved / "dataset.json").read_text())
    assert Path(manifest["catalog"]).is_absolute() and Path(manifest["catalog"]) == catalog_dir.resolve()
    assert dataset_catalog(moved).names == tuple(NAMES)
    assert main(["evaluate", "--data", str(moved), "--segmenter", "gt", "--limit", "1", "--skip-check",
                 "--out", str(tmp_path / "eval"), "--quiet"]) == 0
    manifest["catalog"] = str(tmp_path / "gone")
    (moved / "dataset.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"dataset.json: expected the object catalog the dataset was made with"):
        dataset_catalog(moved)
