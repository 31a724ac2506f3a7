"""Why the learned segmenter missed objects: each missed visible object sorted by its best-overlapping prediction.

    python tools/segmenter_misses.py --checkpoint data/seg_zoom.pt --data data/segA --split val
    python tools/segmenter_misses.py --checkpoint data/seg_zoom.pt --data data/segA --split val \\
        --set nms_kernel=9 --set centre_threshold=0.1
    python tools/segmenter_misses.py --checkpoint data/seg_zoom.pt --data data/segA --split val --votes

Kinds: ``merged`` (that prediction also covers over 30 % of another object: two objects grown into one),
``split`` (it covers under half of the object), ``poor`` (it covers more, but the IoU stays under 0.5),
``absent`` (no prediction covers 5 % of it). ``--set`` overrides a grouping field of the checkpoint's config.
Prints the counts and the detection rate (IoU >= 0.5, as ``tablesim evaluate``). ``--votes`` also reads the
network's heads again for each merged object (at the resolution the grouping saw them) and prints where its
pixels vote (:func:`vote_evidence`): near its own centre, far from the peaks that were kept, and how high the
centre heatmap rises inside it (under the centre threshold: its own peak was too weak).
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

BOOLS = {"true": True, "false": False, "1": True, "0": False}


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


def vote_evidence(mask: np.ndarray, fg: np.ndarray, centre: np.ndarray, offset: np.ndarray,
                  peaks: np.ndarray) -> tuple[float, float, float] | None:
    """One object's ``mask`` (h, w) bool at the heads' resolution, the foreground ``fg`` (h, w), the ``centre``
    heatmap (h, w), the ``offset`` (2, h, w) (dy, dx) px and the kept ``peaks`` (N, 2) (row, col) -> (distance of
    its foreground pixels' median vote from its centre of mass, that vote's distance from the nearest kept peak
    (inf: none), the heatmap's maximum inside it); None when no pixel of it is foreground."""
    ys, xs = np.nonzero(mask & fg)
    if len(ys) == 0:
        return None
    vote = np.median(np.stack([ys + offset[0][ys, xs], xs + offset[1][ys, xs]], 1), 0)
    own = float(np.linalg.norm(vote - np.argwhere(mask).mean(0)))
    kept = float(np.linalg.norm(peaks - vote, axis=1).min()) if len(peaks) else float("inf")
    return own, kept, float(centre[mask].max())


def merged_votes(seg: LearnedSegmenter, s, gt: np.ndarray) -> tuple[float, float, float] | None:
    """:func:`vote_evidence` of ground-truth mask ``gt`` (frame px) of sample ``s``, read through the view the
    segmenter reads the frame through."""
    import cv2

    from tablesim.learn.model import find_centres

    depth = np.asarray(s.depth, np.float32)
    intr = s.camera.intrinsics
    view = seg.view(s.rgb, depth, intr)
    if view is None:
        return None
    sem, centre, offset = seg.read_view(view, s.rgb, depth, intr)[:3]
    c = seg.config
    peaks = find_centres(centre, c.centre_threshold if seg.threshold is None else seg.threshold, c.nms_kernel,
                         c.top_k).numpy()
    mask = cv2.resize(view.crop(gt.astype(np.uint8)), (view.out_w, view.out_h), interpolation=cv2.INTER_NEAREST) > 0
    return vote_evidence(mask, (sem[0] < 0.5).numpy(), centre.numpy(), offset.numpy(), peaks)


def _spread(a: np.ndarray) -> str:
    return f"median {np.median(a):.2f}, 10-90 % {np.percentile(a, 10):.2f}-{np.percentile(a, 90):.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--votes", action="store_true", help="where the merged objects' pixels vote")
    args = ap.parse_args(argv)
    seg = LearnedSegmenter(args.checkpoint)
    for item in args.set:
        key, value = item.split("=", 1)
        kind = type(getattr(seg.config, key))
        setattr(seg.config, key, BOOLS[value.lower()] if kind is bool else kind(value))
    kinds, matchings, votes = collections.Counter(), [], []
    for s in DatasetReader(args.data).split(args.split):
        visible = [g for g in s.gts if (g.mask_visib > 0).any()]
        gts = [g.mask_visib > 0 for g in visible]
        found = seg(s.rgb, s.depth, s.camera)
        m = metrics.match_detections(gts, [g.label for g in visible], [d.mask for d in found],
                                     [d.label for d in found], [d.score for d in found])
        matchings.append(m)
        for g in np.flatnonzero(m.gt_to_det < 0):
            kind = miss_kind(gts[g], gts[:g] + gts[g + 1:], [d.mask for d in found])
            kinds[kind] += 1
            if args.votes and kind == "merged" and (v := merged_votes(seg, s, gts[g])) is not None:
                votes.append(v)
    rates = metrics.detection_rates(matchings)
    print(f"{args.checkpoint or 'shipped'} on {args.data} {args.split} {' '.join(args.set)}: detected "
          f"{rates['detection_rate']:.2f} % of {rates['n_gt']}, wrong {rates['error_rate']:.2f} %; missed: "
          + ", ".join(f"{k} {kinds[k]}" for k in ("merged", "split", "poor", "absent")))
    if votes:
        own, kept, peak = np.array(votes).T
        thr = seg.config.centre_threshold if seg.threshold is None else seg.threshold
        print(f"merged objects' votes ({len(votes)}, heads' px): from their own centre of mass {_spread(own)}; "
              f"from the nearest kept peak {_spread(kept)}; centre heatmap max inside {_spread(peak)}, under the "
              f"threshold {thr:g} for {int((peak < thr).sum())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
