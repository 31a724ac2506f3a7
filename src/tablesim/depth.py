"""The depth convention every stage shares, and its one validator.

A depth image is an (H, W) float32 array of planar z in metres; 0 means no measurement (outside the sensor's
range, a hole, a dropout); it is never NaN or infinite and never negative between stages. Pure numpy: the
renderer, the sensor models, the dataset readers and the perception stages all import this.
"""

from __future__ import annotations

import numpy as np

from tablesim.errors import ConfigError, DepthUnitsError

NONFINITE = ("raise", "zero")
BEYOND_FAR = 0.5  # depth whose measured pixels lie beyond the far plane more often than this looks like millimetres


def check_depth(depth, shape=None, *, what: str = "depth", nonfinite: str = "raise",
                far: float | None = None) -> np.ndarray:
    """``depth`` as (H, W) float32 metres, validated; raises ``ConfigError`` saying what was expected and found.

    - ``depth``: a non-empty 2-D floating-point array (integer millimetre PNGs must be converted first).
    - ``shape``: the camera's (H, W) the image must have, or None for any.
    - ``what``: how the messages name the image (``"depth"``, ``"a depth image"``).
    - ``nonfinite``: ``"raise"`` on NaN/inf, or ``"zero"`` to read them as no measurement (a new array).
    - every value must be >= 0 m (after ``nonfinite="zero"``).
    - ``far``: the camera's far plane in m, or None; when more than half of the measured (> 0) pixels lie
      beyond it, the image is taken for millimetres and refused.

    Wrong units (an integer dtype, or values beyond ``far``) raise :class:`DepthUnitsError` (a ``ConfigError``),
    so callers that treat a bad frame as "no measurement" can still refuse data in the wrong units.

    Returns the input itself when it is already float32 and needs no change, else a float32 copy.
    """
    if nonfinite not in NONFINITE:
        raise ConfigError(f"expected nonfinite to be one of {', '.join(NONFINITE)}, found {nonfinite!r}")
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise ConfigError(f"expected {what} as a non-empty (H, W) array in metres, found shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise DepthUnitsError(f"expected {what} as floating point metres (0 = no measurement), found dtype "
                              f"{depth.dtype} (convert millimetre PNGs with depth * depth_scale / 1000 first)")
    if shape is not None and depth.shape != tuple(shape):
        raise ConfigError(f"expected {what} of the camera's shape {tuple(shape)}, found {depth.shape}")
    depth = depth.astype(np.float32, copy=False)
    lo, hi = float(depth.min()), float(depth.max())  # NaN or inf in the image make one of them non-finite
    if not (np.isfinite(lo) and np.isfinite(hi)):
        finite = np.isfinite(depth)
        if nonfinite == "raise":
            raise ConfigError(f"expected finite {what} (0 = no measurement, never NaN/inf), found "
                              f"{int((~finite).sum())} NaN or infinite pixel(s)")
        depth = np.where(finite, depth, 0.0).astype(np.float32)
        lo, hi = float(depth.min()), float(depth.max())
    if lo < 0:
        raise ConfigError(f"expected {what} >= 0 m, found a minimum of {lo}")
    if far is not None and hi > far:  # else no measured pixel lies beyond the far plane
        _check_range(depth, far, what)
    return depth


def _check_range(depth: np.ndarray, far: float | None, what: str) -> None:
    """Refuse ``depth`` (finite, m) whose measured pixels lie mostly beyond the far plane ``far`` (m)."""
    if far is None or not np.isfinite(far) or far <= 0:
        return
    n_measured = np.count_nonzero(depth > 0)
    if n_measured and np.count_nonzero(depth > far) / n_measured > BEYOND_FAR:
        measured = depth[depth > 0]
        raise DepthUnitsError(f"expected {what} in metres within the camera's far plane ({far:g} m), found "
                              f"{np.mean(measured > far):.0%} of the measured pixels beyond it (median "
                              f"{float(np.median(measured)):g}): it looks like millimetres (convert with "
                              f"depth * depth_scale / 1000)")
