"""Bad input to the evaluation and perception side, one table row each: what is given, the tablesim error class it
must raise and a fragment of its message (docs/reliability.md lists the same cases with their outcome).

Every case failed before the fix: objects invented from millimetre depth, an AttributeError for a frame without a
camera, a report folder checked after all the work, a FileNotFoundError for a split without images, a dataset not
checked (or a COCO file followed outside it) under ``--results``, values < 1 silently used, torch's advice to load
a checkpoint as a pickle.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from tablesim.cli import build_parser
from tablesim.errors import AssetError, ConfigError, DatasetError, DepthUnitsError, TablesimError
from tablesim.io import read_json, write_json
from tablesim.perception.pipeline import Pipeline
from tablesim.perception.types import Observation

from conftest import small_dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A 3-image dataset (all in train) and copies made bad: val empty, a truncated PNG, a COCO path outside."""
    root = small_dataset(tmp_path_factory, "badeval", num=3, preset="clutter", seed=5, shard_size=3,
                         split="train=1.0")
    base = root.parent
    empty = _copy(root, base / "empty")  # the same bytes as `--split train=0.9,val=0.1` of 3 samples: val empty
    _edit_manifest(empty, lambda m: m["config"].update(split="train=0.9,val=0.1"))
    truncated = _copy(root, base / "truncated")
    png = next((truncated / "bop" / "train").rglob("rgb/*.png"))
    png.write_bytes(png.read_bytes()[:300])
    outside = _copy(root, base / "outside")
    shutil.copy(root / "coco" / "train.json", base / "elsewhere.json")
    _edit_manifest(outside, lambda m: m["files"]["coco"].update(train="../elsewhere.json"))
    gt = read_json(root / "coco" / "train.json")
    write_json(base / "results.json", [{"image_id": a["image_id"], "category_id": a["category_id"],
                                        "segmentation": a["segmentation"], "score": 1.0} for a in gt["annotations"]])
    (base / "a_file").write_text("not a folder")
    return base


def _copy(root, to):
    shutil.copytree(root, to)
    return to


def _edit_manifest(root, change) -> None:
    manifest = read_json(root / "dataset.json")
    change(manifest)
    write_json(root / "dataset.json", manifest)


@pytest.fixture(scope="module")
def frame(renderer, thesis_scene):
    return renderer.render(thesis_scene, amodal=False)


def cli(*argv: str):
    """Run a console-script command with its tablesim errors raised (``main`` prints them and returns 2)."""
    def run(base, frame):
        args = build_parser().parse_args([a.format(d=base) for a in argv])
        return args.func(args)
    return run


def pipeline_on(depth, camera: bool = True):
    """``Pipeline(gt, mask pose).initialize`` on the rendered frame with ``depth(frame)`` (and its camera)."""
    def run(base, frame):
        p = Pipeline("gt", None, "mask", None)
        obs = Observation(frame.rgb, depth(frame), frame.camera if camera else None, tuple(frame.truth))
        return p.initialize(obs)
    return run


def pickled_checkpoint(base, frame):
    import torch

    from tablesim.learn.checkpoint import load_checkpoint

    torch.save({"format": np.dtype("float32")}, base / "pickled.pt")  # needs a Python object, not plain data
    return load_checkpoint(base / "pickled.pt")


EVAL = ("evaluate", "--quiet", "--data")
CASES = {
    "integer millimetre depth": (pipeline_on(lambda f: (f.depth * 1000).astype("uint16")), DepthUnitsError,
                                 "floating point metres"),
    "integer depth names depth_scale": (pipeline_on(lambda f: (f.depth * 1000).astype("uint16")), ConfigError,
                                        "depth_scale"),
    "float millimetre depth": (pipeline_on(lambda f: f.depth * 1000), DepthUnitsError, "looks like millimetres"),
    "frame without a camera": (pipeline_on(lambda f: f.depth, camera=False), ConfigError, "expected a frame with a "
                               "camera"),
    "--out below a file": (cli(*EVAL, "{d}/ds", "--split", "train", "--out", "{d}/a_file/report"), ConfigError,
                           "found a file at"),
    "--out is a file": (cli(*EVAL, "{d}/ds", "--split", "train", "--out", "{d}/a_file"), ConfigError,
                        "to be a folder"),
    "--out checked before the dataset": (cli(*EVAL, "{d}/missing", "--out", "{d}/a_file/r"), ConfigError,
                                         "a_file"),
    "--results --out below a file": (cli(*EVAL, "{d}/ds", "--split", "train", "--results", "{d}/results.json",
                                         "--out", "{d}/a_file/r"), ConfigError, "found a file at"),
    "split without images": (cli(*EVAL, "{d}/empty", "--split", "val", "--skip-check", "--out", "{d}/r"),
                             DatasetError, "expected split 'val' to have images, found none"),
    "split without images names the others": (cli(*EVAL, "{d}/empty", "--split", "val", "--skip-check", "--out",
                                                  "{d}/r"), DatasetError, "splits with images: train"),
    "--results on a split without images": (cli(*EVAL, "{d}/empty", "--split", "val", "--skip-check", "--results",
                                                "{d}/results.json", "--out", "{d}/r"), DatasetError,
                                            "'val' to have images"),
    "--results on a truncated PNG": (cli(*EVAL, "{d}/truncated", "--split", "train", "--results", "{d}/results.json",
                                         "--out", "{d}/r"), DatasetError, "fails `tablesim check`"),
    "--results with a COCO path outside": (cli(*EVAL, "{d}/outside", "--split", "train", "--results",
                                               "{d}/results.json", "--skip-check", "--out", "{d}/r"), DatasetError,
                                           "inside the dataset folder"),
    "reading a COCO path outside": (cli(*EVAL, "{d}/outside", "--split", "train", "--skip-check", "--out", "{d}/r"),
                                    DatasetError, "inside the dataset folder"),
    "--workers 0": (cli(*EVAL, "{d}/ds", "--split", "train", "--workers", "0", "--out", "{d}/r"), ConfigError,
                    "expected --workers >= 1"),
    "--limit 0": (cli(*EVAL, "{d}/ds", "--split", "train", "--limit", "0", "--out", "{d}/r"), ConfigError,
                  "expected --limit >= 1"),
    "--limit -1": (cli(*EVAL, "{d}/ds", "--split", "train", "--limit", "-1", "--out", "{d}/r"), ConfigError,
                   "found -1"),
    "--overlays -1": (cli(*EVAL, "{d}/ds", "--split", "train", "--overlays", "-1", "--out", "{d}/r"), ConfigError,
                      "expected --overlays >= 0"),
    "--results with --overlays": (cli(*EVAL, "{d}/ds", "--split", "train", "--results", "{d}/results.json",
                                      "--overlays", "2", "--out", "{d}/r"), TablesimError, "--results runs no stage"),
    "check --max-problems 0": (cli("check", "{d}/truncated", "--max-problems", "0"), ConfigError,
                               "expected --max-problems >= 1"),
    "a checkpoint that needs pickled objects": (pickled_checkpoint, AssetError, "not plain data"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_raises_a_clear_tablesim_error(data, frame, name):
    run, error, fragment = CASES[name]
    with pytest.raises(error) as caught:
        run(data, frame)
    message = str(caught.value)
    assert fragment in message
    assert "weights_only" not in message  # never the advice to load a pickle


def test_good_depth_still_gives_objects_and_empty_depth_lost_estimates(frame):
    assert pipeline_on(lambda f: f.depth)(None, frame)
    assert pipeline_on(lambda f: np.zeros_like(f.depth))(None, frame) == []
