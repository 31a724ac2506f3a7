"""What the instance classifier's sizes say about two similar classes, and how much the classifier listens.

    python tools/classifier_sizes.py --checkpoint data/seg_zoom_sz.pt --data data/seg_test_clutter --split test
    python tools/classifier_sizes.py --checkpoint data/seg_zoom_sz.pt --data data/segA --split val \\
        --classes cube,box_small

For the ground-truth visible masks of the two ``--classes`` (at least ``--visible`` of the object in view), read at
the resolution the segmenter reads the frame (its view), prints per class the 10/50/90 % points of the largest
principal extent (``tablesim.learn.classify.principal_extents``, cm) measured on the mask as given and on the mask
grown by 1 px (what a dilation in the training jitter did to the sizes before they were measured on the mask as
given), how often the classifier names each class on these masks (as the segmenter does: the mean over each
window and its mirror image), and its sensitivity to size: the change of its probability of the true class when
that extent alone is set from the other class' median to its own (0: the classifier does not read the size).
For a "branch" classifier (``--classifier-sizes branch``) the extent is the one it reads, of the eroded mask
(``tablesim.learn.classify.eroded_extents``).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from tablesim.dataset.reader import DatasetReader  # noqa: E402
from tablesim.learn.classify import (  # noqa: E402
    ERODED_EXTENTS,
    PLAIN_EXTENTS,
    eroded_extents,
    instance_features,
    instance_sizes,
    window_probabilities,
)
from tablesim.perception.learned import LearnedSegmenter  # noqa: E402


def class_masks(seg: LearnedSegmenter, sample, classes, visible: float):
    """(label, window, sizes, sizes of the mask grown by 1 px) of the sample's objects of ``classes`` that are at
    least ``visible`` in view, at the segmenter's view of the frame."""
    kept = [g for g in sample.gts if g.label in classes and g.visib_fract >= visible]
    intr = getattr(sample.camera, "intrinsics", None)
    view = seg.view(sample.rgb, sample.depth, intr) if kept else None
    if view is None:
        return []
    fx, fy, cx, cy = feat = view.intrinsics(intr)
    c = seg.classifier.config
    ids = np.zeros(sample.depth.shape, np.uint16)  # the visible masks do not overlap: one read of the frame
    for k, g in enumerate(kept, 1):
        ids[g.mask_visib > 0] = k
    rgb, depth, ids = view.read(sample.rgb, np.asarray(sample.depth, np.float32), ids)
    out = []
    for k, g in enumerate(kept, 1):
        m = ids == k
        if m.sum() < 6 or (f := instance_features(rgb, depth, m, c.crop, channels=c.channels, intrinsics=feat,
                                                  extended=c.extended)) is None:
            continue
        grown = cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        measure = eroded_extents if c.extended else lambda *a: instance_sizes(*a)[PLAIN_EXTENTS:]
        out.append((g.label, f[0], f[1], measure(depth, grown, (fx, fy), (cy, cx))))
    return out


def extent_index(model) -> int:
    """Where the largest extent the classifier ``model`` reads sits among its sizes."""
    return ERODED_EXTENTS if model.config.extended else PLAIN_EXTENTS


def size_gain(model, windows: np.ndarray, sizes: np.ndarray, k: int, own: float, other: float) -> float:
    """Mean change of the probability of class ``k`` over N instances when only the largest principal extent it
    reads is set to ``own`` instead of ``other`` (m); 0 for a classifier that does not read it."""
    a, b = sizes.copy(), sizes.copy()
    e = extent_index(model)
    a[:, e], b[:, e] = own, other
    return float((window_probabilities(model, windows, a)[:, k] - window_probabilities(model, windows, b)[:, k]).mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--classes", default="cube,box_small", help="two class names")
    ap.add_argument("--visible", type=float, default=0.8, help="least visible fraction of an object")
    args = ap.parse_args(argv)
    classes = args.classes.split(",")
    if len(classes) != 2:
        raise SystemExit(f"expected two --classes, found {classes}")
    seg = LearnedSegmenter(args.checkpoint)
    if seg.classifier is None:
        raise SystemExit(f"{args.checkpoint}: the checkpoint has no instance classifier")
    names = list(seg.class_names)
    rows = [r for s in DatasetReader(args.data).split(args.split) for r in class_masks(seg, s, classes, args.visible)]
    labels = np.array([r[0] for r in rows])
    wins, sizes, grown = (np.stack([r[k] for r in rows]) for k in (1, 2, 3))
    ext = extent_index(seg.classifier)
    medians = {c: float(np.median(sizes[labels == c, ext])) for c in classes}
    probs = window_probabilities(seg.classifier, wins, sizes)
    print(f"{args.checkpoint or 'shipped'} on {args.data} {args.split}, objects >= {args.visible:g} visible:")
    for c, other in (classes, classes[::-1]):
        sel = labels == c
        if not sel.any():
            print(f"  {c}: none")
            continue
        e, e1 = sizes[sel, ext] * 100, grown[sel, 0] * 100
        named = np.array(names)[probs[sel].argmax(1)]
        k = names.index(c)
        gain = size_gain(seg.classifier, wins[sel], sizes[sel], k, medians[c], medians[other])
        print(f"  {c} ({sel.sum()}): largest extent cm 10/50/90 % {np.percentile(e, [10, 50, 90]).round(2)}, "
              f"mask grown 1 px {np.percentile(e1, [10, 50, 90]).round(2)}; named {c} {int((named == c).sum())}, "
              f"{other} {int((named == other).sum())}, other {int(((named != c) & (named != other)).sum())}; "
              f"p({c}) with the extent at its own median ({medians[c] * 100:.2f}) instead of {other}'s "
              f"({medians[other] * 100:.2f}): {gain:+.3f} on average")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
