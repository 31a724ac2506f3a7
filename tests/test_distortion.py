"""Lens distortion (OpenCV's model, ``tablesim.lens``): the projection is OpenCV's, its inverse recovers the pixel,
a distorted render puts every surface where ``cv2.projectPoints`` says, depth and ids come from one surface point
per pixel, the files carry K and the coefficients, the checker uses them, and the bytes do not depend on the
worker count. Small images (160x120) and few samples."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from tablesim import lens
from tablesim.camera import DIST_FILE_KEY, CameraConfig, camera_fields
from tablesim.catalog import load_catalog
from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics, project, transform
from tablesim.perception.pointcloud import mask_points, mask_points_without_outliers
from tablesim.presets import load_preset
from tablesim.scene import sample_scene
from tablesim.seeding import sample_rng

from conftest import SMALL_CAMERA, rasterize

#: Strong barrel distortion with tangential terms (about 20 px at the corners of 160x120), an off-centre K.
LENS = [-0.3, 0.08, 0.002, -0.001, 0.01]
CAMERA = {"width": 160, "height": 120, "fx": 110.0, "fy": 107.4, "cx": 82.1, "cy": 57.3, "distortion": LENS}


def _opencv(intr: CameraIntrinsics, P: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(np.asarray(P, np.float64), np.zeros(3), np.zeros(3), intr.K, np.asarray(intr.dist))
    return uv.reshape(-1, 2)


def _rays(intr: CameraIntrinsics) -> np.ndarray:
    """(H, W, 2) normalized rays of every pixel by OpenCV's own undistortPoints (many iterations)."""
    v, u = np.mgrid[0:intr.height, 0:intr.width].astype(np.float64)
    pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    xy = cv2.undistortPoints(pts, intr.K, np.asarray(intr.dist), None, None, None, crit)
    return xy.reshape(intr.height, intr.width, 2)


# ------------------------------------------------------------------------------------------------ the model


@pytest.mark.parametrize("dist", [LENS, [0.2624, -0.9531, -0.0054, 0.0026, 1.1633], [0.1, 0.0, 0.0, 0.0]])
def test_projection_is_opencvs_and_undistortion_recovers_the_pixel(dist):
    intr = CameraConfig.from_dict({**CAMERA, "distortion": dist}).intrinsics()
    rng = np.random.default_rng(0)
    P = rng.uniform([-0.6, -0.45, 1.0], [0.6, 0.45, 3.0], (400, 3))
    uv = lens.project(intr, P)
    assert np.abs(uv - _opencv(intr, P)).max() < 1e-9
    xy = lens.undistort_normalized(intr, uv)  # distort -> undistort: the ray of the point again
    assert np.abs(xy - P[:, :2] / P[:, 2:3]).max() < 1e-9
    back = lens.project(intr, np.column_stack([xy, np.ones(len(xy))]))
    assert np.abs(back - uv).max() < 1e-6  # and that ray lands on the pixel


def test_a_pinhole_camera_is_unchanged_and_coefficients_are_parsed():
    plain = CameraConfig.from_dict(dict(SMALL_CAMERA)).intrinsics()
    assert plain.dist == () and lens.ideal_camera(plain) is plain
    P = np.array([[0.1, -0.05, 1.2], [-0.3, 0.2, 2.0]])
    assert np.array_equal(lens.project(plain, P), project(plain.K, P))
    assert CameraConfig.from_dict({"distortion": [0, 0, 0, 0]}).distortion == ()  # all zero is no lens
    assert CameraConfig.from_dict({"distortion": {"k1": -0.2, "p2": 0.01}}).distortion == (-0.2, 0.0, 0.0, 0.01, 0.0)
    assert CameraConfig.from_dict({"distortion": LENS}).scaled(320, 240).distortion == tuple(LENS)
    for bad in ([0.1, 0.2], {"k9": 1.0}, ["a", 0, 0, 0], [float("nan"), 0, 0, 0]):
        with pytest.raises(ConfigError, match="distortion"):
            CameraConfig.from_dict({"distortion": bad})


def test_coefficients_that_fold_the_image_are_refused():
    intr = CameraConfig.from_dict({**CAMERA, "distortion": [-1.2, 0.0, 0.0, 0.0]}).intrinsics()
    with pytest.raises(ConfigError, match="invertible"):
        lens.ideal_camera(intr)


def test_camera_files_carry_the_lens(tmp_path):
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps({"cx": 82.1, "cy": 57.3, "depth_scale": 0.1, "fx": 110.0, "fy": 107.4, "height": 120,
                               "width": 160, DIST_FILE_KEY: LENS}))
    assert CameraConfig.from_dict(camera_fields(cam)).distortion == tuple(LENS)
    yml = tmp_path / "cam.yaml"
    yml.write_text("model: kinect_v1\ndistortion: {k1: 0.1}\n")
    assert camera_fields(yml)["distortion"] == [0.1, 0.0, 0.0, 0.0, 0.0]
    fr1 = CameraConfig.from_dict({"model": "kinect_v1_tum_fr1_lens"})
    assert fr1.distortion[0] == 0.2624 and lens.ideal_camera(fr1.intrinsics()).width > 0  # invertible


# ------------------------------------------------------------------------------------------------ rendering


@pytest.fixture(scope="module")
def renderer():
    """A renderer of its own: it is left drawing this module's canvas, which the shared one must not be."""
    from tablesim.render import Renderer

    with Renderer(CAMERA["width"], CAMERA["height"]) as r:
        yield r


@pytest.fixture(scope="module")
def distorted(renderer):
    preset = load_preset("thesis", camera=dict(CAMERA), num_objects=7, exact=True)
    scene = sample_scene(preset, sample_rng(5, 0))
    return scene, renderer.render(scene)


def test_the_ideal_canvas_holds_every_ray(distorted):
    scene, frame = distorted
    intr = frame.camera.intrinsics
    ideal = scene.render_intrinsics
    assert intr.dist == tuple(LENS) and ideal.dist == () and (ideal.fx, ideal.fy) == (intr.fx, intr.fy)
    assert ideal.width > intr.width and ideal.height > intr.height  # barrel: the corners see farther out
    uv = project(ideal.K, np.concatenate([_rays(intr).reshape(-1, 2), np.ones((intr.width * intr.height, 1))], 1))
    assert uv.min() >= lens.RENDER_MARGIN_PX - 1e-6
    assert (uv[:, 0].max() <= ideal.width - 1 - lens.RENDER_MARGIN_PX + 1e-6
            and uv[:, 1].max() <= ideal.height - 1 - lens.RENDER_MARGIN_PX + 1e-6)


def _boundary(mask: np.ndarray) -> np.ndarray:
    """Pixels within one pixel of the edge of a mask (inside or out)."""
    k = np.ones((3, 3), np.uint8)
    m = mask.astype(np.uint8)
    return (cv2.dilate(m, k) > 0) & ~(cv2.erode(m, k) > 0)


def test_amodal_masks_are_the_opencv_projection_of_the_models(distorted):
    """Each object's amodal mask against its mesh projected by cv2.projectPoints and rasterized: they differ only
    at the edge (within a pixel of it) and their centroids agree within half a pixel; a pinhole projection that
    ignores the lens misses by more."""
    _, frame = distorted
    intr, cat = frame.camera.intrinsics, load_catalog()
    shifts, checked = [], 0
    for o in frame.objects:
        cls = cat.get(o.label)
        P = transform(o.T_cam_obj, cls.vertices)
        raster = rasterize(_opencv(intr, P), cls.faces, frame.shape)
        if raster.sum() < 20:
            continue
        amodal = frame.amodal_mask(o.instance_id)
        assert not ((raster ^ amodal) & ~_boundary(raster)).any(), f"{o.label}: masks differ inside or outside"
        c_mask = np.argwhere(amodal).mean(0)
        c_raster = np.argwhere(raster).mean(0)
        assert np.abs(c_mask - c_raster).max() < 0.5, f"{o.label}: centroid off by {c_mask - c_raster} px"
        plain = rasterize(project(intr.K, P), cls.faces, frame.shape)
        shifts.append(np.abs(np.argwhere(plain).mean(0) - c_mask).max())
        checked += 1
    assert checked >= 4
    assert max(shifts) > 2.0, shifts  # the lens matters here: without it the masks would be pixels off


def test_depth_of_the_table_is_the_planes_z_along_each_distorted_ray(renderer, distorted):
    """Each table-top pixel's depth is the planar z where its ray (cv2.undistortPoints) meets the plane z = top,
    within half a pixel's depth step (depth is taken from the nearest canvas pixel, never blended)."""
    scene, frame = distorted
    intr = frame.camera.intrinsics
    g2i = np.zeros(scene.model.ngeom, np.int32)
    for g in range(scene.model.ngeom):
        if (mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("table"):
            g2i[g] = 1
    maps = lens.lens_maps(intr)
    renderer.render(scene, amodal=False)  # the renderer draws this camera's canvas again
    table = maps.nearest(renderer.render_ids(scene.model, scene.data, scene.camera_id, g2i)) == 1
    surface = scene.surfaces[0]
    rays = np.concatenate([_rays(intr), np.ones(frame.shape + (1,))], -1)  # z = 1
    R, c = frame.camera.T_world_cam[:3, :3], frame.camera.T_world_cam[:3, 3]
    d_world = rays @ R.T
    z = (surface.centre[2] - c[2]) / d_world[..., 2]
    hit = c + z[..., None] * d_world
    local = (hit[..., :2] - surface.centre[:2]) @ surface.axes
    on_top = np.all(np.abs(local) < surface.half - 0.01, axis=-1) & table
    on_top[[0, -1], :] = on_top[:, [0, -1]] = False
    assert on_top.sum() > 500
    step = 0.5 * (np.abs(np.gradient(z, axis=0)) + np.abs(np.gradient(z, axis=1)))
    err = np.abs(frame.depth - z)[on_top]
    assert np.all(err <= step[on_top] + 1e-3), f"max excess {np.max(err - step[on_top]) * 1000:.2f} mm"
    assert np.median(err) < 2e-3


def test_ids_and_depth_come_from_one_surface_point(distorted):
    """A visible pixel's depth, back-projected through the lens, is a point of that very object (within its
    bounding sphere, give or take the half canvas pixel the nearest sample may be off sideways): no depth of
    another surface under an id, no blend at the edges."""
    _, frame = distorted
    intr, cat = frame.camera.intrinsics, load_catalog()
    for o in frame.objects:
        vis = frame.visible_mask(o.instance_id)
        pts = lens.backproject(frame.depth, intr, vis)
        if len(pts) < 5:
            continue
        centre = o.T_cam_obj[:3, 3]
        radius = float(np.linalg.norm(cat.get(o.label).vertices, axis=1).max())
        sideways = 0.5 * np.sqrt(2) * pts[:, 2] / min(intr.fx, intr.fy)  # m: half a pixel at that depth
        assert np.all(np.linalg.norm(pts - centre, axis=1) <= radius + sideways + 1e-4), o.label
        assert o.px_count_visib == vis.sum() and not (vis & ~frame.amodal_mask(o.instance_id)).any()
    assert set(np.unique(frame.instances)) <= set(range(len(frame.objects) + 1))


def test_back_projection_undistorts_each_pixel(distorted):
    _, frame = distorted
    intr = frame.camera.intrinsics
    mask = frame.instances > 0
    pts = lens.backproject(frame.depth, intr, mask)
    v, u = np.nonzero(mask & (frame.depth > 0))
    assert np.abs(_opencv(intr, pts) - np.stack([u, v], 1)).max() < 1e-6  # each point projects onto its pixel
    assert np.array_equal(mask_points(frame.depth, intr.K, mask, intr.dist), pts)
    clean = mask_points_without_outliers(frame.depth, intr.K, mask, dist=intr.dist)
    assert len(clean) > 0.8 * len(pts) and np.isin(clean.view([("", clean.dtype)] * 3),
                                                    pts.view([("", pts.dtype)] * 3)).all()


# ------------------------------------------------------------------------------------------------ datasets


def _digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.name != "dataset.json":
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _edit_json(path: Path, fn) -> None:
    content = json.loads(path.read_text())
    fn(content)
    path.write_text(json.dumps(content))


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    from tablesim.dataset.generate import GenerateConfig, generate

    cfg = GenerateConfig(num=2, preset="thesis", seed=7, shard_size=1, split="train=0.5,val=0.5",
                         camera=dict(CAMERA), polygons=True)
    roots = []
    for workers in (1, 2):
        root = tmp_path_factory.mktemp(f"lens{workers}")
        generate(root, cfg, workers=workers, show_progress=False)
        roots.append(root)
    return roots


def test_distorted_datasets_are_the_same_bytes_with_1_and_2_workers(datasets):
    assert _digest(datasets[0]) == _digest(datasets[1])


def test_the_files_carry_k_and_the_lens_and_the_reader_reads_them(datasets):
    from tablesim.dataset.reader import DatasetReader

    root = datasets[0]
    camera = json.loads((root / "bop" / "camera.json").read_text())
    assert camera[DIST_FILE_KEY] == LENS and camera["fx"] == CAMERA["fx"] and camera["cy"] == CAMERA["cy"]
    for sc in (root / "bop").glob("*/*/scene_camera.json"):
        assert all(e[DIST_FILE_KEY] == LENS for e in json.loads(sc.read_text()).values())
    coco = json.loads((root / "coco" / "train.json").read_text())
    assert all(im[DIST_FILE_KEY] == LENS for im in coco["images"])
    sample = next(iter(DatasetReader(root).split("train")))
    assert sample.camera.intrinsics.dist == tuple(LENS)


def test_the_checker_passes_a_distorted_dataset_and_catches_a_wrong_lens(datasets, tmp_path):
    import shutil

    from tablesim.dataset.check import check_dataset

    root = datasets[0]
    assert check_dataset(root) == []
    wrong = tmp_path / "wrong"
    shutil.copytree(root, wrong)
    scene_camera = next((wrong / "bop").glob("train/*/scene_camera.json"))
    _edit_json(scene_camera, lambda d: d["0"].__setitem__(DIST_FILE_KEY, [-0.2, *LENS[1:]]))
    problems = [str(p) for p in check_dataset(wrong)]
    assert any(DIST_FILE_KEY in p and "camera.json" in p for p in problems), problems

    pinhole = tmp_path / "pinhole"  # the lens taken out of every file: only the content checks can tell
    shutil.copytree(root, pinhole)

    def strip(d):
        for v in (d.values() if isinstance(d, dict) else d if isinstance(d, list) else ()):
            strip(v)
        if isinstance(d, dict):
            d.pop(DIST_FILE_KEY, None)
            d.pop("distortion", None)
    for p in [pinhole / "dataset.json", pinhole / "bop" / "camera.json", *pinhole.glob("bop/*/*/scene_camera.json"),
              *pinhole.glob("coco/*.json")]:
        _edit_json(p, strip)
    problems = [str(p) for p in check_dataset(pinhole)]
    assert any("reproject" in p or "agree with the posed model" in p for p in problems), problems
