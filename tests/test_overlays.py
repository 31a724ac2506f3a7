"""Overlay pictures (the paper's Fig. 7): the mesh silhouette matches the rendered one, and on a drawn overlay the
truth outline has the truth colour and the estimate's outline sits where the estimate is."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tablesim.catalog import load_catalog
from tablesim.eval.overlays import ESTIMATE_COLOUR, TRUTH_COLOUR, draw_overlay, overlay_path, pick_estimates
from tablesim.metrics import iou
from tablesim.perception.types import Detection, PoseEstimate
from tablesim.viz import mesh_silhouette

CAT = load_catalog()


@pytest.fixture(scope="module")
def frame():
    from tablesim.camera import DEFAULT_CAMERA
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    preset = load_preset("thesis", camera=DEFAULT_CAMERA.scaled(320, 240), num_objects=4, exact=True)
    with Renderer(320, 240) as r:
        return r.render(sample_scene(preset, sample_rng(3, 0)))


def boundary(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the mask's pixels with a 4-neighbour outside it."""
    m = mask.astype(np.uint8)
    return mask & ~cv2.erode(m, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)).astype(bool)


def near(mask: np.ndarray, px: int) -> np.ndarray:
    return cv2.dilate(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)).astype(bool)


def has_colour(img: np.ndarray, colour) -> np.ndarray:
    return np.all(img == np.asarray(colour, np.uint8), axis=-1)


def test_mesh_silhouette_matches_the_rendered_full_silhouette(frame):
    for o in frame.objects:
        cls = CAT.get(o.label)
        sil = mesh_silhouette(cls.vertices, cls.faces, o.T_cam_obj, frame.camera.K, frame.shape)
        assert iou(sil, frame.amodal[o.instance_id - 1]) > 0.93, o.label
    behind = np.eye(4)
    behind[2, 3] = -1.0  # the whole model behind the camera: nothing drawn
    assert not mesh_silhouette(cls.vertices, cls.faces, behind, frame.camera.K, frame.shape).any()


def test_truth_outline_has_the_truth_colour_and_the_estimate_is_drawn_where_it_is(frame):
    objs = frame.objects
    dets = [Detection(o.label, o.category_id, 0.9, frame.visible_mask(o.instance_id)) for o in objs]
    moved = [o.T_cam_obj.copy() for o in objs]
    moved[0][0, 3] += 0.03  # the first estimate 3 cm to the right of its truth: its own outline
    ests = [PoseEstimate(o.label, o.category_id, T, 0.9, k) for k, (o, T) in enumerate(zip(objs, moved))]
    img = draw_overlay(frame.rgb, dets, ests, objs, frame.camera.K, CAT, title="t")
    assert img.shape == frame.rgb.shape and img.dtype == np.uint8
    assert not has_colour(frame.rgb, TRUTH_COLOUR).any()  # so every truth-coloured pixel was drawn
    green, magenta = has_colour(img, TRUTH_COLOUR), has_colour(img, ESTIMATE_COLOUR)
    for o in objs:
        edge = boundary(frame.amodal[o.instance_id - 1])  # the renderer's outline, not ours
        hit = near(green, 1)[edge].mean()
        assert hit > 0.9, (o.label, hit)
    rendered_edges = np.logical_or.reduce([near(boundary(m), 2) for m in frame.amodal])
    assert rendered_edges[green].mean() > 0.95, "green is drawn on truth outlines only"
    cls = CAT.get(objs[0].label)
    est_edge = boundary(mesh_silhouette(cls.vertices, cls.faces, moved[0], frame.camera.K, frame.shape))
    truth_edge = boundary(frame.amodal[objs[0].instance_id - 1])
    apart = est_edge & ~near(truth_edge, 3)
    assert apart.sum() > 10 and near(magenta, 1)[apart].mean() > 0.8, "the moved estimate's own outline"
    assert (img != frame.rgb).any(axis=-1)[dets[1].mask].mean() > 0.9, "masks are tinted"


def test_the_drawn_stage_is_the_first_with_full_poses():
    full = PoseEstimate("cube", 1, np.eye(4), 1.0, 0)
    position = PoseEstimate("cube", 1, np.eye(4), 1.0, 0, has_rotation=False)
    assert pick_estimates({"mask": [position], "mesh": [full]}, ("mask", "mesh")) == ("mesh", [full])
    assert pick_estimates({"mask": [position]}, ("mask",)) == ("mask", [position])
    assert pick_estimates({}, ()) == (None, [])
    assert overlay_path("out", 7).as_posix() == "out/overlays/000007.png"
