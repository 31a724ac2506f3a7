"""Point clouds from masked depth: back-projection, statistical outlier removal, voxel downsampling, normals.

The statistical outlier removal comes twice: over any cloud with a KD-tree (:func:`remove_statistical_outliers`),
and over a mask's depth pixels with each point's neighbours looked for in its pixel window
(:func:`mask_points_without_outliers`, what the mesh pose uses: the same points kept but for a few at depth edges,
in about half the time).

All functions take and return float64 (n, 3) arrays in metres (camera frame unless said otherwise) and never
raise on small inputs: too few points simply come back unchanged (or empty).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics
from tablesim.geometry import backproject as pinhole_backproject
from tablesim.lens import backproject, undistort_normalized


def mask_points(depth: np.ndarray, K: np.ndarray, mask: np.ndarray, dist=()) -> np.ndarray:
    """Camera-frame points (n, 3) of the pixels in ``mask`` with a depth measurement (depth > 0); ``dist`` the
    lens's OpenCV coefficients (each pixel's ray undistorted, ``tablesim.lens``; ``()``: a pinhole camera)."""
    depth = np.asarray(depth)
    mask = np.asarray(mask)
    if depth.ndim != 2 or mask.shape != depth.shape:
        raise ConfigError(f"expected an (H, W) depth and a mask of the same shape, found {depth.shape}, {mask.shape}")
    mask = mask.astype(bool, copy=False)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return np.zeros((0, 3))
    r0, c0 = int(rows[0]), int(cols[0])
    if dist:  # the same pixels in the same (row-major) order, each through the lens
        H, W = depth.shape
        return backproject(depth, CameraIntrinsics.from_K(K, W, H, tuple(dist)), mask)
    Kc = np.array(K, dtype=np.float64, copy=True)
    Kc[0, 2] -= c0  # the same pixels, in the same order, from the mask's bounding box only
    Kc[1, 2] -= r0
    return pinhole_backproject(depth[r0:rows[-1] + 1, c0:cols[-1] + 1], Kc, mask[r0:rows[-1] + 1, c0:cols[-1] + 1])


def remove_statistical_outliers(points: np.ndarray, k: int = 8, ratio: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Drop points whose mean distance to their ``k`` nearest neighbours exceeds ``mean + ratio * std`` of that
    statistic over the cloud (open3d's ``remove_statistical_outlier``). Returns ``(kept points, keep mask)``."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n <= k + 1:
        return points, np.ones(n, bool)
    d, _ = cKDTree(points, balanced_tree=False, compact_nodes=False).query(points, k=k + 1)
    mean_d = d[:, 1:].mean(axis=1)
    keep = mean_d <= mean_d.mean() + ratio * mean_d.std()
    return points[keep], keep


def mask_points_without_outliers(depth: np.ndarray, K: np.ndarray, mask: np.ndarray, k: int = 8, ratio: float = 2.0,
                                 radius: int = 2, dist=()) -> np.ndarray:
    """:func:`mask_points` then :func:`remove_statistical_outliers`, with each point's ``k`` nearest neighbours
    looked for among the masked points of its (2 radius + 1)^2 pixel window instead of a KD-tree over the cloud.

    On a depth image a point's nearest 3D neighbours are its image neighbours (a surface's neighbouring points
    project to neighbouring pixels, points of other surfaces are far in depth), so the kept points are the same
    but for a few at depth edges, in a fraction of the time; a point with fewer than ``k`` neighbours in its
    window is an outlier. Returns the kept points (n, 3) in :func:`mask_points`' (row-major) order; ``dist`` as
    there."""
    depth = np.asarray(depth)
    mask = np.asarray(mask, dtype=bool)
    if depth.ndim != 2 or mask.shape != depth.shape:
        raise ConfigError(f"expected an (H, W) depth and a mask of the same shape, found {depth.shape}, {mask.shape}")
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return np.zeros((0, 3))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    z = depth[r0:r1, c0:c1].astype(np.float64)
    valid = mask[r0:r1, c0:c1] & (z > 0)
    v, u = np.nonzero(valid)
    zz = z[v, u]
    if dist:
        xy = undistort_normalized(CameraIntrinsics.from_K(K, c1, r1, tuple(dist)),
                                  np.stack([u + c0, v + r0], axis=1).astype(np.float64))
        pts = np.stack([xy[:, 0] * zz, xy[:, 1] * zz, zz], axis=1)
    else:
        pts = np.stack([(u + c0 - K[0, 2]) * zz / K[0, 0], (v + r0 - K[1, 2]) * zz / K[1, 1], zz], axis=1)
    n = len(pts)
    if n <= k + 1:
        return pts
    h, w = valid.shape
    grid = np.full((3, h + 2 * radius, w + 2 * radius), np.inf, dtype=np.float32)
    grid[:, v + radius, u + radius] = pts.T
    centre = grid[:, radius:radius + h, radius:radius + w]
    d2 = np.empty(((2 * radius + 1) ** 2 - 1, h, w), dtype=np.float32)
    j = 0
    with np.errstate(invalid="ignore"):  # inf - inf where neither pixel has a point: no neighbour (nan -> inf)
        for dv in range(2 * radius + 1):
            for du in range(2 * radius + 1):
                if (dv, du) != (radius, radius):
                    diff = grid[:, dv:dv + h, du:du + w] - centre
                    d2[j] = np.einsum("kij,kij->ij", diff, diff)
                    j += 1
    d = np.sqrt(np.nan_to_num(d2[:, v, u].T, nan=np.inf, posinf=np.inf))  # (n, window - 1) distances, inf: none
    mean_d = np.partition(d, k - 1, axis=1)[:, :k].mean(axis=1, dtype=np.float64)
    ok = np.isfinite(mean_d)
    if ok.sum() <= 1:
        return pts
    keep = ok & (mean_d <= mean_d[ok].mean() + ratio * mean_d[ok].std())
    return pts[keep]


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel of edge ``voxel`` (m): the mean of the points in it (deterministic order)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0 or voxel <= 0:
        return points
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    # one int64 per voxel in the same lexicographic (x, y, z) order as np.unique(keys, axis=0), but much faster
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack([np.bincount(inverse, points[:, c], len(counts)) for c in range(3)], axis=1)  # add.at is slow
    return sums / counts[:, None]


def downsample_to(points: np.ndarray, target: int, size_hint: float) -> np.ndarray:
    """About ``target`` points: voxel downsampling with an edge chosen from ``size_hint`` (m, the object's
    diameter) and the cloud's size, then an even stride if still too many."""
    n = len(points)
    if n <= target:
        return points
    # a visible surface patch of a convex object is roughly diameter^2 / 2; aim for target voxels on it
    voxel = size_hint * np.sqrt(0.5 / target)
    out = voxel_downsample(points, voxel)
    for _ in range(3):
        if len(out) >= 0.6 * target:
            break
        voxel *= 0.7
        out = voxel_downsample(points, voxel)
    if len(out) > target:
        out = out[np.linspace(0, len(out) - 1, target).round().astype(int)]
    return out


def estimate_normals(points: np.ndarray, k: int = 12, viewpoint: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (n, 3) by PCA over the ``k`` nearest neighbours, oriented towards ``viewpoint`` (default
    the camera centre, the origin). Fewer than 3 points give zero normals."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n < 3:
        return np.zeros((n, 3))
    k = min(k, n)
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    view = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
    flip = np.einsum("ni,ni->n", normals, view - points) < 0
    normals[flip] *= -1.0
    return normals


def _box_sums(a: np.ndarray, r: int) -> np.ndarray:
    """Sum of ``a`` over the (2r+1)^2 window around every pixel (zero outside the array)."""

    return cv2.boxFilter(a, -1, (2 * r + 1, 2 * r + 1), normalize=False, borderType=cv2.BORDER_CONSTANT)


def _crop(depth: np.ndarray, mask: np.ndarray, pad: int):
    """The views of ``depth`` and ``mask`` on the mask's bounding box grown by ``pad`` pixels (clipped)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return depth[:0, :0], mask[:0, :0]
    r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, depth.shape[0])
    c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, depth.shape[1])
    return depth[r0:r1, c0:c1], mask[r0:r1, c0:c1]


def depth_noise_level(depth: np.ndarray, mask: np.ndarray) -> float:
    """A robust estimate (m) of the per-pixel depth noise std inside ``mask`` (pixels with depth > 0): the MAD of
    the second differences ``z_i - (z_{i-1} + z_{i+1}) / 2`` along rows and columns (a smooth surface's are ~0),
    divided by sqrt(3/2). Spatially correlated noise (blurred) reads lower than its true std. 0 when too few."""
    z, m = _crop(np.asarray(depth), np.asarray(mask, dtype=bool), 0)
    z = z.astype(np.float64)
    m = m & (z > 0)
    d = []
    for zz, mm in ((z, m), (z.T, m.T)):
        ok = mm[:, 1:-1] & mm[:, :-2] & mm[:, 2:]
        d.append((zz[:, 1:-1] - 0.5 * (zz[:, :-2] + zz[:, 2:]))[ok])
    d = np.concatenate(d)
    if len(d) < 20:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(1.5))


def smooth_masked_depth(depth: np.ndarray, mask: np.ndarray, radius: int) -> np.ndarray:
    """The depth inside ``mask`` (pixels with depth > 0) replaced by a local linear fit ``z ~ a + b du + c dv``
    over the masked pixels of the (2 radius + 1)^2 window around each (a first-order Savitzky-Golay filter that
    only averages pixels of the mask, so planes stay planes up to the mask's edges). Returns a full-size float64
    copy of the depth with only the masked pixels changed."""
    z = np.asarray(depth, dtype=np.float64)
    m = np.asarray(mask, dtype=bool) & (z > 0)
    out = z.copy()
    if radius <= 0 or m.sum() < 3:
        return out
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    r0, r1 = max(rows[0] - radius, 0), min(rows[-1] + radius + 1, z.shape[0])
    c0, c1 = max(cols[0] - radius, 0), min(cols[-1] + radius + 1, z.shape[1])
    zz, mm = z[r0:r1, c0:c1], m[r0:r1, c0:c1].astype(np.float64)
    v, u = np.mgrid[0:r1 - r0, 0:c1 - c0].astype(np.float64)
    zc = zz[mm > 0].mean()
    zm = (zz - zc) * mm
    chans = np.stack([mm, u * mm, v * mm, u * u * mm, v * v * mm, u * v * mm, zm, u * zm, v * zm], axis=-1)
    sel = mm > 0
    S = _box_sums(chans, radius)[sel]  # (n, 9) window sums at the masked pixels
    n, Su, Sv, Suu, Svv, Suv, sz, Suz, Svz = S.T
    uc, vc = u[sel], v[sel]
    # moments about the pixel itself (du = u - uc), then the intercept of the 3x3 normal equations by Cramer
    su, sv = Su - uc * n, Sv - vc * n
    ridge = 1e-6 * n * (radius + 1) ** 2  # keeps one-pixel-wide strips solvable (slope 0 across them)
    suu = Suu - 2 * uc * Su + uc * uc * n + ridge
    svv = Svv - 2 * vc * Sv + vc * vc * n + ridge
    suv = Suv - uc * Sv - vc * Su + uc * vc * n
    suz, svz = Suz - uc * sz, Svz - vc * sz
    c00, c01, c02 = suu * svv - suv * suv, suv * sv - su * svv, su * suv - suu * sv
    det = n * c00 + su * c01 + sv * c02
    a = (sz * c00 + suz * c01 + svz * c02) / np.where(np.abs(det) > 1e-30, det, 1e-30)
    region = out[r0:r1, c0:c1]
    region[sel] = a + zc
    return out
