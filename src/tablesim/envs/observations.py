"""Observation layouts of ``TableTopEnv`` beyond the plain images: point clouds, channel axes, flat poses.

Pure numpy on a rendered :class:`~tablesim.frame.Frame`:

- ``sample_points`` draws a fixed number of points from the pixels with a depth measurement (seeded, as
  ManiSkill's ``pointcloud`` users expect a fixed N): ``points`` (N, 3) float32 metres in the world or the
  OpenCV camera frame, ``points_rgb`` (N, 3) uint8, ``points_instance`` (N,) int32 (0 = background, 1..n as
  in ``info["objects"]``). With fewer valid pixels than N, pixels repeat (drawn with replacement); with none,
  every point is (0, 0, 0) with colour 0 and instance 0.
- ``with_channels`` gives depth/segmentation a channel axis and, channels first, moves rgb's too
  (``IMAGE_CHANNELS``): ``None`` = rgb (H, W, 3), depth and segmentation (H, W) (the default, as before);
  ``"last"`` = depth/segmentation (H, W, 1); ``"first"`` = rgb (3, H, W), depth/segmentation (1, H, W), the
  layout Stable-Baselines3 sends to its CNN without transposing (it moves only uint8 images itself).
"""

from __future__ import annotations

import numpy as np

from tablesim.errors import ConfigError, unknown
from tablesim.geometry import transform
from tablesim.lens import undistort_normalized

POINT_FRAMES = ("world", "camera")
IMAGE_CHANNELS = (None, "last", "first")
IMAGE_KEYS = ("rgb", "depth", "segmentation")


def check_image_channels(value) -> str | None:
    """``value`` if it is one of ``IMAGE_CHANNELS`` (None, ``"last"``, ``"first"``), else ConfigError."""
    if value not in IMAGE_CHANNELS:
        raise unknown("image_channels", value, [str(v) for v in IMAGE_CHANNELS])
    return value


def check_num_points(n) -> int:
    """``n`` as an int >= 1, else ConfigError."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ConfigError(f"expected num_points an int >= 1, found {n!r}")
    return int(n)


def channel_shape(key: str, hw: tuple[int, int], channels: str | None) -> tuple[int, ...]:
    """Shape of image ``key`` (``rgb`` | ``depth`` | ``segmentation``) of size ``hw`` = (H, W) in a layout."""
    c = 3 if key == "rgb" else 1
    if channels == "first":
        return (c, *hw)
    if channels == "last" or key == "rgb":
        return (*hw, c)
    return tuple(hw)


def with_channels(key: str, image: np.ndarray, channels: str | None) -> np.ndarray:
    """``image`` ((H, W, 3) rgb or (H, W) depth/segmentation, as rendered) in the layout ``channels``."""
    if image.ndim == 2 and channels is not None:
        image = image[..., None]
    if channels == "first":
        image = np.moveaxis(image, -1, 0)
    return np.ascontiguousarray(image)


def points_bound(far: float, position_bound: float, frame: str) -> float:
    """|coordinate| bound (m) of the points: ``far`` in the camera frame, ``far + position_bound`` in the world
    (the camera stays within ``position_bound`` of the origin)."""
    return float(far if frame == "camera" else far + position_bound)


def sample_points(frame, n: int, rng: np.random.Generator, point_frame: str = "world") -> dict:
    """``n`` points drawn from ``frame``'s pixels with depth > 0 (without replacement when there are enough).

    Returns ``points`` (n, 3) float32 m (``point_frame``: ``world`` or ``camera``, OpenCV), ``points_rgb``
    (n, 3) uint8 and ``points_instance`` (n,) int32 of the drawn pixels."""
    if point_frame not in POINT_FRAMES:
        raise unknown("point_frame", point_frame, POINT_FRAMES)
    depth, cam = frame.depth, frame.camera
    v, u = np.nonzero(depth > 0)
    out = {"points": np.zeros((n, 3), np.float32), "points_rgb": np.zeros((n, 3), np.uint8),
           "points_instance": np.zeros(n, np.int32)}
    if v.size == 0:
        return out
    pick = rng.choice(v.size, n, replace=v.size < n)
    v, u = v[pick], u[pick]
    K = cam.intrinsics.K
    z = depth[v, u].astype(np.float64)
    if cam.intrinsics.dist:  # each pixel's ray through the lens
        xy = undistort_normalized(cam.intrinsics, np.stack([u, v], axis=1).astype(np.float64))
        p = np.stack([xy[:, 0] * z, xy[:, 1] * z, z], axis=1)
    else:
        p = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=1)
    if point_frame == "world":
        p = transform(cam.T_world_cam, p)
    out["points"][:] = p
    out["points_rgb"][:] = frame.rgb[v, u]
    out["points_instance"][:] = frame.instances[v, u]
    return out


def flat_pose(pose: np.ndarray) -> np.ndarray:
    """(n, 7) object poses as one (7 n,) vector, object after object (x, y, z, qw, qx, qy, qz)."""
    return np.ascontiguousarray(pose.reshape(-1))
