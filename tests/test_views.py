"""Views (tablesim.learn.views): the window and scale the segmentation network reads, and the zoom data path."""

from __future__ import annotations

import numpy as np
import pytest

from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics
from tablesim.learn.model import ModelConfig
from tablesim.learn.views import View, box_of, fit_view, fixed_view, frame_view, random_view, resize_sample

K = CameraIntrinsics(640, 480, 525.0, 520.0, 318.2, 241.7)


def _network_px(view: View, x: float, y: float) -> tuple[float, float]:
    """Frame px -> network px of ``view`` by the pixel-centre convention of the module docstring."""
    return ((x + 0.5 - view.x0) * view.out_w / view.w - 0.5, (y + 0.5 - view.y0) * view.out_h / view.h - 0.5)


@pytest.mark.parametrize("view", [frame_view(640, 480, 320, 240), View(200, 100, 160, 120, 160, 120),
                                  View(-40, 300, 320, 240, 256, 192), View(100, 50, 640, 480, 160, 120)])
def test_a_views_intrinsics_project_points_where_the_view_reads_them(view):
    points = np.array([[0.05, -0.02, 0.9], [-0.2, 0.1, 1.3], [0.3, 0.25, 0.7]])
    fx, fy, cx, cy = view.intrinsics(K)
    for X, Y, Z in points:
        u_frame, v_frame = K.fx * X / Z + K.cx, K.fy * Y / Z + K.cy
        expected = _network_px(view, u_frame, v_frame)
        assert (fx * X / Z + cx, fy * Y / Z + cy) == pytest.approx(expected, abs=1e-9)


def test_the_whole_frame_view_reads_the_bytes_of_a_plain_resize():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 1.5, (480, 640)).astype(np.float32)
    inst = rng.integers(0, 5, (480, 640)).astype(np.uint16)
    for a, b in zip(frame_view(640, 480, 320, 240).read(rgb, depth, inst), resize_sample(rgb, depth, inst, 320, 240)):
        assert np.array_equal(a, b)


def test_a_window_reads_its_pixels_pads_outside_and_pastes_back():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 1.5, (480, 640)).astype(np.float32)
    v = View(600, -20, 80, 64, 80, 64)  # 1:1, reaching past the right and top edges
    r, d, _ = v.read(rgb, depth)
    assert np.array_equal(r[20:, :40], rgb[:44, 600:]) and np.array_equal(d[20:, :40], depth[:44, 600:])
    assert not r[:20].any() and not d[:, 40:].any()  # outside the frame: black, depth missing
    mask = np.zeros((480, 640), bool)
    mask[10:30, 610:630] = True
    small = v.read(rgb, depth, mask.astype(np.uint16))[2] > 0
    assert np.array_equal(v.paste(small, 480, 640), mask)
    zoomed = View(600, 0, 40, 30, 160, 120)  # 4x: a pasted mask comes back at the frame's resolution
    assert np.array_equal(zoomed.paste(zoomed.read(rgb, depth, mask.astype(np.uint16))[2] > 0, 480, 640), mask)


def test_fit_view_holds_the_box_within_its_budget():
    box = (250, 180, 410, 300)  # 160 x 120 frame px of objects
    v = fit_view(box, 640, 480, scale=1.0, max_pixels=76800, margin=16)
    assert v.out_w % 16 == 0 and v.out_h % 16 == 0 and v.out_w * v.out_h <= 76800
    assert v.scale == pytest.approx(1.0) and v.x0 <= box[0] - 16 and v.x0 + v.w >= box[2] + 16
    assert v.y0 <= box[1] - 16 and v.y0 + v.h >= box[3] + 16
    wide = fit_view((0, 0, 640, 480), 640, 480, scale=1.0, max_pixels=76800, margin=16)  # too big for 1:1
    assert wide.out_w * wide.out_h <= 76800 and wide.scale < 0.5 and wide.w >= 640 and wide.h >= 480
    corner = fit_view((600, 440, 640, 480), 640, 480, scale=1.0, max_pixels=76800, margin=16)
    assert corner.x0 + corner.w == 640 and corner.y0 + corner.h == 480  # moved inside the frame
    fixed = fixed_view(box, 640, 480, 320, 240, scale=1.0, margin=16)
    assert (fixed.out_w, fixed.out_h, fixed.w, fixed.h) == (320, 240, 320, 240)
    assert box_of(np.zeros((4, 4), bool)) is None and box_of(np.eye(4, dtype=bool)) == (0, 0, 4, 4)
    with pytest.raises(ConfigError, match="positive size"):
        View(0, 0, 0, 10, 16, 16)


def test_random_views_are_seeded_and_in_their_scale_range():
    box = (250, 180, 410, 300)
    a = [random_view(np.random.default_rng(s), box, 640, 480, 320, 240, (0.25, 1.1)) for s in range(40)]
    b = [random_view(np.random.default_rng(s), box, 640, 480, 320, 240, (0.25, 1.1)) for s in range(40)]
    assert a == b and len(set(a)) > 30
    scales = [v.scale for v in a]
    assert 0.24 < min(scales) < 0.5 < max(scales) < 1.11
    for v in a:  # each window overlaps the objects' box
        assert v.x0 < box[2] and v.x0 + v.w > box[0] and v.y0 < box[3] and v.y0 + v.h > box[1]
    with pytest.raises(ConfigError, match="train_scales"):
        ModelConfig(train_scales=(1.0, 0.5))
