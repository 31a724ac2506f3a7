"""Pose estimation: point-cloud helpers, batched CPD/ICP (numpy == torch), MeshPose on synthetic and rendered
data, MaskPose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tablesim import metrics
from tablesim.catalog import load_catalog
from tablesim.geometry import invert, make_pose, rot_z
from tablesim.perception import registration as reg
from tablesim.perception.pointcloud import (
    depth_noise_level,
    estimate_normals,
    mask_points,
    mask_points_without_outliers,
    remove_statistical_outliers,
    smooth_masked_depth,
    voxel_downsample,
)
from tablesim.perception.pose import MaskPose, MeshPose, class_ray_offset, visible_points
from tablesim.perception.types import Detection

CAT = load_catalog()


def _camera_pose() -> np.ndarray:
    """A head camera 1 m above and behind the origin, looking down 60 degrees (OpenCV frame)."""
    el = math.radians(60)
    z = np.array([math.cos(el), 0.0, -math.sin(el)])  # forward
    x = np.array([0.0, -1.0, 0.0])
    y = np.cross(z, x)
    return make_pose(np.stack([x, y, z], axis=1), -0.9 * z)


T_WORLD_CAM = _camera_pose()


@pytest.fixture(scope="module")
def estimator():
    # heavy uniform outliers (20 %): a stricter statistical outlier removal and a longer ICP
    # (and the full model and more observed points in the fine stage, for sub-degree accuracy)
    return MeshPose(dtype="float64", icp_iters=40, outlier_k=16, outlier_ratio=1.0, m_fine=2048, n_fine=500)


def _synthetic(label: str, rng, yaw: float, stable: int = 0, noise: float = 0.0015, outliers: float = 0.2):
    """A partial view of the class's dense surface in one of its resting poses, with noise and outliers."""
    cls = CAT.get(label)
    T_world_obj = make_pose(rot_z(yaw)) @ cls.stable_poses[stable]
    T_cam_obj = invert(T_WORLD_CAM) @ T_world_obj
    pts, idx = cls.mesh.sample(6000, return_index=True, seed=int(rng.integers(1 << 30)))
    nrm = cls.mesh.face_normals[idx]
    view = T_cam_obj[:3, :3].T @ (T_cam_obj[:3, 3] / np.linalg.norm(T_cam_obj[:3, 3]))
    vis = visible_points(pts, nrm, view, 0.004)
    P = pts[vis] @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    P = P + rng.normal(scale=noise, size=P.shape)
    n_out = int(outliers * len(P) / (1 - outliers))
    lo, hi = P.min(0) - 0.02, P.max(0) + 0.02
    P = np.concatenate([P, rng.uniform(lo, hi, size=(n_out, 3))])
    return P, T_cam_obj


def _errors(label, T_est, T_gt):
    cls = CAT.get(label)
    R_e, t_e, R_g, t_g = T_est[:3, :3], T_est[:3, 3], T_gt[:3, :3], T_gt[:3, 3]
    return (metrics.rotation_error_deg(R_e, R_g), metrics.translation_error(t_e, t_g),
            metrics.adds(R_e, t_e, R_g, t_g, cls.model_points))


# ------------------------------------------------------------------------------------------------ point clouds


def test_outlier_removal_voxels_and_normals():
    rng = np.random.default_rng(0)
    plane = np.c_[rng.uniform(-0.05, 0.05, (500, 2)), np.full(500, 1.0)]
    cloud = np.concatenate([plane, [[0.0, 0.0, 1.3], [0.2, 0.2, 0.8]]])
    kept, keep = remove_statistical_outliers(cloud, k=8, ratio=2.0)
    assert not keep[-2:].any() and keep[:500].mean() > 0.95
    down = voxel_downsample(plane, 0.01)
    assert 80 <= len(down) <= 121
    n = estimate_normals(plane, k=10)
    assert np.allclose(n, [0, 0, -1], atol=1e-6)  # oriented to the camera at the origin
    assert remove_statistical_outliers(cloud[:3])[0].shape == (3, 3)


# ------------------------------------------------------------------------------------------------ CPD / ICP


def _toy_problem(B=3, seed=1):
    rng = np.random.default_rng(seed)
    cls = CAT.get("teapot")
    Y, Yn = cls.model_points[::8], cls.model_normals[::8]
    R_true = np.stack([rot_z(0.3 * b) for b in range(B)])
    X = np.einsum("bij,mj->bmi", R_true, Y[::2]) + rng.normal(scale=0.001, size=(B, len(Y[::2]), 3))
    X = X + np.array([0.0, 0.0, 0.8])
    R0 = np.stack([rot_z(0.3 * b + 0.25) for b in range(B)])
    t0 = np.tile([0.005, 0.0, 0.8], (B, 1))
    Yb, Ynb = np.repeat(Y[None], B, 0), np.repeat(Yn[None], B, 0)
    return X, np.ones(X.shape[:2]), Yb, Ynb, np.ones((B, len(Y))), R0, t0, R_true


def test_cpd_fixed_scale_recovers_rotation_and_torch_equals_numpy():
    X, xw, Y, Yn, yw, R0, t0, R_true = _toy_problem()
    out = {}
    for lib in ("numpy", "torch"):
        bk = reg.Backend(lib, "cpu", "float64")
        args = [bk.asarray(a) for a in (X, xw, Y, Yn, yw, R0, t0)]
        R, t, s2 = reg.cpd_rigid(bk, *args, w=0.1, iters=40, visibility=False)
        R2, t2, _ = reg.icp_point_to_plane(bk, args[0], args[1], args[2], args[3], args[4], R, t, 8,
                                           visibility=False)
        out[lib] = [bk.numpy(a) for a in (R, t, s2, R2, t2)]
    for a, b in zip(out["numpy"], out["torch"]):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9)
    R, t, s2 = out["numpy"][:3]
    for b in range(len(R)):
        assert metrics.rotation_error_deg(R[b], R_true[b]) < 1.0
        assert np.linalg.norm(t[b] - [0, 0, 0.8]) < 0.002
    assert np.all(np.sqrt(s2) < 0.003)  # the fixed-scale variance update shrinks to the noise level


def test_polar_rotations_of_large_batches_equal_the_svd_kabsch_rotations():
    """Batches from POLAR_MIN_BATCH on take the polar iteration; reflections, rank-deficient and zero matrices
    fall back to the SVD: every row is the Kabsch rotation U diag(1, 1, det(U V^T)) V^T."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(reg.POLAR_MIN_BATCH + 12, 3, 3))
    A[1] = 0.0
    A[2, :, 2] = 0.0
    A[3] = np.diag([1.0, 0.5, 1e-9])
    A[4] = A[5] * np.array([1.0, 1.0, -1.0])
    U, _, Vh = np.linalg.svd(A)
    d = np.linalg.det(U @ Vh)
    want = (U * np.stack([np.ones_like(d), np.ones_like(d), d], 1)[:, None, :]) @ Vh
    keep = np.ones(len(A), bool)
    keep[1] = False  # any rotation is closest to the zero matrix
    for dtype, tol in (("float64", 1e-9), ("float32", 2e-6)):
        bk = reg.Backend("numpy", dtype=dtype)
        got = reg.proper_rotation(bk, bk.asarray(A))
        assert got.dtype == bk.dtype
        np.testing.assert_allclose(got[keep], want[keep], atol=tol)
        np.testing.assert_allclose(np.linalg.det(got.astype(np.float64)), 1.0, atol=tol)


def test_icp_goes_on_from_another_run_of_the_same_schedule():
    X, xw, Y, Yn, yw, R0, t0, _ = _toy_problem()
    bk = reg.Backend("numpy", dtype="float64")
    R, t, step = reg.icp_point_to_plane(bk, X, xw, Y, Yn, yw, R0, t0, 6, visibility=False)
    Ra, ta, _ = reg.icp_point_to_plane(bk, X, xw, Y, Yn, yw, R0, t0, 2, visibility=False, total=6)
    Rb, tb, step_b = reg.icp_point_to_plane(bk, X, xw, Y, Yn, yw, Ra, ta, 4, visibility=False, first=2, total=6)
    np.testing.assert_allclose(Rb, R, atol=1e-12)
    np.testing.assert_allclose(tb, t, atol=1e-12)
    np.testing.assert_allclose(step_b, step, atol=1e-12)


def test_fixed_scale_variance_update_is_the_expected_residual():
    """s2 after one M-step equals sum P |x - R y - t|^2 / (3 N_P) for the R, t of that step."""
    X, xw, Y, Yn, yw, R0, t0, _ = _toy_problem(B=1)
    bk = reg.Backend("numpy", dtype="float64")
    s2_0 = np.array([1e-4])
    R, t, s2 = reg.cpd_rigid(bk, X, xw, Y, Yn, yw, R0, t0, w=0.1, iters=1, s2=s2_0, visibility=False)
    Q0 = Y[0] @ R0[0].T + t0[0]
    D0 = ((Q0[:, None] - X[0][None]) ** 2).sum(-1)
    G = np.exp(-D0 / (2 * s2_0[0])) / len(Y[0])
    c = (2 * math.pi * s2_0[0]) ** 1.5 * 0.1 / 0.9 / X.shape[1]
    P = G / (G.sum(0) + c)
    Q1 = Y[0] @ R[0].T + t[0]
    D1 = ((Q1[:, None] - X[0][None]) ** 2).sum(-1)
    assert s2[0] == pytest.approx((P * D1).sum() / (3 * P.sum()), rel=1e-9)


# ------------------------------------------------------------------------------------------------ MeshPose


@pytest.mark.parametrize("label,yaw,stable", [("teapot", -2.0, 0), ("jug", 2.5, 1), ("jug", -1.0, 0),
                                              ("teapot", 0.3, 2), ("cup", -0.5, 1)])
def test_mesh_pose_recovers_asymmetric_objects(estimator, label, yaw, stable):
    rng = np.random.default_rng(stable + 10 * len(label))
    P, T_gt = _synthetic(label, rng, yaw, stable)
    (est,) = estimator.estimate_points([label], [P], T_WORLD_CAM)
    r_err, t_err, _ = _errors(label, est.T_cam_obj, T_gt)
    assert est.status == "ok" and est.has_rotation
    assert r_err < 1.0 and t_err < 0.002, (r_err, t_err)


@pytest.mark.parametrize("label", ["cube", "sphere", "bowl", "cylinder", "lego_toy"])
def test_mesh_pose_symmetric_objects_by_adds(estimator, label):
    rng = np.random.default_rng(5)
    P, T_gt = _synthetic(label, rng, 0.4)
    (est,) = estimator.estimate_points([label], [P], T_WORLD_CAM)
    assert _errors(label, est.T_cam_obj, T_gt)[2] < 0.003


def test_mesh_pose_batched_frame_and_too_few_points(estimator):
    rng = np.random.default_rng(3)
    labels = ["lego_toy", "jug", "bowl", "cube"]
    data = [_synthetic(lb, rng, 0.5 * i) for i, lb in enumerate(labels)]
    ests = estimator.estimate_points(labels + ["cup"], [P for P, _ in data] + [np.zeros((5, 3))], T_WORLD_CAM)
    assert [e.detection for e in ests] == list(range(5))
    for e, (_, T), lb in zip(ests, data, labels):
        assert _errors(lb, e.T_cam_obj, T)[2] < 0.003
    assert ests[-1].status == "too_few_points"
    # through the image API: empty and tiny masks give the status, not an exception
    from tablesim.geometry import Camera, CameraIntrinsics

    cam = Camera(CameraIntrinsics.centred(64, 48, 40.0), T_WORLD_CAM)
    depth = np.full((48, 64), 1.0, np.float32)
    tiny = np.zeros((48, 64), bool)
    tiny[10, 10:13] = True
    dets = [Detection("cup", 5, 1.0, np.zeros((48, 64), bool)), Detection("cup", 5, 1.0, tiny)]
    assert [e.status for e in estimator(dets, depth, cam)] == ["too_few_points"] * 2
    assert estimator([], depth, cam) == []


def test_mesh_pose_torch_equals_numpy():
    rng = np.random.default_rng(11)
    labels = ["teapot", "cup"]
    clouds = [_synthetic(lb, rng, 1.0)[0] for lb in labels]
    a = MeshPose(backend="numpy", dtype="float64").estimate_points(labels, clouds, T_WORLD_CAM)
    b = MeshPose(backend="torch", device="cpu", dtype="float64").estimate_points(labels, clouds, T_WORLD_CAM)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x.T_cam_obj, y.T_cam_obj, atol=1e-7)
        assert x.status == y.status


def test_depth_noise_level_and_masked_smoothing():
    rng = np.random.default_rng(3)
    v, u = np.mgrid[0:60, 0:80].astype(np.float64)
    plane = 1.0 + 0.002 * u - 0.001 * v  # a slanted plane
    mask = np.zeros((60, 80), bool)
    mask[10:50, 15:65] = True
    depth = np.where(mask, plane, 2.0)  # background far behind: never averaged in
    assert depth_noise_level(depth, mask) < 1e-6
    smooth = smooth_masked_depth(depth, mask, 4)
    np.testing.assert_allclose(smooth[mask], plane[mask], atol=1e-6)  # planes stay planes, up to the edges
    assert np.all(smooth[~mask] == 2.0)
    noisy = depth + np.where(mask, rng.uniform(-0.03, 0.03, depth.shape), 0.0)
    sigma = depth_noise_level(noisy, mask)
    assert 0.8 * 0.03 / math.sqrt(3) < sigma < 1.2 * 0.03 / math.sqrt(3)
    err = smooth_masked_depth(noisy, mask, 4)[mask] - plane[mask]
    assert np.std(err) < 0.25 * np.std(noisy[mask] - plane[mask])


# ------------------------------------------------------------------------------------------------ rendered


@pytest.fixture(scope="module")
def rendered():
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    preset = load_preset("thesis", camera={"width": 320, "height": 240, "fy": 214.8}, num_objects=7, exact=True)
    frames = []
    with Renderer(320, 240) as r:
        for i in range(2):
            frames.append(r.render(sample_scene(preset, sample_rng(21, i))))
    return frames


def _gt_detections(frame):
    dets, gts = [], []
    for o in frame.objects:
        mask = frame.instances == o.instance_id
        if mask.sum() >= 30:
            dets.append(Detection(o.label, o.category_id, 1.0, mask))
            gts.append(o)
    return dets, gts


def test_mesh_pose_on_rendered_frames(rendered):
    est = MeshPose()
    errs = []
    for frame in rendered:
        dets, gts = _gt_detections(frame)
        for e, o in zip(est(dets, frame.depth, frame.camera), gts):
            errs.append(_errors(o.label, e.T_cam_obj, o.T_cam_obj)[2])
    errs = np.array(errs)
    assert len(errs) >= 10
    assert np.mean(errs < 0.01) >= 0.8, np.round(errs * 1000, 1)


def test_outlier_removal_over_the_pixel_window_keeps_what_the_kd_tree_keeps(rendered):
    """The window search finds the same k nearest neighbours as a KD-tree but at depth edges: the kept points
    agree (>= 97 % of each object's), and a flying pixel planted inside a mask is removed by both."""
    K = rendered[0].camera.K
    for frame in rendered:
        depth = frame.depth.copy()
        for o in frame.objects:
            mask = frame.instances == o.instance_id
            if mask.sum() < 60:
                continue
            v, u = np.argwhere(mask)[len(np.argwhere(mask)) // 2]
            depth[v, u] += 0.2  # 20 cm behind its neighbours
            pts = mask_points(depth, K, mask)
            want = {tuple(p) for p in remove_statistical_outliers(pts, 8, 2.0)[0]}
            got = {tuple(p) for p in mask_points_without_outliers(depth, K, mask, 8, 2.0)}
            assert len(want ^ got) <= 0.03 * len(pts), (o.label, len(want ^ got), len(pts))
            flying = tuple(mask_points(depth, K, mask & (np.arange(mask.size).reshape(mask.shape)
                                                          == v * mask.shape[1] + u))[0])
            assert flying not in got and flying not in want
    assert mask_points_without_outliers(depth, K, np.zeros_like(mask)).shape == (0, 3)


def test_mask_pose_offset_and_ray_class_bias(rendered):
    frame = rendered[0]
    dets, gts = _gt_detections(frame)
    base = MaskPose()(dets, frame.depth, frame.camera)
    shifted = MaskPose(0.02)(dets, frame.depth, frame.camera)
    for a, b in zip(base, shifted):
        assert not a.has_rotation and a.status == "ok"
        c = a.T_cam_obj[:3, 3]
        np.testing.assert_allclose(b.T_cam_obj[:3, 3], c + 0.02 * c / np.linalg.norm(c))
    biased = MaskPose(bias="ray_class")(dets, frame.depth, frame.camera)
    e0 = np.mean([np.linalg.norm(a.T_cam_obj[:3, 3] - o.T_cam_obj[:3, 3]) for a, o in zip(base, gts)])
    e1 = np.mean([np.linalg.norm(a.T_cam_obj[:3, 3] - o.T_cam_obj[:3, 3]) for a, o in zip(biased, gts)])
    assert e1 < e0
    assert 0.0 < class_ray_offset(CAT.get("sphere")) < 0.03
    with pytest.raises(Exception, match="bias"):
        MaskPose(bias="z")


def test_mesh_pose_under_heavy_depth_noise(rendered):
    """The thesis' heavy noise (up to 60 mm, blurred): the masked depth smoothing keeps ADD-S near the clean one."""
    from tablesim.sensors import heavy_noise

    clean, heavy, raw = [], [], []
    est, est_raw = MeshPose(), MeshPose(denoise_above=0.0)
    for i, frame in enumerate(rendered):
        dets, gts = _gt_detections(frame)
        noisy = heavy_noise(frame.depth, frame.camera.K, np.random.default_rng(i))
        for out, depth, e in ((clean, frame.depth, est), (heavy, noisy, est), (raw, noisy, est_raw)):
            out += [_errors(o.label, p.T_cam_obj, o.T_cam_obj)[2] for p, o in zip(e(dets, depth, frame.camera), gts)]
    clean, heavy, raw = np.array(clean), np.array(heavy), np.array(raw)
    assert heavy.max() < 0.01 and heavy.mean() < 0.0045, np.round(heavy * 1000, 1)  # 3.3 mm here (clean 1.8)
    assert heavy.mean() < clean.mean() + 0.0025
    assert heavy.mean() < 0.75 * raw.mean()  # without smoothing: 5.9 mm
