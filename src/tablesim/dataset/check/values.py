"""Reading JSON values the checks compare: numbers, integers, arrays, boxes and rotations, or None when a value
is not one; mask boxes and masks as pycocotools decodes them; tolerances shared by the checks."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_fill_holes

from tablesim.geometry import mask_bbox

NO_BBOX = [-1, -1, -1, -1]
TOL_POSE_R = 1e-6
TOL_POSE_T_MM = 1e-3
TOL_K = 1e-6
TOL_MODEL_MM = 1e-2
TOL_FRACTION = 1e-6


def number(v) -> float | None:
    """``v`` as a finite float (bools are not numbers), or None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        return None
    return float(v)


def integer(v) -> int | None:
    """``v`` as an int when it is a finite whole number, or None."""
    x = number(v)
    return int(x) if x is not None and x == int(x) else None


def lens_coefficients(v) -> tuple[float, ...] | None:
    """``v`` (a file's ``tablesim_dist_coeffs``, absent = None) as OpenCV's 5 lens coefficients, ``()`` for none
    (absent or all zero), or None when it is not 5 finite numbers."""
    if v is None:
        return ()
    a = array(v, 5)
    return None if a is None else (tuple(float(x) for x in a) if a.any() else ())


def differs_lens(a: tuple, b: tuple) -> bool:
    """Whether two lens coefficient tuples (``()`` = none) differ by more than ``TOL_K``."""
    return np.abs(np.asarray(a or (0.0,) * 5) - np.asarray(b or (0.0,) * 5)).max() > TOL_K


def array(v, n: int) -> np.ndarray | None:
    """``v`` (any nesting) as n finite float64 numbers, or None."""
    try:
        a = np.asarray(v, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        return None
    return a if a.size == n and np.isfinite(a).all() else None


def box(v) -> list[int] | None:
    """``v`` as an [x, y, w, h] list of 4 integers, or None."""
    a = array(v, 4)
    return [int(x) for x in a] if a is not None and (a == np.round(a)).all() else None


def mask_box(mask: np.ndarray) -> list[int]:
    """[x, y, w, h] of an (H, W) bool mask's pixels; [-1, -1, -1, -1] when it has none."""
    return list(mask_bbox(mask)) if mask.any() else list(NO_BBOX)


def is_rotation(R: np.ndarray, tol: float = 1e-4) -> bool:
    """Whether (3, 3) ``R`` is orthonormal with determinant 1 (within ``tol``)."""
    return bool(np.allclose(R @ R.T, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool ``mask`` with its holes filled."""
    return binary_fill_holes(mask)


def differs(have, want, where: str = "", tol: float = TOL_MODEL_MM) -> str | None:
    """The first key path where two JSON values differ (numbers within ``tol``), or None."""
    if isinstance(want, dict):
        if not isinstance(have, dict) or set(have) != set(want):
            return where or "the top level"
        for k in sorted(want):
            d = differs(have[k], want[k], f"{where}.{k}" if where else k, tol)
            if d:
                return d
        return None
    if isinstance(want, list):
        if not isinstance(have, list) or len(have) != len(want):
            return where or "the top level"
        for i, (h, w) in enumerate(zip(have, want)):
            d = differs(h, w, f"{where}[{i}]", tol)
            if d:
                return d
        return None
    if number(want) is not None:
        return None if number(have) is not None and abs(have - want) <= tol else where
    return None if have == want else where


def few(items, n: int = 5) -> str:
    """The first ``n`` items, comma-separated, with the total when there are more."""
    items = list(items)
    text = ", ".join(map(str, items[:n]))
    return text + (f", ... ({len(items)} in all)" if len(items) > n else "")
