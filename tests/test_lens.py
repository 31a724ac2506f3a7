"""The stages after rendering, through the lens: the ROS ``CameraInfo`` carries the coefficients (read back by
rosbags), the DoN refiner, the trackers, the mesh pose's fit score, the depth noise's incidence angles and the VSD
renderer project and back-project through it (each against OpenCV's ``projectPoints`` / ``undistortPoints`` or a
distorted render of the same scene), and a pinhole camera keeps its numbers."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from tablesim import bop_metrics, lens
from tablesim.camera import CameraConfig
from tablesim.catalog import load_catalog
from tablesim.errors import ConfigError
from tablesim.geometry import backproject
from tablesim.metrics import iou
from tablesim.perception import registration as reg
from tablesim.perception.cloud_ops import organised_cloud
from tablesim.perception.pose import MeshPose
from tablesim.perception.refine import DonRefiner
from tablesim.perception.segment import DegradedSegmenter
from tablesim.perception.track import GaussianTracker, ParticleTracker
from tablesim.perception.types import Detection, PoseEstimate
from tablesim.presets import load_preset
from tablesim.ros import messages as rm
from tablesim.ros.mcap import McapRecorder
from tablesim.ros.sources import frame_of_render
from tablesim.scene import sample_scene
from tablesim.seeding import sample_rng
from tablesim.sensors import DepthSensor, viewing_angles

#: Strong barrel distortion with tangential terms (about 20 px at the corners of 160x120), an off-centre K.
LENS = [-0.28, 0.09, 0.0012, -0.0009, -0.012]
CAMERA = {"width": 160, "height": 120, "fx": 110.0, "fy": 107.4, "cx": 82.1, "cy": 57.3, "distortion": LENS}
PINHOLE = {k: v for k, v in CAMERA.items() if k != "distortion"}
CATALOG = load_catalog()


def opencv_project(intr, P) -> np.ndarray:
    """(n, 2) pixels of camera-frame points (n, 3) by ``cv2.projectPoints``."""
    uv, _ = cv2.projectPoints(np.asarray(P, np.float64), np.zeros(3), np.zeros(3), intr.K, np.asarray(intr.dist))
    return uv.reshape(-1, 2)


def opencv_rays(intr, uv) -> np.ndarray:
    """(n, 2) normalized rays of (n, 2) pixels by ``cv2.undistortPoints`` (iterated to convergence)."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    pts = np.asarray(uv, np.float64).reshape(-1, 1, 2)
    return cv2.undistortPoints(pts, intr.K, np.asarray(intr.dist), None, None, None, crit).reshape(-1, 2)


# ------------------------------------------------------------------------------------------------ renders


@pytest.fixture(scope="module")
def renderer():
    """A renderer of its own: it is left drawing this module's canvas, which the shared one must not be."""
    from tablesim.render import Renderer

    with Renderer(CAMERA["width"], CAMERA["height"]) as r:
        yield r


def _render(renderer, camera: dict, seed: int = 5):
    preset = load_preset("thesis", camera=dict(camera), num_objects=5, exact=True)
    scene = sample_scene(preset, sample_rng(seed, 0))
    return scene, renderer.render(scene)


@pytest.fixture(scope="module")
def frames(renderer):
    """The same scene rendered through the lens and with the pinhole of the same K."""
    return {"lens": _render(renderer, CAMERA), "pinhole": _render(renderer, PINHOLE)}


# ------------------------------------------------------------------------------------------------ ROS 2


def read_back(path: Path) -> dict[str, list]:
    """topic -> messages decoded by rosbags (an independent reader)."""
    out: dict[str, list] = {}
    with AnyReader([Path(path)]) as reader:
        for c, _, raw in reader.messages():
            out.setdefault(c.topic, []).append(reader.deserialize(raw, c.msgtype))
    return out


def test_camera_info_carries_the_lens_through_a_recording(frames, tmp_path):
    """rosbags reads ``plumb_bob`` and the coefficients; the reader puts them back in the intrinsics, and the
    point cloud is the depth back-projected through the lens (OpenCV's undistortPoints)."""
    _, frame = frames["lens"]
    intr = frame.camera.intrinsics
    with McapRecorder(tmp_path / "lens.mcap", points=True) as rec:
        rec.write(frame_of_render(0.0, frame))
    topics = read_back(tmp_path / "lens.mcap")
    for name in ("/head_camera/color/camera_info", "/head_camera/depth/camera_info"):
        (msg,) = topics[name]
        assert msg.distortion_model == "plumb_bob" and np.allclose(msg.d, LENS, rtol=0, atol=0)
        camera = rm.camera_of_info(msg)
        assert camera.intrinsics == intr
    (cloud,) = topics["/head_camera/depth/points"]
    xyz = np.frombuffer(cloud.data.tobytes(), "<f4").reshape(cloud.width, 4)[:, :3]
    v, u = np.nonzero(frame.depth > 0)
    rays = opencv_rays(intr, np.stack([u, v], 1))
    z = frame.depth[v, u].astype(np.float64)
    assert np.allclose(xyz, np.column_stack([rays * z[:, None], z]), atol=1e-5)


def test_a_pinhole_camera_info_has_zero_d_and_other_models_are_refused():
    plain = CameraConfig.from_dict(PINHOLE).intrinsics()
    info = rm.camera_info(plain, 0)
    assert info["distortion_model"] == "plumb_bob" and info["d"] == [0.0] * 5
    assert rm.camera_of_info(info).intrinsics == plain
    assert rm.camera_of_info({**info, "distortion_model": "equidistant"}).intrinsics == plain  # zero d: rectified
    with pytest.raises(ConfigError, match="expected distortion_model 'plumb_bob'.*found 'equidistant'"):
        rm.camera_of_info({**info, "distortion_model": "equidistant", "d": [0.1, 0.0, 0.0, 0.0]})
    with pytest.raises(ConfigError, match="found 8"):
        rm.camera_of_info({**info, "d": [0.1] + [0.0] * 7})  # rational_polynomial's length under plumb_bob


# ------------------------------------------------------------------------------------------------ DoN refiner


def test_the_refiners_organised_cloud_looks_along_the_undistorted_rays(frames):
    """Each pixel's point is its depth along OpenCV's undistorted ray; a pinhole camera keeps K's rays exactly."""
    _, frame = frames["lens"]
    intr = frame.camera.intrinsics
    P = organised_cloud(frame.depth, intr.K, intr.dist)
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    rays = opencv_rays(intr, np.stack([u.ravel(), v.ravel()], 1)).reshape(intr.height, intr.width, 2)
    assert np.allclose(P[..., :2], rays * frame.depth[..., None], atol=1e-5) and np.array_equal(P[..., 2], frame.depth)
    plain = frames["pinhole"][1]
    K = plain.camera.K
    assert np.array_equal(organised_cloud(plain.depth, K, ()), organised_cloud(plain.depth, K))
    assert np.allclose(organised_cloud(plain.depth, K)[..., :2].reshape(-1, 2)[plain.depth.ravel() > 0],
                       backproject(plain.depth, K)[:, :2], atol=1e-6)


def _truth(frame):
    return [SimpleNamespace(label=o.label, category_id=o.category_id, mask_visib=frame.visible_mask(o.instance_id))
            for o in frame.objects if frame.visible_mask(o.instance_id).sum() >= 20]


def _refined(frame):
    """(mean IoU before, mean IoU after, support plane) of the DoN refiner on degraded true masks."""
    truth = _truth(frame)
    dets = DegradedSegmenter()(frame.rgb, frame.depth, frame.camera, truth=truth, rng=np.random.default_rng(0))
    res = DonRefiner().refine(dets, frame.depth, frame.camera)
    before = np.mean([max(iou(d.mask, t.mask_visib) for d in dets) for t in truth])
    after = np.mean([max(iou(d.mask, t.mask_visib) for d in res.detections) for t in truth])
    return before, after, res.plane


def test_don_refinement_through_the_lens_finds_the_table_and_masks_as_on_the_pinhole(frames):
    """The same scene through the lens and through the pinhole: the same support plane (the table is flat only
    along the undistorted rays: K's rays bend it by about 0.8 deg and 7 mm here) and masks as good."""
    b_pin, a_pin, plane_pin = _refined(frames["pinhole"][1])
    b_lens, a_lens, plane_lens = _refined(frames["lens"][1])
    angle = np.degrees(np.arccos(np.clip(plane_pin.normal @ plane_lens.normal, -1.0, 1.0)))
    assert angle < 0.4 and abs(plane_pin.d - plane_lens.d) < 0.004, (angle, plane_pin.d, plane_lens.d)
    assert a_lens - b_lens >= 0.75 * (a_pin - b_pin) > 0 and a_lens > 0.94, (b_pin, a_pin, b_lens, a_lens)


# ------------------------------------------------------------------------------------------------ trackers


@pytest.fixture(scope="module")
def frames_320():
    """Two scenes at 320x240 (the trackers' 3 px cells and rounding to pixels need the detail), each through the
    lens of ``CAMERA`` (scaled) and through the pinhole of the same K: [(lens frame, pinhole frame), ...]."""
    from tablesim.render import Renderer

    big = {**CAMERA, "width": 320, "height": 240, "fx": 2 * CAMERA["fx"], "fy": 2 * CAMERA["fy"],
           "cx": 2 * CAMERA["cx"] + 0.5, "cy": 2 * CAMERA["cy"] + 0.5}
    pin = {k: v for k, v in big.items() if k != "distortion"}
    with Renderer(320, 240) as r:
        return [(_render(r, big, seed)[1], _render(r, pin, seed)[1]) for seed in (5, 6)]


def _as_pinhole(camera):
    """The camera with its lens dropped (what a stage that ignores the lens sees)."""
    return replace(camera, intrinsics=replace(camera.intrinsics, dist=()))


def test_the_trackers_score_the_true_pose_through_the_lens_as_on_the_pinhole(frames_320):
    """Mean over the objects: the true pose scores nearly as high on the distorted frame as on the pinhole one
    (0.90 against 0.93: the distorted depth is the nearest canvas pixel's, and barrel distortion shrinks the
    objects near the edges), far higher than when the lens is ignored (0.77) or a pose 1 cm off (0.56)."""
    tr = ParticleTracker(seed=0)
    rows = []
    for fl, fp in frames_320:
        for o in fl.objects:
            T = fl.camera.T_world_cam @ o.T_cam_obj
            off = T.copy()
            off[:3, 3] += fl.camera.T_world_cam[:3, :3] @ [0.01, 0.0, 0.0]
            T_pin = fp.camera.T_world_cam @ fp.object(o.instance_id).T_cam_obj
            rows.append([tr.score(T, o.label, fl.depth, fl.camera), tr.score(T_pin, o.label, fp.depth, fp.camera),
                         tr.score(T, o.label, fl.depth, _as_pinhole(fl.camera)),
                         tr.score(off, o.label, fl.depth, fl.camera)])
    lens_, pin, ignored, shifted = np.mean(rows, axis=0)
    assert lens_ >= pin - 0.06 and lens_ > ignored + 0.08 and lens_ > shifted + 0.2, np.round(rows, 3)


@pytest.mark.parametrize(("tracker", "tol"), [(ParticleTracker, 0.003), (GaussianTracker, 0.0055)])
def test_the_trackers_pull_a_shifted_pose_back_through_the_lens(frames_320, tracker, tol):
    """Each object starts 8 mm off along the camera's x axis: after 10 updates on the distorted frame the mean
    error is within ``tol`` (here 1.6 and 4.1 mm; ignoring the lens leaves 5.1 and 7.2 mm, undistorting the
    refinement's pixels with K alone 8.9 and 28 mm)."""
    errors = []
    for frame, _ in frames_320:
        for o in frame.objects:
            T = o.T_cam_obj.copy()
            T[:3, 3] += frame.camera.T_cam_world[:3, :3] @ [0.008, 0.0, 0.0]
            tr = tracker(seed=2)
            tr.initialize([PoseEstimate(o.label, o.category_id, T, 1.0, o.instance_id)], frame.camera)
            errs = [np.linalg.norm(tr.update(frame.depth, frame.camera, 0.1)[0].T_cam_obj[:3, 3] - o.T_cam_obj[:3, 3])
                    for _ in range(10)]
            errors.append(float(np.mean(errs[-4:])))
    assert np.mean(errors) < tol, np.round(errors, 4)


# ------------------------------------------------------------------------------------------------ mesh pose


def _violations(frame, dist) -> np.ndarray:
    """(objects,) the mesh pose fit score's free-space violation of each true pose, its depth image seen through
    the lens ``dist``, the observed cloud back-projected through the frame's own lens."""
    bk, intr = reg.Backend("numpy"), frame.camera.intrinsics
    out = []
    for o in frame.objects:
        cls = CATALOG.get(o.label)
        X = lens.backproject(frame.depth, intr, frame.visible_mask(o.instance_id))[None]
        Y, Yn = cls.model_points[None], cls.model_normals[None]
        _, viol = reg.fit_scores(bk, X, np.ones(X.shape[:2]), Y, Yn, np.ones(Y.shape[:2]), o.T_cam_obj[None, :3, :3],
                                 o.T_cam_obj[None, :3, 3], frame.depth, intr.K, tau=0.004, dist=dist)
        out.append(float(viol[0]))
    return np.array(out)


def test_the_mesh_pose_fit_score_projects_through_the_lens(frames_320):
    """The true pose's free-space violation (visible model points whose pixel measures a surface behind them) is
    about as low on the distorted frame as on the pinhole one (0.08 and 0.06 here), not the 0.18 of K's
    projection on the distorted frame."""
    lens_, pin, ignored = (np.mean([_violations(f, d) for f, d in fs]) for fs in (
        [(fl, fl.camera.intrinsics.dist) for fl, _ in frames_320], [(fp, ()) for _, fp in frames_320],
        [(fl, ()) for fl, _ in frames_320]))
    assert lens_ <= pin + 0.04 and ignored >= lens_ + 0.05, (lens_, pin, ignored)


def test_the_mesh_pose_scores_its_hypotheses_through_the_cameras_lens(frames_320, monkeypatch):
    """``MeshPose`` hands the camera's coefficients to every fit score, and finds the pose on a distorted frame."""
    seen = []
    scores = reg.fit_scores

    def spy(*args, **kwargs):
        seen.append(kwargs.get("dist", ()))
        return scores(*args, **kwargs)

    monkeypatch.setattr(reg, "fit_scores", spy)
    frame = frames_320[0][0]
    o = max(frame.objects, key=lambda o: o.px_count_visib)
    det = Detection(o.label, o.category_id, 1.0, frame.visible_mask(o.instance_id))
    (est,) = MeshPose()([det], frame.depth, frame.camera)
    assert seen and all(d == tuple(LENS) for d in seen)
    assert est.status == "ok" and np.linalg.norm(est.T_cam_obj[:3, 3] - o.T_cam_obj[:3, 3]) < 0.01


# ------------------------------------------------------------------------------------------------ VSD


def test_vsd_of_the_true_pose_on_a_distorted_render_is_zero(frames):
    """The model depth renderer draws through the lens: each object's depth alone at its true pose is the
    render's depth on its visible pixels, VSD's ground-truth visibility is the object's visible mask, and VSD of
    the true pose is 0."""
    from tablesim.eval.model_depth import ModelDepthRenderer

    _, frame = frames["lens"]
    intr = frame.camera.intrinsics
    errors, overlaps = [], []
    with ModelDepthRenderer(intr) as mdr:
        for o in frame.objects:
            cls = CATALOG.get(o.label)
            d = mdr.depth(cls, o.T_cam_obj)
            vis = frame.visible_mask(o.instance_id)
            assert d.shape == intr.shape and np.all(d[vis] > 0)
            assert np.abs(d[vis] - frame.depth[vis]).max() < 1e-3, o.label
            dist_m, dist_t = (bop_metrics.distance_image(x, intr.K, intr.dist) for x in (d, frame.depth))
            overlaps.append(iou(bop_metrics.vsd_visibility(dist_m, dist_m, dist_t, bop_metrics.VSD_DELTA)[1], vis))
            errors.append(max(bop_metrics.vsd(d, d, frame.depth, intr.K, diameter=cls.diameter, dist=intr.dist)))
    assert max(errors) < 1e-9 and min(overlaps) > 0.97, (errors, overlaps)


def test_vsd_distances_look_along_the_undistorted_rays(frames):
    _, frame = frames["lens"]
    intr = frame.camera.intrinsics
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    rays = opencv_rays(intr, np.stack([u.ravel(), v.ravel()], 1)).reshape(intr.height, intr.width, 2)
    expected = frame.depth * np.sqrt((rays**2).sum(-1) + 1.0)
    assert np.allclose(bop_metrics.distance_image(frame.depth, intr.K, intr.dist), expected, rtol=1e-9, atol=0)
    plain = frames["pinhole"][1]
    assert np.array_equal(bop_metrics.distance_image(plain.depth, plain.camera.K, ()),
                          bop_metrics.distance_image(plain.depth, plain.camera.K))


# ------------------------------------------------------------------------------------------------ depth noise


def _plane_depth(intr, n, d) -> np.ndarray:
    """(H, W) float32 planar z of the plane ``n . p + d = 0`` (camera frame) along OpenCV's undistorted rays."""
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    rays = np.column_stack([opencv_rays(intr, np.stack([u.ravel(), v.ravel()], 1)), np.ones(u.size)])
    return (-d / (rays @ n)).reshape(intr.shape).astype(np.float32), rays.reshape(intr.shape + (3,))


def test_incidence_angles_follow_the_undistorted_rays(frames):
    """A tilted plane seen through the lens: the noise model's incidence angle at each pixel is the angle
    between the plane's normal and the pixel's undistorted ray (K's rays bend the plane: up to 12 deg off)."""
    intr = frames["lens"][1].camera.intrinsics
    n = np.array([0.0, -0.8, -0.6])
    depth, rays = _plane_depth(intr, n, 0.9)
    expected = np.arccos(np.abs(rays @ n) / np.linalg.norm(rays, axis=-1))
    inner = (slice(1, -1), slice(1, -1))
    err = np.degrees(np.abs(viewing_angles(depth, intr) - expected))[inner]
    assert err.max() < 0.01, err.max()
    assert np.degrees(np.abs(viewing_angles(depth, intr.K) - expected))[inner].max() > 2.0
    plain = CameraConfig.from_dict(PINHOLE).intrinsics()
    assert np.array_equal(viewing_angles(depth, plain), viewing_angles(depth, plain.K))


def test_the_depth_sensor_reads_a_distorted_frame_through_its_lens(frames):
    _, frame = frames["lens"]
    sensor = DepthSensor("kinect", near=0.4, far=7.0)
    read = sensor.read(frame, np.random.default_rng(3)).depth
    assert np.array_equal(read, sensor.measure(frame.depth, frame.camera.intrinsics, np.random.default_rng(3),
                                               frame.rgb))
    assert not np.array_equal(read, sensor.measure(frame.depth, frame.camera.K, np.random.default_rng(3), frame.rgb))


# ------------------------------------------------------------------------------------------------ pictures


def test_image_points_are_opencvs_projection_and_the_pinhole_keeps_k(frames):
    from tablesim.geometry import project
    from tablesim.lens import project_K as image_points

    intr = frames["lens"][1].camera.intrinsics
    P = np.random.default_rng(0).uniform([-0.3, -0.2, 0.6], [0.3, 0.2, 1.5], (50, 3))
    np.testing.assert_allclose(image_points(intr.K, P, intr.dist), opencv_project(intr, P), atol=1e-9)
    np.testing.assert_array_equal(image_points(intr.K, P), project(intr.K, P))


def test_overlay_outlines_follow_the_lens(frames_320):
    """The mesh silhouette through the lens covers the rendered full silhouette of the distorted image about as
    well as the pinhole one covers the pinhole image's (IoU 0.92-0.98 against 0.93-0.98 here); drawn with K alone
    on the distorted image it is off (down to 0.66)."""
    from tablesim.metrics import iou
    from tablesim.viz import mesh_silhouette

    def cover(frame, o, dist=()):
        cls = CATALOG.get(o.label)
        sil = mesh_silhouette(cls.vertices, cls.faces, o.T_cam_obj, frame.camera.K, frame.shape, dist)
        return iou(sil, frame.amodal[o.instance_id - 1])

    k_only = []
    for lens_frame, pin_frame in frames_320:
        dist = lens_frame.camera.intrinsics.dist
        for o, p in zip(lens_frame.objects, pin_frame.objects, strict=True):
            through, pinhole = cover(lens_frame, o, dist), cover(pin_frame, p)
            assert through > pinhole - 0.05, (o.label, through, pinhole)
            k_only.append(cover(lens_frame, o))
    assert min(k_only) < 0.8
