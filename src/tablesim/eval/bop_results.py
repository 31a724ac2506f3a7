"""Score any method's BOP 19 pose results (``METHOD_DATASET-SPLIT.csv``) on a BOP dataset, as the BOP toolkit does.

``tablesim evaluate --poses FILE.csv`` with ``--bop ROOT/NAME`` (any BOP dataset) or ``--data DIR`` (a tablesim
dataset: its ``bop/`` folder). The protocol is ``eval_bop19_pose.py``'s, step by step:

- Results: the BOP 19 CSV (``scene_id,im_id,obj_id,score,R,t,time``; R row-major, t in mm, time in s, one time per
  image, -1 when unknown); the file name must parse as BOP's ``METHOD_DATASET-SPLIT[_ID].csv``.
- Targets: the dataset's ``{split}_targets_bop19.json`` (``inst_count`` per image and object); for a BOP 24
  image-targets file, every object with an instance of ``visib_fract >= 0.1`` in the image, counted.
- Valid ground truth (``visib_gt_min = -1``): per image and object, the ``inst_count`` most visible instances.
- Estimates: per image and object, the ``inst_count`` best-scored (``n_top = -1``); others and estimates of
  images or objects that are not targets are left out (counted in the report).
- Errors of each kept estimate w.r.t. each valid instance of its object: VSD (model depth rendered with MuJoCo,
  BOP 19 taus, delta 15 mm, normalized by the diameter), MSSD (over the model's vertices, as the toolkit's
  ``models_eval`` points) and MSPD, symmetries sampled as ``get_symmetry_transformations``.
- Matching (``pose_matching.match_poses``), recall per threshold, AR per error, AR = their mean; per object AR;
  ``average_time_per_image`` = the mean of the images' times (``bop19_average_time_per_image``), -1 when any
  estimate has none.

One departure, on purpose: objects with two or more continuous symmetry axes (a sphere) are symmetric under every
rotation, which the toolkit's union of single-axis rotations does not cover; tablesim compares their centres only
(both rotations set to the identity, where tablesim's own ground truth stores them). The toolkit fails such an
estimate unless its R is the identity; the report counts them (``rotation_ignored``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from tablesim import bop_metrics
from tablesim.dataset.bop import canonical_obj_ids, canonical_pose
from tablesim.dataset.bop_input import BopDatasetReader, eval_catalog
from tablesim.dataset.files import BOP_DIR
from tablesim.errors import ConfigError, DatasetError
from tablesim.eval.harness import check_data
from tablesim.eval.report import prepare_out
from tablesim.geometry import make_pose
from tablesim.io import atomic_write_bytes, json_ready, write_json
from tablesim.versions import stack

HEADER = "scene_id,im_id,obj_id,score,R,t,time"
MM = 1e-3
#: ``inout.check_consistent_timings``: the estimates of one image must state one time (within 1 ms).
TIME_TOL_S = 1e-3
#: How far R may be from a rotation (max |R^T R - I|) before the results file is refused.
ROTATION_TOL = 1e-3
RESULT_NAME = re.compile(r"^(?P<method>[^_]+)_(?P<dataset>[^-_]+)-(?P<split>[^_.]+)(?:_[^.]*)?$")


@dataclass(frozen=True)
class PoseEstimate:
    """One results row: ``T_cam_obj`` (4, 4) in metres in the model's frame, ``time`` in s (-1 = unknown)."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    T_cam_obj: np.ndarray
    time: float
    line: int


def result_name(path: str | Path) -> tuple[str, str, str]:
    """``(method, dataset, split)`` of a BOP results file name ``METHOD_DATASET-SPLIT[_ID].csv`` (the toolkit's
    ``parse_result_filename``; SPLIT may carry a split type, ``test-primesense``); a DatasetError otherwise."""
    path = Path(path)
    stem, _, ext = path.name.partition(".")
    m = RESULT_NAME.match(stem)
    if ext != "csv" or m is None:
        raise DatasetError(f"{path}: expected a BOP results file name METHOD_DATASET-SPLIT.csv (no '_' in METHOD, "
                           f"e.g. mymethod_ycbv-test.csv), found {path.name!r}")
    return m["method"], m["dataset"], m["split"]


def _numbers(text: str, n: int, what: str, where: str) -> np.ndarray:
    try:
        values = np.array([float(x) for x in text.split()], dtype=np.float64)
    except ValueError:
        raise DatasetError(f"{where}: expected {what} as {n} space-separated numbers, found {text!r}") from None
    if values.size != n or not np.all(np.isfinite(values)):
        raise DatasetError(f"{where}: expected {what} as {n} finite numbers, found {text!r}")
    return values


def _row(fields: list[str], where: str) -> PoseEstimate:
    if len(fields) != 7:
        raise DatasetError(f"{where}: expected 7 comma-separated fields ({HEADER}), found {len(fields)}")
    try:
        scene_id, im_id, obj_id = (int(f) for f in fields[:3])
        score, time = float(fields[3]), float(fields[6])
    except ValueError:
        raise DatasetError(f"{where}: expected integer scene_id, im_id, obj_id and numeric score and time, found "
                           f"{','.join(fields[:4] + fields[6:])!r}") from None
    if not (math.isfinite(score) and math.isfinite(time)):
        raise DatasetError(f"{where}: expected a finite score and time, found {score} and {time}")
    R = _numbers(fields[4], 9, "R (row-major 3x3)", where).reshape(3, 3)
    t = _numbers(fields[5], 3, "t (mm)", where)
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > ROTATION_TOL or np.linalg.det(R) < 0:
        raise DatasetError(f"{where}: expected R to be a rotation matrix, found |R^T R - I| = {off:.3g} and "
                           f"det = {np.linalg.det(R):.3g}")
    return PoseEstimate(scene_id, im_id, obj_id, score, make_pose(R, t * MM), time, int(where.rsplit(":", 1)[1]))


def read_results(path: str | Path) -> list[PoseEstimate]:
    """The estimates of a BOP 19 results CSV (header line optional, as the toolkit's ``load_bop_results``); a
    DatasetError naming the file and line for a malformed row, and for one image given two different times."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"expected a BOP results CSV at {path}, found none")
    result_name(path)
    out: list[PoseEstimate] = []
    times: dict[tuple[int, int], float] = {}
    with open(path, newline="") as f:
        for n, line in enumerate(f, start=1):
            if (n == 1 and HEADER in line) or not line.strip():
                continue
            est = _row(line.rstrip("\r\n").split(","), f"{path}:{n}")
            key = (est.scene_id, est.im_id)
            if est.time >= 0 and abs(times.setdefault(key, est.time) - est.time) > TIME_TOL_S:
                raise DatasetError(f"{path}:{n}: expected one time for all estimates of scene {key[0]} image "
                                   f"{key[1]} (BOP's time is the whole image's), found {times[key]} and {est.time}")
            out.append(est)
    if not out:
        raise DatasetError(f"{path}: expected at least one estimate, found none")
    return out


def valid_targets(gts, inst_counts: dict[int, int]) -> dict[int, list]:
    """Per targeted obj_id, its valid ground truths: the ``inst_count`` most visible instances (ties in gt order),
    as ``eval_calc_scores.py`` with ``visib_gt_min = -1``."""
    out = {}
    for obj_id, count in inst_counts.items():
        same = sorted((g for g in gts if g.category_id == obj_id), key=lambda g: -g.visib_fract)
        out[obj_id] = same[:count]
    return out


@dataclass
class Group:
    """One image and object: the kept estimates' scores (E,) and their errors w.r.t. the valid instances (E, G)
    (``mssd``, ``mspd`` normalized; ``vsd`` (E, G, T) or None)."""

    obj_id: int
    scores: np.ndarray
    mssd: np.ndarray
    mspd: np.ndarray
    vsd: np.ndarray | None


def score_image(sample, estimates: list[PoseEstimate], inst_counts: dict[int, int], catalog, model_depth=None,
                cache: dict | None = None) -> list[Group]:
    """The groups of one target image (``sample`` as ``BopSplitReader`` gives it); ``model_depth`` a
    ``ModelDepthRenderer`` for the image's camera, or None to leave VSD out."""
    cache = {} if cache is None else cache
    canonical = canonical_obj_ids(catalog)
    K, width = sample.camera.K, sample.camera.intrinsics.width
    groups = []
    for obj_id, gts in valid_targets(sample.gts, inst_counts).items():
        cls = catalog.by_id(obj_id)
        if ("syms", obj_id) not in cache:
            cache[("syms", obj_id)] = bop_metrics.symmetry_transformations(cls.symmetries_discrete,
                                                                           cls.symmetries_continuous)
        syms = cache[("syms", obj_id)]
        mine = [e for e in estimates if e.obj_id == obj_id]
        kept = sorted(mine, key=lambda e: -e.score)[: inst_counts[obj_id]]
        E, G = len(kept), len(gts)
        mssd, mspd = np.zeros((E, G)), np.zeros((E, G))
        vsd = None if model_depth is None else np.zeros((E, G, len(bop_metrics.VSD_TAUS)))
        gt_poses = [canonical_pose(g.T_cam_obj, obj_id, canonical) for g in gts]
        gt_depths = [] if model_depth is None else [model_depth.depth(cls, T) for T in gt_poses]
        for i, est in enumerate(kept):
            T_e = canonical_pose(est.T_cam_obj, obj_id, canonical)
            depth_e = None if model_depth is None else model_depth.depth(cls, T_e)
            for j, T_g in enumerate(gt_poses):
                args = (T_e[:3, :3], T_e[:3, 3], T_g[:3, :3], T_g[:3, 3])
                mssd[i, j] = bop_metrics.normalize_mssd(bop_metrics.mssd(*args, cls.vertices, syms), cls.diameter)
                e_px = bop_metrics.mspd(*args, K, cls.vertices, syms)
                mspd[i, j] = bop_metrics.normalize_mspd(e_px if np.isfinite(e_px) else np.inf, width)
                if vsd is not None:
                    vsd[i, j] = bop_metrics.vsd(depth_e, gt_depths[j], sample.depth, K, diameter=cls.diameter,
                                                dist=sample.camera.intrinsics.dist)
        groups.append(Group(obj_id, np.array([e.score for e in kept]), mssd, mspd, vsd))
    return groups


def _ar(groups: list[Group]) -> dict:
    """AR_VSD (None without VSD), AR_MSSD, AR_MSPD and AR (the mean of the three, or of MSSD and MSPD without VSD)
    of ``groups``; the estimates were cut to ``n_top`` already, so the matching takes them all."""
    mssd = bop_metrics.average_recall([(g.scores, g.mssd) for g in groups], bop_metrics.MSSD_THRESHOLDS, n_top=0)
    mspd = bop_metrics.average_recall([(g.scores, g.mspd) for g in groups], bop_metrics.MSPD_THRESHOLDS, n_top=0)
    with_vsd = bool(groups) and all(g.vsd is not None for g in groups)
    vsd = (bop_metrics.average_recall([(g.scores, g.vsd) for g in groups], bop_metrics.VSD_THRESHOLDS, n_top=0)
           if with_vsd else None)
    ar = bop_metrics.bop19_average_recall(vsd, mssd, mspd) if with_vsd else (mssd + mspd) / 2.0
    return {"ar_vsd": vsd, "ar_mssd": mssd, "ar_mspd": mspd, "ar": ar,
            "targets": int(sum(g.mssd.shape[1] for g in groups))}


def score_results(split_reader, estimates: list[PoseEstimate], with_vsd: bool = True,
                  progress=None, names: dict[int, str] | None = None) -> dict:
    """The BOP 19 scores of ``estimates`` on the target images of ``split_reader`` (a ``BopSplitReader``); see
    the module docstring. Returns the report's ``bop_results`` section (plain JSON data), per object keyed by
    ``names[obj_id]`` (default: the BOP catalog's ``obj_XXXXXX``)."""
    catalog = split_reader.reader.catalog
    names = {**{c.category_id: c.name for c in catalog}, **(names or {})}
    known = set(catalog.category_ids)
    unknown = sorted({e.obj_id for e in estimates} - known)
    if unknown:
        raise DatasetError(f"the results name obj_ids {unknown} that the dataset's models do not have; models: "
                           f"{sorted(known)}")
    by_image: dict[tuple[int, int], list[PoseEstimate]] = {}
    for e in estimates:
        by_image.setdefault((e.scene_id, e.im_id), []).append(e)
    canonical = canonical_obj_ids(catalog)
    from tablesim.eval.model_depth import VsdRenderers

    renderers = VsdRenderers()
    cache: dict = {}
    groups: list[Group] = []
    used = 0
    try:
        for k in range(len(split_reader)):
            sample = split_reader[k]
            counts = split_reader.inst_counts(k)
            mine = [e for e in by_image.get((sample.scene_id, sample.im_id), []) if e.obj_id in counts]
            model_depth = renderers.get(sample.camera.intrinsics) if with_vsd else None
            image_groups = score_image(sample, mine, counts, catalog, model_depth, cache)
            used += sum(g.scores.size for g in image_groups)
            groups += image_groups
            if progress is not None:
                progress()
    finally:
        renderers.close()
    times = {(e.scene_id, e.im_id): e.time for e in estimates}
    per_object = {names[o]: _ar([g for g in groups if g.obj_id == o])
                  for o in sorted({g.obj_id for g in groups})}
    return {
        **_ar(groups),
        "average_time_per_image": (float(np.mean(list(times.values())))
                                   if all(e.time >= 0 for e in estimates) else -1.0),
        "estimates": len(estimates), "estimates_scored": used, "estimates_left_out": len(estimates) - used,
        "images": len(split_reader),
        "rotation_ignored": sum(1 for e in estimates if e.obj_id in canonical
                                and not np.allclose(e.T_cam_obj[:3, :3], np.eye(3), atol=1e-6)),
        "per_object": per_object,
    }


def split_folder(split: str) -> str:
    """The split folder a results name's SPLIT means: ``test-primesense`` -> ``test_primesense`` (BOP's
    ``{split}_{split_type}``)."""
    return "_".join(split.split("-", 1))


def evaluate_poses(poses: str | Path, out: str | Path, data: str | Path | None = None, bop: str | Path | None = None,
                   split: str | None = None, with_vsd: bool = True, check: bool = True, show_progress: bool = False
                   ) -> dict:
    """Score the BOP results file ``poses`` on a tablesim dataset ``data`` (its BOP files) or a BOP dataset
    ``bop`` (``ROOT/NAME``); ``split`` defaults to the one the file name states and must agree with it. Writes
    ``report.json`` and ``report.md`` into ``out`` (checked writable first) and returns the report."""
    if (data is None) == (bop is None):
        raise ConfigError("expected exactly one dataset: a tablesim dataset (data) or a BOP dataset (bop)")
    out = prepare_out(out)
    method, dataset, named_split = result_name(poses)
    split = split_folder(named_split) if split is None else split
    if split != split_folder(named_split):
        raise ConfigError(f"{poses}: the file name says split {named_split!r} ({split_folder(named_split)}/), but "
                          f"split {split!r} was asked for; rename the file or pass --split {split_folder(named_split)}")
    root = Path(bop) if bop is not None else check_data(data, check) / BOP_DIR
    reader = BopDatasetReader(root)
    estimates = read_results(poses)
    split_reader = reader.split(split)
    with tqdm(total=len(split_reader), unit="image", disable=not show_progress, dynamic_ncols=True) as bar:
        names = None if data is None else {c.category_id: c.name for c in eval_catalog(None, data)}
        scores = score_results(split_reader, estimates, with_vsd, progress=lambda: bar.update(1), names=names)
    report = json_ready({
        "config": {"poses": str(poses), "method": method, "dataset": dataset, "split": split,
                   "data": None if data is None else str(data), "bop": None if bop is None else str(bop),
                   "vsd": with_vsd},
        "bop_results": scores, "stack": stack()})
    write_json(out / "report.json", report, indent=2)
    atomic_write_bytes(out / "report.md", results_markdown(report).encode())
    return report


def _cell(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def results_markdown(report: dict) -> str:
    """``report.md`` of :func:`evaluate_poses`: AR per error function, overall and per object."""
    cfg, sc = report["config"], report["bop_results"]
    lines = [f"# BOP 19 scores of {cfg['method']} on {cfg['dataset']} ({cfg['split']})", "",
             f"Results: `{cfg['poses']}`; {sc['estimates']} estimates, {sc['estimates_scored']} scored "
             f"(the rest: beyond inst_count or not a target), {sc['images']} target images, average time per "
             f"image {sc['average_time_per_image']:.3f} s (-1: not given).", "",
             "| objects | targets | AR_VSD | AR_MSSD | AR_MSPD | AR |", "|---|---:|---:|---:|---:|---:|"]
    rows = [("all", sc), *sorted(sc["per_object"].items())]
    for name, r in rows:
        lines.append(f"| {name} | {r['targets']} | {_cell(r['ar_vsd'])} | {_cell(r['ar_mssd'])} | "
                     f"{_cell(r['ar_mspd'])} | {_cell(r['ar'])} |")
    if sc["rotation_ignored"]:
        lines += ["", f"{sc['rotation_ignored']} estimates of fully symmetric objects (a sphere) have a rotation "
                  "other than the identity: tablesim compares their centres only; the BOP toolkit would score "
                  "their rotation (write R = I for them)."]
    if cfg["vsd"] and sc["ar_vsd"] is None:
        lines += ["", "AR_VSD: not computed (a camera MuJoCo cannot render: pixels far from square); AR is the "
                  "mean of AR_MSSD and AR_MSPD."]
    return "\n".join(lines) + "\n"
