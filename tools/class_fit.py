"""Does the mesh fit tell the classifier's top two classes apart? (A class check by fitting; measured, not built
into the segmenter: docs/benchmarks.md "A mesh-fit check of the classifier's top two classes".)

    python tools/class_fit.py --checkpoint assets/models/segmenter.pt --data data/segA --split val

For every detection of the learned segmenter that matches a ground-truth object (IoU >= 0.5, class-agnostic, as
``tablesim evaluate``) and whose classifier gives its second class at least ``--floor`` probability, the mesh pose
(:class:`tablesim.perception.pose.MeshPose`) is fitted with each of the two classes' models to the detection's
mask and depth, and its fit score (inliers - free-space violations, in [0, 1]) recorded. Writes one CSV row per
such detection (``--out``) and prints, for two grids of decision rules, how many wrong classes each mends and
makes: (a) check only when ``p2 >= ratio x p1`` and take the second class when its fit is better by ``delta``;
(b) take the class of larger ``log p + lam x fit`` (optionally only where both fits converged); and the fitting
time per checked detection (both classes).

``--truth`` asks the question on clean masks instead: each object of a class the classifier confuses (``PARTNER``)
at least 80 % visible is fitted on its ground-truth visible mask with its own class and its partner's, and the
tool prints how often its own model fits better.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from tablesim import metrics  # noqa: E402
from tablesim.dataset.reader import DatasetReader  # noqa: E402
from tablesim.perception.learned import LearnedSegmenter  # noqa: E402
from tablesim.perception.pose import MeshPose  # noqa: E402
from tablesim.perception.types import Detection  # noqa: E402

FIELDS = ("image", "truth", "first", "second", "p1", "p2", "fit1", "fit2", "status1", "status2", "iou")
PARTNER = {"cube": "box_small", "box_small": "cube", "cylinder": "cup", "cup": "cylinder", "lego_toy": "box_small"}


def rows_of(seg: LearnedSegmenter, pose: MeshPose, data: str, split: str, floor: float, limit: int | None,
            erode: int = 0):
    """(rows, wrong classes among all matched detections, matched detections, fit seconds, fitted detections,
    mask IoU of each matched detection with its object and whether its class is right)."""
    rows, wrong, matched, seconds, fitted, ious = [], 0, 0, 0.0, 0, []
    for n, s in enumerate(DatasetReader(data).split(split)):
        if limit is not None and n >= limit:
            break
        visible = [g for g in s.gts if (g.mask_visib > 0).any()]
        found = seg(s.rgb, s.depth, s.camera)
        probs = seg.last_probs
        m = metrics.match_detections([g.mask_visib > 0 for g in visible], [g.label for g in visible],
                                     [d.mask for d in found], [d.label for d in found], [d.score for d in found])
        checks = []
        for d, g in enumerate(m.det_to_gt):
            if g < 0:
                continue
            matched += 1
            wrong += found[d].label != visible[g].label
            ious.append((float(m.ious[d, g]), found[d].label == visible[g].label))
            first, second = np.argsort(-probs[d])[:2]
            if probs[d][second] >= floor:
                checks.append((d, g, first, second))
        if not checks:
            continue
        alts = []
        for d, _, first, second in checks:
            mask = found[d].mask
            if erode:
                kernel = np.ones((2 * erode + 1,) * 2, np.uint8)
                core = cv2.erode(mask.astype(np.uint8), kernel) > 0
                mask = core if core.sum() >= 50 else mask
            for k in (first, second):
                alts.append(replace(found[d], label=seg.class_names[k], category_id=seg.category_ids[k], mask=mask))
        t0 = time.perf_counter()
        est = pose(alts, s.depth, s.camera)
        seconds += time.perf_counter() - t0
        fitted += len(checks)
        for j, (d, g, first, second) in enumerate(checks):
            e1, e2 = est[2 * j], est[2 * j + 1]
            rows.append({"image": s.image_id, "truth": visible[g].label, "first": seg.class_names[first],
                         "second": seg.class_names[second], "p1": float(probs[d][first]),
                         "p2": float(probs[d][second]), "fit1": e1.score, "fit2": e2.score,
                         "status1": e1.status, "status2": e2.status, "iou": float(m.ious[d, g])})
    return rows, wrong, matched, seconds, fitted, ious


def truth_fits(pose: MeshPose, data: str, split: str, limit: int | None) -> list[tuple[str, float, float]]:
    """(class, own model's fit, partner's fit) of every object of a ``PARTNER`` class >= 80 % visible, on its
    ground-truth visible mask."""
    out = []
    for n, s in enumerate(DatasetReader(data).split(split)):
        if limit is not None and n >= limit:
            break
        dets = []
        for g in s.gts:
            if g.label in PARTNER and g.visib_fract >= 0.8 and (g.mask_visib > 0).any():
                for label in (g.label, PARTNER[g.label]):
                    cls = pose.catalog.get(label)
                    dets.append(Detection(label, cls.category_id, 1.0, g.mask_visib > 0))
        if dets:
            est = pose(dets, s.depth, s.camera)
            out += [(dets[j].label, est[j].score, est[j + 1].score) for j in range(0, len(dets), 2)]
    return out


def combined_outcome(rows, lam: float, converged_only: bool) -> tuple[int, int]:
    """(mended, broken) by the rule: take the class of larger ``log p + lam x fit`` (with ``converged_only``,
    only where both fits have status "ok")."""
    mended = broken = 0
    for r in rows:
        if converged_only and (r["status1"] != "ok" or r["status2"] != "ok"):
            continue
        if math.log(r["p2"]) + lam * r["fit2"] > math.log(r["p1"]) + lam * r["fit1"]:
            mended += r["truth"] == r["second"]
            broken += r["truth"] == r["first"]
    return mended, broken


def rule_outcome(rows, ratio: float, delta: float) -> tuple[int, int, int]:
    """(checked, wrong classes mended, right classes broken) by the rule: check when ``p2 >= ratio * p1``,
    take the second class when ``fit2 > fit1 + delta``."""
    checked = mended = broken = 0
    for r in rows:
        if r["p2"] < ratio * r["p1"]:
            continue
        checked += 1
        if r["fit2"] > r["fit1"] + delta:
            mended += r["truth"] == r["second"]
            broken += r["truth"] == r["first"]
    return checked, mended, broken


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--floor", type=float, default=0.01, help="record detections whose second class has this p")
    ap.add_argument("--limit", type=int, default=None, help="only the first N images")
    ap.add_argument("--out", type=Path, default=Path("data/class_fit.csv"))
    ap.add_argument("--erode", type=int, default=0, help="fit to the mask eroded by this many px (its core)")
    ap.add_argument("--truth", action="store_true", help="fit on ground-truth masks (no segmenter)")
    args = ap.parse_args(argv)
    pose = MeshPose()
    pose.warmup()
    if args.truth:
        fits = truth_fits(pose, args.data, args.split, args.limit)
        for label in sorted({f[0] for f in fits}):
            own = [(a, b) for c, a, b in fits if c == label]
            better = sum(a > b for a, b in own)
            print(f"{label:10s} vs {PARTNER[label]:10s}: own model fits better {better} / {len(own)}, median fit "
                  f"{np.median([a for a, _ in own]):.3f} vs {np.median([b for _, b in own]):.3f}")
        print(f"all: own model better for {sum(a > b for _, a, b in fits)} / {len(fits)}")
        return 0
    seg = LearnedSegmenter(args.checkpoint)
    if seg.classifier is None:
        raise SystemExit(f"expected a checkpoint with an instance classifier (its class probabilities are checked), "
                         f"found none in {seg.path}")
    rows, wrong, matched, seconds, fitted, ious = rows_of(seg, pose, args.data, args.split, args.floor, args.limit,
                                                          args.erode)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        w.writerows(rows)
    print(f"{args.checkpoint or 'shipped'} on {args.data} {args.split}: {matched} matched detections, {wrong} of "
          f"the wrong class ({100 * wrong / max(1, matched):.2f} %); {len(rows)} with p2 >= {args.floor:g}, of "
          f"which the second class is the true one for {sum(r['truth'] == r['second'] for r in rows)}; "
          f"fits {1000 * seconds / max(1, fitted):.1f} ms per checked detection (two classes); rows in {args.out}")
    for right, what in ((True, "right"), (False, "wrong")):
        iou = [x for x, ok in ious if ok == right]
        if iou:
            print(f"mask IoU of the {what}-class detections: median {np.median(iou):.3f}, under 0.8 for "
                  f"{100 * np.mean(np.array(iou) < 0.8):.0f} %")
    print("ratio  delta  checked  mended  broken  wrong after (%)")
    for ratio in (0.02, 0.05, 0.1, 0.2, 0.3, 0.5):
        for delta in (0.0, 0.05, 0.1, 0.2):
            checked, mended, broken = rule_outcome(rows, ratio, delta)
            after = wrong - mended + broken
            print(f"{ratio:5.2f}  {delta:5.2f}  {checked:7d}  {mended:6d}  {broken:6d}  {after:5d} "
                  f"({100 * after / max(1, matched):.2f})")
    print("lam  converged only  mended  broken  wrong after (%)")
    for lam in (1, 2, 4, 8, 16):
        for converged_only in (False, True):
            mended, broken = combined_outcome(rows, lam, converged_only)
            after = wrong - mended + broken
            print(f"{lam:3d}  {str(converged_only):14s}  {mended:6d}  {broken:6d}  {after:5d} "
                  f"({100 * after / max(1, matched):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
