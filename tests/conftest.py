"""Shared fixtures: small images (160x120, the thesis camera scaled), seeded scenes, one renderer per worker."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import tablesim  # noqa: E402, F401  (selects the GL backend before mujoco is imported)
from tablesim.camera import DEFAULT_CAMERA  # noqa: E402

#: The preset camera overrides of the small test images: the default camera at 160x120 (fy 107.4 px).
SMALL_CAMERA = {"width": 160, "height": 120, "fy": DEFAULT_CAMERA.scaled(160, 120).fy}


@pytest.fixture(scope="session")
def renderer():
    from tablesim.render import Renderer

    r = Renderer(SMALL_CAMERA["width"], SMALL_CAMERA["height"])
    yield r
    r.close()


def small_preset(name: str = "thesis", **overrides):
    from tablesim.presets import load_preset

    return load_preset(name, camera=dict(SMALL_CAMERA), **overrides)


@pytest.fixture(scope="session")
def thesis_scene():
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    return sample_scene(small_preset("thesis", num_objects=7, exact=True), sample_rng(1, 0))


@pytest.fixture(scope="session")
def clutter_scene():
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    return sample_scene(small_preset("clutter"), sample_rng(2, 0))


def rasterize(points_uv: np.ndarray, faces: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: pixels whose centre lies inside any projected triangle (MuJoCo's fill rule).

    ``points_uv`` (n, 2) projected vertices (u = column, v = row, pixel centres at integers); ``faces`` (m, 3).
    Independent of MuJoCo, so it can check MuJoCo's silhouettes.
    """
    H, W = shape
    out = np.zeros(shape, bool)
    for tri in points_uv[faces]:
        lo = np.maximum(np.ceil(tri.min(0)).astype(int), 0)
        hi = np.minimum(np.floor(tri.max(0)).astype(int), [W - 1, H - 1])
        if np.any(hi < lo):
            continue
        us, vs = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        p = np.stack([us.ravel(), vs.ravel()], 1).astype(np.float64)
        a, b, c = tri
        d = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if abs(d) < 1e-12:
            continue
        l1 = ((b[1] - c[1]) * (p[:, 0] - c[0]) + (c[0] - b[0]) * (p[:, 1] - c[1])) / d
        l2 = ((c[1] - a[1]) * (p[:, 0] - c[0]) + (a[0] - c[0]) * (p[:, 1] - c[1])) / d
        inside = (l1 >= 0) & (l2 >= 0) & (1 - l1 - l2 >= 0)
        out[vs.ravel()[inside], us.ravel()[inside]] = True
    return out


def small_dataset(tmp_path_factory, name: str, **config):
    """Generate a small dataset (160x120 by default, one worker) into a fresh temporary folder; its path."""
    from tablesim.dataset.generate import GenerateConfig, generate

    out = tmp_path_factory.mktemp(name) / "ds"
    generate(out, GenerateConfig(**{"camera": dict(SMALL_CAMERA), **config}), show_progress=False)
    return out
