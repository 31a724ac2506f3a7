"""Perception stages on RGB-D frames: segment -> (refine) -> pose -> (track). Plain data between stages.

``Pipeline`` (segment -> refine -> pose -> track with re-detection) is imported on first use, so importing this
package stays light.
"""

from tablesim.perception.types import Detection, PoseEstimate

__all__ = ["Detection", "Pipeline", "PoseEstimate"]


def __getattr__(name: str):
    if name == "Pipeline":
        from tablesim.perception.pipeline import Pipeline

        return Pipeline
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
