"""Segmenters: ``segmenter(rgb, depth, camera) -> list[Detection]``.

- ``GroundTruthSegmenter``: the renderer's exact visible masks (the oracle upper bound); it is given the
  sample's ground truth through ``truth=`` (it ``needs_truth``).
- ``ColorSegmenter``: the thesis' colour-threshold proof of concept, given the scene's hue-to-label map.
- ``DegradedSegmenter``: ground-truth masks eroded by a few pixels with a noisy boundary (seeded), imitating a
  low-resolution mask head such as Mask R-CNN's 28x28 one; the edge-refinement stage is measured with it.
- ``ResultsSegmenter``: another detector's masks, read from a COCO results file (segm RLE or polygons with
  scores and category ids) and served per image (``select(image_id)``), so they go through refine -> pose ->
  track like ours.

The learned segmenter is :mod:`tablesim.perception.learned`; :mod:`tablesim.perception.stages` builds all of them
by name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from tablesim.codecs import check_segmentation, decode_segmentation
from tablesim.errors import ConfigError
from tablesim.io import read_json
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


class ColorSegmenter:
    """The thesis' proof of concept (Sec. 3.3): pixels whose hue lies within ``hue_tol`` degrees of an object's
    known hue (saturation and value above a floor, so shadows and greys are skipped), closed, holes filled,
    the largest blobs kept; K-means on pixel coordinates splits one hue among several instances.

    A baseline, not a real-world method: it needs the scene's hue-to-label map, which it takes from the
    ground truth passed as ``truth`` (each entry's ``hue``, ``label``, ``category_id``).
    """

    needs_truth = True

    def __init__(self, hue_tol: float = 8.0, min_saturation: int = 60, min_value: int = 30, min_pixels: int = 10):
        self.hue_tol, self.min_s, self.min_v, self.min_pixels = hue_tol, min_saturation, min_value, min_pixels

    def hue_mask(self, hsv: np.ndarray, hue: float) -> np.ndarray:
        """(H, W) bool pixels of ``hue`` (degrees) in an OpenCV HSV image (H in 0..179, S and V in 0..255)."""
        d = np.abs(hsv[..., 0].astype(np.float32) * 2.0 - hue) % 360.0
        near = np.minimum(d, 360.0 - d) <= self.hue_tol
        m = near & (hsv[..., 1] >= self.min_s) & (hsv[..., 2] >= self.min_v)
        m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        filled = np.zeros_like(m)
        cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
        return filled.astype(bool)

    def split(self, mask: np.ndarray, k: int, rng: np.random.Generator) -> list[np.ndarray]:
        """Split ``mask`` into ``k`` instances by K-means on pixel coordinates: the most compact of three runs,
        each started by k-means++ drawn from ``rng``."""
        v, u = np.nonzero(mask)
        if k <= 1 or len(u) < k:
            return [mask]
        pts = np.column_stack([u, v]).astype(np.float32)
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.1)
        best = None
        for _ in range(3):
            start = _kmeans_pp_labels(pts, k, rng)
            compactness, labels, _ = cv2.kmeans(pts, k, start, criteria, 1, cv2.KMEANS_USE_INITIAL_LABELS)
            if best is None or compactness < best[0]:
                best = (compactness, labels)
        labels = best[1]
        out = []
        for j in range(k):
            m = np.zeros_like(mask)
            sel = labels.ravel() == j
            m[v[sel], u[sel]] = True
            out.append(m)
        return out

    def __call__(self, rgb, depth, camera, truth=None, rng=None) -> list[Detection]:
        if truth is None:
            raise ConfigError("the colour segmenter needs the scene's hue-to-label map (truth=...)")
        rng = rng if rng is not None else np.random.default_rng(0)
        hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
        groups: dict[tuple, list] = {}
        for g in truth:
            if g.hue is not None:
                groups.setdefault((round(g.hue, 3), g.label, g.category_id), []).append(g)
        out = []
        for (hue, label, cid), members in groups.items():
            for m in self.split(self.hue_mask(hsv, hue), len(members), rng):
                if m.sum() >= self.min_pixels:
                    out.append(Detection(label, cid, 1.0, m))
        return out


class ResultsSegmenter:
    """Another detector's COCO results (``[{"image_id", "category_id", "segmentation", "score"}, ...]``: segm as
    compressed or uncompressed RLE or polygons) served as detections, matched to images by COCO image id.

    ``results`` is the list or the path of its JSON file; ``images`` maps the split's image ids to their (H, W);
    ``categories`` maps category ids to class names; ``other_images`` (optional) maps the image ids of the
    dataset's other splits to their split's name, so that a results file of another split is named as such.
    Results scoring under ``score_threshold`` are dropped. Every result is checked when the segmenter is made
    (its image, category, score and segmentation, which must decode to the image's size), so bad input fails
    before any work, with a ConfigError naming ``results[k]``.

    ``select(image_id)`` chooses the image the next calls serve (the evaluation harness selects each sample's);
    a call gives that image's detections (file order, masks decoded per call), whatever frame it is given, so the
    frame must show the scene of the selected image. ``needs_truth`` is False: it never reads the ground truth.
    """

    needs_truth = False

    def __init__(self, results, images: Mapping[int, tuple[int, int]], categories: Mapping[int, str],
                 score_threshold: float = 0.0, other_images: Mapping[int, str] | None = None):
        if isinstance(score_threshold, bool) or not isinstance(score_threshold, (int, float)) \
                or not math.isfinite(score_threshold):
            raise ConfigError(f"expected the score threshold as a finite number, found {score_threshold!r}")
        self.source = str(results) if isinstance(results, (str, Path)) else "the results"
        if isinstance(results, (str, Path)):
            results = read_json(results, ConfigError)
        if not isinstance(results, list):
            raise ConfigError(f"expected {self.source} as a COCO results list [{{image_id, category_id, "
                              f"segmentation, score}}, ...], found {type(results).__name__}")
        self.images, self.categories = dict(images), dict(categories)
        self.score_threshold = float(score_threshold)
        self.by_image: dict[int, list[dict]] = {i: [] for i in self.images}
        other = dict(other_images or {})
        for k, r in enumerate(results):
            self._check(k, r, other)
            if r["score"] >= self.score_threshold:
                self.by_image[r["image_id"]].append(r)
        self.n_results, self.n_kept = len(results), sum(len(v) for v in self.by_image.values())
        self.image_id: int | None = None

    def _check(self, k: int, r, other: dict) -> None:
        where = f"results[{k}] of {self.source}"
        if not isinstance(r, Mapping):
            raise ConfigError(f"expected {where} as a dict, found {type(r).__name__}")
        missing = [key for key in ("image_id", "category_id", "segmentation", "score") if key not in r]
        if missing:
            raise ConfigError(f"expected {where} to have image_id, category_id, segmentation and score, found it "
                              f"without {missing}")
        image_id, cid, score = r["image_id"], r["category_id"], r["score"]
        for key, v in (("image_id", image_id), ("category_id", cid)):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"expected {where}'s {key} as an integer, found {v!r}")
        if image_id not in self.images:
            if image_id in other:
                raise ConfigError(f"expected {where} to name an image of this split, found image_id {image_id!r} of "
                                  f"split {other[image_id]!r}: are these results of another split?")
            raise ConfigError(f"expected {where} to name an image of this split (ids {min(self.images)}.."
                              f"{max(self.images)}), found image_id {image_id!r}")
        if cid not in self.categories:
            raise ConfigError(f"expected {where} to name a category in {sorted(self.categories)}, found "
                              f"category_id {cid!r}")
        if isinstance(score, bool) or not isinstance(score, (int, float)) or not math.isfinite(score):
            raise ConfigError(f"expected {where}'s score as a finite number, found {score!r}")
        check_segmentation(r["segmentation"], *self.images[image_id], f"{where}'s segmentation")

    def select(self, image_id: int) -> ResultsSegmenter:
        """Serve image ``image_id``'s results from now on (a ConfigError for an image the split lacks)."""
        if image_id not in self.images:
            raise ConfigError(f"expected an image id of the results' split, found {image_id!r}")
        self.image_id = image_id
        return self

    def __call__(self, rgb, depth, camera, truth=None, rng=None) -> list[Detection]:
        if self.image_id is None:
            raise ConfigError("the results segmenter serves one image's results at a time: call "
                              "select(image_id) first")
        h, w = self.images[self.image_id]
        if depth is not None and tuple(np.shape(depth)) != (h, w):
            raise ConfigError(f"expected a frame of image {self.image_id}'s size {h}x{w}, found depth of shape "
                              f"{np.shape(depth)}")
        return [Detection(self.categories[r["category_id"]], int(r["category_id"]), float(r["score"]),
                          decode_segmentation(r["segmentation"], h, w).astype(bool))
                for r in self.by_image[self.image_id]]


def _kmeans_pp_labels(pts: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """(N, 1) int32 label of each of the (N, 2) points: its nearest of ``k`` k-means++ centres drawn from ``rng``
    (the first uniformly, each next with probability proportional to the squared distance to the nearest one)."""
    p = pts.astype(np.float64)
    centres = [p[rng.integers(len(p))]]
    d2 = ((p - centres[0]) ** 2).sum(1)
    for _ in range(1, k):
        total = d2.sum()
        i = rng.choice(len(p), p=d2 / total) if total > 0 else rng.integers(len(p))
        centres.append(p[i])
        d2 = np.minimum(d2, ((p - p[i]) ** 2).sum(1))
    dist = ((p[:, None, :] - np.asarray(centres)[None]) ** 2).sum(2)
    return dist.argmin(1).astype(np.int32).reshape(-1, 1)
