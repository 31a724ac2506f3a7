"""Lens distortion, OpenCV's model: distorted projection, its inverse, and the maps that turn an ideal pinhole
render into the distorted image.

The model (OpenCV's ``projectPoints`` with ``distCoeffs = (k1, k2, p1, p2, k3)``): a camera-frame point (X, Y, Z)
has normalized coordinates ``x = X/Z, y = Y/Z``, ``r2 = x^2 + y^2`` and lands at

    x_d = x (1 + k1 r2 + k2 r2^2 + k3 r2^3) + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y (1 + k1 r2 + k2 r2^2 + k3 r2^3) + p1 (r2 + 2 y^2) + 2 p2 x y
    (u, v) = (fx x_d + cx, fy y_d + cy)            (pixel centres at integers, as everywhere in tablesim)

Rendering with distortion (``tablesim.render``): MuJoCo draws an ideal pinhole image on a canvas a little larger
than the image (:func:`ideal_camera`: the same focal lengths, wide enough that every distorted pixel's ray
falls inside it with ``RENDER_MARGIN_PX`` to spare); :class:`LensMaps` then gives each distorted pixel its
source position in that canvas (what ``cv2.initUndistortRectifyMap`` computes the other way round): rgb is
sampled there bilinearly, depth, instance ids and masks take the nearest canvas pixel (never a blend of depths
or ids), so depth stays the planar z of a surface point seen within half a canvas pixel of the pixel's ray, and
ids and depth come from the same canvas pixel.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics, dist_coefficients
from tablesim.geometry import backproject as pinhole_backproject
from tablesim.geometry import project as pinhole_project

#: px of ideal canvas kept around the outermost distorted ray (room for the bilinear rgb sample).
RENDER_MARGIN_PX = 2
#: Undistortion iterations (``cv2.undistortPoints``' criteria) stop at this many or this change (normalized units).
UNDISTORT_ITERATIONS, UNDISTORT_EPS = 100, 1e-12
#: px: a pixel whose undistorted ray, distorted again, lands farther than this from it is where the model folds
#: (it is not invertible there): such coefficients are refused.
ROUND_TRIP_TOL_PX = 1e-3


def distort_normalized(xy: np.ndarray, dist) -> np.ndarray:
    """(n, 2) distorted normalized coordinates of (n, 2) ideal normalized ones ``xy`` (the model above)."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack(distort_xy(xy[:, 0], xy[:, 1], dist), axis=1)


def distort_xy(x, y, dist):
    """``(x_d, y_d)`` distorted normalized coordinates of ideal ones ``x``, ``y`` (arrays of one shape, any
    library with elementwise arithmetic: numpy, torch), the model above; ``(x, y)`` themselves for no lens."""
    d = dist_coefficients(dist)
    if not d:
        return x, y
    k1, k2, p1, p2, k3 = d
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def canvas_bounds(intr: CameraIntrinsics) -> tuple[float, float, float, float]:
    """``(x_min, x_max, y_min, y_max)``: the ideal normalized coordinates inside the ideal canvas of ``intr``
    (:func:`ideal_camera`; the rays :func:`in_view` accepts); infinite for a pinhole camera."""
    if not intr.dist:
        return (-np.inf, np.inf, -np.inf, np.inf)
    ideal = ideal_camera(intr)
    return (-ideal.cx / ideal.fx, (ideal.width - 1 - ideal.cx) / ideal.fx, -ideal.cy / ideal.fy,
            (ideal.height - 1 - ideal.cy) / ideal.fy)


def project(intr: CameraIntrinsics, points_cam: np.ndarray) -> np.ndarray:
    """Pixel coordinates (n, 2) as (u, v) of camera-frame points (n, 3) with z > 0, through the lens of ``intr``
    (exactly ``geometry.project(intr.K, points)`` for a pinhole camera)."""
    return project_K(intr.K, points_cam, intr.dist)


def project_K(K: np.ndarray, points_cam: np.ndarray, dist=()) -> np.ndarray:
    """:func:`project` for a 3x3 ``K`` (px) and lens coefficients ``dist`` (OpenCV's ``k1, k2, p1, p2, k3``;
    ``()``: a pinhole camera, ``geometry.project``)."""
    if not dist_coefficients(dist):
        return pinhole_project(K, points_cam)
    K = np.asarray(K, dtype=np.float64)
    P = np.asarray(points_cam, dtype=np.float64)
    xy = distort_normalized(P[:, :2] / P[:, 2:3], dist)
    return np.stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], axis=1)


def in_view(intr: CameraIntrinsics, points_cam: np.ndarray) -> np.ndarray:
    """(n,) bool: the camera-frame points (n, 3) in front of the camera whose rays fall inside the ideal canvas of
    ``intr`` (:func:`ideal_camera`), the only rays its pixels see; the polynomial model is meaningless beyond
    them (far outside the image it can bend a ray back into it). All points in front for a pinhole camera."""
    P = np.asarray(points_cam, dtype=np.float64)
    front = P[:, 2] > 1e-9
    if not intr.dist:
        return front
    ideal = ideal_camera(intr)
    uv = pinhole_project(ideal.K, np.where(front[:, None], P, 1.0))
    return front & (uv[:, 0] >= 0) & (uv[:, 0] <= ideal.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= ideal.height - 1)


def undistort_normalized(intr: CameraIntrinsics, uv: np.ndarray) -> np.ndarray:
    """(n, 2) ideal normalized coordinates ``(X/Z, Y/Z)`` of the rays seen at (n, 2) pixels ``uv`` of ``intr``
    (``cv2.undistortPoints`` with ``criteria``; ``K^-1 uv`` for a pinhole camera)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if not intr.dist:
        return np.stack([(uv[:, 0] - intr.cx) / intr.fx, (uv[:, 1] - intr.cy) / intr.fy], axis=1)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, UNDISTORT_ITERATIONS, UNDISTORT_EPS)
    out = cv2.undistortPoints(uv.reshape(-1, 1, 2), intr.K, np.asarray(intr.dist, np.float64), None, None, None,
                              criteria)
    return out.reshape(-1, 2).astype(np.float64)


def backproject(depth: np.ndarray, intr: CameraIntrinsics, mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points (n, 3) in metres of the pixels with depth > 0 (and in ``mask`` if given), row-major
    order; each pixel's ray undistorted (:func:`undistort_normalized`) when ``intr`` has distortion (else
    ``geometry.backproject``'s points exactly). ``depth``: (H, W) float planar z in metres."""
    if not intr.dist:
        return pinhole_backproject(depth, intr.K, mask)
    valid = depth > 0
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float64)
    xy = undistort_normalized(intr, np.stack([u, v], axis=1).astype(np.float64))
    return np.stack([xy[:, 0] * z, xy[:, 1] * z, z], axis=1)


def undistort_grid(intr: CameraIntrinsics) -> np.ndarray:
    """(H, W, 2) ideal normalized coordinates of every pixel centre of ``intr``; a ConfigError where the
    coefficients fold the image (a pixel whose ray does not distort back onto it)."""
    H, W = intr.height, intr.width
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    xy = undistort_normalized(intr, uv)
    back = project(intr, np.column_stack([xy, np.ones(len(xy))]))
    err = np.linalg.norm(back - uv, axis=1)
    if not np.all(err <= ROUND_TRIP_TOL_PX):
        k = int(np.argmax(np.where(np.isfinite(err), err, np.inf)))
        raise ConfigError(f"camera distortion {list(intr.dist)}: expected a lens model invertible over the "
                          f"{W}x{H} image, found pixel {uv[k].tolist()} whose ray distorts back {err[k]:.3g} px "
                          "away (the coefficients fold the image there)")
    return xy.reshape(H, W, 2)


def ideal_camera(intr: CameraIntrinsics, margin: int = RENDER_MARGIN_PX) -> CameraIntrinsics:
    """The pinhole camera (no distortion) MuJoCo renders for the distorted ``intr``: the same focal lengths, a
    canvas holding the ray of every pixel of ``intr`` at least ``margin`` px inside it; ``intr`` itself when it
    has no distortion."""
    return lens_maps(intr, margin).ideal if intr.dist else intr


@dataclass(frozen=True, eq=False)
class LensMaps:
    """For each pixel (v, u) of the distorted image ``camera``, its source in the ideal canvas ``ideal``:
    ``map_u``, ``map_v`` (H, W) float32 sub-pixel positions and ``rows``, ``cols`` (H, W) int64 nearest pixels;
    ``rays`` (H, W, 2) float64 the ideal normalized coordinates ``(X/Z, Y/Z)`` each pixel sees."""

    camera: CameraIntrinsics
    ideal: CameraIntrinsics
    rays: np.ndarray = field(repr=False)
    map_u: np.ndarray = field(repr=False)
    map_v: np.ndarray = field(repr=False)
    rows: np.ndarray = field(repr=False)
    cols: np.ndarray = field(repr=False)

    def linear(self, image: np.ndarray) -> np.ndarray:
        """(H, W, ...) of an (H', W', ...) ideal canvas image (rgb), bilinear (``cv2.remap``)."""
        return cv2.remap(image, self.map_u, self.map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def nearest(self, image: np.ndarray) -> np.ndarray:
        """(..., H, W) of an (..., H', W') ideal canvas image (depth, ids, a stack of masks): each pixel the
        nearest canvas pixel's value, never a blend."""
        image = np.ascontiguousarray(image)
        lead = image.shape[:-2]
        flat = image.reshape(lead + (-1,))
        return np.take(flat, self.flat, axis=-1).reshape(lead + self.rows.shape)

    @functools.cached_property
    def flat(self) -> np.ndarray:
        """(H W,) int64 row-major canvas index of each pixel's nearest canvas pixel (``rows``, ``cols``)."""
        return (self.rows * self.ideal.width + self.cols).ravel()


@functools.lru_cache(maxsize=8)
def lens_maps(intr: CameraIntrinsics, margin: int = RENDER_MARGIN_PX) -> LensMaps:
    """The :class:`LensMaps` of a distorted camera ``intr`` (computed once per camera and process)."""
    if not intr.dist:
        raise ConfigError(f"expected a camera with lens distortion for lens maps, found none in {intr}")
    xy = undistort_grid(intr)
    lo, hi = xy.reshape(-1, 2).min(0), xy.reshape(-1, 2).max(0)
    f = np.array([intr.fx, intr.fy])
    c = margin - f * lo  # the outermost ray lands `margin` px inside the canvas
    size = np.ceil(f * (hi - lo) + 2 * margin).astype(int) + 1
    ideal = CameraIntrinsics(int(size[0]), int(size[1]), intr.fx, intr.fy, float(c[0]), float(c[1]))
    mu = (intr.fx * xy[..., 0] + ideal.cx).astype(np.float32)
    mv = (intr.fy * xy[..., 1] + ideal.cy).astype(np.float32)
    cols = np.clip(np.floor(intr.fx * xy[..., 0] + ideal.cx + 0.5), 0, ideal.width - 1).astype(np.int64)
    rows = np.clip(np.floor(intr.fy * xy[..., 1] + ideal.cy + 0.5), 0, ideal.height - 1).astype(np.int64)
    return LensMaps(intr, ideal, xy, mu, mv, rows, cols)
