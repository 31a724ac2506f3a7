"""The second stage of the learned segmenter: a per-instance shape classifier.

The panoptic network (:mod:`tablesim.learn.model`) finds and groups instances well, but a dense per-pixel class
is a weak use of shape: a pixel on a cup's side looks like one on a jug's. This stage looks at one grouped
instance at a time, as Mask R-CNN's box head does: a square window around the instance (``CROP`` px, the box
plus a margin), scale-normalised, with channels

- ``mask`` (the instance's pixels), ``relief`` (depth minus the instance's median depth, / ``RELIEF`` m, clipped
  to +-3), the two surface slopes of :func:`tablesim.learn.model.surface_slopes` and ``shade`` (grey level
  minus the instance's mean: shading shows shape, the hue is random per scene) -- all zero off the mask;
- ``context`` (the relief of the pixels around the mask, same scale, zero on it and where depth is missing):
  negative where something stands in front of the object, so the classifier can tell an edge cut by an occluder
  (the object may go on behind it) from the object's own outline. Most wrong classes in clutter were objects
  50-90 % visible (a cube cut to a box_small's face); checkpoints from before this channel
  (``ClassifierConfig.channels`` 5) still load and run without it;

and the instance's metric size as scalars (median depth, box width and height, the square root of the visible
area and the three principal extents of its back-projected surface points, all in m, from the depth and the
frame's own focal lengths and principal point -- the feature camera's when a frame comes without them,
:func:`tablesim.learn.model.feature_intrinsics`), which is what tells ``box`` from ``box_small`` and a cube from a
small box.
A "branch" classifier (``ClassifierConfig.sizes``, :class:`InstanceClassifier`) reads the sizes through layers and
logits of their own, with the extents measured on the mask eroded by 2 px (:func:`eroded_extents`: a mask grown by
1 px onto the background behind stretches the plain ones by up to tens of cm) and the share of the outline that an
occluder or the frame's edge cuts (:func:`outline_cut_share`).

Training crops come from the ground-truth visible masks of the training images and from the network's own
imperfect instances there (:func:`network_instances`: cut by an occluder, split, grown into a neighbour,
labelled by the object they overlap most), mirrored at random
(``AUGMENT``: the geometric warps of the medium and heavy presets -- scale, shear, rotation -- would break the
relation between an object's pixel size, its depth and its shape that this stage relies on), each jittered
(a random 0-2 px erosion or dilation of the mask, a shifted and rescaled window) so the classifier also accepts
the slightly imperfect masks the grouping produces. The jitter moves the window only: the sizes are measured on
the mask as given (a 1-2 px dilation onto the background behind stretches the principal extents by more than
the 5 cm cube and the 7 cm box_small differ; the network's own imperfect instances carry the errors the grouping
really makes).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from tablesim.augment import augmentation
from tablesim.learn.model import feature_intrinsics, surface_slopes
from tablesim.seeding import stream

CROP = 32  # px: the classifier's window
MARGIN = 0.15  # share of the box size added on each side
RELIEF = 0.05  # m: relief channel scale
CHANNELS = 6  # mask, relief, slope x, slope y, shade, context
LEGACY_CHANNELS = 5  # classifiers saved before the context channel
SCALARS = 7  # median depth, box width, box height, sqrt(area), 3 principal extents (m)
PLAIN_EXTENTS = 4  # index of the first (largest) plain principal extent among the sizes
CUT_SHARE = SCALARS  # extended sizes ("branch" only): the outline's cut share, then ...
ERODED_EXTENTS = SCALARS + 1  # ... the 3 eroded-mask extents, largest first
SCALAR_INPUTS = SCALARS + 4
BRANCH_INPUTS = (0, 1, 2, 3, ERODED_EXTENTS, ERODED_EXTENTS + 1, ERODED_EXTENTS + 2, CUT_SHARE)  # depth, box, area
EXTENT_EROSION = 2  # px: the eroded-mask extents' erosion (added back), under which a mask's bleed is not seen
OCCLUDER_STEP = 0.01  # m: a pixel beside the mask this much nearer than the object there hides part of it
AUGMENT = "flip"  # the preset the classifier's training images go through
EXTENT_POINTS = 400  # surface points (at most) behind the principal extents
SIZE_MODES = ("concat", "branch")  # how the classifier reads the sizes (ClassifierConfig.sizes)
SIZE_FEATURES = 32  # width of the size branch's embedding
SIZE_LOSS = 0.5  # weight of the size branch's own loss (its logits alone against the label)


@dataclass
class ClassifierConfig:
    num_classes: int = 10
    crop: int = CROP
    widths: tuple[int, ...] = (16, 32, 64)
    channels: int = CHANNELS  # LEGACY_CHANNELS: without the context channel
    sizes: str = "concat"  # "branch": normalised sizes through their own layers and logits (InstanceClassifier)

    @property
    def extended(self) -> bool:
        """Whether the classifier reads the extended sizes (:func:`instance_features`): a "branch" one."""
        return self.sizes == "branch"

    def as_dict(self) -> dict:
        d = asdict(self)
        d["widths"] = list(self.widths)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ClassifierConfig:
        known = {k: v for k, v in d.items() if k in cls.__dataclass_fields__}
        known.setdefault("channels", LEGACY_CHANNELS)  # saved before the field existed
        known.setdefault("sizes", "concat")  # the same
        if known["sizes"] not in SIZE_MODES:
            raise ValueError(f"expected classifier sizes {' or '.join(SIZE_MODES)}, found {known['sizes']!r}")
        if known["channels"] not in (LEGACY_CHANNELS, CHANNELS):
            raise ValueError(f"expected a classifier of {LEGACY_CHANNELS} or {CHANNELS} input channels, "
                             f"found {known['channels']}")
        if "widths" in known:
            known["widths"] = tuple(int(w) for w in known["widths"])
        return cls(**known)


def instance_features(rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, crop: int = CROP,
                      jitter: np.random.Generator | None = None, channels: int = CHANNELS,
                      intrinsics=None, extended: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """One instance -> (``(channels, crop, crop)`` float32 window, ``(SCALARS,)`` float32 sizes of
    :func:`instance_sizes`), or None when the mask has no pixel with depth. ``extended`` (a "branch"
    classifier's inputs): ``(SCALAR_INPUTS,)`` sizes, those followed by the outline's cut share
    (:func:`outline_cut_share`) and the :func:`eroded_extents`.

    ``rgb`` (h, w, 3) uint8, ``depth`` (h, w) float32 m (0 = missing) and ``mask`` (h, w) bool, all at the
    network resolution; ``intrinsics`` their (fx, fy, cx, cy) px (:func:`tablesim.learn.model.feature_intrinsics`,
    default the feature camera's); ``jitter`` (training only) perturbs the mask and the window. The work is done
    on a sub-image around the instance.
    """
    mask = np.asarray(mask, bool)
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return None
    pad = 4 + int(0.7 * max(ys.max() - ys.min(), xs.max() - xs.min()))
    oy, ox = max(0, ys.min() - pad), max(0, xs.min() - pad)
    sub = (slice(oy, min(h, ys.max() + 1 + pad)), slice(ox, min(w, xs.max() + 1 + pad)))
    m, d = mask[sub], np.asarray(depth[sub], np.float32)
    m_size = m  # the sizes are measured on the mask as given: the jitter below moves the window only
    if jitter is not None:
        r = int(jitter.integers(-2, 3))
        if r:
            k = np.ones((2 * abs(r) + 1,) * 2, np.uint8)
            m2 = (cv2.dilate if r > 0 else cv2.erode)(m.astype(np.uint8), k) > 0
            if m2.sum() >= 6:
                m = m2
    valid = m & (d > 0) & np.isfinite(d)
    if not valid.any():
        return None
    ys, xs = np.nonzero(m)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    side = max(y1 - y0, x1 - x0) * (1 + 2 * MARGIN)
    cy, cx = (y0 + y1) / 2, (x0 + x1) / 2
    if jitter is not None:
        side *= float(jitter.uniform(0.9, 1.15))
        cy += float(jitter.normal(0, 0.05)) * side
        cx += float(jitter.normal(0, 0.05)) * side
    side = max(side, 4.0)
    fx, fy, cx0, cy0 = intrinsics if intrinsics is not None else feature_intrinsics(h, w)
    z = np.where(valid, d, 0).astype(np.float32)
    z_med = float(np.median(d[valid]))
    grey = rgb[sub].astype(np.float32).mean(2) / 255.0
    planes = np.zeros((channels,) + m.shape, np.float32)
    planes[0] = m
    planes[1] = np.where(valid, np.clip((z - z_med) / RELIEF, -3, 3), 0)
    if channels > LEGACY_CHANNELS:
        around = ~m & (d > 0) & np.isfinite(d)
        planes[5] = np.where(around, np.clip((np.where(around, d, z_med) - z_med) / RELIEF, -3, 3), 0)
    planes[2:4] = np.where(valid, surface_slopes(z, valid, (fx, fy)), 0)
    planes[4] = np.where(m, grey - grey[m].mean(), 0) * 4.0
    # the window as an affine warp: (cx - side/2, cy - side/2) .. + side  ->  0 .. crop
    s = crop / side
    M = np.array([[s, 0, crop / 2 - s * cx], [0, s, crop / 2 - s * cy]], np.float32)
    window = np.stack([cv2.warpAffine(p, M, (crop, crop), flags=cv2.INTER_LINEAR, borderValue=0) for p in planes])
    sizes = instance_sizes(d, m_size, (fx, fy), (cy0 - oy, cx0 - ox))
    if not extended:
        return window, sizes
    edge = np.zeros(m.shape, bool)  # the frame's own border, where it falls inside the sub-image
    edge[:, [0, -1]] |= np.array([ox == 0, sub[1].stop >= w])
    edge[[0, -1], :] |= np.array([oy == 0, sub[0].stop >= h])[:, None]
    cut = np.float32(outline_cut_share(d, m_size, edge))
    return window, np.concatenate([sizes, [cut], eroded_extents(d, m_size, (fx, fy), (cy0 - oy, cx0 - ox))])


def eroded_extents(depth: np.ndarray, mask: np.ndarray, f, centre) -> np.ndarray:
    """(3,) float32 :func:`principal_extents` (m) of ``mask`` eroded by ``EXTENT_EROSION`` px, the two largest
    grown back by that many pixels each side at the instance's depth: a mask grown 1-2 px onto the background
    behind stretches the plain extents by up to tens of cm (those pixels are far), this measure by the few mm its
    outline grew (the whole mask when erosion leaves under 10 pixels)."""
    k = np.ones((2 * EXTENT_EROSION + 1,) * 2, np.uint8)
    valid = mask & (depth > 0) & np.isfinite(depth)
    inner = (cv2.erode(mask.astype(np.uint8), k) > 0) & valid
    if inner.sum() < 10:
        return principal_extents(depth, valid, f, centre=centre)
    grow = 2 * EXTENT_EROSION * float(np.median(depth[inner])) / float(f[0])
    return principal_extents(depth, inner, f, centre=centre) + np.array([grow, grow, 0], np.float32)


def outline_cut_share(depth: np.ndarray, mask: np.ndarray, frame_edge: np.ndarray) -> float:
    """Share (0-1) of the outline pixels of ``mask`` (h, w) bool where the object may go on unseen: beside a pixel
    within 2 px outside it that is ``OCCLUDER_STEP`` nearer than the nearest object pixels around it (something in
    front), or on the frame's border (``frame_edge`` (h, w) bool). 0 for an object seen whole: then its sizes are
    the whole object's, otherwise only bounds (``depth`` (h, w) m, 0 = missing)."""
    m8 = mask.astype(np.uint8)
    k5 = np.ones((5, 5), np.uint8)
    outline = mask & (cv2.erode(m8, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0) == 0)
    if not outline.any():
        return 0.0
    ring = (cv2.dilate(m8, k5) > 0) & ~mask & (depth > 0) & np.isfinite(depth)
    inside = np.where(mask & (depth > 0), depth, np.float32(1e3)).astype(np.float32)
    nearest = cv2.erode(inside, k5, borderType=cv2.BORDER_REPLICATE)  # the nearest object depth within 2 px
    occluder = ring & (depth < nearest - OCCLUDER_STEP)
    cut = outline & ((cv2.dilate(occluder.astype(np.uint8), k5) > 0) | frame_edge)
    return float(cut.sum()) / float(outline.sum())


def instance_sizes(depth: np.ndarray, mask: np.ndarray, f, centre) -> np.ndarray:
    """(SCALARS,) float32 metric sizes of one instance: median depth, box width and height, square root of the
    visible area and the :func:`principal_extents`, all m (``mask`` (h, w) bool, ``depth`` (h, w) m, focal
    lengths ``f`` (fx, fy) px, principal point ``centre`` (row, col)); zeros when no mask pixel has depth."""
    fx, fy = f
    valid = mask & (depth > 0) & np.isfinite(depth)
    if not valid.any():
        return np.zeros(SCALARS, np.float32)
    ys, xs = np.nonzero(mask)
    z_med = float(np.median(depth[valid]))
    px_x = z_med / fx  # metres per pixel at the instance's depth, across and down
    px_y = px_x if fy == fx else z_med / fy
    px_a = px_x if fy == fx else z_med / math.sqrt(fx * fy)
    sizes = [z_med, (xs.max() + 1 - xs.min()) * px_x, (ys.max() + 1 - ys.min()) * px_y, math.sqrt(mask.sum()) * px_a]
    return np.array(sizes + list(principal_extents(depth, valid, (fx, fy), centre=centre)), np.float32)


def principal_extents(depth: np.ndarray, valid: np.ndarray, f, centre=None) -> np.ndarray:
    """(3,) the 5-95 % spreads (m) of the ``valid`` pixels' back-projected points along their principal axes,
    largest first (focal length ``f`` px, or ``(fx, fy)``; principal point ``centre`` (row, col), default the image
    centre; evenly subsampled points)."""
    vs, us = np.nonzero(valid)
    step = max(1, len(vs) // EXTENT_POINTS)
    vs, us = vs[::step], us[::step]
    if len(vs) < 4:
        return np.zeros(3, np.float32)
    h, w = depth.shape
    cy, cx = ((h - 1) / 2, (w - 1) / 2) if centre is None else centre
    z = depth[vs, us].astype(np.float64)
    fx, fy = (f, f) if np.isscalar(f) else (float(f[0]), float(f[1]))
    pts = np.stack([(us - cx) * z / fx, (vs - cy) * z / fy, z], 1)
    pts -= pts.mean(0)
    _, _, vt = np.linalg.svd(pts, full_matrices=False)
    proj = pts @ vt.T
    spread = np.percentile(proj, 95, axis=0) - np.percentile(proj, 5, axis=0)
    return np.sort(spread)[::-1].astype(np.float32)


class InstanceClassifier(nn.Module):
    """(B, config.channels, crop, crop) windows and (B, SCALARS) sizes -- (B, SCALAR_INPUTS) for "branch" -- -> (B, K)
    class logits.

    ``config.sizes`` "concat": the sizes (dm) join the pooled window features before the last layers. Their
    differences that matter are small there (the 5 cm cube and the 7 cm box_small differ by 0.1-0.2 dm against
    pooled features near 1), and such a classifier names box_smalls cubes on their true masks though nine in ten
    cubes' largest extent is under 6.15 cm and the box_smalls' median 6.79 cm (``tools/classifier_sizes.py``).
    "branch": the sizes are batch-normalised and go through their own two layers; that embedding joins the window
    features, and its own linear logits are added to the joint ones (a product of the two experts), trained with
    their own loss (``SIZE_LOSS``) so they classify by size alone: a size no instance of a class had in training
    speaks against that class whatever the window looks like. The branch reads the extents of the eroded mask
    (:func:`eroded_extents`, not the plain ones a 1-px bleed onto the background stretches by up to tens of cm) and
    the outline's cut share (:func:`outline_cut_share`): an object seen whole has its class's sizes, a cut one only
    smaller ones. "concat" reads the ``SCALARS`` plain sizes only (its checkpoints predate the others).
    """

    SCALAR_SCALE = (1.0,) + (10.0,) * (SCALARS - 1)  # depth in m, sizes in dm: inputs near unit scale

    def __init__(self, config: ClassifierConfig):
        super().__init__()
        self.config = config
        layers, cin = [], config.channels
        for c in config.widths:
            layers += [nn.Conv2d(cin, c, 3, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(True),
                       nn.Conv2d(c, c, 3, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(True), nn.MaxPool2d(2)]
            cin = c
        self.features = nn.Sequential(*layers)
        self.register_buffer("scalar_scale", torch.tensor(self.SCALAR_SCALE), persistent=False)
        n_sizes = SCALARS
        if config.extended:
            self.size_norm = nn.BatchNorm1d(len(BRANCH_INPUTS))
            self.size_net = nn.Sequential(nn.Linear(len(BRANCH_INPUTS), 64), nn.ReLU(True),
                                          nn.Linear(64, SIZE_FEATURES), nn.ReLU(True))
            self.size_head = nn.Linear(SIZE_FEATURES, config.num_classes)
            n_sizes = SIZE_FEATURES
        self.mlp = nn.Sequential(nn.Linear(cin + n_sizes, 96), nn.ReLU(True), nn.Dropout(0.1),
                                 nn.Linear(96, config.num_classes))

    def parts(self, window: torch.Tensor, scalars: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(joint logits (B, K), the size branch's own logits (B, K) or None for "concat"); their sum is the
        output."""
        x = F.adaptive_avg_pool2d(self.features(window), 1).flatten(1)
        if not self.config.extended:
            return self.mlp(torch.cat([x, scalars[:, :SCALARS] * self.scalar_scale], 1)), None
        e = self.size_net(self.size_norm(scalars[:, list(BRANCH_INPUTS)]))
        return self.mlp(torch.cat([x, e], 1)), self.size_head(e)

    @staticmethod
    def output(joint: torch.Tensor, by_size: torch.Tensor | None) -> torch.Tensor:
        """The class logits from :meth:`parts`: their sum (the joint logits alone for "concat")."""
        return joint if by_size is None else joint + by_size

    def forward(self, window: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        return self.output(*self.parts(window, scalars))


def mirror(window: torch.Tensor) -> torch.Tensor:
    """(B, C, S, S) windows mirrored left-right (the x slope changes sign): a view of the mirrored scene."""
    out = torch.flip(window, dims=(-1,))
    out[:, 2] = -out[:, 2]
    return out


@torch.no_grad()
def classify_instances(model: InstanceClassifier, rgb: np.ndarray, depth: np.ndarray, masks,
                       intrinsics=None) -> np.ndarray:
    """(N, K) class probabilities of N instance masks of one frame (network resolution; ``intrinsics`` its
    (fx, fy, cx, cy) px, default the feature camera's), the mean over each window and its mirror image (the
    catalog's objects have a mirror plane); a mask without depth gets a uniform row."""
    K = model.config.num_classes
    c = model.config
    feats = [instance_features(rgb, depth, m, c.crop, channels=c.channels, intrinsics=intrinsics,
                               extended=c.extended) for m in masks]
    probs = np.full((len(feats), K), 1.0 / K, np.float32)
    ok = [i for i, f in enumerate(feats) if f is not None]
    if ok:
        windows, sizes = (np.stack([feats[i][j] for i in ok]) for j in (0, 1))
        probs[ok] = window_probabilities(model, windows, sizes)
    return probs


@torch.no_grad()
def window_probabilities(model: nn.Module, windows: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """(N, K) class probabilities of N windows (N, C, S, S) with their sizes (N, SCALARS or SCALAR_INPUTS): the mean
    over each window and its mirror image (the model in eval mode)."""
    dev = next(model.parameters(), torch.zeros(0)).device
    win, sca = torch.from_numpy(windows).to(dev), torch.from_numpy(sizes).to(dev)
    model.eval()
    p = torch.softmax(model(torch.cat([win, mirror(win)]), torch.cat([sca, sca])), 1)
    return (0.5 * (p[:len(win)] + p[len(win):])).cpu().numpy()


MERGE_CONFIDENCE = 0.97  # a union of two touching instances is one object when the classifier is this sure
MERGE_DEPTH_STEP = 0.006  # m: ... and the surface runs on across their border (median depth step under this)


def border_depth_step(depth: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Median |depth difference| (m) between 4-neighbour pixel pairs across the border of masks ``a`` and ``b``
    (inf when they share no border or it has no depth): small where one surface was cut in two, large where one
    object stands in front of another."""
    steps = []
    for dy, dx in ((0, 1), (1, 0)):
        h, w = depth.shape
        p, q = (slice(0, h - dy), slice(0, w - dx)), (slice(dy, h), slice(dx, w))
        za, zb = depth[p], depth[q]
        ok = (za > 0) & (zb > 0)
        pairs = ((a[p] & b[q]) | (b[p] & a[q])) & ok
        steps.append(np.abs(za[pairs] - zb[pairs]))
    steps = np.concatenate(steps)
    return float(np.median(steps)) if len(steps) else float("inf")


def merge_splits(model: InstanceClassifier, rgb: np.ndarray, depth: np.ndarray, masks, probs: np.ndarray,
                 min_confidence: float = MERGE_CONFIDENCE, intrinsics=None):
    """Join instances the grouping split in two (a large object can get two centre peaks).

    ``masks`` N (h, w) bool instance masks of one frame and ``probs`` their (N, K) class probabilities. Each
    touching pair whose surface runs on across the border (:func:`border_depth_step` under
    ``MERGE_DEPTH_STEP``) is scored by the classifier on its union; while some union is more certain than both
    parts and at least ``min_confidence``, the surest one is merged (``intrinsics`` as for
    :func:`classify_instances`). Returns (masks, probs, groups):
    the merged masks, their probabilities and, per mask, the indices of the input instances it joins.
    """
    masks = [np.asarray(m, bool) for m in masks]
    probs = [np.asarray(p) for p in probs]
    groups = [[i] for i in range(len(masks))]
    kernel = np.ones((3, 3), np.uint8)
    union_probs: dict[tuple, np.ndarray | None] = {}  # by joined input indices: None = not a candidate pair

    def candidate(a: int, b: int) -> np.ndarray | None:
        key = tuple(sorted(groups[a] + groups[b]))
        if key not in union_probs:
            touching = (cv2.dilate(masks[a].astype(np.uint8), kernel) > 0)[masks[b]].any()
            same_surface = touching and border_depth_step(depth, masks[a], masks[b]) < MERGE_DEPTH_STEP
            union_probs[key] = (classify_instances(model, rgb, depth, [masks[a] | masks[b]], intrinsics)[0]
                                if same_surface else None)
        return union_probs[key]

    while len(masks) > 1:
        best = None
        for a in range(len(masks)):
            for b in range(a + 1, len(masks)):
                pu = candidate(a, b)
                if pu is None:
                    continue
                conf = float(pu.max())
                if conf >= min_confidence and conf > max(float(probs[a].max()), float(probs[b].max())) \
                        and (best is None or conf > best[0]):
                    best = (conf, a, b, pu)
        if best is None:
            break
        _, a, b, pu = best
        masks[a], probs[a], groups[a] = masks[a] | masks[b], pu, groups[a] + groups[b]
        del masks[b], probs[b], groups[b]
    return masks, np.array(probs).reshape(len(masks), -1), groups


# ------------------------------------------------------------------------------------------------ training


MATCH_IOU = (0.3, 0.9)  # network instances whose best ground-truth IoU is in this range train the classifier


@torch.no_grad()
def network_instances(net, ds, device, iou_range: tuple[float, float] = MATCH_IOU) -> list[tuple[int, np.ndarray, int]]:
    """The imperfect masks the classifier meets at test time: the network ``net``'s grouped instances on every
    (unaugmented) image of ``ds`` whose best intersection over union with a ground-truth visible mask lies in
    ``iou_range`` -- an object cut by the gripper, half of one split in two, one grown into its neighbour -- as
    (image index, (h, w) bool mask, 0-based class of that ground truth). Near-perfect masks are left out: the
    ground-truth crops already cover them."""
    from tablesim.learn.model import group_instances, image_heads

    net.eval()
    out = []
    for k in range(len(ds)):
        rgb, depth, inst, classes = ds.load(k)
        instances = group_instances(*image_heads(net, rgb, depth, device, ds.intrinsics(k)), net.config, depth=depth)
        areas = np.bincount(inst.ravel(), minlength=len(classes) + 1)
        for i in instances:
            hits = np.bincount(inst[i.mask], minlength=len(classes) + 1)
            iou = hits[1:] / np.maximum(1, areas[1:] + i.mask.sum() - hits[1:])
            if len(iou) and iou_range[0] <= iou.max() < iou_range[1]:
                out.append((k, i.mask, int(classes[int(iou.argmax())]) - 1))
    return out


def collect_crops(ds, epoch: int, seed: int, jitter: bool = True, min_pixels: int = 6, extra=(),
                  channels: int = CHANNELS, crop: int = CROP, extended: bool = False):
    """Every ground-truth instance of a :class:`tablesim.learn.data.SegmentationDataset`, and the ``extra``
    (image index, mask, 0-based label) instances of :func:`network_instances` (mirrored at random), as
    classifier inputs: (windows (N, C, S, S), scalars (N, SCALARS) -- (N, SCALAR_INPUTS) ``extended`` (a "branch"
    classifier's, :func:`instance_features`) --, labels (N,) 0-based; S = ``crop`` px).
    Epoch ``epoch``'s augmentation and jitter are drawn from ``(seed, epoch, image)``, so a run's crops do not
    depend on anything else."""
    ds.set_epoch(epoch)
    wins, scas, labels = [], [], []

    def add(rgb, depth, m, label, rng, intr):
        if m.sum() >= min_pixels and (f := instance_features(rgb, depth, m, crop, jitter=rng, channels=channels,
                                                             intrinsics=intr, extended=extended)) is not None:
            wins.append(f[0])
            scas.append(f[1])
            labels.append(label)

    for k in range(len(ds)):
        if jitter:
            rgb, depth, inst, classes = ds.augmented(k)
        else:
            rgb, depth, inst, classes = ds.load(k)
        rng = stream(seed, epoch, k, purpose="crop_jitter") if jitter else None
        for j, cls in enumerate(classes):
            add(rgb, depth, inst == j + 1, cls - 1, rng, ds.intrinsics(k))
    loaded = None  # (index, rgb, depth): the extra instances come image by image
    for n, (k, m, label) in enumerate(extra):
        if loaded is None or loaded[0] != k:
            loaded = (k, *ds.load(k)[:2])
        _, rgb, depth = loaded
        rng = stream(seed, epoch, k, n, purpose="network_crop_jitter") if jitter else None
        fx, fy, cx, cy = ds.intrinsics(k)
        if rng is not None and rng.random() < 0.5:  # mirrored: the principal point too
            rgb, depth, m, cx = rgb[:, ::-1], depth[:, ::-1], m[:, ::-1], rgb.shape[1] - 1 - cx
        add(np.ascontiguousarray(rgb), np.ascontiguousarray(depth), np.ascontiguousarray(m), label, rng,
            (fx, fy, cx, cy))
    if not wins:
        n_sizes = SCALAR_INPUTS if extended else SCALARS
        return (np.zeros((0, channels, crop, crop), np.float32), np.zeros((0, n_sizes), np.float32),
                np.zeros(0, np.int64))
    return np.stack(wins), np.stack(scas), np.array(labels, np.int64)


def train_classifier(train_ds, val_ds, num_classes: int, epochs: int, seed: int, device, lr: float = 2e-3,
                     batch_size: int = 128, jitter: bool = True, net=None, start=None,
                     config: ClassifierConfig | None = None, log=print) -> tuple[InstanceClassifier, list[dict]]:
    """Fit an :class:`InstanceClassifier` on the ground-truth instances of ``train_ds`` and, given the network
    ``net``, its imperfect instances there (:func:`network_instances`) (fresh ``AUGMENT`` and jitter every epoch;
    ``jitter=False``: the plain crops); returns it (eval mode) and per-epoch rows
    {epoch, train_loss, train_acc, instances, network_instances, seconds, val_acc}. ``start``: a classifier of
    the same classes to fine-tune instead of a fresh one (``tablesim train --init``); ``config``: the fresh one's
    shape (default :class:`ClassifierConfig` of ``num_classes``)."""


    train_ds = copy.copy(train_ds)  # shares the image cache; only the augmentation differs
    train_ds.augment, train_ds.augmenter = AUGMENT, augmentation(AUGMENT, train_ds.seed)
    torch.manual_seed(seed + 17)
    if config is not None and config.num_classes != num_classes:
        raise ValueError(f"expected a classifier config of {num_classes} classes, found {config.num_classes}")
    fresh = config if config is not None else ClassifierConfig(num_classes=num_classes)
    model = InstanceClassifier(start.config if start is not None else fresh)
    if start is not None:
        model.load_state_dict(start.state_dict())
    model = model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    cfg = model.config
    extended = cfg.extended
    val = None if val_ds is None else collect_crops(val_ds, 0, seed, jitter=False, channels=cfg.channels,
                                                    crop=cfg.crop, extended=extended)
    extra = []
    if net is not None:
        t0 = time.perf_counter()
        extra = network_instances(net, train_ds, device)
        log(f"classifier: {len(extra)} imperfect network instances on {len(train_ds)} train images "
            f"({time.perf_counter() - t0:.0f} s)")
    history, step = [], 0
    for epoch in range(epochs):
        t0 = time.perf_counter()
        win, sca, lab = collect_crops(train_ds, epoch, seed, jitter=jitter, extra=extra, channels=cfg.channels,
                                      crop=cfg.crop, extended=extended)
        order = stream(seed, epoch, purpose="crop_order").permutation(len(lab))
        total = epochs * math.ceil(len(lab) / batch_size)
        model.train()
        loss_sum, correct = 0.0, 0
        for b0 in range(0, len(order), batch_size):
            idx = order[b0:b0 + batch_size]
            if len(idx) < 2 and extended:  # the size branch's batch norm needs two
                continue
            for g in opt.param_groups:
                g["lr"] = lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, step / max(1, total)))))
            w, s, y = (torch.from_numpy(a[idx]).to(device) for a in (win, sca, lab))
            joint, by_size = model.parts(w, s)
            logits = model.output(joint, by_size)
            loss = F.cross_entropy(logits, y, label_smoothing=0.05)
            if by_size is not None:
                loss = loss + SIZE_LOSS * F.cross_entropy(by_size, y, label_smoothing=0.05)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            loss_sum += float(loss.detach()) * len(idx)
            correct += int((logits.argmax(1) == y).sum())
        row = {"epoch": epoch + 1, "train_loss": loss_sum / max(1, len(lab)), "train_acc": correct / max(1, len(lab)),
               "instances": len(lab), "network_instances": len(extra), "seconds": round(time.perf_counter() - t0, 2)}
        if val is not None and len(val[2]):
            row["val_acc"] = accuracy(model, *val, device=device)
        history.append(row)
        val_txt = f", val acc {row['val_acc']:.3f}" if "val_acc" in row else ""
        log(f"classifier epoch {epoch + 1}/{epochs}: loss {row['train_loss']:.4f}, train acc {row['train_acc']:.3f}"
            f"{val_txt} ({row['seconds']:.0f} s, {len(lab)} instances)")
    return model.eval(), history


@torch.no_grad()
def accuracy(model: InstanceClassifier, win, sca, lab, device="cpu", batch_size: int = 512) -> float:
    model.eval()
    correct = 0
    for b0 in range(0, len(lab), batch_size):
        w = torch.from_numpy(win[b0:b0 + batch_size]).to(device)
        s = torch.from_numpy(sca[b0:b0 + batch_size]).to(device)
        correct += int((model(w, s).argmax(1).cpu().numpy() == lab[b0:b0 + batch_size]).sum())
    return correct / max(1, len(lab))
