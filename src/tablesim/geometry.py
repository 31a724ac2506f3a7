"""Poses, rotations, camera models and projections: the one set of conventions every stage uses.

Conventions (see DESIGN.md):
- Poses are 4x4 float64 homogeneous matrices; ``T_a_b`` maps points from frame b into frame a:
  ``p_a = T_a_b @ p_b``.
- Quaternions are ``(w, x, y, z)`` (MuJoCo's order).
- The camera frame is OpenCV's (x right, y down, z forward). MuJoCo cameras look along -z with y up, so
  ``R_world_cv = R_world_gl @ diag(1, -1, -1)``.
- Pixel ``(u, v)`` = (column, row); the centre of the top-left pixel is (0, 0).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from tablesim.errors import ConfigError

#: Rotation from MuJoCo's (OpenGL) camera frame to OpenCV's: flip y and z.
R_GL_CV = np.diag([1.0, -1.0, -1.0])


def make_pose(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """4x4 pose from a rotation ``R`` (3, 3) and a translation ``t`` (3,) in metres."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 pose (uses the rotation's transpose)."""
    R, t = T[:3, :3], T[:3, 3]
    return make_pose(R.T, -R.T @ t)


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply pose ``T`` (4, 4) to ``points`` (n, 3); returns (n, 3)."""
    return points @ T[:3, :3].T + T[:3, 3]


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``q = (w, x, y, z)``."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rot_z(angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` radians about z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle in radians of the rotation taking ``R_b`` to ``R_a``."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


#: The names of OpenCV's lens distortion coefficients, in its order (``cv2.projectPoints``' ``distCoeffs``).
DIST_KEYS = ("k1", "k2", "p1", "p2", "k3")


def dist_coefficients(dist) -> tuple[float, ...]:
    """OpenCV's 5 coefficients ``(k1, k2, p1, p2, k3)`` of ``dist`` (4 or 5 numbers, k3 = 0 when left out, or a
    mapping of :data:`DIST_KEYS` names), or ``()`` for none (``None``, empty or all zero)."""
    if isinstance(dist, dict):
        bad = sorted(map(str, set(dist) - set(DIST_KEYS)))
        if bad:
            raise ConfigError(f"expected distortion coefficients named {list(DIST_KEYS)}, found {bad}")
        dist = [dist.get(k, 0.0) for k in DIST_KEYS]
    if isinstance(dist, np.ndarray):
        dist = dist.ravel().tolist()
    if dist is None or (isinstance(dist, (list, tuple)) and len(dist) == 0):
        return ()
    ok = isinstance(dist, (list, tuple)) and len(dist) in (4, 5) and all(
        isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x) for x in dist)
    if not ok:
        raise ConfigError(f"expected OpenCV distortion coefficients [k1, k2, p1, p2] or [k1, k2, p1, p2, k3] "
                          f"(finite numbers), found {dist!r}")
    d = tuple(float(x) for x in dist) + (0.0,) * (5 - len(dist))
    return d if any(d) else ()


#: px: a principal point this close to the image centre (and fx this close to fy) counts as centred.
CENTRE_TOL = 1e-9


@dataclass(frozen=True)
class CameraIntrinsics:
    """A camera: image size in pixels, focal lengths and principal point in pixels, and ``dist`` the lens
    distortion coefficients of OpenCV's model ``(k1, k2, p1, p2, k3)`` (``()``: an ideal pinhole; the distorted
    projection and its inverse are ``tablesim.lens``'s)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"expected a positive image size, found {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"expected positive focal lengths, found fx={self.fx}, fy={self.fy}")
        object.__setattr__(self, "dist", dist_coefficients(self.dist))

    @classmethod
    def centred(cls, width: int, height: int, fy: float, fx: float | None = None) -> CameraIntrinsics:
        """Ideal camera with principal point at the image centre: ``cx = (W-1)/2, cy = (H-1)/2``."""
        return cls(width, height, fy if fx is None else fx, fy, (width - 1) / 2.0, (height - 1) / 2.0)

    @classmethod
    def from_K(cls, K, width: int, height: int, dist=()) -> CameraIntrinsics:
        """The camera of a 3x3 matrix ``K`` (px) and an image of ``width`` x ``height`` px, lens ``dist``."""
        return cls(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist)

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def is_centred(self) -> bool:
        """True for square pixels (fx == fy) with the principal point at the image centre ``((W-1)/2, (H-1)/2)``,
        within ``CENTRE_TOL`` px."""
        return (abs(self.fx - self.fy) <= CENTRE_TOL and abs(self.cx - (self.width - 1) / 2) <= CENTRE_TOL
                and abs(self.cy - (self.height - 1) / 2) <= CENTRE_TOL)

    @property
    def fovy(self) -> float:
        """Vertical field of view in radians: ``2 atan((H/2) / fy)``."""
        return 2.0 * math.atan(self.height / 2.0 / self.fy)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(H, W)``."""
        return (self.height, self.width)

    def scaled(self, factor: float) -> CameraIntrinsics:
        """The same camera at ``factor`` times the resolution (pixel-centre convention kept)."""
        w, h = round(self.width * factor), round(self.height * factor)
        sx, sy = w / self.width, h / self.height
        return CameraIntrinsics(
            w, h, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, self.dist
        )


@dataclass(frozen=True, eq=False)
class Camera:
    """A posed RGB-D camera: intrinsics, ``T_world_cam`` (OpenCV frame) and sensor range [near, far] in m.
    ``world_up``: the world's z axis points up from a horizontal support (tablesim's scenes, a ROS world frame); False
    where the world frame says nothing about up (a camera's own frame standing in for a missing world frame, a
    foreign BOP dataset), so stages that assume it (the trackers' support constraint) leave it out."""

    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray = field(repr=False)
    near: float = 0.4
    far: float = 7.0
    world_up: bool = True

    @property
    def K(self) -> np.ndarray:
        return self.intrinsics.K

    @property
    def T_cam_world(self) -> np.ndarray:
        return invert(self.T_world_cam)


def project(K: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
    """Pixel coordinates (n, 2) as (u, v) of camera-frame points (n, 3) with z > 0."""
    p = points_cam @ K.T
    return p[:, :2] / p[:, 2:3]


def backproject(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points (n, 3) in metres of the pixels with depth > 0 (and in ``mask`` if given).

    ``depth`` is (H, W) float planar z in metres; points come in row-major pixel order.
    """
    valid = depth > 0
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def mask_bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    """Bounding box ``(x, y, w, h)`` in pixels of a boolean mask (COCO/BOP style); (0, 0, 0, 0) if empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return (0, 0, 0, 0)
    cols = np.flatnonzero(mask.any(axis=0))
    return (int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1))


def rgb_to_hsv255(rgb: np.ndarray) -> np.ndarray:
    """HSV of RGB colours in [0, 1], shape (..., 3), as (h in degrees [0, 360), s, v in [0, 255])."""
    rgb = np.asarray(rgb, dtype=np.float64)
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    delta = mx - mn
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    safe = np.where(delta > 0, delta, 1.0)
    h = np.where(
        mx == r, ((g - b) / safe) % 6.0, np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0)
    )
    h = np.where(delta > 0, h * 60.0, 0.0) % 360.0
    s = np.where(mx > 0, delta / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, s * 255.0, mx * 255.0], axis=-1)


def hsv255_to_rgb(hsv: np.ndarray) -> np.ndarray:
    """RGB in [0, 1] of HSV colours (h degrees, s and v in [0, 255]), shape (..., 3)."""
    hsv = np.asarray(hsv, dtype=np.float64)
    h, s, v = hsv[..., 0] % 360.0 / 60.0, hsv[..., 1] / 255.0, hsv[..., 2] / 255.0
    c = v * s
    x = c * (1 - np.abs(h % 2 - 1))
    zero = np.zeros_like(h)
    sector = np.floor(h).astype(int) % 6
    table = [(c, x, zero), (x, c, zero), (zero, c, x), (zero, x, c), (x, zero, c), (c, zero, x)]
    rgb = np.zeros(h.shape + (3,))
    for i, (r, g, b) in enumerate(table):
        sel = sector == i
        rgb[sel] = np.stack([r[sel], g[sel], b[sel]], axis=-1)
    return rgb + (v - c)[..., None]


def hue_distance(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Distance in degrees on the hue circle (0..180)."""
    d = np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) % 360.0
    return np.minimum(d, 360.0 - d)
