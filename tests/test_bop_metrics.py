"""Hand-computed cases for tablesim.bop_metrics (MSSD, MSPD, VSD, BOP 19 recall and AR)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tablesim import bop_metrics as B
from tablesim.errors import ConfigError

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def rot(axis, angle_deg: float) -> np.ndarray:
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    S = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = math.radians(angle_deg)
    return np.eye(3) + math.sin(a) * S + (1 - math.cos(a)) * S @ S


def plate_points(half: float = 0.05, n: int = 11) -> np.ndarray:
    """A square in the model's z = 0 plane: facing a camera looking along +z, every point has the same depth."""
    g = np.linspace(-half, half, n)
    x, y = np.meshgrid(g, g)
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def box_points(ext=(0.08, 0.05, 0.03)) -> np.ndarray:
    """The 8 corners of a box: symmetric under 180 degrees about x, y and z."""
    a, b, c = (e / 2 for e in ext)
    return np.array([[sx * a, sy * b, sz * c] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


def mat4(R, t=(0, 0, 0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


T_GT = np.array([0.02, -0.01, 0.8])


# ------------------------------------------------------------------------------------------------ MSSD / MSPD


def test_a_translation_error_e_gives_mssd_e_and_mspd_f_e_over_z():
    pts = plate_points()
    e = 0.01
    for direction in ([1, 0, 0], [0, 1, 0]):
        t_e = T_GT + e * np.asarray(direction)
        assert B.mssd(np.eye(3), t_e, np.eye(3), T_GT, pts) == pytest.approx(e, abs=1e-12)
        # every point at depth 0.8: a shift of e parallel to the image moves every projection by f e / z
        assert B.mspd(np.eye(3), t_e, np.eye(3), T_GT, K, pts) == pytest.approx(600 * e / 0.8, abs=1e-9)  # 7.5 px


def test_a_translation_along_the_optical_axis_gives_mspd_of_the_farthest_corner():
    pts = plate_points(half=0.05)
    t_e = T_GT + np.array([0, 0, 0.2])  # depth 0.8 -> 1.0
    # the corner farthest from the principal ray moves most: |f (X/0.8 - X/1.0)| with X the camera coordinates
    corners = pts + T_GT
    shift = 600 * np.linalg.norm(corners[:, :2] / 0.8 - corners[:, :2] / 1.0, axis=1).max()
    assert B.mspd(np.eye(3), t_e, np.eye(3), T_GT, K, pts) == pytest.approx(shift, rel=1e-12)
    assert B.mssd(np.eye(3), t_e, np.eye(3), T_GT, pts) == pytest.approx(0.2)


def test_a_rotation_error_gives_the_chord_of_the_farthest_point():
    pts = plate_points(half=0.05)
    # 90 degrees about the model z axis: a corner at radius 0.05 sqrt(2) moves by sqrt(2) times its radius
    R_e = rot([0, 0, 1], 90)
    assert B.mssd(R_e, T_GT, np.eye(3), T_GT, pts) == pytest.approx(0.1, abs=1e-12)
    # 60 degrees: chord = radius
    assert B.mssd(rot([0, 0, 1], 60), T_GT, np.eye(3), T_GT, pts) == pytest.approx(0.05 * math.sqrt(2), abs=1e-12)


def test_180_degrees_about_a_discrete_symmetry_axis_gives_mssd_and_mspd_0():
    pts = box_points()
    syms = B.symmetry_transformations([mat4(rot([0, 0, 1], 180)).ravel()])
    R_g = rot([1, 2, 3], 40)
    R_e = R_g @ rot([0, 0, 1], 180)
    assert B.mssd(R_e, T_GT, R_g, T_GT, pts, syms) == pytest.approx(0, abs=1e-12)
    assert B.mspd(R_e, T_GT, R_g, T_GT, K, pts, syms) == pytest.approx(0, abs=1e-9)
    # without the symmetry the same estimate is off by the diagonal of the box's xy face
    assert B.mssd(R_e, T_GT, R_g, T_GT, pts) == pytest.approx(math.hypot(0.08, 0.05), abs=1e-12)


def test_a_continuous_symmetry_about_an_offset_axis():
    # a ring of radius 0.04 around the line x = 0.1, y = 0 (the model origin off the axis)
    a = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    pts = np.stack([0.1 + 0.04 * np.cos(a), 0.04 * np.sin(a), np.zeros_like(a)], axis=1)
    syms = B.symmetry_transformations([], [{"axis": [0, 0, 1], "offset": [0.1, 0, 0]}])
    n = math.ceil(math.pi / 0.01)
    assert syms[0].shape == (n, 3, 3) and n == 315
    # the estimate rotated by 180 degrees about that axis: R = Rz(180), t = offset - R offset = (0.2, 0, 0)
    R_s = rot([0, 0, 1], 180)
    t_s = np.array([0.1, 0, 0]) - R_s @ np.array([0.1, 0, 0])
    R_e, t_e = R_s, R_s @ np.zeros(3) + t_s + T_GT
    # 180 degrees is not one of the 315 samples; the nearest is pi/315 away, a chord of 2 r sin(pi/630)
    assert B.mssd(R_e, t_e, np.eye(3), T_GT, pts, syms) <= 2 * 0.04 * math.sin(math.pi / 630) + 1e-12
    assert B.mssd(R_e, t_e, np.eye(3), T_GT, pts) == pytest.approx(0.08, abs=1e-9)  # no symmetry: the diameter


def test_symmetry_transformations_compose_every_discrete_with_every_continuous_one():
    disc = np.stack([np.eye(4), mat4(rot([1, 0, 0], 180))])  # the catalog's layout: identity first
    R, t = B.symmetry_transformations(disc, [(np.array([0, 0, 1.0]), np.zeros(3))], max_sym_disc_step=math.pi / 4)
    assert R.shape == (3 * 4, 3, 3) and t.shape == (12, 3)  # (identity + 2 given) x 4 samples
    assert np.allclose(np.einsum("sji,sjk->sik", R, R), np.eye(3))
    # two continuous axes give the union of two circles, not their products (the toolkit's behaviour)
    R2, _ = B.symmetry_transformations([], [([0, 0, 1], [0, 0, 0]), ([1, 0, 0], [0, 0, 0])], math.pi / 4)
    assert R2.shape == (8, 3, 3)
    # the toolkit's dict list is accepted by the metrics too
    pts = box_points()
    as_dicts = [{"R": r, "t": tt.reshape(3, 1)} for r, tt in zip(R, t, strict=True)]
    args = (rot([1, 0, 0], 180), T_GT, np.eye(3), T_GT, pts)
    assert B.mssd(*args, as_dicts) == pytest.approx(B.mssd(*args, (R, t))) == pytest.approx(0, abs=1e-12)


def test_bad_inputs_raise_config_error():
    with pytest.raises(ConfigError):
        B.mssd(np.eye(3), [0, 0], np.eye(3), T_GT, box_points())
    with pytest.raises(ConfigError):
        B.mssd(np.eye(3), T_GT, np.eye(3), T_GT, np.zeros((0, 3)))
    with pytest.raises(ConfigError):
        B.symmetry_transformations(np.zeros((2, 3, 3)))
    with pytest.raises(ConfigError):
        B.symmetry_transformations([], [{"axis": [0, 0, 0], "offset": [0, 0, 0]}])
    with pytest.raises(ConfigError):
        B.vsd(np.zeros((4, 4)), np.zeros((4, 5)), np.zeros((4, 4)), K, diameter=0.1)
    with pytest.raises(ConfigError):
        B.vsd(np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((4, 4)), K)  # normalized needs the diameter


# ------------------------------------------------------------------------------------------------ VSD


def scene(h=40, w=60):
    """Test depth: a table at 2.0 m with a 10x10-pixel object face at 1.0 m; the model alone at the truth."""
    test = np.full((h, w), 2.0)
    gt = np.zeros((h, w))
    test[10:20, 20:30] = 1.0
    gt[10:20, 20:30] = 1.0
    return test, gt


KS = np.array([[50.0, 0, 30], [0, 50.0, 20], [0, 0, 1]])


def test_vsd_of_the_true_pose_is_0():
    test, gt = scene()
    assert B.vsd(gt, gt, test, KS, diameter=0.2) == [0.0] * 10


def test_vsd_of_a_pose_moved_behind_the_surface_is_1():
    test, gt = scene()
    est = np.where(gt > 0, gt + 0.5, 0.0)  # same pixels, 0.5 m behind: more than delta behind the test depth
    # invisible by the delta rule, visible where the truth is (Eq. 14), and 0.5 m > tau * 0.2 m for every tau
    assert B.vsd(est, gt, test, KS, diameter=0.2) == [1.0] * 10
    # a small step behind, within tau * diameter for the larger taus only
    est = np.where(gt > 0, gt + 0.03, 0.0)  # 3 cm = 0.15 diameters (distance >= depth step at off-axis pixels)
    errs = B.vsd(est, gt, test, KS, diameter=0.2)
    assert errs[:3] == [1.0, 1.0, 1.0] and errs[3:] == [0.0] * 7


def test_vsd_of_a_sideways_shift_is_the_symmetric_difference_over_the_union():
    test, gt = scene()
    est = np.zeros_like(gt)
    est[10:20, 25:35] = 1.0  # 5 pixels right: 50 shared pixels, 50 on each side alone
    # est's own 50 pixels are in front of the table (visible); the shared ones have equal distances
    assert B.vsd(est, gt, test, KS, diameter=0.2) == pytest.approx([100 / 150] * 10)


def test_vsd_bop19_counts_missing_test_depth_as_visible():
    test, gt = scene()
    test[10:20, 20:25] = 0.0  # half the object without depth (a shiny surface)
    est = np.where(gt > 0, gt + 0.5, 0.0)
    vis_est, vis_gt = B.vsd_visibility(B.distance_image(est, KS), B.distance_image(gt, KS),
                                       B.distance_image(test, KS), B.VSD_DELTA)
    assert vis_gt.sum() == 100 and vis_est.sum() == 100
    assert B.vsd(gt, gt, test, KS, diameter=0.2) == [0.0] * 10


def test_vsd_of_an_occluded_truth_ignores_the_occluded_part():
    test, gt = scene()
    test[10:20, 20:25] = 0.5  # an occluder in front of the left half
    est = np.zeros_like(gt)
    est[10:20, 25:30] = 1.0  # the estimate covers only the visible half, at the right depth
    assert B.vsd(est, gt, test, KS, diameter=0.2) == [0.0] * 10
    assert B.vsd(np.zeros_like(gt), np.zeros_like(gt), test, KS, diameter=0.2) == [1.0] * 10  # empty union


def test_distance_image_on_and_off_the_principal_ray():
    d = np.full((3, 3), 2.0)
    k = np.array([[1.0, 0, 1], [0, 1.0, 1], [0, 0, 1]])
    dist = B.distance_image(d, k)
    assert dist[1, 1] == 2.0 and dist[1, 2] == pytest.approx(2 * math.sqrt(2)) and dist[0, 0] == pytest.approx(
        2 * math.sqrt(3))


# ------------------------------------------------------------------------------------------------ recall and AR


def test_match_estimates_is_greedy_by_score_and_limited_to_n_top():
    # one target, two estimates: only the best-scored one counts with n_top = -1 (= 1 target)
    assert B.match_estimates([0.9, 0.5], [[0.3], [0.1]], 0.2).tolist() == [-1]
    assert B.match_estimates([0.9, 0.5], [[0.3], [0.1]], 0.2, n_top=0).tolist() == [1]
    # two targets: the best estimate takes the target it fits best; the second gets what is left
    errs = [[0.10, 0.05], [0.08, 0.30]]
    assert B.match_estimates([0.9, 0.8], errs, 0.2).tolist() == [1, 0]
    assert B.match_estimates([0.9, 0.8], errs, 0.07).tolist() == [-1, 0]
    # the greedy order matters: had the second estimate come first, both would match
    assert B.match_estimates([0.8, 0.9], errs, 0.09).tolist() == [1, 0]
    assert B.match_estimates([0.9, 0.8], errs, 0.04).tolist() == [-1, -1]
    # the threshold is strict
    assert B.match_estimates([1.0], [[0.1]], 0.1).tolist() == [-1]


def test_recall_and_average_recall_on_a_small_table():
    groups = [
        ([0.9], [[0.12]]),  # image 1, object A
        ([0.7], [[0.31]]),  # image 2, object A
        ([0.8, 0.6], [[0.02, 0.5], [0.5, 0.26]]),  # image 2, object B: two instances
        ([], np.zeros((0, 1))),  # image 3, object A: no estimate
        ([0.5], [[np.inf]]),  # image 3, object B: a failed estimate
    ]
    # 6 targets; errors of the matches 0.12, 0.31, 0.02, 0.26, -, -
    th = B.MSSD_THRESHOLDS
    expected = [sum(e < t for e in (0.12, 0.31, 0.02, 0.26)) / 6 for t in th]
    assert expected[:3] == [1 / 6, 1 / 6, 2 / 6] and expected[-1] == 4 / 6
    assert [B.bop_recall(groups, t) for t in th] == pytest.approx(expected)
    assert B.average_recall(groups, th) == pytest.approx(np.mean(expected))
    assert B.average_recall(groups, th) == pytest.approx((1 + 1 + 2 + 2 + 2 + 3 + 4 + 4 + 4 + 4) / 60)
    assert math.isnan(B.bop_recall([], 0.1))


def test_average_recall_over_taus_and_thresholds_and_the_bop19_mean():
    # one target; VSD errors for two taus: 0.2 at the first tau, 0.4 at the second
    groups = [([1.0], np.array([[[0.2, 0.4]]]))]
    # thresholds 0.05..0.5: 0.2 passes 0.25..0.5 (6 of 10), 0.4 passes 0.45, 0.5 (2 of 10)
    assert B.average_recall(groups, B.VSD_THRESHOLDS) == pytest.approx((6 + 2) / 20)
    assert B.bop19_average_recall(0.9, 0.6, 0.3) == pytest.approx(0.6)


def test_thresholds_and_normalization_follow_the_toolkit():
    assert len(B.VSD_TAUS) == 10 and B.VSD_TAUS[0] == 0.05 and B.VSD_TAUS[-1] == pytest.approx(0.5)
    assert B.MSPD_THRESHOLDS == (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0)
    assert B.normalize_mssd(0.01, 0.2) == pytest.approx(0.05)
    assert B.normalize_mspd(10.0, 320) == pytest.approx(20.0)  # a 320-pixel-wide image counts double
