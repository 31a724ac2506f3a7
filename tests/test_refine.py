"""Edge refinement (DoN + Euclidean clusters): synthetic ray-cast scenes with known geometry, then rendered
clutter and spread frames with the degraded and the ground-truth segmenter; the GrabCut baseline on rendered
frames."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from tablesim.camera import DEFAULT_CAMERA
from tablesim.errors import ConfigError
from tablesim.geometry import Camera, CameraIntrinsics, make_pose
from tablesim.metrics import iou
from tablesim.perception.cloud_ops import organised_cloud, smallest_eigenvectors
from tablesim.perception.refine import (
    DonRefiner,
    GrabCutConfig,
    GrabCutRefiner,
    RefineConfig,
    don_segmentation,
    euclidean_segmentation,
    fit_support_plane,
)
from tablesim.perception.segment import DegradedSegmenter
from tablesim.perception.types import Detection

# ----------------------------------------------------------------------------------------------------------------
# a ray-cast scene: the table z = 0 and axis-aligned boxes on it, seen from above at an angle


def look_at(eye, target) -> np.ndarray:
    """T_world_cam (OpenCV frame: x right, y down, z forward) of a camera at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.column_stack([x, y, z]), eye)


BOXES = [  # (lo, hi) corners in the world, metres: two boxes touching at x = 0, one apart
    ((-0.07, -0.04, 0.0), (0.0, 0.04, 0.08)),
    ((0.0, -0.05, 0.0), (0.06, 0.03, 0.05)),
    ((-0.03, 0.10, 0.0), (0.04, 0.16, 0.10)),
]


def raycast(boxes=BOXES, width=320, height=240, eye=(0.0, -0.55, 0.75), plane_z=0.0):
    """(depth (H, W) float32, instance ids (H, W) int, Camera) of the boxes on the plane z = ``plane_z``."""
    intr = CameraIntrinsics.centred(width, height, fy=DEFAULT_CAMERA.scaled(width, height).fy)
    T = look_at(eye, (0.0, 0.04, 0.0))
    cam = Camera(intr, T, 0.1, 7.0)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u, float)], -1)
    d = d_cam @ T[:3, :3].T  # world directions; the ray parameter t is the planar depth
    o = T[:3, 3]
    best = np.full((height, width), np.inf)
    ids = np.zeros((height, width), int)
    if plane_z is not None:
        t = np.where(d[..., 2] < 0, (plane_z - o[2]) / np.where(d[..., 2] < 0, d[..., 2], -1.0), np.inf)
        best = np.minimum(best, t)
    for k, (lo, hi) in enumerate(boxes, start=1):
        lo, hi = np.asarray(lo), np.asarray(hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
        best[hit], ids[hit] = tmin[hit], k
    depth = np.where(np.isfinite(best), best, 0.0).astype(np.float32)
    return depth, ids, cam


def eroded(mask: np.ndarray, px: int) -> np.ndarray:
    import cv2

    return cv2.erode(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)).astype(bool)


@pytest.fixture(scope="module")
def synthetic():
    depth, ids, cam = raycast()
    gts = [ids == k for k in range(1, len(BOXES) + 1)]
    dets = [Detection(f"box{k}", 1, 1.0, eroded(g, 2)) for k, g in enumerate(gts)]
    return depth, cam, gts, dets


def test_plane_removal_finds_the_known_plane(synthetic):
    depth, cam, _, _ = synthetic
    P = organised_cloud(depth, cam.K)
    up = cam.T_world_cam[2, :3]
    plane = fit_support_plane(P, depth > 0, up, RefineConfig())
    # world z = 0 in the camera frame: R[2, :] . p + t_z = 0
    assert np.degrees(np.arccos(min(1.0, plane.normal @ up))) < 0.2
    assert abs(plane.d - cam.T_world_cam[2, 3]) < 1e-3
    assert plane.inliers > 0.5 * (depth > 0).sum()


def test_plane_is_the_table_not_the_floor_and_respects_the_up_direction():
    # a finite table top (a thin slab) over a floor 0.7 m lower that fills more of the image
    table = ((-0.18, -0.08, -0.03), (0.18, 0.22, 0.0))
    depth, ids, cam = raycast(boxes=[*BOXES, table], plane_z=-0.7, eye=(0.0, -0.9, 0.9))
    floor = (ids == 0) & (depth > 0)
    assert floor.sum() > (ids == len(BOXES) + 1).sum()
    P = organised_cloud(depth, cam.K)
    up = cam.T_world_cam[2, :3]
    # scored around the objects (what the refiner does with the detections' box), the table wins
    v, u = np.nonzero((ids >= 1) & (ids <= len(BOXES)))
    roi = (v.min() - 20, v.max() + 21, u.min() - 20, u.max() + 21)
    plane = fit_support_plane(P, depth > 0, up, RefineConfig(), roi=roi)
    assert abs(plane.d - cam.T_world_cam[2, 3]) < 1e-3
    dets = [Detection("b", 1, 1.0, eroded(ids == k, 2)) for k in range(1, len(BOXES) + 1)]
    assert abs(DonRefiner().refine(dets, depth, cam).plane.d - cam.T_world_cam[2, 3]) < 1e-3
    # with world up pointing sideways in the camera frame no horizontal plane exists
    assert fit_support_plane(P, depth > 0, np.array([1.0, 0.0, 0.0]), RefineConfig()) is None


def test_smallest_eigenvectors_match_numpy():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(200, 3, 3))
    A = A @ A.transpose(0, 2, 1)
    cov = A[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    ours = smallest_eigenvectors(cov)
    ref = np.linalg.eigh(A)[1][:, :, 0]
    assert np.all(np.abs(np.abs(np.einsum("ij,ij->i", ours, ref)) - 1) < 1e-6)


def test_refinement_completes_eroded_masks_without_stealing(synthetic):
    depth, cam, gts, dets = synthetic
    res = DonRefiner().refine(dets, depth, cam)
    assert res.status == "ok" and len(res.detections) == len(dets)
    before = [iou(d.mask, g) for d, g in zip(dets, gts)]
    after = [iou(d.mask, g) for d, g in zip(res.detections, gts)]
    assert np.mean(after) > np.mean(before) + 0.10, (before, after)
    assert min(a - b for a, b in zip(after, before)) > 0.05
    assert min(after) > 0.9
    for k, (d0, d1) in enumerate(zip(dets, res.detections)):
        assert d1.mask.dtype == bool and d1.mask.shape == d0.mask.shape
        assert np.all(d1.mask[d0.mask]), "a refined mask is a superset of its input mask"
        assert (d1.label, d1.category_id, d1.score) == (d0.label, d0.category_id, d0.score)
        for j, other in enumerate(dets):
            if j != k:
                assert not (d1.mask & other.mask).any(), "never take pixels another mask owns"
                assert not (d1.mask & res.detections[j].mask).any(), "refined masks stay disjoint"
    # the pixels gained are the eroded ring, not the table: precision of the added pixels
    for d0, d1, g in zip(dets, res.detections, gts):
        added = d1.mask & ~d0.mask
        assert added.sum() > 0 and (added & g).sum() / added.sum() > 0.9


def test_refinement_is_deterministic(synthetic):
    depth, cam, _, dets = synthetic
    a = DonRefiner(RefineConfig(seed=3)).refine(dets, depth, cam)
    b = DonRefiner(RefineConfig(seed=3)).refine(dets, depth, cam)
    assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a.detections, b.detections))
    assert a.plane.d == b.plane.d and np.array_equal(a.plane.normal, b.plane.normal)


def test_assign_cluster_mode_and_no_close_also_hold_the_invariants(synthetic):
    depth, cam, gts, dets = synthetic
    before = np.mean([iou(d.mask, g) for d, g in zip(dets, gts)])
    point = np.mean([iou(d.mask, g) for d, g in zip(DonRefiner()(dets, depth, cam), gts)])
    for cfg in (RefineConfig(assign="cluster"), RefineConfig(close_px=0)):
        out = DonRefiner(cfg)(dets, depth, cam)
        score = np.mean([iou(d.mask, g) for d, g in zip(out, gts)])
        assert score > before
        if cfg.assign == "cluster":  # the paper's rule gives the ring shared by the touching boxes to one box
            assert point > score + 0.05
        for k, d in enumerate(out):
            assert np.all(d.mask[dets[k].mask])
            assert not any((d.mask & o.mask).any() for j, o in enumerate(dets) if j != k)


def test_baselines_segment_unlabelled_instances(synthetic):
    depth, cam, gts, _ = synthetic
    euc = euclidean_segmentation(depth, cam)
    # the two touching boxes are one Euclidean cluster, the box apart is another
    best_apart = max(iou(m, gts[2]) for m in euc)
    best_pair = max(iou(m, gts[0] | gts[1]) for m in euc)
    assert best_apart > 0.9 and best_pair > 0.9
    don = don_segmentation(depth, cam)
    assert don and all(m.dtype == bool and m.shape == depth.shape for m in don)
    # at a high threshold DoN keeps edges and creases, not flat faces: far from a full box (the paper's Table 1)
    edges = don_segmentation(depth, cam, RefineConfig(don_threshold=0.25, min_cluster_size=5))
    assert edges and max(iou(m, gts[2]) for m in edges) < 0.8


# ----------------------------------------------------------------------------------------------------------------
# bad input


def test_bad_input_is_a_config_error(synthetic):
    depth, cam, _, dets = synthetic
    ref = DonRefiner()
    with pytest.raises(ConfigError, match="shape"):
        ref(dets, depth[:-1], cam)
    nan = depth.copy()
    nan[5, 5] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        ref(dets, nan, cam)
    with pytest.raises(ConfigError, match="depth >= 0"):
        ref(dets, -depth, cam)
    bad_K = SimpleNamespace(K=np.eye(3) * [0.0, 1.0, 1.0], T_world_cam=cam.T_world_cam)
    with pytest.raises(ConfigError, match="fx, fy > 0"):
        ref(dets, depth, bad_K)
    with pytest.raises(ConfigError, match="3x3"):
        ref(dets, depth, SimpleNamespace(K=np.eye(2), T_world_cam=cam.T_world_cam))
    with pytest.raises(ConfigError, match="mask"):
        ref([Detection("x", 1, 1.0, np.zeros((3, 3), bool))], depth, cam)
    with pytest.raises(ConfigError, match="radius_small < radius_large"):
        RefineConfig(radius_small=0.05, radius_large=0.01)
    with pytest.raises(ConfigError, match="assign"):
        RefineConfig(assign="nearest")


def test_unrefinable_input_comes_back_unchanged(synthetic):
    depth, cam, _, dets = synthetic
    ref = DonRefiner()
    res = ref.refine([], depth, cam)
    assert res.detections == [] and res.status == "no_detections"
    res = ref.refine(dets, np.zeros_like(depth), cam)
    assert res.status == "no_depth" and all(a is b for a, b in zip(res.detections, dets))
    # a camera whose "up" is the viewing direction: no support plane is horizontal
    sideways = Camera(cam.intrinsics, make_pose(np.eye(3)[[1, 2, 0]].T @ np.eye(3), cam.T_world_cam[:3, 3]))
    res = ref.refine(dets, depth, sideways)
    assert res.status == "no_plane" and all(a is b for a, b in zip(res.detections, dets))
    # a detection with no valid depth under it is left as it is
    hole = depth.copy()
    hole[dets[2].mask] = 0.0
    res = ref.refine(dets, hole, cam)
    assert res.notes[2] == "no_valid_depth" and res.detections[2] is dets[2]


# ----------------------------------------------------------------------------------------------------------------
# rendered frames (320x240): clutter with degraded masks gains, spread scenes with exact masks lose nothing


def _frames(preset_name: str, seeds):
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    preset = load_preset(preset_name, camera=DEFAULT_CAMERA.scaled(320, 240))
    out = []
    with Renderer(320, 240) as r:
        for i in seeds:
            f = r.render(sample_scene(preset, sample_rng(5, i)), amodal=False)
            truth = [SimpleNamespace(label=o.label, category_id=o.category_id,
                                     mask_visib=f.visible_mask(o.instance_id)) for o in f.objects]
            out.append((f, [t for t in truth if t.mask_visib.sum() >= 20]))
    return out


@pytest.fixture(scope="module")
def clutter_frames():
    return _frames("clutter", range(3))


@pytest.fixture(scope="module")
def thesis_frames():
    return _frames("thesis", range(2))


def _mean_ious(frames, segmenter, refiner):
    before, after = [], []
    for i, (f, truth) in enumerate(frames):
        dets = segmenter(f.rgb, f.depth, f.camera, truth=truth, rng=np.random.default_rng(i))
        out = refiner(dets, f.depth, f.camera)
        for t in truth:
            before.append(max([iou(d.mask, t.mask_visib) for d in dets] or [0.0]))
            after.append(max([iou(d.mask, t.mask_visib) for d in out] or [0.0]))
        for k, (d0, d1) in enumerate(zip(dets, out)):
            assert np.all(d1.mask[d0.mask])
            assert not any((d1.mask & o.mask).any() for j, o in enumerate(dets) if j != k)
    return float(np.mean(before)), float(np.mean(after))


def test_rendered_clutter_gains_at_least_five_points(clutter_frames):
    before, after = _mean_ious(clutter_frames, DegradedSegmenter(), DonRefiner())
    assert after >= before + 0.05, (before, after)


def test_rendered_spread_scenes_with_exact_masks_lose_nothing(thesis_frames):
    from tablesim.perception.segment import GroundTruthSegmenter

    before, after = _mean_ious(thesis_frames, GroundTruthSegmenter(), DonRefiner())
    assert before == 1.0 and after >= before - 1e-3, after
    before, after = _mean_ious(thesis_frames, DegradedSegmenter(), DonRefiner())
    assert after > before, (before, after)


def test_config_is_frozen():
    cfg = RefineConfig()
    from dataclasses import FrozenInstanceError

    with pytest.raises(FrozenInstanceError):
        cfg.don_threshold = 0.5  # type: ignore[misc]
    assert replace(cfg, don_threshold=0.1).don_threshold == 0.1


# ----------------------------------------------------------------------------------------------------------------
# GrabCut baseline (colour): degraded masks of rendered objects, determinism, bad parameters


def _grabcut_ious(frames, refiner):
    before, after = [], []
    for i, (f, truth) in enumerate(frames):
        dets = DegradedSegmenter()(f.rgb, f.depth, f.camera, truth=truth, rng=np.random.default_rng(i))
        out = refiner(dets, f.depth, f.camera, rgb=f.rgb)
        assert [(d.label, d.score) for d in out] == [(d.label, d.score) for d in dets]
        for k, d in enumerate(out):
            assert d.mask.dtype == bool and d.mask.shape == f.depth.shape
            assert not any((d.mask & o.mask).any() for j, o in enumerate(out) if j != k), "outputs stay disjoint"
            assert not any((d.mask & o.mask).any() for j, o in enumerate(dets) if j != k), "no other input's pixels"
        for t in truth:
            before.append(max([iou(d.mask, t.mask_visib) for d in dets] or [0.0]))
            after.append(max([iou(d.mask, t.mask_visib) for d in out] or [0.0]))
    return np.array(before), np.array(after)


def test_grabcut_raises_the_iou_of_degraded_masks_of_rendered_objects(clutter_frames):
    before, after = _grabcut_ious(clutter_frames, GrabCutRefiner())
    assert after.mean() >= before.mean() + 0.05, (before.mean(), after.mean())
    assert (after > before).mean() >= 0.75, (before, after)  # most objects gain, not a few by a lot


def test_grabcut_is_deterministic_whatever_opencv_drew_before(clutter_frames):
    import cv2

    f, truth = clutter_frames[1]
    dets = DegradedSegmenter()(f.rgb, f.depth, f.camera, truth=truth, rng=np.random.default_rng(1))
    runs = []
    for seed in (5, 12345):  # other users of OpenCV's RNG in between: its state differs on each run
        cv2.setRNGSeed(seed)
        cv2.randu(np.zeros((100, 3)), 0, 1)
        runs.append(GrabCutRefiner().refine(dets, f.depth, f.camera, rgb=f.rgb))
    a, b = runs
    assert a.status == b.status == "ok" and a.notes == b.notes
    assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a.detections, b.detections))
    assert any(not np.array_equal(x.mask, d.mask) for x, d in zip(a.detections, dets)), "GrabCut changed masks"


def test_grabcut_needs_the_rgb_and_refuses_bad_parameters(synthetic):
    depth, cam, _, dets = synthetic
    res = GrabCutRefiner().refine(dets, depth, cam)
    assert res.status == "no_rgb" and all(a is b for a, b in zip(res.detections, dets))
    assert GrabCutRefiner().refine([], depth, cam, rgb=None).status == "no_detections"
    rgb = np.zeros((*depth.shape, 3), np.uint8)
    with pytest.raises(ConfigError, match=r"rgb image \(H, W, 3\) uint8"):
        GrabCutRefiner()(dets, depth, cam, rgb=rgb[:-1])
    with pytest.raises(ConfigError, match="rgb image"):
        GrabCutRefiner()(dets, depth, cam, rgb=rgb.astype(np.float32))
    for kwargs, match in [({"outer_px": 0}, "outer_px > 0"), ({"inner_px": -1.0}, "inner_px >= 0"),
                          ({"outer_px": float("nan")}, "finite"), ({"iterations": 0}, "iterations an integer >= 1"),
                          ({"iterations": 2.5}, "iterations an integer"), ({"seed": -1}, "seed an integer >= 0"),
                          ({"inner_px": True}, "inner_px a finite number")]:
        with pytest.raises(ConfigError, match=match):
            GrabCutConfig(**kwargs)


def test_grabcut_keeps_a_mask_too_small_to_model(synthetic):
    depth, cam, gts, _ = synthetic
    tiny = np.zeros_like(gts[0])
    v, u = np.argwhere(gts[0])[len(np.argwhere(gts[0])) // 2]
    tiny[v:v + 3, u:u + 3] = True
    det = Detection("box", 1, 1.0, tiny)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (*depth.shape, 3)).astype(np.uint8)
    res = GrabCutRefiner().refine([det], depth, cam, rgb=rgb)
    assert res.notes == ("too_small",) and res.detections[0] is det
