"""Tune the GrabCut baseline's band widths and rounds on the edge-refinement tuning images.

    python tools/tune_grabcut.py [--clutter data/refine_clutter] [--thesis data/refine_thesis] [--tuned 30]

The images are the first ``--tuned`` train images of each dataset of ``tools/bench_refine.py`` (the ones it does
not score), with the degraded segmenter seeded as the harness does. Prints, per ``GrabCutConfig`` tried, the mean
mask IoU over the visible objects (the harness' one-to-one matching, IoU >= 0.5, 0 when missed) and the mean
refinement time per image; the defaults (``tablesim.perception.refine.GRABCUT_*``) were chosen from this table
(docs/benchmarks.md, "Edge refinement").
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from tablesim import metrics  # noqa: E402
from tablesim.dataset.reader import DatasetReader  # noqa: E402
from tablesim.perception.refine import GrabCutConfig, GrabCutRefiner  # noqa: E402
from tablesim.perception.segment import DegradedSegmenter  # noqa: E402
from tablesim.seeding import stream  # noqa: E402

TRIED = [{}, {"outer_px": 6.0}, {"outer_px": 10.0}, {"outer_px": 24.0}, {"inner_px": 0.0}, {"inner_px": 4.0},
         {"iterations": 3}, {"iterations": 8}, {"keep_connected": False}]


def tuning_images(roots, tuned: int):
    """(rgb, depth, camera, visible truth, degraded detections) of the first ``tuned`` train images of each root."""
    out = []
    for root in roots:
        split = DatasetReader(root).split("train")
        for k in range(min(tuned, len(split))):
            s = split[k]
            gts = [g for g in s.gts if g.mask_visib.any()]
            rng = stream(0, s.image_id, purpose="evaluation")  # the harness' stream
            out.append((s.rgb, s.depth, s.camera, gts, DegradedSegmenter()(s.rgb, s.depth, s.camera, truth=gts,
                                                                             rng=rng)))
    return out


def mean_iou(images, refiner=None) -> tuple[float, float]:
    """(mean IoU over every visible object, mean seconds per image) of the detections, refined if given."""
    ious, seconds = [], 0.0
    for rgb, depth, camera, gts, dets in images:
        t0 = time.perf_counter()
        out = refiner(dets, depth, camera, rgb=rgb) if refiner is not None else dets
        seconds += time.perf_counter() - t0
        m = metrics.match_detections([g.mask_visib for g in gts], [g.label for g in gts], [d.mask for d in out],
                                     [d.label for d in out], [d.score for d in out])
        ious.extend(m.gt_iou)
    return float(np.mean(ious)), seconds / len(images)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clutter", default="data/refine_clutter")
    ap.add_argument("--thesis", default="data/refine_thesis")
    ap.add_argument("--tuned", type=int, default=30)
    args = ap.parse_args(argv)
    images = tuning_images([args.clutter, args.thesis], args.tuned)
    print(f"{len(images)} images; degraded masks: mean IoU {mean_iou(images)[0]:.4f}\n")
    print("| GrabCutConfig | mean IoU | ms / image |\n|---|---:|---:|")
    for kwargs in TRIED:
        iou, s = mean_iou(images, GrabCutRefiner(GrabCutConfig(**kwargs)))
        print(f"| {kwargs or 'defaults'} | {iou:.4f} | {1000 * s:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
