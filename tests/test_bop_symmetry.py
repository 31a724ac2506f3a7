"""Fully symmetric objects (the sphere) under the BOP toolkit's own symmetry handling.

The toolkit's ``misc.get_symmetry_transformations`` (the union of each continuous axis sampled on its own, times
the discrete symmetries) and ``pose_error.mssd``/``mspd`` are reimplemented here from its source, as the toolkit
is not a dependency. Their rotation in BOP files is canonical (the identity) in both ground truth and results,
so a sphere estimate with the right centre and any rotation is correct.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tablesim.catalog import load_catalog
from tablesim.dataset import bop
from tablesim.eval.report import bop_pose

MAX_SYM_DISC_STEP = 0.01  # eval_bop19_pose.py's max_sym_disc_step
MSSD_TH = np.arange(0.05, 0.51, 0.05)  # fractions of the diameter (eval_bop19_pose.py)
MSPD_TH = np.arange(5, 51, 5)  # px at 640 px width


def axis_rotation(angle: float, axis) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return Rotation.from_rotvec(angle * axis).as_matrix()


def toolkit_symmetries(info: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """``misc.get_symmetry_transformations(info, MAX_SYM_DISC_STEP)`` as (R, t (3, 1)) pairs."""
    disc = [(np.eye(3), np.zeros((3, 1)))]
    for sym in info.get("symmetries_discrete", []):
        S = np.reshape(sym, (4, 4))
        disc.append((S[:3, :3], S[:3, 3].reshape(3, 1)))
    cont = []
    for sym in info.get("symmetries_continuous", []):
        offset = np.reshape(sym["offset"], (3, 1))
        n = int(np.ceil(np.pi / MAX_SYM_DISC_STEP))
        for i in range(n):
            R = axis_rotation(i * 2.0 * np.pi / n, sym["axis"])
            cont.append((R, -R @ offset + offset))
    if not cont:
        return disc
    return [(Rc @ Rd, Rc @ td + tc) for Rd, td in disc for Rc, tc in cont]


def mssd(R_e, t_e, R_g, t_g, pts, syms) -> float:
    p_e = pts @ R_e.T + t_e.ravel()
    return min(np.linalg.norm(p_e - (pts @ (R_g @ R).T + (R_g @ t + t_g).ravel()), axis=1).max() for R, t in syms)


def mspd(R_e, t_e, R_g, t_g, K, pts, syms) -> float:
    def proj(R, t):
        p = pts @ R.T + t.ravel()
        uv = p @ K.T
        return uv[:, :2] / uv[:, 2:]

    uv_e = proj(R_e, t_e)
    return min(np.linalg.norm(uv_e - proj(R_g @ R, R_g @ t + t_g), axis=1).max() for R, t in syms)


@pytest.fixture(scope="module")
def sphere():
    catalog = load_catalog()
    (obj_id,) = bop.canonical_obj_ids(catalog)
    cls = catalog.by_id(obj_id)
    assert cls.name == "sphere" and len(cls.symmetries_continuous) == 2
    info = bop.models_info(catalog)[str(obj_id)]
    return SimpleNamespace(obj_id=obj_id, pts=np.asarray(cls.vertices) * 1000.0, info=info,
                           syms=toolkit_symmetries(info), canonical=bop.canonical_obj_ids(catalog))


def _gt_and_result(sphere, R_true, R_est, t_gt_m, t_est_m):
    """(R_gt, t_gt, R_est, t_est) in mm as the toolkit reads them from scene_gt.json and our results row."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_true, t_gt_m
    record = {"index": 0, "objects": [{"T_cam_obj": T.ravel().tolist(), "category_id": sphere.obj_id}]}
    (gt,) = bop.scene_gt(record, sphere.canonical)
    E = np.eye(4)
    E[:3, :3], E[:3, 3] = R_est, t_est_m
    row = bop_pose(SimpleNamespace(scene_id=0, im_id=0), SimpleNamespace(T_cam_obj=E, category_id=sphere.obj_id,
                                                                         score=1.0), 0.1, sphere.canonical)
    assert np.allclose(np.reshape(gt[bop.TRUE_ROTATION_KEY], (3, 3)), R_true)  # tablesim keeps the true rotation
    return (np.reshape(gt["cam_R_m2c"], (3, 3)), np.reshape(gt["cam_t_m2c"], (3, 1)),
            np.array(row["R"].split(), float).reshape(3, 3), np.array(row["t"].split(), float).reshape(3, 1))


K = np.array([[107.4, 0, 79.5], [0, 107.4, 59.5], [0, 0, 1]])


@pytest.mark.parametrize("seed", range(5))
def test_a_sphere_estimate_with_the_right_centre_and_any_rotation_is_correct(sphere, seed):
    rng = np.random.default_rng(seed)
    R_true, R_est = Rotation.random(2, random_state=seed).as_matrix()
    t_gt = np.array([0.05, -0.02, 0.9]) + rng.normal(0, 0.05, 3)
    d = rng.normal(size=3)
    t_est = t_gt + 0.0015 * d / np.linalg.norm(d)  # 1.5 mm off
    R_g, t_g, R_e, t_e = _gt_and_result(sphere, R_true, R_est, t_gt, t_est)
    assert np.array_equal(R_g, np.eye(3)) and np.array_equal(R_e, np.eye(3))
    e = mssd(R_e, t_e, R_g, t_g, sphere.pts, sphere.syms)
    assert e == pytest.approx(np.linalg.norm(t_est - t_gt) * 1000, abs=1e-3)  # only the centre counts
    assert e < MSSD_TH.min() * sphere.info["diameter"]  # correct at every BOP 19 threshold
    assert mspd(R_e, t_e, R_g, t_g, K, sphere.pts, sphere.syms) < MSPD_TH.min() * 160 / 640


def test_without_the_canonical_rotation_the_toolkit_fails_a_perfect_sphere(sphere):
    """Why: the toolkit's symmetries of two continuous axes are rotations about either axis, not SO(3)."""
    R_true, R_est = Rotation.random(2, random_state=7).as_matrix()
    t = np.array([[0.0], [0.0], [900.0]])
    e = mssd(R_est, t, R_true, t, sphere.pts, sphere.syms)
    assert e > MSSD_TH.min() * sphere.info["diameter"]


def test_the_identity_is_among_the_toolkit_symmetries_of_every_class():
    for entry in bop.models_info(load_catalog()).values():
        syms = toolkit_symmetries(entry)
        assert any(np.allclose(R, np.eye(3)) and np.allclose(t, 0) for R, t in syms)
