"""Training data for the learned segmenter: a torch ``Dataset`` over one split of a generated dataset.

Each item is read through :class:`tablesim.dataset.reader.DatasetReader`, resized to the network resolution
(rgb: area, depth and masks: nearest), augmented with a preset of :func:`tablesim.augment.augmentation`
(rgb, instance masks and depth move together) and turned into Panoptic-DeepLab targets by
:func:`build_targets`. The augmentation of item ``i`` in epoch ``e`` is seeded by ``(seed, e, i)``, so the bytes
do not depend on the number of loader workers, and a resumed run sees what an uninterrupted one would have.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from tablesim.augment import AUGMENT_PRESETS, augmentation
from tablesim.dataset.reader import DatasetReader
from tablesim.errors import ConfigError, DatasetError
from tablesim.learn.model import feature_intrinsics, prepare_input
from tablesim.learn.views import box_of, fixed_view, frame_view, random_view, resize_sample
from tablesim.seeding import stream

SMALL_AREA = 0.003  # instances under this share of the image get SMALL_WEIGHT in the semantic loss
SMALL_WEIGHT = 3.0


@dataclass(frozen=True, eq=False)
class Targets:
    """Targets of one image at the network resolution (h, w)."""

    semantic: np.ndarray  # (h, w) int64: 0 background, i = class index i (1..K)
    centre: np.ndarray  # (h, w) float32 heatmap, 1 at each instance's (rounded) centre of mass
    offset: np.ndarray  # (2, h, w) float32 (dy, dx) from each instance pixel to its centre, 0 elsewhere
    offset_weight: np.ndarray  # (h, w) float32: 1 on instance pixels
    semantic_weight: np.ndarray  # (h, w) float32: SMALL_WEIGHT on small instances, 1 elsewhere
    centres: np.ndarray  # (N, 2) int (row, col) of the instances kept, in instance order
    instance_ids: np.ndarray  # (N,) the instance ids (values of the input map) kept


def instance_map(masks, shape: tuple[int, int]) -> np.ndarray:
    """Disjoint (N, H, W) bool visible masks -> (H, W) uint16 map, k + 1 on mask k, 0 = background."""
    out = np.zeros(shape, np.uint16)
    for k, m in enumerate(masks):
        out[np.asarray(m, bool)] = k + 1
    return out


def build_targets(inst: np.ndarray, classes, sigma: float = 2.0) -> Targets:
    """(h, w) instance map (0 = background, k = instance k) and ``classes[k - 1]`` (semantic index 1..K) ->
    :class:`Targets`. Instances with no pixels are skipped. The heatmap is the pixel-wise max of Gaussians of
    ``sigma`` px centred on each instance's centre of mass, rounded to a pixel (so a peak is exactly 1 and
    ``pixel + offset`` lands exactly on it)."""
    inst = np.asarray(inst)
    h, w = inst.shape
    semantic = np.zeros((h, w), np.int64)
    centre = np.zeros((h, w), np.float32)
    offset = np.zeros((2, h, w), np.float32)
    sem_w = np.ones((h, w), np.float32)
    r = max(1, int(np.ceil(3 * sigma)))
    g1 = np.arange(-r, r + 1, dtype=np.float32)
    gauss = np.exp(-(g1[:, None] ** 2 + g1[None, :] ** 2) / (2 * sigma**2))
    centres, ids = [], []
    for k in range(1, len(classes) + 1):
        ys, xs = np.nonzero(inst == k)
        if len(ys) == 0:
            continue
        cls = int(classes[k - 1])
        if cls < 1:
            raise ConfigError(f"expected semantic class indices >= 1, found {cls} for instance {k}")
        cy, cx = int(round(ys.mean())), int(round(xs.mean()))
        semantic[ys, xs] = cls
        offset[0, ys, xs] = cy - ys
        offset[1, ys, xs] = cx - xs
        if len(ys) < SMALL_AREA * h * w:
            sem_w[ys, xs] = SMALL_WEIGHT
        y0, y1, x0, x1 = max(0, cy - r), min(h, cy + r + 1), max(0, cx - r), min(w, cx + r + 1)
        if y0 < y1 and x0 < x1:  # a centre of mass always lies inside the image, but keep the guard
            patch = gauss[y0 - cy + r:y1 - cy + r, x0 - cx + r:x1 - cx + r]
            np.maximum(centre[y0:y1, x0:x1], patch, out=centre[y0:y1, x0:x1])
        centres.append((cy, cx))
        ids.append(k)
    return Targets(semantic, centre, offset, (semantic > 0).astype(np.float32), sem_w,
                   np.array(centres, np.int64).reshape(-1, 2), np.array(ids, np.int64))


class SegmentationDataset(Dataset):
    """One split of one or more datasets written by ``tablesim generate``, as network inputs and targets.

    ``root`` is a dataset folder or a list of them (their images are concatenated in the given order; a
    folder without the split contributes nothing).

    ``classes`` are the class names in semantic-index order (index i + 1 = ``classes[i]``); default: the catalog.
    ``limit`` keeps the first N images (low-data experiments). ``cache`` keeps every decoded, resized image in
    memory (about 0.5 MB per 320x240 image) so later epochs skip the PNG decoding.
    :meth:`intrinsics` gives an image's (fx, fy, cx, cy) at the network resolution (from its ``cam_K``), which
    the input's slopes and the classifier's metric sizes are measured with.
    ``zoom`` (a zoom network's :class:`tablesim.learn.model.ModelConfig`; :mod:`tablesim.learn.views`): each
    image is read as the window around its objects at up to ``zoom.fine_scale`` (what the fine pass reads;
    :meth:`load`, validation, the classifier), and a training item as a window at a random scale of
    ``zoom.train_scales`` near the objects (seeded by ``(seed, epoch, index)`` as the augmentation); the cache
    then keeps the full-size frames.
    Items are dicts of tensors: ``input`` (7, h, w), ``semantic`` (h, w) long, ``centre`` (1, h, w),
    ``offset`` (2, h, w), ``offset_weight`` (h, w), ``semantic_weight`` (h, w).
    """

    def __init__(self, root, split: str = "train", resolution: tuple[int, int] = (320, 240), augment: str = "none",
                 seed: int = 0, classes=None, sigma: float = 2.0, limit: int | None = None, cache: bool = False,
                 zoom=None):

        if augment not in AUGMENT_PRESETS:
            raise ConfigError(f"unknown augmentation preset {augment!r}; expected one of: {', '.join(AUGMENT_PRESETS)}")
        roots = [root] if isinstance(root, (str, Path)) else list(root)
        if not roots:
            raise ConfigError("expected at least one dataset folder, found none")
        self.readers = [DatasetReader(r) for r in roots]
        self.reader = self.readers[0]
        # (split reader, index) of every image, datasets one after another; a folder without the split adds none
        present = [r for r in self.readers if split in r.splits]
        if not present:
            raise DatasetError(f"none of {', '.join(str(r) for r in roots)} has a split {split!r} "
                               f"(found: {', '.join(sorted({s for r in self.readers for s in r.splits}))})")
        self.samples = [(sr, i) for sr in (r.split(split) for r in present) for i in range(len(sr))]
        self.split = split
        self.width, self.height = (int(v) for v in resolution)
        self.augment, self.seed, self.sigma = augment, int(seed), float(sigma)
        self.augmenter = augmentation(augment, seed)
        if classes is None:
            classes = self.reader.catalog.names
        self.classes = tuple(classes)
        self._index = {name: i + 1 for i, name in enumerate(self.classes)}
        n = len(self.samples)
        self.n = n if limit is None else min(n, int(limit))
        if self.n == 0:
            raise DatasetError(f"{root}: split {split!r} has no images")
        self.epoch = 0
        self._cache: dict[int, tuple] | None = {} if cache else None
        self._intrinsics: dict[int, tuple[float, float, float, float]] = {}  # filled by load
        self.zoom = zoom if zoom is not None and zoom.zoom else None

    def __len__(self) -> int:
        return self.n

    def set_epoch(self, epoch: int) -> None:
        """Augmentations are drawn from (seed, epoch, index): call before each epoch's loader is built."""
        self.epoch = int(epoch)

    def _frame(self, k: int):
        """Image ``k`` as stored (zoom) or at the network resolution: rgb, depth (m; in mm steps when cached),
        instance map, semantic index per instance, the frame's CameraIntrinsics."""
        if self._cache is not None and k in self._cache:
            rgb, depth_mm, inst, classes, intr = self._cache[k]
            return rgb, depth_mm.astype(np.float32) * 1e-3, inst, classes, intr
        split_reader, i = self.samples[k]
        s = split_reader[i]
        unknown = [g.label for g in s.gts if g.label not in self._index]
        if unknown:
            raise DatasetError(f"{split_reader.reader.root}: image {s.image_id} has classes {unknown} that the model "
                               f"does not know (expected {', '.join(self.classes)})")
        inst = instance_map([g.mask_visib for g in s.gts], s.depth.shape)
        rgb, depth, intr = s.rgb, s.depth, s.camera.intrinsics
        if self.zoom is None:
            rgb, depth, inst = resize_sample(rgb, depth, inst, self.width, self.height)
        classes = [self._index[g.label] for g in s.gts]
        if self._cache is not None:
            depth_mm = np.round(np.clip(depth, 0, 65.535) * 1e3).astype(np.uint16)
            self._cache[k] = (rgb, depth_mm, inst, classes, intr)
            depth = depth_mm.astype(np.float32) * 1e-3  # the same values whether cached or not
        return rgb, depth, inst, classes, intr

    def view(self, k: int, rng: np.random.Generator | None = None):
        """The :class:`tablesim.learn.views.View` image ``k`` is read through (zoom only): around its objects at
        the fine pass' scale, or with ``rng`` at a random training scale."""
        return self._view_of(self._frame(k)[2], rng)

    def _view_of(self, inst: np.ndarray, rng: np.random.Generator | None = None):
        """:meth:`view` of a frame's instance map (the frame read once by its caller)."""
        H, W = inst.shape
        z = self.zoom
        box = box_of(inst > 0)
        if rng is not None:
            return random_view(rng, box, W, H, self.width, self.height, z.train_scales)
        if box is None:
            return frame_view(W, H, self.width, self.height)
        return fixed_view(box, W, H, self.width, self.height, z.fine_scale, z.view_margin)

    def load(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
        """Image ``k`` at the network resolution: rgb, depth (m), instance map, semantic index per instance
        (zoom: read through :meth:`view`)."""
        rgb, depth, inst, classes, intr = self._frame(k)
        if self.zoom is None:
            if k not in self._intrinsics:
                self._intrinsics[k] = feature_intrinsics(self.height, self.width, intr)
            return rgb, depth, inst, classes
        v = self._view_of(inst)
        self._intrinsics[k] = v.intrinsics(intr)
        return (*v.read(rgb, depth, inst), classes)

    def intrinsics(self, k: int) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) px of image ``k`` at the network resolution (:func:`feature_intrinsics` of its camera)."""
        if k not in self._intrinsics:
            self.load(k)
        return self._intrinsics[k]

    def preload(self) -> None:
        """Fill the cache (before forking loader workers, so they share it)."""
        if self._cache is not None:
            for k in range(self.n):
                self.load(k)

    def augmented(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
        """:meth:`load` of image ``k`` through the augmentation preset of the current epoch."""
        return self._augment(k, *self.load(k))

    def _augment(self, k: int, rgb, depth, inst, classes):
        if self.augment != "none":
            n = len(classes)
            masks = np.stack([inst == j + 1 for j in range(n)]) if n else np.zeros((0,) + inst.shape, bool)
            rng = stream(self.seed, self.epoch, k, purpose="train_augment")
            rgb, masks, depth = self.augmenter(rgb, masks, depth, rng=rng)
            inst = instance_map(masks, inst.shape)
        return rgb, depth, inst, classes

    def item(self, k: int) -> tuple[np.ndarray, np.ndarray, Targets]:
        """Augmented (rgb, depth, targets) of image ``k`` for the current epoch."""
        return self._item(k)[:3]

    def _item(self, k: int):
        """(rgb, depth, targets, intrinsics) of training item ``k`` (zoom: through a random view)."""
        if self.zoom is None:
            rgb, depth, inst, classes = self.augmented(k)
            return rgb, depth, build_targets(inst, classes, self.sigma), self.intrinsics(k)
        frame_rgb, frame_depth, frame_inst, classes, intr = self._frame(k)
        v = self._view_of(frame_inst, stream(self.seed, self.epoch, k, purpose="train_view"))
        rgb, depth, inst = v.read(frame_rgb, frame_depth, frame_inst)
        rgb, depth, inst, classes = self._augment(k, rgb, depth, inst, classes)
        return rgb, depth, build_targets(inst, classes, self.sigma), v.intrinsics(intr)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        if not 0 <= k < self.n:
            raise IndexError(k)
        rgb, depth, t, intr = self._item(k)
        return {
            "input": torch.from_numpy(prepare_input(rgb, depth, intr)),
            "semantic": torch.from_numpy(t.semantic),
            "centre": torch.from_numpy(t.centre)[None],
            "offset": torch.from_numpy(t.offset),
            "offset_weight": torch.from_numpy(t.offset_weight),
            "semantic_weight": torch.from_numpy(t.semantic_weight),
        }
