import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import trimesh

from tablesim.geometry import backproject, invert, mask_bbox, project, transform
from tablesim.render import Renderer
from tablesim.scene import sample_scene
from tablesim.seeding import sample_rng

from conftest import SMALL_CAMERA, rasterize, small_preset


@pytest.fixture(scope="module")
def thesis_frame(renderer, thesis_scene):
    return renderer.render(thesis_scene)


@pytest.fixture(scope="module")
def clutter_frame(renderer, clutter_scene):
    return renderer.render(clutter_scene)


def test_frame_types_and_conventions(thesis_frame):
    f = thesis_frame
    H, W = SMALL_CAMERA["height"], SMALL_CAMERA["width"]
    assert f.rgb.shape == (H, W, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (H, W) and f.depth.dtype == np.float32 and np.isfinite(f.depth).all()
    assert f.instances.dtype == np.int32 and set(np.unique(f.instances)) <= set(range(len(f.objects) + 1))
    assert f.amodal.shape == (len(f.objects), H, W)
    valid = f.depth[f.depth > 0]
    assert valid.min() >= f.camera.near and valid.max() <= f.camera.far
    assert np.allclose(f.camera.K, [[107.4, 0, 79.5], [0, 107.4, 59.5], [0, 0, 1]])


def _table_depth_error(renderer, scene, f) -> float:
    """Max |depth - ray/table-plane planar distance| (m) over the table-top pixels (> 500 of them)."""
    surface = scene.surfaces[0]
    g2i = np.zeros(scene.model.ngeom, np.int32)
    for g in range(scene.model.ngeom):
        if (mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("table"):
            g2i[g] = 1
    table = renderer.render_ids(scene.model, scene.data, scene.camera_id, g2i) == 1
    H, W = f.shape
    v, u = np.mgrid[0:H, 0:W]
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(f.camera.K).T  # z = 1
    R, c = f.camera.T_world_cam[:3, :3], f.camera.T_world_cam[:3, 3]
    d_world = rays @ R.T
    s = (surface.centre[2] - c[2]) / d_world[:, 2]  # planar depth, since rays have z = 1
    hit = c + s[:, None] * d_world
    local = (hit[:, :2] - surface.centre[:2]) @ surface.axes
    on_top = np.all(np.abs(local) < surface.half - 0.01, axis=1).reshape(H, W) & table
    assert on_top.sum() > 500
    return float(np.abs(f.depth[on_top] - s.reshape(H, W)[on_top]).max())


def test_depth_of_the_table_plane_equals_the_known_distance(renderer, thesis_scene, thesis_frame):
    """Each table-top pixel's depth equals the planar distance of its ray's hit on the plane z = top."""
    err = _table_depth_error(renderer, thesis_scene, thesis_frame)
    assert err < 1e-3, f"max depth error {err * 1000:.2f} mm"


#: A camera MuJoCo's field of view cannot say: fx != fy and the principal point well off the image centre.
ODD_CAMERA = {"width": 160, "height": 120, "fx": 125.0, "fy": 100.0, "cx": 70.3, "cy": 66.8}


def test_any_pinhole_k_renders_exactly():
    """An fx != fy, off-centre K: table depth equals its rays' planar distance and amodal masks equal the
    model's projection through that K (``render.set_camera``)."""
    from tablesim.presets import load_preset

    scene = sample_scene(load_preset("thesis", camera=ODD_CAMERA, num_objects=7, exact=True), sample_rng(1, 0))
    with Renderer(160, 120) as r:
        f = r.render(scene)
        assert np.allclose(f.camera.K, [[125.0, 0, 70.3], [0, 100.0, 66.8], [0, 0, 1]])
        err = _table_depth_error(r, scene, f)
    assert err < 1e-3, f"max depth error {err * 1000:.2f} mm"
    _check_amodal_is_projection(f)


def test_depth_and_ids_match_mujocos_own_renderer(thesis_scene, thesis_frame):
    m, d = thesis_scene.model, thesis_scene.data
    with mujoco.Renderer(m, SMALL_CAMERA["height"], SMALL_CAMERA["width"]) as ref:
        ref.enable_depth_rendering()
        ref.update_scene(d, camera="head_camera")
        depth = ref.render()
        ref.disable_depth_rendering()
        ref.enable_segmentation_rendering()
        ref.update_scene(d, camera="head_camera")
        seg = ref.render()
    ref_depth = np.where((depth >= 0.4) & (depth <= 7.0), depth, 0)
    assert np.abs(thesis_frame.depth - ref_depth).max() < 1e-4
    geom_ids = np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)
    expected = np.zeros_like(thesis_frame.instances)
    for o in thesis_scene.objects:
        expected[geom_ids == o.geom_id] = o.instance_id
    assert np.array_equal(thesis_frame.instances, expected)


def test_visible_depth_lies_on_the_model_surface(thesis_frame, clutter_frame, thesis_scene):
    from tablesim.catalog import load_catalog

    cat = load_catalog()
    for f in (thesis_frame, clutter_frame):
        for o in f.objects:
            mask = f.visible_mask(o.instance_id)
            if mask.sum() < 15:
                continue
            pts = transform(invert(o.T_cam_obj), backproject(f.depth, f.camera.K, mask))
            mesh = cat.get(o.label).mesh
            _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
            assert dist.mean() < 2e-3, f"{o.label}: mean distance {dist.mean() * 1000:.2f} mm"


def _check_amodal_is_projection(f) -> None:
    from tablesim.catalog import load_catalog

    cat = load_catalog()
    for o in f.objects:
        cls = cat.get(o.label)
        amodal = f.amodal_mask(o.instance_id)
        uv = project(f.camera.K, transform(o.T_cam_obj, cls.vertices))
        raster = rasterize(uv, cls.faces, f.shape)
        if raster.sum() < 20:
            continue
        iou = (raster & amodal).sum() / (raster | amodal).sum()
        assert iou >= 0.95, f"{o.label}: IoU {iou:.3f}"
        assert not (f.visible_mask(o.instance_id) & ~amodal).any(), "visible must be a subset of amodal"


def test_amodal_mask_is_the_projection_of_the_model(thesis_frame, clutter_frame):
    for f in (thesis_frame, clutter_frame):
        _check_amodal_is_projection(f)


def test_object_states_are_consistent(thesis_frame, clutter_frame):
    for f in (thesis_frame, clutter_frame):
        for o in f.objects:
            vis, full = f.visible_mask(o.instance_id), f.amodal_mask(o.instance_id)
            assert o.px_count_visib == vis.sum() and o.px_count_all == full.sum()
            assert 0.0 <= o.visib_fract <= 1.0
            assert o.bbox_visib == mask_bbox(vis) and o.bbox_obj == mask_bbox(full)
            assert np.allclose(o.T_cam_obj, f.camera.T_cam_world @ o.T_world_obj)
    assert min(o.visib_fract for o in clutter_frame.objects) < 0.95, "clutter should occlude something"


def test_same_seed_gives_identical_frames(renderer):
    p = small_preset("clutter", num_objects=4)
    a = renderer.render(sample_scene(p, sample_rng(7, 1)))
    with Renderer(SMALL_CAMERA["width"], SMALL_CAMERA["height"]) as other:
        b = other.render(sample_scene(p, sample_rng(7, 1)))
    for x, y in ((a.rgb, b.rgb), (a.depth, b.depth), (a.instances, b.instances), (a.amodal, b.amodal)):
        assert x.tobytes() == y.tobytes()


def test_renderer_rejects_a_scene_of_another_size(thesis_scene):
    from tablesim.errors import RenderError

    with Renderer(64, 48) as r, pytest.raises(RenderError, match="64x48"):
        r.render(thesis_scene)


def _python(code: str, **env):
    base = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    return subprocess.run([sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True)


def test_headless_selects_egl_by_default():
    r = _python("import os, tablesim; print(os.environ['MUJOCO_GL'])")
    assert r.returncode == 0 and r.stdout.strip() == "egl", r.stderr


def test_missing_gl_backend_names_the_packages():
    code = (
        "from tablesim.render import Renderer\n"
        "from tablesim.errors import RenderError\n"
        "try:\n    Renderer(32, 24)\nexcept RenderError as e:\n    print(e)\n"
    )
    r = _python(code, MUJOCO_GL="glfw")
    assert "libegl1" in r.stdout and "glfw" in r.stdout, r.stdout + r.stderr


def test_interleaved_renderers_each_render_their_own_scene(renderer, thesis_scene, clutter_scene):
    first = renderer.render(thesis_scene, amodal=False)
    with Renderer(SMALL_CAMERA["width"], SMALL_CAMERA["height"]) as other:
        theirs = other.render(clutter_scene, amodal=False)
        again = renderer.render(thesis_scene, amodal=False)
    assert not np.array_equal(theirs.rgb, first.rgb)
    assert np.array_equal(again.rgb, first.rgb) and np.array_equal(again.instances, first.instances)
