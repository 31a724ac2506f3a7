import math

import numpy as np
import pytest

from tablesim.errors import ConfigError
from tablesim.geometry import (
    CameraIntrinsics,
    backproject,
    hsv255_to_rgb,
    hue_distance,
    invert,
    make_pose,
    mask_bbox,
    mat_to_quat,
    project,
    quat_to_mat,
    rgb_to_hsv255,
    transform,
)


def random_rotation(rng):
    q = rng.normal(size=4)
    return quat_to_mat(q / np.linalg.norm(q))


def test_quaternion_round_trip_and_orthonormal():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = random_rotation(rng)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        q = mat_to_quat(R)
        assert q[0] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
        assert np.allclose(quat_to_mat(q), R, atol=1e-12)


def test_quaternion_order_is_wxyz():
    # 90 deg about z: (w, x, y, z) = (cos 45, 0, 0, sin 45) maps x to y
    q = np.array([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    assert np.allclose(quat_to_mat(q) @ [1, 0, 0], [0, 1, 0])


def test_invert_and_transform():
    rng = np.random.default_rng(1)
    T = make_pose(random_rotation(rng), rng.normal(size=3))
    assert np.allclose(invert(T) @ T, np.eye(4), atol=1e-12)
    p = rng.normal(size=(10, 3))
    assert np.allclose(transform(invert(T), transform(T, p)), p)


def test_centred_intrinsics_follow_pixel_centre_convention():
    intr = CameraIntrinsics.centred(640, 480, 429.6)
    assert (intr.cx, intr.cy) == (319.5, 239.5)
    assert math.isclose(intr.fovy, 2 * math.atan(240 / 429.6))
    small = intr.scaled(0.25)
    assert (small.width, small.height) == (160, 120)
    assert math.isclose(small.cx, 79.5) and math.isclose(small.fy, 429.6 / 4)
    with pytest.raises(ConfigError, match="positive image size"):
        CameraIntrinsics(0, 480, 1, 1, 0, 0)


def test_backproject_inverts_project():
    K = CameraIntrinsics.centred(64, 48, 50.0).K
    depth = np.full((48, 64), 1.5, np.float32)
    depth[:10] = 0  # no measurement
    pts = backproject(depth, K)
    assert len(pts) == 38 * 64 and np.all(pts[:, 2] == 1.5)
    uv = project(K, pts)
    v, u = np.nonzero(depth > 0)
    assert np.allclose(uv, np.stack([u, v], 1))


def test_mask_bbox():
    m = np.zeros((10, 12), bool)
    assert mask_bbox(m) == (0, 0, 0, 0)
    m[2:5, 3:9] = True
    assert mask_bbox(m) == (3, 2, 6, 3)


def test_hsv_round_trip_and_hue_distance():
    rng = np.random.default_rng(2)
    hsv = np.column_stack([rng.uniform(0, 360, 100), rng.uniform(120, 180, 100), rng.uniform(120, 180, 100)])
    back = rgb_to_hsv255(hsv255_to_rgb(hsv))
    assert np.allclose(back[:, 1:], hsv[:, 1:], atol=1e-9)
    assert np.all(hue_distance(back[:, 0], hsv[:, 0]) < 1e-9)
    assert hue_distance(350, 10) == 20 and hue_distance(0, 180) == 180
