"""Segmenters: ``segmenter(rgb, depth, camera) -> list[Detection]``.

- ``GroundTruthSegmenter``: the renderer's exact visible masks (the oracle upper bound); it is given the
  sample's ground truth through ``truth=`` (it ``needs_truth``).
- ``DegradedSegmenter``: ground-truth masks eroded by a few pixels with a noisy boundary (seeded), imitating a
  low-resolution mask head such as Mask R-CNN's 28x28 one; the edge-refinement stage is measured with it.
"""

from __future__ import annotations

import cv2
import numpy as np

from tablesim.errors import ConfigError
from tablesim.perception.types import Detection


class GroundTruthSegmenter:
    """Exact visible masks of every instance with at least ``min_pixels`` visible pixels, score 1."""

    needs_truth = True

    def __init__(self, min_pixels: int = 1):
        self.min_pixels = min_pixels

    def __call__(self, rgb, depth, camera, truth=None, rng=None) -> list[Detection]:
        if truth is None:
            raise ConfigError("the ground-truth segmenter needs the sample's ground truth (truth=...)")
        return [Detection(g.label, g.category_id, 1.0, g.mask_visib.copy())
                for g in truth if g.mask_visib.sum() >= self.min_pixels]


class DegradedSegmenter:
    """Ground truth eroded by ``erode_px`` with a boundary that wanders by up to ``noise_px`` (seeded by the
    ``rng`` passed per call); both are pixels at 640 px image width and scale with the image width. Instances
    left with fewer than ``min_pixels`` are dropped."""

    needs_truth = True

    def __init__(self, erode_px: float = 3.0, noise_px: float = 2.0, min_pixels: int = 5):
        if erode_px < 0 or noise_px < 0:
            raise ConfigError(f"expected non-negative erosion and noise, found {erode_px}, {noise_px}")
        self.erode_px, self.noise_px, self.min_pixels = erode_px, noise_px, min_pixels

    def degrade(self, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(H, W) bool -> eroded mask with a noisy boundary."""
        m = mask.astype(np.uint8)
        dist = cv2.distanceTransform(m, cv2.DIST_L2, 3)  # distance to the background, px
        H, W = mask.shape
        scale = W / 640.0
        coarse = rng.uniform(-1.0, 1.0, size=(max(2, H // 8), max(2, W // 8))).astype(np.float32)
        field = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
        return dist > scale * (self.erode_px + self.noise_px * field)

    def __call__(self, rgb, depth, camera, truth=None, rng=None) -> list[Detection]:
        if truth is None:
            raise ConfigError("the degraded segmenter needs the sample's ground truth (truth=...)")
        rng = rng if rng is not None else np.random.default_rng(0)
        out = []
        for g in truth:
            m = self.degrade(g.mask_visib, rng)
            if m.sum() >= self.min_pixels:
                out.append(Detection(g.label, g.category_id, 1.0, m))
        return out


SEGMENTERS = {"gt": GroundTruthSegmenter, "degraded": DegradedSegmenter}
PLANNED = {"color": "issue 6 (colour baseline)", "learned": "issue 6 (learned RGB-D network)"}


def make_segmenter(name: str):
    if name in SEGMENTERS:
        return SEGMENTERS[name]()
    if name in PLANNED:
        raise ConfigError(f"segmenter {name!r} is not available yet ({PLANNED[name]}); use one of: "
                          f"{', '.join(SEGMENTERS)}")
    raise ConfigError(f"unknown segmenter {name!r}; expected one of: {', '.join([*SEGMENTERS, *PLANNED])}")
