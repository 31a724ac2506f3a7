"""Overlay pictures of an evaluation (the paper's Fig. 7): what a person checks first.

``draw_overlay`` draws over the rgb image (H, W, 3) uint8, in this order: every predicted mask tinted
(translucent, one palette colour per detection), its bounding box in the same colour, the outline of the model
at each estimated pose (``ESTIMATE_COLOUR``, 2 px; a position-only estimate is a cross at its projected centre),
the class name and score at the box, the ``title``, and last the outline of the model at each ground-truth pose
(``TRUTH_COLOUR``, 1 px, not anti-aliased), so every pixel of a truth outline has exactly the truth colour and
an estimate that fits shows as a magenta rim around a green line. Outlines are the projected mesh silhouettes
(:func:`tablesim.viz.mesh_silhouette`), occluded parts included. ``tablesim evaluate --overlays N`` writes one
per image for the first N images, ``OUT/overlays/{image_id:06d}.png``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tablesim.geometry import mask_bbox
from tablesim.io import write_png
from tablesim.lens import project_K
from tablesim.perception import stages
from tablesim.viz import mesh_silhouette, palette

TRUTH_COLOUR = (0, 255, 0)  #: RGB of the ground-truth outlines (pure green)
ESTIMATE_COLOUR = (255, 0, 255)  #: RGB of the estimated-pose outlines (magenta)
MASK_ALPHA = 0.4  #: opacity of the mask tint
OVERLAY_DIR = "overlays"  #: the folder under the evaluation's --out


def overlay_path(out: str | Path, image_id: int) -> Path:
    """``out/overlays/{image_id:06d}.png``."""
    return Path(out) / OVERLAY_DIR / f"{int(image_id):06d}.png"


def pick_estimates(poses: dict, kinds) -> tuple[str | None, list]:
    """(kind, estimates) to draw of ``poses`` (pose kind -> ``PoseEstimate`` list): the first kind in ``kinds``
    with a full pose (``has_rotation``), else the first kind; (None, []) without any."""
    kinds = [k for k in kinds if k in poses]
    for k in kinds:
        if any(e.has_rotation for e in poses[k]):
            return k, poses[k]
    return (kinds[0], poses[kinds[0]]) if kinds else (None, [])


def _outline(img: np.ndarray, silhouette: np.ndarray, colour, thickness: int, line) -> None:
    contours, _ = cv2.findContours(silhouette.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, contours, -1, colour, thickness, line)


def _label(img: np.ndarray, text: str, org: tuple[int, int], colour) -> None:
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
    x, y = org
    cv2.rectangle(img, (x, y - h - 3), (x + w + 3, y + base - 1), colour, -1)
    cv2.putText(img, text, (x + 2, y - 2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)


def draw_overlay(rgb: np.ndarray, detections, estimates, truths, K: np.ndarray, catalog,
                 title: str | None = None, dist=()) -> np.ndarray:
    """(H, W, 3) uint8 copy of ``rgb`` with the ``detections`` (``Detection``: mask, label, score), the model
    outlines at the ``estimates`` (``PoseEstimate``, camera frame; failed ones skipped) and at the ``truths``
    (anything with ``label`` and ``T_cam_obj`` 4x4 m) drawn as the module says; ``K`` (3, 3) px; ``catalog``
    gives each label's mesh; ``title`` is written at the top left; ``dist``: the camera's lens (OpenCV's
    coefficients; ``()``: a pinhole camera), through which the outlines are drawn."""
    img = np.ascontiguousarray(np.asarray(rgb, np.uint8).copy())
    H, W = img.shape[:2]
    colours = [tuple(int(x) for x in c) for c in palette(len(detections) + 1)[1:]]
    tint = img.astype(np.float32)
    for d, c in zip(detections, colours):
        tint[d.mask] = (1 - MASK_ALPHA) * tint[d.mask] + MASK_ALPHA * np.asarray(c, np.float32)
    img = np.ascontiguousarray(np.rint(tint).astype(np.uint8))
    for d, c in zip(detections, colours):
        x, y, w, h = mask_bbox(d.mask)
        if w:
            cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), c, 1)
    for e in estimates:
        if e.status == "too_few_points":
            continue
        if e.has_rotation:
            cls = catalog.get(e.label)
            _outline(img, mesh_silhouette(cls.vertices, cls.faces, e.T_cam_obj, K, (H, W), dist), ESTIMATE_COLOUR,
                     2, cv2.LINE_AA)
        elif e.T_cam_obj[2, 3] > 1e-3:
            u, v = project_K(K, e.T_cam_obj[None, :3, 3], dist)[0]
            if -1e4 < u < 1e4 and -1e4 < v < 1e4:
                cv2.drawMarker(img, (int(round(u)), int(round(v))), ESTIMATE_COLOUR, cv2.MARKER_CROSS, 9, 2)
    for d, c in zip(detections, colours):
        x, y, w, h = mask_bbox(d.mask)
        if w:
            _label(img, f"{d.label} {d.score:.2f}", (x, max(12, y - 1)), c)
    if title:
        (w, h), base = cv2.getTextSize(title, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
        cv2.rectangle(img, (4, 4), (10 + w, 10 + h + base), (20, 20, 20), -1)
        cv2.putText(img, title, (7, 7 + h), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    for g in truths:
        cls = catalog.get(g.label)
        _outline(img, mesh_silhouette(cls.vertices, cls.faces, g.T_cam_obj, K, (H, W), dist), TRUTH_COLOUR, 1,
                 cv2.LINE_8)
    return img


def write_overlay(path: str | Path, rgb, detections, poses: dict, kinds, truths, K, catalog, dist=()) -> Path:
    """Draw one image's overlay (``poses``: pose kind -> estimates; the kind drawn is :func:`pick_estimates`'s
    choice among ``kinds``) and write it as a PNG at ``path`` (atomically); returns the path."""
    kind, estimates = pick_estimates(poses, kinds)
    title = f"truth green, {stages.report_name('pose', kind)} magenta" if kind else "truth green"
    return write_png(path, draw_overlay(rgb, detections, estimates, truths, K, catalog, title, dist))
