"""Plain data passed between perception stages."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class Detection:
    """One segmented instance: class, confidence in [0, 1] and a full-resolution (H, W) bool mask."""

    label: str
    category_id: int
    score: float
    mask: np.ndarray = field(repr=False)


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """A pose for one detection: ``T_cam_obj`` (4x4, m, OpenCV camera frame).

    ``has_rotation`` is False for position-only estimators (the rotation is then the identity and meaningless).
    ``status`` is "ok", "too_few_points" or "did_not_converge"; ``detection`` indexes the input detections.
    """

    label: str
    category_id: int
    T_cam_obj: np.ndarray = field(repr=False)
    score: float
    detection: int
    has_rotation: bool = True
    status: str = "ok"
