"""Another detector's COCO results through the whole stack (``--segmenter results``): the ground truth written as
results (pycocotools' own mask encoding) scores as the gt segmenter does, degraded masks written as results are
improved by the DoN refinement, and bad results files fail before any work."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from tablesim.cli import main
from tablesim.dataset.reader import DatasetReader
from tablesim.errors import ConfigError
from tablesim.eval.harness import EvalConfig, evaluate, prepare_inputs
from tablesim.io import write_json
from tablesim.perception.segment import DegradedSegmenter, ResultsSegmenter

from conftest import small_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return small_dataset(tmp_path_factory, "resultsds", num=4, preset="clutter", seed=7, shard_size=4,
                         split="train=0.5,val=0.5")


def _result(image_id: int, category_id: int, mask: np.ndarray, score: float = 1.0) -> dict:
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))  # pycocotools' encoding, not ours
    return {"image_id": image_id, "category_id": category_id, "score": score,
            "segmentation": {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")}}


def _results(dataset, masks_of, split: str = "val") -> list[dict]:
    """COCO results of every sample of ``split``: ``masks_of(sample) -> [(truth, mask), ...]``."""
    out = []
    for sample in DatasetReader(dataset).split(split):
        out += [_result(sample.image_id, g.category_id, m) for g, m in masks_of(sample)]
    return out


def _truth(sample):
    return [(g, g.mask_visib) for g in sample.gts if g.mask_visib.any()]


def _numbers(report: dict) -> dict:
    return {k: report[k] for k in ("images", "classes", "segmentation", "pose")}


def test_ground_truth_as_results_scores_as_the_gt_segmenter(dataset, tmp_path):
    write_json(tmp_path / "gt.json", _results(dataset, _truth))
    want = evaluate(EvalConfig(data=str(dataset), pose=("mask", "mesh"), check=False), tmp_path / "a",
                    show_progress=False)
    got = evaluate(EvalConfig(data=str(dataset), segmenter="results", results=str(tmp_path / "gt.json"),
                              pose=("mask", "mesh"), check=False), tmp_path / "b", show_progress=False)
    assert _numbers(got) == _numbers(want)
    assert got["segmentation"]["detection_rate"] == 100.0 and got["pose"]["mesh_pose"]["mean"]["adds_auc"] > 80
    assert got["config"]["segmenter"] == "results" and got["config"]["results"] == str(tmp_path / "gt.json")
    assert "results" not in want["config"]  # reports without a results file keep their keys
    # the score threshold drops results: at 0.5 the ones scored 0.4 are gone, so their objects are missed
    low = [dict(r, score=0.4) if k % 2 else r for k, r in enumerate(_results(dataset, _truth))]
    write_json(tmp_path / "low.json", low)
    cut = evaluate(EvalConfig(data=str(dataset), segmenter="results", results=str(tmp_path / "low.json"),
                              score_threshold=0.5, check=False), tmp_path / "c", show_progress=False)
    n = len(low)
    assert cut["segmentation"]["detection_rate"] == pytest.approx(100.0 * (n - n // 2) / n)


def test_degraded_masks_as_results_are_improved_by_the_don_refinement(dataset, tmp_path):
    cfg = EvalConfig(data=str(dataset), segmenter="degraded", check=False)
    seg = DegradedSegmenter()

    def degraded(sample):  # the degraded segmenter's masks with the harness' own rng: the same masks
        rgb, depth, gts, rng = prepare_inputs(cfg, sample)
        masks = [(g, seg.degrade(g.mask_visib, rng)) for g in gts]
        return [(g, m) for g, m in masks if m.sum() >= seg.min_pixels]

    write_json(tmp_path / "degraded.json", _results(dataset, degraded))
    runs = {}
    for refine in ("none", "don"):
        runs[refine] = evaluate(EvalConfig(data=str(dataset), segmenter="results", refine=refine, check=False,
                                           results=str(tmp_path / "degraded.json")), tmp_path / refine,
                                show_progress=False)["segmentation"]["iou"]["mean"]
    direct = evaluate(cfg, tmp_path / "direct", show_progress=False)["segmentation"]["iou"]["mean"]
    assert runs["none"] == pytest.approx(direct)
    assert runs["don"] > runs["none"] + 0.01


def test_polygons_and_uncompressed_rle_are_served_as_pycocotools_decodes_them():
    poly = [[2.0, 2.0, 12.0, 2.0, 12.0, 9.0, 2.0, 9.0]]
    mask = np.zeros((12, 16), np.uint8)
    mask[3:6, 4:9] = 1
    flat = mask.ravel(order="F")  # uncompressed RLE: column-major runs, the first one background
    runs = np.diff(np.concatenate(([0], np.flatnonzero(np.diff(flat)) + 1, [flat.size]))).tolist()
    results = [{"image_id": 3, "category_id": 1, "score": 0.9, "segmentation": poly},
               {"image_id": 3, "category_id": 2, "score": 0.8, "segmentation": {"size": [12, 16], "counts": runs}}]
    seg = ResultsSegmenter(results, {3: (12, 16)}, {1: "cube", 2: "cup"}).select(3)
    dets = seg(None, np.zeros((12, 16), np.float32), None)
    want = mask_utils.decode(mask_utils.merge(mask_utils.frPyObjects(poly, 12, 16)))
    assert [d.label for d in dets] == ["cube", "cup"] and dets[0].score == 0.9
    assert np.array_equal(dets[0].mask, want.astype(bool)) and np.array_equal(dets[1].mask, mask.astype(bool))


@pytest.mark.parametrize("edit, match", [
    (lambda r, other: r.update(image_id=other), "split 'train': are these results of another split"),
    (lambda r, other: r.update(image_id=999), "image_id 999"),
    (lambda r, other: r.update(category_id=99), "category_id 99"),
    (lambda r, other: r["segmentation"].update(counts=r["segmentation"]["counts"][:-1] + "~"), "'~'"),
    (lambda r, other: r["segmentation"].update(counts=""), "cover the 120x160"),
    (lambda r, other: r["segmentation"].update(size=[60, 80]), "of size \\[120, 160\\]"),
    (lambda r, other: r.update(score=float("nan")), "score as a finite number"),
    (lambda r, other: r.pop("segmentation"), "without \\['segmentation'\\]"),
])
def test_bad_results_fail_before_any_work(dataset, tmp_path, edit, match):
    results = _results(dataset, _truth)
    other = DatasetReader(dataset).split("train")[0].image_id
    edit(results[-1], other)
    write_json(tmp_path / "bad.json", results)
    with pytest.raises(ConfigError, match=match):
        evaluate(EvalConfig(data=str(dataset), segmenter="results", results=str(tmp_path / "bad.json"),
                            check=False), tmp_path / "out", show_progress=False)
    assert not (tmp_path / "out" / "report.json").exists()


def test_options_that_cannot_serve_the_results_are_refused(dataset, tmp_path):
    data = str(dataset)
    with pytest.raises(ConfigError, match="give the COCO results file"):
        EvalConfig(data=data, segmenter="results")
    with pytest.raises(ConfigError, match="for --segmenter results"):
        EvalConfig(data=data, results="x.json")
    with pytest.raises(ConfigError, match="--augment none"):
        EvalConfig(data=data, segmenter="results", results="x.json", augment="flip")
    with pytest.raises(ConfigError, match="--motion static, or --no-reinit"):
        EvalConfig(data=data, segmenter="results", results="x.json", pose=("mesh",), tracker="particle",
                   motion="moving")
    EvalConfig(data=data, segmenter="results", results="x.json", pose=("mesh",), tracker="particle",
               motion="moving", reinit=False)  # tracks start from the stored image's masks, never re-detected
    write_json(tmp_path / "low.json", [dict(r, score=0.1) for r in _results(dataset, _truth)])
    with pytest.raises(ConfigError, match="none of the"):
        evaluate(EvalConfig(data=data, segmenter="results", results=str(tmp_path / "low.json"), score_threshold=0.5,
                            check=False), tmp_path / "out", show_progress=False)


def test_the_cli_tracks_results_and_keeps_results_alone_for_mask_ap(dataset, tmp_path, capsys):
    write_json(tmp_path / "gt.json", _results(dataset, _truth))
    base = ["evaluate", "--data", str(dataset), "--skip-check", "--quiet", "--results", str(tmp_path / "gt.json")]
    assert main([*base, "--out", str(tmp_path / "ap")]) == 0  # alone: mask AP only, as before
    assert set(json.loads((tmp_path / "ap" / "report.json").read_text())) == {"config", "segmentation", "stack"}
    assert main([*base, "--refine", "don", "--out", str(tmp_path / "x")]) == 2
    assert "add --segmenter results" in capsys.readouterr().err
    assert main([*base, "--segmenter", "results", "--pose", "mesh", "--tracker", "particle", "--track-seconds",
                 "0.2", "--limit", "1", "--out", str(tmp_path / "track")]) == 0
    report = json.loads((tmp_path / "track" / "report.json").read_text())
    assert report["segmentation"]["detection_rate"] == 100.0
    assert report["pose"]["particle@0.2s"]["all"]["n"] > 0 and report["pose"]["mesh_pose"]["mean"]["adds_auc"] > 80
