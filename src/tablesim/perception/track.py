"""Multi-object 6D trackers on depth images, initialised from pose estimates, after DBOT (depth-based object tracking).

Both trackers keep each object's state in the world frame (pose and a damped constant-velocity motion) and
score pose hypotheses with the same observation model, evaluated on projected model surface points instead
of rendered images:

- For a hypothesis, the class model's points (a fixed ``points``-subset of ``model_points``) facing the
  camera are projected; each lands on a pixel with observed depth ``z_obs`` and predicts ``z_pred``.
- Per point, a robust mixture: a Gaussian around ``z_pred`` whose width combines the sensor noise
  ``sigma0 + sigma_k z^2`` (Kinect-like, growing with depth) and ``pixel_sigma`` pixels' footprint ``z / f``
  on the surface (a point is compared with the depth at its pixel's centre), an occluder term for ``z_obs``
  nearer than predicted (something in front may hide the object), and a uniform tail for outliers. Depth
  observed *farther* than predicted gets only the tail: the object would have hidden that surface.
- Every facing point counts, relative to a perfect match: one that cannot be checked (outside the image,
  no depth) costs what an occluded one costs, so hiding in the table gains nothing. Points behind another
  tracked object
  (its predicted surface, splatted into a coarse z-buffer, is nearer and explains the observed depth) are
  treated as occluded: objects occluding one another are handled jointly.
- A point's independent log-likelihoods are tempered to ``effective_points`` per object (neighbouring
  pixels are far from independent), which keeps particle weights from collapsing onto one hypothesis.

``ParticleTracker`` (DBOT's particle filter, simplified): per object ``particles`` hypotheses over pose and
velocity; each frame predicts with the damped constant-velocity model plus a mixture of small and large
random perturbations, weighs, estimates the weighted mean pose, refines it by a few robust Gauss-Newton steps
on point-to-plane residuals (as the Gaussian tracker's update) and moves the cloud by that correction, and
resamples systematically when the effective sample size drops under ``resample_ess`` x N. Support constraint
(``TrackerConfig.support_margin``, 1 cm; None turns it off): world z is up and the table horizontal, so a track
records its lowest model point's height at (re-)initialisation; hypotheses whose lowest point lies more than the
margin below it are penalised (``support_sigma``) and an estimate there is lifted straight up to it (objects may
be lifted, never pushed into the table). It stops a flat box seen from above from sliding off and sinking by its
height, its top face matching the table, with a high score.

``GaussianTracker`` (DBOT's robust Gaussian filter, as an iterated extended Kalman filter): a 12-D state
(pose error, velocity) with a covariance; each frame predicts, then iterates Gauss-Newton updates on
point-to-plane residuals between the projected model points and the back-projected observed depth at their
pixels, each residual weighted by its posterior probability of being an inlier (the tail weights). Smoother
and far cheaper, but it only sees a local basin, so fast motion loses it more often.

Every track carries a ``score`` in [0, 1]: the share of its expected visible points (facing the camera,
inside the image, not behind another track) whose depth agrees with the estimate within ``inlier_m``,
times the share of its facing points that are expected visible at all. A track whose support vanishes
(left the view, behind other tracks) or whose score stays under ``lost_score`` for ``lost_frames``
frames is marked ``lost``; it is never an exception. Re-detection is the pipeline's job. A track hidden by
an unknown occluder (at least ``occluded_share`` of its expected points show no depth, e.g. an arm nearer than
the sensor's near plane, or depth in front of it) is held instead: it keeps its last pose and state and stays
"tracking" (score 0, so the pipeline still tries to re-detect it) for up to ``hold_frames`` frames in a row,
then it is lost.

Speed: the particle tracker weighs each track's hypotheses on its own, then refines and scores all tracks
in one computation on their stacked points (:func:`_refine_poses`); the projections, the hypothesis
log-likelihood (float32), the self-visibility and the point-to-plane terms have fast paths that
``tests/test_track_fast.py`` checks against the reference computations (:func:`_project`,
:func:`_point_loglik`, :func:`_self_visible`).

Frames: world (m), OpenCV camera; poses 4x4 ``T_world_obj`` / ``T_cam_obj``; velocities in the world frame,
linear m/s and angular rad/s about the object's origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from tablesim import lens
from tablesim.catalog import load_catalog
from tablesim.depth import check_depth
from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics


@dataclass(frozen=True)
class TrackerConfig:
    """Observation and motion model parameters shared by both trackers (lengths m, angles rad, times s)."""

    points: int = 160  # model points per class used for the likelihood (a fixed subset of model_points)
    sigma0: float = 0.002  # depth noise at 0 m
    sigma_k: float = 0.0025  # depth noise growth, sigma = sigma0 + sigma_k z^2 (Kinect-like)
    p_occluded: float = 0.2  # prior share of points hidden by an unknown occluder
    p_outlier: float = 0.05  # share of points from the uniform tail
    depth_range: float = 7.0  # support of the uniform tail
    effective_points: float = 40.0  # independent points per object the log-likelihood is tempered to
    occlusion_margin: float = 0.01  # another track's surface up to this far behind a point still claims its pixel
    zbuffer_stride: int = 2  # the other tracks' surfaces are splatted at 1/stride resolution
    self_margin: float = 0.015  # a point this far behind its own object's nearest surface is self-hidden
    inlier_m: float = 0.01  # |z_obs - z_pred| under this counts as support (score)
    min_support: float = 0.1  # share of facing points expected visible under which a track is lost
    lost_score: float = 0.3
    lost_frames: int = 3
    occluded_share: float = 0.9  # expected points without depth or seeing depth in front: the track is occluded
    hold_frames: int = 20  # an occluded track is held (not lost) for at most this many frames in a row
    damping: float = 0.7  # velocity kept per 0.1 s (the rest decays: objects at rest stay at rest)

    pixel_sigma: float = 0.7  # pixels of footprint added to the depth noise (see the module docstring)
    # support (particle tracker): world z is up and objects rest on a horizontal table; a pose whose lowest model
    # point lies more than ``support_margin`` below the track's lowest point at (re-)initialisation is penalised
    # (hypotheses: log-weight -0.5 (excess / support_sigma)^2) and the estimate lifted back (None: off)
    support_margin: float | None = 0.01
    support_sigma: float = 0.002

    def sigma(self, z: np.ndarray, f: float | None = None) -> np.ndarray:
        """Depth residual scale (m) at depth ``z`` (m); with a focal length ``f`` (px) the pixel footprint."""
        noise = self.sigma0 + self.sigma_k * z * z
        return noise if f is None else np.hypot(noise, self.pixel_sigma * z / f)


@dataclass(frozen=True, eq=False)
class Track:
    """One tracked object. ``status``: "tracking" or "lost"; ``frames`` since (re-)initialisation."""

    track_id: int
    label: str
    category_id: int
    T_world_obj: np.ndarray = field(repr=False)
    T_cam_obj: np.ndarray = field(repr=False)
    velocity: np.ndarray = field(repr=False)  # (6,) linear m/s, angular rad/s, world frame
    score: float
    status: str = "tracking"
    frames: int = 0


# ------------------------------------------------------------------------------------------------ geometry


def exp_so3(w: np.ndarray) -> np.ndarray:
    """(n, 3) rotation vectors -> (n, 3, 3) rotation matrices (Rodrigues)."""
    w = np.asarray(w, float).reshape(-1, 3)
    th = np.linalg.norm(w, axis=1)
    k = w / np.maximum(th, 1e-12)[:, None]
    Kx = np.zeros((len(w), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)


def log_so3(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations -> (n, 3) rotation vectors."""
    R = np.asarray(R, float).reshape(-1, 3, 3)
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    th = np.arccos(cos)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    s = np.sin(th)
    small = s < 1e-6
    scale = np.where(small, 0.5, th / (2 * np.where(small, 1.0, s)))
    out = v * scale[:, None]
    near_pi = small & (th > 3.0)
    for i in np.flatnonzero(near_pi):  # theta ~ pi: axis from the symmetric part
        B = (R[i] + np.eye(3)) / 2
        axis = B[np.argmax(np.diag(B))]
        out[i] = np.pi * axis / np.linalg.norm(axis)
    return out


def mean_rotation(R: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted chordal mean of (n, 3, 3) rotations: the rotation nearest (Frobenius) to ``sum w_i R_i``."""
    M = (w @ R.reshape(len(R), 9)).reshape(3, 3)
    U, _, Vt = np.linalg.svd(M)
    R_m = U @ Vt
    (a, b, c), (d, e, f), (g, h, i) = R_m.tolist()
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) < 0:  # a reflection: flip the last axis
        U[:, 2] = -U[:, 2]
        R_m = U @ Vt
    return R_m


# ------------------------------------------------------------------------------------------------ model


@dataclass(frozen=True, eq=False)
class _Points:
    """A class's likelihood points (p, 3) and outward normals (p, 3), model frame (m); ``dense`` (q, 3) are
    all its model points, splatted to find which likelihood points the object hides itself; ``hull`` (h, 3) the
    vertices of their convex hull (a pose's lowest point is one of them, :func:`_lowest`)."""

    points: np.ndarray
    normals: np.ndarray
    dense: np.ndarray
    hull: np.ndarray | None = None


def _class_points(cls, n: int) -> _Points:
    pts, nrm = cls.model_points, cls.model_normals
    idx = np.linspace(0, len(pts) - 1, min(n, len(pts))).round().astype(int)
    return _Points(pts[idx].copy(), nrm[idx].copy(), pts.copy(), _support_points(pts))


SUPPORT_POINTS = 128  # hull vertices kept per class for the lowest point (:func:`_support_points`)


def _support_points(pts: np.ndarray, n: int = SUPPORT_POINTS) -> np.ndarray:
    """(<= n, 3) model points (m, model frame) whose lowest one, in any orientation, lies at most about 3 mm above
    the lowest of all ``pts`` (q, 3) for the catalog's objects (measured over 3000 random rotations: 0-3.3 mm at
    n = 128): the vertices of their convex hull, thinned by farthest-point sampling to ``n`` (a sphere's hull has
    all 2048 points, too many to test 150 hypotheses a frame)."""
    try:
        hull = pts[ConvexHull(pts).vertices]
    except QhullError:  # flat or degenerate: every point
        hull = pts
    keep = [int(np.argmax(np.linalg.norm(hull - hull.mean(0), axis=1)))]
    dist = np.linalg.norm(hull - hull[keep[0]], axis=1)
    while len(keep) < min(n, len(hull)):
        keep.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(hull - hull[keep[-1]], axis=1))
    return hull[keep].copy()


def _lowest(pts: _Points, R_w: np.ndarray, t_w: np.ndarray) -> np.ndarray:
    """(B,) world height z (m, world z up) of the lowest model point of B world poses (R_w (B, 3, 3), t_w (B, 3))."""
    return (R_w[:, 2, :] @ pts.hull.T).min(1) + t_w[:, 2]


def _self_visible(view: _View, pts: _Points, T_world: np.ndarray, cfg: TrackerConfig) -> np.ndarray:
    """(p,) bool: likelihood points not hidden by the object itself at pose ``T_world`` (a concave cup's inner
    bottom behind its rim): the dense model points are splatted into a z-buffer of 3 px cells, and a point
    more than ``self_margin`` behind its cell's nearest surface is hidden. Applied to every hypothesis of a
    frame (they are close to one another)."""
    R_c = view.R_cw @ T_world[:3, :3]
    t_c = view.R_cw @ T_world[:3, 3] + view.t_cw
    (H, W), s = view.depth.shape, 3

    def cells(P):
        z = np.maximum(P[:, 2], 1e-3)
        uf, vf = _pixels(view, P[:, 0], P[:, 1], z)
        return np.floor((uf + 0.5) / s).astype(np.int64), np.floor((vf + 0.5) / s).astype(np.int64), z

    h, w = (H + s - 1) // s + 2, (W + s - 1) // s + 2
    du, dv, dz = cells(pts.dense @ R_c.T + t_c)
    ok = (du >= -1) & (du < w - 1) & (dv >= -1) & (dv < h - 1)
    zb = np.full((h, w), np.inf)
    np.minimum.at(zb, (dv[ok] + 1, du[ok] + 1), dz[ok])
    u, v, z = cells(pts.points @ R_c.T + t_c)
    inside = (u >= -1) & (u < w - 1) & (v >= -1) & (v < h - 1)
    near = z <= zb[np.clip(v + 1, 0, h - 1), np.clip(u + 1, 0, w - 1)] + cfg.self_margin
    return ~inside | near


def _dense_pixels(view: _View, pts: _Points, T_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q,) sub-pixel ``u``, ``v`` (px, unrounded) and depth ``z`` (m) of the class's dense model points at world
    pose ``T_world`` (4, 4), the pixel coordinates taken at ``max(z, 1e-3)``; computed once per frame and pose
    (the z-buffers of :func:`_zbuffer` and :func:`_self_visible_fast` share them)."""
    key = (id(pts.dense), T_world.tobytes())
    if key not in view.dense:
        R_c = view.R_cw @ T_world[:3, :3]
        P = pts.dense @ R_c.T + (view.R_cw @ T_world[:3, 3] + view.t_cw)
        z = P[:, 2]
        view.dense[key] = (*_pixels(view, P[:, 0], P[:, 1], np.maximum(z, 1e-3)), z)
    return view.dense[key]


def _self_visible_fast(view: _View, pts: _Points, T_world: np.ndarray, cfg: TrackerConfig) -> np.ndarray:
    """:func:`_self_visible` from the shared :func:`_dense_pixels`, its z-buffer only over the box of the cells
    the dense points fill; the same result (``tests/test_track_fast.py``)."""
    (H, W), s = view.depth.shape, 3
    h, w = (H + s - 1) // s + 2, (W + s - 1) // s + 2
    uf, vf, z = _dense_pixels(view, pts, T_world)
    du, dv = np.floor((uf + 0.5) / s).astype(np.int64), np.floor((vf + 0.5) / s).astype(np.int64)
    ok = (du >= -1) & (du < w - 1) & (dv >= -1) & (dv < h - 1)
    if not ok.any():
        return np.ones(len(pts.points), bool)
    du, dv, dz = du[ok], dv[ok], np.maximum(z[ok], 1e-3)
    u0, v0 = du.min(), dv.min()
    zb = np.full((dv.max() + 1 - v0, du.max() + 1 - u0), np.inf)
    np.minimum.at(zb.reshape(-1), (dv - v0) * zb.shape[1] + (du - u0), dz)  # flat: ufunc.at's fast path
    R_c = view.R_cw @ T_world[:3, :3]
    P = pts.points @ R_c.T + (view.R_cw @ T_world[:3, 3] + view.t_cw)
    zp = np.maximum(P[:, 2], 1e-3)
    uf, vf = _pixels(view, P[:, 0], P[:, 1], zp)
    u = np.floor((uf + 0.5) / s).astype(np.int64) - u0
    v = np.floor((vf + 0.5) / s).astype(np.int64) - v0
    in_box = (u.view(np.uint64) < zb.shape[1]) & (v.view(np.uint64) < zb.shape[0])
    near = np.ones(len(u), bool)
    near[in_box] = zp[in_box] <= zb[v[in_box], u[in_box]] + cfg.self_margin
    return near


@dataclass
class _View:
    """One frame as the observation model needs it."""

    depth: np.ndarray  # (H, W) float32 m, 0 = none
    K: np.ndarray
    R_cw: np.ndarray  # world -> camera rotation
    t_cw: np.ndarray
    T_cam_world: np.ndarray
    occluders: np.ndarray | None = None  # (n_tracks, h, w) coarse z-buffer of each track's predicted surface
    flat: np.ndarray | None = None  # (H * W,) float32 m, ``depth`` row-major (filled in by ``__post_init__``)
    K_inv: np.ndarray | None = None  # (3, 3) inverse of ``K`` (filled in by ``__post_init__``)
    dense: dict = field(default_factory=dict)  # this frame's :func:`_dense_pixels`, by class points and pose
    lens: CameraIntrinsics | None = None  # the camera when it has lens distortion (None: a pinhole, K alone)

    def __post_init__(self):
        if self.flat is None:
            self.flat = np.ascontiguousarray(self.depth).reshape(-1)
        if self.K_inv is None:
            self.K_inv = np.linalg.inv(self.K)


def _pixels(view: _View, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel (u, v) (each of the shape of ``x``) of camera-frame points (x, y, z) in metres with z > 0,
    through the lens of ``view`` (OpenCV's model, ``lens.project``) when it has one; a ray outside
    the lens's ideal canvas (where the model means nothing) lands far outside the image."""
    K = view.K
    if view.lens is None:
        return K[0, 0] * x / z + K[0, 2], K[1, 1] * y / z + K[1, 2]
    P = np.stack([x, y, z], -1).reshape(-1, 3)
    uv = np.where(lens.in_view(view.lens, P)[:, None], lens.project(view.lens, P), -1e6)
    return uv[:, 0].reshape(np.shape(x)), uv[:, 1].reshape(np.shape(x))


def _rays(view: _View, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(3, m) rays (x/z, y/z, 1) seen at the (m,) integer pixels (u, v) of ``view``, undistorted through its
    lens (``lens.lens_maps(...).rays``) when it has one."""
    if view.lens is None:
        K_inv = view.K_inv
        return K_inv[:, :2] @ np.stack([u, v]) + K_inv[:, 2:]
    return np.vstack([lens.lens_maps(view.lens).rays[v, u].T, np.ones((1, len(u)))])


@dataclass
class _Projection:
    """Projected likelihood points of B hypotheses: (B, p) arrays."""

    z_pred: np.ndarray
    z_obs: np.ndarray
    facing: np.ndarray  # bool: the point faces the camera
    expected: np.ndarray  # bool: facing, inside the image, not behind another track
    measured: np.ndarray  # bool: expected and with observed depth
    u: np.ndarray
    v: np.ndarray
    p_cam: np.ndarray  # (B, p, 3)
    n_cam: np.ndarray  # (B, p, 3)
    f: float  # focal length (px)


def _project(view: _View, pts: _Points, R_w: np.ndarray, t_w: np.ndarray, cfg: TrackerConfig,
             others, visible: np.ndarray | None = None) -> _Projection:
    """Project the points of B world poses (R_w (B, 3, 3), t_w (B, 3)); ``others`` (h, w), an array or an
    :class:`_OtherTracks`, is the nearest surface of the other tracks (coarse z-buffer, inf where none);
    ``visible`` (p,) bool drops points the object hides itself (:func:`_self_visible`)."""
    R_c = view.R_cw @ R_w  # (B, 3, 3)
    t_c = t_w @ view.R_cw.T + view.t_cw  # (B, 3)
    Rt = R_c.transpose(0, 2, 1)
    p = pts.points @ Rt + t_c[:, None]  # (B, p, 3)
    n = pts.normals @ Rt
    z = p[..., 2]
    facing = ((n * p).sum(2) < 0) & (z > 1e-3)
    if visible is not None:
        facing &= visible[None]
    zs = np.where(z > 1e-3, z, 1.0)
    K = view.K
    uf, vf = _pixels(view, p[..., 0], p[..., 1], zs)
    H, W = view.depth.shape
    u, v = np.rint(uf).astype(np.int64), np.rint(vf).astype(np.int64)
    inside = facing & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    uc, vc = np.clip(u, 0, W - 1), np.clip(v, 0, H - 1)
    z_obs = view.depth[vc, uc].astype(float)
    z_obs = np.where(inside, z_obs, 0.0)
    expected = inside
    if others is not None:
        s = cfg.zbuffer_stride
        occ_z = others[np.minimum(vc // s, others.shape[0] - 1), np.minimum(uc // s, others.shape[1] - 1)]
        # the observed depth is another track's surface, and that surface is not behind this point: the pixel
        # is that object's evidence (in front: it hides this one; level with it: it claims the pixel)
        explained = np.abs(z_obs - occ_z) < 3 * cfg.sigma(np.minimum(occ_z, 10.0)) + 0.005
        hidden = explained & (occ_z < z + cfg.occlusion_margin)
        expected = inside & ~hidden
    measured = expected & (z_obs > 0)
    return _Projection(z, z_obs, facing, expected, measured, u, v, p, n, float(np.sqrt(K[0, 0] * K[1, 1])))


def _camera_points(view: _View, pts: _Points, R_w: np.ndarray, t_w: np.ndarray):
    """Camera-frame likelihood points of B world poses (R_w (B, 3, 3), t_w (B, 3)): (B, 3, p) coordinates (m),
    (B, p) dot products of normal and position (< 0: facing the camera) and the (B, 3, 3) camera rotations.
    ``n_c . p_c = n . p + n . (R_c^T t_c)`` (model frame), so the normals are never rotated."""
    R_c = view.R_cw @ R_w
    t_c = t_w @ view.R_cw.T + view.t_cw
    B, P = len(R_c), len(pts.points)
    xyz = (R_c.reshape(3 * B, 3) @ pts.points.T).reshape(B, 3, P) + t_c[:, :, None]
    t_obj = np.einsum("bji,bj->bi", R_c, t_c)  # camera origin offset in the model frame
    ndot = t_obj @ pts.normals.T + np.einsum("pi,pi->p", pts.normals, pts.points)
    return xyz, ndot, R_c


def _project_fast(view: _View, pts: _Points, R_w: np.ndarray, t_w: np.ndarray, cfg: TrackerConfig,
                  others, visible: np.ndarray | None = None, normals: bool = True) -> _Projection:
    """:func:`_project` with fewer and cheaper array passes (flat lookups, the other tracks' surfaces only
    tested where they exist); equal to it up to rounding (``tests/test_track_fast.py``). ``p_cam`` is a (B, p, 3)
    view; ``n_cam`` is None unless ``normals``."""
    xyz, ndot, R_c = _camera_points(view, pts, R_w, t_w)
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    front = z > 1e-3
    facing = (ndot < 0) & front
    if visible is not None:
        facing &= visible[None]
    zs = z if front.all() else np.where(front, z, 1.0)
    K, (H, W) = view.K, view.depth.shape
    uf, vf = _pixels(view, x, y, zs)
    u, v = np.rint(uf).astype(np.int64), np.rint(vf).astype(np.int64)
    inside = facing & (u.view(np.uint64) < W) & (v.view(np.uint64) < H)  # negative -> huge unsigned
    z_obs = np.where(inside, view.flat.take(np.where(inside, v * W + u, 0)), 0.0)
    expected = inside if others is None else inside & ~_hidden(others, u, v, inside, z, z_obs, cfg)
    measured = expected & (z_obs > 0)
    n_cam = pts.normals @ R_c.transpose(0, 2, 1) if normals else None
    return _Projection(z, z_obs, facing, expected, measured, u, v, xyz.transpose(0, 2, 1), n_cam,
                       float(np.sqrt(K[0, 0] * K[1, 1])))


def _hidden(others, u: np.ndarray, v: np.ndarray, inside: np.ndarray, z: np.ndarray, z_obs: np.ndarray,
            cfg: TrackerConfig) -> np.ndarray:
    """(B, p) bool: points (pixels ``u``, ``v``, valid where ``inside``; depth ``z`` predicted, ``z_obs``
    observed, m) whose pixel another track's surface claims (as in :func:`_project`), tested only where that
    surface exists (:meth:`_OtherTracks.near`: nothing to test when no other surface lies near)."""
    s = cfg.zbuffer_stride
    hidden = np.zeros(inside.size, bool)
    occ_z = others.near(u, v, s)
    if occ_z is None:  # the points are not all near the track: every lookup in full
        ui, vi = np.where(inside, u, 0), np.where(inside, v, 0)
        occ_z = others.at(np.minimum(vi // s, others.shape[0] - 1), np.minimum(ui // s, others.shape[1] - 1))
    elif occ_z is False:
        return hidden.reshape(inside.shape)
    idx = np.flatnonzero(inside & (occ_z < np.inf))
    if len(idx):
        oz, zo = occ_z.reshape(-1).take(idx), z_obs.reshape(-1).take(idx)
        explained = np.abs(zo - oz) < 3 * cfg.sigma(np.minimum(oz, 10.0)) + 0.005
        hidden[idx] = explained & (oz < z.reshape(-1).take(idx) + cfg.occlusion_margin)
    return hidden.reshape(inside.shape)


def _point_loglik(pr: _Projection, cfg: TrackerConfig) -> np.ndarray:
    """(B, p) log-likelihood of every facing point relative to a perfect match (so <= 0; 0 for points that
    do not face the camera). A facing point that cannot be checked (outside the image, no depth, behind
    another track) costs as much as one an unknown occluder hides: a hypothesis gains nothing by hiding
    inside the table or behind a neighbour, and hypotheses that share the same hidden points are compared
    on the rest."""
    z = np.maximum(pr.z_pred, 0.1)
    sig = cfg.sigma(z, pr.f)
    r = pr.z_obs - pr.z_pred
    p_in = 1.0 - cfg.p_occluded - cfg.p_outlier
    tail = cfg.p_outlier / cfg.depth_range
    norm = 1.0 / (np.sqrt(2 * np.pi) * sig)
    occl = cfg.p_occluded / z
    seen = np.log(p_in * norm * np.exp(-0.5 * (r / sig) ** 2) + np.where(r < 0, occl, 0.0) + tail)
    unseen = np.log(occl + tail)
    ll = np.where(pr.measured, seen, unseen) - np.log(p_in * norm + tail)
    return np.where(pr.facing, ll, 0.0)


def _hypothesis_loglik(pr: _Projection, cfg: TrackerConfig) -> np.ndarray:
    """(B,) log-likelihood of each hypothesis: :func:`_point_loglik` summed over its facing points and tempered
    to ``effective_points`` (the mean over the facing points times ``effective_points``), computed in float32
    with one log per point instead of three and no ``hypot``; equal to it within 1e-4 (a hypothesis' weight
    within 0.01 %; ``tests/test_track_fast.py``)."""
    f32 = np.float32
    z = np.maximum(pr.z_pred, 0.1).astype(f32)
    noise = f32(cfg.sigma0) + f32(cfg.sigma_k) * z * z
    foot = f32(cfg.pixel_sigma / pr.f) * z
    sig = np.sqrt(noise * noise + foot * foot)
    r = (pr.z_obs - pr.z_pred).astype(f32)
    tail = f32(cfg.p_outlier / cfg.depth_range)
    peak = f32((1.0 - cfg.p_occluded - cfg.p_outlier) / np.sqrt(2 * np.pi)) / sig  # p_in x the Gaussian's peak
    occl = f32(cfg.p_occluded) / z
    rs = r / sig
    seen = peak * np.exp(f32(-0.5) * rs * rs) + np.where(r < 0, occl, f32(0.0))
    ll = np.log((np.where(pr.measured, seen, occl) + tail) / (peak + tail))
    total = np.where(pr.facing, ll, f32(0.0)).sum(1, dtype=np.float64)
    return total * cfg.effective_points / np.maximum(pr.facing.sum(1), 1)


def _score(pr: _Projection, cfg: TrackerConfig) -> np.ndarray:
    """(B,) support score in [0, 1] (see the module docstring)."""
    n_facing = pr.facing.sum(1)
    n_exp = pr.expected.sum(1)
    inl = (pr.measured & (np.abs(pr.z_obs - pr.z_pred) < cfg.inlier_m)).sum(1)
    support = n_exp / np.maximum(n_facing, 1)
    score = inl / np.maximum(n_exp, 1) * np.minimum(1.0, support / 0.5)
    return np.where(support >= cfg.min_support, score, 0.0)


def _occluded(pr: _Projection, cfg: TrackerConfig, track: np.ndarray | None = None, n: int = 0) -> np.ndarray:
    """(B,) bool (or (n,) per track of a stacked projection, ``track`` (P,) each point's track): hidden by
    something in front, i.e. enough of the facing points expected visible (``min_support``, and at least 6),
    and at least ``occluded_share`` of those without depth or seeing depth nearer than predicted by more than
    ``inlier_m``: an unknown occluder (an arm, a hand; one nearer than the sensor's near plane gives no depth)."""
    blocked = pr.expected & ~(pr.measured & (pr.z_obs >= pr.z_pred - cfg.inlier_m))
    if track is None:
        n_facing, n_exp, n_blocked = (m.sum(1) for m in (pr.facing, pr.expected, blocked))
    else:
        n_facing, n_exp, n_blocked = (np.bincount(track[m[0]], minlength=n) for m in (pr.facing, pr.expected, blocked))
    support = n_exp / np.maximum(n_facing, 1)
    return (support >= cfg.min_support) & (n_exp >= 6) & (n_blocked >= cfg.occluded_share * n_exp)


def _seen_subset(view: _View, pts: _Points, T_world: np.ndarray, cfg: TrackerConfig, slack: float = 0.2) -> _Points:
    """The likelihood points that may be seen near pose ``T_world``: not hidden by the object itself and facing
    the camera there, up to ``slack`` (cosine) past grazing, so a hypothesis turned a little still finds its
    front points; each hypothesis then applies its own facing test."""
    vis = _self_visible_fast(view, pts, T_world, cfg)
    R_c = view.R_cw @ T_world[:3, :3]
    p = pts.points @ R_c.T + (view.R_cw @ T_world[:3, 3] + view.t_cw)
    n = pts.normals @ R_c.T
    cos = (n * p).sum(1) / np.maximum(np.linalg.norm(p, axis=1), 1e-9)
    keep = vis & (cos < slack)
    return _Points(pts.points[keep], pts.normals[keep], pts.dense, pts.hull)


class _Occluders:
    """Per-frame z-buffers of the tracks reduced to the nearest surface, its owner and the second nearest,
    so "every track but i" at a pixel is one lookup (:class:`_OtherTracks`). ``maps`` are (z-buffer over its
    box, (y0, y1, x0, x1) box of its finite cells) pairs on the (h, w) = ``shape`` coarse image; only the boxes
    are visited."""

    def __init__(self, maps, shape: tuple[int, int]):
        h, w = shape
        self.nearest, self.second = np.full((h, w), np.inf), np.full((h, w), np.inf)
        self.owner = np.full((h, w), -1)
        self.boxes = [box for _, box in maps]
        for i, (m, (y0, y1, x0, x1)) in enumerate(maps):
            near = self.nearest[y0:y1, x0:x1]
            sec, own = self.second[y0:y1, x0:x1], self.owner[y0:y1, x0:x1]
            closer = m < near
            sec[...] = np.where(closer, near, np.minimum(sec, m))
            own[closer] = i
            near[closer] = m[closer]


NEAR_CELLS = 8  # coarse cells around a track's own box in which its hypotheses' points are looked up at once


class _OtherTracks:
    """The nearest surface of every track but track ``i`` as an (h, w) map that is only ever indexed: each
    lookup picks the nearest or, where track ``i`` owns it, the second nearest (no full map per track)."""

    def __init__(self, occluders: _Occluders, i: int):
        self.occluders, self.i = occluders, i
        self.shape = occluders.nearest.shape
        self._region = None  # (box, its map or False when it holds no surface), see :meth:`near`

    def __getitem__(self, index):
        occ = self.occluders
        return np.where(occ.owner[index] == self.i, occ.second[index], occ.nearest[index])

    def near(self, u: np.ndarray, v: np.ndarray, stride: int):
        """The other tracks' nearest surface (m) at pixels ``u``, ``v`` (int arrays of one shape) when they all
        lie within ``NEAR_CELLS`` coarse cells (of ``stride`` px) of track ``i``'s own box: an array of their
        shape, or False when no other surface lies in that region at all; None when some pixel lies outside it
        (look up with :meth:`at`). The region's map is cut once per frame and track."""
        if self._region is None:
            y0, y1, x0, x1 = self.occluders.boxes[self.i] if self.i >= 0 else (0, 0, 0, 0)
            if y1 <= y0:
                self._region = (0, 0, 0, 0), None
            else:
                h, w = self.shape
                y0, x0 = max(y0 - NEAR_CELLS, 0), max(x0 - NEAR_CELLS, 0)
                y1, x1 = min(y1 + NEAR_CELLS, h), min(x1 + NEAR_CELLS, w)
                crop = self[y0:y1, x0:x1]
                self._region = (y0, y1, x0, x1), crop if np.isfinite(crop).any() else False
        (y0, y1, x0, x1), crop = self._region
        if crop is None:
            return None
        r0, r1, c0, c1 = v.min() // stride, v.max() // stride, u.min() // stride, u.max() // stride
        if u.min() < 0 or v.min() < 0 or r0 < y0 or r1 >= y1 or c0 < x0 or c1 >= x1:
            return None
        if crop is False:
            return False
        return crop.reshape(-1).take((v // stride - y0) * crop.shape[1] + (u // stride - x0))

    def at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``self[rows, cols]`` for in-range integer arrays, by flat lookups."""
        occ, flat = self.occluders, rows * self.shape[1] + cols
        own = occ.owner.reshape(-1).take(flat)
        return np.where(own == self.i, occ.second.reshape(-1).take(flat), occ.nearest.reshape(-1).take(flat))


def _zbuffer(view: _View, pts: _Points, T_world: np.ndarray,
             cfg: TrackerConfig) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The nearest predicted surface (m) of world pose ``T_world`` (4, 4) at 1/``zbuffer_stride`` resolution, inf
    where none (all the class's model points splatted: dense enough to fill the silhouette at these strides),
    over the (y0, y1, x0, x1) box of its finite cells (of the (h, w) coarse image): (box-sized map, box)."""
    uf, vf, z = _dense_pixels(view, pts, T_world)
    ok = z > 1e-3
    s, (H, W) = cfg.zbuffer_stride, view.depth.shape
    u, v = np.rint(uf[ok]).astype(np.int64), np.rint(vf[ok]).astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    if not inside.any():
        return np.full((0, 0), np.inf), (0, 0, 0, 0)
    rows, cols = v[inside] // s, u[inside] // s
    y0, x0 = int(rows.min()), int(cols.min())
    zb = np.full((int(rows.max()) + 1 - y0, int(cols.max()) + 1 - x0), np.inf)
    np.minimum.at(zb.reshape(-1), (rows - y0) * zb.shape[1] + (cols - x0), z[ok][inside])  # flat: the fast path
    return zb, (y0, y0 + zb.shape[0], x0, x0 + zb.shape[1])


# ------------------------------------------------------------------------------------------------ trackers


def _as_view(depth, camera) -> _View | None:
    """A view of the frame, or None when it has no usable depth (None, or no finite measurement > 0); depth that
    ``check_depth`` rejects (another shape than the camera's, not floating point metres, negative, mostly beyond
    the camera's far plane) raises."""
    if depth is None:
        return None
    depth = check_depth(depth, camera.intrinsics.shape, what="a depth image", nonfinite="zero",
                        far=getattr(camera, "far", None))
    if not depth.max() > 0:
        return None
    T = camera.T_cam_world
    return _View(depth, camera.K, T[:3, :3], T[:3, 3], T, lens=camera.intrinsics if camera.intrinsics.dist else None)


class _Tracker:
    """What both trackers share: track bookkeeping, the class points, the per-frame loop."""

    name = "base"

    def __init__(self, config: TrackerConfig | None = None, catalog=None, seed: int = 0):

        self.config = config or TrackerConfig()
        self.catalog = catalog or load_catalog()
        self.rng = np.random.default_rng(seed)
        self._points: dict[str, _Points] = {}
        self.tracks: list[Track] = []
        self._state: dict[int, object] = {}
        self._low: dict[int, int] = {}
        self._held: dict[int, int] = {}  # frames in a row each track has been held while occluded
        self._floors: dict[int, float] = {}  # world z (m) each track's lowest model point may reach (:meth:`_floor`)
        self._next_id = 1

    def points(self, label: str) -> _Points:
        if label not in self._points:
            self._points[label] = _class_points(self.catalog.get(label), self.config.points)
        return self._points[label]

    # --- public interface

    def initialize(self, estimates, camera, depth=None) -> list[Track]:
        """Start one track per pose estimate (``PoseEstimate``s in the camera frame; estimates without a
        rotation or with ``status == "too_few_points"`` are skipped). Replaces any existing tracks."""
        self.tracks, self._state, self._low, self._held, self._floors, self._next_id = [], {}, {}, {}, {}, 1
        for est in estimates:
            self.add(est, camera)
        if depth is not None:
            self._refresh_scores(depth, camera)
        return list(self.tracks)

    def add(self, est, camera, track_id: int | None = None) -> Track | None:
        """Start (or, with ``track_id``, restart) a track from one pose estimate; None if it has no pose."""
        if not getattr(est, "has_rotation", True) or getattr(est, "status", "ok") == "too_few_points":
            return None
        self.catalog.get(est.label)  # an unknown class fails here, clearly
        T_world = camera.T_world_cam @ np.asarray(est.T_cam_obj, float)
        if track_id is None:
            track_id, self._next_id = self._next_id, self._next_id + 1
        track = Track(track_id, est.label, int(est.category_id), T_world, np.asarray(est.T_cam_obj, float),
                      np.zeros(6), float(getattr(est, "score", 1.0)))
        self._state[track_id] = self._init_state(T_world, self._floor(track_id, est.label, T_world, camera))
        self._low[track_id] = 0
        self._held[track_id] = 0
        self.tracks = [t for t in self.tracks if t.track_id != track_id] + [track]
        self.tracks.sort(key=lambda t: t.track_id)
        return track

    def _floor(self, track_id: int, label: str, T_world: np.ndarray, camera) -> float:
        """The lowest world height z (m) track ``track_id`` of class ``label`` (re)starting at world pose
        ``T_world`` (4, 4) is supported down to: its lowest model point where it first started less
        ``support_margin`` (-inf when that is None, or when ``camera.world_up`` is False: no up direction). A
        restart keeps the floor (a re-detected pose may be the one sunk into the table)."""
        margin = self.config.support_margin
        if margin is None or not getattr(camera, "world_up", True):
            return -np.inf
        if track_id not in self._floors:
            low = _lowest(self.points(label), T_world[None, :3, :3], T_world[None, :3, 3])[0]
            self._floors[track_id] = float(low) - margin
        return self._floors[track_id]

    def remove(self, track_id: int) -> None:
        self.tracks = [t for t in self.tracks if t.track_id != track_id]
        self._state.pop(track_id, None)
        self._low.pop(track_id, None)
        self._held.pop(track_id, None)
        self._floors.pop(track_id, None)

    def update(self, depth, camera, dt: float = 0.1) -> list[Track]:
        """Advance every tracking track by ``dt`` s and correct it with ``depth`` (H, W) m. A frame without
        usable depth (None, or no finite value > 0) marks every track lost."""
        if dt <= 0:
            raise ConfigError(f"expected a positive time step dt, found {dt}")
        view = _as_view(depth, camera)
        active = [t for t in self.tracks if t.status == "tracking"]
        if view is None:
            self.tracks = [replace(t, status="lost", score=0.0) if t.status == "tracking" else t for t in self.tracks]
            return list(self.tracks)
        predicted = {t.track_id: self._predict(self._state[t.track_id], dt) for t in active}
        view.occluders = self._occluders(view, active, predicted)
        new = {}
        states, pts = [predicted[t.track_id] for t in active], [self.points(t.label) for t in active]
        results = self._correct_all(states, view, pts)
        for t, (state, T_world, vel, score, occluded) in zip(active, results):
            status = self._status(t.track_id, score, occluded)
            if self._held[t.track_id]:  # occluded: held where it was (the correction saw only the occluder)
                state, T_world, vel = self._state[t.track_id], t.T_world_obj, t.velocity
            self._state[t.track_id] = state
            new[t.track_id] = replace(t, T_world_obj=T_world, T_cam_obj=view.T_cam_world @ T_world, velocity=vel,
                                      score=float(score), status=status, frames=t.frames + 1)
        self.tracks = [new.get(t.track_id, t) for t in self.tracks]
        return list(self.tracks)

    def _status(self, track_id: int, score: float, occluded: bool) -> str:
        """"tracking" or "lost" after a correction scoring ``score``: lost at 0 or after ``lost_frames`` low
        scores in a row, except while ``occluded`` (something in front hides the object), for at most
        ``hold_frames`` frames in a row: then the track is held where it was (``_held`` counts the frames; its
        low-score count paused)."""
        cfg = self.config
        held = self._held.get(track_id, 0) + 1 if occluded else 0
        self._held[track_id] = held if held <= cfg.hold_frames else 0
        if occluded and held <= cfg.hold_frames:
            return "tracking"
        low = self._low[track_id] + 1 if score < cfg.lost_score else 0
        self._low[track_id] = low
        return "lost" if (score == 0.0 or low >= cfg.lost_frames) else "tracking"

    def score(self, T_world_obj: np.ndarray, label: str, depth, camera) -> float:
        """Support score of one pose in a frame, others ignored (0 without depth)."""
        view = _as_view(depth, camera)
        if view is None:
            return 0.0
        T = np.asarray(T_world_obj, float)
        pts = self.points(label)
        pr = _project(view, pts, T[None, :3, :3], T[None, :3, 3], self.config, None,
                      _self_visible(view, pts, T, self.config))
        return float(_score(pr, self.config)[0])

    # --- shared helpers

    def _refresh_scores(self, depth, camera) -> None:
        self.tracks = [replace(t, score=self.score(t.T_world_obj, t.label, depth, camera)) for t in self.tracks]

    def _occluders(self, view: _View, active: list[Track], predicted: dict) -> np.ndarray | None:
        if len(active) < 2:
            return None
        maps = []
        for t in active:
            T = self._predicted_pose(predicted[t.track_id])
            maps.append(_zbuffer(view, self.points(t.label), T, self.config))
        s, (H, W) = self.config.zbuffer_stride, view.depth.shape
        return _Occluders(maps, ((H + s - 1) // s, (W + s - 1) // s))

    @staticmethod
    def _others(occluders: _Occluders | None, i: int) -> _OtherTracks | None:
        """Nearest surface of every track but track ``i`` (from the per-frame nearest / second nearest)."""
        if occluders is None:
            return None
        return _OtherTracks(occluders, i)

    def _damping(self, dt: float) -> float:
        return self.config.damping ** (dt / 0.1)

    # --- per tracker
    def _init_state(self, T_world: np.ndarray, floor: float):
        """The state of a track starting at world pose ``T_world`` (4, 4), supported down to ``floor`` (m)."""
        raise NotImplementedError

    def _predict(self, state, dt: float):
        raise NotImplementedError

    def _mean_pose(self, state) -> np.ndarray:
        raise NotImplementedError

    def _predicted_pose(self, state) -> np.ndarray:
        """The mean pose of a state ``_predict`` returned."""
        return self._mean_pose(state)

    def _correct(self, state, view: _View, pts: _Points, others):
        raise NotImplementedError

    def _correct_all(self, states: list, view: _View, pts: list[_Points]) -> list[tuple]:
        """``_correct`` of every active track (in ``update``'s order; track ``i`` sees the others' surfaces)."""
        return [self._correct(s, view, p, self._others(view.occluders, i)) for i, (s, p) in enumerate(zip(states, pts))]


@dataclass
class _Particles:
    R: np.ndarray  # (N, 3, 3) world
    t: np.ndarray  # (N, 3)
    v: np.ndarray  # (N, 3) m/s
    w: np.ndarray  # (N, 3) rad/s
    weights: np.ndarray  # (N,)
    mean: np.ndarray  # (4, 4) the last estimate
    prior: np.ndarray | None = None  # (4, 4) the mean of the predicted cloud, set by ``_predict``
    floor: float = -np.inf  # world z (m) the lowest model point may reach (``TrackerConfig.support_margin``)


class ParticleTracker(_Tracker):
    """Per object ``particles`` pose-and-velocity hypotheses (see the module docstring).

    Per step the perturbation is, for a share ``1 - wide_share`` of the particles, ``pos_noise`` m and
    ``rot_noise`` rad (accuracy), for the rest ``wide_scale`` times larger (fast motion, recovery).

    With ``refine_iterations`` > 0 the weighted mean is then refined by that many robust Gauss-Newton steps on
    the point-to-plane residuals of its projected points (:func:`_refine_pose`, a prior of ``refine_prior``
    (m, rad) about the mean), which is the estimate, and the whole cloud is moved by the correction: the
    particles find the basin, the refinement its bottom. (Measured on the moving protocol and dropped: feeding
    the correction into the particles' velocities as well, an alpha-beta filter, let slow drifts run away;
    keeping the mean when the observation model finds it more likely than the refined pose, and a prior as
    narrow as the cloud's spread, both lost accuracy.)"""

    name = "particle"

    def __init__(self, config: TrackerConfig | None = None, catalog=None, seed: int = 0, particles: int = 150,
                 pos_noise: float = 0.001, rot_noise: float = 0.01, vel_noise: float = 0.01,
                 wide_share: float = 0.2, wide_scale: float = 5.0, resample_ess: float = 0.5,
                 refine_iterations: int = 2, refine_prior: tuple[float, float] = (0.01, 0.1)):
        super().__init__(config, catalog, seed)
        if particles < 2:
            raise ConfigError(f"expected at least 2 particles, found {particles}")
        if refine_iterations < 0:
            raise ConfigError(f"expected refine_iterations >= 0, found {refine_iterations}")
        self.n = int(particles)
        self.pos_noise, self.rot_noise, self.vel_noise = pos_noise, rot_noise, vel_noise
        self.wide_share, self.wide_scale, self.resample_ess = wide_share, wide_scale, resample_ess
        self.refine_iterations, self.refine_prior = int(refine_iterations), tuple(refine_prior)

    def _init_state(self, T_world, floor):
        n = self.n
        R = np.repeat(T_world[None, :3, :3], n, 0)
        t = np.repeat(T_world[None, :3, 3], n, 0)
        return _Particles(R, t, np.zeros((n, 3)), np.zeros((n, 3)), np.full(n, 1.0 / n), T_world.copy(), None, floor)

    def _predict(self, s: _Particles, dt: float) -> _Particles:
        n, rng = self.n, self.rng
        scale = np.where(rng.random(n) < self.wide_share, self.wide_scale, 1.0)[:, None]
        damp = self._damping(dt)
        sd = np.array([self.vel_noise, self.vel_noise * 5, self.pos_noise, self.rot_noise])
        noise = sd[:, None, None] * rng.standard_normal((4, n, 3)) * scale  # the draws of four rng.normal calls
        v = s.v * damp + noise[0]
        w = s.w * damp + noise[1]
        t = s.t + v * dt + noise[2]
        dR = exp_so3(w * dt + noise[3])
        # rotate about the object's origin: R' = dR R (world-frame increment)
        out = _Particles(dR @ s.R, t, v, w, s.weights, s.mean, None, s.floor)
        out.prior = self._mean_pose(out)
        return out

    def _predicted_pose(self, s: _Particles) -> np.ndarray:
        return s.prior

    def _mean_pose(self, s: _Particles) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = mean_rotation(s.R, s.weights)
        T[:3, 3] = s.weights @ s.t
        return T

    def _correct(self, s: _Particles, view: _View, pts: _Points, others):
        """One track on its own (the reference of :meth:`_correct_all`, which refines all tracks at once)."""
        cfg = self.config
        s, pts, T = self._weigh(s, view, pts, others)
        T_ref = T
        if self.refine_iterations:
            T_ref = _refine_pose(view, pts, T, cfg, others, self.refine_iterations, self.refine_prior)
        T_ref = _supported(T_ref, pts, s.floor)
        pr = _project_fast(view, pts, T_ref[None, :3, :3], T_ref[None, :3, 3], cfg, others, normals=False)
        return (*self._finish(s, T, T_ref, float(_score(pr, cfg)[0])), bool(_occluded(pr, cfg)[0]))

    def _correct_all(self, states: list, view: _View, pts: list[_Points]) -> list[tuple]:
        """Every track weighed on its own, then all refined and scored in one stacked computation
        (:func:`_refine_poses`, :func:`_project_stacked`): what :meth:`_correct` does per track, with the array
        overhead paid once per frame instead of once per track."""
        cfg = self.config
        weighed = [self._weigh(s, view, p, self._others(view.occluders, i))
                   for i, (s, p) in enumerate(zip(states, pts))]
        if not weighed:
            return []
        st = _stack([p for _, p, _ in weighed])
        T = np.stack([T for _, _, T in weighed])
        T_ref = T
        if self.refine_iterations:
            T_ref = _refine_poses(view, st, T, cfg, view.occluders, self.refine_iterations, self.refine_prior)
        T_est = [_supported(T_ref[k] if self.refine_iterations else T_k, p, s.floor)
                 for k, (s, p, T_k) in enumerate(weighed)]
        pr = _project_stacked(view, st, np.stack(T_est), cfg, view.occluders)
        scores, occluded = _score_stacked(pr, st, cfg), _occluded(pr, cfg, st.track, st.n)
        return [(*self._finish(s, T_k, T_est[k], float(scores[k])), bool(occluded[k]))
                for k, (s, _, T_k) in enumerate(weighed)]

    def _weigh(self, s: _Particles, view: _View, pts: _Points, others) -> tuple[_Particles, _Points, np.ndarray]:
        """The cloud with this frame's weights, the points it may show and its weighted mean pose (4, 4)."""
        cfg = self.config
        pts = _seen_subset(view, pts, s.prior, cfg)  # the hypotheses are close to their mean
        # tempered: the mean over a hypothesis' facing points, counted as ``effective_points`` independent ones
        total = _hypothesis_loglik(_project_fast(view, pts, s.R, s.t, cfg, others, normals=False), cfg)
        logw = np.log(np.maximum(s.weights, 1e-300)) + total + self._support_penalty(s, pts)
        logw -= logw.max()
        w = np.exp(logw)
        w /= w.sum()
        s = _Particles(s.R, s.t, s.v, s.w, w, s.mean, None, s.floor)
        return s, pts, self._mean_pose(s)

    def _support_penalty(self, s: _Particles, pts: _Points) -> np.ndarray | float:
        """(N,) log-weight penalty of hypotheses whose lowest model point lies under the track's ``floor``:
        -0.5 (excess / ``support_sigma``)^2 (0 when ``support_margin`` is None)."""
        if not np.isfinite(s.floor):
            return 0.0
        excess = np.maximum(s.floor - _lowest(pts, s.R, s.t), 0.0) / self.config.support_sigma
        return -0.5 * excess * excess

    def _finish(self, s: _Particles, T: np.ndarray, T_ref: np.ndarray, score: float):
        """The cloud moved by the refinement ``T -> T_ref``, its velocity estimate, resampled when needed."""
        if T_ref is not T:
            s = self._moved(s, T, T_ref)
        w = s.weights
        vel = np.concatenate([w @ s.v, w @ s.w])
        if 1.0 / np.sum(w * w) < self.resample_ess * self.n:
            s = self._resample(s)
        s.mean = T_ref
        return s, T_ref, vel, score

    @staticmethod
    def _moved(s: _Particles, T_from: np.ndarray, T_to: np.ndarray) -> _Particles:
        """The cloud moved by the correction ``T_from -> T_to`` (translation, and rotation about each
        particle's origin)."""
        d_R = T_to[:3, :3] @ T_from[:3, :3].T
        return _Particles(d_R @ s.R, s.t + (T_to[:3, 3] - T_from[:3, 3]), s.v, s.w, s.weights, s.mean, None,
                          s.floor)

    def _resample(self, s: _Particles) -> _Particles:
        """Systematic resampling (one uniform draw)."""
        n = self.n
        positions = (self.rng.random() + np.arange(n)) / n
        idx = np.minimum(np.searchsorted(np.cumsum(s.weights), positions), n - 1)
        return _Particles(s.R[idx], s.t[idx], s.v[idx], s.w[idx], np.full(n, 1.0 / n), s.mean, None, s.floor)


def _supported(T: np.ndarray, pts: _Points, floor: float) -> np.ndarray:
    """World pose ``T`` (4, 4) lifted straight up (world z) until its lowest model point is at ``floor`` (m) when
    it lies below it; ``T`` itself otherwise (the support constraint, ``TrackerConfig.support_margin``)."""
    if not np.isfinite(floor):
        return T
    excess = floor - float(_lowest(pts, T[None, :3, :3], T[None, :3, 3])[0])
    if excess <= 0:
        return T
    T = T.copy()
    T[2, 3] += excess
    return T


def _refine_pose(view: _View, pts: _Points, T: np.ndarray, cfg: TrackerConfig, others,
                iterations: int = 2, prior: tuple[float, float] = (0.01, 0.1)) -> np.ndarray:
    """``T`` (4, 4) world pose refined by ``iterations`` robust Gauss-Newton steps on the point-to-plane
    residuals between its projected points ``pts`` (already those it may show, :func:`_seen_subset`) and the
    back-projected observed depth at their pixels, each weighted by its posterior probability of being an
    inlier and tempered to ``effective_points``, with a Gaussian prior of ``prior`` = (m, rad) standard
    deviations about ``T`` (it keeps directions the data do not fix, a sphere's rotation, where they were).
    Too few measured points (< 6) leave the pose as it is."""
    P_inv = np.diag([prior[0] ** -2] * 3 + [prior[1] ** -2] * 3)
    x = np.zeros(6)
    for _ in range(iterations):
        Tx = _apply(T, x)
        pr = _project_fast(view, pts, Tx[None, :3, :3], Tx[None, :3, 3], cfg, others)
        terms = _point_to_plane(view, pr, Tx, cfg)
        if terms is None:
            break
        J, r, W = terms
        JtW = J.T * (W * (cfg.effective_points / max(len(r), cfg.effective_points)))
        dx = np.linalg.solve(P_inv + JtW @ J, -JtW @ r - P_inv @ x)
        x = x + dx
        if np.linalg.norm(dx[:3]) < 1e-5 and np.linalg.norm(dx[3:]) < 1e-4:
            break
    return _apply(T, x)


def _point_to_plane(view: _View, pr: _Projection, T: np.ndarray, cfg: TrackerConfig):
    """Robust point-to-plane terms of a one-pose projection ``pr`` (with normals) of pose ``T`` (4, 4, world):
    over its measured points, the residuals ``r`` (m,) m between the model surface and the back-projected
    observed depth along the normals, their Jacobian ``J`` (m, 6) with respect to a world-frame perturbation
    (translation m, rotation rad about the object's origin) and weights ``W`` (m,) 1/m^2 (posterior inlier
    probability / variance, not tempered); None when fewer than 6 points are measured."""
    m = np.flatnonzero(pr.measured[0])
    if len(m) < 6:
        return None
    p, n = pr.p_cam[0].T[:, m], pr.n_cam[0][m].T  # (3, m) camera frame
    r, w = _robust_residuals(view, pr, m, p, n, cfg)
    a = p - (view.R_cw @ T[:3, 3] + view.t_cw)[:, None]  # lever arm from the object's origin, camera frame
    axn = np.stack([a[1] * n[2] - a[2] * n[1], a[2] * n[0] - a[0] * n[2], a[0] * n[1] - a[1] * n[0]])
    Jt = np.empty((6, len(m)))
    Jt[:3], Jt[3:] = view.R_cw.T @ -n, view.R_cw.T @ -axn  # d r / d(translation, rotation), world frame
    return Jt.T, r, w


@dataclass(frozen=True, eq=False)
class _Stacked:
    """The likelihood points of n tracks stacked in track order: ``points``, ``normals`` (P, 3) model frame,
    ``track`` (P,) the index (0..n-1) of each point's track."""

    points: np.ndarray
    normals: np.ndarray
    track: np.ndarray
    n: int


def _stack(pts: list[_Points]) -> _Stacked:
    track = np.repeat(np.arange(len(pts)), [len(p.points) for p in pts])
    return _Stacked(np.concatenate([p.points for p in pts]), np.concatenate([p.normals for p in pts]), track, len(pts))


class _StackedOthers:
    """"Every track but the point's own" for stacked points (:func:`_hidden`'s interface): ``track`` (P,)."""

    def __init__(self, occluders: _Occluders, track: np.ndarray):
        self.occluders, self.track, self.shape = occluders, track, occluders.nearest.shape

    def near(self, u, v, stride):
        return None

    def at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        occ, flat = self.occluders, rows * self.shape[1] + cols
        own = occ.owner.reshape(-1).take(flat)
        return np.where(own == self.track, occ.second.reshape(-1).take(flat), occ.nearest.reshape(-1).take(flat))


def _project_stacked(view: _View, st: _Stacked, T_w: np.ndarray, cfg: TrackerConfig,
                     occluders: _Occluders | None) -> _Projection:
    """(1, P) projection of stacked points, track k's at world pose ``T_w[k]`` ((n, 4, 4)), each seeing the other
    tracks' surfaces: :func:`_project_fast` of every track at its pose, concatenated (``tests/test_track_fast.py``)."""
    R_c = view.R_cw @ T_w[:, :3, :3]
    t_c = T_w[:, :3, 3] @ view.R_cw.T + view.t_cw
    Rp = R_c[st.track]
    p = np.einsum("pij,pj->pi", Rp, st.points) + t_c[st.track]  # (P, 3)
    n = np.einsum("pij,pj->pi", Rp, st.normals)
    t_obj = np.einsum("kji,kj->ki", R_c, t_c)[st.track]  # as :func:`_camera_points`
    ndot = np.einsum("pi,pi->p", st.normals, t_obj) + np.einsum("pi,pi->p", st.normals, st.points)
    z = p[:, 2]
    front = z > 1e-3
    facing = (ndot < 0) & front
    zs = z if front.all() else np.where(front, z, 1.0)
    K, (H, W) = view.K, view.depth.shape
    uf, vf = _pixels(view, p[:, 0], p[:, 1], zs)
    u, v = np.rint(uf).astype(np.int64), np.rint(vf).astype(np.int64)
    inside = facing & (u.view(np.uint64) < W) & (v.view(np.uint64) < H)
    z_obs = np.where(inside, view.flat.take(np.where(inside, v * W + u, 0)), 0.0)
    expected = inside
    if occluders is not None:
        expected = inside & ~_hidden(_StackedOthers(occluders, st.track), u, v, inside, z, z_obs, cfg)
    measured = expected & (z_obs > 0)
    return _Projection(z[None], z_obs[None], facing[None], expected[None], measured[None], u[None], v[None], p[None],
                       n[None], float(np.sqrt(K[0, 0] * K[1, 1])))


def _score_stacked(pr: _Projection, st: _Stacked, cfg: TrackerConfig) -> np.ndarray:
    """(n,) :func:`_score` of each track in a stacked projection."""
    def count(mask):
        return np.bincount(st.track[mask[0]], minlength=st.n)

    n_facing, n_exp = count(pr.facing), count(pr.expected)
    inl = count(pr.measured & (np.abs(pr.z_obs - pr.z_pred) < cfg.inlier_m))
    support = n_exp / np.maximum(n_facing, 1)
    score = inl / np.maximum(n_exp, 1) * np.minimum(1.0, support / 0.5)
    return np.where(support >= cfg.min_support, score, 0.0)


def _refine_poses(view: _View, st: _Stacked, T: np.ndarray, cfg: TrackerConfig, occluders: _Occluders | None,
                  iterations: int = 2, prior: tuple[float, float] = (0.01, 0.1)) -> np.ndarray:
    """:func:`_refine_pose` of n tracks' poses ``T`` (n, 4, 4) at once on their stacked points: each track's
    normal equations summed over its own points, each track stopping where it would alone (fewer than 6
    measured points, or converged); the same poses up to rounding (``tests/test_track_fast.py``)."""
    P_inv = np.diag([prior[0] ** -2] * 3 + [prior[1] ** -2] * 3)
    x, live = np.zeros((len(T), 6)), np.ones(len(T), bool)
    for _ in range(iterations):
        Tx = _apply_many(T, x)
        J, r, W, k = _point_to_plane_stacked(view, _project_stacked(view, st, Tx, cfg, occluders), st, Tx, cfg)
        m_k = np.bincount(k, minlength=len(T))
        live &= m_k >= 6
        if not live.any():
            break
        W = W * (cfg.effective_points / np.maximum(m_k, cfg.effective_points))[k]
        own = (k[None, :] == np.arange(len(T))[:, None]) * W  # (n, m): each track's weighted points
        A = P_inv + (own[:, None, :] * J.T[None]) @ J  # (n, 6, 6)
        dx = np.linalg.solve(A, (-(own * r) @ J - x @ P_inv)[..., None])[..., 0]
        dx[~live] = 0.0
        x = x + dx
        live &= ~((np.linalg.norm(dx[:, :3], axis=1) < 1e-5) & (np.linalg.norm(dx[:, 3:], axis=1) < 1e-4))
        if not live.any():
            break
    return _apply_many(T, x)


def _robust_residuals(view: _View, pr: _Projection, m: np.ndarray, p: np.ndarray, n: np.ndarray,
                      cfg: TrackerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Point-to-plane residuals ``r`` (m,) m of the measured points ``m`` (indices into ``pr``'s one row) between
    the model surface (points ``p`` and normals ``n``, (3, m) camera frame) and the observed depth back-projected
    along each pixel's ray, and their weights (m,) 1/m^2 (posterior inlier probability / variance)."""
    z_pred, z_obs = pr.z_pred[0][m], pr.z_obs[0][m]
    q = _rays(view, pr.u[0][m], pr.v[0][m]) * z_obs  # observed points (3, m)
    r = ((q - p) * n).sum(0)  # point-to-plane residual (m)
    z = np.maximum(z_pred, 0.1)
    noise, foot = cfg.sigma0 + cfg.sigma_k * z_pred * z_pred, cfg.pixel_sigma / pr.f * z_pred
    var = noise * noise + foot * foot
    g = (1 - cfg.p_occluded - cfg.p_outlier) * np.exp(-0.5 * (r * r / var)) / np.sqrt(2 * np.pi * var)
    return r, g / (g + cfg.p_outlier / cfg.depth_range + cfg.p_occluded / z) / var


def _point_to_plane_stacked(view: _View, pr: _Projection, st: _Stacked, T: np.ndarray, cfg: TrackerConfig):
    """:func:`_point_to_plane` of a stacked projection (track k at pose ``T[k]``) over all its measured points:
    (m, 6) ``J``, (m,) ``r`` and ``W`` and (m,) ``k``, each point's track index."""
    m = np.flatnonzero(pr.measured[0])
    k = st.track[m]
    p, n = pr.p_cam[0][m].T, pr.n_cam[0][m].T  # (3, m) camera frame
    r, w = _robust_residuals(view, pr, m, p, n, cfg)
    origin = T[:, :3, 3] @ view.R_cw.T + view.t_cw  # (n, 3) object origins, camera frame
    a = p - origin[k].T  # lever arms (3, m)
    axn = np.stack([a[1] * n[2] - a[2] * n[1], a[2] * n[0] - a[0] * n[2], a[0] * n[1] - a[1] * n[0]])
    Jt = np.empty((6, len(m)))
    Jt[:3], Jt[3:] = view.R_cw.T @ -n, view.R_cw.T @ -axn  # d r / d(translation, rotation), world frame
    return Jt.T, r, w, k


def _apply_many(T0: np.ndarray, x: np.ndarray) -> np.ndarray:
    """:func:`_apply` of n poses (n, 4, 4) and error states (n, 6)."""
    T = T0.copy()
    T[:, :3, 3] += x[:, :3]
    T[:, :3, :3] = exp_so3(x[:, 3:6]) @ T0[:, :3, :3]
    return T


@dataclass
class _Gaussian:
    T: np.ndarray  # (4, 4) world mean pose
    vel: np.ndarray  # (6,) linear, angular
    P: np.ndarray  # (12, 12) covariance of (dt, dtheta, v, w), world frame


class GaussianTracker(_Tracker):
    """Iterated EKF per object (see the module docstring): ``iterations`` Gauss-Newton steps per frame;
    process noise ``pos_noise`` m, ``rot_noise`` rad, ``vel_noise`` (m/s, rad/s) per 0.1 s."""

    name = "gaussian"

    def __init__(self, config: TrackerConfig | None = None, catalog=None, seed: int = 0, iterations: int = 4,
                 pos_noise: float = 0.004, rot_noise: float = 0.04, vel_noise: float = 0.1,
                 init_pos: float = 0.01, init_rot: float = 0.1):
        super().__init__(config, catalog, seed)
        self.iterations = int(iterations)
        self.pos_noise, self.rot_noise, self.vel_noise = pos_noise, rot_noise, vel_noise
        self.init_pos, self.init_rot = init_pos, init_rot

    def _init_state(self, T_world, floor):
        var = np.r_[[self.init_pos**2] * 3, [self.init_rot**2] * 3, [self.vel_noise**2] * 3,
                    [(self.vel_noise * 5) ** 2] * 3]
        return _Gaussian(T_world.copy(), np.zeros(6), np.diag(var))

    def _predict(self, s: _Gaussian, dt: float) -> _Gaussian:
        damp = self._damping(dt)
        T = s.T.copy()
        T[:3, 3] += s.vel[:3] * dt
        T[:3, :3] = exp_so3(s.vel[3:] * dt)[0] @ T[:3, :3]
        F = np.eye(12)
        F[:6, 6:] = np.eye(6) * dt
        F[6:, 6:] *= damp
        k = dt / 0.1
        q = np.r_[[self.pos_noise**2] * 3, [self.rot_noise**2] * 3, [self.vel_noise**2] * 3,
                  [(self.vel_noise * 5) ** 2] * 3] * k
        return _Gaussian(T, s.vel * damp, F @ s.P @ F.T + np.diag(q))

    def _mean_pose(self, s: _Gaussian) -> np.ndarray:
        return s.T

    def _correct(self, s: _Gaussian, view: _View, pts: _Points, others):
        cfg = self.config
        T0, vel0 = s.T, s.vel
        P_inv = np.linalg.inv(s.P)
        x = np.zeros(12)  # error state relative to the prediction: (dt, dtheta, dv, dw)
        A = None
        for _ in range(self.iterations):
            T = _apply(T0, x)
            pr = _project_fast(view, pts, T[None, :3, :3], T[None, :3, 3], cfg, others,
                               _self_visible_fast(view, pts, T, cfg))
            terms = _point_to_plane(view, pr, T, cfg)
            if terms is None:
                break
            J6, r, W = terms
            J = np.zeros((len(r), 12))
            J[:, :6] = J6  # world-frame perturbation
            W = W * (cfg.effective_points / max(len(r), cfg.effective_points))
            # Gauss-Newton on prior + robust measurements; the residual linearised about the current x
            A = P_inv + J.T @ (J * W[:, None])
            dx = np.linalg.solve(A, -J.T @ (W * r) - P_inv @ x)
            x = x + dx
            if np.linalg.norm(dx[:3]) < 1e-5 and np.linalg.norm(dx[3:6]) < 1e-4:
                break
        T = _apply(T0, x)
        # posterior covariance from the last linearisation (or the prior when nothing was measured)
        pr = _project_fast(view, pts, T[None, :3, :3], T[None, :3, 3], cfg, others,
                           _self_visible_fast(view, pts, T, cfg), normals=False)
        P = s.P if A is None else np.linalg.inv(A)
        vel = vel0 + x[6:]
        score = float(_score(pr, cfg)[0])
        return _Gaussian(T, vel, 0.5 * (P + P.T)), T, vel, score, bool(_occluded(pr, cfg)[0])


def _apply(T0: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Pose ``T0`` moved by the world-frame error state's translation ``x[:3]`` and rotation ``x[3:6]``
    (about the object's origin)."""
    T = T0.copy()
    T[:3, 3] = T0[:3, 3] + x[:3]
    T[:3, :3] = _rotation(*x[3:6]) @ T0[:3, :3]
    return T


def _rotation(wx: float, wy: float, wz: float) -> np.ndarray:
    """(3, 3) rotation of one rotation vector (rad), :func:`exp_so3` in scalar arithmetic (no array overhead)."""
    th = math.sqrt(wx * wx + wy * wy + wz * wz)
    if th < 1e-12:
        return np.eye(3)
    x, y, z = wx / th, wy / th, wz / th
    s, c = math.sin(th), math.cos(th)
    C = 1.0 - c
    return np.array([[c + C * x * x, C * x * y - s * z, C * x * z + s * y],
                     [C * x * y + s * z, c + C * y * y, C * y * z - s * x],
                     [C * x * z - s * y, C * y * z + s * x, c + C * z * z]])
