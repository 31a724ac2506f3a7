"""Operations on organised point clouds (one 3D point per pixel), vectorised with numpy and integral images.

Used by the edge refinement (``refine.py``); nothing here knows about detections. Conventions: a cloud is an
(H, W, 3) float32 array of camera-frame points in metres (OpenCV frame), with a (H, W) bool ``valid`` array
(depth > 0); pixel neighbourhoods stand in for radius searches, scaled by depth (a sphere of radius r at depth
z covers about ``r * f / z`` pixels).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from tablesim import lens
from tablesim.geometry import CameraIntrinsics, dist_coefficients

#: The four "forward" neighbour offsets (dv, du) of the 8-neighbourhood; each unordered pair once.
FORWARD_8 = ((0, 1), (1, -1), (1, 0), (1, 1))


def organised_cloud(depth: np.ndarray, K: np.ndarray, dist=()) -> np.ndarray:
    """(H, W, 3) float32 camera-frame points in metres of a planar z-depth image (H, W) in metres (pixels without
    depth give z = 0). ``dist``: the lens's OpenCV coefficients ``(k1, k2, p1, p2, k3)``: each pixel's ray is then
    undistorted (``lens.lens_maps(...).rays``, cached per camera); none: K's pinhole rays."""
    H, W = depth.shape
    out = np.empty((H, W, 3), dtype=np.float32)
    z = depth.astype(np.float32, copy=False)
    if dist_coefficients(dist):
        rays = lens.lens_maps(CameraIntrinsics.from_K(K, W, H, dist)).rays
        np.multiply(rays[..., 0].astype(np.float32), z, out=out[..., 0])
        np.multiply(rays[..., 1].astype(np.float32), z, out=out[..., 1])
        out[..., 2] = z
        return out
    u = ((np.arange(W) - K[0, 2]) / K[0, 0]).astype(np.float32)
    v = ((np.arange(H) - K[1, 2]) / K[1, 1]).astype(np.float32)
    np.multiply(u[None, :], z, out=out[..., 0])
    np.multiply(v[:, None], z, out=out[..., 1])
    out[..., 2] = z
    return out


def integral(channels: np.ndarray) -> np.ndarray:
    """Integral image (H+1, W+1, C) float64 of an (H, W, C) array, with a zero first row and column."""
    return cv2.integral(np.ascontiguousarray(channels, dtype=np.float32), sdepth=cv2.CV_64F).reshape(
        channels.shape[0] + 1, channels.shape[1] + 1, channels.shape[2])


def box_sums(ii: np.ndarray, v: np.ndarray, u: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Sums (n, C) over the square windows [v-k, v+k] x [u-k, u+k] (clipped to the image) of the integral
    image ``ii`` (H+1, W+1, C); ``v``, ``u``, ``k`` are (n,) int arrays (a half-size per pixel)."""
    H, W = ii.shape[0] - 1, ii.shape[1] - 1
    v0, v1 = np.clip(v - k, 0, H), np.clip(v + k + 1, 0, H)
    u0, u1 = np.clip(u - k, 0, W), np.clip(u + k + 1, 0, W)
    return ii[v1, u1] - ii[v0, u1] - ii[v1, u0] + ii[v0, u0]


def smallest_eigenvectors(cov: np.ndarray) -> np.ndarray:
    """Unit eigenvectors (n, 3) of the smallest eigenvalue of symmetric 3x3 matrices given as (n, 6)
    ``(xx, xy, xz, yy, yz, zz)``: closed-form eigenvalue (Smith 1961), eigenvector as the largest cross
    product of two rows of ``A - lambda I``. Isotropic or degenerate matrices give (0, 0, 0)."""
    a00, a01, a02, a11, a12, a22 = (cov[:, i] for i in range(6))
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    c00, c11, c22, c01, c02, c12 = b00 / safe, b11 / safe, b22 / safe, a01 / safe, a02 / safe, a12 / safe
    r = 0.5 * (c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02) + c02 * (c01 * c12 - c11 * c02))
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)  # the smallest eigenvalue
    r0 = np.stack([a00 - lam, a01, a02], axis=1)
    r1 = np.stack([a01, a11 - lam, a12], axis=1)
    r2 = np.stack([a02, a12, a22 - lam], axis=1)
    cands = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)  # (n, 3, 3)
    norms = np.linalg.norm(cands, axis=2)
    best = np.argmax(norms, axis=1)
    idx = np.arange(len(cov))
    vec, nrm = cands[idx, best], norms[idx, best]
    ok = (nrm > 0) & (p > 0)
    out = np.zeros_like(vec)
    out[ok] = vec[ok] / nrm[ok, None]
    return out


def moment_channels(P: np.ndarray, use: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(H, W, 10) float32 per-pixel moments (1, x, y, z, xx, xy, xz, yy, yz, zz) of the points in ``use``, taken
    relative to ``origin`` (3,) for numerical conditioning; pixels outside ``use`` contribute zeros."""
    H, W = use.shape
    out = np.empty((H, W, 10), dtype=np.float32)
    w = use.astype(np.float32)
    out[..., 0] = w
    for c in range(3):
        np.multiply(P[..., c] - np.float32(origin[c]), w, out=out[..., 1 + c])
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    for k, (a, b) in enumerate(pairs):
        np.multiply(out[..., 1 + a], out[..., 1 + b], out=out[..., 4 + k])
    return out


def window_normals(ii: np.ndarray, v: np.ndarray, u: np.ndarray, k: np.ndarray, points: np.ndarray,
                   min_points: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """PCA normals (n, 3) at pixels (v, u) over windows of half-size k from the moments' integral image
    ``ii``, oriented towards the camera (the origin): ``n . p <= 0`` for the pixel's own point ``points``
    (n, 3). Returns (normals, ok) where ``ok`` is False for windows with fewer than ``min_points`` points."""
    s = box_sums(ii, v, u, k)
    n = s[:, 0]
    ok = n >= min_points
    safe = np.where(ok, n, 1.0)
    m = s[:, 1:4] / safe[:, None]
    cov = s[:, 4:10] / safe[:, None]
    cov = cov - np.stack([m[:, 0] * m[:, 0], m[:, 0] * m[:, 1], m[:, 0] * m[:, 2], m[:, 1] * m[:, 1],
                          m[:, 1] * m[:, 2], m[:, 2] * m[:, 2]], axis=1)
    normals = smallest_eigenvectors(cov)
    ok &= np.any(normals != 0, axis=1)
    flip = np.einsum("ij,ij->i", normals, points) > 0
    normals[flip] *= -1.0
    return normals, ok


def grid_edges(P: np.ndarray, nodes: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of the 8-neighbour graph on the pixels in ``nodes`` (H, W) bool whose 3D points are closer than
    ``tolerance`` (m): (i, j, distance) with i, j flat pixel indices (each unordered pair once)."""
    H, W = nodes.shape
    flat = np.arange(H * W).reshape(H, W)
    ii, jj, dd = [], [], []
    for dv, du in FORWARD_8:
        a_v, b_v = slice(0, H - dv), slice(dv, H)
        a_u, b_u = (slice(0, W - du), slice(du, W)) if du >= 0 else (slice(-du, W), slice(0, W + du))
        both = nodes[a_v, a_u] & nodes[b_v, b_u]
        if not both.any():
            continue
        d = np.linalg.norm(P[a_v, a_u][both] - P[b_v, b_u][both], axis=1)
        keep = d < tolerance
        ii.append(flat[a_v, a_u][both][keep])
        jj.append(flat[b_v, b_u][both][keep])
        dd.append(d[keep])
    if not ii:
        e = np.zeros(0, dtype=np.int64)
        return e, e, np.zeros(0)
    return np.concatenate(ii), np.concatenate(jj), np.concatenate(dd)


def euclidean_clusters(P: np.ndarray, nodes: np.ndarray, tolerance: float) -> np.ndarray:
    """Euclidean cluster extraction on an organised cloud: connected components of the pixels in ``nodes``
    linked to an 8-neighbour closer than ``tolerance`` in 3D. Returns (H, W) int32 labels, -1 off ``nodes``,
    clusters numbered 0.. in raster order of their first pixel."""
    H, W = nodes.shape
    idx = np.flatnonzero(nodes.ravel())
    labels = np.full(H * W, -1, dtype=np.int32)
    if idx.size == 0:
        return labels.reshape(H, W)
    i, j, _ = grid_edges(P, nodes, tolerance)
    local = np.full(H * W, -1, dtype=np.int64)
    local[idx] = np.arange(idx.size)
    g = coo_matrix((np.ones(i.size, dtype=np.int8), (local[i], local[j])), shape=(idx.size, idx.size)).tocsr()
    _, comp = connected_components(g, directed=False)
    labels[idx] = comp  # scipy numbers components by their first node, which is raster order here
    return labels.reshape(H, W)
