"""Views: which window of a full-size frame the segmentation network reads, and at which scale.

A :class:`View` is an integer window ``(x0, y0, w, h)`` of the full-size frame (frame px; it may reach past the
frame's edges, where it reads zeros: black rgb, depth 0 = missing) resized to ``(out_w, out_h)`` network px:
rgb by area (shrinking) or bilinear (growing), depth and instance maps by nearest neighbour. Its scale is
``out_w / w`` network px per frame px.

- :func:`frame_view`: the whole frame at the network resolution (the plain segmenter: 640x480 read at 320x240,
  scale 0.5; the bytes of ``resize_sample``).
- :func:`fit_view`: the window around a box (the objects one coarse pass found) at a scale up to ``scale``,
  with at most ``max_pixels`` network pixels: the zoom segmenter's second pass (the table's objects at 1:1).
- :func:`fixed_view`: the same window at a fixed ``(out_w, out_h)`` (batched validation and classifier frames).
- :func:`random_view`: a window at a random scale near the objects (training the zoom network).

Frame px and network px both use the pixel-centre convention: network pixel ``u`` covers frame
``x0 + (u + 0.5) * w / out_w - 0.5``, which is what :func:`tablesim.learn.model.feature_intrinsics` assumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics
from tablesim.learn.model import feature_intrinsics

MULTIPLE = 16  # the network's input sides are multiples of its deepest stride


def resize_sample(rgb: np.ndarray, depth: np.ndarray, inst: np.ndarray, width: int, height: int):
    """Resize rgb (area / linear), depth and the instance map (nearest) to (height, width)."""
    if rgb.shape[:2] == (height, width):
        return rgb, depth, inst
    interp = cv2.INTER_AREA if rgb.shape[1] > width else cv2.INTER_LINEAR
    rgb = cv2.resize(rgb, (width, height), interpolation=interp)
    depth = cv2.resize(depth, (width, height), interpolation=cv2.INTER_NEAREST)
    inst = cv2.resize(inst, (width, height), interpolation=cv2.INTER_NEAREST)
    return rgb, depth, inst


@dataclass(frozen=True)
class View:
    """Window ``(x0, y0, w, h)`` of the frame (frame px, integers) read at ``(out_w, out_h)`` network px."""

    x0: int
    y0: int
    w: int
    h: int
    out_w: int
    out_h: int

    def __post_init__(self):
        if min(self.w, self.h, self.out_w, self.out_h) < 1:
            raise ConfigError(f"expected a view of positive size, found window {self.w}x{self.h} read at "
                              f"{self.out_w}x{self.out_h}")

    @property
    def scale(self) -> float:
        """Network px per frame px (horizontal)."""
        return self.out_w / self.w

    def _overlap(self, height: int, width: int):
        """(window slices, frame slices) of the part of the window inside a height x width frame (None: none)."""
        ax, ay = max(0, self.x0), max(0, self.y0)
        bx, by = min(width, self.x0 + self.w), min(height, self.y0 + self.h)
        if ax >= bx or ay >= by:
            return None
        return (np.s_[ay - self.y0:by - self.y0, ax - self.x0:bx - self.x0], np.s_[ay:by, ax:bx])

    def crop(self, image: np.ndarray) -> np.ndarray:
        """The window of ``image`` (H, W[, C]) at frame resolution, zeros where it lies outside the frame."""
        H, W = image.shape[:2]
        if (self.x0, self.y0, self.w, self.h) == (0, 0, W, H):
            return image
        out = np.zeros((self.h, self.w) + image.shape[2:], image.dtype)
        if (part := self._overlap(H, W)) is not None:
            out[part[0]] = image[part[1]]
        return out

    def read(self, rgb: np.ndarray, depth: np.ndarray, inst: np.ndarray | None = None):
        """(rgb, depth, inst) of the frame -> the same at the view's network resolution (``inst`` None: zeros)."""
        if inst is None:
            inst = np.zeros(depth.shape, np.uint16)
        crops = [np.ascontiguousarray(self.crop(a)) for a in (rgb, depth, inst)]
        return resize_sample(*crops, self.out_w, self.out_h)

    def intrinsics(self, intrinsics):
        """The (fx, fy, cx, cy) network px of this view of a frame of ``intrinsics`` (a CameraIntrinsics of the
        full-size frame; None: the feature camera's at the frame size ``w`` x ``h``, i.e. a whole-frame view)."""
        if intrinsics is None:
            return feature_intrinsics(self.out_h, self.out_w, None)
        window = CameraIntrinsics(self.w, self.h, intrinsics.fx, intrinsics.fy, intrinsics.cx - self.x0,
                                  intrinsics.cy - self.y0, intrinsics.dist)
        return feature_intrinsics(self.out_h, self.out_w, window)

    def paste(self, mask: np.ndarray, height: int, width: int) -> np.ndarray:
        """An (out_h, out_w) mask (bool or [0, 1]) -> the (height, width) frame's bool mask (bilinear, > 0.5)."""
        small = np.asarray(mask, np.float32)
        if (self.x0, self.y0, self.w, self.h) == (0, 0, width, height) and small.shape == (height, width):
            return small > 0.5
        big = cv2.resize(small, (self.w, self.h), interpolation=cv2.INTER_LINEAR) > 0.5
        out = np.zeros((height, width), bool)
        if (part := self._overlap(height, width)) is not None:
            out[part[1]] = big[part[0]]
        return out


def frame_view(width: int, height: int, out_w: int, out_h: int) -> View:
    """The whole ``width`` x ``height`` frame read at ``out_w`` x ``out_h``."""
    return View(0, 0, int(width), int(height), int(out_w), int(out_h))


def box_of(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) (exclusive ends) of a bool mask's pixels; None when it has none."""
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return None
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def _place(centre: float, size: int, limit: int) -> int:
    """The window start of ``size`` px centred on ``centre``, moved inside [0, limit) when it fits."""
    start = int(round(centre - size / 2))
    return int(np.clip(start, 0, limit - size)) if size <= limit else int(round((limit - size) / 2))


def _window(box, width: int, height: int, out_w: int, out_h: int, scale: float) -> View:
    bx0, by0, bx1, by1 = box
    w, h = max(1, int(round(out_w / scale))), max(1, int(round(out_h / scale)))
    return View(_place((bx0 + bx1) / 2, w, width), _place((by0 + by1) / 2, h, height), w, h, out_w, out_h)


def fit_view(box, width: int, height: int, scale: float, max_pixels: int, margin: int = 0) -> View:
    """The window around ``box`` (x0, y0, x1, y1 frame px) grown by ``margin`` px on each side, read at
    ``scale`` network px per frame px, or smaller so that it has at most ``max_pixels`` network pixels; its
    sides rounded up to multiples of 16 (the window grows to match, staying inside the frame where it fits)."""
    bw, bh = box[2] - box[0] + 2 * margin, box[3] - box[1] + 2 * margin
    def sides(s: float) -> tuple[int, int]:
        return tuple(max(MULTIPLE, MULTIPLE * math.ceil(n * s / MULTIPLE)) for n in (bw, bh))

    s = min(float(scale), math.sqrt(max_pixels / max(1, bw * bh)))
    out_w, out_h = sides(s)
    while out_w * out_h > max_pixels and max(out_w, out_h) > MULTIPLE:  # the rounding up may pass the budget
        s *= 0.97
        out_w, out_h = sides(s)
    return _window(box, width, height, out_w, out_h, s)


def fixed_view(box, width: int, height: int, out_w: int, out_h: int, scale: float, margin: int = 0) -> View:
    """The window around ``box`` read at exactly ``out_w`` x ``out_h``: at ``scale``, or smaller so that the
    box (grown by ``margin``) fits."""
    bw, bh = box[2] - box[0] + 2 * margin, box[3] - box[1] + 2 * margin
    s = min(float(scale), out_w / max(1, bw), out_h / max(1, bh))
    return _window(box, width, height, out_w, out_h, s)


def random_view(rng: np.random.Generator, box, width: int, height: int, out_w: int, out_h: int,
                scales: tuple[float, float]) -> View:
    """A window read at ``out_w`` x ``out_h`` at a log-uniform scale in ``scales``, centred on a point drawn in
    ``box`` (the objects; None: the frame) and moved by up to a quarter of its size."""
    s = float(np.exp(rng.uniform(math.log(scales[0]), math.log(scales[1]))))
    x0, y0, x1, y1 = box if box is not None else (0, 0, width, height)
    w, h = max(1, int(round(out_w / s))), max(1, int(round(out_h / s)))
    cx = rng.uniform(x0, x1) + rng.uniform(-0.25, 0.25) * w
    cy = rng.uniform(y0, y1) + rng.uniform(-0.25, 0.25) * h
    return View(_place(cx, w, width), _place(cy, h, height), w, h, out_w, out_h)
