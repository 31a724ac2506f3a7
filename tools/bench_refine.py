"""Edge refinement (DoN + Euclidean clusters) before/after, with the GrabCut baseline, in the layout of the paper's
Tables 1 and 2.

    python tools/bench_refine.py [--clutter data/refine_clutter] [--thesis data/refine_thesis] [--tuned 30]
                                 [--limit N] [--no-write]

Generates the two datasets if they are missing (``tablesim generate --out data/refine_<preset> --preset <preset>
--num 60 --workers 2 --seed 21``). Scores the images not used for tuning the defaults (the first ``--tuned``
train images are skipped): per-class mask IoU (each visible ground-truth object against its one-to-one matched
detection, IoU >= 0.5, 0 when missed; the harness' rule) and COCO mask mAP (pycocotools) for the degraded
segmenter and the ground-truth segmenter, each before and after refinement (DoN refiner, and the GrabCut baseline
``GrabCutRefiner`` on the rgb); the DoN-only and Euclidean-only
baselines (unlabelled masks, matched to the ground truth one to one by IoU, Hungarian) for the IoU table;
time per image. Writes docs/benchmarks.md section "Edge refinement".
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402

from tablesim import metrics  # noqa: E402
from tablesim.codecs import encode_mask  # noqa: E402
from tablesim.dataset.reader import DatasetReader  # noqa: E402
from tablesim.perception.refine import (  # noqa: E402
    DonRefiner,
    GrabCutRefiner,
    RefineConfig,
    don_segmentation,
    euclidean_segmentation,
)
from tablesim.perception.segment import DegradedSegmenter, GroundTruthSegmenter  # noqa: E402
from tablesim.seeding import stream  # noqa: E402

from bench_render import command_line, machine, write_section  # noqa: E402

SECTION = "## Edge refinement"
ROOT = Path(__file__).resolve().parent.parent
ROWS = ["degraded", "degraded + refine", "degraded + grabcut", "gt", "gt + refine", "gt + grabcut", "DoN",
        "Euclidean Cluster Extraction"]
LABELLED = ROWS[:6]  # rows with classes and scores: COCO mAP


def ensure_dataset(path: Path, preset: str) -> str:
    cmd = [str(ROOT / ".venv" / "bin" / "tablesim"), "generate", "--out", str(path), "--preset", preset,
           "--num", "60", "--workers", "2", "--seed", "21", "--quiet"]
    if not (path / "dataset.json").is_file():
        subprocess.run(cmd, check=True)
    return " ".join(["tablesim", *cmd[1:-1]])


def samples(root: Path, tuned: int, limit: int | None):
    reader = DatasetReader(root)
    n = 0
    for split in reader.splits:
        sp = reader.split(split)
        for k in range(len(sp)):
            if split == "train" and k < tuned:
                continue
            if limit is not None and n >= limit:
                return
            n += 1
            yield sp[k]


def hungarian_ious(gt_masks: list[np.ndarray], masks: list[np.ndarray]) -> np.ndarray:
    """(G,) IoU of each ground-truth mask with its one-to-one matched unlabelled mask (max total IoU)."""
    out = np.zeros(len(gt_masks))
    if not masks or not gt_masks:
        return out
    M = np.array([[metrics.iou(m, g) for m in masks] for g in gt_masks])
    r, c = linear_sum_assignment(-M)
    out[r] = M[r, c]
    return out


def evaluate(root: Path, tuned: int, limit: int | None, cfg: RefineConfig) -> dict:
    refiner, grabcut = DonRefiner(cfg), GrabCutRefiner()
    segs = {"degraded": DegradedSegmenter(), "gt": GroundTruthSegmenter()}
    ious: dict[str, dict[str, list[float]]] = {r: defaultdict(list) for r in ROWS}
    results: dict[str, list] = {r: [] for r in LABELLED}
    times: dict[str, list[float]] = defaultdict(list)
    images, annotations, labels = [], [], {}
    shape = None
    for s in samples(root, tuned, limit):
        gts = [g for g in s.gts if g.mask_visib.any()]
        shape = s.depth.shape
        images.append({"id": s.image_id, "width": shape[1], "height": shape[0]})
        for g in gts:
            labels[g.category_id] = g.label
            annotations.append({"id": len(annotations) + 1, "image_id": s.image_id, "category_id": g.category_id,
                                "iscrowd": 0, "segmentation": encode_mask(g.mask_visib),
                                "area": int(g.mask_visib.sum()), "bbox": list(_bbox(g.mask_visib))})
        gm, gl = [g.mask_visib for g in gts], [g.label for g in gts]
        for name, seg in segs.items():
            rng = stream(0, s.image_id, purpose="evaluation")  # the harness' stream
            dets = seg(s.rgb, s.depth, s.camera, truth=gts, rng=rng)
            t0 = time.perf_counter()
            refined = refiner(dets, s.depth, s.camera)
            times[f"refine ({name} masks)"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            cut = grabcut(dets, s.depth, s.camera, rgb=s.rgb)
            times[f"grabcut ({name} masks)"].append(time.perf_counter() - t0)
            for row, ds in ((name, dets), (f"{name} + refine", refined), (f"{name} + grabcut", cut)):
                m = metrics.match_detections(gm, gl, [d.mask for d in ds], [d.label for d in ds],
                                             [d.score for d in ds])
                for g, v in zip(gts, m.gt_iou):
                    ious[row][g.label].append(float(v))
                results[row].extend(metrics.coco_results({s.image_id: ds}))
        for row, fn in (("DoN", don_segmentation), ("Euclidean Cluster Extraction", euclidean_segmentation)):
            t0 = time.perf_counter()
            masks = fn(s.depth, s.camera, cfg)
            times[row].append(time.perf_counter() - t0)
            for g, v in zip(gts, hungarian_ious(gm, masks)):
                ious[row][g.label].append(float(v))
    cats = [{"id": c, "name": n} for c, n in sorted(labels.items())]
    coco_gt = {"images": images, "annotations": annotations, "categories": cats}
    aps = {row: metrics.coco_ap(coco_gt, res) for row, res in results.items()}
    return {"ious": ious, "aps": aps, "times": times, "classes": [n for _, n in sorted(labels.items())],
            "n_images": len(images), "n_objects": len(annotations), "shape": shape}


def _bbox(mask):
    from tablesim.geometry import mask_bbox

    return mask_bbox(mask)


def table1(r: dict) -> str:
    cls = r["classes"]
    lines = ["| model | " + " | ".join(f"{c} IoU" for c in cls) + " | mean IoU (objects) |",
             "|---|" + "---:|" * (len(cls) + 1)]
    for row in ROWS:
        per = r["ious"][row]
        allv = [v for c in cls for v in per[c]]
        lines.append(f"| {row} | " + " | ".join(f"{np.mean(per[c]):.3f}" for c in cls)
                     + f" | {np.mean(allv):.3f} |")
    return "\n".join(lines)


def table2(r: dict) -> str:
    cls = r["classes"]
    lines = ["| model | mAP | " + " | ".join(f"mAP {c}" for c in cls) + " |", "|---|---:|" + "---:|" * len(cls)]
    for row, ap in r["aps"].items():
        lines.append(f"| {row} | {ap['mAP']:.3f} | " + " | ".join(f"{ap['per_class'].get(c, float('nan')):.3f}"
                                                               for c in cls) + " |")
    return "\n".join(lines)


def timing(r: dict) -> str:
    lines = ["| stage | mean ms | median ms | p95 ms | images |", "|---|---:|---:|---:|---:|"]
    for k, v in r["times"].items():
        ms = 1000 * np.asarray(v)
        lines.append(f"| {k} | {ms.mean():.1f} | {np.median(ms):.1f} | {np.percentile(ms, 95):.1f} | {len(v)} |")
    return "\n".join(lines)


def gain(r: dict, a: str, b: str) -> float:
    va = [v for c in r["classes"] for v in r["ious"][a][c]]
    vb = [v for c in r["classes"] for v in r["ious"][b][c]]
    return 100 * (np.mean(vb) - np.mean(va))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clutter", default="data/refine_clutter")
    ap.add_argument("--thesis", default="data/refine_thesis")
    ap.add_argument("--tuned", type=int, default=30, help="first train images used for tuning: skipped")
    ap.add_argument("--limit", type=int, default=None, help="at most this many images per dataset")
    ap.add_argument("--no-write", action="store_true", help="print only, do not update docs/benchmarks.md")
    args = ap.parse_args(argv)
    cfg = RefineConfig()
    parts, gens = [], []
    summary = {}
    for preset, path in (("clutter", Path(args.clutter)), ("thesis", Path(args.thesis))):
        gens.append(ensure_dataset(path, preset))
        t0 = time.perf_counter()
        r = evaluate(path, args.tuned, args.limit, cfg)
        summary[preset] = r
        H, W = r["shape"]
        parts.append(
            f"### {preset} ({'clutter: touching, occluding' if preset == 'clutter' else 'spread'}), "
            f"{r['n_images']} images {W}x{H}, {r['n_objects']} visible objects\n\n"
            f"Table 1 layout: per-class mask IoU\n\n{table1(r)}\n\n"
            f"Table 2 layout: COCO mask mAP@[.50:.95]\n\n{table2(r)}\n\n"
            f"IoU gain: degraded {gain(r, 'degraded', 'degraded + refine'):+.1f} points, "
            f"ground truth {gain(r, 'gt', 'gt + refine'):+.2f} points; GrabCut: degraded "
            f"{gain(r, 'degraded', 'degraded + grabcut'):+.1f} points, ground truth "
            f"{gain(r, 'gt', 'gt + grabcut'):+.2f} points.\n\n"
            f"Time per image (one process):\n\n{timing(r)}\n\n"
            f"(whole evaluation {time.perf_counter() - t0:.0f} s)\n")
        print(parts[-1], flush=True)
    cmd = command_line(__file__, argv)
    c, t = summary["clutter"], summary["thesis"]
    text = (
        f"{SECTION}\n\n"
        f"Command: `{cmd.strip()}` on {machine()}; other work shared the 2 cores during the run, so times are "
        f"upper bounds. Data: `{gens[0]}` and `{gens[1]}` (60 images each, 640x480, no depth noise); the first "
        f"{args.tuned} train images of each were used to tune the `RefineConfig` defaults and are not scored "
        f"here.\n\n"
        f"Segmenters: `degraded` = ground truth eroded by 3 px with a +-2 px wandering boundary (at 640 px, "
        f"`DegradedSegmenter()` seeded as the harness does); `gt` = exact visible masks. `+ refine` = the DoN "
        f"edge refinement (`--refine don`); `+ grabcut` = the paper's Fig. 3 colour baseline, `cv2.grabCut` from "
        f"each mask's bands (`--refine grabcut`, `GrabCutRefiner()` defaults). DoN and Euclidean rows are the "
        f"paper's Table 1 baselines (unlabelled, Hungarian-matched by IoU, so no mAP).\n\n"
        f"Targets: clutter IoU gain with degraded masks {gain(c, 'degraded', 'degraded + refine'):+.1f} points "
        f"(target >= +5); spread scenes: degraded {gain(t, 'degraded', 'degraded + refine'):+.1f}, ground truth "
        f"{gain(t, 'gt', 'gt + refine'):+.2f} (target: no loss); time per 640x480 image "
        f"{1000 * statistics.median(c['times']['refine (degraded masks)']):.0f} ms median on clutter "
        f"(target <= 100 ms; paper about 2 s).\n\n"
        + "\n".join(parts)
    )
    if not args.no_write:
        print(f"wrote {write_section(text, SECTION)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
