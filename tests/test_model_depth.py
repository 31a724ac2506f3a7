"""The MuJoCo model-depth renderer for VSD: hand-checked depths, and VSD 0 at the truth, 1 behind the surface."""

from __future__ import annotations

import numpy as np
import pytest

from tablesim import bop_metrics as B
from tablesim.catalog import load_catalog
from tablesim.eval.model_depth import ModelDepthRenderer
from tablesim.geometry import CameraIntrinsics

INTR = CameraIntrinsics.centred(160, 120, 107.4)


def at(x=0.0, y=0.0, z=0.6) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


@pytest.fixture(scope="module")
def cube_depths():
    cube = load_catalog().get("cube")  # 5 cm, axis-aligned: its -z face faces the camera
    with ModelDepthRenderer(INTR) as r:
        yield cube, {name: r.depth(cube, T) for name, T in
                     {"gt": at(), "right": at(x=0.01), "behind": at(z=0.7), "gone": at(z=-1.0)}.items()}


def test_the_rendered_cube_face_is_at_its_planar_depth(cube_depths):
    _, d = cube_depths
    face = d["gt"][d["gt"] > 0]
    assert face.size == pytest.approx((0.05 * 107.4 / 0.575) ** 2, rel=0.25)  # ~9.3 px square
    assert np.allclose(face, 0.575, atol=1e-5)
    assert not d["gone"].any()  # behind the camera: nothing


def test_vsd_on_rendered_depth(cube_depths):
    cube, d = cube_depths
    test = d["gt"]  # the scene is the object alone
    assert B.vsd(d["gt"], d["gt"], test, INTR.K, diameter=cube.diameter) == [0.0] * 10
    assert B.vsd(d["behind"], d["gt"], test, INTR.K, diameter=cube.diameter) == [1.0] * 10
    gt, right = d["gt"] > 0, d["right"] > 0
    expected = (gt ^ right).sum() / (gt | right).sum()  # same depth where they overlap: only the non-overlap
    assert B.vsd(d["right"], d["gt"], test, INTR.K, diameter=cube.diameter) == pytest.approx([expected] * 10)
    assert 0 < expected < 1


def test_an_off_centre_camera_renders_as_a_crop_of_a_centred_one(cube_depths):
    cube, d = cube_depths
    x0, y0, x1, y1 = 6, 3, 2, 5  # cut off left, top, right, bottom: the principal point moves off the centre
    K = INTR
    crop = CameraIntrinsics(K.width - x0 - x1, K.height - y0 - y1, K.fx, K.fy, K.cx - x0, K.cy - y0)
    with ModelDepthRenderer(crop) as r:
        got = r.depth(cube, at(x=0.02, y=-0.01))
    with ModelDepthRenderer(INTR) as r:
        want = r.depth(cube, at(x=0.02, y=-0.01))[y0:K.height - y1, x0:K.width - x1]
    both = (got > 0) & (want > 0)
    assert both.sum() >= 0.99 * max((got > 0).sum(), (want > 0).sum())  # at most an edge pixel's rounding apart
    np.testing.assert_allclose(got[both], want[both], atol=1e-5)


def test_unequal_focal_lengths_stretch_the_image(cube_depths):
    cube, d = cube_depths
    wide = CameraIntrinsics(160, 120, 2 * INTR.fy, INTR.fy, INTR.cx, INTR.cy)
    with ModelDepthRenderer(wide) as r:
        face = r.depth(cube, at()) > 0
    ys, xs = np.nonzero(face)
    ys0, xs0 = np.nonzero(d["gt"] > 0)
    width = 0.05 * INTR.fy / 0.575  # px: the 5 cm face at 0.575 m
    assert np.ptp(xs0) + 1 == pytest.approx(width, abs=1.0)
    assert np.ptp(xs) + 1 == pytest.approx(2 * width, abs=1.0)  # fx = 2 fy: twice as wide, as tall
    assert np.ptp(ys) == np.ptp(ys0)
