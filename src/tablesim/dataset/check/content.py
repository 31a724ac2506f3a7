"""Checks of what an image shows against its ground truth: the stored depth under each visible mask against the
depth of the posed model (a point-splat z-buffer of the model's surface, no renderer), and the mean hue of the
rgb under each visible mask against the annotation's hue. They catch a black or wrong rgb, a constant or wrong
depth and rgb or depth PNGs swapped between images, which every other check passes.

Cost per GT: about ``SURFACE_POINTS`` posed and projected points and at most ``MAX_PIXELS`` compared pixels."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tablesim import lens
from tablesim.dataset.check.report import Problems
from tablesim.geometry import CameraIntrinsics, hue_distance
from tablesim.sensors import DEPTH_NOISE_MODELS, depth_noise_sigma

SURFACE_POINTS = 4000  # area-weighted samples of each model's surface, model frame
MAX_PIXELS = 2000  # compared pixels per GT at most (an even subset)
MIN_PIXELS = 40  # fewer comparable pixels: too few to judge (a sparse splat of a small object is noisy)
DEPTH_TOL_MM = 30.0  # |median(stored - model)| allowed without noise (pixel discretization, edges, splat gaps)
DEPTH_TOL_SIGMAS = 1.0  # plus this many of the noise model's axial std at the pose's z
HUE_TOL_DEG = 20.0  # |circular mean hue - annotation hue| allowed (hues of one image are >= 36 deg apart)
MIN_SATURATION, MIN_VALUE = 60, 30  # of 255: a pixel darker or greyer than this has no hue (the colour segmenter's)
MIN_COLOURED_FRACTION = 0.5  # of the visible pixels, at least this many must have a hue


@dataclass(frozen=True)
class Surface:
    """Points on a model's surface (N, 3) mm with their outward unit normals (N, 3) (None: unknown, no culling)."""

    pts: np.ndarray
    normals: np.ndarray | None


def sample_surface(pts: np.ndarray, faces: np.ndarray | None, count: int = SURFACE_POINTS) -> Surface:
    """``count`` area-weighted points (mm) of the triangle mesh (``pts`` (n, 3), ``faces`` (m, 3)), with the face
    normals turned outward; the vertices themselves when there are no faces. Deterministic."""
    if faces is None or len(faces) == 0:
        return Surface(np.asarray(pts, np.float64), None)
    tri = np.asarray(pts, np.float64)[np.asarray(faces, np.int64)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1)
    ok = area > 0
    if not ok.any():
        return Surface(np.asarray(pts, np.float64), None)
    tri, cross, area = tri[ok], cross[ok], area[ok]
    normals = cross / area[:, None]
    if float(((tri.mean(1) - tri.mean((0, 1))) * cross).sum()) < 0:  # faces wound inward
        normals = -normals
    rng = np.random.default_rng(0)
    k = rng.choice(len(tri), count, p=area / area.sum())
    a, b = rng.random((2, count, 1))
    flip = (a + b) > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    p = tri[k, 0] + a * (tri[k, 1] - tri[k, 0]) + b * (tri[k, 2] - tri[k, 0])
    return Surface(p, normals[k])


def image_points(P: np.ndarray, K: np.ndarray, dist, shape) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (n, 2) of camera-frame points ``P`` (n, 3) with z > 0 through camera ``K`` (3, 3) and the
    lens coefficients ``dist`` (``()``: a pinhole; ``tablesim.lens.project``, OpenCV's ``projectPoints``), and
    (n,) bool: which of them the lens can see at all (``lens.in_view``; all for a pinhole)."""
    if not dist:
        return (P @ np.asarray(K, np.float64).T)[:, :2] / P[:, 2:3], np.ones(len(P), bool)
    intr = CameraIntrinsics.from_K(K, shape[1], shape[0], tuple(dist))
    return lens.project(intr, P), lens.in_view(intr, P)


def model_depth(surface: Surface, K: np.ndarray, R: np.ndarray, t: np.ndarray, shape, dist=()) -> tuple:
    """The posed model's depth where its points land: (pixel rows, pixel cols, z in mm) of the nearest camera-
    facing surface point per pixel, for ``R`` (3, 3), ``t`` (3,) mm, camera ``K`` (3, 3) with lens ``dist``,
    image ``shape`` (H, W)."""
    H, W = shape
    P = surface.pts @ R.T + t
    keep = P[:, 2] > 1e-6
    if surface.normals is not None:
        keep &= ((surface.normals @ R.T) * P).sum(1) < 0  # facing the camera
    P = P[keep]
    uv, seen = image_points(P, K, dist, shape)
    uv = np.rint(uv)
    inside = seen & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    uv, z = uv[inside].astype(np.int64), P[inside, 2]
    idx = uv[:, 1] * W + uv[:, 0]
    order = np.lexsort((z, idx))  # by pixel, nearest first
    idx, z = idx[order], z[order]
    first = np.ones(len(idx), bool)
    first[1:] = idx[1:] != idx[:-1]  # the nearest point of each pixel
    return idx[first] // W, idx[first] % W, z[first]


def noise_sigma_mm(noise: str | None, z_mm: float) -> float:
    """The axial std (mm) the dataset's depth noise model adds at ``z_mm``; the largest model's when unknown."""
    models = [noise] if noise in DEPTH_NOISE_MODELS else [m for m in DEPTH_NOISE_MODELS if m != "none"]
    return max(float(depth_noise_sigma(m, z_mm / 1000.0)) for m in models) * 1000.0


def even_subset(n: int, cap: int = MAX_PIXELS) -> np.ndarray:
    """Indices of at most ``cap`` of ``n`` items, evenly spread (deterministic, distinct)."""
    if n <= cap:
        return np.arange(n)
    return np.floor(np.arange(cap) * (n / cap)).astype(np.int64)


def box_slices(mask: np.ndarray) -> tuple[slice, slice]:
    """Row and column slices of the (H, W) bool ``mask``'s box grown by 1 px (the whole image when empty)."""
    x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
    if w == 0:
        return slice(None), slice(None)
    return slice(max(y - 1, 0), y + h + 1), slice(max(x - 1, 0), x + w + 1)


def inner(mask: np.ndarray) -> np.ndarray:
    """The (H, W) bool mask eroded by 1 px (edges mix surfaces and noise models jitter them); the mask itself
    when erosion leaves fewer than ``MIN_PIXELS``."""
    core = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return core if int(core.sum()) >= MIN_PIXELS else mask


def check_model_depth(problems: Problems, depth_rel: str, where: str, surface: Surface, K, R, t, visib,
                      depth_mm: np.ndarray, noise: str | None, mask_rel: str, dist=()) -> None:
    """The stored depth (H, W) mm under the visible mask ``visib`` against the posed model's depth: the median
    of stored - model over the compared pixels within ``DEPTH_TOL_MM`` + the noise model's std at the pose's z."""
    rows, cols, z = model_depth(surface, K, R, t, visib.shape, dist)
    core = np.zeros_like(visib)
    rs, cs = box_slices(visib)
    core[rs, cs] = inner(visib[rs, cs])
    sel = core[rows, cols] & (depth_mm[rows, cols] > 0)
    if int(sel.sum()) < MIN_PIXELS:
        return
    pick = even_subset(int(sel.sum()))
    diff = depth_mm[rows[sel][pick], cols[sel][pick]] - z[sel][pick]
    med = float(np.median(diff))
    tol = DEPTH_TOL_MM + DEPTH_TOL_SIGMAS * noise_sigma_mm(noise, float(t[2]))
    if abs(med) > tol:
        problems.add(depth_rel, f"{where}: expected the depth under {mask_rel} to agree with the posed model of "
                                f"scene_gt.json (median of stored - model within {tol:.0f} mm over {len(pick)} px), "
                                f"found {med:+.1f} mm")


def mean_hue(rgb: np.ndarray, mask: np.ndarray) -> tuple[float | None, float]:
    """The circular mean hue (degrees, 0..360) of the (H, W, 3) uint8 rgb pixels under the (H, W) bool ``mask``
    that have a hue (saturation and value above the floors), and the fraction of the mask's pixels that do;
    (None, 0.0) when none does."""
    px = rgb[mask]
    px = px[even_subset(len(px))]
    hsv = cv2.cvtColor(px.reshape(-1, 1, 3), cv2.COLOR_RGB2HSV_FULL).reshape(-1, 3).astype(np.float64)
    coloured = (hsv[:, 1] >= MIN_SATURATION) & (hsv[:, 2] >= MIN_VALUE)
    frac = float(coloured.mean()) if len(px) else 0.0
    if not coloured.any():
        return None, frac
    ang = hsv[coloured, 0] * (2.0 * np.pi / 256.0)
    return float(np.degrees(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) % 360.0), frac


def check_hue(problems: Problems, rgb_rel: str, where: str, rgb: np.ndarray, visib: np.ndarray, hue: float,
              mask_rel: str, hue_from: str) -> None:
    """The mean hue of ``rgb`` under the visible mask ``visib`` within ``HUE_TOL_DEG`` of ``hue`` (degrees, from
    ``hue_from``), with most of the mask's pixels coloured."""
    rs, cs = box_slices(visib)
    mask = inner(visib[rs, cs])
    if int(mask.sum()) < MIN_PIXELS:
        return
    found, frac = mean_hue(rgb[rs, cs], mask)
    want = f"{where}: expected a mean hue of {hue:.1f} deg ({hue_from}, within {HUE_TOL_DEG:.0f} deg) under {mask_rel}"
    if found is None or frac < MIN_COLOURED_FRACTION:
        problems.add(rgb_rel, f"{want} with >= {MIN_COLOURED_FRACTION:.0%} of its pixels coloured (saturation >= "
                              f"{MIN_SATURATION}, value >= {MIN_VALUE}), found {frac:.0%} coloured"
                              + (f" (mean hue {found:.1f} deg)" if found is not None else " (a black or grey image?)"))
    elif float(hue_distance(found, hue)) > HUE_TOL_DEG:
        problems.add(rgb_rel, f"{want}, found {found:.1f} deg")
