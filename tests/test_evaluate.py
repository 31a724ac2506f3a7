import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tablesim.catalog import load_catalog
from tablesim.dataset.reader import DatasetReader
from tablesim.errors import ConfigError, DatasetError
from tablesim.eval.harness import EvalConfig, evaluate, evaluate_image
from tablesim.eval.report import results_filename
from tablesim.perception import stages
from tablesim.perception.pipeline import Pipeline
from tablesim.perception.types import PoseEstimate

from conftest import small_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return small_dataset(tmp_path_factory, "evalds", num=6, preset="clutter", seed=5, shard_size=3,
                         split="train=0.5,val=0.5")


@pytest.fixture(scope="module")
def gt_report(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return out, evaluate(EvalConfig(data=str(dataset), split="val"), out, show_progress=False)


def test_ground_truth_segmenter_scores_perfectly(gt_report):
    _, report = gt_report
    seg = report["segmentation"]
    assert seg["detection_rate"] == 100.0 and seg["error_rate"] == 0.0
    assert seg["mask_ap"]["mAP"] == pytest.approx(1.0) and seg["iou"]["mean"] == 1.0
    assert report["images"] == 3 and seg["n_gt"] > 0


def test_mask_pose_is_scored_as_position_only(gt_report):
    _, report = gt_report
    stage = report["pose"]["mask_pose"]
    assert 0 < stage["mean"]["t_auc"] < 100 and stage["mean"]["adds_auc"] is None
    assert stage["mean"]["r_auc"] is None and 0 <= stage["mean"]["lt_2cm"] <= 100
    assert set(stage["per_class"]) == set(report["classes"])


def test_report_files(gt_report):
    out, report = gt_report
    assert json.loads((out / "report.json").read_text())["segmentation"]["n_gt"] == report["segmentation"]["n_gt"]
    md = (out / "report.md").read_text()
    assert "Table 4.3" in md and "detection rate 100.00 %" in md
    assert (out / "curves.png").stat().st_size > 5000
    rows = list(csv.DictReader(open(out / "instances.csv")))
    assert len(rows) == 2 * report["segmentation"]["n_gt"]  # segmentation + mask_pose rows
    assert {r["stage"] for r in rows} == {"segmentation", "mask_pose"}
    seg_rows = [r for r in rows if r["stage"] == "segmentation"]  # the gt segmenter names every object right
    assert all(r["predicted"] == r["label"] and 0 < float(r["visib_fract"]) <= 1 for r in seg_rows)
    poses = list(csv.DictReader(open(out / "maskpose_tablesim-val.csv")))
    assert len(poses) == report["segmentation"]["n_detections"]  # ground-truth masks: every estimate has a pose
    assert len(poses[0]["R"].split()) == 9 and len(poses[0]["t"].split()) == 3
    assert float(poses[0]["t"].split()[2]) > 400  # mm
    stack = report["stack"]
    assert stack["versions"]["numpy"] and stack["versions"]["mujoco"] and stack["torch"] is None  # no learned stage


def test_degraded_segmenter_loses_boundary_pixels(dataset, tmp_path):
    report = evaluate(EvalConfig(data=str(dataset), segmenter="degraded"), tmp_path, show_progress=False)
    seg = report["segmentation"]
    assert seg["detection_rate"] > 80 and 0.3 < seg["iou"]["mean"] < 0.95


def test_offset_sweep_and_workers_agree(dataset, tmp_path, gt_report):
    cfg = EvalConfig(data=str(dataset), offsets=(0.0, 0.02), check=False)
    one = evaluate(cfg, tmp_path / "one", show_progress=False)
    two = evaluate(cfg, tmp_path / "two", workers=2, show_progress=False)
    assert set(one["pose"]) == {"mask_pose+0.000", "mask_pose+0.020"}
    assert one["pose"] == two["pose"] and one["segmentation"] == two["segmentation"]
    assert one["pose"]["mask_pose+0.000"]["mean"] == gt_report[1]["pose"]["mask_pose"]["mean"]
    assert "Table 4.4" in (tmp_path / "one" / "report.md").read_text()


def test_test_time_noise_is_seeded(dataset, tmp_path):
    a = evaluate(EvalConfig(data=str(dataset), noise="heavy", check=False), tmp_path / "a", show_progress=False)
    b = evaluate(EvalConfig(data=str(dataset), noise="heavy", check=False), tmp_path / "b", show_progress=False)
    assert a["pose"] == b["pose"]


def test_augmentation_scores_segmentation_only(dataset, tmp_path):
    report = evaluate(EvalConfig(data=str(dataset), augment="flip", check=False), tmp_path, show_progress=False)
    assert report["pose"] == {} and report["segmentation"]["detection_rate"] == 100.0


def test_unavailable_stages_and_bad_input_are_refused_early(dataset, tmp_path):
    with pytest.raises(ConfigError, match="unknown pose estimator 'pnp'"):
        EvalConfig(data=str(dataset), pose=("pnp",))
    with pytest.raises(ConfigError, match="unknown tracker 'kalman'"):
        EvalConfig(data=str(dataset), tracker="particle,kalman")
    with pytest.raises(ConfigError, match="tracking protocol"):
        EvalConfig(data=str(dataset), tracker="particle", motion="jumping")
    with pytest.raises(ConfigError, match="augment"):
        EvalConfig(data=str(dataset), tracker="gaussian", augment="medium")
    if not (Path(__file__).resolve().parents[1] / "assets" / "models" / "segmenter.pt").exists():
        with pytest.raises(ConfigError, match="tablesim train"):
            EvalConfig(data=str(dataset), segmenter="learned")
    with pytest.raises(ConfigError, match="unknown refiner 'magic'"):
        EvalConfig(data=str(dataset), refine="magic")
    with pytest.raises(DatasetError, match="split"):
        evaluate(EvalConfig(data=str(dataset), split="test"), tmp_path / "x", show_progress=False)
    with pytest.raises(DatasetError, match="dataset.json"):
        evaluate(EvalConfig(data=str(tmp_path)), tmp_path / "y", show_progress=False)
    broken = tmp_path / "broken"
    shutil.copytree(dataset, broken)
    next((broken / "bop" / "val").rglob("mask_visib/*.png")).unlink()
    with pytest.raises(DatasetError, match="fails `tablesim check`"):
        evaluate(EvalConfig(data=str(broken)), tmp_path / "z", show_progress=False)


def test_colour_segmenter_finds_the_hue_unique_objects(dataset, tmp_path):
    report = evaluate(EvalConfig(data=str(dataset), segmenter="color", check=False), tmp_path, show_progress=False)
    seg = report["segmentation"]
    assert seg["detection_rate"] >= 85 and seg["error_rate"] == 0.0 and seg["iou"]["mean"] > 0.8


def test_colour_segmenter_splits_one_hue_among_instances():
    import cv2
    import numpy as np

    from tablesim.frame import Truth
    from tablesim.perception.segment import ColorSegmenter

    rgb = np.full((60, 100, 3), 128, np.uint8)
    cv2.circle(rgb, (25, 30), 10, (200, 40, 40), -1)  # two red discs: hue 0
    cv2.circle(rgb, (75, 30), 10, (200, 40, 40), -1)
    truth = [Truth(i + 1, "sphere", 2, np.eye(4), np.zeros((60, 100), bool), 1.0, hue=0.0) for i in range(2)]
    dets = ColorSegmenter()(rgb, None, None, truth=truth)
    assert len(dets) == 2
    centres = sorted(np.argwhere(d.mask).mean(axis=0)[1] for d in dets)
    assert abs(centres[0] - 25) < 1.5 and abs(centres[1] - 75) < 1.5


def test_an_outside_results_file_is_scored_and_checked(dataset, tmp_path):
    from tablesim.eval.harness import evaluate_results
    from tablesim.io import read_json, write_json

    gt = read_json(dataset / "coco" / "val.json")
    results = [{"image_id": a["image_id"], "category_id": a["category_id"], "segmentation": a["segmentation"],
                "score": 1.0} for a in gt["annotations"]]
    write_json(tmp_path / "res.json", results)
    report = evaluate_results(dataset, "val", tmp_path / "res.json", tmp_path / "out")
    assert report["segmentation"]["mask_ap"]["mAP"] == pytest.approx(1.0)
    results[0]["image_id"] = 999
    write_json(tmp_path / "bad.json", results)
    with pytest.raises(ConfigError, match="image_id 999"):
        evaluate_results(dataset, "val", tmp_path / "bad.json", tmp_path / "out")


def test_edge_refinement_recovers_degraded_boundaries(dataset, tmp_path):
    base = evaluate(EvalConfig(data=str(dataset), segmenter="degraded", check=False), tmp_path / "a",
                    show_progress=False)
    refined = evaluate(EvalConfig(data=str(dataset), segmenter="degraded", refine="don", check=False),
                       tmp_path / "b", show_progress=False)
    assert refined["segmentation"]["iou"]["mean"] > base["segmentation"]["iou"]["mean"]
    assert "refine" in refined["timing"]
    # GrabCut gets the rgb through the harness (without it the masks would come back unchanged); at 160x120 its
    # 4 px bands lose more border than they find (0.928 -> 0.911), so only "changed" is asserted (gains: test_refine)
    cut = evaluate(EvalConfig(data=str(dataset), segmenter="degraded", refine="grabcut", check=False),
                   tmp_path / "c", show_progress=False)
    assert cut["segmentation"]["iou"]["mean"] != base["segmentation"]["iou"]["mean"]
    assert cut["config"]["refine"] == "grabcut" and "refine" in cut["timing"]


def test_mesh_pose_stage_scores_full_poses(dataset, tmp_path):
    report = evaluate(EvalConfig(data=str(dataset), pose=("mask", "mesh"), check=False), tmp_path,
                      show_progress=False)
    mesh = report["pose"]["mesh_pose"]["mean"]
    assert mesh["adds_auc"] is not None and mesh["r_auc"] is not None
    assert mesh["t_auc"] >= report["pose"]["mask_pose"]["mean"]["t_auc"] - 5
    # BOP 19 MSSD/MSPD AR beside ADD-S: full poses only, 0..1, in report.md and instances.csv
    every = report["pose"]["mesh_pose"]["all"]
    assert 0 < every["ar_mssd"] <= 1 and 0 < every["ar_mspd"] <= 1
    assert every["ar_mssd_mspd"] == pytest.approx((every["ar_mssd"] + every["ar_mspd"]) / 2)
    assert 0 < every["ar_vsd"] <= 1
    assert every["ar"] == pytest.approx((every["ar_vsd"] + every["ar_mssd"] + every["ar_mspd"]) / 3)
    assert report["pose"]["mask_pose"]["all"]["ar_mssd"] is None  # position only
    assert "AR_MSSD" in (tmp_path / "report.md").read_text()
    rows = [r for r in csv.DictReader(open(tmp_path / "instances.csv")) if r["stage"] == "mesh_pose"]
    assert any(r["mssd_m"] for r in rows) and all(float(r["mssd_m"]) >= 0 for r in rows if r["mssd_m"])
    poses = list(csv.DictReader(open(tmp_path / results_filename("mesh_pose", "val"))))
    assert poses and results_filename("mesh_pose", "val") == "meshpose_tablesim-val.csv"
    by_image: dict = {}
    for p in poses:  # BOP's time: the whole image's, the same on every row of the image
        by_image.setdefault((p["scene_id"], p["im_id"]), set()).add(p["time"])
    assert all(len(times) == 1 for times in by_image.values())
    mean_image_s = sum(float(next(iter(t))) for t in by_image.values()) / len(by_image)
    timing = report["timing"]  # segmentation + pose per image, not the pose stage's share per estimate
    assert mean_image_s > 0.5 * (timing["segment"]["mean_s"] + timing["mesh_pose"]["mean_s"])


@pytest.mark.parametrize("motion", ["static", "moving"])
def test_tracking_protocols_score_tracked_poses_over_time(dataset, tmp_path, motion):
    cfg = EvalConfig(data=str(dataset), pose=("mesh",), tracker="particle,gaussian", track_seconds=(0.2, 0.4),
                     motion=motion, limit=1, check=False)
    report = evaluate(cfg, tmp_path, show_progress=False)
    stages = ["particle@0.2s", "particle@0.4s", "gaussian@0.2s", "gaussian@0.4s"]
    assert set(stages) <= set(report["pose"])
    rows = list(csv.DictReader(open(tmp_path / "instances.csv")))
    n_objects = sum(r["stage"] == "segmentation" for r in rows)
    for stage in stages:
        scored = [r for r in rows if r["stage"] == stage]
        assert len(scored) == n_objects > 0
        assert report["pose"][stage]["all"]["n"] >= n_objects - 1  # every detected object got a track
    if motion == "static":  # objects at rest: the trackers keep the mesh pose's accuracy
        for stage in stages:
            assert report["pose"][stage]["all"]["adds_auc"] > report["pose"]["mesh_pose"]["all"]["adds_auc"] - 8
    tracking = report["tracking"]
    assert tracking["particle"]["t"] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert all(0 <= x <= 100 for tr in tracking.values() for x in tr["lost_rate"])
    assert (tmp_path / "tracking.png").is_file() and "Tracking over time" in (tmp_path / "report.md").read_text()
    assert {"particle", "gaussian"} <= set(report["timing"])  # the tracker's name, as in report["tracking"]
    for stage in stages:  # every scored stage writes its BOP results: one row per estimate at that time
        poses = list(csv.DictReader(open(tmp_path / results_filename(stage, "val"))))
        assert len(poses) >= report["pose"][stage]["all"]["n"] > 0
        assert len(poses[0]["R"].split()) == 9 and float(poses[0]["t"].split()[2]) > 400  # mm


def test_bop_results_leave_out_failed_estimates_and_give_the_image_time(dataset):
    """A failed estimate (too few depth points: identity pose, score 0) is no BOP results row; every row of the
    image carries the image's time (segmentation + pose stage), not a share of it."""
    def half_fail(dets, depth, camera):
        T = np.eye(4)
        T[2, 3] = 1.0
        return [PoseEstimate(d.label, d.category_id, np.eye(4) if k == 0 else T, 0.0 if k == 0 else 0.9, k, False,
                             "too_few_points" if k == 0 else "ok") for k, d in enumerate(dets)]

    catalog = load_catalog()
    cfg = EvalConfig(data=str(dataset), split="val", pose=("mask",), check=False)
    sample = DatasetReader(dataset).split("val")[0]
    pipeline = Pipeline(stages.build("segmenter", "gt"), "none", None, None, catalog=catalog, seed=0)
    res = evaluate_image(cfg, sample, pipeline, catalog, {"mask": half_fail})
    rows = res.poses["mask_pose"]
    assert res.n_detections >= 2 and len(rows) == res.n_detections - 1
    assert all(r["score"] == 0.9 for r in rows)
    assert {r["time"] for r in rows} == {res.seconds["segment"] + res.seconds["mask_pose"]}


def _parse_result_filename(name: str):
    """bop_toolkit's ``inout.parse_result_filename`` (its source, as the toolkit is no dependency)."""
    parts = name.split(".")
    result_name, ext = parts[0], ".".join(parts[1:])
    info = result_name.split("_")
    dataset_info = info[1].split("-")
    split_type = str(dataset_info[2]) if len(dataset_info) > 2 else None
    return result_name, info[0], dataset_info[0], dataset_info[1], split_type, ext


@pytest.mark.parametrize("stage,method", [("mesh_pose", "meshpose"), ("mask_ray_pose", "maskraypose"),
                                          ("mesh_pose+0.020", "meshpose+0p020"), ("mesh_pose-0.010", "meshpose-0p010"),
                                          ("particle@0.3s", "particle@0p3s"), ("gaussian@1s", "gaussian@1s")])
def test_results_filenames_parse_as_the_bop_toolkit_reads_them(stage, method):
    name = results_filename(stage, "test")
    assert _parse_result_filename(name) == (name[: -len(".csv")], method, "tablesim", "test", None, "csv")


def test_overlays_draw_the_first_images_with_truth_outlines_in_the_truth_colour(dataset, tmp_path):
    from PIL import Image

    from tablesim.eval.overlays import TRUTH_COLOUR

    evaluate(EvalConfig(data=str(dataset), split="val", limit=1, check=False), tmp_path / "none", show_progress=False)
    assert not (tmp_path / "none" / "overlays").exists()  # default: none drawn
    evaluate(EvalConfig(data=str(dataset), split="val", pose=("mask", "mesh"), check=False), tmp_path / "two",
             show_progress=False, overlays=2)
    split = DatasetReader(dataset).split("val")
    files = sorted((tmp_path / "two" / "overlays").iterdir())
    assert [f.name for f in files] == [f"{split[k].image_id:06d}.png" for k in range(2)]
    for k, f in enumerate(files):
        sample = split[k]
        img = np.asarray(Image.open(f).convert("RGB"))  # read back by PIL, not by tablesim
        assert img.shape == sample.rgb.shape
        green = np.all(img == TRUTH_COLOUR, axis=-1)
        assert green.sum() > 20
        # green lies on the rendered full silhouettes' borders (within 2 px), nowhere else
        import cv2

        edges = np.zeros(green.shape, np.uint8)
        for g in sample.gts:
            m = g.mask.astype(np.uint8)
            edges |= m & ~cv2.erode(m, np.ones((3, 3), np.uint8))
        edges = cv2.dilate(edges, np.ones((5, 5), np.uint8)).astype(bool)
        assert edges[green].mean() > 0.95
    with pytest.raises(ConfigError, match="overlays >= 0"):
        evaluate(EvalConfig(data=str(dataset), split="val", check=False), tmp_path / "bad", show_progress=False,
                 overlays=-1)
