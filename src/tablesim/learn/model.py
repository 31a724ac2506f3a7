"""A compact RGB-D instance segmentation network (Panoptic-DeepLab style) and its post-processing.

Input (:func:`prepare_input`): 7 channels at the network resolution (default 320x240): rgb normalised, depth
normalised (0 where missing), a depth-validity channel and the surface slopes dz/dx, dz/dy (depth change per
metre across the image, from the depth gradient; the shape cue that random hues cannot hide). The network is a
small encoder-decoder of depthwise-separable residual blocks (strides 2-4-8-16, dilated context at 1/16, skip
connections back to 1/2); three heads at 1/2 resolution, upsampled bilinearly to the input resolution:

- ``semantic``: (B, K+1, h, w) logits, index 0 = background, index i = the checkpoint's i-th class;
- ``centre``: (B, 1, h, w) instance-centre heatmap (a Gaussian of ``centre_sigma`` px at each centre of mass);
- ``offset``: (B, 2, h, w) vector (dy, dx) in input-resolution pixels from each pixel to its instance centre.

:func:`group_instances` turns them into instances: centre peaks by max-pool NMS above a threshold; every
foreground pixel (background probability under one half) joins the peak nearest to ``pixel + offset``, and
each instance keeps the part that is one surface with its peak (given the depth: no jump over ``depth_step``
between neighbours, :func:`depth_continuous_part` -- a mask grown onto the gripper or onto the object in front
is cut there) and then the connected component that holds its peak (``largest_component``; the largest one
when the peak lies outside); foreground left over (an object whose peak was suppressed or too weak, whose pixels
went to a neighbour's peak and were cut off there) becomes instances of its own, one per connected component
of at least ``orphan_pixels``. With ``vote_radius`` > 0 a pixel whose vote (``pixel + offset``) lands farther
than ``max(vote_radius, vote_radius_rel x the instance's radius)`` from its peak leaves the instance (it
believes in another centre: that of a touching object whose own peak was too weak or suppressed, the commonest
miss in clutter), and a left-over component becomes an instance only when its votes agree on one centre (their
median distance from their median under ``vote_spread`` x its radius; radius = sqrt(pixels / pi)). The class
is the majority of the object-class votes inside the instance; the score is peak height x the mean probability
of that class inside (a checkpoint with the second-stage classifier of :mod:`tablesim.learn.classify` replaces
class and confidence). Hues are random per scene, so the
classes must be told apart by shape (and size through depth).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from torch import nn

from tablesim.camera import DEFAULT_CAMERA, CameraConfig
from tablesim.errors import ConfigError

RGB_MEAN, RGB_STD = 0.45, 0.25
DEPTH_MEAN, DEPTH_STD = 1.0, 0.5  # metres: table scenes sit about 0.5-1.5 m from the head camera
IN_CHANNELS = 7
#: The camera whose field of view the slope and size features assume when a frame comes without its intrinsics:
#: the default head camera resized to the network resolution (see :func:`feature_intrinsics`). A frame with its
#: camera (the segmenter's ``camera``, a dataset's ``cam_K``) is measured with its own focal lengths and
#: principal point, so the metric features mean the same under any K.
FEATURE_CAMERA = DEFAULT_CAMERA
SLOPE_CLIP = 4.0
GROUPING_VERSION = 5  # bumped when group_instances changes (2: largest connected component, 3: the peak's component
# and left-over foreground as instances, 4: instances cut at depth jumps, 5: votes far from the peak leave the
# instance, calibrated); see calibration


@dataclass
class ModelConfig:
    """Everything that decides the network's shape and its post-processing (stored in checkpoints)."""

    num_classes: int = 10  # K object classes; the semantic head has K + 1 outputs
    width: int = 320  # network input resolution (px); frames of another size are resized to it
    height: int = 240
    channels: tuple[int, ...] = (16, 48, 96, 160)  # encoder widths at strides 2, 4, 8, 16
    decoder: tuple[int, ...] = (96, 64, 32)  # decoder widths at strides 8, 4, 2
    head: int = 32  # hidden width of the semantic head (centre and offset heads: half)
    centre_sigma: float = 2.0  # px at the network resolution
    centre_threshold: float = 0.1
    nms_kernel: int = 5
    top_k: int = 64
    min_pixels: int = 6  # instances smaller than this (network resolution) are dropped
    largest_component: bool = True  # keep each instance's connected part that holds its peak (drops stray pixels,
    # and the smaller parts of an object an occluder cuts in two)
    orphan_pixels: int = 24  # left-over foreground components at least this large become instances (0 = never)
    depth_step: float = 0.04  # m: an instance is cut where neighbouring pixels' depths jump by more (0 = never)
    vote_radius: float = 0.0  # px: pixels voting farther from their peak leave its instance (0 = never; calibrated)
    vote_radius_rel: float = 0.7  # ... or farther than this x the instance's radius, when that is more
    vote_spread: float = 0.6  # with vote_radius: left-over foreground needs votes this consistent (x its radius)
    # zoom (two passes, tablesim.learn.views): a coarse pass over the whole frame finds the objects, a fine pass
    # reads their window at up to fine_scale network px per frame px (the plain network reads 640x480 at 0.5)
    zoom: bool = False
    coarse_scale: float = 0.25
    fine_scale: float = 1.0
    fine_pixels: int = 76800  # at most this many network px in the fine pass (the cost of one 320x240 pass)
    view_margin: int = 16  # frame px around the objects' box in the fine pass
    train_scales: tuple[float, float] = (0.25, 1.1)  # the scales a zoom network is trained at (log-uniform)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.channels = tuple(int(c) for c in self.channels)
        self.decoder = tuple(int(c) for c in self.decoder)
        self.train_scales = tuple(float(v) for v in self.train_scales)
        if len(self.train_scales) != 2 or not 0 < self.train_scales[0] <= self.train_scales[1]:
            raise ConfigError(f"expected train_scales (low, high) with 0 < low <= high, found {self.train_scales}")
        if self.zoom and not (0 < self.coarse_scale <= self.fine_scale and self.fine_pixels >= 256):
            raise ConfigError(f"expected 0 < coarse_scale <= fine_scale and fine_pixels >= 256 for a zoom network, "
                              f"found {self.coarse_scale}, {self.fine_scale}, {self.fine_pixels}")
        if self.num_classes < 1 or len(self.channels) != 4 or len(self.decoder) != 3:
            raise ConfigError(f"expected >= 1 class, 4 encoder and 3 decoder widths, found {self.num_classes}, "
                              f"{self.channels}, {self.decoder}")
        if self.width < 32 or self.height < 32 or self.width % 16 or self.height % 8:
            raise ConfigError(f"expected a resolution >= 32x32 with width divisible by 16 and height by 8, "
                              f"found {self.width}x{self.height}")
        if self.nms_kernel < 1 or self.nms_kernel % 2 == 0:
            raise ConfigError(f"expected an odd NMS kernel, found {self.nms_kernel}")
        if min(self.vote_radius, self.vote_radius_rel, self.vote_spread) < 0:
            raise ConfigError(f"expected vote_radius, vote_radius_rel and vote_spread >= 0, found {self.vote_radius}, "
                              f"{self.vote_radius_rel}, {self.vote_spread}")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["channels"], d["decoder"] = list(self.channels), list(self.decoder)
        d["train_scales"] = list(self.train_scales)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        known = {k: v for k, v in d.items() if k in cls.__dataclass_fields__}
        return cls(**known)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"320x240"`` -> (320, 240)."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError as exc:
        raise ConfigError(f"expected a resolution WIDTHxHEIGHT such as 320x240, found {text!r}") from exc
    return w, h


# ------------------------------------------------------------------------------------------------ network


class SepConv(nn.Module):
    """Depthwise 3x3 (stride, dilation) + BN + ReLU, then pointwise 1x1 + BN (+ ReLU)."""

    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1, act: bool = True):
        super().__init__()
        self.dw = nn.Conv2d(cin, cin, 3, stride, padding=dilation, dilation=dilation, groups=cin, bias=False)
        self.bn1 = nn.BatchNorm2d(cin)
        self.pw = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.act = act

    def forward(self, x):
        x = F.relu(self.bn1(self.dw(x)), inplace=True)
        x = self.bn2(self.pw(x))
        return F.relu(x, inplace=True) if self.act else x


class ResBlock(nn.Module):
    """Two separable convolutions with an identity shortcut."""

    def __init__(self, c: int, dilation: int = 1):
        super().__init__()
        self.a = SepConv(c, c, dilation=dilation)
        self.b = SepConv(c, c, dilation=dilation, act=False)

    def forward(self, x):
        return F.relu(x + self.b(self.a(x)), inplace=True)


class Down(nn.Sequential):
    def __init__(self, cin: int, cout: int, blocks: int, dilations=None):
        dil = dilations or [1] * blocks
        super().__init__(SepConv(cin, cout, stride=2), *[ResBlock(cout, d) for d in dil])


class Up(nn.Module):
    """Upsample x2, concatenate the skip, fuse with a 1x1 projection and a separable block."""

    def __init__(self, cin: int, cskip: int, cout: int, light: bool = False):
        super().__init__()
        self.proj = nn.Sequential(nn.Conv2d(cin + cskip, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(True))
        self.block = SepConv(cout, cout) if light else ResBlock(cout)

    def forward(self, x, skip):
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.block(self.proj(torch.cat([x, skip], 1)))


class Head(nn.Sequential):
    def __init__(self, cin: int, mid: int, cout: int):
        super().__init__(SepConv(cin, mid), nn.Conv2d(mid, cout, 1))


class PanopticNet(nn.Module):
    """RGB-D encoder-decoder with semantic, centre and offset heads; see the module docstring."""

    OFFSET_SCALE = 8.0  # the offset head predicts offsets / 8 px, which keeps its outputs near unit scale

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        c1, c2, c3, c4 = config.channels
        self.stem = nn.Sequential(nn.Conv2d(IN_CHANNELS, c1, 3, 2, 1, bias=False), nn.BatchNorm2d(c1),
                                  nn.ReLU(True), SepConv(c1, c1))  # 1/2
        self.enc2 = Down(c1, c2, 1)  # 1/4
        self.enc3 = Down(c2, c3, 2)  # 1/8
        self.enc4 = Down(c3, c4, 3, dilations=[1, 2, 4])  # 1/16, wide context for shapes
        d3, d2, d1 = config.decoder
        self.up3 = Up(c4, c3, d3)
        self.up2 = Up(d3, c2, d2)
        self.up1 = Up(d2, c1, d1, light=True)  # 1/2: the costliest resolution, kept thin
        self.semantic = Head(d1, config.head, config.num_classes + 1)
        self.centre = Head(d1, config.head // 2, 1)
        self.offset = Head(d1, config.head // 2, 2)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        size = x.shape[-2:]
        s1 = self.stem(x)
        s2 = self.enc2(s1)
        s3 = self.enc3(s2)
        s4 = self.enc4(s3)
        y = self.up1(self.up2(self.up3(s4, s3), s2), s1)

        def up(t):
            return F.interpolate(t, size=size, mode="bilinear", align_corners=False)

        return {"semantic": up(self.semantic(y)), "centre": up(self.centre(y)),
                "offset": up(self.offset(y)) * self.OFFSET_SCALE}


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# ------------------------------------------------------------------------------------------------ input


def prepare_input(rgb: np.ndarray, depth: np.ndarray, intrinsics=None) -> np.ndarray:
    """(H, W, 3) uint8 rgb and (H, W) float32 depth in m (0 = missing) -> (7, H, W) float32 network input;
    ``intrinsics`` the (fx, fy, cx, cy) px of this (resized) image (:func:`feature_intrinsics`; default the
    feature camera's)."""
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or depth.shape != rgb.shape[:2]:
        raise ConfigError(f"expected (H, W, 3) rgb and (H, W) depth, found {rgb.shape} and {depth.shape}")
    out = np.empty((IN_CHANNELS,) + depth.shape, np.float32)
    out[:3] = (rgb.transpose(2, 0, 1).astype(np.float32) / 255.0 - RGB_MEAN) / RGB_STD
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, 0.0).astype(np.float32)
    out[3] = np.where(valid, (z - DEPTH_MEAN) / DEPTH_STD, 0.0)
    out[4] = valid
    out[5:] = surface_slopes(z, valid, None if intrinsics is None else intrinsics[:2])
    return out


@torch.no_grad()
def image_heads(net: nn.Module, rgb: np.ndarray, depth: np.ndarray, device="cpu", intrinsics=None):
    """One image at the network resolution through ``net`` -> the inputs of :func:`group_instances` on the CPU:
    (sem_prob (K+1, h, w) softmax, centre (h, w), offset (2, h, w)); ``intrinsics`` as for :func:`prepare_input`."""
    out = net(torch.from_numpy(prepare_input(rgb, depth, intrinsics))[None].to(device))
    return torch.softmax(out["semantic"][0], 0).cpu(), out["centre"][0, 0].cpu(), out["offset"][0].cpu()


def feature_focal(height: int, width: int, camera: CameraConfig = FEATURE_CAMERA) -> float:
    """Focal length (px) of ``camera`` resized to ``height`` x ``width`` px: the ``f`` of the features."""
    return camera.scaled(width, height).fy


def feature_intrinsics(height: int, width: int, intrinsics=None) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) px of the features of an image resized to ``height`` x ``width`` px: ``intrinsics`` (a
    :class:`tablesim.geometry.CameraIntrinsics` of the full-size frame, or None) resized with the pixel-centre
    convention; None gives the feature camera's (:data:`FEATURE_CAMERA`, centred)."""
    if intrinsics is None:
        f = feature_focal(height, width)
        return f, f, (width - 1) / 2.0, (height - 1) / 2.0
    sx, sy = width / intrinsics.width, height / intrinsics.height
    return (float(intrinsics.fx * sx), float(intrinsics.fy * sy), float((intrinsics.cx + 0.5) * sx - 0.5),
            float((intrinsics.cy + 0.5) * sy - 0.5))


def surface_slopes(z: np.ndarray, valid: np.ndarray, f=None) -> np.ndarray:
    """(2, H, W) dz/dx and dz/dy: central depth differences over the metres one pixel spans at that depth
    (``z / fx`` across, ``z / fy`` down; ``f`` one focal length or ``(fx, fy)`` px, default
    ``feature_focal(H, W)``), clipped to +-``SLOPE_CLIP``; 0 where a neighbour has no depth."""
    if f is None:
        f = feature_focal(*z.shape)
    fx, fy = (f, f) if np.isscalar(f) else (float(f[0]), float(f[1]))
    out = np.zeros((2,) + z.shape, np.float32)
    reach = np.maximum(z, 1e-3) * 2.0  # metres between the two neighbours: reach / f
    span_x = reach / fx
    span_y = span_x if fy == fx else reach / fy
    ok_x = valid[:, 2:] & valid[:, :-2] & valid[:, 1:-1]
    ok_y = valid[2:] & valid[:-2] & valid[1:-1]
    out[0, :, 1:-1] = np.where(ok_x, (z[:, 2:] - z[:, :-2]) / span_x[:, 1:-1], 0.0)
    out[1, 1:-1] = np.where(ok_y, (z[2:] - z[:-2]) / span_y[1:-1], 0.0)
    return np.clip(out, -SLOPE_CLIP, SLOPE_CLIP)


# ------------------------------------------------------------------------------------------------ grouping


@dataclass(frozen=True, eq=False)
class Instance:
    """One grouped instance at the network resolution: mask (h, w) bool, semantic index (1..K), score, and the
    height of its centre peak (the score without the class confidence)."""

    mask: np.ndarray
    class_index: int
    score: float
    peak: float = 1.0


def find_centres(centre: torch.Tensor, threshold: float, kernel: int, top_k: int) -> torch.Tensor:
    """(h, w) heatmap -> (N, 2) long (row, col) peaks: local maxima over ``kernel`` (odd) above ``threshold``."""

    # the max over each kernel x kernel window (a grey-level dilation: torch's max_pool2d with a large kernel
    # costs ~20 ms per frame on the CPU, this well under 1)
    pooled = torch.from_numpy(cv2.dilate(np.ascontiguousarray(centre.numpy(), np.float32),
                                         np.ones((kernel, kernel), np.uint8)))
    keep = (centre == pooled) & (centre > threshold)
    ys, xs = torch.nonzero(keep, as_tuple=True)
    if len(ys) > top_k:
        order = torch.argsort(centre[ys, xs], descending=True)[:top_k]
        ys, xs = ys[order], xs[order]
    return torch.stack([ys, xs], 1)


def largest_component(mask: np.ndarray, at: tuple[int, int] | None = None) -> np.ndarray:
    """(h, w) bool -> its 8-connected component that holds pixel ``at`` (row, col), or its largest one when
    ``at`` is None or outside the mask: stray pixels whose offsets pointed at this centre from elsewhere would
    otherwise stretch the instance's box and size, and may even outnumber a small object's own pixels."""

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    if at is not None and labels[at] > 0:
        return labels == labels[at]
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def depth_continuous_part(mask: np.ndarray, depth: np.ndarray, step: float,
                          at: tuple[int, int] | None = None) -> np.ndarray:
    """(h, w) bool mask -> its part that is one surface: the 4-connected component, joining neighbours whose
    depths (m; 0 = missing, joins anything) differ by less than ``step``, that holds pixel ``at`` (the largest one
    when ``at`` is None or outside). One object's visible surface runs on; where the mask crosses a jump in depth
    it has grown onto another thing -- the gripper holding it, the object in front of it."""

    ys, xs = np.nonzero(mask)
    if len(ys) < 2:
        return mask
    y0, x0 = ys.min(), xs.min()
    m = mask[y0:ys.max() + 1, x0:xs.max() + 1]
    z = np.asarray(depth[y0:ys.max() + 1, x0:xs.max() + 1], np.float64)
    index = np.full(m.shape, -1, np.int64)
    index[m] = np.arange(int(m.sum()))
    rows, cols = [], []
    for a, b in ((np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :])):
        za, zb = z[a], z[b]
        join = m[a] & m[b] & ((za <= 0) | (zb <= 0) | (np.abs(za - zb) < step))
        rows.append(index[a][join])
        cols.append(index[b][join])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    n = int(m.sum())
    count, labels = connected_components(coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False)
    if count == 1:
        return mask
    inside = at is not None and mask[at]
    keep = labels[index[at[0] - y0, at[1] - x0]] if inside else int(np.argmax(np.bincount(labels)))
    out = np.zeros_like(mask)
    out[ys, xs] = labels[index[ys - y0, xs - x0]] == keep
    return out


def votes_agree(votes: np.ndarray, spread: float) -> bool:
    """(N, 2) votes (row, col) of one region's N pixels -> whether they agree on one centre: their median
    distance from their median is at most ``spread`` x the region's radius sqrt(N / pi)."""
    if len(votes) == 0:
        return False
    d = np.linalg.norm(votes - np.median(votes, 0), axis=1)
    return float(np.median(d)) <= spread * np.sqrt(len(votes) / np.pi)


def leftover_components(rest: np.ndarray, min_pixels: int) -> list[np.ndarray]:
    """(h, w) bool foreground no instance holds -> its 8-connected components of at least ``min_pixels``."""

    if min_pixels <= 0 or int(rest.sum()) < min_pixels:
        return []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(rest.astype(np.uint8), connectivity=8)
    return [labels == k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= min_pixels]


@torch.no_grad()
def group_instances(sem_prob: torch.Tensor, centre: torch.Tensor, offset: torch.Tensor, config: ModelConfig,
                    threshold: float | None = None, depth: np.ndarray | None = None) -> list[Instance]:
    """One image's heads -> instances (see the module docstring).

    ``sem_prob`` (K+1, h, w) class probabilities (softmax of the logits, or a one-hot target), ``centre`` (h, w),
    ``offset`` (2, h, w) (dy, dx) px; with the image's ``depth`` (h, w) m, each instance also keeps only its
    :func:`depth_continuous_part` (``config.depth_step``). Instances are ordered by descending score.
    """
    thr = config.centre_threshold if threshold is None else threshold
    h, w = centre.shape
    # foreground where the background is less likely than not; its class the likeliest object class. (An argmax
    # over background and K classes drops objects whose probability is split among similar classes.)
    sem = sem_prob[1:].max(0).indices + 1  # (torch's argmax over the first dim is ten times slower)
    fg = sem_prob[0] < 0.5
    peaks = find_centres(centre, thr, config.nms_kernel, config.top_k)
    if not bool(fg.any()):
        return []
    ys, xs = torch.nonzero(fg, as_tuple=True)
    out = []
    target = torch.stack([ys.float() + offset[0, ys, xs], xs.float() + offset[1, ys, xs]], 1)  # (P, 2) votes
    if len(peaks):
        dist, assign = torch.cdist(target, peaks.float()).min(1)  # (P,) each pixel's nearest peak to its vote
    else:
        dist, assign = torch.zeros(0), torch.zeros(0, dtype=torch.long)
    counts = torch.bincount(assign, minlength=len(peaks))
    peak_val = centre[peaks[:, 0], peaks[:, 1]]
    taken = np.zeros((h, w), bool)
    for j in range(len(peaks)):
        if int(counts[j]) < config.min_pixels:
            continue
        sel = assign == j
        if config.vote_radius > 0:  # pixels voting for another centre (a touching object's) leave
            radius = max(config.vote_radius, config.vote_radius_rel * float(np.sqrt(int(counts[j]) / np.pi)))
            sel &= dist <= radius
        mask = np.zeros((h, w), bool)
        mask[ys[sel].numpy(), xs[sel].numpy()] = True
        at = (int(peaks[j, 0]), int(peaks[j, 1]))
        if depth is not None and config.depth_step > 0:
            mask = depth_continuous_part(mask, depth, config.depth_step, at)
        if config.largest_component:
            mask = largest_component(mask, at)
        taken |= mask
        out.append(_instance(mask, sem, sem_prob, float(peak_val[j])))
    votes = None
    if config.vote_radius > 0:
        votes = np.zeros((h, w, 2), np.float32)
        votes[ys.numpy(), xs.numpy()] = target.numpy()
    for mask in leftover_components(fg.numpy() & ~taken, config.orphan_pixels):
        if votes is None or votes_agree(votes[mask], config.vote_spread):
            out.append(_instance(mask, sem, sem_prob, float(centre.numpy()[mask].max())))
    out.sort(key=lambda i: -i.score)
    return out


def _instance(mask: np.ndarray, sem: torch.Tensor, sem_prob: torch.Tensor, peak: float) -> Instance:
    """An instance of ``mask``: the majority class of ``sem`` inside, score peak x that class' mean probability."""
    m = torch.from_numpy(mask)
    cls = int(torch.bincount(sem[m], minlength=sem_prob.shape[0]).argmax())
    peak = float(np.clip(peak, 0.0, 1.0))
    return Instance(mask, cls, peak * float(sem_prob[cls][m].mean()), peak)
