"""``tablesim evaluate``: run perception stages on a generated split and score them against the exact truth.

Per image (read back from the files by ``DatasetReader``): optional test-time depth noise and RGB augmentation
(seeded by ``(seed, image_id)``), the segmenter, the one-to-one matching of detections to the visible ground
truth (IoU >= 0.5, ``metrics.match_detections``), then every pose stage on the detections. Ground-truth objects
with no visible pixel are not counted (nothing can see them). As in the thesis, pose scores use only detected
objects; the detection rate says how many those are.

With ``tracker`` set, every image's scene is replayed and tracked (``tablesim.eval.tracking``: the static or
moving protocol). Under a geometric test-time augmentation the image no longer matches the ground-truth poses,
so only segmentation is scored then.

With ``bop`` set instead of ``data``, the images, truth and object models come from a standard BOP dataset
(:mod:`tablesim.dataset.bop_input`: its targets only, no ``tablesim check``, no tracking, no learned or colour
segmenter); the stages and the report are the same.

With ``segmenter="results"`` the detections are another detector's masks: the COCO results file ``results``
(:class:`~tablesim.perception.segment.ResultsSegmenter`, matched to the images by COCO image id, results under
``score_threshold`` dropped), checked against the split's COCO file before any work; they are refined, posed and
(static protocol, or ``reinit`` off) tracked like a segmenter's. :func:`evaluate_results` instead scores such a
file's mask AP alone, running no stage.

``evaluate(..., overlays=N)`` also draws the first N images' detections and poses over their rgb
(``OUT/overlays/{image_id:06d}.png``, :mod:`tablesim.eval.overlays`).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from tablesim import bop_metrics, codecs, metrics
from tablesim.augment import AUGMENT_PRESETS, augmentation
from tablesim.dataset.bop import canonical_obj_ids, canonical_pose
from tablesim.dataset.bop_input import BopDatasetReader, eval_catalog
from tablesim.dataset.check import check_dataset
from tablesim.dataset.coco import load_coco
from tablesim.dataset.files import manifest_appearance, parse_split, split_ranges
from tablesim.dataset.reader import DatasetReader, images_in, inside
from tablesim.errors import ConfigError, DatasetError
from tablesim.eval.overlays import overlay_path, write_overlay
from tablesim.eval.report import bop_pose, build_report, prepare_out, write_report
from tablesim.eval.tracking import renderer_for, stage_name, track_image
from tablesim.geometry import mask_bbox
from tablesim.io import json_ready, read_json, write_json
from tablesim.metrics import coco_ap
from tablesim.perception import stages
from tablesim.perception.pipeline import Pipeline
from tablesim.perception.types import Observation
from tablesim.seeding import stream
from tablesim.sensors import DEPTH_NOISE_MODELS, DepthSensor
from tablesim.versions import stack
from tablesim.workers import exit_with_parent

BOP_REFUSED_SEGMENTERS = ("learned", "color")  # trained on / tuned to tablesim's classes
HUE_SEGMENTERS = ("color",)  # need the objects' unique hues (a dataset with appearance: hue)


def open_split(cfg: EvalConfig):
    """The split ``cfg`` evaluates: of the BOP dataset (``cfg.bop``) or of the tablesim dataset (``cfg.data``)."""
    if cfg.bop is not None:
        return BopDatasetReader(cfg.bop).split(cfg.split)
    return DatasetReader(cfg.data).split(cfg.split)


def make_pose_estimators(kinds, catalog) -> dict:
    """One estimator per pose kind (:mod:`tablesim.perception.stages`): ``mask`` (thesis centroid), ``mask_ray``
    (centroid + per-class ray shift), ``mesh`` (rigid CPD + ICP to the class model, warmed up)."""
    return {k: stages.build("pose", k, catalog=catalog) for k in kinds}


def shifted(est, offset: float):
    """``est`` with its translation moved ``offset`` m along the viewing ray (away from the camera if > 0)."""
    if offset == 0.0 or est.status == "too_few_points":
        return est

    T = est.T_cam_obj.copy()
    T[:3, 3] += offset * T[:3, 3] / np.linalg.norm(T[:3, 3])
    return replace(est, T_cam_obj=T)


@dataclass(frozen=True)
class EvalConfig:
    """What to run and on which data; ``offsets`` (m) sweep the mask pose's bias offset (thesis Table 4.4)."""

    data: str | None = None  # a tablesim dataset, or
    split: str = "val"
    segmenter: str = "gt"
    checkpoint: str | None = None  # the learned segmenter's weights (default: the shipped checkpoint)
    refine: str = "none"
    pose: tuple[str, ...] = ("mask",)
    tracker: str = "none"  # none, particle, gaussian, or both comma-separated
    track_seconds: tuple[float, ...] = (1.0, 3.0)
    motion: str = "static"  # tracking protocol: static (thesis) or moving
    reinit: bool = True  # re-detect and restart low-scoring tracks
    hz: float = 10.0
    noise: str = "none"
    augment: str = "none"
    offsets: tuple[float, ...] = (0.0,)
    seed: int = 0
    limit: int | None = None
    check: bool = True
    bop: str | None = None  # a standard BOP dataset ROOT/NAME instead of ``data`` (tablesim.dataset.bop_input)
    results: str | None = None  # segmenter "results": the COCO results file it serves
    score_threshold: float = 0.0  # segmenter "results": results scoring less are dropped

    def __post_init__(self):
        if (self.data is None) == (self.bop is None):
            raise ConfigError(f"expected exactly one of --data (a tablesim dataset) and --bop (a BOP dataset), found "
                              f"data={self.data!r}, bop={self.bop!r}")
        if self.bop is not None:
            if self.trackers:
                raise ConfigError(f"tracking replays the MuJoCo scene of a tablesim dataset; a BOP dataset "
                                  f"({self.bop}) has none: use --tracker none with --bop")
            if self.segmenter in BOP_REFUSED_SEGMENTERS:
                raise ConfigError(f"the {self.segmenter} segmenter only knows tablesim's object classes, not those of "
                                  f"the BOP dataset {self.bop}: use --segmenter gt or degraded with --bop")

        self._check_results()
        stages.validate("segmenter", self.segmenter, self.checkpoint)
        stages.validate("refiner", self.refine)
        for p in self.pose:
            stages.validate("pose", p)
        for t in self.trackers:
            stages.validate("tracker", t)
        if self.motion not in ("static", "moving"):
            raise ConfigError(f"unknown tracking protocol {self.motion!r}; expected static or moving")
        if self.trackers and (not self.track_seconds or min(self.track_seconds) <= 0 or self.hz <= 0):
            raise ConfigError(f"expected positive --track-seconds and hz, found {self.track_seconds}, {self.hz}")
        if self.trackers and self.augment not in ("none",):
            raise ConfigError("tracking replays the scene and cannot apply an RGB augmentation; use --augment none")
        if self.noise not in DEPTH_NOISE_MODELS:
            raise ConfigError(f"unknown noise model {self.noise!r}; expected one of: {', '.join(DEPTH_NOISE_MODELS)}")
        if self.augment not in AUGMENT_PRESETS:
            raise ConfigError(f"unknown augmentation {self.augment!r}; expected one of: {', '.join(AUGMENT_PRESETS)}")
        if self.limit is not None and (isinstance(self.limit, bool) or not isinstance(self.limit, int)
                                       or self.limit < 1):
            raise ConfigError(f"expected --limit >= 1 (images) or none for all, found {self.limit!r}")

    def _check_results(self) -> None:
        """The results segmenter's options: a file with it and only with it, on tablesim images as stored."""
        if self.segmenter != "results":
            if self.results is not None or self.score_threshold != 0.0:
                raise ConfigError(f"a results file and score threshold are for --segmenter results; found segmenter "
                                  f"{self.segmenter!r} with results={self.results!r}, score_threshold="
                                  f"{self.score_threshold!r} (alone, --results scores the file's mask AP)")
            return
        if self.results is None:
            raise ConfigError("the results segmenter serves another detector's masks: give the COCO results file "
                              "(--results FILE)")
        if self.bop is not None:
            raise ConfigError(f"COCO results are matched to a tablesim dataset's COCO image ids; found --bop "
                              f"{self.bop}: use --data with --segmenter results")
        if self.augment != "none":
            raise ConfigError(f"the results' masks were found on the stored images; --augment {self.augment} changes "
                              f"them: use --augment none with --segmenter results")
        if self.trackers and self.motion == "moving" and self.reinit:
            raise ConfigError("the results' masks show the stored image, where the moving protocol starts; a "
                              "re-detection on a later frame would serve them where the objects have moved: use "
                              "--motion static, or --no-reinit (tracks start from the results and are never "
                              "re-detected)")

    @property
    def trackers(self) -> tuple[str, ...]:
        return tuple(t.strip() for t in self.tracker.split(",") if t.strip() and t.strip() != "none")

    def track_stages(self) -> list[str]:
        """``particle@1s``-style stage names: one per tracker and scoring time."""

        return [stage_name(t, s) for t in self.trackers for s in self.track_seconds]

    @property
    def pose_scored(self) -> bool:
        return self.augment == "none"

    def stages(self) -> list[tuple[str, str, float]]:
        """(stage name, pose kind, offset) for every pose stage: ``mesh_pose``, or ``mesh_pose+0.020`` in an
        offset sweep (the translation shifted by the offset along the viewing ray, thesis Table 4.4)."""
        if not self.pose_scored:
            return []
        if self.offsets == (0.0,):
            return [(stages.report_name("pose", k), k, 0.0) for k in self.pose]
        return [(f"{stages.report_name('pose', k)}{o:+.3f}", k, o) for k in self.pose for o in self.offsets]


@dataclass
class ImageResult:
    """What one image contributes: per-instance rows, COCO results and GT entries, timings."""

    rows: list[dict] = field(default_factory=list)
    results: list[dict] = field(default_factory=list)
    gt_annotations: list[dict] = field(default_factory=list)
    image: dict = field(default_factory=dict)
    poses: dict[str, list[dict]] = field(default_factory=dict)
    n_gt: int = 0
    n_matched: int = 0
    n_wrong: int = 0
    n_detections: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    curve: list[dict] = field(default_factory=list)  # tracking: one entry per tracker and frame


def prepare_inputs(cfg: EvalConfig, sample):
    """(rgb, depth, visible ``Truth`` list, rng) after the configured test-time noise and augmentation; the rng
    (seeded by ``(seed, image_id)``) goes on to the segmenter."""

    rng = stream(cfg.seed, sample.image_id, purpose="evaluation")
    depth = sample.depth
    if cfg.noise != "none":  # "none": the stored depth as it is (no copy, no second range cut)
        depth = DepthSensor(cfg.noise, near=sample.camera.near, far=sample.camera.far).read(sample, rng).depth
    gts = [g for g in sample.gts if g.mask_visib.any()]
    rgb = sample.rgb
    if cfg.augment != "none":

        rgb, masks, depth = augmentation(cfg.augment)(rgb, [g.mask_visib for g in gts], depth, rng=rng)
        gts = [replace(g, mask_visib=m) for g, m in zip(gts, masks) if m.any()]
    return rgb, depth, gts, rng


def evaluate_image(cfg: EvalConfig, sample, pipeline: Pipeline, catalog, estimators=None,
                   tracking: dict | None = None, model_depth=None, overlay: Path | None = None) -> ImageResult:
    """Score one image: ``pipeline`` (segmenter and refiner, no tracker) detects, ``estimators`` (pose kind ->
    estimator; default: built from ``cfg.pose``) pose; ``tracking`` (the chunk's renderer and stage objects) when
    trackers are configured; ``model_depth`` (an ``eval.model_depth.ModelDepthRenderer``) for VSD, which is left
    out without it. VSD's test depth is the depth the pipeline saw (test-time noise included). With ``overlay``
    (a PNG path) the image's detections and poses are drawn there (:mod:`tablesim.eval.overlays`; truth
    outlines only where poses are scored)."""

    out = ImageResult()
    select = getattr(pipeline.segmenter, "select", None)  # a results segmenter serves this image's results
    if select is not None:
        select(sample.image_id)
    rgb, depth, gts, rng = prepare_inputs(cfg, sample)
    estimators = estimators if estimators is not None else make_pose_estimators(cfg.pose, catalog)
    kinds = list(dict.fromkeys(kind for _, kind, _ in cfg.stages()))
    found = pipeline.run_stages(Observation(rgb, depth, sample.camera, tuple(gts)), rng=rng,
                                poses={k: estimators[k] for k in kinds})
    detections = found.detections
    if overlay is not None:
        write_overlay(overlay, rgb, detections, found.poses, kinds, gts if cfg.pose_scored else [], sample.camera.K,
                      catalog, sample.camera.intrinsics.dist)
    out.seconds["segment"] = found.times["segment"]
    if pipeline.refiner is not None:
        out.seconds["refine"] = found.times["refine"]
    H, W = depth.shape
    out.image = {"id": sample.image_id, "width": W, "height": H, "file_name": f"{sample.scene_id}/{sample.im_id}"}
    for g in gts:
        out.gt_annotations.append({
            "image_id": sample.image_id, "category_id": g.category_id, "iscrowd": 0,
            "segmentation": codecs.encode_mask(g.mask_visib), "area": int(g.mask_visib.sum()),
            "bbox": _bbox(g.mask_visib),
        })
    out.results = metrics.coco_results({sample.image_id: detections})
    m = metrics.match_detections([g.mask_visib for g in gts], [g.label for g in gts], [d.mask for d in detections],
                                 [d.label for d in detections], [d.score for d in detections])
    out.n_gt, out.n_matched, out.n_wrong, out.n_detections = m.n_gt, m.n_matched, m.n_wrong_class, m.n_detections
    gt_iou = m.gt_iou
    ids = {"image_id": sample.image_id, "scene_id": sample.scene_id, "im_id": sample.im_id}
    for g_idx, g in enumerate(gts):
        d = int(m.gt_to_det[g_idx])
        out.rows.append({**ids, "instance_id": g.instance_id, "label": g.label, "stage": "segmentation",
                         "detected": d >= 0, "iou": float(gt_iou[g_idx]), "visib_fract": g.visib_fract,
                         "predicted": detections[d].label if d >= 0 else ""})
    syms: dict = {}  # class name -> its BOP symmetry transformations, built on first use
    gt_depth: dict = {}  # ground-truth index -> the model's depth at the truth, rendered on first use
    canonical = canonical_obj_ids(catalog)
    for stage, kind, offset in cfg.stages():
        estimates = [shifted(e, offset) for e in found.poses[kind]]
        out.seconds[stage] = found.times[kind]
        by_det = {e.detection: e for e in estimates}
        image_s = out.seconds["segment"] + out.seconds.get("refine", 0.0) + out.seconds[stage]
        out.poses[stage] = [bop_pose(sample, e, image_s, canonical, catalog) for e in estimates
                            if e.status != "too_few_points"]
        for g_idx, g in enumerate(gts):
            d = int(m.gt_to_det[g_idx])
            row = {**ids, "instance_id": g.instance_id, "label": g.label, "stage": stage, "detected": d >= 0,
                   "iou": float(gt_iou[g_idx])}
            est = by_det.get(d)
            if est is not None and est.status != "too_few_points":  # "did_not_converge" still has a pose
                row.update(metrics.pose_errors(est.T_cam_obj, g.T_cam_obj, catalog.get(g.label).model_points,
                                               est.has_rotation))
                if est.has_rotation:
                    row.update(_bop_errors(est, g, catalog.get(g.label), sample.camera.K, syms, canonical))
                    if model_depth is not None:
                        cls = catalog.get(g.label)
                        if g_idx not in gt_depth:
                            gt_depth[g_idx] = model_depth.depth(cls, g.T_cam_obj)
                        row["vsd"] = bop_metrics.vsd(model_depth.depth(cls, est.T_cam_obj), gt_depth[g_idx], depth,
                                                     sample.camera.K, diameter=cls.diameter,
                                                     dist=sample.camera.intrinsics.dist)
            out.rows.append(row)
    for name in cfg.trackers:

        rows, curve, secs, poses = track_image(cfg, sample, name, tracking["renderer"], catalog, tracking)
        out.rows += rows
        out.curve += curve
        out.poses.update(poses)
        out.seconds[name] = float(np.mean(secs)) if secs else 0.0
    return out


def _bbox(mask: np.ndarray) -> list[int]:

    return list(mask_bbox(mask))


def _bop_errors(est, gt, cls, K, syms: dict, canonical: frozenset[int]) -> dict:
    """BOP 19 MSSD (m) and MSPD (px) of one estimate, with the class' model points and catalog symmetries
    sampled as the BOP toolkit does (``bop_metrics.symmetry_transformations``, ``max_sym_disc_step`` 0.01); a
    fully symmetric class (``canonical``: the sphere) compares centres only, as its BOP files state it."""
    if cls.name not in syms:
        syms[cls.name] = bop_metrics.symmetry_transformations(cls.symmetries_discrete, cls.symmetries_continuous)
    T_e = canonical_pose(est.T_cam_obj, cls.category_id, canonical)
    T_g = canonical_pose(gt.T_cam_obj, cls.category_id, canonical)
    args = (T_e[:3, :3], T_e[:3, 3], T_g[:3, :3], T_g[:3, 3])
    mspd = bop_metrics.mspd(*args, K, cls.model_points, syms[cls.name])
    return {"mssd_m": bop_metrics.mssd(*args, cls.model_points, syms[cls.name]),
            "mspd_px": mspd if np.isfinite(mspd) else float("inf")}  # a point on the camera plane: failed


def _evaluate_chunk(cfg: EvalConfig, indices: list[int], overlay_out: Path | None = None,
                    overlays: int = 0) -> list[ImageResult]:

    split = open_split(cfg)
    catalog = eval_catalog(cfg.bop, cfg.data)
    segmenter = stages.build("segmenter", cfg.segmenter, checkpoint=cfg.checkpoint, catalog=catalog,
                             **results_context(cfg))
    pipeline = Pipeline(segmenter, cfg.refine, None, None, catalog=catalog, seed=cfg.seed)
    estimators = make_pose_estimators(cfg.pose, catalog) if cfg.pose_scored else {}
    tracking = None
    if cfg.trackers and indices:

        mesh = estimators.get("mesh") or make_pose_estimators(("mesh",), catalog)["mesh"]
        tracking = {"renderer": renderer_for(split[indices[0]]), "segmenter": pipeline.segmenter,
                    "refiner": pipeline.refiner, "mesh": mesh}
    from tablesim.eval.model_depth import VsdRenderers

    model_depths = VsdRenderers()
    try:
        out = []
        for k in indices:
            sample = split[k]
            model_depth = model_depths.get(sample.camera.intrinsics) if cfg.pose_scored else None
            overlay = overlay_path(overlay_out, sample.image_id) if overlay_out is not None and k < overlays else None
            out.append(evaluate_image(cfg, sample, pipeline, catalog, estimators, tracking, model_depth, overlay))
        return out
    finally:
        if tracking is not None:
            tracking["renderer"].close()
        model_depths.close()


def check_data(data: str | Path, check: bool = True) -> Path:
    """The dataset root ``data``, after ``tablesim check`` (with ``check``); a DatasetError when it has no
    ``dataset.json`` or the check finds problems (the first 10 are listed)."""
    root = Path(data)
    if not (root / "dataset.json").is_file():
        raise DatasetError(f"expected a tablesim dataset (with dataset.json) at {root}, found none")
    if check:
        problems = check_dataset(root, max_problems=10)
        if problems:
            listed = "\n  ".join(str(p) for p in problems)
            raise DatasetError(f"{root} fails `tablesim check` ({len(problems)}+ problems), e.g.:\n  {listed}")
    return root


def validate(cfg: EvalConfig):
    """Fail before any long work: the dataset must load, have the split (with images), and pass ``tablesim
    check`` (unless ``cfg.check`` is off; a BOP dataset is not checked, only read); a results segmenter's file
    is read and every result checked against the split."""
    if cfg.bop is not None:
        return open_split(cfg)
    check_appearance(cfg, Path(cfg.data))  # before the (long) check
    split = DatasetReader(check_data(cfg.data, cfg.check)).split(cfg.split)
    if cfg.segmenter == "results":
        seg = stages.build("segmenter", "results", **results_context(cfg))
        if seg.n_results and not seg.n_kept:
            raise ConfigError(f"expected some results scoring at least --score-threshold {cfg.score_threshold}, found "
                              f"none of the {seg.n_results} in {cfg.results}")
    return split


def check_appearance(cfg: EvalConfig, root: Path) -> None:
    """The ``color`` segmenter finds objects by their unique hues: a ConfigError on a dataset whose objects are
    drawn otherwise (its manifest's ``tablesim_appearance``: texture, random_texture)."""
    if cfg.segmenter not in HUE_SEGMENTERS or not (root / "dataset.json").is_file():
        return  # no manifest: check_data says so
    look = manifest_appearance(read_json(root / "dataset.json"))
    if cfg.segmenter in HUE_SEGMENTERS and look != "hue":
        raise ConfigError(f"the {cfg.segmenter} segmenter finds objects by their unique hues; expected a dataset "
                          f"generated with appearance: hue, found {root} made with appearance: {look} (use "
                          "--segmenter gt, degraded or learned)")


def split_coco(root: Path, split: str) -> dict:
    """The COCO ground-truth dict of ``split`` of the tablesim dataset at ``root`` (a DatasetError without one)."""
    manifest = read_json(root / "dataset.json")
    images_in(manifest, split, root)
    coco_files = manifest.get("files", {}).get("coco", {})
    if split not in coco_files:
        raise DatasetError(f"{root}: expected a COCO file for split {split!r}, found splits {sorted(coco_files)}")
    return read_json(inside(root, coco_files[split], "the COCO file of split " + repr(split)))


def results_context(cfg: EvalConfig) -> dict:
    """The results segmenter's context for :func:`tablesim.perception.stages.build` (``{}`` for any other
    segmenter): the file, the split's image sizes and class names (from its COCO file), the image ids of the
    dataset's other splits and the score threshold."""
    if cfg.segmenter != "results":
        return {}
    root = Path(cfg.data)
    coco = split_coco(root, cfg.split)
    cfg_ds = read_json(root / "dataset.json")["config"]
    other = {i + 1: name for name, r in split_ranges(cfg_ds["num"], parse_split(cfg_ds["split"])).items()
             if name != cfg.split for i in r}
    return {"results": cfg.results, "score_threshold": cfg.score_threshold, "other_images": other,
            "images": {im["id"]: (int(im["height"]), int(im["width"])) for im in coco["images"]},
            "categories": {c["id"]: c["name"] for c in coco["categories"]}}


def check_workers(workers) -> int:
    """``workers`` (processes) as an int >= 1, else a ConfigError."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"expected --workers >= 1 (processes), found {workers!r}")
    return workers


def check_overlays(overlays) -> int:
    """``overlays`` (images to draw) as an int >= 0, else a ConfigError."""
    if isinstance(overlays, bool) or not isinstance(overlays, int) or overlays < 0:
        raise ConfigError(f"expected --overlays >= 0 (images to draw; 0 = none), found {overlays!r}")
    return overlays


def evaluate(cfg: EvalConfig, out: str | Path, workers: int = 1, show_progress: bool = True,
             overlays: int = 0) -> dict:
    """Run and score ``cfg``; write the report files into ``out`` (created, and checked writable, before any
    work); return the report dict. ``overlays``: draw the first that many images into ``out/overlays/``
    (:mod:`tablesim.eval.overlays`)."""

    check_workers(workers)
    check_overlays(overlays)
    out = prepare_out(out)
    split = validate(cfg)
    n = len(split) if cfg.limit is None else min(cfg.limit, len(split))
    chunks = [list(range(s, min(s + 8, n))) for s in range(0, n, 8)]
    results: list[ImageResult] = []
    t0 = time.perf_counter()
    bar = _bar(n, show_progress)
    draw = (out, overlays) if overlays else (None, 0)
    if workers == 1:
        for c in chunks:
            results.extend(_evaluate_chunk(cfg, c, *draw))
            bar.update(len(c))
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=exit_with_parent,
                                 initargs=(os.getpid(),)) as pool:
            for c, res in zip(chunks, pool.map(_evaluate_chunk, [cfg] * len(chunks), chunks,
                                               [draw[0]] * len(chunks), [draw[1]] * len(chunks))):
                results.extend(res)
                bar.update(len(c))
    bar.close()
    report = build_report(cfg, results, time.perf_counter() - t0)
    write_report(out, cfg, report, results)
    return report


def _bar(total: int, enabled: bool):

    return tqdm(total=total, unit="image", disable=not enabled, dynamic_ncols=True)


def evaluate_results(data: str | Path, split: str, results: str | Path, out: str | Path, iou_type: str = "segm",
                     check: bool = True):
    """Score a COCO results file (e.g. from an outside segmenter) against a split's COCO ground truth:
    writes ``report.json`` with ``{"segmentation": {"mask_ap": ...}}``. As :func:`evaluate`, ``out`` is checked
    and the dataset passes ``tablesim check`` (with ``check``) first; a split without images is a DatasetError,
    and a result naming an image or category the split does not have is a ConfigError, before any scoring."""

    out = prepare_out(out)
    root = check_data(data, check)
    manifest = read_json(root / "dataset.json")
    images_in(manifest, split, root)
    coco_files = manifest.get("files", {}).get("coco", {})
    if split not in coco_files:
        raise DatasetError(f"{root}: expected a COCO file for split {split!r}, found splits {sorted(coco_files)}")
    res = read_json(results, ConfigError)
    ap = coco_ap(load_coco(inside(root, coco_files[split], "the COCO file of split " + repr(split))), res, iou_type)
    report = json_ready({"config": {"data": str(data), "split": split, "results": str(results), "iou_type": iou_type},
                         "segmentation": {"mask_ap" if iou_type == "segm" else "bbox_ap": ap}, "stack": stack()})
    write_json(out / "report.json", report, indent=2)
    return report
