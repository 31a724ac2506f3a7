"""The learned RGB-D instance segmenter: ``LearnedSegmenter(checkpoint_path=None, device="cpu")``.

Runs the network of :mod:`tablesim.learn.model` at its training resolution (the frame is resized to it; the
network was trained for the default camera's field of view, so a camera of another fov changes the apparent
object sizes; the slopes and metric sizes are measured with the frame's own K), groups instances there and
upsamples every mask to the frame's full resolution (bilinear on the instance's mask, threshold 0.5). A zoom
checkpoint (``tablesim train --zoom``, ``config.zoom``) reads the frame twice (:meth:`LearnedSegmenter.view`,
:mod:`tablesim.learn.views`): the whole frame coarsely to find where the objects are, then their window at up
to 1:1 (objects a few pixels across at 320x240 are read at their full size), for about the cost of one plain
pass. When the
checkpoint holds the second-stage instance classifier (:mod:`tablesim.learn.classify`) it decides each
instance's class, and the score is the centre peak x the classifier's probability; with ``join_splits``,
touching instances whose union the classifier is surer of than of either part are joined
(:func:`tablesim.learn.classify.merge_splits`: a large object can get two centre peaks). Joining is off by
default: on the clutter validation split it joined more pairs of touching objects than halves of one (1.6 points
of detection lost, docs/benchmarks.md "Clutter segmentation"). Without the classifier the network's per-pixel
votes decide the class. It uses only rgb and depth:
``needs_truth`` is False.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tablesim.errors import ConfigError
from tablesim.paths import assets_dir
from tablesim.perception.types import Detection

TRAIN_HINT = ("tablesim generate --out data/seg_train --num 2000 --preset clutter --seed 101 "
              "--split train=0.9,val=0.1 --workers 2 && tablesim train --data data/seg_train --epochs 6 "
              "--augment medium --out model.pt (the README's 'Training the learned segmenter' has the shipped "
              "model's commands)")


COARSE_MIN_PIXELS = 2  # a zoom checkpoint's coarse pass ignores foreground specks smaller than this (its px)


def default_checkpoint() -> Path:
    """The shipped checkpoint: ``assets/models/segmenter.pt``."""

    return assets_dir() / "models" / "segmenter.pt"


class LearnedSegmenter:
    """``segmenter(rgb, depth, camera, truth=None, rng=None) -> list[Detection]`` from a trained checkpoint.

    ``threshold`` overrides the checkpoint's centre-peak threshold; ``min_score`` drops weaker detections;
    ``join_splits`` joins touching instances the classifier is surer of together (off by default).
    ``catalog``: the classes the checkpoint must have been trained for (default: the built-in catalog).
    The ``camera``'s intrinsics (any K, any image size) measure the depth slopes and the classifier's metric
    sizes; without a camera the feature camera (the default head camera) is assumed.
    """

    needs_truth = False

    def __init__(self, checkpoint_path=None, device: str = "cpu", threshold: float | None = None,
                 min_score: float = 0.0, catalog=None, join_splits: bool = False):
        import torch

        from tablesim.learn.checkpoint import build_classifier, build_model, load_checkpoint

        if checkpoint_path is None:
            path = default_checkpoint()
            if not path.is_file():
                raise ConfigError(f"the learned segmenter needs a trained checkpoint; expected the shipped one at "
                                  f"{path}, found none. Train one with: {TRAIN_HINT} (then pass its path, or copy "
                                  f"it to {path})")
        else:
            path = Path(checkpoint_path)
        if device == "cuda" and not torch.cuda.is_available():
            raise ConfigError("device 'cuda' was asked for, but torch finds no CUDA GPU here; use device='cpu'")
        self.path = path
        self.device = torch.device(device)
        data = load_checkpoint(path, catalog=catalog)
        self.model = build_model(data, path).to(self.device)
        classifier = build_classifier(data, path)
        self.classifier = classifier.to(self.device) if classifier is not None else None
        self.config = self.model.config
        self.class_names = tuple(data["class_names"])
        self.category_ids = tuple(int(c) for c in data["category_ids"])
        self.threshold, self.min_score, self.join_splits = threshold, float(min_score), bool(join_splits)
        #: after each call: the classifier's (K,) class probabilities of each returned detection, in their order
        #: (empty without a classifier)
        self.last_probs: list[np.ndarray] = []

    def predict(self, rgb: np.ndarray, depth: np.ndarray, intrinsics=None):
        """Raw heads at the network resolution: (sem_prob (K+1, h, w), centre (h, w), offset (2, h, w)) tensors,
        and the frame's rgb and depth at that resolution. ``intrinsics``: the frame's
        :class:`tablesim.geometry.CameraIntrinsics` (the slopes are measured with its focal lengths; None: the
        feature camera's)."""
        from tablesim.learn.views import frame_view

        c = self.config
        view = frame_view(depth.shape[1], depth.shape[0], c.width, c.height)
        return self.read_view(view, rgb, np.asarray(depth, np.float32), intrinsics)[:5]

    def read_view(self, view, rgb: np.ndarray, depth: np.ndarray, intrinsics):
        """One network pass over ``view`` (:class:`tablesim.learn.views.View`, e.g. :meth:`view`'s) of the frame:
        (sem_prob (K+1, h, w), centre (h, w), offset (2, h, w) tensors, rgb and depth at the view's resolution,
        the view's (fx, fy, cx, cy) px); ``depth`` float32 m, ``intrinsics`` the frame's (None: the feature
        camera's)."""
        from tablesim.learn.model import image_heads

        rgb_s, depth_s, _ = view.read(np.ascontiguousarray(rgb), np.ascontiguousarray(depth))
        feat = view.intrinsics(intrinsics)
        return (*image_heads(self.model, rgb_s, depth_s, self.device, feat), rgb_s, depth_s, feat)

    def view(self, rgb: np.ndarray, depth: np.ndarray, intrinsics=None):
        """The window of the frame the network reads (:class:`tablesim.learn.views.View`): the whole frame at
        the network resolution; for a zoom checkpoint (``config.zoom``) the objects' window, found by a coarse
        pass over the whole frame at ``config.coarse_scale`` (its foreground pixels' box, grown by
        ``config.view_margin`` px), read at up to ``config.fine_scale`` with at most ``config.fine_pixels``
        network px; None when the coarse pass finds no object."""
        from tablesim.learn.views import MULTIPLE, box_of, fit_view, frame_view

        c = self.config
        H, W = depth.shape
        if not c.zoom:
            return frame_view(W, H, c.width, c.height)
        side = [max(MULTIPLE, MULTIPLE * round(n * c.coarse_scale / MULTIPLE)) for n in (W, H)]
        coarse = frame_view(W, H, *side)
        sem = self.read_view(coarse, rgb, depth, intrinsics)[0]
        fg = (sem[0] < 0.5).numpy().astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
        fg = np.isin(labels, 1 + np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= COARSE_MIN_PIXELS))
        box = box_of(fg)
        if box is None:
            return None
        sx, sy = W / side[0], H / side[1]
        frame_box = (int(box[0] * sx), int(box[1] * sy), int(np.ceil(box[2] * sx)), int(np.ceil(box[3] * sy)))
        return fit_view(frame_box, W, H, c.fine_scale, c.fine_pixels, c.view_margin)

    def __call__(self, rgb, depth, camera=None, truth=None, rng=None) -> list[Detection]:
        from tablesim.learn.model import Instance, group_instances

        rgb = np.asarray(rgb)
        depth = np.asarray(depth, dtype=np.float32)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ConfigError(f"expected an (H, W, 3) uint8 rgb image, found shape {rgb.shape}, dtype {rgb.dtype}")
        if depth.shape != rgb.shape[:2]:
            raise ConfigError(f"expected depth of the image's shape {rgb.shape[:2]}, found {depth.shape}")
        H, W = depth.shape
        intr = getattr(camera, "intrinsics", None)
        if intr is not None and (intr.height, intr.width) != (H, W):
            raise ConfigError(f"expected a camera of the image's size {W}x{H}, found {intr.width}x{intr.height}")
        self.last_probs = []
        view = self.view(rgb, depth, intr)
        if view is None:
            return []
        sem, centre, offset, rgb_s, depth_s, feat = self.read_view(view, rgb, depth, intr)
        instances = group_instances(sem, centre, offset, self.config, self.threshold, depth=depth_s)
        if self.classifier is not None and instances:
            from tablesim.learn.classify import classify_instances, merge_splits

            masks = [i.mask for i in instances]
            probs = classify_instances(self.classifier, rgb_s, depth_s, masks, feat)
            groups = [[i] for i in range(len(masks))]
            if self.join_splits:
                masks, probs, groups = merge_splits(self.classifier, rgb_s, depth_s, masks, probs, intrinsics=feat)
            peaks = [max(instances[j].peak for j in g) for g in groups]  # a joined instance keeps its best peak
            instances = [Instance(m, int(p.argmax()) + 1, peak * float(p.max()), peak)
                         for m, p, peak in zip(masks, probs, peaks)]
            order = sorted(range(len(instances)), key=lambda i: -instances[i].score)
            instances, probs = [instances[i] for i in order], [probs[i] for i in order]
        out = []
        for n, inst in enumerate(instances):
            if inst.score < self.min_score:
                continue
            mask = view.paste(inst.mask, H, W)
            if not mask.any():
                continue
            k = inst.class_index - 1
            out.append(Detection(self.class_names[k], self.category_ids[k], float(inst.score), mask))
            if self.classifier is not None:
                self.last_probs.append(np.asarray(probs[n], np.float32))
        return out
