"""Edge refinement: complete a 2D segmenter's masks at object borders from depth (Hoang & Tran, Appl. Sci. 2021).

``DonRefiner(config)(detections, depth, camera) -> detections``; ``refiner.refine(...)`` also returns why and
what it did (:class:`RefineResult`). Steps, on the organised point cloud of the depth image (one point per
pixel, so every result is already at full image resolution -- no voxel downsampling, hence none of the paper's
rough contours):

1. **Workspace and support plane.** Back-project the depth image; fit the table / shelf board with RANSAC
   (seeded; 3-point hypotheses whose normal lies within ``plane_max_tilt_deg`` of world z-up, which the camera
   pose gives in the camera frame); score hypotheses on the pixels around the detections (the board under the
   objects, not the floor), prefer the highest plane among those with at least ``plane_support_ratio`` of the
   best support, refine it by least squares on its inliers. The workspace is the box from ``plane_threshold``
   to ``max_height`` above the plane, within the sensor range and at most ``max_depth`` away.
2. **Difference of Normals.** PCA normals at a small and a large support radius (``radius_small``,
   ``radius_large``), oriented towards the camera, from integral images of the point moments over square
   pixel windows of half-size ``radius * f / z`` (a depth-scaled stand-in for a radius search; windows cross
   depth discontinuities, so edges, creases and curved surfaces all score high). ``DoN = |n_s - n_l| / 2``;
   workspace points with ``DoN >= don_threshold`` are the object region of the paper's DoN segmentation.
3. **Uncovered edges** = that region minus the union of all input masks.
4. **Euclidean cluster extraction** on the uncovered edges (connected components of the organised cloud:
   8-neighbours closer than ``cluster_tolerance`` in 3D), then assignment: every edge point goes to the mask
   nearest to it along the cluster (multi-source Dijkstra over the same 3D neighbour graph, seeded at each
   mask's border pixels), if that geodesic distance is at most ``assign_distance``. The paper grows mask by
   mask in sequence (the first mask takes a cluster shared by two touching objects); the nearest-mask rule is
   its order-independent form and splits a shared cluster between the two. ``assign="cluster"`` gives a whole
   cluster to the mask that most of its points are nearest to, as the paper does. Pixels of any input mask are
   never candidates, so no mask takes pixels another mask already owns.
5. **Smooth contours**: a depth-guided morphological close per object (radius ``close_px`` at 640 px width):
   a pixel the close adds must lie in the workspace, be owned by no other mask, and be within
   ``close_depth_tol`` of the object's mean depth around it.

The result is always a superset of each input mask, disjoint from the other input masks. Bad input (a depth
image of the wrong shape, NaN, a broken camera matrix, masks of another shape) raises ``ConfigError``; no
detections, no valid depth or no plane give the input back unchanged, with ``RefineResult.status`` saying why.

Baselines of the paper's Table 1 (unlabelled instance segmenters, same plane removal and workspace):
:func:`don_segmentation` (DoN alone, clustered) and :func:`euclidean_segmentation` (Euclidean clusters alone).
The paper's Fig. 3 colour baseline: :class:`GrabCutRefiner` (each mask re-cut by ``cv2.grabCut`` from its
eroded / dilated bands; a refiner that takes the rgb image, ``needs_rgb``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from tablesim.depth import check_depth
from tablesim.errors import ConfigError
from tablesim.perception.cloud_ops import (
    euclidean_clusters,
    grid_edges,
    integral,
    moment_channels,
    organised_cloud,
    window_normals,
)
from tablesim.perception.types import Detection

__all__ = ["DonRefiner", "GrabCutConfig", "GrabCutRefiner", "RefineConfig", "RefineResult", "don_segmentation",
           "euclidean_segmentation", "fit_support_plane"]

REFERENCE_WIDTH = 640  # pixel parameters are given at this image width and scale with it
REFERENCE_AREA = 640 * 480


@dataclass(frozen=True)
class RefineConfig:
    """Every parameter of the edge refinement. Lengths in metres, pixel counts at 640x480 (scaled with the
    image). Defaults tuned on generated ``clutter`` and ``thesis`` data (seed 21, train split; see
    docs/benchmarks.md, "Edge refinement")."""

    # workspace crop
    max_depth: float = 3.0  #: m, farther points are ignored (also clipped to the camera's [near, far])
    max_height: float = 0.40  #: m above the support plane: top of the workspace box
    # support plane (RANSAC)
    plane_threshold: float = 0.003  #: m, inlier distance; points lower than this above the plane are table
    #: (0.002 scored 0.3 IoU points more on noise-free depth; raise it to ~3 sigma for noisy depth)
    plane_iterations: int = 200  #: RANSAC hypotheses
    plane_samples: int = 4000  #: points scored per hypothesis (a seeded subsample)
    plane_max_tilt_deg: float = 15.0  #: largest angle between the plane normal and world z-up
    plane_support_ratio: float = 0.5  #: prefer the highest plane with >= this share of the best support
    plane_min_inliers: int = 500  #: at 640x480; fewer inliers means "no plane"
    plane_roi_margin_px: int = 30  #: at 640 px width; plane scored on this ring around the masks (0: all)
    seed: int = 0  #: RANSAC seed (results are deterministic)
    # Difference of Normals
    radius_small: float = 0.006  #: m, support radius of the small-scale normal
    radius_large: float = 0.025  #: m, support radius of the large-scale normal
    max_window_px: int = 25  #: at 640 px width, cap on a window's half-size
    don_threshold: float = 0.02  #: keep points with |n_s - n_l| / 2 >= this
    # Euclidean clusters and assignment
    cluster_tolerance: float = 0.012  #: m, largest 3D step between neighbouring pixels of one cluster
    min_cluster_size: int = 50  #: at 640x480, baselines: smaller clusters are dropped
    max_cluster_size: int = 60000  #: at 640x480, baselines: larger clusters are dropped
    assign_distance: float = 0.05  #: m, largest geodesic 3D distance from a mask to a point it takes
    assign: str = "point"  #: "point" (nearest mask per point) or "cluster" (a whole cluster per mask)
    # smooth contours
    close_px: float = 2.0  #: at 640 px width, radius of the depth-guided close; 0 switches it off
    close_depth_tol: float = 0.015  #: m, largest depth difference to the object's local mean depth

    def __post_init__(self):
        positive = ["max_depth", "max_height", "plane_threshold", "radius_small", "radius_large",
                    "cluster_tolerance", "assign_distance", "close_depth_tol"]
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"expected RefineConfig.{name} > 0, found {value!r}")
        if self.radius_small >= self.radius_large:
            raise ConfigError(f"expected radius_small < radius_large, found {self.radius_small} >= "
                              f"{self.radius_large}")
        if self.plane_threshold >= self.max_height:
            raise ConfigError(f"expected plane_threshold < max_height, found {self.plane_threshold} >= "
                              f"{self.max_height}")
        for name in ["plane_iterations", "plane_samples", "max_window_px"]:
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"expected RefineConfig.{name} >= 1, found {getattr(self, name)!r}")
        if not 0 <= self.don_threshold <= 1:
            raise ConfigError(f"expected don_threshold in [0, 1], found {self.don_threshold}")
        if not 0 < self.plane_support_ratio <= 1:
            raise ConfigError(f"expected plane_support_ratio in (0, 1], found {self.plane_support_ratio}")
        if not 0 < self.plane_max_tilt_deg < 90:
            raise ConfigError(f"expected plane_max_tilt_deg in (0, 90), found {self.plane_max_tilt_deg}")
        if self.min_cluster_size < 1 or self.max_cluster_size < self.min_cluster_size:
            raise ConfigError(f"expected 1 <= min_cluster_size <= max_cluster_size, found "
                              f"{self.min_cluster_size}, {self.max_cluster_size}")
        if self.assign not in ("point", "cluster"):
            raise ConfigError(f"expected assign 'point' or 'cluster', found {self.assign!r}")
        if self.close_px < 0 or self.plane_roi_margin_px < 0 or self.plane_min_inliers < 0:
            raise ConfigError("expected close_px, plane_roi_margin_px and plane_min_inliers >= 0")


@dataclass(frozen=True, eq=False)
class Plane:
    """``n . p + d = 0`` in the camera frame (unit ``n`` pointing up, away from the support); inlier count."""

    normal: np.ndarray = field(repr=False)
    d: float
    inliers: int

    def height(self, P: np.ndarray) -> np.ndarray:
        """Signed height (m) of points ``P`` (..., 3) above the plane (float32)."""
        n = self.normal.astype(np.float32)
        return P[..., 0] * n[0] + P[..., 1] * n[1] + P[..., 2] * n[2] + np.float32(self.d)


@dataclass(frozen=True, eq=False)
class RefineResult:
    """What the refiner did: the detections (refined, or the input unchanged), a ``status`` ("ok",
    "no_detections", "no_depth", "no_plane"; GrabCut: "no_rgb"), per detection the pixels added and a note ("ok",
    "no_valid_depth"; GrabCut: "too_small", "lost": the input kept), the support plane (None for GrabCut), and the
    wall time in seconds."""

    detections: list[Detection]
    status: str
    added: tuple[int, ...] = ()
    notes: tuple[str, ...] = ()
    plane: Plane | None = None
    seconds: float = 0.0


# ----------------------------------------------------------------------------------------------------------------
# input checks


def _check_inputs(depth, camera) -> np.ndarray:
    """``depth`` as (H, W) float32 m (``check_depth``, of the camera's shape when it has ``intrinsics``, within
    its far plane when it has ``far``), after
    checking the camera: a pinhole K whose principal point lies in the image and a rigid T_world_cam."""
    intr = getattr(camera, "intrinsics", None)
    d = check_depth(depth, None if intr is None else (intr.height, intr.width), far=getattr(camera, "far", None))
    K = getattr(camera, "K", None)
    try:
        K = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"expected a camera with a 3x3 matrix K, found {type(camera).__name__}") from None
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ConfigError(f"expected a finite 3x3 camera matrix K, found shape {K.shape}")
    H, W = d.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if fx <= 0 or fy <= 0 or K[0, 1] != 0 or np.any(K[1:, 0] != 0) or K[2, 1] != 0 or K[2, 2] != 1:
        raise ConfigError(f"expected K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, found {K.tolist()}")
    if not (-0.5 <= cx <= W - 0.5 and -0.5 <= cy <= H - 0.5):
        raise ConfigError(f"expected the principal point inside the {W}x{H} depth image, found ({cx}, {cy})")
    T = np.asarray(getattr(camera, "T_world_cam", None), dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ConfigError(f"expected a finite 4x4 camera pose T_world_cam, found shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4:
        raise ConfigError("expected T_world_cam to hold a rotation matrix (R^T R = I)")
    return d


def _check_masks(detections, shape) -> list[np.ndarray]:
    masks = []
    for k, det in enumerate(detections):
        m = getattr(det, "mask", None)
        if not isinstance(m, np.ndarray) or m.shape != shape:
            found = m.shape if isinstance(m, np.ndarray) else type(m).__name__
            raise ConfigError(f"expected detection {k}'s mask of the depth image's shape {shape}, found {found}")
        masks.append(m.astype(bool, copy=False))
    return masks


# ----------------------------------------------------------------------------------------------------------------
# stages


def _up_in_camera(camera) -> np.ndarray:
    """World z-up in the camera frame: the third row of R_world_cam."""
    up = np.asarray(camera.T_world_cam, dtype=np.float64)[2, :3]
    return up / np.linalg.norm(up)


def _scale(W: int, H: int) -> tuple[float, float]:
    return W / REFERENCE_WIDTH, (W * H) / REFERENCE_AREA


def fit_support_plane(P: np.ndarray, usable: np.ndarray, up: np.ndarray, cfg: RefineConfig,
                      roi: tuple[int, int, int, int] | None = None,
                      region: np.ndarray | None = None) -> Plane | None:
    """RANSAC support plane of the organised cloud ``P`` (H, W, 3) over the pixels ``usable`` (only those inside
    ``roi`` = (v0, v1, u0, u1) and ``region`` (H, W) bool, if given): normal within ``plane_max_tilt_deg`` of
    ``up``; the highest plane with at least ``plane_support_ratio`` of the best support wins; least-squares refit
    on its inliers. None if no hypothesis has ``plane_min_inliers`` (scaled) inliers."""
    H, W = usable.shape
    if region is not None:
        usable = usable & region
    if roi is not None:
        v0, v1, u0, u1 = roi
        flat = np.flatnonzero(usable[v0:v1, u0:u1])
        rows, cols = np.divmod(flat, u1 - u0)
        flat = (rows + v0) * W + cols + u0
    else:
        flat = np.flatnonzero(usable)
    min_inliers = max(3, int(round(cfg.plane_min_inliers * _scale(W, H)[1])))
    if flat.size < min_inliers:
        return None
    rng = np.random.default_rng(cfg.seed)
    n_score = min(cfg.plane_samples, flat.size)
    pts = P.reshape(-1, 3)[flat[np.sort(rng.choice(flat.size, n_score, replace=False))]].astype(np.float64)
    tri = pts[rng.integers(0, len(pts), size=(cfg.plane_iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    n = n[ok] / norm[ok, None]
    tri = tri[ok]
    n *= np.where(n @ up >= 0, 1.0, -1.0)[:, None]
    cos_tilt = math.cos(math.radians(cfg.plane_max_tilt_deg))
    ok = (n @ up) >= cos_tilt
    n, tri = n[ok], tri[ok]
    if len(n) == 0:
        return None
    d = -np.einsum("ij,ij->i", n, tri[:, 0])
    counts = (np.abs(pts @ n.T + d) < cfg.plane_threshold).sum(axis=0)
    good = counts >= cfg.plane_support_ratio * counts.max()
    height = -d * (n @ up)  # height of the plane along up (camera at 0)
    best = int(np.flatnonzero(good)[np.argmax(height[good])])
    normal, offset = n[best], d[best]
    for _ in range(2):  # least-squares refits on the (subsampled) inliers
        inl = pts[np.abs(pts @ normal + offset) < cfg.plane_threshold]
        if len(inl) < 3:
            return None
        c = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - c, full_matrices=False)
        cand = vt[2] * (1.0 if vt[2] @ up >= 0 else -1.0)
        if cand @ up < cos_tilt:
            break
        normal, offset = cand, -float(cand @ c)
    share = float((np.abs(pts @ normal + offset) < cfg.plane_threshold).mean())
    count = int(round(share * flat.size))  # inliers among all usable pixels, estimated from the subsample
    if count < min_inliers:
        return None
    return Plane(normal, float(offset), count)


def _roi_of(mask: np.ndarray, margin: int) -> tuple[int, int, int, int] | None:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    H, W = mask.shape
    return (max(0, rows[0] - margin), min(H, rows[-1] + margin + 1), max(0, cols[0] - margin),
            min(W, cols[-1] + margin + 1))


class _DepthCloud:
    """One depth image as an organised cloud with its valid pixels, support plane and workspace above it: the
    per-image state shared by the refiner and the baselines."""

    def __init__(self, depth: np.ndarray, camera, cfg: RefineConfig, roi_mask: np.ndarray | None = None):
        self.cfg = cfg
        H, W = depth.shape
        self.shape = (H, W)
        self.sw, self.sa = _scale(W, H)
        self.K = np.asarray(camera.K, dtype=np.float64)
        self.f = 0.5 * (self.K[0, 0] + self.K[1, 1])
        near = float(getattr(camera, "near", 0.0) or 0.0)
        far = min(float(getattr(camera, "far", np.inf) or np.inf), cfg.max_depth)
        self.depth = depth
        self.valid = (depth > 0) & (depth >= near) & (depth <= far)
        self.P = organised_cloud(depth, self.K, getattr(getattr(camera, "intrinsics", None), "dist", ()))
        self.plane = None
        self.work = None
        if not self.valid.any():
            return
        roi = region = None
        if roi_mask is not None and cfg.plane_roi_margin_px > 0:
            # score the plane on the ring of pixels around the detections: the board they stand on
            m = max(1, int(round(cfg.plane_roi_margin_px * self.sw)))
            roi = _roi_of(roi_mask, m)
            v0, v1, u0, u1 = roi
            region = np.zeros(self.shape, dtype=bool)
            kernel = np.ones((2 * m + 1, 2 * m + 1), np.uint8)
            region[v0:v1, u0:u1] = cv2.dilate(roi_mask[v0:v1, u0:u1].astype(np.uint8), kernel).astype(bool)
            region[v0:v1, u0:u1] &= ~roi_mask[v0:v1, u0:u1]
        self.plane = fit_support_plane(self.P, self.valid, _up_in_camera(camera), cfg, roi, region)
        if self.plane is None:
            return
        h = self.plane.height(self.P)
        self.height = h
        self.work = self.valid & (h > cfg.plane_threshold) & (h < cfg.max_height)

    def don(self, pixels: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        """Difference of Normals magnitude at ``pixels`` (H, W) bool, computed inside ``box`` (v0, v1, u0, u1);
        1.0 where a window has too few points for a normal. Returns (H, W) float32 (0 off ``pixels``)."""
        cfg = self.cfg
        v0, v1, u0, u1 = box
        P, valid = self.P[v0:v1, u0:u1], self.valid[v0:v1, u0:u1]
        out = np.zeros(self.shape, dtype=np.float32)
        vv, uu = np.nonzero(pixels[v0:v1, u0:u1])
        if vv.size == 0:
            return out
        origin = P[vv, uu].mean(axis=0)
        ii = integral(moment_channels(P, valid, origin))
        z = P[vv, uu, 2]
        kmax = max(1, int(round(cfg.max_window_px * self.sw)))
        pts = P[vv, uu]
        normals = []
        for r in (cfg.radius_small, cfg.radius_large):
            k = np.clip(np.rint(r * self.f / z), 1, kmax).astype(np.int64)
            normals.append(window_normals(ii, vv, uu, k, pts))
        (ns, oks), (nl, okl) = normals
        don = 0.5 * np.linalg.norm(ns - nl, axis=1)
        don[~(oks & okl)] = 1.0
        out[vv + v0, uu + u0] = don
        return out

    def window_margin(self, max_z_px: float) -> int:
        return int(max(1, round(self.cfg.max_window_px * self.sw))) + int(math.ceil(max_z_px)) + 2


def _clusters_to_masks(labels: np.ndarray, sc: _DepthCloud) -> list[np.ndarray]:
    cfg = sc.cfg
    flat = labels.ravel()
    sizes = np.bincount(flat[flat >= 0])
    lo, hi = cfg.min_cluster_size * sc.sa, cfg.max_cluster_size * sc.sa
    keep = np.flatnonzero((sizes >= lo) & (sizes <= hi))
    order = keep[np.argsort(-sizes[keep], kind="stable")]
    return [labels == c for c in order]


def euclidean_segmentation(depth: np.ndarray, camera, config: RefineConfig | None = None) -> list[np.ndarray]:
    """Table 1 baseline "Euclidean Cluster Extraction": remove the support plane, crop to the workspace, and
    return each Euclidean cluster (``cluster_tolerance``) of ``min..max_cluster_size`` pixels as an unlabelled
    (H, W) bool mask, largest first. No plane or no depth gives []."""
    cfg = config or RefineConfig()
    d = _check_inputs(depth, camera)
    sc = _DepthCloud(d, camera, cfg)
    if sc.work is None:
        return []
    return _clusters_to_masks(euclidean_clusters(sc.P, sc.work, cfg.cluster_tolerance), sc)


def don_segmentation(depth: np.ndarray, camera, config: RefineConfig | None = None) -> list[np.ndarray]:
    """Table 1 baseline "DoN": workspace points with Difference of Normals >= ``don_threshold``, clustered by
    Euclidean cluster extraction (PCL's DoN segmentation pipeline), as unlabelled (H, W) bool masks."""
    cfg = config or RefineConfig()
    d = _check_inputs(depth, camera)
    sc = _DepthCloud(d, camera, cfg)
    if sc.work is None:
        return []
    H, W = sc.shape
    don = sc.don(sc.work, (0, H, 0, W))
    region = sc.work & (don >= cfg.don_threshold)
    return _clusters_to_masks(euclidean_clusters(sc.P, region, cfg.cluster_tolerance), sc)


class DonRefiner:
    """``refiner(detections, depth, camera) -> detections`` with masks completed at the edges (see module)."""

    def __init__(self, config: RefineConfig | None = None):
        self.config = config or RefineConfig()

    def __call__(self, detections, depth, camera) -> list[Detection]:
        return self.refine(detections, depth, camera).detections

    def refine(self, detections, depth, camera) -> RefineResult:
        t0 = time.perf_counter()
        detections = list(detections)
        d = _check_inputs(depth, camera)
        masks = _check_masks(detections, d.shape)
        n = len(detections)

        def unchanged(status: str, plane=None, notes=None) -> RefineResult:
            return RefineResult(detections, status, (0,) * n, tuple(notes or [status] * n), plane,
                                time.perf_counter() - t0)

        if n == 0:
            return unchanged("no_detections")
        if not (d > 0).any():
            return unchanged("no_depth")
        union = np.logical_or.reduce(masks)
        sc = _DepthCloud(d, camera, self.config, roi_mask=union)
        if not sc.valid.any():
            return unchanged("no_depth")
        if sc.work is None:
            return unchanged("no_plane")
        notes = ["ok" if (m & sc.valid).any() else "no_valid_depth" for m in masks]
        owner = np.full(d.shape, -1, dtype=np.int32)
        for k in range(n - 1, -1, -1):  # the first mask wins where input masks overlap
            if notes[k] == "ok":
                owner[masks[k]] = k
        new = self._grow(sc, masks, union, owner)
        if self.config.close_px > 0:
            new = self._close(sc, masks, union, new, notes)
        out, added = [], []
        for k, det in enumerate(detections):
            if notes[k] != "ok" or new[k] is None:
                out.append(det)
                added.append(0)
                continue
            out.append(replace(det, mask=masks[k] | new[k]))
            added.append(int(new[k].sum()))
        return RefineResult(out, "ok", tuple(added), tuple(notes), sc.plane, time.perf_counter() - t0)

    # steps 2-4: DoN edge region, uncovered edges, clusters, nearest-mask assignment
    def _grow(self, sc: _DepthCloud, masks, union, owner) -> list[np.ndarray | None]:
        cfg = self.config
        H, W = sc.shape
        z_near = float(sc.depth[sc.work | union].min()) if (sc.work | union).any() else 1.0
        reach_px = cfg.assign_distance * sc.f / max(z_near, 1e-3)
        roi = _roi_of(owner >= 0, int(math.ceil(reach_px)) + 2)
        new: list[np.ndarray | None] = [None] * len(masks)
        if roi is None:
            return new
        v0, v1, u0, u1 = roi
        cand = np.zeros((H, W), dtype=bool)
        cand[v0:v1, u0:u1] = sc.work[v0:v1, u0:u1] & ~union[v0:v1, u0:u1]
        if not cand.any():
            return new
        box = _roi_of(cand, sc.window_margin(0))
        don = sc.don(cand, box)
        edges = cand & (don >= cfg.don_threshold)
        if not edges.any():
            return new
        # the nodes: uncovered edge points and the mask pixels touching them (the sources)
        bv0, bv1, bu0, bu1 = _roi_of(edges, 2)
        sub = (slice(bv0, bv1), slice(bu0, bu1))
        E, own, P = edges[sub], owner[sub], sc.P[sub]
        near_e = cv2.dilate(E.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        S = near_e & (own >= 0)
        nodes = E | S
        i, j, w = grid_edges(P, nodes, cfg.cluster_tolerance)
        keep = E.ravel()[i] | E.ravel()[j]  # no edges between two mask pixels
        i, j, w = i[keep], j[keep], w[keep]
        idx = np.flatnonzero(nodes.ravel())
        local = np.full(nodes.size, -1, dtype=np.int64)
        local[idx] = np.arange(idx.size)
        g = coo_matrix((w + 1e-9, (local[i], local[j])), shape=(idx.size, idx.size)).tocsr()
        sources = local[np.flatnonzero(S.ravel())]
        if sources.size == 0:
            return new
        dist, _, src = dijkstra(g, directed=False, indices=sources, min_only=True, limit=cfg.assign_distance,
                                return_predecessors=True)
        flat_own = own.ravel()[idx]
        is_edge = E.ravel()[idx]
        reached = is_edge & np.isfinite(dist) & (src >= 0)
        label = np.full(idx.size, -1, dtype=np.int64)
        label[reached] = flat_own[src[reached]]
        if cfg.assign == "cluster":
            clusters = euclidean_clusters(P, E, cfg.cluster_tolerance).ravel()[idx]
            sel = reached & (clusters >= 0)
            if sel.any():
                nlab = len(masks)
                votes = np.zeros((clusters.max() + 1, nlab), dtype=np.int64)
                np.add.at(votes, (clusters[sel], label[sel]), 1)
                winner = votes.argmax(axis=1)
                label[sel] = winner[clusters[sel]]
        assigned = np.full(nodes.size, -1, dtype=np.int64)
        assigned[idx] = label
        assigned = assigned.reshape(nodes.shape)
        for k in range(len(masks)):
            hit = assigned == k
            if hit.any():
                m = np.zeros((H, W), dtype=bool)
                m[sub] = hit
                new[k] = m
        return new

    # step 5: depth-guided close per object
    def _close(self, sc: _DepthCloud, masks, union, new, notes) -> list[np.ndarray | None]:
        cfg = self.config
        r = max(1, int(round(cfg.close_px * sc.sw)))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        H, W = sc.shape
        taken = union.copy()
        for m in new:
            if m is not None:
                taken |= m
        out = list(new)
        for k, m0 in enumerate(masks):
            if notes[k] != "ok":
                continue
            cur = m0 | new[k] if new[k] is not None else m0
            roi = _roi_of(cur, 2 * r + 1)
            if roi is None:
                continue
            v0, v1, u0, u1 = roi
            c = cur[v0:v1, u0:u1].astype(np.uint8)
            closed = cv2.morphologyEx(c, cv2.MORPH_CLOSE, kernel).astype(bool)
            free = closed & ~taken[v0:v1, u0:u1] & sc.work[v0:v1, u0:u1]
            if not free.any():
                continue
            z = sc.depth[v0:v1, u0:u1].astype(np.float32)
            valid_obj = (c.astype(bool) & sc.valid[v0:v1, u0:u1]).astype(np.float32)
            size = (2 * r + 1, 2 * r + 1)
            num = cv2.boxFilter(z * valid_obj, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
            den = cv2.boxFilter(valid_obj, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
            mean = num / np.maximum(den, 1e-6)
            ok = free & (den > 0) & (np.abs(z - mean) < cfg.close_depth_tol)
            if not ok.any():
                continue
            add = np.zeros((H, W), dtype=bool)
            add[v0:v1, u0:u1] = ok
            out[k] = add if out[k] is None else (out[k] | add)
            taken |= add
        return out


# ----------------------------------------------------------------------------------------------------------------
# GrabCut baseline (the paper's Fig. 3c: Mask R-CNN masks refined by colour GrabCut, after Xin Wu)

# Chosen on the 60 tuning images of the edge refinement (the first 30 train images of tools/bench_refine.py's
# clutter and thesis sets, degraded masks; `python tools/tune_grabcut.py`, table in docs/benchmarks.md).
#: px at 640 px width: pixels of a mask farther than this inside its border are sure foreground; the rest of the
#: mask is probable foreground, which GrabCut may give up. A learned mask's border is off by a px or two either
#: way, so the core 2 px in is object; 0 (the whole mask sure) scored best on the degraded masks, which lie
#: inside the truth by construction, but could never take back a mask that overshoots.
GRABCUT_INNER_PX = 2.0
#: px at 640 px width: the band this wide outside a mask is probable background, where GrabCut may grow the
#: mask; the crop beyond it (a ring as wide again) and every other mask are sure background. About 3x the
#: degraded masks' largest shortfall (5 px): narrower bands find less of the missing ring (6 and 10 px scored
#: lower), wider ones little more for more time (the crop's area).
GRABCUT_OUTER_PX = 16.0
#: GrabCut rounds (colour GMM refit + graph cut). OpenCV's example and the GrabCut paper use about 5; 3 and 8
#: rounds scored within 0.002 mean IoU of 5.
GRABCUT_ITERATIONS = 5
#: seed of OpenCV's RNG (the k-means that initialises the colour GMMs), set before every object, so the output is
#: the same whatever drew from that RNG before (cv2.setRNGSeed: it is OpenCV's per-thread global).
GRABCUT_SEED = 0
#: fewest pixels of each of foreground and background a crop needs (GrabCut fits 5-component colour GMMs).
GRABCUT_MIN_PIXELS = 20


@dataclass(frozen=True)
class GrabCutConfig:
    """Parameters of :class:`GrabCutRefiner` (pixel widths at 640 px image width, scaled with the image); the
    defaults are the ``GRABCUT_*`` constants (see there for why)."""

    inner_px: float = GRABCUT_INNER_PX  #: sure foreground = mask pixels farther than this inside its border
    outer_px: float = GRABCUT_OUTER_PX  #: probable background = the band this wide outside the mask
    iterations: int = GRABCUT_ITERATIONS  #: GrabCut rounds
    seed: int = GRABCUT_SEED  #: OpenCV RNG seed, set before each object
    keep_connected: bool = True  #: keep only the foreground parts that touch the input mask

    def __post_init__(self):
        for name in ("inner_px", "outer_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"expected GrabCutConfig.{name} a finite number of pixels, found {value!r}")
        if self.inner_px < 0:
            raise ConfigError(f"expected GrabCutConfig.inner_px >= 0, found {self.inner_px}")
        if self.outer_px <= 0:
            raise ConfigError(f"expected GrabCutConfig.outer_px > 0, found {self.outer_px}")
        for name, lo in (("iterations", 1), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
                raise ConfigError(f"expected GrabCutConfig.{name} an integer >= {lo}, found {value!r}")


class GrabCutRefiner:
    """``refiner(detections, depth, camera, rgb=rgb) -> detections``: each mask re-cut by OpenCV's GrabCut on the
    colour image, initialised from the mask's bands (the paper's Fig. 3c baseline; colour only, depth unused).

    Per detection, on a crop around it: sure foreground = the mask eroded by ``inner_px``; probable foreground =
    the rest of the mask; probable background = the band ``outer_px`` wide outside it; sure background = the crop
    beyond the band and every other detection's mask. ``cv2.grabCut`` (``GC_INIT_WITH_MASK``, ``iterations``
    rounds, OpenCV's RNG seeded with ``seed`` first) labels the crop; the new mask is its (probable) foreground,
    only the parts touching the input mask (``keep_connected``). Unlike the DoN refiner the result may lose
    pixels of the input mask (GrabCut "denies the regions near the border", the paper's words). A pixel two
    detections both take goes to the one whose input mask is nearer (ties: the earlier), so the outputs are
    disjoint. ``needs_rgb``: the pipeline passes the frame's ``rgb`` (H, W, 3) uint8.

    No detections give status "no_detections", no rgb "no_rgb" (detections unchanged); a detection with too few
    pixels of foreground or background for the colour models (``GRABCUT_MIN_PIXELS``) is kept as it is (note
    "too_small"), and so is one GrabCut would leave empty (note "lost"). Bad input (an rgb or masks not of the
    depth image's shape, a broken camera) is a ConfigError.
    """

    needs_rgb = True

    def __init__(self, config: GrabCutConfig | None = None):
        self.config = config or GrabCutConfig()

    def __call__(self, detections, depth, camera, rgb=None) -> list[Detection]:
        return self.refine(detections, depth, camera, rgb).detections

    def refine(self, detections, depth, camera, rgb=None) -> RefineResult:
        t0 = time.perf_counter()
        detections = list(detections)
        d = _check_inputs(depth, camera)
        masks = _check_masks(detections, d.shape)
        n = len(detections)
        if n == 0 or rgb is None:
            status = "no_detections" if n == 0 else "no_rgb"
            return RefineResult(detections, status, (0,) * n, (status,) * n, None, time.perf_counter() - t0)
        img = _check_rgb(rgb, d.shape)
        cuts, notes = [], []
        for k, m in enumerate(masks):
            others = np.logical_or.reduce([o for j, o in enumerate(masks) if j != k]) if n > 1 else None
            cut = self._cut(img, m, others)
            cuts.append(cut)
            notes.append("ok" if cut is not None else "too_small")
        owned = _nearest_owner(masks, cuts)
        out, added = [], []
        for k, det in enumerate(detections):
            new = owned == k if cuts[k] is not None else None
            if new is None or not new.any():  # too small to model, or every pixel went to the background
                notes[k] = notes[k] if new is None else "lost"
                out.append(det)
                added.append(0)
                continue
            out.append(replace(det, mask=new))
            added.append(int((new & ~masks[k]).sum()))
        return RefineResult(out, "ok", tuple(added), tuple(notes), None, time.perf_counter() - t0)

    def _cut(self, img: np.ndarray, mask: np.ndarray, others: np.ndarray | None):
        """(roi, (h, w) bool foreground of the crop) of one mask, or None when it is too small to model."""
        cfg = self.config
        H, W = mask.shape
        sw = W / REFERENCE_WIDTH
        r_out = max(1.0, cfg.outer_px * sw)
        roi = _roi_of(mask, int(math.ceil(2 * r_out)) + 1)
        if roi is None:
            return None
        v0, v1, u0, u1 = roi
        m = mask[v0:v1, u0:u1].astype(np.uint8)
        inside = cv2.distanceTransform(np.pad(m, 1), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        labels = np.full(m.shape, cv2.GC_BGD, np.uint8)
        labels[(outside > 0) & (outside <= r_out)] = cv2.GC_PR_BGD
        labels[m > 0] = cv2.GC_PR_FGD
        labels[inside > cfg.inner_px * sw] = cv2.GC_FGD
        if others is not None:
            labels[others[v0:v1, u0:u1] & (m == 0)] = cv2.GC_BGD
        fg = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
        if fg.sum() < GRABCUT_MIN_PIXELS or (~fg).sum() < GRABCUT_MIN_PIXELS:
            return None
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.setRNGSeed(int(cfg.seed))
        cv2.grabCut(np.ascontiguousarray(img[v0:v1, u0:u1]), labels, None, bgd, fgd, int(cfg.iterations),
                    cv2.GC_INIT_WITH_MASK)
        cut = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
        if cfg.keep_connected:
            _, comp = cv2.connectedComponents(cut.astype(np.uint8), connectivity=8)
            touching = np.unique(comp[cut & (m > 0)])
            cut = np.isin(comp, touching[touching > 0])
        return roi, cut


def _check_rgb(rgb, shape: tuple[int, int]) -> np.ndarray:
    """``rgb`` as a (H, W, 3) uint8 array of the depth image's shape (BGR or RGB: GrabCut does not care)."""
    img = np.asarray(rgb)
    if img.dtype != np.uint8 or img.shape != (*shape, 3):
        raise ConfigError(f"expected an rgb image (H, W, 3) uint8 of the depth image's shape {shape}, found "
                          f"{img.dtype} {img.shape}")
    return img


def _nearest_owner(masks: list[np.ndarray], cuts: list) -> np.ndarray:
    """(H, W) int32: per pixel the detection whose cut takes it, -1 for none; a pixel taken by several goes to the
    one whose input mask is nearest (distance transform), ties to the earlier detection."""
    H, W = masks[0].shape
    owner = np.full((H, W), -1, np.int32)
    best = np.full((H, W), np.inf, np.float32)
    for k, cut in enumerate(cuts):
        if cut is None:
            continue
        (v0, v1, u0, u1), c = cut
        dist = cv2.distanceTransform(1 - masks[k][v0:v1, u0:u1].astype(np.uint8), cv2.DIST_L2,
                                     cv2.DIST_MASK_PRECISE)
        b, o = best[v0:v1, u0:u1], owner[v0:v1, u0:u1]
        win = c & (dist < b)
        b[win], o[win] = dist[win], k
    return owner
