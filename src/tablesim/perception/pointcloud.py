"""Point clouds from masked depth: back-projection, statistical outlier removal, voxel downsampling, normals.

All functions take and return float64 (n, 3) arrays in metres (camera frame unless said otherwise) and never
raise on small inputs: too few points simply come back unchanged (or empty).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from tablesim.errors import ConfigError
from tablesim.geometry import backproject


def mask_points(depth: np.ndarray, K: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Camera-frame points (n, 3) of the pixels in ``mask`` with a depth measurement (depth > 0)."""
    depth = np.asarray(depth)
    mask = np.asarray(mask)
    if depth.ndim != 2 or mask.shape != depth.shape:
        raise ConfigError(f"expected an (H, W) depth and a mask of the same shape, found {depth.shape}, {mask.shape}")
    return backproject(depth, K, mask.astype(bool, copy=False))


def remove_statistical_outliers(points: np.ndarray, k: int = 8, ratio: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Drop points whose mean distance to their ``k`` nearest neighbours exceeds ``mean + ratio * std`` of that
    statistic over the cloud (open3d's ``remove_statistical_outlier``). Returns ``(kept points, keep mask)``."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n <= k + 1:
        return points, np.ones(n, bool)
    d, _ = cKDTree(points).query(points, k=k + 1)
    mean_d = d[:, 1:].mean(axis=1)
    keep = mean_d <= mean_d.mean() + ratio * mean_d.std()
    return points[keep], keep


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel of edge ``voxel`` (m): the mean of the points in it (deterministic order)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0 or voxel <= 0:
        return points
    keys = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, points)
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
