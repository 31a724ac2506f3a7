"""Plain data passed between perception stages: detections, pose estimates, frames in, estimates and timings out.

The ground truth that truth-reading segmenters consume is :class:`tablesim.frame.Truth` (a ``Frame`` and a dataset
sample both give it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from tablesim.frame import Truth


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


@dataclass(frozen=True, eq=False)
class Observation:
    """One RGB-D frame for the pipeline: ``rgb`` (H, W, 3) uint8 or None, ``depth`` (H, W) float32 m (0 = none)
    or None, ``camera`` (``Camera``), optional ``truth`` (:class:`~tablesim.frame.Truth` per object)."""

    rgb: np.ndarray | None = field(repr=False)
    depth: np.ndarray | None = field(repr=False)
    camera: object
    truth: tuple[Truth, ...] | None = field(default=None, repr=False)


@dataclass(frozen=True, eq=False)
class Estimate:
    """One perceived object: ``T_cam_obj`` / ``T_world_obj`` 4x4 (m; OpenCV camera / world), ``score`` in [0, 1]
    (the tracker's depth support, or the pose fit without a tracker), ``status`` "tracking", "lost" or
    "reinitialized" (restarted from a detection on this frame). ``has_rotation`` is False for position-only
    poses. Equal when every field is (arrays compared by value)."""

    track_id: int
    label: str
    category_id: int
    T_cam_obj: np.ndarray = field(repr=False)
    T_world_obj: np.ndarray = field(repr=False)
    score: float
    status: str
    has_rotation: bool = True

    def __eq__(self, other) -> bool:
        if not isinstance(other, Estimate):
            return NotImplemented
        return ((self.track_id, self.label, self.category_id, self.score, self.status, self.has_rotation)
                == (other.track_id, other.label, other.category_id, other.score, other.status, other.has_rotation)
                and np.array_equal(self.T_cam_obj, other.T_cam_obj)
                and np.array_equal(self.T_world_obj, other.T_world_obj))

    __hash__ = None


class StageTimes(Mapping):
    """Seconds per stage of one call (read-only mapping). Timings are measurements, not state: two ``StageTimes``
    compare equal when they time the same stages, so two runs of one seeded episode give equal infos (Gymnasium's
    determinism check compares them)."""

    def __init__(self, times: dict[str, float]):
        self._times = dict(times)

    def __getitem__(self, key: str) -> float:
        return self._times[key]

    def __iter__(self):
        return iter(self._times)

    def __len__(self) -> int:
        return len(self._times)

    def __eq__(self, other) -> bool:
        return isinstance(other, StageTimes) and set(self) == set(other)

    __hash__ = None

    def __repr__(self) -> str:
        return "StageTimes(" + ", ".join(f"{k}={v * 1000:.1f} ms" for k, v in self._times.items()) + ")"


@dataclass(frozen=True, eq=False)
class Detected:
    """segment -> refine -> pose on one frame: the (refined) ``detections``, ``poses`` (estimator name -> one
    ``PoseEstimate`` per detection, camera frame) and ``times`` (s: ``segment``, ``refine``, then one entry per
    estimator name; a stage that did not run is 0)."""

    detections: list[Detection] = field(repr=False)
    poses: dict[str, list[PoseEstimate]] = field(repr=False)
    times: StageTimes
