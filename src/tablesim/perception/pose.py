"""Pose estimators: ``estimator(detections, depth, camera) -> list[PoseEstimate]``.

- ``MaskPose``: the thesis' baseline: the centroid of the back-projected masked depth, shifted by a fixed
  ``offset`` (m) away from the camera along the viewing ray through the centroid, to correct the bias of a
  visible-surface centroid towards the camera (the thesis used a z offset of 2-3 cm, Table 4.4). Position only.
"""

from __future__ import annotations

import numpy as np

from tablesim.geometry import backproject, make_pose
from tablesim.perception.types import Detection, PoseEstimate

MIN_POINTS = 10


class MaskPose:
    """Centroid of the masked depth points (+ ``offset`` m along the viewing ray); position only."""

    name = "mask_pose"

    def __init__(self, offset: float = 0.0):
        self.offset = float(offset)

    def __call__(self, detections: list[Detection], depth: np.ndarray, camera) -> list[PoseEstimate]:
        out = []
        for k, det in enumerate(detections):
            pts = backproject(depth, camera.K, det.mask)
            if len(pts) < MIN_POINTS:
                out.append(PoseEstimate(det.label, det.category_id, np.eye(4), 0.0, k, False, "too_few_points"))
                continue
            c = pts.mean(axis=0)
            c = c + self.offset * c / np.linalg.norm(c)
            out.append(PoseEstimate(det.label, det.category_id, make_pose(None, c), det.score, k, False))
        return out


POSE_ESTIMATORS = {"mask": MaskPose}
PLANNED = {"mesh": "issue 8 (mesh pose by coherent point drift)"}
