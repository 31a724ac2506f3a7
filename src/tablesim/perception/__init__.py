"""Perception stages on RGB-D frames: segment -> (refine) -> pose -> (track). Plain data between stages."""

from tablesim.perception.types import Detection, PoseEstimate

__all__ = ["Detection", "PoseEstimate"]
