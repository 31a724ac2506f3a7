"""Evaluation reports: ``report.json``, ``report.md`` (tables laid out like the thesis' Tables 4.3/4.4 and the
paper's Tables 1/2), ``curves.png`` (accuracy against threshold, thesis Fig. 4.4), ``instances.csv`` (one row
per ground-truth object and stage; segmentation rows also give the object's visible fraction and the class its
matched detection ``predicted``) and ``METHOD_tablesim-SPLIT.csv`` per pose stage (BOP 19 results format:
scene_id, im_id, obj_id, score, R, t in mm, time; named as the BOP toolkit's ``parse_result_filename`` reads it,
see :func:`results_filename`).

BOP results rows: one per estimate that has a pose (a failed estimate, status "too_few_points", is left out, as
BOP results list only estimates made); ``time`` is the whole image's time as BOP defines it (seconds from the
image to all its estimates of that stage: segmentation, refinement and the pose stage; for a tracker, the frame's
pipeline time), the same on every row of the image; the rotation of a fully symmetric object (the sphere) is the
identity, as in the dataset's ``scene_gt.json`` (``tablesim.dataset.bop.canonical_obj_ids``).

Per-class scores are over the detected instances of the class; a stage's "mean" is the mean of its per-class
values (the thesis' "mean" row); "all" pools every instance. Percentages are 0..100; a score over no instance
is null. Position-only stages (the mask pose) have t scores only, and their "< 2 cm" is on position-only ADD-S.

Full-pose stages also get the BOP 19 scores (``tablesim.bop_metrics``): ``ar_vsd``, ``ar_mssd``, ``ar_mspd``,
``ar`` (their mean) and ``ar_mssd_mspd`` per class, mean and all, 0..1 (see :func:`_bop_ar` for the targets and
the matching), from the rows' ``vsd``, ``mssd_m`` and ``mspd_px``.

Stage names: a pose stage (``mesh_pose``) has one name in ``pose``, ``timing``, ``instances.csv`` and its
``meshpose_tablesim-val.csv``. A tracker (``particle``) is one run scored at several times: ``timing.particle`` (mean
pipeline seconds per frame) and ``tracking.particle`` (scores over time) name the tracker; ``pose["particle@1s"]``,
the ``particle@1s`` rows of ``instances.csv`` and ``particle@1s_tablesim-val.csv`` (one row per estimate of the frame at
1 s) name the tracker scored at 1 s. ``stack`` holds the versions that decide the numbers
(:func:`tablesim.versions.stack`).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from tablesim.bop_metrics import (
    MSPD_THRESHOLDS,
    MSSD_THRESHOLDS,
    VSD_TAUS,
    VSD_THRESHOLDS,
    average_recall,
    bop19_average_recall,
    normalize_mspd,
    normalize_mssd,
)
from tablesim.dataset.bop import canonical_rotation
from tablesim.dataset.bop_input import eval_catalog
from tablesim.dataset.coco import coco_categories
from tablesim.errors import ConfigError
from tablesim.io import json_ready, write_json
from tablesim.metrics import accuracy_curve, adds_auc, coco_ap, fraction_below
from tablesim.versions import stack


def _scores(rows: list[dict]) -> dict:
    det = [r for r in rows if r["detected"] and "adds_t_m" in r]
    out = {"n": len(det), "t_auc": adds_auc([r["adds_t_m"] for r in det]) if det else math.nan}
    if det and "adds_m" in det[0]:
        out.update(adds_auc=adds_auc([r["adds_m"] for r in det]), lt_2cm=fraction_below([r["adds_m"] for r in det]),
                   r_auc=adds_auc([r["adds_r_m"] for r in det]))
    else:
        out.update(adds_auc=math.nan, r_auc=math.nan,
                   lt_2cm=fraction_below([r["adds_t_m"] for r in det]) if det else math.nan)
    return out


#: BOP 19 scores of a pose stage: AR of each error function (0..1), BOP 19's AR (``ar``, the mean of the three)
#: and the MSSD/MSPD mean (``ar_mssd_mspd``) for runs without VSD.
AR_KEYS = ("ar_vsd", "ar_mssd", "ar_mspd", "ar", "ar_mssd_mspd")
#: BOP 19 targets: ground-truth instances visible at least this much (``test_targets_bop19.json``).
BOP_VISIB_MIN = 0.1


def _bop_ar(rows: list[dict], bop: dict, scored: bool, with_vsd: bool) -> dict:
    """BOP 19 AR_VSD, AR_MSSD and AR_MSPD (0..1) of a stage's rows, BOP 19's AR ``ar`` (their mean) and
    ``ar_mssd_mspd`` (the mean without VSD; ``ar_vsd`` and ``ar`` are null when VSD was not computed).
    Targets: every ground-truth row visible at least BOP_VISIB_MIN (undetected ones count as misses, unlike
    the ADD-S scores). Matching: the segmentation's one-to-one mask matching decides which estimate a target
    gets, one estimate at most; the BOP toolkit instead matches by pose error among the top-scored estimates of
    the image and class, which agrees where an image holds one instance of a class. Errors are normalized by
    the class diameter (MSSD) and by 640 / image width (MSPD) as the toolkit does. Null for stages without
    MSSD/MSPD (``scored`` False: position-only and tracker stages); in a scored stage, a target whose detection
    got no pose (too few points, say) is a miss. ``with_vsd``: the stage's rows carry VSD (one error per tau
    of ``bop_metrics.VSD_TAUS``)."""
    out = dict.fromkeys(AR_KEYS, math.nan)
    rows = [r for r in rows if bop["visib"].get((r["image_id"], r["instance_id"]), 1.0) >= BOP_VISIB_MIN]
    if not rows or not scored:  # no targets, or a stage without full poses
        return out
    mssd, mspd = [], []
    for r in rows:
        has = "mssd_m" in r
        mssd.append(([1.0], [[normalize_mssd(r["mssd_m"], bop["diameter"][r["label"]])]]) if has else
                    ([], np.zeros((0, 1))))
        mspd.append(([1.0], [[normalize_mspd(r["mspd_px"], bop["width"][r["image_id"]])]]) if has else
                    ([], np.zeros((0, 1))))
    out["ar_mssd"], out["ar_mspd"] = average_recall(mssd, MSSD_THRESHOLDS), average_recall(mspd, MSPD_THRESHOLDS)
    out["ar_mssd_mspd"] = (out["ar_mssd"] + out["ar_mspd"]) / 2.0
    if with_vsd:
        vsd = [([1.0], [[r["vsd"]]]) if "vsd" in r else ([], np.zeros((0, 1, len(VSD_TAUS)))) for r in rows]
        out["ar_vsd"] = average_recall(vsd, VSD_THRESHOLDS)
        out["ar"] = bop19_average_recall(out["ar_vsd"], out["ar_mssd"], out["ar_mspd"])
    return out


def _pose_section(rows: list[dict], classes: list[str], bop: dict | None = None) -> dict:
    scored, with_vsd = any("mssd_m" in r for r in rows), any("vsd" in r for r in rows)

    def scores(subset):
        return {**_scores(subset), **(_bop_ar(subset, bop, scored, with_vsd) if bop is not None else {})}

    per_class = {c: scores([r for r in rows if r["label"] == c]) for c in classes}
    keys = ("adds_auc", "lt_2cm", "t_auc", "r_auc") + (AR_KEYS if bop else ())
    mean = {k: _nanmean([per_class[c][k] for c in classes]) for k in keys}
    return {"mean": mean, "all": scores(rows), "per_class": per_class}


def _nanmean(values) -> float:
    v = [x for x in values if not math.isnan(x)]
    return float(np.mean(v)) if v else math.nan


def build_report(cfg, results, seconds: float) -> dict:
    catalog = eval_catalog(getattr(cfg, "bop", None), getattr(cfg, "data", None))
    rows = [r for res in results for r in res.rows]
    seg_rows = [r for r in rows if r["stage"] == "segmentation"]
    classes = [c.name for c in catalog if any(r["label"] == c.name for r in seg_rows)]
    n_gt, n_matched = sum(r.n_gt for r in results), sum(r.n_matched for r in results)
    n_wrong = sum(r.n_wrong for r in results)
    gt = {"images": [r.image for r in results], "categories": coco_categories(catalog),
          "annotations": [{**a, "id": k} for k, a in enumerate((a for r in results for a in r.gt_annotations), 1)]}
    ap = coco_ap(gt, [x for r in results for x in r.results], "segm")
    iou_per_class = {c: _nanmean([r["iou"] for r in seg_rows if r["label"] == c and r["detected"]]) for c in classes}
    segmentation = {
        "detection_rate": 100.0 * n_matched / n_gt if n_gt else math.nan,
        "error_rate": 100.0 * n_wrong / n_matched if n_matched else math.nan,
        "n_gt": n_gt, "n_detected": n_matched, "n_wrong_class": n_wrong,
        "n_detections": sum(r.n_detections for r in results),
        "mask_ap": {"mAP": ap["mAP"], "AP50": ap["AP50"], "AP75": ap["AP75"],
                    "per_class": {c: ap["per_class"].get(c, math.nan) for c in classes}},
        "iou": {"mean": _nanmean(list(iou_per_class.values())), "per_class": iou_per_class},
    }
    stages = [s for s, *_ in cfg.stages()] + cfg.track_stages()
    bop = {"visib": {(r["image_id"], r["instance_id"]): r["visib_fract"] for r in seg_rows},
           "width": {r.image["id"]: r.image["width"] for r in results},
           "diameter": {c.name: c.diameter for c in catalog}}
    pose = {stage: _pose_section([r for r in rows if r["stage"] == stage], classes, bop) for stage in stages}
    timing = {}
    for stage in ["segment", "refine", *(s for s, *_ in cfg.stages()), *cfg.trackers]:
        secs = [r.seconds[stage] for r in results if stage in r.seconds]
        if not secs:
            continue
        n_obj = sum(r.n_detections for r in results)
        timing[stage] = {"mean_s": float(np.mean(secs)) if secs else math.nan,
                         "per_object_s": float(np.sum(secs)) / n_obj if n_obj else math.nan}
    config = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()
              if not _unset_option(cfg, k, v)}
    report = {"config": config, "images": len(results), "seconds": seconds, "classes": classes,
              "segmentation": segmentation, "pose": pose, "timing": timing, "stack": report_stack(cfg)}
    if cfg.trackers:
        report["tracking"] = tracking_section(cfg, results)
    return json_ready(report)


def _unset_option(cfg, key: str, value) -> bool:
    """A config entry reports leave out while unused, so tablesim reports stay as they were: ``bop`` (only for a
    BOP dataset), ``results`` and ``score_threshold`` (only with a results segmenter's file)."""
    if key == "bop":
        return value is None
    return key in ("results", "score_threshold") and getattr(cfg, "results", None) is None


def report_stack(cfg) -> dict:
    """:func:`tablesim.versions.stack`, plus ``torch``: the version of the torch that ran a learned stage (None
    when no learned stage ran)."""
    out = stack()
    torch = sys.modules.get("torch") if getattr(cfg, "segmenter", None) == "learned" else None
    out["torch"] = getattr(torch, "__version__", None)
    return out


def tracking_section(cfg, results) -> dict:
    """Per tracker: over the frames, ADD-S AUC and < 2 cm of the tracked objects (objects no track covers
    excluded), the share of visible objects whose track is lost or missing, and re-initialisations."""
    out = {}
    for name in cfg.trackers:
        entries = [c for r in results for c in r.curve if c["tracker"] == name]
        times = sorted({c["t"] for c in entries})
        auc, lt2, lost = [], [], []
        for t in times:
            at = [c for c in entries if c["t"] == t]
            errs = [e for c in at for e in c["adds_m"] if not math.isnan(e)]
            flags = [f for c in at for f in c["lost"]]
            auc.append(adds_auc(errs) if errs else math.nan)
            lt2.append(fraction_below(errs) if errs else math.nan)
            lost.append(100.0 * float(np.mean(flags)) if flags else math.nan)
        out[name] = {"t": times, "adds_auc": auc, "lt_2cm": lt2, "lost_rate": lost,
                     "reinitializations": int(sum(c["reinitialized"] for c in entries)),
                     "motion": cfg.motion, "reinit": cfg.reinit}
    return out


def _fmt(x, digits: int = 1) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def markdown(report: dict, cfg) -> str:
    seg, classes = report["segmentation"], report["classes"]
    lines = [
        f"# Evaluation: `{cfg.data or cfg.bop}`{' (BOP)' if cfg.data is None else ''} split `{cfg.split}`",
        "",
        f"{report['images']} images; segmenter `{cfg.segmenter}`"
        f"{f' (checkpoint `{cfg.checkpoint}`)' if cfg.checkpoint else ''}, refine `{cfg.refine}`, "
        f"depth noise `{cfg.noise}`, "
        f"augmentation `{cfg.augment}`, seed {cfg.seed}; {report['seconds']:.1f} s.",
        "",
        "## Segmentation (paper Tables 1 and 2; thesis detection and error rate)",
        "",
        f"detection rate {_fmt(seg['detection_rate'], 2)} %, error rate {_fmt(seg['error_rate'], 2)} % "
        f"({seg['n_detected']} of {seg['n_gt']} visible objects detected, {seg['n_wrong_class']} with a wrong "
        f"class; {seg['n_detections']} detections). Mask AP: mAP {_fmt(seg['mask_ap']['mAP'], 3)}, "
        f"AP50 {_fmt(seg['mask_ap']['AP50'], 3)}, AP75 {_fmt(seg['mask_ap']['AP75'], 3)}.",
        "",
        "| class | IoU | mask AP |",
        "|---|---:|---:|",
    ]
    for c in classes:
        lines.append(f"| {c} | {_fmt(seg['iou']['per_class'][c], 3)} | {_fmt(seg['mask_ap']['per_class'][c], 3)} |")
    lines.append(f"| mean | {_fmt(seg['iou']['mean'], 3)} | {_fmt(seg['mask_ap']['mAP'], 3)} |")
    if report["pose"]:
        stages = list(report["pose"])
        lines += ["", "## Pose: position (t) and orientation (R) AUC of ADD-S, % (thesis Table 4.3, upper)", ""]
        head, rule = ["class"], ["---"]
        for s in stages:
            has_r = report["pose"][s]["all"]["r_auc"] is not None
            head += [f"{s} t"] + ([f"{s} R"] if has_r else [])
            rule += ["---:"] * (2 if has_r else 1)
        lines += ["| " + " | ".join(head) + " |", "|" + "|".join(rule) + "|"]
        for c in [*classes, "mean"]:
            cells = [c]
            for s in stages:
                sc = report["pose"][s]["mean"] if c == "mean" else report["pose"][s]["per_class"][c]
                cells.append(_fmt(sc["t_auc"]))
                if report["pose"][s]["all"]["r_auc"] is not None:
                    cells.append(_fmt(sc["r_auc"]))
            lines.append("| " + " | ".join(cells) + " |")
        full = [s for s in stages if report["pose"][s]["all"]["adds_auc"] is not None]
        if full:
            lines += ["", "## Pose: ADD-S AUC and < 2 cm, % (thesis Table 4.3, lower)", "",
                      "| class | " + " | ".join(f"{s} AUC | {s} <2cm" for s in full) + " |",
                      "|---|" + "---:|" * (2 * len(full))]
            for c in [*classes, "mean"]:
                cells = [c]
                for s in full:
                    sc = report["pose"][s]["mean"] if c == "mean" else report["pose"][s]["per_class"][c]
                    cells += [_fmt(sc["adds_auc"]), _fmt(sc["lt_2cm"])]
                lines.append("| " + " | ".join(cells) + " |")
        bop = [s for s in stages if report["pose"][s]["all"].get("ar_mssd") is not None]
        if bop:
            cols = [k for k in ("ar_vsd", "ar_mssd", "ar_mspd", "ar")
                    if any(report["pose"][s]["all"][k] is not None for s in bop)]
            names = {"ar_vsd": "AR_VSD", "ar_mssd": "AR_MSSD", "ar_mspd": "AR_MSPD", "ar": "AR"}
            lines += ["", "## Pose: BOP 19 average recall (VSD, MSSD, MSPD; AR their mean), %", "",
                      "| class | " + " | ".join(f"{s} {names[k]}" for s in bop for k in cols) + " |",
                      "|---|" + "---:|" * (len(cols) * len(bop))]
            for c in [*classes, "mean", "all"]:
                cells = [c]
                for s in bop:
                    sc = report["pose"][s][c] if c in ("mean", "all") else report["pose"][s]["per_class"][c]
                    cells += [_fmt(None if sc[k] is None else 100 * sc[k]) for k in cols]
                lines.append("| " + " | ".join(cells) + " |")
            lines += ["", "Targets: ground-truth objects at least 10 % visible, undetected ones as misses; "
                      "the estimate of a target is its mask-matched detection's (report.json `ar_*`, 0..1)."]
        if len(full) < len(stages):
            lines += ["", "Position-only stages (" + ", ".join(s for s in stages if s not in full) + ") have t "
                      "scores only; their < 2 cm on position-only ADD-S is in report.json."]
        if len(cfg.offsets) > 1:
            kinds = list(dict.fromkeys(k for _, k, _ in cfg.stages()))
            cols = [(k, "t") for k in kinds] + [(k, "R") for k in kinds if k == "mesh"]
            lines += ["", "## Bias offset sweep: mean t (and R) score, % (thesis Table 4.4)", "",
                      "| offset | " + " | ".join(f"{k} {m}" for k, m in cols) + " |", "|---:|" + "---:|" * len(cols)]
            by = {(k, o): name for name, k, o in cfg.stages()}
            for off in cfg.offsets:
                cells = [_fmt(report["pose"][by[k, off]]["mean"]["t_auc" if m == "t" else "r_auc"]) for k, m in cols]
                lines.append(f"| {off:+.3f} m | " + " | ".join(cells) + " |")
    if report.get("tracking"):
        lines += _tracking_lines(report["tracking"], cfg)
    lines += ["", "## Timing", "", "| stage | mean s / image | s / object |", "|---|---:|---:|"]
    for s, t in report["timing"].items():
        lines.append(f"| {s} | {_fmt(t['mean_s'], 4)} | {_fmt(t['per_object_s'], 5)} |")
    return "\n".join(lines) + "\n"


def _tracking_lines(tracking: dict, cfg) -> list[str]:
    names = list(tracking)
    lines = ["", f"## Tracking over time ({cfg.motion} protocol, {cfg.hz:g} Hz, re-initialisation "
             f"{'on' if cfg.reinit else 'off'})", "",
             "| t (s) | " + " | ".join(f"{n} AUC | {n} <2cm | {n} lost %" for n in names) + " |",
             "|---:|" + "---:|" * (3 * len(names))]
    times = tracking[names[0]]["t"]
    step = max(1, len(times) // 10)
    for i in sorted(set(range(0, len(times), step)) | {len(times) - 1}):
        cells = [f"{times[i]:.1f}"]
        for n in names:
            tr = tracking[n]
            cells += [_fmt(tr["adds_auc"][i]), _fmt(tr["lt_2cm"][i]), _fmt(tr["lost_rate"][i])]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Re-initialisations: " + ", ".join(f"{n} {tracking[n]['reinitializations']}" for n in names) + "."]
    return lines


def plot_tracking(path: Path, tracking: dict) -> Path:
    """ADD-S AUC and lost-track rate against time, per tracker."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110)
    for name, tr in tracking.items():
        a.plot(tr["t"], tr["adds_auc"], "o-", ms=3, label=name)
        b.plot(tr["t"], tr["lost_rate"], "o-", ms=3, label=name)
    a.set(xlabel="time (s)", ylabel="ADD-S AUC (%)", title="accuracy of the tracked objects")
    b.set(xlabel="time (s)", ylabel="lost or missing (%)", title="lost-track rate", ylim=(-2, 102))
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_curves(path: Path, report: dict, results) -> Path | None:
    """Accuracy (% of detected instances) against the ADD-S threshold (m) per stage (thesis Fig. 4.4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2), dpi=120)
    for stage, sc in report["pose"].items():
        key = "adds_m" if sc["all"]["adds_auc"] is not None else "adds_t_m"
        errs = [r[key] for res in results for r in res.rows if r["stage"] == stage and key in r]
        if not errs:
            continue
        th, acc = accuracy_curve(errs, 0.1)
        auc = sc["all"]["adds_auc"] if key == "adds_m" else sc["all"]["t_auc"]
        kind = "ADD-S" if key == "adds_m" else "position-only ADD-S"
        ax.plot(th * 100, acc, label=f"{stage} ({kind}, AUC {auc:.1f})")
    ax.set(xlabel="threshold (cm)", ylabel="accuracy (%)", xlim=(0, 10), ylim=(0, 100.5),
           title="accuracy-threshold curve (all classes)")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


POSE_FIELDS = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")
#: the DATASET part of results file names: the toolkit user's dataset folder (and dataset_params name) "tablesim"
BOP_DATASET = "tablesim"


def bop_method(stage: str) -> str:
    """A stage name as BOP's METHOD (no ``_``, which separates METHOD from DATASET, and no ``.``, which starts the
    extension): ``mesh_pose`` -> ``meshpose``, ``mesh_pose+0.020`` -> ``meshpose+0p020``, ``particle@0.3s`` ->
    ``particle@0p3s``."""
    return re.sub(r"[^A-Za-z0-9@+-]", "", stage.replace(".", "p"))


def results_filename(stage: str, split: str, dataset: str = BOP_DATASET) -> str:
    """``METHOD_DATASET-SPLIT.csv`` of a pose stage, e.g. ``meshpose_tablesim-test.csv`` (BOP's result name);
    ``dataset`` the BOP dataset's name (``tablesim`` for ours)."""
    return f"{bop_method(stage)}_{dataset}-{split}.csv"


def bop_pose(sample, est, seconds: float, canonical: frozenset[int] = frozenset(), catalog=None) -> dict:
    """One BOP 19 results row (``POSE_FIELDS``) of estimate ``est`` (``T_cam_obj`` in m, ``category_id``,
    ``score``) on ``sample``'s image: R row-major (the identity for an obj_id in ``canonical``), t in mm,
    ``seconds`` the image's time. With ``catalog``, the pose of the class's model file as given, as the
    dataset's BOP files hold it (``ObjectClass.to_file_frame``; the same pose for the built-in classes)."""
    T = est.T_cam_obj if catalog is None else catalog.by_id(est.category_id).to_file_frame(est.T_cam_obj)
    R = canonical_rotation(T[:3, :3], est.category_id, canonical)
    t = T[:3, 3] * 1000.0
    return {"scene_id": sample.scene_id, "im_id": sample.im_id, "obj_id": est.category_id, "score": est.score,
            "R": " ".join(f"{x:.9g}" for x in R.ravel()), "t": " ".join(f"{x:.6f}" for x in t), "time": seconds}


INSTANCE_FIELDS = ("image_id", "scene_id", "im_id", "instance_id", "label", "stage", "detected", "adds_m", "add_m",
                   "adds_t_m", "adds_r_m", "t_err_m", "r_err_deg", "mssd_m", "mspd_px", "iou", "visib_fract",
                   "predicted")


def prepare_out(out: str | Path) -> Path:
    """The report folder ``out``, created (with its parents) and checked writable before any work; a
    ConfigError saying why not (a file in the way, a read-only place, a full disk)."""
    out = Path(out)
    existing = next(p for p in (out, *out.parents) if p.exists() or p == Path(p.anchor or "."))
    if existing.exists() and not existing.is_dir():
        where = "" if existing == out else " in its path"
        raise ConfigError(f"expected --out {out} to be a folder for the report, found a file at {existing}{where}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out, prefix=".tablesim-write-test-"):
            pass
    except OSError as exc:
        raise ConfigError(f"expected --out {out} to be a folder tablesim can create and write the report into, "
                          f"found {exc.strerror or type(exc).__name__}"
                          f"{f' ({exc.filename})' if exc.filename else ''}") from exc
    return out


def bop_dataset_name(cfg) -> str:
    bop = getattr(cfg, "bop", None)
    return BOP_DATASET if bop is None else Path(bop).resolve().name.replace("_", "-")


def write_report(out: Path, cfg, report: dict, results) -> None:
    out = prepare_out(out)
    write_json(out / "report.json", report, indent=2)
    (out / "report.md").write_text(markdown(report, cfg))
    plot_curves(out / "curves.png", report, results)
    if report.get("tracking"):
        plot_tracking(out / "tracking.png", report["tracking"])
    with open(out / "instances.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=INSTANCE_FIELDS, extrasaction="ignore")
        w.writeheader()
        for res in results:
            w.writerows(res.rows)
    for stage in report["pose"]:
        with open(out / results_filename(stage, cfg.split, bop_dataset_name(cfg)), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=POSE_FIELDS)
            w.writeheader()
            for res in results:
                w.writerows(res.poses.get(stage, []))
