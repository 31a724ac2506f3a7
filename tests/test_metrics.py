"""Hand-computed cases for tablesim.metrics (pose errors, AUC, IoU, detection rates, COCO AP)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from tablesim import metrics as M
from tablesim.codecs import encode_mask
from tablesim.dataset.coco import load_coco
from tablesim.errors import ConfigError


def axis_angle(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues' rotation matrix about ``axis`` by ``angle_rad``."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * K @ K


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def sphere_points(n: int, radius: float) -> np.ndarray:
    """Fibonacci sphere: n nearly uniform points."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (3 - math.sqrt(5)) * i
    r = np.sqrt(1 - z * z)
    return radius * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def cylinder_points(radius: float, height: float, n_theta: int = 360, n_z: int = 20, n_rings: int = 8) -> np.ndarray:
    """Side on an (angle, height) grid, caps as concentric rings on the same angles: symmetric about z in steps
    of 360 / n_theta degrees."""
    theta = 2 * math.pi * np.arange(n_theta) / n_theta
    c, s = np.cos(theta), np.sin(theta)
    zs = np.linspace(-height / 2, height / 2, n_z)
    side = np.stack([np.tile(radius * c, n_z), np.tile(radius * s, n_z), np.repeat(zs, n_theta)], axis=1)
    caps = []
    for rho in radius * np.arange(1, n_rings) / n_rings:
        for z in (-height / 2, height / 2):
            caps.append(np.stack([rho * c, rho * s, np.full(n_theta, z)], axis=1))
    return np.concatenate([side, *caps, [[0, 0, -height / 2], [0, 0, height / 2]]])


def box_points(extents=(0.08, 0.05, 0.03), n: int = 9) -> np.ndarray:
    """Grid points on the six faces of a centred box (symmetric under x -> -x, y -> -y, z -> -z)."""
    ex, ey, ez = (e / 2 for e in extents)
    u = np.linspace(-1, 1, n)
    a, b = np.meshgrid(u, u, indexing="ij")
    a, b = a.ravel(), b.ravel()
    faces = []
    for sign in (-1, 1):
        faces.append(np.stack([np.full_like(a, sign * ex), a * ey, b * ez], axis=1))
        faces.append(np.stack([a * ex, np.full_like(a, sign * ey), b * ez], axis=1))
        faces.append(np.stack([a * ex, b * ey, np.full_like(a, sign * ez)], axis=1))
    return np.unique(np.round(np.concatenate(faces), 12), axis=0)


# An asymmetric, sparse model: four points >= 6 cm apart, so a 1 cm shift keeps every nearest neighbour.
TETRA = np.array([[0.0, 0.0, 0.0], [0.10, 0.0, 0.0], [0.0, 0.07, 0.0], [0.02, 0.03, 0.09]])
T_GT = np.array([0.1, -0.05, 0.8])


# ------------------------------------------------------------------------------------------------------------
# pose errors


def test_identical_poses_give_exactly_zero_and_perfect_scores():
    rng = np.random.default_rng(0)
    pts = rng.normal(scale=0.03, size=(500, 3))
    for _ in range(5):
        R, t = random_rotation(rng), rng.normal(size=3)
        assert M.add(R, t, R, t, pts) == 0.0
        assert M.adds(R, t, R, t, pts) == 0.0
        assert M.adds_position_only(R, t, R, t, pts) == 0.0
        assert M.adds_rotation_only(R, t, R, t, pts) == 0.0
        assert M.rotation_error_deg(R, R) == 0.0
        assert M.translation_error(t, t) == 0.0
    # the batched path too (its model-frame trick must not leave 1e-17 residues)
    Rs = np.stack([random_rotation(rng) for _ in range(9)])
    ts = rng.normal(size=(9, 3))
    errors = M.pose_errors_batch(Rs, ts, Rs, ts, pts, workers=2)
    for name, values in errors.items():
        assert np.all(values == 0.0), name
    assert M.adds_auc(errors["adds"]) == 100.0
    zeros = np.zeros(37)
    assert M.adds_auc(zeros) == 100.0  # exactly
    assert M.adds_auc(zeros, max_threshold=0.03) == 100.0
    assert M.fraction_below(zeros) == 100.0


def test_known_offset_gives_the_offset():
    R = axis_angle([1, 2, 3], 0.7)
    offset = np.array([0.006, 0.0, 0.008])  # |offset| = 1 cm
    t_est = T_GT + offset
    assert M.add(R, t_est, R, T_GT, TETRA) == pytest.approx(0.01, abs=1e-15)
    assert M.adds(R, t_est, R, T_GT, TETRA) == pytest.approx(0.01, abs=1e-15)
    assert M.translation_error(t_est, T_GT) == pytest.approx(0.01, abs=1e-15)
    # position-only keeps the estimate's t (1 cm off); rotation-only keeps its (correct) R
    R_wrong = axis_angle([0, 0, 1], 0.3) @ R
    assert M.adds_position_only(R_wrong, t_est, R, T_GT, TETRA) == pytest.approx(0.01, abs=1e-15)
    assert M.adds_position_only(None, t_est, R, T_GT, TETRA) == pytest.approx(0.01, abs=1e-15)
    assert M.adds_rotation_only(R, t_est, R, T_GT, TETRA) == 0.0
    assert M.adds_rotation_only(R, None, R, T_GT, TETRA) == 0.0
    # t as a (3, 1) column, as bop_toolkit passes it
    assert M.add(R, t_est.reshape(3, 1), R, T_GT.reshape(3, 1), TETRA) == pytest.approx(0.01, abs=1e-15)


def test_adds_direction_is_gt_to_nearest_estimate():
    # a dense cluster plus a few far points: the two directions of the nearest-point mean differ by ~5 %
    rng = np.random.default_rng(5)
    pts = np.concatenate([rng.normal(scale=0.002, size=(50, 3)), rng.normal(scale=0.05, size=(10, 3))])
    R, t = random_rotation(rng), np.array([0.01, 0.0, 0.0])
    est, gt = pts @ R.T + t, pts
    d = np.linalg.norm(gt[:, None, :] - est[None, :, :], axis=2)  # d[i, j] = |gt_i - est_j|
    gt_to_est, est_to_gt = d.min(axis=1).mean(), d.min(axis=0).mean()
    assert abs(gt_to_est - est_to_gt) > 0.03 * gt_to_est
    assert M.adds(R, t, np.eye(3), np.zeros(3), pts) == pytest.approx(gt_to_est, rel=1e-12)  # bop adi's direction
    assert M.adds_batch(R, t, np.eye(3), np.zeros(3), pts)[0] == pytest.approx(gt_to_est, rel=1e-12)


def test_rotated_sphere_adds_below_sampling_resolution_add_analytic():
    radius, n = 0.05, 4000
    pts = sphere_points(n, radius)
    spacing = math.sqrt(4 * math.pi * radius**2 / n)  # ~2.8 mm between neighbouring samples
    axis, angle = np.array([1.0, -2.0, 0.5]), math.radians(40)
    R = axis_angle(axis, angle)
    e_adds = M.adds(R, T_GT, np.eye(3), T_GT, pts)
    e_add = M.add(R, T_GT, np.eye(3), T_GT, pts)
    assert e_adds < 0.5 * spacing
    # ADD: a point at distance rho from the axis moves 2 rho sin(angle / 2)
    k = axis / np.linalg.norm(axis)
    rho = np.linalg.norm(pts - np.outer(pts @ k, k), axis=1)
    assert e_add == pytest.approx(np.mean(2 * rho * math.sin(angle / 2)), rel=1e-12)
    # continuous sphere: E[rho] = r * E[sin(polar angle)] = r * pi / 4
    assert e_add == pytest.approx(2 * math.sin(angle / 2) * radius * math.pi / 4, rel=1e-2)
    assert e_add > 10 * e_adds
    # the thesis' rotation-only score on a sphere: the same small number (its 97 % instead of 100 %)
    assert M.adds_rotation_only(R, None, np.eye(3), T_GT, pts) == pytest.approx(e_adds, abs=1e-15)


def test_cylinder_rotated_about_its_axis():
    radius, height, n_theta = 0.04, 0.1, 360
    pts = cylinder_points(radius, height, n_theta)
    R_gt = axis_angle([1, 1, 0], 0.4)
    # a whole number of grid steps (25 deg): the point set maps onto itself
    R_est = R_gt @ axis_angle([0, 0, 1], math.radians(25))
    assert M.adds(R_est, T_GT, R_gt, T_GT, pts) < 1e-12
    rho = np.linalg.norm(pts[:, :2], axis=1)
    assert M.add(R_est, T_GT, R_gt, T_GT, pts) == pytest.approx(np.mean(2 * rho * math.sin(math.radians(12.5))))
    # half a grid step off (25.5 deg): nearest neighbour at most 2 rho sin(0.25 deg) away
    R_est = R_gt @ axis_angle([0, 0, 1], math.radians(25.5))
    e_adds = M.adds(R_est, T_GT, R_gt, T_GT, pts)
    assert e_adds <= np.mean(2 * rho * math.sin(math.radians(0.25))) + 1e-15
    assert M.add(R_est, T_GT, R_gt, T_GT, pts) == pytest.approx(np.mean(2 * rho * math.sin(math.radians(12.75))))
    assert M.rotation_error_deg(R_est, R_gt) == pytest.approx(25.5, abs=1e-9)


@pytest.mark.parametrize("axis", [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
def test_box_flipped_180_degrees(axis):
    pts = box_points()
    R_gt = axis_angle([0.3, -1, 2], 1.1)
    R_est = R_gt @ axis_angle(axis, math.pi)
    assert M.adds(R_est, T_GT, R_gt, T_GT, pts) < 1e-12
    k = np.asarray(axis, dtype=float)
    rho = np.linalg.norm(pts - np.outer(pts @ k, k), axis=1)
    e_add = M.add(R_est, T_GT, R_gt, T_GT, pts)
    assert e_add == pytest.approx(np.mean(2 * rho), rel=1e-12)
    assert e_add > 0.03
    assert M.rotation_error_deg(R_est, R_gt) == pytest.approx(180.0, abs=1e-9)


@pytest.mark.parametrize("angle_deg", [1e-4, 0.5, 37.0, 90.0, 135.0, 179.9999, 180.0])
def test_rotation_error_of_known_axis_angle(angle_deg):
    rng = np.random.default_rng(int(angle_deg * 1000))
    R_gt = random_rotation(rng)
    R_est = axis_angle(rng.normal(size=3), math.radians(angle_deg)) @ R_gt
    assert M.rotation_error_deg(R_est, R_gt) == pytest.approx(angle_deg, abs=1e-8)
    assert M.rotation_error_deg(R_gt, R_est) == pytest.approx(angle_deg, abs=1e-8)


def test_rotation_error_matches_bop_formula():
    rng = np.random.default_rng(1)
    for _ in range(200):
        Ra, Rb = random_rotation(rng), random_rotation(rng)
        c = min(1.0, max(-1.0, 0.5 * (np.trace(Ra @ np.linalg.inv(Rb)) - 1.0)))  # bop_toolkit pose_error.re
        assert M.rotation_error_deg(Ra, Rb) == pytest.approx(math.degrees(math.acos(c)), abs=1e-6)


def test_batched_equals_scalar():
    rng = np.random.default_rng(2)
    for pts in (TETRA, sphere_points(700, 0.04), rng.normal(scale=0.03, size=(900, 3))):
        m = 23
        R_gt = np.stack([random_rotation(rng) for _ in range(m)])
        t_gt = rng.normal(scale=0.3, size=(m, 3)) + [0, 0, 1]
        R_est = np.stack([axis_angle(rng.normal(size=3), rng.uniform(0, math.pi)) @ R for R in R_gt])
        t_est = t_gt + rng.normal(scale=0.02, size=(m, 3))
        tree = M.model_tree(pts)
        got = M.pose_errors_batch(R_est, t_est, R_gt, t_gt, pts, tree=tree)
        for i in range(m):
            args = (R_est[i], t_est[i], R_gt[i], t_gt[i], pts)
            assert got["add"][i] == pytest.approx(M.add(*args), rel=1e-12, abs=1e-15)
            assert got["adds"][i] == pytest.approx(M.adds(*args), rel=1e-12, abs=1e-15)
            assert got["adds_position_only"][i] == pytest.approx(M.adds_position_only(*args), rel=1e-12, abs=1e-15)
            assert got["adds_rotation_only"][i] == pytest.approx(M.adds_rotation_only(*args), rel=1e-12, abs=1e-15)
            assert got["translation_error"][i] == pytest.approx(M.translation_error(t_est[i], t_gt[i]), rel=1e-14)
            assert got["rotation_error_deg"][i] == pytest.approx(M.rotation_error_deg(R_est[i], R_gt[i]), abs=1e-9)
        np.testing.assert_allclose(M.adds_batch(R_est, t_est, R_gt, t_gt, pts), got["adds"], rtol=1e-12)
        np.testing.assert_allclose(M.add_batch(R_est, t_est, R_gt, t_gt, pts), got["add"], rtol=1e-12)
        # one GT pose shared by all estimates (broadcast)
        shared = M.adds_batch(R_est, t_est, R_gt[0], t_gt[0], pts, tree=tree)
        expected = [M.adds(R_est[i], t_est[i], R_gt[0], t_gt[0], pts) for i in range(m)]
        np.testing.assert_allclose(shared, expected, rtol=1e-12, atol=1e-15)
    none_R, none_t = np.zeros((0, 3, 3)), np.zeros((0, 3))
    assert M.adds_batch(none_R, none_t, none_R, none_t, TETRA).shape == (0,)


# ------------------------------------------------------------------------------------------------------------
# AUC, < 2 cm, curve


def vocap_reference(errors, max_distance=0.1):
    """Line-by-line transcription of the YCB-Video toolbox (plot_accuracy_keyframe.m + VOCap), 1-based."""
    D = [math.inf if e > max_distance else e for e in errors]
    d = sorted(D)
    n = len(d)
    accuracy = [k / n for k in range(1, n + 1)]  # cumsum(ones(1, n)) / n
    rec = [x for x in d if math.isfinite(x)]  # index = isfinite(rec)
    prec = [a for x, a in zip(d, accuracy) if math.isfinite(x)]
    mrec = [0.0, *rec, max_distance]
    mpre = [0.0, *prec, prec[-1]]
    for i in range(2, len(mpre) + 1):  # for i = 2:numel(mpre)
        mpre[i - 1] = max(mpre[i - 1], mpre[i - 2])
    idx = [i + 1 for i in range(1, len(mrec)) if mrec[i] != mrec[i - 1]]  # find(mrec(2:end) ~= mrec(1:end-1)) + 1
    return 100 * sum((mrec[i - 1] - mrec[i - 2]) * mpre[i - 1] for i in idx) / max_distance


def test_auc_hand_examples():
    # [0.0, 0.05, 0.2]: 0.2 > 0.1 -> inf; finite d = [0, 0.05] with accuracy [1/3, 2/3].
    # mrec = [0, 0, 0.05, 0.1], mpre = [0, 1/3, 2/3, 2/3]; mrec changes at 0 -> 0.05 and 0.05 -> 0.1:
    # area = 0.05 * 2/3 + 0.05 * 2/3 = 1/15; / 0.1 -> 66.67 %.
    assert M.adds_auc([0.0, 0.05, 0.2]) == pytest.approx(200 / 3, abs=1e-12)
    # with a tie: [0.01, 0.01, 0.03, 0.2] -> d = [.01, .01, .03], acc = [.25, .5, .75];
    # area = .01 * .25 (the first of the tie) + .02 * .75 + .07 * .75 = .07 -> 70 %.
    assert M.adds_auc([0.01, 0.2, 0.03, 0.01]) == pytest.approx(70.0, abs=1e-12)
    # VOCap credits each step with its right end: one 5 cm error scores 100 (at most 100 / n above the CDF area)
    assert M.adds_auc([0.05]) == pytest.approx(100.0, abs=1e-12)
    assert M.adds_auc([0.05, 0.05]) == pytest.approx(75.0, abs=1e-12)  # .05 * .5 + .05 * 1
    # an error of exactly the maximum is kept (only "> max" becomes inf); all failures score 0
    assert M.adds_auc([0.1]) == pytest.approx(100.0)
    assert M.adds_auc([0.2, math.inf, 0.100001]) == 0.0
    assert M.adds_auc([0.0, math.inf]) == pytest.approx(50.0)
    assert math.isnan(M.adds_auc([]))
    assert M.adds_auc(np.array([0.01, 0.02]), max_threshold=0.05) == pytest.approx(
        100 * (0.01 * 0.5 + 0.04 * 1.0) / 0.05, abs=1e-12
    )


def test_auc_matches_ycb_reference_on_random_errors():
    rng = np.random.default_rng(3)
    for trial in range(30):
        n = int(rng.integers(1, 400))
        errors = rng.exponential(0.03, size=n)
        if trial % 3 == 0:
            errors = np.round(errors, 3)  # ties
        if trial % 5 == 0:
            errors[: n // 4] = 0.0
        if not np.isfinite(errors).all() or (errors <= 0.1).sum() == 0:
            continue
        assert M.adds_auc(errors) == pytest.approx(vocap_reference(list(errors)), abs=1e-9)
        assert M.adds_auc(errors, 0.05) == pytest.approx(vocap_reference(list(errors), 0.05), abs=1e-9)


def test_fraction_below_and_curve():
    assert M.fraction_below([0.02, 0.0199, math.inf, 0.5]) == 25.0  # strictly below, as the toolbox's d < 0.02
    assert M.fraction_below([0.01, 0.03], threshold=0.05) == 100.0
    assert math.isnan(M.fraction_below([]))
    x, acc = M.accuracy_curve([0.0, 0.05, 0.2, math.inf], n=11)
    np.testing.assert_allclose(x, np.linspace(0, 0.1, 11))
    np.testing.assert_allclose(acc, [25, 25, 25, 25, 25, 50, 50, 50, 50, 50, 50])
    assert np.all(np.diff(acc) >= 0)
    _, acc = M.accuracy_curve([], n=5)
    assert np.isnan(acc).all()


# ------------------------------------------------------------------------------------------------------------
# masks, detections, COCO


def rect(shape, y0, y1, x0, x1):
    m = np.zeros(shape, dtype=bool)
    m[y0:y1, x0:x1] = True
    return m


def test_iou():
    a, b = rect((10, 10), 0, 4, 0, 5), rect((10, 10), 2, 6, 0, 5)  # 20 px each, overlap 10
    assert M.iou(a, b) == pytest.approx(10 / 30)
    assert M.iou(a, a) == 1.0
    assert M.iou(a, ~a) == 0.0
    assert M.iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 0.0  # documented: as pycocotools
    assert M.iou(a.astype(np.uint8), b) == pytest.approx(1 / 3)


def scene_masks():
    shape = (30, 40)
    gt = [rect(shape, 0, 10, 0, 10), rect(shape, 0, 10, 20, 30), rect(shape, 15, 25, 5, 15)]
    return shape, gt, ["cube", "cup", "bowl"]


def test_detection_and_error_rates():
    shape, gt, labels = scene_masks()
    det = [
        rect(shape, 0, 10, 1, 10),  # cube, right class (IoU 0.9)
        rect(shape, 0, 10, 20, 29),  # on the cup, but called "bowl": wrong class
        rect(shape, 26, 30, 30, 40),  # nothing there: false positive
    ]  # the bowl is missed
    m = M.match_detections(gt, labels, det, ["cube", "bowl", "cube"], [0.9, 0.8, 0.7])
    assert m.gt_to_det.tolist() == [0, 1, -1]
    assert m.det_to_gt.tolist() == [0, 1, -1]
    assert m.wrong_class.tolist() == [False, True, False]
    np.testing.assert_allclose(m.gt_iou, [0.9, 0.9, 0.0])
    rates = M.detection_rates(m)
    assert rates["detection_rate"] == pytest.approx(200 / 3)  # 2 of 3 GT objects detected
    assert rates["error_rate"] == pytest.approx(50.0)  # 1 of the 2 detected has the wrong class
    assert rates["n_unmatched_detections"] == 1  # the false positive enters neither rate
    # all right: 100 % detected, 0 % errors; a wrong class raises the error rate, never the detection rate
    perfect = M.match_detections(gt, labels, gt, labels, [1, 1, 1])
    assert M.detection_rates(perfect)["detection_rate"] == 100.0
    assert M.detection_rates(perfect)["error_rate"] == 0.0
    one_wrong = M.match_detections(gt, labels, gt, ["cube", "cup", "jug"], [1, 1, 1])
    assert M.detection_rates(one_wrong)["detection_rate"] == 100.0
    assert M.detection_rates(one_wrong)["error_rate"] == pytest.approx(100 / 3)
    # pooled over images: 5 of 6 detected, 1 wrong of 5
    pooled = M.detection_rates([perfect, M.match_detections(gt, labels, gt[:2], ["cube", "jug"], [1, 1])])
    assert pooled["detection_rate"] == pytest.approx(500 / 6)
    assert pooled["error_rate"] == pytest.approx(20.0)
    empty = M.detection_rates(M.match_detections([], [], [], [], []))
    assert math.isnan(empty["detection_rate"]) and math.isnan(empty["error_rate"])


def test_matching_is_greedy_by_score_and_one_to_one():
    shape, gt, labels = scene_masks()
    near = rect(shape, 0, 10, 0, 9)  # IoU 0.9 with gt[0]
    exact = gt[0]
    m = M.match_detections(gt, labels, [near, exact], ["cube", "cube"], [0.9, 0.5])
    assert m.gt_to_det.tolist() == [0, -1, -1]  # the higher score takes it, the duplicate stays unmatched
    assert m.det_to_gt.tolist() == [0, -1]
    # below the IoU threshold nothing matches
    small = rect(shape, 0, 3, 0, 3)
    assert M.match_detections(gt, labels, [small], ["cube"], [1.0]).n_matched == 0
    assert M.match_detections(gt, labels, [small], ["cube"], [1.0], iou_threshold=0.05).n_matched == 1


def coco_fixture():
    """Two images, two categories, four RLE ground-truth masks."""
    shape = (40, 50)
    masks = {
        1: [(1, rect(shape, 2, 12, 3, 20)), (2, rect(shape, 20, 35, 25, 45))],
        2: [(1, rect(shape, 5, 30, 5, 15)), (2, rect(shape, 0, 8, 30, 50))],
    }
    images = [{"id": i, "width": shape[1], "height": shape[0], "file_name": f"{i}.png"} for i in masks]
    annotations = []
    for image_id, items in masks.items():
        for cat, mask in items:
            rle = encode_mask(mask)
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": image_id,
                    "category_id": cat,
                    "segmentation": rle,
                    "area": int(mask.sum()),
                    "bbox": [float(v) for v in mask_utils.toBbox({**rle, "counts": rle["counts"].encode()})],
                    "iscrowd": 0,
                }
            )
    gt = {"images": images, "annotations": annotations, "categories": [{"id": 1, "name": "cube"},
                                                                        {"id": 2, "name": "cup"}]}
    return gt, masks


def test_coco_ground_truth_as_predictions_scores_one(capsys, tmp_path):
    gt, masks = coco_fixture()
    dets = {i: [{"mask": m, "category_id": c, "score": 1.0} for c, m in items] for i, items in masks.items()}
    results = M.coco_results(dets)
    assert len(results) == 4
    r = results[0]
    assert set(r) == {"image_id", "category_id", "segmentation", "score"}
    assert isinstance(r["segmentation"]["counts"], str) and r["segmentation"]["size"] == [40, 50]
    decoded = mask_utils.decode({**r["segmentation"], "counts": r["segmentation"]["counts"].encode()})
    assert np.array_equal(decoded.astype(bool), masks[1][0][1])
    for iou_type in ("segm", "bbox"):
        ap = M.coco_ap(gt, results, iou_type=iou_type)
        assert ap["mAP"] == pytest.approx(1.0)
        assert ap["AP50"] == pytest.approx(1.0) and ap["AP75"] == pytest.approx(1.0)
        assert ap["per_class"] == pytest.approx({"cube": 1.0, "cup": 1.0})
        assert all(type(v) is float for v in (ap["mAP"], ap["AP50"], *ap["per_class"].values()))
    assert capsys.readouterr().out == ""  # COCOeval's prints are swallowed
    assert results[0]["segmentation"] == M.coco_results(dets)[0]["segmentation"]  # loadRes did not mutate ours
    assert "ignore" not in gt["annotations"][0]  # the caller's dict is left as it was
    # the same from a COCO file (tablesim.dataset.coco.load_coco) and with pycocotools' COCO object
    import json

    path = tmp_path / "gt.json"
    path.write_text(json.dumps(gt))
    assert M.coco_ap(load_coco(path), results)["mAP"] == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="load_coco"):  # a path is not loaded behind the caller's back
        M.coco_ap(path, results)
    from pycocotools.coco import COCO

    coco = COCO()
    coco.dataset = gt
    coco.createIndex()
    assert M.coco_ap(coco, results)["mAP"] == pytest.approx(1.0)


def test_coco_ap_wrong_class_missing_and_empty(tmp_path):
    gt, masks = coco_fixture()
    # image 2's cube called "cup": cube loses half its objects, cup gets a false positive ranked with its hits
    dets = {
        1: [{"mask": m, "category_id": c, "score": 1.0} for c, m in masks[1]],
        2: [{"mask": masks[2][0][1], "category_id": 2, "score": 0.9}, {"mask": masks[2][1][1], "category_id": 2,
                                                                        "score": 1.0}],
    }
    ap = M.coco_ap(gt, M.coco_results(dets))
    assert ap["per_class"]["cube"] < 0.6
    assert ap["per_class"]["cup"] == pytest.approx(1.0)  # both cups ranked above the false positive
    assert ap["mAP"] == pytest.approx(np.mean(list(ap["per_class"].values())))
    empty = M.coco_ap(gt, [])
    assert empty["mAP"] == 0.0 and empty["per_class"] == {"cube": 0.0, "cup": 0.0}
    path = tmp_path / "results.json"
    import json

    path.write_text(json.dumps(M.coco_results({1: dets[1]})))
    assert M.coco_ap(gt, path)["AP50"] == pytest.approx(0.5, abs=0.02)  # image 2's objects all missed


# ------------------------------------------------------------------------------------------------------------
# bad input


def test_bad_input_raises_config_error():
    R, t = np.eye(3), np.zeros(3)
    with pytest.raises(ConfigError, match="3x3"):
        M.add(np.eye(4), t, R, t, TETRA)
    with pytest.raises(ConfigError, match="rotation matrix"):
        M.adds(2 * np.eye(3), t, R, t, TETRA)
    with pytest.raises(ConfigError, match="rotation matrix"):
        M.adds(np.diag([1.0, 1.0, -1.0]), t, R, t, TETRA)  # a reflection
    with pytest.raises(ConfigError, match=r"\(3,\)"):
        M.add(R, np.zeros(4), R, t, TETRA)
    with pytest.raises(ConfigError, match="NaN"):
        M.add(R, [0, np.nan, 0], R, t, TETRA)
    with pytest.raises(ConfigError, match=r"\(N, 3\)"):
        M.adds(R, t, R, t, TETRA[:, :2])
    with pytest.raises(ConfigError, match=r"\(N, 3\)"):
        M.adds(R, t, R, t, np.zeros((0, 3)))
    with pytest.raises(ConfigError, match="same number"):
        M.adds_batch(np.stack([R, R]), np.zeros((3, 3)), R, t, TETRA)
    with pytest.raises(ConfigError, match="model_tree"):
        M.adds_batch(R, t, R, t, TETRA, tree=M.model_tree(TETRA[:3]))
    with pytest.raises(ConfigError, match="NaN"):
        M.adds_auc([0.01, float("nan")])
    with pytest.raises(ConfigError, match=">= 0"):
        M.fraction_below([-0.01])
    with pytest.raises(ConfigError, match="1-D"):
        M.adds_auc(np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="max_threshold"):
        M.adds_auc([0.01], max_threshold=0)
    with pytest.raises(ConfigError, match="one shape"):
        M.iou(np.zeros((3, 3), bool), np.zeros((3, 4), bool))
    with pytest.raises(ConfigError, match="0/1"):
        M.iou(np.full((3, 3), 2), np.zeros((3, 3), bool))
    shape, gt, labels = scene_masks()
    with pytest.raises(ConfigError, match="one label and one score"):
        M.match_detections(gt, labels, gt, labels, [1.0, 1.0])
    with pytest.raises(ConfigError, match="one gt label"):
        M.match_detections(gt, labels[:2], gt, labels, [1.0, 1.0, 1.0])
    with pytest.raises(ConfigError, match="finite"):
        M.match_detections(gt, labels, gt, labels, [1.0, np.nan, 1.0])
    with pytest.raises(ConfigError, match="category_id"):
        M.coco_results({1: [{"mask": gt[0], "category_id": 0, "score": 1.0}]})
    with pytest.raises(ConfigError, match="'score'"):
        M.coco_results({1: [{"mask": gt[0], "category_id": 1}]})
    coco_gt, _ = coco_fixture()
    res = M.coco_results({7: [{"mask": np.zeros((40, 50), bool), "category_id": 1, "score": 1.0}]})
    with pytest.raises(ConfigError, match="image_id 7"):
        M.coco_ap(coco_gt, res)
    res = M.coco_results({1: [{"mask": np.zeros((40, 51), bool), "category_id": 1, "score": 1.0}]})
    with pytest.raises(ConfigError, match="size"):
        M.coco_ap(coco_gt, res)
    with pytest.raises(ConfigError, match="iou_type"):
        M.coco_ap(coco_gt, [], iou_type="keypoints")
