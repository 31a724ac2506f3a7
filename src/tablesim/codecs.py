"""Image codecs shared by every writer and reader: COCO and BOP run-length encodings, mask PNGs, 16-bit depth PNGs.

Each format is encoded and decoded here, once, so a writer and the readers (the dataset reader, the checker, the
evaluation) cannot drift apart.

- Masks are (H, W) bool. Mask PNGs are 8-bit, 255 inside, 0 outside; any non-zero value reads as inside.
- COCO compressed RLE: ``{"size": [H, W], "counts": str}`` (pycocotools); uncompressed RLE and polygons decode too.
- BOP uncompressed RLE: bop_toolkit's ``binary_mask_to_rle`` (column-major runs starting with a background run).
- Depth PNGs are 16-bit with ``value * depth_scale = millimetres`` (0 = no measurement); in code depth is float32
  metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from tablesim.errors import ConfigError
from tablesim.io import read_png, write_png

MM_PER_M = 1000.0


def describe(a: np.ndarray) -> str:
    return f"an array of shape {a.shape} and dtype {a.dtype}"


def as_bool(a: np.ndarray, what: str) -> np.ndarray:
    """``a`` as bool; 0/1 numbers are accepted, anything else raises ConfigError naming ``what``."""
    if a.dtype == bool:
        return a
    if np.issubdtype(a.dtype, np.number):
        if not np.all((a == 0) | (a == 1)):
            raise ConfigError(f"expected {what} as boolean (or 0/1) masks, found values other than 0 and 1")
        return a.astype(bool)
    raise ConfigError(f"expected {what} as boolean (or 0/1) masks, found {describe(a)}")


def as_mask(mask, what: str) -> np.ndarray:
    """(H, W) bool of ``mask`` (bool or 0/1), or ConfigError naming ``what``."""
    a = np.asarray(mask)
    if a.ndim != 2:
        raise ConfigError(f"expected {what} as an (H, W) mask, found {describe(a)}")
    return as_bool(a, what)


def encode_mask(mask) -> dict:
    """COCO compressed RLE of an (H, W) boolean mask: ``{"size": [H, W], "counts": str}`` (JSON-ready)."""
    m = as_mask(mask, "mask")
    rle = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode("ascii")}


def decode_segmentation(segm, h: int, w: int) -> np.ndarray:
    """(h, w) uint8 mask of a COCO ``segmentation`` (polygons, uncompressed or compressed RLE): what
    ``COCO.annToMask`` gives, for files pycocotools did not load."""
    if isinstance(segm, list):
        rle = mask_utils.merge(mask_utils.frPyObjects(segm, h, w))
    elif isinstance(segm.get("counts"), list):
        rle = mask_utils.frPyObjects(segm, h, w)
    else:
        rle = segm
    return mask_utils.decode(rle)


def uncompressed_rle(mask: np.ndarray) -> dict:
    """bop_toolkit's ``binary_mask_to_rle``: column-major run lengths starting with a background run."""
    flat = np.asarray(mask, dtype=bool).ravel(order="F")
    counts = [] if flat.size == 0 or not flat[0] else [0]
    if flat.size:
        change = np.flatnonzero(np.concatenate(([True], flat[:-1] != flat[1:], [True])))
        counts.extend(int(v) for v in np.diff(change))
    return {"counts": counts, "size": [int(s) for s in mask.shape]}


def write_mask_png(path: str | Path, mask: np.ndarray) -> Path:
    """Write an (H, W) bool mask as an 8-bit PNG (255 inside)."""
    return write_png(path, np.asarray(mask, dtype=bool))


def read_mask_png(path: str | Path) -> np.ndarray:
    """(H, W) bool mask of an 8-bit mask PNG (non-zero = inside)."""
    return read_png(path, "gray") > 0


def depth_to_png(depth_m: np.ndarray, depth_scale: float) -> np.ndarray:
    """(H, W) float32 metres -> uint16 PNG values with ``value * depth_scale = mm`` (0 stays 0)."""
    units = np.round(depth_m.astype(np.float64) * MM_PER_M / depth_scale)
    return np.clip(units, 0, np.iinfo(np.uint16).max).astype(np.uint16)


def png_to_depth_mm(values: np.ndarray, depth_scale: float) -> np.ndarray:
    """uint16 depth PNG values -> (H, W) float32 millimetres (``value * depth_scale``)."""
    return values.astype(np.float32) * np.float32(depth_scale)


def png_to_depth(values: np.ndarray, depth_scale: float) -> np.ndarray:
    """uint16 depth PNG values -> (H, W) float32 metres."""
    return png_to_depth_mm(values, depth_scale) * (1.0 / MM_PER_M)


def write_depth_png(path: str | Path, depth_m: np.ndarray, depth_scale: float) -> Path:
    """Write (H, W) float32 metres as a 16-bit depth PNG with ``value * depth_scale = mm``."""
    return write_png(path, depth_to_png(depth_m, depth_scale))


def read_depth_png(path: str | Path, depth_scale: float) -> np.ndarray:
    """(H, W) float32 metres of a 16-bit depth PNG (``value * depth_scale = mm``; 0 = no measurement)."""
    return png_to_depth(read_png(path, expect="depth"), depth_scale)


def compressed_rle_counts(counts: str | bytes) -> list[int]:
    """The run lengths of a COCO compressed RLE string (pycocotools' ``rleFrString``: 6-bit characters from
    ``'0'``, 5 value bits each, runs after the second stored as the difference to the run two before). A
    ConfigError names a character outside the alphabet or a string that ends inside a number; pycocotools itself
    would read such a string past its end."""
    s = counts.encode("ascii", "replace") if isinstance(counts, str) else bytes(counts)
    out: list[int] = []
    p = 0
    while p < len(s):
        x, k, more = 0, 0, True
        while more:
            if p >= len(s):
                raise ConfigError(f"expected a COCO compressed RLE string, found one that ends inside a run length "
                                  f"({s[:40]!r})")
            c = s[p] - 48
            if not 0 <= c < 64:
                raise ConfigError(f"expected a COCO compressed RLE string of characters '0'..'o', found "
                                  f"{chr(s[p])!r} at {p}")
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p, k = p + 1, k + 1
            if not more and c & 0x10:
                x -= 1 << (5 * k)  # sign extension
        if len(out) > 2:
            x += out[-2]
        out.append(x)
    return out


def check_segmentation(segm, h: int, w: int, what: str) -> None:
    """Raise a ConfigError naming ``what`` unless ``segm`` is a COCO segmentation of an (h, w) image that
    :func:`decode_segmentation` decodes correctly: compressed RLE (``size`` [h, w], run lengths >= 0 summing
    to h * w), uncompressed RLE (the same, ``counts`` a list of ints) or polygons (lists of >= 3 (x, y) pairs
    of finite numbers)."""
    if isinstance(segm, list):
        for poly in segm:
            ok = isinstance(poly, list) and len(poly) >= 6 and len(poly) % 2 == 0
            ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in poly)
            if not ok:
                raise ConfigError(f"expected {what} as polygons [[x1, y1, x2, y2, x3, y3, ...], ...], found "
                                  f"{poly!r:.80}")
        if not segm:
            raise ConfigError(f"expected {what} as at least one polygon, found []")
        return
    if not isinstance(segm, dict) or "counts" not in segm or "size" not in segm:
        raise ConfigError(f"expected {what} as COCO RLE {{'size': [H, W], 'counts': ...}} or polygons, found "
                          f"{segm!r:.80}")
    if list(segm["size"]) != [h, w]:
        raise ConfigError(f"expected {what} of size [{h}, {w}] (the image's), found {segm['size']!r}")
    counts = segm["counts"]
    if isinstance(counts, list):
        if not all(isinstance(c, int) and not isinstance(c, bool) for c in counts):
            raise ConfigError(f"expected {what}'s uncompressed RLE counts as integers, found {counts!r:.80}")
    elif isinstance(counts, (str, bytes)):
        counts = compressed_rle_counts(counts)
    else:
        raise ConfigError(f"expected {what}'s RLE counts as a string or a list of integers, found "
                          f"{type(counts).__name__}")
    if any(c < 0 for c in counts) or sum(counts) != h * w:
        raise ConfigError(f"expected {what}'s run lengths to be >= 0 and cover the {h}x{w} = {h * w} pixels, found "
                          f"{len(counts)} runs summing to {sum(counts)} (min {min(counts, default=0)})")
