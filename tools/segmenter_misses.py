"""Why the learned segmenter missed objects: each missed visible object sorted by its best-overlapping prediction.

    python tools/segmenter_misses.py --checkpoint data/seg_zoom.pt --data data/segA --split val
    python tools/segmenter_misses.py --checkpoint data/seg_zoom.pt --data data/segA --split val \\
        --set nms_kernel=9 --set centre_threshold=0.1

Kinds: ``merged`` (that prediction also covers over 30 % of another object: two objects grown into one),
``split`` (it covers under half of the object), ``poor`` (it covers more, but the IoU stays under 0.5),
``absent`` (no prediction covers 5 % of it). ``--set`` overrides a grouping field of the checkpoint's config.
Prints the counts and the detection rate (IoU >= 0.5, as ``tablesim evaluate``).
"""

from __future__ import annotations

import argparse
import collections
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from tablesim import metrics  # noqa: E402
from tablesim.dataset.reader import DatasetReader  # noqa: E402
from tablesim.perception.learned import LearnedSegmenter  # noqa: E402


def miss_kind(gt: np.ndarray, others: list[np.ndarray], predictions: list[np.ndarray]) -> str:
    """The kind of miss of a missed object's visible mask ``gt`` among the image's ``predictions``."""
    area = max(1, int(gt.sum()))
    cover = [int((p & gt).sum()) / area for p in predictions]
    if not cover or max(cover) < 0.05:
        return "absent"
    best = predictions[int(np.argmax(cover))]
    if any((best & o).sum() > 0.3 * max(1, o.sum()) for o in others):
        return "merged"
    return "split" if max(cover) < 0.5 else "poor"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args(argv)
    seg = LearnedSegmenter(args.checkpoint)
    for item in args.set:
        key, value = item.split("=", 1)
        setattr(seg.config, key, type(getattr(seg.config, key))(value))
    kinds, matchings = collections.Counter(), []
    for s in DatasetReader(args.data).split(args.split):
        gts = [g.mask_visib > 0 for g in s.gts if (g.mask_visib > 0).any()]
        labels = [g.label for g in s.gts if (g.mask_visib > 0).any()]
        found = seg(s.rgb, s.depth, s.camera)
        m = metrics.match_detections(gts, labels, [d.mask for d in found], [d.label for d in found],
                                     [d.score for d in found])
        matchings.append(m)
        for g in np.flatnonzero(m.gt_to_det < 0):
            kinds[miss_kind(gts[g], gts[:g] + gts[g + 1:], [d.mask for d in found])] += 1
    rates = metrics.detection_rates(matchings)
    print(f"{args.checkpoint or 'shipped'} on {args.data} {args.split} {' '.join(args.set)}: detected "
          f"{rates['detection_rate']:.2f} % of {rates['n_gt']}, wrong {rates['error_rate']:.2f} %; missed: "
          + ", ".join(f"{k} {kinds[k]}" for k in ("merged", "split", "poor", "absent")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
